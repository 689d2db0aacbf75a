//! libFuzzer target `config`: the property code is `ites_fuzz_targets::config` (fuzz-targets/src/config.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| targets::config(data));
