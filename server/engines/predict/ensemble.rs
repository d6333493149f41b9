//! An ensemble of futures: the held command simulated N times, each with what is uncertain
//! drawn from its spread (the ground's friction, the ADRC's slip estimate, the measured
//! pose, the link's delay), and what they have in common: the share that fail, the
//! earliest failure and the envelope of where the robot may be.
//!
//! Draw 0 is always the nominal future (nothing perturbed): the line the dashboard draws
//! and the verdict of one prediction, so an ensemble of one is today's predictor.

use super::{Correction, Failure, Prediction, Predictor, StartState, UnknownReason, Verdict};
use crate::geom::wrap_angle;
use rand::{rngs::StdRng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// Tunables of the ensemble.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnsembleParams {
    /// Futures per judged command, the nominal one included. Default 32; 1 is one line.
    pub n: usize,
    /// Relative spread (1 sigma) of every material's friction. Default 0.1: a material's
    /// friction is known to about 10 % (wet or dry, dusty or clean).
    pub friction_spread: f64,
    /// A command is safe while at most this share of its futures fail. Default 0.05.
    pub safe_share: f64,
}

impl Default for EnsembleParams {
    fn default() -> Self {
        Self {
            n: 32,
            friction_spread: 0.1,
            safe_share: 0.05,
        }
    }
}

impl EnsembleParams {
    /// How many of `n` futures may fail for a command to count as safe.
    pub fn allowed_failures(&self, n: usize) -> usize {
        (self.safe_share * n as f64 + 1e-9).floor() as usize
    }

    /// The factor on every material's friction of a future whose draw is `z` (standard
    /// normal): `1 + spread · z`, kept between 0.3 and 2.
    pub fn friction_factor(&self, z: f64) -> f64 {
        (1.0 + self.friction_spread * z).clamp(0.3, 2.0)
    }
}

/// How uncertain the start of a prediction is (1 sigma each).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Spread {
    /// Of the measured position (m) and heading (rad).
    pub pose_m: f64,
    pub yaw_rad: f64,
    /// Of the lead by which the start is advanced for the link's delay (s).
    pub lead_s: f64,
    /// Of the ADRC's α (3) and β (3), where it corrects the command.
    pub correction: Option<[f64; 6]>,
}

/// What one future perturbs: standard normal variates, scaled by the spread when applied.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Draw {
    pub friction: f64,
    pub pose: [f64; 3],
    pub lead: f64,
    pub correction: [f64; 6],
}

/// The nominal future's draw: nothing perturbed.
pub const NOMINAL: Draw = Draw {
    friction: 0.0,
    pose: [0.0; 3],
    lead: 0.0,
    correction: [0.0; 6],
};

/// `n` draws, the first nominal (all zero); the same `seed` gives the same draws, so that
/// the commands of a fan are compared on the same futures.
pub fn draws(n: usize, seed: u64) -> Vec<Draw> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut z = || -> f64 {
        let v: f64 = StandardNormal.sample(&mut rng);
        // Beyond 3 sigma is not a future worth planning for; it only adds noise.
        v.clamp(-3.0, 3.0)
    };
    (0..n.max(1))
        .map(|i| {
            if i == 0 {
                return NOMINAL;
            }
            Draw {
                friction: z(),
                pose: [z(), z(), z()],
                lead: z(),
                correction: std::array::from_fn(|_| z()),
            }
        })
        .collect()
}

/// The predictor and start of future `draw`: friction scaled, the start moved within the
/// pose noise and along the measured motion for the delay's spread, the ADRC's correction
/// drawn from the filter's covariance (only the parts it applies).
pub fn perturb(
    predictor: &Predictor,
    start: &StartState,
    draw: &Draw,
    spread: &Spread,
    params: &EnsembleParams,
) -> (Predictor, StartState) {
    if *draw == NOMINAL {
        return (predictor.clone(), *start);
    }
    let correction = match (predictor.correction, spread.correction) {
        (Some(c), Some(sd)) => {
            let (mut alpha, mut beta) = (c.alpha, c.beta);
            for k in 0..3 {
                if alpha[k] != 1.0 {
                    alpha[k] = (alpha[k] + sd[k] * draw.correction[k]).max(0.1);
                }
                if beta[k] != 0.0 {
                    beta[k] += sd[3 + k] * draw.correction[3 + k];
                }
            }
            Some(Correction { alpha, beta })
        }
        (c, _) => c,
    };
    // One copy of the predictor (its template world) per future.
    let p = Predictor {
        friction_scale: params.friction_factor(draw.friction),
        correction,
        ..predictor.clone()
    };
    let mut s = *start;
    s.pose.x += spread.pose_m * draw.pose[0];
    s.pose.y += spread.pose_m * draw.pose[1];
    s.pose.yaw = wrap_angle(s.pose.yaw + spread.yaw_rad * draw.pose[2]);
    let lead = spread.lead_s * draw.lead;
    if lead != 0.0 {
        s.pose = crate::geom::advance(s.pose, s.twist, lead);
    }
    (p, s)
}

