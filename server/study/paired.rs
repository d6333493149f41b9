//! Paired differences by seed: each condition against baseline, trial for trial on the same
//! course with the same operator (the same mission and seed), each with a percentile
//! bootstrap interval; as text and as a panel under Table 7.1's SVG.

use super::report::{self, aligned, colour, Summary, SEED_PROPOSED, SEED_TRADITIONAL};
use super::Trial;
use crate::mission::Condition;
use rand::{rngs::StdRng, Rng, SeedableRng};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Bootstrap resamples of the pairs per interval.
pub const RESAMPLES: usize = 10_000;
/// The intervals' confidence level.
pub const LEVEL: f64 = 0.95;
/// The bootstrap's fixed seed (each condition's draws start from it xor the condition's
/// index), so that a report is the same every time it is made.
const BOOTSTRAP_SEED: u64 = 0x7ab1_e071_5eed;

/// The conditions compared with baseline, in order.
const COMPARED: [Condition; 2] = [Condition::Warn, Condition::Assist];

/// A mean difference and its interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    pub mean: f64,
    /// The interval's ends: the bootstrap means' 2.5 and 97.5 percentiles.
    pub lo: f64,
    pub hi: f64,
}

impl Interval {
    /// Whether `v` lies in the interval (its ends included).
    pub fn contains(&self, v: f64) -> bool {
        self.lo <= v && v <= self.hi
    }
}

/// One condition against baseline: the mean over the pairs of condition − baseline.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Paired {
    pub condition: Condition,
    /// Pairs: (mission, seed)s with trials in both conditions.
    pub n: usize,
    /// Time to find all objects (s).
    pub time_s: Interval,
    /// Objects found.
    pub found: Interval,
    pub collisions: Interval,
    pub failures: Interval,
    /// Collisions and failures together.
    pub incidents: Interval,
}

impl Paired {
    /// The five figures in the order of [`FIGURES`].
    pub fn figures(&self) -> [Interval; 5] {
        [
            self.time_s,
            self.found,
            self.collisions,
            self.failures,
            self.incidents,
        ]
    }
}

/// Every condition with pairs against baseline, and what was left out.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pairing {
    /// Warn, then assist; a condition without a pair has none.
    pub differences: Vec<Paired>,
    /// Trials without a seed: left out.
    pub unseeded: usize,
    /// Seeded trials that nothing pairs with (baseline's with no warn or assist trial of
    /// the same mission and seed, the others' with no baseline one): left out.
    pub unpaired: usize,
    pub resamples: usize,
    pub level: f64,
}

/// The figures: label, unit, digits in the text.
pub const FIGURES: [(&str, &str, usize); 5] = [
    ("time to find all", "s", 1),
    ("objects found", "", 2),
    ("collisions", "", 2),
    ("failures", "", 2),
    ("collisions + failures", "", 2),
];

/// The seed's difference, proposed − traditional, per figure (objects found not given).
pub fn seed_difference() -> [Option<f64>; 5] {
    let d = |k: usize| SEED_PROPOSED[k].0 - SEED_TRADITIONAL[k].0;
    [Some(d(0)), None, Some(d(1)), Some(d(2)), Some(d(1) + d(2))]
}

/// A trial's five figures.
fn figures(t: &Trial) -> [f64; 5] {
    let (c, f) = (f64::from(t.collisions), f64::from(t.failures));
    [t.time_s, t.found as f64, c, f, c + f]
}

/// A course and operator: mission and seed.
type Key<'a> = (&'a str, u64);

/// A condition's seeded trials by (mission, seed): the mean of each figure.
fn by_seed(trials: &[Trial], condition: Condition) -> BTreeMap<Key<'_>, [f64; 5]> {
    let mut sums: BTreeMap<Key<'_>, ([f64; 5], usize)> = BTreeMap::new();
    for t in trials.iter().filter(|t| t.condition == condition) {
        let Some(seed) = t.seed else { continue };
        let e = sums
            .entry((t.mission.as_str(), seed))
            .or_insert(([0.0; 5], 0));
        for (s, v) in e.0.iter_mut().zip(figures(t)) {
            *s += v;
        }
        e.1 += 1;
    }
    sums.into_iter()
        .map(|(k, (s, n))| (k, s.map(|v| v / n as f64)))
        .collect()
}

