//! libFuzzer target `erpn_decode`: see `harness::erpn_decode` in `fuzz/harness.rs`.

#![no_main]

#[path = "../harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::erpn_decode(data));
