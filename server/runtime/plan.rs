//! The planner's thread: it owns the [`Planner`] (its terrain knowledge, edge cache and
//! D* Lite search) and answers goal, replan and patch requests one at a time. Planning
//! takes tens to thousands of milliseconds, so it runs beside the tokio runtime, never in it.
//!
//! The control loop asks for plans (a goal, then a replan at every waypoint); results come
//! back on a bounded channel tagged with the goal's number, so a stale result for a goal
//! that was cancelled or replaced is recognised and dropped.

use crate::plan::{Plan, Planner};
use crate::terrain::{HeightPatch, Terrain};
use std::sync::mpsc as std_mpsc;
use std::sync::Arc;
use tokio::sync::{mpsc, oneshot};

/// What the planner thread is asked.
#[derive(Debug)]
pub enum PlanRequest {
    /// A new goal (number `id`), planned from `from`.
    Goal {
        id: u64,
        goal: [f64; 2],
        from: [f64; 2],
    },
    /// Plan again for goal `id` from where the robot is now (D* Lite repairs its search).
    Replan {
        id: u64,
        from: [f64; 2],
    },
    /// Terrain heights sensed by the robot or sent by a client; the reply says how many
    /// simulated edges it made the planner forget.
    Patch {
        patch: HeightPatch,
        /// Where the robot is: a plan being driven is repaired from here at once.
        from: [f64; 2],
        reply: oneshot::Sender<Result<usize, String>>,
    },
    Cancel,
    /// Stop the thread (after the request it is working on).
    Shutdown,
}

/// A plan for goal `id` (or why there is none).
#[derive(Debug, Clone)]
pub struct PlanReply {
    pub id: u64,
    pub goal: [f64; 2],
    pub result: Result<Plan, String>,
}

/// The way in to the planner thread.
#[derive(Clone)]
pub struct PlanHandle {
    tx: std_mpsc::SyncSender<PlanRequest>,
}

impl PlanHandle {
    /// A handle and the queue behind it, for a planner of one's own (the control core's
    /// unit tests read the queue; [`spawn`] runs the real planner on it).
    pub fn queue(capacity: usize) -> (PlanHandle, std_mpsc::Receiver<PlanRequest>) {
        let (tx, rx) = std_mpsc::sync_channel(capacity);
        (PlanHandle { tx }, rx)
    }

    /// Queues a request; fails if the planner is gone or 32 requests are waiting.
    pub fn send(&self, req: PlanRequest) -> Result<(), String> {
        self.tx.try_send(req).map_err(|e| match e {
            std_mpsc::TrySendError::Full(_) => "the planner is busy: try again".to_string(),
            std_mpsc::TrySendError::Disconnected(_) => "the planner has stopped".to_string(),
        })
    }

    /// Stops the planner thread once it has finished what it is doing; blocks until the
    /// request is queued.
    pub fn shutdown_blocking(&self) {
        // Fails only if the thread has already ended, which is what is asked.
        self.tx.send(PlanRequest::Shutdown).ok();
    }

    /// Applies a terrain patch and waits for the planner's answer.
    pub async fn patch(&self, patch: HeightPatch, from: [f64; 2]) -> Result<usize, String> {
        let (reply, rx) = oneshot::channel();
        self.send(PlanRequest::Patch { patch, from, reply })?;
        rx.await
            .map_err(|_| "the planner has stopped".to_string())?
    }
}

/// What the live map knows over `[min_x, min_y, max_x, max_y]`, as a patch for the planner
/// (`None` where it has seen nothing).
pub type KnownGround = Box<dyn Fn([f64; 4]) -> Option<HeightPatch> + Send>;

/// A planner whose grid goes where the robot goes (a real robot with no terrain file: the
/// live map alone, which has no fixed extent either). A goal, or a replan from a robot,
/// nearer than [`FOLLOW_MARGIN_M`] to the grid's edge moves the grid to be centred between
/// the robot and its goal, blind but for what the live map has seen there.
pub struct Follow {
    /// The grid's side at least (m).
    pub side_m: f64,
    /// The ground the live map has seen.
    pub known: KnownGround,
}

