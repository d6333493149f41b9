//! The traversability network's verdict on the dashboard: the "ahead" gauge under the
//! camera view says clear or blocked with the network's probability and physics' answer
//! beside it, an amber marker when the two disagree, grey "no depth" once the verdicts stop;
//! the map tints the ground it judged.

use super::*;

/// What the gauge shows now: its texts, state, whether the disagree marker is in view, and
/// where it is against the camera card, the map and the controls over the map.
const GAUGE: &str = r##"
    const text = (id) => document.getElementById(id).textContent;
    const rect = (sel) => { const r = document.querySelector(sel).getBoundingClientRect();
                           return [r.left, r.top, r.right, r.bottom]; };
    const marker = document.getElementById("ahead-disagree");
    return { state: document.getElementById("ahead").dataset.state, verdict: text("ahead-verdict"),
             pct: text("ahead-pct"), physics: text("ahead-physics"),
             disagree: !marker.hidden && marker.offsetParent !== null && marker.getBoundingClientRect().height > 0,
             gauge: rect("#ahead"), card: rect("#camera-card"), view: rect("#camera-view"), wrap: rect("#map-wrap"),
             tools: rect(".map-tools"), legend: rect("#legend") };
"##;

/// The tint on the map, drawn now: the footprint's corners on the canvas (CSS px), and over
/// a grid inside its far three quarters (clear of the robot's icon) how many pixels moved
/// towards green and how many towards red against the same frame drawn without it; pixels
/// on its outline that it drew amber.
const TINT: &str = r#"
    const { map, traversability: tr } = window.tracksight;
    const m = map.traversability;
    if (!m) return null;
    const g = map.canvas.getContext("2d"), dpr = map.dpr || 1;
    const px = ([x, y]) => Array.from(g.getImageData(Math.round(x * dpr), Math.round(y * dpr), 1, 1).data.slice(0, 3));
    map.draw();
    const pts = map.footprintDrawn;
    if (!pts) return null;
    const lerp = (a, b, f) => [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f];
    // Corners: rear left, rear right, front right, front left.
    const inner = [];
    for (const f of [0.4, 0.55, 0.7, 0.85, 0.95])
      for (const s of [0.2, 0.35, 0.5, 0.65, 0.8])
        inner.push(lerp(lerp(pts[0], pts[3], f), lerp(pts[1], pts[2], f), s));
    const edge = [];
    for (let k = 0; k < 4; k++) for (let q = 0; q < 40; q++) edge.push(lerp(pts[k], pts[(k + 1) % 4], q / 40));
    const isAmber = ([r, g, b]) => r > 200 && g > 130 && g < 215 && b < 110;
    const tinted = inner.map(px), outline = edge.map(px).map(isAmber);
    map.setTraversability(null);
    map.draw();
    const plain = inner.map(px);
    // Amber the tint drew (the robot's orange icon covers part of the rear edge).
    const amber = edge.map(px).map(isAmber).filter((was, k) => outline[k] && !was).length;
    map.setTraversability(m);
    map.draw();
    let greener = 0, redder = 0;
    tinted.forEach((t, k) => {
      const dr = t[0] - plain[k][0], dg = t[1] - plain[k][1];
      if (dg - dr > 15) greener++;
      if (dr - dg > 15) redder++;
    });
    const pose = window.tracksight.state.telemetry.pose;
    const cx = m.footprint.reduce((a, p) => a + p[0], 0) / 4, cy = m.footprint.reduce((a, p) => a + p[1], 0) / 4;
    return { pts, samples: inner.length, greener, redder, amber, traversable: m.traversable,
             w: map.canvas.width / dpr, h: map.canvas.height / dpr,
             centre_from_robot: Math.hypot(cx - pose.x, cy - pose.y),
             centre_ahead: (cx - pose.x) * Math.cos(pose.yaw) + (cy - pose.y) * Math.sin(pose.yaw),
             example: { tinted: tinted[12], plain: plain[12] } };
"#;

fn physics_text(m: &serde_json::Value) -> String {
    match (
        m["physics"].as_str().unwrap(),
        m["physics_failure"].as_str(),
    ) {
        ("blocked", Some(f)) => format!("physics: blocked ({})", f.replace('_', " ")),
        (p, _) => format!("physics: {p}"),
    }
}

