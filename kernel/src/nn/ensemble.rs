//! An ensemble of E identical MLPs where each row of a batch is routed to one member.

use core::fmt;

use super::activation::OutAct;
use super::mlp::{NO_ROWS, SlotInfo, adam_blocks, head_floats, l2_penalty_blocks, slot_table};
use super::optim::{AdamConfig, AdamStep, digest, polyak};
use super::spec::{MlpSizes, MlpSpec, Shape, init_params};
use super::stack::{Acts, DxOut, UntransposedCopy, backward_rows, forward_rows, macs_per_row, row_chunks};
use crate::math::Rng;
use crate::math::persist::{Persist, PersistError, Reader, Writer};
use crate::math::pool::{PAR_MIN_MACS, SendPtr, par_for, threads};

/// How a backward pass treats the parameter gradients.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Grads {
    /// Adds to them.
    Add,
    /// Overwrites those of the members that had rows and zeroes the others.
    SetAll,
    /// Overwrites those of the members that had rows, leaves the others.
    SetRouted,
}

/// E MLPs of one spec, each with its own parameters, sharing one arena.
///
/// The arena holds the E parameter blocks (member `e` at `e · param_count`, each laid out as
/// an [`super::Mlp`]'s), then the E first moments, the E second moments, the E gradient
/// blocks, two scratch buffers and the slots. A slot's activations are shared by the members:
/// a routed forward pass sorts its rows by member (stably, by a counting sort) so that member
/// `e` works on one contiguous block of rows, and only on the rows routed to it. A slot of
/// `R` rows therefore costs the same whatever the routing and whatever E.
///
/// Nothing allocates after construction.
#[derive(Clone)]
pub struct Ensemble {
    spec: MlpSpec,
    shape: Shape,
    members: usize,
    arena: Vec<f32>,
    slots: Vec<SlotInfo>,
    /// Per slot, from `perm_off[slot]`: sorted position → original row.
    perm: Vec<usize>,
    perm_off: Vec<usize>,
    /// Per slot, `members + 1` row bounds of each member's block in sorted order.
    bounds: Vec<usize>,
    cursor: Vec<usize>,
    l2: Vec<f32>,
    steps: u64,
    scratch_rows: usize,
    /// Optional: every member's weights untransposed, for input gradients without packing
    /// ([`Ensemble::with_untransposed_weights`]).
    untransposed: UntransposedCopy,
    /// Outputs the last forward pass in each slot computed (all, or a head of them).
    slot_out: Vec<usize>,
}

impl fmt::Debug for Ensemble {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Ensemble")
            .field("spec", &self.spec)
            .field("members", &self.members)
            .field("params_per_member", &self.shape.n_params)
            .field("slots", &self.slots.len())
            .field("adam_steps", &self.steps)
            .field("digest", &format_args!("{:016x}", self.digest()))
            .finish()
    }
}

impl Ensemble {
    /// `members` networks of `spec` (initialised one after the other from `rng`), with
    /// `slots` activation slots of `max_rows` rows each (the rows of a routed batch, all
    /// members together).
    ///
    /// Panics if `spec` is invalid, `members` is 0 or above 256, or `slots` is 0.
    pub fn new(spec: &MlpSpec, members: usize, max_rows: usize, slots: usize, rng: &mut Rng) -> Ensemble {
        assert!(slots > 0, "Ensemble::new: at least one slot");
        let caps = vec![max_rows; slots];
        Ensemble::with_slot_rows(spec, members, &caps, rng)
    }

