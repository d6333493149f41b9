//! The trust figure on the Prediction card: before any prediction has been checked it says
//! so; driving a robot that is not the predictor's model (`--sim-robot`, tracks that turn
//! far less) with the model as it is (`--adapt off`), it turns amber and says the model
//! does not match and to calibrate. With online adaptation the card says what it learnt.
//! Pictures: tests/artifacts/trust-mismatch.png, tests/artifacts/adapted.png.

use super::*;

/// A robot description in `dir` whose tracks turn about 45 % of what they are told.
fn stiff_robot(dir: &std::path::Path) -> String {
    let stiff = dir.join("stiff.json");
    let mut r: serde_json::Value =
        serde_json::from_str(tracksight::robot::DEFAULT_ROBOT_JSON).unwrap();
    r["tracks"]["separation_m"] = 0.10.into();
    std::fs::write(&stiff, r.to_string()).unwrap();
    stiff.to_str().unwrap().into()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_prediction_card_says_how_far_to_trust_predictions_and_when_to_calibrate() {
    let dir = tempfile::tempdir().unwrap();
    let d = Dashboard::open(tracksight::config::ServeArgs {
        sim_robot: Some(stiff_robot(dir.path())),
        adapt: Some(false),
        ..flat()
    })
    .await;
    let c = &d.c;
    wait_text(c, "pred-trust", "the figure not measured yet", |t| {
        t.contains("not yet measured")
    })
    .await;
    d.take_control().await;
    // Arcs out and back, as an operator manoeuvres (W+A, then S+D retraces it).
    for (a, b) in [('w', 'a'), ('s', 'd'), ('w', 'd'), ('s', 'a')] {
        d.hold_keys(&[a, b], 3500).await;
    }
    let shown = wait_js(
        c,
        "the trust figure in amber",
        Duration::from_secs(20),
        r#"const el = document.getElementById("pred-trust");
           if (el.dataset.trust !== "mismatch") return null;
           return { text: el.textContent, title: el.title, colour: getComputedStyle(el).color };"#,
    )
    .await;
    c.execute(
        r#"document.getElementById("prediction-card").scrollIntoView({block: "center"});"#,
        vec![],
    )
    .await
    .unwrap();
    d.screenshot("trust-mismatch.png").await;
    let text = shown["text"].as_str().unwrap();
    assert!(
        text.starts_with("3 s predictions land within ")
            && text.ends_with("the model does not match this robot; calibrate"),
        "{shown}"
    );
    // Amber (--warn, #f2b63c), not the card's grey.
    assert_eq!(shown["colour"], "rgb(242, 182, 60)", "{shown}");
    assert!(
        shown["title"]
            .as_str()
            .unwrap()
            .contains("tracksight calibrate"),
        "{shown}"
    );
    // The figure the page shows is the server's.
    let p95 = c
        .execute(
            "return window.tracksight.state.prediction.trust.errors.p95_3s_m;",
            vec![],
        )
        .await
        .unwrap()
        .as_f64()
        .unwrap();
    assert!(p95 > 0.2, "{p95}");
    d.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_prediction_card_says_what_adaptation_learnt_of_the_robot() {
    let dir = tempfile::tempdir().unwrap();
    let d = Dashboard::open(tracksight::config::ServeArgs {
        sim_robot: Some(stiff_robot(dir.path())),
        ..flat()
    })
    .await;
    let c = &d.c;
    wait_js(
        c,
        "the adaptation line learning",
        Duration::from_secs(20),
        r#"const el = document.getElementById("pred-adapted");
           return el.dataset.adapted === "learning" && !el.hidden ? el.textContent : null;"#,
    )
    .await;
    d.take_control().await;
    // Turns on the spot, one way then the other.
    for k in ['a', 'd', 'a'] {
        d.hold_keys(&[k], 3500).await;
    }
    let shown = wait_js(
        c,
        "the adaptation line saying what it learnt",
        Duration::from_secs(20),
        r#"const el = document.getElementById("pred-adapted");
           if (el.dataset.adapted !== "ready" || el.hidden) return null;
           const a = window.tracksight.state.prediction.adapted;
           return { text: el.textContent, title: el.title, ratio: a.turn_ratio };"#,
    )
    .await;
    c.execute(
        r#"document.getElementById("prediction-card").scrollIntoView({block: "center"});"#,
        vec![],
    )
    .await
    .unwrap();
    d.screenshot("adapted.png").await;
    eprintln!("{shown}");
    let text = shown["text"].as_str().unwrap();
    let pct = (shown["ratio"].as_f64().unwrap() * 100.0).round();
    assert!((10.0..75.0).contains(&pct), "{shown}");
    // The page says the server's figure, in words.
    assert!(
        text.starts_with(&format!(
            "adapted to this robot: turns at {pct} % of the commanded rate on "
        )),
        "{shown}"
    );
    assert!(
        shown["title"].as_str().unwrap().contains("turns and"),
        "{shown}"
    );
    d.close().await;
}
