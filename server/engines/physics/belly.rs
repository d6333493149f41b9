//! The hull against the ground, found on the terrain's height grid instead of by rapier's
//! cuboid-triangle contacts: whether the belly touches the ground (high centering) is all a
//! prediction needs, since it ends there, and rapier's contact manifolds for the hull box
//! against the tens of triangles under it were a quarter of a prediction's time.
//!
//! Exact for the collision mesh: the gap between the ground (piecewise linear, the same
//! triangles as [`super::ground`]) and the belly's plane is linear on each triangle, so its
//! largest value over the belly's footprint is at a grid vertex inside the footprint, a
//! corner of the footprint, or where its edges cross a triangle's edge; all of them are
//! checked.

use crate::terrain::Terrain;
use nalgebra::{UnitQuaternion, Vector3};

/// Height of the collision mesh at (x, y): each cell split along its (i, j)-(i+1, j+1)
/// diagonal as the mesh is. `None` off the grid.
pub fn mesh_height(t: &Terrain, x: f64, y: f64) -> Option<f64> {
    if t.nx < 2 || t.ny < 2 {
        return None;
    }
    let u = (x - t.origin[0]) / t.resolution;
    let v = (y - t.origin[1]) / t.resolution;
    if !(u >= 0.0 && v >= 0.0 && u <= (t.nx - 1) as f64 && v <= (t.ny - 1) as f64) {
        return None;
    }
    let i = (u.floor() as usize).min(t.nx - 2);
    let j = (v.floor() as usize).min(t.ny - 2);
    let (fu, fv) = (u - i as f64, v - j as f64);
    let h00 = t.sample(i, j);
    let h11 = t.sample(i + 1, j + 1);
    Some(if fu >= fv {
        let h10 = t.sample(i + 1, j);
        h00 + fu * (h10 - h00) + fv * (h11 - h10)
    } else {
        let h01 = t.sample(i, j + 1);
        h00 + fv * (h01 - h00) + fu * (h11 - h01)
    })
}

/// The belly: the hull box's bottom face, `half` its half length and width, `height` above
/// the body origin (the ground clearance).
#[derive(Debug, Clone, Copy)]
pub struct Belly {
    pub half: [f64; 2],
    pub height: f64,
}

/// The highest vertex of the height grid in each block of `cells` x `cells` cells: a quick
/// bound that clears a belly high above all the ground under it.
#[derive(Debug, Clone)]
pub struct HeightBlocks {
    origin: [f64; 2],
    /// Side of a block (m).
    side: f64,
    nbx: usize,
    nby: usize,
    max: Vec<f64>,
}

impl HeightBlocks {
    /// Cells per block side: 0.8 m on a 10 cm grid, about twice a STORM's footprint.
    pub const CELLS: usize = 8;

    pub fn of(t: &Terrain) -> Self {
        let c = Self::CELLS;
        let (nbx, nby) = (t.nx.max(2).div_ceil(c), t.ny.max(2).div_ceil(c));
        let mut max = vec![f64::NEG_INFINITY; nbx * nby];
        for j in 0..t.ny {
            for i in 0..t.nx {
                // A vertex on a block's edge belongs to the blocks on both sides.
                let h = t.sample(i, j);
                let (bi0, bi1) = ((i.saturating_sub(1)) / c, (i / c).min(nbx - 1));
                let (bj0, bj1) = ((j.saturating_sub(1)) / c, (j / c).min(nby - 1));
                for bj in bj0..=bj1 {
                    for bi in bi0..=bi1 {
                        let m = &mut max[bj * nbx + bi];
                        *m = m.max(h);
                    }
                }
            }
        }
        Self {
            origin: t.origin,
            side: c as f64 * t.resolution,
            nbx,
            nby,
            max,
        }
    }

    /// The highest ground in the blocks under the box (x0, y0)-(x1, y1); `None` when the box
    /// leaves the grid.
    fn max_under(&self, x0: f64, y0: f64, x1: f64, y1: f64) -> Option<f64> {
        let b = |v: f64, o: f64| ((v - o) / self.side).floor();
        let (i0, i1) = (b(x0, self.origin[0]), b(x1, self.origin[0]));
        let (j0, j1) = (b(y0, self.origin[1]), b(y1, self.origin[1]));
        if !(i0 >= 0.0 && j0 >= 0.0 && i1 < self.nbx as f64 && j1 < self.nby as f64) {
            return None;
        }
        let mut top = f64::NEG_INFINITY;
        for j in j0 as usize..=j1 as usize {
            for i in i0 as usize..=i1 as usize {
                top = top.max(self.max[j * self.nbx + i]);
            }
        }
        Some(top)
    }
}

/// The belly's normal, unless the body is on its side or worse (a tip-over, judged as one:
/// the belly touches nothing).
fn upright(rot: &UnitQuaternion<f64>) -> Option<Vector3<f64>> {
    Some(rot * Vector3::z()).filter(|n| n.z >= 0.2)
}

