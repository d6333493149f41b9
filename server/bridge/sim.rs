//! The embedded simulated robot as a bridge: a named thread that steps [`SimRobot`] in real
//! time and reports its sensors like a real robot would.

use super::{BridgeError, BridgeLink, RobotBridge, RobotCommand};
use crate::sim::SimRobot;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};

pub struct SimBridge {
    robot: SimRobot,
    hook: Option<Box<dyn StepHook>>,
}

/// Something that watches (and may move) the simulated robot after each physics step on
/// its thread: a mission's referee.
pub trait StepHook: Send + 'static {
    fn after_step(&mut self, robot: &mut SimRobot, cmd: crate::geom::Twist);
}

impl SimBridge {
    pub fn new(robot: SimRobot) -> Self {
        Self { robot, hook: None }
    }

    /// With `hook` run after every physics step.
    pub fn with_hook(mut self, hook: Box<dyn StepHook>) -> Self {
        self.hook = Some(hook);
        self
    }
}

impl RobotBridge for SimBridge {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn connect(self: Box<Self>) -> Result<BridgeLink, BridgeError> {
        let (cmd_tx, cmd_rx) = watch::channel(RobotCommand::stop());
        let (tel_tx, tel_rx) = mpsc::channel(256);
        let (depth_tx, depth_rx) = watch::channel(None);
        let mut robot = self.robot;
        let mut hook = self.hook;
        let start = |e: std::io::Error| BridgeError::Start {
            bridge: "sim",
            message: e.to_string(),
        };
        // The depth camera renders on its own thread: a slow frame never holds up the
        // physics' real time (the robot thread skips a frame the camera is still busy with).
        let (shot_tx, shot_rx) = std::sync::mpsc::sync_channel::<(f64, crate::geom::Pose)>(1);
        let terrain = robot.world().terrain().clone();
        let camera = robot.world().robot().sensors.depth_camera;
        std::thread::Builder::new()
            .name("sim-camera".into())
            .spawn(move || shoot(&terrain, &camera, shot_rx, depth_tx))
            .map_err(start)?;
        // The rear camera, if the robot has one, likewise on its own thread.
        let (cam_tx, cam_rx) = watch::channel(super::CameraFrames::default());
        let rear = match robot.world().robot().sensors.rear_camera {
            Some(rear) => {
                let (tx, rx) = std::sync::mpsc::sync_channel::<crate::geom::Pose>(1);
                let terrain = robot.world().terrain().clone();
                std::thread::Builder::new()
                    .name("sim-rear-camera".into())
                    .spawn(move || film(&terrain, &rear, rx, cam_tx))
                    .map_err(start)?;
                Some((1.0 / rear.rate_hz, tx))
            }
            None => None,
        };
        let worker = std::thread::Builder::new()
            .name("sim-robot".into())
            .spawn(move || {
                run(
                    &mut robot,
                    hook.as_deref_mut(),
                    cmd_rx,
                    tel_tx,
                    shot_tx,
                    rear,
                )
            })
            .map_err(start)?;
        Ok(BridgeLink {
            commands: cmd_tx,
            telemetry: tel_rx,
            worker: Some(worker),
            health: watch::channel(super::LinkHealth::local()).1,
            camera: cam_rx,
            extras: watch::channel(Default::default()).1,
            depth: depth_rx,
            task: None,
            advisories: None,
        })
    }
}

