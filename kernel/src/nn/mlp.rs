//! A multi-layer perceptron whose parameters, gradients, Adam moments and activations live in
//! one preallocated arena.

use core::fmt;

use super::optim::{AdamConfig, AdamStep, digest, polyak};
use super::spec::{MlpSizes, MlpSpec, Shape, init_params};
use super::stack::{Acts, DxOut, UntransposedCopy, backward_rows, forward_rows, macs_per_row, row_chunks};
use crate::math::Rng;
use crate::math::persist::{Persist, PersistError, Reader, Writer, slice_bytes};
use crate::math::pool::{SendPtr, par_for};

/// Row capacity and arena offset of one activation slot; `rows` is the batch of the last
/// forward pass (`NO_ROWS` before the first).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct SlotInfo {
    pub cap: usize,
    pub off: usize,
    pub rows: usize,
}

pub(crate) const NO_ROWS: usize = usize::MAX;

/// Builds the slot table for `caps` and returns it with the total slot floats.
pub(crate) fn slot_table(caps: &[usize], cols: usize, base: usize) -> (Vec<SlotInfo>, usize) {
    let mut slots = Vec::with_capacity(caps.len());
    let mut off = base;
    for &cap in caps {
        slots.push(SlotInfo { cap, off, rows: NO_ROWS });
        off += cap * cols;
    }
    (slots, off - base)
}

/// Floats of the fixed part of an arena for `members` parameter blocks and scratch rows.
pub(crate) fn head_floats(shape_params: usize, members: usize, max_width: usize, rows: usize) -> usize {
    4 * members * shape_params + 2 * rows * max_width
}

/// One Adam step over `members` consecutive parameter blocks (with per-layer weight L2).
pub(crate) fn adam_blocks(shape: &Shape, l2: &[f32], head: &mut [f32], members: usize, step: &AdamStep) {
    let np = shape.n_params * members;
    let (p, rest) = head.split_at_mut(np);
    let (m, rest) = rest.split_at_mut(np);
    let (v, rest) = rest.split_at_mut(np);
    let g = &rest[..np];
    for e in 0..members {
        let base = e * shape.n_params;
        for (ly, &c) in shape.layers.iter().zip(l2) {
            let w = base + ly.w_off..base + ly.b_off;
            step.apply(&mut p[w.clone()], &g[w.clone()], &mut m[w.clone()], &mut v[w], c);
            let b = base + ly.b_off..base + ly.b_off + ly.out;
            step.apply(&mut p[b.clone()], &g[b.clone()], &mut m[b.clone()], &mut v[b], 0.0);
        }
    }
}

/// `Σ_e Σ_l l2_l · ‖W_{e,l}‖² / 2`, accumulated in `f64` in parameter order.
pub(crate) fn l2_penalty_blocks(shape: &Shape, l2: &[f32], params: &[f32], members: usize) -> f32 {
    let mut total = 0.0f64;
    for e in 0..members {
        let base = e * shape.n_params;
        for (ly, &c) in shape.layers.iter().zip(l2) {
            if c == 0.0 {
                continue;
            }
            let s: f64 = params[base + ly.w_off..base + ly.b_off].iter().map(|&w| w as f64 * w as f64).sum();
            total += c as f64 * s * 0.5;
        }
    }
    total as f32
}

/// A multi-layer perceptron over one arena.
///
/// The arena holds, in this order: parameters, Adam first moments, Adam second moments
/// (together the persistent [`Mlp::state`]), gradients, two backward scratch buffers, and
/// the activations of every *slot*. A slot keeps the activations of one forward call, so a
/// chain such as actor → world model → actor … can be back-propagated end to end: run each
/// call of a network in its own slot, then call [`Mlp::backward`] on the slots in reverse.
///
/// Parameter layout of layer `l` (see [`Mlp::layer_params`]): the weights transposed,
/// `wt[k·out + o] = W[o][k]`, then the `out` biases.
///
/// Nothing allocates after construction.
#[derive(Clone)]
pub struct Mlp {
    spec: MlpSpec,
    shape: Shape,
    arena: Vec<f32>,
    slots: Vec<SlotInfo>,
    l2: Vec<f32>,
    steps: u64,
    scratch_rows: usize,
    /// Optional: the weights untransposed, for input gradients without packing
    /// ([`Mlp::with_untransposed_weights`]).
    untransposed: UntransposedCopy,
}

