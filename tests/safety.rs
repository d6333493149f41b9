//! Safety and security under faults (issue 15), tested as a safety reviewer would: a frozen
//! operator (a client that stops reading and answering, as a SIGSTOPped browser or a
//! half-open network does), guessed tokens, watchers pressing what they may not, floods,
//! absurd numbers, two robots at once.

use crate::util::{get, post, Client, Server};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

const S: Duration = Duration::from_secs(1);
const TOKEN: &str = "safety-test-token";

fn flat() -> tracksight::config::ServeArgs {
    tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        no_gamepad: true,
        ..Default::default()
    }
}

/// An operator in auto mode whose dashboard freezes: the robot stops within 1.5 s and
/// waits; control is free within 7 s, everyone is told why, and another operator takes over.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_operator_in_auto_stops_the_robot_and_frees_control() {
    let server = Server::start(flat()).await;
    let mut a = Client::connect(&server).await;
    let mut b = Client::connect(&server).await;
    let t0 = a.live_telemetry().await;
    a.take_control().await;
    let (x, y) = (
        t0["pose"]["x"].as_f64().unwrap(),
        t0["pose"]["y"].as_f64().unwrap(),
    );
    a.send(json!({"type": "goal", "x": (x + 2.0).min(5.5), "y": y}))
        .await;
    // The watcher sees the robot drive itself.
    b.wait_for(10 * S, "auto driving", |v| {
        v["type"] == "telemetry"
            && v["cmd_source"] == "auto"
            && v["twist"]["v"].as_f64().unwrap() > 0.05
    })
    .await;
    // `a` freezes: it neither reads nor sends from here on (its socket stays open).
    let frozen = Instant::now();
    let stopped = b
        .wait_for(3 * S, "the robot stopped", |v| {
            v["type"] == "telemetry" && v["cmd_source"] == "unsupervised"
        })
        .await;
    let stop_after = frozen.elapsed();
    assert!(stop_after < Duration::from_millis(1500), "{stop_after:?}");
    assert_eq!(stopped["cmd"]["v"], 0.0, "{stopped}");
    assert_eq!(stopped["mode"], "auto", "it waits in auto: {stopped}");
    let freed = b
        .wait_for(8 * S, "control free", |v| {
            v["type"] == "control" && v["controller"].is_null()
        })
        .await;
    let free_after = frozen.elapsed();
    assert!(free_after < 7 * S, "{free_after:?}");
    assert!(
        freed["reason"]
            .as_str()
            .is_some_and(|r| r.contains("stopped answering")),
        "everyone is told why: {freed}"
    );
    b.take_control().await;
    eprintln!("frozen operator in auto: robot stopped after {stop_after:?}, control free after {free_after:?}");
    drop(a);
    server.stop().await.unwrap();
}

/// The same with a real frozen process: an operator client in Node (its WebSocket answers
/// pings by itself, as a browser's does) stopped with SIGSTOP while auto mode drives.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sigstopped_operator_process_in_auto_stops_the_robot_and_frees_control() {
    use std::io::BufRead;
    let server = Server::start(flat()).await;
    let mut b = Client::connect(&server).await;
    let t0 = b.live_telemetry().await;
    let (x, y) = (
        t0["pose"]["x"].as_f64().unwrap(),
        t0["pose"]["y"].as_f64().unwrap(),
    );
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers/operator.mjs");
    let mut node = std::process::Command::new("node")
        .args(["--no-warnings", "--experimental-websocket", script])
        .arg(format!("ws://{}/ws", server.addr))
        .args([format!("{}", (x + 2.0).min(5.5)), format!("{y}")])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("node runs (Node.js is on the machine)");
    let out = node.stdout.take().unwrap();
    let line = tokio::task::spawn_blocking(move || {
        std::io::BufReader::new(out)
            .lines()
            .next()
            .map(|l| l.unwrap())
    });
    let line = tokio::time::timeout(15 * S, line)
        .await
        .expect("the operator drives")
        .unwrap();
    assert_eq!(line.as_deref(), Some("driving"));
    let pid = node.id().to_string();
    assert!(std::process::Command::new("kill")
        .args(["-STOP", &pid])
        .status()
        .unwrap()
        .success());
    let frozen = Instant::now();
    b.wait_for(3 * S, "the robot stopped", |v| {
        v["type"] == "telemetry" && v["cmd_source"] == "unsupervised"
    })
    .await;
    let stop_after = frozen.elapsed();
    let freed = b
        .wait_for(8 * S, "control free", |v| {
            v["type"] == "control" && v["controller"].is_null()
        })
        .await;
    let free_after = frozen.elapsed();
    let _ = std::process::Command::new("kill")
        .args(["-KILL", &pid])
        .status();
    let _ = node.wait();
    assert!(stop_after < Duration::from_millis(1500), "{stop_after:?}");
    assert!(free_after < 7 * S, "{free_after:?}");
    assert!(
        freed["reason"]
            .as_str()
            .is_some_and(|r| r.contains("stopped answering")),
        "{freed}"
    );
    eprintln!("SIGSTOPped operator in auto: robot stopped after {stop_after:?}, control free after {free_after:?}");
    server.stop().await.unwrap();
}

