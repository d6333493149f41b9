//! Depth images: the frames a robot's depth camera sends, their binary format on robot-ws,
//! the rays they stand for in the map frame, and the ray caster that renders them for the
//! embedded simulated robot against the true terrain and obstacles.
//!
//! Camera frame: x forward along the optical axis, y left, z up (the robot's convention);
//! pixel (u, v) counts right and down from the top-left corner; a pixel's value is its
//! depth along the optical axis, so the point is `depth * (1, -(u - cx)/fx, -(v - cy)/fy)`.

use super::Ray;
use crate::geom::Pose;
use crate::robot::DepthCamera;
use crate::terrain::{BoxObstacle, Terrain};
use nalgebra::{Rotation3, Vector3};

/// One depth image.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthFrame {
    /// Robot clock when it was taken (s).
    pub t: f64,
    pub width: u32,
    pub height: u32,
    /// `[fx, fy, cx, cy]` (pixels).
    pub intrinsics: [f64; 4],
    /// Nearest and farthest depth the camera measures (m).
    pub range_m: [f64; 2],
    /// The camera's pose in the robot's body frame `[x, y, z, roll, pitch, yaw]`.
    pub mount: [f64; 6],
    /// The robot's pose when the image was taken, if the robot knows it; else the server
    /// uses the pose it last heard.
    pub robot_pose: Option<Pose>,
    /// Depth per pixel (mm), row-major from the top-left; 0 where nothing was returned
    /// within range.
    pub depth_mm: Vec<u16>,
}

/// A robot-ws depth frame that cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    #[error("a depth frame starts with the 4 bytes \"TSD1\"")]
    Magic,
    #[error("a depth frame has an {HEADER}-byte header and 2 bytes a pixel: {got} bytes for {width} x {height} pixels (expected {expected})")]
    Length {
        got: usize,
        width: u32,
        height: u32,
        expected: usize,
    },
    #[error("depth frame field {0} is not a finite number in range")]
    Field(&'static str),
}

/// Bytes before the pixels.
pub const HEADER: usize = 88;
const MAGIC: &[u8; 4] = b"TSD1";

/// The share of an image's pixels that must return a depth for the image to be usable: a
/// camera pressed against a wall, or blinded, returns almost nothing, and an image of
/// nothing says neither "clear" nor "free space" (open ground returns 75 to 90 %).
pub const USABLE_RETURNS: f64 = 0.25;

fn rot(rpy: [f64; 3]) -> Rotation3<f64> {
    Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2])
}

impl DepthFrame {
    /// The share of pixels that returned a depth (0..1).
    pub fn returns_share(&self) -> f64 {
        let n = self.depth_mm.iter().filter(|&&mm| mm > 0).count();
        n as f64 / self.depth_mm.len().max(1) as f64
    }

    /// Enough of the image returned a depth to judge the ground by it ([`USABLE_RETURNS`]).
    pub fn usable(&self) -> bool {
        self.returns_share() >= USABLE_RETURNS
    }

    /// The camera's origin and orientation in the map frame, for a robot at `pose`.
    pub fn camera_in_world(&self, pose: Pose) -> (Vector3<f64>, Rotation3<f64>) {
        camera_in_world(&self.mount, pose)
    }

