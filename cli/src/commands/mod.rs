//! One module per subcommand. Each parses its flags, resolves what they name and hands the
//! work to the library crates (most to pofd-lab).

pub mod actor;
pub mod certs;
pub mod envs;
pub mod eval;
pub mod export;
pub mod learner;
pub mod plot;
pub mod policy;
pub mod presets;
pub mod record;
pub mod render;
pub mod reproduce;
pub mod store;
pub mod train;
pub mod up;

use anyhow::Context;

/// Writes a file the user asked for whole or not at all, naming it when that fails.
fn write_file(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    pofd_core::file::write_atomically(path, bytes)
        .with_context(|| format!("cannot write {}", path.display()))
}
