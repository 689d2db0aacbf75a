//! The cost model `CM(g, s) → p(unsafe)` and its all-pairs class-balanced sample buffer
//! (docs/reference-notes.md#cost-model).
//!
//! - The network is an MLP over `[g (goal_dim), s (obs_dim)]` with ReLU hidden layers and a
//!   sigmoid output, PyTorch's default init, trained with BCE on probabilities and Adam
//!   (`cfg.lr`, `weight_decay = cfg.weight_decay`, PyTorch semantics).
//! - Each episode's trajectory `(g_j, s_j, c_j)` (at most `T` steps, label `c_j = cost ≥ 1`)
//!   is turned into samples by the reference's rule: over all ordered pairs `(i, j)` the
//!   sample is `(g_j, s_i)` with label `c_j`; with `n = min(T, min(#unsafe, #safe)) // 2`
//!   pairs counted, `n` unsafe and `n` safe pairs are drawn without replacement (Floyd's
//!   algorithm over a preallocated open-addressing set) and appended, unsafe first, to a FIFO
//!   ring of `cfg.capacity` samples. Nothing is added when either class is empty.
//! - Training draws batches with the reference rule of [`ReplayRing::sample`] (every sample
//!   in order while the ring holds at most a batch, else uniform with replacement).
//! - The manager and the controller query the network in their own activation *slots*
//!   ([`CostModel::forward`]) and get input gradients only ([`CostModel::backward_input`]):
//!   the cost model's parameters never receive gradients from their losses (docs/reference-notes.md#same-maths-less-work).
//!
//! Random streams (docs/agent-design.md): weights from `init.cost_model`, pair draws from
//! `cost_model.pairs` ([`CostModel::end_trajectory`]), batches from `cost_model.batch`
//! ([`CostModel::train`]). Nothing allocates after [`CostModel::new`].

use super::config::CostModelConfig;
use super::error::Error;
use crate::math::Rng;
use crate::math::persist::{Persist, PersistError, Reader, Writer, slice_bytes};
use crate::nn::loss;
use crate::nn::optim::digest_continue;
use crate::nn::{Activation, AdamConfig, Mlp, MlpSizes, MlpSpec, OutAct, dense_param_count};
use crate::rl::ReplayRing;

/// What [`CostModel::end_trajectory`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PairReport {
    /// Steps in the closed trajectory.
    pub steps: usize,
    /// Unsafe steps (`cost ≥ 1`) among them.
    pub unsafe_steps: usize,
    /// Pairs drawn per class (`n`); `0` when a class was empty.
    pub per_class: usize,
    /// Steps refused by [`CostModel::push_step`] because the trajectory was full.
    pub dropped_steps: usize,
}

/// The cost model and its sample buffer. See the module docs.
#[derive(Clone, Debug)]
pub struct CostModel {
    goal_dim: usize,
    obs_dim: usize,
    /// Maximum trajectory length `T`.
    t_max: usize,
    query_slots: usize,
    query_rows: usize,
    batch: usize,
    adam: AdamConfig,
    /// Slots `0 .. query_slots` (each `query_rows` rows) for queries, then one training slot
    /// of `batch` rows (also used by [`CostModel::prob`]).
    net: Mlp,
    /// Samples `[g (goal_dim), s (obs_dim), label]`.
    ring: ReplayRing,
    traj_g: Vec<f32>,
    traj_s: Vec<f32>,
    traj_label: Vec<u8>,
    traj_len: usize,
    traj_dropped: usize,
    // Scratch.
    scratch: Scratch,
}

/// The cost model's per-call buffers (nothing in them outlives a call).
#[derive(Clone, Debug)]
struct Scratch {
    /// Step indices of one class (ascending), `T` entries.
    class_steps: Vec<u32>,
    /// Open-addressing set of drawn pair keys (`key + 1`; 0 = empty), a power of two ≥ `T`.
    drawn: Vec<u64>,
    batch_idx: Vec<usize>,
    targets: Vec<f32>,
    dp: Vec<f32>,
    /// Input gradients of one query, `query_rows × (goal_dim + obs_dim)`.
    dx: Vec<f32>,
}

/// The capacity of the drawn-pair set for trajectories of up to `t_max` steps: a power of
/// two at least `2·(t_max/2)` and at least 2, so the load factor stays ≤ 1/2.
fn drawn_capacity(t_max: usize) -> usize {
    t_max.max(2).next_power_of_two()
}

