//! The sockets open to clients (dashboards, Foxglove), counted so that shutdown can wait,
//! bounded, for each to close like a protocol (our Close, the client's answer) instead of
//! dropping them with the process.

use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;

/// How many client sockets are open; cloned into every session.
#[derive(Clone, Default)]
pub struct OpenSockets(Arc<watch::Sender<usize>>);

/// Held by a session for as long as its socket is open.
pub struct SocketGuard(Arc<watch::Sender<usize>>);

impl Drop for SocketGuard {
    fn drop(&mut self) {
        self.0.send_modify(|n| *n = n.saturating_sub(1));
    }
}

impl OpenSockets {
    /// Counts a session's socket until the guard is dropped.
    pub fn open(&self) -> SocketGuard {
        self.0.send_modify(|n| *n += 1);
        SocketGuard(self.0.clone())
    }

    /// How many are open now.
    pub fn count(&self) -> usize {
        *self.0.borrow()
    }

    /// Waits until every socket is closed or `bound` passes; how many were still open then.
    pub async fn all_closed(&self, bound: Duration) -> usize {
        let mut rx = self.0.subscribe();
        // Either way the answer is the count now: the timeout is the bound, not an error.
        tokio::time::timeout(bound, rx.wait_for(|n| *n == 0))
            .await
            .ok();
        self.count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn shutdown_waits_for_the_last_socket_and_no_longer_than_its_bound() {
        let open = OpenSockets::default();
        let (a, b) = (open.open(), open.open());
        assert_eq!(open.count(), 2);
        drop(a);
        let closing = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(30)).await;
            drop(b);
        });
        assert_eq!(open.all_closed(Duration::from_secs(5)).await, 0);
        closing.await.unwrap();
        let _stuck = open.open();
        let t0 = std::time::Instant::now();
        assert_eq!(open.all_closed(Duration::from_millis(50)).await, 1);
        assert!(t0.elapsed() >= Duration::from_millis(50));
    }
}
