//! Auto mode, ADRC and the terrain classifier through the real server.

use super::*;

/// Auto mode as a client meets it: a goal is planned (physics-checked), the plan streams to
/// every dashboard, the robot drives there and stops; a bad goal is refused; operator input
/// takes over at once; a terrain patch is taken by the planner.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goal_is_planned_driven_to_and_operator_input_takes_over() {
    let server = Server::flat().await;
    let mut c = Client::connect(&server).await;
    let t0 = c.live_telemetry().await;
    let (x0, y0) = pose_xy(&t0);
    let yaw = t0["pose"]["yaw"].as_f64().unwrap();
    // A goal before taking control is refused.
    c.send(json!({"type": "goal", "x": x0 + 1.0, "y": y0}))
        .await;
    c.error("not_in_control").await;
    c.take_control().await;
    c.send(json!({"type": "goal", "x": 1e9, "y": 0.0})).await;
    c.error("bad_field").await;

    let goal = a_goal_ahead_is_planned(&mut c, (x0, y0), yaw).await;
    auto_mode_drives_there_and_stops(&mut c, goal).await;

    // A new goal, then the operator pushes the stick: manual at once, plan cancelled.
    the_stick_takes_over_from_auto(&mut c, (x0, y0)).await;

    // Terrain patches: a good one is taken, a bad one is refused with the field named.
    terrain_patches_are_checked(&server, (x0, y0)).await;
    server.stop().await.expect("clean shutdown");
}

/// A goal 1.5 m ahead and 0.5 m to the left of the robot at `(x0, y0)` facing `yaw` is
/// planned (physics-checked) and the plan is being driven: the goal.
async fn a_goal_ahead_is_planned(c: &mut Client, (x0, y0): (f64, f64), yaw: f64) -> (f64, f64) {
    // 1.5 m ahead and 0.5 m to the left of the robot.
    let goal = (
        x0 + 1.5 * yaw.cos() - 0.5 * yaw.sin(),
        y0 + 1.5 * yaw.sin() + 0.5 * yaw.cos(),
    );
    c.send(json!({"type": "goal", "x": goal.0, "y": goal.1}))
        .await;
    // "planning" may be over before the next state goes out (a plan takes milliseconds here).
    let driving = c
        .wait_for(10 * S, "a plan", |v| {
            v["type"] == "plan"
                && v["goal"][0].as_f64() == Some(goal.0)
                && v["status"] != "planning"
        })
        .await;
    assert_eq!(driving["status"], "driving", "{driving}");
    let wps = driving["waypoints"].as_array().unwrap();
    assert!(wps.len() >= 2, "{driving}");
    assert_eq!(wps.last().unwrap()[0].as_f64().unwrap(), goal.0);
    assert!(
        driving["edges_simulated"].as_u64().unwrap() > 0,
        "{driving}"
    );
    goal
}

/// Auto mode drives to `goal` (a zero keepalive neither takes over nor is what the
/// predictor judges), arrives and stops, back in manual mode.
async fn auto_mode_drives_there_and_stops(c: &mut Client, goal: (f64, f64)) {
    let moving = c
        .wait_for(5 * S, "auto driving", |v| {
            v["type"] == "telemetry"
                && v["mode"] == "auto"
                && v["cmd"]["v"].as_f64().unwrap_or(0.0) > 0.05
        })
        .await;
    assert_eq!(moving["cmd_source"], "auto");
    // A dashboard's zero keepalive does not take over, and the predictor keeps judging the
    // command auto mode drives with, not the idle stick.
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0, "seq": 7}))
        .await;
    let judged = c
        .wait_for(2 * S, "telemetry after a keepalive", |v| {
            v["type"] == "telemetry" && v["cmd_seq"] == 7
        })
        .await;
    assert_eq!(judged["mode"], "auto", "{judged}");
    assert!(
        judged["cmd_operator"]["v"].as_f64().unwrap() > 0.02,
        "the predictor judges auto's command: {judged}"
    );
    let arrived = c
        .wait_for(60 * S, "arrival", |v| {
            v["type"] == "plan" && v["status"] != "driving"
        })
        .await;
    assert_eq!(arrived["status"], "arrived", "{arrived}");
    let t = c.telemetry().await;
    let (x, y) = pose_xy(&t);
    assert!(
        (x - goal.0).hypot(y - goal.1) < 0.45,
        "stopped at ({x}, {y}), goal {goal:?}"
    );
    let still = c
        .wait_for(3 * S, "stopped", |v| {
            v["type"] == "telemetry" && v["cmd"]["v"] == 0.0 && v["cmd"]["w"] == 0.0
        })
        .await;
    // Arrived, auto mode is over: back to the mode before the goal, and said so.
    assert_eq!(still["mode"], "manual");
}

