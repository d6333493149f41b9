//! Wiring: build the engines from a [`ServeConfig`], start the robot link and the control
//! loop, serve the API on the given listener until `shutdown` resolves, then stop the robot
//! and wait for every task.

use crate::api::{self, ApiParts, ApiState};
use crate::bridge::{robot_ws::RobotWsBridge, rosbridge::RosBridge, sim::SimBridge, RobotBridge};
use crate::config::{BridgeChoice, ServeConfig};
use crate::input::gamepad;
use crate::predict::{PredictParams, Predictor};
use crate::runtime::{self, predict::LiveParams};
use crate::sim::SimRobot;
use anyhow::Context;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Instant;
use tokio::net::TcpListener;
use tokio::sync::watch;

pub use crate::runtime::predict::LIVE_CLEARANCE_M;

/// Runs the server on `listener` until `shutdown` completes.
pub async fn run(
    config: ServeConfig,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    run_with_pad(config, listener, shutdown, None).await
}

/// [`run`] with the station's gamepad read from `pad` instead of gilrs (tests script one).
pub async fn run_with_pad(
    config: ServeConfig,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
    pad: Option<Box<dyn gamepad::PadSource>>,
) -> anyhow::Result<()> {
    let started = Instant::now();
    // The server clock's epoch on the wall clock: every recorded time is this plus the
    // server time, so topics stamped by the wall clock (/cmd, /error) line up.
    let started_ns = crate::record::now_ns();
    let addr = listener.local_addr().context("listener has no address")?;
    // A mission's referee rides on the embedded robot's thread.
    let (mission, referee) = match &config.mission {
        Some((m, out)) => {
            let (handle, referee) = runtime::mission::channel(
                m.clone(),
                config.terrain.clone(),
                config.sim_robot.limits,
                Some(out.clone()),
            );
            (Some(handle), Some(referee))
        }
        None => (None, None),
    };
    let (bridge, robot_port) = robot_bridge(&config, referee)?;
    let predict_params = PredictParams {
        clearance_m: LIVE_CLEARANCE_M,
        ..PredictParams::default()
    };
    let live = live_map(&config, predict_params)?;
    let predictor = match &live {
        Some((_, p)) => p.clone(),
        None => Arc::new(
            Predictor::new(config.terrain.clone(), config.robot.clone(), predict_params)
                .context("cannot place the predictor's robot anywhere on this terrain")?,
        ),
    };
    let (predictor_tx, predictors) = watch::channel(predictor);
    let (stop_tx, stop_rx) = watch::channel(false);
    let (pred_tx, raw_predictions) = watch::channel(None);
    let (predictions, mission_tasks) = gated(mission.as_ref(), raw_predictions, &stop_rx);
    let plan_params = config.planner.params();
    let explore = config.explore.map(|r| (config.terrain.clone(), r));
    let (plan_tx, plan_rx) = tokio::sync::mpsc::channel(16);
    let (plan_handle, planner_thread) =
        runtime::plan::spawn(config.planner.clone(), explore, plan_tx)
            .context("cannot start the planner thread")?;
    // Last of what can fail before the control loop owns the link: from here on every way
    // out goes through the shutdown that writes the robot's last stop.
    let bridge_name = bridge.name();
    tracing::info!(bridge = bridge_name, robot = %config.robot.name, terrain = %config.terrain.name, "starting robot link");
    let link = bridge.connect()?;
    let camera = link.camera.clone();
    let depth = link.depth.clone();
    let depth_for_record = link.depth.clone();
    let depth_for_net = link.depth.clone();
    let link_health = link.health.clone();
    let plan_stop = plan_handle.clone();
    let planning = runtime::Planning {
        planner: plan_handle.clone(),
        obstacles: Arc::new(config.terrain.obstacles.clone()),
        controller: plan_params.controller,
        stuck: crate::control::follow::StuckParams::default(),
        half_size_m: config.robot.chassis.half_extents(),
    };
    let (control, control_task) = runtime::spawn(
        link,
        config.robot.limits,
        config.control.clone(),
        started,
        predictions.clone(),
        Some((planning, plan_rx)),
        stop_rx.clone(),
    );
    // Every prediction compared with what the robot then did; the next ones carry the
    // figure.
    let (trust_tx, trust_rx) = watch::channel(None);
    let predict_task = runtime::predict::spawn(
        predictors.clone(),
        control.state(),
        LiveParams {
            ensemble: config.ensemble,
            ..LiveParams::default()
        },
        pred_tx,
        trust_rx,
        stop_rx.clone(),
    );
    let trust_task = runtime::trust::spawn(runtime::trust::TrustParts {
        predictions: predictions.clone(),
        state: control.state(),
        predictors: predictors.clone(),
        out: trust_tx,
        params: Default::default(),
        shutdown: stop_rx.clone(),
    });
    let map = live.map(|(map, _)| {
        let (tiles_tx, _) = tokio::sync::broadcast::channel(64);
        let task = runtime::mapping::spawn(runtime::mapping::MapperParts {
            mode: config.map,
            map: map.clone(),
            base: config.terrain.clone(),
            robot: config.robot.clone(),
            predict: predict_params,
            local: Default::default(),
            depth,
            state: control.state(),
            predictor: predictor_tx,
            tiles: tiles_tx.clone(),
            planner: Some(plan_handle.clone()),
            started,
            shutdown: stop_rx.clone(),
        });
        (map, tiles_tx, task)
    });
    // The traversability network on every depth frame, on its own task.
    let (net_tx, traversability) = watch::channel(None);
    let net_task = config.traversability.clone().map(|model| {
        runtime::traversability::spawn(runtime::traversability::NetParts {
            model,
            robot: config.robot.clone(),
            depth: depth_for_net,
            state: control.state(),
            predictor: predictors.clone(),
            out: net_tx,
            started,
            shutdown: stop_rx.clone(),
        })
    });
    let source = pad_source(pad, &config);
    let (pad_tx, pad_status) = watch::channel(gamepad::PadStatus::default());
    let (mark_tx, mark_rx) = tokio::sync::mpsc::channel(8);
    let gamepad_thread = source.and_then(|src| {
        let pad = config.gamepad.clone().unwrap_or_default();
        gamepad::spawn(
            src,
            pad,
            config.robot.limits,
            gamepad::PadLinks {
                control: control.clone(),
                predictions: predictions.clone(),
                shutdown: stop_rx.clone(),
                status: pad_tx.clone(),
                runtime: tokio::runtime::Handle::current(),
                marks: mark_tx,
            },
        )
        .map_err(|e| tracing::warn!(error = %e, "cannot start the gamepad thread"))
        .ok()
    });
    // Every task and thread started, joined in one place on every way out.
    let mut tasks = crate::tasks::Tasks::default();
    tasks.task("control loop", control_task);
    tasks.task("live predictor", predict_task);
    tasks.task("trust", trust_task);
    for t in mission_tasks {
        tasks.task("mission", t);
    }
    let map = map.map(|(m, tiles, t)| {
        tasks.task("live map", t);
        (m, tiles)
    });
    if let Some(t) = net_task {
        tasks.task("traversability network", t);
    }
    if let Some(t) = gamepad_thread {
        tasks.thread("gamepad", t);
    }
    tasks.thread("planner", planner_thread);
    let sources = api::recording::Sources {
        state: control.state(),
        predictions: predictions.clone(),
        pad: pad_status.clone(),
        started_ns,
        terrain: config.terrain.clone(),
        camera: camera.clone(),
        depth: depth_for_record.clone(),
        map: map.clone(),
        traversability: traversability.clone(),
        mission: mission.clone(),
    };
    // Foxglove's live connection, when asked for: bound before anything is said to be up.
    let foxglove = match config.foxglove_bind {
        Some(bind) => match tokio::net::TcpListener::bind(bind).await {
            Ok(l) => Some(l),
            Err(e) => {
                stop_tx.send_replace(true);
                stop_planner(plan_stop).await;
                tasks.join(crate::tasks::JOIN_BOUND).await;
                anyhow::bail!("cannot listen on {bind} for Foxglove: {e} (try --foxglove-bind 127.0.0.1:8766)");
            }
        },
        None => None,
    };
    let recording = Arc::new(api::recording::Recording::new(
        crate::record::RecordParams {
            attachments: crate::record::session_attachments(
                &config.terrain,
                &config.robot,
                started_ns,
            ),
            metadata: crate::record::session_metadata(
                &config.terrain,
                &config.robot,
                bridge_name,
                started_ns,
            ),
            ..config.record.clone()
        },
        sources.clone(),
    ));
    if config.record_at_start {
        if let Err(e) = recording.start() {
            // The robot link is up: stop it as any shutdown does before failing.
            stop_tx.send_replace(true);
            stop_planner(plan_stop).await;
            tasks.join(crate::tasks::JOIN_BOUND).await;
            return Err(e)
                .with_context(|| format!("cannot record to {}", config.record.dir.display()));
        }
    }
    let dashboards = api::sockets::OpenSockets::default();
    let state = ApiState::from(ApiParts {
        bridge: bridge_name,
        robot_port,
        camera,
        depth: depth_for_record.clone(),
        link_health,
        recording: recording.clone(),
        terrain: config.terrain.clone(),
        robot: config.robot.clone(),
        control,
        predictor: predictors,
        map_mode: config.map,
        map: map.clone(),
        predictions,
        traversability,
        token: config.token.clone().into(),
        deadman_ms: config.control.deadman.as_millis() as u64,
        started,
        shutdown: stop_rx.clone(),
        sockets: dashboards.clone(),
        session: format!("{:016x}", crate::record::now_ns()).into(),
        token_on_loopback: config.token_on_loopback,
        viewers_without_token: config.viewers_without_token,
        pad_status,
        planner: Some(plan_handle),
        mission: mission.clone(),
    });
    tasks.task(
        "gamepad marks",
        tokio::spawn(api::handle::pad_marks(state.clone(), mark_rx)),
    );
    let app = api::router(state);
    let foxglove_task = foxglove.map(|l| {
        if let Ok(a) = l.local_addr() {
            say(&format!(
                "tracksight: Foxglove WebSocket on ws://{a} (read-only)"
            ));
        }
        tokio::spawn(api::foxglove_ws::serve(l, sources, stop_rx.clone()))
    });
    announce(&config, addr);

    let served = serve(listener, app, shutdown, stop_tx, stop_rx.clone()).await;
    // Whatever ended the server, make sure the control loop stops the robot and exits.
    drop(stop_rx);
    if let Some(t) = foxglove_task {
        tasks.task("foxglove websocket", t);
    }
    wind_down(tasks, &dashboards, plan_stop, &recording).await;
    served
}

