//! libFuzzer target `kitti_calib`: see `harness::kitti_calib` in `fuzz/harness/kitti.rs`.

#![no_main]

#[path = "../harness/mod.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::kitti_calib(data));
