//! The terrain model run online ([`Classifier`]): one sample at a time through the
//! window's regression, the PCA and the SVM, with the familiarity test; what it says of
//! each sample ([`Classified`]).

use super::data::Sample;
use super::model::{TerrainModel, UNFAMILIAR};
use super::window::{WindowEstimate, WindowedLs};
use serde::Serialize;
use std::sync::Arc;

/// The state of the window behind a classification.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum WindowState {
    /// Not enough samples yet: no label.
    Filling,
    /// The window says nothing about the ground (the robot stood still; with the seed's
    /// regression, also any window that does not excite every weight): the last label is
    /// held.
    Degenerate,
    /// A fresh classification.
    Ready,
}

/// One sample's classification.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Classified {
    /// The terrain, [`UNFAMILIAR`], or `None` before the first ready window.
    pub label: Option<String>,
    /// Score per class (sum 1), in the model's class order; empty before the first label.
    pub scores: Vec<f64>,
    /// The terrains the label stands for: the label alone, or with those alike to it (a
    /// group of [`TerrainModel::alike`]); empty when unfamiliar or unlabelled.
    pub alike: Vec<String>,
    /// The label's score: its group's (the best score among `alike`) share of every
    /// group's.
    pub score: Option<f64>,
    /// Distance to the nearest known terrain (1 is typical, above the model's threshold
    /// unfamiliar).
    pub distance: Option<f64>,
    pub window: WindowState,
    /// The ground under the window, `[slope, unevenness]` (rad), for a model that measures
    /// it.
    pub ground: Option<[f64; 2]>,
    /// Samples in the window and samples it needs.
    pub have: usize,
    pub need: usize,
}

/// The model run online over a stream of samples.
#[derive(Debug, Clone)]
pub struct Classifier {
    model: Arc<TerrainModel>,
    est: WindowedLs,
    out: Classified,
    row: Vec<f64>,
    dec: Vec<f64>,
    /// The classes it may name (all if `None`).
    only: Option<Vec<bool>>,
    /// Per class, its group of alike terrains (a class alike to none is a group of its
    /// own), and the number of groups.
    group: Vec<usize>,
    groups: usize,
}

impl Classifier {
    pub fn new(model: Arc<TerrainModel>) -> Self {
        let need = model.window.window;
        let mut group = vec![usize::MAX; model.classes.len()];
        let mut groups = 0;
        for (i, c) in model.classes.iter().enumerate() {
            if group[i] != usize::MAX {
                continue;
            }
            for a in model.alike_to(c) {
                if let Some(j) = model.classes.iter().position(|k| *k == a) {
                    group[j] = groups;
                }
            }
            group[i] = groups;
            groups += 1;
        }
        Self {
            group,
            groups,
            est: WindowedLs::with_prior(model.window, model.prior.clone()),
            model,
            out: Classified {
                label: None,
                scores: Vec::new(),
                alike: Vec::new(),
                score: None,
                distance: None,
                window: WindowState::Filling,
                ground: None,
                have: 0,
                need,
            },
            row: Vec::new(),
            dec: Vec::new(),
            only: None,
        }
    }

    /// Names only these terrains (the seed's 6.4.1: where the operator knows which two
    /// grounds meet, the choice is between them). An empty list allows every class.
    pub fn only(mut self, labels: &[String]) -> Result<Self, String> {
        if labels.is_empty() {
            self.only = None;
            return Ok(self);
        }
        let mut mask = vec![false; self.model.classes.len()];
        for l in labels {
            match self.model.classes.iter().position(|c| c == l) {
                Some(i) => mask[i] = true,
                None => {
                    return Err(format!(
                        "{l:?} is not a terrain of this model (it knows {})",
                        self.model.classes.join(", ")
                    ))
                }
            }
        }
        self.only = Some(mask);
        Ok(self)
    }

    pub fn model(&self) -> &Arc<TerrainModel> {
        &self.model
    }

