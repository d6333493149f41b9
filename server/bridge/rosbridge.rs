//! `--bridge rosbridge://HOST:PORT`: a ROS robot through rosbridge (the rosbridge v2 JSON
//! protocol over a websocket). We advertise and publish `geometry_msgs/Twist` on the command
//! topic (`/cmd_vel`) and subscribe `nav_msgs/Odometry` on the odometry topic (`/odom`):
//! its pose is the robot's pose, its twist (body frame) the measured motion. Websocket pings
//! measure the round trip to the rosbridge server; a link with no answer for
//! [`super::LIVENESS`] is dropped. Reconnects with jittered backoff; the first command after
//! (re)connecting is a stop. While nobody drives the command topic goes quiet after a second
//! of stops ([`super::CmdIdle`]). The topics' types are checked through rosapi's
//! `/rosapi/topic_type` where rosapi runs, and missing odometry is reported: a misconfigured
//! robot shows as a link error in plain words, not as silence.

use super::{BridgeError, BridgeLink, RobotBridge};
use crate::geom::{Pose, Twist};
use crate::sim::RobotSample;
use futures_util::SinkExt;
use serde_json::{json, Value};
use session::{Link, Session};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

mod session;

/// The message commands go out as (`--ros-cmd-type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CmdType {
    /// `geometry_msgs/Twist`, what most ROS 1 drivers take.
    #[default]
    Twist,
    /// `geometry_msgs/TwistStamped`, what ROS 2 Jazzy's `diff_drive_controller` and many
    /// tracked-robot drivers take: stamped with the robot's clock as last heard, in the
    /// robot's body frame.
    TwistStamped,
}

impl CmdType {
    /// The ROS type name.
    pub fn ros_type(self) -> &'static str {
        match self {
            CmdType::Twist => TWIST,
            CmdType::TwistStamped => TWIST_STAMPED,
        }
    }

    /// The flag's value.
    pub fn as_str(self) -> &'static str {
        match self {
            CmdType::Twist => "twist",
            CmdType::TwistStamped => "twist-stamped",
        }
    }
}

impl std::str::FromStr for CmdType {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "twist" => Ok(CmdType::Twist),
            "twist-stamped" => Ok(CmdType::TwistStamped),
            _ => Err(format!(
                "{s:?}: expected twist (geometry_msgs/Twist) or twist-stamped (geometry_msgs/TwistStamped)"
            )),
        }
    }
}

/// The robot's clock as last heard on its odometry, for stamping commands: the stamp as the
/// robot wrote it (ROS 1's `secs`/`nsecs` or ROS 2's `sec`/`nanosec`) and when we heard it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotClock {
    /// Seconds since the robot's epoch.
    pub t: f64,
    /// ROS 1's field names (`secs`, `nsecs`) rather than ROS 2's.
    pub ros1: bool,
    pub heard: Instant,
}

impl RobotClock {
    /// From an odometry message's `header.stamp`; `None` where it has none.
    pub fn of(stamp: &Value, heard: Instant) -> Option<RobotClock> {
        let ros1 = stamp.get("secs").is_some();
        let sec = stamp.get(if ros1 { "secs" } else { "sec" })?.as_f64()?;
        let nsec = stamp
            .get(if ros1 { "nsecs" } else { "nanosec" })
            .and_then(Value::as_f64)
            .unwrap_or(0.0);
        (sec > 0.0 || nsec > 0.0).then_some(RobotClock {
            t: sec + nsec * 1e-9,
            ros1,
            heard,
        })
    }

    /// The robot's time now (its last stamp plus what has passed here since), as a stamp in
    /// the robot's own form.
    pub fn stamp(&self, now: Instant) -> Value {
        let t = self.t + now.saturating_duration_since(self.heard).as_secs_f64();
        let (sec, nsec) = (
            t.floor() as u64,
            ((t.fract() * 1e9) as u32).min(999_999_999),
        );
        if self.ros1 {
            json!({"secs": sec, "nsecs": nsec})
        } else {
            json!({"sec": sec, "nanosec": nsec})
        }
    }
}

