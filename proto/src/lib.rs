//! pofd-proto: the gRPC API of pofd (package `pofd.v1`), generated at build time from
//! `proto/pofd/v1/*.proto` by protox + tonic-prost-build (no `protoc` needed).
//!
//! - [`v1`]: the generated messages and services.
//! - [`convert`]: core types to and from messages, and content hashes.
//! - [`auth`]: bearer tokens (files, checks on the server, headers on the client).
//! - [`onnx`]: a policy as an ONNX model (the messages of onnx.proto it needs).

#![forbid(unsafe_code)]

pub mod auth;
pub mod convert;
pub mod onnx;

#[allow(clippy::all)]
pub mod v1 {
    tonic::include_proto!("pofd.v1");

    /// The encoded descriptor set, for the gRPC reflection service.
    pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("pofd_descriptor");
}
