//! Moving-window least squares of how the robot answers its commands (seed 6.3.2), in two
//! regressions:
//!
//! - [`Regression::Eq64`], the seed's Eq. 6.4 on absolute pose, one sample apart:
//!
//!   ```text
//!   x₊ = w11·x + w12·VΔt + w13·VΔt·cos θ + w14·VΔt·sin θ
//!   y₊ = w21·y + w22·VΔt + w23·VΔt·cos θ + w24·VΔt·sin θ
//!   θ₊ = w31·θ + w32·VΔt + w33·VΔt·cos θ + w34·VΔt·sin θ
//!        + w35·ωΔt + w36·ωΔt·cos θ + w37·ωΔt·sin θ
//!   ```
//!
//!   Kept as the baseline. With centimetre positioning noise it is badly conditioned: one
//!   sample's motion (6 mm at 0.3 m/s and 50 Hz) is smaller than the noise, the noisy pose
//!   is also a regressor (which biases its weight), and while the heading changes little
//!   over the window `VΔt`, `VΔt·cos θ` and `VΔt·sin θ` are nearly collinear, so the
//!   weights depend on the heading as much as on the ground.
//!
//! - [`Regression::Body`], the robust estimator: the same question (how far did the robot
//!   go, sideways and round, for the motion its tracks made) asked in the robot's own frame
//!   and over a lag of `lag_s` (1.5 s by default) instead of one sample, so the motion is
//!   large against the noise, the pose never appears as a regressor, and the weights do not
//!   depend on the heading:
//!
//!   ```text
//!   forward  = a1·∫V + a2·∫|ω|        (forward slip, and what turning costs it)
//!   sideways = b1·∫V + b2·∫Vω          (crabbing, and skidding out of a turn)
//!   Δθ       = c1·∫ω + c2·∫Vω          (turning slip in place, and on the move)
//!   ```
//!
//!   with the displacement over the lag rotated into the frame of the mean heading and the
//!   integrals taken over the same lag from the track encoders.
//!
//! Both are fitted over the last `window` samples (400 by default, the seed's) and updated
//! per sample without refitting from scratch: the normal equations of each output are kept
//! as running sums, the row leaving the window subtracted, the one entering added. θ is
//! unwrapped (a wrapped θ makes the regression fail, as the seed remarks). Each solve
//! normalises the regressors by their RMS over the window and adds a small ridge; a window
//! that does not excite every regressor (standing still, or never turning) is reported as
//! degenerate instead of producing garbage weights.

use super::data::Sample;
use crate::geom::wrap_angle;
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Which regression the window fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Regression {
    /// The seed's Eq. 6.4 on absolute pose (15 weights): the baseline.
    Eq64,
    /// Body-frame increments over a lag (6 weights): the robust estimator, the default.
    #[default]
    Body,
}

impl Regression {
    /// Names of the weights, in the order [`WindowEstimate::Weights`] gives them.
    pub fn names(self) -> &'static [&'static str] {
        match self {
            Regression::Eq64 => &[
                "w11", "w12", "w13", "w14", "w21", "w22", "w23", "w24", "w31", "w32", "w33", "w34",
                "w35", "w36", "w37",
            ],
            Regression::Body => &["a1", "a2", "b1", "b2", "c1", "c2"],
        }
    }

    /// Number of weights.
    pub fn weights(self) -> usize {
        self.names().len()
    }

    /// Regressors per output (x/forward, y/sideways, θ).
    fn dims(self) -> [usize; 3] {
        match self {
            Regression::Eq64 => [4, 4, 7],
            Regression::Body => [2, 2, 2],
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Regression::Eq64 => "eq64",
            Regression::Body => "body",
        }
    }
}

