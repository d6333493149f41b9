//! ROS 2 typed recordings (`--record-ros2`, `--record-ros2-only`; issue 46, item 4), read
//! back by Foxglove's ROS 2 decoder for Python (`mcap-ros2-support`), which parses each
//! channel's `ros2msg` schema text and decodes every CDR message by it.

use super::*;

/// Drives toward the road barrier until a collision is predicted, a little longer (so that
/// the warning is recorded more than once), then stops.
async fn drive_to_a_warning(c: &mut Client) {
    c.take_control().await;
    let mut seq = 0;
    crate::util::hold(
        c,
        (0.3, 0.0),
        &mut seq,
        10 * S,
        "a collision predicted",
        |v| v["type"] == "prediction" && v["verdict"] == "collision",
    )
    .await;
    hold(c, 0.3, 0.0, 0.5, &mut seq).await;
    hold(c, 0.0, 0.0, 0.3, &mut seq).await;
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

/// `serve --record DIR --record-ros2`: ROS 2's channels beside the JSON ones, every message
/// decoded by mcap-ros2-support with no failure; `/odom`'s poses are the JSON
/// `/telemetry`'s, message for message; the warning is in the markers and the diagnostics.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ros2_channels_decode_with_foxgloves_decoder_and_agree_with_the_json() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(ServeArgs {
        record: Some(dir.path().to_path_buf()),
        record_ros2: true,
        ..facing_barrier(6.3)
    })
    .await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    drive_to_a_warning(&mut c).await;
    server.stop().await.expect("clean shutdown");

    let file = crate::util::the_recording_in(dir.path());
    let r = crate::util::read_with_python_ros2(&file);
    eprintln!(
        "ros2 channels: {}; markers {}; diagnostics {}",
        r["topics"], r["markers"], r["diagnostics"]
    );
    assert_eq!(r["failures"], json!([]), "messages that did not decode");
    assert_eq!(
        r["profile"], "",
        "JSON channels too: not a ros2-profile file"
    );
    assert!(
        r["json_topics"].as_u64().unwrap() > 100,
        "{}",
        r["json_topics"]
    );
    for (topic, schema) in [
        ("/cmd_vel", "geometry_msgs/msg/Twist"),
        ("/odom", "nav_msgs/msg/Odometry"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
        ("/imu", "sensor_msgs/msg/Imu"),
        (
            "/tracksight/prediction",
            "visualization_msgs/msg/MarkerArray",
        ),
        ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
    ] {
        let t = &r["topics"][topic];
        assert_eq!(t["schema"], schema, "{topic}: {t}");
        assert_eq!(
            (&t["schema_encoding"], &t["message_encoding"]),
            (&json!("ros2msg"), &json!("cdr")),
            "{topic}"
        );
        assert!(t["count"].as_u64().unwrap() > 0, "{topic}: {t}");
    }
    // The same poses, at the same publish times.
    let (odom, telemetry) = (
        r["odom"].as_array().unwrap(),
        r["telemetry"].as_array().unwrap(),
    );
    assert!(odom.len() > 20, "{} odometry messages", odom.len());
    assert_eq!(odom.len(), telemetry.len());
    let mut moved: f64 = 0.0;
    for (o, t) in odom.iter().zip(telemetry) {
        let (o, t): (Vec<f64>, Vec<f64>) = (
            serde_json::from_value(o.clone()).unwrap(),
            serde_json::from_value(t.clone()).unwrap(),
        );
        assert_eq!(o[0], t[0], "publish times");
        for k in 1..4 {
            assert!((o[k] - t[k]).abs() < 1e-9, "position {k}: {o:?} vs {t:?}");
        }
        for k in 4..7 {
            assert!(angle_diff(o[k], t[k]) < 1e-9, "angle {k}: {o:?} vs {t:?}");
        }
        moved = moved.max((o[2] - telemetry[0][2].as_f64().unwrap()).abs());
    }
    assert!(moved > 0.1, "the robot drove {moved} m");
    let v: Vec<f64> = serde_json::from_value(r["cmd_vel"]["v"].clone()).unwrap();
    assert!(v.iter().any(|v| *v > 0.29), "the drive's commands: {v:?}");
    let tf = r["tf_pairs"].as_array().unwrap();
    for pair in [json!(["map", "odom"]), json!(["odom", "base_link"])] {
        assert!(tf.contains(&pair), "{pair} in {tf:?}");
    }
    let m = &r["markers"];
    assert_eq!(m["frames"], json!(["map"]));
    assert!(m["green"].as_u64().unwrap() > 0, "a safe path at rest: {m}");
    assert!(
        m["red"].as_u64().unwrap() > 0,
        "the warning's red path: {m}"
    );
    assert!(m["spheres"].as_u64().unwrap() > 0, "the failure point: {m}");
    let d = &r["diagnostics"];
    let levels: Vec<u64> = serde_json::from_value(d["levels"].clone()).unwrap();
    assert!(levels.contains(&0) && levels.contains(&2), "{d}");
    assert!(
        d["messages"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s.as_str().unwrap().starts_with("collision predicted in")),
        "{d}"
    );
}

/// `--record-ros2-only` with `--ros-cmd-type twist-stamped`: a `ros2`-profile file of ROS 2
/// channels alone, `/cmd_vel` stamped in `base_link`; `tracksight replay` says why it cannot
/// replay it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ros2_only_recordings_are_ros2_profile_files() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(ServeArgs {
        record_ros2_only: true,
        ros_cmd_type: tracksight::bridge::rosbridge::CmdType::TwistStamped,
        ..recording_to(dir.path())
    })
    .await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    c.take_control().await;
    let mut seq = 0;
    hold(&mut c, 0.4, 0.2, 1.0, &mut seq).await;
    server.stop().await.expect("clean shutdown");

    let file = crate::util::the_recording_in(dir.path());
    let r = crate::util::read_with_python_ros2(&file);
    assert_eq!(r["failures"], json!([]));
    assert_eq!(r["profile"], "ros2");
    assert_eq!(r["json_topics"], 0, "no JSON channel");
    assert_eq!(
        r["topics"]["/cmd_vel"]["schema"],
        "geometry_msgs/msg/TwistStamped"
    );
    let frames = r["cmd_vel"]["frames"].as_array().unwrap();
    assert!(!frames.is_empty() && frames.iter().all(|f| f == "base_link"));
    assert!(r["odom"].as_array().unwrap().len() > 10);
    let bytes = std::fs::read(&file).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    assert!(summary
        .channels
        .values()
        .all(|ch| ch.message_encoding == "cdr"));
    let err = tracksight::replay::Log::parse(&bytes, "only.mcap").unwrap_err();
    assert!(err.to_string().contains("ros2 bag play"), "{err}");
}
