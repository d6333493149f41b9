//! The physics predictor (seed 7.3): from the robot's current state, simulate it forward in
//! the same rapier model under the command the operator holds (zero-order hold) and report
//! the trajectory and the first failure: tip-over, collision, getting stuck, leaving the map.
//!
//! Synchronous and pure. A [`Predictor`] holds a settled template world for one terrain and
//! robot; each prediction clones it (tens of microseconds), puts the robot in the given
//! state and steps it. A prediction that runs past its deadline is `unknown`, never `ok`.

use crate::geom::{wrap_angle, PlanarPose, Pose, Twist};
use crate::mapping::local::KnownMask;
use crate::physics::{Contact, PhysicsParams, PlaceError, RobotWorld};
use crate::robot::RobotDescription;
use crate::terrain::{BoxObstacle, Terrain};
pub use response::Response;
use serde::Serialize;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Tunables of a prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictParams {
    /// How far ahead to simulate (s). Default 3.
    pub horizon_s: f64,
    /// Physics step of the prediction (s). Default 1/20 (the real-time robot runs 1/100).
    pub dt_s: f64,
    /// Spacing of the returned trajectory points (s). Default 0.1.
    pub sample_period_s: f64,
    /// Window over which progress is judged for `stuck` (s). Default 1.
    pub stuck_window_s: f64,
    /// Less than this fraction of the commanded progress over the window is `stuck`.
    /// Default 0.25.
    pub stuck_ratio: f64,
    /// Commands slower than this (m/s, and rad/s for turning) are not judged for `stuck`.
    /// Default 0.05.
    pub min_judged_speed: f64,
    /// Wall-clock budget of one prediction. Default 80 ms (within a 10 Hz cycle).
    pub budget: Duration,
    /// Velocity solver iterations (rapier's substeps) per step. Default 5: with the
    /// tracks' loads spread determinately the turning no longer depends on the step or the
    /// substeps, a step costs much more than a substep, and the fifth brings the
    /// evaluation's p95 end error from 7.2 to 6.6 cm (a sixth: 6.4 cm, at 8 % more cost;
    /// measured before a gripping track's pull-back became a rate).
    pub solver_iterations: usize,
    /// The hull coming closer than this to an obstacle counts as a collision (m). Default
    /// 0: only contact does. The live predictor keeps 0.10 so that assist leaves a margin
    /// for what the model gets wrong.
    pub clearance_m: f64,
}

impl Default for PredictParams {
    fn default() -> Self {
        Self {
            horizon_s: 3.0,
            dt_s: 1.0 / 20.0,
            sample_period_s: 0.1,
            stuck_window_s: 1.0,
            stuck_ratio: 0.25,
            min_judged_speed: 0.05,
            budget: Duration::from_millis(80),
            solver_iterations: 5,
            clearance_m: 0.0,
        }
    }
}

/// The outcome of a prediction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Ok,
    Tipover,
    Collision,
    Stuck,
    OffMap,
    /// The prediction did not finish within its budget.
    Unknown,
}

impl Verdict {
    pub fn is_failure(self) -> bool {
        !matches!(self, Verdict::Ok | Verdict::Unknown)
    }

    /// The wire name (as serialised).
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Ok => "ok",
            Verdict::Tipover => "tipover",
            Verdict::Collision => "collision",
            Verdict::Stuck => "stuck",
            Verdict::OffMap => "off_map",
            Verdict::Unknown => "unknown",
        }
    }

    /// What it means for a robot to start where it cannot be placed.
    pub fn of_placement(e: &PlaceError) -> Verdict {
        match e {
            PlaceError::OffMap { .. } => Verdict::OffMap,
            PlaceError::InObstacle { .. } => Verdict::Collision,
            // No world to simulate in: nothing is known about the ground, and never "ok".
            PlaceError::Ground(_) => Verdict::Unknown,
        }
    }
}

/// The first failure on the predicted path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Failure {
    pub kind: Verdict,
    /// Seconds from the start of the prediction.
    pub t: f64,
    pub x: f64,
    pub y: f64,
    /// For a collision, what the hull hits: `obstacle`, `ground` (the belly on a ridge or
    /// a step: high centering), or `near` (it comes within the clearance of an obstacle);
    /// null otherwise.
    pub contact: Option<Contact>,
}

