//! What changed in the robot's state since the last look, as the messages a dashboard gets
//! and the recording keeps. One diff serves the websocket sessions and the recorder, so a
//! recording holds what dashboards saw.

use crate::input::gamepad::PadStatus;
use crate::protocol::foxglove::{frames, msgs, scene, sensing};
use crate::protocol::{self, Control, ModeMsg, PoseInFrame, ServerMsg, Telemetry};
use crate::record::ros2;
use crate::runtime::predict::LivePrediction;
use crate::runtime::{ClientId, Mode, RobotState};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;

/// `control` and `mode` when they change, `plan` when it does, `telemetry` per new
/// publication, `adrc` and `terrain_class` on `periodic` looks (and the terrain class also
/// when its label or window changes).
pub(super) struct StateDiff {
    seq: u64,
    /// The `control` message last sent, but for the seconds its request has left (which
    /// change at every look): sent again when any of the rest changes.
    control: Option<Control>,
    /// The mode and the seq of its latest change.
    mode: Option<(Mode, u64)>,
    plan: u64,
    terrain: Option<(Option<String>, crate::classify::WindowState)>,
}

impl StateDiff {
    pub(super) fn new() -> Self {
        Self {
            seq: 0,
            control: None,
            mode: None,
            plan: u64::MAX,
            terrain: None,
        }
    }

    /// `(topic, message)` pairs for `st`, as client `viewer` sees it (`None`: nobody's
    /// view, the recording's).
    pub(super) fn messages(
        &mut self,
        st: &RobotState,
        viewer: Option<ClientId>,
        pad: &watch::Receiver<PadStatus>,
        periodic: bool,
    ) -> Vec<(&'static str, ServerMsg)> {
        let mut out = Vec::new();
        let control = Control::of(st, viewer);
        let key = Control {
            request_expires_in_s: None,
            ..control.clone()
        };
        if self.control.as_ref() != Some(&key) {
            self.control = Some(key);
            out.push(("/control", ServerMsg::Control(control)));
        }
        let mode = (st.mode, st.mode_change.as_ref().map_or(0, |c| c.seq));
        if self.mode != Some(mode) {
            self.mode = Some(mode);
            out.push((
                "/mode",
                ServerMsg::Mode(ModeMsg {
                    mode: st.mode,
                    change: st.mode_change.clone(),
                }),
            ));
        }
        if periodic {
            out.push(("/adrc", ServerMsg::Adrc(st.slip)));
        }
        if let Some(tc) = &st.terrain {
            let key = (tc.label.clone(), tc.window);
            if periodic || self.terrain.as_ref() != Some(&key) {
                self.terrain = Some(key);
                out.push(("/terrain_class", ServerMsg::TerrainClass(tc.clone())));
            }
        }
        if st.plan.seq != self.plan {
            self.plan = st.plan.seq;
            out.push(("/plan", ServerMsg::Plan(st.plan.clone())));
        }
        if st.seq != self.seq {
            self.seq = st.seq;
            let t = Telemetry::of(st, viewer, &pad.borrow());
            out.push(("/telemetry", ServerMsg::Telemetry(Box::new(t))));
        }
        out
    }
}

/// What the tap reads: the robot's state, the predictions, the station's pad, the map and
/// the camera; and the
/// wall-clock time (ns) at the server clock's zero, which every recorded time is counted
/// from, however late the recording starts.
#[derive(Clone)]
pub struct Sources {
    pub state: watch::Receiver<RobotState>,
    pub predictions: watch::Receiver<Option<Arc<LivePrediction>>>,
    pub pad: watch::Receiver<PadStatus>,
    pub started_ns: u64,
    /// The map the scene shows.
    pub terrain: Arc<crate::terrain::Terrain>,
    /// Where the rear camera sits on the robot (`base_link -> rear_camera` on `/tf`), if
    /// the robot has one.
    pub rear_camera: Option<[f64; 6]>,
    pub camera: crate::bridge::CameraFeed,
    /// The robot's depth sensing (recorded as `/depth` images).
    pub depth: crate::bridge::DepthFeed,
    /// The live map and its changed tiles, if the map is live (`/map`, `/grid`).
    pub map: Option<(
        crate::runtime::mapping::SharedMap,
        tokio::sync::broadcast::Sender<Arc<crate::protocol::MapTiles>>,
    )>,
    /// The traversability network's verdicts (`/traversability`).
    pub traversability: watch::Receiver<Option<Arc<crate::protocol::TraversabilityMsg>>>,
    /// The mission and its trials (`/mission`), with `serve --mission`.
    pub mission: Option<crate::runtime::mission::MissionHandle>,
}

