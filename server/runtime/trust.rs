//! The live trust figure: every prediction compared with what the robot then did.
//!
//! Each live prediction is kept until the robot's measurements reach 3 s past its start;
//! then its pose 1, 2 and 3 s ahead is compared with where the robot was. A prediction
//! holds one command, and the operator seldom does: where the command in force changed
//! within the horizon, the prediction is rolled out again from the same start under the
//! commands really given ([`Predictor::follow`], as calibration does), so that the figure
//! measures the model, not the operator's change of mind. Where the command was held the
//! prediction's own path is compared, at no cost. The rolling median and 95th percentile
//! over the last minute are published for the next predictions to carry (`trust`).
//!
//! A robot standing still under a stop tells nothing about the model: such predictions are
//! not counted. The replays run on the blocking pool.

use super::predict::LivePrediction;
pub use super::types::Trust;
use super::RobotState;
use crate::calibrate::rollout::{ErrorStats, RolloutError};
use crate::geom::{wrap_angle, Pose, Twist};
use crate::predict::{Predictor, TrajectoryPoint};
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::watch;

/// Horizons compared (s).
pub const HORIZONS_S: [f64; 3] = [1.0, 2.0, 3.0];

/// Tunables of the trust figure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrustParams {
    /// How far back the figure looks (s). Default 60.
    pub window_s: f64,
    /// The model does not match the robot when 3 s predictions land farther than this
    /// (m) one time in twenty (the 95th percentile). Default 0.2: twice the live
    /// predictor's clearance, the margin assist keeps for what the model gets wrong.
    pub mismatch_p95_3s_m: f64,
    /// Comparisons needed before a mismatch is called. Default 20.
    pub min_n: usize,
    /// A gap between measurements longer than this (s) leaves a prediction uncompared (a
    /// link that stalled). Default 0.5.
    pub max_gap_s: f64,
    /// At most one replay per this much of the robot's time (s): a prediction whose command
    /// changed and that comes sooner is not compared (held ones always are). Default 0.5,
    /// so the replays cost a few percent of one core even in a debug build.
    pub replay_every_s: f64,
}

impl Default for TrustParams {
    fn default() -> Self {
        Self {
            window_s: 60.0,
            mismatch_p95_3s_m: 0.2,
            min_n: 20,
            max_gap_s: 0.5,
            replay_every_s: 0.5,
        }
    }
}

/// One measurement: robot clock, pose, the command in force.
#[derive(Debug, Clone, Copy)]
struct Measured {
    t: f64,
    pose: Pose,
    cmd: Twist,
}

/// The robot's recent measurements, oldest first.
#[derive(Debug, Default)]
pub struct History {
    samples: VecDeque<Measured>,
}

impl History {
    /// Adds a measurement (repeats of the robot clock are skipped).
    pub fn push(&mut self, robot_t: f64, pose: Pose, cmd: Twist) {
        // The robot restarted (its clock went back): what came before is another drive.
        if self.samples.back().is_some_and(|s| robot_t < s.t - 1.0) {
            self.samples.clear();
        }
        if self.samples.back().is_some_and(|s| robot_t <= s.t) {
            // The same measurement republished (a command changed): the latest command.
            if let Some(s) = self.samples.back_mut().filter(|s| s.t == robot_t) {
                s.cmd = cmd;
            }
            return;
        }
        self.samples.push_back(Measured {
            t: robot_t,
            pose,
            cmd,
        });
        while self.samples.front().is_some_and(|s| s.t < robot_t - 10.0) {
            self.samples.pop_front();
        }
    }

    pub fn latest_t(&self) -> Option<f64> {
        self.samples.back().map(|s| s.t)
    }

    /// Interpolated pose at robot time `t` (inside the history).
    fn pose_at(&self, t: f64) -> Option<Pose> {
        let k = self.samples.partition_point(|s| s.t <= t);
        let (a, b) = (self.samples.get(k.checked_sub(1)?)?, self.samples.get(k)?);
        Some(a.pose.lerp(&b.pose, (t - a.t) / (b.t - a.t)))
    }
}

/// A prediction waiting for the robot to catch up with it.
#[derive(Debug, Clone)]
pub struct Pending {
    /// Robot time its start stands for (the measurement's time plus the lead).
    origin_t: f64,
    prediction: Arc<LivePrediction>,
}

impl Pending {
    pub fn of(p: Arc<LivePrediction>) -> Pending {
        Pending {
            origin_t: p.robot_t + p.lead_s,
            prediction: p,
        }
    }
}

