use super::*;
use crate::geom::PlanarPose;
use crate::terrain::{BoxObstacle, Terrain};

fn storm() -> Arc<RobotDescription> {
    Arc::new(RobotDescription::storm())
}

fn flat(friction: f64) -> Arc<Terrain> {
    Arc::new(Terrain::flat("flat", 8.0, 0.1, friction))
}

/// An inclined plane rising along +x at `slope_rad`, 6 x 3 m.
fn incline(slope_rad: f64, friction: f64) -> Arc<Terrain> {
    let mut t = Terrain::flat("incline", 6.0, 0.1, friction);
    for j in 0..t.ny {
        for i in 0..t.nx {
            t.heights[j * t.nx + i] = i as f64 * t.resolution * slope_rad.tan();
        }
    }
    Arc::new(t)
}

/// STORM with default physics, resting on `terrain` at (x, y) heading `yaw`.
fn placed(terrain: Arc<Terrain>, x: f64, y: f64, yaw: f64) -> RobotWorld {
    RobotWorld::new(
        terrain,
        storm(),
        PhysicsParams::default(),
        PlanarPose { x, y, yaw },
    )
    .unwrap()
}

fn run(world: &mut RobotWorld, cmd: Twist, seconds: f64) {
    let n = (seconds / world.params().dt_s).round() as usize;
    for _ in 0..n {
        world.step(cmd);
    }
}

#[test]
fn placement_follows_the_ground() {
    // Rising along +x (nose up = negative pitch) and along +y (left up = positive roll).
    let mut t = Terrain::flat("tilted", 6.0, 0.1, 0.8);
    for j in 0..t.ny {
        for i in 0..t.nx {
            t.heights[j * t.nx + i] = 0.15 * i as f64 * 0.1 + 0.1 * j as f64 * 0.1;
        }
    }
    let t = Arc::new(t);
    let w = placed(t.clone(), 3.0, 2.0, 0.0);
    let p = w.pose();
    assert!(
        (p.x - 3.0).abs() < 0.02 && (p.y - 2.0).abs() < 0.02,
        "{p:?}"
    );
    assert!(
        (p.z - t.height_at(p.x, p.y)).abs() < 0.01,
        "z {} vs ground {}",
        p.z,
        t.height_at(p.x, p.y)
    );
    assert!((p.pitch + 0.15f64.atan()).abs() < 0.02, "pitch {}", p.pitch);
    assert!((p.roll - 0.1f64.atan()).abs() < 0.02, "roll {}", p.roll);
}

#[test]
fn refuses_to_place_off_the_map_or_in_an_obstacle() {
    let e = RobotWorld::new(
        flat(0.8),
        storm(),
        PhysicsParams::default(),
        PlanarPose {
            x: 9.0,
            y: 1.0,
            yaw: 0.0,
        },
    );
    assert!(matches!(e, Err(PlaceError::OffMap { .. })));
    let mut t = Terrain::flat("box", 4.0, 0.1, 0.8);
    t.obstacles.push(BoxObstacle {
        center: [2.0, 2.0, 0.25],
        size: [0.5, 0.5, 0.5],
        yaw: 0.3,
    });
    let e = RobotWorld::new(
        Arc::new(t),
        storm(),
        PhysicsParams::default(),
        PlanarPose {
            x: 2.2,
            y: 2.3,
            yaw: 0.0,
        },
    );
    assert!(matches!(e, Err(PlaceError::InObstacle { index: 0, .. })));
}

#[test]
fn drives_straight_along_its_heading() {
    for yaw in [0.0, std::f64::consts::FRAC_PI_2, -2.5] {
        let mut w = RobotWorld::new(
            flat(0.8),
            storm(),
            PhysicsParams::default(),
            PlanarPose {
                x: 4.0,
                y: 4.0,
                yaw,
            },
        )
        .unwrap();
        let p0 = w.pose();
        run(&mut w, Twist::new(0.5, 0.0), 3.0);
        let p = w.pose();
        let (dx, dy) = (p.x - p0.x, p.y - p0.y);
        let along = dx * yaw.cos() + dy * yaw.sin();
        let across = -dx * yaw.sin() + dy * yaw.cos();
        // 1.5 m less the motors' 50 ms lag; straight on flat ground.
        assert!((along - 1.475).abs() < 0.05, "yaw {yaw}: along {along}");
        assert!(across.abs() < 0.03, "yaw {yaw}: across {across}");
        assert!((w.ground_twist().v - 0.5).abs() < 0.02);
    }
}