/// Steps the physics at its own rate against the wall clock until the command sender is
/// dropped. Falls behind gracefully: a long stall skips ahead instead of racing.
fn run(
    robot: &mut SimRobot,
    mut hook: Option<&mut dyn StepHook>,
    commands: watch::Receiver<RobotCommand>,
    telemetry: mpsc::Sender<crate::sim::RobotSample>,
    shots: std::sync::mpsc::SyncSender<(f64, crate::geom::Pose)>,
    rear: Option<(f64, std::sync::mpsc::SyncSender<crate::geom::Pose>)>,
) {
    let period = Duration::from_secs_f64(robot.dt_s());
    let shot_period = 1.0 / robot.world().robot().sensors.depth_camera.rate_hz;
    let mut next_shot = 0.0;
    let mut next_rear = 0.0;
    let mut next = Instant::now();
    let mut dropped = 0u64;
    loop {
        if commands.has_changed().is_err() {
            break; // the control loop is gone: stop.
        }
        let now_s = robot.world().time_s();
        if now_s >= next_shot {
            next_shot = now_s + shot_period;
            // Busy camera: this frame is skipped (a camera that stopped said why).
            shots.try_send((now_s, robot.world().pose())).ok();
        }
        if let Some((rear_period, rear)) = &rear {
            if now_s >= next_rear {
                next_rear = now_s + rear_period;
                // Busy camera: this frame is skipped too (a camera that stopped said why).
                rear.try_send(robot.world().pose()).ok();
            }
        }
        let cmd = *commands.borrow();
        let twist = cmd.in_force();
        let sample = robot.step(twist);
        if let Some(h) = hook.as_mut() {
            h.after_step(robot, twist);
        }
        if let Some(mut sample) = sample {
            sample.cmd_seq = cmd.seq;
            match telemetry.try_send(sample) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(_)) => {
                    dropped += 1;
                    if dropped.is_power_of_two() {
                        tracing::warn!(
                            dropped,
                            "sim robot: telemetry consumer is slow, dropping samples"
                        );
                    }
                }
                Err(mpsc::error::TrySendError::Closed(_)) => break,
            }
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else if now - next > Duration::from_millis(250) {
            tracing::warn!(
                behind_ms = (now - next).as_millis() as u64,
                "sim robot fell behind real time; skipping ahead"
            );
            next = now;
        }
    }
    tracing::info!("sim robot stopped");
}

/// The simulated depth camera: renders each pose it is sent against the true terrain, with
/// the camera's depth noise, stamped with the pose as the robot's own odometry would know
/// it (5 mm, 0.1 degree of roll and pitch, 0.2 degree of yaw: local odometry and an IMU, not
/// the absolute positioning system's 1 cm and 1 degree). Ends when the robot thread does.
fn shoot(
    terrain: &crate::terrain::Terrain,
    camera: &crate::robot::DepthCamera,
    shots: std::sync::mpsc::Receiver<(f64, crate::geom::Pose)>,
    frames: super::DepthSink,
) {
    use crate::mapping::depth::{depth_noise, render};
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    while let Ok((t, pose)) = shots.recv() {
        let mut frame = render(terrain, camera, pose, t, depth_noise(camera, &mut rng));
        let mut n = |sd: f64| {
            let z: f64 = StandardNormal.sample(&mut rng);
            sd * z
        };
        frame.robot_pose = Some(crate::geom::Pose {
            x: pose.x + n(0.005),
            y: pose.y + n(0.005),
            z: pose.z + n(0.005),
            roll: pose.roll + n(0.1f64.to_radians()),
            pitch: pose.pitch + n(0.1f64.to_radians()),
            yaw: pose.yaw + n(0.2f64.to_radians()),
        });
        frames.send_replace(Some(std::sync::Arc::new(
            crate::mapping::scan::Scan::Depth(frame),
        )));
    }
}

/// JPEG quality of the simulated rear camera's frames: 160 x 90 pixels come to about 4 kB.
const REAR_JPEG_QUALITY: u8 = 75;

/// The simulated rear camera: draws each true pose it is sent ([`Scenery::render`]), encodes
/// it as a JPEG and publishes it as camera [`super::REAR_CAMERA`]'s latest frame, as a
/// robot-ws agent's frame would be. Ends when the robot thread does.
///
/// [`Scenery::render`]: crate::mapping::colour::Scenery::render
fn film(
    terrain: &crate::terrain::Terrain,
    camera: &crate::robot::RearCamera,
    shots: std::sync::mpsc::Receiver<crate::geom::Pose>,
    frames: super::CameraSink,
) {
    let scenery = crate::mapping::colour::Scenery::new(terrain);
    let mut seq = 0u64;
    while let Ok(pose) = shots.recv() {
        let rgb = scenery.render(camera, pose);
        let mut jpeg = Vec::with_capacity(8 << 10);
        let encoded = jpeg_encoder::Encoder::new(&mut jpeg, REAR_JPEG_QUALITY).encode(
            &rgb,
            camera.width as u16,
            camera.height as u16,
            jpeg_encoder::ColorType::Rgb,
        );
        if let Err(e) = encoded {
            tracing::warn!(error = %e, "sim rear camera: a frame did not encode; camera off");
            return;
        }
        seq += 1;
        let frame = super::CameraFrame {
            jpeg,
            at: Instant::now(),
            seq,
            camera: super::REAR_CAMERA.into(),
        };
        // The rear camera's name is always one a set takes.
        super::publish_frame(&frames, frame).ok();
    }
}
