//! The live elevation map: what the robot has seen of its ground, fused from its depth
//! sensing in the manner of ANYmal's `elevation_mapping` (Fankhauser et al.).
//!
//! A grid in the map frame; each cell holds a fused height with its variance and the time
//! it was last seen, or nothing until it is observed. A measurement's variance grows with
//! the square of its range. Per cell, a measurement within a few sigma of the cell is
//! Kalman-fused; one higher than that replaces the cell (walls and rubble are not averaged
//! away: a cell seen from above keeps its top); one lower is ignored. Every ray also says
//! the ground along it is below it: cells it passes over take that as an upper bound
//! (what reveals a ditch whose floor the camera cannot see), and a cell whose height the
//! ray passes through was wrong (something moved) and is lowered.
//!
//! Pure and synchronous; the caller passes the time. [`depth`] turns depth images into
//! rays and renders them for the simulated robot; [`local`] makes the predictor's world
//! from the map; [`colour`] draws the simulated robot's colour (rear) camera.

pub mod colour;
pub mod depth;
pub mod local;
pub mod scan;

use crate::terrain::Terrain;

/// Side of a map tile (cells): the unit of change the dashboard is sent.
pub const TILE: usize = 32;

/// How fusion weighs what it is told.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapParams {
    /// A measurement more than this many sigma above a cell replaces it; more than this
    /// many below is ignored. Default 3 (as `elevation_mapping`'s Mahalanobis threshold).
    pub outlier_sigma: f64,
    /// Smallest variance a cell keeps (m^2): the map never believes itself to the
    /// millimetre. Default (5 mm)^2.
    pub min_variance: f64,
    /// Variance a measurement has at least (m^2): the robot's pose error. Default (1 cm)^2.
    pub pose_variance: f64,
    /// Rays are trusted as upper bounds only this far short of their end (m), so that a
    /// noisy return does not carve the ground it hit. Default 0.15.
    pub carve_margin_m: f64,
    /// A ray that passes over an unobserved cell this far below the lowest ground it
    /// passed over before (m) shows the ground falling away there: a drop, the floor of a
    /// ditch the camera cannot see. Default 0.1.
    pub drop_min_m: f64,
}

impl Default for MapParams {
    fn default() -> Self {
        Self {
            outlier_sigma: 3.0,
            min_variance: 0.005 * 0.005,
            pose_variance: 0.01 * 0.01,
            carve_margin_m: 0.15,
            drop_min_m: 0.1,
        }
    }
}

/// One ray of a depth sensor in the map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    pub from: [f64; 3],
    /// Where it hit, or where it ends at the sensor's range when nothing was returned.
    pub to: [f64; 3],
    /// It returned: a miss is neither fused nor trusted as an upper bound.
    pub hit: bool,
    /// Standard deviation of the return along the ray (m).
    pub sigma_m: f64,
}

/// What fusing one batch of rays did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FuseStats {
    pub hits: usize,
    /// Cells seen for the first time.
    pub new_cells: usize,
    /// Cells whose height was replaced by a higher return.
    pub raised: usize,
    /// Cells lowered because a ray passed below their height.
    pub cleared: usize,
}

/// The state of one cell, as the map's users see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cell {
    /// Never observed, and no ray has passed over it.
    Unknown,
    /// Not observed, but rays passed over it: the ground there is at most this high.
    Below(f64),
    /// Not observed, and a ray passed over it this far below the ground it had passed over
    /// before: the ground falls away there (a drop), at most this high.
    Drop(f64),
    /// Observed: fused height, its variance (m^2), when it was last seen (s).
    Known {
        height: f64,
        variance: f64,
        seen: f64,
    },
}

