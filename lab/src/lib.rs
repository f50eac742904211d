//! pofd-lab: what the `pofd` binary runs that is made of several crates at once, the actor
//! and the learner among them, as a library (the binary parses flags and prints; this does
//! the work).
//!
//! - [`local`]: a run in one process: the actor on its own thread, the learner's
//!   [`Run`](pofd_learner::run::Run) over in-process channels (`pofd train`, `pofd expert`).
//! - [`video`]: `--video-every K`, clips of the policy drawn beside training.
//! - [`demos`]: the demonstrations embedded in the binary (`builtin:NAME`), and a run's
//!   demonstrations read from whichever source its config names.
//! - [`policy`]: a checkpoint's policy evaluated, or recorded as a demonstration.
//! - [`reproduce`]: the paper's Table 1, resumable, shared out between processes.
//! - [`plot`]: learning curves of training directories, seeds merged, as a PNG.
//! - [`supervise`]: child processes started, restarted when they crash, stopped (`pofd up`).
//! - [`bench`]: the training throughput benchmark (`pofd bench train`), and a process tree
//!   timed with its peak memory (`pofd bench up`).
//! - [`error`]: the crate's one error type.

#![forbid(unsafe_code)]

pub mod bench;
pub mod demos;
pub mod error;
pub mod local;
pub mod plot;
pub mod policy;
pub mod reproduce;
pub mod supervise;
pub mod video;

pub use error::{Error, Result, Within};
