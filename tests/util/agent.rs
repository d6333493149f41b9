//! A scripted robot-side agent on the robot-ws link: telemetry on a timer from a closure,
//! a pong for every ping, and binary frames (camera JPEGs) when the test hands it one.

use futures_util::{SinkExt, StreamExt};
use std::time::Duration;
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;

pub struct Agent {
    /// Frames to send as binary messages.
    pub frames: mpsc::UnboundedSender<Vec<u8>>,
    task: tokio::task::JoinHandle<()>,
}

impl Agent {
    /// Connects to `/robot` of the server at `addr` with `token` and sends
    /// `telemetry(t)` every `period` (t: seconds since the start, on the robot's clock).
    pub async fn connect(
        addr: std::net::SocketAddr,
        token: &str,
        period: Duration,
        mut telemetry: impl FnMut(f64) -> serde_json::Value + Send + 'static,
    ) -> Agent {
        let (mut ws, _) =
            tokio_tungstenite::connect_async(format!("ws://{addr}/robot?token={token}"))
                .await
                .expect("the robot link accepts the agent");
        let (frames, mut frame_rx) = mpsc::unbounded_channel::<Vec<u8>>();
        let task = tokio::spawn(async move {
            let mut tick = tokio::time::interval(period);
            let mut t = 0.0;
            loop {
                tokio::select! {
                    _ = tick.tick() => {
                        t += period.as_secs_f64();
                        let m = telemetry(t).to_string();
                        if ws.send(Message::Text(m.into())).await.is_err() { break; }
                    }
                    Some(f) = frame_rx.recv() => { let _ = ws.send(Message::Binary(f.into())).await; }
                    m = ws.next() => match m {
                        Some(Ok(Message::Text(x))) => {
                            let v: serde_json::Value = serde_json::from_str(&x).unwrap();
                            if v["type"] == "ping" {
                                let pong = serde_json::json!({"type": "pong", "id": v["id"]});
                                let _ = ws.send(Message::Text(pong.to_string().into())).await;
                            }
                        }
                        None | Some(Err(_)) => break,
                        _ => {}
                    }
                }
            }
        });
        Agent { frames, task }
    }
}

impl Drop for Agent {
    fn drop(&mut self) {
        self.task.abort();
    }
}
