//! Between core types and the wire messages of `pofd.v1`, and the content hashes that name
//! what the store keeps (a demonstration's id, a run's demonstration in its checkpoints).

use pofd_core::demo::Demonstration;
use pofd_core::{EnvSpec, Space};
use prost::Message;
use sha2::{Digest, Sha256};

use crate::v1 as pb;

/// Hex SHA-256.
pub fn content_hash(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The demonstration id for a content hash.
pub fn demo_id(hash: &str) -> String {
    hash[..16].to_string()
}

pub fn space(s: &Space) -> pb::Space {
    pb::Space {
        kind: Some(match s {
            Space::Discrete { n } => pb::space::Kind::Discrete(pb::Discrete { n: *n as u32 }),
            Space::Box { low, high } => pb::space::Kind::Box(pb::BoxSpace {
                low: low.clone(),
                high: high.clone(),
            }),
        }),
    }
}

pub fn env_spec(spec: &EnvSpec) -> pb::EnvSpec {
    pb::EnvSpec {
        id: spec.id.to_string(),
        observation_space: Some(space(&spec.observation_space())),
        action_space: Some(space(&spec.action_space())),
        max_episode_steps: spec.max_episode_steps as u32,
    }
}

pub fn demo_to_proto(d: &Demonstration) -> pb::Demonstration {
    pb::Demonstration {
        env_id: d.env_id.clone(),
        source: d.source.clone(),
        obs_dim: d.obs_dim as u32,
        action_dim: d.action_dim as u32,
        discrete: d.discrete,
        obs: d.obs.clone(),
        actions: d.actions.clone(),
        rewards: d.rewards.clone().unwrap_or_default(),
        episode_lengths: d.episode_lengths.iter().map(|&n| n as u32).collect(),
        episode_returns: d.episode_returns.clone().unwrap_or_default(),
        sparse_returns: d.sparse_returns.clone().unwrap_or_default(),
    }
}

pub fn demo_from_proto(p: pb::Demonstration) -> Demonstration {
    let some = |v: Vec<f64>| (!v.is_empty()).then_some(v);
    Demonstration {
        env_id: p.env_id,
        source: p.source,
        obs_dim: p.obs_dim as usize,
        action_dim: p.action_dim as usize,
        discrete: p.discrete,
        obs: p.obs,
        actions: p.actions,
        rewards: (!p.rewards.is_empty()).then_some(p.rewards),
        episode_lengths: p.episode_lengths.iter().map(|&n| n as usize).collect(),
        episode_returns: some(p.episode_returns),
        sparse_returns: some(p.sparse_returns),
    }
}

/// The wire payload of a demonstration.
pub fn encode_demo(d: &Demonstration) -> Vec<u8> {
    demo_to_proto(d).encode_to_vec()
}

/// The content hash of a demonstration's episodes, its `source` (a file name, a checkpoint)
/// left out: the same episodes read from another place are the same demonstration.
pub fn episodes_hash(d: &Demonstration) -> String {
    let mut p = demo_to_proto(d);
    p.source.clear();
    content_hash(&p.encode_to_vec())
}
