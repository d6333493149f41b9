//! Traversability at a glance (seed 4.6): a network that looks at the depth image in front
//! of the robot and its roll and pitch and says whether the robot can drive the next metre,
//! trained on physics.
//!
//! - [`net`]: the network, its gradients and Adam, by hand.
//! - [`data`]: labelled samples and the dataset file `collect` writes.
//! - [`train`]: training with early stopping, evaluation, the learning curve, the model file.
//!
//! Inputs are normalised as the seed did: depth clipped to 0..4 m and divided by 4 (a pixel
//! with no return stays 0, as a Kinect reports it), roll and pitch clipped to +-40 degrees
//! and mapped to 0..1.

pub mod data;
pub mod net;
pub mod train;

#[cfg(test)]
mod tests;

pub use data::{Dataset, Sample};
pub use net::{Arch, Net};
pub use train::{Evaluation, Model, TrainParams, TrainReport};

/// Depth the network sees at most (m); farther is clipped (seed: 4 m).
pub const DEPTH_CLIP_M: f32 = 4.0;
/// Roll and pitch the network sees at most (degrees); beyond is clipped (seed: 40).
pub const ATTITUDE_CLIP_DEG: f32 = 40.0;
/// Camera image size the network takes `[width, height]` (the seed's Kinect image, and the
/// robot description's default depth camera).
pub const CAMERA: [usize; 2] = [64, 48];
/// How far ahead a sample's goal lies (m): "traversable within the next metre".
pub const LOOKAHEAD_M: f64 = 1.0;

/// The network's image: `depth_mm` (a `CAMERA`-sized image, 0 = no return) clipped,
/// normalised and averaged `arch.downsample`-square. `None` when the image is not the
/// camera size the network was trained on.
pub fn encode_image(
    arch: &Arch,
    width: usize,
    height: usize,
    depth_mm: &[u16],
) -> Option<Vec<f32>> {
    if [width, height] != CAMERA || depth_mm.len() != width * height {
        return None;
    }
    let s = arch.downsample;
    let [w, h] = arch.input;
    if w * s > width || h * s > height {
        return None;
    }
    let norm = |mm: u16| (mm as f32 / 1000.0).min(DEPTH_CLIP_M) / DEPTH_CLIP_M;
    let mut out = vec![0f32; w * h];
    let k = 1.0 / (s * s) as f32;
    for y in 0..h {
        for x in 0..w {
            let mut sum = 0.0;
            for dy in 0..s {
                for dx in 0..s {
                    sum += norm(depth_mm[(y * s + dy) * width + x * s + dx]);
                }
            }
            out[y * w + x] = sum * k;
        }
    }
    Some(out)
}

/// The files here (dataset, model) are a 6-byte magic, one line of JSON, then binary: the
/// header read and the body, or `None` without the magic, `Some(Err)` when the header is not
/// one line of the JSON expected.
fn read_file<'a, H: serde::de::DeserializeOwned>(
    b: &'a [u8],
    magic: &[u8; 6],
) -> Option<Result<(H, &'a [u8]), String>> {
    let rest = b.strip_prefix(magic.as_slice())?;
    let Some(nl) = memchr::memchr(b'\n', rest) else {
        return Some(Err("no end of line after the header".into()));
    };
    Some(
        serde_json::from_slice(&rest[..nl])
            .map(|h| (h, &rest[nl + 1..]))
            .map_err(|e| e.to_string()),
    )
}

/// A file's start: `magic`, `header` as one line of JSON.
fn file_start(magic: &[u8; 6], header: &impl serde::Serialize) -> Vec<u8> {
    let mut b = magic.to_vec();
    // Plain data: serialises.
    b.extend(serde_json::to_vec(header).unwrap_or_default());
    b.push(b'\n');
    b
}

/// Roll and pitch (rad) as the network takes them.
pub fn encode_attitude(roll: f64, pitch: f64) -> [f32; 2] {
    let c = ATTITUDE_CLIP_DEG as f64;
    let n = |a: f64| ((a.to_degrees().clamp(-c, c) + c) / (2.0 * c)) as f32;
    [n(roll), n(pitch)]
}
