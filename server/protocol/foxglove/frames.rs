//! The robot's frame tree as Foxglove's 3D panel reads it (`/tf`, one
//! `foxglove.FrameTransform` a message; REP 105's chain): `map -> odom -> base_link`, and the
//! cameras on the robot, `base_link -> depth_camera -> depth_camera_optical` and `base_link ->
//! rear_camera -> rear_camera_optical` (images are in the optical frames); with the depth
//! camera's calibration (`/depth/calibration`) so that the panel projects the depth image
//! (`/depth`) where the camera looked.

use super::msgs::{FrameTransform, Quaternion, Time, Vector3, BASE_LINK, MAP};
use crate::geom::Pose;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use schemars::JsonSchema;
use serde::Serialize;

/// The odometry frame (REP 105): where the robot's odometry puts its start.
pub const ODOM: &str = "odom";
/// The depth camera, in the robot's axes (x forward, y left, z up: REP 103).
pub const DEPTH_CAMERA: &str = "depth_camera";
/// The depth camera's optical frame (x right, y down, z along the optical axis), the frame
/// of its images.
pub const DEPTH_CAMERA_OPTICAL: &str = "depth_camera_optical";
/// The rear camera's optical frame, the frame of its images (`/camera/rear`); its body
/// axes are [`super::msgs::REAR_CAMERA`].
pub const REAR_CAMERA_OPTICAL: &str = "rear_camera_optical";

fn isometry(p: &Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p.x, p.y, p.z),
        UnitQuaternion::from_euler_angles(p.roll, p.pitch, p.yaw),
    )
}

fn transform(
    ns: u64,
    parent: &'static str,
    child: &'static str,
    iso: &Isometry3<f64>,
) -> FrameTransform {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    FrameTransform {
        timestamp: Time::of_ns(ns),
        parent_frame_id: parent,
        child_frame_id: child,
        translation: Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        rotation: Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        },
    }
}

/// The robot at `pose` (in the map) as tf chains it: `map -> odom` (`odom_in_map`, or the
/// identity where the pose is the odometry's own, which the server takes as the map), then
/// `odom -> base_link`, so that the two compose to `pose`.
pub fn robot(ns: u64, pose: &Pose, odom_in_map: Option<&Pose>) -> [FrameTransform; 2] {
    let map_odom = odom_in_map.map_or_else(Isometry3::identity, isometry);
    let odom_base = map_odom.inverse() * isometry(pose);
    [
        transform(ns, MAP, ODOM, &map_odom),
        transform(ns, ODOM, BASE_LINK, &odom_base),
    ]
}

/// `base_link -> frame`, a sensor at `mount` (`[x, y, z, roll, pitch, yaw]`, m and rad, in
/// the robot's body frame, as robot descriptions give it).
pub fn mounted(ns: u64, frame: &'static str, mount: [f64; 6]) -> FrameTransform {
    let [x, y, z, roll, pitch, yaw] = mount;
    let p = Pose {
        x,
        y,
        z,
        roll,
        pitch,
        yaw,
    };
    transform(ns, BASE_LINK, frame, &isometry(&p))
}

/// `body -> optical`: a camera's optical axes (x right, y down, z forward) in its body axes
/// (x forward, y left, z up), the rotation every ROS camera driver publishes.
pub fn optical(ns: u64, body: &'static str, optical: &'static str) -> FrameTransform {
    let rot = UnitQuaternion::from_euler_angles(
        -std::f64::consts::FRAC_PI_2,
        0.0,
        -std::f64::consts::FRAC_PI_2,
    );
    transform(
        ns,
        body,
        optical,
        &Isometry3::from_parts(Translation3::identity(), rot),
    )
}

/// `foxglove.CameraCalibration`: a pinhole camera with no distortion (`/depth/calibration`).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CameraCalibration {
    pub timestamp: Time,
    /// The optical frame of the camera's images.
    pub frame_id: &'static str,
    pub width: u32,
    pub height: u32,
    /// Empty: no distortion (the images are rectified).
    pub distortion_model: &'static str,
    #[serde(rename = "D")]
    pub d: Vec<f64>,
    /// The intrinsic matrix, row-major.
    #[serde(rename = "K")]
    pub k: Vec<f64>,
    /// The rectification: the identity for a single camera.
    #[serde(rename = "R")]
    pub r: Vec<f64>,
    /// The projection, row-major 3 x 4.
    #[serde(rename = "P")]
    pub p: Vec<f64>,
}

