//! Compiles `proto/` into the gRPC messages and service code (`src/grpc`), with protox
//! (a pure-Rust protobuf compiler: no system `protoc`), and writes the encoded file
//! descriptor set that gRPC server reflection serves; compiles the ONNX subset
//! (`proto/onnx/onnx_subset.proto`) into the messages of `src/onnx/proto.rs`.

use std::path::PathBuf;

const PROTO: &str = "proto/complex_yolo/v1/detector.proto";
const ONNX_PROTO: &str = "proto/onnx/onnx_subset.proto";

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto");
    let fds = protox::compile([PROTO], ["proto"])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("complex_yolo_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    tonic_prost_build::configure()
        .bytes(".complex_yolo.v1.DetectRequest.points")
        .build_client(true)
        .build_server(true)
        .compile_fds(fds)?;
    // Messages only (package `onnx` -> OUT_DIR/onnx.rs).
    tonic_prost_build::configure()
        .build_client(false)
        .build_server(false)
        .compile_fds(protox::compile([ONNX_PROTO], ["proto"])?)?;
    Ok(())
}
