//! The low-level controller (seed 4.3.4 and 5.3.3): a hybrid automaton of behaviours that
//! drives the robot to a planar goal, the same in the planner's edge simulations and on the
//! robot.
//!
//! - **Go-to-goal**: a PD controller on the heading error, `e = θ* ⊖ θ` (Eq. 4.1),
//!   `ω = kp·e + kd·ė`, and the forward speed scaled by Eq. 4.2,
//!   `V = Vmax (1 − 2·atan(|ω|)/π)`, so the robot slows down before it turns.
//! - **Avoid-obstacle**: steer along the obstacle's boundary (on the side nearer the goal)
//!   and away from it once it is close.
//! - **At goal**: stop within `d_thresh` of the goal.
//!
//! Hard switches between go-to-goal and avoid-obstacle chatter (the Zeno behaviour the seed
//! warns of); as in its reference, a regularising behaviour fuses them: between
//! `avoid_near_m` and `avoid_far_m` from an obstacle the desired heading is a blend of both,
//! and at-goal has a hysteresis band, so no guard can be crossed back and forth in a step.
//!
//! Pure and synchronous: the caller passes the pose, the goal, what the range sensors see
//! and the time step.

pub mod follow;

use crate::geom::{wrap_angle, PlanarPose, Twist};
use crate::terrain::BoxObstacle;
use serde::Serialize;
use std::f64::consts::PI;

/// Tunables of the go-to-goal automaton.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoToGoalParams {
    /// Proportional gain on the heading error (1/s). Default 2.
    pub kp: f64,
    /// Derivative gain on the heading error (dimensionless). Default 0.1.
    pub kd: f64,
    /// `Vmax` of Eq. 4.2 (m/s). Default 0.4.
    pub v_max_mps: f64,
    /// Largest yaw rate the controller asks (rad/s). Default 1 (STORM's command limit).
    pub w_max_radps: f64,
    /// The goal counts as reached within this distance (m). Default 0.2 (the seed's).
    pub d_thresh_m: f64,
    /// Once at the goal, the robot moves again only beyond `d_thresh · release_factor`.
    /// Default 2.
    pub release_factor: f64,
    /// Obstacles closer than this (m, from the robot's outline) get pure avoid-obstacle.
    /// Default 0.05.
    pub avoid_near_m: f64,
    /// Obstacles farther than this (m) are ignored; in between the behaviours blend.
    /// Default 0.2 (less than the clearance left by a 0.5 m grid cell beside an obstacle,
    /// so the behaviour steers off what the plan did not foresee, not off every wall).
    pub avoid_far_m: f64,
}

impl Default for GoToGoalParams {
    fn default() -> Self {
        Self {
            kp: 2.0,
            kd: 0.1,
            v_max_mps: 0.4,
            w_max_radps: 1.0,
            d_thresh_m: 0.2,
            release_factor: 2.0,
            avoid_near_m: 0.05,
            avoid_far_m: 0.2,
        }
    }
}

/// The behaviour in force.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Behavior {
    GoToGoal,
    /// Go-to-goal and avoid-obstacle fused (the regularising node).
    Blended,
    AvoidObstacle,
    AtGoal,
}

/// What the robot's range sensors report: the nearest obstacle point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleReading {
    /// From the robot's outline to the obstacle (m).
    pub distance_m: f64,
    /// World direction from the robot's centre to the obstacle point (rad).
    pub bearing_rad: f64,
}

/// The nearest obstacle within `range_m` of the outline of a robot of half extents
/// `half_size_m` (length, width) at `pose`, ahead of or beside it (the seed's ultrasonic
/// ring sees front and sides; what is behind a robot driving forward does not steer it).
pub fn nearest_obstacle(
    obstacles: &[BoxObstacle],
    pose: PlanarPose,
    half_size_m: [f64; 2],
    range_m: f64,
) -> Option<ObstacleReading> {
    obstacles
        .iter()
        .filter_map(|o| {
            let (px, py) = o.closest_point(pose.x, pose.y);
            let (dx, dy) = (px - pose.x, py - pose.y);
            let bearing = dy.atan2(dx);
            let rel = wrap_angle(bearing - pose.yaw);
            if rel.abs() > PI / 2.0 + 0.3 {
                return None;
            }
            // From the centre to the outline along the bearing.
            let [hl, hw] = half_size_m;
            let extent = (hl / rel.cos().abs().max(1e-9)).min(hw / rel.sin().abs().max(1e-9));
            let distance = (dx.hypot(dy) - extent).max(0.0);
            (distance <= range_m).then_some(ObstacleReading {
                distance_m: distance,
                bearing_rad: bearing,
            })
        })
        .min_by(|a, b| a.distance_m.total_cmp(&b.distance_m))
}

