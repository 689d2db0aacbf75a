//! Adam (PyTorch semantics), Polyak averaging and parameter digests over flat slices.
//!
//! Adam and Polyak run on the widest SIMD path the CPU supports ([`best_path`]) and give
//! the bits of the portable scalar path on every path (elementwise, same IEEE operations).

use crate::math::pool::SendPtr;
use crate::math::simd::{Lanes, Path, best_path};

/// Adam hyper-parameters. They are `f64`, as PyTorch's Python floats: scalars derived from
/// them (bias corrections, step size) are computed in `f64` and rounded to `f32` once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// L2 penalty added to the gradient of **every** parameter (`g ← g + wd·θ`), as
    /// `torch.optim.Adam(weight_decay=…)`.
    pub weight_decay: f64,
    /// First-moment decay β1.
    pub beta1: f64,
    /// Second-moment decay β2.
    pub beta2: f64,
    /// Denominator epsilon.
    pub eps: f64,
}

impl AdamConfig {
    /// PyTorch's defaults with learning rate `lr`: no weight decay, betas (0.9, 0.999),
    /// eps 1e-8.
    pub fn new(lr: f64) -> AdamConfig {
        AdamConfig { lr, weight_decay: 0.0, beta1: 0.9, beta2: 0.999, eps: 1e-8 }
    }

    /// The same configuration with weight decay `wd`.
    pub fn weight_decay(mut self, wd: f64) -> AdamConfig {
        self.weight_decay = wd;
        self
    }
}

impl Default for AdamConfig {
    /// `AdamConfig::new(1e-3)`, PyTorch's default learning rate.
    fn default() -> AdamConfig {
        AdamConfig::new(1e-3)
    }
}

/// The per-step scalars of Adam step `t` (1-based), as PyTorch's single-tensor Adam forms
/// them.
#[derive(Clone, Copy, Debug)]
pub(crate) struct AdamStep {
    /// `1 − β1`, the lerp weight of the first moment.
    w1: f32,
    beta2: f32,
    one_minus_beta2: f32,
    wd: f32,
    eps: f32,
    /// `−lr / (1 − β1^t)`.
    neg_step: f32,
    /// `√(1 − β2^t)`.
    bc2_sqrt: f32,
}

impl AdamStep {
    pub fn new(cfg: &AdamConfig, t: u64) -> AdamStep {
        let tf = t as f64;
        let bc1 = 1.0 - libm::pow(cfg.beta1, tf);
        let bc2 = 1.0 - libm::pow(cfg.beta2, tf);
        AdamStep {
            w1: (1.0 - cfg.beta1) as f32,
            beta2: cfg.beta2 as f32,
            one_minus_beta2: (1.0 - cfg.beta2) as f32,
            wd: cfg.weight_decay as f32,
            eps: cfg.eps as f32,
            neg_step: (-(cfg.lr / bc1)) as f32,
            bc2_sqrt: libm::pow(bc2, 0.5) as f32,
        }
    }

    /// Updates one contiguous group of parameters whose gradient gets the extra `l2·θ`
    /// (a per-layer weight decay; `0` for none). Per element, in this order:
    ///
    /// ```text
    /// g ← grad + l2·θ            (only when l2 ≠ 0: the explicit ‖W‖²·l2/2 loss term)
    /// g ← g + wd·θ               (only when wd ≠ 0: Adam's weight_decay)
    /// m ← m + (1−β1)·(g − m)     (PyTorch's lerp, one fused multiply-add; = β1·m + (1−β1)·g)
    /// v ← β2·v + ((1−β2)·g)·g
    /// θ ← θ + (−lr/bc1 · m) / (√v / √bc2 + eps)
    /// ```
    ///
    /// Each step is one correctly rounded IEEE operation (the products and sums as written,
    /// the fused multiply-add, `√`, `/`), so the SIMD paths, which run the same sequence on
    /// 8 or 16 elements at a time, give exactly the bits of the scalar path.
    pub fn apply(&self, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], l2: f32) {
        self.apply_on(best_path(), p, g, m, v, l2);
    }

    /// [`AdamStep::apply`] on `path`, which must be supported by this CPU
    /// ([`Path::is_supported`]; an unsupported path runs the scalar code).
    pub(crate) fn apply_on(
        &self,
        path: Path,
        p: &mut [f32],
        g: &[f32],
        m: &mut [f32],
        v: &mut [f32],
        l2: f32,
    ) {
        assert!(g.len() == p.len() && m.len() == p.len() && v.len() == p.len(), "adam: lengths differ");
        if crate::math::pool::threads() > 1 && p.len() >= crate::math::pool::PAR_MIN_ELEMS {
            // Elementwise: split into ranges over the current pool (the same bits).
            let (pp, mp, vp) = (SendPtr(p.as_mut_ptr()), SendPtr(m.as_mut_ptr()), SendPtr(v.as_mut_ptr()));
            crate::math::pool::par_ranges(p.len(), &|r| {
                let len = r.end - r.start;
                // SAFETY: each range is written by one task only; all four slices have p.len().
                let (ps, ms, vs) = unsafe {
                    (
                        std::slice::from_raw_parts_mut(pp.get().add(r.start), len),
                        std::slice::from_raw_parts_mut(mp.get().add(r.start), len),
                        std::slice::from_raw_parts_mut(vp.get().add(r.start), len),
                    )
                };
                self.apply_on(path, ps, &g[r], ms, vs, l2);
            });
            return;
        }
        match path {
            // SAFETY: the path is supported (checked here).
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 if path.is_supported() => unsafe { x86::adam_avx512(self, p, g, m, v, l2) },
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 if path.is_supported() => unsafe { x86::adam_avx2(self, p, g, m, v, l2) },
            _ => adam_lanes::<f32>(self, p, g, m, v, l2),
        }
    }
}

