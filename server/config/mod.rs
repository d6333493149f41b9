//! The command line (clap) and the checked configuration it becomes. Two layers: flags as
//! the user typed them ([`args`]), then [`ServeConfig`] holding loaded engines' inputs. Every refusal
//! says what is wrong and how to fix it.

//!
//! - [`args`]: the clap structs and flag parsers.
//! - this file: the checks that turn them into configurations ([`ServeConfig`], ...).
//! - [`load`]: loading terrains, robots, terrain models and EKF parameters.

pub mod args;
pub mod calibrate;
pub mod lab_args;
pub mod load;
mod serve;
pub mod study;
pub mod traversability;

pub use serve::{load_mission, ServeConfig, World, LIVE_ONLY_SIDE_M, LIVE_ONLY_TERRAIN};

pub use args::*;
pub use load::*;

use crate::geom::PlanarPose;
use crate::robot::RobotDescription;
use crate::runtime::ControlParams;
use crate::sim::SimParams;
use crate::terrain::{Terrain, DEFAULT_TERRAIN};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

impl ReplayArgs {
    /// The playback parameters, checked.
    pub fn params(&self) -> Result<crate::replay::server::ReplayParams, ConfigError> {
        let (lo, hi) = crate::replay::server::SPEED_RANGE;
        if !(self.speed.is_finite() && self.speed >= lo && self.speed <= hi) {
            return Err(ConfigError(format!(
                "--speed {}: expected a number from {lo} to {hi}",
                self.speed
            )));
        }
        Ok(crate::replay::server::ReplayParams {
            speed: self.speed,
            paused: self.paused,
        })
    }
}

/// A checked `eval-tracking` request.
pub struct EvalTrackingConfig {
    pub terrain: Arc<Terrain>,
    pub robot: Arc<RobotDescription>,
    pub start: PlanarPose,
    pub controllers: Vec<crate::lab::tracking::Controller>,
    pub params: crate::lab::tracking::TrackingParams,
    pub trials: usize,
    pub plot: Option<std::path::PathBuf>,
}

impl EvalTrackingArgs {
    pub fn check(&self) -> Result<EvalTrackingConfig, ConfigError> {
        use crate::lab::tracking::{Controller, TrackingParams};
        let terrain = load_terrain(&self.terrain)?;
        let robot = load_robot(&self.robot)?;
        if !(self.square.is_finite() && self.square >= 0.5 && self.square <= 100.0) {
            return Err(ConfigError(format!(
                "--square {}: expected the side of the square in metres, 0.5 to 100",
                self.square
            )));
        }
        if !(1..=100).contains(&self.trials) {
            return Err(ConfigError(format!(
                "--trials {}: expected 1 to 100",
                self.trials
            )));
        }
        if let Some(p) = &self.plot {
            if p.extension().and_then(|e| e.to_str()) != Some("svg") {
                return Err(ConfigError(format!(
                    "--plot {}: the plot is an SVG; name the file *.svg",
                    p.display()
                )));
            }
        }
        let start = self.start.unwrap_or_else(|| match terrain.start {
            Some([x, y, yaw]) => PlanarPose { x, y, yaw },
            None => {
                let b = terrain.bounds();
                PlanarPose {
                    x: b[0] + 1.0,
                    y: b[1] + 1.0,
                    yaw: 0.0,
                }
            }
        });
        // Every corner of the square must be on the map with room for the robot.
        let (c, s) = (start.yaw.cos(), start.yaw.sin());
        for (u, v) in [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)] {
            let (u, v) = (u * self.square, v * self.square);
            let (x, y) = (start.x + u * c - v * s, start.y + u * s + v * c);
            let b = terrain.bounds();
            if x < b[0] + 0.4 || x > b[2] - 0.4 || y < b[1] + 0.4 || y > b[3] - 0.4 {
                return Err(ConfigError(format!(
                    "--square {}: the corner ({x:.2}, {y:.2}) is off the terrain {} or closer than 0.4 m to its edge (x {:.2}..{:.2}, y {:.2}..{:.2}); choose a smaller square or another --start",
                    self.square, terrain.name, b[0], b[2], b[1], b[3]
                )));
            }
        }
        let controllers = match self.controller {
            TrackingKind::Pd => vec![Controller::Pd],
            TrackingKind::Adrc => vec![Controller::Adrc],
            TrackingKind::Both => vec![Controller::Pd, Controller::Adrc],
        };
        Ok(EvalTrackingConfig {
            terrain: Arc::new(terrain),
            robot: Arc::new(robot),
            start,
            controllers,
            params: TrackingParams {
                side_m: self.square,
                ekf: load_ekf(self.ekf_config.as_deref())?,
                ..TrackingParams::default()
            },
            trials: self.trials,
            plot: self.plot.clone(),
        })
    }
}

