//! The `/ws` wire protocol, once: what clients send ([`ClientMsg`]), what the server sends
//! and records ([`ServerMsg`] and its payloads). JSON text frames with a `type` field, as
//! DESIGN.md fixes them. The MCAP channel schemas are generated from these same types
//! ([`schema`]), so the wire, the recordings and `docs/protocol.schema.json` cannot drift.

pub mod foxglove;
pub use crate::runtime::wire::map;
pub use foxglove::msgs::{FoxglovePose, PoseInFrame, Quaternion, Time, Vector3};
pub use map::MapTiles;
pub mod replay;
pub mod schema;
pub use crate::runtime::wire::traversability;
pub use traversability::TraversabilityMsg;

use crate::geom::{Pose, Twist};
use crate::input::gamepad::PadStatus;
use crate::predict::{Failure, Prediction, TrajectoryPoint, Verdict};
use crate::runtime::predict::{Alert, LivePrediction};
use crate::runtime::{
    ClientId, CmdSource, LinkState, Mode, PlanStatus, PoseJump, RequestEnd, RobotState, SlipStatus,
    TerrainClass,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::sync::Arc;

/// Version of this protocol, in `hello`.
pub const PROTOCOL_VERSION: u32 = 1;

/// Largest text message a server parses; anything longer gets a `too_large` error.
pub const MAX_TEXT_BYTES: usize = 16 * 1024;

/// What a client sends. Unknown fields are refused, so a misspelt field is an error rather
/// than silently ignored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMsg {
    /// Drive: forward speed (m/s) and yaw rate (rad/s, counter-clockwise), held until the
    /// next; only from the client in control, at 20 Hz while driving (the deadman stops the
    /// robot 300 ms after the last).
    Cmd {
        v: f64,
        w: f64,
        /// Echoed in telemetry as `cmd_seq` (command-to-robot latency).
        #[serde(default)]
        seq: u64,
    },
    /// Ask for control; from a non-loopback address with the token printed at start-up.
    TakeControl {
        #[serde(default)]
        token: Option<String>,
    },
    ReleaseControl {},
    /// Ask the controller for control (with nobody in control, take it); the same token
    /// rule as `take_control`.
    RequestControl {
        #[serde(default)]
        token: Option<String>,
    },
    /// The controller hands control to the one who asks (`accept`), or refuses.
    AnswerControl {
        accept: bool,
    },
    /// Latch the e-stop (anyone may).
    Estop {},
    /// Clear the e-stop latch: the controller, or anyone authorised while nobody is.
    EstopReset {
        #[serde(default)]
        token: Option<String>,
    },
    /// Auto mode: plan to this point (m) and drive there.
    Goal {
        x: f64,
        y: f64,
    },
    CancelGoal {},
    Mode {
        mode: Mode,
    },
    /// ADRC slip compensation on or off.
    Adrc {
        enabled: bool,
    },
    /// Start or stop an MCAP recording on the server.
    Record {
        on: bool,
    },
    /// The operator's name, shown to everyone while this client controls or latched the
    /// e-stop (1 to 32 printable characters).
    Name {
        name: String,
    },
    /// Start a trial of the mission (`serve --mission`) in a condition: the robot goes to
    /// the start, the clock starts; needs control.
    MissionStart {
        condition: crate::mission::Condition,
    },
    /// End the running trial now (it is written as `aborted`); needs control.
    MissionStop {},
    /// Mark this moment: an event with an optional note (at most 200 characters) written
    /// to the recording (`/mark`) and to the running trial's log; anyone may.
    Mark {
        #[serde(default)]
        note: Option<String>,
    },
    /// Rate the assistance of trial `trial` (its id) from 0 to 5, with a comment.
    MissionRate {
        trial: String,
        rating: f64,
        #[serde(default)]
        comment: Option<String>,
    },
}

impl ClientMsg {
    /// Every `type` a client may send, in the order the errors list them.
    pub const TYPES: [&'static str; 17] = [
        "cmd",
        "take_control",
        "release_control",
        "request_control",
        "answer_control",
        "estop",
        "estop_reset",
        "goal",
        "cancel_goal",
        "mode",
        "adrc",
        "record",
        "name",
        "mission_start",
        "mission_stop",
        "mission_rate",
        "mark",
    ];

