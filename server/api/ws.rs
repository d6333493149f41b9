//! One websocket session per dashboard or headless client: a send task (telemetry from the
//! `watch` at a fixed rate, control changes, replies) and the receive loop here, which checks
//! every message and turns it into a request to the control loop. A bad message gets an
//! `error` reply and changes nothing.

use super::{ApiState, PROTOCOL_VERSION};
use crate::geom::Twist;
use crate::runtime::predict::LivePrediction;
use crate::runtime::{ClientId, ControlError, RobotState};
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, State};
use axum::response::Response;
use futures_util::{SinkExt, StreamExt};
use serde::Deserialize;
use serde_json::{json, Value};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use tokio::sync::mpsc;

/// Largest text message we parse; anything longer gets a `too_large` error.
pub const MAX_TEXT_BYTES: usize = 16 * 1024;
/// Largest frame the socket accepts at all; beyond it the connection closes with 1009.
const MAX_FRAME_BYTES: usize = 1 << 20;
/// Telemetry period per client (30 Hz).
const TELEMETRY_PERIOD: Duration = Duration::from_millis(33);
/// Close code for "message too big" (RFC 6455).
const CLOSE_TOO_BIG: u16 = 1009;
/// Close code for "invalid frame payload data" (text that is not UTF-8; RFC 6455).
const CLOSE_BAD_DATA: u16 = 1007;
/// Close code for "policy violation": the session showed no sign of life.
const CLOSE_POLICY: u16 = 1008;
/// Pings go to every client this often; browsers and websocket libraries answer them
/// without the page's code, so a frozen page answers for as long as its network does.
const PING_PERIOD: Duration = Duration::from_millis(250);
/// A session with no message and no pong for this long has lapsed: if it is the
/// controller's, the robot stops and waits (in every mode).
pub const LIVENESS: Duration = Duration::from_secs(1);
/// A session silent for this long is closed (a half-open socket): if it was the
/// controller's, control is free. 1 s of liveness plus the 5 s the control loop waits
/// before it releases control, plus a margin so that the release comes first.
pub const CLOSE_SILENT_AFTER: Duration = Duration::from_millis(6500);

static NEXT_CLIENT: AtomicU64 = AtomicU64::new(1);

