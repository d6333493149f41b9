use super::*;
use crate::geom::{PlanarPose, Twist};
use crate::robot::RobotDescription;
use crate::terrain::{BoxObstacle, Terrain};
use std::sync::Arc;

fn predictor(terrain: Terrain) -> Predictor {
    Predictor::new(
        Arc::new(terrain),
        Arc::new(RobotDescription::storm()),
        crate::predict::PredictParams::default(),
    )
    .unwrap()
}

/// Flat ground with a wall 1.2 m wide across y = 4 at x = 4.
fn walled() -> Terrain {
    let mut t = Terrain::flat("wall", 8.0, 0.1, 0.8);
    t.obstacles.push(BoxObstacle {
        center: [4.0, 4.0, 0.25],
        size: [0.2, 1.2, 0.5],
        yaw: 0.0,
    });
    t
}

fn pool() -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
}

/// The held command's futures from rest at (x, y) heading +x, as the live loop runs them.
fn ensemble_of(p: &Predictor, x: f64, y: f64, cmd: Twist) -> Ensemble {
    let params = EnsembleParams::default();
    let start = StartState::at_rest(PlanarPose { x, y, yaw: 0.0 });
    let d = draws(params.n, 7);
    let spread = sensor_spread(p);
    let plan = RunPlan {
        draws: &d,
        spread: &spread,
        params: &params,
        stop_unsafe: false,
        deadline: None,
    };
    let f = run(&pool(), p, &start, &plan, |p, s| p.predict(s, cmd));
    assert_eq!(
        f.members.len(),
        params.n,
        "all futures run without a deadline"
    );
    Ensemble::of(&f, &params, params.n, p.params().sample_period_s)
}

#[test]
fn draws_are_reproducible_and_the_first_is_nominal() {
    let a = draws(32, 3);
    assert_eq!(a.len(), 32);
    assert_eq!(a, draws(32, 3));
    assert_ne!(a, draws(32, 4));
    assert_eq!(a[0], NOMINAL);
    assert!(a[1..]
        .iter()
        .all(|d| d.friction.abs() <= 3.0 && d.friction != 0.0));
    let mean = a[1..].iter().map(|d| d.friction).sum::<f64>() / 31.0;
    assert!(mean.abs() < 0.6, "standard normal draws: mean {mean}");
    assert_eq!(EnsembleParams::default().allowed_failures(32), 1);
    assert_eq!(EnsembleParams::default().allowed_failures(20), 1);
    assert_eq!(EnsembleParams::default().allowed_failures(10), 0);
}

#[test]
fn a_slope_at_the_friction_limit_fails_in_some_futures_not_all() {
    // mu 0.6 against 31 degrees (tan = 0.60): whether STORM climbs depends on a friction
    // within the material's 10 % spread.
    let mut t = Terrain::flat("incline", 6.0, 0.1, 0.6);
    let slope = 31f64.to_radians().tan();
    for j in 0..t.ny {
        for i in 0..t.nx {
            t.heights[j * t.nx + i] = i as f64 * t.resolution * slope;
        }
    }
    let e = ensemble_of(&predictor(t), 2.0, 3.0, Twist::new(0.3, 0.0));
    eprintln!(
        "31 degrees at mu 0.6: {} of {} fail ({:?})",
        e.failed, e.n, e.kind
    );
    assert!(
        e.failure_share > 0.0 && e.failure_share < 1.0,
        "{}",
        e.failure_share
    );
    assert_eq!(e.kind, Some(Verdict::Stuck));
    assert!(!e.safe);
}

