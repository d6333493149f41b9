//! `tracksight terrain ...`: collect labelled drives, study the features, train and run a
//! terrain model (seed chapter 6).

use super::{one_shot, Fail};
use crate::classify::data::{parse_csv, DataError, Drive};
use crate::classify::model::{Score, TerrainModel};
use crate::classify::TrainParams;
use crate::classify::WindowParams;
use crate::classify::WindowState;
use crate::config::{
    ClassifyArgs, CollectArgs, EvaluateArgs, FeaturesArgs, RegressionKind, TerrainCommand,
    TrainArgs,
};
use crate::lab::{collect, study};
use serde_json::json;
use std::path::PathBuf;
use std::sync::Arc;

/// The command's name, for its messages.
pub fn name(command: &TerrainCommand) -> &'static str {
    match command {
        TerrainCommand::Collect(_) => "tracksight terrain collect",
        TerrainCommand::Features(_) => "tracksight terrain features",
        TerrainCommand::Train(_) => "tracksight terrain train",
        TerrainCommand::Classify(_) => "tracksight terrain classify",
        TerrainCommand::Evaluate(_) => "tracksight terrain evaluate",
        TerrainCommand::Seen(_) => "tracksight terrain seen",
    }
}

pub fn run(command: &TerrainCommand) -> Result<(), Fail> {
    match command {
        TerrainCommand::Collect(a) => collect(a),
        TerrainCommand::Features(a) => features(a),
        TerrainCommand::Train(a) => train(a),
        TerrainCommand::Classify(a) => classify(a),
        TerrainCommand::Evaluate(a) => evaluate(a),
        TerrainCommand::Seen(a) => seen(a),
    }
}

/// `terrain seen`: a recording's live map as a terrain file.
fn seen(a: &crate::config::SeenArgs) -> Result<(), Fail> {
    one_shot(|| {
        let log = crate::replay::Log::read(&a.recording).map_err(|e| Fail::Usage(e.to_string()))?;
        let (t, seen) = crate::replay::seen::seen_terrain(&log).map_err(Fail::Usage)?;
        let text = serde_json::to_string(&t.to_file_json())
            .map_err(|e| Fail::failed(format!("cannot write the terrain: {e}")))?;
        std::fs::write(&a.out, text)
            .map_err(|e| Fail::failed(format!("--out {}: {e}", a.out.display())))?;
        Ok(json!({
            "out": a.out.display().to_string(),
            "cells": t.nx * t.ny,
            "seen_cells": seen,
            "seen_m2": seen as f64 * t.resolution * t.resolution,
        }))
    })
}

/// Reads a drive: an MCAP recording (by its `.mcap` name) or a terrain CSV; `label`, if
/// given, names the ground of every sample.
fn read_drive(path: &std::path::Path, label: Option<&str>) -> Result<Drive, String> {
    if label.is_some_and(|l| l.trim().is_empty()) {
        return Err("--label: empty".into());
    }
    let is_mcap = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    if is_mcap {
        let log = crate::replay::Log::read(path).map_err(|e| e.to_string())?;
        if log.cut {
            eprintln!(
                "terrain: {}: the recording was cut short (no summary); using what it holds",
                path.display()
            );
        }
        return log.drive(label);
    }
    let text = std::fs::read_to_string(path)
        .map_err(|source| DataError::Io {
            path: path.to_path_buf(),
            source,
        })
        .map_err(|e| e.to_string())?;
    let mut drive = parse_csv(&text, path).map_err(|e| e.to_string())?;
    if let Some(l) = label {
        drive.labels = Some(vec![l.to_string(); drive.samples.len()]);
    }
    Ok(drive)
}

fn read_all(paths: &[PathBuf], label: Option<&str>) -> Result<Vec<Drive>, String> {
    paths.iter().map(|p| read_drive(p, label)).collect()
}

