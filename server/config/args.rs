//! The command line as the user typed it: clap's structs, one per command, and the value
//! parsers of its flags. Checking them into configurations is `config`'s job.

use crate::geom::PlanarPose;
use clap::{Args, Parser, Subcommand};
use std::net::SocketAddr;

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
    /// Write a finished copy (summary, indexes) of a recording a crash cut short; prints
    /// {"file", "messages", "topics", "attachments", "metadata", "was_cut", "stopped"}.
    Recover(RecoverArgs),
    /// Ask a running server whether it is healthy (`GET /api/health`); prints its answer
    /// and exits 0 when healthy, 1 when not or when nothing answers (a container's
    /// HEALTHCHECK).
    Health(HealthArgs),
    /// Terrain classification from the robot's motion (seed chapter 6).
    Terrain {
        #[command(subcommand)]
        command: TerrainCommand,
    },
    /// Fit the robot description to recorded drives (CSV or MCAP) by the predictor's own
    /// errors 1, 2 and 3 s ahead; writes the fitted description and prints {"params",
    /// "held_out": {"before", "after"}, "check", "fit", "coverage_s", "drives",
    /// "evaluations", "compute_s"}.
    Calibrate(super::calibrate::CalibrateArgs),
    /// Drive the simulated robot through a script of [duration_s, v, w] segments, as fast
    /// as possible, and write the terrain CSV with the commands (a drive to calibrate
    /// from); prints {"out", "samples", "duration_s", "final_pose"}.
    Simulate(super::calibrate::SimulateArgs),
    /// Traversability at a glance (seed 4.6): collect physics-labelled samples, train and
    /// score the depth + attitude network.
    Traversability {
        #[command(subcommand)]
        command: super::traversability::TraversabilityCommand,
    },
    /// The operator study (seed 7.4, Table 7.1): run the scripted operator headless, and
    /// report any set of trials.
    Study {
        #[command(subcommand)]
        command: super::study::StudyCommand,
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
    /// What the robot saw: the live map of a recording (`serve --map live --record`) as a
    /// terrain file (unobserved ground level with the nearest observed); prints {"out",
    /// "cells", "seen_cells", "seen_m2"}.
    Seen(SeenArgs),
}

pub use super::lab_args::*;

#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// A recording from `serve --record` or the dashboard's record button.
    #[arg(value_name = "FILE.mcap")]
    pub file: std::path::PathBuf,
    /// Address to listen on (a host name resolves to its first address).
    #[arg(long, default_value = "127.0.0.1:8080", value_name = "HOST:PORT", value_parser = parse_bind)]
    pub bind: SocketAddr,
    /// Playback speed (0.05 to 64; 1 = as recorded).
    #[arg(long, default_value_t = 1.0, value_name = "X")]
    pub speed: f64,
    /// Open paused at the start.
    #[arg(long)]
    pub paused: bool,
}

#[derive(Debug, Clone, Args)]
pub struct RecoverArgs {
    /// A recording, typically one a killed server left.
    #[arg(value_name = "FILE.mcap")]
    pub file: std::path::PathBuf,
    /// Where to write the copy (never over an existing file) [default: FILE-recovered.mcap]
    #[arg(long, value_name = "OUT.mcap")]
    pub out: Option<std::path::PathBuf>,
}