/// The per-element Adam sequence of [`AdamStep::apply`] on one vector of lanes.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn adam_elem<S: Lanes>(k: &AdamStep, l2: f32, th: S, g: S, m: S, v: S) -> (S, S, S) {
    let mut gi = g;
    if l2 != 0.0 {
        gi = S::add(gi, S::mul(S::splat(l2), th));
    }
    if k.wd != 0.0 {
        gi = S::add(gi, S::mul(S::splat(k.wd), th));
    }
    let mi = S::fma(S::sub(gi, m), S::splat(k.w1), m);
    let vi = S::add(S::mul(v, S::splat(k.beta2)), S::mul(S::mul(S::splat(k.one_minus_beta2), gi), gi));
    let denom = S::add(S::div(S::sqrt(vi), S::splat(k.bc2_sqrt)), S::splat(k.eps));
    let th = S::add(th, S::div(S::mul(S::splat(k.neg_step), mi), denom));
    (th, mi, vi)
}

/// [`AdamStep::apply`] on lanes of `S`, the tail one element at a time (same sequence).
#[inline(always)]
fn adam_lanes<S: Lanes>(k: &AdamStep, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], l2: f32) {
    let n = p.len().min(g.len()).min(m.len()).min(v.len());
    let mut i = 0;
    while i + S::N <= n {
        // SAFETY: i + N <= n <= every length.
        unsafe {
            let (pp, mp, vp) = (p.as_mut_ptr().add(i), m.as_mut_ptr().add(i), v.as_mut_ptr().add(i));
            let (th, mi, vi) =
                adam_elem::<S>(k, l2, S::load(pp), S::load(g.as_ptr().add(i)), S::load(mp), S::load(vp));
            S::store(pp, th);
            S::store(mp, mi);
            S::store(vp, vi);
        }
        i += S::N;
    }
    for j in i..n {
        let (th, mi, vi) = adam_elem::<f32>(k, l2, p[j], g[j], m[j], v[j]);
        p[j] = th;
        m[j] = mi;
        v[j] = vi;
    }
}

/// `target ← τ·online + (1 − τ)·target` on lanes of `S` (two rounded products, then a sum).
#[inline(always)]
fn polyak_lanes<S: Lanes>(target: &mut [f32], online: &[f32], t: f32, u: f32) {
    let n = target.len().min(online.len());
    let (tv, uv) = (S::splat(t), S::splat(u));
    let mut i = 0;
    while i + S::N <= n {
        // SAFETY: i + N <= n <= both lengths.
        unsafe {
            let tp = target.as_mut_ptr().add(i);
            S::store(tp, S::add(S::mul(tv, S::load(online.as_ptr().add(i))), S::mul(uv, S::load(tp))));
        }
        i += S::N;
    }
    for j in i..n {
        target[j] = t * online[j] + u * target[j];
    }
}

