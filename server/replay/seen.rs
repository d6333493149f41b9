//! What the robot saw, from a recording: the live map's tiles (`/map`) put back together
//! as a terrain file (`tracksight terrain seen`), so that `predict`, `plan`, `drive` and
//! `serve --terrain` work on the ground as the robot mapped it.

use super::Log;
use crate::terrain::Terrain;
use base64::Engine;

/// The map a recording's `/map` messages built, as a terrain: observed heights, the rest
/// the nearest observed height (a terrain file has no "unknown"); the recording's terrain
/// gives the materials and default friction, no regions or obstacles (what the robot saw
/// of them is in the heights). Returns it and how many cells were observed.
/// The map's grid as the first `/map` message gives it, and its cells (mm, or the unknown
/// codes) as the tiles fill it.
struct Grid {
    res: f64,
    origin: [f64; 2],
    nx: usize,
    ny: usize,
    mm: Vec<i16>,
}

pub fn seen_terrain(log: &Log) -> Result<(Terrain, usize), String> {
    let mut grid: Option<Grid> = None;
    for m in log.messages.iter().filter(|m| m.topic == "/map") {
        let v: serde_json::Value = serde_json::from_str(&m.text)
            .map_err(|e| format!("{}: a /map message: {e}", log.source))?;
        let res = v["resolution"]
            .as_f64()
            .filter(|r| *r > 0.0 && r.is_finite());
        let (Some(res), Some(ox), Some(oy), Some(nx), Some(ny)) = (
            res,
            v["origin"][0].as_f64(),
            v["origin"][1].as_f64(),
            v["size"][0].as_u64().map(|n| n as usize),
            v["size"][1].as_u64().map(|n| n as usize),
        ) else {
            return Err(format!(
                "{}: a /map message without its grid (resolution, origin, size)",
                log.source
            ));
        };
        if nx < 2 || ny < 2 || nx * ny > 50_000_000 {
            return Err(format!("{}: a /map grid of {nx} x {ny} cells", log.source));
        }
        let g = grid.get_or_insert_with(|| Grid {
            res,
            origin: [ox, oy],
            nx,
            ny,
            mm: vec![crate::mapping::TILE_UNKNOWN; nx * ny],
        });
        if g.nx != nx || g.ny != ny {
            return Err(format!(
                "{}: the /map grid changes size mid-recording",
                log.source
            ));
        }
        for t in v["tiles"].as_array().into_iter().flatten() {
            let at = |k: &str| t[k].as_u64().map(|n| n as usize);
            let (Some(i0), Some(j0), Some(w), Some(h)) = (at("i"), at("j"), at("w"), at("h"))
            else {
                continue;
            };
            let Some(bytes) = t["mm"]
                .as_str()
                .and_then(|s| base64::engine::general_purpose::STANDARD.decode(s).ok())
            else {
                continue;
            };
            if bytes.len() != 2 * w * h || i0 + w > nx || j0 + h > ny {
                continue;
            }
            for jj in 0..h {
                for ii in 0..w {
                    let k = 2 * (jj * w + ii);
                    g.mm[(j0 + jj) * nx + i0 + ii] = i16::from_le_bytes([bytes[k], bytes[k + 1]]);
                }
            }
        }
    }
    let Some(Grid {
        res,
        origin,
        nx,
        ny,
        mm,
    }) = grid
    else {
        return Err(format!(
            "{}: no /map topic: record with `serve --map live` (or prior+live) to keep what the robot saw",
            log.source
        ));
    };
    let measured: Vec<f64> = mm
        .iter()
        .map(|&v| {
            if v > crate::mapping::TILE_DROP {
                v as f64 / 1000.0
            } else {
                f64::NAN
            }
        })
        .collect();
    let seen = measured.iter().filter(|h| !h.is_nan()).count();
    if seen == 0 {
        return Err(format!("{}: the map in it saw nothing", log.source));
    }
    let heights = crate::mapping::local::fill_unobserved(&measured, nx, ny, 0.0);
    Ok((
        Terrain {
            name: format!("{} (seen)", log.terrain.name),
            resolution: res,
            origin,
            nx,
            ny,
            heights,
            default_friction: log.terrain.default_friction,
            regions: Vec::new(),
            obstacles: Vec::new(),
            materials: log.terrain.materials.clone(),
            start: log.terrain.start,
        },
        seen,
    ))
}
