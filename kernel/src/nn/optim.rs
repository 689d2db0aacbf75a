//! Adam (PyTorch semantics), Polyak averaging and parameter digests over flat slices.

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
    pub fn apply(&self, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], l2: f32) {
        debug_assert!(g.len() == p.len() && m.len() == p.len() && v.len() == p.len());
        for i in 0..p.len() {
            let th = p[i];
            let mut gi = g[i];
            if l2 != 0.0 {
                gi += l2 * th;
            }
            if self.wd != 0.0 {
                gi += self.wd * th;
            }
            let mi = (gi - m[i]).mul_add(self.w1, m[i]);
            let vi = v[i] * self.beta2 + self.one_minus_beta2 * gi * gi;
            m[i] = mi;
            v[i] = vi;
            let denom = vi.sqrt() / self.bc2_sqrt + self.eps;
            p[i] = th + self.neg_step * mi / denom;
        }
    }
}

/// `target ← τ·online + (1 − τ)·target`, elementwise, as PyTorch's
/// `tau * p + (1 - tau) * tp` (both products rounded, then added; `1 − τ` formed in `f64`).
pub fn polyak(target: &mut [f32], online: &[f32], tau: f64) {
    assert_eq!(target.len(), online.len(), "polyak: parameter counts differ");
    let t = tau as f32;
    let u = (1.0 - tau) as f32;
    for (tp, &p) in target.iter_mut().zip(online) {
        *tp = t * p + u * *tp;
    }
}

/// 64-bit FNV-1a over the little-endian bytes of each value's bit pattern, in slice order.
pub fn digest(values: &[f32]) -> u64 {
    digest_continue(0xCBF2_9CE4_8422_2325, values)
}

/// Continues an FNV-1a digest over more values (so several slices hash as one).
pub fn digest_continue(mut h: u64, values: &[f32]) -> u64 {
    for v in values {
        for b in v.to_bits().to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01B3);
        }
    }
    h
}