#[test]
fn turning_in_place_slips_as_coulomb_friction_predicts() {
    let robot = storm();
    let expected = robot.expected_turn_ratio();
    assert!((0.5..=0.7).contains(&expected));
    for (mu, w_cmd) in [(0.8, 1.0), (0.5, -0.6)] {
        let mut w = RobotWorld::new(
            flat(mu),
            robot.clone(),
            PhysicsParams::default(),
            PlanarPose {
                x: 4.0,
                y: 4.0,
                yaw: 0.0,
            },
        )
        .unwrap();
        run(&mut w, Twist::new(0.0, w_cmd), 0.5);
        let y0 = w.pose().yaw;
        let p0 = w.pose();
        let mut turned = 0.0;
        let mut last = y0;
        let n = (2.0 / w.params().dt_s).round() as usize;
        for _ in 0..n {
            w.step(Twist::new(0.0, w_cmd));
            let y = w.pose().yaw;
            turned += crate::geom::wrap_angle(y - last);
            last = y;
        }
        let ratio = turned / 2.0 / w_cmd;
        // The expectation for the loads rapier put on the contacts (its rigid contacts
        // load the middle of a track more than its ends), and for equal loads.
        let loads = w.track_loads();
        let xs: Vec<f64> = loads.iter().filter(|l| l.1 > 0.0).map(|l| l.0).collect();
        let ns: Vec<f64> = loads.iter().filter(|l| l.1 > 0.0).map(|l| l.2).collect();
        let total: f64 = loads.iter().map(|l| l.2).sum();
        assert!(
            (total - 9.0 * 9.81).abs() < 3.0,
            "contacts carry the robot's weight: {total} N"
        );
        let loaded =
            crate::robot::coulomb_turn_ratio_loaded(&xs, &ns, robot.geometric_separation_m());
        eprintln!("mu {mu} w {w_cmd}: ratio {ratio:.3}; Coulomb: {loaded:.3} for these loads, {expected:.3} for equal loads");
        assert!(
            (ratio - loaded).abs() < 0.02,
            "mu {mu}: ratio {ratio} vs {loaded}"
        );
        assert!(
            (0.5..=0.7).contains(&ratio),
            "outside what tracked robots do: {ratio}"
        );
        let p = w.pose();
        assert!(
            ((p.x - p0.x).powi(2) + (p.y - p0.y).powi(2)).sqrt() < 0.05,
            "turning in place drifted"
        );
    }
}

/// Progress up the slope in `seconds` at 0.3 m/s, starting at rest on it.
fn climb(slope_deg: f64, friction: f64, seconds: f64) -> f64 {
    let t = incline(slope_deg.to_radians(), friction);
    let mut w = placed(t, 2.0, 3.0, 0.0);
    let x0 = w.pose().x;
    run(&mut w, Twist::new(0.3, 0.0), seconds);
    (w.pose().x - x0) / slope_deg.to_radians().cos()
}

#[test]
fn climbing_follows_traction() {
    // The Coulomb limit: tan(slope) <= mu. mu 0.6 -> 31 degrees.
    let easy = climb(20.0, 0.6, 3.0);
    let steep = climb(36.0, 0.6, 3.0);
    eprintln!("20 deg mu 0.6: {easy:.3} m; 36 deg: {steep:.3} m");
    assert!(easy > 0.6, "20 degrees at mu 0.6 should climb, went {easy}");
    assert!(
        steep < 0.2,
        "36 degrees at mu 0.6 must not climb, went {steep}"
    );
    // Same slope, different ground: 25 degrees needs mu > 0.47.
    let grippy = climb(25.0, 0.8, 3.0);
    let slick = climb(25.0, 0.35, 3.0);
    eprintln!("25 deg: mu 0.8 {grippy:.3} m, mu 0.35 {slick:.3} m");
    assert!(grippy > 0.6 && slick < 0.2, "{grippy} {slick}");
}

#[test]
fn region_friction_reaches_the_tracks() {
    // The whole incline is grippy by default but covered by a slick region.
    let mut t = (*incline(25f64.to_radians(), 0.8)).clone();
    t.regions.push(crate::terrain::Region::new(
        "tarp".into(),
        0.3,
        vec![[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0]],
    ));
    let mut w = placed(Arc::new(t), 2.0, 3.0, 0.0);
    let x0 = w.pose().x;
    run(&mut w, Twist::new(0.3, 0.0), 3.0);
    assert!(
        w.pose().x - x0 < 0.15,
        "should slip on the slick region, went {}",
        w.pose().x - x0
    );
}