/// Warn and assist against baseline, paired by mission and seed.
pub fn pairing(trials: &[Trial]) -> Pairing {
    let base = by_seed(trials, Condition::Baseline);
    let compared = COMPARED.map(|c| (c, by_seed(trials, c)));
    let mut differences = Vec::new();
    for (i, (condition, seeds)) in compared.iter().enumerate() {
        let diffs: Vec<[f64; 5]> = seeds
            .iter()
            .filter_map(|(k, v)| base.get(k).map(|b| std::array::from_fn(|j| v[j] - b[j])))
            .collect();
        if diffs.is_empty() {
            continue;
        }
        let [time_s, found, collisions, failures, incidents] =
            bootstrap(&diffs, BOOTSTRAP_SEED ^ i as u64);
        differences.push(Paired {
            condition: *condition,
            n: diffs.len(),
            time_s,
            found,
            collisions,
            failures,
            incidents,
        });
    }
    let unpaired = trials
        .iter()
        .filter(|t| {
            let Some(seed) = t.seed else { return false };
            let k = (t.mission.as_str(), seed);
            match t.condition {
                Condition::Baseline => !compared.iter().any(|(_, m)| m.contains_key(&k)),
                _ => !base.contains_key(&k),
            }
        })
        .count();
    Pairing {
        differences,
        unseeded: trials.iter().filter(|t| t.seed.is_none()).count(),
        unpaired,
        resamples: RESAMPLES,
        level: LEVEL,
    }
}

/// The mean of each figure over `diffs` (not empty), and its percentile bootstrap interval:
/// [`RESAMPLES`] resamples of the pairs with replacement, drawn from `seed`.
fn bootstrap(diffs: &[[f64; 5]], seed: u64) -> [Interval; 5] {
    let n = diffs.len().max(1);
    let mean_of = |picks: &mut dyn Iterator<Item = usize>| {
        let mut s = [0.0; 5];
        for d in picks.filter_map(|i| diffs.get(i)) {
            for (s, v) in s.iter_mut().zip(d) {
                *s += v;
            }
        }
        s.map(|v| v / n as f64)
    };
    let means = mean_of(&mut (0..n));
    let mut rng = StdRng::seed_from_u64(seed);
    let mut draws: [Vec<f64>; 5] = std::array::from_fn(|_| Vec::with_capacity(RESAMPLES));
    for _ in 0..RESAMPLES {
        let m = mean_of(&mut (0..n).map(|_| rng.random_range(0..n)));
        for (d, v) in draws.iter_mut().zip(m) {
            d.push(v);
        }
    }
    let tail = (1.0 - LEVEL) / 2.0;
    std::array::from_fn(|j| {
        let d = &mut draws[j];
        d.sort_by(f64::total_cmp);
        Interval {
            mean: means[j],
            lo: quantile(d, tail),
            hi: quantile(d, 1.0 - tail),
        }
    })
}

/// The `q` quantile of `sorted`, interpolated between neighbours (NaN when empty).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let Some(last) = sorted.len().checked_sub(1) else {
        return f64::NAN;
    };
    let pos = q.clamp(0.0, 1.0) * last as f64;
    let (i, frac) = (pos.floor() as usize, pos.fract());
    let a = sorted[i.min(last)];
    let b = sorted[(i + 1).min(last)];
    if frac == 0.0 {
        a
    } else {
        a + (b - a) * frac
    }
}

