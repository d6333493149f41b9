//! `tracksight traversability ...`: the network of seed 4.6.

use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum TraversabilityCommand {
    /// Label random resting poses by driving 1 m ahead in physics and write the depth
    /// images, roll and pitch and labels to a folder (samples.tsv1, samples.csv); prints
    /// {"out", "samples", "traversable", "attempts", "samples_per_s", "terrains"}.
    Collect(CollectArgs),
    /// Train the network on a collected folder, early-stopping on validation loss; writes
    /// the model and its learning curve (MODEL.svg); prints the training report.
    Train(TrainArgs),
    /// Score a model on a collected folder; prints {"accuracy", "true_positive_rate",
    /// "true_negative_rate", "roc_auc", "confusion", "inference_ms_median", ...}.
    Evaluate(EvaluateArgs),
}

#[derive(Debug, Clone, Args)]
pub struct CollectArgs {
    /// Terrains to sample on: built-in names or terrain files (repeat or comma-separate).
    #[arg(long, value_name = "T", value_delimiter = ',')]
    pub terrain: Vec<String>,
    /// Also generate this many 10 x 10 m terrains (hills, walls, platforms, ramps, bumps in
    /// turn), drawn from --seed. Default 10 when no --terrain is given, else 0.
    #[arg(long, value_name = "N")]
    pub generate: Option<usize>,
    /// Samples to write, half traversable.
    #[arg(long, default_value_t = 1000, value_name = "N")]
    pub samples: usize,
    /// The folder to write.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Draws the terrains, the poses and the camera noise. Another seed, other terrains:
    /// collect the held-out set with another seed.
    #[arg(long, default_value_t = 1, value_name = "S")]
    pub seed: u64,
    /// Robot: a built-in name (storm) or a robot description JSON file.
    #[arg(long, default_value = "storm", value_name = "R")]
    pub robot: String,
    /// Write the generated terrains as terrain files into DIR/terrains.
    #[arg(long)]
    pub save_terrains: bool,
}

/// The network's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ArchKind {
    /// The seed's: 64 x 48 image, two 32-filter 2x2 convolutions, dense 256-256-1.
    Seed,
    /// The seed's layers on the image averaged 2 x 2 (32 x 24): 4x fewer weights.
    Half,
    /// 16 x 12 image, 16 filters, dense 64: 36,000 weights, for a few hundred samples.
    Small,
}

#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    /// Folders `traversability collect` wrote (their samples are pooled).
    #[arg(long, value_name = "DIR", num_args = 1.., required = true)]
    pub data: Vec<PathBuf>,
    /// Where to write the model; its learning curve goes beside it as MODEL.svg.
    #[arg(long, value_name = "MODEL")]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value_t = ArchKind::Seed)]
    pub arch: ArchKind,
    /// Most epochs; training stops earlier when validation loss has not fallen for
    /// --patience epochs, keeping the best weights.
    #[arg(long, default_value_t = 40, value_name = "N")]
    pub epochs: usize,
    #[arg(long, default_value_t = 6, value_name = "N")]
    pub patience: usize,
    #[arg(long, default_value_t = 32, value_name = "N")]
    pub batch: usize,
    #[arg(long, default_value_t = 1e-3, value_name = "LR")]
    pub lr: f32,
    /// Share held out for validation (when no --validation-data).
    #[arg(long, default_value_t = 0.1, value_name = "F")]
    pub validation: f64,
    /// Validate on this folder instead (collected on other terrains, with another seed):
    /// early stopping and --min-tpr then judge the network on ground it never trained on.
    #[arg(long, value_name = "DIR")]
    pub validation_data: Option<PathBuf>,
    /// Draws the weights, the split and the batches (same seed, same model).
    #[arg(long, default_value_t = 1, value_name = "S")]
    pub seed: u64,
    /// Do not mirror samples left-right (on by default: the robot is symmetric).
    #[arg(long)]
    pub no_mirror: bool,
    /// Set the threshold on the validation split so that at least this share of its
    /// traversable samples is called traversable (e.g. 0.93); default a threshold of 0.5.
    #[arg(long, value_name = "F")]
    pub min_tpr: Option<f64>,
}

#[derive(Debug, Clone, Args)]
pub struct EvaluateArgs {
    /// A model from `traversability train`; default the shipped one.
    #[arg(long, value_name = "MODEL")]
    pub model: Option<PathBuf>,
    /// A folder `traversability collect` wrote (on terrains the model never saw).
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
}
