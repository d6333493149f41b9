//! The control loop: the one task that owns who is in control, the command in force, the
//! deadman and the e-stop latch, and the latest robot state.
//!
//! - [`types`]: client ids, the loop's tunables and refusals, the published [`RobotState`].
//! - [`core`]: the pure core (requests, measurements, plans, ticks in; the command and the
//!   state out), composed of [`arbiter`] (who commands: controller, deadman, e-stop, lapse,
//!   mode), [`auto`] (auto mode's drive) and [`estimation`] (slip EKF, ADRC, terrain).
//! - this file: the async shell, [`spawn`] and the [`ControlHandle`] operators talk to (a
//!   bounded channel with a oneshot reply per request). It forwards the command in force
//!   to the robot bridge at a fixed rate and publishes [`RobotState`] on a `watch` for every
//!   dashboard; a slow dashboard never slows it.
//! - [`plan`] and [`predict`]: the planner thread and the live predictor beside the loop.

pub mod arbiter;
pub mod auto;
pub mod core;
pub mod estimation;
pub mod ground;
pub mod mapping;
pub mod mission;
pub mod modes;
pub mod plan;
pub mod predict;
mod supervise;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_auto;
#[cfg(test)]
mod tests_handover;
pub mod traversability;
pub mod trust;
pub mod types;
pub mod verdict;
pub mod wire;

pub use self::core::{Core, Request};
pub use auto::Planning;
pub use supervise::{pose_jump, PoseJump, POSE_JUMP_M};
pub use types::{
    ClientId, CmdSource, ControlError, ControlParams, LinkState, Mode, PlanPhase, PlanStatus,
    RequestEnd, RequestOutcome, RobotState, SlipStatus, TerrainClass, REQUEST_TIMEOUT,
};

