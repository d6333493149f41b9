//! Reading and checking `*.terrain.json`: raw serde structs first, then a checked
//! [`Terrain`]. Every refusal names the file, the field and what was expected.

use super::{builtin_materials, BoxObstacle, Region, Terrain};
use serde::Deserialize;
use std::collections::BTreeMap;

/// Why a terrain file was refused.
#[derive(Debug, thiserror::Error)]
pub enum TerrainError {
    #[error("{file}: cannot read the file: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: field `{field}`: {message}")]
    Field {
        file: String,
        field: String,
        message: String,
    },
}

impl TerrainError {
    fn field(file: &str, field: impl Into<String>, message: impl Into<String>) -> Self {
        TerrainError::Field {
            file: file.to_string(),
            field: field.into(),
            message: message.into(),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTerrain {
    name: String,
    resolution: f64,
    #[serde(default)]
    origin: Option<[f64; 2]>,
    #[serde(default)]
    heights: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    heightmap: Option<String>,
    #[serde(default)]
    height_range: Option<[f64; 2]>,
    friction: f64,
    #[serde(default)]
    regions: Vec<RawRegion>,
    #[serde(default)]
    materials: BTreeMap<String, RawMaterial>,
    #[serde(default)]
    obstacles: Vec<RawObstacle>,
    #[serde(default)]
    start: Option<[f64; 3]>,
    /// Free text for people; ignored by tracksight.
    #[serde(default)]
    #[allow(dead_code)]
    description: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRegion {
    material: String,
    polygon: Vec<[f64; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMaterial {
    friction: f64,
    #[serde(default)]
    lateral: Option<f64>,
    #[serde(default)]
    resistance: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObstacle {
    #[serde(rename = "box")]
    box_: RawBox,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    center: [f64; 3],
    size: [f64; 3],
    #[serde(default)]
    yaw: f64,
}

/// Largest grid we accept (samples per side): a 0.05 m grid over 200 m.
const MAX_SAMPLES_PER_SIDE: usize = 4001;
/// Friction coefficients above this are almost certainly a typo (rubber on rock is ~1.2).
const MAX_FRICTION: f64 = 3.0;

/// Fetches a file a terrain names (its heightmap) by name.
pub type Resolver<'a> = &'a dyn Fn(&str) -> Result<Vec<u8>, String>;

pub(super) fn parse(text: &str, file: &str, read: Resolver) -> Result<Terrain, TerrainError> {
    let de = &mut serde_json::Deserializer::from_str(text);
    let raw: RawTerrain = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        // serde names a missing or unknown field in its message; the path says where.
        let field = if path == "." {
            "(document)".to_string()
        } else {
            path
        };
        TerrainError::field(
            file,
            field,
            format!("{inner} (expected a terrain as in DESIGN.md)"),
        )
    })?;
    check(raw, file, read)
}

fn finite(file: &str, field: &str, v: f64) -> Result<f64, TerrainError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(TerrainError::field(
            file,
            field,
            format!("{v} is not a finite number"),
        ))
    }
}

fn friction(file: &str, field: &str, v: f64) -> Result<f64, TerrainError> {
    if v.is_finite() && (0.0..=MAX_FRICTION).contains(&v) {
        Ok(v)
    } else {
        Err(TerrainError::field(
            file,
            field,
            format!(
                "{v} is not a friction coefficient (expected a number from 0 to {MAX_FRICTION})"
            ),
        ))
    }
}

/// Checks a parsed file, field by field, into a terrain.
fn check(raw: RawTerrain, file: &str, read: Resolver) -> Result<Terrain, TerrainError> {
    if raw.name.trim().is_empty() {
        return Err(TerrainError::field(
            file,
            "name",
            "is empty (expected a short name such as \"ridge\")",
        ));
    }
    if !(raw.resolution.is_finite() && raw.resolution > 0.0) {
        return Err(TerrainError::field(
            file,
            "resolution",
            format!(
                "{} is not a grid spacing (expected metres > 0, e.g. 0.1)",
                raw.resolution
            ),
        ));
    }
    let origin = raw.origin.unwrap_or([0.0, 0.0]);
    finite(file, "origin[0]", origin[0])?;
    finite(file, "origin[1]", origin[1])?;
    let default_friction = friction(file, "friction", raw.friction)?;

    let (nx, ny, heights) = heights_of(file, raw.heights, raw.heightmap, raw.height_range, read)?;
    let materials = materials_of(file, &raw.materials)?;
    let regions = regions_of(file, raw.regions, &materials)?;
    let obstacles = obstacles_of(file, raw.obstacles)?;
    let terrain = Terrain {
        name: raw.name,
        resolution: raw.resolution,
        origin,
        nx,
        ny,
        heights,
        default_friction,
        regions,
        obstacles,
        materials,
        start: raw.start,
    };
    check_start(file, &terrain)?;
    Ok(terrain)
}

/// The height grid, from inline `heights` rows or a `heightmap` PNG with its
/// `height_range` (exactly one of them): `(nx, ny, heights)`, at most
/// [`MAX_SAMPLES_PER_SIDE`] per side.
fn heights_of(
    file: &str,
    heights: Option<Vec<Vec<f64>>>,
    heightmap: Option<String>,
    height_range: Option<[f64; 2]>,
    read: Resolver,
) -> Result<(usize, usize, Vec<f64>), TerrainError> {
    let (nx, ny, heights) =
        match (heights, heightmap) {
            (Some(_), Some(_)) => {
                return Err(TerrainError::field(
                    file,
                    "heights",
                    "given together with `heightmap` (expected exactly one of them)",
                ))
            }
            (None, None) => return Err(TerrainError::field(
                file,
                "heights",
                "missing (expected inline `heights` rows or a `heightmap` PNG with `height_range`)",
            )),
            (Some(rows), None) => {
                if height_range.is_some() {
                    return Err(TerrainError::field(
                        file,
                        "height_range",
                        "only applies to a `heightmap` PNG",
                    ));
                }
                inline_heights(file, rows)?
            }
            (None, Some(png)) => {
                let range = height_range.ok_or_else(|| {
                    TerrainError::field(
                        file,
                        "height_range",
                        "missing (a `heightmap` needs [min, max] heights in metres)",
                    )
                })?;
                finite(file, "height_range[0]", range[0])?;
                finite(file, "height_range[1]", range[1])?;
                if range[0] > range[1] {
                    return Err(TerrainError::field(
                        file,
                        "height_range",
                        format!(
                            "[{}, {}] is reversed (expected [min, max])",
                            range[0], range[1]
                        ),
                    ));
                }
                png_heights(file, read, &png, range)?
            }
        };
    if nx > MAX_SAMPLES_PER_SIDE || ny > MAX_SAMPLES_PER_SIDE {
        return Err(TerrainError::field(
            file,
            "heights",
            format!("{nx} x {ny} samples is too large (expected at most {MAX_SAMPLES_PER_SIDE} per side)"),
        ));
    }
    Ok((nx, ny, heights))
}

/// The built-in materials with the file's `materials` checked and put over them.
fn materials_of(
    file: &str,
    raw: &BTreeMap<String, RawMaterial>,
) -> Result<Vec<(String, super::Surface)>, TerrainError> {
    let mut materials = builtin_materials();
    for (name, m) in raw {
        let f = friction(file, &format!("materials.{name}.friction"), m.friction)?;
        let lateral = m.lateral.unwrap_or(1.0);
        if !(lateral.is_finite() && (0.1..=5.0).contains(&lateral)) {
            return Err(TerrainError::field(
                file,
                format!("materials.{name}.lateral"),
                format!(
                    "{lateral} is not a lateral friction ratio (expected 0.1 to 5; 1 is isotropic)"
                ),
            ));
        }
        let resistance = m.resistance.unwrap_or(0.0);
        if !(resistance.is_finite() && (0.0..=1.0).contains(&resistance)) {
            return Err(TerrainError::field(
                file,
                format!("materials.{name}.resistance"),
                format!("{resistance} is not a deformation resistance (expected 0 to 1, a fraction of the load)"),
            ));
        }
        let s = super::Surface {
            friction: f,
            lateral,
            resistance,
        };
        match materials.iter_mut().find(|(n, _)| n == name) {
            Some(slot) => slot.1 = s,
            None => materials.push((name.clone(), s)),
        }
    }
    Ok(materials)
}

/// The file's regions, checked, each with its material's surface from `materials`.
fn regions_of(
    file: &str,
    raw: Vec<RawRegion>,
    materials: &[(String, super::Surface)],
) -> Result<Vec<Region>, TerrainError> {
    let mut regions = Vec::with_capacity(raw.len());
    for (k, r) in raw.into_iter().enumerate() {
        let f = materials
            .iter()
            .find(|(n, _)| *n == r.material)
            .map(|(_, f)| *f)
            .ok_or_else(|| {
                let known: Vec<&str> = materials.iter().map(|(n, _)| n.as_str()).collect();
                TerrainError::field(
                    file,
                    format!("regions[{k}].material"),
                    format!(
                        "unknown material {:?} (expected one of {}, or declare it in `materials`)",
                        r.material,
                        known.join(", ")
                    ),
                )
            })?;
        if r.polygon.len() < 3 {
            return Err(TerrainError::field(
                file,
                format!("regions[{k}].polygon"),
                format!(
                    "has {} points (expected at least 3 [x, y] points)",
                    r.polygon.len()
                ),
            ));
        }
        for (p, pt) in r.polygon.iter().enumerate() {
            finite(file, &format!("regions[{k}].polygon[{p}][0]"), pt[0])?;
            finite(file, &format!("regions[{k}].polygon[{p}][1]"), pt[1])?;
        }
        regions.push(Region::with_surface(r.material, f, r.polygon));
    }
    Ok(regions)
}

/// The file's obstacles, checked.
fn obstacles_of(file: &str, raw: Vec<RawObstacle>) -> Result<Vec<BoxObstacle>, TerrainError> {
    let mut obstacles = Vec::with_capacity(raw.len());
    for (k, o) in raw.into_iter().enumerate() {
        let b = o.box_;
        for a in 0..3 {
            finite(
                file,
                &format!("obstacles[{k}].box.center[{a}]"),
                b.center[a],
            )?;
            if !(b.size[a].is_finite() && b.size[a] > 0.0) {
                return Err(TerrainError::field(
                    file,
                    format!("obstacles[{k}].box.size[{a}]"),
                    format!("{} is not a size (expected metres > 0)", b.size[a]),
                ));
            }
        }
        finite(file, &format!("obstacles[{k}].box.yaw"), b.yaw)?;
        obstacles.push(BoxObstacle {
            center: b.center,
            size: b.size,
            yaw: b.yaw,
        });
    }
    Ok(obstacles)
}

/// Checks the terrain's `start`, if it has one: finite, and on the map.
fn check_start(file: &str, terrain: &Terrain) -> Result<(), TerrainError> {
    if let Some(s) = terrain.start {
        for (a, v) in s.iter().enumerate() {
            finite(file, &format!("start[{a}]"), *v)?;
        }
        if !terrain.contains(s[0], s[1]) {
            return Err(TerrainError::field(
                file,
                "start",
                format!(
                    "({}, {}) is outside the terrain {:?} (expected a point on the map)",
                    s[0],
                    s[1],
                    terrain.bounds()
                ),
            ));
        }
    }
    Ok(())
}

fn inline_heights(
    file: &str,
    rows: Vec<Vec<f64>>,
) -> Result<(usize, usize, Vec<f64>), TerrainError> {
    let ny = rows.len();
    if ny < 2 {
        return Err(TerrainError::field(
            file,
            "heights",
            format!("has {ny} rows (expected at least 2)"),
        ));
    }
    let nx = rows[0].len();
    if nx < 2 {
        return Err(TerrainError::field(
            file,
            "heights[0]",
            format!("has {nx} values (expected at least 2)"),
        ));
    }
    let mut heights = Vec::with_capacity(nx * ny);
    for (j, row) in rows.iter().enumerate() {
        if row.len() != nx {
            return Err(TerrainError::field(
                file,
                format!("heights[{j}]"),
                format!("has {} values (expected {nx}, like row 0)", row.len()),
            ));
        }
        for (i, h) in row.iter().enumerate() {
            heights.push(finite(file, &format!("heights[{j}][{i}]"), *h)?);
        }
    }
    Ok((nx, ny, heights))
}

fn png_heights(
    file: &str,
    read: Resolver,
    name: &str,
    range: [f64; 2],
) -> Result<(usize, usize, Vec<f64>), TerrainError> {
    let bad = |msg: String| TerrainError::field(file, "heightmap", format!("{name}: {msg}"));
    let bytes = read(name).map_err(bad)?;
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::IDENTITY);
    let mut reader = decoder
        .read_info()
        .map_err(|e| bad(format!("not a readable PNG ({e})")))?;
    let (w, h, color, depth) = {
        let info = reader.info();
        (
            info.width as usize,
            info.height as usize,
            info.color_type,
            info.bit_depth,
        )
    };
    if color != png::ColorType::Grayscale {
        return Err(bad(format!(
            "is {color:?} (expected an 8- or 16-bit greyscale PNG)"
        )));
    }
    let max = match depth {
        png::BitDepth::Eight => 255.0,
        png::BitDepth::Sixteen => 65535.0,
        other => return Err(bad(format!("has bit depth {other:?} (expected 8 or 16)"))),
    };
    if w < 2 || h < 2 || w > MAX_SAMPLES_PER_SIDE || h > MAX_SAMPLES_PER_SIDE {
        return Err(bad(format!(
            "is {w} x {h} pixels (expected 2 to {MAX_SAMPLES_PER_SIDE} per side)"
        )));
    }
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| bad(format!("cannot decode ({e})")))?;
    let bytes = &buf[..frame.buffer_size()];
    let stride = frame.line_size;
    let scale = (range[1] - range[0]) / max;
    let mut heights = vec![0.0; w * h];
    for row in 0..h {
        // PNG row 0 is the top of the image = the largest y.
        let j = h - 1 - row;
        let line = &bytes[row * stride..(row + 1) * stride];
        for i in 0..w {
            let grey = if depth == png::BitDepth::Eight {
                line[i] as f64
            } else {
                u16::from_be_bytes([line[2 * i], line[2 * i + 1]]) as f64
            };
            heights[j * w + i] = range[0] + grey * scale;
        }
    }
    Ok((w, h, heights))
}

/// Heights (row-major, `heights[j * nx + i]`) as a greyscale PNG heightmap that a terrain
/// file reads back: black = `range[0]`, white = `range[1]`, row 0 = largest y.
pub fn heightmap_png(
    nx: usize,
    ny: usize,
    heights: &[f64],
    range: [f64; 2],
    sixteen_bit: bool,
) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, nx as u32, ny as u32);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(if sixteen_bit {
        png::BitDepth::Sixteen
    } else {
        png::BitDepth::Eight
    });
    let max = if sixteen_bit { 65535.0 } else { 255.0 };
    let span = (range[1] - range[0]).max(f64::MIN_POSITIVE);
    let mut data = Vec::with_capacity(nx * ny * if sixteen_bit { 2 } else { 1 });
    for row in 0..ny {
        let j = ny - 1 - row;
        for i in 0..nx {
            let g = (((heights[j * nx + i] - range[0]) / span).clamp(0.0, 1.0) * max).round();
            if sixteen_bit {
                data.extend_from_slice(&(g as u16).to_be_bytes());
            } else {
                data.push(g as u8);
            }
        }
    }
    let mut w = enc.write_header()?;
    w.write_image_data(&data)?;
    w.finish()?;
    Ok(out)
}

