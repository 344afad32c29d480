//! libFuzzer target `http_detect`: see `harness::http_detect` in `fuzz/harness/http_detect.rs`.

#![no_main]

#[path = "../harness/mod.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::http_detect(data));