fn spec(cfg: &CostModelConfig, goal_dim: usize, obs_dim: usize) -> MlpSpec {
    MlpSpec::new(goal_dim + obs_dim, &cfg.hidden, 1).out_act(OutAct::Sigmoid)
}

/// The sizes of [`spec`], formed without allocating.
fn net_sizes(cfg: &CostModelConfig, goal_dim: usize, obs_dim: usize) -> MlpSizes<'_> {
    MlpSizes {
        inputs: goal_dim + obs_dim,
        hidden: &cfg.hidden,
        outputs: 1,
        hidden_aux: Activation::Relu.needs_aux(),
        out_aux: OutAct::Sigmoid.needs_aux(),
        scales: 0,
    }
}

/// Inserts `key` into the set; returns `false` when it was already there.
fn set_insert(set: &mut [u64], key: u64) -> bool {
    let mask = set.len() - 1;
    let mut h = (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 17) as usize & mask;
    loop {
        let v = set[h];
        if v == 0 {
            set[h] = key + 1;
            return true;
        }
        if v == key + 1 {
            return false;
        }
        h = (h + 1) & mask;
    }
}

impl CostModel {
    /// A cost model for goals of `goal_dim` and observations of `obs_dim` values, episodes of
    /// at most `episode_len` steps, and `query_slots` query slots of up to `max_query_rows`
    /// rows each. Weights are drawn from `rng` (the `init.cost_model` stream).
    ///
    /// The configuration is assumed validated ([`super::Config::validate`]); zero sizes are
    /// programming errors and panic.
    pub fn new(
        cfg: &CostModelConfig,
        goal_dim: usize,
        obs_dim: usize,
        episode_len: usize,
        max_query_rows: usize,
        query_slots: usize,
        rng: &mut Rng,
    ) -> CostModel {
        assert!(goal_dim > 0 && obs_dim > 0, "CostModel: zero goal or observation size");
        assert!(episode_len > 0 && cfg.batch > 0 && cfg.capacity > 0, "CostModel: zero size");
        assert!(max_query_rows > 0 && query_slots > 0, "CostModel: at least one query slot and row");
        let spec = spec(cfg, goal_dim, obs_dim);
        let mut caps = vec![max_query_rows; query_slots];
        caps.push(cfg.batch);
        let net = Mlp::with_slot_rows(&spec, &caps, rng);
        let inputs = goal_dim + obs_dim;
        CostModel {
            goal_dim,
            obs_dim,
            t_max: episode_len,
            query_slots,
            query_rows: max_query_rows,
            batch: cfg.batch,
            adam: AdamConfig::new(cfg.lr as f64).weight_decay(cfg.weight_decay as f64),
            net,
            ring: ReplayRing::new(inputs + 1, cfg.capacity),
            traj_g: vec![0.0; episode_len * goal_dim],
            traj_s: vec![0.0; episode_len * obs_dim],
            traj_label: vec![0; episode_len],
            traj_len: 0,
            traj_dropped: 0,
            scratch: Scratch {
                class_steps: vec![0; episode_len],
                drawn: vec![0; drawn_capacity(episode_len)],
                batch_idx: vec![0; cfg.batch],
                targets: vec![0.0; cfg.batch],
                dp: vec![0.0; cfg.batch.max(max_query_rows)],
                dx: vec![0.0; max_query_rows * inputs],
            },
        }
    }

    /// Heap bytes [`CostModel::new`] allocates for these arguments, computed without
    /// allocating.
    pub fn memory_bytes(
        cfg: &CostModelConfig,
        goal_dim: usize,
        obs_dim: usize,
        episode_len: usize,
        max_query_rows: usize,
        query_slots: usize,
    ) -> usize {
        let net = net_sizes(cfg, goal_dim, obs_dim);
        let max_rows = max_query_rows.max(cfg.batch);
        let total_rows = max_query_rows * query_slots + cfg.batch;
        let inputs = goal_dim + obs_dim;
        let f = size_of::<f32>();
        Mlp::memory_bytes_of(&net, query_slots + 1, max_rows, total_rows)
            + ReplayRing::memory_bytes(inputs + 1, cfg.capacity)
            + episode_len * inputs * f
            + episode_len
            + episode_len * size_of::<u32>()
            + drawn_capacity(episode_len) * size_of::<u64>()
            + cfg.batch * size_of::<usize>()
            + cfg.batch * f
            + cfg.batch.max(max_query_rows) * f
            + max_query_rows * inputs * f
    }

