use super::referee::{Call, Event, FailureKind, Referee};
use super::*;
use crate::geom::Twist;
use crate::physics::Contact;
use crate::robot::RobotDescription;
use crate::sim::{SimParams, SimRobot};
use crate::terrain::BoxObstacle;
use std::sync::Arc;

fn disaster() -> Terrain {
    Terrain::builtin("disaster-site").unwrap().unwrap()
}

fn file(objects: &str) -> String {
    format!(
        r#"{{"name": "m", "start": [2.0, 5.5, 0.0], "time_limit_s": 60, "objects": [{objects}]}}"#
    )
}

#[test]
fn a_mission_file_with_a_bad_object_is_refused_naming_it() {
    let t = disaster();
    let off = Mission::from_json(
        &file(r#"{"kind": "human", "x": 5, "y": 5}, {"kind": "fire", "x": 31, "y": 5}"#),
        &t,
    )
    .unwrap_err()
    .to_string();
    assert!(
        off.starts_with("object 1 (fire) at (31.00, 5.00) is off the map"),
        "{off}"
    );
    let inside = Mission::from_json(&file(r#"{"kind": "medicine", "x": 23.5, "y": 10.0}"#), &t)
        .unwrap_err()
        .to_string();
    assert!(
        inside.starts_with("object 0 (medicine) at (23.50, 10.00) is inside obstacle 0"),
        "{inside}"
    );
    let kind = Mission::from_json(&file(r#"{"kind": "cat", "x": 5, "y": 5}"#), &t)
        .unwrap_err()
        .to_string();
    assert!(kind.contains("unknown variant `cat`"), "{kind}");
    let other = Mission::from_json(
        r#"{"name": "m", "terrain": "ridge", "start": [2, 5, 0], "objects": [{"kind": "fire", "x": 5, "y": 5}]}"#,
        &t,
    )
    .unwrap_err()
    .to_string();
    assert!(other.contains("--terrain ridge"), "{other}");
    assert_eq!(
        Mission::from_json(&file(""), &t).unwrap_err(),
        MissionError::Empty
    );
    let good = Mission::from_json(&file(r#"{"kind": "fire", "x": 8, "y": 5.5}"#), &t).unwrap();
    assert_eq!(good.objects.len(), 1);
    assert_eq!(good.time_limit_s, 60.0);
}

#[test]
fn the_built_in_mission_places_the_seeds_three_objects_apart_on_open_ground() {
    let t = disaster();
    let mut xs = Vec::new();
    for seed in 1..=20 {
        let m = Mission::search_and_rescue(&t, seed);
        m.check(&t).unwrap();
        let kinds: Vec<_> = m.objects.iter().map(|o| o.kind).collect();
        assert_eq!(
            kinds,
            [ObjectKind::Human, ObjectKind::Fire, ObjectKind::Medicine]
        );
        for (i, a) in m.objects.iter().enumerate() {
            assert!(
                blocking(&t, a.x, a.y, a.kind.radius_m() + 0.5).is_none(),
                "seed {seed}: {a:?}"
            );
            assert!(slope(&t, a.x, a.y) < 0.25, "seed {seed}: {a:?}");
            for b in &m.objects[i + 1..] {
                assert!((a.x - b.x).hypot(a.y - b.y) > 4.0, "seed {seed}");
            }
        }
        xs.push(m.objects[0].x);
    }
    // Seeded: the same seed the same course, another seed another.
    assert_eq!(
        Mission::search_and_rescue(&t, 3),
        Mission::search_and_rescue(&t, 3)
    );
    assert!(xs.windows(2).any(|w| w[0] != w[1]));
}

#[test]
fn the_camera_sees_what_is_ahead_and_not_what_a_wall_hides() {
    let t = disaster();
    let o = |x: f64, y: f64| Object {
        kind: ObjectKind::Fire,
        x,
        y,
    };
    let pose = |x: f64, y: f64, yaw: f64| Pose {
        x,
        y,
        z: t.height_at(x, y),
        yaw,
        ..Pose::default()
    };
    let robot = pose(2.0, 5.5, 0.0);
    assert!(in_view(&t, &robot, &o(4.5, 5.5), 3.0));
    assert!(!in_view(&t, &robot, &o(6.0, 5.5), 3.0), "beyond the range");
    assert!(!in_view(&t, &robot, &o(0.8, 5.5), 3.0), "behind");
    assert!(
        !in_view(&t, &robot, &o(3.0, 7.5), 3.0),
        "outside the field of view"
    );
    // Outside the collapsed building, facing its west wall: the inside is hidden.
    let outside = pose(18.8, 11.6, 0.0);
    assert!(!in_view(&t, &outside, &o(21.0, 11.6), 3.0));
    // Through the doorway it is seen.
    let door = pose(18.8, 14.0, 0.0);
    assert!(in_view(&t, &door, &o(21.0, 14.0), 3.0));
}

/// Drives `robot` under `cmd` for `seconds`, the referee looking every 0.1 s and putting
/// the robot back at the start as it asks; the calls it made.
fn drive(
    sim: &mut SimRobot,
    referee: &mut Referee,
    start: PlanarPose,
    cmd: Twist,
    seconds: f64,
) -> Vec<Call> {
    let mut calls = Vec::new();
    let steps = (seconds / sim.dt_s()).round() as usize;
    for k in 1..=steps {
        sim.step(cmd);
        if k % 10 == 0 {
            let w = sim.world();
            let c = referee.observe(w.time_s(), &w.pose(), w.collision(), cmd);
            if c == Call::Reset {
                sim.put_back(start).unwrap();
            }
            calls.push(c);
        }
    }
    calls
}

fn setup(terrain: Terrain, start: [f64; 3]) -> (SimRobot, Referee, PlanarPose) {
    let terrain = Arc::new(terrain);
    let robot = Arc::new(RobotDescription::storm());
    let m = Mission::new(
        "test".into(),
        start,
        120.0,
        vec![Object {
            kind: ObjectKind::Fire,
            x: 1.0,
            y: 1.0,
        }],
    );
    let at = m.start_pose();
    let sim = SimRobot::new(terrain.clone(), robot.clone(), SimParams::default(), at).unwrap();
    let r = Referee::new(m, terrain, robot.limits, Condition::Baseline);
    (sim, r, at)
}

#[test]
fn driving_into_a_wall_is_one_collision_and_pushing_on_is_a_failure_and_a_reset() {
    let mut t = Terrain::flat("walled", 8.0, 0.05, 0.8);
    t.obstacles.push(BoxObstacle {
        center: [5.0, 4.0, 0.4],
        size: [0.3, 4.0, 0.8],
        yaw: 0.0,
    });
    let (mut sim, mut r, start) = setup(t, [2.5, 4.0, 0.0]);
    // 2.3 m to the wall at 0.5 m/s, then held against it.
    drive(&mut sim, &mut r, start, Twist::new(0.5, 0.0), 8.0);
    let st = r.status().clone();
    let p = sim.world().pose();
    assert_eq!(
        (st.collisions, st.failures),
        (1, 0),
        "{:?} at {p:?}",
        r.events()
    );
    assert!(matches!(
        r.events().last(),
        Some(Event::Collision {
            with: Contact::Obstacle,
            ..
        })
    ));
    // Ten seconds of pushing without getting anywhere: stuck, and back at the start.
    let calls = drive(&mut sim, &mut r, start, Twist::new(0.5, 0.0), 8.0);
    assert_eq!(
        calls.iter().filter(|c| **c == Call::Reset).count(),
        1,
        "{:?} at {:?}",
        r.events(),
        sim.world().pose()
    );
    assert_eq!(r.status().failures, 1);
    assert!(r.events().iter().any(|e| matches!(
        e,
        Event::Failure {
            kind: FailureKind::Stuck,
            ..
        }
    )));
    assert!(
        sim.world().pose().x < 4.6,
        "put back, then driving again: {:?}",
        sim.world().pose()
    );
}

#[test]
fn tipping_off_a_ledge_is_one_failure_and_the_robot_is_put_back_at_the_start() {
    // A 0.6 m plateau ending in a cliff at x = 3.
    let mut t = Terrain::flat("ledge", 6.0, 0.05, 0.8);
    for j in 0..t.ny {
        for i in 0..t.nx {
            if (i as f64) * t.resolution < 3.0 {
                t.heights[j * t.nx + i] = 0.6;
            }
        }
    }
    let (mut sim, mut r, start) = setup(t, [2.0, 3.0, 0.0]);
    let mut calls = Vec::new();
    let steps = (6.0 / sim.dt_s()).round() as usize;
    let mut after_reset = None;
    for k in 1..=steps {
        let cmd = if after_reset.is_some() {
            Twist::ZERO
        } else {
            Twist::new(0.5, 0.0)
        };
        sim.step(cmd);
        if k % 10 == 0 {
            let w = sim.world();
            let c = r.observe(w.time_s(), &w.pose(), w.collision(), cmd);
            if c == Call::Reset {
                sim.put_back(start).unwrap();
                after_reset = Some(sim.world().pose());
            }
            calls.push(c);
        }
    }
    assert_eq!(r.status().failures, 1, "{:?}", r.events());
    assert!(r
        .events()
        .iter()
        .any(|e| matches!(e, Event::Failure { kind: FailureKind::Tipover, x, .. } if *x > 2.8)));
    let p = after_reset.unwrap();
    assert!(
        (p.x - 2.0).abs() < 0.05 && (p.y - 3.0).abs() < 0.05 && p.z > 0.5,
        "{p:?}"
    );
    assert!(p.roll.abs() < 0.05 && p.pitch.abs() < 0.05, "{p:?}");
    // The clock ran on.
    assert!(sim.world().time_s() > 5.0);
}

#[test]
fn an_object_in_view_within_range_for_a_second_is_found_and_all_found_ends_the_trial() {
    let terrain = Arc::new(Terrain::flat("flat", 8.0, 0.05, 0.8));
    let robot = Arc::new(RobotDescription::storm());
    let m = Mission::new(
        "one".into(),
        [2.0, 4.0, 0.0],
        60.0,
        vec![Object {
            kind: ObjectKind::Medicine,
            x: 4.5,
            y: 4.0,
        }],
    );
    let mut r = Referee::new(m, terrain.clone(), robot.limits, Condition::Warn);
    let pose = Pose {
        x: 2.0,
        y: 4.0,
        ..Pose::default()
    };
    let mut t = 0.0;
    let mut last = Call::Continue;
    while last == Call::Continue && t < 5.0 {
        last = r.observe(t, &pose, None, Twist::ZERO);
        t += 0.1;
    }
    assert_eq!(last, Call::Over);
    let found = r.status().objects[0].found_s.unwrap();
    assert!((found - 1.0).abs() < 0.05, "{found}");
    assert_eq!(r.status().end, Some(referee::End::AllFound));
    // Turned away, it is never found: the time runs out.
    let mut r = Referee::new(r.mission().clone(), terrain, robot.limits, Condition::Warn);
    let away = Pose {
        yaw: std::f64::consts::PI,
        ..pose
    };
    let mut t = 0.0;
    while r.observe(t, &away, None, Twist::ZERO) == Call::Continue {
        t += 0.5;
    }
    assert_eq!(r.status().end, Some(referee::End::TimeUp));
    assert!(!r.status().objects[0].seen);
}
