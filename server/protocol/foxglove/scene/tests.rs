use super::*;
use crate::predict::{Failure, TrajectoryPoint};

fn path(verdict: Verdict, failure_t: Option<f64>) -> Prediction {
    Prediction {
        verdict,
        reason: None,
        failure: failure_t.map(|t| Failure {
            kind: verdict,
            t,
            x: 1.0,
            y: 0.0,
            contact: None,
        }),
        trajectory: (0..=30)
            .map(|k| TrajectoryPoint {
                t: k as f64 * 0.1,
                x: k as f64 * 0.05,
                y: 0.0,
                z: 0.2,
                roll: 0.0,
                pitch: 0.0,
                yaw: 0.0,
            })
            .collect(),
        compute_ms: 1.0,
        cmd: crate::geom::Twist::new(0.5, 0.0),
        horizon_s: 3.0,
    }
}

#[test]
fn the_terrain_is_a_mesh_coloured_by_material_with_its_obstacles_as_boxes() {
    let t = Terrain::builtin("disaster-site").unwrap().unwrap();
    let update = terrain(&t, 5);
    let [ground, boxes] = &update.entities[..] else {
        panic!("two entities: {:?}", update.entities.len())
    };
    assert_eq!(
        (ground.id.as_str(), boxes.id.as_str()),
        ("terrain", "obstacles")
    );
    let mesh = &ground.triangles[0];
    let n = mesh.points.len();
    assert!(n <= MESH_SIDE * MESH_SIDE && n > 50 * 50, "{n} vertices");
    assert_eq!(mesh.colors.len(), n);
    assert_eq!(mesh.indices.len() % 3, 0);
    assert!(mesh.indices.iter().all(|&i| (i as usize) < n));
    // The site's road is asphalt: some vertices have its colour, and the heights vary.
    let asphalt = Color::hex("#4b4f55", 1.0);
    assert!(mesh.colors.contains(&asphalt));
    let (lo, hi) = mesh
        .points
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.z), b.max(p.z)));
    assert!(hi - lo > 0.5, "{lo}..{hi}");
    assert_eq!(boxes.cubes.len(), t.obstacles.len());
    // The same in the schema's terms: the message validates structurally.
    assert_eq!(ground.frame_id, MAP);
    let v = serde_json::to_value(&update).unwrap();
    assert!(v["entities"][0]["triangles"][0]["points"][0]["x"].is_f64());
}

#[test]
fn the_predicted_path_is_green_when_safe_and_red_to_its_failure_with_a_sphere() {
    let ok = prediction(Some(&path(Verdict::Ok, None)), 1);
    let line = &ok.entities[0].lines[0];
    assert_eq!((line.color, line.points.len()), (SAFE, 31));
    assert!(ok.entities[0].spheres.is_empty());
    let hit = prediction(Some(&path(Verdict::Collision, Some(1.0))), 1);
    let e = &hit.entities[0];
    assert_eq!(e.lines[0].color, FAILING);
    assert_eq!(e.lines[0].points.len(), 11, "to the failure at 1 s");
    assert_eq!(e.spheres[0].pose.position.x, 1.0);
    // No prediction: the entity is emptied, not left showing an old path.
    let none = prediction(None, 1);
    assert_eq!(none.entities[0].id, "prediction");
    assert!(none.entities[0].lines.is_empty());
}

#[test]
fn the_plan_is_a_line_through_its_waypoints_with_the_goal_marked() {
    let t = Terrain::flat("f", 10.0, 0.5, 0.8);
    let p = PlanStatus {
        goal: Some([4.0, 4.0]),
        waypoints: vec![[0.0, 0.0], [2.0, 2.0], [4.0, 4.0]],
        ..Default::default()
    };
    let e = &plan(&p, &t, 1).entities[0];
    assert_eq!(e.lines[0].points.len(), 3);
    assert_eq!(e.spheres.len(), 4, "each waypoint and the goal");
    assert!(e.spheres[3].size.x > e.spheres[0].size.x);
}
