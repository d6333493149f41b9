//! Driving from the dashboard: keyboard, browser gamepad, reconnecting, warnings, goals on the map.

use super::layout_stress::{audit_into, viewport, SIZES};
use super::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_drives_the_robot_with_the_keyboard() {
    let d = Dashboard::open(flat()).await;
    let c = &d.c;
    let x0 = metres(&wait_text(c, "pose-x", "a position", |t| metres(t).is_finite()).await);
    // Drive keys do nothing until this dashboard takes control.
    d.take_control().await;
    d.keys(
        keys()
            .then(KeyAction::Down { value: 'w' })
            .then(hold(1500))
            .then(KeyAction::Up { value: 'w' }),
    )
    .await;
    let x1 = metres(
        &wait_text(c, "pose-x", "the robot to move forward", |t| {
            metres(t) > x0 + 0.3
        })
        .await,
    );
    // Keys released: the robot stops.
    wait_text(c, "cmd-v", "a stop", |t| t.starts_with("0.00")).await;
    // The dashboard measured how long its commands took to reach the robot and come back.
    let echo = wait_text(c, "echo", "a command round trip", |t| {
        t.ends_with(" ms") && !t.contains('—')
    })
    .await;
    let echo_ms: f64 = echo
        .trim_start_matches("command → robot ")
        .trim_end_matches(" ms")
        .parse()
        .unwrap();
    assert!(echo_ms < 250.0, "{echo}");

    // The map drew the terrain and the robot: many distinct colours on the canvas.
    let colours = c
        .execute(
            r#"const c = document.getElementById('map'); const g = c.getContext('2d');
               const d = g.getImageData(0, 0, c.width, c.height).data; const s = new Set();
               for (let i = 0; i < d.length; i += 4 * 97) s.add(d[i] << 16 | d[i+1] << 8 | d[i+2]);
               return s.size;"#,
            vec![],
        )
        .await
        .unwrap();
    assert!(
        colours.as_u64().unwrap() > 12,
        "map looks empty: {colours} colours"
    );
    d.screenshot("dashboard-flat.png").await;
    eprintln!("drove from x {x0:.2} to {x1:.2}; screenshot in tests/artifacts/dashboard-flat.png");
    d.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_reconnects_when_the_server_restarts_and_says_so() {
    let d = Dashboard::open(flat()).await;
    // A trail to forget: a second of driving.
    d.take_control().await;
    d.keys(
        keys()
            .then(KeyAction::Down { value: 'w' })
            .then(hold(1000))
            .then(KeyAction::Up { value: 'w' }),
    )
    .await;
    let before =
        d.c.execute("return window.tracksight.map.trail.length;", vec![])
            .await
            .unwrap();
    assert!(before.as_u64().unwrap() >= 5, "a trail: {before}");
    // Where the drive ended: a point of the old trail the new session has no reason to
    // draw (its robot starts at rest, at the start).
    let old_end =
        d.c.execute(
            "const t = window.tracksight.map.trail; return t[t.length - 1].slice(0, 2);",
            vec![],
        )
        .await
        .unwrap();
    let Dashboard { server, c, _driver } = d;
    let addr = server.addr;
    server.stop().await.unwrap();
    wait_text(&c, "ws-state", "the outage", |t| t.contains("offline")).await;
    // A new server on the same port: the dashboard finds it by itself.
    let config = flat().check().unwrap();
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .expect("port is free again");
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(tracksight::app::run(config, listener, async move {
        let _ = rx.await;
    }));
    wait_text(&c, "ws-state", "a reconnection", |t| {
        t.contains("connected")
    })
    .await;
    wait_text(&c, "link-state", "a live robot", |t| t.contains("live")).await;
    // Another run of the server: said, and the old trail gone (issue 43, item 9).
    wait_text(&c, "banner", "the restart notice", |t| {
        t.starts_with("The server restarted: a new session")
    })
    .await;
    let trail = c
        .execute(
            "return window.tracksight.map.trail.map((p) => p.slice(0, 2));",
            vec![],
        )
        .await
        .unwrap();
    let trail = trail.as_array().unwrap();
    assert!(
        !trail.contains(&old_end),
        "the old trail is cleared: its end {old_end} is still in {trail:?}"
    );
    // The notice is read whole, uncovered, at a laptop's, a tablet's and a phone's size
    // (it stands for 8 s).
    let mut wrong = vec![];
    for (w, h) in SIZES {
        viewport(&c, w, h).await;
        wait_text(&c, "banner", "the restart notice at this size", |t| {
            t.starts_with("The server restarted")
        })
        .await;
        let picture = format!("restart-{w}x{h}.png");
        audit_into(
            &c,
            (w, h),
            "restart notice",
            &["#banner"],
            &picture,
            &mut wrong,
        )
        .await;
    }
    assert!(
        wrong.is_empty(),
        "the restart notice covered or clipped: {wrong:#?}"
    );
    c.close().await.unwrap();
    let _ = tx.send(());
    task.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_shows_the_default_site_with_its_materials() {
    let d = Dashboard::open(tracksight::config::ServeArgs::default()).await;
    let c = &d.c;
    let legend = wait_text(c, "legend", "the legend", |t| t.contains("disaster-site")).await;
    for m in [
        "asphalt",
        "vinyl",
        "artificial-turf",
        "grass-gravel",
        "obstacle",
    ] {
        assert!(legend.contains(m), "legend lacks {m}: {legend}");
    }
    wait_text(c, "material", "the ground under the robot", |t| {
        t.contains("asphalt")
    })
    .await;
    d.take_control().await;
    // Forward and a left turn, so the trail shows.
    let drive = keys()
        .then(KeyAction::Down { value: 'w' })
        .then(hold(1500))
        .then(KeyAction::Down { value: 'a' })
        .then(hold(1200))
        .then(KeyAction::Up { value: 'a' })
        .then(hold(800))
        .then(KeyAction::Up { value: 'w' });
    d.keys(drive).await;
    wait_text(c, "pose-y", "the turn to carry the robot north", |t| {
        metres(t) > 5.6
    })
    .await;
    d.screenshot("dashboard-disaster-site.png").await;
    d.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_warns_before_the_robot_hits_a_wall() {
    let _realtime = realtime().await;
    let args = facing_barrier(5.8);
    let d = Dashboard::open(args).await;
    let c = &d.c;
    wait_text(c, "pred-verdict", "a safe prediction at rest", |t| {
        t.starts_with("safe")
    })
    .await;
    d.take_control().await;
    // Zoom in on the robot so that the path and the marker are visible.
    for _ in 0..5 {
        c.find(Locator::Id("zoom-in"))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
    }
    keep_history(c, "alert").await;
    keep_history(c, "pred-verdict").await;
    d.keys(keys().then(KeyAction::Down { value: 'w' }).then(hold(900)))
        .await;
    // How long the drive takes is the machine's business; what the page said before the
    // contact is the test's (checked on the alert's history below).
    let first = wait_text_for(c, "alert", "the warning", Duration::from_secs(40), |t| {
        t.contains("COLLISION") || t.contains("IN CONTACT")
    })
    .await;
    if first.contains("COLLISION") {
        d.screenshot("dashboard-warning.png").await;
    }
    // Driving on into the barrier: once the hull touches it, the alert says so in the
    // present, not "collision predicted in 0.0 s".
    let contact = wait_text_for(
        c,
        "alert",
        "the contact said as now",
        Duration::from_secs(40),
        |t| t.contains("IN CONTACT with an obstacle now"),
    )
    .await;
    d.keys(keys().then(KeyAction::Up { value: 'w' })).await;
    let verdicts = history(c, "pred-verdict").await;
    let alerts = history(c, "alert").await;
    let contact_at = alerts
        .iter()
        .position(|t| t.contains("IN CONTACT"))
        .expect("the contact is in the alert's history");
    let warning = alerts[..contact_at]
        .iter()
        .find(|t| t.contains("COLLISION") && t.contains("predicted in"))
        .unwrap_or_else(|| panic!("no collision was predicted before the contact: {alerts:?}"));
    assert!(
        verdicts.iter().any(|t| t.starts_with("collision in")),
        "the prediction never said collision: {verdicts:?}"
    );
    eprintln!("alert: {warning}; then: {contact}");
    d.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_drives_with_a_browser_gamepad_and_rumbles_it() {
    let _realtime = realtime().await;
    // Facing the road barrier, so that driving on raises an alert.
    let args = tracksight::config::ServeArgs {
        no_gamepad: true,
        ..facing_barrier(5.8)
    };
    let d = Dashboard::open(args).await;
    let c = &d.c;
    d.take_control().await;
    // Headless Chromium has no gamepads: stand one in through the Web Gamepad API, left
    // bumper (the deadman) held and the left stick pushed forward, and record its rumble.
    c.execute(
        r#"window.rumbles = [];
           const pad = { id: "Synthetic pad (STANDARD GAMEPAD)", connected: true, mapping: "standard",
             axes: [0, -1, 0, 0],
             buttons: Array.from({ length: 17 }, (_, i) => ({ pressed: i === 4, value: i === 4 ? 1 : 0 })),
             vibrationActuator: { playEffect: (kind, p) => { window.rumbles.push(p.strongMagnitude); return Promise.resolve("complete"); } } };
           navigator.getGamepads = () => [pad];"#,
        vec![],
    )
    .await
    .unwrap();
    wait_text(c, "pad-state", "the browser gamepad", |t| {
        t.contains("Synthetic pad")
    })
    .await;
    wait_text(c, "cmd-v", "driving from the browser gamepad", |t| {
        t.starts_with("0.50")
    })
    .await;
    wait_text(c, "pred-verdict", "a predicted collision", |t| {
        t.starts_with("collision in")
    })
    .await;
    let strongest = {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            let v = c
                .execute("return Math.max(0, ...window.rumbles);", vec![])
                .await
                .unwrap();
            let m = v.as_f64().unwrap_or(0.0);
            if m >= 0.2 || Instant::now() > deadline {
                break m;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    };
    assert!(strongest >= 0.2, "rumble {strongest}");
    // Letting go of the deadman stops the robot.
    c.execute(
        "navigator.getGamepads()[0].buttons[4] = { pressed: false, value: 0 };",
        vec![],
    )
    .await
    .unwrap();
    wait_text(c, "cmd-v", "a stop", |t| t.starts_with("0.00")).await;
    d.close().await;
}

/// Auto mode from the dashboard: double-click the map, the plan appears (violet waypoints,
/// a goal flag, the Auto card says driving), the robot drives there and the card says
/// arrived. A screenshot of the plan goes to `tests/artifacts/auto.png`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn double_clicking_the_map_plans_and_drives_to_the_goal() {
    let d = Dashboard::open(flat()).await;
    let c = &d.c;
    d.take_control().await;
    // 1.5 m ahead and 0.5 m left of the robot.
    let at = c
        .execute(
            r#"const p = window.tracksight.state.telemetry.pose;
               return [p.x + 1.5 * Math.cos(p.yaw) - 0.5 * Math.sin(p.yaw),
                       p.y + 1.5 * Math.sin(p.yaw) + 0.5 * Math.cos(p.yaw)];"#,
            vec![],
        )
        .await
        .unwrap();
    let goal: [f64; 2] = serde_json::from_value(at).unwrap();
    // While it drives, the predictor's judgement of the drive is shown as current, not
    // greyed: the follower's command changes at every measurement, and a fresh prediction
    // of a command close to it still judges the drive. The page samples it every 50 ms,
    // from before the drive starts (a slow WebDriver can miss most of a 3 s drive).
    c.execute(
        r#"window.__looks = { current: 0, n: 0 };
           setInterval(() => {
             if (document.getElementById("plan-tag").textContent !== "driving") return;
             window.__looks.n++;
             if (!window.tracksight.map.predictionStale) window.__looks.current++;
           }, 50);"#,
        vec![],
    )
    .await
    .unwrap();
    double_click_map(c, goal).await;
    wait_text(c, "plan-tag", "a plan", |t| t == "driving").await;
    let status = wait_text(c, "plan-status", "the plan summary", |t| {
        t.contains("waypoints")
    })
    .await;
    assert!(status.contains("edges simulated"), "{status}");
    // The Control card says the robot drives itself.
    wait_text(c, "control-status", "AUTO in the Control card", |t| {
        t.contains("AUTO")
    })
    .await;
    d.screenshot("auto.png").await;
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let tag = c
            .find(Locator::Id("plan-tag"))
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        if tag == "arrived" {
            break;
        }

        assert!(
            tag == "driving" || tag == "planning",
            "auto mode ended {tag:?}"
        );
        assert!(Instant::now() < deadline, "did not arrive in 60 s");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let x = metres(
        &c.find(Locator::Id("pose-x"))
            .await
            .unwrap()
            .text()
            .await
            .unwrap(),
    );
    let y = metres(
        &c.find(Locator::Id("pose-y"))
            .await
            .unwrap()
            .text()
            .await
            .unwrap(),
    );
    assert!(
        (x - goal[0]).hypot(y - goal[1]) < 0.45,
        "stopped at ({x}, {y}), goal {goal:?}"
    );
    let looks = c.execute("return window.__looks", vec![]).await.unwrap();
    let (current, n) = (
        looks["current"].as_u64().unwrap(),
        looks["n"].as_u64().unwrap(),
    );
    eprintln!("predictions current in {current} of {n} looks while driving");
    assert!(n >= 20, "drove for only {n} looks");
    // Before predictions were judged against the follower's moving command, about 40 %.
    assert!(
        current * 10 >= n * 6,
        "the prediction was current in only {current} of {n} looks in auto mode"
    );
    d.close().await;
}

/// Pressed against the road barrier with W held, the tracks turn (the encoders' "meas v"
/// reads motion) but the robot does not move: the Drive card's ground speed, from the
/// poses, reads about zero and says "tracks turning, robot not moving", which it did not
/// say at rest, and goes on saying at every screen size (issue 43, item 5).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pinned_against_a_wall_the_card_says_the_tracks_turn_but_the_robot_does_not_move() {
    let d = Dashboard::open(facing_barrier(6.3)).await;
    let c = &d.c;
    d.take_control().await;
    wait_js(
        c,
        "the ground speed at rest",
        Duration::from_secs(10),
        r#"return document.getElementById("ground-v").textContent.startsWith("ground 0.00") ? true : null;"#,
    )
    .await;
    let hidden = c
        .execute(
            r#"return document.getElementById("slipping").hidden;"#,
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(hidden, serde_json::json!(true), "nothing said at rest");
    d.keys(keys().then(KeyAction::Down { value: 'w' })).await;
    let shown = wait_js(
        c,
        "the tracks turning against the barrier",
        Duration::from_secs(20),
        // The card may say so while the robot still creeps into the wall (the ground speed
        // is the last second's); pinned, it reads about zero.
        r#"const s = document.getElementById("slipping");
           const g = document.getElementById("ground-v").textContent;
           const pinned = Math.abs(parseFloat(g.replace("ground ", ""))) < 0.1;
           return s.hidden || !pinned ? null : [document.getElementById("meas-v").textContent, g];"#,
    )
    .await;
    // Still pinned, the card says so at a laptop's, a tablet's and a phone's size, where
    // an operator scrolling to the Drive card can read it whole.
    let mut at_sizes = vec![];
    for (w, h) in SIZES {
        viewport(c, w, h).await;
        let seen = wait_js(
            c,
            &format!("the tracks-turning line read at {w}x{h}"),
            Duration::from_secs(5),
            r#"const s = document.getElementById("slipping");
               if (s.hidden) return null;
               s.scrollIntoView({ block: "center" });
               const r = s.getBoundingClientRect();
               const whole = r.width > 0 && r.left >= 0 && r.right <= innerWidth && r.top >= 0 && r.bottom <= innerHeight
                 && s.scrollWidth <= s.clientWidth + 1;
               const top = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
               return whole && (top === s || s.contains(top)) ? s.textContent : null;"#,
        )
        .await;
        at_sizes.push(format!("{w}x{h}: {seen}"));
    }
    d.keys(keys().then(KeyAction::Up { value: 'w' })).await;
    let num = |i: usize| {
        shown[i]
            .as_str()
            .unwrap()
            .trim_start_matches("ground ")
            .trim_end_matches(" m/s")
            .parse::<f64>()
            .unwrap()
    };
    assert!(num(1).abs() < 0.1, "ground speed {shown}");
    assert!(num(0) > 0.1, "the encoders read motion: {shown}");
    let pose_y =
        d.c.execute("return window.tracksight.state.telemetry.pose.y;", vec![])
            .await
            .unwrap()
            .as_f64()
            .unwrap();
    assert!(pose_y < 7.4, "still short of the barrier's face: {pose_y}");
    eprintln!(
        "pinned: meas v {}, ground v {}; said at {at_sizes:?}",
        num(0),
        num(1)
    );
    d.close().await;
}
