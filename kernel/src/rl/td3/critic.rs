//! Twin Q critics with targets: the clipped double-Q target and the Huber critic step.

use super::actor::digest_steps;
use crate::math::Rng;
use crate::math::persist::{Persist, PersistError, Reader, Writer};
use crate::nn::loss::huber;
use crate::nn::optim::digest_continue;
use crate::nn::{AdamConfig, Mlp, MlpSizes, MlpSpec};

/// How the two target heads are combined.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Reduce {
    /// `min(Q1', Q2')`: TD3's clipped double-Q target, for reward critics.
    Min,
    /// `max(Q1', Q2')`: the pessimistic target of cost critics.
    Max,
}

/// Two Q networks `Q1, Q2 : input → 1` (ReLU hidden layers, linear output, PyTorch's
/// default initialisation), their targets, and Adam with weight decay (PyTorch semantics:
/// `g ← g + wd·θ` on every parameter).
///
/// The input is a caller-defined concatenation such as `[s, g, a]`. Each network has one
/// slot of `max_batch` rows. To avoid copies, callers may stage rows in place
/// ([`TwinCritic::input_mut`], [`TwinCritic::target_input_mut`]) and call the `_staged`
/// methods. Nothing allocates after construction. Wrong lengths are programming errors and
/// panic.
#[derive(Clone, Debug)]
pub struct TwinCritic {
    q1: Mlp,
    q2: Mlp,
    q1t: Mlp,
    q2t: Mlp,
    adam: AdamConfig,
    max_batch: usize,
    // Scratch.
    scratch: Scratch,
}

/// The critics' per-call buffers: dL/dQ1, dL/dQ2 and the per-row weights of an input gradient, `max_batch` each.
#[derive(Clone, Debug)]
struct Scratch {
    /// `max_batch` each: dL/dQ1, dL/dQ2, and the per-row weights of the input gradient.
    g1: Vec<f32>,
    g2: Vec<f32>,
    w: Vec<f32>,
}

impl TwinCritic {
    /// Twin critics `inputs → hidden… → 1` for batches of up to `max_batch` rows, optimised
    /// by Adam with `adam` (set `adam.weight_decay` for PyTorch's L2), initialised from `rng`
    /// (Q1 then Q2; the targets are copies).
    ///
    /// Panics if a width is zero or `max_batch == 0`.
    pub fn new(
        inputs: usize,
        hidden: &[usize],
        adam: AdamConfig,
        max_batch: usize,
        rng: &mut Rng,
    ) -> TwinCritic {
        assert!(max_batch > 0, "TwinCritic: max_batch must be positive");
        let spec = MlpSpec::new(inputs, hidden, 1);
        let q1 = Mlp::new(&spec, max_batch, 1, rng);
        let q2 = Mlp::new(&spec, max_batch, 1, rng);
        let mut fixed = Rng::from_seed(0);
        let mut q1t = Mlp::new(&spec, max_batch, 1, &mut fixed);
        let mut q2t = Mlp::new(&spec, max_batch, 1, &mut fixed);
        q1t.copy_params_from(&q1);
        q2t.copy_params_from(&q2);
        TwinCritic {
            q1,
            q2,
            q1t,
            q2t,
            adam,
            max_batch,
            scratch: Scratch { g1: vec![0.0; max_batch], g2: vec![0.0; max_batch], w: vec![0.0; max_batch] },
        }
    }

    /// Heap bytes [`TwinCritic::new`] keeps for these arguments, computed without
    /// allocating.
    pub fn memory_bytes(inputs: usize, hidden: &[usize], max_batch: usize) -> usize {
        let z = MlpSizes { inputs, hidden, outputs: 1, hidden_aux: false, out_aux: false, scales: 0 };
        4 * Mlp::memory_bytes_of(&z, 1, max_batch, max_batch) + 3 * max_batch * size_of::<f32>()
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.q1.inputs()
    }

