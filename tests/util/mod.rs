//! Shared helpers: a real server on an ephemeral loopback port, a websocket client that
//! awaits the messages it needs, and plain HTTP.

#![allow(dead_code)]

pub mod agent;
pub mod process;
pub mod proxy;
pub mod rosbridge;

use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;
use tracksight::config::ServeArgs;

/// Futures a test server judges each command on unless the test says (`ensemble`): one,
/// the nominal line. The product's 32 keep both cores busy in every debug-build server
/// whose robot moves, and dozens of them share 2 cores; even 2 delayed auto mode's
/// predictions enough that the dashboard showed them current in 31 of 54 looks (the test
/// asks 60 %). The ensemble's own tests ask for 32.
pub const TEST_ENSEMBLE: usize = 1;

fn for_tests(mut args: ServeArgs) -> ServeArgs {
    args.ensemble.get_or_insert(TEST_ENSEMBLE);
    args
}

pub struct Server {
    pub addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<anyhow::Result<()>>>,
}

impl Server {
    /// Starts `tracksight serve` on 127.0.0.1:0 with the given flags (and
    /// [`TEST_ENSEMBLE`] futures unless they say how many).
    pub async fn start(args: ServeArgs) -> Server {
        let config = for_tests(args).check().expect("test config is valid");
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(tracksight::app::run(config, listener, async move {
            let _ = rx.await;
        }));
        Server {
            addr,
            stop: Some(tx),
            task: Some(task),
        }
    }

    /// As [`Server::start`], with the station's gamepad scripted by the test.
    pub async fn start_with_pad(
        args: ServeArgs,
        pad: Box<dyn tracksight::input::gamepad::PadSource>,
    ) -> Server {
        let config = for_tests(args).check().expect("test config is valid");
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(tracksight::app::run_with_pad(
            config,
            listener,
            async move {
                let _ = rx.await;
            },
            Some(pad),
        ));
        Server {
            addr,
            stop: Some(tx),
            task: Some(task),
        }
    }

    /// Starts `tracksight replay FILE` on 127.0.0.1:0.
    pub async fn replay(
        file: &std::path::Path,
        params: tracksight::replay::server::ReplayParams,
    ) -> Server {
        let log = tracksight::replay::Log::read(file).expect("a readable recording");
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let addr = listener.local_addr().unwrap();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(tracksight::replay::server::run(
            std::sync::Arc::new(log),
            params,
            listener,
            async move {
                let _ = rx.await;
            },
        ));
        Server {
            addr,
            stop: Some(tx),
            task: Some(task),
        }
    }

    pub async fn flat() -> Server {
        Server::start(ServeArgs {
            terrain: Some("flat".into()),
            ..ServeArgs::default()
        })
        .await
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    /// Stops the server and waits for it: returns what `run` returned.
    pub async fn stop(mut self) -> anyhow::Result<()> {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        let task = self.task.take().unwrap();
        tokio::time::timeout(Duration::from_secs(10), task)
            .await
            .expect("server stops within 10 s")
            .expect("server task")
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
    }
}

pub type Socket = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<TcpStream>>;

pub struct Client {
    pub ws: Socket,
    /// The last telemetry seen.
    pub telemetry: Option<Value>,
}

impl Client {
    /// Connects to `path` (e.g. `/ws?token=...`); the error if the server refuses.
    pub async fn connect_to(
        server: &Server,
        path: &str,
    ) -> Result<Client, tokio_tungstenite::tungstenite::Error> {
        let (ws, _) =
            tokio_tungstenite::connect_async(format!("ws://{}{path}", server.addr)).await?;
        Ok(Client {
            ws,
            telemetry: None,
        })
    }

    pub async fn connect(server: &Server) -> Client {
        Client::connect_addr(server.addr).await
    }

