//! pofd-learner: the learning side of pofd.
//!
//! - [`config`]: the training configuration (serde, with Stable-Baselines3-like defaults),
//!   validated once into [`config::TrainParams`].
//! - [`presets`]: the embedded presets, and a configuration resolved over defaults, a preset
//!   and a config file.
//! - [`reward`]: the paper's shaped reward r - lambda1 log D, what each algorithm trains on,
//!   the lambda1 schedule, reward scaling.
//! - [`gae`]: generalised advantage estimation over chunks.
//! - [`update`]: what the policy optimisers share (the batch, minibatches in shards over
//!   the learner's threads, `pofd_core::threads`, statistics).
//! - [`ppo`]: the clipped-surrogate PPO update on a batch of steps.
//! - [`trpo`]: the alternative update, a natural-gradient step in a KL trust region.
//! - [`bc`]: behavioural cloning on the demonstrations, an optional first phase.
//! - [`bench`]: the hand-written policy paths timed against burn (`pofd bench backends`).
//! - [`learner`]: [`Learner`](learner::Learner), which turns chunks into policy updates and
//!   publishes inference weights; it reads only chunks, so the in-process trainer and the
//!   distributed learner share it.
//! - [`off_policy`]: DQfD, DDPGfD, SAC and RLPD over a prioritised replay memory, inside the same
//!   [`Learner`](learner::Learner) (an iteration's chunks become replay transitions).
//! - [`checkpoint`]: learner state to and from a file.
//! - [`runner`]: the learner loop over a transport (gathering, refusing, publishing).
//! - [`grants`]: flow control, the chunks each actor may simulate next.
//! - [`run`]: a run's lifecycle (its directory, resume, metrics, checkpoints), over the loop.
//! - [`policy_service`]: the live policy over gRPC (info, act, watch), fed by the loop.

#![forbid(unsafe_code)]

pub mod bc;
pub mod bench;
pub mod checkpoint;
pub mod config;
mod error;
pub mod gae;
pub mod grants;
pub mod learner;
pub mod off_policy;
pub mod policy_service;
pub mod ppo;
pub mod presets;
pub mod reward;
pub mod run;
pub mod runner;
pub mod trpo;
pub mod update;

pub use config::{TrainConfig, TrainParams};
pub use error::Error;
pub use learner::{IterationMetrics, Learner};
pub use reward::{shaped_reward, training_reward};
