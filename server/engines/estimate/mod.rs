//! Slip estimation and rejection (seed 5.3, Eq. 5.5 to 5.15): the augmented unicycle
//!
//! ```text
//! ẋ = α1·V·cos θ + β1,   ẏ = α2·V·sin θ + β2,   θ̇ = α3·ω + β3        (Eq. 5.5)
//! ```
//!
//! lumps slip into scale (α) and shift (β) parameters. [`SlipEkf`] estimates them online
//! with the seed's 15-state EKF (Eq. 5.7: pose, α, β and their rates), predicting from the
//! encoders' V and ω and correcting from the absolute pose. [`modify`] is the ADRC control
//! modification `U' = C⁺ A⁻¹ (C U − B)` (Eq. 5.15) that makes the robot behave like the
//! ideal model for whatever low-level controller produced `U`.
//!
//! Pure and synchronous: time comes in as `dt_s`.

use crate::geom::{wrap_angle, Twist};
use crate::robot::Limits;
use nalgebra::{SMatrix, SVector};

/// Number of EKF states: x, y, θ, α1..3, β1..3, α̇1..3, β̇1..3.
pub const N: usize = 15;

type Vec15 = SVector<f64, N>;
type Mat15 = SMatrix<f64, N, N>;

/// Tunables of the slip EKF. Defaults are the seed's (5.4, Eq. 5.16) where it gives them.
/// As JSON (`--ekf-config`), any subset of the fields by these names.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlipEkfParams {
    /// Variances of the input noise on V and ω (the seed's Q). Default 0.015 each.
    pub q_input: [f64; 2],
    /// Variances of the measured x, y (m²) and θ (rad²) (the seed's R). Default 0.001,
    /// 0.001, 0.00012.
    pub r: [f64; 3],
    /// Initial variance of the pose states. Default 0.01 (the seed's).
    pub s0_pose: f64,
    /// Initial variance of the augmented parameters. Default 1 (the seed's).
    pub s0_aug: f64,
    /// Initial variance of their rates (1/s²). Default 1e-4: the seed gives 1 for "the
    /// augmented parameters"; on their rates that lets any error be explained as a drift.
    pub s0_aug_rate: f64,
    /// Spectral density of a random walk on α and β (per s) and on their rates (per s³).
    /// The seed's Q acts on the inputs only, so nothing would let the parameters move once
    /// the filter is confident; these let them follow a change of ground. Defaults 1e-4
    /// and 1e-5.
    pub q_aug: f64,
    pub q_aug_rate: f64,
    /// The α and β rates decay with this time constant (s): the seed's Eq. 5.7 holds them
    /// constant (`f64::INFINITY`), which makes the estimates overshoot a change of ground
    /// and swing back; a few seconds damps that. Default 3.
    pub rate_decay_s: f64,
    /// A position innovation larger than this (m) is a jump (a relocalisation): the pose
    /// is reset to the measurement, the parameters kept. Default 0.5.
    pub jump_m: f64,
    /// Steps longer than this (s) are a gap in the data: the pose is reset at the next
    /// measurement instead of integrating across it. Default 0.25.
    pub max_dt_s: f64,
    /// The parameters are kept within these bounds (α) and magnitudes (β, rad/s or m/s).
    /// Defaults 0.05..3 and 1.
    pub alpha_range: [f64; 2],
    pub beta_max: f64,
}

impl Default for SlipEkfParams {
    fn default() -> Self {
        Self {
            q_input: [0.015, 0.015],
            r: [0.001, 0.001, 0.00012],
            s0_pose: 0.01,
            s0_aug: 1.0,
            s0_aug_rate: 1e-4,
            q_aug: 1e-4,
            q_aug_rate: 1e-5,
            rate_decay_s: 3.0,
            jump_m: 0.5,
            max_dt_s: 0.25,
            alpha_range: [0.05, 3.0],
            beta_max: 1.0,
        }
    }
}

