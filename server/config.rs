//! The command line (clap) and the checked configuration it becomes. Two layers: flags as
//! the user typed them, then [`ServeConfig`] holding loaded engines' inputs. Every refusal
//! says what is wrong and how to fix it.

use crate::geom::PlanarPose;
use crate::robot::RobotDescription;
use crate::runtime::ControlParams;
use crate::sim::SimParams;
use crate::terrain::{Terrain, DEFAULT_TERRAIN};
use clap::{Args, Parser, Subcommand};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(name = "tracksight", version, about = "Teleoperation assist for tracked robots on rough terrain", long_about = None)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Without a subcommand, `serve`'s flags: `tracksight --terrain ridge` serves.
    #[command(flatten)]
    pub serve: ServeArgs,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Serve the dashboard and drive the robot (the default: the embedded simulated robot on
    /// the default terrain at http://127.0.0.1:8080).
    Serve(Box<ServeArgs>),
    /// Predict in physics what holding a command does from a pose; prints one JSON document
    /// {"verdict", "failure", "trajectory", "compute_ms"}.
    Predict(PredictArgs),
    /// Plan a path with D* Lite, every edge checked in physics (or not, with --kinematic);
    /// prints {"found", "waypoints", "length", "edges_simulated", "compute_ms"}.
    Plan(PlanArgs),
    /// Plan and drive the simulated robot to the goal closed loop, replanning at every
    /// waypoint; prints {"reached", "time", "failure", "path"}.
    Drive(DriveArgs),
    /// The seed's slip experiment: drive a square with PD or ADRC and score it; prints
    /// {"completed", "mcte", "energy", "time"} (means over trials).
    EvalTracking(EvalTrackingArgs),
    /// Run the simulated robot in this process and link it to a server started with
    /// `serve --bridge robot-ws` (the reference robot agent).
    SimRobot(SimRobotArgs),
    /// Serve the dashboard from an MCAP recording (`serve --record`), with play, pause, seek
    /// and speed; nothing is sent to any robot.
    Replay(ReplayArgs),
    /// Terrain classification from the robot's motion (seed chapter 6).
    Terrain {
        #[command(subcommand)]
        command: TerrainCommand,
    },
}

#[derive(Debug, Subcommand)]
pub enum TerrainCommand {
    /// Drive the simulated robot over each material pad like an operator would and write
    /// labelled CSVs (t,x,y,theta,v,omega,label) to a folder; prints {"files", "samples"}.
    Collect(CollectArgs),
    /// The feature study (seed 6.3.1): least squares of the next pose over the Eq. 6.3
    /// library per terrain; prints {"terrains": [{label, samples, r2, weights}]}, a table
    /// on stderr, and draws Fig. 6.1 with --plot.
    Features(FeaturesArgs),
    /// Train a terrain model (window weights -> PCA -> RBF SVM) from labelled CSVs; prints
    /// {"classes", "train_accuracy", "test_accuracy"}.
    Train(TrainArgs),
    /// Classify a drive with a terrain model; prints {"predictions": [{"t", "label"}]},
    /// and the accuracy and confusion matrix if the CSV is labelled.
    Classify(ClassifyArgs),
    /// Score a terrain model on labelled drives it never saw; prints {"accuracy",
    /// "confusion", "files": [{"file", "accuracy", "crossings": [{"t", "label",
    /// "delay_s"}]}]}.
    Evaluate(EvaluateArgs),
}

#[derive(Debug, Clone, Args)]
pub struct EvaluateArgs {
    /// A model from `terrain train`; default the built-in model for the default robot.
    #[arg(long, value_name = "MODEL")]
    pub model: Option<std::path::PathBuf>,
    /// Labelled terrain CSVs (t,x,y,theta,v,omega,label) or MCAP recordings.
    #[arg(long, value_name = "CSV|MCAP", num_args = 1.., required = true)]
    pub data: Vec<std::path::PathBuf>,
    /// Label every sample NAME (for a drive on one known ground); without it, an MCAP
    /// recording is labelled by its terrain's material under the robot and a CSV by its
    /// `label` column.
    #[arg(long, value_name = "NAME")]
    pub label: Option<String>,
    /// Choose only between these terrains (comma-separated).
    #[arg(long, value_name = "A,B", value_delimiter = ',')]
    pub only: Vec<String>,
}