    /// The rays of this image in the map frame for a robot at `pose` (the frame's own pose
    /// if it has one): returns at their depth, the others to the camera's range as misses.
    /// `noise_per_m2` is the camera's depth noise (sigma = k * depth^2). `stride` keeps
    /// every stride-th pixel along each axis. An image that is not [`usable`](Self::usable)
    /// gives its returns only: a blinded camera's empty pixels are no evidence of free space
    /// (pressed against a wall they would carve the wall away).
    pub fn rays(&self, pose: Pose, noise_per_m2: f64, stride: usize) -> Vec<Ray> {
        let misses = self.usable();
        let pose = self.robot_pose.unwrap_or(pose);
        let (o, r) = self.camera_in_world(pose);
        let [fx, fy, cx, cy] = self.intrinsics;
        let stride = stride.max(1);
        let mut out = Vec::with_capacity(self.depth_mm.len() / (stride * stride) + 1);
        for v in (0..self.height as usize).step_by(stride) {
            for u in (0..self.width as usize).step_by(stride) {
                let mm = self.depth_mm[v * self.width as usize + u];
                if mm == 0 && !misses {
                    continue;
                }
                let dir = r * Vector3::new(1.0, -(u as f64 - cx) / fx, -(v as f64 - cy) / fy);
                let (d, hit) = if mm == 0 {
                    (self.range_m[1], false)
                } else {
                    (mm as f64 / 1000.0, true)
                };
                let p = o + dir * d;
                out.push(Ray {
                    from: [o.x, o.y, o.z],
                    to: [p.x, p.y, p.z],
                    hit,
                    sigma_m: noise_per_m2 * d * d,
                });
            }
        }
        out
    }

    /// The robot-ws binary form: [`HEADER`] bytes (little-endian: `"TSD1"`, u16 width,
    /// u16 height, f64 t, f32 fx fy cx cy, f32 min and max range, f32 mount x y z roll pitch
    /// yaw, f32 robot pose x y z roll pitch yaw or NaN), then u16 depth in mm per pixel.
    pub fn encode(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(HEADER + 2 * self.depth_mm.len());
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&(self.width as u16).to_le_bytes());
        b.extend_from_slice(&(self.height as u16).to_le_bytes());
        b.extend_from_slice(&self.t.to_le_bytes());
        let pose = self
            .robot_pose
            .map_or([f64::NAN; 6], |p| [p.x, p.y, p.z, p.roll, p.pitch, p.yaw]);
        let floats = self
            .intrinsics
            .iter()
            .chain(&self.range_m)
            .chain(&self.mount)
            .chain(&pose);
        for &f in floats {
            b.extend_from_slice(&(f as f32).to_le_bytes());
        }
        for d in &self.depth_mm {
            b.extend_from_slice(&d.to_le_bytes());
        }
        b
    }

    /// Reads the robot-ws binary form, checking every field.
    pub fn decode(b: &[u8]) -> Result<DepthFrame, FrameError> {
        if b.len() < 8 || &b[..4] != MAGIC {
            return Err(FrameError::Magic);
        }
        let u16_at = |k: usize| u16::from_le_bytes([b[k], b[k + 1]]);
        let (width, height) = (u16_at(4) as u32, u16_at(6) as u32);
        let expected = HEADER + 2 * (width as usize * height as usize);
        if b.len() != expected || width == 0 || height == 0 {
            return Err(FrameError::Length {
                got: b.len(),
                width,
                height,
                expected,
            });
        }
        let mut t = [0u8; 8];
        t.copy_from_slice(&b[8..16]);
        let t = f64::from_le_bytes(t);
        let f = |n: usize| {
            let k = 16 + 4 * n;
            f32::from_le_bytes([b[k], b[k + 1], b[k + 2], b[k + 3]]) as f64
        };
        let intrinsics = [f(0), f(1), f(2), f(3)];
        let range_m = [f(4), f(5)];
        let mount = [f(6), f(7), f(8), f(9), f(10), f(11)];
        let pose = [f(12), f(13), f(14), f(15), f(16), f(17)];
        if !t.is_finite() {
            return Err(FrameError::Field("t"));
        }
        if !intrinsics[..2].iter().all(|v| v.is_finite() && *v > 0.0)
            || !intrinsics[2..].iter().all(|v| v.is_finite())
        {
            return Err(FrameError::Field("intrinsics"));
        }
        if !(range_m[0].is_finite()
            && range_m[1].is_finite()
            && range_m[0] >= 0.0
            && range_m[1] > range_m[0])
        {
            return Err(FrameError::Field("range"));
        }
        if !mount.iter().all(|v| v.is_finite()) {
            return Err(FrameError::Field("mount"));
        }
        let robot_pose = if pose.iter().all(|v| v.is_nan()) {
            None
        } else if pose.iter().all(|v| v.is_finite()) {
            Some(Pose {
                x: pose[0],
                y: pose[1],
                z: pose[2],
                roll: pose[3],
                pitch: pose[4],
                yaw: pose[5],
            })
        } else {
            return Err(FrameError::Field("robot_pose"));
        };
        let depth_mm = b[HEADER..]
            .chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]))
            .collect();
        Ok(DepthFrame {
            t,
            width,
            height,
            intrinsics,
            range_m,
            mount,
            robot_pose,
            depth_mm,
        })
    }
}

