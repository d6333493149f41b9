//! A real ROS 1 robot (Debian's `roscore` and rospy) behind a rosbridge v2 server written from
//! the protocol's spec (`tests/peers/ros1/rosbridge_node.py`, as rosbridge_suite is in no
//! registry), over a delaying network: the robot (`tests/peers/ros1/robot_node.py`) is 140 m
//! from its odometry's origin, publishes `/tf`, `/tf_static` (a depth camera's optical frame)
//! and a `PointCloud2` in `camera_optical`; the server, with no `--terrain`, maps what the
//! camera sees through the TF tree and warns before the wall. With no `/tf_static`, the cloud
//! is refused and its frame named.
//!
//! Nothing is skipped: with no ROS 1 on the machine the tests fail saying what to install
//! (`.ci/run` installs it).

use crate::util::proxy::Proxy;
use crate::util::{get, Client, SeenMap, Server};
use serde_json::{json, Value};
use std::io::BufRead;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

pub(crate) const PYTHON: &str = "/usr/bin/python3";
const LIVE_ONLY: &str = "live map, nothing known beyond what the robot has seen";
/// ROS's start on a loaded 2-core machine.
const ROS_STARTUP: Duration = Duration::from_secs(30);
const START_X: f64 = 140.0;
const START_Y: f64 = 0.0;
/// The wall's face, 3.5 m ahead of the start (`--wall-x`), as the test has it. The
/// camera (0.25 m ahead of base_link, 0.35 m up) sees the ground from 0.6 m ahead of
/// itself, 0.85 m ahead of base_link; the server takes 0.5 m beyond the footprint (to
/// 0.705 m) as known at the start: the band between is never seen, and predictions through
/// it (or with it under the footprint) are `unknown` until the robot has driven over it
/// (about 1 m), when its front is still about 2.3 m from the wall.
const WALL_X: f64 = START_X + 3.5;
/// The wall is "far" while the front is more than this from it (m): beyond the 3 s
/// prediction's reach at 0.3 m/s (0.9 m) with room to spare.
const FAR_M: f64 = 1.5;

fn peer_script(name: &str) -> String {
    format!("{}/tests/peers/ros1/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// Fails (never skips) when ROS 1 is missing, saying what to install.
fn require_ros1() {
    const INSTALL: &str =
        "apt-get install ros-core python3-rospy python3-std-msgs python3-tf2-msgs \
        python3-sensor-msgs python3-nav-msgs python3-geometry-msgs python3-visualization-msgs \
        python3-diagnostic-msgs python3-websockets (.ci/run installs them)";
    let roscore = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join("roscore").is_file()))
        .unwrap_or(false);
    assert!(roscore, "ROS 1's roscore is not on PATH: {INSTALL}");
    let imports = Command::new(PYTHON)
        .args([
            "-c",
            "import rospy, roslib.message, std_msgs.msg, tf2_msgs.msg, sensor_msgs.msg, nav_msgs.msg, geometry_msgs.msg, visualization_msgs.msg, diagnostic_msgs.msg, websockets",
        ])
        .output();
    match imports {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!(
            "{PYTHON} cannot import ROS 1's Python packages ({}): {INSTALL}",
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => panic!("cannot run {PYTHON} ({e}): {INSTALL}"),
    }
}

/// A process of the ROS graph in its own process group, its stdout as lines.
pub(crate) struct RosProcess {
    name: &'static str,
    child: Child,
    lines: mpsc::UnboundedReceiver<String>,
    log: PathBuf,
}

impl RosProcess {
    /// Waits for a stdout line starting with `prefix`; panics with the process's log if it
    /// exits or `timeout` passes first.
    pub(crate) async fn line(&mut self, prefix: &str, timeout: Duration) -> String {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            match tokio::time::timeout_at(deadline, self.lines.recv()).await {
                Ok(Some(l)) if l.starts_with(prefix) => return l,
                Ok(Some(_)) => continue,
                Ok(None) => panic!(
                    "{} exited before printing {prefix:?}: {}",
                    self.name,
                    tail(&self.log)
                ),
                Err(_) => panic!(
                    "{} printed no {prefix:?} within {timeout:?}: {}",
                    self.name,
                    tail(&self.log)
                ),
            }
        }
    }
}

/// The last lines of a log file.
fn tail(path: &std::path::Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    let from = lines.len().saturating_sub(30);
    format!("[{}]\n{}", path.display(), lines[from..].join("\n"))
}

