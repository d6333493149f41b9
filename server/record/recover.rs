//! `tracksight recover FILE`: a finished copy of a recording a crash cut short. Every
//! message, attachment and metadata record up to the cut is copied, in order and with its
//! times and sequence numbers, into a new file that has the summary and indexes a clean
//! stop writes (so indexed readers, Foxglove's among them, can seek in it).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What a recovery copied.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Recovered {
    /// The finished copy.
    pub file: PathBuf,
    pub messages: u64,
    /// Messages per topic.
    pub topics: BTreeMap<String, u64>,
    pub attachments: u64,
    pub metadata: u64,
    /// Whether the input was cut (had no summary); a whole file is copied all the same.
    pub was_cut: bool,
    /// Where reading stopped, if before the end: the cut.
    pub stopped: Option<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0} is not an MCAP recording: it does not start with the MCAP magic bytes")]
    NotMcap(PathBuf),
    #[error("{0} holds no message before its cut: nothing to recover")]
    Empty(PathBuf),
    #[error("{0} exists: name another file with --out, or remove it")]
    Exists(PathBuf),
    #[error("cannot write {path}: {message}")]
    Write { path: PathBuf, message: String },
}

/// The default name of the copy: `NAME-recovered.mcap` beside `NAME.mcap`.
pub fn default_out(input: &Path) -> PathBuf {
    let stem = input
        .file_stem()
        .map_or("recording".into(), |s| s.to_string_lossy().into_owned());
    input.with_file_name(format!("{stem}-recovered.mcap"))
}

/// Copies what `input` holds up to its cut into `out` (which must not exist), finished.
pub fn recover(input: &Path, out: &Path) -> Result<Recovered, RecoverError> {
    let bytes = std::fs::read(input).map_err(|source| RecoverError::Read {
        path: input.to_path_buf(),
        source,
    })?;
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(RecoverError::NotMcap(input.to_path_buf()));
    }
    if out.exists() {
        return Err(RecoverError::Exists(out.to_path_buf()));
    }
    let write_err = |e: &dyn std::fmt::Display| RecoverError::Write {
        path: out.to_path_buf(),
        message: e.to_string(),
    };
    let was_cut = mcap::Summary::read(&bytes).ok().flatten().is_none();
    let lenient = mcap::read::Options::IgnoreEndMagic.into();
    let mut stopped = None;

    // Messages (out of the chunks) first, to know there is something to recover.
    let mut messages = Vec::new();
    match mcap::MessageStream::new_with_options(&bytes, lenient) {
        Ok(stream) => {
            for m in stream {
                match m {
                    Ok(m) => messages.push(m),
                    Err(e) => {
                        stopped = Some(e.to_string());
                        break;
                    }
                }
            }
        }
        Err(e) => stopped = Some(e.to_string()),
    }
    if messages.is_empty() {
        return Err(RecoverError::Empty(input.to_path_buf()));
    }
    // Attachments and metadata are records of their own, outside the chunks.
    let mut attachments = Vec::new();
    let mut metadata = Vec::new();
    if let Ok(records) = mcap::read::LinearReader::new_with_options(&bytes, lenient) {
        for r in records {
            match r {
                Ok(mcap::records::Record::Attachment { header, data, .. }) => {
                    attachments.push(mcap::Attachment {
                        log_time: header.log_time,
                        create_time: header.create_time,
                        name: header.name,
                        media_type: header.media_type,
                        data: std::borrow::Cow::Owned(data.into_owned()),
                    })
                }
                Ok(mcap::records::Record::Metadata(m)) => metadata.push(m),
                Ok(_) => {}
                Err(_) => break,
            }
        }
    }

    let file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(out)
        .map_err(|e| write_err(&e))?;
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library(concat!("tracksight recover ", env!("CARGO_PKG_VERSION")))
        .create(std::io::BufWriter::new(file))
        .map_err(|e| write_err(&e))?;
    let mut topics = BTreeMap::new();
    for m in &messages {
        writer.write(m).map_err(|e| write_err(&e))?;
        *topics.entry(m.channel.topic.clone()).or_insert(0) += 1;
    }
    for a in &attachments {
        writer.attach(a).map_err(|e| write_err(&e))?;
    }
    for m in &metadata {
        writer.write_metadata(m).map_err(|e| write_err(&e))?;
    }
    writer.finish().map_err(|e| write_err(&e))?;
    let inner = writer.into_inner();
    inner
        .into_inner()
        .map_err(|e| write_err(&e.error().to_string()))?
        .sync_all()
        .map_err(|e| write_err(&e))?;
    Ok(Recovered {
        file: out.to_path_buf(),
        messages: messages.len() as u64,
        topics,
        attachments: attachments.len() as u64,
        metadata: metadata.len() as u64,
        was_cut,
        stopped,
    })
}

#[cfg(test)]
mod tests;
