//! `serve --foxglove-bind`: the server live in Foxglove ("Open connection" > "Foxglove
//! WebSocket"), speaking the Foxglove WebSocket protocol (`foxglove.websocket.v1`, written
//! to its published spec) with the channels and schemas of a recording. Read-only: a
//! client may subscribe and unsubscribe; anything else it sends is answered with a status
//! message and changes nothing, and nothing it sends reaches the robot.
//!
//! The messages come from the same tap as a recording's ([`super::fanout::record_loop`]),
//! serialised once for every client in the recording's form, and go out as the protocol's
//! binary message frames: opcode 1, the subscription id (u32 LE), the publish time (u64 LE,
//! ns since the Unix epoch), the JSON.

use super::fanout::{record_loop, Tap};
use super::recording::Sources;
use crate::protocol::foxglove::{message_text, scene};
use crate::record::topics;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::response::{IntoResponse, Response};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use tokio::sync::{broadcast, watch};

/// The protocol's name, which a client must ask for.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Clients at once; more are refused.
const MAX_CLIENTS: usize = 16;
/// Messages a slow client may fall behind by before it misses some (and is told).
const BACKLOG: usize = 4096;

/// One tapped message, serialised once for every client: its channel (the topic's index in
/// [`topics`]), publish time and JSON.
#[derive(Debug)]
struct Frame {
    channel: usize,
    publish_ns: u64,
    data: Vec<u8>,
}

/// The tap's end: serialises only while someone listens.
struct Live(broadcast::Sender<Arc<Frame>>);

impl Tap for Live {
    fn record(&self, topic: &str, publish_ns: u64, value: &impl serde::Serialize) {
        if self.0.receiver_count() == 0 {
            return;
        }
        let Some(channel) = topics().iter().position(|t| t.name == topic) else {
            return;
        };
        let Ok(json) = serde_json::to_vec(value) else {
            return;
        };
        let data = message_text(&json).into_owned();
        // Fails only when the last client left since the count above: no one to tell.
        self.0
            .send(Arc::new(Frame {
                channel,
                publish_ns,
                data,
            }))
            .ok();
    }
}

#[derive(Clone)]
struct Hub {
    frames: broadcast::Sender<Arc<Frame>>,
    sources: Sources,
    clients: Arc<AtomicUsize>,
    shutdown: watch::Receiver<bool>,
    /// Open sockets: shutdown waits (bounded) for each to close like a protocol.
    sockets: super::sockets::OpenSockets,
}

/// Serves the protocol on `listener` until `shutdown`.
pub async fn serve(
    listener: tokio::net::TcpListener,
    sources: Sources,
    shutdown: watch::Receiver<bool>,
) -> std::io::Result<()> {
    let (frames, _) = broadcast::channel(BACKLOG);
    let tap = tokio::spawn(record_loop(
        sources.clone(),
        Live(frames.clone()),
        shutdown.clone(),
    ));
    let hub = Hub {
        frames,
        sources,
        clients: Arc::new(AtomicUsize::new(0)),
        shutdown: shutdown.clone(),
        sockets: Default::default(),
    };
    let sockets = hub.sockets.clone();
    let app = axum::Router::new()
        .route("/", axum::routing::get(upgrade))
        .with_state(hub);
    let mut stop = shutdown;
    let result = axum::serve(listener, app)
        .with_graceful_shutdown(async move {
            // An error is the shutdown sender gone, the server with it: stop either way.
            stop.wait_for(|s| *s).await.ok();
        })
        .await;
    tap.abort();
    // Sessions got our close when the shutdown fired; their answers end them.
    let open = sockets
        .all_closed(crate::bridge::farewell::CLOSE_BOUND)
        .await;
    if open > 0 {
        tracing::warn!(open, "Foxglove clients did not answer our close in time");
    }
    result
}

async fn upgrade(ws: WebSocketUpgrade, State(hub): State<Hub>) -> Response {
    let ws = ws.protocols([SUBPROTOCOL]);
    if ws.selected_protocol().is_none() {
        return (
            axum::http::StatusCode::BAD_REQUEST,
            format!("ask for the websocket subprotocol {SUBPROTOCOL} (Foxglove does)"),
        )
            .into_response();
    }
    if hub.clients.fetch_add(1, Ordering::SeqCst) >= MAX_CLIENTS {
        hub.clients.fetch_sub(1, Ordering::SeqCst);
        return (
            axum::http::StatusCode::SERVICE_UNAVAILABLE,
            format!("{MAX_CLIENTS} Foxglove clients are connected already"),
        )
            .into_response();
    }
    ws.on_upgrade(move |socket| async move {
        let _open = hub.sockets.open();
        session(socket, &hub).await;
        hub.clients.fetch_sub(1, Ordering::SeqCst);
    })
}

