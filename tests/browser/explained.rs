//! Nothing unexplained on the console (issue 43, item 12): every mark drawn over the map
//! has an entry in the Map key (the legend's "what the marks mean" opens it), the prediction card's figures say what they are in words, the
//! research cards start folded so that assist is on the first screen, and the hint line
//! keeps saying that Esc is the e-stop once the operator is in control. At a laptop's, a
//! tablet's and a phone's size, with the legend open and nothing covered or clipped.

use super::layout_stress::{audit_into, viewport, SIZES};
use super::*;

/// What the Map key says: one entry per mark the map draws over the ground.
const MARK_ENTRIES: [&str; 8] = [
    "predicted path",
    "red: it tips over, hits something or gets stuck",
    "amber, dashed: ground not seen yet",
    "band: where the simulated futures go",
    "safer: the path of the command assist suggests",
    "box ahead: the network's verdict on the next metre",
    "auto's plan: waypoints",
    "trail: where the robot went, coloured by the ground it named",
];

const HINT: &str =
    "Drive with W A S D or the arrows, or the joystick. Space stops; Esc is the e-stop.";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_mark_is_explained_and_the_e_stop_hint_stays_at_every_size() {
    // A few futures a command, for the card's line about them.
    let d = Dashboard::open(tracksight::config::ServeArgs {
        ensemble: Some(4),
        ..flat()
    })
    .await;
    let c = &d.c;
    let url = d.server.url("/");
    let mut wrong = vec![];
    for (n, (w, h)) in SIZES.into_iter().enumerate() {
        viewport(c, w, h).await;
        // A fresh load at this size, as an operator opening the page finds it.
        c.goto(&url).await.unwrap();
        wait_text(c, "link-state", "a live robot", |t| t.contains("live")).await;
        let first = c
            .execute(
                r#"const open = ["terrain-card", "slip-card", "recording-card"]
                     .filter((id) => document.getElementById(id).open);
                   const a = document.getElementById("assist").getBoundingClientRect();
                   return { open, hint: document.getElementById("control-hint").textContent,
                            assist_in_view: a.top >= 0 && a.bottom <= innerHeight && a.height > 0 };"#,
                vec![],
            )
            .await
            .unwrap();
        eprintln!("{w} x {h}, as loaded: {first}");
        if first["open"] != serde_json::json!([]) {
            wrong.push(format!(
                "{w} x {h}: research cards start open: {}",
                first["open"]
            ));
        }
        if first["hint"] != HINT {
            wrong.push(format!(
                "{w} x {h}: the hint before control: {}",
                first["hint"]
            ));
        }
        // On the laptop the side cards are beside the map: assist (now in the Control card)
        // is on the first screen.
        if n == 0 && first["assist_in_view"] != true {
            wrong.push(format!("{w} x {h}: assist is below the fold"));
        }
        // In control, once its greeting has passed, the hint is the same: Esc is still the
        // e-stop (today's page dropped that once in control).
        d.take_control().await;
        if n == 0 {
            // The prediction card's figures in words (the futures of a command held).
            d.keys(keys().then(KeyAction::Down { value: 'w' })).await;
            let futures =
                wait_text(c, "pred-futures", "the futures' line", |t| !t.is_empty()).await;
            d.keys(keys().then(KeyAction::Up { value: 'w' })).await;
            if !futures.contains("simulated futures") {
                wrong.push(format!("the futures' line: {futures}"));
            }
        }
        wait_text_for(
            c,
            "control-hint",
            "the driving hint",
            Duration::from_secs(8),
            |t| t == HINT,
        )
        .await;
        // The legend open, then its "what the marks mean": the Map key card opens, in view.
        c.execute(
            r#"const l = document.getElementById("legend");
               if (l.getAttribute("aria-expanded") !== "true") l.querySelector(".small").click();
               l.querySelector(".legend-marks-toggle").click();"#,
            vec![],
        )
        .await
        .unwrap();
        let key = wait_js(
            c,
            "the Map key in view",
            Duration::from_secs(5),
            r#"const k = document.getElementById("key-card"), l = document.getElementById("legend");
               const r = k.getBoundingClientRect(), s = document.getElementById("side-scroll").getBoundingClientRect();
               const top = Math.max(0, s.top), bottom = Math.min(innerHeight, s.bottom);
               const inView = r.top < bottom - 40 && r.bottom > top + 40;
               return k.open && inView ? { text: k.innerText, legend: l.innerText,
                                          expanded: l.getAttribute("aria-expanded") } : null;"#,
        )
        .await;
        let text = key["text"].as_str().unwrap();
        for entry in MARK_ENTRIES {
            if !text.contains(entry) {
                wrong.push(format!("{w} x {h}: the Map key lacks \"{entry}\": {text}"));
            }
        }
        if key["expanded"] != "true" {
            wrong.push(format!("{w} x {h}: opening the key folded the legend"));
        }
        // Materials in words: "grip μ", not a bare μ.
        let legend = key["legend"].as_str().unwrap();
        if !legend.contains("grip μ") {
            wrong.push(format!("{w} x {h}: the friction is not named: {legend}"));
        }
        let picture = format!("explained-{w}x{h}.png");
        audit_into(
            c,
            (w, h),
            "legend and key open",
            &["#legend"],
            &picture,
            &mut wrong,
        )
        .await;
        click_id(c, "release-control").await;
    }
    d.close().await;
    assert!(wrong.is_empty(), "unexplained:\n{}", wrong.join("\n"));
}