    /// Maximum rows per call.
    pub fn max_batch(&self) -> usize {
        self.max_batch
    }

    /// The Adam configuration.
    pub fn adam(&self) -> &AdamConfig {
        &self.adam
    }

    /// `Q1`.
    pub fn q1(&self) -> &Mlp {
        &self.q1
    }

    /// `Q2`.
    pub fn q2(&self) -> &Mlp {
        &self.q2
    }

    /// `Q1'`.
    pub fn q1_target(&self) -> &Mlp {
        &self.q1t
    }

    /// `Q2'`.
    pub fn q2_target(&self) -> &Mlp {
        &self.q2t
    }

    /// The four networks `(Q1, Q2, Q1', Q2')`, mutable (for checkpoints and tests).
    pub fn nets_mut(&mut self) -> (&mut Mlp, &mut Mlp, &mut Mlp, &mut Mlp) {
        (&mut self.q1, &mut self.q2, &mut self.q1t, &mut self.q2t)
    }

    /// The input buffer (`n × inputs`) of [`TwinCritic::step_staged`] and
    /// [`TwinCritic::q1_input_grad_staged`], to be filled in place.
    pub fn input_mut(&mut self, n: usize) -> &mut [f32] {
        self.q1.input_mut(0, n)
    }

    /// The target networks' input buffer (`n × inputs`) of
    /// [`TwinCritic::target_value_staged`].
    pub fn target_input_mut(&mut self, n: usize) -> &mut [f32] {
        self.q1t.input_mut(0, n)
    }

    /// `out[r] = reduce(Q1'(x_r), Q2'(x_r))` for the `n` rows of `input_next`.
    pub fn target_value(&mut self, input_next: &[f32], n: usize, reduce: Reduce, out: &mut [f32]) {
        let inp = self.inputs();
        assert_eq!(
            input_next.len(),
            n * inp,
            "TwinCritic::target_value: input has {} entries",
            input_next.len()
        );
        self.target_input_mut(n).copy_from_slice(input_next);
        self.target_value_staged(n, reduce, out);
    }

    /// [`TwinCritic::target_value`] on the `n` rows staged through
    /// [`TwinCritic::target_input_mut`]. `f32::min` / `f32::max` combine the heads.
    pub fn target_value_staged(&mut self, n: usize, reduce: Reduce, out: &mut [f32]) {
        assert_eq!(out.len(), n, "TwinCritic::target_value: out has {} entries for {n} rows", out.len());
        let src = self.q1t.input_mut(0, n);
        self.q2t.input_mut(0, n).copy_from_slice(src);
        let a = self.q1t.forward_staged(0, n);
        let b = self.q2t.forward_staged(0, n);
        for ((o, &a), &b) in out.iter_mut().zip(a).zip(b) {
            *o = match reduce {
                Reduce::Min => a.min(b),
                Reduce::Max => a.max(b),
            };
        }
    }

    /// One critic step on `n` rows: `L = Huber(Q1(x), y) + Huber(Q2(x), y)` (β = 1, batch
    /// means), one Adam step on both heads. Returns `L`.
    pub fn step(&mut self, input: &[f32], y: &[f32], n: usize) -> f32 {
        let inp = self.inputs();
        assert_eq!(input.len(), n * inp, "TwinCritic::step: input has {} entries", input.len());
        self.input_mut(n).copy_from_slice(input);
        self.step_staged(y, n)
    }

