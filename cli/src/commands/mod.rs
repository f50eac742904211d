//! One module per subcommand. Each parses its flags, resolves what they name and hands the
//! work to the library crates (most to pofd-lab).

pub mod actor;
pub mod envs;
pub mod eval;
pub mod export;
pub mod learner;
pub mod plot;
pub mod policy;
pub mod presets;
pub mod record;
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

/// A bearer token file, read (an empty one is refused), with a warning when users other than
/// its owner may read it: the token is a password.
fn token_file(path: &std::path::Path) -> anyhow::Result<String> {
    use std::os::unix::fs::PermissionsExt;
    let token = pofd_proto::auth::read_token_file(path)?;
    if let Ok(meta) = std::fs::metadata(path)
        && meta.permissions().mode() & 0o044 != 0
    {
        eprintln!(
            "pofd: warning: token file {} can be read by other users (mode {:o}); chmod 600 it",
            path.display(),
            meta.permissions().mode() & 0o777
        );
    }
    Ok(token)
}
