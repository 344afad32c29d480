//! libFuzzer target `model_meta`: see `harness::model_meta` in `fuzz/harness/model_meta.rs`.

#![no_main]

#[path = "../harness/mod.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::model_meta(data));
