//! Robot links. Every robot, simulated or real, is reached through a [`RobotBridge`]: it
//! takes the latest command (a `watch`, so a slow link never queues stale commands) and
//! returns the robot's measurements on a bounded channel.
//!
//! A bridge must stop the robot when its command channel closes or goes quiet: the robot's
//! own watchdog, independent of the server's deadman.

pub mod agent;
mod checks;
pub mod farewell;
mod link;
pub mod robot_ws;
pub mod ros_advice;
pub mod ros_scan;
pub mod ros_tf;
pub mod rosbridge;
pub mod sim;

use crate::geom::Twist;
use crate::sim::RobotSample;
use std::sync::Arc;
use std::time::Instant;

pub use checks::{jpeg_size, test_jpeg, Plausibility};
pub use link::{
    connect, control_gone, Backoff, ClientSocket, CmdIdle, ConnectError, Pacer, HEALTHY_RESET,
    RECONNECT_BACKOFF,
};
use tokio::sync::{mpsc, watch};

/// A command on its way to the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotCommand {
    pub twist: Twist,
    /// When the control loop issued it; the robot stops on commands older than its watchdog.
    pub issued: Instant,
    /// `seq` of the operator command behind it, echoed in the robot's measurements.
    pub seq: u64,
    /// Someone drives: an operator holds control (manual, assist or auto) or the e-stop is
    /// latched. A link shared with other command sources (ROS's `/cmd_vel`) may stay silent
    /// while this is false, after a second of stops.
    pub active: bool,
    /// tracksight's e-stop latch is set (published to the robot's own safety node with
    /// `--ros-estop-topic`).
    pub estop: bool,
}

/// The robot's own watchdog: a command older than this is a stop, on every link.
pub const ROBOT_WATCHDOG: std::time::Duration = std::time::Duration::from_millis(500);
/// Heartbeat period of the links that measure their round trip.
pub const PING_PERIOD: std::time::Duration = std::time::Duration::from_millis(200);
/// A link with no message and no answer to its heartbeats for this long is dead: dropped,
/// the robot commanded to stop, reconnected.
pub const LIVENESS: std::time::Duration = std::time::Duration::from_secs(1);
/// A connection attempt runs to completion or to this timeout; nothing else cancels it.
pub const CONNECT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(3);
/// How long shutdown waits for a link's farewell (its last stops and its close, at most
/// [`farewell::FAREWELL_MAX`]), with room for the sends' own timeouts.
pub const SHUTDOWN_GRACE: std::time::Duration = std::time::Duration::from_millis(1000);
/// A connected link that has heard nothing of what it subscribed (odometry, telemetry) for
/// this long says so: a wrong topic, a robot driver that is not running.
pub const NO_DATA_AFTER: std::time::Duration = std::time::Duration::from_secs(3);
impl RobotCommand {
    /// What the robot should do now: the command, or a stop once it is older than the
    /// watchdog.
    pub fn in_force(&self) -> Twist {
        self.in_force_at(Instant::now())
    }

    /// [`Self::in_force`] as of `now`.
    pub fn in_force_at(&self, now: Instant) -> Twist {
        if now.saturating_duration_since(self.issued) > ROBOT_WATCHDOG {
            Twist::ZERO
        } else {
            self.twist
        }
    }

    pub fn stop() -> Self {
        Self {
            twist: Twist::ZERO,
            issued: Instant::now(),
            seq: 0,
            active: false,
            estop: false,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("cannot start the {bridge} link: {message}")]
    Start {
        bridge: &'static str,
        message: String,
    },
}

/// How the link to the robot is doing, as the bridge sees it.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct LinkHealth {
    /// The robot is connected (always, for the embedded robot).
    pub connected: bool,
    /// Median round trip of the link's heartbeats over the last few seconds (ms); `None`
    /// where the link does not measure it (the embedded robot has none to speak of).
    pub rtt_ms: Option<f64>,
    /// The latest single round trip (ms).
    pub last_rtt_ms: Option<f64>,
    /// How much the round trip varies over the same window (ms): half the range of its
    /// middle two thirds, about one standard deviation; `None` with fewer than 5 answers.
    pub rtt_spread_ms: Option<f64>,
    /// Times the robot connected, for the dashboard ("reconnected 3 times").
    pub connections: u64,
    /// What is wrong with a link that is up but cannot work, in plain words ("/cmd_vel has
    /// type sensor_msgs/Imu on the robot, not geometry_msgs/Twist"); `None` when nothing is
    /// known to be wrong.
    pub error: Option<Arc<str>>,
    /// Where the robot's pose comes from, in words ("odom -> base_link from /tf
    /// (odometry: it drifts)"), where the link says.
    pub pose_source: Option<Arc<str>>,
    /// Where the odometry frame is in the map (`map -> odom` on `/tf`), where the link
    /// knows it: recorded so that Foxglove shows `map -> odom -> base_link`. `None`: the
    /// robot's pose is in its odometry frame, which the server takes as the map.
    #[serde(skip)]
    pub odom_in_map: Option<crate::geom::Pose>,
    /// The robot's own e-stop or bumper (`--ros-robot-estop-topic`) is set: tracksight
    /// sends stops while it is, and after it clears the operator's controls are held off
    /// until they rest.
    #[serde(skip)]
    pub robot_estop: bool,
}

