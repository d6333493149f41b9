//! The failure criteria of a prediction, step by step ([`FailureMonitor`]): tip-over,
//! collision, getting stuck, leaving the map; usable on any world (the evaluation applies
//! them to the simulated "reality" too).

use super::*;

/// Judges a robot's motion step by step: the failure criteria of a prediction, usable on any
/// world (the evaluation applies them to the simulated "reality" too).
pub struct FailureMonitor {
    params: PredictParams,
    cmd: Twist,
    bounds_ok: Box<dyn Fn(f64, f64) -> bool + Send>,
    lowest_z: f64,
    max_roll: f64,
    max_pitch: f64,
    /// Poses and unwrapped yaws over the last stuck window, oldest first.
    history: std::collections::VecDeque<(Pose, f64)>,
    window: usize,
    yaw_unwrapped: f64,
    last_yaw: f64,
    /// With a clearance: the obstacles the hull can hit (taller than its ground
    /// clearance), and the footprint's half extents.
    near: Vec<BoxObstacle>,
    half: [f64; 2],
    /// The footprint's gap to the nearest of `near` at the start, where that is inside the
    /// clearance: a robot that starts too close fails only by coming closer still, so that
    /// it may back or turn away (assist would otherwise hold it there for good).
    start_gap: Option<f64>,
}

impl FailureMonitor {
    /// `lowest_ground`: the terrain's lowest height (m; [`RobotWorld::lowest_ground`]).
    pub fn new(
        params: &PredictParams,
        terrain: &Terrain,
        lowest_ground: f64,
        robot: &RobotDescription,
        cmd: Twist,
        start: Pose,
    ) -> Self {
        let b = terrain.bounds();
        let window = ((params.stuck_window_s / params.dt_s).round() as usize).max(1);
        let mut history = std::collections::VecDeque::with_capacity(window + 2);
        history.push_back((start, start.yaw));
        let mut monitor = Self {
            params: *params,
            cmd,
            bounds_ok: Box::new(move |x, y| x >= b[0] && x <= b[2] && y >= b[1] && y <= b[3]),
            lowest_z: lowest_ground - 1.0,
            max_roll: robot.limits.max_roll_rad,
            max_pitch: robot.limits.max_pitch_rad,
            history,
            window,
            yaw_unwrapped: start.yaw,
            last_yaw: start.yaw,
            near: if params.clearance_m > 0.0 {
                let floor = robot.chassis.ground_clearance_m;
                terrain
                    .obstacles
                    .iter()
                    .filter(|o| o.center[2] + o.size[2] / 2.0 > floor)
                    .copied()
                    .collect()
            } else {
                Vec::new()
            },
            half: robot.chassis.half_extents(),
            start_gap: None,
        };
        // `gap` is only ever within the clearance.
        monitor.start_gap = monitor.gap(&start);
        monitor
    }

    /// The command judged from now on (a prediction that stops after a while).
    pub fn set_cmd(&mut self, cmd: Twist) {
        self.cmd = cmd;
    }

    /// Whether the footprint at `pose` is within the clearance of an obstacle (or, when it
    /// started within it, closer than it started, by more than a centimetre).
    fn too_close(&self, pose: &Pose) -> bool {
        match self.start_gap {
            Some(g0) => self.gap(pose).is_some_and(|g| g < g0 - 0.01),
            None => self.gap(pose).is_some(),
        }
    }

    /// The footprint's gap at `pose` to the nearest obstacle within the clearance, if any.
    fn gap(&self, pose: &Pose) -> Option<f64> {
        if self.near.is_empty() {
            return None;
        }
        let c = self.params.clearance_m;
        let reach = self.half[0].hypot(self.half[1]) + c;
        let at = PlanarPose {
            x: pose.x,
            y: pose.y,
            yaw: pose.yaw,
        };
        let corners = at.rectangle(self.half);
        self.near
            .iter()
            .filter(|o| {
                let r = reach + (o.size[0] / 2.0).hypot(o.size[1] / 2.0);
                (o.center[0] - pose.x).hypot(o.center[1] - pose.y) < r
            })
            .map(|o| o.gap(&corners))
            .filter(|g| *g < c)
            .reduce(f64::min)
    }

    /// Call once per step of `params.dt_s`, at time `t` after the start.
    /// `hull` is what the hull touches now ([`RobotWorld::hull_contact`]).
    pub fn check(&mut self, t: f64, pose: Pose, hull: Option<Contact>) -> Option<Failure> {
        self.yaw_unwrapped += wrap_angle(pose.yaw - self.last_yaw);
        self.last_yaw = pose.yaw;
        let fail = |kind, contact| {
            Some(Failure {
                kind,
                t,
                x: pose.x,
                y: pose.y,
                contact,
            })
        };
        let failure = if !(self.bounds_ok)(pose.x, pose.y) || pose.z < self.lowest_z {
            fail(Verdict::OffMap, None)
        } else if pose.roll.abs() > self.max_roll || pose.pitch.abs() > self.max_pitch {
            fail(Verdict::Tipover, None)
        } else if hull.is_some() {
            fail(Verdict::Collision, hull)
        } else if self.too_close(&pose) {
            fail(Verdict::Collision, Some(Contact::Near))
        } else if self.history.len() > self.window && {
            let (then, yaw_then) = self.history[0];
            is_stuck(
                &self.params,
                self.cmd,
                &then,
                &pose,
                yaw_then,
                self.yaw_unwrapped,
            )
        } {
            fail(Verdict::Stuck, None)
        } else {
            None
        };
        self.history.push_back((pose, self.yaw_unwrapped));
        if self.history.len() > self.window + 1 {
            self.history.pop_front();
        }
        failure
    }
}

/// Less than `stuck_ratio` of the commanded progress over the window: along the heading for
/// a driving command, in yaw for a turn in place.
fn is_stuck(
    p: &PredictParams,
    cmd: Twist,
    then: &Pose,
    now: &Pose,
    yaw_then: f64,
    yaw_now: f64,
) -> bool {
    let v = cmd.v.abs();
    if v >= p.min_judged_speed {
        let dir = cmd.v.signum();
        let heading = then.yaw;
        let moved = ((now.x - then.x) * heading.cos() + (now.y - then.y) * heading.sin()) * dir;
        // Progress over the ground, not counting what the slope takes (a climb is progress).
        return moved < p.stuck_ratio * v * p.stuck_window_s;
    }
    let w = cmd.w.abs();
    if w >= p.min_judged_speed {
        let turned = (yaw_now - yaw_then) * cmd.w.signum();
        return turned < p.stuck_ratio * w * p.stuck_window_s;
    }
    false
}
