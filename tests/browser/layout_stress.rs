//! The console under stress (issue 43, items 3 and 7): nothing safety-critical covered or
//! clipped, and every state the top bar reports still in view on tablets and phones.
//!
//! Each check looks at the page as drawn: every banner's, alert's and map control's box
//! against the viewport and every ancestor that clips it, its text against its own box,
//! every other such box, and what `document.elementsFromPoint` finds on top at points across
//! it. Pictures: `tests/artifacts/stress-*.png`.

use super::*;

/// The sizes of issue 43: a laptop, a portrait tablet, a phone.
pub(super) const SIZES: [(u32, u32); 3] = [(1366, 768), (768, 1024), (390, 844)];

/// What must never be covered or clipped: the banners and alerts, the map's controls and
/// legend, the camera, the e-stop, the top bar's pills and its request for control.
const SUBJECTS: [&str; 12] = [
    "#banner",
    "#alert",
    "#map-status",
    "#mission-bar",
    "#replay-bar",
    "#legend",
    "#camera-card",
    ".map-tools button",
    "#estop",
    ".pill",
    "#handover",
    "#mode-announce",
];

/// Returns `{ problems, seen }`: each shown subject clipped (out of the viewport, of an
/// ancestor that clips, or of the map it is drawn over), whose text overflows its box,
/// that overlaps another subject, or that has something else drawn on top of it.
pub(super) const AUDIT: &str = r##"const SUBJECTS = arguments[0];
const problems = [];
const shown = (el) => {
  if (!el) return false;
  const r = el.getBoundingClientRect();
  if (r.width <= 0 || r.height <= 0) return false;
  const s = getComputedStyle(el);
  return s.visibility !== "hidden" && Number(s.opacity) > 0;
};
const box = (r) => `${Math.round(r.left)},${Math.round(r.top)} ${Math.round(r.width)}x${Math.round(r.height)}`;
const label = (el) => el.id ? `#${el.id}` : `${el.tagName.toLowerCase()}.${el.className}`;
// The part of the viewport where el can be seen: cut by every ancestor that clips, and by
// the map for what is drawn over it.
const area = (el) => {
  const a = { left: 0, top: 0, right: innerWidth, bottom: innerHeight };
  for (let p = el.parentElement; p; p = p.parentElement) {
    const s = getComputedStyle(p), r = p.getBoundingClientRect();
    const x = s.overflowX !== "visible" || p.id === "map-wrap";
    const y = s.overflowY !== "visible" || p.id === "map-wrap";
    if (x) { a.left = Math.max(a.left, r.left); a.right = Math.min(a.right, r.right); }
    if (y) { a.top = Math.max(a.top, r.top); a.bottom = Math.min(a.bottom, r.bottom); }
  }
  return a;
};
const els = [];
for (const sel of SUBJECTS) for (const el of document.querySelectorAll(sel)) if (shown(el)) els.push(el);
for (const el of els) {
  const r = el.getBoundingClientRect(), a = area(el);
  if (r.left < a.left - 0.5 || r.top < a.top - 0.5 || r.right > a.right + 0.5 || r.bottom > a.bottom + 0.5)
    problems.push(`${label(el)} at ${box(r)} is clipped (its visible area ${box({ left: a.left, top: a.top, width: a.right - a.left, height: a.bottom - a.top })})`);
  if (el.scrollWidth > el.clientWidth + 1 || el.scrollHeight > el.clientHeight + 1)
    problems.push(`${label(el)}'s text overflows its box (${el.scrollWidth}x${el.scrollHeight} in ${el.clientWidth}x${el.clientHeight})`);
  for (const o of els) {
    if (o === el || o.contains(el) || el.contains(o)) continue;
    const q = o.getBoundingClientRect();
    const w = Math.min(r.right, q.right) - Math.max(r.left, q.left), h = Math.min(r.bottom, q.bottom) - Math.max(r.top, q.top);
    if (w > 0.5 && h > 0.5 && els.indexOf(o) > els.indexOf(el)) problems.push(`${label(el)} at ${box(r)} and ${label(o)} at ${box(q)} overlap`);
  }
  // What is drawn on top, at points across the box.
  if (getComputedStyle(el).pointerEvents !== "none") {
    for (const fx of [0.02, 0.25, 0.5, 0.75, 0.98]) for (const fy of [0.1, 0.5, 0.9]) {
      const x = r.left + fx * r.width, y = r.top + fy * r.height;
      if (x < 0 || y < 0 || x >= innerWidth || y >= innerHeight) continue;
      const top = document.elementsFromPoint(x, y)[0];
      if (top && top !== el && !el.contains(top) && !top.contains(el)) { problems.push(`${label(el)} is under ${label(top)} at ${Math.round(x)},${Math.round(y)}`); break; }
    }
  }
}
return { problems, seen: els.map(label), w: innerWidth, h: innerHeight };
"##;

