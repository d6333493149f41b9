use super::*;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// Ground truth from Eq. 5.5 at 50 Hz, measured with the seed's noise: returns the filter.
struct Truth {
    pose: [f64; 3],
    rng: StdRng,
    noise: [Normal<f64>; 3],
}

impl Truth {
    fn new(seed: u64) -> Self {
        // STORM's positioning noise (1 cm, 1 degree), as the simulated robot has.
        let s = crate::robot::RobotDescription::storm().sensors;
        let sd = [s.pose_noise_m, s.pose_noise_m, s.pose_noise_rad];
        Self {
            pose: [0.0, 0.0, 0.0],
            rng: StdRng::seed_from_u64(seed),
            noise: sd.map(|v| Normal::new(0.0, v).unwrap()),
        }
    }

    /// Drives `secs` with slip `a`, `b` under a varied command, feeding `ekf`.
    fn run(&mut self, ekf: &mut SlipEkf, a: [f64; 3], b: [f64; 3], t0: f64, secs: f64) {
        let dt = 0.02;
        let steps = (secs / dt).round() as usize;
        for k in 0..steps {
            let t = t0 + k as f64 * dt;
            // Excitation: speed and turn rate both vary, the heading sweeps all directions.
            // (a robot driving loops: the heading turns through every direction).
            let v = 0.3 + 0.15 * (0.7 * t).sin();
            let w = 0.4 + 0.4 * (1.1 * t).sin();
            let [x, y, th] = self.pose;
            self.pose = [
                x + (a[0] * v * th.cos() + b[0]) * dt,
                y + (a[1] * v * th.sin() + b[1]) * dt,
                wrap_angle(th + (a[2] * w + b[2]) * dt),
            ];
            ekf.predict(v, w, dt);
            let z = [
                self.pose[0] + self.noise[0].sample(&mut self.rng),
                self.pose[1] + self.noise[1].sample(&mut self.rng),
                wrap_angle(self.pose[2] + self.noise[2].sample(&mut self.rng)),
            ];
            ekf.correct(z);
        }
    }
}

fn within(got: [f64; 3], want: [f64; 3], rel: f64, abs: f64) -> bool {
    got.iter()
        .zip(want)
        .all(|(g, w)| (g - w).abs() <= rel * w.abs() + abs)
}

#[test]
fn the_ekf_converges_to_known_slip_and_tracks_a_step_change() {
    for seed in 0..5 {
        let mut ekf = SlipEkf::new(SlipEkfParams::default());
        let mut truth = Truth::new(seed);
        let (a, b) = ([0.8, 0.75, 0.6], [0.02, -0.03, 0.05]);
        truth.run(&mut ekf, a, b, 0.0, 20.0);
        assert!(
            within(ekf.alpha(), a, 0.10, 0.0),
            "seed {seed}: alpha {:?} vs {a:?}",
            ekf.alpha()
        );
        // β is a small shift (a few cm/s): held to 10 % plus 0.02 absolute.
        assert!(
            within(ekf.beta(), b, 0.10, 0.02),
            "seed {seed}: beta {:?} vs {b:?}",
            ekf.beta()
        );
        // The ground changes: turning slips much more.
        let a2 = [0.8, 0.75, 0.35];
        truth.run(&mut ekf, a2, b, 20.0, 20.0);
        assert!(
            within(ekf.alpha(), a2, 0.10, 0.0),
            "seed {seed}: after the step alpha {:?} vs {a2:?}",
            ekf.alpha()
        );
        let p = ekf.pose();
        assert!((p[0] - truth.pose[0]).hypot(p[1] - truth.pose[1]) < 0.05);
    }
}

