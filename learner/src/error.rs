//! The error type of pofd-learner.

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Core(#[from] pofd_core::Error),
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: String, reason: String },
    #[error("optimizer state: {0}")]
    Optimizer(String),
    #[error(transparent)]
    Transport(#[from] pofd_transport::Error),
    #[error("policy service: {0}")]
    Serve(String),
    #[error("training diverged: {0}")]
    Diverged(String),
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