    /// Connects to `/ws` of a server at `addr` (one in another process, too).
    pub async fn connect_addr(addr: SocketAddr) -> Client {
        let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
            .await
            .expect("websocket connects");
        Client {
            ws,
            telemetry: None,
        }
    }

    pub async fn send(&mut self, v: Value) {
        self.ws
            .send(Message::Text(v.to_string().into()))
            .await
            .expect("send");
    }

    pub async fn send_text(
        &mut self,
        t: String,
    ) -> Result<(), tokio_tungstenite::tungstenite::Error> {
        self.ws.send(Message::Text(t.into())).await
    }

    /// The next message: Ok(json), or Err(close code) when the socket closes; panics after
    /// `timeout`.
    pub async fn next_or_close(&mut self, timeout: Duration) -> Result<Value, Option<u16>> {
        loop {
            let msg = tokio::time::timeout(timeout, self.ws.next())
                .await
                .expect("message within the timeout");
            match msg {
                Some(Ok(Message::Text(t))) => {
                    let v: Value = serde_json::from_str(&t).expect("server sends JSON");
                    if v["type"] == "telemetry" {
                        self.telemetry = Some(v.clone());
                    }
                    return Ok(v);
                }
                Some(Ok(Message::Close(frame))) => return Err(frame.map(|f| u16::from(f.code))),
                None | Some(Err(_)) => return Err(None),
                Some(Ok(_)) => continue,
            }
        }
    }

    /// Reads messages until one satisfies `pred`; panics if none does within `timeout`.
    pub async fn wait_for(
        &mut self,
        timeout: Duration,
        what: &str,
        pred: impl Fn(&Value) -> bool,
    ) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            assert!(!left.is_zero(), "timed out waiting for {what}");
            match tokio::time::timeout(left, self.next_or_close(left + Duration::from_secs(5)))
                .await
            {
                Ok(Ok(v)) if pred(&v) => return v,
                Ok(Ok(_)) => continue,
                Ok(Err(code)) => panic!("socket closed ({code:?}) while waiting for {what}"),
                Err(_) => panic!("timed out waiting for {what}"),
            }
        }
    }

    /// Waits for an `error` reply and checks its code.
    pub async fn error(&mut self, code: &str) -> Value {
        let e = self
            .wait_for(Duration::from_secs(2), &format!("error {code}"), |v| {
                v["type"] == "error"
            })
            .await;
        assert_eq!(e["code"], code, "{e}");
        assert!(e["message"].as_str().is_some_and(|m| !m.is_empty()), "{e}");
        e
    }

    /// Takes control and waits until the server confirms it.
    pub async fn take_control(&mut self) {
        self.send(serde_json::json!({"type": "take_control"})).await;
        self.wait_for(Duration::from_secs(2), "control granted", |v| {
            v["type"] == "control" && v["you"] == true
        })
        .await;
    }

    /// Waits for telemetry with a live robot link and returns it.
    pub async fn live_telemetry(&mut self) -> Value {
        self.wait_for(Duration::from_secs(5), "live telemetry", |v| {
            v["type"] == "telemetry" && v["link"] == "ok"
        })
        .await
    }

    /// The next telemetry message.
    pub async fn telemetry(&mut self) -> Value {
        self.wait_for(Duration::from_secs(2), "telemetry", |v| {
            v["type"] == "telemetry"
        })
        .await
    }
}

/// Holds `(v, w)` at 20 Hz as an operator does until `until` holds of a server message
/// (returned) or of the world (`None`); panics after `timeout`.
pub async fn hold(
    c: &mut Client,
    (v, w): (f64, f64),
    seq: &mut u64,
    timeout: Duration,
    what: &str,
    mut until: impl FnMut(&Value) -> bool,
) -> Value {
    let started = Instant::now();
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    loop {
        tokio::select! {
            _ = tick.tick() => {
                *seq += 1;
                c.send(serde_json::json!({"type": "cmd", "v": v, "w": w, "seq": *seq})).await;
            }
            m = c.next_or_close(Duration::from_secs(1)) => {
                let m = m.expect("the server stays up");
                if until(&m) {
                    return m;
                }
            }
        }
        assert!(started.elapsed() < timeout, "waited {timeout:?} for {what}");
    }
}

