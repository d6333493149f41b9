//! Support vector machines with a radial basis kernel (seed 6.3.3), one versus rest, with
//! Platt-scaled probability-like scores.
//!
//! The binary solver is libsvm's SMO (Chang and Lin; working-set selection by second-order
//! information, Fan, Chen and Lin 2005, without shrinking), checked against scikit-learn's
//! `SVC` (which wraps libsvm) on a fixed data set in the tests. The scores are Platt's
//! sigmoid over the decision value, fitted to cross-validated decision values with Lin,
//! Lin and Weng's Newton method (2007), as libsvm does. No maintained Rust crate does all
//! of this and writes a model we can version ourselves: linfa-svm lacks one-versus-rest
//! scores and keeps its own serialisation.

mod smo;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use smo::smo;

/// Tunables of training.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SvmParams {
    /// Box constraint. Default 10.
    pub c: f64,
    /// RBF width `exp(-γ‖a-b‖²)`; `None` picks scikit-learn's "scale",
    /// `1 / (features · variance)`.
    pub gamma: Option<f64>,
    /// Stopping tolerance on the KKT gap. Default 1e-3 (libsvm's).
    pub tolerance: f64,
    /// Iteration cap per binary problem. Default 10 million.
    pub max_iterations: usize,
}

impl Default for SvmParams {
    fn default() -> Self {
        Self {
            c: 10.0,
            gamma: None,
            tolerance: 1e-3,
            max_iterations: 10_000_000,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SvmError {
    #[error("an SVM needs samples of at least two classes")]
    OneClass,
    #[error("sample {0} has the wrong number of features or is not finite")]
    BadSample(usize),
    #[error("C and gamma must be finite and > 0 (C {c}, gamma {gamma})")]
    BadParams { c: f64, gamma: f64 },
}

fn rbf(gamma: f64, a: &[f64], b: &[f64]) -> f64 {
    let d2: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    (-gamma * d2).exp()
}

/// The kernel matrix of the training samples.
struct Kernel {
    n: usize,
    k: Vec<f64>,
}

impl Kernel {
    fn new(x: &[Vec<f64>], gamma: f64) -> Self {
        let n = x.len();
        let mut k = vec![0.0; n * n];
        k.par_chunks_mut(n).enumerate().for_each(|(i, row)| {
            for (j, v) in row.iter_mut().enumerate() {
                *v = rbf(gamma, &x[i], &x[j]);
            }
        });
        Self { n, k }
    }

    fn at(&self, i: usize, j: usize) -> f64 {
        self.k[i * self.n + j]
    }
}

/// Platt's sigmoid `P(+1 | f) = 1 / (1 + exp(A·f + B))`, fitted by Lin, Lin and Weng's
/// Newton method with backtracking.
pub fn fit_sigmoid(dec: &[f64], positive: &[bool]) -> [f64; 2] {
    let prior1 = positive.iter().filter(|p| **p).count() as f64;
    let prior0 = dec.len() as f64 - prior1;
    let (hi, lo) = ((prior1 + 1.0) / (prior1 + 2.0), 1.0 / (prior0 + 2.0));
    let t: Vec<f64> = positive.iter().map(|p| if *p { hi } else { lo }).collect();
    let (mut a, mut b) = (0.0, ((prior0 + 1.0) / (prior1 + 1.0)).ln());
    let fval_of = |a: f64, b: f64| -> f64 {
        dec.iter()
            .zip(&t)
            .map(|(f, ti)| {
                let fapb = f * a + b;
                if fapb >= 0.0 {
                    ti * fapb + (1.0 + (-fapb).exp()).ln()
                } else {
                    (ti - 1.0) * fapb + (1.0 + fapb.exp()).ln()
                }
            })
            .sum()
    };
    let mut fval = fval_of(a, b);
    let sigma = 1e-12;
    for _ in 0..100 {
        let (mut h11, mut h22, mut h21, mut g1, mut g2) = (sigma, sigma, 0.0, 0.0, 0.0);
        for (f, ti) in dec.iter().zip(&t) {
            let fapb = f * a + b;
            let (p, q) = if fapb >= 0.0 {
                let e = (-fapb).exp();
                (e / (1.0 + e), 1.0 / (1.0 + e))
            } else {
                let e = fapb.exp();
                (1.0 / (1.0 + e), e / (1.0 + e))
            };
            let d2 = p * q;
            h11 += f * f * d2;
            h22 += d2;
            h21 += f * d2;
            let d1 = ti - p;
            g1 += f * d1;
            g2 += d1;
        }
        if g1.abs() < 1e-5 && g2.abs() < 1e-5 {
            break;
        }
        let det = h11 * h22 - h21 * h21;
        let da = -(h22 * g1 - h21 * g2) / det;
        let db = -(-h21 * g1 + h11 * g2) / det;
        let gd = g1 * da + g2 * db;
        let mut step = 1.0;
        let mut moved = false;
        while step >= 1e-10 {
            let (na, nb) = (a + step * da, b + step * db);
            let nf = fval_of(na, nb);
            if nf < fval + 1e-4 * step * gd {
                a = na;
                b = nb;
                fval = nf;
                moved = true;
                break;
            }
            step /= 2.0;
        }
        if !moved {
            break;
        }
    }
    [a, b]
}

fn sigmoid(ab: [f64; 2], f: f64) -> f64 {
    let fapb = ab[0] * f + ab[1];
    if fapb >= 0.0 {
        (-fapb).exp() / (1.0 + (-fapb).exp())
    } else {
        1.0 / (1.0 + fapb.exp())
    }
}

/// One class against the rest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BinaryModel {
    pub label: String,
    /// `y_i·α_i` for every support vector of the multi-class model (zero where this
    /// problem does not use it).
    pub coef: Vec<f64>,
    pub rho: f64,
    /// Platt's `[A, B]`.
    pub platt: [f64; 2],
}

/// A trained one-versus-rest RBF SVM: what a model file stores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Svm {
    pub gamma: f64,
    pub c: f64,
    /// Support vectors shared by the binary problems.
    pub support: Vec<Vec<f64>>,
    pub classes: Vec<BinaryModel>,
}

/// The default kernel width: 1 / (features · the variance of every feature value), or 1
/// if they are all the same.
fn default_gamma(x: &[Vec<f64>], d: usize) -> f64 {
    let all: Vec<f64> = x.iter().flatten().copied().collect();
    let m = all.iter().sum::<f64>() / all.len() as f64;
    let var = all.iter().map(|v| (v - m).powi(2)).sum::<f64>() / all.len() as f64;
    if var > 0.0 {
        1.0 / (d as f64 * var)
    } else {
        1.0
    }
}

/// Three folds for Platt's scaling, for `n` samples: contiguous thirds of each of the
/// `classes` classes' samples, so that overlapping windows of one drive rarely straddle
/// a fold.
fn folds_of(class: &[usize], classes: usize, n: usize) -> Vec<usize> {
    let mut fold = vec![0usize; n];
    for c in 0..classes {
        let members: Vec<usize> = (0..n).filter(|&i| class[i] == c).collect();
        for (r, &i) in members.iter().enumerate() {
            fold[i] = r * 3 / members.len().max(1);
        }
    }
    fold
}

/// Platt's `[A, B]` for class `c` against the rest (labels `y`, ±1), fitted on
/// cross-validated decision values over the folds `fold` (`[-1, 0]` if no fold gives
/// any).
fn platt_of(
    kernel: &Kernel,
    fold: &[usize],
    y: &[f64],
    class: &[usize],
    c: usize,
    params: &SvmParams,
) -> [f64; 2] {
    let n = fold.len();
    let sub = |idx: &[usize]| -> Vec<f64> { idx.iter().map(|&i| y[i]).collect() };
    // Cross-validated decision values for the sigmoid.
    let folds: Vec<(Vec<usize>, Vec<f64>)> = (0..3)
        .into_par_iter()
        .map(|f| {
            let train: Vec<usize> = (0..n).filter(|&i| fold[i] != f).collect();
            let held: Vec<usize> = (0..n).filter(|&i| fold[i] == f).collect();
            let yt = sub(&train);
            if !yt.iter().any(|v| *v > 0.0) || !yt.iter().any(|v| *v < 0.0) {
                return (held, Vec::new());
            }
            let dl = smo(
                kernel,
                &train,
                &yt,
                params.c,
                params.tolerance,
                params.max_iterations,
            );
            let dec = held
                .iter()
                .map(|&h| {
                    train
                        .iter()
                        .enumerate()
                        .map(|(a, &i)| yt[a] * dl.alpha[a] * kernel.at(i, h))
                        .sum::<f64>()
                        - dl.rho
                })
                .collect();
            (held, dec)
        })
        .collect();
    let (mut dec, mut pos) = (Vec::new(), Vec::new());
    for (held, d) in folds {
        if d.len() == held.len() {
            for (h, v) in held.iter().zip(d) {
                dec.push(v);
                pos.push(class[*h] == c);
            }
        }
    }
    if dec.is_empty() {
        [-1.0, 0.0]
    } else {
        fit_sigmoid(&dec, &pos)
    }
}

/// A prediction: the class with the highest score and every class's score (sum 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    pub class: usize,
    pub scores: Vec<f64>,
}

