//! libFuzzer target `pointcloud_bev`: see `harness::pointcloud_bev` in `fuzz/harness/pointcloud_bev.rs`.

#![no_main]

#[path = "../harness/mod.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::pointcloud_bev(data));
