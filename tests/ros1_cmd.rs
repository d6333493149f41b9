//! ROS both ways (issue 46), against Debian's ROS 1 behind the rosbridge peer and a delaying
//! network: commands as today's controllers take them (`geometry_msgs/TwistStamped`, as
//! ROS 2 Jazzy's `diff_drive_controller` does), the e-stop both ways, and the predictions
//! and alerts published where RViz and rqt look.

use crate::ros1::{live, served_with};
use serde_json::json;
use std::time::{Duration, Instant};
use tracksight::config::ServeArgs;

/// `--ros-cmd-type twist-stamped`: the robot's node, subscribed to `/cmd_vel` as
/// `TwistStamped`, receives the operator's commands stamped with its own clock (within a
/// second of it) in `base_link`, and drives.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_twist_stamped_robot_receives_stamped_commands_and_drives() {
    let (mut graph, _proxy, server) = served_with(
        &["--x", "0", "--y", "0", "--cmd-type", "stamped"],
        ServeArgs {
            ros_cmd_type: tracksight::bridge::rosbridge::CmdType::TwistStamped,
            ros_points_topic: Some("/points".into()),
            ..Default::default()
        },
    )
    .await;
    let mut c = crate::util::Client::connect(&server).await;
    let first = live(&mut c).await;
    let x0 = first["pose"]["x"].as_f64().unwrap();
    c.take_control().await;
    // Drive until the robot says it heard a moving command (the node prints the first 5).
    let robot = &mut graph.procs[1];
    let heard = tokio::select! {
        l = robot.line("cmd_stamped ", Duration::from_secs(20)) => l,
        _ = async {
            let mut beat = tokio::time::interval(Duration::from_millis(50));
            loop {
                beat.tick().await;
                c.send(json!({"type": "cmd", "v": 0.3, "w": 0.0})).await;
            }
        } => unreachable!(),
    };
    eprintln!("ros1: the stamped robot heard {heard:?}");
    let f: Vec<&str> = heard.split_whitespace().collect();
    let (v, frame, stamp, now): (f64, &str, f64, f64) = (
        f[1].parse().unwrap(),
        f[2],
        f[3].parse().unwrap(),
        f[4].parse().unwrap(),
    );
    assert!((v - 0.3).abs() < 1e-6, "{heard}");
    assert_eq!(frame, "base_link", "{heard}");
    assert!(
        stamp > 0.0 && (now - stamp).abs() < 1.0,
        "stamped with the robot's clock: {heard}"
    );
    // And it drives: the pose moves on.
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        c.send(json!({"type": "cmd", "v": 0.3, "w": 0.0})).await;
        let t = c.telemetry().await;
        if t["pose"]["x"].as_f64().unwrap() > x0 + 0.1 {
            assert!(t["link_error"].is_null(), "{t}");
            break;
        }
        assert!(Instant::now() < deadline, "the robot never moved: {t}");
    }
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0})).await;
    server.stop().await.unwrap();
}

/// The same robot with tracksight's default `--ros-cmd-type twist`: rosapi's type of
/// `/cmd_vel` is TwistStamped, so the link's error says so and names the flag to use.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_twist_stamped_robot_driven_as_twist_is_told_the_flag() {
    let (_graph, _proxy, server) = served_with(
        &["--x", "0", "--y", "0", "--cmd-type", "stamped"],
        ServeArgs::default(),
    )
    .await;
    let mut c = crate::util::Client::connect(&server).await;
    let t = c
        .wait_for(Duration::from_secs(30), "the type's link error", |v| {
            v["type"] == "telemetry"
                && v["link_error"]
                    .as_str()
                    .is_some_and(|e| e.contains("TwistStamped"))
        })
        .await;
    let e = t["link_error"].as_str().unwrap();
    assert!(
        e.contains("/cmd_vel has type geometry_msgs/TwistStamped on the robot")
            && e.contains("--ros-cmd-type twist-stamped"),
        "{e}"
    );
    server.stop().await.unwrap();
}