/// The pose of a predicted path at `t` (linear between its points), if it reaches `t`.
fn along(trajectory: &[TrajectoryPoint], t: f64) -> Option<Pose> {
    let k = trajectory.partition_point(|p| p.t <= t + 1e-9);
    let a = trajectory.get(k.checked_sub(1)?)?;
    if (a.t - t).abs() < 1e-6 {
        return Some(a.pose());
    }
    let b = trajectory.get(k)?;
    Some(a.pose().lerp(&b.pose(), (t - a.t) / (b.t - a.t)))
}

/// The outcome of comparing one prediction.
#[derive(Debug, Clone, PartialEq)]
pub struct Compared {
    pub origin_t: f64,
    pub error: RolloutError,
    /// The same prediction by the model without online adaptation, where it was rolled
    /// out too (adaptation on, on the replay schedule).
    pub unadapted: Option<RolloutError>,
    pub replayed: bool,
    pub cost_ms: f64,
}

/// Compares `p` with `history` (which must reach 3 s past its start); `None` when it says
/// nothing about the model (the robot stood still under a stop), the measurements have a
/// gap, the start cannot be simulated, or it needs a replay and `replay` is false. With
/// `replay`, a predictor that adapts is also compared as the model without adaptation
/// (`unadapted`, the predictor it was made from).
pub fn compare(
    p: &Pending,
    history: &History,
    predictor: &Predictor,
    unadapted: Option<&Predictor>,
    params: &TrustParams,
    replay: bool,
) -> Option<Compared> {
    let began = Instant::now();
    let h_max = HORIZONS_S[HORIZONS_S.len() - 1];
    let (t0, t1) = (p.origin_t, p.origin_t + h_max);
    let s = &history.samples;
    let first = s.partition_point(|m| m.t <= t0).checked_sub(1)?;
    let last = s.partition_point(|m| m.t <= t1);
    if last >= s.len() {
        return None;
    }
    // A measurement's command was in force up to it, from the one before.
    let mut commands = Vec::new();
    for k in first + 1..=last {
        let (a, b) = (&s[k - 1], &s[k]);
        if b.t - a.t > params.max_gap_s {
            return None;
        }
        commands.push((a.t - t0, b.cmd));
    }
    let live = &p.prediction;
    let start = &live.start;
    let idle = commands.iter().all(|(_, c)| *c == Twist::ZERO);
    if idle && start.twist.v.abs() < 0.05 && start.twist.w.abs() < 0.1 {
        return None;
    }
    let held = live.correction.is_none()
        && commands.iter().all(|(_, c)| {
            (c.v - live.prediction.cmd.v).abs() < 1e-3 && (c.w - live.prediction.cmd.w).abs() < 1e-3
        });
    let replayed = || {
        replay
            .then(|| predictor.follow(start, &commands, &HORIZONS_S).ok())
            .flatten()
    };
    let predicted: Vec<Pose> = if held {
        HORIZONS_S
            .iter()
            .map(|&h| along(&live.prediction.trajectory, h))
            .collect::<Option<Vec<_>>>()
            // A path cut short by its failure: what came after it is replayed.
            .or_else(replayed)?
    } else {
        replayed()?
    };
    let error_of = |predicted: &[Pose]| -> Option<RolloutError> {
        let mut at = Vec::with_capacity(HORIZONS_S.len());
        for (&h, q) in HORIZONS_S.iter().zip(predicted) {
            let m = history.pose_at(t0 + h)?;
            at.push([q.x - m.x, q.y - m.y, wrap_angle(q.yaw - m.yaw)]);
        }
        Some(RolloutError { at })
    };
    let error = error_of(&predicted)?;
    let unadapted = unadapted
        .filter(|_| replay && predictor.response().is_some())
        .and_then(|model| error_of(&model.follow(start, &commands, &HORIZONS_S).ok()?));
    Some(Compared {
        origin_t: t0,
        error,
        unadapted,
        replayed: !held,
        cost_ms: began.elapsed().as_secs_f64() * 1e3,
    })
}

/// The window of comparisons and the figure made of it.
#[derive(Debug, Default)]
pub struct Window {
    compared: VecDeque<Compared>,
}

impl Window {
    pub fn push(&mut self, c: Compared, params: &TrustParams) {
        let latest = c.origin_t;
        self.compared.push_back(c);
        while self
            .compared
            .front()
            .is_some_and(|c| c.origin_t < latest - params.window_s)
        {
            self.compared.pop_front();
        }
    }

