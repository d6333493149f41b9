//! The dashboard's safety rules (DESIGN.md, Safety invariants): a reset or taking control
//! never moves the robot while a control is held, Space and a lost pointer or focus zero the
//! on-screen joystick, and a dead server's last verdict is withdrawn.
//!
//! What the server got is read from its telemetry (the command in force), recorded in the
//! page from the websocket's own messages, so that no message between two polls is missed.

use super::layout_stress::{audit_into, viewport, SIZES};
use super::*;
use fantoccini::actions::{MouseActions, PointerAction, MOUSE_BUTTON_LEFT};

/// What the banner or the hint line says while a control is held off after a reset.
const RELEASED: &str = "released: let go of every control to drive";

/// Starts recording, in the page, every telemetry message the server sends it (the
/// command in force, the latch, who controls), from now on.
async fn record_telemetry(c: &fantoccini::Client) {
    c.execute(
        r#"window.__tel = [];
           const ws = window.tracksight.state.ws;
           if (ws.__recorded) return;
           ws.__recorded = true;
           ws.addEventListener("message", (ev) => {
             const m = JSON.parse(ev.data);
             if (m.type !== "telemetry") return;
             window.__tel.push({ estop: m.estop, you: m.you_control, v: m.cmd.v, w: m.cmd.w,
                                 source: m.cmd_source, moving: m.twist.v });
           });"#,
        vec![],
    )
    .await
    .unwrap();
}

/// The first `n` recorded telemetry messages from the first one for which `from` (a JS
/// expression over `m`) holds, once there are `n`: what the server did in that time.
async fn telemetry_from(
    c: &fantoccini::Client,
    what: &str,
    from: &str,
    n: usize,
) -> Vec<serde_json::Value> {
    let v = wait_js(
        c,
        what,
        Duration::from_secs(10),
        &format!(
            r#"const t = window.__tel;
               const i = t.findIndex((m) => {from});
               return i >= 0 && t.length - i >= {n} ? t.slice(i, i + {n}) : null;"#
        ),
    )
    .await;
    serde_json::from_value(v).unwrap()
}

/// Every message in `msgs` has the robot commanded to stand still.
fn assert_all_stopped(msgs: &[serde_json::Value], what: &str) {
    if let Some((i, m)) = msgs
        .iter()
        .enumerate()
        .find(|(_, m)| m["v"].as_f64() != Some(0.0) || m["w"].as_f64() != Some(0.0))
    {
        panic!(
            "{what}: telemetry {i} of {} commands the robot to move: {m} (all: {msgs:?})",
            msgs.len()
        );
    }
}

/// Waits until the server commands (in its telemetry) a move that `pred` accepts.
async fn wait_cmd(c: &fantoccini::Client, what: &str, pred: &str) {
    wait_js(
        c,
        what,
        Duration::from_secs(10),
        &format!(
            r#"const t = window.tracksight.state.telemetry;
               const v = t && t.cmd.v, w = t && t.cmd.w;
               return t && ({pred}) ? [v, w] : null;"#
        ),
    )
    .await;
}

/// Waits until the page says (in the banner or the hint line) that controls are held off,
/// or with `shown` false, that it no longer says so.
async fn wait_released(c: &fantoccini::Client, shown: bool) {
    wait_js(
        c,
        if shown {
            "the page to say the controls are released"
        } else {
            "the released notice to go"
        },
        Duration::from_secs(5),
        &format!(
            r#"const b = document.getElementById("banner"), h = document.getElementById("control-hint");
               const said = (!b.hidden && b.textContent.toLowerCase().includes("{RELEASED}"))
                 || h.textContent.toLowerCase().includes("{RELEASED}");
               return said === {shown} ? true : null;"#
        ),
    )
    .await;
}

