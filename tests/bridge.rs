//! Robot links as a robot team meets them: `tracksight sim-robot` in its own process over
//! robot-ws, a hand-written robot agent that misbehaves, and a ROS robot behind a
//! rosbridge-protocol relay. Real networks (delay, stalls, outages, shutdown) are in
//! `links.rs`.

use crate::util::{get, hold, Client, Server};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

const S: Duration = Duration::from_secs(1);
const TOKEN: &str = "robot-link-test-token";

fn robot_ws_server_args() -> tracksight::config::ServeArgs {
    tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: "robot-ws".into(),
        token: Some(TOKEN.into()),
        ..Default::default()
    }
}

fn agent(server: &Server) -> std::process::Child {
    crate::util::process::sim_robot(server.addr, TOKEN)
}

/// `sim-robot` in its own process over robot-ws passes the embedded robot's drive test;
/// killed, the server shows the link lost and stops commanding within 500 ms; restarted, it
/// is back.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_simulated_robot_over_robot_ws_drives_like_the_embedded_one_and_its_loss_stops_it() {
    let server = Server::start(robot_ws_server_args()).await;
    let mut robot = agent(&server);
    crate::server::drives_at_speed_and_stops_on_the_deadman(&server).await;

    let mut c = Client::connect(&server).await;
    let live = c.live_telemetry().await;
    let rtt = live["rtt_ms"]
        .as_f64()
        .expect("the link measures its round trip");
    assert!(rtt > 0.0 && rtt < 50.0, "{live}");
    c.take_control().await;
    let mut seq = 0;
    // Driving when the agent dies.
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    // Predictions start where the robot will be when the command reaches it.
    let mut led = None;
    let driving = Instant::now();
    while led.is_none() || driving.elapsed() < Duration::from_millis(500) {
        tokio::select! {
            _ = tick.tick() => {
                seq += 1;
                c.send(json!({"type": "cmd", "v": 0.3, "w": 0.0, "seq": seq})).await;
            }
            m = c.next_or_close(S) => {
                let v = m.expect("open");
                if v["type"] == "prediction" && v["lead_s"].as_f64().is_some_and(|l| l > 0.0) {
                    led = Some(v);
                }
                assert!(driving.elapsed() < 5 * S, "no prediction led by the link's delay");
            }
        }
    }
    let led = led.unwrap();
    assert!(
        led["delay_ms"]
            .as_f64()
            .is_some_and(|d| d > 0.0 && d < 25.0),
        "{}",
        led["delay_ms"]
    );
    robot.kill().unwrap(); // SIGKILL
    let killed = Instant::now();
    let lost = hold(&mut c, (0.3, 0.0), &mut seq, 2 * S, "the link lost", |v| {
        v["type"] == "telemetry" && v["link"] == "lost"
    })
    .await;
    let waited = killed.elapsed();
    assert_eq!(lost["cmd_source"], "link_lost", "{lost}");
    assert_eq!(lost["cmd"]["v"], 0.0, "commands cease: {lost}");
    assert!(
        waited < Duration::from_millis(500),
        "lost shown after {waited:?}"
    );
    eprintln!("link lost shown {waited:?} after the kill");
    let _ = robot.wait();

    // Back: a second connection, live again.
    let mut robot = agent(&server);
    let back = c
        .wait_for(10 * S, "the robot back", |v| {
            v["type"] == "telemetry" && v["link"] == "ok"
        })
        .await;
    assert_eq!(back["connections"], 2, "{back}");
    robot.kill().unwrap();
    let _ = robot.wait();
    server.stop().await.expect("clean shutdown");
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn robot_connect(
    server: &Server,
    token: &str,
) -> Result<Ws, tokio_tungstenite::tungstenite::Error> {
    tokio_tungstenite::connect_async(format!("ws://{}/robot?token={token}", server.addr))
        .await
        .map(|(ws, _)| ws)
}

async fn robot_next(ws: &mut Ws) -> Value {
    loop {
        let m = tokio::time::timeout(2 * S, ws.next())
            .await
            .expect("the server talks to the robot")
            .expect("open")
            .expect("readable");
        if let Message::Text(t) = m {
            return serde_json::from_str(&t).unwrap();
        }
    }
}

