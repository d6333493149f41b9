//! The trajectory's points, every sample period whatever the predictor's step: a step that
//! divides the period gives its own poses, else the poses between the two steps around a
//! sample time are interpolated ([`Pose::lerp`]).

use super::TrajectoryPoint;
use crate::geom::Pose;

/// The trajectory's sample times as a prediction steps past them.
pub(super) struct Samples {
    period_s: f64,
    /// The next sample time's index (the first, at 0, is the start).
    next: usize,
    /// The last step's time and pose.
    last: (f64, Pose),
}

impl Samples {
    /// Two times this close are the same sample (s): `k dt` and `i period` differ by a
    /// rounding where the step divides the period.
    const SAME_S: f64 = 1e-9;

    pub(super) fn new(period_s: f64, start: Pose) -> Self {
        Self {
            period_s,
            next: 1,
            last: (0.0, start),
        }
    }

    /// A step ended at `t` with `pose`: the points of every sample time since the last step,
    /// into `out`.
    pub(super) fn step(&mut self, t: f64, pose: Pose, out: &mut Vec<TrajectoryPoint>) {
        let (t0, pose0) = self.last;
        // No period (not a configuration anyone should use): a point at every step.
        if self.period_s.is_nan() || self.period_s <= 0.0 {
            out.push(TrajectoryPoint::at(t, pose));
            self.last = (t, pose);
            return;
        }
        loop {
            let s = self.next as f64 * self.period_s;
            if s > t + Self::SAME_S {
                break;
            }
            out.push(if (t - s).abs() <= Self::SAME_S {
                TrajectoryPoint::at(t, pose)
            } else {
                TrajectoryPoint::at(s, pose0.lerp(&pose, (s - t0) / (t - t0)))
            });
            self.next += 1;
        }
        self.last = (t, pose);
    }
}
