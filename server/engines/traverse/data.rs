//! Labelled samples and the dataset file (`samples.tsv1` in the folder `collect` writes):
//! the 6-byte magic `TSTV1\n`, one line of JSON (the header: camera size, count, what
//! made it), then per sample a label byte (1 traversable, 0 not), roll and pitch (f32 LE,
//! rad) and the depth image (u16 LE mm, row-major, 0 = no return). Raw values, so a model
//! with another normalisation or downsampling trains on the same file.

use serde::{Deserialize, Serialize};

const MAGIC: &[u8; 6] = b"TSTV1\n";
/// The dataset file's name in a dataset folder.
pub const FILE: &str = "samples.tsv1";

/// One labelled sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub traversable: bool,
    /// The robot's roll and pitch at rest before the drive (rad).
    pub roll: f32,
    pub pitch: f32,
    /// The depth image (mm), `width x height`.
    pub depth_mm: Vec<u16>,
}

/// What the header records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub width: usize,
    pub height: usize,
    pub count: usize,
    /// The terrains the samples came from, and anything else the collector noted.
    #[serde(default)]
    pub source: serde_json::Value,
}

/// A dataset: samples of one image size.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    pub width: usize,
    pub height: usize,
    pub samples: Vec<Sample>,
    pub source: serde_json::Value,
}

/// A dataset file that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("not a tracksight traversability dataset (it starts with \"TSTV1\")")]
    Magic,
    #[error("dataset header: {0}")]
    Header(String),
    #[error("dataset is cut short: {got} of {count} samples")]
    Short { got: usize, count: usize },
    #[error("sample {index}: label byte {byte} is neither 0 nor 1")]
    Label { index: usize, byte: u8 },
}

impl Dataset {
    /// Samples labelled traversable and not.
    pub fn balance(&self) -> (usize, usize) {
        let pos = self.samples.iter().filter(|s| s.traversable).count();
        (pos, self.samples.len() - pos)
    }

    pub fn encode(&self) -> Vec<u8> {
        let header = Header {
            width: self.width,
            height: self.height,
            count: self.samples.len(),
            source: self.source.clone(),
        };
        let mut b = super::file_start(MAGIC, &header);
        for s in &self.samples {
            b.push(s.traversable as u8);
            b.extend(s.roll.to_le_bytes());
            b.extend(s.pitch.to_le_bytes());
            for d in &s.depth_mm {
                b.extend(d.to_le_bytes());
            }
        }
        b
    }

    pub fn decode(b: &[u8]) -> Result<Dataset, DataError> {
        let (h, body): (Header, _) = super::read_file(b, MAGIC)
            .ok_or(DataError::Magic)?
            .map_err(DataError::Header)?;
        if h.width == 0 || h.height == 0 || h.width * h.height > 1 << 22 {
            return Err(DataError::Header(format!(
                "image size {} x {} is not a depth camera's",
                h.width, h.height
            )));
        }
        let rec = 9 + 2 * h.width * h.height;
        let got = body.len() / rec;
        if got < h.count {
            return Err(DataError::Short {
                got,
                count: h.count,
            });
        }
        let mut samples = Vec::with_capacity(h.count);
        for (index, r) in body.chunks_exact(rec).take(h.count).enumerate() {
            let traversable = match r[0] {
                0 => false,
                1 => true,
                byte => return Err(DataError::Label { index, byte }),
            };
            let f = |i: usize| f32::from_le_bytes([r[i], r[i + 1], r[i + 2], r[i + 3]]);
            samples.push(Sample {
                traversable,
                roll: f(1),
                pitch: f(5),
                depth_mm: r[9..]
                    .chunks_exact(2)
                    .map(|c| u16::from_le_bytes([c[0], c[1]]))
                    .collect(),
            });
        }
        Ok(Dataset {
            width: h.width,
            height: h.height,
            samples,
            source: h.source,
        })
    }
}
