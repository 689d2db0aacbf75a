//! The world model: an MBPO-style Gaussian ensemble over `[s, a] → Δs`
//! (docs/reference-notes.md#world-model).
//!
//! - `cfg.members` MLPs `[s, a]` (standardised) `→ [μ(Δs), raw log-variance]` (`2·obs`
//!   outputs), hidden layers `cfg.hidden` with Swish, MBPO's truncated-normal init, frozen
//!   log-variance bounds `max_lv = 0.5`, `min_lv = −10` per dimension;
//! - loss per minibatch `Σ_e [mean((μ − y)²·e^{−lv}) + mean(lv)] + Σ_k wd_k·‖W_k‖²/2` (the
//!   frozen-bound terms `0.01·Σ max_lv − 0.01·Σ min_lv` are constants and have no gradient),
//!   one Adam step (lr `cfg.lr`, no Adam weight decay) per minibatch for all members at once;
//! - a FIFO buffer of `cfg.capacity` transitions `(s, a, s')`.
//!
//! [`WorldModel::train`] follows the reference's refit: take the data set (the whole buffer, or under
//! [`WmSchedule::Budget`] a uniform random subset of at most `samples` transitions), permute
//! it, hold out `holdout_ratio` of it, refit the input scaler on the rest, then run epochs in
//! which every member sees the training split in its own random order (no bootstrap), in
//! `ceil(N / batch)` minibatches (the last one partial, as `range(0, N, batch)` gives). After
//! each epoch the holdout MSE of every member's mean (batches of 512) picks the elites and
//! drives early stopping. Best snapshots are not restored.
//!
//! Imagination (docs/reference-notes.md#same-maths-less-work): [`WorldModel::imagine_forward`] evaluates, for every row, only
//! the member drawn for it (`ŝ' = s + μ_e(norm([s, a]))`, the deterministic mean), keeping the
//! activations in one of `imagine_slots` slots; [`WorldModel::imagine_backward`] returns the
//! gradients with respect to `s` and `a` only, through the standardisation, and forms no
//! parameter gradient.
//!
//! Everything is allocated in [`WorldModel::new`]; [`WorldModel::memory_bytes`] announces it.
//! Nothing in `add`, `train`, `draw_elites`, `imagine_*` or `predict_member` allocates.
//!
//! Small-data rule (not in the reference, which would produce NaN): a refit needs at least two
//! transitions; the holdout then has at least one and the training split at least one.

use super::config::{WmSchedule, WorldModelConfig};
use super::error::{Error, check_input};
use crate::math::Rng;
use crate::math::persist::{Persist, PersistError, Reader, Writer, slice_bytes};
use crate::nn::optim::digest_continue;
use crate::nn::{Activation, AdamConfig, Ensemble, Init, MlpSizes, MlpSpec, OutAct};
use crate::rl::ReplayRing;

/// The most members a world model may have (the configuration allows 1 ..= 64).
pub const MAX_MEMBERS: usize = 64;
/// Rows per holdout evaluation batch (as the reference's refit).
pub const HOLDOUT_BATCH: usize = 512;
/// The frozen upper log-variance bound (per dimension).
pub const MAX_LOGVAR: f32 = 0.5;
/// The frozen lower log-variance bound (per dimension).
pub const MIN_LOGVAR: f32 = -10.0;
/// MBPO's initial "best" holdout loss of every member in a refit.
const INITIAL_BEST: f64 = 1e10;
/// A member improves when `(best − current)/best` exceeds this.
const IMPROVEMENT: f64 = 0.01;

/// What one [`WorldModel::train`] call did.
#[derive(Clone, Copy, PartialEq)]
pub struct WmReport {
    /// Epochs run (0 when the buffer held fewer than two transitions).
    pub epochs: usize,
    /// Transitions in the training split.
    pub train_samples: usize,
    /// Transitions in the holdout split.
    pub holdout_samples: usize,
    /// Mean over the last epoch's minibatches of `Σ_e` Gaussian NLL (without the L2 and the
    /// constant log-variance-bound terms).
    pub train_loss: f32,
    /// The L2 term `Σ_e Σ_k wd_k·‖W_{e,k}‖²/2` after the last step.
    pub l2: f32,
    /// The last epoch (0-based) in which some member improved by more than 1 %.
    pub last_improved_epoch: Option<usize>,
    /// Whether training ended by early stopping (rather than by an epoch cap).
    pub early_stopped: bool,
    members: usize,
    n_elites: usize,
    holdout_mse: [f32; MAX_MEMBERS],
    elites: [u8; MAX_MEMBERS],
}

impl WmReport {
    /// A report of no refit.
    fn empty(members: usize, n_elites: usize) -> WmReport {
        WmReport {
            epochs: 0,
            train_samples: 0,
            holdout_samples: 0,
            train_loss: 0.0,
            l2: 0.0,
            last_improved_epoch: None,
            early_stopped: false,
            members,
            n_elites,
            holdout_mse: [f32::NAN; MAX_MEMBERS],
            elites: [0; MAX_MEMBERS],
        }
    }

    /// Holdout MSE (mean only) of every member after the last epoch.
    pub fn holdout_mse(&self) -> &[f32] {
        &self.holdout_mse[..self.members]
    }

    /// The elites after the last epoch, lowest holdout MSE first.
    pub fn elites(&self) -> &[u8] {
        &self.elites[..self.n_elites]
    }
}

impl core::fmt::Debug for WmReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("WmReport")
            .field("epochs", &self.epochs)
            .field("train_samples", &self.train_samples)
            .field("holdout_samples", &self.holdout_samples)
            .field("train_loss", &self.train_loss)
            .field("l2", &self.l2)
            .field("last_improved_epoch", &self.last_improved_epoch)
            .field("early_stopped", &self.early_stopped)
            .field("holdout_mse", &self.holdout_mse())
            .field("elites", &self.elites())
            .finish()
    }
}

/// The refit schedule and sizes kept from the configuration.
#[derive(Clone, Copy, Debug)]
struct Sizes {
    obs: usize,
    act: usize,
    members: usize,
    n_elites: usize,
    batch: usize,
    holdout_ratio: f32,
    max_epochs_since_update: usize,
    schedule: WmSchedule,
    /// Most transitions a refit can use, and the largest training split.
    data_max: usize,
    train_max: usize,
    /// Rows of the training / evaluation slot.
    rows0: usize,
    imagine_rows: usize,
    imagine_slots: usize,
}

