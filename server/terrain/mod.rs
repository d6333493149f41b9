//! Terrain: the `*.terrain.json` file format, its checks, and the queries every engine needs
//! (height, slope, friction and material at a point; obstacles).
//!
//! Owns no physics: `physics` turns a [`Terrain`] into rapier colliders. Reads files only in
//! [`Terrain::load`]; everything else is pure and works on the checked in-memory value.
//!
//! The file format is a contract (see `DESIGN.md`): exactly one of inline `heights`
//! (`heights[j][i]` at x = origin.x + i·resolution, y = origin.y + j·resolution) or a grey
//! PNG `heightmap` (row 0 is the largest y, as in ROS map_server), default `friction`,
//! optional material `regions`, `materials` and box `obstacles`.

mod file;

use serde::Serialize;
use std::path::Path;

pub use file::{write_heightmap_png, TerrainError};

/// The shipped terrains, compiled into the binary so the default runs from anywhere.
static BUILTIN: include_dir::Dir<'_> = include_dir::include_dir!("$CARGO_MANIFEST_DIR/terrains");

/// The terrain `tracksight serve` uses when none is given.
pub const DEFAULT_TERRAIN: &str = "disaster-site";

/// Friction coefficients of the materials every terrain may name without declaring them.
///
/// Values follow the surfaces of the seed's slip experiments (chapter 5: asphalt, vinyl
/// flooring, artificial turf, grass and gravel) for rubber tracks; a file's `materials`
/// table overrides or extends them.
pub const BUILTIN_MATERIALS: &[(&str, f64)] = &[
    ("asphalt", 0.9),
    ("concrete", 0.8),
    ("vinyl", 0.45),
    ("artificial-turf", 0.7),
    ("grass-gravel", 0.55),
    ("gravel", 0.5),
    ("mud", 0.3),
    ("tarp", 0.35),
];

/// A box obstacle standing on or in the terrain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoxObstacle {
    /// Centre in the world frame (m).
    pub center: [f64; 3],
    /// Full extents along the box's own x, y, z (m).
    pub size: [f64; 3],
    /// Rotation about world z (rad).
    pub yaw: f64,
}

/// A polygon of one material; later regions win where they overlap.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Region {
    pub material: String,
    pub friction: f64,
    pub polygon: Vec<[f64; 2]>,
    /// Axis-aligned bounds `[min_x, min_y, max_x, max_y]`, for a cheap first test.
    #[serde(skip)]
    bounds: [f64; 4],
}

impl Region {
    pub fn new(material: String, friction: f64, polygon: Vec<[f64; 2]>) -> Self {
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for p in &polygon {
            b[0] = b[0].min(p[0]);
            b[1] = b[1].min(p[1]);
            b[2] = b[2].max(p[0]);
            b[3] = b[3].max(p[1]);
        }
        Self {
            material,
            friction,
            polygon,
            bounds: b,
        }
    }

    /// Even-odd point in polygon test.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let b = self.bounds;
        if x < b[0] || x > b[2] || y < b[1] || y > b[3] {
            return false;
        }
        let poly = &self.polygon;
        let mut inside = false;
        let mut j = poly.len() - 1;
        for i in 0..poly.len() {
            let (xi, yi) = (poly[i][0], poly[i][1]);
            let (xj, yj) = (poly[j][0], poly[j][1]);
            if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
                inside = !inside;
            }
            j = i;
        }
        inside
    }
}

/// A checked terrain: a regular height grid plus materials and obstacles.
#[derive(Debug, Clone, PartialEq)]
pub struct Terrain {
    pub name: String,
    /// Grid spacing (m), the same along x and y.
    pub resolution: f64,
    /// World position of sample (0, 0).
    pub origin: [f64; 2],
    /// Samples along x.
    pub nx: usize,
    /// Samples along y.
    pub ny: usize,
    /// Heights (m), row-major: `heights[j * nx + i]` at (origin.x + i·res, origin.y + j·res).
    pub heights: Vec<f64>,
    /// Coulomb friction outside every region.
    pub default_friction: f64,
    pub regions: Vec<Region>,
    pub obstacles: Vec<BoxObstacle>,
    /// Every material the file may name, with its friction (built-ins and the file's own).
    pub materials: Vec<(String, f64)>,
    /// Suggested start pose `[x, y, yaw]` from the file, if it has one.
    pub start: Option<[f64; 3]>,
}

impl Terrain {
    /// Reads and checks a terrain file; a heightmap PNG is read from the file's folder.
    pub fn load(path: &Path) -> Result<Terrain, TerrainError> {
        file::load(path)
    }

