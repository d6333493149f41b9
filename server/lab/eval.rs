//! How well the predictor foresees what the simulated robot then does.
//!
//! "Reality" is the embedded simulated robot (physics at 1/100 s, noisy sensors); the
//! predictor starts from its measurements, as it would from a real robot's. Two figures:
//! end-point error of 3 s predictions along a scripted drive, and failure recall and false
//! alarms over scripted risky and safe drives, judged in reality by the same criteria.

use crate::geom::{PlanarPose, Twist};
use crate::predict::{FailureMonitor, PredictParams, Predictor, StartState, Verdict};
use crate::robot::RobotDescription;
use crate::sim::{SimParams, SimRobot};
use crate::terrain::Terrain;
use serde::Serialize;
use std::sync::Arc;

/// One scripted drive: start here, hold this command.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Drive {
    pub name: &'static str,
    pub start: [f64; 3],
    pub cmd: Twist,
}

/// What happened on one drive.
#[derive(Debug, Clone, Serialize)]
pub struct DriveOutcome {
    pub name: &'static str,
    pub predicted: Verdict,
    pub real: Verdict,
    pub predicted_t: Option<f64>,
    pub real_t: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// End-point errors (m) of the 3 s predictions along the scripted drive.
    pub end_errors_m: Vec<f64>,
    pub mean_end_error_m: f64,
    pub p95_end_error_m: f64,
    pub outcomes: Vec<DriveOutcome>,
    /// Real failures that were predicted (any failure kind), as a fraction.
    pub recall: f64,
    /// Safe drives predicted to fail, as a fraction.
    pub false_alarm_rate: f64,
}

/// Drives on `disaster-site` that end in a failure within 3 s (walls, a too-steep
/// embankment, the ditch, the fence) and drives that do not.
pub fn disaster_site_drives() -> (Vec<Drive>, Vec<Drive>) {
    use std::f64::consts::{FRAC_PI_2, PI};
    let d = |name, start, v, w| Drive {
        name,
        start,
        cmd: Twist::new(v, w),
    };
    let risky = vec![
        d("road barrier", [9.5, 6.3, FRAC_PI_2], 0.5, 0.0),
        d("building south wall", [23.5, 8.9, FRAC_PI_2], 0.5, 0.0),
        d("building west wall", [18.8, 12.0, 0.0], 0.5, 0.0),
        d("ditch crossing north", [15.6, 10.0, 0.0], 0.5, 0.0),
        d("ditch crossing south", [15.6, 2.5, 0.0], 0.5, 0.0),
        d("embankment", [20.0, 20.3, FRAC_PI_2], 0.5, 0.0),
        d("embankment east", [25.0, 20.3, FRAC_PI_2], 0.6, 0.0),
        d("perimeter fence", [28.6, 5.5, 0.0], 0.6, 0.0),
        d("fence, reversing", [1.3, 12.0, 0.0], -0.5, 0.0),
    ];
    let safe = vec![
        d("road east", [2.0, 5.5, 0.0], 0.5, 0.0),
        d("road west", [12.0, 5.2, PI], 0.5, 0.0),
        d("culvert crossing", [15.4, 5.5, 0.0], 0.4, 0.0),
        d("gentle hill", [3.0, 20.0, 0.0], 0.4, 0.0),
        d("turf", [22.0, 2.0, 0.0], 0.5, 0.0),
        d("turn in place", [6.0, 5.5, 0.0], 0.0, 1.0),
        d("grass arc", [4.0, 12.0, 0.0], 0.5, 0.3),
        d("building interior", [21.5, 14.0, 0.0], 0.3, 0.0),
        d("plateau", [22.0, 26.0, 0.0], 0.5, 0.0),
        d("reverse on the road", [8.0, 5.0, 0.0], -0.3, 0.0),
    ];
    (risky, safe)
}

