//! The control loop: the one task that owns who is in control, the command in force, the
//! deadman and the e-stop latch, and the latest robot state.
//!
//! Operators talk to it through a [`ControlHandle`] (a bounded channel with a oneshot reply
//! per request). It forwards the command in force to the robot bridge at a fixed rate and
//! publishes [`RobotState`] on a `watch` for every dashboard; a slow dashboard never slows it.

pub mod plan;
pub mod predict;
mod supervise;

pub use supervise::{pose_jump, PoseJump, POSE_JUMP_M};

use crate::bridge::{BridgeLink, RobotCommand};
use crate::control::GoToGoalParams;
use crate::geom::PlanarPose;
use crate::geom::{Pose, Twist};
use crate::plan::drive::{FollowEvent, Follower, StuckParams};
use crate::robot::Limits;
use crate::sim::RobotSample;
use crate::terrain::BoxObstacle;
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot, watch};

/// A connected client (a websocket session, later the gamepad).
pub type ClientId = u64;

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
}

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
        }
    }
}

/// Why a request was refused; `code` goes on the wire.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    #[error("client {holder} is in control; wait until it releases control")]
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

#[derive(Debug)]
enum Request {
    Mode {
        client: ClientId,
        mode: Mode,
    },
    TakeControl {
        client: ClientId,
        authorized: bool,
    },
    Release {
        client: ClientId,
    },
    Cmd {
        client: ClientId,
        twist: Twist,
        seq: u64,
    },
    Estop {
        client: ClientId,
    },
    EstopReset {
        client: ClientId,
        /// The client has the token (or the loopback rule exempts it).
        authorized: bool,
    },
    /// The client's session showed no sign of life for its liveness deadline.
    Lapsed {
        client: ClientId,
    },
    /// The client's session is alive again after a lapse.
    Alive {
        client: ClientId,
    },
    Goal {
        client: ClientId,
        goal: [f64; 2],
    },
    Adrc {
        client: ClientId,
        enabled: bool,
    },
    CancelGoal {
        client: ClientId,
    },
    Gone {
        client: ClientId,
    },
}

/// State of the robot link, as the dashboard shows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkState {
    /// No measurement yet.
    Connecting,
    Ok,
    Stale,
    Lost,
}

/// Who decides the command: the operator alone, or the operator assisted by the predictor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CmdSource {
    /// Nobody is in control.
    Idle,
    /// The controller's latest command.
    Operator,
    /// The controller's command blended toward the predictor's safe suggestion (assist).
    Assist,
    /// The controller went quiet for longer than the deadman.
    Deadman,
    /// Auto mode: the low-level controller following the plan.
    Auto,
    /// The e-stop latch is set.
    Estop,
    /// The robot link is lost.
    LinkLost,
    /// The controller's session stopped answering: the robot waits, stopped, in every mode.
    Unsupervised,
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
    pub mode: Mode,
    /// The operator's command after limits, before assist: what the predictor judges.
    pub cmd_operator: Twist,
    /// The goal and plan of auto mode (sent as its own `plan` message).
    #[serde(skip)]
    pub plan: Arc<PlanStatus>,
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
    /// Times the robot has connected (a bridge that reconnects counts up).
    pub connections: u64,
    /// The robot's battery and IMU as its link reported them, if it does.
    #[serde(skip)]
    pub extras: Arc<crate::bridge::RobotExtras>,
    /// What is wrong with a link that is up but cannot work (a wrong topic type, no
    /// odometry), in plain words.
    pub link_error: Option<Arc<str>>,
    /// Why control last changed hands without being asked (a controller that lapsed).
    pub control_note: Option<Arc<str>>,
    /// Jumps in the robot's reported pose so far, and the latest.
    pub pose_jumps: u64,
    pub pose_jump: Option<Arc<PoseJump>>,
    /// Increases with every publication.
    pub seq: u64,
}

/// The terrain classifier's verdict, as the `terrain_class` message reports it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TerrainClass {
    /// The terrain, `unfamiliar`, or null before the first full window.
    pub label: Option<String>,
    /// Score per known terrain (sum 1).
    pub scores: BTreeMap<String, f64>,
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
    /// Robot clock of the sample it classified (s).
    pub t: f64,
}

