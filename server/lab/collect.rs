//! Labelled drives for training and judging the terrain classifier: the simulated robot
//! driven over one material like an operator would (commands held for one to three
//! seconds, speeds and turn rates of every kind, turning back toward the middle of the pad
//! near its edge), recorded with realistic positioning error (white noise and a slowly
//! wandering drift, as UWB positioning has).
//!
//! With a dwell time the drive moves between the terrain's material regions, staying in
//! each for the dwell time: drives that cross from one material to another (seed 6.4.1).
//! Every sample is labelled with the material under the robot's true position.
//!
//! Rows are the terrain CSV of DESIGN.md: `t,x,y,theta,v,omega,label,roll,pitch`, one per
//! pose sample (the robot's positioning rate), `v` and `omega` from the track encoders,
//! `roll` and `pitch` from its IMU.

use crate::classify::data::{Drive, Sample};
use crate::control::{GoToGoal, GoToGoalParams};
use crate::geom::{PlanarPose, Twist};
use crate::robot::RobotDescription;
use crate::sim::{SimParams, SimRobot};
use crate::terrain::{value_noise, Terrain};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::sync::Arc;

/// The material pads that `terrain collect` drives over, with the material their CSVs
/// are labelled with.
pub const PADS: [(&str, &str); 4] = [
    ("pad-asphalt", "asphalt"),
    ("pad-vinyl", "vinyl"),
    ("pad-turf", "artificial-turf"),
    ("pad-grass-gravel", "grass-gravel"),
];

/// The ground shape a collected drive runs on: the material's pad as built, or the same
/// shape under every material, so that a model trained on them cannot learn the shape as
/// a material (the grass-gravel pad as built slopes and undulates, the others are level).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Ground {
    /// The pad as built.
    #[default]
    AsBuilt,
    /// Level.
    Level,
    /// Half of [`Ground::Uneven`]'s slope and undulation.
    Mild,
    /// The default site's kind of unevenness: its undulation (value noise of 3 cm over
    /// 1.4 m; a different realisation for every seed) on a gentle slope (about 1.5 % each
    /// way).
    Uneven,
}

impl Ground {
    /// What the CSV file names carry after the material (`<material><suffix>-<seed>.csv`).
    pub fn suffix(self) -> &'static str {
        match self {
            Ground::AsBuilt => "",
            Ground::Level => "-level",
            Ground::Mild => "-mild",
            Ground::Uneven => "-uneven",
        }
    }

    /// `terrain` (a pad) with this ground shape, its undulation drawn by `seed`; its
    /// materials are kept.
    pub fn shape(self, terrain: &Terrain, seed: u64) -> Terrain {
        let mut t = terrain.clone();
        let scale = match self {
            Ground::AsBuilt => return t,
            Ground::Level => 0.0,
            Ground::Mild => 0.5,
            Ground::Uneven => 1.0,
        };
        t.name = format!("{}{}", terrain.name, self.suffix());
        // Away from the default site's own noise (seed 41).
        let noise_seed = 1000u32.wrapping_add(seed as u32);
        for j in 0..t.ny {
            for i in 0..t.nx {
                let (x, y) = (
                    t.origin[0] + i as f64 * t.resolution,
                    t.origin[1] + j as f64 * t.resolution,
                );
                let bumps = 0.03 * value_noise(0.7 * x, 0.7 * y, noise_seed);
                t.heights[j * t.nx + i] = scale * (0.015 * x + 0.012 * y + bumps);
            }
        }
        t
    }
}

/// The two-material terrains that `terrain collect --crossing` drives over.
pub const CROSSINGS: [&str; 2] = ["cross-asphalt-vinyl", "cross-vinyl-grass-gravel"];

/// Tunables of a collected drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollectParams {
    /// Length of the drive (s). Default 120.
    pub duration_s: f64,
    /// Seed of the commands and the sensor noise.
    pub seed: u64,
    /// Positioning drift (m, rad) on top of the robot's white noise. Defaults 0.007 m and
    /// 0.01 rad, with a 20 s correlation time.
    pub drift_m: f64,
    pub drift_rad: f64,
    /// Keep this far from the terrain's edge (m). Default 1.
    pub margin_m: f64,
    /// Move to the next material region after this long (s); `None` stays on the whole
    /// terrain.
    pub dwell_s: Option<f64>,
}

