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

fn points(v: &serde_json::Value) -> Vec<(f64, f64)> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let a = p.as_array().unwrap();
            let n = a.len();
            // waypoints are [x, y]; a drive's path is [t, x, y].
            (a[n - 2].as_f64().unwrap(), a[n - 1].as_f64().unwrap())
        })
        .collect()
}

/// On the seed's ridge (4.5) the kinematic plan goes straight over the ridge; the physics
/// plan finds the ridge infeasible and goes through the saddle near x = 4.3. Driving them,
/// the kinematic plan fails at the ridge and the physics plan arrives.
#[test]
fn on_the_ridge_the_physics_planner_goes_through_the_saddle_and_arrives() {
    let common = [
        "--terrain",
        "ridge",
        "--start",
        "1.0,0.8",
        "--goal",
        "1.0,4.7",
    ];
    let kin = json_of(&[&["plan"][..], &common, &["--kinematic"]].concat());
    let phy = json_of(&[&["plan"][..], &common].concat());
    assert_eq!(kin["found"], true);
    assert_eq!(phy["found"], true);
    assert_eq!(kin["edges_simulated"], 0);
    assert!(phy["edges_simulated"].as_u64().unwrap() > 10, "{phy}");
    // Where each crosses the ridge (y 2.5..3.0).
    let crossing = |plan: &serde_json::Value| {
        points(&plan["waypoints"])
            .into_iter()
            .filter(|p| p.1 > 2.4 && p.1 < 3.1)
            .collect::<Vec<_>>()
    };
    let (ck, cp) = (crossing(&kin), crossing(&phy));
    assert!(
        !ck.is_empty() && ck.iter().all(|p| p.0 < 2.0),
        "kinematic: {ck:?}"
    );
    assert!(
        !cp.is_empty() && cp.iter().all(|p| (p.0 - 4.3).abs() < 0.6),
        "physics: {cp:?}"
    );
    assert!(phy["length"].as_f64().unwrap() > kin["length"].as_f64().unwrap() + 2.0);

    let start = [
        "--terrain",
        "ridge",
        "--start",
        "1.0,0.8,1.571",
        "--goal",
        "1.0,4.7",
    ];
    let d_phy = json_of(&[&["drive"][..], &start, &["--planner", "physics"]].concat());
    assert_eq!(d_phy["reached"], true, "{}", d_phy["failure"]);
    assert!(d_phy["failure"].is_null());
    let end = *points(&d_phy["path"]).last().unwrap();
    assert!((end.0 - 1.0).hypot(end.1 - 4.7) < 0.3, "{end:?}");
    let d_kin = json_of(&[&["drive"][..], &start, &["--planner", "kinematic"]].concat());
    assert_eq!(d_kin["reached"], false);
    let kind = d_kin["failure"]["kind"].as_str().unwrap();
    assert!(["stuck", "tipover"].contains(&kind), "{}", d_kin["failure"]);
    let y = d_kin["failure"]["y"].as_f64().unwrap();
    assert!(
        y > 2.0 && y < 3.0,
        "fails at the ridge: {}",
        d_kin["failure"]
    );
}

/// On the seed's moderate terrain (4.4) the physics planner matches the kinematic one:
/// every edge of the shortest path is drivable.
#[test]
fn on_moderate_terrain_both_planners_give_the_same_path_length() {
    for (start, goal) in [("0.6,0.6", "3.4,3.4"), ("0.6,3.4", "3.4,0.6")] {
        let args = [
            "plan",
            "--terrain",
            "moderate",
            "--start",
            start,
            "--goal",
            goal,
        ];
        let phy = json_of(&args);
        let kin = json_of(&[&args[..], &["--kinematic"]].concat());
        assert_eq!(phy["found"], true);
        assert!(phy["edges_simulated"].as_u64().unwrap() > 0);
        let (lp, lk) = (
            phy["length"].as_f64().unwrap(),
            kin["length"].as_f64().unwrap(),
        );
        assert!(
            (lp - lk).abs() < 1e-9,
            "{start} -> {goal}: physics {lp} m, kinematic {lk} m"
        );
    }
}