#[test]
fn hitting_a_wall_is_a_hull_contact() {
    let mut t = Terrain::flat("wall", 6.0, 0.1, 0.8);
    t.obstacles.push(BoxObstacle {
        center: [4.0, 3.0, 0.25],
        size: [0.2, 2.0, 0.5],
        yaw: 0.0,
    });
    let mut w = placed(Arc::new(t), 2.5, 3.0, 0.0);
    assert_eq!(w.hull_contact(), None);
    run(&mut w, Twist::new(0.5, 0.0), 3.0);
    assert_eq!(w.hull_contact(), Some(Contact::Obstacle));
    assert!(w.pose().x < 3.8, "went through the wall: {}", w.pose().x);
}

/// A low ridge along the way, between the tracks and higher than STORM's 3.5 cm of
/// clearance: the tracks drive on either side while the hull rides onto it (high
/// centering), which is said as ground contact, not an obstacle.
#[test]
fn the_belly_on_a_ridge_is_ground_contact_not_an_obstacle() {
    let mut t = Terrain::flat("ridge-between-the-tracks", 6.0, 0.05, 0.9);
    for j in 0..t.ny {
        for i in 0..t.nx {
            let (x, y) = (i as f64 * t.resolution, j as f64 * t.resolution);
            // 8 cm high, 10 cm wide at its foot, rising over 0.3 m from x = 2.7.
            if (y - 3.0).abs() < 0.01 {
                t.heights[j * t.nx + i] = 0.08 * ((x - 2.7) / 0.3).clamp(0.0, 1.0);
            }
        }
    }
    let mut w = placed(Arc::new(t), 2.0, 3.0, 0.0);
    let mut seen = None;
    for _ in 0..(6.0 / w.params().dt_s) as usize {
        w.step(Twist::new(0.3, 0.0));
        if let Some(c) = w.hull_contact() {
            seen = Some((c, w.pose().x));
            break;
        }
    }
    let (c, x) = seen.unwrap_or_else(|| {
        let p = w.pose();
        panic!(
            "the hull never touched the ridge: ended at x {:.2}, z {:.2}, pitch {:.2}",
            p.x, p.z, p.pitch
        )
    });
    eprintln!("belly on the ridge with the robot at x {x:.2}");
    assert_eq!(c, Contact::Ground);
    // The hull reaches the ridge once its front (0.2 m ahead of the centre) is on the ramp.
    assert!((2.45..3.6).contains(&x), "x {x}");
}

#[test]
fn a_clone_evolves_exactly_like_the_original() {
    let mut a = placed(incline(0.1, 0.7), 2.0, 3.0, 0.4);
    run(&mut a, Twist::new(0.4, 0.3), 0.5);
    let mut b = a.clone();
    run(&mut a, Twist::new(0.4, -0.5), 1.0);
    run(&mut b, Twist::new(0.4, -0.5), 1.0);
    assert_eq!(a.pose(), b.pose());
}

#[test]
fn the_climb_limit_sits_at_the_friction_angle() {
    // mu 0.6: atan(0.6) = 31 degrees.
    let below = climb(28.0, 0.6, 3.0);
    let above = climb(34.0, 0.6, 3.0);
    eprintln!("mu 0.6: 28 deg {below:.3} m, 34 deg {above:.3} m");
    assert!(
        below > 0.5,
        "28 degrees at mu 0.6 should climb, went {below}"
    );
    assert!(
        above < 0.1,
        "34 degrees at mu 0.6 must not climb, went {above}"
    );
}

#[test]
fn parks_on_a_slope_without_creeping() {
    let t = incline(20f64.to_radians(), 0.6);
    let mut w = placed(t, 3.0, 3.0, 0.7);
    let p0 = w.pose();
    run(&mut w, Twist::ZERO, 3.0);
    assert!(w.ground_twist().v.abs() < 1e-3, "{:?}", w.ground_twist());
    let p = w.pose();
    let moved = ((p.x - p0.x).powi(2) + (p.y - p0.y).powi(2)).sqrt();
    assert!(moved < 0.005, "crept {moved} m");
}

