//! One planner edge checked in physics (seed 4.3.3, 4.3.5): put the robot at rest on the
//! source cell facing the neighbour, let the low-level controller drive it there on the
//! terrain, and report whether it arrived, how long it took and the effort it spent.

use super::EdgeParams;
use crate::control::{nearest_obstacle, GoToGoal, GoToGoalParams};
use crate::geom::{PlanarPose, Twist};
use crate::physics::RobotWorld;
use crate::predict::{FailureMonitor, PredictParams, Verdict};
use serde::Serialize;

/// What simulating an edge found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EdgeOutcome {
    pub feasible: bool,
    /// Simulated time to arrive (s); the time simulated when it did not.
    pub time_s: f64,
    /// Track travel the motors were commanded, mean of both sides (m).
    pub effort_m: f64,
    /// Why the robot did not arrive: tipover, collision, stuck (too slow or the time limit),
    /// off_map.
    pub failure: Option<Verdict>,
}

impl EdgeOutcome {
    /// An edge that could not be simulated (no world to simulate it in): infeasible,
    /// failure unknown.
    pub fn unsimulated() -> Self {
        EdgeOutcome {
            feasible: false,
            time_s: 0.0,
            effort_m: 0.0,
            failure: Some(Verdict::Unknown),
        }
    }
}

/// Simulates the closed loop from `from` to `to` in a clone of `template` (a world holding
/// the terrain around `from`). The controller's goal threshold is `params.arrive_m`.
pub fn simulate(
    template: &RobotWorld,
    from: [f64; 2],
    to: [f64; 2],
    params: &EdgeParams,
    controller: GoToGoalParams,
) -> EdgeOutcome {
    let mut world = template.clone();
    let robot = world.robot().clone();
    let (dx, dy) = (to[0] - from[0], to[1] - from[1]);
    let len = dx.hypot(dy);
    let fail = |kind, t| EdgeOutcome {
        feasible: false,
        time_s: t,
        effort_m: 0.0,
        failure: Some(kind),
    };
    let start = PlanarPose {
        x: from[0],
        y: from[1],
        yaw: dy.atan2(dx),
    };
    if let Err(e) = world.set_state(start, Twist::ZERO, [0.0; 2]) {
        return fail(Verdict::of_placement(&e), 0.0);
    }
    let dt = params.dt_s;
    let judge = PredictParams {
        dt_s: dt,
        ..PredictParams::default()
    };
    // A zero command: the monitor judges tip-over, collision and leaving the map; progress
    // is judged here against the controller's speed.
    let mut monitor = FailureMonitor::new(
        &judge,
        world.terrain(),
        world.lowest_ground(),
        &robot,
        Twist::ZERO,
        world.pose(),
    );
    let mut ctl = GoToGoal::new(GoToGoalParams {
        d_thresh_m: params.arrive_m,
        ..controller
    });
    let limit_s = params.time_factor * len / controller.v_max_mps;
    let steps = (limit_s / dt).ceil() as usize;
    let window = ((params.stuck_window_s / dt).round() as usize).max(1);
    let need = params.stuck_ratio * controller.v_max_mps * params.stuck_window_s;
    let mut dists = Vec::with_capacity(steps + 1);
    let mut effort_m = 0.0;
    let half_size = [robot.chassis.length_m / 2.0, robot.chassis.width_m / 2.0];
    for k in 0..=steps {
        let pose = world.pose();
        let at = PlanarPose {
            x: pose.x,
            y: pose.y,
            yaw: pose.yaw,
        };
        let d = (to[0] - at.x).hypot(to[1] - at.y);
        let t = k as f64 * dt;
        if d <= params.arrive_m {
            return EdgeOutcome {
                feasible: true,
                time_s: t,
                effort_m,
                failure: None,
            };
        }
        dists.push(d);
        if k >= window && dists[k - window] - d < need {
            return fail(Verdict::Stuck, t);
        }
        if k == steps {
            break;
        }
        let seen = nearest_obstacle(
            &world.terrain().obstacles,
            at,
            half_size,
            controller.avoid_far_m,
        );
        let cmd = robot
            .limits
            .clamp(ctl.update(at, to, seen, dt))
            .unwrap_or(Twist::ZERO);
        let [l, r] = robot.track_speeds(robot.track_rates(cmd));
        effort_m += (l.abs() + r.abs()) / 2.0 * dt;
        world.step(cmd);
        if let Some(f) = monitor.check(t + dt, world.pose(), world.hull_contact()) {
            return fail(f.kind, t + dt);
        }
    }
    fail(Verdict::Stuck, limit_s)
}
