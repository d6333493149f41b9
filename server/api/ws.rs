//! One websocket session per dashboard or headless client: a send task (telemetry from the
//! `watch` at a fixed rate, control changes, replies) and the receive loop here, which checks
//! every message and turns it into a request to the control loop. A bad message gets an
//! `error` reply and changes nothing.

use super::fanout::StateDiff;
use super::handle::{frame, handle_text};
use super::ApiState;
use crate::protocol::{self, CameraNote, Greeting, Hello, ServerMsg, TerrainInfo};
use crate::runtime::ClientId;
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, State};
use axum::response::Response;
use futures_util::{SinkExt, StreamExt};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use tokio::sync::mpsc;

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

async fn session(socket: WebSocket, peer: SocketAddr, s: ApiState) {
    // Counted until the socket is closed: shutdown waits for the client's answer to our close.
    let _open = s.sockets.open();
    let me = ClientId(NEXT_CLIENT.fetch_add(1, Ordering::Relaxed));
    if let Ok(mut p) = s.peers.lock() {
        p.insert(me, peer.ip());
    }
    let loopback = peer.ip().is_loopback();
    tracing::info!(client = %me, %peer, "dashboard connected");
    let (mut sink, mut stream) = socket.split();
    let (out_tx, mut out_rx) = mpsc::channel::<Message>(64);

    let hello = {
        let st = s.control.state().borrow().clone();
        ServerMsg::Hello(Box::new(Hello {
            greeting: Greeting::viewer(
                me,
                st.controller,
                !loopback || s.token_on_loopback,
                s.deadman_ms,
            ),
            robot: (*s.robot).clone(),
            terrain: TerrainInfo {
                name: s.terrain.name.clone(),
                bounds: s.terrain.bounds(),
                resolution: s.terrain.resolution,
            },
            recording: s.recording.status(),
            bridge: s.bridge.into(),
            map: s.map_mode.as_str().into(),
            session: s.session.clone(),
        }))
    };

    let mut state_rx = s.control.state();
    let mut predictions = s.predictions.clone();
    let mut traversability = s.traversability.clone();
    let mut traversability_open = true;
    let pad_rx = s.pad_status.clone();
    let mut shutdown = s.shutdown.clone();
    let recording = s.recording.clone();
    let camera = s.camera.clone();
    // The live map: everything seen so far once, then the tiles that change.
    let live_map = s.map.clone();
    let map_started = s.started;
    let snapshot = move || {
        live_map.as_ref().and_then(|(m, _)| {
            let m = m.lock().ok()?;
            let t = map_started.elapsed().as_secs_f64();
            Some(ServerMsg::MapTiles(std::sync::Arc::new(
                crate::protocol::MapTiles::snapshot(&m, t, None),
            )))
        })
    };
    let mut tiles = s.map.as_ref().map(|(_, tx)| tx.subscribe());
    let mut mission = s.mission.as_ref().map(|m| m.status.clone());
    let mut pad_marks = Some(s.pad_marks.subscribe());
    let sender = tokio::spawn(async move {
        if sink.send(frame(&hello)).await.is_err() {
            return;
        }
        if let Some(m) = snapshot() {
            if sink.send(frame(&m)).await.is_err() {
                return;
            }
        }
        if let Some(m) = mission.as_mut() {
            let msg = ServerMsg::Mission(m.borrow_and_update().clone());
            if sink.send(frame(&msg)).await.is_err() {
                return;
            }
        }
        let mut tick = tokio::time::interval(TELEMETRY_PERIOD);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut ping = tokio::time::interval(PING_PERIOD);
        ping.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut diff = StateDiff::new();
        let mut adrc_tick = 0u64;
        let mut last_recording = recording.generation();
        // The newest frame announced (frames count up across the cameras).
        let mut last_frame = 0u64;
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    let st = state_rx.borrow_and_update().clone();
                    adrc_tick += 1;
                    // camera: a note per camera's new frame; the page fetches
                    // /api/camera.jpg?camera= for the one it shows.
                    let notes: Vec<CameraNote> = camera.borrow().iter().filter(|f| f.seq > last_frame).map(|f| CameraNote { seq: f.seq, age_ms: f.at.elapsed().as_millis() as u64, camera: f.camera.clone() }).collect();
                    let mut failed = false;
                    for note in notes {
                        last_frame = last_frame.max(note.seq);
                        if sink.send(frame(&ServerMsg::Camera(note))).await.is_err() { failed = true; break; }
                    }
                    if failed { break; }
                    // recording: once a second while on, and at once when it starts or stops.
                    let generation = recording.generation();
                    if generation != last_recording || (adrc_tick % 30 == 0 && recording.recorder().is_some()) {
                        last_recording = generation;
                        if sink.send(frame(&ServerMsg::Recording(recording.status()))).await.is_err() { break; }
                    }
                    let mut failed = false;
                    for (_, v) in diff.messages(&st, Some(me), &pad_rx, adrc_tick % 6 == 0) {
                        // `mode` carries why the mode changed, for the dashboard to announce.
                        if sink.send(frame(&v)).await.is_err() {
                            failed = true;
                            break;
                        }
                    }
                    if failed { break; }
                }
                _ = ping.tick() => {
                    if sink.send(Message::Ping(Default::default())).await.is_err() { break; }
                }
                r = async { match tiles.as_mut() { Some(t) => t.recv().await, None => std::future::pending().await } } => {
                    let m = match r {
                        Ok(m) => Some(ServerMsg::MapTiles(m)),
                        // Fell behind: everything again.
                        Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => snapshot(),
                        Err(tokio::sync::broadcast::error::RecvError::Closed) => { tiles = None; None }
                    };
                    if let Some(m) = m {
                        if sink.send(frame(&m)).await.is_err() { break; }
                    }
                }
                r = async { match pad_marks.as_mut() { Some(m) => m.recv().await, None => std::future::pending().await } } => {
                    use tokio::sync::broadcast::error::RecvError;
                    match r {
                        Ok(m) => if sink.send(frame(&ServerMsg::Mark((*m).clone()))).await.is_err() { break; },
                        Err(RecvError::Lagged(n)) => tracing::warn!(missed = n, "a dashboard missed the gamepad's marks"),
                        Err(RecvError::Closed) => pad_marks = None,
                    }
                }
                r = traversability.changed(), if traversability_open => {
                    if r.is_err() { traversability_open = false; continue; }
                    let Some(v) = traversability.borrow_and_update().clone() else { continue };
                    if sink.send(frame(&ServerMsg::Traversability(v))).await.is_err() { break; }
                }
                r = async { match mission.as_mut() { Some(m) => m.changed().await, None => std::future::pending().await } } => {
                    if r.is_err() { mission = None; continue; }
                    let Some(m) = mission.as_mut() else { continue };
                    let msg = ServerMsg::Mission(m.borrow_and_update().clone());
                    if sink.send(frame(&msg)).await.is_err() { break; }
                }
                r = predictions.changed() => {
                    if r.is_err() { continue; }
                    let latest = predictions.borrow_and_update().clone();
                    let (p, a) = protocol::prediction_messages(latest.as_ref());
                    if sink.send(frame(&p)).await.is_err() || sink.send(frame(&a)).await.is_err() { break; }
                }
                msg = out_rx.recv() => match msg {
                    Some(m) => {
                        let closing = matches!(m, Message::Close(_));
                        if sink.send(m).await.is_err() || closing { break; }
                    }
                    None => break,
                },
                _ = shutdown.changed() => {
                    // A client already gone cannot be told; the socket is dropped either way.
                    sink.send(Message::Close(Some(CloseFrame { code: 1001, reason: Utf8Bytes::from_static("server shutting down") }))).await.ok();
                    break;
                }
            }
        }
    });

    let closing = s.shutdown.clone();
    let mut heard = tokio::time::Instant::now();
    let mut lapsed = false;
    let mut dropped = crate::lograte::LogEvery::new(Duration::from_secs(10));
    loop {
        let deadline = heard + if lapsed { CLOSE_SILENT_AFTER } else { LIVENESS };
        let msg = tokio::select! {
            m = stream.next() => m,
            _ = tokio::time::sleep_until(deadline) => {
                if lapsed {
                    tracing::warn!(client = %me, silent_s = CLOSE_SILENT_AFTER.as_secs(), "dashboard silent: closing its session");
                    // Best effort: a full queue or a writer gone loses the reason, and the
                    // session ends below either way.
                    out_tx
                        .try_send(Message::Close(Some(CloseFrame {
                            code: CLOSE_POLICY,
                            reason: Utf8Bytes::from_static("no sign of life"),
                        })))
                        .ok();
                    break;
                }
                lapsed = true;
                s.control.lapsed(me, true).await;
                continue;
            }
        };
        let Some(msg) = msg else { break };
        if *closing.borrow() {
            // Shutting down: our close went; read (and discard) to the client's answer.
            if matches!(msg, Ok(Message::Close(_)) | Err(_)) {
                break;
            }
            continue;
        }
        heard = tokio::time::Instant::now();
        if lapsed {
            lapsed = false;
            s.control.lapsed(me, false).await;
        }
        let reply = match msg {
            Ok(Message::Text(text)) => handle_text(&s, me, &out_tx, text.as_str()).await,
            Ok(Message::Binary(_)) => Some(ServerMsg::error(
                "bad_message",
                "binary frames are not part of the protocol: send JSON text",
            )),
            Ok(Message::Close(_)) => break,
            Ok(_) => None, // ping and pong: axum answers pings itself
            Err(e) => {
                let text = e.to_string().to_lowercase();
                let too_big = text.contains("too long") || text.contains("capacity");
                let not_utf8 = text.contains("utf-8") || text.contains("utf8");
                tracing::info!(client = %me, error = %e, "websocket read failed");
                let close = if too_big {
                    Some((CLOSE_TOO_BIG, "message too big"))
                } else if not_utf8 {
                    Some((CLOSE_BAD_DATA, "text frames must be UTF-8"))
                } else {
                    None
                };
                if let Some((code, reason)) = close {
                    // Best effort, as above: the session ends either way.
                    out_tx
                        .try_send(Message::Close(Some(CloseFrame {
                            code,
                            reason: Utf8Bytes::from_static(reason),
                        })))
                        .ok();
                }
                break;
            }
        };
        if let Some(mut m) = reply {
            if let (Some(r), ServerMsg::Error(e)) = (s.recording.recorder(), &mut m) {
                e.client = Some(me);
                r.record("/error", crate::record::now_ns(), &m);
                if let ServerMsg::Error(e) = &mut m {
                    e.client = None;
                }
            }
            let m = frame(&m);
            // A client that does not read its replies does not get to block us, nor to
            // flood the log: one line, then one per 10 s with the count.
            // (A closed outbox is a session closing: nothing to say.)
            if let Err(mpsc::error::TrySendError::Full(_)) = out_tx.try_send(m) {
                if let Some(n) = dropped.note(std::time::Instant::now()) {
                    tracing::warn!(client = %me, %peer, dropped = n, "dashboard is not reading its replies; replies dropped");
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
    tracing::info!(client = %me, "dashboard disconnected");
}
