//! The terrain model (seed Fig. 6.4): window weights -> standardised PCA -> one-versus-rest
//! RBF SVM, plus a familiarity test, trained from labelled drives and stored as a
//! versioned JSON file. Training is [`super::train`]; [`super::online`] runs the model one
//! sample at a time.

use super::pca::{Pca, PcaError};
pub use super::score::Score;
use super::svm::{Svm, SvmError};
use super::window::WindowParams;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `format` of a model file.
pub const FORMAT: &str = "tracksight-terrain-model";
/// `version` this build writes and reads.
pub const VERSION: u32 = 1;
/// The label reported for a weight pattern far from every known terrain, or a window on
/// ground steeper or more uneven than training drove on.
pub const UNFAMILIAR: &str = "unfamiliar";

/// The smallest ground limit a model learns (rad): level pads alone would otherwise make
/// the IMU's noise the limit.
pub(super) const MIN_GROUND_LIMIT: f64 = 0.02;

/// How far from the known terrains a window's components may lie before it is
/// unfamiliar: per class mean and spread in PCA space, and a threshold on the smallest
/// normalised distance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Familiarity {
    pub mean: Vec<Vec<f64>>,
    pub sd: Vec<Vec<f64>>,
    /// Distances above this are unfamiliar: `margin` times the training windows'
    /// `quantile` distance to their own class.
    pub threshold: f64,
    /// `[slope, unevenness]` (rad, see [`WindowedLs::ground`]) beyond which the ground is
    /// unlike any training drove on: the most of each over the training windows.
    /// `None` for a model trained without attitude.
    #[serde(default)]
    pub ground: Option<[f64; 2]>,
}

impl Familiarity {
    /// RMS over components of `(z - mean) / sd` to the nearest class (of those `only`
    /// allows).
    pub fn distance(&self, z: &[f64], only: Option<&[bool]>) -> f64 {
        self.mean
            .iter()
            .zip(&self.sd)
            .enumerate()
            .filter(|(c, _)| only.is_none_or(|o| o[*c]))
            .map(|(_, (m, s))| Self::to_class(z, m, s))
            .fold(f64::INFINITY, f64::min)
    }

    pub(super) fn to_class(z: &[f64], m: &[f64], s: &[f64]) -> f64 {
        let d2: f64 = z
            .iter()
            .zip(m.iter().zip(s))
            .map(|(v, (m, s))| ((v - m) / s).powi(2))
            .sum();
        (d2 / z.len().max(1) as f64).sqrt()
    }
}

/// What training saw and scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingInfo {
    pub files: Vec<String>,
    /// Training windows per class.
    pub windows: BTreeMap<String, usize>,
    pub train_accuracy: f64,
    /// Per-sample accuracy on the held-out last quarter of every drive (a fresh window
    /// there, so no training sample is in it).
    pub test_accuracy: f64,
}

