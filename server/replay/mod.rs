//! Reading a recording back: the messages the dashboard saw (every recorded topic but
//! `/pose`, Foxglove's copy of the telemetry's pose), in file order with their log times,
//! and the terrain and robot the recording carries. A file cut short by a crash reads up to
//! its last complete chunk. [`server`] serves the dashboard from it; [`Log::drive`] turns
//! its telemetry into a drive to train the terrain classifier on.

pub mod seen;
pub mod server;

use crate::classify::data::Drive;
use crate::classify::data::Sample;
use crate::record::{SESSION_ATTACHMENT, TERRAIN_ATTACHMENT};
use crate::terrain::Terrain;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One recorded message.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    /// When the recorder received it (ns since the Unix epoch).
    pub log_ns: u64,
    pub topic: String,
    /// The JSON, as sent to the dashboards.
    pub text: Arc<str>,
}

/// A recording read into memory.
#[derive(Debug, Clone)]
pub struct Log {
    /// The file, for messages.
    pub source: String,
    /// Every replayed message, in the file's order.
    pub messages: Vec<Recorded>,
    pub terrain: Terrain,
    /// The robot description the server had (`hello.robot`).
    pub robot: serde_json::Value,
    /// The file has no summary: the server did not stop cleanly (it crashed or was
    /// killed), and what was not yet flushed is gone.
    pub cut: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: not an MCAP file ({message})")]
    NotMcap { file: String, message: String },
    #[error(
        "{file}: no `{name}` attachment: was it recorded by `tracksight serve` (0.1 or later)?"
    )]
    Missing { file: String, name: &'static str },
    #[error("{file}: its `{name}` attachment is unreadable: {message}")]
    BadAttachment {
        file: String,
        name: &'static str,
        message: String,
    },
    #[error("{file}: no messages to replay")]
    Empty { file: String },
    #[error("{file}: only ROS 2 channels (recorded with --record-ros2-only): replay reads the JSON ones; play it with `ros2 bag play`, or record with --record-ros2 for both")]
    Ros2Only { file: String },
}

/// Topics recorded only for other tools (Foxglove's panels), not sent to the dashboard.
pub const NOT_REPLAYED: &[&str] = &[
    "/pose",
    "/tf",
    "/scene",
    "/camera",
    "/camera/rear",
    "/depth",
    "/depth/calibration",
    "/grid",
];

impl Log {
    /// Reads a recording from a file.
    pub fn read(path: &Path) -> Result<Log, ReplayError> {
        let bytes = std::fs::read(path).map_err(|source| ReplayError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Log::parse(&bytes, &path.display().to_string())
    }

    /// Parses a recording; `source` names it in errors.
    pub fn parse(bytes: &[u8], source: &str) -> Result<Log, ReplayError> {
        let not_mcap = |e: mcap::McapError| ReplayError::NotMcap {
            file: source.to_string(),
            message: e.to_string(),
        };
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(ReplayError::NotMcap {
                file: source.to_string(),
                message: "it does not start with the MCAP magic bytes".into(),
            });
        }
        let lenient = mcap::read::Options::IgnoreEndMagic.into();
        // Attachments are top-level records; stop at the first damaged one (the cut).
        let mut terrain_bytes = None;
        let mut session_bytes = None;
        for record in
            mcap::read::LinearReader::new_with_options(bytes, lenient).map_err(not_mcap)?
        {
            let Ok(record) = record else { break };
            if let mcap::records::Record::Attachment { header, data, .. } = record {
                match header.name.as_str() {
                    TERRAIN_ATTACHMENT => terrain_bytes = Some(data.into_owned()),
                    SESSION_ATTACHMENT => session_bytes = Some(data.into_owned()),
                    _ => {}
                }
            }
        }
        let cut = mcap::Summary::read(bytes).ok().flatten().is_none();
        let mut messages = Vec::new();
        let mut ros2 = 0;
        for m in mcap::MessageStream::new_with_options(bytes, lenient).map_err(not_mcap)? {
            // A file cut by a crash ends in a partial chunk: keep what came before it.
            let Ok(m) = m else { break };
            // ROS 2's CDR channels (`--record-ros2`) are for ROS tools.
            if m.channel.message_encoding != "json" {
                ros2 += 1;
                continue;
            }
            if NOT_REPLAYED.contains(&m.channel.topic.as_str()) {
                continue;
            }
            let Ok(text) = std::str::from_utf8(&m.data) else {
                continue;
            };
            // Lists of points are recorded as objects (as Foxglove reads them): back to the
            // dashboard's arrays.
            let text: String = if text.contains("[{\"x\":") {
                serde_json::from_str(text)
                    .map(|v| crate::protocol::foxglove::wire(v).to_string())
                    .unwrap_or_else(|_| text.into())
            } else {
                text.into()
            };
            messages.push(Recorded {
                log_ns: m.log_time,
                topic: m.channel.topic.clone(),
                text: text.into(),
            });
        }
        let missing = |name| ReplayError::Missing {
            file: source.to_string(),
            name,
        };
        let bad = |name, message: String| ReplayError::BadAttachment {
            file: source.to_string(),
            name,
            message,
        };
        let terrain_text = terrain_bytes.ok_or_else(|| missing(TERRAIN_ATTACHMENT))?;
        let terrain_text =
            String::from_utf8(terrain_text).map_err(|e| bad(TERRAIN_ATTACHMENT, e.to_string()))?;
        let terrain = Terrain::from_json(&terrain_text, TERRAIN_ATTACHMENT, &|name| {
            Err(format!("a recording's terrain names no files ({name})"))
        })
        .map_err(|e| bad(TERRAIN_ATTACHMENT, e.to_string()))?;
        let session: serde_json::Value =
            serde_json::from_slice(&session_bytes.ok_or_else(|| missing(SESSION_ATTACHMENT))?)
                .map_err(|e| bad(SESSION_ATTACHMENT, e.to_string()))?;
        let robot = session["robot"].clone();
        if !robot.is_object() {
            return Err(bad(SESSION_ATTACHMENT, "no `robot` object".into()));
        }
        if messages.is_empty() && ros2 > 0 {
            return Err(ReplayError::Ros2Only {
                file: source.to_string(),
            });
        }
        if messages.is_empty() {
            return Err(ReplayError::Empty {
                file: source.to_string(),
            });
        }
        Ok(Log {
            source: source.to_string(),
            messages,
            terrain,
            robot,
            cut,
        })
    }

