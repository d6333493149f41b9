//! Robot links. Every robot, simulated or real, is reached through a [`RobotBridge`]: it
//! takes the latest command (a `watch`, so a slow link never queues stale commands) and
//! returns the robot's measurements on a bounded channel.
//!
//! A bridge must stop the robot when its command channel closes or goes quiet: the robot's
//! own watchdog, independent of the server's deadman.

pub mod agent;
pub mod robot_ws;
pub mod rosbridge;
pub mod sim;

use crate::geom::Twist;
use crate::sim::RobotSample;
use std::sync::Arc;
use std::time::Instant;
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
/// How long shutdown waits for a link to write its last stop.
pub const SHUTDOWN_GRACE: std::time::Duration = std::time::Duration::from_millis(500);
/// At shutdown, how long a link reads on after its close for the peer's answer (within the
/// grace): a socket closed with unread bytes is reset, and a reset can discard the stop.
pub const CLOSE_DRAIN: std::time::Duration = std::time::Duration::from_millis(300);
/// A connected link that has heard nothing of what it subscribed (odometry, telemetry) for
/// this long says so: a wrong topic, a robot driver that is not running.
pub const NO_DATA_AFTER: std::time::Duration = std::time::Duration::from_secs(3);
/// First and longest wait between connection attempts of a link that reconnects.
pub const RECONNECT_BACKOFF: (std::time::Duration, std::time::Duration) = (
    std::time::Duration::from_millis(250),
    std::time::Duration::from_secs(2),
);
/// A connection that stayed up this long resets the backoff to its first step.
pub const HEALTHY_RESET: std::time::Duration = std::time::Duration::from_secs(60);

/// When to try connecting again: exponential steps from [`RECONNECT_BACKOFF`]'s first to
/// its cap, each wait drawn in the upper half of its step (jitter, so a fleet of clients
/// does not reconnect in lockstep), reset once a connection stayed up for
/// [`HEALTHY_RESET`]. The first attempt after a healthy connection is lost is immediate.
#[derive(Debug, Clone)]
pub struct Backoff {
    step: std::time::Duration,
    connected_at: Option<Instant>,
}

impl Default for Backoff {
    fn default() -> Self {
        Self {
            step: RECONNECT_BACKOFF.0,
            connected_at: None,
        }
    }
}

impl Backoff {
    /// The wait before the next attempt after a failed one; the step then doubles.
    pub fn failed(&mut self) -> std::time::Duration {
        let step = self.step;
        self.step = (self.step * 2).min(RECONNECT_BACKOFF.1);
        jitter(step)
    }

    /// A connection came up at `now`.
    pub fn connected(&mut self, now: Instant) {
        self.connected_at = Some(now);
    }

    /// The connection that came up is gone at `now`: the wait before the next attempt
    /// (none if it had been up for a healthy minute; the step is reset then).
    pub fn lost(&mut self, now: Instant) -> std::time::Duration {
        let up = self
            .connected_at
            .take()
            .map_or(std::time::Duration::ZERO, |at| now.duration_since(at));
        if up >= HEALTHY_RESET {
            self.step = RECONNECT_BACKOFF.0;
            std::time::Duration::ZERO
        } else {
            self.failed()
        }
    }

    /// The current step (for logs and tests).
    pub fn step(&self) -> std::time::Duration {
        self.step
    }
}

/// A wait drawn uniformly in `[step / 2, step]`.
fn jitter(step: std::time::Duration) -> std::time::Duration {
    use rand::Rng;
    let f: f64 = rand::rng().random_range(0.5..=1.0);
    step.mul_f64(f)
}

/// A websocket to a robot-side peer, as the clients open them (Nagle off).
pub type ClientSocket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Why a connection attempt failed.
#[derive(Debug)]
pub enum ConnectError {
    /// The peer answered with HTTP 401: the token is wrong (retrying will not help).
    Refused,
    /// Anything else, in words (unreachable, reset, no answer within the timeout).
    Failed(String),
}

/// One connection attempt to `url`: it runs to completion or to [`CONNECT_TIMEOUT`].
pub async fn connect(url: &str) -> Result<ClientSocket, ConnectError> {
    let attempt = tokio::time::timeout(
        CONNECT_TIMEOUT,
        tokio_tungstenite::connect_async_with_config(url, None, true),
    )
    .await;
    match attempt {
        Ok(Ok((ws, _))) => Ok(ws),
        Ok(Err(tokio_tungstenite::tungstenite::Error::Http(r))) if r.status() == 401 => {
            Err(ConnectError::Refused)
        }
        Ok(Err(e)) => Err(ConnectError::Failed(e.to_string())),
        Err(_) => Err(ConnectError::Failed(format!(
            "no answer within {} s",
            CONNECT_TIMEOUT.as_secs()
        ))),
    }
}