#[test]
fn angles_wrap_and_the_filter_survives_jumps_gaps_and_garbage() {
    let mut ekf = SlipEkf::new(SlipEkfParams::default());
    let mut truth = Truth::new(9);
    // Spinning fast crosses ±π many times.
    let spin = |ekf: &mut SlipEkf, truth: &mut Truth| {
        for _ in 0..500 {
            let [x, y, th] = truth.pose;
            truth.pose = [x, y, wrap_angle(th + 1.5 * 0.02)];
            ekf.predict(0.0, 1.5, 0.02);
            ekf.correct(truth.pose);
        }
    };
    spin(&mut ekf, &mut truth);
    assert!(wrap_angle(ekf.pose()[2] - truth.pose[2]).abs() < 0.05);
    assert!((ekf.alpha()[2] - 1.0).abs() < 0.1, "{:?}", ekf.alpha());
    // Garbage in: ignored.
    ekf.predict(f64::NAN, 0.0, 0.02);
    ekf.correct([f64::INFINITY, 0.0, 0.0]);
    ekf.predict(0.3, 0.0, -1.0);
    assert!(ekf
        .pose()
        .iter()
        .chain(ekf.alpha().iter())
        .all(|v| v.is_finite()));
    // A relocalisation 3 m away: the pose follows at once, the parameters are kept.
    let before = ekf.alpha();
    ekf.predict(0.0, 0.0, 0.02);
    ekf.correct([3.0, 0.0, 0.0]);
    assert_eq!(ekf.resets, 1);
    assert!((ekf.pose()[0] - 3.0).abs() < 1e-12);
    assert_eq!(ekf.alpha(), before);
    // A 2 s gap in the data: no integration across it, the pose comes from the next fix.
    ekf.predict(0.5, 0.0, 2.0);
    ekf.correct([3.5, 0.2, 0.1]);
    assert_eq!(ekf.pose(), [3.5, 0.2, 0.1]);
    for v in ekf.sigma() {
        assert!(v.is_finite() && v >= 0.0);
    }
}

#[test]
fn the_modification_is_eq_5_15_with_the_pseudo_inverse() {
    let limits = crate::robot::RobotDescription::storm().limits;
    let p = AdrcParams::default();
    for &(theta, alpha, beta) in &[
        (0.3, [0.8, 0.7, 0.6], [0.01, -0.02, 0.05]),
        (2.5, [1.2, 0.9, 0.5], [0.0, 0.03, -0.04]),
        (-1.7, [0.6, 0.6, 0.9], [0.02, 0.02, 0.0]),
    ] {
        let u = Twist::new(0.3, 0.2);
        let got = modify(u, theta, alpha, beta, &p, &limits);
        let c = nalgebra::Matrix3x2::new(theta.cos(), 0.0, theta.sin(), 0.0, 0.0, 1.0);
        let a = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::from(alpha));
        let b = nalgebra::Vector3::from(beta);
        let want = c.pseudo_inverse(1e-12).unwrap()
            * a.try_inverse().unwrap()
            * (c * nalgebra::Vector2::new(u.v, u.w) - b);
        assert!((got.v - want[0]).abs() < 1e-9 && (got.w - want[1]).abs() < 1e-9);
        // Applied to the slipping robot, the modified command gives the ideal heading rate
        // and, along the heading, the ideal speed.
        let moved = a * c * nalgebra::Vector2::new(got.v, got.w) + b;
        assert!((moved[2] - u.w).abs() < 1e-9);
        let along = moved[0] * theta.cos() + moved[1] * theta.sin();
        if alpha[0] == alpha[1] {
            assert!((along - u.v).abs() < 1e-9, "{along} vs {}", u.v);
        }
    }
    // Near-singular A and limits: never more than the robot may do, never NaN.
    let w = modify(
        Twist::new(1.0, 1.0),
        0.0,
        [0.0, 0.0, 1e-9],
        [0.0; 3],
        &p,
        &limits,
    );
    assert!(
        w.v <= limits.max_linear_mps && w.w <= limits.max_angular_rps,
        "{w:?}"
    );
    let n = modify(
        Twist::new(0.5, 0.0),
        0.0,
        [f64::NAN; 3],
        [f64::NAN; 3],
        &p,
        &limits,
    );
    assert!(n.is_finite() && (n.v - 0.5).abs() < 1e-12);
}

#[test]
fn the_correction_waits_until_the_filter_is_sure_of_it() {
    let mut ekf = SlipEkf::new(SlipEkfParams::default());
    ekf.correct([0.0, 0.0, 0.0]);
    let u = Twist::new(0.3, 0.4);
    // Fresh: nothing is trusted, the modification leaves the command alone.
    assert_eq!(ekf.trusted_for(u, 0.0, 0.1), ([1.0; 3], [0.0; 3]));
    let mut truth = Truth::new(4);
    let (a, b) = ([0.8, 0.75, 0.6], [0.02, -0.03, 0.05]);
    truth.run(&mut ekf, a, b, 0.0, 20.0);
    let (ta, tb) = ekf.trusted_for(u, truth.pose[2], 0.1);
    assert_eq!(
        (ta, tb),
        (ekf.alpha(), ekf.beta()),
        "converged: all trusted"
    );
}
