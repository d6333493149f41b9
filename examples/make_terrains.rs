//! Regenerates the shipped terrains in `terrains/` (deterministic):
//! `cargo run --example make_terrains`.
//!
//! flat, moderate and rough follow the seed's simulated cases (4.4: 4 x 4 m, heights
//! -0.5..0.3 m smooth and -0.5..0.1 m with high-frequency variation); ridge follows its
//! experiment (4.5: 5.5 x 5.5 m, a ridge across the middle with one passable saddle);
//! disaster-site is the default playground.

use serde_json::{json, Value};
use std::f64::consts::PI;
use std::path::Path;
use tracksight::terrain::{heightmap_png, value_noise as noise};

fn grid(size: f64, res: f64, f: impl Fn(f64, f64) -> f64) -> (usize, Vec<f64>) {
    let n = (size / res).round() as usize + 1;
    let mut h = Vec::with_capacity(n * n);
    for j in 0..n {
        for i in 0..n {
            h.push(f(i as f64 * res, j as f64 * res));
        }
    }
    (n, h)
}

/// Rescales heights to span exactly [lo, hi].
fn rescale(h: &mut [f64], lo: f64, hi: f64) {
    let (mn, mx) = h
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    for v in h.iter_mut() {
        *v = lo + (*v - mn) / (mx - mn) * (hi - lo);
    }
}

fn rows(n: usize, h: &[f64]) -> Value {
    Value::Array(
        (0..n)
            .map(|j| {
                Value::Array(
                    (0..n)
                        .map(|i| json!((h[j * n + i] * 1000.0).round() / 1000.0))
                        .collect(),
                )
            })
            .collect(),
    )
}

fn write(dir: &Path, name: &str, doc: Value) {
    let path = dir.join(format!("{name}.terrain.json"));
    let text = serde_json::to_string_pretty(&doc).expect("json");
    // Keep inline height rows on one line each: readable diffs, small files.
    let compact = compact_rows(&text);
    std::fs::write(&path, compact).expect("write terrain");
    println!("wrote {}", path.display());
}

