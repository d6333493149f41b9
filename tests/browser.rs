//! The dashboard in a real headless Chromium, driven through chromedriver (WebDriver):
//! load it, take control, drive with a key press, see the robot's position change.
//!
//! Needs Debian's `chromium` and `chromium-driver` (`.ci/run` installs them). Override the
//! paths with `TRACKSIGHT_CHROMIUM` and `TRACKSIGHT_CHROMEDRIVER`.

use crate::util::{facing_barrier, Server};
use fantoccini::actions::{InputSource, KeyAction, KeyActions};
use fantoccini::error::NewSessionError;
use fantoccini::{ClientBuilder, Locator};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Driver {
    child: Child,
    port: u16,
    _profile: tempfile::TempDir,
}

impl Drop for Driver {
    /// Kills chromedriver and the Chromium processes it started (found by this driver's
    /// own profile folder on their command lines): a test that fails must not leave a
    /// browser eating the CPU the next tests need.
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let profile = format!("--user-data-dir={}", self._profile.path().display());
        let Ok(procs) = std::fs::read_dir("/proc") else {
            return;
        };
        for p in procs.flatten() {
            let Some(pid) = p.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
                continue;
            };
            let cmdline = std::fs::read(p.path().join("cmdline")).unwrap_or_default();
            if pid > 1 && String::from_utf8_lossy(&cmdline).contains(&profile) {
                let _ = Command::new("kill")
                    .args(["-KILL", &pid.to_string()])
                    .stderr(Stdio::null())
                    .status();
            }
        }
    }
}

