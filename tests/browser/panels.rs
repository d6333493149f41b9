//! The cards: plans, slip, terrain, recording and replay, the camera.

use super::*;

/// On the seed's ridge the plan the dashboard draws goes through the saddle near x = 4.3,
/// not over the ridge. The picture goes to `tests/artifacts/ridge-plan.png`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_shows_the_ridge_plan_through_the_saddle() {
    let d = Dashboard::open(tracksight::config::ServeArgs {
        terrain: Some("ridge".into()),
        start: Some("1.0,0.8,1.571".parse().unwrap()),
        ..Default::default()
    })
    .await;
    let c = &d.c;
    d.take_control().await;
    double_click_map(c, [1.0, 4.7]).await;
    wait_text(c, "plan-tag", "a plan", |t| t == "driving").await;
    let wps = c
        .execute("return window.tracksight.state.plan.waypoints;", vec![])
        .await
        .unwrap();
    let wps: Vec<[f64; 2]> = serde_json::from_value(wps).unwrap();
    let crossing: Vec<_> = wps.iter().filter(|w| w[1] > 2.4 && w[1] < 3.1).collect();
    assert!(
        !crossing.is_empty() && crossing.iter().all(|w| (w[0] - 4.3).abs() < 0.6),
        "crosses the ridge at {crossing:?}"
    );
    // Let the robot set off along it for the picture.
    wait_text(c, "pose-x", "the robot on its way", |t| metres(t) > 1.6).await;
    d.screenshot("ridge-plan.png").await;
    d.close().await;
}

/// The Slip card: the EKF's α and β plotted live; the ADRC switch turns the correction on
/// (the server confirms it). On asphalt, turning shows α3 well under 1.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_slip_card_plots_the_estimate_and_switches_adrc() {
    let d = Dashboard::open(tracksight::config::ServeArgs {
        terrain: Some("pad-asphalt".into()),
        start: Some("3.5,3.5,0".parse().unwrap()),
        ..Default::default()
    })
    .await;
    let c = &d.c;
    unfold(c, "slip-card").await;
    d.take_control().await;
    d.keys(
        keys()
            .then(KeyAction::Down { value: 'a' })
            .then(hold(6000))
            .then(KeyAction::Up { value: 'a' }),
    )
    .await;
    let text = wait_text(c, "slip-values", "an estimate", |t| t.starts_with("α ")).await;
    let a3: f64 = text
        .trim_start_matches("α ")
        .split_whitespace()
        .nth(2)
        .and_then(|v| v.parse().ok())
        .unwrap_or(f64::NAN);
    assert!(a3 < 0.8, "asphalt resists turning: {text}");
    c.find(Locator::Id("adrc"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_text(c, "slip-tag", "ADRC on", |t| t == "ADRC on").await;
    // The plot has drawn: many non-background pixels on its canvas.
    let drawn = c
        .execute(
            r#"const cv = document.getElementById("slip-plot");
               const px = cv.getContext("2d").getImageData(0, 0, cv.width, cv.height).data;
               let n = 0;
               for (let i = 0; i < px.length; i += 4) if (px[i] > 90 || px[i + 1] > 90 || px[i + 2] > 90) n++;
               return n;"#,
            vec![],
        )
        .await
        .unwrap();
    assert!(drawn.as_u64().unwrap() > 200, "slip plot pixels: {drawn}");
    d.screenshot("slip.png").await;
    d.close().await;
}

/// The Terrain card names the ground once the window has filled, with a bar per terrain,
/// and the trail takes the label's colour. A screenshot goes to `tests/artifacts/terrain.png`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_terrain_card_names_the_ground_and_colours_the_trail() {
    let d = Dashboard::open(tracksight::config::ServeArgs {
        terrain: Some("cross-asphalt-vinyl".into()),
        start: Some("2.5,3.0,0".parse().unwrap()),
        ..Default::default()
    })
    .await;
    let c = &d.c;
    unfold(c, "terrain-card").await;
    // Standing still nothing is named: the window fills, then waits for motion.
    wait_text(c, "terrain-window", "the window filling or waiting", |t| {
        t.contains("Window filling") || t.contains("drive and turn")
    })
    .await;
    wait_text(c, "terrain-label", "no label yet", |t| t == "—").await;
    d.take_control().await;
    let mut drive = keys();
    for (a, b, ms) in [
        ('w', 'a', 2000),
        ('a', 'a', 1500),
        ('w', 'd', 2000),
        ('d', 'd', 1500),
        ('w', 'a', 2000),
        ('a', 'a', 1500),
        ('w', 'd', 2000),
        ('d', 'd', 1500),
    ] {
        drive = drive
            .then(KeyAction::Down { value: a })
            .then(KeyAction::Down { value: b })
            .then(hold(ms))
            .then(KeyAction::Up { value: b })
            .then(KeyAction::Up { value: a });
    }
    d.keys(drive).await;
    // The first label may still be a question ("asphalt?"); the drive goes on until it is
    // sure.
    let label = wait_text(c, "terrain-label", "a sure label", |t| {
        t != "—" && !t.ends_with('?')
    })
    .await;
    assert_eq!(label, "asphalt");
    // The card says how sure, as one ground against the others.
    wait_text(c, "terrain-window", "the label's score", |t| {
        t.contains("% against the other grounds")
    })
    .await;
    // Driving on, the trail takes the label's colour.
    d.keys(
        keys()
            .then(KeyAction::Down { value: 'w' })
            .then(hold(2000))
            .then(KeyAction::Up { value: 'w' }),
    )
    .await;
    let bars = c
        .find_all(Locator::Css("#terrain-scores .meter"))
        .await
        .unwrap();
    assert_eq!(bars.len(), 4);
    let trail = c
        .execute(
            "return window.tracksight.map.trail.filter((p) => p[2] === 'asphalt').length;",
            vec![],
        )
        .await
        .unwrap();
    assert!(
        trail.as_u64().unwrap() > 5,
        "trail points labelled asphalt: {trail}"
    );
    c.execute(
        "document.getElementById('terrain-label').scrollIntoView();",
        vec![],
    )
    .await
    .unwrap();
    d.screenshot("terrain.png").await;
    d.close().await;
}

