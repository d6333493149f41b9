//! Checking a robot description as read: every field in its range, and the parts
//! consistent with each other ([`RobotDescription::from_json`] refuses one that is not).

use super::{RobotDescription, RobotError};

/// The error for `field` of `file`.
fn field_error(file: &str, field: &str, message: String) -> RobotError {
    RobotError::Field {
        file: file.into(),
        field: field.into(),
        message,
    }
}

impl RobotDescription {
    /// Refuses a description with a field out of its range or parts that do not fit
    /// together, naming the first such field (in the order below).
    pub(super) fn check(&self, file: &str) -> Result<(), RobotError> {
        self.check_signs(file)?;
        self.check_shape(file)?;
        self.check_depth_camera(file)?;
        self.check_rear_camera(file)?;
        self.check_drive(file)
    }

    /// The sizes, masses, rates and limits that must be above 0, and the clearance and
    /// noises that must not be below it.
    fn check_signs(&self, file: &str) -> Result<(), RobotError> {
        let bad = |field: &str, message: String| field_error(file, field, message);
        let positive = [
            ("chassis.length_m", self.chassis.length_m),
            ("chassis.width_m", self.chassis.width_m),
            ("chassis.height_m", self.chassis.height_m),
            ("chassis.mass_kg", self.chassis.mass_kg),
            ("chassis.com_height_m", self.chassis.com_height_m),
            ("tracks.width_m", self.tracks.width_m),
            ("tracks.contact_length_m", self.tracks.contact_length_m),
            (
                "tracks.sprocket_diameter_m",
                self.tracks.sprocket_diameter_m,
            ),
            ("tracks.torque_limit_nm", self.tracks.torque_limit_nm),
            ("tracks.max_speed_mps", self.tracks.max_speed_mps),
            ("tracks.response_time_s", self.tracks.response_time_s),
            ("limits.max_linear_mps", self.limits.max_linear_mps),
            ("limits.max_angular_rps", self.limits.max_angular_rps),
            ("limits.max_roll_rad", self.limits.max_roll_rad),
            ("limits.max_pitch_rad", self.limits.max_pitch_rad),
            ("sensors.pose_rate_hz", self.sensors.pose_rate_hz),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, format!("{v} must be a finite number > 0")));
            }
        }
        for (field, v) in [
            (
                "chassis.ground_clearance_m",
                self.chassis.ground_clearance_m,
            ),
            ("sensors.pose_noise_m", self.sensors.pose_noise_m),
            ("sensors.pose_noise_rad", self.sensors.pose_noise_rad),
            ("sensors.encoder_noise_mps", self.sensors.encoder_noise_mps),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, format!("{v} must be a finite number >= 0")));
            }
        }
        Ok(())
    }

    /// The tracks within the chassis, its clearance below its height, and the number of
    /// contact points.
    fn check_shape(&self, file: &str) -> Result<(), RobotError> {
        let bad = |field: &str, message: String| field_error(file, field, message);
        if 2.0 * self.tracks.width_m >= self.chassis.width_m {
            return Err(bad(
                "tracks.width_m",
                "two tracks must fit inside chassis.width_m".into(),
            ));
        }
        if self.tracks.contact_length_m > self.chassis.length_m {
            return Err(bad(
                "tracks.contact_length_m",
                "must not exceed chassis.length_m".into(),
            ));
        }
        if self.chassis.ground_clearance_m >= self.chassis.height_m {
            return Err(bad(
                "chassis.ground_clearance_m",
                "must be below chassis.height_m".into(),
            ));
        }
        if !(2..=32).contains(&self.tracks.contact_points) {
            return Err(bad(
                "tracks.contact_points",
                format!("{} (expected 2 to 32)", self.tracks.contact_points),
            ));
        }
        Ok(())
    }

    /// The depth camera's image, field of view, ranges, noise, rate and mount, and the
    /// map's resolution.
    fn check_depth_camera(&self, file: &str) -> Result<(), RobotError> {
        let bad = |field: &str, message: String| field_error(file, field, message);
        let cam = self.sensors.depth_camera;
        if !(1..=2048).contains(&cam.width) || !(1..=2048).contains(&cam.height) {
            return Err(bad(
                "sensors.depth_camera.width",
                format!(
                    "{} x {} (expected 1 to 2048 pixels a side)",
                    cam.width, cam.height
                ),
            ));
        }
        for (field, v, lo, hi) in [
            ("sensors.depth_camera.hfov_rad", cam.hfov_rad, 0.0, 3.0),
            ("sensors.depth_camera.vfov_rad", cam.vfov_rad, 0.0, 3.0),
            (
                "sensors.depth_camera.min_range_m",
                cam.min_range_m,
                0.0,
                50.0,
            ),
            (
                "sensors.depth_camera.max_range_m",
                cam.max_range_m,
                cam.min_range_m,
                65.0,
            ),
            (
                "sensors.depth_camera.noise_per_m2",
                cam.noise_per_m2,
                -1e-12,
                1.0,
            ),
            ("sensors.depth_camera.rate_hz", cam.rate_hz, 0.0, 100.0),
            (
                "sensors.map_resolution_m",
                self.sensors.map_resolution_m,
                0.005,
                1.0,
            ),
        ] {
            if !(v.is_finite() && v > lo && v <= hi) {
                return Err(bad(
                    field,
                    format!("{v} (expected above {lo} and at most {hi})"),
                ));
            }
        }
        if cam.mount.iter().any(|v| !v.is_finite()) {
            return Err(bad(
                "sensors.depth_camera.mount",
                "expected six finite numbers [x, y, z, roll, pitch, yaw]".into(),
            ));
        }
        Ok(())
    }

    /// The rear camera's image, field of view, range, rate and mount, if there is one.
    fn check_rear_camera(&self, file: &str) -> Result<(), RobotError> {
        let bad = |field: &str, message: String| field_error(file, field, message);
        if let Some(rear) = self.sensors.rear_camera {
            if !(8..=1280).contains(&rear.width) || !(8..=1280).contains(&rear.height) {
                return Err(bad(
                    "sensors.rear_camera.width",
                    format!(
                        "{} x {} (expected 8 to 1280 pixels a side)",
                        rear.width, rear.height
                    ),
                ));
            }
            for (field, v, lo, hi) in [
                ("sensors.rear_camera.hfov_rad", rear.hfov_rad, 0.0, 3.0),
                (
                    "sensors.rear_camera.max_range_m",
                    rear.max_range_m,
                    0.5,
                    100.0,
                ),
                ("sensors.rear_camera.rate_hz", rear.rate_hz, 0.0, 30.0),
            ] {
                if !(v.is_finite() && v > lo && v <= hi) {
                    return Err(bad(
                        field,
                        format!("{v} (expected above {lo} and at most {hi})"),
                    ));
                }
            }
            if rear.mount.iter().any(|v| !v.is_finite()) {
                return Err(bad(
                    "sensors.rear_camera.mount",
                    "expected six finite numbers [x, y, z, roll, pitch, yaw]".into(),
                ));
            }
        }
        Ok(())
    }

    /// The pose rate, the tracks' effective separation and speed gain, the grip factors,
    /// and tracks fast enough for the command limits.
    fn check_drive(&self, file: &str) -> Result<(), RobotError> {
        let bad = |field: &str, message: String| field_error(file, field, message);
        if self.sensors.pose_rate_hz > 1000.0 {
            return Err(bad(
                "sensors.pose_rate_hz",
                "expected at most 1000 Hz".into(),
            ));
        }
        if let Some(l) = self.tracks.separation_m {
            let most = 3.0 * self.chassis.width_m;
            if !(l.is_finite() && l > 0.0 && l <= most) {
                return Err(bad(
                    "tracks.separation_m",
                    format!("{l} (expected above 0 and at most {most:.2} m, three chassis widths)"),
                ));
            }
        }
        if !(self.tracks.speed_gain.is_finite() && (0.5..=2.0).contains(&self.tracks.speed_gain)) {
            return Err(bad(
                "tracks.speed_gain",
                format!("{} (expected 0.5 to 2)", self.tracks.speed_gain),
            ));
        }
        for (name, g) in &self.grip {
            for (field, v, lo, hi) in [
                ("friction_scale", g.friction_scale, 0.05, 10.0),
                ("lateral_scale", g.lateral_scale, 0.05, 10.0),
                ("extra_resistance", g.extra_resistance, 0.0, 2.0),
            ] {
                if !(v.is_finite() && v >= lo && v <= hi) {
                    return Err(bad(
                        &format!("grip.{name}.{field}"),
                        format!("{v} (expected {lo} to {hi})"),
                    ));
                }
            }
        }
        let reach = self.limits.max_linear_mps
            + self.limits.max_angular_rps * self.track_separation_m() / 2.0;
        if self.tracks.max_speed_mps < self.limits.max_linear_mps {
            return Err(bad(
                "tracks.max_speed_mps",
                format!("{} is below limits.max_linear_mps (full-command tracks need up to {reach:.2} m/s)", self.tracks.max_speed_mps),
            ));
        }
        Ok(())
    }
}