/// The on-screen joystick's centre, in the viewport (scrolled into view first).
async fn joystick_centre(c: &fantoccini::Client) -> (f64, f64) {
    let v = c
        .execute(
            r#"const j = document.getElementById("joystick");
               j.scrollIntoView({ block: "center" });
               if (!window.__pidHooked) {
                 window.__pidHooked = true;
                 j.addEventListener("pointerdown", (e) => (window.__pid = e.pointerId));
               }
               const r = j.getBoundingClientRect();
               return [r.left + r.width / 2, r.top + r.height / 2];"#,
            vec![],
        )
        .await
        .unwrap();
    let [x, y]: [f64; 2] = serde_json::from_value(v).unwrap();
    (x.round(), y.round())
}

/// The mouse presses the joystick's knob and pushes it `dy` px down (negative: up, forward),
/// left held. (WebDriver's touch source in chromedriver dispatches no touch end from a later
/// action sequence, so a held touch cannot be lifted; the mouse's pointer events are the
/// same to the joystick.)
async fn press_joystick(c: &fantoccini::Client, dy: f64) {
    let (x, y) = joystick_centre(c).await;
    let mouse = MouseActions::new("mouse".into())
        .then(PointerAction::MoveTo {
            duration: None,
            x,
            y,
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        })
        .then(PointerAction::MoveTo {
            duration: Some(Duration::from_millis(100)),
            x,
            y: y + dy,
        });
    c.perform_actions(mouse).await.unwrap();
}

/// The mouse moves on by `dy` px, its button still down.
async fn drag_joystick(c: &fantoccini::Client, dy: f64) {
    let mouse = MouseActions::new("mouse".into()).then(PointerAction::MoveBy {
        duration: Some(Duration::from_millis(50)),
        x: 0.0,
        y: dy,
    });
    c.perform_actions(mouse).await.unwrap();
}

async fn lift_mouse(c: &fantoccini::Client) {
    let mouse = MouseActions::new("mouse".into()).then(PointerAction::Up {
        button: MOUSE_BUTTON_LEFT,
    });
    c.perform_actions(mouse).await.unwrap();
}

/// A gamepad plugged into the browser (the Web Gamepad API), left bumper (the deadman) held,
/// the left stick at `y` (1: pulled back).
async fn browser_pad(c: &fantoccini::Client, y: f64) {
    c.execute(
        r#"const y = arguments[0];
           if (!window.__pad) {
             window.__pad = { id: "Synthetic pad (STANDARD GAMEPAD)", connected: true, mapping: "standard",
               axes: [0, 0, 0, 0],
               buttons: Array.from({ length: 17 }, (_, i) => ({ pressed: i === 4, value: i === 4 ? 1 : 0 })) };
             navigator.getGamepads = () => [window.__pad];
           }
           window.__pad.axes[1] = y;"#,
        vec![y.into()],
    )
    .await
    .unwrap();
}

async fn latch_estop(d: &Dashboard) {
    d.keys(
        keys()
            .then(KeyAction::Down { value: '\u{E00C}' })
            .then(KeyAction::Up { value: '\u{E00C}' }),
    )
    .await;
    wait_text(&d.c, "banner", "the e-stop latched", |t| {
        t.contains("E-stop latched")
    })
    .await;
}

