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
        "end-point error over {} predictions: mean {:.3} m, p95 {:.3} m; recall {:.2}, false alarms {:.2}",
        r.end_errors_m.len(),
        r.mean_end_error_m,
        r.p95_end_error_m,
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
