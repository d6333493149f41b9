//! Moving-window least squares of the seed's Eq. 6.4:
//!
//! ```text
//! x₊ = w11·x + w12·VΔt + w13·VΔt·cos θ + w14·VΔt·sin θ
//! y₊ = w21·y + w22·VΔt + w23·VΔt·cos θ + w24·VΔt·sin θ
//! θ₊ = w31·θ + w32·VΔt + w33·VΔt·cos θ + w34·VΔt·sin θ
//!      + w35·ωΔt + w36·ωΔt·cos θ + w37·ωΔt·sin θ
//! ```
//!
//! fitted over the last `window` samples (400 by default, the seed's) and updated per
//! sample without refitting from scratch: the normal equations of each output are kept as
//! running sums, the sample leaving the window subtracted, the one entering added. θ is
//! unwrapped (the seed's remark: a wrapped θ makes the regression fail). Each solve
//! normalises the regressors by their RMS over the window and adds a small ridge, so a
//! window where the robot stands still (every motion regressor zero) is reported as
//! degenerate instead of producing garbage weights.

use crate::geom::wrap_angle;
use nalgebra::{DMatrix, DVector};
use std::collections::VecDeque;

/// Tunables of the window estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowParams {
    /// Samples in the window. Default 400 (4 s at 100 Hz, the seed's).
    pub window: usize,
    /// Ridge on the normalised normal equations (relative). Default 1e-9.
    pub ridge: f64,
    /// A normalised normal matrix whose smallest Cholesky pivot is below this is
    /// degenerate (a regressor without variation). Default 1e-7.
    pub min_pivot: f64,
}

impl Default for WindowParams {
    fn default() -> Self {
        Self {
            window: 400,
            ridge: 1e-9,
            min_pivot: 1e-7,
        }
    }
}

/// The weights of Eq. 6.4 over the current window.
#[derive(Debug, Clone, PartialEq)]
pub enum WindowEstimate {
    /// Fewer than `window` samples yet.
    Filling { have: usize, need: usize },
    /// The window does not excite every regressor (e.g. the robot stood still); names the
    /// output whose fit is degenerate.
    Degenerate { output: &'static str },
    /// `[w11..w14, w21..w24, w31..w37]`.
    Weights([f64; 15]),
}

const NX: usize = 4;
const NT: usize = 7;

/// Running normal equations `Σ φφᵀ`, `Σ φ·y` of one output.
#[derive(Debug, Clone)]
struct Normal {
    g: DMatrix<f64>,
    b: DVector<f64>,
}

impl Normal {
    fn new(k: usize) -> Self {
        Self {
            g: DMatrix::zeros(k, k),
            b: DVector::zeros(k),
        }
    }

    fn add(&mut self, phi: &[f64], y: f64, sign: f64) {
        let k = phi.len();
        for i in 0..k {
            self.b[i] += sign * phi[i] * y;
            for j in 0..k {
                self.g[(i, j)] += sign * phi[i] * phi[j];
            }
        }
    }

    /// Solves with RMS normalisation and a ridge; `None` if degenerate.
    fn solve(&self, n: usize, p: &WindowParams) -> Option<Vec<f64>> {
        let k = self.b.len();
        let scale: Vec<f64> = (0..k)
            .map(|i| (self.g[(i, i)] / n as f64).max(0.0).sqrt())
            .collect();
        if scale.iter().any(|s| !(s.is_finite() && *s > 1e-12)) {
            return None;
        }
        let mut a = DMatrix::zeros(k, k);
        let mut r = DVector::zeros(k);
        for i in 0..k {
            r[i] = self.b[i] / (n as f64 * scale[i]);
            for j in 0..k {
                a[(i, j)] = self.g[(i, j)] / (n as f64 * scale[i] * scale[j]);
            }
            a[(i, i)] += p.ridge;
        }
        let chol = a.clone().cholesky()?;
        let l = chol.l();
        if (0..k).any(|i| l[(i, i)] * l[(i, i)] < p.min_pivot) {
            return None;
        }
        let z = chol.solve(&r);
        Some((0..k).map(|i| z[i] / scale[i]).collect())
    }
}

/// One sample's regressors and outputs.
#[derive(Debug, Clone, Copy)]
struct Row {
    fx: [f64; NX],
    fy: [f64; NX],
    ft: [f64; NT],
    y: [f64; 3],
}

/// The online estimator. Feed it consecutive samples with [`push`](Self::push).
#[derive(Debug, Clone)]
pub struct WindowedLs {
    params: WindowParams,
    rows: VecDeque<Row>,
    nx: Normal,
    ny: Normal,
    nt: Normal,
    /// The previous sample: pose with unwrapped θ, and its command.
    last: Option<([f64; 3], f64, f64, f64)>,
    theta_unwrapped: f64,
    last_theta_raw: f64,
}

impl WindowedLs {
    pub fn new(params: WindowParams) -> Self {
        Self {
            params,
            rows: VecDeque::with_capacity(params.window + 1),
            nx: Normal::new(NX),
            ny: Normal::new(NX),
            nt: Normal::new(NT),
            last: None,
            theta_unwrapped: 0.0,
            last_theta_raw: 0.0,
        }
    }

    /// Starts over (a gap in the data, a relocalisation).
    pub fn reset(&mut self) {
        *self = Self::new(self.params);
    }

