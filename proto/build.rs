//! Compiles `proto/sinsbench/v1/*.proto` with the pure-Rust `protox` compiler (no
//! `protoc` needed), keeps the encoded descriptor set for MCAP and dynamic decoders, and
//! generates the prost types.
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files = [
        "proto/sinsbench/v1/common.proto",
        "proto/sinsbench/v1/table.proto",
        "proto/sinsbench/v1/imu.proto",
        "proto/sinsbench/v1/nav.proto",
        "proto/sinsbench/v1/control.proto",
    ];
    for f in &files {
        println!("cargo:rerun-if-changed={f}");
    }
    let fds = protox::compile(files, ["proto"])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("sinsbench_v1_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    prost_build::Config::new().compile_fds(fds)?;
    Ok(())
}