async fn start_driver() -> Driver {
    let exe =
        std::env::var("TRACKSIGHT_CHROMEDRIVER").unwrap_or_else(|_| "/usr/bin/chromedriver".into());
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let child = Command::new(&exe)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {exe}: {e} (apt-get install chromium chromium-driver, or set TRACKSIGHT_CHROMEDRIVER)"));
    // chromedriver is ready when it accepts connections.
    let deadline = Instant::now() + Duration::from_secs(15);
    while tokio::net::TcpStream::connect(("127.0.0.1", port))
        .await
        .is_err()
    {
        assert!(
            Instant::now() < deadline,
            "chromedriver did not start listening on {port}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    Driver {
        child,
        port,
        _profile: tempfile::tempdir().unwrap(),
    }
}

/// A Chromium session on a fresh chromedriver. A cold Chromium (the first start on a fresh
/// machine, as in CI) can make chromedriver drop the session request; that is retried with
/// a new driver, any other failure is not.
async fn browser() -> (Driver, fantoccini::Client) {
    let mut attempt = 1;
    loop {
        let driver = start_driver().await;
        match session(&driver).await {
            Ok(c) => return (driver, c),
            Err(e)
                if attempt < 3
                    && matches!(
                        e,
                        NewSessionError::Failed(_)
                            | NewSessionError::FailedC(_)
                            | NewSessionError::Lost(_)
                            | NewSessionError::SessionNotCreated(_)
                    ) =>
            {
                eprintln!("chromedriver dropped the session request ({e}); retrying");
                attempt += 1;
            }
            Err(e) => panic!("chromedriver starts a Chromium session: {e:?}"),
        }
    }
}

async fn session(driver: &Driver) -> Result<fantoccini::Client, NewSessionError> {
    let chromium =
        std::env::var("TRACKSIGHT_CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
    let profile = driver._profile.path().display().to_string();
    let caps = serde_json::json!({
        "browserName": "chrome",
        "goog:chromeOptions": {
            "binary": chromium,
            "args": [
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage",
                "--no-first-run", "--window-size=1400,900", format!("--user-data-dir={profile}"),
            ]
        }
    });
    let caps = match caps {
        serde_json::Value::Object(m) => m,
        _ => unreachable!(),
    };
    ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{}", driver.port))
        .await
}

/// Polls an element's text until `pred` holds (WebDriver has no DOM events to await).
async fn wait_text(
    c: &fantoccini::Client,
    id: &str,
    what: &str,
    pred: impl Fn(&str) -> bool,
) -> String {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let text = c
            .find(Locator::Id(id))
            .await
            .expect("element exists")
            .text()
            .await
            .unwrap_or_default();
        if pred(&text) {
            return text;
        }
        assert!(
            Instant::now() < deadline,
            "#{id}: waited for {what}, shows {text:?}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn metres(text: &str) -> f64 {
    text.trim_end_matches(" m")
        .trim()
        .parse()
        .unwrap_or(f64::NAN)
}

pub fn artifacts() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/artifacts");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The dashboard of a fresh server, loaded in Chromium, with a live robot.
struct Dashboard {
    server: Server,
    c: fantoccini::Client,
    _driver: Driver,
}

impl Dashboard {
    async fn open(args: tracksight::config::ServeArgs) -> Dashboard {
        Self::on(Server::start(args).await).await
    }

    async fn on(server: Server) -> Dashboard {
        let (driver, c) = browser().await;
        c.goto(&server.url("/")).await.unwrap();
        wait_text(&c, "ws-state", "a connection", |t| t.contains("connected")).await;
        wait_text(&c, "link-state", "a live robot", |t| t.contains("live")).await;
        Dashboard {
            server,
            c,
            _driver: driver,
        }
    }

    async fn take_control(&self) {
        self.c
            .find(Locator::Id("take-control"))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
        wait_text(&self.c, "control-status", "control", |t| {
            t.contains("You are in control")
        })
        .await;
    }

    async fn keys(&self, actions: KeyActions) {
        self.c.perform_actions(actions).await.unwrap();
    }

    async fn screenshot(&self, name: &str) {
        let png = self.c.screenshot().await.unwrap();
        assert!(
            png.starts_with(b"\x89PNG") && png.len() > 20_000,
            "screenshot of {} bytes",
            png.len()
        );
        std::fs::write(artifacts().join(name), &png).unwrap();
    }

    async fn close(self) {
        self.c.close().await.unwrap();
        self.server.stop().await.unwrap();
    }
}

fn flat() -> tracksight::config::ServeArgs {
    tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        ..Default::default()
    }
}

fn keys() -> KeyActions {
    KeyActions::new("keyboard".into())
}

fn hold(ms: u64) -> KeyAction {
    KeyAction::Pause {
        duration: Duration::from_millis(ms),
    }
}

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
async fn dashboard_reconnects_when_the_server_restarts() {
    let Dashboard { server, c, _driver } = Dashboard::open(flat()).await;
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
    d.keys(keys().then(KeyAction::Down { value: 'w' }).then(hold(900)))
        .await;
    let verdict = wait_text(c, "pred-verdict", "a predicted collision", |t| {
        t.starts_with("collision in")
    })
    .await;
    let alert = wait_text(c, "alert", "the alert", |t| t.contains("COLLISION")).await;
    d.screenshot("dashboard-warning.png").await;
    d.keys(keys().then(KeyAction::Up { value: 'w' })).await;
    eprintln!("prediction: {verdict}; alert: {alert}");
    d.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_drives_with_a_browser_gamepad_and_rumbles_it() {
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
    d.close().await;
}

/// Double-clicks the map where the world point `at` is drawn (a real pointer, through
/// WebDriver actions).
async fn double_click_map(c: &fantoccini::Client, at: [f64; 2]) {
    let px = c
        .execute(
            r#"const map = window.tracksight.map;
               const r = map.canvas.getBoundingClientRect();
               const [sx, sy] = map.toScreen(arguments[0], arguments[1]);
               return [r.left + sx, r.top + sy];"#,
            vec![at[0].into(), at[1].into()],
        )
        .await
        .unwrap();
    let px: [f64; 2] = serde_json::from_value(px).unwrap();
    use fantoccini::actions::{MouseActions, PointerAction, MOUSE_BUTTON_LEFT};
    let click = |a: MouseActions| {
        a.then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        })
        .then(PointerAction::Up {
            button: MOUSE_BUTTON_LEFT,
        })
    };
    let mouse = MouseActions::new("mouse".into()).then(PointerAction::MoveTo {
        duration: None,
        x: px[0].round(),
        y: px[1].round(),
    });
    c.perform_actions(click(click(mouse))).await.unwrap();
}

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
    ] {
        drive = drive
            .then(KeyAction::Down { value: a })
            .then(KeyAction::Down { value: b })
            .then(hold(ms))
            .then(KeyAction::Up { value: b })
            .then(KeyAction::Up { value: a });
    }
    d.keys(drive).await;
    let label = wait_text(c, "terrain-label", "a label", |t| t != "—").await;
    assert_eq!(label, "asphalt");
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
    let d = Dashboard::open(tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        record: Some(dir.path().to_path_buf()),
        ..Default::default()
    })
    .await;
    let c = &d.c;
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

async fn click_id(c: &fantoccini::Client, id: &str) {
    c.find(Locator::Id(id))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
}

