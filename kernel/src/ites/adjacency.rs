//! The adjacency network of HRAC as ITES uses it (docs/reference-notes.md#adjacency): discretised
//! cells, a persistent adjacency matrix, a trajectory buffer, the A-net with its contrastive
//! loss, and the manager's adjacency loss.
//!
//! - A cell is `round(ag · discretization)` per goal dimension (NumPy's round half to even,
//!   computed in `f64`), an integer tuple. Cells get indices in discovery order and live in a
//!   fixed-capacity open-addressing table (`max_cells` cells); the table is only probed,
//!   never iterated, so nothing depends on hash order.
//! - The adjacency matrix is a persistent symmetric `u8` matrix of `max_cells²` entries,
//!   initialised to the identity.
//! - The trajectory buffer holds at most `trajectory_capacity` achieved goals in total
//!   (each episode's `ag_0` included), episodes delimited. The reference never checks its
//!   capacity; here, **once the buffer is full, recording stops until the next refresh**:
//!   further achieved goals (and episodes begun meanwhile) are dropped and counted in
//!   [`AdjReport::dropped_steps`]. The episodes kept are the earliest ones, intact except
//!   the one that was being recorded when the buffer filled (truncated).
//! - [`Adjacency::update_and_train`] marks, for every stored trajectory, every `i` and every
//!   `j` in `1 … min(c, len − i) − 1`, `adj[cell_i, cell_{i+j}] = adj[cell_{i+j}, cell_i] = 1`
//!   (cells looked up, and registered when new, in the reference's order: `cell_i`, then
//!   `cell_{i+j}`); when the table is full, pairs involving an unregistered cell are skipped
//!   and counted. It then clears the buffer and trains the A-net (`goal_dim → hidden (ReLU)
//!   → embedding`, linear output, PyTorch init, Adam `cfg.lr` without decay, one optimiser
//!   for the whole run) for `cfg.epochs` epochs over every unordered pair `i < j` of explored
//!   cells, input `cell / discretization`, label `adj[i][j]`, a fresh shuffle per epoch and
//!   batches of `cfg.batch` (the last one smaller), with the contrastive loss
//!   `mean(label·max(0, d − m⁺)) + mean((1 − label)·max(0, m⁻ − d))`,
//!   `d = √(Σ(e_x − e_y)² + 1e-12)`.
//! - [`Adjacency::manager_loss`] is `mean(max(0, ‖A(ag) − A(ag + u) + 1e-6‖₂ − (m⁺ + m⁻)/2))`
//!   (PyTorch's `pairwise_distance`), with dL/du through A and no parameter gradient
//!   (docs/reference-notes.md#same-maths-less-work).
//!
//! Random streams: weights from `init.adjacency`, shuffles from `adjacency.shuffle`.
//! Nothing allocates after [`Adjacency::new`].

use super::config::AdjacencyConfig;
use super::error::Error;
use crate::math::Rng;
use crate::math::persist::{Persist, PersistError, Reader, Writer, slice_bytes};
use crate::nn::optim::digest_continue;
use crate::nn::{Activation, AdamConfig, Mlp, MlpSizes, MlpSpec, OutAct};

/// Training slots of the A-net (the two sides of a pair) and manager slots.
const SLOT_X: usize = 0;
const SLOT_Y: usize = 1;
const SLOT_AG: usize = 2;
const SLOT_SG: usize = 3;

/// The largest goal size (the configuration's bound on `task.goal_dim`).
pub const MAX_GOAL_DIM: usize = 64;

/// PyTorch's `pairwise_distance` epsilon (added to the difference).
const PAIRWISE_EPS: f32 = 1e-6;
/// The contrastive loss's epsilon (added under the square root).
const CONTRASTIVE_EPS: f32 = 1e-12;

/// What [`Adjacency::update_and_train`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AdjReport {
    /// Trajectories and achieved goals consumed from the buffer.
    pub trajectories: usize,
    pub steps: usize,
    /// Cells registered by this update, and explored cells in total.
    pub new_cells: usize,
    pub cells: usize,
    /// Off-diagonal matrix entries (unordered pairs) newly set to 1.
    pub new_edges: usize,
    /// Pair markings skipped because a cell did not fit in the full cell table.
    pub dropped_pairs: usize,
    /// Achieved goals not recorded since the last refresh because the buffer was full.
    pub dropped_steps: usize,
    /// Unordered cell pairs trained on per epoch (`cells·(cells − 1)/2`).
    pub pairs: usize,
    /// Adam steps taken by this call.
    pub batches: usize,
    /// Mean batch loss of the first and of the last epoch (0 without training).
    pub first_epoch_loss: f32,
    pub last_epoch_loss: f32,
}