    pub fn trust(&self, params: &TrustParams) -> Trust {
        let errors = ErrorStats::of(self.compared.iter().map(|c| &c.error));
        let mut costs: Vec<f64> = self.compared.iter().map(|c| c.cost_ms).collect();
        let unadapted: Vec<&RolloutError> = self
            .compared
            .iter()
            .filter_map(|c| c.unadapted.as_ref())
            .collect();
        Trust {
            mismatch: errors.n >= params.min_n && errors.p95_3s_m > params.mismatch_p95_3s_m,
            errors,
            unadapted: (!unadapted.is_empty()).then(|| ErrorStats::of(unadapted)),
            window_s: params.window_s,
            mismatch_p95_3s_m: params.mismatch_p95_3s_m,
            replayed: self.compared.iter().filter(|c| c.replayed).count(),
            cost_ms_median: crate::calibrate::rollout::quantile(&mut costs, 0.5),
        }
    }
}

/// Everything the trust task reads and writes.
pub struct TrustParts {
    pub predictions: watch::Receiver<Option<Arc<LivePrediction>>>,
    pub state: watch::Receiver<RobotState>,
    pub predictors: watch::Receiver<Arc<Predictor>>,
    /// Online adaptation's gains: replays use them, as the live predictions do.
    pub adaptation: watch::Receiver<Option<Arc<super::adapt::Adaptation>>>,
    pub out: watch::Sender<Option<Arc<Trust>>>,
    pub params: TrustParams,
    pub shutdown: watch::Receiver<bool>,
}