/// Resolves when the command sender is dropped (the control loop stopped), whatever the
/// commands do meanwhile: a link that waits for this is never woken by command traffic.
pub async fn control_gone(commands: &mut watch::Receiver<RobotCommand>) {
    while commands.changed().await.is_ok() {}
}

/// What a link shared with other command sources sends while nobody drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CmdIdle {
    /// Stops at the link's rate, always (the robot hears only us).
    Stop,
    /// A second of stops after the last driving, then nothing, so that other sources
    /// (navigation, a joystick on the robot) are not overridden.
    #[default]
    Silent,
}

impl std::str::FromStr for CmdIdle {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "stop" => Ok(CmdIdle::Stop),
            "silent" => Ok(CmdIdle::Silent),
            other => Err(format!("{other:?}: expected stop or silent")),
        }
    }
}

/// When a link sends a command: a new one (other motion or another operator `seq`) at once,
/// then the one in force every `period`; with [`CmdIdle::Silent`], nothing once nobody has
/// driven for [`Pacer::IDLE_STOPS`]. Pure: time comes in as `now`.
#[derive(Debug, Clone)]
pub struct Pacer {
    period: std::time::Duration,
    idle: CmdIdle,
    sent: Option<(Twist, u64)>,
    /// When a new command last went at once (periodic sends do not count: an operator's
    /// command right after one is not held back).
    changed_at: Option<Instant>,
    next: Option<Instant>,
    active_until: Option<Instant>,
}

impl Pacer {
    /// Stops sent after the last driving before a silent link goes quiet.
    pub const IDLE_STOPS: std::time::Duration = std::time::Duration::from_secs(1);

    pub fn new(period: std::time::Duration, idle: CmdIdle) -> Self {
        Self {
            period,
            idle,
            sent: None,
            changed_at: None,
            next: None,
            active_until: None,
        }
    }

    /// When the next periodic send is due (now, before the first).
    pub fn due(&self, now: Instant) -> Instant {
        self.next.unwrap_or(now)
    }

    fn allowed(&mut self, c: &RobotCommand, now: Instant) -> bool {
        if c.active {
            self.active_until = Some(now + Self::IDLE_STOPS);
        }
        self.idle == CmdIdle::Stop || self.active_until.is_some_and(|until| now < until)
    }

    fn send(&mut self, c: &RobotCommand, now: Instant) -> Twist {
        let twist = c.in_force_at(now);
        self.sent = Some((twist, c.seq));
        self.next = Some(now + self.period);
        twist
    }

    /// The command changed: what to send at once, if it is new. A new command closer than
    /// half a period to the last new one sent at once waits for that moment (the link's
    /// rate is a cap too: a client sending 500 commands a second does not fill a slow
    /// link; an operator's 20 Hz goes at once).
    pub fn on_change(&mut self, c: &RobotCommand, now: Instant) -> Option<Twist> {
        let new = self
            .sent
            .is_none_or(|(twist, seq)| twist != c.in_force_at(now) || seq != c.seq);
        if !(self.allowed(c, now) && new) {
            return None;
        }
        let soonest = self.changed_at.map(|at| at + self.period / 2);
        match soonest {
            Some(at) if now < at => {
                self.next = Some(self.next.map_or(at, |n| n.min(at)));
                None
            }
            _ => {
                self.changed_at = Some(now);
                Some(self.send(c, now))
            }
        }
    }

    /// The period is up: what to send, if anything.
    pub fn on_tick(&mut self, c: &RobotCommand, now: Instant) -> Option<Twist> {
        if self.allowed(c, now) {
            Some(self.send(c, now))
        } else {
            self.next = Some(now + self.period);
            None
        }
    }

    /// A stop sent outside the pacing (the first word on a new connection).
    pub fn sent_stop(&mut self, now: Instant) {
        self.sent = Some((Twist::ZERO, 0));
        self.next = Some(now + self.period);
    }
}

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
    /// Times the robot connected, for the dashboard ("reconnected 3 times").
    pub connections: u64,
    /// What is wrong with a link that is up but cannot work, in plain words ("/cmd_vel has
    /// type sensor_msgs/Imu on the robot, not geometry_msgs/Twist"); `None` when nothing is
    /// known to be wrong.
    pub error: Option<Arc<str>>,
}

