//! Between core types and the wire messages of `pofd.v1`.

use pofd_core::demo::Demonstration;
use pofd_core::{EnvSpec, Space};
use pofd_proto::v1 as pb;
use prost::Message;

use crate::Error;
use crate::storage::{content_hash, demo_id};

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

/// Decodes and validates a demonstration payload; every problem is an `Invalid` error naming
/// the field.
pub fn decode_demo(bytes: &[u8]) -> Result<Demonstration, Error> {
    if bytes.is_empty() {
        return Err(Error::Invalid(
            "data: the demonstration payload is empty".into(),
        ));
    }
    let p = pb::Demonstration::decode(bytes)
        .map_err(|e| Error::Invalid(format!("data: not an encoded pofd.v1.Demonstration ({e})")))?;
    let demo = demo_from_proto(p);
    demo.validate().map_err(|e| Error::Invalid(e.to_string()))?;
    Ok(demo)
}

/// The info of a validated demonstration and its payload (the store fills `created_at`).
pub fn demo_info(d: &Demonstration, payload: &[u8]) -> pb::DemoInfo {
    let hash = content_hash(payload);
    pb::DemoInfo {
        id: demo_id(&hash),
        env_id: d.env_id.clone(),
        spec: pofd_core::env::spec(&d.env_id).ok().map(env_spec),
        source: d.source.clone(),
        dense_return: d.mean_return(),
        sparse_return: d.mean_sparse_return(),
        length: d.len() as u64,
        episodes: d.episode_lengths.len() as u32,
        created_at_unix_ms: 0,
        content_hash: hash,
        size_bytes: payload.len() as u64,
    }
}