use crate::bridge::{BridgeLink, RobotCommand};
use crate::geom::Twist;
use crate::robot::Limits;
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::{mpsc, oneshot, watch};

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

    /// Asks the controller for control (takes it if nobody has it).
    pub async fn request_control(
        &self,
        client: ClientId,
        authorized: bool,
    ) -> Result<(), ControlError> {
        self.ask(Request::RequestControl { client, authorized })
            .await
    }

    /// The controller answers the pending request for control.
    pub async fn answer_control(&self, client: ClientId, accept: bool) -> Result<(), ControlError> {
        self.ask(Request::AnswerControl { client, accept }).await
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
        let req = if lapsed {
            Request::Lapsed { client }
        } else {
            Request::Alive { client }
        };
        // Refused only once the control loop has stopped, when nobody drives any more.
        self.ask(req).await.ok();
    }

    /// `client`'s operator gives a name (the API checks it); one another client goes by
    /// gets a suffix ("alice (2)"), which the client's `control` messages tell it.
    pub async fn set_name(&self, client: ClientId, name: Arc<str>) {
        // Refused only once the control loop has stopped: no name to show then.
        self.ask(Request::Name { client, name }).await.ok();
    }

    /// A client disconnected: if it was in control, the robot stops.
    pub async fn gone(&self, client: ClientId) {
        // Refused only once the control loop has stopped, which has stopped the robot.
        self.ask(Request::Gone { client }).await.ok();
    }

    pub fn state(&self) -> watch::Receiver<RobotState> {
        self.state.clone()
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
    let (planning, mut plan_replies) = match planning {
        Some((p, replies)) => (Some(p), Some(replies)),
        None => (None, None),
    };
    let mut core = Core::new(params, limits, started, planning);
    let BridgeLink {
        commands,
        mut telemetry,
        worker,
        task: link_task,
        health,
        extras,
        ..
    } = link;
    let mut health_changed = health.clone();
    // The core is told what the link, the robot and the predictor say before every step.
    let observe = move |core: &mut Core| {
        core.set_health(health.borrow().clone());
        core.set_extras(extras.borrow().clone());
        core.set_prediction(predictions.borrow().clone());
    };
    observe(&mut core);
    let (state_tx, state_rx) = watch::channel(core.state(Instant::now()));
    let task = tokio::spawn(async move {
        let mut tick = tokio::time::interval(tick_period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let forward = |core: &Core, now: Instant| {
            commands.send_replace(core.robot_command(now));
        };
        let mut link_open = true;
        let mut health_open = true;
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    let now = Instant::now();
                    observe(&mut core);
                    core.tick(now);
                    forward(&core, now);
                    state_tx.send_replace(core.state(now));
                }
                Some((req, reply)) = req_rx.recv() => {
                    let now = Instant::now();
                    observe(&mut core);
                    let r = core.handle(req, now);
                    forward(&core, now);
                    // The asker may have gone (a closed session): its answer goes nowhere.
                    reply.send(r).ok();
                    state_tx.send_replace(core.state(now));
                }
                sample = telemetry.recv(), if link_open => {
                    let now = Instant::now();
                    match sample {
                        Some(s) => {
                            observe(&mut core);
                            core.on_sample(s, now);
                            forward(&core, now);
                            state_tx.send_replace(core.state(now));
                        }
                        None => {
                            // The robot vanished: keep serving; the link goes stale, then
                            // lost, and the command in force becomes a stop.
                            tracing::error!("robot link closed");
                            link_open = false;
                        }
                    }
                }
                r = health_changed.changed(), if health_open => {
                    if r.is_err() {
                        // A bridge whose health never changes (the embedded robot).
                        health_open = false;
                        continue;
                    }
                    let now = Instant::now();
                    observe(&mut core);
                    forward(&core, now);
                    state_tx.send_replace(core.state(now));
                }
                Some(reply) = async { match plan_replies.as_mut() { Some(r) => r.recv().await, None => std::future::pending().await } } => {
                    let now = Instant::now();
                    observe(&mut core);
                    core.on_plan(reply, now);
                    state_tx.send_replace(core.state(now));
                }
                _ = shutdown.changed() => break,
            }
        }
        commands.send_replace(RobotCommand::stop());
        // The link's task writes its last stop when it sees the sender go: wait for it
        // (bounded), or the runtime ends under it with the last command on the wire.
        drop(commands);
        if let Some(w) = worker {
            match tokio::task::spawn_blocking(move || w.join()).await {
                Ok(Ok(())) => {}
                Ok(Err(_)) => tracing::error!("the robot link's worker thread panicked"),
                Err(e) => {
                    tracing::error!(error = %e, "could not join the robot link's worker thread")
                }
            }
        }
        match link_task {
            None => tracing::info!("control loop stopped; robot commanded to stop"),
            Some(t) => match tokio::time::timeout(crate::bridge::SHUTDOWN_GRACE, t).await {
                Ok(Ok(crate::bridge::LinkEnd::Stopped(end))) => {
                    use crate::bridge::farewell::Farewell;
                    match end {
                        Farewell::Acknowledged => tracing::info!(
                            "control loop stopped; the stop was delivered (acknowledged by the robot)"
                        ),
                        Farewell::ClosedCleanly => tracing::info!(
                            "control loop stopped; the stop was delivered (the peer closed the link cleanly)"
                        ),
                        Farewell::Unconfirmed(why) => tracing::warn!(
                            reason = %why,
                            "control loop stopped; the stop may not have arrived: the robot's own watchdog must stop it"
                        ),
                    }
                }
                Ok(Ok(crate::bridge::LinkEnd::NoRobot)) => {
                    tracing::info!("control loop stopped; no robot was connected")
                }
                Ok(Ok(crate::bridge::LinkEnd::Failed(e))) => tracing::warn!(
                    reason = %e,
                    "control loop stopped; the stop may not have arrived: the robot's own watchdog must stop it"
                ),
                Ok(Err(e)) => tracing::error!(error = %e, "the robot link's task failed at shutdown"),
                Err(_) => tracing::warn!(
                    grace_ms = crate::bridge::SHUTDOWN_GRACE.as_millis() as u64,
                    "control loop stopped; the stop may not have arrived: the link did not end in time; the robot's own watchdog must stop it"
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