/// Which regression the window estimator fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RegressionKind {
    /// Body-frame increments over a lag (robust; the default).
    Body,
    /// The seed's Eq. 6.4 on absolute pose (the baseline).
    Eq64,
}

#[derive(Debug, Clone, Args)]
pub struct FeaturesArgs {
    /// Labelled terrain CSVs (t,x,y,theta,v,omega,label) or MCAP recordings.
    #[arg(long, value_name = "CSV|MCAP", num_args = 1.., required = true)]
    pub data: Vec<std::path::PathBuf>,
    /// Label every sample NAME (for a drive on one known ground); without it, an MCAP
    /// recording is labelled by its terrain's material under the robot and a CSV by its
    /// `label` column.
    #[arg(long, value_name = "NAME")]
    pub label: Option<String>,
    /// Draw the weights (seed Fig. 6.1) to this SVG file.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<std::path::PathBuf>,
}

#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    /// Labelled terrain CSVs (t,x,y,theta,v,omega,label), e.g. from `terrain collect`, or
    /// MCAP recordings (`serve --record`).
    #[arg(long, value_name = "CSV|MCAP", num_args = 1.., required = true)]
    pub data: Vec<std::path::PathBuf>,
    /// Label every sample NAME (for a drive on one known ground); without it, an MCAP
    /// recording is labelled by its terrain's material under the robot and a CSV by its
    /// `label` column.
    #[arg(long, value_name = "NAME")]
    pub label: Option<String>,
    /// Where to write the model (JSON).
    #[arg(long, value_name = "MODEL")]
    pub out: std::path::PathBuf,
    /// The window's regression.
    #[arg(long, value_enum, default_value_t = RegressionKind::Body)]
    pub regression: RegressionKind,
    /// Samples in the moving window (default 250 for body, 400 for eq64, the seed's).
    #[arg(long, value_name = "N")]
    pub window: Option<usize>,
    /// Lag of the body regression (s).
    #[arg(long, default_value_t = 1.5, value_name = "S")]
    pub lag: f64,
    /// Principal components kept (at most the number of weights).
    #[arg(long, default_value_t = 10, value_name = "K")]
    pub components: usize,
    /// SVM box constraint.
    #[arg(long, default_value_t = 10.0, value_name = "C")]
    pub c: f64,
    /// RBF width; default 1 / (components x variance).
    #[arg(long, value_name = "G")]
    pub gamma: Option<f64>,
    /// Train on every N-th window.
    #[arg(long, default_value_t = 10, value_name = "N")]
    pub stride: usize,
}

#[derive(Debug, Clone, Args)]
pub struct ClassifyArgs {
    /// A model from `terrain train`; default the built-in model for the default robot.
    #[arg(long, value_name = "MODEL")]
    pub model: Option<std::path::PathBuf>,
    /// A terrain CSV (t,x,y,theta,v,omega[,label]) or an MCAP recording.
    #[arg(long, value_name = "CSV|MCAP")]
    pub data: std::path::PathBuf,
    /// Label every sample NAME (for a drive on one known ground); without it, an MCAP
    /// recording is labelled by its terrain's material under the robot and a CSV by its
    /// `label` column.
    #[arg(long, value_name = "NAME")]
    pub label: Option<String>,
    /// Choose only between these terrains (comma-separated), as the seed did where it
    /// knew which two grounds meet.
    #[arg(long, value_name = "A,B", value_delimiter = ',')]
    pub only: Vec<String>,
}

#[derive(Debug, Clone, Args)]
pub struct CollectArgs {
    /// Folder to write `<material>-<seed>.csv` into (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: std::path::PathBuf,
    /// Length of each drive (s).
    #[arg(long, default_value_t = 120.0, value_name = "S")]
    pub seconds: f64,
    /// Drives per material, seeds `first-seed` onwards.
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub seeds: u64,
    #[arg(long, default_value_t = 1, value_name = "SEED")]
    pub first_seed: u64,
    /// Robot: a built-in name (storm) or a robot description JSON file.
    #[arg(long, default_value = "storm", value_name = "R")]
    pub robot: String,
    /// Drive across the two-material terrains (cross-asphalt-vinyl,
    /// cross-vinyl-grass-gravel) instead of the pads, changing sides every 60 s.
    #[arg(long)]
    pub crossing: bool,
}

