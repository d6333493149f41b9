//! Training the terrain model (seed 6.3): windows of labelled drives -> standardised PCA ->
//! one-versus-rest RBF SVM, a familiarity threshold, and the held-out quarter of every
//! drive scored by running the model online ([`super::online`]) as the robot would.

use super::data::{Drive, Sample};
use super::model::{
    Familiarity, ModelError, TerrainModel, TrainingInfo, FORMAT, MIN_GROUND_LIMIT, VERSION,
};
use super::online::WindowState;
use super::pca::Pca;
use super::score::Score;
use super::svm::{Svm, SvmParams};
use super::window::{WindowParams, WindowedLs};
use std::collections::BTreeMap;
use std::sync::Arc;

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
        let classes = classes_of(drives)?;
        let prior = body_prior(drives, params);
        let windows = TrainingWindows::of(drives, params, &classes, prior.as_deref())?;
        let (x, y, windows_per_class) = windows.thinned(params, &classes, &mut progress);
        let k = params.components.clamp(1, params.window.features());
        let pca = Pca::fit(&x, k)?;
        let z: Vec<Vec<f64>> = x.iter().map(|w| pca.transform(w)).collect();
        let svm = Svm::train(&z, &y, &classes, &params.svm, |done, total| {
            progress(&format!("SVM {done}/{total} classes trained"))
        })?;
        let projected = Projected {
            z: &z,
            y: &y,
            n_classes: classes.len(),
            k,
        };
        let familiarity = familiarity_of(&projected, params, &windows.ground, &mut progress);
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
                windows: windows_per_class,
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
        model.score_held_out(&windows.test, &classes, params, &mut progress);
        Ok(model)
    }

    /// Scores the held-out end of every drive (`test`: where each is split) by running the
    /// model online, and names together the classes it mistakes for each other.
    fn score_held_out(
        &mut self,
        test: &[(usize, &Drive)],
        classes: &[String],
        params: &TrainParams,
        progress: &mut impl FnMut(&str),
    ) {
        progress("scoring the held-out quarter of every drive");
        let mut pairs: Vec<(String, Option<String>)> = Vec::new();
        let shared = Arc::new(self.clone());
        for &(split, d) in test {
            let labels = d.labels.as_deref().unwrap_or_default();
            for (i, out) in shared.run(&d.samples[split..]).into_iter().enumerate() {
                if out.window == WindowState::Filling {
                    continue;
                }
                pairs.push((labels[split + i].clone(), out.label));
            }
        }
        let score = Score::of(
            classes,
            pairs.iter().map(|(t, p)| (t.as_str(), p.as_deref())),
        );
        self.training.test_accuracy = score.accuracy;
        self.alike = score.alike(params.alike_share);
        for g in &self.alike {
            progress(&format!(
                "{} are mistaken for each other in {:.0} % of held-out samples: named together",
                g.join(" and "),
                100.0 * score.mistaken_share(g)
            ));
        }
    }
}

/// The labels of `drives`, sorted; refused if a drive is unlabelled or there are fewer
/// than two.
fn classes_of(drives: &[Drive]) -> Result<Vec<String>, ModelError> {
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
    Ok(classes)
}

/// Where a drive splits: training windows from the first part of each drive, test windows
/// from a fresh estimator over the rest.
fn split_of(d: &Drive, params: &TrainParams) -> usize {
    (((d.samples.len() as f64) * (1.0 - params.test_share)).round() as usize).min(d.samples.len())
}

/// The body regression's prior: the mean weights of a first pass that shrinks toward zero
/// where a window is not excited (none for the other regression, or without windows).
fn body_prior(drives: &[Drive], params: &TrainParams) -> Option<Vec<f64>> {
    match params.window.regression {
        super::Regression::Eq64 => None,
        super::Regression::Body => {
            let zero = vec![0.0; params.window.regression.weights()];
            let mut sum = zero.clone();
            let mut n = 0usize;
            for d in drives {
                for w in drive_windows(
                    &d.samples[..split_of(d, params)],
                    params.window,
                    Some(&zero),
                ) {
                    // The weights: the unevenness, if any, comes after them.
                    sum.iter_mut().zip(&w.features).for_each(|(s, v)| *s += v);
                    n += 1;
                }
            }
            (n > 0).then(|| sum.iter().map(|s| s / n as f64).collect::<Vec<f64>>())
        }
    }
}

