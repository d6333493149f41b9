//! One robot connection over robot-ws: the first stop, commands at their pace, pings, and
//! what the robot sends (telemetry, camera and depth frames), until it goes or we stop.

use super::{say, send, text, untag_frame, Ended, FromRobot, RobotWsBridge, ToRobot};
use super::{COMMAND_PERIOD, MAX_FRAME_BYTES};
use crate::bridge::{CameraFrame, Heartbeats, LinkEnds, Pacer, RobotExtras};
use crate::bridge::{LIVENESS, NO_DATA_AFTER, PING_PERIOD};
use crate::geom::Twist;
use axum::extract::ws::{Message, WebSocket};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A command as it goes on the wire, `sent` on the link's clock (`started`).
fn cmd_msg(started: Instant, twist: Twist, seq: u64, last: bool) -> ToRobot {
    ToRobot::Cmd {
        v: twist.v,
        w: twist.w,
        seq,
        sent: started.elapsed().as_secs_f64(),
        last,
    }
}

/// One robot connection on the link's `ends`, until it closes, goes silent for
/// [`LIVENESS`], or the control loop stops; `frames` counts camera frames across
/// connections, `started` is the link's clock.
pub(super) async fn serve(
    mut socket: WebSocket,
    ends: &mut LinkEnds,
    bridge: &RobotWsBridge,
    frames: &mut u64,
    started: Instant,
) -> Ended {
    // A robot that comes back gets a stop before anything else.
    if let Err(e) = send(&mut socket, text(&cmd_msg(started, Twist::ZERO, 0, false))).await {
        return Ended::Lost(format!("could not send the first stop: {e}"));
    }
    let connected = Instant::now();
    // Our own robot hears only us: stops at the full rate while nobody drives.
    let mut pacer = Pacer::new(COMMAND_PERIOD, crate::bridge::CmdIdle::Stop);
    pacer.sent_stop(connected);
    ends.commands.mark_unchanged();
    let mut conn = Conn {
        socket,
        ends,
        bridge,
        frames,
        started,
        top_seq: 0,
        pacer,
        beats: Heartbeats::default(),
        connected,
        heard: connected,
        telemetry_at: None,
        refused_at: None,
        bad: 0,
    };
    conn.run().await
}

/// A connection's socket and the link's ends, and what it learns as it goes.
struct Conn<'a> {
    socket: WebSocket,
    ends: &'a mut LinkEnds,
    bridge: &'a RobotWsBridge,
    frames: &'a mut u64,
    started: Instant,
    /// The highest `seq` sent: the last stop gets a new one, so its acknowledgement is its
    /// own.
    top_seq: u64,
    pacer: Pacer,
    beats: Heartbeats,
    connected: Instant,
    heard: Instant,
    telemetry_at: Option<Instant>,
    refused_at: Option<Instant>,
    /// Unusable messages from the robot so far.
    bad: u64,
}

