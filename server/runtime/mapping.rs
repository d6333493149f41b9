//! The live map task (`serve --map live|prior+live`): fuses every depth image the robot
//! sends into the elevation map, marks the ground under the robot as it drives, sends the
//! changed tiles to the dashboards twice a second, and rebuilds the predictor's local world
//! around the robot from the map (at most every 0.5 s, when cells near it changed or the
//! robot moved away from the last crop's centre).

use crate::bridge::DepthFeed;
use crate::mapping::local::{local, LocalParams};
use crate::mapping::{ElevationMap, MapMode};
use crate::predict::{PredictParams, Predictor};
use crate::robot::RobotDescription;
use crate::runtime::wire::map::{CameraView, MapTiles};
use crate::runtime::{LinkState, RobotState};
use crate::terrain::Terrain;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, watch};

/// How often tiles go out and the predictor's world may be rebuilt.
pub const MAP_PERIOD: Duration = Duration::from_millis(500);
/// How often the planner is told of the changed ground.
pub const PLAN_PERIOD: Duration = Duration::from_secs(1);
/// The predictor's world is recentred when the robot is this far from its centre (m).
pub const RECENTRE_M: f64 = 1.0;
/// Rays walked as upper bounds per image at most (the rest are fused only).
pub const CARVED_RAYS: usize = 4000;
/// Rays fused per image at most (larger images are subsampled).
pub const FUSED_RAYS: usize = 20_000;

/// The live map shared with the API (a new dashboard's snapshot).
pub type SharedMap = Arc<Mutex<ElevationMap>>;

/// What the map task is given.
pub struct MapperParts {
    pub mode: MapMode,
    pub map: SharedMap,
    /// The terrain file: materials and default friction, and in `prior+live` its regions and
    /// box obstacles.
    pub base: Arc<Terrain>,
    pub robot: Arc<RobotDescription>,
    pub predict: PredictParams,
    pub local: LocalParams,
    pub depth: DepthFeed,
    pub state: watch::Receiver<RobotState>,
    /// Where the rebuilt predictors go.
    pub predictor: watch::Sender<Arc<Predictor>>,
    pub tiles: broadcast::Sender<Arc<MapTiles>>,
    /// The planner of auto mode: the changed ground is patched into it every
    /// [`PLAN_PERIOD`] (and a plan being driven repaired over it).
    pub planner: Option<crate::runtime::plan::PlanHandle>,
    /// Server time of the epoch.
    pub started: Instant,
    pub shutdown: watch::Receiver<bool>,
}

/// Counters the task keeps, for logs and benchmarks.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MapperStats {
    pub frames: u64,
    pub rebuilds: u64,
    pub last_fuse_ms: f64,
    pub last_rebuild_ms: f64,
}

/// Starts the map task.
pub fn spawn(parts: MapperParts) -> tokio::task::JoinHandle<MapperStats> {
    tokio::spawn(run(parts))
}

