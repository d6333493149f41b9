//! An operator under stress: link errors and pose jumps said, keys whatever has focus, danger now, who is in control.

use super::*;

/// A misconfigured ROS robot (its `/cmd_vel` is another type) is said on the dashboard in
/// plain words; a jump in a robot's reported pose is said too, and the banner goes when
/// the problem does.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_says_what_is_wrong_with_the_robot_link_and_when_the_pose_jumps() {
    let (_relay, server, _driver, c) = ros_dashboard(crate::util::rosbridge::RelayOptions {
        topic_types: Some([("/cmd_vel".to_string(), "sensor_msgs/Imu".to_string())].into()),
        robot: Some((2.0, 3.0)),
        ..Default::default()
    })
    .await;
    let said = wait_text(&c, "banner", "the link error", |t| {
        t.starts_with("Robot link problem:")
    })
    .await;
    assert!(
        said.contains("/cmd_vel has type sensor_msgs/Imu on the robot, not geometry_msgs/Twist"),
        "{said}"
    );
    wait_text(&c, "link-state", "the pill", |t| t.contains("link error")).await;
    let png = c.screenshot().await.unwrap();
    std::fs::write(artifacts().join("link-error.png"), &png).unwrap();
    c.close().await.unwrap();
    server.stop().await.unwrap();

    let (relay, server, _driver, c) = ros_robot_on_a_dashboard().await;
    relay.teleport(6.0, 3.0);
    let said = wait_text(&c, "banner", "the jump", |t| t.starts_with("Pose jump:")).await;
    assert!(said.contains("jumped 4.00 m"), "{said}");
    c.close().await.unwrap();
    server.stop().await.unwrap();
}

/// A ROS robot behind a rosbridge relay made with `options`, a server on the flat terrain
/// linked to it, and a dashboard open on that server.
async fn ros_dashboard(
    options: crate::util::rosbridge::RelayOptions,
) -> (
    crate::util::rosbridge::Relay,
    Server,
    Driver,
    fantoccini::Client,
) {
    let relay = crate::util::rosbridge::Relay::start(options).await;
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: format!("rosbridge://{}", relay.addr),
        no_gamepad: true,
        ..Default::default()
    })
    .await;
    let (driver, c) = browser().await;
    c.goto(&server.url("/")).await.unwrap();
    (relay, server, driver, c)
}

/// A ROS robot at (2, 3) on the flat terrain through a rosbridge relay, a server linked to
/// it, and a dashboard showing it live.
async fn ros_robot_on_a_dashboard() -> (
    crate::util::rosbridge::Relay,
    Server,
    Driver,
    fantoccini::Client,
) {
    let (relay, server, driver, c) = ros_dashboard(crate::util::rosbridge::RelayOptions {
        robot: Some((2.0, 3.0)),
        ..Default::default()
    })
    .await;
    wait_text(&c, "link-state", "a live robot", |t| t.contains("live")).await;
    (relay, server, driver, c)
}

