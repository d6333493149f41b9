//! Robot descriptions (`assets/robots/*.json`), the unicycle-to-track mapping of the seed's
//! Eq. 5.3, command limits, and the Coulomb expectation of skid-steer turning.
//!
//! Pure: no physics engine here (`physics` builds the rapier model from a
//! [`RobotDescription`]), no IO (`config::load_robot_file` reads a file).

mod check;

use crate::geom::Twist;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The robot the embedded default runs: the seed's STORM.
pub const DEFAULT_ROBOT_JSON: &str = include_str!("../../../assets/robots/storm.json");

#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("{file}: cannot read the file: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: field `{field}`: {message}")]
    Field {
        file: String,
        field: String,
        message: String,
    },
}

/// The chassis: a box with the tracks along its sides.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Chassis {
    pub length_m: f64,
    pub width_m: f64,
    pub height_m: f64,
    pub mass_kg: f64,
    /// Height of the hull's underside above the tracks' ground line.
    pub ground_clearance_m: f64,
    /// Height of the centre of mass above the ground line.
    pub com_height_m: f64,
}

impl Chassis {
    /// Half the length and half the width (m): the footprint's half extents.
    pub fn half_extents(&self) -> [f64; 2] {
        [self.length_m / 2.0, self.width_m / 2.0]
    }
}

/// The two tracks and their drives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Tracks {
    /// Width of one track.
    pub width_m: f64,
    /// Length of the flat run of the track on the ground.
    pub contact_length_m: f64,
    /// Drive sprocket diameter `D` of Eq. 5.3.
    pub sprocket_diameter_m: f64,
    /// Motor torque limit at the sprocket, per side.
    pub torque_limit_nm: f64,
    /// Fastest track surface speed the motors reach.
    pub max_speed_mps: f64,
    /// First-order time constant of the speed loop of each motor.
    pub response_time_s: f64,
    /// Ground contact points simulated per track (spread along the contact length).
    pub contact_points: usize,
    /// The track separation `L` of Eq. 5.3 with which the robot's drive turns a yaw-rate
    /// command into track speeds, and its odometry turns them back (m). Default the
    /// geometric one, `chassis.width_m - tracks.width_m`, where the simulated contacts
    /// always sit. `tracksight calibrate` fits it as the *effective* separation: a robot
    /// that turns less than the model for the same command gets a smaller one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub separation_m: Option<f64>,
    /// The tracks' ground speed per unit of motor speed (default 1): sprockets whose
    /// effective diameter is not the nominal one, tracks that creep. The encoders still
    /// read the motor speed.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub speed_gain: f64,
}

fn one() -> f64 {
    1.0
}

fn is_one(v: &f64) -> bool {
    *v == 1.0
}

/// How this robot's tracks grip one of the terrain's materials, as factors on the terrain
/// file's figures (a rubber track grips vinyl better than the file's generic vinyl).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Grip {
    /// Multiplies the material's friction (default 1).
    #[serde(default = "one")]
    pub friction_scale: f64,
    /// Multiplies the material's lateral ratio, the friction across the track (default 1):
    /// above 1 the robot resists turning more.
    #[serde(default = "one")]
    pub lateral_scale: f64,
    /// Added to the material's deformation resistance (default 0).
    #[serde(default)]
    pub extra_resistance: f64,
}

impl Default for Grip {
    fn default() -> Self {
        Self {
            friction_scale: 1.0,
            lateral_scale: 1.0,
            extra_resistance: 0.0,
        }
    }
}

impl Grip {
    /// The material `surface` under this robot's tracks.
    pub fn apply(&self, surface: crate::terrain::Surface) -> crate::terrain::Surface {
        crate::terrain::Surface {
            friction: surface.friction * self.friction_scale,
            lateral: surface.lateral * self.lateral_scale,
            resistance: surface.resistance + self.extra_resistance,
        }
    }
}

/// Command and safety limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    pub max_linear_mps: f64,
    pub max_angular_rps: f64,
    /// Roll beyond which the robot is considered tipping over.
    pub max_roll_rad: f64,
    /// Pitch beyond which the robot is considered tipping over.
    pub max_pitch_rad: f64,
}

/// What the robot measures and how well.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Sensors {
    /// Rate of the absolute positioning system (6-DoF pose).
    pub pose_rate_hz: f64,
    /// Standard deviation of each position coordinate.
    pub pose_noise_m: f64,
    /// Standard deviation of each attitude angle.
    pub pose_noise_rad: f64,
    /// Standard deviation of each track speed read from the encoders.
    pub encoder_noise_mps: f64,
    /// The depth camera the robot maps its ground with (default: the seed's Kinect on a
    /// mast).
    #[serde(default)]
    pub depth_camera: DepthCamera,
    /// Cell size of the live elevation map (m); `serve --map-resolution` overrides it.
    #[serde(default = "default_map_resolution")]
    pub map_resolution_m: f64,
    /// A colour camera looking backwards, which the simulated robot renders and the
    /// dashboard shows while reversing (default: [`RearCamera::default`]; `null`: none).
    /// A real robot's cameras are what its link sends; this one is the simulation's.
    #[serde(default = "default_rear_camera")]
    pub rear_camera: Option<RearCamera>,
}

