//! The traversability network live (seed 4.6.4): every depth image the robot sends goes
//! through the network on a blocking thread of its own, never the control loop's; a frame
//! that comes while the last is still being judged replaces it (counted as dropped). Beside
//! each verdict, physics answers the same question (the predictor driving 1 m straight
//! ahead from rest on the current world), so the dashboard can show where they disagree.

use crate::bridge::DepthFeed;
use crate::geom::{PlanarPose, Twist};
use crate::mapping::scan::Scan;
use crate::predict::{Predictor, StartState, UnknownReason, Verdict};
use crate::robot::RobotDescription;
use crate::runtime::wire::traversability::TraversabilityMsg;
use crate::runtime::{LinkState, RobotState};
use crate::traverse::{Model, LOOKAHEAD_M};
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::watch;

/// What the task is given.
pub struct NetParts {
    pub model: Arc<Model>,
    pub robot: Arc<RobotDescription>,
    pub depth: DepthFeed,
    pub state: watch::Receiver<RobotState>,
    pub predictor: watch::Receiver<Arc<Predictor>>,
    pub out: watch::Sender<Option<Arc<TraversabilityMsg>>>,
    pub started: Instant,
    pub shutdown: watch::Receiver<bool>,
}

/// The ground a verdict covers: the footprint swept `LOOKAHEAD_M` ahead of `at`.
pub fn footprint(at: PlanarPose, half: [f64; 2]) -> [[f64; 2]; 4] {
    let (s, c) = at.yaw.sin_cos();
    let p = |fwd: f64, left: f64| [at.x + c * fwd - s * left, at.y + s * fwd + c * left];
    let (back, front) = (-half[0], half[0] + LOOKAHEAD_M);
    [
        p(back, half[1]),
        p(back, -half[1]),
        p(front, -half[1]),
        p(front, half[1]),
    ]
}

/// Physics on "can it drive the metre straight ahead": (physics, failure).
pub fn physics_ahead(predictor: &Predictor, at: PlanarPose) -> (&'static str, Option<String>) {
    let v = LOOKAHEAD_M / predictor.params().horizon_s.max(0.5);
    let cmd = predictor
        .robot()
        .limits
        .clamp(Twist { v, w: 0.0 })
        .unwrap_or(Twist::ZERO);
    let p = predictor.predict(&StartState::at_rest(at), cmd);
    match (p.verdict, p.reason) {
        (_, Some(UnknownReason::Unmapped)) | (Verdict::Unknown, _) => ("unknown", None),
        (v, _) if v.is_failure() => ("blocked", Some(v.as_str().to_string())),
        _ => ("clear", None),
    }
}

/// Starts the task.
pub fn spawn(parts: NetParts) -> tokio::task::JoinHandle<(u64, u64)> {
    tokio::spawn(run(parts))
}

async fn run(p: NetParts) -> (u64, u64) {
    let NetParts {
        model,
        robot,
        mut depth,
        state,
        predictor,
        out,
        started,
        mut shutdown,
    } = p;
    let period = 1.0 / robot.sensors.depth_camera.rate_hz.max(0.1);
    let half = robot.chassis.half_extents();
    let (mut frames, mut dropped) = (0u64, 0u64);
    let mut last_t: Option<f64> = None;
    let mut refused = crate::lograte::LogEvery::new(std::time::Duration::from_secs(10));
    loop {
        tokio::select! {
            r = depth.changed() => {
                if r.is_err() {
                    // This link sends no depth: nothing to judge.
                    break;
                }
                let Some(scan) = depth.borrow_and_update().clone() else { continue };
                let Scan::Depth(frame) = &*scan else { continue };
                let st = state.borrow().clone();
                if st.link != LinkState::Ok && frame.robot_pose.is_none() {
                    continue;
                }
                if let Some(prev) = last_t {
                    let gap = frame.t - prev;
                    if gap > 1.5 * period {
                        dropped += ((gap / period).round() as u64).saturating_sub(1);
                    }
                }
                last_t = Some(frame.t);
                let pose = frame.robot_pose.unwrap_or(st.pose);
                let at = PlanarPose { x: pose.x, y: pose.y, yaw: pose.yaw };
                let (net, predictor, scan) = (model.clone(), predictor.borrow().clone(), scan.clone());
                let job = tokio::task::spawn_blocking(move || {
                    let Scan::Depth(f) = &*scan else { return None };
                    let began = Instant::now();
                    let p = net.probability(f.width as usize, f.height as usize, &f.depth_mm, pose.roll, pose.pitch)?;
                    let ms = began.elapsed().as_secs_f64() * 1e3;
                    Some((p, ms, physics_ahead(&predictor, at), f.returns_share(), f.usable()))
                });
                match job.await {
                    Ok(Some((probability, inference_ms, (physics, physics_failure), returns, usable))) => {
                        frames += 1;
                        let traversable = probability >= model.threshold;
                        let agree = (physics != "unknown").then(|| traversable == (physics == "clear"));
                        out.send_replace(Some(Arc::new(TraversabilityMsg {
                            t: started.elapsed().as_secs_f64(),
                            probability,
                            traversable,
                            threshold: model.threshold,
                            footprint: footprint(at, half),
                            physics: physics.into(),
                            physics_failure,
                            agree,
                            frames,
                            dropped,
                            inference_ms,
                            returns: returns as f32,
                            usable,
                        })));
                    }
                    Ok(None) => {
                        if let Some(times) = refused.note(Instant::now()) {
                            tracing::warn!(width = frame.width, height = frame.height, times, "depth frames are not the 64 x 48 image the traversability network takes: not judged");
                        }
                    }
                    Err(e) => tracing::error!(error = %e, "the traversability network failed"),
                }
            }
            _ = shutdown.changed() => break,
        }
    }
    tracing::info!(frames, dropped, "traversability network stopped");
    (frames, dropped)
}