/// Topics, types and rates of the ROS link.
#[derive(Debug, Clone, PartialEq)]
pub struct RosParams {
    /// `ws://HOST:PORT` of the rosbridge server.
    pub url: String,
    pub cmd_topic: String,
    /// The command's message type. Default `Twist`.
    pub cmd_type: CmdType,
    pub odom_topic: String,
    /// Commands published per second. Default 20.
    pub cmd_hz: f64,
    /// A `sensor_msgs/CompressedImage` topic (JPEG) for the Camera card, if any.
    pub camera_topic: Option<String>,
    /// A `sensor_msgs/Imu` topic whose orientation gives roll and pitch (odometry often
    /// has none), if any.
    pub imu_topic: Option<String>,
    /// A `sensor_msgs/PointCloud2` topic of the depth camera for the live map, if any.
    pub points_topic: Option<String>,
    /// A `grid_map_msgs/GridMap` topic (its `elevation` layer) of a robot that maps
    /// itself, replacing our fusion where it has cells, if any.
    pub grid_map_topic: Option<String>,
    /// What goes on the command topic while nobody drives. Default: silent (a second of
    /// stops, then nothing, so navigation or a joystick on the robot are not overridden).
    pub cmd_idle: super::CmdIdle,
    /// The robot's body frame on `/tf` (REP 105). Default `base_link`.
    pub base_frame: String,
    /// A localised pose (`PoseStamped`, `PoseWithCovarianceStamped` or `Odometry`, e.g.
    /// AMCL's `/amcl_pose`), carried on between its updates by odometry; if any.
    pub pose_topic: Option<String>,
    /// Where tracksight's e-stop latch goes out as `std_msgs/Bool` (true while latched), on
    /// every change and once a second, for a safety node on the robot; if any.
    pub estop_topic: Option<String>,
    /// The robot's own e-stop or bumper (`std_msgs/Bool`): while true, stops; if any.
    pub robot_estop_topic: Option<String>,
    /// Where the predicted path goes as `visualization_msgs/MarkerArray`, for RViz; if any.
    pub prediction_topic: Option<String>,
    /// Where the verdict goes as `diagnostic_msgs/DiagnosticArray` (1 Hz and on every
    /// change); if any.
    pub alerts_topic: Option<String>,
}

impl RosParams {
    /// From `rosbridge://HOST:PORT` (or `ws://HOST:PORT`) with the usual topics.
    pub fn parse(spec: &str) -> Result<RosParams, String> {
        let rest = spec
            .strip_prefix("rosbridge://")
            .or_else(|| spec.strip_prefix("ws://"))
            .ok_or_else(|| format!("{spec:?}: expected rosbridge://HOST:PORT"))?;
        let (host, port) = rest.trim_end_matches('/').rsplit_once(':').ok_or_else(|| {
            format!("{spec:?}: expected rosbridge://HOST:PORT (e.g. rosbridge://robot.local:9090)")
        })?;
        if host.is_empty() || port.parse::<u16>().is_err() {
            return Err(format!(
                "{spec:?}: expected rosbridge://HOST:PORT with a port number"
            ));
        }
        Ok(RosParams {
            url: format!("ws://{host}:{port}"),
            cmd_topic: "/cmd_vel".into(),
            cmd_type: CmdType::Twist,
            odom_topic: "/odom".into(),
            cmd_hz: 20.0,
            camera_topic: None,
            imu_topic: None,
            points_topic: None,
            grid_map_topic: None,
            cmd_idle: super::CmdIdle::Silent,
            base_frame: "base_link".into(),
            pose_topic: None,
            estop_topic: None,
            robot_estop_topic: None,
            prediction_topic: None,
            alerts_topic: None,
        })
    }
}

pub struct RosBridge {
    params: RosParams,
    plausible: super::Plausibility,
}

