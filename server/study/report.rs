//! Table 7.1 for any set of trials: mean and standard deviation per condition beside the
//! seed's figures, as text and as an SVG (under which [`super::paired`] draws its panel).

use super::Trial;
use crate::mission::Condition;
use serde::Serialize;
use std::fmt::Write as _;

/// Mean or standard deviation of each figure over a condition's trials.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Figures {
    pub time_s: f64,
    pub found: f64,
    pub collisions: f64,
    pub failures: f64,
}

/// A condition's trials, summed up.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub condition: Condition,
    pub trials: usize,
    /// Trials that found every object.
    pub all_found: usize,
    pub mean: Figures,
    /// Sample standard deviation (0 with one trial).
    pub std: Figures,
    /// The ratings given, if any.
    pub rating: Option<Rating>,
}

/// Mean and standard deviation of the ratings given, and how many.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rating {
    pub mean: f64,
    pub std: f64,
    pub n: usize,
}

/// The seed's Table 7.1: (mean, std) of time (s), collisions, failures for the
/// traditional and the proposed architecture; the proposed one's rating.
pub const SEED_TRADITIONAL: [(f64, f64); 3] = [(168.0, 58.0), (2.5, 0.5), (1.33, 1.03)];
pub const SEED_PROPOSED: [(f64, f64); 3] = [(81.0, 43.0), (0.0, 0.0), (0.0, 0.0)];
pub const SEED_RATING: (f64, f64) = (4.75, 0.22);

fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let m = xs.iter().sum::<f64>() / n as f64;
    let var = if n > 1 {
        xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    (m, var.sqrt())
}

/// The summary of `trials` in `condition` (`None` when there are none).
pub fn summarize(trials: &[Trial], condition: Condition) -> Option<Summary> {
    let ts: Vec<&Trial> = trials.iter().filter(|t| t.condition == condition).collect();
    if ts.is_empty() {
        return None;
    }
    let col = |f: &dyn Fn(&Trial) -> f64| mean_std(&ts.iter().map(|t| f(t)).collect::<Vec<_>>());
    let time = col(&|t| t.time_s);
    let found = col(&|t| t.found as f64);
    let coll = col(&|t| t.collisions as f64);
    let fail = col(&|t| t.failures as f64);
    let ratings: Vec<f64> = ts.iter().filter_map(|t| t.rating).collect();
    let rating = (!ratings.is_empty()).then(|| {
        let (mean, std) = mean_std(&ratings);
        Rating {
            mean,
            std,
            n: ratings.len(),
        }
    });
    Some(Summary {
        condition,
        trials: ts.len(),
        all_found: ts.iter().filter(|t| t.found == t.objects).count(),
        mean: Figures {
            time_s: time.0,
            found: found.0,
            collisions: coll.0,
            failures: fail.0,
        },
        std: Figures {
            time_s: time.1,
            found: found.1,
            collisions: coll.1,
            failures: fail.1,
        },
        rating,
    })
}

/// Every condition that has trials, in baseline, warn, assist order.
pub fn summaries(trials: &[Trial]) -> Vec<Summary> {
    Condition::ALL
        .into_iter()
        .filter_map(|c| summarize(trials, c))
        .collect()
}

/// A duration the seed's way: `2 min 48 s`.
pub fn minutes(s: f64) -> String {
    if !s.is_finite() {
        return "-".into();
    }
    let s = s.round() as i64;
    if s >= 60 {
        format!("{} min {:02} s", s / 60, s % 60)
    } else {
        format!("{s} s")
    }
}