/// The gauge says what the message says: the verdict, the probability to the percent,
/// physics' answer, the disagree marker exactly when they disagree.
fn assert_gauge_shows(g: &serde_json::Value, m: &serde_json::Value) {
    let traversable = m["traversable"].as_bool().unwrap();
    let p = m["probability"].as_f64().unwrap();
    assert_eq!(
        traversable,
        p >= m["threshold"].as_f64().unwrap(),
        "traversable is probability >= threshold: {m}"
    );
    let (verdict, state) = if traversable {
        ("Clear ahead", "clear")
    } else {
        ("Blocked ahead", "blocked")
    };
    assert_eq!(g["verdict"], verdict, "{g} for {m}");
    assert_eq!(g["state"], state, "{g} for {m}");
    assert_eq!(
        g["pct"].as_str().unwrap(),
        format!("{}%", (p * 100.0).round()),
        "{g} for {m}"
    );
    assert_eq!(
        g["physics"].as_str().unwrap(),
        physics_text(m),
        "{g} for {m}"
    );
    assert_eq!(
        g["disagree"].as_bool().unwrap(),
        m["agree"] == false,
        "the disagree marker shows exactly when agree is false: {g} for {m}"
    );
}

/// Whether rectangles [left, top, right, bottom] overlap.
fn overlap(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    let r = |v: &serde_json::Value, k: usize| v[k].as_f64().unwrap();
    r(a, 0) < r(b, 2) && r(b, 0) < r(a, 2) && r(a, 1) < r(b, 3) && r(b, 1) < r(a, 3)
}

/// The default server (embedded sim with its depth camera, default terrain): the gauge
/// shows the network's verdicts as they come, the map tints the footprint it judged, a
/// disagreement is marked in amber on both, and the gauge greys to "no depth" 1.5 s after
/// the last verdict. Pictures: tests/artifacts/traversability.png (as it came),
/// traversability-disagree.png (a disagreement held on the page), traversability-tablet.png
/// (the same on a portrait tablet), traversability-stale.png.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_ahead_gauge_and_the_map_show_the_traversability_verdict() {
    let started = Instant::now();
    let d = Dashboard::open(Default::default()).await;
    let c = &d.c;

    let first = the_gauge_shows_the_last_verdict(c).await;
    let n = the_map_tints_the_footprint(c).await;
    d.screenshot("traversability.png").await;
    a_disagreement_is_marked_amber(&d, n).await;
    the_gauge_greys_without_usable_verdicts(&d).await;
    let fresh = stale_judged_at_one_and_two_seconds(c).await;

    let last = c
        .execute("return window.tracksight.traversability.last;", vec![])
        .await
        .unwrap();
    eprintln!(
        "traversability: {first} verdicts before the first check; last {last}; \
         gauge {:?}; screenshots in tests/artifacts/traversability{{,-disagree,-tablet,-stale}}.png; \
         {:.1} s",
        fresh["verdict"],
        started.elapsed().as_secs_f64()
    );
    d.close().await;
}

/// A few verdicts in, the last one drawn on the gauge, in its place: how many came first.
async fn the_gauge_shows_the_last_verdict(c: &fantoccini::Client) -> serde_json::Value {
    let first = wait_js(
        c,
        "three traversability verdicts on the gauge",
        Duration::from_secs(20),
        r#"const tr = window.tracksight.traversability;
           if (tr.count < 3 || tr.stale || !window.tracksight.map.footprintDrawn) return null;
           return tr.count;"#,
    )
    .await;
    // The gauge against the message it shows (read together: a verdict comes every 100 ms).
    let v = c
        .execute(
            &format!(
                "const shown = (() => {{ {GAUGE} }})();
                 return {{ shown, last: window.tracksight.traversability.last }};"
            ),
            vec![],
        )
        .await
        .unwrap();
    let (g, last) = (&v["shown"], &v["last"]);
    assert_gauge_shows(g, last);
    // Open ground at the start: most of the image returned, the verdict is usable.
    assert!(
        last["usable"] == true && last["returns"].as_f64().unwrap() > 0.5,
        "{last}"
    );
    // In view, inside the camera card under its picture, over the map, clear of the legend
    // and the zoom buttons.
    let r = |k: usize| g["gauge"][k].as_f64().unwrap();
    assert!(r(2) - r(0) > 100.0 && r(3) - r(1) > 20.0, "{g}");
    assert!(
        r(0) >= g["card"][0].as_f64().unwrap()
            && r(2) <= g["card"][2].as_f64().unwrap()
            && r(3) <= g["card"][3].as_f64().unwrap()
            && r(1) >= g["view"][3].as_f64().unwrap(),
        "the gauge sits in the camera card under the picture: {g}"
    );
    assert!(
        r(0) >= g["wrap"][0].as_f64().unwrap()
            && r(3) <= g["wrap"][3].as_f64().unwrap()
            && !overlap(&g["gauge"], &g["tools"])
            && !overlap(&g["gauge"], &g["legend"]),
        "{g}"
    );
    first
}

