//! The manager (high level, docs/reference-notes.md#manager): TD3 over subgoals with the adjacency loss,
//! the cost-model term, a cost critic with a max target and the PID Lagrangian.
//!
//! Per iteration, with a batch of segments `(s, s', ag, ag', g, sg, R, d, C)`:
//!
//! ```text
//! ã'  = clip(π'(s', g) + clip(N(0, σ²), ±c), ±scale)
//! y   = R + γ(1 − d)·min(Q1', Q2')(s', g, ã')                 (Huber, Adam)
//! y_c = C + γ(1 − d)·max(Qc1', Qc2')(s', g, ã')               (Huber, Adam; with Q_c^h)
//! u   = π(s, g)
//! L   = (−mean Q1(s, g, u) + k·L_adj(ag, u) + λ·mean Qc1(s, g, u)) / (1 + λ)
//!       + β_h·mean CM(u + φ(s), s)
//! ```
//!
//! One Adam step on the actor, Polyak updates of every target, then `λ ← PID(J_c)`.

use super::adjacency::Adjacency;
use super::config::{Config, Switches};
use super::cost_model::CostModel;
use crate::math::Rng;
use crate::math::persist::{PersistError, Reader, Writer};
use crate::rl::record::Field;
use crate::rl::td3::core::mean;
use crate::rl::td3::{Actor, Td3Core, Td3Records, Td3Sizes, TwinCritic, add_exploration_noise};

crate::record_layout! {
    /// A manager segment: `[s, s', ag, ag', g, sg, R, done, C]`.
    pub struct ManagerRecord(obs, goal) {
        s: obs,
        s2: obs,
        ag: goal,
        ag2: goal,
        g: goal,
        sg: goal,
        reward: 1,
        done: 1,
        cost: 1,
    }
}

impl Td3Records for ManagerRecord {
    /// `[s, g]`.
    fn policy_inputs(&self) -> usize {
        self.s.len + self.g.len
    }
    fn policy_input(&self, rec: &[f32], row: &mut [f32]) {
        let (s, g) = row.split_at_mut(self.s.len);
        s.copy_from_slice(self.s.of(rec));
        g.copy_from_slice(self.g.of(rec));
    }
    fn next_policy_input(&self, rec: &[f32], row: &mut [f32]) {
        let (s, g) = row.split_at_mut(self.s2.len);
        s.copy_from_slice(self.s2.of(rec));
        g.copy_from_slice(self.g.of(rec));
    }
    fn action(&self) -> Field {
        self.sg
    }
    fn reward(&self) -> Field {
        self.reward
    }
    fn done(&self) -> Field {
        self.done
    }
    fn cost(&self) -> Field {
        self.cost
    }
}

/// A closed manager segment, as [`Manager::store`] keeps it.
#[derive(Clone, Copy, Debug)]
pub struct Segment<'a> {
    /// The state, next state, achieved goals and goal at the segment's start and end.
    pub s: &'a [f32],
    pub s2: &'a [f32],
    pub ag: &'a [f32],
    pub ag2: &'a [f32],
    pub g: &'a [f32],
    /// The subgoal proposed at the start.
    pub sg: &'a [f32],
    /// The segment's scaled reward, whether the episode ended, and its cost.
    pub reward: f32,
    pub done: bool,
    pub cost: f32,
}

/// Losses of one manager training call (means over its iterations).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ManagerReport {
    pub critic_loss: f32,
    pub cost_critic_loss: f32,
    pub actor_loss: f32,
    pub adjacency_loss: f32,
    pub cost_model_term: f32,
}

/// The loss sums of a [`Manager::train`] run split into parts.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct ManagerSums {
    rep: ManagerReport,
    iterations: u32,
}

