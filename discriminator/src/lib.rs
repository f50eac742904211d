//! pofd-discriminator: D_w(s, a), its update, and the shaped reward of POfD.
//!
//! Sign convention (docs/METHOD.md, settled): D(s, a) is the probability that (s, a) came from the
//! *policy*. D is trained towards 1 on policy pairs and 0 on expert pairs, and the policy is
//! rewarded `-lambda1 * log D(s, a)`: expert-like pairs (D near 0) earn a large bonus. Always
//! from logits: `-log D = softplus(-logit)`, finite for every logit.
//!
//! - [`shaping`]: numerically stable softplus and the shaping term -log D.
//! - [`model`]: the discriminator network on (normalised obs, action; one-hot if discrete),
//!   and its burn form (initialisation, older checkpoints, the reference loss).
//! - [`train`]: binary cross-entropy on logits with the gradient penalty, Adam, k steps on
//!   mixed minibatches, by hand over flat parameters.
//! - [`judge`]: one iteration of D in Algorithm 1 (update, then the updated D's logits),
//!   with the absorbing state's columns when D judges it.

#![forbid(unsafe_code)]

pub mod judge;
pub mod model;
pub mod shaping;
pub mod train;

pub use judge::Judgement;
pub use model::{Discriminator, DiscriminatorConfig};
pub use shaping::{minus_log_d, softplus, softplus_f64};
pub use train::{DiscriminatorStats, DiscriminatorTrainer, Pairs};
