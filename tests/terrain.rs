//! Naming the terrain from the robot's motion (seed chapter 6), as a user runs it: collect
//! drives the shipped model never saw, score it with `terrain evaluate`, train and classify
//! with the contract's commands.

use super::cli::{json_of, refused};
use serde_json::Value;
use std::path::Path;

fn collect(dir: &Path, args: &[&str]) -> Vec<String> {
    let mut all = vec!["terrain", "collect", "--out", dir.to_str().unwrap()];
    all.extend_from_slice(args);
    let d = json_of(&all);
    d["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap().to_string())
        .collect()
}

fn evaluate(model: Option<&str>, files: &[String], only: Option<&str>) -> Value {
    let mut args = vec!["terrain", "evaluate", "--data"];
    args.extend(files.iter().map(String::as_str));
    if let Some(m) = model {
        args.extend(["--model", m]);
    }
    if let Some(o) = only {
        args.extend(["--only", o]);
    }
    json_of(&args)
}

/// Independent drives (seeds the model never saw, realistic positioning error, operator
/// commands) over the four pads, level and with the default site's kind of undulation,
/// scored per sample once the window has filled, counting artificial turf and
/// grass-gravel (which the model names together) as one: 90 % or more on level pads and
/// every pad over 80 %; 70 % or more on uneven ones.
#[test]
fn the_built_in_model_names_the_ground_of_drives_it_never_saw() {
    let dir = tempfile::tempdir().unwrap();
    for (ground, least, each) in [("level", 0.9, 0.8), ("uneven", 0.7, 0.4)] {
        let files = collect(
            &dir.path().join(ground),
            &[
                "--seconds",
                "120",
                "--seeds",
                "1",
                "--first-seed",
                "900",
                "--ground",
                ground,
            ],
        );
        let r = evaluate(None, &files, None);
        let acc = r["accuracy_alike"].as_f64().unwrap();
        eprintln!(
            "{ground} pads: {acc:.3} ({:.3} exactly) {}",
            r["accuracy"], r["confusion"]
        );
        assert!(acc >= least, "{r}");
        assert_eq!(
            r["alike"],
            serde_json::json!([["artificial-turf", "grass-gravel"]])
        );
        assert!(r["samples"].as_u64().unwrap() > 4 * 4000);
        for f in r["files"].as_array().unwrap() {
            assert!(f["accuracy_alike"].as_f64().unwrap() > each, "{f}");
        }
    }
}

/// Drives that cross from one material to another and back (the seed's two pairs), three
/// of each: 80 % or more overall (turf and grass-gravel counted as one), every crossing
/// named, and at least nine in ten of them within 11 s (the 8 s window and its 1.5 s lag,
/// and the turn that tells). One drive is no yardstick: a crossing driven straight is named
/// at the next turn, and the shipped model names 23 of these 24 within 11 s (one vinyl to
/// grass-gravel crossing of seed 951 after 16.5 s), all of seed 950's.
#[test]
fn crossing_drives_are_named_within_11_s_of_nine_crossings_in_ten() {
    let dir = tempfile::tempdir().unwrap();
    let files = collect(
        dir.path(),
        &[
            "--seconds",
            "300",
            "--seeds",
            "3",
            "--first-seed",
            "950",
            "--crossing",
        ],
    );
    assert_eq!(files.len(), 6);
    let r = evaluate(None, &files, None);
    let acc = r["accuracy_alike"].as_f64().unwrap();
    eprintln!("crossings: {acc:.3} {}", r["confusion"]);
    assert!(acc >= 0.80, "{r}");
    let mut delays = Vec::new();
    for f in r["files"].as_array().unwrap() {
        for c in f["crossings"].as_array().unwrap() {
            let delay = c["delay_s"].as_f64();
            assert!(delay.is_some(), "never named: {}: {c}", f["file"]);
            delays.extend(delay);
        }
    }
    eprintln!("crossing delays (s): {delays:?}");
    assert!(delays.len() >= 18, "{r}");
    let late = delays.iter().filter(|&&d| d > 11.0).count();
    assert!(
        late * 10 <= delays.len(),
        "{late} of {} named after 11 s: {delays:?}",
        delays.len()
    );
    // Told which two grounds meet (the seed's 6.4.1), it does at least as well.
    let first = files
        .iter()
        .find(|f| f.contains("cross-asphalt-vinyl-950"))
        .expect("the asphalt / vinyl drive of seed 950");
    let only = evaluate(None, std::slice::from_ref(first), Some("asphalt,vinyl"));
    let free = evaluate(None, std::slice::from_ref(first), None);
    assert!(
        only["accuracy"].as_f64() >= free["accuracy"].as_f64(),
        "{only}"
    );
}

/// The seed's literal Eq. 6.4 on absolute pose is badly conditioned under centimetre
/// positioning noise; the body-frame regression trained on the same drives beats it by a
/// wide margin on drives neither saw. Training also writes a model that loads back.
#[test]
fn the_robust_estimator_beats_the_seeds_regression_on_independent_drives() {
    let dir = tempfile::tempdir().unwrap();
    let train = collect(
        &dir.path().join("train"),
        &["--seconds", "150", "--seeds", "1", "--first-seed", "910"],
    );
    let test = collect(
        &dir.path().join("test"),
        &["--seconds", "90", "--seeds", "1", "--first-seed", "920"],
    );
    let mut scores = Vec::new();
    for regression in ["body", "eq64"] {
        let model = dir.path().join(format!("{regression}.json"));
        let mut args = vec!["terrain", "train", "--data"];
        args.extend(train.iter().map(String::as_str));
        args.extend(["--out", model.to_str().unwrap(), "--regression", regression]);
        let t = json_of(&args);
        assert_eq!(
            t["classes"],
            serde_json::json!(["artificial-turf", "asphalt", "grass-gravel", "vinyl"])
        );
        for k in ["train_accuracy", "test_accuracy"] {
            let a = t[k].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&a), "{t}");
        }
        let r = evaluate(Some(model.to_str().unwrap()), &test, None);
        eprintln!("{regression}: {}", r["accuracy"]);
        scores.push(r["accuracy"].as_f64().unwrap());
    }
    assert!(scores[0] > 0.8, "{scores:?}");
    assert!(scores[0] > scores[1] + 0.3, "{scores:?}");
}

