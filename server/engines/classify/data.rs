//! Reading labelled drives: the terrain CSV of DESIGN.md (`t,x,y,theta,v,omega`, optional
//! `roll,pitch` and `label`, columns in any order, extra columns ignored). Pure: the caller reads
//! the file.

use std::path::{Path, PathBuf};

/// One sample of a drive: the robot's pose and its measured motion (track encoders).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub v: f64,
    pub omega: f64,
    /// The robot's attitude `[roll, pitch]` (rad), where measured.
    pub tilt: Option<[f64; 2]>,
}

/// One drive read from a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Drive {
    /// Where it came from (for messages).
    pub source: String,
    pub samples: Vec<Sample>,
    /// The label of each sample, if the file has a `label` column.
    pub labels: Option<Vec<String>>,
}

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not CSV: {message}")]
    Csv { path: PathBuf, message: String },
    #[error("{path}: the header has no `{column}` column (expected t,x,y,theta,v,omega and optionally label)")]
    MissingColumn { path: PathBuf, column: &'static str },
    #[error("{path} line {line}: `{column}` is {value:?}, not a finite number")]
    BadNumber {
        path: PathBuf,
        line: u64,
        column: &'static str,
        value: String,
    },
    #[error("{path} line {line}: t = {t} does not increase (previous {previous})")]
    TimeBackwards {
        path: PathBuf,
        line: u64,
        t: f64,
        previous: f64,
    },
    #[error("{path} line {line}: empty label")]
    EmptyLabel { path: PathBuf, line: u64 },
    #[error("{path}: a `{has}` column needs a `{missing}` column beside it")]
    HalfTilt {
        path: PathBuf,
        has: &'static str,
        missing: &'static str,
    },
    #[error("{path}: no samples")]
    Empty { path: PathBuf },
}

const COLUMNS: [&str; 6] = ["t", "x", "y", "theta", "v", "omega"];

/// Parses terrain CSV text; `path` only names it in errors.
pub fn parse_csv(text: &str, path: &Path) -> Result<Drive, DataError> {
    let csv_err = |e: csv::Error| DataError::Csv {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(false)
        .from_reader(text.trim_start_matches('\u{feff}').as_bytes());
    let header = reader.headers().map_err(csv_err)?.clone();
    let find = |name: &str| header.iter().position(|h| h.eq_ignore_ascii_case(name));
    let mut idx = [0usize; 6];
    for (k, c) in COLUMNS.iter().enumerate() {
        idx[k] = find(c).ok_or(DataError::MissingColumn {
            path: path.to_path_buf(),
            column: c,
        })?;
    }
    let label_idx = find("label");
    let tilt_idx = match (find("roll"), find("pitch")) {
        (Some(r), Some(p)) => Some((r, p)),
        (None, None) => None,
        (r, _) => {
            let (has, missing) = if r.is_some() {
                ("roll", "pitch")
            } else {
                ("pitch", "roll")
            };
            return Err(DataError::HalfTilt {
                path: path.to_path_buf(),
                has,
                missing,
            });
        }
    };
    let mut samples = Vec::new();
    let mut labels = label_idx.map(|_| Vec::new());
    for rec in reader.records() {
        let rec = rec.map_err(csv_err)?;
        let line = rec.position().map_or(0, |p| p.line());
        let number = |i: usize, column: &'static str| {
            let raw = rec.get(i).unwrap_or("");
            raw.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| DataError::BadNumber {
                    path: path.to_path_buf(),
                    line,
                    column,
                    value: raw.to_string(),
                })
        };
        let mut v = [0.0; 6];
        for k in 0..6 {
            v[k] = number(idx[k], COLUMNS[k])?;
        }
        let tilt = match tilt_idx {
            Some((r, p)) => Some([number(r, "roll")?, number(p, "pitch")?]),
            None => None,
        };
        if let Some(prev) = samples.last().map(|s: &Sample| s.t) {
            if v[0] <= prev {
                return Err(DataError::TimeBackwards {
                    path: path.to_path_buf(),
                    line,
                    t: v[0],
                    previous: prev,
                });
            }
        }
        samples.push(Sample {
            t: v[0],
            x: v[1],
            y: v[2],
            theta: v[3],
            v: v[4],
            omega: v[5],
            tilt,
        });
        if let (Some(li), Some(ls)) = (label_idx, labels.as_mut()) {
            let l = rec.get(li).unwrap_or("").to_string();
            if l.is_empty() {
                return Err(DataError::EmptyLabel {
                    path: path.to_path_buf(),
                    line,
                });
            }
            ls.push(l);
        }
    }
    if samples.is_empty() {
        return Err(DataError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(Drive {
        source: path.display().to_string(),
        samples,
        labels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_contract_in_any_column_order_and_names_what_is_wrong() {
        let p = Path::new("d.csv");
        let d = parse_csv(
            "label,t,x,y,theta,v,omega,extra\nvinyl,0.0,1,2,3.1,0.2,0.1,z\nvinyl,0.02,1.01,2,3.1,0.2,0.1,z\n",
            p,
        )
        .unwrap();
        assert_eq!(d.samples.len(), 2);
        assert_eq!(d.samples[1].x, 1.01);
        assert_eq!(
            d.labels.as_deref(),
            Some(&["vinyl".to_string(), "vinyl".into()][..])
        );
        let unlabelled = parse_csv("t,x,y,theta,v,omega\n0,0,0,0,0,0\n", p).unwrap();
        assert_eq!(unlabelled.labels, None);
        let msg = |t: &str| parse_csv(t, p).unwrap_err().to_string();
        assert!(msg("t,x,y,v,omega\n0,0,0,0,0\n").contains("no `theta` column"));
        assert!(msg("t,x,y,theta,v,omega\n0,0,0,0,zz,0\n").contains("line 2: `v` is \"zz\""));
        assert!(msg("t,x,y,theta,v,omega\n0,0,0,0,NaN,0\n").contains("not a finite number"));
        assert!(
            msg("t,x,y,theta,v,omega\n1,0,0,0,0,0\n0.5,0,0,0,0,0\n").contains("does not increase")
        );
        assert!(msg("t,x,y,theta,v,omega\n").contains("no samples"));
        assert!(msg("t,x,y,theta,v,omega\n0,0,0\n").contains("not CSV"));
        assert!(msg("t,x,y,theta,v,omega,label\n0,0,0,0,0,0,\n").contains("empty label"));
        // Attitude is optional, both angles or neither.
        let tilted =
            parse_csv("t,x,y,theta,v,omega,pitch,roll\n0,0,0,0,0,0,0.2,-0.1\n", p).unwrap();
        assert_eq!(tilted.samples[0].tilt, Some([-0.1, 0.2]));
        assert_eq!(unlabelled.samples[0].tilt, None);
        assert!(msg("t,x,y,theta,v,omega,roll\n0,0,0,0,0,0,0\n")
            .contains("a `roll` column needs a `pitch` column"));
        assert!(
            msg("t,x,y,theta,v,omega,roll,pitch\n0,0,0,0,0,0,0,x\n").contains("`pitch` is \"x\"")
        );
    }
}