impl fmt::Debug for Mlp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Mlp")
            .field("spec", &self.spec)
            .field("params", &self.shape.n_params)
            .field("slots", &self.slots.len())
            .field("adam_steps", &self.steps)
            .field("digest", &format_args!("{:016x}", self.digest()))
            .finish()
    }
}

impl Mlp {
    /// A network for `spec` with `slots` activation slots of `max_batch` rows each,
    /// initialised from `rng` as `spec.init` says.
    ///
    /// Panics if `spec` is invalid ([`MlpSpec::validate`]) or `slots == 0`.
    pub fn new(spec: &MlpSpec, max_batch: usize, slots: usize, rng: &mut Rng) -> Mlp {
        assert!(slots > 0, "Mlp::new: at least one slot");
        let caps = vec![max_batch; slots];
        Mlp::with_slot_rows(spec, &caps, rng)
    }

    /// Like [`Mlp::new`], with one row capacity per slot (`slot_rows.len()` slots).
    pub fn with_slot_rows(spec: &MlpSpec, slot_rows: &[usize], rng: &mut Rng) -> Mlp {
        if let Err(e) = spec.validate() {
            panic!("Mlp: invalid spec: {e}");
        }
        assert!(!slot_rows.is_empty(), "Mlp: at least one slot");
        let shape = Shape::new(spec);
        let rows = slot_rows.iter().copied().max().unwrap_or(0);
        let head = head_floats(shape.n_params, 1, shape.max_width, rows);
        let (slots, slot_floats) = slot_table(slot_rows, shape.slot_cols, head);
        let mut arena = vec![0.0f32; head + slot_floats];
        init_params(spec, &shape, &mut arena[..shape.n_params], rng);
        let l2 = vec![0.0; shape.layers.len()];
        Mlp {
            spec: spec.clone(),
            shape,
            arena,
            slots,
            l2,
            steps: 0,
            scratch_rows: rows,
            untransposed: UntransposedCopy::default(),
        }
    }

    /// Keeps a second copy of the weights in their untransposed layout, so that input
    /// gradients ([`Mlp::backward`] with `dx`) need no packing of the weights: for a network
    /// back-propagated into its inputs many times per change of its parameters (an actor
    /// through an imagined rollout). Every change of the parameters marks the copy stale, and
    /// the first such backward pass after it brings it up to date; same bits either way.
    /// Costs [`Mlp::untransposed_weights_bytes`].
    pub fn with_untransposed_weights(mut self) -> Mlp {
        self.untransposed = UntransposedCopy::enabled(self.shape.n_params);
        self
    }

    /// Heap bytes of [`Mlp::with_untransposed_weights`].
    pub fn untransposed_weights_bytes(spec: &MlpSpec) -> usize {
        spec.param_count() * size_of::<f32>()
    }

    /// Heap bytes [`Mlp::new`] allocates for these arguments (arena and bookkeeping),
    /// computed without allocating.
    pub fn memory_bytes(spec: &MlpSpec, max_batch: usize, slots: usize) -> usize {
        Mlp::memory_bytes_of(&spec.sizes(), slots, max_batch, slots * max_batch)
    }

    /// Heap bytes [`Mlp::with_slot_rows`] allocates, computed without allocating.
    pub fn memory_bytes_slot_rows(spec: &MlpSpec, slot_rows: &[usize]) -> usize {
        let max = slot_rows.iter().copied().max().unwrap_or(0);
        Mlp::memory_bytes_of(&spec.sizes(), slot_rows.len(), max, slot_rows.iter().sum())
    }

