//! Labelled drives for training and judging the terrain classifier: the simulated robot
//! driven over one material like an operator would (commands held for one to three
//! seconds, speeds and turn rates of every kind, turning back toward the middle of the pad
//! near its edge), recorded with realistic positioning error (white noise and a slowly
//! wandering drift, as UWB positioning has).
//!
//! Rows are the terrain CSV of DESIGN.md: `t,x,y,theta,v,omega,label`, one per pose sample
//! (the robot's positioning rate), `v` and `omega` from the track encoders.

use crate::control::{GoToGoal, GoToGoalParams};
use crate::geom::{PlanarPose, Twist};
use crate::robot::RobotDescription;
use crate::sim::{SimParams, SimRobot};
use crate::terrain::Terrain;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::sync::Arc;

/// The material pads that `terrain collect` drives over, with the label their CSVs get.
pub const PADS: [(&str, &str); 4] = [
    ("pad-asphalt", "asphalt"),
    ("pad-vinyl", "vinyl"),
    ("pad-turf", "artificial-turf"),
    ("pad-grass-gravel", "grass-gravel"),
];

/// One sample of a drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub v: f64,
    pub omega: f64,
}

/// Tunables of a collected drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollectParams {
    /// Length of the drive (s). Default 120.
    pub duration_s: f64,
    /// Seed of the commands and the sensor noise.
    pub seed: u64,
    /// Positioning drift (m, rad) on top of the robot's white noise. Defaults 0.007 m and
    /// 0.01 rad, with a 20 s correlation time.
    pub drift_m: f64,
    pub drift_rad: f64,
    /// Keep this far from the terrain's edge (m). Default 1.
    pub margin_m: f64,
}

impl Default for CollectParams {
    fn default() -> Self {
        Self {
            duration_s: 120.0,
            seed: 1,
            drift_m: 0.007,
            drift_rad: 0.01,
            margin_m: 1.0,
        }
    }
}

/// Drives the simulated robot over `terrain` from `start` and records what its sensors
/// report.
pub fn drive(
    terrain: Arc<Terrain>,
    robot: Arc<RobotDescription>,
    start: PlanarPose,
    params: &CollectParams,
) -> Result<Vec<Sample>, crate::physics::PlaceError> {
    let b = terrain.bounds();
    let centre = terrain.center();
    let sim_params = SimParams {
        seed: params.seed,
        drift_m: params.drift_m,
        drift_rad: params.drift_rad,
        ..SimParams::default()
    };
    let mut sim = SimRobot::new(terrain, robot.clone(), sim_params, start)?;
    let mut rng = StdRng::seed_from_u64(params.seed ^ 0x5EED_C011_EC70);
    let lim = robot.limits;
    let mut homing = GoToGoal::new(GoToGoalParams {
        v_max_mps: 0.3,
        ..GoToGoalParams::default()
    });
    let mut cmd = Twist::ZERO;
    let mut hold_until = 0.0;
    let mut returning = false;
    let dt = sim.dt_s();
    let steps = (params.duration_s / dt).ceil() as usize;
    let mut out = Vec::with_capacity((params.duration_s * robot.sensors.pose_rate_hz) as usize + 1);
    for k in 1..=steps {
        let t = k as f64 * dt;
        let Some(m) = sim.step(cmd) else {
            continue;
        };
        out.push(Sample {
            t: m.t,
            x: m.pose.x,
            y: m.pose.y,
            theta: m.pose.yaw,
            v: m.twist.v,
            omega: m.twist.w,
        });
        let near_edge = m.pose.x < b[0] + params.margin_m
            || m.pose.x > b[2] - params.margin_m
            || m.pose.y < b[1] + params.margin_m
            || m.pose.y > b[3] - params.margin_m;
        if near_edge && !returning {
            returning = true;
            homing.reset();
        }
        let here = PlanarPose {
            x: m.pose.x,
            y: m.pose.y,
            yaw: m.pose.yaw,
        };
        if returning {
            let d = (centre[0] - here.x).hypot(centre[1] - here.y);
            if d < 1.0 {
                returning = false;
                hold_until = t;
            } else {
                cmd = homing.update(here, centre, None, 1.0 / robot.sensors.pose_rate_hz);
                continue;
            }
        }
        if t >= hold_until {
            // An operator-like command: sometimes straight, sometimes an arc, sometimes a
            // turn on the spot, now and then a stop.
            cmd = match rng.random_range(0..10) {
                0 => Twist::ZERO,
                1 | 2 => Twist::new(0.0, rng.random_range(-0.8..0.8)),
                3..=5 => Twist::new(rng.random_range(0.1..0.5), 0.0),
                _ => Twist::new(rng.random_range(0.1..0.5), rng.random_range(-0.6..0.6)),
            };
            cmd = lim.clamp(cmd).unwrap_or(Twist::ZERO);
            hold_until = t + rng.random_range(1.0..3.0);
        }
    }
    Ok(out)
}

/// The drive as terrain CSV with a label on every row.
pub fn to_csv(samples: &[Sample], label: &str) -> String {
    use std::fmt::Write;
    let mut s = String::with_capacity(samples.len() * 64 + 32);
    s.push_str("t,x,y,theta,v,omega,label\n");
    for r in samples {
        let _ = writeln!(
            s,
            "{:.3},{:.5},{:.5},{:.5},{:.5},{:.5},{label}",
            r.t, r.x, r.y, r.theta, r.v, r.omega
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_collected_drive_stays_on_the_pad_moves_in_every_way_and_writes_the_csv_contract() {
        let t = Arc::new(Terrain::builtin("pad-vinyl").unwrap().unwrap());
        let robot = Arc::new(RobotDescription::storm());
        let start = PlanarPose {
            x: 3.5,
            y: 3.5,
            yaw: 0.0,
        };
        let p = CollectParams {
            duration_s: 40.0,
            ..Default::default()
        };
        let rows = drive(t.clone(), robot.clone(), start, &p).unwrap();
        // 50 Hz positioning.
        assert!(
            (rows.len() as f64 - 40.0 * 50.0).abs() < 5.0,
            "{}",
            rows.len()
        );
        let b = t.bounds();
        assert!(rows
            .iter()
            .all(|r| r.x > b[0] + 0.3 && r.x < b[2] - 0.3 && r.y > b[1] + 0.3 && r.y < b[3] - 0.3));
        assert!(rows.iter().any(|r| r.v > 0.2), "drives forward");
        assert!(
            rows.iter().any(|r| r.omega > 0.3) && rows.iter().any(|r| r.omega < -0.3),
            "turns both ways"
        );
        // Deterministic for a seed; another seed is another drive.
        assert_eq!(drive(t.clone(), robot.clone(), start, &p).unwrap(), rows);
        let other = drive(t, robot, start, &CollectParams { seed: 2, ..p }).unwrap();
        assert_ne!(other, rows);
        let csv = to_csv(&rows[..3], "vinyl");
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some("t,x,y,theta,v,omega,label"));
        let first: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(first.len(), 7);
        assert_eq!(first[6], "vinyl");
        assert!(first[..6].iter().all(|f| f.parse::<f64>().is_ok()));
    }
}
