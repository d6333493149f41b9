//! What a robot's depth sensing sends, whatever the link: a depth image (robot-ws, the
//! embedded robot), a point cloud (ROS `sensor_msgs/PointCloud2`), or the robot's own
//! elevation map (ROS `grid_map_msgs/GridMap`), which replaces our fusion where it has cells.

use super::depth::{camera_in_world, DepthFrame};
use super::{ElevationMap, Ray};
use crate::geom::Pose;
use nalgebra::{Rotation3, Vector3};

/// The frame a point cloud is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CloudFrame {
    /// The map frame (ROS `map`, `odom`, `world`).
    World,
    /// The robot's body frame (ROS `base_link`): placed by the robot's pose.
    Body,
}

/// Points from a depth sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud {
    pub t: f64,
    pub frame: CloudFrame,
    pub points: Vec<[f32; 3]>,
}

/// A patch of a robot's own elevation map: heights (NaN: no data), row-major along +x,
/// rows along +y from the cell centred at `origin`.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPatch {
    pub t: f64,
    pub origin: [f64; 2],
    pub resolution: f64,
    pub nx: usize,
    pub ny: usize,
    pub heights: Vec<f32>,
}

/// One observation of the ground.
#[derive(Debug, Clone, PartialEq)]
pub enum Scan {
    Depth(DepthFrame),
    Cloud(PointCloud),
    Grid(GridPatch),
}

/// How a scan is fused: the depth camera's `mount` in the robot's frame (where a point
/// cloud's rays start) and its noise, at most `max_rays` rays (larger scans are subsampled),
/// at most `max_carved` of them walked as upper bounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fusing {
    pub mount: [f64; 6],
    pub noise_per_m2: f64,
    pub max_rays: usize,
    pub max_carved: usize,
}

impl Fusing {
    /// With `camera`'s mount and noise.
    pub fn of(camera: &crate::robot::DepthCamera, max_rays: usize, max_carved: usize) -> Self {
        Fusing {
            mount: camera.mount,
            noise_per_m2: camera.noise_per_m2,
            max_rays,
            max_carved,
        }
    }
}

impl Scan {
    /// The robot pose the scan was taken from, if it carries one.
    pub fn robot_pose(&self) -> Option<Pose> {
        match self {
            Scan::Depth(f) => f.robot_pose,
            _ => None,
        }
    }

    /// Fuses the scan into `map` at time `t` for a robot at `pose`, as `how` says. Returns
    /// how many rays (or grid cells) it used.
    pub fn fuse_into(&self, map: &mut ElevationMap, pose: Pose, t: f64, how: &Fusing) -> usize {
        let Fusing {
            mount,
            noise_per_m2,
            max_rays,
            max_carved,
        } = *how;
        let mount = &mount;
        let rays = match self {
            Scan::Depth(f) => {
                let stride = ((f.depth_mm.len() as f64 / max_rays.max(1) as f64)
                    .sqrt()
                    .ceil() as usize)
                    .max(1);
                f.rays(pose, noise_per_m2, stride)
            }
            Scan::Cloud(c) => cloud_rays(c, pose, mount, noise_per_m2, max_rays),
            Scan::Grid(g) => return map.overwrite(g, t),
        };
        let carve_every = rays.len().div_ceil(max_carved.max(1)).max(1);
        map.integrate(&rays, t, carve_every);
        rays.len()
    }
}

/// A point cloud's points as rays from the sensor (the depth camera's mount on a robot at
/// `pose`) in the map frame.
fn cloud_rays(
    c: &PointCloud,
    pose: Pose,
    mount: &[f64; 6],
    noise_per_m2: f64,
    max_rays: usize,
) -> Vec<Ray> {
    let (o, _) = camera_in_world(mount, pose);
    let body = Rotation3::from_euler_angles(pose.roll, pose.pitch, pose.yaw);
    let at = Vector3::new(pose.x, pose.y, pose.z);
    let stride = c.points.len().div_ceil(max_rays.max(1)).max(1);
    c.points
        .iter()
        .step_by(stride)
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .map(|p| {
            let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let w = match c.frame {
                CloudFrame::World => v,
                CloudFrame::Body => at + body * v,
            };
            let d = (w - o).norm();
            Ray {
                from: [o.x, o.y, o.z],
                to: [w.x, w.y, w.z],
                hit: true,
                sigma_m: noise_per_m2 * d * d,
            }
        })
        .collect()
}