/// The go-to-goal hybrid automaton. Keeps the previous heading error (for `ė`) and the
/// behaviour (for the hysteresis); [`reset`](Self::reset) it for a new goal.
#[derive(Debug, Clone)]
pub struct GoToGoal {
    params: GoToGoalParams,
    prev_error: Option<f64>,
    behavior: Behavior,
}

impl GoToGoal {
    pub fn new(params: GoToGoalParams) -> Self {
        Self {
            params,
            prev_error: None,
            behavior: Behavior::GoToGoal,
        }
    }

    pub fn params(&self) -> GoToGoalParams {
        self.params
    }

    pub fn behavior(&self) -> Behavior {
        self.behavior
    }

    /// Forget the derivative and the at-goal latch (a new goal or waypoint).
    pub fn reset(&mut self) {
        self.prev_error = None;
        self.behavior = Behavior::GoToGoal;
    }

    /// The command for one control period of `dt_s` at `pose`, toward `goal`.
    pub fn update(
        &mut self,
        pose: PlanarPose,
        goal: [f64; 2],
        obstacle: Option<ObstacleReading>,
        dt_s: f64,
    ) -> Twist {
        let p = self.params;
        let (dx, dy) = (goal[0] - pose.x, goal[1] - pose.y);
        let dist = dx.hypot(dy);
        let at_goal = if self.behavior == Behavior::AtGoal {
            dist <= p.d_thresh_m * p.release_factor
        } else {
            dist <= p.d_thresh_m
        };
        if at_goal {
            self.behavior = Behavior::AtGoal;
            self.prev_error = None;
            return Twist::ZERO;
        }
        let to_goal = dy.atan2(dx);
        // Regularisation: a blend weight that moves continuously from go-to-goal (0) to
        // avoid-obstacle (1) as the obstacle comes closer.
        let (heading, behavior) = match obstacle {
            Some(o) if o.distance_m < p.avoid_far_m => {
                let a = ((p.avoid_far_m - o.distance_m) / (p.avoid_far_m - p.avoid_near_m))
                    .clamp(0.0, 1.0);
                let a = a * a * (3.0 - 2.0 * a);
                // Along the obstacle, on the side the goal lies, and pushed off it when near.
                let away = o.bearing_rad + PI;
                let side = if wrap_angle(to_goal - o.bearing_rad) >= 0.0 {
                    PI / 2.0
                } else {
                    -PI / 2.0
                };
                let along = o.bearing_rad + side;
                let push = ((p.avoid_near_m - o.distance_m) / p.avoid_near_m).clamp(0.0, 1.0);
                let ao = (
                    along.cos() * (1.0 - push) + away.cos() * push,
                    along.sin() * (1.0 - push) + away.sin() * push,
                );
                let v = (
                    to_goal.cos() * (1.0 - a) + ao.0 * a,
                    to_goal.sin() * (1.0 - a) + ao.1 * a,
                );
                let behavior = if a >= 1.0 {
                    Behavior::AvoidObstacle
                } else {
                    Behavior::Blended
                };
                (v.1.atan2(v.0), behavior)
            }
            _ => (to_goal, Behavior::GoToGoal),
        };
        self.behavior = behavior;
        let e = wrap_angle(heading - pose.yaw);
        let de = match self.prev_error {
            Some(prev) if dt_s > 0.0 => wrap_angle(e - prev) / dt_s,
            _ => 0.0,
        };
        self.prev_error = Some(e);
        let w = p.kp * e + p.kd * de;
        // Eq. 4.2 on the unsaturated rate: a large heading error turns (nearly) in place.
        let v = p.v_max_mps * (1.0 - 2.0 * w.abs().atan() / PI);
        Twist::new(v, w.clamp(-p.w_max_radps, p.w_max_radps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn at(x: f64, y: f64, yaw: f64) -> PlanarPose {
        PlanarPose { x, y, yaw }
    }

    #[test]
    fn facing_the_goal_drives_straight_at_full_speed() {
        let mut c = GoToGoal::new(GoToGoalParams::default());
        let cmd = c.update(at(0.0, 0.0, 0.0), [2.0, 0.0], None, 0.02);
        assert!(
            (cmd.v - 0.4).abs() < 1e-12 && cmd.w.abs() < 1e-12,
            "{cmd:?}"
        );
        assert_eq!(c.behavior(), Behavior::GoToGoal);
    }

    #[test]
    fn a_goal_behind_turns_nearly_in_place_toward_it() {
        let mut c = GoToGoal::new(GoToGoalParams::default());
        // Goal behind and a little to the left: turn left, barely move.
        let cmd = c.update(at(0.0, 0.0, 0.0), [-2.0, 0.1], None, 0.02);
        assert!(cmd.w > 0.99, "{cmd:?}");
        assert!(cmd.v < 0.15 * 0.4, "Eq. 4.2 slows the robot: {cmd:?}");
        // Slightly to the right: turn right.
        let cmd = c.update(at(0.0, 0.0, 0.0), [-2.0, -0.1], None, 0.02);
        assert!(cmd.w < -0.99, "{cmd:?}");
    }

    #[test]
    fn velocity_scaling_follows_eq_4_2() {
        let p = GoToGoalParams {
            kd: 0.0,
            ..Default::default()
        };
        let mut c = GoToGoal::new(p);
        let e: f64 = 0.3;
        let cmd = c.update(at(0.0, 0.0, 0.0), [e.cos(), e.sin()], None, 0.02);
        let w = p.kp * e;
        assert!((cmd.w - w).abs() < 1e-9);
        assert!((cmd.v - p.v_max_mps * (1.0 - 2.0 * w.atan() / PI)).abs() < 1e-9);
    }

    #[test]
    fn derivative_term_damps_a_closing_error() {
        let p = GoToGoalParams::default();
        let mut c = GoToGoal::new(p);
        let a = c.update(at(0.0, 0.0, 0.0), [1.0, 0.5], None, 0.1);
        // The robot turned toward the goal: the error shrinks, ė < 0 damps ω below kp·e.
        let b = c.update(at(0.0, 0.0, 0.2), [1.0, 0.5], None, 0.1);
        let e_b = wrap_angle(0.5f64.atan2(1.0) - 0.2);
        assert!(b.w < p.kp * e_b && b.w > 0.0, "{a:?} {b:?}");
    }

    #[test]
    fn stops_at_goal_with_hysteresis() {
        let mut c = GoToGoal::new(GoToGoalParams::default());
        assert_eq!(
            c.update(at(0.0, 0.0, 0.0), [0.15, 0.0], None, 0.02),
            Twist::ZERO
        );
        assert_eq!(c.behavior(), Behavior::AtGoal);
        // Drifting to 0.3 m (inside 2 x d_thresh) does not restart it ...
        assert_eq!(
            c.update(at(-0.15, 0.0, 0.0), [0.15, 0.0], None, 0.02),
            Twist::ZERO
        );
        // ... beyond 0.4 m does.
        let cmd = c.update(at(-0.3, 0.0, 0.0), [0.15, 0.0], None, 0.02);
        assert!(cmd.v > 0.0 && c.behavior() == Behavior::GoToGoal);
    }

    #[test]
    fn an_obstacle_ahead_is_skirted_on_the_goal_side_and_blends_smoothly() {
        let p = GoToGoalParams::default();
        let wall = BoxObstacle {
            center: [1.0, 0.0, 0.25],
            size: [0.2, 2.0, 0.5],
            yaw: 0.0,
        };
        let pose = at(0.65, 0.0, 0.0);
        let seen = nearest_obstacle(&[wall], pose, [0.2, 0.15], 1.0).expect("wall ahead is seen");
        assert!((seen.distance_m - 0.05).abs() < 1e-9, "{seen:?}");
        // Beside the robot, the outline is its half width from the centre.
        let side = nearest_obstacle(&[wall], at(0.75, -0.5, FRAC_PI_2), [0.2, 0.15], 1.0)
            .expect("wall beside is seen");
        assert!((side.distance_m - 0.0).abs() < 1e-9, "{side:?}");
        let pose = at(0.75, 0.0, 0.0);
        let seen = nearest_obstacle(&[wall], pose, [0.05, 0.05], 1.0).unwrap();
        // Goal beyond the wall, a little to the left: avoid by turning left.
        let mut c = GoToGoal::new(p);
        let cmd = c.update(pose, [3.0, 0.3], Some(seen), 0.02);
        assert_eq!(c.behavior(), Behavior::Blended);
        assert!(cmd.w > 0.3, "{cmd:?}");
        // The commanded turn grows continuously as the wall comes closer (no jump at a guard).
        let mut last = 0.0;
        for k in 0..=40 {
            let d = p.avoid_far_m + 0.05 - k as f64 * 0.01;
            let r = ObstacleReading {
                distance_m: d.max(0.0),
                bearing_rad: 0.0,
            };
            let w = GoToGoal::new(p).update(pose, [3.0, 0.3], Some(r), 0.02).w;
            assert!(w >= last - 1e-9, "turn fell from {last} to {w} at {d:.2} m");
            assert!(
                w - last < 0.35,
                "turn jumped from {last} to {w} at {d:.2} m"
            );
            last = w;
        }
        // Behind the robot it is not seen.
        assert!(nearest_obstacle(&[wall], at(1.5, 0.0, 0.0), [0.2, 0.15], 1.0).is_none());
    }
}
