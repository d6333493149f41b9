use super::paired::{self, pairing};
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
    assert!(!picture.contains("Paired by seed"), "{picture}");
    let picture = paired::svg(&all, &pairing(&trials));
    assert!(picture.contains("Paired by seed") && picture.ends_with("</svg>"));
    assert_eq!(
        picture.matches("<rect").count(),
        1 + 3 * 4,
        "background and 4 bars a panel"
    );
}

/// A trial of `condition` on mission `mission` with `seed`.
fn seeded(condition: Condition, mission: &str, seed: Option<u64>, time_s: f64) -> Trial {
    let mut t = trial(condition, time_s, 1, 0);
    t.mission = mission.into();
    t.seed = seed;
    t
}

#[test]
fn trials_pair_by_mission_and_seed_and_what_pairs_with_nothing_is_left_out_and_counted() {
    use Condition::*;
    let trials = vec![
        seeded(Baseline, "m", Some(1), 100.0),
        // Two trials of a seed in a condition: their mean, 110 s.
        seeded(Baseline, "m", Some(2), 100.0),
        seeded(Baseline, "m", Some(2), 120.0),
        seeded(Baseline, "m", Some(3), 90.0),
        // Seed 2 of another mission is another course: nothing to pair with.
        seeded(Baseline, "other", Some(2), 500.0),
        seeded(Assist, "m", Some(2), 100.0),
        seeded(Assist, "m", Some(3), 70.0),
        seeded(Assist, "m", Some(4), 10.0),
        seeded(Assist, "m", None, 10.0),
        // Warn's only seed has no baseline trial: no pairs, no row.
        seeded(Warn, "m", Some(9), 10.0),
    ];
    let p = pairing(&trials);
    assert_eq!(p.differences.len(), 1, "{p:?}");
    let d = &p.differences[0];
    assert_eq!((d.condition, d.n), (Assist, 2));
    // (100 - 110 + 70 - 90) / 2.
    assert!((d.time_s.mean + 15.0).abs() < 1e-9, "{d:?}");
    assert_eq!(d.collisions.mean, 0.0);
    assert_eq!(p.unseeded, 1);
    // Baseline's seed 1 and other mission's seed 2, assist's seed 4, warn's seed 9.
    assert_eq!(p.unpaired, 4);
    let text = paired::table(&p);
    assert!(
        text.contains("Paired by seed (condition − baseline), mean [95 % CI]")
            && text.contains("assist − baseline")
            && !text.contains("warn − baseline"),
        "{text}"
    );
    assert!(
        text.contains("1 trial without a seed, 4 trials whose mission and seed"),
        "{text}"
    );
}

/// Twelve courses, assist 10 s faster on each give or take 0.5 s, and one collision fewer.
fn ten_seconds_faster() -> Vec<Trial> {
    (1..=12u64)
        .flat_map(|s| {
            let base = 100.0 + (s * 7 % 50) as f64;
            let wobble = (s % 3) as f64 * 0.5 - 0.5;
            let mut b = seeded(Condition::Baseline, "m", Some(s), base);
            b.collisions = 2;
            let a = seeded(Condition::Assist, "m", Some(s), base - 10.0 + wobble);
            [b, a]
        })
        .collect()
}

#[test]
fn a_known_difference_is_the_mean_and_its_interval_holds_it_and_not_zero() {
    let p = pairing(&ten_seconds_faster());
    let d = &p.differences[0];
    assert_eq!((d.condition, d.n), (Condition::Assist, 12));
    assert!((d.time_s.mean + 10.0).abs() < 1e-9, "{d:?}");
    assert!(
        d.time_s.contains(-10.0) && !d.time_s.contains(0.0),
        "{:?}",
        d.time_s
    );
    assert!(d.time_s.hi - d.time_s.lo < 1.0, "{:?}", d.time_s);
    // No spread: the interval is the point.
    for i in [d.collisions, d.incidents] {
        assert_eq!((i.mean, i.lo, i.hi), (-1.0, -1.0, -1.0));
    }
    for i in d.figures() {
        assert!(i.lo <= i.hi && i.contains(i.mean), "{i:?}");
    }
    assert!(
        paired::table(&p).contains("-10.0 ["),
        "{}",
        paired::table(&p)
    );
}

#[test]
fn the_intervals_hold_the_mean_and_the_report_is_the_same_every_time() {
    // Spread out, skewed differences.
    let trials: Vec<Trial> = (1..=7u64)
        .flat_map(|s| {
            let mut b = seeded(Condition::Baseline, "m", Some(s), 100.0);
            b.collisions = (s * s % 5) as u32;
            b.failures = (s % 2) as u32;
            let mut w = seeded(
                Condition::Warn,
                "m",
                Some(s),
                100.0 + (s * s * 13 % 90) as f64,
            );
            w.found = (s % 4) as usize;
            [b, w]
        })
        .collect();
    let p = pairing(&trials);
    assert_eq!(p.differences[0].n, 7);
    for i in p.differences[0].figures() {
        assert!(i.lo <= i.hi && i.contains(i.mean), "{i:?}");
    }
    assert!(p.differences[0].time_s.hi > p.differences[0].time_s.lo);
    assert_eq!(pairing(&trials), p);
    let mut reversed = trials.clone();
    reversed.reverse();
    assert_eq!(
        pairing(&reversed),
        p,
        "the order of the trials does not matter"
    );
    let all = report::summaries(&trials);
    assert_eq!(paired::table(&pairing(&trials)), paired::table(&p));
    assert_eq!(paired::svg(&all, &pairing(&trials)), paired::svg(&all, &p));
}