impl ManagerSums {
    /// The means over the iterations run.
    pub(crate) fn report(&self) -> ManagerReport {
        if self.iterations == 0 {
            return ManagerReport::default();
        }
        let mut rep = self.rep;
        let k = 1.0 / self.iterations as f32;
        rep.critic_loss *= k;
        rep.cost_critic_loss *= k;
        rep.actor_loss *= k;
        rep.adjacency_loss *= k;
        rep.cost_model_term *= k;
        rep
    }
}

/// The scalar settings the manager reads while it runs.
#[derive(Clone, Copy, Debug)]
struct Settings {
    expl_sigma: f64,
    goal_loss_coeff: f32,
    /// β_h, 0 when the variant has no cost-model term.
    beta_cost_model: f32,
}

/// The high-level policy and its learners.
#[derive(Clone, Debug)]
pub struct Manager {
    settings: Settings,
    sw: Switches,
    phi: Vec<usize>,
    scale: Vec<f32>,
    /// State: the replay ring of segments, actor, critics, cost critic and PID.
    td3: Td3Core<ManagerRecord>,
    scratch: Scratch,
}

/// The manager's per-call buffers (nothing in them outlives a call).
#[derive(Clone, Debug)]
struct Scratch {
    /// `[s, g]` of a proposal.
    act_in: Vec<f32>,
    /// The minibatch's `s`, `g`, `ag`.
    s: Vec<f32>,
    g: Vec<f32>,
    ag: Vec<f32>,
    loss: ActorLossScratch,
}

impl Scratch {
    fn new(obs: usize, goal: usize, b: usize) -> Scratch {
        Scratch {
            act_in: vec![0.0; obs + goal],
            s: vec![0.0; b * obs],
            g: vec![0.0; b * goal],
            ag: vec![0.0; b * goal],
            loss: ActorLossScratch::new(b, obs, goal),
        }
    }

    fn memory_bytes(obs: usize, goal: usize, b: usize) -> usize {
        (obs + goal + b * obs + 2 * b * goal) * size_of::<f32>()
            + ActorLossScratch::memory_bytes(b, obs, goal)
    }
}

