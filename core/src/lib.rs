//! pofd-core: the vocabulary every other pofd crate shares.
//!
//! - [`space`]: observation and action spaces.
//! - [`env`]: the [`Env`](env::Env) trait, what one step returns, simulator states, and the
//!   static [`EnvSpec`](env::EnvSpec) table of every environment id, so that crates which
//!   never step an environment (learner, demo store) still know its spaces.
//! - [`adam`]: Adam over flat parameters, as burn's and PyTorch's, its state as bytes.
//! - [`backend`]: the burn device, chosen at run time (flex or ndarray).
//! - [`chunk`]: the batch of steps actors hand to the learner.
//! - [`wire`]: a chunk's byte layout (header and columns), checked column by column on decode.
//! - [`grant`]: flow control, the chunks the learner lets each actor simulate, sent with
//!   the weights.
//! - [`link`]: the transport traits chunks and weights travel through (implemented in
//!   `pofd-transport`).
//! - [`demo`]: demonstrations and their validation.
//! - [`file`]: files written whole or not at all.
//! - [`le`]: f32 buffers as the little-endian bytes of checkpoint sections.
//! - [`policy`]: policy and value networks, action distributions, the flat weights buffer.
//! - [`normalizer`]: running observation statistics, mergeable.
//! - [`sparse`]: which sparse reward a run pays, as the spec string names it.
//! - [`progress`]: progress lines with an ETA from the recent pace.
//! - [`stats`]: medians and means with their spread, for the printed tables.
//! - [`threads`]: the learner's thread pool, over which minibatch gradients are sharded.
//! - [`subnormal`]: a guard that flushes subnormal floats to zero while the learner updates.
//! - [`error`]: the crate's one error type.
//!
//! Nothing here links MuJoCo: the environments themselves live in `pofd-actor`.

// `unsafe` is allowed in two places only, both for speed the safe language cannot express:
// the AVX2 tanh of the policy's forward pass (`policy::dense`, behind a CPU feature check)
// and the MXCSR flush-to-zero guard (`subnormal`).
#![deny(unsafe_code)]

pub mod adam;
pub mod backend;
pub mod chunk;
pub mod demo;
pub mod env;
pub mod error;
pub mod file;
pub mod grant;
pub mod le;
pub mod link;
pub mod normalizer;
pub mod policy;
pub mod progress;
pub mod space;
pub mod sparse;
pub mod stats;
#[allow(unsafe_code)]
pub mod subnormal;
pub mod threads;
pub mod wire;

pub use backend::Backend;
pub use env::{
    ActionSpec, Env, EnvSpec, ForwardReward, Info, SimState, SimWarning, Step, Termination,
};
pub use error::Error;
pub use space::Space;