/// The camera's origin and orientation in the map frame for a robot at `pose`.
pub fn camera_in_world(mount: &[f64; 6], pose: Pose) -> (Vector3<f64>, Rotation3<f64>) {
    let body = rot([pose.roll, pose.pitch, pose.yaw]);
    let o =
        Vector3::new(pose.x, pose.y, pose.z) + body * Vector3::new(mount[0], mount[1], mount[2]);
    (o, body * rot([mount[3], mount[4], mount[5]]))
}

/// The camera's depth noise drawn from `rng`: a sample of N(0, (k depth^2)^2) for a depth,
/// what [`render`] adds to each return.
pub fn depth_noise<'a>(
    camera: &DepthCamera,
    rng: &'a mut impl rand::Rng,
) -> impl FnMut(f64) -> f64 + 'a {
    use rand_distr::{Distribution, StandardNormal};
    let k = camera.noise_per_m2;
    move |d| {
        let z: f64 = StandardNormal.sample(rng);
        k * d * d * z
    }
}

/// Renders what `camera` on a robot at `pose` sees of `terrain` (ground and obstacles):
/// true depth plus `noise(depth)` (a sample of the camera's noise at that depth, in m),
/// rounded to the millimetre. Outside the terrain's grid there is no ground.
pub fn render(
    terrain: &Terrain,
    camera: &DepthCamera,
    pose: Pose,
    t: f64,
    mut noise: impl FnMut(f64) -> f64,
) -> DepthFrame {
    let (o, r) = camera_in_world(&camera.mount, pose);
    let intrinsics = camera.intrinsics();
    let [fx, fy, cx, cy] = intrinsics;
    let (lo, hi) = (camera.min_range_m, camera.max_range_m);
    let reach = hi
        * (1.0
            + (camera.hfov_rad / 2.0)
                .tan()
                .hypot((camera.vfov_rad / 2.0).tan()));
    let near: Vec<&BoxObstacle> = terrain
        .obstacles
        .iter()
        .filter(|b| {
            let d = (b.center[0] - o.x).hypot(b.center[1] - o.y);
            d < reach + b.size[0].hypot(b.size[1])
        })
        .collect();
    let b = terrain.bounds();
    let ground = |x: f64, y: f64| {
        (x >= b[0] && x <= b[2] && y >= b[1] && y <= b[3]).then(|| terrain.height_at(x, y))
    };
    let mut depth_mm = Vec::with_capacity((camera.width * camera.height) as usize);
    for v in 0..camera.height {
        for u in 0..camera.width {
            let dir = r * Vector3::new(1.0, -(u as f64 - cx) / fx, -(v as f64 - cy) / fy);
            let mut best = near
                .iter()
                .filter_map(|ob| ray_box(o, dir, ob))
                .fold(f64::INFINITY, f64::min);
            // A surface nearer than the camera's minimum range hides what is behind it and
            // returns nothing itself (as a Kinect's does): the camera does not see through
            // a wall it is pressed against.
            let blinded = best < lo;
            if !blinded {
                if let Some(d) = march(o, dir, lo, best.min(hi), terrain.resolution, &ground) {
                    best = best.min(d);
                }
            }
            let mm = if !blinded && best <= hi {
                let d = (best + noise(best)).clamp(lo, hi);
                (d * 1000.0).round().clamp(1.0, 65_535.0) as u16
            } else {
                0
            };
            depth_mm.push(mm);
        }
    }
    DepthFrame {
        t,
        width: camera.width,
        height: camera.height,
        intrinsics,
        range_m: [lo, hi],
        mount: camera.mount,
        robot_pose: Some(pose),
        depth_mm,
    }
}

