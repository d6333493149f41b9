//! What the control loop publishes and is asked: who a client is, the loop's tunables, its
//! refusals, and the robot state every dashboard (and the recording) is built from.

use crate::calibrate::rollout::ErrorStats;
use crate::geom::{Pose, Twist};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

/// Who asks the control loop for something: a websocket session (numbered from 1) or the
/// server's own gamepad. On the wire, its number.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[serde(transparent)]
pub struct ClientId(pub u64);

impl ClientId {
    /// The gamepad attached to the server (`--gamepad`).
    pub const GAMEPAD: ClientId = ClientId(0);

    pub fn is_gamepad(self) -> bool {
        self == Self::GAMEPAD
    }
}

impl std::fmt::Display for ClientId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.is_gamepad() {
            f.write_str("the gamepad")
        } else {
            write!(f, "client {}", self.0)
        }
    }
}

/// Tunables of the control loop.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlParams {
    /// No fresh command from the controller for this long stops the robot. Default 300 ms.
    pub deadman: Duration,
    /// Period of the loop that forwards commands and checks the deadman. Default 20 ms.
    pub tick: Duration,
    /// Telemetry older than this marks the robot link stale. Default 250 ms.
    pub stale_after: Duration,
    /// Telemetry older than this marks the robot link lost. Default 1 s.
    pub lost_after: Duration,
    /// The slip EKF's tunables (ADRC).
    pub ekf: crate::estimate::SlipEkfParams,
    /// The terrain model that names the ground from the telemetry; `None` classifies
    /// nothing.
    pub terrain_model: Option<Arc<crate::classify::TerrainModel>>,
    /// A controller whose session showed no sign of life (its dashboard froze, its network
    /// went half-open) holds the robot stopped, in every mode; this long after that, control
    /// is released so another operator can take over. Default 5 s.
    pub release_after_lapse: Duration,
    /// ADRC takes a fresh α, β from the slip EKF this often (the seed's 10 Hz). Default
    /// 100 ms.
    pub adrc_refresh: Duration,
    /// Assist acts on a prediction younger than this, of the command in force.
    /// Default 500 ms.
    pub assist_fresh: Duration,
    /// Without a current verdict, assist keeps its last judged command this long, then
    /// stops the robot. Default 500 ms: with `assist_fresh`, within the second the
    /// predictor checks assist's commands can be obeyed before braking.
    pub assist_hold: Duration,
    /// An operator command at least this large (m/s or rad/s) in auto mode takes over.
    /// Default 0.05.
    pub takeover: f64,
    /// A request for control that the controller leaves unanswered this long is refused by
    /// itself. Default [`REQUEST_TIMEOUT`].
    pub request_timeout: Duration,
}

/// How long a request for control waits for the controller's answer before it is refused.
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(30);

impl Default for ControlParams {
    fn default() -> Self {
        Self {
            deadman: Duration::from_millis(300),
            tick: Duration::from_millis(20),
            stale_after: Duration::from_millis(250),
            lost_after: Duration::from_secs(1),
            ekf: crate::estimate::SlipEkfParams::default(),
            terrain_model: None,
            release_after_lapse: Duration::from_secs(5),
            adrc_refresh: Duration::from_millis(100),
            assist_fresh: Duration::from_millis(500),
            assist_hold: Duration::from_millis(500),
            takeover: 0.05,
            request_timeout: REQUEST_TIMEOUT,
        }
    }
}

/// Why a request was refused; `code` goes on the wire.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    #[error("{holder} is in control; wait until it releases control")]
    ControlHeld { holder: ClientId },
    #[error("you are not in control: send take_control first")]
    NotInControl,
    #[error(
        "taking control from a non-loopback address needs the token printed at server start-up"
    )]
    Unauthorized,
    #[error("the control loop has stopped")]
    Stopped,
    #[error("{0}")]
    Unsupported(String),
    #[error("{0}")]
    Unavailable(String),
}

impl ControlError {
    pub fn code(&self) -> &'static str {
        match self {
            ControlError::ControlHeld { .. } => "control_held",
            ControlError::NotInControl => "not_in_control",
            ControlError::Unauthorized => "unauthorized",
            ControlError::Stopped | ControlError::Unavailable(_) => "unavailable",
            ControlError::Unsupported(_) => "unsupported",
        }
    }
}