/// E-stop both ways (issue 46, item 2), against a rospy node that is the robot's safety node
/// and has a bumper: tracksight's latch reaches `/tracksight/estop` (`std_msgs/Bool`) as
/// `true` within 200 ms of E-STOP and `false` after the reset, and is repeated once a second
/// while it stands; the robot's own bumper (`/bumper` true) stops the robot whatever the
/// operator holds, and after it clears the held command counts as a stop until the
/// controls rest.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_estop_reaches_the_robots_safety_node_and_the_robots_bumper_stops_it() {
    let dir = tempfile::tempdir().unwrap();
    let bumper = dir.path().join("bumper-pressed");
    let bumper_arg = bumper.display().to_string();
    let (mut graph, _proxy, server, mut c) = in_control(
        &[
            "--x",
            "0",
            "--y",
            "0",
            "--wall-x",
            "50",
            "--watch-estop",
            "/tracksight/estop",
            "--bumper-file",
            &bumper_arg,
        ],
        ServeArgs {
            ros_estop_topic: Some("/tracksight/estop".into()),
            ros_robot_estop_topic: Some("/bumper".into()),
            ros_points_topic: Some("/points".into()),
            ..Default::default()
        },
    )
    .await;
    let robot = &mut graph.procs[1];
    // Not latched: `false`, repeated once a second.
    robot.line("estop False", Duration::from_secs(10)).await;
    let quiet = Instant::now();
    robot.line("estop False", Duration::from_secs(3)).await;
    let repeat = quiet.elapsed();
    assert!(
        repeat >= Duration::from_millis(700) && repeat <= Duration::from_millis(1600),
        "repeated about once a second: {repeat:?}"
    );
    let pressed = Instant::now();
    c.send(json!({"type": "estop"})).await;
    robot.line("estop True", Duration::from_secs(2)).await;
    let latency = pressed.elapsed();
    eprintln!("ros1: E-STOP reached the robot's safety node in {latency:?} (10 ms each way)");
    assert!(latency <= Duration::from_millis(200), "{latency:?}");
    c.send(json!({"type": "estop_reset"})).await;
    robot.line("estop False", Duration::from_secs(2)).await;

    // The bumper: pressed while the operator drives at 0.3 m/s.
    // After the reset the controls rest first (held off until then).
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0})).await;
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        drive(&mut c).await;
        let t = c.telemetry().await;
        if t["cmd_source"] == "operator" && t["twist"]["v"].as_f64().unwrap_or(0.0) > 0.1 {
            break;
        }
        assert!(Instant::now() < deadline, "never drove: {t}");
    }
    std::fs::write(&bumper, b"").unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let stopped = loop {
        drive(&mut c).await;
        let t = c.telemetry().await;
        if t["robot_estop"] == true && t["twist"]["v"].as_f64().unwrap_or(1.0).abs() < 0.02 {
            break t;
        }
        assert!(
            Instant::now() < deadline,
            "the bumper never stopped the robot: {t}"
        );
    };
    assert_eq!(stopped["cmd_source"], "robot_estop", "{stopped}");
    assert_eq!(stopped["cmd"]["v"], 0.0, "{stopped}");
    std::fs::remove_file(&bumper).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let released = loop {
        drive(&mut c).await;
        let t = c.telemetry().await;
        if t["robot_estop"] == false {
            break t;
        }
        assert!(Instant::now() < deadline, "the bumper never cleared: {t}");
    };
    // Still holding 0.3 m/s: held off, not driving.
    drive(&mut c).await;
    let t = c.telemetry().await;
    assert_eq!(t["cmd_source"], "held_off", "{t} (released: {released})");
    assert_eq!(t["cmd"]["v"], 0.0, "{t}");
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0})).await;
    server.stop().await.unwrap();
}