/// The slip EKF's estimate, as the `adrc` message reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct SlipStatus {
    /// ADRC corrects the commands with this estimate.
    pub enabled: bool,
    pub alpha: [f64; 3],
    pub beta: [f64; 3],
    /// Standard deviations of α1..3, β1..3.
    pub sigma: [f64; 6],
}

/// Where auto mode stands, as the `plan` message reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct PlanStatus {
    /// Increases with every change.
    pub seq: u64,
    /// idle, planning, driving, arrived, no_path, failed, cancelled.
    pub status: &'static str,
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
}

/// What auto mode needs besides the control loop's own state (the planner thread's replies
/// come beside it, to [`spawn`]).
pub struct Planning {
    pub planner: plan::PlanHandle,
    /// Obstacles the avoid-obstacle behaviour senses.
    pub obstacles: Arc<Vec<BoxObstacle>>,
    pub controller: GoToGoalParams,
    pub stuck: StuckParams,
    /// Half length and half width of the robot (m).
    pub half_size_m: [f64; 2],
}

/// An operator command at least this large (m/s or rad/s) in auto mode takes over.
const TAKEOVER: f64 = 0.05;

struct AutoDrive {
    id: u64,
    goal: [f64; 2],
    follower: Option<Follower>,
    cmd: Twist,
    last_t: Option<f64>,
}

/// The clonable way in to the control loop.
#[derive(Clone)]
pub struct ControlHandle {
    requests: mpsc::Sender<(Request, oneshot::Sender<Result<(), ControlError>>)>,
    state: watch::Receiver<RobotState>,
}

impl ControlHandle {
    async fn ask(&self, req: Request) -> Result<(), ControlError> {
        let (tx, rx) = oneshot::channel();
        self.requests
            .send((req, tx))
            .await
            .map_err(|_| ControlError::Stopped)?;
        rx.await.map_err(|_| ControlError::Stopped)?
    }

    pub async fn take_control(
        &self,
        client: ClientId,
        authorized: bool,
    ) -> Result<(), ControlError> {
        self.ask(Request::TakeControl { client, authorized }).await
    }

    pub async fn release_control(&self, client: ClientId) -> Result<(), ControlError> {
        self.ask(Request::Release { client }).await
    }

    pub async fn cmd(&self, client: ClientId, twist: Twist, seq: u64) -> Result<(), ControlError> {
        self.ask(Request::Cmd { client, twist, seq }).await
    }

    pub async fn set_mode(&self, client: ClientId, mode: Mode) -> Result<(), ControlError> {
        self.ask(Request::Mode { client, mode }).await
    }

    pub async fn estop(&self, client: ClientId) -> Result<(), ControlError> {
        self.ask(Request::Estop { client }).await
    }

    /// Turns the ADRC slip compensation on or off (needs control).
    pub async fn set_adrc(&self, client: ClientId, enabled: bool) -> Result<(), ControlError> {
        self.ask(Request::Adrc { client, enabled }).await
    }

    /// Sets a goal: auto mode plans to it and drives there.
    pub async fn goal(&self, client: ClientId, goal: [f64; 2]) -> Result<(), ControlError> {
        self.ask(Request::Goal { client, goal }).await
    }

    pub async fn cancel_goal(&self, client: ClientId) -> Result<(), ControlError> {
        self.ask(Request::CancelGoal { client }).await
    }

    /// Resets the e-stop latch: the operator in control may, and anyone authorised (the
    /// token, or the loopback rule) while nobody is in control.
    pub async fn estop_reset(
        &self,
        client: ClientId,
        authorized: bool,
    ) -> Result<(), ControlError> {
        self.ask(Request::EstopReset { client, authorized }).await
    }

    /// `client`'s session showed no sign of life for its deadline (or is alive again).
    pub async fn lapsed(&self, client: ClientId, lapsed: bool) {
        let _ = if lapsed {
            self.ask(Request::Lapsed { client }).await
        } else {
            self.ask(Request::Alive { client }).await
        };
    }

    /// A client disconnected: if it was in control, the robot stops.
    pub async fn gone(&self, client: ClientId) {
        let _ = self.ask(Request::Gone { client }).await;
    }

    pub fn state(&self) -> watch::Receiver<RobotState> {
        self.state.clone()
    }
}

