//! pofd-transport: the implementations of the transport traits of [`pofd_core::link`]
//! ([`ChunkTx`], [`ChunkRx`], [`WeightsTx`], [`WeightsRx`]), so the same learner and actor
//! loops run over any of them.
//!
//! - [`inproc`]: in-process channels (`pofd train`, deterministic tests).
//! - [`shm`]: iceoryx2 shared memory between processes on one host, service names scoped by
//!   run id, event wake-ups instead of busy polling.
//! - [`grpc`]: actors on other hosts, through the learner's ActorService.
//! - [`mix`]: several transports as one (shared-memory and gRPC actors in one run).
//! - [`bench`]: what one chunk costs each of them (`pofd bench up`).

#![forbid(unsafe_code)]

pub mod bench;
pub mod grpc;
pub mod inproc;
pub mod mix;
pub mod shm;

pub use pofd_core::link::{
    ChunkRx, ChunkTx, LinkError as Error, WeightsRx, WeightsTx, check_run_id, wait_until,
};
