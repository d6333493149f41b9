//! Who commands the robot: the controller and the command it holds, the deadman, the
//! e-stop latch, a controller whose session lapsed, and the mode. Every rule of who may do
//! what lives here, as a plain struct that is told the time: the unit tests in
//! `runtime::tests` and `runtime::tests_handover` drive it with synthetic instants.

use super::types::{
    ClientId, CmdSource, ControlError, ControlParams, Mode, RequestEnd, RequestOutcome,
};
use crate::geom::Twist;
use crate::robot::Limits;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A command this small in both v (m/s) and w (rad/s) is at rest: what a stick back in its
/// deadzone or released keys send.
const REST: f64 = 1e-3;

/// The arbitration state of the control loop.
#[derive(Debug, Clone)]
pub struct Arbiter {
    params: ControlParams,
    limits: Limits,
    controller: Option<ClientId>,
    /// Since when the controller's session has shown no sign of life.
    lapsed: Option<Instant>,
    /// Why control last changed hands when nobody asked (a lapse, a disconnection).
    control_note: Option<Arc<str>>,
    /// The controller's latest command after limits, and when it came.
    last_cmd: Option<(Twist, Instant)>,
    /// The latest command as sent, before limits, and its `seq`.
    requested: Twist,
    cmd_seq: u64,
    estop: bool,
    /// The controller's commands count as stops until it sends one at rest: set when the
    /// e-stop is reset, when control is handed over and when a lapsed session answers
    /// again, so that a control held through any of them does not drive off (the e-stop
    /// standard's rule: a reset never by itself restarts motion). The dashboard and the
    /// station's gamepad hold off their own controls the same way (and on taking control);
    /// this is the last word for every other client.
    held_off: bool,
    /// The robot's own e-stop is set.
    robot_estop: bool,
    /// Who latched the e-stop (the first press; later presses do not rename it), and the
    /// name it had then (kept after it leaves).
    estop_by: Option<ClientId>,
    estop_by_name: Option<Arc<str>>,
    mode: Mode,
    /// The mode auto mode goes back to when it ends (the operator's before the goal).
    resume: Mode,
    /// Set when auto mode must end (the controller left, took over, changed mode): why.
    auto_end: Option<String>,
    /// A watcher's pending request for control, for the controller to answer, and when it
    /// was made (it is refused by itself [`ControlParams::request_timeout`] later).
    request: Option<(ClientId, Instant)>,
    /// How the latest request ended.
    request_end: Option<RequestEnd>,
    /// The names clients go by, until they leave (bounded by the API's connection limit);
    /// no two alike, whatever the case.
    names: Arc<BTreeMap<ClientId, Arc<str>>>,
    /// The names they gave (a suffixed one gets its own back once it is free).
    asked_names: BTreeMap<ClientId, Arc<str>>,
}

impl Arbiter {
    pub fn new(params: ControlParams, limits: Limits) -> Self {
        Self {
            params,
            limits,
            controller: None,
            lapsed: None,
            control_note: None,
            last_cmd: None,
            requested: Twist::ZERO,
            cmd_seq: 0,
            estop: false,
            held_off: false,
            robot_estop: false,
            estop_by: None,
            estop_by_name: None,
            mode: Mode::Manual,
            resume: Mode::Manual,
            auto_end: None,
            names: Default::default(),
            asked_names: Default::default(),
            request: None,
            request_end: None,
        }
    }

    pub fn controller(&self) -> Option<ClientId> {
        self.controller
    }
    /// Whether the controller's commands are held off until one at rest ([`Arbiter::cmd`]).
    pub fn held_off(&self) -> bool {
        self.held_off
    }