/// Sets the page's viewport (not the window: its frame is added) to `w` x `h`, as a phone
/// or a tablet has it, and waits for the page to see it.
pub(super) async fn viewport(c: &fantoccini::Client, w: u32, h: u32) {
    c.set_window_size(w, h).await.unwrap();
    let inner = c
        .execute("return [innerWidth, innerHeight];", vec![])
        .await
        .unwrap();
    let inner: [u32; 2] = serde_json::from_value(inner).unwrap();
    c.set_window_size(2 * w - inner[0], 2 * h - inner[1])
        .await
        .unwrap();
    wait_js(
        c,
        "the viewport's new size",
        Duration::from_secs(5),
        &format!("return innerWidth === {w} && innerHeight === {h} ? true : null;"),
    )
    .await;
}

/// Polls the audit until it finds nothing (a resize lays out in the page's next frames),
/// for up to 5 s; returns the last finding.
async fn audit(c: &fantoccini::Client) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let v = c
            .execute(AUDIT, vec![serde_json::json!(SUBJECTS)])
            .await
            .unwrap();
        let clean = v["problems"].as_array().is_some_and(|p| p.is_empty());
        if clean || Instant::now() > deadline {
            return v;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Audits the page with `what` shown (each of `shown` among the subjects seen), keeps its
/// picture, and adds what is wrong to `wrong`: every size is looked at before the test fails.
pub(super) async fn audit_into(
    c: &fantoccini::Client,
    (w, h): (u32, u32),
    what: &str,
    shown: &[&str],
    picture: &str,
    wrong: &mut Vec<String>,
) {
    let found = audit(c).await;
    eprintln!("{w} x {h}, {what}: {found}");
    let png = c.screenshot().await.unwrap();
    std::fs::write(artifacts().join(picture), &png).unwrap();
    let seen = found["seen"].as_array().unwrap();
    for id in shown {
        if !seen.contains(&serde_json::json!(id)) {
            wrong.push(format!("{w} x {h}, {what}: {id} not shown"));
        }
    }
    for p in found["problems"].as_array().unwrap() {
        wrong.push(format!(
            "{w} x {h}, {what}: {}",
            p.as_str().unwrap_or_default()
        ));
    }
}

/// With the e-stop latched (its banner's "until reset") and with the server killed (the
/// banner's "no command reaches the robot"), at a laptop's, a tablet's and a phone's size:
/// no banner, alert or control is covered or clipped.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_banner_alert_or_control_is_covered_or_clipped_at_any_size() {
    let d = Dashboard::open(flat()).await;
    let url = d.server.url("/");
    d.take_control().await;
    click_id(&d.c, "estop").await;
    wait_text(&d.c, "estop", "the latch", |t| t.contains("LATCHED")).await;
    let mut wrong = vec![];
    for (w, h) in SIZES {
        viewport(&d.c, w, h).await;
        // A fresh load at this size, as an operator opening the page finds it.
        d.c.goto(&url).await.unwrap();
        wait_text(&d.c, "link-state", "a live robot", |t| t.contains("live")).await;
        wait_text(&d.c, "banner", "the latch", |t| t.contains("until reset")).await;
        let picture = format!("stress-estop-{w}x{h}.png");
        audit_into(
            &d.c,
            (w, h),
            "e-stop latched",
            &["#banner"],
            &picture,
            &mut wrong,
        )
        .await;
    }
    let Dashboard { server, c, _driver } = d;
    server.stop().await.unwrap();
    for (w, h) in SIZES {
        viewport(&c, w, h).await;
        wait_text(&c, "banner", "the server gone", |t| {
            t.contains("no command reaches the robot")
        })
        .await;
        let picture = format!("stress-offline-{w}x{h}.png");
        audit_into(
            &c,
            (w, h),
            "server killed",
            &["#banner"],
            &picture,
            &mut wrong,
        )
        .await;
    }
    c.close().await.unwrap();
    assert!(
        wrong.is_empty(),
        "covered or clipped:\n{}",
        wrong.join("\n")
    );
}

