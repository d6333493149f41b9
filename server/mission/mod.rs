//! Missions: the seed's operator study (7.4) as a course. Objects of interest placed on a
//! terrain, a start pose and a time limit; an object counts as found once it has been in
//! the camera's view within [`Mission::find_range_m`] for [`Mission::find_hold_s`].
//!
//! - this file: the mission file, its checks, the built-in `search-and-rescue` placements
//!   and what the robot's camera sees ([`in_view`]);
//! - [`referee`]: counting found objects, collisions and failures on the ground truth;
//! - [`operator`]: the scripted operator of headless study runs.

pub mod operator;
pub mod referee;
#[cfg(test)]
mod tests;
pub mod trial;

use crate::geom::{PlanarPose, Pose};
use crate::terrain::Terrain;
use rand::{rngs::StdRng, Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// The built-in mission's name.
pub const SEARCH_AND_RESCUE: &str = "search-and-rescue";

/// The Camera card's view (web/camera.js): mounted this far ahead of the centre and this
/// high (m), this wide (rad).
pub const CAMERA_FORWARD_M: f64 = 0.15;
pub const CAMERA_UP_M: f64 = 0.35;
pub const CAMERA_HFOV_RAD: f64 = 70.0 * std::f64::consts::PI / 180.0;

/// The built-in mission's time limit (s).
pub const TIME_LIMIT_S: f64 = 480.0;

/// What an object of interest is (seed Fig. 7.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    /// A human dummy.
    Human,
    Fire,
    /// A medicine box.
    Medicine,
}

impl ObjectKind {
    pub fn name(self) -> &'static str {
        match self {
            ObjectKind::Human => "human",
            ObjectKind::Fire => "fire",
            ObjectKind::Medicine => "medicine",
        }
    }

    /// Radius of its footprint (m): what must be clear of obstacles.
    pub fn radius_m(self) -> f64 {
        match self {
            ObjectKind::Human => 0.45,
            ObjectKind::Fire => 0.35,
            ObjectKind::Medicine => 0.2,
        }
    }

    /// Height of its top above the ground (m): what the camera must see over.
    pub fn height_m(self) -> f64 {
        match self {
            ObjectKind::Human => 0.3,
            ObjectKind::Fire => 0.6,
            ObjectKind::Medicine => 0.25,
        }
    }
}

/// One object of interest.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Object {
    pub kind: ObjectKind,
    pub x: f64,
    pub y: f64,
}

/// Which assistance the operator has in a trial (seed 7.4's two, and assist).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Condition {
    /// Camera and map only: no predicted path, no alerts, no rumble, no assist.
    Baseline,
    /// The predicted path, alerts and rumble: the seed's proposed system.
    Warn,
    /// Warn, and the assist blend.
    Assist,
}

impl Condition {
    pub const ALL: [Condition; 3] = [Condition::Baseline, Condition::Warn, Condition::Assist];

    pub fn name(self) -> &'static str {
        match self {
            Condition::Baseline => "baseline",
            Condition::Warn => "warn",
            Condition::Assist => "assist",
        }
    }

    pub fn parse(s: &str) -> Option<Condition> {
        Condition::ALL.into_iter().find(|c| c.name() == s)
    }

    /// Whether the operator sees predictions and alerts and feels rumble.
    pub fn warns(self) -> bool {
        self != Condition::Baseline
    }
}

/// A mission: where the robot starts, what it must find, and how long it has.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Mission {
    pub name: String,
    /// `[x, y, yaw]` (m, rad).
    pub start: [f64; 3],
    pub time_limit_s: f64,
    pub objects: Vec<Object>,
    /// Found: in view within this (m) ...
    pub find_range_m: f64,
    /// ... for this long without a break (s).
    pub find_hold_s: f64,
    /// Stuck: commanded to move but going nowhere for this long (s).
    pub stuck_s: f64,
    /// The places the briefing says to search (the scripted operator drives to the nearest
    /// it has not been near while it sees nothing to find); empty: a 7 m grid over the map.
    pub lookouts: Vec<[f64; 2]>,
}

/// The mission file: `{"name", "start": [x, y, yaw], "time_limit_s", "objects": [{"kind":
/// "human"|"fire"|"medicine", "x", "y"}]}`; `terrain` (optional) names the terrain it was
/// made for.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct MissionFile {
    name: String,
    #[serde(default)]
    terrain: Option<String>,
    start: [f64; 3],
    #[serde(default = "default_limit")]
    time_limit_s: f64,
    objects: Vec<Object>,
    #[serde(default)]
    lookouts: Vec<[f64; 2]>,
}

fn default_limit() -> f64 {
    300.0
}

