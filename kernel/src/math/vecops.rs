//! Elementwise activations and vector helpers with bit-identical scalar and SIMD paths.
//!
//! The transcendental functions are the kernel's own: a fixed sequence of IEEE operations
//! (add, sub, mul, div, fma, compare/select and exact bit manipulation) per element, written
//! once against [`Lanes`] and run one lane at a time (scalar path) or 8/16 at a time (AVX2,
//! AVX-512). They do not call `libm`, so every path and platform gives the same bits. A NaN
//! input is returned unchanged by the forward functions.
//!
//! Op order, per element (`fma(a, b, c) = a·b + c` rounded once):
//!
//! - `exp(x)`: `xc = min(max(x, −170), 89)`; `t = fma(xc, log2 e, 1.5·2²³)`, `n = t − 1.5·2²³`
//!   (round to nearest); `r = fma(n, −ln2_hi, xc)`, `r = fma(n, −ln2_lo, r)`; Horner
//!   `p = c6; p = fma(p, r, c5) … fma(p, r, c2)` (Cephes `expf` coefficients), then
//!   `p = fma(p, r·r, r) + 1`; result `(p · 2^⌊n/2⌋) · 2^(n−⌊n/2⌋)` (two exact powers of two, so
//!   subnormal results are rounded once). Max error ≈ 1 ulp.
//! - `sigmoid(x)`: `a = −|x|`, `e = exp(a)` as its parts `(p, s1, s2)`, `q = 1/(1 + e)`;
//!   `x ≥ 0`: `q`; `x < 0`: `((q·p)·s1)·s2` (= `e·q` without rounding `e`).
//! - `swish(x) = x·sigmoid(x)`: `x ≥ 0`: `x·q`; `x < 0`: `((((max(x, −170)·q)·p)·s1)·s2`.
//! - `tanh(x)`: `a = |x|`; `a < 0.625`: `z = a·a`, odd Cephes polynomial
//!   `fma(P(z)·z, a, a)`; otherwise `1 − 2/(exp(2a) + 1)`; the sign of `x` is or-ed in.
//! - `softplus(x) = max(x, 0) + log1p(exp(−|x|))` with `log1p(u) = 2·atanh(s)`,
//!   `s = u/(u + 2)`, `z = s·s`, `t = s + s`, `fma(t·z, P(z), t)`, `P` the atanh series to `z⁶/15`.
//! - `relu(x) = if x <= 0 { 0 } else { x }` (NaN passes).
//! - backward (gradient `g` updated in place): relu `g = if x > 0 { g } else { 0 }`;
//!   tanh `g·fma(−y, y, 1)`; sigmoid `g·(y·(1 − y))`; swish `g·fma(x·s, 1 − s, s)`,
//!   `s = sigmoid(x)`.
//! - `axpy`: `y = fma(a, x, y)`; `scale`: `x = a·x`.
//! - `dot`/`sum`: 16 partial chains, element `i` going to chain `i mod 16` (`fma` for `dot`,
//!   `+` for `sum`, in index order, chains start at `+0`), then the fixed tree
//!   `c[j] + c[j+8]` (j < 8), `+ [j+4]` (j < 4), `+ [j+2]` (j < 2), `c[0] + c[1]`.
//!
//! Accuracy against an f64 `libm` reference over a dense sweep of the f32 line
//! (`tests/math_vecops.rs`): max error exp 1 ulp, tanh 1, softplus 2, sigmoid 3, swish 3
//! (the test allows 2, 2, 3, 4, 4). Limits: `exp(±∞) = ∞, +0`, `tanh(±∞) = ±1`,
//! `sigmoid(−∞) = 0`, `swish(−∞) = −0`, `softplus(−∞) = 0`; `±0` keep their sign where the
//! function is odd.

use super::simd::{Lanes, Path, PathUnavailable, best_path};