#[test]
fn the_ridge_blocks_except_at_its_saddle() {
    let t = Arc::new(Terrain::builtin("ridge").unwrap().unwrap());
    let cross = |x: f64| {
        let mut w = RobotWorld::new(
            t.clone(),
            storm(),
            PhysicsParams::default(),
            PlanarPose {
                x,
                y: 1.6,
                yaw: std::f64::consts::FRAC_PI_2,
            },
        )
        .unwrap();
        run(&mut w, Twist::new(0.4, 0.0), 8.0);
        w.pose().y
    };
    let blocked = cross(1.5);
    let saddle = cross(4.3);
    eprintln!("ridge crossing: at x 1.5 reached y {blocked:.2}, at the saddle y {saddle:.2}");
    assert!(blocked < 2.75, "crossed the steep ridge: y {blocked}");
    assert!(saddle > 3.3, "could not cross the saddle: y {saddle}");
}

/// A terrain rapier refuses as a mesh (here one row of heights: no triangles) builds no
/// world: no flat plane stands in for ground that is not simulated, and the predictor says
/// `unknown` there, never `ok`.
#[test]
fn ground_that_cannot_be_meshed_is_an_error_not_a_flat_plane() {
    let mut t = Terrain::flat("one-row", 4.0, 0.1, 0.8);
    t.ny = 1;
    t.heights.truncate(t.nx);
    let t = Arc::new(t);
    let e = RobotWorld::new(
        t.clone(),
        storm(),
        PhysicsParams::default(),
        PlanarPose::default(),
    )
    .map(|_| ())
    .unwrap_err();
    assert!(matches!(e, PlaceError::Ground(_)), "{e}");
    assert!(e.to_string().contains("cannot be simulated"), "{e}");
    assert_eq!(
        crate::predict::Verdict::of_placement(&e),
        crate::predict::Verdict::Unknown
    );
}

/// Where STORM changed by `change` ends after `seconds` of `cmd` from (2, 4) heading +x.
fn after(change: impl Fn(&mut RobotDescription), cmd: Twist, seconds: f64) -> Pose {
    let mut r = RobotDescription::storm();
    change(&mut r);
    let mut w = RobotWorld::new(
        flat(0.8),
        Arc::new(r),
        PhysicsParams::default(),
        PlanarPose {
            x: 2.0,
            y: 4.0,
            yaw: 0.0,
        },
    )
    .unwrap();
    run(&mut w, cmd, seconds);
    w.pose()
}

#[test]
fn the_calibrated_fields_change_how_the_robot_answers_commands() {
    let cmd = Twist::new(0.4, 0.0);
    let base = after(|_| {}, cmd, 2.0);
    // Tracks that creep 10 % over their motor speed go 10 % further.
    let fast = after(|r| r.tracks.speed_gain = 1.1, cmd, 2.0);
    let ratio = (fast.x - 2.0) / (base.x - 2.0);
    assert!((ratio - 1.1).abs() < 0.02, "{ratio}");
    // A drive whose Eq. 5.3 uses a wider separation turns faster for the same command.
    let turn = Twist::new(0.0, 0.8);
    let yaw0 = after(|_| {}, turn, 1.5).yaw;
    let wide = after(|r| r.tracks.separation_m = Some(0.276), turn, 1.5).yaw;
    assert!((wide / yaw0 - 1.2).abs() < 0.05, "{wide} {yaw0}");
    // Tracks that grip harder across than along resist the turn.
    let lateral = after(
        |r| {
            r.grip.insert(
                "default".into(),
                crate::robot::Grip {
                    lateral_scale: 2.0,
                    ..Default::default()
                },
            );
        },
        turn,
        1.5,
    )
    .yaw;
    assert!(lateral < 0.8 * yaw0, "{lateral} {yaw0}");
}

