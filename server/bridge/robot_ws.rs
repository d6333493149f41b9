//! `--bridge robot-ws`: the robot's own agent connects to the server at `/robot` (a
//! websocket; the token is always required) and speaks JSON text frames plus binary JPEG
//! camera frames. The protocol, in full (also in the README):
//!
//! Robot to server:
//! - `{"type": "telemetry", "t": s, "pose": {"x", "y", "z", "roll", "pitch", "yaw"},
//!   "twist": {"v", "w"}, "track_mps": [l, r], "cmd_seq": n, "imu": {...}, "battery":
//!   {...}}` at the robot's rate (e.g. 50 Hz): its clock, measured pose (m, rad; REP 103),
//!   measured motion, the `seq` of the command it is applying. `z`, `roll`, `pitch`,
//!   `track_mps`, `cmd_seq`, `imu`, `battery` may be left out; `imu` and `battery` are
//!   passed on as sent, a value that is not an object as `{"value": ...}`.
//! - `{"type": "pong", "id": n}` answering each ping at once.
//! - optional `{"type": "stop_ack", "seq": n}`: the server's last stop (`"last": true`) was
//!   applied (telemetry whose `cmd_seq` is that stop's says the same).
//! - a binary frame: one JPEG image from its camera, or one depth image (starting with
//!   `TSD1`: [`crate::mapping::depth::DepthFrame::encode`] gives the layout) from its depth
//!   camera, which the live map (`serve --map live`) fuses.
//! - optional, a binary frame naming its camera: `TSC1`, a u16 (little-endian) length n, n
//!   bytes of a JSON object `{"camera": "rear"}`, then the JPEG ([`tag_frame`]). A plain
//!   JPEG is the front camera's (`"front"`); the server keeps each camera's latest frame
//!   and the dashboard shows `rear` while the robot reverses.
//!
//! Server to robot:
//! - `{"type": "cmd", "v": m/s, "w": rad/s, "seq": n, "sent": s}` at 50 Hz, a new command
//!   at once (`sent` is the server's clock); the first message after connecting is a stop.
//!   At shutdown the last words are a stop with a new `seq` and `"last": true`, three times
//!   over 100 ms, then the close ([`super::farewell`]). The robot must stop on its own when
//!   no command came for 500 ms.
//! - `{"type": "ping", "id": n}` five times a second (the round trip is measured from it).
//! - `{"type": "error", "code", "message"}` about a frame it could not read; the link stays.
//!
//! A robot silent for [`super::LIVENESS`] (1 s) is dropped; one that answers pings but
//! sends no telemetry for 3 s shows as a link error.

use super::{BridgeError, BridgeLink, LinkHealth, RobotBridge};
use crate::geom::{Pose, Twist};
use crate::sim::RobotSample;
use axum::extract::ws::{Message, WebSocket};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

mod conn;

/// Commands go to the robot at this period (50 Hz), a new one at once.
pub const COMMAND_PERIOD: Duration = Duration::from_millis(20);
/// Largest camera frame accepted.
pub const MAX_FRAME_BYTES: usize = 4 << 20;

/// A binary frame starting with these four bytes is a camera frame that names its camera.
pub const TAGGED_FRAME: &[u8; 4] = b"TSC1";

/// The JSON header of a tagged camera frame. Fields it does not know are ignored (a later
/// agent may say more about its frame).
#[derive(Debug, Deserialize)]
struct FrameHeader {
    #[serde(default)]
    camera: Option<String>,
}

/// `jpeg` as a robot-ws camera frame of `camera`: `TSC1`, the header's length (u16,
/// little-endian), the header `{"camera": ...}`, the JPEG. The front camera's frames may
/// stay plain JPEGs (what agents before camera names send).
pub fn tag_frame(camera: &str, jpeg: &[u8]) -> Vec<u8> {
    let header = serde_json::json!({ "camera": camera }).to_string();
    let mut b = Vec::with_capacity(6 + header.len() + jpeg.len());
    b.extend_from_slice(TAGGED_FRAME);
    b.extend_from_slice(&(header.len() as u16).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    b.extend_from_slice(jpeg);
    b
}

/// The camera a binary camera frame is from and its JPEG bytes: a plain frame is the front
/// camera's; a tagged one ([`tag_frame`]) names its own (no name: the front).
pub fn untag_frame(b: &[u8]) -> Result<(String, &[u8]), String> {
    let Some(rest) = b.strip_prefix(TAGGED_FRAME) else {
        return Ok((super::FRONT_CAMERA.to_string(), b));
    };
    let n = match rest {
        [lo, hi, ..] => u16::from_le_bytes([*lo, *hi]) as usize,
        _ => return Err("a TSC1 frame cut before its header's length".into()),
    };
    let header = rest
        .get(2..2 + n)
        .ok_or_else(|| format!("a TSC1 frame cut inside its {n}-byte header"))?;
    let h: FrameHeader = serde_json::from_slice(header).map_err(|e| {
        format!("a TSC1 frame's header is not a JSON object {{\"camera\": name}}: {e}")
    })?;
    let camera = h.camera.unwrap_or_else(|| super::FRONT_CAMERA.to_string());
    if !super::camera_name_ok(&camera) {
        return Err(format!(
            "camera name {camera:?}: 1 to 32 of a-z, 0-9, _ and -"
        ));
    }
    Ok((camera, &rest[2 + n..]))
}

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
    /// Optional: the robot applied the server's last stop (`seq` of that `cmd`). Telemetry
    /// whose `cmd_seq` is that stop's acknowledges it too.
    StopAck {
        seq: u64,
    },
}

