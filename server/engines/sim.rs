//! The embedded simulated robot: a [`RobotWorld`] as "reality", read through sensors like a
//! real robot's: a 6-DoF pose from an absolute positioning system (Gaussian noise, fixed
//! rate) and the track encoders (noisy track speeds -> v, w through the inverse of Eq. 5.3).
//!
//! Synchronous and deterministic for a seed; `bridge::sim` runs it in real time on a thread.

use crate::geom::{wrap_angle, PlanarPose, Pose, Twist};
use crate::physics::{PhysicsParams, PlaceError, RobotWorld};
use crate::robot::RobotDescription;
use crate::terrain::Terrain;
use rand::{rngs::StdRng, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::sync::Arc;

/// One measurement the robot reports.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RobotSample {
    /// Robot clock (s).
    pub t: f64,
    /// Measured pose (absolute positioning system).
    pub pose: Pose,
    /// Measured motion from the track encoders.
    pub twist: Twist,
    /// Measured track surface speeds [left, right] (m/s).
    pub track_mps: [f64; 2],
    /// `seq` of the command the robot was applying (set by the bridge; 0 if unknown).
    pub cmd_seq: u64,
}

impl RobotSample {
    /// A robot standing still at (x, y), heading 0, at robot time `t`.
    pub fn at_rest(t: f64, x: f64, y: f64) -> RobotSample {
        RobotSample {
            t,
            pose: Pose {
                x,
                y,
                ..Pose::default()
            },
            twist: Twist::ZERO,
            track_mps: [0.0; 2],
            cmd_seq: 0,
        }
    }
}

/// Tunables of the simulated robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimParams {
    pub physics: PhysicsParams,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Slowly wandering positioning error on top of the white noise, as UWB positioning
    /// has: a Gauss-Markov drift of this standard deviation in x and y (m) and in heading
    /// (rad), with `drift_time_s` correlation time. Default 0 (white noise only).
    pub drift_m: f64,
    pub drift_rad: f64,
    /// Default 20 s.
    pub drift_time_s: f64,
}

impl Default for SimParams {
    fn default() -> Self {
        Self {
            physics: PhysicsParams::default(),
            seed: 7,
            drift_m: 0.0,
            drift_rad: 0.0,
            drift_time_s: 20.0,
        }
    }
}

pub struct SimRobot {
    world: RobotWorld,
    rng: StdRng,
    pos_noise: Normal<f64>,
    ang_noise: Normal<f64>,
    enc_noise: Normal<f64>,
    sample_period_s: f64,
    next_sample_s: f64,
    /// Current drift [x, y, yaw] and its parameters.
    drift: [f64; 3],
    drift_sd: [f64; 3],
    drift_time_s: f64,
    last_measure_s: Option<f64>,
}

impl SimRobot {
    pub fn new(
        terrain: Arc<Terrain>,
        robot: Arc<RobotDescription>,
        params: SimParams,
        start: PlanarPose,
    ) -> Result<SimRobot, PlaceError> {
        let s = robot.sensors;
        let world = RobotWorld::new(terrain, robot, params.physics, start)?;
        // `Normal::new` only fails on a negative or NaN deviation, which the robot
        // description's checks already refuse.
        let normal = |sd: f64| {
            Normal::new(0.0, sd).unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero sd"))
        };
        Ok(SimRobot {
            world,
            rng: StdRng::seed_from_u64(params.seed),
            pos_noise: normal(s.pose_noise_m),
            ang_noise: normal(s.pose_noise_rad),
            enc_noise: normal(s.encoder_noise_mps),
            sample_period_s: 1.0 / s.pose_rate_hz,
            next_sample_s: 0.0,
            drift: [0.0; 3],
            drift_sd: [params.drift_m, params.drift_m, params.drift_rad],
            drift_time_s: params.drift_time_s.max(1e-3),
            last_measure_s: None,
        })
    }

    pub fn world(&self) -> &RobotWorld {
        &self.world
    }

