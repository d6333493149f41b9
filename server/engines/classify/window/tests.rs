//! Tests of the window estimator.

use super::*;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal as Gauss};

/// Synthetic data from Eq. 6.4 itself with known weights and noise on the outputs.
#[test]
fn recovers_known_weights_from_noisy_eq_6_4_data() {
    let truth = [
        1.0, 0.05, 0.9, -0.08, // x
        1.0, -0.03, 0.06, 0.85, // y
        1.0, 0.02, 0.01, -0.02, 0.7, 0.03, -0.04, // theta
    ];
    let mut est = WindowedLs::new(WindowParams::seed());
    let mut rng = StdRng::seed_from_u64(3);
    let noise = Gauss::new(0.0, 1e-5).unwrap();
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
    let dt = 0.01;
    for k in 0..1000 {
        let t = k as f64 * dt;
        // Operator-like commands: speed and turn rate both varying.
        let v = 0.3 + 0.2 * (0.9 * t).sin();
        let w = 0.8 * (0.5 * t).sin() + 0.3 * (2.1 * t).cos();
        est.push(t, x, y, wrap_angle(th), v, w);
        let (vd, wd, c, s) = (v * dt, w * dt, th.cos(), th.sin());
        let f = [vd, vd * c, vd * s];
        x = truth[0] * x
            + truth[1] * f[0]
            + truth[2] * f[1]
            + truth[3] * f[2]
            + noise.sample(&mut rng);
        y = truth[4] * y
            + truth[5] * f[0]
            + truth[6] * f[1]
            + truth[7] * f[2]
            + noise.sample(&mut rng);
        th = truth[8] * th
            + truth[9] * f[0]
            + truth[10] * f[1]
            + truth[11] * f[2]
            + truth[12] * wd
            + truth[13] * wd * c
            + truth[14] * wd * s
            + noise.sample(&mut rng);
    }
    let WindowEstimate::Weights(w) = est.estimate() else {
        panic!("{:?}", est.estimate());
    };
    for (i, (got, want)) in w.iter().zip(truth).enumerate() {
        assert!(
            (got - want).abs() < 0.05,
            "w[{i}] = {got}, want {want}: {w:?}"
        );
    }
}

/// Drives circles (0.3 m/s, 0.4 rad/s) for 20 s over the ground whose normal at `x`
/// is `normal(x)`, with white attitude noise of `noise` rad, and returns the window's
/// ground.
fn ground_of(normal: impl Fn(f64) -> [f64; 3], noise: f64) -> [f64; 2] {
    let mut est = WindowedLs::new(WindowParams::default());
    let mut rng = StdRng::seed_from_u64(5);
    let g = Gauss::new(0.0, noise.max(1e-12)).unwrap();
    let (mut x, mut y, mut th, dt) = (0.0f64, 0.0f64, 0.0f64, 0.02);
    for k in 0..1000 {
        let [roll, pitch] = attitude_on(normal(x), th);
        let tilt = [roll + g.sample(&mut rng), pitch + g.sample(&mut rng)];
        let (c, s) = (th.cos(), th.sin());
        est.push_sample(&Sample {
            t: k as f64 * dt,
            x,
            y,
            theta: wrap_angle(th),
            v: 0.3,
            omega: 0.4,
            tilt: Some(tilt),
        });
        x += 0.3 * c * dt;
        y += 0.3 * s * dt;
        th += 0.4 * dt;
    }
    est.ground()
}