    pub fn kind(&self) -> &'static str {
        match self {
            ClientMsg::Cmd { .. } => "cmd",
            ClientMsg::TakeControl { .. } => "take_control",
            ClientMsg::ReleaseControl {} => "release_control",
            ClientMsg::RequestControl { .. } => "request_control",
            ClientMsg::AnswerControl { .. } => "answer_control",
            ClientMsg::Estop {} => "estop",
            ClientMsg::EstopReset { .. } => "estop_reset",
            ClientMsg::Goal { .. } => "goal",
            ClientMsg::CancelGoal {} => "cancel_goal",
            ClientMsg::Mode { .. } => "mode",
            ClientMsg::Adrc { .. } => "adrc",
            ClientMsg::Record { .. } => "record",
            ClientMsg::Name { .. } => "name",
            ClientMsg::MissionStart { .. } => "mission_start",
            ClientMsg::MissionStop {} => "mission_stop",
            ClientMsg::MissionRate { .. } => "mission_rate",
            ClientMsg::Mark { .. } => "mark",
        }
    }
}

/// Why a client message could not be read; `code` goes on the wire.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct DecodeError {
    /// `bad_json`, `bad_message`, `unknown_type` or `bad_field`.
    pub code: &'static str,
    pub message: String,
}

/// Reads one client message. Never panics, whatever the text (fuzzed in the tests).
pub fn decode(text: &str) -> Result<ClientMsg, DecodeError> {
    let err = |code, message: String| DecodeError { code, message };
    let value: Value =
        serde_json::from_str(text).map_err(|e| err("bad_json", format!("not JSON: {e}")))?;
    let known = ClientMsg::TYPES.join(", ");
    let kind = match value.as_object().map(|o| o.get("type")) {
        None => {
            return Err(err(
                "bad_message",
                "expected a JSON object with a \"type\" field".into(),
            ))
        }
        Some(Some(Value::String(k))) => k.clone(),
        Some(_) => {
            return Err(err(
                "bad_message",
                format!("missing \"type\" (one of {known})"),
            ))
        }
    };
    if !ClientMsg::TYPES.contains(&kind.as_str()) {
        return Err(err(
            "unknown_type",
            format!("unknown message type {kind:?} (expected one of {known})"),
        ));
    }
    serde_json::from_value(value).map_err(|e| err("bad_field", format!("{kind}: {e}")))
}

/// Who a client is to the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    Controller,
    Viewer,
}

/// What the server sends (and records), by `type`.
#[derive(Debug, Clone, Serialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMsg {
    Hello(Box<Hello>),
    Telemetry(Box<Telemetry>),
    Control(Control),
    Mode(ModeMsg),
    Adrc(SlipStatus),
    TerrainClass(Arc<TerrainClass>),
    Plan(Arc<PlanStatus>),
    Prediction(PredictionMsg),
    Alert(AlertMsg),
    Camera(CameraNote),
    /// Changed tiles of the live elevation map (`serve --map live`).
    MapTiles(std::sync::Arc<MapTiles>),
    /// The traversability network's verdict on the metre ahead, beside physics'.
    Traversability(std::sync::Arc<TraversabilityMsg>),
    Recording(RecordingStatus),
    /// The mission and its trial (`serve --mission`): on connecting, and as it goes.
    Mission(Arc<crate::runtime::mission::MissionMsg>),
    Error(ErrorMsg),
    /// Recorded only: an operator command as it came (`/cmd`).
    Cmd(CmdRecord),
    /// A moment marked (`mark`): recorded on `/mark` and sent back to who marked it.
    Mark(MarkRecord),
}

impl ServerMsg {
    /// The JSON text frame.
    pub fn to_text(&self) -> String {
        // Every payload is plain data (no maps with non-string keys): cannot fail.
        serde_json::to_string(self).unwrap_or_default()
    }

