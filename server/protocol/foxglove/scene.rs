//! The 3D scene a recording shows in Foxglove (`/scene`, `foxglove.SceneUpdate`): the
//! terrain as a triangle mesh coloured by material, the obstacles as boxes, the predicted
//! path as a line (green while it is safe, red up to a predicted failure, grey when the
//! predictor could not tell) with a sphere at the failure, and the plan's waypoints.

use super::msgs::*;
use crate::predict::{Prediction, Verdict};
use crate::runtime::PlanStatus;
use crate::terrain::Terrain;

/// At most this many vertices along a side of the terrain mesh (the map's own grid, or a
/// coarser one for big maps: a 30 m site at 0.3 m is about 110 kB of JSON).
const MESH_SIDE: usize = 101;

/// The dashboard's colours for the materials (`web/map.js`), and the ground's without one.
const MATERIALS: &[(&str, &str)] = &[
    ("asphalt", "#4b4f55"),
    ("concrete", "#9aa0a6"),
    ("vinyl", "#c8ad7f"),
    ("artificial-turf", "#2f9e4f"),
    ("grass-gravel", "#8f9b55"),
    ("gravel", "#a29a8c"),
    ("mud", "#7a5632"),
    ("tarp", "#4a6fa5"),
];
const GROUND: &str = "#8a8272";

const SAFE: Color = Color {
    r: 0.18,
    g: 0.75,
    b: 0.35,
    a: 1.0,
};
const FAILING: Color = Color {
    r: 0.9,
    g: 0.15,
    b: 0.15,
    a: 1.0,
};
const UNKNOWN: Color = Color {
    r: 0.6,
    g: 0.6,
    b: 0.6,
    a: 1.0,
};
const PLAN: Color = Color {
    r: 0.2,
    g: 0.45,
    b: 0.95,
    a: 1.0,
};

fn mm(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

fn material_colour(material: Option<&str>) -> Color {
    let hex = material
        .and_then(|m| MATERIALS.iter().find(|(name, _)| *name == m))
        .map_or(GROUND, |(_, c)| c);
    Color::hex(hex, 1.0)
}

/// The terrain and its obstacles: entities `terrain` and `obstacles`.
pub fn terrain(t: &Terrain, ns: u64) -> SceneUpdate {
    let step = (t.nx.max(t.ny).saturating_sub(1) / (MESH_SIDE - 1)).max(1);
    let cols: Vec<usize> = (0..t.nx).step_by(step).collect();
    let rows: Vec<usize> = (0..t.ny).step_by(step).collect();
    let mut mesh = TriangleListPrimitive {
        pose: FoxglovePose::IDENTITY,
        points: Vec::with_capacity(cols.len() * rows.len()),
        color: Color::hex(GROUND, 1.0),
        colors: Vec::with_capacity(cols.len() * rows.len()),
        indices: Vec::new(),
    };
    for &j in &rows {
        for &i in &cols {
            let x = t.origin[0] + i as f64 * t.resolution;
            let y = t.origin[1] + j as f64 * t.resolution;
            // To the millimetre: a finer number is noise, and costs the file bytes.
            mesh.points.push(Vector3 {
                x: mm(x),
                y: mm(y),
                z: mm(t.sample(i, j)),
            });
            mesh.colors.push(material_colour(
                t.region_at(x, y).map(|r| r.material.as_str()),
            ));
        }
    }
    let w = cols.len() as u32;
    for r in 0..rows.len().saturating_sub(1) as u32 {
        for c in 0..w.saturating_sub(1) {
            let (a, b) = (r * w + c, r * w + c + 1);
            let (d, e) = (a + w, b + w);
            mesh.indices.extend([a, b, e, a, e, d]);
        }
    }
    let mut ground = SceneEntity::new("terrain", ns);
    ground.triangles.push(mesh);
    ground.metadata.push(KeyValuePair {
        key: "terrain".into(),
        value: t.name.clone(),
    });
    let mut obstacles = SceneEntity::new("obstacles", ns);
    for o in &t.obstacles {
        obstacles.cubes.push(CubePrimitive {
            pose: FoxglovePose::at(o.center[0], o.center[1], o.center[2], o.yaw),
            size: Vector3 {
                x: o.size[0],
                y: o.size[1],
                z: o.size[2],
            },
            color: Color {
                r: 0.55,
                g: 0.35,
                b: 0.2,
                a: 0.9,
            },
        });
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![ground, obstacles],
    }
}

/// The predicted path (entity `prediction`): a line through the predicted poses a little
/// above the ground, to the failure if there is one, and a sphere there.
pub fn prediction(p: Option<&Prediction>, ns: u64) -> SceneUpdate {
    let mut e = SceneEntity::new("prediction", ns);
    if let Some(p) = p {
        let colour = match p.verdict {
            Verdict::Ok => SAFE,
            Verdict::Unknown => UNKNOWN,
            _ => FAILING,
        };
        let until = p.failure.as_ref().map_or(f64::INFINITY, |f| f.t);
        let points: Vec<Vector3> = p
            .trajectory
            .iter()
            .filter(|q| q.t <= until)
            .map(|q| Vector3 {
                x: q.x,
                y: q.y,
                z: q.z + 0.05,
            })
            .collect();
        if let (Some(f), Some(last)) = (&p.failure, points.last()) {
            e.spheres.push(ball(
                Vector3 {
                    x: f.x,
                    y: f.y,
                    z: last.z,
                },
                0.35,
                FAILING,
            ));
        }
        e.lines.extend(strip(points, 0.06, colour));
        e.metadata.push(KeyValuePair {
            key: "verdict".into(),
            value: format!("{:?}", p.verdict).to_lowercase(),
        });
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![e],
    }
}

/// The plan (entity `plan`): a line through its waypoints on the ground and a sphere at
/// each, larger at the goal.
pub fn plan(p: &PlanStatus, t: &Terrain, ns: u64) -> SceneUpdate {
    let mut e = SceneEntity::new("plan", ns);
    let on_ground = |[x, y]: [f64; 2]| Vector3 {
        x,
        y,
        z: t.height_at(x, y) + 0.1,
    };
    let points: Vec<Vector3> = p.waypoints.iter().copied().map(on_ground).collect();
    e.spheres
        .extend(points.iter().map(|q| ball(*q, 0.15, PLAN)));
    e.spheres
        .extend(p.goal.map(|g| ball(on_ground(g), 0.4, PLAN)));
    e.lines.extend(strip(points, 0.04, PLAN));
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![e],
    }
}

/// A line through `points` (none for fewer than two).
fn strip(points: Vec<Vector3>, thickness: f64, color: Color) -> Option<LinePrimitive> {
    (points.len() >= 2).then(|| LinePrimitive {
        r#type: 0,
        pose: FoxglovePose::IDENTITY,
        thickness,
        scale_invariant: false,
        points,
        color,
        colors: Vec::new(),
        indices: Vec::new(),
    })
}

/// A sphere of diameter `d` at `at`.
fn ball(at: Vector3, d: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: FoxglovePose::at(at.x, at.y, at.z, 0.0),
        size: Vector3 { x: d, y: d, z: d },
        color,
    }
}

#[cfg(test)]
mod tests;
