//! The dashboard's pure modules, tested by node's own test runner (Node.js 20+).

/// Runs `tests/peers/{file}` with `node --test`: it must pass, and pass something.
fn node_test(file: &str) {
    let script = format!("{}/tests/peers/{file}", env!("CARGO_MANIFEST_DIR"));
    let out = std::process::Command::new("node")
        .args(["--test", &script])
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

/// The alert headline's wording (`web/headline.js`): the present said as the present.
#[test]
fn the_alert_headline_speaks_of_the_present() {
    node_test("headline.test.mjs");
}

/// The words of a change of mode and of auto mode's progress (`web/modewords.js`).
#[test]
fn mode_changes_say_who_did_them_and_auto_progress_is_live() {
    node_test("modes.test.mjs");
}
