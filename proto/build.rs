//! Generates the gRPC code of `proto/capture/*/v1` with the vendored `protoc`,
//! so a fresh clone builds without installing protobuf.

use std::path::PathBuf;

const PROTOS: &[&str] = &[
    "proto/capture/replay/v1/replay.proto",
    "proto/capture/learner/v1/parameters.proto",
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    if std::env::var_os("PROTOC").is_none() {
        let protoc = protoc_bin_vendored::protoc_bin_path()?;
        // SAFETY: build scripts are single-threaded; nothing reads the
        // environment concurrently.
        unsafe { std::env::set_var("PROTOC", protoc) };
    }
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    tonic_prost_build::configure()
        .bytes(".")
        .file_descriptor_set_path(out_dir.join("capture_descriptor.bin"))
        .compile_protos(PROTOS, &["proto"])?;
    Ok(())
}
