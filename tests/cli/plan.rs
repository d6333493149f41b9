//! `tracksight plan` and `tracksight drive` as a user runs them: the physics planner and
//! the kinematic one on the ridge and on moderate ground, explore mode and the live map, and
//! bad input refused.

use super::{exe, json_of, refused};

fn points(v: &serde_json::Value) -> Vec<(f64, f64)> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let a = p.as_array().unwrap();
            let n = a.len();
            // waypoints are [x, y]; a drive's path is [t, x, y].
            (a[n - 2].as_f64().unwrap(), a[n - 1].as_f64().unwrap())
        })
        .collect()
}

/// On the seed's ridge (4.5) the kinematic plan goes straight over the ridge; the physics
/// plan finds the ridge infeasible and goes through the saddle near x = 4.3. Driving them,
/// the kinematic plan fails at the ridge and the physics plan arrives.
#[test]
fn on_the_ridge_the_physics_planner_goes_through_the_saddle_and_arrives() {
    let common = [
        "--terrain",
        "ridge",
        "--start",
        "1.0,0.8",
        "--goal",
        "1.0,4.7",
    ];
    let kin = json_of(&[&["plan"][..], &common, &["--kinematic"]].concat());
    let phy = json_of(&[&["plan"][..], &common].concat());
    assert_eq!(kin["found"], true);
    assert_eq!(phy["found"], true);
    assert_eq!(kin["edges_simulated"], 0);
    assert!(phy["edges_simulated"].as_u64().unwrap() > 10, "{phy}");
    // Where each crosses the ridge (y 2.5..3.0).
    let crossing = |plan: &serde_json::Value| {
        points(&plan["waypoints"])
            .into_iter()
            .filter(|p| p.1 > 2.4 && p.1 < 3.1)
            .collect::<Vec<_>>()
    };
    let (ck, cp) = (crossing(&kin), crossing(&phy));
    assert!(
        !ck.is_empty() && ck.iter().all(|p| p.0 < 2.0),
        "kinematic: {ck:?}"
    );
    assert!(
        !cp.is_empty() && cp.iter().all(|p| (p.0 - 4.3).abs() < 0.6),
        "physics: {cp:?}"
    );
    assert!(phy["length"].as_f64().unwrap() > kin["length"].as_f64().unwrap() + 2.0);

    let start = [
        "--terrain",
        "ridge",
        "--start",
        "1.0,0.8,1.571",
        "--goal",
        "1.0,4.7",
    ];
    let d_phy = json_of(&[&["drive"][..], &start, &["--planner", "physics"]].concat());
    assert_eq!(d_phy["reached"], true, "{}", d_phy["failure"]);
    assert!(d_phy["failure"].is_null());
    let end = *points(&d_phy["path"]).last().unwrap();
    assert!((end.0 - 1.0).hypot(end.1 - 4.7) < 0.3, "{end:?}");
    let d_kin = json_of(&[&["drive"][..], &start, &["--planner", "kinematic"]].concat());
    assert_eq!(d_kin["reached"], false);
    let kind = d_kin["failure"]["kind"].as_str().unwrap();
    assert!(["stuck", "tipover"].contains(&kind), "{}", d_kin["failure"]);
    let y = d_kin["failure"]["y"].as_f64().unwrap();
    assert!(
        y > 2.0 && y < 3.0,
        "fails at the ridge: {}",
        d_kin["failure"]
    );
}

/// On the seed's moderate terrain (4.4) the physics planner matches the kinematic one:
/// every edge of the shortest path is drivable.
#[test]
fn on_moderate_terrain_both_planners_give_the_same_path_length() {
    for (start, goal) in [("0.6,0.6", "3.4,3.4"), ("0.6,3.4", "3.4,0.6")] {
        let args = [
            "plan",
            "--terrain",
            "moderate",
            "--start",
            start,
            "--goal",
            goal,
        ];
        let phy = json_of(&args);
        let kin = json_of(&[&args[..], &["--kinematic"]].concat());
        assert_eq!(phy["found"], true);
        assert!(phy["edges_simulated"].as_u64().unwrap() > 0);
        let (lp, lk) = (
            phy["length"].as_f64().unwrap(),
            kin["length"].as_f64().unwrap(),
        );
        assert!(
            (lp - lk).abs() < 1e-9,
            "{start} -> {goal}: physics {lp} m, kinematic {lk} m"
        );
    }
}

