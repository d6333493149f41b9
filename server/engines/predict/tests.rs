use super::*;

fn storm() -> Arc<RobotDescription> {
    Arc::new(RobotDescription::storm())
}

fn predictor(t: Terrain) -> Predictor {
    Predictor::new(Arc::new(t), storm(), PredictParams::default()).unwrap()
}

/// A terrain of `size` metres at 0.05 m whose height is `f(x, y)`.
fn shaped(size: f64, friction: f64, f: impl Fn(f64, f64) -> f64) -> Terrain {
    let mut t = Terrain::flat("shaped", size, 0.05, friction);
    for j in 0..t.ny {
        for i in 0..t.nx {
            t.heights[j * t.nx + i] = f(i as f64 * t.resolution, j as f64 * t.resolution);
        }
    }
    t
}

fn at(x: f64, y: f64, yaw: f64) -> StartState {
    StartState::at_rest(PlanarPose { x, y, yaw })
}

#[test]
fn straight_on_flat_ground_goes_v_times_t() {
    let p = predictor(Terrain::flat("flat", 8.0, 0.1, 0.8));
    // Already moving at 0.5 m/s, tracks at speed: the end point is v·t ahead.
    let start = StartState {
        twist: Twist::new(0.5, 0.0),
        track_mps: [0.5, 0.5],
        ..at(2.0, 4.0, 0.0)
    };
    let r = p.predict(&start, Twist::new(0.5, 0.0));
    assert_eq!(r.verdict, Verdict::Ok, "{:?}", r.failure);
    let end = r.trajectory.last().unwrap();
    assert!((end.t - 3.0).abs() < 1e-9);
    let advanced = end.x - 2.0;
    assert!((advanced - 1.5).abs() < 0.05 * 1.5, "advanced {advanced}");
    assert!((end.y - 4.0).abs() < 0.03);
    // From rest too (the motors' 50 ms lag costs 2.5 cm).
    let r = p.predict(&at(2.0, 4.0, 0.0), Twist::new(0.5, 0.0));
    assert!((r.trajectory.last().unwrap().x - 3.5).abs() < 0.075);
    assert!(r.trajectory.windows(2).all(|w| w[1].t > w[0].t));
}

/// The trajectory is a point every 0.1 s at any step: at 1/25 s (which does not divide
/// 0.1 s) the points between steps are interpolated, and agree with the 1/20 s
/// prediction's to within the steps' own difference.
#[test]
fn the_trajectory_is_sampled_every_period_whatever_the_step() {
    let terrain = Arc::new(Terrain::flat("flat", 8.0, 0.1, 0.8));
    let at_step = |hz: f64| {
        let params = PredictParams {
            dt_s: 1.0 / hz,
            solver_iterations: 3,
            ..PredictParams::default()
        };
        let p = Predictor::new(terrain.clone(), storm(), params).unwrap();
        p.predict(&at(2.0, 4.0, 0.3), Twist::new(0.4, 0.3))
    };
    let (fine, coarse) = (at_step(25.0), at_step(20.0));
    assert_eq!(fine.verdict, Verdict::Ok, "{:?}", fine.failure);
    assert_eq!(fine.trajectory.len(), 31);
    for (i, q) in fine.trajectory.iter().enumerate() {
        assert!((q.t - i as f64 * 0.1).abs() < 1e-9, "point {i} at {}", q.t);
    }
    // 0.1 s lies between the steps at 0.08 and 0.12 s, 0.3 s between 0.28 and 0.32 s: the
    // points there follow the 1/20 s prediction's closely all the same.
    for (a, b) in fine.trajectory.iter().zip(&coarse.trajectory) {
        assert!((a.t - b.t).abs() < 1e-9);
        let d = ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt();
        assert!(d < 0.03, "at {} s: {d} m apart", a.t);
    }
    let end = fine.trajectory.last().unwrap();
    assert!((end.yaw - coarse.trajectory.last().unwrap().yaw).abs() < 0.05);
}

fn incline(deg: f64) -> Terrain {
    let k = deg.to_radians().tan();
    shaped(6.0, 0.6, move |x, _| x * k)
}

