//! `serve`'s checks: everything the command line names, loaded and checked once, as a
//! [`ServeConfig`] the server is built from.

use super::*;

/// A checked `serve` configuration.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// How the robot is reached.
    pub bridge: BridgeChoice,
    /// Where recordings go (`--record DIR`, else `recordings`).
    pub record: crate::record::RecordParams,
    /// Record from the start (`--record` given).
    pub record_at_start: bool,
    pub bind: SocketAddr,
    /// The world's terrain: the file's, or on a real link without `--terrain` a blank one
    /// that only gives the live map its ground height and materials ([`World::LiveOnly`]).
    pub terrain: Arc<Terrain>,
    /// What the world is taken from, as `serve`, `/api/health`, the dashboard and a
    /// recording's session say it.
    pub world: World,
    pub robot: Arc<RobotDescription>,
    /// The embedded simulated robot's description (`--sim-robot`, else `robot`).
    pub sim_robot: Arc<RobotDescription>,
    /// Online adaptation (`--adapt`, resolved: see [`ServeArgs::adapt`]).
    pub adapt: bool,
    pub start: PlanarPose,
    pub control: ControlParams,
    pub sim: SimParams,
    pub token: String,
    /// The token was generated (no `--token`): it is printed once at start-up, the only
    /// place it appears.
    pub token_generated: bool,
    /// Require the token from loopback clients too.
    pub token_on_loopback: bool,
    pub viewers_without_token: bool,
    /// The gamepad mapping, or None without a gamepad.
    pub gamepad: Option<crate::input::mapping::PadConfig>,
    /// The planner of auto mode, ready.
    pub planner: crate::plan::Planner,
    /// Explore mode's sensing radius (m).
    pub explore: Option<f64>,
    /// Where the live Foxglove WebSocket listens, if it does.
    pub foxglove_bind: Option<SocketAddr>,
    /// Which ground the predictor, assist and the planner work on.
    pub map: crate::mapping::MapMode,
    /// The live map's cell size (m).
    pub map_resolution_m: f64,
    /// The traversability network run on every depth frame (`None`: off).
    pub traversability: Option<Arc<crate::traverse::Model>>,
    /// The futures each command is judged on.
    pub ensemble: crate::predict::ensemble::EnsembleParams,
    /// The mission (`--mission`) and where its trials go.
    pub mission: Option<(crate::mission::Mission, std::path::PathBuf)>,
}

/// What the server takes the robot's world to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum World {
    /// The terrain file or built-in named by `--terrain` (or the embedded robot's world).
    Terrain,
    /// A real link with no `--terrain`: the live map alone, unknown until seen; it follows
    /// the robot wherever its odometry puts it. Nothing is invented.
    LiveOnly,
}

/// The blank terrain of [`World::LiveOnly`]: flat, no regions, no obstacles; its extent is
/// only where the live map starts (it follows the robot).
pub const LIVE_ONLY_TERRAIN: &str = "live map only";

/// Side of the live map that follows the robot (m): 40 m at 5 cm is 640,000 cells, about
/// 13 MB, and a 3 s prediction at 1 m/s needs 8 m of it.
pub const LIVE_ONLY_SIDE_M: f64 = 40.0;

impl World {
    /// In words, for `serve`'s first lines, `/api/health` and the dashboard.
    pub fn describe(self, terrain: &Terrain, map: crate::mapping::MapMode) -> String {
        use crate::mapping::MapMode;
        match (self, map) {
            (World::LiveOnly, _) => {
                "live map, nothing known beyond what the robot has seen".to_string()
            }
            (World::Terrain, MapMode::Prior) => format!("terrain {}", terrain.name),
            (World::Terrain, MapMode::PriorLive) => {
                format!(
                    "terrain {} as a prior, overwritten by what the robot sees",
                    terrain.name
                )
            }
            (World::Terrain, MapMode::Live) => format!(
                "live map within the extent of terrain {} (its ground unknown until seen)",
                terrain.name
            ),
        }
    }
}

impl ServeArgs {
    /// The world and the map mode: a real link with no `--terrain` gets the live map alone
    /// (never the built-in site, whose obstacles are not where the robot is).
    fn world(&self) -> Result<(Terrain, World, crate::mapping::MapMode), ConfigError> {
        use crate::mapping::MapMode;
        let real_link = self.bridge != "sim";
        match (&self.terrain, real_link) {
            (None, true) => {
                if let Some(m) = self.map.filter(|m| *m != MapMode::Live) {
                    return Err(ConfigError(format!(
                        "--map {}: a real robot with no --terrain has no terrain file to take as a prior; name one with --terrain, or drop --map (the live map alone)",
                        m.as_str()
                    )));
                }
                let mut t = Terrain::flat(LIVE_ONLY_TERRAIN, LIVE_ONLY_SIDE_M, 0.25, 0.8);
                t.origin = [-LIVE_ONLY_SIDE_M / 2.0, -LIVE_ONLY_SIDE_M / 2.0];
                Ok((t, World::LiveOnly, MapMode::Live))
            }
            (name, _) => {
                // A ROS robot that sends depth, with a terrain file: the file is a prior that
                // what the robot sees overwrites (the embedded robot's world is its truth).
                let ros_depth = self.bridge.starts_with("rosbridge://")
                    && (self.ros_points_topic.is_some() || self.ros_grid_map_topic.is_some());
                let default = if ros_depth {
                    MapMode::PriorLive
                } else {
                    MapMode::Prior
                };
                Ok((
                    load_terrain(name.as_deref().unwrap_or(DEFAULT_TERRAIN))?,
                    World::Terrain,
                    self.map.unwrap_or(default),
                ))
            }
        }
    }

