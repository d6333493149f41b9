//! Terrains generated for variety, the kinds the seed collected its network's data on
//! (Fig. 4.10): rolling hills and valleys, walls at angles, platform edges, ramps, bumps.
//! One seed, one terrain: the same seed always gives the same ground.

use super::{builtin_materials, value_noise, BoxObstacle, Terrain};
use rand::{Rng, SeedableRng};

/// The kind of feature a generated terrain is mostly made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feature {
    Hills,
    Walls,
    Platforms,
    Ramps,
    Bumps,
}

impl Feature {
    pub const ALL: [Feature; 5] = [
        Feature::Hills,
        Feature::Walls,
        Feature::Platforms,
        Feature::Ramps,
        Feature::Bumps,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Feature::Hills => "hills",
            Feature::Walls => "walls",
            Feature::Platforms => "platforms",
            Feature::Ramps => "ramps",
            Feature::Bumps => "bumps",
        }
    }
}

/// Side of a generated terrain (m) and its grid spacing (m).
pub const SIZE_M: f64 = 10.0;
pub const RESOLUTION_M: f64 = 0.05;

/// A 10 x 10 m terrain mostly of `feature` (with a little of the others), drawn by `seed`:
/// named `gen-<feature>-<seed>`.
pub fn generate(feature: Feature, seed: u64) -> Terrain {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9) ^ 0x7E55);
    let mut t = Terrain::flat(
        &format!("gen-{}-{seed}", feature.as_str()),
        SIZE_M,
        RESOLUTION_M,
        rng.random_range(0.45..0.9),
    );
    t.materials = builtin_materials();
    let main = |f: Feature| if f == feature { 1.0 } else { 0.25 };
    // Hills and valleys: two octaves of value noise.
    let amp = main(Feature::Hills) * rng.random_range(0.15..0.7);
    let scale = rng.random_range(0.25..0.6);
    let noise = rng.random::<u32>();
    // Bumps: round humps.
    let bumps: Vec<[f64; 4]> = (0..(main(Feature::Bumps) * rng.random_range(10.0..40.0)) as usize)
        .map(|_| {
            [
                rng.random_range(0.0..SIZE_M),
                rng.random_range(0.0..SIZE_M),
                rng.random_range(0.03..0.2),
                rng.random_range(0.1..0.35),
            ]
        })
        .collect();
    // Platforms: raised rectangles with sheer edges; ramps: rectangles rising along their
    // own x at an angle, up to a platform's height.
    let rect = |rng: &mut rand::rngs::StdRng, lo: f64, hi: f64| {
        [
            rng.random_range(1.0..SIZE_M - 1.0),
            rng.random_range(1.0..SIZE_M - 1.0),
            rng.random_range(lo..hi),
            rng.random_range(lo..hi),
            rng.random_range(0.0..std::f64::consts::PI),
        ]
    };
    let platforms: Vec<([f64; 5], f64)> = (0..(main(Feature::Platforms)
        * rng.random_range(2.0..5.0)) as usize)
        .map(|_| (rect(&mut rng, 1.0, 3.0), rng.random_range(0.06..0.5)))
        .collect();
    let ramps: Vec<([f64; 5], f64)> = (0..(main(Feature::Ramps) * rng.random_range(2.0..4.0))
        as usize)
        .map(|_| {
            (
                rect(&mut rng, 1.0, 2.5),
                rng.random_range(8f64..45.0).to_radians(),
            )
        })
        .collect();
    let local = |r: &[f64; 5], x: f64, y: f64| {
        let (s, c) = r[4].sin_cos();
        let (dx, dy) = (x - r[0], y - r[1]);
        (c * dx + s * dy, -s * dx + c * dy)
    };
    for j in 0..t.ny {
        for i in 0..t.nx {
            let (x, y) = (i as f64 * RESOLUTION_M, j as f64 * RESOLUTION_M);
            let mut z = amp
                * (value_noise(scale * x, scale * y, noise)
                    + 0.3 * value_noise(3.0 * scale * x, 3.0 * scale * y, noise ^ 0x55));
            z += 0.01 * value_noise(4.0 * x, 4.0 * y, noise ^ 0xAA);
            for b in &bumps {
                let r2 = ((x - b[0]).powi(2) + (y - b[1]).powi(2)) / (b[3] * b[3]);
                if r2 < 1.0 {
                    z += b[2] * (1.0 - r2).sqrt();
                }
            }
            let mut raise: f64 = 0.0;
            for (r, h) in &platforms {
                let (u, v) = local(r, x, y);
                if u.abs() <= r[2] / 2.0 && v.abs() <= r[3] / 2.0 {
                    raise = raise.max(*h);
                }
            }
            for (r, a) in &ramps {
                let (u, v) = local(r, x, y);
                if u.abs() <= r[2] / 2.0 && v.abs() <= r[3] / 2.0 {
                    raise = raise.max((u + r[2] / 2.0) * a.tan());
                }
            }
            t.heights[j * t.nx + i] = z + raise;
        }
    }
    // Walls at angles, sunk 5 cm into the ground under their centre.
    for _ in 0..(main(Feature::Walls) * rng.random_range(3.0..8.0)) as usize {
        let (x, y) = (
            rng.random_range(0.5..SIZE_M - 0.5),
            rng.random_range(0.5..SIZE_M - 0.5),
        );
        let h = rng.random_range(0.15..0.8);
        t.obstacles.push(BoxObstacle {
            center: [x, y, t.height_at(x, y) + h / 2.0 - 0.05],
            size: [rng.random_range(0.8..3.0), rng.random_range(0.08..0.25), h],
            yaw: rng.random_range(0.0..std::f64::consts::PI),
        });
    }
    t
}

/// `count` generated terrains cycling through the features, their seeds drawn from `seed`.
pub fn generate_set(count: usize, seed: u64) -> Vec<Terrain> {
    (0..count)
        .map(|k| {
            generate(
                Feature::ALL[k % Feature::ALL.len()],
                seed.wrapping_mul(1000).wrapping_add(k as u64),
            )
        })
        .collect()
}