impl Sizes {
    fn new(
        cfg: &WorldModelConfig,
        obs: usize,
        act: usize,
        imagine_rows: usize,
        imagine_slots: usize,
    ) -> Sizes {
        let data_max = match cfg.schedule {
            WmSchedule::Reference { .. } => cfg.capacity,
            WmSchedule::Budget { samples, .. } => samples.min(cfg.capacity),
        };
        let train_max = data_max - holdout_count(data_max, cfg.holdout_ratio);
        Sizes {
            obs,
            act,
            members: cfg.members,
            n_elites: cfg.elites,
            batch: cfg.batch,
            holdout_ratio: cfg.holdout_ratio,
            max_epochs_since_update: cfg.max_epochs_since_update,
            schedule: cfg.schedule,
            data_max,
            train_max,
            rows0: cfg.batch.max(HOLDOUT_BATCH),
            imagine_rows,
            imagine_slots,
        }
    }

    fn inputs(&self) -> usize {
        self.obs + self.act
    }

    fn spec(&self, hidden: &[usize]) -> MlpSpec {
        MlpSpec::new(self.inputs(), hidden, 2 * self.obs)
            .hidden_act(Activation::Swish)
            .init(Init::TruncatedNormal)
    }

    /// The sizes of [`Sizes::spec`], formed without allocating.
    fn net_sizes<'a>(&self, hidden: &'a [usize]) -> MlpSizes<'a> {
        MlpSizes {
            inputs: self.inputs(),
            hidden,
            outputs: 2 * self.obs,
            hidden_aux: Activation::Swish.needs_aux(),
            out_aux: OutAct::Identity.needs_aux(),
            scales: 0,
        }
    }

    fn slot_rows(&self) -> Vec<usize> {
        let mut rows = Vec::with_capacity(1 + self.imagine_slots);
        rows.push(self.rows0);
        rows.extend(std::iter::repeat_n(self.imagine_rows, self.imagine_slots));
        rows
    }
}

/// Holdout size of a data set of `n` transitions: `int(n · ratio)` as the reference, kept
/// within `1 ..= n − 1` (for `n ≥ 2`).
fn holdout_count(n: usize, ratio: f32) -> usize {
    if n < 2 {
        return 0;
    }
    let h = (n as f64 * ratio as f64) as usize;
    h.clamp(1, n - 1)
}

/// The Gaussian dynamics ensemble with its buffer, scaler, elites and scratch.
#[derive(Clone, Debug)]
pub struct WorldModel {
    sizes: Sizes,
    adam: AdamConfig,
    ens: Ensemble,
    /// Records `[s, a, s']`.
    ring: ReplayRing,
    /// Input scaler: per-dimension mean and standard deviation of `[s, a]`.
    mu: Vec<f32>,
    sd: Vec<f32>,
    max_lv: Vec<f32>,
    min_lv: Vec<f32>,
    /// Ring indices of the last refit's data set: holdout first, then the training split.
    data: Vec<u32>,
    n_data: usize,
    n_hold: usize,
    elites: [u8; MAX_MEMBERS],
    holdout_mse: [f32; MAX_MEMBERS],
    trained: bool,
    /// The refit in progress (its data set is `data`, its permutations `scratch.perms`).
    refit: Refit,
    // Scratch.
    scratch: Scratch,
}

/// Elements of data-set drawing or permuting done per unit of refit work.
pub const PREP_CHUNK: usize = 1 << 15;

/// Where a refit stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RefitStep {
    /// No refit in progress.
    Idle,
    /// Drawing the data set: `i` ring records looked at, `chosen` taken.
    Select { i: usize, chosen: usize },
    /// Permuting the data set (Fisher–Yates, `next` elements still to place).
    Permute { next: usize },
    /// Fitting the scaler's input `j`.
    Scaler { j: usize },
    /// Drawing member `member`'s permutation of the training split for the next epoch.
    Shuffle { member: usize },
    /// Member `member`'s part of the epoch's minibatch starting at training row `start`.
    Batch { start: usize, member: usize },
    /// Member `member`'s part of the holdout batch starting at holdout row `start`.
    Holdout { start: usize, member: usize },
    /// Finished; the next call returns the report.
    Done,
}

/// A refit's progress and the sums it carries between units.
#[derive(Clone, Copy, Debug)]
struct Refit {
    step: RefitStep,
    /// Ring records when the refit began, and the data set's size.
    len: usize,
    n: usize,
    max_epochs: Option<usize>,
    n_train: usize,
    epoch: usize,
    loss: f64,
    /// The members' loss sum of the minibatch in progress.
    batch_loss: f64,
    batches: usize,
    /// The epoch's holdout squared-error sums per member.
    acc: [f64; MAX_MEMBERS],
    /// The best holdout MSE per member (early stopping).
    best: [f64; MAX_MEMBERS],
    since: usize,
    rep: WmReport,
}

impl Refit {
    fn idle(rep: WmReport) -> Refit {
        Refit {
            step: RefitStep::Idle,
            len: 0,
            n: 0,
            max_epochs: None,
            n_train: 0,
            epoch: 0,
            loss: 0.0,
            batch_loss: 0.0,
            batches: 0,
            acc: [0.0; MAX_MEMBERS],
            best: [INITIAL_BEST; MAX_MEMBERS],
            since: 0,
            rep,
        }
    }
}

/// The world model's per-call buffers: training minibatches, the per-member permutations of a refit's training split, and the imagination's inputs, outputs and input gradients.
#[derive(Clone, Debug)]
struct Scratch {
    x: Vec<f32>,
    y: Vec<f32>,
    grad: Vec<f32>,
    /// Per-member permutations of the training split (`members × n_train`).
    perms: Vec<u32>,
    ix: Vec<f32>,
    iout: Vec<f32>,
    /// The imagination's input gradients (`imagine_rows × (obs + act)`).
    d_input: Vec<f32>,
}

