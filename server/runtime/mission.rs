//! A mission live (`serve --mission`): the referee rides on the embedded robot's physics
//! thread (it watches the true state, and puts the robot back at the start after a
//! failure); the server starts and stops trials, shows their state, writes each result as a
//! JSON line, and hides predictions while a `baseline` trial runs.

use crate::geom::Twist;
use crate::mission::referee::{Call, Referee, TrialStatus};
use crate::mission::trial::Trial;
use crate::mission::{Condition, Mission, Object};
use crate::robot::Limits;
use crate::sim::SimRobot;
use serde::Serialize;
use std::io::Write as _;
use std::path::PathBuf;
use std::sync::{mpsc, Arc, Mutex};
use tokio::sync::{broadcast, watch};

/// The referee looks this often (s of robot time).
pub const LOOK_S: f64 = 0.1;

/// What the dashboard is told of the mission (`mission` messages, `/mission` recorded).
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct MissionMsg {
    pub name: String,
    /// `[x, y, yaw]` (m, rad).
    pub start: [f64; 3],
    pub time_limit_s: f64,
    /// Every object, for the camera's view to draw (the map shows those `seen`).
    pub objects: Vec<Object>,
    /// The trial running, or the last one.
    pub trial: Option<TrialStatus>,
    /// The trial's id (a rating names it).
    pub id: Option<String>,
    /// The last trial's result, once it ended.
    pub result: Option<Trial>,
}

/// What tells one state of a trial from the next in a recording: the trial, its counts
/// and whether it ended.
pub type MissionKey = Option<(Option<String>, u32, u32, usize, bool)>;

impl MissionMsg {
    /// This state's [`MissionKey`].
    pub fn key(&self) -> MissionKey {
        self.trial.as_ref().map(|t| {
            (
                self.id.clone(),
                t.collisions,
                t.failures,
                t.found(),
                self.result.is_some(),
            )
        })
    }
}

/// What the server asks of the referee.
#[derive(Debug, Clone, PartialEq)]
pub enum Ctl {
    Start { condition: Condition, id: String },
    Stop,
}

/// The referee's side, run by the embedded robot's thread.
pub struct RefereeSide {
    mission: Mission,
    terrain: Arc<crate::terrain::Terrain>,
    limits: Limits,
    ctl: mpsc::Receiver<Ctl>,
    status: watch::Sender<Arc<MissionMsg>>,
    /// Every change of [`MissionKey`], in order (a watch keeps only the latest).
    changes: broadcast::Sender<Arc<MissionMsg>>,
    said: MissionKey,
    running: Option<(Referee, f64, String)>,
    next_look: f64,
}

/// The server's side.
#[derive(Clone)]
pub struct MissionHandle {
    pub mission: Arc<Mission>,
    ctl: Arc<Mutex<mpsc::Sender<Ctl>>>,
    pub status: watch::Receiver<Arc<MissionMsg>>,
    /// Every change of the trial's [`MissionKey`] (its start, each count, its end), none
    /// lost to a busy reader: what the recording writes.
    pub changes: broadcast::Sender<Arc<MissionMsg>>,
    /// Trials are appended here as JSON lines.
    pub out: Option<PathBuf>,
}

/// The two sides of a live mission.
pub fn channel(
    mission: Mission,
    terrain: Arc<crate::terrain::Terrain>,
    limits: Limits,
    out: Option<PathBuf>,
) -> (MissionHandle, RefereeSide) {
    let (ctl_tx, ctl_rx) = mpsc::channel();
    let msg = MissionMsg {
        name: mission.name.clone(),
        start: mission.start,
        time_limit_s: mission.time_limit_s,
        objects: mission.objects.clone(),
        trial: None,
        id: None,
        result: None,
    };
    let (status_tx, status_rx) = watch::channel(Arc::new(msg));
    let (changes, _) = broadcast::channel(64);
    (
        MissionHandle {
            mission: Arc::new(mission.clone()),
            ctl: Arc::new(Mutex::new(ctl_tx)),
            status: status_rx,
            changes: changes.clone(),
            out,
        },
        RefereeSide {
            mission,
            terrain,
            limits,
            ctl: ctl_rx,
            status: status_tx,
            changes,
            said: None,
            running: None,
            next_look: 0.0,
        },
    )
}

