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

/// Polls `script` (a function body returning null until what it looks for is there) for up
/// to `limit`: what the page draws in its own frames, which WebDriver cannot await.
async fn wait_js(
    c: &fantoccini::Client,
    what: &str,
    limit: Duration,
    script: &str,
) -> serde_json::Value {
    let deadline = Instant::now() + limit;
    loop {
        let v = c.execute(script, vec![]).await.unwrap();
        if !v.is_null() {
            return v;
        }
        assert!(Instant::now() < deadline, "waited {limit:?} for {what}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

struct Driver {
    child: Child,
    port: u16,
    _profile: tempfile::TempDir,
    /// This test's share of the browsers' turn ([`realtime`]), unless it holds all of it.
    _turn: Option<tokio::sync::RwLockReadGuard<'static, ()>>,
}

impl Drop for Driver {
    /// Kills chromedriver and the Chromium processes it started (found by this driver's
    /// own profile folder on their command lines): a test that fails must not leave a
    /// browser eating the CPU the next tests need.
    fn drop(&mut self) {
        if self._turn.is_some() {
            SHARED.set(false);
        }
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
        // One share per test (a test with two dashboards must not queue behind a waiting
        // exclusive test with the first share held: that would deadlock).
        _turn: if EXCLUSIVE.get() || SHARED.get() {
            None
        } else {
            let share = BROWSERS.read().await;
            SHARED.set(true);
            Some(share)
        },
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

/// Polls an element's text until `pred` holds (WebDriver has no DOM events to await), for
/// up to 10 s: what the page shows of a message it already has.
async fn wait_text(
    c: &fantoccini::Client,
    id: &str,
    what: &str,
    pred: impl Fn(&str) -> bool,
) -> String {
    wait_text_for(c, id, what, Duration::from_secs(10), pred).await
}

/// [`wait_text`] for up to `limit`: for what takes the robot time to do (driving to a
/// wall), which a loaded machine stretches.
async fn wait_text_for(
    c: &fantoccini::Client,
    id: &str,
    what: &str,
    limit: Duration,
    pred: impl Fn(&str) -> bool,
) -> String {
    let deadline = Instant::now() + limit;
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

/// Starts keeping every text the element shows, in order (a `MutationObserver` in the page),
/// so that a test can check what came before what even where a text lasts less than a poll.
async fn keep_history(c: &fantoccini::Client, id: &str) {
    c.execute(
        r#"const [id] = arguments;
           const el = document.getElementById(id);
           window.histories = window.histories || {};
           const h = (window.histories[id] = [el.textContent]);
           new MutationObserver(() => {
             if (h[h.length - 1] !== el.textContent) h.push(el.textContent);
           }).observe(el, { childList: true, subtree: true, characterData: true });"#,
        vec![serde_json::json!(id)],
    )
    .await
    .unwrap();
}

/// The texts the element showed since [`keep_history`], in order.
async fn history(c: &fantoccini::Client, id: &str) -> Vec<String> {
    let v = c
        .execute(
            "return window.histories[arguments[0]];",
            vec![serde_json::json!(id)],
        )
        .await
        .unwrap();
    serde_json::from_value(v).unwrap_or_default()
}

/// Browser tests share the machine; a test whose outcome depends on the predictor keeping
/// up with the robot in real time (assist, the collision warning) has it to itself, as far
/// as browsers go: on two cores, two Chromiums and two servers side by side starved its
/// predictor in CI, and assist then (rightly) held the robot still. Other browser tests
/// hold a share while their Chromium runs; tests without a browser run beside anything.
static BROWSERS: tokio::sync::RwLock<()> = tokio::sync::RwLock::const_new(());

thread_local! {
    /// Whether this test thread holds [`BROWSERS`] whole (its browser then takes no share).
    static EXCLUSIVE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    /// Whether one of this test thread's drivers holds a share of [`BROWSERS`].
    static SHARED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// The browsers to this test alone, until the guard drops.
async fn realtime() -> Exclusive {
    let guard = BROWSERS.write().await;
    EXCLUSIVE.set(true);
    Exclusive(guard)
}

struct Exclusive(#[allow(dead_code)] tokio::sync::RwLockWriteGuard<'static, ()>);

impl Drop for Exclusive {
    fn drop(&mut self) {
        EXCLUSIVE.set(false);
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

    /// Holds the keys `held` down together for `ms`, then lets them go.
    async fn hold_keys(&self, held: &[char], ms: u64) {
        let mut a = keys();
        for &k in held {
            a = a.then(KeyAction::Down { value: k });
        }
        a = a.then(hold(ms));
        for &k in held {
            a = a.then(KeyAction::Up { value: k });
        }
        self.keys(a).await;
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

/// Double-clicks the map where the world point `at` is drawn (a real pointer, through
/// WebDriver actions).
async fn double_click_map(c: &fantoccini::Client, at: [f64; 2]) {
    // The whole map in view first, as an operator zooms out to pick a far goal.
    click_id(c, "zoom-fit").await;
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

/// Unfolds a folded card (the research cards start folded) as an operator does, by
/// clicking its summary, and waits for it to stand open; focus leaves the summary so that
/// keys typed next drive the robot instead of folding the card again.
async fn unfold(c: &fantoccini::Client, card: &str) {
    let open = format!("return document.getElementById('{card}').open");
    let deadline = Instant::now() + Duration::from_secs(5);
    // A click opens it at once; one that missed (the page still laying out under a loaded
    // machine moved the summary between the scroll and the click) is tried again.
    while c.execute(&open, vec![]).await.unwrap() != serde_json::json!(true) {
        assert!(Instant::now() < deadline, "#{card} did not unfold");
        c.find(Locator::Css(&format!("#{card} > summary")))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await; // then look again
    }
    c.execute(
        "document.activeElement && document.activeElement.blur()",
        vec![],
    )
    .await
    .unwrap();
}

async fn click_id(c: &fantoccini::Client, id: &str) {
    c.find(Locator::Id(id))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
}

mod assist;
mod driving;
mod ensemble;
mod explained;
mod handover;
mod layout;
mod layout_stress;
mod livemap;
mod mission;
mod modes;
mod operator;
mod panels;
mod rearview;
mod safety;
mod traversability;
mod trust;
