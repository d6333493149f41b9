//! Latency of the gamepad's internal path: a pad event into the gamepad thread (a scripted
//! pad standing in for gilrs), through the mapping and the control loop, to the command the
//! robot bridge sees. `cargo bench --bench gamepad` prints the median and 99th percentile.

mod common;

use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};
use tracksight::bridge::{BridgeLink, RobotCommand};
use tracksight::input::gamepad::{self, PadLinks, PadStatus, ScriptedPad, GAMEPAD_CLIENT};
use tracksight::input::mapping::{Axis, Button, PadConfig, PadEvent};
use tracksight::robot::RobotDescription;
use tracksight::runtime::{self, ControlParams, ControlParts};

fn main() {
    let rt = common::runtime();
    rt.block_on(async {
        let (cmd_tx, mut cmd_rx) = watch::channel(RobotCommand::stop());
        let (_tel_tx, tel_rx) = mpsc::channel(8);
        let link = BridgeLink {
            commands: cmd_tx,
            telemetry: tel_rx,
            worker: None,
            health: tokio::sync::watch::channel(tracksight::bridge::LinkHealth::local()).1,
            camera: tokio::sync::watch::channel(Default::default()).1,
            extras: tokio::sync::watch::channel(Default::default()).1,
            depth: tokio::sync::watch::channel(None).1,
            task: None,
            advisories: None,
        };
        let limits = RobotDescription::storm().limits;
        let (stop_tx, stop_rx) = watch::channel(false);
        let (_pred_tx, pred_rx) = watch::channel(None);
        // A long lost-link time: this bench has no robot sending telemetry.
        let params = ControlParams { lost_after: Duration::from_secs(3600), ..ControlParams::default() };
        let (control, _task) = runtime::spawn(ControlParts { link, limits, params, started: Instant::now(), predictions: pred_rx.clone(), planning: None, shutdown: stop_rx.clone() });
        let (pad, events, _rumble) = ScriptedPad::new();
        let (status, _status_rx) = watch::channel(PadStatus::default());
        let links = PadLinks { control: control.clone(), predictions: pred_rx, shutdown: stop_rx, status, runtime: tokio::runtime::Handle::current(), marks: tokio::sync::mpsc::channel(1).0 };
        let thread = gamepad::spawn(Box::new(pad), PadConfig::default(), limits, links).unwrap();
        events.send(PadEvent::Connected).unwrap();
        events.send(PadEvent::Pressed(Button::Start)).unwrap();
        while control.state().borrow().controller != Some(GAMEPAD_CLIENT) {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        events.send(PadEvent::Pressed(Button::LeftBumper)).unwrap();
        let mut us = Vec::with_capacity(3000);
        for k in 0..3000u64 {
            // Alternate stick positions so that every event changes the command.
            let stick = if k % 2 == 0 { 0.9 } else { 0.5 };
            let t0 = Instant::now();
            events.send(PadEvent::Moved(Axis::LeftStickY, stick)).unwrap();
            loop {
                cmd_rx.changed().await.unwrap();
                let v = cmd_rx.borrow_and_update().twist.v;
                let expect = tracksight::input::mapping::shape(stick, 0.1, 0.3) * 0.5;
                if (v - expect).abs() < 1e-9 {
                    break;
                }
            }
            us.push(t0.elapsed().as_secs_f64() * 1e6);
        }
        us.sort_by(f64::total_cmp);
        let q = |f: f64| us[((us.len() - 1) as f64 * f).round() as usize];
        println!(
            "gamepad event -> command at the robot bridge: median {:.0} us, p99 {:.0} us, max {:.0} us over {} events",
            q(0.5),
            q(0.99),
            q(1.0),
            us.len()
        );
        let _ = stop_tx.send(true);
        let _ = tokio::task::spawn_blocking(move || thread.join()).await;
    });
}
