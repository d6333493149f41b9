//! The predictor's errors on a recorded drive: start points along the drive, each rolled
//! out under the commands that were really given, compared with where the robot then was.
//!
//! A drive's poses are noisy (1 cm and 1 degree is typical), so the state a rollout starts
//! from and the poses it is compared with are smoothed: a straight line fitted through the
//! samples within [`SMOOTH_S`] of each one gives its position, heading and velocity.

use crate::classify::data::Drive;
use crate::geom::{wrap_angle, Pose, Twist};
use crate::predict::{Predictor, StartState};
use crate::robot::RobotDescription;
use crate::terrain::Terrain;
use serde::Serialize;

/// Half-width of the smoothing window (s).
pub const SMOOTH_S: f64 = 0.15;

/// Motor history a rollout replays to know its tracks' speeds at the start (s): five of the
/// slowest time constants calibration lets a robot have.
pub const HISTORY_S: f64 = 2.5;

/// A gap between samples longer than this (s) breaks a drive: no rollout spans it.
pub const MAX_GAP_S: f64 = 0.25;

/// Which part of the data a rollout belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// Fitted on.
    Fit,
    /// The last quarter of a fitted drive, kept out of the fit.
    HeldOut,
    /// A drive kept out of the fit entirely (`--held-out`).
    Check,
}

/// One start point of a drive.
#[derive(Debug, Clone)]
pub struct Rollout {
    /// Index of the drive's terrain in the problem's terrains.
    pub terrain: usize,
    /// Index of the drive.
    pub drive: usize,
    /// Drive time of the start (s).
    pub t0: f64,
    pub part: Part,
    /// Rollouts of one drive that overlap in time share a cluster: their errors are not
    /// independent (the uncertainty of the fit counts clusters, not rollouts).
    pub cluster: usize,
    /// Smoothed start pose and measured motion.
    pub pose: Pose,
    pub twist: Twist,
    /// Commands before the start `(t < 0, cmd)`, oldest first, and from it `(t >= 0, cmd)`.
    pub history: Vec<(f64, Twist)>,
    pub commands: Vec<(f64, Twist)>,
    /// Smoothed `[x, y, yaw]` at each horizon.
    pub targets: Vec<[f64; 3]>,
    /// The material under the start.
    pub material: String,
}

/// Position and heading error of one rollout at each horizon.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutError {
    /// `[dx, dy, dyaw]` (predicted minus measured) per horizon.
    pub at: Vec<[f64; 3]>,
}

impl RolloutError {
    pub fn position_m(&self, h: usize) -> f64 {
        self.at[h][0].hypot(self.at[h][1])
    }
}

/// Smoothed state at each sample of a drive: `(x, y, unwrapped yaw, vx, vy, w)`.
fn smooth(drive: &Drive) -> Vec<[f64; 6]> {
    let s = &drive.samples;
    let mut yaw = Vec::with_capacity(s.len());
    for (k, p) in s.iter().enumerate() {
        yaw.push(match k {
            0 => p.theta,
            _ => yaw[k - 1] + wrap_angle(p.theta - s[k - 1].theta),
        });
    }
    let (mut lo, mut hi) = (0usize, 0usize);
    let mut out = Vec::with_capacity(s.len());
    for (i, c) in s.iter().enumerate() {
        while s[lo].t < c.t - SMOOTH_S {
            lo += 1;
        }
        while hi + 1 < s.len() && s[hi + 1].t <= c.t + SMOOTH_S {
            hi += 1;
        }
        // Least-squares line through (t - t_i, value) for x, y and yaw.
        let n = (hi - lo + 1) as f64;
        let (mut st, mut stt) = (0.0, 0.0);
        let mut sv = [0.0; 3];
        let mut stv = [0.0; 3];
        for j in lo..=hi {
            let dt = s[j].t - c.t;
            let v = [s[j].x, s[j].y, yaw[j] - yaw[i]];
            st += dt;
            stt += dt * dt;
            for k in 0..3 {
                sv[k] += v[k];
                stv[k] += dt * v[k];
            }
        }
        let det = n * stt - st * st;
        let mut r = [0.0; 6];
        for k in 0..3 {
            let (a, b) = if det.abs() > 1e-12 {
                (
                    (stt * sv[k] - st * stv[k]) / det,
                    (n * stv[k] - st * sv[k]) / det,
                )
            } else {
                (sv[k] / n, 0.0)
            };
            r[k] = a;
            r[k + 3] = b;
        }
        r[2] += yaw[i];
        out.push(r);
    }
    out
}