/// The top bar's pills that must stay in view at every size.
const PILLS: [&str; 5] = ["ws-state", "link-state", "age", "echo", "assist-state"];

/// Each pill not wholly in view (hidden, off the viewport or cut by an ancestor); the
/// share of the map that nothing is drawn over (sampled on a 60 x 60 grid); the joystick's
/// box and what is drawn at its centre.
const SMALL: &str = r##"
    const out = [];
    const inView = (el) => {
      const r = el.getBoundingClientRect();
      if (el.hidden || getComputedStyle(el).display === "none" || r.width <= 0 || r.height <= 0) return false;
      let a = { left: 0, top: 0, right: innerWidth, bottom: innerHeight };
      for (let p = el.parentElement; p; p = p.parentElement) {
        const s = getComputedStyle(p), q = p.getBoundingClientRect();
        if (s.overflowX !== "visible") { a.left = Math.max(a.left, q.left); a.right = Math.min(a.right, q.right); }
        if (s.overflowY !== "visible") { a.top = Math.max(a.top, q.top); a.bottom = Math.min(a.bottom, q.bottom); }
        if (s.display === "none") return false;
      }
      return r.left >= a.left - 0.5 && r.top >= a.top - 0.5 && r.right <= a.right + 0.5 && r.bottom <= a.bottom + 0.5;
    };
    for (const id of arguments[0]) {
      const el = document.getElementById(id), r = el.getBoundingClientRect();
      if (!inView(el)) out.push(`#${id} (${getComputedStyle(el).display}, ${Math.round(r.left)},${Math.round(r.top)} ${Math.round(r.width)}x${Math.round(r.height)})`);
    }
    const m = document.getElementById("map").getBoundingClientRect();
    const over = [...document.querySelectorAll(
        "#legend, #camera-card, .map-tools button, #map-status, #banner, #alert, #mission-bar, #replay-bar, #mission-result")]
      .map((el) => el.getBoundingClientRect()).filter((r) => r.width > 0 && r.height > 0);
    let free = 0;
    for (let i = 0; i < 60; i++) for (let j = 0; j < 60; j++) {
      const x = m.left + (i + 0.5) * m.width / 60, y = m.top + (j + 0.5) * m.height / 60;
      if (!over.some((r) => x >= r.left && x < r.right && y >= r.top && y < r.bottom)) free++;
    }
    const js = document.getElementById("joystick"), j = js.getBoundingClientRect();
    const onTop = document.elementFromPoint(j.left + j.width / 2, j.top + j.height / 2);
    return { out, free: free / 3600, map: [Math.round(m.width), Math.round(m.height)],
             joystick: { top: j.top, bottom: j.bottom, inView: inView(js), reached: !!onTop && js.contains(onTop) },
             scrolled: document.getElementById("side-scroll").scrollTop + document.scrollingElement.scrollTop };
"##;

/// The share of the phone's map that may be drawn over (legend, camera, tools) at most: a
/// quarter. Today's dashboard covered about a third (68 % free), and the map was 40 % of
/// the screen's height.
const PHONE_MAP_FREE: f64 = 0.75;

