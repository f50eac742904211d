//! The error type of pofd-learner.

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Core(#[from] pofd_core::Error),
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: String, reason: String },
    #[error(transparent)]
    Transport(#[from] pofd_core::link::LinkError),
    #[error("policy service: {0}")]
    Serve(String),
    #[error("training diverged: {0}")]
    Diverged(String),
    #[error("{what} {path}: {reason}")]
    Io {
        path: String,
        what: String,
        reason: String,
    },
    /// Another process holds the run directory's lock: the run is going on there. Its own
    /// variant, so that `pofd reproduce` can leave such a run to that process.
    #[error("{dir} is in use by another pofd process (it holds {lock}); wait for it or stop it")]
    RunInUse { dir: String, lock: String },
    /// The run directory belongs to another distributed run.
    #[error("{0}")]
    RunDir(String),
    /// A checkpoint that this run will not start from, and why.
    #[error("{0}")]
    Refused(String),
    /// An error of one part of the configuration, and which part (a preset, a config file).
    #[error("{what}: {inner}")]
    In { what: String, inner: Box<Error> },
    /// What the caller's per-iteration hook (metrics, checkpoints) failed with, as it said it.
    #[error("{0}")]
    Hook(String),
}

impl Error {
    /// A hook's failure, with its chain of causes (`{:#}`, as anyhow prints one).
    pub fn hook(e: impl std::fmt::Display) -> Error {
        Error::Hook(format!("{e:#}"))
    }
}
