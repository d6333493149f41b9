//! The terrain label on the default site, checked against the ground truth of its
//! materials: the embedded robot driven over the site's asphalt road, its artificial-turf
//! patch and its grass-gravel, every label the server streams compared with the material
//! under the robot.

use super::*;
use tracksight::terrain::Terrain;

/// What one drive saw: labels the server gave while the robot had been on one material
/// for the classifier's whole window, how many named it right (or named it with the
/// terrains alike to it) and how many exactly; the same for the confident ones (score at
/// least 0.6, the dashboard's threshold for stating a label as fact rather than as a
/// question).
#[derive(Debug, Default)]
struct Tally {
    labels: usize,
    exact: usize,
    right: usize,
    confident: usize,
    confident_right: usize,
    named: std::collections::BTreeMap<String, usize>,
}

/// Drives like an operator exploring (arcs both ways, a turn on the spot) from `start` and
/// tallies the labels against `truth` under the robot.
async fn drive_and_tally(start: &str, truth: &Terrain) -> Tally {
    let server = Server::start(tracksight::config::ServeArgs {
        terrain: Some("disaster-site".into()),
        start: Some(start.parse().unwrap()),
        ..Default::default()
    })
    .await;
    let mut c = Client::connect(&server).await;
    c.take_control().await;
    let mut tally = Tally::default();
    // Materials under the robot over the classifier's window and lag (5 s and 1.5 s;
    // telemetry at 30 Hz): a label counts only when they were all one, so that a window
    // straddling a border is not judged.
    let mut under: std::collections::VecDeque<String> = Default::default();
    let mut seq = 0;
    // Explore twice over, the second time mirrored.
    let mirrored = EXPLORE.map(|(v, w)| (v, -w));
    for (v, w) in EXPLORE.into_iter().chain(mirrored) {
        let until = Instant::now() + Duration::from_secs_f64(2.5);
        let mut tick = tokio::time::interval(Duration::from_millis(50));
        while Instant::now() < until {
            let m = tokio::select! {
                _ = tick.tick() => {
                    seq += 1;
                    c.send(json!({"type": "cmd", "v": v, "w": w, "seq": seq})).await;
                    continue;
                }
                m = c.next_or_close(S) => m.expect("socket stays open"),
            };
            if m["type"] == "telemetry" {
                let (x, y) = pose_xy(&m);
                under.push_back(truth.material_at(x, y).to_string());
                if under.len() > UNDER {
                    under.pop_front();
                }
            }
            if m["type"] != "terrain_class" || m["window"] != "ready" || under.len() < UNDER {
                continue;
            }
            let Some(label) = m["label"].as_str() else {
                continue;
            };
            if under.iter().any(|u| *u != under[0]) {
                continue;
            }
            let exact = label == under[0];
            // Named right: the label, or a terrain the model names together with it.
            let right = exact
                || m["alike"]
                    .as_array()
                    .is_some_and(|a| a.iter().any(|l| *l == under[0]));
            let top = m["score"].as_f64().unwrap_or(0.0);
            tally.exact += exact as usize;
            tally.labels += 1;
            tally.right += right as usize;
            if top >= 0.6 {
                tally.confident += 1;
                tally.confident_right += right as usize;
            }
            *tally.named.entry(label.to_string()).or_default() += 1;
        }
    }
    server.stop().await.expect("clean shutdown");
    tally
}

/// The shipped model names the ground under the robot right (or as a terrain it names
/// together with it: artificial turf and grass-gravel, which the robot's motion does not
/// tell apart) in at least 75 % of labels on the default site's road, turf patch and
/// grass field, the confident ones in at least 90 %; on the grass hill, steeper than any
/// ground it was trained on, it says so instead of guessing. Before the model measured
/// the ground's shape it named 3 % right, 243 of 265 confidently wrong.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_terrain_label_on_the_default_site_matches_its_materials() {
    let truth = Terrain::builtin("disaster-site").unwrap().unwrap();
    let mut all = Tally::default();
    // Two drives at a time (each is mostly waiting on the robot's clock).
    let (asphalt, turf) = tokio::join!(
        drive_and_tally("4.0,5.5,0", &truth),
        drive_and_tally("24.0,2.0,0", &truth)
    );
    let (grass, hill) = tokio::join!(
        drive_and_tally("4.5,13.0,0", &truth),
        drive_and_tally("5.0,22.0,0", &truth)
    );
    for (material, t) in [
        ("asphalt", asphalt),
        ("artificial-turf", turf),
        ("grass-gravel", grass),
        ("grass-gravel hill", hill),
    ] {
        eprintln!(
            "{material}: {} of {} labels right ({} exactly), {} of {} confident ones; named {:?}",
            t.right, t.labels, t.exact, t.confident_right, t.confident, t.named
        );
        assert!(t.labels >= 5, "{material}: too few labels to judge: {t:?}");
        if material.ends_with("hill") {
            let wrong = t.confident - t.confident_right;
            assert!(
                wrong as f64 <= 0.1 * t.labels as f64,
                "on the hill {wrong} of {} labels are confidently wrong: {t:?}",
                t.labels
            );
            continue;
        }
        all.labels += t.labels;
        all.exact += t.exact;
        all.right += t.right;
        all.confident += t.confident;
        all.confident_right += t.confident_right;
    }
    let share = all.right as f64 / all.labels as f64;
    let confident = all.confident_right as f64 / all.confident.max(1) as f64;
    eprintln!(
        "all: {:.0} % of {} labels right ({:.0} % exactly); {:.0} % of {} confident ones",
        100.0 * share,
        all.labels,
        100.0 * all.exact as f64 / all.labels as f64,
        100.0 * confident,
        all.confident
    );
    assert!(share >= 0.75, "{all:?}");
    assert!(confident >= 0.9, "{all:?}");
}

/// Telemetry samples that span the classifier's window and lag.
const UNDER: usize = 290;