/// What a newcomer reads on start-up: where the dashboard is, and the control token.
fn announce(config: &ServeConfig, addr: SocketAddr) {
    say(&format!(
        "tracksight: dashboard on http://{addr}  (robot {}, terrain {})",
        config.robot.name, config.terrain.name
    ));
    say(&if config.token_generated {
        format!(
            "tracksight: control token for non-loopback clients: {}",
            config.token
        )
    } else {
        "tracksight: control token for non-loopback clients: the one given with --token".into()
    });
}

/// After serving: the dashboards got our close when the shutdown fired, so wait (bounded)
/// for their answers (no socket is dropped with the process); websocket sessions may still
/// hold handles to the planner, so tell it to stop; then wait for everything the server
/// started, and close the recording.
async fn wind_down(
    tasks: crate::tasks::Tasks,
    dashboards: &api::sockets::OpenSockets,
    planner: runtime::plan::PlanHandle,
    recording: &api::recording::Recording,
) {
    let open = dashboards
        .all_closed(crate::bridge::farewell::CLOSE_BOUND)
        .await;
    if open > 0 {
        tracing::info!(
            open,
            "dashboards that did not answer our close in time were dropped"
        );
    }
    stop_planner(planner).await;
    tasks.join(crate::tasks::JOIN_BOUND).await;
    recording.stop().await;
}

