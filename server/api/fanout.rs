//! What changed in the robot's state since the last look, as the messages a dashboard gets
//! and the recording keeps. One diff serves the websocket sessions and the recorder, so a
//! recording holds what dashboards saw.

use crate::input::gamepad::PadStatus;
use crate::protocol::{self, Control, ModeMsg, PoseInFrame, ServerMsg, Telemetry};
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
}

impl Tap for crate::record::Recorder {
    fn record(&self, topic: &str, publish_ns: u64, value: &impl serde::Serialize) {
        crate::record::Recorder::record(self, topic, publish_ns, value);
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

async fn run_record_loop(
    sources: Sources,
    mut mission_changes: Option<
        tokio::sync::broadcast::Receiver<Arc<crate::runtime::mission::MissionMsg>>,
    >,
    recorder: impl Tap,
    mut shutdown: watch::Receiver<bool>,
) {
    use crate::protocol::foxglove::{msgs, scene, sensing};
    let Sources {
        state: mut state_rx,
        mut predictions,
        pad: pad_rx,
        started_ns,
        terrain,
        mut camera,
        mut depth,
        map,
        mut traversability,
        mission,
    } = sources;
    // The mission at every change of its trial (its start, each count, its end), and once
    // a second while one runs.
    let mut mission = mission.map(|m| m.status);
    let mut mission_at = tokio::time::Instant::now();
    let publish = |t: f64| started_ns + (t.max(0.0) * 1e9) as u64;
    let mut diff = StateDiff::new();
    let mut last_slow = tokio::time::Instant::now();
    // The terrain again every 5 min, for a player that starts or seeks past the first.
    let mut ground = tokio::time::interval(Duration::from_secs(300));
    camera.mark_unchanged();
    let mut camera_open = true;
    // The newest camera frame recorded (frames count up across the cameras).
    let mut camera_seq = camera.borrow().iter().map(|f| f.seq).max().unwrap_or(0);
    depth.mark_unchanged();
    let mut depth_open = true;
    // The live map: all of it seen so far at the start, then the tiles that change, and
    // the whole observed part as a Foxglove grid every 5 s.
    let snapshot = |map: &crate::runtime::mapping::SharedMap| {
        let m = map.lock().ok()?;
        let t = (crate::record::now_ns().saturating_sub(started_ns)) as f64 / 1e9;
        Some((
            protocol::MapTiles::snapshot(&m, t, None),
            sensing::Grid::elevation(crate::record::now_ns(), &m),
        ))
    };
    let mut tiles = map.as_ref().map(|(m, tx)| {
        let rx = tx.subscribe();
        if let Some((s, _)) = snapshot(m) {
            recorder.record("/map", publish(s.t), &ServerMsg::MapTiles(Arc::new(s)));
        }
        rx
    });
    let mut grid = tokio::time::interval(Duration::from_secs(5));
    traversability.mark_unchanged();
    let mut traversability_open = true;
    loop {
        tokio::select! {
            r = traversability.changed(), if traversability_open => {
                if r.is_err() {
                    traversability_open = false;
                    continue;
                }
                let Some(v) = traversability.borrow_and_update().clone() else { continue };
                recorder.record("/traversability", publish(v.t), &ServerMsg::Traversability(v));
            }
            // Every publication of the robot's state (each measurement, each command).
            r = state_rx.changed() => {
                if r.is_err() { break; }
                let st = state_rx.borrow_and_update().clone();
                let at = publish(st.t);
                let slow = last_slow.elapsed() >= Duration::from_millis(200);
                if slow {
                    last_slow = tokio::time::Instant::now();
                }
                for (topic, m) in diff.messages(&st, None, &pad_rx, slow) {
                    recorder.record(topic, at, &m);
                    match topic {
                        "/telemetry" => {
                            recorder.record("/pose", at, &PoseInFrame::of(at, &st.pose));
                            recorder.record("/tf", at, &msgs::FrameTransform::robot(at, &st.pose));
                        }
                        "/plan" => {
                            recorder.record("/scene", at, &scene::plan(&st.plan, &terrain, at));
                        }
                        _ => {}
                    }
                }
            }
            r = predictions.changed() => {
                if r.is_err() { break; }
                let latest = predictions.borrow_and_update().clone();
                let at = publish(latest.as_ref().map_or(0.0, |p| p.t));
                let (p, a) = protocol::prediction_messages(latest.as_ref());
                recorder.record("/prediction", at, &p);
                recorder.record("/alert", at, &a);
                let path = scene::prediction(latest.as_ref().map(|l| &l.prediction), at);
                recorder.record("/scene", at, &path);
            }
            r = async { match mission_changes.as_mut() { Some(c) => c.recv().await, None => std::future::pending().await } } => {
                match r {
                    Ok(m) => {
                        mission_at = tokio::time::Instant::now();
                        recorder.record("/mission", crate::record::now_ns(), &ServerMsg::Mission(m));
                    }
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(n)) => tracing::warn!(missed = n, "the recording missed changes of the mission"),
                    Err(tokio::sync::broadcast::error::RecvError::Closed) => mission_changes = None,
                }
            }
            r = async { match mission.as_mut() { Some(m) => m.changed().await, None => std::future::pending().await } } => {
                if r.is_err() { mission = None; continue; }
                let Some(m) = mission.as_mut().map(|m| m.borrow_and_update().clone()) else { continue };
                let running = m.trial.is_some() && m.result.is_none();
                if running && mission_at.elapsed() >= Duration::from_secs(1) {
                    mission_at = tokio::time::Instant::now();
                    recorder.record("/mission", crate::record::now_ns(), &ServerMsg::Mission(m));
                }
            }
            _ = ground.tick() => {
                let at = crate::record::now_ns();
                recorder.record("/scene", at, &scene::terrain(&terrain, at));
            }
            r = camera.changed(), if camera_open => {
                if r.is_err() {
                    // The link has no camera (or it went): wait on the others.
                    camera_open = false;
                    continue;
                }
                let fresh: Vec<_> = camera.borrow_and_update().iter().filter(|f| f.seq > camera_seq).cloned().collect();
                for frame in fresh {
                    camera_seq = camera_seq.max(frame.seq);
                    // The front camera on `/camera`, the rear one on `/camera/rear`; others
                    // are not recorded.
                    let (topic, frame_id) = match frame.camera.as_str() {
                        crate::bridge::FRONT_CAMERA => ("/camera", msgs::CAMERA),
                        crate::bridge::REAR_CAMERA => ("/camera/rear", msgs::REAR_CAMERA),
                        _ => continue,
                    };
                    let at = crate::record::now_ns()
                        .saturating_sub(frame.at.elapsed().as_nanos() as u64);
                    recorder.record(topic, at, &msgs::CompressedImage::jpeg(at, &frame.jpeg).in_frame(frame_id));
                }
            }
            r = depth.changed(), if depth_open => {
                if r.is_err() {
                    depth_open = false;
                    continue;
                }
                let scan = depth.borrow_and_update().clone();
                if let Some(crate::mapping::scan::Scan::Depth(f)) = scan.as_deref() {
                    let at = crate::record::now_ns();
                    recorder.record("/depth", at, &sensing::RawImage::depth(at, f));
                }
            }
            r = async { match tiles.as_mut() { Some(t) => t.recv().await, None => std::future::pending().await } } => {
                use tokio::sync::broadcast::error::RecvError;
                let m = match r {
                    Ok(m) => m,
                    Err(RecvError::Lagged(_)) => match map.as_ref().and_then(|(m, _)| snapshot(m)) {
                        Some((s, _)) => Arc::new(s),
                        None => continue,
                    },
                    Err(RecvError::Closed) => { tiles = None; continue; }
                };
                recorder.record("/map", publish(m.t), &ServerMsg::MapTiles(m));
            }
            _ = grid.tick(), if map.is_some() => {
                if let Some((_, Some(g))) = map.as_ref().and_then(|(m, _)| snapshot(m)) {
                    recorder.record("/grid", crate::record::now_ns(), &g);
                }
            }
            _ = shutdown.changed() => break,
        }
    }
    // What the mission said before the stop and the loop had not written yet (a trial's
    // result, when the recording stops right after it).
    if let Some(c) = mission_changes.as_mut() {
        while let Ok(m) = c.try_recv() {
            recorder.record("/mission", crate::record::now_ns(), &ServerMsg::Mission(m));
        }
    }
}