    pub fn error(code: &str, message: impl std::fmt::Display) -> Self {
        ServerMsg::Error(ErrorMsg::new(code, message))
    }
}

/// What every session's `hello` says first, live or replay.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Greeting {
    pub protocol: u32,
    pub server: String,
    pub client_id: ClientId,
    pub role: Role,
    pub controller: Option<ClientId>,
    /// Taking control from this client needs the token.
    pub needs_token: bool,
    pub deadman_ms: u64,
}

impl Greeting {
    /// This server's greeting to watcher `client_id`.
    pub fn viewer(
        client_id: ClientId,
        controller: Option<ClientId>,
        needs_token: bool,
        deadman_ms: u64,
    ) -> Self {
        Greeting {
            protocol: PROTOCOL_VERSION,
            server: concat!("tracksight ", env!("CARGO_PKG_VERSION")).into(),
            client_id,
            role: Role::Viewer,
            controller,
            needs_token,
            deadman_ms,
        }
    }
}

/// The first message of every session.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Hello {
    #[serde(flatten)]
    pub greeting: Greeting,
    pub robot: crate::robot::RobotDescription,
    pub terrain: TerrainInfo,
    pub recording: RecordingStatus,
    /// The robot link: `sim`, `ws` or `rosbridge`.
    pub bridge: String,
    /// The ground predictions run on: `prior` (the terrain file), `live` or `prior+live`
    /// (the live map, whose tiles come as `map_tiles`).
    pub map: String,
    /// What the world is taken from, in words: "live map, nothing known beyond what the
    /// robot has seen" (a real robot with no terrain file), "terrain X", or "terrain X as
    /// a prior, overwritten by what the robot sees".
    pub world: Arc<str>,
    /// This run of the server, new at every start: a client that reconnects to another
    /// session knows the server restarted (the robot, its trail and every figure anew).
    pub session: Arc<str>,
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct TerrainInfo {
    pub name: String,
    /// x0, y0, x1, y1 (m).
    pub bounds: [f64; 4],
    pub resolution: f64,
}

/// The robot's state, 30 times a second per dashboard and at every publication in a
/// recording.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Telemetry {
    /// Server clock (s).
    pub t: f64,
    /// Robot clock of the latest measurement (s).
    pub robot_t: f64,
    pub pose: Pose,
    /// Measured motion (track encoders).
    pub twist: Twist,
    /// Motion over the ground, from the last second's poses (null until known).
    pub ground: Option<Twist>,
    /// The command in force after limits, ADRC and arbitration.
    pub cmd: Twist,
    pub cmd_source: CmdSource,
    /// The operator's last command as sent, before limits, and its `seq`.
    pub cmd_requested: Twist,
    pub cmd_seq: u64,
    /// What the predictor judges: the operator's command after limits, before assist.
    pub cmd_operator: Twist,
    /// `seq` of the operator command the robot reports applying.
    pub robot_cmd_seq: u64,
    pub track_mps: [f64; 2],
    pub mode: Mode,
    /// In auto mode, the mode it goes back to when it ends (assist or manual).
    pub resume_mode: Option<Mode>,
    /// Auto mode's progress while it drives: distance to go, seconds without progress.
    pub progress: Option<crate::runtime::modes::AutoProgress>,
    /// Age of the latest measurement (ms); null before the first.
    pub age_ms: Option<u64>,
    pub link: LinkState,
    pub rtt_ms: Option<f64>,
    pub connections: u64,
    pub link_error: Option<Arc<str>>,
    /// Where the robot's pose comes from ("odom -> base_link from /tf (odometry: it
    /// drifts)"); null where the link does not say (the embedded robot, robot-ws).
    pub pose_source: Option<Arc<str>>,
    pub pose_jumps: u64,
    pub pose_jump: Option<Arc<PoseJump>>,
    /// As the robot's link sent them.
    pub battery: Option<Value>,
    pub imu: Option<Value>,
    pub controller: Option<ClientId>,
    pub you_control: bool,
    /// The controller's name, if it gave one.
    pub controller_name: Option<Arc<str>>,
    pub estop: bool,
    /// The robot's own e-stop (or bumper) is set (`--ros-robot-estop-topic`): the robot
    /// is sent stops while it is.
    pub robot_estop: bool,
    /// The controller's commands count as stops until it sends one at rest: after an
    /// e-stop reset, a hand-over or a lapse, a control held through it must be let go
    /// before it drives.
    pub held_off: bool,
    /// Who latched the e-stop (client id; 0 is the gamepad), while it is latched.
    pub estop_by: Option<ClientId>,
    pub estop_by_name: Option<Arc<str>>,
    pub gamepad: PadStatus,
}