    pub fn estop(&self) -> bool {
        self.estop
    }
    /// Who latched the e-stop, while it is latched.
    pub fn estop_by(&self) -> Option<ClientId> {
        self.estop_by.filter(|_| self.estop)
    }
    /// The name whoever latched the e-stop had when it did.
    pub fn estop_by_name(&self) -> Option<Arc<str>> {
        self.estop_by_name.clone().filter(|_| self.estop)
    }
    pub fn mode(&self) -> Mode {
        self.mode
    }
    /// In auto mode, the mode it goes back to when it ends.
    pub fn resume_mode(&self) -> Option<Mode> {
        (self.mode == Mode::Auto).then_some(self.resume)
    }
    pub fn requested(&self) -> (Twist, u64) {
        (self.requested, self.cmd_seq)
    }
    pub fn control_note(&self) -> Option<Arc<str>> {
        self.control_note.clone()
    }
    /// The controller's session stopped answering.
    pub fn lapsed(&self) -> bool {
        self.controller.is_some() && self.lapsed.is_some()
    }
    /// Auto mode may drive: a controller, in auto mode, supervised, no e-stop.
    pub fn auto_may_drive(&self) -> bool {
        self.mode == Mode::Auto && self.controller.is_some() && !self.estop && !self.lapsed()
    }
    /// Why auto mode has to end, once: the caller ends the drive.
    pub fn take_auto_end(&mut self) -> Option<String> {
        self.auto_end.take()
    }

    /// The name `client` gave, if it did.
    pub fn name_of(&self, client: ClientId) -> Option<Arc<str>> {
        self.names.get(&client).cloned()
    }

    /// Who asks the controller for control, while the request stands.
    pub fn request(&self) -> Option<ClientId> {
        self.request
            .map(|(from, _)| from)
            .filter(|_| self.controller.is_some())
    }

    /// When the pending request is refused by itself, unanswered.
    pub fn request_deadline(&self) -> Option<Instant> {
        self.request
            .filter(|_| self.controller.is_some())
            .map(|(_, at)| at + self.params.request_timeout)
    }

    /// How the latest request for control ended.
    pub fn request_end(&self) -> Option<RequestEnd> {
        self.request_end.clone()
    }

    /// How long a request waits for the controller's answer.
    pub fn request_timeout(&self) -> Duration {
        self.params.request_timeout
    }

    /// Every client's name.
    pub fn names(&self) -> Arc<BTreeMap<ClientId, Arc<str>>> {
        self.names.clone()
    }

    /// `client` (authorised to control) asks for control: with nobody in control it takes
    /// it at once; otherwise the controller is asked, and the request stands for
    /// [`ControlParams::request_timeout`] from `now`. A later request replaces an earlier
    /// one (whose asker is told), and asking again restarts the countdown.
    pub fn request_control(
        &mut self,
        client: ClientId,
        authorized: bool,
        now: Instant,
    ) -> Result<(), ControlError> {
        if !authorized {
            return Err(ControlError::Unauthorized);
        }
        match self.controller {
            None => self.take_control(client, true),
            Some(c) if c == client => Ok(()),
            Some(_) => {
                tracing::info!(client = %client, "asks for control");
                if let Some((earlier, _)) = self.request.filter(|(from, _)| *from != client) {
                    let note = format!(
                        "{}'s request was replaced by {}'s",
                        self.display(earlier),
                        self.display(client)
                    );
                    self.end_request(RequestOutcome::Replaced, note);
                }
                self.request = Some((client, now));
                Ok(())
            }
        }
    }

    /// The controller answers the pending request: hand over control, or refuse.
    pub fn answer(&mut self, client: ClientId, accept: bool) -> Result<(), ControlError> {
        self.require(client)?;
        let Some((to, _)) = self.request else {
            return Err(ControlError::Unavailable(
                "answer_control: nobody asks for control".into(),
            ));
        };
        let (from_name, to_name) = (self.display(client), self.display(to));
        if accept {
            tracing::info!(from = %client, to = %to, "control handed over");
            self.end_request(
                RequestOutcome::HandedOver,
                format!("control handed over by {from_name} to {to_name}"),
            );
            self.leave(format!("control handed over to {to_name}"));
            self.controller = Some(to);
            self.held_off = true;
        } else {
            tracing::info!(from = %client, to = %to, "request for control refused");
            self.end_request(
                RequestOutcome::Refused,
                format!("{from_name} kept control: {to_name}'s request was refused"),
            );
        }
        Ok(())
    }

    /// A request unanswered for [`ControlParams::request_timeout`] is refused: the
    /// controller keeps control, and both are told.
    pub fn expire_request(&mut self, now: Instant) {
        let (Some((from, at)), Some(controller)) = (self.request, self.controller) else {
            return;
        };
        let timeout = self.params.request_timeout;
        if now.saturating_duration_since(at) < timeout {
            return;
        }
        let note = format!(
            "{}'s request expired after {}: {} kept control",
            self.display(from),
            seconds(timeout),
            self.display(controller)
        );
        tracing::info!(client = %from, "{note}");
        self.end_request(RequestOutcome::Expired, note);
    }