impl WorldModel {
    /// A world model for `obs_dim`-dimensional states and `action_dim`-dimensional actions,
    /// with `imagine_slots` imagination slots of `imagine_rows` rows each; weights from `rng`.
    ///
    /// Panics on a configuration [`crate::ites::Config::validate`] rejects (more than
    /// [`MAX_MEMBERS`] members, `layer_decay` of the wrong length, zero sizes) and on a
    /// capacity above `u32::MAX`.
    pub fn new(
        cfg: &WorldModelConfig,
        obs_dim: usize,
        action_dim: usize,
        imagine_rows: usize,
        imagine_slots: usize,
        rng: &mut Rng,
    ) -> WorldModel {
        assert!(obs_dim > 0 && action_dim > 0, "WorldModel: zero state or action dimension");
        assert!(
            (1..=MAX_MEMBERS).contains(&cfg.members) && (1..=cfg.members).contains(&cfg.elites),
            "WorldModel: {} members / {} elites",
            cfg.members,
            cfg.elites
        );
        assert_eq!(cfg.layer_decay.len(), cfg.hidden.len() + 1, "WorldModel: one layer decay per layer");
        assert!(cfg.batch > 0 && cfg.capacity >= 2, "WorldModel: zero batch or capacity below 2");
        assert!(cfg.capacity <= u32::MAX as usize, "WorldModel: capacity above u32::MAX");
        let z = Sizes::new(cfg, obs_dim, action_dim, imagine_rows, imagine_slots);
        let (inp, d) = (z.inputs(), obs_dim);
        let spec = z.spec(&cfg.hidden);
        // The imagined rollout's input gradients run on a few rows per member: they use an
        // untransposed copy of the weights, brought up to date by its first use after each fit.
        let mut ens =
            Ensemble::with_slot_rows(&spec, cfg.members, &z.slot_rows(), rng).with_untransposed_weights();
        for (l, &wd) in cfg.layer_decay.iter().enumerate() {
            ens.set_layer_l2(l, wd);
        }
        let mut elites = [0u8; MAX_MEMBERS];
        for (i, e) in elites.iter_mut().enumerate().take(cfg.members) {
            *e = i as u8;
        }
        WorldModel {
            sizes: z,
            adam: AdamConfig::new(cfg.lr as f64),
            ens,
            ring: ReplayRing::new(2 * obs_dim + action_dim, cfg.capacity),
            mu: vec![0.0; inp],
            sd: vec![1.0; inp],
            max_lv: vec![MAX_LOGVAR; d],
            min_lv: vec![MIN_LOGVAR; d],
            data: vec![0; z.data_max],
            n_data: 0,
            n_hold: 0,
            elites,
            holdout_mse: [f32::NAN; MAX_MEMBERS],
            trained: false,
            refit: Refit::idle(WmReport::empty(cfg.members, cfg.elites)),
            scratch: Scratch {
                x: vec![0.0; z.rows0 * inp],
                y: vec![0.0; z.rows0 * d],
                grad: vec![0.0; z.rows0 * 2 * d],
                perms: vec![0; cfg.members * z.train_max],
                ix: vec![0.0; imagine_rows * inp],
                iout: vec![0.0; imagine_rows * d],
                d_input: vec![0.0; imagine_rows * inp],
            },
        }
    }

    /// Heap bytes [`WorldModel::new`] allocates for these arguments, computed without
    /// allocating the model (only a small spec and slot list are formed and dropped).
    pub fn memory_bytes(
        cfg: &WorldModelConfig,
        obs_dim: usize,
        action_dim: usize,
        imagine_rows: usize,
        imagine_slots: usize,
    ) -> usize {
        let z = Sizes::new(cfg, obs_dim, action_dim, imagine_rows, imagine_slots);
        let (inp, d) = (z.inputs(), obs_dim);
        let f = size_of::<f32>();
        let net = z.net_sizes(&cfg.hidden);
        // The slots of `slot_rows`: the training slot and the imagination slots.
        let slots = 1 + z.imagine_slots;
        let max_rows = if z.imagine_slots > 0 { z.rows0.max(z.imagine_rows) } else { z.rows0 };
        let total_rows = z.rows0 + z.imagine_slots * z.imagine_rows;
        let ens = Ensemble::memory_bytes_of(&net, cfg.members, slots, max_rows, total_rows)
            + Ensemble::untransposed_weights_bytes_of(&net, cfg.members);
        let ring = ReplayRing::memory_bytes(2 * obs_dim + action_dim, cfg.capacity);
        let scaler = 2 * inp * f + 2 * d * f;
        let train = (z.rows0 * inp + z.rows0 * d + z.rows0 * 2 * d) * f
            + (z.data_max + cfg.members * z.train_max) * size_of::<u32>();
        let imagine = (2 * imagine_rows * inp + imagine_rows * d) * f;
        ens + ring + scaler + train + imagine
    }

    /// State dimension.
    pub fn obs_dim(&self) -> usize {
        self.sizes.obs
    }

    /// Action dimension.
    pub fn action_dim(&self) -> usize {
        self.sizes.act
    }

    /// Number of members.
    pub fn members(&self) -> usize {
        self.sizes.members
    }

    /// Number of imagination slots.
    pub fn imagine_slots(&self) -> usize {
        self.sizes.imagine_slots
    }

    /// Rows per imagination slot.
    pub fn imagine_rows(&self) -> usize {
        self.sizes.imagine_rows
    }

    /// Rows [`WorldModel::predict_member`] accepts at once.
    pub fn predict_rows(&self) -> usize {
        self.sizes.rows0
    }

    /// Stores the transition `(s, a, s')`, overwriting the oldest when the buffer is full.
    /// Wrong lengths or non-finite values are an error and leave the model unchanged.
    pub fn add(&mut self, s: &[f32], a: &[f32], s_next: &[f32]) -> Result<(), Error> {
        let (d, k) = (self.sizes.obs, self.sizes.act);
        check_input("world_model.s", s, d)?;
        check_input("world_model.a", a, k)?;
        check_input("world_model.s_next", s_next, d)?;
        self.ring.push_with(|r| {
            r[..d].copy_from_slice(s);
            r[d..d + k].copy_from_slice(a);
            r[d + k..].copy_from_slice(s_next);
        });
        Ok(())
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.ring.len()
    }

    /// Whether the buffer is empty.
    pub fn is_empty(&self) -> bool {
        self.ring.is_empty()
    }