fn collect(args: &CollectArgs) -> Result<(), Fail> {
    one_shot(|| {
        if !(args.seconds.is_finite() && args.seconds >= 10.0 && args.seconds <= 3600.0) {
            return Err(Fail::Usage(format!(
                "--seconds {}: expected 10 to 3600",
                args.seconds
            )));
        }
        if !(1..=100).contains(&args.seeds) {
            return Err(Fail::Usage(format!(
                "--seeds {}: expected 1 to 100",
                args.seeds
            )));
        }
        let robot = Arc::new(crate::config::load_robot(&args.robot).map_err(|e| e.to_string())?);
        if let Err(e) = std::fs::create_dir_all(&args.out) {
            return Err(Fail::failed(format!("--out {}: {e}", args.out.display())));
        }
        // (terrain, file name stem, dwell between regions)
        let runs: Vec<(&str, String, Option<f64>)> = if args.crossing {
            collect::CROSSINGS
                .iter()
                .map(|t| (*t, t.to_string(), Some(60.0)))
                .collect()
        } else {
            collect::PADS
                .iter()
                .map(|(p, l)| (*p, format!("{l}{}", args.ground.suffix()), None))
                .collect()
        };
        let mut files = Vec::new();
        let mut samples = 0;
        for (name, stem, dwell_s) in runs {
            let built = match crate::terrain::Terrain::builtin(name) {
                Some(Ok(t)) => t,
                _ => {
                    return Err(Fail::failed(format!(
                        "the built-in terrain {name} is missing"
                    )))
                }
            };
            let c = match built.regions.first() {
                Some(r) if dwell_s.is_some() => r.polygon.iter().fold([0.0, 0.0], |a, p| {
                    let n = r.polygon.len() as f64;
                    [a[0] + p[0] / n, a[1] + p[1] / n]
                }),
                _ => built.center(),
            };
            let start = crate::geom::PlanarPose {
                x: c[0],
                y: c[1],
                yaw: 0.0,
            };
            for seed in args.first_seed..args.first_seed + args.seeds {
                let terrain = Arc::new(args.ground.shape(&built, seed));
                let params = collect::CollectParams {
                    duration_s: args.seconds,
                    seed,
                    dwell_s,
                    ..Default::default()
                };
                let drive = match collect::drive(terrain, robot.clone(), start, &params) {
                    Ok(r) => r,
                    Err(e) => return Err(Fail::failed(format!("{name}: {e}"))),
                };
                let path = args.out.join(format!("{stem}-{seed}.csv"));
                if let Err(e) = std::fs::write(&path, collect::to_csv(&drive)) {
                    return Err(Fail::failed(format!(
                        "cannot write {}: {e}",
                        path.display()
                    )));
                }
                eprintln!(
                    "terrain collect: {} ({} samples)",
                    path.display(),
                    drive.samples.len()
                );
                samples += drive.samples.len();
                files.push(path.display().to_string());
            }
        }
        Ok(json!({"files": files, "samples": samples}))
    })
}

fn features(args: &FeaturesArgs) -> Result<(), Fail> {
    one_shot(|| {
        let drives = read_all(&args.drives.data, args.drives.label.as_deref())?;
        if let Some(d) = drives.iter().find(|d| d.labels.is_none()) {
            return Err(Fail::Usage(format!(
                "{} has no label column: the study fits each terrain's drives",
                d.source
            )));
        }
        let mut fits = study::fit(&drives);
        if fits.is_empty() {
            return Err(Fail::Usage(
                "every drive is too short to fit (at least 30 samples)".into(),
            ));
        }
        fits.extend(study::ideal_fit());
        eprint!("{}", study::table(&fits));
        if let Some(p) = &args.plot {
            if let Err(e) = std::fs::write(p, study::plot_svg(&fits)) {
                return Err(Fail::failed(format!("cannot write {}: {e}", p.display())));
            }
            eprintln!("terrain features: drew {}", p.display());
        }
        Ok(json!({"features": study::FEATURES, "terrains": fits}))
    })
}

fn train(args: &TrainArgs) -> Result<(), Fail> {
    one_shot(|| {
        let base = match args.regression {
            RegressionKind::Body => WindowParams::default(),
            RegressionKind::Eq64 => WindowParams::seed(),
        };
        let window = WindowParams {
            window: args.window.unwrap_or(base.window),
            lag_s: args.lag,
            ..base
        };
        window.check().map_err(|e| format!("--window/--lag: {e}"))?;
        if !(args.c.is_finite() && args.c > 0.0) {
            return Err(Fail::Usage(format!(
                "--c {}: expected a number > 0",
                args.c
            )));
        }
        if let Some(g) = args.gamma.filter(|g| !(g.is_finite() && *g > 0.0)) {
            return Err(Fail::Usage(format!("--gamma {g}: expected a number > 0")));
        }
        if args.components == 0 || args.stride == 0 {
            return Err(Fail::Usage(
                "--components and --stride must be at least 1".into(),
            ));
        }
        let drives = read_all(&args.drives.data, args.drives.label.as_deref())?;
        let params = TrainParams {
            window,
            components: args.components,
            svm: crate::classify::svm::SvmParams {
                c: args.c,
                gamma: args.gamma,
                ..Default::default()
            },
            stride: args.stride,
            ..TrainParams::default()
        };
        let started = std::time::Instant::now();
        let model = TerrainModel::train(&drives, &params, |m| eprintln!("terrain train: {m}"))
            .map_err(|e| e.to_string())?;
        if let Err(e) = std::fs::write(&args.out, model.to_json()) {
            return Err(Fail::failed(format!(
                "cannot write {}: {e}",
                args.out.display()
            )));
        }
        eprintln!(
            "terrain train: wrote {} in {:.1} s ({} support vectors)",
            args.out.display(),
            started.elapsed().as_secs_f64(),
            model.svm.support.len()
        );
        Ok(json!({
            "classes": model.classes,
            "train_accuracy": model.training.train_accuracy,
            "test_accuracy": model.training.test_accuracy,
            "windows": model.training.windows,
            "support_vectors": model.svm.support.len(),
            "regression": model.window.regression.as_str(),
            "out": args.out.display().to_string(),
        }))
    })
}

