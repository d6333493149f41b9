//! The terrain model (seed Fig. 6.4): window weights -> standardised PCA -> one-versus-rest
//! RBF SVM, plus a familiarity test, trained from labelled drives and stored as a
//! versioned JSON file; and [`Classifier`], which runs it online, one sample at a time.

use super::data::{Drive, Sample};
use super::pca::{Pca, PcaError};
pub use super::score::Score;
use super::svm::{Svm, SvmError, SvmParams};
use super::window::{WindowParams, WindowedLs};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

pub use super::online::{Classified, Classifier, WindowState};

/// `format` of a model file.
pub const FORMAT: &str = "tracksight-terrain-model";
/// `version` this build writes and reads.
pub const VERSION: u32 = 1;
/// The label reported for a weight pattern far from every known terrain, or a window on
/// ground steeper or more uneven than training drove on.
pub const UNFAMILIAR: &str = "unfamiliar";

/// The smallest ground limit a model learns (rad): level pads alone would otherwise make
/// the IMU's noise the limit.
const MIN_GROUND_LIMIT: f64 = 0.02;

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

    fn to_class(z: &[f64], m: &[f64], s: &[f64]) -> f64 {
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
    /// [`TrainParams::alike_share`]): a label in one is named with the others.
    #[serde(default)]
    pub alike: Vec<Vec<String>>,
    pub training: TrainingInfo,
}

/// Tunables of training.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainParams {
    pub window: WindowParams,
    /// Principal components kept (capped at the number of weights). Default 10.
    pub components: usize,
    pub svm: SvmParams,
    /// Train on every `stride`-th window (windows a few samples apart are nearly the
    /// same). Default 10; raised if needed to keep at most `max_windows`.
    pub stride: usize,
    /// Default 4000 (the kernel matrix is `max_windows²` numbers).
    pub max_windows: usize,
    /// Share of every drive held out for the test score (its end). Default 0.25.
    pub test_share: f64,
    /// Familiarity: quantile and margin of the threshold. Defaults 0.99 and 1.5.
    pub familiar_quantile: f64,
    pub familiar_margin: f64,
    /// Two terrains whose held-out windows are mistaken for each other this often (the
    /// mean of both ways) are alike: the model names them together. Default 0.2.
    pub alike_share: f64,
}

