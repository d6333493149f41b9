use super::depth::{depth_noise, render, DepthFrame};
use super::local::{local, LocalParams};
use super::*;
use crate::geom::Pose;
use crate::robot::DepthCamera;
use crate::terrain::BoxObstacle;
use rand::{rngs::StdRng, SeedableRng};

fn camera() -> DepthCamera {
    DepthCamera::default()
}

/// `frames` noisy images of `terrain` from a robot creeping forward from `pose` (1 cm a
/// frame), fused into a blind map.
fn mapped(terrain: &Terrain, pose: Pose, frames: usize) -> ElevationMap {
    let cam = camera();
    let mut rng = StdRng::seed_from_u64(3);
    let mut map = ElevationMap::new(terrain.bounds(), 0.05, MapParams::default());
    for f in 0..frames {
        let pose = Pose {
            x: pose.x + 0.01 * f as f64 * pose.yaw.cos(),
            y: pose.y + 0.01 * f as f64 * pose.yaw.sin(),
            ..pose
        };
        let frame = render(
            terrain,
            &cam,
            pose,
            f as f64 * 0.1,
            depth_noise(&cam, &mut rng),
        );
        map.integrate(&frame.rays(pose, cam.noise_per_m2, 1), f as f64 * 0.1, 1);
    }
    map
}

fn at(x: f64, y: f64, yaw: f64) -> Pose {
    Pose {
        x,
        y,
        yaw,
        ..Pose::default()
    }
}

/// Known cells' errors against the terrain's true height where `keep` says.
fn errors(
    map: &ElevationMap,
    truth: impl Fn(f64, f64) -> f64,
    keep: impl Fn(f64, f64) -> bool,
) -> Vec<f64> {
    let [nx, ny] = map.size();
    let mut out = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let [x, y] = map.center(i, j);
            if let Cell::Known { height, .. } = map.cell(i, j) {
                if keep(x, y) {
                    out.push((height - truth(x, y)).abs());
                }
            }
        }
    }
    out
}

#[test]
fn a_plane_is_reconstructed_to_within_two_centimetres() {
    let mut t = Terrain::flat("slope", 8.0, 0.05, 0.8);
    // A 5 % incline along x.
    for j in 0..t.ny {
        for i in 0..t.nx {
            t.heights[j * t.nx + i] = 0.05 * i as f64 * t.resolution;
        }
    }
    let map = mapped(&t, at(1.0, 4.0, 0.0), 20);
    let e = errors(&map, |x, _| 0.05 * x, |x, _| x > 1.5);
    let worst = e.iter().cloned().fold(0.0, f64::max);
    assert!(worst < 0.02, "worst {worst:.3} m over {} cells", e.len());
    // Nothing seen behind the camera or beyond its range.
    assert_eq!(map.at(0.2, 4.0), Cell::Unknown);
    assert_eq!(map.at(6.5, 4.0), Cell::Unknown);
}

#[test]
fn a_step_and_a_walls_top_survive_fifty_noisy_frames() {
    let mut t = Terrain::flat("step", 8.0, 0.05, 0.8);
    // A 10 cm step up at x = 2.5 and a 0.4 m wall across at x = 3.5.
    for j in 0..t.ny {
        for i in 0..t.nx {
            if i as f64 * t.resolution >= 2.5 {
                t.heights[j * t.nx + i] = 0.1;
            }
        }
    }
    t.obstacles.push(BoxObstacle {
        center: [3.6, 4.0, 0.3],
        size: [0.2, 2.0, 0.4],
        yaw: 0.0,
    });
    // The camera above the wall's top, as from a rise: a robot standing 0.35 m up.
    let map = mapped(
        &t,
        Pose {
            z: 0.35,
            ..at(1.0, 4.0, 0.0)
        },
        50,
    );
    let step = errors(
        &map,
        |x, _| if x >= 2.5 { 0.1 } else { 0.0 },
        |x, y| (y - 4.0).abs() < 0.8 && ((1.6..2.4).contains(&x) || (2.6..3.4).contains(&x)),
    );
    let worst = step.iter().cloned().fold(0.0, f64::max);
    assert!(
        step.len() > 300 && worst < 0.02,
        "step: worst {worst:.3} over {}",
        step.len()
    );
    // The wall's top (0.5 m: 0.1 step + 0.4 wall): the highest cell of each row across it
    // (a 64 x 48 image's rays are 4 cm apart at the wall: a grazing top falls between them,
    // its face does not), never averaged with the face below.
    let mut rows = 0;
    for j in 0..32 {
        let y = 3.225 + 0.05 * j as f64;
        let top = (0..8)
            .filter_map(|k| match map.at(3.4 + 0.05 * k as f64, y) {
                Cell::Known { height, .. } => Some(height),
                _ => None,
            })
            .fold(f64::NEG_INFINITY, f64::max);
        assert!((top - 0.5).abs() < 0.03, "row y {y:.2}: top {top:.3}");
        rows += 1;
    }
    assert_eq!(rows, 32);
    // Behind the wall is in its shadow: not seen.
    assert!(!matches!(map.at(3.9, 4.0), Cell::Known { .. }));
}