#[test]
fn climbs_what_traction_allows_and_no_more() {
    let r = predictor(incline(15.0)).predict(&at(1.5, 3.0, 0.0), Twist::new(0.4, 0.0));
    assert_eq!(
        r.verdict,
        Verdict::Ok,
        "15 degrees at mu 0.6: {:?}",
        r.failure
    );
    let r = predictor(incline(40.0)).predict(&at(3.0, 3.0, 0.0), Twist::new(0.4, 0.0));
    assert!(
        matches!(r.verdict, Verdict::Stuck | Verdict::Tipover),
        "40 degrees at mu 0.6: {:?}",
        r.verdict
    );
}

#[test]
fn a_wall_ahead_is_a_collision_or_stuck_never_passed() {
    let mut t = Terrain::flat("wall", 6.0, 0.1, 0.8);
    t.obstacles.push(crate::terrain::BoxObstacle {
        center: [3.0, 3.0, 0.2],
        size: [0.2, 3.0, 0.4],
        yaw: 0.0,
    });
    let r = predictor(t).predict(&at(1.8, 3.0, 0.0), Twist::new(0.6, 0.0));
    assert!(
        matches!(r.verdict, Verdict::Collision | Verdict::Stuck),
        "{:?}",
        r.verdict
    );
    let f = r.failure.unwrap();
    assert!(
        f.x < 2.9 - 0.2,
        "failure at x {} is not before the wall",
        f.x
    );
    assert!(
        r.trajectory.iter().all(|p| p.x < 2.9),
        "a path through the wall"
    );
    assert!(f.t > 0.5 && f.t < 2.0, "t {}", f.t);
}

#[test]
fn driving_off_a_ledge_tips_over() {
    // A 0.6 m plateau ending in a cliff at x = 3.
    let t = shaped(6.0, 0.8, |x, _| if x < 3.0 { 0.6 } else { 0.0 });
    let r = predictor(t).predict(&at(2.2, 3.0, 0.0), Twist::new(0.5, 0.0));
    assert_eq!(r.verdict, Verdict::Tipover, "{:?}", r.failure);
    assert!(r.failure.unwrap().x > 2.8);
}

#[test]
fn driving_across_the_rim_of_a_steep_ditch_tips_over() {
    // A ditch 0.5 m deep along y = 3 with 60 degree walls; the robot drives into it.
    let t = shaped(6.0, 0.8, |_, y| {
        let d = (y - 3.0).abs();
        if d < 0.3 {
            -0.5
        } else if d < 0.3 + 0.5 / 60f64.to_radians().tan() {
            -0.5 + (d - 0.3) * 60f64.to_radians().tan()
        } else {
            0.0
        }
    });
    let r = predictor(t).predict(
        &at(3.0, 1.8, std::f64::consts::FRAC_PI_2),
        Twist::new(0.4, 0.0),
    );
    assert_eq!(r.verdict, Verdict::Tipover, "{:?}", r.failure);
    assert!(
        r.failure.unwrap().y > 2.3,
        "tips at the rim, not before: {:?}",
        r.failure
    );
}

#[test]
fn turning_in_place_slips_like_a_tracked_robot() {
    let p = predictor(Terrain::flat("flat", 6.0, 0.1, 0.8));
    let r = p.predict(&at(3.0, 3.0, 0.0), Twist::new(0.0, 1.0));
    assert_eq!(r.verdict, Verdict::Ok, "{:?}", r.failure);
    let mut turned = 0.0;
    for w in r.trajectory.windows(2) {
        turned += wrap_angle(w[1].yaw - w[0].yaw);
    }
    // Skip the first 0.3 s of spin-up.
    let rate = turned / 3.0;
    assert!(
        (0.5..=0.7).contains(&rate),
        "yaw rate {rate} rad/s for 1 rad/s commanded"
    );
}

#[test]
fn pushing_against_a_wall_in_place_is_stuck_and_starting_inside_one_fails_at_once() {
    let mut t = Terrain::flat("wall", 6.0, 0.1, 0.8);
    t.obstacles.push(crate::terrain::BoxObstacle {
        center: [3.0, 3.0, 0.3],
        size: [0.2, 3.0, 0.6],
        yaw: 0.0,
    });
    let p = predictor(t);
    let r = p.predict(&at(3.0, 3.0, 0.0), Twist::new(0.3, 0.0));
    assert_eq!(r.verdict, Verdict::Collision);
    assert_eq!(r.failure.unwrap().t, 0.0);
    assert_eq!(r.failure.unwrap().contact, Some(Contact::Obstacle));
    let r = p.predict(&at(30.0, 3.0, 0.0), Twist::new(0.3, 0.0));
    assert_eq!(r.verdict, Verdict::OffMap);
}

