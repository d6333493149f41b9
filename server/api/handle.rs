//! One client message, checked and turned into a request to the control loop: decoding
//! (the protocol's), then what only the server can judge (finite and sane numbers, a goal
//! on the terrain, who may take control). A bad message gets an `error` reply and changes
//! nothing.

use super::auth::{self, Need};
use super::ApiState;
use crate::geom::Twist;
use crate::protocol::{self, ClientMsg, CmdRecord, ServerMsg};
use crate::runtime::{ClientId, ControlError, Mode};
use axum::extract::ws::Message;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;

pub use crate::protocol::MAX_TEXT_BYTES;

/// Commands beyond this many times the robot's limits are refused, not clamped: they are
/// a client's bug (wrong units, a broken axis), not a wish to drive fast.
pub const ABSURD_FACTOR: f64 = 10.0;

/// Why `cmd` is absurd for a robot with `limits`, if it is.
pub fn absurd(cmd: Twist, limits: &crate::robot::Limits) -> Option<String> {
    let (v, w) = (limits.max_linear_mps, limits.max_angular_rps);
    if cmd.v.abs() > ABSURD_FACTOR * v {
        Some(format!(
            "v {} m/s is more than {ABSURD_FACTOR} times the robot's limit ({v} m/s): refused (is it in m/s?)",
            cmd.v
        ))
    } else if cmd.w.abs() > ABSURD_FACTOR * w {
        Some(format!(
            "w {} rad/s is more than {ABSURD_FACTOR} times the robot's limit ({w} rad/s): refused (is it in rad/s?)",
            cmd.w
        ))
    } else {
        None
    }
}

/// `m` sent to the client after `delay` (a guesser's penalty), without holding up the
/// session: its next message, an e-stop perhaps, is read at once.
fn later(out: &mpsc::Sender<Message>, delay: Duration, m: ServerMsg) -> Option<ServerMsg> {
    if delay.is_zero() {
        return Some(m);
    }
    let out = out.clone();
    tokio::spawn(async move {
        tokio::time::sleep(delay).await;
        // The session may have closed meanwhile: nobody to tell.
        out.try_send(frame(&m)).ok();
    });
    None
}

/// A websocket text frame of `m`.
pub(super) fn frame(m: &ServerMsg) -> Message {
    Message::Text(m.to_text().into())
}

fn error(code: &str, message: impl std::fmt::Display) -> Option<ServerMsg> {
    Some(ServerMsg::error(code, message))
}

/// Marks this moment for `me`: written to the recording (`/mark`) and the running trial's
/// log; the record goes back to who marked it, saying whether anything took it.
fn mark(s: &ApiState, me: ClientId, note: Option<String>) -> ServerMsg {
    let st = s.control.state().borrow().clone();
    let name = (st.controller == Some(me))
        .then(|| st.controller_name.as_deref().map(str::to_string))
        .flatten();
    let mut m = protocol::MarkRecord {
        t: st.t,
        source: me.to_string(),
        name,
        note,
        pose: st.pose,
        mode: st.mode,
        recorded: false,
    };
    let mut recorded = false;
    if let Some(mission) = &s.mission {
        match mission.mark(&m) {
            Ok(took) => recorded |= took,
            Err(e) => tracing::error!(error = %e, "mark not written to the trial's log"),
        }
    }
    if let Some(r) = s.recording.recorder() {
        m.recorded = true;
        recorded |= r.record(
            "/mark",
            crate::record::now_ns(),
            &ServerMsg::Mark(m.clone()),
        );
    }
    m.recorded = recorded;
    tracing::info!(client = %me, note = ?m.note, t = m.t, recorded, "moment marked");
    ServerMsg::Mark(m)
}

/// Writes the station gamepad's marks (its mark button, the M key's twin) until its thread
/// ends and drops the sender.
pub async fn pad_marks(s: ApiState, mut marks: mpsc::Receiver<()>) {
    while marks.recv().await.is_some() {
        if let ServerMsg::Mark(m) = mark(&s, ClientId::GAMEPAD, None) {
            // Nobody watching is no failure: the mark is written either way.
            s.pad_marks.send(Arc::new(m)).ok();
        }
    }
}