impl Svm {
    /// Trains one binary SVM per label in `labels` (sample `i` has class `class[i]`),
    /// calling `progress(done, total)` as the binary problems finish.
    pub fn train(
        x: &[Vec<f64>],
        class: &[usize],
        labels: &[String],
        params: &SvmParams,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<Svm, SvmError> {
        let n = x.len();
        let d = x.first().map_or(0, |r| r.len());
        if let Some(bad) = x
            .iter()
            .position(|r| r.len() != d || !r.iter().all(|v| v.is_finite()))
        {
            return Err(SvmError::BadSample(bad));
        }
        if labels.len() < 2 || (0..labels.len()).any(|c| !class.contains(&c)) {
            return Err(SvmError::OneClass);
        }
        let gamma = params.gamma.unwrap_or_else(|| default_gamma(x, d));
        if !(params.c.is_finite() && params.c > 0.0 && gamma.is_finite() && gamma > 0.0) {
            return Err(SvmError::BadParams { c: params.c, gamma });
        }
        let kernel = Kernel::new(x, gamma);
        let all: Vec<usize> = (0..n).collect();
        let fold = folds_of(class, labels.len(), n);
        let total = labels.len();
        let mut models = Vec::with_capacity(total);
        let mut used = vec![false; n];
        for (c, label) in labels.iter().enumerate() {
            let y: Vec<f64> = (0..n)
                .map(|i| if class[i] == c { 1.0 } else { -1.0 })
                .collect();
            let dual = smo(
                &kernel,
                &all,
                &y,
                params.c,
                params.tolerance,
                params.max_iterations,
            );
            let platt = platt_of(&kernel, &fold, &y, class, c, params);
            for (i, a) in dual.alpha.iter().enumerate() {
                if *a > 0.0 {
                    used[i] = true;
                }
            }
            models.push((label.clone(), dual, y, platt));
            progress(c + 1, total);
        }
        let sv: Vec<usize> = (0..n).filter(|&i| used[i]).collect();
        let classes = models
            .into_iter()
            .map(|(label, dual, y, platt)| BinaryModel {
                label,
                coef: sv.iter().map(|&i| y[i] * dual.alpha[i]).collect(),
                rho: dual.rho,
                platt,
            })
            .collect();
        Ok(Svm {
            gamma,
            c: params.c,
            support: sv.iter().map(|&i| x[i].clone()).collect(),
            classes,
        })
    }

    /// Number of features a sample must have.
    pub fn features(&self) -> usize {
        self.support.first().map_or(0, |s| s.len())
    }

    /// Every class's decision value for `x` (positive: that class), into `out`; the
    /// kernel row is computed once for all classes.
    pub fn decision_into(&self, x: &[f64], kernel_row: &mut Vec<f64>, out: &mut Vec<f64>) {
        kernel_row.clear();
        kernel_row.extend(self.support.iter().map(|s| rbf(self.gamma, s, x)));
        out.clear();
        out.extend(self.classes.iter().map(|m| {
            m.coef
                .iter()
                .zip(kernel_row.iter())
                .map(|(a, k)| a * k)
                .sum::<f64>()
                - m.rho
        }));
    }

    /// The class and the normalised Platt scores of `x`.
    pub fn predict(&self, x: &[f64]) -> Prediction {
        let (mut row, mut dec) = (Vec::new(), Vec::new());
        self.decision_into(x, &mut row, &mut dec);
        self.scores_of(&dec)
    }

    /// Scores from decision values.
    pub fn scores_of(&self, dec: &[f64]) -> Prediction {
        let p: Vec<f64> = self
            .classes
            .iter()
            .zip(dec)
            .map(|(m, f)| sigmoid(m.platt, *f).max(1e-9))
            .collect();
        let sum: f64 = p.iter().sum();
        let scores: Vec<f64> = p.iter().map(|v| v / sum).collect();
        let class = scores
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(i, _)| i);
        Prediction { class, scores }
    }

