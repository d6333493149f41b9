//! The server's pieces once the control loop owns the link: the tasks that read it, the
//! recording, and the API, served until the shutdown and wound down.

use crate::api::{self, ApiParts, ApiState};
use crate::config::ServeConfig;
use crate::input::gamepad;
use crate::predict::{PredictParams, Predictor};
use crate::runtime::{self, predict::LiveParams};
use anyhow::Context;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Instant;
use tokio::net::TcpListener;
use tokio::sync::watch;

/// The live map and the channel its tiles go out on.
pub(super) type LiveMap = (
    runtime::mapping::SharedMap,
    tokio::sync::broadcast::Sender<Arc<crate::protocol::MapTiles>>,
);

/// What the map, the network and the gamepad leave for the API and the recording.
pub(super) struct Feeds {
    pub(super) map: Option<LiveMap>,
    pub(super) traversability: watch::Receiver<Option<Arc<crate::protocol::TraversabilityMsg>>>,
    /// Kept until the server ends: the gamepad status never ends while it serves.
    pub(super) pad_tx: watch::Sender<gamepad::PadStatus>,
    pub(super) pad_status: watch::Receiver<gamepad::PadStatus>,
    pub(super) marks: tokio::sync::mpsc::Receiver<()>,
}

/// The server's pieces once the control loop owns the link: what its tasks share, and the
/// tasks, joined on every way out.
pub(super) struct Wiring<'a> {
    pub(super) config: &'a ServeConfig,
    pub(super) started: Instant,
    pub(super) started_ns: u64,
    pub(super) control: runtime::ControlHandle,
    pub(super) predictions: watch::Receiver<Option<Arc<runtime::predict::LivePrediction>>>,
    pub(super) predictors: watch::Receiver<Arc<Predictor>>,
    pub(super) stop_tx: watch::Sender<bool>,
    pub(super) stop_rx: watch::Receiver<bool>,
    pub(super) planner: runtime::plan::PlanHandle,
    /// The planner's handle the shutdown tells to stop.
    pub(super) plan_stop: runtime::plan::PlanHandle,
    pub(super) mission: Option<runtime::mission::MissionHandle>,
    pub(super) tasks: crate::tasks::Tasks,
    pub(super) bridge_name: &'static str,
    pub(super) robot_port: Option<crate::bridge::robot_ws::RobotPort>,
    pub(super) camera: crate::bridge::CameraFeed,
    pub(super) depth: crate::bridge::DepthFeed,
    pub(super) link_health: watch::Receiver<crate::bridge::LinkHealth>,
}

