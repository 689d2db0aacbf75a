//! Run-time CPU dispatch and the lane abstraction the SIMD kernels are written against.
//!
//! Every numeric kernel in [`crate::math`] has a portable scalar path and, on x86-64, AVX2+FMA
//! and AVX-512F paths. All paths give **the same bits** (NaN payloads aside): each kernel is a
//! fixed sequence of IEEE-754 operations per output element (add, sub, mul, div, fused
//! multiply-add, compare/select, exact integer bit manipulation), and the SIMD paths only run
//! many of those sequences side by side.
//!
//! The best path is detected once per process ([`best_path`]). The environment variable
//! `ITES_SIMD` (`scalar`, `avx2` or `avx512`), read once at the first call, caps it, so a whole
//! program can be run on the scalar path to check that nothing changes.

use std::sync::atomic::{AtomicU8, Ordering};

/// A code path of the numeric kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Path {
    /// Portable Rust; the reference every other path reproduces bit for bit.
    Scalar,
    /// 256-bit AVX2 with FMA.
    Avx2,
    /// 512-bit AVX-512F.
    Avx512,
}

/// A kernel was asked to run on a path this CPU does not support.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PathUnavailable(pub Path);

impl std::fmt::Display for PathUnavailable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "the {} kernel path is not available on this CPU", self.0.name())
    }
}

impl std::error::Error for PathUnavailable {}

impl Path {
    /// Every path, from the most portable to the widest.
    pub const ALL: [Path; 3] = [Path::Scalar, Path::Avx2, Path::Avx512];

    /// A short lower-case name (`scalar`, `avx2`, `avx512`).
    pub fn name(self) -> &'static str {
        match self {
            Path::Scalar => "scalar",
            Path::Avx2 => "avx2",
            Path::Avx512 => "avx512",
        }
    }

    /// Whether this CPU can run the path (ignores `ITES_SIMD`).
    pub fn is_supported(self) -> bool {
        match self {
            Path::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => std::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// `Ok(())` when the CPU supports the path.
    pub fn check(self) -> Result<(), PathUnavailable> {
        if self.is_supported() { Ok(()) } else { Err(PathUnavailable(self)) }
    }
}

const UNKNOWN: u8 = 0xFF;
static BEST: AtomicU8 = AtomicU8::new(UNKNOWN);

fn detect() -> Path {
    let cap = match std::env::var("ITES_SIMD").as_deref() {
        Ok("scalar") => Path::Scalar,
        Ok("avx2") => Path::Avx2,
        _ => Path::Avx512,
    };
    let mut best = Path::Scalar;
    for p in Path::ALL {
        if p <= cap && p.is_supported() {
            best = p;
        }
    }
    best
}

/// The path the kernels use by default: the widest one the CPU supports, capped by `ITES_SIMD`.
/// Detected once and cached.
#[inline]
pub fn best_path() -> Path {
    match BEST.load(Ordering::Relaxed) {
        0 => Path::Scalar,
        1 => Path::Avx2,
        2 => Path::Avx512,
        _ => {
            let p = detect();
            BEST.store(p as u8, Ordering::Relaxed);
            p
        }
    }
}

/// The paths this CPU supports, scalar first (ignores `ITES_SIMD`, so tests and benchmarks can
/// compare every path).
pub fn available_paths() -> &'static [Path] {
    static ALL: [Path; 3] = Path::ALL;
    let mut n = 1;
    while n < ALL.len() && ALL[n].is_supported() {
        n += 1;
    }
    &ALL[..n]
}

/// A vector of `f32` lanes with the IEEE operations the kernels are built from.
///
/// Implemented for `f32` (one lane, the scalar path) and, on x86-64, for `__m256` and
/// `__m512`. Every operation has exactly the same per-lane result in every implementation
/// (`max`/`min` follow the x86 rule: `max(a, b) = if a > b { a } else { b }`).
///
/// # Safety
///
/// The SIMD implementations execute AVX2/FMA or AVX-512F instructions, in their safe methods
/// too: they may only be used from code that has checked [`Path::is_supported`] (the
/// dispatchers do), inside functions compiled with those features enabled. Each
/// implementation's `unsafe` methods carry the contracts stated on the declarations below.
pub(crate) unsafe trait Lanes: Copy {
    /// Number of lanes.
    const N: usize;
    /// A per-lane condition.
    type Mask: Copy;

