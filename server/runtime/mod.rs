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

pub mod adapt;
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

/// Everything the control loop is started with.
pub struct ControlParts {
    /// The robot bridge's link: the loop owns it, and closes it when it stops.
    pub link: BridgeLink,
    /// The robot's limits, which every command is held to.
    pub limits: Limits,
    /// The loop's tunables.
    pub params: ControlParams,
    /// Server time of the epoch.
    pub started: Instant,
    /// The live predictor's newest prediction, told to the core before every step.
    pub predictions: watch::Receiver<Option<std::sync::Arc<predict::LivePrediction>>>,
    /// Auto mode's planning and where the planner thread's replies come from; `None`
    /// without a planner.
    pub planning: Option<(Planning, mpsc::Receiver<plan::PlanReply>)>,
    /// Fires when the server shuts down.
    pub shutdown: watch::Receiver<bool>,
}

/// Starts the control loop on the current tokio runtime. It runs until `shutdown` fires,
/// then commands a stop, closes the bridge and joins its worker.
pub fn spawn(parts: ControlParts) -> (ControlHandle, tokio::task::JoinHandle<()>) {
    let ControlParts {
        link,
        limits,
        params,
        started,
        predictions,
        planning,
        shutdown,
    } = parts;
    let (req_tx, req_rx) =
        mpsc::channel::<(Request, oneshot::Sender<Result<(), ControlError>>)>(256);
    let tick_period = params.tick;
    let (planning, plan_replies) = match planning {
        Some((p, replies)) => (Some(p), Some(replies)),
        None => (None, None),
    };
    let mut core = Core::new(params, limits, started, planning);
    let BridgeLink {
        commands,
        telemetry,
        worker,
        task: link_task,
        health,
        extras,
        ..
    } = link;
    let health_changed = health.clone();
    // The core is told what the link, the robot and the predictor say before every step.
    let said = Said {
        health,
        extras,
        predictions,
    };
    said.observe(&mut core);
    let (state_tx, state_rx) = watch::channel(core.state(Instant::now()));
    let mut control = ControlLoop {
        core,
        commands,
        said,
        state_tx,
    };
    let mut inputs = Inputs {
        requests: req_rx,
        telemetry,
        health_changed,
        plan_replies,
        shutdown,
    };
    let task = tokio::spawn(async move {
        control.run(&mut inputs, tick_period).await;
        stop_link(control.commands, worker, link_task).await;
        // What the loop waited on is kept to the end: the link's last samples and late
        // requests find it open.
        drop(inputs);
    });
    (
        ControlHandle {
            requests: req_tx,
            state: state_rx,
        },
        task,
    )
}

/// What the control loop waits on.
struct Inputs {
    requests: mpsc::Receiver<(Request, oneshot::Sender<Result<(), ControlError>>)>,
    telemetry: mpsc::Receiver<crate::sim::RobotSample>,
    health_changed: watch::Receiver<crate::bridge::LinkHealth>,
    plan_replies: Option<mpsc::Receiver<plan::PlanReply>>,
    shutdown: watch::Receiver<bool>,
}

/// What the link, the robot and the predictor say, told to the core before every step.
struct Said {
    health: watch::Receiver<crate::bridge::LinkHealth>,
    extras: crate::bridge::ExtrasFeed,
    predictions: watch::Receiver<Option<std::sync::Arc<predict::LivePrediction>>>,
}

impl Said {
    /// Tells `core` the link's health, the robot's extras and the newest prediction.
    fn observe(&self, core: &mut Core) {
        core.set_health(self.health.borrow().clone(), Instant::now());
        core.set_extras(self.extras.borrow().clone());
        core.set_prediction(self.predictions.borrow().clone());
    }
}

/// The control loop's core, what it reads before every step, and where its commands and
/// state go after.
struct ControlLoop {
    core: Core,
    commands: watch::Sender<RobotCommand>,
    said: Said,
    state_tx: watch::Sender<RobotState>,
}

