//! Terrain: the `*.terrain.json` file format, its checks, and the queries every engine needs
//! (height, slope, friction and material at a point; obstacles).
//!
//! Owns no physics: `physics` turns a [`Terrain`] into rapier colliders. Reads files only in
//! `config::load_terrain_file`; everything here is pure and works on the checked in-memory value.
//!
//! The file format is a contract (see `DESIGN.md`): exactly one of inline `heights`
//! (`heights[j][i]` at x = origin.x + i·resolution, y = origin.y + j·resolution) or a grey
//! PNG `heightmap` (row 0 is the largest y, as in ROS map_server), default `friction`,
//! optional material `regions`, `materials` and box `obstacles`.

mod file;
pub mod generate;

use serde::Serialize;

pub use file::{heightmap_png, Resolver, TerrainError};

/// The shipped terrains, compiled into the binary so the default runs from anywhere.
static BUILTIN: include_dir::Dir<'_> =
    include_dir::include_dir!("$CARGO_MANIFEST_DIR/../../terrains");

/// The terrain `tracksight serve` uses when none is given.
pub const DEFAULT_TERRAIN: &str = "disaster-site";

/// How a ground material meets a track: the physics `physics::friction` applies.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Surface {
    /// Coulomb friction along the track (the belt's grip).
    pub friction: f64,
    /// Friction across the track, as a multiple of `friction`: above 1 the ground resists a
    /// skid-steer turn (treads catching in the cracks of asphalt), below 1 the track slides
    /// sideways easily (tread tips on a hard, smooth floor). Default 1.
    pub lateral: f64,
    /// Deformation resistance: a force of `resistance` times the load opposing the chassis'
    /// motion over the ground where the track presses in (treads digging into turf, grass
    /// or gravel), forwards and, more, while turning. Default 0.
    pub resistance: f64,
}

impl Surface {
    /// Plain Coulomb friction, the same in every direction, no deformation.
    pub const fn coulomb(friction: f64) -> Surface {
        Surface {
            friction,
            lateral: 1.0,
            resistance: 0.0,
        }
    }
}

/// Deterministic value noise in [-1, 1] on an integer lattice, smoothly interpolated: the
/// undulation of the built-in terrains (`examples/make_terrains.rs`) and of the pads
/// `terrain collect --ground uneven` drives on.
pub fn value_noise(x: f64, y: f64, seed: u32) -> f64 {
    fn hash(i: i64, j: i64, seed: u32) -> f64 {
        let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ seed as u64;
        h ^= h >> 33;
        h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
        h ^= h >> 33;
        (h as f64 / u64::MAX as f64) * 2.0 - 1.0
    }
    let (i, j) = (x.floor() as i64, y.floor() as i64);
    let (tx, ty) = (x - x.floor(), y - y.floor());
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (s(tx), s(ty));
    let a = hash(i, j, seed) * (1.0 - sx) + hash(i + 1, j, seed) * sx;
    let b = hash(i, j + 1, seed) * (1.0 - sx) + hash(i + 1, j + 1, seed) * sx;
    a * (1.0 - sy) + b * sy
}