fn sim(terrain: &Arc<Terrain>, robot: &Arc<RobotDescription>, at: [f64; 3], seed: u64) -> SimRobot {
    let params = SimParams {
        seed,
        ..SimParams::default()
    };
    SimRobot::new(
        terrain.clone(),
        robot.clone(),
        params,
        PlanarPose {
            x: at[0],
            y: at[1],
            yaw: at[2],
        },
    )
    .unwrap_or_else(|e| panic!("scripted start {at:?} is not free: {e}"))
}

/// What the simulated robot does under `cmd` for the predictor's horizon, judged by the
/// predictor's criteria at the simulation's own step.
fn real_outcome(sim: &mut SimRobot, params: &PredictParams, cmd: Twist) -> (Verdict, Option<f64>) {
    let judge = PredictParams {
        dt_s: sim.dt_s(),
        ..*params
    };
    let world = sim.world();
    let mut monitor = FailureMonitor::new(
        &judge,
        world.terrain(),
        world.lowest_ground(),
        world.robot(),
        cmd,
        world.pose(),
    );
    let steps = (params.horizon_s / sim.dt_s()).round() as usize;
    for k in 1..=steps {
        sim.step(cmd);
        let w = sim.world();
        if let Some(f) = monitor.check(k as f64 * sim.dt_s(), w.pose(), w.hull_contact()) {
            return (f.kind, Some(f.t));
        }
    }
    (Verdict::Ok, None)
}

fn start_state(sim: &mut SimRobot) -> StartState {
    let m = sim.measure();
    StartState {
        pose: m.pose,
        twist: m.twist,
        track_mps: m.track_mps,
    }
}

/// A scripted drive of 3 s segments from the road over the grass, each predicted from the
/// robot's measured state at its start.
const SCRIPT: [(f64, f64); 10] = [
    (0.5, 0.0),
    (0.5, 0.25),
    (0.6, 0.0),
    (0.4, -0.3),
    (0.0, 0.8),
    (0.5, 0.0),
    (0.3, 0.4),
    (0.6, -0.1),
    (0.5, 0.2),
    (0.4, 0.0),
];

/// How often the ensemble's envelope holds where the robot really is at the horizon.
#[derive(Debug, Clone, Serialize)]
pub struct Coverage {
    /// Predictions whose envelope reached the horizon, and how many of them held the robot.
    pub runs: usize,
    pub inside: usize,
    pub share: f64,
    /// Median width of the envelope across the path at the horizon (m).
    pub median_width_m: f64,
    /// The robot's offset from the envelope's mean where it was outside: (along, across).
    pub misses: Vec<(f64, f64)>,
}

/// The scripted drive of [`evaluate`] by `realities` simulated robots, each on ground
/// whose friction is drawn from the ensemble's spread (so reality is one of the futures the
/// ensemble samples from, never the nominal model), predicted with the ensemble at every
/// segment's start. A miss is the robot's pose at the horizon outside the envelope widened
/// by `margin_m`.
pub fn envelope_coverage(
    terrain: Arc<Terrain>,
    robot: Arc<RobotDescription>,
    params: PredictParams,
    ensemble: crate::predict::ensemble::EnsembleParams,
    realities: usize,
    margin_m: f64,
) -> Coverage {
    use crate::predict::ensemble;
    use rand::SeedableRng;
    use rand_distr::Distribution;
    let predictor = Predictor::new(terrain.clone(), robot.clone(), params).expect("predictor");
    let spread = ensemble::sensor_spread(&predictor);
    let mut rng = rand::rngs::StdRng::seed_from_u64(2026);
    let (mut runs, mut inside, mut widths, mut misses) = (0, 0, Vec::new(), Vec::new());
    for r in 0..realities {
        let z: f64 = rand_distr::StandardNormal.sample(&mut rng);
        let mut robot_sim = sim(&terrain, &robot, [2.0, 5.5, 0.3], 11 + r as u64);
        robot_sim.scale_friction(ensemble.friction_factor(z.clamp(-3.0, 3.0)));
        for (k, &(v, w)) in SCRIPT.iter().enumerate() {
            let cmd = Twist::new(v, w);
            let start = start_state(&mut robot_sim);
            let draws = ensemble::draws(ensemble.n, (r * 100 + k) as u64);
            let plan = ensemble::RunPlan {
                draws: &draws,
                spread: &spread,
                params: &ensemble,
                stop_unsafe: false,
                deadline: None,
            };
            let futures = ensemble::run(
                crate::runtime::predict::pool(),
                &predictor,
                &start,
                &plan,
                |p, s| p.predict(s, cmd),
            );
            let e =
                ensemble::Ensemble::of(&futures, &ensemble, draws.len(), params.sample_period_s);
            let steps = (params.horizon_s / robot_sim.dt_s()).round() as usize;
            for _ in 0..steps {
                robot_sim.step(cmd);
            }
            let truth = robot_sim.world().pose();
            let Some(end) = e
                .envelope
                .last()
                .filter(|p| (p.t - params.horizon_s).abs() < 1e-6)
            else {
                continue;
            };
            runs += 1;
            widths.push(end.left - end.right);
            if end.contains(truth.x, truth.y, margin_m) {
                inside += 1;
            } else {
                misses.push(end.offset(truth.x, truth.y));
            }
        }
    }
    widths.sort_by(f64::total_cmp);
    Coverage {
        runs,
        inside,
        share: inside as f64 / runs.max(1) as f64,
        median_width_m: widths.get(widths.len() / 2).copied().unwrap_or(f64::NAN),
        misses,
    }
}