/// A new goal (back to `(x0, y0)`), then the operator pushes the stick: manual at once, plan
/// cancelled, every dashboard told why.
async fn the_stick_takes_over_from_auto(c: &mut Client, (x0, y0): (f64, f64)) {
    c.send(json!({"type": "goal", "x": x0, "y": y0})).await;
    c.wait_for(10 * S, "driving back", |v| {
        v["type"] == "plan" && v["status"] == "driving"
    })
    .await;
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.5, "seq": 1}))
        .await;
    // Every dashboard is told, with why (the `mode` message goes out before the plan).
    let said = c
        .wait_for(2 * S, "the takeover said", |v| {
            v["type"] == "mode" && v["change"]["cause"] == "takeover"
        })
        .await;
    assert_eq!(said["mode"], "manual", "{said}");
    assert!(
        said["change"]["text"]
            .as_str()
            .unwrap()
            .starts_with("AUTO ended: client "),
        "{said}"
    );
    let cancelled = c
        .wait_for(2 * S, "takeover", |v| {
            v["type"] == "plan" && v["status"] == "cancelled"
        })
        .await;
    assert!(
        cancelled["message"].as_str().unwrap().contains("operator"),
        "{cancelled}"
    );
    let manual = c
        .wait_for(2 * S, "manual", |v| {
            v["type"] == "telemetry" && v["mode"] == "manual"
        })
        .await;
    assert_eq!(manual["cmd_source"], "operator");
}

/// Terrain patches near `(x0, y0)`: a good one is taken, a bad one is refused with the field
/// named.
async fn terrain_patches_are_checked(server: &Server, (x0, y0): (f64, f64)) {
    let heights = vec![vec![0.3; 11]; 11];
    let body = json!({"origin": [x0 + 0.5, y0 - 0.5], "resolution": 0.1, "heights": heights});
    let (status, text) =
        crate::util::post(server.addr, "/api/terrain/patch", &body.to_string()).await;
    assert_eq!(status, 200, "{text}");
    let bad = json!({"origin": [0, 0], "resolution": 0.1, "heights": [[0.0, 1.0], [0.0]]});
    let (status, text) =
        crate::util::post(server.addr, "/api/terrain/patch", &bad.to_string()).await;
    assert_eq!(status, 400, "{text}");
    assert!(text.contains("heights[1]"), "{text}");
}