#[test]
fn plan_and_drive_refuse_bad_input_with_exit_2() {
    for args in [
        &[
            "plan",
            "--terrain",
            "ridge",
            "--start",
            "1,1",
            "--goal",
            "9,9",
        ][..],
        &[
            "plan",
            "--terrain",
            "ridge",
            "--start",
            "1,1",
            "--goal",
            "2,2",
            "--resolution",
            "0",
        ],
        &[
            "drive",
            "--terrain",
            "ridge",
            "--start",
            "1,1,0",
            "--goal",
            "2,2",
            "--timeout",
            "-3",
        ],
        &[
            "drive",
            "--terrain",
            "ridge",
            "--start",
            "1,1,0",
            "--goal",
            "2,2",
            "--controller",
            "magic",
        ],
        &[
            "plan",
            "--terrain",
            "ridge",
            "--start",
            "1,1",
            "--goal",
            "2,2",
            "--cost",
            "1,-1,0",
        ],
        &[
            "drive",
            "--terrain",
            "ridge",
            "--start",
            "1,1,0",
            "--goal",
            "2,2",
            "--explore",
            "0.1",
        ],
    ] {
        refused(args);
    }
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

/// Explore mode: the planner starts blind (unknown ground is assumed passable) and learns
/// the ground around the robot at every waypoint; it still gets there, over the culvert
/// road of the disaster site.
#[test]
fn drive_in_explore_mode_learns_the_ground_and_arrives() {
    let d = json_of(&[
        "drive",
        "--terrain",
        "disaster-site",
        "--start",
        "2,5.5,0",
        "--goal",
        "12,5.5",
        "--explore",
        "2.5",
    ]);
    assert_eq!(d["reached"], true, "{}", d["failure"]);
    assert!(
        d["plans"].as_u64().unwrap() > 5,
        "replans at waypoints: {}",
        d["plans"]
    );
    assert!(d["edges_simulated"].as_u64().unwrap() > 0);
}

/// `drive --map live`: the planner starts blind and the robot maps the ground with its depth
/// camera. Facing the road barrier from 4.9 m (beyond the camera's 4 m), the first plan runs
/// straight through it; the robot sees it, replans as it maps, goes round its end and
/// reaches the goal behind it, never inside it.
#[test]
fn drive_on_a_live_map_replans_round_the_barrier_it_had_not_seen() {
    let d = json_of(&[
        "drive",
        "--terrain",
        "disaster-site",
        "--start",
        "9.5,2.5,1.5708",
        "--goal",
        "9.5,9.5",
        "--map",
        "live",
        "--timeout",
        "90",
    ]);
    assert_eq!(d["reached"], true, "{}", d["failure"]);
    // The barrier: 1.8 x 0.4 m centred at (9.5, 7.6).
    let inside = |x: f64, y: f64| (x - 9.5).abs() < 0.9 && (y - 7.6).abs() < 0.2;
    let first = d["waypoints"].as_array().unwrap();
    assert!(
        first
            .iter()
            .any(|w| inside(w[0].as_f64().unwrap(), w[1].as_f64().unwrap())),
        "the first plan did not know the barrier: {first:?}"
    );
    assert!(
        d["plans"].as_u64().unwrap() > 2,
        "replanned as it mapped: {}",
        d["plans"]
    );
    never_through_the_barrier(&d);
    assert!(
        d["mapped_cells"].as_u64().unwrap() > 5000,
        "{}",
        d["mapped_cells"]
    );
    // Both ways of learning the ground at once are refused.
    let out = exe()
        .args([
            "drive",
            "--terrain",
            "flat",
            "--start",
            "1,1,0",
            "--goal",
            "3,3",
            "--map",
            "live",
            "--explore",
            "2",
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

/// Asserts a drive's path never enters the disaster site's road barrier (1.8 x 0.4 m
/// centred at (9.5, 7.6)).
pub(crate) fn never_through_the_barrier(drive: &serde_json::Value) {
    for p in drive["path"].as_array().unwrap() {
        let (x, y) = (p[1].as_f64().unwrap(), p[2].as_f64().unwrap());
        assert!(
            !((x - 9.5).abs() < 0.9 && (y - 7.6).abs() < 0.2),
            "the robot drove through the barrier at ({x:.2}, {y:.2})"
        );
    }
}

/// The seed's slip experiment (5.4, Fig. 5.8) on the four pads, for squares of 2 to 5 m:
/// both controllers complete the square; ADRC's mean cross-track error is at least 25 %
/// below PD's on at least three pads and never more than 5 % above it on the fourth.
#[test]
fn adrc_beats_pd_on_the_material_pads_for_any_square_from_2_to_5_m() {
    let pads = ["pad-asphalt", "pad-vinyl", "pad-turf", "pad-grass-gravel"];
    for side in ["2", "3.3", "4.1", "5"] {
        let results: Vec<(String, f64)> = std::thread::scope(|s| {
            let handles: Vec<_> = pads
                .iter()
                .map(|pad| {
                    s.spawn(move || {
                        let d = json_of(&[
                            "eval-tracking",
                            "--terrain",
                            pad,
                            "--controller",
                            "both",
                            "--square",
                            side,
                        ]);
                        assert_eq!(d["pd"]["completed"], true, "{pad} {side} m: {d}");
                        assert_eq!(d["adrc"]["completed"], true, "{pad} {side} m: {d}");
                        (pad.to_string(), d["mcte_reduction"].as_f64().unwrap())
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let better = results.iter().filter(|(_, r)| *r >= 0.25).count();
        assert!(better >= 3, "{side} m square: MCTE reductions {results:?}");
        assert!(
            results.iter().all(|(_, r)| *r >= -0.05),
            "{side} m square: ADRC worse somewhere: {results:?}"
        );
    }
}

#[test]
fn eval_tracking_writes_the_plot_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("turf.svg");
    let d = json_of(&[
        "eval-tracking",
        "--terrain",
        "pad-turf",
        "--controller",
        "adrc",
        "--square",
        "2",
        "--trials",
        "2",
        "--plot",
        svg.to_str().unwrap(),
    ]);
    assert_eq!(d["trials"], 2);
    for k in ["completed", "mcte", "energy", "time", "mcte_std"] {
        assert!(!d[k].is_null(), "{k} missing: {d}");
    }
    // The EKF is configurable from a file; a bad value is refused by name.
    let good = dir.path().join("ekf.json");
    std::fs::write(&good, r#"{"r": [0.002, 0.002, 0.0003], "q_aug": 1e-3}"#).unwrap();
    let d2 = json_of(&[
        "eval-tracking",
        "--terrain",
        "pad-turf",
        "--controller",
        "adrc",
        "--square",
        "2",
        "--ekf-config",
        good.to_str().unwrap(),
    ]);
    assert_eq!(d2["completed"], true, "{d2}");
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, r#"{"r": [0.002, -1, 0.0003]}"#).unwrap();
    let err = refused(&[
        "eval-tracking",
        "--terrain",
        "pad-turf",
        "--controller",
        "adrc",
        "--square",
        "2",
        "--ekf-config",
        bad.to_str().unwrap(),
    ]);
    assert!(err.contains("r[1]"), "{err}");
    std::fs::write(&bad, r#"{"qq": 1}"#).unwrap();
    let err = refused(&["serve", "--ekf-config", bad.to_str().unwrap()]);
    assert!(err.contains("qq"), "{err}");
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.starts_with("<svg") && text.contains("MCTE") && text.matches("<path").count() >= 3
    );
    for args in [
        &[
            "eval-tracking",
            "--terrain",
            "pad-turf",
            "--controller",
            "adrc",
            "--square",
            "9",
        ][..],
        &[
            "eval-tracking",
            "--terrain",
            "pad-turf",
            "--controller",
            "adrc",
            "--square",
            "2",
            "--plot",
            "x.png",
        ],
        &[
            "eval-tracking",
            "--terrain",
            "pad-turf",
            "--controller",
            "fuzzy",
            "--square",
            "2",
        ],
    ] {
        refused(args);
    }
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
mod recording;
mod study;
mod traversability;
