//! libFuzzer target `kitti_label`: see `harness::kitti_label` in `fuzz/harness.rs`.

#![no_main]

#[path = "../harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::kitti_label(data));