    /// The `i`-th transition held (0 = oldest) as `(s, a, s')`.
    pub fn transition(&self, i: usize) -> (&[f32], &[f32], &[f32]) {
        let (d, k) = (self.sizes.obs, self.sizes.act);
        let r = self.ring.get(i);
        (&r[..d], &r[d..d + k], &r[d + k..])
    }

    /// The last refit's data set as buffer indices (see [`WorldModel::transition`]):
    /// `(holdout, training split)`. Both empty before the first refit.
    pub fn last_split(&self) -> (&[u32], &[u32]) {
        self.data[..self.n_data].split_at(self.n_hold)
    }

    /// Whether a refit has run.
    pub fn is_trained(&self) -> bool {
        self.trained
    }

    /// The elites (lowest holdout MSE first); members `0 .. elites` before the first refit.
    pub fn elites(&self) -> &[u8] {
        &self.elites[..self.sizes.n_elites]
    }

    /// Every member's holdout MSE after the last epoch (NaN before the first refit).
    pub fn holdout_mse(&self) -> &[f32] {
        &self.holdout_mse[..self.sizes.members]
    }

    /// The input scaler `(mean, std)` over `[s, a]` (0 and 1 before the first refit).
    pub fn scaler(&self) -> (&[f32], &[f32]) {
        (&self.mu, &self.sd)
    }

    /// The ensemble (read only).
    pub fn ensemble(&self) -> &Ensemble {
        &self.ens
    }

    /// FNV-1a digest of the weights, Adam moments and step count, the scaler and the elites.
    pub fn digest(&self) -> u64 {
        let steps = self.ens.adam_steps();
        let mut h = digest_continue(0xCBF2_9CE4_8422_2325, self.ens.state());
        h = digest_continue(h, &[f32::from_bits(steps as u32), f32::from_bits((steps >> 32) as u32)]);
        h = digest_continue(h, &self.mu);
        h = digest_continue(h, &self.sd);
        for &e in self.elites() {
            h = digest_continue(h, &[f32::from_bits(e as u32)]);
        }
        h
    }

    /// Refits the ensemble on the buffer (see the module docs).
    /// `rng_split` draws the data set, its permutation and so the holdout split;
    /// `rng_shuffle` the per-member epoch permutations. With fewer than two transitions
    /// nothing happens (`epochs == 0`). The same as [`WorldModel::begin_refit`] followed by
    /// [`WorldModel::refit`] with an unbounded budget.
    pub fn train(&mut self, rng_split: &mut Rng, rng_shuffle: &mut Rng) -> WmReport {
        self.begin_refit();
        let mut budget = u64::MAX;
        loop {
            if let Some(rep) = self.refit(&mut budget, rng_split, rng_shuffle) {
                return rep;
            }
        }
    }

    /// Starts a refit to be worked through by [`WorldModel::refit`] (a refit in progress is
    /// abandoned where it stands).
    pub fn begin_refit(&mut self) {
        let len = self.ring.len();
        let rep = WmReport {
            l2: self.ens.l2_penalty(),
            holdout_mse: self.holdout_mse,
            elites: self.elites,
            ..WmReport::empty(self.sizes.members, self.sizes.n_elites)
        };
        let (n, max_epochs) = self.data_set(len);
        let step = if len < 2 { RefitStep::Done } else { RefitStep::Select { i: 0, chosen: 0 } };
        self.refit = Refit { step, len, n, max_epochs, ..Refit::idle(rep) };
    }

    /// The size of a refit's data set drawn from `len` buffered transitions, and its epoch cap.
    fn data_set(&self, len: usize) -> (usize, Option<usize>) {
        match self.sizes.schedule {
            WmSchedule::Reference { max_epochs } => (len, (max_epochs > 0).then_some(max_epochs + 1)),
            WmSchedule::Budget { epochs, samples } => (len.min(samples), Some(epochs.max(1))),
        }
    }

    /// Whether a refit is in progress.
    pub fn refit_pending(&self) -> bool {
        self.refit.step != RefitStep::Idle
    }