/// Watching from a non-loopback address needs the token too (`/ws?token=...`), unless the
/// server allows open viewing (`--viewers-without-token`).
pub(super) async fn upgrade(
    ws: WebSocketUpgrade,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    State(s): State<ApiState>,
    _: super::auth::Viewer,
) -> Response {
    ws.max_message_size(MAX_FRAME_BYTES)
        .max_frame_size(MAX_FRAME_BYTES)
        .on_upgrade(move |socket| session(socket, peer, s))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CmdMsg {
    v: f64,
    w: f64,
    #[serde(default)]
    seq: u64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TakeControlMsg {
    #[serde(default)]
    token: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Empty {}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EstopResetMsg {
    #[serde(default)]
    token: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ModeMsg {
    mode: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AdrcMsg {
    enabled: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RecordMsg {
    on: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GoalMsg {
    x: f64,
    y: f64,
}

const KNOWN_TYPES: &str =
    "cmd, take_control, release_control, estop, estop_reset, goal, cancel_goal, mode, adrc, record";

fn error(code: &str, message: impl std::fmt::Display) -> Message {
    Message::Text(
        json!({"type": "error", "code": code, "message": message.to_string()})
            .to_string()
            .into(),
    )
}

fn telemetry_json(
    st: &RobotState,
    me: ClientId,
    pad: &crate::input::gamepad::PadStatus,
) -> serde_json::Value {
    json!({
            "type": "telemetry",
            "t": st.t,
            "robot_t": st.robot_t,
            "pose": st.pose,
            "twist": st.twist,
            "cmd": st.cmd,
            "cmd_source": st.cmd_source,
            "cmd_requested": st.cmd_requested,
            "cmd_seq": st.cmd_seq,
            "cmd_operator": st.cmd_operator,
            "robot_cmd_seq": st.robot_cmd_seq,
            "track_mps": st.track_mps,
            "mode": st.mode,
            "age_ms": (st.age_ms != u64::MAX).then_some(st.age_ms),
            "link": st.link,
            "rtt_ms": st.rtt_ms,
            "connections": st.connections,
            "link_error": st.link_error,
            "pose_jumps": st.pose_jumps,
            "pose_jump": st.pose_jump,
            "battery": st.extras.battery,
            "imu": st.extras.imu,
            "controller": st.controller,
            "you_control": st.controller == Some(me),
            "estop": st.estop,
            "gamepad": pad,
    })
}

fn control_json(st: &RobotState, me: ClientId) -> Value {
    let role = if st.controller == Some(me) {
        "controller"
    } else {
        "viewer"
    };
    json!({"type": "control", "controller": st.controller, "you": st.controller == Some(me), "role": role, "estop": st.estop, "reason": st.control_note})
}

/// What changed in the robot's state since the last look, as the messages a dashboard gets
/// (and the recording keeps): `control` and `mode` when they change, `plan` when it does,
/// `telemetry` per new publication, `adrc` and `terrain_class` on `periodic` looks (and the
/// terrain class also when its label or window changes). One diff serves the websocket
/// sessions and the recorder, so a recording holds what dashboards saw.
struct StateDiff {
    seq: u64,
    control: Option<(Option<ClientId>, bool)>,
    mode: Option<crate::runtime::Mode>,
    plan: u64,
    terrain: Option<(Option<String>, crate::classify::WindowState)>,
}

impl StateDiff {
    fn new() -> Self {
        Self {
            seq: 0,
            control: None,
            mode: None,
            plan: u64::MAX,
            terrain: None,
        }
    }

    /// `(topic, message)` pairs for `st`, as client `me` sees it (0: nobody's view).
    fn messages(
        &mut self,
        st: &RobotState,
        me: ClientId,
        pad: &tokio::sync::watch::Receiver<crate::input::gamepad::PadStatus>,
        periodic: bool,
    ) -> Vec<(&'static str, Value)> {
        let mut out = Vec::new();
        if self.control != Some((st.controller, st.estop)) {
            self.control = Some((st.controller, st.estop));
            out.push(("/control", control_json(st, me)));
        }
        if self.mode != Some(st.mode) {
            self.mode = Some(st.mode);
            out.push(("/mode", json!({"type": "mode", "mode": st.mode})));
        }
        if periodic {
            let mut v = serde_json::to_value(st.slip).unwrap_or_default();
            v["type"] = "adrc".into();
            out.push(("/adrc", v));
        }
        if let Some(tc) = st.terrain.as_deref() {
            let key = (tc.label.clone(), tc.window);
            if periodic || self.terrain.as_ref() != Some(&key) {
                self.terrain = Some(key);
                let mut v = serde_json::to_value(tc).unwrap_or_default();
                v["type"] = "terrain_class".into();
                out.push(("/terrain_class", v));
            }
        }
        if st.plan.seq != self.plan {
            self.plan = st.plan.seq;
            let mut v = serde_json::to_value(&*st.plan).unwrap_or_default();
            v["type"] = "plan".into();
            out.push(("/plan", v));
        }
        if st.seq != self.seq {
            self.seq = st.seq;
            out.push(("/telemetry", telemetry_json(st, me, &pad.borrow())));
        }
        out
    }
}

/// The `prediction` and `alert` messages for the latest prediction; with none (no live
/// robot state), an `unknown` prediction with no path, so nothing stale stays on screen.
fn prediction_messages(p: Option<&LivePrediction>) -> (Message, Message) {
    let (v, a) = prediction_json(p);
    (
        Message::Text(v.to_string().into()),
        Message::Text(a.to_string().into()),
    )
}

fn prediction_json(p: Option<&LivePrediction>) -> (serde_json::Value, serde_json::Value) {
    match p {
        Some(p) => {
            let mut v = serde_json::to_value(p).unwrap_or_else(|_| json!({}));
            v["type"] = "prediction".into();
            let mut a = serde_json::to_value(p.alert).unwrap_or_else(|_| json!({}));
            a["type"] = "alert".into();
            a["t"] = p.t.into();
            (v, a)
        }
        None => (
            json!({"type": "prediction", "verdict": "unknown", "failure": null, "trajectory": [], "suggestion": null}),
            json!({"type": "alert", "level": 0.0, "kind": "unknown", "time_to_failure": null}),
        ),
    }
}

/// Records what the server produces to MCAP, as a dashboard would see it: telemetry (and
/// the pose as Foxglove's PoseInFrame), predictions and alerts, plans, ADRC estimates,
/// terrain classes, who is in control. Runs until `shutdown`; off the control path (the
/// recorder's queue never blocks).
pub async fn record_loop(
    mut state_rx: tokio::sync::watch::Receiver<RobotState>,
    mut predictions: tokio::sync::watch::Receiver<Option<std::sync::Arc<LivePrediction>>>,
    pad_rx: tokio::sync::watch::Receiver<crate::input::gamepad::PadStatus>,
    recorder: crate::record::Recorder,
    started_ns: u64,
    mut shutdown: tokio::sync::watch::Receiver<bool>,
) {
    let publish = |t: f64| started_ns + (t.max(0.0) * 1e9) as u64;
    let mut diff = StateDiff::new();
    let mut last_slow = tokio::time::Instant::now();
    loop {
        tokio::select! {
            // Every publication of the robot's state (each measurement, each command).
            r = state_rx.changed() => {
                if r.is_err() { break; }
                let st = state_rx.borrow_and_update().clone();
                let at = publish(st.t);
                let slow = last_slow.elapsed() >= Duration::from_millis(200);
                if slow {
                    last_slow = tokio::time::Instant::now();
                }
                for (topic, v) in diff.messages(&st, 0, &pad_rx, slow) {
                    recorder.record(topic, at, &v);
                    if topic == "/telemetry" {
                        recorder.record("/pose", at, &crate::record::pose_in_frame(at, &st.pose));
                    }
                }
            }
            r = predictions.changed() => {
                if r.is_err() { break; }
                let latest = predictions.borrow_and_update().clone();
                let at = publish(latest.as_ref().map_or(0.0, |p| p.t));
                let (p, a) = prediction_json(latest.as_deref());
                recorder.record("/prediction", at, &p);
                recorder.record("/alert", at, &a);
            }
            _ = shutdown.changed() => break,
        }
    }
}

/// Compares in time that depends on the length only, not on where the bytes differ.
fn peer_ip(s: &ApiState, me: ClientId) -> std::net::IpAddr {
    s.peers
        .lock()
        .map(|p| p.get(&me).copied())
        .ok()
        .flatten()
        .unwrap_or(std::net::IpAddr::from([0, 0, 0, 0]))
}

async fn session(socket: WebSocket, peer: SocketAddr, s: ApiState) {
    let me = NEXT_CLIENT.fetch_add(1, Ordering::Relaxed);
    if let Ok(mut p) = s.peers.lock() {
        p.insert(me, peer.ip());
    }
    let loopback = peer.ip().is_loopback();
    tracing::info!(client = me, %peer, "dashboard connected");
    let (mut sink, mut stream) = socket.split();
    let (out_tx, mut out_rx) = mpsc::channel::<Message>(64);

    let hello = {
        let st = s.control.state().borrow().clone();
        json!({
            "type": "hello",
            "protocol": PROTOCOL_VERSION,
            "server": concat!("tracksight ", env!("CARGO_PKG_VERSION")),
            "client_id": me,
            "role": "viewer",
            "controller": st.controller,
            "needs_token": !loopback || s.token_on_loopback,
            "deadman_ms": s.deadman_ms,
            "robot": *s.robot,
            "terrain": {"name": s.terrain.name, "bounds": s.terrain.bounds(), "resolution": s.terrain.resolution},
            "recording": s.recording.status(),
            "bridge": s.bridge,
        })
    };

    let mut state_rx = s.control.state();
    let mut predictions = s.predictions.clone();
    let pad_rx = s.pad_status.clone();
    let mut shutdown = s.shutdown.clone();
    let recording = s.recording.clone();
    let camera = s.camera.clone();
    let sender = tokio::spawn(async move {
        if sink
            .send(Message::Text(hello.to_string().into()))
            .await
            .is_err()
        {
            return;
        }
        let mut tick = tokio::time::interval(TELEMETRY_PERIOD);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut ping = tokio::time::interval(PING_PERIOD);
        ping.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut diff = StateDiff::new();
        let mut adrc_tick = 0u64;
        let mut last_recording = recording.generation();
        let mut last_frame = 0u64;
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    let st = state_rx.borrow_and_update().clone();
                    adrc_tick += 1;
                    // camera: a note per new frame; the page fetches /api/camera.jpg.
                    let frame = camera.borrow().as_ref().map(|f| (f.seq, f.at.elapsed().as_millis() as u64));
                    if let Some((seq, age_ms)) = frame.filter(|f| f.0 != last_frame) {
                        last_frame = seq;
                        if sink.send(Message::Text(json!({"type": "camera", "seq": seq, "age_ms": age_ms}).to_string().into())).await.is_err() { break; }
                    }
                    // recording: once a second while on, and at once when it starts or stops.
                    let generation = recording.generation();
                    if generation != last_recording || (adrc_tick % 30 == 0 && recording.recorder().is_some()) {
                        last_recording = generation;
                        if sink.send(Message::Text(recording.status().to_string().into())).await.is_err() { break; }
                    }
                    let mut failed = false;
                    for (topic, v) in diff.messages(&st, me, &pad_rx, adrc_tick % 6 == 0) {
                        // `mode` is in telemetry already; it is recorded for other tools.
                        if topic != "/mode" && sink.send(Message::Text(v.to_string().into())).await.is_err() {
                            failed = true;
                            break;
                        }
                    }
                    if failed { break; }
                }
                _ = ping.tick() => {
                    if sink.send(Message::Ping(Default::default())).await.is_err() { break; }
                }
                r = predictions.changed() => {
                    if r.is_err() { continue; }
                    let latest = predictions.borrow_and_update().clone();
                    let (p, a) = prediction_messages(latest.as_deref());
                    if sink.send(p).await.is_err() || sink.send(a).await.is_err() { break; }
                }
                msg = out_rx.recv() => match msg {
                    Some(m) => {
                        let closing = matches!(m, Message::Close(_));
                        if sink.send(m).await.is_err() || closing { break; }
                    }
                    None => break,
                },
                _ = shutdown.changed() => {
                    let _ = sink.send(Message::Close(Some(CloseFrame { code: 1001, reason: Utf8Bytes::from_static("server shutting down") }))).await;
                    break;
                }
            }
        }
    });

    let mut heard = tokio::time::Instant::now();
    let mut lapsed = false;
    let mut dropped = crate::lograte::LogEvery::new(Duration::from_secs(10));
    loop {
        let deadline = heard + if lapsed { CLOSE_SILENT_AFTER } else { LIVENESS };
        let msg = tokio::select! {
            m = stream.next() => m,
            _ = tokio::time::sleep_until(deadline) => {
                if lapsed {
                    tracing::warn!(client = me, silent_s = CLOSE_SILENT_AFTER.as_secs(), "dashboard silent: closing its session");
                    let _ = out_tx.try_send(Message::Close(Some(CloseFrame {
                        code: CLOSE_POLICY,
                        reason: Utf8Bytes::from_static("no sign of life"),
                    })));
                    break;
                }
                lapsed = true;
                s.control.lapsed(me, true).await;
                continue;
            }
        };
        let Some(msg) = msg else { break };
        heard = tokio::time::Instant::now();
        if lapsed {
            lapsed = false;
            s.control.lapsed(me, false).await;
        }
        let reply = match msg {
            Ok(Message::Text(text)) => handle_text(&s, me, &out_tx, text.as_str()).await,
            Ok(Message::Binary(_)) => Some(error(
                "bad_message",
                "binary frames are not part of the protocol: send JSON text",
            )),
            Ok(Message::Close(_)) => break,
            Ok(_) => None, // ping and pong: axum answers pings itself
            Err(e) => {
                let text = e.to_string().to_lowercase();
                let too_big = text.contains("too long") || text.contains("capacity");
                let not_utf8 = text.contains("utf-8") || text.contains("utf8");
                tracing::info!(client = me, error = %e, "websocket read failed");
                let close = if too_big {
                    Some((CLOSE_TOO_BIG, "message too big"))
                } else if not_utf8 {
                    Some((CLOSE_BAD_DATA, "text frames must be UTF-8"))
                } else {
                    None
                };
                if let Some((code, reason)) = close {
                    let _ = out_tx.try_send(Message::Close(Some(CloseFrame {
                        code,
                        reason: Utf8Bytes::from_static(reason),
                    })));
                }
                break;
            }
        };
        if let Some(m) = reply {
            if let (Some(r), Message::Text(t)) = (s.recording.recorder(), &m) {
                if let Ok(mut v) = serde_json::from_str::<serde_json::Value>(t.as_str()) {
                    if v["type"] == "error" {
                        v["client"] = me.into();
                        r.record("/error", crate::record::now_ns(), &v);
                    }
                }
            }
            // A client that does not read its replies does not get to block us, nor to
            // flood the log: one line, then one per 10 s with the count.
            if out_tx.try_send(m).is_err() {
                if let Some(n) = dropped.note(std::time::Instant::now()) {
                    tracing::warn!(client = me, %peer, dropped = n, "dashboard is not reading its replies; replies dropped");
                }
            }
        }
    }
    s.control.gone(me).await;
    if let Ok(mut p) = s.peers.lock() {
        p.remove(&me);
    }
    drop(out_tx);
    // A half-open peer does not drain what we send: the sender may be stuck writing.
    let abort = sender.abort_handle();
    if tokio::time::timeout(Duration::from_secs(1), sender)
        .await
        .is_err()
    {
        abort.abort();
    }
    tracing::info!(client = me, "dashboard disconnected");
}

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
fn later(out: &mpsc::Sender<Message>, delay: Duration, m: Message) -> Option<Message> {
    if delay.is_zero() {
        return Some(m);
    }
    let out = out.clone();
    tokio::spawn(async move {
        tokio::time::sleep(delay).await;
        let _ = out.try_send(m);
    });
    None
}

/// Checks one text message and acts on it; returns the reply, if any (`out` carries
/// replies that come later).
async fn handle_text(
    s: &ApiState,
    me: ClientId,
    out: &mpsc::Sender<Message>,
    text: &str,
) -> Option<Message> {
    if text.len() > MAX_TEXT_BYTES {
        return Some(error(
            "too_large",
            format!(
                "message of {} bytes is over the {MAX_TEXT_BYTES}-byte limit",
                text.len()
            ),
        ));
    }
    let mut value: Value = match serde_json::from_str(text) {
        Ok(v) => v,
        Err(e) => return Some(error("bad_json", format!("not JSON: {e}"))),
    };
    let Some(obj) = value.as_object_mut() else {
        return Some(error(
            "bad_message",
            "expected a JSON object with a \"type\" field",
        ));
    };
    let kind = match obj.remove("type") {
        Some(Value::String(k)) => k,
        _ => {
            return Some(error(
                "bad_message",
                format!("missing \"type\" (one of {KNOWN_TYPES})"),
            ))
        }
    };
    fn fields<T: for<'de> Deserialize<'de>>(kind: &str, v: Value) -> Result<T, Message> {
        serde_json::from_value(v).map_err(|e| error("bad_field", format!("{kind}: {e}")))
    }
    let result: Result<(), ControlError> = match kind.as_str() {
        "cmd" => {
            let m: CmdMsg = match fields("cmd", value) {
                Ok(m) => m,
                Err(e) => return Some(e),
            };
            if !(m.v.is_finite() && m.w.is_finite()) {
                return Some(error(
                    "bad_field",
                    "cmd: v and w must be finite numbers (m/s, rad/s)",
                ));
            }
            if let Some(e) = absurd(Twist::new(m.v, m.w), &s.robot.limits) {
                return Some(error("bad_field", format!("cmd: {e}")));
            }
            if let Some(r) = s.recording.recorder() {
                r.record(
                    "/cmd",
                    crate::record::now_ns(),
                    &json!({"type": "cmd", "source": format!("client {me}"), "v": m.v, "w": m.w, "seq": m.seq}),
                );
            }
            s.control.cmd(me, Twist::new(m.v, m.w), m.seq).await
        }
        "take_control" => {
            let m: TakeControlMsg = match fields("take_control", value) {
                Ok(m) => m,
                Err(e) => return Some(e),
            };
            let ip = peer_ip(s, me);
            match super::auth::verdict(
                s,
                ip,
                m.token.as_deref(),
                super::auth::Need::Control,
                "take_control",
            ) {
                Ok(()) => s.control.take_control(me, true).await,
                Err(r) => return later(out, r.delay, error(r.error.code, r.error.message)),
            }
        }
        "estop_reset" => {
            let m: EstopResetMsg = match fields("estop_reset", value) {
                Ok(m) => m,
                Err(e) => return Some(e),
            };
            // Who may clear the latch when nobody is in control: who could take control.
            let ip = peer_ip(s, me);
            let authorized = super::auth::exempt(s, ip, super::auth::Need::Control)
                || match m.token.as_deref() {
                    Some(t) => {
                        match super::auth::verdict(
                            s,
                            ip,
                            Some(t),
                            super::auth::Need::Control,
                            "estop_reset",
                        ) {
                            Ok(()) => true,
                            Err(r) => {
                                return later(out, r.delay, error(r.error.code, r.error.message))
                            }
                        }
                    }
                    None => false,
                };
            s.control.estop_reset(me, authorized).await
        }
        "release_control" | "estop" | "cancel_goal" => {
            if let Err(e) = fields::<Empty>(&kind, value) {
                return Some(e);
            }
            match kind.as_str() {
                "release_control" => s.control.release_control(me).await,
                "estop" => s.control.estop(me).await,
                _ => s.control.cancel_goal(me).await,
            }
        }
        "adrc" => {
            let m: AdrcMsg = match fields::<AdrcMsg>("adrc", value) {
                Ok(m) => m,
                Err(e) => return Some(e),
            };
            s.control.set_adrc(me, m.enabled).await
        }
        "goal" => {
            let m: GoalMsg = match fields::<GoalMsg>("goal", value) {
                Ok(m) => m,
                Err(e) => return Some(e),
            };
            if !(m.x.is_finite() && m.y.is_finite()) {
                return Some(error(
                    "bad_field",
                    "goal: x and y must be finite numbers (m)",
                ));
            }
            if !s.terrain.contains(m.x, m.y) {
                let b = s.terrain.bounds();
                return Some(error(
                    "bad_field",
                    format!(
                        "goal ({:.2}, {:.2}) is off the terrain (x {:.2}..{:.2}, y {:.2}..{:.2})",
                        m.x, m.y, b[0], b[2], b[1], b[3]
                    ),
                ));
            }
            s.control.goal(me, [m.x, m.y]).await
        }
        "record" => {
            let m: RecordMsg = match fields("record", value) {
                Ok(m) => m,
                Err(e) => return Some(e),
            };
            if s.control.state().borrow().controller != Some(me) {
                return Some(error(
                    "not_in_control",
                    "record: take control first (recording writes files on the server)",
                ));
            }
            if m.on {
                if let Err(e) = s.recording.start() {
                    tracing::warn!(error = %e, "cannot start recording");
                    return Some(error("record_failed", e));
                }
            } else {
                // Finishing the file takes a while: the session keeps reading meanwhile.
                let (recording, out) = (s.recording.clone(), out.clone());
                tokio::spawn(async move {
                    recording.stop().await;
                    let _ = out.try_send(Message::Text(recording.status().to_string().into()));
                });
                return None;
            }
            return Some(Message::Text(s.recording.status().to_string().into()));
        }
        "mode" => {
            let m: ModeMsg = match fields("mode", value) {
                Ok(m) => m,
                Err(e) => return Some(e),
            };
            match m.mode.as_str() {
                "manual" => s.control.set_mode(me, crate::runtime::Mode::Manual).await,
                "assist" => s.control.set_mode(me, crate::runtime::Mode::Assist).await,
                "auto" => s.control.set_mode(me, crate::runtime::Mode::Auto).await,
                other => {
                    return Some(error(
                        "bad_field",
                        format!("mode: {other:?} is not one of manual, assist, auto"),
                    ))
                }
            }
        }
        other => {
            return Some(error(
                "unknown_type",
                format!("unknown message type {other:?} (expected one of {KNOWN_TYPES})"),
            ))
        }
    };
    result.err().map(|e| error(e.code(), e))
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
