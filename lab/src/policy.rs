//! A checkpoint's policy on its run's env and sparse reward: evaluated (`pofd eval`), or
//! recorded as a demonstration (`pofd record`).

use pofd_actor::evaluate::{EvalOptions, Evaluation, evaluate};
use pofd_actor::record::{RecordOptions, Recording, record};
use pofd_core::policy::weights::PolicyWeights;
use pofd_learner::checkpoint::Checkpoint;

use crate::error::Result;

/// The policy's returns over fresh episodes.
pub fn evaluate_checkpoint(ckpt: &Checkpoint, options: &EvalOptions) -> Result<Evaluation> {
    let config = &ckpt.meta.config;
    let weights = PolicyWeights::from_bytes(&ckpt.weights)?;
    let sparse = config.sparse_spec()?;
    Ok(evaluate(&weights, &config.env, sparse.as_ref(), options)?)
}

/// Episodes of the policy kept as a demonstration (`source` says where it came from).
pub fn record_checkpoint(
    ckpt: &Checkpoint,
    source: &str,
    options: &RecordOptions,
) -> Result<Recording> {
    let config = &ckpt.meta.config;
    let weights = PolicyWeights::from_bytes(&ckpt.weights)?;
    Ok(record(
        &weights,
        &config.env,
        config.sparse_spec()?,
        source,
        options,
    )?)
}
