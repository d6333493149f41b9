//! tracksight: teleoperation assist for tracked robots on rough terrain.
//!
//! Floors from the ground up; a module imports only from floors below it (docs/architecture.md
//! draws the house).
//!
//! Engines: the [`tracksight_engines`] crate (`server/engines/`), plain synchronous Rust
//! with no tokio, no sockets and no file IO of their own, re-exported here under their own
//! names ([`geom`], [`terrain`], [`robot`], [`mapping`], [`physics`], [`sim`], [`script`],
//! [`control`], [`estimate`], [`classify`], [`predict`], [`plan`], [`traverse`],
//! [`calibrate`]), so that `tracksight::predict` is the predictor as before. Beside them:
//! - [`clock`]: the wall clock's nanoseconds.
//! - [`mission`]: the operator study's courses: objects to find, the referee that counts
//!   found, collisions and failures, the scripted operator.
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

pub use tracksight_engines::{
    calibrate, classify, control, estimate, geom, mapping, physics, plan, predict, robot, script,
    sim, terrain, tf, traverse,
};

pub mod clock;
pub mod mission;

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