    /// Heap bytes of a network of sizes `z` with `slots` slots holding `total_rows` rows, the
    /// largest `max_rows` (arena and bookkeeping), computed without allocating.
    pub fn memory_bytes_of(z: &MlpSizes<'_>, slots: usize, max_rows: usize, total_rows: usize) -> usize {
        let floats = head_floats(z.param_count(), 1, z.max_width(), max_rows) + total_rows * z.slot_cols();
        floats * size_of::<f32>()
            + slots * size_of::<SlotInfo>()
            + z.layers() * size_of::<f32>()
            + Shape::heap_bytes(z)
            + z.spec_heap_bytes()
    }

    /// Heap bytes of [`Mlp::with_untransposed_weights`] for a network of sizes `z`.
    pub fn untransposed_weights_bytes_of(z: &MlpSizes<'_>) -> usize {
        z.param_count() * size_of::<f32>()
    }

    /// The spec this network was built from.
    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.spec.inputs
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.spec.outputs
    }

    /// Number of linear layers.
    pub fn layers(&self) -> usize {
        self.shape.layers.len()
    }

    /// Number of parameters.
    pub fn param_count(&self) -> usize {
        self.shape.n_params
    }

    /// Number of activation slots.
    pub fn slots(&self) -> usize {
        self.slots.len()
    }

    /// Row capacity of `slot`.
    pub fn slot_capacity(&self, slot: usize) -> usize {
        self.slot(slot).cap
    }

    /// Rows of the last forward pass in `slot` (`None` before the first).
    pub fn rows(&self, slot: usize) -> Option<usize> {
        let r = self.slot(slot).rows;
        (r != NO_ROWS).then_some(r)
    }

    #[track_caller]
    fn slot(&self, slot: usize) -> SlotInfo {
        assert!(slot < self.slots.len(), "Mlp: slot {slot} out of range ({} slots)", self.slots.len());
        self.slots[slot]
    }

    fn head_len(&self) -> usize {
        head_floats(self.shape.n_params, 1, self.shape.max_width, self.scratch_rows)
    }

    /// Forward pass of `n` rows of `x` (`n × inputs`, row-major) in `slot`; returns the
    /// `n × outputs` outputs (after the output activation). The activations stay in the slot
    /// for [`Mlp::backward`] until the next forward in the same slot.
    pub fn forward(&mut self, slot: usize, x: &[f32], n: usize) -> &[f32] {
        let inp = self.spec.inputs;
        assert_eq!(x.len(), n * inp, "Mlp::forward: x has {} entries, expected {n} × {inp}", x.len());
        self.input_mut(slot, n).copy_from_slice(x);
        self.forward_staged(slot, n)
    }

    /// The slot's input buffer for `n` rows (`n × inputs`), to be filled in place (for
    /// example with concatenated parts) before [`Mlp::forward_staged`].
    pub fn input_mut(&mut self, slot: usize, n: usize) -> &mut [f32] {
        let s = self.slot(slot);
        assert!(n <= s.cap, "Mlp: {n} rows exceed slot {slot}'s capacity {}", s.cap);
        let inp = self.spec.inputs;
        &mut self.arena[s.off..s.off + n * inp]
    }

    /// Forward pass of the `n` rows already written through [`Mlp::input_mut`].
    pub fn forward_staged(&mut self, slot: usize, n: usize) -> &[f32] {
        let s = self.slot(slot);
        assert!(n <= s.cap, "Mlp: {n} rows exceed slot {slot}'s capacity {}", s.cap);
        let head = self.head_len();
        let (h, rest) = self.arena.split_at_mut(head);
        let sl = &mut rest[s.off - head..s.off - head + s.cap * self.shape.slot_cols];
        let acts = Acts { hidden: self.spec.hidden_act, out: &self.spec.out_act };
        let out = self.spec.outputs;
        let params = &h[..self.shape.n_params];
        match row_chunks(n, macs_per_row(&self.shape)) {
            Some((chunk, tasks)) => {
                let (slp, sl_len, shape, cap) = (SendPtr(sl.as_mut_ptr()), sl.len(), &self.shape, s.cap);
                par_for(tasks, &|i| {
                    let (c0, c) = (i * chunk, chunk.min(n - i * chunk));
                    // SAFETY: the task reads and writes only rows c0 .. c0 + c of each of the
                    // slot's buffers; no other task touches them.
                    let sl = unsafe { std::slice::from_raw_parts_mut(slp.get(), sl_len) };
                    forward_rows(shape, acts, params, None, out, sl, cap, c0, c);
                });
            }
            None => forward_rows(&self.shape, acts, params, None, out, sl, s.cap, 0, n),
        }
        self.slots[slot].rows = n;
        self.output(slot)
    }

    /// The outputs (`rows × outputs`) of the last forward pass in `slot`.
    pub fn output(&self, slot: usize) -> &[f32] {
        let s = self.slot(slot);
        assert!(s.rows != NO_ROWS, "Mlp: slot {slot} has no forward pass");
        let ly = self.shape.layers.last().expect("at least one layer");
        let b = s.off + s.cap * ly.col_post;
        &self.arena[b..b + s.rows * ly.out]
    }

    /// Back-propagates `dy` = dL/d(output) (`rows × outputs`) through the last forward pass
    /// in `slot`. Adds the parameter gradients to [`Mlp::grads`] when `param_grads`, and
    /// writes dL/dx (`rows × inputs`) to `dx` when given. Work whose result nobody reads is
    /// skipped: without `param_grads` only the input-gradient chain runs, without `dx` the
    /// first layer's input gradient is not formed, and with neither nothing runs.
    pub fn backward(&mut self, slot: usize, dy: &[f32], dx: Option<&mut [f32]>, param_grads: bool) {
        match dx {
            Some(d) => self.backward_impl(slot, dy, DxOut::Direct(d, false), param_grads),
            None => self.backward_impl(slot, dy, DxOut::None, param_grads),
        }
    }

    /// Like [`Mlp::backward`], but **adds** dL/dx to `dx` (for inputs that feed several
    /// paths of a chain).
    pub fn backward_add(&mut self, slot: usize, dy: &[f32], dx: &mut [f32], param_grads: bool) {
        self.backward_impl(slot, dy, DxOut::Direct(dx, true), param_grads);
    }

    fn backward_impl(&mut self, slot: usize, dy: &[f32], mut dx: DxOut<'_>, param_grads: bool) {
        let s = self.slot(slot);
        assert!(s.rows != NO_ROWS, "Mlp::backward: slot {slot} has no forward pass");
        let n = s.rows;
        let (inp, out) = (self.spec.inputs, self.spec.outputs);
        assert_eq!(dy.len(), n * out, "Mlp::backward: dy has {} entries, expected {n} × {out}", dy.len());
        if let DxOut::Direct(d, _) = &dx {
            assert_eq!(d.len(), n * inp, "Mlp::backward: dx has {} entries, expected {n} × {inp}", d.len());
        }
        if !param_grads && matches!(dx, DxOut::None) {
            return;
        }
        let np = self.shape.n_params;
        let sw = self.scratch_rows * self.shape.max_width;
        let head = self.head_len();
        let (h, rest) = self.arena.split_at_mut(head);
        let sl = &rest[s.off - head..s.off - head + s.cap * self.shape.slot_cols];
        let (params_and_moments, rest) = h.split_at_mut(3 * np);
        let (grads, scratch) = rest.split_at_mut(np);
        let (ga, gb) = scratch.split_at_mut(sw);
        let acts = Acts { hidden: self.spec.hidden_act, out: &self.spec.out_act };
        // Input gradients from the untransposed copy when there is one (brought up to date
        // here, once per change of the parameters).
        let w_untransposed = if matches!(dx, DxOut::None) {
            None
        } else {
            self.untransposed.current(&self.shape, &params_and_moments[..np])
        };
        // The input-gradient chain alone is independent row by row: split over the pool.
        if !param_grads
            && let DxOut::Direct(d, acc) = &mut dx
            && let Some((chunk, tasks)) = row_chunks(n, macs_per_row(&self.shape))
        {
            let mw = self.shape.max_width;
            let acc = *acc;
            let (gap, gbp, dp) =
                (SendPtr(ga.as_mut_ptr()), SendPtr(gb.as_mut_ptr()), SendPtr(d.as_mut_ptr()));
            let (shape, cap, params, outputs) =
                (&self.shape, s.cap, &params_and_moments[..np], self.spec.outputs);
            par_for(tasks, &|i| {
                let (c0, c) = (i * chunk, chunk.min(n - i * chunk));
                // SAFETY: the task uses only its rows: c0 .. c0 + c of the scratch buffers (at
                // `max_width` per row, within `scratch_rows ≥ n`) and of `d`.
                let (ga, gb, d) = unsafe {
                    (
                        std::slice::from_raw_parts_mut(gap.get().add(c0 * mw), c * mw),
                        std::slice::from_raw_parts_mut(gbp.get().add(c0 * mw), c * mw),
                        std::slice::from_raw_parts_mut(dp.get().add(c0 * inp), c * inp),
                    )
                };
                ga[..c * out].copy_from_slice(&dy[c0 * out..(c0 + c) * out]);
                backward_rows(
                    shape,
                    acts,
                    params,
                    w_untransposed,
                    None,
                    outputs,
                    None,
                    false,
                    sl,
                    cap,
                    c0,
                    c,
                    ga,
                    gb,
                    DxOut::Direct(d, acc),
                );
            });
            return;
        }
        ga[..n * out].copy_from_slice(dy);
        let grads = if param_grads { Some(grads) } else { None };
        backward_rows(
            &self.shape,
            acts,
            &params_and_moments[..np],
            w_untransposed,
            None,
            self.spec.outputs,
            grads,
            false,
            sl,
            s.cap,
            0,
            n,
            ga,
            gb,
            dx,
        );
    }

    /// Sets every gradient to zero.
    pub fn zero_grad(&mut self) {
        let np = self.shape.n_params;
        self.arena[3 * np..4 * np].fill(0.0);
    }

    /// Sets the extra L2 coefficient of layer `layer`'s **weights** (not biases): Adam adds
    /// `coef·W` to their gradient, the gradient of a `coef·‖W‖²/2` loss term (the world
    /// model's per-layer decay). Default 0.
    pub fn set_layer_l2(&mut self, layer: usize, coef: f32) {
        assert!(layer < self.l2.len(), "Mlp: layer {layer} out of range");
        self.l2[layer] = coef;
    }

    /// The extra L2 coefficient of layer `layer`'s weights.
    pub fn layer_l2(&self, layer: usize) -> f32 {
        self.l2[layer]
    }

    /// The value of the per-layer L2 terms, `Σ_l coef_l·‖W_l‖²/2` (accumulated in `f64`).
    pub fn l2_penalty(&self) -> f32 {
        l2_penalty_blocks(&self.shape, &self.l2, self.params(), 1)
    }

    /// One Adam step on every parameter from the current gradients (see
    /// [`AdamConfig`]; the per-layer L2 of [`Mlp::set_layer_l2`] is added first). The
    /// gradients are left as they are.
    pub fn adam_step(&mut self, cfg: &AdamConfig) {
        self.untransposed.invalidate();
        self.steps += 1;
        let step = AdamStep::new(cfg, self.steps);
        let head = self.head_len();
        adam_blocks(&self.shape, &self.l2, &mut self.arena[..head], 1, &step);
    }

    /// Number of Adam steps taken (PyTorch's `state['step']`).
    pub fn adam_steps(&self) -> u64 {
        self.steps
    }

    /// Sets the Adam step count (for restoring a checkpoint together with [`Mlp::state_mut`]).
    pub fn set_adam_steps(&mut self, steps: u64) {
        self.steps = steps;
    }

    /// `θ ← τ·θ_online + (1 − τ)·θ` over every parameter (a target network's soft update).
    pub fn polyak_from(&mut self, online: &Mlp, tau: f64) {
        assert!(self.shape == online.shape, "Mlp::polyak_from: shapes differ");
        polyak(self.params_mut(), online.params(), tau);
    }

    /// Copies the parameters of `other` (same shape). Moments and gradients are untouched.
    pub fn copy_params_from(&mut self, other: &Mlp) {
        assert!(self.shape == other.shape, "Mlp::copy_params_from: shapes differ");
        self.params_mut().copy_from_slice(other.params());
    }

    /// All parameters (layer by layer: `wt`, then `b`).
    pub fn params(&self) -> &[f32] {
        &self.arena[..self.shape.n_params]
    }

    /// All parameters, mutable.
    pub fn params_mut(&mut self) -> &mut [f32] {
        self.untransposed.invalidate();
        &mut self.arena[..self.shape.n_params]
    }

    /// All gradients (same layout as the parameters).
    pub fn grads(&self) -> &[f32] {
        let np = self.shape.n_params;
        &self.arena[3 * np..4 * np]
    }

    /// All gradients, mutable.
    pub fn grads_mut(&mut self) -> &mut [f32] {
        let np = self.shape.n_params;
        &mut self.arena[3 * np..4 * np]
    }

    /// `(wt, b)` of layer `l`: `wt` is `in × out` with `wt[k·out + o] = W[o][k]`.
    pub fn layer_params(&self, l: usize) -> (&[f32], &[f32]) {
        let ly = &self.shape.layers[l];
        let p = self.params();
        (&p[ly.w_off..ly.b_off], &p[ly.b_off..ly.b_off + ly.out])
    }

    /// `(dwt, db)` of layer `l`, laid out as [`Mlp::layer_params`].
    pub fn layer_grads(&self, l: usize) -> (&[f32], &[f32]) {
        let ly = &self.shape.layers[l];
        let g = self.grads();
        (&g[ly.w_off..ly.b_off], &g[ly.b_off..ly.b_off + ly.out])
    }

    /// The persistent state: parameters, Adam first moments, Adam second moments (each
    /// [`Mlp::param_count`] long, in that order). With [`Mlp::adam_steps`] and the per-layer
    /// L2 coefficients, this is everything a checkpoint needs.
    pub fn state(&self) -> &[f32] {
        &self.arena[..3 * self.shape.n_params]
    }

    /// The persistent state, mutable (to restore a checkpoint).
    pub fn state_mut(&mut self) -> &mut [f32] {
        self.untransposed.invalidate();
        &mut self.arena[..3 * self.shape.n_params]
    }

    /// FNV-1a digest of the parameter bits, in parameter order.
    pub fn digest(&self) -> u64 {
        digest(self.params())
    }
}

