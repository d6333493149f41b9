//! ROS 2 typed recordings (issue 46, item 4; `serve --record-ros2`): the channels `ros2 bag`
//! and ROS 2's MCAP tooling decode, next to (or, with `--record-ros2-only`, instead of) the
//! JSON ones. Each message is a serde struct laid out field for field as its ROS 2 Jazzy
//! `.msg` (the order is the wire format), written as CDR by the `cdr-encoding` crate behind
//! the 4-byte encapsulation header (`CDR_LE`); each channel's schema is the `ros2msg`
//! definition text: the message's own fields, then each type it uses after a line of `=`
//! and `MSG: package/Type`, as rosbag2 writes them.

use crate::protocol::foxglove::msgs::{self, FoxglovePose, Quaternion, Vector3};
use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

/// The encapsulation header of little-endian plain CDR (`CDR_LE`), before every message.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// What goes into a recording besides the JSON channels (`--record-ros2`,
/// `--record-ros2-only`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Ros2Record {
    /// JSON channels only (the default).
    #[default]
    Off,
    /// The ROS 2 channels next to the JSON ones (MCAP profile `""`).
    Also,
    /// The ROS 2 channels alone (MCAP profile `ros2`, what `ros2 bag` takes).
    Only,
}

impl Ros2Record {
    pub fn json(self) -> bool {
        self != Ros2Record::Only
    }
    pub fn ros2(self) -> bool {
        self != Ros2Record::Off
    }
}

/// `builtin_interfaces/msg/Time` (and `Duration`, the same layout).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// Nanoseconds since the Unix epoch (seconds saturate at `i32::MAX`, in 2038).
    pub fn of_ns(ns: u64) -> Time {
        Time {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    pub fn new(ns: u64, frame_id: &str) -> Header {
        Header {
            stamp: Time::of_ns(ns),
            frame_id: frame_id.to_string(),
        }
    }
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

impl Twist {
    /// A tracked robot's command or motion: `v` forward (m/s), `w` about the vertical
    /// (rad/s).
    pub fn planar(t: crate::geom::Twist) -> Twist {
        Twist {
            linear: Vector3 {
                x: t.v,
                ..Vector3::ZERO
            },
            angular: Vector3 {
                z: t.w,
                ..Vector3::ZERO
            },
        }
    }
}

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}

/// A 6 x 6 covariance, row major (x, y, z, rotation about x, y, z).
pub type Covariance6 = [f64; 36];

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: FoxglovePose,
    #[serde(with = "BigArray")]
    pub covariance: Covariance6,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    #[serde(with = "BigArray")]
    pub covariance: Covariance6,
}

/// `nav_msgs/msg/Odometry`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

impl Odometry {
    /// The robot's odometry at `ns`: `odom -> base_link` as tf has it (`odom_base`, from
    /// [`crate::protocol::foxglove::frames::robot`]) and its measured motion in
    /// `base_link`. Covariances are zero: the server does not estimate them.
    pub fn of(ns: u64, odom_base: &msgs::FrameTransform, motion: crate::geom::Twist) -> Self {
        Odometry {
            header: Header::new(ns, odom_base.parent_frame_id),
            child_frame_id: odom_base.child_frame_id.to_string(),
            pose: PoseWithCovariance {
                pose: FoxglovePose {
                    position: odom_base.translation,
                    orientation: odom_base.rotation,
                },
                covariance: [0.0; 36],
            },
            twist: TwistWithCovariance {
                twist: Twist::planar(motion),
                covariance: [0.0; 36],
            },
        }
    }
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

impl TfMessage {
    /// Foxglove's frame transforms (the JSON `/tf`'s messages) as one tf message.
    pub fn of<'a>(ts: impl IntoIterator<Item = &'a msgs::FrameTransform>) -> TfMessage {
        TfMessage {
            transforms: ts
                .into_iter()
                .map(|t| TransformStamped {
                    header: Header {
                        stamp: Time::of_ns(t.timestamp.ns()),
                        frame_id: t.parent_frame_id.to_string(),
                    },
                    child_frame_id: t.child_frame_id.to_string(),
                    transform: Transform {
                        translation: t.translation,
                        rotation: t.rotation,
                    },
                })
                .collect(),
        }
    }
}

/// `sensor_msgs/msg/Imu`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Imu {
    pub header: Header,
    pub orientation: Quaternion,
    pub orientation_covariance: [f64; 9],
    pub angular_velocity: Vector3,
    pub angular_velocity_covariance: [f64; 9],
    pub linear_acceleration: Vector3,
    pub linear_acceleration_covariance: [f64; 9],
}

