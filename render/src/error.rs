//! The one error type of rendering.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(
        "offscreen rendering needs Mesa's OSMesa ({library}: {reason}); on Debian or Ubuntu \
         `sudo apt-get install libosmesa6` (scripts/setup.sh installs it)"
    )]
    NoOffscreenGl {
        library: &'static str,
        reason: String,
    },
    #[error("cannot start an offscreen OpenGL context: {0}")]
    Context(String),
    #[error("{env} has no camera `{name}`: its cameras are {valid}")]
    UnknownCamera {
        env: &'static str,
        name: String,
        valid: String,
    },
    #[error("frame size {width}x{height}: width and height must be 16 to 4096 pixels")]
    Size { width: u32, height: u32 },
    #[error("{path}: {message}")]
    Video { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("demonstration for {demo_env} cannot be rendered as {env}: {why}")]
    Demo {
        demo_env: String,
        env: &'static str,
        why: String,
    },
    #[error(transparent)]
    Env(#[from] pofd_actor::Error),
    #[error(transparent)]
    Core(#[from] pofd_core::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