/// Which controller `eval-tracking` scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TrackingKind {
    Pd,
    Adrc,
    /// Both, side by side (prints {"pd": ..., "adrc": ...}).
    Both,
}

#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// A recording from `serve --record` or the dashboard's record button.
    #[arg(value_name = "FILE.mcap")]
    pub file: std::path::PathBuf,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8080", value_name = "ADDR:PORT")]
    pub bind: SocketAddr,
    /// Playback speed (0.05 to 64; 1 = as recorded).
    #[arg(long, default_value_t = 1.0, value_name = "X")]
    pub speed: f64,
    /// Open paused at the start.
    #[arg(long)]
    pub paused: bool,
}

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

#[derive(Debug, Clone, Args)]
pub struct EvalTrackingArgs {
    /// Terrain: a built-in name (pad-asphalt, pad-vinyl, pad-turf, pad-grass-gravel, ...)
    /// or a *.terrain.json file.
    #[arg(long, value_name = "F")]
    pub terrain: String,
    #[arg(long, value_enum)]
    pub controller: TrackingKind,
    /// Side of the square (m).
    #[arg(long, value_name = "SIDE")]
    pub square: f64,
    /// Repeat with different sensor-noise seeds; print means and standard deviations.
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub trials: usize,
    /// First corner and heading X,Y,YAW (default: the terrain's start).
    #[arg(long, value_name = "X,Y,YAW", allow_hyphen_values = true)]
    pub start: Option<PlanarPose>,
    /// Draw the paths and the bars of the seed's Fig. 5.8 to this SVG file.
    #[arg(long, value_name = "FILE")]
    pub plot: Option<std::path::PathBuf>,
    /// Robot: a built-in name (storm) or a robot description JSON file.
    #[arg(long, default_value = "storm", value_name = "R")]
    pub robot: String,
    /// The slip EKF's tunables (see `serve --help`).
    #[arg(long, value_name = "F")]
    pub ekf_config: Option<std::path::PathBuf>,
}

/// A checked `eval-tracking` request.
pub struct EvalTrackingConfig {
    pub terrain: Arc<Terrain>,
    pub robot: Arc<RobotDescription>,
    pub start: PlanarPose,
    pub controllers: Vec<crate::estimate::tracking::Controller>,
    pub params: crate::estimate::tracking::TrackingParams,
    pub trials: usize,
    pub plot: Option<std::path::PathBuf>,
}

impl EvalTrackingArgs {
    pub fn check(&self) -> Result<EvalTrackingConfig, ConfigError> {
        use crate::estimate::tracking::{Controller, TrackingParams};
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

/// Which planner `drive` uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PlannerKind {
    /// D* Lite with every edge checked in physics.
    Physics,
    /// The same D* Lite without the physics check (the seed's baseline).
    Kinematic,
}

/// The low-level controller `drive` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ControllerKind {
    /// Go-to-goal PD with Eq. 4.2 velocity scaling.
    Pd,
    /// The same, its commands corrected for the slip the EKF estimates (seed 5.3).
    Adrc,
}

#[derive(Debug, Clone, Args)]
pub struct PlanArgs {
    /// Terrain: a built-in name or a *.terrain.json file.
    #[arg(long, value_name = "F")]
    pub terrain: String,
    /// Start X,Y (m).
    #[arg(long, value_name = "X,Y", allow_hyphen_values = true)]
    pub start: PlanarPose,
    /// Goal X,Y (m).
    #[arg(long, value_name = "X,Y", allow_hyphen_values = true)]
    pub goal: PlanarPose,
    /// Grid cell size (m).
    #[arg(long, default_value_t = 0.5, value_name = "M")]
    pub resolution: f64,
    /// Do not check edges in physics (the kinematic baseline).
    #[arg(long)]
    pub kinematic: bool,
    /// Edge cost weights LENGTH,TIME,EFFORT: metres of path, seconds of driving (times
    /// 0.4 m/s), metres of commanded track travel.
    #[arg(long, default_value = "1,0,0", value_name = "L,T,E")]
    pub cost: CostArg,
    /// Robot: a built-in name (storm) or a robot description JSON file.
    #[arg(long, default_value = "storm", value_name = "R")]
    pub robot: String,
}