/// The robot link `config` names, and robot-ws's port for `/robot`; a mission's `referee`
/// rides on the embedded robot's thread.
fn robot_bridge(
    config: &ServeConfig,
    referee: Option<runtime::mission::RefereeSide>,
) -> anyhow::Result<(
    Box<dyn RobotBridge>,
    Option<crate::bridge::robot_ws::RobotPort>,
)> {
    let plausible =
        || crate::bridge::Plausibility::new(&config.robot.limits, config.terrain.bounds());
    Ok(match &config.bridge {
        BridgeChoice::Sim => {
            let bridge = SimBridge::new(embedded_robot(config)?);
            match referee {
                Some(r) => (Box::new(bridge.with_hook(Box::new(r))), None),
                None => (Box::new(bridge), None),
            }
        }
        BridgeChoice::RobotWs => {
            let (bridge, port) = RobotWsBridge::new(config.robot.track_separation_m(), plausible());
            (Box::new(bridge), Some(port))
        }
        BridgeChoice::Ros(p) => (Box::new(RosBridge::new(p.clone(), plausible())), None),
    })
}

/// The predictions everyone sees, and the mission's tasks: in a `baseline` trial nobody
/// sees predictions (nor feels them, nor gets assist).
fn gated(
    mission: Option<&runtime::mission::MissionHandle>,
    raw: watch::Receiver<Option<Arc<runtime::predict::LivePrediction>>>,
    stop_rx: &watch::Receiver<bool>,
) -> (
    watch::Receiver<Option<Arc<runtime::predict::LivePrediction>>>,
    Vec<tokio::task::JoinHandle<()>>,
) {
    let Some(m) = mission else {
        return (raw, Vec::new());
    };
    let (shown_tx, shown) = watch::channel(None);
    let gate = tokio::spawn(runtime::mission::gate(
        raw,
        m.clone(),
        shown_tx,
        stop_rx.clone(),
    ));
    let keep = tokio::spawn(runtime::mission::keep_trials(m.clone(), stop_rx.clone()));
    (shown, vec![gate, keep])
}

