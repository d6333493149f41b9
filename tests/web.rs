//! The dashboard's pure modules, tested by node's own test runner (Node.js 20+).

/// The alert headline's hysteresis and wording (`web/headline.js`).
#[test]
fn the_alert_headline_holds_and_speaks_of_the_present() {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers/headline.test.mjs");
    let out = std::process::Command::new("node")
        .args(["--test", script])
        .output()
        .expect("node runs (Node.js is on the machine)");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("# fail 0") && !text.contains("# pass 0"),
        "{text}"
    );
}

/// The words of a change of mode and of auto mode's progress (`web/modewords.js`).
#[test]
fn mode_changes_say_who_did_them_and_auto_progress_is_live() {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers/modes.test.mjs");
    let out = std::process::Command::new("node")
        .args(["--test", script])
        .output()
        .expect("node runs (Node.js is on the machine)");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("# fail 0") && !text.contains("# pass 0"),
        "{text}"
    );
}
