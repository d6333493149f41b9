//! The `tracksight` binary as a user runs it: bad input exits 2 with a message, and
//! Ctrl-C (SIGINT) or SIGTERM shuts the server down cleanly.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn exe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tracksight"))
}

#[test]
fn bad_flags_and_files_exit_2_with_a_message() {
    let out = exe()
        .args(["serve", "--terrain", "atlantis"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("atlantis") && err.contains("disaster-site"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.terrain.json");
    std::fs::write(
        &bad,
        r#"{"name": "bad", "resolution": -1, "heights": [[0,0],[0,0]], "friction": 0.5}"#,
    )
    .unwrap();
    let out = exe()
        .args(["serve", "--terrain", bad.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.terrain.json") && err.contains("resolution"),
        "{err}"
    );

    let out = exe().args(["serve", "--start", "north"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "clap refuses a bad pose");
    let out = exe()
        .args([
            "serve",
            "--terrain",
            "flat",
            "--start",
            "50,50,0",
            "--bind",
            "127.0.0.1:0",
        ])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("off the terrain"));
}

#[test]
fn shuts_down_cleanly_on_sigint_and_sigterm() {
    for signal in ["-INT", "-TERM"] {
        let mut child = exe()
            .args(["serve", "--terrain", "flat", "--bind", "127.0.0.1:0"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Wait for the banner: the server is up.
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let banner = lines.next().expect("a banner line").unwrap();
        assert!(
            banner.contains("dashboard on http://127.0.0.1:"),
            "{banner}"
        );
        let status = Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let deadline = Instant::now() + Duration::from_secs(10);
        let code = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s.code();
            }
            assert!(Instant::now() < deadline, "no exit within 10 s of {signal}");
            std::thread::sleep(Duration::from_millis(20));
        };
        assert_eq!(code, Some(0), "exit status after {signal}");
    }
}

#[test]
fn predict_prints_one_json_document() {
    let out = exe()
        .args([
            "predict",
            "--terrain",
            "disaster-site",
            "--pose",
            "9.5,6.3,1.5708",
            "--cmd",
            "0.5,0",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("one JSON document on stdout");
    assert_eq!(v["verdict"], "collision", "{v}");
    assert_eq!(v["failure"]["kind"], "collision");
    for k in ["t", "x", "y"] {
        assert!(v["failure"][k].is_number());
    }
    let traj = v["trajectory"].as_array().unwrap();
    for k in ["t", "x", "y", "z", "roll", "pitch", "yaw"] {
        assert!(traj[0][k].is_number(), "trajectory point lacks {k}");
    }
    assert!(v["compute_ms"].as_f64().unwrap() > 0.0);
    let out = exe()
        .args([
            "predict",
            "--terrain",
            "flat",
            "--pose",
            "3,3,0",
            "--cmd",
            "0.5,0",
            "--horizon",
            "2",
        ])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["verdict"], "ok");
    assert!(
        (v["trajectory"].as_array().unwrap().last().unwrap()["t"]
            .as_f64()
            .unwrap()
            - 2.0)
            .abs()
            < 1e-6
    );
    let out = exe()
        .args([
            "predict",
            "--terrain",
            "flat",
            "--pose",
            "30,3,0",
            "--cmd",
            "0.5,0",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("off the terrain"));
}
