//! Wiring: build the engines from a [`ServeConfig`], start the robot link and the control
//! loop, serve the API on the given listener until `shutdown` resolves, then stop the robot
//! and wait for every task.

use crate::api;
use crate::bridge::{robot_ws::RobotWsBridge, rosbridge::RosBridge, sim::SimBridge, RobotBridge};
use crate::config::{BridgeChoice, ServeConfig};
use crate::input::gamepad;
use crate::predict::{PredictParams, Predictor};
use crate::runtime;
use crate::sim::SimRobot;
use anyhow::Context;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Instant;
use tokio::net::TcpListener;
use tokio::sync::watch;

pub use crate::runtime::predict::LIVE_CLEARANCE_M;
use wiring::{Feeds, Wiring};

mod wiring;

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
    let (mission, referee) = mission_channel(&config);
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
    // With the live map alone, the planner's grid goes where the robot goes.
    let follow = match (&live, config.world) {
        (Some((map, _)), crate::config::World::LiveOnly) => {
            let map = map.clone();
            Some(runtime::plan::Follow {
                side_m: crate::config::LIVE_ONLY_SIDE_M,
                known: Box::new(move |b| {
                    let m = map.lock().ok()?;
                    crate::mapping::local::patch(&m, b)
                }),
            })
        }
        _ => None,
    };
    let (plan_handle, planner_thread) =
        runtime::plan::spawn(config.planner.clone(), explore, follow, plan_tx)
            .context("cannot start the planner thread")?;
    // Last of what can fail before the control loop owns the link: from here on every way
    // out goes through the shutdown that writes the robot's last stop.
    let bridge_name = bridge.name();
    tracing::info!(bridge = bridge_name, robot = %config.robot.name, world = %config.world.describe(&config.terrain, config.map), "starting robot link");
    let mut link = bridge.connect()?;
    let advisories = link.advisories.take();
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
    let (control, control_task) = runtime::spawn(runtime::ControlParts {
        link,
        limits: config.robot.limits,
        params: config.control.clone(),
        started,
        predictions: predictions.clone(),
        planning: Some((planning, plan_rx)),
        shutdown: stop_rx.clone(),
    });
    let mut w = Wiring {
        config: &config,
        started,
        started_ns,
        control,
        predictions,
        predictors,
        stop_tx,
        stop_rx,
        planner: plan_handle,
        plan_stop,
        mission,
        // Every task and thread started, joined in one place on every way out.
        tasks: crate::tasks::Tasks::default(),
        bridge_name,
        robot_port,
        camera,
        depth: depth_for_record,
        link_health,
    };
    w.tasks.task("control loop", control_task);
    if let Some(tx) = advisories {
        let (from, stop) = (w.predictions.clone(), w.stop_rx.clone());
        w.tasks
            .task("advisories", tokio::spawn(wiring::advise(from, tx, stop)));
    }
    w.spawn_prediction(pred_tx);
    for t in mission_tasks {
        w.tasks.task("mission", t);
    }
    let map = w.spawn_map(live, predict_params, depth, predictor_tx);
    let traversability = w.spawn_net(depth_for_net);
    let (pad_tx, pad_status, marks) = w.spawn_gamepad(pad);
    w.tasks.thread("planner", planner_thread);
    let feeds = Feeds {
        map,
        traversability,
        pad_tx,
        pad_status,
        marks,
    };
    w.serve_api(listener, addr, shutdown, feeds).await
}

/// A mission's handle, and its referee (which rides on the embedded robot's thread).
fn mission_channel(
    config: &ServeConfig,
) -> (
    Option<runtime::mission::MissionHandle>,
    Option<runtime::mission::RefereeSide>,
) {
    match &config.mission {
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
    }
}

/// What a newcomer reads on start-up: where the dashboard is, and the control token.
fn announce(config: &ServeConfig, addr: SocketAddr) {
    say(&format!(
        "tracksight: dashboard on http://{addr}  (robot {})",
        config.robot.name
    ));
    say(&format!(
        "tracksight: world: {}",
        config.world.describe(&config.terrain, config.map)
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
    // A robot on the live map alone may be anywhere its odometry puts it: only its speeds
    // and angles are checked (a jump in its pose is the runtime's to handle).
    let plausible = || match config.world {
        crate::config::World::LiveOnly => crate::bridge::Plausibility {
            margin_m: f64::INFINITY,
            ..crate::bridge::Plausibility::new(&config.robot.limits, config.terrain.bounds())
        },
        crate::config::World::Terrain => {
            crate::bridge::Plausibility::new(&config.robot.limits, config.terrain.bounds())
        }
    };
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

pub use runtime::mapping::START_APRON_M;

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