/// A trained terrain model: what `terrain train` writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TerrainModel {
    pub format: String,
    pub version: u32,
    pub classes: Vec<String>,
    pub window: WindowParams,
    /// Prior weights of the body regression: the mean over the training windows.
    pub prior: Option<Vec<f64>>,
    pub pca: Pca,
    pub svm: Svm,
    pub familiarity: Familiarity,
    /// Groups of terrains the robot's motion does not tell apart (see
    /// [`super::train::TrainParams::alike_share`]): a label in one is named with the others.
    #[serde(default)]
    pub alike: Vec<Vec<String>>,
    pub training: TrainingInfo,
}

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{0} has no label column: training needs labelled drives (t,x,y,theta,v,omega,label)")]
    Unlabelled(String),
    #[error("training needs at least two terrain labels, got {0:?}")]
    OneClass(Vec<String>),
    #[error("no usable windows for {0:?}: drives too short for the {1}-sample window, or the robot hardly moved or turned")]
    NoWindows(Vec<String>, usize),
    #[error("bad window parameters: {0}")]
    Window(String),
    #[error(transparent)]
    Pca(#[from] PcaError),
    #[error(transparent)]
    Svm(#[from] SvmError),
    #[error("not a terrain model: {0}")]
    Parse(String),
    #[error("terrain model version {found} is not supported (this build reads version {VERSION}); retrain it with `tracksight terrain train`")]
    Version { found: u32 },
    #[error("terrain model is inconsistent: {0}")]
    Inconsistent(String),
}

/// File name of the default robot's built-in model in `assets/models`.
pub const BUILTIN_MODEL: &str = "terrain-storm.json";

/// The built-in model's text (only this file of `assets/models`: the traversability network
/// beside it is compiled in by `traverse`).
static BUILTIN: &str = include_str!("../../../assets/models/terrain-storm.json");

impl TerrainModel {
    /// The trained model for the default robot that ships in `assets/models`.
    pub fn builtin() -> Result<TerrainModel, ModelError> {
        Self::from_json(BUILTIN)
    }

    /// Reads a model file's text, checking format, version and consistency.
    pub fn from_json(text: &str) -> Result<TerrainModel, ModelError> {
        #[derive(Deserialize)]
        struct Head {
            format: Option<String>,
            version: Option<u32>,
        }
        let head: Head =
            serde_json::from_str(text).map_err(|e| ModelError::Parse(e.to_string()))?;
        if head.format.as_deref() != Some(FORMAT) {
            return Err(ModelError::Parse(format!(
                "`format` is {:?}, expected {FORMAT:?}",
                head.format
            )));
        }
        match head.version {
            Some(VERSION) => {}
            found => {
                return Err(ModelError::Version {
                    found: found.unwrap_or(0),
                })
            }
        }
        let jd = &mut serde_json::Deserializer::from_str(text);
        let m: TerrainModel = serde_path_to_error::deserialize(jd)
            .map_err(|e| ModelError::Parse(format!("at {}: {}", e.path(), e.inner())))?;
        m.check().map_err(ModelError::Inconsistent)?;
        Ok(m)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    fn check(&self) -> Result<(), String> {
        self.window.check()?;
        self.svm.check()?;
        let d = self.window.features();
        let k = self.pca.components.len();
        if self.pca.mean.len() != d || self.pca.scale.len() != d {
            return Err(format!(
                "pca has {} features, the window gives {d}",
                self.pca.mean.len()
            ));
        }
        if k == 0 || self.pca.components.iter().any(|c| c.len() != d) {
            return Err("pca.components must be rows of the window's length".into());
        }
        if self.svm.features() != k {
            return Err(format!(
                "svm takes {} features, pca gives {k}",
                self.svm.features()
            ));
        }
        let labels: Vec<&String> = self.svm.classes.iter().map(|c| &c.label).collect();
        if labels != self.classes.iter().collect::<Vec<_>>() {
            return Err("svm classes differ from `classes`".into());
        }
        if let Some(p) = &self.prior {
            let w = self.window.regression.weights();
            if p.len() != w || !p.iter().all(|v| v.is_finite()) {
                return Err(format!("prior must be {w} finite numbers"));
            }
        }
        let mut seen: Vec<&String> = Vec::new();
        for g in &self.alike {
            for l in g {
                if !self.classes.contains(l) {
                    return Err(format!("alike names {l:?}, not one of the classes"));
                }
                if seen.contains(&l) {
                    return Err(format!("alike names {l:?} in two groups"));
                }
                seen.push(l);
            }
        }
        if let Some(g) = self.familiarity.ground {
            if !g.iter().all(|v| v.is_finite() && *v > 0.0) {
                return Err("familiarity.ground must be two numbers > 0".into());
            }
        }
        let f = &self.familiarity;
        if f.mean.len() != self.classes.len()
            || f.sd.len() != self.classes.len()
            || f.mean.iter().chain(&f.sd).any(|r| r.len() != k)
            || f.sd.iter().flatten().any(|s| !(s.is_finite() && *s > 0.0))
            || !(f.threshold.is_finite() && f.threshold > 0.0)
        {
            return Err("familiarity must have a mean and positive sd per class and component, and a threshold > 0".into());
        }
        Ok(())
    }

    /// `label` and the terrains alike to it (its group of [`Self::alike`]), or `label`
    /// alone.
    pub fn alike_to(&self, label: &str) -> Vec<String> {
        self.alike
            .iter()
            .find(|g| g.iter().any(|l| l == label))
            .cloned()
            .unwrap_or_else(|| vec![label.to_string()])
    }
}
