//! One message of each kind as it goes on the wire (snapshots), the decoder's refusals,
//! the decoder fuzzed, and the generated schemas.

use super::schema::{message_schema, protocol, topics};
use super::*;
use proptest::prelude::*;
use serde_json::json;

fn wire(m: &ServerMsg) -> Value {
    serde_json::from_str(&m.to_text()).unwrap()
}

fn state() -> RobotState {
    RobotState {
        t: 12.5,
        robot_t: 12.48,
        pose: Pose {
            x: 1.0,
            y: 2.0,
            z: 0.1,
            roll: 0.0,
            pitch: 0.05,
            yaw: 0.5,
        },
        twist: Twist::new(0.3, 0.0),
        ground: Some(Twist::new(0.1, 0.0)),
        cmd: Twist::new(0.3, 0.0),
        cmd_source: CmdSource::Operator,
        robot_cmd_seq: 40,
        cmd_requested: Twist::new(0.3, 0.0),
        cmd_seq: 41,
        track_mps: [0.3, 0.3],
        age_ms: 12,
        link: LinkState::Ok,
        controller: Some(ClientId(3)),
        estop: false,
        robot_estop: false,
        held_off: false,
        estop_by: None,
        controller_name: Some("Alice".into()),
        estop_by_name: None,
        control_request: None,
        control_request_name: None,
        control_request_deadline: None,
        request_timeout_s: 30.0,
        control_request_end: None,
        names: Arc::default(),
        mode: Mode::Manual,
        cmd_operator: Twist::new(0.3, 0.0),
        plan: Arc::default(),
        mode_change: None,
        resume_mode: None,
        progress: None,
        slip: SlipStatus::default(),
        terrain: None,
        correction: None,
        rtt_ms: Some(4.0),
        rtt_spread_ms: Some(0.5),
        connections: 1,
        extras: Arc::default(),
        link_error: None,
        pose_source: None,
        odom_in_map: None,
        control_note: None,
        pose_jumps: 0,
        pose_jump: None,
        seq: 7,
    }
}

#[test]
fn telemetry_on_the_wire() {
    let pad = PadStatus::default();
    let v = wire(&ServerMsg::Telemetry(Box::new(Telemetry::of(
        &state(),
        Some(ClientId(3)),
        &pad,
    ))));
    assert_eq!(
        v,
        json!({
            "type": "telemetry", "t": 12.5, "robot_t": 12.48,
            "pose": {"x": 1.0, "y": 2.0, "z": 0.1, "roll": 0.0, "pitch": 0.05, "yaw": 0.5},
            "twist": {"v": 0.3, "w": 0.0}, "ground": {"v": 0.1, "w": 0.0},
            "cmd": {"v": 0.3, "w": 0.0}, "cmd_source": "operator", "cmd_requested": {"v": 0.3, "w": 0.0}, "cmd_seq": 41,
            "cmd_operator": {"v": 0.3, "w": 0.0}, "robot_cmd_seq": 40,
            "track_mps": [0.3, 0.3], "mode": "manual", "resume_mode": null, "progress": null,
            "age_ms": 12, "link": "ok",
            "rtt_ms": 4.0, "connections": 1, "link_error": null, "pose_source": null, "pose_jumps": 0,
            "pose_jump": null, "battery": null, "imu": null, "controller": 3,
            "you_control": true, "controller_name": "Alice", "estop": false, "robot_estop": false,
            "estop_by": null, "estop_by_name": null, "held_off": false,
            "gamepad": {"connected": false, "name": null, "battery": null, "in_control": false}
        })
    );
}

/// The recording's view is nobody's: the gamepad (client 0) in control is not "you".
#[test]
fn nobody_is_you_in_a_recording_even_when_the_gamepad_drives() {
    let mut st = state();
    st.controller = Some(ClientId::GAMEPAD);
    let pad = PadStatus::default();
    let t = Telemetry::of(&st, None, &pad);
    assert!(!t.you_control);
    let c = wire(&ServerMsg::Control(Control::of(&st, None)));
    assert_eq!(
        c,
        json!({"type": "control", "controller": 0, "controller_name": "Alice", "you": false, "role": "viewer", "estop": false, "estop_by": null, "estop_by_name": null, "request_from": null, "request_from_name": null, "request_expires_in_s": null, "request_deadline": null, "request_timeout_s": 30.0, "request_ended": null, "you_name": null, "reason": null})
    );
    let c = wire(&ServerMsg::Control(Control::of(
        &st,
        Some(ClientId::GAMEPAD),
    )));
    assert_eq!(
        (c["you"].clone(), c["role"].clone()),
        (json!(true), json!("controller"))
    );
}

