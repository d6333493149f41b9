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

/// Around the robot's start, this much ground (m) beyond its footprint is taken as known:
/// the camera never sees the band before the robot's nose (as elevation_mapping's initial
/// submap), and a robot that could not drive into it could never start. On a map that
/// follows the robot the start is where its first measured pose is.
pub const START_APRON_M: f64 = 0.5;

/// The live map shared with the API (a new dashboard's snapshot).
pub type SharedMap = Arc<Mutex<ElevationMap>>;

/// What the map task is given.
pub struct MapperParts {
    pub mode: MapMode,
    /// The map follows the robot ([`ElevationMap::recentre`]): a real robot with no terrain
    /// file, served wherever its odometry puts it.
    pub follows: bool,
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

/// The map task: fuses depth as it comes, and on every tick publishes the changed tiles,
/// feeds the planner and rebuilds the predictor's world; until shutdown.
async fn run(p: MapperParts) -> MapperStats {
    let MapperParts {
        mode,
        follows,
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
    let mut m = Mapper {
        // The ground changed since the planner was last told, and the patch in flight.
        unplanned: None,
        last_plan_feed: Instant::now(),
        feeding: None,
        stats: MapperStats::default(),
        camera: robot.sensors.depth_camera,
        view: None,
        built: None,
        half: robot.chassis.half_extents(),
        mode,
        follows,
        moves: 0,
        apron: !follows,
        map,
        base,
        robot,
        predict,
        local_params,
        state,
        predictor,
        tiles,
        planner,
        started,
    };
    let mut tick = tokio::time::interval(MAP_PERIOD);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            r = depth.changed() => {
                if r.is_err() {
                    // No depth from this link: keep marking the ground under the robot.
                    depth = watch::channel(None).1;
                    continue;
                }
                let Some(scan) = depth.borrow_and_update().clone() else { continue };
                m.on_scan(scan).await;
            }
            _ = tick.tick() => {
                if m.on_tick().await.is_err() {
                    break;
                }
            }
            _ = shutdown.changed() => break,
        }
    }
    tracing::info!(
        frames = m.stats.frames,
        rebuilds = m.stats.rebuilds,
        "live map stopped"
    );
    m.stats
}

/// The map is poisoned (a thread panicked holding it): the task ends.
struct Poisoned;

/// The map task's parts, and what it keeps between frames and ticks.
struct Mapper {
    mode: MapMode,
    follows: bool,
    /// The map's moves when tiles last went out: after a move every tile goes, `full`.
    moves: u64,
    /// The ground around the robot's start is known (at the start for a map of a terrain's
    /// extent; at the first measured pose for one that follows the robot).
    apron: bool,
    map: SharedMap,
    base: Arc<Terrain>,
    robot: Arc<RobotDescription>,
    predict: PredictParams,
    local_params: LocalParams,
    state: watch::Receiver<RobotState>,
    predictor: watch::Sender<Arc<Predictor>>,
    tiles: broadcast::Sender<Arc<MapTiles>>,
    planner: Option<crate::runtime::plan::PlanHandle>,
    started: Instant,
    /// The ground changed since the planner was last told.
    unplanned: Option<[f64; 4]>,
    last_plan_feed: Instant,
    /// The patch in flight to the planner.
    feeding: Option<tokio::task::JoinHandle<()>>,
    stats: MapperStats,
    camera: crate::robot::DepthCamera,
    /// Where the depth camera last looked, sent with the tiles.
    view: Option<CameraView>,
    /// The revision and centre the predictor's world was last built from.
    built: Option<(u64, [f64; 2])>,
    half: [f64; 2],
}

impl Mapper {
    /// A depth scan: fused into the map (on a blocking thread) where the robot's pose is
    /// known.
    async fn on_scan(&mut self, scan: Arc<crate::mapping::scan::Scan>) {
        let st = self.state.borrow().clone();
        if st.link != LinkState::Ok && scan.robot_pose().is_none() {
            return;
        }
        let pose = scan.robot_pose().unwrap_or(st.pose);
        if let crate::mapping::scan::Scan::Depth(frame) = &*scan {
            let (o, r) = frame.camera_in_world(pose);
            let axis = r * nalgebra::Vector3::x();
            self.view = Some(CameraView {
                x: o.x,
                y: o.y,
                yaw: axis.y.atan2(axis.x),
                hfov: 2.0 * (frame.width as f64 / 2.0 / frame.intrinsics[0]).atan(),
                range: frame.range_m,
            });
        }
        let map = self.map.clone();
        let t = self.started.elapsed().as_secs_f64();
        let (camera, half, follows) = (self.camera, self.half, self.follows);
        let job = tokio::task::spawn_blocking(move || {
            let began = Instant::now();
            let corners = crate::geom::PlanarPose {
                x: pose.x,
                y: pose.y,
                yaw: pose.yaw,
            }
            .rectangle(half);
            if let Ok(mut m) = map.lock() {
                if follows {
                    m.recentre([pose.x, pose.y]);
                }
                let how = crate::mapping::scan::Fusing::of(&camera, FUSED_RAYS, CARVED_RAYS);
                scan.fuse_into(&mut m, pose, t, &how);
                m.stand(&corners, pose.z, t);
            }
            began.elapsed().as_secs_f64() * 1e3
        });
        if let Ok(ms) = job.await {
            self.stats.frames += 1;
            self.stats.last_fuse_ms = ms;
        }
    }

