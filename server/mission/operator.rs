//! The scripted operator of headless study runs: a model of a person driving from the
//! dashboard, seeing only what they would see.
//!
//! - **What it sees**: the robot's measured pose on the map; the objects the camera has
//!   shown (the referee's `seen`, which also puts them on the map); the obstacles and the
//!   ground steeper than [`STEEP`] (a ditch's walls, as the relief map shows them) the
//!   camera has had in view; and, when its condition warns, the alert and where the
//!   predicted path ends in failure. It reads no gentler slopes: like the seed's
//!   operators, it finds rubble, a bank's foot or a ditch's rim by driving into it, unless
//!   warned.
//! - **How it drives**: to the nearest seen object it has not found, else to the nearest
//!   lookout it has not been near, along a grid route around what it knows (obstacles
//!   widened by a clearance it misjudges per trial, and the places it was warned of); at a
//!   pace of its [`Profile`] (cautious, typical, aggressive), steering with a wandering
//!   error, and acting on what it saw a reaction time ago (0.3 to 1.5 s, drawn per trial
//!   within the profile's range).
//! - **When warned** (an alert at or above [`WARN_LEVEL`], while it drives): of an obstacle,
//!   it gives obstacles more room and slows; of the belly scraping, it marks the place and
//!   creeps on unless the route finds a way round; of a tip-over, getting stuck or a hit
//!   within a second, it stops, backs off if the danger is ahead (never towards it), and
//!   routes around the place. Backing off, it stops when the path behind turns red. When
//!   the display shows a safe way on (the ghost path of the suggestion, a command that
//!   keeps moving), it steers along that instead, as the seed's operators learnt to, and
//!   plans its way to the goal again round the place.
//! - **When it notices the robot going nowhere** for a few seconds, it backs off too.
//!
//! Its numbers are no substitute for people: they are a regression test for the assist.

use super::referee::ObjectState;
use crate::geom::{wrap_angle, Pose, Twist};
use crate::terrain::{BoxObstacle, Terrain};
use rand::{rngs::StdRng, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};
use std::sync::Arc;

mod profile;
pub use profile::{Profile, Traits};

/// Alerts at or above this make the operator back off.
pub const WARN_LEVEL: f64 = 0.4;
/// The route grid's cell (m).
const CELL_M: f64 = 0.5;
/// A lookout counts as visited within this (m).
const LOOKOUT_REACH_M: f64 = 2.5;
/// A place warned of is kept this far away (m).
const HAZARD_M: f64 = 1.8;
/// It steers for the route's first point this far away (m).
const LOOKAHEAD_M: f64 = 0.8;
/// The share of the robot's top turn rate it uses: a person does not spin at full stick.
const TURN_SHARE: f64 = 0.7;
/// Ground steeper than this (rise over run, about 31 degrees) it sees for what it is on the
/// map's relief once the robot has had it in view: a ditch's walls, a bank's steepest part.
const STEEP: f64 = 0.6;
/// Warnings widen its clearance up to this (m).
const MAX_MARGIN_M: f64 = 0.3;
/// It gives a goal it comes no nearer to for this long (s) ...
const GIVE_UP_S: f64 = 30.0;
/// ... a rest of this long (s).
const REST_S: f64 = 60.0;

/// What the operator has to go on at one moment.
#[derive(Debug, Clone)]
pub struct Sight {
    pub t: f64,
    /// The measured pose, as the map shows it.
    pub pose: Pose,
    /// The mission's objects as the dashboard shows them (seen ones on the map).
    pub objects: Vec<ObjectState>,
    /// The alert's level and where the predicted failure is, in a condition that warns.
    pub warning: Option<Warning>,
}

/// An alert as the dashboard shows it: how urgent, what, how soon, and where the red path
/// ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Warning {
    pub level: f64,
    /// What the alert says the robot will do.
    pub kind: Hazard,
    pub time_to_failure_s: Option<f64>,
    pub at: Option<[f64; 2]>,
    /// The ghost path's command: the closest one to the held command that the predictor
    /// passes, when the held one fails.
    pub suggestion: Option<Twist>,
}

/// What an alert warns of, as an operator reads it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hazard {
    /// Hitting (or passing too near) an obstacle it can see.
    Obstacle,
    /// The belly or a track's frame scraping the ground: rough going, not the end of it.
    Scrape,
    /// Tipping over, getting stuck, leaving the map.
    Failure,
}

