//! The reduced panel of issue 47 against the independent PyBullet robot
//! (`tests/peers/peer-robot/`, Bullet physics, not tracksight's): two corners of the panel,
//! light and slippery (7 kg, friction 0.4) and heavy and grippy (12 kg, 1.0), driven online
//! over robot-ws with adaptation on (`scripts/adapt-panel.py`), and offline, recorded drives
//! calibrated (`scripts/calibrate-panel.sh`). The scripts are the ones the README's full
//! panel comes from; here the drives are short and the bounds looser than the issue's
//! targets (3.5 cm median and 12 cm p95 at 3 s, point turns within 15 %).

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// `python3` can run the peer robot, or the test says how to make it.
fn peer_runs() {
    let ok = Command::new("python3")
        .args(["-c", "import pybullet, numpy, websockets"])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        ok,
        "the peer robot needs `python3 -m pip install pybullet numpy websockets` (.ci/run does it)"
    );
}

/// The online panel run of one robot with adaptation on, 30 s of an operator's random
/// commands and a point turn from rest: the script's figures.
fn online(mass: f64, mu: f64) -> Value {
    peer_runs();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("panel.json");
    let run = Command::new("python3")
        .arg(root().join("scripts/adapt-panel.py"))
        .args(["--exe", env!("CARGO_BIN_EXE_tracksight")])
        .args(["--panel", &format!("{mass}:{mu}"), "--adapt", "on"])
        .args(["--seconds", "30", "--ensemble", "1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "adapt-panel.py failed: {err}");
    let rows: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    eprintln!("{}", String::from_utf8_lossy(&run.stdout));
    rows[0].clone()
}

fn figure(v: &Value, path: &[&str]) -> f64 {
    path.iter()
        .fold(v, |v, k| &v[*k])
        .as_f64()
        .unwrap_or_else(|| panic!("no {path:?} in {v}"))
}

/// What both corners must show online: the learnt model trusted, its 3 s errors within
/// loose bounds, no worse than the same predictions unadapted, and a point turn from rest
/// predicted within a quarter of the robot's.
fn adapts_to(mass: f64, mu: f64) {
    let f = online(mass, mu);
    let trust = &f["trust"];
    assert_eq!(f["adapted"]["ready"], true, "nothing learnt: {f}");
    assert_eq!(trust["mismatch"], false, "{trust}");
    let median = figure(trust, &["errors", "median_3s_m"]);
    let p95 = figure(trust, &["errors", "p95_3s_m"]);
    assert!(median < 0.06 && p95 < 0.2, "{trust}");
    let unadapted = figure(trust, &["unadapted", "p95_3s_m"]);
    assert!(p95 < 1.25 * unadapted + 0.01, "{trust}");
    let robot = figure(&f, &["point_turn", "robot_rad"]);
    let predicted = figure(&f, &["point_turn", "predicted_rad"]);
    assert!(robot > 0.5, "the robot turned on the spot: {f}");
    assert!(
        (predicted - robot).abs() < 0.25 * robot,
        "point turn 3 s: robot {robot:.2} rad, predicted {predicted:.2}"
    );
}

#[test]
fn online_the_light_slippery_corner_is_predicted_within_bounds() {
    adapts_to(7.0, 0.4);
}

#[test]
fn online_the_heavy_grippy_corner_is_predicted_within_bounds() {
    adapts_to(12.0, 1.0);
}

/// Offline: three short drives of each corner to fit on and a fourth to check on. The fit
/// never makes the checked drive worse by more than its noise, and calibrate's verdict is
/// the 20 % rule on its own held-out quarters, said on stderr when it is "not improved".
#[test]
fn offline_calibration_of_both_corners_is_no_worse_and_says_when_it_did_not_help() {
    peer_runs();
    let dir = tempfile::tempdir().unwrap();
    let run = Command::new("bash")
        .arg(root().join("scripts/calibrate-panel.sh"))
        .arg(dir.path())
        .current_dir(root())
        .env("PANEL", "7:0.4 12:1.0")
        .env("DRIVE_S", "30")
        .env("EXE", env!("CARGO_BIN_EXE_tracksight"))
        .env("CALIBRATE_ARGS", "--max-evaluations 40")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "calibrate-panel.sh failed: {err}");
    eprintln!("{}", String::from_utf8_lossy(&run.stdout));
    for robot in ["m7-mu0.4", "m12-mu1.0"] {
        let d: PathBuf = dir.path().join(robot);
        let report: Value =
            serde_json::from_slice(&std::fs::read(d.join("report.json")).unwrap()).unwrap();
        let stderr = std::fs::read_to_string(d.join("stderr.txt")).unwrap();
        let check = &report["check"];
        let (before, after) = (
            figure(check, &["before", "median_3s_m"]),
            figure(check, &["after", "median_3s_m"]),
        );
        assert!(after < 0.03, "{robot}: {check}");
        assert!(after <= 1.15 * before + 0.002, "{robot}: {check}");
        let held = &report["held_out"];
        let gain = 1.0
            - figure(held, &["after", "median_3s_m"]) / figure(held, &["before", "median_3s_m"]);
        let improved = report["improved"].as_bool().expect("an `improved` verdict");
        assert_eq!(improved, gain >= 0.2 - 1e-9, "{robot}: {held}");
        assert_eq!(
            stderr.contains("the model cannot express how this robot moves"),
            !improved,
            "{robot}: {stderr}"
        );
        assert!(
            d.join("fitted.json").exists(),
            "{robot}: no description written"
        );
    }
}
