//! The feature study of seed 6.3.1: least squares of the next pose over the over-complete
//! library of Eq. 6.3 (nine features and a bias), per terrain, with the R² of the fit on
//! held-out samples (Table 6.1) and the weights drawn as bars (Fig. 6.1). θ is unwrapped
//! per drive, as the seed does.

use crate::classify::data::{Drive, Sample};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// The library's feature names, Eq. 6.3, then the bias.
pub const FEATURES: [&str; 10] = [
    "x",
    "y",
    "θ",
    "VΔt",
    "ωΔt",
    "VΔt·cosθ",
    "VΔt·sinθ",
    "ωΔt·cosθ",
    "ωΔt·sinθ",
    "bias",
];
/// The outputs.
pub const OUTPUTS: [&str; 3] = ["x₊", "y₊", "θ₊"];

/// The fit of one terrain.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LibraryFit {
    pub label: String,
    /// Rows fitted and rows scored.
    pub samples: usize,
    pub test_samples: usize,
    /// `weights[output][feature]`, features in [`FEATURES`] order.
    pub weights: Vec<Vec<f64>>,
    /// R² on the held-out last quarter of each drive, per output.
    pub r2: Vec<f64>,
}

/// The ideal unicycle's weights (Eq. 6.1): what a perfect robot would show.
pub fn ideal_weights() -> Vec<Vec<f64>> {
    let mut w = vec![vec![0.0; 10]; 3];
    w[0][0] = 1.0;
    w[0][5] = 1.0;
    w[1][1] = 1.0;
    w[1][6] = 1.0;
    w[2][2] = 1.0;
    w[2][4] = 1.0;
    w
}

fn rows(samples: &[Sample]) -> Vec<([f64; 10], [f64; 3])> {
    let mut out = Vec::with_capacity(samples.len());
    let mut th = samples.first().map_or(0.0, |s| s.theta);
    for pair in samples.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let dt = b.t - a.t;
        let th_next = th + crate::geom::wrap_angle(b.theta - a.theta);
        let (vd, wd) = (a.v * dt, a.omega * dt);
        let (c, s) = (th.cos(), th.sin());
        out.push((
            [a.x, a.y, th, vd, wd, vd * c, vd * s, wd * c, wd * s, 1.0],
            [b.x, b.y, th_next],
        ));
        th = th_next;
    }
    out
}

/// Fits each label's drives; drives may be split across several files per label.
pub fn fit(drives: &[Drive]) -> Vec<LibraryFit> {
    let mut labels: Vec<String> = Vec::new();
    for d in drives {
        let l = label_of(d);
        if !labels.contains(&l) {
            labels.push(l);
        }
    }
    labels
        .into_iter()
        .filter_map(|label| {
            let (mut train, mut test) = (Vec::new(), Vec::new());
            for d in drives.iter().filter(|d| label_of(d) == label) {
                let r = rows(&d.samples);
                let split = r.len() * 3 / 4;
                train.extend_from_slice(&r[..split]);
                test.extend_from_slice(&r[split..]);
            }
            fit_rows(&label, &train, &test)
        })
        .collect()
}

/// The ideal unicycle simulated without noise, driving the seed's patterns (a circle, a
/// straight line, a sinusoid, a turn in place), fitted the same way: the check that the
/// regression finds Eq. 6.1.
pub fn ideal_fit() -> Option<LibraryFit> {
    let dt = 0.01;
    let mut samples = Vec::new();
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
    for k in 0..8000 {
        let t = k as f64 * dt;
        let (v, w) = match k / 2000 {
            0 => (0.3, 0.3),
            1 => (0.4, 0.0),
            2 => (0.3, 0.6 * (0.8 * t).sin()),
            _ => (0.0, 0.5),
        };
        samples.push(Sample {
            t,
            x,
            y,
            theta: crate::geom::wrap_angle(th),
            v,
            omega: w,
            tilt: None,
        });
        x += v * th.cos() * dt;
        y += v * th.sin() * dt;
        th += w * dt;
    }
    let r = rows(&samples);
    // Interleave so both parts hold every pattern.
    let train: Vec<_> = r.iter().step_by(2).copied().collect();
    let test: Vec<_> = r.iter().skip(1).step_by(2).copied().collect();
    fit_rows("ideal (simulated Eq. 6.1)", &train, &test)
}

