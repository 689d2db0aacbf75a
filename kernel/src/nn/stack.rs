//! Forward and backward of one layer stack over a range of rows of a slot (shared by
//! [`super::Mlp`] and [`super::Ensemble`]).

use super::activation::{Activation, OutAct, hidden_backward, hidden_forward, out_backward, out_forward};
use super::spec::Shape;
use crate::math::gemm::{
    Next, linear_backward_input, linear_backward_input_wt_next, linear_backward_params,
    linear_backward_params_cols, linear_backward_params_set, linear_forward_head, params_col_range,
    params_col_split,
};
use crate::math::pool::SendPtr;

/// Multiply-adds per row of one pass through the stack.
pub(crate) fn macs_per_row(shape: &Shape) -> usize {
    shape.layers.iter().map(|l| l.inp * l.out).sum()
}

/// How to split `cnt` rows of a pass through a stack over the current pool: `(rows per
/// task, tasks)`, or `None` to run on this thread. Rows are independent through a forward
/// pass and through the input-gradient chain of a backward pass, so the split changes no bit.
pub(crate) fn row_chunks(cnt: usize, macs_per_row: usize) -> Option<(usize, usize)> {
    let t = crate::math::pool::threads();
    if t < 2 || cnt < 8 || cnt.saturating_mul(macs_per_row) < crate::math::pool::PAR_MIN_MACS {
        return None;
    }
    let chunk = cnt.div_ceil(t).next_multiple_of(4);
    let tasks = cnt.div_ceil(chunk);
    (tasks > 1).then_some((chunk, tasks))
}

/// The activations of a stack.
#[derive(Clone, Copy)]
pub(crate) struct Acts<'a> {
    pub hidden: Activation,
    pub out: &'a OutAct,
}

/// Runs the stack on rows `r0 .. r0 + cnt` of a slot of capacity `cap`. The inputs must
/// already be in the slot's `x` buffer. `next_params`, when given, holds the parameters of the
/// stack the caller runs next (another member of an ensemble): a prefetch hint only. The
/// output layer computes its first `out_cols` outputs, stored `out_cols` to a row (all of
/// them, or a head under the identity output activation).
#[allow(clippy::too_many_arguments)]
pub(crate) fn forward_rows(
    shape: &Shape,
    acts: Acts<'_>,
    params: &[f32],
    next_params: Option<&[f32]>,
    out_cols: usize,
    slot: &mut [f32],
    cap: usize,
    r0: usize,
    cnt: usize,
) {
    let last = shape.layers.len() - 1;
    for (l, ly) in shape.layers.iter().enumerate() {
        let w = if l == last { out_cols } else { ly.out };
        let (lo, hi) = slot.split_at_mut(cap * ly.col_post);
        let xb = cap * ly.col_in;
        let x = &lo[xb + r0 * ly.inp..xb + (r0 + cnt) * ly.inp];
        let (post, rest) = hi.split_at_mut(cap * ly.out);
        let post = &mut post[r0 * w..(r0 + cnt) * w];
        let aux: &mut [f32] = if ly.aux { &mut rest[r0 * w..(r0 + cnt) * w] } else { &mut [] };
        let wt = &params[ly.w_off..ly.w_off + ly.inp * ly.out];
        let b = &params[ly.b_off..ly.b_off + ly.out];
        // The weights of the next layer, or of the next stack's first layer.
        let next = match shape.layers.get(l + 1) {
            Some(nl) => Some(Next { w: &params[nl.w_off..nl.w_off + nl.inp * nl.out], cols: nl.out }),
            None => next_params.map(|p| {
                let fl = &shape.layers[0];
                Next { w: &p[fl.w_off..fl.w_off + fl.inp * fl.out], cols: fl.out }
            }),
        };
        linear_forward_head(x, wt, b, post, cnt, ly.inp, ly.out, w, next);
        if l == last {
            out_forward(acts.out, post, aux);
        } else {
            hidden_forward(acts.hidden, post, aux);
        }
    }
}

/// Writes every layer's weights of one stack's `params` untransposed (`out × in`) into
/// `dst` at the layer's weight offset (the copy [`backward_rows`] takes as `w_untransposed`).
pub(crate) fn untranspose_weights(shape: &Shape, params: &[f32], dst: &mut [f32]) {
    for ly in &shape.layers {
        let n = ly.inp * ly.out;
        crate::math::gemm::transpose(
            &params[ly.w_off..ly.w_off + n],
            &mut dst[ly.w_off..ly.w_off + n],
            ly.inp,
            ly.out,
        );
    }
}

/// An optional copy of the weights of one or more stacks in their untransposed layout
/// (`out × in` per layer, at the layers' weight offsets, one block of `n_params` per
/// stack), for input gradients without packing.
///
/// The one rule for [`super::Mlp`] and [`super::Ensemble`]: every change of the parameters
/// marks the copy stale ([`UntransposedCopy::invalidate`]); the first backward pass that
/// forms input gradients afterwards brings it up to date ([`UntransposedCopy::current`]),
/// so a stale copy is never read. Input gradients have the same bits with or without it.
#[derive(Clone, Default)]
pub(crate) struct UntransposedCopy {
    /// The copy; empty when not enabled.
    w: Vec<f32>,
    /// Whether `w` matches the parameters.
    fresh: bool,
}

