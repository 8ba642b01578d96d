//! Reading and writing the files the CLI exchanges: trajectory tables (CSV `t,hip,knee,ankle`
//! in s and rad, or JSON [`TrajectoryTable`]) and reference torques (CSV).

use std::io::{Read, Write};
use std::path::Path;
use thiserror::Error;

use super::limb3::ReferenceTorque;
use crate::control::spline::SplineError;
use crate::control::trajectory::{Limb3Trajectory, TrajectoryTable};

#[derive(Debug, Error)]
pub enum FileError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Csv { path: String, source: csv::Error },
    #[error("{path}: {source}")]
    Json {
        path: String,
        source: serde_json::Error,
    },
    #[error("{path}: expected columns {expected}, found {found}")]
    Header {
        path: String,
        expected: String,
        found: String,
    },
    #[error("{path}: row {row}: {message}")]
    Row {
        path: String,
        row: usize,
        message: String,
    },
    #[error("{path}: {source}")]
    Trajectory { path: String, source: SplineError },
}

fn csv_rows(path: &Path, expected: &[&str]) -> Result<Vec<Vec<f64>>, FileError> {
    let p = path.display().to_string();
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .map_err(|source| FileError::Csv {
            path: p.clone(),
            source,
        })?;
    let headers = reader
        .headers()
        .map_err(|source| FileError::Csv {
            path: p.clone(),
            source,
        })?
        .clone();
    let found: Vec<&str> = headers.iter().collect();
    if found != expected {
        return Err(FileError::Header {
            path: p,
            expected: expected.join(","),
            found: found.join(","),
        });
    }
    let mut rows = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let row = i + 2;
        let record = record.map_err(|source| FileError::Csv {
            path: p.clone(),
            source,
        })?;
        let mut values = Vec::with_capacity(expected.len());
        for (field, name) in record.iter().zip(expected) {
            let v: f64 = field.parse().map_err(|_| FileError::Row {
                path: p.clone(),
                row,
                message: format!("{name} = {field:?} is not a number"),
            })?;
            if !v.is_finite() {
                return Err(FileError::Row {
                    path: p.clone(),
                    row,
                    message: format!("{name} is not finite"),
                });
            }
            values.push(v);
        }
        rows.push(values);
    }
    Ok(rows)
}

pub const TRAJECTORY_CSV_HEADER: [&str; 4] = ["t", "hip", "knee", "ankle"];

pub fn read_trajectory_table(path: &Path) -> Result<TrajectoryTable, FileError> {
    let p = path.display().to_string();
    if path.extension().and_then(|e| e.to_str()) == Some("json") {
        let mut text = String::new();
        std::fs::File::open(path)
            .and_then(|mut f| f.read_to_string(&mut text))
            .map_err(|source| FileError::Io {
                path: p.clone(),
                source,
            })?;
        return serde_json::from_str(&text).map_err(|source| FileError::Json { path: p, source });
    }
    let rows = csv_rows(path, &TRAJECTORY_CSV_HEADER)?;
    Ok(TrajectoryTable {
        time_s: rows.iter().map(|r| r[0]).collect(),
        angles_rad: rows.iter().map(|r| [r[1], r[2], r[3]]).collect(),
    })
}

pub fn read_trajectory(path: &Path) -> Result<Limb3Trajectory, FileError> {
    let table = read_trajectory_table(path)?;
    Limb3Trajectory::from_table(&table).map_err(|source| FileError::Trajectory {
        path: path.display().to_string(),
        source,
    })
}

pub fn read_reference(path: &Path) -> Result<ReferenceTorque, FileError> {
    let rows = csv_rows(path, &ReferenceTorque::CSV_HEADER)?;
    let reference = ReferenceTorque {
        time_s: rows.iter().map(|r| r[0]).collect(),
        tau_r_nm: rows.iter().map(|r| [r[1], r[2], r[3]]).collect(),
        tau_joint_nm: rows.iter().map(|r| [r[4], r[5], r[6]]).collect(),
    };
    reference.validate().map_err(|e| FileError::Row {
        path: path.display().to_string(),
        row: 0,
        message: e.to_string(),
    })?;
    Ok(reference)
}

pub fn write_reference(path: &Path, reference: &ReferenceTorque) -> Result<(), FileError> {
    let p = path.display().to_string();
    let mut w = csv::Writer::from_path(path).map_err(|source| FileError::Csv {
        path: p.clone(),
        source,
    })?;
    let csv_err = |source| FileError::Csv {
        path: p.clone(),
        source,
    };
    w.write_record(ReferenceTorque::CSV_HEADER)
        .map_err(csv_err)?;
    for i in 0..reference.time_s.len() {
        let (a, b) = (reference.tau_r_nm[i], reference.tau_joint_nm[i]);
        let row = [reference.time_s[i], a[0], a[1], a[2], b[0], b[1], b[2]];
        w.write_record(row.iter().map(|v| format!("{v:e}")))
            .map_err(|source| FileError::Csv {
                path: p.clone(),
                source,
            })?;
    }
    w.flush()
        .map_err(|source| FileError::Io { path: p, source })
}

/// Writes one CSV row of numbers in shortest round-trip form.
pub fn write_number_row<W: Write>(
    w: &mut csv::Writer<W>,
    values: &[f64],
) -> Result<(), csv::Error> {
    w.write_record(values.iter().map(|v| v.to_string()))
}