impl Manager {
    /// The sizes of the manager's TD3 core for `cfg`.
    fn td3_sizes(cfg: &Config) -> Td3Sizes<'_> {
        let (obs, goal) = (cfg.task.obs_dim, cfg.task.goal_dim);
        let m = &cfg.manager.td3;
        Td3Sizes {
            policy_inputs: obs + goal,
            actions: goal,
            hidden: &m.hidden,
            batch: m.batch,
            capacity: m.buffer_capacity,
            record_width: ManagerRecord::new(obs, goal).width(),
            actor_slots: 1,
            untransposed_actor: false,
            cost_critic: cfg.switches().manager_cost_critic,
            // A segment spans the manager period's agent steps.
            record_steps: cfg.manager.period,
        }
    }

    /// The manager of `cfg` (its sizes come from `cfg.task`), initialised from `rng`.
    pub fn new(cfg: &Config, rng: &mut Rng) -> Manager {
        let t = &cfg.task;
        let m = &cfg.manager;
        let sw = cfg.switches();
        let records = ManagerRecord::new(t.obs_dim, t.goal_dim);
        Manager {
            settings: Settings {
                expl_sigma: m.td3.expl_sigma,
                goal_loss_coeff: m.goal_loss_coeff,
                beta_cost_model: if sw.manager_cost_model { m.beta_cost_model } else { 0.0 },
            },
            sw,
            phi: t.goal_in_obs.clone(),
            scale: t.subgoal_scale.clone(),
            td3: Td3Core::new(&Manager::td3_sizes(cfg), &m.td3, &t.subgoal_scale, cfg.pid, records, rng),
            scratch: Scratch::new(t.obs_dim, t.goal_dim, m.td3.batch),
        }
    }

    /// Heap bytes [`Manager::new`] allocates for `cfg`, computed without allocating.
    pub fn memory_bytes(cfg: &Config) -> usize {
        let t = &cfg.task;
        Manager::td3_sizes(cfg).memory_bytes()
            + Scratch::memory_bytes(t.obs_dim, t.goal_dim, cfg.manager.td3.batch)
            + t.goal_dim * (size_of::<usize>() + size_of::<f32>())
    }

    /// λ of the PID Lagrangian (0 without a cost critic).
    pub fn lambda(&self) -> f64 {
        self.td3.lambda()
    }

    /// Segments stored so far.
    pub fn buffer_len(&self) -> usize {
        self.td3.ring.len()
    }

    /// The subgoal for state `s` and goal `g` into `out`: `π(s, g)`, plus `N(0, σ_h²)`
    /// clipped to the subgoal range when exploring.
    pub fn propose(&mut self, s: &[f32], g: &[f32], explore: bool, rng: &mut Rng, out: &mut [f32]) {
        let x = &mut self.scratch.act_in;
        x[..s.len()].copy_from_slice(s);
        x[s.len()..].copy_from_slice(g);
        self.td3.actor.act(x, out);
        if explore {
            add_exploration_noise(out, &self.scale, self.settings.expl_sigma, rng);
        }
    }

    /// Stores one closed segment.
    pub fn store(&mut self, seg: &Segment<'_>) {
        let fields: [&[f32]; 6] = [seg.s, seg.s2, seg.ag, seg.ag2, seg.g, seg.sg];
        self.td3.store_with_outcome(&fields, seg.reward, seg.done, seg.cost);
    }

    /// `iterations` training iterations. `j_c` is the mean cost of the recent episodes.
    pub fn train(
        &mut self,
        iterations: usize,
        rng: &mut Rng,
        cm: Option<&mut CostModel>,
        adj: Option<&mut Adjacency>,
        j_c: f64,
    ) -> ManagerReport {
        let mut sums = ManagerSums::default();
        self.train_part(iterations, rng, cm, adj, j_c, &mut sums);
        sums.report()
    }

    /// `iterations` more iterations of [`Manager::train`], their losses added to `sums`: any
    /// split of a run into parts gives the bits of one call.
    pub(crate) fn train_part(
        &mut self,
        iterations: usize,
        rng: &mut Rng,
        mut cm: Option<&mut CostModel>,
        mut adj: Option<&mut Adjacency>,
        j_c: f64,
        sums: &mut ManagerSums,
    ) {
        if self.td3.ring.is_empty() {
            return;
        }
        let rep = &mut sums.rep;
        for _ in 0..iterations {
            sums.iterations += 1;
            // y = R + γᶜ(1 − d)·min(Q1', Q2')(s', g, ã'), y_c likewise with max (module docs).
            let c = self.td3.critic_step(rng);
            rep.critic_loss += c.critic;
            rep.cost_critic_loss += c.cost_critic;
            if !self.td3.actor_due() {
                continue;
            }
            let l = self.actor_step(cm.as_deref_mut(), adj.as_deref_mut());
            rep.adjacency_loss += l.adjacency;
            rep.cost_model_term += l.cost_model;
            rep.actor_loss += l.loss;
            self.td3.finish_actor_step(j_c);
        }
    }

    /// The actor loss of the module docs on the current minibatch, its gradient added to the
    /// actor's (the actor is not stepped).
    fn actor_step(&mut self, cm: Option<&mut CostModel>, adj: Option<&mut Adjacency>) -> ActorLoss {
        let n = self.td3.rows();
        let rec = self.td3.records;
        let sc = &mut self.scratch;
        self.td3.gather(rec.s, &mut sc.s);
        self.td3.gather(rec.g, &mut sc.g);
        self.td3.gather(rec.ag, &mut sc.ag);
        let (od, gd) = (rec.s.len, rec.g.len);
        let w = LossWeights {
            lambda: self.td3.lambda() as f32,
            goal_loss_coeff: self.settings.goal_loss_coeff,
            beta_cost_model: self.settings.beta_cost_model,
        };
        let core = &mut self.td3;
        actor_loss(
            &mut sc.loss,
            &mut core.actor,
            &mut core.critic,
            core.cost_critic.as_mut(),
            adj,
            if self.sw.manager_cost_model { cm } else { None },
            &sc.s[..n * od],
            &sc.g[..n * gd],
            &sc.ag[..n * gd],
            n,
            &self.phi,
            w,
        )
    }

    /// A digest of every network, optimiser state and the multiplier.
    pub fn digest(&self) -> u64 {
        self.td3.digest_continue(0xCBF2_9CE4_8422_2325)
    }
}