/// In manual mode the deadman stops the robot, and a frozen operator no longer holds
/// control for ever.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frozen_operator_in_manual_does_not_hold_control_for_ever() {
    let server = Server::start(flat()).await;
    let mut a = Client::connect(&server).await;
    let mut b = Client::connect(&server).await;
    a.live_telemetry().await;
    a.take_control().await;
    a.send(json!({"type": "cmd", "v": 0.2, "w": 0.0, "seq": 1}))
        .await;
    let frozen = Instant::now();
    b.send(json!({"type": "take_control"})).await;
    b.error("control_held").await;
    b.wait_for(8 * S, "control free", |v| {
        v["type"] == "control" && v["controller"].is_null()
    })
    .await;
    assert!(frozen.elapsed() < 7 * S, "{:?}", frozen.elapsed());
    b.take_control().await;
    drop(a);
    server.stop().await.unwrap();
}

/// A watcher cannot clear the e-stop latch when nobody is in control (not even a tokenless
/// viewer under `--viewers-without-token`); with the token it can.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_watcher_without_the_token_cannot_reset_the_estop() {
    let server = Server::start(tracksight::config::ServeArgs {
        token: Some(TOKEN.into()),
        token_on_loopback: true,
        viewers_without_token: true,
        ..flat()
    })
    .await;
    let mut w = Client::connect(&server).await;
    w.wait_for(S, "hello", |v| v["type"] == "hello").await;
    // Anyone may stop the robot.
    w.send(json!({"type": "estop"})).await;
    w.wait_for(S, "latched", |v| {
        v["type"] == "control" && v["estop"] == true
    })
    .await;
    w.send(json!({"type": "estop_reset"})).await;
    w.error("unauthorized").await;
    w.send(json!({"type": "estop_reset", "token": "a-guess"}))
        .await;
    w.error("unauthorized").await;
    let st = w.telemetry().await;
    assert_eq!(st["estop"], true, "still latched: {st}");
    w.send(json!({"type": "estop_reset", "token": TOKEN})).await;
    w.wait_for(S, "reset", |v| {
        v["type"] == "control" && v["estop"] == false
    })
    .await;
    server.stop().await.unwrap();
}

/// A watcher whose wrong tokens are being slowed still gets its e-stop through at once:
/// a refusal waits on its own, never in front of the session's next message.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_estop_is_never_held_up_behind_a_slowed_guess() {
    let server = Server::start(tracksight::config::ServeArgs {
        token: Some(TOKEN.into()),
        token_on_loopback: true,
        viewers_without_token: true,
        ..flat()
    })
    .await;
    let mut w = Client::connect(&server).await;
    w.wait_for(S, "hello", |v| v["type"] == "hello").await;
    for k in 0..8 {
        w.send(json!({"type": "take_control", "token": format!("guess-{k}")}))
            .await;
    }
    let pressed = Instant::now();
    w.send(json!({"type": "estop"})).await;
    w.wait_for(2 * S, "latched", |v| {
        v["type"] == "control" && v["estop"] == true
    })
    .await;
    assert!(
        pressed.elapsed() < Duration::from_millis(300),
        "the e-stop waited {:?}",
        pressed.elapsed()
    );
    server.stop().await.unwrap();
}

