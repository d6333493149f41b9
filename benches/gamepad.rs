//! Latency of the gamepad's internal path: a pad event through the mapping, to the control
//! loop, to the command the robot bridge sees. `cargo bench --bench gamepad` prints the
//! median and the 99th percentile.

use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};
use tracksight::bridge::{BridgeLink, RobotCommand};
use tracksight::input::gamepad::GAMEPAD_CLIENT;
use tracksight::input::mapping::{Axis, Button, PadConfig, PadEvent, PadMapper};
use tracksight::robot::RobotDescription;
use tracksight::runtime::{self, ControlParams};

fn main() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let (cmd_tx, mut cmd_rx) = watch::channel(RobotCommand::stop());
        let (_tel_tx, tel_rx) = mpsc::channel(8);
        let link = BridgeLink { commands: cmd_tx, telemetry: tel_rx, worker: None };
        let limits = RobotDescription::storm().limits;
        let (_stop_tx, stop_rx) = watch::channel(false);
        let (_pred_tx, pred_rx) = watch::channel(None);
        // A long lost-link time: this bench has no robot sending telemetry.
        let params = ControlParams { lost_after: Duration::from_secs(3600), ..ControlParams::default() };
        let (control, _task) = runtime::spawn(link, limits, params, Instant::now(), pred_rx, stop_rx);
        let mut mapper = PadMapper::new(PadConfig::default(), limits);
        mapper.on_event(PadEvent::Connected);
        mapper.on_event(PadEvent::Pressed(Button::LeftBumper));
        control.take_control(GAMEPAD_CLIENT, true).await.unwrap();
        let mut us = Vec::with_capacity(5000);
        for k in 0..5000u64 {
            let v = 0.2 + 0.6 * ((k % 7) as f64 / 7.0);
            let t0 = Instant::now();
            mapper.on_event(PadEvent::Moved(Axis::LeftStickY, v));
            let cmd = mapper.command().unwrap();
            control.cmd(GAMEPAD_CLIENT, cmd, k).await.unwrap();
            // The bridge's view of the command in force.
            loop {
                cmd_rx.changed().await.unwrap();
                if (cmd_rx.borrow_and_update().twist.v - cmd.v).abs() < 1e-12 {
                    break;
                }
            }
            us.push(t0.elapsed().as_secs_f64() * 1e6);
        }
        us.sort_by(f64::total_cmp);
        let q = |f: f64| us[((us.len() - 1) as f64 * f).round() as usize];
        println!("gamepad event -> command at the bridge: median {:.0} us, p99 {:.0} us, max {:.0} us over {} events", q(0.5), q(0.99), q(1.0), us.len());
    });
}
