//! Robot links over networks that are not loopback (issue 14): a TCP proxy written in the
//! test (`util::proxy`) adds delay, stalls and outages between tracksight and the robot
//! side; the robot side is the test's rosbridge peer with a kinematic ROS robot
//! (`util::rosbridge`), `tracksight sim-robot`, or a hand-written robot-ws agent. Shutdown
//! is tested on the real `tracksight serve` process, signalled as a user or systemd would.

use crate::util::process::ServeProcess;
use crate::util::proxy::Proxy;
use crate::util::rosbridge::{Relay, RelayOptions};
use crate::util::{get, hold, Client, Server};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

const S: Duration = Duration::from_secs(1);
const TOKEN: &str = crate::util::process::TOKEN;
const DELAYS_MS: [u64; 3] = [5, 20, 100];

fn ros_args(addr: SocketAddr) -> tracksight::config::ServeArgs {
    tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: format!("rosbridge://{addr}"),
        no_gamepad: true,
        ..Default::default()
    }
}

fn ros_robot() -> RelayOptions {
    RelayOptions {
        robot: Some((2.0, 3.0)),
        ..Default::default()
    }
}

/// Drives until the robot side has had `v` on `/cmd_vel` and the dashboard shows it moved.
async fn drives_through(c: &mut Client, relay: &Relay, seq: &mut u64) {
    let x0 = c.live_telemetry().await["pose"]["x"].as_f64().unwrap();
    c.take_control().await;
    hold(c, (0.3, 0.0), seq, 5 * S, "the robot moving", |m| {
        m["type"] == "telemetry" && m["pose"]["x"].as_f64().unwrap() > x0 + 0.1
    })
    .await;
    assert!(relay.cmds().iter().any(|&(_, v, _)| v == 0.3));
}

/// Takes control and drives at 0.3 m/s until the dashboard shows the robot 10 cm on; the
/// last command's `seq`.
async fn drives_off(c: &mut Client) -> u64 {
    let x0 = c.live_telemetry().await["pose"]["x"].as_f64().unwrap();
    c.take_control().await;
    let mut seq = 0;
    hold(c, (0.3, 0.0), &mut seq, 5 * S, "the robot moving", |m| {
        m["type"] == "telemetry" && m["pose"]["x"].as_f64().unwrap() > x0 + 0.1
    })
    .await;
    seq
}

/// rosbridge over 5, 20 and 100 ms each way: connected within 2 s plus the delay, driving,
/// and one connection attempt only (command traffic never restarts it).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rosbridge_connects_and_drives_through_delay_with_a_single_attempt() {
    for delay_ms in DELAYS_MS {
        let delay = Duration::from_millis(delay_ms);
        let relay = Relay::start(ros_robot()).await;
        let proxy = Proxy::start(relay.addr, delay).await;
        let started = Instant::now();
        let server = Server::start(ros_args(proxy.addr)).await;
        let mut c = Client::connect(&server).await;
        c.wait_for(2 * S + delay, "the link up", |v| {
            v["type"] == "telemetry" && v["link"] == "ok"
        })
        .await;
        let connect = started.elapsed();
        assert!(connect < 2 * S + delay, "{delay_ms} ms: {connect:?}");
        let mut seq = 0;
        drives_through(&mut c, &relay, &mut seq).await;
        assert_eq!(
            proxy.accepted(),
            1,
            "{delay_ms} ms: one connection attempt, not one per command"
        );
        eprintln!("rosbridge through {delay_ms} ms: connected in {connect:?}");
        server.stop().await.expect("clean shutdown");
    }
}

