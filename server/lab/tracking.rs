//! The seed's path-following experiment (5.4, Fig. 5.8): the simulated robot drives a
//! square of four waypoints with the go-to-goal controller, alone (PD) or with the ADRC
//! modification on top, and the run is scored by mean cross-track error, energy (Eq. 5.17)
//! and time.
//!
//! As on the seed's robot: the EKF runs at the positioning rate (50 Hz) on the encoders'
//! V and ω and the measured pose; the controller and the modification at 10 Hz on the
//! EKF's pose. Both controllers see the same EKF; only the modification differs. The
//! score uses the simulation's true pose.

use crate::control::follow::{FollowEvent, Follower, StuckParams};
use crate::control::GoToGoalParams;
use crate::estimate::{modify, AdrcParams, SlipEkf, SlipEkfParams};
use crate::geom::{PlanarPose, Twist};
use crate::robot::RobotDescription;
use crate::sim::{SimParams, SimRobot};
use crate::terrain::Terrain;
use serde::Serialize;
use std::sync::Arc;

/// The controller of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Controller {
    Pd,
    Adrc,
}

/// Tunables of a tracking run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingParams {
    /// Side of the square (m).
    pub side_m: f64,
    /// Control (and modification) rate (Hz). Default 10, the seed's.
    pub control_hz: f64,
    /// The low-level controller. Default: the go-to-goal defaults with Vmax 0.3 m/s and
    /// ω limited to 0.5 rad/s, half the robot's 1 rad/s: the correction needs room above
    /// what the controller asks (on asphalt the robot turns at under half the commanded
    /// rate), or it is clipped by the limits exactly when it matters, in the corners.
    pub controller: GoToGoalParams,
    pub ekf: SlipEkfParams,
    pub adrc: AdrcParams,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Give up after this long (s); 0 = `8 · perimeter / Vmax + 30`.
    pub timeout_s: f64,
}

impl Default for TrackingParams {
    fn default() -> Self {
        Self {
            side_m: 4.0,
            control_hz: 10.0,
            controller: GoToGoalParams {
                v_max_mps: 0.3,
                w_max_radps: 0.5,
                ..GoToGoalParams::default()
            },
            ekf: SlipEkfParams::default(),
            adrc: AdrcParams::default(),
            seed: 1,
            timeout_s: 0.0,
        }
    }
}

/// One run, as `tracksight eval-tracking` reports it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackingRun {
    pub controller: Controller,
    /// All four waypoints reached before the timeout.
    pub completed: bool,
    /// Mean cross-track error (m): distance to the segment between the previous and the
    /// next waypoint, averaged over control periods.
    pub mcte: f64,
    /// Eq. 5.17, `m V² + I ω²` from the encoders, integrated and averaged over the run (J).
    pub energy: f64,
    /// Time to complete the square, or until the timeout (s).
    pub time: f64,
    /// True path `[t, x, y]` every 0.2 s.
    pub path: Vec<[f64; 3]>,
    /// The square's corners, start first.
    pub square: Vec<[f64; 2]>,
    /// Estimated `[t, α1, α2, α3, β1, β2, β3]` every 0.5 s.
    pub estimates: Vec<[f64; 7]>,
}