    /// The tick: the ground under the robot, the changed tiles out, the planner fed, and
    /// the predictor's world rebuilt when due.
    async fn on_tick(&mut self) -> Result<(), Poisoned> {
        let st = self.state.borrow().clone();
        let here = [st.pose.x, st.pose.y];
        let near = self.publish_changes(&st, here)?;
        self.feed_planner(here);
        let due = match self.built {
            None => true,
            Some((_, c)) => near || (c[0] - here[0]).hypot(c[1] - here[1]) > RECENTRE_M,
        };
        // Only around a measured pose: before the first telemetry the state's pose is
        // not the robot's, and the world built at the start already covers it.
        if due && st.link == LinkState::Ok {
            self.rebuild(here, st.pose.z).await;
        }
        Ok(())
    }

    /// Marks the ground under the robot, sends the changed tiles, and notes them for the
    /// planner; whether any is within the predictor's crop around `here`.
    fn publish_changes(&mut self, st: &RobotState, here: [f64; 2]) -> Result<bool, Poisoned> {
        let t = self.started.elapsed().as_secs_f64();
        let (changed, near) = {
            let Ok(mut m) = self.map.lock() else {
                return Err(Poisoned);
            };
            if st.link == LinkState::Ok {
                if self.follows {
                    m.recentre(here);
                }
                let apron = if self.apron { 0.0 } else { START_APRON_M };
                self.apron = true;
                let corners = crate::geom::PlanarPose {
                    x: st.pose.x,
                    y: st.pose.y,
                    yaw: st.pose.yaw,
                }
                .rectangle([self.half[0] + apron, self.half[1] + apron]);
                m.stand(&corners, st.pose.z, t);
            }
            let which = m.take_changed();
            for &(ti, tj) in &which {
                let b = m.tile_bounds(ti, tj);
                self.unplanned = Some(match self.unplanned {
                    None => b,
                    Some(u) => [
                        u[0].min(b[0]),
                        u[1].min(b[1]),
                        u[2].max(b[2]),
                        u[3].max(b[3]),
                    ],
                });
            }
            // Changed tiles within the crop the predictor's world would cover.
            let reach = self.local_params.half_size_m;
            let near = which.iter().any(|&(ti, tj)| {
                let b = m.tile_bounds(ti, tj);
                b[0] <= here[0] + reach
                    && b[2] >= here[0] - reach
                    && b[1] <= here[1] + reach
                    && b[3] >= here[1] - reach
            });
            // After a move the tiles are all there is: a client starts again from them.
            let full = std::mem::replace(&mut self.moves, m.moves) != m.moves;
            let msg =
                (!which.is_empty() || full).then(|| MapTiles::of(&m, &which, full, t, self.view));
            (msg, near)
        };
        if let Some(msg) = changed {
            // No dashboard or recording subscribed: nobody to tell.
            self.tiles.send(Arc::new(msg)).ok();
        }
        Ok(near)
    }

    /// Patches the changed ground into the planner, at most every [`PLAN_PERIOD`] and one
    /// patch at a time.
    fn feed_planner(&mut self, here: [f64; 2]) {
        let idle = self.feeding.as_ref().is_none_or(|f| f.is_finished());
        let ready = idle && self.last_plan_feed.elapsed() >= PLAN_PERIOD;
        let (Some(plan), Some(b), true) = (&self.planner, self.unplanned, ready) else {
            return;
        };
        let patch = self
            .map
            .lock()
            .ok()
            .and_then(|m| crate::mapping::local::patch(&m, b));
        self.unplanned = None;
        self.last_plan_feed = Instant::now();
        if let Some(patch) = patch {
            let plan = plan.clone();
            self.feeding = Some(tokio::spawn(async move {
                if let Err(e) = plan.patch(patch, here).await {
                    tracing::debug!(error = %e, "the planner did not take the live map's patch");
                }
            }));
        }
    }

    /// Rebuilds the predictor's world around `here` (ground at `ground`) from the map, on a
    /// blocking thread.
    async fn rebuild(&mut self, here: [f64; 2], ground: f64) {
        let map = self.map.clone();
        let (base, robot) = (self.base.clone(), self.robot.clone());
        let (prior, local_params, predict) = (
            self.mode == MapMode::PriorLive,
            self.local_params,
            self.predict,
        );
        let job = tokio::task::spawn_blocking(move || {
            let began = Instant::now();
            let lm = {
                let m = map.lock().ok()?;
                local(&m, here, &base, prior, ground, &local_params)?
            };
            let revision = lm.revision;
            let p = Predictor::new(Arc::new(lm.terrain), robot, predict).ok()?;
            Some((
                p.with_known(Some(Arc::new(lm.known))),
                revision,
                began.elapsed().as_secs_f64() * 1e3,
            ))
        });
        match job.await {
            Ok(Some((p, rev, ms))) => {
                self.built = Some((rev, here));
                self.stats.rebuilds += 1;
                self.stats.last_rebuild_ms = ms;
                self.predictor.send_replace(Arc::new(p));
            }
            Ok(None) => tracing::warn!(
                x = here[0],
                y = here[1],
                "the live map has no world to predict in around the robot"
            ),
            Err(e) => tracing::error!(error = %e, "rebuilding the predictor's world failed"),
        }
    }
}
