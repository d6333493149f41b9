//! ROS frames as rosbridge sends them: `tf2_msgs/TFMessage` on `/tf` and `/tf_static`
//! into a [`TfBuffer`], and a point cloud placed in the robot's body frame through it.
//!
//! Which pose the robot has (REP 105): `map -> base_link` when a `map` frame exists,
//! `odom -> base_link` otherwise (odometry, which drifts), else the odometry topic's own
//! pose. A cloud in any frame is brought into the body frame through the buffer at its
//! stamp (a camera's optical frame included); one whose frame the buffer cannot join to the
//! body is refused with the frame named, never guessed.

pub use super::ros_scan::RosCloud;
use crate::geom::Pose;
use crate::mapping::scan::{CloudFrame, PointCloud};
use crate::tf::{frame_name, isometry, TfBuffer};
use nalgebra::Isometry3;
use serde_json::Value;

/// One transform as sent: parent frame, child frame, stamp (s), the child in the parent.
pub type Stamped = (String, String, f64, Isometry3<f64>);

/// The transforms of a `tf2_msgs/TFMessage`; `fallback_t` for those without a stamp.
/// Malformed entries are skipped and counted.
pub fn tf_message(msg: &Value, fallback_t: f64) -> (Vec<Stamped>, usize) {
    let mut out = Vec::new();
    let mut bad = 0;
    for tr in msg["transforms"].as_array().into_iter().flatten() {
        let v = |o: &Value, k: &str| o[k].as_f64();
        let tl = &tr["transform"]["translation"];
        let rot = &tr["transform"]["rotation"];
        let parsed = (|| {
            let t = [v(tl, "x")?, v(tl, "y")?, v(tl, "z")?];
            let q = [v(rot, "x")?, v(rot, "y")?, v(rot, "z")?, v(rot, "w")?];
            let iso = isometry(t, q)?;
            let parent = tr["header"]["frame_id"].as_str()?;
            let child = tr["child_frame_id"].as_str()?;
            let stamp = super::ros_scan::stamp(&tr["header"]["stamp"]).unwrap_or(fallback_t);
            Some((parent.to_string(), child.to_string(), stamp, iso))
        })();
        match parsed {
            Some(p) => out.push(p),
            None => bad += 1,
        }
    }
    (out, bad)
}

/// Where the robot's pose comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseSource {
    /// `map -> base` in the buffer: a localised pose.
    Map,
    /// `odom -> base` in the buffer: odometry, which drifts.
    Odom,
    /// The odometry topic's own pose (no usable `/tf`).
    Topic,
}

impl PoseSource {
    /// In words for the dashboard and `/api/health`.
    pub fn describe(self, base: &str, odom_topic: &str) -> String {
        match self {
            PoseSource::Map => format!("map -> {base} from /tf (localised)"),
            PoseSource::Odom => format!("odom -> {base} from /tf (odometry: it drifts)"),
            PoseSource::Topic => format!("{odom_topic} (no map or odom frame on /tf)"),
        }
    }
}

/// The robot's pose from the buffer: `map -> base` if it can be looked up, else `odom ->
/// base`; `None` when neither can.
pub fn tf_pose(tf: &TfBuffer, base: &str) -> Option<(Pose, PoseSource)> {
    [("map", PoseSource::Map), ("odom", PoseSource::Odom)]
        .into_iter()
        .find_map(|(world, source)| {
            let iso = tf.lookup(world, base, None).ok()?;
            Some((pose_of(&iso), source))
        })
}

/// `map -> odom` from the buffer, as a pose (the odometry frame's origin and axes in the
/// map); `None` where the buffer cannot join them.
pub fn odom_in_map(tf: &TfBuffer) -> Option<Pose> {
    tf.lookup("map", "odom", None).ok().map(|iso| pose_of(&iso))
}

/// An isometry as a pose (roll, pitch, yaw as nalgebra's `euler_angles` gives them).
fn pose_of(iso: &Isometry3<f64>) -> Pose {
    let (roll, pitch, yaw) = iso.rotation.euler_angles();
    let t = iso.translation.vector;
    Pose {
        x: t.x,
        y: t.y,
        z: t.z,
        roll,
        pitch,
        yaw,
    }
}