    /// The pending request ends with `outcome`, said in `note`.
    fn end_request(&mut self, outcome: RequestOutcome, note: String) {
        let (Some((from, _)), Some(to)) = (self.request.take(), self.controller) else {
            return;
        };
        self.request_end = Some(RequestEnd {
            from,
            from_name: self.name_of(from),
            to,
            to_name: self.name_of(to),
            outcome,
        });
        self.control_note = Some(note.into());
    }

    /// A client as people read it: its name if it gave one.
    fn display(&self, client: ClientId) -> String {
        self.name_of(client)
            .map_or(client.to_string(), |n| n.to_string())
    }

    /// `client`'s operator gives a name; returns the name it goes by: `name`, or with a
    /// suffix (" (2)", " (3)", ...) when another client goes by it already, whatever the
    /// case ("Alice" and "alice" are one name to the people reading them).
    pub fn name(&mut self, client: ClientId, name: Arc<str>) -> Arc<str> {
        let mut effective = name.clone();
        let mut k = 2;
        while self.name_taken(client, &effective) {
            effective = format!("{name} ({k})").into();
            k += 1;
        }
        if effective != name {
            tracing::info!(client = %client, asked = %name, name = %effective, "named (the name was taken)");
        } else {
            tracing::info!(client = %client, name = %name, "named");
        }
        self.asked_names.insert(client, name);
        Arc::make_mut(&mut self.names).insert(client, effective.clone());
        effective
    }

    /// Another client than `client` goes by `name`, whatever the case.
    fn name_taken(&self, client: ClientId, name: &str) -> bool {
        let name = name.to_lowercase();
        self.names
            .iter()
            .any(|(c, m)| *c != client && m.to_lowercase() == name)
    }

    /// `client` is gone with its name: whoever got a suffix because of it (the first to
    /// connect, if several did) goes by the name it gave again.
    fn free_name(&mut self, client: ClientId) {
        self.asked_names.remove(&client);
        if Arc::make_mut(&mut self.names).remove(&client).is_none() {
            return;
        }
        let suffixed: Vec<(ClientId, Arc<str>)> = self
            .asked_names
            .iter()
            .filter(|(c, asked)| self.names.get(c) != Some(asked))
            .map(|(c, asked)| (*c, asked.clone()))
            .collect();
        for (c, asked) in suffixed {
            if !self.name_taken(c, &asked) {
                tracing::info!(client = %c, name = %asked, "named as it asked (the name is free)");
                Arc::make_mut(&mut self.names).insert(c, asked);
            }
        }
    }

    /// Refuses unless `client` is in control.
    pub fn require(&self, client: ClientId) -> Result<(), ControlError> {
        if self.controller == Some(client) {
            Ok(())
        } else {
            Err(ControlError::NotInControl)
        }
    }

    pub fn take_control(&mut self, client: ClientId, authorized: bool) -> Result<(), ControlError> {
        if !authorized {
            return Err(ControlError::Unauthorized);
        }
        match self.controller {
            Some(holder) if holder != client => Err(ControlError::ControlHeld { holder }),
            _ => {
                if self.controller != Some(client) {
                    tracing::info!(client = %client, "took control");
                }
                self.controller = Some(client);
                self.lapsed = None;
                self.control_note = None;
                self.last_cmd = None;
                Ok(())
            }
        }
    }

    pub fn release(&mut self, client: ClientId) -> Result<(), ControlError> {
        self.require(client)?;
        tracing::info!(client = %client, "released control");
        self.leave("control released".into());
        Ok(())
    }

    /// `client` disconnected: if it was in control, the robot stops and everyone is told;
    /// if it asked for control, its request is withdrawn.
    pub fn gone(&mut self, client: ClientId) {
        if self.request.is_some_and(|(from, _)| from == client) {
            let who = self.display(client);
            self.end_request(
                RequestOutcome::Withdrawn,
                format!("{who}'s request was withdrawn: {who} disconnected"),
            );
            self.request = None;
        }
        if self.controller == Some(client) {
            tracing::info!(client = %client, "controller disconnected: stopping the robot");
            let note = if self.lapsed.is_some() {
                format!("control released: {client}'s dashboard stopped answering")
            } else {
                format!("control released: {client} disconnected")
            };
            self.leave("the controlling client disconnected".into());
            self.control_note = Some(note.into());
        }
        self.free_name(client);
    }