impl LinkHealth {
    /// The link went down: no round trip is known any more.
    pub fn down(&mut self) {
        self.connected = false;
        self.rtt_ms = None;
        self.last_rtt_ms = None;
        self.rtt_spread_ms = None;
    }

    /// A new connection is up.
    pub fn up(&mut self) {
        self.connected = true;
        self.connections += 1;
        self.rtt_ms = None;
        self.last_rtt_ms = None;
        self.rtt_spread_ms = None;
        self.error = None;
    }

    /// Sets the link's error; whether it changed.
    pub fn set_error(&mut self, error: Option<&str>) -> bool {
        if self.error.as_deref() == error {
            return false;
        }
        self.error = error.map(Arc::from);
        true
    }

    /// An in-process link: always connected, no delay.
    pub fn local() -> Self {
        Self {
            connected: true,
            rtt_ms: None,
            last_rtt_ms: None,
            rtt_spread_ms: None,
            connections: 1,
            error: None,
            pose_source: None,
            odom_in_map: None,
            robot_estop: false,
        }
    }
}

/// Heartbeats in flight and the round trips of the last ones: what `robot-ws` and
/// `rosbridge` measure their links with.
#[derive(Debug, Default)]
pub struct Heartbeats {
    next_id: u64,
    sent: std::collections::VecDeque<(u64, Instant)>,
    rtts: std::collections::VecDeque<f64>,
    answered: Option<Instant>,
}

impl Heartbeats {
    /// Round trips the median is taken over (5 s at 5 Hz).
    const WINDOW: usize = 25;

    /// A round trip not confirmed for this long is unknown, not the last figure.
    const STALE: std::time::Duration = std::time::Duration::from_millis(500);

    /// The id of a new heartbeat, sent now. Clears the link's round trip in `health` when
    /// no heartbeat was answered for [`Self::STALE`]: it is unknown, not the last figure.
    pub fn ping(&mut self, health: &watch::Sender<LinkHealth>) -> u64 {
        let now = Instant::now();
        let answered = self.answered.or(self.sent.front().map(|&(_, at)| at));
        if answered.is_some_and(|at| now.duration_since(at) > Self::STALE) {
            health.send_if_modified(|h| {
                let had = h.rtt_ms.is_some();
                h.rtt_ms = None;
                h.last_rtt_ms = None;
                h.rtt_spread_ms = None;
                had
            });
            self.rtts.clear();
        }
        self.next_id += 1;
        self.sent.push_back((self.next_id, Instant::now()));
        while self.sent.len() > Self::WINDOW {
            self.sent.pop_front();
        }
        self.next_id
    }

    /// The answer to heartbeat `id`: records its round trip into `health` (median and
    /// last). Unknown or stale ids are ignored.
    pub fn pong(&mut self, id: u64, health: &watch::Sender<LinkHealth>) {
        let Some(&(_, at)) = self.sent.iter().find(|(k, _)| *k == id) else {
            return;
        };
        let rtt = at.elapsed().as_secs_f64() * 1e3;
        self.answered = Some(Instant::now());
        self.rtts.push_back(rtt);
        while self.rtts.len() > Self::WINDOW {
            self.rtts.pop_front();
        }
        let mut sorted: Vec<f64> = self.rtts.iter().copied().collect();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let q = |f: f64| sorted[((sorted.len() - 1) as f64 * f).round() as usize];
        let spread = (sorted.len() >= 5).then(|| (q(5.0 / 6.0) - q(1.0 / 6.0)) / 2.0);
        health.send_modify(|h| {
            h.rtt_ms = Some(median);
            h.last_rtt_ms = Some(rtt);
            h.rtt_spread_ms = spread;
        });
    }
}

