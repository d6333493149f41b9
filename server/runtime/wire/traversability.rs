//! The network's verdict on the wire: `traversability`, one per depth frame it judged.

use schemars::JsonSchema;
use serde::Serialize;

/// What the traversability network (seed 4.6) says of the metre straight ahead, beside
/// what physics says of the same drive.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct TraversabilityMsg {
    /// Server time (s).
    pub t: f64,
    /// Probability that the robot gets 1 m straight ahead (0..1).
    pub probability: f32,
    /// `probability >= threshold`.
    pub traversable: bool,
    pub threshold: f32,
    /// The ground it judged: the robot's footprint swept 1 m straight ahead, world corners
    /// (rear left, rear right, front right, front left), m.
    pub footprint: [[f64; 2]; 4],
    /// Physics on the same question (the predictor driving 1 m straight ahead from rest):
    /// `clear`, `blocked`, or `unknown` (unmapped ground, over budget).
    pub physics: String,
    /// Why physics says blocked: tipover, collision, stuck, off_map.
    pub physics_failure: Option<String>,
    /// The network and physics say the same (`None` when physics does not know).
    pub agree: Option<bool>,
    /// Depth frames judged, and frames the camera sent (at its rate) that the network did
    /// not see because it was still busy, since the server started.
    pub frames: u64,
    pub dropped: u64,
    /// Network inference time for this frame (ms).
    pub inference_ms: f64,
    /// The share of the depth image's pixels that returned a depth (0..1).
    pub returns: f32,
    /// Enough of the image returned (at least 25 %) for its verdict to mean anything: a
    /// camera pressed against a wall or blinded returns almost nothing, and then the
    /// dashboard greys the verdict out instead of showing it.
    pub usable: bool,
}
