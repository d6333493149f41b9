//! The predictor's world from the live map: a local crop around the robot as a terrain
//! (so the cost does not grow with the site) and the mask of what in it was observed.
//!
//! - Observed cells keep their fused height. A cell standing more than a step above its
//!   lowest observed neighbour is the face of something the tracks cannot climb: it becomes
//!   a box obstacle (so the predictor calls hitting it a collision with an obstacle and
//!   keeps its clearance), and the ground under it its neighbour's height.
//! - A cell never observed but passed over by a ray well below the ground it passed over
//!   before is a drop (the floor of a ditch the camera cannot see): it is made a deep hole and counts
//!   as known, for the ground is known to fall away there.
//! - Every other unobserved cell takes the height of the nearest observed one (so that the
//!   physics beyond the known ground invents no steps) and is unknown in the mask: a
//!   prediction that enters it says `unknown`, reason `unmapped`.

use super::{Cell, ElevationMap};
use crate::terrain::{BoxObstacle, Terrain};
use std::collections::VecDeque;

/// How the local world is made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalParams {
    /// Half the side of the square crop (m). Default 4: a 3 s prediction at 1 m/s and room.
    pub half_size_m: f64,
    /// A cell this much above its lowest observed neighbour is an obstacle's face (m).
    /// Default 0.12.
    pub obstacle_step_m: f64,
    /// How deep a drop is made (m). Default 0.6: deeper than the robot can leave.
    pub drop_depth_m: f64,
    /// The simulated ground's grid (m), at least the map's: every k-th cell of the map's
    /// (faces stay boxes at the map's resolution, the known mask keeps it). Default 0.1: a
    /// 3 s prediction costs on a 5 cm grid 2.5 times what it costs on a 10 cm one, and
    /// building the world 7 times.
    pub world_resolution_m: f64,
}

impl Default for LocalParams {
    fn default() -> Self {
        Self {
            half_size_m: 4.0,
            obstacle_step_m: 0.12,
            drop_depth_m: 0.6,
            world_resolution_m: 0.1,
        }
    }
}

/// Which cells of a local world were observed.
#[derive(Debug, Clone, PartialEq)]
pub struct KnownMask {
    pub origin: [f64; 2],
    pub res: f64,
    pub nx: usize,
    pub ny: usize,
    pub known: Vec<bool>,
}

impl KnownMask {
    /// Whether the ground at (x, y) was observed (false outside the mask).
    pub fn known_at(&self, x: f64, y: f64) -> bool {
        let fi = ((x - self.origin[0]) / self.res).round();
        let fj = ((y - self.origin[1]) / self.res).round();
        if !(fi >= 0.0 && fj >= 0.0 && fi < self.nx as f64 && fj < self.ny as f64) {
            return false;
        }
        self.known[fj as usize * self.nx + fi as usize]
    }

    /// Share of the cells known.
    pub fn known_share(&self) -> f64 {
        self.known.iter().filter(|&&k| k).count() as f64 / self.known.len().max(1) as f64
    }
}

/// A local world: the terrain the predictor simulates on and what of it is known.
#[derive(Debug, Clone)]
pub struct LocalMap {
    pub terrain: Terrain,
    pub known: KnownMask,
    /// The map's revision it was made from.
    pub revision: u64,
    pub center: [f64; 2],
}

