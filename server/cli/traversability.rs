//! `tracksight traversability ...`: collect physics-labelled samples, train the network,
//! score it (seed 4.6).

use super::{bar, one_shot, progress_line, Fail};
use crate::config::traversability::{
    ArchKind, CollectArgs, EvaluateArgs, TrainArgs, TraversabilityCommand,
};
use crate::lab::traversability as lab;
use crate::traverse::{data, train, Arch, Dataset, Model};
use std::path::Path;
use std::sync::Arc;

pub fn name(command: &TraversabilityCommand) -> &'static str {
    match command {
        TraversabilityCommand::Collect(_) => "tracksight traversability collect",
        TraversabilityCommand::Train(_) => "tracksight traversability train",
        TraversabilityCommand::Evaluate(_) => "tracksight traversability evaluate",
    }
}

pub fn run(command: &TraversabilityCommand) -> Result<(), Fail> {
    match command {
        TraversabilityCommand::Collect(a) => collect(a),
        TraversabilityCommand::Train(a) => train_cmd(a),
        TraversabilityCommand::Evaluate(a) => evaluate(a),
    }
}

fn collect(a: &CollectArgs) -> Result<(), Fail> {
    one_shot(|| {
        if !(2..=1_000_000).contains(&a.samples) {
            return Err(Fail::Usage(format!(
                "--samples {}: expected 2 to 1000000",
                a.samples
            )));
        }
        let robot = Arc::new(crate::config::load_robot(&a.robot).map_err(|e| e.to_string())?);
        let mut terrains = Vec::new();
        for t in &a.terrain {
            terrains.push(Arc::new(
                crate::config::load_terrain(t).map_err(|e| e.to_string())?,
            ));
        }
        let generate = a
            .generate
            .unwrap_or(if a.terrain.is_empty() { 10 } else { 0 });
        if generate > 1000 {
            return Err(Fail::Usage(format!("--generate {generate}: at most 1000")));
        }
        let generated = crate::terrain::generate::generate_set(generate, a.seed);
        if a.save_terrains {
            let dir = a.out.join("terrains");
            std::fs::create_dir_all(&dir)
                .map_err(|e| Fail::failed(format!("--out {}: {e}", dir.display())))?;
            for t in &generated {
                let path = dir.join(format!("{}.terrain.json", t.name));
                std::fs::write(&path, t.to_file_json().to_string())
                    .map_err(|e| Fail::failed(format!("{}: {e}", path.display())))?;
            }
        }
        terrains.extend(generated.into_iter().map(Arc::new));
        std::fs::create_dir_all(&a.out)
            .map_err(|e| Fail::failed(format!("--out {}: {e}", a.out.display())))?;
        let params = lab::CollectParams {
            samples: a.samples,
            seed: a.seed,
            ..Default::default()
        };
        let c = lab::collect(&terrains, robot, params, |p| {
            let kept = p.traversable + p.untraversable;
            let rate = kept as f64 / p.seconds.max(1e-9);
            let eta = (p.wanted.saturating_sub(kept)) as f64 / rate.max(1e-9);
            progress_line(
                &format!(
                    "collect {} {kept}/{} samples ({} traversable, {} not; {} attempts, {} unstable) {rate:.1}/s, ~{eta:.0} s left",
                    bar(kept, p.wanted),
                    p.wanted,
                    p.traversable,
                    p.untraversable,
                    p.attempts,
                    p.unstable
                ),
                false,
            )
        })
        .map_err(|e| Fail::failed(e.to_string()))?;
        progress_line("", true);
        let file = a.out.join(data::FILE);
        std::fs::write(&file, c.dataset.encode())
            .map_err(|e| Fail::failed(format!("{}: {e}", file.display())))?;
        let csv = a.out.join("samples.csv");
        std::fs::write(&csv, lab::to_csv(&c.labelled))
            .map_err(|e| Fail::failed(format!("{}: {e}", csv.display())))?;
        let (pos, _) = c.dataset.balance();
        let mut failures = std::collections::BTreeMap::<String, usize>::new();
        for l in &c.labelled {
            if let Some(f) = &l.failure {
                *failures.entry(f.clone()).or_default() += 1;
            }
        }
        Ok(serde_json::json!({
            "out": a.out.display().to_string(),
            "samples": c.dataset.samples.len(),
            "traversable": pos,
            "failures": failures,
            "attempts": c.progress.attempts,
            "unstable": c.progress.unstable,
            "seconds": c.progress.seconds,
            "samples_per_s": c.dataset.samples.len() as f64 / c.progress.seconds.max(1e-9),
            "attempts_per_s": c.progress.attempts as f64 / c.progress.seconds.max(1e-9),
            "terrains": terrains.iter().map(|t| t.name.clone()).collect::<Vec<_>>(),
        }))
    })
}