/// The slip EKF runs on every measurement and streams `adrc`; with ADRC on, a moving
/// command is corrected for the estimated slip (asphalt resists turning: the turn rate is
/// raised) and a stop stays a stop.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn adrc_learns_the_slip_of_asphalt_and_corrects_the_operator() {
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("pad-asphalt".into()),
        start: Some("3.5,3.5,0".parse().unwrap()),
        ..Default::default()
    })
    .await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    c.send(json!({"type": "adrc", "enabled": true})).await;
    c.error("not_in_control").await;
    c.take_control().await;
    c.send(json!({"type": "adrc", "enabled": "yes"})).await;
    c.error("bad_field").await;
    // Turn on the spot-ish for 8 s with ADRC off: the EKF learns that turning slips.
    let mut seq = 0;
    hold(&mut c, 0.1, 0.5, 8.0, &mut seq).await;
    let est = c.wait_for(2 * S, "adrc", |v| v["type"] == "adrc").await;
    assert_eq!(est["enabled"], false);
    let a3 = est["alpha"][2].as_f64().unwrap();
    assert!(
        a3 < 0.8,
        "asphalt turns at well under the commanded rate: {est}"
    );
    let t = c.telemetry().await;
    assert!(
        (t["cmd"]["w"].as_f64().unwrap() - 0.5).abs() < 1e-9,
        "ADRC off: {t}"
    );
    // ADRC on: the command in force turns faster than asked.
    c.send(json!({"type": "adrc", "enabled": true})).await;
    c.wait_for(2 * S, "adrc on", |v| {
        v["type"] == "adrc" && v["enabled"] == true
    })
    .await;
    hold(&mut c, 0.1, 0.5, 1.0, &mut seq).await;
    let t = c
        .wait_for(2 * S, "corrected telemetry", |v| {
            v["type"] == "telemetry" && v["cmd_source"] == "operator"
        })
        .await;
    let w = t["cmd"]["w"].as_f64().unwrap();
    assert!(w > 0.6 && w <= 1.0, "corrected turn rate {w}: {t}");
    // A stop stays a stop.
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0, "seq": 99999}))
        .await;
    let t = c
        .wait_for(2 * S, "stop", |v| {
            v["type"] == "telemetry" && v["cmd_seq"] == 99999
        })
        .await;
    assert_eq!(
        (t["cmd"]["v"].as_f64(), t["cmd"]["w"].as_f64()),
        (Some(0.0), Some(0.0)),
        "{t}"
    );
    server.stop().await.expect("clean shutdown");
}

/// The server names the ground under the robot from its telemetry and streams
/// `terrain_class`: first the window filling, then a label with a score per terrain.
/// Unseen here: the default model ships in the binary.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_server_names_the_ground_as_the_robot_drives() {
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("pad-vinyl".into()),
        start: Some("3.5,3.5,0".parse().unwrap()),
        ..Default::default()
    })
    .await;
    let mut c = Client::connect(&server).await;
    let first = c
        .wait_for(2 * S, "terrain_class", |v| v["type"] == "terrain_class")
        .await;
    assert_eq!(first["window"], "filling", "{first}");
    assert_eq!(first["filling"], true);
    assert!(first["label"].is_null());
    assert!(first["need"].as_u64().unwrap() >= 100);
    c.take_control().await;
    // Drive like an operator: arcs both ways, a turn on the spot.
    let mut seq = 0;
    for (v, w) in super::EXPLORE {
        hold(&mut c, v, w, 2.5, &mut seq).await;
    }
    let named = c
        .wait_for(3 * S, "a label", |v| {
            v["type"] == "terrain_class" && v["window"] == "ready"
        })
        .await;
    assert_eq!(named["label"], "vinyl", "{named}");
    let scores = named["scores"].as_object().unwrap();
    assert_eq!(scores.len(), 4);
    let sum: f64 = scores.values().map(|s| s.as_f64().unwrap()).sum();
    assert!((sum - 1.0).abs() < 1e-6, "{named}");
    assert!(scores["vinyl"].as_f64().unwrap() > 0.5, "{named}");
    server.stop().await.expect("clean shutdown");

    // Without a model nothing is classified; a bad model file is refused up front.
    let off = tracksight::config::ServeArgs {
        terrain_model: Some("off".into()),
        ..Default::default()
    };
    assert!(off.check().unwrap().control.terrain_model.is_none());
    let bad = tracksight::config::ServeArgs {
        terrain_model: Some("/nonexistent/model.json".into()),
        ..Default::default()
    };
    let err = bad.check().unwrap_err().to_string();
    assert!(
        err.contains("--terrain-model /nonexistent/model.json"),
        "{err}"
    );
}
