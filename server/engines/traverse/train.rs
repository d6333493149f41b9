//! Training (Adam, mini-batches, a random validation split, early stopping on validation
//! loss keeping the best weights, as the seed did), evaluation and the model file.
//!
//! Model file: the 6-byte magic `TSNN1\n`, one line of JSON ([`ModelHeader`]: the shape, how
//! it was trained, its validation scores), then the weights (f32 LE) in [`Net`]'s order.

use super::data::Dataset;
use super::net::{Adam, Arch, Input, Net};
use super::{encode_attitude, encode_image};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fmt::Write;

const MAGIC: &[u8; 6] = b"TSNN1\n";

/// Tunables of `traversability train`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainParams {
    pub arch: Arch,
    /// Most epochs (default 40).
    pub max_epochs: usize,
    /// Stop after this many epochs without a lower validation loss (default 6).
    pub patience: usize,
    /// Samples a step (default 32, Keras' default).
    pub batch: usize,
    /// Adam's learning rate (default 1e-3, Keras' default).
    pub lr: f32,
    /// Share of the samples held out for validation (seed: 1,000 of 10,000).
    pub validation: f64,
    /// Draws the initial weights, the split and the order of every epoch.
    pub seed: u64,
    /// Mirror each training sample left-right (image columns reversed, roll negated) with
    /// probability 1/2 every epoch: the robot is symmetric, so the label stands. Default true.
    pub mirror: bool,
    /// Choose the threshold on the validation split: the highest at which at least this
    /// share of traversable validation samples is called traversable (`None`: 0.5).
    pub min_tpr: Option<f64>,
}

impl Default for TrainParams {
    fn default() -> Self {
        Self {
            arch: Arch::SEED,
            max_epochs: 40,
            patience: 6,
            batch: 32,
            lr: 1e-3,
            validation: 0.1,
            seed: 1,
            mirror: true,
            min_tpr: None,
        }
    }
}

/// One epoch's scores.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Epoch {
    pub train_loss: f64,
    pub train_accuracy: f64,
    pub validation_loss: f64,
    pub validation_accuracy: f64,
    pub seconds: f64,
}

/// How a model was trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    pub train_samples: usize,
    pub validation_samples: usize,
    pub epochs: Vec<Epoch>,
    /// The epoch whose weights were kept (1-based: lowest validation loss).
    pub best_epoch: usize,
    pub seconds: f64,
    pub samples_per_s: f64,
    pub seed: u64,
    pub batch: usize,
    pub lr: f32,
    pub mirror: bool,
    /// The threshold chosen and its rates on the validation split.
    pub threshold: f32,
    pub validation_tpr: f64,
    pub validation_tnr: f64,
}

/// A trained network with what the file says about it.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    pub net: Net,
    /// Probability at or above which the model says "traversable" (0.5).
    pub threshold: f32,
    pub report: Option<TrainReport>,
}

/// The model file's header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelHeader {
    pub arch: Arch,
    pub threshold: f32,
    pub params: usize,
    /// Depth clip (m) and attitude clip (degrees) the inputs were normalised with.
    pub depth_clip_m: f32,
    pub attitude_clip_deg: f32,
    #[serde(default)]
    pub training: Option<TrainReport>,
}

/// A model file that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("not a tracksight traversability model (it starts with \"TSNN1\")")]
    Magic,
    #[error("model header: {0}")]
    Header(String),
    #[error("the model's shape {0:?} does not fit the 64 x 48 camera")]
    Arch(Arch),
    #[error("the model holds {got} weights; its shape needs {need}")]
    Weights { got: usize, need: usize },
    #[error("the model was trained on inputs clipped at {depth} m and {attitude} degrees; this build clips at {} m and {} degrees", super::DEPTH_CLIP_M, super::ATTITUDE_CLIP_DEG)]
    Normalisation { depth: f32, attitude: f32 },
}

/// File name of the shipped model in `assets/models` (`scripts/train-traversability-model.sh`
/// rebuilds it).
pub const BUILTIN_MODEL: &str = "traversability-storm.tsnn";
static BUILTIN: &[u8] = include_bytes!("../../../assets/models/traversability-storm.tsnn");

impl Model {
    /// The shipped model for the default robot's 64 x 48 depth camera.
    pub fn builtin() -> Result<Model, ModelError> {
        Model::decode(BUILTIN)
    }