    /// Log time of the first message (ns).
    pub fn start_ns(&self) -> u64 {
        self.messages.first().map_or(0, |m| m.log_ns)
    }

    /// From the first message to the last (s).
    pub fn duration_s(&self) -> f64 {
        let end = self.messages.iter().map(|m| m.log_ns).max().unwrap_or(0);
        end.saturating_sub(self.start_ns()) as f64 * 1e-9
    }

    /// The robot's measured drive: one sample per robot measurement in `/telemetry` (its
    /// time, pose and the command in force), labelled `label` or, without one, by the
    /// recorded terrain's material under the robot (right for the embedded simulated
    /// robot, and for a real one as far as its pose and the terrain map are right).
    pub fn drive(&self, label: Option<&str>) -> Result<Drive, String> {
        let mut samples: Vec<Sample> = Vec::new();
        let mut labels = Vec::new();
        for m in self.messages.iter().filter(|m| m.topic == "/telemetry") {
            let Ok(v) = serde_json::from_str::<serde_json::Value>(&m.text) else {
                continue;
            };
            let num = |p: &str| v.pointer(p).and_then(serde_json::Value::as_f64);
            let (Some(t), Some(x), Some(y), Some(theta), Some(cv), Some(cw)) = (
                num("/robot_t"),
                num("/pose/x"),
                num("/pose/y"),
                num("/pose/yaw"),
                num("/cmd/v"),
                num("/cmd/w"),
            ) else {
                continue;
            };
            // Telemetry repeats a measurement when only the command changed.
            if samples.last().is_some_and(|s| t <= s.t) {
                continue;
            }
            samples.push(Sample {
                t,
                x,
                y,
                theta,
                v: cv,
                omega: cw,
                tilt: num("/pose/roll")
                    .zip(num("/pose/pitch"))
                    .map(|(r, p)| [r, p]),
            });
            labels.push(match label {
                Some(l) => l.to_string(),
                None => self.terrain.material_at(x, y).to_string(),
            });
        }
        if samples.is_empty() {
            return Err(format!("{}: no robot telemetry in it", self.source));
        }
        Ok(Drive {
            source: self.source.clone(),
            samples,
            labels: Some(labels),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{RecordParams, Recorder};

    fn recorded(dir: &Path, attach: bool) -> PathBuf {
        let terrain = Terrain::builtin("pad-vinyl").unwrap().unwrap();
        let robot = crate::robot::RobotDescription::storm();
        let params = RecordParams {
            attachments: if attach {
                crate::record::session_attachments(&terrain, &robot, crate::record::now_ns())
            } else {
                Vec::new()
            },
            ..RecordParams::new(dir)
        };
        let (rec, thread) = Recorder::start(params).unwrap();
        for k in 0..20u64 {
            let t = k as f64 * 0.02;
            rec.record(
                "/telemetry",
                k,
                &serde_json::json!({"type": "telemetry", "robot_t": t, "pose": {"x": 1.0 + t, "y": 1.0, "yaw": 0.0}, "cmd": {"v": 0.5, "w": 0.0}}),
            );
            rec.record("/pose", k, &serde_json::json!({"k": k}));
        }
        let stats = rec.stats().clone();
        drop(rec);
        thread.join().unwrap().unwrap();
        let path = stats.files.lock().unwrap()[0].clone();
        path
    }

    #[test]
    fn a_recording_reads_back_with_its_terrain_and_robot() {
        let dir = tempfile::tempdir().unwrap();
        let log = Log::read(&recorded(dir.path(), true)).unwrap();
        assert_eq!(log.messages.len(), 20, "/pose is not replayed");
        assert!(!log.cut);
        assert_eq!(log.terrain.name, "pad-vinyl");
        assert!(log.robot["limits"].is_object());
        let drive = log.drive(None).unwrap();
        assert_eq!(drive.samples.len(), 20);
        let labels = drive.labels.unwrap();
        assert_eq!(labels[0], log.terrain.material_at(1.0, 1.0));
        let named = log.drive(Some("vinyl")).unwrap();
        assert!(named.labels.unwrap().iter().all(|l| l == "vinyl"));
    }

    #[test]
    fn what_is_not_a_recording_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let err = Log::parse(b"{\"not\": \"mcap\"}", "x.mcap").unwrap_err();
        assert!(
            err.to_string().starts_with("x.mcap: not an MCAP file"),
            "{err}"
        );
        let err = Log::read(&dir.path().join("none.mcap")).unwrap_err();
        assert!(err.to_string().contains("cannot read"), "{err}");
        let bare = recorded(dir.path(), false);
        let err = Log::read(&bare).unwrap_err();
        assert!(
            err.to_string().contains("no `terrain.json` attachment"),
            "{err}"
        );
    }
}