fn telemetry(t: f64, x: f64, cmd_seq: u64) -> Message {
    Message::Text(
        json!({"type": "telemetry", "t": t, "pose": {"x": x, "y": 1.0, "yaw": 0.0}, "twist": {"v": 0.0, "w": 0.0}, "cmd_seq": cmd_seq,
               "battery": {"percent": 83.0, "voltage": 24.1}, "imu": {"gyro_z": 0.01}})
            .to_string()
            .into(),
    )
}

/// A robot agent as a team might first write one: wrong token, garbage, a non-JPEG frame, a
/// second robot, going away and coming back. The server answers each with a clear error,
/// stays up, and a robot that comes back is told to stop before anything else.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_robot_link_refuses_wrong_tokens_survives_bad_frames_and_stops_a_returning_robot() {
    let server = Server::start(robot_ws_server_args()).await;
    let err = robot_connect(&server, "wrong").await.unwrap_err();
    assert!(err.to_string().contains("401"), "{err}");

    let mut robot = robot_connect(&server, TOKEN).await.unwrap();
    let first = robot_next(&mut robot).await;
    assert_eq!(
        (first["type"].as_str(), first["v"].as_f64()),
        (Some("cmd"), Some(0.0)),
        "{first}"
    );
    let err = robot_connect(&server, TOKEN).await.unwrap_err();
    assert!(
        err.to_string().contains("409"),
        "one robot at a time: {err}"
    );

    let mut c = Client::connect(&server).await;
    let t = 0.0;
    let x = 1.0;
    // Telemetry at 50 Hz from the test's robot while the checks run.
    robot.send(telemetry(t, x, 0)).await.unwrap();
    c.live_telemetry().await;
    c.take_control().await;
    c.send(json!({"type": "cmd", "v": 0.3, "w": 0.0, "seq": 7}))
        .await;
    let (t, x) = bad_frames_get_errors_and_commands_still_flow(&mut robot, &mut c, (t, x)).await;
    // The good frames between the bad ones moved the pose; the link stayed up.
    robot.send(telemetry(t + 0.02, x + 0.006, 7)).await.unwrap();
    let tel = c
        .wait_for(2 * S, "the latest pose", |v| {
            v["type"] == "telemetry" && v["pose"]["x"].as_f64().unwrap() > x - 0.001
        })
        .await;
    assert_eq!(tel["link"], "ok", "bad frames do not break the link: {tel}");
    assert_eq!(
        tel["battery"],
        json!({"percent": 83.0, "voltage": 24.1}),
        "passed on: {tel}"
    );
    assert_eq!(tel["imu"]["gyro_z"], 0.01);

    // A camera frame is on the API as it came.
    a_camera_frame_is_on_the_api(&server, &mut robot, (t, x)).await;

    // The robot goes away: lost at once, commands cease.
    robot.close(None).await.unwrap();
    let lost = c
        .wait_for(S, "link lost", |v| {
            v["type"] == "telemetry" && v["link"] == "lost"
        })
        .await;
    assert_eq!(lost["cmd_source"], "link_lost", "{lost}");
    // It comes back while the operator still holds 0.3 m/s: the first word is a stop.
    c.send(json!({"type": "cmd", "v": 0.3, "w": 0.0, "seq": 8}))
        .await;
    let mut robot = robot_connect(&server, TOKEN).await.unwrap();
    let first = robot_next(&mut robot).await;
    assert_eq!(
        (first["type"].as_str(), first["v"].as_f64()),
        (Some("cmd"), Some(0.0)),
        "{first}"
    );
    let (status, body) = get(server.addr, "/api/health").await;
    assert!(status == 200 || status == 503, "{status} {body}");
    server.stop().await.expect("clean shutdown");
}