#[test]
fn plan_and_drive_refuse_bad_input_with_exit_2() {
    for args in [
        &[
            "plan",
            "--terrain",
            "ridge",
            "--start",
            "1,1",
            "--goal",
            "9,9",
        ][..],
        &[
            "plan",
            "--terrain",
            "ridge",
            "--start",
            "1,1",
            "--goal",
            "2,2",
            "--resolution",
            "0",
        ],
        &[
            "drive",
            "--terrain",
            "ridge",
            "--start",
            "1,1,0",
            "--goal",
            "2,2",
            "--timeout",
            "-3",
        ],
        &[
            "drive",
            "--terrain",
            "ridge",
            "--start",
            "1,1,0",
            "--goal",
            "2,2",
            "--controller",
            "magic",
        ],
        &[
            "plan",
            "--terrain",
            "ridge",
            "--start",
            "1,1",
            "--goal",
            "2,2",
            "--cost",
            "1,-1,0",
        ],
        &[
            "drive",
            "--terrain",
            "ridge",
            "--start",
            "1,1,0",
            "--goal",
            "2,2",
            "--explore",
            "0.1",
        ],
    ] {
        refused(args);
    }
}

/// Explore mode: the planner starts blind (unknown ground is assumed passable) and learns
/// the ground around the robot at every waypoint; it still gets there, over the culvert
/// road of the disaster site.
#[test]
fn drive_in_explore_mode_learns_the_ground_and_arrives() {
    let d = json_of(&[
        "drive",
        "--terrain",
        "disaster-site",
        "--start",
        "2,5.5,0",
        "--goal",
        "12,5.5",
        "--explore",
        "2.5",
    ]);
    assert_eq!(d["reached"], true, "{}", d["failure"]);
    assert!(
        d["plans"].as_u64().unwrap() > 5,
        "replans at waypoints: {}",
        d["plans"]
    );
    assert!(d["edges_simulated"].as_u64().unwrap() > 0);
}

/// `drive --map live`: the planner starts blind and the robot maps the ground with its depth
/// camera. Facing the road barrier from 4.9 m (beyond the camera's 4 m), the first plan runs
/// straight through it; the robot sees it, replans as it maps, goes round its end and
/// reaches the goal behind it, never inside it.
#[test]
fn drive_on_a_live_map_replans_round_the_barrier_it_had_not_seen() {
    let d = json_of(&[
        "drive",
        "--terrain",
        "disaster-site",
        "--start",
        "9.5,2.5,1.5708",
        "--goal",
        "9.5,9.5",
        "--map",
        "live",
        "--timeout",
        "90",
    ]);
    assert_eq!(d["reached"], true, "{}", d["failure"]);
    // The barrier: 1.8 x 0.4 m centred at (9.5, 7.6).
    let inside = |x: f64, y: f64| (x - 9.5).abs() < 0.9 && (y - 7.6).abs() < 0.2;
    let first = d["waypoints"].as_array().unwrap();
    assert!(
        first
            .iter()
            .any(|w| inside(w[0].as_f64().unwrap(), w[1].as_f64().unwrap())),
        "the first plan did not know the barrier: {first:?}"
    );
    assert!(
        d["plans"].as_u64().unwrap() > 2,
        "replanned as it mapped: {}",
        d["plans"]
    );
    never_through_the_barrier(&d);
    assert!(
        d["mapped_cells"].as_u64().unwrap() > 5000,
        "{}",
        d["mapped_cells"]
    );
    // Both ways of learning the ground at once are refused.
    let out = exe()
        .args([
            "drive",
            "--terrain",
            "flat",
            "--start",
            "1,1,0",
            "--goal",
            "3,3",
            "--map",
            "live",
            "--explore",
            "2",
        ])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Asserts a drive's path never enters the disaster site's road barrier (1.8 x 0.4 m
/// centred at (9.5, 7.6)).
pub(crate) fn never_through_the_barrier(drive: &serde_json::Value) {
    for p in drive["path"].as_array().unwrap() {
        let (x, y) = (p[1].as_f64().unwrap(), p[2].as_f64().unwrap());
        assert!(
            !((x - 9.5).abs() < 0.9 && (y - 7.6).abs() < 0.2),
            "the robot drove through the barrier at ({x:.2}, {y:.2})"
        );
    }
}
