//! libFuzzer target `safety`: the property code is `ites_fuzz_targets::safety` (fuzz-targets/src/safety.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| targets::safety(data));
