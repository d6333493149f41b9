use super::*;
use std::path::{Path, PathBuf};

/// A resolver with no files.
fn no_files(name: &str) -> Result<Vec<u8>, String> {
    Err(format!("no file {name}"))
}

fn parse(text: &str) -> Result<Terrain, TerrainError> {
    Terrain::from_json(text, "bad.terrain.json", &no_files)
}

/// `text` read with the files in `dir` beside it (as the file loader does).
fn from_dir(text: &str, dir: &Path) -> Result<Terrain, TerrainError> {
    Terrain::from_json(text, "t.json", &|n: &str| {
        std::fs::read(dir.join(n)).map_err(|e| format!("cannot open {n}: {e}"))
    })
}

fn load(path: &Path) -> Terrain {
    crate::terrain::Terrain::from_json(
        &std::fs::read_to_string(path).unwrap(),
        &path.display().to_string(),
        &|n: &str| std::fs::read(path.parent().unwrap().join(n)).map_err(|e| e.to_string()),
    )
    .unwrap_or_else(|e| panic!("{e}"))
}

/// A valid small terrain as a JSON value, to break one field at a time.
fn good() -> serde_json::Value {
    serde_json::json!({
        "name": "t",
        "resolution": 0.5,
        "origin": [1.0, 2.0],
        "heights": [[0.0, 0.1, 0.2], [0.3, 0.4, 0.5]],
        "friction": 0.8,
        "regions": [{"material": "vinyl", "polygon": [[1, 2], [2, 2], [2, 3]]}],
        "obstacles": [{"box": {"center": [1.5, 2.2, 0.1], "size": [0.2, 0.2, 0.2], "yaw": 0.3}}]
    })
}

fn refused(v: serde_json::Value) -> String {
    parse(&v.to_string())
        .expect_err("must be refused")
        .to_string()
}

/// The repository's root (this crate lives in `server/engines`).
fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn inline_heights_follow_the_contract_axes() {
    let t = parse(&good().to_string()).unwrap();
    assert_eq!((t.nx, t.ny), (3, 2));
    // heights[j][i] at x = origin.x + i·res, y = origin.y + j·res.
    assert_eq!(t.sample(2, 1), 0.5);
    assert!((t.height_at(2.0, 2.5) - 0.5).abs() < 1e-12);
    assert!((t.height_at(1.25, 2.0) - 0.05).abs() < 1e-12);
    assert_eq!(t.bounds(), [1.0, 2.0, 2.0, 2.5]);
    assert_eq!(t.friction_at(1.9, 2.1), 0.45);
    assert_eq!(t.material_at(1.9, 2.1), "vinyl");
    assert_eq!(t.friction_at(1.1, 2.4), 0.8);
    assert_eq!(t.obstacles.len(), 1);
}

#[test]
fn png_row_zero_is_the_largest_y_in_8_and_16_bits() {
    // 3 x 2 heights; row j = 1 (larger y) is the first PNG row.
    let heights = [0.0, 0.5, 1.0, 0.25, 0.75, 1.0];
    for sixteen in [false, true] {
        let png = heightmap_png(3, 2, &heights, [0.0, 1.0], sixteen).unwrap();
        let mut v = good();
        v.as_object_mut().unwrap().remove("heights");
        v["heightmap"] = "h.png".into();
        v["height_range"] = serde_json::json!([-1.0, 3.0]);
        let t = Terrain::from_json(&v.to_string(), "t.json", &|n: &str| {
            assert_eq!(n, "h.png");
            Ok(png.clone())
        })
        .unwrap();
        let tol = if sixteen { 1e-4 } else { 4.0 / 255.0 };
        // grey g in [0, 1] -> -1 + 4 g.
        for (k, &g) in heights.iter().enumerate() {
            let (i, j) = (k % 3, k / 3);
            assert!(
                (t.sample(i, j) - (-1.0 + 4.0 * g)).abs() <= tol,
                "({i},{j}) {} bits",
                if sixteen { 16 } else { 8 }
            );
        }
    }
}

#[test]
fn refuses_a_missing_field() {
    let mut v = good();
    v.as_object_mut().unwrap().remove("resolution");
    let e = refused(v);
    assert!(
        e.contains("bad.terrain.json") && e.contains("resolution"),
        "{e}"
    );
    let mut v = good();
    v.as_object_mut().unwrap().remove("heights");
    let e = refused(v);
    assert!(e.contains("heights") && e.contains("heightmap"), "{e}");
}

#[test]
fn refuses_rows_of_the_wrong_size() {
    let mut v = good();
    v["heights"] = serde_json::json!([[0.0, 0.1, 0.2], [0.3, 0.4]]);
    let e = refused(v);
    assert!(e.contains("heights[1]") && e.contains("expected 3"), "{e}");
    let mut v = good();
    v["heights"] = serde_json::json!([[0.0, 0.1, 0.2]]);
    assert!(refused(v).contains("at least 2"));
}