impl Belly {
    /// Whether the belly is certainly clear of the ground by more than `touch` (m): all the
    /// ground in the blocks under its footprint is lower than its lowest corner. A quick
    /// test before [`touches`](Self::touches); `false` says nothing.
    pub fn clear_of(
        &self,
        blocks: &HeightBlocks,
        rot: &UnitQuaternion<f64>,
        pos: &Vector3<f64>,
        touch: f64,
    ) -> bool {
        let Some(n) = upright(rot) else {
            return false;
        };
        let corners = self.corners(rot, pos);
        let fold = |f: fn(f64, f64) -> f64, init: f64, k: fn(&Vector3<f64>) -> f64| {
            corners.iter().map(k).fold(init, f)
        };
        let (x0, x1) = (
            fold(f64::min, f64::INFINITY, |c| c.x),
            fold(f64::max, f64::NEG_INFINITY, |c| c.x),
        );
        let (y0, y1) = (
            fold(f64::min, f64::INFINITY, |c| c.y),
            fold(f64::max, f64::NEG_INFINITY, |c| c.y),
        );
        let lowest = fold(f64::min, f64::INFINITY, |c| c.z);
        // Over the footprint the belly's plane is nowhere lower than its lowest corner, and
        // the ground touches where it is within `touch / n.z` of the plane, vertically.
        blocks
            .max_under(x0, y0, x1, y1)
            .is_some_and(|top| top < lowest - touch / n.z)
    }

    /// The belly's corners (world): front-left, front-right, rear-right, rear-left.
    fn corners(&self, rot: &UnitQuaternion<f64>, pos: &Vector3<f64>) -> [Vector3<f64>; 4] {
        let p0 = pos + rot * Vector3::new(0.0, 0.0, self.height);
        let [l, w] = self.half;
        [(l, w), (l, -w), (-l, -w), (-l, w)].map(|(a, b)| p0 + rot * Vector3::new(a, b, 0.0))
    }

