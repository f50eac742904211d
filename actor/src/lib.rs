//! pofd-actor: the environments, and the rollout side of pofd.
//!
//! - [`mujoco`]: the one safe wrapper over MuJoCo 2.2.2 (all `unsafe` code lives there).
//! - [`envs`]: gymnasium -v4 environments on that wrapper plus CartPole and MountainCar, and
//!   [`envs::make`], the registry by id.
//! - [`sparse`]: the paper's sparse rewards as a wrapper over any env.
//! - [`vec_env`]: E envs stepped in one thread with auto-reset.
//! - [`rollout`]: a policy acting in a `VecEnv`, collected into chunks.
//! - [`bench`]: `pofd bench envs`, env steps/s against a bare MuJoCo loop.

pub mod bench;
pub mod envs;
mod error;
pub mod mujoco;
pub mod rollout;
pub mod runner;
pub mod sparse;
pub mod vec_env;

pub use error::Error;
pub use sparse::{Sparse, SparseSpec};
pub use vec_env::{EpisodeSummary, VecEnv};
