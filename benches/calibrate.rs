//! Costs of calibration and of the live trust figure; `cargo bench --bench calibrate`.
//!
//! - one cost evaluation of a calibration (every start point of a drive rolled out under
//!   its recorded commands), per second of drive, on all cores;
//! - one trust comparison: a prediction whose command was held (its own path looked up)
//!   and one whose command changed (replayed under the commands given).
//!
//! Prints medians besides criterion's figures.

use criterion::{criterion_group, criterion_main, Criterion};
use std::sync::Arc;
use std::time::Instant;
use tracksight::geom::{PlanarPose, Twist};
use tracksight::lab::script::{self, Segment};
use tracksight::predict::{PredictParams, Predictor, StartState};
use tracksight::robot::RobotDescription;
use tracksight::runtime::trust;
use tracksight::terrain::Terrain;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn drive_of(seconds: f64) -> tracksight::classify::data::Drive {
    let t = Arc::new(Terrain::builtin("flat").unwrap().unwrap());
    let mut plan = Vec::new();
    let moves = [
        (0.3, 0.6),
        (-0.3, -0.6),
        (0.0, 0.9),
        (0.0, -0.9),
        (0.4, 0.0),
        (-0.4, 0.0),
    ];
    let mut total = 0.0;
    let mut k = 0;
    while total < seconds {
        let (v, w) = moves[k % moves.len()];
        plan.push(Segment {
            duration_s: 4.0,
            cmd: Twist::new(v, w),
        });
        total += 4.0;
        k += 1;
    }
    let at = PlanarPose {
        x: 3.0,
        y: 3.0,
        yaw: 0.0,
    };
    script::drive(
        t,
        Arc::new(RobotDescription::storm()),
        at,
        &plan,
        Default::default(),
    )
    .unwrap()
}

fn bench(c: &mut Criterion) {
    let terrain = Arc::new(Terrain::builtin("flat").unwrap().unwrap());
    // A calibration of 60 s of drive with one evaluation (the base robot): its cost is
    // that of an evaluation plus the fixed reporting ones.
    let drive = drive_of(60.0);
    let data = vec![tracksight::calibrate::DriveData {
        drive: drive.clone(),
        terrain: terrain.clone(),
        check: false,
    }];
    let params = tracksight::calibrate::CalibrateParams {
        fit: vec![tracksight::calibrate::KnobKind::Separation],
        max_evaluations: Some(3),
        ..Default::default()
    };
    let mut per_eval = Vec::new();
    for _ in 0..5 {
        let began = Instant::now();
        let r = tracksight::calibrate::calibrate(
            &data,
            &RobotDescription::storm(),
            &params,
            &|_, _| {},
        )
        .unwrap();
        per_eval.push(began.elapsed().as_secs_f64() / r.evaluations as f64);
    }
    let rollouts = 57.0; // one a second, 0.5 s to 57.5 s (none idle)
    println!(
        "calibration: one evaluation of 60 s of drive (start points every 1 s) median {:.1} ms \
         ({:.2} ms per rollout, all cores); 5 min of drive: {:.2} s per evaluation",
        median(per_eval.clone()) * 1e3,
        median(per_eval.clone()) * 1e3 / rollouts,
        median(per_eval) * 300.0 / 60.0
    );

    // Trust: the robot's measurements of that drive, and predictions from along it.
    let predictor = Predictor::new(
        terrain,
        Arc::new(RobotDescription::storm()),
        PredictParams::default(),
    )
    .unwrap();
    // The measurements around a start, as the trust task keeps them (its last 10 s).
    let history_at = |t0: f64| {
        let mut h = trust::History::default();
        for s in drive
            .samples
            .iter()
            .filter(|s| s.t > t0 - 1.0 && s.t < t0 + 4.0)
        {
            h.push(
                s.t,
                tracksight::geom::Pose {
                    x: s.x,
                    y: s.y,
                    yaw: s.theta,
                    ..Default::default()
                },
                Twist::new(s.v, s.omega),
            );
        }
        h
    };
    let pending = |t0: f64| {
        let s = drive.samples.iter().find(|s| s.t >= t0).unwrap();
        let start = StartState::at_rest(PlanarPose {
            x: s.x,
            y: s.y,
            yaw: s.theta,
        });
        let cmd = Twist::new(s.v, s.omega);
        trust::Pending::of(Arc::new(
            tracksight::runtime::predict::LivePrediction::plain(
                s.t,
                predictor.predict(&start, cmd),
                start,
            ),
        ))
    };
    let p = trust::TrustParams::default();
    // Manoeuvres are held 4 s: 0.3 s into one, the command holds for the whole horizon;
    // 2 s into one, it changes on the way and the comparison replays.
    let (held, held_history) = (pending(40.3), history_at(40.3));
    let (changed, changed_history) = (pending(42.0), history_at(42.0));
    let once = |q, h| trust::compare(q, h, &predictor, None, &p, true).map(|c| c.replayed);
    assert_eq!(once(&held, &held_history), Some(false));
    assert_eq!(once(&changed, &changed_history), Some(true));
    c.bench_function("trust: compare a prediction whose command was held", |b| {
        b.iter(|| trust::compare(&held, &held_history, &predictor, None, &p, true))
    });
    c.bench_function("trust: compare a prediction whose command changed", |b| {
        b.iter(|| trust::compare(&changed, &changed_history, &predictor, None, &p, true))
    });
    for (what, offset) in [("held", 0.3), ("replayed", 2.0)] {
        let mut costs = Vec::new();
        for k in 1..13 {
            let t0 = 4.0 * k as f64 + offset;
            let (q, h) = (pending(t0), history_at(t0));
            let began = Instant::now();
            let _ = trust::compare(&q, &h, &predictor, None, &p, true);
            costs.push(began.elapsed().as_secs_f64() * 1e3);
        }
        println!(
            "trust: one comparison, command {what}: median {:.3} ms",
            median(costs)
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
