//! The embedded simulated robot as a bridge: a named thread that steps [`SimRobot`] in real
//! time and reports its sensors like a real robot would.

use super::{BridgeError, BridgeLink, RobotBridge, RobotCommand};
use crate::sim::SimRobot;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};

pub struct SimBridge {
    robot: SimRobot,
}

impl SimBridge {
    pub fn new(robot: SimRobot) -> Self {
        Self { robot }
    }
}

impl RobotBridge for SimBridge {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn connect(self: Box<Self>) -> Result<BridgeLink, BridgeError> {
        let (cmd_tx, cmd_rx) = watch::channel(RobotCommand::stop());
        let (tel_tx, tel_rx) = mpsc::channel(256);
        let mut robot = self.robot;
        let worker = std::thread::Builder::new()
            .name("sim-robot".into())
            .spawn(move || run(&mut robot, cmd_rx, tel_tx))
            .map_err(|e| BridgeError::Start {
                bridge: "sim",
                message: e.to_string(),
            })?;
        Ok(BridgeLink {
            commands: cmd_tx,
            telemetry: tel_rx,
            worker: Some(worker),
            health: watch::channel(super::LinkHealth::local()).1,
            camera: watch::channel(None).1,
            extras: watch::channel(Default::default()).1,
            task: None,
        })
    }
}

/// Steps the physics at its own rate against the wall clock until the command sender is
/// dropped. Falls behind gracefully: a long stall skips ahead instead of racing.
fn run(
    robot: &mut SimRobot,
    commands: watch::Receiver<RobotCommand>,
    telemetry: mpsc::Sender<crate::sim::RobotSample>,
) {
    let period = Duration::from_secs_f64(robot.dt_s());
    let mut next = Instant::now();
    let mut dropped = 0u64;
    loop {
        if commands.has_changed().is_err() {
            break; // the control loop is gone: stop.
        }
        let cmd = *commands.borrow();
        let twist = cmd.in_force();
        if let Some(mut sample) = robot.step(twist) {
            sample.cmd_seq = cmd.seq;
            match telemetry.try_send(sample) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(_)) => {
                    dropped += 1;
                    if dropped.is_power_of_two() {
                        tracing::warn!(
                            dropped,
                            "sim robot: telemetry consumer is slow, dropping samples"
                        );
                    }
                }
                Err(mpsc::error::TrySendError::Closed(_)) => break,
            }
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else if now - next > Duration::from_millis(250) {
            tracing::warn!(
                behind_ms = (now - next).as_millis() as u64,
                "sim robot fell behind real time; skipping ahead"
            );
            next = now;
        }
    }
    tracing::info!("sim robot stopped");
}