#[derive(Debug, Clone, Args)]
pub struct DriveArgs {
    /// Terrain: a built-in name or a *.terrain.json file.
    #[arg(long, value_name = "F")]
    pub terrain: String,
    /// Start pose X,Y,YAW (m, m, rad), at rest on the ground.
    #[arg(long, value_name = "X,Y,YAW", allow_hyphen_values = true)]
    pub start: PlanarPose,
    /// Goal X,Y (m).
    #[arg(long, value_name = "X,Y", allow_hyphen_values = true)]
    pub goal: PlanarPose,
    #[arg(long, value_enum, default_value_t = PlannerKind::Physics)]
    pub planner: PlannerKind,
    #[arg(long, value_enum, default_value_t = ControllerKind::Pd)]
    pub controller: ControllerKind,
    /// Edge cost weights LENGTH,TIME,EFFORT (see `plan --help`).
    #[arg(long, default_value = "1,0,0", value_name = "L,T,E")]
    pub cost: CostArg,
    /// Give up after this many simulated seconds.
    #[arg(long, default_value_t = 120.0, value_name = "S")]
    pub timeout: f64,
    /// Grid cell size (m).
    #[arg(long, default_value_t = 0.5, value_name = "M")]
    pub resolution: f64,
    /// Explore: the planner starts knowing nothing; the robot senses the ground within this
    /// radius (m) at every waypoint.
    #[arg(long, value_name = "RADIUS")]
    pub explore: Option<f64>,
    /// Robot: a built-in name (storm) or a robot description JSON file.
    #[arg(long, default_value = "storm", value_name = "R")]
    pub robot: String,
    /// Seed of the simulated robot's sensor noise.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// The slip EKF's tunables for `--controller adrc` (see `serve --help`).
    #[arg(long, value_name = "F")]
    pub ekf_config: Option<std::path::PathBuf>,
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
    pub fn check(&self) -> Result<(PlanConfig, crate::plan::drive::DriveParams, u64), ConfigError> {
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
        let config = planner_config(
            &self.terrain,
            &self.robot,
            self.start,
            self.goal,
            params,
            self.explore,
        )?;
        let drive = crate::plan::drive::DriveParams {
            timeout_s: self.timeout,
            explore_radius_m: self.explore,
            adrc: self.controller == ControllerKind::Adrc,
            ekf: load_ekf(self.ekf_config.as_deref())?,
            ..Default::default()
        };
        Ok((config, drive, self.seed))
    }
}

#[derive(Debug, Clone, Args)]
pub struct PredictArgs {
    /// Terrain: a built-in name or a *.terrain.json file.
    #[arg(long, value_name = "F")]
    pub terrain: String,
    /// Start pose X,Y,YAW (m, m, rad), at rest on the ground.
    #[arg(long, value_name = "X,Y,YAW", allow_hyphen_values = true)]
    pub pose: PlanarPose,
    /// Held command V,W (m/s, rad/s), clamped to the robot's limits.
    #[arg(long, value_name = "V,W", allow_hyphen_values = true)]
    pub cmd: CmdArg,
    /// How far ahead (s).
    #[arg(long, default_value_t = 3.0, value_name = "S")]
    pub horizon: f64,
    /// Robot: a built-in name (storm) or a robot description JSON file.
    #[arg(long, default_value = "storm", value_name = "R")]
    pub robot: String,
}

/// A command `V,W` on the command line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CmdArg(pub crate::geom::Twist);

impl std::str::FromStr for CmdArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        let bad = || format!("expected V,W (m/s, rad/s), got {s:?}");
        if parts.len() != 2 {
            return Err(bad());
        }
        let num = |p: &str| {
            p.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(bad)
        };
        Ok(CmdArg(crate::geom::Twist::new(
            num(parts[0])?,
            num(parts[1])?,
        )))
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