    /// Starts over (the robot was moved, the link dropped).
    pub fn reset(&mut self) {
        *self = Self::new(self.model.clone());
    }

    /// The latest classification.
    pub fn current(&self) -> &Classified {
        &self.out
    }

    /// Classifies a whole drive, one output per sample.
    pub fn run(mut self, samples: &[Sample]) -> Vec<Classified> {
        samples.iter().map(|s| self.push(s).clone()).collect()
    }

    /// Feeds one sample and classifies the window.
    pub fn push(&mut self, s: &Sample) -> &Classified {
        self.est.push_sample(s);
        self.out.have = self.est.len();
        match self.est.features() {
            Err(WindowEstimate::Filling { .. }) => {
                // A restart (gap, time backwards) forgets the label too.
                self.out.window = WindowState::Filling;
                self.out.label = None;
                self.out.scores.clear();
                self.out.alike.clear();
                self.out.score = None;
                self.out.distance = None;
                self.out.ground = None;
            }
            Err(_) => self.out.window = WindowState::Degenerate,
            Ok(w) => {
                let z = self.model.pca.transform(&w);
                self.model
                    .svm
                    .decision_into(&z, &mut self.row, &mut self.dec);
                let mut p = self.model.svm.scores_of(&self.dec);
                if let Some(only) = &self.only {
                    let kept: f64 = p
                        .scores
                        .iter()
                        .zip(only)
                        .filter(|(_, k)| **k)
                        .map(|(s, _)| s)
                        .sum();
                    for (s, k) in p.scores.iter_mut().zip(only) {
                        *s = if *k { *s / kept.max(1e-12) } else { 0.0 };
                    }
                }
                // Alike terrains are one ground to the robot: their scores are two estimates
                // of it, so a group counts its best member's score (a sum would count the
                // evidence twice), the label is the strongest group's best member and its
                // score the group's share of all groups' strength.
                let mut strength = vec![0.0f64; self.groups];
                let mut best = vec![p.class; self.groups];
                for (i, s) in p.scores.iter().enumerate() {
                    if *s > strength[self.group[i]] {
                        strength[self.group[i]] = *s;
                        best[self.group[i]] = i;
                    }
                }
                let top = (0..self.groups)
                    .max_by(|a, b| strength[*a].total_cmp(&strength[*b]))
                    .unwrap_or(0);
                p.class = best[top];
                let group_score = strength[top] / strength.iter().sum::<f64>().max(1e-12);
                let d = self.model.familiarity.distance(&z, self.only.as_deref());
                self.out.window = WindowState::Ready;
                let ground = self.est.ground();
                self.out.ground = self.model.window.tilt.then_some(ground);
                let strange_ground = self
                    .model
                    .familiarity
                    .ground
                    .is_some_and(|lim| ground[0] > lim[0] || ground[1] > lim[1]);
                let name = if d > self.model.familiarity.threshold || strange_ground {
                    UNFAMILIAR
                } else {
                    &self.model.classes[p.class]
                };
                if self.out.label.as_deref() != Some(name) {
                    self.out.label = Some(name.to_string());
                    self.out.alike.clear();
                    if name != UNFAMILIAR {
                        let g = self.group[p.class];
                        self.out.alike.extend(
                            (0..self.group.len())
                                .filter(|&j| self.group[j] == g)
                                .filter(|&j| self.only.as_ref().is_none_or(|o| o[j]))
                                .map(|j| self.model.classes[j].clone()),
                        );
                    }
                }
                self.out.score = (name != UNFAMILIAR).then_some(group_score);
                self.out.scores = p.scores;
                self.out.distance = Some(d);
            }
        }
        &self.out
    }
}

impl TerrainModel {
    /// Classifies a whole drive, one output per sample.
    pub fn run(self: &Arc<Self>, samples: &[Sample]) -> Vec<Classified> {
        Classifier::new(self.clone()).run(samples)
    }
}
