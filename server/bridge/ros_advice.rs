//! What tracksight predicts, published where ROS users look (issue 46, item 3): the
//! predicted path as `visualization_msgs/MarkerArray` for RViz (`--ros-publish-prediction`,
//! on `/tracksight/prediction`) and the verdict as `diagnostic_msgs/DiagnosticArray` for
//! rqt's monitor and the robot's autonomy (`--ros-publish-alerts`, on `/diagnostics`), as
//! rosbridge's JSON takes them.

use crate::predict::{Prediction, Verdict};
use serde_json::{json, Value};

/// The markers' namespace and the diagnostics' name.
pub const NAME: &str = "tracksight";
/// The marker topic's default.
pub const PREDICTION_TOPIC: &str = "/tracksight/prediction";
/// The diagnostics topic (ROS's aggregator reads it).
pub const DIAGNOSTICS_TOPIC: &str = "/diagnostics";
pub const MARKER_ARRAY: &str = "visualization_msgs/MarkerArray";
pub const DIAGNOSTIC_ARRAY: &str = "diagnostic_msgs/DiagnosticArray";

/// A prediction as the dashboard shows it: the nominal future's path and the verdict of
/// the moment (the one rule the card, the banner and the rumble follow).
#[derive(Debug, Clone, PartialEq)]
pub struct Advisory {
    pub prediction: Prediction,
    /// The verdict of the moment (`ok`, a failure, `unknown`).
    pub verdict: Verdict,
    /// Seconds to the failure, when one is called.
    pub time_to_failure: Option<f64>,
    /// With an ensemble: the share of the futures that fail (0 to 1).
    pub share: Option<f64>,
}

/// The path's colour, as on the dashboard: green while safe, red toward a failure, grey
/// when the predictor could not tell.
fn colour(v: Verdict) -> Value {
    match v {
        Verdict::Ok => json!({"r": 0.18, "g": 0.8, "b": 0.44, "a": 1.0}),
        Verdict::Unknown => json!({"r": 0.6, "g": 0.6, "b": 0.6, "a": 1.0}),
        _ => json!({"r": 0.91, "g": 0.3, "b": 0.24, "a": 1.0}),
    }
}

/// The advisory as a `MarkerArray` in `frame` (the frame the robot's pose is in) stamped
/// `stamp`: the path to the failure (or the horizon) as a LINE_STRIP (id 0), the failure
/// point as a SPHERE (id 1), deleted when there is none. Each lasts a second, so RViz drops
/// them when tracksight stops.
pub fn markers(a: &Advisory, frame: &str, stamp: &Value) -> Value {
    let p = &a.prediction;
    let until = p.failure.as_ref().map_or(f64::INFINITY, |f| f.t);
    let points: Vec<Value> = p
        .trajectory
        .iter()
        .filter(|q| q.t <= until)
        .map(|q| json!({"x": q.x, "y": q.y, "z": q.z + 0.05}))
        .collect();
    let base = |id: u32, kind: u32, action: u32| {
        json!({
            "header": {"stamp": stamp, "frame_id": frame},
            "ns": NAME, "id": id, "type": kind, "action": action,
            "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                     "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "scale": {"x": 0.06, "y": 0.06, "z": 0.06},
            "color": colour(a.verdict),
            "lifetime": {"secs": 1, "nsecs": 0, "sec": 1, "nanosec": 0},
            "frame_locked": false,
        })
    };
    // visualization_msgs/Marker: LINE_STRIP 4, SPHERE 2; ADD 0, DELETE 2.
    let mut line = base(0, 4, 0);
    line["points"] = Value::Array(points.clone());
    let sphere = match (&p.failure, points.last()) {
        (Some(f), Some(last)) if a.verdict.is_failure() => {
            let mut s = base(1, 2, 0);
            s["pose"]["position"] = json!({"x": f.x, "y": f.y, "z": last["z"]});
            s["scale"] = json!({"x": 0.35, "y": 0.35, "z": 0.35});
            s
        }
        _ => base(1, 2, 2),
    };
    json!({"markers": [line, sphere]})
}

/// How the robot's link is, for the diagnostics' values.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkSaid {
    /// Median round trip to rosbridge (ms), if measured.
    pub rtt_ms: Option<f64>,
    /// What is wrong with the link, if anything.
    pub error: Option<String>,
    /// tracksight's e-stop latch is set.
    pub estop: bool,
}