    /// This robot on ground that grips `factor` times what the terrain says (a reality
    /// that differs from the predictor's nominal model).
    pub fn scale_friction(&mut self, factor: f64) {
        self.world.scale_friction(factor);
    }

    /// Puts the robot back at rest at `at`, the clock running on (a mission's reset).
    pub fn put_back(&mut self, at: PlanarPose) -> Result<(), PlaceError> {
        self.world.put_back(at)
    }

    pub fn dt_s(&self) -> f64 {
        self.world.params().dt_s
    }

    /// Advances one physics step under `cmd`; returns a measurement when one is due.
    pub fn step(&mut self, cmd: Twist) -> Option<RobotSample> {
        self.world.step(cmd);
        let t = self.world.time_s();
        if t + 1e-9 < self.next_sample_s {
            return None;
        }
        self.next_sample_s += self.sample_period_s;
        if self.next_sample_s < t {
            self.next_sample_s = t + self.sample_period_s;
        }
        Some(self.measure())
    }

    /// A measurement now: true state plus sensor noise.
    pub fn measure(&mut self) -> RobotSample {
        let p = self.world.pose();
        let now = self.world.time_s();
        if self.drift_sd.iter().any(|&s| s > 0.0) {
            // Gauss-Markov: exact discretisation over the time since the last measurement.
            let dt = self.last_measure_s.map_or(0.0, |t| (now - t).max(0.0));
            let keep = (-dt / self.drift_time_s).exp();
            for (d, sd) in self.drift.iter_mut().zip(self.drift_sd) {
                let n: f64 = rand_distr::StandardNormal.sample(&mut self.rng);
                *d = *d * keep + sd * (1.0 - keep * keep).sqrt() * n;
            }
        }
        self.last_measure_s = Some(now);
        let rng = &mut self.rng;
        let pose = Pose {
            x: p.x + self.drift[0] + self.pos_noise.sample(rng),
            y: p.y + self.drift[1] + self.pos_noise.sample(rng),
            z: p.z + self.pos_noise.sample(rng),
            roll: p.roll + self.ang_noise.sample(rng),
            pitch: p.pitch + self.ang_noise.sample(rng),
            yaw: wrap_angle(p.yaw + self.drift[2] + self.ang_noise.sample(rng)),
        };
        let tr = self.world.track_speeds_mps();
        let track_mps = [
            tr[0] + self.enc_noise.sample(rng),
            tr[1] + self.enc_noise.sample(rng),
        ];
        let twist = self.world.robot().twist_from_track_speeds(track_mps);
        RobotSample {
            t: self.world.time_s(),
            pose,
            twist,
            track_mps,
            cmd_seq: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reports_noisy_pose_at_the_sensor_rate() {
        let robot = Arc::new(RobotDescription::storm());
        let terrain = Arc::new(Terrain::flat("flat", 4.0, 0.1, 0.8));
        let mut sim = SimRobot::new(
            terrain,
            robot.clone(),
            SimParams::default(),
            PlanarPose {
                x: 2.0,
                y: 2.0,
                yaw: 0.0,
            },
        )
        .unwrap();
        let steps = (2.0 / sim.dt_s()).round() as usize;
        let mut samples = Vec::new();
        for _ in 0..steps {
            if let Some(s) = sim.step(Twist::ZERO) {
                samples.push(s);
            }
        }
        let rate = samples.len() as f64 / 2.0;
        assert!(
            (rate - robot.sensors.pose_rate_hz).abs() <= 1.0,
            "{rate} Hz"
        );
        // Noise of about 1 cm: standing still, the spread of x is near the configured sd.
        let mean = samples.iter().map(|s| s.pose.x).sum::<f64>() / samples.len() as f64;
        let sd = (samples
            .iter()
            .map(|s| (s.pose.x - mean).powi(2))
            .sum::<f64>()
            / samples.len() as f64)
            .sqrt();
        assert!((0.005..0.02).contains(&sd), "sd {sd}");
        assert!((mean - 2.0).abs() < 0.01, "mean {mean}");
    }
}
