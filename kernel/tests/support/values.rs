//! Test values and their bit patterns.
//!
//! Include it in a test binary with `#[path = "support/values.rs"] mod values;`.
#![allow(dead_code)]

use ites::math::Rng;

/// `n` values drawn uniformly from `[lo, hi)`, one `range_f32` draw each, in order.
pub fn random_vec(rng: &mut Rng, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..n).map(|_| rng.range_f32(lo, hi)).collect()
}

/// The bit patterns of `v`, for comparisons that must hold bit for bit (`-0.0 ≠ +0.0`).
pub fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}