/// A number with `digits` decimals (no `-0.00`), `-` if not finite.
fn num(v: f64, digits: usize) -> String {
    if !v.is_finite() {
        return "-".into();
    }
    let s = format!("{v:.digits$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

/// `mean [lo, hi]`.
fn interval(i: Interval, digits: usize) -> String {
    format!(
        "{} [{}, {}]",
        num(i.mean, digits),
        num(i.lo, digits),
        num(i.hi, digits)
    )
}

/// `1 trial` or `2 trials`.
fn trials(n: usize) -> String {
    format!("{n} trial{}", if n == 1 { "" } else { "s" })
}

/// The paired table as text: one row per figure, one column per condition compared with
/// baseline, then the seed's difference; what was left out under it.
pub fn table(p: &Pairing) -> String {
    let mut out = format!(
        "\nPaired by seed (condition − baseline), mean [{:.0} % CI]\n",
        p.level * 100.0
    );
    if p.differences.is_empty() {
        out.push_str("no mission and seed has trials in baseline and in warn or assist\n");
    } else {
        let mut head = vec![String::new()];
        head.extend(
            p.differences
                .iter()
                .map(|d| format!("{} − baseline", d.condition.name())),
        );
        head.push("seed: proposed − traditional".into());
        let mut n = vec!["pairs (seeds)".to_string()];
        n.extend(p.differences.iter().map(|d| d.n.to_string()));
        n.push("6 operators".into());
        let mut rows = vec![head, n];
        for (k, ((label, unit, digits), seed)) in FIGURES.iter().zip(seed_difference()).enumerate()
        {
            let mut r = vec![if unit.is_empty() {
                label.to_string()
            } else {
                format!("{label} ({unit})")
            }];
            r.extend(
                p.differences
                    .iter()
                    .map(|d| interval(d.figures()[k], *digits)),
            );
            r.push(seed.map_or("-".into(), |s| num(s, *digits)));
            rows.push(r);
        }
        out.push_str(&aligned(&rows));
    }
    // A String write cannot fail.
    writeln!(
        out,
        "left out of the pairing: {} without a seed, {} whose mission and seed nothing pairs with",
        trials(p.unseeded),
        trials(p.unpaired)
    )
    .ok();
    // A String write cannot fail.
    writeln!(
        out,
        "(a seed's trials in one condition are averaged; intervals: percentile bootstrap over the pairs, {} resamples, fixed seed)",
        p.resamples
    )
    .ok();
    out
}

/// The plot's left and right ends, and where the numbers go.
const PLOT: (f64, f64, f64) = (200.0, 630.0, 642.0);
/// A line's height in the panel.
const LINE_H: f64 = 14.0;

/// The height of a figure's row of `lines` lines (one per condition, then the seed's).
fn row_height(lines: usize) -> f64 {
    lines as f64 * LINE_H + 30.0
}

/// Table 7.1's SVG with the paired panel under it (if there are pairs).
pub fn svg(summaries: &[Summary], p: &Pairing) -> String {
    let (height, panel) = svg_panel(p, report::SVG_HEIGHT);
    report::svg_with(summaries, height, &panel)
}

/// The paired panel, from `y0` down, and its height (nothing without pairs): per figure,
/// each condition's mean difference as a dot on its interval's bar, the seed's difference
/// as a hollow ring, a dashed zero line.
pub fn svg_panel(p: &Pairing, y0: f64) -> (f64, String) {
    let mut out = String::new();
    if p.differences.is_empty() {
        return (0.0, out);
    }
    let row_h = row_height(p.differences.len() + 1);
    let ns: Vec<String> = p
        .differences
        .iter()
        .map(|d| format!("{} n={}", d.condition.name(), d.n))
        .collect();
    // A String write cannot fail.
    write!(
        out,
        r##"<line x1="12" y1="{:.1}" x2="768" y2="{:.1}" stroke="#ccc"/><text x="12" y="{:.1}" font-size="15" font-weight="bold">Paired by seed (condition − baseline): mean, {:.0} % interval ({})</text>"##,
        y0 + 4.0,
        y0 + 4.0,
        y0 + 26.0,
        p.level * 100.0,
        ns.join(", ")
    )
    .ok();
    let seed = seed_difference();
    for (k, figure) in FIGURES.iter().enumerate() {
        let top = y0 + 40.0 + k as f64 * row_h;
        svg_row(&mut out, p, top, k, *figure, seed[k]);
    }
    let y = y0 + 40.0 + FIGURES.len() as f64 * row_h;
    // A String write cannot fail.
    write!(
        out,
        r##"<text x="12" y="{:.1}" font-size="11" fill="#555">Dot: mean of condition − baseline over the pairs (same mission and seed); bar: {:.0} % percentile bootstrap</text><text x="12" y="{:.1}" font-size="11" fill="#555">interval ({} resamples of the pairs); hollow ring: the seed's proposed − traditional; dashed: no difference. Left of it: fewer, faster.</text>"##,
        y + 8.0,
        p.level * 100.0,
        y + 22.0,
        p.resamples
    )
    .ok();
    (y - y0 + 34.0, out)
}

/// Figure `k`'s row of the paired panel, from `top`: its own scale, zero included.
fn svg_row(
    out: &mut String,
    p: &Pairing,
    top: f64,
    k: usize,
    (label, unit, digits): (&str, &str, usize),
    seed: Option<f64>,
) {
    let (left, right, _) = PLOT;
    let ivs: Vec<Interval> = p.differences.iter().map(|d| d.figures()[k]).collect();
    let values = ivs
        .iter()
        .flat_map(|i| [i.mean, i.lo, i.hi])
        .chain(seed)
        .chain([0.0])
        .filter(|v| v.is_finite());
    let (lo, hi) = values.fold((0.0f64, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let pad = if hi - lo > 1e-9 {
        (hi - lo) * 0.08
    } else {
        1.0
    };
    let (lo, hi) = (lo - pad, hi + pad);
    let x = |v: f64| left + (v - lo) / (hi - lo) * (right - left);
    let line_y = |j: usize| top + 12.0 + j as f64 * LINE_H;
    let axis = line_y(ivs.len()) + 8.0;
    let title = if unit.is_empty() {
        label.to_string()
    } else {
        format!("{label} ({unit})")
    };
    let x0 = x(0.0);
    // A String write cannot fail.
    write!(
        out,
        r##"<text x="12" y="{:.1}" font-weight="bold">{title}</text><line x1="{x0:.1}" y1="{:.1}" x2="{x0:.1}" y2="{axis:.1}" stroke="#888" stroke-dasharray="3 3"/><line x1="{left}" y1="{axis:.1}" x2="{right}" y2="{axis:.1}" stroke="#333"/>"##,
        top + 16.0,
        top + 2.0,
    )
    .ok();
    let tick_digits = if k == 0 { 0 } else { 1 };
    let mut ticks = vec![(x0, "middle", "0".to_string())];
    if x0 - left > 30.0 {
        ticks.push((left, "start", num(lo, tick_digits)));
    }
    if right - x0 > 30.0 {
        ticks.push((right, "end", num(hi, tick_digits)));
    }
    for (tx, anchor, t) in ticks {
        // A String write cannot fail.
        write!(
            out,
            r##"<text x="{tx:.1}" y="{:.1}" text-anchor="{anchor}" font-size="9" fill="#555">{t}</text>"##,
            axis + 11.0
        )
        .ok();
    }
    for (j, (d, i)) in p.differences.iter().zip(&ivs).enumerate() {
        let (y, c) = (line_y(j), colour(d.condition));
        if i.lo.is_finite() && i.hi.is_finite() {
            // A String write cannot fail.
            write!(
                out,
                r#"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="{c}" stroke-width="3" stroke-linecap="round"/>"#,
                x(i.lo),
                x(i.hi)
            )
            .ok();
        }
        if i.mean.is_finite() {
            // A String write cannot fail.
            write!(
                out,
                r##"<circle cx="{:.1}" cy="{y:.1}" r="4.5" fill="{c}" stroke="#222" stroke-width="0.8"/>"##,
                x(i.mean)
            )
            .ok();
        }
        line_labels(out, y, d.condition.name(), &interval(*i, digits));
    }
    let y = line_y(ivs.len());
    if let Some(s) = seed.filter(|s| s.is_finite()) {
        // A String write cannot fail.
        write!(
            out,
            r##"<circle cx="{:.1}" cy="{y:.1}" r="4.5" fill="none" stroke="#333" stroke-width="1.5"/>"##,
            x(s)
        )
        .ok();
    }
    let s = seed.map_or("not given".into(), |s| num(s, digits));
    line_labels(out, y, "seed", &s);
}

/// A line's name left of the plot and its figures right of it.
fn line_labels(out: &mut String, y: f64, name: &str, figures: &str) {
    let (left, _, numbers) = PLOT;
    // A String write cannot fail.
    write!(
        out,
        r##"<text x="{:.1}" y="{:.1}" text-anchor="end" font-size="10">{name}</text><text x="{numbers}" y="{:.1}" font-size="10">{figures}</text>"##,
        left - 8.0,
        y + 3.5,
        y + 3.5
    )
    .ok();
}