/// One camera image from the robot.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    /// JPEG bytes.
    pub jpeg: Vec<u8>,
    /// When the server received it.
    pub at: Instant,
    /// Counts frames (of every camera), so clients fetch each one once.
    pub seq: u64,
    /// Which of the robot's cameras took it: [`FRONT_CAMERA`] for a frame that names none.
    pub camera: String,
}

/// The robot's main camera, looking ahead: frames that name no camera are its.
pub const FRONT_CAMERA: &str = "front";
/// The camera looking backwards, which the dashboard shows while the robot reverses.
pub const REAR_CAMERA: &str = "rear";
/// Cameras one robot may send: a robot inventing a name per frame must not grow the set.
pub const MAX_CAMERAS: usize = 4;

/// Whether `name` can name a camera: 1 to 32 of `a-z`, `0-9`, `_`, `-` (it goes in URLs,
/// topics and the dashboard's label as it is).
pub fn camera_name_ok(name: &str) -> bool {
    (1..=32).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

/// The latest frame of each camera the robot sends, by camera name.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CameraFrames {
    latest: std::collections::BTreeMap<String, Arc<CameraFrame>>,
}

impl CameraFrames {
    /// The latest frame of `camera`.
    pub fn get(&self, camera: &str) -> Option<&Arc<CameraFrame>> {
        self.latest.get(camera)
    }

    /// Each camera's latest frame, by name.
    pub fn iter(&self) -> impl Iterator<Item = &Arc<CameraFrame>> {
        self.latest.values()
    }

    /// Keeps `frame` as its camera's latest. A camera past the first [`MAX_CAMERAS`] is
    /// refused, and so is a name [`camera_name_ok`] refuses.
    pub fn insert(&mut self, frame: CameraFrame) -> Result<(), String> {
        if !camera_name_ok(&frame.camera) {
            return Err(format!(
                "camera name {:?}: 1 to 32 of a-z, 0-9, _ and -",
                frame.camera
            ));
        }
        if !self.latest.contains_key(&frame.camera) && self.latest.len() >= MAX_CAMERAS {
            return Err(format!(
                "camera {:?}: a robot sends at most {MAX_CAMERAS} cameras ({} so far)",
                frame.camera,
                self.latest.keys().cloned().collect::<Vec<_>>().join(", ")
            ));
        }
        self.latest.insert(frame.camera.clone(), Arc::new(frame));
        Ok(())
    }
}

/// The latest frame of each camera, if the robot sends any.
pub type CameraFeed = watch::Receiver<CameraFrames>;

/// The camera feed's sender.
pub type CameraSink = watch::Sender<CameraFrames>;

/// Publishes `frame` as its camera's latest (see [`CameraFrames::insert`]).
pub fn publish_frame(sink: &CameraSink, frame: CameraFrame) -> Result<(), String> {
    let mut refused = Ok(());
    sink.send_if_modified(|c| {
        refused = c.insert(frame);
        refused.is_ok()
    });
    refused
}

/// The latest scan of the ground (a depth image, a point cloud, the robot's own elevation
/// map), if the robot sends any.
pub type DepthFeed = watch::Receiver<Option<std::sync::Arc<crate::mapping::scan::Scan>>>;

/// The latest scan's sender.
pub type DepthSink = watch::Sender<Option<std::sync::Arc<crate::mapping::scan::Scan>>>;

/// What a robot reports beyond its motion (robot-ws `battery` and `imu`), passed on to the
/// dashboards and the recording as it was sent.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct RobotExtras {
    pub battery: Option<serde_json::Value>,
    pub imu: Option<serde_json::Value>,
}

impl RobotExtras {
    /// Extras as sent, each an object (a recording's schema says so): a bare value is
    /// `{"value": ...}`.
    pub fn of(battery: Option<serde_json::Value>, imu: Option<serde_json::Value>) -> Self {
        let object = |v: serde_json::Value| match v {
            serde_json::Value::Object(_) => v,
            serde_json::Value::Null => v,
            v => serde_json::json!({ "value": v }),
        };
        RobotExtras {
            battery: battery.map(object),
            imu: imu.map(object),
        }
    }
}

/// The latest extras.
pub type ExtrasFeed = watch::Receiver<std::sync::Arc<RobotExtras>>;

