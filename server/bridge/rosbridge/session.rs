//! One rosbridge connection once it is set up: commands out, pings, and what comes in.

use super::{compressed_jpeg, imu_roll_pitch, odometry, publish_cmd, send, type_mismatch};
use super::{RobotClock, RosParams, ADVERTISE_ID, ODOMETRY, TF, TF_STATIC};
use crate::bridge::ros_advice::{self, Advisory};
use crate::bridge::ros_tf::{localise, place, tf_message, tf_pose, PoseSource};
use crate::bridge::{
    CameraFrame, ClientSocket, Heartbeats, LinkEnd, LinkHealth, Pacer, Plausibility, RobotCommand,
    FRONT_CAMERA, LIVENESS, NO_DATA_AFTER, PING_PERIOD,
};
use crate::geom::Twist;
use crate::lograte::LogEvery;
use crate::sim::RobotSample;
use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

/// What lasts over the link's connections: its parameters and ends.
pub(super) struct Link {
    pub p: RosParams,
    pub plausible: Plausibility,
    pub telemetry: tokio::sync::mpsc::Sender<RobotSample>,
    pub health: tokio::sync::watch::Sender<LinkHealth>,
    pub camera: crate::bridge::CameraSink,
    pub depth: crate::bridge::DepthSink,
    /// When the link started (the clock of samples without a stamp).
    pub started: Instant,
    /// Camera frames so far, over all connections.
    pub frames: u64,
    /// What `/tf` and `/tf_static` said, over all connections (static frames are sent once).
    pub tf: crate::tf::TfBuffer,
}

/// The server's latest prediction, for the markers and the diagnostics.
pub(super) type Advisories = tokio::sync::watch::Receiver<Option<std::sync::Arc<Advisory>>>;

/// One connection's life once set up: the link, and what it learns as it goes.
pub(super) struct Session<'a> {
    link: &'a mut Link,
    pacer: Pacer,
    beats: Heartbeats,
    /// Roll and pitch from the IMU, if one speaks.
    attitude: Option<(f64, f64)>,
    connected: Instant,
    heard: Instant,
    odom_at: Option<Instant>,
    // What is wrong, by what we learnt it: the topic types (rosapi or a refused
    // advertise), and missing odometry.
    type_error: Option<String>,
    data_error: Option<String>,
    /// Why the latest depth message could not be used (a frame with no transform).
    depth_error: Option<String>,
    /// Why the latest localised pose could not be used.
    pose_error: Option<String>,
    /// Where the pose comes from, once known.
    pose_source: Option<PoseSource>,
    /// The robot's clock on its latest odometry, for stamped commands.
    clock: Option<RobotClock>,
    /// The e-stop state last published on `--ros-estop-topic`, and when.
    estop_said: Option<(bool, Instant)>,
    /// The verdict last published on the alerts topic, and when.
    alerts_said: Option<(Option<crate::predict::Verdict>, Instant)>,
    refused: LogEvery,
    noisy: LogEvery,
}

impl<'a> Session<'a> {
    /// A session on `link`, connected (and sent a stop) at `connected`.
    pub fn new(link: &'a mut Link, period: Duration, connected: Instant) -> Self {
        let mut pacer = Pacer::new(period, link.p.cmd_idle);
        pacer.sent_stop(connected);
        Session {
            link,
            pacer,
            beats: Heartbeats::default(),
            attitude: None,
            connected,
            heard: connected,
            odom_at: None,
            type_error: None,
            data_error: None,
            depth_error: None,
            pose_error: None,
            pose_source: None,
            clock: None,
            estop_said: None,
            alerts_said: None,
            refused: LogEvery::new(Duration::from_secs(10)),
            noisy: LogEvery::new(Duration::from_secs(10)),
        }
    }

