//! libFuzzer target `abi`: the property code is `ites_fuzz_targets::abi` (fuzz-targets/src/abi.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| targets::abi(data));