/// The one MCAP recording a server wrote into `dir`.
pub fn the_recording_in(dir: &std::path::Path) -> std::path::PathBuf {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .expect("a recording")
}

/// Reads an MCAP file with the independent Python `mcap` package (`scripts/read_mcap.py`,
/// which `.ci/run` installs; `TRACKSIGHT_PYTHON` names another interpreter): per-topic
/// counts, schemas, /cmd sequence, summary count, sequence-number continuity.
pub fn read_with_python(path: &std::path::Path) -> Value {
    let out = python(
        &[concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/read_mcap.py")],
        path,
        "the Python mcap reader failed (pip install mcap)",
    );
    serde_json::from_slice(&out).expect("read_mcap.py prints JSON")
}

/// Decodes every ROS 2 message of an MCAP file with Foxglove's ROS 2 decoder for Python
/// (`mcap-ros2-support`, `scripts/read_mcap_ros2.py`): its profile, topics, failures, the
/// /odom and JSON /telemetry poses, what the other ROS 2 channels carried.
pub fn read_with_python_ros2(path: &std::path::Path) -> Value {
    let out = python(
        &[concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/scripts/read_mcap_ros2.py"
        )],
        path,
        "mcap-ros2-support failed (pip install mcap-ros2-support)",
    );
    serde_json::from_slice(&out).expect("read_mcap_ros2.py prints JSON")
}

/// Validates every message of an MCAP file against its channel's JSON schema with Python's
/// `jsonschema` (`scripts/validate_mcap.py`, which `.ci/run` installs): {"schemas",
/// "validated", "invalid"}.
/// The `foxglove.*` messages are validated against Foxglove's published schemas too (npm
/// `@foxglove/schemas`, dumped by `tests/peers/foxglove_schemas.mjs`): "published",
/// "published_invalid".
pub fn validate_with_python_jsonschema(path: &std::path::Path) -> Value {
    let peers = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers");
    let dump = std::process::Command::new("node")
        .arg(format!("{peers}/foxglove_schemas.mjs"))
        .output()
        .unwrap_or_else(|e| panic!("cannot run node: {e}"));
    assert!(
        dump.status.success(),
        "Foxglove's schemas (npm ci --prefix tests/peers): {}",
        String::from_utf8_lossy(&dump.stderr)
    );
    let dir = tempfile::tempdir().unwrap();
    let published = dir.path().join("foxglove-schemas.json");
    std::fs::write(&published, &dump.stdout).unwrap();
    let out = python(
        &[
            concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/validate_mcap.py"),
            "--published",
            &published.display().to_string(),
        ],
        path,
        "the Python jsonschema validation failed (pip install mcap jsonschema)",
    );
    serde_json::from_slice(&out).expect("validate_mcap.py prints JSON")
}

/// Runs `python3 ARGS PATH` (or `$TRACKSIGHT_PYTHON`) and returns its stdout.
fn python(args: &[&str], path: &std::path::Path, failed: &str) -> Vec<u8> {
    let py = std::env::var("TRACKSIGHT_PYTHON").unwrap_or_else(|_| "python3".into());
    peer(&py, args, path, failed)
}

