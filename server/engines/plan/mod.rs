//! The physics-checked planner (seed 4.3, Fig. 4.1 and 4.2): D* Lite on an 8-connected grid
//! whose edges are checked by simulating the robot, under its own low-level controller,
//! driving from a cell to its neighbour in rapier.
//!
//! How a plan is made: every edge starts optimistic (its length: unknown terrain is assumed
//! passable, as in the seed). D* Lite finds the best path by what it knows; the edges of
//! that path that have not been simulated yet are simulated (in parallel, on a local crop
//! of the terrain around their source cell); the ones that cost more than assumed, or are
//! infeasible, are handed back to D* Lite, which repairs its search; repeat until every
//! edge of the path has been simulated. Costs only ever rise from the optimistic bound, so
//! the path is optimal over the simulated costs while most of the grid is never simulated.
//! Results are cached per edge and survive new goals; a terrain patch forgets the edges it
//! touches. The kinematic baseline is the same planner with no simulation.
//!
//! Synchronous and pure except for the worker threads of the edge simulations.

pub mod dstar;
pub mod edge;
mod grid;

use crate::control::GoToGoalParams;
use crate::physics::{PhysicsParams, RobotWorld};
use crate::robot::RobotDescription;
use crate::terrain::{BoxObstacle, HeightPatch, Terrain};
use dstar::DStarLite;
pub use edge::EdgeOutcome;
pub use grid::{Grid, GridGraph};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

/// Weights of an edge's cost: `length·l + time·v_max·t + effort·e` (all in metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostWeights {
    /// Default 1 (the seed optimises path length).
    pub length: f64,
    /// Per second of simulated driving, times `v_max`. Default 0.
    pub time: f64,
    /// Per metre of commanded track travel. Default 0.
    pub effort: f64,
}

impl Default for CostWeights {
    fn default() -> Self {
        Self {
            length: 1.0,
            time: 0.0,
            effort: 0.0,
        }
    }
}

/// Tunables of an edge simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeParams {
    /// The time limit is `time_factor · edge length / v_max` (the seed's "1 s for a 0.5 m
    /// cell", scaled to the controller's speed). Default 2.5.
    pub time_factor: f64,
    /// The robot has arrived within this distance of the neighbour's centre (m). Default 0.1.
    pub arrive_m: f64,
    /// Physics step (s). Default 1/30 (the predictor steps at 1/20 s with five substeps).
    pub dt_s: f64,
    /// Velocity solver iterations. Default 2.
    pub solver_iterations: usize,
    /// Less than `stuck_ratio · v_max · stuck_window_s` closer to the goal over the window is
    /// stuck. Defaults 1 s and 0.25, as the predictor.
    pub stuck_window_s: f64,
    pub stuck_ratio: f64,
    /// Terrain kept around a cell's neighbours in its local world (m). Default 0.6.
    pub margin_m: f64,
}

impl Default for EdgeParams {
    fn default() -> Self {
        Self {
            time_factor: 2.5,
            arrive_m: 0.1,
            dt_s: 1.0 / 30.0,
            solver_iterations: 2,
            stuck_window_s: 1.0,
            stuck_ratio: 0.25,
            margin_m: 0.6,
        }
    }
}

/// Tunables of the planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanParams {
    /// Grid cell size (m). Default 0.5 (the seed's).
    pub resolution_m: f64,
    /// Check edges in physics. `false` is the kinematic baseline. Default true.
    pub physics: bool,
    pub cost: CostWeights,
    pub edge: EdgeParams,
    /// The controller the edge simulations run (the robot runs the same).
    pub controller: GoToGoalParams,
}

impl Default for PlanParams {
    fn default() -> Self {
        Self {
            resolution_m: 0.5,
            physics: true,
            cost: CostWeights::default(),
            edge: EdgeParams::default(),
            controller: GoToGoalParams::default(),
        }
    }
}