impl Conn<'_> {
    /// Runs the connection to its end.
    async fn run(&mut self) -> Ended {
        let mut ping = tokio::time::interval(PING_PERIOD);
        ping.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            let silence = tokio::time::sleep_until((self.heard + LIVENESS).into());
            let due = self.pacer.due(Instant::now());
            let step = tokio::select! {
                r = self.ends.commands.changed() => match r {
                    Err(_) => return Ended::Shutdown(self.farewell().await),
                    Ok(()) => {
                        let c = *self.ends.commands.borrow_and_update();
                        let t = self.pacer.on_change(&c, Instant::now());
                        self.command(t, c.seq).await
                    }
                },
                _ = tokio::time::sleep_until(due.into()) => {
                    let c = *self.ends.commands.borrow();
                    let t = self.pacer.on_tick(&c, Instant::now());
                    self.command(t, c.seq).await
                }
                _ = ping.tick() => self.on_ping().await,
                _ = silence => Err(Ended::Lost(format!("nothing from the robot for {} ms", LIVENESS.as_millis()))),
                msg = self.socket.recv() => self.on_message(msg).await,
            };
            if let Err(end) = step {
                return end;
            }
        }
    }

    /// The last words: stops with a seq of their own, then the close, read to the robot's
    /// answer (bytes left unread at exit make the kernel reset the connection, and a reset
    /// can discard the stop still waiting in the robot's receive buffer).
    async fn farewell(&mut self) -> crate::bridge::LinkEnd {
        let seq = self.top_seq + 1;
        let stop = serde_json::to_string(&cmd_msg(self.started, Twist::ZERO, seq, true))
            .unwrap_or_default();
        let acks = |t: &str| match serde_json::from_str::<FromRobot>(t) {
            Ok(FromRobot::StopAck { seq: s }) => s == seq,
            Ok(FromRobot::Telemetry(w)) => w.cmd_seq == seq,
            _ => false,
        };
        let end = crate::bridge::farewell::farewell(&mut self.socket, Some(&stop), acks).await;
        crate::bridge::LinkEnd::Stopped(end)
    }

    /// Sends the command `t` (with `seq`), if the pacer said one is due.
    async fn command(&mut self, t: Option<Twist>, seq: u64) -> Result<(), Ended> {
        let Some(t) = t else { return Ok(()) };
        self.top_seq = self.top_seq.max(seq);
        let m = text(&cmd_msg(self.started, t, seq, false));
        send(&mut self.socket, m).await.map_err(Ended::Lost)
    }

    /// The ping tick: missing telemetry shown, and the next ping.
    async fn on_ping(&mut self) -> Result<(), Ended> {
        let now = Instant::now();
        let quiet = now.duration_since(self.telemetry_at.unwrap_or(self.connected));
        if quiet > NO_DATA_AFTER {
            let e = format!(
                "the robot is connected but sent no telemetry for {} s: is its agent measuring?",
                quiet.as_secs()
            );
            let shown = self.ends.health.send_if_modified(|h| {
                if h.error.is_none() {
                    h.set_error(Some(&e))
                } else {
                    false
                }
            });
            if shown {
                tracing::warn!("{e}");
            }
        }
        let id = self.beats.ping(&self.ends.health);
        self.tell(&ToRobot::Ping { id }).await
    }

    /// Sends `m` to the robot.
    async fn tell(&mut self, m: &ToRobot) -> Result<(), Ended> {
        send(&mut self.socket, text(m)).await.map_err(Ended::Lost)
    }

    /// Counts an unusable message, and tells the robot `e` about it while that is not too
    /// often.
    async fn complain(&mut self, e: ToRobot) -> Result<(), Ended> {
        self.bad += 1;
        if say(self.bad) {
            self.tell(&e).await?;
        }
        Ok(())
    }

    /// What came from the robot (or its end).
    async fn on_message(&mut self, msg: Option<Result<Message, axum::Error>>) -> Result<(), Ended> {
        self.heard = Instant::now();
        match msg {
            None => Err(Ended::Lost("the robot closed the connection".into())),
            Some(Err(e)) => Err(Ended::Lost(format!("read failed: {e}"))),
            Some(Ok(Message::Close(_))) => {
                Err(Ended::Lost("the robot closed the connection".into()))
            }
            Some(Ok(Message::Binary(b))) if b.starts_with(b"TSD") => self.on_depth(&b).await,
            Some(Ok(Message::Binary(b))) => self.on_camera(&b).await,
            Some(Ok(Message::Text(t))) => match serde_json::from_str::<FromRobot>(t.as_str()) {
                Ok(FromRobot::Telemetry(w)) => self.on_telemetry(w).await,
                Ok(FromRobot::Pong { id }) => {
                    self.beats.pong(id, &self.ends.health);
                    Ok(())
                }
                Ok(FromRobot::Hello { robot }) => {
                    tracing::info!(robot = ?robot.as_deref().unwrap_or("?"), "robot says hello");
                    Ok(())
                }
                Ok(FromRobot::StopAck { .. }) => Ok(()),
                Err(e) => {
                    self.bad += 1;
                    if say(self.bad) {
                        tracing::warn!(error = ?e.to_string(), bad = self.bad, "robot-ws: unreadable message from the robot");
                        let e = ToRobot::Error { code: "bad_message".into(), message: format!("{e} (expected telemetry, pong, hello or stop_ack; see the README's robot protocol)") };
                        self.tell(&e).await?;
                    }
                    Ok(())
                }
            },
            Some(Ok(_)) => Ok(()),
        }
    }

    /// A depth frame (`TSD…`) for the live map.
    async fn on_depth(&mut self, b: &[u8]) -> Result<(), Ended> {
        match crate::mapping::depth::DepthFrame::decode(b) {
            Ok(f) => {
                self.ends
                    .depth
                    .send_replace(Some(Arc::new(crate::mapping::scan::Scan::Depth(f))));
                Ok(())
            }
            Err(why) => {
                let e = ToRobot::Error {
                    code: "bad_depth_frame".into(),
                    message: why.to_string(),
                };
                self.complain(e).await
            }
        }
    }

    /// A camera frame: a JPEG, plain or tagged with its camera.
    async fn on_camera(&mut self, b: &[u8]) -> Result<(), Ended> {
        let checked = if b.len() > MAX_FRAME_BYTES {
            Err(format!("{} bytes", b.len()))
        } else {
            untag_frame(b)
                .and_then(|(name, jpeg)| crate::bridge::jpeg_size(jpeg).map(|_| (name, jpeg)))
        };
        let published = checked.and_then(|(name, jpeg)| {
            let frame = CameraFrame {
                jpeg: jpeg.to_vec(),
                at: Instant::now(),
                seq: *self.frames + 1,
                camera: name,
            };
            crate::bridge::publish_frame(&self.ends.camera, frame)
        });
        if let Err(why) = published {
            let e = ToRobot::Error { code: "bad_frame".into(), message: format!("camera frames are JPEG images of at most {} MiB, plain or tagged with their camera (TSC1) ({why})", MAX_FRAME_BYTES >> 20) };
            return self.complain(e).await;
        }
        *self.frames += 1;
        Ok(())
    }

    /// Telemetry: checked and passed on, with the battery and the IMU; or refused.
    async fn on_telemetry(&mut self, w: super::WireTelemetry) -> Result<(), Ended> {
        let heard = self.heard;
        let checked = w.sample(self.bridge.track_width_m).and_then(|s| {
            self.bridge.plausible.check(&s).map(|()| s).map_err(|e| {
                self.refused_at = Some(heard);
                self.ends.health.send_if_modified(|h| {
                    h.set_error(Some(&format!(
                        "the robot sends implausible telemetry, refused: {e}"
                    )))
                });
                e
            })
        });
        let s = match checked {
            Ok(s) => s,
            Err(message) => {
                let e = ToRobot::Error {
                    code: "bad_field".into(),
                    message,
                };
                return self.complain(e).await;
            }
        };
        // A refusal stays on the dashboard for 2 s after the last one.
        let recent = self
            .refused_at
            .is_some_and(|at| heard.duration_since(at) < Duration::from_secs(2));
        if (self.telemetry_at.replace(heard).is_none() || self.ends.health.borrow().error.is_some())
            && !recent
        {
            self.ends.health.send_if_modified(|h| h.set_error(None));
        }
        if w.battery.is_some() || w.imu.is_some() {
            self.ends.extras.send_if_modified(|e| {
                let new = RobotExtras::of(w.battery.clone(), w.imu.clone());
                let changed = **e != new;
                if changed {
                    *e = Arc::new(new);
                }
                changed
            });
        }
        if self.ends.telemetry.try_send(s).is_err() {
            tracing::debug!("robot-ws: control loop busy; sample dropped");
        }
        Ok(())
    }
}
