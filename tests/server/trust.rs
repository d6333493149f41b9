//! The live trust figure: every prediction compared with where the robot then went. When
//! the robot is the predictor's model, 3 s predictions land within centimetres; when it is
//! not (the embedded robot with another description, `--sim-robot`) the figure rises past
//! the mismatch line and says so, and a recording of that drive calibrates the model back
//! toward the robot.

use super::*;

/// An operator's manoeuvres, each undone by the next (so the robot stays near its start):
/// arcs, turns on the spot and straight runs, 3 s each.
const MANOEUVRES: [(f64, f64); 6] = [
    (0.3, 0.7),
    (-0.3, -0.7),
    (0.0, 0.9),
    (0.0, -0.9),
    (0.4, 0.0),
    (-0.4, 0.0),
];

/// Drives the manoeuvres until a prediction carries a trust figure of at least `n`
/// comparisons and `secs` have passed; returns that prediction.
async fn driven(server: &Server, n: u64, secs: f64) -> Value {
    let mut c = Client::connect(server).await;
    c.take_control().await;
    let began = Instant::now();
    let mut seq = 0u64;
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    loop {
        let k = (began.elapsed().as_secs_f64() / 3.0) as usize % MANOEUVRES.len();
        let (v, w) = MANOEUVRES[k];
        tokio::select! {
            _ = tick.tick() => {
                seq += 1;
                c.send(json!({"type": "cmd", "v": v, "w": w, "seq": seq})).await;
            }
            m = c.next_or_close(S) => {
                let m = m.expect("the server stays up");
                let counted = m["trust"]["errors"]["n"].as_u64().unwrap_or(0);
                if m["type"] == "prediction" && counted >= n && began.elapsed().as_secs_f64() >= secs {
                    return m;
                }
            }
        }
        assert!(
            began.elapsed() < 60 * S,
            "no trust figure of {n} comparisons in 60 s"
        );
    }
}

/// A robot description in `dir` that turns about 45 % of the commanded yaw rate (its
/// drive makes track speeds for a 0.10 m separation where its tracks are 0.23 m apart).
fn stiff_robot(dir: &std::path::Path) -> String {
    let other = dir.join("stiff.json");
    let mut d: Value = serde_json::from_str(tracksight::robot::DEFAULT_ROBOT_JSON).unwrap();
    d["name"] = json!("STORM with stiff tracks");
    d["tracks"]["separation_m"] = json!(0.10);
    std::fs::write(&other, d.to_string()).unwrap();
    other.to_str().unwrap().into()
}

/// The trust figure [`driven`] ends on.
async fn trust_after_driving(server: &Server, n: u64, secs: f64) -> Value {
    driven(server, n, secs).await["trust"].clone()
}

fn p95_3s(trust: &Value) -> f64 {
    trust["errors"]["p95_3s_m"].as_f64().expect("a figure")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_trust_figure_stays_low_for_the_model_and_rises_for_a_robot_that_is_not_it() {
    // The robot is the model (only the simulator's finer physics and noise differ).
    let server = Server::flat().await;
    let same = trust_after_driving(&server, 40, 0.0).await;
    server.stop().await.unwrap();
    eprintln!("same robot: {same}");
    assert!(p95_3s(&same) < 0.15, "{same}");
    assert_eq!(same["mismatch"], false, "{same}");
    assert!(
        same["replayed"].as_u64().unwrap() > 0,
        "changed commands are replayed: {same}"
    );

    // A robot that turns much less than the model for the same command, recorded, with the
    // model as it is (no online adaptation).
    let dir = tempfile::tempdir().unwrap();
    let other = stiff_robot(dir.path());
    let rec = dir.path().join("rec");
    let server = Server::start(ServeArgs {
        sim_robot: Some(other),
        adapt: Some(false),
        ..recording_to(&rec)
    })
    .await;
    let off = trust_after_driving(&server, 40, 30.0).await;
    server.stop().await.unwrap();
    eprintln!("other robot: {off}");
    assert!(
        p95_3s(&off) > 0.2 && p95_3s(&off) > 2.0 * p95_3s(&same),
        "{off}"
    );
    assert_eq!(off["mismatch"], true, "{off}");

    // The recording of that drive calibrates the model toward the robot.
    let file = std::fs::read_dir(&rec)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .expect("a recording");
    // The figure is recorded with the predictions it rode on.
    let log = tracksight::replay::Log::read(&file).expect("a readable recording");
    let recorded = log
        .messages
        .iter()
        .filter(|m| m.topic == "/prediction")
        .filter_map(|m| serde_json::from_str::<Value>(&m.text).ok())
        .filter(|p| p["trust"]["mismatch"] == true)
        .count();
    assert!(recorded > 0, "no recorded prediction carries the mismatch");
    let fitted = dir.path().join("fitted.json");
    let out = crate::cli::exe()
        .args([
            "calibrate",
            "--data",
            file.to_str().unwrap(),
            "--fit",
            "separation",
        ])
        .args(["--max-evaluations", "30", "--out", fitted.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("calibrated from the recording: {}", report["params"]);
    let sep = report["params"]["tracks.separation_m"]["value"]
        .as_f64()
        .unwrap();
    assert!(
        sep < 0.15,
        "toward the robot's 0.10 from the model's 0.23: {sep}"
    );
    // The held-out quarter's 3 s error as the calibration weighs it: the position plus
    // 0.25 m per radian of heading. The separation shows in the heading: the held-out
    // windows may be turns on the spot, which hardly move the robot (5 mm) but turn it
    // half a radian wrong before.
    let error = |when: &str| {
        let h = &report["held_out"][when];
        h["median_3s_m"].as_f64().unwrap() + 0.25 * h["median_3s_heading_rad"].as_f64().unwrap()
    };
    assert!(
        error("after") < 0.6 * error("before"),
        "{}",
        report["held_out"]
    );
}

/// Online adaptation (on by default for a `--sim-robot` unlike the model): driving the
/// robot that turns at 45 % of its commands, the predictions learn it. The figure says
/// what was learnt, and the same predictions by the unadapted model land far worse.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn predictions_adapt_to_a_robot_that_turns_less_than_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(ServeArgs {
        sim_robot: Some(stiff_robot(dir.path())),
        terrain: Some("flat".into()),
        ..ServeArgs::default()
    })
    .await;
    let p = driven(&server, 40, 40.0).await;
    let trust = p["trust"].clone();
    server.stop().await.unwrap();
    eprintln!("adapted: {}\ntrust: {trust}", p["adapted"]);
    let a = &p["adapted"];
    assert_eq!(a["ready"], true, "{a}");
    let turns = a["turn_ratio"].as_f64().expect("a turn ratio");
    assert!((0.15..0.7).contains(&turns), "{a}");
    assert!(a["point_turn_gain"].as_f64().unwrap() < 0.8, "{a}");
    // The window still holds the predictions of the first seconds, before it had learnt.
    let (after, before) = (&trust["errors"], &trust["unadapted"]);
    assert!(before["n"].as_u64().unwrap() >= 10, "{trust}");
    let at = |e: &Value, k: &str| e[k].as_f64().expect("a figure");
    for k in ["median_3s_heading_rad", "p95_3s_m"] {
        assert!(at(after, k) < 0.8 * at(before, k), "{k}: {trust}");
    }
    assert!(
        at(after, "median_3s_heading_rad") < 0.6 * at(before, "median_3s_heading_rad"),
        "{trust}"
    );
}
