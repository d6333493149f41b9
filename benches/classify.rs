//! Throughput of the terrain classifier (window estimator + PCA + SVM, per sample) and its
//! accuracy on drives the shipped model never saw; `cargo bench --bench classify`.
//! Prints medians over repeated runs (these machines are noisy).

use std::sync::Arc;
use std::time::Instant;
use tracksight::classify::data::Sample;
use tracksight::classify::model::Score;
use tracksight::classify::WindowState;
use tracksight::classify::{Classifier, TerrainModel, WindowParams, WindowedLs};
use tracksight::lab::collect::{self, Ground, PADS};

fn drive(pad: &str, ground: Ground, seed: u64, seconds: f64) -> tracksight::classify::data::Drive {
    let t = tracksight::terrain::Terrain::builtin(pad)
        .expect("a built-in pad")
        .expect("a valid pad");
    let t = Arc::new(ground.shape(&t, seed));
    let c = t.center();
    let start = tracksight::geom::PlanarPose {
        x: c[0],
        y: c[1],
        yaw: 0.0,
    };
    let p = collect::CollectParams {
        duration_s: seconds,
        seed,
        ..Default::default()
    };
    let robot = Arc::new(tracksight::robot::RobotDescription::storm());
    collect::drive(t, robot, start, &p).expect("the robot stands on the pad")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Samples per second of `f` over `samples`, median of `reps` runs.
fn rate(samples: &[Sample], reps: usize, mut f: impl FnMut(&[Sample])) -> f64 {
    let runs: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f(samples);
            samples.len() as f64 / t0.elapsed().as_secs_f64()
        })
        .collect();
    median(runs)
}

fn main() {
    let model = Arc::new(TerrainModel::builtin().expect("built-in model"));
    let d = drive("pad-vinyl", Ground::AsBuilt, 700, 120.0);
    let n = d.samples.len();
    println!("terrain classifier, one 120 s drive ({n} samples at 50 Hz), median of 15 runs:");
    let estimator = rate(&d.samples, 15, |s| {
        let mut w = WindowedLs::with_prior(model.window, model.prior.clone());
        for x in s {
            w.push_sample(x);
            std::hint::black_box(w.features().ok());
        }
    });
    let seed = rate(&d.samples, 15, |s| {
        let mut w = WindowedLs::new(WindowParams::seed());
        for x in s {
            w.push(x.t, x.x, x.y, x.theta, x.v, x.omega);
            std::hint::black_box(w.estimate());
        }
    });
    let full = rate(&d.samples, 15, |s| {
        let mut c = Classifier::new(model.clone());
        for x in s {
            std::hint::black_box(c.push(x));
        }
    });
    println!(
        "  window estimator alone (body, {} samples): {:>9.0} samples/s",
        model.window.window, estimator
    );
    println!(
        "  seed's Eq. 6.4 estimator alone (400):       {:>9.0} samples/s",
        seed
    );
    println!(
        "  estimator + PCA + SVM ({} support vectors): {:>9.0} samples/s = {:.0}x the 100 Hz need",
        model.svm.support.len(),
        full,
        full / 100.0
    );

    // Accuracy on fresh drives (seeds 700-701, never used in training or tuning), on the
    // pads as built, level, and with the default site's undulation.
    for ground in [Ground::AsBuilt, Ground::Level, Ground::Uneven] {
        let t0 = Instant::now();
        let mut pairs: Vec<(String, Option<String>)> = Vec::new();
        for (pad, _) in PADS {
            for seed in [700, 701] {
                let d = drive(pad, ground, seed, 120.0);
                let labels = d.labels.clone().unwrap();
                for (l, c) in labels.iter().zip(model.run(&d.samples)) {
                    if c.window != WindowState::Filling {
                        pairs.push((l.clone(), c.label));
                    }
                }
            }
        }
        let s = Score::of(
            &model.classes,
            pairs.iter().map(|(t, p)| (t.as_str(), p.as_deref())),
        );
        println!(
            "\naccuracy on 8 fresh 120 s drives on the pads ({ground:?}): {:.1} % of {} samples, {:.1} % naming alike terrains together ({:.1} s to drive and score)",
            100.0 * s.accuracy,
            s.samples,
            100.0 * s.accuracy_alike(&model.alike),
            t0.elapsed().as_secs_f64()
        );
        println!("confusion (rows: truth, columns: predicted, last: unfamiliar or none):");
        print!("{:>16}", "");
        for l in &s.labels {
            print!("{:>16}", l);
        }
        println!("{:>12}", "other");
        for (l, row) in s.labels.iter().zip(&s.confusion) {
            let total: usize = row.iter().sum();
            print!("{l:>16}");
            for v in row {
                print!("{:>15.1}%", 100.0 * *v as f64 / total.max(1) as f64);
            }
            println!();
        }
    }
}
