//! The rear view (issue 43): the embedded robot's rear camera in the Camera card while it
//! reverses, mirrored and labelled "REAR camera", the front view again when it drives
//! forward, the operator's pin; without a rear camera nothing changes. Pictures:
//! `tests/artifacts/rear-view*.png`.

use super::*;

/// The camera card as drawn: its tag's text and source, the toggle, the canvas's label, and
/// the mean colour of the picture's top third and of each of 16 x 9 blocks (to tell one
/// picture from another).
const LOOK: &str = r#"
    const cv = document.getElementById("camera-view"), g = cv.getContext("2d");
    const tag = document.getElementById("camera-tag"), pick = document.getElementById("camera-pick");
    const d = g.getImageData(0, 0, cv.width, cv.height).data;
    const blocks = new Array(16 * 9).fill(0), top = [0, 0, 0];
    let n = 0;
    for (let y = 0; y < cv.height; y++) for (let x = 0; x < cv.width; x++) {
      const p = (y * cv.width + x) * 4, b = Math.floor(y * 9 / cv.height) * 16 + Math.floor(x * 16 / cv.width);
      blocks[b] += (d[p] + d[p + 1] + d[p + 2]) / 3 / (cv.width * cv.height / 144);
      if (y < cv.height / 3) { top[0] += d[p]; top[1] += d[p + 1]; top[2] += d[p + 2]; n++; }
    }
    return { tag: tag.textContent, source: tag.dataset.source || null, pick: pick.hidden ? null : pick.textContent,
             aria: cv.getAttribute("aria-label"), top: top.map((v) => Math.round(v / n)), blocks,
             cmd_v: window.tracksight.state.telemetry?.cmd?.v ?? null };
"#;

async fn look(c: &fantoccini::Client) -> serde_json::Value {
    c.execute(LOOK, vec![]).await.unwrap()
}

/// How far apart two pictures are: the mean difference of their blocks' brightness (0-255).
fn apart(a: &serde_json::Value, b: &serde_json::Value) -> f64 {
    let (a, b) = (
        a["blocks"].as_array().unwrap(),
        b["blocks"].as_array().unwrap(),
    );
    a.iter()
        .zip(b)
        .map(|(x, y)| (x.as_f64().unwrap() - y.as_f64().unwrap()).abs())
        .sum::<f64>()
        / a.len() as f64
}

