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

/// One client's session: the hello, the send task, the receive loop, and the goodbye.
async fn session(socket: WebSocket, peer: SocketAddr, s: ApiState) {
    // Counted until the socket is closed: shutdown waits for the client's answer to our close.
    let _open = s.sockets.open();
    let me = ClientId(NEXT_CLIENT.fetch_add(1, Ordering::Relaxed));
    if let Ok(mut p) = s.peers.lock() {
        p.insert(me, peer.ip());
    }
    let loopback = peer.ip().is_loopback();
    tracing::info!(client = %me, %peer, "dashboard connected");
    let (sink, stream) = socket.split();
    let (out_tx, out_rx) = mpsc::channel::<Message>(64);
    let hello = hello(&s, me, loopback);
    let sender = tokio::spawn(Outbound::new(&s, me, sink, out_rx).run(hello));

    let mut inbound = Inbound {
        s: &s,
        me,
        peer,
        out_tx: &out_tx,
        dropped: crate::lograte::LogEvery::new(Duration::from_secs(10)),
    };
    inbound.receive(stream).await;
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

/// The `hello` a new client `me` gets first.
fn hello(s: &ApiState, me: ClientId, loopback: bool) -> ServerMsg {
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
        world: s.world.clone(),
        session: s.session.clone(),
    }))
}

/// The client's socket went away while we wrote to it: the send task ends.
struct Gone;

/// The send task's side of a session: what it watches, and what it last sent.
struct Outbound {
    me: ClientId,
    sink: futures_util::stream::SplitSink<WebSocket, Message>,
    out_rx: mpsc::Receiver<Message>,
    state_rx: tokio::sync::watch::Receiver<crate::runtime::RobotState>,
    predictions: tokio::sync::watch::Receiver<
        Option<std::sync::Arc<crate::runtime::predict::LivePrediction>>,
    >,
    traversability:
        tokio::sync::watch::Receiver<Option<std::sync::Arc<protocol::TraversabilityMsg>>>,
    traversability_open: bool,
    pad_rx: tokio::sync::watch::Receiver<crate::input::gamepad::PadStatus>,
    shutdown: tokio::sync::watch::Receiver<bool>,
    recording: std::sync::Arc<super::recording::Recording>,
    camera: crate::bridge::CameraFeed,
    /// The live map, for a snapshot: everything seen so far once, then the tiles that change.
    live_map: Option<(
        crate::runtime::mapping::SharedMap,
        tokio::sync::broadcast::Sender<std::sync::Arc<protocol::MapTiles>>,
    )>,
    map_started: std::time::Instant,
    tiles: Option<tokio::sync::broadcast::Receiver<std::sync::Arc<protocol::MapTiles>>>,
    mission:
        Option<tokio::sync::watch::Receiver<std::sync::Arc<crate::runtime::mission::MissionMsg>>>,
    pad_marks: Option<tokio::sync::broadcast::Receiver<std::sync::Arc<protocol::MarkRecord>>>,
    diff: StateDiff,
    adrc_tick: u64,
    last_recording: u64,
    /// The newest frame announced (frames count up across the cameras).
    last_frame: u64,
}

impl Outbound {
    /// The send side of client `me`'s session, writing to `sink` what it watches in `s` and
    /// what the receive loop queues on `out_rx`.
    fn new(
        s: &ApiState,
        me: ClientId,
        sink: futures_util::stream::SplitSink<WebSocket, Message>,
        out_rx: mpsc::Receiver<Message>,
    ) -> Outbound {
        Outbound {
            me,
            sink,
            out_rx,
            state_rx: s.control.state(),
            predictions: s.predictions.clone(),
            traversability: s.traversability.clone(),
            traversability_open: true,
            pad_rx: s.pad_status.clone(),
            shutdown: s.shutdown.clone(),
            camera: s.camera.clone(),
            live_map: s.map.clone(),
            map_started: s.started,
            tiles: s.map.as_ref().map(|(_, tx)| tx.subscribe()),
            mission: s.mission.as_ref().map(|m| m.status.clone()),
            pad_marks: Some(s.pad_marks.subscribe()),
            diff: StateDiff::new(),
            adrc_tick: 0,
            // Read once greeted (see `run`).
            last_recording: 0,
            recording: s.recording.clone(),
            last_frame: 0,
        }
    }