/// Recording from the dashboard's button, then `tracksight replay` in the dashboard: the
/// replay bar plays the drive back (the robot moves on the map), pauses, and seeks; the
/// driving controls are off.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_records_a_drive_and_replays_it_with_pause_and_seek() {
    let dir = tempfile::tempdir().unwrap();
    let d = Dashboard::open(crate::util::recording_to(dir.path())).await;
    let c = &d.c;
    unfold(c, "recording-card").await;
    d.take_control().await;
    // Recording since start-up (--record): stop, then record the drive alone.
    wait_text(c, "record", "recording", |t| t.contains("Stop recording")).await;
    click_id(c, "record").await;
    wait_text(c, "record-status", "saved", |t| t.starts_with("saved")).await;
    click_id(c, "record").await;
    wait_text(c, "record", "recording again", |t| t.contains("Stop")).await;
    d.keys(
        keys()
            .then(KeyAction::Down { value: 'w' })
            .then(hold(2500))
            .then(KeyAction::Up { value: 'w' }),
    )
    .await;
    click_id(c, "record").await;
    let saved = wait_text(c, "record-status", "saved", |t| t.starts_with("saved")).await;
    let name = saved
        .trim_start_matches("saved ")
        .split(' ')
        .next()
        .unwrap()
        .to_string();
    let file = dir.path().join(&name);
    assert!(file.exists(), "{saved}: {file:?}");
    d.close().await;

    let replay = Server::replay(
        &file,
        tracksight::replay::server::ReplayParams {
            speed: 1.0,
            paused: true,
        },
    )
    .await;
    let (_driver, c) = browser().await;
    c.goto(&replay.url("/")).await.unwrap();
    wait_text(&c, "title", "the replay title", |t| t.starts_with("REPLAY")).await;
    wait_text(&c, "link-state", "replay", |t| t.contains("replay")).await;
    let take = c.find(Locator::Id("take-control")).await.unwrap();
    assert!(!take.is_enabled().await.unwrap(), "no control in a replay");
    // Opened paused, the dashboard shows the start; played, the robot drives as it did.
    wait_text(&c, "replay-play", "paused", |t| t == "▶").await;
    let x0 = metres(&wait_text(&c, "pose-x", "a pose", |t| t.ends_with(" m")).await);
    click_id(&c, "replay-play").await;
    wait_text(&c, "pose-x", "the robot moving", |t| metres(t) > x0 + 0.3).await;
    click_id(&c, "replay-play").await;
    wait_text(&c, "replay-play", "paused", |t| t == "▶").await;
    let at = wait_text(&c, "replay-time", "a time", |t| t.contains('/')).await;
    // Seek back to the start: the pose goes back with it.
    c.execute(
        "const s = document.getElementById('replay-seek'); s.value = 0; s.dispatchEvent(new Event('change'));",
        vec![],
    )
    .await
    .unwrap();
    wait_text(&c, "replay-time", "the start", |t| t.starts_with("0.0 /")).await;
    wait_text(&c, "pose-x", "the start pose", |t| {
        (metres(t) - x0).abs() < 0.2
    })
    .await;
    eprintln!("paused at {at}, seeked to the start");
    click_id(&c, "replay-play").await;
    wait_text(&c, "replay-play", "playing", |t| t == "❚❚").await;
    wait_text(&c, "pose-x", "the robot moving again", |t| {
        metres(t) > x0 + 0.3
    })
    .await;
    let png = c.screenshot().await.unwrap();
    std::fs::write(artifacts().join("replay.png"), &png).unwrap();
    c.close().await.unwrap();
    replay.stop().await.unwrap();
}

