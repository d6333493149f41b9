//! Who commands the robot: the controller and the command it holds, the deadman, the
//! e-stop latch, a controller whose session lapsed, and the mode. Every rule of who may do
//! what lives here, as a plain struct that is told the time: the unit tests in
//! `runtime::tests` drive it with synthetic instants.

use super::types::{ClientId, CmdSource, ControlError, ControlParams, Mode};
use crate::geom::Twist;
use crate::robot::Limits;
use std::sync::Arc;
use std::time::Instant;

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
    /// Who latched the e-stop (the first press; later presses do not rename it), and the
    /// name it had then (kept after it leaves).
    estop_by: Option<ClientId>,
    estop_by_name: Option<Arc<str>>,
    mode: Mode,
    /// Set when auto mode must end (the controller left, took over, changed mode): why.
    auto_end: Option<String>,
    /// A watcher's pending request for control, for the controller to answer.
    request: Option<ClientId>,
    /// The names clients gave, until they leave (bounded by the API's connection limit).
    names: std::collections::BTreeMap<ClientId, Arc<str>>,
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
            estop_by: None,
            estop_by_name: None,
            mode: Mode::Manual,
            auto_end: None,
            names: Default::default(),
            request: None,
        }
    }

    pub fn controller(&self) -> Option<ClientId> {
        self.controller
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
        self.request.filter(|_| self.controller.is_some())
    }

    /// `client` (authorised to control) asks for control: with nobody in control it takes
    /// it at once; otherwise the controller is asked (a later request replaces an earlier).
    pub fn request_control(
        &mut self,
        client: ClientId,
        authorized: bool,
    ) -> Result<(), ControlError> {
        if !authorized {
            return Err(ControlError::Unauthorized);
        }
        match self.controller {
            None => self.take_control(client, true),
            Some(c) if c == client => Ok(()),
            Some(_) => {
                tracing::info!(client = %client, "asks for control");
                self.request = Some(client);
                Ok(())
            }
        }
    }

    /// The controller answers the pending request: hand over control, or refuse.
    pub fn answer(&mut self, client: ClientId, accept: bool) -> Result<(), ControlError> {
        self.require(client)?;
        let Some(to) = self.request.take() else {
            return Err(ControlError::Unavailable(
                "answer_control: nobody asks for control".into(),
            ));
        };
        let (from_name, to_name) = (self.display(client), self.display(to));
        if accept {
            tracing::info!(from = %client, to = %to, "control handed over");
            self.leave(format!("control handed over to {to_name}"));
            self.controller = Some(to);
            self.control_note =
                Some(format!("control handed over by {from_name} to {to_name}").into());
        } else {
            self.control_note =
                Some(format!("{from_name} kept control: {to_name}'s request was refused").into());
        }
        Ok(())
    }

    /// A client as people read it: its name if it gave one.
    fn display(&self, client: ClientId) -> String {
        self.name_of(client)
            .map_or(client.to_string(), |n| n.to_string())
    }

    /// `client`'s operator gives a name.
    pub fn name(&mut self, client: ClientId, name: Arc<str>) {
        tracing::info!(client = %client, name = %name, "named");
        self.names.insert(client, name);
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

    /// `client` disconnected: if it was in control, the robot stops and everyone is told.
    pub fn gone(&mut self, client: ClientId) {
        self.names.remove(&client);
        if self.request == Some(client) {
            self.request = None;
        }
        if self.controller != Some(client) {
            return;
        }
        tracing::info!(client = %client, "controller disconnected: stopping the robot");
        let note = if self.lapsed.is_some() {
            format!("control released: {client}'s dashboard stopped answering")
        } else {
            format!("control released: {client} disconnected")
        };
        self.leave("the controlling client disconnected".into());
        self.control_note = Some(note.into());
    }

    /// Nobody is in control any more; auto mode ends with `why`.
    fn leave(&mut self, why: String) {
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
            self.mode = Mode::Manual;
            self.auto_end = Some("the operator took over".into());
        }
        self.requested = twist;
        self.cmd_seq = seq;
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
        self.mode = mode;
        Ok(())
    }

    /// Auto mode ended by itself (arrived, failed, cancelled): back to manual.
    pub fn leave_auto(&mut self) {
        if self.mode == Mode::Auto {
            self.mode = Mode::Manual;
        }
    }

    pub fn estop_set(&mut self, client: ClientId) {
        tracing::warn!(client = %client, "e-stop");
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
        Ok(())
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