impl Wiring<'_> {
    /// The live predictor, and the trust task that compares every prediction with what the
    /// robot then did (the next ones carry the figure).
    pub(super) fn spawn_prediction(
        &mut self,
        pred_tx: watch::Sender<Option<Arc<runtime::predict::LivePrediction>>>,
    ) {
        let (trust_tx, trust_rx) = watch::channel(None);
        let (adapt_tx, adapt_rx) = watch::channel(None);
        let predict_task = runtime::predict::spawn(
            self.predictors.clone(),
            self.control.state(),
            LiveParams {
                ensemble: self.config.ensemble,
                ..LiveParams::default()
            },
            pred_tx,
            runtime::predict::Learnt {
                trust: trust_rx,
                adaptation: adapt_rx.clone(),
            },
            self.stop_rx.clone(),
        );
        let trust_task = runtime::trust::spawn(runtime::trust::TrustParts {
            predictions: self.predictions.clone(),
            state: self.control.state(),
            predictors: self.predictors.clone(),
            adaptation: adapt_rx,
            out: trust_tx,
            params: Default::default(),
            shutdown: self.stop_rx.clone(),
        });
        self.tasks.task("live predictor", predict_task);
        self.tasks.task("trust", trust_task);
        if self.config.adapt {
            let adapt_task = runtime::adapt::spawn(runtime::adapt::AdaptParts {
                state: self.control.state(),
                predictors: self.predictors.clone(),
                out: adapt_tx,
                params: Default::default(),
                shutdown: self.stop_rx.clone(),
            });
            self.tasks.task("adaptation", adapt_task);
        }
    }

    /// The live map's task, when there is a live map.
    pub(super) fn spawn_map(
        &mut self,
        live: Option<(runtime::mapping::SharedMap, Arc<Predictor>)>,
        predict: PredictParams,
        depth: crate::bridge::DepthFeed,
        predictor: watch::Sender<Arc<Predictor>>,
    ) -> Option<LiveMap> {
        let config = self.config;
        let (map, _) = live?;
        let (tiles_tx, _) = tokio::sync::broadcast::channel(64);
        let task = runtime::mapping::spawn(runtime::mapping::MapperParts {
            mode: config.map,
            follows: config.world == crate::config::World::LiveOnly,
            map: map.clone(),
            base: config.terrain.clone(),
            robot: config.robot.clone(),
            predict,
            local: Default::default(),
            depth,
            state: self.control.state(),
            predictor,
            tiles: tiles_tx.clone(),
            planner: Some(self.planner.clone()),
            started: self.started,
            shutdown: self.stop_rx.clone(),
        });
        self.tasks.task("live map", task);
        Some((map, tiles_tx))
    }

    /// The traversability network on every depth frame, on its own task (when a model is
    /// given); its verdicts.
    pub(super) fn spawn_net(
        &mut self,
        depth: crate::bridge::DepthFeed,
    ) -> watch::Receiver<Option<Arc<crate::protocol::TraversabilityMsg>>> {
        let (net_tx, traversability) = watch::channel(None);
        let net_task = self.config.traversability.clone().map(|model| {
            runtime::traversability::spawn(runtime::traversability::NetParts {
                model,
                robot: self.config.robot.clone(),
                depth,
                state: self.control.state(),
                predictor: self.predictors.clone(),
                out: net_tx,
                started: self.started,
                shutdown: self.stop_rx.clone(),
            })
        });
        if let Some(t) = net_task {
            self.tasks.task("traversability network", t);
        }
        traversability
    }

    /// The station's gamepad thread, when there is a gamepad: its status, and the marks its
    /// buttons set.
    pub(super) fn spawn_gamepad(
        &mut self,
        pad: Option<Box<dyn gamepad::PadSource>>,
    ) -> (
        watch::Sender<gamepad::PadStatus>,
        watch::Receiver<gamepad::PadStatus>,
        tokio::sync::mpsc::Receiver<()>,
    ) {
        let config = self.config;
        let source = super::pad_source(pad, config);
        let (pad_tx, pad_status) = watch::channel(gamepad::PadStatus::default());
        let (mark_tx, mark_rx) = tokio::sync::mpsc::channel(8);
        let gamepad_thread = source.and_then(|src| {
            let pad = config.gamepad.clone().unwrap_or_default();
            gamepad::spawn(
                src,
                pad,
                config.robot.limits,
                gamepad::PadLinks {
                    control: self.control.clone(),
                    predictions: self.predictions.clone(),
                    shutdown: self.stop_rx.clone(),
                    status: pad_tx.clone(),
                    runtime: tokio::runtime::Handle::current(),
                    marks: mark_tx,
                },
            )
            .map_err(|e| tracing::warn!(error = %e, "cannot start the gamepad thread"))
            .ok()
        });
        if let Some(t) = gamepad_thread {
            self.tasks.thread("gamepad", t);
        }
        (pad_tx, pad_status, mark_rx)
    }
}