/// The README's robot-side watchdog (`examples/ros1/estop_watchdog.py`, a rospy node) on
/// tracksight's `/tracksight/estop`: the robot's motors are enabled once tracksight says it
/// is not latched, disabled on E-STOP and enabled again after the reset, and disabled when
/// the server stops (silence for 1.5 s).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_readmes_watchdog_disables_the_motors_on_estop_and_on_silence() {
    let (mut graph, _proxy, server) = served_with(
        &[
            "--x",
            "0",
            "--y",
            "0",
            "--wall-x",
            "50",
            "--motors-topic",
            "/motors_enabled",
        ],
        ServeArgs {
            ros_estop_topic: Some("/tracksight/estop".into()),
            ..Default::default()
        },
    )
    .await;
    let watchdog = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/ros1/estop_watchdog.py"
    );
    graph.spawn("estop_watchdog.py", crate::ros1::PYTHON, &[watchdog]);
    let mut c = crate::util::Client::connect(&server).await;
    live(&mut c).await;
    graph.procs[1]
        .line("motors True", Duration::from_secs(30))
        .await;
    c.take_control().await;
    c.send(json!({"type": "estop"})).await;
    graph.procs[1]
        .line("motors False", Duration::from_secs(2))
        .await;
    c.send(json!({"type": "estop_reset"})).await;
    graph.procs[1]
        .line("motors True", Duration::from_secs(2))
        .await;
    let stopped = Instant::now();
    server.stop().await.unwrap();
    graph.procs[1]
        .line("motors False", Duration::from_secs(5))
        .await;
    let silent = stopped.elapsed();
    eprintln!("ros1: the watchdog disabled the motors {silent:?} after the server stopped");
}

/// The operator holds 0.3 m/s ahead.
async fn drive(c: &mut crate::util::Client) {
    c.send(json!({"type": "cmd", "v": 0.3, "w": 0.0})).await;
}

/// Drives at 0.3 m/s until the ROS process has printed a line starting with each of
/// `prefixes` (in any order): those lines, in the order of `prefixes`.
async fn drive_until(
    c: &mut crate::util::Client,
    robot: &mut crate::ros1::RosProcess,
    prefixes: &[&str],
) -> Vec<String> {
    let mut seen: Vec<Option<String>> = vec![None; prefixes.len()];
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut beat = tokio::time::interval(Duration::from_millis(50));
    while seen.iter().any(Option::is_none) {
        let left = deadline.saturating_duration_since(Instant::now());
        tokio::select! {
            l = robot.line("", left) => {
                for (k, p) in prefixes.iter().enumerate() {
                    if seen[k].is_none() && l.starts_with(p) {
                        seen[k] = Some(l.clone());
                    }
                }
            }
            _ = beat.tick() => drive(c).await,
        }
    }
    seen.into_iter().flatten().collect()
}

/// `--ros-publish-prediction` and `--ros-publish-alerts`: a rospy node subscribed as RViz
/// and rqt's monitor are (`visualization_msgs/MarkerArray`, `diagnostic_msgs/DiagnosticArray`)
/// sees the path green with no failure sphere and the diagnostics OK while the wall is far,
/// then, driving at it, the path red with a sphere and an ERROR naming the collision; the
/// markers are in `odom`, the frame the robot's pose is in.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rviz_and_rqt_see_the_prediction_and_the_alert() {
    let (mut graph, _proxy, server, mut c) = in_control(
        &["--x", "0", "--y", "0", "--watch-advice"],
        ServeArgs {
            ros_points_topic: Some("/points".into()),
            ros_publish_prediction: Some("/tracksight/prediction".into()),
            ros_publish_alerts: Some("/diagnostics".into()),
            ..Default::default()
        },
    )
    .await;
    let robot = &mut graph.procs[1];
    let far = drive_until(&mut c, robot, &["markers green", "diag 0"]).await;
    let (green, ok) = (&far[0], &far[1]);
    assert!(green.ends_with(" delete odom"), "{green}");
    let near = drive_until(&mut c, robot, &["markers red", "diag 2"]).await;
    let (red, error) = (&near[0], &near[1]);
    assert!(red.ends_with(" add odom"), "{red}");
    eprintln!("ros1: RViz's node saw {green:?} then {red:?}; rqt's saw {ok:?} then {error:?}");
    assert!(
        error.starts_with("diag 2 collision predicted in"),
        "{error}"
    );
    c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0})).await;
    server.stop().await.unwrap();
}

/// The ROS graph (the robot node given `robot_args`), rosbridge and the server given `args`,
/// with a dashboard's client live and in control.
async fn in_control(
    robot_args: &[&str],
    args: ServeArgs,
) -> (
    crate::ros1::RosGraph,
    crate::util::proxy::Proxy,
    crate::util::Server,
    crate::util::Client,
) {
    let (graph, proxy, server) = served_with(robot_args, args).await;
    let mut c = crate::util::Client::connect(&server).await;
    live(&mut c).await;
    c.take_control().await;
    (graph, proxy, server, c)
}