/// The adjacency state and network. See the module docs.
#[derive(Clone, Debug)]
pub struct Adjacency {
    goal_dim: usize,
    max_cells: usize,
    discretization: f32,
    margin_pos: f32,
    margin_neg: f32,
    epochs: usize,
    batch: usize,
    query_rows: usize,
    adam: AdamConfig,
    net: Mlp,
    /// Cell coordinates in discovery order (`max_cells × goal_dim`).
    coords: Vec<i32>,
    /// The network input of each cell (`coords / discretization`).
    cell_x: Vec<f32>,
    n_cells: usize,
    /// Open-addressing table: `cell index + 1`, 0 = empty; a power of two ≥ 2·max_cells.
    table: Vec<u32>,
    adj: Vec<u8>,
    /// Achieved goals (`trajectory_capacity × goal_dim`) and episode starts.
    traj: Vec<f32>,
    traj_len: usize,
    starts: Vec<u32>,
    n_traj: usize,
    /// Whether `push` appends to the last episode (false: not begun, or the buffer filled).
    recording: bool,
    dropped_steps: usize,
    /// The refresh in progress (its permutation is `scratch.perm`).
    refresh: Refresh,
    // Scratch.
    scratch: Scratch,
}

/// Pairs of an epoch's permutation built or shuffled per unit of refresh work.
pub const PREP_CHUNK: usize = 1 << 15;

/// Where a refresh stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RefreshStep {
    Idle,
    /// Marking trajectory `t` (past the last: clearing the buffer).
    Mark {
        t: usize,
    },
    /// Building the epoch's pair list from row `i` on, `k` pairs written.
    Build {
        i: usize,
        k: usize,
    },
    /// Shuffling it (Fisher–Yates, `next` pairs still to place).
    Permute {
        next: usize,
    },
    /// The epoch's minibatch starting at pair `chunk_start`.
    Batch {
        chunk_start: usize,
    },
    Done,
}

/// A refresh's progress.
#[derive(Clone, Copy, Debug)]
struct Refresh {
    step: RefreshStep,
    c: usize,
    epoch: usize,
    sum: f64,
    batches: usize,
    rep: AdjReport,
}

/// The adjacency module's per-call buffers (nothing in them outlives a call).
#[derive(Clone, Debug)]
struct Scratch {
    /// Scratch: cell index of each step of one trajectory (`u32::MAX`: not registered).
    step_cells: Vec<u32>,
    /// Packed pairs `i << 16 | j` (`i < j`), shuffled per epoch.
    perm: Vec<u32>,
    labels: Vec<f32>,
    /// Per-row dL/d(embedding) of the two sides (training), `de_y` also for the manager.
    de_x: Vec<f32>,
    de_y: Vec<f32>,
    /// Manager query: `ag + u`.
    xq: Vec<f32>,
}

fn spec(cfg: &AdjacencyConfig, goal_dim: usize) -> MlpSpec {
    MlpSpec::new(goal_dim, &cfg.hidden, cfg.embedding)
}

/// The sizes of [`spec`], formed without allocating.
fn net_sizes(cfg: &AdjacencyConfig, goal_dim: usize) -> MlpSizes<'_> {
    MlpSizes {
        inputs: goal_dim,
        hidden: &cfg.hidden,
        outputs: cfg.embedding,
        hidden_aux: Activation::Relu.needs_aux(),
        out_aux: OutAct::Identity.needs_aux(),
        scales: 0,
    }
}

fn table_capacity(max_cells: usize) -> usize {
    (2 * max_cells).next_power_of_two()
}

fn max_pairs(max_cells: usize) -> usize {
    max_cells * (max_cells - 1) / 2
}

/// NumPy's `round` (half to even) of `v · k`, in `f64`, saturated to `i32` (NaN → 0).
fn discretize(v: f32, k: f32) -> i32 {
    (v as f64 * k as f64).round_ties_even() as i32
}

fn hash_cell(c: &[i32]) -> u64 {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    for &v in c {
        for b in v.to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01B3);
        }
    }
    h ^ (h >> 29)
}

