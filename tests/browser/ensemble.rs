//! The envelope of the futures: holding W toward the road barrier, the map draws the band
//! of where the futures go (shading to red where they fail), the Prediction card says how
//! many futures fail and the alert how likely the failure is.
//! Picture: tests/artifacts/ensemble.png.

use super::layout_stress::{audit_into, viewport, SIZES};
use super::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_draws_the_envelope_and_says_how_likely_the_failure_is() {
    let d = Dashboard::open(tracksight::config::ServeArgs {
        ensemble: Some(32),
        ..facing_barrier(5.6)
    })
    .await;
    let c = &d.c;
    d.take_control().await;
    d.keys(keys().then(KeyAction::Down { value: 'w' }).then(hold(300)))
        .await;
    let shown = wait_js(
        c,
        "the alert with its odds and the futures' count",
        Duration::from_secs(20),
        r#"const a = document.getElementById("alert");
           const f = document.getElementById("pred-futures");
           const p = window.tracksight.state.prediction;
           if (a.hidden || !a.textContent.includes("% of futures") || !p || !p.ensemble) return null;
           return { alert: a.textContent, futures: f.textContent, safe: f.dataset.safe,
                    share: p.ensemble.failure_share, n: p.ensemble.n, band: p.ensemble.envelope.length };"#,
    )
    .await;
    d.screenshot("ensemble.png").await;
    d.keys(keys().then(KeyAction::Up { value: 'w' })).await;
    eprintln!("ensemble on the dashboard: {shown}");
    let share = shown["share"].as_f64().unwrap();
    let pct = format!("{} % of futures", (share * 100.0).round());
    assert!(shown["alert"].as_str().unwrap().contains(&pct), "{shown}");
    let n = shown["n"].as_u64().unwrap();
    let futures = shown["futures"].as_str().unwrap();
    assert!(
        futures.starts_with(&format!("{n} simulated futures"))
            || futures.starts_with(&format!("{n} of 32 simulated futures")),
        "{shown}"
    );
    assert_eq!(shown["safe"], "false", "{shown}");
    assert!(shown["band"].as_u64().unwrap() >= 3, "{shown}");
    d.close().await;
}

/// Starts sampling, after every `alert` (the server sends it right after its prediction),
/// what the Prediction card, the banner and the map (its path's colour, none when the
/// failure is now and there is no path to draw, and its red tint) say of that prediction,
/// once the map has drawn it (two frames on): `window.__views`, a list of {t, card, text,
/// banner, alert, path, tint, stale, w (the viewport's width)}; a sample whose prediction was replaced in those frames is
/// skipped. Every prediction's call and every alert's kind, as sent, go to `window.__calls`.
async fn sample_views(c: &fantoccini::Client) {
    c.execute(
        r#"window.__views = [];
           window.__calls = [];
           const ws = window.tracksight.state.ws;
           ws.addEventListener("message", (ev) => {
             if (typeof ev.data !== "string") return;
             // Every call and alert as sent, whatever the frames do.
             if (ev.data.includes('"type":"prediction"')) {
               const m = JSON.parse(ev.data);
               window.__calls.push(m.call ? m.call.verdict : m.verdict);
             } else if (ev.data.includes('"type":"alert"')) {
               window.__calls.push(JSON.parse(ev.data).kind || "none");
             }
             if (!ev.data.includes('"type":"alert"')) return;
             const p = window.tracksight.state.prediction;
             requestAnimationFrame(() => requestAnimationFrame(() => {
               if (window.tracksight.state.prediction !== p) return;
               const a = document.getElementById("alert");
               const card = document.getElementById("pred-verdict");
               window.__views.push({ t: p && p.t, card: card.dataset.verdict, text: card.textContent,
                 banner: a.hidden ? "none" : a.dataset.kind, alert: a.hidden ? "" : a.textContent,
                 path: document.getElementById("map").dataset.path,
                 tint: document.getElementById("map-wrap").dataset.alert,
                 stale: !!window.tracksight.map.predictionStale, w: innerWidth });
             }));
           });"#,
        vec![],
    )
    .await
    .unwrap();
}

/// The views were sampled at each of the three screen sizes (issue 43: every size).
fn sampled_at_every_size(views: &[serde_json::Value]) {
    for (w, _) in SIZES {
        assert!(
            views.iter().any(|v| v["w"] == w),
            "no sample at width {w}: {views:?}"
        );
    }
}

async fn views(c: &fantoccini::Client) -> Vec<serde_json::Value> {
    let v = c.execute("return window.__views;", vec![]).await.unwrap();
    serde_json::from_value(v).unwrap()
}