fn label_of(d: &Drive) -> String {
    d.labels
        .as_ref()
        .and_then(|l| l.first().cloned())
        .unwrap_or_else(|| d.source.clone())
}

fn fit_rows(
    label: &str,
    train: &[([f64; 10], [f64; 3])],
    test: &[([f64; 10], [f64; 3])],
) -> Option<LibraryFit> {
    if train.len() < 20 || test.is_empty() {
        return None;
    }
    let a = DMatrix::from_fn(train.len(), 10, |i, j| train[i].0[j]);
    // Column scaling for conditioning; a column without variation keeps scale 1.
    let scale: Vec<f64> = (0..10)
        .map(|j| {
            let s = (a.column(j).norm_squared() / train.len() as f64).sqrt();
            if s > 1e-12 {
                s
            } else {
                1.0
            }
        })
        .collect();
    let an = DMatrix::from_fn(train.len(), 10, |i, j| train[i].0[j] / scale[j]);
    let svd = an.svd(true, true);
    let mut weights = Vec::new();
    let mut r2 = Vec::new();
    for o in 0..3 {
        let b = DVector::from_fn(train.len(), |i, _| train[i].1[o]);
        let z = svd.solve(&b, 1e-12).ok()?;
        let w: Vec<f64> = (0..10).map(|j| z[j] / scale[j]).collect();
        let mean = test.iter().map(|r| r.1[o]).sum::<f64>() / test.len() as f64;
        let (mut ss_res, mut ss_tot) = (0.0, 0.0);
        for (f, y) in test {
            let p: f64 = f.iter().zip(&w).map(|(a, b)| a * b).sum();
            ss_res += (y[o] - p).powi(2);
            ss_tot += (y[o] - mean).powi(2);
        }
        r2.push(if ss_tot > 0.0 {
            1.0 - ss_res / ss_tot
        } else {
            0.0
        });
        weights.push(w);
    }
    Some(LibraryFit {
        label: label.to_string(),
        samples: train.len(),
        test_samples: test.len(),
        weights,
        r2,
    })
}

/// The table the command prints: Table 6.1 (samples, R²) and the weights.
pub fn table(fits: &[LibraryFit]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    // A String write cannot fail.
    writeln!(
        s,
        "{:<28} {:>8} {:>9} {:>9} {:>9}",
        "terrain", "samples", "R² x₊", "R² y₊", "R² θ₊"
    )
    .ok();
    for f in fits {
        // A String write cannot fail.
        writeln!(
            s,
            "{:<28} {:>8} {:>9.4} {:>9.4} {:>9.4}",
            f.label, f.samples, f.r2[0], f.r2[1], f.r2[2]
        )
        .ok();
    }
    for (o, out) in OUTPUTS.iter().enumerate() {
        // A String write cannot fail.
        write!(s, "\nweights of {out:<17}").ok();
        for name in FEATURES {
            // A String write cannot fail.
            write!(s, " {name:>10}").ok();
        }
        s.push('\n');
        for f in fits {
            // A String write cannot fail.
            write!(s, "{:<28}", f.label).ok();
            for w in &f.weights[o] {
                // A String write cannot fail.
                write!(s, " {w:>10.4}").ok();
            }
            s.push('\n');
        }
    }
    s
}

