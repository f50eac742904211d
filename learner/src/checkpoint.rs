//! Checkpoints: learner state in one file, written atomically (temporary file, fsync, rename)
//! so a crash never leaves a torn checkpoint behind.
//!
//! Layout: `b"POFDCKPT"`, format u32, then three length-prefixed (u64) sections: metadata as
//! JSON, the policy weights buffer, the optimizer state.

use std::io::Write;
use std::path::Path;

use pofd_core::normalizer::RunningMoments;
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::config::TrainConfig;

const MAGIC: &[u8; 8] = b"POFDCKPT";
const FORMAT: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub config: TrainConfig,
    pub iteration: usize,
    pub env_steps: u64,
    pub policy_version: u64,
    pub recent_returns: Vec<f64>,
    pub reward_moments: Option<RunningMoments>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    pub meta: CheckpointMeta,
    /// A `PolicyWeights` buffer.
    pub weights: Vec<u8>,
    pub optimizer: Vec<u8>,
}

impl Checkpoint {
    pub fn to_bytes(&self) -> Vec<u8> {
        let meta = serde_json::to_vec(&self.meta).expect("metadata serialises");
        let mut b = Vec::with_capacity(32 + meta.len() + self.weights.len() + self.optimizer.len());
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&FORMAT.to_le_bytes());
        for section in [&meta, &self.weights, &self.optimizer] {
            b.extend_from_slice(&(section.len() as u64).to_le_bytes());
            b.extend_from_slice(section);
        }
        b
    }

    pub fn from_bytes(bytes: &[u8], path: &str) -> Result<Checkpoint, Error> {
        let bad = |reason: String| Error::Checkpoint {
            path: path.to_string(),
            reason,
        };
        if bytes.len() < 12 || &bytes[..8] != MAGIC {
            return Err(bad("not a pofd checkpoint (bad magic)".into()));
        }
        let format = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if format != FORMAT {
            return Err(bad(format!(
                "checkpoint format {format}, this pofd reads {FORMAT}"
            )));
        }
        let mut at = 12;
        let mut section = || -> Result<&[u8], Error> {
            let len = bytes
                .get(at..at + 8)
                .map(|s| u64::from_le_bytes(s.try_into().expect("8 bytes")) as usize)
                .ok_or_else(|| bad(format!("truncated at byte {at}")))?;
            let s = bytes
                .get(at + 8..at + 8 + len)
                .ok_or_else(|| bad(format!("truncated: section at byte {at} needs {len} bytes")))?;
            at += 8 + len;
            Ok(s)
        };
        let meta = section()?;
        let weights = section()?.to_vec();
        let optimizer = section()?.to_vec();
        let meta: CheckpointMeta =
            serde_json::from_slice(meta).map_err(|e| bad(format!("metadata: {e}")))?;
        Ok(Checkpoint {
            meta,
            weights,
            optimizer,
        })
    }

    pub fn save(&self, path: &Path) -> Result<(), Error> {
        let io = |e: std::io::Error| Error::Checkpoint {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        let tmp = path.with_extension("ckpt.tmp");
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(&self.to_bytes()).map_err(io)?;
        f.sync_all().map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)?;
        Ok(())
    }

    pub fn load(path: &Path) -> Result<Checkpoint, Error> {
        let bytes = std::fs::read(path).map_err(|e| Error::Checkpoint {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Checkpoint::from_bytes(&bytes, &path.display().to_string())
    }
}
