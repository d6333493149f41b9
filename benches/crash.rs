//! What a kill -9 at a random moment costs a recording: 20 times, `tracksight serve
//! --record` on the flat terrain is killed 1 to 4 s (uniformly at random) after its file
//! appears, and the file is read back to its last readable message. Prints the messages
//! and seconds lost (the recording's rate times the time from the last readable message
//! to the kill): median and worst. `cargo bench --bench crash`.

use rand::{Rng, SeedableRng};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// (messages read back, their first and last log times in ns).
fn read_back(path: &std::path::Path) -> (usize, u64, u64) {
    let bytes = std::fs::read(path).unwrap_or_default();
    let lenient = mcap::read::Options::IgnoreEndMagic.into();
    let Ok(stream) = mcap::MessageStream::new_with_options(&bytes, lenient) else {
        return (0, 0, 0);
    };
    let times: Vec<u64> = stream.map_while(Result::ok).map(|m| m.log_time).collect();
    let (first, last) = (
        times.iter().copied().min().unwrap_or(0),
        times.iter().copied().max().unwrap_or(0),
    );
    (times.len(), first, last)
}

fn main() {
    let exe = env!("CARGO_BIN_EXE_tracksight");
    let mut rng = rand::rngs::StdRng::seed_from_u64(18);
    let (mut lost_msgs, mut lost_s, mut kept) = (Vec::new(), Vec::new(), Vec::new());
    for run in 0..20 {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut child = Command::new(exe)
            .args([
                "serve",
                "--terrain",
                "flat",
                "--bind",
                "127.0.0.1:0",
                "--record",
            ])
            .arg(dir.path())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("tracksight serve");
        let deadline = Instant::now() + Duration::from_secs(30);
        let file = loop {
            if let Some(f) = std::fs::read_dir(dir.path())
                .ok()
                .and_then(|mut d| d.next())
                .and_then(Result::ok)
            {
                break f.path();
            }
            assert!(Instant::now() < deadline, "no recording after 30 s");
            std::thread::sleep(Duration::from_millis(20));
        };
        std::thread::sleep(Duration::from_secs_f64(rng.random_range(1.0..4.0)));
        child.kill().expect("SIGKILL");
        let killed = tracksight::record::now_ns();
        child.wait().expect("reaped");
        let (n, first, last) = read_back(&file);
        let span = (last.saturating_sub(first) as f64 * 1e-9).max(1e-3);
        let gap = killed.saturating_sub(last) as f64 * 1e-9;
        let rate = n as f64 / span;
        eprintln!("run {run}: {n} messages read back, the last {gap:.2} s before the kill ({rate:.0} msgs/s)");
        lost_s.push(gap);
        lost_msgs.push(gap * rate);
        kept.push(n as f64);
    }
    let worst = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    println!(
        "kill -9 at a random moment (20 runs): lost median {:.0} messages ({:.2} s), worst {:.0} ({:.2} s); median {:.0} messages read back",
        median(lost_msgs.clone()),
        median(lost_s.clone()),
        worst(&lost_msgs),
        worst(&lost_s),
        median(kept)
    );
}