/// A live elevation map.
#[derive(Debug, Clone)]
pub struct ElevationMap {
    pub params: MapParams,
    origin: [f64; 2],
    res: f64,
    nx: usize,
    ny: usize,
    /// Fused height (NaN: not observed).
    height: Vec<f32>,
    variance: Vec<f32>,
    /// Upper bound from rays passing over (+inf: none).
    below: Vec<f32>,
    /// Upper bound from rays passing over well below the ground before them (+inf: none).
    drop: Vec<f32>,
    seen: Vec<f32>,
    /// Tiles changed since the last [`take_changed`](Self::take_changed).
    dirty: Vec<bool>,
    /// Counts every change, so a user can tell whether anything changed since it looked.
    pub revision: u64,
    /// Times the map moved to follow the robot ([`recentre`](Self::recentre)).
    pub moves: u64,
}

impl ElevationMap {
    /// A blind map covering `[min_x, min_y, max_x, max_y]` with cells of `res` m.
    pub fn new(bounds: [f64; 4], res: f64, params: MapParams) -> ElevationMap {
        let res = if res.is_finite() && res > 0.0 {
            res
        } else {
            0.05
        };
        let n = |lo: f64, hi: f64| (((hi - lo) / res).ceil().max(0.0) as usize + 1).min(20_000);
        let (nx, ny) = (n(bounds[0], bounds[2]), n(bounds[1], bounds[3]));
        let cells = nx * ny;
        let tiles = nx.div_ceil(TILE) * ny.div_ceil(TILE);
        ElevationMap {
            params,
            origin: [bounds[0], bounds[1]],
            res,
            nx,
            ny,
            height: vec![f32::NAN; cells],
            variance: vec![f32::INFINITY; cells],
            below: vec![f32::INFINITY; cells],
            drop: vec![f32::INFINITY; cells],
            seen: vec![f32::NAN; cells],
            dirty: vec![false; tiles],
            revision: 0,
            moves: 0,
        }
    }

    /// A map of the terrain's extent that takes the terrain's heights as a prior: known
    /// everywhere with variance `prior_sigma_m^2`, so that the first observation of a cell
    /// mostly replaces it. Box obstacles stay the terrain's own, outside the map.
    pub fn with_prior(
        terrain: &Terrain,
        res: f64,
        prior_sigma_m: f64,
        params: MapParams,
    ) -> ElevationMap {
        let mut map = ElevationMap::new(terrain.bounds(), res, params);
        let var = (prior_sigma_m * prior_sigma_m) as f32;
        for j in 0..map.ny {
            for i in 0..map.nx {
                let [x, y] = map.center(i, j);
                let k = j * map.nx + i;
                map.height[k] = terrain.height_at(x, y) as f32;
                map.variance[k] = var;
                map.seen[k] = f32::NEG_INFINITY;
            }
        }
        map.dirty.iter_mut().for_each(|d| *d = true);
        map
    }

    pub fn resolution(&self) -> f64 {
        self.res
    }

    pub fn origin(&self) -> [f64; 2] {
        self.origin
    }

    /// Cells along x and y.
    pub fn size(&self) -> [usize; 2] {
        [self.nx, self.ny]
    }

    /// Tiles along x and y.
    pub fn tiles(&self) -> [usize; 2] {
        [self.nx.div_ceil(TILE), self.ny.div_ceil(TILE)]
    }

    /// World position of cell (i, j)'s centre.
    pub fn center(&self, i: usize, j: usize) -> [f64; 2] {
        [
            self.origin[0] + i as f64 * self.res,
            self.origin[1] + j as f64 * self.res,
        ]
    }

    /// The cell containing (x, y), if the map covers it.
    pub fn index(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let fi = ((x - self.origin[0]) / self.res).round();
        let fj = ((y - self.origin[1]) / self.res).round();
        if !(fi >= 0.0 && fj >= 0.0 && fi < self.nx as f64 && fj < self.ny as f64) {
            return None;
        }
        Some((fi as usize, fj as usize))
    }

