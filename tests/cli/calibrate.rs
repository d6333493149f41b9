//! `tracksight calibrate` and `tracksight simulate` as a team with a new robot meets them:
//! known changes to the simulated robot are found again, the independent PyBullet robot's
//! drives (fixtures it wrote: `tests/fixtures/peer-robot/make.sh`) calibrate to a much
//! smaller error on drives the fit never saw, the predictor keeps to the simulated robot
//! (on the hills only within its known loss), and bad input exits 2 with a message.

use super::exe;
use serde_json::Value;
use std::path::{Path, PathBuf};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/peer-robot");

fn run(args: &[&str]) -> Value {
    let out = exe().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{args:?}: {err}");
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {err}"))
}

fn refused(args: &[&str]) -> String {
    let out = exe().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The calibration drive script (`scripts/calibration-drive.py`'s kind: every manoeuvre
/// undone by the next) for `seconds`.
fn script(dir: &Path, seconds: f64) -> PathBuf {
    script_with(dir, seconds, &["--seed", "5", "--reach", "0.8"])
}

/// The same with `calibration-drive.py`'s own options `args`.
fn script_with(dir: &Path, seconds: f64, args: &[&str]) -> PathBuf {
    let out = std::process::Command::new("python3")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/scripts/calibration-drive.py"
        ))
        .args(["--seconds", &seconds.to_string()])
        .args(args)
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let p = dir.join("drive.json");
    std::fs::write(&p, out.stdout).unwrap();
    p
}

/// STORM with `change` applied, written to `dir`.
fn robot(dir: &Path, name: &str, change: impl Fn(&mut Value)) -> PathBuf {
    let mut d: Value = serde_json::from_str(tracksight::robot::DEFAULT_ROBOT_JSON).unwrap();
    change(&mut d);
    let p = dir.join(name);
    std::fs::write(&p, d.to_string()).unwrap();
    p
}

fn value(report: &Value, field: &str) -> f64 {
    report["params"][field]["value"]
        .as_f64()
        .unwrap_or_else(|| panic!("{field} in {}", report["params"]))
}

fn within(got: f64, truth: f64, share: f64) -> bool {
    (got - truth).abs() <= share * truth
}

/// Drives `robot` (STORM if `None`) through `drive` on `terrain` with `simulate`, into
/// `dir/TERRAIN.csv`.
fn simulated(dir: &Path, drive: &Path, robot: Option<&Path>, terrain: &str) -> PathBuf {
    let log = dir.join(format!("{terrain}.csv"));
    let mut args = vec![
        "simulate",
        "--terrain",
        terrain,
        "--script",
        path(drive),
        "--start",
        "2,2,0",
        "--out",
        path(&log),
    ];
    if let Some(r) = robot {
        args.extend(["--robot", path(r)]);
    }
    run(&args);
    log
}

/// Calibrates STORM from `log`, driven on `terrain`, at a start point every 2 s and with
/// `args`, into `fitted`.
fn calibrated(log: &Path, terrain: &str, args: &[&str], fitted: &Path) -> Value {
    let data = format!("{}@{terrain}", path(log));
    let mut all = vec![
        "calibrate",
        "--data",
        &data,
        "--every",
        "2",
        "--out",
        path(fitted),
    ];
    all.extend_from_slice(args);
    run(&all)
}

/// Drives `robot` through `drive` on `terrain` with `simulate`, then calibrates STORM
/// (`--fit fit`, for the simulator's own physics) from that drive into `fitted`.
fn simulated_and_calibrated(
    dir: &Path,
    drive: &Path,
    robot: &Path,
    terrain: &str,
    fit: &str,
    fitted: &Path,
) -> Value {
    let log = simulated(dir, drive, Some(robot), terrain);
    calibrated(&log, terrain, &["--fit", fit, "--exact-physics"], fitted)
}

