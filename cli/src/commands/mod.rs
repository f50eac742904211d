//! One module per subcommand (`up` has its supervisor beside it). Each parses its flags,
//! resolves what they name and hands the work to the library crates.

pub mod actor;
pub mod envs;
pub mod eval;
pub mod learner;
pub mod plot;
pub mod policy;
pub mod record;
pub mod store;
pub mod train;
pub mod up;
