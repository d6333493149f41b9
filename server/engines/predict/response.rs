//! How the robot responds to its commands, relative to the model: the gains online
//! adaptation learns (`serve --adapt`).
//!
//! A heavy skid-steer robot on grippy tracks turns at a fraction of the commanded yaw rate,
//! and the fraction depends on the command (a point turn fights all of the tracks' lateral
//! friction, a gentle arc little of it). The model's physics gets some of that right and
//! not all. [`Response`] holds, on a grid of commands (|v|, |w|), the factors by which the
//! model's told forward speed and yaw rate are scaled so that it moves as the robot was
//! seen to move; between grid points they are bilinear. Learning is multiplicative: each
//! observation compares the robot's motion with the *adapted* model's under the same
//! command and moves the nearby grid points' log-gains toward closing the gap, so the
//! gains converge to the point where the adapted model matches, whatever the model's own
//! non-linearity.
//!
//! Bounded: the gains lie in [`KV_MIN`]..=[`K_MAX`] and [`KW_MIN`]..=[`K_MAX`], and
//! the learner ([`crate::predict::Response::learn`]'s caller) never raises a gain past the
//! point where the adapted model makes all of the command: a robot cannot turn or drive
//! faster than its tracks would without slip, so the predictor is never taught to believe
//! it does.

use crate::geom::Twist;

/// Grid of commanded forward speeds (|v|, m/s).
pub const V_NODES: [f64; 4] = [0.0, 0.25, 0.5, 1.0];
/// Grid of commanded yaw rates (|w|, rad/s).
pub const W_NODES: [f64; 4] = [0.0, 0.4, 0.8, 1.6];
/// The least forward gain: a robot that makes less of its command than this is pinned or
/// stuck, which is no property of its tracks to learn.
pub const KV_MIN: f64 = 0.5;
/// The least yaw gain.
pub const KW_MIN: f64 = 0.1;
/// The most either gain goes to: a robot that makes more of its commands than the model
/// (it slips less) gets at most this much more.
pub const K_MAX: f64 = 1.5;

/// Log-gains on the command grid, `[v node][w node]`.
type Grid = [[f64; W_NODES.len()]; V_NODES.len()];

/// The learned response: gains on the model's told command, by command.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Response {
    log_kv: Grid,
    log_kw: Grid,
}

/// The cell of `x` on `nodes` and the weight of its upper node (clamped at the ends).
fn cell(nodes: &[f64], x: f64) -> (usize, f64) {
    // A command that is no number (never past the limits' checks) counts as none.
    let x = if x.is_finite() { x.abs() } else { 0.0 };
    let x = x.clamp(nodes[0], nodes[nodes.len() - 1]);
    let i = nodes
        .windows(2)
        .position(|w| x <= w[1])
        .unwrap_or(nodes.len() - 2);
    (i, (x - nodes[i]) / (nodes[i + 1] - nodes[i]))
}

/// The four grid points around `cmd` and their bilinear weights.
fn around(cmd: Twist) -> [((usize, usize), f64); 4] {
    let (i, a) = cell(&V_NODES, cmd.v);
    let (j, b) = cell(&W_NODES, cmd.w);
    [
        ((i, j), (1.0 - a) * (1.0 - b)),
        ((i + 1, j), a * (1.0 - b)),
        ((i, j + 1), (1.0 - a) * b),
        ((i + 1, j + 1), a * b),
    ]
}

fn at(grid: &Grid, cmd: Twist) -> f64 {
    around(cmd)
        .iter()
        .map(|&((i, j), wt)| wt * grid[i][j])
        .sum::<f64>()
}

impl Response {
    /// No adaptation: the model as it is.
    pub fn identity() -> Response {
        Response::default()
    }

    /// Whether nothing was learnt: every gain 1.
    pub fn is_identity(&self) -> bool {
        *self == Response::default()
    }

    /// The (forward, yaw) gains at `cmd`.
    pub fn gains(&self, cmd: Twist) -> (f64, f64) {
        (at(&self.log_kv, cmd).exp(), at(&self.log_kw, cmd).exp())
    }

    /// What the model is told for the robot to be told `cmd`.
    pub fn apply(&self, cmd: Twist) -> Twist {
        if self.is_identity() {
            return cmd;
        }
        let (kv, kw) = self.gains(cmd);
        Twist::new(kv * cmd.v, kw * cmd.w)
    }

