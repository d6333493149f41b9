//! Plain value types shared by every part: poses and twists in the world frame.
//!
//! Units everywhere: metres, seconds, radians; yaw counter-clockwise from +x, z up.
//! Roll and pitch are the intrinsic Z-Y-X (yaw, pitch, roll) Euler angles of the body.

use serde::{Deserialize, Serialize};

/// A full 6-DoF pose of the robot body in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

impl Pose {
    /// The pose a share `f` (0 to 1) of the way from `self` to `to`: each coordinate
    /// linearly, each angle the short way round (yaw wrapped to (-pi, pi]).
    pub fn lerp(&self, to: &Pose, f: f64) -> Pose {
        let mix = |a: f64, b: f64| a + (b - a) * f;
        let turn = |a: f64, b: f64| a + wrap_angle(b - a) * f;
        Pose {
            x: mix(self.x, to.x),
            y: mix(self.y, to.y),
            z: mix(self.z, to.z),
            roll: turn(self.roll, to.roll),
            pitch: turn(self.pitch, to.pitch),
            yaw: wrap_angle(turn(self.yaw, to.yaw)),
        }
    }
}

/// A unicycle velocity: forward speed `v` (m/s) and yaw rate `w` (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Twist {
    pub v: f64,
    pub w: f64,
}

impl Twist {
    pub const ZERO: Twist = Twist { v: 0.0, w: 0.0 };

    pub fn new(v: f64, w: f64) -> Self {
        Self { v, w }
    }

    pub fn is_finite(&self) -> bool {
        self.v.is_finite() && self.w.is_finite()
    }
}

/// A planar pose request `X,Y,YAW`: the robot is placed resting on the ground there.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlanarPose {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl PlanarPose {
    /// Corners of a rectangle of half extents `half` (along, across) centred here and
    /// turned with the pose, in order around it: a robot's footprint.
    pub fn rectangle(&self, half: [f64; 2]) -> [(f64, f64); 4] {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        let corner = |dx: f64, dy: f64| (self.x + dx * c - dy * s, self.y + dx * s + dy * c);
        let [l, w] = half;
        [corner(l, w), corner(l, -w), corner(-l, -w), corner(-l, w)]
    }
}

impl std::str::FromStr for PlanarPose {
    type Err = String;

    /// Parses `X,Y` or `X,Y,YAW` (metres, metres, radians).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if !(2..=3).contains(&parts.len()) {
            return Err(format!(
                "expected X,Y,YAW (metres, metres, radians), got {s:?}"
            ));
        }
        let mut vals = [0.0; 3];
        for (i, p) in parts.iter().enumerate() {
            vals[i] = p
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("{p:?} in {s:?} is not a finite number"))?;
        }
        Ok(PlanarPose {
            x: vals[0],
            y: vals[1],
            yaw: vals[2],
        })
    }
}

/// A grid cell's eight neighbours, as (di, dj): the four sides, then the four corners.
pub const NEIGHBOURS_8: [(i64, i64); 8] = [
    (-1, 0),
    (1, 0),
    (0, -1),
    (0, 1),
    (-1, -1),
    (-1, 1),
    (1, -1),
    (1, 1),
];

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a % two_pi;
    if r <= -std::f64::consts::PI {
        r += two_pi;
    } else if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

/// `pose` moved for `dt` seconds at `twist` along an arc on the ground plane.
pub fn advance(pose: Pose, twist: Twist, dt: f64) -> Pose {
    let (v, w) = (twist.v, twist.w);
    let yaw = pose.yaw + w * dt;
    let (dx, dy) = if w.abs() < 1e-9 {
        (v * dt * pose.yaw.cos(), v * dt * pose.yaw.sin())
    } else {
        let r = v / w;
        (
            r * (yaw.sin() - pose.yaw.sin()),
            -r * (yaw.cos() - pose.yaw.cos()),
        )
    };
    Pose {
        x: pose.x + dx,
        y: pose.y + dy,
        yaw,
        ..pose
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_planar_pose() {
        let p: PlanarPose = "1.5, -2,0.5".parse().unwrap();
        assert_eq!(
            p,
            PlanarPose {
                x: 1.5,
                y: -2.0,
                yaw: 0.5
            }
        );
        let p: PlanarPose = "1,2".parse().unwrap();
        assert_eq!(p.yaw, 0.0);
        assert!("1".parse::<PlanarPose>().is_err());
        assert!("1,2,3,4".parse::<PlanarPose>().is_err());
        assert!("1,nan,0".parse::<PlanarPose>().is_err());
        assert!("a,b".parse::<PlanarPose>().is_err());
    }

    #[test]
    fn a_pose_between_two_goes_the_short_way_round() {
        use std::f64::consts::PI;
        let a = Pose {
            x: 1.0,
            z: 0.2,
            yaw: PI - 0.1,
            ..Pose::default()
        };
        let b = Pose {
            x: 2.0,
            z: 0.4,
            yaw: -PI + 0.1,
            ..Pose::default()
        };
        let m = a.lerp(&b, 0.5);
        assert!(
            (m.x - 1.5).abs() < 1e-12 && (m.z - 0.3).abs() < 1e-12,
            "{m:?}"
        );
        // Across the +-pi seam: half way is pi, not 0.
        assert!((wrap_angle(m.yaw - PI)).abs() < 1e-12, "{m:?}");
        assert_eq!(a.lerp(&b, 0.0), a);
        assert!((a.lerp(&b, 1.0).yaw - b.yaw).abs() < 1e-12);
    }

    #[test]
    fn wraps_angles() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-12);
        assert!((wrap_angle(-0.5 - 2.0 * PI) + 0.5).abs() < 1e-12);
    }
}
