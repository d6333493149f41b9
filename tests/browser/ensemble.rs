//! The envelope of the futures: holding W toward the road barrier, the map draws the band
//! of where the futures go (shading to red where they fail), the Prediction card says how
//! many futures fail and the alert how likely the failure is.
//! Picture: tests/artifacts/ensemble.png.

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