#[test]
fn classify_and_features_print_the_contract_and_refuse_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let files = collect(dir.path(), &["--seconds", "30", "--seeds", "1"]);
    let rows = std::fs::read_to_string(&files[1]).unwrap().lines().count() - 1;
    let c = json_of(&["terrain", "classify", "--data", &files[1]]);
    let preds = c["predictions"].as_array().unwrap();
    assert_eq!(preds.len(), rows);
    assert!(preds[0]["t"].is_f64() && preds[0]["label"].is_null());
    // Once the window is full it names the vinyl pad.
    let named: Vec<&str> = preds.iter().filter_map(|p| p["label"].as_str()).collect();
    assert!(!named.is_empty() && named.iter().filter(|l| **l == "vinyl").count() * 2 > named.len());
    assert!(
        c["score"]["accuracy"].as_f64().unwrap() > 0.5,
        "{}",
        c["score"]
    );

    // The feature study: R² per terrain and output, the ideal unicycle, the figure.
    let plot = dir.path().join("fig.svg");
    let mut args = vec!["terrain", "features", "--data"];
    args.extend(files.iter().map(String::as_str));
    args.extend(["--plot", plot.to_str().unwrap()]);
    let f = json_of(&args);
    let terrains = f["terrains"].as_array().unwrap();
    assert_eq!(terrains.len(), 5, "four pads and the ideal model");
    for t in terrains {
        assert_eq!(t["r2"].as_array().unwrap().len(), 3);
        assert_eq!(t["weights"].as_array().unwrap().len(), 3);
        assert!(t["r2"][0].as_f64().unwrap() > 0.9, "{t}");
    }
    assert!(std::fs::read_to_string(&plot).unwrap().contains("Fig. 6.1"));

    // Bad input: a clear message and exit 2.
    let garbage = dir.path().join("garbage.json");
    std::fs::write(
        &garbage,
        "{\"format\": \"tracksight-terrain-model\", \"version\": 9}",
    )
    .unwrap();
    assert!(refused(&[
        "terrain",
        "classify",
        "--model",
        garbage.to_str().unwrap(),
        "--data",
        &files[0]
    ])
    .contains("version 9 is not supported"));
    let notjson = dir.path().join("notjson.json");
    std::fs::write(&notjson, "hello").unwrap();
    refused(&[
        "terrain",
        "classify",
        "--model",
        notjson.to_str().unwrap(),
        "--data",
        &files[0],
    ]);
    let unlabelled = dir.path().join("u.csv");
    std::fs::write(
        &unlabelled,
        "t,x,y,theta,v,omega\n0,0,0,0,0,0\n0.02,0,0,0,0,0\n",
    )
    .unwrap();
    let out = dir.path().join("m.json");
    assert!(refused(&[
        "terrain",
        "train",
        "--data",
        unlabelled.to_str().unwrap(),
        "--out",
        out.to_str().unwrap()
    ])
    .contains("no label column"));
    assert!(refused(&[
        "terrain",
        "train",
        "--data",
        &files[0],
        "--out",
        out.to_str().unwrap()
    ])
    .contains("two terrain labels"));
    let broken = dir.path().join("b.csv");
    std::fs::write(&broken, "t,x,y,v,omega\n0,0,0,0,0\n").unwrap();
    assert!(
        refused(&["terrain", "classify", "--data", broken.to_str().unwrap()])
            .contains("no `theta` column")
    );
    assert!(refused(&[
        "terrain",
        "classify",
        "--data",
        &files[0],
        "--only",
        "asphalt,lava"
    ])
    .contains("\"lava\" is not a terrain"));
    refused(&["terrain", "classify", "--data", "/nonexistent.csv"]);
    refused(&[
        "terrain",
        "train",
        "--data",
        &files[0],
        "--out",
        out.to_str().unwrap(),
        "--window",
        "3",
    ]);
}