/// Every training window of the drives, and where each drive's held-out end begins.
struct TrainingWindows<'a> {
    /// Each window's features, class and ground ([`WindowedLs::ground`]).
    x: Vec<Vec<f64>>,
    y: Vec<usize>,
    ground: Vec<[f64; 2]>,
    /// Each drive and where it splits.
    test: Vec<(usize, &'a Drive)>,
}

impl<'a> TrainingWindows<'a> {
    /// The windows of the first part of every drive; refused if a class has none.
    fn of(
        drives: &'a [Drive],
        params: &TrainParams,
        classes: &[String],
        prior: Option<&[f64]>,
    ) -> Result<TrainingWindows<'a>, ModelError> {
        let mut train_x = Vec::new();
        let mut train_y = Vec::new();
        let mut train_ground = Vec::new();
        let mut test = Vec::new();
        for d in drives {
            let labels = d.labels.as_deref().unwrap_or_default();
            let split = split_of(d, params);
            for w in drive_windows(&d.samples[..split], params.window, prior) {
                train_x.push(w.features);
                train_y.push(class_of(classes, &labels[w.at]));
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
        Ok(TrainingWindows {
            x: train_x,
            y: train_y,
            ground: train_ground,
            test,
        })
    }

    /// Every `stride`-th window (raised to keep at most `max_windows`): their features,
    /// their classes and how many there are of each class.
    fn thinned(
        &self,
        params: &TrainParams,
        classes: &[String],
        progress: &mut impl FnMut(&str),
    ) -> (Vec<Vec<f64>>, Vec<usize>, BTreeMap<String, usize>) {
        let (train_x, train_y) = (&self.x, &self.y);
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
        (x, y, windows)
    }
}

/// The training windows on the principal components.
#[derive(Clone, Copy)]
struct Projected<'a> {
    /// Each window's `k` components.
    z: &'a [Vec<f64>],
    /// Each window's class.
    y: &'a [usize],
    /// How many classes there are.
    n_classes: usize,
    /// How many components a window has.
    k: usize,
}

/// Familiarity: per class mean and spread of the windows' components, the threshold, and
/// the ground training drove on (`train_ground`), if it measured attitude.
fn familiarity_of(
    windows: &Projected,
    params: &TrainParams,
    train_ground: &[[f64; 2]],
    progress: &mut impl FnMut(&str),
) -> Familiarity {
    let Projected { z, y, n_classes, k } = *windows;
    let mut mean = Vec::new();
    let mut sd = Vec::new();
    for c in 0..n_classes {
        let rows: Vec<&Vec<f64>> = z
            .iter()
            .zip(y)
            .filter(|(_, l)| **l == c)
            .map(|(r, _)| r)
            .collect();
        let n = rows.len() as f64;
        let m: Vec<f64> = (0..k)
            .map(|j| rows.iter().map(|r| r[j]).sum::<f64>() / n)
            .collect();
        let s: Vec<f64> = (0..k)
            .map(|j| {
                let v =
                    rows.iter().map(|r| (r[j] - m[j]).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
                v.sqrt().max(1e-6)
            })
            .collect();
        mean.push(m);
        sd.push(s);
    }
    let mut own: Vec<f64> = z
        .iter()
        .zip(y)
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
    Familiarity {
        mean,
        sd,
        threshold: q * params.familiar_margin,
        ground,
    }
}

/// The index of label `l` among `classes` (0 if it is not one).
pub(super) fn class_of(classes: &[String], l: &str) -> usize {
    classes.iter().position(|c| c == l).unwrap_or(0)
}