/// Cross-track distance from `p` to the segment `a`-`b`.
fn cross_track(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

/// Drives the square from `start` (its first corner; the square goes counter-clockwise,
/// first along the start heading).
pub fn run(
    terrain: Arc<Terrain>,
    robot: Arc<RobotDescription>,
    start: PlanarPose,
    controller: Controller,
    params: &TrackingParams,
) -> Result<TrackingRun, crate::physics::PlaceError> {
    let s = params.side_m;
    let (c, sn) = (start.yaw.cos(), start.yaw.sin());
    let corner = |u: f64, v: f64| [start.x + u * c - v * sn, start.y + u * sn + v * c];
    let square = vec![
        corner(0.0, 0.0),
        corner(s, 0.0),
        corner(s, s),
        corner(0.0, s),
    ];
    let waypoints = vec![square[1], square[2], square[3], square[0]];
    let sim_params = SimParams {
        seed: params.seed,
        ..SimParams::default()
    };
    let mut sim = SimRobot::new(terrain, robot.clone(), sim_params, start)?;
    let mut ekf = SlipEkf::new(params.ekf);
    let mut follower = Follower::new(waypoints.clone(), params.controller, StuckParams::default());
    let half_size = [robot.chassis.length_m / 2.0, robot.chassis.width_m / 2.0];
    let ch = robot.chassis;
    let inertia = ch.mass_kg * (ch.length_m.powi(2) + ch.width_m.powi(2)) / 12.0;
    let dt = sim.dt_s();
    let period = 1.0 / params.control_hz;
    let timeout = if params.timeout_s > 0.0 {
        params.timeout_s
    } else {
        8.0 * 4.0 * s / params.controller.v_max_mps + 30.0
    };
    let mut run = TrackingRun {
        controller,
        completed: false,
        mcte: 0.0,
        energy: 0.0,
        time: 0.0,
        path: vec![[0.0, start.x, start.y]],
        square,
        estimates: Vec::new(),
    };
    let first = sim.measure();
    ekf.correct([first.pose.x, first.pose.y, first.pose.yaw]);
    let (mut last_sample_t, mut next_control_t) = (first.t, 0.0);
    let mut cmd = Twist::ZERO;
    let (mut cte_sum, mut cte_n, mut energy) = (0.0, 0usize, 0.0);
    let mut twist = first.twist;
    let steps = (timeout / dt).ceil() as usize;
    for k in 1..=steps {
        let t = k as f64 * dt;
        if let Some(m) = sim.step(cmd) {
            // The seed's EKF: predict on the encoders' V, ω; correct on the measured pose.
            ekf.predict(m.twist.v, m.twist.w, m.t - last_sample_t);
            ekf.correct([m.pose.x, m.pose.y, m.pose.yaw]);
            last_sample_t = m.t;
            twist = m.twist;
        }
        if t + 1e-9 >= next_control_t {
            next_control_t += period;
            let [x, y, th] = ekf.pose();
            let (u, event) = follower.update(PlanarPose { x, y, yaw: th }, &[], half_size, period);
            if event == FollowEvent::Arrived {
                run.completed = true;
                run.time = t;
                break;
            }
            cmd = match controller {
                Controller::Pd => robot.limits.clamp(u).unwrap_or(Twist::ZERO),
                Controller::Adrc => {
                    let (alpha, beta) = ekf.trusted_for(u, th, params.adrc.max_rel);
                    modify(u, th, alpha, beta, &params.adrc, &robot.limits)
                }
            };
            let truth = sim.world().pose();
            let i = follower.next_index();
            let from = if i == 0 {
                run.square[0]
            } else {
                waypoints[i - 1]
            };
            cte_sum += cross_track([truth.x, truth.y], from, waypoints[i]);
            cte_n += 1;
            energy += (ch.mass_kg * twist.v * twist.v + inertia * twist.w * twist.w) * period;
        }
        if k % ((0.2 / dt).round() as usize) == 0 {
            let p = sim.world().pose();
            run.path.push([t, p.x, p.y]);
        }
        if k % ((0.5 / dt).round() as usize) == 0 {
            let (a, b) = (ekf.alpha(), ekf.beta());
            run.estimates.push([t, a[0], a[1], a[2], b[0], b[1], b[2]]);
        }
        run.time = t;
    }
    let p = sim.world().pose();
    run.path.push([run.time, p.x, p.y]);
    run.mcte = if cte_n > 0 {
        cte_sum / cte_n as f64
    } else {
        0.0
    };
    run.energy = if run.time > 0.0 {
        energy / run.time
    } else {
        0.0
    };
    Ok(run)
}

/// Where the trials drive the square: on what ground, with which robot, from where.
#[derive(Debug, Clone, Copy)]
pub struct Course<'a> {
    /// The ground under the square.
    pub terrain: &'a Arc<Terrain>,
    /// The robot that drives it.
    pub robot: &'a Arc<RobotDescription>,
    /// The square's first corner, heading along its first side.
    pub start: PlanarPose,
}