/// The local world of `map` around `center`. `base` gives the materials, default friction
/// and (with `keep_base`) the regions and box obstacles of a prior terrain file; `ground_z`
/// is the height of unobserved ground where nothing near was observed. `None` when the
/// crop misses the map.
pub fn local(
    map: &ElevationMap,
    center: [f64; 2],
    base: &Terrain,
    keep_base: bool,
    ground_z: f64,
    p: &LocalParams,
) -> Option<LocalMap> {
    let res = map.resolution();
    let h = p.half_size_m.max(2.0 * res);
    let bounds = [center[0] - h, center[1] - h, center[0] + h, center[1] + h];
    let Crop {
        i0,
        j0,
        nx,
        ny,
        measured,
        drop,
    } = crop(map, bounds, 2)?;
    let o = map.origin();
    let n = nx * ny;
    let fill = nearest_fill(&measured, nx, ny, ground_z);
    let mut heights = vec![0.0; n];
    let mut known = vec![false; n];
    for k in 0..n {
        if !measured[k].is_nan() {
            heights[k] = measured[k];
            known[k] = true;
        } else if drop[k].is_finite() {
            heights[k] = drop[k].min(fill[k]) - p.drop_depth_m;
            known[k] = true;
        } else {
            heights[k] = fill[k];
        }
    }
    let origin = [o[0] + i0 as f64 * res, o[1] + j0 as f64 * res];
    let cells = Cells {
        nx,
        ny,
        origin,
        res,
    };
    let mut obstacles = faces(&measured, &mut heights, &cells, p.obstacle_step_m);
    let b = [
        origin[0],
        origin[1],
        origin[0] + (nx - 1) as f64 * res,
        origin[1] + (ny - 1) as f64 * res,
    ];
    let rect = [(b[2], b[3]), (b[0], b[3]), (b[0], b[1]), (b[2], b[1])];
    if keep_base {
        obstacles.extend(base.obstacles.iter().filter(|o| o.overlaps(&rect)).copied());
    }
    // The simulated ground on a coarser grid: every k-th sample.
    let k = ((p.world_resolution_m / res).round() as usize).clamp(1, (nx.min(ny) - 1) / 2);
    let (wx, wy) = ((nx - 1) / k + 1, (ny - 1) / k + 1);
    let coarse: Vec<f64> = (0..wy)
        .flat_map(|j| (0..wx).map(move |i| (i, j)))
        .map(|(i, j)| heights[j * k * nx + i * k])
        .collect();
    Some(LocalMap {
        terrain: Terrain {
            name: format!("{} (live map)", base.name),
            resolution: res * k as f64,
            origin,
            nx: wx,
            ny: wy,
            heights: coarse,
            default_friction: base.default_friction,
            regions: if keep_base {
                base.regions.clone()
            } else {
                Vec::new()
            },
            obstacles,
            materials: base.materials.clone(),
            start: Some([center[0], center[1], 0.0]),
        },
        known: KnownMask {
            origin,
            res,
            nx,
            ny,
            known,
        },
        revision: map.revision,
        center,
    })
}

/// The map over `[min_x, min_y, max_x, max_y]` as a terrain patch for the planner: observed
/// heights, the rest the nearest observed height (the planner takes unobserved ground as
/// passable, as the seed's D* Lite does); `None` if nothing in it was observed.
pub fn patch(map: &ElevationMap, b: [f64; 4]) -> Option<crate::terrain::HeightPatch> {
    let res = map.resolution();
    let o = map.origin();
    let Crop {
        i0,
        j0,
        nx,
        ny,
        measured,
        ..
    } = crop(map, b, 1)?;
    if measured.iter().all(|h| h.is_nan()) {
        return None;
    }
    Some(crate::terrain::HeightPatch {
        origin: [o[0] + i0 as f64 * res, o[1] + j0 as f64 * res],
        resolution: res,
        nx,
        ny,
        heights: nearest_fill(&measured, nx, ny, 0.0),
    })
}

/// The cells of `map` over `[min_x, min_y, max_x, max_y]` (clipped to the map, at least
/// `min_span` + 1 cells a side): observed heights (NaN elsewhere) and drops' bounds (+inf
/// elsewhere).
struct Crop {
    i0: usize,
    j0: usize,
    nx: usize,
    ny: usize,
    measured: Vec<f64>,
    drop: Vec<f64>,
}

fn crop(map: &ElevationMap, b: [f64; 4], min_span: usize) -> Option<Crop> {
    let [mx, my] = map.size();
    let res = map.resolution();
    let o = map.origin();
    let idx =
        |v: f64, o: f64, n: usize| ((v - o) / res).round().clamp(0.0, (n - 1) as f64) as usize;
    let (i0, i1) = (idx(b[0], o[0], mx), idx(b[2], o[0], mx));
    let (j0, j1) = (idx(b[1], o[1], my), idx(b[3], o[1], my));
    if i1 < i0 + min_span || j1 < j0 + min_span {
        return None;
    }
    let (nx, ny) = (i1 - i0 + 1, j1 - j0 + 1);
    let mut measured = vec![f64::NAN; nx * ny];
    let mut drop = vec![f64::INFINITY; nx * ny];
    for j in 0..ny {
        for i in 0..nx {
            match map.cell(i0 + i, j0 + j) {
                Cell::Known { height, .. } => measured[j * nx + i] = height,
                Cell::Drop(b) => drop[j * nx + i] = b,
                Cell::Below(_) | Cell::Unknown => {}
            }
        }
    }
    Some(Crop {
        i0,
        j0,
        nx,
        ny,
        measured,
        drop,
    })
}

/// Per cell, the observed height, else that of the nearest observed cell (`none`
/// everywhere when nothing was observed; NaN marks the unobserved).
pub fn fill_unobserved(measured: &[f64], nx: usize, ny: usize, none: f64) -> Vec<f64> {
    nearest_fill(measured, nx, ny, none)
}

