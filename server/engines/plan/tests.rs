use super::dstar::{dijkstra, DStarLite};
use super::*;
use crate::predict::Verdict;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// A random grid graph: each directed edge costs its length times 1..3, some are missing.
fn random_graph(rng: &mut StdRng) -> GridGraph {
    let grid = Grid {
        nx: rng.random_range(3..70),
        ny: rng.random_range(3..70),
        res: 0.5,
        origin: [0.0, 0.0],
    };
    let wall = rng.random_range(0.0..0.35);
    let mut cost = vec![f64::INFINITY; grid.len() * 8];
    for c in 0..grid.len() {
        for d in 0..8 {
            if grid.neighbour(c, d).is_some() {
                cost[c * 8 + d] = random_cost(rng, &grid, d, wall);
            }
        }
    }
    GridGraph {
        grid,
        cost,
        per_metre: 1.0,
    }
}

fn random_cost(rng: &mut StdRng, grid: &Grid, d: usize, wall: f64) -> f64 {
    if rng.random_bool(wall) {
        f64::INFINITY
    } else if rng.random_bool(0.5) {
        // Many equal costs, as on a real grid: ties everywhere.
        grid.step_length(d)
    } else {
        grid.step_length(d) * rng.random_range(1.0..3.0)
    }
}

fn path_cost(g: &GridGraph, path: &[usize]) -> f64 {
    path.windows(2)
        .map(|w| g.cost[w[0] * 8 + g.grid.direction(w[0], w[1]).unwrap()])
        .sum()
}

fn same(a: f64, b: f64) -> bool {
    (a.is_infinite() && b.is_infinite() && a.signum() == b.signum()) || (a - b).abs() < 1e-9
}

#[test]
fn dstar_lite_matches_dijkstra_on_random_grids_and_after_random_changes() {
    let mut checked = 0;
    for seed in 0..300u64 {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut g = random_graph(&mut rng);
        let n = g.grid.len();
        let (mut start, goal) = (rng.random_range(0..n), rng.random_range(0..n));
        let mut search = DStarLite::new(&g, start, goal);
        for round in 0..6 {
            search.compute(&g);
            let want = dijkstra(&g, start, goal);
            let got = search.cost_to_goal(start);
            assert!(
                same(got, want),
                "seed {seed} round {round}: D* Lite {got}, Dijkstra {want}"
            );
            if let Some(path) = search.path(&g) {
                assert_eq!((path[0], *path.last().unwrap()), (start, goal));
                assert!(same(path_cost(&g, &path), want), "seed {seed}: path cost");
                // The robot moves one step along the path.
                if path.len() > 2 && rng.random_bool(0.5) {
                    start = path[1];
                    search.move_start(&g, start);
                }
            } else {
                assert!(want.is_infinite());
            }
            checked += 1;
            // A batch of random cost changes, up and down.
            for _ in 0..rng.random_range(1..30) {
                let c = rng.random_range(0..n);
                let d = rng.random_range(0..8);
                if let Some(v) = g.grid.neighbour(c, d) {
                    g.cost[c * 8 + d] = random_cost(&mut rng, &g.grid.clone(), d, 0.3);
                    search.edge_changed(&g, c, v);
                }
            }
        }
    }
    assert_eq!(checked, 300 * 6);
}

#[test]
fn grid_cells_and_directions_round_trip() {
    let g = Grid {
        nx: 4,
        ny: 3,
        res: 0.5,
        origin: [1.0, 2.0],
    };
    assert_eq!(g.cell_at(1.1, 2.1), Some(0));
    assert_eq!(g.center(0), [1.25, 2.25]);
    assert_eq!(g.cell_at(2.9, 3.4), Some(11));
    assert_eq!(g.cell_at(3.0, 2.0), None);
    for c in 0..g.len() {
        for d in 0..8 {
            if let Some(n) = g.neighbour(c, d) {
                assert_eq!(g.direction(c, n), Some(d));
                assert_eq!(g.neighbour(n, (d + 4) % 8), Some(c));
            }
        }
    }
}

fn storm() -> Arc<RobotDescription> {
    Arc::new(RobotDescription::storm())
}

#[test]
fn an_edge_on_flat_ground_is_feasible_and_one_into_a_wall_is_not() {
    let mut t = Terrain::flat("flat", 6.0, 0.1, 0.8);
    t.obstacles.push(BoxObstacle {
        center: [3.6, 3.0, 0.3],
        size: [0.3, 3.0, 0.6],
        yaw: 0.0,
    });
    // 0.5 m cells: the wall covers cells with x in 3.45..3.75 (column 6 and 7).
    let mut p = Planner::new(t, storm(), PlanParams::default()).unwrap();
    let g = p.grid();
    let c = g.cell_at(1.25, 1.25).unwrap();
    let o = p.simulate_edge(c, 0).unwrap();
    assert!(o.feasible, "{o:?}");
    // 0.5 m at up to 0.4 m/s from rest, arriving within 0.1 m.
    assert!(o.time_s > 0.9 && o.time_s < 1.6, "{o:?}");
    assert!(o.effort_m > 0.35 && o.effort_m < 0.6, "{o:?}");
    let diag = p.simulate_edge(c, 1).unwrap();
    assert!(diag.feasible && diag.time_s > o.time_s, "{diag:?}");
}