struct Loop {
    params: ControlParams,
    limits: Limits,
    started: Instant,
    controller: Option<ClientId>,
    /// Since when the controller's session has shown no sign of life.
    lapsed: Option<Instant>,
    /// Why control last changed hands when nobody asked (a lapse), for everyone.
    control_note: Option<Arc<str>>,
    last_cmd: Option<(Twist, Instant)>,
    requested: Twist,
    cmd_seq: u64,
    estop: bool,
    latest: Option<(RobotSample, Instant)>,
    health: watch::Receiver<crate::bridge::LinkHealth>,
    extras: crate::bridge::ExtrasFeed,
    seq: u64,
    mode: Mode,
    /// The live predictions, for assist mode.
    predictions: watch::Receiver<Option<std::sync::Arc<predict::LivePrediction>>>,
    planning: Option<Planning>,
    auto: Option<AutoDrive>,
    goal_id: u64,
    plan: Arc<PlanStatus>,
    /// The slip EKF, fed by every measurement.
    ekf: crate::estimate::SlipEkf,
    /// The terrain classifier, fed by every measurement, and its latest verdict.
    classifier: Option<crate::classify::Classifier>,
    terrain: Option<Arc<TerrainClass>>,
    ekf_t: Option<f64>,
    /// ADRC on, and the α, β it corrects with (refreshed at 10 Hz).
    adrc_on: bool,
    adrc_snapshot: Option<crate::estimate::SlipEkf>,
    adrc_refreshed: Option<Instant>,
    pose_jumps: u64,
    pose_jump: Option<Arc<PoseJump>>,
}

impl Loop {
    /// The command in force now, and why: arbitration, then the ADRC modification when it
    /// is on (only of a moving command: a stop stays a stop).
    fn command(&self, now: Instant) -> (Twist, CmdSource) {
        let (cmd, source) = self.arbitrated(now);
        let moving = cmd.v.abs() > 1e-6 || cmd.w.abs() > 1e-6;
        let driven = matches!(
            source,
            CmdSource::Operator | CmdSource::Assist | CmdSource::Auto
        );
        match (self.correction_for(cmd), moving && driven) {
            (Some(c), true) => {
                let p = crate::estimate::AdrcParams::default();
                let theta = self.ekf.pose()[2];
                let m = crate::estimate::modify(cmd, theta, c.alpha, c.beta, &p, &self.limits);
                (m, source)
            }
            _ => (cmd, source),
        }
    }

    /// The α, β ADRC would correct `cmd` with now, if it is on.
    fn correction_for(&self, cmd: Twist) -> Option<crate::predict::Correction> {
        let est = self.adrc_snapshot.as_ref().filter(|_| self.adrc_on)?;
        let p = crate::estimate::AdrcParams::default();
        let (alpha, beta) = est.trusted_for(cmd, self.ekf.pose()[2], p.max_rel);
        Some(crate::predict::Correction { alpha, beta })
    }

    fn arbitrated(&self, now: Instant) -> (Twist, CmdSource) {
        if self.estop {
            return (Twist::ZERO, CmdSource::Estop);
        }
        if self.link(now) == LinkState::Lost {
            return (Twist::ZERO, CmdSource::LinkLost);
        }
        if self.controller.is_some() && self.lapsed.is_some() {
            return (Twist::ZERO, CmdSource::Unsupervised);
        }
        if self.mode == Mode::Auto && self.controller.is_some() {
            return (
                self.auto.as_ref().map_or(Twist::ZERO, |a| a.cmd),
                CmdSource::Auto,
            );
        }
        match (self.controller, self.last_cmd) {
            (None, _) => (Twist::ZERO, CmdSource::Idle),
            (Some(_), Some((cmd, at))) if now.duration_since(at) <= self.params.deadman => {
                match self.assisted(cmd, now) {
                    Some(blended) => (blended, CmdSource::Assist),
                    None => (cmd, CmdSource::Operator),
                }
            }
            (Some(_), _) => (Twist::ZERO, CmdSource::Deadman),
        }
    }