impl Wiring<'_> {
    /// Binds Foxglove, opens the recording, and serves the API on `listener` until
    /// `shutdown`; then winds everything down.
    pub(super) async fn serve_api(
        mut self,
        listener: TcpListener,
        addr: SocketAddr,
        shutdown: impl Future<Output = ()> + Send + 'static,
        feeds: Feeds,
    ) -> anyhow::Result<()> {
        let config = self.config;
        let sources = self.sources(&feeds);
        // Foxglove's live connection, when asked for: bound before anything is said to be up.
        let foxglove = match config.foxglove_bind {
            Some(bind) => match tokio::net::TcpListener::bind(bind).await {
                Ok(l) => Some(l),
                Err(e) => {
                    self.give_up().await;
                    anyhow::bail!("cannot listen on {bind} for Foxglove: {e} (try --foxglove-bind 127.0.0.1:8766)");
                }
            },
            None => None,
        };
        let recording = self.recording(sources.clone());
        if config.record_at_start {
            if let Err(e) = recording.start() {
                // The robot link is up: stop it as any shutdown does before failing.
                self.give_up().await;
                return Err(e)
                    .with_context(|| format!("cannot record to {}", config.record.dir.display()));
            }
        }
        let dashboards = api::sockets::OpenSockets::default();
        let state = ApiState::from(ApiParts {
            bridge: self.bridge_name,
            robot_port: self.robot_port,
            camera: self.camera,
            depth: self.depth.clone(),
            link_health: self.link_health,
            recording: recording.clone(),
            terrain: config.terrain.clone(),
            robot: config.robot.clone(),
            control: self.control,
            predictor: self.predictors,
            map_mode: config.map,
            world: config.world.describe(&config.terrain, config.map).into(),
            follows: config.world == crate::config::World::LiveOnly,
            map: feeds.map.clone(),
            predictions: self.predictions,
            traversability: feeds.traversability,
            token: config.token.clone().into(),
            deadman_ms: config.control.deadman.as_millis() as u64,
            started: self.started,
            shutdown: self.stop_rx.clone(),
            sockets: dashboards.clone(),
            session: format!("{:016x}", crate::record::now_ns()).into(),
            token_on_loopback: config.token_on_loopback,
            viewers_without_token: config.viewers_without_token,
            pad_status: feeds.pad_status,
            planner: Some(self.planner),
            mission: self.mission.clone(),
        });
        self.tasks.task(
            "gamepad marks",
            tokio::spawn(api::handle::pad_marks(state.clone(), feeds.marks)),
        );
        let app = api::router(state);
        let foxglove_task = foxglove.map(|l| {
            if let Ok(a) = l.local_addr() {
                super::say(&format!(
                    "tracksight: Foxglove WebSocket on ws://{a} (read-only)"
                ));
            }
            tokio::spawn(api::foxglove_ws::serve(l, sources, self.stop_rx.clone()))
        });
        super::announce(config, addr);

        let served =
            super::serve(listener, app, shutdown, self.stop_tx, self.stop_rx.clone()).await;
        // Whatever ended the server, make sure the control loop stops the robot and exits.
        drop(self.stop_rx);
        if let Some(t) = foxglove_task {
            self.tasks.task("foxglove websocket", t);
        }
        super::wind_down(self.tasks, &dashboards, self.plan_stop, &recording).await;
        // The gamepad's status ends with the server.
        drop(feeds.pad_tx);
        served
    }

    /// What the recording and Foxglove read.
    fn sources(&self, feeds: &Feeds) -> api::recording::Sources {
        api::recording::Sources {
            state: self.control.state(),
            predictions: self.predictions.clone(),
            pad: feeds.pad_status.clone(),
            started_ns: self.started_ns,
            terrain: self.config.terrain.clone(),
            rear_camera: self.config.robot.sensors.rear_camera.map(|c| c.mount),
            camera: self.camera.clone(),
            depth: self.depth.clone(),
            map: feeds.map.clone(),
            traversability: feeds.traversability.clone(),
            mission: self.mission.clone(),
        }
    }

    /// The session's recording (not started), with its attachments and metadata.
    fn recording(&self, sources: api::recording::Sources) -> Arc<api::recording::Recording> {
        let config = self.config;
        Arc::new(api::recording::Recording::new(
            crate::record::RecordParams {
                attachments: crate::record::session_attachments(
                    &config.terrain,
                    &config.robot,
                    self.started_ns,
                ),
                metadata: crate::record::session_metadata(
                    &config.terrain,
                    &config.robot,
                    self.bridge_name,
                    &config.world.describe(&config.terrain, config.map),
                    self.started_ns,
                ),
                ..config.record.clone()
            },
            sources,
        ))
    }

    /// A failure once the robot link is up: stop it as any shutdown does, and wait for
    /// every task.
    async fn give_up(self) {
        self.stop_tx.send_replace(true);
        super::stop_planner(self.plan_stop).await;
        self.tasks.join(crate::tasks::JOIN_BOUND).await;
    }
}

/// Hands the server's predictions, as the dashboard shows them, to the robot link (which
/// publishes them to ROS where asked), until shutdown.
pub(super) async fn advise(
    mut predictions: watch::Receiver<Option<Arc<runtime::predict::LivePrediction>>>,
    to_link: watch::Sender<Option<Arc<crate::bridge::ros_advice::Advisory>>>,
    mut stop: watch::Receiver<bool>,
) {
    loop {
        tokio::select! {
            r = predictions.changed() => {
                if r.is_err() {
                    break;
                }
                let latest = predictions.borrow_and_update().clone();
                to_link.send_replace(
                    latest.map(|l| Arc::new(crate::api::fanout::advisory(&l))),
                );
            }
            _ = stop.wait_for(|s| *s) => break,
        }
    }
}
