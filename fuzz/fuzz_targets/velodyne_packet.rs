//! libFuzzer target `velodyne_packet`: see `harness::velodyne_packet` in `fuzz/harness/velodyne_packet.rs`.

#![no_main]

#[path = "../harness/mod.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::velodyne_packet(data));
