//! Driving over /ws: the deadman, bad messages, one controller, the token, fuzzing, predictions and assist.

use super::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn drives_at_the_commanded_speed_and_stops_on_the_deadman() {
    let server = Server::flat().await;
    drives_at_speed_and_stops_on_the_deadman(&server).await;
    server.stop().await.expect("clean shutdown");
}

/// The drive test every robot link must pass (the embedded robot here; `sim-robot` over
/// robot-ws in `bridge`): 0.3 m/s for 2 s covers 0.6 m, and silence stops it by the deadman.
pub(crate) async fn drives_at_speed_and_stops_on_the_deadman(server: &Server) {
    let mut c = Client::connect(server).await;
    let hello = c.wait_for(S, "hello", |v| v["type"] == "hello").await;
    assert_eq!(hello["protocol"], 1);
    assert_eq!(hello["role"], "viewer");
    assert_eq!(hello["robot"]["name"], "STORM");
    assert_eq!(hello["terrain"]["name"], "flat");
    assert_eq!(hello["deadman_ms"], 300);
    c.live_telemetry().await;
    c.take_control().await;
    let t0 = c.telemetry().await;
    let (x0, y0) = pose_xy(&t0);

    // 0.3 m/s for 2 s, a command every 50 ms, reading telemetry as it comes.
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let start = Instant::now();
    let mut seq = 0;
    let mut predictions_while_driving = 0;
    while start.elapsed() < Duration::from_secs(2) {
        tokio::select! {
            _ = tick.tick() => {
                seq += 1;
                c.send(json!({"type": "cmd", "v": 0.3, "w": 0.0, "seq": seq})).await;
            }
            m = c.next_or_close(S) => {
                let v = m.expect("socket stays open");
                if v["type"] == "prediction" && v["cmd"]["v"] == 0.3 {
                    // Flat ground ahead: never a failure. A prediction that overran its budget on a
                    // busy machine says `unknown`, which is allowed (never a false `ok`).
                    assert!(v["verdict"] == "ok" || v["verdict"] == "unknown", "flat ground ahead: {v}");
                    predictions_while_driving += 1;
                }
            }
        }
    }
    // 10 Hz while the robot moves: 20 in 2 s on a quiet machine with a release build; this
    // asks for 7 Hz, as CI runs a debug build beside Chromium.
    assert!(
        predictions_while_driving >= 14,
        "{predictions_while_driving} predictions in 2 s of driving"
    );
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0, "seq": seq + 1}))
        .await;
    let during = c.telemetry.clone().expect("telemetry while driving");
    assert_eq!(during["cmd"]["v"], 0.3, "{during}");
    assert_eq!(during["cmd_source"], "operator");
    assert!(
        (during["twist"]["v"].as_f64().unwrap() - 0.3).abs() < 0.05,
        "encoders read {during}"
    );
    // Wait until the robot stands still, then measure.
    let stopped = c
        .wait_for(2 * S, "robot stopped", |v| {
            v["type"] == "telemetry"
                && v["cmd"]["v"] == 0.0
                && v["twist"]["v"].as_f64().unwrap().abs() < 0.03
        })
        .await;
    tokio::time::sleep(Duration::from_millis(200)).await; // let the last motion settle
    let stopped = {
        c.telemetry().await;
        c.telemetry.clone().unwrap_or(stopped)
    };
    let (x1, y1) = pose_xy(&stopped);
    let advanced = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt();
    assert!(
        (advanced - 0.6).abs() < 0.12,
        "advanced {advanced:.3} m, expected 0.6 m within 20 %"
    );
    assert!((x1 - x0) > 0.45, "went along +x (yaw 0): {x0} -> {x1}");

    // Drive again, then go silent: the deadman must stop it.
    for k in 0..10 {
        c.send(json!({"type": "cmd", "v": 0.3, "w": 0.2, "seq": 100 + k}))
            .await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let silent_from = Instant::now();
    c.wait_for(S, "the last command in force", |v| {
        v["type"] == "telemetry" && v["cmd_seq"] == 109 && v["cmd"]["v"] == 0.3
    })
    .await;
    let mut saw_moving_cmd_after_silence = false;
    let stop = loop {
        let v = c.telemetry().await;
        if v["cmd"]["v"] == 0.0 {
            break v;
        }
        saw_moving_cmd_after_silence |= silent_from.elapsed() > Duration::from_millis(100);
        assert!(
            silent_from.elapsed() < 2 * S,
            "deadman never stopped the robot"
        );
    };
    let waited = silent_from.elapsed();
    assert_eq!(stop["cmd_source"], "deadman", "{stop}");
    // Deadman 300 ms + one telemetry period (33 ms) + one control tick (20 ms), with 60 ms
    // for a busy 2-core machine.
    assert!(
        waited <= Duration::from_millis(300 + 33 + 20 + 60),
        "stop came {waited:?} after the last command"
    );
    assert!(
        saw_moving_cmd_after_silence,
        "the command stayed in force until the deadman (held {waited:?})"
    );
    let still = c
        .wait_for(S, "robot at rest", |v| {
            v["type"] == "telemetry"
                && v["twist"]["v"].as_f64().unwrap().abs() < 0.03
                && v["twist"]["w"].as_f64().unwrap().abs() < 0.05
        })
        .await;
    assert_eq!(still["cmd"]["v"], 0.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_messages_get_errors_and_change_nothing() {
    let server = Server::flat().await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;

    c.send_text("{not json".into()).await.unwrap();
    c.error("bad_json").await;
    c.send(json!([1, 2, 3])).await;
    c.error("bad_message").await;
    c.send(json!({"v": 1.0})).await;
    c.error("bad_message").await;
    c.send(json!({"type": "fly", "altitude": 3})).await;
    let e = c.error("unknown_type").await;
    assert!(
        e["message"].as_str().unwrap().contains("cmd"),
        "lists the known types: {e}"
    );
    // Commands before taking control are refused.
    c.send(json!({"type": "cmd", "v": 0.5, "w": 0.0})).await;
    c.error("not_in_control").await;
    c.take_control().await;
    c.send(json!({"type": "cmd", "v": "fast", "w": 0.0})).await;
    c.error("bad_field").await;
    c.send(json!({"type": "cmd", "v": 0.1})).await;
    c.error("bad_field").await;
    c.send(json!({"type": "cmd", "v": 0.1, "w": 0.0, "boost": true}))
        .await;
    c.error("bad_field").await;
    c.send(json!({"type": "mode", "mode": "warp"})).await;
    c.error("bad_field").await;
    // Oversized: an error, and the connection stays usable.
    c.send_text(format!(
        "{{\"type\":\"cmd\",\"pad\":\"{}\"}}",
        "x".repeat(100_000)
    ))
    .await
    .unwrap();
    c.error("too_large").await;
    // Out-of-range commands are clamped to the robot's limits, never forwarded as is;
    // absurd ones (beyond 10 times the limits: wrong units, a broken axis) are refused.
    c.send(json!({"type": "cmd", "v": 1e6, "w": -50.0, "seq": 6}))
        .await;
    c.error("bad_field").await;
    c.send(json!({"type": "cmd", "v": 3.0, "w": -5.0, "seq": 7}))
        .await;
    let t = c
        .wait_for(S, "clamped command", |v| {
            v["type"] == "telemetry" && v["cmd_seq"] == 7
        })
        .await;
    assert_eq!(t["cmd"]["v"], 1.0, "{t}");
    assert_eq!(t["cmd"]["w"], -1.0, "{t}");
    assert_eq!(t["cmd_requested"]["v"], 3.0);
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0, "seq": 8}))
        .await;

    // A frame over the socket's limit closes the connection with 1009 (or drops it).
    let mut big = Client::connect(&server).await;
    let _ = big.send_text("y".repeat(2 << 20)).await;
    let closed = loop {
        match big.next_or_close(2 * S).await {
            Ok(_) => continue,
            Err(code) => break code,
        }
    };
    assert!(
        closed.is_none() || closed == Some(1009),
        "closed with {closed:?}"
    );

    // The server and the first session are still fine.
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0, "seq": 9}))
        .await;
    c.wait_for(S, "telemetry after bad input", |v| {
        v["type"] == "telemetry" && v["cmd_seq"] == 9
    })
    .await;
    let (status, body) = get(server.addr, "/api/health").await;
    assert_eq!(status, 200, "{body}");
    let health: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(health["robot_link"], "ok");
    server.stop().await.expect("clean shutdown");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_controller_at_a_time_and_leaving_stops_the_robot() {
    let server = Server::flat().await;
    let mut a = Client::connect(&server).await;
    let mut b = Client::connect(&server).await;
    a.live_telemetry().await;
    b.live_telemetry().await;
    a.take_control().await;
    b.wait_for(S, "b sees a in control", |v| {
        v["type"] == "control" && v["you"] == false && !v["controller"].is_null()
    })
    .await;
    b.send(json!({"type": "take_control"})).await;
    b.error("control_held").await;
    b.send(json!({"type": "cmd", "v": 0.5, "w": 0.0})).await;
    b.error("control_held").await;
    for k in 0..4 {
        a.send(json!({"type": "cmd", "v": 0.4, "w": 0.0, "seq": k}))
            .await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    b.wait_for(S, "b watches a drive", |v| {
        v["type"] == "telemetry" && v["cmd"]["v"] == 0.4
    })
    .await;
    // A drops: the robot stops at once (not after the deadman) and control is free.
    drop(a);
    let t = b
        .wait_for(S, "stop after the controller left", |v| {
            v["type"] == "telemetry" && v["cmd"]["v"] == 0.0
        })
        .await;
    assert_eq!(t["cmd_source"], "idle", "{t}");
    assert!(t["controller"].is_null());
    b.take_control().await;
    // E-stop latches until reset.
    b.send(json!({"type": "estop"})).await;
    b.send(json!({"type": "cmd", "v": 0.5, "w": 0.0, "seq": 50}))
        .await;
    let t = b
        .wait_for(S, "estop holds", |v| {
            v["type"] == "telemetry" && v["cmd_seq"] == 50
        })
        .await;
    assert_eq!(t["cmd"]["v"], 0.0);
    assert_eq!(t["cmd_source"], "estop");
    assert_eq!(t["estop"], true);
    b.send(json!({"type": "estop_reset"})).await;
    // A reset never moves the robot by itself: the command held through it counts as a
    // stop (whatever the client), until the client sends one at rest.
    b.send(json!({"type": "cmd", "v": 0.2, "w": 0.0, "seq": 51}))
        .await;
    let t = b
        .wait_for(S, "held off after the reset", |v| {
            v["type"] == "telemetry" && v["cmd_seq"] == 51
        })
        .await;
    assert_eq!(t["cmd"]["v"], 0.0, "{t}");
    assert_eq!(t["cmd_source"], "held_off", "{t}");
    assert_eq!(t["held_off"], true, "{t}");
    b.send(json!({"type": "cmd", "v": 0.0, "w": 0.0, "seq": 52}))
        .await;
    b.send(json!({"type": "cmd", "v": 0.2, "w": 0.0, "seq": 53}))
        .await;
    let t = b
        .wait_for(S, "driving once let go", |v| {
            v["type"] == "telemetry" && v["cmd_seq"] == 53
        })
        .await;
    assert_eq!(t["cmd"]["v"], 0.2, "{t}");
    assert_eq!(t["held_off"], false, "{t}");
    server.stop().await.expect("clean shutdown");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serves_the_dashboard_and_the_terrain() {
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("disaster-site".into()),
        ..Default::default()
    })
    .await;
    let (status, html) = get(server.addr, "/").await;
    assert_eq!(status, 200);
    assert!(html.contains("<canvas"), "dashboard page");
    // The page's modules are served, each as JavaScript.
    let (status, js) = get(server.addr, "/app.js").await;
    assert_eq!(status, 200);
    assert!(
        js.contains("from \"./connection.js\""),
        "app.js imports its modules"
    );
    let (status, js) = get(server.addr, "/connection.js").await;
    assert_eq!(status, 200);
    assert!(js.contains("new WebSocket("));
    let (status, _) = get(server.addr, "/nope.js").await;
    assert_eq!(status, 404);
    let (status, body) = get(server.addr, "/api/terrain").await;
    assert_eq!(status, 200);
    let t: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(t["name"], "disaster-site");
    let (nx, ny) = (t["nx"].as_u64().unwrap(), t["ny"].as_u64().unwrap());
    assert_eq!(t["heights_mm"].as_array().unwrap().len() as u64, nx * ny);
    assert!(t["regions"]
        .as_array()
        .unwrap()
        .iter()
        .any(|r| r["material"] == "vinyl"));
    assert!(!t["obstacles"].as_array().unwrap().is_empty());
    let (status, body) = get(server.addr, "/api/robot").await;
    assert_eq!(status, 200);
    assert!(body.contains("STORM"));
    server.stop().await.expect("clean shutdown");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn streams_predictions_and_warns_before_a_wall() {
    let server = Server::start(facing_barrier(6.3)).await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    // Standing still: predicted ok, no alert.
    let p = c
        .wait_for(2 * S, "a prediction at rest", |v| {
            v["type"] == "prediction" && v["verdict"] != "unknown"
        })
        .await;
    assert_eq!(p["verdict"], "ok", "{p}");
    c.take_control().await;
    let mut seq = 0;
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let started = Instant::now();
    let mut warned: Option<Value> = None;
    let mut predictions = 0;
    let mut alert: Option<Value> = None;
    while started.elapsed() < Duration::from_millis(1200) {
        tokio::select! {
            _ = tick.tick() => {
                seq += 1;
                c.send(json!({"type": "cmd", "v": 0.3, "w": 0.0, "seq": seq})).await;
            }
            m = c.next_or_close(S) => {
                let v = m.expect("socket open");
                if v["type"] == "prediction" && v["cmd"]["v"] == 0.3 {
                    predictions += 1;
                    if v["verdict"] == "collision" && warned.is_none() { warned = Some(v.clone()); }
                }
                if v["type"] == "alert" && v["kind"] == "collision" { alert = Some(v); }
            }
        }
    }
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0, "seq": seq + 1}))
        .await;
    let p = warned.expect("a collision predicted ahead");
    let f = &p["failure"];
    assert_eq!(f["kind"], "collision");
    let t = f["t"].as_f64().unwrap();
    assert!(t > 0.5 && t <= 3.0 + 1e-6, "time to failure {t}");
    assert!(
        f["y"].as_f64().unwrap() < 7.4,
        "the failure is before the barrier: {f}"
    );
    assert!(p["trajectory"].as_array().unwrap().len() > 5);
    assert!(p["compute_ms"].as_f64().unwrap() > 0.0);
    let s = &p["suggestion"];
    assert_eq!(s["verdict"], "ok", "a safe alternative is suggested: {s}");
    let a = alert.expect("an alert");
    assert!(
        a["level"].as_f64().unwrap() >= 0.2 && a["time_to_failure"].as_f64().unwrap() <= 3.0 + 1e-6,
        "{a}"
    );
    // They keep coming while the fan of alternatives runs too (10 Hz with a release build on
    // a quiet machine; a debug build beside Chromium in CI is slower).
    assert!(predictions >= 3, "{predictions} predictions in 1.2 s");
    server.stop().await.expect("clean shutdown");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn post_api_predict_answers_like_the_command_line() {
    let server = Server::flat().await;
    let body = json!({"pose": {"x": 2.0, "y": 3.0, "yaw": 0.0}, "cmd": {"v": 0.5, "w": 0.0}, "horizon": 2.0}).to_string();
    let (status, text) = crate::util::post(server.addr, "/api/predict", &body).await;
    assert_eq!(status, 200, "{text}");
    let p: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(p["verdict"], "ok");
    assert!(p["failure"].is_null());
    let end = p["trajectory"].as_array().unwrap().last().unwrap().clone();
    assert!((end["t"].as_f64().unwrap() - 2.0).abs() < 1e-6);
    assert!((end["x"].as_f64().unwrap() - 3.0).abs() < 0.1, "{end}");
    assert!(p["compute_ms"].as_f64().unwrap() > 0.0);
    for bad in [
        r#"{"pose": {"x": 2}}"#,
        "nonsense",
        r#"{"pose": {"x": 99, "y": 0, "yaw": 0}, "cmd": {"v": 0, "w": 0}}"#,
    ] {
        let (status, text) = crate::util::post(server.addr, "/api/predict", bad).await;
        assert_eq!(status, 400, "{bad}: {text}");
        assert!(text.contains("error"), "{text}");
    }
    server.stop().await.expect("clean shutdown");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn assist_mode_steers_away_from_a_predicted_collision() {
    let server = Server::start(facing_barrier(6.3)).await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    c.send(json!({"type": "mode", "mode": "assist"})).await;
    c.error("not_in_control").await;
    c.take_control().await;
    c.send(json!({"type": "mode", "mode": "assist"})).await;
    c.wait_for(S, "assist mode", |v| {
        v["type"] == "telemetry" && v["mode"] == "assist"
    })
    .await;
    // Straight at the barrier for 4 s: without assist this hits it within about 2.5 s.
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let started = Instant::now();
    let mut seq = 0;
    let mut assisted = 0;
    let mut max_y: f64 = 0.0;
    while started.elapsed() < Duration::from_secs(4) {
        tokio::select! {
            _ = tick.tick() => {
                seq += 1;
                c.send(json!({"type": "cmd", "v": 0.5, "w": 0.0, "seq": seq})).await;
            }
            m = c.next_or_close(S) => {
                let v = m.expect("socket open");
                if v["type"] == "telemetry" {
                    // The robot's footprint must stay clear of the barrier (x 8.6..10.4, y from 7.4).
                    let (x, y, yaw) = (v["pose"]["x"].as_f64().unwrap(), v["pose"]["y"].as_f64().unwrap(), v["pose"]["yaw"].as_f64().unwrap());
                    for (dx, dy) in [(0.205, 0.15), (0.205, -0.15), (-0.205, 0.15), (-0.205, -0.15)] {
                        let (cx, cy) = (x + dx * yaw.cos() - dy * yaw.sin(), y + dx * yaw.sin() + dy * yaw.cos());
                        if (8.6..10.4).contains(&cx) { max_y = max_y.max(cy); }
                    }
                    if v["cmd_source"] == "assist" {
                        assisted += 1;
                        assert_eq!(v["cmd_operator"]["w"], 0.0, "the operator's command is kept apart: {v}");
                        assert!(v["cmd"]["w"].as_f64().unwrap().abs() > 0.0 || v["cmd"]["v"].as_f64().unwrap() < 0.5, "{v}");
                    }
                }
            }
        }
    }
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0, "seq": seq + 1}))
        .await;
    assert!(assisted > 5, "assist blended only {assisted} times");
    // The barrier's face is at y = 7.4 (the pose has 1 cm of noise).
    assert!(
        max_y < 7.4 - 0.02,
        "the robot's footprint reached the barrier: y {max_y}"
    );
    server.stop().await.expect("clean shutdown");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn taking_control_needs_the_token_and_wrong_ones_are_slowed_never_the_right_one() {
    let args = tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        token: Some("correct-horse-battery".into()),
        token_on_loopback: true,
        ..Default::default()
    };
    let server = Server::start(args).await;
    // Watching needs the token too.
    let refused = Client::connect_to(&server, "/ws")
        .await
        .err()
        .expect("refused without the token");
    assert!(refused.to_string().contains("401"), "{refused}");
    let mut a = Client::connect_to(&server, "/ws?token=correct-horse-battery")
        .await
        .expect("watching with the token");
    let hello = a.wait_for(S, "hello", |v| v["type"] == "hello").await;
    assert_eq!(hello["needs_token"], true);
    a.send(json!({"type": "take_control"})).await;
    a.error("unauthorized").await;
    a.send(json!({"type": "take_control", "token": "correct-horse-battery"}))
        .await;
    a.wait_for(S, "control with the token", |v| {
        v["type"] == "control" && v["you"] == true
    })
    .await;
    a.send(json!({"type": "release_control"})).await;
    // Wrong tokens are refused and, past five (the refused connection and the missing token
    // above count), answered ever more slowly; the right token is never refused (an
    // attacker on the network must not lock the operator out).
    let mut b = Client::connect_to(&server, "/ws?token=correct-horse-battery")
        .await
        .unwrap();
    let mut waits = Vec::new();
    for k in 0..6 {
        let asked = std::time::Instant::now();
        b.send(json!({"type": "take_control", "token": format!("guess-{k}")}))
            .await;
        b.error("unauthorized").await;
        waits.push(asked.elapsed());
    }
    assert!(waits[0] < Duration::from_millis(200), "{waits:?}");
    assert!(
        waits[5] >= Duration::from_millis(500) && waits[5] > waits[3],
        "guessers are slowed: {waits:?}"
    );
    let asked = std::time::Instant::now();
    b.send(json!({"type": "take_control", "token": "correct-horse-battery"}))
        .await;
    b.wait_for(S, "control with the right token after wrong ones", |v| {
        v["type"] == "control" && v["you"] == true
    })
    .await;
    assert!(
        asked.elapsed() < Duration::from_millis(200),
        "the right token is not slowed"
    );
    let again = Client::connect_to(&server, "/ws?token=correct-horse-battery").await;
    assert!(again.is_ok(), "the right token still opens the dashboard");
    server.stop().await.expect("clean shutdown");
}