    /// Nobody is in control any more; auto mode ends with `why`, and a pending request
    /// with it.
    fn leave(&mut self, why: String) {
        if let Some((from, _)) = self.request {
            let note = format!("{}'s request ended: {why}", self.display(from));
            self.end_request(RequestOutcome::ControllerLeft, note);
        }
        self.controller = None;
        self.request = None;
        self.lapsed = None;
        self.mode = Mode::Manual;
        self.last_cmd = None;
        self.auto_end = Some(why);
    }

    /// A command from `client`; in auto mode, a large one takes over.
    pub fn cmd(
        &mut self,
        client: ClientId,
        twist: Twist,
        seq: u64,
        now: Instant,
    ) -> Result<(), ControlError> {
        if self.controller != Some(client) {
            return Err(match self.controller {
                Some(holder) => ControlError::ControlHeld { holder },
                None => ControlError::NotInControl,
            });
        }
        let t = self.params.takeover;
        if self.mode == Mode::Auto && (twist.v.abs() >= t || twist.w.abs() >= t) {
            tracing::info!(client = %client, "operator took over from auto mode");
            self.mode = self.resume;
            self.auto_end = Some("the operator took over".into());
        }
        self.requested = twist;
        self.cmd_seq = seq;
        let at_rest = twist.v.abs() < REST && twist.w.abs() < REST;
        if self.held_off {
            if !at_rest {
                // Counted as a stop: the deadman stays fed, the robot stands.
                self.last_cmd = Some((Twist::ZERO, now));
                return Ok(());
            }
            tracing::info!(client = %client, "controls at rest: commands count again");
            self.held_off = false;
        }
        // Non-finite commands never get here (the API refuses them), but the limits are the
        // last word: clamp, and stop on anything non-finite.
        let cmd = self.limits.clamp(twist).unwrap_or(Twist::ZERO);
        self.last_cmd = Some((cmd, now));
        Ok(())
    }

    /// Sets the mode (the caller has checked that auto mode can run here).
    pub fn set_mode(&mut self, client: ClientId, mode: Mode) -> Result<(), ControlError> {
        self.require(client)?;
        tracing::info!(client = %client, ?mode, "mode");
        if self.mode == Mode::Auto && mode != Mode::Auto {
            self.auto_end = Some(format!("mode {mode:?}").to_lowercase());
        }
        if mode == Mode::Auto && self.mode != Mode::Auto {
            // Auto drives without assist; it comes back when auto ends (modes.rs).
            self.resume = self.mode;
        }
        self.mode = mode;
        Ok(())
    }

    /// Auto mode ended by itself (arrived, failed, cancelled): back to the mode before it.
    pub fn leave_auto(&mut self) {
        if self.mode == Mode::Auto {
            self.mode = self.resume;
        }
    }

    pub fn estop_set(&mut self, client: ClientId) {
        tracing::warn!(client = %client, "e-stop");
        // Auto mode ends: after the reset the robot does not drive on by itself.
        if self.mode == Mode::Auto {
            self.mode = self.resume;
            self.auto_end = Some("stopped by the e-stop".into());
        }
        if !self.estop {
            self.estop_by = Some(client);
            self.estop_by_name = self.name_of(client);
        }
        self.estop = true;
    }

    /// The operator in control may reset the latch, and anyone authorised (the token, or
    /// the loopback rule) while nobody is in control. A command held from before the
    /// e-stop does not come back: the controller commands anew.
    pub fn estop_reset(&mut self, client: ClientId, authorized: bool) -> Result<(), ControlError> {
        if self.controller.is_some() && self.controller != Some(client) {
            return Err(ControlError::NotInControl);
        }
        if self.controller.is_none() && !authorized {
            tracing::warn!(client = %client, "e-stop reset without the token refused");
            return Err(ControlError::Unauthorized);
        }
        tracing::info!(client = %client, "e-stop reset");
        self.estop = false;
        self.estop_by = None;
        self.estop_by_name = None;
        self.last_cmd = None;
        self.held_off = true;
        Ok(())
    }

