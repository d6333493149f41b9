//! A TCP proxy that puts a network between two loopback peers: a fixed delay each way
//! (bytes keep their order and arrive `delay` after they were read), stalls (bytes are
//! held, nothing is answered, the sockets stay open: a half-open or hung link), and an
//! outage (connections are accepted and closed at once, existing ones cut). It counts the
//! connections it accepted, so a test can see how often a client tried.
//!
//! Shared by the integration tests and `benches/bridge.rs` (`#[path]`).

#![allow(dead_code)]

use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch};

pub struct Proxy {
    /// Where clients connect.
    pub addr: SocketAddr,
    accepted: Arc<AtomicUsize>,
    stalled: watch::Sender<bool>,
    down: watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
}

impl Proxy {
    /// Forwards connections on a new loopback port to `upstream`, `delay` each way.
    pub async fn start(upstream: SocketAddr, delay: Duration) -> Proxy {
        let listener = TcpListener::bind("127.0.0.1:0").await.expect("proxy binds");
        let addr = listener.local_addr().unwrap();
        let accepted = Arc::new(AtomicUsize::new(0));
        let (stalled, stalled_rx) = watch::channel(false);
        let (down, down_rx) = watch::channel(false);
        let count = accepted.clone();
        let task = tokio::spawn(async move {
            while let Ok((client, _)) = listener.accept().await {
                count.fetch_add(1, Ordering::SeqCst);
                if *down_rx.borrow() {
                    drop(client);
                    continue;
                }
                let (stalled, down) = (stalled_rx.clone(), down_rx.clone());
                tokio::spawn(async move {
                    let Ok(server) = TcpStream::connect(upstream).await else {
                        return;
                    };
                    let _ = client.set_nodelay(true);
                    let _ = server.set_nodelay(true);
                    let (cr, cw) = client.into_split();
                    let (sr, sw) = server.into_split();
                    let up = tokio::spawn(pipe(cr, sw, delay, stalled.clone(), down.clone()));
                    let back = tokio::spawn(pipe(sr, cw, delay, stalled, down));
                    // Either direction ending ends both, as a closed socket does.
                    tokio::select! {
                        _ = up => {},
                        _ = back => {},
                    }
                });
            }
        });
        Proxy {
            addr,
            accepted,
            stalled,
            down,
            task,
        }
    }

    /// Connections accepted so far (every connection attempt of the client).
    pub fn accepted(&self) -> usize {
        self.accepted.load(Ordering::SeqCst)
    }

    /// Holds every byte from now on (on: a hung peer that accepts bytes and never
    /// answers), or releases them (off).
    pub fn stall(&self, on: bool) {
        self.stalled.send_replace(on);
    }

    /// An outage (on): open connections are cut, new ones closed at once.
    pub fn down(&self, on: bool) {
        self.down.send_replace(on);
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.task.abort();
        self.down.send_replace(true);
    }
}

/// Copies `from` to `to`, each chunk `delay` after it was read, holding chunks while
/// `stalled`, ending on `down`.
async fn pipe(
    mut from: tokio::net::tcp::OwnedReadHalf,
    mut to: tokio::net::tcp::OwnedWriteHalf,
    delay: Duration,
    mut stalled: watch::Receiver<bool>,
    mut down: watch::Receiver<bool>,
) {
    let (tx, mut rx) = mpsc::unbounded_channel::<(Instant, Vec<u8>)>();
    let mut down_r = down.clone();
    let reader = tokio::spawn(async move {
        let mut buf = vec![0u8; 64 * 1024];
        loop {
            let n = tokio::select! {
                r = from.read(&mut buf) => match r { Ok(0) | Err(_) => break, Ok(n) => n },
                _ = down_r.wait_for(|d| *d) => break,
            };
            if tx
                .send((Instant::now() + delay, buf[..n].to_vec()))
                .is_err()
            {
                break;
            }
        }
    });
    loop {
        let next = tokio::select! {
            m = rx.recv() => m,
            _ = down.wait_for(|d| *d) => None,
        };
        let Some((at, bytes)) = next else { break };
        tokio::time::sleep_until(at.into()).await;
        // Held while stalled; an outage meanwhile cuts the link.
        tokio::select! {
            r = stalled.wait_for(|s| !*s) => if r.is_err() { break },
            _ = down.wait_for(|d| *d) => break,
        }
        if to.write_all(&bytes).await.is_err() {
            break;
        }
    }
    reader.abort();
    let _ = to.shutdown().await;
}