#[derive(Debug, Clone, Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8080", value_name = "ADDR:PORT")]
    pub bind: SocketAddr,
    /// Terrain: a built-in name (flat, moderate, rough, ridge, disaster-site, pad-asphalt, pad-vinyl, pad-turf, pad-grass-gravel) or a
    /// *.terrain.json file.
    #[arg(long, value_name = "F")]
    pub terrain: Option<String>,
    /// Robot: a built-in name (storm) or a robot description JSON file.
    #[arg(long, value_name = "R")]
    pub robot: Option<String>,
    /// Where the simulated robot starts, resting on the ground: X,Y,YAW (m, m, rad).
    /// Default: the terrain's own start, else its centre.
    #[arg(long, value_name = "X,Y,YAW", allow_hyphen_values = true)]
    pub start: Option<PlanarPose>,
    /// Stop the robot when the controller sends nothing for this long (ms).
    #[arg(long, default_value_t = 300, value_name = "MS")]
    pub deadman_ms: u64,
    /// Token that non-loopback clients need to take control (default: random, printed).
    #[arg(long, value_name = "TOKEN")]
    pub token: Option<String>,
    /// Seed of the simulated robot's sensor noise.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Gamepad mapping: a JSON file of `PadConfig` fields (deadman, axes, deadzone, expo,
    /// scales, buttons); unset fields keep their defaults.
    #[arg(long, value_name = "F")]
    pub gamepad_config: Option<std::path::PathBuf>,
    /// Do not look for a gamepad on this machine.
    #[arg(long)]
    pub no_gamepad: bool,
    /// Require the token from loopback clients too (a shared machine).
    #[arg(long)]
    pub token_on_loopback: bool,
    /// Let browsers on other machines watch without the token (control still needs it).
    #[arg(long)]
    pub viewers_without_token: bool,
    /// Plan without the physics check (the kinematic baseline).
    #[arg(long)]
    pub kinematic: bool,
    /// Planning grid cell size (m).
    #[arg(long, default_value_t = 0.5, value_name = "M")]
    pub resolution: f64,
    /// Explore: the planner starts knowing nothing of the terrain and the simulated robot
    /// senses the ground within RADIUS m wherever a plan starts (every waypoint).
    #[arg(long, value_name = "RADIUS")]
    pub explore: Option<f64>,
    /// The slip EKF's tunables (ADRC): a JSON file of `SlipEkfParams` fields (q_input, r,
    /// s0_pose, s0_aug, q_aug, ...); unset fields keep the seed's values.
    #[arg(long, value_name = "F")]
    pub ekf_config: Option<std::path::PathBuf>,
    /// Terrain model naming the ground from the robot's motion (`terrain train`); default
    /// the built-in model for the default robot; `off` classifies nothing.
    #[arg(long, value_name = "MODEL")]
    pub terrain_model: Option<String>,
    /// How to reach the robot: `sim` (the embedded simulated robot), `robot-ws` (the robot's
    /// agent connects to /robot with the token; try `tracksight sim-robot`) or
    /// `rosbridge://HOST:PORT` (a ROS robot through rosbridge).
    #[arg(
        long,
        default_value = "sim",
        value_name = "sim|robot-ws|rosbridge://HOST:PORT"
    )]
    pub bridge: String,
    /// rosbridge: the geometry_msgs/Twist topic commands are published on.
    #[arg(long, default_value = "/cmd_vel", value_name = "TOPIC")]
    pub ros_cmd_topic: String,
    /// rosbridge: the nav_msgs/Odometry topic the pose and motion come from.
    #[arg(long, default_value = "/odom", value_name = "TOPIC")]
    pub ros_odom_topic: String,
    /// rosbridge: commands published per second.
    #[arg(long, default_value_t = 20.0, value_name = "HZ")]
    pub ros_cmd_hz: f64,
    /// rosbridge: a sensor_msgs/CompressedImage topic (JPEG) for the Camera card.
    #[arg(long, value_name = "TOPIC")]
    pub ros_camera_topic: Option<String>,
    /// rosbridge: a sensor_msgs/Imu topic whose orientation gives roll and pitch.
    #[arg(long, value_name = "TOPIC")]
    pub ros_imu_topic: Option<String>,
    /// rosbridge: what goes on the command topic while nobody drives: `silent` (a second of
    /// stops after control ends, then nothing, so navigation or a joystick on the robot are
    /// not overridden) or `stop` (stops at the command rate, always).
    #[arg(long, default_value = "silent", value_name = "stop|silent")]
    pub ros_cmd_idle: crate::bridge::CmdIdle,
    /// Record every topic to MCAP files in this folder from the start (rotated every 256 MiB
    /// or 30 min; open them in Foxglove or with `tracksight replay`). The dashboard's record
    /// button records here too, or into ./recordings without this flag.
    #[arg(long, value_name = "DIR")]
    pub record: Option<std::path::PathBuf>,
}