impl Adjacency {
    /// An adjacency module for goals of `goal_dim` values whose manager queries have at most
    /// `max_query_rows` rows. A-net weights are drawn from `rng` (`init.adjacency`).
    ///
    /// The configuration is assumed validated (`max_cells` in `[2, 20 000]`, so a pair packs
    /// into a `u32`; `goal_dim ≤` [`MAX_GOAL_DIM`]); invalid sizes are programming errors and
    /// panic.
    pub fn new(cfg: &AdjacencyConfig, goal_dim: usize, max_query_rows: usize, rng: &mut Rng) -> Adjacency {
        assert!(goal_dim > 0 && max_query_rows > 0, "Adjacency: zero goal size or query rows");
        assert!(goal_dim <= MAX_GOAL_DIM, "Adjacency: goal_dim above {MAX_GOAL_DIM}");
        assert!((2..=65_536).contains(&cfg.max_cells), "Adjacency: max_cells outside [2, 65536]");
        assert!(cfg.batch > 0 && cfg.trajectory_capacity > 0, "Adjacency: zero batch or capacity");
        let spec = spec(cfg, goal_dim);
        let net = Mlp::with_slot_rows(&spec, &[cfg.batch, cfg.batch, max_query_rows, max_query_rows], rng);
        let mc = cfg.max_cells;
        let mut adj = vec![0u8; mc * mc];
        for i in 0..mc {
            adj[i * mc + i] = 1;
        }
        let e = cfg.embedding;
        Adjacency {
            goal_dim,
            max_cells: mc,
            discretization: cfg.discretization,
            margin_pos: cfg.margin_pos,
            margin_neg: cfg.margin_neg,
            epochs: cfg.epochs,
            batch: cfg.batch,
            query_rows: max_query_rows,
            adam: AdamConfig::new(cfg.lr as f64),
            net,
            coords: vec![0; mc * goal_dim],
            cell_x: vec![0.0; mc * goal_dim],
            n_cells: 0,
            table: vec![0; table_capacity(mc)],
            adj,
            traj: vec![0.0; cfg.trajectory_capacity * goal_dim],
            traj_len: 0,
            starts: vec![0; cfg.trajectory_capacity],
            n_traj: 0,
            recording: false,
            dropped_steps: 0,
            refresh: Refresh {
                step: RefreshStep::Idle,
                c: 0,
                epoch: 0,
                sum: 0.0,
                batches: 0,
                rep: AdjReport::default(),
            },
            scratch: Scratch {
                step_cells: vec![0; cfg.trajectory_capacity],
                perm: vec![0; max_pairs(mc)],
                labels: vec![0.0; cfg.batch],
                de_x: vec![0.0; cfg.batch.max(max_query_rows) * e],
                de_y: vec![0.0; cfg.batch.max(max_query_rows) * e],
                xq: vec![0.0; max_query_rows * goal_dim],
            },
        }
    }

    /// Heap bytes [`Adjacency::new`] allocates, computed without allocating.
    pub fn memory_bytes(cfg: &AdjacencyConfig, goal_dim: usize, max_query_rows: usize) -> usize {
        let net = net_sizes(cfg, goal_dim);
        let mc = cfg.max_cells;
        let cap = cfg.trajectory_capacity;
        let wide = cfg.batch.max(max_query_rows);
        let (f, u) = (size_of::<f32>(), size_of::<u32>());
        Mlp::memory_bytes_of(&net, 4, wide, 2 * cfg.batch + 2 * max_query_rows)
            + mc * goal_dim * (size_of::<i32>() + f)
            + table_capacity(mc) * u
            + mc * mc
            + cap * goal_dim * f
            + cap * u
            + cap * u
            + max_pairs(mc) * u
            + cfg.batch * f
            + 2 * wide * cfg.embedding * f
            + max_query_rows * goal_dim * f
    }

    /// Explored cells.
    pub fn cells(&self) -> usize {
        self.n_cells
    }

    /// The integer coordinates of cell `i` (discovery order).
    pub fn cell(&self, i: usize) -> &[i32] {
        assert!(i < self.n_cells, "Adjacency: cell {i} out of {}", self.n_cells);
        &self.coords[i * self.goal_dim..(i + 1) * self.goal_dim]
    }

    /// The index of the cell of achieved goal `ag`, if explored.
    pub fn cell_of(&self, ag: &[f32]) -> Option<usize> {
        assert_eq!(ag.len(), self.goal_dim, "Adjacency::cell_of: wrong length");
        let mut c = [0i32; MAX_GOAL_DIM];
        let c = &mut c[..self.goal_dim];
        for (o, &v) in c.iter_mut().zip(ag) {
            *o = discretize(v, self.discretization);
        }
        self.find(c).ok()
    }

