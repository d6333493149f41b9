//! The calibration's search: Nelder-Mead over the free parameters, and their uncertainty at
//! the optimum.

use super::rollout::RolloutError;
use super::{CalibrateError, Cost};
use argmin::core::{CostFunction, Executor};
use argmin::solver::neldermead::NelderMead;
use std::collections::BTreeMap;
use std::sync::atomic::Ordering;

/// The search has spent its evaluations (ends Nelder-Mead; the best point is kept).
#[derive(Debug, thiserror::Error)]
#[error("the search spent its evaluations")]
struct BudgetSpent;

/// The cost as argmin's executor owns it (it takes its problem by value), over the
/// coordinates `free`; the others stay as in `from`.
struct Search<'a, 'b> {
    cost: &'a Cost<'b>,
    from: &'a [f64],
    free: &'a [usize],
}

impl Search<'_, '_> {
    /// The full search coordinates of the free ones `v`.
    fn full(&self, v: &[f64]) -> Vec<f64> {
        let mut u = self.from.to_vec();
        for (&i, &x) in self.free.iter().zip(v) {
            u[i] = x;
        }
        u
    }
}

impl CostFunction for Search<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, v: &Self::Param) -> Result<f64, argmin::core::Error> {
        let c = self.cost;
        if c.evaluations.load(Ordering::Relaxed) >= c.stop_at.load(Ordering::Relaxed) {
            return Err(BudgetSpent.into());
        }
        let u = &self.full(v);
        let prior: f64 = u.iter().map(|x| x * x).sum::<f64>() * c.prior;
        let total = c.data_cost(u)? + prior;
        if let Ok(mut best) = c.best.lock() {
            if best.as_ref().is_none_or(|(_, b)| total < *b) {
                *best = Some((u.clone(), total));
            }
        }
        Ok(total)
    }
}

/// Nelder-Mead from `from` over the knobs `free` (the others held where `from` has them),
/// for at most `budget` evaluations: the best point it saw (`from` if none was better),
/// with its cost (`None` if it saw none).
pub(super) fn search(
    cost: &Cost,
    from: &[f64],
    free: &[usize],
    budget: usize,
    base_cost: f64,
) -> Result<(Vec<f64>, Option<f64>), CalibrateError> {
    let start: Vec<f64> = free.iter().map(|&i| from[i]).collect();
    // A simplex of 20 % steps (in log space) round the start.
    let mut simplex = vec![start.clone()];
    for (k, &i) in free.iter().enumerate() {
        let mut v = start.clone();
        v[k] += if cost.knobs[i].multiplicative() {
            0.2
        } else {
            0.05
        };
        simplex.push(v);
    }
    if let Ok(mut best) = cost.best.lock() {
        *best = None;
    }
    cost.stop_at.store(
        cost.evaluations.load(Ordering::Relaxed) + budget,
        Ordering::Relaxed,
    );
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(1e-5 * base_cost)
        .map_err(|e| CalibrateError::NothingToFit(e.to_string()))?;
    let problem = Search { cost, from, free };
    if let Err(e) = Executor::new(problem, solver)
        .configure(|s| s.max_iters(budget as u64))
        .run()
    {
        // The cost function's own errors (a world that cannot be built) come out here;
        // a spent budget only ends the search.
        if !e.is::<BudgetSpent>() {
            let message = e.to_string();
            return Err(match e.downcast::<CalibrateError>() {
                Ok(c) => c,
                Err(_) => CalibrateError::NothingToFit(message),
            });
        }
    }
    Ok(match cost.best.lock() {
        Ok(best) => best
            .as_ref()
            .map_or((from.to_vec(), None), |(u, c)| (u.clone(), Some(*c))),
        Err(_) => (from.to_vec(), None),
    })
}

/// Nelder-Mead from each of `starts` (best first; the budget shared out evenly, what one
/// search leaves unspent going to the next): the best point any of them found. The cost
/// has more than one valley (a heavy robot's slow turns are a low grip or weak motors),
/// and one local search finds the valley it starts in.
pub(super) fn multi_start(
    cost: &Cost,
    starts: &[(Vec<f64>, f64)],
    free: &[usize],
    budget: usize,
    base_cost: f64,
) -> Result<Vec<f64>, CalibrateError> {
    let Some(first) = starts.first() else {
        return Err(CalibrateError::NothingToFit(
            "no start to search from".into(),
        ));
    };
    let mut best = first.clone();
    let mut left = budget;
    for (k, (start, at_start)) in starts.iter().enumerate() {
        let share = left / (starts.len() - k);
        let before = cost.evaluations.load(Ordering::Relaxed);
        let (u, found) = search(cost, start, free, share, base_cost)?;
        left = left.saturating_sub(cost.evaluations.load(Ordering::Relaxed) - before);
        let c = found.unwrap_or(*at_start);
        if c < best.1 {
            best = (u, c);
        }
    }
    Ok(best.0)
}

/// Points of the coarse scan per parameter ([`scan_start`]).
pub(super) const SCAN_POINTS: usize = 6;