/// A checked `plan` or `drive` request: the planner, ready, and where to go.
pub struct PlanConfig {
    pub planner: crate::plan::Planner,
    pub terrain: Arc<Terrain>,
    pub robot: Arc<RobotDescription>,
    pub start: PlanarPose,
    pub goal: [f64; 2],
}

fn planner_config(
    terrain_spec: &str,
    robot_spec: &str,
    start: PlanarPose,
    goal: PlanarPose,
    params: crate::plan::PlanParams,
    explore: Option<f64>,
) -> Result<PlanConfig, ConfigError> {
    let terrain = load_terrain(terrain_spec)?;
    let robot = Arc::new(load_robot(robot_spec)?);
    for (flag, p) in [("--start", start), ("--goal", goal)] {
        if !terrain.contains(p.x, p.y) {
            let b = terrain.bounds();
            return Err(ConfigError(format!(
                "{flag} {},{}: off the terrain {} (x {:.2}..{:.2}, y {:.2}..{:.2})",
                p.x, p.y, terrain.name, b[0], b[2], b[1], b[3]
            )));
        }
    }
    let planner = match explore {
        Some(_) => crate::plan::Planner::unexplored(
            &terrain,
            terrain.height_at(start.x, start.y),
            robot.clone(),
            params,
        ),
        None => crate::plan::Planner::new(terrain.clone(), robot.clone(), params),
    }
    .map_err(|e| ConfigError(format!("--resolution {}: {e}", params.resolution_m)))?;
    Ok(PlanConfig {
        planner,
        terrain: Arc::new(terrain),
        robot,
        start,
        goal: [goal.x, goal.y],
    })
}

impl PlanArgs {
    pub fn check(&self) -> Result<PlanConfig, ConfigError> {
        let params = crate::plan::PlanParams {
            resolution_m: self.resolution,
            physics: !self.kinematic,
            cost: self.cost.0,
            ..Default::default()
        };
        planner_config(
            &self.terrain,
            &self.robot,
            self.start,
            self.goal,
            params,
            None,
        )
    }
}

impl DriveArgs {
    /// The checked drive: planner, tunables, sensor seed, and the network of
    /// `--traversability nn`.
    #[allow(clippy::type_complexity)]
    pub fn check(
        &self,
    ) -> Result<
        (
            PlanConfig,
            crate::lab::drive::DriveParams,
            u64,
            Option<Arc<crate::traverse::Model>>,
        ),
        ConfigError,
    > {
        if !(self.timeout.is_finite() && self.timeout > 0.0 && self.timeout <= 3600.0) {
            return Err(ConfigError(format!(
                "--timeout {}: expected seconds, more than 0 and at most 3600",
                self.timeout
            )));
        }
        if let Some(r) = self.explore {
            if !(r.is_finite() && r >= 0.5) {
                return Err(ConfigError(format!(
                    "--explore {r}: expected a sensing radius of at least 0.5 m"
                )));
            }
        }
        let params = crate::plan::PlanParams {
            resolution_m: self.resolution,
            physics: self.planner == PlannerKind::Physics,
            cost: self.cost.0,
            ..Default::default()
        };
        if self.explore.is_some() && self.map.is_live() {
            return Err(ConfigError(
                "--explore and --map live: choose one way for the robot to learn the ground".into(),
            ));
        }
        if self.map == crate::mapping::MapMode::PriorLive {
            return Err(ConfigError(
                "drive --map prior+live: drive takes prior (the terrain file) or live".into(),
            ));
        }
        let config = planner_config(
            &self.terrain,
            &self.robot,
            self.start,
            self.goal,
            params,
            // Blind either way: explore reveals a radius, the live map what the camera sees.
            self.explore.or(self.map.is_live().then_some(0.0)),
        )?;
        let drive = crate::lab::drive::DriveParams {
            timeout_s: self.timeout,
            explore_radius_m: self.explore,
            adrc: self.controller == ControllerKind::Adrc,
            ekf: load_ekf(self.ekf_config.as_deref())?,
            live_map: self.map.is_live(),
            ..Default::default()
        };
        let network = match self.traversability {
            TraversabilityKind::Physics => None,
            TraversabilityKind::Nn => Some(
                load_traversability_model(
                    "--traversability-model",
                    self.traversability_model.as_deref(),
                )?
                .ok_or_else(|| {
                    ConfigError(
                        "--traversability nn --traversability-model off: the network is needed"
                            .into(),
                    )
                })?,
            ),
        };
        Ok((config, drive, self.seed, network))
    }
}

