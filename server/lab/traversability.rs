//! The network's training data from physics (seed 4.6.2): put the simulated robot at a
//! random pose, keep the pose if the robot rests there, record the depth image in front of
//! it and its roll and pitch, then let the go-to-goal controller drive it to a goal 1 m
//! straight ahead: traversable if it gets within 0.1 m in 75 s of simulated time.
//!
//! Hopeless runs end early: no progress toward the goal over a second (the planner's stuck
//! rule) is a failure as the seed's 75 s timeout would have called it, minus the rare robot
//! that frees itself later.

use crate::control::GoToGoalParams;
use crate::geom::PlanarPose;
use crate::mapping::depth::{depth_noise, render};
use crate::physics::{PhysicsParams, RobotWorld};
use crate::plan::{edge, EdgeParams};
use crate::predict::Verdict;
use crate::robot::RobotDescription;
use crate::terrain::Terrain;
use crate::traverse::{Dataset, Sample, LOOKAHEAD_M};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::Arc;

/// Tunables of `traversability collect`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollectParams {
    /// Samples wanted, half of each class.
    pub samples: usize,
    pub seed: u64,
    /// Goal distance straight ahead (m). Default 1.
    pub goal_m: f64,
    /// Arrived within this distance of the goal (m). Default 0.1.
    pub arrive_m: f64,
    /// Simulated time allowed to arrive (s). Default 75 (the seed's).
    pub limit_s: f64,
    /// A pose is statically stable when the robot, left alone for this long after it
    /// settled, moves less than `rest_drift_m` (s). Default 0.5.
    pub rest_s: f64,
    pub rest_drift_m: f64,
    /// Give up when this many attempts per wanted sample did not fill both classes.
    /// Default 60.
    pub max_attempts_per_sample: usize,
}

impl Default for CollectParams {
    fn default() -> Self {
        Self {
            samples: 1000,
            seed: 1,
            goal_m: LOOKAHEAD_M,
            arrive_m: 0.1,
            limit_s: 75.0,
            rest_s: 0.5,
            rest_drift_m: 0.03,
            max_attempts_per_sample: 60,
        }
    }
}

/// One labelled attempt and where it was.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Labelled {
    pub terrain: String,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    pub roll: f64,
    pub pitch: f64,
    pub traversable: bool,
    /// Why it did not get there (tipover, collision, stuck, off_map); `None` when it did.
    pub failure: Option<String>,
    /// Simulated time of the drive (s).
    pub time_s: f64,
    #[serde(skip)]
    pub depth_mm: Vec<u16>,
}

/// Progress of a collection.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Progress {
    pub attempts: usize,
    pub unstable: usize,
    pub traversable: usize,
    pub untraversable: usize,
    pub wanted: usize,
    pub seconds: f64,
}

/// What `collect` made.
#[derive(Debug, Clone)]
pub struct Collection {
    pub dataset: Dataset,
    pub labelled: Vec<Labelled>,
    pub progress: Progress,
}

/// Could not collect.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    #[error("no terrain to collect on")]
    NoTerrain,
    #[error("terrain {0} is smaller than {1} m across: no room for a robot and its goal")]
    TooSmall(String, f64),
    #[error("the robot's depth camera is {0} x {1}; the network takes the seed's 64 x 48")]
    CameraSize(u32, u32),
    #[error("after {attempts} attempts only {traversable} traversable and {untraversable} untraversable samples of {wanted}: the terrains hold too little of one kind")]
    Unbalanced {
        attempts: usize,
        traversable: usize,
        untraversable: usize,
        wanted: usize,
    },
}

/// A terrain ready to sample: its world template and where poses may go.
pub struct Site {
    terrain: Arc<Terrain>,
    world: RobotWorld,
}

impl Site {
    pub fn new(terrain: Arc<Terrain>, robot: Arc<RobotDescription>) -> Result<Site, CollectError> {
        let e = EdgeParams::default();
        let physics = PhysicsParams {
            dt_s: e.dt_s,
            solver_iterations: e.solver_iterations,
            ..PhysicsParams::default()
        };
        let need = 2.0 * (LOOKAHEAD_M + 0.6);
        if terrain.size_x() < need || terrain.size_y() < need {
            return Err(CollectError::TooSmall(terrain.name.clone(), need));
        }
        let world = RobotWorld::unplaced(terrain.clone(), robot, physics)
            .map_err(|_| CollectError::TooSmall(terrain.name.clone(), need))?;
        Ok(Site { terrain, world })
    }

    /// Labels the robot at `at`: `None` when it cannot rest there.
    pub fn label(
        &self,
        at: PlanarPose,
        params: &CollectParams,
        rng: &mut impl Rng,
    ) -> Option<Labelled> {
        let robot = self.world.robot().clone();
        let camera = robot.sensors.depth_camera;
        let mut w = self.world.clone();
        w.place(at).ok()?;
        let settled = w.pose();
        for _ in 0..(params.rest_s / w.params().dt_s).ceil() as usize {
            w.step(crate::geom::Twist::ZERO);
        }
        let rest = w.pose();
        let drift = (rest.x - settled.x).hypot(rest.y - settled.y);
        let tipped = rest.roll.abs().max(rest.pitch.abs()) > 60f64.to_radians();
        if drift > params.rest_drift_m || tipped {
            return None;
        }
        let frame = render(&self.terrain, &camera, rest, 0.0, depth_noise(&camera, rng));
        let from = [rest.x, rest.y];
        let to = [
            rest.x + params.goal_m * rest.yaw.cos(),
            rest.y + params.goal_m * rest.yaw.sin(),
        ];
        let controller = GoToGoalParams::default();
        let e = EdgeParams {
            arrive_m: params.arrive_m,
            time_factor: params.limit_s * controller.v_max_mps / params.goal_m,
            ..EdgeParams::default()
        };
        let out = if self.terrain.contains(to[0], to[1]) {
            edge::simulate(&w, from, to, &e, controller)
        } else {
            edge::EdgeOutcome {
                failure: Some(Verdict::OffMap),
                ..edge::EdgeOutcome::unsimulated()
            }
        };
        Some(Labelled {
            terrain: self.terrain.name.clone(),
            x: rest.x,
            y: rest.y,
            yaw: rest.yaw,
            roll: rest.roll,
            pitch: rest.pitch,
            traversable: out.feasible,
            failure: out.failure.map(|v| v.as_str().to_string()),
            time_s: out.time_s,
            depth_mm: frame.depth_mm,
        })
    }

