//! The simulated robot's colour camera (its rear camera): what a camera on the robot sees
//! of the true terrain, drawn as the dashboard draws its rendered view (`web/camera.js`):
//! one ray per image column over the height grid, nearest ground first, each column filled
//! up to where nearer ground hides what is behind; the ground in its material's colour
//! (the map's palette) shaded by its slope, obstacles raised as grey blocks, haze with
//! distance and the sky above. The camera's pitch and roll shear the picture (the horizon
//! moves and tilts) instead of re-projecting it: close enough for the few degrees a
//! driving robot's camera tilts, and a column of rays costs about a hundredth of a ray per
//! pixel.
//!
//! Pure and synchronous: the caller owns the thread, the rate and the encoding.

use crate::geom::Pose;
use crate::robot::RearCamera;
use crate::terrain::Terrain;
use nalgebra::Vector3;

/// The map's colour per material (`web/map.js` `MATERIAL_COLOURS`), so that the rear
/// camera's ground looks like the front's rendered view.
const MATERIAL_COLOURS: &[(&str, [u8; 3])] = &[
    ("asphalt", [0x4b, 0x4f, 0x55]),
    ("concrete", [0x9a, 0xa0, 0xa6]),
    ("vinyl", [0xc8, 0xad, 0x7f]),
    ("artificial-turf", [0x2f, 0x9e, 0x4f]),
    ("grass-gravel", [0x8f, 0x9b, 0x55]),
    ("gravel", [0xa2, 0x9a, 0x8c]),
    ("mud", [0x7a, 0x56, 0x32]),
    ("tarp", [0x4a, 0x6f, 0xa5]),
];
/// Ground outside every region, and a material the palette does not know.
const GROUND: [u8; 3] = [0x8a, 0x8f, 0x80];
const UNKNOWN_MATERIAL: [u8; 3] = [0x88, 0x88, 0x88];
const BLOCK: [u8; 3] = [70, 74, 80];
const HAZE: [f64; 3] = [150.0, 170.0, 190.0];

/// The terrain as the camera draws it: heights with the obstacles raised, a colour per
/// cell. Made once per terrain (the disaster site's 0.1 m grid takes a few milliseconds).
#[derive(Debug, Clone)]
pub struct Scenery {
    nx: usize,
    ny: usize,
    resolution: f64,
    origin: [f64; 2],
    heights: Vec<f32>,
    colours: Vec<[u8; 3]>,
    blocks: Vec<bool>,
}

