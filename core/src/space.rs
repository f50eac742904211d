//! Observation and action spaces, as gymnasium defines them.

use std::fmt;

use serde::{Deserialize, Serialize};

/// A gymnasium space: `Discrete(n)` (values 0..n) or a `Box` of independent intervals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Space {
    Discrete { n: usize },
    Box { low: Vec<f64>, high: Vec<f64> },
}

impl Space {
    /// A box with the same bounds on every one of `dim` entries.
    pub fn uniform_box(dim: usize, low: f64, high: f64) -> Space {
        Space::Box {
            low: vec![low; dim],
            high: vec![high; dim],
        }
    }

    /// Number of `f64` entries of one element of the space as pofd stores it:
    /// 1 for a discrete space (the index), the box dimension otherwise.
    pub fn flat_dim(&self) -> usize {
        match self {
            Space::Discrete { .. } => 1,
            Space::Box { low, .. } => low.len(),
        }
    }

    pub fn is_discrete(&self) -> bool {
        matches!(self, Space::Discrete { .. })
    }
}

impl fmt::Display for Space {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Space::Discrete { n } => write!(f, "Discrete({n})"),
            Space::Box { low, high } => {
                let same = |v: &[f64]| v.windows(2).all(|w| w[0] == w[1]);
                if !low.is_empty() && same(low) && same(high) {
                    write!(f, "Box({}, {}, ({},))", low[0], high[0], low.len())
                } else {
                    write!(f, "Box(({},))", low.len())
                }
            }
        }
    }
}
