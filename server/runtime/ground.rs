//! The robot's motion over the ground, from its poses: what the track encoders cannot say.
//! Tracks that turn while the robot is pinned against a wall or dug into a trench read as
//! motion on the encoders; the poses say the robot is not moving.

use crate::geom::{wrap_angle, Pose, Twist};
use std::collections::VecDeque;

/// Motion over the last [`GroundMotion::WINDOW_S`] of poses.
#[derive(Debug, Clone, Default)]
pub struct GroundMotion {
    /// (robot clock, x, y, unwrapped yaw), oldest first.
    poses: VecDeque<(f64, f64, f64, f64)>,
}

impl GroundMotion {
    /// The window motion is measured over (s).
    pub const WINDOW_S: f64 = 1.0;

    /// A pose at robot time `t`; one not newer than the last is ignored.
    pub fn push(&mut self, t: f64, pose: &Pose) {
        let Some(&(t_last, _, _, yaw_last)) = self.poses.back() else {
            self.poses.push_back((t, pose.x, pose.y, pose.yaw));
            return;
        };
        if t <= t_last {
            return;
        }
        let yaw = yaw_last + wrap_angle(pose.yaw - yaw_last);
        self.poses.push_back((t, pose.x, pose.y, yaw));
        while self
            .poses
            .front()
            .is_some_and(|&(t0, ..)| t - t0 > Self::WINDOW_S)
        {
            self.poses.pop_front();
        }
    }

    /// Forgets the poses (the robot's pose jumped: a relocalisation is no motion).
    pub fn reset(&mut self) {
        self.poses.clear();
    }

    /// Speed over the ground along the mean heading (m/s, negative backwards) and turn
    /// rate (rad/s), once the poses span at least half the window.
    pub fn twist(&self) -> Option<Twist> {
        let (&(t0, x0, y0, yaw0), &(t1, x1, y1, yaw1)) = (self.poses.front()?, self.poses.back()?);
        let dt = t1 - t0;
        if dt < Self::WINDOW_S / 2.0 {
            return None;
        }
        let heading = (yaw0 + yaw1) / 2.0;
        let along = (x1 - x0) * heading.cos() + (y1 - y0) * heading.sin();
        Some(Twist::new(along / dt, (yaw1 - yaw0) / dt))
    }

    /// Whether the robot makes at least `ratio` of the progress `cmd` asks ([`moves_as_told`]).
    pub fn as_told(&self, cmd: Twist, ratio: f64) -> bool {
        self.twist().is_some_and(|g| moves_as_told(g, cmd, ratio))
    }
}

/// Whether ground motion `g` makes at least `ratio` of the progress `cmd` asks, the same
/// way round: of the turn rate for a turn, of the speed for a drive (both for both). With
/// the predictor's stuck ratio: the robot is, measurably, not stuck.
pub fn moves_as_told(g: Twist, cmd: Twist, ratio: f64) -> bool {
    let turning = cmd.w.abs() >= 0.1;
    let driving = cmd.v.abs() >= 0.05;
    (turning || driving)
        && (!turning || g.w * cmd.w.signum() >= ratio * cmd.w.abs())
        && (!driving || g.v * cmd.v.signum() >= ratio * cmd.v.abs())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drive(g: &mut GroundMotion, v: f64, w: f64, yaw0: f64) {
        let (mut x, mut y, mut yaw) = (1.0, 2.0, yaw0);
        for k in 0..=50 {
            let t = k as f64 * 0.02;
            g.push(
                t,
                &Pose {
                    x,
                    y,
                    yaw: wrap_angle(yaw),
                    ..Default::default()
                },
            );
            x += v * yaw.cos() * 0.02;
            y += v * yaw.sin() * 0.02;
            yaw += w * 0.02;
        }
    }

    #[test]
    fn ground_motion_is_measured_from_poses_across_the_seam() {
        let mut g = GroundMotion::default();
        assert_eq!(g.twist(), None, "nothing yet");
        drive(&mut g, 0.0, 0.9, 3.0);
        let t = g.twist().unwrap();
        assert!(t.v.abs() < 1e-9 && (t.w - 0.9).abs() < 1e-6, "{t:?}");
        assert!(g.as_told(Twist::new(0.0, 0.9), 0.5));
        assert!(!g.as_told(Twist::new(0.0, -0.9), 0.5), "the other way");
        let mut g = GroundMotion::default();
        drive(&mut g, -0.4, 0.0, 1.0);
        let t = g.twist().unwrap();
        assert!((t.v + 0.4).abs() < 1e-6, "backwards is negative: {t:?}");
        assert!(g.as_told(Twist::new(-0.4, 0.0), 0.5) && !g.as_told(Twist::new(0.4, 0.0), 0.5));
        // A turn at 40 % of the command: not stuck by a 25 % rule, not as told by a 50 % one.
        let mut g = GroundMotion::default();
        drive(&mut g, 0.0, 0.36, 0.0);
        assert!(g.as_told(Twist::new(0.0, 0.9), 0.25) && !g.as_told(Twist::new(0.0, 0.9), 0.5));
        // Pinned: tracks may turn, the poses do not move.
        let mut g = GroundMotion::default();
        drive(&mut g, 0.0, 0.0, 0.0);
        assert_eq!(g.twist(), Some(Twist::new(0.0, 0.0)));
        assert!(!g.as_told(Twist::new(0.5, 0.0), 0.25));
        g.reset();
        assert_eq!(g.twist(), None);
    }
}
