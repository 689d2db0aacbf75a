//! Elementwise activations and their derivatives, over slices.
//!
//! This is the one place where the neural core evaluates transcendental functions. They are
//! the kernel's own fixed-op functions of [`crate::math::vecops`] (exp, sigmoid, swish, tanh,
//! softplus and their backward passes), run on the widest SIMD path the CPU has; every path
//! gives the bits of the portable scalar path, so results are the same on every platform.
//!
//! Backward functions never need the pre-activation `z`: they use the stored output `a` and,
//! for swish and scaled tanh, an auxiliary buffer (`σ(z)` and `tanh(z)` respectively), so no
//! transcendental function is evaluated twice.

use crate::math::vecops;

/// Hidden-layer activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Activation {
    /// `max(z, 0)`; derivative 0 at `z = 0` (as PyTorch).
    Relu,
    /// `tanh(z)`.
    Tanh,
    /// `1 / (1 + e^{-z})`.
    Sigmoid,
    /// Swish / SiLU, `z · σ(z)`.
    Swish,
    /// `z`.
    Identity,
}

impl Activation {
    /// Whether the backward pass needs an auxiliary buffer (`σ(z)` for swish).
    #[inline]
    pub fn needs_aux(self) -> bool {
        matches!(self, Activation::Swish)
    }
}

/// Output-layer activation.
#[derive(Clone, Debug, PartialEq)]
pub enum OutAct {
    /// `z`.
    Identity,
    /// `scale[o] · tanh(z[o])`, one scale per output (a TD3 actor's `max_action ⊙ tanh`).
    ScaledTanh(Vec<f32>),
    /// `σ(z)` (a probability, for example the cost model).
    Sigmoid,
}

impl OutAct {
    /// Whether the backward pass needs an auxiliary buffer (`tanh(z)` for scaled tanh).
    #[inline]
    pub fn needs_aux(&self) -> bool {
        matches!(self, OutAct::ScaledTanh(_))
    }
}

/// The logistic function `1 / (1 + e^{-z})` ([`vecops::sigmoid_f32`]).
#[inline]
pub fn sigmoid(z: f32) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the CPU has FMA.
        return unsafe { fma::sigmoid(z) };
    }
    vecops::sigmoid_f32(z)
}

/// PyTorch's `softplus(x)` with β = 1 and threshold 20: `x` when `x > 20`, else
/// `log1p(e^x)` ([`vecops::softplus_f32`]).
#[inline]
pub fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        return x;
    }
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the CPU has FMA.
        return unsafe { fma::softplus(x) };
    }
    vecops::softplus_f32(x)
}

/// The derivative of [`softplus`] as PyTorch computes it: `1` when `x > 20`, else
/// `e^x / (e^x + 1)` (with [`vecops::exp_f32`]).
#[inline]
pub fn softplus_grad(x: f32) -> f32 {
    if x > 20.0 {
        return 1.0;
    }
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the CPU has FMA.
        let z = unsafe { fma::exp(x) };
        return z / (z + 1.0);
    }
    let z = vecops::exp_f32(x);
    z / (z + 1.0)
}

/// Whether the CPU has hardware FMA (cached by `std`).
#[cfg(target_arch = "x86_64")]
#[inline]
fn has_fma() -> bool {
    std::is_x86_feature_detected!("fma")
}

/// The scalar `vecops` functions compiled with FMA enabled: their fused multiply-adds become
/// single instructions instead of calls to a software `fmaf`. Same bits (an FMA is correctly
/// rounded either way).
#[cfg(target_arch = "x86_64")]
mod fma {
    use crate::math::vecops;

    /// [`vecops::sigmoid_f32`].
    ///
    /// # Safety
    ///
    /// The CPU supports FMA.
    #[target_feature(enable = "fma")]
    pub(super) unsafe fn sigmoid(z: f32) -> f32 {
        vecops::sigmoid_f32(z)
    }