/// Messages the server sends the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ToRobot {
    Cmd {
        v: f64,
        w: f64,
        seq: u64,
        sent: f64,
        /// The server is shutting down: this stop is its last word (said three times). An
        /// agent may answer `stop_ack` with its `seq`.
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        last: bool,
    },
    Ping {
        id: u64,
    },
    Error {
        code: String,
        message: String,
    },
}

/// Where `/robot` hands a connecting robot's socket to the bridge. One robot at a time:
/// the route [`RobotPort::claim`]s the link before it upgrades, atomically, and the claim
/// travels with the socket until the connection ends.
#[derive(Clone)]
pub struct RobotPort {
    tx: mpsc::Sender<(WebSocket, RobotClaim)>,
    busy: Arc<AtomicBool>,
}

/// The one robot link, held from the route's check to the connection's end.
pub struct RobotClaim {
    busy: Arc<AtomicBool>,
}

impl Drop for RobotClaim {
    fn drop(&mut self) {
        self.busy.store(false, Ordering::Release);
    }
}

impl RobotPort {
    /// The link, if no robot holds it (a second robot is refused, however close in time).
    pub fn claim(&self) -> Option<RobotClaim> {
        self.busy
            .compare_exchange(false, true, Ordering::AcqRel, Ordering::Acquire)
            .ok()
            .map(|_| RobotClaim {
                busy: self.busy.clone(),
            })
    }

    /// Hands over an upgraded socket with its claim.
    pub async fn attach(&self, socket: WebSocket, claim: RobotClaim) {
        if self.tx.send((socket, claim)).await.is_err() {
            tracing::warn!("robot connected after the bridge stopped");
        }
    }
}

/// The bridge: waits for the robot's agent at `/robot`.
pub struct RobotWsBridge {
    sockets: mpsc::Receiver<(WebSocket, RobotClaim)>,
    track_width_m: f64,
    plausible: super::Plausibility,
}

impl RobotWsBridge {
    /// The bridge and the port the API's `/robot` route hands sockets to.
    pub fn new(track_width_m: f64, plausible: super::Plausibility) -> (RobotWsBridge, RobotPort) {
        let (tx, rx) = mpsc::channel(1);
        let busy = Arc::new(AtomicBool::new(false));
        (
            RobotWsBridge {
                sockets: rx,
                track_width_m,
                plausible,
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
        let mut link = link;
        link.task = Some(runtime.spawn(accept_loop(*self, ends)));
        Ok(link)
    }
}

async fn accept_loop(mut bridge: RobotWsBridge, mut ends: super::LinkEnds) -> super::LinkEnd {
    let started = Instant::now();
    let mut frames = 0u64;
    loop {
        let (socket, claim) = tokio::select! {
            s = bridge.sockets.recv() => match s { Some(s) => s, None => return super::LinkEnd::NoRobot },
            _ = super::control_gone(&mut ends.commands) => return super::LinkEnd::NoRobot,
        };
        ends.health.send_modify(LinkHealth::up);
        tracing::info!("robot connected over robot-ws");
        let end = conn::serve(socket, &mut ends, &bridge, &mut frames, started).await;
        ends.health.send_modify(LinkHealth::down);
        drop(claim);
        match end {
            Ended::Shutdown(end) => {
                return end;
            }
            Ended::Lost(why) => {
                tracing::warn!(reason = %why, "robot disconnected: it is out of reach")
            }
        }
    }
}

/// How one robot connection ended.
enum Ended {
    /// The control loop stopped: the last stop was written (or could not be).
    Shutdown(super::LinkEnd),
    /// The robot went, and why.
    Lost(String),
}

fn text(m: &ToRobot) -> Message {
    Message::Text(serde_json::to_string(m).unwrap_or_default().into())
}

/// Whether to answer the `n`th unreadable frame: the first ten, then ever more rarely (a
/// robot stuck sending garbage must not get a reply per frame).
fn say(n: u64) -> bool {
    n <= 10 || n.is_power_of_two()
}

/// A frame, sent within [`super::LIVENESS`]: a robot that stops reading must not hang the
/// link.
async fn send(socket: &mut WebSocket, m: Message) -> Result<(), String> {
    match tokio::time::timeout(super::LIVENESS, socket.send(m)).await {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => Err(format!("send failed: {e}")),
        Err(_) => Err("the robot stopped reading what we send".into()),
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
            last: false,
        })
        .unwrap();
        assert_eq!(cmd["type"], "cmd");
        assert_eq!(cmd["seq"], 3);
        assert!(
            cmd.get("last").is_none(),
            "an ordinary command is as it was"
        );
        let m: FromRobot = serde_json::from_str(r#"{"type": "stop_ack", "seq": 8}"#).unwrap();
        assert_eq!(m, FromRobot::StopAck { seq: 8 });
    }
}
