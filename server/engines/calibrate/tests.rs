use super::rollout::{self, ErrorStats, Layout, Part, RolloutError, Tags};
use super::*;
use crate::classify::data::Sample;
use crate::geom::{PlanarPose, Twist};
use crate::predict::{PredictParams, Predictor, StartState};
use crate::script::{self, Segment};
use crate::sim::SimParams;

fn flat() -> Arc<Terrain> {
    Arc::new(Terrain::flat("flat", 8.0, 0.1, 0.8))
}

/// A drive straight along x at `v`, sampled at 50 Hz with white noise on the pose.
fn straight(v: f64, seconds: f64, noise_m: f64) -> Drive {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let n = Normal::new(0.0, noise_m).unwrap();
    let samples = (0..(seconds * 50.0) as usize)
        .map(|k| {
            let t = k as f64 / 50.0;
            Sample {
                t,
                x: 1.0 + v * t + n.sample(&mut rng),
                y: 4.0 + n.sample(&mut rng),
                theta: 0.0,
                v,
                omega: 0.0,
                tilt: None,
            }
        })
        .collect();
    Drive {
        source: "straight".into(),
        samples,
        labels: None,
    }
}

#[test]
fn rollouts_start_from_the_smoothed_state_and_keep_the_last_quarter_out() {
    let d = straight(0.3, 20.0, 0.01);
    let t = flat();
    let rs = rollout::rollouts(&d, &t, &Layout::default(), &Tags::default());
    assert!(rs.len() >= 12, "{}", rs.len());
    // 1 cm of noise on each sample: the line fitted through 0.3 s of them knows the speed
    // to about 3 cm/s.
    let mean_v = rs.iter().map(|r| r.twist.v).sum::<f64>() / rs.len() as f64;
    assert!((mean_v - 0.3).abs() < 0.02, "{mean_v}");
    for r in &rs {
        assert!((r.twist.v - 0.3).abs() < 0.15, "{:?}", r.twist);
        assert!((r.pose.x - (1.0 + 0.3 * r.t0)).abs() < 0.01, "{:?}", r.pose);
        assert_eq!(r.targets.len(), 3);
        assert!((r.targets[2][0] - (1.0 + 0.3 * (r.t0 + 3.0))).abs() < 0.01);
        // The first command is in force at the start.
        assert!(r.commands[0].0 <= 0.0 && r.commands[0].1 == Twist::new(0.3, 0.0));
    }
    let split = 19.98 - 0.25 * 19.98;
    for r in &rs {
        match r.part {
            Part::Fit => assert!(r.t0 + 3.0 <= split),
            Part::HeldOut => assert!(r.t0 >= split),
            Part::Check => panic!("no check drive here"),
        }
    }
    assert!(rs.iter().any(|r| r.part == Part::HeldOut));
    // Kept out entirely: every rollout is a check.
    let check = rollout::rollouts(
        &d,
        &t,
        &Layout::default(),
        &Tags {
            check: true,
            ..Tags::default()
        },
    );
    assert!(check.iter().all(|r| r.part == Part::Check) && check.len() > rs.len());
}

#[test]
fn standing_still_and_gaps_make_no_rollouts() {
    let mut still = straight(0.0, 20.0, 0.005);
    let t = flat();
    let rs = rollout::rollouts(&still, &t, &Layout::default(), &Tags::default());
    assert!(
        rs.is_empty(),
        "{:?}",
        rs.iter().map(|r| r.twist).collect::<Vec<_>>()
    );
    // A second of silence in the middle of a drive: no rollout spans it.
    let mut d = straight(0.3, 20.0, 0.0);
    d.samples.retain(|s| !(9.0..10.0).contains(&s.t));
    let rs = rollout::rollouts(&d, &t, &Layout::default(), &Tags::default());
    assert!(!rs.is_empty());
    let spanning: Vec<f64> = rs
        .iter()
        .filter(|r| r.t0 + 3.0 > 9.0 && r.t0 - rollout::HISTORY_S < 9.99)
        .map(|r| r.t0)
        .collect();
    assert!(spanning.is_empty(), "{spanning:?}");
    still.samples.truncate(2);
    assert!(rollout::rollouts(&still, &t, &Layout::default(), &Tags::default()).is_empty());
}

