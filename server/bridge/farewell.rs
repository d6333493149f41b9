//! How a link ends at shutdown: like a protocol, not like a crash.
//!
//! Written to a socket is not delivered. Closing a TCP connection while the peer's data is
//! still unread in our receive buffer makes the kernel reset it, and a reset can discard
//! what is still on its way or waiting in the peer's buffer: the robot's last stop among
//! it. So a link's last words are:
//!
//! 1. the stop, [`STOP_REPEATS`] times [`STOP_SPACING`] apart (a lost frame costs nothing,
//!    a lost stop is a robot driving), reading (and discarding) what comes meanwhile;
//! 2. the WebSocket Close frame;
//! 3. reading on until the peer's Close (or the end of its stream) arrives, or
//!    [`CLOSE_BOUND`] passes; only then is the connection dropped.
//!
//! The result says what was seen: the stop acknowledged by the robot, the link closed
//! cleanly by the peer (everything we wrote before our Close was read by it), or neither.
//! The same steps, with no stop, close the dashboards', the Foxglove clients' and the
//! `sim-robot` agent's sockets.

use std::future::Future;
use std::time::Duration;
use tokio::time::Instant;

/// How many times the last stop is said.
pub const STOP_REPEATS: u32 = 3;
/// Between two of the last stops (three span 100 ms).
pub const STOP_SPACING: Duration = Duration::from_millis(50);
/// How long after our Close we read on for the peer's.
pub const CLOSE_BOUND: Duration = Duration::from_millis(500);
/// The longest a farewell takes: the stops, then the close's bound (sends are bounded by
/// what is left of it).
pub const FAREWELL_MAX: Duration =
    Duration::from_millis(STOP_SPACING.as_millis() as u64 * (STOP_REPEATS as u64 - 1))
        .saturating_add(CLOSE_BOUND);

/// What the peer sent, as far as a farewell cares.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Incoming {
    Text(String),
    Close,
    /// Binary, ping, pong.
    Other,
}

/// A websocket a farewell can speak on: the clients' (tungstenite) and the server's
/// (axum) sockets.
pub(crate) trait FarewellSocket {
    fn send_text(&mut self, text: String) -> impl Future<Output = Result<(), String>> + Send;
    fn send_close(
        &mut self,
        code: u16,
        reason: &'static str,
    ) -> impl Future<Output = Result<(), String>> + Send;
    /// The next message; `None` at the end of the stream or on an error.
    fn next_incoming(&mut self) -> impl Future<Output = Option<Incoming>> + Send;
}

/// How a farewell ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Farewell {
    /// The peer acknowledged the stop (a robot-ws agent's `stop_ack`, or telemetry showing
    /// it applies it), and closed.
    Acknowledged,
    /// The peer answered our Close: everything written before it was read.
    ClosedCleanly,
    /// Neither within the bound, or a send failed; in words.
    Unconfirmed(String),
}

impl Farewell {
    /// Whether the stop is known to have arrived.
    pub fn delivered(&self) -> bool {
        !matches!(self, Farewell::Unconfirmed(_))
    }
}

/// The close code we send: "going away" (RFC 6455, 1001).
pub const GOING_AWAY: u16 = 1001;

