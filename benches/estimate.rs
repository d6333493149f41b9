//! Cost of the slip EKF and the ADRC modification; `cargo bench --bench estimate`.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use tracksight::estimate::{modify, AdrcParams, SlipEkf, SlipEkfParams};
use tracksight::geom::Twist;
use tracksight::robot::RobotDescription;

fn bench(c: &mut Criterion) {
    let mut ekf = SlipEkf::new(SlipEkfParams::default());
    ekf.correct([0.0, 0.0, 0.0]);
    let mut t = 0.0f64;
    c.bench_function("EKF update (predict + correct, 15 states)", |b| {
        b.iter(|| {
            t += 0.02;
            ekf.predict(0.3, 0.2, 0.02);
            ekf.correct([0.3 * t.cos(), 0.3 * t.sin(), 0.2 * t]);
        })
    });
    let limits = RobotDescription::storm().limits;
    let p = AdrcParams::default();
    c.bench_function("ADRC control modification (Eq. 5.15)", |b| {
        b.iter(|| {
            modify(
                black_box(Twist::new(0.3, 0.4)),
                black_box(0.7),
                [0.8, 0.75, 0.6],
                [0.02, -0.03, 0.05],
                &p,
                &limits,
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
