use super::*;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

fn at(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

fn close(a: Point3<f64>, b: [f64; 3]) -> bool {
    (a - Point3::from(b)).norm() < 1e-9
}

/// A camera on a mast and its optical frame as every ROS camera driver publishes it
/// (z forward, x right, y down: rpy -90°, 0, -90° from the camera's body frame).
fn camera_tree() -> TfBuffer {
    let mut tf = TfBuffer::default();
    tf.set(
        "base_link",
        "camera_link",
        0.0,
        at(0.2, 0.0, 0.3, 0.0),
        true,
    );
    let optical = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_euler_angles(-FRAC_PI_2, 0.0, -FRAC_PI_2),
    );
    tf.set("camera_link", "camera_optical", 0.0, optical, true);
    tf
}

#[test]
fn an_optical_frames_forward_right_and_down_are_the_bodys_forward_right_and_down() {
    let tf = camera_tree();
    let iso = tf
        .lookup("base_link", "camera_optical", Some(123.0))
        .unwrap();
    // 3.5 m straight ahead of the lens: 3.5 m ahead of the camera, at its height.
    assert!(close(iso * Point3::new(0.0, 0.0, 3.5), [3.7, 0.0, 0.3]));
    // Optical x is to the right: the body's -y.
    assert!(close(iso * Point3::new(1.0, 0.0, 3.5), [3.7, -1.0, 0.3]));
    // Optical y is down: the body's -z.
    assert!(close(iso * Point3::new(0.0, 1.0, 3.5), [3.7, 0.0, -0.7]));
    let pts = tf
        .transform_points("/base_link", "/camera_optical", None, &[[0.0, 0.0, 2.0]])
        .unwrap();
    assert!(
        (pts[0][0] - 2.2).abs() < 1e-5 && pts[0][2] > 0.29,
        "{pts:?}"
    );
}

#[test]
fn a_chain_composes_and_the_other_way_is_its_inverse() {
    let mut tf = camera_tree();
    tf.set("map", "odom", 0.0, at(100.0, 40.0, 0.0, FRAC_PI_2), false);
    tf.set("map", "odom", 1.0, at(100.0, 40.0, 0.0, FRAC_PI_2), false);
    tf.set("odom", "base_link", 0.0, at(1.0, 0.0, 0.0, 0.0), false);
    tf.set("odom", "base_link", 1.0, at(3.0, 0.0, 0.0, 0.0), false);
    // The robot at odom (2, 0) halfway: in the map, 2 m along the map's +y from (100, 40).
    let base = tf.lookup("map", "base_link", Some(0.5)).unwrap();
    assert!(close(base * Point3::origin(), [100.0, 42.0, 0.0]), "{base}");
    let back = tf.lookup("base_link", "map", Some(0.5)).unwrap();
    assert!((back * base).translation.vector.norm() < 1e-9);
    // The camera 0.2 m ahead of the robot, which faces the map's +y.
    let cam = tf.lookup("map", "camera_link", Some(0.5)).unwrap();
    assert!(close(cam * Point3::origin(), [100.0, 42.2, 0.3]), "{cam}");
    assert_eq!(tf.latest("map", "camera_optical"), Some(1.0));
    assert_eq!(
        tf.latest("base_link", "camera_optical"),
        Some(f64::INFINITY)
    );
}

#[test]
fn a_moving_edge_is_interpolated_at_the_stamp() {
    let mut tf = TfBuffer::default();
    tf.set("odom", "base_link", 10.0, at(0.0, 0.0, 0.0, 0.0), false);
    tf.set(
        "odom",
        "base_link",
        10.2,
        at(1.0, 2.0, 0.0, PI / 2.0),
        false,
    );
    let mid = tf.lookup("odom", "base_link", Some(10.05)).unwrap();
    assert!((mid.translation.vector - Vector3::new(0.25, 0.5, 0.0)).norm() < 1e-9);
    let yaw = mid.rotation.euler_angles().2;
    assert!(
        (yaw - PI / 8.0).abs() < 1e-9,
        "slerp a quarter of the way: {yaw}"
    );
    // A sample arriving late goes in its place.
    tf.set("odom", "base_link", 10.1, at(0.0, 0.0, 0.0, 0.0), false);
    let mid = tf.lookup("odom", "base_link", Some(10.05)).unwrap();
    assert!(mid.translation.vector.norm() < 1e-9, "{mid}");
}

