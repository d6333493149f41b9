//! Online adaptation (`serve --adapt`): the live predictor learns how this robot responds to
//! its commands while it drives.
//!
//! Whenever a command has been held for a while (0.25 s to settle), each following 0.6 s
//! of it is a window: the model is rolled out from the window's first measurement under
//! the same command, with what has been learnt so far ([`Response`]), and its turn and
//! forward progress are compared with the robot's, from its poses (not its encoders,
//! which do not see slip). The ratios move the learnt gains at that command
//! ([`Response::learn`]), per material (the terrain file's region, else the terrain
//! classifier's sure label), so that a new ground starts from the model and the learnt
//! gains of another are kept for when the robot is back on it. A pose jump or a new
//! connection forgets everything: the robot may not be the one learnt.
//!
//! Bounded: the gains lie between 0.5 (forward; 0.1 yaw) and 1.5, and none is raised
//! where the adapted model already makes all of the command: no robot turns or drives
//! faster than its tracks would without slip.
//!
//! What is not a property of the tracks is not learnt: windows with a gap in the
//! measurements, on a slope (a tilt over 10°), or where the robot made less than a fifth of
//! the model's progress (pinned, wedged: the predictor must keep calling that).
//!
//! The physics runs on the blocking pool; a window's rollout is 0.6 s of simulation.

use super::{LinkState, RobotState};
use crate::classify::WindowState;
use crate::geom::{wrap_angle, Pose, Twist};
use crate::predict::{Predictor, Response, StartState};
use serde::Serialize;
use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;
use tokio::sync::watch;

/// Tunables of online adaptation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptParams {
    /// A command counts as held this long after it changed (s). Default 0.25.
    pub settle_s: f64,
    /// Length of one window (s). Default 0.6.
    pub window_s: f64,
    /// How far one window moves the gains toward the robot (0..=1). Default 0.3.
    pub rate: f64,
    /// The terrain classifier's label keys the learnt gains from this score up. Default 0.8.
    pub sure_score: f64,
    /// Turns are learnt from windows commanding at least this yaw rate (rad/s). Default 0.15.
    pub min_w: f64,
    /// Forward response from windows commanding at least this speed (m/s). Default 0.1.
    pub min_v: f64,
    /// Windows on ground tilted more than this are not learnt from (rad). Default 0.17.
    pub max_tilt_rad: f64,
    /// A gap between measurements longer than this ends the window (s). Default 0.25.
    pub max_gap_s: f64,
    /// Windows of a material learnt before the dashboard says what was learnt. Default 5.
    pub ready_n: usize,
}

impl Default for AdaptParams {
    fn default() -> Self {
        Self {
            settle_s: 0.25,
            window_s: 0.6,
            rate: 0.3,
            sure_score: 0.8,
            min_w: 0.15,
            min_v: 0.1,
            max_tilt_rad: 0.17,
            max_gap_s: 0.25,
            ready_n: 5,
        }
    }
}

/// What the dashboard is told of the adaptation, with each prediction (`adapted`).
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Adapted {
    /// The ground the gains in force were learnt on (a terrain region's material, the
    /// terrain classifier's sure label, or `ground`).
    pub material: String,
    /// Windows of held command learnt from on it, turning and driving.
    pub turns: usize,
    pub drives: usize,
    /// The robot's yaw over the commanded yaw on those turns (1: as commanded), smoothed.
    pub turn_ratio: Option<f64>,
    /// The robot's progress over the commanded on those drives, smoothed.
    pub forward_ratio: Option<f64>,
    /// Enough windows to act on (`turns + drives` at least `ready_n`); before that the
    /// gains still apply, as learnt so far.
    pub ready: bool,
    /// The gains the model's told command gets: (forward, yaw) at a point turn at 0.8
    /// rad/s, and at 0.3 m/s with 0.4 rad/s.
    pub point_turn_gain: f64,
    pub arc_gains: [f64; 2],
    /// Pose jumps or new connections that made it forget everything.
    pub resets: u64,
}

/// The adaptation in force: the gains for the predictor, and what the dashboard shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Adaptation {
    pub response: Response,
    pub summary: Adapted,
}

/// One measurement as adaptation keeps it.
#[derive(Debug, Clone, Copy)]
struct Sample {
    t: f64,
    pose: Pose,
    track_mps: [f64; 2],
}

/// A window of held command, ready for the model.
#[derive(Debug, Clone)]
pub struct Window {
    pub material: String,
    pub cmd: Twist,
    pub start: StartState,
    pub end: Pose,
    pub dt: f64,
}

/// What one window taught.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub cmd: Twist,
    /// The robot's turn and progress over the adapted model's (before learning).
    pub ratio_w: Option<f64>,
    pub ratio_v: Option<f64>,
}

