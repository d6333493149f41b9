//! The server as a headless client meets it: HTTP endpoints and the websocket protocol.

use crate::util::{facing_barrier, get, pose_xy, recording_to, Client, Server};
use futures_util::StreamExt;
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use tracksight::config::ServeArgs;

const S: Duration = Duration::from_secs(1);

/// Sends `cmd` {v, w} every 50 ms for `secs`, reading (and dropping) what comes meanwhile.
async fn hold(c: &mut Client, v: f64, w: f64, secs: f64, seq: &mut u64) {
    let until = Instant::now() + Duration::from_secs_f64(secs);
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    while Instant::now() < until {
        tokio::select! {
            _ = tick.tick() => {
                *seq += 1;
                c.send(json!({"type": "cmd", "v": v, "w": w, "seq": *seq})).await;
            }
            m = c.next_or_close(S) => { m.expect("socket stays open"); }
        }
    }
}

/// Commands of an operator exploring: arcs both ways, a turn on the spot (2.5 s each
/// excite every regressor of the terrain classifier's window).
const EXPLORE: [(f64, f64); 5] = [
    (0.3, 0.4),
    (0.3, -0.4),
    (0.0, 0.7),
    (0.25, 0.5),
    (0.3, -0.3),
];

mod auto;
mod control;
mod ensemble;
mod ground;
mod mapping;
mod record;
mod record_ros2;
mod traversability;
mod trust;

pub(crate) use control::drives_at_speed_and_stops_on_the_deadman;