    /// Sends `hello`, the map and the mission, then everything as it comes until the client
    /// is gone, the receive loop closes, or the server shuts down.
    async fn run(mut self, hello: ServerMsg) {
        if self.greet(&hello).await.is_err() {
            return;
        }
        // The recording as it is once greeted: a change from here on is news.
        self.last_recording = self.recording.generation();
        let mut tick = tokio::time::interval(TELEMETRY_PERIOD);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut ping = tokio::time::interval(PING_PERIOD);
        ping.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            let sent = tokio::select! {
                _ = tick.tick() => self.on_tick().await,
                _ = ping.tick() => self.send(Message::Ping(Default::default())).await,
                r = async { match self.tiles.as_mut() { Some(t) => t.recv().await, None => std::future::pending().await } } => self.on_tiles(r).await,
                r = async { match self.pad_marks.as_mut() { Some(m) => m.recv().await, None => std::future::pending().await } } => self.on_mark(r).await,
                r = self.traversability.changed(), if self.traversability_open => self.on_traversability(r.is_ok()).await,
                r = async { match self.mission.as_mut() { Some(m) => m.changed().await, None => std::future::pending().await } } => self.on_mission(r.is_ok()).await,
                r = self.predictions.changed() => self.on_predictions(r.is_ok()).await,
                msg = self.out_rx.recv() => match msg {
                    Some(m) => {
                        let closing = matches!(m, Message::Close(_));
                        match self.send(m).await {
                            Ok(()) if !closing => Ok(()),
                            _ => Err(Gone),
                        }
                    }
                    None => Err(Gone),
                },
                _ = self.shutdown.changed() => {
                    // A client already gone cannot be told; the socket is dropped either way.
                    self.send(Message::Close(Some(CloseFrame { code: 1001, reason: Utf8Bytes::from_static("server shutting down") }))).await.ok();
                    Err(Gone)
                }
            };
            if sent.is_err() {
                break;
            }
        }
    }

    /// Writes `m` to the client.
    async fn send(&mut self, m: Message) -> Result<(), Gone> {
        self.sink.send(m).await.map_err(|_| Gone)
    }

    /// The first messages: `hello`, the live map's snapshot, the mission.
    async fn greet(&mut self, hello: &ServerMsg) -> Result<(), Gone> {
        self.send(frame(hello)).await?;
        if let Some(m) = self.snapshot() {
            self.send(frame(&m)).await?;
        }
        if let Some(m) = self.mission.as_mut() {
            let msg = ServerMsg::Mission(m.borrow_and_update().clone());
            self.send(frame(&msg)).await?;
        }
        Ok(())
    }

    /// The live map as seen so far, if there is one.
    fn snapshot(&self) -> Option<ServerMsg> {
        self.live_map.as_ref().and_then(|(m, _)| {
            let m = m.lock().ok()?;
            let t = self.map_started.elapsed().as_secs_f64();
            Some(ServerMsg::MapTiles(std::sync::Arc::new(
                crate::protocol::MapTiles::snapshot(&m, t, None),
            )))
        })
    }

    /// The telemetry tick: new camera frames, the recording, and what changed in the state.
    async fn on_tick(&mut self) -> Result<(), Gone> {
        let st = self.state_rx.borrow_and_update().clone();
        self.adrc_tick += 1;
        // camera: a note per camera's new frame; the page fetches
        // /api/camera.jpg?camera= for the one it shows.
        let notes: Vec<CameraNote> = self
            .camera
            .borrow()
            .iter()
            .filter(|f| f.seq > self.last_frame)
            .map(|f| CameraNote {
                seq: f.seq,
                age_ms: f.at.elapsed().as_millis() as u64,
                camera: f.camera.clone(),
            })
            .collect();
        for note in notes {
            self.last_frame = self.last_frame.max(note.seq);
            self.send(frame(&ServerMsg::Camera(note))).await?;
        }
        // recording: once a second while on, and at once when it starts or stops.
        let generation = self.recording.generation();
        if generation != self.last_recording
            || (self.adrc_tick % 30 == 0 && self.recording.recorder().is_some())
        {
            self.last_recording = generation;
            let status = ServerMsg::Recording(self.recording.status());
            self.send(frame(&status)).await?;
        }
        let periodic = self.adrc_tick % 6 == 0;
        for (_, v) in self
            .diff
            .messages(&st, Some(self.me), &self.pad_rx, periodic)
        {
            // `mode` carries why the mode changed, for the dashboard to announce.
            self.send(frame(&v)).await?;
        }
        Ok(())
    }

    /// Tiles of the live map that changed; everything again after falling behind.
    async fn on_tiles(
        &mut self,
        r: Result<std::sync::Arc<protocol::MapTiles>, tokio::sync::broadcast::error::RecvError>,
    ) -> Result<(), Gone> {
        let m = match r {
            Ok(m) => Some(ServerMsg::MapTiles(m)),
            // Fell behind: everything again.
            Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => self.snapshot(),
            Err(tokio::sync::broadcast::error::RecvError::Closed) => {
                self.tiles = None;
                None
            }
        };
        if let Some(m) = m {
            self.send(frame(&m)).await?;
        }
        Ok(())
    }

    /// A mark from the station's gamepad.
    async fn on_mark(
        &mut self,
        r: Result<std::sync::Arc<protocol::MarkRecord>, tokio::sync::broadcast::error::RecvError>,
    ) -> Result<(), Gone> {
        use tokio::sync::broadcast::error::RecvError;
        match r {
            Ok(m) => self.send(frame(&ServerMsg::Mark((*m).clone()))).await?,
            Err(RecvError::Lagged(n)) => {
                tracing::warn!(missed = n, "a dashboard missed the gamepad's marks")
            }
            Err(RecvError::Closed) => self.pad_marks = None,
        }
        Ok(())
    }

    /// The traversability network's newest verdict (`open`: its channel still is).
    async fn on_traversability(&mut self, open: bool) -> Result<(), Gone> {
        if !open {
            self.traversability_open = false;
            return Ok(());
        }
        let Some(v) = self.traversability.borrow_and_update().clone() else {
            return Ok(());
        };
        self.send(frame(&ServerMsg::Traversability(v))).await
    }

    /// The mission's newest status (`open`: its channel still is).
    async fn on_mission(&mut self, open: bool) -> Result<(), Gone> {
        if !open {
            self.mission = None;
            return Ok(());
        }
        let Some(m) = self.mission.as_mut() else {
            return Ok(());
        };
        let msg = ServerMsg::Mission(m.borrow_and_update().clone());
        self.send(frame(&msg)).await
    }

    /// The newest prediction and its assessment (`open`: their channel still is).
    async fn on_predictions(&mut self, open: bool) -> Result<(), Gone> {
        if !open {
            return Ok(());
        }
        let latest = self.predictions.borrow_and_update().clone();
        let (p, a) = protocol::prediction_messages(latest.as_ref());
        self.send(frame(&p)).await?;
        self.send(frame(&a)).await
    }
}

