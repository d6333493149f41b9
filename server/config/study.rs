//! `tracksight study ...`: the operator study of seed 7.4.

use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum StudyCommand {
    /// Run the scripted operator through a mission in simulated time, as fast as the
    /// machine goes, in one condition; prints {"condition", "trials": [{"time_s", "found",
    /// "collisions", "failures", ...}], "mean", "std", "wall_s"} and appends each trial to
    /// --out as a JSON line.
    Run(StudyRunArgs),
    /// Table 7.1 for any set of trials (JSON lines from `study run` or `serve --mission`):
    /// prints {"conditions": [...]} on stdout and the table on stderr; --svg draws it.
    Report(StudyReportArgs),
}

/// The operator model of `study run`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OperatorKind {
    /// Sees the camera's objects, the map of what the robot has seen and, when warned, the
    /// alerts and the ghost path; each trial's operator is one of the three profiles
    /// below, drawn by its seed.
    Scripted,
    /// Slow (0.3 to 0.45 m/s), late to react (0.8 to 1.5 s), wide berths.
    #[value(name = "scripted:cautious")]
    ScriptedCautious,
    /// 0.4 to 0.6 m/s, reacting in 0.4 to 0.9 s.
    #[value(name = "scripted:typical")]
    ScriptedTypical,
    /// Fast (0.55 to 0.8 m/s), quick (0.3 to 0.6 s), tight lines, a wandering stick.
    #[value(name = "scripted:aggressive")]
    ScriptedAggressive,
}

impl OperatorKind {
    /// The profile it fixes (`None`: drawn per trial).
    pub fn profile(self) -> Option<crate::mission::operator::Profile> {
        use crate::mission::operator::Profile;
        match self {
            OperatorKind::Scripted => None,
            OperatorKind::ScriptedCautious => Some(Profile::Cautious),
            OperatorKind::ScriptedTypical => Some(Profile::Typical),
            OperatorKind::ScriptedAggressive => Some(Profile::Aggressive),
        }
    }
}

#[derive(Debug, Clone, Args)]
pub struct StudyRunArgs {
    #[arg(long, value_enum, default_value = "scripted")]
    pub operator: OperatorKind,
    /// baseline (camera and map only), warn (predicted path, alerts, rumble) or assist
    /// (warn and the assist blend).
    #[arg(long, value_name = "C")]
    pub condition: String,
    #[arg(long, default_value_t = 10, value_name = "N")]
    pub trials: usize,
    /// Trial k uses seed S + k (placements, the operator's traits, sensor noise): the same
    /// seed in two conditions gives the same courses and operators.
    #[arg(long, default_value_t = 1, value_name = "S")]
    pub seed: u64,
    /// A mission file, or the built-in search-and-rescue (placed per trial by its seed).
    #[arg(long, default_value = "search-and-rescue", value_name = "FILE")]
    pub mission: String,
    /// Terrain: a built-in name or a terrain file.
    #[arg(long, default_value = crate::terrain::DEFAULT_TERRAIN, value_name = "T")]
    pub terrain: String,
    /// Robot: a built-in name (storm) or a robot description JSON file.
    #[arg(long, default_value = "storm", value_name = "R")]
    pub robot: String,
    /// Futures per prediction (the live default is 32; 1 judges on the nominal line only,
    /// 30 times cheaper).
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub ensemble: usize,
    /// The mission's time limit instead of its own (s): a shorter course.
    #[arg(long, value_name = "S")]
    pub time_limit: Option<f64>,
    /// Append each trial here as a JSON line.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Trials run side by side. Default: one per core.
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
}

#[derive(Debug, Clone, Args)]
pub struct StudyReportArgs {
    /// Trial files (JSON lines).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// Also draw the table as an SVG here.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
}