/// The predictor's sphere contacts on the height grid ([`GroundContacts::Grid`]: one
/// collider per track, spheres on a common surface in one manifold) against parry's own at
/// the predictor's step and solver, both scored against the simulated robot's physics
/// (parry's contacts at 1/100 s): on flat ground (also on a 2 cm grid), a slope, a step and
/// the disaster site's rubble, hill and building, 3 s of driving end no further from it
/// than parry's contacts do on average, each of the regular grounds within 2 cm of parry's,
/// and no sphere ever has more than two ground contacts.
#[test]
fn grid_sphere_contacts_are_as_close_to_the_simulated_robot_as_parrys() {
    let site = Arc::new(Terrain::builtin("disaster-site").unwrap().unwrap());
    let mut step = Terrain::flat("step", 6.0, 0.05, 0.8);
    for j in 0..step.ny {
        for i in 0..step.nx {
            step.heights[j * step.nx + i] = if i as f64 * 0.05 >= 3.0 { 0.06 } else { 0.0 };
        }
    }
    let cases = [
        (flat(0.8), (2.0, 3.0, 0.0), Twist::new(0.6, 0.3)),
        // Finer than the spheres: dozens of triangles within reach of each.
        (
            Arc::new(Terrain::flat("fine", 4.0, 0.02, 0.8)),
            (1.5, 2.0, 0.0),
            Twist::new(0.5, 0.2),
        ),
        (incline(0.3, 0.8), (2.0, 1.5, 0.0), Twist::new(0.5, 0.0)),
        (Arc::new(step), (2.2, 3.0, 0.0), Twist::new(0.4, 0.0)),
        (site.clone(), (9.0, 11.0, 0.8), Twist::new(0.5, 0.0)),
        (site.clone(), (6.0, 20.0, -1.2), Twist::new(0.3, -0.8)),
        (site, (22.0, 14.0, 0.0), Twist::new(0.8, 0.4)),
    ];
    let (mut grid_off, mut parry_off) = (Vec::new(), Vec::new());
    for (terrain, (x, y, yaw), cmd) in cases {
        let end = |params: PhysicsParams| {
            let mut w = RobotWorld::new(terrain.clone(), storm(), params, PlanarPose { x, y, yaw })
                .unwrap();
            let mut most = 0;
            for _ in 0..(3.0 / params.dt_s).round() as usize {
                w.step(cmd);
                for pair in w.narrow_phase.contact_pairs() {
                    let ground = [pair.collider1, pair.collider2]
                        .iter()
                        .any(|&c| Part::of(w.colliders[c].user_data) == Some(Part::Ground));
                    if !ground {
                        continue;
                    }
                    // Contacts per sphere: a track's manifolds name each point's sphere; a
                    // sphere of its own has one manifold per contact.
                    let mut per_sphere = [0; 64];
                    let mut own = 0;
                    for m in pair.manifolds().iter().filter(|m| !m.points.is_empty()) {
                        if m.subshape1 != ball_ground::MULTI_SPHERE
                            && m.subshape2 != ball_ground::MULTI_SPHERE
                        {
                            own += 1;
                            continue;
                        }
                        for p in &m.points {
                            let fid = if m.subshape1 == ball_ground::MULTI_SPHERE {
                                p.fid1
                            } else {
                                p.fid2
                            };
                            if let Some((k, _)) = ball_ground::unpack_sphere(fid) {
                                if k < per_sphere.len() {
                                    per_sphere[k] += 1;
                                }
                            }
                        }
                    }
                    most = most.max(own).max(per_sphere.into_iter().max().unwrap_or(0));
                }
            }
            (w.pose(), most)
        };
        let predictor = |ground_contacts| PhysicsParams {
            dt_s: 1.0 / 30.0,
            solver_iterations: 2,
            hull_ground: HullGround::Checked,
            ground_contacts,
            ..PhysicsParams::default()
        };
        let (real, _) = end(PhysicsParams::default());
        let (grid, most) = end(predictor(GroundContacts::Grid));
        let (parry, _) = end(predictor(GroundContacts::Parry));
        let off = |p: Pose| (p.x - real.x).hypot(p.y - real.y);
        eprintln!(
            "{} from ({x}, {y}): grid {:.3} m off the simulated robot, parry {:.3} m (yaw {:.3} / {:.3} / {:.3})",
            terrain.name,
            off(grid),
            off(parry),
            grid.yaw,
            parry.yaw,
            real.yaw
        );
        assert!(
            most <= 2,
            "{}: {most} ground contacts on one sphere",
            terrain.name
        );
        grid_off.push(off(grid));
        parry_off.push(off(parry));
    }
    // Over all the drives, not each: a turn on the rubble is chaotic (the same drive with
    // the solver's constraints grouped otherwise ends anywhere from 2 to 29 cm off), and a
    // single drive's end says little.
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(
        mean(&grid_off) <= mean(&parry_off),
        "the grid's contacts end further off on average: {grid_off:.3?} against {parry_off:.3?}"
    );
    // Where the ground is regular (flat, fine, the slope, the step) each drive is close.
    for (k, (g, p)) in grid_off.iter().zip(&parry_off).enumerate().take(4) {
        assert!(*g <= p + 0.02, "drive {k}: {g:.3} against {p:.3}");
    }
}