#[test]
fn the_simulated_robot_with_known_changes_is_calibrated_back_within_10_percent() {
    let dir = tempfile::tempdir().unwrap();
    let drive = script(dir.path(), 60.0);
    let fitted = dir.path().join("fitted.json");
    // Track separation and motor lag, on flat ground (where friction does not show).
    let changed = robot(dir.path(), "septau.json", |d| {
        d["tracks"]["separation_m"] = 0.26.into();
        d["tracks"]["response_time_s"] = 0.12.into();
    });
    let r = simulated_and_calibrated(
        dir.path(),
        &drive,
        &changed,
        "flat",
        "separation,response-time",
        &fitted,
    );
    eprintln!("separation and lag: {}", r["params"]);
    assert!(
        within(value(&r, "tracks.separation_m"), 0.26, 0.10),
        "{}",
        r["params"]
    );
    assert!(
        within(value(&r, "tracks.response_time_s"), 0.12, 0.10),
        "{}",
        r["params"]
    );
    assert!(
        r["params"]["tracks.separation_m"]["identified"] == true,
        "{}",
        r["params"]
    );
    let h = &r["held_out"];
    assert!(
        h["after"]["median_3s_m"].as_f64() < h["before"]["median_3s_m"].as_f64(),
        "{h}"
    );
    // `improved`: the held-out median fell by 20 % or more (else a warning says why not).
    let median = |w: &str| h[w]["median_3s_m"].as_f64().unwrap();
    assert_eq!(
        r["improved"],
        median("after") <= 0.8 * median("before"),
        "{h}"
    );
    // The fitted description is a robot description tracksight loads.
    let d: Value = serde_json::from_str(&std::fs::read_to_string(&fitted).unwrap()).unwrap();
    assert!(
        d["description"].as_str().unwrap().contains("calibrated"),
        "{d}"
    );
    run(&[
        "predict",
        "--terrain",
        "flat",
        "--pose",
        "3,3,0",
        "--cmd",
        "0.3,0",
        "--robot",
        path(&fitted),
    ]);

    // Friction, on the slopes of `moderate` (where turning on a slope slides by it).
    let slippery = robot(dir.path(), "slippery.json", |d| {
        d["grip"] = serde_json::json!({"default": {"friction_scale": 0.6}});
    });
    let r = simulated_and_calibrated(
        dir.path(),
        &drive,
        &slippery,
        "moderate",
        "friction",
        &fitted,
    );
    eprintln!("friction: {}", r["params"]);
    assert!(
        within(value(&r, "grip.default.friction_scale"), 0.6, 0.10),
        "{}",
        r["params"]
    );
}

/// The peer robot's drives on flat ground and on the vinyl pad: 120 s of each to fit on,
/// 60 s of each kept out.
#[test]
fn the_independent_robot_calibrates_to_a_much_smaller_error_on_drives_it_never_saw() {
    let dir = tempfile::tempdir().unwrap();
    let drive = |terrain: &str, part: &str| format!("{FIXTURES}/{terrain}-{part}.csv@{terrain}");
    let out = dir.path().join("peer.json");
    let r = run(&[
        "calibrate",
        "--data",
        &drive("flat", "fit"),
        &drive("pad-vinyl", "fit"),
        "--held-out",
        &drive("flat", "check"),
        &drive("pad-vinyl", "check"),
        "--every",
        "2",
        "--max-evaluations",
        "150",
        "--out",
        path(&out),
    ]);
    let c = &r["check"];
    eprintln!(
        "{}
  check drives: {c}",
        r["params"]
    );
    let stat = |when: &str, what: &str| c[when][what].as_f64().unwrap();
    assert!(c["before"]["n"].as_u64().unwrap() >= 50, "{c}");
    // The tail the operator sees ("land within"): far smaller, and within 7 cm (13.9 -> 6.3
    // cm; with rapier's own loads 25.7 -> 6.0 cm; 10.9 cm when the parameters the drives do
    // not pin down were reset without a refit of the rest).
    assert!(
        stat("after", "p95_3s_m") <= 0.5 * stat("before", "p95_3s_m"),
        "{c}"
    );
    assert!(stat("after", "p95_3s_m") <= 0.07, "{c}");
    // The typical 3 s error: smaller too, and under 2.5 cm. Most of what is left is the peer
    // robot's own heading-dependent turning, beyond any parameter (see docs/calibration.md): on the
    // spread loads the model starts nearer it than on rapier's (2.9 cm against 3.3) and
    // ends about as far (2.2 against 2.1 cm), so the share gained is smaller, 0.76 of
    // before (0.64 on rapier's loads).
    assert!(
        stat("after", "median_3s_m") <= 0.85 * stat("before", "median_3s_m"),
        "{c}"
    );
    assert!(stat("after", "median_3s_m") <= 0.025, "{c}");
    // Both materials got their grip, and the robot turns less than the model did.
    assert!(
        r["params"]["grip.vinyl.lateral_scale"]["value"].is_f64(),
        "{}",
        r["params"]
    );
    assert!(
        r["params"]["grip.default.lateral_scale"]["value"].is_f64(),
        "{}",
        r["params"]
    );
    // The track separation is what the drives pin down best (0.245 +- 0.004 m, traded
    // against the vinyl's sideways grip, 1.65; with a gripping track's pull-back at a fixed
    // share per step 0.176, against flat ground's 0.63; on rapier's own loads 0.199).
    let sep = &r["params"]["tracks.separation_m"];
    assert_eq!(sep["identified"], true, "{sep}");
    assert!(sep["std"].as_f64().unwrap() < 0.01, "{sep}");
}