/// The verdict as a `DiagnosticArray` (one status, `tracksight`): OK while safe, WARN
/// while the predictor cannot tell (or has nothing to judge), ERROR while a failure is
/// called; the failure's kind, the time to it, the failing share and the link's health as
/// key/values.
pub fn diagnostics(a: Option<&Advisory>, link: &LinkSaid, stamp: &Value) -> Value {
    // diagnostic_msgs/DiagnosticStatus: OK 0, WARN 1, ERROR 2.
    let (level, message) = match a {
        None => (1, "no prediction yet".to_string()),
        Some(a) if a.verdict.is_failure() => (
            2,
            match a.time_to_failure {
                Some(t) => format!("{} predicted in {t:.1} s", a.verdict.as_str()),
                None => format!("{} predicted", a.verdict.as_str()),
            },
        ),
        Some(a) if a.verdict == Verdict::Unknown => {
            (1, "the predictor cannot tell (unknown)".to_string())
        }
        Some(_) => (0, "safe under the held command".to_string()),
    };
    let kv = |k: &str, v: String| json!({"key": k, "value": v});
    let mut values = vec![kv(
        "verdict",
        a.map_or("none", |a| a.verdict.as_str()).to_string(),
    )];
    if let Some(a) = a {
        values.push(kv(
            "time_to_failure_s",
            a.time_to_failure
                .map_or(String::new(), |t| format!("{t:.2}")),
        ));
        values.push(kv(
            "failing_share",
            a.share.map_or(String::new(), |s| format!("{s:.2}")),
        ));
        values.push(kv(
            "cmd",
            format!(
                "{:.2} m/s, {:.2} rad/s",
                a.prediction.cmd.v, a.prediction.cmd.w
            ),
        ));
    }
    values.push(kv(
        "link_rtt_ms",
        link.rtt_ms.map_or(String::new(), |r| format!("{r:.1}")),
    ));
    values.push(kv("link_error", link.error.clone().unwrap_or_default()));
    values.push(kv("estop", link.estop.to_string()));
    json!({
        "header": {"stamp": stamp, "frame_id": ""},
        "status": [{
            "level": level, "name": NAME, "message": message,
            "hardware_id": NAME, "values": values,
        }]
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::geom::Twist;
    use crate::predict::{Failure, TrajectoryPoint};

    /// A prediction of 3 s at 0.3 m/s, failing at `failure_t` if given.
    pub(crate) fn advisory(verdict: Verdict, failure_t: Option<f64>) -> Advisory {
        let trajectory = (0..=30)
            .map(|k| TrajectoryPoint {
                t: k as f64 * 0.1,
                x: k as f64 * 0.03,
                y: 0.0,
                z: 0.0,
                roll: 0.0,
                pitch: 0.0,
                yaw: 0.0,
            })
            .collect();
        let failure = failure_t.map(|t| Failure {
            kind: verdict,
            t,
            x: t * 0.3,
            y: 0.0,
            contact: None,
        });
        Advisory {
            prediction: Prediction {
                verdict,
                reason: None,
                failure,
                trajectory,
                compute_ms: 1.0,
                cmd: Twist::new(0.3, 0.0),
                horizon_s: 3.0,
            },
            verdict,
            time_to_failure: failure_t,
            share: Some(0.5),
        }
    }

    #[test]
    fn a_collision_is_a_red_line_to_it_and_a_sphere_there_and_an_error() {
        let stamp = json!({"secs": 10, "nsecs": 0});
        let a = advisory(Verdict::Collision, Some(1.5));
        let m = markers(&a, "odom", &stamp);
        let line = &m["markers"][0];
        assert_eq!(
            (line["type"].as_u64(), line["action"].as_u64()),
            (Some(4), Some(0))
        );
        assert_eq!(line["header"]["frame_id"], "odom");
        // Up to the failure (t <= 1.5 s): 16 points of 31.
        assert_eq!(line["points"].as_array().unwrap().len(), 16);
        assert!(line["color"]["r"].as_f64().unwrap() > 0.8);
        let sphere = &m["markers"][1];
        assert_eq!(
            (sphere["type"].as_u64(), sphere["action"].as_u64()),
            (Some(2), Some(0))
        );
        assert!((sphere["pose"]["position"]["x"].as_f64().unwrap() - 0.45).abs() < 1e-9);
        let d = diagnostics(Some(&a), &LinkSaid::default(), &stamp);
        let s = &d["status"][0];
        assert_eq!(s["level"], 2);
        assert_eq!(s["message"], "collision predicted in 1.5 s");
        let values = s["values"].as_array().unwrap();
        assert!(values.contains(&json!({"key": "time_to_failure_s", "value": "1.50"})));
    }

    #[test]
    fn safe_is_green_with_no_sphere_and_ok_and_unknown_is_a_warning() {
        let stamp = json!({"sec": 3, "nanosec": 0});
        let a = advisory(Verdict::Ok, None);
        let m = markers(&a, "map", &stamp);
        assert_eq!(m["markers"][0]["points"].as_array().unwrap().len(), 31);
        assert!(m["markers"][0]["color"]["g"].as_f64().unwrap() > 0.7);
        assert_eq!(m["markers"][1]["action"], 2, "the sphere is deleted");
        let link = LinkSaid {
            rtt_ms: Some(21.0),
            error: None,
            estop: true,
        };
        let d = diagnostics(Some(&a), &link, &stamp);
        assert_eq!(d["status"][0]["level"], 0);
        let values = d["status"][0]["values"].as_array().unwrap();
        assert!(values.contains(&json!({"key": "link_rtt_ms", "value": "21.0"})));
        assert!(values.contains(&json!({"key": "estop", "value": "true"})));
        let u = advisory(Verdict::Unknown, None);
        assert_eq!(
            diagnostics(Some(&u), &link, &stamp)["status"][0]["level"],
            1
        );
        assert_eq!(diagnostics(None, &link, &stamp)["status"][0]["level"], 1);
    }
}
