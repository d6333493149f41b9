//! `tracksight replay FILE`: the dashboard served from a recording. Each websocket session
//! gets its own player: the recorded messages in the file's order at their recorded pace
//! (times `speed`), with play, pause, seek and speed from the dashboard's replay bar.
//! Nothing is sent to any robot: there is none; driving messages get a `replay` error.

use super::Log;
use crate::protocol::replay::{
    self, ReplayClientMsg, ReplayHello, ReplayInfo, ReplayServerMsg, ReplayStatus,
};
use crate::protocol::{Greeting, TerrainInfo};
use crate::runtime::ClientId;
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, State};
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use futures_util::{SinkExt, StreamExt};
use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use tokio::sync::watch;
use tokio::time::{Duration, Instant};

/// How a replay starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayParams {
    /// Playback speed, 1 = as recorded.
    pub speed: f64,
    /// Start paused at the beginning.
    pub paused: bool,
}

impl Default for ReplayParams {
    fn default() -> Self {
        Self {
            speed: 1.0,
            paused: false,
        }
    }
}

/// Slowest and fastest playback.
pub const SPEED_RANGE: (f64, f64) = (0.05, 64.0);
/// Replay status messages per second while playing.
const STATUS_PERIOD: Duration = Duration::from_millis(250);

#[derive(Clone)]
struct ReplayState {
    log: Arc<Log>,
    terrain_json: Arc<str>,
    params: ReplayParams,
    shutdown: watch::Receiver<bool>,
    clients: Arc<AtomicU64>,
}

/// One session's position in the recording.
#[derive(Debug, Clone)]
pub struct Player {
    log: Arc<Log>,
    /// Next message to send.
    cursor: usize,
    playing: bool,
    speed: f64,
    /// At `anchor_at` the playhead was at log time `anchor_ns`.
    anchor_at: Instant,
    anchor_ns: u64,
}

impl Player {
    pub fn new(log: Arc<Log>, params: ReplayParams, now: Instant) -> Self {
        let anchor_ns = log.start_ns();
        Self {
            log,
            cursor: 0,
            playing: !params.paused,
            speed: params.speed.clamp(SPEED_RANGE.0, SPEED_RANGE.1),
            anchor_at: now,
            anchor_ns,
        }
    }

    /// The playhead's log time (ns).
    pub fn position_ns(&self, now: Instant) -> u64 {
        if self.playing {
            let run = now.saturating_duration_since(self.anchor_at).as_secs_f64() * self.speed;
            // Log times come from the file: never overflow on a strange one.
            self.anchor_ns.saturating_add((run * 1e9) as u64)
        } else {
            self.anchor_ns
        }
    }

    fn reanchor(&mut self, now: Instant) {
        self.anchor_ns = self.position_ns(now);
        self.anchor_at = now;
    }

    /// When the next message is due, while playing.
    pub fn next_due(&self) -> Option<Instant> {
        if !self.playing {
            return None;
        }
        let m = self.log.messages.get(self.cursor)?;
        let ahead = m.log_ns.saturating_sub(self.anchor_ns) as f64 * 1e-9 / self.speed;
        Some(self.anchor_at + Duration::from_secs_f64(ahead))
    }

    /// The next message; the playhead stops at the end.
    pub fn advance(&mut self, now: Instant) -> Option<Arc<str>> {
        let m = self.log.messages.get(self.cursor)?;
        let (text, log_ns) = (m.text.clone(), m.log_ns);
        self.cursor += 1;
        if self.cursor == self.log.messages.len() {
            self.reanchor(now);
            self.anchor_ns = self.anchor_ns.max(log_ns);
            self.playing = false;
        }
        Some(text)
    }

    pub fn set_playing(&mut self, playing: bool, now: Instant) {
        self.reanchor(now);
        // Play at the end starts over.
        if playing && self.cursor >= self.log.messages.len() {
            self.cursor = 0;
            self.anchor_ns = self.log.start_ns();
        }
        self.playing = playing;
    }

    pub fn set_speed(&mut self, speed: f64, now: Instant) {
        self.reanchor(now);
        self.speed = speed.clamp(SPEED_RANGE.0, SPEED_RANGE.1);
    }

