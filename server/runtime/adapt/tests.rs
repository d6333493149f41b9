use super::*;
use crate::geom::PlanarPose;
use crate::predict::PredictParams;
use crate::robot::RobotDescription;
use crate::sim::{SimParams, SimRobot};
use crate::terrain::Terrain;

/// Commands an operator holds for 2.5 s each, forward and back so that the robot stays on
/// the 6 m square of flat ground.
const DRIVE: [(f64, f64); 6] = [
    (0.0, 0.8),
    (0.3, 0.4),
    (0.0, -1.0),
    (-0.3, 0.4),
    (0.2, -0.6),
    (-0.2, -0.6),
];

fn flat() -> Arc<Terrain> {
    Arc::new(Terrain::builtin("flat").unwrap().unwrap())
}

fn model() -> Predictor {
    Predictor::new(
        flat(),
        Arc::new(RobotDescription::storm()),
        PredictParams::default(),
    )
    .unwrap()
}

/// A robot that turns about 45 % of what it is told: its drive makes track speeds for a
/// separation of 0.10 m where its tracks are 0.23 m apart.
fn under_steering() -> RobotDescription {
    let mut r = RobotDescription::storm();
    r.tracks.separation_m = Some(0.10);
    r
}

fn sim(robot: RobotDescription) -> SimRobot {
    let at = PlanarPose {
        x: 3.0,
        y: 3.0,
        yaw: 0.0,
    };
    SimRobot::new(flat(), Arc::new(robot), SimParams::default(), at).unwrap()
}

fn seen(m: &crate::sim::RobotSample, cmd: Twist, epoch: (u64, u64)) -> Seen {
    Seen {
        robot_t: m.t,
        pose: m.pose,
        track_mps: m.track_mps,
        cmd,
        link_ok: true,
        epoch,
    }
}

/// `robot` driven for `seconds` under [`DRIVE`], every window learnt from.
fn learnt(robot: RobotDescription, seconds: f64) -> Adapter {
    let predictor = model();
    let mut sim = sim(robot);
    let mut adapter = Adapter::new(AdaptParams::default());
    let dt = sim.dt_s();
    for k in 0..(seconds / dt) as usize {
        let t = k as f64 * dt;
        let (v, w) = DRIVE[(t / 2.5) as usize % DRIVE.len()];
        let cmd = Twist::new(v, w);
        if let Some(m) = sim.step(cmd) {
            if let Some(window) = adapter.push(&seen(&m, cmd, (0, 0)), "ground".into()) {
                adapter.learn(&window, &predictor);
            }
        }
    }
    adapter
}

/// Yaw turned and distance gone in 3 s from rest under `cmd`: by `robot`, and by the model
/// with `response`.
fn three_seconds(robot: RobotDescription, response: Option<Response>, cmd: Twist) -> [Pose; 2] {
    let mut s = sim(robot);
    let first = s.measure();
    let start = StartState {
        pose: first.pose,
        twist: first.twist,
        track_mps: first.track_mps,
    };
    let dt = s.dt_s();
    let mut end = first.pose;
    for _ in 0..(3.0 / dt).round() as usize {
        if let Some(m) = s.step(cmd) {
            end = m.pose;
        }
    }
    let predicted = model()
        .with_response(response)
        .follow(&start, &[(0.0, cmd)], &[3.0])
        .unwrap()[0];
    [end, predicted]
}

fn gap(a: &Pose, b: &Pose) -> (f64, f64) {
    (
        (a.x - b.x).hypot(a.y - b.y),
        wrap_angle(a.yaw - b.yaw).abs(),
    )
}

#[test]
fn a_robot_that_turns_less_than_the_model_is_learnt_within_a_minute() {
    let adapter = learnt(under_steering(), 60.0);
    let a = adapter.adaptation();
    let s = &a.summary;
    eprintln!("{s:?}");
    assert!(s.ready && s.turns >= 10, "{s:?}");
    let turn = s.turn_ratio.expect("turn ratio");
    assert!((0.25..0.7).contains(&turn), "{s:?}");
    for cmd in [
        Twist::new(0.0, 0.8),
        Twist::new(0.3, 0.4),
        Twist::new(0.2, -0.6),
    ] {
        let [robot, before] = three_seconds(under_steering(), None, cmd);
        let [_, after] = three_seconds(under_steering(), Some(a.response), cmd);
        let (pos_before, yaw_before) = gap(&robot, &before);
        let (pos_after, yaw_after) = gap(&robot, &after);
        eprintln!(
            "{cmd:?}: 3 s error {:.3} m {:.3} rad before, {:.3} m {:.3} rad after",
            pos_before, yaw_before, pos_after, yaw_after
        );
        let turned = wrap_angle(robot.yaw).abs();
        eprintln!(
            "robot turned {turned:.3} rad, the model {:.3} before, {:.3} after",
            wrap_angle(before.yaw).abs(),
            wrap_angle(after.yaw).abs()
        );
        assert!(
            yaw_after < 0.15 * turned.max(0.3),
            "{cmd:?}: {yaw_after} of {turned}"
        );
        assert!(yaw_after < 0.5 * yaw_before, "{cmd:?}");
        assert!(pos_after <= pos_before.max(0.02), "{cmd:?}");
    }
}