    /// Works on the refit in progress for at most `budget` units, taking them from `budget`:
    /// a unit is one member's part of a minibatch (its forward and backward pass; the Adam
    /// step of all members follows the last), one member on one holdout batch, one input of
    /// the scaler, one member's epoch permutation, or [`PREP_CHUNK`] elements of drawing or
    /// permuting the data set. Returns the report when the refit is finished (nothing is in
    /// progress then). However the work is split, the result is the same bits.
    pub fn refit(
        &mut self,
        budget: &mut u64,
        rng_split: &mut Rng,
        rng_shuffle: &mut Rng,
    ) -> Option<WmReport> {
        let e_n = self.sizes.members;
        while *budget > 0 {
            let r = &mut self.refit;
            match r.step {
                RefitStep::Idle => return None,
                RefitStep::Done => {
                    r.step = RefitStep::Idle;
                    return Some(r.rep);
                }
                RefitStep::Select { i, chosen } => {
                    *budget -= 1;
                    let (len, n) = (r.len, r.n);
                    if n == len {
                        for (k, v) in self.data[..n].iter_mut().enumerate() {
                            *v = k as u32;
                        }
                        r.step = RefitStep::Permute { next: n };
                        continue;
                    }
                    // Selection sampling (Knuth's algorithm S): a uniform n-subset in one pass.
                    let (mut i, mut chosen) = (i, chosen);
                    let stop = (i + PREP_CHUNK).min(len);
                    while i < stop && chosen < n {
                        if rng_split.index(len - i) < n - chosen {
                            self.data[chosen] = i as u32;
                            chosen += 1;
                        }
                        i += 1;
                    }
                    r.step = if chosen == n {
                        RefitStep::Permute { next: n }
                    } else {
                        RefitStep::Select { i, chosen }
                    };
                }
                RefitStep::Permute { next } => {
                    *budget -= 1;
                    let next = rng_split.shuffle_part(&mut self.data[..r.n], next, PREP_CHUNK);
                    if next > 1 {
                        r.step = RefitStep::Permute { next };
                        continue;
                    }
                    self.n_data = r.n;
                    self.n_hold = holdout_count(r.n, self.sizes.holdout_ratio);
                    r.n_train = r.n - self.n_hold;
                    r.rep.train_samples = r.n_train;
                    r.rep.holdout_samples = self.n_hold;
                    r.step = RefitStep::Scaler { j: 0 };
                }
                RefitStep::Scaler { j } => {
                    *budget -= 1;
                    self.fit_scaler_input(j);
                    self.refit.step = if j + 1 < self.sizes.inputs() {
                        RefitStep::Scaler { j: j + 1 }
                    } else {
                        RefitStep::Shuffle { member: 0 }
                    };
                }
                RefitStep::Shuffle { member } => {
                    *budget -= 1;
                    let n_train = r.n_train;
                    let p = &mut self.scratch.perms[member * n_train..(member + 1) * n_train];
                    for (i, v) in p.iter_mut().enumerate() {
                        *v = i as u32;
                    }
                    rng_shuffle.shuffle(p);
                    (r.loss, r.batches) = (0.0, 0);
                    r.step = if member + 1 < e_n {
                        RefitStep::Shuffle { member: member + 1 }
                    } else {
                        RefitStep::Batch { start: 0, member: 0 }
                    };
                }
                RefitStep::Batch { start, member } => {
                    *budget -= 1;
                    let n_train = r.n_train;
                    let cnt = self.sizes.batch.min(n_train - start);
                    // On a pool, two members at once (two units), side by side.
                    let pair = *budget > 0 && self.pair_fits(member, cnt);
                    let (loss, done) = if pair {
                        *budget -= 1;
                        (self.minibatch_pair(member, start, cnt, n_train), 2)
                    } else {
                        (self.minibatch_member(member, start, cnt, n_train), 1)
                    };
                    // The members' losses of one minibatch are summed before they join the
                    // epoch's sum (the order of one `minibatch` call); a pair's loss is its
                    // two members' losses summed in member order, so the same sum.
                    let r = &mut self.refit;
                    r.batch_loss = if member == 0 { loss[0] } else { r.batch_loss + loss[0] };
                    if done == 2 {
                        r.batch_loss += loss[1];
                    }
                    if member + done < e_n {
                        r.step = RefitStep::Batch { start, member: member + done };
                        continue;
                    }
                    self.ens.adam_step(&self.adam);
                    let r = &mut self.refit;
                    r.loss += r.batch_loss;
                    r.batches += 1;
                    r.step = if start + cnt < n_train {
                        RefitStep::Batch { start: start + cnt, member: 0 }
                    } else {
                        r.rep.train_loss = (r.loss / r.batches as f64) as f32;
                        r.acc = [0.0; MAX_MEMBERS];
                        RefitStep::Holdout { start: 0, member: 0 }
                    };
                }
                RefitStep::Holdout { start, member } => {
                    *budget -= 1;
                    let cnt = HOLDOUT_BATCH.min(self.n_hold - start);
                    self.holdout_member(member, start, cnt);
                    if member + 1 < e_n {
                        self.refit.step = RefitStep::Holdout { start, member: member + 1 };
                    } else if start + cnt < self.n_hold {
                        self.refit.step = RefitStep::Holdout { start: start + cnt, member: 0 };
                    } else {
                        self.end_epoch();
                    }
                }
            }
        }
        None
    }

    /// The units a refit still needs (a refit not yet begun when `begun` is false): exact
    /// with an epoch cap unless early stopping shortens it; without a cap, counted as if it
    /// stopped at the earliest epoch it could.
    pub fn refit_units_estimate(&self, begun: bool) -> u64 {
        let r = &self.refit;
        let (len, n, max_epochs, epoch, since) = if begun {
            (r.len, r.n, r.max_epochs, r.epoch, r.since)
        } else {
            let len = self.ring.len();
            let (n, cap) = self.data_set(len);
            (len, n, cap, 0, 0)
        };
        if len < 2 {
            return 0;
        }
        let hold = holdout_count(n, self.sizes.holdout_ratio);
        let train = n - hold;
        let m = self.sizes.members;
        let batches = train.div_ceil(self.sizes.batch);
        // A unit per member: its permutation, its part of every minibatch and holdout batch.
        let per_epoch = (m + m * batches + m * hold.div_ceil(HOLDOUT_BATCH)) as u64;
        let epochs_left = match max_epochs {
            Some(cap) => cap.saturating_sub(epoch),
            None => (self.sizes.max_epochs_since_update + 1).saturating_sub(since).max(1),
        } as u64;
        let prep = (len.div_ceil(PREP_CHUNK) + n.div_ceil(PREP_CHUNK) + self.sizes.inputs()) as u64;
        let (prep, done_this_epoch) = match r.step {
            _ if !begun => (prep, 0),
            RefitStep::Select { .. } | RefitStep::Permute { .. } | RefitStep::Scaler { .. } => (prep, 0),
            RefitStep::Shuffle { member } => (0, member),
            RefitStep::Batch { start, member } => (0, m + m * start.div_ceil(self.sizes.batch) + member),
            RefitStep::Holdout { start, member } => {
                (0, m + m * batches + m * start.div_ceil(HOLDOUT_BATCH) + member)
            }
            RefitStep::Idle | RefitStep::Done => return 0,
        };
        prep + (epochs_left * per_epoch).saturating_sub(done_this_epoch as u64)
    }

    /// The bookkeeping after an epoch's holdout evaluation: elites, early stopping, the cap.
    fn end_epoch(&mut self) {
        let e_n = self.sizes.members;
        let n = (self.n_hold * self.sizes.obs) as f64;
        for (m, &a) in self.holdout_mse.iter_mut().zip(&self.refit.acc).take(e_n) {
            *m = (a / n) as f32;
        }
        self.pick_elites();
        let r = &mut self.refit;
        let mut updated = false;
        for (b, &cur) in r.best.iter_mut().zip(&self.holdout_mse[..e_n]) {
            let cur = cur as f64;
            if (*b - cur) / *b > IMPROVEMENT {
                *b = cur;
                updated = true;
            }
        }
        if updated {
            r.since = 0;
            r.rep.last_improved_epoch = Some(r.epoch);
        } else {
            r.since += 1;
        }
        r.rep.epochs = r.epoch + 1;
        r.epoch += 1;
        let stop = if r.since > self.sizes.max_epochs_since_update {
            r.rep.early_stopped = true;
            true
        } else {
            r.max_epochs.is_some_and(|m| r.rep.epochs >= m)
        };
        if stop {
            self.trained = true;
            r.rep.l2 = self.ens.l2_penalty();
            r.rep.holdout_mse = self.holdout_mse;
            r.rep.elites = self.elites;
            r.step = RefitStep::Done;
        } else {
            r.step = RefitStep::Shuffle { member: 0 };
        }
    }