/// Why a plan cannot be made at all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("({x:.2}, {y:.2}) is outside the planning grid, which spans x {x0:.2}..{x1:.2}, y {y0:.2}..{y1:.2}")]
    OffGrid {
        x: f64,
        y: f64,
        x0: f64,
        x1: f64,
        y0: f64,
        y1: f64,
    },
    #[error("resolution {0} m: expected a cell size of at least twice the terrain's sample spacing and at most a quarter of the map")]
    Resolution(f64),
    #[error("no goal is set")]
    NoGoal,
    #[error("the patch does not overlap the terrain")]
    PatchOffMap,
}

/// What the planner knows of one directed edge.
#[derive(Debug, Clone, Copy, PartialEq)]
enum EdgeState {
    /// Off the grid.
    None,
    /// Into, out of or cutting the corner of an occupied cell.
    Blocked,
    /// Not simulated: assumed to cost its length.
    Optimistic,
    Simulated(EdgeOutcome),
}

/// A plan, as the CLI and the server report it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    pub found: bool,
    /// Why no path was found.
    pub reason: Option<String>,
    /// Cell centres to drive through after the start cell; the last is the goal itself.
    pub waypoints: Vec<[f64; 2]>,
    /// Length of the path from the start through the waypoints (m).
    pub length: f64,
    /// The path's cost by the planner's weights.
    pub cost: f64,
    /// Edges simulated for this plan.
    pub edges_simulated: usize,
    /// Edges found infeasible for this plan.
    pub edges_infeasible: usize,
    /// Simulate-and-repair rounds.
    pub rounds: usize,
    /// Nodes D* Lite expanded for this plan.
    pub expansions: u64,
    pub compute_ms: f64,
}

/// The planner for one terrain and robot. Owns its knowledge of the terrain (patches change
/// it), the edge cache and the search of the current goal.
#[derive(Clone)]
pub struct Planner {
    params: PlanParams,
    robot: Arc<RobotDescription>,
    terrain: Terrain,
    /// Per cell: its terrain is known (only known cells' edges are simulated).
    known: Vec<bool>,
    blocked: Vec<bool>,
    graph: GridGraph,
    edges: Vec<EdgeState>,
    /// Local worlds per source cell, for its edge simulations.
    templates: HashMap<usize, RobotWorld>,
    search: Option<DStarLite>,
    goal: Option<[f64; 2]>,
    /// Edges simulated since the planner was made.
    pub edges_simulated_total: u64,
}

impl std::fmt::Debug for Planner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Planner")
            .field("grid", &self.graph.grid)
            .field("physics", &self.params.physics)
            .field("known_cells", &self.known_cells())
            .field("cached_worlds", &self.templates.len())
            .field("goal", &self.goal)
            .finish()
    }
}

impl Planner {
    /// A planner that knows the whole terrain.
    pub fn new(
        terrain: Terrain,
        robot: Arc<RobotDescription>,
        params: PlanParams,
    ) -> Result<Planner, PlanError> {
        let res = params.resolution_m;
        let (sx, sy) = (terrain.size_x(), terrain.size_y());
        if !(res.is_finite() && res >= 2.0 * terrain.resolution && res <= sx.min(sy) / 4.0) {
            return Err(PlanError::Resolution(res));
        }
        let grid = Grid {
            nx: (sx / res + 1e-9).floor() as usize,
            ny: (sy / res + 1e-9).floor() as usize,
            res,
            origin: terrain.origin,
        };
        let n = grid.len();
        let mut planner = Planner {
            params,
            robot,
            known: vec![true; n],
            blocked: vec![false; n],
            graph: GridGraph {
                grid,
                cost: vec![f64::INFINITY; n * 8],
                per_metre: params.cost.length,
            },
            edges: vec![EdgeState::None; n * 8],
            templates: HashMap::new(),
            search: None,
            goal: None,
            edges_simulated_total: 0,
            terrain,
        };
        for c in 0..n {
            planner.blocked[c] = planner.occupied(c);
        }
        for c in 0..n {
            for d in 0..8 {
                planner.reset_edge(c, d);
            }
        }
        Ok(planner)
    }

