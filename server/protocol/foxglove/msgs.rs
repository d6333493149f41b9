//! Foxglove's well-known messages, as far as tracksight writes them, in their JSON form
//! (field for field as Foxglove publishes them in `@foxglove/schemas`; a test validates
//! what a recording holds against those published schemas): a pose in a frame, a frame
//! transform, a compressed image and the 3D scene's entities.

use crate::geom::Pose;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The fixed frame everything is in.
pub const MAP: &str = "map";
/// The robot's body frame.
pub const BASE_LINK: &str = "base_link";
/// The robot's camera (its pose in `base_link` is not known to the server).
pub const CAMERA: &str = "camera";
/// The rear camera's frame (`/camera/rear`).
pub const REAR_CAMERA: &str = "rear_camera";

#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct Time {
    pub sec: u64,
    pub nsec: u32,
}

impl Time {
    /// Nanoseconds since the Unix epoch.
    pub fn of_ns(ns: u64) -> Time {
        Time {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Back to nanoseconds since the Unix epoch.
    pub fn ns(self) -> u64 {
        self.sec * 1_000_000_000 + u64::from(self.nsec)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct Duration {
    pub sec: i64,
    pub nsec: u32,
}

impl Duration {
    /// No end: an entity stays until it is replaced or deleted.
    pub const FOREVER: Duration = Duration { sec: 0, nsec: 0 };
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FoxglovePose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

impl Default for FoxglovePose {
    fn default() -> Self {
        FoxglovePose::IDENTITY
    }
}

impl FoxglovePose {
    pub const IDENTITY: FoxglovePose = FoxglovePose {
        position: Vector3::ZERO,
        orientation: Quaternion::IDENTITY,
    };

    /// At `(x, y, z)`, turned `yaw` about the vertical.
    pub fn at(x: f64, y: f64, z: f64, yaw: f64) -> FoxglovePose {
        FoxglovePose {
            position: Vector3 { x, y, z },
            orientation: Quaternion::of_rpy(0.0, 0.0, yaw),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Default for Vector3 {
    fn default() -> Self {
        Vector3::ZERO
    }
}

impl Vector3 {
    pub const ZERO: Vector3 = Vector3 {
        x: 0.0,
        y: 0.0,
        z: 0.0,
    };
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion::IDENTITY
    }
}

impl Quaternion {
    pub const IDENTITY: Quaternion = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };

    /// From roll, pitch and yaw (rad; REP 103, applied yaw, then pitch, then roll).
    pub fn of_rpy(roll: f64, pitch: f64, yaw: f64) -> Quaternion {
        let (sr, cr) = (roll / 2.0).sin_cos();
        let (sp, cp) = (pitch / 2.0).sin_cos();
        let (sy, cy) = (yaw / 2.0).sin_cos();
        Quaternion {
            x: sr * cp * cy - cr * sp * sy,
            y: cr * sp * cy + sr * cp * sy,
            z: cr * cp * sy - sr * sp * cy,
            w: cr * cp * cy + sr * sp * sy,
        }
    }
}

/// `foxglove.PoseInFrame`, for the 3D panel (`/pose`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
#[schemars(title = "foxglove.PoseInFrame")]
pub struct PoseInFrame {
    pub timestamp: Time,
    pub frame_id: &'static str,
    pub pose: FoxglovePose,
}

impl PoseInFrame {
    /// `pose` at `ns` in the `map` frame.
    pub fn of(ns: u64, pose: &Pose) -> Self {
        PoseInFrame {
            timestamp: Time::of_ns(ns),
            frame_id: MAP,
            pose: FoxglovePose {
                position: Vector3 {
                    x: pose.x,
                    y: pose.y,
                    z: pose.z,
                },
                orientation: Quaternion::of_rpy(pose.roll, pose.pitch, pose.yaw),
            },
        }
    }
}

/// `foxglove.FrameTransform`: where one frame is in another (`/tf`; the tree is
/// [`super::frames`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct FrameTransform {
    pub timestamp: Time,
    pub parent_frame_id: &'static str,
    pub child_frame_id: &'static str,
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `foxglove.CompressedImage`: one camera frame (`/camera`), its bytes in base64.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CompressedImage {
    pub timestamp: Time,
    pub frame_id: &'static str,
    #[schemars(extend("contentEncoding" = "base64"))]
    pub data: String,
    /// `jpeg`.
    pub format: &'static str,
}

impl CompressedImage {
    /// A JPEG frame from the robot's camera, taken at `ns`.
    pub fn jpeg(ns: u64, jpeg: &[u8]) -> Self {
        use base64::Engine;
        CompressedImage {
            timestamp: Time::of_ns(ns),
            frame_id: CAMERA,
            data: base64::engine::general_purpose::STANDARD.encode(jpeg),
            format: "jpeg",
        }
    }

    /// The same image from the camera frame `frame_id`.
    pub fn in_frame(self, frame_id: &'static str) -> Self {
        CompressedImage { frame_id, ..self }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

impl Color {
    /// From `#rrggbb` and an opacity; grey if the text is no such colour.
    pub fn hex(text: &str, a: f64) -> Color {
        let byte = |i: usize| {
            text.get(i..i + 2)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                // Three decimals: as exact as a byte, shorter in JSON.
                .map_or(0.5, |b| (b as f64 / 255.0 * 1000.0).round() / 1000.0)
        };
        Color {
            r: byte(1),
            g: byte(3),
            b: byte(5),
            a,
        }
    }
}

/// `foxglove.SceneUpdate` (`/scene`): entities to add or replace, by id.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct SceneUpdate {
    pub deletions: Vec<SceneEntityDeletion>,
    pub entities: Vec<SceneEntity>,
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct SceneEntityDeletion {
    pub timestamp: Time,
    /// 0: the entity `id`; 1: all.
    pub r#type: u8,
    pub id: String,
}

/// One thing in the scene, made of primitives; it replaces any earlier one with its `id`.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: &'static str,
    pub id: String,
    pub lifetime: Duration,
    pub frame_locked: bool,
    pub metadata: Vec<KeyValuePair>,
    pub arrows: Vec<Unused>,
    pub cubes: Vec<CubePrimitive>,
    pub spheres: Vec<SpherePrimitive>,
    pub cylinders: Vec<Unused>,
    pub lines: Vec<LinePrimitive>,
    pub triangles: Vec<TriangleListPrimitive>,
    pub texts: Vec<Unused>,
    pub models: Vec<Unused>,
}

impl SceneEntity {
    /// An empty entity `id` in `map` at `ns`, until replaced.
    pub fn new(id: &str, ns: u64) -> SceneEntity {
        SceneEntity {
            timestamp: Time::of_ns(ns),
            frame_id: MAP,
            id: id.into(),
            lifetime: Duration::FOREVER,
            frame_locked: false,
            metadata: Vec::new(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }
    }
}

/// A primitive kind tracksight does not draw (always an empty list).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct Unused {}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct KeyValuePair {
    pub key: String,
    pub value: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct CubePrimitive {
    pub pose: FoxglovePose,
    pub size: Vector3,
    pub color: Color,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct SpherePrimitive {
    pub pose: FoxglovePose,
    pub size: Vector3,
    pub color: Color,
}

/// Points joined by a line: `type` 0 a strip through them, 1 a loop, 2 pairs.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct LinePrimitive {
    pub r#type: u8,
    pub pose: FoxglovePose,
    /// Width (m, or pixels when `scale_invariant`).
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Vector3>,
    pub color: Color,
    /// One per point, or none (then `color`).
    pub colors: Vec<Color>,
    /// The order the points are joined in, or none (then as listed).
    pub indices: Vec<u32>,
}

/// Triangles: each three `indices` (or, without indices, each three points) are one.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct TriangleListPrimitive {
    pub pose: FoxglovePose,
    pub points: Vec<Vector3>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}
