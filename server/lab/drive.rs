//! The closed loop of `tracksight drive`: plan, drive the simulated robot through the
//! waypoints with the waypoint follower, replan at every waypoint as the seed's robot did,
//! report.

use crate::control::follow::{FollowEvent, Follower, StuckParams};
use crate::geom::{PlanarPose, Pose, Twist};
use crate::plan::{Plan, PlanError, Planner};
use crate::predict::{Failure, FailureMonitor, PredictParams};
use crate::sim::SimRobot;
use crate::terrain::Terrain;
use serde::Serialize;

/// Tunables of `tracksight drive`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveParams {
    /// Give up after this much simulated time (s). Default 120.
    pub timeout_s: f64,
    /// Replan from the robot's position at every waypoint (D* Lite repairs). Default true.
    pub replan_at_waypoints: bool,
    /// When the follower gives up on a waypoint.
    pub stuck: StuckParams,
    /// Explore mode: the robot's sensors reveal the ground within this radius (m) at every
    /// waypoint; `None` when the planner knows the whole map. Default `None`.
    pub explore_radius_m: Option<f64>,
    /// Correct the controller's commands for the slip the EKF estimates (ADRC, seed 5.3).
    /// Default false (the plain PD controller).
    pub adrc: bool,
    /// The slip EKF's tunables.
    pub ekf: crate::estimate::SlipEkfParams,
    /// Live map (`drive --map live`): the planner starts blind and learns the ground from
    /// the robot's depth camera, patched in (and the plan repaired) every second.
    pub live_map: bool,
}

impl Default for DriveParams {
    fn default() -> Self {
        Self {
            timeout_s: 120.0,
            replan_at_waypoints: true,
            stuck: StuckParams::default(),
            explore_radius_m: None,
            adrc: false,
            ekf: crate::estimate::SlipEkfParams::default(),
            live_map: false,
        }
    }
}

/// The result of a drive, as `tracksight drive` prints it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DriveReport {
    pub reached: bool,
    /// Simulated time to the goal, or until the drive ended (s).
    pub time: f64,
    /// What ended the drive short of the goal: a robot failure, or `no_path`.
    pub failure: Option<DriveFailure>,
    /// The robot's path, `[t, x, y]` every 0.2 s.
    pub path: Vec<[f64; 3]>,
    /// The first plan's waypoints.
    pub waypoints: Vec<[f64; 2]>,
    /// Plans made (the first and every replan).
    pub plans: usize,
    pub edges_simulated: usize,
    /// Wall time spent planning (ms).
    pub plan_ms: f64,
    /// Length driven (m).
    pub distance: f64,
    /// With a live map: cells it observed by the end.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mapped_cells: Option<usize>,
    /// With `--traversability nn`: what the network did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub network: Option<NetworkStats>,
}

/// The traversability network's part in a drive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NetworkStats {
    /// Depth images judged.
    pub frames: usize,
    /// Judged blocked.
    pub blocked_frames: usize,
    /// Cells it made obstacles.
    pub cells_blocked: usize,
    /// Wall time spent in the network (ms), total and median per frame.
    pub inference_ms: f64,
    pub inference_ms_median: f64,
}

/// Frames running the network must call blocked before the cell ahead becomes an obstacle
/// (the seed's five, to reject false detections).
pub const NN_RUN: usize = 5;

/// The network judging the robot's depth images during a drive.
struct Judge<'a> {
    model: &'a crate::traverse::Model,
    camera: Camera,
    half: [f64; 2],
    run: usize,
    blocked_frames: usize,
    cells_blocked: usize,
    /// Inference time of every frame (ms).
    times: Vec<f64>,
}

impl<'a> Judge<'a> {
    fn new(model: &'a crate::traverse::Model, robot: &crate::robot::RobotDescription) -> Self {
        Judge {
            model,
            camera: Camera::new(robot, 11),
            half: robot.chassis.half_extents(),
            run: 0,
            blocked_frames: 0,
            cells_blocked: 0,
            times: Vec::new(),
        }
    }

