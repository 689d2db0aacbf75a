//! libFuzzer target `checkpoint`: the property code is `ites_fuzz_targets::checkpoint` (fuzz-targets/src/checkpoint.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| targets::checkpoint(data));
