//! Elementwise activations and their derivatives, over slices.
//!
//! This is the one place where the neural core evaluates transcendental functions; they come
//! from `libm` (`tanhf`, `expf`, `log1pf`) so they give the same bits on every platform. The
//! slice functions are written so that they can later be switched to the vector kernels of
//! [`crate::math`] without touching the layers.
//!
//! Backward functions never need the pre-activation `z`: they use the stored output `a` and,
//! for swish and scaled tanh, an auxiliary buffer (`σ(z)` and `tanh(z)` respectively).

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

/// The logistic function `1 / (1 + e^{-z})`.
#[inline]
pub fn sigmoid(z: f32) -> f32 {
    1.0 / (1.0 + libm::expf(-z))
}

/// PyTorch's `softplus(x)` with β = 1 and threshold 20: `x` when `x > 20`, else
/// `log1p(e^x)`.
#[inline]
pub fn softplus(x: f32) -> f32 {
    if x > 20.0 { x } else { libm::log1pf(libm::expf(x)) }
}

/// The derivative of [`softplus`] as PyTorch computes it: `1` when `x > 20`, else
/// `e^x / (e^x + 1)`.
#[inline]
pub fn softplus_grad(x: f32) -> f32 {
    if x > 20.0 {
        1.0
    } else {
        let z = libm::expf(x);
        z / (z + 1.0)
    }
}

/// Applies `act` in place: on entry `a` holds the pre-activations `z`, on exit the outputs.
/// `aux` (same length as `a` when `act.needs_aux()`, otherwise ignored) receives `σ(z)` for
/// swish.
pub fn hidden_forward(act: Activation, a: &mut [f32], aux: &mut [f32]) {
    match act {
        Activation::Relu => {
            for v in a.iter_mut() {
                // NaN stays NaN.
                if *v < 0.0 {
                    *v = 0.0;
                }
            }
        }
        Activation::Tanh => {
            for v in a.iter_mut() {
                *v = libm::tanhf(*v);
            }
        }
        Activation::Sigmoid => {
            for v in a.iter_mut() {
                *v = sigmoid(*v);
            }
        }
        Activation::Swish => {
            debug_assert_eq!(aux.len(), a.len());
            for (v, s) in a.iter_mut().zip(aux.iter_mut()) {
                *s = sigmoid(*v);
                *v *= *s;
            }
        }
        Activation::Identity => {}
    }
}

/// Multiplies the gradient `g` (dL/da) in place by `da/dz`, given the outputs `a` and the
/// auxiliary buffer written by [`hidden_forward`].
pub fn hidden_backward(act: Activation, a: &[f32], aux: &[f32], g: &mut [f32]) {
    debug_assert_eq!(a.len(), g.len());
    match act {
        Activation::Relu => {
            for (g, &a) in g.iter_mut().zip(a) {
                if a <= 0.0 {
                    *g = 0.0;
                }
            }
        }
        Activation::Tanh => {
            for (g, &a) in g.iter_mut().zip(a) {
                *g *= 1.0 - a * a;
            }
        }
        Activation::Sigmoid => {
            for (g, &a) in g.iter_mut().zip(a) {
                *g = *g * (1.0 - a) * a;
            }
        }
        Activation::Swish => {
            // d(zσ)/dz = σ + zσ(1 − σ) = σ + a(1 − σ).
            debug_assert_eq!(aux.len(), a.len());
            for ((g, &a), &s) in g.iter_mut().zip(a).zip(aux) {
                *g *= s + a * (1.0 - s);
            }
        }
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
            for (ar, tr) in a.chunks_exact_mut(w).zip(aux.chunks_exact_mut(w)) {
                for ((v, t), &s) in ar.iter_mut().zip(tr.iter_mut()).zip(scale) {
                    *t = libm::tanhf(*v);
                    *v = s * *t;
                }
            }
        }
        OutAct::Sigmoid => {
            for v in a.iter_mut() {
                *v = sigmoid(*v);
            }
        }
    }
}

/// Multiplies `g` (dL/dy, y the activated output) in place by `dy/dz`.
pub fn out_backward(act: &OutAct, a: &[f32], aux: &[f32], g: &mut [f32]) {
    debug_assert_eq!(a.len(), g.len());
    match act {
        OutAct::Identity => {}
        OutAct::ScaledTanh(scale) => {
            let w = scale.len();
            debug_assert_eq!(aux.len(), g.len());
            for (gr, tr) in g.chunks_exact_mut(w).zip(aux.chunks_exact(w)) {
                for ((g, &t), &s) in gr.iter_mut().zip(tr).zip(scale) {
                    *g *= s * (1.0 - t * t);
                }
            }
        }
        OutAct::Sigmoid => {
            for (g, &a) in g.iter_mut().zip(a) {
                *g = *g * (1.0 - a) * a;
            }
        }
    }
}