/// How near the grid's edge the robot or its goal may be before the grid moves (m).
pub const FOLLOW_MARGIN_M: f64 = 5.0;
/// The largest grid that follows the robot (m): a goal farther than this less the margins
/// is refused with the distance named.
pub const FOLLOW_MAX_SIDE_M: f64 = 200.0;

impl Follow {
    /// Moves `planner`'s grid if `from` or `goal` is within the margin of its edge: `Ok(true)`
    /// if it moved (its goal is then unset), an error naming the distance if no grid that
    /// follows the robot holds both.
    fn follow(
        &self,
        planner: &mut Planner,
        from: [f64; 2],
        goal: [f64; 2],
    ) -> Result<bool, String> {
        let g = planner.grid();
        let inside = |p: [f64; 2]| {
            let (x1, y1) = (
                g.origin[0] + g.nx as f64 * g.res,
                g.origin[1] + g.ny as f64 * g.res,
            );
            p[0] >= g.origin[0] + FOLLOW_MARGIN_M
                && p[0] <= x1 - FOLLOW_MARGIN_M
                && p[1] >= g.origin[1] + FOLLOW_MARGIN_M
                && p[1] <= y1 - FOLLOW_MARGIN_M
        };
        if inside(from) && inside(goal) {
            return Ok(false);
        }
        let span = (goal[0] - from[0]).abs().max((goal[1] - from[1]).abs());
        let side = ((span + 2.0 * FOLLOW_MARGIN_M + 2.0 * g.res) / 10.0).ceil() * 10.0;
        let side = side.max(self.side_m);
        if side > FOLLOW_MAX_SIDE_M {
            return Err(format!(
                "the goal is {:.0} m from the robot: on the live map alone the planner reaches {:.0} m along x or y; set a nearer goal",
                (goal[0] - from[0]).hypot(goal[1] - from[1]),
                FOLLOW_MAX_SIDE_M - 2.0 * FOLLOW_MARGIN_M - 2.0 * g.res
            ));
        }
        let t = planner.terrain();
        let res = t.resolution;
        let mut blank = Terrain::flat(&t.name, side, res, t.default_friction);
        let centre = [(from[0] + goal[0]) / 2.0, (from[1] + goal[1]) / 2.0];
        // On the terrain's lattice, so the live map's patches land on whole samples.
        blank.origin = centre.map(|c| ((c - side / 2.0) / res).round() * res);
        let ground = t.height_at(from[0], from[1]);
        let mut moved =
            Planner::unexplored(&blank, ground, planner.robot().clone(), planner.params())
                .map_err(|e| e.to_string())?;
        if let Some(patch) = (self.known)(blank.bounds()) {
            moved.apply_patch(&patch).map_err(|e| e.to_string())?;
        }
        tracing::info!(
            origin = ?blank.origin, side_m = side,
            "the planner's grid moved to where the robot and its goal are"
        );
        *planner = moved;
        Ok(true)
    }
}