/// A robot on robot-ws: the Camera card shows its JPEG frames with their age, the top bar
/// the link's delay; before any frame, and when frames stop, the card renders the view
/// from the terrain and the pose itself.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_camera_card_shows_the_robots_frames_and_otherwise_renders_the_view() {
    let token = "camera-test-token";
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: "robot-ws".into(),
        token: Some(token.into()),
        ..Default::default()
    })
    .await;
    // The robot: telemetry at 50 Hz, pongs, and frames when told to.
    let robot = crate::util::agent::Agent::connect(
        server.addr,
        token,
        Duration::from_millis(20),
        |t| serde_json::json!({"type": "telemetry", "t": t, "pose": {"x": 1.0, "y": 3.0, "yaw": 0.0}, "twist": {"v": 0.0, "w": 0.0}, "battery": {"percent": 23.0, "voltage": 22.4}}),
    )
    .await;
    let (_driver, c) = browser().await;
    c.goto(&server.url("/")).await.unwrap();
    wait_text(&c, "link-state", "a live robot", |t| t.contains("live")).await;
    wait_text(&c, "camera-tag", "the rendered view", |t| {
        t == "rendered view"
    })
    .await;
    let bat = wait_text(&c, "battery", "the battery", |t| t.starts_with("battery ")).await;
    assert_eq!(bat, "battery 23 % · 22.4 V");
    let low = c
        .find(Locator::Id("battery"))
        .await
        .unwrap()
        .attr("data-state")
        .await
        .unwrap();
    assert_eq!(low.as_deref(), Some("stale"), "23 % is low");
    wait_text(&c, "delay", "the link's delay", |t| {
        t.starts_with("delay ") && t.ends_with(" ms")
    })
    .await;
    // The rendered view has sky at the top and ground at the bottom.
    let px = |y: &str| {
        format!("const g = document.getElementById('camera-view').getContext('2d'); return Array.from(g.getImageData(160, {y}, 1, 1).data);")
    };
    let sky = c.execute(&px("5"), vec![]).await.unwrap();
    let ground = c.execute(&px("175"), vec![]).await.unwrap();
    assert_ne!(sky, ground, "sky {sky} and ground {ground}");
    assert!(sky[2].as_u64().unwrap() > 150, "a blue sky: {sky}");
    // A red JPEG, made by the browser itself, sent as the robot's frame.
    let jpeg = c
        .execute(
            "const k = document.createElement('canvas'); k.width = 64; k.height = 36; const g = k.getContext('2d'); g.fillStyle = '#ff0000'; g.fillRect(0, 0, 64, 36); return Array.from(atob(k.toDataURL('image/jpeg', 0.9).split(',')[1]), (ch) => ch.charCodeAt(0));",
            vec![],
        )
        .await
        .unwrap();
    let jpeg: Vec<u8> = jpeg
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b.as_u64().unwrap() as u8)
        .collect();
    assert_eq!(&jpeg[..2], &[0xFF, 0xD8]);
    robot.frames.send(jpeg.clone()).unwrap();
    let tag = wait_text(&c, "camera-tag", "the robot's frame", |t| {
        t.starts_with("robot camera")
    })
    .await;
    assert!(tag.ends_with("ms old"), "{tag}");
    let centre = c.execute(&px("90"), vec![]).await.unwrap();
    let rgb: Vec<u64> = centre
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert!(
        rgb[0] > 200 && rgb[1] < 60 && rgb[2] < 60,
        "the frame is drawn: {rgb:?}"
    );
    let png = c.screenshot().await.unwrap();
    std::fs::write(artifacts().join("camera.png"), &png).unwrap();
    // No more frames: after 2 s the card renders the view again and says why.
    wait_text(&c, "camera-tag", "the rendered view again", |t| {
        t.contains("no frame for 2 s")
    })
    .await;
    // The robot goes away: the dashboard says so in plain words.
    drop(robot);
    wait_text(&c, "banner", "the robot out of reach", |t| {
        t.starts_with("Robot out of reach")
    })
    .await;
    wait_text(&c, "link-state", "the link lost", |t| t.contains("lost")).await;
    c.close().await.unwrap();
    server.stop().await.unwrap();
}

