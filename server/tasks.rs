//! Every task and thread the server starts, owned by one place that joins them: each within
//! a bound, in the order they were started (the control loop first: it writes the robot's
//! last stop), and a panic, a cancellation or a task that does not end in time is logged
//! once with the task's name, never dropped. What stops them is the one `stop` channel they
//! all watch; this only waits for them.

use futures_util::future::BoxFuture;
use futures_util::FutureExt;
use std::time::Duration;

/// How long a task has to end once told to stop.
pub const JOIN_BOUND: Duration = Duration::from_secs(5);

/// How a task ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ended {
    Done,
    Panicked(String),
    Cancelled,
    /// It had not ended within the bound: left behind (a tokio task runs on detached).
    TimedOut,
}

/// The tasks and threads started so far, by name.
#[derive(Default)]
pub struct Tasks {
    tasks: Vec<(
        &'static str,
        BoxFuture<'static, Result<(), tokio::task::JoinError>>,
    )>,
    threads: Vec<(&'static str, std::thread::JoinHandle<()>)>,
}

impl Tasks {
    /// Keeps a tokio task (its output is not needed at the end).
    pub fn task<T: Send + 'static>(&mut self, name: &'static str, t: tokio::task::JoinHandle<T>) {
        self.tasks.push((name, t.map(|r| r.map(drop)).boxed()));
    }

    /// Keeps a thread.
    pub fn thread(&mut self, name: &'static str, t: std::thread::JoinHandle<()>) {
        self.threads.push((name, t));
    }

    /// Waits for every task, then every thread, each within `bound`; returns how each
    /// ended, in order, having logged what was not a clean end.
    pub async fn join(self, bound: Duration) -> Vec<(&'static str, Ended)> {
        let mut out = Vec::with_capacity(self.tasks.len() + self.threads.len());
        for (name, t) in self.tasks {
            let ended = match tokio::time::timeout(bound, t).await {
                Ok(Ok(())) => Ended::Done,
                Ok(Err(e)) if e.is_panic() => Ended::Panicked(panic_text(e.into_panic())),
                Ok(Err(_)) => Ended::Cancelled,
                Err(_) => Ended::TimedOut,
            };
            out.push((name, log(name, ended)));
        }
        for (name, t) in self.threads {
            let joined = tokio::task::spawn_blocking(move || t.join());
            let ended = match tokio::time::timeout(bound, joined).await {
                Ok(Ok(Ok(()))) => Ended::Done,
                Ok(Ok(Err(p))) => Ended::Panicked(panic_text(p)),
                Ok(Err(_)) => Ended::Cancelled,
                Err(_) => Ended::TimedOut,
            };
            out.push((name, log(name, ended)));
        }
        out
    }
}

fn panic_text(p: Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

fn log(name: &'static str, ended: Ended) -> Ended {
    match &ended {
        Ended::Done => {}
        Ended::Panicked(why) => {
            tracing::error!(task = name, panic = %why, "a server task panicked")
        }
        Ended::Cancelled => tracing::warn!(task = name, "a server task was cancelled"),
        Ended::TimedOut => tracing::error!(
            task = name,
            bound_s = JOIN_BOUND.as_secs_f64(),
            "a server task did not end in time after the stop; left behind"
        ),
    }
    ended
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn each_end_is_told_apart_and_named() {
        let mut t = Tasks::default();
        t.task("fine", tokio::spawn(async { 7 }));
        t.task("panics", tokio::spawn(async { panic!("the loop broke") }));
        let slow = tokio::spawn(tokio::time::sleep(Duration::from_secs(60)));
        t.task("slow", slow);
        t.thread("thread", std::thread::spawn(|| {}));
        t.thread(
            "bad thread",
            std::thread::spawn(|| panic!("{}", "a thread broke")),
        );
        let ended = t.join(Duration::from_millis(200)).await;
        assert_eq!(
            ended,
            [
                ("fine", Ended::Done),
                ("panics", Ended::Panicked("the loop broke".into())),
                ("slow", Ended::TimedOut),
                ("thread", Ended::Done),
                ("bad thread", Ended::Panicked("a thread broke".into())),
            ]
        );
    }
}
