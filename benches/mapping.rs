//! The live map's costs; `cargo bench --bench mapping`. Prints medians:
//! - fusing one depth image (64 x 48, the default Kinect-like camera, and 320 x 240) into
//!   the map, as the server's map task does (rays, fusion, upper bounds);
//! - rebuilding the predictor's local world from the map (crop, faces, predictor);
//! - a 3 s prediction on that world against one on the terrain file's;
//! - the map's bytes per second to one dashboard while driving at 0.5 m/s.

use std::sync::Arc;
use std::time::Instant;
use tracksight::geom::{PlanarPose, Pose, Twist};
use tracksight::mapping::depth::{render, DepthFrame};
use tracksight::mapping::local::local;
use tracksight::mapping::scan::{Fusing, Scan};
use tracksight::mapping::ElevationMap;
use tracksight::predict::{PredictParams, Predictor, StartState};
use tracksight::protocol::MapTiles;
use tracksight::robot::{DepthCamera, RobotDescription};
use tracksight::runtime::mapping::{CARVED_RAYS, FUSED_RAYS};
use tracksight::terrain::Terrain;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Poses along the disaster site's road toward the barrier, 5 cm apart (0.5 m/s at 10 Hz).
fn poses(n: usize) -> Vec<Pose> {
    (0..n)
        .map(|k| Pose {
            x: 9.5,
            y: 2.5 + 0.05 * (k % 80) as f64,
            yaw: std::f64::consts::FRAC_PI_2,
            ..Pose::default()
        })
        .collect()
}

fn frames(t: &Terrain, cam: &DepthCamera, n: usize) -> Vec<(Pose, DepthFrame)> {
    poses(n)
        .into_iter()
        .enumerate()
        .map(|(k, p)| (p, render(t, cam, p, k as f64 * 0.1, |_| 0.0)))
        .collect()
}

/// Fuses one image as the server's map task does.
fn fuse_into(map: &mut ElevationMap, cam: &DepthCamera, pose: Pose, f: &DepthFrame, t: f64) {
    Scan::Depth(f.clone()).fuse_into(map, pose, t, &Fusing::of(cam, FUSED_RAYS, CARVED_RAYS));
}