/// What the operator is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Act {
    Drive,
    /// Backing off until `until`.
    Back {
        until: f64,
    },
}

pub struct ScriptedOperator {
    terrain: Arc<Terrain>,
    traits: Traits,
    half_width_m: f64,
    max_w: f64,
    rng: StdRng,
    steer_noise: f64,
    seen: VecDeque<Sight>,
    known: Vec<bool>,
    /// Route cells whose ground is steeper than [`STEEP`], and whether it has seen them.
    steep: Vec<bool>,
    steep_known: Vec<bool>,
    hazards: Vec<[f64; 2]>,
    lookouts: Vec<[f64; 2]>,
    visited: Vec<bool>,
    route: Vec<[f64; 2]>,
    route_to: Option<[f64; 2]>,
    routed_at: f64,
    act: Act,
    /// Where the robot was a few seconds ago (to notice it going nowhere).
    progress: (f64, [f64; 2]),
    last_t: f64,
    /// Its last command drove (rather than turned on the spot or stood).
    driving: bool,
    /// The clearance it leaves now (m): the trait's, widened by warnings.
    margin_m: f64,
    /// It drives slowly until then (s).
    slow_until: f64,
    /// The goal it is after, since when, and the nearest it has come (m).
    pursuit: Option<([f64; 2], f64, f64)>,
    /// Goals it gave a rest, until when.
    resting: Vec<([f64; 2], f64)>,
}

impl ScriptedOperator {
    pub fn new(
        terrain: Arc<Terrain>,
        robot: &crate::robot::RobotDescription,
        lookouts: &[[f64; 2]],
        traits: Traits,
        seed: u64,
    ) -> ScriptedOperator {
        let lookouts = if lookouts.is_empty() {
            grid_lookouts(&terrain)
        } else {
            lookouts.to_vec()
        };
        let grid = Grid::of(&terrain);
        let steep: Vec<bool> = (0..grid.nx * grid.ny)
            .map(|k| {
                let c = grid.centre(k % grid.nx, k / grid.nx);
                steepness(&terrain, c) > STEEP
            })
            .collect();
        ScriptedOperator {
            known: vec![false; terrain.obstacles.len()],
            steep_known: vec![false; steep.len()],
            steep,
            visited: vec![false; lookouts.len()],
            lookouts,
            terrain,
            traits,
            half_width_m: robot.chassis.width_m / 2.0,
            max_w: robot.limits.max_angular_rps,
            rng: StdRng::seed_from_u64(seed),
            steer_noise: 0.0,
            seen: VecDeque::new(),
            hazards: Vec::new(),
            route: Vec::new(),
            route_to: None,
            routed_at: f64::NEG_INFINITY,
            act: Act::Drive,
            progress: (0.0, [f64::NAN; 2]),
            last_t: 0.0,
            driving: false,
            margin_m: traits.margin_m,
            slow_until: f64::NEG_INFINITY,
            pursuit: None,
            resting: Vec::new(),
        }
    }

    pub fn traits(&self) -> Traits {
        self.traits
    }

    /// Places it was warned of (m).
    pub fn hazards(&self) -> &[[f64; 2]] {
        &self.hazards
    }

    /// The robot is back at the start after a failure: the operator starts over from what
    /// it knows.
    pub fn reset(&mut self, t: f64) {
        // It saw where it failed: it keeps away from there from now on.
        if let Some(s) = self.seen.back() {
            let at = [s.pose.x, s.pose.y];
            self.mark(at);
        }
        self.seen.clear();
        self.route.clear();
        self.route_to = None;
        self.act = Act::Drive;
        self.progress = (t, [f64::NAN; 2]);
    }

    /// The command at `sight.t`, acting on what it saw a reaction time before.
    pub fn decide(&mut self, sight: Sight) -> Twist {
        let now = sight.t;
        let dt = (now - self.last_t).clamp(0.0, 1.0);
        self.last_t = now;
        let Some(s) = self.perceive(sight) else {
            return Twist::ZERO;
        };
        let here = [s.pose.x, s.pose.y];
        self.learn(&s.pose);
        for (k, l) in self.lookouts.iter().enumerate() {
            if (l[0] - here[0]).hypot(l[1] - here[1]) < LOOKOUT_REACH_M {
                self.visited[k] = true;
            }
        }
        if let Some(t) = self.backing(now, &s, here) {
            return t;
        }
        if let Some(t) = self.heed(now, &s, here) {
            return t;
        }
        if let Some(t) = self.unstick(now, &s, here) {
            return t;
        }
        let Some(goal) = self.goal(&s, here, now) else {
            return Twist::ZERO;
        };
        if !self.pursue(goal, here, now) {
            return Twist::ZERO;
        }
        if self.route_to != Some(goal) || now - self.routed_at > 1.0 || self.route.is_empty() {
            self.route = self.plan(here, goal);
            self.route_to = Some(goal);
            self.routed_at = now;
        }
        self.steer(&s, goal, here, now, dt)
    }

