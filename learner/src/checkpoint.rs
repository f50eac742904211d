//! Checkpoints: learner state in one file, written atomically (temporary file, fsync, rename)
//! so a crash never leaves a torn checkpoint behind.
//!
//! Layout: `b"POFDCKPT"`, format u32, then length-prefixed (u64) sections: metadata as JSON,
//! the policy weights buffer, the actor-critic's Adam state ([`pofd_core::adam::Adam`], in the
//! weights' parameter order), the discriminator's flat network and its Adam state (both
//! empty when the run has no discriminator), the off-policy state
//! ([`crate::off_policy::state`]: networks and replay memory; empty for on-policy runs);
//! then the SHA-256 of everything before it, so a damaged byte in any section is found
//! before anything is read.
//!
//! Older files still load: format 5 (the discriminator's network as a burn record and burn's
//! optimizer state: the network loads, its Adam starts with fresh moments), format 4 (no
//! off-policy section, and format 5's discriminator), format 3 (the same sections, no
//! checksum: only the weights buffer checks itself), format 2 (whose actor-critic optimizer
//! state was burn's, followed by a burn record of the network) and format 1 (three
//! sections), the last two with fresh moments for the actor-critic's Adam.

use std::path::Path;

use pofd_core::chunk::EpisodeStats;
use pofd_core::demo::Demonstration;
use pofd_core::normalizer::RunningMoments;
use pofd_proto::convert::episodes_hash;
use serde::{Deserialize, Serialize};

use crate::Error;
use crate::config::TrainConfig;
use crate::reward::RunningReturn;

const MAGIC: &[u8; 8] = b"POFDCKPT";
const FORMAT: u32 = 6;
/// The first format with an off-policy section.
const OFF_POLICY: u32 = 5;
/// The first format whose file ends with its checksum.
const CHECKSUMMED: u32 = 4;
/// The first format whose actor-critic optimizer state is this crate's Adam.
const OWN_ADAM: u32 = 3;
const CHECKSUM_BYTES: usize = 32;

fn checksum(bytes: &[u8]) -> [u8; CHECKSUM_BYTES] {
    use sha2::Digest;
    sha2::Sha256::digest(bytes).into()
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    #[serde(deserialize_with = "crate::config::deserialize_migrating")]
    pub config: TrainConfig,
    pub iteration: usize,
    pub env_steps: u64,
    pub policy_version: u64,
    /// The dense returns of `recent_episodes`, for readers that want no more (the store's
    /// listing); files written before `recent_episodes` was kept hold only these.
    pub recent_returns: Vec<f64>,
    /// The learner's window of recent training episodes, so a resumed run reports the same
    /// means from its first iteration on (none in older files).
    #[serde(default)]
    pub recent_episodes: Vec<EpisodeStats>,
    pub reward_moments: Option<RunningMoments>,
    /// The reward scaler's running returns (absent from files before they were kept: a
    /// learner resumed from one scales from zero returns).
    #[serde(default)]
    pub reward_returns: Vec<RunningReturn>,
    /// [`episodes_hash`] of the demonstration the run trained on (none in files written
    /// before it was kept, and in runs without one).
    #[serde(default)]
    pub demos_hash: Option<String>,
    /// The learner's random stream (minibatch draws, replay draws, target noise), so that a
    /// resumed run draws what the uninterrupted one would (none in older files: those
    /// resume with the seed's stream).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learner_rng: Option<rand_pcg::Pcg64>,
}

/// What makes a checkpoint's run another run than the one asked for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Difference {
    /// The settings that differ, each as `KEY was OLD, is NEW` (dotted TOML keys).
    Configuration(Vec<String>),
    Demonstration,
}

impl std::fmt::Display for Difference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Difference::Configuration(changes) if changes.is_empty() => {
                f.write_str("another configuration")
            }
            Difference::Configuration(changes) => {
                write!(f, "another configuration ({})", changes.join("; "))
            }
            Difference::Demonstration => f.write_str("another demonstration"),
        }
    }
}

/// The leaves that differ between two serialized configs, as `KEY was OLD, is NEW`.
fn changes(was: &serde_json::Value, is: &serde_json::Value, key: &str, out: &mut Vec<String>) {
    use serde_json::Value;
    match (was, is) {
        (Value::Object(a), Value::Object(b)) => {
            let absent = Value::Null;
            for k in a.keys().chain(b.keys().filter(|k| !a.contains_key(*k))) {
                let at = if key.is_empty() {
                    k.clone()
                } else {
                    format!("{key}.{k}")
                };
                let (was, is) = (a.get(k), b.get(k));
                changes(was.unwrap_or(&absent), is.unwrap_or(&absent), &at, out);
            }
        }
        _ if was != is => out.push(format!("{key} was {was}, is {is}")),
        _ => {}
    }
}

