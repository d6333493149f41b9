//! The calibration itself ([`calibrate`]), step by step: the rollouts of the drives, the
//! search and its uncertainty round by round, and the report.

use super::honest;
use super::rollout::{self, ErrorStats, Part, RolloutError};
use super::search::{multi_start, scan_starts, search, uncertainty, SCAN_POINTS};
use super::{
    coverage, identified_by, knobs_for, mean_cost, worse_after, BeforeAfter, CalibrateError,
    CalibrateParams, Calibration, Cost, DriveData, DriveSummary, FittedParam, Knob, Problem,
    Progress,
};
use crate::robot::RobotDescription;
use crate::terrain::Terrain;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Fits `base` to `drives`.
pub fn calibrate(
    drives: &[DriveData],
    base: &RobotDescription,
    params: &CalibrateParams,
    progress: Progress,
) -> Result<Calibration, CalibrateError> {
    let began = Instant::now();
    let (problem, summaries) = problem_of(drives, params);
    let fit_index = fit_index_of(&problem, params)?;
    let coverage_s = coverage(drives);
    let knobs = knobs_for(params, &coverage_s);
    if knobs.is_empty() {
        return Err(CalibrateError::NothingToFit(format!(
            "no parameter of {:?} applies to these drives (a material needs {} s of moving \
             drive on it)",
            params.fit, params.min_material_s
        )));
    }
    let base_values: Vec<f64> = knobs.iter().map(|k| k.get(base)).collect();
    let evaluations = AtomicUsize::new(0);
    let (budget, most, refit_budget) = budgets(params, knobs.len());
    let mut cost = Cost {
        problem: &problem,
        fit_index: fit_index.clone(),
        knobs: &knobs,
        base,
        base_values: base_values.clone(),
        prior: 0.0,
        evaluations: &evaluations,
        stop_at: AtomicUsize::new(budget),
        most: AtomicUsize::new(most),
        progress,
        best: std::sync::Mutex::new(None),
    };
    let before_errors = problem.all_errors(base)?;
    cost.count();
    let base_cost = base_cost_of(&problem, &fit_index, &before_errors)?;
    cost.prior = params.prior_weight * base_cost;

    let mut rounds = search_rounds(&cost, base_cost, budget, refit_budget)?;
    // The last free one may still be unidentified: it too goes back to its base.
    let identified: Vec<bool> = (0..knobs.len())
        .map(|i| {
            rounds.free.contains(&i)
                && (identified_by(rounds.relative[i]) || rounds.by_held_out.contains(&i))
        })
        .collect();
    let (fitted, after_errors) = keep_identified(
        &cost,
        &rounds.u,
        &identified,
        rounds.searched.clone(),
        std::mem::take(&mut rounds.at_optimum),
    )?;
    let out_params = fitted_params(&knobs, &base_values, &rounds, &identified, &fitted);
    let done = evaluations.load(Ordering::Relaxed);
    let most = cost.most.load(Ordering::Relaxed);
    progress(most, most);
    let (fit, held_out, check) = before_and_after(&problem, &before_errors, &after_errors);
    let point_turns = honest::point_turns(&problem.rollouts, &after_errors, &problem.horizons);
    let improved = honest::improved(&held_out);
    let warnings = [
        worse_after("the held-out quarters", &held_out),
        check
            .as_ref()
            .and_then(|c| worse_after("the --held-out drives", c)),
        (!improved).then(|| honest::not_improved(&held_out, point_turns.as_ref())),
    ]
    .into_iter()
    .flatten()
    .collect();
    Ok(Calibration {
        params: out_params,
        improved,
        point_turns,
        held_out,
        check,
        fit,
        warnings,
        coverage_s,
        drives: summaries,
        evaluations: done,
        compute_s: began.elapsed().as_secs_f64(),
        robot: fitted,
    })
}

