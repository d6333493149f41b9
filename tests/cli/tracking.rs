//! Tracking as a user measures it: ADRC against PD on the material pads, and `tracksight
//! eval-tracking`'s plot and refusals.

use super::{json_of, refused};

/// The seed's slip experiment (5.4, Fig. 5.8) on the four pads, for squares of 2 to 5 m:
/// both controllers complete the square; ADRC's mean cross-track error is at least 25 %
/// below PD's on at least three pads and never more than 5 % above it on the fourth.
#[test]
fn adrc_beats_pd_on_the_material_pads_for_any_square_from_2_to_5_m() {
    let pads = ["pad-asphalt", "pad-vinyl", "pad-turf", "pad-grass-gravel"];
    for side in ["2", "3.3", "4.1", "5"] {
        let results: Vec<(String, f64)> = std::thread::scope(|s| {
            let handles: Vec<_> = pads
                .iter()
                .map(|pad| {
                    s.spawn(move || {
                        let d = json_of(&[
                            "eval-tracking",
                            "--terrain",
                            pad,
                            "--controller",
                            "both",
                            "--square",
                            side,
                        ]);
                        assert_eq!(d["pd"]["completed"], true, "{pad} {side} m: {d}");
                        assert_eq!(d["adrc"]["completed"], true, "{pad} {side} m: {d}");
                        (pad.to_string(), d["mcte_reduction"].as_f64().unwrap())
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let better = results.iter().filter(|(_, r)| *r >= 0.25).count();
        assert!(better >= 3, "{side} m square: MCTE reductions {results:?}");
        assert!(
            results.iter().all(|(_, r)| *r >= -0.05),
            "{side} m square: ADRC worse somewhere: {results:?}"
        );
    }
}

#[test]
fn eval_tracking_writes_the_plot_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("turf.svg");
    let d = json_of(&[
        "eval-tracking",
        "--terrain",
        "pad-turf",
        "--controller",
        "adrc",
        "--square",
        "2",
        "--trials",
        "2",
        "--plot",
        svg.to_str().unwrap(),
    ]);
    assert_eq!(d["trials"], 2);
    for k in ["completed", "mcte", "energy", "time", "mcte_std"] {
        assert!(!d[k].is_null(), "{k} missing: {d}");
    }
    // The EKF is configurable from a file; a bad value is refused by name.
    let good = dir.path().join("ekf.json");
    std::fs::write(&good, r#"{"r": [0.002, 0.002, 0.0003], "q_aug": 1e-3}"#).unwrap();
    let d2 = json_of(&[
        "eval-tracking",
        "--terrain",
        "pad-turf",
        "--controller",
        "adrc",
        "--square",
        "2",
        "--ekf-config",
        good.to_str().unwrap(),
    ]);
    assert_eq!(d2["completed"], true, "{d2}");
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, r#"{"r": [0.002, -1, 0.0003]}"#).unwrap();
    let err = refused(&[
        "eval-tracking",
        "--terrain",
        "pad-turf",
        "--controller",
        "adrc",
        "--square",
        "2",
        "--ekf-config",
        bad.to_str().unwrap(),
    ]);
    assert!(err.contains("r[1]"), "{err}");
    std::fs::write(&bad, r#"{"qq": 1}"#).unwrap();
    let err = refused(&["serve", "--ekf-config", bad.to_str().unwrap()]);
    assert!(err.contains("qq"), "{err}");
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.starts_with("<svg") && text.contains("MCTE") && text.matches("<path").count() >= 3
    );
    for args in [
        &[
            "eval-tracking",
            "--terrain",
            "pad-turf",
            "--controller",
            "adrc",
            "--square",
            "9",
        ][..],
        &[
            "eval-tracking",
            "--terrain",
            "pad-turf",
            "--controller",
            "adrc",
            "--square",
            "2",
            "--plot",
            "x.png",
        ],
        &[
            "eval-tracking",
            "--terrain",
            "pad-turf",
            "--controller",
            "fuzzy",
            "--square",
            "2",
        ],
    ] {
        refused(args);
    }
}
