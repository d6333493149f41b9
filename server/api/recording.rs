//! Recording on and off while the server runs: `serve --record DIR` starts at launch, the
//! dashboard's record button (the `record` message) starts and stops it. Each recording
//! is a [`Recorder`] thread and the tap task that feeds it ([`super::fanout::record_loop`]).

pub use super::fanout::Sources;
use crate::protocol::RecordingStatus;
use crate::record::{RecordError, RecordParams, Recorder};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use tokio::sync::watch;

struct Active {
    recorder: Recorder,
    thread: std::thread::JoinHandle<Result<(), RecordError>>,
    tap: tokio::task::JoinHandle<()>,
    stop_tap: watch::Sender<bool>,
}

/// The server's recording switch.
pub struct Recording {
    params: RecordParams,
    sources: Sources,
    active: Mutex<Option<Active>>,
    /// Bumped on every start and stop, so sessions tell their dashboards at once.
    generation: AtomicU64,
    /// What the last recording did, shown after it stops.
    last: Mutex<Option<RecordingStatus>>,
}

impl Recording {
    /// A switch that records with `params` (folder, rotation, attachments) when turned on.
    pub fn new(params: RecordParams, sources: Sources) -> Self {
        Self {
            params,
            sources,
            active: Mutex::new(None),
            generation: AtomicU64::new(0),
            last: Mutex::new(None),
        }
    }

    /// The folder recordings go to.
    pub fn dir(&self) -> &PathBuf {
        &self.params.dir
    }

    /// Starts recording (a new file); recording already is not an error. Call inside the
    /// tokio runtime.
    pub fn start(&self) -> Result<(), RecordError> {
        let Ok(mut active) = self.active.lock() else {
            return Ok(());
        };
        let failed = active
            .as_ref()
            .is_some_and(|a| a.recorder.stats().failed.lock().is_ok_and(|f| f.is_some()));
        if active.is_some() && !failed {
            return Ok(());
        }
        if let Some(dead) = active.take() {
            // A recorder that failed writes nothing more: tear it down, start afresh. The
            // send fails only if the tap has already ended, which is what it asks.
            dead.stop_tap.send(true).ok();
            dead.recorder.close();
        }
        let (recorder, thread) = Recorder::start(self.params.clone())?;
        let (stop_tap, stop_rx) = watch::channel(false);
        let tap = tokio::spawn(super::fanout::record_loop(
            self.sources.clone(),
            recorder.clone(),
            stop_rx,
        ));
        tracing::info!(dir = %self.params.dir.display(), "recording to MCAP");
        *active = Some(Active {
            recorder,
            thread,
            tap,
            stop_tap,
        });
        self.generation.fetch_add(1, Ordering::Release);
        Ok(())
    }

    /// Stops recording: the tap ends, the recorder writes what is queued and the summary.
    /// Not recording is not an error.
    pub async fn stop(&self) {
        let taken = self.active.lock().ok().and_then(|mut a| a.take());
        let Some(a) = taken else { return };
        // Fails only if the tap has already ended, which is what it asks.
        a.stop_tap.send(true).ok();
        if let Err(e) = a.tap.await {
            tracing::error!(error = %e, "the recording tap task failed");
        }
        a.recorder.close();
        let stats = a.recorder.stats().clone();
        let joined = tokio::task::spawn_blocking(move || a.thread.join()).await;
        let status = Self::describe(&stats, false);
        match joined {
            Ok(Ok(Ok(()))) => tracing::info!(
                written = stats.written.load(Ordering::Relaxed),
                dropped = stats.dropped.load(Ordering::Relaxed),
                "recording finished"
            ),
            Ok(Ok(Err(e))) => tracing::error!(error = %e, "recording failed"),
            _ => tracing::error!("the recorder thread panicked"),
        }
        if let Ok(mut last) = self.last.lock() {
            *last = Some(status);
        }
        self.generation.fetch_add(1, Ordering::Release);
    }

    /// The recorder, while recording (for what the websocket receives: commands, errors).
    pub fn recorder(&self) -> Option<Recorder> {
        self.active
            .lock()
            .ok()
            .and_then(|a| a.as_ref().map(|a| a.recorder.clone()))
    }

    pub fn generation(&self) -> u64 {
        self.generation.load(Ordering::Acquire)
    }

    fn describe(stats: &crate::record::RecordStats, on: bool) -> RecordingStatus {
        let files: Vec<String> = stats
            .files
            .lock()
            .map(|f| f.iter().map(|p| p.display().to_string()).collect())
            .unwrap_or_default();
        let failed = stats.failed.lock().ok().and_then(|f| f.clone());
        RecordingStatus {
            // A recorder that failed writes nothing more: it is not on.
            on: on && failed.is_none(),
            error: failed,
            file: files.last().cloned(),
            files,
            written: stats.written.load(Ordering::Relaxed),
            dropped: stats.dropped.load(Ordering::Relaxed),
            dir: String::new(),
        }
    }

    /// The `recording` message (the last recording's figures while off).
    pub fn status(&self) -> RecordingStatus {
        let mut v = match self.recorder() {
            Some(r) => Self::describe(r.stats(), true),
            None => self
                .last
                .lock()
                .ok()
                .and_then(|l| l.clone())
                .unwrap_or_default(),
        };
        v.dir = self.params.dir.display().to_string();
        v
    }
}