#[test]
fn the_kinematic_planner_goes_straight_and_the_physics_one_the_same_on_flat_ground() {
    let t = Terrain::flat("flat", 6.0, 0.1, 0.8);
    let kin = PlanParams {
        physics: false,
        ..PlanParams::default()
    };
    let mut k = Planner::new(t.clone(), storm(), kin).unwrap();
    let (from, goal) = ([0.75, 0.75], [5.25, 0.75]);
    k.set_goal(from, goal).unwrap();
    let pk = k.plan(from).unwrap();
    assert!(pk.found && pk.edges_simulated == 0, "{pk:?}");
    assert!((pk.length - 4.5).abs() < 1e-9, "{pk:?}");
    let mut p = Planner::new(t, storm(), PlanParams::default()).unwrap();
    p.set_goal(from, goal).unwrap();
    let pp = p.plan(from).unwrap();
    assert!(
        pp.found && pp.edges_simulated == 9 && pp.rounds == 2,
        "{pp:?}"
    );
    assert_eq!(pp.waypoints, pk.waypoints);
}

#[test]
fn obstacles_block_cells_and_corner_cuts_and_an_enclosed_goal_has_no_path() {
    let mut t = Terrain::flat("flat", 6.0, 0.1, 0.8);
    // A closed box of walls around cells x, y in 4..5 (the ring of cells 3.5..4 and 5..5.5
    // is occupied).
    for (c, s) in [
        ([4.5, 3.7], [1.8, 0.2]),
        ([4.5, 5.3], [1.8, 0.2]),
        ([3.7, 4.5], [0.2, 1.8]),
        ([5.3, 4.5], [0.2, 1.8]),
    ] {
        t.obstacles.push(BoxObstacle {
            center: [c[0], c[1], 0.3],
            size: [s[0], s[1], 0.6],
            yaw: 0.0,
        });
    }
    let kin = PlanParams {
        physics: false,
        ..PlanParams::default()
    };
    let mut k = Planner::new(t, storm(), kin).unwrap();
    k.set_goal([0.6, 0.6], [4.6, 4.6]).unwrap();
    let plan = k.plan([0.6, 0.6]).unwrap();
    assert!(!plan.found, "{plan:?}");
    assert!(plan.reason.unwrap().contains("obstacles"));
    // Outside the box the way is open, around it.
    k.set_goal([0.6, 0.6], [5.75, 5.75]).unwrap();
    let plan = k.plan([0.6, 0.6]).unwrap();
    assert!(plan.found, "{plan:?}");
    assert!(
        plan.length > 5.15 * std::f64::consts::SQRT_2 + 0.3,
        "{plan:?}"
    );
}

#[test]
fn a_patch_that_raises_a_wall_of_ground_is_replanned_around() {
    let t = Terrain::flat("flat", 6.0, 0.1, 0.8);
    let mut p = Planner::new(t, storm(), PlanParams::default()).unwrap();
    let (from, goal) = ([0.75, 2.75], [5.25, 2.75]);
    p.set_goal(from, goal).unwrap();
    let first = p.plan(from).unwrap();
    assert!(
        first.found && (first.length - 4.5).abs() < 1e-9,
        "{first:?}"
    );
    // A 0.4 m step across x = 3 for y in 1.5..4: the straight line is now closed.
    let (nx, ny) = (11, 26);
    let heights = (0..ny)
        .map(|_| {
            (0..nx)
                .map(|i| if i >= 5 { 0.4 } else { 0.0 })
                .collect::<Vec<_>>()
        })
        .collect::<Vec<_>>();
    let patch: HeightPatch = serde_json::from_value(serde_json::json!({
        "origin": [2.5, 1.5], "resolution": 0.1, "heights": heights
    }))
    .unwrap();
    let forgotten = p.apply_patch(&patch).unwrap();
    assert!(forgotten > 0);
    let second = p.plan(from).unwrap();
    assert!(second.found, "{second:?}");
    assert!(second.length > first.length + 0.5, "{second:?}");
    assert!(second.edges_infeasible > 0, "{second:?}");
    // The new path leaves the raised block (x 3..3.5, y 1.5..4) alone.
    for w in &second.waypoints {
        assert!(
            !(w[0] > 2.9 && w[0] < 3.6 && w[1] > 1.4 && w[1] < 4.1),
            "{w:?}"
        );
    }
}