/// A measurement as adaptation sees it.
#[derive(Debug, Clone, Copy)]
pub struct Seen {
    pub robot_t: f64,
    pub pose: Pose,
    pub track_mps: [f64; 2],
    /// The command in force.
    pub cmd: Twist,
    pub link_ok: bool,
    /// Pose jumps and connections so far: a change forgets what was learnt.
    pub epoch: (u64, u64),
}

impl Seen {
    pub fn of(st: &RobotState) -> Seen {
        Seen {
            robot_t: st.robot_t,
            pose: st.pose,
            track_mps: st.track_mps,
            cmd: st.cmd,
            link_ok: st.link == LinkState::Ok,
            epoch: (st.pose_jumps, st.connections),
        }
    }
}

/// What has been learnt on one material.
#[derive(Debug, Clone, Default)]
struct Learnt {
    response: Response,
    turns: usize,
    drives: usize,
    turn_ratio: Option<f64>,
    forward_ratio: Option<f64>,
}

/// The adaptation's state: measurements of the command held now, and what was learnt.
#[derive(Debug, Default)]
pub struct Adapter {
    params: AdaptParams,
    samples: VecDeque<Sample>,
    /// The command held, the material under it, and when the next window starts.
    held: Option<(Twist, String, f64)>,
    learnt: BTreeMap<String, Learnt>,
    material: String,
    /// The state's pose jumps and connections when last seen: a change forgets.
    seen: Option<(u64, u64)>,
    resets: u64,
}

/// Progress of `to` from `from` along their mean heading (m).
fn progress(from: &Pose, to: &Pose) -> f64 {
    let h = from.yaw + wrap_angle(to.yaw - from.yaw) / 2.0;
    (to.x - from.x) * h.cos() + (to.y - from.y) * h.sin()
}

/// The least-squares rates of change of x, y and yaw (unwrapped sample to sample: within a
/// window it turns far less than pi a sample) over `samples`, per second; `None` with
/// fewer than 3 or no spread in time.
fn slopes<'a>(samples: impl Iterator<Item = &'a Sample>) -> Option<(f64, f64, f64)> {
    let mut rows: Vec<[f64; 4]> = Vec::new();
    for s in samples {
        let yaw = match rows.last() {
            Some(r) => r[3] + wrap_angle(s.pose.yaw - r[3]),
            None => s.pose.yaw,
        };
        rows.push([s.t, s.pose.x, s.pose.y, yaw]);
    }
    let n = rows.len() as f64;
    if rows.len() < 3 {
        return None;
    }
    let mean = |k: usize| rows.iter().map(|r| r[k] - rows[0][k]).sum::<f64>() / n;
    let mean_t = mean(0);
    let stt: f64 = rows
        .iter()
        .map(|r| (r[0] - rows[0][0] - mean_t).powi(2))
        .sum();
    if stt <= 1e-9 {
        return None;
    }
    let rate = |k: usize| {
        let m = mean(k);
        rows.iter()
            .map(|r| (r[0] - rows[0][0] - mean_t) * (r[k] - rows[0][k] - m))
            .sum::<f64>()
            / stt
    };
    Some((rate(1), rate(2), rate(3)))
}

/// An exponential mean, starting at the first value.
fn smooth(mean: &mut Option<f64>, x: f64, rate: f64) {
    *mean = Some(mean.map_or(x, |m| m + rate * (x - m)));
}

/// The ground the gains are learnt on at `st`: the terrain file's region, else the terrain
/// classifier's label where it is sure, else `ground`.
pub fn material_of(st: &RobotState, predictor: &Predictor, sure: f64) -> String {
    let m = predictor.terrain().material_at(st.pose.x, st.pose.y);
    if m != "default" {
        return m.to_string();
    }
    st.terrain
        .as_deref()
        .filter(|c| c.window != WindowState::Filling && c.score.is_some_and(|s| s >= sure))
        .and_then(|c| c.label.clone())
        .filter(|l| l != crate::classify::model::UNFAMILIAR)
        .unwrap_or_else(|| UNNAMED.to_string())
}

/// The material key of ground nobody has named.
pub const UNNAMED: &str = "ground";

impl Adapter {
    pub fn new(params: AdaptParams) -> Adapter {
        Adapter {
            params,
            material: UNNAMED.to_string(),
            ..Adapter::default()
        }
    }

    /// Forgets everything learnt (a pose jump, another robot).
    fn reset(&mut self) {
        self.samples.clear();
        self.held = None;
        if !self.learnt.is_empty() {
            self.learnt.clear();
            self.resets += 1;
        }
    }

