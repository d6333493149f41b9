//! `tracksight serve` as its own process (the shutdown and logging tests signal and read
//! it as a user or systemd would).

use std::net::SocketAddr;
use std::time::Duration;

const S: Duration = Duration::from_secs(1);
/// The token every `ServeProcess` is started with.
pub const TOKEN: &str = "process-test-token";

/// `tracksight sim-robot` (on the flat terrain) linking to the server at `addr` with
/// `token`, its output discarded.
pub fn sim_robot(addr: SocketAddr, token: &str) -> std::process::Child {
    crate::cli::exe()
        .args([
            "sim-robot",
            "--terrain",
            "flat",
            "--token",
            token,
            "--connect",
        ])
        .arg(format!("ws://{addr}/robot"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("sim-robot starts")
}

/// `tracksight serve` as its own process, with the address it prints.
pub struct ServeProcess {
    pub child: std::process::Child,
    pub addr: SocketAddr,
    /// What it printed on stdout after its address line, as it comes.
    pub stdout: std::sync::Arc<std::sync::Mutex<String>>,
}

impl ServeProcess {
    pub fn start(bridge: &str) -> ServeProcess {
        Self::spawn(bridge, std::process::Stdio::null())
    }

    /// As [`Self::start`], with its log (stderr): the thread returns it when the process
    /// has exited.
    pub fn logged(bridge: &str) -> (ServeProcess, std::thread::JoinHandle<String>) {
        use std::io::Read;
        let mut serve = Self::spawn(bridge, std::process::Stdio::piped());
        let mut err = serve.child.stderr.take().unwrap();
        let log = std::thread::spawn(move || {
            let mut all = String::new();
            let _ = err.read_to_string(&mut all);
            all
        });
        (serve, log)
    }

    pub fn spawn(bridge: &str, stderr: std::process::Stdio) -> ServeProcess {
        use std::io::BufRead;
        let mut child = crate::cli::exe()
            .args([
                "serve",
                "--terrain",
                "flat",
                "--bind",
                "127.0.0.1:0",
                "--no-gamepad",
            ])
            // One future per command: these tests are about the process, and several of
            // them may run at once on two cores.
            .args([
                "--ensemble",
                "1",
                "--terrain-model",
                "off",
                "--token",
                TOKEN,
                "--bridge",
                bridge,
            ])
            .stdout(std::process::Stdio::piped())
            .stderr(stderr)
            .spawn()
            .expect("tracksight serve starts");
        let out = child.stdout.take().unwrap();
        let mut lines = std::io::BufReader::new(out).lines();
        let addr = lines
            .by_ref()
            .map_while(Result::ok)
            .find_map(|l| {
                l.strip_prefix("tracksight: dashboard on http://")
                    .and_then(|rest| rest.split_whitespace().next())
                    .and_then(|a| a.parse().ok())
            })
            .expect("serve prints its address");
        // Keep reading so the process never blocks on a full pipe.
        let stdout: std::sync::Arc<std::sync::Mutex<String>> = Default::default();
        let sink = stdout.clone();
        std::thread::spawn(move || {
            for l in lines.map_while(Result::ok) {
                if let Ok(mut s) = sink.lock() {
                    s.push_str(&l);
                    s.push('\n');
                }
            }
        });
        ServeProcess {
            child,
            addr,
            stdout,
        }
    }

    /// Sends `signal` (TERM or INT) and waits for the exit status.
    pub async fn signal(mut self, signal: &str) -> std::process::ExitStatus {
        let pid = self.child.id().to_string();
        let ok = std::process::Command::new("kill")
            .args([&format!("-{signal}"), &pid])
            .status()
            .expect("kill runs");
        assert!(ok.success());
        tokio::time::timeout(
            5 * S,
            tokio::task::spawn_blocking(move || self.child.wait()),
        )
        .await
        .expect("exits within 5 s")
        .unwrap()
        .unwrap()
    }
}