/// Edge cost weights `LENGTH,TIME,EFFORT` on the command line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostArg(pub crate::plan::CostWeights);

impl std::str::FromStr for CostArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let v: Vec<f64> = s
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("expected LENGTH,TIME,EFFORT weights, got {s:?}"))?;
        match v[..] {
            [length, time, effort]
                if v.iter().all(|w| w.is_finite() && *w >= 0.0) && length > 0.0 =>
            {
                Ok(CostArg(crate::plan::CostWeights {
                    length,
                    time,
                    effort,
                }))
            }
            _ => Err(format!(
                "expected three weights LENGTH,TIME,EFFORT, not negative, LENGTH above 0 (e.g. 1,0,0 for the shortest path), got {s:?}"
            )),
        }
    }
}

impl Default for ServeArgs {
    /// The flags' defaults, as if `tracksight serve` was typed alone.
    fn default() -> Self {
        #[derive(Parser)]
        struct Defaults {
            #[command(flatten)]
            args: ServeArgs,
        }
        Defaults::parse_from(["serve"]).args
    }
}

/// Which robot link `serve` uses.
#[derive(Debug, Clone, PartialEq)]
pub enum BridgeChoice {
    Sim,
    RobotWs,
    Ros(crate::bridge::rosbridge::RosParams),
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
                p.odom_topic = a.ros_odom_topic.clone();
                p.cmd_hz = a.ros_cmd_hz;
                p.camera_topic = a.ros_camera_topic.clone();
                p.imu_topic = a.ros_imu_topic.clone();
                p.cmd_idle = a.ros_cmd_idle;
                Ok(BridgeChoice::Ros(p))
            }
            other => Err(ConfigError(format!(
                "--bridge {other:?}: expected sim, robot-ws or rosbridge://HOST:PORT"
            ))),
        }
    }
}

/// `tracksight sim-robot`: the simulated robot in its own process, linked over robot-ws.
#[derive(Debug, Clone, Args)]
pub struct SimRobotArgs {
    /// The server's robot endpoint, e.g. ws://127.0.0.1:8080/robot.
    #[arg(long, value_name = "ws://HOST:PORT/robot")]
    pub connect: String,
    /// The server's control token (it prints it at start-up; `serve --token` sets it).
    #[arg(long, value_name = "TOKEN")]
    pub token: String,
    /// The terrain the simulated robot drives on (as `serve --terrain`).
    #[arg(long, value_name = "F")]
    pub terrain: Option<String>,
    /// The robot (as `serve --robot`).
    #[arg(long, value_name = "R")]
    pub robot: Option<String>,
    /// Where it starts (as `serve --start`).
    #[arg(long, value_name = "X,Y,YAW", allow_hyphen_values = true)]
    pub start: Option<PlanarPose>,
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
            ..ServeArgs::default()
        }
        .check()
    }
}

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
    pub terrain: Arc<Terrain>,
    pub robot: Arc<RobotDescription>,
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
}

/// A configuration the user must fix; the message says how.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

/// Loads a terrain by built-in name or path.
pub fn load_terrain(spec: &str) -> Result<Terrain, ConfigError> {
    let path = Path::new(spec);
    if path.exists() {
        return Terrain::load(path).map_err(|e| ConfigError(e.to_string()));
    }
    match Terrain::builtin(spec) {
        Some(t) => t.map_err(|e| ConfigError(e.to_string())),
        None => Err(ConfigError(format!(
            "--terrain {spec}: no such file, and not a built-in terrain (built in: {})",
            Terrain::builtin_names().join(", ")
        ))),
    }
}