/// Scratch of [`actor_loss`] for batches of up to `n` rows.
#[derive(Clone, Debug)]
pub struct ActorLossScratch {
    u: Vec<f32>,
    du: Vec<f32>,
    dq: Vec<f32>,
    g_abs: Vec<f32>,
    dg: Vec<f32>,
    dp: Vec<f32>,
}

impl ActorLossScratch {
    pub fn new(n: usize, obs: usize, goal: usize) -> ActorLossScratch {
        ActorLossScratch {
            u: vec![0.0; n * goal],
            du: vec![0.0; n * goal],
            dq: vec![0.0; n * (obs + 2 * goal)],
            g_abs: vec![0.0; n * goal],
            dg: vec![0.0; n * goal],
            dp: vec![0.0; n],
        }
    }
    /// Heap bytes [`ActorLossScratch::new`] allocates.
    pub fn memory_bytes(n: usize, obs: usize, goal: usize) -> usize {
        (4 * n * goal + n * (obs + 2 * goal) + n) * size_of::<f32>()
    }
}

/// The weights of the manager's actor loss terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossWeights {
    /// λ of the PID Lagrangian (used with a cost critic).
    pub lambda: f32,
    /// k: weight of the adjacency loss.
    pub goal_loss_coeff: f32,
    /// β_h: weight of the cost-model term.
    pub beta_cost_model: f32,
}

/// The value of the manager's actor loss and its parts.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActorLoss {
    pub loss: f32,
    pub q: f32,
    pub adjacency: f32,
    pub cost_critic: f32,
    pub cost_model: f32,
}

