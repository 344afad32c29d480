//! libFuzzer target `grpc_detect`: see `harness::grpc_detect` in `fuzz/harness/grpc_detect.rs`.

#![no_main]

#[path = "../harness/mod.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::grpc_detect(data));
