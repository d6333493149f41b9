//! The world a real robot is served on (issue 45): with no `--terrain` on a real link the
//! server invents nothing (the live map alone, unknown until seen) and serves the robot
//! wherever its odometry puts it, the map following it.

use crate::util::rosbridge::{Relay, RelayOptions};
use crate::util::{get, Client, SeenMap, Server};
use serde_json::Value;
use std::time::{Duration, Instant};

const LIVE_ONLY: &str = "live map, nothing known beyond what the robot has seen";

/// A rosbridge robot at `at` (heading +x), with a depth camera's cloud on `/points` when
/// `points`, served with no `--terrain` and no `--map`.
async fn real_robot_with_no_terrain(at: (f64, f64), points: bool) -> (Relay, Server) {
    let peer = Relay::start(RelayOptions {
        robot: Some(at),
        points_topic: points.then(|| "/points".into()),
        ..Default::default()
    })
    .await;
    let server = Server::start(tracksight::config::ServeArgs {
        bridge: format!("rosbridge://{}", peer.addr),
        ros_points_topic: points.then(|| "/points".into()),
        no_gamepad: true,
        ..Default::default()
    })
    .await;
    (peer, server)
}

/// 140 m from its odometry's origin, far beyond any terrain file's extent: the robot is
/// served (not refused as off the map), the world is said to be the live map alone (hello,
/// `/api/health`), and the map follows it: the relay's wall 2 m ahead of it is mapped there.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_real_robot_with_no_terrain_file_is_served_on_the_live_map_wherever_it_is() {
    let (_peer, server) = real_robot_with_no_terrain((140.0, 3.0), true).await;
    let mut c = Client::connect(&server).await;
    let hello = c
        .wait_for(Duration::from_secs(2), "hello", |v| v["type"] == "hello")
        .await;
    assert_eq!(hello["world"], LIVE_ONLY, "{}", hello["world"]);
    assert_eq!(hello["map"], "live");
    let live = c.live_telemetry().await;
    let x = live["pose"]["x"].as_f64().unwrap();
    assert!(
        (x - 140.0).abs() < 1.0,
        "the pose as odometry has it: {}",
        live["pose"]
    );
    assert!(live["link_error"].is_null(), "{live}");
    let (code, body) = get(server.addr, "/api/health").await;
    let health: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(
        (code, health["world"].as_str()),
        (200, Some(LIVE_ONLY)),
        "{body}"
    );
    // The wall's face 2 m ahead keeps its top, the ground before it level: mapped where the
    // robot is, on a map that moved there.
    let mut map = SeenMap::default();
    let seen = |m: &SeenMap| {
        m.height_at(142.0, 3.0)
            .is_some_and(|h| (h - 0.4).abs() < 0.03)
            && m.height_at(141.0, 3.0).is_some_and(|h| h.abs() < 0.03)
    };
    assert!(
        map.follow(&mut c, 10.0, seen).await,
        "wall top at {:?}, ground at {:?}, map origin {:?}",
        map.height_at(142.0, 3.0),
        map.height_at(141.0, 3.0),
        map.origin()
    );
    let o = map.origin();
    assert!(
        o[0] < 140.0 && o[0] + 40.0 > 140.0,
        "the map around the robot: {o:?}"
    );
    server.stop().await.unwrap();
}

/// Where the built-in disaster site has a wall (the box at x 20, y 10 to 13.2), a real
/// robot 1.5 m short of it, driving at it, with no `--terrain`: no prediction reports a
/// collision, for nothing says a wall is there (the site is not the robot's world).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_real_robot_is_never_warned_of_the_built_in_sites_obstacles() {
    let (_peer, server) = real_robot_with_no_terrain((18.5, 11.6), false).await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    c.take_control().await;
    let mut verdicts = std::collections::BTreeMap::<String, usize>::new();
    let deadline = Instant::now() + Duration::from_secs(3);
    let mut beat = tokio::time::interval(Duration::from_millis(50));
    while Instant::now() < deadline {
        beat.tick().await;
        c.send(serde_json::json!({"type": "cmd", "v": 0.3, "w": 0.0}))
            .await;
        while let Ok(Ok(m)) = tokio::time::timeout(
            Duration::from_millis(1),
            c.next_or_close(Duration::from_secs(1)),
        )
        .await
        {
            if m["type"] == "prediction" {
                let v = m["verdict"].as_str().unwrap_or("?").to_string();
                assert_ne!(
                    v, "collision",
                    "a collision with a wall that is not there: {m}"
                );
                *verdicts.entry(v).or_default() += 1;
            }
        }
    }
    c.send(serde_json::json!({"type": "cmd", "v": 0.0, "w": 0.0}))
        .await;
    eprintln!("predictions driving at the site's wall with no terrain: {verdicts:?}");
    assert!(
        verdicts.values().sum::<usize>() >= 10,
        "predictions came: {verdicts:?}"
    );
    server.stop().await.unwrap();
}

