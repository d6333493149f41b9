//! The control loop: the one task that owns who is in control, the command in force, the
//! deadman and the e-stop latch, and the latest robot state.
//!
//! Operators talk to it through a [`ControlHandle`] (a bounded channel with a oneshot reply
//! per request). It forwards the command in force to the robot bridge at a fixed rate and
//! publishes [`RobotState`] on a `watch` for every dashboard; a slow dashboard never slows it.

pub mod predict;

use crate::bridge::{BridgeLink, RobotCommand};
use crate::geom::{Pose, Twist};
use crate::robot::Limits;
use crate::sim::RobotSample;
use serde::Serialize;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot, watch};

/// A connected client (a websocket session, later the gamepad).
pub type ClientId = u64;

/// Tunables of the control loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlParams {
    /// No fresh command from the controller for this long stops the robot. Default 300 ms.
    pub deadman: Duration,
    /// Period of the loop that forwards commands and checks the deadman. Default 20 ms.
    pub tick: Duration,
    /// Telemetry older than this marks the robot link stale. Default 250 ms.
    pub stale_after: Duration,
    /// Telemetry older than this marks the robot link lost. Default 1 s.
    pub lost_after: Duration,
}

impl Default for ControlParams {
    fn default() -> Self {
        Self {
            deadman: Duration::from_millis(300),
            tick: Duration::from_millis(20),
            stale_after: Duration::from_millis(250),
            lost_after: Duration::from_secs(1),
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
}

impl ControlError {
    pub fn code(&self) -> &'static str {
        match self {
            ControlError::ControlHeld { .. } => "control_held",
            ControlError::NotInControl => "not_in_control",
            ControlError::Unauthorized => "unauthorized",
            ControlError::Stopped => "unavailable",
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
    /// The e-stop latch is set.
    Estop,
    /// The robot link is lost.
    LinkLost,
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
    /// Increases with every publication.
    pub seq: u64,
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

    pub async fn estop_reset(&self, client: ClientId) -> Result<(), ControlError> {
        self.ask(Request::EstopReset { client }).await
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
    last_cmd: Option<(Twist, Instant)>,
    requested: Twist,
    cmd_seq: u64,
    estop: bool,
    latest: Option<(RobotSample, Instant)>,
    seq: u64,
    mode: Mode,
    /// The live predictions, for assist mode.
    predictions: watch::Receiver<Option<std::sync::Arc<predict::LivePrediction>>>,
}

impl Loop {
    /// The command in force now, and why.
    fn command(&self, now: Instant) -> (Twist, CmdSource) {
        if self.estop {
            return (Twist::ZERO, CmdSource::Estop);
        }
        if self.link(now) == LinkState::Lost {
            return (Twist::ZERO, CmdSource::LinkLost);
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

    /// The operator's command as the limits pass it (what the predictor judges), if it is in
    /// force.
    fn operator_cmd(&self, now: Instant) -> Option<Twist> {
        match (self.controller, self.last_cmd, self.estop) {
            (Some(_), Some((cmd, at)), false) if now.duration_since(at) <= self.params.deadman => {
                Some(cmd)
            }
            _ => None,
        }
    }

    fn link(&self, now: Instant) -> LinkState {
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
                        self.last_cmd = None;
                        Ok(())
                    }
                }
            }
            Request::Release { client } => {
                if self.controller == Some(client) {
                    tracing::info!(client, "released control");
                    self.controller = None;
                    self.mode = Mode::Manual;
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
                    self.mode = Mode::Manual;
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
                tracing::info!(client, ?mode, "mode");
                self.mode = mode;
                Ok(())
            }
            Request::Estop { client } => {
                tracing::warn!(client, "e-stop");
                self.estop = true;
                Ok(())
            }
            Request::EstopReset { client } => {
                if self.controller.is_some() && self.controller != Some(client) {
                    return Err(ControlError::NotInControl);
                }
                tracing::info!(client, "e-stop reset");
                self.estop = false;
                self.last_cmd = None;
                Ok(())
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
            cmd_operator: self.operator_cmd(now).unwrap_or(cmd),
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
    mut shutdown: watch::Receiver<bool>,
) -> (ControlHandle, tokio::task::JoinHandle<()>) {
    let (req_tx, mut req_rx) =
        mpsc::channel::<(Request, oneshot::Sender<Result<(), ControlError>>)>(256);
    let mut lp = Loop {
        params,
        limits,
        started,
        controller: None,
        last_cmd: None,
        requested: Twist::ZERO,
        cmd_seq: 0,
        estop: false,
        latest: None,
        seq: 0,
        mode: Mode::Manual,
        predictions,
    };
    let (state_tx, state_rx) = watch::channel(lp.state(Instant::now()));
    let BridgeLink {
        commands,
        mut telemetry,
        worker,
    } = link;
    let task = tokio::spawn(async move {
        let mut tick = tokio::time::interval(params.tick);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let forward = |lp: &Loop, now: Instant| {
            let (twist, _) = lp.command(now);
            commands.send_replace(RobotCommand {
                twist,
                issued: now,
                seq: lp.cmd_seq,
            });
        };
        let mut link_open = true;
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    let now = Instant::now();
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
                            lp.latest = Some((s, now));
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
                _ = shutdown.changed() => break,
            }
        }
        commands.send_replace(RobotCommand::stop());
        drop(commands);
        if let Some(w) = worker {
            let _ = tokio::task::spawn_blocking(move || w.join()).await;
        }
        tracing::info!("control loop stopped; robot commanded to stop");
    });
    (
        ControlHandle {
            requests: req_tx,
            state: state_rx,
        },
        task,
    )
}