/// What is wrong with a mission.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MissionError {
    #[error("not a mission file: {0}")]
    Parse(String),
    #[error("the mission is for terrain {wanted:?}, the server runs {got:?}: start it with --terrain {wanted}")]
    Terrain { wanted: String, got: String },
    #[error("the mission has no objects to find")]
    Empty,
    #[error("time_limit_s must be above 0 (got {0})")]
    Limit(f64),
    #[error("object {index} ({kind}) at ({x:.2}, {y:.2}) {problem}")]
    Object {
        index: usize,
        kind: &'static str,
        x: f64,
        y: f64,
        problem: String,
    },
    #[error("the start ({x:.2}, {y:.2}) {problem}")]
    Start { x: f64, y: f64, problem: String },
}

impl Mission {
    /// Reads a mission file's text and checks it against `terrain`.
    pub fn from_json(text: &str, terrain: &Terrain) -> Result<Mission, MissionError> {
        let f: MissionFile =
            serde_json::from_str(text).map_err(|e| MissionError::Parse(e.to_string()))?;
        if let Some(t) = f.terrain.filter(|t| *t != terrain.name) {
            return Err(MissionError::Terrain {
                wanted: t,
                got: terrain.name.clone(),
            });
        }
        let m = Mission {
            lookouts: f.lookouts,
            ..Mission::new(f.name, f.start, f.time_limit_s, f.objects)
        };
        m.check(terrain)?;
        Ok(m)
    }

    /// A mission with the seed's rules: found within 3 m for 1 s, stuck after 10 s.
    pub fn new(name: String, start: [f64; 3], time_limit_s: f64, objects: Vec<Object>) -> Self {
        Mission {
            name,
            start,
            time_limit_s,
            objects,
            find_range_m: 3.0,
            find_hold_s: 1.0,
            stuck_s: 10.0,
            lookouts: Vec::new(),
        }
    }

    pub fn start_pose(&self) -> PlanarPose {
        PlanarPose {
            x: self.start[0],
            y: self.start[1],
            yaw: self.start[2],
        }
    }

    /// Every object on the map and clear of every obstacle; the start on the map.
    pub fn check(&self, terrain: &Terrain) -> Result<(), MissionError> {
        if self.objects.is_empty() {
            return Err(MissionError::Empty);
        }
        if self.time_limit_s.is_nan() || self.time_limit_s <= 0.0 {
            return Err(MissionError::Limit(self.time_limit_s));
        }
        let [x0, y0, x1, y1] = terrain.bounds();
        let [sx, sy, syaw] = self.start;
        if !(sx.is_finite() && sy.is_finite() && syaw.is_finite() && terrain.contains(sx, sy)) {
            return Err(MissionError::Start {
                x: sx,
                y: sy,
                problem: format!("is off the map ({x0:.1}..{x1:.1} x {y0:.1}..{y1:.1} m)"),
            });
        }
        for (index, o) in self.objects.iter().enumerate() {
            let err = |problem: String| MissionError::Object {
                index,
                kind: o.kind.name(),
                x: o.x,
                y: o.y,
                problem,
            };
            let r = o.kind.radius_m();
            let on_map = o.x.is_finite()
                && o.y.is_finite()
                && o.x - r >= x0
                && o.x + r <= x1
                && o.y - r >= y0
                && o.y + r <= y1;
            if !on_map {
                return Err(err(format!(
                    "is off the map ({x0:.1}..{x1:.1} x {y0:.1}..{y1:.1} m, and {r} m of it must fit)"
                )));
            }
            if let Some((k, b)) = blocking(terrain, o.x, o.y, r) {
                return Err(err(format!(
                    "is inside obstacle {k} (the box at ({:.2}, {:.2}), {:.2} x {:.2} m)",
                    b.center[0], b.center[1], b.size[0], b.size[1]
                )));
            }
        }
        Ok(())
    }