    /// Learns from one observation under `cmd`: the robot moved `ratio_v` times as far and
    /// turned `ratio_w` times as much as the adapted model did (either unknown: `None`).
    /// `rate` (0..=1) is how far the gains move toward closing the gap.
    pub fn learn(&mut self, cmd: Twist, ratio_v: Option<f64>, ratio_w: Option<f64>, rate: f64) {
        let step = |grid: &mut Grid, ratio: f64, min: f64| {
            // One observation moves a gain by at most a factor of 2.
            let gap = ratio.max(1e-3).ln().clamp(-0.7, 0.7);
            for ((i, j), wt) in around(cmd) {
                grid[i][j] = (grid[i][j] + rate * wt * gap).clamp(min.ln(), K_MAX.ln());
            }
        };
        if let Some(r) = ratio_v {
            step(&mut self.log_kv, r, KV_MIN);
        }
        if let Some(r) = ratio_w {
            step(&mut self.log_kw, r, KW_MIN);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gains_are_bilinear_between_grid_points_and_held_beyond() {
        let mut r = Response::identity();
        assert_eq!(r.apply(Twist::new(0.3, 0.7)), Twist::new(0.3, 0.7));
        // Point turns at 0.8 rad/s learnt to a quarter.
        for _ in 0..100 {
            r.learn(Twist::new(0.0, 0.8), None, Some(0.5), 0.5);
        }
        let (kv, kw) = r.gains(Twist::new(0.0, 0.8));
        assert_eq!(kv, 1.0);
        assert!((kw - KW_MIN).abs() < 1e-9, "{kw}: bounded below");
        let mut r = Response::identity();
        r.learn(Twist::new(0.0, 0.8), None, Some(0.25), 1.0);
        let (_, kw) = r.gains(Twist::new(0.0, 0.8));
        assert!(
            (kw - (-0.7f64).exp()).abs() < 1e-9,
            "one step is at most a halving: {kw}"
        );
        // Halfway to the next v node: half the log-gain; the sign of the command does not
        // matter; beyond the grid the edge holds.
        let (_, half) = r.gains(Twist::new(-0.125, -0.8));
        assert!((half - (-0.35f64).exp()).abs() < 1e-9, "{half}");
        let (_, edge) = r.gains(Twist::new(0.0, 0.8));
        let (_, far) = r.gains(Twist::new(0.0, 0.8 + 1e-12));
        assert!((edge - far).abs() < 1e-9);
        assert_eq!(r.gains(Twist::new(0.0, 5.0)), r.gains(Twist::new(0.0, 1.6)));
    }

    #[test]
    fn the_gains_are_bounded() {
        let mut r = Response::identity();
        for _ in 0..50 {
            r.learn(Twist::new(0.3, 0.5), Some(3.0), Some(3.0), 0.5);
        }
        let (kv, kw) = r.gains(Twist::new(0.3, 0.5));
        assert!(
            (kv - K_MAX).abs() < 1e-9 && (kw - K_MAX).abs() < 1e-9,
            "{kv} {kw}"
        );
        for _ in 0..200 {
            r.learn(Twist::new(0.3, 0.5), Some(0.01), None, 0.5);
        }
        let (kv, kw) = r.gains(Twist::new(0.3, 0.5));
        assert!(
            (kv - KV_MIN).abs() < 1e-9 && (kw - K_MAX).abs() < 1e-9,
            "{kv} {kw}"
        );
    }

    #[test]
    fn noise_about_the_model_leaves_it_as_it_is() {
        // Ratios 30 % either side of 1, alternately: the gain stays about 1.
        let mut r = Response::identity();
        let cmd = Twist::new(0.0, 0.8);
        for k in 0..200 {
            let ratio = if k % 2 == 0 { 1.3 } else { 1.0 / 1.3 };
            r.learn(cmd, None, Some(ratio), 0.3);
        }
        let (_, kw) = r.gains(cmd);
        assert!((kw - 1.0).abs() < 0.05, "{kw}");
    }

    #[test]
    fn learning_converges_to_the_fixed_point_of_a_nonlinear_model() {
        // A model that turns as w^2 (for w in 0..1) and a robot that turns at 40 % of it at
        // 0.8 rad/s: the gain that makes the model match is sqrt(0.4).
        let model = |w: f64| w * w;
        let robot = 0.4 * model(0.8);
        let mut r = Response::identity();
        let cmd = Twist::new(0.0, 0.8);
        for _ in 0..40 {
            let told = r.apply(cmd);
            r.learn(cmd, None, Some(robot / model(told.w)), 0.3);
        }
        let (_, kw) = r.gains(cmd);
        assert!((kw - 0.4f64.sqrt()).abs() < 1e-3, "{kw}");
    }
}
