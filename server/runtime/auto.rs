//! Auto mode: a goal goes to the planner thread, the plan that comes back is followed by
//! the waypoint follower on every measurement, D* Lite replans at every waypoint, and the
//! drive ends arrived, stuck, failed or cancelled. Plain state: the planner thread is
//! reached through its queue, which never blocks.

use super::modes::{self, AutoProgress, Progress};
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
    /// Seconds driven on this goal (each step's time, capped as the follower caps it: a
    /// pause is not driving).
    driven_s: f64,
    /// Where the robot was at the latest step.
    at: Option<[f64; 2]>,
    /// Whether the distance to go falls.
    progress: Progress,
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
            driven_s: 0.0,
            at: None,
            progress: Progress::default(),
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

    /// Auto mode's progress while a plan is followed.
    pub fn progress(&self) -> Option<AutoProgress> {
        let d = self.drive.as_ref()?;
        d.follower.as_ref()?;
        Some(AutoProgress {
            to_go_m: d.progress.to_go().unwrap_or(self.plan.length),
            no_progress_s: d.progress.no_progress_s(),
            limit_s: self.planning.as_ref()?.stuck.window_s,
        })
    }

    /// Ends the current drive (if any) as failed: what happened and what the operator can
    /// do (the dashboard's banner says both).
    pub fn fail(&mut self, status: PlanPhase, message: String, advice: &str) {
        if self.drive.is_none() {
            return;
        }
        self.end(status, message);
        let mut s = (*self.plan).clone();
        s.advice = Some(advice.into());
        self.plan = Arc::new(s);
    }

    /// Ends the current drive (if any) with `status`; the robot stops.
    pub fn end(&mut self, status: PlanPhase, message: String) {
        let Some(drive) = self.drive.take() else {
            return;
        };
        if let Some(p) = &self.planning {
            // The planner thread ends only at shutdown: then there is nothing to cancel.
            p.planner.send(PlanRequest::Cancel).ok();
        }
        let mut s = (*self.plan).clone();
        s.status = status;
        s.goal = Some(drive.goal);
        s.message = message;
        s.advice = None;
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
                // Distances to go are measured along the new plan from here on.
                if let Some(at) = drive.at {
                    drive.progress.rebase(modes::to_go(at, &p.waypoints, 0));
                }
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
                // The distance to go is live, in telemetry (`progress`): not said here.
                let message = format!(
                    "driving: {} waypoints · planning {ms:.0} ms, {edges} edges simulated, {replans} replans",
                    p.waypoints.len(),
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
                    advice: None,
                    seq: 0,
                });
            }
            Ok(p) => {
                let why = p.reason.unwrap_or_else(|| "no path".into());
                let advice = if why.contains("occupied") {
                    "pick a goal on open ground"
                } else {
                    "pick another goal, or drive closer by hand first"
                };
                self.fail(PlanPhase::NoPath, why, advice);
            }
            Err(e) => self.fail(
                PlanPhase::Failed,
                format!("the planner failed: {e}"),
                "pick another goal; the server's log says more",
            ),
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
        let (cmd, mut event) = follower.update(pose, &planning.obstacles, planning.half_size_m, dt);
        drive.cmd = limits.clamp(cmd).unwrap_or(Twist::ZERO);
        let (id, next, goal) = (drive.id, follower.next_index(), drive.goal);
        // The distance to go along the plan, and how long it has not fallen: past the
        // stuck window without progress the drive stops, as the follower's own rule (per
        // waypoint) stops it.
        drive.driven_s += dt;
        drive.at = Some([pose.x, pose.y]);
        let to_go = modes::to_go([pose.x, pose.y], follower.waypoints(), next);
        drive.progress.update(drive.driven_s, to_go);
        if event == FollowEvent::Driving
            && drive.progress.no_progress_s() >= planning.stuck.window_s - 1e-9
        {
            event = FollowEvent::Stuck;
        }
        match event {
            FollowEvent::Driving => {}
            FollowEvent::Waypoint(_) => {
                // As the seed's robot did: replan at every waypoint (D* Lite repairs).
                // Fails only once the planner thread has ended (shutdown): no plan to repair.
                planning
                    .planner
                    .send(PlanRequest::Replan {
                        id,
                        from: [pose.x, pose.y],
                    })
                    .ok();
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
                drive.cmd = Twist::ZERO;
                // In contact (or all but) with an obstacle, or held by the ground.
                let against = crate::control::nearest_obstacle(
                    &planning.obstacles,
                    pose,
                    planning.half_size_m,
                    0.15,
                )
                .is_some();
                tracing::warn!(?goal, next, against, "auto mode: no progress");
                let s = planning.stuck.window_s;
                let (why, advice) = if against {
                    (
                        format!("no progress for {s:.0} s against an obstacle"),
                        "drive out by hand or pick another goal",
                    )
                } else {
                    (
                        format!("no progress for {s:.0} s"),
                        "drive by hand or pick another goal",
                    )
                };
                self.fail(PlanPhase::Failed, why, advice);
            }
        }
    }
}
