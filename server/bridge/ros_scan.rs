//! ROS depth sensing as rosbridge sends it (JSON; `uint8[]` as base64): a
//! `sensor_msgs/PointCloud2` of the depth camera, or the robot's own
//! `grid_map_msgs/GridMap` (its `elevation` layer), for the live map.

use crate::mapping::scan::GridPatch;
use serde_json::Value;

/// A cloud as the robot sent it: its frame, stamp and points in that frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RosCloud {
    pub frame_id: String,
    pub t: f64,
    pub points: Vec<[f32; 3]>,
}

/// Points of a `sensor_msgs/PointCloud2` (x, y, z as FLOAT32 or FLOAT64) in its own
/// frame, with that frame's name ([`crate::bridge::ros_tf::place`] puts them in the
/// robot's). NaN points (no return) are dropped.
pub fn point_cloud2(msg: &Value, fallback_t: f64) -> Result<RosCloud, String> {
    use base64::Engine;
    let n = |k: &str| {
        msg[k]
            .as_u64()
            .ok_or_else(|| format!("PointCloud2: no `{k}`"))
    };
    let (width, height, step) = (n("width")?, n("height")?, n("point_step")? as usize);
    if msg["is_bigendian"].as_bool() == Some(true) {
        return Err("PointCloud2: big-endian clouds are not read".into());
    }
    let field = |name: &str| -> Result<(usize, u64), String> {
        msg["fields"]
            .as_array()
            .and_then(|f| f.iter().find(|f| f["name"] == name))
            .and_then(|f| Some((f["offset"].as_u64()? as usize, f["datatype"].as_u64()?)))
            .ok_or_else(|| format!("PointCloud2: no field `{name}`"))
    };
    let (fx, fy, fz) = (field("x")?, field("y")?, field("z")?);
    for (name, (off, ty)) in [("x", fx), ("y", fy), ("z", fz)] {
        let size = match ty {
            7 => 4,
            8 => 8,
            _ => {
                return Err(format!(
                "PointCloud2: field `{name}` has datatype {ty} (expected 7 FLOAT32 or 8 FLOAT64)"
            ))
            }
        };
        if off + size > step {
            return Err(format!(
                "PointCloud2: field `{name}` ends past point_step {step}"
            ));
        }
    }
    let data = base64::engine::general_purpose::STANDARD
        .decode(
            msg["data"]
                .as_str()
                .ok_or("PointCloud2: `data` is not base64 text")?,
        )
        .map_err(|e| format!("PointCloud2: data: {e}"))?;
    let count = (width * height) as usize;
    if step == 0 || data.len() < count * step {
        return Err(format!(
            "PointCloud2: {} bytes of data for {count} points of {step} bytes",
            data.len()
        ));
    }
    let read = |p: &[u8], (off, ty): (usize, u64)| -> f32 {
        if ty == 7 {
            f32::from_le_bytes([p[off], p[off + 1], p[off + 2], p[off + 3]])
        } else {
            let mut b = [0u8; 8];
            b.copy_from_slice(&p[off..off + 8]);
            f64::from_le_bytes(b) as f32
        }
    };
    let points = data
        .chunks_exact(step)
        .take(count)
        .map(|p| [read(p, fx), read(p, fy), read(p, fz)])
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .collect();
    Ok(RosCloud {
        frame_id: msg["header"]["frame_id"].as_str().unwrap_or("").to_string(),
        t: stamp(&msg["header"]["stamp"]).unwrap_or(fallback_t),
        points,
    })
}

/// The `elevation` layer of a `grid_map_msgs/GridMap` in the map frame: rows along -x and
/// columns along -y from the map's +x +y corner, column-major, a circular buffer starting
/// at (`outer_start_index`, `inner_start_index`), as grid_map stores it.
pub fn grid_map(msg: &Value, fallback_t: f64) -> Result<GridPatch, String> {
    let info = &msg["info"];
    let res = info["resolution"]
        .as_f64()
        .filter(|r| r.is_finite() && *r > 0.0)
        .ok_or("GridMap: no positive `info.resolution`")?;
    let (lx, ly) = (
        info["length_x"]
            .as_f64()
            .ok_or("GridMap: no `info.length_x`")?,
        info["length_y"]
            .as_f64()
            .ok_or("GridMap: no `info.length_y`")?,
    );
    let (cx, cy) = (
        info["pose"]["position"]["x"].as_f64().unwrap_or(0.0),
        info["pose"]["position"]["y"].as_f64().unwrap_or(0.0),
    );
    let layer = msg["layers"]
        .as_array()
        .and_then(|l| l.iter().position(|n| n == "elevation"))
        .ok_or("GridMap: no `elevation` layer")?;
    let arr = &msg["data"][layer];
    let dims = arr["layout"]["dim"]
        .as_array()
        .ok_or("GridMap: the elevation layer has no layout")?;
    if dims.len() != 2 {
        return Err("GridMap: expected a two-dimensional layout".into());
    }
    let size = |d: &Value| d["size"].as_u64().unwrap_or(0) as usize;
    let column_major = dims[0]["label"] != "row_index";
    let (cols, rows) = if column_major {
        (size(&dims[0]), size(&dims[1]))
    } else {
        (size(&dims[1]), size(&dims[0]))
    };
    let data: Vec<f32> = arr["data"]
        .as_array()
        .ok_or("GridMap: the elevation layer has no data")?
        .iter()
        .map(|v| v.as_f64().map_or(f32::NAN, |v| v as f32))
        .collect();
    if rows == 0 || cols == 0 || data.len() != rows * cols {
        return Err(format!(
            "GridMap: {} values for {rows} x {cols} cells",
            data.len()
        ));
    }
    let (r0, c0) = (
        msg["outer_start_index"].as_u64().unwrap_or(0) as usize % rows,
        msg["inner_start_index"].as_u64().unwrap_or(0) as usize % cols,
    );
    // Our patch: +x along, +y up, from the cell at the map's -x -y corner.
    let (nx, ny) = (rows, cols);
    let mut heights = vec![f32::NAN; nx * ny];
    for r in 0..rows {
        for c in 0..cols {
            let v = if column_major {
                data[c * rows + r]
            } else {
                data[r * cols + c]
            };
            // Unwrapped index: 0 at +x, +y.
            let (ru, cu) = ((r + rows - r0) % rows, (c + cols - c0) % cols);
            let (i, j) = (rows - 1 - ru, cols - 1 - cu);
            heights[j * nx + i] = v;
        }
    }
    Ok(GridPatch {
        t: stamp(&msg["info"]["header"]["stamp"]).unwrap_or(fallback_t),
        origin: [cx - lx / 2.0 + res / 2.0, cy - ly / 2.0 + res / 2.0],
        resolution: res,
        nx,
        ny,
        heights,
    })
}

