//! Losses: each writes dL/dpred into a caller buffer and returns the loss.
//!
//! Every loss is a mean over all its elements (`N` = `pred.len()`, or rows × dims for the
//! Gaussian NLL). The per-element terms are evaluated in `f32` and summed in `f64`, in
//! element order, then divided by `N` and rounded to `f32`; the gradient of element `i` is its
//! `f32` derivative times `1/N` (rounded to `f32` once). An empty input gives loss 0 and
//! writes nothing. Nothing allocates.
//!
//! To take a mean over each of several groups (the world model's per-member means), call the
//! loss on each group's sub-slices.

use super::activation::{sigmoid, softplus, softplus_grad};
use crate::math::vecops;

#[track_caller]
fn check_lengths(pred: usize, target: usize, grad: usize, what: &str) {
    assert!(
        pred == target && pred == grad,
        "{what}: pred has {pred} entries, target {target}, grad {grad} (must be equal)"
    );
}

#[inline]
fn reciprocal(n: usize) -> f32 {
    (1.0 / n as f64) as f32
}

/// PyTorch's `SmoothL1Loss` / Huber with β = 1, mean: `½d²` where `|d| < 1`, else
/// `|d| − ½`, with `d = pred − target`. Gradient `d/N` or `sign(d)/N`.
pub fn huber(pred: &[f32], target: &[f32], grad: &mut [f32]) -> f32 {
    check_lengths(pred.len(), target.len(), grad.len(), "huber");
    if pred.is_empty() {
        return 0.0;
    }
    let k = reciprocal(pred.len());
    let mut sum = 0.0f64;
    for ((&p, &t), g) in pred.iter().zip(target).zip(grad.iter_mut()) {
        let d = p - t;
        if d.abs() < 1.0 {
            sum += (0.5 * d * d) as f64;
            *g = d * k;
        } else {
            sum += (d.abs() - 0.5) as f64;
            *g = if d > 0.0 { k } else { -k };
        }
    }
    (sum / pred.len() as f64) as f32
}

/// Mean squared error `mean((pred − target)²)`; gradient `2(pred − target)/N`.
pub fn mse(pred: &[f32], target: &[f32], grad: &mut [f32]) -> f32 {
    check_lengths(pred.len(), target.len(), grad.len(), "mse");
    if pred.is_empty() {
        return 0.0;
    }
    let k = reciprocal(pred.len());
    let mut sum = 0.0f64;
    for ((&p, &t), g) in pred.iter().zip(target).zip(grad.iter_mut()) {
        let d = p - t;
        sum += (d * d) as f64;
        *g = 2.0 * d * k;
    }
    (sum / pred.len() as f64) as f32
}

/// Binary cross-entropy on logits (PyTorch's `BCEWithLogitsLoss`, mean), in the stable form
/// `max(x, 0) − x·y + log1p(e^{−|x|})`; gradient `(σ(x) − y)/N`.
pub fn bce_with_logits(logits: &[f32], target: &[f32], grad: &mut [f32]) -> f32 {
    check_lengths(logits.len(), target.len(), grad.len(), "bce_with_logits");
    if logits.is_empty() {
        return 0.0;
    }
    let k = reciprocal(logits.len());
    let mut sum = 0.0f64;
    for ((&x, &y), g) in logits.iter().zip(target).zip(grad.iter_mut()) {
        let l = x.max(0.0) - x * y + libm::log1pf(libm::expf(-x.abs()));
        sum += l as f64;
        *g = (sigmoid(x) - y) * k;
    }
    (sum / logits.len() as f64) as f32
}