    /// Refits input `j` of the scaler on the training split (mean and population std, in
    /// `f64`; a std below 1e-12 becomes 1).
    fn fit_scaler_input(&mut self, j: usize) {
        let train = &self.data[self.n_hold..self.n_data];
        let n = train.len() as f64;
        let mut sum = 0.0f64;
        for &i in train {
            sum += self.ring.get(i as usize)[j] as f64;
        }
        let mean = sum / n;
        let mut sq = 0.0f64;
        for &i in train {
            let dv = self.ring.get(i as usize)[j] as f64 - mean;
            sq += dv * dv;
        }
        let std = libm::sqrt(sq / n);
        self.mu[j] = mean as f32;
        self.sd[j] = if std < 1e-12 { 1.0 } else { std as f32 };
    }

    /// Writes `norm([s, a])` of buffer record `rec` into `x` and `s' − s` into `y`.
    #[inline]
    fn stage(&self, rec: usize, x: &mut [f32], y: &mut [f32]) {
        let (d, inp) = (self.sizes.obs, self.sizes.inputs());
        let r = self.ring.get(rec);
        for j in 0..inp {
            x[j] = (r[j] - self.mu[j]) / self.sd[j];
        }
        for j in 0..d {
            y[j] = r[inp + j] - r[j];
        }
    }

    /// One minibatch: rows `start .. start + cnt` of every member's permutation, a forward
    /// and backward pass through each member, one Adam step. Returns `Σ_e NLL_e`.
    #[cfg(feature = "bench")]
    fn minibatch(&mut self, start: usize, cnt: usize, n_train: usize) -> f64 {
        let mut loss = 0.0f64;
        let mut e = 0;
        while e < self.sizes.members {
            if self.pair_fits(e, cnt) {
                let l = self.minibatch_pair(e, start, cnt, n_train);
                loss += l[0];
                loss += l[1];
                e += 2;
            } else {
                loss += self.minibatch_member(e, start, cnt, n_train)[0];
                e += 1;
            }
        }
        self.ens.adam_step(&self.adam);
        loss
    }

    /// Whether members `e` and `e + 1` can train side by side on `cnt` rows each: a pool is
    /// current and both members' rows fit the training slot.
    fn pair_fits(&self, e: usize, cnt: usize) -> bool {
        crate::math::pool::threads() > 1 && e + 1 < self.sizes.members && 2 * cnt <= self.sizes.rows0
    }

    /// Members `e` and `e + 1`'s parts of a minibatch at once: each member's rows staged
    /// (member `e`'s first), one forward pass of the two members side by side, each member's
    /// Gaussian NLL on its own rows, one backward pass into both members' gradients. The same
    /// bits as [`WorldModel::minibatch_member`] for `e` then `e + 1`; returns their losses.
    fn minibatch_pair(&mut self, e: usize, start: usize, cnt: usize, n_train: usize) -> [f64; 2] {
        let (d, inp) = (self.sizes.obs, self.sizes.inputs());
        let mut x = core::mem::take(&mut self.scratch.x);
        let mut y = core::mem::take(&mut self.scratch.y);
        for m in 0..2 {
            let base = (e + m) * n_train + start;
            let perm = &self.scratch.perms[base..base + cnt];
            for (i, &k) in perm.iter().enumerate() {
                let rec = self.data[self.n_hold + k as usize] as usize;
                let row = m * cnt + i;
                self.stage(rec, &mut x[row * inp..(row + 1) * inp], &mut y[row * d..(row + 1) * d]);
            }
        }
        let out = self.ens.forward_members(e, 2, 0, &x[..2 * cnt * inp], cnt);
        let mut loss = [0.0f64; 2];
        for (m, l) in loss.iter_mut().enumerate() {
            let (o, g) = (m * cnt * 2 * d, (m + 1) * cnt * 2 * d);
            *l = crate::nn::loss::gaussian_nll(
                &out[o..g],
                &y[m * cnt * d..(m + 1) * cnt * d],
                d,
                &self.max_lv,
                &self.min_lv,
                &mut self.scratch.grad[o..g],
            ) as f64;
        }
        self.ens.backward_member_set_grads(0, &self.scratch.grad[..2 * cnt * 2 * d]);
        self.scratch.x = x;
        self.scratch.y = y;
        loss
    }

    /// Member `e`'s part of [`WorldModel::minibatch`]: its rows staged, forward, Gaussian NLL
    /// and backward into its gradients (the Adam step follows the last member).
    fn minibatch_member(&mut self, e: usize, start: usize, cnt: usize, n_train: usize) -> [f64; 2] {
        let (d, inp) = (self.sizes.obs, self.sizes.inputs());
        let mut x = core::mem::take(&mut self.scratch.x);
        let mut y = core::mem::take(&mut self.scratch.y);
        let perm = &self.scratch.perms[e * n_train + start..e * n_train + start + cnt];
        for (i, &k) in perm.iter().enumerate() {
            let rec = self.data[self.n_hold + k as usize] as usize;
            self.stage(rec, &mut x[i * inp..(i + 1) * inp], &mut y[i * d..(i + 1) * d]);
        }
        let out = self.ens.forward_member(e, 0, &x[..cnt * inp], cnt);
        let loss = crate::nn::loss::gaussian_nll(
            out,
            &y[..cnt * d],
            d,
            &self.max_lv,
            &self.min_lv,
            &mut self.scratch.grad[..cnt * 2 * d],
        ) as f64;
        self.ens.backward_member_set_grads(0, &self.scratch.grad[..cnt * 2 * d]);
        self.scratch.x = x;
        self.scratch.y = y;
        [loss, 0.0]
    }