    /// Samples in the window.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// A sample at time `t`: pose `(x, y, θ)` (θ may be wrapped) and the measured `v`, `ω`.
    /// Non-finite samples are skipped; time going backwards restarts the window.
    pub fn push(&mut self, t: f64, x: f64, y: f64, theta: f64, v: f64, w: f64) {
        if ![t, x, y, theta, v, w].iter().all(|a| a.is_finite()) {
            return;
        }
        let th = match self.last {
            None => theta,
            Some(_) => self.theta_unwrapped + wrap_angle(theta - self.last_theta_raw),
        };
        self.last_theta_raw = theta;
        self.theta_unwrapped = th;
        if let Some((prev, pt, pv, pw)) = self.last {
            let dt = t - pt;
            if dt <= 0.0 {
                self.reset();
                self.last_theta_raw = theta;
                self.theta_unwrapped = theta;
                self.last = Some(([x, y, theta], t, v, w));
                return;
            }
            let (vd, wd) = (pv * dt, pw * dt);
            let (c, s) = (prev[2].cos(), prev[2].sin());
            let row = Row {
                fx: [prev[0], vd, vd * c, vd * s],
                fy: [prev[1], vd, vd * c, vd * s],
                ft: [prev[2], vd, vd * c, vd * s, wd, wd * c, wd * s],
                y: [x, y, th],
            };
            self.add(&row, 1.0);
            self.rows.push_back(row);
            if self.rows.len() > self.params.window {
                if let Some(old) = self.rows.pop_front() {
                    self.add(&old, -1.0);
                }
            }
        }
        self.last = Some(([x, y, th], t, v, w));
    }

    fn add(&mut self, r: &Row, sign: f64) {
        self.nx.add(&r.fx, r.y[0], sign);
        self.ny.add(&r.fy, r.y[1], sign);
        self.nt.add(&r.ft, r.y[2], sign);
    }

    /// The weights over the current window.
    pub fn estimate(&self) -> WindowEstimate {
        let n = self.rows.len();
        if n < self.params.window {
            return WindowEstimate::Filling {
                have: n,
                need: self.params.window,
            };
        }
        let p = &self.params;
        let Some(wx) = self.nx.solve(n, p) else {
            return WindowEstimate::Degenerate { output: "x" };
        };
        let Some(wy) = self.ny.solve(n, p) else {
            return WindowEstimate::Degenerate { output: "y" };
        };
        let Some(wt) = self.nt.solve(n, p) else {
            return WindowEstimate::Degenerate { output: "theta" };
        };
        let mut w = [0.0; 15];
        w[..4].copy_from_slice(&wx);
        w[4..8].copy_from_slice(&wy);
        w[8..].copy_from_slice(&wt);
        if w.iter().all(|v| v.is_finite()) {
            WindowEstimate::Weights(w)
        } else {
            WindowEstimate::Degenerate { output: "all" }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal as Gauss};

    /// Synthetic data from Eq. 6.4 itself with known weights and noise on the outputs.
    #[test]
    fn recovers_known_weights_from_noisy_eq_6_4_data() {
        let truth = [
            1.0, 0.05, 0.9, -0.08, // x
            1.0, -0.03, 0.06, 0.85, // y
            1.0, 0.02, 0.01, -0.02, 0.7, 0.03, -0.04, // theta
        ];
        let mut est = WindowedLs::new(WindowParams::default());
        let mut rng = StdRng::seed_from_u64(3);
        let noise = Gauss::new(0.0, 1e-5).unwrap();
        let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
        let dt = 0.01;
        for k in 0..1000 {
            let t = k as f64 * dt;
            // Operator-like commands: speed and turn rate both varying.
            let v = 0.3 + 0.2 * (0.9 * t).sin();
            let w = 0.8 * (0.5 * t).sin() + 0.3 * (2.1 * t).cos();
            est.push(t, x, y, wrap_angle(th), v, w);
            let (vd, wd, c, s) = (v * dt, w * dt, th.cos(), th.sin());
            let f = [vd, vd * c, vd * s];
            x = truth[0] * x
                + truth[1] * f[0]
                + truth[2] * f[1]
                + truth[3] * f[2]
                + noise.sample(&mut rng);
            y = truth[4] * y
                + truth[5] * f[0]
                + truth[6] * f[1]
                + truth[7] * f[2]
                + noise.sample(&mut rng);
            th = truth[8] * th
                + truth[9] * f[0]
                + truth[10] * f[1]
                + truth[11] * f[2]
                + truth[12] * wd
                + truth[13] * wd * c
                + truth[14] * wd * s
                + noise.sample(&mut rng);
        }
        let WindowEstimate::Weights(w) = est.estimate() else {
            panic!("{:?}", est.estimate());
        };
        for (i, (got, want)) in w.iter().zip(truth).enumerate() {
            assert!(
                (got - want).abs() < 0.05,
                "w[{i}] = {got}, want {want}: {w:?}"
            );
        }
    }

    #[test]
    fn standing_still_is_degenerate_and_a_short_window_is_filling() {
        let mut est = WindowedLs::new(WindowParams {
            window: 50,
            ..Default::default()
        });
        assert_eq!(
            est.estimate(),
            WindowEstimate::Filling { have: 0, need: 50 }
        );
        for k in 0..100 {
            est.push(k as f64 * 0.01, 1.0, 2.0, 0.3, 0.0, 0.0);
        }
        assert!(
            matches!(est.estimate(), WindowEstimate::Degenerate { .. }),
            "{:?}",
            est.estimate()
        );
        // Garbage and time going backwards do not poison it.
        est.push(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0);
        est.push(0.0, 1.0, 2.0, 0.3, 0.1, 0.0);
        assert_eq!(est.len(), 0);
    }
}