async fn run(p: MapperParts) -> MapperStats {
    let MapperParts {
        mode,
        map,
        base,
        robot,
        predict,
        local: local_params,
        mut depth,
        state,
        predictor,
        tiles,
        planner,
        started,
        mut shutdown,
    } = p;
    // The ground changed since the planner was last told, and the patch in flight.
    let mut unplanned: Option<[f64; 4]> = None;
    let mut last_plan_feed = Instant::now();
    let mut feeding: Option<tokio::task::JoinHandle<()>> = None;
    let mut stats = MapperStats::default();
    let mut tick = tokio::time::interval(MAP_PERIOD);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let camera = robot.sensors.depth_camera;
    let mut view: Option<CameraView> = None;
    // The revision and centre the predictor's world was last built from.
    let mut built: Option<(u64, [f64; 2])> = None;
    let half = robot.chassis.half_extents();
    loop {
        tokio::select! {
            r = depth.changed() => {
                if r.is_err() {
                    // No depth from this link: keep marking the ground under the robot.
                    depth = watch::channel(None).1;
                    continue;
                }
                let Some(scan) = depth.borrow_and_update().clone() else { continue };
                let st = state.borrow().clone();
                if st.link != LinkState::Ok && scan.robot_pose().is_none() {
                    continue;
                }
                let pose = scan.robot_pose().unwrap_or(st.pose);
                if let crate::mapping::scan::Scan::Depth(frame) = &*scan {
                    let (o, r) = frame.camera_in_world(pose);
                    let axis = r * nalgebra::Vector3::x();
                    view = Some(CameraView {
                        x: o.x,
                        y: o.y,
                        yaw: axis.y.atan2(axis.x),
                        hfov: 2.0 * (frame.width as f64 / 2.0 / frame.intrinsics[0]).atan(),
                        range: frame.range_m,
                    });
                }
                let map = map.clone();
                let t = started.elapsed().as_secs_f64();
                let job = tokio::task::spawn_blocking(move || {
                    let began = Instant::now();
                    let corners = crate::geom::PlanarPose { x: pose.x, y: pose.y, yaw: pose.yaw }.rectangle(half);
                    if let Ok(mut m) = map.lock() {
                        scan.fuse_into(&mut m, pose, &camera.mount, camera.noise_per_m2, t, FUSED_RAYS, CARVED_RAYS);
                        m.stand(&corners, pose.z, t);
                    }
                    began.elapsed().as_secs_f64() * 1e3
                });
                if let Ok(ms) = job.await {
                    stats.frames += 1;
                    stats.last_fuse_ms = ms;
                }
            }
            _ = tick.tick() => {
                let st = state.borrow().clone();
                let t = started.elapsed().as_secs_f64();
                let here = [st.pose.x, st.pose.y];
                let (changed, near) = {
                    let Ok(mut m) = map.lock() else { break };
                    if st.link == LinkState::Ok {
                        let corners = crate::geom::PlanarPose { x: st.pose.x, y: st.pose.y, yaw: st.pose.yaw }.rectangle(half);
                        m.stand(&corners, st.pose.z, t);
                    }
                    let which = m.take_changed();
                    for &(ti, tj) in &which {
                        let b = m.tile_bounds(ti, tj);
                        unplanned = Some(match unplanned {
                            None => b,
                            Some(u) => [u[0].min(b[0]), u[1].min(b[1]), u[2].max(b[2]), u[3].max(b[3])],
                        });
                    }
                    // Changed tiles within the crop the predictor's world would cover.
                    let reach = local_params.half_size_m;
                    let near = which.iter().any(|&(ti, tj)| {
                        let b = m.tile_bounds(ti, tj);
                        b[0] <= here[0] + reach && b[2] >= here[0] - reach && b[1] <= here[1] + reach && b[3] >= here[1] - reach
                    });
                    ((!which.is_empty()).then(|| MapTiles::of(&m, &which, false, t, view)), near)
                };
                if let Some(msg) = changed {
                    // No dashboard or recording subscribed: nobody to tell.
                    tiles.send(Arc::new(msg)).ok();
                }
                let idle = feeding.as_ref().is_none_or(|f| f.is_finished());
                if let (Some(plan), Some(b), true) = (&planner, unplanned, idle && last_plan_feed.elapsed() >= PLAN_PERIOD) {
                    let patch = map.lock().ok().and_then(|m| crate::mapping::local::patch(&m, b));
                    unplanned = None;
                    last_plan_feed = Instant::now();
                    if let Some(patch) = patch {
                        let plan = plan.clone();
                        feeding = Some(tokio::spawn(async move {
                            if let Err(e) = plan.patch(patch, here).await {
                                tracing::debug!(error = %e, "the planner did not take the live map's patch");
                            }
                        }));
                    }
                }
                let due = match built {
                    None => true,
                    Some((_, c)) => near || (c[0] - here[0]).hypot(c[1] - here[1]) > RECENTRE_M,
                };
                // Only around a measured pose: before the first telemetry the state's pose is
                // not the robot's, and the world built at the start already covers it.
                if !due || st.link != LinkState::Ok {
                    continue;
                }
                let map = map.clone();
                let (base, robot) = (base.clone(), robot.clone());
                let ground = st.pose.z;
                let job = tokio::task::spawn_blocking(move || {
                    let began = Instant::now();
                    let lm = {
                        let m = map.lock().ok()?;
                        local(&m, here, &base, mode == MapMode::PriorLive, ground, &local_params)?
                    };
                    let revision = lm.revision;
                    let p = Predictor::new(Arc::new(lm.terrain), robot, predict).ok()?;
                    Some((p.with_known(Some(Arc::new(lm.known))), revision, began.elapsed().as_secs_f64() * 1e3))
                });
                match job.await {
                    Ok(Some((p, rev, ms))) => {
                        built = Some((rev, here));
                        stats.rebuilds += 1;
                        stats.last_rebuild_ms = ms;
                        predictor.send_replace(Arc::new(p));
                    }
                    Ok(None) => tracing::warn!(x = here[0], y = here[1], "the live map has no world to predict in around the robot"),
                    Err(e) => tracing::error!(error = %e, "rebuilding the predictor's world failed"),
                }
            }
            _ = shutdown.changed() => break,
        }
    }
    tracing::info!(
        frames = stats.frames,
        rebuilds = stats.rebuilds,
        "live map stopped"
    );
    stats
}
