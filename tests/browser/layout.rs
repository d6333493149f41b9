//! The layout at the sizes field operators use: the driving essentials in view without
//! scrolling on a laptop and on landscape and portrait tablets, nothing wider than a phone,
//! research cards that fold (and stay as the operator left them), the map close in on the
//! robot.

use super::*;

/// Elements an operator needs while driving: the map (alerts sit on it), camera, command
/// and measured speed, the speed limit, attitude, who is in control, and the e-stop.
const ESSENTIALS: [&str; 10] = [
    "map",
    "camera-view",
    "cmd-v",
    "meas-v",
    "speed",
    "attitude",
    "roll",
    "pitch",
    "control-status",
    "estop",
];

/// The essentials not wholly in view (off the viewport or hidden by the side's scroll),
/// and how far the page scrolls sideways.
const LOOK: &str = r##"
    const side = document.getElementById("side-scroll").getBoundingClientRect();
    const out = [];
    for (const id of arguments[0]) {
      const el = document.getElementById(id);
      const r = el.getBoundingClientRect();
      let ok = r.width > 0 && r.height > 0 && r.top >= 0 && r.left >= 0
        && r.bottom <= innerHeight + 0.5 && r.right <= innerWidth + 0.5;
      if (el.closest("#side-scroll")) ok = ok && r.top >= side.top - 0.5 && r.bottom <= side.bottom + 0.5;
      if (!ok) out.push(`${id} at ${Math.round(r.left)},${Math.round(r.top)} ${Math.round(r.width)}x${Math.round(r.height)}`);
    }
    return { out, sideways: document.documentElement.scrollWidth - innerWidth, w: innerWidth, h: innerHeight };
"##;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_driving_essentials_fit_laptops_and_tablets_and_nothing_scrolls_sideways() {
    let d = Dashboard::open(facing_barrier(6.3)).await;
    let c = &d.c;
    let url = d.server.url("/");
    for (w, h, name) in [
        (1366u32, 768u32, "layout-1366x768.png"),
        (1024, 768, "layout-1024x768.png"),
        (768, 1024, "layout-768x1024.png"),
        (390, 844, "layout-phone-390x844.png"),
    ] {
        c.set_window_size(w, h).await.unwrap();
        // A fresh load at this size, as the operator would open it.
        c.goto(&url).await.unwrap();
        wait_text(c, "link-state", "a live robot", |t| t.contains("live")).await;
        wait_text(c, "pose-x", "a pose", |t| t.ends_with(" m")).await;
        let look = c
            .execute(LOOK, vec![serde_json::json!(ESSENTIALS)])
            .await
            .unwrap();
        eprintln!("{w} x {h}: {look}");
        assert!(
            look["sideways"].as_f64().unwrap() <= 0.5,
            "the page scrolls sideways at {w} x {h}: {look}"
        );
        if w >= 768 {
            assert_eq!(
                look["out"],
                serde_json::json!([]),
                "essentials out of view at {w} x {h}"
            );
        }
        d.screenshot(name).await;
    }
    d.close().await;
}

/// On a laptop's 768 px the research cards start folded, their tags still readable; one
/// the operator opens stays open on the next visit. The map starts close in on the robot
/// (about 12 m across), not on the whole 30 m site.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn research_cards_fold_and_the_map_starts_close_in_on_the_robot() {
    let d = Dashboard::open(facing_barrier(6.3)).await;
    let c = &d.c;
    c.set_window_size(1366, 768).await.unwrap();
    c.goto(&d.server.url("/")).await.unwrap();
    wait_text(c, "link-state", "a live robot", |t| t.contains("live")).await;
    let open = |id: &'static str| async move {
        c.execute(
            &format!("return document.getElementById('{id}').open"),
            vec![],
        )
        .await
        .unwrap()
    };
    for id in ["terrain-card", "slip-card", "recording-card"] {
        assert_eq!(open(id).await, false, "{id} starts folded at 768 px");
    }
    assert!(
        c.find(Locator::Id("terrain-label"))
            .await
            .unwrap()
            .is_displayed()
            .await
            .unwrap(),
        "the terrain label stays readable on the folded card"
    );
    unfold(c, "slip-card").await;
    c.goto(&d.server.url("/")).await.unwrap();
    wait_text(c, "link-state", "a live robot", |t| t.contains("live")).await;
    wait_text(c, "pose-x", "a pose", |t| t.ends_with(" m")).await;
    assert_eq!(open("slip-card").await, true, "remembered as opened");
    assert_eq!(open("terrain-card").await, false);
    // The map: the robot near the middle, about 12 m across the shorter side.
    let view = c
        .execute(
            r#"const m = window.tracksight.map, r = m.canvas.getBoundingClientRect();
               const [sx, sy] = m.toScreen(m.robot.x, m.robot.y);
               return { across: Math.min(r.width, r.height) / m.view.scale,
                        off: Math.hypot(sx - r.width / 2, sy - r.height / 2) / Math.min(r.width, r.height) };"#,
            vec![],
        )
        .await
        .unwrap();
    let across = view["across"].as_f64().unwrap();
    assert!((8.0..=16.0).contains(&across), "{view}");
    assert!(view["off"].as_f64().unwrap() < 0.2, "{view}");
    d.close().await;
}

/// Accessibility basics: every control has a name a screen reader can say (symbol-only
/// buttons included), keyboard focus is visible, and every element whose colour carries a
/// state says it in words too.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_control_is_named_focus_shows_and_no_state_is_colour_alone() {
    let d = Dashboard::open(flat()).await;
    let c = &d.c;
    wait_text(c, "pred-verdict", "a verdict", |t| t.starts_with("safe")).await;
    let audit = c
        .execute(
            r#"const name = (el) => el.getAttribute("aria-label")
                 || (el.labels && el.labels[0] && el.labels[0].textContent.trim())
                 || (["CANVAS", "INPUT", "SELECT"].includes(el.tagName) ? "" : el.textContent.trim());
               const unnamed = [...document.querySelectorAll(
                   "button, input, select, canvas, summary, [role=button], [role=application]")]
                 .filter((el) => !name(el)).map((el) => el.id || el.outerHTML.slice(0, 60));
               const unspoken = [...document.querySelectorAll("button")]
                 .filter((b) => !/[A-Za-z]/.test(b.textContent) && !b.getAttribute("aria-label"))
                 .map((b) => b.id);
               const silent = [...document.querySelectorAll("[data-state], [data-verdict], [data-source]")]
                 .filter((el) => !el.hidden && el.offsetParent !== null && !el.textContent.trim())
                 .map((el) => el.id);
               return { unnamed, unspoken, silent };"#,
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(audit["unnamed"], serde_json::json!([]), "{audit}");
    assert_eq!(audit["unspoken"], serde_json::json!([]), "{audit}");
    assert_eq!(audit["silent"], serde_json::json!([]), "{audit}");
    // Tab through the first controls: each shows a focus ring.
    for k in 0..4 {
        d.keys(
            keys()
                .then(KeyAction::Down { value: '\u{E004}' })
                .then(KeyAction::Up { value: '\u{E004}' }),
        )
        .await;
        let ring = c
            .execute(
                r#"const el = document.activeElement, s = getComputedStyle(el);
                   return [el.id || el.tagName, s.outlineStyle, parseFloat(s.outlineWidth)];"#,
                vec![],
            )
            .await
            .unwrap();
        assert!(
            ring[1] != "none" && ring[2].as_f64().unwrap() >= 1.0,
            "tab {k}: no visible focus on {ring}"
        );
    }
    d.close().await;
}
