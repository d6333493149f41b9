//! The control loop's core: requests, measurements, plans and ticks in, the command in
//! force and the published [`RobotState`] out. It composes the [`Arbiter`] (who commands),
//! [`Auto`] (auto mode) and [`Estimation`] (slip, terrain), and is told the time and the
//! link's health: no tokio, no clock of its own, so every safety rule is unit-tested with
//! synthetic instants (`runtime::tests`). [`super::spawn`] is the async shell around it.

use super::arbiter::Arbiter;
use super::auto::{Auto, Planning};
use super::estimation::Estimation;
use super::modes::{self, ModeCause, ModeChange};
use super::predict::LivePrediction;
use super::types::{
    ClientId, CmdSource, ControlError, ControlParams, LinkState, Mode, PlanPhase, PoseJump,
    RobotState,
};
use crate::bridge::{LinkHealth, RobotCommand, RobotExtras};
use crate::geom::Twist;
use crate::predict::Verdict;
use crate::robot::Limits;
use crate::sim::RobotSample;
use std::cell::Cell;
use std::sync::Arc;
use std::time::Instant;

/// A verdict on one command covers another this close to it (m/s, rad/s): a joystick's
/// command wanders a little between two predictions.
const COVER: Twist = Twist { v: 0.05, w: 0.15 };

fn covers(judged: Twist, cmd: Twist) -> bool {
    (judged.v - cmd.v).abs() <= COVER.v && (judged.w - cmd.w).abs() <= COVER.w
}

/// `held`, but in each axis no further than `cmd` goes in the same direction (and nothing
/// where they disagree): holding never does more than the operator asks.
fn no_more_than(held: Twist, cmd: Twist) -> Twist {
    let axis = |h: f64, c: f64| {
        if h * c > 0.0 {
            h.signum() * h.abs().min(c.abs())
        } else {
            0.0
        }
    };
    Twist::new(axis(held.v, cmd.v), axis(held.w, cmd.w))
}

/// What a request's change of mode (if it makes one) is called, and who made it.
fn cause_of(req: &Request) -> (ModeCause, Option<ClientId>) {
    match *req {
        Request::Cmd { client, .. } => (ModeCause::Takeover, Some(client)),
        Request::Mode { client, .. } => (ModeCause::Chosen, Some(client)),
        Request::Goal { client, .. } => (ModeCause::Goal, Some(client)),
        Request::CancelGoal { client } => (ModeCause::Cancelled, Some(client)),
        Request::Estop { client } => (ModeCause::Estop, Some(client)),
        Request::Release { client } | Request::AnswerControl { client, .. } => {
            (ModeCause::ControlLeft, Some(client))
        }
        _ => (ModeCause::ControlLeft, None),
    }
}

/// What a client asks the control loop.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    TakeControl {
        client: ClientId,
        /// The client has the token (or the loopback rule exempts it).
        authorized: bool,
    },
    Release {
        client: ClientId,
    },
    /// A watcher asks the controller for control.
    RequestControl {
        client: ClientId,
        authorized: bool,
    },
    /// The controller hands control to the one who asked, or refuses.
    AnswerControl {
        client: ClientId,
        accept: bool,
    },
    Cmd {
        client: ClientId,
        twist: Twist,
        seq: u64,
    },
    Mode {
        client: ClientId,
        mode: Mode,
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
    CancelGoal {
        client: ClientId,
    },
    Adrc {
        client: ClientId,
        enabled: bool,
    },
    /// The client disconnected.
    Gone {
        client: ClientId,
    },
    /// The name the client's operator gives (checked by the API).
    Name {
        client: ClientId,
        name: Arc<str>,
    },
}

pub struct Core {
    params: ControlParams,
    limits: Limits,
    started: Instant,
    pub(super) arbiter: Arbiter,
    pub(super) auto: Auto,
    pub(super) estimation: Estimation,
    /// The latest measurement and when it came.
    pub(super) latest: Option<(RobotSample, Instant)>,
    health: LinkHealth,
    extras: Arc<RobotExtras>,
    /// The live prediction, for assist mode.
    prediction: Option<Arc<LivePrediction>>,
    /// The command assist last decided on a verdict, and when (what it holds while the
    /// predictor judges a new command). A cell: deciding the command is a read of the
    /// core everywhere else.
    assist_last: Cell<Option<(Twist, Instant)>>,
    seq: u64,
    pub(super) pose_jumps: u64,
    pub(super) pose_jump: Option<Arc<PoseJump>>,
    /// The latest change of mode, in words (modes.rs).
    mode_change: Option<Arc<ModeChange>>,
}