#[test]
fn refuses_an_unreadable_png() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("junk.png"), b"not a png at all").unwrap();
    let mut v = good();
    v.as_object_mut().unwrap().remove("heights");
    v["heightmap"] = "junk.png".into();
    v["height_range"] = serde_json::json!([0.0, 1.0]);
    let e = from_dir(&v.to_string(), dir.path())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("t.json")
            && e.contains("heightmap")
            && e.contains("junk.png")
            && e.contains("PNG"),
        "{e}"
    );
    v["heightmap"] = "missing.png".into();
    let e = from_dir(&v.to_string(), dir.path())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("missing.png") && e.contains("cannot open"),
        "{e}"
    );
    // A colour PNG is not a heightmap.
    let f = std::fs::File::create(dir.path().join("rgb.png")).unwrap();
    let mut enc = png::Encoder::new(f, 2, 2);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()
        .unwrap()
        .write_image_data(&[0; 12])
        .unwrap();
    v["heightmap"] = "rgb.png".into();
    let e = from_dir(&v.to_string(), dir.path())
        .unwrap_err()
        .to_string();
    assert!(e.contains("greyscale"), "{e}");
    // A heightmap needs its height range.
    v.as_object_mut().unwrap().remove("height_range");
    let e = from_dir(&v.to_string(), dir.path())
        .unwrap_err()
        .to_string();
    assert!(e.contains("height_range"), "{e}");
}

#[test]
fn refuses_nan_and_non_numbers() {
    // JSON has no NaN: serde refuses the token, and the path names the field.
    let text = good()
        .to_string()
        .replace("\"friction\":0.8", "\"friction\":NaN");
    let e = parse(&text).unwrap_err().to_string();
    assert!(e.contains("friction"), "{e}");
    let mut v = good();
    v["heights"][1][2] = "high".into();
    let e = refused(v);
    assert!(e.contains("heights[1][2]"), "{e}");
    // Out-of-range numbers overflow to infinity in some writers; refuse those too.
    let text = good()
        .to_string()
        .replace("[0.3,0.4,0.5]", "[0.3,1e999,0.5]");
    assert!(parse(&text).is_err());
}

#[test]
fn refuses_a_bad_resolution() {
    for r in [-0.1, 0.0] {
        let mut v = good();
        v["resolution"] = r.into();
        let e = refused(v);
        assert!(e.contains("resolution") && e.contains("> 0"), "{e}");
    }
}

#[test]
fn refuses_an_unknown_material_and_bad_friction() {
    let mut v = good();
    v["regions"][0]["material"] = "lava".into();
    let e = refused(v);
    assert!(
        e.contains("regions[0].material") && e.contains("lava") && e.contains("vinyl"),
        "{e}"
    );
    // Declared materials are known.
    let mut v = good();
    v["regions"][0]["material"] = "lava".into();
    v["materials"] = serde_json::json!({"lava": {"friction": 0.2}});
    assert_eq!(parse(&v.to_string()).unwrap().friction_at(1.9, 2.1), 0.2);
    let mut v = good();
    v["friction"] = (-0.5).into();
    assert!(refused(v).contains("friction"));
    let mut v = good();
    v["materials"] = serde_json::json!({"vinyl": {"friction": 9.0}});
    assert!(refused(v).contains("materials.vinyl.friction"));
}

#[test]
fn refuses_bad_regions_obstacles_and_unknown_fields() {
    let mut v = good();
    v["regions"][0]["polygon"] = serde_json::json!([[0, 0], [1, 1]]);
    assert!(refused(v).contains("regions[0].polygon"));
    let mut v = good();
    v["obstacles"][0]["box"]["size"][1] = (-1.0).into();
    assert!(refused(v).contains("obstacles[0].box.size[1]"));
    let mut v = good();
    v["frictoin"] = 0.5.into();
    let e = refused(v);
    assert!(e.contains("frictoin"), "{e}");
    let mut v = good();
    v["heightmap"] = "x.png".into();
    assert!(refused(v).contains("exactly one"));
    let mut v = good();
    v["start"] = serde_json::json!([50.0, 0.0, 0.0]);
    assert!(refused(v).contains("start"));
    assert!(parse("{")
        .unwrap_err()
        .to_string()
        .contains("bad.terrain.json"));
}