#[test]
fn the_local_world_has_the_wall_as_an_obstacle_and_the_unseen_as_unknown() {
    let mut t = Terrain::flat("wall", 10.0, 0.05, 0.8);
    t.obstacles.push(BoxObstacle {
        center: [3.6, 5.0, 0.2],
        size: [0.2, 2.0, 0.4],
        yaw: 0.0,
    });
    let map = mapped(&t, at(1.0, 5.0, 0.0), 10);
    let lm = local(&map, [1.0, 5.0], &t, false, 0.0, &LocalParams::default()).unwrap();
    // Along the wall's near face (x = 3.5), every 10 cm a box stands on it, as tall as the
    // camera (0.4 m up) sees it.
    for k in 0..13 {
        let y = 4.4 + 0.1 * k as f64;
        let on_face = |o: &&BoxObstacle| {
            let [cx, cy, cz] = o.center;
            let [sx, sy, sz] = o.size;
            (cy - y).abs() <= sy / 2.0 + 1e-9
                && cx - sx / 2.0 < 3.55
                && cx + sx / 2.0 > 3.45
                && cz + sz / 2.0 > 0.25
        };
        assert!(
            lm.terrain.obstacles.iter().any(|o| on_face(&o)),
            "no box at y {y:.1}"
        );
    }
    assert!(lm.known.known_at(2.5, 5.0), "seen ahead");
    assert!(!lm.known.known_at(0.5, 5.0), "behind the camera");
    assert!(
        !lm.known.known_at(4.2, 5.0),
        "behind the wall: {:?}",
        map.at(4.2, 5.0)
    );
    // A prediction's world: its ground on a 10 cm grid, the known mask at the map's 5 cm,
    // over the same crop (x from the map's edge to 4 m ahead).
    assert!((lm.terrain.resolution - 0.1).abs() < 1e-9 && lm.known.res == 0.05);
    assert_eq!((lm.terrain.nx, lm.known.nx), (51, 101));
}

#[test]
fn a_ditch_whose_floor_is_unseen_is_a_known_drop() {
    let mut t = Terrain::flat("ditch", 10.0, 0.05, 0.8);
    // 1 m wide, 0.4 m deep across x in [3, 4].
    for j in 0..t.ny {
        for i in 0..t.nx {
            let x = i as f64 * t.resolution;
            if (3.0..=4.0).contains(&x) {
                t.heights[j * t.nx + i] = -0.4;
            }
        }
    }
    let map = mapped(&t, at(1.0, 5.0, 0.0), 5);
    // Rays graze the near lip and land on the far wall: the floor near the lip is unseen.
    assert!(
        matches!(map.at(3.7, 5.0), Cell::Drop(b) if b < -0.1),
        "{:?}",
        map.at(3.7, 5.0)
    );
    let lm = local(&map, [1.0, 5.0], &t, false, 0.0, &LocalParams::default()).unwrap();
    assert!(lm.known.known_at(3.7, 5.0), "a drop is known ground");
    assert!(lm.terrain.height_at(3.7, 5.0) < -0.5);
    // Just past the lip the rays pass too close over the floor to tell: unknown.
    assert!(!lm.known.known_at(3.1, 5.0));
    assert!(lm.terrain.height_at(2.5, 5.0).abs() < 0.02);
}