impl RosBridge {
    /// A link whose odometry is checked against `plausible` (implausible samples are
    /// refused and shown as a link error).
    pub fn new(params: RosParams, plausible: super::Plausibility) -> Self {
        Self { params, plausible }
    }
}

impl RobotBridge for RosBridge {
    fn name(&self) -> &'static str {
        "rosbridge"
    }

    fn connect(self: Box<Self>) -> Result<BridgeLink, BridgeError> {
        let (ends, link) = super::LinkEnds::new("rosbridge")?;
        let runtime = ends.runtime.clone();
        let mut link = link;
        link.task = Some(runtime.spawn(run(self.params, self.plausible, ends)));
        Ok(link)
    }
}

/// `nav_msgs/Odometry` (as rosbridge sends it) to a sample; `fallback_t` where the header
/// has no stamp.
pub fn odometry(msg: &Value, fallback_t: f64) -> Result<RobotSample, String> {
    let num = |p: &str| -> Result<f64, String> {
        msg.pointer(p)
            .and_then(Value::as_f64)
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("odometry: no number at {p}"))
    };
    let stamp = msg.pointer("/header/stamp");
    let sec = stamp
        .and_then(|s| s.get("sec").or_else(|| s.get("secs")))
        .and_then(Value::as_f64);
    let nsec = stamp
        .and_then(|s| s.get("nanosec").or_else(|| s.get("nsecs")))
        .and_then(Value::as_f64)
        .unwrap_or(0.0);
    let t = match sec {
        Some(s) if s > 0.0 || nsec > 0.0 => s + nsec * 1e-9,
        _ => fallback_t,
    };
    let (qx, qy, qz, qw) = (
        num("/pose/pose/orientation/x")?,
        num("/pose/pose/orientation/y")?,
        num("/pose/pose/orientation/z")?,
        num("/pose/pose/orientation/w")?,
    );
    let roll = (2.0 * (qw * qx + qy * qz)).atan2(1.0 - 2.0 * (qx * qx + qy * qy));
    let pitch = (2.0 * (qw * qy - qz * qx)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (qw * qz + qx * qy)).atan2(1.0 - 2.0 * (qy * qy + qz * qz));
    let v = num("/twist/twist/linear/x")?;
    let w = num("/twist/twist/angular/z")?;
    Ok(RobotSample {
        t,
        pose: Pose {
            x: num("/pose/pose/position/x")?,
            y: num("/pose/pose/position/y")?,
            z: num("/pose/pose/position/z").unwrap_or(0.0),
            roll,
            pitch,
            yaw,
        },
        twist: Twist::new(v, w),
        track_mps: [v, v],
        cmd_seq: 0,
    })
}

/// The JPEG in a `sensor_msgs/CompressedImage` as rosbridge sends it (`data` in base64).
pub fn compressed_jpeg(msg: &Value) -> Result<Vec<u8>, String> {
    use base64::Engine;
    let format = msg["format"].as_str().unwrap_or("");
    let data = msg["data"]
        .as_str()
        .ok_or("compressed image: no base64 `data`")?;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(data)
        .map_err(|e| format!("compressed image: {e}"))?;
    if let Err(why) = super::jpeg_size(&bytes) {
        return Err(format!(
            "compressed image: format {format:?}: {why} (the dashboard shows JPEG)"
        ));
    }
    Ok(bytes)
}

/// Roll and pitch from a `sensor_msgs/Imu`'s orientation quaternion.
pub fn imu_roll_pitch(msg: &Value) -> Option<(f64, f64)> {
    let q = |k: &str| msg["orientation"][k].as_f64().filter(|v| v.is_finite());
    let (x, y, z, w) = (q("x")?, q("y")?, q("z")?, q("w")?);
    if (x * x + y * y + z * z + w * w - 1.0).abs() > 0.1 {
        return None; // all zeros: the IMU gives no orientation
    }
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    Some((roll, pitch))
}