/// The map: the footprint (ahead of the robot, on the canvas) tinted green when
/// traversable, red when not; returns how many pixels the tint was sampled at.
async fn the_map_tints_the_footprint(c: &fantoccini::Client) -> u64 {
    let tint = wait_js(c, "the footprint tinted", Duration::from_secs(5), TINT).await;
    let (w, h) = (tint["w"].as_f64().unwrap(), tint["h"].as_f64().unwrap());
    let pts: Vec<[f64; 2]> = serde_json::from_value(tint["pts"].clone()).unwrap();
    assert!(
        pts.iter()
            .all(|p| (0.0..=w).contains(&p[0]) && (0.0..=h).contains(&p[1])),
        "the footprint is on the canvas ({w} x {h}): {tint}"
    );
    assert!(
        tint["centre_from_robot"].as_f64().unwrap() < 1.5
            && tint["centre_ahead"].as_f64().unwrap() > 0.1,
        "the footprint is the ground just ahead of the robot: {tint}"
    );
    let n = tint["samples"].as_u64().unwrap();
    let (greener, redder) = (
        tint["greener"].as_u64().unwrap(),
        tint["redder"].as_u64().unwrap(),
    );
    if tint["traversable"] == true {
        assert!(greener * 4 >= n * 3 && redder == 0, "tinted green: {tint}");
    } else {
        assert!(redder * 4 >= n * 3 && greener == 0, "tinted red: {tint}");
    }
    assert_eq!(
        tint["amber"], 0,
        "no amber outline while they agree: {tint}"
    );
    n
}

