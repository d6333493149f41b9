//! The station's gamepad, scripted (no hardware in CI), through the real server.

use crate::util::{facing_barrier, Client, Server};
use serde_json::json;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use tracksight::input::gamepad::ScriptedPad;
use tracksight::input::mapping::{Axis, Button, PadEvent};

const S: Duration = Duration::from_secs(1);

fn flat() -> tracksight::config::ServeArgs {
    tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        ..Default::default()
    }
}

/// A server on `args` with a scripted pad that is connected and has taken control (Start),
/// a dashboard watching: the server, the dashboard, the pad's events and its rumble.
async fn pad_in_control(
    args: tracksight::config::ServeArgs,
) -> (
    Server,
    Client,
    std::sync::mpsc::Sender<PadEvent>,
    std::sync::Arc<std::sync::atomic::AtomicU64>,
) {
    let (pad, events, rumble) = ScriptedPad::new();
    let server = Server::start_with_pad(args, Box::new(pad)).await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    events.send(PadEvent::Connected).unwrap();
    events.send(PadEvent::Pressed(Button::Start)).unwrap();
    c.wait_for(S, "the gamepad in control", |v| {
        v["type"] == "control" && v["controller"] == 0
    })
    .await;
    (server, c, events, rumble)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_gamepad_drives_holds_control_and_stops_when_it_goes() {
    let (server, mut c, events, _rumble) = pad_in_control(flat()).await;
    let t = c
        .wait_for(S, "the pad's status", |v| {
            v["type"] == "telemetry" && v["gamepad"]["in_control"] == true
        })
        .await;
    assert_eq!(t["gamepad"]["connected"], true);
    assert_eq!(t["gamepad"]["name"], "scripted pad");
    // A browser cannot drive or take over while the gamepad holds control.
    c.send(json!({"type": "take_control"})).await;
    c.error("control_held").await;
    c.send(json!({"type": "cmd", "v": 0.5, "w": 0.0})).await;
    c.error("control_held").await;

    // Stick forward without the deadman: nothing moves.
    events.send(PadEvent::Moved(Axis::LeftStickY, 1.0)).unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await; // nothing is expected to happen
    let t = c.telemetry().await;
    assert_eq!(t["cmd"]["v"], 0.0, "{t}");
    // Deadman held: half the speed limit (the slow scale).
    events.send(PadEvent::Pressed(Button::LeftBumper)).unwrap();
    c.wait_for(S, "driving from the pad", |v| {
        v["type"] == "telemetry" && v["cmd"]["v"] == 0.5
    })
    .await;
    // Letting go of the deadman stops at once, not after the deadman timeout.
    events.send(PadEvent::Released(Button::LeftBumper)).unwrap();
    let let_go = Instant::now();
    let t = c
        .wait_for(S, "stop on release", |v| {
            v["type"] == "telemetry" && v["cmd"]["v"] == 0.0
        })
        .await;
    assert!(
        let_go.elapsed() < Duration::from_millis(200),
        "stopped after {:?}",
        let_go.elapsed()
    );
    assert_eq!(t["cmd_source"], "operator");

    // Mid-drive, the pad disappears: the robot stops and control is free.
    events.send(PadEvent::Pressed(Button::LeftBumper)).unwrap();
    c.wait_for(S, "driving again", |v| {
        v["type"] == "telemetry" && v["cmd"]["v"] == 0.5
    })
    .await;
    events.send(PadEvent::Disconnected).unwrap();
    let gone = Instant::now();
    let t = c
        .wait_for(S, "stop when the pad goes", |v| {
            v["type"] == "telemetry" && v["cmd"]["v"] == 0.0
        })
        .await;
    assert!(
        gone.elapsed() < Duration::from_millis(200),
        "stopped after {:?}",
        gone.elapsed()
    );
    assert!(t["controller"].is_null(), "{t}");
    c.wait_for(S, "the pad shown as gone", |v| {
        v["type"] == "telemetry" && v["gamepad"]["connected"] == false
    })
    .await;

    // Plugged back in, it takes control again and its e-stop latches.
    events.send(PadEvent::Connected).unwrap();
    events.send(PadEvent::Pressed(Button::Start)).unwrap();
    c.wait_for(S, "the gamepad back in control", |v| {
        v["type"] == "control" && v["controller"] == 0
    })
    .await;
    events.send(PadEvent::Pressed(Button::East)).unwrap();
    c.wait_for(S, "e-stop", |v| {
        v["type"] == "telemetry" && v["estop"] == true
    })
    .await;
    events.send(PadEvent::Pressed(Button::LeftBumper)).unwrap();
    events.send(PadEvent::Moved(Axis::LeftStickY, 1.0)).unwrap();
    let t = c
        .wait_for(S, "held by the e-stop", |v| {
            v["type"] == "telemetry" && v["cmd_source"] == "estop"
        })
        .await;
    assert_eq!(t["cmd"]["v"], 0.0);
    server.stop().await.expect("clean shutdown");
}

/// A reset never moves the robot: the stick pulled back through the e-stop's reset commands
/// a stop until it has been back at rest, then drives again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stick_held_through_the_gamepads_reset_does_not_drive() {
    let (server, mut c, events, _rumble) = pad_in_control(flat()).await;
    events.send(PadEvent::Pressed(Button::East)).unwrap();
    events.send(PadEvent::Pressed(Button::LeftBumper)).unwrap();
    events
        .send(PadEvent::Moved(Axis::LeftStickY, -1.0))
        .unwrap();
    c.wait_for(S, "held by the e-stop", |v| {
        v["type"] == "telemetry" && v["cmd_source"] == "estop"
    })
    .await;
    events.send(PadEvent::Pressed(Button::North)).unwrap();
    c.wait_for(S, "the reset", |v| {
        v["type"] == "telemetry" && v["estop"] == false
    })
    .await;
    // A second of telemetry with the stick still pulled back: stopped throughout.
    for _ in 0..30 {
        let t = c.telemetry().await;
        assert_eq!(t["cmd"]["v"], 0.0, "the stick drove after the reset: {t}");
    }
    // Back to rest and pulled again: it reverses.
    events.send(PadEvent::Moved(Axis::LeftStickY, 0.0)).unwrap();
    events
        .send(PadEvent::Moved(Axis::LeftStickY, -1.0))
        .unwrap();
    c.wait_for(S, "reversing once the stick was at rest", |v| {
        v["type"] == "telemetry" && v["cmd"]["v"] == -0.5
    })
    .await;
    server.stop().await.expect("clean shutdown");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_gamepad_rumbles_before_a_predicted_collision() {
    let (server, mut c, events, rumble) = pad_in_control(facing_barrier(6.3)).await;
    assert_eq!(
        f64::from_bits(rumble.load(Ordering::Relaxed)),
        0.0,
        "no rumble while safe"
    );
    events.send(PadEvent::Pressed(Button::LeftBumper)).unwrap();
    events.send(PadEvent::Moved(Axis::LeftStickY, 0.6)).unwrap();
    let alert = c
        .wait_for(2 * S, "a collision alert", |v| {
            v["type"] == "alert" && v["kind"] == "collision"
        })
        .await;
    // The pad's thread picks the alert up within its 10 ms event wait; the next telemetry
    // (33 ms later) is well after that.
    c.telemetry().await;
    c.telemetry().await;
    let level = f64::from_bits(rumble.load(Ordering::Relaxed));
    assert!(level >= 0.2, "rumble {level} for alert {alert}");
    events.send(PadEvent::Released(Button::LeftBumper)).unwrap();
    server.stop().await.expect("clean shutdown");
}

/// Issue 43: the station's gamepad marks the moment with X (West), as the dashboard's M
/// key does: once per press, written to the recording (read back by Python's `mcap`) and
/// said on every dashboard.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_gamepad_marks_the_moment_in_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let (server, mut c, events, _rumble) =
        pad_in_control(crate::util::recording_to(dir.path())).await;
    for _ in 0..2 {
        events.send(PadEvent::Pressed(Button::West)).unwrap();
        let m = c
            .wait_for(S, "the gamepad's mark", |v| v["type"] == "mark")
            .await;
        assert_eq!(m["source"], "the gamepad", "{m}");
        assert_eq!(m["recorded"], true, "{m}");
        events.send(PadEvent::Released(Button::West)).unwrap();
    }
    // Another button is no mark.
    events.send(PadEvent::Pressed(Button::South)).unwrap();
    server.stop().await.expect("clean shutdown");
    let read = crate::util::read_with_python(&crate::util::the_recording_in(dir.path()));
    let marks = read["marks"].as_array().expect("marks");
    assert_eq!(marks.len(), 2, "two presses of X: {read}");
    assert!(marks.iter().all(|m| m["source"] == "the gamepad"), "{read}");
}