/// Runs a third-party reader `program ARGS PATH` and returns its stdout; panics with
/// `failed` and its stderr if it fails.
fn peer(program: &str, args: &[&str], path: &std::path::Path, failed: &str) -> Vec<u8> {
    let out = std::process::Command::new(program)
        .args(args)
        .arg(path)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {program}: {e}"));
    assert!(
        out.status.success(),
        "{failed}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// How many messages Python's `mcap` default reader (`make_reader(f).iter_messages()`,
/// which reads the footer first) yields from `path`; panics if it raises.
pub fn count_with_python_default_reader(path: &std::path::Path) -> usize {
    let out = python(
        &[
            "-c",
            "import sys\nfrom mcap.reader import make_reader\nwith open(sys.argv[1], 'rb') as f:\n    print(sum(1 for _ in make_reader(f).iter_messages()))",
        ],
        path,
        "Python's default mcap reader failed",
    );
    String::from_utf8_lossy(&out)
        .trim()
        .parse()
        .expect("a count")
}

/// What Foxglove's `McapStreamReader` (`tests/peers/read_mcap_stream.mjs`, run by node)
/// reads from `path`: {"messages", "topics", "footer", "done"}; panics if it throws.
pub fn read_with_foxglove_stream_reader(path: &std::path::Path) -> Value {
    foxglove_reader("read_mcap_stream.mjs", path)
}

/// What Foxglove's `McapIndexedReader` (`tests/peers/read_mcap_indexed.mjs`) reads from a
/// finished file: {"messages", "topics", "attachments", "metadata", "summary_count"}.
pub fn read_with_foxglove_indexed_reader(path: &std::path::Path) -> Value {
    foxglove_reader("read_mcap_indexed.mjs", path)
}

fn foxglove_reader(script: &str, path: &std::path::Path) -> Value {
    let peers = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers");
    assert!(
        std::path::Path::new(peers)
            .join("node_modules/@mcap/core")
            .exists(),
        "Foxglove's MCAP reader is not installed: run `npm ci --prefix tests/peers` (.ci/run does)"
    );
    let out = peer(
        "node",
        &[&format!("{peers}/{script}")],
        path,
        &format!("Foxglove's reader ({script}) failed"),
    );
    serde_json::from_slice(&out).unwrap_or_else(|e| panic!("{script} prints JSON: {e}"))
}

/// A plain HTTP GET: (status, body).
pub async fn get(addr: SocketAddr, path: &str) -> (u16, String) {
    request(addr, "GET", path, "").await
}

/// A plain HTTP POST of a JSON body: (status, body).
pub async fn post(addr: SocketAddr, path: &str, body: &str) -> (u16, String) {
    request(addr, "POST", path, body).await
}

async fn request(addr: SocketAddr, method: &str, path: &str, body: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).await.expect("connect");
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    let text = String::from_utf8_lossy(&buf).to_string();
    let status = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = text
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_string())
        .unwrap_or_default();
    (status, body)
}

pub fn pose_xy(telemetry: &Value) -> (f64, f64) {
    (
        telemetry["pose"]["x"].as_f64().unwrap(),
        telemetry["pose"]["y"].as_f64().unwrap(),
    )
}

/// The flat terrain, recording every topic to `dir`.
pub fn recording_to(dir: &std::path::Path) -> ServeArgs {
    ServeArgs {
        terrain: Some("flat".into()),
        record: Some(dir.to_path_buf()),
        ..Default::default()
    }
}

/// On the disaster site's road at x = 9.5 heading north, toward the concrete barrier whose
/// face is at y = 7.4 (start at y = 6.3: 1.1 m ahead of the centre).
pub fn facing_barrier(y: f64) -> ServeArgs {
    ServeArgs {
        terrain: Some("disaster-site".into()),
        start: Some(tracksight::geom::PlanarPose {
            x: 9.5,
            y,
            yaw: std::f64::consts::FRAC_PI_2,
        }),
        ..Default::default()
    }
}

/// The client's copy of the live map: which cells the predictor counts as known.
#[derive(Default)]
pub struct SeenMap {
    res: f64,
    origin: [f64; 2],
    /// Per tile's first cell: its width and its cells.
    tiles: std::collections::HashMap<(usize, usize), (usize, Vec<i16>)>,
    pub messages: usize,
    pub bytes: usize,
}

