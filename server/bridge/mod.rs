//! Robot links. Every robot, simulated or real, is reached through a [`RobotBridge`]: it
//! takes the latest command (a `watch`, so a slow link never queues stale commands) and
//! returns the robot's measurements on a bounded channel.
//!
//! A bridge must stop the robot when its command channel closes or goes quiet: the robot's
//! own watchdog, independent of the server's deadman.

pub mod sim;

use crate::geom::Twist;
use crate::sim::RobotSample;
use std::time::Instant;
use tokio::sync::{mpsc, watch};

/// A command on its way to the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotCommand {
    pub twist: Twist,
    /// When the control loop issued it; the robot stops on commands older than its watchdog.
    pub issued: Instant,
    /// `seq` of the operator command behind it, echoed in the robot's measurements.
    pub seq: u64,
}

impl RobotCommand {
    pub fn stop() -> Self {
        Self {
            twist: Twist::ZERO,
            issued: Instant::now(),
            seq: 0,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("cannot start the {bridge} link: {message}")]
    Start {
        bridge: &'static str,
        message: String,
    },
}

/// The two ends the control loop holds once a bridge is up.
pub struct BridgeLink {
    pub commands: watch::Sender<RobotCommand>,
    pub telemetry: mpsc::Receiver<RobotSample>,
    /// Joins the link's worker when the control loop shuts down.
    pub worker: Option<std::thread::JoinHandle<()>>,
}

/// A way to reach a robot.
pub trait RobotBridge: Send {
    /// Short name for logs and the dashboard (`sim`, `ws`, `rosbridge`).
    fn name(&self) -> &'static str;
    /// Starts the link. Dropping the returned `commands` sender stops the robot and the link.
    fn connect(self: Box<Self>) -> Result<BridgeLink, BridgeError>;
}
