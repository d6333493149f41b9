//! The HTTP and websocket API: the router (built apart from serving, so tests can serve it
//! on any listener), the embedded dashboard, JSON endpoints and errors as responses.

pub mod auth;
pub mod door;
pub mod fanout;
pub mod foxglove_ws;
pub mod handle;
pub mod recording;
pub mod sockets;
pub(crate) mod ws;

use crate::predict::{PredictParams, Predictor, StartState};
use crate::robot::RobotDescription;
use crate::runtime::predict::LivePrediction;
use crate::runtime::{ControlHandle, LinkState};
use crate::terrain::Terrain;
use axum::extract::{Path, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use include_dir::{include_dir, Dir};
use serde_json::json;
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::watch;

/// The dashboard, compiled into the binary so it works offline and from any directory.
static WEB: Dir<'_> = include_dir!("$CARGO_MANIFEST_DIR/web");

/// Predictions `POST /api/predict` runs at once (each on a blocking thread); more wait
/// [`PREDICT_WAIT`], then get 503. The live predictor and the operator come first.
pub const PREDICT_SLOTS: usize = 1;
/// How long a `POST /api/predict` waits for a slot.
pub const PREDICT_WAIT: std::time::Duration = std::time::Duration::from_millis(500);
/// The longest horizon `POST /api/predict` simulates (s).
pub const PREDICT_MAX_HORIZON_S: f64 = 10.0;

/// A terrain patch's cells are at most this large (m).
pub const PATCH_MAX_RESOLUTION_M: f64 = 1.0;
/// A terrain patch is at most this large a side (m): what a robot senses around it.
pub const PATCH_MAX_SIZE_M: f64 = 20.0;

/// Version of the websocket protocol in `hello`.
pub use crate::protocol::PROTOCOL_VERSION;

/// What every handler can reach: the parts the server was built from (through `Deref`)
/// and what the API derives from them once.
#[derive(Clone)]
pub struct ApiState {
    parts: Arc<ApiParts>,
    /// The terrain as the dashboard draws it, serialised once.
    terrain_json: Arc<str>,
    /// Each session's peer address, for rate limiting.
    pub(crate) peers: Arc<
        std::sync::Mutex<std::collections::HashMap<crate::runtime::ClientId, std::net::IpAddr>>,
    >,
    /// Wrong tokens, per address and in all: guessers are slowed, never the right token.
    pub(crate) guessers: Arc<auth::Guessers>,
    /// `POST /api/predict` runs at most this many predictions at once.
    predict_slots: Arc<tokio::sync::Semaphore>,
    /// What `/api/health` last said, so a change of state is logged once, not every poll.
    health_said: Arc<std::sync::Mutex<Option<String>>>,
    /// The station gamepad's marks, for every dashboard to say (a page's own marks are
    /// answered to it alone).
    pub(crate) pad_marks: tokio::sync::broadcast::Sender<Arc<crate::protocol::MarkRecord>>,
}

/// What the API is built from.
pub struct ApiParts {
    pub terrain: Arc<Terrain>,
    pub robot: Arc<RobotDescription>,
    pub control: ControlHandle,
    /// The predictor's latest world (on a live map, rebuilt around the robot as it maps).
    pub predictor: watch::Receiver<Arc<Predictor>>,
    pub map_mode: crate::mapping::MapMode,
    /// What the world is taken from, in words (`ServeConfig::world`).
    pub world: Arc<str>,
    /// The world follows the robot (the live map alone): a goal is not held to the
    /// terrain's extent, the planner's grid goes to it (and says when it is too far).
    pub follows: bool,
    /// The live map and its changed tiles, with `serve --map live|prior+live`.
    pub map: Option<(
        crate::runtime::mapping::SharedMap,
        tokio::sync::broadcast::Sender<Arc<crate::protocol::MapTiles>>,
    )>,
    /// The latest live prediction.
    pub predictions: watch::Receiver<Option<Arc<LivePrediction>>>,
    /// The traversability network's latest verdict (never, without a model or depth).
    pub traversability: watch::Receiver<Option<Arc<crate::protocol::TraversabilityMsg>>>,
    /// Clients from non-loopback addresses need this to take control.
    pub token: Arc<str>,
    pub deadman_ms: u64,
    pub started: Instant,
    /// Fires when the server shuts down; sessions close their sockets.
    pub shutdown: watch::Receiver<bool>,
    /// The dashboards' open sockets: shutdown waits (bounded) for them to close.
    pub sockets: sockets::OpenSockets,
    /// This run of the server (`hello`'s `session`), new at every start.
    pub session: Arc<str>,
    /// Require the token from loopback clients too.
    pub token_on_loopback: bool,
    /// Let non-loopback clients watch without the token.
    pub viewers_without_token: bool,
    /// The station's gamepad.
    pub pad_status: watch::Receiver<crate::input::gamepad::PadStatus>,
    /// The planner thread (terrain patches go to it).
    pub planner: Option<crate::runtime::plan::PlanHandle>,
    /// Name of the robot link (`sim`, `robot-ws`, `rosbridge`).
    pub bridge: &'static str,
    /// Where `/robot` hands the robot agent's socket (robot-ws only).
    pub robot_port: Option<crate::bridge::robot_ws::RobotPort>,
    /// The robot's camera, if it sends one.
    pub camera: crate::bridge::CameraFeed,
    /// The robot's depth sensing, if it sends any.
    pub depth: crate::bridge::DepthFeed,
    pub link_health: watch::Receiver<crate::bridge::LinkHealth>,
    /// Recording to MCAP (`serve --record DIR`, the dashboard's record button).
    pub recording: Arc<recording::Recording>,
    /// The mission, with `serve --mission`.
    pub mission: Option<crate::runtime::mission::MissionHandle>,
}

impl From<ApiParts> for ApiState {
    fn from(parts: ApiParts) -> Self {
        let terrain_json = terrain_document(&parts.terrain).to_string().into();
        Self {
            parts: Arc::new(parts),
            terrain_json,
            peers: Default::default(),
            guessers: Default::default(),
            predict_slots: Arc::new(tokio::sync::Semaphore::new(PREDICT_SLOTS)),
            health_said: Default::default(),
            pad_marks: tokio::sync::broadcast::channel(16).0,
        }
    }
}

impl std::ops::Deref for ApiState {
    type Target = ApiParts;
    fn deref(&self) -> &ApiParts {
        &self.parts
    }
}

/// An API error as a JSON response.
pub struct ApiError {
    status: StatusCode,
    code: &'static str,
    message: String,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        Self {
            status,
            code,
            message: message.into(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (
            self.status,
            Json(json!({"error": {"code": self.code, "message": self.message}})),
        )
            .into_response()
    }
}

pub fn router(state: ApiState) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/api/health", get(health))
        .route("/api/terrain", get(terrain))
        .route("/api/robot", get(robot))
        .route("/api/predict", axum::routing::post(predict))
        .route("/api/terrain/patch", axum::routing::post(terrain_patch))
        .route("/ws", get(ws::upgrade))
        .route("/robot", get(robot_link))
        .route("/api/camera.jpg", get(camera))
        .route("/api/depth.png", get(depth_image))
        .route("/{*file}", get(static_file))
        .with_state(state)
        .layer(
            tower_http::trace::TraceLayer::new_for_http()
            // The path only: a query may carry the token, which is never logged.
            .make_span_with(|req: &axum::http::Request<axum::body::Body>| {
                tracing::debug_span!("request", method = %req.method(), path = %req.uri().path())
            })
            .on_failure(
            |failure: tower_http::classify::ServerErrorsFailureClass,
             latency: std::time::Duration,
             _: &tracing::Span| {
                use tower_http::classify::ServerErrorsFailureClass::StatusCode as Code;
                match failure {
                    // A degraded robot (health's 503) is not a server error; health
                    // logs its own changes of state.
                    Code(StatusCode::SERVICE_UNAVAILABLE) => {}
                    other => tracing::error!(
                        failure = %other,
                        latency_ms = latency.as_millis() as u64,
                        "request failed"
                    ),
                }
            },
        ))
}

async fn index() -> Response {
    serve_embedded("index.html")
}

async fn static_file(Path(file): Path<String>) -> Response {
    serve_embedded(&file)
}

/// The dashboard's file at `path`: embedded in the binary, or, with `TRACKSIGHT_WEB_DIR`
/// set (a checkout's `web/`), read from there at each request, so a change to the page
/// shows on a reload without a rebuild. A path that leaves the folder is not a file.
fn web_file(path: &str) -> Option<std::borrow::Cow<'static, [u8]>> {
    web_file_in(std::env::var_os("TRACKSIGHT_WEB_DIR").as_deref(), path)
}