    /// Runs the connection: `Ok` with the link's end at shutdown, `Err` with why it was lost.
    pub async fn drive(
        &mut self,
        ws: &mut ClientSocket,
        commands: &mut tokio::sync::watch::Receiver<RobotCommand>,
        advisories: &mut Advisories,
    ) -> Result<LinkEnd, String> {
        let mut ping = tokio::time::interval(PING_PERIOD);
        ping.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut advice_open = true;
        loop {
            let due = self.pacer.due(Instant::now());
            tokio::select! {
                r = commands.changed() => {
                    if r.is_err() {
                        return Ok(self.farewell(ws).await);
                    }
                    let c = *commands.borrow_and_update();
                    if let Some(t) = self.pacer.on_change(&c, Instant::now()) {
                        self.publish(ws, t).await?;
                    }
                    self.say_estop(ws, c.estop).await?;
                }
                _ = tokio::time::sleep_until(due.into()) => {
                    let c = *commands.borrow();
                    if let Some(t) = self.pacer.on_tick(&c, Instant::now()) {
                        self.publish(ws, t).await?;
                    }
                }
                _ = ping.tick() => {
                    self.on_ping(ws).await?;
                    let latched = commands.borrow().estop;
                    self.say_estop(ws, latched).await?;
                    let latest = advisories.borrow().clone();
                    self.say_alerts(ws, latest.as_deref(), latched).await?;
                }
                r = advisories.changed(), if advice_open => {
                    if r.is_ok() {
                        let latest = advisories.borrow_and_update().clone();
                        let latched = commands.borrow().estop;
                        self.on_advisory(ws, latest.as_deref(), latched).await?;
                    } else {
                        // The server's predictions ended (shutdown): nothing more to say.
                        advice_open = false;
                    }
                }
                m = ws.next() => self.on_frame(m)?,
            }
        }
    }

    /// Shutdown: the last words are stops, then the close, read to rosbridge's answer
    /// (unread bytes at exit would reset the connection, which can discard the stop on the
    /// other side).
    async fn farewell(&mut self, ws: &mut ClientSocket) -> LinkEnd {
        let stop = publish_cmd(&self.link.p, Twist::ZERO, self.clock.as_ref()).to_string();
        let end = crate::bridge::farewell::farewell(ws, Some(&stop), |_| false).await;
        self.link.health.send_modify(LinkHealth::down);
        LinkEnd::Stopped(end)
    }

    /// A new prediction: its markers (`--ros-publish-prediction`) and, when the verdict's
    /// level changed, the diagnostics (`--ros-publish-alerts`).
    async fn on_advisory(
        &mut self,
        ws: &mut ClientSocket,
        a: Option<&Advisory>,
        latched: bool,
    ) -> Result<(), String> {
        let stamp = self.stamp();
        if let (Some(topic), Some(a)) = (&self.link.p.prediction_topic, a) {
            let frame = match self.pose_source {
                Some(PoseSource::Map) => "map",
                _ => "odom",
            };
            let msg = ros_advice::markers(a, frame, &stamp);
            let m = serde_json::json!({"op": "publish", "topic": topic, "msg": msg});
            send(ws, &m).await.map_err(String::from)?;
        }
        let changed = self.alerts_said.map(|(v, _)| v) != Some(a.map(|a| a.verdict));
        if changed {
            self.alerts_said = None;
        }
        self.say_alerts(ws, a, latched).await
    }

    /// The diagnostics on `--ros-publish-alerts`'s topic, when due: at once after a change of
    /// verdict, else once a second.
    async fn say_alerts(
        &mut self,
        ws: &mut ClientSocket,
        a: Option<&Advisory>,
        latched: bool,
    ) -> Result<(), String> {
        let Some(topic) = self.link.p.alerts_topic.clone() else {
            return Ok(());
        };
        let now = Instant::now();
        let due = self
            .alerts_said
            .is_none_or(|(_, at)| now.duration_since(at) >= Duration::from_secs(1));
        if !due {
            return Ok(());
        }
        let h = self.link.health.borrow().clone();
        let link = ros_advice::LinkSaid {
            rtt_ms: h.rtt_ms,
            error: h.error.as_deref().map(str::to_string),
            estop: latched,
        };
        let msg = ros_advice::diagnostics(a, &link, &self.stamp());
        let m = serde_json::json!({"op": "publish", "topic": topic, "msg": msg});
        send(ws, &m).await.map_err(String::from)?;
        self.alerts_said = Some((a.map(|a| a.verdict), now));
        Ok(())
    }