/// Where [`record_loop`] puts what it taps: a recorder, or the live Foxglove connections.
pub trait Tap: Send + 'static {
    /// `value` on `topic` (a recorded topic), published at `publish_ns`; never blocks.
    fn record(&self, topic: &str, publish_ns: u64, value: &impl serde::Serialize);
    /// Whether it takes ROS 2 messages (a recorder with `--record-ros2`), and which.
    fn ros2(&self) -> Option<Ros2Options> {
        None
    }
    /// A ROS 2 message on its channel, published at `publish_ns`; never blocks.
    fn record_ros2(&self, _: ros2::Channel, _publish_ns: u64, _: &impl serde::Serialize) {}
}

/// What of the robot's state goes on ROS 2's channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ros2Options {
    /// `/cmd_vel` is `TwistStamped` (as the robot is sent it).
    pub cmd_stamped: bool,
    /// `/imu` is written (the robot sends its attitude).
    pub imu: bool,
}

impl Tap for crate::record::Recorder {
    fn record(&self, topic: &str, publish_ns: u64, value: &impl serde::Serialize) {
        crate::record::Recorder::record(self, topic, publish_ns, value);
    }
    fn ros2(&self) -> Option<Ros2Options> {
        crate::record::Recorder::ros2(self).then(|| Ros2Options {
            cmd_stamped: self.cmd_stamped(),
            imu: self.imu(),
        })
    }
    fn record_ros2(&self, c: ros2::Channel, publish_ns: u64, m: &impl serde::Serialize) {
        crate::record::Recorder::record_ros2(self, c, publish_ns, m);
    }
}

/// Records what the server produces to MCAP, as a dashboard would see it: telemetry,
/// predictions and alerts, plans, ADRC estimates, terrain classes, who is in control; and
/// for Foxglove's panels the pose (`/pose`), the robot's frame (`/tf`), the 3D scene
/// (`/scene`: the terrain and obstacles at the start and every 5 min, the predicted path
/// with each prediction, the plan when it changes), camera frames (`/camera`), depth images
/// (`/depth`) and, with a live map, its tiles (`/map`) and the observed part as a grid
/// (`/grid`, every 5 s), the traversability network's verdicts (`/traversability`) and a
/// mission's trials (`/mission`). Runs
/// until `shutdown`; off the control path (the recorder's queue never blocks). The
/// mission's changes are subscribed to when this is called, not when the task first runs,
/// so that a trial started meanwhile is recorded from its start.
pub fn record_loop(
    sources: Sources,
    recorder: impl Tap,
    shutdown: watch::Receiver<bool>,
) -> impl std::future::Future<Output = ()> {
    let changes = sources.mission.as_ref().map(|m| m.changes.subscribe());
    run_record_loop(sources, changes, recorder, shutdown)
}

/// The recording loop: sets up (the live map's snapshot first), then records until
/// `shutdown` or the state's end, and at last what the mission said meanwhile.
async fn run_record_loop(
    sources: Sources,
    mission_changes: Option<
        tokio::sync::broadcast::Receiver<Arc<crate::runtime::mission::MissionMsg>>,
    >,
    recorder: impl Tap,
    shutdown: watch::Receiver<bool>,
) {
    RecordLoop::new(sources, mission_changes, recorder)
        .run(shutdown)
        .await;
}