impl Scenery {
    pub fn new(terrain: &Terrain) -> Scenery {
        let (nx, ny, r, origin) = (terrain.nx, terrain.ny, terrain.resolution, terrain.origin);
        let mut heights: Vec<f32> = terrain.heights.iter().map(|&h| h as f32).collect();
        let mut colours = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (origin[0] + i as f64 * r, origin[1] + j as f64 * r);
                colours.push(match terrain.region_at(x, y) {
                    None => GROUND,
                    Some(g) => MATERIAL_COLOURS
                        .iter()
                        .find(|(m, _)| *m == g.material)
                        .map_or(UNKNOWN_MATERIAL, |(_, c)| *c),
                });
            }
        }
        let mut blocks = vec![false; nx * ny];
        for o in &terrain.obstacles {
            let (c, s) = (o.yaw.cos(), o.yaw.sin());
            let reach = o.size[0].hypot(o.size[1]) / 2.0;
            let top = (o.center[2] + o.size[2] / 2.0) as f32;
            let cell = |v: f64, o: f64, n: usize| ((v - o) / r).clamp(0.0, (n - 1) as f64);
            let (i0, i1) = (
                cell(o.center[0] - reach, origin[0], nx).floor() as usize,
                cell(o.center[0] + reach, origin[0], nx).ceil() as usize,
            );
            let (j0, j1) = (
                cell(o.center[1] - reach, origin[1], ny).floor() as usize,
                cell(o.center[1] + reach, origin[1], ny).ceil() as usize,
            );
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let dx = origin[0] + i as f64 * r - o.center[0];
                    let dy = origin[1] + j as f64 * r - o.center[1];
                    let (u, v) = (dx * c + dy * s, -dx * s + dy * c);
                    if u.abs() <= o.size[0] / 2.0 && v.abs() <= o.size[1] / 2.0 {
                        let k = j * nx + i;
                        heights[k] = heights[k].max(top);
                        blocks[k] = true;
                    }
                }
            }
        }
        Scenery {
            nx,
            ny,
            resolution: r,
            origin,
            heights,
            colours,
            blocks,
        }
    }

    /// The nearest cell to (x, y), if on the grid.
    fn cell(&self, x: f64, y: f64) -> Option<usize> {
        let i = ((x - self.origin[0]) / self.resolution).round();
        let j = ((y - self.origin[1]) / self.resolution).round();
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.nx && (j as usize) < self.ny)
            .then(|| j as usize * self.nx + i as usize)
    }

    /// What `camera` on a robot at `pose` sees: RGB, 3 bytes a pixel, row-major from the
    /// top-left, as the camera takes it (not mirrored).
    pub fn render(&self, camera: &RearCamera, pose: Pose) -> Vec<u8> {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut rgb = vec![0u8; w * h * 3];
        let (o, rot) = super::depth::camera_in_world(&camera.mount, pose);
        let ahead = rot * Vector3::x();
        let left = rot * Vector3::y();
        let up = rot * Vector3::z();
        let yaw = ahead.y.atan2(ahead.x);
        // Positive pitch looks down (REP 103): the horizon moves up the picture.
        let pitch = (-ahead.z).clamp(-1.0, 1.0).asin();
        // Positive roll lifts the camera's left: the horizon drops on the picture's left.
        let roll = left.z.atan2(up.z);
        let focal = w as f64 / 2.0 / (camera.hfov_rad / 2.0).tan();
        let horizon = h as f64 / 2.0 - pitch.tan() * focal;
        let far = camera.max_range_m;
        let r = self.resolution;
        let mut put = |x: usize, y: usize, c: [f64; 3]| {
            let p = (y * w + x) * 3;
            for n in 0..3 {
                rgb[p + n] = c[n].round().clamp(0.0, 255.0) as u8;
            }
        };
        for col in 0..w {
            let off = (w as f64 / 2.0 - (col as f64 + 0.5)) / focal;
            let a = yaw + off.atan();
            let (dx, dy) = (a.cos(), a.sin());
            // Distance along the ray to depth along the optical axis.
            let cos_off = off.atan().cos();
            let tilt = horizon - roll.tan() * (col as f64 + 0.5 - w as f64 / 2.0);
            // Rows below `ybuf` are drawn: nearer ground hides what is behind it.
            let mut ybuf = h as f64;
            let mut s = 0.1;
            let mut ds = r * 0.5;
            while s < far && ybuf > 0.0 {
                let (x, y) = (o.x + dx * s, o.y + dy * s);
                let Some(k) = self.cell(x, y) else { break };
                let ground = self.heights[k] as f64;
                let sy = ((o.z - ground) / (s * cos_off) * focal + tilt).floor();
                if sy < ybuf {
                    // Lit from the upper left by the slope along x; blocks flat grey.
                    let slope = self
                        .cell(x + r, y)
                        .map_or(0.0, |kx| (self.heights[kx] as f64 - ground) / r);
                    let light = if self.blocks[k] {
                        0.55
                    } else {
                        (1.0 - slope * 2.0).clamp(0.5, 1.3)
                    };
                    let base = if self.blocks[k] {
                        BLOCK
                    } else {
                        self.colours[k]
                    };
                    let fog = (s / far).min(1.0);
                    let c = [0, 1, 2].map(|n| base[n] as f64 * light * (1.0 - fog) + HAZE[n] * fog);
                    for row in sy.max(0.0) as usize..ybuf as usize {
                        put(col, row, c);
                    }
                    ybuf = sy.max(0.0);
                }
                s += ds;
                ds *= 1.015;
            }
            // Sky above what the ground hides.
            for row in 0..ybuf as usize {
                let f = (row as f64 / tilt.max(1.0)).clamp(0.0, 1.0);
                put(
                    col,
                    row,
                    [95.0 + 60.0 * f, 130.0 + 45.0 * f, 175.0 + 20.0 * f],
                );
            }
        }
        rgb
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::terrain::BoxObstacle;

    fn mean(
        rgb: &[u8],
        w: usize,
        rows: std::ops::Range<usize>,
        cols: std::ops::Range<usize>,
    ) -> [f64; 3] {
        let mut sum = [0.0; 3];
        let mut n = 0.0;
        for y in rows {
            for x in cols.clone() {
                for c in 0..3 {
                    sum[c] += rgb[(y * w + x) * 3 + c] as f64;
                }
                n += 1.0;
            }
        }
        sum.map(|s| s / n)
    }

    #[test]
    fn the_rear_camera_sees_the_ground_behind_the_robot_and_sky_above() {
        let t = Terrain::flat("flat", 20.0, 0.1, 0.8);
        let scenery = Scenery::new(&t);
        let cam = RearCamera::default();
        let pose = Pose {
            x: 10.0,
            y: 10.0,
            ..Pose::default()
        };
        let rgb = scenery.render(&cam, pose);
        let (w, h) = (cam.width as usize, cam.height as usize);
        assert_eq!(rgb.len(), w * h * 3);
        // Looking 15 degrees down: ground in the bottom rows, sky (blue above red) on top.
        let top = mean(&rgb, w, 0..4, 0..w);
        let bottom = mean(&rgb, w, h - 4..h, 0..w);
        assert!(top[2] > top[0] + 40.0, "sky on top: {top:?}");
        assert!(
            (bottom[0] - GROUND[0] as f64).abs() < 30.0,
            "ground below: {bottom:?}"
        );
    }

    #[test]
    fn a_wall_behind_the_robot_shows_in_the_rear_camera_and_not_ahead_of_it() {
        let mut t = Terrain::flat("wall", 20.0, 0.1, 0.8);
        let wall = BoxObstacle {
            center: [8.5, 10.0, 0.5],
            size: [0.3, 6.0, 1.0],
            yaw: 0.0,
        };
        t.obstacles.push(wall);
        let scenery = Scenery::new(&t);
        let cam = RearCamera::default();
        let (w, h) = (cam.width as usize, cam.height as usize);
        let middle = |heading: f64| {
            let pose = Pose {
                x: 10.0,
                y: 10.0,
                yaw: heading,
                ..Pose::default()
            };
            mean(
                &scenery.render(&cam, pose),
                w,
                h / 3..h / 2,
                w / 3..2 * w / 3,
            )
        };
        // Facing +x, the wall 1.5 m behind fills the middle of the picture, grey; facing
        // -x it is ahead, and the rear camera sees open ground and sky.
        let behind = middle(0.0);
        let ahead = middle(std::f64::consts::PI);
        let grey = |c: [f64; 3]| (c[0] - c[2]).abs() < 15.0 && c[0] < 110.0;
        assert!(grey(behind), "the wall: {behind:?}");
        assert!(!grey(ahead), "no wall: {ahead:?}");
    }
}