#[test]
fn a_flat_run_never_fails_and_a_wall_ahead_always_does() {
    let flat = ensemble_of(
        &predictor(Terrain::flat("flat", 8.0, 0.1, 0.8)),
        2.0,
        4.0,
        Twist::new(0.6, 0.0),
    );
    assert_eq!((flat.failed, flat.failure_share), (0, 0.0));
    assert!(flat.safe && flat.kind.is_none() && flat.earliest.is_none());
    // The envelope: a band around the mean path, widening ahead, holding every future.
    let last = flat.envelope.last().unwrap();
    assert!((last.t - 3.0).abs() < 1e-9, "{}", last.t);
    assert!(last.x > 3.0 && (last.y - 4.0).abs() < 0.1, "{last:?}");
    assert!(last.left > 0.0 && last.right < 0.0 && last.ahead > 0.0 && last.behind < 0.0);
    assert!(
        last.left - last.right < 0.5,
        "a flat run stays narrow: {last:?}"
    );
    assert!(last.contains(last.x, last.y, 0.0));
    assert!(!last.contains(last.x, last.y + 1.0, 0.05));
    assert_eq!(last.failed, 0.0);

    let wall = ensemble_of(&predictor(walled()), 2.6, 4.0, Twist::new(0.6, 0.0));
    assert_eq!(wall.failure_share, 1.0);
    assert_eq!(wall.kind, Some(Verdict::Collision));
    let first = wall.earliest.unwrap();
    assert!(first.t > 1.0 && first.t < 3.0, "{first:?}");
    // The band ends where the last future does; the share failed by each time only rises.
    let env = &wall.envelope;
    assert!(env.windows(2).all(|w| w[1].failed >= w[0].failed));
    assert!(env.last().unwrap().t >= first.t && env.last().unwrap().t < 3.0);
}

#[test]
fn a_future_stops_early_once_the_command_is_known_to_be_unsafe() {
    let p = predictor(walled());
    let params = EnsembleParams::default();
    let start = StartState::at_rest(PlanarPose {
        x: 2.6,
        y: 4.0,
        yaw: 0.0,
    });
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let d = draws(params.n, 1);
    let cmd = Twist::new(0.6, 0.0);
    let spread = sensor_spread(&p);
    let plan = RunPlan {
        draws: &d,
        spread: &spread,
        params: &params,
        stop_unsafe: true,
        deadline: None,
    };
    let f = run(&one, &p, &start, &plan, |p, s| p.predict(s, cmd));
    assert!(f.skipped > 0 && f.failed() > params.allowed_failures(params.n));
    assert!(!f.safe(&params));
    // Past the deadline only the nominal future runs: the command is as safe as its line.
    let past = Some(Instant::now() - std::time::Duration::from_millis(1));
    let flat = predictor(Terrain::flat("flat", 8.0, 0.1, 0.8));
    let spread = sensor_spread(&flat);
    let plan = RunPlan {
        draws: &d,
        spread: &spread,
        params: &params,
        stop_unsafe: false,
        deadline: past,
    };
    let f = run(&one, &flat, &start, &plan, |p, s| p.predict(s, cmd));
    assert_eq!((f.members.len(), f.skipped), (1, params.n - 1));
    assert_eq!(f.nominal().verdict, Verdict::Ok);
    assert!(f.safe(&params));
    // The predictor's own deadline stops the futures half-way: the others are skipped, the
    // nominal one is `unknown`, and the command is not safe.
    let stopped = flat.clone().with_deadline(past);
    let spread = sensor_spread(&flat);
    let plan = RunPlan {
        draws: &d,
        spread: &spread,
        params: &params,
        stop_unsafe: false,
        deadline: None,
    };
    let f = run(&one, &stopped, &start, &plan, |p, s| p.predict(s, cmd));
    assert_eq!((f.members.len(), f.skipped), (1, params.n - 1));
    assert_eq!(f.nominal().verdict, Verdict::Unknown);
    assert_eq!(
        f.nominal().reason,
        Some(crate::predict::UnknownReason::OverBudget)
    );
    assert!(!f.safe(&params));
}

#[test]
fn the_envelope_widens_by_the_models_own_error() {
    let mut e = ensemble_of(
        &predictor(Terrain::flat("flat", 8.0, 0.1, 0.8)),
        2.0,
        4.0,
        Twist::new(0.6, 0.0),
    );
    assert!(e.envelope.iter().all(|p| p.model_m == 0.0));
    e.widen_by_model([0.02, 0.04, 0.09]);
    let at = |t: f64| {
        e.envelope
            .iter()
            .find(|p| (p.t - t).abs() < 1e-6)
            .unwrap()
            .model_m
    };
    assert_eq!(at(0.0), 0.0);
    assert!((at(0.5) - 0.01).abs() < 1e-9);
    assert!((at(2.0) - 0.04).abs() < 1e-9);
    assert!((at(2.5) - 0.065).abs() < 1e-9);
    assert!((at(3.0) - 0.09).abs() < 1e-9);
    // A figure that is not one widens nothing.
    e.widen_by_model([f64::NAN, -1.0, f64::INFINITY]);
    assert!(e.envelope.iter().all(|p| p.model_m == 0.0));
}