/// `/api/predict` needs the token where control does, refuses absurd input, and a flood
/// of requests is bounded: some are turned away, the server keeps answering.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn predict_needs_the_token_refuses_absurd_input_and_bounds_a_flood() {
    let server = Server::start(tracksight::config::ServeArgs {
        token: Some(TOKEN.into()),
        token_on_loopback: true,
        ..flat()
    })
    .await;
    let body = json!({"pose": {"x": 3.0, "y": 3.0, "yaw": 0.0}, "cmd": {"v": 0.3, "w": 0.0}, "horizon": 1.0}).to_string();
    let (status, reply) = post(server.addr, "/api/predict", &body).await;
    assert_eq!(status, 401, "{reply}");
    let path = format!("/api/predict?token={TOKEN}");
    let (status, reply) = post(server.addr, &path, &body).await;
    assert_eq!(status, 200, "{reply}");
    for (bad, what) in [
        (
            json!({"pose": {"x": 3.0, "y": 3.0, "yaw": 1e308}, "cmd": {"v": 0.3, "w": 0.0}}),
            "pose.yaw",
        ),
        (
            json!({"pose": {"x": 3.0, "y": 3.0, "yaw": 0.0}, "cmd": {"v": 1e308, "w": 0.0}}),
            "more than 10 times",
        ),
        (
            json!({"pose": {"x": 3.0, "y": 3.0, "yaw": 0.0}, "cmd": {"v": 0.3, "w": 0.0}, "horizon": 600}),
            "horizon",
        ),
    ] {
        let (status, reply) = post(server.addr, &path, &bad.to_string()).await;
        assert_eq!(status, 400, "{reply}");
        assert!(reply.contains(what), "{reply}");
    }
    // 8 clients flood it for 3 s.
    let until = Instant::now() + 3 * S;
    let mut floods = Vec::new();
    for _ in 0..8 {
        let (addr, path, body) = (server.addr, path.clone(), body.clone());
        floods.push(tokio::spawn(async move {
            let (mut ok, mut busy) = (0u32, 0u32);
            while Instant::now() < until {
                match post(addr, &path, &body).await.0 {
                    200 => ok += 1,
                    503 => busy += 1,
                    other => panic!("status {other}"),
                }
            }
            (ok, busy)
        }));
    }
    // Meanwhile an operator drives: the server answers others at once and the live
    // predictor keeps its rate (about 10 a second).
    let mut c = Client::connect_to(&server, &format!("/ws?token={TOKEN}"))
        .await
        .unwrap();
    c.live_telemetry().await;
    c.send(json!({"type": "take_control", "token": TOKEN}))
        .await;
    let mut live = 0;
    let mut slowest = Duration::ZERO;
    let mut seq = 0;
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    while Instant::now() < until {
        tokio::select! {
            _ = tick.tick() => {
                seq += 1;
                c.send(json!({"type": "cmd", "v": 0.1, "w": 0.0, "seq": seq})).await;
                let asked = Instant::now();
                let (status, _) = get(server.addr, &format!("/api/robot?token={TOKEN}")).await;
                assert_eq!(status, 200);
                slowest = slowest.max(asked.elapsed());
            }
            m = c.next_or_close(S) => {
                if m.expect("open")["type"] == "prediction" {
                    live += 1;
                }
            }
        }
    }
    let (mut ok, mut busy) = (0, 0);
    for f in floods {
        let (o, b) = f.await.unwrap();
        ok += o;
        busy += b;
    }
    assert!(ok > 0, "served {ok}, turned away {busy}");
    assert!(slowest < Duration::from_millis(500), "{slowest:?}");
    assert!(live >= 15, "{live} live predictions in 3 s of flood");
    eprintln!(
        "predict flood: {ok} served, {busy} turned away in 3 s; slowest other request {slowest:?}; {live} live predictions"
    );
    server.stop().await.unwrap();
}