/// What the recording loop watches, and what it last wrote.
struct RecordLoop<R> {
    recorder: R,
    started_ns: u64,
    terrain: Arc<crate::terrain::Terrain>,
    rear_camera: Option<[f64; 6]>,
    state_rx: watch::Receiver<RobotState>,
    predictions: watch::Receiver<Option<Arc<LivePrediction>>>,
    pad_rx: watch::Receiver<PadStatus>,
    diff: StateDiff,
    last_slow: tokio::time::Instant,
    camera: crate::bridge::CameraFeed,
    camera_open: bool,
    /// The newest camera frame recorded (frames count up across the cameras).
    camera_seq: u64,
    depth: crate::bridge::DepthFeed,
    depth_open: bool,
    map: Option<(
        crate::runtime::mapping::SharedMap,
        tokio::sync::broadcast::Sender<Arc<crate::protocol::MapTiles>>,
    )>,
    tiles: Option<tokio::sync::broadcast::Receiver<Arc<crate::protocol::MapTiles>>>,
    traversability: watch::Receiver<Option<Arc<crate::protocol::TraversabilityMsg>>>,
    traversability_open: bool,
    mission: Option<watch::Receiver<Arc<crate::runtime::mission::MissionMsg>>>,
    mission_changes:
        Option<tokio::sync::broadcast::Receiver<Arc<crate::runtime::mission::MissionMsg>>>,
    /// When the mission was last recorded.
    mission_at: tokio::time::Instant,
}

impl<R: Tap> RecordLoop<R> {
    /// The loop over `sources`, into `recorder`; the camera and the depth count from now,
    /// and the live map as seen so far is recorded at once.
    fn new(
        sources: Sources,
        mission_changes: Option<
            tokio::sync::broadcast::Receiver<Arc<crate::runtime::mission::MissionMsg>>,
        >,
        recorder: R,
    ) -> Self {
        let Sources {
            state,
            predictions,
            pad,
            started_ns,
            terrain,
            rear_camera,
            mut camera,
            mut depth,
            map,
            traversability,
            mission,
        } = sources;
        // The mission at every change of its trial (its start, each count, its end), and
        // once a second while one runs.
        let mission = mission.map(|m| m.status);
        let mission_at = tokio::time::Instant::now();
        let last_slow = tokio::time::Instant::now();
        camera.mark_unchanged();
        let camera_seq = camera.borrow().iter().map(|f| f.seq).max().unwrap_or(0);
        depth.mark_unchanged();
        let mut r = RecordLoop {
            recorder,
            started_ns,
            terrain,
            rear_camera,
            state_rx: state,
            predictions,
            pad_rx: pad,
            diff: StateDiff::new(),
            last_slow,
            camera,
            camera_open: true,
            camera_seq,
            depth,
            depth_open: true,
            map,
            tiles: None,
            traversability,
            traversability_open: true,
            mission,
            mission_changes,
            mission_at,
        };
        // The live map: all of it seen so far at the start, then the tiles that change,
        // and the whole observed part as a Foxglove grid every 5 s.
        r.tiles = r.map.as_ref().map(|(_, tx)| tx.subscribe());
        if let Some((s, _)) = r.snapshot() {
            let at = r.publish(s.t);
            r.recorder
                .record("/map", at, &ServerMsg::MapTiles(Arc::new(s)));
        }
        r.traversability.mark_unchanged();
        r
    }

