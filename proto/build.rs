//! Compiles proto/pofd/v1/*.proto with protox (no protoc binary) and generates the tonic
//! and prost code; the descriptor set is kept for gRPC reflection.

use std::path::PathBuf;

fn main() {
    let protos = ["pofd/v1/pofd.proto"];
    for p in protos {
        println!("cargo:rerun-if-changed={p}");
    }
    let fds = protox::compile(protos, ["."]).expect("the .proto files compile");
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    std::fs::write(
        out.join("pofd_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )
    .expect("write the descriptor set");
    tonic_prost_build::configure()
        .bytes(".pofd.v1")
        // Undecodable requests are INVALID_ARGUMENT (src/codec.rs).
        .codec_path("crate::codec::StrictCodec")
        .compile_fds(fds)
        .expect("code generation");
}