/// `tracksight sim-robot` to a server over 5, 20 and 100 ms each way: connected, driving,
/// one attempt.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sim_robot_connects_and_drives_through_delay_with_a_single_attempt() {
    for delay_ms in DELAYS_MS {
        let delay = Duration::from_millis(delay_ms);
        let server = Server::start(tracksight::config::ServeArgs {
            terrain: Some("flat".into()),
            bridge: "robot-ws".into(),
            token: Some(TOKEN.into()),
            no_gamepad: true,
            ..Default::default()
        })
        .await;
        let proxy = Proxy::start(server.addr, delay).await;
        let started = Instant::now();
        let mut agent = crate::util::process::sim_robot(proxy.addr, TOKEN);
        let mut c = Client::connect(&server).await;
        c.wait_for(2 * S + delay, "the robot linked", |v| {
            v["type"] == "telemetry" && v["link"] == "ok"
        })
        .await;
        let connect = started.elapsed();
        let mut seq = drives_off(&mut c).await;
        assert_eq!(proxy.accepted(), 1, "{delay_ms} ms: one connection attempt");
        eprintln!(
            "sim-robot through {delay_ms} ms: linked in {connect:?} (process start included)"
        );
        if delay_ms == 20 {
            // The network hangs both ways: each side finds the other dead within 1.5 s, and
            // the agent links again once bytes flow.
            proxy.stall(true);
            let hung = Instant::now();
            hold(
                &mut c,
                (0.3, 0.0),
                &mut seq,
                3 * S,
                "the robot dropped",
                |m| m["type"] == "telemetry" && m["link"] == "lost",
            )
            .await;
            assert!(
                hung.elapsed() < Duration::from_millis(1500),
                "{:?}",
                hung.elapsed()
            );
            proxy.stall(false);
            hold(&mut c, (0.3, 0.0), &mut seq, 6 * S, "the robot back", |m| {
                m["type"] == "telemetry" && m["link"] == "ok" && m["connections"] == 2
            })
            .await;
        }
        agent.kill().unwrap();
        let _ = agent.wait();
        server.stop().await.expect("clean shutdown");
    }
}

/// A rosbridge that stops answering (the proxy holds every byte, the sockets stay open) is
/// dropped within 1.5 s, its round trip unknown meanwhile; when it answers again the link
/// comes back by itself and the operator drives again. While the peer is away for good,
/// attempts follow the backoff (at most one per step).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hung_rosbridge_is_dropped_within_1_5_s_and_the_link_returns_when_it_answers() {
    let relay = Relay::start(ros_robot()).await;
    let proxy = Proxy::start(relay.addr, Duration::from_millis(5)).await;
    let server = Server::start(ros_args(proxy.addr)).await;
    let mut c = Client::connect(&server).await;
    let mut seq = 0;
    drives_through(&mut c, &relay, &mut seq).await;
    let live = c.live_telemetry().await;
    assert!(live["rtt_ms"].as_f64().is_some(), "{live}");

    proxy.stall(true);
    let hung = Instant::now();
    hold(
        &mut c,
        (0.3, 0.0),
        &mut seq,
        3 * S,
        "the link dropped",
        |m| m["type"] == "telemetry" && m["link"] == "lost",
    )
    .await;
    let dropped = hung.elapsed();
    assert!(dropped < Duration::from_millis(1500), "{dropped:?}");
    // Away for 2 s more: the round trip is unknown, never the last figure.
    let away = Instant::now();
    hold(&mut c, (0.3, 0.0), &mut seq, 4 * S, "2 s of outage", |m| {
        if m["type"] == "telemetry" {
            assert_eq!(m["rtt_ms"], Value::Null, "{m}");
            assert_eq!(m["link"], "lost", "{m}");
        }
        away.elapsed() > 2 * S
    })
    .await;
    let attempts_while_hung = proxy.accepted() - 1;
    // Attempts time out at 3 s each: at most one more since the drop.
    assert!(attempts_while_hung <= 2, "{attempts_while_hung}");

    proxy.stall(false);
    let back = Instant::now();
    hold(&mut c, (0.3, 0.0), &mut seq, 6 * S, "driving again", |m| {
        m["type"] == "telemetry" && m["link"] == "ok" && m["connections"].as_u64() >= Some(2)
    })
    .await;
    let relinked = back.elapsed();
    // The old connection's held bytes reach the peer at once when released: count only
    // commands well after the new link is up.
    let fresh = Instant::now() + Duration::from_millis(50);
    hold(
        &mut c,
        (0.3, 0.0),
        &mut seq,
        3 * S,
        "/cmd_vel again",
        |_| {
            relay
                .cmds()
                .iter()
                .any(|&(at, v, _)| at > fresh && v == 0.3)
        },
    )
    .await;
    let driving = back.elapsed();
    eprintln!("hung rosbridge: dropped after {dropped:?}; back {relinked:?} and driving {driving:?} after it answered again");

    // An outage (connections refused at once): attempts at most one per backoff step
    // (>= 125 ms, doubling to a 2 s cap), never a storm.
    proxy.down(true);
    let before = proxy.accepted();
    let outage = Instant::now();
    hold(&mut c, (0.0, 0.0), &mut seq, 6 * S, "4 s of outage", |_| {
        outage.elapsed() > 4 * S
    })
    .await;
    let tries = proxy.accepted() - before;
    assert!((2..=8).contains(&tries), "{tries} attempts in 4 s");
    server.stop().await.expect("clean shutdown");
}