#[test]
fn a_stamp_outside_what_an_edge_knows_is_refused_not_guessed() {
    let mut tf = TfBuffer::default();
    tf.set("odom", "base_link", 10.0, at(0.0, 0.0, 0.0, 0.0), false);
    tf.set("odom", "base_link", 11.0, at(1.0, 0.0, 0.0, 0.0), false);
    // Just past the newest: the newest (a cloud stamped after the latest /tf).
    let near = tf.lookup("odom", "base_link", Some(11.05)).unwrap();
    assert!((near.translation.x - 1.0).abs() < 1e-12);
    let e = tf.lookup("odom", "base_link", Some(12.0)).unwrap_err();
    assert_eq!(
        e,
        TfError::OutOfRange {
            parent: "odom".into(),
            child: "base_link".into(),
            t: 12.0,
            first: 10.0,
            last: 11.0
        }
    );
    assert!(e.to_string().contains("odom -> base_link"), "{e}");
    assert!(tf.lookup("odom", "base_link", Some(9.0)).is_err());
    // A fixed edge is good at any stamp.
    tf.set("base_link", "camera", 0.0, at(0.1, 0.0, 0.0, 0.0), true);
    assert!(tf.lookup("base_link", "camera", Some(1e9)).is_ok());
}

#[test]
fn frames_not_joined_are_named_in_the_error() {
    let mut tf = camera_tree();
    tf.set("odom", "base_footprint", 0.0, at(0.0, 0.0, 0.0, 0.0), false);
    let e = tf.lookup("base_link", "laser", None).unwrap_err();
    assert_eq!(e.to_string(), "no transform from laser to base_link");
    assert!(tf.lookup("base_link", "base_footprint", None).is_err());
    assert!(tf.knows("/camera_optical") && tf.knows("odom") && !tf.knows("laser"));
    assert_eq!(tf.latest("base_link", "laser"), None);
}

#[test]
fn old_history_is_forgotten_and_a_new_parent_replaces_the_edge() {
    let mut tf = TfBuffer::default();
    for k in 0..=300 {
        tf.set(
            "odom",
            "base_link",
            k as f64 * 0.1,
            at(k as f64, 0.0, 0.0, 0.0),
            false,
        );
    }
    // 30 s sent, 10 s kept.
    assert!(tf.lookup("odom", "base_link", Some(5.0)).is_err());
    assert!(tf.lookup("odom", "base_link", Some(25.0)).is_ok());
    tf.set("map", "base_link", 30.0, at(7.0, 0.0, 0.0, 0.0), false);
    assert!(tf.lookup("odom", "base_link", None).is_err());
    let m = tf.lookup("map", "base_link", None).unwrap();
    assert_eq!(m.translation.x, 7.0);
    // A loop in what was sent does not hang the lookup.
    tf.set("base_link", "map", 30.0, at(0.0, 0.0, 0.0, 0.0), false);
    assert!(tf.lookup("map", "laser", None).is_err());
}

#[test]
fn ros_quaternions_are_checked() {
    assert!(isometry([0.0; 3], [0.0, 0.0, 0.0, 0.0]).is_none());
    assert!(isometry([f64::NAN, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]).is_none());
    // Not normalised: normalised.
    let i = isometry([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 2.0]).unwrap();
    assert_eq!(i.rotation, UnitQuaternion::identity());
    let yaw = isometry([0.0; 3], [0.0, 0.0, (PI / 4.0).sin(), (PI / 4.0).cos()]).unwrap();
    assert!((yaw.rotation.euler_angles().2 - FRAC_PI_2).abs() < 1e-12);
}