#[test]
fn no_budget_is_unknown_never_ok() {
    let t = Arc::new(Terrain::flat("flat", 6.0, 0.1, 0.8));
    let params = PredictParams {
        budget: Duration::ZERO,
        ..PredictParams::default()
    };
    let p = Predictor::new(t, storm(), params).unwrap();
    let r = p.predict(&at(3.0, 3.0, 0.0), Twist::new(0.3, 0.0));
    assert_eq!(r.verdict, Verdict::Unknown);
    assert!(r.failure.is_none());
}

#[test]
fn standing_still_is_ok_and_a_slow_creep_is_not_judged_stuck() {
    let p = predictor(incline(10.0));
    assert_eq!(
        p.predict(&at(3.0, 3.0, 0.0), Twist::ZERO).verdict,
        Verdict::Ok
    );
    assert_eq!(
        p.predict(&at(3.0, 3.0, 0.0), Twist::new(0.03, 0.0)).verdict,
        Verdict::Ok
    );
}

#[test]
fn verdict_names_are_the_wire_names() {
    for v in [
        Verdict::Ok,
        Verdict::Tipover,
        Verdict::Collision,
        Verdict::Stuck,
        Verdict::OffMap,
        Verdict::Unknown,
    ] {
        assert_eq!(serde_json::to_value(v).unwrap(), v.as_str());
    }
}

#[test]
fn with_the_adrc_correction_the_prediction_turns_as_the_corrected_robot_does() {
    let p = predictor(Terrain::flat("flat", 10.0, 0.1, 0.8));
    let start = at(5.0, 5.0, 0.0);
    let cmd = Twist::new(0.0, 0.4);
    let turned = |p: &Predictor| {
        let pred = p.predict(&start, cmd);
        assert_eq!(pred.verdict, Verdict::Ok);
        let yaws: Vec<f64> = pred.trajectory.iter().map(|q| q.yaw).collect();
        yaws.windows(2)
            .map(|w| wrap_angle(w[1] - w[0]))
            .sum::<f64>()
    };
    let plain = turned(&p);
    // The robot turns at about 0.66 of the commanded rate on this ground; a correction with
    // alpha3 = 0.66 asks 1/0.66 as much, and the prediction turns that much more.
    let corrected = turned(&p.with_correction(Some(Correction {
        alpha: [1.0, 1.0, 0.66],
        beta: [0.0; 3],
    })));
    let horizon = p.params().horizon_s;
    assert!(plain < 0.75 * 0.4 * horizon, "plain {plain}");
    assert!(
        (corrected / plain - 1.0 / 0.66).abs() < 0.08,
        "corrected {corrected} vs plain {plain}"
    );
}

/// Driving onto a ridge that runs between the tracks, higher than the clearance, is a
/// collision with the ground (high centering), not with an obstacle; a wall ahead is an
/// obstacle; other failures name no contact.
#[test]
fn a_collision_says_whether_the_hull_hits_the_ground_or_an_obstacle() {
    let ridge = shaped(6.0, 0.9, |x, y| {
        if (y - 3.0).abs() < 0.01 {
            0.08 * ((x - 2.7) / 0.3).clamp(0.0, 1.0)
        } else {
            0.0
        }
    });
    let r = predictor(ridge).predict(&at(2.0, 3.0, 0.0), Twist::new(0.3, 0.0));
    assert_eq!(r.verdict, Verdict::Collision, "{:?}", r.failure);
    assert_eq!(r.failure.unwrap().contact, Some(Contact::Ground));
    let mut t = Terrain::flat("wall", 6.0, 0.1, 0.8);
    t.obstacles.push(crate::terrain::BoxObstacle {
        center: [3.2, 3.0, 0.3],
        size: [0.2, 3.0, 0.6],
        yaw: 0.0,
    });
    let r = predictor(t).predict(&at(2.0, 3.0, 0.0), Twist::new(0.5, 0.0));
    assert_eq!(r.verdict, Verdict::Collision, "{:?}", r.failure);
    assert_eq!(r.failure.unwrap().contact, Some(Contact::Obstacle));
    let r = predictor(Terrain::flat("flat", 4.0, 0.1, 0.8))
        .predict(&at(3.5, 2.0, 0.0), Twist::new(0.5, 0.0));
    assert_eq!(r.verdict, Verdict::OffMap);
    assert_eq!(r.failure.unwrap().contact, None);
}