/// "Mark this moment": the M key, the Mark button and a browser gamepad's X (held: one
/// mark) each write a mark to the recording (read back by Python's `mcap`), and the page
/// says where it went.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_mark_key_and_button_write_marks_to_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let d = Dashboard::open(crate::util::recording_to(dir.path())).await;
    let c = &d.c;
    unfold(c, "recording-card").await;
    wait_text(c, "record", "recording", |t| t.contains("Stop recording")).await;
    d.keys(
        keys()
            .then(KeyAction::Down { value: 'm' })
            .then(KeyAction::Up { value: 'm' }),
    )
    .await;
    // The page counts the server's answers: the n-th mark has been written.
    let marked = |n: u64| async move {
        wait_js(
            c,
            &format!("mark {n} answered"),
            Duration::from_secs(10),
            &format!("return (window.tracksight.state.marks || 0) >= {n} ? true : null;"),
        )
        .await;
    };
    marked(1).await;
    let hint = c
        .find(Locator::Id("control-hint"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        hint.starts_with("Marked at") && hint.contains("in the recording"),
        "{hint}"
    );
    click_id(c, "mark").await;
    marked(2).await;
    // A browser gamepad's X: one mark per press, however long it is held.
    c.execute(
        r#"const pad = { connected: true, mapping: "standard", id: "Synthetic pad", axes: [0, 0, 0, 0],
             buttons: Array.from({ length: 17 }, (_, i) => ({ pressed: i === 2, value: i === 2 ? 1 : 0 })) };
           navigator.getGamepads = () => [pad];"#,
        vec![],
    )
    .await
    .unwrap();
    marked(3).await;
    // Held for a while longer: no more marks.
    tokio::time::sleep(Duration::from_millis(300)).await;
    d.close().await;
    let read = crate::util::read_with_python(&crate::util::the_recording_in(dir.path()));
    let marks = read["marks"].as_array().expect("marks");
    assert_eq!(marks.len(), 3, "M, the button and X held: {read}");
    assert!(marks.iter().all(|m| m["recorded"] == true), "{read}");
}
