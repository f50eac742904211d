//! The error type of pofd-lab: the crates' own errors, and what was being done when one
//! happened.

/// What a lab function failed with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Learner(#[from] pofd_learner::Error),
    #[error(transparent)]
    Actor(#[from] pofd_actor::Error),
    #[error(transparent)]
    Core(#[from] pofd_core::Error),
    #[error(transparent)]
    Store(#[from] pofd_demo_store::Error),
    #[error(transparent)]
    Render(#[from] pofd_render::Error),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// What the caller asked for cannot be done as asked, and why.
    #[error("{0}")]
    Invalid(String),
    /// Drawing a plot failed.
    #[error("cannot draw the plot: {0}")]
    Plot(String),
    /// An error, and what was being done when it happened (printed as anyhow prints a
    /// context: `what: inner`).
    #[error("{what}: {inner}")]
    In { what: String, inner: Box<Error> },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// The lock another process holds, when that is why this happened: the run goes on
    /// there.
    pub fn held_lock(&self) -> Option<&str> {
        match self {
            Error::Learner(pofd_learner::Error::RunInUse { lock, .. }) => Some(lock),
            Error::In { inner, .. } => inner.held_lock(),
            _ => None,
        }
    }
}

/// Says what was being done when an error happened.
pub trait Within<T> {
    fn within(self, what: impl FnOnce() -> String) -> Result<T>;
}

impl<T, E: Into<Error>> Within<T> for std::result::Result<T, E> {
    fn within(self, what: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|e| Error::In {
            what: what(),
            inner: Box::new(e.into()),
        })
    }
}

/// `Err(Error::Invalid(..))` unless `ok`.
pub(crate) fn ensure(ok: bool, why: impl FnOnce() -> String) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::Invalid(why()))
    }
}