impl UntransposedCopy {
    /// A copy of `floats` weights (all stacks' parameter blocks), stale until first used.
    pub(crate) fn enabled(floats: usize) -> UntransposedCopy {
        UntransposedCopy { w: vec![0.0; floats], fresh: false }
    }

    /// Whether the copy is kept at all.
    pub(crate) fn is_enabled(&self) -> bool {
        !self.w.is_empty()
    }

    /// Marks the copy stale (the parameters changed or may have changed).
    #[inline]
    pub(crate) fn invalidate(&mut self) {
        self.fresh = false;
    }

    /// The copy for `params` (consecutive blocks of `shape.n_params`, one per stack),
    /// untransposed first if it is stale; `None` when the copy is not enabled.
    pub(crate) fn current(&mut self, shape: &Shape, params: &[f32]) -> Option<&[f32]> {
        if self.w.is_empty() {
            return None;
        }
        if !self.fresh {
            let np = shape.n_params;
            debug_assert_eq!(params.len(), self.w.len());
            for (src, dst) in params.chunks_exact(np).zip(self.w.chunks_exact_mut(np)) {
                untranspose_weights(shape, src, dst);
            }
            self.fresh = true;
        }
        Some(&self.w)
    }
}

/// Where the input gradient of a backward pass goes.
pub(crate) enum DxOut<'a> {
    /// Not wanted.
    None,
    /// Written to (or, with `true`, added to) this `cnt × inputs` slice.
    Direct(&'a mut [f32], bool),
    /// Left in rows `0 .. cnt` of the second scratch buffer, returned by [`backward_rows`].
    Scratch,
}

