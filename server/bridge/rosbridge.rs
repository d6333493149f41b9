//! `--bridge rosbridge://HOST:PORT`: a ROS robot through rosbridge (the rosbridge v2 JSON
//! protocol over a websocket). We advertise and publish `geometry_msgs/Twist` on the command
//! topic (`/cmd_vel`) and subscribe `nav_msgs/Odometry` on the odometry topic (`/odom`):
//! its pose is the robot's pose, its twist (body frame) the measured motion. Websocket pings
//! measure the round trip to the rosbridge server. Reconnects with backoff; the first
//! command after (re)connecting is a stop.

use super::{BridgeError, BridgeLink, RobotBridge};
use crate::geom::{Pose, Twist};
use crate::sim::RobotSample;
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

/// Topics, types and rates of the ROS link.
#[derive(Debug, Clone, PartialEq)]
pub struct RosParams {
    /// `ws://HOST:PORT` of the rosbridge server.
    pub url: String,
    pub cmd_topic: String,
    pub odom_topic: String,
    /// Commands published per second. Default 20.
    pub cmd_hz: f64,
    /// A `sensor_msgs/CompressedImage` topic (JPEG) for the Camera card, if any.
    pub camera_topic: Option<String>,
    /// A `sensor_msgs/Imu` topic whose orientation gives roll and pitch (odometry often
    /// has none), if any.
    pub imu_topic: Option<String>,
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
            odom_topic: "/odom".into(),
            cmd_hz: 20.0,
            camera_topic: None,
            imu_topic: None,
        })
    }
}

pub struct RosBridge {
    params: RosParams,
}

impl RosBridge {
    pub fn new(params: RosParams) -> Self {
        Self { params }
    }
}