    /// Like [`Ensemble::new`], with one row capacity per slot (for example one large slot
    /// for training minibatches and many small ones for imagined rollouts).
    pub fn with_slot_rows(spec: &MlpSpec, members: usize, slot_rows: &[usize], rng: &mut Rng) -> Ensemble {
        if let Err(e) = spec.validate() {
            panic!("Ensemble: invalid spec: {e}");
        }
        assert!((1..=256).contains(&members), "Ensemble: {members} members (1 ..= 256 allowed)");
        assert!(!slot_rows.is_empty(), "Ensemble: at least one slot");
        let shape = Shape::new(spec);
        let rows = slot_rows.iter().copied().max().unwrap_or(0);
        let head = head_floats(shape.n_params, members, shape.max_width, rows);
        let (slots, slot_floats) = slot_table(slot_rows, shape.slot_cols, head);
        let mut arena = vec![0.0f32; head + slot_floats];
        for e in 0..members {
            let np = shape.n_params;
            init_params(spec, &shape, &mut arena[e * np..(e + 1) * np], rng);
        }
        let mut perm_off = Vec::with_capacity(slot_rows.len());
        let mut total = 0;
        for &c in slot_rows {
            perm_off.push(total);
            total += c;
        }
        Ensemble {
            spec: spec.clone(),
            l2: vec![0.0; shape.layers.len()],
            shape,
            members,
            arena,
            slots,
            perm: vec![0; total],
            perm_off,
            bounds: vec![0; slot_rows.len() * (members + 1)],
            cursor: vec![0; members],
            steps: 0,
            scratch_rows: rows,
            untransposed: UntransposedCopy::default(),
            slot_out: vec![spec.outputs; slot_rows.len()],
        }
    }

    /// Keeps a second copy of every member's weights in their untransposed layout, so that
    /// input gradients ([`Ensemble::backward_routed`] with `dx`) of small row blocks need no
    /// packing of the weights, as [`super::Mlp::with_untransposed_weights`]: every change of
    /// the parameters marks the copy stale, and the first backward pass with `dx` after it
    /// brings it up to date. Same bits either way. Input gradients after a head-only forward
    /// pass ([`Ensemble::forward_routed_head`]) need the copy. Costs
    /// [`Ensemble::untransposed_weights_bytes`].
    pub fn with_untransposed_weights(mut self) -> Ensemble {
        self.untransposed = UntransposedCopy::enabled(self.members * self.shape.n_params);
        self
    }

    /// Heap bytes of [`Ensemble::with_untransposed_weights`].
    pub fn untransposed_weights_bytes(spec: &MlpSpec, members: usize) -> usize {
        members * spec.param_count() * size_of::<f32>()
    }

    /// Marks the untransposed copy stale (every mutable access to the parameters does).
    #[inline]
    fn params_changed(&mut self) {
        self.untransposed.invalidate();
    }

    /// Heap bytes [`Ensemble::new`] allocates for these arguments, computed without
    /// allocating.
    pub fn memory_bytes(spec: &MlpSpec, members: usize, max_rows: usize, slots: usize) -> usize {
        Ensemble::memory_bytes_impl(spec, members, slots, max_rows, slots * max_rows)
    }

    /// Heap bytes [`Ensemble::with_slot_rows`] allocates, computed without allocating.
    pub fn memory_bytes_slot_rows(spec: &MlpSpec, members: usize, slot_rows: &[usize]) -> usize {
        let max = slot_rows.iter().copied().max().unwrap_or(0);
        Ensemble::memory_bytes_impl(spec, members, slot_rows.len(), max, slot_rows.iter().sum())
    }

    fn memory_bytes_impl(
        spec: &MlpSpec,
        members: usize,
        slots: usize,
        max_rows: usize,
        total: usize,
    ) -> usize {
        Ensemble::memory_bytes_of(&spec.sizes(), members, slots, max_rows, total)
    }

    /// Heap bytes of an ensemble of `members` networks of sizes `z` with `slots` slots
    /// holding `total` rows, the largest `max_rows`, computed without allocating.
    pub fn memory_bytes_of(
        z: &MlpSizes<'_>,
        members: usize,
        slots: usize,
        max_rows: usize,
        total: usize,
    ) -> usize {
        // One member with the same slots, minus what the ensemble does not duplicate.
        let one = super::Mlp::memory_bytes_of(z, slots, max_rows, total);
        let np = z.param_count();
        one + 4 * (members - 1) * np * size_of::<f32>()
            + (total + 2 * slots + slots * (members + 1) + members) * size_of::<usize>()
    }

    /// Heap bytes of [`Ensemble::with_untransposed_weights`] for networks of sizes `z`.
    pub fn untransposed_weights_bytes_of(z: &MlpSizes<'_>, members: usize) -> usize {
        members * z.param_count() * size_of::<f32>()
    }

    /// Number of members.
    pub fn members(&self) -> usize {
        self.members
    }