/// The station's gamepad: the scripted `pad` (tests), else gilrs when asked for.
fn pad_source(
    pad: Option<Box<dyn gamepad::PadSource>>,
    config: &ServeConfig,
) -> Option<Box<dyn gamepad::PadSource>> {
    match (pad, &config.gamepad) {
        (Some(p), _) => Some(p),
        (None, Some(_)) => match gamepad::GilrsSource::new() {
            Ok(g) => Some(Box::new(g)),
            Err(e) => {
                tracing::warn!(error = %e, "no gamepad support on this machine; drive from the dashboard");
                None
            }
        },
        (None, None) => None,
    }
}

/// Serves `app` on `listener` until `shutdown` resolves (or the server fails), then fires
/// the shutdown every task watches (`stop_tx`).
async fn serve(
    listener: TcpListener,
    app: axum::Router,
    shutdown: impl Future<Output = ()> + Send + 'static,
    stop_tx: watch::Sender<bool>,
    stop_rx: watch::Receiver<bool>,
) -> anyhow::Result<()> {
    let mut stop_for_server = stop_rx;
    // The door caps connections (in all, per address), closes idle ones and turns Nagle off
    // (a command must not wait for the next segment: tens of ms on loopback). `tap_io` only
    // gives axum the peer's address.
    let door = api::door::Door::new(listener, api::door::DoorParams::default());
    let listener = axum::serve::ListenerExt::tap_io(door, |_| {});
    let server = axum::serve(
        listener,
        app.into_make_service_with_connect_info::<SocketAddr>(),
    )
    .with_graceful_shutdown(async move {
        // An error means the sender is gone, which is a shutdown too.
        stop_for_server.changed().await.ok();
    });
    let fire = stop_tx.clone();
    let trigger = tokio::spawn(async move {
        shutdown.await;
        tracing::info!("shutting down");
        fire.send_replace(true);
    });
    let served = server.await.context("server failed");
    trigger.abort();
    // Whatever ended the server (a shutdown, or its failure), every task stops now.
    stop_tx.send_replace(true);
    served
}

