//! Hand-over requests in the top bar (issue 43, item 8): two operators' pages, the
//! controller's and the one who asks, at a laptop's, a tablet's and a phone's size, with
//! their Control cards scrolled out of sight. Pictures: `tests/artifacts/handover-*.png`.

use super::layout_stress::{audit_into, viewport, SIZES};
use super::*;

/// A request's timeout: the product's, 30 s (the looks at each size take up to 20 s on a
/// loaded machine, and waiting costs nothing).
const TIMEOUT_S: f64 = 30.0;

/// The notice as the page shows it, once it is of `kind` (asked, waiting, watching, ended,
/// ended-bad): its text, the seconds its countdown says, the moment it counts down to (ms
/// since the epoch: both browsers share this machine's clock), whether it is wholly in the
/// viewport and on top at its centre and ends, whether its buttons show, and whether the
/// Control card is out of sight.
const NOTICE: &str = r#"const [kind] = arguments;
const n = document.getElementById("handover");
if (n.hidden || n.dataset.kind !== kind) return null;
const r = n.getBoundingClientRect();
const inView = r.width > 0 && r.height > 0 && r.top >= 0 && r.left >= 0 && r.bottom <= innerHeight && r.right <= innerWidth;
const onTop = [0.05, 0.5, 0.95].every((f) => {
  const el = document.elementFromPoint(r.left + f * r.width, r.top + r.height / 2);
  return !!el && n.contains(el);
});
const card = document.getElementById("control-card").getBoundingClientRect();
const side = document.getElementById("side-scroll").getBoundingClientRect();
const count = document.getElementById("handover-count").textContent;
const m = count.match(/· (\d+) s$/);
return {
  text: document.getElementById("handover-text").textContent,
  count: m ? Number(m[1]) : null,
  deadline: Date.now() + (window.tracksight.state.requestDeadlineAt - performance.now()),
  inView, onTop,
  buttons: !document.getElementById("handover-buttons").hidden,
  cardAway: card.bottom <= Math.max(side.top, 0) || card.top >= Math.min(side.bottom, innerHeight),
};"#;