    /// The robot's own e-stop (or bumper) set or cleared. Set: auto mode ends, as with ours.
    /// Cleared: a command held from before does not come back, and the controls are held
    /// off until they rest (the release never by itself makes the robot move).
    pub fn robot_estop(&mut self, on: bool) {
        if on {
            tracing::warn!("the robot's own e-stop is set: stops until it clears");
            if self.mode == Mode::Auto {
                self.mode = self.resume;
                self.auto_end = Some("stopped by the robot's own e-stop".into());
            }
        } else {
            tracing::info!("the robot's own e-stop cleared");
            self.last_cmd = None;
            self.held_off = true;
        }
        self.robot_estop = on;
    }

    /// `client`'s session showed no sign of life for its deadline: the robot waits.
    pub fn lapse(&mut self, client: ClientId, now: Instant) {
        if self.controller == Some(client) && self.lapsed.is_none() {
            tracing::warn!(
                client = %client,
                "the controller's session stopped answering: robot stopped"
            );
            self.lapsed = Some(now);
        }
    }

    /// `client`'s session answers again; what it held before the lapse is old.
    pub fn alive(&mut self, client: ClientId) {
        if self.controller == Some(client) && self.lapsed.take().is_some() {
            tracing::info!(client = %client, "the controller's session answers again");
            self.last_cmd = None;
            self.held_off = true;
        }
    }

    /// A controller lapsed for longer than [`ControlParams::release_after_lapse`] loses
    /// control, and everyone is told why.
    pub fn supervise(&mut self, now: Instant) {
        let (Some(client), Some(at)) = (self.controller, self.lapsed) else {
            return;
        };
        let for_ = now.duration_since(at);
        if for_ < self.params.release_after_lapse {
            return;
        }
        let why = format!(
            "control released: {client}'s dashboard stopped answering {:.0} s ago",
            for_.as_secs_f64()
        );
        tracing::warn!(client = %client, "{why}");
        self.leave(why.clone());
        self.control_note = Some(why.into());
    }

    /// The command in force before ADRC, and why. `link_lost`: the robot link is lost;
    /// `auto_cmd`: what auto mode's follower commands; `assist`: the predictor's blend of a
    /// command heading for a failure, in assist mode.
    pub fn arbitrate(
        &self,
        now: Instant,
        link_lost: bool,
        auto_cmd: Twist,
        assist: impl Fn(Twist) -> Option<(Twist, CmdSource)>,
    ) -> (Twist, CmdSource) {
        if self.estop {
            return (Twist::ZERO, CmdSource::Estop);
        }
        if self.robot_estop {
            return (Twist::ZERO, CmdSource::RobotEstop);
        }
        if link_lost {
            return (Twist::ZERO, CmdSource::LinkLost);
        }
        if self.lapsed() {
            return (Twist::ZERO, CmdSource::Unsupervised);
        }
        if self.mode == Mode::Auto && self.controller.is_some() {
            return (auto_cmd, CmdSource::Auto);
        }
        if self.controller.is_none() {
            return (Twist::ZERO, CmdSource::Idle);
        }
        match self.fresh_cmd(now) {
            Some(_) if self.held_off => (Twist::ZERO, CmdSource::HeldOff),
            Some(cmd) => match (self.mode == Mode::Assist).then(|| assist(cmd)).flatten() {
                Some(assisted) => assisted,
                None => (cmd, CmdSource::Operator),
            },
            None => (Twist::ZERO, CmdSource::Deadman),
        }
    }

    /// What the predictor judges, if a command is in force: the operator's command as the
    /// limits pass it (before assist blends it), or auto mode's.
    pub fn judged(&self, now: Instant, auto_cmd: Twist) -> Option<Twist> {
        if self.controller.is_none() || self.estop {
            return None;
        }
        if self.mode == Mode::Auto {
            return Some(auto_cmd);
        }
        self.fresh_cmd(now)
    }

    /// The controller's command, if it came within the deadman (callers check that there
    /// is a controller).
    fn fresh_cmd(&self, now: Instant) -> Option<Twist> {
        let (cmd, at) = self.last_cmd?;
        (now.duration_since(at) <= self.params.deadman).then_some(cmd)
    }
}

/// `d` as people read it: "30 s", "2.5 s".
fn seconds(d: Duration) -> String {
    let s = d.as_secs_f64();
    if s.fract() == 0.0 {
        format!("{s:.0} s")
    } else {
        format!("{s:.1} s")
    }
}
