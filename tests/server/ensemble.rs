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

/// One verdict per moment, on the wire: driving into the road barrier and then pressing
/// against it, every prediction's `call` and the alert sent with it agree (the banner and
/// the rumble show what the card and the map show), and a failure once called is never
/// followed by `ok` within a second of safe futures.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_card_the_banner_and_the_rumble_share_one_verdict_with_hysteresis() {
    let server = Server::start(ServeArgs {
        ensemble: Some(8),
        ..facing_barrier(6.3)
    })
    .await;
    let mut c = Client::connect(&server).await;
    c.take_control().await;
    let mut seq = 0;
    // (server time, call's verdict, clearing) per prediction, and the alert that follows it.
    let mut calls: Vec<(f64, String, bool)> = Vec::new();
    let mut pending: Option<Value> = None;
    let mut pairs = 0;
    let from = std::time::Instant::now();
    crate::util::hold(
        &mut c,
        (0.3, 0.0),
        &mut seq,
        30 * S,
        "6 s against the barrier",
        |m| {
            if m["type"] == "prediction" && m["call"].is_object() {
                pending = Some(m.clone());
            } else if m["type"] == "alert" {
                if let Some(p) = pending.take() {
                    let call = &p["call"];
                    let verdict = call["verdict"].as_str().unwrap().to_string();
                    let failing = !matches!(verdict.as_str(), "ok" | "unknown");
                    assert_eq!(m["level"].as_f64().unwrap() > 0.0, failing, "{p}\n{m}");
                    if failing {
                        assert_eq!(m["kind"].as_str(), Some(verdict.as_str()), "{p}\n{m}");
                        assert_eq!(m["time_to_failure"], call["time_to_failure"], "{m}");
                    }
                    calls.push((p["t"].as_f64().unwrap(), verdict, call["clearing"] == true));
                    pairs += 1;
                }
            }
            from.elapsed() > 6 * S
        },
    )
    .await;
    assert!(pairs > 20, "{pairs} predictions in 6 s");
    assert!(
        calls.iter().any(|(_, v, _)| v == "collision"),
        "the barrier is called: {calls:?}"
    );
    // A failing call turns ok only after a second of clearing.
    let mut failing_until: Option<f64> = None;
    for (t, v, clearing) in &calls {
        let failing = !matches!(v.as_str(), "ok" | "unknown");
        if failing && !clearing {
            failing_until = Some(*t);
        }
        if v == "ok" {
            if let Some(last) = failing_until.take() {
                assert!(
                    t - last >= 1.0,
                    "ok {:.2} s after a failure: {calls:?}",
                    t - last
                );
            }
        }
    }
    server.stop().await.unwrap();
}

/// A point turn on asphalt (issue 43, item 4: "STUCK predicted in 100 % of futures" while
/// the encoders read the commanded 0.9 rad/s): the telemetry's ground motion, from the
/// poses, shows what the robot really does (a skid-steer slips: well under the encoders'
/// rate, well over the stuck rule's quarter of it), and no prediction's call says `stuck`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_point_turn_on_asphalt_is_measured_over_the_ground_and_never_called_stuck() {
    let server = Server::start(ServeArgs {
        terrain: Some("pad-asphalt".into()),
        start: Some("3.5,3.5,0".parse().unwrap()),
        ensemble: Some(8),
        ..Default::default()
    })
    .await;
    let mut c = Client::connect(&server).await;
    c.take_control().await;
    let mut seq = 0;
    let from = std::time::Instant::now();
    let (mut calls, mut nominal_stuck) = (0, 0);
    let mut rates: Vec<(f64, f64)> = Vec::new();
    crate::util::hold(
        &mut c,
        (0.0, 0.9),
        &mut seq,
        30 * S,
        "5 s of turning",
        |m| {
            if m["type"] == "telemetry" && from.elapsed() > 2 * S {
                if let (Some(enc), Some(ground)) =
                    (m["twist"]["w"].as_f64(), m["ground"]["w"].as_f64())
                {
                    rates.push((enc, ground));
                }
            }
            if m["type"] == "prediction" && from.elapsed() > 2 * S && m["call"].is_object() {
                calls += 1;
                nominal_stuck += (m["verdict"] == "stuck") as usize;
                assert_ne!(m["call"]["verdict"], "stuck", "{}", m["call"]);
            }
            from.elapsed() > 5 * S
        },
    )
    .await;
    assert!(
        calls > 10 && rates.len() > 30,
        "{calls} predictions, {} telemetry",
        rates.len()
    );
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let enc = median(rates.iter().map(|r| r.0).collect());
    let ground = median(rates.iter().map(|r| r.1).collect());
    assert!(
        (enc - 0.9).abs() < 0.1,
        "the encoders read the command: {enc}"
    );
    assert!(
        ground > 0.25 * 0.9 && ground < 0.8 * enc,
        "over the ground {ground} rad/s"
    );
    eprintln!(
        "point turn on asphalt: encoders {enc:.2} rad/s, ground {ground:.2} rad/s; {calls} calls, none stuck (the nominal future said stuck in {nominal_stuck})"
    );
    server.stop().await.unwrap();
}