    fn stats(mut self) -> NetworkStats {
        self.times.sort_by(f64::total_cmp);
        NetworkStats {
            frames: self.times.len(),
            blocked_frames: self.blocked_frames,
            cells_blocked: self.cells_blocked,
            inference_ms: self.times.iter().sum(),
            inference_ms_median: self.times.get(self.times.len() / 2).copied().unwrap_or(0.0),
        }
    }

    /// Judges the image from `pose`; the obstacle to add when the run of blocked frames is
    /// long enough: the planner cell half a metre beyond the robot's front, unless that is
    /// the robot's own cell, the goal's, or already blocked.
    fn look(
        &mut self,
        truth: &Terrain,
        pose: Pose,
        planner: &Planner,
        goal: [f64; 2],
    ) -> Option<crate::terrain::BoxObstacle> {
        let frame = self.camera.shoot(truth, pose, 0.0);
        let began = std::time::Instant::now();
        let p = self.model.probability(
            frame.width as usize,
            frame.height as usize,
            &frame.depth_mm,
            pose.roll,
            pose.pitch,
        )?;
        self.times.push(began.elapsed().as_secs_f64() * 1e3);
        if p >= self.model.threshold {
            self.run = 0;
            return None;
        }
        self.blocked_frames += 1;
        self.run += 1;
        if self.run < NN_RUN {
            return None;
        }
        self.run = 0;
        let g = planner.grid();
        let reach = self.half[0] + 0.5;
        let ahead = [
            pose.x + reach * pose.yaw.cos(),
            pose.y + reach * pose.yaw.sin(),
        ];
        let cell = g.cell_at(ahead[0], ahead[1])?;
        let own = g.cell_at(pose.x, pose.y);
        let [cx, cy] = g.center(cell);
        let square = g.square(cell);
        let taken = planner
            .terrain()
            .obstacles
            .iter()
            .any(|o| o.overlaps(&square));
        if Some(cell) == own || g.cell_at(goal[0], goal[1]) == Some(cell) || taken {
            return None;
        }
        self.cells_blocked += 1;
        Some(crate::terrain::BoxObstacle {
            center: [cx, cy, planner.terrain().height_at(cx, cy) + 0.25],
            // A little inside the cell, so its neighbours stay free.
            size: [g.res * 0.9, g.res * 0.9, 0.5],
            yaw: 0.0,
        })
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DriveFailure {
    /// tipover, collision, stuck, off_map, no_path, timeout
    pub kind: String,
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub message: String,
}

fn planar(p: Pose) -> PlanarPose {
    PlanarPose {
        x: p.x,
        y: p.y,
        yaw: p.yaw,
    }
}

/// Plans to `goal` and drives `sim` there closed loop. `truth` is the real terrain (what
/// explore mode's sensing reveals).
pub fn drive(
    sim: &mut SimRobot,
    planner: &mut Planner,
    truth: &Terrain,
    goal: [f64; 2],
    params: DriveParams,
) -> Result<DriveReport, PlanError> {
    drive_with(sim, planner, truth, goal, params, None)
}

/// [`drive`], and with `network` the planner learns the ground only from the
/// traversability network (seed 4.6.5): nothing is revealed; every depth image is judged,
/// and the cell ahead it calls blocked [`NN_RUN`] frames running becomes an obstacle.
pub fn drive_with(
    sim: &mut SimRobot,
    planner: &mut Planner,
    truth: &Terrain,
    goal: [f64; 2],
    params: DriveParams,
    network: Option<&crate::traverse::Model>,
) -> Result<DriveReport, PlanError> {
    let robot = sim.world().robot().clone();
    let start = sim.measure().pose;
    let reveal = params.explore_radius_m.filter(|_| network.is_none());
    if let Some(r) = reveal {
        planner.reveal(truth, [start.x, start.y], r);
    }
    let judge_ahead = network.map(|m| Judge::new(m, &robot));
    planner.set_goal([start.x, start.y], goal)?;
    let mut report = DriveReport {
        reached: false,
        time: 0.0,
        failure: None,
        path: vec![[0.0, start.x, start.y]],
        waypoints: Vec::new(),
        plans: 0,
        edges_simulated: 0,
        plan_ms: 0.0,
        distance: 0.0,
        mapped_cells: None,
        network: None,
    };
    let mut mapper = params.live_map.then(|| LiveMapper::new(truth, &robot));
    if let Some(m) = mapper.as_mut() {
        m.look(truth, sim.world().pose(), 0.0);
        if let Some(patch) = m.changed_patch() {
            planner.apply_patch(&patch)?;
        }
    }
    let first = replan(planner, [start.x, start.y], &mut report)?;
    report.waypoints = first.waypoints.clone();
    if !first.found {
        let why = first.reason.unwrap_or_default();
        report.failure = Some(DriveFailure::at("no_path", 0.0, start, why));
        return Ok(report);
    }
    let judge = PredictParams {
        dt_s: sim.dt_s(),
        ..PredictParams::default()
    };
    let truth_pose = sim.world().pose();
    let monitor = FailureMonitor::new(
        &judge,
        truth,
        truth.height_range().0,
        &robot,
        Twist::ZERO,
        truth_pose,
    );
    let mut ekf = crate::estimate::SlipEkf::new(params.ekf);
    ekf.correct([start.x, start.y, start.yaw]);
    let follower = Follower::new(first.waypoints, planner.params().controller, params.stuck);
    Underway {
        world: World {
            sim,
            planner,
            truth,
            goal,
        },
        params,
        robot,
        reveal,
        mapper,
        judge_ahead,
        follower,
        cmd: Twist::ZERO,
        measured: start,
        ekf,
        last_sample_t: 0.0,
        monitor,
        last_xy: [truth_pose.x, truth_pose.y],
        report,
    }
    .run()
}

/// One plan from `at` to the planner's goal, counted in `report`.
fn replan(
    planner: &mut Planner,
    at: [f64; 2],
    report: &mut DriveReport,
) -> Result<Plan, PlanError> {
    let p: Plan = planner.plan(at)?;
    report.plan_ms += p.compute_ms;
    report.edges_simulated += p.edges_simulated;
    report.plans += 1;
    Ok(p)
}

impl DriveFailure {
    /// A failure of `kind` at `t` with the robot at `p`.
    fn at(kind: &str, t: f64, p: Pose, message: String) -> DriveFailure {
        DriveFailure {
            kind: kind.into(),
            t,
            x: p.x,
            y: p.y,
            message,
        }
    }
}

/// What a closed-loop drive acts on: the simulated robot, the planner, the true terrain
/// and the goal.
struct World<'a> {
    sim: &'a mut SimRobot,
    planner: &'a mut Planner,
    truth: &'a Terrain,
    goal: [f64; 2],
}

/// A closed-loop drive under way: what the loop carries from one step to the next.
struct Underway<'a> {
    world: World<'a>,
    params: DriveParams,
    robot: std::sync::Arc<crate::robot::RobotDescription>,
    /// Explore mode's radius, where the ground is revealed (not with the network).
    reveal: Option<f64>,
    mapper: Option<LiveMapper>,
    judge_ahead: Option<Judge<'a>>,
    follower: Follower,
    /// The command being applied.
    cmd: Twist,
    /// The latest measured pose.
    measured: Pose,
    ekf: crate::estimate::SlipEkf,
    /// The robot clock of the latest measurement (s).
    last_sample_t: f64,
    /// Judges the true motion for tip-over, collision and getting stuck.
    monitor: FailureMonitor,
    /// The true position at the last step, for the distance driven.
    last_xy: [f64; 2],
    report: DriveReport,
}

