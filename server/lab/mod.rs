//! Experiments: the closed loops and studies that drive the engines against the embedded
//! simulation and score them (the seed's figures). They import the engines; no engine
//! imports them. The command line runs them (`tracksight drive`, `tracking`,
//! `terrain collect`, `terrain study`, ...).
//!
//! - [`drive`]: plan and drive to a goal with the waypoint follower, replanning (`drive`).
//! - [`tracking`]: the seed's path-following experiment, PD against ADRC (`tracking`).
//! - [`eval`]: how well the predictor foresees what the simulated robot does.
//! - [`collect`]: labelled drives over each material for the terrain classifier.
//! - [`study`]: the feature study of seed 6.3.1 (Table 6.1, Fig. 6.1).
//! - [`script`]: scripted open-loop drives recorded with their commands (`simulate`).

pub mod collect;
pub mod drive;
pub mod eval;
pub use crate::script;
pub mod study;
pub mod tracking;
pub mod traversability;

#[cfg(test)]
mod tests;