    /// Records until `shutdown` (or the state's end), then what the mission said before
    /// the stop and the loop had not written yet (a trial's result, when the recording
    /// stops right after it).
    async fn run(mut self, mut shutdown: watch::Receiver<bool>) {
        // The terrain again every 5 min, for a player that starts or seeks past the first.
        let mut ground = tokio::time::interval(Duration::from_secs(300));
        let mut grid = tokio::time::interval(Duration::from_secs(5));
        loop {
            tokio::select! {
                r = self.traversability.changed(), if self.traversability_open => self.on_traversability(r.is_ok()),
                // Every publication of the robot's state (each measurement, each command).
                r = self.state_rx.changed() => {
                    if r.is_err() { break; }
                    self.on_state();
                }
                r = self.predictions.changed() => {
                    if r.is_err() { break; }
                    self.on_prediction();
                }
                r = async { match self.mission_changes.as_mut() { Some(c) => c.recv().await, None => std::future::pending().await } } => self.on_mission_change(r),
                r = async { match self.mission.as_mut() { Some(m) => m.changed().await, None => std::future::pending().await } } => self.on_mission(r.is_ok()),
                _ = ground.tick() => {
                    let at = crate::record::now_ns();
                    self.recorder.record("/scene", at, &scene::terrain(&self.terrain, at));
                }
                r = self.camera.changed(), if self.camera_open => self.on_camera(r.is_ok()),
                r = self.depth.changed(), if self.depth_open => self.on_depth(r.is_ok()),
                r = async { match self.tiles.as_mut() { Some(t) => t.recv().await, None => std::future::pending().await } } => self.on_tiles(r),
                _ = grid.tick(), if self.map.is_some() => {
                    if let Some((_, Some(g))) = self.snapshot() {
                        self.recorder.record("/grid", crate::record::now_ns(), &g);
                    }
                }
                _ = shutdown.changed() => break,
            }
        }
        if let Some(c) = self.mission_changes.as_mut() {
            while let Ok(m) = c.try_recv() {
                self.recorder
                    .record("/mission", crate::record::now_ns(), &ServerMsg::Mission(m));
            }
        }
    }

    /// Server time `t` (s) as a publish time (ns on the wall clock).
    fn publish(&self, t: f64) -> u64 {
        self.started_ns + (t.max(0.0) * 1e9) as u64
    }

    /// The live map as seen so far, as tiles and as a Foxglove grid (if anything is).
    fn snapshot(&self) -> Option<(protocol::MapTiles, Option<sensing::Grid>)> {
        let (map, _) = self.map.as_ref()?;
        let m = map.lock().ok()?;
        let t = (crate::record::now_ns().saturating_sub(self.started_ns)) as f64 / 1e9;
        Some((
            protocol::MapTiles::snapshot(&m, t, None),
            sensing::Grid::elevation(crate::record::now_ns(), &m),
        ))
    }

    /// The traversability network's newest verdict (`open`: its channel still is).
    fn on_traversability(&mut self, open: bool) {
        if !open {
            self.traversability_open = false;
            return;
        }
        let Some(v) = self.traversability.borrow_and_update().clone() else {
            return;
        };
        let at = self.publish(v.t);
        self.recorder
            .record("/traversability", at, &ServerMsg::Traversability(v));
    }

    /// A publication of the robot's state: what changed, with the pose, the frame and the
    /// plan's scene.
    fn on_state(&mut self) {
        let st = self.state_rx.borrow_and_update().clone();
        let at = self.publish(st.t);
        let slow = self.last_slow.elapsed() >= Duration::from_millis(200);
        if slow {
            self.last_slow = tokio::time::Instant::now();
        }
        let recorder = &self.recorder;
        for (topic, m) in self.diff.messages(&st, None, &self.pad_rx, slow) {
            recorder.record(topic, at, &m);
            match topic {
                "/telemetry" => {
                    recorder.record("/pose", at, &PoseInFrame::of(at, &st.pose));
                    let tf = frames::robot(at, &st.pose, st.odom_in_map.as_ref());
                    record_tf(recorder, at, &tf);
                    if let Some(o) = recorder.ros2() {
                        ros2_state(recorder, at, &st, &tf[1], o);
                    }
                }
                "/plan" => {
                    recorder.record("/scene", at, &scene::plan(&st.plan, &self.terrain, at));
                }
                _ => {}
            }
        }
    }

    /// The newest prediction: its messages, and its path in the scene.
    fn on_prediction(&mut self) {
        let latest = self.predictions.borrow_and_update().clone();
        let at = self.publish(latest.as_ref().map_or(0.0, |p| p.t));
        let (p, a) = protocol::prediction_messages(latest.as_ref());
        self.recorder.record("/prediction", at, &p);
        self.recorder.record("/alert", at, &a);
        if self.recorder.ros2().is_some() {
            let advisory = latest.as_deref().map(advisory);
            let st = self.state_rx.borrow();
            let link = crate::bridge::ros_advice::LinkSaid {
                rtt_ms: None,
                error: (st.link != crate::runtime::LinkState::Ok)
                    .then(|| format!("link {:?}", st.link).to_lowercase()),
                estop: st.estop,
            };
            ros2_advice(&self.recorder, at, advisory.as_ref(), &link);
        }
        let path = scene::prediction(latest.as_ref().map(|l| &l.prediction), at);
        self.recorder.record("/scene", at, &path);
    }