    /// The matrix entry `adj[i][j]` (`i, j < max_cells`).
    pub fn adjacent(&self, i: usize, j: usize) -> u8 {
        self.adj[i * self.max_cells + j]
    }

    /// The cell-table capacity.
    pub fn max_cells(&self) -> usize {
        self.max_cells
    }

    /// Achieved goals held in the trajectory buffer, and episodes.
    pub fn buffered(&self) -> (usize, usize) {
        (self.traj_len, self.n_traj)
    }

    /// The A-net (read-only).
    pub fn net(&self) -> &Mlp {
        &self.net
    }

    /// The slot of `c` in the table: `Ok(index)` if present, `Err(table position)` if not.
    fn find(&self, c: &[i32]) -> Result<usize, usize> {
        let mask = self.table.len() - 1;
        let gd = self.goal_dim;
        let mut h = hash_cell(c) as usize & mask;
        loop {
            let v = self.table[h];
            if v == 0 {
                return Err(h);
            }
            let i = (v - 1) as usize;
            if &self.coords[i * gd..(i + 1) * gd] == c {
                return Ok(i);
            }
            h = (h + 1) & mask;
        }
    }

    /// The index of cell `c`, registering it when new; `None` when the table is full.
    fn intern(&mut self, c: &[i32], new_cells: &mut usize) -> Option<u32> {
        match self.find(c) {
            Ok(i) => Some(i as u32),
            Err(pos) => {
                if self.n_cells == self.max_cells {
                    return None;
                }
                let i = self.n_cells;
                let gd = self.goal_dim;
                self.coords[i * gd..(i + 1) * gd].copy_from_slice(c);
                let k = self.discretization as f64;
                for (x, &v) in self.cell_x[i * gd..(i + 1) * gd].iter_mut().zip(c) {
                    *x = (v as f64 / k) as f32;
                }
                self.table[pos] = i as u32 + 1;
                self.n_cells += 1;
                *new_cells += 1;
                Some(i as u32)
            }
        }
    }

    fn check(&self, ag: &[f32]) -> Result<(), Error> {
        if ag.len() != self.goal_dim {
            return Err(Error::WrongLength {
                what: "adjacency achieved goal",
                expected: self.goal_dim,
                got: ag.len(),
            });
        }
        Ok(())
    }

    fn record(&mut self, ag: &[f32]) {
        let cap = self.starts.len();
        if self.traj_len == cap {
            self.recording = false;
            self.dropped_steps += 1;
            return;
        }
        let gd = self.goal_dim;
        self.traj[self.traj_len * gd..(self.traj_len + 1) * gd].copy_from_slice(ag);
        self.traj_len += 1;
    }

    /// Starts a new episode in the trajectory buffer with its first achieved goal `ag0`
    /// (dropped and counted when the buffer is full; the episode's later goals too).
    pub fn begin_trajectory(&mut self, ag0: &[f32]) -> Result<(), Error> {
        self.check(ag0)?;
        if self.traj_len == self.starts.len() {
            self.recording = false;
            self.dropped_steps += 1;
            return Ok(());
        }
        self.starts[self.n_traj] = self.traj_len as u32;
        self.n_traj += 1;
        self.recording = true;
        self.record(ag0);
        Ok(())
    }

    /// Appends an achieved goal to the current episode (dropped and counted when the buffer
    /// is full or no episode was begun).
    pub fn push(&mut self, ag: &[f32]) -> Result<(), Error> {
        self.check(ag)?;
        if !self.recording {
            self.dropped_steps += 1;
            return Ok(());
        }
        self.record(ag);
        Ok(())
    }

    /// The adjacency refresh: marks the matrix from every stored trajectory with manager
    /// period `c`, clears the buffer, then trains the A-net with shuffles from `rng`
    /// (`adjacency.shuffle`). See the module docs. The same as [`Adjacency::begin_update`]
    /// followed by [`Adjacency::update`] with an unbounded budget.
    pub fn update_and_train(&mut self, c: usize, rng: &mut Rng) -> AdjReport {
        self.begin_update(c);
        let mut budget = u64::MAX;
        loop {
            if let Some(rep) = self.update(&mut budget, rng) {
                return rep;
            }
        }
    }

