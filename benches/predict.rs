//! Speed of one 3 s prediction on the default site; `cargo bench --bench predict`.
//! Besides criterion's figures it prints the median, 95th percentile and predictions per
//! second on one and on all cores.

use criterion::{criterion_group, criterion_main, Criterion};
use std::sync::Arc;
use std::time::Instant;
use tracksight::geom::{PlanarPose, Twist};
use tracksight::predict::{PredictParams, Predictor, StartState};
use tracksight::robot::RobotDescription;
use tracksight::terrain::Terrain;

fn setup(params: PredictParams) -> Predictor {
    let terrain = Arc::new(Terrain::builtin("disaster-site").unwrap().unwrap());
    Predictor::new(terrain, Arc::new(RobotDescription::storm()), params).unwrap()
}

/// `PREDICT_WORK=N`: only N rounds of the 24 starts, one after another, without a budget,
/// then a digest of every trajectory point and verdict. A fixed amount of work to count
/// instructions on (`valgrind --tool=callgrind`; this machine's wall times swing by a
/// third from run to run), and the digest says whether a change left the physics bit for
/// bit as it was.
fn fixed_work(rounds: usize) {
    let p = setup(PredictParams {
        budget: std::time::Duration::from_secs(3600),
        ..PredictParams::default()
    });
    // FNV-1a over the bits of every value.
    let (mut digest, mut points) = (0xcbf2_9ce4_8422_2325_u64, 0usize);
    let mut mix = |v: u64| digest = (digest ^ v).wrapping_mul(0x0000_0100_0000_01b3);
    let (cases, t) = (cases(), Instant::now());
    for _ in 0..rounds {
        for (s, cmd) in &cases {
            let r = p.predict(s, *cmd);
            points += r.trajectory.len();
            for q in &r.trajectory {
                for v in [q.t, q.x, q.y, q.z, q.roll, q.pitch, q.yaw] {
                    mix(v.to_bits());
                }
            }
            mix(r.verdict as u64);
        }
    }
    let n = rounds * cases.len();
    println!(
        "fixed work: {n} predictions, {points} points, digest {digest:016x}, {:.2} ms each",
        t.elapsed().as_secs_f64() * 1e3 / n.max(1) as f64
    );
}

/// Start states and commands spread over the site: road, rubble, hill, building, ditch.
fn cases() -> Vec<(StartState, Twist)> {
    let spots = [
        (2.0, 5.5, 0.0),
        (9.0, 11.0, 0.8),
        (6.0, 20.0, -1.2),
        (22.0, 14.0, 0.0),
        (15.5, 12.0, 0.0),
        (25.0, 2.0, 3.0),
    ];
    let cmds = [
        Twist::new(0.5, 0.0),
        Twist::new(0.8, 0.4),
        Twist::new(0.3, -0.8),
        Twist::new(0.0, 1.0),
    ];
    spots
        .iter()
        .flat_map(|&(x, y, yaw)| {
            cmds.iter()
                .map(move |&c| (StartState::at_rest(PlanarPose { x, y, yaw }), c))
        })
        .collect()
}

