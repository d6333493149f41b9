//! Recording to MCAP and replaying it.

use super::*;

/// `serve --record DIR`: every topic the server produces or receives lands in an MCAP file
/// with JSON schemas, and a clean stop writes the summary. On a live map (`--map live`), so
/// that what the robot saw is there too: its depth images and the map.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_records_every_topic_to_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(ServeArgs {
        map: Some(tracksight::mapping::MapMode::Live),
        ..recording_to(dir.path())
    })
    .await;
    let mut c = Client::connect(&server).await;
    let (x0, y0) = crate::util::pose_xy(&c.live_telemetry().await);
    c.take_control().await;
    let mut seq = 0;
    hold(&mut c, 0.3, 0.2, 1.5, &mut seq).await;
    c.send(json!({"type": "mode", "mode": "warp"})).await;
    c.error("bad_field").await;
    c.wait_for(2 * S, "adrc", |v| v["type"] == "adrc").await;
    server.stop().await.expect("clean shutdown");

    let files: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let bytes = std::fs::read(&files[0]).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let (count, cmds) = every_topic_recorded(&bytes, seq);
    let stats = summary.stats.as_ref().expect("statistics");
    assert_eq!(stats.message_count as usize, count.values().sum::<usize>());
    independent_readers_read_the_same(&files[0], &count, &cmds, stats.message_count);
    the_scene_and_the_session_are_recorded(&bytes, &summary);
    the_frames_are_ros_tree(&bytes);
    the_live_map_replays_as_streamed(&files[0]).await;
    terrain_seen_makes_a_terrain_of_the_live_map(dir.path(), &files[0], (x0, y0)).await;
}

/// Reads every message of the recording (JSON, a JSON schema, wall-clock log times; /pose as
/// Foxglove's PoseInFrame), checks every topic is there and every command (`1..=seq`) in
/// order: the count per topic and the commands' sequence numbers.
fn every_topic_recorded(
    bytes: &[u8],
    seq: u64,
) -> (std::collections::BTreeMap<String, usize>, Vec<u64>) {
    let mut count = std::collections::BTreeMap::<String, usize>::new();
    let mut cmds = Vec::new();
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.message_encoding, "json");
        let schema = m.channel.schema.as_ref().expect("a schema");
        assert_eq!(schema.encoding, "jsonschema");
        assert!(
            m.log_time > 1_600_000_000_000_000_000,
            "log time is wall time"
        );
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        if m.channel.topic == "/cmd" {
            cmds.push(v["seq"].as_u64().unwrap());
        }
        if m.channel.topic == "/pose" {
            assert_eq!(schema.name, "foxglove.PoseInFrame");
            assert!(v["pose"]["orientation"]["w"].is_f64());
        }
        *count.entry(m.channel.topic.clone()).or_default() += 1;
    }
    for topic in [
        "/telemetry",
        "/pose",
        "/prediction",
        "/alert",
        "/cmd",
        "/control",
        "/mode",
        "/error",
        "/adrc",
        "/terrain_class",
        "/plan",
        "/tf",
        "/scene",
        "/map",
        "/depth",
        "/depth/calibration",
        "/grid",
        "/traversability",
        // The embedded robot's rear camera.
        "/camera/rear",
    ] {
        assert!(
            count.get(topic).copied().unwrap_or(0) > 0,
            "{topic}: {count:?}"
        );
    }
    assert_eq!(
        cmds,
        (1..=seq).collect::<Vec<_>>(),
        "every command, in order"
    );
    assert!(count["/telemetry"] > 30, "{count:?}");
    (count, cmds)
}

