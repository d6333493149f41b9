//! The waypoint follower: the go-to-goal automaton driven through a list of waypoints,
//! with a rule for when it is stuck. The server's auto mode and `tracksight drive` both run
//! it.

use super::{nearest_obstacle, Behavior, GoToGoal, GoToGoalParams};
use crate::geom::{PlanarPose, Twist};
use crate::terrain::BoxObstacle;

/// What one control period of the follower did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FollowEvent {
    Driving,
    /// Waypoint `index` was reached; the next one is now the target.
    Waypoint(usize),
    /// The last waypoint (the goal) was reached.
    Arrived,
    /// Less than `stuck_progress_m` closer to the waypoint in `stuck_window_s`.
    Stuck,
}

/// When a follower gives up on a waypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StuckParams {
    /// Default 8 s.
    pub window_s: f64,
    /// Default 0.1 m.
    pub progress_m: f64,
}

impl Default for StuckParams {
    fn default() -> Self {
        Self {
            window_s: 8.0,
            progress_m: 0.1,
        }
    }
}

/// Follows a list of waypoints with the go-to-goal automaton (the server's `auto` mode and
/// `tracksight drive` both run it).
#[derive(Debug, Clone)]
pub struct Follower {
    waypoints: Vec<[f64; 2]>,
    next: usize,
    controller: GoToGoal,
    stuck: StuckParams,
    elapsed_s: f64,
    /// (time, waypoint index, distance to it) over the last stuck window.
    progress: std::collections::VecDeque<(f64, usize, f64)>,
}

impl Follower {
    pub fn new(waypoints: Vec<[f64; 2]>, params: GoToGoalParams, stuck: StuckParams) -> Self {
        Self {
            waypoints,
            next: 0,
            controller: GoToGoal::new(params),
            stuck,
            elapsed_s: 0.0,
            progress: Default::default(),
        }
    }

    pub fn waypoints(&self) -> &[[f64; 2]] {
        &self.waypoints
    }

    /// Index of the waypoint being driven to.
    pub fn next_index(&self) -> usize {
        self.next
    }

    pub fn behavior(&self) -> Behavior {
        self.controller.behavior()
    }

    /// The command for this control period at `pose`.
    pub fn update(
        &mut self,
        pose: PlanarPose,
        obstacles: &[BoxObstacle],
        half_size_m: [f64; 2],
        dt_s: f64,
    ) -> (Twist, FollowEvent) {
        let p = self.controller.params();
        let mut event = FollowEvent::Driving;
        // Intermediate waypoints are passed within d_thresh; several may go at once.
        while self.next + 1 < self.waypoints.len() {
            let w = self.waypoints[self.next];
            if (w[0] - pose.x).hypot(w[1] - pose.y) > p.d_thresh_m {
                break;
            }
            event = FollowEvent::Waypoint(self.next);
            self.next += 1;
            self.controller.reset();
        }
        let Some(&target) = self.waypoints.get(self.next) else {
            return (Twist::ZERO, FollowEvent::Arrived);
        };
        let seen = nearest_obstacle(obstacles, pose, half_size_m, p.avoid_far_m);
        let cmd = self.controller.update(pose, target, seen, dt_s);
        if self.next + 1 == self.waypoints.len() && self.controller.behavior() == Behavior::AtGoal {
            return (Twist::ZERO, FollowEvent::Arrived);
        }
        self.elapsed_s += dt_s;
        let (t, d) = (
            self.elapsed_s,
            (target[0] - pose.x).hypot(target[1] - pose.y),
        );
        self.progress.push_back((t, self.next, d));
        while self
            .progress
            .front()
            .is_some_and(|&(t0, i0, _)| t - t0 > self.stuck.window_s || i0 != self.next)
        {
            self.progress.pop_front();
        }
        if let Some(&(t0, _, d0)) = self.progress.front() {
            if t - t0 >= self.stuck.window_s - 1e-6 - dt_s && d0 - d < self.stuck.progress_m {
                return (Twist::ZERO, FollowEvent::Stuck);
            }
        }
        (cmd, event)
    }
}