    /// Whether the ground comes within `touch` (m) of the belly, or through it, for the body
    /// at `pos` turned by `rot`.
    pub fn touches(
        &self,
        t: &Terrain,
        rot: &UnitQuaternion<f64>,
        pos: &Vector3<f64>,
        touch: f64,
    ) -> bool {
        let Some(n) = upright(rot) else {
            return false;
        };
        let p0 = pos + rot * Vector3::new(0.0, 0.0, self.height);
        // The gap (m, along the belly's normal; > 0: the ground is above the belly) at a
        // point of the footprint.
        let gap = |x: f64, y: f64| -> Option<f64> {
            let plane = p0.z - (n.x * (x - p0.x) + n.y * (y - p0.y)) / n.z;
            mesh_height(t, x, y).map(|h| (h - plane) * n.z)
        };
        let hit = |x: f64, y: f64| gap(x, y).is_some_and(|g| g >= -touch);
        let corners = self.corners(rot, pos).map(|c| (c.x, c.y));
        // Corners and where the edges cross the mesh's grid lines and diagonals.
        let res = t.resolution;
        let to_grid = |x: f64, y: f64| ((x - t.origin[0]) / res, (y - t.origin[1]) / res);
        for k in 0..4 {
            let (ax, ay) = corners[k];
            let (bx, by) = corners[(k + 1) % 4];
            if hit(ax, ay) {
                return true;
            }
            let (ua, va) = to_grid(ax, ay);
            let (ub, vb) = to_grid(bx, by);
            let crossings = |a: f64, b: f64| {
                let (lo, hi) = (a.min(b), a.max(b));
                let d = b - a;
                (lo.ceil() as i64..=hi.floor() as i64)
                    .filter(move |_| d.abs() > 1e-12)
                    .map(move |m| (m as f64 - a) / d)
            };
            let hit_at =
                |s: f64| (0.0..=1.0).contains(&s) && hit(ax + s * (bx - ax), ay + s * (by - ay));
            if crossings(ua, ub).any(hit_at)
                || crossings(va, vb).any(hit_at)
                || crossings(ua - va, ub - vb).any(hit_at)
            {
                return true;
            }
        }
        // Grid vertices inside the footprint.
        let (xs, ys) = (corners.map(|c| c.0), corners.map(|c| c.1));
        let min = |a: [f64; 4]| a.iter().copied().fold(f64::INFINITY, f64::min);
        let max = |a: [f64; 4]| a.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (u0, v0) = to_grid(min(xs), min(ys));
        let (u1, v1) = to_grid(max(xs), max(ys));
        let inside = |x: f64, y: f64| {
            (0..4).all(|k| {
                let (ax, ay) = corners[k];
                let (bx, by) = corners[(k + 1) % 4];
                // The corners run clockwise seen from above (front-left, front-right, ...).
                (bx - ax) * (y - ay) - (by - ay) * (x - ax) <= 1e-12
            })
        };
        let (i0, j0) = (u0.ceil().max(0.0) as usize, v0.ceil().max(0.0) as usize);
        let (i1, j1) = (u1.floor(), v1.floor());
        if i1 < 0.0 || j1 < 0.0 {
            return false;
        }
        let (i1, j1) = ((i1 as usize).min(t.nx - 1), (j1 as usize).min(t.ny - 1));
        for j in j0..=j1 {
            for i in i0..=i1 {
                let x = t.origin[0] + i as f64 * res;
                let y = t.origin[1] + j as f64 * res;
                if inside(x, y) && hit(x, y) {
                    return true;
                }
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mesh_height_is_the_colliders_triangles() {
        let mut t = Terrain::flat("cell", 1.0, 0.5, 0.8);
        // One raised vertex at (0.5, 0.5): the cell (0, 0)'s diagonal runs to it.
        let k = t.nx + 1;
        t.heights[k] = 0.4;
        assert!((mesh_height(&t, 0.25, 0.25).unwrap() - 0.2).abs() < 1e-12);
        // Off the diagonal, below it (fu > fv) and above it, both planes through it.
        assert!((mesh_height(&t, 0.4, 0.1).unwrap() - 0.08).abs() < 1e-12);
        assert!((mesh_height(&t, 0.1, 0.4).unwrap() - 0.08).abs() < 1e-12);
        assert_eq!(mesh_height(&t, -0.1, 0.2), None);
    }

    #[test]
    fn a_ridge_under_the_belly_touches_and_level_ground_does_not() {
        let mut t = Terrain::flat("ridge", 2.0, 0.1, 0.8);
        let belly = Belly {
            half: [0.2, 0.15],
            height: 0.035,
        };
        let at = Vector3::new(1.0, 1.0, 0.0);
        let level = UnitQuaternion::identity();
        assert!(!belly.touches(&t, &level, &at, 0.005));
        // A ridge of one grid line across the footprint, 4 cm high: through the belly.
        let i = 10;
        for j in 0..t.ny {
            t.heights[j * t.nx + i] = 0.04;
        }
        assert!(belly.touches(&t, &level, &at, 0.005));
        // 3.1 cm: within 5 mm of the belly at 3.5 cm, a touch; 2.5 cm is clear of it.
        for (h, touching) in [(0.031, true), (0.025, false)] {
            for j in 0..t.ny {
                t.heights[j * t.nx + i] = h;
            }
            assert_eq!(belly.touches(&t, &level, &at, 0.005), touching, "{h}");
        }
        // A ridge just beside the footprint, turned 90 degrees so that it lies along it.
        let turned = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let beside = Vector3::new(1.0 + 0.2, 1.0, 0.0);
        for j in 0..t.ny {
            t.heights[j * t.nx + i] = 0.04;
        }
        assert!(!belly.touches(&t, &turned, &beside, 0.005));
        assert!(belly.touches(&t, &turned, &Vector3::new(1.0 + 0.14, 1.0, 0.0), 0.005));
    }

    #[test]
    fn a_belly_the_blocks_clear_never_touches() {
        use rand::{Rng, SeedableRng};
        // Rough ground: bumps of a few centimetres, a step, a ridge.
        let mut t = Terrain::flat("rough", 6.0, 0.1, 0.8);
        for j in 0..t.ny {
            for i in 0..t.nx {
                let (x, y) = (i as f64 * 0.1, j as f64 * 0.1);
                let step = if x > 3.0 { 0.06 } else { 0.0 };
                let ridge = if (i as i64 - 45).abs() <= 1 {
                    0.05
                } else {
                    0.0
                };
                t.heights[j * t.nx + i] = 0.02 * (3.1 * x).sin() * (2.3 * y).cos() + step + ridge;
            }
        }
        let blocks = HeightBlocks::of(&t);
        let belly = Belly {
            half: [0.205, 0.15],
            height: 0.035,
        };
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let (mut cleared, mut touching) = (0, 0);
        for _ in 0..5_000 {
            let rot = UnitQuaternion::from_euler_angles(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(-3.2..3.2),
            );
            let pos = Vector3::new(
                rng.random_range(0.5..5.5),
                rng.random_range(0.5..5.5),
                rng.random_range(-0.02..0.12),
            );
            let touches = belly.touches(&t, &rot, &pos, 0.005);
            let clear = belly.clear_of(&blocks, &rot, &pos, 0.005);
            assert!(!(clear && touches), "cleared a touching belly at {pos:?}");
            cleared += usize::from(clear);
            touching += usize::from(touches);
        }
        // Both happen: the quick test clears some, and some touch.
        assert!(
            cleared > 500 && touching > 500,
            "{cleared} cleared, {touching} touching"
        );
    }
}