/// The process and its descendants (from /proc): roscore's roslaunch puts rosmaster and
/// rosout in process groups of their own.
fn descendants(root: u32) -> Vec<u32> {
    let mut parent_of = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
            continue;
        };
        // pid (comm) state ppid ...: comm may hold spaces, so read after the last ')'.
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        if let Some(ppid) = ppid {
            parent_of.push((pid, ppid));
        }
    }
    let mut out = vec![root];
    let mut k = 0;
    while k < out.len() {
        let p = out[k];
        out.extend(parent_of.iter().filter(|(_, pp)| *pp == p).map(|(c, _)| *c));
        k += 1;
    }
    out
}

fn kill(signal: &str, target: &str) {
    let _ = Command::new("kill")
        .args([&format!("-{signal}"), "--", target])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
}

/// roscore on a free port, the robot and the rosbridge node; all of them (and roscore's
/// children) are ended when it drops, so a failing test leaves nothing behind.
pub(crate) struct RosGraph {
    pub(crate) procs: Vec<RosProcess>,
    /// roscore's rosmaster and rosout (their own process groups).
    core_children: Vec<u32>,
    dir: tempfile::TempDir,
    master_uri: String,
    /// Where the rosbridge node listens.
    rosbridge: SocketAddr,
}

impl RosGraph {
    /// Starts the graph; `robot_args` go to robot_node.py.
    async fn start(robot_args: &[&str]) -> RosGraph {
        require_ros1();
        let dir = tempfile::tempdir().unwrap();
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let mut graph = RosGraph {
            procs: Vec::new(),
            core_children: Vec::new(),
            master_uri: format!("http://127.0.0.1:{port}"),
            dir,
            rosbridge: "127.0.0.1:9".parse().unwrap(),
        };
        graph.spawn("roscore", "roscore", &["-p", &port.to_string()]);
        // The master answers on its port.
        let started = Instant::now();
        while tokio::net::TcpStream::connect(("127.0.0.1", port))
            .await
            .is_err()
        {
            assert!(
                started.elapsed() < ROS_STARTUP,
                "roscore's master did not listen on {port} within {ROS_STARTUP:?}: {}",
                tail(&graph.procs[0].log)
            );
            if let Ok(Some(status)) = graph.procs[0].child.try_wait() {
                panic!("roscore exited ({status}): {}", tail(&graph.procs[0].log));
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        eprintln!(
            "ros1: master on {} after {:.1} s",
            graph.master_uri,
            started.elapsed().as_secs_f64()
        );
        let robot = peer_script("robot_node.py");
        let mut args = vec![robot.as_str()];
        args.extend_from_slice(robot_args);
        graph.spawn("robot_node.py", PYTHON, &args);
        let bridge = peer_script("rosbridge_node.py");
        graph.spawn("rosbridge_node.py", PYTHON, &[&bridge, "--port", "0"]);
        graph.procs[1].line("robot ready", ROS_STARTUP).await;
        let ready = graph.procs[2].line("rosbridge ready ", ROS_STARTUP).await;
        let port: u16 = ready["rosbridge ready ".len()..]
            .trim()
            .parse()
            .expect("rosbridge ready PORT");
        graph.rosbridge = SocketAddr::from(([127, 0, 0, 1], port));
        // rosmaster and rosout are up by now: remember them, whatever happens to roscore.
        let core = graph.procs[0].child.id();
        graph.core_children = descendants(core).into_iter().skip(1).collect();
        eprintln!(
            "ros1: robot and rosbridge (on {}) ready after {:.1} s",
            graph.rosbridge,
            started.elapsed().as_secs_f64()
        );
        graph
    }

    pub(crate) fn spawn(&mut self, name: &'static str, program: &str, args: &[&str]) {
        use std::os::unix::process::CommandExt;
        let home = self.dir.path();
        let log = home.join(format!("{name}.stderr"));
        let mut child = Command::new(program)
            .args(args)
            .env("ROS_MASTER_URI", &self.master_uri)
            .env("ROS_HOSTNAME", "127.0.0.1")
            .env_remove("ROS_IP")
            .env("ROS_HOME", home)
            .env("ROS_LOG_DIR", home.join("log"))
            .env("PYTHONUNBUFFERED", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).unwrap())
            .process_group(0)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name} ({program}): {e}"));
        let out = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::unbounded_channel();
        // Read to the end so the process never blocks on a full pipe.
        std::thread::spawn(move || {
            for l in std::io::BufReader::new(out).lines().map_while(Result::ok) {
                let _ = tx.send(l);
            }
        });
        self.procs.push(RosProcess {
            name,
            child,
            lines,
            log,
        });
    }
}