/// Lower clamp of the exponent argument: `n ≥ −246`, so both halves `2^⌊n/2⌋`, `2^(n−⌊n/2⌋)`
/// stay normal, and `e^x` (and `x·e^x`) underflow to zero below it.
const EXP_LO: f32 = -170.0;
const LOG2E: f32 = std::f32::consts::LOG2_E;
const MAGIC: f32 = 12_582_912.0; // 1.5·2²³
const LN2_HI: f32 = f32::from_bits(0x3F31_7200); // 0.693145751953125
const LN2_LO: f32 = f32::from_bits(0x35BF_BE8E); // 1.4286068e-6 = ln 2 − LN2_HI
// Cephes `expf` polynomial.
const E6: f32 = f32::from_bits(0x3950_6967); // 1.9875691e-4
const E5: f32 = f32::from_bits(0x3AB7_43CE); // 1.3981999e-3
const E4: f32 = f32::from_bits(0x3C08_8908); // 8.333452e-3
const E3: f32 = f32::from_bits(0x3D2A_A9C1); // 4.1665796e-2
const E2: f32 = f32::from_bits(0x3E2A_AAAA); // 0.16666666
const E1: f32 = 0.5;
// Cephes `tanhf` polynomial.
const T4: f32 = f32::from_bits(0xBBBA_F0EA); // -5.704989e-3
const T3: f32 = f32::from_bits(0x3CA9_134E); // 2.0639088e-2
const T2: f32 = f32::from_bits(0xBD5C_1E2D); // -5.3739715e-2
const T1: f32 = f32::from_bits(0x3E08_8393); // 0.13331442
const T0: f32 = f32::from_bits(0xBEAA_AA99); // -0.3333328

/// `exp(x) = (p·s1)·s2`, returned as its parts (for `x` not NaN).
#[inline(always)]
fn exp_parts<S: Lanes>(x: S) -> (S, S, S) {
    let xc = S::min(S::max(x, S::splat(EXP_LO)), S::splat(89.0));
    let t = S::fma(xc, S::splat(LOG2E), S::splat(MAGIC));
    let n = S::sub(t, S::splat(MAGIC));
    let r = S::fma(n, S::splat(-LN2_HI), xc);
    let r = S::fma(n, S::splat(-LN2_LO), r);
    let mut p = S::splat(E6);
    p = S::fma(p, r, S::splat(E5));
    p = S::fma(p, r, S::splat(E4));
    p = S::fma(p, r, S::splat(E3));
    p = S::fma(p, r, S::splat(E2));
    p = S::fma(p, r, S::splat(E1));
    p = S::fma(p, S::mul(r, r), r);
    p = S::add(p, S::splat(1.0));
    let (s1, s2) = S::pow2_split(t);
    (p, s1, s2)
}

#[inline(always)]
fn exp_v<S: Lanes>(x: S) -> S {
    let (p, s1, s2) = exp_parts(x);
    S::select(S::is_nan(x), x, S::mul(S::mul(p, s1), s2))
}

/// `(q, p, s1, s2)` with `q = 1/(1 + exp(−|x|))` and `exp(−|x|) = (p·s1)·s2`.
#[inline(always)]
fn sigmoid_parts<S: Lanes>(x: S) -> (S, S, S, S) {
    let (p, s1, s2) = exp_parts(S::neg_abs(x));
    let e = S::mul(S::mul(p, s1), s2);
    let q = S::div(S::splat(1.0), S::add(S::splat(1.0), e));
    (q, p, s1, s2)
}

#[inline(always)]
fn sigmoid_v<S: Lanes>(x: S) -> S {
    let (q, p, s1, s2) = sigmoid_parts(x);
    let neg = S::mul(S::mul(S::mul(q, p), s1), s2);
    let r = S::select(S::lt(x, S::zero()), neg, q);
    S::select(S::is_nan(x), x, r)
}

#[inline(always)]
fn swish_v<S: Lanes>(x: S) -> S {
    let (q, p, s1, s2) = sigmoid_parts(x);
    let xq = S::mul(x, q);
    let xc = S::max(x, S::splat(EXP_LO));
    let neg = S::mul(S::mul(S::mul(S::mul(xc, q), p), s1), s2);
    let r = S::select(S::lt(x, S::zero()), neg, xq);
    S::select(S::is_nan(x), x, r)
}