    /// In assist mode, with a fresh prediction of `cmd` that fails and a safe suggestion:
    /// `cmd + a · (suggestion − cmd)`, where `a` grows from 0 for a failure at the horizon
    /// (alert level 0.2) to 1 for one 1.75 s away or closer (level 0.6): the operator keeps
    /// control of everything that is not heading for a failure.
    fn assisted(&self, cmd: Twist, now: Instant) -> Option<Twist> {
        if self.mode != Mode::Assist {
            return None;
        }
        let latest = self.predictions.borrow();
        let p = latest.as_ref()?;
        let fresh = now.duration_since(self.started).as_secs_f64() - p.t < 0.5;
        let same =
            (p.prediction.cmd.v - cmd.v).abs() < 1e-9 && (p.prediction.cmd.w - cmd.w).abs() < 1e-9;
        let s = p.suggestion.as_ref()?;
        if !(fresh && same && p.alert.level > 0.0) {
            return None;
        }
        let a = ((p.alert.level - 0.2) / 0.4).clamp(0.0, 1.0);
        self.limits.clamp(Twist::new(
            cmd.v + a * (s.cmd.v - cmd.v),
            cmd.w + a * (s.cmd.w - cmd.w),
        ))
    }

    /// What the predictor judges, if a command is in force: the operator's command as the
    /// limits pass it (before assist blends it), or auto mode's. Before the ADRC
    /// correction: the predictor's physics has the slip that ADRC corrects.
    fn operator_cmd(&self, now: Instant) -> Option<Twist> {
        if self.mode == Mode::Auto {
            return (self.controller.is_some() && !self.estop)
                .then(|| self.auto.as_ref().map_or(Twist::ZERO, |a| a.cmd));
        }
        match (self.controller, self.last_cmd, self.estop) {
            (Some(_), Some((cmd, at)), false) if now.duration_since(at) <= self.params.deadman => {
                Some(cmd)
            }
            _ => None,
        }
    }

    fn link(&self, now: Instant) -> LinkState {
        let gone = {
            let h = self.health.borrow();
            !h.connected && h.connections > 0
        };
        if gone {
            // The bridge saw the robot go: no need to wait for the telemetry to age.
            return LinkState::Lost;
        }
        match self.latest {
            None if now.duration_since(self.started) > self.params.lost_after => LinkState::Lost,
            None => LinkState::Connecting,
            Some((_, at)) => {
                let age = now.duration_since(at);
                if age > self.params.lost_after {
                    LinkState::Lost
                } else if age > self.params.stale_after {
                    LinkState::Stale
                } else {
                    LinkState::Ok
                }
            }
        }
    }

