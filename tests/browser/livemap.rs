//! The live map on the dashboard (`serve --map live`): the server starts blind and the map
//! shows what the robot's depth camera has seen, growing as it drives; ground it has not
//! seen is dark, and a path into it is said to be unmapped.

use super::layout_stress::{audit_into, viewport, SIZES};
use super::*;

/// The colour the dashboard draws ground the map has never seen (`UNSEEN_RGB` in
/// web/livemap.js).
const UNSEEN: [i64; 3] = [27, 31, 36];

/// The N of the status line "live map: N m² seen".
fn seen_m2(text: &str) -> f64 {
    text.strip_prefix("live map: ")
        .and_then(|t| t.split(" m²").next())
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or(f64::NAN)
}

/// Once every tile that came is drawn: the status line's figure and the area the map layer
/// draws as anything but unseen (m², from its pixels).
async fn drawn(c: &fantoccini::Client) -> (f64, f64) {
    let v = wait_js(
        c,
        "the live map's tiles drawn",
        Duration::from_secs(10),
        r#"const live = window.tracksight.map.live;
           if (!live || !live.drawn || !live.messages) return null;
           const cv = live.canvas, d = live.ctx.getImageData(0, 0, cv.width, cv.height).data;
           const U = [27, 31, 36];
           let seen = 0, n = 0;
           for (let p = 0; p < d.length; p += 4 * 3) {
             n++;
             if (Math.abs(d[p] - U[0]) + Math.abs(d[p + 1] - U[1]) + Math.abs(d[p + 2] - U[2]) > 4) seen++;
           }
           const m2 = (seen / n) * cv.width * cv.height * live.placement.mPerPx ** 2;
           return [document.getElementById("map-status").textContent, m2];"#,
    )
    .await;
    let status = v[0].as_str().unwrap().to_string();
    (seen_m2(&status), v[1].as_f64().unwrap())
}

/// The dashboard on a live map (`--map live`), 3 m south of the road barrier, once it says
/// the map is live and how much of it the robot has seen.
async fn live_dashboard() -> Dashboard {
    live_dashboard_at(3.0).await
}

