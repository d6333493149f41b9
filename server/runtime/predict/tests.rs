use super::*;
use crate::predict::Verdict;
use crate::predict::{Failure, TrajectoryPoint};

fn prediction(verdict: Verdict, t: Option<f64>) -> Prediction {
    Prediction {
        verdict,
        reason: None,
        failure: t.map(|t| Failure {
            kind: verdict,
            t,
            x: 0.0,
            y: 0.0,
            contact: None,
        }),
        trajectory: vec![TrajectoryPoint {
            t: 0.0,
            x: 0.0,
            y: 0.0,
            z: 0.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
        }],
        compute_ms: 1.0,
        cmd: Twist::ZERO,
        horizon_s: 3.0,
    }
}

#[test]
fn alert_rises_as_the_failure_comes_closer() {
    assert_eq!(
        Alert::from_prediction(&prediction(Verdict::Ok, None)),
        Alert::NONE
    );
    let far = Alert::from_prediction(&prediction(Verdict::Collision, Some(2.9)));
    let mid = Alert::from_prediction(&prediction(Verdict::Collision, Some(1.5)));
    let near = Alert::from_prediction(&prediction(Verdict::Tipover, Some(0.3)));
    assert!(
        far.level >= 0.2 && far.level < mid.level && mid.level < near.level,
        "{far:?} {mid:?} {near:?}"
    );
    assert_eq!(near.level, 1.0);
    assert_eq!(near.kind, Some(Verdict::Tipover));
    assert_eq!(near.time_to_failure, Some(0.3));
    let unknown = Alert::from_prediction(&prediction(Verdict::Unknown, None));
    assert_eq!(unknown.kind, Some(Verdict::Unknown));
}

#[test]
fn the_alert_says_how_likely_the_failure_is() {
    use crate::predict::ensemble::Ensemble;
    let failure = |t| Failure {
        kind: Verdict::Tipover,
        t,
        x: 0.0,
        y: 0.0,
        contact: None,
    };
    let ensemble = |failed: usize, earliest: Option<f64>| Ensemble {
        n: 32,
        requested: 32,
        failed,
        failure_share: failed as f64 / 32.0,
        kind: earliest.map(|_| Verdict::Tipover),
        earliest: earliest.map(failure),
        safe: failed <= 1,
        envelope: vec![],
    };
    let ok = prediction(Verdict::Ok, None);
    // One future in 32 fails: within the safe share, no alert, but the odds are said.
    let a = Alert::from_ensemble(&ok, &ensemble(1, Some(1.0)));
    assert_eq!(
        (a.kind, a.level, a.probability),
        (None, 0.0, Some(1.0 / 32.0))
    );
    // A quarter fail 1 s ahead while the nominal line is safe: an alert, less urgent
    // than a certain one, never below the level of a failure at the horizon.
    let some = Alert::from_ensemble(&ok, &ensemble(8, Some(1.0)));
    let all = Alert::from_ensemble(&ok, &ensemble(32, Some(1.0)));
    assert_eq!(some.kind, Some(Verdict::Tipover));
    assert_eq!(some.time_to_failure, Some(1.0));
    assert_eq!(some.probability, Some(0.25));
    assert!(
        some.level >= 0.2 && some.level < all.level,
        "{some:?} {all:?}"
    );
    let line = Alert::from_prediction(&prediction(Verdict::Tipover, Some(1.0)));
    assert!((all.level - line.level).abs() < 1e-12);
    // The nominal line fails but no other future does: its own alert.
    let alone = Alert::from_ensemble(
        &prediction(Verdict::Tipover, Some(2.0)),
        &ensemble(1, Some(2.0)),
    );
    assert_eq!(alone.kind, Some(Verdict::Tipover));
}