impl SlipEkfParams {
    /// Refuses values the filter cannot run with, naming the field.
    pub fn check(&self) -> Result<(), String> {
        let positive = [
            ("q_input[0]", self.q_input[0]),
            ("q_input[1]", self.q_input[1]),
            ("r[0]", self.r[0]),
            ("r[1]", self.r[1]),
            ("r[2]", self.r[2]),
            ("s0_pose", self.s0_pose),
            ("s0_aug", self.s0_aug),
            ("rate_decay_s", self.rate_decay_s),
            ("jump_m", self.jump_m),
            ("max_dt_s", self.max_dt_s),
            ("beta_max", self.beta_max),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name}: expected a positive number, got {v}"));
            }
        }
        for (name, v) in [
            ("q_aug", self.q_aug),
            ("q_aug_rate", self.q_aug_rate),
            ("s0_aug_rate", self.s0_aug_rate),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name}: expected a number of 0 or more, got {v}"));
            }
        }
        let [lo, hi] = self.alpha_range;
        if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo < hi) {
            return Err(format!(
                "alpha_range: expected [low, high] with 0 < low < high, got [{lo}, {hi}]"
            ));
        }
        Ok(())
    }
}

/// The seed's 15-state EKF of the augmented unicycle.
#[derive(Debug, Clone)]
pub struct SlipEkf {
    params: SlipEkfParams,
    x: Vec15,
    s: Mat15,
    /// The pose must be taken from the next measurement (start, gap, jump).
    reset_pose: bool,
    /// Measurements and jumps seen, for diagnostics.
    pub corrections: u64,
    pub resets: u64,
}

impl SlipEkf {
    /// A filter at rest with the seed's initial values: α = 1, β = 0, rates 0.
    pub fn new(params: SlipEkfParams) -> Self {
        let mut x = Vec15::zeros();
        for i in 3..6 {
            x[i] = 1.0;
        }
        let mut s = Mat15::zeros();
        for i in 0..N {
            s[(i, i)] = match i {
                0..3 => params.s0_pose,
                3..9 => params.s0_aug,
                _ => params.s0_aug_rate,
            };
        }
        Self {
            params,
            x,
            s,
            reset_pose: true,
            corrections: 0,
            resets: 0,
        }
    }

    pub fn params(&self) -> SlipEkfParams {
        self.params
    }

    /// Estimated pose `[x, y, θ]`.
    pub fn pose(&self) -> [f64; 3] {
        [self.x[0], self.x[1], self.x[2]]
    }

    /// Estimated α1..3 (scale).
    pub fn alpha(&self) -> [f64; 3] {
        [self.x[3], self.x[4], self.x[5]]
    }

    /// Estimated β1..3 (shift: m/s, m/s, rad/s).
    pub fn beta(&self) -> [f64; 3] {
        [self.x[6], self.x[7], self.x[8]]
    }

    /// α and β for modifying the command `u` at heading `theta`: the filter's estimate
    /// where it is sure of what the correction changes, the nominal model (α = 1, β = 0)
    /// where it is not. Sure means: the standard deviation of the slipping robot's predicted
    /// rate, `α3·ω + β3` for the turn and `(α1 cos² θ + α2 sin² θ)·V + β1 cos θ + β2 sin θ`
    /// along the heading, is at most `max_rel` of the commanded rate (with a floor of
    /// 0.1 rad/s and 0.05 m/s). The individual parameters can stay uncertain while their
    /// effect is well known (α3 and β3 trade off while ω is steady); an estimate still
    /// wandering after a start or a reset never drives the correction.
    pub fn trusted_for(&self, u: Twist, theta: f64, max_rel: f64) -> ([f64; 3], [f64; 3]) {
        let (mut a, mut b) = (self.alpha(), self.beta());
        let var = |idx: &[usize], g: &[f64]| {
            let mut v = 0.0;
            for (i, &p) in idx.iter().enumerate() {
                for (j, &q) in idx.iter().enumerate() {
                    v += g[i] * self.s[(p, q)] * g[j];
                }
            }
            v.max(0.0)
        };
        let sd_w = var(&[5, 8], &[u.w, 1.0]).sqrt();
        if sd_w > max_rel * u.w.abs().max(0.1) {
            a[2] = 1.0;
            b[2] = 0.0;
        }
        let (c, s) = (theta.cos(), theta.sin());
        let sd_v = var(&[3, 4, 6, 7], &[u.v * c * c, u.v * s * s, c, s]).sqrt();
        if sd_v > max_rel * u.v.abs().max(0.05) {
            a[0] = 1.0;
            a[1] = 1.0;
            b[0] = 0.0;
            b[1] = 0.0;
        }
        (a, b)
    }