/// Checks one text message and acts on it; returns the reply, if any (`out` carries
/// replies that come later).
pub(super) async fn handle_text(
    s: &ApiState,
    me: ClientId,
    out: &mpsc::Sender<Message>,
    text: &str,
) -> Option<ServerMsg> {
    if text.len() > MAX_TEXT_BYTES {
        return error(
            "too_large",
            format!(
                "message of {} bytes is over the {MAX_TEXT_BYTES}-byte limit",
                text.len()
            ),
        );
    }
    let msg = match protocol::decode(text) {
        Ok(m) => m,
        Err(e) => return error(e.code, e.message),
    };
    let c = &s.control;
    let result: Result<(), ControlError> = match msg {
        ClientMsg::Cmd { v, w, seq } => return command(s, me, v, w, seq).await,
        ClientMsg::TakeControl { token } => {
            match may_control(s, me, token.as_deref(), "take_control") {
                Ok(()) => c.take_control(me, true).await,
                Err(r) => return refused(out, r),
            }
        }
        ClientMsg::EstopReset { token } => {
            // Who may clear the latch when nobody is in control: who could take control.
            let authorized = auth::exempt(s, peer_ip(s, me), Need::Control)
                || match token.as_deref() {
                    Some(t) => match may_control(s, me, Some(t), "estop_reset") {
                        Ok(()) => true,
                        Err(r) => return refused(out, r),
                    },
                    None => false,
                };
            c.estop_reset(me, authorized).await
        }
        ClientMsg::RequestControl { token } => {
            match may_control(s, me, token.as_deref(), "request_control") {
                Ok(()) => c.request_control(me, true).await,
                Err(r) => return refused(out, r),
            }
        }
        ClientMsg::AnswerControl { accept } => c.answer_control(me, accept).await,
        ClientMsg::ReleaseControl {} => c.release_control(me).await,
        ClientMsg::Estop {} => c.estop(me).await,
        ClientMsg::CancelGoal {} => c.cancel_goal(me).await,
        ClientMsg::Adrc { enabled } => c.set_adrc(me, enabled).await,
        ClientMsg::Mode { mode } => {
            // A trial's condition fixes the mode (assist on in `assist` only).
            let fixed = s.mission.as_ref().and_then(|m| m.running());
            if let Some(cond) = fixed.filter(|&c| Mode::from(c) != mode) {
                return error(
                    "mission_condition",
                    format!(
                        "mode: a {} trial is running, which drives in {:?} mode; stop it first",
                        cond.name(),
                        Mode::from(cond)
                    ),
                );
            }
            c.set_mode(me, mode).await
        }
        m @ (ClientMsg::MissionStart { .. }
        | ClientMsg::MissionStop {}
        | ClientMsg::MissionRate { .. }) => return mission(s, me, m).await,
        ClientMsg::Mark { note } => {
            let note = note.as_deref().map(str::trim).filter(|n| !n.is_empty());
            if note.is_some_and(|n| n.chars().count() > 200 || n.chars().any(char::is_control)) {
                return error(
                    "bad_field",
                    "mark: a note of at most 200 printable characters",
                );
            }
            return Some(mark(s, me, note.map(str::to_string)));
        }
        ClientMsg::Goal { x, y } => {
            if !(x.is_finite() && y.is_finite()) {
                return error("bad_field", "goal: x and y must be finite numbers (m)");
            }
            if !s.follows && !s.terrain.contains(x, y) {
                let b = s.terrain.bounds();
                return error(
                    "bad_field",
                    format!(
                        "goal ({x:.2}, {y:.2}) is off the terrain (x {:.2}..{:.2}, y {:.2}..{:.2})",
                        b[0], b[2], b[1], b[3]
                    ),
                );
            }
            c.goal(me, [x, y]).await
        }
        ClientMsg::Name { name } => {
            let name = name.trim();
            let chars = name.chars().count();
            if !(1..=32).contains(&chars) || name.chars().any(char::is_control) {
                return error(
                    "bad_field",
                    format!("name: 1 to 32 printable characters (got {chars} after trimming)"),
                );
            }
            c.set_name(me, name.into()).await;
            Ok(())
        }
        ClientMsg::Record { on } => return record(s, me, out, on),
    };
    result.err().and_then(|e| error(e.code(), e))
}

/// `cmd` {v, w, seq}: checked, recorded as sent (`/cmd`), then to the control loop; the
/// reply is an error, if any.
async fn command(s: &ApiState, me: ClientId, v: f64, w: f64, seq: u64) -> Option<ServerMsg> {
    if !(v.is_finite() && w.is_finite()) {
        return error(
            "bad_field",
            "cmd: v and w must be finite numbers (m/s, rad/s)",
        );
    }
    if let Some(e) = absurd(Twist::new(v, w), &s.robot.limits) {
        return error("bad_field", format!("cmd: {e}"));
    }
    if let Some(r) = s.recording.recorder() {
        let source = me.to_string();
        let m = ServerMsg::Cmd(CmdRecord { source, v, w, seq });
        r.record("/cmd", crate::record::now_ns(), &m);
    }
    let sent = s.control.cmd(me, Twist::new(v, w), seq).await;
    sent.err().and_then(|e| error(e.code(), e))
}