/// Starts the task; it ends when `shutdown` fires or its inputs close.
pub fn spawn(parts: TrustParts) -> tokio::task::JoinHandle<()> {
    let TrustParts {
        mut predictions,
        mut state,
        predictors,
        adaptation,
        out,
        params,
        mut shutdown,
    } = parts;
    tokio::spawn(async move {
        let mut history = History::default();
        let mut pending: VecDeque<Pending> = VecDeque::new();
        let mut window = Window::default();
        // The robot time before which no replay is spent (see `replay_every_s`).
        let mut next_replay_t = f64::NEG_INFINITY;
        let mut adapting = super::adapt::AdaptedPredictor::default();
        let h_max = HORIZONS_S[HORIZONS_S.len() - 1];
        // At most this many predictions wait (10 Hz for twice the horizon); older ones are
        // dropped rather than let a backlog grow.
        let most_pending = 64;
        loop {
            tokio::select! {
                r = state.changed() => {
                    if r.is_err() { break; }
                    let st = state.borrow_and_update();
                    if st.link == super::LinkState::Ok {
                        history.push(st.robot_t, st.pose, st.cmd);
                    }
                }
                r = predictions.changed() => {
                    if r.is_err() { break; }
                    if let Some(p) = predictions.borrow_and_update().clone() {
                        if pending.back().is_none_or(|q| q.prediction.state_seq != p.state_seq) {
                            pending.push_back(Pending::of(p));
                            while pending.len() > most_pending {
                                pending.pop_front();
                            }
                        }
                    }
                    continue;
                }
                _ = shutdown.changed() => break,
            }
            let Some(now) = history.latest_t() else {
                continue;
            };
            let due: Vec<Pending> = {
                let n = pending
                    .iter()
                    .take_while(|p| p.origin_t + h_max < now)
                    .count();
                pending.drain(..n).collect()
            };
            if due.is_empty() {
                continue;
            }
            // Predictions from before a robot restart start in another drive.
            let due: Vec<Pending> = due.into_iter().filter(|p| p.origin_t <= now).collect();
            let snapshot = History {
                samples: history.samples.clone(),
            };
            let base = predictors.borrow().clone();
            let predictor = adapting.of(&base, adaptation.borrow().as_deref());
            let mut next = next_replay_t;
            let job = tokio::task::spawn_blocking(move || {
                let out = due
                    .iter()
                    .filter_map(|p| {
                        let replay = p.origin_t >= next;
                        let c = compare(p, &snapshot, &predictor, Some(&base), &params, replay)?;
                        if c.replayed || c.unadapted.is_some() {
                            next = p.origin_t + params.replay_every_s;
                        }
                        Some(c)
                    })
                    .collect::<Vec<Compared>>();
                (out, next)
            });
            let Ok((compared, next)) = job.await else {
                tracing::error!("trust comparison task failed");
                continue;
            };
            next_replay_t = if next > now + 10.0 { now } else { next };
            if compared.is_empty() {
                continue;
            }
            for c in compared {
                window.push(c, &params);
            }
            out.send_replace(Some(Arc::new(window.trust(&params))));
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::PlanarPose;
    use crate::predict::{PredictParams, StartState};
    use crate::robot::RobotDescription;
    use crate::sim::{SimParams, SimRobot};
    use crate::terrain::Terrain;

    /// The simulated robot `robot` driven from rest for 5 s under `cmd_at(t)`, its
    /// measurements as the trust task keeps them, and the comparison of the prediction of
    /// the first command from its start.
    fn compared(robot: RobotDescription, cmd_at: impl Fn(f64) -> Twist) -> Compared {
        // The built-in flat ground (on a finer heightfield grid the predictor's coarse steps
        // turn differently from the simulator's: its own error, not the robot's).
        let terrain = Arc::new(Terrain::builtin("flat").unwrap().unwrap());
        let at = PlanarPose {
            x: 3.0,
            y: 4.0,
            yaw: 0.0,
        };
        let mut sim =
            SimRobot::new(terrain.clone(), Arc::new(robot), SimParams::default(), at).unwrap();
        let predictor = Predictor::new(
            terrain,
            Arc::new(RobotDescription::storm()),
            PredictParams::default(),
        )
        .unwrap();
        let mut history = History::default();
        let first = sim.measure();
        history.push(first.t, first.pose, cmd_at(0.0));
        let start = StartState {
            pose: first.pose,
            twist: first.twist,
            track_mps: first.track_mps,
        };
        let pending = Pending::of(Arc::new(LivePrediction::plain(
            first.t,
            predictor.predict(&start, cmd_at(0.0)),
            start,
        )));
        let dt = sim.dt_s();
        for k in 0..500 {
            let t = k as f64 * dt;
            if let Some(m) = sim.step(cmd_at(t)) {
                history.push(m.t, m.pose, cmd_at(t));
            }
        }
        compare(
            &pending,
            &history,
            &predictor,
            None,
            &TrustParams::default(),
            true,
        )
        .expect("compared")
    }

    #[test]
    fn the_model_lands_close_and_a_robot_that_is_not_it_does_not() {
        let arc = |_| Twist::new(0.3, 0.6);
        let same = compared(RobotDescription::storm(), arc);
        assert!(!same.replayed);
        assert!(same.error.position_m(2) < 0.05, "{:?}", same.error);
        let mut other = RobotDescription::storm();
        other.tracks.separation_m = Some(0.12);
        let off = compared(other, arc);
        assert!(off.error.position_m(2) > 0.15, "{:?}", off.error);
    }

    #[test]
    fn a_command_that_changed_is_replayed_as_given() {
        // The operator turned after a second: the held prediction goes straight on, the
        // replay turns as the robot did.
        let turn = |t: f64| {
            if t < 1.0 {
                Twist::new(0.4, 0.0)
            } else {
                Twist::new(0.4, 0.8)
            }
        };
        let c = compared(RobotDescription::storm(), turn);
        assert!(c.replayed);
        assert!(c.error.position_m(2) < 0.05, "{:?}", c.error);
    }

    #[test]
    fn the_window_calls_a_mismatch_only_on_enough_evidence() {
        let params = TrustParams::default();
        let mut w = Window::default();
        let far = |t: f64| Compared {
            origin_t: t,
            error: RolloutError {
                at: vec![[0.3, 0.0, 0.0]; 3],
            },
            unadapted: None,
            replayed: false,
            cost_ms: 0.01,
        };
        for k in 0..params.min_n - 1 {
            w.push(far(k as f64 * 0.1), &params);
        }
        assert!(!w.trust(&params).mismatch);
        w.push(far(2.0), &params);
        let t = w.trust(&params);
        assert!(
            t.mismatch && (t.errors.p95_3s_m - 0.3).abs() < 1e-12,
            "{t:?}"
        );
        // A minute later the old comparisons have gone.
        w.push(far(100.0), &params);
        assert_eq!(w.trust(&params).errors.n, 1);
    }

    #[test]
    fn the_history_interpolates_and_forgets_a_restarted_robot() {
        let mut h = History::default();
        let p = |x| Pose {
            x,
            ..Pose::default()
        };
        h.push(1.0, p(0.0), Twist::ZERO);
        h.push(2.0, p(1.0), Twist::ZERO);
        assert!((h.pose_at(1.25).unwrap().x - 0.25).abs() < 1e-12);
        assert!(h.pose_at(3.0).is_none());
        h.push(0.1, p(5.0), Twist::ZERO);
        assert_eq!(h.samples.len(), 1);
    }
}
