//! The ensemble on the wire: every prediction of a moving robot carries its futures (how
//! many, the share that fail, the envelope), the alert says how likely the failure is, and
//! `--ensemble 1` is one line with no envelope.

use super::*;

/// Holds `cmd` until a prediction of it carries an ensemble (or, with `none`, one without).
async fn prediction_of(server: &Server, v: f64, w: f64) -> Value {
    let mut c = Client::connect(server).await;
    c.take_control().await;
    let mut seq = 0;
    crate::util::hold(
        &mut c,
        (v, w),
        &mut seq,
        30 * S,
        "a prediction of the command",
        |m| {
            m["type"] == "prediction"
                && m["cmd"]["v"].as_f64() == Some(v)
                && m["trajectory"].as_array().is_some_and(|t| t.len() > 1)
        },
    )
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn predictions_carry_the_futures_and_how_many_fail() {
    // Facing the road barrier: every future hits it.
    let server = Server::start(ServeArgs {
        ensemble: Some(32),
        ..facing_barrier(6.3)
    })
    .await;
    let p = prediction_of(&server, 0.5, 0.0).await;
    let e = &p["ensemble"];
    let n = e["n"].as_u64().expect("an ensemble");
    assert!((8..=32).contains(&n) && e["requested"] == 32, "{e}");
    assert_eq!(p["verdict"], "collision");
    assert!(e["failure_share"].as_f64().unwrap() > 0.9, "{e}");
    assert_eq!(e["kind"], "collision");
    assert_eq!(e["safe"], false);
    let env = e["envelope"].as_array().unwrap();
    assert!(env.len() >= 5, "{e}");
    for k in [
        "t", "x", "y", "yaw", "left", "right", "ahead", "behind", "failed",
    ] {
        assert!(env[0][k].is_number(), "{k} in {}", env[0]);
    }
    server.stop().await.unwrap();

    // Along the open road: none fails, the band reaches the horizon.
    let server = Server::start(ServeArgs {
        terrain: Some("disaster-site".into()),
        start: Some(tracksight::geom::PlanarPose {
            x: 2.0,
            y: 5.5,
            yaw: 0.0,
        }),
        ensemble: Some(32),
        ..ServeArgs::default()
    })
    .await;
    let p = prediction_of(&server, 0.4, 0.0).await;
    let e = &p["ensemble"];
    assert_eq!(p["verdict"], "ok");
    assert_eq!(e["failure_share"], 0.0, "{e}");
    assert_eq!(e["safe"], true, "{e}");
    let last = e["envelope"].as_array().unwrap().last().unwrap().clone();
    assert!((last["t"].as_f64().unwrap() - 3.0).abs() < 1e-6, "{last}");
    assert!(last["left"].as_f64().unwrap() >= 0.0 && last["right"].as_f64().unwrap() <= 0.0);
    server.stop().await.unwrap();

    // One future: one line, no envelope.
    let server = Server::start(ServeArgs {
        terrain: Some("flat".into()),
        ensemble: Some(1),
        ..ServeArgs::default()
    })
    .await;
    let p = prediction_of(&server, 0.4, 0.0).await;
    assert_eq!(p["ensemble"], Value::Null);
    server.stop().await.unwrap();
}