    /// Standard deviations of α and β.
    pub fn sigma(&self) -> [f64; 6] {
        std::array::from_fn(|i| self.s[(3 + i, 3 + i)].max(0.0).sqrt())
    }

    /// Prediction step (Eq. 5.7 to 5.9) over `dt_s` with the encoders' `v` (m/s), `w` (rad/s).
    pub fn predict(&mut self, v: f64, w: f64, dt_s: f64) {
        if !(v.is_finite() && w.is_finite() && dt_s.is_finite()) || dt_s <= 0.0 {
            return;
        }
        if dt_s > self.params.max_dt_s {
            // A gap: do not integrate a stale input across it.
            self.reset_pose = true;
            return;
        }
        let dt = dt_s;
        let th = self.x[2];
        let (c, sn) = (th.cos(), th.sin());
        let [a1, a2, a3] = self.alpha();
        let [b1, b2, b3] = self.beta();
        let mut g = Mat15::identity();
        // Pose rows.
        g[(0, 2)] = -a1 * v * sn * dt;
        g[(0, 3)] = v * c * dt;
        g[(0, 6)] = dt;
        g[(1, 2)] = a2 * v * c * dt;
        g[(1, 4)] = v * sn * dt;
        g[(1, 7)] = dt;
        g[(2, 5)] = w * dt;
        g[(2, 8)] = dt;
        // Parameters follow their rates.
        let keep = (-dt / self.params.rate_decay_s).exp();
        for i in 0..6 {
            g[(3 + i, 9 + i)] = dt;
            g[(9 + i, 9 + i)] = keep;
        }
        let mut xn = self.x;
        xn[0] += (a1 * v * c + b1) * dt;
        xn[1] += (a2 * v * sn + b2) * dt;
        xn[2] = wrap_angle(th + (a3 * w + b3) * dt);
        for i in 0..6 {
            xn[3 + i] += self.x[9 + i] * dt;
            xn[9 + i] *= keep;
        }
        // Input noise through V = ∂F/∂U, plus the parameter rates' random walk.
        let mut vu = SMatrix::<f64, N, 2>::zeros();
        vu[(0, 0)] = a1 * c * dt;
        vu[(1, 0)] = a2 * sn * dt;
        vu[(2, 1)] = a3 * dt;
        let q = SMatrix::<f64, 2, 2>::from_diagonal(&nalgebra::Vector2::new(
            self.params.q_input[0],
            self.params.q_input[1],
        ));
        let mut s = g * self.s * g.transpose() + vu * q * vu.transpose();
        for i in 3..9 {
            s[(i, i)] += self.params.q_aug * dt;
        }
        for i in 9..N {
            s[(i, i)] += self.params.q_aug_rate * dt;
        }
        self.x = xn;
        self.s = (s + s.transpose()) * 0.5;
        self.clamp();
    }

