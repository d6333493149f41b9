//! The recording as the command line leaves it: a server killed with SIGKILL, `tracksight
//! recover`, and Foxglove's live connection while recording.

use super::*;

/// Messages the mcap crate reads from a file that may be cut short: (topic, sequence, log
/// time), up to the first record that is not whole.
fn readable_messages(path: &std::path::Path) -> Vec<(String, u32, u64)> {
    let bytes = std::fs::read(path).unwrap_or_default();
    let Ok(stream) =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
    else {
        return Vec::new();
    };
    stream
        .map_while(|m| m.ok())
        .map(|m| (m.channel.topic.clone(), m.sequence, m.log_time))
        .collect()
}

/// `kill -9` while recording: the file reads back (with the mcap crate, with Python's mcap
/// package, its stream reader and its default `make_reader`, with Foxglove's
/// `McapStreamReader` and with `tracksight replay`) up to its last flushed chunk, about a second before the kill, with no message
/// missing before that; only the summary is gone.
#[test]
fn a_server_killed_with_sigkill_leaves_a_recording_that_reads_back_to_its_last_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let (file, before, killed_ns) = a_recording_killed_with_sigkill(dir.path());
    let got = nothing_is_lost_before_the_cut(&file, before, killed_ns);
    other_readers_read_it_all(&file, &got);
    recover_writes_a_finished_copy(dir.path(), &file, got.len());
}