/// `trials` runs of each controller on `course`, sensor-noise seeds 1 onwards, summarised;
/// `progress(controller, k)` is called before trial `k`.
pub fn trials(
    course: &Course,
    controllers: &[Controller],
    params: &TrackingParams,
    trials: usize,
    mut progress: impl FnMut(Controller, usize),
) -> Result<Vec<(TrackingSummary, Vec<TrackingRun>)>, crate::physics::PlaceError> {
    let Course {
        terrain,
        robot,
        start,
    } = *course;
    let mut groups = Vec::with_capacity(controllers.len());
    for &controller in controllers {
        let mut runs = Vec::with_capacity(trials);
        for k in 0..trials {
            progress(controller, k);
            let p = TrackingParams {
                seed: 1 + k as u64,
                ..*params
            };
            runs.push(run(terrain.clone(), robot.clone(), start, controller, &p)?);
        }
        groups.push((TrackingSummary::of(controller, &runs), runs));
    }
    Ok(groups)
}

/// Mean and standard deviation of a metric over trials.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    pub mean: f64,
    pub std: f64,
}

impl Stat {
    pub fn of(v: impl IntoIterator<Item = f64>) -> Stat {
        let v: Vec<f64> = v.into_iter().collect();
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
        Stat {
            mean,
            std: var.sqrt(),
        }
    }
}

/// Trials of one controller, summarised as Fig. 5.8 does.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackingSummary {
    pub controller: Controller,
    /// Every trial completed the square.
    pub completed: bool,
    /// Means over the trials (the contract's fields).
    pub mcte: f64,
    pub energy: f64,
    pub time: f64,
    /// Standard deviations beside them.
    pub mcte_std: f64,
    pub energy_std: f64,
    pub time_std: f64,
    pub trials: usize,
}

impl TrackingSummary {
    pub fn of(controller: Controller, runs: &[TrackingRun]) -> Self {
        let (m, e, t) = (
            Stat::of(runs.iter().map(|r| r.mcte)),
            Stat::of(runs.iter().map(|r| r.energy)),
            Stat::of(runs.iter().map(|r| r.time)),
        );
        Self {
            controller,
            completed: runs.iter().all(|r| r.completed),
            mcte: m.mean,
            energy: e.mean,
            time: t.mean,
            mcte_std: m.std,
            energy_std: e.std,
            time_std: t.std,
            trials: runs.len(),
        }
    }
}

/// An SVG of the runs: the paths over the square on the left, the bars of Fig. 5.8 (MCTE,
/// energy, time; mean and one standard deviation) on the right.
pub fn plot_svg(title: &str, groups: &[(TrackingSummary, Vec<TrackingRun>)]) -> String {
    use std::fmt::Write;
    let (w, h) = (980.0, 480.0);
    let mut s = String::new();
    // A String write cannot fail.
    write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="13">
<rect width="100%" height="100%" fill="white"/>
<text x="20" y="26" font-size="16" font-weight="bold">{}</text>
"#,
        xml_escape(title)
    )
    .ok();
    svg_paths(&mut s, groups);
    svg_bars(&mut s, groups);
    svg_legend(&mut s, groups);
    s.push_str("</svg>\n");
    s
}