    /// [`TwinCritic::step`] on the `n` rows staged through [`TwinCritic::input_mut`].
    pub fn step_staged(&mut self, y: &[f32], n: usize) -> f32 {
        assert_eq!(y.len(), n, "TwinCritic::step: y has {} entries for {n} rows", y.len());
        if n == 0 {
            return 0.0;
        }
        let src = self.q1.input_mut(0, n);
        self.q2.input_mut(0, n).copy_from_slice(src);
        let l1 = huber(self.q1.forward_staged(0, n), y, &mut self.scratch.g1[..n]);
        let l2 = huber(self.q2.forward_staged(0, n), y, &mut self.scratch.g2[..n]);
        self.q1.backward(0, &self.scratch.g1[..n], None, true);
        self.q2.backward(0, &self.scratch.g2[..n], None, true);
        self.q1.adam_step(&self.adam);
        self.q2.adam_step(&self.adam);
        self.q1.zero_grad();
        self.q2.zero_grad();
        l1 + l2
    }

    /// `Q1(x)` for the `n` rows of `input` (no gradient state is touched).
    pub fn q1_forward(&mut self, input: &[f32], n: usize) -> &[f32] {
        self.q1.forward(0, input, n)
    }

    /// `Q2(x)` for the `n` rows of `input`.
    pub fn q2_forward(&mut self, input: &[f32], n: usize) -> &[f32] {
        self.q2.forward(0, input, n)
    }

    /// Per row `r`, `dq_dinput[r] = ∂Q1(x_r)/∂x_r` (`n × inputs`; no `1/n`), for actor
    /// losses. No parameter gradient is formed. Returns the `n` values `Q1(x_r)`.
    pub fn q1_input_grad(&mut self, input: &[f32], n: usize, dq_dinput: &mut [f32]) -> &[f32] {
        let inp = self.inputs();
        assert_eq!(input.len(), n * inp, "TwinCritic::q1_input_grad: input has {} entries", input.len());
        self.input_mut(n).copy_from_slice(input);
        self.q1_input_grad_staged(n, 1.0, dq_dinput)
    }

    /// `dq_dinput[r] = weight · ∂Q1(x_r)/∂x_r` on the `n` rows staged through
    /// [`TwinCritic::input_mut`] (for example `weight = −1/n` for `−mean Q1`). No parameter
    /// gradient is formed. Returns the `n` values `Q1(x_r)`.
    pub fn q1_input_grad_staged(&mut self, n: usize, weight: f32, dq_dinput: &mut [f32]) -> &[f32] {
        let w = &mut self.scratch.w[..n];
        w.fill(weight);
        self.q1.forward_staged(0, n);
        self.q1.backward(0, w, Some(dq_dinput), false);
        self.q1.output(0)
    }

    /// Polyak update of both targets, `θ' ← τ·θ + (1 − τ)·θ'`.
    pub fn soft_update(&mut self, tau: f64) {
        self.q1t.polyak_from(&self.q1, tau);
        self.q2t.polyak_from(&self.q2, tau);
    }

    /// FNV-1a digest of both heads' parameters and Adam moments, both targets' parameters
    /// and the Adam step count.
    pub fn digest(&self) -> u64 {
        self.digest_continue(0xCBF2_9CE4_8422_2325)
    }

    /// Continues a digest (see [`TwinCritic::digest`]).
    pub fn digest_continue(&self, h: u64) -> u64 {
        let h = digest_continue(h, self.q1.state());
        let h = digest_continue(h, self.q2.state());
        let h = digest_continue(h, self.q1t.params());
        let h = digest_continue(h, self.q2t.params());
        digest_steps(h, self.q1.adam_steps())
    }
}

/// Both online networks' state and both targets' parameters.
impl Persist for TwinCritic {
    fn save(&self, w: &mut Writer<'_>) {
        self.q1.save(w);
        self.q2.save(w);
        self.q1t.save_params(w);
        self.q2t.save_params(w);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        self.q1.load(r)?;
        self.q2.load(r)?;
        self.q1t.load_params(r)?;
        self.q2t.load_params(r)
    }
}

impl TwinCritic {
    /// Bytes of the [`Persist`] form of twin critics of `n_params` parameters each.
    pub const fn persist_bytes(n_params: usize) -> usize {
        2 * (Mlp::persist_bytes(n_params) + Mlp::params_persist_bytes(n_params))
    }
}