/// Python's `mcap`, Foxglove's stream reader and Python's `jsonschema` (against ours and
/// Foxglove's published schemas) read the recording at `file` as the mcap crate did.
fn independent_readers_read_the_same(
    file: &std::path::Path,
    count: &std::collections::BTreeMap<String, usize>,
    cmds: &[u64],
    message_count: u64,
) {
    // The independent reader (Python's `mcap` package, which .ci/run installs) sees the same.
    let py = crate::util::read_with_python(file);
    for (topic, n) in count {
        assert_eq!(
            py["topics"][topic].as_u64(),
            Some(*n as u64),
            "{topic}: {py}"
        );
    }
    assert_eq!(py["cmds"], json!(cmds));
    assert_eq!(py["summary_count"].as_u64(), Some(message_count));
    assert_eq!(
        py["schemas"]["/pose"],
        json!(["foxglove.PoseInFrame", "jsonschema", "json"])
    );
    // So does Foxglove's own stream reader, to the real footer.
    let fox = crate::util::read_with_foxglove_stream_reader(file);
    for (topic, n) in count {
        assert_eq!(
            fox["topics"][topic].as_u64(),
            Some(*n as u64),
            "{topic}: {fox}"
        );
    }
    assert_eq!(fox["footer"], true, "{fox}");
    // Every schema is one Foxglove's parser takes, and every message is valid by its
    // schema (Python's jsonschema, draft 7).
    for t in tracksight::record::topics() {
        let s: Value = serde_json::from_str(&t.schema).unwrap();
        tracksight::protocol::foxglove::check(&s).unwrap_or_else(|e| panic!("{}: {e}", t.name));
    }
    let valid = crate::util::validate_with_python_jsonschema(file);
    assert_eq!(valid["invalid"], json!({}), "{valid}");
    for (topic, n) in count {
        assert_eq!(valid["schemas"][topic], "ok", "{valid}");
        assert_eq!(
            valid["validated"][topic].as_u64(),
            Some(*n as u64),
            "{valid}"
        );
    }
    // Foxglove's own messages are what Foxglove publishes them as (`@foxglove/schemas`).
    assert_eq!(valid["published_invalid"], json!({}), "{valid}");
    for topic in [
        "/pose",
        "/tf",
        "/scene",
        "/depth",
        "/depth/calibration",
        "/grid",
    ] {
        assert_eq!(
            valid["published"][topic].as_u64(),
            Some(count[topic] as u64),
            "{topic}: {valid}"
        );
    }
}

/// `/tf` is the tree REP 105 defines, as Foxglove's 3D panel reads it: `map -> odom ->
/// base_link` with every telemetry message, composing to the recorded `/pose` (the embedded
/// robot's odometry is the map: `map -> odom` is the identity), and the cameras from their
/// mounts, the depth image in the optical frame its calibration names.
fn the_frames_are_ros_tree(bytes: &[u8]) {
    let mut pairs = std::collections::BTreeMap::<(String, String), usize>::new();
    let mut last_pose: Option<Value> = None;
    let mut checked = 0;
    let mut depth_frames = std::collections::BTreeSet::new();
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        match m.channel.topic.as_str() {
            "/pose" => last_pose = Some(v),
            "/tf" => {
                let key = (
                    v["parent_frame_id"].as_str().unwrap().to_string(),
                    v["child_frame_id"].as_str().unwrap().to_string(),
                );
                if key == ("map".into(), "odom".into()) {
                    assert_eq!(v["rotation"]["w"], 1.0, "{v}");
                    assert_eq!(v["translation"]["x"], 0.0, "{v}");
                }
                // odom -> base_link is the pose recorded just before it (map = odom here).
                if key == ("odom".into(), "base_link".into()) {
                    let p = last_pose.as_ref().expect("/pose before /tf");
                    for axis in ["x", "y", "z"] {
                        let (a, b) = (
                            v["translation"][axis].as_f64().unwrap(),
                            p["pose"]["position"][axis].as_f64().unwrap(),
                        );
                        assert!((a - b).abs() < 1e-9, "{axis}: {v} vs {p}");
                    }
                    checked += 1;
                }
                if key == ("base_link".into(), "depth_camera".into()) {
                    // The embedded STORM's depth camera: 0.1 m ahead, 0.4 m up.
                    assert_eq!(v["translation"]["z"], 0.4, "{v}");
                }
                *pairs.entry(key).or_default() += 1;
            }
            "/depth" | "/depth/calibration" => {
                depth_frames.insert(v["frame_id"].as_str().unwrap().to_string());
                if m.channel.topic == "/depth/calibration" {
                    assert!(v["K"][0].as_f64().unwrap() > 10.0, "{v}");
                    assert_eq!(v["K"].as_array().unwrap().len(), 9);
                }
            }
            _ => {}
        }
    }
    for (parent, child) in [
        ("map", "odom"),
        ("odom", "base_link"),
        ("base_link", "depth_camera"),
        ("depth_camera", "depth_camera_optical"),
        ("base_link", "rear_camera"),
        ("rear_camera", "rear_camera_optical"),
    ] {
        assert!(
            pairs.contains_key(&(parent.to_string(), child.to_string())),
            "{parent} -> {child}: {pairs:?}"
        );
    }
    assert!(checked > 30, "odom -> base_link checked {checked} times");
    assert_eq!(
        depth_frames.into_iter().collect::<Vec<_>>(),
        ["depth_camera_optical"]
    );
}