#[test]
fn the_ground_is_its_slope_and_its_undulation_not_the_heading_or_the_sensor_noise() {
    let slope = 5f64.to_radians();
    let plane = |_: f64| [-slope.sin(), 0.0, slope.cos()];
    let [s, u] = ground_of(plane, 0.0);
    assert!((s - slope).abs() < 1e-3 && u < 1e-3, "{s} {u}");
    // A degree of white noise on roll and pitch is told from the ground.
    let [s, u] = ground_of(plane, 0.017);
    assert!((s - slope).abs() < 3e-3 && u < 0.006, "{s} {u}");
    // Undulation of 2 cm over 2.5 m (slopes up to 5 %) under the same noise.
    let wave = |x: f64| {
        let d = 0.02 * 2.5 * (2.5 * x).cos();
        [-d / (1.0 + d * d).sqrt(), 0.0, 1.0 / (1.0 + d * d).sqrt()]
    };
    let [s, u] = ground_of(wave, 0.017);
    assert!(s < 0.03 && (0.02..0.045).contains(&u), "{s} {u}");
    // Level samples, or none: level ground.
    assert_eq!(
        WindowedLs::new(WindowParams::default()).ground(),
        [0.0, 0.0]
    );
}

#[test]
fn standing_still_is_degenerate_and_a_short_window_is_filling() {
    let mut est = WindowedLs::new(WindowParams {
        window: 50,
        ..WindowParams::seed()
    });
    assert_eq!(
        est.estimate(),
        WindowEstimate::Filling { have: 0, need: 50 }
    );
    for k in 0..100 {
        est.push(k as f64 * 0.01, 1.0, 2.0, 0.3, 0.0, 0.0);
    }
    assert!(
        matches!(est.estimate(), WindowEstimate::Degenerate { .. }),
        "{:?}",
        est.estimate()
    );
    // Garbage and time going backwards do not poison it.
    est.push(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0);
    est.push(0.0, 1.0, 2.0, 0.3, 0.1, 0.0);
    assert_eq!(est.len(), 0);
    // Nor does a relocalisation: the window starts over.
    for k in 1..60 {
        est.push(k as f64 * 0.01, 1.0 + 0.001 * k as f64, 2.0, 0.3, 0.1, 0.0);
    }
    assert_eq!(est.len(), 50);
    est.push(0.6, 5.0, 2.0, 0.3, 0.1, 0.0);
    assert_eq!(est.len(), 0);
}

/// A robot that slips in known ways, seen through centimetre positioning noise: the
/// body regression recovers the slip, whatever the heading.
#[test]
fn body_regression_recovers_known_slip_through_positioning_noise() {
    let (a1, b1, b2, c1, c2) = (0.8, 0.02, -0.1, 0.6, 0.3);
    let mut est = WindowedLs::new(WindowParams::default());
    let mut rng = StdRng::seed_from_u64(5);
    let pos = Gauss::new(0.0, 0.01).unwrap();
    let ang = Gauss::new(0.0, 0.0175).unwrap();
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 2.0f64);
    let dt = 0.02;
    for k in 0..1200 {
        let t = k as f64 * dt;
        let v = 0.3 + 0.2 * (0.9 * t).sin();
        let w = 0.8 * (0.5 * t).sin() + 0.3 * (2.1 * t).cos();
        est.push(
            t,
            x + pos.sample(&mut rng),
            y + pos.sample(&mut rng),
            wrap_angle(th + ang.sample(&mut rng)),
            v,
            w,
        );
        let fwd = a1 * v * dt;
        let side = b1 * v * dt + b2 * v * w * dt;
        x += fwd * th.cos() - side * th.sin();
        y += fwd * th.sin() + side * th.cos();
        th += c1 * w * dt + c2 * v * w * dt;
    }
    let WindowEstimate::Weights(got) = est.estimate() else {
        panic!("{:?}", est.estimate());
    };
    let want = [a1, 0.0, b1, b2, c1, c2];
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() < 0.06,
            "{}: {g} vs {w}: {got:?}",
            Regression::Body.names()[i]
        );
    }
    // Driving straight only: turning is not excited, and it says so.
    let mut straight = WindowedLs::new(WindowParams::default());
    for k in 0..1000 {
        let t = k as f64 * 0.02;
        straight.push(t, 0.3 * t, 0.0, 0.0, 0.3, 0.0);
    }
    assert!(matches!(
        straight.estimate(),
        WindowEstimate::Degenerate { .. }
    ));
}
