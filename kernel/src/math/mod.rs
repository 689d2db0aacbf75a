//! Seeded randomness and fixed-order numeric kernels.
//!
//! Everything here is deterministic: the same inputs give the same bits on every machine,
//! build profile and CPU feature level. The SIMD paths of [`gemm`] and [`vecops`] are chosen
//! at run time ([`simd::best_path`]) and reproduce the scalar path bit for bit.

#[cfg(feature = "bench")]
pub mod bench;
pub mod fpenv;
pub mod gemm;
pub mod persist;
pub mod pool;
pub mod rng;
pub mod simd;
pub mod vecops;

pub use fpenv::AgentFpEnv;
pub use rng::Rng;
pub use simd::{Path, PathUnavailable, available_paths, best_path};