#[test]
fn a_bad_resolution_or_a_start_off_the_grid_is_refused() {
    let t = Terrain::flat("flat", 4.0, 0.1, 0.8);
    let p = PlanParams {
        resolution_m: 0.1,
        ..PlanParams::default()
    };
    assert!(matches!(
        Planner::new(t.clone(), storm(), p),
        Err(PlanError::Resolution(_))
    ));
    let mut pl = Planner::new(t, storm(), PlanParams::default()).unwrap();
    let e = pl.set_goal([-1.0, 1.0], [2.0, 2.0]).unwrap_err();
    assert!(e.to_string().contains("outside the planning grid"), "{e}");
    assert_eq!(pl.plan([1.0, 1.0]).unwrap_err(), PlanError::NoGoal);
}

#[test]
fn unexplored_cells_are_optimistic_until_revealed() {
    let truth = Terrain::flat("flat", 6.0, 0.1, 0.8);
    let mut p = Planner::unexplored(&truth, 0.0, storm(), PlanParams::default()).unwrap();
    assert_eq!(p.known_cells(), 0);
    p.set_goal([0.75, 0.75], [5.25, 0.75]).unwrap();
    let blind = p.plan([0.75, 0.75]).unwrap();
    assert!(blind.found && blind.edges_simulated == 0, "{blind:?}");
    let newly = p.reveal(&truth, [0.75, 0.75], 1.5);
    assert!(newly > 4, "{newly}");
    let seen = p.plan([0.75, 0.75]).unwrap();
    assert!(seen.found && seen.edges_simulated > 0, "{seen:?}");
    assert!(
        seen.edges_simulated < 8,
        "only the known part is simulated: {seen:?}"
    );
    let _ = Verdict::Ok;
}

/// The planner's pattern: start optimistic, learn the true cost of the path's edges, repair,
/// repeat. The result must be Dijkstra's over the true costs.
#[test]
fn lazily_learning_true_costs_along_the_path_matches_dijkstra_over_them() {
    for seed in 0..300u64 {
        let mut rng = StdRng::seed_from_u64(1000 + seed);
        let truth = random_graph(&mut rng);
        let n = truth.grid.len();
        let mut g = truth.clone();
        let mut learned = vec![false; n * 8];
        for c in 0..n {
            for d in 0..8 {
                if g.grid.neighbour(c, d).is_some() {
                    g.cost[c * 8 + d] = g.grid.step_length(d);
                }
            }
        }
        let (start, goal) = (rng.random_range(0..n), rng.random_range(0..n));
        let mut search = DStarLite::new(&g, start, goal);
        let got = loop {
            search.compute(&g);
            let Some(path) = search.path(&g) else {
                break f64::INFINITY;
            };
            let todo: Vec<usize> = path
                .windows(2)
                .map(|w| w[0] * 8 + g.grid.direction(w[0], w[1]).unwrap())
                .filter(|&e| !learned[e])
                .collect();
            if todo.is_empty() {
                break path_cost(&g, &path);
            }
            for e in todo {
                learned[e] = true;
                g.cost[e] = truth.cost[e];
                search.edge_changed(&g, e / 8, g.grid.neighbour(e / 8, e % 8).unwrap());
            }
        };
        let want = dijkstra(&truth, start, goal);
        assert!(same(got, want), "seed {seed}: lazy {got}, Dijkstra {want}");
    }
}

/// The planner's lazy search is exact: on the ridge its path costs what Dijkstra finds
/// once every edge of the grid has been simulated, for a fraction of the simulations.
#[test]
fn the_lazy_plan_costs_what_dijkstra_finds_with_every_edge_simulated() {
    let ridge = Terrain::builtin("ridge").unwrap().unwrap();
    let (from, goal) = ([1.0, 0.8], [1.0, 4.7]);
    let mut lazy = Planner::new(ridge.clone(), storm(), PlanParams::default()).unwrap();
    lazy.set_goal(from, goal).unwrap();
    let plan = lazy.plan(from).unwrap();
    assert!(plan.found, "{plan:?}");
    let mut all = Planner::new(ridge, storm(), PlanParams::default()).unwrap();
    let every = all.simulate_all();
    let g = all.grid();
    let (s, t) = (
        g.cell_at(from[0], from[1]).unwrap(),
        g.cell_at(goal[0], goal[1]).unwrap(),
    );
    let want = dijkstra(all.graph(), s, t);
    assert!(
        (plan.cost - want).abs() < 1e-9,
        "lazy {} vs exhaustive {want}",
        plan.cost
    );
    eprintln!(
        "lazy plan: {} of {every} edges simulated",
        plan.edges_simulated
    );
    assert!(
        plan.edges_simulated * 4 < every,
        "{} of {every} edges simulated",
        plan.edges_simulated
    );
}