    /// Moves the playhead to `t_s` seconds from the start; returns the latest message of
    /// each state topic before it (not commands or errors, which are events), in order, so
    /// the dashboard shows the state at that moment; a topic with none before it (a seek to
    /// the start) gets its first message of the next second instead.
    pub fn seek(&mut self, t_s: f64, now: Instant) -> Vec<Arc<str>> {
        let t = t_s.clamp(0.0, self.log.duration_s());
        let target = self.log.start_ns().saturating_add((t * 1e9) as u64);
        let msgs = &self.log.messages;
        self.cursor = msgs.partition_point(|m| m.log_ns < target);
        self.anchor_ns = target;
        self.anchor_at = now;
        let mut seen = std::collections::HashSet::new();
        let mut latest = Vec::new();
        for m in msgs[..self.cursor].iter().rev() {
            if m.topic == "/cmd" || m.topic == "/error" || !seen.insert(m.topic.as_str()) {
                continue;
            }
            latest.push(m.text.clone());
            if seen.len() == crate::record::topics().len() {
                break;
            }
        }
        latest.reverse();
        let soon = target.saturating_add(1_000_000_000);
        for m in msgs[self.cursor..].iter().take_while(|m| m.log_ns <= soon) {
            if m.topic == "/cmd" || m.topic == "/error" || !seen.insert(m.topic.as_str()) {
                continue;
            }
            latest.push(m.text.clone());
        }
        latest
    }

    /// The `replay` status message.
    pub fn status(&self, now: Instant) -> ReplayServerMsg {
        let start = self.log.start_ns();
        ReplayServerMsg::Replay(ReplayStatus {
            file: self.log.source.clone(),
            playing: self.playing,
            speed: self.speed,
            t: self.position_ns(now).saturating_sub(start) as f64 * 1e-9,
            duration: self.log.duration_s(),
            index: self.cursor,
            messages: self.log.messages.len(),
            cut: self.log.cut,
        })
    }
}

fn error(code: &str, message: impl std::fmt::Display) -> Message {
    text(&ReplayServerMsg::error(code, message))
}

fn text(m: &ReplayServerMsg) -> Message {
    Message::Text(m.to_text().into())
}

/// Acts on one message from the dashboard; returns what to send back.
fn handle(player: &mut Player, raw: &str, now: Instant) -> Vec<Message> {
    if raw.len() > crate::protocol::MAX_TEXT_BYTES {
        return vec![error("too_large", "message over the 16 KiB limit")];
    }
    let (play, seek, speed) = match replay::decode(raw, &player.log.source) {
        Ok(ReplayClientMsg::Replay { play, seek, speed }) => (play, seek, speed),
        Err(e) => return vec![error(e.code, e.message)],
    };
    if let Some(s) = speed {
        if !(s.is_finite() && s >= SPEED_RANGE.0 && s <= SPEED_RANGE.1) {
            return vec![error(
                "bad_field",
                format!(
                    "replay: speed {s} is outside {}..{}",
                    SPEED_RANGE.0, SPEED_RANGE.1
                ),
            )];
        }
    }
    if seek.is_some_and(|t| !t.is_finite()) {
        return vec![error(
            "bad_field",
            "replay: seek must be a finite number of seconds",
        )];
    }
    let mut out = Vec::new();
    if let Some(s) = speed {
        player.set_speed(s, now);
    }
    if let Some(t) = seek {
        out.extend(
            player
                .seek(t, now)
                .into_iter()
                .map(|t| Message::Text(t.as_ref().into())),
        );
    }
    if let Some(p) = play {
        player.set_playing(p, now);
    }
    out.push(text(&player.status(now)));
    out
}

async fn upgrade(ws: WebSocketUpgrade, State(s): State<ReplayState>) -> Response {
    ws.max_message_size(1 << 20)
        .on_upgrade(move |socket| session(socket, s))
}