/// Pressed against a wall, the camera returns nothing (the wall is nearer than its minimum
/// range) instead of seeing the ground behind it; the image is not usable, and its empty
/// pixels carve no free space through the wall. Half a metre back it sees the wall.
#[test]
fn a_camera_pressed_against_a_wall_is_blind_not_clear() {
    let mut t = Terrain::flat("wall", 10.0, 0.05, 0.8);
    t.obstacles.push(BoxObstacle {
        center: [3.6, 5.0, 0.3],
        size: [0.2, 3.0, 0.6],
        yaw: 0.0,
    });
    let cam = camera();
    let open = render(&t, &cam, at(1.0, 5.0, 0.0), 0.0, |_| 0.0);
    assert!(
        open.usable() && open.returns_share() > 0.7,
        "{}",
        open.returns_share()
    );
    // The camera 0.1 m ahead of the centre: 15 cm from the wall's face at x 3.25.
    let pinned = render(&t, &cam, at(3.25, 5.0, 0.0), 0.0, |_| 0.0);
    assert!(
        !pinned.usable() && pinned.returns_share() < 0.1,
        "pinned: {:.2} of the pixels returned",
        pinned.returns_share()
    );
    let rays = pinned.rays(at(3.25, 5.0, 0.0), cam.noise_per_m2, 1);
    assert!(rays.iter().all(|r| r.hit), "no misses from a blind image");
    assert!(
        rays.iter().all(|r| r.to[0] < 3.5 + 1e-6),
        "nothing seen behind the wall"
    );
    let near = render(&t, &cam, at(2.7, 5.0, 0.0), 0.0, |_| 0.0);
    let on_wall = near
        .rays(at(2.7, 5.0, 0.0), cam.noise_per_m2, 1)
        .iter()
        .filter(|r| r.hit && (r.to[0] - 3.5).abs() < 0.01)
        .count();
    assert!(
        near.usable() && on_wall > 100,
        "{on_wall} returns on the wall's face"
    );
}

#[test]
fn a_robot_ws_depth_frame_round_trips_and_bad_ones_are_refused() {
    let t = Terrain::flat("flat", 6.0, 0.05, 0.8);
    let f = render(&t, &camera(), at(1.0, 3.0, 0.2), 4.5, |_| 0.0);
    assert!(f.depth_mm.iter().filter(|&&d| d > 0).count() > 1000);
    let bytes = f.encode();
    assert_eq!(bytes.len(), depth::HEADER + 2 * 64 * 48);
    let back = DepthFrame::decode(&bytes).unwrap();
    assert_eq!(back.depth_mm, f.depth_mm);
    assert_eq!((back.width, back.height, back.t), (64, 48, 4.5));
    assert!((back.intrinsics[0] - f.intrinsics[0]).abs() < 1e-3);
    assert!((back.robot_pose.unwrap().yaw - 0.2).abs() < 1e-6);
    assert!(matches!(
        DepthFrame::decode(b"nope"),
        Err(depth::FrameError::Magic)
    ));
    assert!(matches!(
        DepthFrame::decode(&bytes[..bytes.len() - 1]),
        Err(depth::FrameError::Length { .. })
    ));
    let mut bad = bytes.clone();
    bad[16..20].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(matches!(
        DepthFrame::decode(&bad),
        Err(depth::FrameError::Field(_))
    ));
}

#[test]
fn a_ray_through_a_cell_lowers_it_and_tiles_report_what_changed() {
    let mut map = ElevationMap::new([0.0, 0.0, 4.0, 4.0], 0.05, MapParams::default());
    // A ghost: something stood at (2, 2) 0.5 m tall.
    let hit = |x: f64, z: f64| Ray {
        from: [0.0, 2.0, 0.4],
        to: [x, 2.0, z],
        hit: true,
        sigma_m: 0.005,
    };
    map.integrate(&[hit(2.0, 0.5)], 0.0, 1);
    assert!(matches!(map.at(2.0, 2.0), Cell::Known { height, .. } if (height - 0.5).abs() < 1e-3));
    let changed = map.take_changed();
    // The hit's cell (40, 40) is in tile (1, 1); the ray's path crosses tile (0, 1).
    assert_eq!(changed, vec![(0, 1), (1, 1)]);
    assert!(map.take_changed().is_empty());
    // It went: a ray now passes through it at 0.2 m to the ground beyond.
    map.integrate(&[hit(4.0, 0.0)], 1.0, 1);
    assert!(matches!(map.at(2.0, 2.0), Cell::Known { height, .. } if height < 0.25));
    let (first, size, mm) = map.tile_mm(1, 1);
    assert_eq!((first, size), ([32, 32], [32, 32]));
    assert_eq!(
        mm[(40 - 32) * 32 + (40 - 32)],
        (map_height(&map, 2.0, 2.0) * 1000.0).round() as i16
    );
    assert_eq!(mm[0], TILE_UNKNOWN);
}

fn map_height(map: &ElevationMap, x: f64, y: f64) -> f64 {
    match map.at(x, y) {
        Cell::Known { height, .. } => height,
        _ => f64::NAN,
    }
}

