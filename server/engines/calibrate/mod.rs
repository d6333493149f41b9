//! Calibration (`tracksight calibrate`): fitting a robot description to the robot you have,
//! from its recorded drives.
//!
//! The fit minimises the error of the predictor itself: start points every second along
//! the drives, each rolled out under the commands that were really given
//! ([`Predictor::follow`]), compared with where the robot was 1, 2 and 3 s later
//! ([`rollout`]). The parameters are the description's that govern how the robot answers
//! commands ([`Knob`]); they are searched in log space (a factor on the base value) by
//! Nelder-Mead (`argmin`), which needs no gradient of a physics simulation. A weak prior
//! holds a parameter the drives do not show at its base value; the uncertainty of each
//! comes from the Gauss-Newton curvature at the optimum with the errors of overlapping
//! rollouts counted together (a cluster-robust sandwich). The last quarter of each drive,
//! and whole `--held-out` drives, are kept out of the fit and report before and after.
//!
//! Synchronous and pure: the caller reads the files and shows progress.

mod fit;
pub mod honest;
pub mod rollout;
mod search;

use crate::classify::data::Drive;
use crate::predict::{PredictParams, Predictor};
use crate::robot::RobotDescription;
use crate::terrain::Terrain;
pub use fit::calibrate;
use rayon::prelude::*;
use rollout::{ErrorStats, Layout, Rollout, RolloutError};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// A kind of parameter calibration can fit (`--fit`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum KnobKind {
    /// `tracks.separation_m`: the effective track separation (how the robot turns).
    Separation,
    /// `tracks.response_time_s`: the motors' time constant.
    ResponseTime,
    /// `tracks.speed_gain`: ground speed per motor speed.
    SpeedGain,
    /// `grip.<material>.friction_scale`, per material the drives cover.
    Friction,
    /// `grip.<material>.lateral_scale`, per material the drives cover.
    Lateral,
    /// `grip.<material>.extra_resistance`, per material the drives cover.
    Resistance,
    /// `tracks.torque_limit_nm`: the motors' torque at the sprocket (a heavy robot's turn
    /// on the spot is limited by it).
    TorqueLimit,
    /// `chassis.com_height_m`: the centre of mass's height (how the load moves between the
    /// tracks' ends as the robot turns and brakes).
    ComHeight,
}

/// One fitted parameter.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Knob {
    pub kind: KnobKind,
    /// For the grip kinds: the material (`default` outside every region).
    pub material: Option<String>,
}

impl Knob {
    pub fn new(kind: KnobKind) -> Knob {
        Knob {
            kind,
            material: None,
        }
    }

    fn on(kind: KnobKind, material: &str) -> Knob {
        Knob {
            kind,
            material: Some(material.to_string()),
        }
    }

    /// The robot description field it sets, as its documentation names it.
    pub fn field(&self) -> String {
        let m = self.material.as_deref().unwrap_or("default");
        match self.kind {
            KnobKind::Separation => "tracks.separation_m".into(),
            KnobKind::ResponseTime => "tracks.response_time_s".into(),
            KnobKind::SpeedGain => "tracks.speed_gain".into(),
            KnobKind::Friction => format!("grip.{m}.friction_scale"),
            KnobKind::Lateral => format!("grip.{m}.lateral_scale"),
            KnobKind::Resistance => format!("grip.{m}.extra_resistance"),
            KnobKind::TorqueLimit => "tracks.torque_limit_nm".into(),
            KnobKind::ComHeight => "chassis.com_height_m".into(),
        }
    }

    /// Searched as a factor on the base (log space), or (resistance) additively.
    fn multiplicative(&self) -> bool {
        self.kind != KnobKind::Resistance
    }

    pub fn get(&self, r: &RobotDescription) -> f64 {
        let grip = || r.grip_on(self.material.as_deref().unwrap_or("default"));
        match self.kind {
            KnobKind::Separation => r.track_separation_m(),
            KnobKind::ResponseTime => r.tracks.response_time_s,
            KnobKind::SpeedGain => r.tracks.speed_gain,
            KnobKind::Friction => grip().friction_scale,
            KnobKind::Lateral => grip().lateral_scale,
            KnobKind::Resistance => grip().extra_resistance,
            KnobKind::TorqueLimit => r.tracks.torque_limit_nm,
            KnobKind::ComHeight => r.chassis.com_height_m,
        }
    }