/// The receive side of a session: what it needs to answer the client.
struct Inbound<'a> {
    s: &'a ApiState,
    me: ClientId,
    peer: SocketAddr,
    /// The send task's queue.
    out_tx: &'a mpsc::Sender<Message>,
    dropped: crate::lograte::LogEvery,
}

impl Inbound<'_> {
    /// Reads the client's messages and answers each, until it closes, fails, falls silent,
    /// or (at shutdown) answers our close.
    async fn receive(&mut self, mut stream: futures_util::stream::SplitStream<WebSocket>) {
        let (s, me) = (self.s, self.me);
        let closing = s.shutdown.clone();
        let mut heard = tokio::time::Instant::now();
        let mut lapsed = false;
        loop {
            let deadline = heard + if lapsed { CLOSE_SILENT_AFTER } else { LIVENESS };
            let msg = tokio::select! {
                m = stream.next() => m,
                _ = tokio::time::sleep_until(deadline) => {
                    if lapsed {
                        tracing::warn!(client = %me, silent_s = CLOSE_SILENT_AFTER.as_secs(), "dashboard silent: closing its session");
                        // Best effort: a full queue or a writer gone loses the reason, and
                        // the session ends below either way.
                        self.close(CLOSE_POLICY, "no sign of life");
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
                Ok(Message::Text(text)) => handle_text(s, me, self.out_tx, text.as_str()).await,
                Ok(Message::Binary(_)) => Some(ServerMsg::error(
                    "bad_message",
                    "binary frames are not part of the protocol: send JSON text",
                )),
                Ok(Message::Close(_)) => break,
                Ok(_) => None, // ping and pong: axum answers pings itself
                Err(e) => {
                    self.read_failed(&e);
                    break;
                }
            };
            if let Some(m) = reply {
                self.reply(m);
            }
        }
    }

    /// Queues a close with `code` and `reason`, if the queue takes it.
    fn close(&self, code: u16, reason: &'static str) {
        self.out_tx
            .try_send(Message::Close(Some(CloseFrame {
                code,
                reason: Utf8Bytes::from_static(reason),
            })))
            .ok();
    }

    /// A read that failed: logged, and a frame too big or not UTF-8 gets its close code.
    fn read_failed(&self, e: &axum::Error) {
        let text = e.to_string().to_lowercase();
        let too_big = text.contains("too long") || text.contains("capacity");
        let not_utf8 = text.contains("utf-8") || text.contains("utf8");
        tracing::info!(client = %self.me, error = %e, "websocket read failed");
        let close = if too_big {
            Some((CLOSE_TOO_BIG, "message too big"))
        } else if not_utf8 {
            Some((CLOSE_BAD_DATA, "text frames must be UTF-8"))
        } else {
            None
        };
        if let Some((code, reason)) = close {
            // Best effort, as above: the session ends either way.
            self.close(code, reason);
        }
    }

    /// Queues a reply for the client; an error is recorded (as the client's) first.
    fn reply(&mut self, mut m: ServerMsg) {
        let me = self.me;
        if let (Some(r), ServerMsg::Error(e)) = (self.s.recording.recorder(), &mut m) {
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
        if let Err(mpsc::error::TrySendError::Full(_)) = self.out_tx.try_send(m) {
            if let Some(n) = self.dropped.note(std::time::Instant::now()) {
                tracing::warn!(client = %me, peer = %self.peer, dropped = n, "dashboard is not reading its replies; replies dropped");
            }
        }
    }
}