    /// A change of the mission's trial.
    fn on_mission_change(
        &mut self,
        r: Result<
            Arc<crate::runtime::mission::MissionMsg>,
            tokio::sync::broadcast::error::RecvError,
        >,
    ) {
        match r {
            Ok(m) => {
                self.mission_at = tokio::time::Instant::now();
                self.recorder
                    .record("/mission", crate::record::now_ns(), &ServerMsg::Mission(m));
            }
            Err(tokio::sync::broadcast::error::RecvError::Lagged(n)) => {
                tracing::warn!(missed = n, "the recording missed changes of the mission")
            }
            Err(tokio::sync::broadcast::error::RecvError::Closed) => self.mission_changes = None,
        }
    }

    /// The mission's status (`open`: its channel still is), recorded once a second while a
    /// trial runs.
    fn on_mission(&mut self, open: bool) {
        if !open {
            self.mission = None;
            return;
        }
        let Some(m) = self.mission.as_mut().map(|m| m.borrow_and_update().clone()) else {
            return;
        };
        let running = m.trial.is_some() && m.result.is_none();
        if running && self.mission_at.elapsed() >= Duration::from_secs(1) {
            self.mission_at = tokio::time::Instant::now();
            self.recorder
                .record("/mission", crate::record::now_ns(), &ServerMsg::Mission(m));
        }
    }

    /// New camera frames (`open`: the feed still is): the front camera on `/camera`, the
    /// rear one on `/camera/rear`; others are not recorded.
    fn on_camera(&mut self, open: bool) {
        if !open {
            // The link has no camera (or it went): wait on the others.
            self.camera_open = false;
            return;
        }
        let fresh: Vec<_> = self
            .camera
            .borrow_and_update()
            .iter()
            .filter(|f| f.seq > self.camera_seq)
            .cloned()
            .collect();
        for frame in fresh {
            self.camera_seq = self.camera_seq.max(frame.seq);
            let (topic, frame_id) = match frame.camera.as_str() {
                crate::bridge::FRONT_CAMERA => ("/camera", msgs::CAMERA),
                crate::bridge::REAR_CAMERA => ("/camera/rear", frames::REAR_CAMERA_OPTICAL),
                _ => continue,
            };
            let at = crate::record::now_ns().saturating_sub(frame.at.elapsed().as_nanos() as u64);
            if let (Some(mount), frames::REAR_CAMERA_OPTICAL) = (self.rear_camera, frame_id) {
                let body = frames::mounted(at, msgs::REAR_CAMERA, mount);
                let optical = frames::optical(at, msgs::REAR_CAMERA, frames::REAR_CAMERA_OPTICAL);
                record_tf(&self.recorder, at, &[body, optical]);
            }
            let image = msgs::CompressedImage::jpeg(at, &frame.jpeg).in_frame(frame_id);
            self.recorder.record(topic, at, &image);
        }
    }

    /// The newest depth scan (`open`: the feed still is), recorded if it is a depth image.
    fn on_depth(&mut self, open: bool) {
        if !open {
            self.depth_open = false;
            return;
        }
        let scan = self.depth.borrow_and_update().clone();
        if let Some(crate::mapping::scan::Scan::Depth(f)) = scan.as_deref() {
            let at = crate::record::now_ns();
            // Where the camera is and how it projects, with every image: a frame's mount
            // and intrinsics are its own (a robot-ws robot sends them).
            let r = &self.recorder;
            let body = frames::mounted(at, frames::DEPTH_CAMERA, f.mount);
            let optical = frames::optical(at, frames::DEPTH_CAMERA, frames::DEPTH_CAMERA_OPTICAL);
            record_tf(r, at, &[body, optical]);
            let calibration = frames::CameraCalibration::pinhole(
                at,
                frames::DEPTH_CAMERA_OPTICAL,
                [f.width, f.height],
                f.intrinsics,
            );
            r.record("/depth/calibration", at, &calibration);
            r.record("/depth", at, &sensing::RawImage::depth(at, f));
        }
    }

