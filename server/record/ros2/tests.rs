use super::*;
use std::path::PathBuf;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ros2")
}

fn datatypes() -> Vec<&'static str> {
    let mut all: Vec<_> = Channel::ALL.iter().map(|c| c.datatype(false)).collect();
    all.push(Channel::CmdVel.datatype(true));
    all
}

/// The definitions mcap-ros2-support encoded the fixtures with are the server's
/// (`UPDATE_FIXTURES=1` rewrites them; then run `tests/peers/ros2/make_fixtures.py`).
#[test]
fn the_fixtures_definitions_are_the_servers() {
    for d in datatypes() {
        let path = fixtures().join(format!("{}.msg", d.replace('/', "_")));
        let ours = definition(d);
        if std::env::var_os("UPDATE_FIXTURES").is_some() {
            std::fs::write(&path, &ours).unwrap();
        }
        let theirs = std::fs::read_to_string(&path).unwrap_or_default();
        assert_eq!(ours, theirs, "{d}: {} is out of date", path.display());
    }
}

#[test]
fn a_definition_names_each_type_it_uses_once() {
    let m = definition("visualization_msgs/msg/MarkerArray");
    assert!(m.starts_with("Marker[] markers\n"), "{m}");
    for t in [
        "visualization_msgs/Marker",
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "builtin_interfaces/Duration",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "sensor_msgs/CompressedImage",
        "visualization_msgs/UVCoordinate",
        "visualization_msgs/MeshFile",
    ] {
        assert_eq!(m.matches(&format!("MSG: {t}\n")).count(), 1, "{t} in\n{m}");
    }
    let twist = definition("geometry_msgs/msg/Twist");
    assert_eq!(
        twist,
        "Vector3 linear\nVector3 angular\n================================================================================\nMSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
    );
}

/// Our bytes are mcap-ros2-support's for the same message, and theirs read back as it.
fn round_trip<T>(name: &str, message: &serde_json::Value)
where
    T: Serialize + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug,
{
    let m: T = serde_json::from_value(message.clone()).unwrap_or_else(|e| panic!("{name}: {e}"));
    let theirs = std::fs::read(fixtures().join(format!("{name}.cdr"))).unwrap();
    let ours = encode(&m).unwrap();
    assert_eq!(
        ours, theirs,
        "{name}: our CDR differs from mcap-ros2-support's"
    );
    let back: T = decode(&theirs).unwrap();
    assert_eq!(back, m, "{name}");
}

#[test]
fn cdr_round_trips_against_mcap_ros2_supports_encoder() {
    let samples: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures().join("samples.json")).unwrap())
            .unwrap();
    let samples = samples.as_object().unwrap();
    assert_eq!(samples.len(), 7);
    for (name, s) in samples {
        let m = &s["message"];
        match s["datatype"].as_str().unwrap() {
            "geometry_msgs/msg/Twist" => round_trip::<Twist>(name, m),
            "geometry_msgs/msg/TwistStamped" => round_trip::<TwistStamped>(name, m),
            "nav_msgs/msg/Odometry" => round_trip::<Odometry>(name, m),
            "tf2_msgs/msg/TFMessage" => round_trip::<TfMessage>(name, m),
            "sensor_msgs/msg/Imu" => round_trip::<Imu>(name, m),
            "visualization_msgs/msg/MarkerArray" => round_trip::<MarkerArray>(name, m),
            "diagnostic_msgs/msg/DiagnosticArray" => round_trip::<DiagnosticArray>(name, m),
            other => panic!("{name}: no type for {other}"),
        }
    }
}

#[test]
fn a_foreign_or_cut_message_is_an_error_not_a_panic() {
    let twist = encode(&Twist::planar(crate::geom::Twist::new(0.5, 0.1))).unwrap();
    assert_eq!(twist.len(), 4 + 48);
    assert!(decode::<Twist>(&twist[..20]).is_err());
    let mut big_endian = twist.clone();
    big_endian[1] = 0x00;
    assert!(decode::<Twist>(&big_endian)
        .unwrap_err()
        .contains("only CDR_LE"));
    assert!(decode::<Twist>(&[0]).is_err());
}

#[test]
fn the_advice_recorded_is_the_advice_published() {
    use crate::bridge::ros_advice::{tests::advisory, LinkSaid};
    use crate::predict::Verdict;
    let a = advisory(Verdict::Collision, Some(1.5));
    let ns = 1_766_664_000_250_000_000;
    let (markers, diag) = advice(Some(&a), &LinkSaid::default(), ns, "map").unwrap();
    let markers = markers.unwrap();
    assert_eq!(markers.markers.len(), 2);
    let line = &markers.markers[0];
    assert_eq!((line.kind, line.action, line.points.len()), (4, 0, 16));
    assert_eq!(line.header.frame_id, "map");
    assert_eq!(line.header.stamp, Time::of_ns(ns));
    assert_eq!(line.lifetime, Time { sec: 1, nanosec: 0 });
    assert_eq!(markers.markers[1].kind, 2);
    assert_eq!(diag.status[0].level, 2);
    assert_eq!(diag.status[0].message, "collision predicted in 1.5 s");
    let (none, waiting) = advice(None, &LinkSaid::default(), ns, "map").unwrap();
    assert!(none.is_none());
    assert_eq!(waiting.status[0].level, 1);
    // Each encodes (the recorder writes these bytes).
    assert!(encode(&markers).unwrap().len() > 16 * 24);
}