/// One point of the predicted trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct TrajectoryPoint {
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

impl TrajectoryPoint {
    fn at(t: f64, p: Pose) -> Self {
        Self {
            t,
            x: p.x,
            y: p.y,
            z: p.z,
            roll: p.roll,
            pitch: p.pitch,
            yaw: p.yaw,
        }
    }

    /// The pose at this point.
    pub fn pose(&self) -> Pose {
        Pose {
            x: self.x,
            y: self.y,
            z: self.z,
            roll: self.roll,
            pitch: self.pitch,
            yaw: self.yaw,
        }
    }
}

/// Why a prediction is `unknown`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum UnknownReason {
    /// Its path enters ground the live map never observed (`failure` says where).
    Unmapped,
    /// It did not finish within its time budget.
    OverBudget,
    /// There is no ground to simulate on.
    NoGround,
}

/// A prediction, as the CLI, the API and the websocket report it.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Prediction {
    pub verdict: Verdict,
    /// For an `unknown` verdict, why.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<UnknownReason>,
    pub failure: Option<Failure>,
    pub trajectory: Vec<TrajectoryPoint>,
    pub compute_ms: f64,
    /// The command that was held.
    pub cmd: Twist,
    pub horizon_s: f64,
}

impl Prediction {
    /// Whether the command may not simply be sent: it fails, or its path enters ground the
    /// live map never observed (assist then sends what the robot can stop from in time).
    pub fn blocks(&self) -> bool {
        self.verdict.is_failure() || self.reason == Some(UnknownReason::Unmapped)
    }
}

/// The state a prediction starts from: what the robot's telemetry gives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StartState {
    /// x, y and yaw are used; z, roll and pitch follow from the ground.
    pub pose: Pose,
    /// Measured forward speed and yaw rate.
    pub twist: Twist,
    /// Measured track speeds [left, right] (m/s); the motors start from these.
    pub track_mps: [f64; 2],
}

impl StartState {
    /// At rest at a planar pose.
    pub fn at_rest(p: PlanarPose) -> Self {
        Self {
            pose: Pose {
                x: p.x,
                y: p.y,
                yaw: p.yaw,
                ..Pose::default()
            },
            ..Self::default()
        }
    }
}

/// The ADRC correction the robot applies to every command (seed Eq. 5.15), for predicting
/// what it will really be told.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correction {
    pub alpha: [f64; 3],
    pub beta: [f64; 3],
}

/// Predicts for one terrain and robot.
#[derive(Clone)]
pub struct Predictor {
    template: RobotWorld,
    params: PredictParams,
    correction: Option<Correction>,
    /// What online adaptation learnt of the robot's response: the model is told less
    /// than the robot is, where the robot makes less of its commands ([`response`]).
    response: Option<Response>,
    /// On a live map: which ground was observed. A path that enters the rest is `unknown`
    /// (`unmapped`) unless it fails before.
    known: Option<Arc<KnownMask>>,
    /// Every ground's friction times this (1: as the terrain says): one future of an
    /// ensemble.
    friction_scale: f64,
    /// A prediction still running then is `unknown` (`over_budget`), even within its own
    /// budget: the live cycle's deadline.
    deadline: Option<Instant>,
}