impl LinkHealth {
    /// The link went down: no round trip is known any more.
    pub fn down(&mut self) {
        self.connected = false;
        self.rtt_ms = None;
        self.last_rtt_ms = None;
    }

    /// A new connection is up.
    pub fn up(&mut self) {
        self.connected = true;
        self.connections += 1;
        self.rtt_ms = None;
        self.last_rtt_ms = None;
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
            connections: 1,
            error: None,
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
        health.send_modify(|h| {
            h.rtt_ms = Some(median);
            h.last_rtt_ms = Some(rtt);
        });
    }
}

/// The width and height of a JPEG, read from its markers: a start of image, well-formed
/// segments up to a frame header and the scan, and an end of image. Not a decoder: it
/// catches what is not a JPEG at all (junk that merely starts with FF D8, a cut frame).
pub fn jpeg_size(b: &[u8]) -> Result<(u16, u16), String> {
    if !b.starts_with(&[0xFF, 0xD8]) {
        return Err("not a JPEG: no start-of-image marker (FF D8)".into());
    }
    // Some cameras pad a frame after its end-of-image marker: look for it near the end.
    let tail = &b[b.len().saturating_sub(64)..];
    if !tail.windows(2).any(|w| w == [0xFF, 0xD9]) {
        return Err("not a whole JPEG: no end-of-image marker (FF D9) at its end".into());
    }
    let mut i = 2;
    let mut size = None;
    while i + 4 <= b.len() {
        if b[i] != 0xFF {
            return Err(format!("not a JPEG: no marker at byte {i}"));
        }
        let marker = b[i + 1];
        if marker == 0xFF {
            i += 1; // fill byte
            continue;
        }
        if marker == 0x01 || (0xD0..=0xD7).contains(&marker) {
            i += 2; // a marker without a length (TEM, RSTn)
            continue;
        }
        let len = u16::from_be_bytes([b[i + 2], b[i + 3]]) as usize;
        if len < 2 || i + 2 + len > b.len() {
            return Err(format!(
                "not a JPEG: a segment at byte {i} runs past the end"
            ));
        }
        match marker {
            0xC0..=0xC3 | 0xC5..=0xC7 | 0xC9..=0xCB | 0xCD..=0xCF => {
                if len < 8 {
                    return Err("not a JPEG: a frame header too short".into());
                }
                let h = u16::from_be_bytes([b[i + 5], b[i + 6]]);
                let w = u16::from_be_bytes([b[i + 7], b[i + 8]]);
                if w == 0 || h == 0 {
                    return Err(format!("a JPEG of {w} x {h} pixels"));
                }
                size = Some((w, h));
            }
            0xDA => {
                return size
                    .ok_or_else(|| "not a JPEG: the scan comes before any frame header".into());
            }
            _ => {}
        }
        i += 2 + len;
    }
    Err("not a JPEG: no image scan".into())
}

/// A structurally whole JPEG of `w` x `h`: markers only, no picture in it. For tests and
/// benches that need a camera frame.
#[doc(hidden)]
pub fn test_jpeg(w: u16, h: u16) -> Vec<u8> {
    let mut j = vec![0xFF, 0xD8, 0xFF, 0xE0, 0, 16];
    j.extend_from_slice(b"JFIF\0\x01\x01\0\0\x01\0\x01\0\0");
    j.extend_from_slice(&[0xFF, 0xC0, 0, 11, 8]);
    j.extend_from_slice(&h.to_be_bytes());
    j.extend_from_slice(&w.to_be_bytes());
    j.extend_from_slice(&[1, 1, 0x11, 0]);
    j.extend_from_slice(&[0xFF, 0xDA, 0, 8, 1, 1, 0, 0, 63, 0]);
    j.extend_from_slice(&[0x12, 0x34, 0x56]);
    j.extend_from_slice(&[0xFF, 0xD9]);
    j
}

/// One camera image from the robot.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    /// JPEG bytes.
    pub jpeg: Vec<u8>,
    /// When the server received it.
    pub at: Instant,
    /// Counts frames, so clients fetch each one once.
    pub seq: u64,
}

/// The latest camera frame, if the robot sends any.
pub type CameraFeed = watch::Receiver<Option<std::sync::Arc<CameraFrame>>>;

/// What a robot reports beyond its motion (robot-ws `battery` and `imu`), passed on to the
/// dashboards and the recording as it was sent.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct RobotExtras {
    pub battery: Option<serde_json::Value>,
    pub imu: Option<serde_json::Value>,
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
}