    fn handle(&mut self, req: Request, now: Instant) -> Result<(), ControlError> {
        match req {
            Request::TakeControl { client, authorized } => {
                if !authorized {
                    return Err(ControlError::Unauthorized);
                }
                match self.controller {
                    Some(holder) if holder != client => Err(ControlError::ControlHeld { holder }),
                    _ => {
                        if self.controller != Some(client) {
                            tracing::info!(client, "took control");
                        }
                        self.controller = Some(client);
                        self.lapsed = None;
                        self.control_note = None;
                        self.last_cmd = None;
                        Ok(())
                    }
                }
            }
            Request::Release { client } => {
                if self.controller == Some(client) {
                    tracing::info!(client, "released control");
                    self.controller = None;
                    self.lapsed = None;
                    self.mode = Mode::Manual;
                    self.end_auto("cancelled", "control released".into());
                    self.last_cmd = None;
                    Ok(())
                } else {
                    Err(ControlError::NotInControl)
                }
            }
            Request::Gone { client } => {
                if self.controller == Some(client) {
                    tracing::info!(client, "controller disconnected: stopping the robot");
                    self.controller = None;
                    self.control_note = Some(
                        if self.lapsed.is_some() {
                            format!(
                                "control released: client {client}'s dashboard stopped answering"
                            )
                        } else {
                            format!("control released: client {client} disconnected")
                        }
                        .into(),
                    );
                    self.lapsed = None;
                    self.mode = Mode::Manual;
                    self.end_auto("cancelled", "the controlling client disconnected".into());
                    self.last_cmd = None;
                }
                Ok(())
            }
            Request::Cmd { client, twist, seq } => {
                if self.controller != Some(client) {
                    return Err(match self.controller {
                        Some(holder) => ControlError::ControlHeld { holder },
                        None => ControlError::NotInControl,
                    });
                }
                if self.mode == Mode::Auto
                    && (twist.v.abs() >= TAKEOVER || twist.w.abs() >= TAKEOVER)
                {
                    tracing::info!(client, "operator took over from auto mode");
                    self.mode = Mode::Manual;
                    self.end_auto("cancelled", "the operator took over".into());
                }
                self.requested = twist;
                self.cmd_seq = seq;
                // Non-finite commands never get here (the API refuses them), but the limits
                // are the last word: clamp, and stop on anything non-finite.
                let cmd = self.limits.clamp(twist).unwrap_or(Twist::ZERO);
                self.last_cmd = Some((cmd, now));
                Ok(())
            }
            Request::Mode { client, mode } => {
                if self.controller != Some(client) {
                    return Err(ControlError::NotInControl);
                }
                if mode == Mode::Auto && self.planning.is_none() {
                    return Err(ControlError::Unsupported(
                        "mode auto: this server runs without a planner".into(),
                    ));
                }
                tracing::info!(client, ?mode, "mode");
                if self.mode == Mode::Auto && mode != Mode::Auto {
                    self.end_auto("cancelled", format!("mode {mode:?}").to_lowercase());
                }
                self.mode = mode;
                Ok(())
            }
            Request::Goal { client, goal } => {
                if self.controller != Some(client) {
                    return Err(ControlError::NotInControl);
                }
                let Some(planning) = &self.planning else {
                    return Err(ControlError::Unsupported(
                        "goal: this server runs without a planner".into(),
                    ));
                };
                let Some((sample, _)) = &self.latest else {
                    return Err(ControlError::Unavailable(
                        "goal: no robot position yet; wait for telemetry".into(),
                    ));
                };
                let from = [sample.pose.x, sample.pose.y];
                self.goal_id += 1;
                let id = self.goal_id;
                if let Err(e) = planning
                    .planner
                    .send(plan::PlanRequest::Goal { id, goal, from })
                {
                    return Err(ControlError::Unavailable(format!("goal: {e}")));
                }
                tracing::info!(client, ?goal, "goal");
                self.mode = Mode::Auto;
                self.auto = Some(AutoDrive {
                    id,
                    goal,
                    follower: None,
                    cmd: Twist::ZERO,
                    last_t: None,
                });
                self.set_plan(PlanStatus {
                    status: "planning",
                    goal: Some(goal),
                    message: format!("planning to ({:.2}, {:.2})", goal[0], goal[1]),
                    ..PlanStatus::default()
                });
                Ok(())
            }
            Request::Adrc { client, enabled } => {
                if self.controller != Some(client) {
                    return Err(ControlError::NotInControl);
                }
                tracing::info!(client, enabled, "ADRC");
                self.adrc_on = enabled;
                Ok(())
            }
            Request::CancelGoal { client } => {
                if self.controller != Some(client) {
                    return Err(ControlError::NotInControl);
                }
                if self.auto.is_some() {
                    self.end_auto("cancelled", "cancelled by the operator".into());
                }
                if self.mode == Mode::Auto {
                    self.mode = Mode::Manual;
                }
                Ok(())
            }
            Request::Lapsed { client } => {
                if self.controller == Some(client) && self.lapsed.is_none() {
                    tracing::warn!(
                        client,
                        "the controller's session stopped answering: robot stopped"
                    );
                    self.lapsed = Some(now);
                }
                Ok(())
            }
            Request::Alive { client } => {
                if self.controller == Some(client) && self.lapsed.take().is_some() {
                    tracing::info!(client, "the controller's session answers again");
                    // What it held before the lapse is old: it must command anew.
                    self.last_cmd = None;
                }
                Ok(())
            }
            Request::Estop { client } => {
                tracing::warn!(client, "e-stop");
                self.estop = true;
                Ok(())
            }
            Request::EstopReset { client, authorized } => {
                if self.controller.is_some() && self.controller != Some(client) {
                    return Err(ControlError::NotInControl);
                }
                if self.controller.is_none() && !authorized {
                    tracing::warn!(client, "e-stop reset without the token refused");
                    return Err(ControlError::Unauthorized);
                }
                tracing::info!(client, "e-stop reset");
                self.estop = false;
                self.last_cmd = None;
                Ok(())
            }
        }
    }

    fn set_plan(&mut self, mut status: PlanStatus) {
        status.seq = self.plan.seq + 1;
        self.plan = Arc::new(status);
    }