impl SeenMap {
    pub fn apply(&mut self, m: &Value) {
        use base64::Engine;
        self.messages += 1;
        self.bytes += m.to_string().len();
        let origin = [
            m["origin"][0].as_f64().unwrap(),
            m["origin"][1].as_f64().unwrap(),
        ];
        // A full message, or a map that moved to follow the robot: start again from it.
        if m["full"] == true || origin != self.origin {
            self.tiles.clear();
        }
        self.res = m["resolution"].as_f64().unwrap();
        self.origin = origin;
        for t in m["tiles"].as_array().unwrap() {
            let raw = base64::engine::general_purpose::STANDARD
                .decode(t["mm"].as_str().unwrap())
                .unwrap();
            let mm: Vec<i16> = raw
                .chunks_exact(2)
                .map(|c| i16::from_le_bytes([c[0], c[1]]))
                .collect();
            let (w, h) = (
                t["w"].as_u64().unwrap() as usize,
                t["h"].as_u64().unwrap() as usize,
            );
            assert_eq!(mm.len(), w * h, "{t}");
            let key = (
                t["i"].as_u64().unwrap() as usize,
                t["j"].as_u64().unwrap() as usize,
            );
            self.tiles.insert(key, (w, mm));
        }
    }

    /// Where cell (0, 0)'s centre is, as the last message put it.
    pub fn origin(&self) -> [f64; 2] {
        self.origin
    }

    /// The cell's value (mm, or one of the unknown codes), if its tile came.
    fn cell(&self, x: f64, y: f64) -> Option<i16> {
        let (fi, fj) = (
            ((x - self.origin[0]) / self.res).round(),
            ((y - self.origin[1]) / self.res).round(),
        );
        if !(fi >= 0.0 && fj >= 0.0) {
            return None;
        }
        let (i, j) = (fi as usize, fj as usize);
        let key = (i / 32 * 32, j / 32 * 32);
        self.tiles
            .get(&key)
            .map(|(w, mm)| mm[(j - key.1) * w + (i - key.0)])
    }

    /// Observed, or a drop: what the predictor's local world counts as known.
    pub fn known_at(&self, x: f64, y: f64) -> bool {
        self.cell(x, y)
            .is_some_and(|v| v != i16::MIN && v != i16::MIN + 1)
    }

    /// The observed height at (x, y) (m), if it was observed.
    pub fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        self.cell(x, y)
            .filter(|&v| v > i16::MIN + 2)
            .map(|v| v as f64 / 1000.0)
    }

    /// Reads `c`'s messages into the map until `done` holds of it (true) or `secs` pass.
    pub async fn follow(
        &mut self,
        c: &mut Client,
        secs: f64,
        done: impl Fn(&SeenMap) -> bool,
    ) -> bool {
        let deadline = Instant::now() + Duration::from_secs_f64(secs);
        while !done(self) {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            // The inner timeout well after the outer one: both due at once on a loaded
            // machine's timer tick, the inner one's panic could win the race.
            match tokio::time::timeout(left, c.next_or_close(left + Duration::from_secs(5))).await {
                Ok(Ok(m)) if m["type"] == "map_tiles" => self.apply(&m),
                Ok(Ok(_)) => {}
                Ok(Err(code)) => panic!("socket closed ({code:?}) while following the map"),
                Err(_) => return false,
            }
        }
        true
    }
}

/// A one-object mission on the disaster site, written to `dir`: the medicine box 2.3 m
/// straight ahead of the start, in the camera's view from the first frame (found a second
/// into the trial).
pub fn one_box_mission(dir: &std::path::Path) -> std::path::PathBuf {
    let mission = dir.join("one-box.mission.json");
    std::fs::write(
        &mission,
        r#"{"name": "one-box", "terrain": "disaster-site", "start": [2.0, 5.5, 0.0],
            "time_limit_s": 60, "objects": [{"kind": "medicine", "x": 4.3, "y": 5.5}]}"#,
    )
    .unwrap();
    mission
}