/// Table 7.1 as text: one column per condition, then the seed's two.
pub fn table(summaries: &[Summary]) -> String {
    let mut head = vec![String::new()];
    head.extend(
        summaries
            .iter()
            .map(|s| format!("{} (n={})", s.condition.name(), s.trials)),
    );
    head.push("seed: traditional".into());
    head.push("seed: proposed".into());
    let pair = |m: f64, s: f64, digits: usize| format!("{m:.digits$} ({s:.digits$})");
    let mut rows: Vec<Vec<String>> = vec![head];
    let mut row = |label: &str, f: &dyn Fn(&Summary) -> String, seed: [String; 2]| {
        let mut r = vec![label.to_string()];
        r.extend(summaries.iter().map(f));
        r.extend(seed);
        rows.push(r);
    };
    let [st, sc, sf] = SEED_TRADITIONAL;
    let [pt, pc, pf] = SEED_PROPOSED;
    row(
        "time to find all objects",
        &|s| format!("{} ({})", minutes(s.mean.time_s), minutes(s.std.time_s)),
        [
            format!("{} ({})", minutes(st.0), minutes(st.1)),
            format!("{} ({})", minutes(pt.0), minutes(pt.1)),
        ],
    );
    row(
        "trials that found all",
        &|s| format!("{} of {}", s.all_found, s.trials),
        ["6 of 6".into(), "6 of 6".into()],
    );
    row(
        "collisions with the environment",
        &|s| pair(s.mean.collisions, s.std.collisions, 2),
        [pair(sc.0, sc.1, 2), pair(pc.0, pc.1, 2)],
    );
    row(
        "complete failures (reset to start)",
        &|s| pair(s.mean.failures, s.std.failures, 2),
        [pair(sf.0, sf.1, 2), pair(pf.0, pf.1, 2)],
    );
    row(
        "rating of the assistance (0-5)",
        &|s| match s.rating {
            Some(r) => format!("{} n={}", pair(r.mean, r.std, 2), r.n),
            None => "-".into(),
        },
        ["-".into(), pair(SEED_RATING.0, SEED_RATING.1, 2)],
    );
    aligned(&rows)
}