    /// Takes in `sight`; what it perceives now is what it saw a reaction time before
    /// (`None` until then).
    fn perceive(&mut self, sight: Sight) -> Option<Sight> {
        let now = sight.t;
        self.seen.push_back(sight);
        while self.seen.len() > 1 && self.seen[1].t <= now - self.traits.reaction_s {
            self.seen.pop_front();
        }
        let s = self.seen.front().cloned()?;
        // Nothing perceived yet.
        (s.t <= now - self.traits.reaction_s).then_some(s)
    }

    /// While it backs off: the command, until the time is up or the red path says it is
    /// backing into something; then it drives again.
    fn backing(&mut self, now: f64, s: &Sight, here: [f64; 2]) -> Option<Twist> {
        let Act::Back { until } = self.act else {
            return None;
        };
        // Backing off blind, it stops when the red path says it is backing into
        // something.
        let warned = s.warning.is_some_and(|w| w.level >= WARN_LEVEL) && now > until - 0.7;
        if now < until && !warned {
            return Some(Twist { v: -0.3, w: 0.0 });
        }
        self.act = Act::Drive;
        self.driving = false;
        self.progress = (now, here);
        None
    }

    /// A warning, acted on while it drives: more room, a way round, or backing off (the
    /// command then).
    fn heed(&mut self, now: f64, s: &Sight, here: [f64; 2]) -> Option<Twist> {
        let w = s.warning?;
        // A warning while it turns on the spot it sees the robot answer on the camera
        // (turning slowly is not being stuck): it acts on warnings while it drives.
        if w.level < WARN_LEVEL || !self.driving {
            return None;
        }
        let ahead = [
            here[0] + 1.0 * s.pose.yaw.cos(),
            here[1] + 1.0 * s.pose.yaw.sin(),
        ];
        let imminent = w.time_to_failure_s.is_some_and(|t| t < 1.0);
        // The ghost path keeps it moving: it steers along the safe suggestion, and plans
        // its way to the goal again round what it was warned of.
        if let Some(safe) = w.suggestion.filter(|c| c.v > 0.1) {
            if w.kind == Hazard::Obstacle {
                self.margin_m = (self.margin_m + 0.1).min(MAX_MARGIN_M);
            } else {
                self.mark(w.at.unwrap_or(ahead));
            }
            self.route.clear();
            self.driving = true;
            return Some(Twist {
                v: safe.v.min(self.traits.speed_mps),
                w: safe.w,
            });
        }
        if w.kind == Hazard::Obstacle && !imminent {
            // Too close to what it can see: it gives obstacles more room from now
            // on, and slows down for a moment.
            self.margin_m = (self.margin_m + 0.1).min(MAX_MARGIN_M);
            self.slow_until = now + 2.0;
            self.route.clear();
            None
        } else if w.kind == Hazard::Scrape {
            // Rough going: it looks for a way round, and creeps on if there is none.
            self.mark(w.at.unwrap_or(ahead));
            self.slow_until = now + 2.0;
            None
        } else {
            // What the camera does not show (a ditch, a bank too steep), or a hit
            // about to happen: it backs off and keeps away from there.
            Some(self.back_off(now, &s.pose, w.at.unwrap_or(ahead)))
        }
    }

    /// Going nowhere for 3 s while driving: it backs off (the command), and keeps away from
    /// here.
    fn unstick(&mut self, now: f64, s: &Sight, here: [f64; 2]) -> Option<Twist> {
        let moved = (here[0] - self.progress.1[0]).hypot(here[1] - self.progress.1[1]);
        if self.progress.1[0].is_nan() || moved > 0.4 {
            self.progress = (now, here);
        } else if now - self.progress.0 > 3.0 {
            let ahead = [
                here[0] + 0.6 * s.pose.yaw.cos(),
                here[1] + 0.6 * s.pose.yaw.sin(),
            ];
            return Some(self.back_off(now, &s.pose, ahead));
        }
        None
    }