/// The terrain as a terrain file (the format [`Terrain::from_json`] reads) with inline
/// heights rounded to 0.1 mm and every material it knows in its `materials` table: what a
/// recording attaches so that a replay, or training from it, has the ground it was made on.
pub fn to_file_json(t: &Terrain) -> serde_json::Value {
    let rows: Vec<Vec<f64>> = t
        .heights
        .chunks(t.nx.max(1))
        .map(|row| row.iter().map(|h| (h * 1e4).round() / 1e4).collect())
        .collect();
    let materials: serde_json::Map<String, serde_json::Value> = t
        .materials
        .iter()
        .map(|(n, s)| {
            (
                n.clone(),
                serde_json::json!({"friction": s.friction, "lateral": s.lateral, "resistance": s.resistance}),
            )
        })
        .collect();
    let mut v = serde_json::json!({
        "name": t.name,
        "resolution": t.resolution,
        "origin": t.origin,
        "heights": rows,
        "friction": t.default_friction,
        "materials": materials,
        "regions": t.regions.iter().map(|r| serde_json::json!({"material": r.material, "polygon": r.polygon})).collect::<Vec<_>>(),
        "obstacles": t.obstacles.iter().map(|b| serde_json::json!({"box": {"center": b.center, "size": b.size, "yaw": b.yaw}})).collect::<Vec<_>>(),
    });
    if let Some(s) = t.start {
        v["start"] = serde_json::json!(s);
    }
    v
}