    /// Adds the measurement `st` on `material`; a window when one is complete.
    pub fn push(&mut self, st: &Seen, material: String) -> Option<Window> {
        let p = self.params;
        if self.seen.is_some_and(|s| s != st.epoch) {
            self.reset();
        }
        self.seen = Some(st.epoch);
        if !st.link_ok {
            self.samples.clear();
            self.held = None;
            return None;
        }
        let last = self.samples.back().map(|s| s.t);
        // A repeat (the state republished for a command), unless the robot's clock went
        // back: it restarted, and what came before is another drive.
        if last.is_some_and(|t| st.robot_t <= t && st.robot_t > t - 1.0) {
            return None;
        }
        if last.is_some_and(|t| (st.robot_t - t).abs() > p.max_gap_s) {
            self.samples.clear();
            self.held = None;
        }
        if material != self.material {
            // The ground, newly named (the terrain classifier became sure of it): what was
            // learnt on it unnamed is its start. Any other new material starts afresh.
            if self.material == UNNAMED && !self.learnt.contains_key(&material) {
                if let Some(l) = self.learnt.get(UNNAMED).cloned() {
                    self.learnt.insert(material.clone(), l);
                }
            }
            self.material.clone_from(&material);
        }
        let cmd = st.cmd;
        let same = self.held.as_ref().is_some_and(|(c, m, _)| {
            (c.v - cmd.v).abs() < 1e-3 && (c.w - cmd.w).abs() < 1e-3 && *m == material
        });
        if !same {
            self.samples.clear();
            self.held = Some((cmd, material, st.robot_t + p.settle_s));
        }
        self.samples.push_back(Sample {
            t: st.robot_t,
            pose: st.pose,
            track_mps: st.track_mps,
        });
        let (cmd, material, from) = self.held.clone()?;
        while self.samples.len() > 1 && self.samples[1].t <= from {
            self.samples.pop_front();
        }
        if cmd == Twist::ZERO || st.robot_t < from + p.window_s {
            return None;
        }
        let first = *self.samples.iter().find(|s| s.t >= from)?;
        if let Some(h) = self.held.as_mut() {
            h.2 = st.robot_t;
        }
        let tilted = |q: &Pose| q.roll.abs().max(q.pitch.abs()) > p.max_tilt_rad;
        if tilted(&first.pose) || tilted(&st.pose) {
            return None;
        }
        // How far the robot went and turned over the window: the least-squares slopes of
        // its poses (a single pose's noise, a degree, is a fifth of a slow turn's 0.6 s;
        // the slope of the window's 30 averages it out, and for a steady acceleration it
        // is still the whole window's change).
        let dt = st.robot_t - first.t;
        let (bx, by, byaw) = slopes(self.samples.iter().filter(|s| s.t >= first.t))?;
        let mut end = first.pose;
        end.x += bx * dt;
        end.y += by * dt;
        end.yaw = wrap_angle(end.yaw + byaw * dt);
        // The model starts moving as the robot was seen to move over the window (its
        // poses, not its encoders, which do not see slip): where the model's response
        // matches the robot's, it keeps that motion.
        let twist = Twist::new(progress(&first.pose, &end) / dt, byaw);
        Some(Window {
            material,
            cmd,
            start: StartState {
                pose: first.pose,
                twist,
                track_mps: first.track_mps,
            },
            end,
            dt,
        })
    }

    /// The ground under the robot now.
    pub fn material(&self) -> &str {
        &self.material
    }

    /// The gains learnt on the ground under the robot now.
    pub fn response(&self) -> Response {
        self.learnt
            .get(&self.material)
            .map_or_else(Response::identity, |l| l.response)
    }

    /// Rolls the model out over window `w` with the gains learnt so far and learns from the
    /// difference; `None` when the model cannot start there or the window teaches nothing.
    pub fn learn(&mut self, w: &Window, predictor: &Predictor) -> Option<Observation> {
        let p = self.params;
        let learnt = self.learnt.entry(w.material.clone()).or_default();
        let model = predictor
            .with_response(Some(learnt.response))
            .follow(&w.start, &[(0.0, w.cmd)], &[w.dt])
            .ok()?[0];
        let from = &w.start.pose;
        let (turned, turned_m) = (
            wrap_angle(w.end.yaw - from.yaw),
            wrap_angle(model.yaw - from.yaw),
        );
        let (went, went_m) = (progress(from, &w.end), progress(from, &model));
        // Never taught past the tracks' own kinematics: where the adapted model already
        // makes all of the command, a robot seen to make more does not raise it.
        let most = |ratio: f64, model: f64, commanded: f64| {
            if model.abs() >= commanded.abs() {
                ratio.min(1.0)
            } else {
                ratio
            }
        };
        let ratio_w = (w.cmd.w.abs() >= p.min_w && turned_m.abs() >= 0.05)
            .then(|| turned / turned_m)
            .filter(|r| (0.05..=3.0).contains(r))
            .map(|r| most(r, turned_m, w.cmd.w * w.dt));
        let ratio_v = (w.cmd.v.abs() >= p.min_v && went_m.abs() >= 0.03)
            .then(|| went / went_m)
            .filter(|r| (0.2..=3.0).contains(r))
            .map(|r| most(r, went_m, w.cmd.v * w.dt));
        if ratio_w.is_none() && ratio_v.is_none() {
            return None;
        }
        learnt.response.learn(w.cmd, ratio_v, ratio_w, p.rate);
        if ratio_w.is_some() {
            learnt.turns += 1;
            smooth(&mut learnt.turn_ratio, turned / (w.cmd.w * w.dt), p.rate);
        }
        if ratio_v.is_some() {
            learnt.drives += 1;
            smooth(&mut learnt.forward_ratio, went / (w.cmd.v * w.dt), p.rate);
        }
        Some(Observation {
            cmd: w.cmd,
            ratio_w,
            ratio_v,
        })
    }