#[test]
fn simulate_records_the_commands_it_was_given() {
    let dir = tempfile::tempdir().unwrap();
    let drive = dir.path().join("d.json");
    std::fs::write(&drive, "[[1.0, 0.3, 0.0], [1.0, 0.0, 0.5]]").unwrap();
    let log = dir.path().join("d.csv");
    let r = run(&[
        "simulate",
        "--terrain",
        "flat",
        "--script",
        path(&drive),
        "--out",
        path(&log),
    ]);
    assert!((100..=101).contains(&r["samples"].as_u64().unwrap()), "{r}");
    let text = std::fs::read_to_string(&log).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').take(6).map(|x| x.parse().unwrap()).collect())
        .collect();
    // v and omega are the commands: 0.3 then 0.5 rad/s on the spot.
    assert!(rows[..48].iter().all(|r| r[4] == 0.3 && r[5] == 0.0));
    assert!(rows[52..].iter().all(|r| r[4] == 0.0 && r[5] == 0.5));
    assert!(text.starts_with("t,x,y,theta,v,omega"));
}

#[test]
fn bad_calibration_input_exits_2_and_says_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.json");
    let fit = format!("{FIXTURES}/flat-fit.csv");
    // A CSV does not say what ground it was driven on.
    let err = refused(&["calibrate", "--data", &fit, "--out", path(&out)]);
    assert!(
        err.contains("@TERRAIN") && err.contains("--terrain"),
        "{err}"
    );
    let err = refused(&[
        "calibrate",
        "--data",
        "nowhere.csv@flat",
        "--out",
        path(&out),
    ]);
    assert!(
        err.contains("nowhere.csv") && err.contains("no such file"),
        "{err}"
    );
    let err = refused(&[
        "calibrate",
        "--data",
        &fit,
        "--terrain",
        "flat",
        "--out",
        "/nowhere/o.json",
    ]);
    assert!(err.contains("no such folder"), "{err}");
    let err = refused(&[
        "calibrate",
        "--data",
        &format!("{fit}@atlantis"),
        "--out",
        path(&out),
    ]);
    assert!(err.contains("atlantis"), "{err}");
    let err = refused(&[
        "calibrate",
        "--data",
        &fit,
        "--terrain",
        "flat",
        "--every",
        "0",
        "--out",
        path(&out),
    ]);
    assert!(err.contains("--every"), "{err}");
    let junk = dir.path().join("junk.csv");
    std::fs::write(&junk, "t,x,y\n1,2,3\n").unwrap();
    let err = refused(&[
        "calibrate",
        "--data",
        path(&junk),
        "--terrain",
        "flat",
        "--out",
        path(&out),
    ]);
    assert!(err.contains("theta"), "{err}");
    let short = dir.path().join("short.csv");
    std::fs::write(
        &short,
        "t,x,y,theta,v,omega\n0,1,1,0,0.3,0\n0.1,1.03,1,0,0.3,0\n",
    )
    .unwrap();
    let err = refused(&[
        "calibrate",
        "--data",
        path(&short),
        "--terrain",
        "flat",
        "--out",
        path(&out),
    ]);
    assert!(err.contains("at least 10"), "{err}");
    // A drive 50 m east of the terrain named: not this ground.
    let far = dir.path().join("far.csv");
    let text = std::fs::read_to_string(format!("{FIXTURES}/flat-check.csv")).unwrap();
    let moved: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(k, l)| {
            if k == 0 {
                return l.to_string();
            }
            let mut f: Vec<String> = l.split(',').map(str::to_string).collect();
            f[1] = (f[1].parse::<f64>().unwrap() + 50.0).to_string();
            f.join(",")
        })
        .collect();
    std::fs::write(&far, moved.join("\n")).unwrap();
    let err = refused(&[
        "calibrate",
        "--data",
        &format!("{}@flat", path(&far)),
        "--out",
        path(&out),
    ]);
    assert!(
        err.contains("start points put the robot on the ground of flat"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written on bad input");
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "[[1.0, 0.3]]").unwrap();
    let err = refused(&[
        "simulate",
        "--terrain",
        "flat",
        "--script",
        path(&bad),
        "--out",
        path(&out),
    ]);
    assert!(err.contains("segment 0") && err.contains("three"), "{err}");
}