/// `geometry_msgs/Twist` for a command.
pub fn twist_msg(t: Twist) -> Value {
    json!({"linear": {"x": t.v, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": t.w}})
}

/// The type names rosbridge may report for `expected` (ROS 1's `pkg/Type` or ROS 2's
/// `pkg/msg/Type`) compare equal.
pub fn same_type(reported: &str, expected: &str) -> bool {
    let norm = |t: &str| t.trim().replace("/msg/", "/");
    norm(reported) == norm(expected)
}

/// The link error for a topic whose type on the robot (`reported`, from rosapi) is not the
/// one we speak, in plain words; `None` when it matches or the topic does not exist yet. A
/// command topic that takes the other of `Twist` and `TwistStamped` names the flag to use.
pub fn type_mismatch(topic: &str, reported: &str, expected: &str) -> Option<String> {
    (!reported.is_empty() && !same_type(reported, expected)).then(|| {
        let other = [CmdType::Twist, CmdType::TwistStamped]
            .into_iter()
            .find(|c| same_type(reported, c.ros_type()) && c.ros_type() != expected);
        match other {
            Some(c) => format!(
                "{topic} has type {reported} on the robot, not {expected}: start tracksight with --ros-cmd-type {}",
                c.as_str()
            ),
            None => format!("{topic} has type {reported} on the robot, not {expected}: fix the topic (--ros-cmd-topic, --ros-odom-topic) or the robot's driver"),
        }
    })
}

/// A command as the robot takes it: `Twist`, or `TwistStamped` stamped from the robot's
/// clock (`clock`; zero before the robot has been heard) in its body frame `frame`.
pub fn command_msg(kind: CmdType, t: Twist, clock: Option<&RobotClock>, frame: &str) -> Value {
    match kind {
        CmdType::Twist => twist_msg(t),
        CmdType::TwistStamped => {
            let stamp = clock.map_or_else(
                || json!({"sec": 0, "nanosec": 0}),
                |c| c.stamp(Instant::now()),
            );
            json!({"header": {"stamp": stamp, "frame_id": frame}, "twist": twist_msg(t)})
        }
    }
}

const TWIST: &str = "geometry_msgs/Twist";
const TWIST_STAMPED: &str = "geometry_msgs/TwistStamped";
const BOOL: &str = "std_msgs/Bool";
const ODOMETRY: &str = "nav_msgs/Odometry";
const ADVERTISE_ID: &str = "tracksight-cmd";
const TF: &str = "/tf";
const TF_STATIC: &str = "/tf_static";
const TF_MESSAGE: &str = "tf2_msgs/TFMessage";

/// A text frame, sent within [`super::LIVENESS`]: a peer that stops reading (a full send
/// buffer on a hung connection) must not hang the link.
async fn send<S>(ws: &mut S, m: &Value) -> Result<(), &'static str>
where
    S: futures_util::Sink<Message> + Unpin,
{
    match tokio::time::timeout(
        super::LIVENESS,
        ws.send(Message::Text(m.to_string().into())),
    )
    .await
    {
        Ok(Ok(())) => Ok(()),
        Ok(Err(_)) => Err("send failed"),
        Err(_) => Err("rosbridge stopped reading what we send"),
    }
}

/// The publish op of command `t` on the link's command topic.
fn publish_cmd(p: &RosParams, t: Twist, clock: Option<&RobotClock>) -> Value {
    let msg = command_msg(p.cmd_type, t, clock, &p.base_frame);
    json!({"op": "publish", "topic": p.cmd_topic, "msg": msg})
}

/// What goes out first on a new connection: the type checks, the advertise, the
/// subscriptions, and a stop.
fn setup_messages(p: &RosParams) -> Vec<Value> {
    let mut setup = vec![
        json!({"op": "call_service", "id": "tracksight-type-cmd", "service": "/rosapi/topic_type", "args": {"topic": p.cmd_topic}}),
        json!({"op": "call_service", "id": "tracksight-type-odom", "service": "/rosapi/topic_type", "args": {"topic": p.odom_topic}}),
        json!({"op": "advertise", "id": ADVERTISE_ID, "topic": p.cmd_topic, "type": p.cmd_type.ros_type()}),
        json!({"op": "subscribe", "id": "tracksight-odom", "topic": p.odom_topic, "type": ODOMETRY}),
        // A robot that comes back hears a stop first.
        publish_cmd(p, Twist::ZERO, None),
        // Frames (REP 105): the robot's pose in map or odom, and where its sensors sit.
        json!({"op": "subscribe", "id": "tracksight-tf", "topic": TF, "type": TF_MESSAGE}),
        json!({"op": "subscribe", "id": "tracksight-tf-static", "topic": TF_STATIC, "type": TF_MESSAGE}),
    ];
    if let Some(t) = &p.pose_topic {
        // No type: the topic's own (any of the three pose messages), as rosbridge allows.
        setup.push(json!({"op": "subscribe", "id": "tracksight-pose", "topic": t}));
    }
    if let Some(t) = &p.estop_topic {
        setup.push(json!({"op": "advertise", "id": "tracksight-estop", "topic": t, "type": BOOL}));
    }
    if let Some(t) = &p.prediction_topic {
        setup.push(json!({"op": "advertise", "id": "tracksight-prediction", "topic": t, "type": super::ros_advice::MARKER_ARRAY}));
    }
    if let Some(t) = &p.alerts_topic {
        setup.push(json!({"op": "advertise", "id": "tracksight-alerts", "topic": t, "type": super::ros_advice::DIAGNOSTIC_ARRAY}));
    }
    if let Some(t) = &p.robot_estop_topic {
        setup.push(
            json!({"op": "subscribe", "id": "tracksight-robot-estop", "topic": t, "type": BOOL}),
        );
    }
    if let Some(imu) = &p.imu_topic {
        setup.push(json!({"op": "subscribe", "id": "tracksight-imu", "topic": imu, "type": "sensor_msgs/Imu"}));
    }
    // Depth at 10 Hz at most, only the latest (rosbridge throttles and drops for us).
    if let Some(t) = &p.points_topic {
        setup.push(json!({"op": "subscribe", "id": "tracksight-points", "topic": t, "type": "sensor_msgs/PointCloud2", "throttle_rate": 100, "queue_length": 1, "compression": "cbor"}));
    }
    if let Some(t) = &p.grid_map_topic {
        setup.push(json!({"op": "subscribe", "id": "tracksight-grid-map", "topic": t, "type": "grid_map_msgs/GridMap", "throttle_rate": 500, "queue_length": 1, "compression": "cbor"}));
    }
    if let Some(cam) = &p.camera_topic {
        setup.push(json!({"op": "subscribe", "id": "tracksight-camera", "topic": cam, "type": "sensor_msgs/CompressedImage", "throttle_rate": 66}));
    }
    setup
}

/// The link's whole life: connect, set up, run a session, and after a loss wait and try
/// again, until the control loop ends.
async fn run(
    p: RosParams,
    plausible: super::Plausibility,
    ends: super::LinkEnds,
) -> super::LinkEnd {
    let super::LinkEnds {
        mut commands,
        telemetry,
        health,
        camera,
        depth,
        mut advisories,
        ..
    } = ends;
    let period = Duration::from_secs_f64(1.0 / p.cmd_hz.clamp(1.0, 200.0));
    let mut link = Link {
        p,
        plausible,
        telemetry,
        health,
        camera,
        depth,
        started: Instant::now(),
        frames: 0,
        tf: crate::tf::TfBuffer::default(),
    };
    let mut backoff = super::Backoff::default();
    loop {
        let p = &link.p;
        // An attempt runs to its end or its timeout; only the control loop's end cancels it.
        let attempt = tokio::select! {
            r = super::connect(&p.url) => r.map_err(|e| match e {
                super::ConnectError::Refused => "rosbridge refused us (401)".to_string(),
                super::ConnectError::Failed(e) => e,
            }),
            _ = super::control_gone(&mut commands) => return super::LinkEnd::NoRobot,
        };
        let mut ws = match attempt {
            Ok(ws) => ws,
            Err(e) => {
                let wait = backoff.failed();
                tracing::warn!(url = %p.url, error = %e, retry_s = wait.as_secs_f64(), "cannot reach rosbridge");
                tokio::select! {
                    _ = tokio::time::sleep(wait) => continue,
                    _ = super::control_gone(&mut commands) => return super::LinkEnd::NoRobot,
                }
            }
        };
        backoff.connected(Instant::now());
        let setup = setup_messages(p);
        let setting_up = async {
            for m in &setup {
                send(&mut ws, m).await?;
            }
            Ok::<(), &'static str>(())
        };
        let sent = tokio::select! {
            r = setting_up => r,
            _ = super::control_gone(&mut commands) => return super::LinkEnd::Failed("shut down while setting up the rosbridge link".into()),
        };
        if let Err(why) = sent {
            let wait = backoff.lost(Instant::now());
            tracing::warn!(url = %p.url, reason = why, retry_s = wait.as_secs_f64(), "rosbridge link failed while setting up");
            tokio::select! {
                _ = tokio::time::sleep(wait) => continue,
                _ = super::control_gone(&mut commands) => return super::LinkEnd::NoRobot,
            }
        }
        let connected = Instant::now();
        link.health.send_modify(super::LinkHealth::up);
        tracing::info!(url = %p.url, cmd = %p.cmd_topic, odom = %p.odom_topic, "connected to rosbridge");
        let mut session = Session::new(&mut link, period, connected);
        commands.mark_unchanged();
        let why = match session.drive(&mut ws, &mut commands, &mut advisories).await {
            Ok(end) => return end,
            Err(why) => why,
        };
        link.health.send_modify(super::LinkHealth::down);
        // Dropped, not closed: a hung peer would not answer a close either.
        drop(ws);
        let wait = backoff.lost(Instant::now());
        tracing::warn!(
            reason = %why,
            retry_s = wait.as_secs_f64(),
            "rosbridge link lost: the robot is out of reach"
        );
        tokio::select! {
            _ = tokio::time::sleep(wait) => {}
            _ = super::control_gone(&mut commands) => return super::LinkEnd::NoRobot,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odometry_reads_ros1_and_ros2_stamps_and_the_yaw() {
        let (s, c) = ((0.3f64).sin(), (0.3f64).cos());
        let msg = json!({
            "header": {"stamp": {"sec": 12, "nanosec": 500000000}, "frame_id": "odom"},
            "pose": {"pose": {"position": {"x": 1.0, "y": 2.0, "z": 0.1}, "orientation": {"x": 0.0, "y": 0.0, "z": s, "w": c}}},
            "twist": {"twist": {"linear": {"x": 0.4, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": -0.2}}}
        });
        let r = odometry(&msg, 99.0).unwrap();
        assert!((r.t - 12.5).abs() < 1e-9);
        assert!((r.pose.yaw - 0.6).abs() < 1e-9);
        assert_eq!((r.twist.v, r.twist.w), (0.4, -0.2));
        let mut ros1 = msg.clone();
        ros1["header"]["stamp"] = json!({"secs": 0, "nsecs": 0});
        assert_eq!(odometry(&ros1, 99.0).unwrap().t, 99.0);
        let mut broken = msg;
        broken["twist"] = json!({});
        assert!(odometry(&broken, 0.0)
            .unwrap_err()
            .contains("/twist/twist/linear/x"));
    }

    #[test]
    fn the_imu_gives_roll_and_pitch_when_it_has_an_orientation() {
        let (s, c) = ((0.1f64).sin(), (0.1f64).cos());
        let (roll, pitch) =
            imu_roll_pitch(&json!({"orientation": {"x": s, "y": 0.0, "z": 0.0, "w": c}})).unwrap();
        assert!((roll - 0.2).abs() < 1e-9 && pitch.abs() < 1e-9);
        assert_eq!(
            imu_roll_pitch(&json!({"orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 0.0}})),
            None
        );
    }

    #[test]
    fn ros1_and_ros2_type_names_match_and_a_wrong_type_is_said_in_plain_words() {
        assert!(same_type("geometry_msgs/msg/Twist", "geometry_msgs/Twist"));
        assert!(same_type("geometry_msgs/Twist", "geometry_msgs/Twist"));
        assert_eq!(
            type_mismatch("/cmd_vel", "", TWIST),
            None,
            "not there yet: we advertise it"
        );
        assert_eq!(
            type_mismatch("/cmd_vel", "geometry_msgs/msg/Twist", TWIST),
            None
        );
        let e = type_mismatch("/cmd_vel", "sensor_msgs/Imu", TWIST).unwrap();
        assert!(
            e.starts_with(
                "/cmd_vel has type sensor_msgs/Imu on the robot, not geometry_msgs/Twist"
            ),
            "{e}"
        );
    }

    /// `--ros-cmd-type`: a robot that takes the other of Twist and TwistStamped is told the
    /// flag that fits, and stamped commands carry the robot's clock in its own form.
    #[test]
    fn stamped_commands_carry_the_robots_clock_and_a_wrong_type_names_the_flag() {
        let e = type_mismatch("/cmd_vel", "geometry_msgs/msg/TwistStamped", TWIST).unwrap();
        assert!(
            e.ends_with("start tracksight with --ros-cmd-type twist-stamped"),
            "{e}"
        );
        let e = type_mismatch("/cmd_vel", "geometry_msgs/Twist", TWIST_STAMPED).unwrap();
        assert!(e.ends_with("--ros-cmd-type twist"), "{e}");
        assert_eq!("twist-stamped".parse(), Ok(CmdType::TwistStamped));
        assert!("stamped"
            .parse::<CmdType>()
            .unwrap_err()
            .contains("twist-stamped"));
        let heard = Instant::now();
        let ros1 = RobotClock::of(&json!({"secs": 100, "nsecs": 250_000_000}), heard).unwrap();
        let later = ros1.stamp(heard + Duration::from_millis(500));
        assert_eq!(later, json!({"secs": 100, "nsecs": 750_000_000}));
        let ros2 = RobotClock::of(&json!({"sec": 7, "nanosec": 0}), heard).unwrap();
        assert_eq!(ros2.stamp(heard), json!({"sec": 7, "nanosec": 0}));
        assert_eq!(
            RobotClock::of(&json!({"sec": 0, "nanosec": 0}), heard),
            None
        );
        let m = command_msg(
            CmdType::TwistStamped,
            Twist::new(0.3, -0.1),
            Some(&ros2),
            "base_link",
        );
        assert_eq!(m["header"]["frame_id"], "base_link");
        assert_eq!(m["header"]["stamp"]["sec"], 7);
        assert_eq!(
            (
                m["twist"]["linear"]["x"].as_f64(),
                m["twist"]["angular"]["z"].as_f64()
            ),
            (Some(0.3), Some(-0.1))
        );
        assert_eq!(
            command_msg(
                CmdType::Twist,
                Twist::new(0.3, -0.1),
                Some(&ros2),
                "base_link"
            ),
            twist_msg(Twist::new(0.3, -0.1))
        );
    }

    #[test]
    fn the_address_is_a_host_and_port() {
        assert_eq!(
            RosParams::parse("rosbridge://robot.local:9090")
                .unwrap()
                .url,
            "ws://robot.local:9090"
        );
        assert!(RosParams::parse("rosbridge://robot.local").is_err());
        assert!(RosParams::parse("http://x:1").is_err());
    }
}