    /// The adaptation in force on the ground under the robot now.
    pub fn adaptation(&self) -> Adaptation {
        let l = self.learnt.get(&self.material).cloned().unwrap_or_default();
        let r = l.response;
        let (av, aw) = r.gains(Twist::new(0.3, 0.4));
        Adaptation {
            response: r,
            summary: Adapted {
                material: self.material.clone(),
                turns: l.turns,
                drives: l.drives,
                turn_ratio: l.turn_ratio,
                forward_ratio: l.forward_ratio,
                ready: l.turns + l.drives >= self.params.ready_n,
                point_turn_gain: r.gains(Twist::new(0.0, 0.8)).1,
                arc_gains: [av, aw],
                resets: self.resets,
            },
        }
    }
}

/// The predictor with the adaptation in force, rebuilt only when the base predictor or the
/// gains change (a predictor's copy is its template world's): without gains, the base
/// itself.
#[derive(Default)]
pub struct AdaptedPredictor {
    last: Option<(Arc<Predictor>, Response, Arc<Predictor>)>,
}

impl AdaptedPredictor {
    pub fn of(&mut self, base: &Arc<Predictor>, a: Option<&Adaptation>) -> Arc<Predictor> {
        let Some(r) = a.map(|a| a.response).filter(|r| !r.is_identity()) else {
            return base.clone();
        };
        match &self.last {
            Some((b, had, out)) if Arc::ptr_eq(b, base) && *had == r => out.clone(),
            _ => {
                let out = Arc::new(base.with_response(Some(r)));
                self.last = Some((base.clone(), r, out.clone()));
                out
            }
        }
    }
}

/// Everything the adaptation task reads and writes.
pub struct AdaptParts {
    pub state: watch::Receiver<RobotState>,
    pub predictors: watch::Receiver<Arc<Predictor>>,
    pub out: watch::Sender<Option<Arc<Adaptation>>>,
    pub params: AdaptParams,
    pub shutdown: watch::Receiver<bool>,
}

/// Starts the task; it ends when `shutdown` fires or its inputs close.
pub fn spawn(parts: AdaptParts) -> tokio::task::JoinHandle<()> {
    let AdaptParts {
        mut state,
        predictors,
        out,
        params,
        mut shutdown,
    } = parts;
    tokio::spawn(async move {
        let mut adapter = Adapter::new(params);
        out.send_replace(Some(Arc::new(adapter.adaptation())));
        loop {
            tokio::select! {
                r = state.changed() => if r.is_err() { break },
                _ = shutdown.changed() => break,
            }
            let predictor = predictors.borrow().clone();
            let window = {
                let st = state.borrow_and_update();
                let material = material_of(&st, &predictor, params.sure_score);
                adapter.push(&Seen::of(&st), material)
            };
            let Some(window) = window else {
                // A new ground under the robot: its own gains.
                let published = out.borrow().as_ref().map(|a| a.summary.material.clone());
                if published.as_deref() != Some(adapter.material()) {
                    out.send_replace(Some(Arc::new(adapter.adaptation())));
                }
                continue;
            };
            // The adapter goes to the blocking pool with the window and comes back.
            let job = tokio::task::spawn_blocking(move || {
                let seen = adapter.learn(&window, &predictor);
                (adapter, seen)
            });
            let Ok((back, seen)) = job.await else {
                tracing::error!("adaptation task failed");
                break;
            };
            adapter = back;
            if let Some(o) = seen {
                tracing::debug!(?o, "adaptation learnt from a window");
            }
            out.send_replace(Some(Arc::new(adapter.adaptation())));
        }
    })
}

#[cfg(test)]
mod tests;
