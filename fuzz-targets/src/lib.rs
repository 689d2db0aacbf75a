//! The property code of the fuzz targets in `fuzz/` (docs/fuzzing.md).
//!
//! Each target is one function of the input bytes, decoded with `arbitrary::Unstructured`;
//! a broken property panics. The cargo-fuzz crate in `fuzz/` (its own workspace, nightly,
//! AddressSanitizer) calls these functions from libFuzzer; `tests/replay.rs` replays every
//! committed corpus and regression input through the same functions on stable.
//!
//! The C ABI is reached as Rust functions through `ffi/rlib` (libites' own source built as a
//! Rust library), so its allocator and panic boundary are the ones a C host gets.

pub mod abi;
pub mod checkpoint;
pub mod common;
pub mod config;
pub mod env_step;
pub mod recording;
pub mod safety;

pub use abi::abi;
pub use checkpoint::checkpoint;
pub use config::config;
pub use env_step::env_step;
pub use recording::recording;
pub use safety::safety;

/// A target: a function of the input bytes that panics when a property breaks.
pub type Target = fn(&[u8]);

/// Every target by name, as the fuzz crate and the replay test name them.
pub const TARGETS: [(&str, Target); 6] = [
    ("safety", safety),
    ("abi", abi),
    ("config", config),
    ("env_step", env_step),
    ("checkpoint", checkpoint),
    ("recording", recording),
];