/// A localised pose (`geometry_msgs/PoseStamped`, `PoseWithCovarianceStamped` or
/// `nav_msgs/Odometry`, e.g. from AMCL or a SLAM node; `--ros-pose-topic`) into the buffer
/// as the `map -> odom` it implies: the pose of `base` in the message's frame at its stamp,
/// composed with the inverse of `odom -> base` then (odometry carries the pose between the
/// localiser's updates, as tf does with AMCL's own `map -> odom`). Returns the frame the
/// pose was in.
pub fn localise(
    tf: &mut TfBuffer,
    msg: &Value,
    base: &str,
    fallback_t: f64,
) -> Result<String, String> {
    // Odometry and PoseWithCovarianceStamped nest the pose once more than PoseStamped.
    let p = if msg["pose"]["pose"].is_object() {
        &msg["pose"]["pose"]
    } else {
        &msg["pose"]
    };
    let n = |o: &Value, k: &str| o[k].as_f64();
    let (pos, q) = (&p["position"], &p["orientation"]);
    let iso = (|| {
        isometry(
            [n(pos, "x")?, n(pos, "y")?, n(pos, "z").unwrap_or(0.0)],
            [n(q, "x")?, n(q, "y")?, n(q, "z")?, n(q, "w")?],
        )
    })()
    .ok_or("a pose without a finite position and orientation")?;
    let frame = frame_name(msg["header"]["frame_id"].as_str().unwrap_or("map"));
    let frame = if frame.is_empty() { "map" } else { frame };
    if frame == "odom" {
        return Err(
            "a localised pose in the odom frame says nothing odometry does not: publish it in map"
                .into(),
        );
    }
    let t = super::ros_scan::stamp(&msg["header"]["stamp"]).unwrap_or(fallback_t);
    // Odometry at the pose's stamp, or its latest (a robot whose odometry is only the topic).
    let odom_base = tf
        .lookup("odom", base, Some(t))
        .or_else(|_| tf.lookup("odom", base, None))
        .map_err(|e| {
            format!("a localised pose needs odom -> {base} (from /tf or the odometry topic): {e}")
        })?;
    tf.set(frame, "odom", t, iso * odom_base.inverse(), false);
    Ok(frame.to_string())
}