    /// Starts a refresh with manager period `c`, to be worked through by
    /// [`Adjacency::update`]. Until it is finished nothing may be pushed.
    pub fn begin_update(&mut self, c: usize) {
        let rep = AdjReport {
            trajectories: self.n_traj,
            steps: self.traj_len,
            dropped_steps: self.dropped_steps,
            ..AdjReport::default()
        };
        self.refresh = Refresh { step: RefreshStep::Mark { t: 0 }, c, epoch: 0, sum: 0.0, batches: 0, rep };
    }

    /// Whether a refresh is in progress.
    pub fn update_pending(&self) -> bool {
        self.refresh.step != RefreshStep::Idle
    }

    /// Works on the refresh in progress for at most `budget` units, taking them from
    /// `budget`: a unit is one trajectory marked, one Adam step of the A-net, or
    /// [`PREP_CHUNK`] pairs of an epoch's permutation built or shuffled. Returns the report
    /// when the refresh is finished. However the work is split, the result is the same bits.
    pub fn update(&mut self, budget: &mut u64, rng: &mut Rng) -> Option<AdjReport> {
        while *budget > 0 {
            let np = self.n_cells * self.n_cells.saturating_sub(1) / 2;
            match self.refresh.step {
                RefreshStep::Idle => return None,
                RefreshStep::Done => {
                    self.refresh.step = RefreshStep::Idle;
                    return Some(self.refresh.rep);
                }
                RefreshStep::Mark { t } if t < self.n_traj => {
                    *budget -= 1;
                    let mut rep = self.refresh.rep;
                    self.mark_trajectory(t, self.refresh.c, &mut rep);
                    self.refresh.rep = rep;
                    self.refresh.step = RefreshStep::Mark { t: t + 1 };
                }
                RefreshStep::Mark { .. } => {
                    self.traj_len = 0;
                    self.n_traj = 0;
                    self.recording = false;
                    self.dropped_steps = 0;
                    let r = &mut self.refresh;
                    r.rep.cells = self.n_cells;
                    if self.n_cells >= 2 {
                        r.rep.pairs = np;
                    }
                    r.step = if self.n_cells < 2 || self.epochs == 0 {
                        RefreshStep::Done
                    } else {
                        RefreshStep::Build { i: 0, k: 0 }
                    };
                }
                RefreshStep::Build { i, k } => {
                    *budget -= 1;
                    let n = self.n_cells;
                    let (mut i, mut k) = (i, k);
                    let stop = k + PREP_CHUNK;
                    while i < n && k < stop {
                        for j in i + 1..n {
                            self.scratch.perm[k] = ((i as u32) << 16) | j as u32;
                            k += 1;
                        }
                        i += 1;
                    }
                    self.refresh.step =
                        if i < n { RefreshStep::Build { i, k } } else { RefreshStep::Permute { next: np } };
                }
                RefreshStep::Permute { next } => {
                    *budget -= 1;
                    let next = rng.shuffle_part(&mut self.scratch.perm[..np], next, PREP_CHUNK);
                    let r = &mut self.refresh;
                    (r.sum, r.batches) = (0.0, 0);
                    r.step = if next > 1 {
                        RefreshStep::Permute { next }
                    } else {
                        RefreshStep::Batch { chunk_start: 0 }
                    };
                }
                RefreshStep::Batch { chunk_start } => {
                    *budget -= 1;
                    let loss = self.pair_batch(chunk_start, np);
                    let r = &mut self.refresh;
                    r.sum += loss as f64;
                    r.batches += 1;
                    r.rep.batches += 1;
                    let next = chunk_start + self.batch;
                    if next < np {
                        r.step = RefreshStep::Batch { chunk_start: next };
                        continue;
                    }
                    let mean = (r.sum / r.batches as f64) as f32;
                    if r.epoch == 0 {
                        r.rep.first_epoch_loss = mean;
                    }
                    r.rep.last_epoch_loss = mean;
                    r.epoch += 1;
                    r.step = if r.epoch < self.epochs {
                        RefreshStep::Build { i: 0, k: 0 }
                    } else {
                        RefreshStep::Done
                    };
                }
            }
        }
        None
    }