    /// Ends the current auto drive (if any) with `status`; the robot stops.
    fn end_auto(&mut self, status: &'static str, message: String) {
        let Some(auto) = self.auto.take() else {
            return;
        };
        if let Some(p) = &self.planning {
            let _ = p.planner.send(plan::PlanRequest::Cancel);
        }
        let mut s = (*self.plan).clone();
        s.status = status;
        s.goal = Some(auto.goal);
        s.message = message;
        self.set_plan(s);
    }

    /// A plan came back from the planner thread.
    fn on_plan(&mut self, reply: plan::PlanReply) {
        let Some(auto) = self.auto.as_mut().filter(|a| a.id == reply.id) else {
            return; // for a goal that was cancelled or replaced
        };
        let Some(planning) = &self.planning else {
            return;
        };
        match reply.result {
            Ok(p) if p.found => {
                auto.follower = Some(Follower::new(
                    p.waypoints.clone(),
                    planning.controller,
                    planning.stuck,
                ));
                // Totals over this goal's first plan and its replans.
                let (replans, edges, ms) = if self.plan.status == "driving" {
                    (
                        self.plan.replans + 1,
                        self.plan.edges_simulated + p.edges_simulated,
                        self.plan.compute_ms + p.compute_ms,
                    )
                } else {
                    (0, p.edges_simulated, p.compute_ms)
                };
                let message = format!(
                    "driving: {} waypoints, {:.1} m to go · planning {ms:.0} ms, {edges} edges simulated, {replans} replans",
                    p.waypoints.len(),
                    p.length,
                );
                self.set_plan(PlanStatus {
                    status: "driving",
                    goal: Some(reply.goal),
                    waypoints: p.waypoints,
                    next: 0,
                    length: p.length,
                    edges_simulated: edges,
                    compute_ms: ms,
                    replans,
                    message,
                    seq: 0,
                });
            }
            Ok(p) => {
                let why = p.reason.unwrap_or_else(|| "no path".into());
                self.end_auto("no_path", why);
            }
            Err(e) => self.end_auto("failed", e),
        }
    }

    /// A new measurement for the slip EKF (predict on the encoders, correct on the pose);
    /// ADRC takes a fresh α, β every 100 ms (the seed's 10 Hz).
    fn estimate(&mut self, s: &RobotSample, now: Instant) {
        let dt = self.ekf_t.map_or(0.0, |t| s.t - t);
        self.ekf_t = Some(s.t);
        self.ekf.predict(s.twist.v, s.twist.w, dt);
        self.ekf.correct([s.pose.x, s.pose.y, s.pose.yaw]);
        let due = self
            .adrc_refreshed
            .is_none_or(|at| now.duration_since(at) >= std::time::Duration::from_millis(100));
        if due {
            self.adrc_refreshed = Some(now);
            self.adrc_snapshot = Some(self.ekf.clone());
        }
        if let Some(c) = self.classifier.as_mut() {
            let m = c.model().clone();
            let out = c.push(&crate::classify::data::Sample {
                t: s.t,
                x: s.pose.x,
                y: s.pose.y,
                theta: s.pose.yaw,
                v: s.twist.v,
                omega: s.twist.w,
            });
            self.terrain = Some(Arc::new(TerrainClass {
                label: out.label.clone(),
                scores: m
                    .classes
                    .iter()
                    .cloned()
                    .zip(out.scores.iter().copied())
                    .collect(),
                window: out.window,
                filling: out.window == crate::classify::WindowState::Filling,
                have: out.have,
                need: out.need,
                distance: out.distance,
                threshold: m.familiarity.threshold,
                t: s.t,
            }));
        }
    }