    /// Loads `N` consecutive values from `p` (no alignment needed).
    ///
    /// # Safety
    ///
    /// `p` is valid for `N` reads of `f32`, and the CPU supports the implementation's
    /// instructions (see the trait's safety note).
    unsafe fn load(p: *const f32) -> Self;
    /// Stores `N` consecutive values to `p` (no alignment needed).
    ///
    /// # Safety
    ///
    /// `p` is valid for `N` writes of `f32`, and the CPU supports the implementation's
    /// instructions.
    unsafe fn store(p: *mut f32, v: Self);
    /// Loads the lanes set in `m` from `p + lane` (the others are 0).
    ///
    /// # Safety
    ///
    /// `p + l` is valid for one read for every lane `l` set in `m` (the others are not
    /// touched), and the CPU supports the implementation's instructions.
    unsafe fn load_m(p: *const f32, m: Self::Mask) -> Self;
    /// Stores the lanes set in `m` to `p + lane`.
    ///
    /// # Safety
    ///
    /// `p + l` is valid for one write for every lane `l` set in `m` (the others are not
    /// touched), and the CPU supports the implementation's instructions.
    unsafe fn store_m(p: *mut f32, m: Self::Mask, v: Self);
    /// The condition "lane index < n".
    fn first(n: usize) -> Self::Mask;
    /// Lane `l` set in `m` loads `p[l·stride]` (the others are 0).
    ///
    /// # Safety
    ///
    /// `p + l·stride` is valid for one read for every lane `l` set in `m`, `stride·N` fits
    /// in an `i32`, and the CPU supports the implementation's instructions.
    unsafe fn gather_m(p: *const f32, stride: usize, m: Self::Mask) -> Self;

    fn splat(x: f32) -> Self;
    fn zero() -> Self;
    fn add(a: Self, b: Self) -> Self;
    fn sub(a: Self, b: Self) -> Self;
    fn mul(a: Self, b: Self) -> Self;
    fn div(a: Self, b: Self) -> Self;
    /// Correctly rounded square root (IEEE `sqrt`, the same bits on every path).
    fn sqrt(a: Self) -> Self;
    /// `a·b + c` with one rounding.
    fn fma(a: Self, b: Self, c: Self) -> Self;
    /// `if a > b { a } else { b }` per lane.
    fn max(a: Self, b: Self) -> Self;
    /// `if a < b { a } else { b }` per lane.
    fn min(a: Self, b: Self) -> Self;
    fn gt(a: Self, b: Self) -> Self::Mask;
    fn lt(a: Self, b: Self) -> Self::Mask;
    fn le(a: Self, b: Self) -> Self::Mask;
    fn is_nan(a: Self) -> Self::Mask;
    /// `if m { a } else { b }` per lane.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// Clears the sign bit.
    fn abs(a: Self) -> Self;
    /// Sets the sign bit.
    fn neg_abs(a: Self) -> Self;
    /// Flips the sign bit.
    fn neg(a: Self) -> Self;
    /// `mag` with the sign bit of `s` or-ed in.
    fn or_sign(mag: Self, s: Self) -> Self;
    /// For `t = MAGIC + n` (`MAGIC = 1.5·2²³`, integer `n` in [−252, 128]), returns
    /// `(2^⌊n/2⌋, 2^(n-⌊n/2⌋))` built from the bits of `t` with exact integer arithmetic.
    fn pow2_split(t: Self) -> (Self, Self);
}

/// Bits of `1.5·2²³`, the round-to-integer magic constant used by [`Lanes::pow2_split`].
pub(crate) const MAGIC_BITS: i32 = 0x4B40_0000;