/// A checked `predict` request.
pub struct PredictConfig {
    pub predictor: crate::predict::Predictor,
    pub start: PlanarPose,
    pub cmd: crate::geom::Twist,
}

impl PredictArgs {
    pub fn check(&self) -> Result<PredictConfig, ConfigError> {
        let terrain = load_terrain(&self.terrain)?;
        let robot = load_robot(&self.robot)?;
        if !(self.horizon.is_finite() && self.horizon > 0.0 && self.horizon <= 30.0) {
            return Err(ConfigError(format!(
                "--horizon {}: expected seconds, more than 0 and at most 30",
                self.horizon
            )));
        }
        if !terrain.contains(self.pose.x, self.pose.y) {
            let b = terrain.bounds();
            return Err(ConfigError(format!(
                "--pose {},{}: off the terrain {} (x {:.2}..{:.2}, y {:.2}..{:.2})",
                self.pose.x, self.pose.y, terrain.name, b[0], b[2], b[1], b[3]
            )));
        }
        let params = crate::predict::PredictParams {
            horizon_s: self.horizon,
            // The command line has time: no budget to speak of.
            budget: Duration::from_secs(60),
            ..crate::predict::PredictParams::default()
        };
        let predictor = crate::predict::Predictor::new(Arc::new(terrain), Arc::new(robot), params)
            .map_err(|e| {
                ConfigError(format!(
                    "--terrain {}: no free spot for the robot: {e}",
                    self.terrain
                ))
            })?;
        Ok(PredictConfig {
            predictor,
            start: self.pose,
            cmd: self.cmd.0,
        })
    }
}