#[test]
fn a_map_that_follows_the_robot_keeps_the_heights_it_shares_and_stays_its_size() {
    let mut m = ElevationMap::new([0.0, 0.0, 16.0, 16.0], 0.05, MapParams::default());
    let size = m.size();
    let square = |x: f64, y: f64| {
        [
            (x + 0.2, y + 0.2),
            (x - 0.2, y + 0.2),
            (x - 0.2, y - 0.2),
            (x + 0.2, y - 0.2),
        ]
    };
    m.stand(&square(9.0, 8.0), 0.3, 1.0);
    m.take_changed();
    // Well inside: the map stays.
    assert!(!m.recentre([8.0, 8.0]));
    assert!(!m.recentre([11.9, 4.1]));
    // Near the +x edge: it moves by whole tiles to put the robot mid-map.
    assert!(m.recentre([15.0, 8.0]));
    let o = m.origin();
    let tile_m = TILE as f64 * 0.05;
    assert!(
        (o[0] / tile_m - (o[0] / tile_m).round()).abs() < 1e-9,
        "{o:?}"
    );
    assert!(o[0] > 5.0 && o[1] == 0.0, "{o:?}");
    assert!(
        (o[0] + 8.0 - 15.0).abs() <= tile_m,
        "the robot mid-map: {o:?}"
    );
    assert_eq!(m.size(), size, "the same cells, however far it goes");
    assert_eq!(m.moves, 1);
    // The ground stood on is still there, where it was in the world.
    match m.at(9.0, 8.0) {
        Cell::Known { height, .. } => assert!((height - 0.3).abs() < 1e-6),
        c => panic!("the stood-on cell was lost: {c:?}"),
    }
    // Its tile is changed: a client redraws it from the new origin.
    let changed = m.take_changed();
    assert!(!changed.is_empty());
    assert!(changed.iter().all(|&(ti, tj)| m.tile_has_data(ti, tj)));
    // 5 km away: everything forgotten, the robot mid-map, the map still its size.
    assert!(m.recentre([5000.0, -3000.0]));
    assert_eq!(m.known_cells(), 0);
    let o = m.origin();
    assert!(
        (o[0] + 8.0 - 5000.0).abs() <= tile_m && (o[1] + 8.0 + 3000.0).abs() <= tile_m,
        "{o:?}"
    );
    assert!(m.index(5000.0, -3000.0).is_some());
    assert!(!m.recentre([f64::NAN, 0.0]));
}

/// 500 m of driving (a square spiral out, 10 cm steps, the ground under the robot marked
/// at each): the map that follows the robot moves about every 10 m, keeps the last
/// stretch of the drive, and takes the same memory at the end as at the start (13 MB).
#[test]
fn five_hundred_metres_of_driving_take_the_memory_of_the_first() {
    let mut m = ElevationMap::new([-20.0, -20.0, 20.0, 20.0], 0.05, MapParams::default());
    let bytes = m.memory_bytes();
    assert!(bytes < 14_000_000, "{bytes} bytes");
    let (mut x, mut y, mut heading) = (0.0f64, 0.0f64, 0.0f64);
    let mut leg = 30.0;
    let mut driven = 0.0f64;
    let mut on_leg = 0.0;
    let mut trail = Vec::new();
    while driven < 500.0 {
        x += 0.1 * heading.cos();
        y += 0.1 * heading.sin();
        driven += 0.1;
        on_leg += 0.1;
        if on_leg >= leg {
            heading += std::f64::consts::FRAC_PI_2;
            on_leg = 0.0;
            leg += 20.0;
        }
        m.recentre([x, y]);
        let corners = crate::geom::PlanarPose { x, y, yaw: heading }.rectangle([0.3, 0.2]);
        m.stand(&corners, 0.01 * driven.sin(), driven);
        trail.push((x, y));
    }
    assert_eq!(m.memory_bytes(), bytes, "the same memory after 500 m");
    assert!(m.moves >= 15, "it followed the robot: {} moves", m.moves);
    // The last 5 m driven are still mapped; the start, far behind, is forgotten.
    for &(px, py) in trail.iter().rev().take(50) {
        assert!(
            matches!(m.at(px, py), Cell::Known { .. }),
            "({px:.1}, {py:.1}) forgotten"
        );
    }
    assert!(m.index(0.0, 0.0).is_none() || !matches!(m.at(0.0, 0.0), Cell::Known { .. }));
    eprintln!(
        "500 m: {} moves, {:.1} MB throughout, robot at ({x:.0}, {y:.0})",
        m.moves,
        bytes as f64 / 1e6
    );
}