    /// A planner that knows nothing of the terrain yet (explore mode): flat at `ground_m`,
    /// no obstacles; [`reveal`](Self::reveal) and [`apply_patch`](Self::apply_patch) teach it.
    pub fn unexplored(
        truth: &Terrain,
        ground_m: f64,
        robot: Arc<RobotDescription>,
        params: PlanParams,
    ) -> Result<Planner, PlanError> {
        let mut blank = truth.clone();
        blank.heights.iter_mut().for_each(|h| *h = ground_m);
        blank.obstacles.clear();
        let mut p = Planner::new(blank, robot, params)?;
        p.known.iter_mut().for_each(|k| *k = false);
        Ok(p)
    }

    pub fn grid(&self) -> Grid {
        self.graph.grid
    }

    pub fn params(&self) -> PlanParams {
        self.params
    }

    pub fn robot(&self) -> &Arc<RobotDescription> {
        &self.robot
    }

    /// The terrain as the planner knows it.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    pub fn goal(&self) -> Option<[f64; 2]> {
        self.goal
    }

    /// Cells whose terrain is known.
    pub fn known_cells(&self) -> usize {
        self.known.iter().filter(|&&k| k).count()
    }

    fn off_grid(&self, x: f64, y: f64) -> PlanError {
        let g = self.graph.grid;
        PlanError::OffGrid {
            x,
            y,
            x0: g.origin[0],
            x1: g.origin[0] + g.nx as f64 * g.res,
            y0: g.origin[1],
            y1: g.origin[1] + g.ny as f64 * g.res,
        }
    }

    fn occupied(&self, c: usize) -> bool {
        let sq = self.graph.grid.square(c);
        self.terrain.obstacles.iter().any(|o| o.overlaps(&sq))
    }

    /// The optimistic cost of edge `d` out of `c`, or its simulated cost.
    fn edge_cost(&self, c: usize, d: usize) -> f64 {
        let w = self.params.cost;
        let len = self.graph.grid.step_length(d);
        match self.edges[c * 8 + d] {
            EdgeState::None | EdgeState::Blocked => f64::INFINITY,
            EdgeState::Optimistic => w.length * len,
            EdgeState::Simulated(o) if !o.feasible => f64::INFINITY,
            EdgeState::Simulated(o) => {
                w.length * len
                    + w.time * self.params.controller.v_max_mps * o.time_s
                    + w.effort * o.effort_m
            }
        }
    }

    /// Recomputes edge `d` of `c` from occupancy (forgetting any simulation).
    fn reset_edge(&mut self, c: usize, d: usize) {
        let g = self.graph.grid;
        let state = match g.neighbour(c, d) {
            None => EdgeState::None,
            Some(n) => {
                let corner_cut = d % 2 == 1
                    && [(d + 7) % 8, (d + 1) % 8]
                        .iter()
                        .any(|&s| g.neighbour(c, s).is_some_and(|m| self.blocked[m]));
                if self.blocked[c] || self.blocked[n] || corner_cut {
                    EdgeState::Blocked
                } else {
                    EdgeState::Optimistic
                }
            }
        };
        self.set_edge(c, d, state);
    }

    fn set_edge(&mut self, c: usize, d: usize, state: EdgeState) {
        self.edges[c * 8 + d] = state;
        let cost = self.edge_cost(c, d);
        let old = std::mem::replace(&mut self.graph.cost[c * 8 + d], cost);
        if old != cost {
            if let (Some(s), Some(n)) = (self.search.as_mut(), self.graph.grid.neighbour(c, d)) {
                s.edge_changed(&self.graph, c, n);
            }
        }
    }

    /// Sets the goal (a new search; the edge cache is kept).
    pub fn set_goal(&mut self, from: [f64; 2], goal: [f64; 2]) -> Result<(), PlanError> {
        let g = self.graph.grid;
        let s = g
            .cell_at(from[0], from[1])
            .ok_or_else(|| self.off_grid(from[0], from[1]))?;
        let t = g
            .cell_at(goal[0], goal[1])
            .ok_or_else(|| self.off_grid(goal[0], goal[1]))?;
        self.search = Some(DStarLite::new(&self.graph, s, t));
        self.goal = Some(goal);
        Ok(())
    }

    pub fn clear_goal(&mut self) {
        self.search = None;
        self.goal = None;
    }

    /// Plans from `from` to the goal: moves D* Lite's start there (keeping what it has
    /// computed), then simulates and repairs until the path is all simulated edges.
    pub fn plan(&mut self, from: [f64; 2]) -> Result<Plan, PlanError> {
        let began = Instant::now();
        let goal = self.goal.ok_or(PlanError::NoGoal)?;
        let g = self.graph.grid;
        let s = g
            .cell_at(from[0], from[1])
            .ok_or_else(|| self.off_grid(from[0], from[1]))?;
        let (mut simulated, mut infeasible, mut rounds, mut expansions) = (0, 0, 0, 0);
        let mut cost;
        let path = loop {
            let Some(search) = self.search.as_mut() else {
                return Err(PlanError::NoGoal);
            };
            if rounds == 0 {
                search.move_start(&self.graph, s);
            }
            rounds += 1;
            expansions += search.compute(&self.graph);
            cost = search.cost_to_goal(s);
            let Some(path) = search.path(&self.graph) else {
                break None;
            };
            let (edges, known) = (&self.edges, &self.known);
            let todo: Vec<(usize, usize)> = path
                .windows(2)
                .filter_map(|w| {
                    let d = g.direction(w[0], w[1])?;
                    let check = self.params.physics
                        && edges[w[0] * 8 + d] == EdgeState::Optimistic
                        && known[w[0]]
                        && known[w[1]];
                    check.then_some((w[0], d))
                })
                .collect();
            if todo.is_empty() {
                break Some(path);
            }
            let outcomes = self.simulate(&todo);
            simulated += outcomes.len();
            // `set_edge` tells the search about every cost that changed.
            for ((c, d), o) in outcomes {
                infeasible += usize::from(!o.feasible);
                self.set_edge(c, d, EdgeState::Simulated(o));
            }
        };
        let compute_ms = began.elapsed().as_secs_f64() * 1e3;
        let base = Plan {
            found: false,
            reason: None,
            waypoints: Vec::new(),
            length: 0.0,
            cost: f64::INFINITY,
            edges_simulated: simulated,
            edges_infeasible: infeasible,
            rounds,
            expansions,
            compute_ms,
        };
        let Some(path) = path else {
            let reason = if self.blocked[g.cell_at(goal[0], goal[1]).unwrap_or(s)] {
                "the goal cell is occupied by an obstacle".to_string()
            } else if infeasible > 0 {
                format!(
                    "no path: every way to the goal crosses edges the robot cannot drive ({infeasible} found infeasible in simulation)"
                )
            } else {
                "no path: obstacles close off the goal".to_string()
            };
            return Ok(Plan {
                reason: Some(reason),
                ..base
            });
        };
        let mut waypoints: Vec<[f64; 2]> = path[1..].iter().map(|&c| g.center(c)).collect();
        match waypoints.last_mut() {
            Some(last) => *last = goal,
            None => waypoints.push(goal),
        }
        let mut length = 0.0;
        let mut prev = from;
        for w in &waypoints {
            length += (w[0] - prev[0]).hypot(w[1] - prev[1]);
            prev = *w;
        }
        Ok(Plan {
            found: true,
            waypoints,
            length,
            cost,
            ..base
        })
    }

    /// Simulates edges (grouped by source cell, in parallel) and returns their outcomes.
    fn simulate(&mut self, todo: &[(usize, usize)]) -> Vec<((usize, usize), EdgeOutcome)> {
        let mut by_cell: HashMap<usize, Vec<usize>> = HashMap::new();
        for &(c, d) in todo {
            by_cell.entry(c).or_default().push(d);
        }
        let groups: Vec<(usize, Vec<usize>)> = by_cell.into_iter().collect();
        let (templates, terrain, robot, params, grid) = (
            &self.templates,
            &self.terrain,
            &self.robot,
            self.params,
            self.graph.grid,
        );
        let results: Vec<GroupResult> = groups
            .par_iter()
            .map(|(c, dirs)| {
                let built = match templates.get(c) {
                    Some(_) => None,
                    None => match local_world(terrain, robot, &params, grid, *c) {
                        Ok(w) => Some(w),
                        Err(e) => {
                            // No ground to simulate on: every edge out of here is
                            // infeasible, for a reason nobody can mistake for terrain.
                            tracing::error!(cell = c, error = %e, "edges not simulated");
                            let out = dirs
                                .iter()
                                .map(|&d| ((*c, d), EdgeOutcome::unsimulated()))
                                .collect();
                            return (*c, None, out);
                        }
                    },
                };
                let world = match &built {
                    Some(w) => w,
                    None => &templates[c],
                };
                let from = grid.center(*c);
                let out = dirs
                    .iter()
                    .filter_map(|&d| {
                        let to = grid.center(grid.neighbour(*c, d)?);
                        let o = edge::simulate(world, from, to, &params.edge, params.controller);
                        Some(((*c, d), o))
                    })
                    .collect();
                (*c, built, out)
            })
            .collect();
        let mut all = Vec::with_capacity(todo.len());
        for (c, built, out) in results {
            if let Some(w) = built {
                self.templates.insert(c, w);
            }
            all.extend(out);
        }
        self.edges_simulated_total += all.len() as u64;
        all
    }

    /// Simulates every edge not simulated yet whose cells are known (what the lazy search
    /// avoids; for tests and tools). Returns how many were simulated.
    pub fn simulate_all(&mut self) -> usize {
        let todo: Vec<(usize, usize)> = (0..self.graph.grid.len() * 8)
            .filter(|&e| self.edges[e] == EdgeState::Optimistic)
            .map(|e| (e / 8, e % 8))
            .filter(|&(c, d)| {
                self.graph
                    .grid
                    .neighbour(c, d)
                    .is_some_and(|n| self.known[c] && self.known[n])
            })
            .collect();
        let outcomes = self.simulate(&todo);
        let n = outcomes.len();
        for ((c, d), o) in outcomes {
            self.set_edge(c, d, EdgeState::Simulated(o));
        }
        n
    }

    /// The graph as the planner knows it now.
    pub fn graph(&self) -> &GridGraph {
        &self.graph
    }

    /// The local world the edges out of cell `c` are simulated in (for benchmarks).
    pub fn edge_world(&self, c: usize) -> Result<RobotWorld, crate::physics::PlaceError> {
        local_world(&self.terrain, &self.robot, &self.params, self.graph.grid, c)
    }

    /// Simulates one edge now (for benchmarks and tools); `None` if it is off the grid.
    pub fn simulate_edge(&mut self, from_cell: usize, d: usize) -> Option<EdgeOutcome> {
        self.graph.grid.neighbour(from_cell, d)?;
        self.simulate(&[(from_cell, d)]).pop().map(|(_, o)| o)
    }

    /// Writes terrain heights the robot sensed (or a client sent): the cells inside become
    /// known and every cached edge whose local world the patch touches is forgotten, so the
    /// next [`plan`](Self::plan) repairs the path over the new ground. Returns how many
    /// simulated edges were forgotten.
    pub fn apply_patch(&mut self, patch: &HeightPatch) -> Result<usize, PlanError> {
        let cut = self
            .terrain
            .apply_patch(patch)
            .ok_or(PlanError::PatchOffMap)?;
        Ok(self.forget(cut, true))
    }

    /// Reveals the ground within `radius_m` of `center` from `truth` (what the embedded
    /// simulated robot's sensors see in explore mode), obstacles included. Returns how many
    /// cells became known.
    pub fn reveal(&mut self, truth: &Terrain, center: [f64; 2], radius_m: f64) -> usize {
        let b = [
            center[0] - radius_m,
            center[1] - radius_m,
            center[0] + radius_m,
            center[1] + radius_m,
        ];
        let before = self.known_cells();
        let Some(patch) = HeightPatch::from_terrain(truth, b) else {
            return 0;
        };
        let rect = [(b[2], b[3]), (b[0], b[3]), (b[0], b[1]), (b[2], b[1])];
        let seen: Vec<BoxObstacle> = truth
            .obstacles
            .iter()
            .filter(|o| o.overlaps(&rect) && !self.terrain.obstacles.contains(o))
            .copied()
            .collect();
        if let Some(cut) = self.terrain.apply_patch(&patch) {
            self.forget(cut, true);
        }
        for o in seen {
            self.add_obstacle(o);
        }
        self.known_cells() - before
    }

    /// An obstacle the robot detected: cells it covers become occupied.
    pub fn add_obstacle(&mut self, o: BoxObstacle) {
        self.terrain.obstacles.push(o);
        let fp = o.footprint();
        let (lo, hi) = fp.iter().fold(
            ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
            |(lo, hi), p| {
                (
                    [lo[0].min(p.0), lo[1].min(p.1)],
                    [hi[0].max(p.0), hi[1].max(p.1)],
                )
            },
        );
        self.forget([lo[0], lo[1], hi[0], hi[1]], false);
    }

    /// Forgets cached worlds and edges near `b`; marks cells inside known if `mark_known`.
    fn forget(&mut self, b: [f64; 4], mark_known: bool) -> usize {
        let g = self.graph.grid;
        let reach = g.res * 1.5 + self.params.edge.margin_m;
        let near = |c: usize, pad: f64| {
            let [x, y] = g.center(c);
            x + pad >= b[0] && x - pad <= b[2] && y + pad >= b[1] && y - pad <= b[3]
        };
        let mut forgotten = 0;
        for c in 0..g.len() {
            if mark_known && near(c, -g.res / 4.0) {
                self.known[c] = true;
            }
            if near(c, g.res) {
                self.blocked[c] = self.occupied(c);
            }
        }
        self.templates.retain(|&c, _| !near(c, reach));
        for c in 0..g.len() {
            if near(c, reach + g.res) {
                for d in 0..8 {
                    forgotten +=
                        usize::from(matches!(self.edges[c * 8 + d], EdgeState::Simulated(_)));
                    self.reset_edge(c, d);
                }
            }
        }
        forgotten
    }
}

/// A source cell, the local world built for it (if it had none), its edges' outcomes.
type GroupResult = (
    usize,
    Option<RobotWorld>,
    Vec<((usize, usize), EdgeOutcome)>,
);

/// The world an edge out of cell `c` is simulated in: the terrain around `c` and its
/// neighbours with a margin, robot unplaced.
fn local_world(
    terrain: &Terrain,
    robot: &Arc<RobotDescription>,
    params: &PlanParams,
    grid: Grid,
    c: usize,
) -> Result<RobotWorld, crate::physics::PlaceError> {
    let [x, y] = grid.center(c);
    let r = grid.res * std::f64::consts::SQRT_2 + params.edge.margin_m;
    let crop = terrain
        .crop([x - r, y - r, x + r, y + r])
        .unwrap_or_else(|| terrain.clone());
    RobotWorld::unplaced(
        Arc::new(crop),
        robot.clone(),
        PhysicsParams {
            dt_s: params.edge.dt_s,
            solver_iterations: params.edge.solver_iterations,
            ..PhysicsParams::default()
        },
    )
}

#[cfg(test)]
mod tests;