/// What a measurement made of the drive.
enum Step {
    Driving,
    Arrived,
    Failed(DriveFailure),
}

impl Underway<'_> {
    /// Steps until the goal, a failure or the timeout, and reports.
    fn run(mut self) -> Result<DriveReport, PlanError> {
        let dt = self.world.sim.dt_s();
        let steps = (self.params.timeout_s / dt).ceil() as usize;
        let mut failure = None;
        for k in 1..=steps {
            let t = k as f64 * dt;
            if let Some(why) = self.sense(k, t)? {
                failure = Some(DriveFailure::at("no_path", t, self.measured, why));
                break;
            }
            match self.act(t)? {
                Step::Driving => {}
                Step::Arrived => {
                    self.report.reached = true;
                    self.report.time = t;
                    break;
                }
                Step::Failed(f) => {
                    failure = Some(f);
                    break;
                }
            }
            if let Some(f) = self.watch(k, t) {
                failure = Some(f);
                break;
            }
            self.report.time = t;
        }
        let mut report = self.report;
        if !report.reached && failure.is_none() {
            failure = Some(DriveFailure::at(
                "timeout",
                report.time,
                self.measured,
                format!("the goal was not reached in {} s", self.params.timeout_s),
            ));
        }
        let end = self.world.sim.world().pose();
        report.path.push([report.time, end.x, end.y]);
        report.failure = failure;
        report.mapped_cells = self.mapper.map(|m| m.map.known_cells());
        report.network = self.judge_ahead.map(Judge::stats);
        Ok(report)
    }

    /// Every `period_s`, in steps.
    fn every(&self, period_s: f64) -> usize {
        ((period_s / self.world.sim.dt_s()).round() as usize).max(1)
    }

    /// A replan from where the robot is: the follower for it, or why there is no path.
    fn repair(&mut self) -> Result<Option<String>, PlanError> {
        let at = [self.measured.x, self.measured.y];
        let p = replan(self.world.planner, at, &mut self.report)?;
        if !p.found {
            return Ok(Some(p.reason.unwrap_or_default()));
        }
        let ctl = self.world.planner.params().controller;
        self.follower = Follower::new(p.waypoints, ctl, self.params.stuck);
        Ok(None)
    }

    /// Step `k` (time `t`) of the depth camera: the live map's new ground, or the network's
    /// verdict ahead, and the plan repaired over it; why there is no path if none is left.
    fn sense(&mut self, k: usize, t: f64) -> Result<Option<String>, PlanError> {
        let frame = k % self.every(1.0 / self.robot.sensors.depth_camera.rate_hz) == 0;
        let second = k % self.every(1.0) == 0;
        let w = &mut self.world;
        let mut changed = false;
        if let Some(m) = self.mapper.as_mut() {
            if frame {
                m.look(w.truth, w.sim.world().pose(), t);
            }
            // New ground: the plan is repaired over it at once.
            if second {
                if let Some(patch) = m.changed_patch() {
                    changed = w.planner.apply_patch(&patch)? > 0;
                }
            }
        }
        if changed {
            if let Some(why) = self.repair()? {
                return Ok(Some(why));
            }
        }
        let w = &mut self.world;
        let blocked = match self.judge_ahead.as_mut() {
            Some(j) if frame => j.look(w.truth, w.sim.world().pose(), w.planner, w.goal),
            _ => None,
        };
        if let Some(cell) = blocked {
            self.world.planner.add_obstacle(cell);
            return self.repair();
        }
        Ok(None)
    }

    /// The simulated robot's step under the command; with a measurement, the follower's
    /// (and ADRC's) next command and what it made of the drive.
    fn act(&mut self, t: f64) -> Result<Step, PlanError> {
        let Some(s) = self.world.sim.step(self.cmd) else {
            return Ok(Step::Driving);
        };
        let dt = self.world.sim.dt_s();
        let period = s.t - self.last_sample_t;
        self.last_sample_t = s.t;
        self.measured = s.pose;
        self.ekf.predict(s.twist.v, s.twist.w, period);
        self.ekf.correct([s.pose.x, s.pose.y, s.pose.yaw]);
        let half_size = [
            self.robot.chassis.length_m / 2.0,
            self.robot.chassis.width_m / 2.0,
        ];
        let (c, event) = self.follower.update(
            planar(self.measured),
            &self.world.planner.terrain().obstacles,
            half_size,
            period.max(dt),
        );
        let limits = &self.robot.limits;
        self.cmd = if self.params.adrc && (c.v != 0.0 || c.w != 0.0) {
            let p = crate::estimate::AdrcParams::default();
            let (alpha, beta) = self.ekf.trusted_for(c, self.ekf.pose()[2], p.max_rel);
            crate::estimate::modify(c, self.ekf.pose()[2], alpha, beta, &p, limits)
        } else {
            limits.clamp(c).unwrap_or(Twist::ZERO)
        };
        Ok(match event {
            FollowEvent::Arrived => Step::Arrived,
            FollowEvent::Waypoint(_) if self.params.replan_at_waypoints => {
                if let Some(r) = self.reveal {
                    let at = [self.measured.x, self.measured.y];
                    self.world.planner.reveal(self.world.truth, at, r);
                }
                match self.repair()? {
                    Some(why) => Step::Failed(DriveFailure::at("no_path", t, self.measured, why)),
                    None => Step::Driving,
                }
            }
            FollowEvent::Stuck => Step::Failed(DriveFailure::at(
                "stuck",
                t,
                self.measured,
                format!(
                    "less than {} m closer to the next waypoint in {} s",
                    self.params.stuck.progress_m, self.params.stuck.window_s
                ),
            )),
            _ => Step::Driving,
        })
    }

    /// Step `k` (time `t`) of the true motion: the distance and the path, and a failure the
    /// monitor sees (a tip-over, a collision, getting stuck).
    fn watch(&mut self, k: usize, t: f64) -> Option<DriveFailure> {
        let sim = self.world.sim.world();
        let truth_now = sim.pose();
        let r = &mut self.report;
        r.distance += (truth_now.x - self.last_xy[0]).hypot(truth_now.y - self.last_xy[1]);
        self.last_xy = [truth_now.x, truth_now.y];
        if k % self.every(0.2) == 0 {
            self.report.path.push([t, truth_now.x, truth_now.y]);
        }
        let Failure { kind, t, x, y, .. } = self.monitor.check(t, truth_now, sim.hull_contact())?;
        let name = kind.as_str();
        Some(DriveFailure {
            kind: name.into(),
            t,
            x,
            y,
            message: format!("the robot failed ({name})"),
        })
    }
}

