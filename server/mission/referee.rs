//! The referee: watches the robot's true state through a trial and counts what the seed's
//! study counted (7.4): objects found, collisions with the environment, complete failures
//! (tipped past the robot's limits, or stuck), each failure putting the robot back at the
//! start with the clock running.

use super::{in_view, Condition, Mission, ObjectKind};
use crate::geom::{Pose, Twist};
use crate::physics::Contact;
use crate::robot::Limits;
use crate::terrain::Terrain;
use serde::Serialize;
use std::collections::VecDeque;
use std::sync::Arc;

/// An object counts as seen (and goes on the map) once in view within this (m): what an
/// operator makes out on the camera.
pub const SEEN_RANGE_M: f64 = 12.0;
/// A hull contact after this long without one (s) is a new collision.
pub const COLLISION_GAP_S: f64 = 1.0;
/// Stuck: over [`Mission::stuck_s`], told to go at least this far (m) ...
pub const STUCK_COMMANDED_M: f64 = 1.0;
/// ... and gone less than this share of it.
pub const STUCK_PROGRESS: f64 = 0.15;
/// ... measured this often (s).
pub const STUCK_STEP_S: f64 = 1.0;
/// A turn counts as this much going (m per rad): about the track's arc on the spot.
pub const TURN_M_PER_RAD: f64 = 0.2;

/// One object's state in a trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct ObjectState {
    pub kind: ObjectKind,
    pub x: f64,
    pub y: f64,
    /// It has been in the camera's view within [`SEEN_RANGE_M`].
    pub seen: bool,
    /// Mission time (s) it was found, if it was.
    pub found_s: Option<f64>,
}

/// What a failure was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum FailureKind {
    Tipover,
    Stuck,
}

/// Something the referee counted, at mission time `t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    Seen {
        t: f64,
        object: usize,
    },
    Found {
        t: f64,
        object: usize,
    },
    Collision {
        t: f64,
        with: Contact,
        x: f64,
        y: f64,
    },
    Failure {
        t: f64,
        kind: FailureKind,
        x: f64,
        y: f64,
    },
}

/// How a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum End {
    AllFound,
    TimeUp,
    /// Stopped before either (the operator, or the server shutting down).
    Aborted,
}

/// A trial as it stands (and, once `end` is set, its result).
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct TrialStatus {
    pub mission: String,
    pub condition: Condition,
    /// Mission time (s) since the trial began.
    pub t: f64,
    pub time_limit_s: f64,
    pub objects: Vec<ObjectState>,
    pub collisions: u32,
    pub failures: u32,
    pub end: Option<End>,
}

impl TrialStatus {
    pub fn found(&self) -> usize {
        self.objects.iter().filter(|o| o.found_s.is_some()).count()
    }
}

/// What the caller must do after an observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Call {
    Continue,
    /// A failure: put the robot back at the mission's start (the clock runs on).
    Reset,
    /// The trial is over.
    Over,
}

pub struct Referee {
    mission: Mission,
    terrain: Arc<Terrain>,
    limits: Limits,
    status: TrialStatus,
    events: Vec<Event>,
    /// Since when each object has been in view within the find range.
    view_since: Vec<Option<f64>>,
    last_touch: Option<f64>,
    /// (t, x, y, yaw, told to go, gone) a second apart over the stuck window (m).
    window: VecDeque<(f64, f64, f64, f64, f64, f64)>,
    /// Told to go since the window's last entry (m), and when the referee last looked.
    told: f64,
    last_look: Option<f64>,
}

impl Referee {
    pub fn new(
        mission: Mission,
        terrain: Arc<Terrain>,
        limits: Limits,
        condition: Condition,
    ) -> Referee {
        let objects = mission
            .objects
            .iter()
            .map(|o| ObjectState {
                kind: o.kind,
                x: o.x,
                y: o.y,
                seen: false,
                found_s: None,
            })
            .collect::<Vec<_>>();
        Referee {
            view_since: vec![None; objects.len()],
            status: TrialStatus {
                mission: mission.name.clone(),
                condition,
                t: 0.0,
                time_limit_s: mission.time_limit_s,
                objects,
                collisions: 0,
                failures: 0,
                end: None,
            },
            mission,
            terrain,
            limits,
            events: Vec::new(),
            last_touch: None,
            window: VecDeque::new(),
            told: 0.0,
            last_look: None,
        }
    }

    pub fn status(&self) -> &TrialStatus {
        &self.status
    }

    pub fn mission(&self) -> &Mission {
        &self.mission
    }

