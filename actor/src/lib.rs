//! pofd-actor: the environments, and the rollout side of pofd.
//!
//! - [`mujoco`]: the one safe wrapper over MuJoCo 2.2.2 (all of this crate's `unsafe` code).
//! - [`envs`]: gymnasium -v4 environments on that wrapper plus CartPole and MountainCar, and
//!   [`envs::make`], the registry by id.
//! - [`sparse`]: the paper's sparse rewards as a wrapper over any env.
//! - [`vec_env`]: E envs stepped in one thread with auto-reset.
//! - [`rollout`]: a policy acting in a `VecEnv`, collected into chunks.
//! - [`runner`]: the actor loop over any transport (`pofd_core::link`): newest weights in,
//!   chunks out, paced by the policy lag.
//! - [`evaluate`]: a policy on fresh episodes (the paper's 500-episode protocol).
//! - [`record`]: episodes of a policy kept as a demonstration when their return is in a band.
//! - [`bench`]: `pofd bench envs`, env steps/s against a bare MuJoCo loop.

// `unsafe` is allowed in one module only: the FFI to MuJoCo is unsafe by nature, and
// `mujoco` wraps it in a safe API (each block says what it relies on).
#![deny(unsafe_code)]

pub mod bench;
pub mod envs;
mod error;
pub mod evaluate;
#[allow(unsafe_code)]
pub mod mujoco;
pub mod record;
pub mod rollout;
pub mod runner;
pub mod sparse;
pub mod vec_env;

pub use error::Error;
pub use sparse::{Sparse, SparseSpec};
pub use vec_env::{EpisodeSummary, VecEnv};
