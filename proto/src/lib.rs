//! pofd-proto: the gRPC API of pofd (package `pofd.v1`), generated at build time from
//! `proto/pofd/v1/*.proto` by protox + tonic-prost-build (no `protoc` needed).
//!
//! - [`v1`]: the generated messages and services.
//! - [`codec`]: prost's codec, with undecodable requests as INVALID_ARGUMENT.
//! - [`convert`]: core types to and from messages, and content hashes.
//! - [`auth`]: bearer tokens (files, checks on the server, headers on the client).
//! - [`remote`]: a service as clients reach it (URL, TLS, token).
//! - [`tls`]: TLS on servers and clients, the exposure rule, and development certificates.
//! - [`onnx`]: a policy as an ONNX model (the messages of onnx.proto it needs).

#![forbid(unsafe_code)]

pub mod auth;
pub mod codec;
pub mod convert;
pub mod onnx;
pub mod remote;
pub mod tls;

/// What can go wrong with a token or TLS material.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A token file or token that cannot be used.
    #[error("{0}")]
    Token(String),
    /// TLS material that cannot be used, a URL that does not match it, or a server that
    /// cannot be reached.
    #[error("{0}")]
    Tls(String),
    /// A listener that would be reachable beyond this host without TLS and a token.
    #[error("{0}")]
    Exposed(String),
}

#[allow(clippy::all)]
pub mod v1 {
    tonic::include_proto!("pofd.v1");

    /// The encoded descriptor set, for the gRPC reflection service.
    pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("pofd_descriptor");
}