    /// Adds holdout rows `start .. start + cnt` to member `e`'s squared-error sum of its mean
    /// (`f64`; the epoch's MSE is formed in [`WorldModel::end_epoch`]). The rows are staged
    /// for member 0 and kept for the others.
    fn holdout_member(&mut self, e: usize, start: usize, cnt: usize) {
        let (d, inp) = (self.sizes.obs, self.sizes.inputs());
        let mut x = core::mem::take(&mut self.scratch.x);
        let mut y = core::mem::take(&mut self.scratch.y);
        if e == 0 {
            for i in 0..cnt {
                let rec = self.data[start + i] as usize;
                self.stage(rec, &mut x[i * inp..(i + 1) * inp], &mut y[i * d..(i + 1) * d]);
            }
        }
        let a = &mut self.refit.acc[e];
        let o = self.ens.forward_member(e, 0, &x[..cnt * inp], cnt);
        for (orow, yrow) in o.chunks_exact(2 * d).zip(y[..cnt * d].chunks_exact(d)) {
            for (&m, &t) in orow[..d].iter().zip(yrow) {
                let diff = m - t;
                *a += (diff * diff) as f64;
            }
        }
        self.scratch.x = x;
        self.scratch.y = y;
    }

    /// Elites = the `n_elites` members with the lowest holdout MSE (ties by index).
    fn pick_elites(&mut self) {
        let e_n = self.sizes.members;
        let mut order = [0u8; MAX_MEMBERS];
        for (i, o) in order.iter_mut().enumerate().take(e_n) {
            *o = i as u8;
        }
        let mse = &self.holdout_mse;
        order[..e_n].sort_unstable_by(|&a, &b| mse[a as usize].total_cmp(&mse[b as usize]).then(a.cmp(&b)));
        self.elites = order;
    }

    /// Fills `out` with one elite per row, uniformly over the elite set.
    pub fn draw_elites(&self, rng: &mut Rng, out: &mut [u8]) {
        let el = self.elites();
        for o in out.iter_mut() {
            *o = el[rng.index(el.len())];
        }
    }

    /// Stages `norm([s, a])` for `n` rows into `x`.
    fn normalise_rows(mu: &[f32], sd: &[f32], d: usize, s: &[f32], a: &[f32], n: usize, x: &mut [f32]) {
        let inp = mu.len();
        let k = inp - d;
        for r in 0..n {
            let xr = &mut x[r * inp..(r + 1) * inp];
            for j in 0..d {
                xr[j] = (s[r * d + j] - mu[j]) / sd[j];
            }
            for j in 0..k {
                xr[d + j] = (a[r * k + j] - mu[d + j]) / sd[d + j];
            }
        }
    }

    /// One imagined step for `n` rows: `s_next = s + μ_e(norm([s, a]))` with `e =
    /// member_of_row[r]`, only that member evaluated for each row. The activations stay in
    /// imagination slot `slot` for [`WorldModel::imagine_backward`].
    ///
    /// Panics (programming errors) if `slot ≥ imagine_slots`, `n > imagine_rows`, a member is
    /// out of range or a slice length is not `n × width`.
    pub fn imagine_forward(
        &mut self,
        slot: usize,
        s: &[f32],
        a: &[f32],
        member_of_row: &[u8],
        n: usize,
        s_next: &mut [f32],
    ) {
        let (d, k, inp) = (self.sizes.obs, self.sizes.act, self.sizes.inputs());
        assert!(
            slot < self.sizes.imagine_slots,
            "WorldModel: imagination slot {slot} of {}",
            self.sizes.imagine_slots
        );
        assert!(n <= self.sizes.imagine_rows, "WorldModel: {n} rows exceed {}", self.sizes.imagine_rows);
        assert!(
            s.len() == n * d && a.len() == n * k && s_next.len() == n * d,
            "WorldModel::imagine_forward: slice lengths for {n} rows"
        );
        WorldModel::normalise_rows(&self.mu, &self.sd, d, s, a, n, &mut self.scratch.ix);
        // Only the means: the log-variances are not used in imagination.
        let out = &mut self.scratch.iout[..n * d];
        self.ens.forward_routed_head(1 + slot, &self.scratch.ix[..n * inp], member_of_row, n, d, out);
        for r in 0..n {
            for j in 0..d {
                s_next[r * d + j] = s[r * d + j] + out[r * d + j];
            }
        }
    }

    /// Back-propagates `d_s_next` = dL/dŝ' through the step in imagination slot `slot`:
    /// **adds** dL/ds (the identity path plus the path through the network and the scaler)
    /// to `d_s` and **writes** dL/da to `d_a`. No parameter gradient is formed.
    pub fn imagine_backward(&mut self, slot: usize, d_s_next: &[f32], d_s: &mut [f32], d_a: &mut [f32]) {
        let (d, k, inp) = (self.sizes.obs, self.sizes.act, self.sizes.inputs());
        assert!(
            slot < self.sizes.imagine_slots,
            "WorldModel: imagination slot {slot} of {}",
            self.sizes.imagine_slots
        );
        let n = d_s_next.len() / d;
        assert!(
            d_s_next.len() == n * d
                && d_s.len() == n * d
                && d_a.len() == n * k
                && n <= self.sizes.imagine_rows,
            "WorldModel::imagine_backward: slice lengths"
        );
        let dx = &mut self.scratch.d_input[..n * inp];
        self.ens.backward_routed(1 + slot, d_s_next, Some(dx), false);
        for r in 0..n {
            for j in 0..d {
                d_s[r * d + j] += d_s_next[r * d + j] + dx[r * inp + j] / self.sd[j];
            }
            for j in 0..k {
                d_a[r * k + j] = dx[r * inp + d + j] / self.sd[d + j];
            }
        }
    }

    /// `s_next = s + μ_member(norm([s, a]))` for `n ≤` [`WorldModel::predict_rows`] rows,
    /// through member `member` alone (evaluation; uses the training slot).
    pub fn predict_member(&mut self, member: usize, s: &[f32], a: &[f32], n: usize, s_next: &mut [f32]) {
        let (d, k, inp) = (self.sizes.obs, self.sizes.act, self.sizes.inputs());
        assert!(n <= self.sizes.rows0, "WorldModel::predict_member: {n} rows exceed {}", self.sizes.rows0);
        assert!(
            s.len() == n * d && a.len() == n * k && s_next.len() == n * d,
            "WorldModel::predict_member: slice lengths for {n} rows"
        );
        WorldModel::normalise_rows(&self.mu, &self.sd, d, s, a, n, &mut self.scratch.x);
        let out = self.ens.forward_member(member, 0, &self.scratch.x[..n * inp], n);
        for r in 0..n {
            for j in 0..d {
                s_next[r * d + j] = s[r * d + j] + out[r * 2 * d + j];
            }
        }
    }
}