/// Rows of cells as text: columns left-aligned two spaces apart.
pub(super) fn aligned(rows: &[Vec<String>]) -> String {
    let columns = rows.iter().map(Vec::len).max().unwrap_or(0);
    let widths: Vec<usize> = (0..columns)
        .map(|c| {
            rows.iter()
                .filter_map(|r| r.get(c))
                .map(|cell| cell.chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut out = String::new();
    for r in rows {
        let line: Vec<String> = r
            .iter()
            .zip(&widths)
            .map(|(cell, w)| format!("{cell:<w$}"))
            .collect();
        // A String write cannot fail.
        writeln!(out, "{}", line.join("  ").trim_end()).ok();
    }
    out
}

/// The height of Table 7.1's SVG, where whatever is drawn under it starts.
pub const SVG_HEIGHT: f64 = 320.0;

/// A condition's colour in the SVGs.
pub fn colour(c: Condition) -> &'static str {
    match c {
        Condition::Baseline => "#b0413e",
        Condition::Warn => "#d9a21b",
        Condition::Assist => "#2e8540",
    }
}

/// Table 7.1 as an SVG: time, collisions and failures per condition (bars at the mean,
/// whiskers one standard deviation), the seed's two architectures beside them.
pub fn svg(summaries: &[Summary]) -> String {
    svg_with(summaries, 0.0, "")
}

/// [`svg`] with `below` under the table: SVG elements `height` tall, drawn from
/// [`SVG_HEIGHT`] down.
pub fn svg_with(summaries: &[Summary], height: f64, below: &str) -> String {
    let (w, h) = (780.0, SVG_HEIGHT + height.max(0.0));
    let mut out = String::new();
    // A String write cannot fail.
    write!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#
    )
    .ok();
    // A String write cannot fail.
    write!(
        out,
        r##"<rect width="100%" height="100%" fill="#ffffff"/><text x="12" y="20" font-size="15" font-weight="bold">Table 7.1: this study beside the seed's</text>"##
    )
    .ok();
    let panels: [(&str, usize); 3] = [
        ("time to find all (s)", 0),
        ("collisions", 1),
        ("failures", 2),
    ];
    for (p, (title, k)) in panels.iter().enumerate() {
        svg_panel(&mut out, summaries, p, title, *k);
    }
    // A String write cannot fail.
    write!(
        out,
        r##"<text x="12" y="306" font-size="11" fill="#555">Bars: mean; whiskers: one standard deviation; dashed: the seed's six operators (Table 7.1).</text>"##
    )
    .ok();
    out.push_str(below);
    out.push_str("</svg>");
    out
}

/// One bar of the SVG: a condition's figure, or the seed's (drawn dashed).
struct Bar {
    name: String,
    colour: &'static str,
    mean: f64,
    sd: f64,
    seed: bool,
}

/// Where a panel's bars go, and its scale.
struct Panel {
    x0: f64,
    top: f64,
    bottom: f64,
    /// A bar's width, with its gap.
    bw: f64,
    max: f64,
    /// The figure shown: 0 time, 1 collisions, 2 failures.
    k: usize,
}

/// Panel `p` of the SVG, titled `title`: figure `k` per condition, then the seed's.
fn svg_panel(out: &mut String, summaries: &[Summary], p: usize, title: &str, k: usize) {
    let pick = |f: &Figures| [f.time_s, f.collisions, f.failures][k];
    let mut bars: Vec<Bar> = summaries
        .iter()
        .map(|s| Bar {
            name: s.condition.name().to_string(),
            colour: colour(s.condition),
            mean: pick(&s.mean),
            sd: pick(&s.std),
            seed: false,
        })
        .collect();
    bars.push(Bar {
        name: "seed trad.".into(),
        colour: "#b0413e",
        mean: SEED_TRADITIONAL[k].0,
        sd: SEED_TRADITIONAL[k].1,
        seed: true,
    });
    bars.push(Bar {
        name: "seed prop.".into(),
        colour: "#2e8540",
        mean: SEED_PROPOSED[k].0,
        sd: SEED_PROPOSED[k].1,
        seed: true,
    });
    let max = bars
        .iter()
        .map(|b| b.mean + b.sd)
        .filter(|v| v.is_finite())
        .fold(1e-9, f64::max)
        * 1.1;
    let x0 = 20.0 + p as f64 * 255.0;
    let panel = Panel {
        x0,
        top: 50.0,
        bottom: 270.0,
        bw: 235.0 / bars.len() as f64,
        max,
        k,
    };
    let bottom = panel.bottom;
    // A String write cannot fail.
    write!(
        out,
        r##"<text x="{:.1}" y="42" font-weight="bold">{title}</text><line x1="{x0:.1}" y1="{bottom}" x2="{:.1}" y2="{bottom}" stroke="#333"/>"##,
        x0,
        x0 + 235.0
    )
    .ok();
    for (i, bar) in bars.iter().enumerate() {
        panel.bar(out, i, bar);
    }
}

impl Panel {
    /// Bar `i`: its rectangle, its whisker, its figure above and its name below.
    fn bar(&self, out: &mut String, i: usize, bar: &Bar) {
        let (top, bottom, bw) = (self.top, self.bottom, self.bw);
        let bx = self.x0 + i as f64 * bw + 4.0;
        let y = |v: f64| bottom - (v / self.max).clamp(0.0, 1.0) * (bottom - top);
        let (colour, sd, name) = (bar.colour, bar.sd, &bar.name);
        let m = if bar.mean.is_finite() { bar.mean } else { 0.0 };
        let fill = if bar.seed {
            format!(r#"fill="none" stroke="{colour}" stroke-width="2" stroke-dasharray="4 2""#)
        } else {
            format!(r#"fill="{colour}""#)
        };
        // A String write cannot fail.
        write!(
            out,
            r#"<rect x="{bx:.1}" y="{:.1}" width="{:.1}" height="{:.1}" {fill}/>"#,
            y(m),
            bw - 8.0,
            bottom - y(m)
        )
        .ok();
        if sd.is_finite() && sd > 0.0 {
            let cx = bx + (bw - 8.0) / 2.0;
            // A String write cannot fail.
            write!(
                out,
                r##"<line x1="{cx:.1}" y1="{:.1}" x2="{cx:.1}" y2="{:.1}" stroke="#222"/>"##,
                y(m + sd),
                y((m - sd).max(0.0))
            )
            .ok();
        }
        let label = if self.k == 0 {
            format!("{m:.0}")
        } else {
            format!("{m:.2}")
        };
        // A String write cannot fail.
        write!(
            out,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="10">{label}</text><text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="10">{name}</text>"#,
            bx + (bw - 8.0) / 2.0,
            y(m) - 4.0,
            bx + (bw - 8.0) / 2.0,
            bottom + 14.0
        )
        .ok();
    }
}

/// Reads trials from JSON lines; a rating line (`{"rating_for": TRIAL_ID, "rating",
/// "comment"}`) rates the trial of that `id` before it. Errors name the file and line.
pub fn read(label: &str, text: &str) -> Result<Vec<Trial>, String> {
    let mut trials: Vec<Trial> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let at = || format!("{label}:{}", n + 1);
        let v: serde_json::Value =
            serde_json::from_str(line).map_err(|e| format!("{}: not JSON: {e}", at()))?;
        if let Some(id) = v.get("rating_for") {
            let t = trials
                .iter_mut()
                .rev()
                .find(|t| t.id.is_some() && t.id.as_deref() == id.as_str())
                .ok_or_else(|| format!("{}: rating_for {id} names no trial before it", at()))?;
            t.rating = v.get("rating").and_then(|r| r.as_f64());
            t.comment = v.get("comment").and_then(|c| c.as_str()).map(String::from);
            continue;
        }
        let t: Trial =
            serde_json::from_value(v).map_err(|e| format!("{}: not a trial: {e}", at()))?;
        trials.push(t);
    }
    Ok(trials)
}