/// A drive recorded as the server records it (`/telemetry` with the robot's time, pose and
/// command in force, the terrain and robot attached), from a collected CSV.
fn record_as_server(csv: &Path, terrain: &str, out_dir: &Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(csv).unwrap();
    let drive = tracksight::classify::data::parse_csv(&text, csv).unwrap();
    let terrain = tracksight::terrain::Terrain::builtin(terrain)
        .unwrap()
        .unwrap();
    let robot = tracksight::robot::RobotDescription::storm();
    let (rec, thread) = tracksight::record::Recorder::start(tracksight::record::RecordParams {
        attachments: tracksight::record::session_attachments(
            &terrain,
            &robot,
            tracksight::record::now_ns(),
        ),
        ..tracksight::record::RecordParams::new(out_dir)
    })
    .unwrap();
    for s in &drive.samples {
        let tilt = s.tilt.unwrap_or_default();
        let telemetry = serde_json::json!({"type": "telemetry", "t": s.t, "robot_t": s.t,
            "pose": {"x": s.x, "y": s.y, "z": 0.0, "roll": tilt[0], "pitch": tilt[1], "yaw": s.theta},
            "cmd": {"v": s.v, "w": s.omega}});
        // Blocking on a full queue is the test's business, not the recorder's.
        while !rec.record("/telemetry", 0, &telemetry) {
            std::thread::yield_now();
        }
    }
    let stats = rec.stats().clone();
    drop(rec);
    thread.join().unwrap().unwrap();
    assert_eq!(
        stats.dropped.load(std::sync::atomic::Ordering::Relaxed) as usize,
        0
    );
    let path = stats.files.lock().unwrap()[0].clone();
    path
}

/// `terrain train` and `terrain evaluate` take MCAP recordings as well as CSV, labelled by
/// the recorded terrain's material under the robot: the same drives give the same model.
#[test]
fn training_from_recordings_matches_training_from_the_same_drives_as_csv() {
    let dir = tempfile::tempdir().unwrap();
    let csvs = collect(
        &dir.path().join("csv"),
        &["--seconds", "60", "--seeds", "1", "--first-seed", "930"],
    );
    let mut mcaps = Vec::new();
    for (k, csv) in csvs.iter().enumerate() {
        let name = Path::new(csv).file_name().unwrap().to_str().unwrap();
        let pad = ["artificial-turf", "asphalt", "grass-gravel", "vinyl"]
            .into_iter()
            .find(|m| name.starts_with(m))
            .unwrap_or_else(|| panic!("which pad is {name}?"));
        let terrain = if pad == "artificial-turf" {
            "pad-turf".to_string()
        } else {
            format!("pad-{pad}")
        };
        let out = dir.path().join(format!("mcap-{k}"));
        mcaps.push(
            record_as_server(Path::new(csv), &terrain, &out)
                .display()
                .to_string(),
        );
    }
    let train = |files: &[String], out: &str| {
        let mut args = vec!["terrain", "train", "--data"];
        args.extend(files.iter().map(String::as_str));
        args.extend(["--out", out]);
        json_of(&args)
    };
    let from_csv = dir.path().join("csv.json");
    let from_mcap = dir.path().join("mcap.json");
    let a = train(&csvs, from_csv.to_str().unwrap());
    let b = train(&mcaps, from_mcap.to_str().unwrap());
    assert_eq!(a["classes"], b["classes"], "{a} {b}");
    assert_eq!(a["windows"], b["windows"], "{a} {b}");
    let ea = evaluate(Some(from_csv.to_str().unwrap()), &mcaps, None);
    let eb = evaluate(Some(from_mcap.to_str().unwrap()), &csvs, None);
    let (acc_a, acc_b) = (
        ea["accuracy"].as_f64().unwrap(),
        eb["accuracy"].as_f64().unwrap(),
    );
    eprintln!("csv model on mcap {acc_a:.3}, mcap model on csv {acc_b:.3}");
    assert!((acc_a - acc_b).abs() < 0.02, "{acc_a} vs {acc_b}");
    assert!(acc_a > 0.8, "{ea}");
    // --label names every sample; a file that is not a recording is refused by name.
    let c = json_of(&[
        "terrain", "classify", "--data", &mcaps[0], "--label", "vinyl",
    ]);
    assert!(c["score"]["accuracy"].as_f64().is_some(), "{c}");
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, "not a recording").unwrap();
    let err = refused(&[
        "terrain",
        "train",
        "--data",
        junk.to_str().unwrap(),
        "--out",
        "x.json",
    ]);
    assert!(err.contains("junk.mcap: not an MCAP file"), "{err}");
}