/// The live map of a closed-loop drive: the robot's depth camera rendered against the true
/// terrain, fused; what changed goes to the planner as a patch.
struct LiveMapper {
    map: crate::mapping::ElevationMap,
    camera: Camera,
    half: [f64; 2],
}

/// The robot's depth camera in a closed-loop drive: rendered against the true terrain from
/// the robot's true pose, with the camera's noise drawn from its own seed.
struct Camera {
    camera: crate::robot::DepthCamera,
    rng: rand::rngs::StdRng,
}

impl Camera {
    fn new(robot: &crate::robot::RobotDescription, seed: u64) -> Self {
        use rand::SeedableRng;
        Camera {
            camera: robot.sensors.depth_camera,
            rng: rand::rngs::StdRng::seed_from_u64(seed),
        }
    }

    fn shoot(&mut self, truth: &Terrain, pose: Pose, t: f64) -> crate::mapping::depth::DepthFrame {
        use crate::mapping::depth::{depth_noise, render};
        let cam = &self.camera;
        render(truth, cam, pose, t, depth_noise(cam, &mut self.rng))
    }
}

impl LiveMapper {
    fn new(truth: &Terrain, robot: &crate::robot::RobotDescription) -> Self {
        LiveMapper {
            map: crate::mapping::ElevationMap::new(
                truth.bounds(),
                robot.sensors.map_resolution_m,
                Default::default(),
            ),
            camera: Camera::new(robot, 5),
            half: robot.chassis.half_extents(),
        }
    }

    /// One depth image from the robot at `pose` (its true pose), fused at `t`.
    fn look(&mut self, truth: &Terrain, pose: Pose, t: f64) {
        let frame = self.camera.shoot(truth, pose, t);
        let noise = self.camera.camera.noise_per_m2;
        self.map.integrate(&frame.rays(pose, noise, 1), t, 1);
        let at = PlanarPose {
            x: pose.x,
            y: pose.y,
            yaw: pose.yaw,
        };
        self.map.stand(&at.rectangle(self.half), pose.z, t);
    }

    /// The area changed since the last call as a patch, if any.
    fn changed_patch(&mut self) -> Option<crate::terrain::HeightPatch> {
        let tiles = self.map.take_changed();
        let b = tiles.iter().fold(
            [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            |b, &(ti, tj)| {
                let t = self.map.tile_bounds(ti, tj);
                [
                    b[0].min(t[0]),
                    b[1].min(t[1]),
                    b[2].max(t[2]),
                    b[3].max(t[3]),
                ]
            },
        );
        (b[0] < b[2]).then(|| crate::mapping::local::patch(&self.map, b))?
    }
}