/// A rosbridge message sent with `"compression": "cbor"` (a binary frame) as the JSON it
/// stands for: byte strings (`uint8[]`) as base64 text, as the JSON protocol sends them,
/// and RFC 8746 little-endian typed arrays (rosbridge's numeric arrays) as arrays.
pub fn cbor_json(bytes: &[u8]) -> Result<Value, String> {
    let v: ciborium::Value = ciborium::from_reader(bytes).map_err(|e| format!("CBOR: {e}"))?;
    to_json(v, 0)
}

fn to_json(v: ciborium::Value, depth: usize) -> Result<Value, String> {
    use base64::Engine;
    use ciborium::Value as C;
    if depth > 64 {
        return Err("CBOR: nested more than 64 deep".into());
    }
    Ok(match v {
        C::Null => Value::Null,
        C::Bool(b) => Value::Bool(b),
        C::Text(t) => Value::String(t),
        C::Float(f) => serde_json::Number::from_f64(f).map_or(Value::Null, Value::Number),
        C::Integer(i) => {
            let i = i128::from(i);
            match (i64::try_from(i), u64::try_from(i)) {
                (Ok(v), _) => Value::from(v),
                (_, Ok(v)) => Value::from(v),
                _ => Value::from(i as f64),
            }
        }
        C::Bytes(b) => Value::String(base64::engine::general_purpose::STANDARD.encode(b)),
        C::Tag(tag, inner) => match *inner {
            C::Bytes(b) => typed_array(tag, &b)?,
            other => to_json(other, depth + 1)?,
        },
        C::Array(a) => Value::Array(
            a.into_iter()
                .map(|v| to_json(v, depth + 1))
                .collect::<Result<_, _>>()?,
        ),
        C::Map(m) => {
            let mut o = serde_json::Map::new();
            for (k, v) in m {
                let C::Text(k) = k else {
                    return Err("CBOR: a map key that is not text".into());
                };
                o.insert(k, to_json(v, depth + 1)?);
            }
            Value::Object(o)
        }
        _ => return Err("CBOR: an item rosbridge does not send".into()),
    })
}

/// An RFC 8746 typed array (the little-endian ones and bytes) as a JSON array.
fn typed_array(tag: u64, b: &[u8]) -> Result<Value, String> {
    fn each<const N: usize>(b: &[u8], f: impl Fn([u8; N]) -> Value) -> Result<Value, String> {
        if b.len() % N != 0 {
            return Err(format!(
                "CBOR: a typed array of {} bytes is not whole {N}-byte items",
                b.len()
            ));
        }
        Ok(Value::Array(
            b.chunks_exact(N)
                .map(|c| {
                    let mut a = [0u8; N];
                    a.copy_from_slice(c);
                    f(a)
                })
                .collect(),
        ))
    }
    let float = |f: f64| serde_json::Number::from_f64(f).map_or(Value::Null, Value::Number);
    match tag {
        64 | 68 => each::<1>(b, |a| Value::from(a[0])),
        72 => each::<1>(b, |a| Value::from(a[0] as i8)),
        69 => each::<2>(b, |a| Value::from(u16::from_le_bytes(a))),
        77 => each::<2>(b, |a| Value::from(i16::from_le_bytes(a))),
        70 => each::<4>(b, |a| Value::from(u32::from_le_bytes(a))),
        78 => each::<4>(b, |a| Value::from(i32::from_le_bytes(a))),
        71 => each::<8>(b, |a| Value::from(u64::from_le_bytes(a))),
        79 => each::<8>(b, |a| Value::from(i64::from_le_bytes(a))),
        85 => each::<4>(b, |a| float(f32::from_le_bytes(a) as f64)),
        86 => each::<8>(b, |a| float(f64::from_le_bytes(a))),
        _ => Err(format!(
            "CBOR: typed array tag {tag} is not one rosbridge sends"
        )),
    }
}

/// A ROS 1 (`secs`, `nsecs`) or ROS 2 (`sec`, `nanosec`) stamp, if set.
pub(crate) fn stamp(s: &Value) -> Option<f64> {
    let secs = s["secs"].as_f64().or(s["sec"].as_f64())?;
    let nsecs = s["nsecs"].as_f64().or(s["nanosec"].as_f64()).unwrap_or(0.0);
    let t = secs + nsecs * 1e-9;
    (t > 0.0).then_some(t)
}

#[cfg(test)]
mod tests;
