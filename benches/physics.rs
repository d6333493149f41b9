//! Speed of the physics that the embedded robot and the predictor run.
//!
//! `cargo bench --bench physics` prints criterion's medians; the simulated-seconds-per-
//! wall-second figure is `dt / median step time`.

use criterion::{criterion_group, criterion_main, Criterion};
use std::path::Path;
use std::sync::Arc;
use tracksight::geom::{PlanarPose, Twist};
use tracksight::physics::{PhysicsParams, RobotWorld};
use tracksight::robot::RobotDescription;
use tracksight::terrain::Terrain;

fn disaster_site() -> Arc<Terrain> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("terrains/disaster-site.terrain.json");
    Arc::new(tracksight::config::load_terrain_file(&p).expect("disaster-site loads"))
}

fn bench(c: &mut Criterion) {
    let terrain = disaster_site();
    let robot = Arc::new(RobotDescription::storm());
    let params = PhysicsParams::default();
    let mut world = RobotWorld::new(
        terrain.clone(),
        robot.clone(),
        params,
        PlanarPose {
            x: 2.0,
            y: 5.5,
            yaw: 0.0,
        },
    )
    .unwrap();
    // Driving on the road, turning gently: contacts change every step.
    let mut k = 0u64;
    c.bench_function("physics step (disaster-site, 1/100 s, driving)", |b| {
        b.iter(|| {
            k += 1;
            let w = if (k / 300) % 2 == 0 { 0.3 } else { -0.3 };
            world.step(Twist::new(0.5, w));
        })
    });
    let mut parked = RobotWorld::new(
        terrain.clone(),
        robot.clone(),
        params,
        PlanarPose {
            x: 2.0,
            y: 5.5,
            yaw: 0.0,
        },
    )
    .unwrap();
    c.bench_function("physics step (disaster-site, 1/100 s, parked)", |b| {
        b.iter(|| parked.step(Twist::ZERO))
    });
    let settled = RobotWorld::new(
        terrain.clone(),
        robot.clone(),
        params,
        PlanarPose {
            x: 10.0,
            y: 12.0,
            yaw: 0.5,
        },
    )
    .unwrap();
    c.bench_function("simulate 1 s on rubble (100 steps)", |b| {
        b.iter(|| {
            let mut w = settled.clone();
            for _ in 0..100 {
                w.step(Twist::new(0.4, 0.2));
            }
            w.pose()
        })
    });
    c.bench_function("clone a settled world", |b| b.iter(|| settled.clone()));
    c.bench_function("build and place on disaster-site", |b| {
        b.iter(|| {
            RobotWorld::new(
                terrain.clone(),
                robot.clone(),
                params,
                PlanarPose {
                    x: 2.0,
                    y: 5.5,
                    yaw: 0.0,
                },
            )
            .unwrap()
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(4));
    targets = bench
}
criterion_main!(benches);