/// The `serverInfo` and `advertise` messages a client gets first.
fn hello() -> [Value; 2] {
    let channels: Vec<Value> = topics()
        .iter()
        .enumerate()
        .map(|(i, t)| {
            json!({
                "id": i + 1,
                "topic": t.name,
                "encoding": "json",
                "schemaName": t.schema_name,
                "schema": t.schema,
                "schemaEncoding": "jsonschema",
            })
        })
        .collect();
    [
        json!({
            "op": "serverInfo",
            "name": concat!("tracksight ", env!("CARGO_PKG_VERSION")),
            "capabilities": [],
            "supportedEncodings": [],
            "metadata": {"read_only": "true"},
        }),
        json!({"op": "advertise", "channels": channels}),
    ]
}

/// A status message: level 0 info, 1 warning, 2 error.
fn status(level: u8, message: impl Into<String>) -> Message {
    Message::Text(
        json!({"op": "status", "level": level, "message": message.into()})
            .to_string()
            .into(),
    )
}

/// A binary message-data frame.
fn data_frame(subscription: u32, publish_ns: u64, data: &[u8]) -> Message {
    let mut out = Vec::with_capacity(13 + data.len());
    out.push(1);
    out.extend_from_slice(&subscription.to_le_bytes());
    out.extend_from_slice(&publish_ns.to_le_bytes());
    out.extend_from_slice(data);
    Message::Binary(out.into())
}

/// What a client's text message asks, applied to its subscriptions (subscription id by
/// channel index); the replies to send.
fn handle(text: &str, subs: &mut HashMap<usize, u32>, hub: &Hub) -> Vec<Message> {
    let Ok(v) = serde_json::from_str::<Value>(text) else {
        return vec![status(
            2,
            "not JSON: this server reads the Foxglove WebSocket protocol's JSON messages",
        )];
    };
    match v["op"].as_str() {
        Some("subscribe") => {
            let mut out = Vec::new();
            for s in v["subscriptions"].as_array().into_iter().flatten() {
                let (Some(id), Some(ch)) = (s["id"].as_u64(), s["channelId"].as_u64()) else {
                    out.push(status(2, format!("a subscription needs an id and a channelId: {s}")));
                    continue;
                };
                let Some(index) = (ch as usize).checked_sub(1).filter(|i| *i < topics().len()) else {
                    out.push(status(2, format!("no channel {ch}")));
                    continue;
                };
                let Ok(id) = u32::try_from(id) else {
                    out.push(status(2, format!("subscription id {id} is not a u32")));
                    continue;
                };
                subs.insert(index, id);
                // The terrain at once, not at the next minute's resend.
                if topics()[index].name == "/scene" {
                    let at = crate::record::now_ns();
                    if let Ok(json) = serde_json::to_vec(&scene::terrain(&hub.sources.terrain, at)) {
                        out.push(data_frame(id, at, &message_text(&json)));
                    }
                }
            }
            out
        }
        Some("unsubscribe") => {
            let ids: Vec<u64> = v["subscriptionIds"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(Value::as_u64)
                .collect();
            subs.retain(|_, id| !ids.contains(&(*id as u64)));
            Vec::new()
        }
        Some(op) => vec![status(
            1,
            format!("{op}: this server is read-only (subscribe and unsubscribe only); nothing a Foxglove client sends reaches the robot"),
        )],
        None => vec![status(2, "a message needs an \"op\"")],
    }
}

async fn session(mut socket: WebSocket, hub: &Hub) {
    for m in hello() {
        if socket
            .send(Message::Text(m.to_string().into()))
            .await
            .is_err()
        {
            return;
        }
    }
    let mut frames = hub.frames.subscribe();
    let mut subs: HashMap<usize, u32> = HashMap::new();
    let mut shutdown = hub.shutdown.clone();
    loop {
        tokio::select! {
            m = socket.recv() => {
                let replies = match m {
                    Some(Ok(Message::Text(t))) => handle(&t, &mut subs, hub),
                    Some(Ok(Message::Binary(_))) => vec![status(1, "binary client messages (publishing, service calls) are not served: read-only")],
                    Some(Ok(_)) => Vec::new(),
                    Some(Err(_)) | None => return,
                };
                for r in replies {
                    if socket.send(r).await.is_err() { return; }
                }
            }
            f = frames.recv() => match f {
                Ok(f) => {
                    if let Some(&id) = subs.get(&f.channel) {
                        if socket.send(data_frame(id, f.publish_ns, &f.data)).await.is_err() { return; }
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    if socket.send(status(1, format!("this connection fell behind: {n} messages skipped"))).await.is_err() { return; }
                }
                Err(broadcast::error::RecvError::Closed) => return,
            },
            _ = async { drop(shutdown.wait_for(|s| *s).await) } => {
                // Our close, then the client's answer read: never drop it with input unread.
                crate::bridge::farewell::farewell(&mut socket, None, |_| false).await;
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests;