impl Telemetry {
    /// `st` as client `viewer` sees it (`None`: nobody's view, the recording's).
    pub fn of(st: &RobotState, viewer: Option<ClientId>, pad: &PadStatus) -> Self {
        Telemetry {
            t: st.t,
            robot_t: st.robot_t,
            pose: st.pose,
            twist: st.twist,
            ground: st.ground,
            cmd: st.cmd,
            cmd_source: st.cmd_source,
            cmd_requested: st.cmd_requested,
            cmd_seq: st.cmd_seq,
            cmd_operator: st.cmd_operator,
            robot_cmd_seq: st.robot_cmd_seq,
            track_mps: st.track_mps,
            mode: st.mode,
            resume_mode: st.resume_mode,
            progress: st.progress,
            age_ms: (st.age_ms != u64::MAX).then_some(st.age_ms),
            link: st.link,
            rtt_ms: st.rtt_ms,
            connections: st.connections,
            link_error: st.link_error.clone(),
            pose_source: st.pose_source.clone(),
            pose_jumps: st.pose_jumps,
            pose_jump: st.pose_jump.clone(),
            battery: st.extras.battery.clone(),
            imu: st.extras.imu.clone(),
            controller: st.controller,
            you_control: viewer.is_some() && st.controller == viewer,
            controller_name: st.controller_name.clone(),
            estop: st.estop,
            robot_estop: st.robot_estop,
            held_off: st.held_off,
            estop_by: st.estop_by,
            estop_by_name: st.estop_by_name.clone(),
            gamepad: pad.clone(),
        }
    }
}

/// Who is in control, sent when it (or the e-stop latch) changes.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Control {
    pub controller: Option<ClientId>,
    /// The controller's name, if it gave one.
    pub controller_name: Option<Arc<str>>,
    /// This client is in control (false in a recording).
    pub you: bool,
    pub role: Role,
    pub estop: bool,
    /// Who latched the e-stop, while it is latched, and the name it gave.
    pub estop_by: Option<ClientId>,
    pub estop_by_name: Option<Arc<str>>,
    /// Who asks the controller for control, and its name.
    pub request_from: Option<ClientId>,
    pub request_from_name: Option<Arc<str>>,
    /// Seconds left, as this message was sent, before the pending request is refused by
    /// itself (every page counts down from it).
    pub request_expires_in_s: Option<f64>,
    /// When the pending request is refused by itself, on the server clock (telemetry's `t`).
    pub request_deadline: Option<f64>,
    /// How long a request waits for the controller's answer (s).
    pub request_timeout_s: f64,
    /// How the latest request ended (handed over, refused, expired, ...): kept until the
    /// next one ends.
    pub request_ended: Option<RequestEnd>,
    /// The name this client goes by: the one it gave, with a suffix (" (2)") if another
    /// client already went by it.
    pub you_name: Option<Arc<str>>,
    /// Why control last changed hands without being asked, or how a request ended.
    pub reason: Option<Arc<str>>,
}