    pub fn encode(&self) -> Vec<u8> {
        let h = ModelHeader {
            arch: self.net.arch,
            threshold: self.threshold,
            params: self.net.weights.len(),
            depth_clip_m: super::DEPTH_CLIP_M,
            attitude_clip_deg: super::ATTITUDE_CLIP_DEG,
            training: self.report.clone(),
        };
        let mut b = super::file_start(MAGIC, &h);
        for w in &self.net.weights {
            b.extend(w.to_le_bytes());
        }
        b
    }

    pub fn decode(b: &[u8]) -> Result<Model, ModelError> {
        let (h, body): (ModelHeader, _) = super::read_file(b, MAGIC)
            .ok_or(ModelError::Magic)?
            .map_err(ModelError::Header)?;
        let a = h.arch;
        let fits = a.valid()
            && a.input[0] * a.downsample <= super::CAMERA[0]
            && a.input[1] * a.downsample <= super::CAMERA[1]
            && a.input[0] * a.downsample > super::CAMERA[0] - a.downsample
            && a.input[1] * a.downsample > super::CAMERA[1] - a.downsample
            && a.filters <= 256
            && a.dense <= 4096;
        if !fits {
            return Err(ModelError::Arch(a));
        }
        if h.depth_clip_m != super::DEPTH_CLIP_M || h.attitude_clip_deg != super::ATTITUDE_CLIP_DEG
        {
            return Err(ModelError::Normalisation {
                depth: h.depth_clip_m,
                attitude: h.attitude_clip_deg,
            });
        }
        let need = a.params();
        if body.len() != need * 4 {
            return Err(ModelError::Weights {
                got: body.len() / 4,
                need,
            });
        }
        let weights = body
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        Ok(Model {
            net: Net { arch: a, weights },
            threshold: h.threshold,
            report: h.training,
        })
    }

    /// Probability that the robot gets 1 m ahead, from a depth image and roll and pitch
    /// (rad). `None` when the image is not the camera size the model takes.
    pub fn probability(
        &self,
        width: usize,
        height: usize,
        depth_mm: &[u16],
        roll: f64,
        pitch: f64,
    ) -> Option<f32> {
        let image = encode_image(&self.net.arch, width, height, depth_mm)?;
        Some(self.net.predict(&Input {
            image: &image,
            attitude: encode_attitude(roll, pitch),
        }))
    }
}

/// Inputs and labels of a dataset, encoded once.
struct Encoded {
    images: Vec<Vec<f32>>,
    /// The images mirrored left-right (empty unless asked for).
    mirrored: Vec<Vec<f32>>,
    width: usize,
    attitudes: Vec<[f32; 2]>,
    labels: Vec<f32>,
}

/// A dataset whose images are not the camera size the network takes.
#[derive(Debug, thiserror::Error)]
#[error("the dataset's images are {0} x {1}; the network takes 64 x 48")]
pub struct SizeError(pub usize, pub usize);

fn encode(arch: &Arch, data: &Dataset) -> Result<Encoded, SizeError> {
    let images = data
        .samples
        .par_iter()
        .map(|s| encode_image(arch, data.width, data.height, &s.depth_mm))
        .collect::<Option<Vec<_>>>()
        .ok_or(SizeError(data.width, data.height))?;
    Ok(Encoded {
        images,
        mirrored: Vec::new(),
        width: arch.input[0],
        attitudes: data
            .samples
            .iter()
            .map(|s| encode_attitude(s.roll as f64, s.pitch as f64))
            .collect(),
        labels: data
            .samples
            .iter()
            .map(|s| if s.traversable { 1.0 } else { 0.0 })
            .collect(),
    })
}

impl Encoded {
    fn input(&self, i: usize) -> Input<'_> {
        Input {
            image: &self.images[i],
            attitude: self.attitudes[i],
        }
    }

    /// Sample `i` seen in a mirror: columns reversed, roll negated.
    fn mirror_input(&self, i: usize) -> Input<'_> {
        let [r, p] = self.attitudes[i];
        Input {
            image: &self.mirrored[i],
            attitude: [1.0 - r, p],
        }
    }

    fn mirror(&mut self) {
        let w = self.width;
        self.mirrored = self
            .images
            .par_iter()
            .map(|im| {
                im.chunks(w)
                    .flat_map(|row| row.iter().rev().copied())
                    .collect()
            })
            .collect();
    }
}

