//! The robot link over robot-ws on loopback, `cargo bench --bench bridge`:
//! - the link's round trip (server ping -> `tracksight sim-robot`'s agent -> pong), every
//!   single heartbeat over 20 s, while the simulated robot streams 50 Hz telemetry;
//! - operator command to robot: a dashboard client sends `cmd` over `/ws`, a robot agent
//!   on `/robot` receives it from the server; median and p99 over 1,000 commands 12 ms apart. This is
//!   the server's added latency plus two loopback socket hops.

mod common;

use futures_util::{SinkExt, StreamExt};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "bench-token-0123";

fn pct(mut v: Vec<f64>, p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

async fn dashboard(addr: std::net::SocketAddr) -> tracksight_ws::Ws {
    let (mut ws, _) =
        tokio_tungstenite::connect_async_with_config(format!("ws://{addr}/ws"), None, true)
            .await
            .unwrap();
    ws.send(Message::Text(r#"{"type": "take_control"}"#.into()))
        .await
        .unwrap();
    ws
}

mod tracksight_ws {
    pub type Ws = tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >;
}

fn main() {
    let rt = common::runtime();
    rt.block_on(async {
        link_round_trip().await;
        operator_command().await;
    });
}

/// The link's round trip with the reference agent: the robot-ws bridge behind its own
/// /robot route, the control loop's 50 Hz commands simulated, every heartbeat's round trip
/// taken from the bridge's health.
async fn link_round_trip() {
    use tracksight::bridge::RobotBridge;
    let (bridge, port) = tracksight::bridge::robot_ws::RobotWsBridge::new(
        0.3,
        tracksight::bridge::Plausibility::any(),
    );
    let app = axum::Router::new().route(
        "/robot",
        axum::routing::get(move |ws: axum::extract::WebSocketUpgrade| {
            let port = port.clone();
            async move {
                let claim = port.claim().expect("one robot");
                ws.on_upgrade(move |s| async move { port.attach(s, claim).await })
            }
        }),
    );
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let listener = axum::serve::ListenerExt::tap_io(listener, |t| {
        let _ = t.set_nodelay(true);
    });
    let served = tokio::spawn(async move { axum::serve(listener, app).await });
    let link = Box::new(bridge).connect().unwrap();
    let commands = link.commands;
    let mut telemetry = link.telemetry;
    let mut health = link.health;
    let control = tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    commands.send_replace(tracksight::bridge::RobotCommand {
                        twist: tracksight::geom::Twist::new(0.2, 0.1),
                        issued: Instant::now(),
                        seq: 1,
                        active: true,
                        estop: false,
                    });
                }
                s = telemetry.recv() => if s.is_none() { break },
            }
        }
    });
    let sim = tracksight::config::SimRobotArgs {
        connect: format!("ws://{addr}/robot"),
        token: TOKEN.into(),
        terrain: Some("flat".into()),
        robot: None,
        start: None,
    }
    .check()
    .unwrap();
    let robot = tracksight::app::embedded_robot(&sim).unwrap();
    let (agent_stop, agent_rx) = tokio::sync::oneshot::channel::<()>();
    let url = format!("ws://{addr}/robot");
    let agent = tokio::spawn(async move {
        tracksight::bridge::agent::run(&url, TOKEN, robot, async move {
            let _ = agent_rx.await;
        })
        .await
    });
    let mut rtts = Vec::new();
    let until = Instant::now() + Duration::from_secs(20);
    while Instant::now() < until {
        if health.changed().await.is_err() {
            break;
        }
        let h = health.borrow_and_update().clone();
        if let Some(r) = h.last_rtt_ms {
            if rtts.last() != Some(&r) {
                rtts.push(r);
            }
        }
    }
    println!(
        "robot-ws link round trip (ping -> sim-robot agent -> pong, loopback, 50 Hz commands and telemetry): median {:.3} ms, p99 {:.3} ms over {} heartbeats",
        pct(rtts.clone(), 0.5),
        pct(rtts.clone(), 0.99),
        rtts.len()
    );
    let _ = agent_stop.send(());
    let _ = agent.await;
    control.abort();
    served.abort();
}

/// Operator command to robot through the server.
async fn operator_command() {
    let (addr, stop) = common::server("robot-ws", TOKEN).await;
    let (mut robot, _) = tokio_tungstenite::connect_async_with_config(
        format!("ws://{addr}/robot?token={TOKEN}"),
        None,
        true,
    )
    .await
    .unwrap();
    let mut ws = dashboard(addr).await;
    // The robot streams telemetry so that the link is live (a lost link sends stops).
    let (tel_tx, mut tel_rx) = tokio::sync::mpsc::channel::<Message>(64);
    let (seen_tx, mut seen_rx) = tokio::sync::mpsc::unbounded_channel::<(u64, Instant)>();
    let robot_task = tokio::spawn(async move {
        let mut t = 0.0;
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    t += 0.02;
                    let m = serde_json::json!({"type": "telemetry", "t": t, "pose": {"x": 3.0, "y": 3.0, "yaw": 0.0}, "twist": {"v": 0.0, "w": 0.0}});
                    if robot.send(Message::Text(m.to_string().into())).await.is_err() { break; }
                }
                Some(m) = tel_rx.recv() => { let _ = robot.send(m).await; }
                m = robot.next() => match m {
                    Some(Ok(Message::Text(t))) => {
                        let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                        match v["type"].as_str() {
                            Some("cmd") => { let _ = seen_tx.send((v["seq"].as_u64().unwrap_or(0), Instant::now())); }
                            Some("ping") => {
                                let pong = serde_json::json!({"type": "pong", "id": v["id"]});
                                let _ = robot.send(Message::Text(pong.to_string().into())).await;
                            }
                            _ => {}
                        }
                    }
                    None | Some(Err(_)) => break,
                    _ => {}
                }
            }
        }
    });
    drop(tel_tx);
    // Wait for a live link (the server's telemetry says ok).
    loop {
        let t = match ws.next().await {
            Some(Ok(Message::Text(t))) => t,
            Some(Ok(_)) => continue,
            other => panic!("no telemetry: {other:?}"),
        };
        let v: serde_json::Value = serde_json::from_str(&t).unwrap();
        if v["type"] == "telemetry" && v["link"] == "ok" && v["you_control"] == true {
            break;
        }
    }
    let (mut sink, mut stream) = ws.split();
    let drain = tokio::spawn(async move { while stream.next().await.is_some() {} });
    let mut lat = Vec::new();
    // An operator's pace or faster (12 ms apart; a link sends a new command at once
    // unless the last new one went less than half its 20 ms period before).
    for seq in 1..=1000u64 {
        let sent = Instant::now();
        let m = serde_json::json!({"type": "cmd", "v": 0.2, "w": 0.0, "seq": seq});
        sink.send(Message::Text(m.to_string().into()))
            .await
            .unwrap();
        loop {
            let Some((s, at)) = seen_rx.recv().await else {
                panic!("robot gone")
            };
            if s == seq {
                lat.push(at.duration_since(sent).as_secs_f64() * 1e3);
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(12)).await;
    }
    println!(
        "operator cmd over /ws -> server -> robot on /robot (loopback): median {:.3} ms, p99 {:.3} ms over {}",
        pct(lat.clone(), 0.5),
        pct(lat.clone(), 0.99),
        lat.len()
    );
    drain.abort();
    robot_task.abort();
    let _ = stop.send(());
}