fn model_arg(model: Option<&std::path::Path>) -> Result<Arc<TerrainModel>, String> {
    let path = model.map(|p| p.to_string_lossy().into_owned());
    crate::config::load_terrain_model("--model", path.as_deref())
        .map_err(|e| e.to_string())?
        .ok_or_else(|| "--model off: name a model file".to_string())
}

fn evaluate(args: &EvaluateArgs) -> Result<(), Fail> {
    one_shot(|| {
        let model = model_arg(args.model.as_deref())?;
        let drives = read_all(&args.drives.data, args.drives.label.as_deref())?;
        if let Some(d) = drives.iter().find(|d| d.labels.is_none()) {
            return Err(Fail::Usage(format!(
                "{} has no label column: evaluation needs the truth",
                d.source
            )));
        }
        let classifier = crate::classify::Classifier::new(model.clone())
            .only(&args.only)
            .map_err(|e| format!("--only: {e}"))?;
        let mut all: Vec<(String, Option<String>)> = Vec::new();
        let mut files = Vec::new();
        for d in &drives {
            let labels = d.labels.as_deref().unwrap_or_default();
            let mut unknown: Vec<&String> = labels
                .iter()
                .filter(|l| !model.classes.contains(l))
                .collect();
            unknown.dedup();
            if let Some(l) = unknown.first() {
                eprintln!(
                    "terrain evaluate: {}: {l:?} is not a terrain of the model ({}); its samples are not scored",
                    d.source,
                    model.classes.join(", ")
                );
            }
            let out = classifier.clone().run(&d.samples);
            let pairs: Vec<(String, Option<String>)> = labels
                .iter()
                .zip(&out)
                .filter(|(_, c)| c.window != WindowState::Filling)
                .map(|(t, c)| (t.clone(), c.label.clone()))
                .collect();
            let score = Score::of(
                &model.classes,
                pairs.iter().map(|(t, p)| (t.as_str(), p.as_deref())),
            );
            // Every change of the true label: how long until the classifier names the
            // new one (null if it never does before the next change).
            let mut crossings = Vec::new();
            for i in 1..labels.len() {
                if labels[i] == labels[i - 1] {
                    continue;
                }
                let end = (i..labels.len())
                    .find(|&k| labels[k] != labels[i])
                    .unwrap_or(labels.len());
                let t0 = d.samples[i].t;
                let delay = (i..end)
                    .find(|&k| out[k].label.as_deref() == Some(labels[i].as_str()))
                    .map(|k| d.samples[k].t - t0);
                crossings.push(json!({"t": t0, "label": labels[i], "delay_s": delay, "stay_s": d.samples[end - 1].t - t0}));
            }
            eprintln!(
                "terrain evaluate: {}: {:.1} % of {} samples",
                d.source,
                100.0 * score.accuracy,
                score.samples
            );
            files.push(json!({"file": d.source, "accuracy": score.accuracy, "accuracy_alike": score.accuracy_alike(&model.alike), "samples": score.samples, "crossings": crossings}));
            all.extend(pairs);
        }
        let score = Score::of(
            &model.classes,
            all.iter().map(|(t, p)| (t.as_str(), p.as_deref())),
        );
        if !model.alike.is_empty() {
            eprintln!(
                "terrain evaluate: {:.1} % named right, {:.1} % counting terrains the model names together ({}) as one",
                100.0 * score.accuracy,
                100.0 * score.accuracy_alike(&model.alike),
                model
                    .alike
                    .iter()
                    .map(|g| g.join(" and "))
                    .collect::<Vec<_>>()
                    .join("; ")
            );
        }
        Ok(json!({
            "accuracy": score.accuracy,
            "accuracy_alike": score.accuracy_alike(&model.alike),
            "alike": model.alike,
            "samples": score.samples,
            "labels": score.labels,
            "confusion": score.confusion,
            "files": files,
        }))
    })
}

fn classify(args: &ClassifyArgs) -> Result<(), Fail> {
    one_shot(|| {
        let model = model_arg(args.model.as_deref())?;
        let drive = read_drive(&args.data, args.label.as_deref())?;
        let out = crate::classify::Classifier::new(model.clone())
            .only(&args.only)
            .map_err(|e| format!("--only: {e}"))?
            .run(&drive.samples);
        let predictions: Vec<_> = drive
            .samples
            .iter()
            .zip(&out)
            .map(|(s, c)| json!({"t": s.t, "label": c.label, "window": c.window}))
            .collect();
        let mut doc = json!({"predictions": predictions, "classes": model.classes});
        if let Some(labels) = &drive.labels {
            let score = Score::of(
                &model.classes,
                labels
                    .iter()
                    .zip(&out)
                    .filter(|(_, c)| c.window != WindowState::Filling)
                    .map(|(t, c)| (t.as_str(), c.label.as_deref())),
            );
            eprintln!(
                "terrain classify: {:.1} % of {} samples after the window filled",
                100.0 * score.accuracy,
                score.samples
            );
            doc["score"] = json!(score);
        }
        Ok(doc)
    })
}