/// Reads the dataset in a folder `collect` wrote (or the file itself).
pub fn read_dataset(path: &Path) -> Result<Dataset, Fail> {
    let file = if path.is_dir() {
        path.join(data::FILE)
    } else {
        path.to_path_buf()
    };
    let bytes = std::fs::read(&file).map_err(|e| {
        Fail::Usage(format!(
            "--data {}: {e} (expected a folder `traversability collect` wrote)",
            file.display()
        ))
    })?;
    let d = Dataset::decode(&bytes)
        .map_err(|e| Fail::Usage(format!("--data {}: {e}", file.display())))?;
    if d.samples.is_empty() {
        return Err(Fail::Usage(format!(
            "--data {}: no samples",
            file.display()
        )));
    }
    Ok(d)
}

/// Reads a model file, or the shipped model.
fn read_model(path: Option<&Path>) -> Result<Arc<Model>, Fail> {
    let arg = path.map(|p| p.display().to_string());
    crate::config::load_traversability_model("--model", arg.as_deref())
        .map_err(|e| Fail::Usage(e.to_string()))?
        .ok_or_else(|| Fail::Usage("--model off: nothing to evaluate".into()))
}

fn train_cmd(a: &TrainArgs) -> Result<(), Fail> {
    one_shot(|| {
        if !(a.validation > 0.0 && a.validation < 0.9) {
            return Err(Fail::Usage(format!(
                "--validation {}: expected a share between 0 and 0.9",
                a.validation
            )));
        }
        if !(a.lr.is_finite() && a.lr > 0.0 && a.lr < 1.0) {
            return Err(Fail::Usage(format!("--lr {}: expected 0 to 1", a.lr)));
        }
        if a.batch == 0 || a.epochs == 0 {
            return Err(Fail::Usage("--batch and --epochs: at least 1".into()));
        }
        if let Some(m) = a.min_tpr {
            if !(m > 0.0 && m < 1.0) {
                return Err(Fail::Usage(format!(
                    "--min-tpr {m}: expected a share between 0 and 1"
                )));
            }
        }
        let mut data = read_dataset(&a.data[0])?;
        for more in &a.data[1..] {
            let d = read_dataset(more)?;
            if (d.width, d.height) != (data.width, data.height) {
                return Err(Fail::Usage(format!(
                    "--data {}: {} x {} images, the first folder's are {} x {}",
                    more.display(),
                    d.width,
                    d.height,
                    data.width,
                    data.height
                )));
            }
            data.samples.extend(d.samples);
            data.source = serde_json::json!([data.source, d.source]);
        }
        let (pos, neg) = data.balance();
        if pos == 0 || neg == 0 {
            return Err(Fail::Usage(format!(
                "--data: {pos} traversable and {neg} untraversable samples: training needs both"
            )));
        }
        let params = train::TrainParams {
            arch: match a.arch {
                ArchKind::Seed => Arch::SEED,
                ArchKind::Half => Arch::HALF,
                ArchKind::Small => Arch::SMALL,
            },
            max_epochs: a.epochs,
            patience: a.patience.max(1),
            batch: a.batch,
            lr: a.lr,
            validation: a.validation,
            seed: a.seed,
            mirror: !a.no_mirror,
            min_tpr: a.min_tpr,
        };
        let validation = a.validation_data.as_deref().map(read_dataset).transpose()?;
        if let Some(v) = &validation {
            if (v.width, v.height) != (data.width, data.height) {
                return Err(Fail::Usage(format!(
                    "--validation-data: {} x {} images, the training data's are {} x {}",
                    v.width, v.height, data.width, data.height
                )));
            }
        }
        let model = train::train(&data, validation.as_ref(), params, |k, e| {
            progress_line(
                &format!(
                    "train {} epoch {k}/{}: loss {:.3} acc {:.3} | validation loss {:.3} acc {:.3} ({:.1} s)",
                    bar(k, a.epochs),
                    a.epochs,
                    e.train_loss,
                    e.train_accuracy,
                    e.validation_loss,
                    e.validation_accuracy,
                    e.seconds
                ),
                true,
            )
        })
        .map_err(|e| Fail::Usage(e.to_string()))?;
        if let Some(parent) = a.out.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)
                .map_err(|e| Fail::failed(format!("--out {}: {e}", a.out.display())))?;
        }
        std::fs::write(&a.out, model.encode())
            .map_err(|e| Fail::failed(format!("--out {}: {e}", a.out.display())))?;
        let svg = a.out.with_extension("svg");
        let report = model.report.clone();
        if let Some(r) = &report {
            std::fs::write(&svg, train::learning_curve_svg(r))
                .map_err(|e| Fail::failed(format!("{}: {e}", svg.display())))?;
        }
        Ok(serde_json::json!({
            "out": a.out.display().to_string(),
            "curve": svg.display().to_string(),
            "params": model.net.weights.len(),
            "training": report,
        }))
    })
}

fn evaluate(a: &EvaluateArgs) -> Result<(), Fail> {
    one_shot(|| {
        let model = read_model(a.model.as_deref())?;
        let data = read_dataset(&a.data)?;
        train::evaluate(&model, &data).map_err(|e| Fail::Usage(e.to_string()))
    })
}
