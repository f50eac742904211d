//! Policy and value networks (burn), action distributions, and the flat weights buffer.
//!
//! - [`mlp`]: the MLP both networks are made of, with orthogonal init.
//! - [`distribution`]: categorical and diagonal-Gaussian log-probabilities and entropies,
//!   written by hand (burn has no distributions module), in burn for the loss and in plain
//!   Rust for sampling during rollouts.
//! - [`agent`]: [`ActorCritic`](agent::ActorCritic) (policy + value) and
//!   [`Agent`](agent::Agent), which adds the action space and runs inference.
//! - [`weights`]: agent + observation normaliser to and from a flat, versioned byte buffer.

pub mod agent;
pub mod distribution;
pub mod mlp;
pub mod weights;

pub use agent::{ActionKind, ActorCritic, Agent, PolicyConfig};