/// Tunables of the window estimator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindowParams {
    pub regression: Regression,
    /// Samples in the window. Default 400 (8 s at the robot's 50 Hz; the seed's 400 were
    /// 4 s at 100 Hz). Shorter windows name a new ground sooner but are fooled more by
    /// uneven ground (docs/terrain-classification.md).
    pub window: usize,
    /// Lag of the body regression (s). Default 1.5.
    pub lag_s: f64,
    /// Ridge on the normalised normal equations (relative). Default 1e-9.
    pub ridge: f64,
    /// A normalised normal matrix whose smallest Cholesky pivot is below this is
    /// degenerate (two regressors that move together). Default 1e-7.
    pub min_pivot: f64,
    /// Body regression: the excitation (RMS over the window of a regressor, m or rad per
    /// lag) at which the data and the prior weigh the same; a window whose travel and
    /// turning both stay below it is standing still (degenerate). Default 0.03.
    pub min_excitation: f64,
    /// Body regression: strength of the prior (the training windows' mean weights) that
    /// fills in what the window does not excite, e.g. turning while driving straight.
    /// 0 is plain least squares. Default 1.
    pub prior_strength: f64,
    /// A gap between samples longer than this restarts the window (s). Default 0.5.
    pub max_gap_s: f64,
    /// A jump of the position between two samples larger than this (a relocalisation, a
    /// reset robot) restarts the window (m). Default 0.5.
    pub max_jump_m: f64,
    /// Add the ground's unevenness over the window (see [`WindowedLs::ground`]) to the
    /// features, so that a model tells how the ground's shape changes the robot's answer
    /// from what its material does. Default true; a model file without the field (trained
    /// before it existed) has false.
    #[serde(default)]
    pub tilt: bool,
}

impl Default for WindowParams {
    fn default() -> Self {
        Self {
            regression: Regression::Body,
            window: 400,
            lag_s: 1.5,
            ridge: 1e-9,
            min_pivot: 1e-7,
            min_excitation: 0.03,
            prior_strength: 1.0,
            max_gap_s: 0.5,
            max_jump_m: 0.5,
            tilt: true,
        }
    }
}

impl WindowParams {
    /// The seed's estimator: Eq. 6.4, 400 samples, the weights alone.
    pub fn seed() -> Self {
        Self {
            regression: Regression::Eq64,
            window: 400,
            tilt: false,
            ..Self::default()
        }
    }

    /// Length of a window's feature vector: the weights, then the unevenness if `tilt`.
    pub fn features(&self) -> usize {
        self.regression.weights() + usize::from(self.tilt)
    }

    /// Checks the tunables, naming the first bad one.
    pub fn check(&self) -> Result<(), String> {
        if self.window < 20 {
            return Err(format!(
                "window must be at least 20 samples, got {}",
                self.window
            ));
        }
        for (name, v) in [
            ("lag_s", self.lag_s),
            ("max_gap_s", self.max_gap_s),
            ("max_jump_m", self.max_jump_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be a finite number > 0, got {v}"));
            }
        }
        for (name, v) in [
            ("ridge", self.ridge),
            ("min_pivot", self.min_pivot),
            ("min_excitation", self.min_excitation),
            ("prior_strength", self.prior_strength),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be a finite number >= 0, got {v}"));
            }
        }
        Ok(())
    }
}

/// The weights over the current window.
#[derive(Debug, Clone, PartialEq)]
pub enum WindowEstimate {
    /// Fewer than `window` samples yet.
    Filling { have: usize, need: usize },
    /// The window does not excite every regressor (e.g. the robot stood still); names the
    /// output whose fit is degenerate.
    Degenerate { output: &'static str },
    /// In [`Regression::names`] order.
    Weights(Vec<f64>),
}

const MAXK: usize = 7;
const OUTPUTS: [&str; 3] = ["x", "y", "theta"];

/// Running normal equations `Σ φφᵀ`, `Σ φ·y` of one output with `k` regressors.
#[derive(Debug, Clone)]
struct Normal {
    k: usize,
    g: SMatrix<f64, MAXK, MAXK>,
    b: SVector<f64, MAXK>,
}

impl Normal {
    fn new(k: usize) -> Self {
        Self {
            k,
            g: SMatrix::zeros(),
            b: SVector::zeros(),
        }
    }

    fn add(&mut self, phi: &[f64; MAXK], y: f64, sign: f64) {
        for i in 0..self.k {
            self.b[i] += sign * phi[i] * y;
            for j in 0..self.k {
                self.g[(i, j)] += sign * phi[i] * phi[j];
            }
        }
    }