    /// Cell (i, j); `Unknown` outside the map.
    pub fn cell(&self, i: usize, j: usize) -> Cell {
        if i >= self.nx || j >= self.ny {
            return Cell::Unknown;
        }
        let k = j * self.nx + i;
        let h = self.height[k];
        if h.is_nan() {
            let b = self.below[k];
            if self.drop[k].is_finite() {
                return Cell::Drop(self.drop[k] as f64);
            }
            return if b.is_finite() {
                Cell::Below(b as f64)
            } else {
                Cell::Unknown
            };
        }
        Cell::Known {
            height: h as f64,
            variance: self.variance[k] as f64,
            seen: self.seen[k] as f64,
        }
    }

    /// The cell at (x, y).
    pub fn at(&self, x: f64, y: f64) -> Cell {
        self.index(x, y)
            .map_or(Cell::Unknown, |(i, j)| self.cell(i, j))
    }

    /// Bytes the map's cells take (five f32 a cell, a flag a tile): fixed by its size, for
    /// a map that follows the robot however far it goes.
    pub fn memory_bytes(&self) -> usize {
        self.nx * self.ny * 5 * std::mem::size_of::<f32>() + self.dirty.len()
    }

    /// Cells observed so far.
    pub fn known_cells(&self) -> usize {
        self.height.iter().filter(|h| !h.is_nan()).count()
    }

    fn touch(&mut self, i: usize, j: usize) {
        let t = (j / TILE) * self.nx.div_ceil(TILE) + i / TILE;
        self.dirty[t] = true;
    }

    /// Marks the ground under a footprint as seen at `z` (the robot stands on it): what
    /// the tracks tell of the ground they rest on. `corners` as
    /// [`crate::geom::PlanarPose::rectangle`] gives them.
    pub fn stand(&mut self, corners: &[(f64, f64); 4], z: f64, t: f64) {
        let (lo, hi) = corners.iter().fold(
            ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
            |(lo, hi), p| {
                (
                    [lo[0].min(p.0), lo[1].min(p.1)],
                    [hi[0].max(p.0), hi[1].max(p.1)],
                )
            },
        );
        let inside = |x: f64, y: f64| {
            // Convex quadrilateral, corners in order: same side of every edge.
            let mut sign = 0.0f64;
            for k in 0..4 {
                let (a, b) = (corners[k], corners[(k + 1) % 4]);
                let c = (b.0 - a.0) * (y - a.1) - (b.1 - a.1) * (x - a.0);
                if c != 0.0 {
                    if sign != 0.0 && c.signum() != sign {
                        return false;
                    }
                    sign = c.signum();
                }
            }
            true
        };
        let (Some((i0, j0)), Some((i1, j1))) = (
            self.index(lo[0].max(self.origin[0]), lo[1].max(self.origin[1])),
            self.index(
                hi[0].min(self.origin[0] + (self.nx - 1) as f64 * self.res),
                hi[1].min(self.origin[1] + (self.ny - 1) as f64 * self.res),
            ),
        ) else {
            return;
        };
        let var = (0.02f64 * 0.02) as f32;
        for j in j0..=j1 {
            for i in i0..=i1 {
                let [x, y] = self.center(i, j);
                if !inside(x, y) {
                    continue;
                }
                let k = j * self.nx + i;
                if self.height[k].is_nan() || self.variance[k] > var {
                    self.height[k] = z as f32;
                    self.variance[k] = var;
                    self.touch(i, j);
                    self.revision += 1;
                }
                self.seen[k] = t as f32;
            }
        }
    }

    /// Fuses one measurement of height `z` with variance `var` into cell (i, j).
    fn fuse(&mut self, i: usize, j: usize, z: f64, var: f64, t: f64, stats: &mut FuseStats) {
        let k = j * self.nx + i;
        let p = self.params;
        let var = var.max(p.min_variance);
        let h = self.height[k] as f64;
        self.seen[k] = t as f32;
        if h.is_nan() {
            self.height[k] = z as f32;
            self.variance[k] = var as f32;
            stats.new_cells += 1;
        } else {
            let v = self.variance[k] as f64;
            let gate = p.outlier_sigma * (v + var).sqrt();
            if z > h + gate {
                // Higher wins: the top of a wall, not its average with the floor before.
                self.height[k] = z as f32;
                self.variance[k] = var as f32;
                stats.raised += 1;
            } else if z < h - gate {
                // Lower than the cell: the side of something whose top is known.
                return;
            } else {
                let fused = (v * z + var * h) / (v + var);
                self.height[k] = fused as f32;
                self.variance[k] = (v * var / (v + var)).max(p.min_variance) as f32;
                if (fused - h).abs() < 1e-4 {
                    return;
                }
            }
        }
        self.touch(i, j);
        self.revision += 1;
    }