/// Waits for telemetry whose link error contains `what`; returns the error.
async fn link_error(c: &mut Client, what: &str) -> String {
    let m = c
        .wait_for(5 * S, what, |v| {
            v["type"] == "telemetry" && v["link_error"].as_str().is_some_and(|e| e.contains(what))
        })
        .await;
    m["link_error"].as_str().unwrap().to_string()
}

/// A misconfigured robot is loud: a command topic of another type (rosapi says so), an
/// advertise rosbridge refuses, no odometry: each is a link error in plain words on the
/// dashboard's telemetry and in `/api/health`. ROS 2 type names pass as ROS 1's.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_misconfigured_ros_robot_is_a_link_error_in_plain_words() {
    let types = |cmd: &str| {
        Some(
            [
                ("/cmd_vel".to_string(), cmd.to_string()),
                ("/odom".to_string(), "nav_msgs/msg/Odometry".to_string()),
            ]
            .into(),
        )
    };
    // The right types, in ROS 2's spelling: no error.
    let relay = Relay::start(RelayOptions {
        topic_types: types("geometry_msgs/msg/Twist"),
        ..ros_robot()
    })
    .await;
    let server = Server::start(ros_args(relay.addr)).await;
    let mut c = Client::connect(&server).await;
    let live = c.live_telemetry().await;
    assert_eq!(live["link_error"], Value::Null, "{live}");
    let (status, body) = get(server.addr, "/api/health").await;
    assert_eq!(status, 200, "{body}");
    server.stop().await.unwrap();

    let relay = Relay::start(RelayOptions {
        topic_types: types("sensor_msgs/Imu"),
        ..ros_robot()
    })
    .await;
    let server = Server::start(ros_args(relay.addr)).await;
    let mut c = Client::connect(&server).await;
    let e = link_error(
        &mut c,
        "/cmd_vel has type sensor_msgs/Imu on the robot, not geometry_msgs/Twist",
    )
    .await;
    let (status, body) = get(server.addr, "/api/health").await;
    let health: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(status, 503, "{body}");
    assert_eq!(health["link_error"], e.as_str(), "{body}");
    server.stop().await.unwrap();

    let refusal = "Tried to register topic /cmd_vel with type geometry_msgs/Twist but it is already established with type sensor_msgs/Imu";
    let relay = Relay::start(RelayOptions {
        refuse_advertise: Some(refusal.into()),
        ..ros_robot()
    })
    .await;
    let server = Server::start(ros_args(relay.addr)).await;
    let mut c = Client::connect(&server).await;
    let e = link_error(&mut c, "rosbridge refused").await;
    assert!(e.contains(refusal), "{e}");
    server.stop().await.unwrap();

    // No odometry: said after 3 s, gone when odometry comes.
    let relay = Relay::start(ros_robot()).await;
    relay.odom(false);
    let server = Server::start(ros_args(relay.addr)).await;
    let mut c = Client::connect(&server).await;
    let quiet = Instant::now();
    let e = link_error(&mut c, "no nav_msgs/Odometry on /odom").await;
    assert!(quiet.elapsed() >= Duration::from_millis(2900), "{e}");
    let (status, body) = get(server.addr, "/api/health").await;
    assert_eq!(status, 503, "{body}");
    assert!(body.contains("--ros-odom-topic"), "{body}");
    relay.odom(true);
    c.wait_for(3 * S, "the error cleared", |v| {
        v["type"] == "telemetry" && v["link"] == "ok" && v["link_error"].is_null()
    })
    .await;
    server.stop().await.unwrap();
}