/// Commands far outside the robot's limits are refused with a reason, not clamped; text
/// that is not UTF-8 closes the socket with 1007.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn absurd_commands_are_refused_and_bad_utf8_closes_with_1007() {
    let server = Server::start(flat()).await;
    let mut c = Client::connect(&server).await;
    c.live_telemetry().await;
    c.take_control().await;
    c.send(json!({"type": "cmd", "v": 1e308, "w": 0.0, "seq": 1}))
        .await;
    let e = c.error("bad_field").await;
    assert!(
        e["message"]
            .as_str()
            .unwrap()
            .contains("more than 10 times"),
        "{e}"
    );
    let st = c.telemetry().await;
    assert_eq!(st["cmd"]["v"], 0.0, "nothing moved: {st}");
    use tokio_tungstenite::tungstenite::protocol::frame::{coding::Data, coding::OpCode, Frame};
    let frame = Frame::message(vec![0x7b, 0xff, 0xfe, 0x7d], OpCode::Data(Data::Text), true);
    c.ws.send(Message::Frame(frame)).await.unwrap();
    let deadline = Instant::now() + 2 * S;
    let code = loop {
        match c.next_or_close(2 * S).await {
            Err(code) => break code,
            Ok(_) => assert!(Instant::now() < deadline, "no close"),
        }
    };
    assert_eq!(code, Some(1007));
    server.stop().await.unwrap();
}

fn robot_ws() -> tracksight::config::ServeArgs {
    tracksight::config::ServeArgs {
        bridge: "robot-ws".into(),
        token: Some(TOKEN.into()),
        ..flat()
    }
}

/// Two robots connecting at the same moment: exactly one is accepted, every time.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_robots_at_once_one_is_accepted() {
    let server = Server::start(robot_ws()).await;
    let url = format!("ws://{}/robot?token={TOKEN}", server.addr);
    for round in 0..10 {
        let (a, b) = tokio::join!(
            tokio_tungstenite::connect_async(url.clone()),
            tokio_tungstenite::connect_async(url.clone())
        );
        let accepted = [a.is_ok(), b.is_ok()].iter().filter(|&&ok| ok).count();
        assert_eq!(accepted, 1, "round {round}");
        let refused = match (a, b) {
            (Err(e), Ok(_)) | (Ok(_), Err(e)) => e,
            _ => unreachable!(),
        };
        assert!(refused.to_string().contains("409"), "{refused}");
        // The link is free again once the robot is gone.
        let mut c = Client::connect(&server).await;
        c.wait_for(2 * S, "the robot gone", |v| {
            v["type"] == "telemetry" && v["link"] == "lost"
        })
        .await;
    }
    server.stop().await.unwrap();
}