impl Predictor {
    /// Builds the template world (about 2 ms on the disaster site).
    pub fn new(
        terrain: Arc<Terrain>,
        robot: Arc<RobotDescription>,
        params: PredictParams,
    ) -> Result<Predictor, PlaceError> {
        let physics = PhysicsParams {
            dt_s: params.dt_s,
            solver_iterations: params.solver_iterations,
            // A prediction ends where the belly touches: found on the height grid.
            hull_ground: crate::physics::HullGround::Checked,
            // The spheres on the height grid: the simulated robot keeps parry's contacts, so
            // the prediction-versus-reality evaluation checks this against them.
            ground_contacts: crate::physics::GroundContacts::Grid,
            ccd: false,
            ..PhysicsParams::default()
        };
        // Any free pose on the map will do: each prediction moves the robot.
        let mut last = None;
        for spot in candidate_spots(&terrain) {
            match RobotWorld::new(terrain.clone(), robot.clone(), physics, spot) {
                Ok(template) => {
                    return Ok(Predictor {
                        template,
                        params,
                        correction: None,
                        response: None,
                        known: None,
                        friction_scale: 1.0,
                        deadline: None,
                    })
                }
                Err(e) => last = Some(e),
            }
        }
        Err(last.unwrap_or(PlaceError::OffMap {
            x: 0.0,
            y: 0.0,
            x0: 0.0,
            x1: 0.0,
            y0: 0.0,
            y1: 0.0,
        }))
    }

    pub fn params(&self) -> PredictParams {
        self.params
    }

    /// This predictor with the robot's ADRC correcting the held command at every step, as
    /// the control loop does (`None`: the command as it is).
    pub fn with_correction(&self, correction: Option<Correction>) -> Predictor {
        Predictor {
            correction,
            ..self.clone()
        }
    }

    /// This predictor with the robot's learnt response to its commands (`None`, or the
    /// identity: the model's own).
    pub fn with_response(&self, response: Option<Response>) -> Predictor {
        Predictor {
            response: response.filter(|r| !r.is_identity()),
            ..self.clone()
        }
    }

    /// The learnt response this predictor applies, if any.
    pub fn response(&self) -> Option<&Response> {
        self.response.as_ref()
    }

    /// What the model is told for the robot to be told `cmd`.
    pub fn told(&self, cmd: Twist) -> Twist {
        self.response.map_or(cmd, |r| r.apply(cmd))
    }

    /// This predictor on a live map's local world: paths into ground `known` does not hold
    /// are `unknown` (`unmapped`).
    pub fn with_known(mut self, known: Option<Arc<KnownMask>>) -> Predictor {
        self.known = known;
        self
    }

    /// This predictor with predictions still running at `deadline` stopped there as
    /// `unknown` (`over_budget`), besides each one's own budget.
    pub fn with_deadline(mut self, deadline: Option<Instant>) -> Predictor {
        self.deadline = deadline;
        self
    }

    /// The mask of observed ground, on a live map.
    pub fn known(&self) -> Option<&KnownMask> {
        self.known.as_deref()
    }

    /// Changes how far ahead predictions look (s).
    pub fn set_horizon(&mut self, horizon_s: f64) {
        self.params.horizon_s = horizon_s;
    }

    pub fn robot(&self) -> &RobotDescription {
        self.template.robot()
    }

    pub fn terrain(&self) -> &Terrain {
        self.template.terrain()
    }

    /// Simulates `horizon_s` ahead from `start` under `cmd` held constant (clamped to the
    /// robot's limits as the control path would).
    pub fn predict(&self, start: &StartState, cmd: Twist) -> Prediction {
        self.simulate(start, cmd, None)
    }

    /// Whether the robot can still stop safely after obeying `cmd` for `commit_s`: `cmd`
    /// held that long, then a stop to the horizon. Assist sends only commands that pass
    /// this, re-judged before the commitment runs out.
    pub fn predict_then_stop(&self, start: &StartState, cmd: Twist, commit_s: f64) -> Prediction {
        self.simulate(start, cmd, Some(commit_s))
    }