    /// Checks everything `serve` was given and loads what it names.
    pub fn check(&self) -> Result<ServeConfig, ConfigError> {
        let (terrain, world, map) = self.world()?;
        let robot = load_robot(self.robot.as_deref().unwrap_or("storm"))?;
        let mission = match &self.mission {
            None => None,
            Some(spec) => Some(load_mission(spec, &terrain, self.seed)?),
        };
        if mission.is_some() && self.bridge != "sim" {
            return Err(ConfigError(
                "--mission needs the embedded simulated robot: its referee watches the robot's physics (drop --bridge)".into(),
            ));
        }
        let start = match &mission {
            Some(m) => m.start_pose(),
            None => self.start.unwrap_or_else(|| terrain.start_pose()),
        };
        if !terrain.contains(start.x, start.y) {
            let b = terrain.bounds();
            return Err(ConfigError(format!(
                "--start {},{},{}: off the terrain {} (x {:.2}..{:.2}, y {:.2}..{:.2})",
                start.x, start.y, start.yaw, terrain.name, b[0], b[2], b[1], b[3]
            )));
        }
        if !(50..=10_000).contains(&self.deadman_ms) {
            return Err(ConfigError(format!(
                "--deadman-ms {}: expected 50 to 10000 ms",
                self.deadman_ms
            )));
        }
        let token = self.token()?;
        let gamepad = self.gamepad()?;
        if let Some(r) = self.explore {
            if !(r.is_finite() && r >= 0.5) {
                return Err(ConfigError(format!(
                    "--explore {r}: expected a sensing radius of at least 0.5 m"
                )));
            }
        }
        let map_resolution_m = self
            .map_resolution
            .unwrap_or(robot.sensors.map_resolution_m);
        if !(map_resolution_m.is_finite() && (0.01..=1.0).contains(&map_resolution_m)) {
            return Err(ConfigError(format!(
                "--map-resolution {map_resolution_m}: expected a cell size of 0.01 to 1 m"
            )));
        }
        let robot = Arc::new(robot);
        let sim_robot = match &self.sim_robot {
            Some(r) => Arc::new(
                load_robot(r)
                    .map_err(|e| ConfigError(e.0.replacen("--robot", "--sim-robot", 1)))?,
            ),
            None => robot.clone(),
        };
        let bridge = BridgeChoice::parse(self)?;
        // Adapt to a real robot, and to an embedded one that is not the model.
        let adapt = self.adapt.unwrap_or(match bridge {
            BridgeChoice::Sim => sim_robot != robot,
            _ => true,
        });
        let planner = self.planner(&terrain, &robot, start, map)?;
        let ensemble = self.ensemble()?;
        Ok(ServeConfig {
            record: self.record_params(),
            record_at_start: self.record.is_some(),
            bridge,
            bind: self.bind,
            terrain: Arc::new(terrain),
            sim_robot: sim_robot.clone(),
            adapt,
            robot,
            start,
            control: ControlParams {
                deadman: Duration::from_millis(self.deadman_ms),
                ekf: load_ekf(self.ekf_config.as_deref())?,
                terrain_model: load_terrain_model(
                    "--terrain-model",
                    self.terrain_model.as_deref(),
                )?,
                ..ControlParams::default()
            },
            sim: SimParams {
                seed: self.seed,
                ..SimParams::default()
            },
            token,
            token_generated: self.token.is_none(),
            token_on_loopback: self.token_on_loopback,
            viewers_without_token: self.viewers_without_token,
            gamepad,
            planner,
            explore: self.explore,
            foxglove_bind: self.foxglove_bind,
            map,
            world,
            map_resolution_m,
            traversability: load_traversability_model(
                "--traversability-model",
                self.traversability_model.as_deref(),
            )?,
            ensemble,
            mission: mission.map(|m| {
                let out = self
                    .trials_out
                    .clone()
                    .unwrap_or_else(|| std::path::PathBuf::from("trials.jsonl"));
                (m, out)
            }),
        })
    }

