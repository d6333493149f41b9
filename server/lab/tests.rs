//! The experiments' own checks: that the simulated world they run in behaves as the
//! engines claim (predictions against what the simulated robot then does; the terrain
//! classifier on drives it has not seen).

use crate::classify::model::UNFAMILIAR;
use crate::classify::{data::Sample, Classified, TerrainModel, WindowState};
use crate::predict::PredictParams;
use crate::robot::RobotDescription;
use crate::terrain::Terrain;
use std::sync::Arc;

fn share(out: &[Classified], label: &str) -> f64 {
    let ready: Vec<_> = out
        .iter()
        .filter(|c| c.window == WindowState::Ready)
        .collect();
    ready
        .iter()
        .filter(|c| c.label.as_deref() == Some(label))
        .count() as f64
        / ready.len().max(1) as f64
}

/// A weight pattern far from every terrain (here the heading turning by itself at
/// 0.1 rad/s, as a failing track or a robot being pushed would look) is reported as
/// unfamiliar; the same drive unharmed is named, and never called unfamiliar.
#[test]
fn a_pattern_far_from_every_terrain_is_unfamiliar_not_forced_into_a_class() {
    let model = Arc::new(TerrainModel::builtin().unwrap());
    let drive = super::collect::drive_builtin("pad-vinyl", 61, 120.0)
        .unwrap()
        .samples;
    let known = model.run(&drive);
    assert!(share(&known, "vinyl") > 0.85, "{}", share(&known, "vinyl"));
    assert!(share(&known, UNFAMILIAR) < 0.02);
    let faulty: Vec<Sample> = drive
        .iter()
        .map(|s| Sample {
            theta: crate::geom::wrap_angle(s.theta + 0.1 * s.t),
            ..*s
        })
        .collect();
    let out = model.run(&faulty);
    assert!(share(&out, UNFAMILIAR) > 0.8, "{}", share(&out, UNFAMILIAR));
    // Scores still sum to one and name the classes in the model's order.
    let last = out.last().unwrap();
    assert_eq!(last.scores.len(), model.classes.len());
    assert!((last.scores.iter().sum::<f64>() - 1.0).abs() < 1e-9);
}

/// The shipped model names artificial turf and grass-gravel together (the robot's motion
/// does not tell them apart), the pair scored by its better member; and on ground steeper than it
/// was trained on (the same vinyl drive with the robot's attitude on a 10 degree slope)
/// it says unfamiliar rather than naming a terrain.
#[test]
fn alike_terrains_are_named_together_and_ground_steeper_than_training_is_unfamiliar() {
    let model = Arc::new(TerrainModel::builtin().unwrap());
    let pair = vec!["artificial-turf".to_string(), "grass-gravel".to_string()];
    assert_eq!(model.alike, vec![pair.clone()]);
    let turf = super::collect::drive_builtin("pad-turf", 62, 60.0)
        .unwrap()
        .samples;
    let out = model.run(&turf);
    let named: Vec<&Classified> = out
        .iter()
        .filter(|c| c.window == WindowState::Ready && c.label.is_some())
        .collect();
    assert!(!named.is_empty());
    for c in &named {
        let label = c.label.as_deref().unwrap();
        if pair.iter().any(|p| p == label) {
            assert_eq!(c.alike, pair, "{c:?}");
            // The pair counts its better member, against asphalt and vinyl.
            let soft = c.scores[0].max(c.scores[2]);
            let share = soft / (soft + c.scores[1] + c.scores[3]);
            assert!((c.score.unwrap() - share).abs() < 1e-12, "{c:?}");
        } else if label != UNFAMILIAR {
            assert_eq!(c.alike, vec![label.to_string()]);
        }
    }
    let vinyl = super::collect::drive_builtin("pad-vinyl", 61, 60.0)
        .unwrap()
        .samples;
    let limit = model.familiarity.ground.unwrap();
    assert!(limit[0] < 10f64.to_radians(), "{limit:?}");
    // Roll and pitch of a 10 degree plane rising toward +x, at every heading.
    let a = 10f64.to_radians();
    let steep: Vec<Sample> = vinyl
        .iter()
        .map(|s| Sample {
            tilt: Some(crate::classify::window::attitude_on(
                [-a.sin(), 0.0, a.cos()],
                s.theta,
            )),
            ..*s
        })
        .collect();
    let out = model.run(&steep);
    assert!(
        share(&out, UNFAMILIAR) > 0.95,
        "{}",
        share(&out, UNFAMILIAR)
    );
    let g = out.last().unwrap().ground.unwrap();
    assert!((g[0] - a).abs() < 0.01, "{g:?}");
}

