//! The traversability network live (seed 4.6.4): the server judges every depth image the
//! embedded robot's camera takes and says, beside physics, whether the metre ahead is
//! clear; in the open and right before the disaster site's road barrier the shipped
//! network and physics say what the ground is, and agree.

use super::*;

/// The next `n` `traversability` messages (and the robot's pose from telemetry).
async fn verdicts(c: &mut Client, n: usize) -> (Vec<Value>, (f64, f64)) {
    let mut out = Vec::new();
    let mut at = None;
    let deadline = Instant::now() + 20 * S;
    while out.len() < n {
        assert!(
            Instant::now() < deadline,
            "{} of {n} traversability messages",
            out.len()
        );
        let m = c.next_or_close(5 * S).await.expect("socket stays open");
        match m["type"].as_str() {
            Some("traversability") => out.push(m),
            Some("telemetry") => at = Some(pose_xy(&m)),
            _ => {}
        }
    }
    (out, at.expect("telemetry came"))
}

fn share(v: &[Value], f: impl Fn(&Value) -> bool) -> f64 {
    v.iter().filter(|m| f(m)).count() as f64 / v.len() as f64
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_network_says_clear_in_the_open_and_blocked_at_the_barrier_as_physics_does() {
    // 4.4 m short of the barrier's face: the metre ahead is open road.
    let server = Server::start(facing_barrier(3.0)).await;
    let mut c = Client::connect(&server).await;
    let (open, (x, y)) = verdicts(&mut c, 12).await;
    server.stop().await.unwrap();
    eprintln!("open: {}", open[open.len() - 1]);
    assert!(
        share(&open, |m| m["traversable"] == true) >= 0.8,
        "{open:?}"
    );
    assert!(share(&open, |m| m["physics"] == "clear") >= 0.8, "{open:?}");
    assert!(share(&open, |m| m["agree"] == true) >= 0.8, "{open:?}");
    let last = &open[open.len() - 1];
    let p = last["probability"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&p));
    assert_eq!(
        last["traversable"],
        p >= last["threshold"].as_f64().unwrap()
    );
    assert!(last["frames"].as_u64().unwrap() >= 12);
    assert!(last["inference_ms"].as_f64().unwrap() < 100.0, "{last}");
    // The footprint reaches a metre past the robot's front, heading north from (x, y).
    let fp = last["footprint"].as_array().unwrap();
    let front = fp[2][1].as_f64().unwrap().max(fp[3][1].as_f64().unwrap());
    assert!(
        (front - (y + 0.205 + 1.0)).abs() < 0.1,
        "front {front} from y {y}"
    );
    assert!((fp[0][0].as_f64().unwrap() - x).abs() < 0.3);

    // 0.9 m from the robot's front to the barrier's face: blocked, and physics agrees.
    let server = Server::start(facing_barrier(6.3)).await;
    let mut c = Client::connect(&server).await;
    let (near, _) = verdicts(&mut c, 12).await;
    server.stop().await.unwrap();
    eprintln!("near: {}", near[near.len() - 1]);
    assert!(
        share(&near, |m| m["traversable"] == false) >= 0.8,
        "{near:?}"
    );
    assert!(
        share(&near, |m| m["physics"] == "blocked") >= 0.8,
        "{near:?}"
    );
    assert!(share(&near, |m| m["agree"] == true) >= 0.8, "{near:?}");
    assert!(near
        .iter()
        .all(|m| m["physics"] != "blocked" || m["physics_failure"].is_string()));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_the_network_off_nothing_is_judged_and_a_bad_model_is_refused() {
    let server = Server::start(ServeArgs {
        traversability_model: Some("off".into()),
        ..facing_barrier(3.0)
    })
    .await;
    let mut c = Client::connect(&server).await;
    // Two seconds of telemetry (20 depth frames' worth): no verdict among them.
    let mut telemetry = 0;
    while telemetry < 20 {
        let m = c.next_or_close(5 * S).await.expect("socket stays open");
        assert_ne!(m["type"], "traversability", "{m}");
        telemetry += (m["type"] == "telemetry") as usize;
    }
    server.stop().await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.tsnn");
    std::fs::write(&bad, b"TSNN1\n{\"arch\": 3}\n").unwrap();
    let Err(e) = (ServeArgs {
        traversability_model: Some(bad.display().to_string()),
        ..Default::default()
    })
    .check() else {
        panic!("a broken model is refused")
    };
    assert!(e.to_string().contains("--traversability-model"), "{e}");
    assert!(e.to_string().contains("model header"), "{e}");
}