/// The rollouts of `drives` and the ground they run on, with one terrain per distinct
/// ground (drives often share one), and a summary of each drive.
fn problem_of(drives: &[DriveData], params: &CalibrateParams) -> (Problem, Vec<DriveSummary>) {
    let mut terrains: Vec<Arc<Terrain>> = Vec::new();
    let mut rollouts = Vec::new();
    let mut summaries = Vec::new();
    let mut cluster = 0;
    for (k, d) in drives.iter().enumerate() {
        let ti = match terrains.iter().position(|t| Arc::ptr_eq(t, &d.terrain)) {
            Some(i) => i,
            None => {
                terrains.push(d.terrain.clone());
                terrains.len() - 1
            }
        };
        let tags = rollout::Tags {
            drive: k,
            terrain: ti,
            check: d.check,
            first_cluster: cluster,
        };
        let rs = rollout::rollouts(&d.drive, &d.terrain, &params.layout, &tags);
        cluster = rs.iter().map(|r| r.cluster + 1).max().unwrap_or(cluster);
        let count = |p: Part| rs.iter().filter(|r| r.part == p).count();
        let s = &d.drive.samples;
        summaries.push(DriveSummary {
            source: d.drive.source.clone(),
            terrain: d.terrain.name.clone(),
            duration_s: s.last().map_or(0.0, |l| l.t - s[0].t),
            fit_rollouts: count(Part::Fit),
            held_out_rollouts: count(Part::HeldOut),
            check_rollouts: count(Part::Check),
        });
        rollouts.extend(rs);
    }
    let problem = Problem {
        predict: params.predict,
        terrains,
        rollouts,
        horizons: params.layout.horizons,
        heading_weight_m: params.heading_weight_m,
    };
    (problem, summaries)
}

/// The rollouts fitted on, by index; refused when there are fewer than 10.
fn fit_index_of(problem: &Problem, params: &CalibrateParams) -> Result<Vec<usize>, CalibrateError> {
    let fit_index: Vec<usize> = (0..problem.rollouts.len())
        .filter(|&i| problem.rollouts[i].part == Part::Fit)
        .collect();
    if fit_index.len() < 10 {
        return Err(CalibrateError::NoData(format!(
            "only {} start points to fit on: calibration needs at least 10 (about {:.0} s of \
             moving drive in the first three quarters of the drives, with no gaps over {} s)",
            fit_index.len(),
            10.0 * params.layout.every_s + params.layout.horizons[2],
            rollout::MAX_GAP_S
        )));
    }
    Ok(fit_index)
}

/// The evaluations the first search may spend, the most the whole calibration may take,
/// and what each search after the first may spend, for `n` parameters.
fn budgets(params: &CalibrateParams, n: usize) -> (usize, usize, usize) {
    let budget = params
        .max_evaluations
        .unwrap_or((60 * n).max(150))
        .max(n + 2);
    // The search (the coarse scan's evaluations among its own), two more per parameter
    // for the uncertainty, three for the reports (and a shorter search for each parameter
    // the drives turn out not to pin down).
    let most = budget + 2 * n + 3;
    let refit_budget = (budget / 2).max(n + 2);
    (budget, most, refit_budget)
}

/// The base description's cost on the fitted rollouts (`before_errors` of every rollout);
/// refused when fewer than 10 of them put the robot on the ground.
fn base_cost_of(
    problem: &Problem,
    fit_index: &[usize],
    before_errors: &[Option<RolloutError>],
) -> Result<f64, CalibrateError> {
    let fit_before: Vec<_> = fit_index
        .iter()
        .map(|&i| before_errors[i].clone())
        .collect();
    // Start points the robot cannot be put at (off the terrain, inside an obstacle): a
    // drive on other ground than the one named.
    let placed = fit_before.iter().filter(|e| e.is_some()).count();
    if placed < 10 {
        let names: Vec<&str> = problem.terrains.iter().map(|t| t.name.as_str()).collect();
        return Err(CalibrateError::NoData(format!(
            "only {placed} of {} start points put the robot on the ground of {}: is that              the terrain the drives were on (a CSV names it after an @, or with --terrain)?",
            fit_before.len(),
            names.join(", ")
        )));
    }
    Ok(mean_cost(problem, &fit_before))
}