    /// A new measurement: in auto mode, the follower's command for it.
    fn drive_auto(&mut self, sample: &RobotSample) {
        if self.mode != Mode::Auto
            || self.controller.is_none()
            || self.estop
            || self.lapsed.is_some()
        {
            return;
        }
        let (Some(auto), Some(planning)) = (self.auto.as_mut(), self.planning.as_ref()) else {
            return;
        };
        let Some(follower) = auto.follower.as_mut() else {
            return;
        };
        let dt = auto
            .last_t
            .map_or(0.02, |t| (sample.t - t).clamp(1e-3, 0.5));
        auto.last_t = Some(sample.t);
        let pose = PlanarPose {
            x: sample.pose.x,
            y: sample.pose.y,
            yaw: sample.pose.yaw,
        };
        let (cmd, event) = follower.update(pose, &planning.obstacles, planning.half_size_m, dt);
        auto.cmd = self.limits.clamp(cmd).unwrap_or(Twist::ZERO);
        let (id, next) = (auto.id, follower.next_index());
        match event {
            FollowEvent::Driving => {}
            FollowEvent::Waypoint(_) => {
                // As the seed's robot did: replan at every waypoint (D* Lite repairs).
                let _ = planning.planner.send(plan::PlanRequest::Replan {
                    id,
                    from: [pose.x, pose.y],
                });
                let mut s = (*self.plan).clone();
                s.next = next;
                self.set_plan(s);
            }
            FollowEvent::Arrived => {
                tracing::info!(goal = ?auto.goal, "arrived");
                auto.cmd = Twist::ZERO;
                let goal = auto.goal;
                self.end_auto(
                    "arrived",
                    format!("arrived at ({:.2}, {:.2})", goal[0], goal[1]),
                );
            }
            FollowEvent::Stuck => {
                self.end_auto(
                    "failed",
                    format!(
                        "stuck: less than {} m closer to waypoint {} in {} s",
                        planning.stuck.progress_m, next, planning.stuck.window_s
                    ),
                );
            }
        }
    }

    fn state(&mut self, now: Instant) -> RobotState {
        let (cmd, source) = self.command(now);
        self.seq += 1;
        let (sample, age_ms) = match &self.latest {
            Some((s, at)) => (*s, now.duration_since(*at).as_millis() as u64),
            None => (
                RobotSample {
                    t: 0.0,
                    pose: Pose::default(),
                    twist: Twist::ZERO,
                    track_mps: [0.0; 2],
                    cmd_seq: 0,
                },
                u64::MAX,
            ),
        };
        let judged = self.operator_cmd(now).unwrap_or(cmd);
        let health = self.health.borrow().clone();
        RobotState {
            t: now.duration_since(self.started).as_secs_f64(),
            robot_t: sample.t,
            pose: sample.pose,
            twist: sample.twist,
            cmd,
            cmd_source: source,
            cmd_requested: self.requested,
            cmd_seq: self.cmd_seq,
            robot_cmd_seq: sample.cmd_seq,
            track_mps: sample.track_mps,
            age_ms,
            link: self.link(now),
            controller: self.controller,
            estop: self.estop,
            mode: self.mode,
            cmd_operator: judged,
            plan: self.plan.clone(),
            correction: self.correction_for(judged),
            slip: SlipStatus {
                enabled: self.adrc_on,
                alpha: self.ekf.alpha(),
                beta: self.ekf.beta(),
                sigma: self.ekf.sigma(),
            },
            terrain: self.terrain.clone(),
            rtt_ms: health.rtt_ms,
            connections: health.connections,
            link_error: health.error.clone(),
            control_note: self.control_note.clone(),
            pose_jumps: self.pose_jumps,
            pose_jump: self.pose_jump.clone(),
            extras: self.extras.borrow().clone(),
            seq: self.seq,
        }
    }
}

