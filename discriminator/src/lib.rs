//! pofd-discriminator: D_w(s, a), its update, and the shaped reward of POfD.
//!
//! Sign convention (METHOD.md, settled): D(s, a) is the probability that (s, a) came from the
//! *policy*. D is trained towards 1 on policy pairs and 0 on expert pairs, and the policy is
//! rewarded `-lambda1 * log D(s, a)`: expert-like pairs (D near 0) earn a large bonus. Always
//! from logits: `-log D = softplus(-logit)`, finite for every logit.
//!
//! - [`shaping`]: numerically stable softplus and the shaped reward.
//! - [`model`]: the discriminator network on (normalised obs, action; one-hot if discrete).
//! - [`train`]: binary cross-entropy on logits, Adam, k steps on mixed minibatches.

pub mod model;
pub mod shaping;
pub mod train;

pub use model::{Discriminator, DiscriminatorConfig};
pub use shaping::{shaped_reward, softplus, softplus_f64};
pub use train::{DiscriminatorStats, DiscriminatorTrainer, Pairs};