    /// The built-in `search-and-rescue` mission: the three objects of the seed placed by
    /// `seed` in zones of the disaster site that a route must reach across its hazards
    /// (the human in the collapsed building, the fire by the rubble field, the medicine box
    /// beyond the ditch), each on open, gently sloped ground; on another terrain, anywhere
    /// open away from the start. Five minutes, from the terrain's start.
    pub fn search_and_rescue(terrain: &Terrain, seed: u64) -> Mission {
        let start = terrain.start.unwrap_or_else(|| {
            let s = terrain.start_pose();
            [s.x, s.y, s.yaw]
        });
        let [x0, y0, x1, y1] = terrain.bounds();
        let whole = [x0 + 1.5, y0 + 1.5, x1 - 1.5, y1 - 1.5];
        let disaster = terrain.name == crate::terrain::DEFAULT_TERRAIN;
        let zones: [(ObjectKind, [f64; 4]); 3] = if disaster {
            [
                (ObjectKind::Human, [21.2, 11.0, 25.8, 17.0]),
                (ObjectKind::Fire, [6.0, 9.5, 15.0, 20.0]),
                (ObjectKind::Medicine, [19.0, 19.0, 28.5, 21.0]),
            ]
        } else {
            [
                (ObjectKind::Human, whole),
                (ObjectKind::Fire, whole),
                (ObjectKind::Medicine, whole),
            ]
        };
        let mut rng = StdRng::seed_from_u64(seed);
        let mut objects: Vec<Object> = Vec::new();
        for (kind, [zx0, zy0, zx1, zy1]) in zones {
            // The first candidate that is open, gentle, away from the start and the others;
            // the zone's centre if none is (a terrain too cramped for a mission).
            let mut pick = Object {
                kind,
                x: (zx0 + zx1) / 2.0,
                y: (zy0 + zy1) / 2.0,
            };
            for _ in 0..400 {
                let (x, y) = (rng.random_range(zx0..zx1), rng.random_range(zy0..zy1));
                let clear = blocking(terrain, x, y, kind.radius_m() + 0.5).is_none();
                let gentle = slope(terrain, x, y) < 0.25;
                let far = (x - start[0]).hypot(y - start[1]) > 6.0
                    && objects.iter().all(|o| (o.x - x).hypot(o.y - y) > 4.0);
                if clear && gentle && far && terrain.contains(x, y) {
                    pick = Object { kind, x, y };
                    break;
                }
            }
            objects.push(pick);
        }
        let lookouts = if disaster {
            // The briefing: the rubble field, the far side of the ditch, the building.
            vec![
                [12.0, 9.2],
                [8.0, 16.0],
                [13.0, 18.5],
                [19.5, 20.0],
                [23.5, 20.0],
                [27.0, 20.0],
                [21.0, 14.0],
                [23.5, 14.0],
            ]
        } else {
            Vec::new()
        };
        Mission {
            lookouts,
            ..Mission::new(SEARCH_AND_RESCUE.into(), start, TIME_LIMIT_S, objects)
        }
    }
}

/// The first obstacle within `r` of (x, y), if any.
fn blocking(
    terrain: &Terrain,
    x: f64,
    y: f64,
    r: f64,
) -> Option<(usize, &crate::terrain::BoxObstacle)> {
    terrain.obstacles.iter().enumerate().find(|(_, b)| {
        let (cx, cy) = b.closest_point(x, y);
        (cx - x).hypot(cy - y) < r
    })
}

/// The ground's slope at (x, y) (rise over run, over half a metre).
fn slope(terrain: &Terrain, x: f64, y: f64) -> f64 {
    let d = 0.5;
    let gx = (terrain.height_at(x + d, y) - terrain.height_at(x - d, y)) / (2.0 * d);
    let gy = (terrain.height_at(x, y + d) - terrain.height_at(x, y - d)) / (2.0 * d);
    gx.hypot(gy)
}

/// Whether `o` is in the view of the camera of a robot at `pose`: within `range_m`, inside
/// the horizontal field of view, and neither the ground nor an obstacle in the way of the
/// line from the camera to the object's top.
pub fn in_view(terrain: &Terrain, pose: &Pose, o: &Object, range_m: f64) -> bool {
    let (c, s) = (pose.yaw.cos(), pose.yaw.sin());
    let (cx, cy) = (pose.x + CAMERA_FORWARD_M * c, pose.y + CAMERA_FORWARD_M * s);
    let (dx, dy) = (o.x - cx, o.y - cy);
    let dist = dx.hypot(dy);
    if dist > range_m {
        return false;
    }
    let bearing = crate::geom::wrap_angle(dy.atan2(dx) - pose.yaw);
    if bearing.abs() > CAMERA_HFOV_RAD / 2.0 {
        return false;
    }
    let cz = pose.z + CAMERA_UP_M;
    let tz = terrain.height_at(o.x, o.y) + o.kind.height_m();
    // Along the sight line, short of the object itself.
    let step = (terrain.resolution / 2.0).max(0.05);
    let n = ((dist - o.kind.radius_m()) / step).floor().max(0.0) as usize;
    (1..=n).all(|k| {
        let f = k as f64 * step / dist;
        let (x, y) = (cx + dx * f, cy + dy * f);
        let z = cz + (tz - cz) * f;
        let ground = terrain.height_at(x, y);
        let blocked = terrain
            .obstacles
            .iter()
            .any(|b| covers(b, x, y) && b.center[2] + b.size[2] / 2.0 > z);
        ground <= z && !blocked
    })
}

/// Whether the footprint of `b` covers (x, y).
fn covers(b: &crate::terrain::BoxObstacle, x: f64, y: f64) -> bool {
    let (c, s) = (b.yaw.cos(), b.yaw.sin());
    let (dx, dy) = (x - b.center[0], y - b.center[1]);
    (dx * c + dy * s).abs() <= b.size[0] / 2.0 && (-dx * s + dy * c).abs() <= b.size[1] / 2.0
}