/// Collapses arrays of plain numbers onto one line.
fn compact_rows(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut buf = String::new();
    let mut in_num_array = false;
    for line in text.lines() {
        let t = line.trim();
        if in_num_array {
            if t.starts_with(']') {
                out.push_str(&buf);
                out.push_str(t);
                out.push('\n');
                buf.clear();
                in_num_array = false;
            } else {
                buf.push_str(t);
                if t.ends_with(',') {
                    buf.push(' ');
                }
            }
            continue;
        }
        if t.ends_with('[') {
            in_num_array = true;
            buf.push_str(line);
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    // Lines that were not number arrays got collapsed too; that is fine for JSON.
    out
}

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("terrains");
    std::fs::create_dir_all(&dir).expect("terrains dir");

    // flat: 6 x 6 m, inline.
    let (n, h) = grid(6.0, 0.2, |_, _| 0.0);
    write(
        &dir,
        "flat",
        json!({
            "name": "flat",
            "description": "Flat ground, 6 x 6 m, friction 0.8: for checking the basics.",
            "resolution": 0.2, "origin": [0.0, 0.0], "heights": rows(n, &h), "friction": 0.8,
            "start": [3.0, 3.0, 0.0]
        }),
    );

    // moderate: smooth hills, 4 x 4 m, -0.5..0.3 m, inline.
    let (n, mut h) = grid(4.0, 0.05, |x, y| {
        0.6 * (-((x - 2.6).powi(2) + (y - 1.2).powi(2)) / 0.8).exp()
            - 0.9 * (-((x - 1.3).powi(2) + (y - 2.9).powi(2)) / 0.6).exp()
            + 0.15 * (x * PI / 2.0).sin() * (y * PI / 2.0).cos()
    });
    rescale(&mut h, -0.5, 0.3);
    // Shift so that the start (0.4, 0.4) is at ground level, as in the seed.
    write(
        &dir,
        "moderate",
        json!({
            "name": "moderate",
            "description": "Smooth hills, 4 x 4 m, heights -0.5..0.3 m (the seed's moderate case, 4.4).",
            "resolution": 0.05, "origin": [0.0, 0.0], "heights": rows(n, &h), "friction": 0.7,
            "start": [0.4, 0.4, 0.785]
        }),
    );

    // rough: high-frequency bumps, 4 x 4 m, -0.5..0.1 m, 8-bit PNG.
    let (n, mut h) = grid(4.0, 0.04, |x, y| {
        0.5 * noise(x * 2.5, y * 2.5, 11) + 0.35 * noise(x * 6.0, y * 6.0, 12)
            - 0.4 * (-((x - 2.2).powi(2) + (y - 2.0).powi(2)) / 1.5).exp()
    });
    rescale(&mut h, -0.5, 0.1);
    std::fs::write(
        dir.join("rough.png"),
        heightmap_png(n, n, &h, [-0.5, 0.1], false).expect("png"),
    )
    .expect("write png");
    write(
        &dir,
        "rough",
        json!({
            "name": "rough",
            "description": "High-frequency bumps, 4 x 4 m, heights -0.5..0.1 m (the seed's extreme case, 4.4). 8-bit PNG.",
            "resolution": 0.04, "origin": [0.0, 0.0], "heightmap": "rough.png", "height_range": [-0.5, 0.1],
            "friction": 0.6, "start": [0.4, 0.4, 0.785]
        }),
    );

    // ridge: 5.5 x 5.5 m; a 0.25 m ridge across y = 2.75 with ~45 degree flanks and one
    // saddle at x = 4.3 down to 0.06 m with ~12 degree flanks. 16-bit PNG.
    let (n, h) = grid(5.5, 0.05, |x, y| {
        let d = (y - 2.75).abs();
        let ridge = (0.25 - d * 1.0).max(0.0); // 45 degrees
        let saddle_w = (-(x - 4.3).powi(2) / (2.0 * 0.35f64.powi(2))).exp();
        let low = (0.06 - d * 0.2).max(0.0); // ~11 degrees
        let crest = ridge * (1.0 - saddle_w) + low * saddle_w;
        crest + 0.01 * noise(x * 3.0, y * 3.0, 21)
    });
    let mut h = h;
    let min = h.iter().cloned().fold(f64::INFINITY, f64::min);
    h.iter_mut().for_each(|v| *v -= min);
    std::fs::write(
        dir.join("ridge.png"),
        heightmap_png(n, n, &h, [0.0, 0.26], true).expect("png"),
    )
    .expect("write png");
    write(
        &dir,
        "ridge",
        json!({
            "name": "ridge",
            "description": "5.5 x 5.5 m tarp-covered rubble like the seed's experiment (4.5): a ridge across the middle too steep to climb, one low saddle near x = 4.3.",
            "resolution": 0.05, "origin": [0.0, 0.0], "heightmap": "ridge.png", "height_range": [0.0, 0.26],
            "friction": 0.45, "materials": {"tarp": {"friction": 0.45}},
            "start": [1.0, 0.8, 1.571]
        }),
    );

    disaster_site(&dir);
    pads(&dir);
    crossings(&dir);
}

/// Two materials side by side, 7 x 7 m each, the boundary along x = 7: the seed's
/// terrain-transition experiments (6.4.1, asphalt and vinyl, vinyl and grass-gravel).
/// Each half is built like its pad, so a drive here meets the same ground as on the pads.
fn crossings(dir: &Path) {
    for (name, left, right) in [
        ("cross-asphalt-vinyl", "asphalt", "vinyl"),
        ("cross-vinyl-grass-gravel", "vinyl", "grass-gravel"),
    ] {
        let res = 0.1;
        let (nx, ny) = (141, 71);
        let height = |material: &str, x: f64, y: f64| {
            if material == "grass-gravel" {
                0.02 * x + 0.015 * y + 0.01 * noise(x * 0.4, y * 0.4, 51)
            } else {
                0.0
            }
        };
        let rows: Vec<Vec<f64>> = (0..ny)
            .map(|j| {
                (0..nx)
                    .map(|i| {
                        let (x, y) = (i as f64 * res, j as f64 * res);
                        let h = if x < 7.0 {
                            height(left, x, y)
                        } else {
                            height(right, x - 7.0, y)
                        };
                        (h * 1000.0).round() / 1000.0
                    })
                    .collect()
            })
            .collect();
        write(
            dir,
            name,
            json!({
                "name": name,
                "description": format!("{left} (x < 7 m) beside {right} (x > 7 m), 14 x 7 m: the seed's terrain-transition experiment (6.4.1) for the terrain classifier: `tracksight terrain collect --crossing`."),
                "resolution": res, "origin": [0.0, 0.0],
                "heights": rows,
                "friction": 0.6,
                "regions": [
                    {"material": left, "polygon": [[0, 0], [7, 0], [7, 7], [0, 7]]},
                    {"material": right, "polygon": [[7, 0], [14, 0], [14, 7], [7, 7]]}
                ],
                "start": [3.5, 3.5, 0.0]
            }),
        );
    }
}

/// One uniform 7 x 7 m pad per material of the seed's tracking experiments (5.4), room for
/// a 5 m square with a margin. The grass-gravel pad slopes gently in x and y and undulates,
/// as the seed's outdoor grass-and-gravel ground did; the others are flat.
fn pads(dir: &Path) {
    for (name, material, uneven) in [
        ("pad-asphalt", "asphalt", false),
        ("pad-vinyl", "vinyl", false),
        ("pad-turf", "artificial-turf", false),
        ("pad-grass-gravel", "grass-gravel", true),
    ] {
        let (n, h) = grid(7.0, 0.1, |x, y| {
            if uneven {
                0.02 * x + 0.015 * y + 0.01 * noise(x * 0.4, y * 0.4, 51)
            } else {
                0.0
            }
        });
        let rows: Vec<Vec<f64>> = h
            .chunks(n)
            .map(|r| r.iter().map(|v| (v * 1000.0).round() / 1000.0).collect())
            .collect();
        write(
            dir,
            name,
            json!({
                "name": name,
                "description": format!("A uniform 7 x 7 m pad of {material} for the slip-tracking experiment (seed 5.4): `tracksight eval-tracking --terrain {name}`."),
                "resolution": 0.1, "origin": [0.0, 0.0],
                "heights": rows,
                "friction": 0.6,
                "regions": [{"material": material, "polygon": [[0, 0], [7, 0], [7, 7], [0, 7]]}],
                "start": [1.0, 1.0, 0.0]
            }),
        );
    }
}

fn disaster_site(dir: &Path) {
    let size = 30.0;
    let res = 0.1;
    // Layout (x east, y north):
    //  - an asphalt road along y = 4..7 (start at its west end);
    //  - a grass-gravel field with a gentle hill in the north-west;
    //  - a steep embankment (~35 degrees) up to a plateau in the north-east;
    //  - a ditch 1.2 m wide, 0.45 m deep across x = 17, with a culvert crossing at y = 5.5;
    //  - a collapsed building (walls, a doorway, vinyl floor) at x 20..27, y 10..18;
    //  - a rubble field at x 8..14, y 10..16 (bumps and loose blocks);
    //  - an artificial-turf sports patch in the south-east.
    let (n, mut h) = grid(size, res, |x, y| {
        let mut z = 0.0;
        // Gentle hill (about 8 degrees).
        z += 1.2 * (-((x - 6.0).powi(2) + (y - 23.0).powi(2)) / 18.0).exp();
        // Embankment to a 1.6 m plateau: smooth step over ~2.3 m in the north-east.
        let t = ((y - 21.0) / 2.3).clamp(0.0, 1.0);
        let east = ((x - 17.0) / 1.5).clamp(0.0, 1.0);
        z += 1.6 * (t * t * (3.0 - 2.0 * t)) * east;
        // Rubble bumps.
        if (8.0..14.0).contains(&x) && (10.0..16.0).contains(&y) {
            let edge = ((x - 8.0).min(14.0 - x).min(y - 10.0).min(16.0 - y) / 0.8).min(1.0);
            z += edge
                * (0.12 * noise(x * 4.0, y * 4.0, 31).abs() + 0.08 * noise(x * 9.0, y * 9.0, 32));
        }
        // Ditch across x = 17 (south of the embankment), with a culvert crossing at y 5..6.
        let d = (x - 17.0).abs();
        if y < 20.0 && !(5.0..6.0).contains(&y) && d < 0.9 {
            let w = ((0.9 - d) / 0.3).min(1.0);
            z -= 0.45 * w;
        }
        // Mild undulation everywhere.
        z += 0.03 * noise(x * 0.7, y * 0.7, 41);
        z
    });
    let lo = h.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = h.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let range = [(lo * 100.0).floor() / 100.0, (hi * 100.0).ceil() / 100.0];
    std::fs::write(
        dir.join("disaster-site.png"),
        heightmap_png(n, n, &h, range, true).expect("png"),
    )
    .expect("write png");
    // Re-read the quantised heights are what the server will see; nothing to do here.
    h.clear();

    let mut obstacles = Vec::new();
    let mut wall = |cx: f64, cy: f64, sx: f64, sy: f64, height: f64, yaw: f64| {
        obstacles.push(json!({"box": {"center": [cx, cy, height / 2.0 - 0.1], "size": [sx, sy, height + 0.2], "yaw": yaw}}));
    };
    // Collapsed building: walls with a doorway on the west side, a broken north wall.
    wall(23.5, 10.0, 7.0, 0.25, 1.5, 0.0); // south
    wall(20.0, 11.6, 0.25, 3.2, 1.5, 0.0); // west, south of the door
    wall(20.0, 16.4, 0.25, 3.2, 1.5, 0.0); // west, north of the door (door y 13.2..14.8)
    wall(27.0, 14.0, 0.25, 8.0, 1.5, 0.0); // east
    wall(21.8, 18.0, 3.6, 0.25, 1.2, 0.0); // north, west part
    wall(25.9, 18.3, 2.4, 0.25, 0.8, 0.25); // north, fallen part
                                            // Interior debris.
    wall(24.2, 15.2, 1.2, 0.5, 0.35, 0.6);
    wall(22.4, 12.1, 0.6, 0.6, 0.25, 0.2);
    // Loose blocks in the rubble field.
    for k in 0..14 {
        let x = 8.6 + (k as f64 * 2.39) % 4.8;
        let y = 10.6 + (k as f64 * 1.73) % 4.8;
        let s = 0.25 + 0.15 * ((k * 7 % 5) as f64 / 4.0);
        let z = 0.12;
        obstacles.push(json!({"box": {"center": [x, y, z], "size": [s, s * 0.8, 0.18 + 0.04 * (k % 3) as f64], "yaw": k as f64 * 0.7}}));
    }
    // Concrete barriers along the road's north edge, with gaps.
    for (k, x) in [3.0, 9.5, 14.0].iter().enumerate() {
        obstacles.push(json!({"box": {"center": [x, 7.6, 0.35], "size": [1.8, 0.4, 0.8], "yaw": 0.05 * k as f64}}));
    }
    // Perimeter fence.
    for (cx, cy, sx, sy) in [
        (15.0, 0.1, 30.0, 0.2),
        (15.0, 29.9, 30.0, 0.2),
        (0.1, 15.0, 0.2, 30.0),
        (29.9, 15.0, 0.2, 30.0),
    ] {
        obstacles
            .push(json!({"box": {"center": [cx, cy, 0.5], "size": [sx, sy, 1.6], "yaw": 0.0}}));
    }

    write(
        dir,
        "disaster-site",
        json!({
            "name": "disaster-site",
            "description": "30 x 30 m disaster site: an asphalt road, a gentle hill in grass-gravel, an embankment up to 45 degrees steep to a plateau, a ditch with a culvert crossing, a rubble field with loose blocks, a collapsed building with a vinyl floor, an artificial-turf patch.",
            "resolution": res, "origin": [0.0, 0.0], "heightmap": "disaster-site.png", "height_range": range,
            "friction": 0.6,
            "regions": [
                {"material": "grass-gravel", "polygon": [[0.2, 8.0], [16.0, 8.0], [16.0, 29.8], [0.2, 29.8]]},
                {"material": "asphalt", "polygon": [[0.2, 4.0], [29.8, 4.0], [29.8, 7.0], [0.2, 7.0]]},
                {"material": "artificial-turf", "polygon": [[20.0, 0.5], [29.5, 0.5], [29.5, 3.6], [20.0, 3.6]]},
                {"material": "vinyl", "polygon": [[20.1, 10.1], [26.9, 10.1], [26.9, 17.9], [20.1, 17.9]]},
                {"material": "mud", "polygon": [[16.2, 0.3], [17.8, 0.3], [17.8, 19.5], [16.2, 19.5]]}
            ],
            "obstacles": obstacles,
            "start": [2.0, 5.5, 0.0]
        }),
    );
}
