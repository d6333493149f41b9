//! MCAP recording: throughput, and what one `record` call costs whoever makes it (the
//! websocket's command handler does, before forwarding the command); `cargo bench --bench
//! record`. Prints medians over repeated runs. With `--record-ros2`: the same throughput for
//! `nav_msgs/msg/Odometry` in CDR, encoded by the caller.

use std::time::{Duration, Instant};
use tracksight::record::{RecordParams, Recorder};

fn telemetry(k: u64) -> serde_json::Value {
    serde_json::json!({
        "type": "telemetry", "t": k as f64 * 0.02, "robot_t": k as f64 * 0.02,
        "pose": {"x": 1.0, "y": 2.0, "z": 0.1, "roll": 0.01, "pitch": 0.02, "yaw": 0.3},
        "twist": {"v": 0.3, "w": 0.1}, "cmd": {"v": 0.3, "w": 0.1}, "cmd_source": "operator",
        "cmd_seq": k, "mode": "manual", "age_ms": 12, "link": "ok", "controller": 1, "estop": false,
        // What a live server's telemetry leaves null, cut out on the way to the file.
        "battery": null, "imu": null, "estop_by": null, "link_error": null, "pose_jump": null
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let dir = tempfile::tempdir().expect("temp dir");
    let n = 100_000u64;
    let mut rates = Vec::new();
    for run in 0..5 {
        let (rec, thread) = Recorder::start(RecordParams {
            queue: n as usize,
            ..RecordParams::new(dir.path().join(format!("run{run}")))
        })
        .expect("recorder");
        let msgs: Vec<_> = (0..n).map(telemetry).collect();
        let t0 = Instant::now();
        for (k, m) in msgs.iter().enumerate() {
            rec.record("/telemetry", k as u64, m);
        }
        drop(rec);
        thread.join().expect("thread").expect("recording");
        rates.push(n as f64 / t0.elapsed().as_secs_f64());
    }
    println!(
        "recording throughput: {:.0} telemetry messages/s to a zstd MCAP file (median of 5 runs of {n})",
        median(rates)
    );

    // ROS 2's typed channels (`--record-ros2`): each message CDR-encoded by the caller.
    use tracksight::record::ros2;
    let mut rates = Vec::new();
    for run in 0..5 {
        let (rec, thread) = Recorder::start(RecordParams {
            queue: n as usize,
            ros2: ros2::Ros2Record::Also,
            ..RecordParams::new(dir.path().join(format!("ros2-{run}")))
        })
        .expect("recorder");
        let pose = tracksight::geom::Pose {
            x: 1.0,
            y: 2.0,
            z: 0.1,
            roll: 0.01,
            pitch: 0.02,
            yaw: 0.3,
        };
        let tf = tracksight::protocol::foxglove::frames::robot(0, &pose, None);
        let t0 = Instant::now();
        for k in 0..n {
            let odom = ros2::Odometry::of(k, &tf[1], tracksight::geom::Twist::new(0.3, 0.1));
            rec.record_ros2(ros2::Channel::Odom, k, &odom);
        }
        drop(rec);
        thread.join().expect("thread").expect("recording");
        rates.push(n as f64 / t0.elapsed().as_secs_f64());
    }
    println!(
        "ROS 2 recording throughput: {:.0} nav_msgs/Odometry messages/s in CDR (median of 5 runs of {n})",
        median(rates)
    );

    // The cost of one record call at full rate (a 50 Hz robot plus everything else), as
    // the command path pays it: serialise and try_send.
    let (rec, thread) =
        Recorder::start(RecordParams::new(dir.path().join("latency"))).expect("recorder");
    let cmd =
        serde_json::json!({"type": "cmd", "source": "client 1", "v": 0.3, "w": 0.1, "seq": 1});
    let mut costs = Vec::new();
    for k in 0..20_000u64 {
        // Background load: telemetry and predictions as a busy server records them.
        rec.record("/telemetry", k, &telemetry(k));
        let t0 = Instant::now();
        rec.record("/cmd", k, &cmd);
        costs.push(t0.elapsed().as_secs_f64() * 1e6);
        if k % 1000 == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let dropped = rec
        .stats()
        .dropped
        .load(std::sync::atomic::Ordering::Relaxed);
    drop(rec);
    thread.join().expect("thread").expect("recording");
    costs.sort_by(f64::total_cmp);
    println!(
        "added latency on the command path per recorded command: median {:.2} µs, p99 {:.2} µs, max {:.1} µs ({dropped} dropped)",
        costs[costs.len() / 2],
        costs[costs.len() * 99 / 100],
        costs[costs.len() - 1]
    );
}