#[test]
fn the_start_is_advanced_by_the_links_delay_along_the_measured_arc() {
    // The embedded robot: its measurement's age and the last prediction's time.
    assert!((lead_s(None, 30, 20.0, 1.0) - 0.05).abs() < 1e-12);
    assert!((lead_s(Some(120.0), 30, 0.0, 1.0) - 0.15).abs() < 1e-12);
    assert_eq!(lead_s(Some(5000.0), 0, 0.0, 1.0), 1.0);
    assert_eq!(lead_s(Some(f64::NAN), 10, f64::NAN, 1.0), 0.01);
    let p = crate::geom::Pose {
        x: 1.0,
        y: 2.0,
        yaw: 0.0,
        ..Default::default()
    };
    let straight = advance(p, Twist::new(0.5, 0.0), 0.2);
    assert!((straight.x - 1.1).abs() < 1e-12 && (straight.y - 2.0).abs() < 1e-12);
    // A quarter circle of radius 1 m: from (1, 2) facing +x to (2, 3) facing +y.
    let q = std::f64::consts::FRAC_PI_2;
    let arc = advance(p, Twist::new(1.0, 1.0), q);
    assert!(
        (arc.x - 2.0).abs() < 1e-9 && (arc.y - 3.0).abs() < 1e-9,
        "{arc:?}"
    );
    assert!((arc.yaw - q).abs() < 1e-12);
}

#[test]
fn the_fan_stays_within_limits_and_includes_stopping() {
    let f = fan(Twist::new(0.8, 0.9), 1.0, 1.0);
    assert!(f.len() >= 10 && f.len() <= 17, "{}", f.len());
    assert_eq!(fan(Twist::new(0.5, 0.0), 1.0, 1.0).len(), 17);
    assert!(
        f.contains(&Twist::new(0.4, 0.9)),
        "slowing on the same course"
    );
    assert!(!f.contains(&Twist::new(0.8, 0.9)), "not the command itself");
    assert!(f.iter().all(|c| c.v.abs() <= 1.0 && c.w.abs() <= 1.0));
    assert!(f.contains(&Twist::ZERO));
    // Steering round counts for less than slowing down.
    let cmd = Twist::new(0.5, 0.0);
    assert!(
        distance(Twist::new(0.5, -0.3), cmd, 1.0, 1.0)
            < distance(Twist::new(0.375, 0.0), cmd, 1.0, 1.0)
    );
}

fn wall() -> Predictor {
    let mut t = crate::terrain::Terrain::flat("wall", 8.0, 0.1, 0.8);
    t.obstacles.push(crate::terrain::BoxObstacle {
        center: [4.0, 4.0, 0.25],
        size: [0.2, 1.2, 0.5],
        yaw: 0.0,
    });
    // With the live predictor's clearance.
    let params = crate::predict::PredictParams {
        clearance_m: crate::runtime::predict::LIVE_CLEARANCE_M,
        ..Default::default()
    };
    Predictor::new(
        Arc::new(t),
        Arc::new(crate::robot::RobotDescription::storm()),
        params,
    )
    .unwrap()
}

/// At rest at `x` on the wall's line, facing it (its face at x = 3.9).
fn short_of_the_wall(x: f64) -> StartState {
    StartState::at_rest(crate::geom::PlanarPose {
        x,
        y: 4.0,
        yaw: 0.0,
    })
}

#[test]
fn suggests_turning_away_from_a_wall() {
    let p = wall();
    let start = short_of_the_wall(2.6);
    let cmd = Twist::new(0.6, 0.0);
    assert!(p.predict(&start, cmd).verdict.is_failure());
    let s =
        closest_safe(&p, &start, cmd, Judge::Held, &Judging::single()).expect("a safe alternative");
    assert_eq!(s.verdict, Verdict::Ok);
    assert!(s.cmd.w.abs() > 0.2, "steered, not stopped: {:?}", s.cmd);
}

#[test]
fn a_cycle_out_of_time_judges_no_alternative() {
    let p = wall();
    let start = short_of_the_wall(2.6);
    let cmd = Twist::new(0.6, 0.0);
    let wants = Wants {
        suggestion: true,
        assisting: true,
    };
    let in_time = judge_held(&p, &start, cmd, wants, 1.0, &Judging::single());
    assert!(in_time.prediction.verdict.is_failure());
    assert!(in_time.suggestion.is_some());
    let late = Judging {
        deadline: Some(std::time::Instant::now() - Duration::from_millis(1)),
        ..Judging::single()
    };
    assert!(closest_safe(&p, &start, cmd, Judge::Held, &late).is_none());
    let j = judge_held(&p, &start, cmd, wants, 1.0, &late);
    // The held command's own line still runs, and still fails.
    assert_eq!(j.prediction.verdict, in_time.prediction.verdict);
    assert!(j.suggestion.is_none(), "{:?}", j.suggestion.map(|s| s.cmd));
    assert_eq!(j.assist, Some(Twist::ZERO), "nothing judged: a stop");
}