impl Drop for RosGraph {
    fn drop(&mut self) {
        if std::thread::panicking() {
            for p in &self.procs {
                eprintln!("ros1: {} said: {}", p.name, tail(&p.log));
            }
        }
        // The nodes first (SIGTERM), then roscore (SIGINT: roslaunch ends its children).
        for p in self.procs.iter().rev() {
            let sig = if p.name == "roscore" { "INT" } else { "TERM" };
            kill(sig, &format!("-{}", p.child.id()));
        }
        let deadline = Instant::now() + Duration::from_secs(10);
        for p in self.procs.iter_mut() {
            while Instant::now() < deadline && matches!(p.child.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(50));
            }
            if matches!(p.child.try_wait(), Ok(None)) {
                eprintln!("ros1: {} did not end within 10 s: killed", p.name);
            }
            kill("KILL", &format!("-{}", p.child.id()));
            let _ = p.child.wait();
        }
        // Whatever roscore left (it ends them itself on SIGINT; these are gone then).
        for pid in &self.core_children {
            if std::path::Path::new(&format!("/proc/{pid}")).exists() {
                kill("KILL", &pid.to_string());
            }
        }
    }
}

/// The robot, rosbridge and the server (no `--terrain`, no `--map`, the cloud on `/points`)
/// with a 10 ms network between the server and rosbridge.
async fn served(robot_args: &[&str]) -> (RosGraph, Proxy, Server) {
    served_with(
        robot_args,
        tracksight::config::ServeArgs {
            ros_points_topic: Some("/points".into()),
            ..Default::default()
        },
    )
    .await
}

/// The robot, rosbridge and the server started with `args` (its bridge the delaying
/// network to rosbridge, no gamepad).
pub(crate) async fn served_with(
    robot_args: &[&str],
    args: tracksight::config::ServeArgs,
) -> (RosGraph, Proxy, Server) {
    let graph = RosGraph::start(robot_args).await;
    let proxy = Proxy::start(graph.rosbridge, Duration::from_millis(10)).await;
    let server = Server::start(tracksight::config::ServeArgs {
        bridge: format!("rosbridge://{}", proxy.addr),
        no_gamepad: true,
        ..args
    })
    .await;
    (graph, proxy, server)
}

pub(crate) async fn live(c: &mut Client) -> Value {
    c.wait_for(ROS_STARTUP, "live telemetry from the ROS robot", |v| {
        v["type"] == "telemetry" && v["link"] == "ok"
    })
    .await
}

/// The wall's face is high where it stands and the ground 1.5 m ahead level, on the map a
/// new dashboard gets (every tile seen so far, then the tiles that change).
async fn the_wall_and_the_ground_are_mapped(server: &Server, began: Instant) {
    let mut map = SeenMap::default();
    let wall_high = |m: &SeenMap| {
        [-0.5, 0.0, 0.5]
            .iter()
            .all(|dy| m.height_at(WALL_X, START_Y + dy).is_some_and(|h| h > 0.3))
    };
    let ground = |m: &SeenMap| {
        m.height_at(START_X + 1.5, START_Y)
            .is_some_and(|h| h.abs() < 0.05)
    };
    // A new dashboard's map: every tile seen so far, then the tiles that change.
    let mut viewer = Client::connect(server).await;
    let mapped = map
        .follow(&mut viewer, 15.0, |m| wall_high(m) && ground(m))
        .await;
    drop(viewer);
    assert!(
        mapped,
        "wall at x {WALL_X}: {:?}, ground at x {}: {:?}, map origin {:?}",
        [-0.5, 0.0, 0.5].map(|dy| map.height_at(WALL_X, START_Y + dy)),
        START_X + 1.5,
        map.height_at(START_X + 1.5, START_Y),
        map.origin()
    );
    eprintln!(
        "ros1: mapped {:.1} s after the start: wall top {:?} at x {WALL_X}, ground {:?} at x {}",
        began.elapsed().as_secs_f64(),
        map.height_at(WALL_X, START_Y),
        map.height_at(START_X + 1.5, START_Y),
        START_X + 1.5
    );
}