/// A localised pose (`--ros-pose-topic`, as AMCL publishes `/amcl_pose`): the robot's pose
/// is where the localiser puts it in the map, carried on by odometry between its updates,
/// and the dashboard is told the pose is localised.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_localised_pose_topic_puts_the_robot_where_the_localiser_says() {
    use futures_util::SinkExt;
    let peer = Relay::start(RelayOptions {
        robot: Some((2.0, 3.0)),
        ..Default::default()
    })
    .await;
    let server = Server::start(tracksight::config::ServeArgs {
        bridge: format!("rosbridge://{}", peer.addr),
        ros_pose_topic: Some("/amcl_pose".into()),
        no_gamepad: true,
        ..Default::default()
    })
    .await;
    let mut c = Client::connect(&server).await;
    let live = c.live_telemetry().await;
    assert!(
        (live["pose"]["x"].as_f64().unwrap() - 2.0).abs() < 0.2,
        "{}",
        live["pose"]
    );
    // The localiser's node: it puts the robot at (52, 7) in the map.
    let (mut amcl, _) = tokio_tungstenite::connect_async(format!("ws://{}", peer.addr))
        .await
        .unwrap();
    let pose = serde_json::json!({"op": "publish", "topic": "/amcl_pose", "msg": {
        "header": {"frame_id": "map", "stamp": {"sec": 0, "nanosec": 0}},
        "pose": {"pose": {"position": {"x": 52.0, "y": 7.0, "z": 0.0},
                          "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                 "covariance": vec![0.0; 36]}}});
    // Sent every 200 ms (as AMCL does on its own clock) until the server has it: the relay
    // forwards only to the subscribers it already has.
    let deadline = Instant::now() + Duration::from_secs(5);
    let t = loop {
        assert!(
            Instant::now() < deadline,
            "the robot never took the localised pose"
        );
        amcl.send(tokio_tungstenite::tungstenite::Message::Text(
            pose.to_string().into(),
        ))
        .await
        .unwrap();
        let until = Instant::now() + Duration::from_millis(200);
        let mut got = None;
        while let Some(left) = until.checked_duration_since(Instant::now()) {
            match tokio::time::timeout(left, c.next_or_close(Duration::from_secs(1))).await {
                Ok(Ok(v)) if v["type"] == "telemetry" => {
                    if v["pose"]["x"]
                        .as_f64()
                        .is_some_and(|x| (x - 52.0).abs() < 0.3)
                    {
                        got = Some(v);
                        break;
                    }
                }
                Ok(Ok(_)) => {}
                Ok(Err(code)) => panic!("socket closed: {code:?}"),
                Err(_) => break,
            }
        }
        if let Some(v) = got {
            break v;
        }
    };
    assert!(
        (t["pose"]["y"].as_f64().unwrap() - 7.0).abs() < 0.3,
        "{}",
        t["pose"]
    );
    let said = t["pose_source"].as_str().unwrap_or_default();
    assert!(said.contains("/amcl_pose (localised)"), "{said}");
    server.stop().await.unwrap();
}

/// 140 m from its odometry's origin with no terrain file, auto mode plans and drives: the
/// planner's grid moves to where the robot and its goal are (the blank world's own extent
/// is at the origin). A goal beyond the grid that follows the robot is refused, saying how
/// far it is.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn auto_mode_plans_where_a_far_robot_is() {
    let (_peer, server) = real_robot_with_no_terrain((140.0, 3.0), false).await;
    let mut c = Client::connect(&server).await;
    let live = c.live_telemetry().await;
    let (x0, y0) = (
        live["pose"]["x"].as_f64().unwrap(),
        live["pose"]["y"].as_f64().unwrap(),
    );
    c.take_control().await;
    let goal = (x0 + 1.5, y0 + 0.5);
    c.send(serde_json::json!({"type": "goal", "x": goal.0, "y": goal.1}))
        .await;
    let driving = c
        .wait_for(Duration::from_secs(20), "a plan", |v| {
            v["type"] == "plan"
                && v["goal"][0].as_f64() == Some(goal.0)
                && v["status"] != "planning"
        })
        .await;
    assert_eq!(driving["status"], "driving", "{driving}");
    let wps = driving["waypoints"].as_array().unwrap();
    assert!(wps.len() >= 2, "{driving}");
    let first = (wps[0][0].as_f64().unwrap(), wps[0][1].as_f64().unwrap());
    assert!(
        (first.0 - x0).hypot(first.1 - y0) < 1.0,
        "the plan starts at the robot ({x0:.1}, {y0:.1}): {driving}"
    );
    let moving = c
        .wait_for(Duration::from_secs(5), "auto driving", |v| {
            v["type"] == "telemetry"
                && v["mode"] == "auto"
                && v["cmd"]["v"].as_f64().unwrap_or(0.0) > 0.05
        })
        .await;
    assert_eq!(moving["cmd_source"], "auto", "{moving}");
    // 500 m away: no grid that follows the robot holds it.
    let far = (x0 + 500.0, y0);
    c.send(serde_json::json!({"type": "goal", "x": far.0, "y": far.1}))
        .await;
    let refused = c
        .wait_for(Duration::from_secs(10), "the far goal's answer", |v| {
            v["type"] == "plan" && v["goal"][0].as_f64() == Some(far.0) && v["status"] != "planning"
        })
        .await;
    assert_eq!(refused["status"], "failed", "{refused}");
    let said = refused["message"].as_str().unwrap_or_default();
    assert!(
        said.contains("500 m from the robot") && said.contains("set a nearer goal"),
        "{said}"
    );
    server.stop().await.unwrap();
}

/// 250 m from where it started (a scripted drive at 8 m/s over the relay's kinematic robot,
/// its depth camera on): the live map follows it in whole moves and stays one 40 m square
/// (its size never grows, so neither does its memory: 801 x 801 cells of 5 cm, about
/// 13 MB), and predictions keep coming at the live rate all the way.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn far_away_the_map_is_one_square_and_predictions_keep_coming() {
    let peer = Relay::start(RelayOptions {
        robot: Some((0.0, 3.0)),
        points_topic: Some("/points".into()),
        cruise_mps: Some(8.0),
        ..Default::default()
    })
    .await;
    let server = Server::start(tracksight::config::ServeArgs {
        bridge: format!("rosbridge://{}", peer.addr),
        ros_points_topic: Some("/points".into()),
        no_gamepad: true,
        ..Default::default()
    })
    .await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    let began = Instant::now();
    let (mut x, mut sizes, mut origins) = (0.0, std::collections::BTreeSet::new(), Vec::new());
    // Predictions per 50 m driven.
    let mut per_leg = vec![(0usize, None::<Instant>, None::<Instant>); 5];
    let mut most_known = 0u64;
    while x < 250.0 {
        assert!(
            began.elapsed() < Duration::from_secs(80),
            "at x {x:.0} after {:?}: {per_leg:?}",
            began.elapsed()
        );
        let m = c
            .next_or_close(Duration::from_secs(5))
            .await
            .expect("the server stays up");
        match m["type"].as_str() {
            Some("telemetry") => {
                x = m["pose"]["x"].as_f64().unwrap();
                assert!(m["link_error"].is_null(), "{m}");
            }
            Some("prediction") => {
                let leg = &mut per_leg[((x / 50.0) as usize).min(4)];
                leg.0 += 1;
                leg.1.get_or_insert_with(Instant::now);
                leg.2 = Some(Instant::now());
            }
            Some("map_tiles") => {
                sizes.insert((m["size"][0].as_u64(), m["size"][1].as_u64()));
                most_known = most_known.max(m["known_cells"].as_u64().unwrap_or(0));
                let o = [
                    m["origin"][0].as_f64().unwrap(),
                    m["origin"][1].as_f64().unwrap(),
                ];
                if origins.last() != Some(&o) {
                    origins.push(o);
                }
            }
            _ => {}
        }
    }
    let rates: Vec<f64> = per_leg
        .iter()
        .map(|(n, a, b)| match (a, b) {
            (Some(a), Some(b)) if b > a => *n as f64 / (*b - *a).as_secs_f64(),
            _ => 0.0,
        })
        .collect();
    eprintln!(
        "250 m at 8 m/s in {:.1} s: predictions per second per 50 m {rates:.1?}; map {sizes:?} cells, {} origins, at most {most_known} cells known",
        began.elapsed().as_secs_f64(),
        origins.len()
    );
    assert_eq!(
        sizes.into_iter().collect::<Vec<_>>(),
        [(Some(801), Some(801))],
        "one 40 m square of 5 cm cells, all the way"
    );
    assert!(most_known <= 801 * 801);
    let last = origins.last().copied().unwrap();
    assert!(
        last[0] > 200.0 && last[0] < 250.0,
        "the map went with the robot: {origins:?}"
    );
    assert!(origins.len() >= 20, "moved in steps: {}", origins.len());
    // The live rate (10 Hz on an idle machine), in the last 50 m as in the first.
    for (leg, r) in rates.iter().enumerate() {
        assert!(
            *r >= 3.0,
            "{r:.1} predictions/s in metres {}..{}",
            leg * 50,
            leg * 50 + 50
        );
    }
    server.stop().await.unwrap();
}