impl CheckpointMeta {
    /// Whether this checkpoint's run is another than the one `config` trains on `demos` (the
    /// demonstration `config.demos` names), and how. The demonstration is compared by content,
    /// not by where its file lies: a run directory moved with its demonstration is the same
    /// run, a demonstration recorded anew at the same path is not. Files older than the hash
    /// compare the paths.
    pub fn differs_from(
        &self,
        config: &TrainConfig,
        demos: Option<&Demonstration>,
    ) -> Option<Difference> {
        // The path counts only as whether there is a demonstration at all.
        let with_both = self.config.demos.is_some() == config.demos.is_some();
        let but_demos = |c: &TrainConfig| TrainConfig {
            demos: c.demos.clone().filter(|_| !with_both),
            ..c.clone()
        };
        let (was, is) = (but_demos(&self.config), but_demos(config));
        if was != is {
            let json = |c: &TrainConfig| serde_json::to_value(c).unwrap_or_default();
            let mut changed = Vec::new();
            changes(&json(&was), &json(&is), "", &mut changed);
            return Some(Difference::Configuration(changed));
        }
        let same_demo = match (&self.demos_hash, demos) {
            (Some(trained), Some(d)) => *trained == episodes_hash(d),
            (Some(_), None) => false,
            (None, _) => self.config.demos == config.demos,
        };
        (!same_demo).then_some(Difference::Demonstration)
    }

    /// [`differs_from`](Self::differs_from) with the budget and the checkpoint cadence taken
    /// as `config` asks: a distributed run, which has no `--from` to branch with, is carried
    /// on to another end under the same run id, and how often it saves changes nothing it
    /// learns.
    pub fn differs_beyond_budget(
        &self,
        config: &TrainConfig,
        demos: Option<&Demonstration>,
    ) -> Option<Difference> {
        let as_trained = TrainConfig {
            steps: self.config.steps,
            checkpoint_every: self.config.checkpoint_every,
            ..config.clone()
        };
        self.differs_from(&as_trained, demos)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    pub meta: CheckpointMeta,
    /// A `PolicyWeights` buffer.
    pub weights: Vec<u8>,
    /// The actor-critic's Adam state (empty from files older than format 3).
    pub optimizer: Vec<u8>,
    /// The discriminator's (network, optimizer state), when the run trains one.
    pub discriminator: Option<(Vec<u8>, Vec<u8>)>,
    /// The off-policy state (networks, replay memory), when the run learns off-policy.
    pub off_policy: Option<Vec<u8>>,
}

impl Checkpoint {
    pub fn to_bytes(&self) -> Vec<u8> {
        let meta = serde_json::to_vec(&self.meta).expect("metadata serialises");
        let empty = Vec::new();
        let (d_model, d_optimizer) = match &self.discriminator {
            Some((m, o)) => (m, o),
            None => (&empty, &empty),
        };
        let off_policy = self.off_policy.as_ref().unwrap_or(&empty);
        let sections = [
            &meta,
            &self.weights,
            &self.optimizer,
            d_model,
            d_optimizer,
            off_policy,
        ];
        let mut b = Vec::with_capacity(52 + sections.iter().map(|s| s.len()).sum::<usize>());
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&FORMAT.to_le_bytes());
        for section in sections {
            b.extend_from_slice(&(section.len() as u64).to_le_bytes());
            b.extend_from_slice(section);
        }
        let sum = checksum(&b);
        b.extend_from_slice(&sum);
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
        if !(1..=FORMAT).contains(&format) {
            return Err(bad(format!(
                "checkpoint format {format}, this pofd reads formats 1 to {FORMAT}"
            )));
        }
        let bytes = if format >= CHECKSUMMED {
            let (body, sum) = bytes
                .split_at_checked(bytes.len().saturating_sub(CHECKSUM_BYTES))
                .filter(|(body, _)| body.len() >= 12)
                .ok_or_else(|| bad("truncated: no checksum".into()))?;
            if checksum(body) != sum {
                return Err(bad(
                    "its checksum does not match its bytes (the file is damaged)".into(),
                ));
            }
            body
        } else {
            bytes
        };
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
        let mut optimizer = section()?.to_vec();
        if format < OWN_ADAM {
            // burn's record of a state keyed by parameter ids that no longer exist.
            optimizer.clear();
        }
        if format == 2 {
            section()?; // the network as a burn record: the weights hold the same values
        }
        let discriminator = if format >= 2 {
            let model = section()?.to_vec();
            let optimizer = section()?.to_vec();
            (!model.is_empty()).then_some((model, optimizer))
        } else {
            None
        };
        let off_policy = if format >= OFF_POLICY {
            Some(section()?.to_vec()).filter(|s| !s.is_empty())
        } else {
            None
        };
        let meta: CheckpointMeta =
            serde_json::from_slice(meta).map_err(|e| bad(format!("metadata: {e}")))?;
        Ok(Checkpoint {
            meta,
            weights,
            optimizer,
            discriminator,
            off_policy,
        })
    }