/// The futures of one command, as judged.
#[derive(Debug, Clone)]
pub struct Futures {
    /// Every future that ran, the nominal one (draw 0, which always runs) first.
    pub members: Vec<Prediction>,
    /// Futures that were not run: stopped early (enough had failed to call the command
    /// unsafe) or past the deadline.
    pub skipped: usize,
}

impl Futures {
    /// The nominal future.
    pub fn nominal(&self) -> &Prediction {
        &self.members[0]
    }

    /// The nominal future, taken.
    pub fn into_nominal(mut self) -> Prediction {
        self.members.swap_remove(0)
    }

    pub fn failed(&self) -> usize {
        self.members
            .iter()
            .filter(|p| p.verdict.is_failure())
            .count()
    }

    /// Safe: the nominal future neither fails nor enters unobserved ground, and at most the
    /// allowed share of the futures that ran failed, none of them `unknown`. The futures
    /// can only make a command less safe than its nominal line: those the cycle had no time
    /// for are not counted either way (with fewer than 20 run, one failure is too many).
    pub fn safe(&self, params: &EnsembleParams) -> bool {
        self.nominal().verdict == Verdict::Ok
            && self.failed() <= params.allowed_failures(self.members.len())
            && !self.members.iter().any(|p| p.verdict == Verdict::Unknown)
    }
}

/// Which futures [`run`] runs and when it stops: the draws, how far they spread, the
/// ensemble's rules, whether to skip the rest once the command is unsafe, and a deadline.
#[derive(Debug, Clone, Copy)]
pub struct RunPlan<'a> {
    pub draws: &'a [Draw],
    pub spread: &'a Spread,
    pub params: &'a EnsembleParams,
    pub stop_unsafe: bool,
    pub deadline: Option<Instant>,
}

/// Runs `job` on the futures of `draws` on `pool`. With `stop_unsafe`, futures not yet
/// started once more than the allowed share failed are skipped (the command is unsafe
/// whatever they show). Futures not started by `deadline` are skipped, and so are those the
/// predictor's own deadline ([`Predictor::with_deadline`]) stopped half-way. The nominal
/// future always runs.
pub fn run<F>(
    pool: &rayon::ThreadPool,
    predictor: &Predictor,
    start: &StartState,
    plan: &RunPlan,
    job: F,
) -> Futures
where
    F: Fn(&Predictor, &StartState) -> Prediction + Sync,
{
    let RunPlan {
        draws,
        spread,
        params,
        stop_unsafe,
        deadline,
    } = *plan;
    let allowed = params.allowed_failures(draws.len());
    let failures = AtomicUsize::new(0);
    let results: Vec<Option<Prediction>> = pool.install(|| {
        draws
            .par_iter()
            .enumerate()
            .map(|(i, d)| {
                if i > 0
                    && ((stop_unsafe && failures.load(Ordering::Relaxed) > allowed)
                        || deadline.is_some_and(|at| Instant::now() > at))
                {
                    return None;
                }
                let (p, s) = perturb(predictor, start, d, spread, params);
                let out = job(&p, &s);
                // A future the predictor's deadline stopped half-way shows nothing: skipped,
                // like one not started. (The nominal one stays, `unknown`.)
                if i > 0 && out.reason == Some(UnknownReason::OverBudget) {
                    return None;
                }
                if out.verdict.is_failure() {
                    failures.fetch_add(1, Ordering::Relaxed);
                }
                Some(out)
            })
            .collect()
    });
    let skipped = results.iter().filter(|r| r.is_none()).count();
    let members: Vec<Prediction> = results.into_iter().flatten().collect();
    Futures { members, skipped }
}

/// The envelope at one time: where the futures still going are, about their mean.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct EnvelopePoint {
    /// Seconds from the start of the prediction.
    pub t: f64,
    /// The futures' mean position and heading.
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    /// How far the futures reach to the left (positive) and right (negative) of the mean,
    /// across the mean heading (m).
    pub left: f64,
    pub right: f64,
    /// How far they reach ahead of (positive) and behind (negative) the mean (m).
    pub ahead: f64,
    pub behind: f64,
    /// The share of all futures that failed by now (0 to 1).
    pub failed: f64,
    /// The predictor's own error at this time (m): what the futures do not sample. The live
    /// trust figure's 95th percentile once it has one ([`Ensemble::widen_by_model`]), else
    /// 0. The band is drawn this much wider on every side.
    pub model_m: f64,
}

impl EnvelopePoint {
    /// Whether (x, y) is within the envelope, widened by `margin` (m) on every side.
    pub fn contains(&self, x: f64, y: f64, margin: f64) -> bool {
        let (along, across) = self.offset(x, y);
        along <= self.ahead + margin
            && along >= self.behind - margin
            && across <= self.left + margin
            && across >= self.right - margin
    }

    /// (along, across) of (x, y) from the mean, in the mean heading's frame.
    pub fn offset(&self, x: f64, y: f64) -> (f64, f64) {
        let (dx, dy) = (x - self.x, y - self.y);
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        (dx * c + dy * s, -dx * s + dy * c)
    }
}