/// The highest threshold at which at least `min_tpr` of the positives score at or above
/// it (0.5 when there are none), with the rates it gives: (threshold, tpr, tnr).
pub fn threshold_for(p: &[f32], y: &[bool], min_tpr: f64) -> (f32, f64, f64) {
    let mut pos: Vec<f32> = p
        .iter()
        .zip(y)
        .filter(|(_, &y)| y)
        .map(|(&p, _)| p)
        .collect();
    pos.sort_by(|a, b| b.total_cmp(a));
    let t = if pos.is_empty() {
        0.5
    } else {
        let k = ((min_tpr * pos.len() as f64).ceil() as usize).clamp(1, pos.len());
        pos[k - 1]
    };
    let (tpr, tnr) = rates(p, y, t);
    (t, tpr, tnr)
}

fn rates(p: &[f32], y: &[bool], t: f32) -> (f64, f64) {
    let c = Confusion::of(p, y, t);
    (c.true_positive_rate(), c.true_negative_rate())
}

/// Mean loss and accuracy of `net` on samples `idx`.
fn score(net: &Net, e: &Encoded, idx: &[usize]) -> (f64, f64) {
    let (loss, right) = idx
        .par_iter()
        .map(|&i| {
            let z = net.logit(&e.input(i));
            let y = e.labels[i];
            (
                super::net::bce(z, y) as f64,
                ((z >= 0.0) == (y > 0.5)) as usize,
            )
        })
        .reduce(|| (0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    let n = idx.len().max(1) as f64;
    (loss / n, right as f64 / n)
}

/// Trains a network on `data`; `progress` hears each epoch. Deterministic for a seed.
///
/// Early stopping and the threshold are judged on `validation` when given (samples from
/// terrains the training never saw: what the network meets on a new site), else on a
/// random `params.validation` share of `data`.
pub fn train(
    data: &Dataset,
    validation: Option<&Dataset>,
    params: TrainParams,
    mut progress: impl FnMut(usize, &Epoch),
) -> Result<Model, SizeError> {
    let started = std::time::Instant::now();
    let mut e = encode(&params.arch, data)?;
    if params.mirror {
        e.mirror();
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(params.seed);
    let mut order: Vec<usize> = (0..e.labels.len()).collect();
    order.shuffle(&mut rng);
    // A separate validation set goes after the training samples, as indices into one set.
    let n_train_total = e.labels.len();
    if let Some(v) = validation {
        let ev = encode(&params.arch, v)?;
        e.images.extend(ev.images);
        e.attitudes.extend(ev.attitudes);
        e.labels.extend(ev.labels);
    }
    let n_val = ((order.len() as f64 * params.validation).round() as usize).min(order.len());
    let (val, mut tr) = match validation {
        Some(_) => ((n_train_total..e.labels.len()).collect::<Vec<_>>(), order),
        None => {
            let (val, tr) = order.split_at(n_val);
            (val.to_vec(), tr.to_vec())
        }
    };
    let mut net = Net::new(params.arch, params.seed);
    let mut adam = Adam::new(net.weights.len(), params.lr);
    let mut best = (f64::INFINITY, net.weights.clone(), 0);
    let mut epochs = Vec::new();
    let batch = params.batch.max(1);
    for epoch in 1..=params.max_epochs.max(1) {
        let t0 = std::time::Instant::now();
        tr.shuffle(&mut rng);
        let (mut loss_sum, mut right) = (0.0, 0usize);
        for idx in tr.chunks(batch) {
            let b: Vec<(Input, f32)> = idx
                .iter()
                .map(|&i| {
                    let x = if params.mirror && rng.random_bool(0.5) {
                        e.mirror_input(i)
                    } else {
                        e.input(i)
                    };
                    (x, e.labels[i])
                })
                .collect();
            // The loss and accuracy of the weights each batch met (Keras' running figure).
            let (loss, called_right, grad) = net.gradient(&b);
            right += called_right;
            loss_sum += loss as f64 * idx.len() as f64;
            adam.step(&mut net.weights, &grad);
        }
        let n = tr.len().max(1) as f64;
        let (vl, va) = if val.is_empty() {
            (loss_sum / n, right as f64 / n)
        } else {
            score(&net, &e, &val)
        };
        let ep = Epoch {
            train_loss: loss_sum / n,
            train_accuracy: right as f64 / n,
            validation_loss: vl,
            validation_accuracy: va,
            seconds: t0.elapsed().as_secs_f64(),
        };
        progress(epoch, &ep);
        epochs.push(ep);
        if vl < best.0 {
            best = (vl, net.weights.clone(), epoch);
        } else if epoch - best.2 >= params.patience {
            break;
        }
    }
    net.weights = best.1;
    let probs: Vec<f32> = val.par_iter().map(|&i| net.predict(&e.input(i))).collect();
    let truth: Vec<bool> = val.iter().map(|&i| e.labels[i] > 0.5).collect();
    let (threshold, validation_tpr, validation_tnr) = match params.min_tpr {
        Some(m) if !val.is_empty() => threshold_for(&probs, &truth, m),
        _ => {
            let (tpr, tnr) = rates(&probs, &truth, 0.5);
            (0.5, tpr, tnr)
        }
    };
    let seconds = started.elapsed().as_secs_f64();
    let trained = tr.len() * epochs.len();
    Ok(Model {
        net,
        threshold,
        report: Some(TrainReport {
            train_samples: tr.len(),
            validation_samples: val.len(),
            epochs,
            best_epoch: best.2,
            seconds,
            samples_per_s: trained as f64 / seconds.max(1e-9),
            seed: params.seed,
            batch,
            lr: params.lr,
            mirror: params.mirror,
            threshold,
            validation_tpr,
            validation_tnr,
        }),
    })
}

/// Scores of a model on a labelled set (traversable is the positive class).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    pub samples: usize,
    pub accuracy: f64,
    /// Traversable samples called traversable.
    pub true_positive_rate: f64,
    /// Untraversable samples called untraversable.
    pub true_negative_rate: f64,
    /// Area under the ROC curve.
    pub roc_auc: f64,
    pub confusion: Confusion,
    /// Inference time per sample on this machine (ms, median of single-sample calls).
    pub inference_ms_median: f64,
    pub inference_ms_p99: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Confusion {
    pub true_positive: usize,
    pub false_negative: usize,
    pub true_negative: usize,
    pub false_positive: usize,
}

impl Confusion {
    /// Scores `p` against labels `y`, traversable at or above `threshold`.
    pub fn of(p: &[f32], y: &[bool], threshold: f32) -> Confusion {
        let mut c = Confusion {
            true_positive: 0,
            false_negative: 0,
            true_negative: 0,
            false_positive: 0,
        };
        for (&p, &y) in p.iter().zip(y) {
            match (y, p >= threshold) {
                (true, true) => c.true_positive += 1,
                (true, false) => c.false_negative += 1,
                (false, false) => c.true_negative += 1,
                (false, true) => c.false_positive += 1,
            }
        }
        c
    }

    fn rate(a: usize, b: usize) -> f64 {
        a as f64 / (a + b).max(1) as f64
    }

    pub fn accuracy(&self) -> f64 {
        Self::rate(
            self.true_positive + self.true_negative,
            self.false_positive + self.false_negative,
        )
    }

    pub fn true_positive_rate(&self) -> f64 {
        Self::rate(self.true_positive, self.false_negative)
    }

    pub fn true_negative_rate(&self) -> f64 {
        Self::rate(self.true_negative, self.false_positive)
    }
}

/// The area under the ROC curve of scores `p` for labels `y` (the Mann-Whitney U: ties
/// count half).
pub fn roc_auc(p: &[f32], y: &[bool]) -> f64 {
    let mut idx: Vec<usize> = (0..p.len()).collect();
    idx.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let (mut rank_sum, mut i) = (0.0, 0);
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && p[idx[j + 1]] == p[idx[i]] {
            j += 1;
        }
        let mid = (i + j) as f64 / 2.0 + 1.0;
        rank_sum += (i..=j).filter(|&k| y[idx[k]]).count() as f64 * mid;
        i = j + 1;
    }
    let pos = y.iter().filter(|&&v| v).count() as f64;
    let neg = y.len() as f64 - pos;
    if pos == 0.0 || neg == 0.0 {
        return f64::NAN;
    }
    (rank_sum - pos * (pos + 1.0) / 2.0) / (pos * neg)
}

/// Scores `model` on every sample of `data`.
pub fn evaluate(model: &Model, data: &Dataset) -> Result<Evaluation, SizeError> {
    let e = encode(&model.net.arch, data)?;
    let p: Vec<f32> = (0..e.labels.len())
        .into_par_iter()
        .map(|i| model.net.predict(&e.input(i)))
        .collect();
    let y: Vec<bool> = e.labels.iter().map(|&l| l > 0.5).collect();
    let c = Confusion::of(&p, &y, model.threshold);
    // Single-sample latency, as the server runs it: one frame at a time on one thread.
    let mut times: Vec<f64> = (0..e.labels.len().min(200))
        .map(|i| {
            let t0 = std::time::Instant::now();
            std::hint::black_box(model.net.predict(&e.input(i)));
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    let q = |f: f64| {
        times
            .get(((times.len() as f64 - 1.0) * f).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    Ok(Evaluation {
        samples: y.len(),
        accuracy: c.accuracy(),
        true_positive_rate: c.true_positive_rate(),
        true_negative_rate: c.true_negative_rate(),
        roc_auc: roc_auc(&p, &y),
        confusion: c,
        inference_ms_median: q(0.5),
        inference_ms_p99: q(0.99),
    })
}

/// The learning curve (seed Fig. 4.11): training and validation accuracy (left) and loss
/// (right) per epoch, the kept epoch marked.
pub fn learning_curve_svg(r: &TrainReport) -> String {
    let (w, h, pad) = (360.0, 240.0, 40.0);
    let n = r.epochs.len().max(2) as f64;
    let mut s = String::new();
    // A String write cannot fail.
    write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{}" font-family="sans-serif" font-size="11">"#,
        2.0 * w + 20.0,
        h + 30.0
    )
    .ok();
    let max_loss = r
        .epochs
        .iter()
        .flat_map(|e| [e.train_loss, e.validation_loss])
        .fold(0.0f64, f64::max)
        .max(1e-6);
    type Series = fn(&Epoch) -> [f64; 2];
    let panels: [(&str, f64, f64, Series); 2] = [
        ("accuracy", 0.4, 1.0, |e| {
            [e.train_accuracy, e.validation_accuracy]
        }),
        ("loss", 0.0, max_loss, |e| [e.train_loss, e.validation_loss]),
    ];
    for (k, (name, lo, hi, get)) in panels.iter().enumerate() {
        let ox = k as f64 * (w + 20.0);
        let x = |i: f64| ox + pad + (i - 1.0) / (n - 1.0) * (w - 1.5 * pad);
        let y = |v: f64| 10.0 + (1.0 - (v - lo) / (hi - lo)) * (h - pad);
        // A String write cannot fail.
        write!(
            s,
            r##"<rect x="{}" y="10" width="{}" height="{}" fill="none" stroke="#999"/><text x="{}" y="{}">epoch</text><text x="{}" y="24">{name}</text>"##,
            ox + pad,
            w - 1.5 * pad,
            h - pad,
            ox + w / 2.0,
            h + 5.0,
            ox + pad + 6.0
        )
        .ok();
        for t in 0..=4 {
            let v = lo + (hi - lo) * t as f64 / 4.0;
            // A String write cannot fail.
            write!(
                s,
                r#"<text x="{}" y="{}" text-anchor="end">{v:.2}</text>"#,
                ox + pad - 4.0,
                y(v) + 4.0
            )
            .ok();
        }
        for (series, colour, label) in [(0, "#1f77b4", "training"), (1, "#d62728", "validation")] {
            let pts: Vec<String> = r
                .epochs
                .iter()
                .enumerate()
                .map(|(i, e)| format!("{:.1},{:.1}", x(i as f64 + 1.0), y(get(e)[series])))
                .collect();
            // A String write cannot fail.
            write!(
                s,
                r#"<polyline fill="none" stroke="{colour}" stroke-width="2" points="{}"/><text x="{}" y="{}" fill="{colour}">{label}</text>"#,
                pts.join(" "),
                ox + w - 1.5 * pad - 30.0,
                30.0 + 14.0 * series as f64
            )
            .ok();
        }
        let bx = x(r.best_epoch as f64);
        // A String write cannot fail.
        write!(
            s,
            r##"<line x1="{bx:.1}" x2="{bx:.1}" y1="10" y2="{}" stroke="#2ca02c" stroke-dasharray="4 3"/>"##,
            h - pad + 10.0
        )
        .ok();
    }
    s.push_str("</svg>");
    s
}