/// The dashboard on a live map, facing the road barrier from `y` (the map's edge behind).
async fn live_dashboard_at(y: f64) -> Dashboard {
    let args = tracksight::config::ServeArgs {
        map: Some(tracksight::mapping::MapMode::Live),
        ..facing_barrier(y)
    };
    let d = Dashboard::open(args).await;
    wait_text(&d.c, "map-status", "the live map's first tiles", |t| {
        seen_m2(t) > 0.5
    })
    .await;
    d
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_live_map_grows_as_the_robot_drives_and_unseen_ground_is_dark() {
    let d = live_dashboard().await;
    let c = &d.c;
    the_legend_is_the_live_maps(c).await;
    let (seen0, drawn0) = drawn(c).await;
    // What the map draws as seen is at least what the server says it has seen (the rest of
    // the drawn area: ground a ray passed over, drops).
    assert!(
        drawn0 >= 0.8 * seen0,
        "drew {drawn0:.1} m² of {seen0:.1} m² seen"
    );

    d.take_control().await;
    let (y0, status, drawn1) = driving_north_grows_the_map(&d, seen0, drawn0).await;
    unseen_ground_is_dark_on_screen(c).await;

    // Curving left, the path enters ground the camera has not seen: the Prediction card
    // says so in words (not "over budget"), and the map draws it green up to there and amber
    // after. The key stays down while the page is looked at.
    d.keys(
        keys()
            .then(KeyAction::Down { value: 'w' })
            .then(KeyAction::Down { value: 'a' }),
    )
    .await;
    let (verdict, path) = the_unmapped_path_is_said_and_drawn(c).await;
    d.screenshot("live-map.png").await;
    the_depth_image_is_false_colour(c).await;
    d.screenshot("live-map-depth.png").await;
    d.keys(
        keys()
            .then(KeyAction::Up { value: 'a' })
            .then(KeyAction::Up { value: 'w' }),
    )
    .await;
    eprintln!(
        "live map: {seen0:.1} m² seen at rest, {status} after driving from y {y0:.2}; \
         drawn {drawn0:.1} -> {drawn1:.1} m²; {verdict}; path {path}; \
         screenshot in tests/artifacts/live-map.png"
    );
    d.close().await;
}

/// The legend speaks of the live map, and the rule its obstacle entry names holds.
async fn the_legend_is_the_live_maps(c: &fantoccini::Client) {
    // The legend speaks of the live map (its obstacles are the faces it saw), not of the
    // terrain file's materials.
    let legend = wait_text(c, "legend", "the live map's legend", |t| {
        t.contains("live map")
    })
    .await;
    assert!(
        legend.contains("not seen yet")
            && legend.contains("drop")
            && legend.contains("obstacle face: a step over 12 cm")
            && !legend.contains("μ"),
        "{legend}"
    );
    // The rule that legend entry names: a seen cell 20 cm above its neighbours is drawn as
    // an obstacle's face, one 5 cm above them is drawn as ground.
    let face = c
        .execute(
            r#"const live = window.tracksight.map.live;
               const cell = (h) => Object.assign(Object.create(Object.getPrototypeOf(live)),
                 { nx: 3, ny: 3, res: 0.05, range: [0, 0.3], mm: new Int16Array([0, 0, 0, 0, h, 0, 0, 0, 0]) })
                 .cellColour(1, 1, h / 1000).map(Math.round);
               return { high: cell(200), low: cell(50) };"#,
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(face["high"], serde_json::json!([201, 209, 218]), "{face}");
    assert_ne!(face["low"], serde_json::json!([201, 209, 218]), "{face}");
}

/// Drives north for 3 s: the seen area the server reports (`seen0` at rest) and the one
/// drawn (`drawn0`) grow. Returns where it started, the status line after and the area drawn.
async fn driving_north_grows_the_map(d: &Dashboard, seen0: f64, drawn0: f64) -> (f64, String, f64) {
    let c = &d.c;
    let y0 = metres(&wait_text(c, "pose-y", "a position", |t| metres(t).is_finite()).await);
    d.keys(
        keys()
            .then(KeyAction::Down { value: 'w' })
            .then(hold(3000))
            .then(KeyAction::Up { value: 'w' }),
    )
    .await;
    wait_text_for(
        c,
        "pose-y",
        "the robot to drive north",
        Duration::from_secs(20),
        |t| metres(t) > y0 + 0.8,
    )
    .await;
    wait_text(c, "cmd-v", "a stop", |t| t.starts_with("0.00")).await;
    // The camera saw the ground ahead as the robot drove: the figure and the drawing grew.
    let status = wait_text(c, "map-status", "the seen area to grow", |t| {
        seen_m2(t) > seen0 + 1.0
    })
    .await;
    let (seen1, drawn1) = drawn(c).await;
    assert!(
        drawn1 > drawn0 + 1.0 && drawn1 >= 0.8 * seen1,
        "drew {drawn0:.1} then {drawn1:.1} m², the server saw {seen0:.1} then {seen1:.1} m²"
    );
    (y0, status, drawn1)
}

/// On screen: ground never in the camera's view is drawn unseen, ground in it as terrain.
async fn unseen_ground_is_dark_on_screen(c: &fantoccini::Client) {
    // On screen: ground 3 m to the robot's left (never in the camera's view) is drawn
    // unseen; ground 1.5 m ahead (in it) is drawn as terrain.
    let v = wait_js(
        c,
        "the map drawn on screen",
        Duration::from_secs(5),
        r#"const { map, state } = window.tracksight;
           const live = map.live, p = state.telemetry.pose;
           if (!live.drawn) return null;
           const g = map.canvas.getContext("2d"), dpr = map.dpr || 1;
           const screen = (x, y) => {
             const [sx, sy] = map.toScreen(x, y);
             const d = g.getImageData(Math.round(sx * dpr), Math.round(sy * dpr), 1, 1).data;
             return { on: sx > 0 && sy > 0 && sx * dpr < map.canvas.width && sy * dpr < map.canvas.height,
                      rgb: [d[0], d[1], d[2]] };
           };
           const at = (f, l) => [p.x + f * Math.cos(p.yaw) - l * Math.sin(p.yaw),
                                 p.y + f * Math.sin(p.yaw) + l * Math.cos(p.yaw)];
           const side = at(-1.0, 3.0), ahead = at(1.5, 0.4);
           return { side: { ...screen(...side), layer: live.pixelAt(...side), cell: live.cellAt(...side) },
                    ahead: { ...screen(...ahead), layer: live.pixelAt(...ahead), cell: live.cellAt(...ahead) } };"#,
    )
    .await;
    let rgb = |p: &serde_json::Value| -> [i64; 3] { serde_json::from_value(p.clone()).unwrap() };
    let off = |a: [i64; 3]| (0..3).map(|k| (a[k] - UNSEEN[k]).abs()).sum::<i64>();
    let (side, ahead) = (&v["side"], &v["ahead"]);
    assert!(side["on"] == true && ahead["on"] == true, "{v}");
    assert_eq!(side["cell"], -32768, "the side was never observed: {v}");
    assert!(
        off(rgb(&side["rgb"])) <= 4 && off(rgb(&side["layer"])) <= 4,
        "unseen ground is not drawn {UNSEEN:?}: {v}"
    );
    assert!(
        ahead["cell"].as_i64().unwrap() > -32766,
        "the ground ahead was observed: {v}"
    );
    let [r, g, b] = rgb(&ahead["layer"]);
    assert!(
        off(rgb(&ahead["rgb"])) > 30 && off([r, g, b]) > 30 && !(r > 2 * g && r > 100),
        "the ground ahead is drawn as terrain (not unseen, not a drop): {v}"
    );
}

/// With the robot curving left into unseen ground: the Prediction card's verdict, and the
/// path drawn green, then amber (what the page said of it).
async fn the_unmapped_path_is_said_and_drawn(
    c: &fantoccini::Client,
) -> (String, serde_json::Value) {
    let verdict = wait_text_for(
        c,
        "pred-verdict",
        "the unmapped ground said",
        Duration::from_secs(15),
        |t| t.starts_with("UNMAPPED ground"),
    )
    .await;
    assert!(
        verdict.contains("the map has not seen it") && !verdict.contains("budget"),
        "{verdict}"
    );
    let path = wait_js(
        c,
        "the path drawn green, then amber",
        Duration::from_secs(10),
        r#"const { map } = window.tracksight;
           const p = map.prediction;
           if (!p || map.predictionStale || p.reason !== "unmapped" || !p.failure) return null;
           const g = map.canvas.getContext("2d"), dpr = map.dpr || 1;
           // Any pixel within 4 px of the path's point at time t that is the colour.
           const near = (t, is) => {
             const q = p.trajectory.reduce((a, b) => (Math.abs(b.t - t) < Math.abs(a.t - t) ? b : a));
             const [sx, sy] = map.toScreen(q.x, q.y);
             const d = g.getImageData(Math.round(sx * dpr) - 4, Math.round(sy * dpr) - 4, 9, 9).data;
             for (let k = 0; k < d.length; k += 4) if (is(d[k], d[k + 1], d[k + 2])) return true;
             return false;
           };
           const end = p.trajectory[p.trajectory.length - 1].t, f = p.failure.t;
           if (end - f < 0.6) return null;
           const green = (r, g, b) => g > 170 && r < 120 && b < 150;
           const amber = (r, g, b) => r > 200 && g > 140 && g < 210 && b < 110;
           // Green somewhere before it that the robot's icon does not cover, if there is room.
           const [rx, ry] = map.toScreen(p.trajectory[0].x, p.trajectory[0].y);
           const clear = p.trajectory.filter((q) => q.t < f - 0.05 &&
             Math.hypot(map.toScreen(q.x, q.y)[0] - rx, map.toScreen(q.x, q.y)[1] - ry) > 25);
           const before = clear.length ? near(clear[Math.floor(clear.length / 2)].t, green) : true;
           const after = near((f + end) / 2, amber) || near(f + 0.75 * (end - f), amber);
           return before && after ? { failure_t: f, end } : null;"#,
    )
    .await;
    (verdict, path)
}

/// The Camera card shows the depth camera's image on request, in false colour.
async fn the_depth_image_is_false_colour(c: &fantoccini::Client) {
    click_id(c, "camera-depth").await;
    wait_text(c, "camera-tag", "the depth image", |t| {
        t.contains("near red")
    })
    .await;
    let coloured: bool = c
        .execute(
            r#"const cv = document.getElementById("camera-view");
               const d = cv.getContext("2d").getImageData(0, 0, cv.width, cv.height).data;
               let red = 0, blue = 0;
               for (let k = 0; k < d.length; k += 4) {
                 if (d[k] > 180 && d[k + 2] < 80) red++;
                 if (d[k + 2] > 120 && d[k] < 80) blue++;
               }
               return red > 50 && blue > 50;"#,
            vec![],
        )
        .await
        .unwrap()
        .as_bool()
        .unwrap();
    assert!(
        coloured,
        "the depth image has near (red) and far (blue) ground"
    );
}

/// Reversing on a live map into ground nobody has seen (the camera looks ahead) is a
/// banner, not only an amber line in the card (issue 43, item 10).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reversing_into_unseen_ground_is_a_banner() {
    // 6 m from the map's edge behind: at 0.5 m/s the edge is predicted (OFF MAP, a louder
    // alert that takes the banner's place) after about 9 s, time to look at three sizes.
    let d = live_dashboard_at(6.0).await;
    let c = &d.c;
    d.take_control().await;
    d.keys(keys().then(KeyAction::Down { value: 's' })).await;
    let said = wait_text_for(
        c,
        "banner",
        "the driving-blind banner",
        Duration::from_secs(10),
        |t| t.starts_with("DRIVING BLIND IN REVERSE"),
    )
    .await;
    // Still reversing, the banner stands uncovered at a laptop's, a tablet's and a
    // phone's size.
    let mut wrong = vec![];
    for (w, h) in SIZES {
        viewport(c, w, h).await;
        wait_text(c, "banner", "the driving-blind banner at this size", |t| {
            t.starts_with("DRIVING BLIND IN REVERSE")
        })
        .await;
        let picture = format!("blind-reverse-{w}x{h}.png");
        audit_into(
            c,
            (w, h),
            "reversing blind",
            &["#banner"],
            &picture,
            &mut wrong,
        )
        .await;
    }
    d.keys(keys().then(KeyAction::Up { value: 's' })).await;
    assert!(
        said.contains("the ground behind has not been seen"),
        "{said}"
    );
    assert!(
        wrong.is_empty(),
        "the banner covered or clipped: {wrong:#?}"
    );
    d.close().await;
}

/// A real robot 140 m from its odometry's origin, with no terrain file (issue 45): the
/// dashboard says the world is the live map alone, draws the robot in view on the map that
/// follows it, and the wall its cloud shows, there. Picture: tests/artifacts/live-only.png.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_real_robot_far_from_its_origin_is_drawn_on_the_live_map_that_follows_it() {
    let peer = crate::util::rosbridge::Relay::start(crate::util::rosbridge::RelayOptions {
        robot: Some((140.0, 3.0)),
        points_topic: Some("/points".into()),
        ..Default::default()
    })
    .await;
    let d = Dashboard::open(tracksight::config::ServeArgs {
        bridge: format!("rosbridge://{}", peer.addr),
        ros_points_topic: Some("/points".into()),
        no_gamepad: true,
        ..Default::default()
    })
    .await;
    let c = &d.c;
    wait_text(c, "legend", "the live-only world", |t| {
        t.starts_with("live map only: nothing known beyond what the robot has seen")
    })
    .await;
    wait_text(c, "map-status", "the seen ground", |t| seen_m2(t) > 1.0).await;
    let view = wait_js(
        c,
        "the robot in view, the wall's top mapped",
        Duration::from_secs(10),
        r#"const m = window.tracksight.map, r = m.canvas.getBoundingClientRect();
           const [sx, sy] = m.toScreen(m.robot.x, m.robot.y);
           const mm = m.live ? m.live.cellAt(142.0, 3.0) : null;
           const wall = mm != null && mm > -32766 ? mm / 1000 : null;
           const inView = sx > 0 && sy > 0 && sx < r.width && sy < r.height;
           return inView && wall != null && Math.abs(wall - 0.4) < 0.05
             ? { x: m.robot.x, sx, sy, w: r.width, h: r.height, wall } : null;"#,
    )
    .await;
    d.screenshot("live-only.png").await;
    eprintln!("live map only, 140 m out: {view}");
    d.close().await;
}