#[test]
fn the_models_own_robot_is_left_as_the_model() {
    let a = learnt(RobotDescription::storm(), 40.0).adaptation();
    eprintln!("{:?}", a.summary);
    assert!(a.summary.turns >= 5, "{:?}", a.summary);
    for cmd in [
        Twist::new(0.0, 0.8),
        Twist::new(0.3, 0.4),
        Twist::new(0.2, -0.6),
    ] {
        let (kv, kw) = a.response.gains(cmd);
        assert!(kv > 0.9 && kw > 0.85, "{cmd:?}: {kv} {kw}");
    }
}

#[test]
fn a_pose_jump_forgets_and_a_pinned_robot_teaches_nothing() {
    let predictor = model();
    let mut adapter = Adapter::new(AdaptParams::default());
    let cmd = Twist::new(0.3, 0.0);
    let pose = Pose {
        x: 3.0,
        y: 3.0,
        ..Default::default()
    };
    // Tracks turning, robot not moving: below a fifth of the model's progress.
    let mut windows = 0;
    for k in 0..200 {
        let m = crate::sim::RobotSample {
            t: k as f64 * 0.02,
            pose,
            twist: Twist::new(0.3, 0.0),
            track_mps: [0.3, 0.3],
            cmd_seq: 0,
        };
        if let Some(w) = adapter.push(&seen(&m, cmd, (0, 1)), "ground".into()) {
            windows += 1;
            assert_eq!(adapter.learn(&w, &predictor), None);
        }
    }
    assert!(windows >= 2, "{windows}");
    assert!(adapter.adaptation().response.is_identity());
    // What was learnt is forgotten on a pose jump.
    let mut adapter = learnt(under_steering(), 20.0);
    assert!(!adapter.adaptation().response.is_identity());
    let mut s = sim(under_steering());
    let m = s.step(cmd).unwrap_or_else(|| s.measure());
    adapter.push(&seen(&m, cmd, (1, 0)), "ground".into());
    let a = adapter.adaptation();
    assert!(
        a.response.is_identity() && a.summary.resets == 1,
        "{:?}",
        a.summary
    );
}

#[test]
fn each_material_learns_its_own() {
    let mut adapter = learnt(under_steering(), 20.0);
    let learnt_gains = adapter.adaptation().response;
    let mut s = sim(under_steering());
    let cmd = Twist::new(0.0, 0.8);
    let m = s.step(cmd).unwrap_or_else(|| s.measure());
    // The ground it was on, newly named by the classifier: what was learnt on it holds.
    adapter.push(&seen(&m, cmd, (0, 0)), "asphalt".into());
    assert_eq!(adapter.adaptation().response, learnt_gains);
    let mut later = m;
    later.t += 0.02;
    assert!(later.t < 1.0, "another drive: the clock went back");
    // Another material starts from the model.
    adapter.push(&seen(&later, cmd, (0, 0)), "vinyl".into());
    let a = adapter.adaptation();
    assert!(
        a.response.is_identity(),
        "a new material starts from the model"
    );
    assert_eq!(a.summary.material, "vinyl");
    later.t += 0.02;
    adapter.push(&seen(&later, cmd, (0, 0)), "asphalt".into());
    assert_eq!(adapter.adaptation().response, learnt_gains);
}

#[test]
fn a_robot_that_turns_more_than_the_model_is_learnt_but_never_past_its_command() {
    // The drive makes track speeds for 0.35 m where the tracks are 0.23 m apart: it turns
    // more than the model for the same command, and slips less than it would take to make
    // the command exactly.
    let mut over = RobotDescription::storm();
    over.tracks.separation_m = Some(0.35);
    let a = learnt(over.clone(), 60.0).adaptation();
    eprintln!("{:?}", a.summary);
    for cmd in [Twist::new(0.0, 0.8), Twist::new(0.3, 0.4)] {
        let [robot, before] = three_seconds(over.clone(), None, cmd);
        let [_, after] = three_seconds(over.clone(), Some(a.response), cmd);
        let (turned, b, f) = (
            wrap_angle(robot.yaw - 0.0).abs(),
            wrap_angle(before.yaw).abs(),
            wrap_angle(after.yaw).abs(),
        );
        eprintln!("{cmd:?}: robot {turned:.3} rad, model {b:.3} before, {f:.3} after");
        assert!((f - turned).abs() < 0.6 * (b - turned).abs(), "{cmd:?}");
        assert!(f <= cmd.w.abs() * 3.0 * 1.02, "{cmd:?}: past the command");
    }
}
