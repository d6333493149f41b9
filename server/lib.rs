//! tracksight: teleoperation assist for tracked robots on rough terrain.
//!
//! Layout (pure engines first; they import nothing from the runtime parts below them):
//! - [`geom`]: poses, twists, angle helpers.
//! - [`terrain`]: terrain files, height grids, materials, obstacles.
//! - [`robot`]: robot descriptions, Eq. 5.3 track mapping, limits, turning-slip expectation.
//! - [`physics`]: the rapier3d world of a tracked robot on a terrain (cheap to clone).
//! - [`sim`]: the embedded simulated robot: physics read through noisy sensors.
//! - [`predict`]: the physics predictor: zero-order-hold prediction and failure detection.
//! - [`classify`]: terrain from the robot's motion (seed ch. 6): window regressions, PCA, SVM.
//! - [`control`]: the low-level go-to-goal hybrid automaton (the robot's and the planner's).
//! - [`estimate`]: the seed's 15-state slip EKF and the ADRC control modification.
//! - [`plan`]: D* Lite on a grid whose edges are checked in physics; the kinematic baseline.
//! - [`input`]: operator devices; the pure gamepad mapping.
//!
//! Runtime (tokio, sockets, threads) at the edges:
//! - [`bridge`]: robot links behind one trait; the embedded simulator's real-time thread.
//! - [`runtime`]: the control loop task: arbitration, deadman, limits, state fan-out.
//! - [`api`]: axum router, websocket sessions, wire types, the embedded dashboard.
//! - [`app`]: wiring: build the engines, spawn the tasks, serve, shut down.
//! - [`config`]: the command line and its checked configuration.
//! - [`record`]: MCAP recording on its own thread behind a bounded, dropping queue.
//! - [`replay`]: reading recordings back; the dashboard served from one (`tracksight replay`).
//! - [`lograte`]: rate-limited log lines for what network peers keep doing.

pub mod classify;
pub mod control;
pub mod estimate;
pub mod geom;
pub mod input;
pub mod lab;
pub mod physics;
pub mod plan;
pub mod predict;
pub mod protocol;
pub mod robot;
pub mod sim;
pub mod terrain;

pub mod api;
pub mod app;
pub mod bridge;
pub mod cli;
pub mod config;
pub mod lograte;
pub mod record;
pub mod replay;
pub mod runtime;