impl RobotBridge for RosBridge {
    fn name(&self) -> &'static str {
        "rosbridge"
    }

    fn connect(self: Box<Self>) -> Result<BridgeLink, BridgeError> {
        let (ends, link) = super::LinkEnds::new("rosbridge")?;
        let runtime = ends.runtime.clone();
        runtime.spawn(run(self.params, ends));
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
    if !bytes.starts_with(&[0xFF, 0xD8]) {
        return Err(format!(
            "compressed image: format {format:?} is not JPEG (the dashboard shows JPEG)"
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

async fn run(p: RosParams, ends: super::LinkEnds) {
    let super::LinkEnds {
        mut commands,
        telemetry,
        health,
        camera,
        ..
    } = ends;
    let started = Instant::now();
    let mut frames = 0u64;
    let mut backoff = super::RECONNECT_BACKOFF.0;
    loop {
        let attempt = tokio::select! {
            r = tokio_tungstenite::connect_async_with_config(p.url.as_str(), None, true) => r,
            r = commands.changed() => { if r.is_err() { return; } continue; }
        };
        let mut ws = match attempt {
            Ok((ws, _)) => ws,
            Err(e) => {
                tracing::warn!(url = %p.url, error = %e, retry_s = backoff.as_secs_f64(), "cannot reach rosbridge");
                let wait = tokio::time::sleep(backoff);
                tokio::pin!(wait);
                loop {
                    tokio::select! {
                        _ = &mut wait => break,
                        r = commands.changed() => if r.is_err() { return; },
                    }
                }
                backoff = (backoff * 2).min(super::RECONNECT_BACKOFF.1);
                continue;
            }
        };
        backoff = super::RECONNECT_BACKOFF.0;
        let mut setup = vec![
            json!({"op": "advertise", "id": "tracksight-cmd", "topic": p.cmd_topic, "type": "geometry_msgs/Twist"}),
            json!({"op": "subscribe", "id": "tracksight-odom", "topic": p.odom_topic, "type": "nav_msgs/Odometry"}),
            json!({"op": "publish", "topic": p.cmd_topic, "msg": twist_msg(Twist::ZERO)}),
        ];
        if let Some(imu) = &p.imu_topic {
            setup.push(json!({"op": "subscribe", "id": "tracksight-imu", "topic": imu, "type": "sensor_msgs/Imu"}));
        }
        if let Some(cam) = &p.camera_topic {
            setup.push(json!({"op": "subscribe", "id": "tracksight-camera", "topic": cam, "type": "sensor_msgs/CompressedImage", "throttle_rate": 66}));
        }
        let mut ok = true;
        for m in setup {
            ok &= ws.send(Message::Text(m.to_string().into())).await.is_ok();
        }
        if !ok {
            continue;
        }
        health.send_modify(|h| {
            h.connected = true;
            h.connections += 1;
            h.rtt_ms = None;
        });
        tracing::info!(url = %p.url, cmd = %p.cmd_topic, odom = %p.odom_topic, "connected to rosbridge");
        let mut publish =
            tokio::time::interval(Duration::from_secs_f64(1.0 / p.cmd_hz.clamp(1.0, 200.0)));
        let mut ping = tokio::time::interval(super::PING_PERIOD);
        let mut beats = super::Heartbeats::default();
        let mut attitude: Option<(f64, f64)> = None;
        let why = loop {
            tokio::select! {
                _ = publish.tick() => {
                    if commands.has_changed().is_err() { break "the control loop stopped"; }
                    let c = *commands.borrow_and_update();
                    let twist = c.in_force();
                    let m = json!({"op": "publish", "topic": p.cmd_topic, "msg": twist_msg(twist)});
                    if ws.send(Message::Text(m.to_string().into())).await.is_err() { break "send failed"; }
                }
                _ = ping.tick() => {
                    let id = beats.ping();
                    if ws.send(Message::Ping(id.to_le_bytes().to_vec().into())).await.is_err() { break "send failed"; }
                }
                m = ws.next() => match m {
                    Some(Ok(Message::Text(t))) => {
                        let Ok(v) = serde_json::from_str::<Value>(&t) else {
                            tracing::warn!("rosbridge: a message that is not JSON");
                            continue;
                        };
                        match v["op"].as_str() {
                            Some("publish") if v["topic"] == p.odom_topic.as_str() => {
                                match odometry(&v["msg"], started.elapsed().as_secs_f64()) {
                                    Ok(mut s) => {
                                        if let Some((roll, pitch)) = attitude {
                                            s.pose.roll = roll;
                                            s.pose.pitch = pitch;
                                        }
                                        let _ = telemetry.try_send(s);
                                    }
                                    Err(e) => tracing::warn!(error = %e, "rosbridge: unreadable odometry"),
                                }
                            }
                            Some("publish") if p.imu_topic.as_deref().is_some_and(|c| v["topic"] == c) => {
                                attitude = imu_roll_pitch(&v["msg"]);
                            }
                            Some("publish") if p.camera_topic.as_deref().is_some_and(|c| v["topic"] == c) => {
                                match compressed_jpeg(&v["msg"]) {
                                    Ok(jpeg) => {
                                        frames += 1;
                                        camera.send_replace(Some(std::sync::Arc::new(super::CameraFrame { jpeg, at: Instant::now(), seq: frames })));
                                    }
                                    Err(e) => tracing::warn!(error = %e, "rosbridge: unusable camera image"),
                                }
                            }
                            Some("status") => tracing::warn!(level = %v["level"], msg = %v["msg"], "rosbridge status"),
                            _ => {}
                        }
                    }
                    Some(Ok(Message::Pong(b))) => {
                        let id = b.get(..8).and_then(|s| s.try_into().ok()).map(u64::from_le_bytes);
                        if let Some(id) = id {
                            beats.pong(id, &health);
                        }
                    }
                    Some(Ok(Message::Close(_))) | None => break "rosbridge closed the link",
                    Some(Err(_)) => break "the link failed",
                    Some(Ok(_)) => {}
                },
            }
        };
        health.send_modify(|h| h.connected = false);
        tracing::warn!(
            reason = why,
            "rosbridge link lost: the robot is out of reach"
        );
        if why == "the control loop stopped" {
            let m = json!({"op": "publish", "topic": p.cmd_topic, "msg": twist_msg(Twist::ZERO)});
            let _ = ws.send(Message::Text(m.to_string().into())).await;
            let _ = ws.close(None).await;
            return;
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