/// Fig. 6.1: the absolute weights per feature and terrain, one panel per output, with
/// the ideal unicycle's as outlined bars. Bars taller than 1.5 are cut and marked.
pub fn plot_svg(fits: &[LibraryFit]) -> String {
    use crate::lab::tracking::{fmt_num, xml_escape};
    use std::fmt::Write;
    const COLOURS: [&str; 8] = [
        "#e377c2", "#555555", "#2ca02c", "#1f77b4", "#d62728", "#9467bd", "#ff7f0e", "#17becf",
    ];
    let ideal = ideal_weights();
    let (pw, ph, top) = (1100.0, 230.0, 60.0);
    let h = top + 3.0 * (ph + 50.0) + 20.0;
    let mut s = String::new();
    // A String write cannot fail.
    writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{pw}" height="{h}" viewBox="0 0 {pw} {h}" font-family="sans-serif" font-size="12">
<rect width="100%" height="100%" fill="white"/>
<text x="20" y="24" font-size="16" font-weight="bold">Absolute least-squares weights of the Eq. 6.3 library per terrain (seed Fig. 6.1)</text>"#
    )
    .ok();
    let mut lx = 20.0;
    for (i, f) in fits.iter().enumerate() {
        // A String write cannot fail.
        writeln!(
            s,
            r#"<rect x="{lx}" y="36" width="12" height="12" fill="{}"/><text x="{}" y="47">{}</text>"#,
            COLOURS[i % COLOURS.len()],
            lx + 16.0,
            xml_escape(&f.label)
        )
        .ok();
        lx += 30.0 + 7.0 * f.label.chars().count() as f64;
    }
    // A String write cannot fail.
    writeln!(
        s,
        r#"<rect x="{lx}" y="36" width="12" height="12" fill="none" stroke="black"/><text x="{}" y="47">ideal (Eq. 6.1)</text>"#,
        lx + 16.0
    )
    .ok();
    let max = 1.5;
    let left = 60.0;
    let group = (pw - left - 20.0) / 10.0;
    let bw = (group - 12.0) / fits.len().max(1) as f64;
    for (o, out) in OUTPUTS.iter().enumerate() {
        let y0 = top + o as f64 * (ph + 50.0) + ph;
        // A String write cannot fail.
        writeln!(
            s,
            r##"<text x="14" y="{:.1}" font-weight="bold">{out}</text><line x1="{left}" y1="{y0:.1}" x2="{:.1}" y2="{y0:.1}" stroke="#888"/>"##,
            y0 - ph / 2.0,
            pw - 20.0
        )
        .ok();
        for tick in [0.5, 1.0, 1.5] {
            let y = y0 - tick / max * ph;
            // A String write cannot fail.
            writeln!(
                s,
                r##"<line x1="{left}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#eee"/><text x="{:.1}" y="{:.1}" text-anchor="end" font-size="10">{tick}</text>"##,
                pw - 20.0,
                left - 4.0,
                y + 3.0
            )
            .ok();
        }
        for (j, name) in FEATURES.iter().enumerate() {
            let gx = left + j as f64 * group + 6.0;
            for (i, f) in fits.iter().enumerate() {
                let v = f.weights[o][j].abs();
                let bh = v.min(max) / max * ph;
                let x = gx + i as f64 * bw;
                // A String write cannot fail.
                writeln!(
                    s,
                    r#"<rect x="{x:.1}" y="{:.1}" width="{:.1}" height="{bh:.1}" fill="{}"><title>{}: {}</title></rect>"#,
                    y0 - bh,
                    (bw - 1.0).max(1.0),
                    COLOURS[i % COLOURS.len()],
                    xml_escape(&f.label),
                    fmt_num(f.weights[o][j])
                )
                .ok();
                if v > max {
                    // A String write cannot fail.
                    writeln!(
                        s,
                        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="9">{}</text>"#,
                        x + bw / 2.0,
                        y0 - ph - 3.0,
                        fmt_num(v)
                    )
                    .ok();
                }
            }
            let iv = ideal[o][j];
            if iv > 0.0 {
                // A String write cannot fail.
                writeln!(
                    s,
                    r#"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="none" stroke="black" stroke-width="1.5"/>"#,
                    gx - 2.0,
                    y0 - iv / max * ph,
                    group - 8.0,
                    iv / max * ph
                )
                .ok();
            }
            // A String write cannot fail.
            writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
                gx + (group - 12.0) / 2.0,
                y0 + 16.0,
                xml_escape(name)
            )
            .ok();
        }
    }
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_library_fit_finds_the_unicycle_in_ideal_data() {
        let f = ideal_fit().unwrap();
        let ideal = ideal_weights();
        for o in 0..3 {
            assert!(f.r2[o] > 0.999, "{:?}", f.r2);
            for j in 0..10 {
                assert!(
                    (f.weights[o][j] - ideal[o][j]).abs() < 1e-6,
                    "{} {}: {}",
                    OUTPUTS[o],
                    FEATURES[j],
                    f.weights[o][j]
                );
            }
        }
        let svg = plot_svg(&[f]);
        assert!(svg.starts_with("<svg") && svg.contains("θ₊"));
        assert!(table(&[ideal_fit().unwrap()]).contains("R² θ₊"));
    }
}