impl ControlLoop {
    /// Runs the loop until `shutdown`: a step per tick, request, sample, change of the
    /// link's health, and plan.
    async fn run(&mut self, inputs: &mut Inputs, tick_period: std::time::Duration) {
        let mut tick = tokio::time::interval(tick_period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut link_open = true;
        let mut health_open = true;
        let plan_replies = &mut inputs.plan_replies;
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    let now = Instant::now();
                    self.observe();
                    self.core.tick(now);
                    self.forward(now);
                    self.publish(now);
                }
                Some((req, reply)) = inputs.requests.recv() => {
                    let now = Instant::now();
                    self.observe();
                    let r = self.core.handle(req, now);
                    self.forward(now);
                    // The asker may have gone (a closed session): its answer goes nowhere.
                    reply.send(r).ok();
                    self.publish(now);
                }
                sample = inputs.telemetry.recv(), if link_open => {
                    let now = Instant::now();
                    match sample {
                        Some(s) => {
                            self.observe();
                            self.core.on_sample(s, now);
                            self.forward(now);
                            self.publish(now);
                        }
                        None => {
                            // The robot vanished: keep serving; the link goes stale, then
                            // lost, and the command in force becomes a stop.
                            tracing::error!("robot link closed");
                            link_open = false;
                        }
                    }
                }
                r = inputs.health_changed.changed(), if health_open => {
                    if r.is_err() {
                        // A bridge whose health never changes (the embedded robot).
                        health_open = false;
                        continue;
                    }
                    let now = Instant::now();
                    self.observe();
                    self.forward(now);
                    self.publish(now);
                }
                Some(reply) = async { match plan_replies.as_mut() { Some(r) => r.recv().await, None => std::future::pending().await } } => {
                    let now = Instant::now();
                    self.observe();
                    self.core.on_plan(reply, now);
                    self.publish(now);
                }
                _ = inputs.shutdown.changed() => break,
            }
        }
    }

    /// Tells the core what the link, the robot and the predictor say.
    fn observe(&mut self) {
        self.said.observe(&mut self.core);
    }

    /// Hands the core's command for `now` to the link.
    fn forward(&self, now: Instant) {
        self.commands.send_replace(self.core.robot_command(now));
    }

    /// Publishes the core's state as of `now`.
    fn publish(&mut self, now: Instant) {
        self.state_tx.send_replace(self.core.state(now));
    }
}

/// After the loop: a stop to the link, then the link's worker joined and its task awaited
/// (bounded), and how the last stop went said.
async fn stop_link(
    commands: watch::Sender<RobotCommand>,
    worker: Option<std::thread::JoinHandle<()>>,
    link_task: Option<tokio::task::JoinHandle<crate::bridge::LinkEnd>>,
) {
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
            Ok(Ok(end)) => said_link_end(end),
            Ok(Err(e)) => tracing::error!(error = %e, "the robot link's task failed at shutdown"),
            Err(_) => tracing::warn!(
                grace_ms = crate::bridge::SHUTDOWN_GRACE.as_millis() as u64,
                "control loop stopped; the stop may not have arrived: the link did not end in time; the robot's own watchdog must stop it"
            ),
        },
    }
}

/// Says how the link's task ended at shutdown: whether the last stop arrived.
fn said_link_end(end: crate::bridge::LinkEnd) {
    use crate::bridge::farewell::Farewell;
    match end {
        crate::bridge::LinkEnd::Stopped(Farewell::Acknowledged) => tracing::info!(
            "control loop stopped; the stop was delivered (acknowledged by the robot)"
        ),
        crate::bridge::LinkEnd::Stopped(Farewell::ClosedCleanly) => tracing::info!(
            "control loop stopped; the stop was delivered (the peer closed the link cleanly)"
        ),
        crate::bridge::LinkEnd::Stopped(Farewell::Unconfirmed(why)) => tracing::warn!(
            reason = %why,
            "control loop stopped; the stop may not have arrived: the robot's own watchdog must stop it"
        ),
        crate::bridge::LinkEnd::NoRobot => {
            tracing::info!("control loop stopped; no robot was connected")
        }
        crate::bridge::LinkEnd::Failed(e) => tracing::warn!(
            reason = %e,
            "control loop stopped; the stop may not have arrived: the robot's own watchdog must stop it"
        ),
    }
}
