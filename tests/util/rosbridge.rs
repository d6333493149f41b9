//! A rosbridge v2 peer written from the protocol's spec (rosbridge_suite's server is in no
//! registry): clients `advertise`, `subscribe`, `publish` and `call_service`; every publish
//! goes to the topic's subscribers as `{"op": "publish", "topic", "msg"}`. It can stand in
//! for a misconfigured robot (rosapi's `/rosapi/topic_type` reporting another type, an
//! `advertise` refused with a `status` error) and carries a kinematic ROS robot of its own
//! (`/cmd_vel` in, `/odom` out at 50 Hz) whose pose a test can make jump.

#![allow(dead_code)]

use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc};
use tokio_tungstenite::tungstenite::Message;

/// How the peer behaves.
#[derive(Debug, Clone, Default)]
pub struct RelayOptions {
    /// What `/rosapi/topic_type` answers per topic; `None`: rosapi is not running (the
    /// call fails, as rosbridge answers a missing service).
    pub topic_types: Option<HashMap<String, String>>,
    /// Refuse every `advertise` with this `status` error.
    pub refuse_advertise: Option<String>,
    /// Run the built-in kinematic robot at this start (x, y).
    pub robot: Option<(f64, f64)>,
    /// The robot publishes a depth camera's `sensor_msgs/PointCloud2` on this topic at
    /// 10 Hz (JSON with its data in base64, or CBOR binary frames to a subscriber that asks
    /// for `"compression": "cbor"`, as rosbridge sends them): the
    /// ground ahead in `base_link` and a 0.4 m wall across it 2 m ahead.
    pub points_topic: Option<String>,
    /// The robot drives itself straight ahead at this speed (m/s) whatever it is told: a
    /// scripted drive, far and fast.
    pub cruise_mps: Option<f64>,
}

/// Per topic, its subscribers' outboxes and whether each asked for `"compression": "cbor"`.
type Subs = Arc<Mutex<HashMap<String, Vec<(mpsc::UnboundedSender<Message>, bool)>>>>;