/// The persistent state: parameters, Adam moments ([`Mlp::state`]) and the step count.
impl Persist for Mlp {
    fn save(&self, w: &mut Writer<'_>) {
        w.f32s(self.state());
        w.u64(self.steps);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        let np = self.shape.n_params;
        r.f32s(if r.applying() { self.state_mut() } else { &mut self.arena[..3 * np] })?;
        let steps = r.u64()?;
        r.set(&mut self.steps, steps);
        Ok(())
    }
}

impl Mlp {
    /// Bytes the [`Persist`] form of a network with `n_params` parameters takes.
    pub const fn persist_bytes(n_params: usize) -> usize {
        slice_bytes(3 * n_params, 4) + 8
    }

    /// Bytes [`Mlp::save_params`] writes for `n_params` parameters.
    pub const fn params_persist_bytes(n_params: usize) -> usize {
        slice_bytes(n_params, 4)
    }

    /// Writes the parameters only (a target network, or a policy for deployment).
    pub fn save_params(&self, w: &mut Writer<'_>) {
        w.f32s(self.params());
    }

    /// Reads what [`Mlp::save_params`] wrote.
    pub fn load_params(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        let np = self.shape.n_params;
        r.f32s(if r.applying() { self.params_mut() } else { &mut self.arena[..np] })
    }
}