impl Default for CollectParams {
    fn default() -> Self {
        Self {
            duration_s: 120.0,
            seed: 1,
            drift_m: 0.007,
            drift_rad: 0.01,
            margin_m: 1.0,
            dwell_s: None,
        }
    }
}

/// Drives the simulated robot over `terrain` from `start` and records what its sensors
/// report, labelled with the material under it.
pub fn drive(
    terrain: Arc<Terrain>,
    robot: Arc<RobotDescription>,
    start: PlanarPose,
    params: &CollectParams,
) -> Result<Drive, crate::physics::PlaceError> {
    let zones = zones(&terrain, params);
    let dwell = params.dwell_s.unwrap_or(f64::INFINITY).max(1.0);
    let labels_of = terrain.clone();
    let sim_params = SimParams {
        seed: params.seed,
        drift_m: params.drift_m,
        drift_rad: params.drift_rad,
        ..SimParams::default()
    };
    let mut sim = SimRobot::new(terrain, robot.clone(), sim_params, start)?;
    let mut op = Operator {
        params,
        lim: robot.limits,
        pose_dt: 1.0 / robot.sensors.pose_rate_hz,
        rng: StdRng::seed_from_u64(params.seed ^ 0x5EED_C011_EC70),
        homing: GoToGoal::new(GoToGoalParams {
            v_max_mps: 0.3,
            ..GoToGoalParams::default()
        }),
        cmd: Twist::ZERO,
        hold_until: 0.0,
        returning: false,
    };
    let dt = sim.dt_s();
    let steps = (params.duration_s / dt).ceil() as usize;
    let cap = (params.duration_s * robot.sensors.pose_rate_hz) as usize + 1;
    let mut out = Vec::with_capacity(cap);
    let mut labels = Vec::with_capacity(cap);
    let mut zone = usize::MAX;
    for k in 1..=steps {
        let t = k as f64 * dt;
        let Some(m) = sim.step(op.cmd) else {
            continue;
        };
        let truth = sim.world().pose();
        labels.push(labels_of.material_at(truth.x, truth.y).to_string());
        let now = ((t / dwell) as usize) % zones.len();
        if now != zone {
            zone = now;
            op.returning = false;
        }
        out.push(Sample {
            t: m.t,
            x: m.pose.x,
            y: m.pose.y,
            theta: m.pose.yaw,
            v: m.twist.v,
            omega: m.twist.w,
            tilt: Some([m.pose.roll, m.pose.pitch]),
        });
        let here = PlanarPose {
            x: m.pose.x,
            y: m.pose.y,
            yaw: m.pose.yaw,
        };
        op.steer(t, here, zones[zone]);
    }
    Ok(Drive {
        source: labels_of.name.clone(),
        samples: out,
        labels: Some(labels),
    })
}

/// The zones to drive in: the whole terrain, or (with a dwell) each region's bounding box
/// in turn.
fn zones(terrain: &Terrain, params: &CollectParams) -> Vec<[f64; 4]> {
    if params.dwell_s.is_none() || terrain.regions.is_empty() {
        return vec![terrain.bounds()];
    }
    terrain
        .regions
        .iter()
        .map(|r| {
            r.polygon.iter().fold(
                [
                    f64::INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::NEG_INFINITY,
                ],
                |b, p| {
                    [
                        b[0].min(p[0]),
                        b[1].min(p[1]),
                        b[2].max(p[0]),
                        b[3].max(p[1]),
                    ]
                },
            )
        })
        .collect()
}

/// The operator the drive imitates: the command in force, and what it is about.
struct Operator<'a> {
    params: &'a CollectParams,
    lim: crate::robot::Limits,
    /// The period of pose measurements (s).
    pose_dt: f64,
    rng: StdRng,
    homing: GoToGoal,
    cmd: Twist,
    hold_until: f64,
    /// Heading back toward the zone's middle.
    returning: bool,
}