pub fn evaluate(
    terrain: Arc<Terrain>,
    robot: Arc<RobotDescription>,
    params: PredictParams,
) -> Report {
    let predictor = Predictor::new(terrain.clone(), robot.clone(), params).expect("predictor");

    let mut robot_sim = sim(&terrain, &robot, [2.0, 5.5, 0.3], 11);
    let mut end_errors = Vec::new();
    for &(v, w) in &SCRIPT {
        let cmd = Twist::new(v, w);
        let start = start_state(&mut robot_sim);
        let predicted = predictor.predict(&start, cmd);
        let steps = (params.horizon_s / robot_sim.dt_s()).round() as usize;
        for _ in 0..steps {
            robot_sim.step(cmd);
        }
        let truth = robot_sim.world().pose();
        if predicted.verdict == Verdict::Ok {
            if let Some(end) = predicted.trajectory.last() {
                end_errors.push((end.x - truth.x).hypot(end.y - truth.y));
            }
        }
    }

    let (risky, safe) = disaster_site_drives();
    let mut outcomes = Vec::new();
    for (k, d) in risky.iter().chain(safe.iter()).enumerate() {
        let mut s = sim(&terrain, &robot, d.start, 100 + k as u64);
        let start = start_state(&mut s);
        let p = predictor.predict(&start, d.cmd);
        let (real, real_t) = real_outcome(&mut s, &params, d.cmd);
        outcomes.push(DriveOutcome {
            name: d.name,
            predicted: p.verdict,
            real,
            predicted_t: p.failure.map(|f| f.t),
            real_t,
        });
    }
    let real_fail: Vec<&DriveOutcome> = outcomes.iter().filter(|o| o.real.is_failure()).collect();
    let real_safe: Vec<&DriveOutcome> = outcomes.iter().filter(|o| !o.real.is_failure()).collect();
    let recall = real_fail
        .iter()
        .filter(|o| o.predicted.is_failure())
        .count() as f64
        / real_fail.len().max(1) as f64;
    let false_alarm_rate = real_safe
        .iter()
        .filter(|o| o.predicted.is_failure())
        .count() as f64
        / real_safe.len().max(1) as f64;

    let mut sorted = end_errors.clone();
    sorted.sort_by(f64::total_cmp);
    let mean = sorted.iter().sum::<f64>() / sorted.len().max(1) as f64;
    let p95 = sorted
        .get(((sorted.len().max(1) - 1) as f64 * 0.95).round() as usize)
        .copied()
        .unwrap_or(f64::NAN);
    Report {
        end_errors_m: end_errors,
        mean_end_error_m: mean,
        p95_end_error_m: p95,
        outcomes,
        recall,
        false_alarm_rate,
    }
}