/// Starts for the search, found by a coarse scan: each parameter in `free` alone at
/// [`SCAN_POINTS`] points spread over its whole range (log-spaced for the factors), the
/// others at `from`. The starts are `from`, every parameter's best point that beat it
/// together, and the single best point of the scan alone; distinct, each with its cost,
/// the cheapest first. A robot far from the base (a heavy one whose motors, not its grip,
/// limit its turns) sits where the cost round the base is flat, and Nelder-Mead's small
/// steps from there find nothing.
pub(super) fn scan_starts(
    cost: &Cost,
    from: &[f64],
    free: &[usize],
) -> Result<Vec<(Vec<f64>, f64)>, CalibrateError> {
    let total = |u: &[f64]| -> Result<f64, CalibrateError> {
        let prior: f64 = u.iter().map(|x| x * x).sum::<f64>() * cost.prior;
        Ok(cost.data_cost(u)? + prior)
    };
    let at_from = total(from)?;
    let mut together = from.to_vec();
    let mut single = (from.to_vec(), at_from);
    for &i in free {
        let k = &cost.knobs[i];
        let base = cost.base_values[i];
        let (lo, hi) = k.bounds(cost.base);
        let (a, b) = if k.multiplicative() {
            ((lo / base).ln(), (hi / base).ln())
        } else {
            (lo - base, hi - base)
        };
        let mut best = (from[i], at_from);
        for j in 0..SCAN_POINTS {
            // Inside the range, not on its ends (the description clamps there).
            let x = a + (b - a) * (j as f64 + 0.5) / SCAN_POINTS as f64;
            let mut u = from.to_vec();
            u[i] = x;
            let c = total(&u)?;
            if c < best.1 {
                best = (x, c);
            }
            if c < single.1 {
                single = (u, c);
            }
        }
        together[i] = best.0;
    }
    let mut starts = vec![(from.to_vec(), at_from)];
    if together != from {
        let c = total(&together)?;
        starts.push((together, c));
    }
    if starts.iter().all(|(u, _)| *u != single.0) {
        starts.push(single);
    }
    starts.sort_by(|a, b| a.1.total_cmp(&b.1));
    Ok(starts)
}

/// Standard deviation of each search coordinate in `free` at the optimum `u` (the others
/// held, in `free`'s order): the Gauss-Newton
/// curvature of the residuals (central differences), and the spread of
/// the gradient over clusters of overlapping rollouts (a sandwich estimator, so that
/// correlated errors do not pass for independent evidence).
pub(super) fn uncertainty(
    cost: &Cost,
    u: &[f64],
    at_optimum: &[Option<RolloutError>],
    free: &[usize],
) -> Result<Vec<f64>, CalibrateError> {
    let p = free.len();
    let problem = cost.problem;
    let usable: Vec<usize> = cost
        .fit_index
        .iter()
        .copied()
        .filter(|&i| at_optimum[i].is_some())
        .collect();
    let r0: Vec<Vec<f64>> = usable
        .iter()
        .map(|&i| match &at_optimum[i] {
            Some(e) => problem.residuals(e),
            None => vec![0.0; 3 * problem.horizons.len()],
        })
        .collect();
    // Errors of `usable`, in its order.
    let residuals = |errors: &[Option<RolloutError>]| -> Vec<Vec<f64>> {
        errors
            .iter()
            .map(|e| match e {
                Some(e) => problem.residuals(e),
                None => vec![0.0; 3 * problem.horizons.len()],
            })
            .collect()
    };
    let step = 0.05;
    // Jacobian rows per rollout: d r / d u_j.
    let mut jac: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); p]; usable.len()];
    for (j, &knob) in free.iter().enumerate() {
        let mut plus = u.to_vec();
        plus[knob] += step;
        let mut minus = u.to_vec();
        minus[knob] -= step;
        let rp = residuals(&problem.errors(&cost.robot(&plus), &usable)?);
        cost.count();
        let rm = residuals(&problem.errors(&cost.robot(&minus), &usable)?);
        cost.count();
        for (k, row) in jac.iter_mut().enumerate() {
            row[j] = rp[k]
                .iter()
                .zip(&rm[k])
                .map(|(a, b)| (a - b) / (2.0 * step))
                .collect();
        }
    }
    let mut a = nalgebra::DMatrix::<f64>::zeros(p, p);
    let mut clusters: BTreeMap<usize, nalgebra::DVector<f64>> = BTreeMap::new();
    for (k, &i) in usable.iter().enumerate() {
        let g = clusters
            .entry(problem.rollouts[i].cluster)
            .or_insert_with(|| nalgebra::DVector::zeros(p));
        for a_i in 0..p {
            for (m, r) in r0[k].iter().enumerate() {
                g[a_i] += jac[k][a_i][m] * r;
            }
            for a_j in 0..p {
                a[(a_i, a_j)] += jac[k][a_i]
                    .iter()
                    .zip(&jac[k][a_j])
                    .map(|(x, y)| x * y)
                    .sum::<f64>();
            }
        }
    }
    let mut b = nalgebra::DMatrix::<f64>::zeros(p, p);
    for g in clusters.values() {
        b += g * g.transpose();
    }
    // Without the prior: a parameter the drives do not show has no curvature, and so a
    // large uncertainty (the prior only keeps the search from wandering).
    let scale = (0..p).map(|i| a[(i, i)]).fold(0.0, f64::max).max(1e-300);
    let inv = a
        .clone()
        .pseudo_inverse(1e-12 * scale)
        .map_err(|e| CalibrateError::NothingToFit(e.to_string()))?;
    let cov = &inv * b * &inv;
    // A parameter that changes no residual at all has no curvature: the drives say
    // nothing of it (its pseudo-inverse's zero is no certainty).
    Ok((0..p)
        .map(|i| {
            if a[(i, i)] <= 1e-12 * scale || a[(i, i)] == 0.0 {
                f64::INFINITY
            } else {
                cov[(i, i)].max(0.0).sqrt()
            }
        })
        .collect())
}