impl Imu {
    /// The robot's attitude at `ns` (roll, pitch and yaw of `pose`, in `map`) and its turn
    /// rate about the vertical; no linear acceleration (its covariance's first element is
    /// -1, sensor_msgs' "not measured").
    pub fn of(ns: u64, pose: &crate::geom::Pose, turn_rate: f64) -> Imu {
        let mut unknown = [0.0; 9];
        unknown[0] = -1.0;
        Imu {
            header: Header::new(ns, msgs::BASE_LINK),
            orientation: Quaternion::of_rpy(pose.roll, pose.pitch, pose.yaw),
            orientation_covariance: [0.0; 9],
            angular_velocity: Vector3 {
                z: turn_rate,
                ..Vector3::ZERO
            },
            angular_velocity_covariance: [0.0; 9],
            linear_acceleration: Vector3::ZERO,
            linear_acceleration_covariance: unknown,
        }
    }
}

/// `std_msgs/msg/ColorRGBA`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRgba {
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub a: f32,
}

/// `sensor_msgs/msg/CompressedImage` (a marker's texture; empty here).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/UVCoordinate`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UvCoordinate {
    pub u: f32,
    pub v: f32,
}

/// `visualization_msgs/msg/MeshFile`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshFile {
    pub filename: String,
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/Marker` (Jazzy's, with the texture and mesh fields).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Marker {
    pub header: Header,
    pub ns: String,
    pub id: i32,
    #[serde(rename = "type")]
    pub kind: i32,
    pub action: i32,
    pub pose: FoxglovePose,
    pub scale: Vector3,
    pub color: ColorRgba,
    pub lifetime: Time,
    pub frame_locked: bool,
    pub points: Vec<Vector3>,
    pub colors: Vec<ColorRgba>,
    pub texture_resource: String,
    pub texture: CompressedImage,
    pub uv_coordinates: Vec<UvCoordinate>,
    pub text: String,
    pub mesh_resource: String,
    pub mesh_file: MeshFile,
    pub mesh_use_embedded_materials: bool,
}

/// `visualization_msgs/msg/MarkerArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerArray {
    pub markers: Vec<Marker>,
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

/// What tracksight tells ROS of a prediction ([`crate::bridge::ros_advice`], the one source
/// of the markers and diagnostics the rosbridge link publishes), as the recording's typed
/// messages, stamped `ns`, the path in `frame`.
pub fn advice(
    a: Option<&crate::bridge::ros_advice::Advisory>,
    link: &crate::bridge::ros_advice::LinkSaid,
    ns: u64,
    frame: &str,
) -> Result<(Option<MarkerArray>, DiagnosticArray), serde_json::Error> {
    use crate::bridge::ros_advice;
    let stamp = serde_json::to_value(Time::of_ns(ns))?;
    let markers = a
        .map(|a| serde_json::from_value(ros_advice::markers(a, frame, &stamp)))
        .transpose()?;
    let diagnostics = serde_json::from_value(ros_advice::diagnostics(a, link, &stamp))?;
    Ok((markers, diagnostics))
}

/// CDR bytes (with the `CDR_LE` header) of a message.
pub fn encode<T: Serialize>(m: &T) -> Result<Vec<u8>, cdr_encoding::Error> {
    let body = cdr_encoding::to_vec::<T, byteorder::LittleEndian>(m)?;
    let mut out = Vec::with_capacity(CDR_LE.len() + body.len());
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    Ok(out)
}

/// A message from CDR bytes (with their header; little-endian only, what ROS 2 writes on
/// every common machine).
pub fn decode<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    match bytes {
        [0x00, 0x01, _, _, body @ ..] => {
            cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body)
                .map(|(m, _)| m)
                .map_err(|e| e.to_string())
        }
        [a, b, ..] => Err(format!(
            "encapsulation {a:#04x} {b:#04x}: only CDR_LE (0x00 0x01) is read"
        )),
        _ => Err("shorter than a CDR header".into()),
    }
}

/// The ROS 2 channels a recording can carry, in channel order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    CmdVel,
    Odom,
    Tf,
    Imu,
    Prediction,
    Diagnostics,
}

impl Channel {
    pub const ALL: [Channel; 6] = [
        Channel::CmdVel,
        Channel::Odom,
        Channel::Tf,
        Channel::Imu,
        Channel::Prediction,
        Channel::Diagnostics,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn topic(self) -> &'static str {
        match self {
            Channel::CmdVel => "/cmd_vel",
            Channel::Odom => "/odom",
            Channel::Tf => "/tf",
            Channel::Imu => "/imu",
            Channel::Prediction => crate::bridge::ros_advice::PREDICTION_TOPIC,
            Channel::Diagnostics => crate::bridge::ros_advice::DIAGNOSTICS_TOPIC,
        }
    }

    /// The ROS 2 type (`package/msg/Type`): `/cmd_vel`'s as the robot is sent it.
    pub fn datatype(self, cmd_stamped: bool) -> &'static str {
        match self {
            Channel::CmdVel if cmd_stamped => "geometry_msgs/msg/TwistStamped",
            Channel::CmdVel => "geometry_msgs/msg/Twist",
            Channel::Odom => "nav_msgs/msg/Odometry",
            Channel::Tf => "tf2_msgs/msg/TFMessage",
            Channel::Imu => "sensor_msgs/msg/Imu",
            Channel::Prediction => "visualization_msgs/msg/MarkerArray",
            Channel::Diagnostics => "diagnostic_msgs/msg/DiagnosticArray",
        }
    }
}