    /// Fuses a batch of rays taken at time `t`. `carve_every`: every how many rays is also
    /// walked as an upper bound on the ground it passes over (1: all), to bound the cost of
    /// large images.
    pub fn integrate(&mut self, rays: &[Ray], t: f64, carve_every: usize) -> FuseStats {
        let mut stats = FuseStats::default();
        let carve_every = carve_every.max(1);
        for (n, r) in rays.iter().enumerate() {
            if !r.to.iter().chain(&r.from).all(|v| v.is_finite()) {
                continue;
            }
            // A miss says nothing for sure: nothing within range, or something too near
            // (or too dark) to measure.
            if r.hit && n % carve_every == 0 {
                self.carve(r, t, &mut stats);
            }
            if r.hit {
                if let Some((i, j)) = self.index(r.to[0], r.to[1]) {
                    let var = r.sigma_m * r.sigma_m + self.params.pose_variance;
                    self.fuse(i, j, r.to[2], var, t, &mut stats);
                    stats.hits += 1;
                }
            }
        }
        stats
    }

    /// Walks a ray from its start to short of its end: the ground under it is lower.
    fn carve(&mut self, r: &Ray, t: f64, stats: &mut FuseStats) {
        let d = [
            r.to[0] - r.from[0],
            r.to[1] - r.from[1],
            r.to[2] - r.from[2],
        ];
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let margin = self.params.carve_margin_m + 3.0 * r.sigma_m;
        let reach = len - margin;
        let flat = d[0].hypot(d[1]);
        if reach <= 0.0 || flat < 1e-9 {
            return;
        }
        // One sample a cell in the plane.
        let step = self.res / (flat / len);
        let steps = (reach / step).floor() as usize;
        let mut last = None;
        // The lowest observed ground the ray has passed over so far.
        let mut ground = f64::INFINITY;
        for s in 1..=steps {
            let f = s as f64 * step / len;
            let (x, y, z) = (
                r.from[0] + f * d[0],
                r.from[1] + f * d[1],
                r.from[2] + f * d[2],
            );
            let Some((i, j)) = self.index(x, y) else {
                continue;
            };
            if last == Some((i, j)) {
                continue;
            }
            last = Some((i, j));
            let k = j * self.nx + i;
            let zf = z as f32;
            if zf < self.below[k] {
                if self.height[k].is_nan() && self.below[k].is_infinite() {
                    self.touch(i, j);
                    self.revision += 1;
                }
                self.below[k] = zf;
            }
            let h = self.height[k];
            if h.is_nan()
                && ground.is_finite()
                && z < ground - self.params.drop_min_m
                && zf < self.drop[k]
            {
                if self.drop[k].is_infinite() {
                    self.touch(i, j);
                    self.revision += 1;
                }
                self.drop[k] = zf;
            }
            if !h.is_nan() {
                ground = ground.min(h as f64);
                let v = self.variance[k] as f64 + r.sigma_m * r.sigma_m;
                if (h as f64) > z + self.params.outlier_sigma * v.sqrt() + self.res {
                    // The ray passes where the cell says there is ground: it moved.
                    self.height[k] = zf;
                    self.variance[k] = (4.0 * v) as f32;
                    self.seen[k] = t as f32;
                    stats.cleared += 1;
                    self.touch(i, j);
                    self.revision += 1;
                }
            }
        }
    }

