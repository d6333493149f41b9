//! The traversability network's costs; `cargo bench --bench traversability`. Prints
//! medians and p99s:
//! - inference on one 64 x 48 depth frame (the server's per-frame cost), the seed's network
//!   and the half-resolution variant, on one thread as the server runs it;
//! - training throughput (samples a second through forward, backward and Adam, all cores);
//! - collection: labelled attempts a second on generated terrains (all cores);
//! - physics' answer beside each verdict (the predictor driving 1 m straight ahead on the
//!   disaster site), which the server's network task also runs once a frame.
//!
//! The robot's camera runs at 10 Hz: inference must stay far below 100 ms a frame.

use std::sync::Arc;
use std::time::Instant;
use tracksight::lab::traversability::{collect, CollectParams};
use tracksight::robot::RobotDescription;
use tracksight::terrain::generate::generate_set;
use tracksight::traverse::net::Input;
use tracksight::traverse::{encode_attitude, encode_image, Arch, Dataset, Net, Sample};

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    // Real frames: a small collection on generated terrains.
    let terrains: Vec<_> = generate_set(5, 77).into_iter().map(Arc::new).collect();
    let robot = Arc::new(RobotDescription::storm());
    let t0 = Instant::now();
    let c = collect(
        &terrains,
        robot,
        CollectParams {
            samples: 128,
            seed: 77,
            ..Default::default()
        },
        |_| {},
    )
    .expect("collects");
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "collect: {} samples ({} attempts, {} unstable) in {secs:.1} s: {:.1} samples/s, {:.1} attempts/s",
        c.dataset.samples.len(),
        c.progress.attempts,
        c.progress.unstable,
        c.dataset.samples.len() as f64 / secs,
        c.progress.attempts as f64 / secs
    );
    let terrain = Arc::new(
        tracksight::terrain::Terrain::builtin("disaster-site")
            .expect("built in")
            .expect("loads"),
    );
    let predictor = tracksight::predict::Predictor::new(
        terrain,
        Arc::new(RobotDescription::storm()),
        Default::default(),
    )
    .expect("placed");
    let mut ahead: Vec<f64> = (0..40)
        .map(|k| {
            let at = tracksight::geom::PlanarPose {
                x: 9.5,
                y: 3.0 + 0.1 * k as f64,
                yaw: std::f64::consts::FRAC_PI_2,
            };
            let t = Instant::now();
            std::hint::black_box(tracksight::runtime::traversability::physics_ahead(
                &predictor, at,
            ));
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    println!(
        "physics ahead (1 m straight on, beside each verdict): {:.2} ms median, {:.2} ms p99",
        quantile(&mut ahead, 0.5),
        quantile(&mut ahead, 0.99)
    );
    let data: &Dataset = &c.dataset;
    for (name, arch) in [("seed 64x48", Arch::SEED), ("half 32x24", Arch::HALF)] {
        let net = Net::new(arch, 1);
        // Per frame, as the server does it: normalise, then the forward pass.
        let mut times: Vec<f64> = (0..400)
            .map(|k| {
                let s: &Sample = &data.samples[k % data.samples.len()];
                let t = Instant::now();
                let image = encode_image(&arch, 64, 48, &s.depth_mm).expect("64 x 48");
                let p = net.predict(&Input {
                    image: &image,
                    attitude: encode_attitude(s.roll as f64, s.pitch as f64),
                });
                std::hint::black_box(p);
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        let (med, p99) = (quantile(&mut times, 0.5), quantile(&mut times, 0.99));
        // Training: gradient + Adam over batches of 32.
        let images: Vec<Vec<f32>> = data
            .samples
            .iter()
            .map(|s| encode_image(&arch, 64, 48, &s.depth_mm).expect("64 x 48"))
            .collect();
        let mut trained = net.clone();
        let mut adam = tracksight::traverse::net::Adam::new(trained.weights.len(), 1e-3);
        let mut rates = Vec::new();
        for _ in 0..5 {
            let t = Instant::now();
            for chunk in (0..images.len()).collect::<Vec<_>>().chunks(32) {
                let b: Vec<(Input, f32)> = chunk
                    .iter()
                    .map(|&i| {
                        let s = &data.samples[i];
                        (
                            Input {
                                image: &images[i],
                                attitude: encode_attitude(s.roll as f64, s.pitch as f64),
                            },
                            s.traversable as u8 as f32,
                        )
                    })
                    .collect();
                let (_, _, g) = trained.gradient(&b);
                adam.step(&mut trained.weights, &g);
            }
            rates.push(images.len() as f64 / t.elapsed().as_secs_f64());
        }
        println!(
            "{name}: {} weights; inference {med:.3} ms median, {p99:.3} ms p99 a frame ({:.0}x the camera's 10 Hz budget); training {:.0} samples/s median",
            arch.params(),
            100.0 / med,
            quantile(&mut rates, 0.5)
        );
    }
}