#[inline(always)]
fn tanh_v<S: Lanes>(x: S) -> S {
    let a = S::abs(x);
    let z = S::mul(a, a);
    let mut p = S::splat(T4);
    p = S::fma(p, z, S::splat(T3));
    p = S::fma(p, z, S::splat(T2));
    p = S::fma(p, z, S::splat(T1));
    p = S::fma(p, z, S::splat(T0));
    let small = S::fma(S::mul(p, z), a, a);
    let e = exp_v(S::add(a, a));
    let large = S::sub(S::splat(1.0), S::div(S::splat(2.0), S::add(e, S::splat(1.0))));
    let r = S::or_sign(S::select(S::lt(a, S::splat(0.625)), small, large), x);
    S::select(S::is_nan(x), x, r)
}

#[inline(always)]
fn softplus_v<S: Lanes>(x: S) -> S {
    let u = exp_v(S::neg_abs(x));
    let s = S::div(u, S::add(u, S::splat(2.0)));
    let z = S::mul(s, s);
    let mut p = S::splat(1.0 / 15.0);
    p = S::fma(p, z, S::splat(1.0 / 13.0));
    p = S::fma(p, z, S::splat(1.0 / 11.0));
    p = S::fma(p, z, S::splat(1.0 / 9.0));
    p = S::fma(p, z, S::splat(1.0 / 7.0));
    p = S::fma(p, z, S::splat(1.0 / 5.0));
    p = S::fma(p, z, S::splat(1.0 / 3.0));
    let t = S::add(s, s);
    let l = S::fma(S::mul(t, z), p, t);
    let r = S::add(S::max(x, S::zero()), l);
    S::select(S::is_nan(x), x, r)
}

#[inline(always)]
fn relu_v<S: Lanes>(x: S) -> S {
    S::select(S::le(x, S::zero()), S::zero(), x)
}

#[inline(always)]
fn relu_bwd_v<S: Lanes>(x: S, g: S) -> S {
    S::select(S::gt(x, S::zero()), g, S::zero())
}

#[inline(always)]
fn tanh_bwd_v<S: Lanes>(y: S, g: S) -> S {
    S::mul(g, S::fma(S::neg(y), y, S::splat(1.0)))
}

#[inline(always)]
fn sigmoid_bwd_v<S: Lanes>(y: S, g: S) -> S {
    S::mul(g, S::mul(y, S::sub(S::splat(1.0), y)))
}

#[inline(always)]
fn swish_bwd_v<S: Lanes>(x: S, g: S) -> S {
    let s = sigmoid_v(x);
    S::mul(g, S::fma(S::mul(x, s), S::sub(S::splat(1.0), s), s))
}

/// `e^x` (the kernel's own; see the module docs for the op order).
#[inline]
pub fn exp_f32(x: f32) -> f32 {
    exp_v(x)
}
/// `1/(1 + e^−x)`.
#[inline]
pub fn sigmoid_f32(x: f32) -> f32 {
    sigmoid_v(x)
}
/// `x·sigmoid(x)` (SiLU).
#[inline]
pub fn swish_f32(x: f32) -> f32 {
    swish_v(x)
}
/// `tanh x`.
#[inline]
pub fn tanh_f32(x: f32) -> f32 {
    tanh_v(x)
}
/// `ln(1 + e^x)`.
#[inline]
pub fn softplus_f32(x: f32) -> f32 {
    softplus_v(x)
}
/// `max(x, 0)` (NaN passes, `−0 → +0`).
#[inline]
pub fn relu_f32(x: f32) -> f32 {
    relu_v(x)
}

// ---- drivers ------------------------------------------------------------------------------

/// An elementwise function, written once for every [`Lanes`] type. (A trait rather than a
/// function value so the body inlines into each `#[target_feature]` driver.)
trait Unary {
    fn f<S: Lanes>(x: S) -> S;
}

/// An elementwise function of two inputs `(a, g)` giving the new `g`.
trait Binary {
    fn f<S: Lanes>(a: S, g: S) -> S;
}

macro_rules! op_struct {
    ($($op:ident: $tr:ident($($a:ident),*) = $f:ident;)*) => {$(
        struct $op;
        impl $tr for $op {
            #[inline(always)]
            fn f<S: Lanes>($($a: S),*) -> S {
                $f($($a),*)
            }
        }
    )*};
}