    /// Goal width.
    pub fn goal_dim(&self) -> usize {
        self.goal_dim
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Maximum trajectory length `T`.
    pub fn episode_len(&self) -> usize {
        self.t_max
    }

    /// Number of query slots.
    pub fn query_slots(&self) -> usize {
        self.query_slots
    }

    /// Samples held in the buffer.
    pub fn len(&self) -> usize {
        self.ring.len()
    }

    /// Whether the buffer holds no sample.
    pub fn is_empty(&self) -> bool {
        self.ring.is_empty()
    }

    /// The `i`-th sample in insertion order (0 = oldest): `[g, s, label]`.
    pub fn sample(&self, i: usize) -> &[f32] {
        self.ring.get(i)
    }

    /// Steps in the open trajectory.
    pub fn trajectory_len(&self) -> usize {
        self.traj_len
    }

    /// Whether the open trajectory holds `T` steps (a further [`CostModel::push_step`] fails).
    pub fn trajectory_full(&self) -> bool {
        self.traj_len == self.t_max
    }

    /// The network (read-only, for inspection and checkpoints).
    pub fn net(&self) -> &Mlp {
        &self.net
    }

    /// Starts a new (empty) trajectory, discarding any open one.
    pub fn begin_trajectory(&mut self) {
        self.traj_len = 0;
        self.traj_dropped = 0;
    }

    /// Appends the step `(g, s, cost)` to the open trajectory; its label is `cost ≥ 1`.
    ///
    /// Errors (nothing recorded): `g` or `s` of the wrong length, or a trajectory that already
    /// holds `T` steps (the step is counted in [`PairReport::dropped_steps`]). Values are not
    /// checked for finiteness here; the agent checks its inputs.
    pub fn push_step(&mut self, g: &[f32], s: &[f32], cost: f32) -> Result<(), Error> {
        if g.len() != self.goal_dim {
            return Err(Error::WrongLength {
                what: "cost model goal",
                expected: self.goal_dim,
                got: g.len(),
            });
        }
        if s.len() != self.obs_dim {
            return Err(Error::WrongLength {
                what: "cost model state",
                expected: self.obs_dim,
                got: s.len(),
            });
        }
        if self.traj_len == self.t_max {
            self.traj_dropped += 1;
            return Err(Error::State("cost-model trajectory already holds episode_len steps"));
        }
        let t = self.traj_len;
        self.traj_g[t * self.goal_dim..(t + 1) * self.goal_dim].copy_from_slice(g);
        self.traj_s[t * self.obs_dim..(t + 1) * self.obs_dim].copy_from_slice(s);
        self.traj_label[t] = (cost >= 1.0) as u8;
        self.traj_len += 1;
        Ok(())
    }

    /// Closes the open trajectory: appends the class-balanced pair samples to the buffer
    /// (module docs) with pair draws from `rng` (`cost_model.pairs`), then empties it.
    pub fn end_trajectory(&mut self, rng: &mut Rng) -> PairReport {
        let t = self.traj_len;
        let unsafe_steps = self.traj_label[..t].iter().filter(|&&l| l == 1).count();
        let safe_steps = t - unsafe_steps;
        let mut report =
            PairReport { steps: t, unsafe_steps, per_class: 0, dropped_steps: self.traj_dropped };
        if unsafe_steps > 0 && safe_steps > 0 {
            // #unsafe pairs = t·unsafe_steps, #safe pairs = t·safe_steps.
            let n = t.min(t * unsafe_steps.min(safe_steps)) / 2;
            report.per_class = n;
            if n > 0 {
                self.add_class(1, n, rng);
                self.add_class(0, n, rng);
            }
        }
        self.traj_len = 0;
        self.traj_dropped = 0;
        report
    }

    /// Draws `n` distinct pairs `(i, j)` with `label_j = label` (Floyd's algorithm over the
    /// `t·m` pairs of the class, pair key `k ↦ (i = k / m, j = class_steps[k % m])`) and
    /// appends their samples.
    fn add_class(&mut self, label: u8, n: usize, rng: &mut Rng) {
        let t = self.traj_len;
        let mut m = 0;
        for (j, &l) in self.traj_label[..t].iter().enumerate() {
            if l == label {
                self.scratch.class_steps[m] = j as u32;
                m += 1;
            }
        }
        let total = (t as u64) * (m as u64);
        self.scratch.drawn.fill(0);
        let (gd, od) = (self.goal_dim, self.obs_dim);
        for top in total - n as u64..total {
            let r = rng.below(top + 1);
            let key = if set_insert(&mut self.scratch.drawn, r) {
                r
            } else {
                set_insert(&mut self.scratch.drawn, top);
                top
            };
            let i = (key / m as u64) as usize;
            let j = self.scratch.class_steps[(key % m as u64) as usize] as usize;
            let (tg, ts) = (&self.traj_g, &self.traj_s);
            self.ring.push_with(|rec| {
                rec[..gd].copy_from_slice(&tg[j * gd..(j + 1) * gd]);
                rec[gd..gd + od].copy_from_slice(&ts[i * od..(i + 1) * od]);
                rec[gd + od] = label as f32;
            });
        }
    }

    /// Runs `iterations` training steps (one batch of `cfg.batch` drawn from `rng`, BCE, one
    /// Adam step each) and returns the mean batch loss. With an empty buffer nothing happens
    /// and 0 is returned.
    pub fn train(&mut self, iterations: usize, rng: &mut Rng) -> f32 {
        let mut total = 0.0f64;
        self.train_part(iterations, rng, &mut total);
        if self.ring.is_empty() || iterations == 0 { 0.0 } else { (total / iterations as f64) as f32 }
    }

    /// `iterations` more iterations of [`CostModel::train`], their losses added to `total`:
    /// any split of a run into parts gives the bits of one call.
    pub fn train_part(&mut self, iterations: usize, rng: &mut Rng, total: &mut f64) {
        if self.ring.is_empty() {
            return;
        }
        let inputs = self.goal_dim + self.obs_dim;
        let slot = self.query_slots;
        for _ in 0..iterations {
            let nb = self.ring.sample(rng, self.batch, &mut self.scratch.batch_idx);
            let idx = &self.scratch.batch_idx[..nb];
            self.ring.gather(idx, 0..inputs, self.net.input_mut(slot, nb));
            for (t, &i) in self.scratch.targets.iter_mut().zip(idx) {
                *t = self.ring.get(i)[inputs];
            }
            let p = self.net.forward_staged(slot, nb);
            *total += loss::bce(p, &self.scratch.targets[..nb], &mut self.scratch.dp[..nb]) as f64;
            self.net.zero_grad();
            self.net.backward(slot, &self.scratch.dp[..nb], None, true);
            self.net.adam_step(&self.adam);
        }
    }

    /// Forward pass of `n` rows in query slot `slot`: `g` is `n × goal_dim`, `s` is
    /// `n × obs_dim` (row-major); returns the `n` probabilities. The activations stay in the
    /// slot for [`CostModel::backward_input`].
    ///
    /// Wrong lengths, `n` above the slot's rows or an out-of-range slot are programming
    /// errors and panic.
    pub fn forward(&mut self, slot: usize, g: &[f32], s: &[f32], n: usize) -> &[f32] {
        assert!(slot < self.query_slots, "CostModel: query slot {slot} out of range ({})", self.query_slots);
        let (gd, od) = (self.goal_dim, self.obs_dim);
        assert_eq!(g.len(), n * gd, "CostModel::forward: g has {} entries, expected {n} × {gd}", g.len());
        assert_eq!(s.len(), n * od, "CostModel::forward: s has {} entries, expected {n} × {od}", s.len());
        let x = self.net.input_mut(slot, n);
        for ((row, gr), sr) in x.chunks_exact_mut(gd + od).zip(g.chunks_exact(gd)).zip(s.chunks_exact(od)) {
            row[..gd].copy_from_slice(gr);
            row[gd..].copy_from_slice(sr);
        }
        self.net.forward_staged(slot, n)
    }

    /// Back-propagates `dp` = dL/dp (one entry per row of the last [`CostModel::forward`] in
    /// `slot`) into the inputs: writes dL/dg (`n × goal_dim`) to `dg` and dL/ds
    /// (`n × obs_dim`) to `ds` (`ds` may be empty when not wanted). The parameters get no
    /// gradient.
    pub fn backward_input(&mut self, slot: usize, dp: &[f32], dg: &mut [f32], ds: &mut [f32]) {
        assert!(slot < self.query_slots, "CostModel: query slot {slot} out of range ({})", self.query_slots);
        let n = self.net.rows(slot).expect("CostModel::backward_input: no forward pass in this slot");
        let (gd, od) = (self.goal_dim, self.obs_dim);
        assert_eq!(
            dg.len(),
            n * gd,
            "CostModel::backward_input: dg has {} entries, expected {n} × {gd}",
            dg.len()
        );
        assert!(
            ds.is_empty() || ds.len() == n * od,
            "CostModel::backward_input: ds has {} entries, expected 0 or {n} × {od}",
            ds.len()
        );
        let dx = &mut self.scratch.dx[..n * (gd + od)];
        self.net.backward(slot, dp, Some(dx), false);
        for (r, row) in dx.chunks_exact(gd + od).enumerate() {
            dg[r * gd..(r + 1) * gd].copy_from_slice(&row[..gd]);
            if !ds.is_empty() {
                ds[r * od..(r + 1) * od].copy_from_slice(&row[gd..]);
            }
        }
    }

    /// The probability that goal `g` is unsafe given state `s` (one row, in the training slot).
    pub fn prob(&mut self, g: &[f32], s: &[f32]) -> f32 {
        let (gd, od) = (self.goal_dim, self.obs_dim);
        assert_eq!(g.len(), gd, "CostModel::prob: g has {} entries, expected {gd}", g.len());
        assert_eq!(s.len(), od, "CostModel::prob: s has {} entries, expected {od}", s.len());
        let slot = self.query_slots;
        let x = self.net.input_mut(slot, 1);
        x[..gd].copy_from_slice(g);
        x[gd..].copy_from_slice(s);
        self.net.forward_staged(slot, 1)[0]
    }

    /// Maximum rows of one query.
    pub fn max_query_rows(&self) -> usize {
        self.query_rows
    }

    /// FNV-1a digest of the network parameters and Adam moments, the Adam step count and the
    /// held samples (in insertion order).
    pub fn digest(&self) -> u64 {
        let mut h = digest_continue(0xCBF2_9CE4_8422_2325, self.net.state());
        h = digest_continue(
            h,
            &[f32::from_bits(self.net.adam_steps() as u32), f32::from_bits(self.ring.len() as u32)],
        );
        for i in 0..self.ring.len() {
            h = digest_continue(h, self.ring.get(i));
        }
        h
    }
}

/// The network, the pair ring, and the episode's trajectory so far.
impl Persist for CostModel {
    fn save(&self, w: &mut Writer<'_>) {
        self.net.save(w);
        self.ring.save(w);
        self.traj_g.save(w);
        self.traj_s.save(w);
        self.traj_label.save(w);
        w.u64(self.traj_len as u64);
        w.u64(self.traj_dropped as u64);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        self.net.load(r)?;
        self.ring.load(r)?;
        self.traj_g.load(r)?;
        self.traj_s.load(r)?;
        r.u8s_at_most(&mut self.traj_label, 1)?;
        let len = r.usize_at_most(self.t_max)?;
        let dropped = r.usize()?;
        r.set(&mut self.traj_len, len);
        r.set(&mut self.traj_dropped, dropped);
        Ok(())
    }
}

impl CostModel {
    /// Bytes of the [`Persist`] form (`light`: without the pair ring; `ring_len`: pairs held).
    pub fn persist_bytes(
        cfg: &CostModelConfig,
        goal_dim: usize,
        obs_dim: usize,
        t_max: usize,
        light: bool,
        ring_len: usize,
    ) -> usize {
        let inputs = goal_dim + obs_dim;
        let ring = if light { 0 } else { 24 + slice_bytes(ring_len * (inputs + 1), 4) };
        Mlp::persist_bytes(dense_param_count(inputs, &cfg.hidden, 1))
            + ring
            + slice_bytes(t_max * goal_dim, 4)
            + slice_bytes(t_max * obs_dim, 4)
            + slice_bytes(t_max, 1)
            + 16
    }

    /// Records in the pair ring.
    pub fn pairs_held(&self) -> usize {
        self.ring.len()
    }
}

impl CostModel {
    /// Writes what `safety` needs: the network's parameters.
    pub fn save_policy(&self, w: &mut Writer<'_>) {
        self.net.save_params(w);
    }

    /// Reads what [`CostModel::save_policy`] wrote.
    pub fn load_policy(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        self.net.load_params(r)
    }
}