/// Telemetry that is not physical (a speed of 1e300, a pose 1 km off the map) is refused
/// with an error to the robot and shown on the dashboard, never as the robot's state.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn implausible_robot_telemetry_is_refused_and_flagged() {
    let server = Server::start(robot_ws()).await;
    let (mut robot, _) =
        tokio_tungstenite::connect_async(format!("ws://{}/robot?token={TOKEN}", server.addr))
            .await
            .unwrap();
    let mut c = Client::connect(&server).await;
    let tel = |t: f64, x: f64, v: f64| {
        Message::Text(
            json!({"type": "telemetry", "t": t, "pose": {"x": x, "y": 1.0, "yaw": 0.0}, "twist": {"v": v, "w": 0.0}})
                .to_string()
                .into(),
        )
    };
    robot.send(tel(0.1, 1.0, 0.0)).await.unwrap();
    c.live_telemetry().await;
    for (k, (x, v, what)) in [(1.0, 1e300, "not physical"), (1000.0, 0.0, "off the map")]
        .into_iter()
        .enumerate()
    {
        robot.send(tel(0.2 + k as f64 * 0.1, x, v)).await.unwrap();
        let reply = loop {
            let m = tokio::time::timeout(2 * S, robot.next())
                .await
                .unwrap()
                .unwrap()
                .unwrap();
            if let Message::Text(t) = m {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["type"] == "error" {
                    break v;
                }
                if v["type"] == "ping" {
                    let pong = json!({"type": "pong", "id": v["id"]}).to_string();
                    robot.send(Message::Text(pong.into())).await.unwrap();
                }
            }
        };
        assert_eq!(reply["code"], "bad_field", "{reply}");
        assert!(reply["message"].as_str().unwrap().contains(what), "{reply}");
        let flagged = c
            .wait_for(2 * S, "the refusal on the dashboard", |v| {
                v["type"] == "telemetry"
                    && v["link_error"].as_str().is_some_and(|e| e.contains(what))
            })
            .await;
        assert_eq!(
            flagged["pose"]["x"], 1.0,
            "the state is the last plausible one: {flagged}"
        );
    }
    // Junk that merely starts like a JPEG is not a camera frame.
    let junk: Vec<u8> = [0xFF, 0xD8, 0xFF, 0xE0]
        .into_iter()
        .chain(0..200u8)
        .collect();
    robot.send(Message::Binary(junk.into())).await.unwrap();
    let reply = loop {
        let m = tokio::time::timeout(2 * S, robot.next())
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        if let Message::Text(t) = m {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["type"] == "error" {
                break v;
            }
        }
    };
    assert_eq!(reply["code"], "bad_frame", "{reply}");
    let (status, _) = get(server.addr, "/api/camera.jpg").await;
    assert_eq!(status, 404, "no frame was taken");
    server.stop().await.unwrap();
}

/// A terrain patch is what a robot senses: a 2 x 2 patch of 100 m cells (a rewrite of the
/// whole map) is refused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_terrain_patch_is_bounded_in_extent_and_resolution() {
    let server = Server::start(flat()).await;
    let huge =
        json!({"origin": [0.0, 0.0], "resolution": 100.0, "heights": [[0.0, 0.0], [0.0, 0.0]]});
    let (status, reply) = post(server.addr, "/api/terrain/patch", &huge.to_string()).await;
    assert_eq!(status, 400, "{reply}");
    assert!(reply.contains("resolution 100"), "{reply}");
    let fine =
        json!({"origin": [1.0, 1.0], "resolution": 0.1, "heights": [[0.0, 0.0], [0.0, 0.05]]});
    let (status, reply) = post(server.addr, "/api/terrain/patch", &fine.to_string()).await;
    assert_eq!(status, 200, "{reply}");
    server.stop().await.unwrap();
}

/// 300 idle connections from one address: past the per-address cap they are closed at
/// once, a dashboard and a health check from another address still get in, and the idle
/// ones are closed after the idle time.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_connections_past_the_cap_are_refused_and_health_still_answers() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let server = Server::start(flat()).await;
    let params = tracksight::api::door::DoorParams::default();
    let opened = Instant::now();
    let mut idle = Vec::new();
    for _ in 0..300 {
        idle.push(tokio::net::TcpStream::connect(server.addr).await.unwrap());
    }
    // The server closes what is past the cap at once: a read sees the end.
    let mut kept = Vec::new();
    for mut s in idle {
        let mut b = [0u8; 1];
        match tokio::time::timeout(Duration::from_millis(20), s.read(&mut b)).await {
            Ok(Ok(0)) => {}
            _ => kept.push(s),
        }
    }
    assert_eq!(
        kept.len(),
        params.max_per_address,
        "the rest closed at once"
    );
    // Another address (127.0.0.2 is loopback too) still gets a health check and a dashboard.
    let from = |ip: [u8; 4]| async move {
        let sock = tokio::net::TcpSocket::new_v4().unwrap();
        sock.bind(std::net::SocketAddr::from((ip, 0))).unwrap();
        sock.connect(server.addr).await.unwrap()
    };
    let mut h = from([127, 0, 0, 2]).await;
    h.write_all(b"GET /api/health HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let mut reply = String::new();
    tokio::time::timeout(2 * S, h.read_to_string(&mut reply))
        .await
        .unwrap()
        .unwrap();
    assert!(reply.starts_with("HTTP/1.1 200"), "{reply}");
    // The idle ones go after the idle time (counted from their accept, after `opened`).
    let mut b = [0u8; 1];
    let r = tokio::time::timeout(params.idle + 3 * S, kept[0].read(&mut b)).await;
    assert!(
        matches!(r, Ok(Ok(0)) | Ok(Err(_))),
        "closed when idle: {r:?}"
    );
    assert!(
        opened.elapsed() >= params.idle,
        "not before the idle time: {:?}",
        opened.elapsed()
    );
    // And the address is welcome again.
    let (status, _) = get(server.addr, "/api/health").await;
    assert_eq!(status, 200);
    server.stop().await.unwrap();
}

