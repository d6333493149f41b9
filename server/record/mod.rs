//! Recording to MCAP (the robotics log format Foxglove and ROS 2 read): JSON messages with
//! JSON schemas, one channel per topic, written on a thread of their own behind a bounded
//! queue so that a slow disk never delays the control path (a full queue drops the message
//! and counts it). Files rotate by size and duration; chunks are built in memory and closed
//! and flushed every `flush_every`, each flush leaving a finished file on disk
//! ([`tail::TailFile`]), so a process killed with `kill -9` loses at most the chunk in
//! memory and every reader opens what it left; a clean stop writes the summary.

pub mod recover;
pub mod ros2;
pub mod tail;

use std::collections::BTreeMap;
use std::fs::File;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tail::{Commit, TailFile};

/// Every topic the server records, with the JSON schema generated from its wire type. The
/// JSON messages are the websocket's (`type` kept); `/pose` repeats the robot's pose as
/// Foxglove's `foxglove.PoseInFrame`, which its 3D panel shows without configuration.
pub use crate::protocol::schema::{topics, Topic};

/// Tunables of the recorder.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordParams {
    /// Folder the files go to (created if missing).
    pub dir: PathBuf,
    /// Start a new file past this many bytes of messages. Default 256 MiB.
    pub max_bytes: u64,
    /// Start a new file after this long. Default 30 min.
    pub max_duration: Duration,
    /// Close the chunk and flush at least this often. Default 1 s.
    pub flush_every: Duration,
    /// Messages the queue holds before it drops. Default 16384.
    pub queue: usize,
    /// Written at the start of every file, so that each one stands alone: by the server,
    /// the terrain (`terrain.json`) and the session (`session.json`: robot, server).
    pub attachments: Vec<Attached>,
    /// Written at the start of every file as the MCAP metadata record `session` (robot,
    /// terrain, server, bridge, start), what Foxglove shows of a file.
    pub metadata: BTreeMap<String, String>,
    /// ROS 2 channels (`ros2msg` schemas, CDR messages) besides or instead of the JSON ones.
    pub ros2: ros2::Ros2Record,
    /// `/cmd_vel` is `geometry_msgs/msg/TwistStamped` (as `--ros-cmd-type twist-stamped`
    /// sends it), else `Twist`.
    pub cmd_stamped: bool,
    /// `/imu` is written: the robot sends its attitude (every link but a rosbridge one
    /// without `--ros-imu-topic`).
    pub imu: bool,
}

/// A file written into each recording (an MCAP attachment).
#[derive(Debug, Clone, PartialEq)]
pub struct Attached {
    pub name: String,
    pub media_type: String,
    pub data: Vec<u8>,
}

/// Name of the attachment holding the terrain file.
pub const TERRAIN_ATTACHMENT: &str = "terrain.json";
/// Name of the attachment holding `{"format": "tracksight-session", "version": 1, "server",
/// "robot", "started_ns"}`.
pub const SESSION_ATTACHMENT: &str = "session.json";

/// Name of the metadata record each file starts with.
pub const SESSION_METADATA: &str = "session";

