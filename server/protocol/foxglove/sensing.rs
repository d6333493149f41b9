//! What the robot saw, for Foxglove: its depth images (`/depth`, `foxglove.RawImage`,
//! 16-bit millimetres) and the live elevation map (`/grid`, `foxglove.Grid`: one float32
//! `elevation` field over the part of the map observed so far, NaN where unobserved).

use super::msgs::{FoxglovePose, Time, MAP};
use crate::mapping::depth::DepthFrame;
use crate::mapping::{Cell, ElevationMap};
use base64::Engine;
use schemars::JsonSchema;
use serde::Serialize;

use super::frames::DEPTH_CAMERA_OPTICAL;

/// `foxglove.RawImage`.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct RawImage {
    pub timestamp: Time,
    pub frame_id: &'static str,
    pub width: u32,
    pub height: u32,
    /// `16UC1`: depth in millimetres, 0 where nothing was returned.
    pub encoding: &'static str,
    /// Bytes a row.
    pub step: u32,
    #[schemars(extend("contentEncoding" = "base64"))]
    pub data: String,
}

impl RawImage {
    /// A depth image taken at `ns`.
    pub fn depth(ns: u64, f: &DepthFrame) -> RawImage {
        let bytes: Vec<u8> = f.depth_mm.iter().flat_map(|d| d.to_le_bytes()).collect();
        RawImage {
            timestamp: Time::of_ns(ns),
            frame_id: DEPTH_CAMERA_OPTICAL,
            width: f.width,
            height: f.height,
            encoding: "16UC1",
            step: 2 * f.width,
            data: base64::engine::general_purpose::STANDARD.encode(bytes),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct Vector2 {
    pub x: f64,
    pub y: f64,
}

/// `foxglove.PackedElementField`.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct PackedElementField {
    pub name: &'static str,
    pub offset: u32,
    /// Foxglove's `NumericType`: 7 is FLOAT32.
    pub r#type: u8,
}

/// `foxglove.Grid`.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Grid {
    pub timestamp: Time,
    pub frame_id: &'static str,
    /// The grid's corner (cell (0, 0)'s outer corner) in the map frame.
    pub pose: FoxglovePose,
    pub column_count: u32,
    pub cell_size: Vector2,
    pub row_stride: u32,
    pub cell_stride: u32,
    pub fields: Vec<PackedElementField>,
    #[schemars(extend("contentEncoding" = "base64"))]
    pub data: String,
}

impl Grid {
    /// The observed part of `map` (its bounding box of observed cells) as of `ns`; `None`
    /// while nothing is.
    pub fn elevation(ns: u64, map: &ElevationMap) -> Option<Grid> {
        let [nx, ny] = map.size();
        let (mut lo, mut hi) = ([usize::MAX; 2], [0usize; 2]);
        for j in 0..ny {
            for i in 0..nx {
                if matches!(map.cell(i, j), Cell::Known { .. }) {
                    lo = [lo[0].min(i), lo[1].min(j)];
                    hi = [hi[0].max(i), hi[1].max(j)];
                }
            }
        }
        if lo[0] > hi[0] {
            return None;
        }
        let cols = hi[0] - lo[0] + 1;
        let mut bytes = Vec::with_capacity(cols * (hi[1] - lo[1] + 1) * 4);
        for j in lo[1]..=hi[1] {
            for i in lo[0]..=hi[0] {
                let h = match map.cell(i, j) {
                    Cell::Known { height, .. } => height as f32,
                    _ => f32::NAN,
                };
                bytes.extend_from_slice(&h.to_le_bytes());
            }
        }
        let res = map.resolution();
        let [x, y] = map.center(lo[0], lo[1]);
        Some(Grid {
            timestamp: Time::of_ns(ns),
            frame_id: MAP,
            pose: FoxglovePose::at(x - res / 2.0, y - res / 2.0, 0.0, 0.0),
            column_count: cols as u32,
            cell_size: Vector2 { x: res, y: res },
            row_stride: 4 * cols as u32,
            cell_stride: 4,
            fields: vec![PackedElementField {
                name: "elevation",
                offset: 0,
                r#type: 7,
            }],
            data: base64::engine::general_purpose::STANDARD.encode(bytes),
        })
    }
}
