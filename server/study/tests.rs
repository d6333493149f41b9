use super::report::{self, read, summarize, svg, table};
use super::*;

fn trial(condition: Condition, time_s: f64, collisions: u32, failures: u32) -> Trial {
    Trial {
        id: None,
        mission: "m".into(),
        condition,
        operator: "scripted".into(),
        seed: Some(1),
        time_s,
        found: 3,
        objects: 3,
        collisions,
        failures,
        end: "all_found".into(),
        reaction_s: Some(0.5),
        rating: None,
        comment: None,
        events: Vec::new(),
    }
}

#[test]
fn the_report_gives_mean_and_sample_deviation_per_condition_beside_the_seeds_table() {
    let trials = vec![
        trial(Condition::Baseline, 160.0, 2, 1),
        trial(Condition::Baseline, 176.0, 3, 2),
        trial(Condition::Assist, 80.0, 0, 0),
    ];
    let s = summarize(&trials, Condition::Baseline).unwrap();
    assert_eq!(s.trials, 2);
    assert!((s.mean.time_s - 168.0).abs() < 1e-9);
    // Sample standard deviation: sqrt(((160-168)^2 + (176-168)^2) / 1).
    assert!(
        (s.std.time_s - 128f64.sqrt()).abs() < 1e-9,
        "{}",
        s.std.time_s
    );
    assert!((s.mean.collisions - 2.5).abs() < 1e-9);
    assert!(summarize(&trials, Condition::Warn).is_none());
    let all = report::summaries(&trials);
    assert_eq!(all.len(), 2);
    let text = table(&all);
    assert!(
        text.contains("baseline (n=2)") && text.contains("assist (n=1)"),
        "{text}"
    );
    assert!(text.contains("2 min 48 s (11 s)"), "{text}");
    assert!(
        text.contains("seed: traditional") && text.contains("2 min 48 s (58 s)"),
        "{text}"
    );
    let picture = svg(&all);
    assert!(picture.starts_with("<svg") && picture.ends_with("</svg>"));
    assert_eq!(
        picture.matches("<rect").count(),
        1 + 3 * 4,
        "background and 4 bars a panel"
    );
}

#[test]
fn a_rating_line_rates_the_trial_it_names_and_bad_lines_are_named() {
    let mut t = trial(Condition::Warn, 90.0, 0, 0);
    t.id = Some("trial-7".into());
    let text = format!(
        "{}\n{{\"rating_for\": \"trial-7\", \"rating\": 4.5, \"comment\": \"the rumble\"}}\n",
        serde_json::to_string(&t).unwrap()
    );
    let got = read("a.jsonl", &text).unwrap();
    assert_eq!(got[0].rating, Some(4.5));
    assert_eq!(got[0].comment.as_deref(), Some("the rumble"));
    let s = summarize(&got, Condition::Warn).unwrap();
    assert_eq!(
        s.rating,
        Some(report::Rating {
            mean: 4.5,
            std: 0.0,
            n: 1
        })
    );
    let e = read("b.jsonl", "{\"rating_for\": \"nope\", \"rating\": 1}").unwrap_err();
    assert!(e.starts_with("b.jsonl:1: rating_for"), "{e}");
    let e = read("c.jsonl", "\n{\"mission\": 3}").unwrap_err();
    assert!(e.starts_with("c.jsonl:2: not a trial"), "{e}");
}

fn built_in(time_limit_s: Option<f64>) -> Setup {
    Setup {
        terrain: Arc::new(Terrain::builtin("disaster-site").unwrap().unwrap()),
        robot: Arc::new(RobotDescription::storm()),
        mission: None,
        ensemble: 1,
        time_limit_s,
    }
}

/// Per condition: (trials, collisions, failures, objects found, trials that found all).
fn run_conditions(setup: &Setup, trials: usize) -> [(usize, u32, u32, usize, usize); 3] {
    [Condition::Baseline, Condition::Warn, Condition::Assist].map(|c| {
        let ts = run(setup, c, trials, 1, 2, &|_, _| {}).unwrap();
        (
            ts.len(),
            ts.iter().map(|t| t.collisions).sum(),
            ts.iter().map(|t| t.failures).sum(),
            ts.iter().map(|t| t.found).sum(),
            ts.iter().filter(|t| t.found == t.objects).count(),
        )
    })
}

/// The scripted operator on the built-in mission cut to 200 s, the same two courses and
/// operators in each condition (seeds 1 and 2): with the assist, fewer collisions and fewer
/// failures than without any help. What warnings alone do is too small to show in two
/// trials (10 collisions against baseline's 9 here, 3.1 against 3.4 a trial over ten full
/// ones): the ten trials per condition, which take minutes even in release, are the
/// ignored test below.
#[test]
fn the_scripted_operator_collides_and_fails_less_with_the_assist() {
    let [base, warn, assist] = run_conditions(&built_in(Some(200.0)), 2);
    eprintln!("(trials, collisions, failures, found, all found): baseline {base:?}, warn {warn:?}, assist {assist:?}");
    assert!(
        base.1 > 0,
        "the course is hard enough to hit something: {base:?}"
    );
    assert!(
        assist.1 < base.1 && assist.2 < base.2,
        "assist {assist:?} vs baseline {base:?}"
    );
    // Every condition finds something: the first object is in view from the road (the
    // warned operator of seed 1, slowed by its warnings, reaches it only at 214 s).
    for c in [base, warn, assist] {
        assert!(c.3 >= 1, "{c:?}");
    }
}

/// Issue 23's check, ten trials per condition on the full 8-minute mission (seeds 1 to 10,
/// docs/study.md's table): all three objects found in most trials of every condition; warnings
/// and the assist with fewer collisions and fewer failures than baseline. About 2.5 minutes
/// in release on 2 cores: `cargo test --release --lib -- --ignored ten_trials`.
#[test]
#[ignore = "minutes of simulation: run with --release -- --ignored"]
fn ten_trials_per_condition_find_all_in_most_and_help_cuts_collisions_and_failures() {
    let [base, warn, assist] = run_conditions(&built_in(None), 10);
    eprintln!("(trials, collisions, failures, found, all found): baseline {base:?}, warn {warn:?}, assist {assist:?}");
    for c in [base, warn, assist] {
        assert!(c.4 * 2 > c.0, "all found in most trials: {c:?}");
    }
    for c in [warn, assist] {
        assert!(c.1 < base.1 && c.2 < base.2, "{c:?} vs baseline {base:?}");
    }
}