impl Core {
    /// A core whose clock started at `started`; with `planning`, auto mode can run.
    pub fn new(
        params: ControlParams,
        limits: Limits,
        started: Instant,
        planning: Option<Planning>,
    ) -> Self {
        Self {
            arbiter: Arbiter::new(params.clone(), limits),
            auto: Auto::new(planning),
            estimation: Estimation::new(params.clone()),
            params,
            limits,
            started,
            latest: None,
            health: LinkHealth::default(),
            extras: Arc::default(),
            prediction: None,
            assist_last: Cell::new(None),
            seq: 0,
            pose_jumps: 0,
            pose_jump: None,
            mode_change: None,
        }
    }

    pub(super) fn limits(&self) -> &Limits {
        &self.limits
    }
    pub(super) fn started(&self) -> Instant {
        self.started
    }

    /// What the robot link reports of itself.
    pub fn set_health(&mut self, health: LinkHealth, now: Instant) {
        let (was, is) = (self.health.robot_estop, health.robot_estop);
        self.health = health;
        if was != is {
            // The robot's own e-stop: auto mode ends (it does not drive on after), and once
            // it clears the operator's controls are held off until they rest.
            let (before, driving) = (self.arbiter.mode(), self.auto.active());
            self.arbiter.robot_estop(is);
            let why = self.end_auto_if_asked();
            self.note_mode(
                before,
                driving,
                (ModeCause::RobotEstop, None),
                false,
                why,
                now,
            );
        }
    }
    /// The robot's battery and IMU, as its link reports them.
    pub fn set_extras(&mut self, extras: Arc<RobotExtras>) {
        self.extras = extras;
    }
    /// The latest live prediction (assist mode blends with it while it is fresh).
    pub fn set_prediction(&mut self, p: Option<Arc<LivePrediction>>) {
        self.prediction = p;
    }

    /// A request from a client.
    pub fn handle(&mut self, req: Request, now: Instant) -> Result<(), ControlError> {
        let (before, driving) = (self.arbiter.mode(), self.auto.active());
        let cause = cause_of(&req);
        let goal = matches!(req, Request::Goal { .. });
        let a = &mut self.arbiter;
        let r = match req {
            Request::TakeControl { client, authorized } => a.take_control(client, authorized),
            Request::Release { client } => a.release(client),
            Request::RequestControl { client, authorized } => {
                a.request_control(client, authorized, now)
            }
            Request::AnswerControl { client, accept } => a.answer(client, accept),
            Request::Gone { client } => {
                a.gone(client);
                Ok(())
            }
            Request::Name { client, name } => {
                a.name(client, name);
                Ok(())
            }
            Request::Cmd { client, twist, seq } => a.cmd(client, twist, seq, now),
            Request::Mode { client, mode } => {
                if mode == Mode::Auto && !self.auto.available() && a.require(client).is_ok() {
                    Err(ControlError::Unsupported(
                        "mode auto: this server runs without a planner".into(),
                    ))
                } else {
                    a.set_mode(client, mode)
                }
            }
            Request::Goal { client, goal } => self.goal(client, goal),
            Request::Adrc { client, enabled } => a.require(client).map(|()| {
                tracing::info!(client = %client, enabled, "ADRC");
                self.estimation.set_adrc(enabled);
            }),
            Request::CancelGoal { client } => a.require(client).map(|()| {
                if self.auto.active() {
                    self.auto
                        .end(PlanPhase::Cancelled, "cancelled by the operator".into());
                }
                a.leave_auto();
            }),
            Request::Lapsed { client } => {
                a.lapse(client, now);
                Ok(())
            }
            Request::Alive { client } => {
                a.alive(client);
                Ok(())
            }
            Request::Estop { client } => {
                a.estop_set(client);
                Ok(())
            }
            Request::EstopReset { client, authorized } => a.estop_reset(client, authorized),
        };
        let why = self.end_auto_if_asked();
        self.note_mode(before, driving, cause, goal && r.is_ok(), why, now);
        r
    }

    fn goal(&mut self, client: ClientId, goal: [f64; 2]) -> Result<(), ControlError> {
        self.arbiter.require(client)?;
        if !self.auto.available() {
            return Err(ControlError::Unsupported(
                "goal: this server runs without a planner".into(),
            ));
        }
        let Some((sample, _)) = &self.latest else {
            return Err(ControlError::Unavailable(
                "goal: no robot position yet; wait for telemetry".into(),
            ));
        };
        self.auto.start(goal, [sample.pose.x, sample.pose.y])?;
        tracing::info!(client = %client, ?goal, "goal");
        // A goal while in another mode switches to auto; the arbiter cancels nothing (and
        // refuses only a client not in control, checked above).
        self.arbiter.set_mode(client, Mode::Auto)?;
        Ok(())
    }

