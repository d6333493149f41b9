//! Speed of the physics-checked planner on the default site; `cargo bench --bench plan`.
//! Prints the median wall time of one edge simulation (the seed needed up to 800 ms of
//! Bullet time), of a first plan corner to corner, and of a replan after a 2 x 2 m terrain
//! patch changes near the robot.

use criterion::{criterion_group, criterion_main, Criterion};
use std::sync::Arc;
use std::time::Instant;
use tracksight::plan::{edge, PlanParams, Planner};
use tracksight::robot::RobotDescription;
use tracksight::terrain::{HeightPatch, Terrain};

const FROM: [f64; 2] = [1.0, 29.0];
const GOAL: [f64; 2] = [29.0, 1.0];

fn site() -> Terrain {
    Terrain::builtin("disaster-site").unwrap().unwrap()
}

fn planner() -> Planner {
    Planner::new(
        site(),
        Arc::new(RobotDescription::storm()),
        PlanParams::default(),
    )
    .unwrap()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn q(v: &[f64], f: f64) -> f64 {
    v[((v.len() - 1) as f64 * f).round() as usize]
}

fn bench(c: &mut Criterion) {
    let p = planner();
    let g = p.grid();
    let params = p.params();
    // Edges spread over the whole site: every 37th cell, all 8 directions.
    let cells: Vec<usize> = (0..g.len()).step_by(37).collect();
    let worlds: Vec<_> = cells
        .iter()
        .map(|&c| (c, p.edge_world(c).unwrap()))
        .collect();
    let mut times = Vec::new();
    let (mut ok_ms, mut bad_ms) = (Vec::new(), Vec::new());
    for (c, w) in &worlds {
        for d in 0..8 {
            let Some(n) = g.neighbour(*c, d) else {
                continue;
            };
            let t = Instant::now();
            let o = edge::simulate(
                w,
                g.center(*c),
                g.center(n),
                &params.edge,
                params.controller,
            );
            let ms = t.elapsed().as_secs_f64() * 1e3;
            times.push(ms);
            if o.feasible {
                ok_ms.push(ms)
            } else {
                bad_ms.push(ms)
            }
        }
    }
    let build = {
        let t = Instant::now();
        for &c in cells.iter().take(50) {
            std::hint::black_box(p.edge_world(c).unwrap());
        }
        t.elapsed().as_secs_f64() * 1e3 / 50.0
    };
    let med = median(&mut times);
    println!(
        "edge simulation (0.5 m cell, disaster-site, one thread): median {med:.2} ms, p95 {:.2} ms over {} edges ({} feasible: median {:.2} ms; {} infeasible: median {:.2} ms); local world built in {build:.2} ms per cell; {:.0}x faster than the seed's 800 ms",
        q(&times, 0.95),
        times.len(),
        ok_ms.len(),
        median(&mut ok_ms),
        bad_ms.len(),
        if bad_ms.is_empty() { f64::NAN } else { median(&mut bad_ms) },
        800.0 / med
    );

    // First plan, corner to corner, from nothing (a new planner: no cached edges).
    let mut first = Vec::new();
    let mut last = None;
    for _ in 0..5 {
        let t = Instant::now();
        let mut pl = planner();
        pl.set_goal(FROM, GOAL).unwrap();
        let plan = pl.plan(FROM).unwrap();
        first.push(t.elapsed().as_secs_f64() * 1e3);
        last = Some((pl, plan));
    }
    let (planned, plan) = last.unwrap();
    assert!(plan.found);
    println!(
        "first plan (disaster-site, ({}, {}) -> ({}, {}), {:.1} m): median {:.0} ms over 5 ({} edges simulated, {} infeasible, {} rounds)",
        FROM[0], FROM[1], GOAL[0], GOAL[1], plan.length, median(&mut first), plan.edges_simulated, plan.edges_infeasible, plan.rounds
    );

    // The robot has driven 8 waypoints; a 2 x 2 m patch 1.5 m ahead on its path becomes a
    // 0.5 m high mound (a pile the robot's sensors just found). Replan from where it is.
    let at = plan.waypoints[8];
    let ahead = plan.waypoints[11];
    let patch = mound(&planned, ahead);
    let mut replans = Vec::new();
    let mut info = None;
    for _ in 0..5 {
        let mut pl = planned.clone();
        let t = Instant::now();
        pl.apply_patch(&patch).unwrap();
        let r = pl.plan(at).unwrap();
        replans.push(t.elapsed().as_secs_f64() * 1e3);
        info = Some(r);
    }
    let r = info.unwrap();
    println!(
        "replan after a 2 x 2 m patch near the robot: median {:.1} ms over 5 ({} edges simulated, {} infeasible, found {}, {:.1} m)",
        median(&mut replans), r.edges_simulated, r.edges_infeasible, r.found, r.length
    );

    let (c0, w0) = &worlds[worlds.len() / 2];
    let n0 = g.neighbour(*c0, 0).unwrap();
    c.bench_function("edge simulation (0.5 m cell, disaster-site)", |b| {
        b.iter(|| {
            edge::simulate(
                w0,
                g.center(*c0),
                g.center(n0),
                &params.edge,
                params.controller,
            )
        })
    });
    c.bench_function("replan after a 2 x 2 m patch near the robot", |b| {
        b.iter_batched(
            || planned.clone(),
            |mut pl| {
                pl.apply_patch(&patch).unwrap();
                pl.plan(at).unwrap()
            },
            criterion::BatchSize::LargeInput,
        )
    });
}

/// A 2 x 2 m patch centred on `c`: the planner's ground there with a 0.5 m mound on it.
fn mound(p: &Planner, c: [f64; 2]) -> HeightPatch {
    let t = p.terrain();
    let res = t.resolution;
    let n = (2.0 / res).round() as usize + 1;
    let origin = [c[0] - 1.0, c[1] - 1.0];
    let heights: Vec<Vec<f64>> = (0..n)
        .map(|j| {
            (0..n)
                .map(|i| {
                    let (x, y) = (origin[0] + i as f64 * res, origin[1] + j as f64 * res);
                    let r = ((x - c[0]).powi(2) + (y - c[1]).powi(2)).sqrt();
                    t.height_at(x, y) + if r < 0.8 { 0.5 } else { 0.0 }
                })
                .collect()
        })
        .collect();
    serde_json::from_value(
        serde_json::json!({"origin": origin, "resolution": res, "heights": heights}),
    )
    .unwrap()
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).measurement_time(std::time::Duration::from_secs(5));
    targets = bench
}
criterion_main!(benches);
