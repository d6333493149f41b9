//! `tracksight sim-robot --connect ws://HOST:PORT/robot`: the reference robot agent. It runs
//! the simulated robot in this process (the same real-time thread as the embedded robot)
//! and links it to a server over the robot-ws protocol ([`super::robot_ws`]): telemetry
//! out, commands in, pings answered. It reconnects with backoff, and stops the robot the
//! moment the link drops (the robot's own watchdog would 500 ms later anyway).

use super::robot_ws::{FromRobot, ToRobot, WireTelemetry};
use super::{sim::SimBridge, RobotBridge, RobotCommand};
use crate::geom::Twist;
use crate::sim::SimRobot;
use futures_util::{SinkExt, StreamExt};
use std::future::Future;
use std::time::Instant;
use tokio_tungstenite::tungstenite::Message;

use super::RECONNECT_BACKOFF as BACKOFF;

/// Runs the agent until `shutdown` completes. `url` is the server's `/robot` address; the
/// token goes in its query.
pub async fn run(
    url: &str,
    token: &str,
    robot: SimRobot,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let link = Box::new(SimBridge::new(robot)).connect()?;
    let commands = link.commands;
    let mut telemetry = link.telemetry;
    let sep = if url.contains('?') { '&' } else { '?' };
    let full = format!("{url}{sep}token={token}");
    let mut backoff = BACKOFF.0;
    tokio::pin!(shutdown);
    loop {
        let attempt = tokio::select! {
            r = tokio_tungstenite::connect_async_with_config(full.as_str(), None, true) => r,
            _ = &mut shutdown => break,
        };
        let mut ws = match attempt {
            Ok((ws, _)) => ws,
            Err(e) => {
                let refused = matches!(&e, tokio_tungstenite::tungstenite::Error::Http(r) if r.status() == 401);
                if refused {
                    anyhow::bail!("{url}: the server refused the token (401)");
                }
                tracing::warn!(error = %e, retry_s = backoff.as_secs_f64(), "cannot reach the server");
                tokio::select! {
                    _ = tokio::time::sleep(backoff) => {},
                    _ = &mut shutdown => break,
                }
                backoff = (backoff * 2).min(BACKOFF.1);
                continue;
            }
        };
        backoff = BACKOFF.0;
        tracing::info!(%url, "connected to the server");
        let hello = serde_json::json!({"type": "hello", "robot": "tracksight sim-robot"});
        let _ = ws.send(Message::Text(hello.to_string().into())).await;
        // Drop what the robot measured while disconnected.
        while telemetry.try_recv().is_ok() {}
        let ended = loop {
            tokio::select! {
                s = telemetry.recv() => {
                    let Some(s) = s else { break "the simulated robot stopped" };
                    let m = FromRobot::Telemetry(WireTelemetry::from_sample(&s));
                    let text = serde_json::to_string(&m).unwrap_or_default();
                    if ws.send(Message::Text(text.into())).await.is_err() { break "send failed"; }
                }
                m = ws.next() => match m {
                    Some(Ok(Message::Text(t))) => match serde_json::from_str::<ToRobot>(&t) {
                        Ok(ToRobot::Cmd { v, w, seq, .. }) => {
                            commands.send_replace(RobotCommand { twist: Twist::new(v, w), issued: Instant::now(), seq });
                        }
                        Ok(ToRobot::Ping { id }) => {
                            let pong = serde_json::to_string(&FromRobot::Pong { id }).unwrap_or_default();
                            if ws.send(Message::Text(pong.into())).await.is_err() { break "send failed"; }
                        }
                        Ok(ToRobot::Error { code, message }) => tracing::warn!(%code, %message, "the server could not read a message"),
                        Err(e) => tracing::warn!(error = %e, "unreadable message from the server"),
                    },
                    Some(Ok(Message::Close(_))) | None => break "the server closed the link",
                    Some(Err(_)) => break "the link failed",
                    Some(Ok(_)) => {}
                },
                _ = &mut shutdown => {
                    commands.send_replace(RobotCommand::stop());
                    let _ = ws.close(None).await;
                    return Ok(());
                }
            }
        };
        commands.send_replace(RobotCommand::stop());
        tracing::warn!(
            reason = ended,
            "link to the server lost; robot stopped; reconnecting"
        );
    }
    commands.send_replace(RobotCommand::stop());
    Ok(())
}
