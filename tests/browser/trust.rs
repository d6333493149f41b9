//! The trust figure on the Prediction card: before any prediction has been checked it says
//! so; driving a robot that is not the predictor's model (`--sim-robot`, tracks that turn
//! far less) it turns amber and says the model does not match and to calibrate.
//! Picture: tests/artifacts/trust-mismatch.png.

use super::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_prediction_card_says_how_far_to_trust_predictions_and_when_to_calibrate() {
    let dir = tempfile::tempdir().unwrap();
    let stiff = dir.path().join("stiff.json");
    let mut r: serde_json::Value =
        serde_json::from_str(tracksight::robot::DEFAULT_ROBOT_JSON).unwrap();
    r["tracks"]["separation_m"] = 0.10.into();
    std::fs::write(&stiff, r.to_string()).unwrap();
    let d = Dashboard::open(tracksight::config::ServeArgs {
        sim_robot: Some(stiff.to_str().unwrap().into()),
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
        d.keys(
            keys()
                .then(KeyAction::Down { value: a })
                .then(KeyAction::Down { value: b })
                .then(hold(3500))
                .then(KeyAction::Up { value: a })
                .then(KeyAction::Up { value: b }),
        )
        .await;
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
