//! Whether a calibration helped, and when it did not, what the model misses (issue 47,
//! item 3): a robot the model cannot express gets a description no better than the base,
//! and the report says so instead of exiting as if it had fitted.

use super::rollout::{Rollout, RolloutError};
use super::BeforeAfter;
use crate::geom::wrap_angle;
use serde::Serialize;

/// The least improvement of the held-out 3 s median error that counts as a fit.
pub const IMPROVED: f64 = 0.20;

/// How much of the commanded yaw the robot and the model made on point turns (rollouts
/// whose every command turns on the spot, `|v| <= 0.05 m/s` and `|w| >= 0.3 rad/s` one way).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TurnResponse {
    /// Point-turn rollouts counted.
    pub n: usize,
    /// The robot's yaw over the horizon as a share of the commanded yaw.
    pub robot: f64,
    /// The model's (the fitted description's), likewise.
    pub model: f64,
}

/// The commanded yaw over `[0, horizon]` under a zero-order hold of `commands`, if each of
/// them is a point turn the same way.
fn point_turn_yaw(commands: &[(f64, crate::geom::Twist)], horizon: f64) -> Option<f64> {
    let mut yaw = 0.0;
    let mut sign = 0.0;
    for (k, (t, c)) in commands.iter().enumerate() {
        if *t >= horizon {
            break;
        }
        if c.v.abs() > 0.05 || c.w.abs() < 0.3 || (sign != 0.0 && c.w.signum() != sign) {
            return None;
        }
        sign = c.w.signum();
        let until = commands.get(k + 1).map_or(horizon, |n| n.0.min(horizon));
        yaw += c.w * (until - t.max(0.0));
    }
    (sign != 0.0).then_some(yaw)
}

/// The robot's and the model's point turns, over the rollouts with an error (`errors` in
/// the rollouts' order) at the last of `horizons`; `None` with fewer than 3 of them.
pub fn point_turns(
    rollouts: &[Rollout],
    errors: &[Option<RolloutError>],
    horizons: &[f64],
) -> Option<TurnResponse> {
    let last = horizons.len().checked_sub(1)?;
    let (mut commanded, mut robot, mut model, mut n) = (0.0, 0.0, 0.0, 0);
    for (r, e) in rollouts.iter().zip(errors) {
        let (Some(e), Some(cmd)) = (e, point_turn_yaw(&r.commands, horizons[last])) else {
            continue;
        };
        // The targets' yaw is unwrapped along the drive, the start's wrapped: the first
        // horizon's turn (under pi) bridges them.
        let measured =
            wrap_angle(r.targets[0][2] - r.pose.yaw) + r.targets[last][2] - r.targets[0][2];
        let s = cmd.signum();
        commanded += cmd.abs();
        robot += s * measured;
        model += s * (measured + e.at[last][2]);
        n += 1;
    }
    (n >= 3).then(|| TurnResponse {
        n,
        robot: robot / commanded,
        model: model / commanded,
    })
}

/// Whether the fit improved the held-out 3 s median error by [`IMPROVED`] or more.
pub fn improved(held_out: &BeforeAfter) -> bool {
    let (b, a) = (held_out.before.median_3s_m, held_out.after.median_3s_m);
    a <= b * (1.0 - IMPROVED)
}

/// The warning of a fit that did not improve: by how much it did, and the behaviour the
/// model misses where the drives show it (point turns that the model makes far more or less
/// of than the robot).
pub fn not_improved(held_out: &BeforeAfter, turns: Option<&TurnResponse>) -> String {
    let (b, a) = (held_out.before.median_3s_m, held_out.after.median_3s_m);
    let gain = if b > 0.0 { 100.0 * (b - a) / b } else { 0.0 };
    let mut s = format!(
        "the fit improves the held-out 3 s error by {gain:.0} % ({:.1} -> {:.1} cm median), \
         less than {:.0} %: the model cannot express how this robot moves",
        100.0 * b,
        100.0 * a,
        100.0 * IMPROVED
    );
    if let Some(t) = turns.filter(|t| (t.model - t.robot).abs() > 0.15 * t.robot.abs().max(0.1)) {
        s.push_str(&format!(
            "; point turns reach {:.0} % of the commanded yaw rate, the fitted model {:.0} % \
             ({} turns)",
            100.0 * t.robot,
            100.0 * t.model,
            t.n
        ));
    }
    s
}
