//! The live map on the wire: `map_tiles` messages carry the tiles of the elevation map that
//! changed (a dashboard that connects gets every tile seen so far once, `full`), never the
//! whole grid each time.

use crate::mapping::{ElevationMap, TILE};
use base64::Engine;
use schemars::JsonSchema;
use serde::Serialize;

/// Changed tiles of the live elevation map.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MapTiles {
    /// Server time (s).
    pub t: f64,
    /// Cell size (m).
    pub resolution: f64,
    /// World position of cell (0, 0)'s centre.
    pub origin: [f64; 2],
    /// Cells along x and y of the whole map.
    pub size: [usize; 2],
    /// Side of a tile (cells).
    pub tile: usize,
    /// Every tile seen so far (a new client's first message): tiles not listed are unknown.
    pub full: bool,
    /// Cells observed so far.
    pub known_cells: usize,
    pub tiles: Vec<MapTile>,
    /// Where the depth camera looked last, for drawing its field of view.
    pub camera: Option<CameraView>,
}

/// One tile: heights in millimetres, row-major from its first cell (i, j) along +x, rows
/// along +y; -32768 unknown, -32767 below a ray but not observed, -32766 a drop.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MapTile {
    /// First cell.
    pub i: usize,
    pub j: usize,
    /// Cells along x and y.
    pub w: usize,
    pub h: usize,
    /// Base64 of the heights as little-endian i16.
    pub mm: String,
}

/// The depth camera's last view on the map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct CameraView {
    pub x: f64,
    pub y: f64,
    /// Heading of its optical axis (rad).
    pub yaw: f64,
    /// Horizontal field of view (rad).
    pub hfov: f64,
    /// Nearest and farthest depth it measures (m).
    pub range: [f64; 2],
}

impl MapTiles {
    /// The tiles `which` of `map`, as of server time `t`.
    pub fn of(
        map: &ElevationMap,
        which: &[(usize, usize)],
        full: bool,
        t: f64,
        camera: Option<CameraView>,
    ) -> MapTiles {
        let b64 = base64::engine::general_purpose::STANDARD;
        let tiles = which
            .iter()
            .map(|&(ti, tj)| {
                let ([i, j], [w, h], mm) = map.tile_mm(ti, tj);
                let bytes: Vec<u8> = mm.iter().flat_map(|v| v.to_le_bytes()).collect();
                MapTile {
                    i,
                    j,
                    w,
                    h,
                    mm: b64.encode(bytes),
                }
            })
            .collect();
        MapTiles {
            t,
            resolution: map.resolution(),
            origin: map.origin(),
            size: map.size(),
            tile: TILE,
            full,
            known_cells: map.known_cells(),
            tiles,
            camera,
        }
    }

    /// Every tile of `map` with anything in it (for a client that just connected).
    pub fn snapshot(map: &ElevationMap, t: f64, camera: Option<CameraView>) -> MapTiles {
        let [tx, ty] = map.tiles();
        let seen: Vec<(usize, usize)> = (0..ty)
            .flat_map(|tj| (0..tx).map(move |ti| (ti, tj)))
            .filter(|&(ti, tj)| map.tile_has_data(ti, tj))
            .collect();
        MapTiles::of(map, &seen, true, t, camera)
    }
}
