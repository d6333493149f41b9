//! `tracksight sim-robot --connect ws://HOST:PORT/robot`: the reference robot agent. It runs
//! the simulated robot in this process (the same real-time thread as the embedded robot)
//! and links it to a server over the robot-ws protocol ([`super::robot_ws`]): telemetry
//! out (its depth camera's images and its rear camera's JPEGs, tagged `rear`, as binary
//! frames), commands in, pings answered. A server silent for [`super::LIVENESS`] is dead to it;
//! it reconnects with jittered backoff, and stops the robot the moment the link drops (the
//! robot's own watchdog would 500 ms later anyway).

use super::robot_ws::{FromRobot, ToRobot, WireTelemetry};
use super::{sim::SimBridge, RobotBridge, RobotCommand};
use crate::geom::Twist;
use crate::sim::SimRobot;
use futures_util::{SinkExt, StreamExt};
use std::future::Future;
use std::time::Instant;
use tokio_tungstenite::tungstenite::Message;

/// Whether a send went out within [`super::LIVENESS`] (a server that stops reading must
/// not hang the agent: it would stop noticing silence and shutdown).
async fn sent<E>(send: impl Future<Output = Result<(), E>>) -> bool {
    matches!(
        tokio::time::timeout(super::LIVENESS, send).await,
        Ok(Ok(()))
    )
}

/// Runs the agent until `shutdown` completes. `url` is the server's `/robot` address; the
/// token goes in its query.
pub async fn run(
    url: &str,
    token: &str,
    robot: SimRobot,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let link = Box::new(SimBridge::new(robot)).connect()?;
    let mut agent = Agent {
        commands: link.commands,
        telemetry: link.telemetry,
        depth: link.depth,
        cameras: link.camera,
        cameras_open: true,
        sent_seq: 0,
        heard: Instant::now(),
    };
    let sep = if url.contains('?') { '&' } else { '?' };
    let full = format!("{url}{sep}token={token}");
    let mut backoff = super::Backoff::default();
    tokio::pin!(shutdown);
    loop {
        // An attempt runs to its end or its timeout (a slow network is not a dead one).
        let attempt = tokio::select! {
            r = super::connect(&full) => r,
            _ = &mut shutdown => break,
        };
        let mut ws = match attempt {
            Ok(ws) => ws,
            Err(super::ConnectError::Refused) => {
                anyhow::bail!("{url}: the server refused the token (401)");
            }
            Err(super::ConnectError::Failed(e)) => {
                let wait = backoff.failed();
                tracing::warn!(error = %e, retry_s = wait.as_secs_f64(), "cannot reach the server");
                tokio::select! {
                    _ = tokio::time::sleep(wait) => {},
                    _ = &mut shutdown => break,
                }
                continue;
            }
        };
        backoff.connected(Instant::now());
        tracing::info!(%url, "connected to the server");
        let Some(ended) = agent.connected(&mut ws, &mut shutdown).await else {
            return Ok(());
        };
        agent.commands.send_replace(RobotCommand::stop());
        drop(ws);
        let wait = backoff.lost(Instant::now());
        tracing::warn!(
            reason = ended,
            retry_s = wait.as_secs_f64(),
            "link to the server lost; robot stopped; reconnecting"
        );
        tokio::select! {
            _ = tokio::time::sleep(wait) => {},
            _ = &mut shutdown => break,
        }
    }
    agent.commands.send_replace(RobotCommand::stop());
    Ok(())
}

/// The simulated robot's ends, and what the agent keeps across connections.
struct Agent {
    commands: tokio::sync::watch::Sender<RobotCommand>,
    telemetry: tokio::sync::mpsc::Receiver<crate::sim::RobotSample>,
    depth: super::DepthFeed,
    cameras: super::CameraFeed,
    cameras_open: bool,
    /// The newest camera frame sent (frames count up across cameras).
    sent_seq: u64,
    /// When the server last spoke (a command or a ping).
    heard: Instant,
}

/// Why a connection ended.
type Lost = &'static str;

/// A send that failed or timed out.
const SEND_FAILED: Lost = "send failed or the server stopped reading";