/// What a robot can report at all: samples beyond it are refused with a reason (a unit
/// error, a broken driver), not shown as real.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plausibility {
    /// Speeds beyond these are not physical for the robot (10 times its limits).
    pub max_speed_mps: f64,
    pub max_rate_rps: f64,
    /// The map (x0, y0, x1, y1) and how far off it a pose may be.
    pub bounds: [f64; 4],
    pub margin_m: f64,
}

impl Plausibility {
    /// For a robot with `limits` on a map with `bounds`.
    pub fn new(limits: &crate::robot::Limits, bounds: [f64; 4]) -> Self {
        Self {
            max_speed_mps: 10.0 * limits.max_linear_mps,
            max_rate_rps: 10.0 * limits.max_angular_rps,
            bounds,
            margin_m: 100.0,
        }
    }

    /// Anything goes (tests, benches).
    pub fn any() -> Self {
        Self {
            max_speed_mps: f64::INFINITY,
            max_rate_rps: f64::INFINITY,
            bounds: [
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::INFINITY,
            ],
            margin_m: 0.0,
        }
    }

    /// Why `s` cannot be a real measurement, if it cannot.
    pub fn check(&self, s: &RobotSample) -> Result<(), String> {
        if s.twist.v.abs() > self.max_speed_mps {
            return Err(format!(
                "telemetry: v {} m/s is not physical for this robot (at most {} m/s)",
                s.twist.v, self.max_speed_mps
            ));
        }
        if s.twist.w.abs() > self.max_rate_rps {
            return Err(format!(
                "telemetry: w {} rad/s is not physical for this robot (at most {} rad/s)",
                s.twist.w, self.max_rate_rps
            ));
        }
        let [x0, y0, x1, y1] = self.bounds;
        let dx = (x0 - s.pose.x).max(s.pose.x - x1).max(0.0);
        let dy = (y0 - s.pose.y).max(s.pose.y - y1).max(0.0);
        let off = dx.hypot(dy);
        if off > self.margin_m {
            return Err(format!(
                "telemetry: pose ({:.1}, {:.1}) is {off:.0} m off the map (x {x0}..{x1}, y {y0}..{y1}); is the robot in the map frame?",
                s.pose.x, s.pose.y
            ));
        }
        if s.pose.roll.abs() > 2.0 * std::f64::consts::PI
            || s.pose.pitch.abs() > 2.0 * std::f64::consts::PI
        {
            return Err("telemetry: roll and pitch are radians within one turn".into());
        }
        Ok(())
    }
}