fn default_map_resolution() -> f64 {
    0.05
}

fn default_rear_camera() -> Option<RearCamera> {
    Some(RearCamera::default())
}

/// A colour camera on the robot (the simulated robot's rear camera): a pinhole image of
/// `width` x `height` pixels, `hfov_rad` wide, sent as JPEG `rate_hz` times a second.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RearCamera {
    /// Image width and height (pixels). Default 160 x 90: small, since the dashboard's
    /// card is about 320 pixels wide and each frame costs the simulation's CPU.
    pub width: u32,
    pub height: u32,
    /// Horizontal field of view (rad). Default 100 degrees (reversing cameras are wide).
    pub hfov_rad: f64,
    /// Farthest ground drawn (m); beyond is haze. Default 15.
    pub max_range_m: f64,
    /// Frames per second. Default 8.
    pub rate_hz: f64,
    /// The camera's pose on the robot `[x, y, z, roll, pitch, yaw]` (m, rad) in the body
    /// frame, as `depth_camera.mount`. Default: the rear of the STORM chassis, 0.3 m up,
    /// looking backwards (yaw pi) and 15 degrees down.
    pub mount: [f64; 6],
}

impl Default for RearCamera {
    fn default() -> Self {
        Self {
            width: 160,
            height: 90,
            hfov_rad: 100f64.to_radians(),
            max_range_m: 15.0,
            rate_hz: 8.0,
            mount: [
                -0.2,
                0.0,
                0.3,
                0.0,
                15f64.to_radians(),
                std::f64::consts::PI,
            ],
        }
    }
}

/// A depth camera: where it sits on the robot, what it sees and how well. The image is a
/// pinhole projection; each pixel holds the depth along the optical axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DepthCamera {
    /// Image width and height (pixels).
    pub width: u32,
    pub height: u32,
    /// Horizontal and vertical field of view (rad).
    pub hfov_rad: f64,
    pub vfov_rad: f64,
    /// Nearest and farthest depth it measures (m); nothing is returned outside.
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Depth noise: standard deviation `noise_per_m2 * depth^2` (m), as structured-light
    /// sensors have (about 1.4 mm at 1 m for a Kinect).
    pub noise_per_m2: f64,
    /// Frames per second.
    pub rate_hz: f64,
    /// The camera's pose on the robot `[x, y, z, roll, pitch, yaw]` (m, rad) in the body
    /// frame (x forward, z up, origin on the ground line under the centre); positive pitch
    /// looks down.
    pub mount: [f64; 6],
}

impl Default for DepthCamera {
    fn default() -> Self {
        Self {
            width: 64,
            height: 48,
            hfov_rad: 58f64.to_radians(),
            vfov_rad: 45f64.to_radians(),
            min_range_m: 0.5,
            max_range_m: 4.0,
            noise_per_m2: 0.0014,
            rate_hz: 10.0,
            mount: [0.1, 0.0, 0.4, 0.0, 0.3, 0.0],
        }
    }
}

impl DepthCamera {
    /// Focal lengths and principal point `[fx, fy, cx, cy]` (pixels).
    pub fn intrinsics(&self) -> [f64; 4] {
        let (w, h) = (self.width as f64, self.height as f64);
        [
            w / 2.0 / (self.hfov_rad / 2.0).tan(),
            h / 2.0 / (self.vfov_rad / 2.0).tan(),
            (w - 1.0) / 2.0,
            (h - 1.0) / 2.0,
        ]
    }
}

/// A tracked robot, as read from `assets/robots/*.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    pub chassis: Chassis,
    pub tracks: Tracks,
    pub limits: Limits,
    pub sensors: Sensors,
    /// Per material name (`default`: the ground outside every region), how this robot's
    /// tracks grip it; materials not listed are as the terrain file says.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub grip: BTreeMap<String, Grip>,
}

/// Sprocket angular speeds (rad/s) of Eq. 5.3.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TrackRates {
    pub left_radps: f64,
    pub right_radps: f64,
}

impl RobotDescription {
    /// The built-in STORM description.
    pub fn storm() -> RobotDescription {
        Self::from_json(DEFAULT_ROBOT_JSON, "assets/robots/storm.json")
            .expect("the built-in robot description is valid")
    }

