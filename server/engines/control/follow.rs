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
    /// Where the robot was at the first update: the first waypoint's way in.
    origin: Option<[f64; 2]>,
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
            origin: None,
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
        // Intermediate waypoints are passed within d_thresh, or once beyond them (across
        // the line square to the way in) within d_thresh · release_factor: a robot that
        // cannot turn tighter than the waypoint is near circles it otherwise. Several may
        // go at once.
        let origin = *self.origin.get_or_insert([pose.x, pose.y]);
        while self.next + 1 < self.waypoints.len() {
            let w = self.waypoints[self.next];
            let from = match self.next {
                0 => origin,
                k => self.waypoints[k - 1],
            };
            let (dx, dy) = (pose.x - w[0], pose.y - w[1]);
            let d = dx.hypot(dy);
            let beyond = dx * (w[0] - from[0]) + dy * (w[1] - from[1]) > 0.0;
            if d > p.d_thresh_m && !(beyond && d <= p.d_thresh_m * p.release_factor) {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64, y: f64, yaw: f64) -> PlanarPose {
        PlanarPose { x, y, yaw }
    }

    /// The follower heading for `waypoints` from the origin, after its first update there.
    fn from_origin(waypoints: Vec<[f64; 2]>) -> Follower {
        let mut f = Follower::new(waypoints, GoToGoalParams::default(), StuckParams::default());
        f.update(at(0.0, 0.0, 0.0), &[], [0.3, 0.2], 0.02);
        assert_eq!(f.next_index(), 0);
        f
    }

    #[test]
    fn a_waypoint_is_passed_within_the_threshold_or_once_beyond_it_nearby() {
        let wps = vec![[1.0, 0.0], [1.0, 2.0]];
        // Within d_thresh (0.2 m), from either side.
        let mut f = from_origin(wps.clone());
        let (_, e) = f.update(at(0.85, 0.1, 0.0), &[], [0.3, 0.2], 0.02);
        assert_eq!((e, f.next_index()), (FollowEvent::Waypoint(0), 1));
        // Beyond it (across the line square to the way in), 0.32 m off: passed, where the
        // robot circling it would never come within 0.2 m.
        let mut f = from_origin(wps.clone());
        let (_, e) = f.update(at(1.1, 0.3, 1.5), &[], [0.3, 0.2], 0.02);
        assert_eq!((e, f.next_index()), (FollowEvent::Waypoint(0), 1));
        // As far off but short of it: not yet.
        let mut f = from_origin(wps.clone());
        let (_, e) = f.update(at(0.9, 0.3, 1.5), &[], [0.3, 0.2], 0.02);
        assert_eq!((e, f.next_index()), (FollowEvent::Driving, 0));
        // Beyond it but farther than twice d_thresh (going round an obstacle wide): not yet.
        let mut f = from_origin(wps.clone());
        let (_, e) = f.update(at(1.3, 0.35, 1.5), &[], [0.3, 0.2], 0.02);
        assert_eq!((e, f.next_index()), (FollowEvent::Driving, 0));
        // The goal itself is only ever reached within d_thresh.
        let mut f = from_origin(vec![[1.0, 0.0]]);
        let (_, e) = f.update(at(1.1, 0.3, 1.5), &[], [0.3, 0.2], 0.02);
        assert_eq!(e, FollowEvent::Driving);
    }
}