op_struct! {
    ExpOp: Unary(x) = exp_v;
    SigmoidOp: Unary(x) = sigmoid_v;
    SwishOp: Unary(x) = swish_v;
    TanhOp: Unary(x) = tanh_v;
    SoftplusOp: Unary(x) = softplus_v;
    ReluOp: Unary(x) = relu_v;
    ReluBwdOp: Binary(a, g) = relu_bwd_v;
    TanhBwdOp: Binary(a, g) = tanh_bwd_v;
    SigmoidBwdOp: Binary(a, g) = sigmoid_bwd_v;
    SwishBwdOp: Binary(a, g) = swish_bwd_v;
}

#[inline(always)]
fn map<S: Lanes, O: Unary>(x: &[f32], y: &mut [f32]) {
    let n = x.len().min(y.len());
    let mut i = 0;
    while i + S::N <= n {
        // SAFETY: i + N <= n <= both lengths.
        unsafe { S::store(y.as_mut_ptr().add(i), O::f(S::load(x.as_ptr().add(i)))) };
        i += S::N;
    }
    for j in i..n {
        y[j] = O::f(x[j]);
    }
}

#[inline(always)]
fn map_inplace<S: Lanes, O: Unary>(v: &mut [f32]) {
    let n = v.len();
    let mut i = 0;
    while i + S::N <= n {
        // SAFETY: i + N <= n.
        unsafe {
            let p = v.as_mut_ptr().add(i);
            S::store(p, O::f(S::load(p)));
        }
        i += S::N;
    }
    for e in &mut v[i..] {
        *e = O::f(*e);
    }
}

/// `g[i] = f(a[i], g[i])`.
#[inline(always)]
fn zip_inplace<S: Lanes, O: Binary>(a: &[f32], g: &mut [f32]) {
    let n = a.len().min(g.len());
    let mut i = 0;
    while i + S::N <= n {
        // SAFETY: i + N <= n <= both lengths.
        unsafe {
            let p = g.as_mut_ptr().add(i);
            S::store(p, O::f(S::load(a.as_ptr().add(i)), S::load(p)));
        }
        i += S::N;
    }
    for j in i..n {
        g[j] = O::f(a[j], g[j]);
    }
}

#[inline(always)]
fn swish_aux_impl<S: Lanes>(v: &mut [f32], aux: &mut [f32]) {
    let n = v.len().min(aux.len());
    let mut i = 0;
    while i + S::N <= n {
        // SAFETY: i + N <= n <= both lengths.
        unsafe {
            let p = v.as_mut_ptr().add(i);
            let z = S::load(p);
            let sg = sigmoid_v(z);
            S::store(aux.as_mut_ptr().add(i), sg);
            S::store(p, S::mul(z, sg));
        }
        i += S::N;
    }
    for j in i..n {
        let sg = sigmoid_v(v[j]);
        aux[j] = sg;
        v[j] *= sg;
    }
}

#[inline(always)]
fn swish_backward_aux_impl<S: Lanes>(a: &[f32], s: &[f32], g: &mut [f32]) {
    let n = a.len().min(s.len()).min(g.len());
    let one = S::splat(1.0);
    let mut i = 0;
    while i + S::N <= n {
        // SAFETY: i + N <= n <= every length.
        unsafe {
            let p = g.as_mut_ptr().add(i);
            let sv = S::load(s.as_ptr().add(i));
            let d = S::add(sv, S::mul(S::load(a.as_ptr().add(i)), S::sub(one, sv)));
            S::store(p, S::mul(S::load(p), d));
        }
        i += S::N;
    }
    for j in i..n {
        g[j] *= s[j] + a[j] * (1.0 - s[j]);
    }
}

#[inline(always)]
fn axpy_impl<S: Lanes>(a: f32, x: &[f32], y: &mut [f32]) {
    let n = x.len().min(y.len());
    let av = S::splat(a);
    let mut i = 0;
    while i + S::N <= n {
        // SAFETY: i + N <= n <= both lengths.
        unsafe {
            let p = y.as_mut_ptr().add(i);
            S::store(p, S::fma(av, S::load(x.as_ptr().add(i)), S::load(p)));
        }
        i += S::N;
    }
    for j in i..n {
        y[j] = a.mul_add(x[j], y[j]);
    }
}