    /// Now on the robot's clock, as the robot writes its stamps (zero before it is heard).
    fn stamp(&self) -> Value {
        self.clock.map_or_else(
            || serde_json::json!({"sec": 0, "nanosec": 0}),
            |c| c.stamp(Instant::now()),
        )
    }

    /// Our e-stop latch on `--ros-estop-topic`: at once when it changes, else once a second
    /// (a robot-side watchdog stops the motors on `true` or on silence).
    async fn say_estop(&mut self, ws: &mut ClientSocket, latched: bool) -> Result<(), String> {
        let Some(topic) = &self.link.p.estop_topic else {
            return Ok(());
        };
        let now = Instant::now();
        let due = match self.estop_said {
            Some((said, at)) => said != latched || now.duration_since(at) >= Duration::from_secs(1),
            None => true,
        };
        if due {
            let m = serde_json::json!({"op": "publish", "topic": topic, "msg": {"data": latched}});
            send(ws, &m).await.map_err(String::from)?;
            self.estop_said = Some((latched, now));
        }
        Ok(())
    }

    /// Publishes `t` on the command topic.
    async fn publish(&self, ws: &mut ClientSocket, t: Twist) -> Result<(), String> {
        send(ws, &publish_cmd(&self.link.p, t, self.clock.as_ref()))
            .await
            .map_err(String::from)
    }

    /// The ping tick: liveness, missing odometry, and the next ping.
    async fn on_ping(&mut self, ws: &mut ClientSocket) -> Result<(), String> {
        let now = Instant::now();
        if now.duration_since(self.heard) > LIVENESS {
            return Err(format!(
                "no answer from rosbridge for {} ms",
                LIVENESS.as_millis()
            ));
        }
        let quiet = now.duration_since(self.odom_at.unwrap_or(self.connected));
        if quiet > NO_DATA_AFTER && self.data_error.is_none() {
            let e = format!(
                "connected to rosbridge, but no {ODOMETRY} on {} for {} s: is the topic right (--ros-odom-topic) and the robot's driver running?",
                self.link.p.odom_topic, quiet.as_secs()
            );
            tracing::warn!("{e}");
            self.data_error = Some(e);
            self.show();
        }
        let id = self.beats.ping(&self.link.health);
        let ping = tokio::time::timeout(
            LIVENESS,
            ws.send(Message::Ping(id.to_le_bytes().to_vec().into())),
        );
        if !matches!(ping.await, Ok(Ok(()))) {
            return Err("send failed".into());
        }
        Ok(())
    }

    /// A frame from rosbridge (or its end); `Err` with why the link is lost.
    fn on_frame(
        &mut self,
        m: Option<Result<Message, tokio_tungstenite::tungstenite::Error>>,
    ) -> Result<(), String> {
        self.heard = Instant::now();
        match m {
            // JSON text, or CBOR binary for the topics subscribed with
            // `"compression": "cbor"` (a rosbridge without it sends JSON).
            Some(Ok(msg)) if matches!(msg, Message::Text(_) | Message::Binary(_)) => {
                let parsed = match &msg {
                    Message::Text(t) => serde_json::from_str::<Value>(t).map_err(|e| e.to_string()),
                    Message::Binary(b) => crate::bridge::ros_scan::cbor_json(b),
                    _ => Err(String::new()),
                };
                match parsed {
                    Ok(v) => self.on_message(&v),
                    Err(_) => {
                        if let Some(n) = self.noisy.note(self.heard) {
                            tracing::warn!(
                                times = n,
                                "rosbridge: a message that is neither JSON nor CBOR"
                            );
                        }
                    }
                }
            }
            Some(Ok(Message::Pong(b))) => {
                let id = b
                    .get(..8)
                    .and_then(|s| s.try_into().ok())
                    .map(u64::from_le_bytes);
                if let Some(id) = id {
                    self.beats.pong(id, &self.link.health);
                }
            }
            Some(Ok(Message::Close(_))) | None => return Err("rosbridge closed the link".into()),
            Some(Err(e)) => return Err(format!("the link failed: {e}")),
            Some(Ok(_)) => {}
        }
        Ok(())
    }