/// What the predictions said while driving at the wall at 0.3 m/s from `x`: their verdicts,
/// the front's gap to the wall at the first `ok` while it was far ([`FAR_M`]), and at the
/// first `collision` (gap, time to failure, failure). Stops the robot after.
async fn drive_at_the_wall(
    c: &mut Client,
    server: &Server,
    x: f64,
) -> (
    std::collections::BTreeMap<String, usize>,
    Option<f64>,
    (f64, f64, Value),
) {
    let (code, body) = get(server.addr, "/api/robot").await;
    assert_eq!(code, 200, "{body}");
    let robot: Value = serde_json::from_str(&body).unwrap();
    let half = robot["chassis"]["length_m"]
        .as_f64()
        .expect("chassis length")
        / 2.0;
    c.take_control().await;
    let mut seq = 0u64;
    let mut beat = tokio::time::interval(Duration::from_millis(50));
    let mut x = x;
    let mut verdicts = std::collections::BTreeMap::<String, usize>::new();
    let mut ok_far: Option<f64> = None;
    let mut collision: Option<(f64, f64, Value)> = None;
    let drive = Instant::now();
    while collision.is_none() {
        let gap = WALL_X - (x + half);
        assert!(
            gap > 0.05,
            "the front reached the wall (gap {gap:.2} m) with no collision predicted: {verdicts:?}"
        );
        assert!(
            drive.elapsed() < Duration::from_secs(30),
            "no collision predicted in 30 s of driving (gap {gap:.2} m): {verdicts:?}"
        );
        tokio::select! {
            _ = beat.tick() => {
                seq += 1;
                c.send(json!({"type": "cmd", "v": 0.3, "w": 0.0, "seq": seq})).await;
            }
            m = c.next_or_close(Duration::from_secs(5)) => {
                let m = m.expect("the server stays up");
                match m["type"].as_str() {
                    Some("telemetry") => x = m["pose"]["x"].as_f64().unwrap_or(x),
                    Some("prediction") => {
                        let v = m["verdict"].as_str().unwrap_or("?").to_string();
                        let n = verdicts.entry(v.clone()).or_default();
                        *n += 1;
                        if v == "unknown" && *n % 20 == 1 {
                            eprintln!(
                                "ros1: `unknown` {} with the front {gap:.2} m from the wall: reason {}, failure {}",
                                *n, m["reason"], m["failure"]
                            );
                        }
                        if v == "ok" && gap > FAR_M && ok_far.is_none() {
                            ok_far = Some(gap);
                        }
                        if v == "collision" {
                            let t = m["failure"]["t"].as_f64().unwrap_or(f64::NAN);
                            collision = Some((gap, t, m["failure"].clone()));
                        }
                    }
                    _ => {}
                }
            }
        }
    }
    for _ in 0..3 {
        seq += 1;
        c.send(json!({"type": "cmd", "v": 0.0, "w": 0.0, "seq": seq}))
            .await;
    }
    (verdicts, ok_far, collision.unwrap())
}

