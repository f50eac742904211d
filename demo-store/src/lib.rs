//! pofd-demo-store: a durable gRPC service for demonstrations and checkpoints.
//!
//! - [`storage`]: the redb database (one transaction per put, durable before the ack).
//! - [`service`]: the `pofd.v1.DemoStore` implementation: streamed puts assembled, validated
//!   and committed atomically; streamed gets.
//! - [`server`]: the service with gRPC health and reflection, graceful shutdown.
//! - [`auth`]: the optional bearer token on writes.
//! - [`convert`]: a demonstration payload validated, and its listing (the conversions
//!   themselves are `pofd_proto::convert`).
//! - [`client`]: streaming helpers for callers (the CLI, the learner).
//! - [`blocking`]: the same for callers without a runtime (the learner process, `pofd up`).
//! - [`npz`]: `.npz` demonstrations of the Python ecosystem, imported and exported.
//! - [`bench`]: puts and gets per second against a store on loopback (`pofd bench store`).

#![forbid(unsafe_code)]

pub mod auth;
pub mod bench;
pub mod blocking;
pub mod client;
pub mod convert;
mod error;
pub mod npz;
pub mod server;
pub mod service;
pub mod storage;

pub use error::Error;