/// The predictor against the simulated robot itself (the same model, so what this measures
/// is the predictor's shortcuts): `calibrate`'s before-figures at 3 s. At the simulator's
/// own step the two agree within centimetres on level ground and on the `moderate` hills
/// alike (a 120 s calibration drive). At the live predictor's 1/20 s step they do on level
/// ground; on the hills, over a 300 s drive, it strays more (docs/architecture.md, "On hills the 1/20 s
/// step costs some fidelity": 3.0 / 9.2 cm median / 95th percentile). A gripping track's
/// pull-back at a fixed share per step, five times looser at 1/20 s than at 1/100 s, made
/// that 5.3 / 14.0 cm, which the last check fails.
#[test]
fn on_the_hills_the_live_predictors_step_strays_from_the_simulated_robot() {
    let dir = tempfile::tempdir().unwrap();
    let drive = script_with(dir.path(), 120.0, &["--seed", "3"]);
    let flat_log = simulated(dir.path(), &drive, None, "flat");
    let hills_log = simulated(dir.path(), &drive, None, "moderate");
    let errors = |log: &Path, terrain: &str, exact: bool| {
        let mut args = vec!["--fit", "separation", "--max-evaluations", "1"];
        if exact {
            args.push("--exact-physics");
        }
        let r = calibrated(log, terrain, &args, &dir.path().join("fitted.json"));
        let b = &r["fit"]["before"];
        let (median, p95) = (
            b["median_3s_m"].as_f64().unwrap(),
            b["p95_3s_m"].as_f64().unwrap(),
        );
        eprintln!(
            "{terrain}, exact physics {exact}: median {median:.3} m, p95 {p95:.3} m over {}",
            b["n"]
        );
        assert!(b["n"].as_u64().unwrap() >= 40, "{b}");
        (median, p95)
    };
    let flat = errors(&flat_log, "flat", false);
    let hills_exact = errors(&hills_log, "moderate", true);
    assert!(flat.0 < 0.015 && flat.1 < 0.03, "level ground: {flat:?}");
    assert!(
        hills_exact.0 < 0.015 && hills_exact.1 < 0.03,
        "hills at the simulator's step: {hills_exact:?}"
    );
    // A 120 s drive's 45 starts put its 95th percentile on two or three predictions: the
    // live step's loss is judged over a longer drive.
    let long = dir.path().join("long");
    std::fs::create_dir(&long).unwrap();
    let drive = script_with(&long, 300.0, &["--seed", "11"]);
    let hills = errors(
        &simulated(&long, &drive, None, "moderate"),
        "moderate",
        false,
    );
    assert!(
        hills.0 < 0.045 && hills.1 < 0.115,
        "hills at the live step: {hills:?}"
    );
}