    /// The spec of every member.
    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    /// Parameters per member.
    pub fn member_param_count(&self) -> usize {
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

    /// Rows of the last forward pass in `slot` routed to `member` (0 before any).
    pub fn member_rows(&self, slot: usize, member: usize) -> usize {
        let s = self.slot(slot);
        if s.rows == NO_ROWS {
            return 0;
        }
        let b = &self.bounds[slot * (self.members + 1)..];
        b[member + 1] - b[member]
    }

    #[track_caller]
    fn slot(&self, slot: usize) -> SlotInfo {
        assert!(slot < self.slots.len(), "Ensemble: slot {slot} out of range ({} slots)", self.slots.len());
        self.slots[slot]
    }

    fn head_len(&self) -> usize {
        head_floats(self.shape.n_params, self.members, self.shape.max_width, self.scratch_rows)
    }

    /// Forward pass of `n` rows of `x` (`n × inputs`) in `slot`, row `r` through member
    /// `member_of_row[r]` only; writes the `n × outputs` outputs to `y` in the original row
    /// order.
    pub fn forward_routed(&mut self, slot: usize, x: &[f32], member_of_row: &[u8], n: usize, y: &mut [f32]) {
        self.forward_routed_head(slot, x, member_of_row, n, self.spec.outputs, y);
    }

    /// [`Ensemble::forward_routed`] computing only the first `cols` outputs (`y` is
    /// `n × cols`), with the bits the full pass gives them: the output layer's other columns
    /// are not computed. A backward pass after it takes `dy` of `n × cols`, forms input
    /// gradients only (no parameter gradients) and needs the untransposed weights
    /// ([`Ensemble::with_untransposed_weights`]). Panics (programming errors) if `cols`
    /// exceeds the outputs or is fewer than all of them under a non-identity output
    /// activation.
    pub fn forward_routed_head(
        &mut self,
        slot: usize,
        x: &[f32],
        member_of_row: &[u8],
        n: usize,
        cols: usize,
        y: &mut [f32],
    ) {
        let s = self.slot(slot);
        let (inp, e_n) = (self.spec.inputs, self.members);
        let full = self.spec.outputs;
        assert!(cols <= full, "Ensemble: {cols} of {full} outputs");
        assert!(
            cols == full || self.spec.out_act == OutAct::Identity,
            "Ensemble: a head of the outputs needs the identity output activation"
        );
        let out = cols;
        assert!(n <= s.cap, "Ensemble: {n} rows exceed slot {slot}'s capacity {}", s.cap);
        assert_eq!(
            x.len(),
            n * inp,
            "Ensemble::forward_routed: x has {} entries, expected {n} × {inp}",
            x.len()
        );
        assert_eq!(
            member_of_row.len(),
            n,
            "Ensemble::forward_routed: {} members for {n} rows",
            member_of_row.len()
        );
        assert_eq!(
            y.len(),
            n * out,
            "Ensemble::forward_routed: y has {} entries, expected {n} × {out}",
            y.len()
        );
        // Counting sort of the rows by member.
        let bounds = &mut self.bounds[slot * (e_n + 1)..(slot + 1) * (e_n + 1)];
        bounds.fill(0);
        for &m in member_of_row {
            assert!((m as usize) < e_n, "Ensemble: row routed to member {m} of {e_n}");
            bounds[m as usize + 1] += 1;
        }
        for e in 0..e_n {
            bounds[e + 1] += bounds[e];
        }
        self.cursor.copy_from_slice(&bounds[..e_n]);
        let perm = &mut self.perm[self.perm_off[slot]..self.perm_off[slot] + n];
        let xs = &mut self.arena[s.off..s.off + n * inp];
        for (r, &m) in member_of_row.iter().enumerate() {
            let p = self.cursor[m as usize];
            self.cursor[m as usize] += 1;
            perm[p] = r;
            xs[p * inp..(p + 1) * inp].copy_from_slice(&x[r * inp..(r + 1) * inp]);
        }
        self.slot_out[slot] = cols;
        self.run_members(slot);
        let ly = self.shape.layers.last().expect("at least one layer");
        let ob = s.off + s.cap * ly.col_post;
        let ys = &self.arena[ob..ob + n * out];
        let perm = &self.perm[self.perm_off[slot]..self.perm_off[slot] + n];
        for (p, &r) in perm.iter().enumerate() {
            y[r * out..(r + 1) * out].copy_from_slice(&ys[p * out..(p + 1) * out]);
        }
        self.slots[slot].rows = n;
    }

    /// Forward pass of all `n` rows of `x` through member `member` alone (validation passes,
    /// or training one member at a time); returns its `n × outputs` outputs.
    /// [`Ensemble::backward_routed`] works on the slot as after a routed pass.
    pub fn forward_member(&mut self, member: usize, slot: usize, x: &[f32], n: usize) -> &[f32] {
        let s = self.slot(slot);
        let (inp, out, e_n) = (self.spec.inputs, self.spec.outputs, self.members);
        assert!(member < e_n, "Ensemble: member {member} of {e_n}");
        assert!(n <= s.cap, "Ensemble: {n} rows exceed slot {slot}'s capacity {}", s.cap);
        assert_eq!(
            x.len(),
            n * inp,
            "Ensemble::forward_member: x has {} entries, expected {n} × {inp}",
            x.len()
        );
        let bounds = &mut self.bounds[slot * (e_n + 1)..(slot + 1) * (e_n + 1)];
        for (e, b) in bounds.iter_mut().enumerate() {
            *b = if e <= member { 0 } else { n };
        }
        let perm = &mut self.perm[self.perm_off[slot]..self.perm_off[slot] + n];
        for (p, v) in perm.iter_mut().enumerate() {
            *v = p;
        }
        self.arena[s.off..s.off + n * inp].copy_from_slice(x);
        self.slot_out[slot] = out;
        self.run_members(slot);
        self.slots[slot].rows = n;
        let ly = self.shape.layers.last().expect("at least one layer");
        let ob = s.off + s.cap * ly.col_post;
        &self.arena[ob..ob + n * out]
    }

    /// Forward pass of `count` consecutive members from `first`, each on its own `rows`
    /// consecutive rows of `x` (`count · rows × inputs`: member `first`'s rows, then the
    /// next member's, …), in `slot`; returns the `count · rows × outputs` outputs in that
    /// order. Each member's rows go through the same chains as in [`Ensemble::forward_member`]
    /// (so the same bits); on a pool the members run side by side. Back-propagate with
    /// [`Ensemble::backward_member_set_grads`], which then overwrites the gradients of these
    /// members only.
    pub fn forward_members(
        &mut self,
        first: usize,
        count: usize,
        slot: usize,
        x: &[f32],
        rows: usize,
    ) -> &[f32] {
        let s = self.slot(slot);
        let (inp, out, e_n) = (self.spec.inputs, self.spec.outputs, self.members);
        assert!(count >= 1 && first + count <= e_n, "Ensemble: members {first}..{} of {e_n}", first + count);
        let n = count * rows;
        assert!(n <= s.cap, "Ensemble: {n} rows exceed slot {slot}'s capacity {}", s.cap);
        assert_eq!(
            x.len(),
            n * inp,
            "Ensemble::forward_members: x has {} entries, expected {n} × {inp}",
            x.len()
        );
        let bounds = &mut self.bounds[slot * (e_n + 1)..(slot + 1) * (e_n + 1)];
        for (e, b) in bounds.iter_mut().enumerate() {
            *b = e.saturating_sub(first).min(count) * rows;
        }
        let perm = &mut self.perm[self.perm_off[slot]..self.perm_off[slot] + n];
        for (p, v) in perm.iter_mut().enumerate() {
            *v = p;
        }
        self.arena[s.off..s.off + n * inp].copy_from_slice(x);
        self.slot_out[slot] = out;
        self.run_members(slot);
        self.slots[slot].rows = n;
        let ly = self.shape.layers.last().expect("at least one layer");
        let ob = s.off + s.cap * ly.col_post;
        &self.arena[ob..ob + n * out]
    }

    /// Runs every member on its block of sorted rows (the inputs are in the slot already).
    fn run_members(&mut self, slot: usize) {
        let s = self.slots[slot];
        let e_n = self.members;
        let np = self.shape.n_params;
        let head = self.head_len();
        let (h, rest) = self.arena.split_at_mut(head);
        let sl = &mut rest[s.off - head..s.off - head + s.cap * self.shape.slot_cols];
        let acts = Acts { hidden: self.spec.hidden_act, out: &self.spec.out_act };
        let bounds = &self.bounds[slot * (e_n + 1)..(slot + 1) * (e_n + 1)];
        let out = self.slot_out[slot];
        let macs = macs_per_row(&self.shape);
        let with_rows = (0..e_n).filter(|&e| bounds[e + 1] > bounds[e]).count();
        let total = bounds[e_n] - bounds[0];
        // Over the pool: one task per member with rows, or the rows of a lone member in
        // chunks. Each task writes only its own rows of the slot.
        if threads() > 1 && total.saturating_mul(macs) >= PAR_MIN_MACS {
            let (slp, sl_len, shape, cap) = (SendPtr(sl.as_mut_ptr()), sl.len(), &self.shape, s.cap);
            let h = &*h;
            if with_rows >= 2 {
                par_for(e_n, &|e| {
                    let (r0, cnt) = (bounds[e], bounds[e + 1] - bounds[e]);
                    if cnt > 0 {
                        // SAFETY: member `e` owns rows r0 .. r0 + cnt of the slot's buffers.
                        let sl = unsafe { std::slice::from_raw_parts_mut(slp.get(), sl_len) };
                        forward_rows(shape, acts, &h[e * np..(e + 1) * np], None, out, sl, cap, r0, cnt);
                    }
                });
                return;
            }
            if let Some(e) = (0..e_n).find(|&e| bounds[e + 1] > bounds[e])
                && let Some((chunk, tasks)) = row_chunks(total, macs)
            {
                let r0 = bounds[e];
                par_for(tasks, &|i| {
                    let (c0, c) = (r0 + i * chunk, chunk.min(total - i * chunk));
                    // SAFETY: the task owns rows c0 .. c0 + c of the slot's buffers.
                    let sl = unsafe { std::slice::from_raw_parts_mut(slp.get(), sl_len) };
                    forward_rows(shape, acts, &h[e * np..(e + 1) * np], None, out, sl, cap, c0, c);
                });
                return;
            }
        }
        for e in 0..e_n {
            let (r0, cnt) = (bounds[e], bounds[e + 1] - bounds[e]);
            if cnt > 0 {
                // The next member with rows, whose weights to prefetch.
                let next_params =
                    (e + 1..e_n).find(|&f| bounds[f + 1] > bounds[f]).map(|f| &h[f * np..(f + 1) * np]);
                let p = &h[e * np..(e + 1) * np];
                forward_rows(&self.shape, acts, p, next_params, out, sl, s.cap, r0, cnt);
            }
        }
    }

    /// Back-propagates `dy` = dL/d(output) (`rows × outputs`, original row order) through the
    /// last forward pass in `slot`. Each member accumulates parameter gradients (when
    /// `param_grads`) from its own rows only; a member that received no rows is not touched.
    /// Writes dL/dx (`rows × inputs`, original order) to `dx` when given. As for
    /// [`super::Mlp::backward`], work nobody reads is skipped.
    pub fn backward_routed(&mut self, slot: usize, dy: &[f32], dx: Option<&mut [f32]>, param_grads: bool) {
        self.backward_impl(slot, dy, dx, false, param_grads, Grads::Add);
    }

    /// Like [`Ensemble::backward_routed`], but **adds** dL/dx to `dx`.
    pub fn backward_routed_add(&mut self, slot: usize, dy: &[f32], dx: &mut [f32], param_grads: bool) {
        self.backward_impl(slot, dy, Some(dx), true, param_grads, Grads::Add);
    }

    /// Like [`Ensemble::backward_routed`] with parameter gradients and no input gradient,
    /// but **overwriting** every member's gradients (a member that received no rows gets
    /// zeros): the bits of [`Ensemble::zero_grad`] followed by an accumulating backward,
    /// without the extra pass over the gradients.
    pub fn backward_routed_set_grads(&mut self, slot: usize, dy: &[f32]) {
        self.backward_impl(slot, dy, None, false, true, Grads::SetAll);
    }

    /// After [`Ensemble::forward_member`] in `slot`: back-propagates `dy` (`rows × outputs`)
    /// through that member and **overwrites** its parameter gradients; the other members'
    /// gradients are left as they are. Training the members one after the other this way
    /// gives the bits of one routed pass and [`Ensemble::backward_routed_set_grads`], with
    /// one member's activations in the cache at a time instead of all of them.
    pub fn backward_member_set_grads(&mut self, slot: usize, dy: &[f32]) {
        self.backward_impl(slot, dy, None, false, true, Grads::SetRouted);
    }

    fn backward_impl(
        &mut self,
        slot: usize,
        dy: &[f32],
        mut dx: Option<&mut [f32]>,
        accumulate_dx: bool,
        param_grads: bool,
        grads_mode: Grads,
    ) {
        let set = grads_mode != Grads::Add;
        let s = self.slot(slot);
        assert!(s.rows != NO_ROWS, "Ensemble::backward: slot {slot} has no forward pass");
        let n = s.rows;
        // The outputs the forward pass computed (a head of them: input gradients only).
        let (inp, out, e_n) = (self.spec.inputs, self.slot_out[slot], self.members);
        assert_eq!(
            dy.len(),
            n * out,
            "Ensemble::backward: dy has {} entries, expected {n} × {out}",
            dy.len()
        );
        if out < self.spec.outputs {
            assert!(
                !param_grads,
                "Ensemble::backward: no parameter gradients after a head-only forward pass"
            );
            assert!(
                dx.is_none() || self.untransposed.is_enabled(),
                "Ensemble::backward: input gradients after a head-only forward pass need the untransposed weights"
            );
        }
        if let Some(d) = &dx {
            assert_eq!(
                d.len(),
                n * inp,
                "Ensemble::backward: dx has {} entries, expected {n} × {inp}",
                d.len()
            );
        }
        if !param_grads && dx.is_none() {
            return;
        }
        let np = self.shape.n_params;
        let sw = self.scratch_rows * self.shape.max_width;
        let head = self.head_len();
        let (h, rest) = self.arena.split_at_mut(head);
        let sl = &rest[s.off - head..s.off - head + s.cap * self.shape.slot_cols];
        let (params_and_moments, rest) = h.split_at_mut(3 * e_n * np);
        let (grads, scratch) = rest.split_at_mut(e_n * np);
        let (ga, gb) = scratch.split_at_mut(sw);
        let acts = Acts { hidden: self.spec.hidden_act, out: &self.spec.out_act };
        let bounds = &self.bounds[slot * (e_n + 1)..(slot + 1) * (e_n + 1)];
        let perm = &self.perm[self.perm_off[slot]..self.perm_off[slot] + n];
        // Input gradients from the untransposed copy when there is one (brought up to date
        // here, once per change of the parameters).
        let w_untransposed = if dx.is_some() {
            self.untransposed.current(&self.shape, &params_and_moments[..e_n * np])
        } else {
            None
        };
        // Over the pool, one task per member when two or more have rows: a member's rows,
        // its gradient block, its rows of the scratch buffers (at `max_width` per sorted row)
        // and its rows of `dx` are its own.
        let with_rows = (0..e_n).filter(|&e| bounds[e + 1] > bounds[e]).count();
        if threads() > 1 && with_rows >= 2 && n.saturating_mul(macs_per_row(&self.shape)) >= PAR_MIN_MACS {
            let mw = self.shape.max_width;
            let (gap, gbp, gp) =
                (SendPtr(ga.as_mut_ptr()), SendPtr(gb.as_mut_ptr()), SendPtr(grads.as_mut_ptr()));
            let dxp = dx.as_deref_mut().map(|d| SendPtr(d.as_mut_ptr()));
            let (shape, cap, pm) = (&self.shape, s.cap, &*params_and_moments);
            par_for(e_n, &|e| {
                let (r0, cnt) = (bounds[e], bounds[e + 1] - bounds[e]);
                // SAFETY: member `e`'s gradient block is written by this task only.
                let g_e = unsafe { std::slice::from_raw_parts_mut(gp.get().add(e * np), np) };
                if cnt == 0 {
                    if grads_mode == Grads::SetAll {
                        g_e.fill(0.0);
                    }
                    return;
                }
                // SAFETY: sorted rows r0 .. r0 + cnt belong to member `e` alone; the scratch
                // holds `scratch_rows ≥ n` rows of `max_width`.
                let (ga, gb) = unsafe {
                    (
                        std::slice::from_raw_parts_mut(gap.get().add(r0 * mw), cnt * mw),
                        std::slice::from_raw_parts_mut(gbp.get().add(r0 * mw), cnt * mw),
                    )
                };
                let rows = &perm[r0..r0 + cnt];
                for (i, &r) in rows.iter().enumerate() {
                    ga[i * out..(i + 1) * out].copy_from_slice(&dy[r * out..(r + 1) * out]);
                }
                let mode = if dxp.is_some() { DxOut::Scratch } else { DxOut::None };
                let w_member = w_untransposed.map(|w| &w[e * np..(e + 1) * np]);
                backward_rows(
                    shape,
                    acts,
                    &pm[e * np..(e + 1) * np],
                    w_member,
                    None,
                    out,
                    param_grads.then_some(g_e),
                    set,
                    sl,
                    cap,
                    r0,
                    cnt,
                    ga,
                    gb,
                    mode,
                );
                if let Some(dp) = dxp {
                    for (i, &r) in rows.iter().enumerate() {
                        let src = &gb[i * inp..(i + 1) * inp];
                        // SAFETY: original row `r` is routed to member `e` only.
                        let dst = unsafe { std::slice::from_raw_parts_mut(dp.get().add(r * inp), inp) };
                        if accumulate_dx {
                            for (a, &b) in dst.iter_mut().zip(src) {
                                *a += b;
                            }
                        } else {
                            dst.copy_from_slice(src);
                        }
                    }
                }
            });
            return;
        }
        for e in 0..e_n {
            let (r0, cnt) = (bounds[e], bounds[e + 1] - bounds[e]);
            if cnt == 0 {
                if grads_mode == Grads::SetAll {
                    grads[e * np..(e + 1) * np].fill(0.0);
                }
                continue;
            }
            let rows = &perm[r0..r0 + cnt];
            for (i, &r) in rows.iter().enumerate() {
                ga[i * out..(i + 1) * out].copy_from_slice(&dy[r * out..(r + 1) * out]);
            }
            let g = if param_grads { Some(&mut grads[e * np..(e + 1) * np]) } else { None };
            let mode = if dx.is_some() { DxOut::Scratch } else { DxOut::None };
            let w_member = w_untransposed.map(|w| &w[e * np..(e + 1) * np]);
            let next_untransposed = w_untransposed.and_then(|w| {
                (e + 1..e_n).find(|&f| bounds[f + 1] > bounds[f]).map(|f| &w[f * np..(f + 1) * np])
            });
            backward_rows(
                &self.shape,
                acts,
                &params_and_moments[e * np..(e + 1) * np],
                w_member,
                next_untransposed,
                out,
                g,
                set,
                sl,
                s.cap,
                r0,
                cnt,
                ga,
                gb,
                mode,
            );
            if let Some(d) = dx.as_deref_mut() {
                for (i, &r) in rows.iter().enumerate() {
                    let src = &gb[i * inp..(i + 1) * inp];
                    let dst = &mut d[r * inp..(r + 1) * inp];
                    if accumulate_dx {
                        for (a, &b) in dst.iter_mut().zip(src) {
                            *a += b;
                        }
                    } else {
                        dst.copy_from_slice(src);
                    }
                }
            }
        }
    }

    /// Sets every gradient of every member to zero.
    pub fn zero_grad(&mut self) {
        let np = self.shape.n_params * self.members;
        self.arena[3 * np..4 * np].fill(0.0);
    }

    /// Sets the extra L2 coefficient of layer `layer`'s weights, for every member (see
    /// [`super::Mlp::set_layer_l2`]).
    pub fn set_layer_l2(&mut self, layer: usize, coef: f32) {
        assert!(layer < self.l2.len(), "Ensemble: layer {layer} out of range");
        self.l2[layer] = coef;
    }

    /// The extra L2 coefficient of layer `layer`'s weights.
    pub fn layer_l2(&self, layer: usize) -> f32 {
        self.l2[layer]
    }

    /// `Σ_members Σ_l coef_l·‖W_l‖²/2` (accumulated in `f64`).
    pub fn l2_penalty(&self) -> f32 {
        l2_penalty_blocks(&self.shape, &self.l2, self.params(), self.members)
    }

    /// One Adam step over every member's parameters (one optimiser, one step count).
    pub fn adam_step(&mut self, cfg: &AdamConfig) {
        self.params_changed();
        self.steps += 1;
        let step = AdamStep::new(cfg, self.steps);
        let head = self.head_len();
        adam_blocks(&self.shape, &self.l2, &mut self.arena[..head], self.members, &step);
    }

    /// Number of Adam steps taken.
    pub fn adam_steps(&self) -> u64 {
        self.steps
    }

    /// Sets the Adam step count (checkpoint restore).
    pub fn set_adam_steps(&mut self, steps: u64) {
        self.steps = steps;
    }

    /// `θ ← τ·θ_online + (1 − τ)·θ` over every member's parameters.
    pub fn polyak_from(&mut self, online: &Ensemble, tau: f64) {
        self.params_changed();
        assert!(self.shape == online.shape && self.members == online.members, "Ensemble: shapes differ");
        polyak(self.params_mut(), online.params(), tau);
    }

    /// Copies every member's parameters from `other` (same shape and member count).
    pub fn copy_params_from(&mut self, other: &Ensemble) {
        self.params_changed();
        assert!(self.shape == other.shape && self.members == other.members, "Ensemble: shapes differ");
        self.params_mut().copy_from_slice(other.params());
    }

    /// All parameters, member after member.
    pub fn params(&self) -> &[f32] {
        &self.arena[..self.shape.n_params * self.members]
    }

    /// All parameters, mutable.
    pub fn params_mut(&mut self) -> &mut [f32] {
        self.params_changed();
        let np = self.shape.n_params * self.members;
        &mut self.arena[..np]
    }

    /// All gradients, member after member.
    pub fn grads(&self) -> &[f32] {
        let np = self.shape.n_params * self.members;
        &self.arena[3 * np..4 * np]
    }

    /// All gradients, mutable.
    pub fn grads_mut(&mut self) -> &mut [f32] {
        let np = self.shape.n_params * self.members;
        &mut self.arena[3 * np..4 * np]
    }

    /// Member `e`'s parameters (laid out as an [`super::Mlp`]'s).
    pub fn member_params(&self, e: usize) -> &[f32] {
        let np = self.shape.n_params;
        &self.params()[e * np..(e + 1) * np]
    }

    /// Member `e`'s parameters, mutable.
    pub fn member_params_mut(&mut self, e: usize) -> &mut [f32] {
        let np = self.shape.n_params;
        &mut self.params_mut()[e * np..(e + 1) * np]
    }

    /// Member `e`'s gradients.
    pub fn member_grads(&self, e: usize) -> &[f32] {
        let np = self.shape.n_params;
        &self.grads()[e * np..(e + 1) * np]
    }

    /// `(wt, b)` of layer `l` of member `e` (as [`super::Mlp::layer_params`]).
    pub fn member_layer_params(&self, e: usize, l: usize) -> (&[f32], &[f32]) {
        let ly = &self.shape.layers[l];
        let p = self.member_params(e);
        (&p[ly.w_off..ly.b_off], &p[ly.b_off..ly.b_off + ly.out])
    }

    /// `(dwt, db)` of layer `l` of member `e`.
    pub fn member_layer_grads(&self, e: usize, l: usize) -> (&[f32], &[f32]) {
        let ly = &self.shape.layers[l];
        let g = self.member_grads(e);
        (&g[ly.w_off..ly.b_off], &g[ly.b_off..ly.b_off + ly.out])
    }

    /// The persistent state: all parameters, all first moments, all second moments.
    pub fn state(&self) -> &[f32] {
        &self.arena[..3 * self.shape.n_params * self.members]
    }

    /// The persistent state, mutable.
    pub fn state_mut(&mut self) -> &mut [f32] {
        self.params_changed();
        let np = self.shape.n_params * self.members;
        &mut self.arena[..3 * np]
    }

    /// FNV-1a digest of every member's parameter bits, in order.
    pub fn digest(&self) -> u64 {
        digest(self.params())
    }
}

/// The persistent state: every member's parameters and Adam moments, and the step count.
impl Persist for Ensemble {
    fn save(&self, w: &mut Writer<'_>) {
        w.f32s(self.state());
        w.u64(self.steps);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        let np = self.shape.n_params * self.members;
        r.f32s(if r.applying() { self.state_mut() } else { &mut self.arena[..3 * np] })?;
        let steps = r.u64()?;
        r.set(&mut self.steps, steps);
        Ok(())
    }
}

impl Ensemble {
    /// Writes every member's parameters only (a policy for deployment).
    pub fn save_params(&self, w: &mut Writer<'_>) {
        w.f32s(self.params());
    }

    /// Reads what [`Ensemble::save_params`] wrote.
    pub fn load_params(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        let np = self.shape.n_params * self.members;
        r.f32s(if r.applying() { self.params_mut() } else { &mut self.arena[..np] })
    }
}
