//! tracksight's engines: plain synchronous Rust, no tokio, no sockets, no file IO of their
//! own. The server (`tracksight`, one directory up) builds on them; nothing here can name
//! it, and this crate's `Cargo.toml` has no async runtime, web framework or network
//! dependency, so Cargo itself keeps the engines pure.
//!
//! Floors from the ground up; a module imports only from floors below it
//! (docs/architecture.md draws the house).
//! - [`geom`]: poses, twists, angle helpers; [`tf`]: a tf2-like transform buffer (ROS frames).
//! - [`terrain`]: terrain files, height grids, materials, obstacles.
//! - [`robot`]: robot descriptions, Eq. 5.3 track mapping, limits, turning-slip expectation.
//! - [`mapping`]: the live elevation map fused from depth images; the depth camera's ray
//!   caster; the predictor's local world made from the map.
//! - [`physics`]: the rapier3d world of a tracked robot on a terrain (cheap to clone).
//! - [`sim`]: the embedded simulated robot: physics read through noisy sensors;
//!   [`script`]: scripted open-loop drives on it, recorded with their commands.
//! - [`control`]: the low-level go-to-goal hybrid automaton and the waypoint follower.
//! - [`estimate`]: the seed's 15-state slip EKF and the ADRC control modification.
//! - [`classify`]: terrain from the robot's motion (seed ch. 6): window regressions, PCA, SVM.
//! - [`predict`]: the physics predictor: zero-order-hold prediction and failure detection.
//! - [`plan`]: D* Lite on a grid whose edges are checked in physics; the kinematic baseline.
//! - [`traverse`]: the traversability network (seed 4.6): depth image and attitude in,
//!   "can it drive the next metre" out; trained on physics, by hand on the CPU.
//! - [`calibrate`]: fitting a robot description to recorded drives by the predictor's own
//!   errors; the error statistics the live trust figure shares.

pub mod calibrate;
pub mod classify;
pub mod control;
pub mod estimate;
pub mod geom;
pub mod mapping;
pub mod physics;
pub mod plan;
pub mod predict;
pub mod robot;
pub mod script;
pub mod sim;
pub mod terrain;
pub mod tf;
pub mod traverse;