/// On a portrait tablet and on a phone every state the top bar reports stays in view (the
/// age of the data, the command's round trip to the robot, what assist does); on the phone
/// at least three quarters of the map stay in sight, and the on-screen joystick is on the
/// first screen, above the e-stop, without scrolling.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn small_screens_show_every_pill_most_of_the_map_and_the_joystick() {
    let d = Dashboard::open(flat()).await;
    let c = &d.c;
    let url = d.server.url("/");
    let mut wrong = vec![];
    for (w, h) in [(768u32, 1024u32), (390, 844)] {
        viewport(c, w, h).await;
        c.goto(&url).await.unwrap();
        wait_text(c, "link-state", "a live robot", |t| t.contains("live")).await;
        let look = c
            .execute(SMALL, vec![serde_json::json!(PILLS)])
            .await
            .unwrap();
        eprintln!("{w} x {h}, as loaded: {look}");
        // What the phone shows before anything is touched: the joystick on the first
        // screen, most of the map in sight.
        if w < 560 {
            let first_screen = look["scrolled"] == 0.0
                && look["joystick"]["inView"] == true
                && look["joystick"]["reached"] == true;
            if !first_screen {
                wrong.push(format!(
                    "{w} x {h}: the joystick is not on the first screen: {}",
                    look["joystick"]
                ));
            }
            let free = look["free"].as_f64().unwrap();
            if free < PHONE_MAP_FREE {
                wrong.push(format!(
                    "{w} x {h}: only {:.0} % of the map ({}) is in sight",
                    free * 100.0,
                    look["map"]
                ));
            }
        }
        // Assist on: its pill joins the others.
        d.take_control().await;
        click_id(c, "assist").await;
        wait_js(
            c,
            "the assist pill",
            Duration::from_secs(10),
            "return document.getElementById('assist-state').hidden ? null : true;",
        )
        .await;
        let look = c
            .execute(SMALL, vec![serde_json::json!(PILLS)])
            .await
            .unwrap();
        eprintln!("{w} x {h}, assist on: {look}");
        for pill in look["out"].as_array().unwrap() {
            let pill = pill.as_str().unwrap_or_default();
            wrong.push(format!("{w} x {h}: pill hidden or cut: {pill}"));
        }
        // And nothing covered or cut with the longer top bar.
        let picture = format!("stress-small-{w}x{h}.png");
        audit_into(
            c,
            (w, h),
            "assist on",
            &["#assist-state"],
            &picture,
            &mut wrong,
        )
        .await;
        // Assist off again for the next size's fresh load.
        click_id(c, "assist").await;
        wait_js(
            c,
            "assist off",
            Duration::from_secs(10),
            "return document.getElementById('assist-state').hidden ? true : null;",
        )
        .await;
    }
    d.close().await;
    assert!(
        wrong.is_empty(),
        "small screens hide state:\n{}",
        wrong.join("\n")
    );
}

/// Pressed against the road barrier with W held, the "IN CONTACT" alert at each size: it is
/// not covered or clipped, and it covers neither the zoom buttons, the camera nor the legend.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_contact_alert_covers_nothing_and_nothing_covers_it() {
    let d = Dashboard::open(facing_barrier(5.6)).await;
    let c = &d.c;
    d.take_control().await;
    let mut wrong = vec![];
    for (w, h) in SIZES {
        viewport(c, w, h).await;
        // W pressed afresh at each size (a resize may cost the page its focus, and a lost
        // focus lets go of every key).
        d.keys(
            keys()
                .then(KeyAction::Up { value: 'w' })
                .then(KeyAction::Down { value: 'w' }),
        )
        .await;
        wait_text_for(c, "alert", "the contact", Duration::from_secs(40), |t| {
            t.contains("IN CONTACT")
        })
        .await;
        let picture = format!("stress-contact-{w}x{h}.png");
        audit_into(c, (w, h), "in contact", &["#alert"], &picture, &mut wrong).await;
    }
    d.keys(keys().then(KeyAction::Up { value: 'w' })).await;
    d.close().await;
    assert!(
        wrong.is_empty(),
        "covered or clipped:\n{}",
        wrong.join("\n")
    );
}