/// The materials every terrain may name without declaring them.
///
/// Values follow the surfaces of the seed's slip experiments (5.5.1) for rubber tracks with
/// protruding treads: vinyl flooring is hard and smooth, only the tread tips touch it, and
/// the tracks slide (low friction, sideways most of all); asphalt grips the treads in its
/// cracks and resists turning most; artificial turf and grass-gravel deform, the treads dig
/// in and resist motion, turning most. A file's `materials` table overrides or extends
/// them.
pub const BUILTIN_MATERIALS: &[(&str, Surface)] = &[
    (
        "asphalt",
        Surface {
            friction: 0.9,
            lateral: 1.4,
            resistance: 0.0,
        },
    ),
    ("concrete", Surface::coulomb(0.8)),
    (
        "vinyl",
        Surface {
            friction: 0.45,
            lateral: 0.6,
            resistance: 0.0,
        },
    ),
    (
        "artificial-turf",
        Surface {
            friction: 0.7,
            lateral: 1.0,
            resistance: 0.05,
        },
    ),
    (
        "grass-gravel",
        Surface {
            friction: 0.55,
            lateral: 1.0,
            resistance: 0.04,
        },
    ),
    ("gravel", Surface::coulomb(0.5)),
    ("mud", Surface::coulomb(0.3)),
    ("tarp", Surface::coulomb(0.35)),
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

impl BoxObstacle {
    /// Corners of the box's footprint on the ground plane, counter-clockwise.
    pub fn footprint(&self) -> [(f64, f64); 4] {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        let (hx, hy) = (self.size[0] / 2.0, self.size[1] / 2.0);
        let at = |dx: f64, dy: f64| {
            (
                self.center[0] + dx * c - dy * s,
                self.center[1] + dx * s + dy * c,
            )
        };
        [at(hx, hy), at(-hx, hy), at(-hx, -hy), at(hx, -hy)]
    }

    /// Whether the footprint overlaps the rectangle `corners` (given corner by corner, in
    /// order); touching counts.
    pub fn overlaps(&self, corners: &[(f64, f64); 4]) -> bool {
        self.gap(corners) <= 0.0
    }

    /// The gap (m) between the footprint and the rectangle `corners` (corner by corner, in
    /// order): the widest separation of their shadows on the four edge normals (separating
    /// axis test). Positive means apart, by no more than the true distance (equal when a
    /// face of one looks at the other); zero or less means they overlap.
    pub fn gap(&self, corners: &[(f64, f64); 4]) -> f64 {
        let other = self.footprint();
        let axes = |p: &[(f64, f64); 4]| {
            [(p[1], p[0]), (p[3], p[0])].map(|(a, b)| {
                let (dx, dy) = (a.0 - b.0, a.1 - b.1);
                let n = dx.hypot(dy).max(1e-12);
                (dx / n, dy / n)
            })
        };
        axes(corners)
            .into_iter()
            .chain(axes(&other))
            .map(|(ax, ay)| {
                let proj = |p: &[(f64, f64); 4]| {
                    p.iter()
                        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| {
                            let d = q.0 * ax + q.1 * ay;
                            (lo.min(d), hi.max(d))
                        })
                };
                let (a0, a1) = proj(corners);
                let (b0, b1) = proj(&other);
                (b0 - a1).max(a0 - b1)
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The point of the footprint closest to (x, y) (the point itself when inside).
    pub fn closest_point(&self, x: f64, y: f64) -> (f64, f64) {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        let (dx, dy) = (x - self.center[0], y - self.center[1]);
        let (lx, ly) = (dx * c + dy * s, -dx * s + dy * c);
        let lx = lx.clamp(-self.size[0] / 2.0, self.size[0] / 2.0);
        let ly = ly.clamp(-self.size[1] / 2.0, self.size[1] / 2.0);
        (
            self.center[0] + lx * c - ly * s,
            self.center[1] + lx * s + ly * c,
        )
    }
}

/// A rectangle of new height samples for part of a terrain: what a robot's sensing (or
/// `POST /api/terrain/patch`) reports. JSON: `{"origin": [x, y], "resolution": r,
/// "heights": [[...], ...]}` with `heights[j][i]` at (x + i·r, y + j·r), as in a terrain file.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
#[serde(try_from = "HeightPatchFile")]
pub struct HeightPatch {
    pub origin: [f64; 2],
    pub resolution: f64,
    pub nx: usize,
    pub ny: usize,
    /// Row-major, `heights[j * nx + i]`.
    pub heights: Vec<f64>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct HeightPatchFile {
    origin: [f64; 2],
    resolution: f64,
    heights: Vec<Vec<f64>>,
}

impl TryFrom<HeightPatchFile> for HeightPatch {
    type Error = String;

    fn try_from(f: HeightPatchFile) -> Result<Self, String> {
        if !(f.resolution.is_finite() && f.resolution > 0.0) {
            return Err(format!(
                "resolution: expected a positive number of metres, got {}",
                f.resolution
            ));
        }
        if !f.origin.iter().all(|v| v.is_finite()) {
            return Err("origin: expected two finite numbers [x, y]".into());
        }
        let ny = f.heights.len();
        let nx = f.heights.first().map_or(0, Vec::len);
        if nx < 2 || ny < 2 {
            return Err(format!(
                "heights: expected at least 2 rows of at least 2 samples, got {ny} rows of {nx}"
            ));
        }
        if nx * ny > 4_000_000 {
            return Err(format!(
                "heights: {nx} x {ny} samples is more than a patch may hold (4 million)"
            ));
        }
        let mut heights = Vec::with_capacity(nx * ny);
        for (j, row) in f.heights.iter().enumerate() {
            if row.len() != nx {
                return Err(format!(
                    "heights[{j}]: expected {nx} samples like row 0, got {}",
                    row.len()
                ));
            }
            if let Some(i) = row.iter().position(|h| !h.is_finite()) {
                return Err(format!(
                    "heights[{j}][{i}]: expected a finite height in metres"
                ));
            }
            heights.extend_from_slice(row);
        }
        Ok(HeightPatch {
            origin: f.origin,
            resolution: f.resolution,
            nx,
            ny,
            heights,
        })
    }
}

impl HeightPatch {
    /// `[min_x, min_y, max_x, max_y]`.
    pub fn bounds(&self) -> [f64; 4] {
        [
            self.origin[0],
            self.origin[1],
            self.origin[0] + (self.nx - 1) as f64 * self.resolution,
            self.origin[1] + (self.ny - 1) as f64 * self.resolution,
        ]
    }

    /// The samples of `terrain` inside `[min_x, min_y, max_x, max_y]` as a patch (how the
    /// simulated robot "senses" the ground around it).
    pub fn from_terrain(terrain: &Terrain, b: [f64; 4]) -> Option<HeightPatch> {
        let t = terrain.crop(b)?;
        Some(HeightPatch {
            origin: t.origin,
            resolution: t.resolution,
            nx: t.nx,
            ny: t.ny,
            heights: t.heights,
        })
    }

    /// Bilinear height at (x, y), clamped to the patch's edge.
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        let grid = Grid {
            heights: &self.heights,
            nx: self.nx,
            ny: self.ny,
            origin: self.origin,
            res: self.resolution,
        };
        bilinear(&grid, x, y)
    }
}

/// A row-major grid of height samples, borrowed from a terrain or a patch.
#[derive(Debug, Clone, Copy)]
struct Grid<'a> {
    /// The samples, row by row (`nx` a row).
    heights: &'a [f64],
    /// Samples along x.
    nx: usize,
    /// Samples along y.
    ny: usize,
    /// World position of sample (0, 0) (m).
    origin: [f64; 2],
    /// Sample spacing (m).
    res: f64,
}

/// Bilinear interpolation in a grid of at least 2 x 2 samples, clamped to its edge.
fn bilinear(g: &Grid, x: f64, y: f64) -> f64 {
    let Grid {
        heights: h,
        nx,
        ny,
        origin,
        res,
    } = *g;
    let fx = ((x - origin[0]) / res).clamp(0.0, (nx - 1) as f64);
    let fy = ((y - origin[1]) / res).clamp(0.0, (ny - 1) as f64);
    let i = (fx.floor() as usize).min(nx - 2);
    let j = (fy.floor() as usize).min(ny - 2);
    let (tx, ty) = (fx - i as f64, fy - j as f64);
    let s = |i: usize, j: usize| h[j * nx + i];
    s(i, j) * (1.0 - tx) * (1.0 - ty)
        + s(i + 1, j) * tx * (1.0 - ty)
        + s(i, j + 1) * (1.0 - tx) * ty
        + s(i + 1, j + 1) * tx * ty
}

/// A polygon of one material; later regions win where they overlap.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Region {
    pub material: String,
    pub friction: f64,
    /// The material's full physics (`friction` is `surface.friction`).
    #[serde(skip)]
    pub surface: Surface,
    pub polygon: Vec<[f64; 2]>,
    /// Axis-aligned bounds `[min_x, min_y, max_x, max_y]`, for a cheap first test.
    #[serde(skip)]
    bounds: [f64; 4],
}

impl Region {
    pub fn new(material: String, friction: f64, polygon: Vec<[f64; 2]>) -> Self {
        Self::with_surface(material, Surface::coulomb(friction), polygon)
    }

    pub fn with_surface(material: String, surface: Surface, polygon: Vec<[f64; 2]>) -> Self {
        let friction = surface.friction;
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
            surface,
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
    /// Every material the file may name, with its physics (built-ins and the file's own).
    pub materials: Vec<(String, Surface)>,
    /// Suggested start pose `[x, y, yaw]` from the file, if it has one.
    pub start: Option<[f64; 3]>,
}

impl Terrain {
    /// Parses and checks a terrain from JSON text; `read` fetches a file it names (its
    /// `heightmap` PNG) and `label` names the source in error messages. No IO of its own:
    /// `config::load_terrain_file` reads a terrain file and the files beside it.
    pub fn from_json(text: &str, label: &str, read: Resolver) -> Result<Terrain, TerrainError> {
        file::parse(text, label, read)
    }

    /// The terrain as a terrain file that [`Terrain::from_json`] reads back (inline heights
    /// to 0.1 mm): what recordings carry.
    pub fn to_file_json(&self) -> serde_json::Value {
        file::to_file_json(self)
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
        let grid = Grid {
            heights: &self.heights,
            nx: self.nx,
            ny: self.ny,
            origin: self.origin,
            res: self.resolution,
        };
        bilinear(&grid, x, y)
    }

    /// The part of the terrain covering `[min_x, min_y, max_x, max_y]` (snapped outward to
    /// whole samples, clipped to the grid) with every region and the obstacles that reach
    /// into it: what a local simulation needs. `None` if the box misses the grid.
    pub fn crop(&self, b: [f64; 4]) -> Option<Terrain> {
        let res = self.resolution;
        let idx = |v: f64, o: f64, n: usize, up: bool| {
            let f = (v - o) / res;
            let f = if up { f.ceil() } else { f.floor() };
            f.clamp(0.0, (n - 1) as f64) as usize
        };
        let (i0, i1) = (
            idx(b[0], self.origin[0], self.nx, false),
            idx(b[2], self.origin[0], self.nx, true),
        );
        let (j0, j1) = (
            idx(b[1], self.origin[1], self.ny, false),
            idx(b[3], self.origin[1], self.ny, true),
        );
        if i1 <= i0 || j1 <= j0 {
            return None;
        }
        let (nx, ny) = (i1 - i0 + 1, j1 - j0 + 1);
        let mut heights = Vec::with_capacity(nx * ny);
        for j in j0..=j1 {
            heights.extend_from_slice(&self.heights[j * self.nx + i0..=j * self.nx + i1]);
        }
        let origin = [
            self.origin[0] + i0 as f64 * res,
            self.origin[1] + j0 as f64 * res,
        ];
        let (x1, y1) = (
            origin[0] + (nx - 1) as f64 * res,
            origin[1] + (ny - 1) as f64 * res,
        );
        let rect = [
            (x1, y1),
            (origin[0], y1),
            (origin[0], origin[1]),
            (x1, origin[1]),
        ];
        Some(Terrain {
            name: format!("{} (crop)", self.name),
            resolution: res,
            origin,
            nx,
            ny,
            heights,
            default_friction: self.default_friction,
            regions: self.regions.clone(),
            obstacles: self
                .obstacles
                .iter()
                .filter(|o| o.overlaps(&rect))
                .copied()
                .collect(),
            materials: self.materials.clone(),
            start: None,
        })
    }

    /// Writes a patch of heights into the grid: every sample inside the patch takes the
    /// patch's (bilinear) height there. Returns the bounds that changed, or `None` if the
    /// patch misses the grid.
    pub fn apply_patch(&mut self, patch: &HeightPatch) -> Option<[f64; 4]> {
        let pb = patch.bounds();
        let b = self.bounds();
        let cut = [
            pb[0].max(b[0]),
            pb[1].max(b[1]),
            pb[2].min(b[2]),
            pb[3].min(b[3]),
        ];
        if cut[0] > cut[2] || cut[1] > cut[3] {
            return None;
        }
        let res = self.resolution;
        let i0 = ((cut[0] - self.origin[0]) / res - 1e-9).ceil().max(0.0) as usize;
        let i1 = (((cut[2] - self.origin[0]) / res + 1e-9).floor() as usize).min(self.nx - 1);
        let j0 = ((cut[1] - self.origin[1]) / res - 1e-9).ceil().max(0.0) as usize;
        let j1 = (((cut[3] - self.origin[1]) / res + 1e-9).floor() as usize).min(self.ny - 1);
        for j in j0..=j1 {
            for i in i0..=i1 {
                let x = self.origin[0] + i as f64 * res;
                let y = self.origin[1] + j as f64 * res;
                self.heights[j * self.nx + i] = patch.height_at(x, y);
            }
        }
        Some(cut)
    }

    /// Where a robot starts by default: the file's `start`, else the centre heading +x.
    pub fn start_pose(&self) -> crate::geom::PlanarPose {
        let [x, y, yaw] = self.start.unwrap_or_else(|| {
            let c = self.center();
            [c[0], c[1], 0.0]
        });
        crate::geom::PlanarPose { x, y, yaw }
    }

    /// The region whose material covers (x, y), if any (the last listed wins).
    pub fn region_at(&self, x: f64, y: f64) -> Option<&Region> {
        self.region_index_at(x, y).map(|k| &self.regions[k])
    }

    /// The index in `regions` of [`region_at`](Self::region_at)'s region.
    pub fn region_index_at(&self, x: f64, y: f64) -> Option<usize> {
        self.regions.iter().rposition(|r| r.contains(x, y))
    }

    /// Coulomb friction of the ground at (x, y).
    pub fn friction_at(&self, x: f64, y: f64) -> f64 {
        self.region_at(x, y)
            .map_or(self.default_friction, |r| r.friction)
    }

    /// The ground's physics at (x, y): its region's material, else Coulomb friction.
    pub fn surface_at(&self, x: f64, y: f64) -> Surface {
        self.region_at(x, y)
            .map_or(Surface::coulomb(self.default_friction), |r| r.surface)
    }

    /// Name of the material at (x, y); `"default"` outside every region.
    pub fn material_at(&self, x: f64, y: f64) -> &str {
        self.region_at(x, y)
            .map_or("default", |r| r.material.as_str())
    }
}

/// The built-in material table as owned pairs.
pub fn builtin_materials() -> Vec<(String, Surface)> {
    BUILTIN_MATERIALS
        .iter()
        .map(|(n, f)| (n.to_string(), *f))
        .collect()
}

#[cfg(test)]
mod tests;