#[test]
fn one_pair_collapses_the_interval_and_none_gives_no_row_and_no_panic() {
    let one = vec![
        seeded(Condition::Baseline, "m", Some(5), 120.0),
        seeded(Condition::Warn, "m", Some(5), 95.0),
    ];
    let p = pairing(&one);
    let d = &p.differences[0];
    assert_eq!(d.n, 1);
    assert_eq!(
        (d.time_s.mean, d.time_s.lo, d.time_s.hi),
        (-25.0, -25.0, -25.0)
    );
    assert!(paired::table(&p).contains("-25.0 [-25.0, -25.0]"));

    let only_baseline = vec![seeded(Condition::Baseline, "m", Some(5), 120.0)];
    for trials in [&only_baseline[..], &[]] {
        let p = pairing(trials);
        assert!(p.differences.is_empty(), "{p:?}");
        let text = paired::table(&p);
        assert!(
            text.contains("no mission and seed has trials in baseline"),
            "{text}"
        );
        assert_eq!(paired::svg_panel(&p, 0.0), (0.0, String::new()));
        let picture = paired::svg(&report::summaries(trials), &p);
        assert!(picture.ends_with("</svg>") && !picture.contains("Paired by seed"));
    }
    assert_eq!(pairing(&only_baseline).unpaired, 1);
    let json = serde_json::to_value(pairing(&one)).unwrap();
    assert_eq!(json["differences"][0]["time_s"]["lo"], -25.0);
    assert_eq!(json["differences"][0]["n"], 1);
}

#[test]
fn a_figure_that_is_not_a_number_shows_as_a_dash_without_a_panic() {
    let trials = vec![
        seeded(Condition::Baseline, "m", Some(1), f64::NAN),
        seeded(Condition::Assist, "m", Some(1), 90.0),
        seeded(Condition::Baseline, "m", Some(2), f64::INFINITY),
        seeded(Condition::Assist, "m", Some(2), f64::INFINITY),
    ];
    let p = pairing(&trials);
    assert_eq!(p.differences[0].n, 2);
    assert!(p.differences[0].time_s.mean.is_nan());
    assert!(
        paired::table(&p).contains("- [-, -]"),
        "{}",
        paired::table(&p)
    );
    let picture = paired::svg(&report::summaries(&trials), &p);
    assert!(
        picture.ends_with("</svg>") && !picture.contains("NaN"),
        "{picture}"
    );
    serde_json::to_string(&p).unwrap();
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
        profile: None,
    }
}

/// Per condition: (trials, collisions, failures, objects found, trials that found all, the
/// trials' summed time to find all, the limit where they did not).
fn run_conditions(setup: &Setup, trials: usize) -> [(usize, u32, u32, usize, usize, f64); 3] {
    [Condition::Baseline, Condition::Warn, Condition::Assist].map(|c| {
        let ts = run(setup, c, trials, 1, 2, &|_, _| {}).unwrap();
        (
            ts.len(),
            ts.iter().map(|t| t.collisions).sum(),
            ts.iter().map(|t| t.failures).sum(),
            ts.iter().map(|t| t.found).sum(),
            ts.iter().filter(|t| t.found == t.objects).count(),
            ts.iter().map(|t| t.time_s).sum(),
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
    eprintln!("(trials, collisions, failures, found, all found, time): baseline {base:?}, warn {warn:?}, assist {assist:?}");
    assert!(
        base.1 > 0,
        "the course is hard enough to hit something: {base:?}"
    );
    assert!(
        assist.1 < base.1 && assist.2 < base.2,
        "assist {assist:?} vs baseline {base:?}"
    );
    // Every condition finds something: the first object is in view from the road.
    for c in [base, warn, assist] {
        assert!(c.3 >= 1, "{c:?}");
    }
    // Safer without being slower (issue 48): the assist finds as many objects, and its
    // trials take no longer than 110 % of baseline's (a trial that does not find all three
    // counts the whole 200 s).
    assert!(
        assist.3 >= base.3,
        "found: assist {assist:?} vs baseline {base:?}"
    );
    assert!(
        assist.5 <= 1.1 * base.5,
        "time: assist {assist:?} vs baseline {base:?}"
    );
}

/// Issue 23's check, ten trials per condition on the full 8-minute mission (seeds 1 to 10,
/// docs/study.md's table): all three objects found in most trials of every condition; warnings
/// and the assist with fewer collisions and fewer failures than baseline. About 2.5 minutes
/// in release on 2 cores: `cargo test --release --lib -- --ignored ten_trials`.
#[test]
#[ignore = "minutes of simulation: run with --release -- --ignored"]
fn ten_trials_per_condition_find_all_in_most_and_help_cuts_collisions_and_failures() {
    let [base, warn, assist] = run_conditions(&built_in(None), 10);
    eprintln!("(trials, collisions, failures, found, all found, time): baseline {base:?}, warn {warn:?}, assist {assist:?}");
    for c in [base, warn, assist] {
        assert!(c.4 * 2 > c.0, "all found in most trials: {c:?}");
    }
    for c in [warn, assist] {
        assert!(c.1 < base.1 && c.2 < base.2, "{c:?} vs baseline {base:?}");
    }
}
