//! libFuzzer target `kitti_label`: see `harness::kitti_label` in `fuzz/harness/kitti.rs`.

#![no_main]

#[path = "../harness/mod.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::kitti_label(data));