/// Polls the card until `pred` holds, for up to `limit`.
async fn wait_look(
    c: &fantoccini::Client,
    what: &str,
    limit: Duration,
    pred: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let deadline = Instant::now() + limit;
    loop {
        let v = look(c).await;
        if pred(&v) {
            return v;
        }
        assert!(
            Instant::now() < deadline,
            "waited {limit:?} for {what}: tag {:?} ({}), pick {}, top {}",
            v["tag"],
            v["source"],
            v["pick"],
            v["top"]
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The disaster site's start (2, 5.5) heading +x: the road and the sky ahead, the site's
/// perimeter wall 1.9 m behind (a rear camera sees it fill the top of its picture). S
/// held: the card shows the rear camera, labelled, mirrored, its picture not the front
/// view's (the wall's dark top instead of the sky); let go, it stays; W: the front view
/// again. The toggle pins the rear camera while driving forward, and back to auto. At a
/// phone's 390 x 844 the label and the toggle are neither covered nor cut.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reversing_shows_the_rear_camera_mirrored_and_driving_forward_the_front_view() {
    let d = Dashboard::open(tracksight::config::ServeArgs {
        terrain: Some("disaster-site".into()),
        ..Default::default()
    })
    .await;
    let c = &d.c;
    d.take_control().await;
    // The rear camera's frames come: the toggle is offered, the front view still shown.
    let front = wait_look(c, "the rear camera offered", Duration::from_secs(10), |v| {
        v["pick"] == "auto" && v["tag"] == "rendered view"
    })
    .await;
    assert!(
        front["top"][2].as_f64().unwrap() > 150.0,
        "sky ahead: {}",
        front["top"]
    );

    d.keys(keys().then(KeyAction::Down { value: 's' })).await;
    let rear = wait_look(c, "the rear camera", Duration::from_secs(10), |v| {
        v["source"] == "rear" && v["tag"].as_str().is_some_and(|t| t.starts_with("REAR camera · mirrored"))
            // The first frame drawn (not the dark "waiting" card): the wall and the ground.
            && v["top"][2].as_f64().is_some_and(|b| b > 0.0 && b < 100.0)
    })
    .await;
    d.keys(keys().then(KeyAction::Up { value: 's' })).await;
    eprintln!(
        "front {} -> rear {}: {:?}",
        front["top"], rear["top"], rear["tag"]
    );
    assert_eq!(
        rear["aria"], "The view from the robot's rear camera, mirrored",
        "{rear}"
    );
    let moved = apart(&front, &rear);
    assert!(
        moved > 20.0,
        "the rear picture is not the front one: {moved:.1} apart"
    );
    d.screenshot("rear-view.png").await;
    // At rest after reversing: still the rear camera.
    tokio::time::sleep(Duration::from_millis(700)).await;
    let still = look(c).await;
    assert_eq!(still["source"], "rear", "{still}");

    // On a phone: the label (as much of it as fits) and the toggle in full, uncovered.
    super::layout_stress::viewport(c, 390, 844).await;
    let subjects = serde_json::json!([
        "#camera-tag",
        "#camera-pick",
        "#banner",
        "#alert",
        "#legend",
        ".map-tools button",
        ".pill"
    ]);
    let deadline = Instant::now() + Duration::from_secs(5);
    let found = loop {
        let v = c
            .execute(super::layout_stress::AUDIT, vec![subjects.clone()])
            .await
            .unwrap();
        if v["problems"].as_array().is_some_and(|p| p.is_empty()) || Instant::now() > deadline {
            break v;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let png = c.screenshot().await.unwrap();
    std::fs::write(artifacts().join("rear-view-390x844.png"), &png).unwrap();
    let phone = look(c).await;
    eprintln!("390 x 844: {found}; the tag reads {:?}", phone["tag"]);
    assert_eq!(found["problems"], serde_json::json!([]), "{found}");
    let seen = found["seen"].as_array().unwrap();
    for id in ["#camera-tag", "#camera-pick"] {
        assert!(
            seen.contains(&serde_json::json!(id)),
            "{id} not shown: {found}"
        );
    }
    assert!(
        phone["tag"].as_str().is_some_and(|t| t.starts_with("REAR")),
        "{phone}"
    );
    super::layout_stress::viewport(c, 1366, 768).await;

    // Forward: the front view again (the sky back at the top).
    d.keys(keys().then(KeyAction::Down { value: 'w' })).await;
    let again = wait_look(c, "the front view again", Duration::from_secs(10), |v| {
        v["tag"] == "rendered view" && v["top"][2].as_f64().is_some_and(|b| b > 150.0)
    })
    .await;
    assert_eq!(again["aria"], "The view from the robot's camera");
    assert!(apart(&rear, &again) > 20.0);
    // Pinned to the rear while driving forward; back to auto, the front view.
    click_id(c, "camera-pick").await; // front
    click_id(c, "camera-pick").await; // rear
    let pinned = wait_look(c, "the rear camera pinned", Duration::from_secs(5), |v| {
        v["pick"] == "rear" && v["source"] == "rear"
    })
    .await;
    assert!(
        pinned["tag"].as_str().unwrap().starts_with("REAR camera"),
        "{pinned}"
    );
    click_id(c, "camera-pick").await; // auto
    wait_look(c, "auto: the front view", Duration::from_secs(5), |v| {
        v["pick"] == "auto" && v["tag"] == "rendered view"
    })
    .await;
    d.keys(keys().then(KeyAction::Up { value: 'w' })).await;
    d.close().await;
}

/// A robot without a rear camera (`"rear_camera": null` in its description): no toggle,
/// and reversing keeps the front view (the "driving blind" banner covers reversing on a
/// live map).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_a_rear_camera_reversing_changes_nothing() {
    let mut robot: serde_json::Value =
        serde_json::from_str(include_str!("../../assets/robots/storm.json")).unwrap();
    robot["sensors"]["rear_camera"] = serde_json::Value::Null;
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("no-rear.json");
    std::fs::write(&file, robot.to_string()).unwrap();
    let d = Dashboard::open(tracksight::config::ServeArgs {
        terrain: Some("disaster-site".into()),
        robot: Some(file.display().to_string()),
        ..Default::default()
    })
    .await;
    let c = &d.c;
    d.take_control().await;
    d.keys(keys().then(KeyAction::Down { value: 's' })).await;
    // Reversing, and for a second more: the rendered front view all along.
    let v = wait_look(c, "reversing", Duration::from_secs(10), |v| {
        v["cmd_v"].as_f64().is_some_and(|v| v < -0.05)
    })
    .await;
    let until = Instant::now() + Duration::from_secs(1);
    let mut v = v;
    loop {
        assert_eq!(
            (v["tag"].as_str(), v["pick"].as_str()),
            (Some("rendered view"), None),
            "{v}"
        );
        if Instant::now() > until {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
        v = look(c).await;
    }
    let (status, body) = crate::util::get(d.server.addr, "/api/camera.jpg?camera=rear").await;
    assert_eq!(status, 404, "{body}");
    d.keys(keys().then(KeyAction::Up { value: 's' })).await;
    d.close().await;
}
