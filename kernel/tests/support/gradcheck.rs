//! Gradient checks: `f64` references of the neural core's functions, central differences,
//! and the element-wise comparison of an analytic gradient with a numeric one.
//!
//! Include it in a test binary with `#[path = "support/gradcheck.rs"] mod gradcheck;`.
#![allow(dead_code)]

use ites::nn::{Activation, MlpSpec, OutAct};

// ---------------------------------------------------------------------------------------
// f64 references

/// The logistic sigmoid in `f64`, written so that neither branch overflows.
pub fn sigmoid64(x: f64) -> f64 {
    if x >= 0.0 { 1.0 / (1.0 + libm::exp(-x)) } else { libm::exp(x) / (1.0 + libm::exp(x)) }
}

/// Softplus `ln(1 + eˣ)` in `f64`, as `max(x, 0) + log1p(e^−|x|)` (no overflow, no
/// cancellation).
pub fn softplus64(x: f64) -> f64 {
    x.max(0.0) + libm::log1p(libm::exp(-x.abs()))
}

/// PyTorch's softplus with threshold 20 in `f64` (`x` above 20, else `ln(1 + eˣ)`), the
/// function the world model's log-variance bounds use.
pub fn softplus64_threshold20(x: f64) -> f64 {
    if x > 20.0 { x } else { libm::log1p(libm::exp(x)) }
}

/// A hidden activation in `f64`.
pub fn hidden64(a: Activation, z: f64) -> f64 {
    match a {
        Activation::Relu => z.max(0.0),
        Activation::Tanh => libm::tanh(z),
        Activation::Sigmoid => sigmoid64(z),
        Activation::Swish => z * sigmoid64(z),
        Activation::Identity => z,
    }
}

/// Output `o` of an output activation in `f64`.
pub fn out64(a: &OutAct, o: usize, z: f64) -> f64 {
    match a {
        OutAct::Identity => z,
        OutAct::ScaledTanh(s) => s[o] as f64 * libm::tanh(z),
        OutAct::Sigmoid => sigmoid64(z),
    }
}

/// The values of `v` in `f64`.
pub fn to_f64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// `spec`'s network on `rows` rows of `x` (row-major), in `f64`, with parameters `p` in the
/// kernel's layout (per layer the transposed weights `wt[k·out + o]`, then the biases). Each
/// output starts from its bias and adds the products in input order.
pub fn mlp_forward(spec: &MlpSpec, p: &[f64], x: &[f64], rows: usize) -> Vec<f64> {
    let mut cur = x.to_vec();
    let mut off = 0;
    let layers = spec.layers();
    for l in 0..layers {
        let (inp, out) = spec.layer_dims(l);
        let wt = &p[off..off + inp * out];
        let b = &p[off + inp * out..off + inp * out + out];
        off += inp * out + out;
        let mut next = vec![0.0; rows * out];
        for r in 0..rows {
            for o in 0..out {
                let mut z = b[o];
                for k in 0..inp {
                    z += cur[r * inp + k] * wt[k * out + o];
                }
                next[r * out + o] =
                    if l + 1 == layers { out64(&spec.out_act, o, z) } else { hidden64(spec.hidden_act, z) };
            }
        }
        cur = next;
    }
    assert_eq!(off, p.len(), "mlp_forward: parameter count");
    cur
}

// ---------------------------------------------------------------------------------------
// Finite differences and the comparison

/// Central differences of `f` at `p`, one coordinate at a time with the step `step(p_i)`;
/// each coordinate is restored before the next.
pub fn central_differences(
    p: &mut [f64],
    step: impl Fn(f64) -> f64,
    mut f: impl FnMut(&[f64]) -> f64,
) -> Vec<f64> {
    let mut out = vec![0.0; p.len()];
    for i in 0..p.len() {
        let p0 = p[i];
        let h = step(p0);
        p[i] = p0 + h;
        let fp = f(p);
        p[i] = p0 - h;
        let fm = f(p);
        p[i] = p0;
        out[i] = (fp - fm) / (2.0 * h);
    }
    out
}

/// The step `1e-6·max(1, |p|)` of [`central_differences`] for a coordinate at `p`.
pub fn relative_step(p: f64) -> f64 {
    1e-6 * p.abs().max(1.0)
}

/// The largest absolute value of `v` (0 when empty).
pub fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |a, &b| a.max(b.abs()))
}

/// Compares an analytic gradient with a numeric one element by element: the relative error
/// of element `i` is `|a_i − n_i| / (|n_i| + floor)`. Returns the worst error when every
/// element's is below `tol`, otherwise the worst element described.
pub fn compare(analytic: &[f32], numeric: &[f64], floor: f64, tol: f64) -> Result<f64, String> {
    assert_eq!(analytic.len(), numeric.len(), "compare: lengths");
    let mut worst = (0.0f64, 0usize);
    for (i, (&a, &n)) in analytic.iter().zip(numeric).enumerate() {
        // The 1e-30 keeps an all-zero gradient with a zero floor finite.
        let err = (a as f64 - n).abs() / (n.abs() + floor + 1e-30);
        if err > worst.0 {
            worst = (err, i);
        }
    }
    if worst.0 < tol {
        Ok(worst.0)
    } else {
        let i = worst.1;
        Err(format!(
            "element {i}: analytic {} vs numeric {} (relative error {:.3e}, floor {floor:.3e})",
            analytic[i], numeric[i], worst.0
        ))
    }
}

/// Asserts that `numeric` is not (almost) zero (its largest entry above `min_scale`, so the
/// check is not vacuous) and that [`compare`] accepts `analytic`; returns the worst error.
#[track_caller]
pub fn assert_gradient(
    what: &str,
    analytic: &[f32],
    numeric: &[f64],
    floor: f64,
    tol: f64,
    min_scale: f64,
) -> f64 {
    let m = max_abs(numeric);
    assert!(m > min_scale, "{what}: numeric gradient is (almost) zero ({m:e}), the check would be vacuous");
    match compare(analytic, numeric, floor, tol) {
        Ok(worst) => worst,
        Err(e) => panic!("{what}: {e}"),
    }
}