    pub fn from_json(text: &str, file: &str) -> Result<RobotDescription, RobotError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let d: RobotDescription =
            serde_path_to_error::deserialize(de).map_err(|e| RobotError::Field {
                file: file.to_string(),
                field: e.path().to_string(),
                message: e.into_inner().to_string(),
            })?;
        d.check(file)?;
        Ok(d)
    }

    /// `L` of Eq. 5.3: `tracks.separation_m`, by default the geometric separation.
    pub fn track_separation_m(&self) -> f64 {
        self.tracks
            .separation_m
            .unwrap_or_else(|| self.geometric_separation_m())
    }

    /// Distance between the track centrelines (the chassis width less one track's): where
    /// the tracks touch the ground.
    pub fn geometric_separation_m(&self) -> f64 {
        self.chassis.width_m - self.tracks.width_m
    }

    /// How the tracks grip `material` (`default` outside every region).
    pub fn grip_on(&self, material: &str) -> Grip {
        self.grip.get(material).copied().unwrap_or_default()
    }

    /// Eq. 5.3: sprocket speeds `[(2V - wL)/D, (2V + wL)/D]` for a unicycle command.
    pub fn track_rates(&self, cmd: Twist) -> TrackRates {
        let l = self.track_separation_m();
        let d = self.tracks.sprocket_diameter_m;
        TrackRates {
            left_radps: (2.0 * cmd.v - cmd.w * l) / d,
            right_radps: (2.0 * cmd.v + cmd.w * l) / d,
        }
    }

    /// Track surface speeds `[left, right]` (m/s) for sprocket speeds.
    pub fn track_speeds(&self, rates: TrackRates) -> [f64; 2] {
        let r = self.tracks.sprocket_diameter_m / 2.0;
        [rates.left_radps * r, rates.right_radps * r]
    }

    /// The inverse of Eq. 5.3 on track surface speeds: what wheel odometry reports.
    pub fn twist_from_track_speeds(&self, speeds: [f64; 2]) -> Twist {
        Twist {
            v: (speeds[0] + speeds[1]) / 2.0,
            w: (speeds[1] - speeds[0]) / self.track_separation_m(),
        }
    }

    /// Largest tangential force one track's motor can put on the ground.
    pub fn max_track_force_n(&self) -> f64 {
        self.tracks.torque_limit_nm / (self.tracks.sprocket_diameter_m / 2.0)
    }

    /// Positions along the robot's x axis of the simulated contact points of one track.
    pub fn contact_xs_m(&self) -> Vec<f64> {
        let n = self.tracks.contact_points;
        let half = self.tracks.contact_length_m / 2.0;
        (0..n)
            .map(|k| -half + 2.0 * half * k as f64 / (n - 1) as f64)
            .collect()
    }

    /// The yaw rate a Coulomb-friction model of this robot reaches when turning in place,
    /// as a fraction of the no-slip rate of Eq. 5.3 (see [`coulomb_turn_ratio`]).
    pub fn expected_turn_ratio(&self) -> f64 {
        coulomb_turn_ratio(&self.contact_xs_m(), self.geometric_separation_m())
    }
}

impl Limits {
    /// Clamps a command to the limits; `None` if it is not finite (never forward those).
    pub fn clamp(&self, cmd: Twist) -> Option<Twist> {
        cmd.is_finite().then(|| Twist {
            v: cmd.v.clamp(-self.max_linear_mps, self.max_linear_mps),
            w: cmd.w.clamp(-self.max_angular_rps, self.max_angular_rps),
        })
    }
}

/// Steady yaw rate of a skid-steer robot turning in place, as a fraction `r` of the
/// commanded (no-slip) rate, under Coulomb friction with equal load on every contact.
///
/// The tracks run at `±w_c·L/2`; the body turns at `r·w_c` about its centre. A contact at
/// `(x, ±L/2)` slides at `w_c·((r-1)L/2, r·x)` relative to the ground, so friction pushes
/// it with `μN` against that direction. In steady turning the yaw moments cancel:
///
/// `Σ_i [ (L/2)·a − r·x_i² ] / sqrt(a² + r²·x_i²) = 0`, with `a = (1 − r)·L/2`,
///
/// which is independent of μ and N. Solved here by bisection (the sum falls monotonically
/// from `L/2·n` at r = 0 to `−Σ|x_i|` at r = 1).
pub fn coulomb_turn_ratio(contact_xs_m: &[f64], track_separation_m: f64) -> f64 {
    let loads = vec![1.0; contact_xs_m.len()];
    coulomb_turn_ratio_loaded(contact_xs_m, &loads, track_separation_m)
}

