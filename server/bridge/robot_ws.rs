//! `--bridge robot-ws`: the robot's own agent connects to the server at `/robot` (a
//! websocket; the token is always required) and speaks JSON text frames plus binary JPEG
//! camera frames. The protocol, in full (also in the README):
//!
//! Robot to server:
//! - `{"type": "telemetry", "t": s, "pose": {"x", "y", "z", "roll", "pitch", "yaw"},
//!   "twist": {"v", "w"}, "track_mps": [l, r], "cmd_seq": n, "imu": {...}, "battery":
//!   {...}}` at the robot's rate (e.g. 50 Hz): its clock, measured pose (m, rad; REP 103),
//!   measured motion, the `seq` of the command it is applying. `z`, `roll`, `pitch`,
//!   `track_mps`, `cmd_seq`, `imu`, `battery` may be left out.
//! - `{"type": "pong", "id": n}` answering each ping at once.
//! - a binary frame: one JPEG image from its camera.
//!
//! Server to robot:
//! - `{"type": "cmd", "v": m/s, "w": rad/s, "seq": n, "sent": s}` at 50 Hz (`sent` is the
//!   server's clock); the first message after connecting is a stop. The robot must stop on
//!   its own when no command came for 500 ms.
//! - `{"type": "ping", "id": n}` five times a second (the round trip is measured from it).
//! - `{"type": "error", "code", "message"}` about a frame it could not read; the link stays.

use super::{
    BridgeError, BridgeLink, CameraFrame, LinkHealth, RobotBridge, RobotCommand, RobotExtras,
};
use crate::geom::{Pose, Twist};
use crate::sim::RobotSample;
use axum::extract::ws::{Message, WebSocket};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};

/// Nothing at all from the robot for this long ends the connection (a dead peer whose
/// socket did not close).
pub const SILENCE: Duration = Duration::from_millis(400);
/// Largest camera frame accepted.
pub const MAX_FRAME_BYTES: usize = 4 << 20;

/// A telemetry frame from the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WireTelemetry {
    pub t: f64,
    pub pose: WirePose,
    pub twist: Twist,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_mps: Option<[f64; 2]>,
    #[serde(default)]
    pub cmd_seq: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imu: Option<serde_json::Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub battery: Option<serde_json::Value>,
}

/// A pose where only x, y and yaw are required.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WirePose {
    pub x: f64,
    pub y: f64,
    #[serde(default)]
    pub z: f64,
    #[serde(default)]
    pub roll: f64,
    #[serde(default)]
    pub pitch: f64,
    pub yaw: f64,
}

impl From<Pose> for WirePose {
    fn from(p: Pose) -> Self {
        Self {
            x: p.x,
            y: p.y,
            z: p.z,
            roll: p.roll,
            pitch: p.pitch,
            yaw: p.yaw,
        }
    }
}

impl WireTelemetry {
    pub fn from_sample(s: &RobotSample) -> Self {
        Self {
            t: s.t,
            pose: s.pose.into(),
            twist: s.twist,
            track_mps: Some(s.track_mps),
            cmd_seq: s.cmd_seq,
            imu: None,
            battery: None,
        }
    }

    /// The sample, if every number is finite.
    pub fn sample(&self, track_width_m: f64) -> Result<RobotSample, String> {
        let p = self.pose;
        let nums = [
            self.t,
            p.x,
            p.y,
            p.z,
            p.roll,
            p.pitch,
            p.yaw,
            self.twist.v,
            self.twist.w,
        ];
        if !nums.iter().all(|v| v.is_finite()) {
            return Err("telemetry: every number must be finite".into());
        }
        // Without track speeds, the ideal ones for the measured motion.
        let track_mps = self.track_mps.unwrap_or([
            self.twist.v - self.twist.w * track_width_m / 2.0,
            self.twist.v + self.twist.w * track_width_m / 2.0,
        ]);
        Ok(RobotSample {
            t: self.t,
            pose: Pose {
                x: p.x,
                y: p.y,
                z: p.z,
                roll: p.roll,
                pitch: p.pitch,
                yaw: p.yaw,
            },
            twist: self.twist,
            track_mps,
            cmd_seq: self.cmd_seq,
        })
    }
}

/// Messages the robot sends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum FromRobot {
    Telemetry(WireTelemetry),
    Pong {
        id: u64,
    },
    /// Optional: who is connecting, for the log.
    Hello {
        #[serde(default)]
        robot: Option<String>,
    },
}

/// Messages the server sends the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ToRobot {
    Cmd { v: f64, w: f64, seq: u64, sent: f64 },
    Ping { id: u64 },
    Error { code: String, message: String },
}