/// `/cmd_vel` carries commands at its rate while someone drives, a second of stops after
/// control ends, then nothing (`--ros-cmd-idle silent`, the default): other sources of
/// `/cmd_vel` on the robot are not overridden.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cmd_vel_goes_quiet_a_second_after_control_ends() {
    let relay = Relay::start(ros_robot()).await;
    let server = Server::start(ros_args(relay.addr)).await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    // Connected, nobody drives: one stop, then silence.
    let idle = Instant::now();
    c.wait_for(3 * S, "a second of idling", |_| idle.elapsed() > S)
        .await;
    let before = relay.cmds();
    assert!(
        before.len() <= 2 && before.iter().all(|&(_, v, w)| v == 0.0 && w == 0.0),
        "{before:?}"
    );
    c.take_control().await;
    let mut seq = 0;
    let driving = Instant::now();
    hold(
        &mut c,
        (0.3, 0.1),
        &mut seq,
        3 * S,
        "2 s of driving",
        |_| driving.elapsed() > 2 * S,
    )
    .await;
    let during: Vec<_> = relay.cmds()[before.len()..].to_vec();
    // 20 Hz plus a new command at once (the operator's seq changes at 20 Hz too): about
    // 40 in 2 s, never the 110 a second of every telemetry sample.
    assert!((30..=90).contains(&during.len()), "{} in 2 s", during.len());
    c.send(json!({"type": "release_control"})).await;
    let released = Instant::now();
    c.wait_for(4 * S, "3 s after release", |_| released.elapsed() > 3 * S)
        .await;
    let after: Vec<_> = relay
        .cmds()
        .into_iter()
        .filter(|&(at, _, _)| at > released + Duration::from_millis(100))
        .collect();
    assert!(
        after.iter().all(|&(_, v, w)| v == 0.0 && w == 0.0),
        "{after:?}"
    );
    let last = after.last().expect("stops after release").0 - released;
    assert!(
        last > Duration::from_millis(800) && last < Duration::from_millis(1400),
        "the last stop {last:?} after release"
    );
    server.stop().await.unwrap();
}

/// A jump in the reported pose (a restarted robot driver) is an event on the dashboard's
/// telemetry, with where from and where to.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_jump_in_the_robots_pose_is_an_event() {
    let relay = Relay::start(ros_robot()).await;
    let server = Server::start(ros_args(relay.addr)).await;
    let mut c = Client::connect(&server).await;
    let live = c.live_telemetry().await;
    assert_eq!(live["pose_jumps"], 0, "{live}");
    relay.teleport(13.6, 3.0);
    let m = c
        .wait_for(2 * S, "the jump", |v| {
            v["type"] == "telemetry" && v["pose_jumps"] == 1
        })
        .await;
    let jump = &m["pose_jump"];
    assert!(
        (jump["distance_m"].as_f64().unwrap() - 11.6).abs() < 0.1,
        "{jump}"
    );
    assert!(
        jump["reason"].as_str().unwrap().contains("jumped 11.60 m"),
        "{jump}"
    );
    assert_eq!(
        jump["to"][0].as_f64().map(|x| x.round()),
        Some(14.0),
        "{jump}"
    );
    // In auto mode a jump ends the drive: the plan was made from where the robot was.
    relay.teleport(1.0, 3.0);
    c.wait_for(2 * S, "back on the map", |v| {
        v["type"] == "telemetry" && v["pose_jumps"] == 2
    })
    .await;
    c.take_control().await;
    c.send(json!({"type": "goal", "x": 4.5, "y": 3.0})).await;
    c.wait_for(10 * S, "auto driving", |v| {
        v["type"] == "plan" && v["status"] == "driving"
    })
    .await;
    relay.teleport(5.0, 1.0);
    let ended = c
        .wait_for(3 * S, "auto ended by the jump", |v| {
            v["type"] == "plan" && v["status"] == "failed"
        })
        .await;
    assert!(
        ended["message"]
            .as_str()
            .unwrap()
            .contains("set the goal again"),
        "{ended}"
    );
    server.stop().await.unwrap();
}

/// Commands the robot side received: (when, v, w).
type CmdLog = Arc<Mutex<Vec<(Instant, f64, f64)>>>;

/// A hand-written robot-ws agent: telemetry at `hz`, every command it is sent recorded.
struct WsRobot {
    cmds: CmdLog,
    task: tokio::task::JoinHandle<()>,
}

