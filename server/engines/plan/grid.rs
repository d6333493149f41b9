//! The grid the planner searches and its graph: cells, their eight neighbours, and edge
//! costs as D* Lite reads them.

use super::dstar::Graph;

/// The grid the planner searches: cell (i, j) is the square of side `res` whose lower-left
/// corner is `origin + (i, j)·res`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    pub nx: usize,
    pub ny: usize,
    pub res: f64,
    pub origin: [f64; 2],
}

/// Neighbour offsets, counter-clockwise from +x; direction `d` and `(d + 4) % 8` are opposite.
const DIRS: [(i64, i64); 8] = [
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
];

impl Grid {
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn center(&self, c: usize) -> [f64; 2] {
        let (i, j) = (c % self.nx, c / self.nx);
        [
            self.origin[0] + (i as f64 + 0.5) * self.res,
            self.origin[1] + (j as f64 + 0.5) * self.res,
        ]
    }

    /// The cell holding (x, y).
    pub fn cell_at(&self, x: f64, y: f64) -> Option<usize> {
        let fi = ((x - self.origin[0]) / self.res).floor();
        let fj = ((y - self.origin[1]) / self.res).floor();
        if fi < 0.0 || fj < 0.0 || fi >= self.nx as f64 || fj >= self.ny as f64 {
            return None;
        }
        Some(fj as usize * self.nx + fi as usize)
    }

    pub fn neighbour(&self, c: usize, d: usize) -> Option<usize> {
        let (i, j) = ((c % self.nx) as i64, (c / self.nx) as i64);
        let (di, dj) = DIRS[d];
        let (ni, nj) = (i + di, j + dj);
        (ni >= 0 && nj >= 0 && ni < self.nx as i64 && nj < self.ny as i64)
            .then(|| nj as usize * self.nx + ni as usize)
    }

    /// The direction from `c` to its neighbour `n`.
    pub fn direction(&self, c: usize, n: usize) -> Option<usize> {
        (0..8).find(|&d| self.neighbour(c, d) == Some(n))
    }

    pub fn step_length(&self, d: usize) -> f64 {
        if d % 2 == 0 {
            self.res
        } else {
            self.res * std::f64::consts::SQRT_2
        }
    }

    pub fn square(&self, c: usize) -> [(f64, f64); 4] {
        let [cx, cy] = self.center(c);
        let h = self.res / 2.0;
        [
            (cx + h, cy + h),
            (cx - h, cy + h),
            (cx - h, cy - h),
            (cx + h, cy - h),
        ]
    }
}

/// A grid with a cost per directed edge (`cost[c * 8 + d]`, infinite = none): the graph
/// D* Lite searches.
#[derive(Debug, Clone)]
pub struct GridGraph {
    pub grid: Grid,
    pub cost: Vec<f64>,
    /// Cost per metre of the cheapest edge (the heuristic's scale).
    pub per_metre: f64,
}

impl Graph for GridGraph {
    fn node_count(&self) -> usize {
        self.grid.len()
    }

    fn successors(&self, u: usize, out: &mut Vec<(usize, f64)>) {
        for d in 0..8 {
            if let Some(v) = self.grid.neighbour(u, d) {
                out.push((v, self.cost[u * 8 + d]));
            }
        }
    }

    fn predecessors(&self, u: usize, out: &mut Vec<(usize, f64)>) {
        for d in 0..8 {
            if let Some(v) = self.grid.neighbour(u, d) {
                out.push((v, self.cost[v * 8 + (d + 4) % 8]));
            }
        }
    }

    fn heuristic(&self, a: usize, b: usize) -> f64 {
        let (pa, pb) = (self.grid.center(a), self.grid.center(b));
        (pa[0] - pb[0]).hypot(pa[1] - pb[1]) * self.per_metre
    }
}