pub struct Relay {
    pub addr: SocketAddr,
    /// Every `/cmd_vel` message received: (when, v, w).
    pub cmd_vel: Arc<Mutex<Vec<(Instant, f64, f64)>>>,
    /// Connections that advertised a topic (our server's link).
    pub advertisers: Arc<AtomicUsize>,
    kick: broadcast::Sender<()>,
    teleport: mpsc::UnboundedSender<(f64, f64)>,
    odom_on: Arc<AtomicBool>,
    subs: Subs,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Relay {
    pub async fn start(opts: RelayOptions) -> Relay {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let subs: Subs = Default::default();
        let own_subs = subs.clone();
        let (kick, _) = broadcast::channel::<()>(4);
        let cmd_vel: Arc<Mutex<Vec<(Instant, f64, f64)>>> = Default::default();
        let advertisers = Arc::new(AtomicUsize::new(0));
        let odom_on = Arc::new(AtomicBool::new(true));
        let (teleport, teleports) = mpsc::unbounded_channel();
        let mut tasks = Vec::new();
        if let Some(start) = opts.robot {
            tasks.push(tokio::spawn(robot(
                start,
                (opts.points_topic.clone(), opts.cruise_mps),
                subs.clone(),
                teleports,
                odom_on.clone(),
            )));
        }
        let kicks = kick.clone();
        let log = cmd_vel.clone();
        let ads = advertisers.clone();
        tasks.push(tokio::spawn(async move {
            while let Ok((tcp, _)) = listener.accept().await {
                let (subs, log, ads, opts) = (subs.clone(), log.clone(), ads.clone(), opts.clone());
                let kicked = kicks.subscribe();
                tokio::spawn(session(tcp, subs, kicked, log, ads, opts));
            }
        }));
        Relay {
            addr,
            cmd_vel,
            advertisers,
            kick,
            teleport,
            odom_on,
            subs: own_subs,
            tasks,
        }
    }

    /// Publishes `msg` on `topic` to its subscribers (a robot node's topic).
    pub fn publish(&self, topic: &str, msg: &Value) {
        publish(&self.subs, topic, msg);
    }

    /// Drops every connection that advertised a topic, as a restarting rosbridge would.
    pub fn kick(&self) {
        let _ = self.kick.send(());
    }

    /// The built-in robot's pose jumps to (x, y) and its clock starts again (a restarted
    /// robot driver).
    pub fn teleport(&self, x: f64, y: f64) {
        let _ = self.teleport.send((x, y));
    }

    /// The built-in robot publishes `/odom` (on) or not.
    pub fn odom(&self, on: bool) {
        self.odom_on.store(on, Ordering::SeqCst);
    }

    /// The `/cmd_vel` messages received so far.
    pub fn cmds(&self) -> Vec<(Instant, f64, f64)> {
        self.cmd_vel.lock().unwrap().clone()
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

/// CBOR frames the peers have sent, in this test process.
pub static CBOR_SENT: AtomicUsize = AtomicUsize::new(0);

fn publish(subs: &Subs, topic: &str, msg: &Value) {
    let out = json!({"op": "publish", "topic": topic, "msg": msg});
    let text = out.to_string();
    if let Some(list) = subs.lock().unwrap().get_mut(topic) {
        list.retain(|(s, cbor)| {
            let m = if *cbor {
                let mut bytes = Vec::new();
                ciborium::into_writer(&cbor_of(&out, ""), &mut bytes).unwrap();
                CBOR_SENT.fetch_add(1, Ordering::SeqCst);
                Message::Binary(bytes.into())
            } else {
                Message::Text(text.clone().into())
            };
            s.send(m).is_ok()
        });
    }
}

/// A message as rosbridge's `cbor` compression sends it: `uint8[]` fields (base64 text in
/// JSON: here every `data` string) as byte strings.
fn cbor_of(v: &Value, key: &str) -> ciborium::Value {
    use base64::Engine;
    use ciborium::Value as C;
    match v {
        Value::Null => C::Null,
        Value::Bool(b) => C::Bool(*b),
        Value::Number(n) => match (n.as_i64(), n.as_u64()) {
            (Some(i), _) => C::Integer(i.into()),
            (_, Some(u)) => C::Integer(u.into()),
            _ => C::Float(n.as_f64().unwrap()),
        },
        Value::String(t) if key == "data" => {
            C::Bytes(base64::engine::general_purpose::STANDARD.decode(t).unwrap())
        }
        Value::String(t) => C::Text(t.clone()),
        Value::Array(a) => C::Array(a.iter().map(|v| cbor_of(v, "")).collect()),
        Value::Object(o) => C::Map(
            o.iter()
                .map(|(k, v)| (C::Text(k.clone()), cbor_of(v, k)))
                .collect(),
        ),
    }
}

async fn session(
    tcp: tokio::net::TcpStream,
    subs: Subs,
    mut kicked: broadcast::Receiver<()>,
    log: Arc<Mutex<Vec<(Instant, f64, f64)>>>,
    ads: Arc<AtomicUsize>,
    opts: RelayOptions,
) {
    let Ok(ws) = tokio_tungstenite::accept_async(tcp).await else {
        return;
    };
    let (mut sink, mut stream) = ws.split();
    let (tx, mut rx) = mpsc::unbounded_channel::<Message>();
    let writer = tokio::spawn(async move {
        while let Some(m) = rx.recv().await {
            if sink.send(m).await.is_err() {
                break;
            }
        }
    });
    let mut advertiser = false;
    loop {
        let m = tokio::select! {
            m = stream.next() => m,
            _ = kicked.recv() => if advertiser { break } else { continue },
        };
        let Some(Ok(m)) = m else { break };
        let Message::Text(t) = m else { continue };
        let Ok(v) = serde_json::from_str::<Value>(&t) else {
            continue;
        };
        let topic = v["topic"].as_str().unwrap_or_default().to_string();
        match v["op"].as_str() {
            Some("advertise") => {
                if !advertiser {
                    ads.fetch_add(1, Ordering::SeqCst);
                }
                advertiser = true;
                if let Some(e) = &opts.refuse_advertise {
                    let _ = tx.send(Message::Text(
                        json!({"op": "status", "level": "error", "id": v["id"], "msg": e})
                            .to_string()
                            .into(),
                    ));
                }
            }
            Some("subscribe") => subs
                .lock()
                .unwrap()
                .entry(topic)
                .or_default()
                .push((tx.clone(), v["compression"] == "cbor")),
            Some("call_service") => {
                let reply = match (&opts.topic_types, v["service"].as_str()) {
                    (Some(types), Some("/rosapi/topic_type")) => {
                        let asked = v["args"]["topic"].as_str().unwrap_or_default();
                        let t = types.get(asked).cloned().unwrap_or_default();
                        json!({"op": "service_response", "id": v["id"], "service": v["service"], "values": {"type": t}, "result": true})
                    }
                    _ => {
                        json!({"op": "service_response", "id": v["id"], "service": v["service"], "values": "Service does not exist", "result": false})
                    }
                };
                let _ = tx.send(Message::Text(reply.to_string().into()));
            }
            Some("publish") => {
                if topic == "/cmd_vel" {
                    let v_ = v["msg"]["linear"]["x"].as_f64().unwrap_or(f64::NAN);
                    let w_ = v["msg"]["angular"]["z"].as_f64().unwrap_or(f64::NAN);
                    log.lock().unwrap().push((Instant::now(), v_, w_));
                }
                publish(&subs, &topic, &v["msg"]);
            }
            _ => {}
        }
    }
    writer.abort();
}

/// A kinematic ROS robot on the relay: integrates `/cmd_vel` (stopping by itself 500 ms
/// after the last one, as a base's `cmd_vel_timeout` does) and publishes `/odom` at 50 Hz.
async fn robot(
    (x0, y0): (f64, f64),
    (points, cruise): (Option<String>, Option<f64>),
    subs: Subs,
    mut teleports: mpsc::UnboundedReceiver<(f64, f64)>,
    odom_on: Arc<AtomicBool>,
) {
    let (tx, mut cmds) = mpsc::unbounded_channel::<Message>();
    subs.lock()
        .unwrap()
        .entry("/cmd_vel".into())
        .or_default()
        .push((tx, false));
    let (mut x, mut y, mut yaw) = (x0, y0, 0.0f64);
    let (mut v, mut w) = (0.0f64, 0.0f64);
    let mut last_cmd = Instant::now();
    let mut k = 0u64;
    let mut tick = tokio::time::interval(Duration::from_millis(20));
    loop {
        tokio::select! {
            _ = tick.tick() => {
                if last_cmd.elapsed() > Duration::from_millis(500) {
                    (v, w) = (0.0, 0.0);
                }
                if let Some(c) = cruise {
                    (v, w) = (c, 0.0);
                }
                k += 1;
                x += v * yaw.cos() * 0.02;
                y += v * yaw.sin() * 0.02;
                yaw += w * 0.02;
                if let Some(topic) = points.as_deref().filter(|_| k % 5 == 0) {
                    publish(&subs, topic, &wall_cloud());
                }
                if odom_on.load(Ordering::SeqCst) {
                    let msg = json!({
                        "header": {"stamp": {"sec": k / 50, "nanosec": (k % 50) * 20_000_000}, "frame_id": "odom"},
                        "child_frame_id": "base_link",
                        "pose": {"pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": (yaw / 2.0).sin(), "w": (yaw / 2.0).cos()}}},
                        "twist": {"twist": {"linear": {"x": v, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": w}}}
                    });
                    publish(&subs, "/odom", &msg);
                }
            }
            Some(m) = cmds.recv() => {
                let Message::Text(m) = m else { continue };
                let m: Value = serde_json::from_str(&m).unwrap();
                v = m["msg"]["linear"]["x"].as_f64().unwrap_or(0.0);
                w = m["msg"]["angular"]["z"].as_f64().unwrap_or(0.0);
                last_cmd = Instant::now();
            }
            Some((nx, ny)) = teleports.recv() => {
                (x, y) = (nx, ny);
                k = 0;
            }
        }
    }
}

/// What a depth camera on the robot sees, in `base_link`: the ground from 0.6 to 1.9 m ahead
/// and the face of a 0.4 m wall across it at 2 m, 1 m wide, every 5 cm.
fn wall_cloud() -> Value {
    use base64::Engine;
    let mut bytes = Vec::new();
    let mut n = 0;
    let mut push = |x: f32, y: f32, z: f32| {
        for v in [x, y, z] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        n += 1;
    };
    for i in 0..=20 {
        let y = -0.5 + 0.05 * i as f32;
        for k in 0..26 {
            push(0.6 + 0.05 * k as f32, y, 0.0);
        }
        for k in 0..=8 {
            push(2.0, y, 0.05 * k as f32);
        }
    }
    json!({
        "header": {"frame_id": "base_link", "stamp": {"sec": 0, "nanosec": 0}},
        "height": 1, "width": n, "is_bigendian": false, "point_step": 12, "row_step": 12 * n,
        "fields": [
            {"name": "x", "offset": 0, "datatype": 7, "count": 1},
            {"name": "y", "offset": 4, "datatype": 7, "count": 1},
            {"name": "z", "offset": 8, "datatype": 7, "count": 1}
        ],
        "data": base64::engine::general_purpose::STANDARD.encode(&bytes), "is_dense": true
    })
}