#[test]
fn the_motors_start_where_the_commands_before_left_them() {
    let robot = RobotDescription::storm();
    let tau = robot.tracks.response_time_s;
    // Long at 0.5 m/s: the tracks run at 0.5.
    let steady = rollout::track_speeds_at_start(&robot, &[(-2.0, Twist::new(0.5, 0.0))]);
    assert!((steady[0] - 0.5).abs() < 1e-9 && (steady[1] - 0.5).abs() < 1e-9);
    // A stop one time constant ago: 1/e of the way left.
    let s = rollout::track_speeds_at_start(
        &robot,
        &[(-2.0, Twist::new(0.5, 0.0)), (-tau, Twist::ZERO)],
    );
    assert!((s[0] - 0.5 / std::f64::consts::E).abs() < 1e-6, "{s:?}");
    assert_eq!(rollout::track_speeds_at_start(&robot, &[]), [0.0; 2]);
}

#[test]
fn following_one_held_command_is_the_prediction_of_it() {
    let p = Predictor::new(
        flat(),
        Arc::new(RobotDescription::storm()),
        PredictParams::default(),
    )
    .unwrap();
    let start = StartState::at_rest(PlanarPose {
        x: 2.0,
        y: 4.0,
        yaw: 0.3,
    });
    let cmd = Twist::new(0.4, 0.5);
    let held = p.predict(&start, cmd);
    let followed = p.follow(&start, &[(0.0, cmd)], &[1.0, 2.0, 3.0]).unwrap();
    for (k, f) in followed.iter().enumerate() {
        let t = (k + 1) as f64;
        let q = held
            .trajectory
            .iter()
            .find(|q| (q.t - t).abs() < 1e-6)
            .unwrap();
        assert!(
            (q.x - f.x).abs() < 1e-9 && (q.y - f.y).abs() < 1e-9,
            "{q:?} {f:?}"
        );
    }
    // A stop after a second: the robot ends near where it was at 1 s.
    let stopped = p
        .follow(&start, &[(0.0, cmd), (1.0, Twist::ZERO)], &[1.0, 3.0])
        .unwrap();
    let moved = (stopped[1].x - stopped[0].x).hypot(stopped[1].y - stopped[0].y);
    assert!(moved < 0.05, "{moved}");
}

#[test]
fn quantiles_and_error_statistics() {
    let mut v = vec![5.0, 1.0, 3.0, 2.0, 4.0];
    assert_eq!(rollout::quantile(&mut v, 0.5), 3.0);
    assert_eq!(rollout::quantile(&mut v, 0.95), 5.0);
    assert!(rollout::quantile(&mut [], 0.5).is_nan());
    let errors: Vec<RolloutError> = (1..=20)
        .map(|k| RolloutError {
            at: vec![[0.0, 0.01 * k as f64, 0.0]; 3],
        })
        .collect();
    let s = ErrorStats::of(&errors);
    assert_eq!(s.n, 20);
    assert!((s.median_3s_m - 0.10).abs() < 1e-12 && (s.p95_3s_m - 0.19).abs() < 1e-12);
}

#[test]
fn knobs_name_their_fields_and_stay_within_what_the_description_accepts() {
    let base = RobotDescription::storm();
    let mut r = base.clone();
    let knobs = [
        Knob::new(KnobKind::Separation),
        Knob::new(KnobKind::ResponseTime),
        Knob::new(KnobKind::SpeedGain),
        Knob::on(KnobKind::Friction, "vinyl"),
        Knob::on(KnobKind::Lateral, "default"),
        Knob::on(KnobKind::Resistance, "vinyl"),
        Knob::new(KnobKind::TorqueLimit),
        Knob::new(KnobKind::ComHeight),
    ];
    for k in &knobs {
        // Far beyond any bound: clamped into it.
        k.set(&mut r, 1e6);
        k.set(&mut r, -1e6);
    }
    let text = serde_json::to_string(&r).unwrap();
    let back = RobotDescription::from_json(&text, "fitted.json").expect("a valid description");
    assert_eq!(back, r);
    assert_eq!(knobs[3].field(), "grip.vinyl.friction_scale");
    assert_eq!(knobs[4].get(&base), 1.0);
    // Materials are fitted where the drives spend long enough.
    let cov = BTreeMap::from([("default".to_string(), 100.0), ("vinyl".to_string(), 5.0)]);
    let ks = knobs_for(&CalibrateParams::default(), &cov);
    let fields: Vec<String> = ks.iter().map(Knob::field).collect();
    assert!(
        fields.contains(&"grip.default.friction_scale".to_string()),
        "{fields:?}"
    );
    assert!(!fields.iter().any(|f| f.contains("vinyl")), "{fields:?}");
}