/// Reads an EKF tunables file (`--ekf-config`): JSON with any of `SlipEkfParams`' fields.
/// The terrain model of `--terrain-model`: a file, `off`, or (unset) the built-in one.
/// `flag` names the option in messages.
pub fn load_terrain_model(
    flag: &str,
    arg: Option<&str>,
) -> Result<Option<Arc<crate::classify::TerrainModel>>, ConfigError> {
    use crate::classify::TerrainModel;
    let model = match arg {
        Some("off") => return Ok(None),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| ConfigError(format!("{flag} {path}: {e}")))?;
            TerrainModel::from_json(&text)
                .map_err(|e| ConfigError(format!("{flag} {path}: {e}")))?
        }
        None => TerrainModel::builtin()
            .map_err(|e| ConfigError(format!("the built-in terrain model: {e}")))?,
    };
    Ok(Some(Arc::new(model)))
}

pub fn load_ekf(path: Option<&Path>) -> Result<crate::estimate::SlipEkfParams, ConfigError> {
    let Some(path) = path else {
        return Ok(Default::default());
    };
    let shown = path.display();
    let text = std::fs::read_to_string(path)
        .map_err(|e| ConfigError(format!("--ekf-config {shown}: {e}")))?;
    let p: crate::estimate::SlipEkfParams = serde_json::from_str(&text).map_err(|e| {
        ConfigError(format!(
            "--ekf-config {shown}: {e} (expected JSON with any of q_input, r, s0_pose, s0_aug, s0_aug_rate, q_aug, q_aug_rate, rate_decay_s, jump_m, max_dt_s, alpha_range, beta_max)"
        ))
    })?;
    p.check()
        .map_err(|e| ConfigError(format!("--ekf-config {shown}: {e}")))?;
    Ok(p)
}

/// Loads a robot by built-in name or path.
pub fn load_robot(spec: &str) -> Result<RobotDescription, ConfigError> {
    let path = Path::new(spec);
    if path.exists() {
        return RobotDescription::load(path).map_err(|e| ConfigError(e.to_string()));
    }
    match spec {
        "storm" | "STORM" => Ok(RobotDescription::storm()),
        _ => Err(ConfigError(format!(
            "--robot {spec}: no such file, and not a built-in robot (built in: storm)"
        ))),
    }
}

impl ServeArgs {
    pub fn check(&self) -> Result<ServeConfig, ConfigError> {
        let terrain = load_terrain(self.terrain.as_deref().unwrap_or(DEFAULT_TERRAIN))?;
        let robot = load_robot(self.robot.as_deref().unwrap_or("storm"))?;
        let start = self.start.unwrap_or_else(|| match terrain.start {
            Some([x, y, yaw]) => PlanarPose { x, y, yaw },
            None => {
                let c = terrain.center();
                PlanarPose {
                    x: c[0],
                    y: c[1],
                    yaw: 0.0,
                }
            }
        });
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
        let token = match &self.token {
            Some(t) if t.len() < 8 => {
                return Err(ConfigError("--token: use at least 8 characters".into()))
            }
            Some(t) => t.clone(),
            None => random_token(),
        };
        let gamepad = if self.no_gamepad {
            None
        } else {
            Some(match &self.gamepad_config {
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
            })
        };
        if let Some(r) = self.explore {
            if !(r.is_finite() && r >= 0.5) {
                return Err(ConfigError(format!(
                    "--explore {r}: expected a sensing radius of at least 0.5 m"
                )));
            }
        }
        let plan_params = crate::plan::PlanParams {
            resolution_m: self.resolution,
            physics: !self.kinematic,
            ..Default::default()
        };
        let robot = Arc::new(robot);
        let planner = match self.explore {
            Some(_) => crate::plan::Planner::unexplored(
                &terrain,
                terrain.height_at(start.x, start.y),
                robot.clone(),
                plan_params,
            ),
            None => crate::plan::Planner::new(terrain.clone(), robot.clone(), plan_params),
        }
        .map_err(|e| ConfigError(format!("--resolution {}: {e}", self.resolution)))?;
        Ok(ServeConfig {
            record: crate::record::RecordParams::new(
                self.record
                    .clone()
                    .unwrap_or_else(|| std::path::PathBuf::from("recordings")),
            ),
            record_at_start: self.record.is_some(),
            bridge: BridgeChoice::parse(self)?,
            bind: self.bind,
            terrain: Arc::new(terrain),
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
        })
    }
}

fn random_token() -> String {
    use rand::Rng;
    let mut rng = rand::rng();
    (0..16)
        .map(|_| char::from(b"abcdefghjkmnpqrstuvwxyz23456789"[rng.random_range(0..31)]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
