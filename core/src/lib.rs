//! pofd-core: the vocabulary every other pofd crate shares.
//!
//! - [`space`]: observation and action spaces.
//! - [`env`]: the [`Env`](env::Env) trait, what one step returns, simulator states, and the
//!   static [`EnvSpec`](env::EnvSpec) table of every environment id, so that crates which
//!   never step an environment (learner, demo store) still know its spaces.
//! - [`error`]: the crate's one error type.
//!
//! Nothing here links MuJoCo: the environments themselves live in `pofd-actor`.

pub mod env;
pub mod error;
pub mod space;

pub use env::{ActionSpec, Env, EnvSpec, Info, SimState, SimWarning, Step, Termination};
pub use error::Error;
pub use space::Space;