/// Bad frames (garbage, telemetry without a pose, a non-JPEG image) amid good telemetry
/// from `robot` (its clock `t` and position `x` advanced, and returned) while the operator
/// drives: the command still reaches the robot, each bad frame an error.
async fn bad_frames_get_errors_and_commands_still_flow(
    robot: &mut Ws,
    c: &mut Client,
    (mut t, mut x): (f64, f64),
) -> (f64, f64) {
    let mut got_cmd = false;
    let mut errors = Vec::new();
    let bad: Vec<Message> = vec![
        Message::Text("not json".into()),
        Message::Text(json!({"type": "telemetry", "t": 1.0}).to_string().into()),
        Message::Binary(vec![1u8, 2, 3].into()),
    ];
    let mut bad = bad.into_iter();
    let deadline = Instant::now() + 5 * S;
    while !(got_cmd && errors.len() >= 3) {
        assert!(
            Instant::now() < deadline,
            "cmd {got_cmd}, errors {errors:?}"
        );
        t += 0.02;
        x += 0.006;
        robot.send(telemetry(t, x, 7)).await.unwrap();
        if let Some(b) = bad.next() {
            robot.send(b).await.unwrap();
        }
        c.send(json!({"type": "cmd", "v": 0.3, "w": 0.0, "seq": 7}))
            .await;
        while let Ok(Some(Ok(Message::Text(m)))) =
            tokio::time::timeout(Duration::from_millis(20), robot.next()).await
        {
            let v: Value = serde_json::from_str(&m).unwrap();
            match v["type"].as_str() {
                Some("cmd") if v["seq"] == 7 && v["v"] == 0.3 => got_cmd = true,
                Some("error") => errors.push(v["code"].as_str().unwrap().to_string()),
                Some("ping") => {
                    let pong = json!({"type": "pong", "id": v["id"]}).to_string();
                    robot.send(Message::Text(pong.into())).await.unwrap();
                }
                _ => {}
            }
        }
    }
    errors.sort();
    assert_eq!(
        errors,
        ["bad_frame", "bad_message", "bad_message"],
        "{errors:?}"
    );
    (t, x)
}

/// A camera frame from `robot` is on the API as it came (telemetry at `t`, `x` meanwhile).
async fn a_camera_frame_is_on_the_api(server: &Server, robot: &mut Ws, (t, x): (f64, f64)) {
    let jpeg = tracksight::bridge::test_jpeg(64, 48);
    robot
        .send(Message::Binary(jpeg.clone().into()))
        .await
        .unwrap();
    let deadline = Instant::now() + 2 * S;
    loop {
        let (status, _) = get(server.addr, "/api/camera.jpg").await;
        if status == 200 {
            break;
        }
        assert!(Instant::now() < deadline, "no camera frame: {status}");
        robot.send(telemetry(t, x, 7)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// A ROS robot through rosbridge: `/cmd_vel` carries the commanded twist, `/odom` moves the
/// pose on the dashboard.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ros_robot_through_rosbridge_gets_cmd_vel_and_reports_odom() {
    let peer = crate::util::rosbridge::Relay::start(Default::default()).await;
    let relay = peer.addr;
    // The robot side: subscribes /cmd_vel, publishes /odom at 50 Hz integrating what it got.
    let (robot, mut cmds_rx) = a_ros_robot(relay).await;
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: format!("rosbridge://{relay}"),
        ros_camera_topic: Some("/camera/image/compressed".into()),
        ..Default::default()
    })
    .await;
    let mut c = Client::connect(&server).await;
    let hello = c.wait_for(S, "hello", |v| v["type"] == "hello").await;
    assert_eq!(hello["bridge"], "rosbridge");
    let t0 = c.live_telemetry().await;
    let x0 = t0["pose"]["x"].as_f64().unwrap();
    assert!((x0 - 2.0).abs() < 0.05, "the pose is the odometry's: {t0}");
    c.take_control().await;
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let start = Instant::now();
    let mut seq = 0;
    while start.elapsed() < Duration::from_millis(1500) {
        tick.tick().await;
        seq += 1;
        c.send(json!({"type": "cmd", "v": 0.3, "w": 0.2, "seq": seq}))
            .await;
    }
    let mut seen = Vec::new();
    while let Ok(vw) = cmds_rx.try_recv() {
        seen.push(vw);
    }
    assert!(
        seen.iter()
            .filter(|(v, w)| (*v - 0.3).abs() < 1e-9 && (*w - 0.2).abs() < 1e-9)
            .count()
            >= 15,
        "/cmd_vel at 20 Hz carries the command: {seen:?}"
    );
    assert_eq!(seen.first(), Some(&(0.0, 0.0)), "the first word is a stop");
    let moved = c
        .wait_for(2 * S, "odometry moving the pose", |v| {
            v["type"] == "telemetry" && v["pose"]["x"].as_f64().unwrap() > x0 + 0.2
        })
        .await;
    assert!(
        (moved["twist"]["v"].as_f64().unwrap() - 0.3).abs() < 1e-6,
        "{moved}"
    );
    assert!(
        moved["rtt_ms"].as_f64().is_some(),
        "pings measure the round trip: {moved}"
    );
    a_compressed_image_reaches_the_camera_card(relay, &server).await;
    the_dropped_link_comes_back(&peer, &mut c, &mut seq, &mut cmds_rx).await;
    server.stop().await.expect("clean shutdown");
    robot.abort();
}