/// Binary cross-entropy on probabilities (PyTorch's `BCELoss`, mean):
/// `−(y·log p + (1 − y)·log(1 − p))` with each log clamped at −100 as PyTorch does; gradient
/// `(p − y) / max(p(1 − p), 1e-12) / N` (PyTorch's formula).
pub fn bce(prob: &[f32], target: &[f32], grad: &mut [f32]) -> f32 {
    check_lengths(prob.len(), target.len(), grad.len(), "bce");
    if prob.is_empty() {
        return 0.0;
    }
    let k = reciprocal(prob.len());
    let mut sum = 0.0f64;
    for ((&p, &y), g) in prob.iter().zip(target).zip(grad.iter_mut()) {
        let lp = libm::logf(p).max(-100.0);
        let lq = libm::logf(1.0 - p).max(-100.0);
        sum += (-(y * lp + (1.0 - y) * lq)) as f64;
        *g = (p - y) / ((1.0 - p) * p).max(1e-12) * k;
    }
    (sum / prob.len() as f64) as f32
}

/// The world model's soft-bounded log-variance (docs/reference-notes.md#world-model):
/// `lv = max_lv − softplus(max_lv − raw)`, then `lv = min_lv + softplus(lv − min_lv)`.
/// Returns `(lv, dlv/draw)`.
#[inline]
pub fn soft_bounded_logvar(raw: f32, max_lv: f32, min_lv: f32) -> (f32, f32) {
    let a = max_lv - raw;
    let lv1 = max_lv - softplus(a);
    let b = lv1 - min_lv;
    let lv = min_lv + softplus(b);
    (lv, softplus_grad(b) * softplus_grad(a))
}

/// The world model's Gaussian negative log-likelihood (docs/reference-notes.md#world-model),
/// for one member's rows.
///
/// `out` is `n × 2d`: per row the means `μ` (`d`) then the raw log-variances (`d`); `target`
/// is `n × d`; `max_lv`, `min_lv` have `d` entries (frozen bounds). With `lv` from
/// [`soft_bounded_logvar`], the loss is
/// `mean_{n,d}((μ − y)²·e^{−lv}) + mean_{n,d}(lv)` and `grad` (`n × 2d`, laid out as `out`)
/// receives dL/dμ and dL/draw. The elementwise part runs vectorised
/// ([`vecops::gaussian_nll_row`], `e^{−lv}` by [`vecops::exp`]); the loss is summed in `f64`
/// in row-major order.
pub fn gaussian_nll(
    out: &[f32],
    target: &[f32],
    d: usize,
    max_lv: &[f32],
    min_lv: &[f32],
    grad: &mut [f32],
) -> f32 {
    assert!(d > 0, "gaussian_nll: d = 0");
    assert!(max_lv.len() == d && min_lv.len() == d, "gaussian_nll: bounds must have {d} entries");
    let n = target.len() / d;
    assert_eq!(
        target.len(),
        n * d,
        "gaussian_nll: target has {} entries, not a multiple of {d}",
        target.len()
    );
    assert_eq!(out.len(), 2 * n * d, "gaussian_nll: out has {} entries, expected {n} × 2·{d}", out.len());
    assert_eq!(
        grad.len(),
        out.len(),
        "gaussian_nll: grad has {} entries, expected {}",
        grad.len(),
        out.len()
    );
    if n == 0 {
        return 0.0;
    }
    let k = reciprocal(n * d);
    let mut sum = 0.0f64;
    // Per-element terms from the vectorised kernel, in chunks of a fixed stack buffer.
    const CHUNK: usize = 64;
    let mut e = [0.0f32; CHUNK];
    let mut lv = [0.0f32; CHUNK];
    for ((o, y), g) in out.chunks_exact(2 * d).zip(target.chunks_exact(d)).zip(grad.chunks_exact_mut(2 * d)) {
        let (mu, raw) = o.split_at(d);
        let (gmu, graw) = g.split_at_mut(d);
        let mut j0 = 0;
        while j0 < d {
            let m = CHUNK.min(d - j0);
            let r = j0..j0 + m;
            vecops::gaussian_nll_row(
                &mu[r.clone()],
                &raw[r.clone()],
                &y[r.clone()],
                &max_lv[r.clone()],
                &min_lv[r.clone()],
                k,
                &mut gmu[r.clone()],
                &mut graw[r],
                &mut e[..m],
                &mut lv[..m],
            );
            for j in 0..m {
                sum += e[j] as f64 + lv[j] as f64;
            }
            j0 += m;
        }
    }
    (sum / (n * d) as f64) as f32
}