    /// A rosbridge message, by its op and topic.
    fn on_message(&mut self, v: &Value) {
        let p = &self.link.p;
        let on = |topic: &Option<String>| topic.as_deref().is_some_and(|c| v["topic"] == c);
        match v["op"].as_str() {
            Some("publish") if v["topic"] == p.odom_topic.as_str() => self.on_odometry(&v["msg"]),
            Some("publish") if v["topic"] == TF => self.on_tf(&v["msg"], false),
            Some("publish") if v["topic"] == TF_STATIC => self.on_tf(&v["msg"], true),
            Some("publish") if on(&p.imu_topic) => self.attitude = imu_roll_pitch(&v["msg"]),
            Some("publish") if on(&p.pose_topic) => self.on_pose(&v["msg"]),
            Some("publish") if on(&p.robot_estop_topic) => self.on_robot_estop(&v["msg"]),
            Some("publish") if on(&p.points_topic) || on(&p.grid_map_topic) => {
                self.on_depth(&v["msg"], on(&p.points_topic))
            }
            Some("publish") if on(&p.camera_topic) => self.on_camera(&v["msg"]),
            Some("service_response") => self.on_type_answer(v),
            Some("status") => self.on_status(v),
            _ => {}
        }
    }

    /// Odometry: checked, given the IMU's attitude, and passed on; or shown refused.
    fn on_odometry(&mut self, msg: &Value) {
        if let Some(c) = RobotClock::of(&msg["header"]["stamp"], self.heard) {
            self.clock = Some(c);
        }
        let sample = odometry(msg, self.link.started.elapsed().as_secs_f64())
            .and_then(|s| self.link.plausible.check(&s).map(|()| s));
        match sample {
            Ok(mut s) => {
                // With a localised pose topic, odometry carries it on: the topic's own pose
                // is odom -> base (REP 105), whatever /tf has.
                if self.link.p.pose_topic.is_some() {
                    if let Some(iso) = odometry_isometry(&s) {
                        let base = self.link.p.base_frame.clone();
                        self.link.tf.set("odom", &base, s.t, iso, false);
                    }
                }
                // The pose in map or odom as /tf has it, where it does (REP 105).
                let (pose, source) = match tf_pose(&self.link.tf, &self.link.p.base_frame) {
                    Some((pose, source)) => (Some(pose), source),
                    None => (None, PoseSource::Topic),
                };
                if let Some(pose) = pose {
                    s.pose = pose;
                }
                self.note_odom_in_map(source);
                if self.pose_source != Some(source) {
                    self.pose_source = Some(source);
                    let said = match (&self.link.p.pose_topic, source) {
                        (Some(topic), PoseSource::Map) => {
                            format!("{topic} (localised), carried on by odometry")
                        }
                        _ => source.describe(&self.link.p.base_frame, &self.link.p.odom_topic),
                    };
                    tracing::info!(pose = %said, "rosbridge: the robot's pose");
                    self.link
                        .health
                        .send_modify(|h| h.pose_source = Some(said.into()));
                }
                if let Some((roll, pitch)) = self.attitude {
                    s.pose.roll = roll;
                    s.pose.pitch = pitch;
                }
                self.odom_at = Some(self.heard);
                if self.data_error.take().is_some() {
                    self.show();
                }
                // A full queue drops this sample for the next (the loop reads the newest);
                // a closed one is the runtime ending.
                self.link.telemetry.try_send(s).ok();
            }
            Err(e) => {
                if let Some(n) = self.refused.note(self.heard) {
                    tracing::warn!(error = ?e, refused = n, "rosbridge: odometry refused");
                }
                self.data_error = Some(format!(
                    "odometry on {} refused: {e}",
                    self.link.p.odom_topic
                ));
                self.show();
            }
        }
    }