/// Per cell, the height of the nearest observed cell (breadth first over the grid); `none`
/// everywhere when nothing was observed.
fn nearest_fill(measured: &[f64], nx: usize, ny: usize, none: f64) -> Vec<f64> {
    let mut fill: Vec<f64> = measured.to_vec();
    let mut queue: VecDeque<usize> = (0..measured.len())
        .filter(|&k| !measured[k].is_nan())
        .collect();
    if queue.is_empty() {
        return vec![none; measured.len()];
    }
    while let Some(k) = queue.pop_front() {
        let (i, j) = (k % nx, k / nx);
        let v = fill[k];
        let mut visit = |ii: usize, jj: usize| {
            let q = jj * nx + ii;
            if fill[q].is_nan() {
                fill[q] = v;
                queue.push_back(q);
            }
        };
        if i > 0 {
            visit(i - 1, j);
        }
        if i + 1 < nx {
            visit(i + 1, j);
        }
        if j > 0 {
            visit(i, j - 1);
        }
        if j + 1 < ny {
            visit(i, j + 1);
        }
    }
    fill
}

/// Where a crop's cells lie: `nx` by `ny` of them, row-major, `res` apart from `origin`.
#[derive(Debug, Clone, Copy)]
struct Cells {
    /// Cells along x.
    nx: usize,
    /// Cells along y.
    ny: usize,
    /// World position of cell (0, 0) (m).
    origin: [f64; 2],
    /// Cell size (m).
    res: f64,
}

/// Cells of `measured` (laid out as `cells` says) standing more than `step` above their
/// lowest observed neighbour, as boxes from that neighbour's height to theirs (runs along x
/// merged, then equal runs along y); their ground in `heights` is lowered to the
/// neighbour's height.
fn faces(measured: &[f64], heights: &mut [f64], cells: &Cells, step: f64) -> Vec<BoxObstacle> {
    let Cells {
        nx,
        ny,
        origin,
        res,
    } = *cells;
    let mut face = vec![None::<(f64, f64)>; nx * ny];
    for j in 0..ny {
        for i in 0..nx {
            let k = j * nx + i;
            let h = measured[k];
            if h.is_nan() {
                continue;
            }
            let mut low = f64::INFINITY;
            for (di, dj) in crate::geom::NEIGHBOURS_8 {
                let (ii, jj) = (i as i64 + di, j as i64 + dj);
                if ii < 0 || jj < 0 || ii >= nx as i64 || jj >= ny as i64 {
                    continue;
                }
                let m = measured[jj as usize * nx + ii as usize];
                if !m.is_nan() {
                    low = low.min(m);
                }
            }
            if low.is_finite() && h - low > step {
                face[k] = Some((low, h));
            }
        }
    }
    // Runs along x of face cells with tops within 3 cm: (j, i0, i1, base, top).
    let mut runs: Vec<(usize, usize, usize, f64, f64)> = Vec::new();
    for j in 0..ny {
        let mut i = 0;
        while i < nx {
            let Some((mut base, mut top)) = face[j * nx + i] else {
                i += 1;
                continue;
            };
            let start = i;
            i += 1;
            while i < nx {
                match face[j * nx + i] {
                    Some((b, t)) if (t - top).abs() < 0.03 => {
                        base = base.min(b);
                        top = top.max(t);
                        i += 1;
                    }
                    _ => break,
                }
            }
            runs.push((j, start, i - 1, base, top));
        }
    }
    for k in 0..nx * ny {
        if let Some((base, _)) = face[k] {
            heights[k] = base;
        }
    }
    // Equal runs on consecutive rows become one box.
    runs.sort_by_key(|r| (r.1, r.2, r.0));
    let mut boxes = Vec::new();
    let mut k = 0;
    while k < runs.len() {
        let (j, a, b, mut base, mut top) = runs[k];
        let mut last = j;
        let mut m = k + 1;
        while m < runs.len()
            && runs[m].1 == a
            && runs[m].2 == b
            && runs[m].0 == last + 1
            && (runs[m].4 - top).abs() < 0.03
        {
            base = base.min(runs[m].3);
            top = top.max(runs[m].4);
            last = runs[m].0;
            m += 1;
        }
        let x0 = origin[0] + (a as f64 - 0.5) * res;
        let x1 = origin[0] + (b as f64 + 0.5) * res;
        let y0 = origin[1] + (j as f64 - 0.5) * res;
        let y1 = origin[1] + (last as f64 + 0.5) * res;
        boxes.push(BoxObstacle {
            center: [(x0 + x1) / 2.0, (y0 + y1) / 2.0, (base + top) / 2.0],
            size: [x1 - x0, y1 - y0, top - base],
            yaw: 0.0,
        });
        k = m;
    }
    boxes
}
