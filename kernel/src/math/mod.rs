//! Seeded randomness and fixed-order numeric kernels.
//!
//! Everything here is deterministic: the same inputs give the same bits on every machine,
//! build profile and CPU feature level.

pub mod gemm;
pub mod rng;

pub use rng::Rng;