    /// The range the description accepts (and physics makes sense of).
    fn bounds(&self, r: &RobotDescription) -> (f64, f64) {
        match self.kind {
            KnobKind::Separation => (0.3 * r.chassis.width_m, 3.0 * r.chassis.width_m),
            // Below the predictor's 1/30 s step a lag cannot be told from none.
            KnobKind::ResponseTime => (0.01, 0.5),
            KnobKind::SpeedGain => (0.5, 2.0),
            KnobKind::Friction | KnobKind::Lateral => (0.05, 10.0),
            KnobKind::Resistance => (0.0, 2.0),
            KnobKind::TorqueLimit => (0.05, 200.0),
            // Above the belly, below the roof.
            KnobKind::ComHeight => (
                r.chassis.ground_clearance_m.max(0.01),
                r.chassis.ground_clearance_m + r.chassis.height_m,
            ),
        }
    }

    pub fn set(&self, r: &mut RobotDescription, v: f64) {
        let (lo, hi) = self.bounds(r);
        let v = v.clamp(lo, hi);
        let material = self.material.clone().unwrap_or_else(|| "default".into());
        match self.kind {
            KnobKind::Separation => r.tracks.separation_m = Some(v),
            KnobKind::ResponseTime => r.tracks.response_time_s = v,
            KnobKind::SpeedGain => r.tracks.speed_gain = v,
            KnobKind::Friction => r.grip.entry(material).or_default().friction_scale = v,
            KnobKind::Lateral => r.grip.entry(material).or_default().lateral_scale = v,
            KnobKind::Resistance => r.grip.entry(material).or_default().extra_resistance = v,
            KnobKind::TorqueLimit => r.tracks.torque_limit_nm = v,
            KnobKind::ComHeight => r.chassis.com_height_m = v,
        }
    }

    /// The value at search coordinate `u` from `base`.
    fn value(&self, base: f64, u: f64) -> f64 {
        if self.multiplicative() {
            base * u.exp()
        } else {
            base + u
        }
    }
}

/// A drive and the ground it was driven on.
#[derive(Debug, Clone)]
pub struct DriveData {
    pub drive: Drive,
    pub terrain: Arc<Terrain>,
    /// Kept out of the fit entirely: only reported.
    pub check: bool,
}

/// Tunables of a calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrateParams {
    /// Where rollouts start and what they measure.
    pub layout: Layout,
    /// Kinds of parameter to fit. Default: separation, response time, speed gain, friction
    /// and lateral ratio.
    pub fit: Vec<KnobKind>,
    /// A material is fitted where the drives spend at least this long on it, moving
    /// (s). Default 20.
    pub min_material_s: f64,
    /// Weight of heading error against position error (m per rad). Default 0.25.
    pub heading_weight_m: f64,
    /// Cost evaluations Nelder-Mead may spend. Default 60 per parameter, at least 150; each
    /// search again without an unidentified parameter, up to half as many more.
    pub max_evaluations: Option<usize>,
    /// The prior: moving a parameter by a factor e (or, additive, by 1) costs this share
    /// of the base error. Default 0.01.
    pub prior_weight: f64,
    /// The predictor the fit is for. Default the live predictor's (1/30 s steps, two
    /// solver iterations), whose shortcuts the fitted values then absorb.
    pub predict: PredictParams,
}

/// The simulated robot's own physics (1/100 s steps, four solver iterations): a fit for
/// it finds the parameters of the robot itself rather than those the live predictor's
/// shortcuts need (`--exact-physics`).
pub fn exact_physics() -> PredictParams {
    let sim = crate::physics::PhysicsParams::default();
    PredictParams {
        dt_s: sim.dt_s,
        solver_iterations: sim.solver_iterations,
        ..PredictParams::default()
    }
}

impl Default for CalibrateParams {
    fn default() -> Self {
        Self {
            layout: Layout::default(),
            fit: vec![
                KnobKind::Separation,
                KnobKind::ResponseTime,
                KnobKind::SpeedGain,
                KnobKind::Friction,
                KnobKind::Lateral,
            ],
            min_material_s: 20.0,
            heading_weight_m: 0.25,
            max_evaluations: None,
            prior_weight: 0.01,
            predict: PredictParams::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    #[error("{0}")]
    NoData(String),
    #[error("the robot cannot be simulated on {terrain}: {message}")]
    World { terrain: String, message: String },
    #[error("nothing to fit: {0}")]
    NothingToFit(String),
}

/// One fitted parameter, as reported.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FittedParam {
    pub base: f64,
    pub value: f64,
    /// One standard deviation (same units as the value).
    pub std: f64,
    /// Whether the drives pin it down: within 15 % at one standard deviation, or, where
    /// its spread is wider, the held-out quarters' error is more than 5 % worse with it
    /// back at its base (`by_held_out`). If not, the drives do not show it, and `value`
    /// is the base.
    pub identified: bool,
    pub by_held_out: bool,
    /// Where the search ended (`value` unless not identified).
    pub searched: f64,
}

/// Before and after, on one part of the data.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BeforeAfter {
    pub before: ErrorStats,
    pub after: ErrorStats,
}