/// Says `stop` (if any) [`STOP_REPEATS`] times, closes, and reads to the peer's Close
/// within [`CLOSE_BOUND`]. `acks` tells whether a text from the peer acknowledges the stop.
pub(crate) async fn farewell<S: FarewellSocket>(
    socket: &mut S,
    stop: Option<&str>,
    acks: impl Fn(&str) -> bool,
) -> Farewell {
    let started = Instant::now();
    let mut acked = false;
    let mut peer_closed = false;
    if let Some(stop) = stop {
        for k in 0..STOP_REPEATS {
            let due = started + STOP_SPACING * k;
            // Read (and discard) until the next stop is due: never leave input unread.
            while k > 0 && !peer_closed {
                match tokio::time::timeout_at(due, socket.next_incoming()).await {
                    Err(_) => break,
                    Ok(Some(Incoming::Text(t))) => acked |= acks(&t),
                    Ok(Some(Incoming::Other)) => {}
                    Ok(Some(Incoming::Close)) | Ok(None) => peer_closed = true,
                }
            }
            if peer_closed {
                break;
            }
            let bound = started + FAREWELL_MAX;
            match tokio::time::timeout_at(bound, socket.send_text(stop.to_string())).await {
                Ok(Ok(())) => {}
                Ok(Err(e)) => {
                    return Farewell::Unconfirmed(format!("the stop could not be sent: {e}"))
                }
                Err(_) => {
                    return Farewell::Unconfirmed(format!(
                        "the peer did not take the stop within {} ms",
                        FAREWELL_MAX.as_millis()
                    ))
                }
            }
        }
    }
    if peer_closed {
        // The peer closed first (it went, or it is closing too): what we wrote before its
        // Close may or may not have been read.
        return if acked {
            Farewell::Acknowledged
        } else {
            Farewell::Unconfirmed("the peer closed the link before the stop was confirmed".into())
        };
    }
    let closed_at = Instant::now();
    let bound = closed_at + CLOSE_BOUND;
    match tokio::time::timeout_at(bound, socket.send_close(GOING_AWAY, "shutting down")).await {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Farewell::Unconfirmed(format!("the close could not be sent: {e}")),
        Err(_) => {
            return Farewell::Unconfirmed(format!(
                "the peer did not take our close within {} ms",
                CLOSE_BOUND.as_millis()
            ))
        }
    }
    loop {
        match tokio::time::timeout_at(bound, socket.next_incoming()).await {
            Err(_) => {
                return Farewell::Unconfirmed(format!(
                    "the link did not close cleanly within {} ms",
                    CLOSE_BOUND.as_millis()
                ))
            }
            Ok(Some(Incoming::Text(t))) => acked |= acks(&t),
            Ok(Some(Incoming::Other)) => {}
            Ok(Some(Incoming::Close)) => break,
            Ok(None) => {
                return if acked {
                    Farewell::Acknowledged
                } else {
                    Farewell::Unconfirmed("the link ended without answering our close".into())
                }
            }
        }
    }
    if acked {
        Farewell::Acknowledged
    } else {
        Farewell::ClosedCleanly
    }
}

impl FarewellSocket for super::ClientSocket {
    async fn send_text(&mut self, text: String) -> Result<(), String> {
        use futures_util::SinkExt;
        use tokio_tungstenite::tungstenite::Message;
        self.send(Message::Text(text.into()))
            .await
            .map_err(|e| e.to_string())
    }

    async fn send_close(&mut self, code: u16, reason: &'static str) -> Result<(), String> {
        use tokio_tungstenite::tungstenite::protocol::CloseFrame;
        self.close(Some(CloseFrame {
            code: code.into(),
            reason: reason.into(),
        }))
        .await
        .map_err(|e| e.to_string())
    }

    async fn next_incoming(&mut self) -> Option<Incoming> {
        use futures_util::StreamExt;
        use tokio_tungstenite::tungstenite::Message;
        match self.next().await? {
            Ok(Message::Text(t)) => Some(Incoming::Text(t.to_string())),
            Ok(Message::Close(_)) => Some(Incoming::Close),
            Ok(_) => Some(Incoming::Other),
            Err(_) => None,
        }
    }
}

impl FarewellSocket for axum::extract::ws::WebSocket {
    async fn send_text(&mut self, text: String) -> Result<(), String> {
        self.send(axum::extract::ws::Message::Text(text.into()))
            .await
            .map_err(|e| e.to_string())
    }

    async fn send_close(&mut self, code: u16, reason: &'static str) -> Result<(), String> {
        use axum::extract::ws::{CloseFrame, Message, Utf8Bytes};
        self.send(Message::Close(Some(CloseFrame {
            code,
            reason: Utf8Bytes::from_static(reason),
        })))
        .await
        .map_err(|e| e.to_string())
    }