/// The ends the control loop and the API hold once a bridge is up.
pub struct BridgeLink {
    pub commands: watch::Sender<RobotCommand>,
    pub telemetry: mpsc::Receiver<RobotSample>,
    /// Joins the link's worker when the control loop shuts down.
    pub worker: Option<std::thread::JoinHandle<()>>,
    /// The link's task, for links that run on tokio: awaited (bounded by
    /// [`SHUTDOWN_GRACE`]) at shutdown, after the command sender is dropped, so its last stop
    /// is written before the process exits. It says whether it wrote one.
    pub task: Option<tokio::task::JoinHandle<LinkEnd>>,
    pub health: watch::Receiver<LinkHealth>,
    pub camera: CameraFeed,
    pub extras: ExtrasFeed,
    pub depth: DepthFeed,
    /// Where the server's predictions go, for a link that may publish them to the robot's
    /// side (rosbridge with `--ros-publish-prediction` or `--ros-publish-alerts`); `None`
    /// for the embedded robot.
    pub advisories: Option<watch::Sender<Option<std::sync::Arc<ros_advice::Advisory>>>>,
}

/// How a link's task ended at shutdown.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkEnd {
    /// The last stops were said and the link closed: how that went (delivered, or not
    /// confirmed: then the robot's own watchdog must stop it).
    Stopped(farewell::Farewell),
    /// No robot was connected: there was nobody to tell.
    NoRobot,
    /// A robot was connected but the stop could not be written.
    Failed(String),
}

/// The bridge's side of a [`BridgeLink`], for links that run as tokio tasks.
pub struct LinkEnds {
    pub commands: watch::Receiver<RobotCommand>,
    pub telemetry: mpsc::Sender<RobotSample>,
    pub health: watch::Sender<LinkHealth>,
    pub camera: CameraSink,
    pub extras: watch::Sender<std::sync::Arc<RobotExtras>>,
    pub depth: DepthSink,
    /// The server's latest prediction, as the dashboard shows it.
    pub advisories: watch::Receiver<Option<std::sync::Arc<ros_advice::Advisory>>>,
    pub runtime: tokio::runtime::Handle,
}

impl LinkEnds {
    /// Both sides of a new link for `bridge`; needs the tokio runtime.
    pub fn new(bridge: &'static str) -> Result<(LinkEnds, BridgeLink), BridgeError> {
        let runtime = tokio::runtime::Handle::try_current().map_err(|e| BridgeError::Start {
            bridge,
            message: format!("needs the async runtime: {e}"),
        })?;
        let (cmd_tx, cmd_rx) = watch::channel(RobotCommand::stop());
        let (tel_tx, tel_rx) = mpsc::channel(256);
        let (health_tx, health_rx) = watch::channel(LinkHealth::default());
        let (cam_tx, cam_rx) = watch::channel(CameraFrames::default());
        let (extras_tx, extras_rx) = watch::channel(Default::default());
        let (depth_tx, depth_rx) = watch::channel(None);
        let (advice_tx, advice_rx) = watch::channel(None);
        Ok((
            LinkEnds {
                commands: cmd_rx,
                telemetry: tel_tx,
                health: health_tx,
                camera: cam_tx,
                extras: extras_tx,
                depth: depth_tx,
                advisories: advice_rx,
                runtime,
            },
            BridgeLink {
                commands: cmd_tx,
                telemetry: tel_rx,
                worker: None,
                health: health_rx,
                camera: cam_rx,
                extras: extras_rx,
                depth: depth_rx,
                task: None,
                advisories: Some(advice_tx),
            },
        ))
    }
}

/// A way to reach a robot.
pub trait RobotBridge: Send {
    /// Short name for logs and the dashboard (`sim`, `ws`, `rosbridge`).
    fn name(&self) -> &'static str;
    /// Starts the link. Dropping the returned `commands` sender stops the robot and the link.
    fn connect(self: Box<Self>) -> Result<BridgeLink, BridgeError>;
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_round_trip_not_confirmed_for_half_a_second_is_unknown() {
        let (tx, rx) = watch::channel(LinkHealth::default());
        let mut beats = Heartbeats::default();
        let id = beats.ping(&tx);
        beats.pong(id, &tx);
        assert!(rx.borrow().rtt_ms.is_some());
        beats.answered = Some(Instant::now() - Duration::from_millis(600));
        beats.ping(&tx);
        assert_eq!(rx.borrow().rtt_ms, None, "a stale figure is not shown");
        let mut h = LinkHealth::default();
        h.up();
        assert!(h.set_error(Some("wrong type")) && !h.set_error(Some("wrong type")));
        h.down();
        assert_eq!((h.connected, h.rtt_ms, h.connections), (false, None, 1));
    }
}