impl CameraCalibration {
    /// A `width` x `height` camera with intrinsics `[fx, fy, cx, cy]` (pixels), at `ns`.
    pub fn pinhole(
        ns: u64,
        frame_id: &'static str,
        [width, height]: [u32; 2],
        [fx, fy, cx, cy]: [f64; 4],
    ) -> Self {
        CameraCalibration {
            timestamp: Time::of_ns(ns),
            frame_id,
            width,
            height,
            distortion_model: "",
            d: Vec::new(),
            k: vec![fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iso_of(t: &FrameTransform) -> Isometry3<f64> {
        let q = nalgebra::Quaternion::new(t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z);
        Isometry3::from_parts(
            Translation3::new(t.translation.x, t.translation.y, t.translation.z),
            UnitQuaternion::from_quaternion(q),
        )
    }

    #[test]
    fn map_odom_and_odom_base_compose_to_the_pose() {
        let pose = Pose {
            x: 140.0,
            y: 3.0,
            z: 0.1,
            roll: 0.05,
            pitch: -0.1,
            yaw: 2.0,
        };
        let odom = Pose {
            x: 10.0,
            y: -4.0,
            yaw: 0.7,
            ..Pose::default()
        };
        for o in [None, Some(&odom)] {
            let [a, b] = robot(7, &pose, o);
            assert_eq!((a.parent_frame_id, a.child_frame_id), (MAP, ODOM));
            assert_eq!((b.parent_frame_id, b.child_frame_id), (ODOM, BASE_LINK));
            let both = iso_of(&a) * iso_of(&b);
            let want = isometry(&pose);
            assert!((both.translation.vector - want.translation.vector).norm() < 1e-9);
            assert!(both.rotation.angle_to(&want.rotation) < 1e-9);
        }
        // No localisation: the odometry frame is the map.
        assert_eq!(robot(7, &pose, None)[0].rotation, Quaternion::IDENTITY);
    }

    #[test]
    fn the_optical_frame_looks_along_the_cameras_x_with_y_down() {
        let t = optical(0, DEPTH_CAMERA, DEPTH_CAMERA_OPTICAL);
        let r = iso_of(&t).rotation;
        // Optical z (the view) is the body's x; optical x (image right) is the body's -y;
        // optical y (image down) is the body's -z.
        let z = r * nalgebra::Vector3::z();
        let x = r * nalgebra::Vector3::x();
        let y = r * nalgebra::Vector3::y();
        assert!((z - nalgebra::Vector3::x()).norm() < 1e-12, "{z}");
        assert!((x + nalgebra::Vector3::y()).norm() < 1e-12, "{x}");
        assert!((y + nalgebra::Vector3::z()).norm() < 1e-12, "{y}");
    }

    #[test]
    fn a_camera_pitched_down_looks_down() {
        let t = mounted(0, DEPTH_CAMERA, [0.1, 0.0, 0.4, 0.0, 0.3, 0.0]);
        let view = iso_of(&t).rotation * nalgebra::Vector3::x();
        assert!(view.z < -0.29 && view.x > 0.95, "{view}");
        assert_eq!(t.translation.z, 0.4);
    }

    #[test]
    fn a_calibration_is_a_pinhole_with_no_distortion() {
        let c =
            CameraCalibration::pinhole(0, DEPTH_CAMERA_OPTICAL, [64, 48], [57.7, 57.9, 31.5, 23.5]);
        let v = serde_json::to_value(&c).unwrap();
        assert_eq!(v["K"][0], 57.7);
        assert_eq!(v["K"][2], 31.5);
        assert_eq!(v["P"].as_array().unwrap().len(), 12);
        assert_eq!(v["D"], serde_json::json!([]));
    }
}