    /// The arbiter left auto mode (or lost its controller): the drive ends, cancelled.
    fn end_auto_if_asked(&mut self) -> Option<String> {
        let why = self.arbiter.take_auto_end()?;
        self.auto.end(PlanPhase::Cancelled, why.clone());
        Some(why)
    }

    /// After a request, a measurement, a plan or a tick: a drive that ended by itself
    /// (arrived, failed, no path) leaves auto mode for the mode before it, and a change of
    /// mode is kept in words (modes.rs) for every dashboard to announce. `new_goal`: a goal
    /// was accepted (said even in auto mode already).
    fn note_mode(
        &mut self,
        before: Mode,
        driving: bool,
        (mut cause, by): (ModeCause, Option<ClientId>),
        new_goal: bool,
        why: Option<String>,
        now: Instant,
    ) {
        if driving && !self.auto.active() {
            if let Some(ended) = modes::ended_by_itself(self.auto.status().status) {
                self.arbiter.leave_auto();
                cause = ended;
            }
        }
        let after = self.arbiter.mode();
        if after == before && !new_goal {
            return;
        }
        let by = by.filter(|_| {
            !matches!(
                cause,
                ModeCause::Arrived | ModeCause::Failed | ModeCause::NoPath
            )
        });
        let name = by.and_then(|c| self.arbiter.name_of(c));
        let actor = by.map(|c| {
            name.as_ref()
                .map_or_else(|| c.to_string(), |n| n.to_string())
        });
        let plan = self.auto.status();
        let text = modes::describe(
            before,
            after,
            cause,
            actor.as_deref(),
            &plan,
            why.as_deref(),
        );
        tracing::info!(from = ?before, to = ?after, ?cause, "{text}");
        self.mode_change = Some(Arc::new(ModeChange {
            seq: self.mode_change.as_ref().map_or(0, |m| m.seq) + 1,
            t: now.duration_since(self.started).as_secs_f64(),
            from: before,
            to: after,
            cause,
            by,
            by_name: name,
            text,
            actor,
        }));
    }

    /// A new measurement from the robot.
    pub fn on_sample(&mut self, s: RobotSample, now: Instant) {
        let (before, driving) = (self.arbiter.mode(), self.auto.active());
        self.check_jump(&s, now);
        self.latest = Some((s, now));
        self.estimation.push(&s, now);
        if self.arbiter.auto_may_drive() {
            self.auto.step(&s, &self.limits);
        }
        self.note_mode(before, driving, (ModeCause::Failed, None), false, None, now);
    }

    /// A plan came back from the planner thread (at `now`).
    pub fn on_plan(&mut self, reply: super::plan::PlanReply, now: Instant) {
        let (before, driving) = (self.arbiter.mode(), self.auto.active());
        self.auto.on_plan(reply);
        self.note_mode(before, driving, (ModeCause::Failed, None), false, None, now);
    }

    /// The loop's periodic look: a lapsed controller is released in time, and a request
    /// for control left unanswered is refused.
    pub fn tick(&mut self, now: Instant) {
        let (before, driving) = (self.arbiter.mode(), self.auto.active());
        self.arbiter.supervise(now);
        self.arbiter.expire_request(now);
        let why = self.end_auto_if_asked();
        self.note_mode(
            before,
            driving,
            (ModeCause::ControlLeft, None),
            false,
            why,
            now,
        );
    }

    /// What goes to the robot now.
    pub fn robot_command(&self, now: Instant) -> RobotCommand {
        RobotCommand {
            twist: self.command(now).0,
            issued: now,
            seq: self.arbiter.requested().1,
            active: self.arbiter.controller().is_some() || self.arbiter.estop(),
            estop: self.arbiter.estop(),
        }
    }

    /// The command in force now, and why: arbitration, then the ADRC modification when it
    /// is on (only of a moving command: a stop stays a stop).
    pub fn command(&self, now: Instant) -> (Twist, CmdSource) {
        let (cmd, source) = self.arbiter.arbitrate(
            now,
            self.link(now) == LinkState::Lost,
            self.auto.cmd(),
            |cmd| self.assisted(cmd, now),
        );
        (self.estimation.modify(cmd, source, &self.limits), source)
    }