/// A small deterministic generator for the fuzz test below.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn value(&mut self, depth: u32) -> Value {
        match self.below(if depth > 2 { 6 } else { 8 }) {
            0 => Value::Null,
            1 => json!(self.below(2) == 0),
            2 => json!((self.next() as i64) >> self.below(60)),
            3 => json!(
                f64::from_bits(self.next()).clamp(-1e300, 1e300)
                    * if self.below(2) == 0 { 1.0 } else { 1e-300 }
            ),
            4 => json!(
                ["", "cmd", "NaN", "1e999", "\u{0}", "take_control", "🦀"][self.below(7) as usize]
            ),
            5 => json!(self.below(1 << 20)),
            6 => Value::Array((0..self.below(4)).map(|_| self.value(depth + 1)).collect()),
            _ => {
                let keys = ["type", "v", "w", "seq", "token", "mode", "x", "y", "pad"];
                Value::Object(
                    (0..self.below(5))
                        .map(|_| {
                            (
                                keys[self.below(keys.len() as u64) as usize].to_string(),
                                self.value(depth + 1),
                            )
                        })
                        .collect(),
                )
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fuzzed_messages_never_crash_the_server_or_move_the_robot() {
    let server = Server::flat().await;
    let mut c = Client::connect(&server).await;
    let start = c.live_telemetry().await;
    c.take_control().await;
    let types = [
        "cmd",
        "take_control",
        "release_control",
        "goal",
        "cancel_goal",
        "mode",
        "bogus",
    ];
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut sent = 0;
    for k in 0..1500u64 {
        let text = match k % 4 {
            // Arbitrary bytes, made text (the protocol is text frames).
            0 => String::from_utf8_lossy(
                &(0..rng.below(64))
                    .map(|_| rng.next() as u8)
                    .collect::<Vec<u8>>(),
            )
            .to_string(),
            // Arbitrary JSON.
            1 => rng.value(0).to_string(),
            // A known type with arbitrary fields; a cmd always has a bad field, so none of
            // these is a valid command.
            _ => {
                let mut v = match rng.value(3) {
                    Value::Object(m) => Value::Object(m),
                    _ => json!({}),
                };
                let t = types[rng.below(types.len() as u64) as usize];
                v["type"] = t.into();
                if t == "cmd" {
                    let bad = [json!("fast"), Value::Null, json!([1]), json!({"x": 1})];
                    v["v"] = bad[rng.below(4) as usize].clone();
                }
                if t == "take_control" || t == "release_control" {
                    v["extra"] = json!(1);
                }
                v.to_string()
            }
        };
        if c.send_text(text).await.is_ok() {
            sent += 1;
        }
    }
    // Every message was answered (errors or nothing); the robot never got a command.
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0, "seq": 424242}))
        .await;
    let t = c
        .wait_for(10 * S, "the marker command after the fuzz", |v| {
            v["type"] == "telemetry" && v["cmd_seq"] == 424242
        })
        .await;
    assert_eq!(sent, 1500);
    assert_eq!(t["cmd_requested"]["v"], 0.0);
    let (x0, y0) = pose_xy(&start);
    let (x1, y1) = pose_xy(&t);
    assert!(
        ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt() < 0.05,
        "the robot moved: {x0},{y0} -> {x1},{y1}"
    );
    let (status, _) = get(server.addr, "/api/health").await;
    assert_eq!(status, 200);
    server.stop().await.expect("clean shutdown");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn open_viewing_lets_anyone_watch_but_not_drive() {
    let args = tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        token: Some("correct-horse-battery".into()),
        token_on_loopback: true,
        viewers_without_token: true,
        ..Default::default()
    };
    let server = Server::start(args).await;
    let mut c = Client::connect_to(&server, "/ws")
        .await
        .expect("watching without a token");
    c.live_telemetry().await;
    c.send(json!({"type": "take_control"})).await;
    c.error("unauthorized").await;
    server.stop().await.expect("clean shutdown");
}