/// `(median, best)` wall-clock milliseconds of one training minibatch (staging from the
/// buffer, the routed forward of `members × batch` rows, the Gaussian NLL, the backward pass
/// and the Adam step), single thread, for a model of `cfg` over `obs_dim` states and
/// `action_dim` actions: `reps` timed repeats of about 4 ms each (at least one minibatch)
/// after one warm-up minibatch. On a loaded machine the best repeat estimates the code's own
/// speed, the median what the machine delivers.
#[cfg(feature = "bench")]
pub fn bench_minibatch(cfg: &WorldModelConfig, obs_dim: usize, action_dim: usize, reps: usize) -> (f64, f64) {
    let mut c = cfg.clone();
    c.capacity = 4 * c.batch + 4;
    c.schedule = WmSchedule::Budget { epochs: 1, samples: c.capacity };
    let mut rng = Rng::stream(11, "bench.world_model");
    let mut wm = WorldModel::new(&c, obs_dim, action_dim, 0, 0, &mut rng);
    let mut s = vec![0.0f32; obs_dim];
    let mut a = vec![0.0f32; action_dim];
    let mut s2 = vec![0.0f32; obs_dim];
    for _ in 0..c.capacity {
        s.iter_mut().for_each(|v| *v = rng.range_f32(-1.0, 1.0));
        a.iter_mut().for_each(|v| *v = rng.range_f32(-1.0, 1.0));
        for (j, v) in s2.iter_mut().enumerate() {
            *v = s[j] + 0.1 * a[j % action_dim] + 0.01 * rng.range_f32(-1.0, 1.0);
        }
        let _ = wm.add(&s, &a, &s2);
    }
    // Draw the data set, fit the scaler and permute, up to the epoch's first minibatch.
    let mut shuffle = Rng::stream(12, "bench.world_model.shuffle");
    wm.begin_refit();
    while !matches!(wm.refit.step, RefitStep::Batch { .. }) {
        let _ = wm.refit(&mut 1, &mut rng, &mut shuffle);
    }
    let n_train = wm.n_data - wm.n_hold;
    let batch = c.batch.min(n_train);
    let t0 = std::time::Instant::now();
    std::hint::black_box(wm.minibatch(0, batch, n_train));
    let once = t0.elapsed().as_secs_f64().max(1e-9);
    let iters = ((0.004 / once) as usize).max(1);
    let mut times = Vec::with_capacity(reps.max(1));
    for _ in 0..reps.max(1) {
        let t = std::time::Instant::now();
        for _ in 0..iters {
            std::hint::black_box(wm.minibatch(0, batch, n_train));
        }
        times.push(t.elapsed().as_secs_f64() * 1e3 / iters as f64);
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[0])
}

/// The ensemble, the transition ring, the scaler, the last refit's data split, elites and
/// holdout errors. The refit in progress is not part of it: state is saved between updates.
impl Persist for WorldModel {
    fn save(&self, w: &mut Writer<'_>) {
        self.ens.save(w);
        self.ring.save(w);
        self.mu.save(w);
        self.sd.save(w);
        self.data.save(w);
        w.u64(self.n_data as u64);
        w.u64(self.n_hold as u64);
        self.elites.save(w);
        self.holdout_mse.save(w);
        self.trained.save(w);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        self.ens.load(r)?;
        self.ring.load(r)?;
        self.mu.load(r)?;
        self.sd.load(r)?;
        r.u32s_at_most(&mut self.data, (self.ring.capacity() - 1) as u32)?;
        let n_data = r.usize_at_most(self.sizes.data_max)?;
        let n_hold = r.usize_at_most(n_data)?;
        let mut elites = [0u8; MAX_MEMBERS];
        r.local(&mut elites)?;
        if elites.iter().take(self.sizes.n_elites).any(|&e| e as usize >= self.sizes.members) {
            return Err(r.error("an elite is not a member of this ensemble"));
        }
        let mut mse = [0f32; MAX_MEMBERS];
        r.local(&mut mse)?;
        let trained = r.bool()?;
        if r.applying() {
            (self.n_data, self.n_hold, self.elites, self.holdout_mse, self.trained) =
                (n_data, n_hold, elites, mse, trained);
        }
        Ok(())
    }
}

impl WorldModel {
    /// Bytes of the [`Persist`] form (`light`: without the transition ring; `ring_len`:
    /// transitions held).
    pub fn persist_bytes(
        cfg: &WorldModelConfig,
        obs_dim: usize,
        action_dim: usize,
        light: bool,
        ring_len: usize,
    ) -> usize {
        let z = Sizes::new(cfg, obs_dim, action_dim, 0, 0);
        let net = z.net_sizes(&cfg.hidden).param_count() * cfg.members;
        let ring = if light { 0 } else { 24 + slice_bytes(ring_len * (2 * obs_dim + action_dim), 4) };
        slice_bytes(3 * net, 4)
            + 8
            + ring
            + 2 * slice_bytes(z.inputs(), 4)
            + slice_bytes(z.data_max, 4)
            + 16
            + MAX_MEMBERS * 5
            + 1
    }

    /// Transitions in the ring.
    pub fn transitions_held(&self) -> usize {
        self.ring.len()
    }
}

impl WorldModel {
    /// Writes what imagined rollouts need: the members' parameters, the scaler, the elites and
    /// whether the model is trained.
    pub fn save_policy(&self, w: &mut Writer<'_>) {
        self.ens.save_params(w);
        self.mu.save(w);
        self.sd.save(w);
        self.elites.save(w);
        self.trained.save(w);
    }

    /// Reads what [`WorldModel::save_policy`] wrote.
    pub fn load_policy(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        self.ens.load_params(r)?;
        self.mu.load(r)?;
        self.sd.load(r)?;
        let mut elites = [0u8; MAX_MEMBERS];
        r.local(&mut elites)?;
        if elites.iter().take(self.sizes.n_elites).any(|&e| e as usize >= self.sizes.members) {
            return Err(r.error("an elite is not a member of this ensemble"));
        }
        let trained = r.bool()?;
        r.set(&mut self.elites, elites);
        r.set(&mut self.trained, trained);
        Ok(())
    }
}