impl Operator<'_> {
    /// Sets the command after a measurement at `here` (time `t`) in zone `b`: back toward
    /// the middle near its edge, else a new manoeuvre when the last one's time is up.
    fn steer(&mut self, t: f64, here: PlanarPose, b: [f64; 4]) {
        let margin = self.params.margin_m;
        let centre = [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0];
        let near_edge = here.x < b[0] + margin
            || here.x > b[2] - margin
            || here.y < b[1] + margin
            || here.y > b[3] - margin;
        if near_edge && !self.returning {
            self.returning = true;
            self.homing.reset();
        }
        if self.returning {
            let d = (centre[0] - here.x).hypot(centre[1] - here.y);
            // Crossing into the next region, an operator resumes manoeuvring once well
            // inside it rather than driving on to its middle.
            let inside = self.params.dwell_s.is_some()
                && here.x > b[0] + 1.5 * margin
                && here.x < b[2] - 1.5 * margin
                && here.y > b[1] + 1.5 * margin
                && here.y < b[3] - 1.5 * margin;
            if d < 1.0 || inside {
                self.returning = false;
                self.hold_until = t;
            } else {
                let home = self.homing.update(here, centre, None, self.pose_dt);
                // An operator heading somewhere steers as they go: weave.
                let weave = 0.5 * (std::f64::consts::TAU * t / 3.0).sin();
                self.cmd = self
                    .lim
                    .clamp(Twist::new(home.v, home.w + weave))
                    .unwrap_or(Twist::ZERO);
                return;
            }
        }
        if t >= self.hold_until {
            self.manoeuvre(t);
        }
    }

    /// An operator-like command: sometimes straight, sometimes an arc, sometimes a turn on
    /// the spot, now and then a stop; up to the dashboard's keyboard drive at its default
    /// speed (0.5 m/s, turning at 0.9 rad/s) and a little beyond; held one to three seconds.
    fn manoeuvre(&mut self, t: f64) {
        let rng = &mut self.rng;
        let cmd = match rng.random_range(0..10) {
            0 => Twist::ZERO,
            1 | 2 => Twist::new(0.0, rng.random_range(-1.0..1.0)),
            3..=5 => Twist::new(rng.random_range(0.1..0.6), 0.0),
            _ => Twist::new(rng.random_range(0.1..0.6), rng.random_range(-0.9..0.9)),
        };
        self.cmd = self.lim.clamp(cmd).unwrap_or(Twist::ZERO);
        self.hold_until = t + rng.random_range(1.0..3.0);
    }
}

/// A drive of `seconds` with `seed` by the default robot, from the middle of a built-in
/// terrain (for tests and benchmarks).
pub fn drive_builtin(terrain: &str, seed: u64, seconds: f64) -> Option<Drive> {
    let t = Arc::new(Terrain::builtin(terrain)?.ok()?);
    let c = t.center();
    let start = PlanarPose {
        x: c[0],
        y: c[1],
        yaw: 0.0,
    };
    let p = CollectParams {
        duration_s: seconds,
        seed,
        ..Default::default()
    };
    drive(t, Arc::new(RobotDescription::storm()), start, &p).ok()
}

