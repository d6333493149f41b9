//! The offline subcommands' arguments (`terrain seen`, `calibrate`, `evaluate`, `features`,
//! `train`, `classify`, `collect`, `eval-tracking`'s controller), beside the rest of the
//! command line in [`super::args`].

use clap::Args;

#[derive(Debug, Clone, Args)]
pub struct SeenArgs {
    /// A recording made on a live map.
    pub recording: std::path::PathBuf,
    /// The terrain file to write.
    #[arg(long, value_name = "F.terrain.json")]
    pub out: std::path::PathBuf,
}

/// Labelled drives, as `terrain features`, `train` and `evaluate` read them.
#[derive(Debug, Clone, Args)]
pub struct Drives {
    /// Labelled terrain CSVs (t,x,y,theta,v,omega,label), e.g. from `terrain collect`, or
    /// MCAP recordings (`serve --record`).
    #[arg(long, value_name = "CSV|MCAP", num_args = 1.., required = true)]
    pub data: Vec<std::path::PathBuf>,
    /// Label every sample NAME (for a drive on one known ground); without it, an MCAP
    /// recording is labelled by its terrain's material under the robot and a CSV by its
    /// `label` column.
    #[arg(long, value_name = "NAME")]
    pub label: Option<String>,
}

#[derive(Debug, Clone, Args)]
pub struct EvaluateArgs {
    /// A model from `terrain train`; default the built-in model for the default robot.
    #[arg(long, value_name = "MODEL")]
    pub model: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub drives: Drives,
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
    #[command(flatten)]
    pub drives: Drives,
    /// Draw the weights (seed Fig. 6.1) to this SVG file.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<std::path::PathBuf>,
}

#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub drives: Drives,
    /// Where to write the model (JSON).
    #[arg(long, value_name = "MODEL")]
    pub out: std::path::PathBuf,
    /// The window's regression.
    #[arg(long, value_enum, default_value_t = RegressionKind::Body)]
    pub regression: RegressionKind,
    /// Samples in the moving window (default 400, the seed's).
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
    /// The pads' ground: as built (the grass-gravel pad slopes and undulates, the others
    /// are level), or one shape under every material: level, or the default site's mild
    /// undulation and slope (files `<material>-level-<seed>.csv`,
    /// `<material>-uneven-<seed>.csv`), so that a model cannot learn the shape as a material.
    #[arg(
        long,
        value_enum,
        default_value_t,
        value_name = "G",
        conflicts_with = "crossing"
    )]
    pub ground: crate::lab::collect::Ground,
}

/// Which controller `eval-tracking` scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TrackingKind {
    Pd,
    Adrc,
    /// Both, side by side (prints {"pd": ..., "adrc": ...}).
    Both,
}
