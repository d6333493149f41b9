//! Modes change out loud (issue 43, item 6): every change of mode is announced in the top
//! bar with why, on every page; a goal turns assist off only while auto drives, and taking
//! over with the keys brings it back (said, and the box ticked again); a goal auto mode
//! cannot reach is a banner that says what happened and what to do. Pictures:
//! `tests/artifacts/modes-*.png`.

use super::layout_stress::{audit_into, viewport, SIZES};
use super::*;

/// Waits until the top bar has announced a change whose text `pred` accepts (since
/// [`keep_history`] of `#mode-announce`: a loaded machine may poll after it is gone), and
/// returns it.
async fn announced(c: &fantoccini::Client, what: &str, pred: impl Fn(&str) -> bool) -> String {
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        let said = history(c, "mode-announce").await;
        if let Some(t) = said.iter().rev().find(|t| pred(t)) {
            return t.clone();
        }
        if Instant::now() > deadline {
            let page = c
                .execute(
                    r#"const s = window.tracksight.state;
                       return { change: s.modeChange, t: s.telemetry && s.telemetry.t,
                                mode: s.telemetry && s.telemetry.mode };"#,
                    vec![],
                )
                .await
                .unwrap();
            panic!("waited for the announcement of {what}; the top bar said {said:?}; the page: {page}");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The latest announcement on show again for its seconds (as if it had just come), for a
/// look at the layout with it on screen however slow the machine is.
async fn show_again(c: &fantoccini::Client) {
    c.execute(
        r#"const s = window.tracksight.state;
           s.modeChange = { ...s.modeChange, t: s.telemetry.t + (performance.now() - s.lastTelemetryAt) / 1000 };"#,
        vec![],
    )
    .await
    .unwrap();
    wait_js(
        c,
        "the announcement on show",
        Duration::from_secs(5),
        "return document.getElementById('mode-announce').hidden ? null : true;",
    )
    .await;
}

async fn assist_ticked(c: &fantoccini::Client) -> bool {
    c.execute("return document.getElementById('assist').checked;", vec![])
        .await
        .unwrap()
        == serde_json::Value::Bool(true)
}

/// A goal on the flat terrain at least 1.4 m from the robot, where the map itself (not a
/// card drawn over it) takes the double-click once the whole map is in view.
async fn open_goal(c: &fantoccini::Client) -> [f64; 2] {
    click_id(c, "zoom-fit").await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let v = c
        .execute(
            r#"const { map, state } = window.tracksight;
               const p = state.telemetry.pose, r = map.canvas.getBoundingClientRect();
               let best = null;
               for (const [x, y] of [[2, 2], [4, 4], [2, 4], [4, 2], [3, 1.5], [3, 4.5], [1.5, 3], [4.5, 3]]) {
                 const [sx, sy] = map.toScreen(x, y);
                 if (document.elementFromPoint(r.left + sx, r.top + sy) !== map.canvas) continue;
                 const d = Math.hypot(x - p.x, y - p.y);
                 if (d >= 1.4 && (!best || d > best[2])) best = [x, y, d];
               }
               return best;"#,
            vec![],
        )
        .await
        .unwrap();
    let v: [f64; 3] = serde_json::from_value(v.clone()).unwrap_or_else(|_| {
        panic!("no open goal in view: {v}");
    });
    [v[0], v[1]]
}

/// At a laptop's, a tablet's and a phone's size: assist on is announced; a double-clicked
/// goal is announced as AUTO on, saying assist is off while it drives, with the box still
/// ticked (it comes back); a watcher's page announces the same; taking over with W is
/// announced "AUTO ended: you took over with the keys · assist back on" (the watcher:
/// "client N took over") and assist is on again; the announcement goes after some seconds.
/// Nothing in the top bar or over the map is covered or clipped with it on show. On the previous
/// dashboard nothing was announced, the goal unticked assist and it stayed off.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_mode_change_announcement_says_why_and_taking_over_gives_assist_back() {
    let d = Dashboard::open(flat()).await;
    let c = &d.c;
    let url = d.server.url("/");
    let mut wrong = vec![];
    for (n, (w, h)) in SIZES.into_iter().enumerate() {
        viewport(c, w, h).await;
        // A fresh load at this size (the last size's page leaves: control is released).
        c.goto(&url).await.unwrap();
        wait_text(c, "link-state", "a live robot", |t| t.contains("live")).await;
        d.take_control().await;
        keep_history(c, "mode-announce").await;
        keep_history(c, "control-status").await;
        let me = c
            .execute("return window.tracksight.state.clientId;", vec![])
            .await
            .unwrap();
        click_id(c, "assist").await;
        let on = announced(c, "assist on", |t| t.starts_with("ASSIST on")).await;
        assert_eq!(on, "ASSIST on: you turned it on");
        // A watcher's page, in a second window (at the first size).
        let windows = if n == 0 {
            Some(a_watchers_window(c, &url).await)
        } else {
            None
        };
        a_goal_then_the_keys_take_over(&d, (w, h)).await;
        audit_into(
            c,
            (w, h),
            "the takeover announced",
            &["#mode-announce"],
            &format!("modes-takeover-{w}x{h}.png"),
            &mut wrong,
        )
        .await;
        if let Some(windows) = windows {
            the_watcher_heard_the_same(c, windows, &me).await;
        }
        the_announcement_goes(c).await;
    }
    d.close().await;
    assert!(
        wrong.is_empty(),
        "covered or clipped:\n{}",
        wrong.join("\n")
    );
}

/// A watcher's page of `url` in a second window, keeping its announcements: (this window, its).
async fn a_watchers_window(
    c: &fantoccini::Client,
    url: &str,
) -> (fantoccini::wd::WindowHandle, fantoccini::wd::WindowHandle) {
    let main = c.window().await.unwrap();
    let watcher = c.new_window(false).await.unwrap().handle;
    c.switch_to_window(watcher.clone()).await.unwrap();
    c.goto(url).await.unwrap();
    wait_text(c, "link-state", "a live robot", |t| t.contains("live")).await;
    keep_history(c, "mode-announce").await;
    c.switch_to_window(main.clone()).await.unwrap();
    (main, watcher)
}

/// A double-clicked goal is announced as AUTO on (assist off while it drives, the box still
/// ticked); taking over with W is announced, assist on again, the plan cancelled.
async fn a_goal_then_the_keys_take_over(d: &Dashboard, (w, h): (u32, u32)) {
    let c = &d.c;
    let goal = open_goal(c).await;
    double_click_map(c, goal).await;
    let auto = announced(c, "AUTO on", |t| t.starts_with("AUTO on")).await;
    assert!(
        auto.starts_with("AUTO on: you set a goal at (")
            && auto.ends_with("· assist is off while AUTO drives and comes back when it ends"),
        "{auto}"
    );
    let ticked = assist_ticked(c).await;
    // Take over with W at once (before the robot gets there).
    d.keys(keys().then(KeyAction::Down { value: 'w' }).then(hold(400)))
        .await;
    let ended = announced(c, "the takeover", |t| t.starts_with("AUTO ended")).await;
    d.keys(keys().then(KeyAction::Up { value: 'w' })).await;
    assert!(ticked, "in auto mode the assist box says assist comes back");
    assert_eq!(
        ended, "AUTO ended: you took over with the keys · assist back on",
        "at {w} x {h}"
    );
    let card = history(c, "control-status").await;
    assert!(
        card.iter()
            .any(|t| t.contains("AUTO: the robot drives itself")),
        "the Control card said AUTO while it drove: {card:?}"
    );
    wait_text(c, "control-status", "assist in the Control card", |t| {
        t.contains("ASSIST on") && !t.contains("AUTO")
    })
    .await;
    assert!(assist_ticked(c).await, "assist is on again");
    wait_text(c, "plan-tag", "the plan cancelled", |t| t == "cancelled").await;
    show_again(c).await;
}

/// The watcher's page (window `watcher`) announced the goal and the takeover by client `me`;
/// its window closes, back to `main`.
async fn the_watcher_heard_the_same(
    c: &fantoccini::Client,
    (main, watcher): (fantoccini::wd::WindowHandle, fantoccini::wd::WindowHandle),
    me: &serde_json::Value,
) {
    c.switch_to_window(watcher).await.unwrap();
    let seen = announced(c, "AUTO on, on the watcher's page", |t| {
        t.starts_with("AUTO on")
    })
    .await;
    assert!(
        seen.starts_with(&format!("AUTO on: client {me} set a goal")),
        "{seen}"
    );
    let seen = announced(c, "the takeover, on the watcher's page", |t| {
        t.starts_with("AUTO ended")
    })
    .await;
    assert_eq!(
        seen,
        format!("AUTO ended: client {me} took over · assist back on")
    );
    c.close_window().await.unwrap();
    c.switch_to_window(main).await.unwrap();
}

/// One announcement at a time, for some seconds: then the top bar is as it was.
async fn the_announcement_goes(c: &fantoccini::Client) {
    let deadline = Instant::now() + Duration::from_secs(12);
    loop {
        let v = c
            .execute(
                r#"const s = window.tracksight.state, el = document.getElementById("mode-announce");
                   return { hidden: el.hidden, text: el.textContent, change: s.modeChange,
                            t: s.telemetry.t, since: performance.now() - s.lastTelemetryAt,
                            visible: document.visibilityState };"#,
                vec![],
            )
            .await
            .unwrap();
        if v["hidden"] == true {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the announcement is still on show after 12 s: {v}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// A goal on the road barrier (no path: the goal cell is an obstacle), with assist on: the
/// banner says "AUTO stopped: ... — pick a goal on open ground", the top bar that assist is
/// back, the Control card no longer says AUTO; driving by hand (S) withdraws the banner.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goal_auto_mode_cannot_reach_is_a_banner_with_what_to_do() {
    let d = Dashboard::open(facing_barrier(6.3)).await;
    let c = &d.c;
    d.take_control().await;
    keep_history(c, "mode-announce").await;
    click_id(c, "assist").await;
    announced(c, "assist on", |t| t.starts_with("ASSIST on")).await;
    // The top bar back to one line first: the map under the pointer stays where it is.
    wait_js(
        c,
        "the announcement to go",
        Duration::from_secs(15),
        "return document.getElementById('mode-announce').hidden ? true : null;",
    )
    .await;
    // The barrier's middle: its centre is at (9.5, 7.6).
    double_click_map(c, [9.5, 7.6]).await;
    let banner = wait_text_for(c, "banner", "the failure", Duration::from_secs(20), |t| {
        t.starts_with("AUTO stopped")
    })
    .await;
    assert_eq!(
        banner,
        "AUTO stopped: the goal cell is occupied by an obstacle — pick a goal on open ground"
    );
    let said = announced(c, "the failure", |t| t.starts_with("AUTO stopped")).await;
    assert!(said.ends_with("· assist back on"), "{said}");
    let status = wait_text(c, "control-status", "no AUTO", |t| !t.contains("AUTO")).await;
    assert!(status.contains("ASSIST on"), "{status}");
    let plan = wait_text(c, "plan-status", "the plan's failure", |t| {
        t.contains("pick a goal")
    })
    .await;
    eprintln!("banner: {banner}\ntop bar: {said}\nauto card: {plan}");
    d.screenshot("modes-no-path.png").await;
    // Backing away by hand: the banner has done its work.
    d.keys(keys().then(KeyAction::Down { value: 's' }).then(hold(800)))
        .await;
    wait_text(c, "banner", "the banner withdrawn", |t| {
        !t.starts_with("AUTO stopped")
    })
    .await;
    d.keys(keys().then(KeyAction::Up { value: 's' })).await;
    d.close().await;
}