/// 200,000 bad frames from a client that does not read its replies: answered, the log
/// bounded (a line per 10 s with a count, not a line per frame). The token given with
/// `--token` is never printed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_bad_frames_writes_a_bounded_log() {
    use crate::util::process::{ServeProcess, TOKEN as GIVEN};
    let (serve, log) = ServeProcess::logged("sim");
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{}/ws", serve.addr))
        .await
        .unwrap();
    let started = Instant::now();
    for k in 0..200_000u32 {
        ws.feed(Message::Text(format!("not json {k}").into()))
            .await
            .unwrap();
        if k % 1000 == 999 {
            ws.flush().await.unwrap();
        }
    }
    // Then an e-stop: when a watcher sees it latch, every frame before it was handled.
    ws.send(Message::Text(json!({"type": "estop"}).to_string().into()))
        .await
        .unwrap();
    let mut watcher = Client::connect_addr(serve.addr).await;
    watcher
        .wait_for(60 * S, "the e-stop after the flood", |v| {
            v["type"] == "control" && v["estop"] == true
        })
        .await;
    let sent_in = started.elapsed();
    // The server is still there for others.
    let (status, _) = get(serve.addr, "/api/health").await;
    assert_eq!(status, 200);
    let printed = serve.stdout.lock().unwrap().clone();
    assert!(serve.signal("TERM").await.success());
    let log = log.join().unwrap();
    let lines = log.lines().count();
    assert!(
        lines < 100,
        "{lines} log lines for 200,000 bad frames:\n{log}"
    );
    assert!(
        !printed.contains(GIVEN) && !log.contains(GIVEN),
        "the token is not printed: {printed}"
    );
    eprintln!("200,000 bad frames handled in {sent_in:?}: {lines} log lines");
}

/// Wrong tokens on the camera and terrain-patch endpoints count as guesses like any other:
/// past five, answers slow down; the right token still gets in at once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn guesses_on_every_endpoint_are_counted() {
    let server = Server::start(tracksight::config::ServeArgs {
        token: Some(TOKEN.into()),
        token_on_loopback: true,
        ..flat()
    })
    .await;
    let mut waits = Vec::new();
    for k in 0..4 {
        let asked = Instant::now();
        let (status, _) = get(server.addr, &format!("/api/camera.jpg?token=guess{k}")).await;
        assert_eq!(status, 401);
        waits.push(asked.elapsed());
        let asked = Instant::now();
        let (status, _) = post(
            server.addr,
            &format!("/api/terrain/patch?token=guess{k}"),
            "{}",
        )
        .await;
        assert_eq!(status, 401);
        waits.push(asked.elapsed());
    }
    assert!(waits[0] < Duration::from_millis(200), "{waits:?}");
    assert!(
        *waits.last().unwrap() >= Duration::from_millis(500),
        "{waits:?}"
    );
    let asked = Instant::now();
    let (status, _) = get(server.addr, &format!("/api/camera.jpg?token={TOKEN}")).await;
    assert_eq!(status, 404, "let in (no frame yet)");
    assert!(asked.elapsed() < Duration::from_millis(200));
    server.stop().await.unwrap();
}