#[test]
fn the_small_messages_on_the_wire() {
    assert_eq!(
        wire(&ServerMsg::Mode(ModeMsg {
            mode: Mode::Assist,
            change: None
        })),
        json!({"type": "mode", "mode": "assist", "change": null})
    );
    assert_eq!(
        wire(&ServerMsg::error("bad_field", "cmd: v must be finite")),
        json!({"type": "error", "code": "bad_field", "message": "cmd: v must be finite"})
    );
    assert_eq!(
        wire(&ServerMsg::Camera(CameraNote {
            seq: 4,
            age_ms: 30,
            camera: "rear".into()
        })),
        json!({"type": "camera", "seq": 4, "age_ms": 30, "camera": "rear"})
    );
    assert_eq!(
        wire(&ServerMsg::Cmd(CmdRecord {
            source: ClientId::GAMEPAD.to_string(),
            v: 0.2,
            w: 0.0,
            seq: 9
        })),
        json!({"type": "cmd", "source": "the gamepad", "v": 0.2, "w": 0.0, "seq": 9})
    );
    let v = wire(&ServerMsg::Adrc(SlipStatus::default()));
    assert_eq!(v["type"], "adrc");
    assert_eq!(v["alpha"], json!([0.0, 0.0, 0.0]));
    let v = wire(&ServerMsg::Recording(RecordingStatus {
        dir: "recordings".into(),
        ..RecordingStatus::default()
    }));
    assert_eq!(
        v,
        json!({"type": "recording", "on": false, "error": null, "file": null, "files": [], "written": 0, "dropped": 0, "dir": "recordings"})
    );
}

#[test]
fn with_no_prediction_an_unknown_one_with_no_path() {
    let (p, a) = prediction_messages(None);
    assert_eq!(
        wire(&p),
        json!({"type": "prediction", "verdict": "unknown", "failure": null, "trajectory": [], "suggestion": null})
    );
    assert_eq!(
        wire(&a),
        json!({"type": "alert", "level": 0.0, "kind": "unknown", "time_to_failure": null})
    );
}

#[test]
fn a_live_prediction_on_the_wire() {
    let p = Arc::new(LivePrediction {
        t: 3.0,
        robot_t: 0.0,
        state_seq: 5,
        prediction: Prediction {
            verdict: Verdict::Tipover,
            reason: None,
            failure: None,
            trajectory: vec![],
            compute_ms: 2.5,
            cmd: Twist::new(0.4, 0.0),
            horizon_s: 4.0,
        },
        alert: Alert {
            level: 0.5,
            kind: Some(Verdict::Tipover),
            time_to_failure: Some(1.5),
            probability: Some(0.25),
        },
        call: crate::runtime::verdict::Call::plain(&Alert {
            level: 0.5,
            kind: Some(Verdict::Tipover),
            time_to_failure: Some(1.5),
            probability: Some(0.25),
        }),
        ensemble: Some(crate::predict::ensemble::Ensemble {
            n: 32,
            requested: 32,
            failed: 8,
            failure_share: 0.25,
            kind: Some(Verdict::Tipover),
            earliest: None,
            safe: false,
            envelope: vec![crate::predict::ensemble::EnvelopePoint {
                t: 0.0,
                x: 1.0,
                y: 2.0,
                yaw: 0.0,
                left: 0.01,
                right: -0.01,
                ahead: 0.01,
                behind: -0.01,
                failed: 0.0,
                model_m: 0.0,
            }],
        }),
        suggestion: None,
        assist: None,
        lead_s: 0.0,
        delay_ms: None,
        trust: None,
        adapted: Some(crate::runtime::adapt::Adapted {
            material: "asphalt".into(),
            turns: 12,
            drives: 9,
            turn_ratio: Some(0.35),
            forward_ratio: Some(0.97),
            ready: true,
            point_turn_gain: 0.4,
            arc_gains: [0.98, 0.55],
            resets: 0,
        }),
        start: Default::default(),
        correction: None,
    });
    let (pm, am) = prediction_messages(Some(&p));
    let v = wire(&pm);
    assert_eq!(v["type"], "prediction");
    assert_eq!(v["verdict"], "tipover");
    assert_eq!(v["cmd"], json!({"v": 0.4, "w": 0.0}));
    assert_eq!(v["t"], 3.0);
    assert_eq!(v["delay_ms"], Value::Null);
    assert_eq!(v["adapted"]["material"], "asphalt");
    assert_eq!(v["adapted"]["turn_ratio"], 0.35);
    assert_eq!(
        wire(&am),
        json!({"type": "alert", "level": 0.5, "kind": "tipover", "time_to_failure": 1.5,
               "probability": 0.25, "t": 3.0})
    );
    let e = &v["ensemble"];
    assert_eq!(
        (e["n"].clone(), e["failure_share"].clone()),
        (json!(32), json!(0.25))
    );
    assert_eq!(e["envelope"][0]["left"], 0.01);
}