/// The scene (the terrain mesh and obstacles, and the predicted path) and the session's
/// metadata record are in the recording.
fn the_scene_and_the_session_are_recorded(bytes: &[u8], summary: &mcap::Summary) {
    // The scene: the terrain mesh and obstacles, and the predicted path.
    let mut ids = std::collections::BTreeSet::new();
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/scene" {
            let v: Value = serde_json::from_slice(&m.data).unwrap();
            for e in v["entities"].as_array().unwrap() {
                ids.insert(e["id"].as_str().unwrap().to_string());
            }
        }
    }
    for id in ["terrain", "obstacles", "prediction"] {
        assert!(ids.contains(id), "{id}: {ids:?}");
    }
    // And the session, as a metadata record.
    let session = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == "session")
        .expect("a session metadata record");
    let meta = mcap::read::metadata(bytes, session).unwrap();
    assert_eq!(meta.metadata["robot"], "STORM");
    assert!(meta.metadata["server"].starts_with("tracksight "));
}

/// Replayed, the live map comes back to the dashboard as it was streamed: the snapshot
/// first, then the tiles that changed.
async fn the_live_map_replays_as_streamed(file: &std::path::Path) {
    let replay = Server::replay(
        file,
        tracksight::replay::server::ReplayParams {
            speed: 4.0,
            paused: false,
        },
    )
    .await;
    let mut r = Client::connect_addr(replay.addr).await;
    let first = r
        .wait_for(5 * S, "the map's snapshot", |v| v["type"] == "map_tiles")
        .await;
    assert_eq!(
        first["full"],
        true,
        "{}",
        first["tiles"].as_array().map_or(0, Vec::len)
    );
    assert!(first["known_cells"].as_u64().unwrap() > 0);
    let later = r
        .wait_for(10 * S, "changed tiles", |v| {
            v["type"] == "map_tiles" && v["full"] == false
        })
        .await;
    assert!(
        later["known_cells"].as_u64() >= first["known_cells"].as_u64(),
        "{}",
        later["known_cells"]
    );
    replay.stop().await.unwrap();
}