    /// Tiles of the live map that changed; everything again after falling behind.
    fn on_tiles(
        &mut self,
        r: Result<Arc<crate::protocol::MapTiles>, tokio::sync::broadcast::error::RecvError>,
    ) {
        use tokio::sync::broadcast::error::RecvError;
        let m = match r {
            Ok(m) => m,
            Err(RecvError::Lagged(_)) => match self.snapshot() {
                Some((s, _)) => Arc::new(s),
                None => return,
            },
            Err(RecvError::Closed) => {
                self.tiles = None;
                return;
            }
        };
        let at = self.publish(m.t);
        self.recorder.record("/map", at, &ServerMsg::MapTiles(m));
    }
}

/// Transforms on the JSON `/tf` (one message each, as Foxglove's schema has it) and, with
/// ROS 2 channels, as one `tf2_msgs/msg/TFMessage`.
fn record_tf(recorder: &impl Tap, at: u64, ts: &[msgs::FrameTransform]) {
    for t in ts {
        recorder.record("/tf", at, t);
    }
    if recorder.ros2().is_some() {
        recorder.record_ros2(ros2::Channel::Tf, at, &ros2::TfMessage::of(ts));
    }
}

/// The robot's state on ROS 2's channels: `/odom` (`odom_base`, the measured motion),
/// `/imu` (the attitude, the turn rate; when the robot sends its attitude) and `/cmd_vel`
/// (the command in force, as the robot is sent it: stamped now in `base_link` with
/// `--ros-cmd-type twist-stamped`).
fn ros2_state(
    r: &impl Tap,
    at: u64,
    st: &crate::runtime::RobotState,
    odom_base: &msgs::FrameTransform,
    o: Ros2Options,
) {
    use ros2::Channel;
    r.record_ros2(
        Channel::Odom,
        at,
        &ros2::Odometry::of(at, odom_base, st.twist),
    );
    if o.imu {
        r.record_ros2(Channel::Imu, at, &ros2::Imu::of(at, &st.pose, st.twist.w));
    }
    let twist = ros2::Twist::planar(st.cmd);
    if o.cmd_stamped {
        let header = ros2::Header::new(at, msgs::BASE_LINK);
        r.record_ros2(Channel::CmdVel, at, &ros2::TwistStamped { header, twist });
    } else {
        r.record_ros2(Channel::CmdVel, at, &twist);
    }
}

/// A prediction's markers (in `map`, where the robot's pose is) and diagnostics on
/// `/tracksight/prediction` and `/diagnostics`: what `--ros-publish-prediction` and
/// `--ros-publish-alerts` publish.
fn ros2_advice(
    r: &impl Tap,
    at: u64,
    a: Option<&crate::bridge::ros_advice::Advisory>,
    link: &crate::bridge::ros_advice::LinkSaid,
) {
    match ros2::advice(a, link, at, msgs::MAP) {
        Ok((markers, diagnostics)) => {
            if let Some(m) = markers {
                r.record_ros2(ros2::Channel::Prediction, at, &m);
            }
            r.record_ros2(ros2::Channel::Diagnostics, at, &diagnostics);
        }
        Err(e) => tracing::warn!(error = %e, "the prediction's ROS 2 messages did not build"),
    }
}

/// The live prediction as the dashboard shows it, for ROS (the markers and diagnostics).
pub fn advisory(l: &LivePrediction) -> crate::bridge::ros_advice::Advisory {
    crate::bridge::ros_advice::Advisory {
        prediction: l.prediction.clone(),
        verdict: l.call.verdict,
        time_to_failure: l.call.time_to_failure,
        share: l.call.share,
    }
}