/// Starts the control loop on the current tokio runtime. It runs until `shutdown` fires,
/// then commands a stop, closes the bridge and joins its worker.
pub fn spawn(
    link: BridgeLink,
    limits: Limits,
    params: ControlParams,
    started: Instant,
    predictions: watch::Receiver<Option<std::sync::Arc<predict::LivePrediction>>>,
    planning: Option<(Planning, mpsc::Receiver<plan::PlanReply>)>,
    mut shutdown: watch::Receiver<bool>,
) -> (ControlHandle, tokio::task::JoinHandle<()>) {
    let (req_tx, mut req_rx) =
        mpsc::channel::<(Request, oneshot::Sender<Result<(), ControlError>>)>(256);
    let tick_period = params.tick;
    let classifier = params
        .terrain_model
        .clone()
        .map(crate::classify::Classifier::new);
    let ekf = crate::estimate::SlipEkf::new(params.ekf);
    let mut lp = Loop {
        params,
        limits,
        started,
        controller: None,
        lapsed: None,
        control_note: None,
        last_cmd: None,
        requested: Twist::ZERO,
        cmd_seq: 0,
        estop: false,
        latest: None,
        health: link.health.clone(),
        extras: link.extras.clone(),
        seq: 0,
        mode: Mode::Manual,
        predictions,
        planning: None,
        auto: None,
        goal_id: 0,
        plan: Arc::new(PlanStatus {
            status: "idle",
            ..PlanStatus::default()
        }),
        ekf,
        ekf_t: None,
        classifier,
        terrain: None,
        adrc_on: false,
        adrc_snapshot: None,
        adrc_refreshed: None,
        pose_jumps: 0,
        pose_jump: None,
    };
    let mut plan_replies = None;
    if let Some((p, replies)) = planning {
        lp.planning = Some(p);
        plan_replies = Some(replies);
    }
    let (state_tx, state_rx) = watch::channel(lp.state(Instant::now()));
    let BridgeLink {
        commands,
        mut telemetry,
        worker,
        task: link_task,
        mut health,
        ..
    } = link;
    let task = tokio::spawn(async move {
        let mut tick = tokio::time::interval(tick_period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let forward = |lp: &Loop, now: Instant| {
            let (twist, _) = lp.command(now);
            commands.send_replace(RobotCommand {
                twist,
                issued: now,
                seq: lp.cmd_seq,
                active: lp.controller.is_some() || lp.estop,
            });
        };
        let mut link_open = true;
        let mut health_open = true;
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    let now = Instant::now();
                    lp.supervise(now);
                    forward(&lp, now);
                    state_tx.send_replace(lp.state(now));
                }
                Some((req, reply)) = req_rx.recv() => {
                    let now = Instant::now();
                    let r = lp.handle(req, now);
                    forward(&lp, now);
                    let _ = reply.send(r);
                    state_tx.send_replace(lp.state(now));
                }
                sample = telemetry.recv(), if link_open => {
                    let now = Instant::now();
                    match sample {
                        Some(s) => {
                            lp.check_jump(&s, now);
                            lp.latest = Some((s, now));
                            lp.estimate(&s, now);
                            lp.drive_auto(&s);
                            forward(&lp, now);
                            state_tx.send_replace(lp.state(now));
                        }
                        None => {
                            // The robot vanished: keep serving; the link goes stale, then
                            // lost, and the command in force becomes a stop.
                            tracing::error!("robot link closed");
                            link_open = false;
                        }
                    }
                }
                r = health.changed(), if health_open => {
                    if r.is_err() {
                        // A bridge whose health never changes (the embedded robot).
                        health_open = false;
                        continue;
                    }
                    let now = Instant::now();
                    forward(&lp, now);
                    state_tx.send_replace(lp.state(now));
                }
                Some(reply) = async { match plan_replies.as_mut() { Some(r) => r.recv().await, None => std::future::pending().await } } => {
                    let now = Instant::now();
                    lp.on_plan(reply);
                    state_tx.send_replace(lp.state(now));
                }
                _ = shutdown.changed() => break,
            }
        }
        commands.send_replace(RobotCommand::stop());
        // The link's task writes its last stop when it sees the sender go: wait for it
        // (bounded), or the runtime ends under it with the last command on the wire.
        drop(commands);
        if let Some(w) = worker {
            let _ = tokio::task::spawn_blocking(move || w.join()).await;
        }
        match link_task {
            None => tracing::info!("control loop stopped; robot commanded to stop"),
            Some(t) => match tokio::time::timeout(crate::bridge::SHUTDOWN_GRACE, t).await {
                Ok(Ok(crate::bridge::LinkEnd::StopWritten)) => {
                    tracing::info!("control loop stopped; the stop was written to the robot")
                }
                Ok(Ok(crate::bridge::LinkEnd::NoRobot)) => {
                    tracing::info!("control loop stopped; no robot was connected")
                }
                Ok(Ok(crate::bridge::LinkEnd::Failed(e))) => tracing::error!(
                    error = %e,
                    "control loop stopped; the last stop could not be written: the robot stops by its own watchdog"
                ),
                Ok(Err(e)) => tracing::error!(error = %e, "the robot link's task failed at shutdown"),
                Err(_) => tracing::error!(
                    grace_ms = crate::bridge::SHUTDOWN_GRACE.as_millis() as u64,
                    "the robot link did not write its last stop in time: the robot stops by its own watchdog"
                ),
            },
        }
    });
    (
        ControlHandle {
            requests: req_tx,
            state: state_rx,
        },
        task,
    )
}