// SAFETY: plain Rust arithmetic, valid everywhere.
unsafe impl Lanes for f32 {
    const N: usize = 1;
    type Mask = bool;

    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        unsafe { *p }
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: Self) {
        unsafe { *p = v }
    }
    #[inline(always)]
    unsafe fn load_m(p: *const f32, m: bool) -> Self {
        if m { unsafe { *p } } else { 0.0 }
    }
    #[inline(always)]
    unsafe fn store_m(p: *mut f32, m: bool, v: Self) {
        if m {
            unsafe { *p = v }
        }
    }
    #[inline(always)]
    fn first(n: usize) -> bool {
        n > 0
    }
    #[inline(always)]
    unsafe fn gather_m(p: *const f32, _stride: usize, m: bool) -> Self {
        if m { unsafe { *p } } else { 0.0 }
    }
    #[inline(always)]
    fn splat(x: f32) -> Self {
        x
    }
    #[inline(always)]
    fn zero() -> Self {
        0.0
    }
    #[inline(always)]
    fn add(a: Self, b: Self) -> Self {
        a + b
    }
    #[inline(always)]
    fn sub(a: Self, b: Self) -> Self {
        a - b
    }
    #[inline(always)]
    fn mul(a: Self, b: Self) -> Self {
        a * b
    }
    #[inline(always)]
    fn div(a: Self, b: Self) -> Self {
        a / b
    }
    #[inline(always)]
    fn sqrt(a: Self) -> Self {
        a.sqrt()
    }
    #[inline(always)]
    fn fma(a: Self, b: Self, c: Self) -> Self {
        a.mul_add(b, c)
    }
    #[inline(always)]
    fn max(a: Self, b: Self) -> Self {
        if a > b { a } else { b }
    }
    #[inline(always)]
    fn min(a: Self, b: Self) -> Self {
        if a < b { a } else { b }
    }
    #[inline(always)]
    fn gt(a: Self, b: Self) -> bool {
        a > b
    }
    #[inline(always)]
    fn lt(a: Self, b: Self) -> bool {
        a < b
    }
    #[inline(always)]
    fn le(a: Self, b: Self) -> bool {
        a <= b
    }
    #[inline(always)]
    fn is_nan(a: Self) -> bool {
        a.is_nan()
    }
    #[inline(always)]
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m { a } else { b }
    }
    #[inline(always)]
    fn abs(a: Self) -> Self {
        f32::from_bits(a.to_bits() & 0x7FFF_FFFF)
    }
    #[inline(always)]
    fn neg_abs(a: Self) -> Self {
        f32::from_bits(a.to_bits() | 0x8000_0000)
    }
    #[inline(always)]
    fn neg(a: Self) -> Self {
        f32::from_bits(a.to_bits() ^ 0x8000_0000)
    }
    #[inline(always)]
    fn or_sign(mag: Self, s: Self) -> Self {
        f32::from_bits(mag.to_bits() | (s.to_bits() & 0x8000_0000))
    }
    #[inline(always)]
    fn pow2_split(t: Self) -> (Self, Self) {
        let n = (t.to_bits() as i32).wrapping_sub(MAGIC_BITS);
        let n1 = n >> 1;
        let n2 = n - n1;
        (f32::from_bits(((n1 + 127) << 23) as u32), f32::from_bits(((n2 + 127) << 23) as u32))
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Lanes, MAGIC_BITS};
    use std::arch::x86_64::*;

    // SAFETY: only used by dispatchers after checking avx2 and fma.
    unsafe impl Lanes for __m256 {
        const N: usize = 8;
        type Mask = __m256;

        #[inline(always)]
        unsafe fn load(p: *const f32) -> Self {
            unsafe { _mm256_loadu_ps(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: Self) {
            unsafe { _mm256_storeu_ps(p, v) }
        }
        #[inline(always)]
        unsafe fn load_m(p: *const f32, m: __m256) -> Self {
            unsafe { _mm256_maskload_ps(p, _mm256_castps_si256(m)) }
        }
        #[inline(always)]
        unsafe fn store_m(p: *mut f32, m: __m256, v: Self) {
            unsafe { _mm256_maskstore_ps(p, _mm256_castps_si256(m), v) }
        }
        #[inline(always)]
        fn first(n: usize) -> __m256 {
            let n = n.min(8) as i32;
            unsafe {
                let idx = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
                _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(n), idx))
            }
        }
        #[inline(always)]
        unsafe fn gather_m(p: *const f32, stride: usize, m: __m256) -> Self {
            unsafe {
                let idx = _mm256_mullo_epi32(
                    _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
                    _mm256_set1_epi32(stride as i32),
                );
                _mm256_mask_i32gather_ps::<4>(_mm256_setzero_ps(), p, idx, m)
            }
        }
        #[inline(always)]
        fn splat(x: f32) -> Self {
            unsafe { _mm256_set1_ps(x) }
        }
        #[inline(always)]
        fn zero() -> Self {
            unsafe { _mm256_setzero_ps() }
        }
        #[inline(always)]
        fn add(a: Self, b: Self) -> Self {
            unsafe { _mm256_add_ps(a, b) }
        }
        #[inline(always)]
        fn sub(a: Self, b: Self) -> Self {
            unsafe { _mm256_sub_ps(a, b) }
        }
        #[inline(always)]
        fn mul(a: Self, b: Self) -> Self {
            unsafe { _mm256_mul_ps(a, b) }
        }
        #[inline(always)]
        fn div(a: Self, b: Self) -> Self {
            unsafe { _mm256_div_ps(a, b) }
        }
        #[inline(always)]
        fn sqrt(a: Self) -> Self {
            unsafe { _mm256_sqrt_ps(a) }
        }
        #[inline(always)]
        fn fma(a: Self, b: Self, c: Self) -> Self {
            unsafe { _mm256_fmadd_ps(a, b, c) }
        }
        #[inline(always)]
        fn max(a: Self, b: Self) -> Self {
            unsafe { _mm256_max_ps(a, b) }
        }
        #[inline(always)]
        fn min(a: Self, b: Self) -> Self {
            unsafe { _mm256_min_ps(a, b) }
        }
        #[inline(always)]
        fn gt(a: Self, b: Self) -> __m256 {
            unsafe { _mm256_cmp_ps::<_CMP_GT_OQ>(a, b) }
        }
        #[inline(always)]
        fn lt(a: Self, b: Self) -> __m256 {
            unsafe { _mm256_cmp_ps::<_CMP_LT_OQ>(a, b) }
        }
        #[inline(always)]
        fn le(a: Self, b: Self) -> __m256 {
            unsafe { _mm256_cmp_ps::<_CMP_LE_OQ>(a, b) }
        }
        #[inline(always)]
        fn is_nan(a: Self) -> __m256 {
            unsafe { _mm256_cmp_ps::<_CMP_UNORD_Q>(a, a) }
        }
        #[inline(always)]
        fn select(m: __m256, a: Self, b: Self) -> Self {
            unsafe { _mm256_blendv_ps(b, a, m) }
        }
        #[inline(always)]
        fn abs(a: Self) -> Self {
            unsafe { _mm256_andnot_ps(_mm256_set1_ps(-0.0), a) }
        }
        #[inline(always)]
        fn neg_abs(a: Self) -> Self {
            unsafe { _mm256_or_ps(_mm256_set1_ps(-0.0), a) }
        }
        #[inline(always)]
        fn neg(a: Self) -> Self {
            unsafe { _mm256_xor_ps(_mm256_set1_ps(-0.0), a) }
        }
        #[inline(always)]
        fn or_sign(mag: Self, s: Self) -> Self {
            unsafe { _mm256_or_ps(mag, _mm256_and_ps(s, _mm256_set1_ps(-0.0))) }
        }
        #[inline(always)]
        fn pow2_split(t: Self) -> (Self, Self) {
            unsafe {
                let n = _mm256_sub_epi32(_mm256_castps_si256(t), _mm256_set1_epi32(MAGIC_BITS));
                let n1 = _mm256_srai_epi32::<1>(n);
                let n2 = _mm256_sub_epi32(n, n1);
                let bias = _mm256_set1_epi32(127);
                (
                    _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(n1, bias))),
                    _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(n2, bias))),
                )
            }
        }
    }

    // SAFETY: only used by dispatchers after checking avx512f.
    unsafe impl Lanes for __m512 {
        const N: usize = 16;
        type Mask = __mmask16;

        #[inline(always)]
        unsafe fn load(p: *const f32) -> Self {
            unsafe { _mm512_loadu_ps(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: Self) {
            unsafe { _mm512_storeu_ps(p, v) }
        }
        #[inline(always)]
        unsafe fn load_m(p: *const f32, m: __mmask16) -> Self {
            unsafe { _mm512_maskz_loadu_ps(m, p) }
        }
        #[inline(always)]
        unsafe fn store_m(p: *mut f32, m: __mmask16, v: Self) {
            unsafe { _mm512_mask_storeu_ps(p, m, v) }
        }
        #[inline(always)]
        fn first(n: usize) -> __mmask16 {
            if n >= 16 { 0xFFFF } else { (1u16 << n) - 1 }
        }
        #[inline(always)]
        unsafe fn gather_m(p: *const f32, stride: usize, m: __mmask16) -> Self {
            unsafe {
                let idx = _mm512_mullo_epi32(
                    _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
                    _mm512_set1_epi32(stride as i32),
                );
                _mm512_mask_i32gather_ps::<4>(_mm512_setzero_ps(), m, idx, p)
            }
        }
        #[inline(always)]
        fn splat(x: f32) -> Self {
            unsafe { _mm512_set1_ps(x) }
        }
        #[inline(always)]
        fn zero() -> Self {
            unsafe { _mm512_setzero_ps() }
        }
        #[inline(always)]
        fn add(a: Self, b: Self) -> Self {
            unsafe { _mm512_add_ps(a, b) }
        }
        #[inline(always)]
        fn sub(a: Self, b: Self) -> Self {
            unsafe { _mm512_sub_ps(a, b) }
        }
        #[inline(always)]
        fn mul(a: Self, b: Self) -> Self {
            unsafe { _mm512_mul_ps(a, b) }
        }
        #[inline(always)]
        fn div(a: Self, b: Self) -> Self {
            unsafe { _mm512_div_ps(a, b) }
        }
        #[inline(always)]
        fn sqrt(a: Self) -> Self {
            unsafe { _mm512_sqrt_ps(a) }
        }
        #[inline(always)]
        fn fma(a: Self, b: Self, c: Self) -> Self {
            unsafe { _mm512_fmadd_ps(a, b, c) }
        }
        #[inline(always)]
        fn max(a: Self, b: Self) -> Self {
            unsafe { _mm512_max_ps(a, b) }
        }
        #[inline(always)]
        fn min(a: Self, b: Self) -> Self {
            unsafe { _mm512_min_ps(a, b) }
        }
        #[inline(always)]
        fn gt(a: Self, b: Self) -> __mmask16 {
            unsafe { _mm512_cmp_ps_mask::<_CMP_GT_OQ>(a, b) }
        }
        #[inline(always)]
        fn lt(a: Self, b: Self) -> __mmask16 {
            unsafe { _mm512_cmp_ps_mask::<_CMP_LT_OQ>(a, b) }
        }
        #[inline(always)]
        fn le(a: Self, b: Self) -> __mmask16 {
            unsafe { _mm512_cmp_ps_mask::<_CMP_LE_OQ>(a, b) }
        }
        #[inline(always)]
        fn is_nan(a: Self) -> __mmask16 {
            unsafe { _mm512_cmp_ps_mask::<_CMP_UNORD_Q>(a, a) }
        }
        #[inline(always)]
        fn select(m: __mmask16, a: Self, b: Self) -> Self {
            unsafe { _mm512_mask_blend_ps(m, b, a) }
        }
        #[inline(always)]
        fn abs(a: Self) -> Self {
            unsafe {
                _mm512_castsi512_ps(_mm512_and_si512(_mm512_castps_si512(a), _mm512_set1_epi32(0x7FFF_FFFF)))
            }
        }
        #[inline(always)]
        fn neg_abs(a: Self) -> Self {
            unsafe {
                _mm512_castsi512_ps(_mm512_or_si512(_mm512_castps_si512(a), _mm512_set1_epi32(i32::MIN)))
            }
        }
        #[inline(always)]
        fn neg(a: Self) -> Self {
            unsafe {
                _mm512_castsi512_ps(_mm512_xor_si512(_mm512_castps_si512(a), _mm512_set1_epi32(i32::MIN)))
            }
        }
        #[inline(always)]
        fn or_sign(mag: Self, s: Self) -> Self {
            unsafe {
                let sign = _mm512_and_si512(_mm512_castps_si512(s), _mm512_set1_epi32(i32::MIN));
                _mm512_castsi512_ps(_mm512_or_si512(_mm512_castps_si512(mag), sign))
            }
        }
        #[inline(always)]
        fn pow2_split(t: Self) -> (Self, Self) {
            unsafe {
                let n = _mm512_sub_epi32(_mm512_castps_si512(t), _mm512_set1_epi32(MAGIC_BITS));
                let n1 = _mm512_srai_epi32::<1>(n);
                let n2 = _mm512_sub_epi32(n, n1);
                let bias = _mm512_set1_epi32(127);
                (
                    _mm512_castsi512_ps(_mm512_slli_epi32::<23>(_mm512_add_epi32(n1, bias))),
                    _mm512_castsi512_ps(_mm512_slli_epi32::<23>(_mm512_add_epi32(n2, bias))),
                )
            }
        }
    }
}