/// The `.msg` text of each type the channels use (fields only, Jazzy's order and defaults).
const MSGS: &[(&str, &str)] = &[
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec"),
    ("builtin_interfaces/Duration", "int32 sec\nuint32 nanosec"),
    (
        "std_msgs/Header",
        "builtin_interfaces/Time stamp\nstring frame_id",
    ),
    (
        "std_msgs/ColorRGBA",
        "float32 r\nfloat32 g\nfloat32 b\nfloat32 a",
    ),
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z"),
    ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z"),
    (
        "geometry_msgs/Quaternion",
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    ),
    (
        "geometry_msgs/Pose",
        "Point position\nQuaternion orientation",
    ),
    ("geometry_msgs/Twist", "Vector3 linear\nVector3 angular"),
    (
        "geometry_msgs/TwistStamped",
        "std_msgs/Header header\nTwist twist",
    ),
    (
        "geometry_msgs/PoseWithCovariance",
        "Pose pose\nfloat64[36] covariance",
    ),
    (
        "geometry_msgs/TwistWithCovariance",
        "Twist twist\nfloat64[36] covariance",
    ),
    (
        "geometry_msgs/Transform",
        "Vector3 translation\nQuaternion rotation",
    ),
    (
        "geometry_msgs/TransformStamped",
        "std_msgs/Header header\nstring child_frame_id\nTransform transform",
    ),
    (
        "nav_msgs/Odometry",
        "std_msgs/Header header\nstring child_frame_id\n\
         geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist",
    ),
    (
        "tf2_msgs/TFMessage",
        "geometry_msgs/TransformStamped[] transforms",
    ),
    (
        "sensor_msgs/Imu",
        "std_msgs/Header header\n\
         geometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n\
         geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n\
         geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance",
    ),
    (
        "sensor_msgs/CompressedImage",
        "std_msgs/Header header\nstring format\nuint8[] data",
    ),
    ("visualization_msgs/UVCoordinate", "float32 u\nfloat32 v"),
    (
        "visualization_msgs/MeshFile",
        "string filename\nuint8[] data",
    ),
    (
        "visualization_msgs/Marker",
        "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n\
         int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n\
         int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n\
         int32 ARROW_STRIP=12\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n\
         std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n\
         geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n\
         builtin_interfaces/Duration lifetime\nbool frame_locked\n\
         geometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\n\
         string texture_resource\nsensor_msgs/CompressedImage texture\n\
         UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\n\
         MeshFile mesh_file\nbool mesh_use_embedded_materials",
    ),
    ("visualization_msgs/MarkerArray", "Marker[] markers"),
    ("diagnostic_msgs/KeyValue", "string key\nstring value"),
    (
        "diagnostic_msgs/DiagnosticStatus",
        "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\n\
         byte level\nstring name\nstring message\nstring hardware_id\nKeyValue[] values",
    ),
    (
        "diagnostic_msgs/DiagnosticArray",
        "std_msgs/Header header\nDiagnosticStatus[] status",
    ),
];

fn msg(name: &str) -> &'static str {
    MSGS.iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .unwrap_or_else(|| panic!("no .msg for {name}"))
}

/// The types a `.msg` text's fields name (package-qualified; a bare name is in `package`).
fn uses(package: &str, text: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|ty| ty.contains('/') || ty.starts_with(|c: char| c.is_ascii_uppercase()))
        .map(|ty| {
            let ty = ty.split('[').next().unwrap_or(ty);
            if ty.contains('/') {
                ty.to_string()
            } else {
                format!("{package}/{ty}")
            }
        })
        .collect()
}

/// The `ros2msg` schema of a `package/msg/Type`: its fields, then every type it uses
/// (depth first, each once).
pub fn definition(datatype: &str) -> String {
    let short = datatype.replacen("/msg/", "/", 1);
    let mut order: Vec<String> = Vec::new();
    let mut todo = vec![short.clone()];
    while let Some(t) = todo.pop() {
        let package = t.split('/').next().unwrap_or_default().to_string();
        for u in uses(&package, msg(&t)).into_iter().rev() {
            if u != short && !order.contains(&u) && !todo.contains(&u) {
                todo.push(u);
            }
        }
        if t != short && !order.contains(&t) {
            order.push(t);
        }
    }
    let mut out = msg(&short).to_string();
    for t in order {
        out.push_str("\n================================================================================\nMSG: ");
        out.push_str(&t);
        out.push('\n');
        out.push_str(msg(&t));
    }
    out.push('\n');
    out
}

#[cfg(test)]
mod tests;