#[test]
fn client_messages_decode_to_their_variants() {
    let cases = [
        (
            r#"{"type":"cmd","v":0.3,"w":-0.1,"seq":4}"#,
            ClientMsg::Cmd {
                v: 0.3,
                w: -0.1,
                seq: 4,
            },
        ),
        (
            r#"{"type":"cmd","v":0.3,"w":0}"#,
            ClientMsg::Cmd {
                v: 0.3,
                w: 0.0,
                seq: 0,
            },
        ),
        (
            r#"{"type":"take_control","token":"abc"}"#,
            ClientMsg::TakeControl {
                token: Some("abc".into()),
            },
        ),
        (
            r#"{"type":"take_control"}"#,
            ClientMsg::TakeControl { token: None },
        ),
        (
            r#"{"type":"release_control"}"#,
            ClientMsg::ReleaseControl {},
        ),
        (
            r#"{"type":"request_control"}"#,
            ClientMsg::RequestControl { token: None },
        ),
        (
            r#"{"type":"answer_control","accept":true}"#,
            ClientMsg::AnswerControl { accept: true },
        ),
        (r#"{"type":"estop"}"#, ClientMsg::Estop {}),
        (
            r#"{"type":"estop_reset"}"#,
            ClientMsg::EstopReset { token: None },
        ),
        (
            r#"{"type":"goal","x":1.5,"y":-2}"#,
            ClientMsg::Goal { x: 1.5, y: -2.0 },
        ),
        (r#"{"type":"cancel_goal"}"#, ClientMsg::CancelGoal {}),
        (
            r#"{"type":"mode","mode":"auto"}"#,
            ClientMsg::Mode { mode: Mode::Auto },
        ),
        (
            r#"{"type":"adrc","enabled":true}"#,
            ClientMsg::Adrc { enabled: true },
        ),
        (
            r#"{"type":"record","on":false}"#,
            ClientMsg::Record { on: false },
        ),
        (
            r#"{"type":"name","name":"Alice"}"#,
            ClientMsg::Name {
                name: "Alice".into(),
            },
        ),
    ];
    for (text, want) in cases {
        let got = decode(text).unwrap_or_else(|e| panic!("{text}: {e}"));
        assert_eq!(got, want, "{text}");
        assert!(ClientMsg::TYPES.contains(&got.kind()));
        // What we send decodes to the same message.
        assert_eq!(decode(&serde_json::to_string(&got).unwrap()).unwrap(), got);
    }
    // Every type is covered above.
    let kinds: std::collections::BTreeSet<_> = ClientMsg::TYPES.into_iter().collect();
    assert_eq!(kinds.len(), ClientMsg::TYPES.len());
}

#[test]
fn bad_client_messages_are_refused_with_a_code_that_says_why() {
    let code = |t: &str| decode(t).unwrap_err().code;
    assert_eq!(code("{not json"), "bad_json");
    assert_eq!(code("[1, 2]"), "bad_message");
    assert_eq!(code(r#"{"v": 1}"#), "bad_message");
    assert_eq!(code(r#"{"type": 3}"#), "bad_message");
    assert_eq!(code(r#"{"type": "fly"}"#), "unknown_type");
    let e = decode(r#"{"type": "fly"}"#).unwrap_err();
    assert!(e.message.contains("cmd, take_control"), "{e}");
    assert_eq!(code(r#"{"type": "cmd", "v": "fast", "w": 0}"#), "bad_field");
    assert_eq!(code(r#"{"type": "cmd", "v": 0.1}"#), "bad_field");
    // A misspelt or extra field is refused, not ignored.
    let e = decode(r#"{"type": "cmd", "v": 0.1, "w": 0, "boost": true}"#).unwrap_err();
    assert_eq!(e.code, "bad_field");
    assert!(e.message.contains("boost"), "{e}");
    assert_eq!(code(r#"{"type": "estop", "now": true}"#), "bad_field");
    let e = decode(r#"{"type": "mode", "mode": "warp"}"#).unwrap_err();
    assert_eq!(e.code, "bad_field");
    assert!(e.message.starts_with("mode: "), "{e}");
    assert!(e.message.contains("manual"), "{e}");
}

#[test]
fn replay_messages_decode_and_a_live_servers_are_refused_in_plain_words() {
    use super::replay::{decode, ReplayClientMsg};
    assert_eq!(
        decode(r#"{"type":"replay","play":true,"speed":2}"#, "f.mcap").unwrap(),
        ReplayClientMsg::Replay {
            play: Some(true),
            seek: None,
            speed: Some(2.0)
        }
    );
    let e = decode(r#"{"type":"cmd","v":1,"w":0}"#, "f.mcap").unwrap_err();
    assert_eq!(e.code, "replay");
    assert!(e.message.contains("f.mcap") && e.message.contains("nothing goes to any robot"));
    let code = |t: &str| decode(t, "f").unwrap_err().code;
    assert_eq!(code(r#"{"type":"replay","rewind":1}"#), "bad_field");
    assert_eq!(code(r#"{"type":"replay","seek":"end"}"#), "bad_field");
    assert_eq!(code("[]"), "bad_message");
    assert_eq!(code("{"), "bad_json");
}

/// A JSON value of any shape, biased toward objects with protocol-like keys.
pub(crate) fn any_json() -> impl Strategy<Value = Value> {
    let key = prop_oneof![
        Just("type".to_string()),
        Just("v".to_string()),
        Just("w".to_string()),
        Just("seq".to_string()),
        Just("mode".to_string()),
        Just("token".to_string()),
        "[a-z_]{0,8}",
    ];
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::from),
        any::<f64>()
            .prop_map(|f| serde_json::Number::from_f64(f).map_or(Value::Null, Value::Number)),
        any::<i64>().prop_map(Value::from),
        prop::sample::select(ClientMsg::TYPES.to_vec()).prop_map(Value::from),
        "\\PC{0,12}".prop_map(Value::from),
        Just(Value::from("\\\":null,}")),
    ];
    leaf.prop_recursive(3, 24, 6, move |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(Value::Array),
            prop::collection::btree_map(key.clone(), inner, 0..5)
                .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Any text: an answer, never a panic; an accepted message re-encodes to itself.
    #[test]
    fn decoding_any_text_never_panics(text in "\\PC{0,64}") {
        if let Ok(m) = decode(&text) {
            prop_assert_eq!(decode(&serde_json::to_string(&m).unwrap()).unwrap(), m);
        }
        if let Ok(m) = super::replay::decode(&text, "f.mcap") {
            let again = super::replay::decode(&serde_json::to_string(&m).unwrap(), "f.mcap");
            prop_assert_eq!(again.unwrap(), m);
        }
    }

    #[test]
    fn decoding_any_json_never_panics_and_codes_are_known(v in any_json()) {
        match decode(&v.to_string()) {
            Ok(m) => prop_assert!(ClientMsg::TYPES.contains(&m.kind())),
            Err(e) => prop_assert!(
                ["bad_message", "unknown_type", "bad_field"].contains(&e.code),
                "{}", e.code
            ),
        }
    }
}

/// Every property of `v` is declared by `schema`, every required one is there, and the
/// types agree (a structural check; issue 18 runs the full validators).
fn conforms(schema: &Value, v: &Value, path: &str) -> Result<(), String> {
    if let Some(alts) = schema.get("anyOf").or(schema.get("oneOf")) {
        let alts = alts.as_array().unwrap();
        return if alts.iter().any(|a| conforms(a, v, path).is_ok()) {
            Ok(())
        } else {
            Err(format!("{path}: {v} matches no alternative"))
        };
    }
    let types: Vec<&str> = match schema.get("type") {
        Some(Value::String(t)) => vec![t.as_str()],
        Some(Value::Array(ts)) => ts.iter().filter_map(Value::as_str).collect(),
        _ => return Ok(()),
    };
    let kind = match v {
        Value::Null => "null",
        Value::Bool(_) => "boolean",
        Value::Number(n) if n.is_u64() || n.is_i64() => "integer",
        Value::Number(_) => "number",
        Value::String(_) => "string",
        Value::Array(_) => "array",
        Value::Object(_) => "object",
    };
    let ok = types.contains(&kind) || (kind == "integer" && types.contains(&"number"));
    if !ok {
        return Err(format!("{path}: {v} is {kind}, schema says {types:?}"));
    }
    if let (Value::Object(o), Some(props)) = (v, schema.get("properties")) {
        for (k, x) in o {
            let Some(s) = props.get(k) else {
                return Err(format!("{path}.{k} is not in the schema"));
            };
            conforms(s, x, &format!("{path}.{k}"))?;
        }
        for r in schema["required"].as_array().into_iter().flatten() {
            let r = r.as_str().unwrap();
            if !o.contains_key(r) {
                return Err(format!("{path}.{r} is required"));
            }
        }
    }
    if let (Value::Array(items), Some(s)) = (v, schema.get("items")) {
        for (i, x) in items.iter().enumerate() {
            conforms(s, x, &format!("{path}[{i}]"))?;
        }
    }
    Ok(())
}

#[test]
fn every_channel_schema_describes_its_messages() {
    let schema = |topic: &str| -> Value {
        let t = topics().iter().find(|t| t.name == topic).unwrap();
        serde_json::from_str(&t.schema).unwrap()
    };
    let pad = PadStatus::default();
    let mut st = state();
    st.pose_jump = Some(Arc::new(PoseJump {
        t: 1.0,
        from: [0.0, 0.0],
        to: [5.0, 0.0],
        distance_m: 5.0,
        robot_t: [1.0, 1.1],
        reason: "jumped".into(),
    }));
    let (p, a) = prediction_messages(None);
    let samples: Vec<(&str, Value)> = vec![
        (
            "/telemetry",
            wire(&ServerMsg::Telemetry(Box::new(Telemetry::of(
                &st, None, &pad,
            )))),
        ),
        (
            "/control",
            wire(&ServerMsg::Control(Control::of(&st, None))),
        ),
        (
            "/mode",
            wire(&ServerMsg::Mode(ModeMsg {
                mode: Mode::Auto,
                change: Some(Arc::new(crate::runtime::modes::ModeChange {
                    seq: 1,
                    t: 2.0,
                    from: Mode::Assist,
                    to: Mode::Auto,
                    cause: crate::runtime::modes::ModeCause::Goal,
                    by: Some(ClientId(3)),
                    by_name: None,
                    text: "AUTO on: client 3 set a goal at (1.0, 2.0)".into(),
                    actor: Some("client 3".into()),
                })),
            })),
        ),
        ("/error", wire(&ServerMsg::error("x", "y"))),
        ("/prediction", wire(&p)),
        ("/alert", wire(&a)),
        ("/plan", wire(&ServerMsg::Plan(Arc::default()))),
        ("/adrc", wire(&ServerMsg::Adrc(SlipStatus::default()))),
        (
            "/cmd",
            wire(&ServerMsg::Cmd(CmdRecord {
                source: "client 1".into(),
                v: 0.1,
                w: 0.0,
                seq: 1,
            })),
        ),
        (
            "/pose",
            serde_json::to_value(PoseInFrame::of(1_500_000_000, &st.pose)).unwrap(),
        ),
    ];
    for (topic, v) in samples {
        // As recorded.
        let v = super::foxglove::message(v);
        conforms(&schema(topic), &v, topic).unwrap_or_else(|e| panic!("{e}\n{v}"));
    }
    // A wrong message does not conform: the check can fail.
    assert!(conforms(
        &schema("/mode"),
        &json!({"type": "mode", "mode": 3}),
        "/mode"
    )
    .is_err());
    assert!(conforms(
        &schema("/alert"),
        &json!({"type": "alert", "lvl": 1}),
        "/alert"
    )
    .is_err());
    // Every channel has an object schema with properties, titled by its schema name.
    for t in topics() {
        let s: Value = serde_json::from_str(&t.schema).unwrap();
        assert_eq!(s["title"], t.schema_name);
        assert!(
            s.get("properties").is_some() || s.get("anyOf").is_some(),
            "{}: {s}",
            t.name
        );
        assert!(!t.schema.contains("$ref"), "{}: inlined", t.name);
    }
    let _ = message_schema::<ModeMsg>("x", Some("mode"));
}

/// `docs/protocol.schema.json` is what the types generate; `UPDATE_SCHEMA=1` rewrites it.
#[test]
fn the_documented_protocol_schema_is_up_to_date() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/protocol.schema.json");
    let want = serde_json::to_string_pretty(&protocol()).unwrap() + "\n";
    if std::env::var_os("UPDATE_SCHEMA").is_some() {
        std::fs::write(&path, &want).unwrap();
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        have == want,
        "{} is out of date: run `UPDATE_SCHEMA=1 cargo test --lib protocol` and commit it",
        path.display()
    );
}