impl Control {
    pub fn of(st: &RobotState, viewer: Option<ClientId>) -> Self {
        let you = viewer.is_some() && st.controller == viewer;
        Control {
            controller: st.controller,
            controller_name: st.controller_name.clone(),
            you,
            role: if you { Role::Controller } else { Role::Viewer },
            estop: st.estop,
            estop_by: st.estop_by,
            estop_by_name: st.estop_by_name.clone(),
            request_from: st.control_request,
            request_from_name: st.control_request_name.clone(),
            request_expires_in_s: st
                .control_request_deadline
                .map(|d| ((d - st.t).max(0.0) * 1000.0).round() / 1000.0),
            request_deadline: st.control_request_deadline,
            request_timeout_s: st.request_timeout_s,
            request_ended: st.control_request_end.clone(),
            you_name: viewer.and_then(|v| st.names.get(&v).cloned()),
            reason: st.control_note.clone(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ModeMsg {
    pub mode: Mode,
    /// The latest change of mode: why, by whom, in words (dashboards announce it for a
    /// few seconds from its `t`); null before the first.
    pub change: Option<Arc<crate::runtime::modes::ModeChange>>,
}

/// The live prediction, or an `unknown` one with no path when there is none (no live
/// robot state), so that nothing stale stays on screen.
#[derive(Debug, Clone, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum PredictionMsg {
    Live(Arc<LivePrediction>),
    None(NoPrediction),
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct NoPrediction {
    pub verdict: Verdict,
    pub failure: Option<Failure>,
    pub trajectory: Vec<TrajectoryPoint>,
    pub suggestion: Option<Prediction>,
}

/// How soon a failure is predicted, for the banner and the rumble.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct AlertMsg {
    #[serde(flatten)]
    pub alert: Alert,
    /// Server time of the state the prediction started from (s); absent with no
    /// prediction.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
}

/// The `prediction` and `alert` messages for the latest prediction.
pub fn prediction_messages(p: Option<&Arc<LivePrediction>>) -> (ServerMsg, ServerMsg) {
    match p {
        Some(p) => (
            ServerMsg::Prediction(PredictionMsg::Live(p.clone())),
            ServerMsg::Alert(AlertMsg {
                alert: p.alert,
                t: Some(p.t),
            }),
        ),
        None => (
            ServerMsg::Prediction(PredictionMsg::None(NoPrediction {
                verdict: Verdict::Unknown,
                failure: None,
                trajectory: vec![],
                suggestion: None,
            })),
            ServerMsg::Alert(AlertMsg {
                alert: Alert {
                    level: 0.0,
                    kind: Some(Verdict::Unknown),
                    time_to_failure: None,
                    probability: None,
                },
                t: None,
            }),
        ),
    }
}

/// A new camera frame is at `/api/camera.jpg?camera=<camera>`.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CameraNote {
    pub seq: u64,
    pub age_ms: u64,
    /// Which of the robot's cameras: `front` (the main one, and every frame that names
    /// none), `rear`, or another name the robot gives.
    pub camera: String,
}

/// The server's MCAP recording: on or off, where, how much.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema, Default)]
pub struct RecordingStatus {
    /// A recorder that failed writes nothing more: it is not on.
    pub on: bool,
    pub error: Option<String>,
    /// The file being written (or the last one written).
    pub file: Option<String>,
    pub files: Vec<String>,
    pub written: u64,
    pub dropped: u64,
    /// The folder recordings go to.
    pub dir: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ErrorMsg {
    pub code: String,
    pub message: String,
    /// In a recording: the client that was told.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub client: Option<ClientId>,
}

impl ErrorMsg {
    /// An error for the client it is sent to (`client` is filled in only when recorded).
    pub fn new(code: &str, message: impl std::fmt::Display) -> Self {
        ErrorMsg {
            code: code.to_string(),
            message: message.to_string(),
            client: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CmdRecord {
    /// Who sent it (`client 3`, `the gamepad`).
    pub source: String,
    pub v: f64,
    pub w: f64,
    pub seq: u64,
}

/// A moment an operator marked, with what was happening then.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MarkRecord {
    /// Server time (s).
    pub t: f64,
    /// Who marked it (`client 3`) and the name they gave, if any.
    pub source: String,
    pub name: Option<String>,
    pub note: Option<String>,
    /// Where the robot was, and the mode.
    pub pose: crate::geom::Pose,
    pub mode: Mode,
    /// Whether a recording took it (and the trial's log, with a mission running).
    pub recorded: bool,
}

#[cfg(test)]
mod tests;
