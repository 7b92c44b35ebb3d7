//! Compiles `proto/mantm/v1/*.proto` with protox (pure Rust: no system `protoc`) and generates
//! tonic/prost code; the descriptor set is kept for gRPC reflection.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files = ["proto/mantm/v1/evaluation.proto", "proto/mantm/v1/learner.proto"];
    for f in &files {
        println!("cargo:rerun-if-changed={f}");
    }
    let fds = protox::compile(files, ["proto"])?;
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out_dir.join("mantm_v1_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    tonic_prost_build::configure()
        // Weight pieces are slices of one shared buffer, not copies per watcher.
        .bytes(".mantm.v1.WeightsChunk.data")
        // Trajectory chunks are checked on the wire before prost allocates for them.
        .codec_path("crate::codec::CheckedCodec")
        .build_server(true)
        .build_client(true)
        .compile_fds(fds)?;
    Ok(())
}