impl BridgeChoice {
    fn parse(a: &ServeArgs) -> Result<BridgeChoice, ConfigError> {
        match a.bridge.as_str() {
            "sim" => Ok(BridgeChoice::Sim),
            "robot-ws" => Ok(BridgeChoice::RobotWs),
            s if s.starts_with("rosbridge://") => {
                let mut p = crate::bridge::rosbridge::RosParams::parse(s)
                    .map_err(|e| ConfigError(format!("--bridge {e}")))?;
                let topics = [
                    ("--ros-cmd-topic", Some(&a.ros_cmd_topic)),
                    ("--ros-odom-topic", Some(&a.ros_odom_topic)),
                    ("--ros-camera-topic", a.ros_camera_topic.as_ref()),
                    ("--ros-imu-topic", a.ros_imu_topic.as_ref()),
                    ("--ros-points-topic", a.ros_points_topic.as_ref()),
                    ("--ros-grid-map-topic", a.ros_grid_map_topic.as_ref()),
                    ("--ros-pose-topic", a.ros_pose_topic.as_ref()),
                    ("--ros-estop-topic", a.ros_estop_topic.as_ref()),
                    ("--ros-robot-estop-topic", a.ros_robot_estop_topic.as_ref()),
                    (
                        "--ros-publish-prediction",
                        a.ros_publish_prediction.as_ref(),
                    ),
                    ("--ros-publish-alerts", a.ros_publish_alerts.as_ref()),
                ];
                for (flag, topic) in topics.iter().filter_map(|(f, t)| Some((f, (*t)?))) {
                    if !topic.starts_with('/')
                        || topic.len() < 2
                        || topic.contains(char::is_whitespace)
                    {
                        return Err(ConfigError(format!(
                            "{flag} {topic:?}: expected a ROS topic name such as /cmd_vel"
                        )));
                    }
                }
                if !(a.ros_cmd_hz.is_finite() && (1.0..=200.0).contains(&a.ros_cmd_hz)) {
                    return Err(ConfigError(format!(
                        "--ros-cmd-hz {}: expected 1 to 200",
                        a.ros_cmd_hz
                    )));
                }
                p.cmd_topic = a.ros_cmd_topic.clone();
                p.cmd_type = a.ros_cmd_type;
                p.estop_topic = a.ros_estop_topic.clone();
                p.robot_estop_topic = a.ros_robot_estop_topic.clone();
                p.prediction_topic = a.ros_publish_prediction.clone();
                p.alerts_topic = a.ros_publish_alerts.clone();
                p.odom_topic = a.ros_odom_topic.clone();
                p.cmd_hz = a.ros_cmd_hz;
                p.camera_topic = a.ros_camera_topic.clone();
                p.imu_topic = a.ros_imu_topic.clone();
                p.points_topic = a.ros_points_topic.clone();
                p.grid_map_topic = a.ros_grid_map_topic.clone();
                p.cmd_idle = a.ros_cmd_idle;
                let frame = a.ros_base_frame.trim_start_matches('/');
                if frame.is_empty() || frame.contains(char::is_whitespace) {
                    return Err(ConfigError(format!(
                        "--ros-base-frame {:?}: expected a frame name such as base_link",
                        a.ros_base_frame
                    )));
                }
                p.base_frame = frame.to_string();
                p.pose_topic = a.ros_pose_topic.clone();
                Ok(BridgeChoice::Ros(p))
            }
            other => Err(ConfigError(format!(
                "--bridge {other:?}: expected sim, robot-ws or rosbridge://HOST:PORT"
            ))),
        }
    }
}