    /// The units a refresh still needs (one not yet begun when `begun` is false), counted
    /// with the cells known now (marking can add cells and so pairs).
    pub fn update_units_estimate(&self, begun: bool) -> u64 {
        let n = self.n_cells;
        let np = n * n.saturating_sub(1) / 2;
        let per_epoch =
            if n < 2 { 0 } else { (2 * np.div_ceil(PREP_CHUNK) + np.div_ceil(self.batch)) as u64 };
        let all = per_epoch * self.epochs as u64;
        let r = &self.refresh;
        if !begun {
            return self.n_traj as u64 + all;
        }
        match r.step {
            RefreshStep::Idle | RefreshStep::Done => 0,
            RefreshStep::Mark { t } => self.n_traj.saturating_sub(t) as u64 + all,
            RefreshStep::Build { k, .. } => {
                (per_epoch * (self.epochs - r.epoch) as u64).saturating_sub((k / PREP_CHUNK) as u64)
            }
            RefreshStep::Permute { next } => (per_epoch * (self.epochs - r.epoch) as u64)
                .saturating_sub(((np - next) / PREP_CHUNK + np.div_ceil(PREP_CHUNK)) as u64),
            RefreshStep::Batch { chunk_start } => (per_epoch * (self.epochs - r.epoch) as u64)
                .saturating_sub((2 * np.div_ceil(PREP_CHUNK) + chunk_start / self.batch) as u64),
        }
    }

    /// Marks the pairs of trajectory `t` (module docs).
    fn mark_trajectory(&mut self, t: usize, c: usize, rep: &mut AdjReport) {
        let gd = self.goal_dim;
        let mc = self.max_cells;
        const UNSEEN: u32 = u32::MAX - 1;
        const DROPPED: u32 = u32::MAX;
        let a = self.starts[t] as usize;
        let b = if t + 1 < self.n_traj { self.starts[t + 1] as usize } else { self.traj_len };
        let len = b - a;
        self.scratch.step_cells[..len].fill(UNSEEN);
        for i in 0..len {
            for j in 1..c.min(len - i) {
                let mut ids = [0u32; 2];
                for (id, s) in ids.iter_mut().zip([a + i, a + i + j]) {
                    let k = s - a;
                    if self.scratch.step_cells[k] == UNSEEN {
                        let mut cell = [0i32; MAX_GOAL_DIM];
                        let cell = &mut cell[..gd];
                        for (o, &v) in cell.iter_mut().zip(&self.traj[s * gd..(s + 1) * gd]) {
                            *o = discretize(v, self.discretization);
                        }
                        let r = self.intern(cell, &mut rep.new_cells);
                        self.scratch.step_cells[k] = r.unwrap_or(DROPPED);
                    }
                    *id = self.scratch.step_cells[k];
                }
                if ids[0] == DROPPED || ids[1] == DROPPED {
                    rep.dropped_pairs += 1;
                    // A cell that did not fit may fit later only if the table grows,
                    // which it never does: the lookup result stays valid.
                    continue;
                }
                let (p, q) = (ids[0] as usize, ids[1] as usize);
                if p != q && self.adj[p * mc + q] == 0 {
                    rep.new_edges += 1;
                }
                self.adj[p * mc + q] = 1;
                self.adj[q * mc + p] = 1;
            }
        }
    }

    /// One Adam step of the A-net on the pairs `perm[chunk_start ..]` of the epoch's
    /// permutation (at most a batch, `np` pairs in all); returns the batch's loss.
    fn pair_batch(&mut self, chunk_start: usize, np: usize) -> f32 {
        let (gd, e, mc) = (self.goal_dim, self.net.outputs(), self.max_cells);
        let nb = self.batch.min(np - chunk_start);
        let pairs = &self.scratch.perm[chunk_start..chunk_start + nb];
        {
            let x = self.net.input_mut(SLOT_X, nb);
            for (row, &pk) in x.chunks_exact_mut(gd).zip(pairs) {
                let i = (pk >> 16) as usize;
                row.copy_from_slice(&self.cell_x[i * gd..(i + 1) * gd]);
            }
        }
        {
            let y = self.net.input_mut(SLOT_Y, nb);
            for (row, &pk) in y.chunks_exact_mut(gd).zip(pairs) {
                let j = (pk & 0xFFFF) as usize;
                row.copy_from_slice(&self.cell_x[j * gd..(j + 1) * gd]);
            }
        }
        for (l, &pk) in self.scratch.labels.iter_mut().zip(pairs) {
            let (i, j) = ((pk >> 16) as usize, (pk & 0xFFFF) as usize);
            *l = self.adj[i * mc + j] as f32;
        }
        self.net.forward_staged(SLOT_X, nb);
        self.net.forward_staged(SLOT_Y, nb);
        let loss = contrastive(
            self.net.output(SLOT_X),
            self.net.output(SLOT_Y),
            &self.scratch.labels[..nb],
            self.margin_pos,
            self.margin_neg,
            e,
            &mut self.scratch.de_x[..nb * e],
            &mut self.scratch.de_y[..nb * e],
        );
        self.net.zero_grad();
        self.net.backward(SLOT_X, &self.scratch.de_x[..nb * e], None, true);
        self.net.backward(SLOT_Y, &self.scratch.de_y[..nb * e], None, true);
        self.net.adam_step(&self.adam);
        loss
    }