    /// Solves with RMS normalisation and a ridge, or (with `prior`) as a Bayesian least
    /// squares that falls back on the prior weights where a regressor's RMS is small
    /// against `p.min_excitation`; `false` if degenerate.
    fn solve(&self, n: usize, p: &WindowParams, prior: Option<&[f64]>, out: &mut Vec<f64>) -> bool {
        let k = self.k;
        let mut scale = [0.0; MAXK];
        for (i, s) in scale.iter_mut().enumerate().take(k) {
            *s = (self.g[(i, i)] / n as f64).max(0.0).sqrt();
            if !s.is_finite() {
                return false;
            }
            match prior {
                Some(_) => *s = s.max(1e-3 * p.min_excitation).max(1e-12),
                None if *s <= 1e-12 => return false,
                None => {}
            }
        }
        let mut a = nalgebra::DMatrix::<f64>::zeros(k, k);
        let mut r = nalgebra::DVector::<f64>::zeros(k);
        for i in 0..k {
            r[i] = self.b[i] / (n as f64 * scale[i]);
            for j in 0..k {
                a[(i, j)] = self.g[(i, j)] / (n as f64 * scale[i] * scale[j]);
            }
            a[(i, i)] += p.ridge;
            if let Some(w0) = prior {
                // Λ = λ·s_ref²·I per sample, in normalised coordinates.
                let lam = p.prior_strength * (p.min_excitation / scale[i]).powi(2);
                a[(i, i)] += lam;
                r[i] += lam * w0[i] * scale[i];
            }
        }
        let Some(chol) = a.cholesky() else {
            return false;
        };
        let l = chol.l_dirty();
        if (0..k).any(|i| l[(i, i)] * l[(i, i)] < p.min_pivot) {
            return false;
        }
        let z = chol.solve(&r);
        out.extend((0..k).map(|i| z[i] / scale[i]));
        true
    }
}

/// The robot's up axis in the world frame (its x and y) at attitude `roll`, `pitch`, `yaw`
/// (z-y-x Euler angles, as the robot reports them).
fn up_axis(roll: f64, pitch: f64, yaw: f64) -> [f64; 2] {
    let (sr, cr) = roll.sin_cos();
    let (sp, _) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    [cy * sp * cr + sy * sr, sy * sp * cr - cy * sr]
}

/// `[roll, pitch]` of a robot at heading `yaw` resting on ground whose unit normal is
/// `normal`: the inverse of [`up_axis`] (tests set a tilt sensor's reading with it).
pub fn attitude_on(normal: [f64; 3], yaw: f64) -> [f64; 2] {
    let (s, c) = yaw.sin_cos();
    let m = [
        c * normal[0] + s * normal[1],
        -s * normal[0] + c * normal[1],
        normal[2],
    ];
    [-m[1].asin(), m[0].atan2(m[2])]
}

/// One row of the three regressions, and its squared travel and turning (`(∫|V|)²`,
/// `(∫|ω|)²` over the lag) for the standing-still test.
#[derive(Debug, Clone, Copy)]
struct Row {
    phi: [[f64; MAXK]; 3],
    y: [f64; 3],
    motion: [f64; 2],
    /// The robot's up axis in the world frame, x and y (zero on level ground), and the
    /// square of its change since the previous sample.
    up: [f64; 2],
    up_step2: f64,
}

/// A past sample of the body regression: pose with unwrapped θ and the running integrals
/// `∫V`, `∫ω`, `∫|ω|`, `∫Vω`, `∫|V|` up to it.
#[derive(Debug, Clone, Copy)]
struct Past {
    t: f64,
    x: f64,
    y: f64,
    th: f64,
    int: [f64; 5],
}

/// The online estimator. Feed it consecutive samples with [`push`](Self::push).
#[derive(Debug, Clone)]
pub struct WindowedLs {
    params: WindowParams,
    rows: VecDeque<Row>,
    normals: [Normal; 3],
    /// The previous sample (unwrapped θ), its raw θ and its measured v, ω.
    last: Option<(Past, f64, f64, f64)>,
    /// Body regression: samples back to one lag ago.
    history: VecDeque<Past>,
    /// Σ motion over the window.
    motion: [f64; 2],
    /// Σ up (x, y), Σ up² (x, y) and Σ of the squared change between samples over the
    /// window.
    up: [f64; 5],
    /// The previous sample's up axis.
    last_up: Option<[f64; 2]>,
    /// Prior weights (body regression), in [`Regression::names`] order.
    prior: Option<Vec<f64>>,
}

impl WindowedLs {
    pub fn new(params: WindowParams) -> Self {
        let d = params.regression.dims();
        Self {
            params,
            rows: VecDeque::with_capacity(params.window + 1),
            normals: [Normal::new(d[0]), Normal::new(d[1]), Normal::new(d[2])],
            last: None,
            history: VecDeque::new(),
            motion: [0.0; 2],
            up: [0.0; 5],
            last_up: None,
            prior: None,
        }
    }