/// Wall time of each of `n` calls of `f` (ms), sorted.
fn sorted_ms(n: usize, mut f: impl FnMut()) -> Vec<f64> {
    let mut ms: Vec<f64> = (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    ms
}

fn bench(c: &mut Criterion) {
    if let Some(rounds) = std::env::var("PREDICT_WORK")
        .ok()
        .and_then(|n| n.parse().ok())
    {
        return fixed_work(rounds);
    }
    let p = setup(PredictParams::default());
    let cases = cases();
    printed_figures(&p, &cases);
    let mut k = 0;
    c.bench_function("predict 3 s (disaster-site, mixed starts)", |b| {
        b.iter(|| {
            let (s, cmd) = &cases[k % cases.len()];
            k += 1;
            p.predict(s, *cmd)
        })
    });
    c.bench_function("prepare a prediction (clone the template world)", |b| {
        b.iter(|| p.clone())
    });
    // Facing the road barrier at 0.5 m/s: the held command fails, the fan runs.
    let facing = StartState::at_rest(PlanarPose {
        x: 9.5,
        y: 6.3,
        yaw: std::f64::consts::FRAC_PI_2,
    });
    {
        use tracksight::runtime::predict::{
            assist_command, closest_safe, Judge, Judging, Steering,
        };
        let cmd = Twist::new(0.5, 0.0);
        c.bench_function("suggest a safe command (fan of 17 on all cores)", |b| {
            b.iter(|| closest_safe(&p, &facing, cmd, Judge::Held, &Judging::single()))
        });
        let s = closest_safe(&p, &facing, cmd, Judge::Held, &Judging::single());
        c.bench_function("assist's command (then-stop checks on all cores)", |b| {
            b.iter(|| {
                assist_command(
                    &p,
                    &facing,
                    cmd,
                    Steering {
                        suggestion: s.as_ref(),
                        share: 0.5,
                    },
                    1.0,
                    &Judging::single(),
                )
            })
        });
    }
    ensemble_benches(c, &p, &facing);
}

/// What the bench prints besides criterion's figures: the predictions' times over `cases`
/// and their rate on all cores, and the time from the PyBullet peer's start.
fn printed_figures(p: &Predictor, cases: &[(StartState, Twist)]) {
    // Distribution over the cases, and throughput on all cores: first, before anything
    // else has run (the pool's idle threads spin for a while after the ensemble's work).
    for (s, cmd) in cases {
        std::hint::black_box(p.predict(s, *cmd));
    }
    let mut next = cases.iter().cycle();
    let ms = sorted_ms(5 * cases.len(), || {
        let (s, cmd) = next.next().expect("cases cycle");
        std::hint::black_box(p.predict(s, *cmd));
    });
    let q = |f: f64| ms[((ms.len() - 1) as f64 * f).round() as usize];
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let t = Instant::now();
    let per_thread = 20;
    std::thread::scope(|sc| {
        for i in 0..threads {
            sc.spawn(move || {
                for j in 0..per_thread {
                    let (s, cmd) = &cases[(i * 7 + j) % cases.len()];
                    std::hint::black_box(p.predict(s, *cmd));
                }
            });
        }
    });
    let rate = (threads * per_thread) as f64 / t.elapsed().as_secs_f64();
    println!(
        "predict 3 s on disaster-site: median {:.2} ms, p95 {:.2} ms, max {:.2} ms over {} runs; {:.0}x real time at the median; {rate:.0} predictions/s on {threads} threads",
        q(0.5),
        q(0.95),
        q(1.0),
        ms.len(),
        3000.0 / q(0.5)
    );
    // The start the PyBullet peer was timed on (`../shared/peer-robot/`, README): the road at
    // (2, 5.5) heading east, 0.5 m/s for 3 s.
    let road = StartState::at_rest(PlanarPose {
        x: 2.0,
        y: 5.5,
        yaw: 0.0,
    });
    let road_ms = sorted_ms(31, || {
        std::hint::black_box(p.predict(&road, Twist::new(0.5, 0.0)));
    });
    println!(
        "predict 3 s on the road at (2, 5.5), 0.5 m/s (the PyBullet peer's start): median {:.2} ms over {} runs",
        road_ms[road_ms.len() / 2],
        road_ms.len()
    );
}

/// The live cycle's ensemble: 32 futures of the held command on the predictor's pool,
/// on the open road and facing the barrier (where the fan then runs on the ensemble).
fn ensemble_benches(c: &mut Criterion, p: &Predictor, facing: &StartState) {
    use tracksight::predict::ensemble::{self, Ensemble, EnsembleParams};
    use tracksight::runtime::predict::{closest_safe, pool, Judge, Judging};
    let params = EnsembleParams::default();
    let draws = ensemble::draws(params.n, 1);
    let judging = Judging {
        pool: pool(),
        draws: &draws,
        spread: ensemble::sensor_spread(p),
        params,
        deadline: None,
    };
    let road = StartState::at_rest(PlanarPose {
        x: 2.0,
        y: 5.5,
        yaw: 0.0,
    });
    let cmd = Twist::new(0.5, 0.0);
    c.bench_function("ensemble of 32 futures (road, all cores)", |b| {
        b.iter(|| judging.futures(p, &road, cmd, cmd, Judge::Held, true))
    });
    c.bench_function("ensemble of 32 + fan on the ensemble (barrier)", |b| {
        b.iter(|| {
            let held = judging.futures(p, facing, cmd, cmd, Judge::Held, true);
            let e = Ensemble::of(&held, &params, draws.len(), 0.1);
            (e, closest_safe(p, facing, cmd, Judge::Held, &judging))
        })
    });
    let t = Instant::now();
    let rounds = 5;
    for _ in 0..rounds {
        std::hint::black_box(judging.futures(p, &road, cmd, cmd, Judge::Held, true));
    }
    let rate = (rounds * params.n) as f64 / t.elapsed().as_secs_f64();
    println!("ensemble: {rate:.0} futures/s on the predictor's pool (road, 3 s each)");
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(5));
    targets = bench
}
criterion_main!(benches);
