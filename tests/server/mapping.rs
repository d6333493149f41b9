//! `serve --map live`: the server starts blind and maps the ground from the embedded
//! robot's depth camera; driving straight at a barrier, a ditch and a slope too steep to
//! climb, the prediction turns red at least a second before the robot gets there, and
//! until then never says `ok` about ground the map has not seen.

use super::*;
use crate::util::SeenMap;

/// What one approach saw.
#[derive(Debug)]
struct Approach {
    /// Server time of the first failure verdict, and its kind.
    first_red: Option<(f64, String)>,
    /// Server time the robot reached the hazard.
    contact: Option<f64>,
    /// Predictions said `ok` with a path over ground the client's map had not seen.
    ok_unseen: Vec<String>,
    unknown: usize,
    /// Of them, paths into unseen ground.
    unmapped: usize,
    ok: usize,
    /// Predictions a second, and the map's bytes a second, over the approach.
    prediction_hz: f64,
    map_bytes_per_s: f64,
}

/// Holds `v` straight ahead until `reached(x, y)` of the robot (or `secs`), recording the
/// predictions against the map the server streams.
async fn approach(
    args: ServeArgs,
    v: f64,
    secs: f64,
    reached: impl Fn(f64, f64) -> bool,
) -> (Approach, SeenMap) {
    let server = Server::start(args).await;
    let mut c = Client::connect(&server).await;
    let hello = c.wait_for(S, "hello", |m| m["type"] == "hello").await;
    assert_ne!(hello["map"], "prior");
    // Right after hello: every tile seen so far.
    let mut map = SeenMap::default();
    let snapshot = c
        .wait_for(S, "the map's snapshot", |m| m["type"] == "map_tiles")
        .await;
    assert_eq!(snapshot["full"], true);
    map.apply(&snapshot);
    c.take_control().await;
    let mut out = Approach {
        first_red: None,
        contact: None,
        ok_unseen: Vec::new(),
        unknown: 0,
        unmapped: 0,
        ok: 0,
        prediction_hz: 0.0,
        map_bytes_per_s: 0.0,
    };
    let began = Instant::now();
    let mut predictions = 0usize;
    let until = Instant::now() + Duration::from_secs_f64(secs);
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let mut seq = 0;
    while Instant::now() < until && out.contact.is_none() {
        let m = tokio::select! {
            _ = tick.tick() => {
                seq += 1;
                c.send(json!({"type": "cmd", "v": v, "w": 0.0, "seq": seq})).await;
                continue;
            }
            m = c.next_or_close(S) => m.expect("socket stays open"),
        };
        match m["type"].as_str() {
            Some("map_tiles") => map.apply(&m),
            Some("telemetry") => {
                let (x, y) = pose_xy(&m);
                if reached(x, y) {
                    out.contact = m["t"].as_f64();
                }
            }
            Some("prediction") => {
                predictions += 1;
                let verdict = m["verdict"].as_str().unwrap_or("").to_string();
                let t = m["t"].as_f64().unwrap();
                match verdict.as_str() {
                    "ok" => {
                        out.ok += 1;
                        let traj = m["trajectory"].as_array().unwrap();
                        if let Some(p) = traj.iter().find(|p| {
                            !map.known_at(p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap())
                        }) {
                            out.ok_unseen
                                .push(format!("t {t:.2}: ok through unseen {p}"));
                        }
                    }
                    "unknown" => {
                        out.unknown += 1;
                        out.unmapped += (m["reason"] == "unmapped") as usize;
                        assert!(
                            m["reason"] == "unmapped" || m["reason"] == "over_budget",
                            "{m}"
                        );
                    }
                    "none" | "" => {}
                    _ => {
                        if out.first_red.is_none() {
                            out.first_red = Some((t, verdict));
                        }
                    }
                }
            }
            _ => {}
        }
    }
    let secs = began.elapsed().as_secs_f64();
    out.prediction_hz = predictions as f64 / secs;
    out.map_bytes_per_s = map.bytes as f64 / secs;
    server.stop().await.unwrap();
    (out, map)
}

/// A flat 12 x 6 m terrain file with `shape(x)` as its height, written to a temp file.
fn terrain_file(name: &str, shape: impl Fn(f64) -> f64) -> tempfile::TempPath {
    let res = 0.05;
    let rows: Vec<Vec<f64>> = (0..=120)
        .map(|_| {
            (0..=240)
                .map(|i| (shape(i as f64 * res) * 1000.0).round() / 1000.0)
                .collect()
        })
        .collect();
    let doc = json!({"name": name, "resolution": res, "origin": [0.0, 0.0], "heights": rows, "friction": 0.8});
    let mut f = tempfile::Builder::new()
        .suffix(".terrain.json")
        .tempfile()
        .unwrap();
    std::io::Write::write_all(&mut f, doc.to_string().as_bytes()).unwrap();
    f.into_temp_path()
}