    /// Parses a terrain from JSON text; `dir` is where a `heightmap` PNG is looked up and
    /// `label` names the source in error messages.
    pub fn from_json(text: &str, label: &str, dir: &Path) -> Result<Terrain, TerrainError> {
        file::parse(text, label, &|name| file::read_beside(dir, name))
    }

    /// One of the terrains shipped in `terrains/` (compiled in), by name.
    pub fn builtin(name: &str) -> Option<Result<Terrain, TerrainError>> {
        let file = BUILTIN.get_file(format!("{name}.terrain.json"))?;
        let text = file.contents_utf8()?;
        let label = format!("terrains/{name}.terrain.json (built in)");
        let read = |n: &str| {
            BUILTIN
                .get_file(n)
                .map(|f| f.contents().to_vec())
                .ok_or_else(|| format!("no built-in file {n}"))
        };
        Some(file::parse(text, &label, &read))
    }

    /// Names of the built-in terrains.
    pub fn builtin_names() -> Vec<String> {
        let mut names: Vec<String> = BUILTIN
            .files()
            .filter_map(|f| {
                f.path()
                    .to_str()?
                    .strip_suffix(".terrain.json")
                    .map(str::to_string)
            })
            .collect();
        names.sort();
        names
    }

    /// A flat terrain, handy for tests and benchmarks.
    pub fn flat(name: &str, size_m: f64, resolution: f64, friction: f64) -> Terrain {
        let n = (size_m / resolution).round() as usize + 1;
        Terrain {
            name: name.to_string(),
            resolution,
            origin: [0.0, 0.0],
            nx: n,
            ny: n,
            heights: vec![0.0; n * n],
            default_friction: friction,
            regions: Vec::new(),
            obstacles: Vec::new(),
            materials: builtin_materials(),
            start: None,
        }
    }

    /// Extent along x (m).
    pub fn size_x(&self) -> f64 {
        (self.nx - 1) as f64 * self.resolution
    }

    /// Extent along y (m).
    pub fn size_y(&self) -> f64 {
        (self.ny - 1) as f64 * self.resolution
    }

    /// `[min_x, min_y, max_x, max_y]` of the height grid.
    pub fn bounds(&self) -> [f64; 4] {
        [
            self.origin[0],
            self.origin[1],
            self.origin[0] + self.size_x(),
            self.origin[1] + self.size_y(),
        ]
    }

    pub fn contains(&self, x: f64, y: f64) -> bool {
        let b = self.bounds();
        x >= b[0] && x <= b[2] && y >= b[1] && y <= b[3]
    }

    /// Centre of the grid in the world frame.
    pub fn center(&self) -> [f64; 2] {
        let b = self.bounds();
        [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0]
    }

    /// Height sample at grid index (i, j).
    pub fn sample(&self, i: usize, j: usize) -> f64 {
        self.heights[j * self.nx + i]
    }

    /// `(min, max)` of the height samples.
    pub fn height_range(&self) -> (f64, f64) {
        self.heights
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &h| {
                (lo.min(h), hi.max(h))
            })
    }

    /// Bilinear height at (x, y), clamped to the grid's edge outside it.
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        let fx = ((x - self.origin[0]) / self.resolution).clamp(0.0, (self.nx - 1) as f64);
        let fy = ((y - self.origin[1]) / self.resolution).clamp(0.0, (self.ny - 1) as f64);
        let i = (fx.floor() as usize).min(self.nx - 2);
        let j = (fy.floor() as usize).min(self.ny - 2);
        let (tx, ty) = (fx - i as f64, fy - j as f64);
        let h00 = self.sample(i, j);
        let h10 = self.sample(i + 1, j);
        let h01 = self.sample(i, j + 1);
        let h11 = self.sample(i + 1, j + 1);
        h00 * (1.0 - tx) * (1.0 - ty)
            + h10 * tx * (1.0 - ty)
            + h01 * (1.0 - tx) * ty
            + h11 * tx * ty
    }

    /// The region whose material covers (x, y), if any (the last listed wins).
    pub fn region_at(&self, x: f64, y: f64) -> Option<&Region> {
        self.regions.iter().rev().find(|r| r.contains(x, y))
    }

    /// Coulomb friction of the ground at (x, y).
    pub fn friction_at(&self, x: f64, y: f64) -> f64 {
        self.region_at(x, y)
            .map_or(self.default_friction, |r| r.friction)
    }

    /// Name of the material at (x, y); `"default"` outside every region.
    pub fn material_at(&self, x: f64, y: f64) -> &str {
        self.region_at(x, y)
            .map_or("default", |r| r.material.as_str())
    }
}

/// The built-in material table as owned pairs.
pub fn builtin_materials() -> Vec<(String, f64)> {
    BUILTIN_MATERIALS
        .iter()
        .map(|(n, f)| (n.to_string(), *f))
        .collect()
}

#[cfg(test)]
mod tests;