/// Where the searches left the parameters.
struct Rounds {
    /// The search coordinates at the end (0, the base, for each parameter taken out).
    u: Vec<f64>,
    /// The parameters still free in the last search.
    free: Vec<usize>,
    /// Each parameter's standard deviation (search coordinates) and its relative one, from
    /// the last search it was free in.
    stds: Vec<f64>,
    relative: Vec<f64>,
    /// Where each search left each parameter: the last one it was free in.
    wandered: Vec<f64>,
    /// The description at `u`, and the errors of every rollout for it.
    searched: RobotDescription,
    at_optimum: Vec<Option<RolloutError>>,
    /// Parameters kept though their spread is wide: the held-out quarters are worse
    /// without them.
    by_held_out: Vec<usize>,
}

/// Holding a parameter back at its base must make the held-out quarters' cost worse by
/// more than this share for the held-out quarters to count as pinning it down.
const HELD_OUT_EVIDENCE: f64 = 0.05;

/// Whether the held-out quarters show parameter `i`: their cost at `u` against at `u`
/// with `i` back at its base. One evaluation of the held-out rollouts.
fn shown_by_held_out(cost: &Cost, u: &[f64], i: usize) -> Result<bool, CalibrateError> {
    let problem = cost.problem;
    let held: Vec<usize> = (0..problem.rollouts.len())
        .filter(|&k| problem.rollouts[k].part == rollout::Part::HeldOut)
        .collect();
    if held.len() < 5 {
        return Ok(false);
    }
    let mut without = u.to_vec();
    without[i] = 0.0;
    let with_it = mean_cost(problem, &problem.errors(&cost.robot(u), &held)?);
    let back = mean_cost(problem, &problem.errors(&cost.robot(&without), &held)?);
    cost.most.fetch_add(1, Ordering::Relaxed);
    cost.count();
    Ok(back > (1.0 + HELD_OUT_EVIDENCE) * with_it)
}

/// The search, then its uncertainty. What the drives do not pin down is held at its base
/// value, one parameter at a time (the least certain first), and the rest searched
/// again without it: two parameters that explain the same motion (the tracks'
/// separation and the grips' sideways scale both set the turning) each look uncertain
/// together, and resetting both, or one while the other stays where it compensated,
/// would undo what the fit found.
fn search_rounds(
    cost: &Cost,
    base_cost: f64,
    budget: usize,
    refit_budget: usize,
) -> Result<Rounds, CalibrateError> {
    let (problem, knobs) = (cost.problem, cost.knobs);
    let zero = vec![0.0; knobs.len()];
    let mut u = zero.clone();
    let mut free: Vec<usize> = (0..knobs.len()).collect();
    let mut stds = vec![f64::INFINITY; knobs.len()];
    let mut relative = vec![f64::INFINITY; knobs.len()];
    let mut round_budget = budget;
    let mut wandered = zero.clone();
    let mut by_held_out = Vec::new();
    let mut first = true;
    let (searched, at_optimum) = loop {
        if base_cost > 0.0 {
            // The first search starts from the base and from the coarse scan's best points
            // (more than one valley), when its budget leaves room for the scan; the
            // refits start from where the last search ended.
            let scan = SCAN_POINTS * free.len() + 2;
            if std::mem::take(&mut first) && round_budget >= 3 * scan {
                let starts = scan_starts(cost, &u, &free)?;
                round_budget -= scan;
                u = multi_start(cost, &starts, &free, round_budget, base_cost)?;
            } else {
                u = search(cost, &u, &free, round_budget, base_cost)?.0;
            }
        }
        let searched = cost.robot(&u);
        let at_optimum = problem.all_errors(&searched)?;
        cost.count();
        let sd = uncertainty(cost, &u, &at_optimum, &free)?;
        for (&i, &sd) in free.iter().zip(&sd) {
            wandered[i] = u[i];
            stds[i] = sd;
            relative[i] = if knobs[i].multiplicative() {
                sd
            } else {
                sd / knobs[i].value(0.0, u[i]).abs().max(0.05)
            };
        }
        let mut unsure: Vec<usize> = free
            .iter()
            .copied()
            .filter(|&i| !identified_by(relative[i]) && !by_held_out.contains(&i))
            .collect();
        unsure.sort_by(|&a, &b| relative[b].total_cmp(&relative[a]));
        // The least certain the held-out quarters do not show goes back to its base.
        let mut worst = None;
        for i in unsure {
            if shown_by_held_out(cost, &u, i)? {
                by_held_out.push(i);
            } else {
                worst = Some(i);
                break;
            }
        }
        match worst {
            Some(i) if free.len() > 1 => {
                free.retain(|&k| k != i);
                u[i] = 0.0;
                round_budget = refit_budget;
                cost.most
                    .fetch_add(round_budget + 2 * free.len() + 1, Ordering::Relaxed);
            }
            _ => break (searched, at_optimum),
        }
    };
    Ok(Rounds {
        u,
        free,
        stds,
        relative,
        wandered,
        searched,
        at_optimum,
        by_held_out,
    })
}