/// The robot side of rosbridge at `relay`: subscribes /cmd_vel, publishes /odom at 50 Hz
/// integrating what it got (from (2, 3) facing east); every /cmd_vel (v, w) it got comes out.
async fn a_ros_robot(
    relay: std::net::SocketAddr,
) -> (
    tokio::task::JoinHandle<()>,
    tokio::sync::mpsc::UnboundedReceiver<(f64, f64)>,
) {
    let (mut ros, _) = tokio_tungstenite::connect_async(format!("ws://{relay}"))
        .await
        .unwrap();
    ros.send(Message::Text(
        json!({"op": "subscribe", "topic": "/cmd_vel", "type": "geometry_msgs/Twist"})
            .to_string()
            .into(),
    ))
    .await
    .unwrap();
    let (cmds_tx, cmds_rx) = tokio::sync::mpsc::unbounded_channel::<(f64, f64)>();
    let robot = tokio::spawn(async move {
        let (mut x, mut y, mut yaw, mut v, mut w) = (2.0f64, 3.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        let mut k = 0u64;
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    k += 1;
                    x += v * yaw.cos() * 0.02;
                    y += v * yaw.sin() * 0.02;
                    yaw += w * 0.02;
                    let odom = json!({"op": "publish", "topic": "/odom", "msg": {
                        "header": {"stamp": {"sec": k / 50, "nanosec": (k % 50) * 20_000_000}, "frame_id": "odom"},
                        "child_frame_id": "base_link",
                        "pose": {"pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": (yaw / 2.0).sin(), "w": (yaw / 2.0).cos()}}},
                        "twist": {"twist": {"linear": {"x": v, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": w}}}
                    }});
                    if ros.send(Message::Text(odom.to_string().into())).await.is_err() { break; }
                }
                m = ros.next() => match m {
                    Some(Ok(Message::Text(t))) => {
                        let m: Value = serde_json::from_str(&t).unwrap();
                        if m["topic"] == "/cmd_vel" {
                            v = m["msg"]["linear"]["x"].as_f64().unwrap();
                            w = m["msg"]["angular"]["z"].as_f64().unwrap();
                            let _ = cmds_tx.send((v, w));
                        }
                    }
                    None | Some(Err(_)) => break,
                    _ => {}
                }
            }
        }
    });
    (robot, cmds_rx)
}