#[test]
fn a_drive_too_short_to_fit_is_refused_with_the_reason() {
    let d = DriveData {
        drive: straight(0.3, 8.0, 0.0),
        terrain: flat(),
        check: false,
    };
    let e = calibrate(
        &[d],
        &RobotDescription::storm(),
        &CalibrateParams::default(),
        &|_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("start points") && e.contains("at least 10"),
        "{e}"
    );
}

/// `robot` on `t` driven eight times through a 1.5 s step of speed `v`, a stop and a turn
/// on the spot at `(w, seconds)`, alternately forward and back.
fn steps_and_turns(t: &Arc<Terrain>, robot: RobotDescription, v: f64, turn: (f64, f64)) -> Drive {
    let seg = |d, v, w| Segment {
        duration_s: d,
        cmd: Twist::new(v, w),
    };
    let mut plan = vec![seg(0.5, 0.0, 0.0)];
    for k in 0..8 {
        let s = if k % 2 == 0 { 1.0 } else { -1.0 };
        plan.extend([
            seg(1.5, v * s, 0.0),
            seg(0.5, 0.0, 0.0),
            seg(turn.1, 0.0, turn.0 * s),
        ]);
    }
    let start = PlanarPose {
        x: 4.0,
        y: 4.0,
        yaw: 0.0,
    };
    script::drive(
        t.clone(),
        Arc::new(robot),
        start,
        &plan,
        SimParams::default(),
    )
    .unwrap()
}

#[test]
fn a_faster_motor_loop_is_found_from_a_drive_of_the_robot_that_has_it() {
    // The simulated robot with a slow motor loop, driven through steps of speed and turn.
    let mut slow = RobotDescription::storm();
    slow.tracks.response_time_s = 0.15;
    let t = flat();
    let drive = steps_and_turns(&t, slow, 0.5, (0.8, 1.0));
    let params = CalibrateParams {
        fit: vec![KnobKind::ResponseTime],
        max_evaluations: Some(25),
        ..CalibrateParams::default()
    };
    let c = calibrate(
        &[DriveData {
            drive,
            terrain: t,
            check: false,
        }],
        &RobotDescription::storm(),
        &params,
        &|_, _| {},
    )
    .unwrap();
    let tau = c.params["tracks.response_time_s"].value;
    assert!((0.11..=0.19).contains(&tau), "{tau}");
    assert!(
        c.fit.after.median_1s_m < c.fit.before.median_1s_m,
        "{:?}",
        c.fit
    );
    assert_eq!(c.robot.tracks.response_time_s, tau);
}

#[test]
fn weak_motors_are_found_from_a_drive_of_the_robot_that_has_them() {
    // A twentieth of STORM's torque: it accelerates and turns on the spot more slowly.
    let mut weak = RobotDescription::storm();
    weak.tracks.torque_limit_nm = 0.5;
    let t = flat();
    let drive = steps_and_turns(&t, weak, 0.6, (1.2, 1.5));
    let params = CalibrateParams {
        fit: vec![KnobKind::TorqueLimit],
        max_evaluations: Some(25),
        ..CalibrateParams::default()
    };
    let data = [DriveData {
        drive,
        terrain: t,
        check: false,
    }];
    let c = calibrate(&data, &RobotDescription::storm(), &params, &|_, _| {}).unwrap();
    let p = &c.params["tracks.torque_limit_nm"];
    eprintln!("{p:?} held out {:?}", c.held_out);
    assert!(p.identified && (0.3..=0.8).contains(&p.value), "{p:?}");
    assert!(c.held_out.after.median_3s_m < c.held_out.before.median_3s_m);
}