    /// A random pose with room for the robot and its goal inside the terrain.
    fn random_pose(&self, rng: &mut impl Rng) -> PlanarPose {
        let b = self.terrain.bounds();
        let m = LOOKAHEAD_M + 0.5;
        PlanarPose {
            x: rng.random_range(b[0] + m..b[2] - m),
            y: rng.random_range(b[1] + m..b[3] - m),
            yaw: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
        }
    }
}

/// Collects `params.samples` balanced samples over `terrains` on all cores; `progress`
/// hears after every round. Deterministic for a seed whatever the number of cores.
pub fn collect(
    terrains: &[Arc<Terrain>],
    robot: Arc<RobotDescription>,
    params: CollectParams,
    mut progress: impl FnMut(&Progress),
) -> Result<Collection, CollectError> {
    if terrains.is_empty() {
        return Err(CollectError::NoTerrain);
    }
    let camera = robot.sensors.depth_camera;
    if [camera.width as usize, camera.height as usize] != crate::traverse::CAMERA {
        return Err(CollectError::CameraSize(camera.width, camera.height));
    }
    let sites = terrains
        .iter()
        .map(|t| Site::new(t.clone(), robot.clone()))
        .collect::<Result<Vec<_>, _>>()?;
    let started = std::time::Instant::now();
    let half = params.samples.div_ceil(2);
    let (mut pos, mut neg) = (Vec::new(), Vec::new());
    let mut p = Progress {
        attempts: 0,
        unstable: 0,
        traversable: 0,
        untraversable: 0,
        wanted: params.samples,
        seconds: 0.0,
    };
    let round = 64;
    let limit = params.max_attempts_per_sample * params.samples.max(1);
    while pos.len() < half || neg.len() < half {
        if p.attempts >= limit {
            return Err(CollectError::Unbalanced {
                attempts: p.attempts,
                traversable: pos.len(),
                untraversable: neg.len(),
                wanted: params.samples,
            });
        }
        let first = p.attempts;
        let results: Vec<Option<Labelled>> = (first..first + round)
            .into_par_iter()
            .map(|k| {
                let mut rng = rand::rngs::StdRng::seed_from_u64(
                    params
                        .seed
                        .wrapping_mul(0x1_0000_0001)
                        .wrapping_add(k as u64),
                );
                let site = &sites[k % sites.len()];
                let at = site.random_pose(&mut rng);
                site.label(at, &params, &mut rng)
            })
            .collect();
        p.attempts += round;
        for r in results {
            match r {
                None => p.unstable += 1,
                Some(l) if l.traversable => {
                    if pos.len() < half {
                        pos.push(l)
                    }
                }
                Some(l) => {
                    if neg.len() < half {
                        neg.push(l)
                    }
                }
            }
        }
        p.traversable = pos.len();
        p.untraversable = neg.len();
        p.seconds = started.elapsed().as_secs_f64();
        progress(&p);
    }
    // Interleave the classes so any prefix is balanced.
    let mut labelled = Vec::with_capacity(2 * half);
    for (a, b) in pos.into_iter().zip(neg) {
        labelled.push(a);
        labelled.push(b);
    }
    labelled.truncate(params.samples);
    let samples = labelled
        .iter()
        .map(|l| Sample {
            traversable: l.traversable,
            roll: l.roll as f32,
            pitch: l.pitch as f32,
            depth_mm: l.depth_mm.clone(),
        })
        .collect();
    let dataset = Dataset {
        width: camera.width as usize,
        height: camera.height as usize,
        samples,
        source: serde_json::json!({
            "terrains": terrains.iter().map(|t| t.name.clone()).collect::<Vec<_>>(),
            "robot": robot.name,
            "seed": params.seed,
            "goal_m": params.goal_m,
            "arrive_m": params.arrive_m,
            "limit_s": params.limit_s,
            "attempts": p.attempts,
        }),
    };
    Ok(Collection {
        dataset,
        labelled,
        progress: p,
    })
}

/// The samples' table (`samples.csv` beside the dataset): where each was and what happened.
pub fn to_csv(labelled: &[Labelled]) -> String {
    let mut s =
        String::from("index,terrain,x,y,yaw,roll_deg,pitch_deg,traversable,failure,time_s\n");
    for (i, l) in labelled.iter().enumerate() {
        s.push_str(&format!(
            "{i},{},{:.3},{:.3},{:.4},{:.2},{:.2},{},{},{:.2}\n",
            l.terrain,
            l.x,
            l.y,
            l.yaw,
            l.roll.to_degrees(),
            l.pitch.to_degrees(),
            l.traversable as u8,
            l.failure.as_deref().unwrap_or(""),
            l.time_s
        ));
    }
    s
}