    /// The embedding `A(x)` of one goal-space point (`goal_dim` values) into `out`
    /// (`embedding` values), computed in a manager slot.
    pub fn embed(&mut self, x: &[f32], out: &mut [f32]) {
        assert_eq!(x.len(), self.goal_dim, "Adjacency::embed: wrong input length");
        out.copy_from_slice(self.net.forward(SLOT_AG, x, 1));
    }

    /// The manager's adjacency loss over `n` rows, `ag` and `u` both `n × goal_dim`:
    /// `mean(max(0, ‖A(ag) − A(ag + u) + 1e-6‖₂ − (m⁺ + m⁻)/2))`. Writes dL/du to `du`
    /// (`n × goal_dim`) through A, without parameter gradients.
    pub fn manager_loss(&mut self, ag: &[f32], u: &[f32], n: usize, du: &mut [f32]) -> f32 {
        let gd = self.goal_dim;
        assert!(n <= self.query_rows, "Adjacency::manager_loss: {n} rows exceed {}", self.query_rows);
        assert_eq!(
            ag.len(),
            n * gd,
            "Adjacency::manager_loss: ag has {} entries, expected {n} × {gd}",
            ag.len()
        );
        assert_eq!(
            u.len(),
            n * gd,
            "Adjacency::manager_loss: u has {} entries, expected {n} × {gd}",
            u.len()
        );
        assert_eq!(
            du.len(),
            n * gd,
            "Adjacency::manager_loss: du has {} entries, expected {n} × {gd}",
            du.len()
        );
        if n == 0 {
            return 0.0;
        }
        for ((x, &a), &d) in self.scratch.xq[..n * gd].iter_mut().zip(ag).zip(u) {
            *x = a + d;
        }
        self.net.forward(SLOT_AG, ag, n);
        self.net.forward(SLOT_SG, &self.scratch.xq[..n * gd], n);
        let e = self.net.outputs();
        let margin = (self.margin_pos + self.margin_neg) / 2.0;
        let inv_n = (1.0 / n as f64) as f32;
        let (ea, es) = (self.net.output(SLOT_AG), self.net.output(SLOT_SG));
        let mut sum = 0.0f64;
        for r in 0..n {
            let (xa, xs) = (&ea[r * e..(r + 1) * e], &es[r * e..(r + 1) * e]);
            let mut ss = 0.0f32;
            for (&p, &q) in xa.iter().zip(xs) {
                let d = p - q + PAIRWISE_EPS;
                ss += d * d;
            }
            let dist = ss.sqrt();
            let h = dist - margin;
            let g = &mut self.scratch.de_y[r * e..(r + 1) * e];
            if h > 0.0 {
                sum += h as f64;
                // d dist / d A(ag + u) = −(A(ag) − A(ag + u) + eps) / dist.
                let k = -inv_n / dist;
                for ((o, &p), &q) in g.iter_mut().zip(xa).zip(xs) {
                    *o = k * (p - q + PAIRWISE_EPS);
                }
            } else {
                g.fill(0.0);
            }
        }
        self.net.backward(SLOT_SG, &self.scratch.de_y[..n * e], Some(du), false);
        (sum / n as f64) as f32
    }

    /// FNV-1a digest of the A-net state (parameters, Adam moments, step count), the explored
    /// cells and the adjacency matrix rows of the explored cells.
    pub fn digest(&self) -> u64 {
        let mut h = digest_continue(0xCBF2_9CE4_8422_2325, self.net.state());
        h = digest_continue(
            h,
            &[f32::from_bits(self.net.adam_steps() as u32), f32::from_bits(self.n_cells as u32)],
        );
        for &c in &self.coords[..self.n_cells * self.goal_dim] {
            h = digest_continue(h, &[f32::from_bits(c as u32)]);
        }
        let mc = self.max_cells;
        for i in 0..self.n_cells {
            for &v in &self.adj[i * mc..i * mc + self.n_cells] {
                h = digest_continue(h, &[f32::from_bits(v as u32)]);
            }
        }
        h
    }
}