#[test]
fn every_shipped_terrain_loads_and_matches_its_brief() {
    let dir = root().join("terrains");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.to_string_lossy().ends_with(".terrain.json") {
            let t = load(&path);
            names.push(t.name.clone());
        }
    }
    for n in ["flat", "moderate", "rough", "ridge", "disaster-site"] {
        assert!(names.iter().any(|x| x == n), "missing terrain {n}");
    }
    let load = |n: &str| load(&dir.join(format!("{n}.terrain.json")));
    let m = load("moderate");
    let (lo, hi) = m.height_range();
    assert!(
        (m.size_x() - 4.0).abs() < 1e-9 && (lo + 0.5).abs() < 0.01 && (hi - 0.3).abs() < 0.01,
        "{lo} {hi}"
    );
    let r = load("rough");
    let (lo, hi) = r.height_range();
    assert!(
        (r.size_x() - 4.0).abs() < 1e-9 && (lo + 0.5).abs() < 0.01 && (hi - 0.1).abs() < 0.01,
        "{lo} {hi}"
    );
    let ridge = load("ridge");
    assert!((ridge.size_x() - 5.5).abs() < 1e-9 && (ridge.size_y() - 5.5).abs() < 1e-9);
    // The crest: steep somewhere, and a saddle that is much lower than the ridge.
    let crest = |x: f64| {
        (0..=20)
            .map(|k| ridge.height_at(x, 2.25 + k as f64 * 0.05))
            .fold(f64::MIN, f64::max)
    };
    assert!(
        crest(1.5) > 0.2 && crest(4.3) < 0.1,
        "{} {}",
        crest(1.5),
        crest(4.3)
    );
    let d = load("disaster-site");
    assert!((d.size_x() - 30.0).abs() < 1e-9 && d.obstacles.len() > 10);
    for m in ["asphalt", "vinyl", "artificial-turf", "grass-gravel"] {
        assert!(
            d.regions.iter().any(|r| r.material == m),
            "disaster-site lacks {m}"
        );
    }
    let frictions: Vec<f64> = d.regions.iter().map(|r| r.friction).collect();
    assert!(frictions.windows(2).any(|w| w[0] != w[1]));
}

#[test]
fn built_in_terrains_are_the_shipped_files() {
    let names = Terrain::builtin_names();
    assert!(names.contains(&DEFAULT_TERRAIN.to_string()), "{names:?}");
    for n in &names {
        let built_in = Terrain::builtin(n).unwrap().unwrap();
        let on_disk = load(&root().join(format!("terrains/{n}.terrain.json")));
        assert_eq!(built_in, on_disk);
    }
    assert!(Terrain::builtin("atlantis").is_none());
}

#[test]
fn a_terrain_written_as_a_file_reads_back_the_same() {
    for name in Terrain::builtin_names() {
        let t = Terrain::builtin(&name).unwrap().unwrap();
        let text = t.to_file_json().to_string();
        let back = Terrain::from_json(&text, "written", &no_files).unwrap();
        assert_eq!(back.name, t.name);
        assert_eq!((back.nx, back.ny, back.origin), (t.nx, t.ny, t.origin));
        let worst = t
            .heights
            .iter()
            .zip(&back.heights)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst <= 0.5e-4 + 1e-12, "{name}: heights off by {worst}");
        assert_eq!(back.regions, t.regions, "{name}");
        assert_eq!(back.obstacles, t.obstacles, "{name}");
        assert_eq!(back.start, t.start);
        assert_eq!(back.default_friction, t.default_friction);
        for (m, s) in &t.materials {
            let got = back.materials.iter().find(|(n, _)| n == m).map(|(_, s)| *s);
            assert_eq!(got, Some(*s), "{name}: material {m}");
        }
    }
}

#[test]
fn the_gap_to_a_footprint_is_measured_on_the_edges() {
    let unit = |x: f64, y: f64, yaw: f64| BoxObstacle {
        center: [x, y, 0.5],
        size: [1.0, 1.0, 1.0],
        yaw,
    };
    let at = |x: f64, y: f64, yaw: f64| crate::geom::PlanarPose { x, y, yaw }.rectangle([0.5, 0.5]);
    assert!((unit(0.0, 0.0, 0.0).gap(&at(1.5, 0.0, 0.0)) - 0.5).abs() < 1e-12);
    assert!(unit(0.0, 0.0, 0.0).gap(&at(0.9, 0.3, 0.0)) < 0.0);
    assert!(
        unit(0.0, 0.0, 0.0).overlaps(&at(1.0, 0.0, 0.0)),
        "touching overlaps"
    );
    // A diamond's corner 0.1 m from a square's face.
    let d = 0.6 + 0.5f64.hypot(0.5);
    let diamond = at(d, 0.0, std::f64::consts::FRAC_PI_4);
    assert!((unit(0.0, 0.0, 0.0).gap(&diamond) - 0.1).abs() < 1e-9);
    assert!((unit(d, 0.0, std::f64::consts::FRAC_PI_4).gap(&at(0.0, 0.0, 0.0)) - 0.1).abs() < 1e-9);
}
