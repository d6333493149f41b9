//! Robot links over a network that is not loopback, `cargo bench --bench links`. A TCP
//! proxy (the tests' `util::proxy`) adds a fixed delay each way between the server and the
//! robot side; the robot side is the tests' rosbridge peer with its kinematic ROS robot, or
//! the `sim-robot` agent (in this process) over robot-ws. Prints, median of 10 each:
//! - connect time (server start to the first telemetry with the link ok) through 5, 20 and
//!   100 ms one way, for rosbridge and for robot-ws;
//! - a hung rosbridge (every byte held, sockets open): time from the hang to the link
//!   marked lost on the dashboard's telemetry;
//! - its return: time from the peer answering again to the operator's command on
//!   `/cmd_vel`;
//! - an outage of 3 s (connections refused): time from the peer's return to driving.

mod common;

#[path = "../tests/util/proxy.rs"]
mod proxy;
#[path = "../tests/util/rosbridge.rs"]
mod rosbridge;

use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "bench-token-0123";
const RUNS: usize = 10;

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

async fn dashboard(addr: SocketAddr) -> Ws {
    tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap()
        .0
}

/// Reads telemetry until `pred` holds; sends `cmd` (v) at 20 Hz meanwhile if given.
async fn until(ws: &mut Ws, cmd: Option<f64>, pred: impl Fn(&Value) -> bool) {
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let mut seq = 0u64;
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        assert!(Instant::now() < deadline, "timed out");
        tokio::select! {
            _ = tick.tick(), if cmd.is_some() => {
                seq += 1;
                let m = json!({"type": "cmd", "v": cmd.unwrap_or(0.0), "w": 0.0, "seq": seq});
                ws.send(Message::Text(m.to_string().into())).await.unwrap();
            }
            m = ws.next() => {
                let Some(Ok(Message::Text(t))) = m else { continue };
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["type"] == "telemetry" && pred(&v) {
                    return;
                }
            }
        }
    }
}

fn ok(v: &Value) -> bool {
    v["link"] == "ok"
}

async fn take_control(ws: &mut Ws) {
    ws.send(Message::Text(r#"{"type": "take_control"}"#.into()))
        .await
        .unwrap();
}

fn main() {
    let rt = common::runtime();
    rt.block_on(async {
        for delay_ms in [5u64, 20, 100] {
            let delay = Duration::from_millis(delay_ms);
            let mut ros = Vec::new();
            let mut ws_link = Vec::new();
            for _ in 0..RUNS {
                let relay = rosbridge::Relay::start(rosbridge::RelayOptions {
                    robot: Some((2.0, 3.0)),
                    ..Default::default()
                })
                .await;
                let proxy = proxy::Proxy::start(relay.addr, delay).await;
                let t0 = Instant::now();
                let (addr, stop) = common::server(&format!("rosbridge://{}", proxy.addr), TOKEN).await;
                let mut d = dashboard(addr).await;
                until(&mut d, None, ok).await;
                ros.push(t0.elapsed().as_secs_f64() * 1e3);
                assert_eq!(proxy.accepted(), 1);
                let _ = stop.send(());

                let (addr, stop) = common::server("robot-ws", TOKEN).await;
                let proxy = proxy::Proxy::start(addr, delay).await;
                let url = format!("ws://{}/robot", proxy.addr);
                let sim = tracksight::config::SimRobotArgs {
                    connect: url.clone(),
                    token: TOKEN.into(),
                    terrain: Some("flat".into()),
                    robot: None,
                    start: None,
                }
                .check()
                .unwrap();
                let robot = tracksight::app::embedded_robot(&sim).unwrap();
                let mut d = dashboard(addr).await;
                let (agent_stop, agent_rx) = tokio::sync::oneshot::channel::<()>();
                let t0 = Instant::now();
                let agent = tokio::spawn(async move {
                    tracksight::bridge::agent::run(&url, TOKEN, robot, async move {
                        let _ = agent_rx.await;
                    })
                    .await
                });
                until(&mut d, None, ok).await;
                ws_link.push(t0.elapsed().as_secs_f64() * 1e3);
                let _ = agent_stop.send(());
                let _ = agent.await;
                let _ = stop.send(());
            }
            println!(
                "connect through {delay_ms} ms one way (median of {RUNS}): rosbridge {:.0} ms (server start to live telemetry), robot-ws sim-robot agent {:.0} ms (agent start to live telemetry)",
                median(ros),
                median(ws_link)
            );
        }

        let mut dead = Vec::new();
        let mut back = Vec::new();
        let mut outage = Vec::new();
        for _ in 0..RUNS {
            let relay = rosbridge::Relay::start(rosbridge::RelayOptions {
                robot: Some((2.0, 3.0)),
                ..Default::default()
            })
            .await;
            let proxy = proxy::Proxy::start(relay.addr, Duration::from_millis(20)).await;
            let (addr, stop) = common::server(&format!("rosbridge://{}", proxy.addr), TOKEN).await;
            let mut d = dashboard(addr).await;
            until(&mut d, None, ok).await;
            take_control(&mut d).await;
            until(&mut d, Some(0.3), |_| {
                relay.cmds().iter().any(|&(_, v, _)| v == 0.3)
            })
            .await;
            proxy.stall(true);
            let t0 = Instant::now();
            until(&mut d, Some(0.3), |v| v["link"] == "lost").await;
            dead.push(t0.elapsed().as_secs_f64() * 1e3);
            // Stay hung a second more, then answer again.
            tokio::time::sleep(Duration::from_secs(1)).await;
            proxy.stall(false);
            let t0 = Instant::now();
            // Held bytes of the old connection arrive first: count commands sent after the
            // link is up again.
            until(&mut d, Some(0.3), |v| ok(v) && v["connections"].as_u64() >= Some(2)).await;
            let up = Instant::now();
            until(&mut d, Some(0.3), |_| {
                relay.cmds().iter().any(|&(at, v, _)| at > up && v == 0.3)
            })
            .await;
            back.push(t0.elapsed().as_secs_f64() * 1e3);
            // A 3 s outage: connections refused, then accepted again.
            proxy.down(true);
            tokio::time::sleep(Duration::from_secs(3)).await;
            proxy.down(false);
            let t0 = Instant::now();
            until(&mut d, Some(0.3), |_| {
                relay.cmds().iter().any(|&(at, v, _)| at > t0 && v == 0.3)
            })
            .await;
            outage.push(t0.elapsed().as_secs_f64() * 1e3);
            let _ = stop.send(());
        }
        println!(
            "hung rosbridge (20 ms one way), median of {RUNS}: marked lost {:.0} ms after the hang (max {:.0}); driving again {:.0} ms after it answered (max {:.0})",
            median(dead.clone()),
            dead.iter().cloned().fold(0.0, f64::max),
            median(back.clone()),
            back.iter().cloned().fold(0.0, f64::max),
        );
        println!(
            "3 s rosbridge outage (20 ms one way), median of {RUNS}: driving again {:.0} ms after it was back (max {:.0})",
            median(outage.clone()),
            outage.iter().cloned().fold(0.0, f64::max),
        );
    });
}