    fn simulate(&self, start: &StartState, cmd: Twist, stop_at: Option<f64>) -> Prediction {
        let began = Instant::now();
        let own = began + self.params.budget;
        let deadline = self.deadline.map_or(own, |d| d.min(own));
        let p = self.params;
        let robot = self.template.robot().clone();
        let cmd = robot.limits.clamp(cmd).unwrap_or(Twist::ZERO);
        let mut world = self.template.clone();
        world.scale_friction(self.friction_scale);
        let mut trajectory = Vec::with_capacity((p.horizon_s / p.sample_period_s) as usize + 2);
        let done = |verdict, failure, trajectory, began: Instant| Prediction {
            verdict,
            reason: None,
            failure,
            trajectory,
            compute_ms: began.elapsed().as_secs_f64() * 1e3,
            cmd,
            horizon_s: p.horizon_s,
        };
        let planar = PlanarPose {
            x: start.pose.x,
            y: start.pose.y,
            yaw: start.pose.yaw,
        };
        if let Err(e) = world.set_state(planar, start.twist, start.track_mps) {
            tracing::debug!(error = %e, "prediction starts off the map or in an obstacle");
            let kind = Verdict::of_placement(&e);
            let failure = Failure {
                kind,
                t: 0.0,
                x: start.pose.x,
                y: start.pose.y,
                contact: matches!(e, PlaceError::InObstacle { .. }).then_some(Contact::Obstacle),
            };
            if let Some(f) = self.beyond_the_live_world(&failure, None) {
                return unmapped_out(done(Verdict::Unknown, Some(f), trajectory, began));
            }
            let mut out = done(kind, Some(failure), trajectory, began);
            out.reason = (kind == Verdict::Unknown).then_some(UnknownReason::NoGround);
            return out;
        }
        let pose0 = world.pose();
        trajectory.push(TrajectoryPoint::at(0.0, pose0));
        let mut monitor = FailureMonitor::new(
            &p,
            world.terrain(),
            world.lowest_ground(),
            &robot,
            self.told(cmd),
            pose0,
        );
        let steps = (p.horizon_s / p.dt_s).round() as usize;
        // A point every sample period, whatever the step ([`samples`]).
        let mut samples = samples::Samples::new(p.sample_period_s, pose0);
        let adrc = crate::estimate::AdrcParams::default();
        let mut held = cmd;
        let half = robot.chassis.half_extents();
        let mut unmapped = self.unmapped_at(0.0, &pose0, half);
        for k in 1..=steps {
            if Instant::now() > deadline {
                let mut out = done(Verdict::Unknown, None, trajectory, began);
                out.reason = Some(UnknownReason::OverBudget);
                return out;
            }
            if stop_at.is_some_and(|s| (k - 1) as f64 * p.dt_s >= s) && held != Twist::ZERO {
                held = Twist::ZERO;
                monitor.set_cmd(self.told(held));
            }
            let moving = held.v != 0.0 || held.w != 0.0;
            let applied = match self.correction {
                Some(c) if moving => {
                    let yaw = world.pose().yaw;
                    crate::estimate::modify(held, yaw, c.alpha, c.beta, &adrc, &robot.limits)
                }
                _ => held,
            };
            world.step(self.told(applied));
            let t = k as f64 * p.dt_s;
            let pose = world.pose();
            let failure = monitor.check(t, pose, world.hull_contact());
            samples.step(t, pose, &mut trajectory);
            if failure.is_some() && trajectory.last().map(|q| q.t) != Some(t) {
                trajectory.push(TrajectoryPoint::at(t, pose));
            }
            if let Some(f) = failure {
                if let Some(f) = self.beyond_the_live_world(&f, unmapped) {
                    return unmapped_out(done(Verdict::Unknown, Some(f), trajectory, began));
                }
                return done(f.kind, Some(f), trajectory, began);
            }
            if unmapped.is_none() {
                unmapped = self.unmapped_at(t, &pose, half);
            }
        }
        // A failure on the way counts even past unobserved ground (a drop is observed, and
        // unobserved ground is simulated as level with the nearest observed): else a path
        // that entered unobserved ground is not `ok`, it is unknown.
        match unmapped {
            Some(f) => unmapped_out(done(Verdict::Unknown, Some(f), trajectory, began)),
            None => done(Verdict::Ok, None, trajectory, began),
        }
    }

    /// On a live map, beyond the local world is ground nobody has seen: a path (or a
    /// start) off it is unmapped, not off the map (a map that follows the robot has no
    /// edge). The unmapped point: where the path first entered unseen ground (`entered`),
    /// else where it left the world. `None` for any other failure, or off a terrain file.
    fn beyond_the_live_world(&self, f: &Failure, entered: Option<Failure>) -> Option<Failure> {
        (f.kind == Verdict::OffMap && self.known.is_some()).then(|| {
            entered.unwrap_or(Failure {
                kind: Verdict::Unknown,
                ..*f
            })
        })
    }