fn fuse_ms(t: &Terrain, cam: &DepthCamera, frames: &[(Pose, DepthFrame)]) -> f64 {
    let mut map = ElevationMap::new(t.bounds(), 0.05, Default::default());
    let times = frames
        .iter()
        .enumerate()
        .map(|(k, (p, f))| {
            let scan = Scan::Depth(f.clone());
            let began = Instant::now();
            scan.fuse_into(
                &mut map,
                *p,
                k as f64 * 0.1,
                &Fusing::of(cam, FUSED_RAYS, CARVED_RAYS),
            );
            began.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    median(times)
}

fn main() {
    let site = Arc::new(Terrain::builtin("disaster-site").unwrap().unwrap());
    let robot = Arc::new(RobotDescription::storm());
    let small = robot.sensors.depth_camera;
    let large = DepthCamera {
        width: 320,
        height: 240,
        ..small
    };
    let f64x48 = frames(&site, &small, 200);
    let f320 = frames(&site, &large, 60);
    let render_ms = {
        let p = poses(1)[0];
        median(
            (0..50)
                .map(|_| {
                    let b = Instant::now();
                    render(&site, &small, p, 0.0, |_| 0.0);
                    b.elapsed().as_secs_f64() * 1e3
                })
                .collect(),
        )
    };
    println!("depth image rendered (64 x 48, the simulated camera): median {render_ms:.2} ms");
    let a = fuse_ms(&site, &small, &f64x48);
    let b = fuse_ms(&site, &large, &f320);
    println!("fusion of one 64 x 48 depth image: median {a:.3} ms ({:.0} images/s on one core; the camera sends 10)", 1e3 / a);
    println!("fusion of one 320 x 240 depth image (subsampled to 19 200 rays, 4000 walked): median {b:.3} ms ({:.0} images/s)", 1e3 / b);

    // The map after driving 4 m toward the barrier, as the predictor's world.
    let res: f64 = std::env::var("MAP_RES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.05);
    let mut map = ElevationMap::new(site.bounds(), res, Default::default());
    for (k, (p, f)) in f64x48.iter().take(80).enumerate() {
        fuse_into(&mut map, &small, *p, f, k as f64 * 0.1);
        map.stand(
            &PlanarPose {
                x: p.x,
                y: p.y,
                yaw: p.yaw,
            }
            .rectangle(robot.chassis.half_extents()),
            0.0,
            k as f64 * 0.1,
        );
    }
    let here = [9.5, 5.0];
    let params = PredictParams {
        clearance_m: tracksight::app::LIVE_CLEARANCE_M,
        ..PredictParams::default()
    };
    let mut boxes = 0;
    let rebuild = median(
        (0..20)
            .map(|_| {
                let b = Instant::now();
                let lm = local(&map, here, &site, false, 0.0, &Default::default()).unwrap();
                boxes = lm.terrain.obstacles.len();
                let p = Predictor::new(Arc::new(lm.terrain), robot.clone(), params).unwrap();
                std::hint::black_box(p.with_known(Some(Arc::new(lm.known))));
                b.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    );
    println!("rebuild of the predictor's world from the map (8 x 8 m crop, {boxes} face boxes): median {rebuild:.1} ms");
    let lm = local(&map, here, &site, false, 0.0, &Default::default()).unwrap();
    let live = Predictor::new(Arc::new(lm.terrain), robot.clone(), params)
        .unwrap()
        .with_known(Some(Arc::new(lm.known)));
    let prior = Predictor::new(site.clone(), robot.clone(), params).unwrap();
    let start = StartState::at_rest(PlanarPose {
        x: 9.5,
        y: 5.0,
        yaw: std::f64::consts::FRAC_PI_2,
    });
    let time = |p: &Predictor, cmd: Twist| {
        median(
            (0..40)
                .map(|_| {
                    let b = Instant::now();
                    std::hint::black_box(p.predict(&start, cmd));
                    b.elapsed().as_secs_f64() * 1e3
                })
                .collect(),
        )
    };
    for cmd in [Twist::new(0.5, 0.0), Twist::new(0.3, 0.6)] {
        let (l, pr) = (time(&live, cmd), time(&prior, cmd));
        println!(
            "3 s prediction at v {} w {}: live map {l:.2} ms ({}, {:.0}x real time), terrain file {pr:.2} ms ({:.0}x)",
            cmd.v, cmd.w, live.predict(&start, cmd).verdict.as_str(), 3000.0 / l, 3000.0 / pr
        );
    }

    to_one_dashboard(&site, &f64x48, &small);
    following(&f64x48, &small);
}

/// The map that follows a real robot with no terrain file (40 m at 5 cm): what a move
/// costs (the mapping task's tick does it, under the map's lock).
fn following(f64x48: &[(Pose, DepthFrame)], small: &DepthCamera) {
    let mut follow = ElevationMap::new([-20.0, -20.0, 20.0, 20.0], 0.05, Default::default());
    for (k, (p, f)) in f64x48.iter().take(40).enumerate() {
        let p = Pose {
            x: p.x - 9.5,
            y: p.y - 5.0,
            ..*p
        };
        fuse_into(&mut follow, small, p, f, k as f64 * 0.1);
    }
    let mut x = 0.0;
    let moves = median(
        (0..20)
            .map(|_| {
                x += 12.0;
                let b = Instant::now();
                assert!(follow.recentre([x, 0.0]));
                b.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    );
    println!(
        "the map following the robot (40 x 40 m at 5 cm, {:.1} MB): a move by 12 m, median {moves:.1} ms",
        follow.memory_bytes() as f64 / 1e6
    );
}

/// Map bytes to one dashboard: the changed tiles every 0.5 s (5 images a tick) over the
/// 16 s drive.
fn to_one_dashboard(site: &Terrain, f64x48: &[(Pose, DepthFrame)], small: &DepthCamera) {
    let mut map = ElevationMap::new(site.bounds(), 0.05, Default::default());
    let mut bytes = 0usize;
    let ticks = 32;
    for (k, (p, f)) in f64x48.iter().cycle().take(5 * ticks).enumerate() {
        fuse_into(&mut map, small, *p, f, k as f64 * 0.1);
        if k % 5 == 4 {
            let which = map.take_changed();
            let msg = tracksight::protocol::ServerMsg::MapTiles(Arc::new(MapTiles::of(
                &map,
                &which,
                false,
                k as f64 * 0.1,
                None,
            )));
            bytes += msg.to_text().len();
        }
    }
    let secs = ticks as f64 * 0.5;
    println!(
        "map to one dashboard while driving: {:.1} kB/s ({} tiles of 32 x 32 cells mapped)",
        bytes as f64 / secs / 1e3,
        map.known_cells() / 1024
    );
}