    async fn next_incoming(&mut self) -> Option<Incoming> {
        use axum::extract::ws::Message;
        match self.recv().await? {
            Ok(Message::Text(t)) => Some(Incoming::Text(t.to_string())),
            Ok(Message::Close(_)) => Some(Incoming::Close),
            Ok(_) => Some(Incoming::Other),
            Err(_) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;
    use std::sync::{Arc, Mutex};

    /// A scripted peer: what it will say, when (after the farewell started), and whether it
    /// answers a close.
    struct Peer {
        started: Instant,
        says: VecDeque<(Duration, Incoming)>,
        answers_close: bool,
        closed: Option<Instant>,
        sent: Arc<Mutex<Vec<(Duration, String)>>>,
    }

    impl Peer {
        fn new(says: Vec<(u64, Incoming)>, answers_close: bool) -> Peer {
            Peer {
                started: Instant::now(),
                says: says
                    .into_iter()
                    .map(|(ms, m)| (Duration::from_millis(ms), m))
                    .collect(),
                answers_close,
                closed: None,
                sent: Default::default(),
            }
        }
    }

    impl FarewellSocket for Peer {
        async fn send_text(&mut self, text: String) -> Result<(), String> {
            let at = self.started.elapsed();
            self.sent.lock().unwrap().push((at, text));
            Ok(())
        }
        async fn send_close(&mut self, _code: u16, _reason: &'static str) -> Result<(), String> {
            self.closed = Some(Instant::now());
            self.sent
                .lock()
                .unwrap()
                .push((self.started.elapsed(), "CLOSE".into()));
            Ok(())
        }
        async fn next_incoming(&mut self) -> Option<Incoming> {
            if let Some((at, _)) = self.says.front() {
                tokio::time::sleep_until(self.started + *at).await;
                return self.says.pop_front().map(|(_, m)| m);
            }
            match (self.closed, self.answers_close) {
                (Some(at), true) => {
                    tokio::time::sleep_until(at + Duration::from_millis(20)).await;
                    self.answers_close = false;
                    Some(Incoming::Close)
                }
                _ => std::future::pending().await,
            }
        }
    }

    #[tokio::test]
    async fn the_stop_is_said_three_times_over_100_ms_then_the_close_and_its_answer() {
        // Telemetry streams at 50 Hz meanwhile: read and discarded.
        let says = (1..10)
            .map(|k| (k * 20, Incoming::Text(format!("odom {k}"))))
            .collect();
        let mut peer = Peer::new(says, true);
        let sent = peer.sent.clone();
        let end = farewell(&mut peer, Some("stop"), |_| false).await;
        assert_eq!(end, Farewell::ClosedCleanly);
        let sent = sent.lock().unwrap().clone();
        let words: Vec<_> = sent.iter().map(|(_, w)| w.as_str()).collect();
        assert_eq!(words, ["stop", "stop", "stop", "CLOSE"]);
        // A timer is never early; late only by what the machine is doing.
        let ms: Vec<_> = sent.iter().map(|(at, _)| at.as_millis()).collect();
        assert!(
            ms[0] < 20 && ms[1] >= 50 && ms[2] >= 100 && ms[2] - ms[1] >= 49,
            "{ms:?}"
        );
        assert!(ms[3] >= ms[2] && ms[3] < 400, "{ms:?}");
    }

    #[tokio::test]
    async fn an_acknowledgement_is_told_apart_from_a_clean_close() {
        let says = vec![
            (10, Incoming::Text("telemetry seq 4".into())),
            (30, Incoming::Text("ack".into())),
        ];
        let mut peer = Peer::new(says, true);
        assert_eq!(
            farewell(&mut peer, Some("stop"), |t| t == "ack").await,
            Farewell::Acknowledged
        );
    }

    #[tokio::test]
    async fn a_peer_that_never_answers_the_close_ends_the_farewell_at_its_bound() {
        let mut peer = Peer::new(Vec::new(), false);
        let t0 = Instant::now();
        let end = farewell(&mut peer, Some("stop"), |_| false).await;
        assert!(
            matches!(&end, Farewell::Unconfirmed(why) if why.contains("did not close cleanly within 500 ms")),
            "{end:?}"
        );
        assert!(!end.delivered());
        let took = t0.elapsed();
        assert!(took >= FAREWELL_MAX && took < FAREWELL_MAX * 3, "{took:?}");
    }

    #[tokio::test]
    async fn a_peer_that_closes_first_is_not_taken_as_a_delivered_stop() {
        let mut peer = Peer::new(vec![(30, Incoming::Close)], false);
        let sent = peer.sent.clone();
        let end = farewell(&mut peer, Some("stop"), |_| false).await;
        assert!(!end.delivered(), "{end:?}");
        assert_eq!(sent.lock().unwrap().len(), 1, "one stop, then it was gone");
        // Without a stop (a dashboard): the close and its answer.
        let mut viewer = Peer::new(Vec::new(), true);
        assert_eq!(
            farewell(&mut viewer, None, |_| false).await,
            Farewell::ClosedCleanly
        );
    }
}