fn web_file_in(
    dir: Option<&std::ffi::OsStr>,
    path: &str,
) -> Option<std::borrow::Cow<'static, [u8]>> {
    match dir {
        None => WEB.get_file(path).map(|f| f.contents().into()),
        Some(dir) => {
            let rel = std::path::Path::new(path);
            let inside = rel
                .components()
                .all(|c| matches!(c, std::path::Component::Normal(_)));
            if !inside {
                return None;
            }
            std::fs::read(std::path::Path::new(&dir).join(rel))
                .ok()
                .map(Into::into)
        }
    }
}

pub(crate) fn serve_embedded(path: &str) -> Response {
    let Some(contents) = web_file(path) else {
        return ApiError {
            status: StatusCode::NOT_FOUND,
            code: "not_found",
            message: format!("no such file: /{path}"),
        }
        .into_response();
    };
    let mime = match path.rsplit('.').next() {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        Some("svg") => "image/svg+xml",
        Some("png") => "image/png",
        Some("wav") => "audio/wav",
        Some("json") => "application/json",
        _ => "application/octet-stream",
    };
    (
        [
            (header::CONTENT_TYPE, HeaderValue::from_static(mime)),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-cache")),
        ],
        contents,
    )
        .into_response()
}

/// `/robot`: the robot agent's websocket (robot-ws). The token is required from every
/// address (`?token=` or `Authorization: Bearer`); one robot at a time.
async fn robot_link(
    ws: axum::extract::WebSocketUpgrade,
    State(s): State<ApiState>,
    auth::RobotAgent(peer): auth::RobotAgent,
) -> Response {
    let Some(port) = s.robot_port.clone() else {
        return ApiError::new(
            StatusCode::NOT_FOUND,
            "no_robot_link",
            format!("this server reaches its robot through --bridge {}; start it with --bridge robot-ws for robot agents", s.bridge),
        )
        .into_response();
    };
    let Some(claim) = port.claim() else {
        return ApiError::new(
            StatusCode::CONFLICT,
            "robot_connected",
            "a robot is already connected",
        )
        .into_response();
    };
    tracing::info!(%peer, "robot agent connecting");
    ws.max_message_size(crate::bridge::robot_ws::MAX_FRAME_BYTES + 1024)
        .max_frame_size(crate::bridge::robot_ws::MAX_FRAME_BYTES + 1024)
        .on_upgrade(move |socket| async move { port.attach(socket, claim).await })
}

