//! libFuzzer target `env_step`: the property code is `ites_fuzz_targets::env_step` (fuzz-targets/src/env_step.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| targets::env_step(data));
