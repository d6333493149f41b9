//! A jump in the robot's reported pose (a restarted driver, a relocalisation): an event,
//! and the estimators and auto mode start again.

use super::core::Core;
use super::types::PlanPhase;
pub use super::types::PoseJump;
use crate::sim::RobotSample;
use std::sync::Arc;
use std::time::Instant;

/// Farther than this between two samples, beyond what the robot could drive at its top
/// speed in between, is a jump.
pub const POSE_JUMP_M: f64 = 0.5;

/// Whether `next` is a jump from `prev`, and why: time going back, or a move farther than
/// [`POSE_JUMP_M`] plus what `max_speed_mps` covers in the time between.
pub fn pose_jump(prev: &RobotSample, next: &RobotSample, max_speed_mps: f64) -> Option<String> {
    let d = (next.pose.x - prev.pose.x).hypot(next.pose.y - prev.pose.y);
    let dt = next.t - prev.t;
    let far = d > POSE_JUMP_M + max_speed_mps.abs() * dt.max(0.0);
    match (far, dt < 0.0) {
        (false, false) => None,
        (true, false) => Some(format!(
            "the robot's pose jumped {d:.2} m in {dt:.2} s (an odometry reset or a relocalisation?)"
        )),
        (false, true) => Some(format!(
            "the robot's clock went back {:.2} s (a restarted robot driver?)",
            -dt
        )),
        (true, true) => Some(format!(
            "the robot's pose jumped {d:.2} m and its clock went back {:.2} s (a restarted robot driver?)",
            -dt
        )),
    }
}

impl Core {
    /// A new measurement that jumped from the last one is an event: logged, counted, and
    /// the estimators (slip EKF, terrain window, auto mode's clock) start again from it.
    pub(super) fn check_jump(&mut self, s: &RobotSample, now: Instant) {
        let Some((prev, _)) = self.latest else {
            return;
        };
        let Some(reason) = pose_jump(&prev, s, self.limits().max_linear_mps) else {
            return;
        };
        let distance_m = (s.pose.x - prev.pose.x).hypot(s.pose.y - prev.pose.y);
        tracing::warn!(
            from_x = prev.pose.x,
            from_y = prev.pose.y,
            to_x = s.pose.x,
            to_y = s.pose.y,
            "{reason}; the estimators start again"
        );
        self.pose_jumps += 1;
        self.estimation.reset();
        // Auto mode's plan was made from where the robot was said to be: following it
        // from the new pose could drive anywhere. Stop; the operator sets the goal again.
        if self.auto.active() {
            self.auto.fail(
                PlanPhase::Failed,
                format!("{reason}: auto mode stopped; set the goal again"),
                "check where the robot is on the map first",
            );
            self.arbiter.leave_auto();
        }
        self.pose_jump = Some(Arc::new(PoseJump {
            t: now.duration_since(self.started()).as_secs_f64(),
            from: [prev.pose.x, prev.pose.y],
            to: [s.pose.x, s.pose.y],
            distance_m,
            robot_t: [prev.t, s.t],
            reason,
        }));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t: f64, x: f64, y: f64) -> RobotSample {
        RobotSample::at_rest(t, x, y)
    }

    #[test]
    fn a_pose_jump_is_a_move_beyond_reach_or_time_going_back() {
        // 50 Hz at 1 m/s: 2 cm a sample, no jump.
        assert_eq!(
            pose_jump(&at(1.0, 0.0, 0.0), &at(1.02, 0.02, 0.0), 1.0),
            None
        );
        // A second without samples at top speed: 1 m is reachable, 11.6 m is not.
        assert_eq!(pose_jump(&at(1.0, 0.0, 0.0), &at(2.0, 1.2, 0.0), 1.0), None);
        let e = pose_jump(&at(1.0, 0.0, 0.0), &at(1.02, 11.6, 0.0), 1.0).unwrap();
        assert!(e.contains("jumped 11.60 m"), "{e}");
        let e = pose_jump(&at(30.0, 0.0, 0.0), &at(0.1, 0.0, 0.0), 1.0).unwrap();
        assert!(e.contains("clock went back 29.90 s"), "{e}");
        let e = pose_jump(&at(30.0, 0.0, 0.0), &at(0.1, 11.6, 0.0), 1.0).unwrap();
        assert!(e.contains("jumped 11.60 m and its clock went back"), "{e}");
    }
}