    pub fn save(&self, path: &Path) -> Result<(), Error> {
        let io = |e: std::io::Error| Error::Checkpoint {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        pofd_core::file::write_atomically(path, &self.to_bytes()).map_err(io)
    }

    pub fn load(path: &Path) -> Result<Checkpoint, Error> {
        let bytes = std::fs::read(path).map_err(|e| Error::Checkpoint {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Checkpoint::from_bytes(&bytes, &path.display().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta() -> CheckpointMeta {
        CheckpointMeta {
            config: TrainConfig::default(),
            iteration: 3,
            env_steps: 99,
            policy_version: 3,
            recent_returns: vec![1.0],
            recent_episodes: vec![EpisodeStats {
                dense_return: 1.0,
                sparse_return: None,
                length: 5,
            }],
            reward_moments: None,
            reward_returns: Vec::new(),
            demos_hash: None,
            learner_rng: None,
        }
    }

    fn file(format: u32, sections: &[&[u8]]) -> Vec<u8> {
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&format.to_le_bytes());
        for s in sections {
            b.extend_from_slice(&(s.len() as u64).to_le_bytes());
            b.extend_from_slice(s);
        }
        b
    }

    #[test]
    fn reads_its_own_format_and_the_older_ones() {
        let ckpt = Checkpoint {
            meta: meta(),
            weights: b"weights".to_vec(),
            optimizer: b"adam".to_vec(),
            discriminator: Some((b"d".to_vec(), b"d-adam".to_vec())),
            off_policy: None,
        };
        assert_eq!(Checkpoint::from_bytes(&ckpt.to_bytes(), "f").unwrap(), ckpt);
        let json = serde_json::to_vec(&meta()).unwrap();
        // Format 2: burn's optimizer state, then the network as a burn record.
        let two = file(
            2,
            &[&json, b"weights", b"burn-adam", b"record", b"d", b"d-adam"],
        );
        let loaded = Checkpoint::from_bytes(&two, "f").unwrap();
        assert_eq!(loaded.optimizer, b"", "fresh actor-critic moments");
        assert_eq!(loaded.discriminator, ckpt.discriminator);
        assert_eq!(loaded.weights, b"weights");
        // Format 1: three sections, no discriminator.
        let one = file(1, &[&json, b"weights", b"burn-adam"]);
        let loaded = Checkpoint::from_bytes(&one, "f").unwrap();
        assert!(loaded.optimizer.is_empty() && loaded.discriminator.is_none());
        // Metadata from before the window of recent episodes was kept.
        let mut older = serde_json::to_value(meta()).unwrap();
        older.as_object_mut().unwrap().remove("recent_episodes");
        let older = serde_json::to_vec(&older).unwrap();
        let loaded = Checkpoint::from_bytes(&file(3, &[&older, b"w", b"", b"", b""]), "f").unwrap();
        assert!(loaded.meta.recent_episodes.is_empty());
        assert_eq!(loaded.meta.recent_returns, [1.0]);
        // Format 3: format 4's sections without the checksum.
        let three = file(3, &[&json, b"weights", b"adam", b"d", b"d-adam"]);
        assert_eq!(Checkpoint::from_bytes(&three, "f").unwrap(), ckpt);
        // Format 4: no off-policy section.
        let mut four = file(4, &[&json, b"weights", b"adam", b"d", b"d-adam"]);
        let sum = checksum(&four);
        four.extend_from_slice(&sum);
        assert_eq!(Checkpoint::from_bytes(&four, "f").unwrap(), ckpt);
        let off = Checkpoint {
            off_policy: Some(b"replay".to_vec()),
            ..ckpt.clone()
        };
        assert_eq!(Checkpoint::from_bytes(&off.to_bytes(), "f").unwrap(), off);
        // Format 5: the same sections (the discriminator's are told apart by their bytes).
        let mut five = file(5, &[&json, b"weights", b"adam", b"d", b"d-adam", b"replay"]);
        let sum = checksum(&five);
        five.extend_from_slice(&sum);
        assert_eq!(Checkpoint::from_bytes(&five, "f").unwrap(), off);
        let err = Checkpoint::from_bytes(&file(7, &[]), "f")
            .unwrap_err()
            .to_string();
        assert!(err.contains("formats 1 to 6"), "{err}");
    }

    #[test]
    fn a_flipped_byte_in_any_section_is_found() {
        let ckpt = Checkpoint {
            meta: meta(),
            weights: b"weights".to_vec(),
            optimizer: b"adam state".to_vec(),
            discriminator: Some((b"d".to_vec(), b"d-adam".to_vec())),
            off_policy: None,
        };
        let bytes = ckpt.to_bytes();
        let at = |needle: &[u8]| {
            bytes
                .windows(needle.len())
                .position(|w| w == needle)
                .unwrap()
        };
        for (what, i) in [
            ("metadata", 24),
            ("the optimizer", at(b"adam state")),
            ("the discriminator", at(b"d-adam")),
            ("the checksum", bytes.len() - 1),
        ] {
            let mut damaged = bytes.clone();
            damaged[i] ^= 0x20;
            let err = Checkpoint::from_bytes(&damaged, "f")
                .unwrap_err()
                .to_string();
            assert!(err.contains("checksum does not match"), "{what}: {err}");
        }
        let err = Checkpoint::from_bytes(&bytes[..bytes.len() - 40], "f")
            .unwrap_err()
            .to_string();
        assert!(err.contains("checksum"), "{err}");
    }

    #[test]
    fn a_run_is_its_config_and_its_demonstration_wherever_the_file_lies() {
        let demo = Demonstration {
            env_id: "CartPole-v1".into(),
            source: "/old/place/demo.npz".into(),
            obs_dim: 4,
            action_dim: 1,
            discrete: true,
            obs: (0..12).map(|i| i as f32 * 0.01).collect(),
            actions: vec![0.0, 1.0, 1.0],
            rewards: None,
            episode_lengths: vec![3],
            episode_returns: None,
            sparse_returns: None,
        };
        let on = |path: &str| TrainConfig {
            demos: Some(path.into()),
            ..TrainConfig::default()
        };
        let trained = CheckpointMeta {
            config: on("/old/place/demo.npz"),
            demos_hash: Some(episodes_hash(&demo)),
            ..meta()
        };
        let mut moved = demo.clone();
        moved.source = "/new/place/demo.npz".into();
        assert_eq!(
            trained.differs_from(&on("/new/place/demo.npz"), Some(&moved)),
            None
        );
        let mut other = demo.clone();
        other.actions[0] = 1.0 - other.actions[0];
        assert_eq!(
            trained.differs_from(&on("/old/place/demo.npz"), Some(&other)),
            Some(Difference::Demonstration)
        );
        let reseeded = TrainConfig {
            seed: 7,
            ..on("/new/place/demo.npz")
        };
        let reseeding =
            Difference::Configuration(vec![format!("seed was {}, is 7", trained.config.seed)]);
        assert_eq!(
            trained.differs_from(&reseeded, Some(&demo)),
            Some(reseeding.clone())
        );
        assert!(
            reseeding
                .to_string()
                .ends_with("configuration (seed was 0, is 7)")
        );
        assert_eq!(
            trained.differs_from(&TrainConfig::default(), None),
            Some(Difference::Configuration(vec![
                r#"demos was "/old/place/demo.npz", is null"#.into()
            ]))
        );
        // Carried on to another end, saved more often: the same run for a distributed learner
        // only; any other change is another run for it too.
        let extended = TrainConfig {
            steps: trained.config.steps * 2,
            checkpoint_every: 5,
            ..on("/new/place/demo.npz")
        };
        assert_eq!(
            trained.differs_from(&extended, Some(&moved)),
            Some(Difference::Configuration(vec![
                format!(
                    "checkpoint_every was {}, is 5",
                    trained.config.checkpoint_every
                ),
                format!("steps was {}, is {}", trained.config.steps, extended.steps),
            ]))
        );
        assert_eq!(trained.differs_beyond_budget(&extended, Some(&moved)), None);
        assert_eq!(
            trained.differs_beyond_budget(&reseeded, Some(&demo)),
            Some(reseeding)
        );
        assert_eq!(
            trained.differs_beyond_budget(&extended, Some(&other)),
            Some(Difference::Demonstration)
        );
        // A file from before the hash: the path is all there is to go by.
        let older = CheckpointMeta {
            demos_hash: None,
            ..trained.clone()
        };
        assert_eq!(
            older.differs_from(&on("/old/place/demo.npz"), Some(&other)),
            None
        );
        assert_eq!(
            older.differs_from(&on("/new/place/demo.npz"), Some(&demo)),
            Some(Difference::Demonstration)
        );
        // The hash survives the file; a file without it still loads.
        let json = serde_json::to_string(&trained).unwrap();
        let back: CheckpointMeta = serde_json::from_str(&json).unwrap();
        assert_eq!(back, trained);
        let without = json.replace(&format!(",\"demos_hash\":\"{}\"", episodes_hash(&demo)), "");
        assert_ne!(without, json);
        let read: CheckpointMeta = serde_json::from_str(&without).unwrap();
        assert_eq!(read.demos_hash, None);
    }
}