/// Where `/robot` hands a connecting robot's socket to the bridge. One robot at a time.
#[derive(Clone)]
pub struct RobotPort {
    tx: mpsc::Sender<WebSocket>,
    busy: Arc<AtomicBool>,
}

impl RobotPort {
    /// Whether a robot is connected now (a second one is refused).
    pub fn busy(&self) -> bool {
        self.busy.load(Ordering::Acquire)
    }

    /// Hands over an upgraded socket.
    pub async fn attach(&self, socket: WebSocket) {
        if self.tx.send(socket).await.is_err() {
            tracing::warn!("robot connected after the bridge stopped");
        }
    }
}

/// The bridge: waits for the robot's agent at `/robot`.
pub struct RobotWsBridge {
    sockets: mpsc::Receiver<WebSocket>,
    busy: Arc<AtomicBool>,
    track_width_m: f64,
}

impl RobotWsBridge {
    /// The bridge and the port the API's `/robot` route hands sockets to.
    pub fn new(track_width_m: f64) -> (RobotWsBridge, RobotPort) {
        let (tx, rx) = mpsc::channel(1);
        let busy = Arc::new(AtomicBool::new(false));
        (
            RobotWsBridge {
                sockets: rx,
                busy: busy.clone(),
                track_width_m,
            },
            RobotPort { tx, busy },
        )
    }
}

impl RobotBridge for RobotWsBridge {
    fn name(&self) -> &'static str {
        "robot-ws"
    }

    fn connect(self: Box<Self>) -> Result<BridgeLink, BridgeError> {
        let (ends, link) = super::LinkEnds::new("robot-ws")?;
        let runtime = ends.runtime.clone();
        runtime.spawn(accept_loop(*self, ends));
        Ok(link)
    }
}

async fn accept_loop(mut bridge: RobotWsBridge, ends: super::LinkEnds) {
    let super::LinkEnds {
        mut commands,
        telemetry,
        health,
        camera,
        extras,
        ..
    } = ends;
    let started = Instant::now();
    let mut frames = 0u64;
    loop {
        let socket = tokio::select! {
            s = bridge.sockets.recv() => match s { Some(s) => s, None => break },
            r = commands.changed() => { if r.is_err() { break; } continue; }
        };
        bridge.busy.store(true, Ordering::Release);
        health.send_modify(|h| {
            h.connected = true;
            h.connections += 1;
            h.rtt_ms = None;
        });
        tracing::info!("robot connected over robot-ws");
        let why = serve(
            socket,
            &mut commands,
            &telemetry,
            &health,
            &camera,
            &extras,
            &mut frames,
            started,
            bridge.track_width_m,
        )
        .await;
        health.send_modify(|h| h.connected = false);
        bridge.busy.store(false, Ordering::Release);
        tracing::warn!(reason = %why, "robot disconnected: it is out of reach");
        if why == "the control loop stopped" {
            break;
        }
    }
}

fn text(m: &ToRobot) -> Message {
    Message::Text(serde_json::to_string(m).unwrap_or_default().into())
}

/// Whether to answer the `n`th unreadable frame: the first ten, then ever more rarely (a
/// robot stuck sending garbage must not get a reply per frame).
fn say(n: u64) -> bool {
    n <= 10 || n.is_power_of_two()
}