impl crate::bridge::sim::StepHook for RefereeSide {
    /// After each physics step of `robot` under `cmd`: what the server asked, and a look
    /// every [`LOOK_S`] while a trial runs.
    fn after_step(&mut self, robot: &mut SimRobot, cmd: Twist) {
        self.step(robot, cmd);
    }
}

impl RefereeSide {
    /// What [`StepHook::after_step`](crate::bridge::sim::StepHook::after_step) does.
    pub fn step(&mut self, robot: &mut SimRobot, cmd: Twist) {
        let now = robot.world().time_s();
        while let Ok(c) = self.ctl.try_recv() {
            match c {
                Ctl::Start { condition, id } => {
                    let r = Referee::new(
                        self.mission.clone(),
                        self.terrain.clone(),
                        self.limits,
                        condition,
                    );
                    if let Err(e) = robot.put_back(self.mission.start_pose()) {
                        tracing::error!(error = %e, "cannot put the robot at the mission's start");
                    }
                    self.running = Some((r, robot.world().time_s(), id));
                    self.next_look = 0.0;
                    self.publish(None);
                }
                Ctl::Stop => {
                    if let Some((r, _, _)) = self.running.as_mut() {
                        r.abort();
                    }
                    self.finish();
                }
            }
        }
        let Some((referee, t0, _)) = self.running.as_mut() else {
            return;
        };
        let t = now - *t0;
        if t + 1e-9 < self.next_look {
            return;
        }
        self.next_look = t + LOOK_S;
        let world = robot.world();
        match referee.observe(t, &world.pose(), world.collision(), cmd) {
            Call::Continue => self.publish(None),
            Call::Reset => {
                if let Err(e) = robot.put_back(self.mission.start_pose()) {
                    tracing::error!(error = %e, "cannot put the robot back at the mission's start");
                }
                self.publish(None);
            }
            Call::Over => self.finish(),
        }
    }

    fn finish(&mut self) {
        let Some((r, _, id)) = self.running.take() else {
            return;
        };
        let mut trial = Trial::of(&r, "operator", None);
        trial.id = Some(id.clone());
        let status = r.status().clone();
        self.set(|m| {
            m.trial = Some(status);
            m.id = Some(id);
            m.result = Some(trial);
        });
    }

    fn publish(&mut self, result: Option<Trial>) {
        let Some((r, _, id)) = self.running.as_ref() else {
            return;
        };
        let status = r.status().clone();
        let id = id.clone();
        self.set(|m| {
            m.trial = Some(status);
            m.id = Some(id);
            m.result = result;
        });
    }

    /// Changes the status: told on [`MissionHandle::changes`] when its key changed, before
    /// it is shown, so that whoever sees the new status (a dashboard, or a test that then
    /// stops the server) finds the recording's copy already queued.
    fn set(&mut self, change: impl FnOnce(&mut MissionMsg)) {
        let mut m = self.status.borrow().clone();
        change(Arc::make_mut(&mut m));
        let key = m.key();
        if key != self.said {
            self.said = key;
            // Nobody subscribed (no recording): nothing to tell.
            self.changes.send(m.clone()).ok();
        }
        self.status.send_replace(m);
    }
}

/// Why a mission request was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MissionError {
    #[error("a trial is running: stop it first (mission_stop)")]
    Running,
    #[error("no trial is running")]
    NotRunning,
    #[error("the robot's thread is gone")]
    Gone,
    #[error("no trial {0:?} to rate")]
    NoSuchTrial(String),
    #[error("cannot write the trial to {path}: {error}")]
    Write { path: String, error: String },
}

impl MissionHandle {
    /// The condition of the trial running now, if one is.
    pub fn running(&self) -> Option<Condition> {
        let m = self.status.borrow();
        m.trial
            .as_ref()
            .filter(|t| t.end.is_none())
            .map(|t| t.condition)
    }

    pub fn start(&self, condition: Condition) -> Result<String, MissionError> {
        if self.running().is_some() {
            return Err(MissionError::Running);
        }
        let id = format!("trial-{}", crate::clock::now_ns());
        self.send(Ctl::Start {
            condition,
            id: id.clone(),
        })?;
        Ok(id)
    }