/// A robot on robot-ws: the Camera card shows its JPEG frames with their age, the top bar
/// the link's delay; before any frame, and when frames stop, the card renders the view
/// from the terrain and the pose itself.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_camera_card_shows_the_robots_frames_and_otherwise_renders_the_view() {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;
    let token = "camera-test-token";
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: "robot-ws".into(),
        token: Some(token.into()),
        ..Default::default()
    })
    .await;
    let (mut robot, _) =
        tokio_tungstenite::connect_async(format!("ws://{}/robot?token={token}", server.addr))
            .await
            .unwrap();
    // The robot: telemetry at 50 Hz, pongs, and frames when told to.
    let (frame_tx, mut frame_rx) = tokio::sync::mpsc::unbounded_channel::<Vec<u8>>();
    let robot_task = tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        let mut t = 0.0;
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    t += 0.02;
                    let m = serde_json::json!({"type": "telemetry", "t": t, "pose": {"x": 1.0, "y": 3.0, "yaw": 0.0}, "twist": {"v": 0.0, "w": 0.0}, "battery": {"percent": 23.0, "voltage": 22.4}});
                    if robot.send(Message::Text(m.to_string().into())).await.is_err() { break; }
                }
                Some(f) = frame_rx.recv() => { let _ = robot.send(Message::Binary(f.into())).await; }
                m = robot.next() => match m {
                    Some(Ok(Message::Text(x))) => {
                        let v: serde_json::Value = serde_json::from_str(&x).unwrap();
                        if v["type"] == "ping" {
                            let pong = serde_json::json!({"type": "pong", "id": v["id"]});
                            let _ = robot.send(Message::Text(pong.to_string().into())).await;
                        }
                    }
                    None | Some(Err(_)) => break,
                    _ => {}
                }
            }
        }
    });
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
    frame_tx.send(jpeg.clone()).unwrap();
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
    robot_task.abort();
    wait_text(&c, "banner", "the robot out of reach", |t| {
        t.starts_with("Robot out of reach")
    })
    .await;
    wait_text(&c, "link-state", "the link lost", |t| t.contains("lost")).await;
    c.close().await.unwrap();
    server.stop().await.unwrap();
}

/// A misconfigured ROS robot (its `/cmd_vel` is another type) is said on the dashboard in
/// plain words; a jump in a robot's reported pose is said too, and the banner goes when
/// the problem does.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_says_what_is_wrong_with_the_robot_link_and_when_the_pose_jumps() {
    use crate::util::rosbridge::{Relay, RelayOptions};
    let relay = Relay::start(RelayOptions {
        topic_types: Some([("/cmd_vel".to_string(), "sensor_msgs/Imu".to_string())].into()),
        robot: Some((2.0, 3.0)),
        ..Default::default()
    })
    .await;
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: format!("rosbridge://{}", relay.addr),
        no_gamepad: true,
        ..Default::default()
    })
    .await;
    let (_driver, c) = browser().await;
    c.goto(&server.url("/")).await.unwrap();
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

    let relay = Relay::start(RelayOptions {
        robot: Some((2.0, 3.0)),
        ..Default::default()
    })
    .await;
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: format!("rosbridge://{}", relay.addr),
        no_gamepad: true,
        ..Default::default()
    })
    .await;
    let (_driver, c) = browser().await;
    c.goto(&server.url("/")).await.unwrap();
    wait_text(&c, "link-state", "a live robot", |t| t.contains("live")).await;
    relay.teleport(6.0, 3.0);
    let said = wait_text(&c, "banner", "the jump", |t| t.starts_with("Pose jump:")).await;
    assert!(said.contains("jumped 4.00 m"), "{said}");
    c.close().await.unwrap();
    server.stop().await.unwrap();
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
    use futures_util::{SinkExt, StreamExt};
    const TOKEN: &str = "danger-test-token";
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: "robot-ws".into(),
        token: Some(TOKEN.into()),
        no_gamepad: true,
        ..Default::default()
    })
    .await;
    let (mut robot, _) =
        tokio_tungstenite::connect_async(format!("ws://{}/robot?token={TOKEN}", server.addr))
            .await
            .unwrap();
    let (pitch_tx, pitch_rx) = tokio::sync::watch::channel(-0.75f64);
    let robot_task = tokio::spawn(async move {
        use tokio_tungstenite::tungstenite::Message;
        let mut tick = tokio::time::interval(Duration::from_millis(50));
        let mut t = 0.0;
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    t += 0.05;
                    let p = *pitch_rx.borrow();
                    let m = serde_json::json!({"type": "telemetry", "t": t, "pose": {"x": 3.0, "y": 3.0, "pitch": p, "yaw": 0.0}, "twist": {"v": 0.0, "w": 0.0}});
                    if robot.send(Message::Text(m.to_string().into())).await.is_err() { break; }
                }
                m = robot.next() => match m {
                    Some(Ok(Message::Text(txt))) => {
                        let v: serde_json::Value = serde_json::from_str(&txt).unwrap();
                        if v["type"] == "ping" {
                            let pong = serde_json::json!({"type": "pong", "id": v["id"]});
                            let _ = robot.send(Message::Text(pong.to_string().into())).await;
                        }
                    }
                    None | Some(Err(_)) => break,
                    _ => {}
                }
            }
        }
    });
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
    robot_task.abort();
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
