//! `tracksight calibrate` and `tracksight simulate`: fitting a robot description to
//! recorded drives, and scripted drives of the simulated robot to fit.

use crate::calibrate::KnobKind;
use crate::geom::PlanarPose;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Clone, Args)]
pub struct CalibrateArgs {
    /// Recorded drives: terrain CSVs (t,x,y,theta,v,omega with the *commanded* v and omega)
    /// or MCAP recordings of `serve --record` (their telemetry's command in force, their
    /// terrain). A CSV names its terrain after an `@` (`drive.csv@pad-vinyl`) or takes
    /// --terrain.
    #[arg(long, value_name = "FILE[@TERRAIN]", num_args = 1.., required = true)]
    pub data: Vec<String>,
    /// Drives kept out of the fit entirely, reported before and after like the held-out
    /// quarters (same forms as --data).
    #[arg(long, value_name = "FILE[@TERRAIN]", num_args = 1..)]
    pub held_out: Vec<String>,
    /// Where to write the fitted robot description.
    #[arg(long, value_name = "ROBOT.json")]
    pub out: PathBuf,
    /// The description to start from: a built-in name (storm) or a file. Default: the
    /// recording's robot for MCAP data, else storm.
    #[arg(long, value_name = "R")]
    pub robot: Option<String>,
    /// The terrain the CSV drives without an `@TERRAIN` were driven on: a built-in name or
    /// a terrain file. MCAP recordings carry their own.
    #[arg(long, value_name = "T")]
    pub terrain: Option<String>,
    /// What to fit (comma-separated). The grip kinds are fitted per material the drives
    /// spend --min-material-s on.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "separation,response-time,speed-gain,friction,lateral"
    )]
    pub fit: Vec<KnobKind>,
    /// Spacing of the rollouts' start points along the drives (s).
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub every: f64,
    /// Most cost evaluations of the search (each rolls out every start point). Default 60
    /// per parameter, at least 150; each search again without a parameter the drives do
    /// not pin down takes up to half as many more.
    #[arg(long, value_name = "N")]
    pub max_evaluations: Option<usize>,
    /// Seconds of moving drive a material needs to have its grip fitted.
    #[arg(long, default_value_t = 20.0, value_name = "S")]
    pub min_material_s: f64,
    /// Fit for the simulated robot's own physics (1/100 s steps, four solver iterations)
    /// instead of the live predictor's shortcuts (1/30 s, two): the parameters of the
    /// robot itself. Without it the fitted values are the ones the live predictor needs.
    #[arg(long)]
    pub exact_physics: bool,
}

#[derive(Debug, Clone, Args)]
pub struct SimulateArgs {
    /// Terrain: a built-in name or a *.terrain.json file.
    #[arg(long, value_name = "T")]
    pub terrain: String,
    /// The drive: a JSON list of [duration_s, v, w] segments (the format of
    /// `pybullet_robot.py --script`).
    #[arg(long, value_name = "drive.json")]
    pub script: PathBuf,
    /// Where to write the terrain CSV (t,x,y,theta,v,omega,label,roll,pitch; v and omega
    /// the command in force).
    #[arg(long, value_name = "log.csv")]
    pub out: PathBuf,
    /// Robot: a built-in name (storm) or a robot description JSON file.
    #[arg(long, default_value = "storm", value_name = "R")]
    pub robot: String,
    /// Start pose X,Y,YAW (m, m, rad). Default: the terrain's start, else its centre.
    #[arg(long, value_name = "X,Y,YAW", allow_hyphen_values = true)]
    pub start: Option<PlanarPose>,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub seed: u64,
}
