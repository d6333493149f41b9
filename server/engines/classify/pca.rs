//! Principal component analysis of weight vectors (seed 6.3.3): centre (and scale) the
//! training samples, take the eigenvectors of their covariance in decreasing order of
//! eigenvalue, keep the first `k`.

use nalgebra::{DMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

/// A fitted PCA: what a model file stores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pca {
    /// Per-feature mean and standard deviation of the training samples.
    pub mean: Vec<f64>,
    pub scale: Vec<f64>,
    /// The kept components, one unit row per component, strongest first.
    pub components: Vec<Vec<f64>>,
    /// Share of the (standardised) variance each kept component explains.
    pub explained: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PcaError {
    #[error("PCA needs at least 2 samples, got {0}")]
    TooFew(usize),
    #[error("sample {index} has {got} features, the first has {want}")]
    Ragged {
        index: usize,
        got: usize,
        want: usize,
    },
    #[error("sample {0} is not finite")]
    NotFinite(usize),
    #[error("asked for {asked} components of {features} features")]
    TooMany { asked: usize, features: usize },
}

impl Pca {
    /// Fits `k` components to `samples` (rows). Features are standardised first, so one
    /// measured in larger units does not dominate; a feature without variation keeps
    /// scale 1 (it contributes nothing).
    pub fn fit(samples: &[Vec<f64>], k: usize) -> Result<Pca, PcaError> {
        let n = samples.len();
        if n < 2 {
            return Err(PcaError::TooFew(n));
        }
        let d = samples[0].len();
        if k == 0 || k > d {
            return Err(PcaError::TooMany {
                asked: k,
                features: d,
            });
        }
        for (i, s) in samples.iter().enumerate() {
            if s.len() != d {
                return Err(PcaError::Ragged {
                    index: i,
                    got: s.len(),
                    want: d,
                });
            }
            if !s.iter().all(|v| v.is_finite()) {
                return Err(PcaError::NotFinite(i));
            }
        }
        let mean: Vec<f64> = (0..d)
            .map(|j| samples.iter().map(|s| s[j]).sum::<f64>() / n as f64)
            .collect();
        let scale: Vec<f64> = (0..d)
            .map(|j| {
                let var = samples
                    .iter()
                    .map(|s| (s[j] - mean[j]).powi(2))
                    .sum::<f64>()
                    / (n - 1) as f64;
                let sd = var.sqrt();
                if sd > 1e-12 {
                    sd
                } else {
                    1.0
                }
            })
            .collect();
        let mut cov = DMatrix::<f64>::zeros(d, d);
        for s in samples {
            let z: Vec<f64> = (0..d).map(|j| (s[j] - mean[j]) / scale[j]).collect();
            for a in 0..d {
                for b in 0..d {
                    cov[(a, b)] += z[a] * z[b];
                }
            }
        }
        cov /= (n - 1) as f64;
        let eig = SymmetricEigen::new(cov);
        let mut order: Vec<usize> = (0..d).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let total: f64 = eig
            .eigenvalues
            .iter()
            .map(|v| v.max(0.0))
            .sum::<f64>()
            .max(1e-300);
        let components = order[..k]
            .iter()
            .map(|&c| (0..d).map(|j| eig.eigenvectors[(j, c)]).collect())
            .collect();
        let explained = order[..k]
            .iter()
            .map(|&c| eig.eigenvalues[c].max(0.0) / total)
            .collect();
        Ok(Pca {
            mean,
            scale,
            components,
            explained,
        })
    }

    /// The sample's coordinates along the kept components.
    pub fn transform(&self, x: &[f64]) -> Vec<f64> {
        self.components
            .iter()
            .map(|c| {
                c.iter()
                    .enumerate()
                    .map(|(j, w)| {
                        w * (x.get(j).copied().unwrap_or(0.0) - self.mean[j]) / self.scale[j]
                    })
                    .sum()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_plane_a_cloud_lies_in() {
        // 5 features that are combinations of 2 hidden ones: two components explain it all.
        let samples: Vec<Vec<f64>> = (0..200)
            .map(|i| {
                let (a, b) = ((i as f64 * 0.37).sin(), (i as f64 * 0.11).cos());
                vec![a, b, a + b, 2.0 * a - b, 0.5 * b]
            })
            .collect();
        let p = Pca::fit(&samples, 3).unwrap();
        assert!(p.explained[0] + p.explained[1] > 0.999, "{:?}", p.explained);
        assert!(p.explained[2] < 1e-9);
        assert!(p.explained[0] >= p.explained[1]);
        // Components are orthonormal.
        let dot = |u: &[f64], v: &[f64]| u.iter().zip(v).map(|(a, b)| a * b).sum::<f64>();
        assert!((dot(&p.components[0], &p.components[0]) - 1.0).abs() < 1e-9);
        assert!(dot(&p.components[0], &p.components[1]).abs() < 1e-9);
        // The training mean maps to the origin.
        assert!(p.transform(&p.mean.clone()).iter().all(|v| v.abs() < 1e-12));
        assert_eq!(Pca::fit(&samples[..1], 2), Err(PcaError::TooFew(1)));
        assert!(matches!(
            Pca::fit(&samples, 6),
            Err(PcaError::TooMany { .. })
        ));
    }
}
