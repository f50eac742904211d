//! Policy and value networks (burn), action distributions, and the flat weights buffer.
//!
//! - [`mlp`]: the MLP both networks are made of, with orthogonal init.
//! - [`distribution`]: categorical and diagonal-Gaussian log-probabilities and entropies,
//!   written by hand (burn has no distributions module), in burn for the loss and in plain
//!   Rust for sampling during rollouts.
//! - [`agent`]: [`ActorCritic`](agent::ActorCritic) (policy + value, burn) and
//!   [`Agent`](agent::Agent), the same parameters flat with the action space, which acts.
//! - [`dense`]: the MLPs' forward and backward passes by hand over flat parameters, for
//!   acting and PPO's minibatch steps.
//! - [`normed`]: the same with a LayerNorm on every hidden layer (RLPD's critic).
//! - [`weights`]: agent + observation normaliser to and from a flat, versioned byte buffer.

pub mod agent;
#[allow(unsafe_code)]
pub mod dense;
pub mod distribution;
pub mod mlp;
pub mod normed;
pub mod weights;

pub use agent::{Acting, ActionKind, ActorCritic, Agent, Decision, Layout, PolicyConfig};