/// A sensor_msgs/CompressedImage (base64 data, as rosbridge sends uint8[]) published at
/// `relay` reaches the Camera card's endpoint as the JPEG it carries.
async fn a_compressed_image_reaches_the_camera_card(relay: std::net::SocketAddr, server: &Server) {
    let jpeg = tracksight::bridge::test_jpeg(320, 240);
    let (mut cam, _) = tokio_tungstenite::connect_async(format!("ws://{relay}"))
        .await
        .unwrap();
    use base64::Engine;
    let data = base64::engine::general_purpose::STANDARD.encode(&jpeg);
    let deadline = Instant::now() + 2 * S;
    loop {
        let m = json!({"op": "publish", "topic": "/camera/image/compressed", "msg": {"format": "jpeg", "data": data}});
        cam.send(Message::Text(m.to_string().into())).await.unwrap();
        let (status, _) = get(server.addr, "/api/camera.jpg").await;
        if status == 200 {
            break;
        }
        assert!(Instant::now() < deadline, "no camera frame: {status}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// rosbridge drops the link: it comes back by itself (at once: the first attempt after a
/// loss does not wait), and the operator's command flows again.
async fn the_dropped_link_comes_back(
    peer: &crate::util::rosbridge::Relay,
    c: &mut Client,
    seq: &mut u64,
    cmds_rx: &mut tokio::sync::mpsc::UnboundedReceiver<(f64, f64)>,
) {
    peer.kick();
    let back = hold(c, (0.3, 0.2), seq, 10 * S, "the link back", |v| {
        v["type"] == "telemetry" && v["link"] == "ok" && v["connections"] == 2
    })
    .await;
    assert_eq!(back["connections"], 2, "{back}");
    while cmds_rx.try_recv().is_ok() {}
    let deadline = Instant::now() + 2 * S;
    loop {
        *seq += 1;
        c.send(json!({"type": "cmd", "v": 0.3, "w": 0.2, "seq": *seq}))
            .await;
        tokio::time::sleep(Duration::from_millis(50)).await;
        if std::iter::from_fn(|| cmds_rx.try_recv().ok()).any(|vw| vw == (0.3, 0.2)) {
            break;
        }
        assert!(Instant::now() < deadline, "no command after reconnecting");
    }
}

/// `sim-robot` sends its depth camera's images over robot-ws: with `--map live` the server
/// maps the ground ahead of it from them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robot_ws_depth_frames_from_sim_robot_build_the_live_map() {
    let server = Server::start(tracksight::config::ServeArgs {
        map: Some(tracksight::mapping::MapMode::Live),
        ..robot_ws_server_args()
    })
    .await;
    let mut robot = agent(&server);
    let mut c = Client::connect(&server).await;
    let at = c.live_telemetry().await;
    let (x, y) = crate::util::pose_xy(&at);
    // The flat terrain, 2 m ahead of the robot (heading +x): seen at ground level.
    let mut map = crate::util::SeenMap::default();
    let level = |m: &crate::util::SeenMap| m.height_at(x + 2.0, y).is_some_and(|h| h.abs() < 0.03);
    assert!(
        map.follow(&mut c, 10.0, level).await,
        "ground 2 m ahead mapped at {:?}",
        map.height_at(x + 2.0, y)
    );
    robot.kill().unwrap();
    let _ = robot.wait();
    server.stop().await.unwrap();
}

/// A ROS robot's `sensor_msgs/PointCloud2` through the rosbridge peer maps the wall it
/// shows, in the robot's frame placed by its odometry; asked for with rosbridge's `cbor`
/// compression, it comes as CBOR binary frames.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rosbridge_point_cloud_builds_the_live_map() {
    let peer = crate::util::rosbridge::Relay::start(crate::util::rosbridge::RelayOptions {
        robot: Some((2.0, 3.0)),
        points_topic: Some("/camera/depth/points".into()),
        ..Default::default()
    })
    .await;
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: format!("rosbridge://{}", peer.addr),
        ros_points_topic: Some("/camera/depth/points".into()),
        map: Some(tracksight::mapping::MapMode::Live),
        no_gamepad: true,
        ..Default::default()
    })
    .await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    // The wall's face 2 m ahead of (2, 3) keeps its top; the ground before it is level.
    let mut map = crate::util::SeenMap::default();
    let seen = |m: &crate::util::SeenMap| {
        m.height_at(4.0, 3.0)
            .is_some_and(|h| (h - 0.4).abs() < 0.03)
            && m.height_at(3.0, 3.0).is_some_and(|h| h.abs() < 0.03)
    };
    assert!(
        map.follow(&mut c, 10.0, seen).await,
        "wall top at {:?}, ground at {:?}",
        map.height_at(4.0, 3.0),
        map.height_at(3.0, 3.0)
    );
    assert!(
        crate::util::rosbridge::CBOR_SENT.load(std::sync::atomic::Ordering::SeqCst) > 0,
        "the cloud came as CBOR"
    );
    server.stop().await.unwrap();
}