/// 140 m from its odometry's origin, a ROS 1 robot's pose comes from `odom -> base_link`
/// on `/tf`, its depth camera's cloud (in `camera_optical`, z forward) is brought into the
/// body frame through `/tf_static` and mapped: the ground ahead level, the wall's face
/// high. Driven at the wall at 0.3 m/s, the predictions say `ok` while it is far and
/// `collision` while the front is still at least 1 s (0.3 m) short of it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ros1_robot_140_m_from_its_origin_is_mapped_through_tf_and_warned_before_the_wall() {
    let began = Instant::now();
    let wall = WALL_X.to_string();
    let (_graph, _proxy, server) = served(&["--x", "140", "--y", "0", "--wall-x", &wall]).await;
    let mut c = Client::connect(&server).await;
    let hello = c
        .wait_for(Duration::from_secs(5), "hello", |v| v["type"] == "hello")
        .await;
    assert_eq!(hello["world"], LIVE_ONLY, "{}", hello["world"]);
    let first = live(&mut c).await;
    let tel = c
        .wait_for(Duration::from_secs(10), "the pose from /tf", |v| {
            v["type"] == "telemetry"
                && v["pose_source"]
                    .as_str()
                    .is_some_and(|s| s.contains("odom -> base_link"))
        })
        .await;
    let x = tel["pose"]["x"].as_f64().unwrap();
    assert!(
        (x - START_X).abs() < 0.5 && tel["pose"]["y"].as_f64().unwrap().abs() < 0.5,
        "the pose as odom -> base_link has it: {}",
        tel["pose"]
    );
    assert!(tel["link_error"].is_null(), "{tel}");
    eprintln!(
        "ros1: live {:.1} s after the start; pose_source {:?} (first telemetry's {:?})",
        began.elapsed().as_secs_f64(),
        tel["pose_source"],
        first["pose_source"]
    );
    let (code, body) = get(server.addr, "/api/health").await;
    let health: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(
        (code, health["world"].as_str()),
        (200, Some(LIVE_ONLY)),
        "{body}"
    );

    the_wall_and_the_ground_are_mapped(&server, began).await;
    let (verdicts, ok_far, (gap, t, failure)) = drive_at_the_wall(&mut c, &server, x).await;
    eprintln!(
        "ros1: driving at 0.3 m/s, predictions {verdicts:?}; first `ok` with the front {:?} m \
         from the wall; first `collision` with the front {gap:.2} m from it, failure in \
         {t:.2} s ({failure}); test took {:.1} s",
        ok_far.map(|g| (g * 100.0).round() / 100.0),
        began.elapsed().as_secs_f64()
    );
    assert!(
        ok_far.is_some(),
        "no `ok` prediction while the wall was more than {FAR_M} m away: {verdicts:?}"
    );
    assert!(
        gap >= 0.3,
        "the collision was predicted only {gap:.2} m (less than 1 s at 0.3 m/s) short of the wall"
    );
    server.stop().await.unwrap();
}

/// The same robot with no `/tf_static`: nothing joins `camera_optical` to `base_link`, so
/// its cloud is refused and the frame named (telemetry's and `/api/health`'s `link_error`),
/// and nothing of it is mapped: the wall never becomes known.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cloud_in_a_frame_with_no_transform_is_refused_and_named() {
    const SAID: &str = "no transform from camera_optical to base_link";
    let began = Instant::now();
    let wall = WALL_X.to_string();
    let (_graph, _proxy, server) = served(&[
        "--x",
        "140",
        "--y",
        "0",
        "--wall-x",
        &wall,
        "--no-tf-static",
    ])
    .await;
    let mut c = Client::connect(&server).await;
    live(&mut c).await;
    let tel = c
        .wait_for(ROS_STARTUP, "the refused cloud's link_error", |v| {
            v["type"] == "telemetry" && v["link_error"].as_str().is_some_and(|e| e.contains(SAID))
        })
        .await;
    eprintln!(
        "ros1: link_error {:.1} s after the start: {}",
        began.elapsed().as_secs_f64(),
        tel["link_error"]
    );
    let (code, body) = get(server.addr, "/api/health").await;
    let health: Value = serde_json::from_str(&body).unwrap();
    // Degraded (503) while a sensor is refused, its error said.
    assert!(matches!(code, 200 | 503), "{code}: {body}");
    assert!(
        health["link_error"]
            .as_str()
            .is_some_and(|e| e.contains(SAID)),
        "/api/health: {body}"
    );
    // 3 s of the map while the error is shown: the wall, and the ground 1.5 m ahead (beyond
    // the robot's footprint), never become known.
    let mut map = SeenMap::default();
    let mut viewer = Client::connect(&server).await;
    let fused = |m: &SeenMap| {
        [-0.5, 0.0, 0.5]
            .iter()
            .any(|dy| m.known_at(WALL_X, START_Y + dy))
            || m.known_at(START_X + 1.5, START_Y)
    };
    let any = map.follow(&mut viewer, 3.0, fused).await;
    assert!(
        !any,
        "a refused cloud was mapped: wall {:?}, ground 1.5 m ahead {:?}",
        [-0.5, 0.0, 0.5].map(|dy| map.height_at(WALL_X, START_Y + dy)),
        map.height_at(START_X + 1.5, START_Y)
    );
    assert!(map.messages > 0, "map messages came in those 3 s");
    let tel = c.telemetry().await;
    assert!(
        tel["link_error"].as_str().is_some_and(|e| e.contains(SAID)),
        "still shown: {tel}"
    );
    eprintln!(
        "ros1: nothing of the refused cloud mapped in 3 s ({} map messages); test took {:.1} s",
        map.messages,
        began.elapsed().as_secs_f64()
    );
    server.stop().await.unwrap();
}