/// The cloud in the robot's body frame `base` (or in the world, for a cloud in `map`,
/// `odom` or `world` where no `/tf` joins that frame to the body: the odometry topic's
/// pose is then in it). An error names the frame that cannot be joined.
pub fn place(cloud: RosCloud, tf: &TfBuffer, base: &str) -> Result<PointCloud, String> {
    let frame = frame_name(&cloud.frame_id);
    if frame.is_empty() {
        return Err(format!(
            "a point cloud with no frame_id: it cannot be placed (set its header.frame_id, e.g. {base})"
        ));
    }
    if frame == frame_name(base) {
        return Ok(PointCloud {
            t: cloud.t,
            frame: CloudFrame::Body,
            points: cloud.points,
        });
    }
    match tf.transform_points(base, frame, Some(cloud.t), &cloud.points) {
        Ok(points) => Ok(PointCloud {
            t: cloud.t,
            frame: CloudFrame::Body,
            points,
        }),
        Err(_) if matches!(frame, "map" | "odom" | "world") && !tf.knows(frame) => {
            Ok(PointCloud {
                t: cloud.t,
                frame: CloudFrame::World,
                points: cloud.points,
            })
        }
        Err(crate::tf::TfError::NoPath { .. }) => Err(format!(
            "no transform from {frame} to {base}: publish /tf_static (e.g. a robot_state_publisher, or `rosrun tf2_ros static_transform_publisher ... {base} {frame}`)"
        )),
        Err(e) => Err(format!("the point cloud in {frame} cannot be placed: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn tf_msg(parent: &str, child: &str, secs: u64, x: f64, q: [f64; 4]) -> Value {
        json!({"transforms": [{
            "header": {"frame_id": parent, "stamp": {"secs": secs, "nsecs": 0}},
            "child_frame_id": child,
            "transform": {"translation": {"x": x, "y": 0.0, "z": 0.3},
                          "rotation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}}
        }, {"header": {"frame_id": "odom"}, "child_frame_id": "broken", "transform": {}}]})
    }

    #[test]
    fn a_tf_message_reads_its_transforms_and_counts_the_broken() {
        let (ts, bad) = tf_message(
            &tf_msg("/base_link", "camera", 7, 0.2, [0.0, 0.0, 0.0, 1.0]),
            1.0,
        );
        assert_eq!(bad, 1);
        assert_eq!(ts.len(), 1);
        assert_eq!(
            (ts[0].0.as_str(), ts[0].1.as_str(), ts[0].2),
            ("/base_link", "camera", 7.0)
        );
        assert_eq!(ts[0].3.translation.x, 0.2);
    }

    #[test]
    fn an_optical_cloud_lands_ahead_and_an_unjoined_one_is_refused_by_name() {
        let mut tf = TfBuffer::default();
        let cloud = RosCloud {
            frame_id: "camera_optical".into(),
            t: 5.0,
            points: vec![[0.0, 0.0, 3.5]],
        };
        let e = place(cloud.clone(), &tf, "base_link").unwrap_err();
        assert!(
            e.starts_with("no transform from camera_optical to base_link: publish /tf_static"),
            "{e}"
        );
        // The optical frame as camera drivers publish it: rpy -90°, 0, -90° (as a quaternion
        // x -0.5, y 0.5, z -0.5, w 0.5).
        let (ts, _) = tf_message(
            &tf_msg(
                "base_link",
                "camera_optical",
                0,
                0.2,
                [-0.5, 0.5, -0.5, 0.5],
            ),
            0.0,
        );
        for (p, c, t, iso) in ts {
            tf.set(&p, &c, t, iso, true);
        }
        let placed = place(cloud, &tf, "base_link").unwrap();
        assert_eq!(placed.frame, CloudFrame::Body);
        let p = placed.points[0];
        assert!(
            (p[0] - 3.7).abs() < 1e-5 && p[1].abs() < 1e-5 && (p[2] - 0.3).abs() < 1e-5,
            "{p:?}"
        );
        // A cloud in the odometry frame with no /tf at all: in the world, as the pose is.
        let odom = RosCloud {
            frame_id: "odom".into(),
            t: 5.0,
            points: vec![[1.0, 2.0, 0.0]],
        };
        assert_eq!(
            place(odom, &TfBuffer::default(), "base_link")
                .unwrap()
                .frame,
            CloudFrame::World
        );
    }

    #[test]
    fn a_localised_pose_becomes_map_to_odom_and_odometry_carries_it_on() {
        let mut tf = TfBuffer::default();
        let at = |x: f64, y: f64| isometry([x, y, 0.0], [0.0, 0.0, 0.0, 1.0]).unwrap();
        let amcl = json!({"header": {"frame_id": "map", "stamp": {"secs": 10, "nsecs": 0}},
            "pose": {"pose": {"position": {"x": 52.0, "y": 7.0, "z": 0.0},
                               "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                     "covariance": vec![0.0; 36]}});
        let e = localise(&mut tf, &amcl, "base_link", 0.0).unwrap_err();
        assert!(e.contains("needs odom -> base_link"), "{e}");
        // Odometry has the robot at (2, 0) at 10 s and at (3, 0) at 11 s.
        tf.set("odom", "base_link", 10.0, at(2.0, 0.0), false);
        tf.set("odom", "base_link", 11.0, at(3.0, 0.0), false);
        assert_eq!(localise(&mut tf, &amcl, "base_link", 0.0).unwrap(), "map");
        // At 11 s: where the localiser put it, carried 1 m on by odometry.
        let (p, s) = tf_pose(&tf, "base_link").unwrap();
        assert_eq!(s, PoseSource::Map);
        assert!(
            (p.x - 53.0).abs() < 1e-9 && (p.y - 7.0).abs() < 1e-9,
            "{p:?}"
        );
        // A PoseStamped (one level less deep) reads the same.
        let stamped = json!({"header": {"frame_id": "map", "stamp": {"secs": 11, "nsecs": 0}},
            "pose": {"position": {"x": 60.0, "y": 7.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}});
        localise(&mut tf, &stamped, "base_link", 0.0).unwrap();
        assert!((tf_pose(&tf, "base_link").unwrap().0.x - 60.0).abs() < 1e-9);
        let bad = json!({"header": {"frame_id": "map"}, "pose": {"position": {"x": 1.0}}});
        assert!(localise(&mut tf, &bad, "base_link", 0.0).is_err());
    }

    #[test]
    fn the_pose_is_the_maps_when_a_map_frame_exists_else_the_odometrys() {
        let mut tf = TfBuffer::default();
        assert!(tf_pose(&tf, "base_link").is_none());
        let at = |x: f64| isometry([x, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]).unwrap();
        tf.set("odom", "base_link", 1.0, at(140.0), false);
        let (p, s) = tf_pose(&tf, "base_link").unwrap();
        assert_eq!((p.x, s), (140.0, PoseSource::Odom));
        tf.set("map", "odom", 1.0, at(-100.0), false);
        let (p, s) = tf_pose(&tf, "base_link").unwrap();
        assert_eq!((p.x, s), (40.0, PoseSource::Map));
        assert!(PoseSource::Odom
            .describe("base_link", "/odom")
            .contains("drifts"));
    }
}