async fn session(socket: WebSocket, s: ReplayState) {
    let me = s.clients.fetch_add(1, Ordering::Relaxed) + 1;
    let (mut sink, mut stream) = socket.split();
    let log = s.log.clone();
    let hello = ReplayServerMsg::Hello(Box::new(ReplayHello {
        greeting: Greeting::viewer(ClientId(me), None, false, 0),
        robot: log.robot.clone(),
        terrain: TerrainInfo {
            name: log.terrain.name.clone(),
            bounds: log.terrain.bounds(),
            resolution: log.terrain.resolution,
        },
        replay: ReplayInfo {
            file: log.source.clone(),
            duration: log.duration_s(),
            messages: log.messages.len(),
            cut: log.cut,
        },
    }));
    let mut player = Player::new(log, s.params, Instant::now());
    if sink.send(text(&hello)).await.is_err()
        || sink
            .send(text(&player.status(Instant::now())))
            .await
            .is_err()
    {
        return;
    }
    // Paused at the start: show the state there.
    if s.params.paused {
        for m in player.seek(0.0, Instant::now()) {
            if sink.send(Message::Text(m.as_ref().into())).await.is_err() {
                return;
            }
        }
    }
    let mut shutdown = s.shutdown.clone();
    let mut status = tokio::time::interval(STATUS_PERIOD);
    status.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let far = Instant::now() + Duration::from_secs(86_400 * 365);
    loop {
        let due = player.next_due();
        tokio::select! {
            _ = tokio::time::sleep_until(due.unwrap_or(far)), if due.is_some() => {
                let now = Instant::now();
                if let Some(m) = player.advance(now) {
                    if sink.send(Message::Text(m.as_ref().into())).await.is_err() { break; }
                }
                if player.next_due().is_none() && sink.send(text(&player.status(now))).await.is_err() {
                    break;
                }
            }
            _ = status.tick(), if player.playing => {
                if sink.send(text(&player.status(Instant::now()))).await.is_err() { break; }
            }
            msg = stream.next() => match msg {
                Some(Ok(Message::Text(t))) => {
                    for reply in handle(&mut player, t.as_str(), Instant::now()) {
                        if sink.send(reply).await.is_err() { return; }
                    }
                }
                Some(Ok(Message::Binary(_))) => {
                    if sink.send(error("bad_message", "binary frames are not part of the protocol: send JSON text")).await.is_err() { break; }
                }
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                Some(Ok(_)) => {}
            },
            _ = shutdown.changed() => {
                // The client may be gone already: the session ends either way.
                sink.send(Message::Close(Some(CloseFrame { code: 1001, reason: Utf8Bytes::from_static("server shutting down") }))).await.ok();
                break;
            }
        }
    }
}

async fn health(State(s): State<ReplayState>) -> Json<serde_json::Value> {
    Json(serde_json::json!({
        "status": "ok",
        "mode": "replay",
        "version": env!("CARGO_PKG_VERSION"),
        "file": s.log.source,
        "duration_s": s.log.duration_s(),
        "messages": s.log.messages.len(),
        "terrain": s.log.terrain.name,
        "robot": s.log.robot["name"],
    }))
}

async fn terrain(State(s): State<ReplayState>) -> Response {
    (
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        s.terrain_json.to_string(),
    )
        .into_response()
}

/// The replay's router: the dashboard, `/api/health`, `/api/terrain`, `/api/robot`, `/ws`.
pub fn router(log: Arc<Log>, params: ReplayParams, shutdown: watch::Receiver<bool>) -> Router {
    let terrain_json = crate::api::terrain_document(&log.terrain)
        .to_string()
        .into();
    let state = ReplayState {
        log,
        terrain_json,
        params,
        shutdown,
        clients: Arc::new(AtomicU64::new(0)),
    };
    Router::new()
        .route(
            "/",
            get(|| async { crate::api::serve_embedded("index.html") }),
        )
        .route("/api/health", get(health))
        .route("/api/terrain", get(terrain))
        .route(
            "/api/robot",
            get(|State(s): State<ReplayState>| async move { Json(s.log.robot.clone()) }),
        )
        .route("/ws", get(upgrade))
        .route(
            "/{*file}",
            get(|Path(file): Path<String>| async move { crate::api::serve_embedded(&file) }),
        )
        .with_state(state)
}