/// Item 1 of issue 43: holding S while the e-stop is latched and clicking Reset e-stop had
/// the robot reversing at 0.5 m/s within 0.3 s. Now each control held through a reset (a
/// key, the on-screen joystick, a browser gamepad's stick) must be let go before it counts:
/// until then the server gets stops and the page says why; once let go, it drives again.
/// Each control on its own screen size (laptop, tablet, phone), so that all three are
/// driven through a reset.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reset_with_a_control_held_does_not_move_the_robot() {
    let d = Dashboard::open(flat()).await;
    let c = &d.c;
    d.take_control().await;
    for (source, (w, h)) in ["key S", "joystick", "browser gamepad"]
        .into_iter()
        .zip(SIZES)
    {
        viewport(c, w, h).await;
        latch_estop(&d).await;
        // Held while latched: back, as in the issue.
        match source {
            "key S" => d.keys(keys().then(KeyAction::Down { value: 's' })).await,
            "joystick" => press_joystick(c, 40.0).await,
            _ => browser_pad(c, 1.0).await,
        }
        let held = match source {
            "key S" => "window.tracksight.state.keys.has('KeyS')",
            "joystick" => "document.getElementById('joystick').classList.contains('active')",
            _ => "document.getElementById('pad-state').textContent.includes('Synthetic pad')",
        };
        wait_js(
            c,
            &format!("the page to have the {source} held"),
            Duration::from_secs(5),
            &format!("return ({held}) || null;"),
        )
        .await;
        record_telemetry(c).await;
        if source == "joystick" {
            // The mouse is holding the stick (a WebDriver click would be the same mouse).
            c.execute("document.getElementById('estop-reset').click();", vec![])
                .await
                .unwrap();
        } else {
            click_id(c, "estop-reset").await;
        }
        // A second of the server's telemetry from the reset on: not one command to move.
        let after = telemetry_from(c, "a second after the reset", "!m.estop", 30).await;
        assert_all_stopped(&after, &format!("{source} held through the reset"));
        wait_released(c, true).await;
        // Let go: the notice goes, and the same control drives again.
        match source {
            "key S" => d.keys(keys().then(KeyAction::Up { value: 's' })).await,
            "joystick" => lift_mouse(c).await,
            _ => browser_pad(c, 0.0).await,
        }
        wait_released(c, false).await;
        match source {
            "key S" => d.keys(keys().then(KeyAction::Down { value: 's' })).await,
            "joystick" => press_joystick(c, 40.0).await,
            _ => browser_pad(c, 1.0).await,
        }
        wait_cmd(c, &format!("reversing with the {source}"), "v < -0.1").await;
        match source {
            "key S" => d.keys(keys().then(KeyAction::Up { value: 's' })).await,
            "joystick" => lift_mouse(c).await,
            _ => browser_pad(c, 0.0).await,
        }
        wait_cmd(
            c,
            &format!("a stop after the {source}"),
            "v === 0 && w === 0",
        )
        .await;
        eprintln!("{source} at {w}x{h}: held off through the reset, drives once let go");
    }
    c.release_actions().await.unwrap();
    d.close().await;
}

/// Taking control is a regain of control too: a key held before it does not drive.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn taking_control_with_a_key_held_does_not_move_the_robot() {
    let d = Dashboard::open(flat()).await;
    let c = &d.c;
    d.keys(keys().then(KeyAction::Down { value: 'w' })).await;
    wait_text(c, "control-hint", "the hint to take control", |t| {
        t.contains("Take control first")
    })
    .await;
    record_telemetry(c).await;
    d.take_control().await;
    let after = telemetry_from(c, "a second in control", "m.you", 30).await;
    assert_all_stopped(&after, "W held while taking control");
    wait_released(c, true).await;
    d.keys(keys().then(KeyAction::Up { value: 'w' })).await;
    wait_released(c, false).await;
    d.keys(keys().then(KeyAction::Down { value: 'w' })).await;
    wait_cmd(c, "driving once W was let go", "v > 0.1").await;
    d.keys(keys().then(KeyAction::Up { value: 'w' })).await;
    wait_cmd(c, "a stop", "v === 0 && w === 0").await;
    d.close().await;
}