/// One drive as used.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DriveSummary {
    pub source: String,
    pub terrain: String,
    pub duration_s: f64,
    pub fit_rollouts: usize,
    pub held_out_rollouts: usize,
    pub check_rollouts: usize,
}

/// What `tracksight calibrate` prints.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    /// By robot description field.
    pub params: BTreeMap<String, FittedParam>,
    /// Whether the fit improved the held-out 3 s median error by 20 % or more; when not,
    /// a warning says by how much and what the model misses.
    pub improved: bool,
    /// How much of the commanded yaw the robot and the fitted model made on the drives'
    /// point turns, if they had 3 or more.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub point_turns: Option<honest::TurnResponse>,
    /// The last quarter of each drive, kept out of the fit.
    pub held_out: BeforeAfter,
    /// Whole drives kept out of the fit (`--held-out`), if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub check: Option<BeforeAfter>,
    /// The part fitted on.
    pub fit: BeforeAfter,
    /// Where the fit made the error on data it never saw worse (see [`worse_after`]): the
    /// description may be worse for this robot than the base. Also printed on stderr.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// Seconds of moving drive on each material.
    pub coverage_s: BTreeMap<String, f64>,
    pub drives: Vec<DriveSummary>,
    pub evaluations: usize,
    pub compute_s: f64,
    /// The fitted description.
    #[serde(skip)]
    pub robot: RobotDescription,
}

/// Progress: `(evaluations done, most it may take)`.
pub type Progress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// The rollouts and the ground they run on.
struct Problem {
    predict: PredictParams,
    terrains: Vec<Arc<Terrain>>,
    rollouts: Vec<Rollout>,
    horizons: [f64; 3],
    heading_weight_m: f64,
}