impl SimRobotArgs {
    /// The simulated robot's configuration, checked as `serve` checks it.
    pub fn check(&self) -> Result<ServeConfig, ConfigError> {
        if !(self.connect.starts_with("ws://") || self.connect.starts_with("wss://")) {
            return Err(ConfigError(format!(
                "--connect {:?}: expected ws://HOST:PORT/robot",
                self.connect
            )));
        }
        ServeArgs {
            terrain: self.terrain.clone(),
            robot: self.robot.clone(),
            start: self.start,
            terrain_model: Some("off".into()),
            traversability_model: Some("off".into()),
            ..ServeArgs::default()
        }
        .check()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn defaults_are_the_embedded_default() {
        let c = ServeArgs::default().check().unwrap();
        assert_eq!(c.bind.to_string(), "127.0.0.1:8080");
        assert_eq!(c.terrain.name, "disaster-site");
        assert_eq!(c.robot.name, "STORM");
        assert_eq!(c.control.deadman, Duration::from_millis(300));
        assert_eq!(c.token.len(), 16);
    }

    #[test]
    fn refuses_unknown_terrains_and_robots_with_a_hint() {
        let a = ServeArgs {
            terrain: Some("atlantis".into()),
            ..ServeArgs::default()
        };
        let e = a.check().unwrap_err().to_string();
        assert!(e.contains("atlantis") && e.contains("disaster-site"), "{e}");
        let a = ServeArgs {
            robot: Some("r2d2".into()),
            ..ServeArgs::default()
        };
        assert!(a.check().unwrap_err().to_string().contains("storm"));
    }

    #[test]
    fn parses_the_serve_flags() {
        let cli = Cli::parse_from([
            "tracksight",
            "serve",
            "--bind",
            "127.0.0.1:0",
            "--terrain",
            "flat",
            "--start",
            "1,2,-0.5",
        ]);
        let Some(Command::Serve(a)) = cli.command else {
            panic!("serve")
        };
        assert_eq!(
            a.start,
            Some(PlanarPose {
                x: 1.0,
                y: 2.0,
                yaw: -0.5
            })
        );
        assert_eq!(a.check().unwrap().terrain.name, "flat");
        assert!(Cli::try_parse_from(["tracksight", "serve", "--start", "1"]).is_err());
    }

    /// `--record-ros2` adds the ROS 2 channels, `--record-ros2-only` has them alone (not
    /// both); `/cmd_vel` is recorded as the robot is sent it.
    #[test]
    fn the_ros2_recording_flags() {
        use crate::record::ros2::Ros2Record;
        let record = |args: &[&str]| {
            let cli = Cli::try_parse_from([&["tracksight", "serve"], args].concat())?;
            let Some(Command::Serve(a)) = cli.command else {
                panic!("serve")
            };
            Ok::<_, clap::Error>(a.check().unwrap().record)
        };
        let r = record(&[]).unwrap();
        assert_eq!((r.ros2, r.cmd_stamped), (Ros2Record::Off, false));
        assert_eq!(record(&["--record-ros2"]).unwrap().ros2, Ros2Record::Also);
        let r = record(&["--record-ros2-only", "--ros-cmd-type", "twist-stamped"]).unwrap();
        assert_eq!((r.ros2, r.cmd_stamped), (Ros2Record::Only, true));
        assert!(r.imu, "the embedded robot sends its attitude");
        let ros = ["--bridge", "rosbridge://127.0.0.1:9090", "--record-ros2"];
        assert!(
            !record(&ros).unwrap().imu,
            "no --ros-imu-topic: no attitude"
        );
        let with_imu = record(&[&ros[..], &["--ros-imu-topic", "/imu"]].concat()).unwrap();
        assert!(with_imu.imu);
        let both = record(&["--record-ros2", "--record-ros2-only"]).unwrap_err();
        assert!(both.to_string().contains("cannot be used with"), "{both}");
    }

    /// The world a link gets: a real link with no terrain file the live map alone; a ROS
    /// robot that sends depth, with one, the file as a prior its depth overwrites; the
    /// embedded robot, and a real link without depth, the file as it is.
    #[test]
    fn a_real_link_gets_the_world_it_can_know() {
        use crate::mapping::MapMode;
        let ros = |terrain: Option<&str>, points: bool| {
            ServeArgs {
                bridge: "rosbridge://127.0.0.1:9090".into(),
                terrain: terrain.map(str::to_string),
                ros_points_topic: points.then(|| "/points".into()),
                ..ServeArgs::default()
            }
            .check()
            .unwrap()
        };
        let c = ros(None, true);
        assert_eq!((c.world, c.map), (World::LiveOnly, MapMode::Live));
        let c = ros(Some("flat"), true);
        assert_eq!((c.world, c.map), (World::Terrain, MapMode::PriorLive));
        assert!(c.world.describe(&c.terrain, c.map).contains("as a prior"));
        let c = ros(Some("flat"), false);
        assert_eq!((c.world, c.map), (World::Terrain, MapMode::Prior));
        let c = ServeArgs::default().check().unwrap();
        assert_eq!((c.world, c.map), (World::Terrain, MapMode::Prior));
    }

    /// The file loader says which file it could not read, the terrain's or a heightmap it
    /// names, and reads a heightmap from beside the terrain file.
    #[test]
    fn terrain_files_are_read_with_the_files_beside_them() {
        use std::path::Path;
        let e = load_terrain_file(Path::new("/nonexistent/x.terrain.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/x.terrain.json"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let png =
            crate::terrain::heightmap_png(2, 2, &[0.0, 0.1, 0.2, 0.3], [0.0, 0.3], true).unwrap();
        std::fs::write(dir.path().join("h.png"), png).unwrap();
        let terrain = |map: &str| {
            serde_json::json!({"name": "t", "resolution": 0.5, "origin": [0.0, 0.0],
                "heightmap": map, "height_range": [0.0, 0.3], "friction": 0.8})
            .to_string()
        };
        let path = dir.path().join("t.terrain.json");
        std::fs::write(&path, terrain("h.png")).unwrap();
        let t = load_terrain_file(&path).unwrap();
        assert_eq!((t.nx, t.ny), (2, 2));
        assert!((t.height_range().1 - 0.3).abs() < 1e-3);
        std::fs::write(&path, terrain("missing.png")).unwrap();
        let e = load_terrain_file(&path).unwrap_err().to_string();
        assert!(
            e.contains("missing.png") && e.contains("cannot open"),
            "{e}"
        );
        assert!(load_robot_file(Path::new("/nonexistent/robot.json")).is_err());
    }
}