#[test]
fn predictions_match_what_the_simulated_robot_then_does() {
    let terrain = Arc::new(Terrain::builtin("disaster-site").unwrap().unwrap());
    let r = super::eval::evaluate(
        terrain,
        Arc::new(RobotDescription::storm()),
        PredictParams::default(),
    );
    for o in &r.outcomes {
        eprintln!(
            "{:<22} predicted {:?} at {:?}, real {:?} at {:?}",
            o.name, o.predicted, o.predicted_t, o.real, o.real_t
        );
    }
    eprintln!(
        "end-point error over {} predictions: mean {:.4} m, p95 {:.4} m ({:.4?}); recall {:.2}, false alarms {:.2}",
        r.end_errors_m.len(),
        r.mean_end_error_m,
        r.p95_end_error_m,
        r.end_errors_m,
        r.recall,
        r.false_alarm_rate
    );
    let (risky, safe) = super::eval::disaster_site_drives();
    // The scripted drives are what they claim to be, in reality.
    let real_failures = r.outcomes.iter().filter(|o| o.real.is_failure()).count();
    assert!(
        real_failures >= risky.len() - 1,
        "risky drives that did not fail in reality: {:?}",
        r.outcomes
    );
    assert!(r.outcomes.len() - real_failures >= safe.len() - 1);
    assert!(
        r.end_errors_m.len() >= 7,
        "most scripted segments predicted ok"
    );
    assert!(
        r.mean_end_error_m < 0.15,
        "mean end-point error {}",
        r.mean_end_error_m
    );
    assert!(
        r.p95_end_error_m < 0.35,
        "p95 end-point error {}",
        r.p95_end_error_m
    );
    assert!(r.recall >= 0.85, "recall {}", r.recall);
    assert!(
        r.false_alarm_rate <= 0.15,
        "false alarms {}",
        r.false_alarm_rate
    );
}

/// Drives without roll and pitch (an older CSV, a robot without an IMU) train a model on
/// the motion alone, which then names drives that carry attitude all the same.
#[test]
fn drives_without_attitude_train_a_model_of_the_motion_alone() {
    let drives: Vec<_> = ["pad-asphalt", "pad-vinyl"]
        .into_iter()
        .map(|pad| {
            let mut d = super::collect::drive_builtin(pad, 63, 60.0).unwrap();
            d.samples.iter_mut().for_each(|s| s.tilt = None);
            d
        })
        .collect();
    let mut notes = Vec::new();
    let model =
        TerrainModel::train(&drives, &Default::default(), |m| notes.push(m.to_string())).unwrap();
    assert!(!model.window.tilt);
    assert_eq!(model.familiarity.ground, None);
    assert!(
        notes
            .iter()
            .any(|n| n.contains("no drive carries roll and pitch")),
        "{notes:?}"
    );
    let model = Arc::new(model);
    let vinyl = super::collect::drive_builtin("pad-vinyl", 64, 40.0)
        .unwrap()
        .samples;
    assert!(share(&model.run(&vinyl), "vinyl") > 0.9);
}

fn labels(l: &[&str]) -> Vec<String> {
    l.iter().map(|s| s.to_string()).collect()
}

#[test]
fn a_model_whose_alike_groups_name_unknown_or_repeated_terrains_is_refused() {
    let good = TerrainModel::builtin().unwrap();
    let mut bad = good.clone();
    bad.alike = vec![labels(&["asphalt", "lava"])];
    let e = TerrainModel::from_json(&bad.to_json())
        .unwrap_err()
        .to_string();
    assert!(e.contains("\"lava\", not one of the classes"), "{e}");
    bad.alike = vec![
        labels(&["asphalt", "vinyl"]),
        labels(&["vinyl", "grass-gravel"]),
    ];
    let e = TerrainModel::from_json(&bad.to_json())
        .unwrap_err()
        .to_string();
    assert!(e.contains("in two groups"), "{e}");
    bad.alike = good.alike.clone();
    bad.familiarity.ground = Some([0.1, -1.0]);
    let e = TerrainModel::from_json(&bad.to_json())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("familiarity.ground must be two numbers > 0"),
        "{e}"
    );
    // A model from before attitude and alike groups reads as one without them.
    let mut old: serde_json::Value = serde_json::from_str(&good.to_json()).unwrap();
    let o = old.as_object_mut().unwrap();
    o.remove("alike");
    o["familiarity"].as_object_mut().unwrap().remove("ground");
    o["window"].as_object_mut().unwrap().remove("tilt");
    let e = TerrainModel::from_json(&old.to_string())
        .unwrap_err()
        .to_string();
    // ... which this one's PCA, trained with the unevenness feature, does not fit.
    assert!(e.contains("pca has 7 features, the window gives 6"), "{e}");
}

mod traversability {
    use crate::geom::PlanarPose;
    use crate::lab::traversability::{collect, CollectParams, Labelled, Site};
    use crate::robot::RobotDescription;
    use crate::terrain::{BoxObstacle, Terrain};
    use rand::SeedableRng;
    use std::sync::Arc;

    /// A 6 x 6 m flat terrain at `friction`, rising at `ramp_deg` from 0.35 m ahead of the
    /// centre along +x.
    fn ground(friction: f64, ramp_deg: f64) -> Terrain {
        let mut t = Terrain::flat("test-ground", 6.0, 0.05, friction);
        let start = 3.0 + 0.35;
        let slope = ramp_deg.to_radians().tan();
        for j in 0..t.ny {
            for i in 0..t.nx {
                let x = i as f64 * t.resolution;
                t.heights[j * t.nx + i] = (x - start).max(0.0) * slope;
            }
        }
        t
    }

