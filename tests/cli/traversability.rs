//! `tracksight traversability collect | train | evaluate` as a user runs them: physics
//! labels samples on generated terrains, a network trained on a few hundred of them scores
//! above chance on terrains it never saw, and bad input exits 2 with a message.

use super::{exe, json_of};

fn exit_2(args: &[&str], says: &str) {
    let out = exe().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(says), "{args:?}: {err}");
}

#[test]
fn collect_train_and_evaluate_learn_above_chance_on_unseen_terrains() {
    let dir = tempfile::tempdir().unwrap();
    let train = dir.path().join("train");
    let test = dir.path().join("test");
    let (t, h) = (train.to_str().unwrap(), test.to_str().unwrap());
    collect_training_and_held_out_samples(&train, t, h);

    let model = dir.path().join("m.tsnn");
    let m = model.to_str().unwrap();
    train_and_evaluate_above_chance(&model, t, h);

    bad_input_exits_2(dir.path(), t, h, m);
}

/// Collects 320 samples on 5 generated terrains into `t` (saving them) and 200 on 5 others
/// into `h`: the counts, the files, other seeds' other terrains.
fn collect_training_and_held_out_samples(train: &std::path::Path, t: &str, h: &str) {
    let c = json_of(&[
        "traversability",
        "collect",
        "--generate",
        "5",
        "--samples",
        "320",
        "--seed",
        "11",
        "--out",
        t,
        "--save-terrains",
    ]);
    assert_eq!(c["samples"], 320);
    assert_eq!(c["traversable"], 160);
    assert!(c["samples_per_s"].as_f64().unwrap() > 0.0);
    assert!(train.join("samples.tsv1").is_file() && train.join("samples.csv").is_file());
    assert_eq!(
        std::fs::read_dir(train.join("terrains")).unwrap().count(),
        5
    );
    let held = json_of(&[
        "traversability",
        "collect",
        "--generate",
        "5",
        "--samples",
        "200",
        "--seed",
        "12",
        "--out",
        h,
    ]);
    // Other seed, other terrains.
    let names = |v: &serde_json::Value| -> Vec<String> {
        v["terrains"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_str().unwrap().into())
            .collect()
    };
    assert!(
        names(&held).iter().all(|n| !names(&c).contains(n)),
        "{held}"
    );
}

/// Trains the small network on `t` into `m` and evaluates it on `h`, the held-out terrains:
/// above chance.
fn train_and_evaluate_above_chance(model: &std::path::Path, t: &str, h: &str) {
    let m = model.to_str().unwrap();
    let r = json_of(&[
        "traversability",
        "train",
        "--data",
        t,
        "--out",
        m,
        "--arch",
        "small",
        "--epochs",
        "30",
        "--patience",
        "8",
        "--lr",
        "0.003",
    ]);
    let best = r["training"]["best_epoch"].as_u64().unwrap();
    assert!((1..=30).contains(&best), "{r}");
    assert!(model.is_file() && model.with_extension("svg").is_file());
    let e = json_of(&["traversability", "evaluate", "--model", m, "--data", h]);
    eprintln!("held out: {e}");
    let k = &e["confusion"];
    let total: u64 = [
        "true_positive",
        "false_negative",
        "true_negative",
        "false_positive",
    ]
    .iter()
    .map(|f| k[*f].as_u64().unwrap())
    .sum();
    assert_eq!(total, 200);
    // Above chance on 200 held-out samples from other terrains (chance: AUC 0.5 +- 0.04).
    assert!(e["roc_auc"].as_f64().unwrap() >= 0.6, "{e}");
    assert!(e["accuracy"].as_f64().unwrap() > 0.55, "{e}");
}

/// Bad input to each subcommand (in `dir`, with the data `t` and `h` and the model `m`) exits
/// 2 and says what is wrong.
fn bad_input_exits_2(dir: &std::path::Path, t: &str, h: &str, m: &str) {
    exit_2(
        &["traversability", "collect", "--samples", "1", "--out", t],
        "--samples 1",
    );
    exit_2(
        &["traversability", "evaluate", "--data", "/nonexistent"],
        "--data /nonexistent",
    );
    let junk = dir.join("junk.tsnn");
    std::fs::write(&junk, b"not a model").unwrap();
    exit_2(
        &[
            "traversability",
            "evaluate",
            "--model",
            junk.to_str().unwrap(),
            "--data",
            h,
        ],
        "not a tracksight traversability model",
    );
    exit_2(
        &["traversability", "train", "--data", m, "--out", m],
        "not a tracksight traversability dataset",
    );
    exit_2(
        &[
            "traversability",
            "collect",
            "--terrain",
            "nowhere",
            "--out",
            t,
        ],
        "nowhere",
    );
}

/// The shipped model beats the seed's figures (80 % accuracy, 91.6 % true positives, 72 %
/// true negatives) on terrains generated with a seed no training or validation used: the
/// first 500 samples of the held-out set `scripts/train-traversability-model.sh` scores
/// (seed 2; the whole 2,000 score 84.5 / 92.6 / 76.4 %).
#[test]
fn the_shipped_model_beats_the_seeds_figures_on_unseen_terrains() {
    let dir = tempfile::tempdir().unwrap();
    let h = dir.path().join("held-out");
    let h = h.to_str().unwrap();
    json_of(&[
        "traversability",
        "collect",
        "--generate",
        "10",
        "--samples",
        "500",
        "--seed",
        "2",
        "--out",
        h,
    ]);
    let e = json_of(&["traversability", "evaluate", "--data", h]);
    eprintln!("shipped on seed 2: {e}");
    assert!(e["accuracy"].as_f64().unwrap() >= 0.80, "{e}");
    assert!(e["true_positive_rate"].as_f64().unwrap() >= 0.916, "{e}");
    assert!(e["true_negative_rate"].as_f64().unwrap() >= 0.72, "{e}");
    assert!(e["roc_auc"].as_f64().unwrap() >= 0.85, "{e}");
}

/// Seed 4.6.5: `drive --explore --traversability nn` plans with no map and no physics
/// edges; the network's verdicts alone turn the cells before the road barrier into
/// obstacles, and the robot goes round it to the goal behind, never through it.
#[test]
fn drive_with_the_network_alone_goes_round_the_barrier_it_was_never_told_of() {
    let d = json_of(&[
        "drive",
        "--terrain",
        "disaster-site",
        "--start",
        "9.5,2.5,1.5708",
        "--goal",
        "9.5,9.5",
        "--explore",
        "2",
        "--traversability",
        "nn",
    ]);
    assert_eq!(d["reached"], true, "{}", d["failure"]);
    let n = &d["network"];
    assert!(n["frames"].as_u64().unwrap() > 100, "{n}");
    assert!(n["cells_blocked"].as_u64().unwrap() >= 1, "{n}");
    assert!(n["inference_ms_median"].as_f64().unwrap() < 50.0, "{n}");
    assert_eq!(
        d["edges_simulated"], 0,
        "nothing revealed, nothing simulated"
    );
    super::plan::never_through_the_barrier(&d);
    // The network needs --explore (no prior map) to inform the planner.
    let out = super::exe()
        .args([
            "drive",
            "--terrain",
            "flat",
            "--start",
            "1,1,0",
            "--goal",
            "3,3",
            "--traversability",
            "nn",
        ])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
