//! Auto mode: a goal goes to the planner thread, the plan that comes back is followed by
//! the waypoint follower on every measurement, D* Lite replans at every waypoint, and the
//! drive ends arrived, stuck, failed or cancelled. Plain state: the planner thread is
//! reached through its queue, which never blocks.

use super::plan::{PlanHandle, PlanReply, PlanRequest};
use super::types::{ControlError, PlanPhase, PlanStatus};
use crate::control::follow::{FollowEvent, Follower, StuckParams};
use crate::control::GoToGoalParams;
use crate::geom::{PlanarPose, Twist};
use crate::robot::Limits;
use crate::sim::RobotSample;
use crate::terrain::BoxObstacle;
use std::sync::Arc;

/// What auto mode needs besides the control loop's own state (the planner thread's replies
/// come beside it, to [`super::spawn`]).
pub struct Planning {
    pub planner: PlanHandle,
    /// Obstacles the avoid-obstacle behaviour senses.
    pub obstacles: Arc<Vec<BoxObstacle>>,
    pub controller: GoToGoalParams,
    pub stuck: StuckParams,
    /// Half length and half width of the robot (m).
    pub half_size_m: [f64; 2],
}

/// One goal being driven to.
struct Drive {
    id: u64,
    goal: [f64; 2],
    follower: Option<Follower>,
    cmd: Twist,
    last_t: Option<f64>,
}

/// Auto mode's state: the drive in progress (if any) and what the `plan` message says.
pub struct Auto {
    planning: Option<Planning>,
    drive: Option<Drive>,
    goal_id: u64,
    plan: Arc<PlanStatus>,
}

impl Auto {
    pub fn new(planning: Option<Planning>) -> Self {
        Self {
            planning,
            drive: None,
            goal_id: 0,
            plan: Arc::new(PlanStatus::default()),
        }
    }

    /// This server has a planner (auto mode can run).
    pub fn available(&self) -> bool {
        self.planning.is_some()
    }

    /// Auto mode's command now (a stop until there is a plan).
    pub fn cmd(&self) -> Twist {
        self.drive.as_ref().map_or(Twist::ZERO, |d| d.cmd)
    }

    pub fn status(&self) -> Arc<PlanStatus> {
        self.plan.clone()
    }

    /// A drive is in progress.
    pub fn active(&self) -> bool {
        self.drive.is_some()
    }

    /// A new goal, planned from `from`.
    pub fn start(&mut self, goal: [f64; 2], from: [f64; 2]) -> Result<(), ControlError> {
        let Some(planning) = &self.planning else {
            return Err(ControlError::Unsupported(
                "goal: this server runs without a planner".into(),
            ));
        };
        let id = self.goal_id + 1;
        planning
            .planner
            .send(PlanRequest::Goal { id, goal, from })
            .map_err(|e| ControlError::Unavailable(format!("goal: {e}")))?;
        self.goal_id = id;
        self.drive = Some(Drive {
            id,
            goal,
            follower: None,
            cmd: Twist::ZERO,
            last_t: None,
        });
        self.set_plan(PlanStatus {
            status: PlanPhase::Planning,
            goal: Some(goal),
            message: format!("planning to ({:.2}, {:.2})", goal[0], goal[1]),
            ..PlanStatus::default()
        });
        Ok(())
    }

    fn set_plan(&mut self, mut status: PlanStatus) {
        status.seq = self.plan.seq + 1;
        self.plan = Arc::new(status);
    }

    /// Ends the current drive (if any) with `status`; the robot stops.
    pub fn end(&mut self, status: PlanPhase, message: String) {
        let Some(drive) = self.drive.take() else {
            return;
        };
        if let Some(p) = &self.planning {
            let _ = p.planner.send(PlanRequest::Cancel);
        }
        let mut s = (*self.plan).clone();
        s.status = status;
        s.goal = Some(drive.goal);
        s.message = message;
        self.set_plan(s);
    }

    /// A plan came back from the planner thread.
    pub fn on_plan(&mut self, reply: PlanReply) {
        let Some(drive) = self.drive.as_mut().filter(|d| d.id == reply.id) else {
            return; // for a goal that was cancelled or replaced
        };
        let Some(planning) = &self.planning else {
            return;
        };
        match reply.result {
            Ok(p) if p.found => {
                drive.follower = Some(Follower::new(
                    p.waypoints.clone(),
                    planning.controller,
                    planning.stuck,
                ));
                // Totals over this goal's first plan and its replans.
                let (replans, edges, ms) = if self.plan.status == PlanPhase::Driving {
                    (
                        self.plan.replans + 1,
                        self.plan.edges_simulated + p.edges_simulated,
                        self.plan.compute_ms + p.compute_ms,
                    )
                } else {
                    (0, p.edges_simulated, p.compute_ms)
                };
                let message = format!(
                    "driving: {} waypoints, {:.1} m to go · planning {ms:.0} ms, {edges} edges simulated, {replans} replans",
                    p.waypoints.len(),
                    p.length,
                );
                self.set_plan(PlanStatus {
                    status: PlanPhase::Driving,
                    goal: Some(reply.goal),
                    waypoints: p.waypoints,
                    next: 0,
                    length: p.length,
                    edges_simulated: edges,
                    compute_ms: ms,
                    replans,
                    message,
                    seq: 0,
                });
            }
            Ok(p) => {
                let why = p.reason.unwrap_or_else(|| "no path".into());
                self.end(PlanPhase::NoPath, why);
            }
            Err(e) => self.end(PlanPhase::Failed, e),
        }
    }

    /// A new measurement while auto mode may drive: the follower's command for it.
    pub fn step(&mut self, sample: &RobotSample, limits: &Limits) {
        let (Some(drive), Some(planning)) = (self.drive.as_mut(), self.planning.as_ref()) else {
            return;
        };
        let Some(follower) = drive.follower.as_mut() else {
            return;
        };
        let dt = drive
            .last_t
            .map_or(0.02, |t| (sample.t - t).clamp(1e-3, 0.5));
        drive.last_t = Some(sample.t);
        let pose = PlanarPose {
            x: sample.pose.x,
            y: sample.pose.y,
            yaw: sample.pose.yaw,
        };
        let (cmd, event) = follower.update(pose, &planning.obstacles, planning.half_size_m, dt);
        drive.cmd = limits.clamp(cmd).unwrap_or(Twist::ZERO);
        let (id, next, goal) = (drive.id, follower.next_index(), drive.goal);
        match event {
            FollowEvent::Driving => {}
            FollowEvent::Waypoint(_) => {
                // As the seed's robot did: replan at every waypoint (D* Lite repairs).
                let _ = planning.planner.send(PlanRequest::Replan {
                    id,
                    from: [pose.x, pose.y],
                });
                let mut s = (*self.plan).clone();
                s.next = next;
                self.set_plan(s);
            }
            FollowEvent::Arrived => {
                tracing::info!(?goal, "arrived");
                drive.cmd = Twist::ZERO;
                self.end(
                    PlanPhase::Arrived,
                    format!("arrived at ({:.2}, {:.2})", goal[0], goal[1]),
                );
            }
            FollowEvent::Stuck => {
                let why = format!(
                    "stuck: less than {} m closer to waypoint {} in {} s",
                    planning.stuck.progress_m, next, planning.stuck.window_s
                );
                self.end(PlanPhase::Failed, why);
            }
        }
    }
}
