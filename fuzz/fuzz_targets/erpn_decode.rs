//! libFuzzer target `erpn_decode`: see `harness::erpn_decode` in `fuzz/harness/erpn_decode.rs`.

#![no_main]

#[path = "../harness/mod.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::erpn_decode(data));