/// Linear interpolation of the smoothed state at drive time `t` (inside the drive).
fn at_time(drive: &Drive, smooth: &[[f64; 6]], t: f64) -> [f64; 6] {
    let s = &drive.samples;
    let k = s.partition_point(|p| p.t <= t).clamp(1, s.len() - 1);
    let (a, b) = (&s[k - 1], &s[k]);
    let f = ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0);
    let mut r = [0.0; 6];
    for (i, v) in r.iter_mut().enumerate() {
        *v = smooth[k - 1][i] + (smooth[k][i] - smooth[k - 1][i]) * f;
    }
    r
}

/// How rollouts are laid along drives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    /// Horizons at which errors are measured (s), ascending.
    pub horizons: [f64; 3],
    /// Spacing of start points (s).
    pub every_s: f64,
    /// Share of each fitted drive, at its end, kept out of the fit.
    pub held_out: f64,
}

impl Default for Layout {
    fn default() -> Self {
        Self {
            horizons: [1.0, 2.0, 3.0],
            every_s: 1.0,
            held_out: 0.25,
        }
    }
}

/// Which drive [`rollouts`] lays rollouts along, as the rollouts tell it: the drive's and
/// its terrain's indices, whether the whole drive is kept out of the fit, and the drive's
/// first cluster.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Tags {
    /// Index of the drive.
    pub drive: usize,
    /// Index of the drive's terrain in the problem's terrains.
    pub terrain: usize,
    /// The whole drive is kept out of the fit: every rollout is a check.
    pub check: bool,
    /// The cluster of the drive's first rollouts (the drives before it have those below).
    pub first_cluster: usize,
}

/// Start points along `drive` (on `terrain`), tagged with `tags`. Starts where the robot
/// stands still under a stop all the way are skipped (they say nothing about the robot and
/// flatter the figures).
pub fn rollouts(drive: &Drive, terrain: &Terrain, layout: &Layout, tags: &Tags) -> Vec<Rollout> {
    let Tags {
        drive: drive_index,
        terrain: terrain_index,
        check,
        first_cluster,
    } = *tags;
    let s = &drive.samples;
    if s.len() < 3 {
        return Vec::new();
    }
    let sm = smooth(drive);
    let h_max = layout.horizons[layout.horizons.len() - 1];
    let (t_first, t_last) = (s[0].t, s[s.len() - 1].t);
    let split = t_last - layout.held_out * (t_last - t_first);
    let mut out = Vec::new();
    let mut t0 = t_first + 0.5;
    while t0 + h_max <= t_last {
        let start = t0;
        t0 += layout.every_s;
        let i0 = s.partition_point(|p| p.t < start);
        let t_start = s[i0].t;
        if t_start + h_max > t_last {
            break;
        }
        let span = s.partition_point(|p| p.t <= t_start + h_max);
        let from = s.partition_point(|p| p.t < t_start - HISTORY_S);
        // The samples either side of the window too: a gap at its edge leaves its start or
        // its end unmeasured.
        if s[from.saturating_sub(1)..(span + 1).min(s.len())]
            .windows(2)
            .any(|w| w[1].t - w[0].t > MAX_GAP_S)
        {
            continue;
        }
        let part = match (check, t_start + h_max <= split, t_start >= split) {
            (true, _, _) => Part::Check,
            (false, true, _) => Part::Fit,
            (false, _, true) => Part::HeldOut,
            // Straddles the split: in neither part.
            _ => continue,
        };
        // A row's command was in force up to its time, from the row before (as the peer
        // robot, `simulate` and the telemetry record it).
        let cmd = |j: usize| Twist::new(s[j].v, s[j].omega);
        let schedule =
            (from.max(1)..span.min(s.len() - 1) + 1).map(|j| (s[j - 1].t - t_start, cmd(j)));
        let (history, commands): (Vec<_>, Vec<_>) = schedule.partition(|(t, _)| *t < 0.0);
        let c = &sm[i0];
        let twist = Twist::new(c[3] * c[2].cos() + c[4] * c[2].sin(), c[5]);
        let targets = layout
            .horizons
            .iter()
            .map(|&h| {
                let p = at_time(drive, &sm, t_start + h);
                [p[0], p[1], p[2]]
            })
            .collect::<Vec<[f64; 3]>>();
        // Standing still under a stop (as far as the noise tells).
        let idle = commands
            .iter()
            .chain(history.iter().filter(|(t, _)| *t > -0.5))
            .all(|(_, c)| c.v == 0.0 && c.w == 0.0);
        let end = targets[targets.len() - 1];
        if idle
            && (end[0] - c[0]).hypot(end[1] - c[1]) < 0.03
            && wrap_angle(end[2] - c[2]).abs() < 0.05
        {
            continue;
        }
        out.push(Rollout {
            terrain: terrain_index,
            drive: drive_index,
            t0: t_start,
            part,
            cluster: first_cluster + ((t_start - t_first) / h_max) as usize,
            pose: Pose {
                x: c[0],
                y: c[1],
                yaw: wrap_angle(c[2]),
                ..Pose::default()
            },
            twist,
            history,
            commands,
            targets,
            material: terrain.material_at(c[0], c[1]).to_string(),
        });
    }
    out
}