    /// The estimator with prior weights for the body regression (see
    /// [`WindowParams::prior_strength`]); a prior of the wrong length is ignored.
    pub fn with_prior(params: WindowParams, prior: Option<Vec<f64>>) -> Self {
        let mut s = Self::new(params);
        s.prior = prior.filter(|p| {
            params.regression == Regression::Body
                && p.len() == params.regression.weights()
                && p.iter().all(|v| v.is_finite())
        });
        s
    }

    pub fn params(&self) -> &WindowParams {
        &self.params
    }

    /// Starts over (a gap in the data, a relocalisation).
    pub fn reset(&mut self) {
        *self = Self::with_prior(self.params, self.prior.take());
    }

    /// Rows in the window.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// A sample at time `t`: pose `(x, y, θ)` (θ may be wrapped) and the measured `v`, `ω`,
    /// on level ground. Non-finite samples are skipped; time going backwards or a gap
    /// restarts the window.
    pub fn push(&mut self, t: f64, x: f64, y: f64, theta: f64, v: f64, w: f64) {
        self.push_sample(&Sample {
            t,
            x,
            y,
            theta,
            v,
            omega: w,
            tilt: None,
        });
    }

    /// [`push`](Self::push) of a drive's sample, with the robot's attitude if it was
    /// measured (without it the ground counts as level).
    pub fn push_sample(&mut self, s: &Sample) {
        let Sample {
            t,
            x,
            y,
            theta,
            v,
            omega: w,
            tilt,
        } = *s;
        if ![t, x, y, theta, v, w].iter().all(|a| a.is_finite()) {
            return;
        }
        let up = match tilt {
            Some([roll, pitch]) if roll.is_finite() && pitch.is_finite() => {
                up_axis(roll, pitch, theta)
            }
            _ => [0.0; 2],
        };
        let up_step2 = self
            .last_up
            .map_or(0.0, |l| (up[0] - l[0]).powi(2) + (up[1] - l[1]).powi(2));
        let Some((prev, prev_raw, pv, pw)) = self.last else {
            let first = Past {
                t,
                x,
                y,
                th: theta,
                int: [0.0; 5],
            };
            self.last = Some((first, theta, v, w));
            self.history.push_back(first);
            return;
        };
        let dt = t - prev.t;
        let jump = (x - prev.x).hypot(y - prev.y);
        if dt <= 0.0 || dt > self.params.max_gap_s || jump > self.params.max_jump_m {
            self.reset();
            self.push_sample(s);
            return;
        }
        let th = prev.th + wrap_angle(theta - prev_raw);
        // Zero-order hold of the previous sample's measured motion, as in Eq. 6.4.
        let (vd, wd) = (pv * dt, pw * dt);
        let now = Past {
            t,
            x,
            y,
            th,
            int: [
                prev.int[0] + vd,
                prev.int[1] + wd,
                prev.int[2] + wd.abs(),
                prev.int[3] + pv * wd,
                prev.int[4] + vd.abs(),
            ],
        };
        self.last = Some((now, theta, v, w));
        self.last_up = Some(up);
        let row = match self.params.regression {
            Regression::Eq64 => {
                let (c, s) = (prev.th.cos(), prev.th.sin());
                let mut phi = [[0.0; MAXK]; 3];
                phi[0][..4].copy_from_slice(&[prev.x, vd, vd * c, vd * s]);
                phi[1][..4].copy_from_slice(&[prev.y, vd, vd * c, vd * s]);
                phi[2].copy_from_slice(&[prev.th, vd, vd * c, vd * s, wd, wd * c, wd * s]);
                Some(Row {
                    phi,
                    y: [x, y, th],
                    motion: [vd * vd, wd * wd],
                    up,
                    up_step2,
                })
            }
            Regression::Body => self.body_row(now, up, up_step2),
        };
        if let Some(row) = row {
            self.add(&row, 1.0);
            self.rows.push_back(row);
            if self.rows.len() > self.params.window {
                if let Some(old) = self.rows.pop_front() {
                    self.add(&old, -1.0);
                }
            }
        }
    }

