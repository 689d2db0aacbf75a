//! libFuzzer target `recording`: the property code is `ites_fuzz_targets::recording` (fuzz-targets/src/recording.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| targets::recording(data));
