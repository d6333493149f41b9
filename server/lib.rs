//! tracksight: teleoperation assist for tracked robots on rough terrain.
//!
//! Floors from the ground up; a module imports only from floors below it (docs/architecture.md
//! draws the house).
//!
//! Engines: plain synchronous Rust, no tokio, no sockets, no file IO of their own.
//! - [`geom`]: poses, twists, angle helpers; [`clock`]: the wall clock's nanoseconds.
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
//! - [`mission`]: the operator study's courses: objects to find, the referee that counts
//!   found, collisions and failures, the scripted operator.
//! - [`traverse`]: the traversability network (seed 4.6): depth image and attitude in,
//!   "can it drive the next metre" out; trained on physics, by hand on the CPU.
//! - [`calibrate`]: fitting a robot description to recorded drives by the predictor's own
//!   errors; the error statistics the live trust figure shares.
//!
//! Experiments, on the engines:
//! - [`lab`]: closed-loop drives, the tracking experiment, the prediction evaluation,
//!   terrain collection and the feature study, scored against the embedded simulation.
//!
//! Runtime (tokio, sockets, threads) at the edges:
//! - [`bridge`]: robot links behind one trait; the embedded simulator's real-time thread.
//! - [`runtime`]: the control loop: a pure core (arbitration, auto mode, estimation, told
//!   the time) in a thin async shell; the planner thread and the live predictor.
//! - [`input`]: operator devices: the pure gamepad mapping and the gilrs thread.
//! - [`protocol`]: every `/ws` message once, as types; the MCAP schemas generated from them.
//! - [`record`]: MCAP recording on its own thread behind a bounded, dropping queue.
//! - [`api`]: axum router, websocket sessions, the embedded dashboard.
//! - [`replay`]: reading recordings back; the dashboard served from one (`tracksight replay`).
//! - [`config`]: the command line (clap), its checks, and the loaders of what it names.
//! - [`study`]: the operator study run headless (the scripted operator through the control
//!   core and the live predictor in simulated time) and its Table 7.1 report.
//! - [`tasks`]: every task and thread the server starts, joined in one place with a bound.
//! - [`app`]: wiring: build the engines, spawn the tasks, serve, shut down.
//! - [`cli`]: the commands `main.rs` dispatches to, with their exit codes.
//! - [`lograte`]: rate-limited log lines for what network peers keep doing.

pub mod calibrate;
pub mod classify;
pub mod clock;
pub mod control;
pub mod estimate;
pub mod geom;
pub mod mapping;
pub mod mission;
pub mod physics;
pub mod plan;
pub mod predict;
pub mod robot;
pub mod script;
pub mod sim;
pub mod terrain;
pub mod traverse;

pub mod lab;

pub mod api;
pub mod app;
pub mod bridge;
pub mod cli;
pub mod config;
pub mod input;
pub mod lograte;
pub mod protocol;
pub mod record;
pub mod replay;
pub mod runtime;
pub mod study;
pub mod tasks;
