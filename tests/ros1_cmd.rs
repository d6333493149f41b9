//! Commands as today's ROS controllers take them (issue 46, item 1), against Debian's ROS 1:
//! a rospy robot whose `/cmd_vel` is `geometry_msgs/TwistStamped` (as ROS 2 Jazzy's
//! `diff_drive_controller` takes it), behind the rosbridge peer and a delaying network.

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