/// What came of a request for control.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RequestOutcome {
    /// The controller handed control to the one who asked.
    HandedOver,
    /// The controller kept control.
    Refused,
    /// Unanswered for `request_timeout_s`: refused by itself, the controller keeps control.
    Expired,
    /// Another client asked after it (the controller is asked about the latest only).
    Replaced,
    /// The one who asked disconnected.
    Withdrawn,
    /// The controller released control, disconnected or lapsed: nobody is in control.
    ControllerLeft,
}

/// How a request for control ended: who asked, whom, and what came of it.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct RequestEnd {
    pub from: ClientId,
    pub from_name: Option<Arc<str>>,
    /// The controller it asked.
    pub to: ClientId,
    pub to_name: Option<Arc<str>>,
    pub outcome: RequestOutcome,
}

/// State of the robot link, as the dashboard shows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum LinkState {
    /// No measurement yet.
    Connecting,
    Ok,
    Stale,
    Lost,
}

/// Who decides the command: the operator alone, or the operator assisted by the predictor.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    #[default]
    Manual,
    Assist,
    /// Driving to the operator's goal along the planner's path; any operator input takes
    /// over.
    Auto,
}

/// Why the command in force is what it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CmdSource {
    /// Nobody is in control.
    Idle,
    /// The controller's latest command.
    Operator,
    /// The controller's command blended toward the predictor's safe suggestion (assist).
    Assist,
    /// Assist has no current verdict on the controller's command (it just changed, or the
    /// predictor is late): the robot keeps the last command assist judged, for up to
    /// `assist_hold`, then stops.
    AssistWait,
    /// The controller went quiet for longer than the deadman.
    Deadman,
    /// Auto mode: the low-level controller following the plan.
    Auto,
    /// The e-stop latch is set.
    Estop,
    /// The robot's own e-stop (or bumper) is set, as its link reports it.
    RobotEstop,
    /// The robot link is lost.
    LinkLost,
    /// The controller's session stopped answering: the robot waits, stopped, in every mode.
    Unsupervised,
    /// After an e-stop reset, a hand-over or a lapse, the controller's commands count as
    /// stops until it sends one at rest (a control held through it must be let go).
    HeldOff,
}

/// Everything a dashboard shows, as of the latest tick or measurement.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotState {
    /// Server clock (s since start).
    pub t: f64,
    /// Robot clock of the latest measurement (s).
    pub robot_t: f64,
    pub pose: Pose,
    /// Measured motion (track encoders).
    pub twist: Twist,
    /// Motion over the ground from the poses of the last second (null until half a second
    /// of them): tracks that turn while the robot is pinned show here as no motion.
    pub ground: Option<Twist>,
    /// The command in force after limits and arbitration.
    pub cmd: Twist,
    pub cmd_source: CmdSource,
    /// `seq` of the operator command the robot reports applying (command-to-robot latency).
    pub robot_cmd_seq: u64,
    /// The operator's last command as sent, before limits, and its `seq`.
    pub cmd_requested: Twist,
    pub cmd_seq: u64,
    pub track_mps: [f64; 2],
    /// Age of the latest measurement (ms).
    pub age_ms: u64,
    pub link: LinkState,
    pub controller: Option<ClientId>,
    pub estop: bool,
    /// The robot's own e-stop (or bumper) is set, as its link reports it.
    pub robot_estop: bool,
    /// The controller's commands count as stops until one at rest (after an e-stop reset,
    /// a hand-over or a lapse).
    pub held_off: bool,
    /// Who latched the e-stop, while it is latched.
    pub estop_by: Option<ClientId>,
    /// The names the controller and the e-stop's latcher gave, if they did.
    pub controller_name: Option<Arc<str>>,
    pub estop_by_name: Option<Arc<str>>,
    /// Who asks the controller for control, and its name.
    pub control_request: Option<ClientId>,
    pub control_request_name: Option<Arc<str>>,
    /// When the pending request is refused by itself if the controller does not answer
    /// (server clock, as `t`).
    pub control_request_deadline: Option<f64>,
    /// How long a request waits for an answer (s).
    pub request_timeout_s: f64,
    /// How the latest request for control ended (kept until the next one ends).
    pub control_request_end: Option<RequestEnd>,
    /// The names clients go by (a name another client has gets a suffix: "alice (2)").
    #[serde(skip)]
    pub names: Arc<BTreeMap<ClientId, Arc<str>>>,
    pub mode: Mode,
    /// The operator's command after limits, before assist: what the predictor judges.
    pub cmd_operator: Twist,
    /// The goal and plan of auto mode (sent as its own `plan` message).
    #[serde(skip)]
    pub plan: Arc<PlanStatus>,
    /// The latest change of mode, why and by whom (sent in the `mode` message).
    #[serde(skip)]
    pub mode_change: Option<Arc<ModeChange>>,
    /// In auto mode, the mode the robot goes back to when auto ends (assist or manual).
    pub resume_mode: Option<Mode>,
    /// Auto mode's progress while it drives: the distance to go, the time without progress.
    pub progress: Option<AutoProgress>,
    /// The slip estimate and whether ADRC corrects with it (sent as `adrc`).
    pub slip: SlipStatus,
    /// The terrain under the robot, named from its motion (sent as `terrain_class`).
    #[serde(skip)]
    pub terrain: Option<Arc<TerrainClass>>,
    /// The correction ADRC applies to `cmd_operator` now, if it is on: the predictor
    /// predicts the command as the robot will be told it.
    #[serde(skip)]
    pub correction: Option<crate::predict::Correction>,
    /// The link's measured round trip (ms), where the bridge measures one.
    pub rtt_ms: Option<f64>,
    /// How much it varies (ms, about one standard deviation).
    #[serde(skip)]
    pub rtt_spread_ms: Option<f64>,
    /// Times the robot has connected (a bridge that reconnects counts up).
    pub connections: u64,
    /// The robot's battery and IMU as its link reported them, if it does.
    #[serde(skip)]
    pub extras: Arc<crate::bridge::RobotExtras>,
    /// What is wrong with a link that is up but cannot work (a wrong topic type, no
    /// odometry), in plain words.
    pub link_error: Option<Arc<str>>,
    /// Where the robot's pose comes from, where the link says (rosbridge: `map` or `odom`
    /// on `/tf`, or the odometry topic).
    pub pose_source: Option<Arc<str>>,
    /// `map -> odom`, where the link knows it (recorded on `/tf`; not sent to dashboards).
    #[serde(skip)]
    pub odom_in_map: Option<crate::geom::Pose>,
    /// Why control last changed hands without being asked (a controller that lapsed).
    pub control_note: Option<Arc<str>>,
    /// Jumps in the robot's reported pose so far, and the latest.
    pub pose_jumps: u64,
    pub pose_jump: Option<Arc<PoseJump>>,
    /// Increases with every publication.
    pub seq: u64,
}