/// The fitted description, each parameter not `identified` back at its base, and the
/// errors of every rollout for it: the last search's (`searched` at `u`, with its errors
/// `at_optimum`) when nothing went back.
fn keep_identified(
    cost: &Cost,
    u: &[f64],
    identified: &[bool],
    searched: RobotDescription,
    at_optimum: Vec<Option<RolloutError>>,
) -> Result<(RobotDescription, Vec<Option<RolloutError>>), CalibrateError> {
    let kept: Vec<f64> = u
        .iter()
        .zip(identified)
        .map(|(&x, &ok)| if ok { x } else { 0.0 })
        .collect();
    Ok(if kept == u {
        (searched, at_optimum)
    } else {
        let r = cost.robot(&kept);
        let e = cost.problem.all_errors(&r)?;
        cost.count();
        (r, e)
    })
}

/// Each fitted parameter as reported, by robot description field, from where the searches
/// left each (`rounds`).
fn fitted_params(
    knobs: &[Knob],
    base_values: &[f64],
    rounds: &Rounds,
    identified: &[bool],
    fitted: &RobotDescription,
) -> BTreeMap<String, FittedParam> {
    let (wandered, stds) = (&rounds.wandered, &rounds.stds);
    let mut out_params = BTreeMap::new();
    for (i, k) in knobs.iter().enumerate() {
        let value = k.get(fitted);
        let at = k.value(base_values[i], wandered[i]);
        out_params.insert(
            k.field(),
            FittedParam {
                base: base_values[i],
                value,
                std: if k.multiplicative() {
                    at * stds[i]
                } else {
                    stds[i]
                },
                identified: identified[i],
                by_held_out: identified[i] && rounds.by_held_out.contains(&i),
                searched: at,
            },
        );
    }
    out_params
}

/// Before and after on the part fitted on, the held-out quarters and (if any) the
/// `--held-out` drives.
fn before_and_after(
    problem: &Problem,
    before_errors: &[Option<RolloutError>],
    after_errors: &[Option<RolloutError>],
) -> (BeforeAfter, BeforeAfter, Option<BeforeAfter>) {
    let stats = |errors: &[Option<RolloutError>], part: Part| {
        ErrorStats::of(
            problem
                .rollouts
                .iter()
                .zip(errors)
                .filter(|(r, _)| r.part == part)
                .filter_map(|(_, e)| e.as_ref()),
        )
    };
    let both = |part| BeforeAfter {
        before: stats(before_errors, part),
        after: stats(after_errors, part),
    };
    let has_check = problem.rollouts.iter().any(|r| r.part == Part::Check);
    let (held_out, check) = (both(Part::HeldOut), has_check.then(|| both(Part::Check)));
    (both(Part::Fit), held_out, check)
}
