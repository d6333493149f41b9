//! JSON schemas generated from the wire types: one per MCAP channel (what a recording
//! declares), and the whole protocol (`docs/protocol.schema.json`, checked by a test to be
//! up to date). Draft-07 with every subschema inlined; a channel's rewritten to the rules
//! of Foxglove's parser ([`super::foxglove`]).

use super::foxglove::msgs;
use super::*;
use schemars::generate::SchemaSettings;
use std::sync::LazyLock;

/// An MCAP channel: its topic, the schema's name and the JSON schema of its messages.
#[derive(Debug, Clone, PartialEq)]
pub struct Topic {
    pub name: &'static str,
    pub schema_name: &'static str,
    pub schema: String,
}

/// Every channel a recording has, in channel order.
pub fn topics() -> &'static [Topic] {
    static TOPICS: LazyLock<Vec<Topic>> = LazyLock::new(|| {
        vec![
            topic::<Telemetry>("/telemetry", "tracksight.Telemetry", Some("telemetry")),
            topic::<CmdRecord>("/cmd", "tracksight.Command", Some("cmd")),
            topic::<PredictionMsg>("/prediction", "tracksight.Prediction", Some("prediction")),
            topic::<AlertMsg>("/alert", "tracksight.Alert", Some("alert")),
            topic::<PlanStatus>("/plan", "tracksight.Plan", Some("plan")),
            topic::<TerrainClass>(
                "/terrain_class",
                "tracksight.TerrainClass",
                Some("terrain_class"),
            ),
            topic::<SlipStatus>("/adrc", "tracksight.Adrc", Some("adrc")),
            topic::<Control>("/control", "tracksight.Control", Some("control")),
            topic::<ModeMsg>("/mode", "tracksight.Mode", Some("mode")),
            topic::<ErrorMsg>("/error", "tracksight.Error", Some("error")),
            topic::<PoseInFrame>("/pose", "foxglove.PoseInFrame", None),
            topic::<msgs::FrameTransform>("/tf", "foxglove.FrameTransform", None),
            topic::<msgs::SceneUpdate>("/scene", "foxglove.SceneUpdate", None),
            topic::<msgs::CompressedImage>("/camera", "foxglove.CompressedImage", None),
            topic::<msgs::CompressedImage>("/camera/rear", "foxglove.CompressedImage", None),
            topic::<MapTiles>("/map", "tracksight.MapTiles", Some("map_tiles")),
            topic::<super::TraversabilityMsg>(
                "/traversability",
                "tracksight.Traversability",
                Some("traversability"),
            ),
            topic::<super::foxglove::sensing::RawImage>("/depth", "foxglove.RawImage", None),
            topic::<super::foxglove::frames::CameraCalibration>(
                "/depth/calibration",
                "foxglove.CameraCalibration",
                None,
            ),
            topic::<super::foxglove::sensing::Grid>("/grid", "foxglove.Grid", None),
            topic::<crate::runtime::mission::MissionMsg>(
                "/mission",
                "tracksight.Mission",
                Some("mission"),
            ),
            topic::<MarkRecord>("/mark", "tracksight.Mark", Some("mark")),
        ]
    });
    &TOPICS
}

fn settings() -> SchemaSettings {
    SchemaSettings::draft07().with(|s| {
        s.inline_subschemas = true;
    })
}

fn topic<T: JsonSchema>(name: &'static str, schema_name: &'static str, tag: Option<&str>) -> Topic {
    Topic {
        name,
        schema_name,
        schema: super::foxglove::schema(&message_schema::<T>(schema_name, tag)).to_string(),
    }
}

/// The schema of `T` as a message: titled, and with its `type` tag when it has one.
pub fn message_schema<T: JsonSchema>(title: &str, tag: Option<&str>) -> Value {
    let mut s: Value = settings()
        .for_serialize()
        .into_generator()
        .into_root_schema_for::<T>()
        .to_value();
    if let Some(o) = s.as_object_mut() {
        o.remove("$schema");
        o.insert("title".into(), title.into());
        if let Some(tag) = tag {
            add_tag(o, tag);
        }
    }
    s
}

/// Adds the `type` property (a constant) to an object schema, or to each alternative.
fn add_tag(o: &mut serde_json::Map<String, Value>, tag: &str) {
    for key in ["anyOf", "oneOf"] {
        if let Some(Value::Array(alts)) = o.get_mut(key) {
            for a in alts.iter_mut().filter_map(Value::as_object_mut) {
                add_tag(a, tag);
            }
            return;
        }
    }
    let props = o
        .entry("properties")
        .or_insert_with(|| Value::Object(Default::default()));
    if let Some(p) = props.as_object_mut() {
        p.insert(
            "type".into(),
            serde_json::json!({"type": "string", "const": tag}),
        );
    }
    let required = o.entry("required").or_insert_with(|| Value::Array(vec![]));
    if let Some(r) = required.as_array_mut() {
        r.insert(0, "type".into());
    }
}

/// The whole protocol: what clients send and what the server sends.
pub fn protocol() -> Value {
    fn reads<T: JsonSchema>() -> Value {
        settings()
            .into_generator()
            .into_root_schema_for::<T>()
            .to_value()
    }
    fn writes<T: JsonSchema>() -> Value {
        settings()
            .for_serialize()
            .into_generator()
            .into_root_schema_for::<T>()
            .to_value()
    }
    let (client, server) = (reads::<ClientMsg>(), writes::<ServerMsg>());
    let replay_client = reads::<super::replay::ReplayClientMsg>();
    let replay_server = writes::<super::replay::ReplayServerMsg>();
    serde_json::json!({
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": "tracksight /ws protocol",
        "description": format!("Protocol version {PROTOCOL_VERSION}. JSON text frames with a `type` field. Generated from server/protocol by `UPDATE_SCHEMA=1 cargo test --lib protocol`."),
        "definitions": {
            "client_to_server": strip(client),
            "server_to_client": strip(server),
            "replay_client_to_server": strip(replay_client),
            "replay_server_to_client": strip(replay_server),
        }
    })
}

fn strip(mut v: Value) -> Value {
    if let Some(o) = v.as_object_mut() {
        o.remove("$schema");
    }
    v
}