    /// Whether it keeps after `goal`: no nearer for a while, it gives that goal a rest
    /// and tries another.
    fn pursue(&mut self, goal: [f64; 2], here: [f64; 2], now: f64) -> bool {
        let d = (goal[0] - here[0]).hypot(goal[1] - here[1]);
        match &mut self.pursuit {
            Some((g, since, best)) if *g == goal => {
                if d < *best - 1.0 {
                    (*since, *best) = (now, d);
                } else if now - *since > GIVE_UP_S {
                    self.resting.push((goal, now + REST_S));
                    self.pursuit = None;
                    self.route.clear();
                    return false;
                }
            }
            _ => self.pursuit = Some((goal, now, d)),
        }
        true
    }

    /// The command along the route to `goal` (facing an object once near it, until it
    /// counts as found) at `now`, with the steering error's wander over `dt`.
    fn steer(&mut self, s: &Sight, goal: [f64; 2], here: [f64; 2], now: f64, dt: f64) -> Twist {
        let target_is_object = s
            .objects
            .iter()
            .any(|o| o.seen && o.found_s.is_none() && [o.x, o.y] == goal);
        let to_goal = (goal[0] - here[0]).hypot(goal[1] - here[1]);
        let aim = if target_is_object && to_goal < 2.0 {
            goal
        } else {
            self.lookahead(here)
        };
        let err = wrap_angle((aim[1] - here[1]).atan2(aim[0] - here[0]) - s.pose.yaw);
        // The steering error wanders (an Ornstein-Uhlenbeck process of 1 s).
        let n: f64 = Normal::new(0.0, 1.0)
            .map(|d| d.sample(&mut self.rng))
            .unwrap_or(0.0);
        self.steer_noise += -self.steer_noise * dt + self.traits.steer_sd * (2.0 * dt).sqrt() * n;
        let w = (1.5 * err + self.steer_noise).clamp(-self.max_w, self.max_w) * TURN_SHARE;
        let v = if target_is_object && to_goal < 2.0 {
            0.0
        } else if err.abs() < 1.0 {
            let slow = if now < self.slow_until { 0.6 } else { 1.0 };
            slow * self.traits.speed_mps * err.cos().powi(2)
        } else {
            0.0
        };
        self.driving = v > 0.1;
        Twist { v, w }
    }

    /// It stops, marks `at` as a place to keep away from, and backs off if that is ahead
    /// of the robot (backing towards it would only make it worse).
    fn back_off(&mut self, now: f64, pose: &Pose, at: [f64; 2]) -> Twist {
        self.mark(at);
        self.driving = false;
        let (dx, dy) = (at[0] - pose.x, at[1] - pose.y);
        let ahead = dx.hypot(dy) > 0.3 && dx * pose.yaw.cos() + dy * pose.yaw.sin() > 0.0;
        if ahead {
            self.act = Act::Back { until: now + 1.2 };
        }
        Twist::ZERO
    }

    /// A place to keep away from.
    fn mark(&mut self, at: [f64; 2]) {
        if !self
            .hazards
            .iter()
            .any(|h| (h[0] - at[0]).hypot(h[1] - at[1]) < 0.5)
        {
            self.hazards.push(at);
        }
        self.route.clear();
    }

    /// Obstacles and steep ground the camera has had in view are known from then on.
    fn learn(&mut self, pose: &Pose) {
        let grid = Grid::of(&self.terrain);
        let in_sight = |x: f64, y: f64| {
            let (dx, dy) = (x - pose.x, y - pose.y);
            let d = dx.hypot(dy);
            let bearing = wrap_angle(dy.atan2(dx) - pose.yaw).abs();
            d < 2.0 || (d < super::referee::SEEN_RANGE_M && bearing < super::CAMERA_HFOV_RAD)
        };
        for k in 0..self.steep.len() {
            if self.steep[k] && !self.steep_known[k] {
                let c = grid.centre(k % grid.nx, k / grid.nx);
                self.steep_known[k] = in_sight(c[0], c[1]);
            }
        }
        for (k, b) in self.terrain.obstacles.iter().enumerate() {
            if self.known[k] {
                continue;
            }
            let (cx, cy) = b.closest_point(pose.x, pose.y);
            self.known[k] = in_sight(cx, cy);
        }
    }

