//! `tracksight study run|report` and `serve --mission` as a user runs them.

use super::{exe, json_of, refused};

#[test]
fn study_run_prints_the_trials_and_report_prints_table_7_1_and_its_svg() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("study.jsonl");
    let o = out.to_str().unwrap();
    let run = json_of(&[
        "study",
        "run",
        "--condition",
        "baseline",
        "--trials",
        "2",
        "--seed",
        "3",
        "--time-limit",
        "120",
        "--out",
        o,
    ]);
    assert_eq!(run["condition"], "baseline");
    let trials = run["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 2);
    for t in trials {
        for k in ["time_s", "found", "collisions", "failures"] {
            assert!(t[k].is_number(), "{k}: {t}");
        }
        assert!(t["time_s"].as_f64().unwrap() <= 120.0, "{t}");
        assert!(
            t["reaction_s"]
                .as_f64()
                .is_some_and(|r| (0.3..0.8).contains(&r)),
            "{t}"
        );
    }
    for k in ["time_s", "found", "collisions", "failures"] {
        assert!(
            run["mean"][k].is_number() && run["std"][k].is_number(),
            "{run}"
        );
    }
    assert_eq!(std::fs::read_to_string(&out).unwrap().lines().count(), 2);

    let svg = dir.path().join("table.svg");
    let r = exe()
        .args(["study", "report", o, "--svg", svg.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(doc["trials"], 2);
    assert_eq!(doc["conditions"][0]["condition"], "baseline");
    assert_eq!(
        doc["conditions"][0]["mean"]["collisions"],
        run["mean"]["collisions"]
    );
    let table = String::from_utf8_lossy(&r.stderr);
    assert!(
        table.contains("baseline (n=2)") && table.contains("seed: traditional"),
        "{table}"
    );
    let picture = std::fs::read_to_string(&svg).unwrap();
    assert!(picture.starts_with("<svg") && picture.contains("Table 7.1"));
    assert!(
        table.contains("Paired by seed") && table.contains("no mission and seed"),
        "baseline alone pairs with nothing: {table}"
    );

    // The same courses in assist, each 10 s sooner, and one trial without a seed.
    let assist = dir.path().join("assist.jsonl");
    let sooner = |t: &serde_json::Value| {
        let mut t = t.clone();
        t["condition"] = "assist".into();
        t["time_s"] = (t["time_s"].as_f64().unwrap() - 10.0).into();
        t
    };
    let mut lines: Vec<String> = trials.iter().map(|t| sooner(t).to_string()).collect();
    let mut unseeded = sooner(&trials[0]);
    unseeded["seed"] = serde_json::Value::Null;
    lines.push(unseeded.to_string());
    std::fs::write(&assist, lines.join("\n")).unwrap();
    let r = exe()
        .args(["study", "report", o, assist.to_str().unwrap()])
        .args(["--svg", svg.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let d = &doc["paired"]["differences"][0];
    assert_eq!(
        (&d["condition"], &d["n"]),
        (&"assist".into(), &2.into()),
        "{doc}"
    );
    for k in ["mean", "lo", "hi"] {
        assert!(
            (d["time_s"][k].as_f64().unwrap() + 10.0).abs() < 1e-9,
            "{d}"
        );
        assert_eq!(d["collisions"][k], 0.0, "{d}");
    }
    assert_eq!(doc["paired"]["unseeded"], 1);
    let table = String::from_utf8_lossy(&r.stderr);
    assert!(
        table.contains("Paired by seed (condition − baseline), mean [95 % CI]")
            && table.contains("assist − baseline")
            && table.contains("-10.0 [-10.0, -10.0]")
            && table.contains("-87.0")
            && table.contains("1 trial without a seed"),
        "{table}"
    );
    let picture = std::fs::read_to_string(&svg).unwrap();
    assert!(picture.contains("Paired by seed") && picture.ends_with("</svg>"));
}

#[test]
fn a_mission_file_with_a_bad_object_is_refused_with_a_message_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.mission.json");
    std::fs::write(
        &bad,
        r#"{"name": "bad", "start": [2, 5.5, 0], "objects": [{"kind": "human", "x": 5, "y": 5}, {"kind": "fire", "x": 9.5, "y": 7.6}]}"#,
    )
    .unwrap();
    let b = bad.to_str().unwrap();
    for args in [
        vec!["serve", "--mission", b],
        vec!["study", "run", "--condition", "warn", "--mission", b],
    ] {
        let err = refused(&args);
        assert!(
            err.contains("bad.mission.json")
                && err.contains("object 1 (fire) at (9.50, 7.60) is inside obstacle"),
            "{err}"
        );
    }
    std::fs::write(&bad, r#"{"name": "bad", "start": [2, 5.5, 0], "objects": [{"kind": "medicine", "x": -3, "y": 5}]}"#).unwrap();
    let err = refused(&["serve", "--mission", b]);
    assert!(
        err.contains("object 0 (medicine) at (-3.00, 5.00) is off the map"),
        "{err}"
    );
    let err = refused(&[
        "serve",
        "--mission",
        "search-and-rescue",
        "--bridge",
        "robot-ws",
    ]);
    assert!(err.contains("embedded simulated robot"), "{err}");
    let err = refused(&["study", "run", "--condition", "easy"]);
    assert!(err.contains("baseline, warn or assist"), "{err}");
    let err = refused(&["study", "run", "--condition", "warn", "--time-limit", "0"]);
    assert!(err.contains("--time-limit 0"), "{err}");
    let err = refused(&[
        "study",
        "report",
        dir.path().join("none.jsonl").to_str().unwrap(),
    ]);
    assert!(err.contains("none.jsonl"), "{err}");
}