#[inline(always)]
fn scale_impl<S: Lanes>(a: f32, x: &mut [f32]) {
    let n = x.len();
    let av = S::splat(a);
    let mut i = 0;
    while i + S::N <= n {
        // SAFETY: i + N <= n.
        unsafe {
            let p = x.as_mut_ptr().add(i);
            S::store(p, S::mul(av, S::load(p)));
        }
        i += S::N;
    }
    for e in &mut x[i..] {
        *e *= a;
    }
}

#[inline(always)]
fn reduce<S: Lanes, const DOT: bool>(x: &[f32], y: &[f32]) -> f32 {
    const L: usize = 16;
    let n = x.len();
    let k = L / S::N;
    let mut acc = [S::zero(); 16];
    let mut i = 0;
    while i + L <= n {
        for (j, a) in acc.iter_mut().enumerate().take(k) {
            // SAFETY: i + L <= n; for DOT, y has n entries too.
            unsafe {
                let xv = S::load(x.as_ptr().add(i + j * S::N));
                *a = if DOT { S::fma(xv, S::load(y.as_ptr().add(i + j * S::N)), *a) } else { S::add(*a, xv) };
            }
        }
        i += L;
    }
    let mut c = [0.0f32; L];
    for (j, a) in acc.iter().enumerate().take(k) {
        // SAFETY: j·N + N <= L.
        unsafe { S::store(c.as_mut_ptr().add(j * S::N), *a) };
    }
    for j in i..n {
        let l = j - i;
        c[l] = if DOT { x[j].mul_add(y[j], c[l]) } else { c[l] + x[j] };
    }
    for j in 0..8 {
        c[j] += c[j + 8];
    }
    for j in 0..4 {
        c[j] += c[j + 4];
    }
    for j in 0..2 {
        c[j] += c[j + 2];
    }
    c[0] + c[1]
}