    /// The nearest seen object not found yet, else the nearest lookout not visited.
    fn goal(&mut self, s: &Sight, here: [f64; 2], now: f64) -> Option<[f64; 2]> {
        self.resting.retain(|(_, until)| *until > now);
        let resting = |p: &[f64; 2]| self.resting.iter().any(|(g, _)| g == p);
        let dist = |p: &[f64; 2]| (p[0] - here[0]).hypot(p[1] - here[1]);
        let object = s
            .objects
            .iter()
            .filter(|o| o.seen && o.found_s.is_none() && !resting(&[o.x, o.y]))
            .map(|o| [o.x, o.y])
            .min_by(|a, b| dist(a).total_cmp(&dist(b)));
        if object.is_some() {
            return object;
        }
        // A lookout it has not been to, away from what it was warned of; else one near
        // that (the route keeps its distance); else, everything searched and something
        // still missing, it searches again, beyond where it is now: a person does not
        // stand still while an object is still to be found.
        let found = self
            .lookout(here, now, false)
            .or_else(|| self.lookout(here, now, true));
        if found.is_some() || s.objects.iter().all(|o| o.found_s.is_some()) {
            return found;
        }
        for (l, v) in self.lookouts.iter().zip(self.visited.iter_mut()) {
            *v = dist(l) < 2.0 * LOOKOUT_REACH_M;
        }
        self.lookout(here, now, true)
    }

    /// The nearest lookout not visited nor resting (nor near a hazard, unless
    /// `near_hazards`).
    fn lookout(&self, here: [f64; 2], now: f64, near_hazards: bool) -> Option<[f64; 2]> {
        let dist = |p: &[f64; 2]| (p[0] - here[0]).hypot(p[1] - here[1]);
        self.lookouts
            .iter()
            .zip(&self.visited)
            .filter(|(l, v)| {
                !**v && (near_hazards || !self.hazardous(**l))
                    && !self
                        .resting
                        .iter()
                        .any(|(g, until)| g == *l && *until > now)
            })
            .map(|(l, _)| *l)
            .min_by(|a, b| dist(a).total_cmp(&dist(b)))
    }

    fn hazardous(&self, p: [f64; 2]) -> bool {
        self.hazards
            .iter()
            .any(|h| (h[0] - p[0]).hypot(h[1] - p[1]) < HAZARD_M)
    }

    /// The first route point [`LOOKAHEAD_M`] away, or the route's end.
    fn lookahead(&mut self, here: [f64; 2]) -> [f64; 2] {
        while self.route.len() > 1
            && (self.route[0][0] - here[0]).hypot(self.route[0][1] - here[1]) < LOOKAHEAD_M
        {
            self.route.remove(0);
        }
        self.route.first().copied().unwrap_or(here)
    }

    /// A* on the route grid around known obstacles (widened by the robot's half width and
    /// the operator's margin, or a hair when that leaves no way) and away from the places
    /// warned of; a straight line when boxed in.
    fn plan(&self, from: [f64; 2], to: [f64; 2]) -> Vec<[f64; 2]> {
        let clear = self.half_width_m + self.margin_m;
        let route = self.route_with(from, to, clear);
        if !route.is_empty() {
            return route;
        }
        let route = self.route_with(from, to, self.half_width_m + 0.05);
        if route.is_empty() {
            vec![to]
        } else {
            route
        }
    }