    fn label(t: Terrain) -> Labelled {
        let site = Site::new(Arc::new(t), Arc::new(RobotDescription::storm())).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let at = PlanarPose {
            x: 3.0,
            y: 3.0,
            yaw: 0.0,
        };
        site.label(at, &CollectParams::default(), &mut rng)
            .expect("the robot rests on level ground")
    }

    #[test]
    fn collect_labels_what_physics_says() {
        let flat = label(ground(0.6, 0.0));
        assert!(flat.traversable, "flat ground: {flat:?}");
        assert!(flat.time_s > 1.0 && flat.time_s < 10.0, "{flat:?}");
        let gentle = label(ground(0.6, 10.0));
        assert!(
            gentle.traversable,
            "a 10 degree ramp at friction 0.6: {gentle:?}"
        );
        let steep = label(ground(0.6, 40.0));
        assert!(
            !steep.traversable,
            "a 40 degree ramp at friction 0.6: {steep:?}"
        );
        let mut walled = ground(0.6, 0.0);
        walled.obstacles.push(BoxObstacle {
            center: [3.65, 3.0, 0.3],
            size: [0.15, 2.0, 0.6],
            yaw: 0.3,
        });
        let wall = label(walled);
        assert!(!wall.traversable, "a wall ahead: {wall:?}");
        assert!(
            matches!(wall.failure.as_deref(), Some("collision" | "stuck")),
            "{wall:?}"
        );
        // The wall stands nearer than the camera's minimum range (0.5 m): the middle of the
        // image returns nothing there, as a Kinect's would, where open ground returned.
        let mid = |l: &Labelled| l.depth_mm[24 * 64 + 32];
        assert!(
            mid(&wall) == 0 && mid(&flat) > 0,
            "{} vs {}",
            mid(&wall),
            mid(&flat)
        );
        assert!((flat.roll.abs() + flat.pitch.abs()) < 0.02);
    }

    #[test]
    fn a_collection_is_balanced_repeatable_and_reads_back() {
        let mut walls = ground(0.7, 0.0);
        for k in 0..6 {
            walls.obstacles.push(BoxObstacle {
                center: [1.2 + 0.7 * k as f64, 1.0 + 0.8 * k as f64, 0.25],
                size: [2.5, 0.15, 0.5],
                yaw: 0.4 * k as f64,
            });
        }
        let terrains = vec![Arc::new(walls), Arc::new(ground(0.6, 25.0))];
        let params = CollectParams {
            samples: 8,
            seed: 4,
            ..Default::default()
        };
        let robot = Arc::new(RobotDescription::storm());
        let mut rounds = 0;
        let a = collect(&terrains, robot.clone(), params, |_| rounds += 1).unwrap();
        assert!(rounds >= 1);
        assert_eq!(a.dataset.balance(), (4, 4));
        assert_eq!(a.dataset.samples.len(), 8);
        assert!(a
            .labelled
            .iter()
            .all(|l| l.traversable == l.failure.is_none()));
        let b = collect(&terrains, robot, params, |_| {}).unwrap();
        assert_eq!(a.dataset, b.dataset, "same seed, same samples");
        let back = crate::traverse::Dataset::decode(&a.dataset.encode()).unwrap();
        assert_eq!(back, a.dataset);
        let csv = crate::lab::traversability::to_csv(&a.labelled);
        assert_eq!(csv.lines().count(), 9);
    }
}

#[test]
fn the_envelope_holds_where_robots_of_the_same_spread_really_go() {
    // The futures sample what is uncertain about the robot, not the model's own error (the
    // predictor steps at 1/20 s, "reality" at 1/100 s): the envelope is widened by that
    // error as the evaluation measures it on the nominal robot, the 95th percentile at 3 s.
    let terrain = Arc::new(Terrain::builtin("disaster-site").unwrap().unwrap());
    let robot = Arc::new(RobotDescription::storm());
    let model = super::eval::evaluate(terrain.clone(), robot.clone(), PredictParams::default());
    let cover = |margin| {
        super::eval::envelope_coverage(
            terrain.clone(),
            robot.clone(),
            PredictParams::default(),
            crate::predict::ensemble::EnsembleParams::default(),
            3,
            margin,
        )
    };
    let bare = cover(0.0);
    let c = cover(model.p95_end_error_m);
    eprintln!(
        "envelope at 3 s held the robot in {} of {} runs ({:.2}) widened by the model's p95 error {:.3} m, {:.2} bare; median width {:.3} m; misses {:?}",
        c.inside, c.runs, c.share, model.p95_end_error_m, bare.share, c.median_width_m, c.misses
    );
    assert!(c.runs >= 25, "{c:?}");
    assert!(c.share >= 0.9, "{c:?}");
    assert!(c.share >= bare.share);
}