/// [`coulomb_turn_ratio`] with a normal load per contact (the same on both tracks).
pub fn coulomb_turn_ratio_loaded(
    contact_xs_m: &[f64],
    loads: &[f64],
    track_separation_m: f64,
) -> f64 {
    let h = track_separation_m / 2.0;
    let moment = |r: f64| -> f64 {
        let a = (1.0 - r) * h;
        contact_xs_m
            .iter()
            .zip(loads)
            .map(|(&x, &load)| {
                let n = (a * a + r * r * x * x).sqrt();
                if n == 0.0 {
                    0.0
                } else {
                    load * (h * a - r * x * x) / n
                }
            })
            .sum()
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if moment(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn storm_loads_with_the_seeds_figures() {
        let r = RobotDescription::storm();
        assert_eq!(r.chassis.length_m, 0.41);
        assert_eq!(r.chassis.width_m, 0.30);
        assert_eq!(r.chassis.height_m, 0.12);
        assert_eq!(r.chassis.mass_kg, 9.0);
        assert_eq!(r.tracks.torque_limit_nm, 10.0);
        assert_eq!(r.limits.max_linear_mps, 1.0);
        assert_eq!(r.limits.max_angular_rps, 1.0);
    }

    #[test]
    fn eq_5_3_maps_unicycle_to_tracks_and_back() {
        let r = RobotDescription::storm();
        let l = r.track_separation_m();
        let d = r.tracks.sprocket_diameter_m;
        let rates = r.track_rates(Twist::new(0.5, 0.0));
        assert!((rates.left_radps - 1.0 / d).abs() < 1e-12);
        assert_eq!(rates.left_radps, rates.right_radps);
        // Turning in place: equal and opposite, left backwards for a CCW (positive) turn.
        let rates = r.track_rates(Twist::new(0.0, 1.0));
        assert!((rates.left_radps + l / d).abs() < 1e-12);
        assert!((rates.right_radps - l / d).abs() < 1e-12);
        let speeds = r.track_speeds(r.track_rates(Twist::new(0.3, -0.7)));
        assert!((speeds[0] - (0.3 + 0.7 * l / 2.0)).abs() < 1e-12);
        let back = r.twist_from_track_speeds(speeds);
        assert!((back.v - 0.3).abs() < 1e-12 && (back.w + 0.7).abs() < 1e-12);
    }

    #[test]
    fn limits_clamp_and_refuse_non_finite() {
        let lim = RobotDescription::storm().limits;
        assert_eq!(
            lim.clamp(Twist::new(5.0, -9.0)),
            Some(Twist::new(1.0, -1.0))
        );
        assert_eq!(lim.clamp(Twist::new(0.2, 0.1)), Some(Twist::new(0.2, 0.1)));
        assert_eq!(lim.clamp(Twist::new(f64::NAN, 0.0)), None);
        assert_eq!(lim.clamp(Twist::new(0.0, f64::INFINITY)), None);
    }

    #[test]
    fn coulomb_ratio_has_the_known_limits() {
        // A point contact under each track: a differential drive, no slip.
        assert!((coulomb_turn_ratio(&[0.0], 0.24) - 1.0).abs() < 1e-9);
        // Long tracks close together slip more than short tracks far apart.
        let long: Vec<f64> = (0..11).map(|k| -0.5 + 0.1 * k as f64).collect();
        let short: Vec<f64> = (0..11).map(|k| -0.05 + 0.01 * k as f64).collect();
        let r_long = coulomb_turn_ratio(&long, 0.24);
        let r_short = coulomb_turn_ratio(&short, 0.24);
        assert!(r_long < r_short && r_short < 1.0, "{r_long} {r_short}");
        // Moments balance at the root.
        let r = r_long;
        let h = 0.12;
        let a = (1.0 - r) * h;
        let m: f64 = long
            .iter()
            .map(|&x| (h * a - r * x * x) / (a * a + r * r * x * x).sqrt())
            .sum();
        assert!(m.abs() < 1e-6, "{m}");
    }

    #[test]
    fn storm_turning_expectation_is_in_the_range_of_real_tracked_robots() {
        let r = RobotDescription::storm().expected_turn_ratio();
        assert!((0.5..=0.7).contains(&r), "{r}");
    }

    #[test]
    fn bad_descriptions_name_the_field() {
        let mut v: serde_json::Value = serde_json::from_str(DEFAULT_ROBOT_JSON).unwrap();
        v["chassis"]["mass_kg"] = serde_json::json!(-1.0);
        let e = RobotDescription::from_json(&v.to_string(), "x.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.json") && e.contains("chassis.mass_kg"), "{e}");
        v["chassis"]["mass_kg"] = serde_json::json!("heavy");
        let e = RobotDescription::from_json(&v.to_string(), "x.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("chassis.mass_kg"), "{e}");
        let mut v: serde_json::Value = serde_json::from_str(DEFAULT_ROBOT_JSON).unwrap();
        v["tracks"]
            .as_object_mut()
            .unwrap()
            .remove("torque_limit_nm");
        let e = RobotDescription::from_json(&v.to_string(), "x.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("torque_limit_nm"), "{e}");
    }
}