/// The drive as terrain CSV, with its labels if it has them.
pub fn to_csv(drive: &Drive) -> String {
    use std::fmt::Write;
    let mut s = String::with_capacity(drive.samples.len() * 64 + 32);
    // The DESIGN.md columns first (label included), the attitude after them.
    let tilted = drive.samples.iter().all(|r| r.tilt.is_some());
    s.push_str("t,x,y,theta,v,omega");
    if drive.labels.is_some() {
        s.push_str(",label");
    }
    s.push_str(if tilted { ",roll,pitch\n" } else { "\n" });
    for (i, r) in drive.samples.iter().enumerate() {
        // A String write cannot fail.
        write!(
            s,
            "{:.3},{:.5},{:.5},{:.5},{:.5},{:.5}",
            r.t, r.x, r.y, r.theta, r.v, r.omega
        )
        .ok();
        if let Some(l) = drive.labels.as_ref().and_then(|l| l.get(i)) {
            // A String write cannot fail.
            write!(s, ",{l}").ok();
        }
        if let (true, Some([roll, pitch])) = (tilted, r.tilt) {
            // A String write cannot fail.
            write!(s, ",{roll:.5},{pitch:.5}").ok();
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_collected_drive_stays_on_the_pad_moves_in_every_way_and_writes_the_csv_contract() {
        let t = Arc::new(Terrain::builtin("pad-vinyl").unwrap().unwrap());
        let robot = Arc::new(RobotDescription::storm());
        let start = PlanarPose {
            x: 3.5,
            y: 3.5,
            yaw: 0.0,
        };
        let p = CollectParams {
            duration_s: 40.0,
            ..Default::default()
        };
        let d = drive(t.clone(), robot.clone(), start, &p).unwrap();
        let rows = &d.samples;
        // 50 Hz positioning.
        assert!(
            (rows.len() as f64 - 40.0 * 50.0).abs() < 5.0,
            "{}",
            rows.len()
        );
        let b = t.bounds();
        assert!(rows
            .iter()
            .all(|r| r.x > b[0] + 0.3 && r.x < b[2] - 0.3 && r.y > b[1] + 0.3 && r.y < b[3] - 0.3));
        assert!(rows.iter().any(|r| r.v > 0.2), "drives forward");
        assert!(
            rows.iter().any(|r| r.omega > 0.3) && rows.iter().any(|r| r.omega < -0.3),
            "turns both ways"
        );
        // Deterministic for a seed; another seed is another drive.
        assert!(d.labels.as_ref().unwrap().iter().all(|l| l == "vinyl"));
        assert_eq!(drive(t.clone(), robot.clone(), start, &p).unwrap(), d);
        let other = drive(t, robot, start, &CollectParams { seed: 2, ..p }).unwrap();
        assert_ne!(&other.samples, rows);
        let head = Drive {
            source: "x".into(),
            samples: rows[..3].to_vec(),
            labels: Some(vec!["vinyl".into(); 3]),
        };
        let csv = to_csv(&head);
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some("t,x,y,theta,v,omega,label,roll,pitch"));
        let first: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(first.len(), 9);
        assert_eq!(first[6], "vinyl");
        assert!(first[..6]
            .iter()
            .chain(&first[7..])
            .all(|f| f.parse::<f64>().is_ok()));
        let back = crate::classify::data::parse_csv(&csv, std::path::Path::new("x")).unwrap();
        assert_eq!(back.labels, head.labels);
        // The attitude survives the round trip (to the CSV's 1e-5 rad), and on the level
        // pad it is the IMU's noise: about a degree.
        for (a, b) in back.samples.iter().zip(&head.samples) {
            let (a, b) = (a.tilt.unwrap(), b.tilt.unwrap());
            assert!((a[0] - b[0]).abs() < 1e-5 && (a[1] - b[1]).abs() < 1e-5);
            assert!(a[0].abs() < 0.1 && a[1].abs() < 0.1, "{a:?}");
        }
    }

    #[test]
    fn an_uneven_pad_keeps_its_material_and_rises_and_falls_by_centimetres() {
        let flat = Terrain::builtin("pad-asphalt").unwrap().unwrap();
        let t = Ground::Uneven.shape(&flat, 1);
        assert_eq!((t.nx, t.ny, t.origin), (flat.nx, flat.ny, flat.origin));
        assert_eq!(t.regions, flat.regions);
        assert_eq!(t.material_at(3.5, 3.5), "asphalt");
        // Over the pad: the slope lifts the far corner about 19 cm; locally the ground
        // undulates by a few centimetres around the slope.
        let rise = t.height_at(6.9, 6.9) - t.height_at(0.1, 0.1);
        assert!((0.1..0.3).contains(&rise), "{rise}");
        let bumps: Vec<f64> = (0..60)
            .map(|k| {
                let x = 0.5 + 0.1 * k as f64;
                t.height_at(x, 3.0) - (0.015 * x + 0.012 * 3.0)
            })
            .collect();
        let (lo, hi) = bumps
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| {
                (a.min(*h), b.max(*h))
            });
        assert!((0.01..0.07).contains(&(hi - lo)), "undulation {lo}..{hi}");
    }

    #[test]
    fn a_crossing_drive_visits_both_materials_and_labels_each_sample_by_the_ground() {
        let t = Arc::new(Terrain::builtin(CROSSINGS[0]).unwrap().unwrap());
        let robot = Arc::new(RobotDescription::storm());
        let p = CollectParams {
            duration_s: 90.0,
            dwell_s: Some(30.0),
            ..Default::default()
        };
        let start = PlanarPose {
            x: 3.5,
            y: 3.5,
            yaw: 0.0,
        };
        let d = drive(t, robot, start, &p).unwrap();
        let labels = d.labels.unwrap();
        let changes = labels.windows(2).filter(|w| w[0] != w[1]).count();
        assert!((2..=8).contains(&changes), "{changes} crossings");
        for (s, l) in d.samples.iter().zip(&labels) {
            // The label follows the true position; the measured one is within centimetres.
            if (s.x - 7.0).abs() > 0.1 {
                assert_eq!(l, if s.x < 7.0 { "asphalt" } else { "vinyl" }, "{s:?}");
            }
        }
    }
}