    /// Where and how recordings are written (`--record`, `--record-ros2[-only]`).
    fn record_params(&self) -> crate::record::RecordParams {
        crate::record::RecordParams {
            ros2: match (self.record_ros2, self.record_ros2_only) {
                (_, true) => crate::record::ros2::Ros2Record::Only,
                (true, false) => crate::record::ros2::Ros2Record::Also,
                (false, false) => crate::record::ros2::Ros2Record::Off,
            },
            cmd_stamped: self.ros_cmd_type == crate::bridge::rosbridge::CmdType::TwistStamped,
            // A rosbridge robot's attitude comes from its IMU topic, if it has one.
            imu: !self.bridge.starts_with("rosbridge://") || self.ros_imu_topic.is_some(),
            ..crate::record::RecordParams::new(
                self.record
                    .clone()
                    .unwrap_or_else(|| std::path::PathBuf::from("recordings")),
            )
        }
    }

    /// `--token`, or a fresh random one.
    fn token(&self) -> Result<String, ConfigError> {
        match &self.token {
            Some(t) if t.len() < 8 => Err(ConfigError("--token: use at least 8 characters".into())),
            Some(t) => Ok(t.clone()),
            None => Ok(random_token()),
        }
    }

    /// The station gamepad's mapping (`--gamepad-config`), or none with `--no-gamepad`.
    fn gamepad(&self) -> Result<Option<crate::input::mapping::PadConfig>, ConfigError> {
        if self.no_gamepad {
            return Ok(None);
        }
        Ok(Some(match &self.gamepad_config {
            None => crate::input::mapping::PadConfig::default(),
            Some(path) => {
                let shown = path.display();
                let text = std::fs::read_to_string(path)
                    .map_err(|e| ConfigError(format!("--gamepad-config {shown}: {e}")))?;
                let c: crate::input::mapping::PadConfig = serde_json::from_str(&text)
                    .map_err(|e| ConfigError(format!("--gamepad-config {shown}: {e}")))?;
                c.check()
                    .map_err(|e| ConfigError(format!("--gamepad-config {shown}: {e}")))?;
                c
            }
        }))
    }

    /// Auto mode's planner on `terrain` for `robot` starting at `start`: blind with
    /// `--explore` or on a live map (the map patches it), else on the whole terrain.
    fn planner(
        &self,
        terrain: &Terrain,
        robot: &Arc<RobotDescription>,
        start: PlanarPose,
        map: crate::mapping::MapMode,
    ) -> Result<crate::plan::Planner, ConfigError> {
        let plan_params = crate::plan::PlanParams {
            resolution_m: self.resolution,
            physics: !self.kinematic,
            ..Default::default()
        };
        if self.explore.is_some() && map.is_live() {
            return Err(ConfigError(
                "--explore and --map live: choose one way for the robot to learn the ground".into(),
            ));
        }
        // On a live map the planner starts blind too, and the map patches it.
        let blind = self.explore.is_some() || map == crate::mapping::MapMode::Live;
        if blind {
            crate::plan::Planner::unexplored(
                terrain,
                terrain.height_at(start.x, start.y),
                robot.clone(),
                plan_params,
            )
        } else {
            crate::plan::Planner::new(terrain.clone(), robot.clone(), plan_params)
        }
        .map_err(|e| ConfigError(format!("--resolution {}: {e}", self.resolution)))
    }

    /// The futures each command is judged on (`--ensemble`, `--friction-spread`).
    fn ensemble(&self) -> Result<crate::predict::ensemble::EnsembleParams, ConfigError> {
        let defaults = crate::predict::ensemble::EnsembleParams::default();
        let n = self.ensemble.unwrap_or(defaults.n);
        if !(1..=256).contains(&n) {
            return Err(ConfigError(format!(
                "--ensemble {n}: expected 1 to 256 futures (1: one line, no envelope)"
            )));
        }
        let friction_spread = self.friction_spread.unwrap_or(defaults.friction_spread);
        if !(friction_spread.is_finite() && (0.0..=0.5).contains(&friction_spread)) {
            return Err(ConfigError(format!(
                "--friction-spread {friction_spread}: expected 0 to 0.5 (a relative standard deviation)"
            )));
        }
        Ok(crate::predict::ensemble::EnsembleParams {
            n,
            friction_spread,
            ..defaults
        })
    }
}

/// `--mission`: the built-in `search-and-rescue` (placed by `seed`) or a mission file,
/// checked against `terrain`.
pub fn load_mission(
    spec: &str,
    terrain: &Terrain,
    seed: u64,
) -> Result<crate::mission::Mission, ConfigError> {
    use crate::mission::{Mission, SEARCH_AND_RESCUE};
    if spec == SEARCH_AND_RESCUE {
        return Ok(Mission::search_and_rescue(terrain, seed));
    }
    let text = std::fs::read_to_string(spec).map_err(|e| {
        ConfigError(format!(
            "--mission {spec}: {e} (a mission file, or {SEARCH_AND_RESCUE})"
        ))
    })?;
    Mission::from_json(&text, terrain).map_err(|e| ConfigError(format!("--mission {spec}: {e}")))
}

fn random_token() -> String {
    use rand::Rng;
    let mut rng = rand::rng();
    (0..16)
        .map(|_| char::from(b"abcdefghjkmnpqrstuvwxyz23456789"[rng.random_range(0..31)]))
        .collect()
}