fn check(name: &str, a: &Approach) {
    eprintln!("{name}: {a:?}");
    let contact = a
        .contact
        .unwrap_or_else(|| panic!("{name}: the robot never got there: {a:?}"));
    let (red, kind) = a
        .first_red
        .clone()
        .unwrap_or_else(|| panic!("{name}: never red: {a:?}"));
    assert!(
        contact - red >= 1.0,
        "{name}: red ({kind}) only {:.2} s before contact",
        contact - red
    );
    assert!(a.ok_unseen.is_empty(), "{name}: {:?}", a.ok_unseen);
    assert!(a.ok > 0, "{name}: the mapped ground ahead was judged too");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn driving_blind_at_the_road_barrier_it_is_red_before_contact_and_never_ok_unseen() {
    let args = ServeArgs {
        map: Some(tracksight::mapping::MapMode::Live),
        ..facing_barrier(3.0)
    };
    // The barrier's face is at y = 7.4: the robot's front (0.205 m ahead) there.
    let (a, map) = approach(args, 0.5, 20.0, |_, y| y + 0.205 >= 7.38).await;
    check("barrier", &a);
    assert_eq!(a.first_red.as_ref().unwrap().1, "collision");
    assert!(map.messages >= 10 && map.known_at(9.5, 7.0));
    assert!(a.unknown > 0 || a.ok > 0);
}

/// Driven blind along +x from (1.5, 3) toward a hazard across the terrain at x = 6.
async fn blind_toward_x6(name: &str, shape: impl Fn(f64) -> f64) {
    let file = terrain_file(name, shape);
    let args = ServeArgs {
        terrain: Some(file.to_str().unwrap().into()),
        start: Some("1.5,3,0".parse().unwrap()),
        map: Some(tracksight::mapping::MapMode::Live),
        ..Default::default()
    };
    let (a, _) = approach(args, 0.5, 20.0, |x, _| x + 0.205 >= 6.0).await;
    check(name, &a);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn driving_blind_at_a_ditch_it_is_red_before_the_lip() {
    // 1 m wide and 0.4 m deep across x in [6, 7].
    blind_toward_x6(
        "ditch",
        |x| if (6.0..=7.0).contains(&x) { -0.4 } else { 0.0 },
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn driving_blind_at_a_slope_too_steep_it_is_red_before_its_foot() {
    // A 45 degree bank rising from x = 6 to 1 m.
    blind_toward_x6("bank", |x| (x - 6.0).clamp(0.0, 1.0)).await;
}

/// `--map prior+live`: the terrain file is the prior, so the ground is known from the start
/// (nothing is ever unmapped) and the barrier, a box of the file, is red as on `prior`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_the_terrain_file_as_a_prior_nothing_is_unmapped_and_the_barrier_is_red() {
    let args = ServeArgs {
        map: Some(tracksight::mapping::MapMode::PriorLive),
        ..facing_barrier(3.0)
    };
    let (a, map) = approach(args, 0.5, 20.0, |_, y| y + 0.205 >= 7.38).await;
    check("prior+live barrier", &a);
    assert_eq!(a.unmapped, 0, "{a:?}");
    assert!(
        map.known_at(25.0, 25.0),
        "far from the robot, known from the prior"
    );
}

/// Assist on a live map: W held at 0.5 m/s toward the road barrier from 4.4 m, before the
/// camera has seen it; assist lets the robot drive over what the map has seen and stops it
/// short of the barrier once seen, never touching it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn assist_on_a_live_map_stops_short_of_the_barrier_it_had_not_seen() {
    let server = Server::start(ServeArgs {
        map: Some(tracksight::mapping::MapMode::Live),
        ..facing_barrier(3.0)
    })
    .await;
    let mut c = Client::connect(&server).await;
    c.take_control().await;
    c.send(json!({"type": "mode", "mode": "assist"})).await;
    let mut seq = 0;
    let mut closest = f64::INFINITY;
    let mut front_max = f64::NEG_INFINITY;
    let until = Instant::now() + Duration::from_secs(14);
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    while Instant::now() < until {
        let m = tokio::select! {
            _ = tick.tick() => {
                seq += 1;
                c.send(json!({"type": "cmd", "v": 0.5, "w": 0.0, "seq": seq})).await;
                continue;
            }
            m = c.next_or_close(S) => m.expect("socket stays open"),
        };
        if m["type"] == "telemetry" {
            let (_, y) = pose_xy(&m);
            front_max = front_max.max(y + 0.205);
            closest = closest.min(7.4 - (y + 0.205));
        }
    }
    server.stop().await.unwrap();
    eprintln!(
        "assist on a live map: front reached y {front_max:.2}, {closest:.2} m short of the barrier"
    );
    assert!(
        front_max > 6.0,
        "assist let it drive over the ground it had seen: front at {front_max:.2}"
    );
    assert!(
        closest > 0.0,
        "it touched the barrier: front at {front_max:.2}"
    );
}