/// The ensemble of the held command, as the dashboard gets it.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Ensemble {
    /// Futures simulated (the nominal one included).
    pub n: usize,
    /// Futures asked for; more than `n` when the cycle ran out of time.
    pub requested: usize,
    /// How many failed, and their share of `n` (0 to 1).
    pub failed: usize,
    pub failure_share: f64,
    /// The most common failure among them, and the earliest one.
    pub kind: Option<Verdict>,
    pub earliest: Option<Failure>,
    /// Whether the command is safe on them ([`Futures::safe`]).
    pub safe: bool,
    /// Where the futures go, every `sample_period_s`, while any is still going.
    pub envelope: Vec<EnvelopePoint>,
}

impl Ensemble {
    /// What `futures` (of a held command, all run unless out of time) say together.
    pub fn of(
        futures: &Futures,
        params: &EnsembleParams,
        requested: usize,
        period_s: f64,
    ) -> Ensemble {
        let members = &futures.members;
        let n = members.len();
        let failures: Vec<&Failure> = members
            .iter()
            .filter(|p| p.verdict.is_failure())
            .filter_map(|p| p.failure.as_ref())
            .collect();
        let mut counts: Vec<(Verdict, usize)> = Vec::new();
        for f in &failures {
            match counts.iter_mut().find(|(k, _)| *k == f.kind) {
                Some((_, c)) => *c += 1,
                None => counts.push((f.kind, 1)),
            }
        }
        let kind = counts.iter().max_by_key(|(_, c)| *c).map(|(k, _)| *k);
        let earliest = failures.iter().min_by(|a, b| a.t.total_cmp(&b.t)).copied();
        Ensemble {
            n,
            requested,
            failed: failures.len(),
            failure_share: if n == 0 {
                0.0
            } else {
                failures.len() as f64 / n as f64
            },
            kind,
            earliest: earliest.copied(),
            safe: futures.safe(params),
            envelope: envelope(members, period_s),
        }
    }

    /// Widens the envelope by the model's own error, given at 1, 2 and 3 s (m): linear in
    /// between, from 0 at the start, and in proportion past 3 s.
    pub fn widen_by_model(&mut self, at_1_2_3_s: [f64; 3]) {
        let [e1, e2, e3] = at_1_2_3_s.map(|e| if e.is_finite() { e.max(0.0) } else { 0.0 });
        for p in &mut self.envelope {
            let t = p.t.max(0.0);
            p.model_m = if t <= 1.0 {
                e1 * t
            } else if t <= 2.0 {
                e1 + (e2 - e1) * (t - 1.0)
            } else if t <= 3.0 {
                e2 + (e3 - e2) * (t - 2.0)
            } else {
                e3 * t / 3.0
            };
        }
    }
}

/// The envelope of `members` every `period_s`.
pub fn envelope(members: &[Prediction], period_s: f64) -> Vec<EnvelopePoint> {
    let n = members.len();
    if n == 0 || period_s.is_nan() || period_s <= 0.0 {
        return Vec::new();
    }
    let horizon = members.iter().map(|p| p.horizon_s).fold(0.0, f64::max);
    let steps = (horizon / period_s).round() as usize;
    let mut out = Vec::with_capacity(steps + 1);
    for k in 0..=steps {
        let t = k as f64 * period_s;
        let at: Vec<(f64, f64, f64)> = members
            .iter()
            .filter_map(|p| {
                p.trajectory
                    .iter()
                    .find(|q| (q.t - t).abs() < period_s * 0.25)
                    .map(|q| (q.x, q.y, q.yaw))
            })
            .collect();
        if at.is_empty() {
            break;
        }
        let m = at.len() as f64;
        let x = at.iter().map(|a| a.0).sum::<f64>() / m;
        let y = at.iter().map(|a| a.1).sum::<f64>() / m;
        let yaw = at
            .iter()
            .map(|a| a.2.sin())
            .sum::<f64>()
            .atan2(at.iter().map(|a| a.2.cos()).sum::<f64>());
        let mut e = EnvelopePoint {
            t,
            x,
            y,
            yaw,
            left: 0.0,
            right: 0.0,
            ahead: 0.0,
            behind: 0.0,
            model_m: 0.0,
            failed: members
                .iter()
                .filter(|p| p.verdict.is_failure() && p.failure.is_some_and(|f| f.t <= t + 1e-9))
                .count() as f64
                / n as f64,
        };
        for &(px, py, _) in &at {
            let (along, across) = e.offset(px, py);
            e.left = e.left.max(across);
            e.right = e.right.min(across);
            e.ahead = e.ahead.max(along);
            e.behind = e.behind.min(along);
        }
        out.push(e);
    }
    out
}

/// A command's spread of starts where nothing is measured about the link or the filter: the
/// pose noise of the robot's sensors.
pub fn sensor_spread(predictor: &Predictor) -> Spread {
    let s = predictor.robot().sensors;
    Spread {
        pose_m: s.pose_noise_m,
        yaw_rad: s.pose_noise_rad,
        ..Spread::default()
    }
}

#[cfg(test)]
mod tests;