    /// Correction step (Eq. 5.10 to 5.12) with a measured pose `[x, y, θ]`.
    pub fn correct(&mut self, z: [f64; 3]) {
        if !z.iter().all(|v| v.is_finite()) {
            return;
        }
        self.corrections += 1;
        let jump = (z[0] - self.x[0]).hypot(z[1] - self.x[1]) > self.params.jump_m;
        if self.reset_pose || jump {
            if jump && !self.reset_pose {
                self.resets += 1;
            }
            self.x[0] = z[0];
            self.x[1] = z[1];
            self.x[2] = wrap_angle(z[2]);
            for i in 0..3 {
                for j in 0..N {
                    self.s[(i, j)] = 0.0;
                    self.s[(j, i)] = 0.0;
                }
                self.s[(i, i)] = self.params.r[i];
            }
            self.reset_pose = false;
            return;
        }
        let innovation = nalgebra::Vector3::new(
            z[0] - self.x[0],
            z[1] - self.x[1],
            wrap_angle(z[2] - self.x[2]),
        );
        let mut h = SMatrix::<f64, 3, N>::zeros();
        for i in 0..3 {
            h[(i, i)] = 1.0;
        }
        let r = SMatrix::<f64, 3, 3>::from_diagonal(&nalgebra::Vector3::from(self.params.r));
        let sy = h * self.s * h.transpose() + r;
        let Some(sy_inv) = sy.try_inverse() else {
            return;
        };
        let k = self.s * h.transpose() * sy_inv;
        let xn = self.x + k * innovation;
        if !xn.iter().all(|v| v.is_finite()) {
            return;
        }
        // Joseph form: stays symmetric and positive semi-definite.
        let ikh = Mat15::identity() - k * h;
        let s = ikh * self.s * ikh.transpose() + k * r * k.transpose();
        self.x = xn;
        self.x[2] = wrap_angle(self.x[2]);
        self.s = (s + s.transpose()) * 0.5;
        self.clamp();
    }

    fn clamp(&mut self) {
        let [lo, hi] = self.params.alpha_range;
        for i in 3..6 {
            self.x[i] = self.x[i].clamp(lo, hi);
        }
        let b = self.params.beta_max;
        for i in 6..9 {
            self.x[i] = self.x[i].clamp(-b, b);
        }
    }
}

/// Tunables of the control modification.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdrcParams {
    /// α below this is treated as this (a near-singular A). Default 0.3.
    pub min_alpha: f64,
    /// Corrections whose effect the filter is less sure of than this (relative standard
    /// deviation) are not made; see [`SlipEkf::trusted_for`]. Default 0.1.
    pub max_rel: f64,
}

impl Default for AdrcParams {
    fn default() -> Self {
        Self {
            min_alpha: 0.3,
            max_rel: 0.1,
        }
    }
}

/// The ADRC control modification `U' = C⁺ A⁻¹ (C U − B)` (Eq. 5.15) at heading `theta`.
///
/// With `C = [[cos θ, 0], [sin θ, 0], [0, 1]]`, `CᵀC = I`, so the Moore-Penrose inverse is
/// `C⁺ = Cᵀ` and the law reads `V' = cos θ (V cos θ − β1)/α1 + sin θ (V sin θ − β2)/α2`,
/// `ω' = (ω − β3)/α3`. The result is clamped to the robot's limits (a stop if not finite).
pub fn modify(
    u: Twist,
    theta: f64,
    alpha: [f64; 3],
    beta: [f64; 3],
    params: &AdrcParams,
    limits: &Limits,
) -> Twist {
    let a = alpha.map(|a| {
        if a.is_finite() {
            a.max(params.min_alpha)
        } else {
            1.0
        }
    });
    let b = beta.map(|b| if b.is_finite() { b } else { 0.0 });
    let (c, s) = (theta.cos(), theta.sin());
    let v = c * (u.v * c - b[0]) / a[0] + s * (u.v * s - b[1]) / a[1];
    let w = (u.w - b[2]) / a[2];
    limits.clamp(Twist::new(v, w)).unwrap_or(Twist::ZERO)
}

#[cfg(test)]
mod tests;