/// Serves the replay on `listener` until `shutdown` completes.
pub async fn run(
    log: Arc<Log>,
    params: ReplayParams,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let (stop_tx, stop_rx) = watch::channel(false);
    let app = router(log, params, stop_rx.clone());
    let mut stop = stop_rx;
    let trigger = tokio::spawn(async move {
        shutdown.await;
        // Fails only if every receiver is gone, the server with them: nothing to stop.
        stop_tx.send(true).ok();
    });
    let listener = axum::serve::ListenerExt::tap_io(listener, |tcp| {
        // Only latency: a socket that refuses it still works.
        tcp.set_nodelay(true).ok();
    });
    let served = axum::serve(listener, app)
        .with_graceful_shutdown(async move {
            // An error is the trigger gone (its sender dropped): stop either way.
            stop.changed().await.ok();
        })
        .await;
    trigger.abort();
    Ok(served?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t_of(m: ReplayServerMsg) -> f64 {
        match m {
            ReplayServerMsg::Replay(s) => s.t,
            other => panic!("not a status: {other:?}"),
        }
    }
    use crate::replay::Recorded;

    fn log(times_ms: &[u64]) -> Arc<Log> {
        let topics = ["/telemetry", "/prediction", "/cmd"];
        Arc::new(Log {
            source: "test.mcap".into(),
            messages: times_ms
                .iter()
                .enumerate()
                .map(|(k, t)| Recorded {
                    log_ns: 1_000_000_000 + t * 1_000_000,
                    topic: topics[k % 3].into(),
                    text: format!("{{\"k\": {k}}}").into(),
                })
                .collect(),
            terrain: crate::terrain::Terrain::flat("flat", 4.0, 0.5, 0.8),
            robot: serde_json::json!({}),
            cut: false,
        })
    }

    #[test]
    fn messages_fall_due_at_their_recorded_pace_times_the_speed() {
        let t0 = Instant::now();
        let mut p = Player::new(
            log(&[0, 100, 300, 600]),
            ReplayParams {
                speed: 2.0,
                paused: false,
            },
            t0,
        );
        let mut dues = Vec::new();
        while let Some(d) = p.next_due() {
            dues.push(d.duration_since(t0).as_millis());
            p.advance(d);
        }
        assert_eq!(dues, vec![0, 50, 150, 300]);
        assert!(!p.playing, "stops at the end");
        assert!((t_of(p.status(t0)) - 0.6).abs() < 1e-9);
    }

    #[test]
    fn pause_seek_and_speed_move_the_playhead() {
        let t0 = Instant::now();
        let mut p = Player::new(
            log(&[0, 100, 200, 300, 400, 500]),
            ReplayParams::default(),
            t0,
        );
        p.set_playing(false, t0 + Duration::from_millis(150));
        assert_eq!(p.next_due(), None);
        let at = t_of(p.status(t0 + Duration::from_secs(9)));
        assert!((at - 0.15).abs() < 1e-6, "paused at 0.15 s, not {at}");
        // Seek to 0.35 s: the latest of each state topic before it, not the command.
        let snapshot = p.seek(0.35, t0);
        let got: Vec<&str> = snapshot.iter().map(|s| s.as_ref()).collect();
        assert_eq!(got, vec!["{\"k\": 1}", "{\"k\": 3}"]);
        // At the start nothing came before: the first of each state topic stands in.
        let mut start = p.clone();
        let first = start.seek(0.0, t0);
        let got: Vec<&str> = first.iter().map(|s| s.as_ref()).collect();
        assert_eq!(got, vec!["{\"k\": 0}", "{\"k\": 1}"]);
        let now = t0 + Duration::from_secs(1);
        p.set_speed(4.0, now);
        p.set_playing(true, now);
        let due = p.next_due().unwrap();
        assert_eq!(
            due.duration_since(now).as_millis(),
            12,
            "(0.4 - 0.35) / 4 s"
        );
        let mut late = p.clone();
        // Play at the end starts over.
        while late.advance(now).is_some() {}
        late.set_playing(true, now);
        assert_eq!(late.cursor, 0);
    }

    #[test]
    fn driving_a_replay_is_refused_and_bad_controls_named() {
        let t0 = Instant::now();
        let mut p = Player::new(log(&[0, 100]), ReplayParams::default(), t0);
        let reply = |p: &mut Player, m: &str| match handle(p, m, t0).pop() {
            Some(Message::Text(t)) => serde_json::from_str::<serde_json::Value>(&t).unwrap(),
            _ => panic!("no reply"),
        };
        let r = reply(&mut p, r#"{"type": "cmd", "v": 1, "w": 0}"#);
        assert_eq!(r["code"], "replay", "{r}");
        let r = reply(&mut p, r#"{"type": "replay", "speed": 1000}"#);
        assert_eq!(r["code"], "bad_field", "{r}");
        let r = reply(&mut p, r#"{"type": "replay", "fast": true}"#);
        assert_eq!(r["code"], "bad_field", "{r}");
        let r = reply(&mut p, "nonsense");
        assert_eq!(r["code"], "bad_json", "{r}");
        let r = reply(&mut p, r#"{"type": "replay", "play": false, "speed": 0.5}"#);
        assert_eq!(r["type"], "replay");
        assert_eq!(r["playing"], false);
        assert_eq!(r["speed"], 0.5);
    }
}