#[test]
fn a_fit_worse_on_data_it_never_saw_is_warned_of_and_a_better_one_is_not() {
    let stats = |n, median_3s_m, p95_3s_m| ErrorStats {
        n,
        median_1s_m: 0.0,
        p95_1s_m: 0.0,
        median_2s_m: 0.0,
        p95_2s_m: 0.0,
        median_3s_m,
        p95_3s_m,
        median_3s_heading_rad: 0.0,
    };
    let part = |n, before: (f64, f64), after: (f64, f64)| BeforeAfter {
        before: stats(n, before.0, before.1),
        after: stats(n, after.0, after.1),
    };
    assert_eq!(
        worse_after("x", &part(30, (0.06, 0.15), (0.05, 0.10))),
        None
    );
    // The moderate hills' check drive: a smaller median, a larger tail.
    let w = worse_after(
        "the --held-out drives",
        &part(32, (0.061, 0.155), (0.057, 0.183)),
    )
    .expect("a warning");
    assert!(
        w.starts_with("the fit predicts the --held-out drives worse")
            && w.contains("95th percentile 15.5 cm -> 18.3 cm, over 32 predictions"),
        "{w}"
    );
    let w = worse_after("x", &part(14, (0.056, 0.147), (0.061, 0.165))).expect("a warning");
    assert!(w.contains("median 5.6 cm -> 6.1 cm"), "{w}");
    // The tail of 14 predictions is their largest error: not judged. Within 2 %: noise.
    assert_eq!(
        worse_after("x", &part(14, (0.022, 0.051), (0.017, 0.075))),
        None
    );
    assert_eq!(
        worse_after("x", &part(30, (0.05, 0.10), (0.0505, 0.101))),
        None
    );
}

/// Point turns on the spot at +-0.8 rad/s, 6 s each way, by a robot that turns at 10 % of
/// the command (a heavy skid-steer on grippy tracks), sampled at 50 Hz.
fn under_steering_point_turns() -> Drive {
    let mut theta = 0.0;
    let samples = (0..(36.0 * 50.0) as usize)
        .map(|k| {
            let t = k as f64 / 50.0;
            let w = if (t / 6.0) as usize % 2 == 0 {
                0.8
            } else {
                -0.8
            };
            theta += 0.1 * w / 50.0;
            Sample {
                t,
                x: 4.0,
                y: 4.0,
                theta,
                v: 0.0,
                omega: w,
                tilt: None,
            }
        })
        .collect();
    Drive {
        source: "point-turns".into(),
        samples,
        labels: None,
    }
}

fn median_3s(m: f64) -> ErrorStats {
    ErrorStats {
        n: 30,
        median_1s_m: m / 3.0,
        p95_1s_m: m,
        median_2s_m: m / 2.0,
        p95_2s_m: m,
        median_3s_m: m,
        p95_3s_m: 2.0 * m,
        median_3s_heading_rad: 0.1,
    }
}

/// The robot's point turns measured from the drive, the model's from its predictions of
/// them; a fit that gains under 20 % says so and names the point turns.
#[test]
fn a_robot_the_model_cannot_turn_like_is_named_not_fitted() {
    let d = under_steering_point_turns();
    let t = flat();
    let layout = Layout::default();
    let rs = rollout::rollouts(&d, &t, &layout, &Tags::default());
    let p = Predictor::new(
        t.clone(),
        Arc::new(RobotDescription::storm()),
        PredictParams::default(),
    )
    .unwrap();
    let errors: Vec<_> = rs
        .iter()
        .map(|r| rollout::error_of(&p, r, &layout.horizons))
        .collect();
    let turns = honest::point_turns(&rs, &errors, &layout.horizons).expect("point turns");
    // Rollouts across a reversal are not point turns one way: 4 of each 6 s segment.
    assert!((12..=30).contains(&turns.n), "{turns:?}");
    assert!((turns.robot - 0.1).abs() < 0.02, "{turns:?}");
    assert!(turns.model > turns.robot + 0.1, "{turns:?}");
    // A straight drive has none.
    let straight_rs = rollout::rollouts(&straight(0.3, 20.0, 0.0), &t, &layout, &Tags::default());
    let none = vec![None; straight_rs.len()];
    assert_eq!(
        honest::point_turns(&straight_rs, &none, &layout.horizons),
        None
    );

    let barely = BeforeAfter {
        before: median_3s(0.072),
        after: median_3s(0.070),
    };
    assert!(!honest::improved(&barely));
    let said = honest::not_improved(&barely, Some(&turns));
    eprintln!("{said}");
    assert!(said.contains("by 3 % (7.2 -> 7.0 cm median)"), "{said}");
    assert!(
        said.contains("point turns reach 10 % of the commanded yaw rate"),
        "{said}"
    );
    let fitted = BeforeAfter {
        before: median_3s(0.072),
        after: median_3s(0.040),
    };
    assert!(honest::improved(&fitted));
}