    /// Rolls the robot out from `start` under a schedule of commands instead of one held
    /// command: `commands` are `(t, cmd)` from the start, ascending, each in force from its
    /// time until the next (the first also before its time); returns the pose at each of the ascending times `at` (s, from the
    /// start). How calibration and the live trust figure replay what the robot was told.
    /// No failure is judged and no budget applies.
    pub fn follow(
        &self,
        start: &StartState,
        commands: &[(f64, Twist)],
        at: &[f64],
    ) -> Result<Vec<Pose>, PlaceError> {
        let dt = self.params.dt_s;
        let robot = self.template.robot().clone();
        let mut world = self.template.clone();
        world.set_state(
            PlanarPose {
                x: start.pose.x,
                y: start.pose.y,
                yaw: start.pose.yaw,
            },
            start.twist,
            start.track_mps,
        )?;
        let mut out = Vec::with_capacity(at.len());
        let mut next = 0;
        let mut step = 0usize;
        let mut pose = world.pose();
        for &t in at {
            let until = (t / dt).round().max(0.0) as usize;
            while step < until {
                // The command in force over this step: the one in force at its middle, so
                // that the step's quantisation neither delays nor advances commands on
                // average.
                let now = (step as f64 + 0.5) * dt;
                while next + 1 < commands.len() && commands[next + 1].0 <= now {
                    next += 1;
                }
                let cmd = commands
                    .get(next)
                    .and_then(|&(_, c)| robot.limits.clamp(c))
                    .unwrap_or(Twist::ZERO);
                world.step(self.told(cmd));
                step += 1;
                pose = world.pose();
            }
            out.push(pose);
        }
        Ok(out)
    }

    /// Where the footprint at `pose` is on unobserved ground (the first of its centre, edge
    /// midpoints and corners that is), on a live map.
    fn unmapped_at(&self, t: f64, pose: &Pose, half: [f64; 2]) -> Option<Failure> {
        let known = self.known.as_deref()?;
        let (c, s) = (pose.yaw.cos(), pose.yaw.sin());
        // Front first: where a forward path enters.
        const AT: [(f64, f64); 9] = [
            (1.0, 0.0),
            (1.0, 1.0),
            (1.0, -1.0),
            (0.0, 0.0),
            (0.0, 1.0),
            (0.0, -1.0),
            (-1.0, 0.0),
            (-1.0, 1.0),
            (-1.0, -1.0),
        ];
        AT.iter().find_map(|&(a, b)| {
            let (dx, dy) = (a * half[0], b * half[1]);
            let (x, y) = (pose.x + dx * c - dy * s, pose.y + dx * s + dy * c);
            (!known.known_at(x, y)).then_some(Failure {
                kind: Verdict::Unknown,
                t,
                x,
                y,
                contact: None,
            })
        })
    }
}

/// A prediction that ends in ground the live map has not seen: `unknown`, `unmapped`.
fn unmapped_out(mut out: Prediction) -> Prediction {
    out.reason = Some(UnknownReason::Unmapped);
    out
}

/// Where to try to put the template robot: the terrain's start, its centre, then a grid.
fn candidate_spots(terrain: &Terrain) -> impl Iterator<Item = PlanarPose> + '_ {
    let b = terrain.bounds();
    let first = terrain.start.map(|[x, y, yaw]| PlanarPose { x, y, yaw });
    let c = terrain.center();
    let grid = (1..8).flat_map(move |j| {
        (1..8).map(move |i| PlanarPose {
            x: b[0] + (b[2] - b[0]) * i as f64 / 8.0,
            y: b[1] + (b[3] - b[1]) * j as f64 / 8.0,
            yaw: 0.0,
        })
    });
    first
        .into_iter()
        .chain(std::iter::once(PlanarPose {
            x: c[0],
            y: c[1],
            yaw: 0.0,
        }))
        .chain(grid)
}

pub mod ensemble;
mod monitor;
pub mod response;
mod samples;

pub use monitor::FailureMonitor;

#[cfg(test)]
mod tests;