/// The manager's actor loss on `n` rows of states `s`, goals `g`, achieved goals `ag`:
///
/// ```text
/// u = π(s, g)
/// L = (−mean Q1(s, g, u) + k·mean relu(‖A(ag) − A(ag + u)‖ − m) + λ·mean Qc1(s, g, u)) / (1 + λ)
///     + β_h·mean CM(u + φ(s), s)
/// ```
///
/// Terms whose network is `None` are left out. The gradient of `L` is **added** to the
/// actor's parameter gradients; the critics, the A-net and the cost model get none
/// (docs/reference-notes.md#same-maths-less-work). The actor is not stepped.
#[allow(clippy::too_many_arguments)]
pub fn actor_loss(
    sc: &mut ActorLossScratch,
    actor: &mut Actor,
    critic: &mut TwinCritic,
    cost_critic: Option<&mut TwinCritic>,
    adj: Option<&mut Adjacency>,
    cm: Option<&mut CostModel>,
    s: &[f32],
    g: &[f32],
    ag: &[f32],
    n: usize,
    phi: &[usize],
    w: LossWeights,
) -> ActorLoss {
    let gd = phi.len();
    let od = s.len() / n.max(1);
    let inw = od + 2 * gd;
    let mut out = ActorLoss::default();
    let x = actor.input_mut(0, n);
    for r in 0..n {
        x[r * (od + gd)..r * (od + gd) + od].copy_from_slice(&s[r * od..(r + 1) * od]);
        x[r * (od + gd) + od..(r + 1) * (od + gd)].copy_from_slice(&g[r * gd..(r + 1) * gd]);
    }
    let u = actor.forward_staged(0, n);
    sc.u[..n * gd].copy_from_slice(u);
    let norm = 1.0 / (1.0 + w.lambda);
    sc.du[..n * gd].fill(0.0);
    let stage_q = |x: &mut [f32], u: &[f32]| {
        for r in 0..n {
            let row = &mut x[r * inw..(r + 1) * inw];
            row[..od].copy_from_slice(&s[r * od..(r + 1) * od]);
            row[od..od + gd].copy_from_slice(&g[r * gd..(r + 1) * gd]);
            row[od + gd..].copy_from_slice(&u[r * gd..(r + 1) * gd]);
        }
    };

    // (−mean Q1(s, g, u)) / (1 + λ)
    stage_q(critic.input_mut(n), &sc.u[..n * gd]);
    let q = critic.q1_input_grad_staged(n, -norm / n as f32, &mut sc.dq[..n * inw]);
    out.q = mean(q);
    add_action_grad(&mut sc.du[..n * gd], &sc.dq[..n * inw], inw, od + gd, 1.0);
    out.loss = -out.q * norm;

    // k·L_adj(ag, u) / (1 + λ)
    if let Some(a) = adj {
        let l = a.manager_loss(ag, &sc.u[..n * gd], n, &mut sc.dg[..n * gd]);
        let k = w.goal_loss_coeff * norm;
        for (d, &v) in sc.du[..n * gd].iter_mut().zip(&sc.dg[..n * gd]) {
            *d += k * v;
        }
        out.adjacency = l;
        out.loss += k * l;
    }

    // λ·mean Qc1(s, g, u) / (1 + λ)
    if let Some(qc) = cost_critic {
        stage_q(qc.input_mut(n), &sc.u[..n * gd]);
        let v = qc.q1_input_grad_staged(n, w.lambda * norm / n as f32, &mut sc.dq[..n * inw]);
        out.cost_critic = mean(v);
        out.loss += w.lambda * norm * out.cost_critic;
        add_action_grad(&mut sc.du[..n * gd], &sc.dq[..n * inw], inw, od + gd, 1.0);
    }

    // β_h·mean CM(u + φ(s), s)
    if let Some(cm) = cm {
        for r in 0..n {
            for (j, &p) in phi.iter().enumerate() {
                sc.g_abs[r * gd + j] = sc.u[r * gd + j] + s[r * od + p];
            }
        }
        let p = cm.forward(0, &sc.g_abs[..n * gd], s, n);
        out.cost_model = w.beta_cost_model * mean(p);
        sc.dp[..n].fill(w.beta_cost_model / n as f32);
        cm.backward_input(0, &sc.dp[..n], &mut sc.dg[..n * gd], &mut []);
        for (d, &v) in sc.du[..n * gd].iter_mut().zip(&sc.dg[..n * gd]) {
            *d += v;
        }
        out.loss += out.cost_model;
    }
    actor.backward(0, &sc.du[..n * gd], None);
    out
}

/// `du += w·dq[:, from..]` over rows of width `inw`.
fn add_action_grad(du: &mut [f32], dq: &[f32], inw: usize, from: usize, w: f32) {
    let ad = inw - from;
    for (r, d) in du.chunks_exact_mut(ad).enumerate() {
        for (j, v) in d.iter_mut().enumerate() {
            *v += w * dq[r * inw + from + j];
        }
    }
}

crate::persist_fields!(Manager { td3 });

impl Manager {
    /// Bytes of the [`Persist`] form for `cfg` (`light`: without the segment ring).
    pub fn persist_bytes(cfg: &Config, light: bool, ring_len: usize) -> usize {
        Manager::td3_sizes(cfg).persist_bytes(light, ring_len)
    }

    /// Segments in the ring.
    pub fn records_held(&self) -> usize {
        self.td3.ring.len()
    }
}

impl Manager {
    /// Writes what acting needs: the actor's parameters.
    pub fn save_policy(&self, w: &mut Writer<'_>) {
        self.td3.actor.save_policy(w);
    }

    /// Reads what [`Manager::save_policy`] wrote.
    pub fn load_policy(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        self.td3.actor.load_policy(r)
    }
}