/// An operator under stress (issue 17, first part): with the focus on a checkbox or the
/// speed slider, Esc still latches the e-stop, Space stops instead of toggling, the
/// arrows drive instead of moving the slider; the E-STOP stays in view at 1366 x 768 and
/// 768 x 1024; the server gone, the page says so within 1.5 s and what it means.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_reach_the_robot_whatever_has_focus_and_a_dead_server_is_said() {
    let d = Dashboard::open(flat()).await;
    d.take_control().await;
    let c = &d.c;
    let js = |s: &str| s.to_string();
    // Focus on the assist checkbox: Space must not toggle it, Esc must latch the e-stop.
    c.find(Locator::Id("assist"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    let checked = c
        .execute(
            &js("return document.getElementById('assist').checked"),
            vec![],
        )
        .await
        .unwrap();
    d.keys(
        keys()
            .then(KeyAction::Down { value: ' ' })
            .then(KeyAction::Up { value: ' ' }),
    )
    .await;
    let after = c
        .execute(
            &js("return document.getElementById('assist').checked"),
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(checked, after, "Space toggled the checkbox");
    d.keys(
        keys()
            .then(KeyAction::Down { value: '\u{E00C}' })
            .then(KeyAction::Up { value: '\u{E00C}' }),
    )
    .await;
    wait_text(c, "estop", "the latch", |t| t.contains("LATCHED")).await;
    c.find(Locator::Id("estop-reset"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_text(c, "estop", "the latch reset", |t| !t.contains("LATCHED")).await;
    // The click above turned assist on: off again, so that the arrow below drives in
    // manual mode (in assist a loaded machine's late verdicts hold the robot, as they must).
    assist_off(c).await;
    // Focus on the speed slider: the up arrow drives, the slider keeps its value.
    c.execute(&js("document.getElementById('speed').focus()"), vec![])
        .await
        .unwrap();
    let speed = c
        .execute(&js("return document.getElementById('speed').value"), vec![])
        .await
        .unwrap();
    let x0 = metres(&wait_text(c, "pose-x", "a position", |t| metres(t).is_finite()).await);
    d.keys(
        keys()
            .then(KeyAction::Down { value: '\u{E013}' })
            .then(hold(1200))
            .then(KeyAction::Up { value: '\u{E013}' }),
    )
    .await;
    wait_text(c, "pose-x", "the robot driven by the arrow", |t| {
        metres(t) > x0 + 0.2
    })
    .await;
    let speed_after = c
        .execute(&js("return document.getElementById('speed').value"), vec![])
        .await
        .unwrap();
    assert_eq!(speed, speed_after, "the arrow moved the slider");
    // The E-STOP in view at laptop and tablet sizes, the side panel scrolled to its end.
    for (w, h) in [(1366u32, 768u32), (768, 1024)] {
        c.set_window_size(w, h).await.unwrap();
        let inside = c
            .execute(
                &js("document.getElementById('side-scroll').scrollTop = 1e6; const r = document.getElementById('estop').getBoundingClientRect(); return r.bottom <= innerHeight && r.top >= 0 && r.height >= 50 && r.right <= innerWidth;"),
                vec![],
            )
            .await
            .unwrap();
        assert_eq!(inside, true, "the E-STOP is out of view at {w} x {h}");
    }
    c.set_window_size(1366, 768).await.unwrap();
    // The server goes: within 1.5 s the page says so, greys the panels, and the E-STOP
    // says it cannot reach anything.
    let Dashboard { server, c, _driver } = d;
    server.stop().await.unwrap();
    let gone = Instant::now();
    let said = wait_text(&c, "banner", "the server unreachable", |t| {
        t.starts_with("Server unreachable")
    })
    .await;
    assert!(
        gone.elapsed() < Duration::from_millis(1500),
        "{:?}",
        gone.elapsed()
    );
    assert!(said.contains("watchdog"), "{said}");
    let offline = c
        .execute(
            &js("return document.getElementById('estop').dataset.offline"),
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(offline, "true");
    let png = c.screenshot().await.unwrap();
    std::fs::write(artifacts().join("server-unreachable.png"), &png).unwrap();
    c.close().await.unwrap();
}

/// A dangerous state now is said whatever is commanded (issue 17, first part): a robot
/// reared past its pitch limit, and a robot commanded but not moving for over a second.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_says_a_dangerous_state_now() {
    const TOKEN: &str = "danger-test-token";
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: "robot-ws".into(),
        token: Some(TOKEN.into()),
        no_gamepad: true,
        ..Default::default()
    })
    .await;
    let (pitch_tx, pitch_rx) = tokio::sync::watch::channel(-0.75f64);
    let _robot = crate::util::agent::Agent::connect(
        server.addr,
        TOKEN,
        Duration::from_millis(50),
        move |t| {
            let p = *pitch_rx.borrow();
            serde_json::json!({"type": "telemetry", "t": t, "pose": {"x": 3.0, "y": 3.0, "pitch": p, "yaw": 0.0}, "twist": {"v": 0.0, "w": 0.0}})
        },
    )
    .await;
    let (_driver, c) = browser().await;
    c.goto(&server.url("/")).await.unwrap();
    let said = wait_text(&c, "banner", "the tipped robot", |t| {
        t.starts_with("DANGER now")
    })
    .await;
    assert!(
        said.contains("pitch -43°") && said.contains("limit"),
        "{said}"
    );
    let png = c.screenshot().await.unwrap();
    std::fs::write(artifacts().join("danger-tipped.png"), &png).unwrap();
    // Level again, commanded forward, not moving (the robot's twist stays 0).
    pitch_tx.send_replace(0.0);
    c.find(Locator::Id("take-control"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_text(&c, "control-status", "control", |t| {
        t.contains("You are in control")
    })
    .await;
    // W held (a key event the page handles as a real one; WebDriver's own key actions
    // would block the session for the whole hold).
    c.execute(
        "window.dispatchEvent(new KeyboardEvent('keydown', {code: 'KeyW', key: 'w'}))",
        vec![],
    )
    .await
    .unwrap();
    let said = wait_text(&c, "banner", "commanded but not moving", |t| {
        t.contains("not moving")
    })
    .await;
    assert!(said.starts_with("DANGER now"), "{said}");
    c.execute(
        "window.dispatchEvent(new KeyboardEvent('keyup', {code: 'KeyW', key: 'w'}))",
        vec![],
    )
    .await
    .unwrap();
    wait_text(&c, "banner", "the warning gone once not commanded", |t| {
        !t.contains("not moving")
    })
    .await;
    c.close().await.unwrap();
    server.stop().await.unwrap();
}

/// The server's own gamepad in control is named as such to a watching dashboard (it is
/// client 0 on the wire, not a dashboard).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_watching_dashboard_names_the_gamepad_in_control() {
    use tracksight::input::gamepad::ScriptedPad;
    use tracksight::input::mapping::{Button, PadEvent};
    let (pad, events, _rumble) = ScriptedPad::new();
    let server = Server::start_with_pad(
        tracksight::config::ServeArgs {
            terrain: Some("flat".into()),
            ..Default::default()
        },
        Box::new(pad),
    )
    .await;
    let d = Dashboard::on(server).await;
    events.send(PadEvent::Connected).unwrap();
    events.send(PadEvent::Pressed(Button::Start)).unwrap();
    wait_text(&d.c, "control-status", "the gamepad named", |t| {
        t.starts_with("Watching: the gamepad is in control")
    })
    .await;
    d.close().await;
}

/// A watcher is not offered what it cannot use, and the latch says who pressed it: with
/// another client in control, Take control becomes Ask for control and Reset e-stop is not
/// shown; the banner names who latched the e-stop and who may reset it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_watcher_is_offered_only_what_it_can_use_and_the_latch_names_who_pressed_it() {
    let d = Dashboard::open(flat()).await;
    let c = &d.c;
    let mut op = crate::util::Client::connect(&d.server).await;
    op.send(serde_json::json!({"type": "take_control"})).await;
    let granted = op
        .wait_for(Duration::from_secs(2), "control granted", |v| {
            v["type"] == "control" && v["you"] == true
        })
        .await;
    let id = granted["controller"].as_u64().unwrap();
    wait_text(c, "control-status", "another client in control", |t| {
        t.starts_with(&format!("Watching: client {id} is in control"))
    })
    .await;
    let take = c.find(Locator::Id("take-control")).await.unwrap();
    // While another holds control, the button asks for it instead of failing.
    assert_eq!(take.text().await.unwrap(), "Ask for control");
    op.send(serde_json::json!({"type": "estop"})).await;
    let banner = wait_text(c, "banner", "the latch named", |t| {
        t.contains(&format!("E-stop latched by client {id}"))
    })
    .await;
    assert!(
        banner.contains(&format!("until client {id} resets it")),
        "{banner}"
    );
    let reset = c.find(Locator::Id("estop-reset")).await.unwrap();
    assert!(
        !reset.is_displayed().await.unwrap(),
        "Reset e-stop for a watcher"
    );
    // The controller resets it; then the watcher presses E-STOP itself.
    op.send(serde_json::json!({"type": "estop_reset"})).await;
    wait_text(c, "banner", "the latch cleared", |t| {
        !t.contains("E-stop latched")
    })
    .await;
    click_id(c, "estop").await;
    wait_text(c, "banner", "the latch named as ours", |t| {
        t.contains("E-stop latched by you")
    })
    .await;
    assert!(
        !reset.is_displayed().await.unwrap(),
        "only the controller resets it"
    );
    // Control released: nobody holds it, and this loopback page may reset.
    op.send(serde_json::json!({"type": "release_control"}))
        .await;
    wait_text(c, "control-status", "nobody in control", |t| {
        t.contains("nobody is in control")
    })
    .await;
    assert!(take.is_enabled().await.unwrap());
    assert!(reset.is_displayed().await.unwrap());
    d.close().await;
}

/// Old data is never shown as current: when the robot's odometry stops (the link up, the
/// measurements gone), the Motion and Attitude cards grey and say how old their data is;
/// when it comes back, they are live again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cards_with_old_robot_data_grey_and_say_how_old() {
    let (relay, server, _driver, c) = ros_robot_on_a_dashboard().await;
    let look = r#"const m = document.getElementById("motion-card");
                  return [m.dataset.stale, m.querySelector(".card-h").dataset.age || "",
                          document.getElementById("attitude-card").dataset.stale];"#;
    let until = |want_stale: bool| {
        let c = c.clone();
        async move {
            let deadline = Instant::now() + Duration::from_secs(5);
            loop {
                let v = c.execute(look, vec![]).await.unwrap();
                if v[0].as_str() == Some(if want_stale { "true" } else { "false" }) {
                    return v;
                }
                assert!(
                    Instant::now() < deadline,
                    "cards never went stale={want_stale}: {v}"
                );
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
    };
    let live = until(false).await;
    assert_eq!(live[2], "false", "{live}");
    relay.odom(false);
    let old = until(true).await;
    let age = old[1].as_str().unwrap().to_string();
    assert!(
        age.starts_with("robot data ") && age.ends_with(" s old"),
        "{age}"
    );
    assert_eq!(old[2], "true", "the Attitude card too: {old}");
    let png = c.screenshot().await.unwrap();
    std::fs::write(artifacts().join("stale-cards.png"), &png).unwrap();
    relay.odom(true);
    until(false).await;
    c.close().await.unwrap();
    server.stop().await.unwrap();
}

/// Names: an operator's name is shown to everyone while it drives or latched the e-stop,
/// and the browser remembers the name its operator gave.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn operators_are_named_to_everyone() {
    let d = Dashboard::open(flat()).await;
    let c = &d.c;
    let mut op = crate::util::Client::connect(&d.server).await;
    op.send(serde_json::json!({"type": "name", "name": "Alice"}))
        .await;
    op.take_control().await;
    wait_text(c, "control-status", "Alice named", |t| {
        t.starts_with("Watching: Alice is in control")
    })
    .await;
    op.send(serde_json::json!({"type": "estop"})).await;
    let banner = wait_text(c, "banner", "the latch named", |t| {
        t.contains("E-stop latched by Alice")
    })
    .await;
    assert!(banner.contains("until Alice resets it"), "{banner}");
    op.send(serde_json::json!({"type": "estop_reset"})).await;
    // A name that is not one is refused in plain words.
    op.send(serde_json::json!({"type": "name", "name": "  "}))
        .await;
    op.error("bad_field").await;
    op.send(serde_json::json!({"type": "release_control"}))
        .await;
    // This page's operator gives a name and takes control: the other client sees it.
    let input = c.find(Locator::Id("operator-name")).await.unwrap();
    input.send_keys("Bob\u{E004}").await.unwrap();
    wait_text(c, "control-status", "nobody in control", |t| {
        t.contains("nobody is in control")
    })
    .await;
    d.take_control().await;
    op.wait_for(Duration::from_secs(2), "Bob in control", |v| {
        v["type"] == "control" && v["controller_name"] == "Bob"
    })
    .await;
    // The browser remembers it.
    c.refresh().await.unwrap();
    let kept = c
        .execute(
            "return document.getElementById('operator-name').value",
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(kept, "Bob");
    d.close().await;
}

/// A watcher asks for control; the controller refuses, then hands over: the page becomes
/// the controller, and the other client is told who has it now.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_watcher_asks_for_control_and_is_refused_then_handed_it() {
    let d = Dashboard::open(flat()).await;
    let c = &d.c;
    let mut op = crate::util::Client::connect(&d.server).await;
    op.send(serde_json::json!({"type": "name", "name": "Alice"}))
        .await;
    op.take_control().await;
    wait_text(c, "take-control", "the ask button", |t| {
        t == "Ask for control"
    })
    .await;
    let page_id = c
        .execute("return window.tracksight.state.clientId", vec![])
        .await
        .unwrap();
    let ask = || async {
        click_id(c, "take-control").await;
        wait_text(c, "control-status", "the asking said", |t| {
            t.starts_with("Asked for control: waiting for Alice")
        })
        .await;
    };
    ask().await;
    let asked = op
        .wait_for(Duration::from_secs(2), "the request", |v| {
            v["type"] == "control" && v["request_from"] == page_id
        })
        .await;
    assert_eq!(asked["controller_name"], "Alice", "{asked}");
    op.send(serde_json::json!({"type": "answer_control", "accept": false}))
        .await;
    wait_text(c, "control-hint", "the refusal said", |t| {
        t.contains("refused")
    })
    .await;
    wait_text(c, "take-control", "asking again possible", |t| {
        t == "Ask for control"
    })
    .await;
    ask().await;
    op.send(serde_json::json!({"type": "answer_control", "accept": true}))
        .await;
    wait_text(c, "control-status", "control handed over", |t| {
        t.starts_with("You are in control")
    })
    .await;
    op.wait_for(Duration::from_secs(2), "the handover", |v| {
        v["type"] == "control" && v["controller"] == page_id && v["you"] == false
    })
    .await;
    // Now the page is asked: it sees who asks (in the top bar), and its Give control button
    // passes control.
    op.send(serde_json::json!({"type": "request_control"}))
        .await;
    wait_text(c, "handover-text", "the request shown", |t| {
        t == "Alice asks for control"
    })
    .await;
    click_id(c, "handover-give").await;
    op.wait_for(Duration::from_secs(2), "control back", |v| {
        v["type"] == "control" && v["you"] == true
    })
    .await;
    d.close().await;
}

/// Clicks the assist box (assist on: off) and waits until the server says assist is off.
async fn assist_off(c: &fantoccini::Client) {
    c.find(Locator::Id("assist"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let on = "return !document.getElementById('assist-state').hidden";
    while c.execute(on, vec![]).await.unwrap() == serde_json::json!(true) {
        assert!(Instant::now() < deadline, "assist never went off");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The robot's own e-stop (`--ros-robot-estop-topic /bumper`, a ROS robot's bumper through
/// the relay): while it is set the dashboard says "ROBOT E-STOP (robot side)" in its banner,
/// the Drive card's source says so and the robot is sent stops; when it clears, the banner
/// goes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_robots_own_estop_is_said_on_the_dashboard() {
    let relay = crate::util::rosbridge::Relay::start(crate::util::rosbridge::RelayOptions {
        robot: Some((2.0, 3.0)),
        ..Default::default()
    })
    .await;
    let d = Dashboard::open(tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: format!("rosbridge://{}", relay.addr),
        ros_robot_estop_topic: Some("/bumper".into()),
        no_gamepad: true,
        ..Default::default()
    })
    .await;
    d.take_control().await;
    // The bumper node publishes at 10 Hz, as a robot's does.
    let pressed = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let (r, p) = (std::sync::Arc::new(relay), pressed.clone());
    let bumper = {
        let r = r.clone();
        tokio::spawn(async move {
            loop {
                let on = p.load(std::sync::atomic::Ordering::SeqCst);
                r.publish("/bumper", &serde_json::json!({"data": on}));
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        })
    };
    let said = wait_text(&d.c, "banner", "the robot's e-stop", |t| {
        t.starts_with("ROBOT E-STOP (robot side)")
    })
    .await;
    assert!(
        said.contains("tracksight sends stops until it clears"),
        "{said}"
    );
    d.screenshot("robot-estop.png").await;
    let mut viewer = crate::util::Client::connect(&d.server).await;
    let t = viewer.telemetry().await;
    assert_eq!(
        (&t["robot_estop"], &t["cmd_source"], &t["cmd"]["v"]),
        (
            &serde_json::json!(true),
            &serde_json::json!("robot_estop"),
            &serde_json::json!(0.0)
        ),
        "{t}"
    );
    pressed.store(false, std::sync::atomic::Ordering::SeqCst);
    wait_text(&d.c, "banner", "the banner gone", |t| {
        !t.starts_with("ROBOT E-STOP")
    })
    .await;
    bumper.abort();
    d.close().await;
}