/// The runs' paths and the square, fitted into a 400 x 400 box on the left.
fn svg_paths(s: &mut String, groups: &[(TrackingSummary, Vec<TrackingRun>)]) {
    use std::fmt::Write;
    // Paths: fit every point and the square into a 400 x 400 box.
    let mut pts: Vec<[f64; 2]> = Vec::new();
    for (_, runs) in groups {
        for r in runs {
            pts.extend(r.square.iter().copied());
            pts.extend(r.path.iter().map(|p| [p[1], p[2]]));
        }
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in &pts {
        x0 = x0.min(p[0]);
        y0 = y0.min(p[1]);
        x1 = x1.max(p[0]);
        y1 = y1.max(p[1]);
    }
    let span = (x1 - x0).max(y1 - y0).max(1e-6) * 1.1;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let to = |p: [f64; 2]| {
        (
            40.0 + 200.0 + (p[0] - cx) / span * 400.0,
            50.0 + 200.0 - (p[1] - cy) / span * 400.0,
        )
    };
    // A String write cannot fail.
    writeln!(
        s,
        r##"<rect x="40" y="50" width="400" height="400" fill="none" stroke="#ccc"/>"##
    )
    .ok();
    if let Some((_, runs)) = groups.first() {
        if let Some(r) = runs.first() {
            let mut d = String::new();
            for (i, c) in r.square.iter().chain(r.square.first()).enumerate() {
                let (x, y) = to(*c);
                // A String write cannot fail.
                write!(d, "{}{x:.1},{y:.1} ", if i == 0 { "M" } else { "L" }).ok();
            }
            // A String write cannot fail.
            writeln!(
                s,
                r##"<path d="{d}" fill="none" stroke="black" stroke-width="2" stroke-dasharray="6 4"/>"##
            )
            .ok();
        }
    }
    for (sum, runs) in groups {
        for r in runs {
            let mut d = String::new();
            for (i, p) in r.path.iter().enumerate() {
                let (x, y) = to([p[1], p[2]]);
                // A String write cannot fail.
                write!(d, "{}{x:.1},{y:.1} ", if i == 0 { "M" } else { "L" }).ok();
            }
            // A String write cannot fail.
            writeln!(
                s,
                r#"<path d="{d}" fill="none" stroke="{}" stroke-width="1.4" opacity="0.8"/>"#,
                colour(sum.controller)
            )
            .ok();
        }
    }
}

/// The bars of Fig. 5.8 (MCTE, energy, time; mean and one standard deviation).
fn svg_bars(s: &mut String, groups: &[(TrackingSummary, Vec<TrackingRun>)]) {
    use std::fmt::Write;
    // Bars.
    type Metric = fn(&TrackingSummary) -> (f64, f64);
    let metrics: [(&str, Metric); 3] = [
        ("MCTE (m)", |t| (t.mcte, t.mcte_std)),
        ("energy (J)", |t| (t.energy, t.energy_std)),
        ("time (s)", |t| (t.time, t.time_std)),
    ];
    for (k, (name, get)) in metrics.iter().enumerate() {
        let left = 490.0 + k as f64 * 160.0;
        let top = 70.0;
        let height = 330.0;
        let max = groups
            .iter()
            .map(|(g, _)| {
                let (m, sd) = get(g);
                m + sd
            })
            .fold(1e-12, f64::max)
            * 1.15;
        // A String write cannot fail.
        writeln!(
            s,
            r##"<line x1="{left}" y1="{}" x2="{}" y2="{}" stroke="#888"/>"##,
            top + height,
            left + 130.0,
            top + height
        )
        .ok();
        // A String write cannot fail.
        writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{name}</text>"#,
            left + 65.0,
            top + height + 22.0
        )
        .ok();
        for (i, (g, _)) in groups.iter().enumerate() {
            let (m, sd) = get(g);
            let bh = m / max * height;
            let x = left + 15.0 + i as f64 * 55.0;
            // A String write cannot fail.
            writeln!(
                s,
                r#"<rect x="{x}" y="{:.1}" width="45" height="{bh:.1}" fill="{}"/>"#,
                top + height - bh,
                colour(g.controller)
            )
            .ok();
            let (ya, yb) = (
                top + height - (m - sd).max(0.0) / max * height,
                top + height - (m + sd) / max * height,
            );
            // A String write cannot fail.
            writeln!(
                s,
                r#"<line x1="{:.1}" y1="{ya:.1}" x2="{:.1}" y2="{yb:.1}" stroke="black"/>"#,
                x + 22.5,
                x + 22.5
            )
            .ok();
            // A String write cannot fail.
            writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="11">{}</text>"#,
                x + 22.5,
                yb - 5.0,
                fmt_num(m)
            )
            .ok();
        }
    }
}

/// Which colour is which controller, and how many trials each.
fn svg_legend(s: &mut String, groups: &[(TrackingSummary, Vec<TrackingRun>)]) {
    use std::fmt::Write;
    let mut lx = 490.0;
    for (g, _) in groups {
        let name = match g.controller {
            Controller::Pd => "PD",
            Controller::Adrc => "ADRC",
        };
        // A String write cannot fail.
        writeln!(
            s,
            r#"<rect x="{lx}" y="40" width="14" height="14" fill="{}"/><text x="{}" y="52">{name} ({} trials)</text>"#,
            colour(g.controller),
            lx + 20.0,
            g.trials
        )
        .ok();
        lx += 150.0;
    }
}

/// The colour of `c`'s paths and bars.
fn colour(c: Controller) -> &'static str {
    match c {
        Controller::Pd => "#d9534f",
        Controller::Adrc => "#2a7fd4",
    }
}

pub(crate) fn fmt_num(v: f64) -> String {
    if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

pub(crate) fn xml_escape(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}
