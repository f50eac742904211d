//! The run's metrics as a TensorBoard event file (`DIR/events.out.tfevents.*`), beside
//! metrics.jsonl, so `tensorboard --logdir runs` compares runs. The format is TensorFlow's:
//! `Event` protobufs (a `file_version` first, then one `Summary` of scalars per iteration,
//! stepped by env steps) in TFRecord framing (length, masked CRC32C of it, data, masked
//! CRC32C of that).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use prost::Message;

use super::dir::io;
use crate::{Error, IterationMetrics};

/// What every event file's name holds (TensorBoard reads the files whose names contain it).
pub const EVENTS_MARK: &str = "tfevents";

/// tensorflow/core/util/event.proto's `Event`, the fields written here.
#[derive(Clone, PartialEq, Message)]
pub struct Event {
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(string, optional, tag = "3")]
    pub file_version: Option<String>,
    #[prost(message, optional, tag = "5")]
    pub summary: Option<Summary>,
}

/// tensorflow/core/framework/summary.proto's `Summary`.
#[derive(Clone, PartialEq, Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `Summary.Value`, a scalar.
#[derive(Clone, PartialEq, Message)]
pub struct SummaryValue {
    #[prost(string, tag = "1")]
    pub tag: String,
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
}

/// The event file a run appends to.
pub struct EventFile {
    file: std::fs::File,
    path: PathBuf,
}

impl EventFile {
    /// The event file of the run in `dir`. A new run's replaces any there. A resumed run's
    /// keeps the events up to `resumed_at` env steps (its checkpoint's) and drops the later
    /// ones, which it trains again, so its curves go on without a step written twice or a
    /// jump back.
    pub fn open(dir: &Path, resumed_at: Option<u64>) -> Result<EventFile, Error> {
        let old = event_files(dir)?;
        let mut kept = Vec::new();
        if let Some(steps) = resumed_at {
            for path in &old {
                let bytes = std::fs::read(path).map_err(|e| io(path, "cannot read", e))?;
                for record in records(&bytes) {
                    let event = Event::decode(record).map_err(|e| Error::Io {
                        path: path.display().to_string(),
                        what: "cannot read the event file".into(),
                        reason: e.to_string(),
                    })?;
                    if event.file_version.is_none() && event.step as u64 <= steps {
                        frame(record, &mut kept);
                    }
                }
            }
        }
        let mut head = Vec::new();
        let version = Event {
            wall_time: now(),
            file_version: Some("brain.Event:2".into()),
            ..Event::default()
        };
        frame(&version.encode_to_vec(), &mut head);
        head.extend_from_slice(&kept);
        let path = dir.join(format!(
            "events.out.{EVENTS_MARK}.{:010}.pofd",
            now() as u64
        ));
        pofd_core::file::write_atomically(&path, &head)
            .map_err(|e| io(&path, "cannot write", e))?;
        for stale in old.iter().filter(|p| **p != path) {
            std::fs::remove_file(stale).map_err(|e| io(stale, "cannot remove", e))?;
        }
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| io(&path, "cannot open", e))?;
        Ok(EventFile { file, path })
    }

    /// Appends the iteration's scalars at its env steps.
    pub fn record(&mut self, m: &IterationMetrics) -> Result<(), Error> {
        let event = Event {
            wall_time: now(),
            step: m.env_steps as i64,
            file_version: None,
            summary: Some(Summary {
                value: scalars(m)
                    .into_iter()
                    .map(|(tag, v)| SummaryValue {
                        tag,
                        simple_value: Some(v as f32),
                    })
                    .collect(),
            }),
        };
        let mut bytes = Vec::new();
        frame(&event.encode_to_vec(), &mut bytes);
        self.file
            .write_all(&bytes)
            .map_err(|e| io(&self.path, "cannot append to", e))
    }
}

/// Every number of the metrics row, named as in metrics.jsonl and grouped as TensorBoard
/// groups tags (by what comes before the `/`): `train/` for the row's own fields,
/// `discriminator/` for D's. Absent values (no episode finished yet) are left out.
pub fn scalars(m: &IterationMetrics) -> Vec<(String, f64)> {
    let mut out = Vec::new();
    if let Ok(serde_json::Value::Object(row)) = serde_json::to_value(m) {
        flatten("train", &row, &mut out);
    }
    out
}

fn flatten(
    group: &str,
    row: &serde_json::Map<String, serde_json::Value>,
    out: &mut Vec<(String, f64)>,
) {
    for (name, value) in row {
        match value {
            serde_json::Value::Number(n) => {
                if let Some(x) = n.as_f64() {
                    out.push((format!("{group}/{name}"), x));
                }
            }
            serde_json::Value::Object(inner) => flatten(name, inner, out),
            _ => {}
        }
    }
}

/// The event files in `dir`, in name order.
fn event_files(dir: &Path) -> Result<Vec<PathBuf>, Error> {
    let entries = std::fs::read_dir(dir).map_err(|e| io(dir, "cannot list", e))?;
    let mut files: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("events.out.") && n.contains(EVENTS_MARK))
                && p.extension().is_none_or(|x| x != "partial")
        })
        .collect();
    files.sort();
    Ok(files)
}

/// One TFRecord: length, its masked CRC, the data, its masked CRC.
pub fn frame(data: &[u8], out: &mut Vec<u8>) {
    let len = (data.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
}

/// The records of a TFRecord file, up to the first that is cut short or fails its CRC (the
/// tail a crash left half-written).
pub fn records(mut bytes: &[u8]) -> Vec<&[u8]> {
    let mut out = Vec::new();
    while bytes.len() >= 12 {
        let (len_bytes, rest) = bytes.split_at(8);
        let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes")) as usize;
        let crc = u32::from_le_bytes(rest[..4].try_into().expect("4 bytes"));
        let rest = &rest[4..];
        if crc != masked_crc(len_bytes) || rest.len() < len.saturating_add(4) {
            break;
        }
        let (data, rest) = rest.split_at(len);
        if u32::from_le_bytes(rest[..4].try_into().expect("4 bytes")) != masked_crc(data) {
            break;
        }
        out.push(data);
        bytes = &rest[4..];
    }
    out
}

/// TFRecord's masked CRC32C.
fn masked_crc(data: &[u8]) -> u32 {
    let crc = crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// CRC-32C (Castagnoli), bit by bit over a 256-entry table.
fn crc32c(data: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut table = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 {
                    0x82f6_3b78 ^ (c >> 1)
                } else {
                    c >> 1
                };
                k += 1;
            }
            table[i] = c;
            i += 1;
        }
        table
    };
    let mut crc = !0u32;
    for &b in data {
        crc = TABLE[((crc ^ b as u32) & 0xff) as usize] ^ (crc >> 8);
    }
    !crc
}

fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        assert_eq!(crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn records_round_trip_and_a_cut_tail_is_left_out() {
        let mut bytes = Vec::new();
        frame(b"first", &mut bytes);
        frame(b"second record", &mut bytes);
        assert_eq!(records(&bytes), vec![&b"first"[..], &b"second record"[..]]);
        let cut = &bytes[..bytes.len() - 3];
        assert_eq!(records(cut), vec![&b"first"[..]]);
        let mut flipped = bytes.clone();
        flipped[13] ^= 1;
        assert!(records(&flipped).is_empty());
    }
}