/// `terrain seen` makes a terrain file of the recording at `file` that the predictor drives
/// on from the start `(x0, y0)`; a recording without a live map says what it lacks, exit 2.
async fn terrain_seen_makes_a_terrain_of_the_live_map(
    dir: &std::path::Path,
    file: &std::path::Path,
    (x0, y0): (f64, f64),
) {
    let out = dir.join("seen.terrain.json");
    let seen = crate::cli::json_of(&[
        "terrain",
        "seen",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(seen["seen_cells"].as_u64().unwrap() > 500, "{seen}");
    let pose = format!("{x0},{y0},0");
    let p = crate::cli::json_of(&[
        "predict",
        "--terrain",
        out.to_str().unwrap(),
        "--pose",
        &pose,
        "--cmd",
        "0.3,0",
    ]);
    assert!(p["trajectory"].as_array().unwrap().len() > 10, "{p}");
    // A recording without a live map says what it lacks, exit 2.
    let plain = tempfile::tempdir().unwrap();
    let s2 = Server::start(recording_to(plain.path())).await;
    Client::connect(&s2).await.live_telemetry().await;
    s2.stop().await.unwrap();
    let f = std::fs::read_dir(plain.path())
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let o = crate::cli::exe()
        .args([
            "terrain",
            "seen",
            f.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--map live"), "{err}");
}

/// The messages of a recording as the dashboard got them: (log time, topic, JSON text),
/// read with the mcap crate's own reader.
fn recorded_messages(path: &std::path::Path) -> Vec<(u64, String, String)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| !tracksight::replay::NOT_REPLAYED.contains(&m.channel.topic.as_str()))
        .map(|m| {
            (
                m.log_time,
                m.channel.topic.clone(),
                String::from_utf8(m.data.to_vec()).unwrap(),
            )
        })
        .collect()
}

/// The dashboard's record button (the `record` message) stops and starts recording, for
/// the operator in control only; `tracksight replay` then streams a recording's messages
/// in the same order at the same relative pace (times the speed), and refuses to drive.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_record_button_makes_files_that_replay_streams_back_in_order_and_in_time() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(recording_to(dir.path())).await;
    let mut c = Client::connect(&server).await;
    let hello = c.wait_for(S, "hello", |v| v["type"] == "hello").await;
    assert_eq!(hello["recording"]["on"], true, "{hello}");
    c.live_telemetry().await;
    c.take_control().await;
    let mut seq = 0;
    hold(&mut c, 0.4, 0.3, 1.5, &mut seq).await;
    let (first, second) = the_button_stops_and_starts_recording(&server, &mut c, &mut seq).await;
    server.stop().await.expect("clean shutdown");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    one_clock_in_a_later_recording(&second);
    replay_streams_in_order_and_in_time(&first).await;
}

/// A viewer's `record` is refused; the operator's stops the recording (a finished file,
/// returned first) and starts another (returned second).
async fn the_button_stops_and_starts_recording(
    server: &Server,
    c: &mut Client,
    seq: &mut u64,
) -> (std::path::PathBuf, std::path::PathBuf) {
    let mut viewer = Client::connect(server).await;
    viewer.send(json!({"type": "record", "on": false})).await;
    viewer.error("not_in_control").await;
    c.send(json!({"type": "record", "on": false})).await;
    let off = c
        .wait_for(2 * S, "recording off", |v| {
            v["type"] == "recording" && v["on"] == false
        })
        .await;
    let first = std::path::PathBuf::from(off["file"].as_str().unwrap());
    assert!(off["written"].as_u64().unwrap() > 50, "{off}");
    let bytes = std::fs::read(&first).unwrap();
    assert!(
        mcap::Summary::read(&bytes).unwrap().is_some(),
        "stopping finishes the file"
    );
    c.send(json!({"type": "record", "on": true})).await;
    let on = c
        .wait_for(2 * S, "recording on", |v| {
            v["type"] == "recording" && v["on"] == true
        })
        .await;
    assert_ne!(on["file"].as_str().unwrap(), first.to_str().unwrap());
    hold(c, 0.0, 0.0, 0.3, seq).await;
    (
        first,
        std::path::PathBuf::from(on["file"].as_str().unwrap()),
    )
}

/// One clock: in the recording started seconds after the server, every topic's publish
/// time and /pose's header stamp are the wall clock, as its log time is.
fn one_clock_in_a_later_recording(second: &std::path::Path) {
    let bytes = std::fs::read(second).unwrap();
    let mut topics = std::collections::BTreeSet::new();
    for m in mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
    {
        let skew = m.publish_time.abs_diff(m.log_time) as f64 * 1e-9;
        assert!(
            skew < 0.25,
            "{}: publish {:.3} s off its log time",
            m.channel.topic,
            skew
        );
        if m.channel.topic == "/pose" {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let stamp = v["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
                + v["timestamp"]["nsec"].as_u64().unwrap();
            assert_eq!(stamp, m.publish_time);
        }
        topics.insert(m.channel.topic.clone());
    }
    assert!(
        topics.contains("/telemetry") && topics.contains("/pose"),
        "{topics:?}"
    );
}

/// Replays the `first` file at twice the speed: its terrain, then every message in order at
/// the recorded pace; a command to the replay is refused.
async fn replay_streams_in_order_and_in_time(first: &std::path::Path) {
    let expected = recorded_messages(first);
    let speed = 2.0;
    let replay = Server::replay(
        first,
        tracksight::replay::server::ReplayParams {
            speed,
            paused: false,
        },
    )
    .await;
    let (status, terrain) = get(replay.addr, "/api/terrain").await;
    assert_eq!(status, 200);
    assert_eq!(
        serde_json::from_str::<Value>(&terrain).unwrap()["name"],
        "flat"
    );
    let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{}/ws", replay.addr))
        .await
        .unwrap();
    let mut r = Client {
        ws,
        telemetry: None,
    };
    let hello = r.wait_for(S, "hello", |v| v["type"] == "hello").await;
    assert_eq!(hello["replay"]["messages"], expected.len(), "{hello}");
    assert!(hello["robot"]["limits"].is_object());
    let got = replayed_until_the_end(&mut r, expected.len()).await;
    assert_eq!(got.len(), expected.len());
    let (t0, l0) = (got[0].0, expected[0].0);
    let mut worst: f64 = 0.0;
    for (k, ((at, text), (log, topic, want))) in got.iter().zip(&expected).enumerate() {
        // As the dashboard got it: point lists recorded as Foxglove's {x, y} come back
        // as arrays.
        let wire = tracksight::protocol::foxglove::wire(serde_json::from_str(want).unwrap());
        assert_eq!(
            serde_json::from_str::<Value>(text).unwrap(),
            wire,
            "message {k} on {topic}"
        );
        let recorded = (log - l0) as f64 * 1e-9 / speed;
        let replayed = at.duration_since(t0).as_secs_f64();
        worst = worst.max((replayed - recorded).abs());
    }
    assert!(
        worst < 0.05,
        "replayed off its recorded pace by up to {worst:.3} s"
    );
    let span = (expected.last().unwrap().0 - l0) as f64 * 1e-9;
    assert!(span > 1.5, "a recording of {span:.1} s");
    eprintln!(
        "replayed {} messages of {span:.2} s at {speed}x, off the recorded pace by at most {:.1} ms",
        got.len(),
        worst * 1e3
    );
    r.send(json!({"type": "cmd", "v": 0.5, "w": 0.0})).await;
    r.error("replay").await;
    replay.stop().await.expect("replay stops");
}

/// The replay's messages as they came (when, text), until it stands paused at the end
/// (message `messages`); the replay's own progress messages left out.
async fn replayed_until_the_end(r: &mut Client, messages: usize) -> Vec<(Instant, String)> {
    let mut got: Vec<(Instant, String)> = Vec::new();
    loop {
        let msg = tokio::time::timeout(10 * S, r.ws.next())
            .await
            .expect("the replay goes on")
            .expect("open")
            .unwrap();
        let at = Instant::now();
        let tokio_tungstenite::tungstenite::Message::Text(t) = msg else {
            continue;
        };
        let v: Value = serde_json::from_str(&t).unwrap();
        if v["type"] == "replay" {
            if v["playing"] == false && v["index"] == messages {
                break;
            }
            continue;
        }
        got.push((at, t.to_string()));
    }
    got
}

/// `serve --mission FILE --record DIR`: a trial's progress and result land in the MCAP file
/// as `/mission`, and independent readers take them: Python's `jsonschema` validates every
/// one against the channel's schema, and Foxglove's own stream reader reads them all.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missions_trial_is_recorded_and_read_back_by_python_and_foxglove() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    std::fs::create_dir(&rec).unwrap();
    let mission = crate::util::one_box_mission(dir.path());
    let server = Server::start(ServeArgs {
        terrain: None,
        mission: Some(mission.display().to_string()),
        trials_out: Some(dir.path().join("trials.jsonl")),
        ..recording_to(&rec)
    })
    .await;
    let mut c = Client::connect(&server).await;
    c.take_control().await;
    c.send(json!({"type": "mission_start", "condition": "warn"}))
        .await;
    let done = c
        .wait_for(20 * S, "the trial's result", |v| {
            v["type"] == "mission" && v["result"].is_object()
        })
        .await;
    assert_eq!(done["result"]["end"], "all_found", "{done}");
    server.stop().await.expect("clean shutdown");

    let files: Vec<_> = std::fs::read_dir(&rec)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let valid = crate::util::validate_with_python_jsonschema(&files[0]);
    assert_eq!(valid["invalid"], json!({}), "{valid}");
    assert_eq!(valid["schemas"]["/mission"], "ok", "{valid}");
    let n = valid["validated"]["/mission"].as_u64().unwrap_or(0);
    assert!(n >= 2, "the trial running and its result: {valid}");
    let fox = crate::util::read_with_foxglove_stream_reader(&files[0]);
    assert_eq!(fox["topics"]["/mission"].as_u64(), Some(n), "{fox}");
    // Every change is there, however busy the machine: the first is the trial starting
    // (nothing found, no result), the last carries the result as the trial file has it.
    let bytes = std::fs::read(&files[0]).unwrap();
    let said: Vec<Value> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/mission")
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    let first = &said[0];
    assert!(
        first["trial"].is_object() && first["result"].is_null(),
        "{first}"
    );
    let msg = said.last().unwrap();
    assert_eq!(msg["result"]["found"], 1, "{msg}");
}

/// "Mark this moment": a watcher's mark with a note comes back as `mark` (recorded), a bad
/// note is refused, and the mark is in the recording as Python's `mcap` reads it, with
/// where the robot was; its message conforms to its channel's schema.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_marked_moment_lands_in_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(recording_to(dir.path())).await;
    let mut c = Client::connect(&server).await;
    let t = c.live_telemetry().await;
    c.send(json!({"type": "mark", "note": "rubble left of the door"}))
        .await;
    let m = c.wait_for(2 * S, "the mark", |v| v["type"] == "mark").await;
    assert_eq!(m["note"], "rubble left of the door", "{m}");
    assert_eq!(m["recorded"], true, "{m}");
    assert!((m["pose"]["x"].as_f64().unwrap() - t["pose"]["x"].as_f64().unwrap()).abs() < 0.05);
    c.send(json!({"type": "mark", "note": "x".repeat(201)}))
        .await;
    c.error("bad_field").await;
    c.send(json!({"type": "mark"})).await;
    c.wait_for(2 * S, "a mark without a note", |v| {
        v["type"] == "mark" && v["note"].is_null()
    })
    .await;
    server.stop().await.expect("clean shutdown");
    let file = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .next()
        .unwrap();
    let read = crate::util::read_with_python(&file);
    let marks = read["marks"].as_array().expect("marks");
    assert_eq!(marks.len(), 2, "{read}");
    assert_eq!(marks[0]["note"], "rubble left of the door");
    assert_eq!(marks[0]["source"], m["source"]);
    assert_eq!(read["schemas"]["/mark"][0], "tracksight.Mark", "{read}");
    let checked = crate::util::validate_with_python_jsonschema(&file);
    assert_eq!(checked["invalid"], json!({}), "{checked}");
    assert_eq!(checked["validated"]["/mark"], 2, "{checked}");
}
