//! Scripted drives of the embedded simulated robot (`tracksight simulate`): a list of
//! `[duration_s, v, w]` segments run open loop as fast as the machine allows, recorded as
//! the terrain CSV with the *commanded* velocities (what calibration fits a model to), as
//! `../shared/peer-robot/pybullet_robot.py --script` writes them for its own robot.

use crate::classify::data::{Drive, Sample};
use crate::geom::{PlanarPose, Twist};
use crate::physics::PlaceError;
use crate::robot::RobotDescription;
use crate::sim::{SimParams, SimRobot};
use crate::terrain::Terrain;
use std::sync::Arc;

/// One segment: the command held and for how long.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub duration_s: f64,
    pub cmd: Twist,
}

/// Longest script accepted (s): an hour.
pub const MAX_SCRIPT_S: f64 = 3600.0;

/// Reads a script: a JSON list of `[duration_s, v, w]`.
pub fn parse_script(text: &str) -> Result<Vec<Segment>, String> {
    let raw: Vec<Vec<f64>> = serde_json::from_str(text).map_err(|e| {
        format!("not a drive script: {e} (expected a JSON list of [duration_s, v, w])")
    })?;
    let mut out = Vec::with_capacity(raw.len());
    let mut total = 0.0;
    for (k, s) in raw.iter().enumerate() {
        let [d, v, w] = s[..] else {
            return Err(format!(
                "segment {k}: {} numbers, expected three [duration_s, v, w]",
                s.len()
            ));
        };
        if !(d.is_finite() && d > 0.0 && v.is_finite() && w.is_finite()) {
            return Err(format!(
                "segment {k}: [{d}, {v}, {w}]: the duration must be > 0 and all three finite"
            ));
        }
        total += d;
        out.push(Segment {
            duration_s: d,
            cmd: Twist::new(v, w),
        });
    }
    if out.is_empty() {
        return Err("the script has no segments".into());
    }
    if total > MAX_SCRIPT_S {
        return Err(format!(
            "the script lasts {total:.0} s; at most {MAX_SCRIPT_S:.0} s"
        ));
    }
    Ok(out)
}

/// Drives `robot` from `start` through `script` and records what its sensors report, with
/// the command in force (after the robot's limits) as `v` and `omega`, each sample labelled
/// with the material under the robot's true position.
pub fn drive(
    terrain: Arc<Terrain>,
    robot: Arc<RobotDescription>,
    start: PlanarPose,
    script: &[Segment],
    params: SimParams,
) -> Result<Drive, PlaceError> {
    let labels_of = terrain.clone();
    let mut sim = SimRobot::new(terrain, robot.clone(), params, start)?;
    let dt = sim.dt_s();
    let mut samples = Vec::new();
    let mut labels = Vec::new();
    let mut t_end = 0.0;
    let mut t = 0.0;
    for seg in script {
        let cmd = robot.limits.clamp(seg.cmd).unwrap_or(Twist::ZERO);
        t_end += seg.duration_s;
        while t + dt / 2.0 < t_end {
            t += dt;
            let Some(m) = sim.step(cmd) else {
                continue;
            };
            let truth = sim.world().pose();
            labels.push(labels_of.material_at(truth.x, truth.y).to_string());
            samples.push(Sample {
                t: m.t,
                x: m.pose.x,
                y: m.pose.y,
                theta: m.pose.yaw,
                v: cmd.v,
                omega: cmd.w,
                tilt: Some([m.pose.roll, m.pose.pitch]),
            });
        }
    }
    Ok(Drive {
        source: labels_of.name.clone(),
        samples,
        labels: Some(labels),
    })
}