/// A disagreement, held on the page (the real verdicts filtered out of the socket for a
/// moment): the amber marker on the gauge, the footprint red with an amber outline (`n`
/// samples), on the desktop and on a portrait tablet.
async fn a_disagreement_is_marked_amber(d: &Dashboard, n: u64) {
    let c = &d.c;
    let g = c
        .execute(
            &format!(
                r#"const tr = window.tracksight.traversability, ws = window.tracksight.state.ws;
                   const real = ws.onmessage;
                   ws.onmessage = (ev) => {{ if (!ev.data.includes('"type":"traversability"')) real(ev); }};
                   window.restoreSocket = () => {{ clearInterval(window.feed); ws.onmessage = real; }};
                   const fake = {{ ...tr.last, probability: 0.23, traversable: false, physics: "clear",
                                   physics_failure: null, agree: false, fake: true }};
                   tr.receive(fake);
                   window.feed = setInterval(() => tr.receive(fake), 100);
                   {GAUGE}"#
            ),
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(g["verdict"], "Blocked ahead", "{g}");
    assert_eq!(g["pct"], "23%", "{g}");
    assert_eq!(g["physics"], "physics: clear", "{g}");
    assert_eq!(g["disagree"], true, "the disagree marker is in view: {g}");
    let text = c
        .find(Locator::Id("ahead-disagree"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(text.contains("network and physics disagree"), "{text}");
    let tint = wait_js(c, "the disagreement drawn", Duration::from_secs(5), TINT).await;
    assert!(
        tint["redder"].as_u64().unwrap() * 4 >= n * 3 && tint["amber"].as_u64().unwrap() >= 20,
        "tinted red, outlined amber: {tint}"
    );
    d.screenshot("traversability-disagree.png").await;
    // On a portrait tablet the camera card is narrow: the gauge, marker and all, stays in it,
    // on the map and clear of the zoom buttons under it.
    c.set_window_size(768, 1024).await.unwrap();
    let g = wait_js(
        c,
        "the tablet layout",
        Duration::from_secs(5),
        &format!(
            r#"if (innerWidth > 800) return null;
               const g = (() => {{ {GAUGE} }})();
               return g.disagree ? g : null;"#
        ),
    )
    .await;
    let r = |k: usize| g["gauge"][k].as_f64().unwrap();
    assert!(
        r(0) >= g["card"][0].as_f64().unwrap()
            && r(2) <= g["card"][2].as_f64().unwrap()
            && r(3) <= g["wrap"][3].as_f64().unwrap()
            && !overlap(&g["card"], &g["tools"])
            && !overlap(&g["card"], &g["legend"]),
        "tablet: {g}"
    );
    d.screenshot("traversability-tablet.png").await;
    c.set_window_size(1400, 900).await.unwrap();
}

/// No verdict (grey "no depth"), then a blind one (greyed "can't see ahead"), then the real
/// verdicts let back onto the page.
async fn the_gauge_greys_without_usable_verdicts(d: &Dashboard) {
    let c = &d.c;
    // No verdict at all (the fake stops, the real ones are still kept from the page): the
    // page's own frames grey the gauge to "no depth" once 1.5 s have passed, and drop the tint.
    c.execute("clearInterval(window.feed);", vec![])
        .await
        .unwrap();
    let g = wait_js(
        c,
        "the gauge stale without verdicts",
        Duration::from_secs(10),
        &format!(
            r#"const tr = window.tracksight.traversability;
               if (!tr.stale) return null;
               return {{ silent_ms: performance.now() - tr.at, tinted: !!window.tracksight.map.traversability,
                         ...(() => {{ {GAUGE} }})() }};"#
        ),
    )
    .await;
    assert!(g["silent_ms"].as_f64().unwrap() >= 1500.0, "{g}");
    assert_eq!(g["verdict"], "no depth", "{g}");
    assert_eq!(g["state"], "stale", "{g}");
    assert_eq!(g["tinted"], false, "{g}");
    assert_eq!(g["disagree"], false, "{g}");
    d.screenshot("traversability-stale.png").await;
    // A blind image (pressed against a wall, 3 % of its pixels returned): greyed out, "can't
    // see ahead" with why, no percentage, no tint, even though the network said clear.
    let g = c
        .execute(
            &format!(
                r#"const tr = window.tracksight.traversability;
                   tr.receive({{ ...tr.last, probability: 0.89, traversable: true, agree: true,
                                 returns: 0.03, usable: false, fake: true }});
                   return {{ tinted: !!window.tracksight.map.traversability, ...(() => {{ {GAUGE} }})() }};"#
            ),
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(g["state"], "unusable", "{g}");
    assert_eq!(g["verdict"], "Can't see ahead", "{g}");
    assert_eq!(g["pct"], "—", "{g}");
    assert!(
        g["physics"]
            .as_str()
            .unwrap()
            .starts_with("depth image unusable: 3 % of it returned"),
        "{g}"
    );
    assert_eq!(g["tinted"], false, "{g}");
    d.screenshot("traversability-blind.png").await;
    c.execute("window.restoreSocket();", vec![]).await.unwrap();
    wait_js(
        c,
        "the real verdicts back",
        Duration::from_secs(5),
        r#"const tr = window.tracksight.traversability;
           return !tr.stale && !tr.last.fake ? true : null;"#,
    )
    .await;
}

/// Stale: judged as of 1 s after the last verdict it still shows it; as of 2 s it shows
/// "no depth", grey, and the map drops the tint (the next frame shows the present again).
/// Returns the gauge as of 1 s.
async fn stale_judged_at_one_and_two_seconds(c: &fantoccini::Client) -> serde_json::Value {
    let v = c
        .execute(
            &format!(
                r#"const tr = window.tracksight.traversability;
                   const look = (now) => {{ tr.update(now);
                     return {{ stale: tr.stale, tinted: !!window.tracksight.map.traversability, ...(() => {{ {GAUGE} }})() }}; }};
                   const r = {{ at_1s: look(tr.at + 1000), at_2s: look(tr.at + 2000) }};
                   tr.update();
                   return r;"#
            ),
            vec![],
        )
        .await
        .unwrap();
    let (fresh, stale) = (&v["at_1s"], &v["at_2s"]);
    assert!(fresh["stale"] == false && fresh["tinted"] == true, "{v}");
    assert_ne!(fresh["verdict"], "no depth", "{v}");
    assert!(stale["stale"] == true && stale["tinted"] == false, "{v}");
    assert_eq!(stale["verdict"], "no depth", "{v}");
    assert_eq!(stale["state"], "stale", "{v}");
    assert_eq!(stale["pct"], "—", "{v}");
    assert_eq!(stale["disagree"], false, "{v}");
    fresh.clone()
}
