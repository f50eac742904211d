//! The compute backend, chosen at run time.
//!
//! burn 0.22 dispatches on a run-time [`Device`]: `flex` (burn's pure-Rust CPU backend, the
//! default because it measured 2-6x faster than ndarray here, see ARCHITECTURE.md) or
//! `ndarray` (the user's original choice, deprecated upstream from 0.22).

use std::fmt;
use std::str::FromStr;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::Error;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    #[default]
    Flex,
    Ndarray,
}

impl Backend {
    /// The device for inference (no autodiff).
    pub fn device(self) -> Device {
        match self {
            Backend::Flex => Device::flex(),
            #[allow(deprecated)] // ndarray is deprecated upstream; still the user's choice
            Backend::Ndarray => Device::ndarray(),
        }
    }

    /// The device for training (autodiff on top of [`Backend::device`]).
    pub fn autodiff_device(self) -> Device {
        self.device().autodiff()
    }
}

impl FromStr for Backend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Backend, Error> {
        match s {
            "flex" => Ok(Backend::Flex),
            "ndarray" => Ok(Backend::Ndarray),
            other => Err(Error::Config(format!(
                "unknown backend `{other}`; valid: flex, ndarray"
            ))),
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(match self {
            Backend::Flex => "flex",
            Backend::Ndarray => "ndarray",
        })
    }
}