    fn route_with(&self, from: [f64; 2], to: [f64; 2], clear: f64) -> Vec<[f64; 2]> {
        let t = &self.terrain;
        let grid = Grid::of(t);
        let (nx, ny) = (grid.nx, grid.ny);
        let centre = |i: usize, j: usize| grid.centre(i, j);
        let cell = |p: [f64; 2]| grid.cell(p);
        let mut blocked = vec![false; nx * ny];
        // Near a place warned of, a cell costs as much as a detour of this many cells: the
        // route leaves it the shortest way and never goes back through.
        let mut toll = vec![0.0; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                let c = centre(i, j);
                if self.hazardous(c) {
                    toll[j * nx + i] = 25.0;
                }
                blocked[j * nx + i] = self.steep_known[j * nx + i]
                    || t.obstacles
                        .iter()
                        .zip(&self.known)
                        .any(|(b, k)| *k && near(b, c[0], c[1], clear));
            }
        }
        let (s, g) = (cell(from), cell(to));
        // Start and goal cells open: the robot is where it is, and the goal is why it goes.
        blocked[s.1 * nx + s.0] = false;
        blocked[g.1 * nx + g.0] = false;
        let h = |i: usize, j: usize| {
            let (dx, dy) = (i.abs_diff(g.0) as f64, j.abs_diff(g.1) as f64);
            dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy)
        };
        let mut cost = vec![f64::INFINITY; nx * ny];
        let mut came = vec![usize::MAX; nx * ny];
        let mut open = BinaryHeap::new();
        let key = |f: f64| Reverse((f * 1000.0) as u64);
        cost[s.1 * nx + s.0] = 0.0;
        open.push((key(h(s.0, s.1)), s.0, s.1));
        while let Some((_, i, j)) = open.pop() {
            if (i, j) == g {
                break;
            }
            let here = cost[j * nx + i];
            for (di, dj) in crate::geom::NEIGHBOURS_8 {
                let (ni, nj) = (i as i64 + di, j as i64 + dj);
                if ni < 0 || nj < 0 || ni >= nx as i64 || nj >= ny as i64 {
                    continue;
                }
                let (ni, nj) = (ni as usize, nj as usize);
                let k = nj * nx + ni;
                if blocked[k] {
                    continue;
                }
                // No cutting a blocked corner.
                if di != 0 && dj != 0 && (blocked[j * nx + ni] || blocked[nj * nx + i]) {
                    continue;
                }
                let step = if di != 0 && dj != 0 {
                    std::f64::consts::SQRT_2
                } else {
                    1.0
                };
                let c = here + step + toll[k];
                if c < cost[k] {
                    cost[k] = c;
                    came[k] = j * nx + i;
                    open.push((key(c + h(ni, nj)), ni, nj));
                }
            }
        }
        let gk = g.1 * nx + g.0;
        if !cost[gk].is_finite() {
            return Vec::new();
        }
        let mut path = vec![to];
        let mut k = came[gk];
        while k != usize::MAX && k != s.1 * nx + s.0 {
            path.push(centre(k % nx, k / nx));
            k = came[k];
        }
        path.reverse();
        path
    }
}

/// The route grid over the map.
struct Grid {
    origin: [f64; 2],
    nx: usize,
    ny: usize,
}

impl Grid {
    fn of(terrain: &Terrain) -> Grid {
        let [x0, y0, x1, y1] = terrain.bounds();
        Grid {
            origin: [x0, y0],
            nx: ((x1 - x0) / CELL_M).ceil() as usize,
            ny: ((y1 - y0) / CELL_M).ceil() as usize,
        }
    }

    fn centre(&self, i: usize, j: usize) -> [f64; 2] {
        [
            self.origin[0] + (i as f64 + 0.5) * CELL_M,
            self.origin[1] + (j as f64 + 0.5) * CELL_M,
        ]
    }

    fn cell(&self, p: [f64; 2]) -> (usize, usize) {
        let i = ((p[0] - self.origin[0]) / CELL_M)
            .floor()
            .clamp(0.0, self.nx as f64 - 1.0) as usize;
        let j = ((p[1] - self.origin[1]) / CELL_M)
            .floor()
            .clamp(0.0, self.ny as f64 - 1.0) as usize;
        (i, j)
    }
}

/// The steepest drop or rise from `c` to 0.35 m away in eight directions (rise over run):
/// a narrow ditch shows where a slope across the cell would not.
fn steepness(terrain: &Terrain, c: [f64; 2]) -> f64 {
    let r = 0.35;
    let h = terrain.height_at(c[0], c[1]);
    (0..8)
        .map(|k| {
            let a = k as f64 * std::f64::consts::FRAC_PI_4;
            (terrain.height_at(c[0] + r * a.cos(), c[1] + r * a.sin()) - h).abs() / r
        })
        .fold(0.0, f64::max)
}

/// Whether (x, y) is within `r` of the footprint of `b`.
fn near(b: &BoxObstacle, x: f64, y: f64, r: f64) -> bool {
    let (cx, cy) = b.closest_point(x, y);
    (cx - x).hypot(cy - y) < r
}

/// Lookouts every 7 m over the map, clear of obstacles.
fn grid_lookouts(terrain: &Terrain) -> Vec<[f64; 2]> {
    let [x0, y0, x1, y1] = terrain.bounds();
    let mut out = Vec::new();
    let step = 7.0;
    let mut y = y0 + 4.5;
    while y < y1 - 1.0 {
        let mut x = x0 + 4.5;
        while x < x1 - 1.0 {
            if !terrain.obstacles.iter().any(|b| near(b, x, y, 1.0)) {
                out.push([x, y]);
            }
            x += step;
        }
        y += step;
    }
    out
}