/// Tells the planner thread to stop (it blocks until it has taken the message).
async fn stop_planner(p: runtime::plan::PlanHandle) {
    if let Err(e) = tokio::task::spawn_blocking(move || p.shutdown_blocking()).await {
        tracing::error!(error = %e, "could not tell the planner to stop");
    }
}

/// Around the robot's start, this much ground (m) beyond its footprint is taken as known.
pub const START_APRON_M: f64 = 0.5;

/// With `--map live|prior+live`: the live map (blind, or the terrain file as its prior, and
/// the ground under the robot's start known) and the predictor on its local world at the
/// start; `None` with `--map prior`.
fn live_map(
    config: &ServeConfig,
    params: PredictParams,
) -> anyhow::Result<Option<(runtime::mapping::SharedMap, Arc<Predictor>)>> {
    use crate::mapping::{ElevationMap, MapMode, MapParams};
    let res = config.map_resolution_m;
    let terrain = &config.terrain;
    let mut map = match config.map {
        MapMode::Prior => return Ok(None),
        MapMode::Live => ElevationMap::new(terrain.bounds(), res, MapParams::default()),
        MapMode::PriorLive => ElevationMap::with_prior(terrain, res, 0.05, MapParams::default()),
    };
    let s = config.start;
    let z = terrain.height_at(s.x, s.y);
    // The ground under the robot and just around it is taken as level with it (as
    // elevation_mapping's initial submap): the camera never sees the band before the
    // robot's nose, and a robot that could not drive into it could never start.
    let [l, w] = config.robot.chassis.half_extents();
    map.stand(&s.rectangle([l + START_APRON_M, w + START_APRON_M]), z, 0.0);
    let lm = crate::mapping::local::local(
        &map,
        [s.x, s.y],
        terrain,
        config.map == MapMode::PriorLive,
        z,
        &Default::default(),
    )
    .context("the live map does not cover the robot's start")?;
    let p = Predictor::new(Arc::new(lm.terrain), config.robot.clone(), params)
        .context("cannot place the predictor's robot on the live map at the start")?
        .with_known(Some(Arc::new(lm.known)));
    Ok(Some((Arc::new(std::sync::Mutex::new(map)), Arc::new(p))))
}

/// The embedded simulated robot at the configured start.
pub fn embedded_robot(config: &ServeConfig) -> anyhow::Result<SimRobot> {
    SimRobot::new(
        config.terrain.clone(),
        config.sim_robot.clone(),
        config.sim,
        config.start,
    )
    .with_context(|| {
        format!(
            "cannot start the simulated robot at ({}, {})",
            config.start.x, config.start.y
        )
    })
}

/// A future that resolves on Ctrl-C (SIGINT) or SIGTERM. The handlers are installed when
/// this is called, not when the future is first polled, so a signal that arrives while the
/// server starts is not lost. Call it inside the tokio runtime.
#[cfg(unix)]
pub fn shutdown_signal() -> std::io::Result<impl Future<Output = ()> + Send + 'static> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut interrupt = signal(SignalKind::interrupt())?;
    let mut terminate = signal(SignalKind::terminate())?;
    Ok(async move {
        tokio::select! {
            _ = interrupt.recv() => {},
            _ = terminate.recv() => {},
        }
    })
}

#[cfg(not(unix))]
pub fn shutdown_signal() -> std::io::Result<impl Future<Output = ()> + Send + 'static> {
    Ok(async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            // Without a handler Ctrl-C ends the process as it always does; do not shut
            // down now for want of one.
            tracing::warn!(error = %e, "cannot listen for Ctrl-C; stop the server by ending its process");
            std::future::pending::<()>().await;
        }
    })
}

/// A line for whoever started the server, on stdout; a closed stdout (`serve | head -1`, a
/// parent that stopped reading) must not take the server down, as `println!` would.
fn say(line: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    // A closed stdout (a pipe whose reader went) loses the line, not the server.
    writeln!(out, "{line}").and_then(|()| out.flush()).ok();
}