#[test]
fn assist_steers_early_and_sends_only_what_the_robot_can_stop_from() {
    assert_eq!(steer_share(0.2), 0.0);
    assert!((steer_share(0.4) - 0.5).abs() < 1e-12);
    assert_eq!(steer_share(0.9), 1.0);
    let p = wall();
    let cmd = Twist::new(0.6, 0.0);
    let at = short_of_the_wall;
    let stops_safely = |s: &StartState, c| p.predict_then_stop(s, c, 1.0).verdict == Verdict::Ok;
    // 1.3 m short of the wall: holding on collides, a turn at speed does not.
    let far = at(2.6);
    assert!(p.predict(&far, cmd).verdict.is_failure());
    let turn = closest_safe(&p, &far, cmd, Judge::Held, &Judging::single()).unwrap();
    // Halfway: halfway into the turn, at speed, which the robot can stop from.
    let half = assist_command(
        &p,
        &far,
        cmd,
        Steering {
            suggestion: Some(&turn),
            share: 0.5,
        },
        1.0,
        &Judging::single(),
    );
    assert!(
        (half.w - turn.cmd.w / 2.0).abs() < 1e-9 && half.v == cmd.v,
        "{half:?}"
    );
    assert!(stops_safely(&far, half));
    // No turn to suggest: the command itself while a second of it and a stop are safe.
    assert_eq!(
        assist_command(
            &p,
            &far,
            cmd,
            Steering {
                suggestion: None,
                share: 0.5
            },
            1.0,
            &Judging::single()
        ),
        cmd
    );
    // 0.4 m short: a second more would hit it; assist sends what it can stop from.
    let near = at(3.5);
    assert!(!stops_safely(&near, cmd));
    let sent = assist_command(
        &p,
        &near,
        cmd,
        Steering {
            suggestion: None,
            share: 1.0,
        },
        1.0,
        &Judging::single(),
    );
    assert_ne!(sent, cmd);
    assert!(stops_safely(&near, sent), "{sent:?}");
}

#[test]
fn cycle_times_are_summed_up_every_so_many_cycles() {
    let mut c = CycleTimes::default();
    // 1, 2, ..., EVERY ms: nothing until the last, then its median, p95 and max.
    for k in 1..CycleTimes::EVERY {
        assert_eq!(c.push(k as f64), None);
    }
    let n = CycleTimes::EVERY as f64;
    let (median, p95, max) = c.push(n).expect("a summary");
    assert!((median - n / 2.0).abs() <= 1.0, "{median}");
    assert!((p95 - 0.95 * n).abs() <= 1.0, "{p95}");
    assert_eq!(max, n);
    // And a fresh window after it.
    assert_eq!(c.push(5.0), None);
}

#[test]
fn backing_out_from_a_standstill_is_straightened_but_never_into_a_wall() {
    let p = wall();
    let judging = Judging::single();
    let judge = Judge::ThenStop(1.0);
    // Facing away from the wall 0.5 m in front of it: backing is a collision, so the way
    // out does not send it, and assist holds the robot (or sends what it can stop from).
    let start = StartState::at_rest(crate::geom::PlanarPose {
        x: 4.55,
        y: 4.0,
        yaw: 0.0,
    });
    let back = Twist::new(-0.4, 0.3);
    assert!(p.predict_then_stop(&start, back, 1.0).verdict.is_failure());
    assert_eq!(way_out(&p, &start, back, judge, &judging), None);
    let sent = assist_command(
        &p,
        &start,
        back,
        Steering {
            suggestion: None,
            share: 1.0,
        },
        1.0,
        &judging,
    );
    assert!(
        p.predict_then_stop(&start, sent, 1.0).verdict == Verdict::Ok,
        "{sent:?}"
    );
    // On open ground it backs out straight at the operator's speed; not while moving, and
    // not for a forward command.
    let open = short_of_the_wall(1.0);
    assert_eq!(
        way_out(&p, &open, back, judge, &judging),
        Some(Twist::new(-0.4, 0.0))
    );
    let mut moving = open;
    moving.twist = Twist::new(-0.3, 0.0);
    assert_eq!(way_out(&p, &moving, back, judge, &judging), None);
    assert_eq!(
        way_out(&p, &open, Twist::new(0.4, 0.0), judge, &judging),
        None
    );
}
