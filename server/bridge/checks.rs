//! What a robot sends, checked before it is believed: plausible telemetry, whole JPEGs.

use crate::sim::RobotSample;

/// What a robot can report at all: samples beyond it are refused with a reason (a unit
/// error, a broken driver), not shown as real.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plausibility {
    /// Speeds beyond these are not physical for the robot (10 times its limits).
    pub max_speed_mps: f64,
    pub max_rate_rps: f64,
    /// The map (x0, y0, x1, y1) and how far off it a pose may be.
    pub bounds: [f64; 4],
    pub margin_m: f64,
}

impl Plausibility {
    /// For a robot with `limits` on a map with `bounds`.
    pub fn new(limits: &crate::robot::Limits, bounds: [f64; 4]) -> Self {
        Self {
            max_speed_mps: 10.0 * limits.max_linear_mps,
            max_rate_rps: 10.0 * limits.max_angular_rps,
            bounds,
            margin_m: 100.0,
        }
    }

    /// Anything goes (tests, benches).
    pub fn any() -> Self {
        Self {
            max_speed_mps: f64::INFINITY,
            max_rate_rps: f64::INFINITY,
            bounds: [
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::INFINITY,
            ],
            margin_m: 0.0,
        }
    }

    /// Why `s` cannot be a real measurement, if it cannot.
    pub fn check(&self, s: &RobotSample) -> Result<(), String> {
        if s.twist.v.abs() > self.max_speed_mps {
            return Err(format!(
                "telemetry: v {} m/s is not physical for this robot (at most {} m/s)",
                s.twist.v, self.max_speed_mps
            ));
        }
        if s.twist.w.abs() > self.max_rate_rps {
            return Err(format!(
                "telemetry: w {} rad/s is not physical for this robot (at most {} rad/s)",
                s.twist.w, self.max_rate_rps
            ));
        }
        let [x0, y0, x1, y1] = self.bounds;
        let dx = (x0 - s.pose.x).max(s.pose.x - x1).max(0.0);
        let dy = (y0 - s.pose.y).max(s.pose.y - y1).max(0.0);
        let off = dx.hypot(dy);
        if off > self.margin_m {
            return Err(format!(
                "telemetry: pose ({:.1}, {:.1}) is {off:.0} m off the map (x {x0}..{x1}, y {y0}..{y1}); is the robot in the map frame?",
                s.pose.x, s.pose.y
            ));
        }
        if s.pose.roll.abs() > 2.0 * std::f64::consts::PI
            || s.pose.pitch.abs() > 2.0 * std::f64::consts::PI
        {
            return Err("telemetry: roll and pitch are radians within one turn".into());
        }
        Ok(())
    }
}

/// The width and height of a JPEG, read from its markers: a start of image, well-formed
/// segments up to a frame header and the scan, and an end of image. Not a decoder: it
/// catches what is not a JPEG at all (junk that merely starts with FF D8, a cut frame).
pub fn jpeg_size(b: &[u8]) -> Result<(u16, u16), String> {
    if !b.starts_with(&[0xFF, 0xD8]) {
        return Err("not a JPEG: no start-of-image marker (FF D8)".into());
    }
    // Some cameras pad a frame after its end-of-image marker: look for it near the end.
    let tail = &b[b.len().saturating_sub(64)..];
    if !tail.windows(2).any(|w| w == [0xFF, 0xD9]) {
        return Err("not a whole JPEG: no end-of-image marker (FF D9) at its end".into());
    }
    let mut i = 2;
    let mut size = None;
    while i + 4 <= b.len() {
        if b[i] != 0xFF {
            return Err(format!("not a JPEG: no marker at byte {i}"));
        }
        let marker = b[i + 1];
        if marker == 0xFF {
            i += 1; // fill byte
            continue;
        }
        if marker == 0x01 || (0xD0..=0xD7).contains(&marker) {
            i += 2; // a marker without a length (TEM, RSTn)
            continue;
        }
        let len = u16::from_be_bytes([b[i + 2], b[i + 3]]) as usize;
        if len < 2 || i + 2 + len > b.len() {
            return Err(format!(
                "not a JPEG: a segment at byte {i} runs past the end"
            ));
        }
        match marker {
            0xC0..=0xC3 | 0xC5..=0xC7 | 0xC9..=0xCB | 0xCD..=0xCF => {
                if len < 8 {
                    return Err("not a JPEG: a frame header too short".into());
                }
                let h = u16::from_be_bytes([b[i + 5], b[i + 6]]);
                let w = u16::from_be_bytes([b[i + 7], b[i + 8]]);
                if w == 0 || h == 0 {
                    return Err(format!("a JPEG of {w} x {h} pixels"));
                }
                size = Some((w, h));
            }
            0xDA => {
                return size
                    .ok_or_else(|| "not a JPEG: the scan comes before any frame header".into());
            }
            _ => {}
        }
        i += 2 + len;
    }
    Err("not a JPEG: no image scan".into())
}

/// A structurally whole JPEG of `w` x `h`: markers only, no picture in it. For tests and
/// benches that need a camera frame.
#[doc(hidden)]
pub fn test_jpeg(w: u16, h: u16) -> Vec<u8> {
    let mut j = vec![0xFF, 0xD8, 0xFF, 0xE0, 0, 16];
    j.extend_from_slice(b"JFIF\0\x01\x01\0\0\x01\0\x01\0\0");
    j.extend_from_slice(&[0xFF, 0xC0, 0, 11, 8]);
    j.extend_from_slice(&h.to_be_bytes());
    j.extend_from_slice(&w.to_be_bytes());
    j.extend_from_slice(&[1, 1, 0x11, 0]);
    j.extend_from_slice(&[0xFF, 0xDA, 0, 8, 1, 1, 0, 0, 63, 0]);
    j.extend_from_slice(&[0x12, 0x34, 0x56]);
    j.extend_from_slice(&[0xFF, 0xD9]);
    j
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jpegs_are_told_from_junk_by_their_markers() {
        assert_eq!(jpeg_size(&test_jpeg(64, 48)), Ok((64, 48)));
        let junk: Vec<u8> = [0xFF, 0xD8, 0xFF, 0xE0]
            .into_iter()
            .chain(0..200u8)
            .collect();
        assert!(jpeg_size(&junk).is_err());
        let mut cut = test_jpeg(64, 48);
        cut.truncate(20);
        assert!(jpeg_size(&cut).unwrap_err().contains("end-of-image"));
        assert!(jpeg_size(b"GIF89a").is_err());
        assert!(jpeg_size(&[]).is_err());
    }
}