/// The first depth in `[lo, hi]` at which the ray `o + d * dir` is below the ground: a
/// march in steps of half a grid cell, refined by bisection.
fn march(
    o: Vector3<f64>,
    dir: Vector3<f64>,
    lo: f64,
    hi: f64,
    res: f64,
    ground: &impl Fn(f64, f64) -> Option<f64>,
) -> Option<f64> {
    let step = res / 2.0 / dir.norm();
    let below = |d: f64| {
        let p = o + dir * d;
        ground(p.x, p.y).map(|g| p.z <= g)
    };
    let mut prev = lo;
    if below(lo) == Some(true) {
        // The ground is nearer than the camera measures: no return.
        return None;
    }
    let mut d = lo;
    while d < hi {
        d = (d + step).min(hi);
        if below(d) == Some(true) {
            let (mut a, mut b) = (prev, d);
            for _ in 0..6 {
                let m = (a + b) / 2.0;
                if below(m) == Some(true) {
                    b = m;
                } else {
                    a = m;
                }
            }
            return Some(b);
        }
        prev = d;
    }
    None
}

/// Where the ray `o + d * dir` (d >= 0) enters the box, if it does.
fn ray_box(o: Vector3<f64>, dir: Vector3<f64>, b: &BoxObstacle) -> Option<f64> {
    let (c, s) = (b.yaw.cos(), b.yaw.sin());
    let rel = o - Vector3::new(b.center[0], b.center[1], b.center[2]);
    // Into the box's frame: rotate by -yaw about z.
    let local = |v: Vector3<f64>| Vector3::new(c * v.x + s * v.y, -s * v.x + c * v.y, v.z);
    let (p, q) = (local(rel), local(dir));
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        let half = b.size[k] / 2.0;
        if q[k].abs() < 1e-12 {
            if p[k].abs() > half {
                return None;
            }
            continue;
        }
        let (a, z) = ((-half - p[k]) / q[k], (half - p[k]) / q[k]);
        t0 = t0.max(a.min(z));
        t1 = t1.min(a.max(z));
        if t0 > t1 {
            return None;
        }
    }
    Some(t0)
}

/// The image in false colour as an RGB PNG: near red through yellow and green to far blue
/// over the camera's range, black where nothing was returned.
pub fn false_colour_png(f: &DepthFrame) -> Result<Vec<u8>, String> {
    const STOPS: [[f64; 3]; 5] = [
        [220.0, 50.0, 32.0],
        [240.0, 200.0, 40.0],
        [90.0, 200.0, 90.0],
        [40.0, 140.0, 220.0],
        [40.0, 40.0, 140.0],
    ];
    let [lo, hi] = f.range_m;
    let mut rgb = Vec::with_capacity(f.depth_mm.len() * 3);
    for &mm in &f.depth_mm {
        if mm == 0 {
            rgb.extend_from_slice(&[0, 0, 0]);
            continue;
        }
        let u = ((mm as f64 / 1000.0 - lo) / (hi - lo).max(1e-6)).clamp(0.0, 1.0) * 4.0;
        let k = (u.floor() as usize).min(3);
        let w = u - k as f64;
        for (a, b) in STOPS[k].iter().zip(&STOPS[k + 1]) {
            rgb.push((a * (1.0 - w) + b * w).round() as u8);
        }
    }
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, f.width, f.height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| e.to_string())?;
    w.write_image_data(&rgb).map_err(|e| e.to_string())?;
    w.finish().map_err(|e| e.to_string())?;
    Ok(out)
}