    /// The body-frame row from the sample one lag before `now`, if the history reaches
    /// that far back.
    fn body_row(&mut self, now: Past, up: [f64; 2], up_step2: f64) -> Option<Row> {
        self.history.push_back(now);
        let lag = self.params.lag_s;
        // Keep the newest sample at least one lag old at the front.
        while self.history.len() > 2 && now.t - self.history[1].t >= lag - 1e-9 {
            self.history.pop_front();
        }
        let then = *self.history.front()?;
        if now.t - then.t < lag - 1e-9 {
            return None;
        }
        let (dx, dy) = (now.x - then.x, now.y - then.y);
        let m = 0.5 * (now.th + then.th);
        let (c, s) = (m.cos(), m.sin());
        let d: [f64; 5] = std::array::from_fn(|i| now.int[i] - then.int[i]);
        let [iv, iw, iaw, ivw, iav] = d;
        let mut phi = [[0.0; MAXK]; 3];
        phi[0][..2].copy_from_slice(&[iv, iaw]);
        phi[1][..2].copy_from_slice(&[iv, ivw]);
        phi[2][..2].copy_from_slice(&[iw, ivw]);
        Some(Row {
            phi,
            y: [dx * c + dy * s, -dx * s + dy * c, now.th - then.th],
            motion: [iav * iav, iaw * iaw],
            up,
            up_step2,
        })
    }

    fn add(&mut self, r: &Row, sign: f64) {
        for (o, n) in self.normals.iter_mut().enumerate() {
            n.add(&r.phi[o], r.y[o], sign);
        }
        self.motion[0] += sign * r.motion[0];
        self.motion[1] += sign * r.motion[1];
        for i in 0..2 {
            self.up[i] += sign * r.up[i];
            self.up[2 + i] += sign * r.up[i] * r.up[i];
        }
        self.up[4] += sign * r.up_step2;
    }

    /// The ground under the window: `[slope, unevenness]` (rad). The slope is the tilt of
    /// the robot's mean up axis in the world frame; the unevenness is the spread (RMS about
    /// its mean) of that axis, less the attitude sensor's noise. On any plane, sloped or
    /// level, the up axis stays put however the robot turns, so the unevenness is zero
    /// there; undulation of a few centimetres over a metre or two makes it one or two
    /// hundredths. The noise is told from the ground by its speed: between two samples the
    /// robot moves a centimetre, over which the ground's tilt hardly changes, so the
    /// squared change between samples is twice the noise's variance. Zero for an empty
    /// window or one of level samples.
    pub fn ground(&self) -> [f64; 2] {
        let n = self.rows.len() as f64;
        if n < 1.0 {
            return [0.0; 2];
        }
        let mean = [self.up[0] / n, self.up[1] / n];
        let spread2: f64 = (0..2)
            .map(|i| (self.up[2 + i] / n - mean[i] * mean[i]).max(0.0))
            .sum();
        let noise2 = 0.5 * self.up[4].max(0.0) / n;
        [
            mean[0].hypot(mean[1]).min(1.0).asin(),
            (spread2 - noise2).max(0.0).sqrt(),
        ]
    }

    /// The window's features: the weights, then (with `tilt`) the unevenness; or why there
    /// are none.
    pub fn features(&self) -> Result<Vec<f64>, WindowEstimate> {
        match self.estimate() {
            WindowEstimate::Weights(mut w) => {
                if self.params.tilt {
                    w.push(self.ground()[1]);
                }
                Ok(w)
            }
            other => Err(other),
        }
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
        let mut w = Vec::with_capacity(self.params.regression.weights());
        match (self.params.regression, self.prior.as_deref()) {
            (Regression::Body, Some(prior)) => {
                // Standing still: neither travel nor turning says anything.
                let s = self.params.min_excitation;
                let travel = (self.motion[0].max(0.0) / n as f64).sqrt();
                let turning = (self.motion[1].max(0.0) / n as f64).sqrt();
                if travel < s && turning < s {
                    return WindowEstimate::Degenerate { output: "all" };
                }
                let mut at = 0;
                for normal in &self.normals {
                    if !normal.solve(n, &self.params, Some(&prior[at..at + normal.k]), &mut w) {
                        return WindowEstimate::Degenerate { output: "all" };
                    }
                    at += normal.k;
                }
            }
            (regression, _) => {
                let min_rms = match regression {
                    Regression::Eq64 => 0.0,
                    Regression::Body => self.params.min_excitation,
                };
                for (o, normal) in self.normals.iter().enumerate() {
                    if !normal.solve(n, &self.params, None, &mut w)
                        || (0..normal.k).any(|i| (normal.g[(i, i)] / n as f64).sqrt() < min_rms)
                    {
                        return WindowEstimate::Degenerate { output: OUTPUTS[o] };
                    }
                }
            }
        }
        if w.iter().all(|v| v.is_finite()) {
            WindowEstimate::Weights(w)
        } else {
            WindowEstimate::Degenerate { output: "all" }
        }
    }
}

#[cfg(test)]
mod tests;