/// The terrain classifier's verdict, as the `terrain_class` message reports it.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct TerrainClass {
    /// The terrain, `unfamiliar`, or null before the first full window.
    pub label: Option<String>,
    /// Score per known terrain (sum 1).
    pub scores: BTreeMap<String, f64>,
    /// The terrains the label stands for: the label, and those the model cannot tell
    /// apart from it (named together, e.g. artificial-turf and grass-gravel); empty when
    /// unfamiliar or unlabelled.
    pub alike: Vec<String>,
    /// The label's score: its `alike` group's share (the group counting its best member's
    /// score) of every group's.
    pub score: Option<f64>,
    /// filling, degenerate (the robot stood still: the last label is held) or ready.
    pub window: crate::classify::WindowState,
    /// Whether the window is still filling, and how far.
    pub filling: bool,
    pub have: usize,
    pub need: usize,
    /// Distance to the nearest known terrain and the threshold above which it is
    /// unfamiliar.
    pub distance: Option<f64>,
    pub threshold: f64,
    /// The ground under the window, for a model that measures it: its slope and
    /// unevenness, and the most of each the model was trained on (beyond either the label
    /// is `unfamiliar`).
    pub ground: Option<GroundClass>,
    /// Robot clock of the sample it classified (s).
    pub t: f64,
}

/// The ground under the terrain classifier's window (see `classify::WindowedLs::ground`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct GroundClass {
    /// Tilt of the mean up axis (degrees).
    pub slope_deg: f64,
    /// Spread of the up axis over the window (rad): 0 on any plane.
    pub unevenness: f64,
    /// The steepest and most uneven ground the model was trained on.
    pub max_slope_deg: Option<f64>,
    pub max_unevenness: Option<f64>,
}

/// The slip EKF's estimate, as the `adrc` message reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default, schemars::JsonSchema)]
pub struct SlipStatus {
    /// ADRC corrects the commands with this estimate.
    pub enabled: bool,
    pub alpha: [f64; 3],
    pub beta: [f64; 3],
    /// Standard deviations of α1..3, β1..3.
    pub sigma: [f64; 6],
}