/// Starts the planner thread. `explore` is `(truth, radius)` when the planner starts blind
/// and the (simulated) robot reveals the ground within `radius` m wherever a plan starts;
/// `follow` moves its grid where the robot goes.
pub fn spawn(
    mut planner: Planner,
    explore: Option<(Arc<Terrain>, f64)>,
    follow: Option<Follow>,
    replies: mpsc::Sender<PlanReply>,
) -> std::io::Result<(PlanHandle, std::thread::JoinHandle<()>)> {
    let (tx, rx) = std_mpsc::sync_channel::<PlanRequest>(32);
    let worker = std::thread::Builder::new()
        .name("planner".into())
        .spawn(move || {
            let mut current: Option<(u64, [f64; 2])> = None;
            while let Ok(req) = rx.recv() {
                let (id, goal, from, fresh) = match req {
                    PlanRequest::Goal { id, goal, from } => (id, goal, from, true),
                    PlanRequest::Replan { id, from } => match current {
                        Some((cur, goal)) if cur == id => (id, goal, from, false),
                        _ => continue,
                    },
                    PlanRequest::Patch { patch, from, reply } => {
                        let result = planner.apply_patch(&patch).map_err(|e| e.to_string());
                        let changed = matches!(result, Ok(n) if n > 0);
                        // The asker may have gone: the patch stands either way.
                        reply.send(result).ok();
                        // New ground under a plan being driven: repair it now, not at the
                        // next waypoint.
                        match current {
                            Some((id, goal)) if changed => (id, goal, from, false),
                            _ => continue,
                        }
                    }
                    PlanRequest::Cancel => {
                        current = None;
                        planner.clear_goal();
                        continue;
                    }
                    PlanRequest::Shutdown => break,
                };
                let moved = match &follow {
                    Some(f) => f.follow(&mut planner, from, goal),
                    None => Ok(false),
                };
                let fresh = fresh || matches!(moved, Ok(true));
                if let Some((truth, radius)) = &explore {
                    planner.reveal(truth, from, *radius);
                }
                let result = if let Err(e) = moved {
                    Err(e)
                } else if fresh {
                    planner
                        .set_goal(from, goal)
                        .and_then(|_| planner.plan(from))
                        .map_err(|e| e.to_string())
                } else {
                    planner.plan(from).map_err(|e| e.to_string())
                };
                match &result {
                    Ok(p) => tracing::info!(
                        goal = ?goal, found = p.found, length_m = p.length,
                        edges = p.edges_simulated, ms = p.compute_ms, "planned"
                    ),
                    Err(e) => tracing::warn!(goal = ?goal, error = %e, "cannot plan"),
                }
                current = Some((id, goal));
                if replies
                    .blocking_send(PlanReply { id, goal, result })
                    .is_err()
                {
                    break;
                }
            }
            tracing::debug!("planner thread stopped");
        })?;
    Ok((PlanHandle { tx }, worker))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{PlanParams, Planner};
    use crate::robot::RobotDescription;

    #[tokio::test]
    async fn a_patch_under_the_plan_being_driven_is_repaired_at_once() {
        let t = Terrain::flat("flat", 6.0, 0.1, 0.8);
        let planner = Planner::new(
            t,
            Arc::new(RobotDescription::storm()),
            PlanParams::default(),
        )
        .unwrap();
        let (tx, mut rx) = mpsc::channel(4);
        let (h, worker) = spawn(planner, None, None, tx).unwrap();
        let (from, goal) = ([0.75, 2.75], [5.25, 2.75]);
        h.send(PlanRequest::Goal { id: 1, goal, from }).unwrap();
        let first = rx.recv().await.unwrap().result.unwrap();
        assert!(first.found && (first.length - 4.5).abs() < 1e-9);
        // A 0.4 m step across the straight line, sensed while driving.
        let heights = vec![vec![0.4; 6]; 26];
        let patch: HeightPatch = serde_json::from_value(serde_json::json!({
            "origin": [3.0, 1.5], "resolution": 0.1, "heights": heights
        }))
        .unwrap();
        let forgotten = h.patch(patch, [1.25, 2.75]).await.unwrap();
        assert!(forgotten > 0);
        let repaired = rx.recv().await.unwrap();
        assert_eq!(repaired.id, 1);
        let p = repaired.result.unwrap();
        assert!(p.found && p.length > 4.0 + 0.5, "{p:?}");
        // A bad patch is refused and nothing is replanned.
        let off: HeightPatch = serde_json::from_value(serde_json::json!({
            "origin": [50.0, 50.0], "resolution": 0.1, "heights": [[0.0, 0.0], [0.0, 0.0]]
        }))
        .unwrap();
        assert!(h.patch(off, [1.25, 2.75]).await.is_err());
        h.shutdown_blocking();
        worker.join().unwrap();
        assert!(rx.try_recv().is_err());
    }
}