/// Camera frames name their camera (issue 43, rear view): a robot-ws agent sends its front
/// camera as plain JPEGs (as agents before camera names do) and its rear one tagged `rear`
/// (TSC1); a dashboard is told of each frame with its camera's name and fetches each
/// camera's latest from `/api/camera.jpg?camera=`. A tag naming a camera badly, and a fifth
/// camera, get `bad_frame` and change nothing; the link stays up.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robot_ws_front_and_rear_frames_reach_dashboards_named_by_camera() {
    use tracksight::bridge::robot_ws::tag_frame;
    use tracksight::bridge::test_jpeg;
    let server = Server::start(robot_ws_server_args()).await;
    let mut robot = robot_connect(&server, TOKEN).await.unwrap();
    let mut c = Client::connect(&server).await;
    let (front, rear) = (test_jpeg(64, 48), test_jpeg(32, 24));
    let other = test_jpeg(16, 16);
    let mut frames = vec![
        front.clone(),
        tag_frame("rear", &rear),
        tag_frame("Rear camera", &other),
        tag_frame("left", &other),
        tag_frame("right", &other),
        // The fifth camera (front, rear, left, right, mast).
        tag_frame("mast", &other),
    ]
    .into_iter();
    let mut notes = std::collections::BTreeMap::<String, Value>::new();
    let mut errors = Vec::new();
    let mut t = 0.0;
    let deadline = Instant::now() + 5 * S;
    while !(notes.contains_key("front") && notes.contains_key("rear") && errors.len() >= 2) {
        assert!(
            Instant::now() < deadline,
            "notes {notes:?}, errors {errors:?}"
        );
        t += 0.02;
        robot.send(telemetry(t, 1.0, 0)).await.unwrap();
        if let Some(f) = frames.next() {
            robot.send(Message::Binary(f.into())).await.unwrap();
        }
        while let Ok(Some(Ok(Message::Text(m)))) =
            tokio::time::timeout(Duration::from_millis(10), robot.next()).await
        {
            let v: Value = serde_json::from_str(&m).unwrap();
            match v["type"].as_str() {
                Some("error") => errors.push(v),
                Some("ping") => {
                    let pong = json!({"type": "pong", "id": v["id"]}).to_string();
                    robot.send(Message::Text(pong.into())).await.unwrap();
                }
                _ => {}
            }
        }
        while let Ok(Ok(v)) =
            tokio::time::timeout(Duration::from_millis(10), c.next_or_close(S)).await
        {
            if v["type"] == "camera" {
                notes.insert(v["camera"].as_str().unwrap().to_string(), v);
            }
        }
    }
    assert!(
        notes["rear"]["seq"].as_u64() > notes["front"]["seq"].as_u64(),
        "each frame its own seq: {notes:?}"
    );
    let codes: Vec<&str> = errors.iter().map(|e| e["code"].as_str().unwrap()).collect();
    assert_eq!(codes, ["bad_frame", "bad_frame"], "{errors:?}");
    let said = |k: usize| errors[k]["message"].as_str().unwrap().to_string();
    assert!(said(0).contains("\"Rear camera\""), "{}", said(0));
    assert!(said(1).contains("at most 4 cameras"), "{}", said(1));
    // Each camera's latest frame, as it came; the front one without asking.
    let lossy = |b: &[u8]| String::from_utf8_lossy(b).to_string();
    for (path, jpeg) in [
        ("/api/camera.jpg", &front),
        ("/api/camera.jpg?camera=front", &front),
        ("/api/camera.jpg?camera=rear", &rear),
    ] {
        let (status, body) = get(server.addr, path).await;
        assert_eq!((status, body == lossy(jpeg)), (200, true), "{path}");
    }
    let (status, body) = get(server.addr, "/api/camera.jpg?camera=mast").await;
    assert_eq!(status, 404, "the refused camera is not kept: {body}");
    assert!(body.contains("mast camera"), "{body}");
    robot.send(telemetry(t + 0.02, 1.0, 0)).await.unwrap();
    let tel = c.telemetry().await;
    assert_eq!(tel["link"], "ok", "bad frames do not break the link: {tel}");
    server.stop().await.expect("clean shutdown");
}

/// `sim-robot` renders its rear camera (the robot description's `sensors.rear_camera`) and
/// sends it over robot-ws tagged `rear`: the dashboard is told of rear frames, and
/// `/api/camera.jpg?camera=rear` serves them (it has no front camera: the dashboard renders
/// that view itself).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sim_robot_sends_its_rear_camera_over_robot_ws() {
    let server = Server::start(robot_ws_server_args()).await;
    let mut robot = agent(&server);
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    let first = c
        .wait_for(5 * S, "a rear camera frame", |v| {
            v["type"] == "camera" && v["camera"] == "rear"
        })
        .await;
    // Eight frames a second: the notes of the next two seconds.
    let mut last = first["seq"].as_u64().unwrap();
    let mut n = 0;
    let until = Instant::now() + 2 * S;
    while let Ok(Ok(v)) = tokio::time::timeout(
        until.saturating_duration_since(Instant::now()),
        c.next_or_close(3 * S),
    )
    .await
    {
        if v["type"] == "camera" && v["camera"] == "rear" {
            let seq = v["seq"].as_u64().unwrap();
            assert!(seq > last, "each frame once: {seq} after {last}");
            (last, n) = (seq, n + 1);
        }
    }
    assert!((12..=20).contains(&n), "{n} rear frames in 2 s");
    let (status, body) = get(server.addr, "/api/camera.jpg?camera=rear").await;
    assert_eq!(status, 200, "{body}");
    let (status, _) = get(server.addr, "/api/camera.jpg").await;
    assert_eq!(
        status, 404,
        "no front camera frames from the simulated robot"
    );
    robot.kill().unwrap();
    let _ = robot.wait();
    server.stop().await.unwrap();
}