/// Stopped 3 cm from a wall with a 5 cm clearance (where assist mode would leave it): backing
/// or turning away is no collision, driving on into the wall is.
#[test]
fn a_robot_starting_within_the_clearance_may_move_away_but_not_closer() {
    let mut t = Terrain::flat("wall", 6.0, 0.1, 0.8);
    let nose = RobotDescription::storm().chassis.length_m / 2.0;
    t.obstacles.push(crate::terrain::BoxObstacle {
        center: [3.0 + nose + 0.03 + 0.1, 3.0, 0.3],
        size: [0.2, 2.0, 0.6],
        yaw: 0.0,
    });
    let careful = Predictor::new(
        Arc::new(t),
        storm(),
        PredictParams {
            clearance_m: 0.05,
            ..PredictParams::default()
        },
    )
    .unwrap();
    let start = at(3.0, 3.0, 0.0);
    let back = careful.predict(&start, Twist::new(-0.3, 0.0));
    assert_eq!(back.verdict, Verdict::Ok, "{:?}", back.failure);
    let on = careful.predict(&start, Twist::new(0.3, 0.0));
    assert_eq!(on.verdict, Verdict::Collision);
    assert!(on.failure.unwrap().t < 0.5, "{:?}", on.failure);
}

#[test]
fn passing_within_the_clearance_of_an_obstacle_is_a_collision() {
    // A post whose side is 3 cm from the hull's flank as the robot drives past.
    let mut t = Terrain::flat("post", 6.0, 0.1, 0.8);
    let flank = RobotDescription::storm().chassis.width_m / 2.0;
    t.obstacles.push(crate::terrain::BoxObstacle {
        center: [3.5, 3.0 + flank + 0.03 + 0.1, 0.3],
        size: [0.2, 0.2, 0.6],
        yaw: 0.0,
    });
    let cmd = Twist::new(0.5, 0.0);
    let contact_only = predictor(t.clone()).predict(&at(2.0, 3.0, 0.0), cmd);
    assert_eq!(
        contact_only.verdict,
        Verdict::Ok,
        "{:?}",
        contact_only.failure
    );
    let careful = Predictor::new(
        Arc::new(t),
        storm(),
        PredictParams {
            clearance_m: 0.05,
            ..PredictParams::default()
        },
    )
    .unwrap()
    .predict(&at(2.0, 3.0, 0.0), cmd);
    assert_eq!(careful.verdict, Verdict::Collision);
    let f = careful.failure.unwrap();
    assert_eq!(f.contact, Some(Contact::Near));
    // Reported where the front corner comes within 5 cm of the post's near face.
    let front = f.x + RobotDescription::storm().chassis.length_m / 2.0;
    assert!((3.35..3.5).contains(&front), "{f:?}");
}

/// On a live map the world ends where the local crop does, and beyond it is ground nobody
/// has seen: a path that leaves it, or a robot outside it, is unknown (unmapped), never
/// off the map (a map that follows the robot has no edge). On a terrain file it is.
#[test]
fn on_a_live_map_leaving_the_local_world_is_unmapped_not_off_the_map() {
    let t = Terrain::flat("crop", 3.0, 0.1, 0.8);
    let known = crate::mapping::local::KnownMask {
        origin: [0.0, 0.0],
        res: 0.1,
        nx: 31,
        ny: 31,
        known: vec![true; 31 * 31],
    };
    let live = predictor(t.clone()).with_known(Some(Arc::new(known)));
    // 1 m/s for 3 s from x 1.5: out of the crop at x 3.
    let r = live.predict(&at(1.5, 1.5, 0.0), Twist::new(1.0, 0.0));
    assert_eq!(r.verdict, Verdict::Unknown, "{r:?}");
    assert_eq!(r.reason, Some(UnknownReason::Unmapped));
    let f = r.failure.unwrap();
    assert!(
        f.t > 0.5 && f.x > 2.5,
        "where it leaves the seen ground: {f:?}"
    );
    // A robot the crop does not hold (the world not yet rebuilt around it).
    let r = live.predict(&at(40.0, 1.5, 0.0), Twist::new(0.3, 0.0));
    assert_eq!(
        (r.verdict, r.reason),
        (Verdict::Unknown, Some(UnknownReason::Unmapped))
    );
    // The same on the terrain file: off the map.
    let r = predictor(t).predict(&at(1.5, 1.5, 0.0), Twist::new(1.0, 0.0));
    assert_eq!(r.verdict, Verdict::OffMap);
}