/// The mission's messages (start, stop and rate a trial); the reply, if any.
async fn mission(s: &ApiState, me: ClientId, msg: ClientMsg) -> Option<ServerMsg> {
    let c = &s.control;
    match msg {
        ClientMsg::MissionStart { condition } => {
            let Some(m) = &s.mission else {
                return error("no_mission", "mission_start: this server runs no mission (start it with --mission search-and-rescue or --mission FILE)");
            };
            if c.state().borrow().controller != Some(me) {
                return error("not_in_control", "mission_start: take control first");
            }
            if let Err(e) = c.set_mode(me, Mode::from(condition)).await {
                return error(e.code(), e);
            }
            match m.start(condition) {
                Ok(id) => {
                    tracing::info!(trial = %id, condition = condition.name(), "trial started");
                    None
                }
                Err(e) => error("mission_refused", format!("mission_start: {e}")),
            }
        }
        ClientMsg::MissionStop {} => {
            let Some(m) = &s.mission else {
                return error("no_mission", "mission_stop: this server runs no mission");
            };
            if c.state().borrow().controller != Some(me) {
                return error("not_in_control", "mission_stop: take control first");
            }
            match m.stop() {
                Ok(()) => None,
                Err(e) => error("mission_refused", format!("mission_stop: {e}")),
            }
        }
        ClientMsg::MissionRate {
            trial,
            rating,
            comment,
        } => {
            let Some(m) = &s.mission else {
                return error("no_mission", "mission_rate: this server runs no mission");
            };
            if !(rating.is_finite() && (0.0..=5.0).contains(&rating)) {
                return error(
                    "bad_field",
                    format!("mission_rate: rating from 0 to 5 (got {rating})"),
                );
            }
            let comment = comment.as_deref().map(str::trim).filter(|c| !c.is_empty());
            if comment.is_some_and(|c| c.chars().count() > 2000) {
                return error(
                    "bad_field",
                    "mission_rate: a comment of at most 2000 characters",
                );
            }
            match m.rate(&trial, rating, comment) {
                Ok(()) => None,
                Err(e) => error("mission_refused", format!("mission_rate: {e}")),
            }
        }
        // handle_text sends only the three above here.
        _ => None,
    }
}

/// `record` {on}: the controller starts or stops recording; the reply, if any (`out`
/// carries the one that comes once the file is finished).
fn record(s: &ApiState, me: ClientId, out: &mpsc::Sender<Message>, on: bool) -> Option<ServerMsg> {
    let c = &s.control;
    if c.state().borrow().controller != Some(me) {
        return error(
            "not_in_control",
            "record: take control first (recording writes files on the server)",
        );
    }
    if !on {
        // Finishing the file takes a while: the session keeps reading meanwhile.
        let (recording, out) = (s.recording.clone(), out.clone());
        tokio::spawn(async move {
            recording.stop().await;
            // The session may have closed meanwhile; the others hear it each second.
            out.try_send(frame(&ServerMsg::Recording(recording.status())))
                .ok();
        });
        return None;
    }
    if let Err(e) = s.recording.start() {
        tracing::warn!(error = %e, "cannot start recording");
        return error("record_failed", e);
    }
    Some(ServerMsg::Recording(s.recording.status()))
}

/// Whether `me` may control with `token` (the loopback rule, or the token).
fn may_control(
    s: &ApiState,
    me: ClientId,
    token: Option<&str>,
    what: &str,
) -> Result<(), auth::Refusal> {
    auth::verdict(s, peer_ip(s, me), token, Need::Control, what)
}

/// The reply to a refusal: now, or after a guesser's delay (through `out`).
fn refused(out: &mpsc::Sender<Message>, r: auth::Refusal) -> Option<ServerMsg> {
    later(
        out,
        r.delay,
        ServerMsg::error(r.error.code, r.error.message),
    )
}

/// The address client `me` connected from.
pub(super) fn peer_ip(s: &ApiState, me: ClientId) -> std::net::IpAddr {
    s.peers
        .lock()
        .map(|p| p.get(&me).copied())
        .ok()
        .flatten()
        .unwrap_or(std::net::IpAddr::from([0, 0, 0, 0]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absurd_commands_are_named_not_clamped() {
        let limits = crate::robot::RobotDescription::storm().limits;
        assert_eq!(
            absurd(Twist::new(limits.max_linear_mps * 2.0, 0.0), &limits),
            None
        );
        let e = absurd(Twist::new(1e308, 0.0), &limits).unwrap();
        assert!(e.contains("more than 10 times"), "{e}");
        assert!(absurd(Twist::new(0.0, -1e9), &limits).is_some());
    }
}