/// Generates, for one kernel, the per-path drivers and the public entry points.
macro_rules! kernel {
    (
        $(#[$doc:meta])* $name:ident, $with:ident,
        ($($arg:ident : $ty:ty),*) -> $ret:ty,
        |$S:ident| $body:expr
    ) => {
        $(#[$doc])*
        #[inline]
        #[allow(clippy::too_many_arguments)]
        pub fn $name($($arg: $ty),*) -> $ret {
            dispatch_fns::$name(best_path(), $($arg),*)
        }

        #[doc = concat!("[`", stringify!($name), "`] on an explicit path.")]
        #[allow(clippy::too_many_arguments)]
        pub fn $with(path: Path, $($arg: $ty),*) -> Result<$ret, PathUnavailable> {
            path.check()?;
            Ok(dispatch_fns::$name(path, $($arg),*))
        }

        mod $name {
            #[allow(unused_imports)]
            use super::*;

            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            pub(super) fn generic<$S: Lanes>($($arg: $ty),*) -> $ret {
                $body
            }

            /// The kernel on AVX-512F lanes.
            ///
            /// # Safety
            ///
            /// The CPU supports AVX-512F ([`Path::Avx512`] is supported); the kernel checks
            /// its slice lengths itself.
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f")]
            #[allow(clippy::too_many_arguments)]
            pub(super) unsafe fn avx512($($arg: $ty),*) -> $ret {
                generic::<std::arch::x86_64::__m512>($($arg),*)
            }

            /// The kernel on AVX2 lanes with FMA.
            ///
            /// # Safety
            ///
            /// The CPU supports AVX2 and FMA ([`Path::Avx2`] is supported); the kernel checks
            /// its slice lengths itself.
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            pub(super) unsafe fn avx2($($arg: $ty),*) -> $ret {
                generic::<std::arch::x86_64::__m256>($($arg),*)
            }
        }
    };
}

/// Path dispatch for every kernel (the path must be supported).
mod dispatch_fns {
    use super::*;

    macro_rules! dispatch {
        ($($name:ident ($($arg:ident : $ty:ty),*) -> $ret:ty;)*) => {$(
            #[inline]
            #[allow(clippy::too_many_arguments)]
            pub(super) fn $name(path: Path, $($arg: $ty),*) -> $ret {
                match path {
                    // SAFETY: callers pass a supported path.
                    #[cfg(target_arch = "x86_64")]
                    Path::Avx512 => unsafe { super::$name::avx512($($arg),*) },
                    #[cfg(target_arch = "x86_64")]
                    Path::Avx2 => unsafe { super::$name::avx2($($arg),*) },
                    _ => super::$name::generic::<f32>($($arg),*),
                }
            }
        )*};
    }

    dispatch! {
        exp(x: &[f32], y: &mut [f32]) -> ();
        exp_inplace(v: &mut [f32]) -> ();
        sigmoid(x: &[f32], y: &mut [f32]) -> ();
        sigmoid_inplace(v: &mut [f32]) -> ();
        swish(x: &[f32], y: &mut [f32]) -> ();
        swish_inplace(v: &mut [f32]) -> ();
        tanh(x: &[f32], y: &mut [f32]) -> ();
        tanh_inplace(v: &mut [f32]) -> ();
        softplus(x: &[f32], y: &mut [f32]) -> ();
        softplus_inplace(v: &mut [f32]) -> ();
        relu(x: &[f32], y: &mut [f32]) -> ();
        relu_inplace(v: &mut [f32]) -> ();
        relu_backward(x: &[f32], g: &mut [f32]) -> ();
        tanh_backward(y: &[f32], g: &mut [f32]) -> ();
        sigmoid_backward(y: &[f32], g: &mut [f32]) -> ();
        swish_backward(x: &[f32], g: &mut [f32]) -> ();
        swish_aux(v: &mut [f32], aux: &mut [f32]) -> ();
        swish_backward_aux(a: &[f32], s: &[f32], g: &mut [f32]) -> ();
        axpy(a: f32, x: &[f32], y: &mut [f32]) -> ();
        scale(a: f32, x: &mut [f32]) -> ();
        dot(x: &[f32], y: &[f32]) -> f32;
        sum(x: &[f32]) -> f32;
        gaussian_nll_row(mu: &[f32], raw: &[f32], y: &[f32], max_lv: &[f32], min_lv: &[f32], k: f32,
            gmu: &mut [f32], graw: &mut [f32], e_out: &mut [f32], lv_out: &mut [f32]) -> ();
    }
}

#[track_caller]
fn same_len(a: usize, b: usize, what: &str) {
    assert!(a == b, "vecops::{what}: lengths {a} and {b} differ");
}

macro_rules! unary {
    ($(#[$doc:meta])* $name:ident, $with:ident, $inplace:ident, $inplace_with:ident, $f:ident) => {
        kernel!(
            $(#[$doc])*
            ///
            /// `y[i] = f(x[i])`; `x` and `y` must have the same length.
            $name, $with, (x: &[f32], y: &mut [f32]) -> (), |S| {
                same_len(x.len(), y.len(), stringify!($name));
                map::<S, $f>(x, y)
            }
        );
        kernel!(
            $(#[$doc])*
            ///
            /// In place: `v[i] = f(v[i])`.
            $inplace, $inplace_with, (v: &mut [f32]) -> (), |S| map_inplace::<S, $f>(v)
        );
    };
}

unary!(
    /// Exponential, elementwise.
    exp, exp_with, exp_inplace, exp_inplace_with, ExpOp
);
unary!(
    /// Logistic sigmoid, elementwise.
    sigmoid, sigmoid_with, sigmoid_inplace, sigmoid_inplace_with, SigmoidOp
);
unary!(
    /// Swish / SiLU `x·sigmoid(x)`, elementwise.
    swish, swish_with, swish_inplace, swish_inplace_with, SwishOp
);
unary!(
    /// Hyperbolic tangent, elementwise.
    tanh, tanh_with, tanh_inplace, tanh_inplace_with, TanhOp
);
unary!(
    /// Softplus `ln(1 + eˣ)`, elementwise.
    softplus, softplus_with, softplus_inplace, softplus_inplace_with, SoftplusOp
);
unary!(
    /// ReLU, elementwise.
    relu, relu_with, relu_inplace, relu_inplace_with, ReluOp
);

macro_rules! backward {
    ($(#[$doc:meta])* $name:ident, $with:ident, $a:ident, $f:ident) => {
        kernel!(
            $(#[$doc])*
            $name, $with, ($a: &[f32], g: &mut [f32]) -> (), |S| {
                same_len($a.len(), g.len(), stringify!($name));
                zip_inplace::<S, $f>($a, g)
            }
        );
    };
}

backward!(
    /// ReLU backward in place: `g[i] = if x[i] > 0 { g[i] } else { 0 }` (`x` the input or the
    /// output of the forward pass).
    relu_backward, relu_backward_with, x, ReluBwdOp
);
backward!(
    /// Tanh backward in place from the forward output `y`: `g[i] = g[i]·(1 − y[i]²)`.
    tanh_backward, tanh_backward_with, y, TanhBwdOp
);
backward!(
    /// Sigmoid backward in place from the forward output `y`: `g[i] = g[i]·y[i]·(1 − y[i])`.
    sigmoid_backward, sigmoid_backward_with, y, SigmoidBwdOp
);
backward!(
    /// Swish backward in place from the forward *input* `x`:
    /// `g[i] = g[i]·(s + x·s·(1 − s))`, `s = sigmoid(x[i])` (recomputed).
    swish_backward, swish_backward_with, x, SwishBwdOp
);

kernel!(
    /// Swish forward keeping `σ`: on entry `v` holds `z`; on exit `aux[i] = sigmoid(z[i])`
    /// and `v[i] = z[i]·aux[i]` (one rounding). One pass; the bits of [`sigmoid`] followed by
    /// the product. `v` and `aux` must have the same length.
    swish_aux, swish_aux_with, (v: &mut [f32], aux: &mut [f32]) -> (), |S| {
        same_len(v.len(), aux.len(), "swish_aux");
        swish_aux_impl::<S>(v, aux)
    }
);

kernel!(
    /// Swish backward from the forward output `a = z·σ` and `s = σ(z)` (as left by
    /// [`swish_aux`]): `g[i] = g[i]·(s + a·(1 − s))` (= `σ + zσ(1 − σ)`), in that op order,
    /// nothing fused. All three must have the same length.
    swish_backward_aux, swish_backward_aux_with, (a: &[f32], s: &[f32], g: &mut [f32]) -> (), |S| {
        same_len(a.len(), g.len(), "swish_backward_aux");
        same_len(s.len(), g.len(), "swish_backward_aux");
        swish_backward_aux_impl::<S>(a, s, g)
    }
);

kernel!(
    /// `y[i] = fma(a, x[i], y[i])`; `x` and `y` must have the same length.
    axpy, axpy_with, (a: f32, x: &[f32], y: &mut [f32]) -> (), |S| {
        same_len(x.len(), y.len(), "axpy");
        axpy_impl::<S>(a, x, y)
    }
);

kernel!(
    /// `x[i] = a·x[i]`.
    scale, scale_with, (a: f32, x: &mut [f32]) -> (), |S| scale_impl::<S>(a, x)
);

kernel!(
    /// `Σ x[i]·y[i]` in the fixed order of the module docs (16 fma chains, then a fixed tree).
    dot, dot_with, (x: &[f32], y: &[f32]) -> f32, |S| {
        same_len(x.len(), y.len(), "dot");
        reduce::<S, true>(x, y)
    }
);

kernel!(
    /// `Σ x[i]` in the fixed order of the module docs (16 addition chains, then a fixed tree).
    sum, sum_with, (x: &[f32]) -> f32, |S| reduce::<S, false>(x, x)
);

/// PyTorch's softplus with threshold 20: `x` above 20, else [`softplus_f32`]'s formula.
#[inline(always)]
fn softplus_t20_v<S: Lanes>(x: S) -> S {
    S::select(S::gt(x, S::splat(20.0)), x, softplus_v(x))
}

/// The derivative of [`softplus_t20_v`]: `1` above 20, else `z/(z + 1)` with `z = exp(x)`.
#[inline(always)]
fn softplus_t20_grad_v<S: Lanes>(x: S) -> S {
    let z = exp_v(x);
    S::select(S::gt(x, S::splat(20.0)), S::splat(1.0), S::div(z, S::add(z, S::splat(1.0))))
}

/// One lane-block of [`gaussian_nll_row`] at offset `i` (`MASKED`: only the lanes of `m`).
///
/// # Safety
///
/// Every slice holds at least `i + N` values (with `MASKED`: entry `i + l` exists in every
/// slice for each lane `l` set in `m`), and the CPU supports the instructions of `S` (see
/// [`Lanes`]), with the caller compiled for them.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn nll_block<S: Lanes, const MASKED: bool>(
    i: usize,
    m: S::Mask,
    mu: &[f32],
    raw: &[f32],
    y: &[f32],
    max_lv: &[f32],
    min_lv: &[f32],
    k: f32,
    gmu: &mut [f32],
    graw: &mut [f32],
    e_out: &mut [f32],
    lv_out: &mut [f32],
) {
    // SAFETY (for every access): the caller guarantees that the lanes selected by `m` (all
    // lanes unless MASKED) at offset `i` are in bounds of every slice.
    unsafe {
        let ld = |p: *const f32| if MASKED { S::load_m(p.add(i), m) } else { S::load(p.add(i)) };
        let (mx, mn) = (ld(max_lv.as_ptr()), ld(min_lv.as_ptr()));
        let a = S::sub(mx, ld(raw.as_ptr()));
        let lv1 = S::sub(mx, softplus_t20_v(a));
        let b = S::sub(lv1, mn);
        let lv = S::add(mn, softplus_t20_v(b));
        let dlv = S::mul(softplus_t20_grad_v(b), softplus_t20_grad_v(a));
        let iv = exp_v(S::neg(lv));
        let diff = S::sub(ld(mu.as_ptr()), ld(y.as_ptr()));
        let e = S::mul(S::mul(diff, diff), iv);
        let kv = S::splat(k);
        let g_mu = S::mul(S::mul(S::mul(S::splat(2.0), diff), iv), kv);
        let g_raw = S::mul(S::mul(S::sub(S::splat(1.0), e), dlv), kv);
        let st = |p: *mut f32, v: S| if MASKED { S::store_m(p.add(i), m, v) } else { S::store(p.add(i), v) };
        st(gmu.as_mut_ptr(), g_mu);
        st(graw.as_mut_ptr(), g_raw);
        st(e_out.as_mut_ptr(), e);
        st(lv_out.as_mut_ptr(), lv);
    }
}

kernel!(
    /// One row of the world model's Gaussian negative log-likelihood
    /// ([`crate::nn::loss::gaussian_nll`]), elementwise over the `d` outputs: with
    /// `a = max_lv − raw`, `lv = min_lv + sp(max_lv − sp(a) − min_lv)` (`sp` = softplus
    /// with threshold 20), `iv = exp(−lv)`, `diff = μ − y`, `e = diff²·iv`, writes
    /// `gmu = 2·diff·iv·k`, `graw = (1 − e)·sp′(b)·sp′(a)·k`, `e_out = e`, `lv_out = lv`.
    /// Every slice has `d` entries.
    gaussian_nll_row, gaussian_nll_row_with,
    (mu: &[f32], raw: &[f32], y: &[f32], max_lv: &[f32], min_lv: &[f32], k: f32,
     gmu: &mut [f32], graw: &mut [f32], e_out: &mut [f32], lv_out: &mut [f32]) -> (), |S| {
        let d = mu.len();
        for (what, l) in [("raw", raw.len()), ("y", y.len()), ("max_lv", max_lv.len()),
            ("min_lv", min_lv.len()), ("gmu", gmu.len()), ("graw", graw.len()),
            ("e_out", e_out.len()), ("lv_out", lv_out.len())] {
            same_len(d, l, what);
        }
        let mut i = 0;
        while i + S::N <= d {
            // SAFETY: i + N <= d, the length of every slice.
            unsafe { nll_block::<S, false>(i, S::first(S::N), mu, raw, y, max_lv, min_lv, k, gmu, graw, e_out, lv_out) };
            i += S::N;
        }
        if i < d {
            // SAFETY: the mask selects the d − i lanes left, in bounds.
            unsafe { nll_block::<S, true>(i, S::first(d - i), mu, raw, y, max_lv, min_lv, k, gmu, graw, e_out, lv_out) };
        }
    }
);

/// `v[i] = value` for every `i`.
#[inline]
pub fn fill(v: &mut [f32], value: f32) {
    v.fill(value);
}