/// The `#[target_feature]` instances of the lane kernels.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{AdamStep, adam_lanes, polyak_lanes};
    use std::arch::x86_64::{__m256, __m512};

    /// [`AdamStep::apply`] on AVX-512F lanes.
    ///
    /// # Safety
    ///
    /// The CPU supports AVX-512F. The slices may have any lengths (the shortest bounds the
    /// work).
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn adam_avx512(
        k: &AdamStep,
        p: &mut [f32],
        g: &[f32],
        m: &mut [f32],
        v: &mut [f32],
        l2: f32,
    ) {
        adam_lanes::<__m512>(k, p, g, m, v, l2)
    }

    /// [`AdamStep::apply`] on AVX2 lanes with FMA.
    ///
    /// # Safety
    ///
    /// The CPU supports AVX2 and FMA. The slices may have any lengths (the shortest bounds
    /// the work).
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn adam_avx2(
        k: &AdamStep,
        p: &mut [f32],
        g: &[f32],
        m: &mut [f32],
        v: &mut [f32],
        l2: f32,
    ) {
        adam_lanes::<__m256>(k, p, g, m, v, l2)
    }

    /// [`super::polyak`] on AVX-512F lanes (`t = τ`, `u = 1 − τ`).
    ///
    /// # Safety
    ///
    /// The CPU supports AVX-512F. The slices may have any lengths (the shorter bounds the
    /// work).
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn polyak_avx512(target: &mut [f32], online: &[f32], t: f32, u: f32) {
        polyak_lanes::<__m512>(target, online, t, u)
    }

    /// [`super::polyak`] on AVX2 lanes with FMA (`t = τ`, `u = 1 − τ`).
    ///
    /// # Safety
    ///
    /// The CPU supports AVX2 and FMA. The slices may have any lengths (the shorter bounds
    /// the work).
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn polyak_avx2(target: &mut [f32], online: &[f32], t: f32, u: f32) {
        polyak_lanes::<__m256>(target, online, t, u)
    }
}

/// `target ← τ·online + (1 − τ)·target`, elementwise, as PyTorch's
/// `tau * p + (1 - tau) * tp` (both products rounded, then added; `1 − τ` formed in `f64`).
/// Vectorised; every path gives the scalar bits.
pub fn polyak(target: &mut [f32], online: &[f32], tau: f64) {
    polyak_on(best_path(), target, online, tau);
}

/// [`polyak`] on `path` (an unsupported path runs the scalar code).
pub(crate) fn polyak_on(path: Path, target: &mut [f32], online: &[f32], tau: f64) {
    assert_eq!(target.len(), online.len(), "polyak: parameter counts differ");
    if crate::math::pool::threads() > 1 && target.len() >= crate::math::pool::PAR_MIN_ELEMS {
        let tp = SendPtr(target.as_mut_ptr());
        crate::math::pool::par_ranges(target.len(), &|r| {
            // SAFETY: each range is written by one task only.
            let ts = unsafe { std::slice::from_raw_parts_mut(tp.get().add(r.start), r.end - r.start) };
            polyak_on(path, ts, &online[r], tau);
        });
        return;
    }
    let t = tau as f32;
    let u = (1.0 - tau) as f32;
    match path {
        // SAFETY: the path is supported (checked here).
        #[cfg(target_arch = "x86_64")]
        Path::Avx512 if path.is_supported() => unsafe { x86::polyak_avx512(target, online, t, u) },
        #[cfg(target_arch = "x86_64")]
        Path::Avx2 if path.is_supported() => unsafe { x86::polyak_avx2(target, online, t, u) },
        _ => polyak_lanes::<f32>(target, online, t, u),
    }
}

/// 64-bit FNV-1a over the little-endian bytes of each value's bit pattern, in slice order.
pub fn digest(values: &[f32]) -> u64 {
    digest_continue(0xCBF2_9CE4_8422_2325, values)
}

/// Continues an FNV-1a digest over more values (so several slices hash as one).
/// The four bytes of a value are written out (little-endian order, as the byte-wise
/// definition): no inner loop, so a build with coverage instrumentation (the fuzzers) does not
/// trace a comparison per byte.
pub fn digest_continue(mut h: u64, values: &[f32]) -> u64 {
    const PRIME: u64 = 0x0000_0100_0000_01B3;
    for v in values {
        let x = v.to_bits();
        h = (h ^ (x & 0xFF) as u64).wrapping_mul(PRIME);
        h = (h ^ ((x >> 8) & 0xFF) as u64).wrapping_mul(PRIME);
        h = (h ^ ((x >> 16) & 0xFF) as u64).wrapping_mul(PRIME);
        h = (h ^ (x >> 24) as u64).wrapping_mul(PRIME);
    }
    h
}