    /// Writes a robot's own elevation map over ours where it has cells (its heights with a
    /// variance of (2 cm)^2): for robots that map themselves. Returns the cells written.
    pub fn overwrite(&mut self, g: &scan::GridPatch, t: f64) -> usize {
        let mut n = 0;
        if !(g.resolution.is_finite() && g.resolution > 0.0) || g.heights.len() != g.nx * g.ny {
            return 0;
        }
        // Each of our cells takes the nearest of the patch's.
        let [x0, y0] = g.origin;
        let (x1, y1) = (
            x0 + (g.nx.max(1) - 1) as f64 * g.resolution,
            y0 + (g.ny.max(1) - 1) as f64 * g.resolution,
        );
        let (Some((i0, j0)), Some((i1, j1))) = (
            self.index(x0.max(self.origin[0]), y0.max(self.origin[1])),
            self.index(
                x1.min(self.origin[0] + (self.nx - 1) as f64 * self.res),
                y1.min(self.origin[1] + (self.ny - 1) as f64 * self.res),
            ),
        ) else {
            return 0;
        };
        for j in j0..=j1 {
            for i in i0..=i1 {
                let [x, y] = self.center(i, j);
                let gi = ((x - x0) / g.resolution).round();
                let gj = ((y - y0) / g.resolution).round();
                if gi < 0.0 || gj < 0.0 || gi >= g.nx as f64 || gj >= g.ny as f64 {
                    continue;
                }
                let h = g.heights[gj as usize * g.nx + gi as usize];
                if !h.is_finite() {
                    continue;
                }
                let k = j * self.nx + i;
                if self.height[k] != h {
                    self.height[k] = h;
                    self.touch(i, j);
                    self.revision += 1;
                }
                self.variance[k] = 0.0004;
                self.seen[k] = t as f32;
                n += 1;
            }
        }
        n
    }

    /// Keeps `center` (the robot) well inside a map that follows it: once it comes within a
    /// quarter of the side of an edge, the map moves by whole tiles to put it back in the
    /// middle, keeping the height of every cell the old and the new extent share and
    /// forgetting the rest (memory stays that of the map's size, however far the robot
    /// goes). Returns whether it moved; every tile with data is then changed (a client
    /// redraws them from the new origin).
    pub fn recentre(&mut self, center: [f64; 2]) -> bool {
        if !(center[0].is_finite() && center[1].is_finite()) {
            return false;
        }
        let res = self.res;
        let step = |c: f64, o: f64, n: usize| -> i64 {
            let side = n as f64 * res;
            let off = c - o;
            if off >= side / 4.0 && off <= side * 3.0 / 4.0 {
                return 0;
            }
            // Whole tiles, so the tiles a client holds stay tiles.
            let cells = (off - side / 2.0) / res;
            (cells / TILE as f64).round() as i64 * TILE as i64
        };
        let (di, dj) = (
            step(center[0], self.origin[0], self.nx),
            step(center[1], self.origin[1], self.ny),
        );
        if di == 0 && dj == 0 {
            return false;
        }
        let (nx, ny) = (self.nx, self.ny);
        let moved = |v: &[f32], fill: f32| -> Vec<f32> {
            let mut out = vec![fill; nx * ny];
            for j in 0..ny {
                let oj = j as i64 + dj;
                if oj < 0 || oj >= ny as i64 {
                    continue;
                }
                for i in 0..nx {
                    let oi = i as i64 + di;
                    if oi >= 0 && oi < nx as i64 {
                        out[j * nx + i] = v[oj as usize * nx + oi as usize];
                    }
                }
            }
            out
        };
        self.height = moved(&self.height, f32::NAN);
        self.variance = moved(&self.variance, f32::INFINITY);
        self.below = moved(&self.below, f32::INFINITY);
        self.drop = moved(&self.drop, f32::INFINITY);
        self.seen = moved(&self.seen, f32::NAN);
        self.origin = [
            self.origin[0] + di as f64 * res,
            self.origin[1] + dj as f64 * res,
        ];
        let [tx, ty] = self.tiles();
        for tj in 0..ty {
            for ti in 0..tx {
                self.dirty[tj * tx + ti] = self.tile_has_data(ti, tj);
            }
        }
        self.moves += 1;
        self.revision += 1;
        true
    }