    /// The robot's own e-stop (`std_msgs/Bool`): the runtime sends stops while it is set.
    fn on_robot_estop(&mut self, msg: &Value) {
        let Some(on) = msg["data"].as_bool() else {
            if let Some(n) = self.noisy.note(self.heard) {
                tracing::warn!(msg = %msg, times = n, "rosbridge: a robot e-stop message with no boolean `data`");
            }
            return;
        };
        if self.link.health.borrow().robot_estop != on {
            tracing::warn!(set = on, "rosbridge: the robot's own e-stop");
            self.link.health.send_modify(|h| h.robot_estop = on);
        }
    }

    /// Tells the recording where the odometry frame is in the map (`map -> odom`), when
    /// the pose is localised and that moved by more than a millimetre or a milliradian.
    fn note_odom_in_map(&mut self, source: PoseSource) {
        let now = match source {
            PoseSource::Map => crate::bridge::ros_tf::odom_in_map(&self.link.tf),
            _ => None,
        };
        let moved = |a: Option<crate::geom::Pose>, b: Option<crate::geom::Pose>| match (a, b) {
            (Some(a), Some(b)) => {
                let d = [a.x - b.x, a.y - b.y, a.z - b.z];
                let r = [a.roll - b.roll, a.pitch - b.pitch, a.yaw - b.yaw];
                d.iter().any(|v| v.abs() > 1e-3) || r.iter().any(|v| v.abs() > 1e-3)
            }
            (a, b) => a.is_some() != b.is_some(),
        };
        if moved(self.link.health.borrow().odom_in_map, now) {
            self.link.health.send_modify(|h| h.odom_in_map = now);
        }
    }

    /// A depth message (a point cloud when `cloud`, else a grid map) for the live map.
    fn on_depth(&mut self, msg: &Value, cloud: bool) {
        let t = self.link.started.elapsed().as_secs_f64();
        let scan = if cloud {
            crate::bridge::ros_scan::point_cloud2(msg, t)
                .and_then(|c| place(c, &self.link.tf, &self.link.p.base_frame))
                .map(crate::mapping::scan::Scan::Cloud)
        } else {
            crate::bridge::ros_scan::grid_map(msg, t).map(crate::mapping::scan::Scan::Grid)
        };
        match scan {
            Ok(s) => {
                self.link.depth.send_replace(Some(std::sync::Arc::new(s)));
                if self.depth_error.take().is_some() {
                    self.show();
                }
            }
            Err(e) => {
                if let Some(n) = self.noisy.note(self.heard) {
                    tracing::warn!(error = %e, times = n, "rosbridge: unusable depth message");
                }
                // Said on the dashboard and in /api/health: nothing of it is fused.
                if self.depth_error.as_deref() != Some(e.as_str()) {
                    self.depth_error = Some(e);
                    self.show();
                }
            }
        }
    }

    /// A camera image for the Camera card.
    fn on_camera(&mut self, msg: &Value) {
        match compressed_jpeg(msg) {
            Ok(jpeg) => {
                self.link.frames += 1;
                let frame = CameraFrame {
                    jpeg,
                    at: Instant::now(),
                    seq: self.link.frames,
                    camera: FRONT_CAMERA.into(),
                };
                // The front camera's name is always one a set takes.
                crate::bridge::publish_frame(&self.link.camera, frame).ok();
            }
            Err(e) => {
                if let Some(n) = self.noisy.note(self.heard) {
                    tracing::warn!(error = ?e, times = n, "rosbridge: unusable camera image");
                }
            }
        }
    }