    /// Assist mode's command (`None`: `cmd` passes as it is):
    /// - a fresh verdict on (nearly) `cmd` that it is safe: `cmd` passes;
    /// - one that it fails: the predictor's [`assist`](LivePrediction::assist) command, one
    ///   the robot can obey for a second and still stop safely (`cmd` itself while that
    ///   holds), or a stop;
    /// - no current verdict (`cmd` just changed, the predictor is late, or it ran out of
    ///   time): the last command assist decided on a verdict, never beyond what `cmd` asks,
    ///   for up to `assist_hold`; then a stop. An unjudged command never reaches the robot.
    fn assisted(&self, cmd: Twist, now: Instant) -> Option<(Twist, CmdSource)> {
        let elapsed = now.duration_since(self.started).as_secs_f64();
        let fresh = self.params.assist_fresh.as_secs_f64();
        let verdict = self.prediction.as_ref().filter(|p| {
            elapsed - p.t < fresh
                && covers(p.prediction.cmd, cmd)
                && (p.prediction.verdict != Verdict::Unknown || p.blocks())
        });
        let Some(p) = verdict else {
            if cmd == Twist::ZERO {
                return None;
            }
            let held = self
                .assist_last
                .get()
                .filter(|(_, at)| now.duration_since(*at) <= self.params.assist_hold)
                .map_or(Twist::ZERO, |(out, _)| no_more_than(out, cmd));
            return Some((held, CmdSource::AssistWait));
        };
        let out = if p.blocks() {
            p.assist
                .and_then(|a| self.limits.clamp(a))
                .unwrap_or(Twist::ZERO)
        } else {
            cmd
        };
        self.assist_last.set(Some((out, now)));
        (out != cmd).then_some((out, CmdSource::Assist))
    }

    /// The link as the dashboard shows it: lost as soon as the bridge saw the robot go, or
    /// when the telemetry aged past `lost_after`; stale past `stale_after`.
    pub fn link(&self, now: Instant) -> LinkState {
        if !self.health.connected && self.health.connections > 0 {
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

    /// The state to publish now (each call is a new publication).
    pub fn state(&mut self, now: Instant) -> RobotState {
        let (cmd, source) = self.command(now);
        self.seq += 1;
        let (sample, age_ms) = match &self.latest {
            Some((s, at)) => (*s, now.duration_since(*at).as_millis() as u64),
            None => (RobotSample::at_rest(0.0, 0.0, 0.0), u64::MAX),
        };
        let judged = self.arbiter.judged(now, self.auto.cmd()).unwrap_or(cmd);
        let (requested, cmd_seq) = self.arbiter.requested();
        RobotState {
            t: now.duration_since(self.started).as_secs_f64(),
            robot_t: sample.t,
            pose: sample.pose,
            twist: sample.twist,
            ground: self.estimation.ground(),
            cmd,
            cmd_source: source,
            cmd_requested: requested,
            cmd_seq,
            robot_cmd_seq: sample.cmd_seq,
            track_mps: sample.track_mps,
            age_ms,
            link: self.link(now),
            controller: self.arbiter.controller(),
            estop: self.arbiter.estop(),
            robot_estop: self.health.robot_estop,
            held_off: self.arbiter.held_off(),
            estop_by: self.arbiter.estop_by(),
            controller_name: self
                .arbiter
                .controller()
                .and_then(|c| self.arbiter.name_of(c)),
            estop_by_name: self.arbiter.estop_by_name(),
            control_request: self.arbiter.request(),
            control_request_name: self.arbiter.request().and_then(|c| self.arbiter.name_of(c)),
            control_request_deadline: self
                .arbiter
                .request_deadline()
                .map(|d| d.saturating_duration_since(self.started).as_secs_f64()),
            request_timeout_s: self.arbiter.request_timeout().as_secs_f64(),
            control_request_end: self.arbiter.request_end(),
            names: self.arbiter.names(),
            mode: self.arbiter.mode(),
            cmd_operator: judged,
            plan: self.auto.status(),
            mode_change: self.mode_change.clone(),
            resume_mode: self.arbiter.resume_mode(),
            progress: self
                .auto
                .progress()
                .filter(|_| self.arbiter.mode() == Mode::Auto),
            correction: self.estimation.correction_for(judged),
            slip: self.estimation.slip(),
            terrain: self.estimation.terrain(),
            rtt_ms: self.health.rtt_ms,
            rtt_spread_ms: self.health.rtt_spread_ms,
            connections: self.health.connections,
            link_error: self.health.error.clone(),
            pose_source: self.health.pose_source.clone(),
            odom_in_map: self.health.odom_in_map,
            control_note: self.arbiter.control_note(),
            pose_jumps: self.pose_jumps,
            pose_jump: self.pose_jump.clone(),
            extras: self.extras.clone(),
            seq: self.seq,
        }
    }
}