/// `/api/depth.png`: the robot's latest depth image in false colour (near red, far blue,
/// black where nothing was returned), 404 while there is none; `?token=` as `/ws`.
async fn depth_image(State(s): State<ApiState>, _: auth::Viewer) -> Response {
    let scan = s.depth.borrow().clone();
    let Some(crate::mapping::scan::Scan::Depth(f)) = scan.as_deref() else {
        return ApiError::new(
            StatusCode::NOT_FOUND,
            "no_depth",
            "the robot has sent no depth image",
        )
        .into_response();
    };
    match crate::mapping::depth::false_colour_png(f) {
        Ok(png) => (
            [
                (header::CONTENT_TYPE, HeaderValue::from_static("image/png")),
                (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
            ],
            png,
        )
            .into_response(),
        Err(e) => ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e).into_response(),
    }
}

/// Which camera `/api/camera.jpg` serves.
#[derive(serde::Deserialize)]
struct CameraQuery {
    /// Default: the front camera.
    camera: Option<String>,
}

/// `/api/camera.jpg`: the robot's latest camera frame (404 while there is none), with its
/// age in `X-Frame-Age-Ms`; `?camera=rear` for another camera than the front one; from
/// another machine with `?token=` (as `/ws`).
async fn camera(
    State(s): State<ApiState>,
    _: auth::Viewer,
    axum::extract::Query(q): axum::extract::Query<CameraQuery>,
) -> Response {
    let name = q
        .camera
        .unwrap_or_else(|| crate::bridge::FRONT_CAMERA.to_string());
    let frame = s.camera.borrow().get(&name).cloned();
    match frame {
        Some(f) => {
            let age = f.at.elapsed().as_millis().to_string();
            (
                [
                    (header::CONTENT_TYPE, HeaderValue::from_static("image/jpeg")),
                    (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
                    (
                        header::HeaderName::from_static("x-frame-age-ms"),
                        HeaderValue::from_str(&age).unwrap_or(HeaderValue::from_static("0")),
                    ),
                ],
                f.jpeg.clone(),
            )
                .into_response()
        }
        None => ApiError::new(
            StatusCode::NOT_FOUND,
            "no_camera",
            format!("the robot has sent no frame from its {name} camera"),
        )
        .into_response(),
    }
}

async fn health(State(s): State<ApiState>) -> Response {
    let st = s.control.state().borrow().clone();
    let ok = st.link == LinkState::Ok && st.link_error.is_none();
    let said = if ok {
        "ok".to_string()
    } else {
        format!(
            "robot link {}{}",
            serde_json::to_value(st.link)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_default(),
            st.link_error
                .as_deref()
                .map(|e| format!(": {e}"))
                .unwrap_or_default()
        )
    };
    if let Ok(mut last) = s.health_said.lock() {
        if last.as_deref() != Some(said.as_str()) {
            if ok {
                if last.is_some() {
                    tracing::info!("health: ok");
                }
            } else {
                tracing::warn!("health: degraded ({said})");
            }
            *last = Some(said);
        }
    }
    let body = json!({
        "status": if ok { "ok" } else { "degraded" },
        "version": env!("CARGO_PKG_VERSION"),
        "uptime_s": s.started.elapsed().as_secs_f64(),
        "robot": s.robot.name,
        "terrain": s.terrain.name,
        "world": s.world,
        "robot_link": st.link,
        "bridge": s.bridge,
        // No measurement yet: no age.
        "age_ms": (st.age_ms != u64::MAX).then_some(st.age_ms),
        "rtt_ms": st.rtt_ms,
        "link_error": st.link_error,
        "pose_source": st.pose_source,
        "connections": st.connections,
    });
    (
        if ok {
            StatusCode::OK
        } else {
            StatusCode::SERVICE_UNAVAILABLE
        },
        Json(body),
    )
        .into_response()
}

async fn terrain(State(s): State<ApiState>, _: auth::Viewer) -> Response {
    (
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        s.terrain_json.to_string(),
    )
        .into_response()
}

async fn robot(State(s): State<ApiState>, _: auth::Viewer) -> Json<RobotDescription> {
    Json((*s.robot).clone())
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PredictRequest {
    pose: crate::geom::PlanarPose,
    cmd: crate::geom::Twist,
    #[serde(default)]
    horizon: Option<f64>,
}

/// `POST /api/predict` {"pose": {x, y, yaw}, "cmd": {v, w}, "horizon": s}: the same JSON as
/// `tracksight predict`.
/// `POST /api/terrain/patch` `{"origin": [x, y], "resolution": r, "heights": [[...]]}`:
/// terrain heights the robot sensed; the planner forgets the edges they touch and repairs
/// its plan at the next waypoint. From a non-loopback address it needs
/// `Authorization: Bearer TOKEN`.
async fn terrain_patch(
    State(s): State<ApiState>,
    _: auth::Operator,
    body: axum::body::Bytes,
) -> Response {
    let err = |status, code, message: String| {
        ApiError {
            status,
            code,
            message,
        }
        .into_response()
    };
    let patch: crate::terrain::HeightPatch = match serde_json::from_slice(&body) {
        Ok(p) => p,
        Err(e) => {
            return err(
                StatusCode::BAD_REQUEST,
                "bad_request",
                format!("{e} (expected {{\"origin\": [x, y], \"resolution\": metres, \"heights\": [[...], ...]}})"),
            )
        }
    };
    // What a robot senses: a local patch at a resolution near the map's, not a rewrite of
    // the whole map.
    let (w, h) = (
        patch.nx as f64 * patch.resolution,
        patch.ny as f64 * patch.resolution,
    );
    if !(patch.resolution >= 0.01 && patch.resolution <= PATCH_MAX_RESOLUTION_M) {
        return err(
            StatusCode::BAD_REQUEST,
            "bad_request",
            format!(
                "resolution {} m: a patch is sensed ground, 0.01 to {PATCH_MAX_RESOLUTION_M} m a cell",
                patch.resolution
            ),
        );
    }
    if w > PATCH_MAX_SIZE_M || h > PATCH_MAX_SIZE_M {
        return err(
            StatusCode::BAD_REQUEST,
            "bad_request",
            format!("a patch of {w:.1} x {h:.1} m: at most {PATCH_MAX_SIZE_M} m a side"),
        );
    }
    let Some(planner) = &s.planner else {
        return err(
            StatusCode::SERVICE_UNAVAILABLE,
            "unavailable",
            "this server runs without a planner".into(),
        );
    };
    let pose = s.control.state().borrow().pose;
    match planner.patch(patch, [pose.x, pose.y]).await {
        Ok(forgotten) => {
            Json(serde_json::json!({"ok": true, "edges_forgotten": forgotten})).into_response()
        }
        Err(e) => err(StatusCode::BAD_REQUEST, "bad_request", e),
    }
}

async fn predict(
    State(s): State<ApiState>,
    _: auth::Operator,
    body: axum::body::Bytes,
) -> Response {
    let bad = |message: String| {
        ApiError {
            status: StatusCode::BAD_REQUEST,
            code: "bad_request",
            message,
        }
        .into_response()
    };
    let req: PredictRequest = match serde_json::from_slice(&body) {
        Ok(r) => r,
        Err(e) => return bad(format!("{e} (expected {{\"pose\": {{\"x\", \"y\", \"yaw\"}}, \"cmd\": {{\"v\", \"w\"}}, \"horizon\": seconds}})")),
    };
    if !s.terrain.contains(req.pose.x, req.pose.y) {
        return bad(format!(
            "pose ({}, {}) is off the terrain {:?}",
            req.pose.x,
            req.pose.y,
            s.terrain.bounds()
        ));
    }
    let horizon = req.horizon.unwrap_or(PredictParams::default().horizon_s);
    if !(horizon.is_finite() && horizon > 0.0 && horizon <= PREDICT_MAX_HORIZON_S) {
        return bad(format!(
            "horizon {horizon}: expected seconds, more than 0 and at most {PREDICT_MAX_HORIZON_S}"
        ));
    }
    if !req.pose.yaw.is_finite() || req.pose.yaw.abs() > 100.0 {
        return bad(format!(
            "pose.yaw {}: expected radians (a finite angle, at most 100 in size)",
            req.pose.yaw
        ));
    }
    if !req.cmd.is_finite() {
        return bad("cmd: v and w must be finite".into());
    }
    if let Some(e) = handle::absurd(req.cmd, &s.robot.limits) {
        return bad(format!("cmd: {e}"));
    }
    // The live predictor and the operator come first: a flood of requests waits its turn
    // and is turned away, it never takes the machine.
    let Ok(Ok(slot)) =
        tokio::time::timeout(PREDICT_WAIT, s.predict_slots.clone().acquire_owned()).await
    else {
        return ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "busy",
            "the predictor is busy with other requests: try again",
        )
        .into_response();
    };
    let predictor = s.predictor.borrow().clone();
    let job = tokio::task::spawn_blocking(move || {
        let _slot = slot;
        let mut p = (*predictor).clone();
        p.set_horizon(horizon);
        p.predict(&StartState::at_rest(req.pose), req.cmd)
    });
    match job.await {
        Ok(p) => Json(p).into_response(),
        Err(e) => ApiError {
            status: StatusCode::INTERNAL_SERVER_ERROR,
            code: "internal",
            message: e.to_string(),
        }
        .into_response(),
    }
}

/// What the dashboard needs to draw a terrain: the grid (heights in mm, row-major from the
/// origin), materials, regions and obstacles.
pub fn terrain_document(t: &Terrain) -> serde_json::Value {
    let (lo, hi) = t.height_range();
    let heights_mm: Vec<i32> = t
        .heights
        .iter()
        .map(|h| (h * 1000.0).round() as i32)
        .collect();
    json!({
        "name": t.name,
        "resolution": t.resolution,
        "origin": t.origin,
        "nx": t.nx,
        "ny": t.ny,
        "bounds": t.bounds(),
        "height_range": [lo, hi],
        "heights_mm": heights_mm,
        "friction": t.default_friction,
        "materials": t.materials.iter().map(|(n, s)| json!({"name": n, "friction": s.friction, "lateral": s.lateral, "resistance": s.resistance})).collect::<Vec<_>>(),
        "regions": t.regions,
        "obstacles": t.obstacles,
        "start": t.start,
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_dashboard_is_read_from_a_web_dir_when_one_is_named_and_never_outside_it() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("app.js"), "// edited").unwrap();
        let web = Some(dir.path().as_os_str());
        assert_eq!(
            super::web_file_in(web, "app.js").as_deref(),
            Some(&b"// edited"[..])
        );
        assert!(super::web_file_in(web, "../etc/passwd").is_none());
        assert!(super::web_file_in(web, "/etc/passwd").is_none());
        assert!(super::web_file_in(web, "missing.js").is_none());
        // Without one: the embedded page.
        let embedded = super::web_file_in(None, "index.html").unwrap();
        assert!(std::str::from_utf8(&embedded).unwrap().contains("<html"));
    }
}