/// Back-propagates through rows `r0 .. r0 + cnt` of a slot. On entry `ga[.. cnt × outputs]`
/// holds dL/dy (y after the output activation); `ga` and `gb` are scratch buffers of at
/// least `cnt × shape.max_width` entries. Accumulates into `grads` (a member's gradient
/// block) when given. With [`DxOut::Scratch`] the input gradient ends in `gb[.. cnt × inputs]`.
/// `w_untransposed`, when given, holds every layer's weights untransposed (`out × in`) at the
/// layer's weight offset; the input gradients then come from it without packing (same bits).
/// With `set_grads`, `grads` is overwritten instead of accumulated into (the same bits as
/// zeroing it first). `next_untransposed`, when given, holds the untransposed weights of the
/// stack the caller back-propagates through next: a prefetch hint only.
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward_rows(
    shape: &Shape,
    acts: Acts<'_>,
    params: &[f32],
    w_untransposed: Option<&[f32]>,
    next_untransposed: Option<&[f32]>,
    out_cols: usize,
    mut grads: Option<&mut [f32]>,
    set_grads: bool,
    slot: &[f32],
    cap: usize,
    r0: usize,
    cnt: usize,
    ga: &mut [f32],
    gb: &mut [f32],
    mut dx: DxOut<'_>,
) {
    let want_dx = !matches!(dx, DxOut::None);
    if grads.is_none() && !want_dx {
        return;
    }
    let nl = shape.layers.len();
    let (mut a, mut b) = (ga, gb);
    let mut in_b = false;
    for l in (0..nl).rev() {
        let ly = &shape.layers[l];
        // The output layer may have computed only its first `out_cols` outputs.
        let lo = if l == nl - 1 { out_cols } else { ly.out };
        let post_b = cap * ly.col_post;
        let post = &slot[post_b + r0 * lo..post_b + (r0 + cnt) * lo];
        let aux: &[f32] = if ly.aux {
            let ab = post_b + cap * ly.out;
            &slot[ab + r0 * lo..ab + (r0 + cnt) * lo]
        } else {
            &[]
        };
        let dz = &mut a[..cnt * lo];
        if l == nl - 1 {
            out_backward(acts.out, post, aux, dz);
        } else if crate::math::pool::threads() > 1 && dz.len() >= crate::math::pool::PAR_MIN_ELEMS {
            // Elementwise: in ranges over the pool (a lone network's backward pass with
            // parameter gradients; passes split by rows or members run here inside a task).
            let (dp, has_aux) = (SendPtr(dz.as_mut_ptr()), !aux.is_empty());
            crate::math::pool::par_ranges(dz.len(), &|r| {
                // SAFETY: each range of `dz` is written by one task only.
                let d = unsafe { std::slice::from_raw_parts_mut(dp.get().add(r.start), r.end - r.start) };
                let ax = if has_aux { &aux[r.clone()] } else { &[][..] };
                hidden_backward(acts.hidden, &post[r], ax, d);
            });
        } else {
            hidden_backward(acts.hidden, post, aux, dz);
        }
        let dz = &a[..cnt * lo];
        let wt = &params[ly.w_off..ly.w_off + ly.inp * ly.out];
        // The untransposed rows of the outputs computed (`lo × inp`, the first rows).
        let w_u = w_untransposed.map(|w| &w[ly.w_off..ly.w_off + ly.inp * lo]);
        // The untransposed weights of the layer below, or of the next stack's last layer.
        let next = match l.checked_sub(1) {
            Some(below) => {
                let lb = &shape.layers[below];
                w_untransposed.map(|w| Next { w: &w[lb.w_off..lb.w_off + lb.inp * lb.out], cols: lb.inp })
            }
            None => next_untransposed.map(|w| {
                let top = &shape.layers[nl - 1];
                Next { w: &w[top.w_off..top.w_off + top.inp * top.out], cols: top.inp }
            }),
        };
        let input_grad = |dx: &mut [f32], acc: bool| match w_u {
            Some(w) => linear_backward_input_wt_next(dz, w, dx, cnt, ly.inp, lo, acc, next),
            None => {
                assert!(
                    lo == ly.out,
                    "backward_rows: input gradient of a head of the outputs needs the untransposed weights"
                );
                linear_backward_input(dz, wt, dx, cnt, ly.inp, ly.out, acc)
            }
        };
        let xb = cap * ly.col_in;
        let x = &slot[xb + r0 * ly.inp..xb + (r0 + cnt) * ly.inp];
        let weight_grad = |g: &mut [f32]| {
            assert!(lo == ly.out, "backward_rows: parameter gradients of a head of the outputs");
            let (gw, gbias) = g[ly.w_off..ly.b_off + ly.out].split_at_mut(ly.inp * ly.out);
            if set_grads {
                linear_backward_params_set(dz, x, gw, gbias, cnt, ly.inp, ly.out);
            } else {
                linear_backward_params(dz, x, gw, gbias, cnt, ly.inp, ly.out);
            }
        };
        // Where this layer's input gradient goes: the other scratch buffer below the first
        // layer, else the caller's choice.
        let target: Option<(&mut [f32], bool)> = if l > 0 {
            Some((&mut b[..cnt * ly.inp], false))
        } else {
            match &mut dx {
                DxOut::None => None,
                DxOut::Direct(d, acc) => Some((&mut **d, *acc)),
                DxOut::Scratch => Some((&mut b[..cnt * ly.inp], false)),
            }
        };
        match (grads.as_deref_mut(), target) {
            // On two threads the weight gradient and the input gradient, both products of
            // `dz` alone, run side by side, one per thread (each whole, so the same bits).
            (Some(g), Some((t, acc)))
                if crate::math::pool::threads() > 1
                    && cnt.saturating_mul(ly.inp * ly.out) >= crate::math::pool::PAR_MIN_MACS =>
            {
                // The weight gradient (by column ranges) and the input gradient (by rows),
                // both products of `dz` alone, shared out as one job: `threads` parts of each.
                assert!(lo == ly.out, "backward_rows: parameter gradients of a head of the outputs");
                let nt = crate::math::pool::threads();
                let ctasks = params_col_split(ly.out, nt);
                let rchunk = cnt.div_ceil(nt).max(1);
                let rtasks = cnt.div_ceil(rchunk);
                let (gp, gl) = (SendPtr(g.as_mut_ptr()), g.len());
                let tp = SendPtr(t.as_mut_ptr());
                let (inp, out) = (ly.inp, ly.out);
                crate::math::pool::par_for(ctasks + rtasks, &|i| {
                    if i < ctasks {
                        let cols = params_col_range(out, ctasks, i);
                        // SAFETY: this task alone writes columns `cols` of the layer's
                        // gradient (the rest of the block is not touched).
                        let g = unsafe { std::slice::from_raw_parts_mut(gp.get(), gl) };
                        let (gw, gbias) = g[ly.w_off..ly.b_off + out].split_at_mut(inp * out);
                        linear_backward_params_cols(dz, x, gw, gbias, cnt, inp, out, cols, set_grads);
                    } else {
                        let j = i - ctasks;
                        let (r0, r1) = (j * rchunk, ((j + 1) * rchunk).min(cnt));
                        // SAFETY: this task alone writes rows r0 .. r1 of the target.
                        let d = unsafe {
                            std::slice::from_raw_parts_mut(tp.get().add(r0 * inp), (r1 - r0) * inp)
                        };
                        let dzr = &dz[r0 * lo..r1 * lo];
                        match w_u {
                            Some(w) => linear_backward_input_wt_next(dzr, w, d, r1 - r0, inp, lo, acc, next),
                            None => linear_backward_input(dzr, wt, d, r1 - r0, inp, out, acc),
                        }
                    }
                });
            }
            (g, t) => {
                if let Some(g) = g {
                    weight_grad(g);
                }
                if let Some((t, acc)) = t {
                    input_grad(t, acc);
                }
            }
        }
        if l > 0 {
            core::mem::swap(&mut a, &mut b);
            in_b = !in_b;
        }
    }
    // With `DxOut::Scratch` the input gradient is in `b`: the caller's `gb` after an even
    // number of swaps, its `ga` (and then `a` is `gb`) after an odd number.
    if matches!(dx, DxOut::Scratch) && in_b {
        let w = shape.layers[0].inp * cnt;
        a[..w].copy_from_slice(&b[..w]);
    }
}
