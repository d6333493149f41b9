//! The binary solver: libsvm's SMO (Chang and Lin; working-set selection by second-order
//! information, Fan, Chen and Lin 2005, without shrinking).

use super::Kernel;

/// The dual solution of one binary problem over the samples `idx` with labels `y` (±1).
pub(super) struct Dual {
    pub(super) alpha: Vec<f64>,
    pub(super) rho: f64,
}

/// The smallest curvature SMO divides by.
const TAU: f64 = 1e-12;

/// libsvm's SMO over `idx` (indices into the kernel), labels `y[a]` for `idx[a]`.
pub(super) fn smo(
    kernel: &Kernel,
    idx: &[usize],
    y: &[f64],
    c: f64,
    eps: f64,
    max_iter: usize,
) -> Dual {
    let p = Binary { kernel, idx, y, c };
    let n = idx.len();
    let mut alpha = vec![0.0; n];
    let mut g = vec![-1.0; n];
    for _ in 0..max_iter {
        let Some((i, gmax)) = p.select_i(&alpha, &g) else {
            break;
        };
        let qii = p.q(i, i);
        let (gmax2, gj) = p.select_j(&alpha, &g, i, qii, gmax);
        if gmax + gmax2 < eps || gj == usize::MAX {
            break;
        }
        let j = gj;
        let (old_i, old_j) = (alpha[i], alpha[j]);
        p.move_pair(&mut alpha, &g, i, j, qii);
        let (di, dj) = (alpha[i] - old_i, alpha[j] - old_j);
        for (t, gt) in g.iter_mut().enumerate() {
            *gt += p.q(i, t) * di + p.q(j, t) * dj;
        }
    }
    let rho = p.rho(&alpha, &g);
    Dual { alpha, rho }
}

/// One binary problem as [`smo`] sees it: the samples `idx` (indices into the kernel),
/// their labels `y` (±1) and the bound `c` on every `alpha`.
struct Binary<'a> {
    kernel: &'a Kernel,
    idx: &'a [usize],
    y: &'a [f64],
    c: f64,
}

impl Binary<'_> {
    /// Entry `(a, b)` of the signed kernel matrix `Q`.
    fn q(&self, a: usize, b: usize) -> f64 {
        self.y[a] * self.y[b] * self.kernel.at(self.idx[a], self.idx[b])
    }

    /// Whether an `alpha` is at its upper bound `c`.
    fn upper(&self, a: f64) -> bool {
        a >= self.c
    }

    /// Whether an `alpha` is at its lower bound 0.
    fn lower(&self, a: f64) -> bool {
        a <= 0.0
    }

    /// Selects i: the most violating "up" index, and its violation (none if every index
    /// is at its bound).
    fn select_i(&self, alpha: &[f64], g: &[f64]) -> Option<(usize, f64)> {
        let y = self.y;
        let (mut gmax, mut gi) = (f64::NEG_INFINITY, usize::MAX);
        for t in 0..alpha.len() {
            let v = if y[t] > 0.0 {
                if self.upper(alpha[t]) {
                    continue;
                }
                -g[t]
            } else {
                if self.lower(alpha[t]) {
                    continue;
                }
                g[t]
            };
            if v >= gmax {
                gmax = v;
                gi = t;
            }
        }
        (gi != usize::MAX).then_some((gi, gmax))
    }

    /// Selects j for `i` (of violation `gmax`, `Q[i][i]` = `qii`) by the second-order
    /// gain: the largest "down" violation and j (`usize::MAX` if none gains).
    fn select_j(&self, alpha: &[f64], g: &[f64], i: usize, qii: f64, gmax: f64) -> (f64, usize) {
        let y = self.y;
        let (mut gmax2, mut gj, mut best) = (f64::NEG_INFINITY, usize::MAX, f64::INFINITY);
        for t in 0..alpha.len() {
            let (grad_diff, quad) = if y[t] > 0.0 {
                if self.lower(alpha[t]) {
                    continue;
                }
                gmax2 = gmax2.max(g[t]);
                (gmax + g[t], qii + self.q(t, t) - 2.0 * y[i] * self.q(i, t))
            } else {
                if self.upper(alpha[t]) {
                    continue;
                }
                gmax2 = gmax2.max(-g[t]);
                (gmax - g[t], qii + self.q(t, t) + 2.0 * y[i] * self.q(i, t))
            };
            if grad_diff > 0.0 {
                let obj = -(grad_diff * grad_diff) / if quad > 0.0 { quad } else { TAU };
                if obj <= best {
                    best = obj;
                    gj = t;
                }
            }
        }
        (gmax2, gj)
    }

    /// Moves `alpha[i]` and `alpha[j]` along the constraint to the best point within the
    /// bounds (`Q[i][i]` = `qii`).
    fn move_pair(&self, alpha: &mut [f64], g: &[f64], i: usize, j: usize, qii: f64) {
        let (y, c) = (self.y, self.c);
        let qij = self.q(i, j);
        let qjj = self.q(j, j);
        if y[i] != y[j] {
            let quad = (qii + qjj + 2.0 * qij).max(TAU);
            let delta = (-g[i] - g[j]) / quad;
            let diff = alpha[i] - alpha[j];
            alpha[i] += delta;
            alpha[j] += delta;
            if diff > 0.0 {
                if alpha[j] < 0.0 {
                    alpha[j] = 0.0;
                    alpha[i] = diff;
                }
            } else if alpha[i] < 0.0 {
                alpha[i] = 0.0;
                alpha[j] = -diff;
            }
            if diff > 0.0 {
                if alpha[i] > c {
                    alpha[i] = c;
                    alpha[j] = c - diff;
                }
            } else if alpha[j] > c {
                alpha[j] = c;
                alpha[i] = c + diff;
            }
        } else {
            let quad = (qii + qjj - 2.0 * qij).max(TAU);
            let delta = (g[i] - g[j]) / quad;
            let sum = alpha[i] + alpha[j];
            alpha[i] -= delta;
            alpha[j] += delta;
            if sum > c {
                if alpha[i] > c {
                    alpha[i] = c;
                    alpha[j] = sum - c;
                }
            } else if alpha[j] < 0.0 {
                alpha[j] = 0.0;
                alpha[i] = sum;
            }
            if sum > c {
                if alpha[j] > c {
                    alpha[j] = c;
                    alpha[i] = sum - c;
                }
            } else if alpha[i] < 0.0 {
                alpha[i] = 0.0;
                alpha[j] = sum;
            }
        }
    }

    /// rho: the mean over free vectors, else the middle of the feasible interval.
    fn rho(&self, alpha: &[f64], g: &[f64]) -> f64 {
        let y = self.y;
        let (mut ub, mut lb, mut sum, mut free) = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize);
        for t in 0..alpha.len() {
            let yg = y[t] * g[t];
            if self.upper(alpha[t]) {
                if y[t] < 0.0 {
                    ub = ub.min(yg);
                } else {
                    lb = lb.max(yg);
                }
            } else if self.lower(alpha[t]) {
                if y[t] > 0.0 {
                    ub = ub.min(yg);
                } else {
                    lb = lb.max(yg);
                }
            } else {
                free += 1;
                sum += yg;
            }
        }
        if free > 0 {
            sum / free as f64
        } else {
            (ub + lb) / 2.0
        }
    }
}