/// The tracks' speeds at a rollout's start: the robot's motor loops (a first-order lag
/// toward Eq. 5.3's speeds, saturated) run through the commands before it, from rest at
/// the speeds of the oldest.
pub fn track_speeds_at_start(robot: &RobotDescription, history: &[(f64, Twist)]) -> [f64; 2] {
    let vmax = robot.tracks.max_speed_mps;
    let target = |c: Twist| {
        let c = robot.limits.clamp(c).unwrap_or(Twist::ZERO);
        robot
            .track_speeds(robot.track_rates(c))
            .map(|s| s.clamp(-vmax, vmax))
    };
    let Some(&(_, first)) = history.first() else {
        return [0.0; 2];
    };
    let mut s = target(first);
    let tau = robot.tracks.response_time_s;
    for (k, &(t, c)) in history.iter().enumerate() {
        let end = history.get(k + 1).map_or(0.0, |n| n.0);
        let f = 1.0 - (-(end - t).max(0.0) / tau).exp();
        let goal = target(c);
        for i in 0..2 {
            s[i] += (goal[i] - s[i]) * f;
        }
    }
    s
}

/// Rolls `r` out on `predictor` (built for `r`'s terrain) and compares it with the drive.
pub fn error_of(predictor: &Predictor, r: &Rollout, horizons: &[f64]) -> Option<RolloutError> {
    let start = StartState {
        pose: r.pose,
        twist: r.twist,
        track_mps: track_speeds_at_start(predictor.robot(), &r.history),
    };
    let poses = predictor.follow(&start, &r.commands, horizons).ok()?;
    Some(RolloutError {
        at: poses
            .iter()
            .zip(&r.targets)
            .map(|(p, t)| [p.x - t[0], p.y - t[1], wrap_angle(p.yaw - t[2])])
            .collect(),
    })
}

/// The `q` quantile (0..1) of `values` (nearest rank; NaN for none).
pub fn quantile(values: &mut [f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    let k = ((q * values.len() as f64).ceil() as usize).clamp(1, values.len()) - 1;
    values[k]
}

/// Median and 95th percentile of the position error at each horizon, and the median
/// heading error: how far predictions land from where the robot went.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct ErrorStats {
    /// Rollouts (predictions) counted.
    pub n: usize,
    pub median_1s_m: f64,
    pub p95_1s_m: f64,
    pub median_2s_m: f64,
    pub p95_2s_m: f64,
    pub median_3s_m: f64,
    pub p95_3s_m: f64,
    pub median_3s_heading_rad: f64,
}

impl ErrorStats {
    /// Over `errors` at the three horizons of a [`Layout`].
    pub fn of<'a>(errors: impl IntoIterator<Item = &'a RolloutError>) -> ErrorStats {
        let mut pos: [Vec<f64>; 3] = Default::default();
        let mut heading = Vec::new();
        for e in errors {
            for (h, p) in pos.iter_mut().enumerate() {
                if let Some(d) = e.at.get(h) {
                    p.push(d[0].hypot(d[1]));
                }
            }
            if let Some(d) = e.at.get(2) {
                heading.push(d[2].abs());
            }
        }
        let n = pos[0].len();
        let [p1, p2, p3] = &mut pos;
        ErrorStats {
            n,
            median_1s_m: quantile(p1, 0.5),
            p95_1s_m: quantile(p1, 0.95),
            median_2s_m: quantile(p2, 0.5),
            p95_2s_m: quantile(p2, 0.95),
            median_3s_m: quantile(p3, 0.5),
            p95_3s_m: quantile(p3, 0.95),
            median_3s_heading_rad: quantile(&mut heading, 0.5),
        }
    }
}