/// Item 2 of issue 43: Space stopped the keys but not the on-screen joystick, and a touch
/// whose end was lost kept the robot going. Space, a cancelled pointer, a lost pointer
/// capture, the window losing focus and the page being hidden each zero the joystick,
/// and it stays zero while the button stays down and moves, until a new press. The ways
/// take turns over the three screen sizes (phone, where touches get lost, first).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn space_and_a_lost_pointer_zero_the_joystick() {
    let d = Dashboard::open(flat()).await;
    let c = &d.c;
    d.take_control().await;
    let lose = |how: &str| -> &'static str {
        match how {
            "pointercancel" => {
                r#"document.getElementById("joystick").dispatchEvent(
                     new PointerEvent("pointercancel", { pointerId: window.__pid, bubbles: true }));"#
            }
            "lostpointercapture" => {
                r#"document.getElementById("joystick").releasePointerCapture(window.__pid);"#
            }
            "window blur" => r#"window.dispatchEvent(new Event("blur"));"#,
            "page hidden" => {
                r#"Object.defineProperty(document, "visibilityState", { value: "hidden", configurable: true });
                   Object.defineProperty(document, "hidden", { value: true, configurable: true });
                   document.dispatchEvent(new Event("visibilitychange"));
                   delete document.visibilityState;
                   delete document.hidden;"#
            }
            _ => unreachable!(),
        }
    };
    for (i, how) in [
        "Space",
        "pointercancel",
        "lostpointercapture",
        "window blur",
        "page hidden",
    ]
    .into_iter()
    .enumerate()
    {
        let (w, h) = SIZES[(SIZES.len() - 1 + i) % SIZES.len()];
        viewport(c, w, h).await;
        // Forward on the joystick: the robot is commanded to move.
        press_joystick(c, -40.0).await;
        wait_cmd(
            c,
            &format!("driving with the joystick before {how}"),
            "v > 0.1",
        )
        .await;
        if how == "Space" {
            d.keys(
                keys()
                    .then(KeyAction::Down { value: ' ' })
                    .then(KeyAction::Up { value: ' ' }),
            )
            .await;
        } else {
            c.execute(lose(how), vec![]).await.unwrap();
        }
        wait_cmd(c, &format!("a stop after {how}"), "v === 0 && w === 0").await;
        // The button is still down and the mouse moves on: nothing drives until a new press.
        record_telemetry(c).await;
        drag_joystick(c, -10.0).await;
        let after = telemetry_from(c, &format!("a second after {how}"), "true", 30).await;
        assert_all_stopped(&after, &format!("the joystick held after {how}"));
        lift_mouse(c).await;
        eprintln!("{how} at {w}x{h}: the joystick zeroed and stayed zero");
    }
    c.release_actions().await.unwrap();
    d.close().await;
}

/// Item 11 of issue 43: with the server dead, the greyed Prediction card still read "safe for
/// 3 s". A verdict nobody can vouch for is withdrawn: "no current prediction", and nothing
/// in the card says safe.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dead_server_withdraws_the_verdict() {
    let Dashboard { server, c, _driver } = Dashboard::open(flat()).await;
    wait_text(&c, "pred-verdict", "a safe prediction at rest", |t| {
        t.starts_with("safe")
    })
    .await;
    server.stop().await.unwrap();
    wait_text(&c, "ws-state", "the outage", |t| t.contains("offline")).await;
    let card = wait_js(
        &c,
        "the verdict withdrawn",
        Duration::from_secs(5),
        r#"const card = document.getElementById("pred-verdict").closest(".card");
           const verdict = document.getElementById("pred-verdict").textContent;
           return verdict === "no current prediction" ? card.innerText : null;"#,
    )
    .await;
    let card = card.as_str().unwrap().to_string();
    assert!(
        !card.to_lowercase().contains("safe"),
        "the Prediction card still says safe: {card:?}"
    );
    // Withdrawn at every size, nothing in the card saying safe, the banner uncovered.
    let mut wrong = vec![];
    for (w, h) in SIZES {
        viewport(&c, w, h).await;
        let card = c
            .execute(
                r#"const v = document.getElementById("pred-verdict");
                   return [v.textContent, v.closest(".card").innerText];"#,
                vec![],
            )
            .await
            .unwrap();
        assert_eq!(card[0], "no current prediction", "at {w}x{h}: {card}");
        let text = card[1].as_str().unwrap_or_default().to_lowercase();
        assert!(
            !text.contains("safe"),
            "at {w}x{h} the card says safe: {card}"
        );
        let picture = format!("withdrawn-{w}x{h}.png");
        audit_into(
            &c,
            (w, h),
            "server dead",
            &["#banner"],
            &picture,
            &mut wrong,
        )
        .await;
    }
    assert!(
        wrong.is_empty(),
        "the banner covered or clipped: {wrong:#?}"
    );
    c.close().await.unwrap();
}