    /// Checks a model read from a file: consistent sizes and finite numbers.
    pub fn check(&self) -> Result<(), String> {
        let d = self.features();
        if self.classes.len() < 2 {
            return Err("an SVM needs at least two classes".into());
        }
        if !(self.gamma.is_finite() && self.gamma > 0.0) {
            return Err(format!("svm.gamma must be > 0, got {}", self.gamma));
        }
        if self.support.is_empty() || self.support.iter().any(|s| s.len() != d) {
            return Err("svm.support must be non-empty rows of equal length".into());
        }
        for m in &self.classes {
            if m.coef.len() != self.support.len() {
                return Err(format!(
                    "svm class {:?} has {} coefficients for {} support vectors",
                    m.label,
                    m.coef.len(),
                    self.support.len()
                ));
            }
        }
        let finite = self.support.iter().flatten().all(|v| v.is_finite())
            && self.classes.iter().all(|m| {
                m.rho.is_finite()
                    && m.platt.iter().all(|v| v.is_finite())
                    && m.coef.iter().all(|v| v.is_finite())
            });
        if !finite {
            return Err("svm holds a number that is not finite".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize)]
    struct Reference {
        x: Vec<Vec<f64>>,
        positive: Vec<bool>,
        at: Vec<Vec<f64>>,
        cases: Vec<Case>,
    }

    #[derive(Deserialize)]
    struct Case {
        c: f64,
        gamma: f64,
        decision: Vec<f64>,
    }

    /// One binary SVM trained on `x`, `y`; its decision values at `at`.
    fn binary_decision(
        x: &[Vec<f64>],
        y: &[bool],
        params: &SvmParams,
        gamma: f64,
        at: &[Vec<f64>],
    ) -> Vec<f64> {
        let kernel = Kernel::new(x, gamma);
        let idx: Vec<usize> = (0..x.len()).collect();
        let ys: Vec<f64> = y.iter().map(|p| if *p { 1.0 } else { -1.0 }).collect();
        let d = smo(
            &kernel,
            &idx,
            &ys,
            params.c,
            params.tolerance,
            params.max_iterations,
        );
        at.iter()
            .map(|p| {
                (0..x.len())
                    .map(|i| ys[i] * d.alpha[i] * rbf(gamma, &x[i], p))
                    .sum::<f64>()
                    - d.rho
            })
            .collect()
    }

    /// Our SMO against scikit-learn's SVC (libsvm) on the same fixed data set.
    #[test]
    fn binary_decision_values_match_scikit_learns_svc() {
        let r: Reference = serde_json::from_str(include_str!(
            "../../../../tests/fixtures/svm-reference.json"
        ))
        .unwrap();
        for case in &r.cases {
            let params = SvmParams {
                c: case.c,
                tolerance: 1e-6,
                ..SvmParams::default()
            };
            let got = binary_decision(&r.x, &r.positive, &params, case.gamma, &r.at);
            for (g, want) in got.iter().zip(&case.decision) {
                assert!(
                    (g - want).abs() < 1e-4 * (1.0 + want.abs()),
                    "C {} gamma {}: {g} vs scikit-learn {want}",
                    case.c,
                    case.gamma
                );
            }
        }
    }

    #[test]
    fn one_versus_rest_separates_three_blobs_with_calibrated_scores() {
        use rand::{rngs::StdRng, SeedableRng};
        use rand_distr::{Distribution, Normal};
        let mut rng = StdRng::seed_from_u64(9);
        let noise = Normal::new(0.0, 0.5).unwrap();
        let centres = [[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]];
        let (mut x, mut class) = (Vec::new(), Vec::new());
        for (c, m) in centres.iter().enumerate() {
            for _ in 0..60 {
                x.push(vec![
                    m[0] + noise.sample(&mut rng),
                    m[1] + noise.sample(&mut rng),
                ]);
                class.push(c);
            }
        }
        let labels: Vec<String> = ["a", "b", "c"].map(String::from).to_vec();
        let mut calls = Vec::new();
        let svm = Svm::train(&x, &class, &labels, &SvmParams::default(), |d, t| {
            calls.push((d, t))
        })
        .unwrap();
        assert_eq!(calls, [(1, 3), (2, 3), (3, 3)]);
        svm.check().unwrap();
        for (c, m) in centres.iter().enumerate() {
            let p = svm.predict(m);
            assert_eq!(p.class, c, "{p:?}");
            assert!((p.scores.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            assert!(p.scores[c] > 0.8, "{p:?}");
        }
        // Half way between two blobs the scores are split.
        let p = svm.predict(&[1.5, 0.0]);
        assert!(p.scores[0] > 0.2 && p.scores[1] > 0.2, "{p:?}");
        // The JSON form round-trips.
        let back: Svm = serde_json::from_str(&serde_json::to_string(&svm).unwrap()).unwrap();
        assert_eq!(back.predict(&[1.0, 2.0]), svm.predict(&[1.0, 2.0]));
        assert_eq!(
            Svm::train(
                &x,
                &vec![0; x.len()],
                &labels[..1],
                &SvmParams::default(),
                |_, _| {}
            ),
            Err(SvmError::OneClass)
        );
    }
}