    /// rosapi's answer on a topic's type: a mismatch is the link's error.
    fn on_type_answer(&mut self, v: &Value) {
        let p = &self.link.p;
        let (topic, expected) = match v["id"].as_str() {
            Some("tracksight-type-cmd") => (&p.cmd_topic, p.cmd_type.ros_type()),
            Some("tracksight-type-odom") => (&p.odom_topic, ODOMETRY),
            _ => return,
        };
        match (v["result"].as_bool(), v["values"]["type"].as_str()) {
            (Some(true), Some(reported)) => {
                if let Some(e) = type_mismatch(topic, reported, expected) {
                    tracing::error!("{e}");
                    self.type_error = Some(e);
                    self.show();
                }
            }
            _ => {
                tracing::info!(%topic, "rosapi did not answer: topic types not checked (is rosapi running?)")
            }
        }
    }

    /// A rosbridge status: logged; an error about our command topic is the link's error.
    fn on_status(&mut self, v: &Value) {
        let level = v["level"].as_str().unwrap_or("");
        let msg = v["msg"].as_str().unwrap_or("").to_string();
        if let Some(n) = self.noisy.note(self.heard) {
            tracing::warn!(level, msg = ?msg, times = n, "rosbridge status");
        }
        let ours = v["id"] == ADVERTISE_ID || msg.contains(self.link.p.cmd_topic.as_str());
        if level == "error" && ours && self.type_error.is_none() {
            self.type_error = Some(format!(
                "rosbridge refused our {} on {}: {msg}",
                self.link.p.cmd_type.ros_type(),
                self.link.p.cmd_topic
            ));
            self.show();
        }
    }

    /// A localised pose: the `map -> odom` it implies, into the buffer; a pose that cannot
    /// be used is the link's error until one can.
    fn on_pose(&mut self, msg: &Value) {
        let t = self.link.started.elapsed().as_secs_f64();
        let base = self.link.p.base_frame.clone();
        match localise(&mut self.link.tf, msg, &base, t) {
            Ok(_) => {
                if self.pose_error.take().is_some() {
                    self.show();
                }
            }
            Err(e) => {
                if let Some(n) = self.noisy.note(self.heard) {
                    tracing::warn!(error = %e, times = n, "rosbridge: localised pose not used");
                }
                let topic = self.link.p.pose_topic.clone().unwrap_or_default();
                let said = format!("the pose on {topic} is not used: {e}");
                if self.pose_error.as_deref() != Some(said.as_str()) {
                    self.pose_error = Some(said);
                    self.show();
                }
            }
        }
    }

    /// `/tf` or `/tf_static`: into the buffer.
    fn on_tf(&mut self, msg: &Value, fixed: bool) {
        let (transforms, bad) = tf_message(msg, self.link.started.elapsed().as_secs_f64());
        for (parent, child, t, iso) in transforms {
            self.link.tf.set(&parent, &child, t, iso, fixed);
        }
        if bad > 0 {
            if let Some(n) = self.noisy.note(self.heard) {
                tracing::warn!(
                    bad,
                    times = n,
                    "rosbridge: transforms without a frame or a valid quaternion skipped"
                );
            }
        }
    }

    /// Shows what is wrong (the type error first) as the link's error.
    fn show(&self) {
        let e = self
            .type_error
            .as_deref()
            .or(self.data_error.as_deref())
            .or(self.pose_error.as_deref())
            .or(self.depth_error.as_deref());
        self.link.health.send_if_modified(|h| h.set_error(e));
    }
}

/// An odometry sample's pose as a transform (odom -> base).
fn odometry_isometry(s: &RobotSample) -> Option<nalgebra::Isometry3<f64>> {
    let p = s.pose;
    let q = nalgebra::UnitQuaternion::from_euler_angles(p.roll, p.pitch, p.yaw);
    crate::tf::isometry([p.x, p.y, p.z], [q.i, q.j, q.k, q.w])
}