/// How a link's task ended at shutdown.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkEnd {
    /// The stop was written to the robot's socket.
    StopWritten,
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
    pub camera: watch::Sender<Option<std::sync::Arc<CameraFrame>>>,
    pub extras: watch::Sender<std::sync::Arc<RobotExtras>>,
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
        let (cam_tx, cam_rx) = watch::channel(None);
        let (extras_tx, extras_rx) = watch::channel(Default::default());
        Ok((
            LinkEnds {
                commands: cmd_rx,
                telemetry: tel_tx,
                health: health_tx,
                camera: cam_tx,
                extras: extras_tx,
                runtime,
            },
            BridgeLink {
                commands: cmd_tx,
                telemetry: tel_rx,
                worker: None,
                health: health_rx,
                camera: cam_rx,
                extras: extras_rx,
                task: None,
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

    fn cmd(v: f64, seq: u64, at: Instant, active: bool) -> RobotCommand {
        RobotCommand {
            twist: Twist::new(v, 0.0),
            issued: at,
            seq,
            active,
        }
    }

    #[test]
    fn a_new_command_goes_at_once_then_the_one_in_force_at_the_period() {
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let mut p = Pacer::new(Duration::from_millis(20), CmdIdle::Stop);
        p.sent_stop(t0);
        assert_eq!(p.due(t0), ms(20));
        let go = |v: f64| Some(Twist::new(v, 0.0));
        // New motion: at once (even right after a periodic send), and the period restarts.
        assert_eq!(p.on_change(&cmd(0.3, 1, ms(12), true), ms(12)), go(0.3));
        assert_eq!(p.due(ms(12)), ms(32));
        // The same command re-issued (a telemetry sample, a health change): not again.
        assert_eq!(p.on_change(&cmd(0.3, 1, ms(15), true), ms(15)), None);
        // The operator's next command with the same motion is new (its seq is echoed), but
        // closer than half a period to the last send: it goes at that moment, not at once.
        assert_eq!(p.on_change(&cmd(0.3, 2, ms(16), true), ms(16)), None);
        assert_eq!(p.due(ms(16)), ms(22));
        assert_eq!(p.on_tick(&cmd(0.3, 2, ms(16), true), ms(22)), go(0.3));
        // At the period, whatever is in force; past the watchdog that is a stop.
        assert_eq!(p.on_tick(&cmd(0.3, 2, ms(16), true), ms(42)), go(0.3));
        assert_eq!(p.on_tick(&cmd(0.3, 2, ms(16), true), ms(600)), go(0.0));
        // 500 new commands a second: at most one send per half period.
        let mut sends = 0;
        for k in 0..500u64 {
            let now = ms(1000 + 2 * k);
            let c = cmd(0.2, 100 + k, now, true);
            sends += p.on_change(&c, now).is_some() as u32;
            if p.due(now) <= now {
                sends += p.on_tick(&c, now).is_some() as u32;
            }
        }
        assert!(sends <= 100, "{sends} sends in 1 s at a 20 ms period");
    }

    #[test]
    fn a_silent_link_sends_a_second_of_stops_after_the_last_driving_then_nothing() {
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let mut p = Pacer::new(Duration::from_millis(50), CmdIdle::Silent);
        p.sent_stop(t0);
        // Nobody drove yet: silent.
        assert_eq!(p.on_tick(&cmd(0.0, 0, ms(50), false), ms(50)), None);
        assert_eq!(
            p.on_change(&cmd(0.4, 1, ms(60), true), ms(60)),
            Some(Twist::new(0.4, 0.0))
        );
        // Control ends at 100 ms: stops until 1.1 s, then nothing.
        assert_eq!(
            p.on_change(&cmd(0.0, 1, ms(100), true), ms(100)),
            Some(Twist::ZERO)
        );
        assert_eq!(
            p.on_tick(&cmd(0.0, 1, ms(150), false), ms(150)),
            Some(Twist::ZERO)
        );
        assert_eq!(
            p.on_tick(&cmd(0.0, 1, ms(1050), false), ms(1050)),
            Some(Twist::ZERO)
        );
        assert_eq!(p.on_tick(&cmd(0.0, 1, ms(1150), false), ms(1150)), None);
        assert_eq!(p.due(ms(1150)), ms(1200), "idle ticks keep the period");
        // The e-stop or a new controller makes it speak again.
        assert_eq!(
            p.on_change(&cmd(0.0, 1, ms(2000), true), ms(2000)),
            None,
            "a stop already went"
        );
        assert_eq!(
            p.on_tick(&cmd(0.0, 1, ms(2050), true), ms(2050)),
            Some(Twist::ZERO)
        );
        // A `stop` link never goes quiet.
        let mut s = Pacer::new(Duration::from_millis(50), CmdIdle::Stop);
        assert_eq!(
            s.on_tick(&cmd(0.0, 0, ms(5000), false), ms(5000)),
            Some(Twist::ZERO)
        );
    }

    #[test]
    fn backoff_doubles_with_jitter_to_its_cap_and_resets_after_a_healthy_minute() {
        let mut b = Backoff::default();
        let mut last = Duration::ZERO;
        for k in 0..8 {
            let step = b.step();
            let wait = b.failed();
            assert!(
                wait >= step / 2 && wait <= step,
                "attempt {k}: {wait:?} of {step:?}"
            );
            assert!(step >= last && step <= RECONNECT_BACKOFF.1);
            last = step;
        }
        assert_eq!(b.step(), RECONNECT_BACKOFF.1);
        let t0 = Instant::now();
        // A short-lived connection keeps the step: a flapping link does not hammer.
        b.connected(t0);
        let wait = b.lost(t0 + Duration::from_secs(5));
        assert!(wait >= RECONNECT_BACKOFF.1 / 2, "{wait:?}");
        // A healthy minute: the next attempt is immediate and the steps start again.
        b.connected(t0);
        assert_eq!(b.lost(t0 + HEALTHY_RESET), Duration::ZERO);
        assert_eq!(b.step(), RECONNECT_BACKOFF.0);
    }

    #[test]
    fn jpegs_are_told_from_junk_by_their_markers() {
        assert_eq!(jpeg_size(&test_jpeg(64, 48)), Ok((64, 48)));
        let junk: Vec<u8> = [0xFF, 0xD8, 0xFF, 0xE0]
            .into_iter()
            .chain(0..200u8)
            .collect();
        assert!(jpeg_size(&junk).is_err());
        let mut cut = test_jpeg(64, 48);
        cut.truncate(20);
        assert!(jpeg_size(&cut).unwrap_err().contains("end-of-image"));
        assert!(jpeg_size(b"GIF89a").is_err());
        assert!(jpeg_size(&[]).is_err());
    }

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