impl Agent {
    /// One connection to the server: the hello, then the robot's measurements out and the
    /// server's commands in. `None` once `shutdown` completed (the link closed), else why
    /// the link was lost.
    async fn connected<F: Future<Output = ()>>(
        &mut self,
        ws: &mut super::ClientSocket,
        shutdown: &mut std::pin::Pin<&mut F>,
    ) -> Option<Lost> {
        let hello = serde_json::json!({"type": "hello", "robot": "tracksight sim-robot"});
        // A hello that did not go out shows as a failed send or a second's silence below.
        sent(ws.send(Message::Text(hello.to_string().into()))).await;
        // Drop what the robot measured while disconnected.
        while self.telemetry.try_recv().is_ok() {}
        self.heard = Instant::now();
        loop {
            let silence = tokio::time::sleep_until((self.heard + super::LIVENESS).into());
            let step = tokio::select! {
                _ = silence => Err("nothing from the server for a second"),
                r = self.depth.changed() => match r {
                    Err(_) => Err("the simulated camera stopped"),
                    Ok(()) => self.send_depth(ws).await,
                },
                r = self.cameras.changed(), if self.cameras_open => match r {
                    Err(_) => {
                        self.cameras_open = false;
                        Ok(())
                    }
                    Ok(()) => self.send_frames(ws).await,
                },
                s = self.telemetry.recv() => match s {
                    None => Err("the simulated robot stopped"),
                    Some(s) => {
                        let m = FromRobot::Telemetry(WireTelemetry::from_sample(&s));
                        let text = serde_json::to_string(&m).unwrap_or_default();
                        if sent(ws.send(Message::Text(text.into()))).await { Ok(()) } else { Err(SEND_FAILED) }
                    }
                },
                m = ws.next() => self.on_server(ws, m).await,
                _ = shutdown.as_mut() => {
                    self.commands.send_replace(RobotCommand::stop());
                    // Close like a protocol: our close, then the server's answer read.
                    let end = super::farewell::farewell(ws, None, |_| false).await;
                    tracing::info!(?end, "link to the server closed; robot stopped");
                    return None;
                }
            };
            if let Err(lost) = step {
                return Some(lost);
            }
        }
    }

    /// The simulated depth camera's newest image, if it is one.
    async fn send_depth(&mut self, ws: &mut super::ClientSocket) -> Result<(), Lost> {
        let scan = self.depth.borrow_and_update().clone();
        if let Some(crate::mapping::scan::Scan::Depth(f)) = scan.as_deref() {
            if !sent(ws.send(Message::Binary(f.encode().into()))).await {
                return Err(SEND_FAILED);
            }
        }
        Ok(())
    }

    /// The cameras' frames not sent yet.
    async fn send_frames(&mut self, ws: &mut super::ClientSocket) -> Result<(), Lost> {
        let fresh: Vec<_> = self
            .cameras
            .borrow_and_update()
            .iter()
            .filter(|f| f.seq > self.sent_seq)
            .cloned()
            .collect();
        for f in fresh {
            self.sent_seq = self.sent_seq.max(f.seq);
            // The front camera's frames stay plain JPEGs, as before camera names.
            let b = if f.camera == super::FRONT_CAMERA {
                f.jpeg.clone()
            } else {
                super::robot_ws::tag_frame(&f.camera, &f.jpeg)
            };
            if !sent(ws.send(Message::Binary(b.into()))).await {
                return Err(SEND_FAILED);
            }
        }
        Ok(())
    }

    /// What the server sent (or the link's end): commands, pings, errors, the close.
    async fn on_server(
        &mut self,
        ws: &mut super::ClientSocket,
        m: Option<Result<Message, tokio_tungstenite::tungstenite::Error>>,
    ) -> Result<(), Lost> {
        match m {
            Some(Ok(Message::Text(t))) => match serde_json::from_str::<ToRobot>(&t) {
                Ok(ToRobot::Cmd {
                    v, w, seq, last, ..
                }) => {
                    self.heard = Instant::now();
                    self.commands.send_replace(RobotCommand {
                        twist: Twist::new(v, w),
                        issued: self.heard,
                        seq,
                        active: true,
                        estop: false,
                    });
                    if last {
                        // The server's last word: say it was heard (and applied).
                        let ack =
                            serde_json::to_string(&FromRobot::StopAck { seq }).unwrap_or_default();
                        // Best effort: the server takes telemetry echoing the stop's
                        // seq as the acknowledgement too.
                        sent(ws.send(Message::Text(ack.into()))).await;
                    }
                    Ok(())
                }
                Ok(ToRobot::Ping { id }) => {
                    self.heard = Instant::now();
                    let pong = serde_json::to_string(&FromRobot::Pong { id }).unwrap_or_default();
                    if sent(ws.send(Message::Text(pong.into()))).await {
                        Ok(())
                    } else {
                        Err(SEND_FAILED)
                    }
                }
                Ok(ToRobot::Error { code, message }) => {
                    tracing::warn!(%code, %message, "the server could not read a message");
                    Ok(())
                }
                Err(e) => {
                    tracing::warn!(error = %e, "unreadable message from the server");
                    Ok(())
                }
            },
            Some(Ok(Message::Close(_))) => {
                // Read on to the end: that sends our answer to the close, and the
                // server ends the connection, not us with its bytes unread.
                self.commands.send_replace(RobotCommand::stop());
                // Bounded: a server that never ends the connection is left.
                tokio::time::timeout(super::farewell::CLOSE_BOUND, async {
                    while let Some(Ok(_)) = ws.next().await {}
                })
                .await
                .ok();
                Err("the server closed the link")
            }
            None => Err("the server closed the link"),
            Some(Err(_)) => Err("the link failed"),
            Some(Ok(_)) => Ok(()),
        }
    }
}