/// The `session` metadata record of a server's recording: what it drives, where, how, and
/// what it took the world to be (`world`: "live map, nothing known beyond what the robot
/// has seen" or "terrain disaster-site").
pub fn session_metadata(
    terrain: &crate::terrain::Terrain,
    robot: &crate::robot::RobotDescription,
    bridge: &str,
    world: &str,
    started_ns: u64,
) -> BTreeMap<String, String> {
    [
        (
            "server",
            concat!("tracksight ", env!("CARGO_PKG_VERSION")).to_string(),
        ),
        ("robot", robot.name.clone()),
        ("terrain", terrain.name.clone()),
        ("bridge", bridge.to_string()),
        ("world", world.to_string()),
        ("started_ns", started_ns.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// The attachments a server's recording carries: its terrain and robot, and the server
/// clock's zero on the wall clock (`started_ns`, ns), which its times count from.
pub fn session_attachments(
    terrain: &crate::terrain::Terrain,
    robot: &crate::robot::RobotDescription,
    started_ns: u64,
) -> Vec<Attached> {
    let session = serde_json::json!({
        "format": "tracksight-session",
        "version": 1,
        "server": concat!("tracksight ", env!("CARGO_PKG_VERSION")),
        "robot": robot,
        "started_ns": started_ns,
    });
    vec![
        Attached {
            name: TERRAIN_ATTACHMENT.into(),
            media_type: "application/json".into(),
            data: terrain.to_file_json().to_string().into_bytes(),
        },
        Attached {
            name: SESSION_ATTACHMENT.into(),
            media_type: "application/json".into(),
            data: session.to_string().into_bytes(),
        },
    ]
}

impl RecordParams {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self {
            dir: dir.into(),
            max_bytes: 256 << 20,
            max_duration: Duration::from_secs(30 * 60),
            flush_every: Duration::from_secs(1),
            queue: 16384,
            attachments: Vec::new(),
            metadata: BTreeMap::new(),
            ros2: ros2::Ros2Record::Off,
            cmd_stamped: false,
            imu: true,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot record to {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("MCAP writer: {0}")]
    Mcap(#[from] mcap::McapError),
}

/// What the recorder has done, readable from any thread.
#[derive(Debug, Default)]
pub struct RecordStats {
    pub written: AtomicU64,
    pub dropped: AtomicU64,
    pub files: Mutex<Vec<PathBuf>>,
    /// Why the recorder thread stopped writing (a full disk, a removed folder), if it did.
    pub failed: Mutex<Option<String>>,
    /// Set by [`Recorder::close`]: write what is queued, finish the file, stop.
    closing: std::sync::atomic::AtomicBool,
}

struct Entry {
    /// A JSON topic's index in [`topics`], or past them a ROS 2 channel's.
    topic: usize,
    /// CDR bytes, written as they are (else JSON, rewritten to the recording's form).
    raw: bool,
    log_ns: u64,
    publish_ns: u64,
    data: Vec<u8>,
}

/// A handle to the recorder thread; clone it freely. Dropping the last handle (or
/// [`Recorder::finish`]) ends the file cleanly.
#[derive(Clone)]
pub struct Recorder {
    tx: SyncSender<Entry>,
    stats: Arc<RecordStats>,
    ros2: ros2::Ros2Record,
    cmd_stamped: bool,
    imu: bool,
}

pub use crate::clock::now_ns;

/// `YYYYMMDD-HHMMSS` in UTC for a file name.
fn stamp(ns: u64) -> String {
    let secs = (ns / 1_000_000_000) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil from days (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

struct Open {
    path: PathBuf,
    writer: mcap::Writer<TailFile>,
    commit: Commit,
    /// Per entry topic (JSON, then ROS 2), its channel, if this file has it.
    channels: Vec<Option<u16>>,
    sequence: Vec<u32>,
    bytes: u64,
    opened: Instant,
}

fn open(params: &RecordParams, index: usize, stats: &RecordStats) -> Result<Open, RecordError> {
    let dir = &params.dir;
    let path = dir.join(format!("tracksight-{}-{index:03}.mcap", stamp(now_ns())));
    let file = File::create(&path).map_err(|source| RecordError::Io {
        path: path.clone(),
        source,
    })?;
    let (file, commit) = TailFile::new(file);
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        // `ros2` only when every channel is ROS 2's (what `ros2 bag` requires of a file).
        .profile(if params.ros2.json() { "" } else { "ros2" })
        .library(concat!("tracksight ", env!("CARGO_PKG_VERSION")))
        // Each chunk built in memory and written whole (see `tail`).
        .disable_seeking(true)
        .create(file)?;
    let mut channels = Vec::with_capacity(entry_topics());
    for t in topics() {
        channels.push(if params.ros2.json() {
            let schema = writer.add_schema(t.schema_name, "jsonschema", t.schema.as_bytes())?;
            Some(writer.add_channel(schema, t.name, "json", &BTreeMap::new())?)
        } else {
            None
        });
    }
    for c in ros2::Channel::ALL {
        channels.push(if params.ros2.ros2() {
            let datatype = c.datatype(params.cmd_stamped);
            let text = ros2::definition(datatype);
            let schema = writer.add_schema(datatype, "ros2msg", text.as_bytes())?;
            Some(writer.add_channel(schema, c.topic(), "cdr", &BTreeMap::new())?)
        } else {
            None
        });
    }
    let at = now_ns();
    for a in &params.attachments {
        writer.attach(&mcap::Attachment {
            log_time: at,
            create_time: at,
            name: a.name.clone(),
            media_type: a.media_type.clone(),
            data: std::borrow::Cow::Borrowed(&a.data),
        })?;
    }
    if !params.metadata.is_empty() {
        writer.write_metadata(&mcap::records::Metadata {
            name: SESSION_METADATA.into(),
            metadata: params.metadata.clone(),
        })?;
    }
    commit.request();
    writer.flush()?;
    if let Ok(mut files) = stats.files.lock() {
        files.push(path.clone());
    }
    Ok(Open {
        path,
        writer,
        commit,
        channels,
        sequence: vec![0; entry_topics()],
        bytes: 0,
        opened: Instant::now(),
    })
}

/// How many topics an entry can be on: the JSON ones, then the ROS 2 ones.
fn entry_topics() -> usize {
    topics().len() + ros2::Channel::ALL.len()
}

/// Finishes a file: the writer's summary and footer in place of the provisional end.
fn close(open: Open) -> Result<(), RecordError> {
    let Open {
        path, mut writer, ..
    } = open;
    writer.finish()?;
    writer
        .into_inner()
        .close()
        .map_err(|source| RecordError::Io { path, source })
}

impl Recorder {
    /// Starts the recorder thread; the first file is open when this returns.
    pub fn start(
        params: RecordParams,
    ) -> Result<(Recorder, std::thread::JoinHandle<Result<(), RecordError>>), RecordError> {
        std::fs::create_dir_all(&params.dir).map_err(|source| RecordError::Io {
            path: params.dir.clone(),
            source,
        })?;
        let stats = Arc::new(RecordStats::default());
        let (ros2, cmd_stamped, imu) = (params.ros2, params.cmd_stamped, params.imu);
        let mut current = open(&params, 0, &stats)?;
        let (tx, rx) = mpsc::sync_channel::<Entry>(params.queue.max(1));
        let thread_stats = stats.clone();
        let dir = params.dir.clone();
        let handle = std::thread::Builder::new()
            .name("tracksight-recorder".into())
            .spawn(move || -> Result<(), RecordError> {
                let failed = thread_stats.clone();
                let run = move || -> Result<(), RecordError> {
                    let mut index = 0;
                    let mut flushed = Instant::now();
                    loop {
                        let closing = thread_stats.closing.load(Ordering::Acquire);
                        let wait = if closing {
                            Duration::ZERO
                        } else {
                            params
                                .flush_every
                                .saturating_sub(flushed.elapsed())
                                .min(Duration::from_millis(100))
                        };
                        match rx.recv_timeout(wait) {
                            Ok(e) => {
                                let Some(channel_id) = current.channels[e.topic] else {
                                    continue;
                                };
                                let header = mcap::records::MessageHeader {
                                    channel_id,
                                    sequence: current.sequence[e.topic],
                                    log_time: e.log_ns,
                                    publish_time: e.publish_ns,
                                };
                                current.sequence[e.topic] =
                                    current.sequence[e.topic].wrapping_add(1);
                                let data = if e.raw {
                                    std::borrow::Cow::Borrowed(e.data.as_slice())
                                } else {
                                    crate::protocol::foxglove::message_text(&e.data)
                                };
                                current.writer.write_to_known_channel(&header, &data)?;
                                current.bytes += data.len() as u64;
                                thread_stats.written.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(RecvTimeoutError::Timeout) if !closing => {}
                            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => {
                                return close(current);
                            }
                        }
                        if flushed.elapsed() >= params.flush_every {
                            current.commit.request();
                            current.writer.flush()?;
                            flushed = Instant::now();
                        }
                        if current.bytes >= params.max_bytes
                            || current.opened.elapsed() >= params.max_duration
                        {
                            index += 1;
                            close(std::mem::replace(
                                &mut current,
                                open(&params, index, &thread_stats)?,
                            ))?;
                        }
                    }
                };
                let result = run();
                if let Err(e) = &result {
                    tracing::error!(error = %e, "recording failed: nothing more is written");
                    if let Ok(mut f) = failed.failed.lock() {
                        *f = Some(e.to_string());
                    }
                }
                result
            })
            .map_err(|source| RecordError::Io { path: dir, source })?;
        Ok((
            Recorder {
                tx,
                stats,
                ros2,
                cmd_stamped,
                imu,
            },
            handle,
        ))
    }

    /// Queues `value` (serialised to JSON in the recording's form,
    /// [`crate::protocol::foxglove::message`]) on `topic`, published at `publish_ns`; never
    /// blocks. Returns false, and counts it, if the queue was full, the topic unknown or
    /// the recorder gone.
    pub fn record(&self, topic: &str, publish_ns: u64, value: &impl serde::Serialize) -> bool {
        if !self.ros2.json() {
            return false;
        }
        let Some(index) = topics().iter().position(|t| t.name == topic) else {
            self.stats.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        };
        // Serialised here, rewritten to the recording's form on the writer's thread.
        let data = serde_json::to_vec(value).unwrap_or_default();
        self.queue(index, false, publish_ns, data)
    }

    /// Whether the recording has ROS 2 channels (so callers build their messages only
    /// then).
    pub fn ros2(&self) -> bool {
        self.ros2.ros2()
    }

    /// Whether `/cmd_vel` is `TwistStamped`.
    pub fn cmd_stamped(&self) -> bool {
        self.cmd_stamped
    }

    /// Whether `/imu` is written (the robot sends its attitude).
    pub fn imu(&self) -> bool {
        self.imu
    }

    /// Queues a ROS 2 message on its channel (CDR-encoded here), published at
    /// `publish_ns`; never blocks. False without ROS 2 channels; false and counted when
    /// the queue is full or the message does not encode.
    pub fn record_ros2(
        &self,
        channel: ros2::Channel,
        publish_ns: u64,
        message: &impl serde::Serialize,
    ) -> bool {
        if !self.ros2.ros2() {
            return false;
        }
        match ros2::encode(message) {
            Ok(data) => self.queue(topics().len() + channel.index(), true, publish_ns, data),
            Err(e) => {
                tracing::warn!(topic = channel.topic(), error = %e, "a ROS 2 message did not encode");
                self.stats.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    fn queue(&self, topic: usize, raw: bool, publish_ns: u64, data: Vec<u8>) -> bool {
        let entry = Entry {
            topic,
            raw,
            log_ns: now_ns(),
            publish_ns,
            data,
        };
        match self.tx.try_send(entry) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.stats.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    pub fn stats(&self) -> &Arc<RecordStats> {
        &self.stats
    }

    /// Asks the recorder to write what is queued, finish the file (its summary) and stop,
    /// even while other handles are alive; later messages are dropped and counted.
    pub fn close(&self) {
        self.stats.closing.store(true, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn read(path: &Path) -> Vec<(String, u32, serde_json::Value)> {
        let bytes = std::fs::read(path).unwrap();
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (
                    m.channel.topic.clone(),
                    m.sequence,
                    serde_json::from_slice(&m.data).unwrap(),
                )
            })
            .collect()
    }

    #[test]
    fn records_every_topic_and_reads_back_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let (rec, thread) = Recorder::start(RecordParams::new(dir.path())).unwrap();
        for k in 0..100u64 {
            for t in topics() {
                assert!(rec.record(
                    t.name,
                    k * 1_000_000,
                    &serde_json::json!({"k": k, "topic": t.name})
                ));
            }
        }
        assert!(!rec.record("/nope", 0, &1));
        let stats = rec.stats().clone();
        drop(rec);
        thread.join().unwrap().unwrap();
        assert_eq!(
            stats.written.load(Ordering::Relaxed),
            100 * topics().len() as u64
        );
        assert_eq!(stats.dropped.load(Ordering::Relaxed), 1);
        let files = stats.files.lock().unwrap().clone();
        assert_eq!(files.len(), 1);
        let msgs = read(&files[0]);
        assert_eq!(msgs.len(), 100 * topics().len());
        for t in topics() {
            let of: Vec<_> = msgs.iter().filter(|m| m.0 == t.name).collect();
            assert_eq!(of.len(), 100);
            for (k, m) in of.iter().enumerate() {
                assert_eq!(m.1 as usize, k);
                assert_eq!(m.2["k"], k as u64);
            }
        }
    }

    /// What a `kill -9` leaves: the file as it is on disk while the recorder runs. Every
    /// message queued before the last flush reads back; the summary is missing.
    #[test]
    fn a_file_cut_off_mid_recording_reads_back_up_to_the_last_flush() {
        let dir = tempfile::tempdir().unwrap();
        let (rec, thread) = Recorder::start(RecordParams {
            flush_every: Duration::from_millis(50),
            ..RecordParams::new(dir.path())
        })
        .unwrap();
        for k in 0..500u64 {
            rec.record("/telemetry", k, &serde_json::json!({"k": k}));
        }
        // Wait (for the flush that follows the last write) until the file holds them all.
        let path = rec.stats().files.lock().unwrap()[0].clone();
        let deadline = Instant::now() + Duration::from_secs(10);
        let cut = loop {
            let bytes = std::fs::read(&path).unwrap();
            let n = mcap::MessageStream::new(&bytes)
                .unwrap()
                .take_while(|m| m.is_ok())
                .count();
            if n == 500 {
                break bytes;
            }
            assert!(Instant::now() < deadline, "only {n} of 500 on disk");
            std::thread::sleep(Duration::from_millis(20));
        };
        // More messages that will not have been flushed when the file is cut.
        for k in 500..510u64 {
            rec.record("/telemetry", k, &serde_json::json!({"k": k}));
        }
        let copy = dir.path().join("cut.mcap");
        std::fs::write(&copy, &cut).unwrap();
        let got: Vec<u64> = mcap::MessageStream::new(&cut)
            .unwrap()
            .map_while(|m| m.ok())
            .map(|m| {
                serde_json::from_slice::<serde_json::Value>(&m.data).unwrap()["k"]
                    .as_u64()
                    .unwrap()
            })
            .collect();
        assert_eq!(got, (0..500).collect::<Vec<_>>());
        drop(rec);
        thread.join().unwrap().unwrap();
        // The cleanly finished file has all 510 and its summary.
        assert_eq!(read(&path).len(), 510);
        let bytes = std::fs::read(&path).unwrap();
        assert!(mcap::Summary::read(&bytes).unwrap().is_some());
    }

    #[test]
    fn rotates_by_size() {
        let dir = tempfile::tempdir().unwrap();
        let (rec, thread) = Recorder::start(RecordParams {
            max_bytes: 10_000,
            ..RecordParams::new(dir.path())
        })
        .unwrap();
        let big = "x".repeat(1000);
        for k in 0..50 {
            rec.record("/telemetry", k, &big);
        }
        let stats = rec.stats().clone();
        drop(rec);
        thread.join().unwrap().unwrap();
        let files = stats.files.lock().unwrap().clone();
        assert!(files.len() >= 4, "{files:?}");
        let total: usize = files.iter().map(|f| read(f).len()).sum();
        assert_eq!(total, 50);
        assert!(files[0]
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("tracksight-20"));
    }

    #[test]
    fn a_recorder_that_cannot_write_says_why() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("gone");
        let (rec, thread) = Recorder::start(RecordParams {
            max_bytes: 2_000,
            ..RecordParams::new(&sub)
        })
        .unwrap();
        // The folder goes (a removed drive): the next file cannot be created.
        std::fs::remove_dir_all(&sub).unwrap();
        let big = "x".repeat(1000);
        for k in 0..20 {
            rec.record("/telemetry", k, &big);
        }
        let stats = rec.stats().clone();
        drop(rec);
        let err = thread.join().unwrap().unwrap_err();
        let said = stats.failed.lock().unwrap().clone().unwrap();
        assert_eq!(said, err.to_string());
        assert!(said.contains("gone"), "{said}");
    }

    #[test]
    fn a_quaternion_for_a_yaw() {
        let p = crate::geom::Pose {
            x: 1.0,
            y: 2.0,
            z: 0.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let v = serde_json::to_value(crate::protocol::PoseInFrame::of(1_500_000_000, &p)).unwrap();
        assert!((v["pose"]["orientation"]["z"].as_f64().unwrap() - 0.5f64.sqrt()).abs() < 1e-12);
        assert_eq!(v["timestamp"]["sec"], 1);
        assert_eq!(v["timestamp"]["nsec"], 500_000_000);
        assert_eq!(stamp(0), "19700101-000000");
        assert_eq!(stamp(1_765_584_000 * 1_000_000_000), "20251213-000000");
    }
}