/// Starts `serve --record` in `dir`, waits until a few chunks are on disk and kills it with
/// SIGKILL: the file, how many messages it read back before, when it was killed (ns).
fn a_recording_killed_with_sigkill(dir: &std::path::Path) -> (std::path::PathBuf, usize, u64) {
    let mut child = exe()
        .args([
            "serve",
            "--terrain",
            "flat",
            "--bind",
            "127.0.0.1:0",
            "--record",
        ])
        .arg(dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait until a few chunks are on disk (the file is the only event there is).
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    let (file, before) = loop {
        let file = std::fs::read_dir(dir)
            .ok()
            .and_then(|mut d| d.next())
            .map(|e| e.unwrap().path());
        if let Some(f) = file {
            let n = readable_messages(&f).len();
            if n >= 400 {
                break (f, n);
            }
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no recording on disk after 30 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    child.kill().unwrap(); // SIGKILL
    let killed_ns = tracksight::record::now_ns();
    child.wait().unwrap();
    (file, before, killed_ns)
}

/// The killed file has no summary and reads back (`before` messages at least) with no gap
/// per topic, to within 2 s of the kill at `killed_ns`: what the mcap crate read.
fn nothing_is_lost_before_the_cut(
    file: &std::path::Path,
    before: usize,
    killed_ns: u64,
) -> Vec<(String, u32, u64)> {
    let bytes = std::fs::read(file).unwrap();
    assert!(
        !matches!(mcap::Summary::read(&bytes), Ok(Some(_))),
        "a killed server writes no summary"
    );
    let got = readable_messages(file);
    assert!(got.len() >= before, "{} < {before}", got.len());
    // Per topic, sequence numbers run 0, 1, 2, ...: nothing lost before the cut.
    let mut next = std::collections::BTreeMap::<&str, u32>::new();
    for (topic, seq, _) in &got {
        let want = next.entry(topic.as_str()).or_insert(0);
        assert_eq!(*seq, *want, "{topic}: a gap");
        *want += 1;
    }
    let last = got.iter().map(|m| m.2).max().unwrap();
    let lost_s = killed_ns.saturating_sub(last) as f64 * 1e-9;
    assert!(
        lost_s < 2.0,
        "the last readable message is {lost_s:.2} s before the kill"
    );
    eprintln!(
        "{} messages read back; the last {lost_s:.2} s before the kill",
        got.len()
    );
    got
}

/// Python's mcap (stream and default reader), Foxglove's stream reader and `tracksight
/// replay` read as many messages from the killed file as the mcap crate did (`got`).
fn other_readers_read_it_all(file: &std::path::Path, got: &[(String, u32, u64)]) {
    let bytes = std::fs::read(file).unwrap();
    let py = crate::util::read_with_python(file);
    let py_total: u64 = py["topics"]
        .as_object()
        .unwrap()
        .values()
        .map(|n| n.as_u64().unwrap())
        .sum();
    assert_eq!(py_total as usize, got.len(), "{py}");
    assert!(
        py["contiguous"]
            .as_object()
            .unwrap()
            .values()
            .all(|c| c == true),
        "{py}"
    );
    assert_eq!(py["summary_count"], serde_json::Value::Null);
    // The file ends as a finished MCAP does (a footer without a summary, the magic), so
    // Python's default reader, which looks for the footer first, reads every message too.
    assert_eq!(&bytes[bytes.len() - 8..], b"\x89MCAP0\r\n");
    let default = crate::util::count_with_python_default_reader(file);
    assert_eq!(default, got.len());
    // And Foxglove's own stream reader reads them all, to the provisional footer.
    let fox = crate::util::read_with_foxglove_stream_reader(file);
    assert_eq!(fox["messages"].as_u64(), Some(got.len() as u64), "{fox}");
    assert_eq!(fox["footer"], true, "{fox}");

    let log = tracksight::replay::Log::read(file).unwrap();
    assert!(log.cut);
    let replayable = got
        .iter()
        .filter(|m| !tracksight::replay::NOT_REPLAYED.contains(&m.0.as_str()))
        .count();
    assert_eq!(log.messages.len(), replayable);
}

/// `tracksight recover` writes a finished copy of the killed file (`n` messages) that indexed
/// readers read; it refuses to overwrite it, and a file that is no recording.
fn recover_writes_a_finished_copy(dir: &std::path::Path, file: &std::path::Path, n: usize) {
    // `tracksight recover` writes the finished copy that indexed readers want: Foxglove's
    // indexed reader and Python's default (seeking) reader read every message from it.
    let out = exe().arg("recover").arg(file).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["messages"].as_u64(), Some(n as u64), "{r}");
    assert_eq!(r["was_cut"], true, "{r}");
    assert_eq!(r["attachments"], 2, "terrain and session: {r}");
    let copy = std::path::PathBuf::from(r["file"].as_str().unwrap());
    let indexed = crate::util::read_with_foxglove_indexed_reader(&copy);
    assert_eq!(indexed["messages"].as_u64(), Some(n as u64), "{indexed}");
    assert_eq!(
        indexed["summary_count"].as_u64(),
        Some(n as u64),
        "{indexed}"
    );
    assert_eq!(indexed["attachments"], 2, "{indexed}");
    assert_eq!(crate::util::count_with_python_default_reader(&copy), n);
    // Not over the copy it made, and not from a file that is no recording.
    let again = exe().arg("recover").arg(file).output().unwrap();
    assert_eq!(again.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&again.stderr).contains("exists"),
        "{again:?}"
    );
    let notes = dir.join("notes.txt");
    std::fs::write(&notes, "not a recording").unwrap();
    let bad = exe().arg("recover").arg(&notes).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not an MCAP recording"));
}

/// `serve --foxglove-bind`: Foxglove's own client (npm `@foxglove/ws-protocol`) connects
/// live while the server records, sees every recorded channel with its schema, gets and
/// decodes telemetry, frames and the scene (the terrain at once), and is refused when it
/// asks to publish: nothing it sends reaches the robot.
#[test]
fn foxglove_connects_live_sees_the_recordings_channels_and_cannot_drive() {
    use std::io::BufRead;
    let dir = tempfile::tempdir().unwrap();
    let mut child = exe()
        .args(["serve", "--terrain", "flat", "--bind", "127.0.0.1:0"])
        .args(["--foxglove-bind", "127.0.0.1:0", "--record"])
        .arg(dir.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kept open to the end: the server's stdout stays a pipe someone reads.
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    let url = lines
        .by_ref()
        .map_while(Result::ok)
        .find_map(|l| {
            l.split("Foxglove WebSocket on ")
                .nth(1)
                .and_then(|r| r.split_whitespace().next())
                .map(String::from)
        })
        .expect("serve says where Foxglove connects");
    let peers = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers");
    let out = std::process::Command::new("node")
        .args(["--no-warnings", "--experimental-websocket"])
        .arg(format!("{peers}/foxglove_live.mjs"))
        .args([url.as_str(), "/telemetry:100", "/tf:100", "/scene:1"])
        .output()
        .expect("node runs");
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        out.status.success(),
        "FoxgloveClient: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!(
        "live to one Foxglove client while recording: {:.0} messages/s over {:.1} s ({})",
        v["rate"].as_f64().unwrap_or(0.0),
        v["seconds"].as_f64().unwrap_or(0.0),
        v["counts"]
    );
    assert!(
        v["server"].as_str().unwrap().starts_with("tracksight"),
        "{v}"
    );
    assert_eq!(
        v["channels"].as_u64(),
        Some(tracksight::record::topics().len() as u64)
    );
    assert_eq!(v["schemas"]["/telemetry"], "tracksight.Telemetry");
    assert_eq!(v["schemas"]["/scene"], "foxglove.SceneUpdate");
    assert!(v["counts"]["/telemetry"].as_u64().unwrap() >= 100, "{v}");
    assert!(v["counts"]["/tf"].as_u64().unwrap() >= 100, "{v}");
    assert_eq!(v["last"]["/telemetry"]["type"], "telemetry");
    // The robot's chain (REP 105), live as recorded.
    for pair in ["map>odom", "odom>base_link"] {
        assert!(
            v["frames"].as_array().unwrap().iter().any(|f| f == pair),
            "{pair}: {}",
            v["frames"]
        );
    }
    assert!(
        v["sceneIds"]
            .as_array()
            .unwrap()
            .contains(&"terrain".into()),
        "{v}"
    );
    assert_eq!(v["readOnly"], true, "{v}");
    // The recording went on beside it.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}