/// Where auto mode is with the current goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PlanPhase {
    /// No goal yet.
    #[default]
    Idle,
    /// The planner thread is searching.
    Planning,
    /// Following the plan.
    Driving,
    Arrived,
    /// The planner found no path (its reason is in the message).
    NoPath,
    /// The planner failed, the robot got stuck, or its pose jumped.
    Failed,
    /// The operator cancelled, took over, changed mode or left.
    Cancelled,
}

/// Where auto mode stands, as the `plan` message reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Default, schemars::JsonSchema)]
pub struct PlanStatus {
    /// Increases with every change.
    pub seq: u64,
    pub status: PlanPhase,
    pub goal: Option<[f64; 2]>,
    pub waypoints: Vec<[f64; 2]>,
    /// Index in `waypoints` of the one being driven to.
    pub next: usize,
    /// Length of the path still to drive (m).
    pub length: f64,
    /// Edges simulated and planning wall time (ms) for this goal, replans included.
    pub edges_simulated: usize,
    pub compute_ms: f64,
    /// Replans so far (one at every waypoint).
    pub replans: usize,
    /// What happened, in words, for the dashboard.
    pub message: String,
    /// When the drive failed (no path, no progress, a pose jump): what the operator can do.
    pub advice: Option<String>,
}

/// A jump in the robot's reported pose: a restarted robot driver, a relocalisation, an
/// odometry reset. The trail breaks there and the estimators start again.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct PoseJump {
    /// Server clock when it was seen (s).
    pub t: f64,
    /// Where the robot was and where it is now said to be (m).
    pub from: [f64; 2],
    pub to: [f64; 2],
    pub distance_m: f64,
    /// Robot clock before and after (s).
    pub robot_t: [f64; 2],
    /// In plain words.
    pub reason: String,
}

/// Why the mode changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ModeCause {
    /// The operator set a goal: auto mode drives there.
    Goal,
    /// The operator chose a mode (the assist box, a `mode` message).
    Chosen,
    /// An operator command in auto mode took over.
    Takeover,
    /// Auto mode reached its goal.
    Arrived,
    /// Auto mode stopped by itself: no progress, the planner failed, the pose jumped.
    Failed,
    /// The planner found no path to the goal.
    NoPath,
    /// The operator cancelled the goal.
    Cancelled,
    /// The e-stop was latched: auto mode does not start again after its reset.
    Estop,
    /// The robot's own e-stop was set: auto mode does not start again after it clears.
    RobotEstop,
    /// Control was released, handed over or lost: the mode goes back to manual.
    ControlLeft,
}

/// The latest change of mode, as the `mode` message reports it.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct ModeChange {
    /// Increases with every change.
    pub seq: u64,
    /// Server clock (s): dashboards announce it for a few seconds from then.
    pub t: f64,
    pub from: Mode,
    pub to: Mode,
    pub cause: ModeCause,
    /// Who did it, where someone did (the operator, who latched the e-stop), and the name
    /// they gave.
    pub by: Option<ClientId>,
    pub by_name: Option<Arc<str>>,
    /// The change in words ("AUTO ended: client 3 took over · assist back on").
    pub text: String,
    /// How `text` names `by` ("client 3", a name): that client's own dashboard says "you".
    pub actor: Option<String>,
}

/// Auto mode's progress while it drives, in telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct AutoProgress {
    /// Distance still to drive along the plan (m).
    pub to_go_m: f64,
    /// Seconds of driving since the distance to go last fell by 0.1 m.
    pub no_progress_s: f64,
    /// Auto mode stops after this long without progress (s).
    pub limit_s: f64,
}

/// How far the live predictions can be trusted, from the last minute of them.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Trust {
    /// Position (and heading) error of the predictions compared over the window.
    pub errors: ErrorStats,
    /// With online adaptation: the error of the model without it, on those of the same
    /// predictions rolled out again that way (one every half second of the robot's time);
    /// null with adaptation off or before any. Before/after adaptation, side by side.
    pub unadapted: Option<ErrorStats>,
    pub window_s: f64,
    /// 3 s predictions land farther than `mismatch_p95_3s_m` one time in twenty: the model
    /// does not match this robot (calibrate it).
    pub mismatch: bool,
    pub mismatch_p95_3s_m: f64,
    /// Of the predictions compared in the window, how many were rolled out again because
    /// the command changed within their horizon.
    pub replayed: usize,
    /// Median cost of one comparison (ms): a replay's physics, or the lookup of a held
    /// command's path.
    pub cost_ms_median: f64,
}