    /// Everything counted so far, in order.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// Ends the trial early.
    pub fn abort(&mut self) {
        if self.status.end.is_none() {
            self.status.end = Some(End::Aborted);
        }
    }

    /// One look at the robot's true state at mission time `t`: `pose`, what its hull
    /// touches, and the command it is under.
    pub fn observe(&mut self, t: f64, pose: &Pose, hull: Option<Contact>, cmd: Twist) -> Call {
        if self.status.end.is_some() {
            return Call::Over;
        }
        self.status.t = t;
        let (x, y) = (pose.x, pose.y);
        for (i, o) in self.mission.objects.iter().enumerate() {
            let state = &mut self.status.objects[i];
            if state.found_s.is_some() {
                continue;
            }
            let range = SEEN_RANGE_M.max(self.mission.find_range_m);
            if !in_view(&self.terrain, pose, o, range) {
                self.view_since[i] = None;
                continue;
            }
            if !state.seen {
                state.seen = true;
                self.events.push(Event::Seen { t, object: i });
            }
            if (o.x - x).hypot(o.y - y) > self.mission.find_range_m {
                self.view_since[i] = None;
                continue;
            }
            let since = *self.view_since[i].get_or_insert(t);
            if t - since >= self.mission.find_hold_s - 1e-9 {
                state.found_s = Some(t);
                self.events.push(Event::Found { t, object: i });
            }
        }
        if let Some(with @ (Contact::Ground | Contact::Obstacle)) = hull {
            if self.last_touch.is_none_or(|at| t - at >= COLLISION_GAP_S) {
                self.status.collisions += 1;
                self.events.push(Event::Collision { t, with, x, y });
            }
            self.last_touch = Some(t);
        }
        let tipped = pose.roll.abs() > self.limits.max_roll_rad
            || pose.pitch.abs() > self.limits.max_pitch_rad;
        let failure = if tipped {
            Some(FailureKind::Tipover)
        } else if self.stuck(t, pose, cmd) {
            Some(FailureKind::Stuck)
        } else {
            None
        };
        if self.status.found() == self.status.objects.len() {
            self.status.end = Some(End::AllFound);
            return Call::Over;
        }
        if t >= self.mission.time_limit_s {
            self.status.end = Some(End::TimeUp);
            return Call::Over;
        }
        match failure {
            Some(kind) => {
                self.status.failures += 1;
                self.events.push(Event::Failure { t, kind, x, y });
                self.window.clear();
                self.told = 0.0;
                self.last_touch = None;
                self.view_since.iter_mut().for_each(|v| *v = None);
                Call::Reset
            }
            None => Call::Continue,
        }
    }

    /// Commanded to move through the last [`Mission::stuck_s`] and gone nowhere: what it
    /// drove and turned (a turn counted as [`TURN_M_PER_RAD`] m), measured a second at a
    /// time so that a robot shaking where it is wedged has not gone anywhere, less than
    /// [`STUCK_PROGRESS`] of what it was told, of at least [`STUCK_COMMANDED_M`].
    fn stuck(&mut self, t: f64, pose: &Pose, cmd: Twist) -> bool {
        let dt = self.last_look.map_or(0.0, |l| (t - l).clamp(0.0, 1.0));
        self.last_look = Some(t);
        self.told += (cmd.v.abs() + TURN_M_PER_RAD * cmd.w.abs()) * dt;
        if self
            .window
            .back()
            .is_some_and(|w| t - w.0 < STUCK_STEP_S - 1e-6)
        {
            return false;
        }
        let did = self.window.back().map_or(0.0, |w| {
            (pose.x - w.1).hypot(pose.y - w.2)
                + TURN_M_PER_RAD * crate::geom::wrap_angle(pose.yaw - w.3).abs()
        });
        self.window
            .push_back((t, pose.x, pose.y, pose.yaw, self.told, did));
        self.told = 0.0;
        let span = self.mission.stuck_s;
        while self.window.front().is_some_and(|w| t - w.0 > span + 1e-6) {
            self.window.pop_front();
        }
        let Some(first) = self.window.front() else {
            return false;
        };
        if t - first.0 < span - STUCK_STEP_S / 2.0 {
            return false;
        }
        let asked: f64 = self.window.iter().skip(1).map(|w| w.4).sum();
        let did: f64 = self.window.iter().skip(1).map(|w| w.5).sum();
        asked >= STUCK_COMMANDED_M && did < STUCK_PROGRESS * asked
    }
}
