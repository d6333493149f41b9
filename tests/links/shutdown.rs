//! Shutdown of a driving `serve` process, signalled as a user or systemd would (SIGTERM,
//! Ctrl-C), over a delaying or hung network: the robot's last command is a stop, the log
//! says how it was confirmed.

use super::*;

/// Drives a `serve` process whose robot side is `delay` away (each way, through the proxy)
/// and streams odometry or telemetry at 50 Hz, until the robot side has the command; then
/// signals it while the operator still drives. The process exits 0, the last word the robot
/// got is a stop, and the log says how the stop was confirmed. With `hung`, the proxy holds
/// every byte from just before the signal (a peer that never answers the close): the
/// shutdown still ends within its bound and the log says the stop may not have arrived.
async fn stopped_by_signal(kind: &str, delay: Duration, signal: &str, hung: bool) {
    let relay;
    let robot;
    let (serve, server_log) = if kind == "rosbridge" {
        relay = Relay::start(ros_robot()).await;
        let proxy = Proxy::start(relay.addr, delay).await;
        let (serve, server_log) = ServeProcess::logged(&format!("rosbridge://{}", proxy.addr));
        ((serve, proxy, relay.cmd_vel.clone()), server_log)
    } else {
        let (serve, server_log) = ServeProcess::logged("robot-ws");
        let proxy = Proxy::start(serve.addr, delay).await;
        robot = WsRobot::connect(proxy.addr, 50.0).await;
        ((serve, proxy, robot.cmds.clone()), server_log)
    };
    let (serve, proxy, log) = serve;
    let what = format!("{kind} {} ms SIG{signal}", delay.as_millis());
    let cmds = || log.lock().unwrap().clone();
    let mut c = Client::connect_addr(serve.addr).await;
    c.live_telemetry().await;
    c.take_control().await;
    let mut seq = 0;
    hold(&mut c, (0.25, 0.0), &mut seq, 5 * S, &what, |_| {
        cmds().last().is_some_and(|&(_, v, _)| v == 0.25)
    })
    .await;
    // The operator keeps driving, and reading (so the dashboard answers the server's close),
    // until the server closes the socket.
    let operator = tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_millis(50));
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    seq += 1;
                    let m = json!({"type": "cmd", "v": 0.25, "w": 0.0, "seq": seq});
                    let _ = c.ws.send(Message::Text(m.to_string().into())).await;
                }
                m = c.ws.next() => if !matches!(m, Some(Ok(_))) { break },
            }
        }
    });
    if hung {
        proxy.stall(true);
    }
    let signalled = Instant::now();
    let status = serve.signal(signal).await;
    let took = signalled.elapsed();
    let server_log = server_log.join().unwrap();
    operator.abort();
    assert!(status.success(), "{what}: {status}\n{server_log}");
    if hung {
        assert!(
            server_log.contains("the stop may not have arrived")
                && server_log.contains("did not close cleanly within 500 ms"),
            "{what}, hung peer: {server_log}"
        );
        assert!(
            took < 3 * S,
            "{what}, hung peer: exit {took:?} after the signal"
        );
        return;
    }
    let last = cmds().last().copied().unwrap();
    assert_eq!(
        (last.1, last.2),
        (0.0, 0.0),
        "{what}: the last command the robot got\n{server_log}"
    );
    let said = if kind == "rosbridge" {
        "the stop was delivered (the peer closed the link cleanly)"
    } else {
        "the stop was delivered (acknowledged by the robot)"
    };
    assert!(server_log.contains(said), "{what}: {server_log}");
    assert!(
        !server_log.contains("WARN"),
        "{what}: nothing to warn about: {server_log}"
    );
}

/// 50 SIGTERMs and 50 SIGINTs of a driving server, each through 10 and 50 ms each way
/// (half and half), two at a time: the robot's last command is a stop every time.
async fn signals_stop_the_robot_every_time(kind: &'static str) {
    let mut runs = Vec::new();
    for round in 0..50u64 {
        for signal in ["TERM", "INT"] {
            runs.push((
                Duration::from_millis(if round % 2 == 0 { 10 } else { 50 }),
                signal,
            ));
        }
    }
    for pair in runs.chunks(2) {
        let both = pair
            .iter()
            .map(|&(delay, signal)| stopped_by_signal(kind, delay, signal, false));
        futures_util::future::join_all(both).await;
    }
}

/// SIGTERM and Ctrl-C (SIGINT) of a driving server, 50 times each, over a delaying network:
/// the last command the ROS robot got is a stop, and the log says rosbridge closed cleanly.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_and_ctrl_c_of_a_driving_server_stop_a_ros_robot_50_times_each() {
    signals_stop_the_robot_every_time("rosbridge").await;
}

/// The same over robot-ws: the agent acknowledges the last stop (telemetry showing it).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_and_ctrl_c_of_a_driving_server_stop_a_robot_ws_robot_50_times_each() {
    signals_stop_the_robot_every_time("robot-ws").await;
}

/// A peer that never answers the close (every byte held from just before the signal):
/// the shutdown still ends within its bound, and the log warns that the stop may not have
/// arrived, for both links.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_peer_that_never_answers_the_close_bounds_the_shutdown_and_is_warned_about() {
    for kind in ["rosbridge", "robot-ws"] {
        stopped_by_signal(kind, Duration::from_millis(10), "TERM", true).await;
    }
}

/// The reference agent (`tracksight sim-robot`, 10 ms away) acknowledges the server's last
/// stop: a driving server's SIGTERM logs the stop as acknowledged, and the agent, left
/// without a server, stops and exits 0 on its own SIGTERM.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sim_robot_agent_acknowledges_the_servers_last_stop() {
    let (serve, server_log) = ServeProcess::logged("robot-ws");
    let proxy = Proxy::start(serve.addr, Duration::from_millis(10)).await;
    let mut agent = crate::util::process::sim_robot(proxy.addr, TOKEN);
    let mut c = Client::connect_addr(serve.addr).await;
    drives_off(&mut c).await;
    let reader = tokio::spawn(async move { while let Some(Ok(_)) = c.ws.next().await {} });
    assert!(serve.signal("TERM").await.success());
    let server_log = server_log.join().unwrap();
    reader.abort();
    assert!(
        server_log.contains("the stop was delivered (acknowledged by the robot)"),
        "{server_log}"
    );
    let pid = agent.id().to_string();
    assert!(std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let status = tokio::task::spawn_blocking(move || agent.wait())
        .await
        .unwrap()
        .unwrap();
    assert!(status.success(), "the agent's exit: {status}");
}