impl Default for TrainParams {
    fn default() -> Self {
        Self {
            window: WindowParams::default(),
            components: 10,
            svm: SvmParams::default(),
            stride: 10,
            max_windows: 4000,
            test_share: 0.25,
            familiar_quantile: 0.99,
            familiar_margin: 1.5,
            alike_share: 0.2,
        }
    }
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

/// A ready window of a drive.
struct DriveWindow {
    /// Index of its last sample.
    at: usize,
    /// The weights, and the unevenness if `window.tilt`.
    features: Vec<f64>,
    /// [`WindowedLs::ground`].
    ground: [f64; 2],
}

/// The windows of a drive, wherever one is ready.
fn drive_windows(
    samples: &[Sample],
    window: WindowParams,
    prior: Option<&[f64]>,
) -> Vec<DriveWindow> {
    let mut est = WindowedLs::with_prior(window, prior.map(<[f64]>::to_vec));
    let mut out = Vec::new();
    for (at, s) in samples.iter().enumerate() {
        est.push_sample(s);
        if let Ok(features) = est.features() {
            out.push(DriveWindow {
                at,
                features,
                ground: est.ground(),
            });
        }
    }
    out
}

impl TerrainModel {
    /// Trains on labelled drives; `progress` hears what is happening.
    pub fn train(
        drives: &[Drive],
        params: &TrainParams,
        mut progress: impl FnMut(&str),
    ) -> Result<TerrainModel, ModelError> {
        params.window.check().map_err(ModelError::Window)?;
        // Without attitude in any drive the ground's shape is unknown: the motion alone.
        let tilted = drives
            .iter()
            .any(|d| d.samples.iter().any(|s| s.tilt.is_some()));
        let params = &TrainParams {
            window: WindowParams {
                tilt: params.window.tilt && tilted,
                ..params.window
            },
            ..*params
        };
        if !tilted {
            progress("no drive carries roll and pitch: the model learns from the motion alone, as on level ground");
        }
        let mut classes: Vec<String> = Vec::new();
        for d in drives {
            let labels = d
                .labels
                .as_ref()
                .ok_or_else(|| ModelError::Unlabelled(d.source.clone()))?;
            for l in labels {
                if !classes.contains(l) {
                    classes.push(l.clone());
                }
            }
        }
        classes.sort();
        if classes.len() < 2 {
            return Err(ModelError::OneClass(classes));
        }
        // Training windows from the first part of each drive, test windows from a fresh
        // estimator over the rest.
        let split_of = |d: &Drive| {
            (((d.samples.len() as f64) * (1.0 - params.test_share)).round() as usize)
                .min(d.samples.len())
        };
        // The body regression's prior: the mean weights of a first pass that shrinks
        // toward zero where a window is not excited.
        let prior = match params.window.regression {
            super::Regression::Eq64 => None,
            super::Regression::Body => {
                let zero = vec![0.0; params.window.regression.weights()];
                let mut sum = zero.clone();
                let mut n = 0usize;
                for d in drives {
                    for w in drive_windows(&d.samples[..split_of(d)], params.window, Some(&zero)) {
                        // The weights: the unevenness, if any, comes after them.
                        sum.iter_mut().zip(&w.features).for_each(|(s, v)| *s += v);
                        n += 1;
                    }
                }
                (n > 0).then(|| sum.iter().map(|s| s / n as f64).collect::<Vec<f64>>())
            }
        };
        let mut train_x = Vec::new();
        let mut train_y = Vec::new();
        let mut train_ground = Vec::new();
        let mut test = Vec::new();
        for d in drives {
            let labels = d.labels.as_deref().unwrap_or_default();
            let split = split_of(d);
            for w in drive_windows(&d.samples[..split], params.window, prior.as_deref()) {
                train_x.push(w.features);
                train_y.push(class_of(&classes, &labels[w.at]));
                train_ground.push(w.ground);
            }
            test.push((split, d));
        }
        let present: Vec<String> = classes
            .iter()
            .enumerate()
            .filter(|(c, _)| !train_y.contains(c))
            .map(|(_, l)| l.clone())
            .collect();
        if !present.is_empty() {
            return Err(ModelError::NoWindows(present, params.window.window));
        }
        let stride = params
            .stride
            .max(1)
            .max(train_x.len().div_ceil(params.max_windows.max(1)));
        let keep: Vec<usize> = (0..train_x.len()).step_by(stride).collect();
        let x: Vec<Vec<f64>> = keep.iter().map(|&i| train_x[i].clone()).collect();
        let y: Vec<usize> = keep.iter().map(|&i| train_y[i]).collect();
        let mut windows = BTreeMap::new();
        for c in &y {
            *windows.entry(classes[*c].clone()).or_insert(0) += 1;
        }
        let k = params.components.clamp(1, params.window.features());
        progress(&format!(
            "{} training windows ({} per class), every {stride}th of {}; PCA to {k} components",
            x.len(),
            windows
                .iter()
                .map(|(l, n)| format!("{l} {n}"))
                .collect::<Vec<_>>()
                .join(", "),
            train_x.len()
        ));
        let pca = Pca::fit(&x, k)?;
        let z: Vec<Vec<f64>> = x.iter().map(|w| pca.transform(w)).collect();
        let svm = Svm::train(&z, &y, &classes, &params.svm, |done, total| {
            progress(&format!("SVM {done}/{total} classes trained"))
        })?;
        // Familiarity: per class mean and spread of the components.
        let mut mean = Vec::new();
        let mut sd = Vec::new();
        for c in 0..classes.len() {
            let rows: Vec<&Vec<f64>> = z
                .iter()
                .zip(&y)
                .filter(|(_, l)| **l == c)
                .map(|(r, _)| r)
                .collect();
            let n = rows.len() as f64;
            let m: Vec<f64> = (0..k)
                .map(|j| rows.iter().map(|r| r[j]).sum::<f64>() / n)
                .collect();
            let s: Vec<f64> = (0..k)
                .map(|j| {
                    let v = rows.iter().map(|r| (r[j] - m[j]).powi(2)).sum::<f64>()
                        / (n - 1.0).max(1.0);
                    v.sqrt().max(1e-6)
                })
                .collect();
            mean.push(m);
            sd.push(s);
        }
        let mut own: Vec<f64> = z
            .iter()
            .zip(&y)
            .map(|(r, c)| Familiarity::to_class(r, &mean[*c], &sd[*c]))
            .collect();
        own.sort_by(f64::total_cmp);
        let q = own[((own.len() - 1) as f64 * params.familiar_quantile.clamp(0.0, 1.0)) as usize];
        // The ground training drove on, if it measured attitude: a window on steeper or
        // more uneven ground than that is unfamiliar whatever its weights say.
        let ground = params.window.tilt.then(|| {
            [0, 1].map(|i| {
                train_ground
                    .iter()
                    .map(|g: &[f64; 2]| g[i])
                    .fold(MIN_GROUND_LIMIT, f64::max)
            })
        });
        if let Some([slope, uneven]) = ground {
            progress(&format!(
                "familiar ground: slope up to {:.1} degrees, unevenness up to {:.3} rad",
                slope.to_degrees(),
                uneven
            ));
        }
        let familiarity = Familiarity {
            mean,
            sd,
            threshold: q * params.familiar_margin,
            ground,
        };
        let mut model = TerrainModel {
            format: FORMAT.into(),
            version: VERSION,
            classes: classes.clone(),
            window: params.window,
            prior,
            pca,
            svm,
            familiarity,
            alike: Vec::new(),
            training: TrainingInfo {
                files: drives.iter().map(|d| d.source.clone()).collect(),
                windows,
                train_accuracy: 0.0,
                test_accuracy: 0.0,
            },
        };
        let right = z
            .iter()
            .zip(&y)
            .filter(|(r, c)| model.svm.predict(r).class == **c)
            .count();
        model.training.train_accuracy = right as f64 / z.len() as f64;
        progress("scoring the held-out quarter of every drive");
        let mut pairs: Vec<(String, Option<String>)> = Vec::new();
        let shared = Arc::new(model.clone());
        for (split, d) in test {
            let labels = d.labels.as_deref().unwrap_or_default();
            for (i, out) in shared.run(&d.samples[split..]).into_iter().enumerate() {
                if out.window == WindowState::Filling {
                    continue;
                }
                pairs.push((labels[split + i].clone(), out.label));
            }
        }
        let score = Score::of(
            &classes,
            pairs.iter().map(|(t, p)| (t.as_str(), p.as_deref())),
        );
        model.training.test_accuracy = score.accuracy;
        model.alike = score.alike(params.alike_share);
        for g in &model.alike {
            progress(&format!(
                "{} are mistaken for each other in {:.0} % of held-out samples: named together",
                g.join(" and "),
                100.0 * score.mistaken_share(g)
            ));
        }
        Ok(model)
    }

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

    /// Classifies a whole drive, one output per sample.
    pub fn run(self: &Arc<Self>, samples: &[Sample]) -> Vec<Classified> {
        Classifier::new(self.clone()).run(samples)
    }
}

pub(super) fn class_of(classes: &[String], l: &str) -> usize {
    classes.iter().position(|c| c == l).unwrap_or(0)
}
