use super::*;
use base64::Engine;
use serde_json::json;

#[test]
fn a_point_cloud_reads_its_points_and_frame_and_bad_ones_are_refused() {
    let pts: Vec<[f32; 3]> = vec![[1.0, 0.0, 0.1], [2.0, 0.5, f32::NAN], [3.0, -0.5, 0.2]];
    let mut bytes = Vec::new();
    for p in &pts {
        for v in p {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes.extend_from_slice(&[0u8; 4]);
    }
    let msg = json!({
        "header": {"frame_id": "base_link", "stamp": {"secs": 12, "nsecs": 500000000}},
        "height": 1, "width": 3, "is_bigendian": false, "point_step": 16, "row_step": 48,
        "fields": [
            {"name": "x", "offset": 0, "datatype": 7, "count": 1},
            {"name": "y", "offset": 4, "datatype": 7, "count": 1},
            {"name": "z", "offset": 8, "datatype": 7, "count": 1}
        ],
        "data": base64::engine::general_purpose::STANDARD.encode(&bytes), "is_dense": false
    });
    let c = point_cloud2(&msg, 0.0).unwrap();
    assert_eq!(c.points, vec![[1.0, 0.0, 0.1], [3.0, -0.5, 0.2]]);
    assert_eq!((c.frame_id.as_str(), c.t), ("base_link", 12.5));
    let mut short = msg.clone();
    short["width"] = json!(4);
    assert!(point_cloud2(&short, 0.0)
        .unwrap_err()
        .contains("bytes of data"));
    let mut ints = msg.clone();
    ints["fields"][2]["datatype"] = json!(4);
    assert!(point_cloud2(&ints, 0.0).unwrap_err().contains("datatype 4"));
}

#[test]
fn cbor_frames_read_as_the_json_they_stand_for() {
    use ciborium::Value as C;
    let cloud = C::Map(vec![
        (C::Text("op".into()), C::Text("publish".into())),
        (C::Text("topic".into()), C::Text("/points".into())),
        (
            C::Text("msg".into()),
            C::Map(vec![
                (C::Text("data".into()), C::Bytes(vec![1, 2, 3])),
                (C::Text("width".into()), C::Integer(3.into())),
                (
                    C::Text("elevation".into()),
                    C::Tag(
                        85,
                        Box::new(C::Bytes(
                            [1.5f32, -2.0]
                                .iter()
                                .flat_map(|f| f.to_le_bytes())
                                .collect(),
                        )),
                    ),
                ),
            ]),
        ),
    ]);
    let mut bytes = Vec::new();
    ciborium::into_writer(&cloud, &mut bytes).unwrap();
    let v = cbor_json(&bytes).unwrap();
    assert_eq!(v["op"], "publish");
    assert_eq!(v["msg"]["data"], "AQID", "bytes as base64, as in JSON");
    assert_eq!(v["msg"]["width"], 3);
    assert_eq!(v["msg"]["elevation"], json!([1.5, -2.0]));
    assert!(cbor_json(&[0xff, 0x00]).is_err());
}

#[test]
fn a_grid_map_is_unwrapped_into_the_map_frame() {
    // 2 rows (x) x 3 columns (y), 1 m cells, centred at (10, 20): row 0 at +x, column
    // 0 at +y. Column-major data with value 10 * row + column.
    let (rows, cols) = (2usize, 3usize);
    let mut data = vec![0.0; rows * cols];
    for c in 0..cols {
        for r in 0..rows {
            data[c * rows + r] = (10 * r + c) as f64;
        }
    }
    let msg = json!({
        "info": {"resolution": 1.0, "length_x": 2.0, "length_y": 3.0,
                 "pose": {"position": {"x": 10.0, "y": 20.0, "z": 0.0}}},
        "layers": ["elevation", "variance"],
        "data": [{"layout": {"dim": [{"label": "column_index", "size": cols, "stride": 6},
                                     {"label": "row_index", "size": rows, "stride": 2}]},
                  "data": data}],
        "outer_start_index": 0, "inner_start_index": 0
    });
    let g = grid_map(&msg, 1.0).unwrap();
    assert_eq!((g.nx, g.ny, g.origin), (2, 3, [9.5, 19.0]));
    // Our (0, 0) is the -x -y corner: grid_map's last row and column.
    assert_eq!(g.heights[0], 12.0);
    // Our (1, 2), the +x +y corner: grid_map's (0, 0).
    assert_eq!(g.heights[2 * 2 + 1], 0.0);
    let mut none = msg.clone();
    none["layers"] = json!(["traversability"]);
    assert!(grid_map(&none, 1.0).unwrap_err().contains("elevation"));
}