/// Waits up to `limit` for the notice of `kind`.
async fn notice(c: &fantoccini::Client, kind: &str, limit: Duration) -> serde_json::Value {
    let deadline = Instant::now() + limit;
    loop {
        let v = c
            .execute(NOTICE, vec![serde_json::json!(kind)])
            .await
            .unwrap();
        if !v.is_null() {
            return v;
        }
        let now = c
            .execute(
                "const n = document.getElementById('handover'); return [n.hidden, n.dataset.kind || null, n.textContent];",
                vec![],
            )
            .await
            .unwrap();
        assert!(
            Instant::now() < deadline,
            "waited {limit:?} for the {kind} notice; the notice (hidden, kind, text) is {now}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Waits up to `limit_s` for the notice to have said `text` (since [`keep_history`]).
async fn said(c: &fantoccini::Client, text: &str, limit_s: f64) {
    let deadline = Instant::now() + Duration::from_secs_f64(limit_s);
    loop {
        let seen = history(c, "handover-text").await;
        if seen.iter().any(|t| t == text) {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "the notice never said {text:?}; it said {seen:?}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The side panel scrolled to its end, as an operator who looked at the research cards
/// leaves it: the Control card out of sight.
async fn scroll_away(c: &fantoccini::Client) {
    c.execute(
        "const s = document.getElementById('side-scroll'); s.scrollTop = s.scrollHeight; document.scrollingElement.scrollTop = 0;",
        vec![],
    )
    .await
    .unwrap();
}

/// A dashboard on `server` whose operator gives `name`.
async fn operator(server: &Server, name: &str) -> (Driver, fantoccini::Client) {
    let (driver, c) = browser().await;
    c.goto(&server.url("/")).await.unwrap();
    wait_text(&c, "ws-state", "a connection", |t| t.contains("connected")).await;
    wait_text(&c, "link-state", "a live robot", |t| t.contains("live")).await;
    c.find(Locator::Id("operator-name"))
        .await
        .unwrap()
        .send_keys(&format!("{name}\u{E004}"))
        .await
        .unwrap();
    (driver, c)
}

/// Alice controls, Bob (who also calls himself Alice: he is shown as "Alice (2)") asks for
/// control at each size, his and her Control cards scrolled away: on her page the top bar
/// says "Alice (2) asks for control · N s" with Give control and Keep control, on his "You
/// asked for control: waiting for alice to answer · N s", in view, covered by nothing, the
/// two countdowns agreeing and running down. At the laptop's size she keeps control and he
/// is told; at the tablet's the request expires unanswered and both are told; at the
/// phone's she gives control and he has it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_for_control_is_a_top_bar_notice_with_its_countdown_at_every_size() {
    assert_eq!(
        tracksight::runtime::REQUEST_TIMEOUT.as_secs_f64(),
        TIMEOUT_S
    );
    let server = Server::start(flat()).await;
    let (_alice_driver, alice) = operator(&server, "alice").await;
    click_id(&alice, "take-control").await;
    wait_text(&alice, "control-status", "control", |t| {
        t.contains("You are in control")
    })
    .await;
    let (_bob_driver, bob) = operator(&server, "Alice").await;
    // The name is taken (whatever the case): Bob goes by another, and is told.
    let note = wait_text(&bob, "name-note", "the suffix said", |t| !t.is_empty()).await;
    assert_eq!(
        note,
        r#"Another operator goes by "Alice": you are shown as "Alice (2)""#
    );
    wait_text(&bob, "control-status", "alice in control", |t| {
        t.starts_with("Watching: alice is in control")
    })
    .await;
    let mut wrong = vec![];
    for (i, (w, h)) in SIZES.into_iter().enumerate() {
        viewport(&alice, w, h).await;
        viewport(&bob, w, h).await;
        wait_text(&bob, "take-control", "the ask button", |t| {
            t == "Ask for control"
        })
        .await;
        click_id(&bob, "take-control").await;
        let asked = Instant::now();
        scroll_away(&alice).await;
        scroll_away(&bob).await;
        the_request_shows_on_both_pages(&alice, &bob, (w, h), asked, &mut wrong).await;
        // What each page says once the request ends (the notice says it for 8 s, which a
        // loaded machine's WebDriver round trips can outlast: each text it showed is kept).
        keep_history(&alice, "handover-text").await;
        keep_history(&bob, "handover-text").await;
        if i != 1 {
            ask_again_after_a_refusal(&alice, &bob).await;
        }
        the_request_ends(i, &alice, &bob, (w, h), asked).await;
    }
    alice.close().await.unwrap();
    bob.close().await.unwrap();
    server.stop().await.unwrap();
    assert!(
        wrong.is_empty(),
        "the request notice is out of view, covered or clipped:\n{}",
        wrong.join("\n")
    );
}

/// The request on both pages, their Control cards scrolled away: the notice's texts, in view
/// and on top (or noted in `wrong`), the two countdowns agreeing and running down.
async fn the_request_shows_on_both_pages(
    alice: &fantoccini::Client,
    bob: &fantoccini::Client,
    (w, h): (u32, u32),
    asked: Instant,
    wrong: &mut Vec<String>,
) {
    let to_her = notice(alice, "asked", Duration::from_secs(10)).await;
    let to_him = notice(bob, "waiting", Duration::from_secs(10)).await;
    eprintln!("{w} x {h}: to alice {to_her}, to bob {to_him}");
    assert_eq!(to_her["text"], "Alice (2) asks for control", "{to_her}");
    assert_eq!(
        to_him["text"], "You asked for control: waiting for alice to answer",
        "{to_him}"
    );
    for (who, n) in [("alice", &to_her), ("bob", &to_him)] {
        if n["inView"] != true || n["onTop"] != true {
            wrong.push(format!(
                "{w} x {h}: {who}'s notice not wholly in view and on top: {n}"
            ));
        }
        assert_eq!(
            n["cardAway"], true,
            "{w} x {h}: {who}'s Control card is still in sight: {n}"
        );
    }
    assert_eq!(to_her["buttons"], true, "{to_her}");
    assert_eq!(to_him["buttons"], false, "{to_him}");
    // Both count down to the server's deadline: the same moment, within what the two
    // messages' trips differ by (half a second on a loaded machine), TIMEOUT_S after
    // the ask.
    let (ca, cb) = (
        to_her["count"].as_f64().unwrap(),
        to_him["count"].as_f64().unwrap(),
    );
    let (da, db) = (
        to_her["deadline"].as_f64().unwrap(),
        to_him["deadline"].as_f64().unwrap(),
    );
    assert!(
        (da - db).abs() < 1500.0,
        "{w} x {h}: alice counts down to {da}, bob to {db} (ms since the epoch)"
    );
    let asked_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
        * 1000.0
        - asked.elapsed().as_secs_f64() * 1000.0;
    let after = (da - asked_ms) / 1000.0;
    assert!(
        (TIMEOUT_S - 5.0..=TIMEOUT_S + 0.5).contains(&after),
        "{w} x {h}: the countdown ends {after:.2} s after the ask"
    );
    // The countdown runs.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let later = notice(alice, "asked", Duration::from_secs(1)).await;
    let later_b = notice(bob, "waiting", Duration::from_secs(1)).await;
    assert!(
        later["count"].as_f64().unwrap() < ca && later_b["count"].as_f64().unwrap() < cb,
        "{w} x {h}: the countdown did not run: {ca} -> {later}, {cb} -> {later_b}"
    );
    // Nothing covers or cuts the notice, and it covers nothing, on either page.
    audit_into(
        alice,
        (w, h),
        "asked for control",
        &["#handover"],
        &format!("handover-asked-{w}x{h}.png"),
        wrong,
    )
    .await;
    audit_into(
        bob,
        (w, h),
        "waiting for an answer",
        &["#handover"],
        &format!("handover-waiting-{w}x{h}.png"),
        wrong,
    )
    .await;
    eprintln!(
        "{w} x {h}: looked {:.1} s after the ask",
        asked.elapsed().as_secs_f64()
    );
}

/// Alice refuses the first request (if it has not expired meanwhile) and Bob asks again:
/// the answer is to a fresh request, answered as soon as it shows.
async fn ask_again_after_a_refusal(alice: &fantoccini::Client, bob: &fantoccini::Client) {
    // The looks can take most of the 30 s on a loaded machine: the answer is to a
    // fresh request, answered as soon as it shows. The first one is refused (if it
    // has not expired meanwhile).
    alice
        .execute(
            "const n = document.getElementById('handover'); if (!n.hidden && n.dataset.kind === 'asked') document.getElementById('handover-keep').click();",
            vec![],
        )
        .await
        .unwrap();
    wait_text(bob, "take-control", "asking again possible", |t| {
        t == "Ask for control"
    })
    .await;
    click_id(bob, "take-control").await;
    scroll_away(bob).await;
    notice(alice, "asked", Duration::from_secs(10)).await;
    keep_history(alice, "handover-text").await;
    keep_history(bob, "handover-text").await;
}

/// How the `i`th request ends, and what both are told: kept (0), expired unanswered (1),
/// given (2).
async fn the_request_ends(
    i: usize,
    alice: &fantoccini::Client,
    bob: &fantoccini::Client,
    (w, h): (u32, u32),
    asked: Instant,
) {
    match i {
        0 => {
            // Keep control, from the notice (no scrolling needed to reach it).
            click_id(alice, "handover-keep").await;
            said(bob, "alice kept control: your request was refused", 10.0).await;
            said(
                alice,
                "You kept control: Alice (2)'s request was refused",
                10.0,
            )
            .await;
        }
        1 => {
            // Unanswered: refused by itself at the deadline, both told why.
            said(
                bob,
                "Your request expired after 30 s unanswered: alice kept control",
                TIMEOUT_S + 5.0,
            )
            .await;
            let waited = asked.elapsed();
            assert!(
                waited.as_secs_f64() > TIMEOUT_S - 1.0,
                "expired {waited:?} after asking"
            );
            let png = bob.screenshot().await.unwrap();
            std::fs::write(
                artifacts().join(format!("handover-expired-{w}x{h}.png")),
                &png,
            )
            .unwrap();
            said(
                alice,
                "Alice (2)'s request expired after 30 s unanswered: you kept control",
                5.0,
            )
            .await;
        }
        _ => {
            click_id(alice, "handover-give").await;
            said(bob, "alice handed control to you", 10.0).await;
            let png = bob.screenshot().await.unwrap();
            std::fs::write(
                artifacts().join(format!("handover-given-{w}x{h}.png")),
                &png,
            )
            .unwrap();
            wait_text(bob, "control-status", "control handed over", |t| {
                t.starts_with("You are in control")
            })
            .await;
            said(alice, "You handed control to Alice (2)", 10.0).await;
            wait_text(alice, "control-status", "watching", |t| {
                t.starts_with("Watching: Alice (2) is in control")
            })
            .await;
        }
    }
}