    pub fn stop(&self) -> Result<(), MissionError> {
        if self.running().is_none() {
            return Err(MissionError::NotRunning);
        }
        self.send(Ctl::Stop)
    }

    fn send(&self, c: Ctl) -> Result<(), MissionError> {
        self.ctl
            .lock()
            .map_err(|_| MissionError::Gone)?
            .send(c)
            .map_err(|_| MissionError::Gone)
    }

    /// Appends one JSON line to the trials file (if there is one).
    fn append(&self, value: &impl Serialize) -> Result<(), MissionError> {
        let Some(path) = &self.out else {
            return Ok(());
        };
        let err = |e: String| MissionError::Write {
            path: path.display().to_string(),
            error: e,
        };
        let line = serde_json::to_string(value).map_err(|e| err(e.to_string()))?;
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| err(e.to_string()))?;
        writeln!(f, "{line}").map_err(|e| err(e.to_string()))
    }

    /// A marked moment, appended to the trials file under the running trial's id and
    /// mission time; whether a trial was running to take it.
    pub fn mark(&self, mark: &impl Serialize) -> Result<bool, MissionError> {
        let (id, t) = {
            let m = self.status.borrow();
            let running = m.trial.as_ref().filter(|t| t.end.is_none());
            (m.id.clone(), running.map(|t| t.t))
        };
        let Some(t) = t else { return Ok(false) };
        self.append(&serde_json::json!({"mark_in": id, "mission_t": t, "mark": mark}))?;
        Ok(true)
    }

    /// The operator's rating (0 to 5) and comment of trial `id`.
    pub fn rate(&self, id: &str, rating: f64, comment: Option<&str>) -> Result<(), MissionError> {
        let known = self
            .status
            .borrow()
            .result
            .as_ref()
            .and_then(|r| r.id.clone());
        if known.as_deref() != Some(id) {
            return Err(MissionError::NoSuchTrial(id.into()));
        }
        self.append(&serde_json::json!({
            "rating_for": id,
            "rating": rating,
            "comment": comment,
        }))
    }
}

/// Writes every trial that ends to the trials file; runs until `shutdown`.
pub async fn keep_trials(handle: MissionHandle, mut shutdown: watch::Receiver<bool>) {
    let mut status = handle.status.clone();
    let mut written: Option<String> = None;
    loop {
        tokio::select! {
            r = status.changed() => {
                if r.is_err() { break; }
                let result = status.borrow_and_update().result.clone();
                let Some(t) = result.filter(|t| t.id != written) else { continue };
                written = t.id.clone();
                match handle.append(&t) {
                    Ok(()) => tracing::info!(trial = ?t.id, found = t.found, collisions = t.collisions, failures = t.failures, "trial ended"),
                    Err(e) => tracing::error!(error = %e, "trial not written"),
                }
            }
            _ = shutdown.changed() => break,
        }
    }
}

/// Forwards predictions from `raw` to `shown`, except while a `baseline` trial runs
/// (camera and map only: no path, no alerts, no rumble, no assist); runs until `shutdown`.
pub async fn gate(
    mut raw: watch::Receiver<Option<Arc<super::predict::LivePrediction>>>,
    handle: MissionHandle,
    shown: watch::Sender<Option<Arc<super::predict::LivePrediction>>>,
    mut shutdown: watch::Receiver<bool>,
) {
    let mut status = handle.status.clone();
    loop {
        tokio::select! {
            r = raw.changed() => { if r.is_err() { break; } }
            r = status.changed() => { if r.is_err() { break; } }
            _ = shutdown.changed() => break,
        }
        let hide = handle.running() == Some(Condition::Baseline);
        let p = if hide {
            None
        } else {
            raw.borrow_and_update().clone()
        };
        if hide && shown.borrow().is_none() {
            continue;
        }
        shown.send_replace(p);
    }
}

/// The mode a trial drives in: assist in `assist`, manual otherwise.
impl From<crate::mission::Condition> for super::Mode {
    fn from(c: crate::mission::Condition) -> Self {
        match c {
            crate::mission::Condition::Assist => super::Mode::Assist,
            _ => super::Mode::Manual,
        }
    }
}