/// One robot connection, until it closes or goes silent. Returns why it ended.
#[allow(clippy::too_many_arguments)]
async fn serve(
    mut socket: WebSocket,
    commands: &mut watch::Receiver<RobotCommand>,
    telemetry: &mpsc::Sender<RobotSample>,
    health: &watch::Sender<LinkHealth>,
    camera: &watch::Sender<Option<Arc<CameraFrame>>>,
    extras: &watch::Sender<Arc<RobotExtras>>,
    frames: &mut u64,
    started: Instant,
    track_width_m: f64,
) -> String {
    let sent = |started: Instant| started.elapsed().as_secs_f64();
    // A robot that comes back gets a stop before anything else.
    let stop = ToRobot::Cmd {
        v: 0.0,
        w: 0.0,
        seq: 0,
        sent: sent(started),
    };
    if socket.send(text(&stop)).await.is_err() {
        return "could not send the first stop".into();
    }
    commands.mark_unchanged();
    let mut ping = tokio::time::interval(super::PING_PERIOD);
    ping.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut beats = super::Heartbeats::default();
    let mut heard = Instant::now();
    let mut bad = 0u64;
    loop {
        let silence = tokio::time::sleep_until((heard + SILENCE).into());
        tokio::select! {
            r = commands.changed() => {
                if r.is_err() {
                    let _ = socket.send(text(&ToRobot::Cmd { v: 0.0, w: 0.0, seq: 0, sent: sent(started) })).await;
                    let _ = socket.send(Message::Close(None)).await;
                    return "the control loop stopped".into();
                }
                let c = *commands.borrow_and_update();
                let twist = c.in_force();
                let m = ToRobot::Cmd { v: twist.v, w: twist.w, seq: c.seq, sent: sent(started) };
                if socket.send(text(&m)).await.is_err() {
                    return "send failed".into();
                }
            }
            _ = ping.tick() => {
                let id = beats.ping();
                if socket.send(text(&ToRobot::Ping { id })).await.is_err() {
                    return "send failed".into();
                }
            }
            _ = silence => return format!("nothing from the robot for {} ms", SILENCE.as_millis()),
            msg = socket.recv() => {
                heard = Instant::now();
                match msg {
                    None => return "the robot closed the connection".into(),
                    Some(Err(e)) => return format!("read failed: {e}"),
                    Some(Ok(Message::Close(_))) => return "the robot closed the connection".into(),
                    Some(Ok(Message::Binary(b))) => {
                        if b.len() > MAX_FRAME_BYTES || !b.starts_with(&[0xFF, 0xD8]) {
                            bad += 1;
                            let e = ToRobot::Error { code: "bad_frame".into(), message: format!("camera frames are JPEG images of at most {} MiB", MAX_FRAME_BYTES >> 20) };
                            if say(bad) && socket.send(text(&e)).await.is_err() { return "send failed".into(); }
                            continue;
                        }
                        *frames += 1;
                        camera.send_replace(Some(Arc::new(CameraFrame { jpeg: b.to_vec(), at: Instant::now(), seq: *frames })));
                    }
                    Some(Ok(Message::Text(t))) => match serde_json::from_str::<FromRobot>(t.as_str()) {
                        Ok(FromRobot::Telemetry(w)) => match w.sample(track_width_m) {
                            Ok(s) => {
                                if w.battery.is_some() || w.imu.is_some() {
                                    extras.send_if_modified(|e| {
                                        let new = RobotExtras { battery: w.battery.clone(), imu: w.imu.clone() };
                                        let changed = **e != new;
                                        if changed { *e = Arc::new(new); }
                                        changed
                                    });
                                }
                                if telemetry.try_send(s).is_err() {
                                    tracing::debug!("robot-ws: control loop busy; sample dropped");
                                }
                            }
                            Err(message) => {
                                bad += 1;
                                let e = ToRobot::Error { code: "bad_field".into(), message };
                                if say(bad) && socket.send(text(&e)).await.is_err() { return "send failed".into(); }
                            }
                        },
                        Ok(FromRobot::Pong { id }) => beats.pong(id, health),
                        Ok(FromRobot::Hello { robot }) => {
                            tracing::info!(robot = robot.as_deref().unwrap_or("?"), "robot says hello");
                        }
                        Err(e) => {
                            bad += 1;
                            if say(bad) {
                                tracing::warn!(error = %e, bad, "robot-ws: unreadable message from the robot");
                                let e = ToRobot::Error { code: "bad_message".into(), message: format!("{e} (expected telemetry, pong or hello; see the README's robot protocol)") };
                                if socket.send(text(&e)).await.is_err() { return "send failed".into(); }
                            }
                        }
                    },
                    Some(Ok(_)) => {}
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn telemetry_needs_only_the_planar_pose_and_refuses_what_is_not_finite() {
        let m: FromRobot = serde_json::from_str(
            r#"{"type": "telemetry", "t": 1.5, "pose": {"x": 1, "y": 2, "yaw": 0.5}, "twist": {"v": 0.4, "w": 0.2}}"#,
        )
        .unwrap();
        let FromRobot::Telemetry(w) = m else {
            panic!("telemetry")
        };
        let s = w.sample(0.5).unwrap();
        assert_eq!(
            (s.pose.x, s.pose.y, s.pose.z, s.pose.yaw),
            (1.0, 2.0, 0.0, 0.5)
        );
        assert!((s.track_mps[0] - 0.35).abs() < 1e-12 && (s.track_mps[1] - 0.45).abs() < 1e-12);
        let bad = WireTelemetry {
            t: f64::NAN,
            ..w.clone()
        };
        assert!(bad.sample(0.5).is_err());
        assert!(serde_json::from_str::<FromRobot>(r#"{"type": "telemetry", "t": 1}"#).is_err());
        assert!(serde_json::from_str::<FromRobot>(r#"{"type": "warp"}"#).is_err());
        let cmd = serde_json::to_value(ToRobot::Cmd {
            v: 0.1,
            w: 0.0,
            seq: 3,
            sent: 1.0,
        })
        .unwrap();
        assert_eq!(cmd["type"], "cmd");
        assert_eq!(cmd["seq"], 3);
    }
}