    /// [`vecops::softplus_f32`].
    ///
    /// # Safety
    ///
    /// The CPU supports FMA.
    #[target_feature(enable = "fma")]
    pub(super) unsafe fn softplus(x: f32) -> f32 {
        vecops::softplus_f32(x)
    }

    /// [`vecops::exp_f32`].
    ///
    /// # Safety
    ///
    /// The CPU supports FMA.
    #[target_feature(enable = "fma")]
    pub(super) unsafe fn exp(x: f32) -> f32 {
        vecops::exp_f32(x)
    }
}

/// Applies `act` in place: on entry `a` holds the pre-activations `z`, on exit the outputs.
/// `aux` (same length as `a` when `act.needs_aux()`, otherwise ignored) receives `σ(z)` for
/// swish, whose output is the product `z·σ(z)` (one rounding).
pub fn hidden_forward(act: Activation, a: &mut [f32], aux: &mut [f32]) {
    match act {
        // `z ≤ 0 → +0`; NaN passes.
        Activation::Relu => vecops::relu_inplace(a),
        Activation::Tanh => vecops::tanh_inplace(a),
        Activation::Sigmoid => vecops::sigmoid_inplace(a),
        Activation::Swish => vecops::swish_aux(a, aux),
        Activation::Identity => {}
    }
}

/// Multiplies the gradient `g` (dL/da) in place by `da/dz`, given the outputs `a` and the
/// auxiliary buffer written by [`hidden_forward`]:
/// relu `a > 0 ? g : 0`; tanh `g·(1 − a²)`; sigmoid `g·(a(1 − a))` (the `vecops` backward
/// kernels); swish `g·(s + a·(1 − s))` with `s = σ(z)` from `aux` (`= σ + zσ(1 − σ)`).
pub fn hidden_backward(act: Activation, a: &[f32], aux: &[f32], g: &mut [f32]) {
    debug_assert_eq!(a.len(), g.len());
    match act {
        Activation::Relu => vecops::relu_backward(a, g),
        Activation::Tanh => vecops::tanh_backward(a, g),
        Activation::Sigmoid => vecops::sigmoid_backward(a, g),
        Activation::Swish => vecops::swish_backward_aux(a, aux, g),
        Activation::Identity => {}
    }
}

/// Applies the output activation in place over `rows` rows of `a.len() / rows` outputs.
/// `aux` receives `tanh(z)` for scaled tanh.
pub fn out_forward(act: &OutAct, a: &mut [f32], aux: &mut [f32]) {
    match act {
        OutAct::Identity => {}
        OutAct::ScaledTanh(scale) => {
            let w = scale.len();
            debug_assert_eq!(aux.len(), a.len());
            vecops::tanh(a, aux);
            for (ar, tr) in a.chunks_exact_mut(w).zip(aux.chunks_exact(w)) {
                for ((v, &t), &s) in ar.iter_mut().zip(tr).zip(scale) {
                    *v = s * t;
                }
            }
        }
        OutAct::Sigmoid => vecops::sigmoid_inplace(a),
    }
}

/// Multiplies `g` (dL/dy, y the activated output) in place by `dy/dz`: scaled tanh
/// `(g·(1 − t²))·scale`, sigmoid `g·(y(1 − y))`.
pub fn out_backward(act: &OutAct, a: &[f32], aux: &[f32], g: &mut [f32]) {
    debug_assert_eq!(a.len(), g.len());
    match act {
        OutAct::Identity => {}
        OutAct::ScaledTanh(scale) => {
            let w = scale.len();
            debug_assert_eq!(aux.len(), g.len());
            vecops::tanh_backward(aux, g);
            for gr in g.chunks_exact_mut(w) {
                for (g, &s) in gr.iter_mut().zip(scale) {
                    *g *= s;
                }
            }
        }
        OutAct::Sigmoid => vecops::sigmoid_backward(a, g),
    }
}