impl WsRobot {
    async fn connect(addr: SocketAddr, hz: f64) -> WsRobot {
        let (mut ws, _) =
            tokio_tungstenite::connect_async(format!("ws://{addr}/robot?token={TOKEN}"))
                .await
                .expect("the robot connects");
        let cmds: CmdLog = Default::default();
        let log = cmds.clone();
        let task = tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / hz));
            let (mut x, mut v, mut t) = (1.0f64, 0.0f64, 0.0f64);
            // The `seq` of the command it applies, echoed in its telemetry.
            let mut seq = 0u64;
            // Once sending fails (the server is closing) it still reads to the end: the last
            // word the server wrote must be heard.
            let mut sending = true;
            loop {
                tokio::select! {
                    _ = tick.tick(), if sending => {
                        t += 1.0 / hz;
                        x += v / hz;
                        let m = json!({"type": "telemetry", "t": t, "pose": {"x": x, "y": 1.0, "yaw": 0.0}, "twist": {"v": v, "w": 0.0}, "cmd_seq": seq});
                        sending = ws.send(Message::Text(m.to_string().into())).await.is_ok();
                    }
                    m = ws.next() => match m {
                        Some(Ok(Message::Text(text))) => {
                            let m: Value = serde_json::from_str(&text).unwrap();
                            match m["type"].as_str() {
                                Some("cmd") => {
                                    v = m["v"].as_f64().unwrap();
                                    seq = m["seq"].as_u64().unwrap();
                                    log.lock().unwrap().push((Instant::now(), v, m["w"].as_f64().unwrap()));
                                }
                                Some("ping") => {
                                    let pong = json!({"type": "pong", "id": m["id"]});
                                    sending &= ws.send(Message::Text(pong.to_string().into())).await.is_ok();
                                }
                                _ => {}
                            }
                        }
                        Some(Ok(_)) => {}
                        None | Some(Err(_)) => break,
                    },
                }
            }
        });
        WsRobot { cmds, task }
    }

    fn cmds(&self) -> Vec<(Instant, f64, f64)> {
        self.cmds.lock().unwrap().clone()
    }
}

impl Drop for WsRobot {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// robot-ws commands go at the documented 50 Hz (a new one at once), not once per telemetry
/// sample: a robot reporting at 100 Hz gets about 50 a second.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robot_ws_commands_go_at_50_hz_whatever_the_telemetry_rate() {
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: "robot-ws".into(),
        token: Some(TOKEN.into()),
        no_gamepad: true,
        ..Default::default()
    })
    .await;
    let robot = WsRobot::connect(server.addr, 100.0).await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    c.take_control().await;
    let mut seq = 0;
    let from = Instant::now();
    hold(
        &mut c,
        (0.2, 0.0),
        &mut seq,
        4 * S,
        "2 s of driving",
        |_| from.elapsed() > 2 * S,
    )
    .await;
    let n = robot
        .cmds()
        .iter()
        .filter(|&&(at, _, _)| at > from && at < from + 2 * S)
        .count();
    assert!((85..=145).contains(&n), "{n} commands in 2 s");
    server.stop().await.unwrap();
}

/// `/api/health` polled while the robot is out of reach answers 503 each time but logs the
/// change of state once, at `warn`: a degraded robot is not a server error.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_polled_while_degraded_logs_once_not_per_request() {
    // A rosbridge address where nothing listens.
    let nothing = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = nothing.local_addr().unwrap();
    drop(nothing);
    let (serve, log) = ServeProcess::logged(&format!("rosbridge://{addr}"));
    let mut c = Client::connect_addr(serve.addr).await;
    c.wait_for(3 * S, "the link lost", |v| {
        v["type"] == "telemetry" && v["link"] == "lost"
    })
    .await;
    for _ in 0..20 {
        let (status, body) = get(serve.addr, "/api/health").await;
        assert_eq!(status, 503, "{body}");
    }
    assert!(serve.signal("TERM").await.success());
    let log = log.join().unwrap();
    let degraded = log.matches("health: degraded").count();
    assert_eq!(degraded, 1, "{log}");
    assert!(
        !log.contains("ERROR"),
        "no request is a server error: {log}"
    );
}

mod shutdown;
