//! Hardening at the door: the listener the server accepts connections through. It caps
//! connections in all and per address (a crowd of idle sockets from one machine cannot
//! shut out the operator's dashboard or a health check from another), closes connections
//! that send nothing for [`DoorParams::idle`] (a websocket that is alive answers the
//! session's pings four times a second), turns Nagle's algorithm off, and logs refusals at
//! a bounded rate.

use crate::lograte::LogEvery;
use std::collections::HashMap;
use std::future::Future;
use std::io;
use std::net::{IpAddr, SocketAddr};
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};

/// The door's limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DoorParams {
    /// Connections open at once, in all. Default 512.
    pub max_connections: usize,
    /// Connections open at once from one address. Default 64.
    pub max_per_address: usize,
    /// A connection that sends nothing for this long is closed. Default 10 s.
    pub idle: Duration,
}

impl Default for DoorParams {
    fn default() -> Self {
        Self {
            max_connections: 512,
            max_per_address: 64,
            idle: Duration::from_secs(10),
        }
    }
}

/// Connections open now, per address and in all.
#[derive(Default)]
struct Open {
    total: usize,
    per_address: HashMap<IpAddr, usize>,
}

/// A [`TcpListener`] behind the door's limits (an axum [`axum::serve::Listener`]).
pub struct Door {
    inner: TcpListener,
    params: DoorParams,
    open: Arc<Mutex<Open>>,
    refused: LogEvery,
}

impl Door {
    pub fn new(inner: TcpListener, params: DoorParams) -> Self {
        Self {
            inner,
            params,
            open: Default::default(),
            refused: LogEvery::new(Duration::from_secs(10)),
        }
    }

    /// Takes a place for `peer`, or says why there is none.
    fn admit(&self, peer: IpAddr) -> Result<(), &'static str> {
        let ip = per_address_key(peer);
        let Ok(mut open) = self.open.lock() else {
            return Err("the door's books are broken");
        };
        // This machine always gets in (the operator's station, health checks): the total
        // caps the network, the per-address cap still holds.
        if open.total >= self.params.max_connections && !ip.is_loopback() {
            return Err("too many connections in all");
        }
        let n = open.per_address.entry(ip).or_insert(0);
        if *n >= self.params.max_per_address {
            return Err("too many connections from this address");
        }
        *n += 1;
        open.total += 1;
        Ok(())
    }
}

impl axum::serve::Listener for Door {
    type Io = Guarded;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (Guarded, SocketAddr) {
        loop {
            let (tcp, peer) = match self.inner.accept().await {
                Ok(x) => x,
                Err(e) => {
                    // Out of file descriptors and the like: wait, as axum's own listener does.
                    if let Some(n) = self.refused.note(std::time::Instant::now()) {
                        tracing::error!(error = %e, times = n, "cannot accept connections");
                    }
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            };
            if let Err(why) = self.admit(peer.ip()) {
                if let Some(n) = self.refused.note(std::time::Instant::now()) {
                    tracing::warn!(%peer, refused = n, "connection refused: {why}");
                }
                drop(tcp);
                continue;
            }
            // No Nagle: a command must not wait for the next segment.
            if let Err(e) = tcp.set_nodelay(true) {
                tracing::debug!(error = %e, "cannot set TCP_NODELAY");
            }
            let io = Guarded {
                tcp,
                idle: Box::pin(tokio::time::sleep(self.params.idle)),
                idle_for: self.params.idle,
                place: Place {
                    open: self.open.clone(),
                    ip: per_address_key(peer.ip()),
                },
            };
            return (io, peer);
        }
    }

    fn local_addr(&self) -> io::Result<SocketAddr> {
        self.inner.local_addr()
    }
}

/// What the per-address cap counts: an IPv4 address, or an IPv6 /64 (one host has a whole
/// /64 to pick addresses from).
fn per_address_key(ip: IpAddr) -> IpAddr {
    match ip {
        IpAddr::V6(v6) if !v6.is_loopback() => {
            let s = v6.segments();
            IpAddr::V6(std::net::Ipv6Addr::new(s[0], s[1], s[2], s[3], 0, 0, 0, 0))
        }
        other => other,
    }
}

/// A connection's place at the door, given back when it closes.
struct Place {
    open: Arc<Mutex<Open>>,
    ip: IpAddr,
}

impl Drop for Place {
    fn drop(&mut self) {
        if let Ok(mut open) = self.open.lock() {
            open.total = open.total.saturating_sub(1);
            if let Some(n) = open.per_address.get_mut(&self.ip) {
                *n -= 1;
                if *n == 0 {
                    open.per_address.remove(&self.ip);
                }
            }
        }
    }
}

/// An admitted connection: it fails with `TimedOut` once nothing came for the idle time.
pub struct Guarded {
    tcp: TcpStream,
    idle: Pin<Box<tokio::time::Sleep>>,
    idle_for: Duration,
    place: Place,
}

impl Guarded {
    /// The peer's address.
    pub fn peer(&self) -> IpAddr {
        self.place.ip
    }
}

impl AsyncRead for Guarded {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let before = buf.filled().len();
        match Pin::new(&mut self.tcp).poll_read(cx, buf) {
            Poll::Ready(r) => {
                if buf.filled().len() > before {
                    let at = tokio::time::Instant::now() + self.idle_for;
                    self.idle.as_mut().reset(at);
                }
                Poll::Ready(r)
            }
            Poll::Pending => match self.idle.as_mut().poll(cx) {
                Poll::Ready(()) => Poll::Ready(Err(io::Error::new(
                    io::ErrorKind::TimedOut,
                    "the connection sent nothing for too long",
                ))),
                Poll::Pending => Poll::Pending,
            },
        }
    }
}

impl AsyncWrite for Guarded {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.tcp).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.tcp).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.tcp).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.tcp).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.tcp.is_write_vectored()
    }
}