#[derive(Debug, Clone, Args)]
pub struct HealthArgs {
    /// The server's address, as `serve --bind` or `TRACKSIGHT_BIND` gave it (an address
    /// of all interfaces, 0.0.0.0 or [::], is asked on loopback).
    #[arg(long, env = "TRACKSIGHT_BIND", default_value = "127.0.0.1:8080", value_name = "HOST:PORT", value_parser = parse_bind)]
    pub bind: SocketAddr,
    /// How long to wait for the answer (s).
    #[arg(long, default_value_t = 3.0, value_name = "S")]
    pub timeout: f64,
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

/// What informs an exploring planner (`drive --traversability`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TraversabilityKind {
    Physics,
    Nn,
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
    /// With --explore, what tells the planner about the ground: `physics` (the ground
    /// within RADIUS revealed at every waypoint, edges checked in physics on it) or `nn`
    /// (seed 4.6.5: nothing revealed; the traversability network judges every depth image
    /// and a cell 1 m ahead it calls blocked five frames running becomes an obstacle).
    #[arg(long, value_enum, default_value_t = TraversabilityKind::Physics, requires = "explore")]
    pub traversability: TraversabilityKind,
    /// The network for `--traversability nn`; default the shipped one.
    #[arg(long, value_name = "MODEL")]
    pub traversability_model: Option<String>,
    /// `live`: the planner starts blind and learns the ground from the robot's depth
    /// camera as it drives, repairing the plan every second; `prior` (default): it knows
    /// the terrain file.
    #[arg(long, default_value = "prior", value_name = "prior|live")]
    pub map: crate::mapping::MapMode,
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

#[derive(Debug, Clone, Args)]
pub struct ServeArgs {
    /// Address to listen on (a host name resolves to its first address; `TRACKSIGHT_BIND`
    /// sets it too, e.g. in a container, where arguments replace the image's command).
    #[arg(long, env = "TRACKSIGHT_BIND", default_value = "127.0.0.1:8080", value_name = "HOST:PORT", value_parser = parse_bind)]
    pub bind: SocketAddr,
    /// Terrain: a built-in name (flat, moderate, rough, ridge, disaster-site, pad-asphalt, pad-vinyl, pad-turf, pad-grass-gravel) or a
    /// *.terrain.json file.
    #[arg(long, value_name = "F")]
    pub terrain: Option<String>,
    /// Robot: a built-in name (storm) or a robot description JSON file.
    #[arg(long, value_name = "R")]
    pub robot: Option<String>,
    /// The embedded simulated robot's own description (default: --robot's): a robot that
    /// is not the predictor's model, to see how far its predictions can be trusted (the
    /// Prediction card's trust figure) and to calibrate from.
    #[arg(long, value_name = "R")]
    pub sim_robot: Option<String>,
    /// Online adaptation: `on`, the predictor learns how the robot responds to its
    /// commands as it drives (turns it makes less of, per ground) and every future it
    /// simulates uses that; `off`, the model as it is. Default on for a real link and for a
    /// --sim-robot unlike --robot, off for the embedded robot that is the model.
    #[arg(long, value_name = "on|off", value_parser = parse_on_off)]
    pub adapt: Option<bool>,
    /// Futures each command is judged on (1 to 256; 1: one line, no envelope): the held
    /// command's envelope and failure share, and the suggestion's and assist's checks.
    /// Default 32.
    #[arg(long, value_name = "N")]
    pub ensemble: Option<usize>,
    /// Relative spread (1 sigma) of every material's friction that the futures draw from.
    /// Default 0.1.
    #[arg(long, value_name = "SD")]
    pub friction_spread: Option<f64>,
    /// Run the operator study's mission: `search-and-rescue` (the built-in one, placed by
    /// --seed) or a mission file. The dashboard starts trials in a condition (baseline,
    /// warn, assist) and shows the results; needs the embedded simulated robot.
    #[arg(long, value_name = "NAME|FILE")]
    pub mission: Option<String>,
    /// Each trial's result is appended here as a JSON line (`tracksight study report`
    /// reads it). Default trials.jsonl.
    #[arg(long, value_name = "FILE")]
    pub trials_out: Option<std::path::PathBuf>,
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
    /// The ground the predictor, assist and the planner work on: `prior` the terrain file;
    /// `live` start blind and map from the robot's depth camera; `prior+live` the file as a
    /// prior that observations overwrite. Default: `prior` on the embedded robot; on a real
    /// link `live` with no --terrain (the map then follows the robot, nothing invented) and
    /// `prior+live` with one.
    #[arg(long, value_name = "prior|live|prior+live")]
    pub map: Option<crate::mapping::MapMode>,
    /// The live map's cell size (m); default the robot description's
    /// `sensors.map_resolution_m` (0.05).
    #[arg(long, value_name = "M")]
    pub map_resolution: Option<f64>,
    /// The slip EKF's tunables (ADRC): a JSON file of `SlipEkfParams` fields (q_input, r,
    /// s0_pose, s0_aug, q_aug, ...); unset fields keep the seed's values.
    #[arg(long, value_name = "F")]
    pub ekf_config: Option<std::path::PathBuf>,
    /// Terrain model naming the ground from the robot's motion (`terrain train`); default
    /// the built-in model for the default robot; `off` classifies nothing.
    #[arg(long, value_name = "MODEL")]
    pub terrain_model: Option<String>,
    /// Traversability network judging the depth image ahead (`traversability train`);
    /// default the shipped model for the 64 x 48 camera; `off` runs none.
    #[arg(long, value_name = "MODEL")]
    pub traversability_model: Option<String>,
    /// How to reach the robot: `sim` (the embedded simulated robot), `robot-ws` (the robot's
    /// agent connects to /robot with the token; try `tracksight sim-robot`) or
    /// `rosbridge://HOST:PORT` (a ROS robot through rosbridge).
    #[arg(
        long,
        default_value = "sim",
        value_name = "sim|robot-ws|rosbridge://HOST:PORT"
    )]
    pub bridge: String,
    /// rosbridge: the topic commands are published on.
    #[arg(long, default_value = "/cmd_vel", value_name = "TOPIC")]
    pub ros_cmd_topic: String,
    /// rosbridge: the commands' type: `twist` (geometry_msgs/Twist) or `twist-stamped`
    /// (geometry_msgs/TwistStamped, stamped with the robot's clock as last heard and framed
    /// in --ros-base-frame: ROS 2 Jazzy's diff_drive_controller takes it).
    #[arg(long, default_value = "twist", value_name = "twist|twist-stamped")]
    pub ros_cmd_type: crate::bridge::rosbridge::CmdType,
    /// rosbridge: publish tracksight's e-stop latch here as std_msgs/Bool (true while
    /// latched), on every change and once a second, for a safety node on the robot that
    /// stops the motors on true or on silence.
    #[arg(long, value_name = "TOPIC")]
    pub ros_estop_topic: Option<String>,
    /// rosbridge: the robot's own e-stop or bumper as std_msgs/Bool: while true the
    /// dashboard shows "ROBOT E-STOP (robot side)" and tracksight sends stops (publish it
    /// latched or periodically: the last value holds).
    #[arg(long, value_name = "TOPIC")]
    pub ros_robot_estop_topic: Option<String>,
    /// rosbridge: publish the predicted path as visualization_msgs/MarkerArray for RViz
    /// (green while safe, red to a predicted failure with a sphere there, in the frame the
    /// robot's pose is in), at the prediction rate; TOPIC defaults to /tracksight/prediction.
    #[arg(long, num_args = 0..=1, default_missing_value = "/tracksight/prediction", value_name = "TOPIC")]
    pub ros_publish_prediction: Option<String>,
    /// rosbridge: publish the verdict as diagnostic_msgs/DiagnosticArray (OK, WARN, ERROR;
    /// the failure, the time to it, the link's health) at 1 Hz and on every change; TOPIC
    /// defaults to /diagnostics.
    #[arg(long, num_args = 0..=1, default_missing_value = "/diagnostics", value_name = "TOPIC")]
    pub ros_publish_alerts: Option<String>,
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
    /// rosbridge: a sensor_msgs/PointCloud2 topic of the depth camera for `--map live`, in
    /// any frame `/tf` joins to the robot's (a camera's optical frame included).
    #[arg(long, value_name = "TOPIC")]
    pub ros_points_topic: Option<String>,
    /// rosbridge: the robot's body frame on `/tf` (REP 105); its pose is `map -> FRAME`
    /// where a map frame exists, else `odom -> FRAME`, else the odometry topic's pose.
    #[arg(long, default_value = "base_link", value_name = "FRAME")]
    pub ros_base_frame: String,
    /// rosbridge: a localised pose (geometry_msgs/PoseStamped, PoseWithCovarianceStamped or
    /// nav_msgs/Odometry, e.g. AMCL's /amcl_pose or a SLAM node's), carried on between its
    /// updates by odometry: the robot's pose is then in its frame (map).
    #[arg(long, value_name = "TOPIC")]
    pub ros_pose_topic: Option<String>,
    /// rosbridge: a grid_map_msgs/GridMap topic of a robot that maps itself (its
    /// `elevation` layer replaces our fusion) for `--map live`.
    #[arg(long, value_name = "TOPIC")]
    pub ros_grid_map_topic: Option<String>,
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
    /// Recordings also carry ROS 2 channels (`ros2msg` schemas, CDR messages) that `ros2
    /// bag` and ROS 2's MCAP tooling decode: /cmd_vel (Twist, or TwistStamped with
    /// --ros-cmd-type twist-stamped), /odom, /tf, /imu, /tracksight/prediction (MarkerArray)
    /// and /diagnostics.
    #[arg(long)]
    pub record_ros2: bool,
    /// Recordings carry the ROS 2 channels only (MCAP profile `ros2`: `ros2 bag info` and
    /// `ros2 bag play` take the files; Foxglove and `tracksight replay` read the JSON ones).
    #[arg(long, conflicts_with = "record_ros2")]
    pub record_ros2_only: bool,
    /// Serve the Foxglove WebSocket protocol (read-only: the recording's channels, live) on
    /// this address, 127.0.0.1:8765 without one; off without the flag.
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8765", value_parser = parse_bind)]
    pub foxglove_bind: Option<SocketAddr>,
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
#[allow(clippy::large_enum_variant)] // one per server, made once at start-up
pub enum BridgeChoice {
    Sim,
    RobotWs,
    Ros(crate::bridge::rosbridge::RosParams),
}

/// `on` or `off`.
fn parse_on_off(s: &str) -> Result<bool, String> {
    match s {
        "on" => Ok(true),
        "off" => Ok(false),
        _ => Err(format!("`{s}`: expected on or off")),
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

/// `--bind`: an address and port, or a host name and port (`localhost:8080`), resolved to
/// its first address.
fn parse_bind(text: &str) -> Result<SocketAddr, String> {
    if let Ok(a) = text.parse::<SocketAddr>() {
        return Ok(a);
    }
    use std::net::ToSocketAddrs;
    match text.to_socket_addrs() {
        Ok(mut addrs) => addrs
            .next()
            .ok_or_else(|| format!("{text:?} names no address")),
        Err(e) => Err(format!(
            "{text:?}: expected HOST:PORT or ADDR:PORT (e.g. 127.0.0.1:8080): {e}"
        )),
    }
}
