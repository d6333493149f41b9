//! A file that is a finished MCAP after every flush, so that a recording cut by `kill -9`
//! or a power cut still opens in every reader, not only ours.
//!
//! The MCAP writer (with seeking disabled, so that it builds each chunk in memory) writes
//! into [`TailFile`], which keeps the bytes in memory until a flush that its [`Commit`]
//! asked for (the recorder's, after closing a chunk). That flush writes them and, after them, a provisional end: a Data End record, a
//! Footer without a summary (`summary_start` 0) and the closing magic, all in one write at
//! the end of what is on disk. The next flush writes over that provisional end. Readers
//! that need a footer (Python's default `make_reader`, which falls back to reading the file
//! front to back when the footer names no summary) and stream readers (Foxglove's
//! `McapStreamReader`) alike read every flushed message; a cut loses only what was not yet
//! flushed. [`TailFile::close`] writes the writer's own end (Data End, summary, Footer) in
//! place of the provisional one.

use std::fs::File;
use std::io::{self, Seek, SeekFrom, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The MCAP magic that opens and closes a file.
const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];

/// The provisional end: Data End (opcode 0x0F, no CRC), Footer (opcode 0x02, no summary,
/// no summary offsets, no CRC), magic.
fn provisional_end() -> Vec<u8> {
    let mut t = Vec::with_capacity(50);
    t.push(0x0F);
    t.extend_from_slice(&4u64.to_le_bytes());
    t.extend_from_slice(&0u32.to_le_bytes());
    t.push(0x02);
    t.extend_from_slice(&20u64.to_le_bytes());
    t.extend_from_slice(&0u64.to_le_bytes());
    t.extend_from_slice(&0u64.to_le_bytes());
    t.extend_from_slice(&0u32.to_le_bytes());
    t.extend_from_slice(&MAGIC);
    t
}

/// See the module documentation.
pub struct TailFile {
    file: File,
    /// Set by [`Commit::request`]: the next flush goes to disk. The MCAP writer flushes its
    /// output more often than it finishes a chunk; those flushes keep the bytes in memory.
    wanted: Arc<AtomicBool>,
    /// Bytes of the MCAP on disk, the provisional end not counted.
    committed: u64,
    pending: Vec<u8>,
    end: Vec<u8>,
    closed: bool,
}

/// Asks a [`TailFile`] to write at its next flush (call it before `mcap::Writer::flush`).
#[derive(Clone)]
pub struct Commit(Arc<AtomicBool>);

impl Commit {
    pub fn request(&self) {
        self.0.store(true, Ordering::Release);
    }
}

impl TailFile {
    pub fn new(file: File) -> (Self, Commit) {
        let wanted = Arc::new(AtomicBool::new(false));
        let commit = Commit(wanted.clone());
        (Self::with(file, wanted), commit)
    }

    fn with(file: File, wanted: Arc<AtomicBool>) -> Self {
        Self {
            file,
            wanted,
            committed: 0,
            pending: Vec::with_capacity(1 << 16),
            end: provisional_end(),
            closed: false,
        }
    }

    /// Writes what is pending at the end of what is on disk, then (with `end`) the
    /// provisional end, in one write.
    fn commit(&mut self, end: bool) -> io::Result<()> {
        let body = self.pending.len() as u64;
        if end {
            self.pending.extend_from_slice(&self.end);
        }
        self.file.seek(SeekFrom::Start(self.committed))?;
        let written = self.file.write_all(&self.pending);
        self.pending.clear();
        written?;
        self.committed += body;
        Ok(())
    }

    /// Writes what the MCAP writer wrote since the last flush (after
    /// `mcap::Writer::finish`, its summary and footer) with no provisional end and cuts the
    /// file there. (No fsync: it cost a quarter of the recorder's throughput in the
    /// benchmark, and the operating system writes the file out soon enough.)
    pub fn close(mut self) -> io::Result<()> {
        self.closed = true;
        self.commit(false)?;
        self.file.set_len(self.committed)?;
        Ok(())
    }
}

impl Write for TailFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.pending.extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        if !self.wanted.swap(false, Ordering::AcqRel) {
            return Ok(());
        }
        self.commit(true)?;
        self.file.flush()
    }
}

impl Seek for TailFile {
    /// Only where the writer is (`SeekFrom::Current(0)`): the MCAP writer, with seeking
    /// disabled, asks no more.
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        match pos {
            SeekFrom::Current(0) => Ok(self.committed + self.pending.len() as u64),
            _ => Err(io::Error::new(
                io::ErrorKind::Unsupported,
                "a TailFile only appends",
            )),
        }
    }
}

impl Drop for TailFile {
    /// Not closed (the writer failed, a panic): what is pending still goes to disk, as a
    /// readable file.
    fn drop(&mut self) {
        if !self.closed {
            if let Err(e) = self.commit(true) {
                tracing::error!(error = %e, "a recording cut short: writing its last bytes failed");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn writer(path: &std::path::Path) -> (mcap::Writer<TailFile>, Commit) {
        let (file, commit) = TailFile::new(File::create(path).unwrap());
        let w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .disable_seeking(true)
            .create(file)
            .unwrap();
        (w, commit)
    }

    fn message(w: &mut mcap::Writer<TailFile>, channel: u16, k: u32) {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: k,
            log_time: 1_000 + u64::from(k),
            publish_time: 1_000 + u64::from(k),
        };
        w.write_to_known_channel(&header, format!("{{\"k\":{k}}}").as_bytes())
            .unwrap();
    }

    /// After every flush the file on disk is a whole MCAP (closing magic and all) holding
    /// every flushed message and none of the unflushed ones; closing it leaves a file with
    /// a summary and nothing of the provisional end.
    #[test]
    fn every_flush_leaves_a_finished_file_and_close_writes_the_summary() {
        let dir = std::env::temp_dir().join(format!("tracksight-tail-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.mcap");
        let (mut w, commit) = writer(&path);
        let schema = w.add_schema("s", "jsonschema", b"{}").unwrap();
        let channel = w
            .add_channel(schema, "/t", "json", &BTreeMap::new())
            .unwrap();
        let read = |p: &std::path::Path| {
            let bytes = std::fs::read(p).unwrap();
            assert_eq!(&bytes[bytes.len() - 8..], &MAGIC, "ends with the magic");
            let n = mcap::MessageStream::new(&bytes)
                .unwrap()
                .map(|m| m.unwrap().sequence)
                .collect::<Vec<_>>();
            (bytes, n)
        };
        for k in 0..10 {
            message(&mut w, channel, k);
        }
        commit.request();
        w.flush().unwrap();
        for k in 10..15 {
            message(&mut w, channel, k);
        }
        // A flush nobody asked for (the writer's own) keeps the bytes in memory.
        w.flush().unwrap();
        let (_, seen) = read(&path);
        assert_eq!(seen, (0..10).collect::<Vec<_>>());
        commit.request();
        w.flush().unwrap();
        let (bytes, seen) = read(&path);
        assert_eq!(seen, (0..15).collect::<Vec<_>>());
        // No summary yet: the footer says so.
        assert!(mcap::Summary::read(&bytes).unwrap().is_none());
        w.finish().unwrap();
        w.into_inner().close().unwrap();
        let (bytes, seen) = read(&path);
        assert_eq!(seen, (0..15).collect::<Vec<_>>());
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        assert_eq!(summary.stats.unwrap().message_count, 15);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