/// The contrastive loss of one batch (module docs) with its gradients with respect to both
/// embeddings (`de_x`, `de_y`, laid out as `ex`, `ey`: `rows × e`). Sums in `f64`.
#[allow(clippy::too_many_arguments)]
fn contrastive(
    ex: &[f32],
    ey: &[f32],
    labels: &[f32],
    margin_pos: f32,
    margin_neg: f32,
    e: usize,
    de_x: &mut [f32],
    de_y: &mut [f32],
) -> f32 {
    let nb = labels.len();
    let inv_n = (1.0 / nb as f64) as f32;
    let mut pos = 0.0f64;
    let mut neg = 0.0f64;
    for r in 0..nb {
        let (x, y) = (&ex[r * e..(r + 1) * e], &ey[r * e..(r + 1) * e]);
        let mut ss = 0.0f32;
        for (&p, &q) in x.iter().zip(y) {
            let d = p - q;
            ss += d * d;
        }
        let dist = (ss + CONTRASTIVE_EPS).sqrt();
        let l = labels[r];
        let hp = dist - margin_pos;
        let hn = margin_neg - dist;
        pos += (l * hp.max(0.0)) as f64;
        neg += ((1.0 - l) * hn.max(0.0)) as f64;
        // PyTorch's clamp(min = 0) passes the gradient where its input is ≥ 0.
        let mut dd = 0.0f32;
        if hp >= 0.0 {
            dd += l * inv_n;
        }
        if hn >= 0.0 {
            dd -= (1.0 - l) * inv_n;
        }
        let k = dd / dist;
        let (gx, gy) = (&mut de_x[r * e..(r + 1) * e], &mut de_y[r * e..(r + 1) * e]);
        for (((gx, gy), &p), &q) in gx.iter_mut().zip(gy.iter_mut()).zip(x).zip(y) {
            let g = k * (p - q);
            *gx = g;
            *gy = -g;
        }
    }
    ((pos + neg) / nb as f64) as f32
}

/// The A-net, the cell table, the adjacency matrix and the trajectories since the last
/// refresh. A refresh in progress is not part of it: state is saved between updates.
impl Persist for Adjacency {
    fn save(&self, w: &mut Writer<'_>) {
        self.net.save(w);
        self.coords.save(w);
        self.cell_x.save(w);
        w.u64(self.n_cells as u64);
        self.table.save(w);
        self.adj.save(w);
        self.traj.save(w);
        w.u64(self.traj_len as u64);
        w.u64(self.n_traj as u64);
        self.starts.save(w);
        self.recording.save(w);
        w.u64(self.dropped_steps as u64);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        let cap = self.starts.len();
        self.net.load(r)?;
        self.coords.load(r)?;
        self.cell_x.load(r)?;
        let n_cells = r.usize_at_most(self.max_cells)?;
        r.u32s_at_most(&mut self.table, n_cells as u32)?;
        r.u8s_at_most(&mut self.adj, 1)?;
        self.traj.load(r)?;
        let traj_len = r.usize_at_most(cap)?;
        let n_traj = r.usize_at_most(cap)?;
        // The open trajectories' starts (those after them are stale and never read).
        r.u32s_where(&mut self.starts, |t, s| t >= n_traj || s as usize <= traj_len)?;
        let recording = r.bool()?;
        let dropped = r.usize()?;
        if r.applying() {
            (self.n_cells, self.traj_len, self.n_traj, self.recording, self.dropped_steps) =
                (n_cells, traj_len, n_traj, recording, dropped);
        }
        Ok(())
    }
}

impl Adjacency {
    /// Bytes of the [`Persist`] form.
    pub fn persist_bytes(cfg: &AdjacencyConfig, goal_dim: usize) -> usize {
        let mc = cfg.max_cells;
        let cap = cfg.trajectory_capacity;
        Mlp::persist_bytes(net_sizes(cfg, goal_dim).param_count())
            + 2 * slice_bytes(mc * goal_dim, 4)
            + 8
            + slice_bytes(table_capacity(mc), 4)
            + slice_bytes(mc * mc, 1)
            + slice_bytes(cap * goal_dim, 4)
            + 8
            + slice_bytes(cap, 4)
            + 8
            + 1
            + 8
    }
}
