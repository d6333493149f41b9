use super::*;
use crate::protocol::schema::{message_schema, topics};

#[test]
fn every_channel_schema_is_one_foxglove_parses() {
    for t in topics() {
        let s: Value = serde_json::from_str(&t.schema).unwrap();
        check(&s).unwrap_or_else(|e| panic!("{}: {e}\n{s}", t.name));
        assert_eq!(s["title"], t.schema_name, "{}", t.name);
    }
    // The generated schemas it rewrites are refused, so the check can fail: a nullable
    // type, a string enum of two shapes, a list of points, a root of variants.
    let raw = |s: Value| check(&s).unwrap_err();
    assert!(
        raw(message_schema::<crate::protocol::Telemetry>("t", None)).contains("type ["),
        "nullable"
    );
    // (A string enum whose variants have docs, as `Mode`'s: `ModeMsg` is refused first for
    // its nullable `change`.)
    let shapes = json!({"type": "object", "properties": {"mode": {"oneOf": [
        {"type": "string", "enum": ["manual", "assist"]},
        {"type": "string", "const": "auto", "description": "driving to a goal"}]}}});
    assert!(raw(shapes).contains("oneOf"));
    // Nullable fields (the first of them refused: `advice`, then `goal`).
    let plan = raw(message_schema::<crate::runtime::PlanStatus>("p", None));
    assert!(plan.contains(".advice") || plan.contains(".goal"), "{plan}");
    let points = json!({"type": "object", "properties": {"w": {"type": "array",
        "items": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}}}});
    assert!(raw(points.clone()).contains("array items"));
    check(&schema(&points)).unwrap();
    assert!(
        raw(message_schema::<crate::protocol::PredictionMsg>("p", None)).contains("not \"object\"")
    );
}

#[test]
fn the_rewrite_keeps_what_a_field_may_hold() {
    let find = |name: &str| -> Value {
        serde_json::from_str(&topics().iter().find(|t| t.name == name).unwrap().schema).unwrap()
    };
    let telemetry = find("/telemetry");
    let props = &telemetry["properties"];
    // A nullable field keeps its type and is optional; an always-there one is required.
    assert_eq!(props["age_ms"]["type"], "integer");
    let required = telemetry["required"].as_array().unwrap();
    assert!(!required.contains(&json!("age_ms")));
    assert!(required.contains(&json!("cmd")) && required.contains(&json!("type")));
    // String enums of several shapes are one enum of every value.
    let modes = props["mode"]["enum"].as_array().unwrap();
    assert_eq!(
        modes,
        &vec![json!("manual"), json!("assist"), json!("auto")]
    );
    assert_eq!(props["cmd_source"]["enum"].as_array().unwrap().len(), 11);
    // A list of points is a list of objects; a single point stays two numbers.
    let plan = find("/plan");
    assert_eq!(
        plan["properties"]["waypoints"]["items"]["required"],
        json!(["x", "y"])
    );
    assert_eq!(plan["properties"]["goal"]["type"], "array");
    // The prediction's variants are one object, the tag an enum of both, and a field only
    // one variant has is optional.
    let prediction = find("/prediction");
    assert_eq!(
        prediction["properties"]["type"]["enum"],
        json!(["prediction"])
    );
    let preq = prediction["required"].as_array().unwrap();
    assert!(preq.contains(&json!("verdict")) && !preq.contains(&json!("suggestion")));
    // The robot's own extras are objects of anything.
    assert_eq!(props["battery"]["type"], "object");
}

#[test]
fn messages_drop_nulls_and_write_points_as_objects_and_replay_undoes_the_points() {
    let wire_form = json!({
        "type": "plan", "goal": [1.0, 2.0], "next": null,
        "waypoints": [[0.0, 0.0], [0.5, 0.5]],
        "path": [[0.0, 0.0, 1.0]], "names": ["a"], "empty": [],
        "nested": {"x": null, "list": [{"t": 1, "x": 2, "y": 3}]}
    });
    let recorded = message(wire_form.clone());
    assert_eq!(
        recorded,
        json!({
            "type": "plan", "goal": [1.0, 2.0],
            "waypoints": [{"x": 0.0, "y": 0.0}, {"x": 0.5, "y": 0.5}],
            "path": [{"x": 0.0, "y": 0.0, "z": 1.0}], "names": ["a"], "empty": [],
            "nested": {"list": [{"t": 1, "x": 2, "y": 3}]}
        })
    );
    let back = wire(recorded);
    assert_eq!(back["waypoints"], wire_form["waypoints"]);
    assert_eq!(back["path"], wire_form["path"]);
    assert_eq!(back["goal"], wire_form["goal"]);
    assert_eq!(back["nested"]["list"], wire_form["nested"]["list"]);
    assert!(back.get("next").is_none());
}

#[test]
fn the_one_pass_text_rewrite_matches_the_value_rewrite() {
    let cases = [
        json!({"a": null, "b": 1, "c": {"d": null}, "e": [null, {"f": null, "g": "x\\\"null,}"}]}),
        json!({"only": null}),
        json!({"first": null, "second": [1.5, -2e-3], "third": null}),
        json!({"s": "a\\", "t": true, "pts": [[1.0, 2.0]]}),
        json!([{"k": null}, 3, "null"]),
        json!({}),
    ];
    for v in cases {
        let text = serde_json::to_vec(&v).unwrap();
        let got: Value = serde_json::from_slice(&message_text(&text)).unwrap();
        assert_eq!(got, message(v.clone()), "{v}");
    }
    // Not compact JSON: left as it was.
    assert_eq!(message_text(b"{\"a\": nul"), b"{\"a\": nul".to_vec());
    assert_eq!(message_text(b"{\"a\":1}}"), b"{\"a\":1}}".to_vec());
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 2000, ..Default::default() })]

    /// On any JSON (strings with quotes, escapes and `:null,}` in them included), the
    /// one-pass rewrite of the text is the rewrite of the value.
    #[test]
    fn the_text_rewrite_is_the_value_rewrite_on_any_json(v in crate::protocol::tests::any_json()) {
        let text = serde_json::to_vec(&v).unwrap();
        let got: Value = serde_json::from_slice(&message_text(&text)).unwrap();
        proptest::prop_assert_eq!(got, message(v));
    }
}

#[test]
fn a_camera_frame_is_a_compressed_image_in_base64() {
    use base64::Engine;
    let jpeg = [0xff, 0xd8, 0xff, 0xe0, 0, 16, b'J', b'F', b'I', b'F'];
    let m = msgs::CompressedImage::jpeg(1_500_000_000, &jpeg);
    assert_eq!((m.format, m.frame_id), ("jpeg", "camera"));
    assert_eq!(m.timestamp.sec, 1);
    let back = base64::engine::general_purpose::STANDARD
        .decode(&m.data)
        .unwrap();
    assert_eq!(back, jpeg);
    let camera = topics().iter().find(|t| t.name == "/camera").unwrap();
    let s: Value = serde_json::from_str(&camera.schema).unwrap();
    assert_eq!(s["properties"]["data"]["contentEncoding"], "base64");
    assert_eq!(s["title"], "foxglove.CompressedImage");
}