impl Problem {
    /// Errors of the rollouts `index` (None where the robot could not be put at the
    /// start) for `robot`, in `index`'s order.
    fn errors(
        &self,
        robot: &RobotDescription,
        index: &[usize],
    ) -> Result<Vec<Option<RolloutError>>, CalibrateError> {
        let robot = Arc::new(robot.clone());
        let predictors = self
            .terrains
            .iter()
            .map(|t| {
                Predictor::new(t.clone(), robot.clone(), self.predict).map_err(|e| {
                    CalibrateError::World {
                        terrain: t.name.clone(),
                        message: e.to_string(),
                    }
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(index
            .par_iter()
            .map(|&i| {
                let r = &self.rollouts[i];
                rollout::error_of(&predictors[r.terrain], r, &self.horizons)
            })
            .collect())
    }

    /// Errors of every rollout.
    fn all_errors(
        &self,
        robot: &RobotDescription,
    ) -> Result<Vec<Option<RolloutError>>, CalibrateError> {
        let all: Vec<usize> = (0..self.rollouts.len()).collect();
        self.errors(robot, &all)
    }

    /// The residuals of one rollout's error: `(dx, dy, w·dyaw)` per horizon.
    fn residuals(&self, e: &RolloutError) -> Vec<f64> {
        e.at.iter()
            .flat_map(|d| [d[0], d[1], self.heading_weight_m * d[2]])
            .collect()
    }
}

/// Nelder-Mead's view of the problem: the mean squared residual of the fitted rollouts
/// plus the prior, at search coordinates `u`.
struct Cost<'a> {
    problem: &'a Problem,
    fit_index: Vec<usize>,
    knobs: &'a [Knob],
    base: &'a RobotDescription,
    base_values: Vec<f64>,
    prior: f64,
    evaluations: &'a AtomicUsize,
    /// The evaluation count at which the running search stops, and the most the whole
    /// calibration will take (it grows with each search after the first).
    stop_at: AtomicUsize,
    most: AtomicUsize,
    progress: Progress<'a>,
    /// The best point the search has seen and its cost.
    best: std::sync::Mutex<Option<(Vec<f64>, f64)>>,
}

/// A parameter whose standard deviation is this share of its value or more is not pinned
/// down by the drives (a factor of the base, in log space, for the multiplicative ones).
const UNIDENTIFIED: f64 = 0.15;

/// Whether a parameter of this relative standard deviation is pinned down (NaN is not).
fn identified_by(relative: f64) -> bool {
    relative.is_finite() && relative < UNIDENTIFIED
}

impl Cost<'_> {
    fn robot(&self, u: &[f64]) -> RobotDescription {
        let mut r = self.base.clone();
        for ((k, &b), &x) in self.knobs.iter().zip(&self.base_values).zip(u) {
            k.set(&mut r, k.value(b, x));
        }
        r
    }

    /// One more evaluation done: the progress bar moves (never to its end before the end).
    fn count(&self) {
        let done = self.evaluations.fetch_add(1, Ordering::Relaxed) + 1;
        let most = self.most.load(Ordering::Relaxed);
        (self.progress)(done.min(most - 1), most);
    }

    fn data_cost(&self, u: &[f64]) -> Result<f64, CalibrateError> {
        let errors = self.problem.errors(&self.robot(u), &self.fit_index)?;
        self.count();
        // A rollout that cannot start is the same for every candidate (placement does not
        // depend on the fitted parameters): leaving it out changes nothing.
        Ok(mean_cost(self.problem, &errors))
    }
}

/// Which parameters to fit for `drives`: the kinds asked for, the grip ones per material
/// driven on for at least `min_material_s`.
pub fn knobs_for(params: &CalibrateParams, coverage_s: &BTreeMap<String, f64>) -> Vec<Knob> {
    let mut knobs = Vec::new();
    for &kind in &params.fit {
        match kind {
            KnobKind::Separation
            | KnobKind::ResponseTime
            | KnobKind::SpeedGain
            | KnobKind::TorqueLimit
            | KnobKind::ComHeight => knobs.push(Knob::new(kind)),
            _ => {
                for (m, &s) in coverage_s {
                    if s >= params.min_material_s {
                        knobs.push(Knob::on(kind, m));
                    }
                }
            }
        }
    }
    knobs.sort();
    knobs.dedup();
    knobs
}

/// Seconds of each drive spent moving (a command in force) on each material.
fn coverage(drives: &[DriveData]) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    for d in drives.iter().filter(|d| !d.check) {
        for w in d.drive.samples.windows(2) {
            let dt = (w[1].t - w[0].t).min(rollout::MAX_GAP_S);
            if w[0].v != 0.0 || w[0].omega != 0.0 {
                *out.entry(d.terrain.material_at(w[0].x, w[0].y).to_string())
                    .or_insert(0.0) += dt;
            }
        }
    }
    out
}

/// A warning when the fitted description predicts `part` (data the fit never saw) worse
/// than the base at 3 s, by over 2 %: by its median, or by its 95th percentile over 20
/// predictions or more. The drives did not show enough of how the robot moves there, and
/// the fit learnt the drives instead.
pub fn worse_after(part: &str, e: &BeforeAfter) -> Option<String> {
    let cm = |m: f64| format!("{:.1} cm", 100.0 * m);
    let (b, a) = (&e.before, &e.after);
    let grew = |before: f64, after: f64| after > before * 1.02 + 1e-4;
    // A 95th percentile of fewer than 20 predictions is their largest error or next to it.
    let what = match (
        grew(b.median_3s_m, a.median_3s_m),
        a.n >= 20 && grew(b.p95_3s_m, a.p95_3s_m),
    ) {
        (false, false) => return None,
        (true, false) => format!("median {} -> {}", cm(b.median_3s_m), cm(a.median_3s_m)),
        (_, true) => format!("95th percentile {} -> {}", cm(b.p95_3s_m), cm(a.p95_3s_m)),
    };
    Some(format!(
        "the fit predicts {part} worse than the base description at 3 s ({what}, over {} \
         predictions): drive longer or over more of the ground, or fit fewer parameters \
         (--fit)",
        a.n
    ))
}

/// Mean over rollouts of the squared residuals.
fn mean_cost(problem: &Problem, errors: &[Option<RolloutError>]) -> f64 {
    let sum: f64 = errors
        .iter()
        .flatten()
        .map(|e| problem.residuals(e).iter().map(|r| r * r).sum::<f64>())
        .sum();
    sum / errors.len().max(1) as f64
}

#[cfg(test)]
mod tests;
