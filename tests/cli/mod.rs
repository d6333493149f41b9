//! The `tracksight` binary as a user runs it: bad input exits 2 with a message, and
//! Ctrl-C (SIGINT) or SIGTERM shuts the server down cleanly.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

pub(crate) fn exe() -> Command {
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

    // Without a subcommand the flags are serve's.
    let err = refused(&["--terrain", "atlantis"]);
    assert!(err.contains("atlantis"), "{err}");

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

/// Runs a subcommand that prints one JSON document; asserts it succeeded.
pub(crate) fn json_of(args: &[&str]) -> serde_json::Value {
    let out = exe().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{args:?}: {err}");
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{args:?}: not JSON: {e}"))
}

/// Runs a command that must be refused as bad input: exit 2 and a message, no panic.
pub(crate) fn refused(args: &[&str]) -> String {
    let out = exe().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(
        !err.contains("panicked") && err.len() > 20,
        "{args:?}: {err}"
    );
    err
}
#[test]
fn terrain_collect_writes_labelled_csvs_for_each_material() {
    let dir = tempfile::tempdir().unwrap();
    let d = json_of(&[
        "terrain",
        "collect",
        "--out",
        dir.path().to_str().unwrap(),
        "--seconds",
        "10",
        "--seeds",
        "1",
    ]);
    let files = d["files"].as_array().unwrap();
    assert_eq!(files.len(), 4, "{d}");
    for (f, label) in files
        .iter()
        .zip(["asphalt", "vinyl", "artificial-turf", "grass-gravel"])
    {
        let text = std::fs::read_to_string(f.as_str().unwrap()).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("t,x,y,theta,v,omega,label,roll,pitch"));
        let rows: Vec<&str> = lines.collect();
        assert!(rows.len() > 450, "{f}: {} rows", rows.len());
        assert!(
            rows.iter().all(|r| r.split(',').nth(6) == Some(label)),
            "{f}"
        );
    }
    refused(&[
        "terrain",
        "collect",
        "--out",
        dir.path().to_str().unwrap(),
        "--seconds",
        "1",
    ]);
}

/// The first line `serve` prints, "tracksight: dashboard on http://ADDR ...", with `env`
/// set and `args` given; the server is killed after.
fn dashboard_line(args: &[&str], env: &[(&str, &str)]) -> String {
    use std::io::BufRead;
    let mut child = exe()
        .args(["serve", "--terrain", "flat"])
        .args(args)
        .envs(env.iter().copied())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    let line = lines
        .find_map(|l| l.ok().filter(|l| l.contains("dashboard on")))
        .unwrap_or_default();
    child.kill().unwrap();
    child.wait().unwrap();
    line
}

/// `--bind` takes a host name as well as an address, and `TRACKSIGHT_BIND` sets it when no
/// `--bind` is given (a container's arguments then do not drop it); a name that resolves
/// to nothing is refused with a message.
#[test]
fn serve_binds_a_host_name_or_the_address_in_tracksight_bind() {
    let named = dashboard_line(&["--bind", "localhost:0"], &[]);
    assert!(
        named.contains("http://127.0.0.1:") || named.contains("http://[::1]:"),
        "{named}"
    );
    let from_env = dashboard_line(&[], &[("TRACKSIGHT_BIND", "127.0.0.1:0")]);
    assert!(from_env.contains("http://127.0.0.1:"), "{from_env}");
    assert!(!from_env.contains(":8080"), "{from_env}");
    let err = refused(&["serve", "--bind", "no-such-host.invalid:80"]);
    assert!(err.contains("expected HOST:PORT"), "{err}");
}

/// `tracksight health` (the container's HEALTHCHECK) asks a running server on the address
/// `TRACKSIGHT_BIND` names (an all-interfaces one on loopback): 0 and the server's answer
/// while it is healthy, 1 and why once nothing answers.
#[test]
fn health_says_whether_the_server_answers_healthy() {
    use std::io::BufRead;
    let mut child = exe()
        .args(["serve", "--terrain", "flat", "--bind", "127.0.0.1:0"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    let line = lines
        .find_map(|l| l.ok().filter(|l| l.contains("dashboard on")))
        .unwrap_or_default();
    let addr = line
        .split("http://")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .to_string();
    let port = addr.rsplit(':').next().unwrap().to_string();
    let health = |bind: &str| {
        exe()
            .arg("health")
            .env("TRACKSIGHT_BIND", bind)
            .output()
            .unwrap()
    };
    // Healthy once the embedded robot's link is up: asked until then, for up to 20 s.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    let ok = loop {
        let out = health(&addr);
        if out.status.success() {
            break out;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "never healthy: {}",
            String::from_utf8_lossy(&out.stdout)
        );
        std::thread::sleep(std::time::Duration::from_millis(200));
    };
    let said: serde_json::Value = serde_json::from_slice(&ok.stdout).unwrap();
    assert_eq!(said["status"], "ok", "{said}");
    assert_eq!(said["terrain"], "flat", "{said}");
    assert!(health(&format!("0.0.0.0:{port}")).status.success());
    child.kill().unwrap();
    child.wait().unwrap();
    let down = health(&addr);
    assert_eq!(down.status.code(), Some(1));
    let err = String::from_utf8_lossy(&down.stderr);
    assert!(
        err.contains("tracksight health") && err.contains(&addr),
        "{err}"
    );
    let bad = exe().args(["health", "--timeout", "-1"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
}

mod calibrate;
mod plan;
mod recording;
mod study;
mod tracking;
mod traversability;