/// Item 4 of issue 43: stopped against the barrier the card said "safe for 3 s" beside
/// "50 % fail" and the map's IN CONTACT, and the verdict flipped about once a second. Now
/// every sample of the card, the banner and the path agrees on whether a failure is
/// called, and the verdict changes seldom while the robot stays pressed to the barrier, at
/// a laptop's, a tablet's and a phone's size, where the alert is never covered.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_card_the_banner_and_the_path_say_one_verdict_against_the_barrier() {
    let d = Dashboard::open(tracksight::config::ServeArgs {
        ensemble: Some(32),
        ..facing_barrier(6.3)
    })
    .await;
    let c = &d.c;
    d.take_control().await;
    sample_views(c).await;
    d.keys(keys().then(KeyAction::Down { value: 'w' })).await;
    wait_text_for(c, "alert", "the contact", Duration::from_secs(30), |t| {
        t.contains("IN CONTACT")
    })
    .await;
    // Pressed to the barrier for six seconds, two at each screen size.
    let pressed_from = views(c).await.len();
    let mut wrong = vec![];
    for (w, h) in SIZES {
        viewport(c, w, h).await;
        let picture = format!("verdict-barrier-{w}x{h}.png");
        audit_into(
            c,
            (w, h),
            "pressed to the barrier",
            &["#alert"],
            &picture,
            &mut wrong,
        )
        .await;
        tokio::time::sleep(Duration::from_secs(2)).await; // the samples are of this span
    }
    d.keys(keys().then(KeyAction::Up { value: 'w' })).await;
    let all = views(c).await;
    assert!(wrong.is_empty(), "the alert covered or clipped: {wrong:#?}");
    sampled_at_every_size(&all[pressed_from..]);
    // Under load some samples are skipped (the next prediction came within two frames).
    assert!(all.len() >= 10, "too few samples: {}", all.len());
    let mut disagree = Vec::new();
    // A prediction gone stale (none newer for 600 ms, as a loaded machine does) is greyed
    // on the map and out of the banner until the card withdraws it: not one moment's verdict.
    for v in all
        .iter()
        .filter(|v| v["path"] != "stale" && v["stale"] != true)
    {
        let card = v["card"] == "fail";
        let banner = v["banner"] != "none";
        let tint = v["tint"] != "none";
        let path = v["path"] == "fail" || (v["path"] == "none" && card);
        if card != banner || card != tint || card != path {
            disagree.push(v.clone());
        }
    }
    assert!(disagree.is_empty(), "views disagree: {disagree:?}");
    let pressed = &all[pressed_from..];
    let changes = pressed
        .windows(2)
        .filter(|w| w[0]["card"] != w[1]["card"])
        .count();
    eprintln!(
        "one verdict: {} samples, {} pressed, {changes} changes of verdict while pressed; last {}",
        all.len(),
        pressed.len(),
        pressed.last().map_or(String::new(), |v| v.to_string())
    );
    assert!(changes <= 2, "the verdict flips while pressed: {pressed:?}");
    d.close().await;
}

/// Item 4 of issue 43: pivoting in place on asphalt raised "STUCK predicted in 1.1 s in
/// 100 % of futures" while the robot turned as commanded. Now no view says stuck, at any of
/// the three screen sizes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_point_turn_that_goes_as_commanded_is_never_called_stuck() {
    let d = Dashboard::open(tracksight::config::ServeArgs {
        ensemble: Some(32),
        terrain: Some("pad-asphalt".into()),
        start: Some("3.5,3.5,0".parse().unwrap()),
        ..Default::default()
    })
    .await;
    let c = &d.c;
    d.take_control().await;
    sample_views(c).await;
    d.keys(keys().then(KeyAction::Down { value: 'a' })).await;
    // Turning over the ground as commanded, for four seconds.
    wait_js(
        c,
        "the robot turning over the ground",
        Duration::from_secs(10),
        r#"const g = window.tracksight.state.telemetry.ground;
           return g && g.w > 0.3 ? true : null;"#,
    )
    .await;
    // Four and a half seconds of turning, a third at each screen size.
    let turning_from = views(c).await.len();
    for (w, h) in SIZES {
        viewport(c, w, h).await;
        tokio::time::sleep(Duration::from_millis(1500)).await; // the samples are of this span
    }
    d.keys(keys().then(KeyAction::Up { value: 'a' })).await;
    let all = views(c).await;
    sampled_at_every_size(&all[turning_from..]);
    let calls: Vec<String> =
        serde_json::from_value(c.execute("return window.__calls;", vec![]).await.unwrap()).unwrap();
    assert!(calls.len() >= 20, "too few predictions: {calls:?}");
    assert!(
        !calls.iter().any(|k| k == "stuck"),
        "stuck sent on a point turn: {calls:?}"
    );
    let stuck: Vec<_> = all
        .iter()
        .filter(|v| {
            let said = format!("{} {} {}", v["text"], v["alert"], v["banner"]).to_lowercase();
            said.contains("stuck")
        })
        .collect();
    eprintln!(
        "point turn: {} predictions and alerts, {} drawn samples, {} say stuck",
        calls.len(),
        all.len(),
        stuck.len()
    );
    assert!(stuck.is_empty(), "stuck called on a point turn: {stuck:?}");
    d.close().await;
}