    /// `[min_x, min_y, max_x, max_y]` of tile (ti, tj) (cell centres).
    pub fn tile_bounds(&self, ti: usize, tj: usize) -> [f64; 4] {
        let [x0, y0] = self.center(ti * TILE, tj * TILE);
        let span = (TILE - 1) as f64 * self.res;
        [x0, y0, x0 + span, y0 + span]
    }

    /// The tiles changed since the last call, as `(ti, tj)`, and forgets them.
    pub fn take_changed(&mut self) -> Vec<(usize, usize)> {
        let tx = self.nx.div_ceil(TILE);
        let out = self
            .dirty
            .iter()
            .enumerate()
            .filter(|(_, &d)| d)
            .map(|(t, _)| (t % tx, t / tx))
            .collect();
        self.dirty.iter_mut().for_each(|d| *d = false);
        out
    }

    /// Whether anything in tile (ti, tj) was observed or passed over.
    pub fn tile_has_data(&self, ti: usize, tj: usize) -> bool {
        let (i0, j0) = (ti * TILE, tj * TILE);
        (j0..(j0 + TILE).min(self.ny)).any(|j| {
            (i0..(i0 + TILE).min(self.nx)).any(|i| {
                let k = j * self.nx + i;
                !self.height[k].is_nan() || self.below[k].is_finite()
            })
        })
    }

    /// Tile (ti, tj) as heights in millimetres, row-major from its first cell; unknown
    /// cells are [`TILE_UNKNOWN`], cells known only to lie below a ray [`TILE_BELOW`], drops
    /// [`TILE_DROP`].
    /// Returns the tile's first cell and its size too.
    pub fn tile_mm(&self, ti: usize, tj: usize) -> ([usize; 2], [usize; 2], Vec<i16>) {
        let (i0, j0) = (ti * TILE, tj * TILE);
        let (w, h) = (
            TILE.min(self.nx.saturating_sub(i0)),
            TILE.min(self.ny.saturating_sub(j0)),
        );
        let mut out = Vec::with_capacity(w * h);
        for j in j0..j0 + h {
            for i in i0..i0 + w {
                let k = j * self.nx + i;
                let v = self.height[k];
                out.push(if v.is_nan() {
                    if self.drop[k].is_finite() {
                        TILE_DROP
                    } else if self.below[k].is_finite() {
                        TILE_BELOW
                    } else {
                        TILE_UNKNOWN
                    }
                } else {
                    (v as f64 * 1000.0).round().clamp(-32_000.0, 32_000.0) as i16
                });
            }
        }
        ([i0, j0], [w, h], out)
    }
}

/// A tile cell never observed.
pub const TILE_UNKNOWN: i16 = i16::MIN;
/// A tile cell not observed but known to lie below a ray that passed over it.
pub const TILE_BELOW: i16 = i16::MIN + 1;
/// A tile cell not observed where the ground falls away (a drop).
pub const TILE_DROP: i16 = i16::MIN + 2;

#[cfg(test)]
mod tests;

/// Which ground the predictor, assist and the planner work on (`serve --map`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MapMode {
    /// The terrain file, as it is.
    #[default]
    Prior,
    /// Start blind; only what the robot's depth camera saw (and the ground under it).
    Live,
    /// The terrain file as a prior that observations overwrite.
    PriorLive,
}

impl MapMode {
    /// Whether the live map is kept.
    pub fn is_live(self) -> bool {
        self != MapMode::Prior
    }

    pub fn as_str(self) -> &'static str {
        match self {
            MapMode::Prior => "prior",
            MapMode::Live => "live",
            MapMode::PriorLive => "prior+live",
        }
    }
}

impl std::str::FromStr for MapMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "prior" => Ok(MapMode::Prior),
            "live" => Ok(MapMode::Live),
            "prior+live" | "prior-live" => Ok(MapMode::PriorLive),
            _ => Err(format!("{s:?}: expected prior, live or prior+live")),
        }
    }
}
