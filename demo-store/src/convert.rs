//! A demonstration payload checked before the store keeps it, and the listing it gets.

use pofd_core::demo::Demonstration;
use pofd_proto::convert::{content_hash, demo_from_proto, demo_id, env_spec};
use pofd_proto::v1 as pb;
use prost::Message;

use crate::Error;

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
