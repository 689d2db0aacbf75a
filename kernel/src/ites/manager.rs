//! The manager (high level, ites-reference §6): TD3 over subgoals with the adjacency loss,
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
use super::config::{Config, ManagerConfig, Switches};
use super::cost_model::CostModel;
use crate::math::Rng;
use crate::nn::AdamConfig;
use crate::rl::td3::{Actor, Reduce, TwinCritic, add_exploration_noise};
use crate::rl::{PidLagrangian, ReplayRing};

/// Losses of one manager training call (means over its iterations).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ManagerReport {
    pub critic_loss: f32,
    pub cost_critic_loss: f32,
    pub actor_loss: f32,
    pub adjacency_loss: f32,
    pub cost_model_term: f32,
}

/// The high-level policy and its learners.
#[derive(Clone, Debug)]
pub struct Manager {
    cfg: ManagerConfig,
    sw: Switches,
    obs: usize,
    goal: usize,
    phi: Vec<usize>,
    scale: Vec<f32>,
    actor: Actor,
    critic: TwinCritic,
    cost_critic: Option<TwinCritic>,
    pid: PidLagrangian,
    buffer: ReplayRing,
    iterations: u64,
    // Batch scratch (B rows).
    idx: Vec<usize>,
    act_in: Vec<f32>,
    q_next: Vec<f32>,
    y: Vec<f32>,
    a_next: Vec<f32>,
    s_batch: Vec<f32>,
    g_batch: Vec<f32>,
    ag_batch: Vec<f32>,
    scratch: ActorLossScratch,
}

// Record layout: s, s', ag, ag', g, sg, R, d, C.
struct Layout {
    obs: usize,
    goal: usize,
}
impl Layout {
    fn s(&self) -> usize {
        0
    }
    fn s2(&self) -> usize {
        self.obs
    }
    fn ag(&self) -> usize {
        2 * self.obs
    }
    fn g(&self) -> usize {
        2 * self.obs + 2 * self.goal
    }
    fn sg(&self) -> usize {
        2 * self.obs + 3 * self.goal
    }
    fn r(&self) -> usize {
        2 * self.obs + 4 * self.goal
    }
    fn width(&self) -> usize {
        2 * self.obs + 4 * self.goal + 3
    }
}

impl Manager {
    /// The manager of `cfg` (its sizes come from `cfg.task`), initialised from `rng`.
    pub fn new(cfg: &Config, rng: &mut Rng) -> Manager {
        let t = &cfg.task;
        let m = &cfg.manager;
        let sw = cfg.switches();
        let (obs, goal) = (t.obs_dim, t.goal_dim);
        let b = m.td3.batch;
        let actor_adam = AdamConfig::new(m.td3.actor_lr as f64);
        let critic_adam =
            AdamConfig::new(m.td3.critic_lr as f64).weight_decay(m.td3.critic_weight_decay as f64);
        let actor = Actor::new(obs + goal, &m.td3.hidden, &t.subgoal_scale, actor_adam, b, 1, rng);
        let critic = TwinCritic::new(obs + 2 * goal, &m.td3.hidden, critic_adam, b, rng);
        let cost_critic = sw
            .manager_cost_critic
            .then(|| TwinCritic::new(obs + 2 * goal, &m.td3.hidden, critic_adam, b, rng));
        let lay = Layout { obs, goal };
        Manager {
            cfg: m.clone(),
            sw,
            obs,
            goal,
            phi: t.goal_in_obs.clone(),
            scale: t.subgoal_scale.clone(),
            actor,
            critic,
            cost_critic,
            pid: PidLagrangian::new(cfg.pid),
            buffer: ReplayRing::new(lay.width(), m.td3.buffer_capacity),
            iterations: 0,
            idx: vec![0; b],
            act_in: vec![0.0; obs + goal],
            q_next: vec![0.0; b],
            y: vec![0.0; b],
            a_next: vec![0.0; b * goal],
            s_batch: vec![0.0; b * obs],
            g_batch: vec![0.0; b * goal],
            ag_batch: vec![0.0; b * goal],
            scratch: ActorLossScratch::new(b, obs, goal),
        }
    }

    /// Heap bytes [`Manager::new`] allocates for `cfg`.
    pub fn memory_bytes(cfg: &Config) -> usize {
        let t = &cfg.task;
        let m = &cfg.manager;
        let (obs, goal, b) = (t.obs_dim, t.goal_dim, m.td3.batch);
        let lay = Layout { obs, goal };
        let critics = if cfg.switches().manager_cost_critic { 2 } else { 1 };
        Actor::memory_bytes(obs + goal, &m.td3.hidden, goal, b, 1)
            + critics * TwinCritic::memory_bytes(obs + 2 * goal, &m.td3.hidden, b)
            + ReplayRing::memory_bytes(lay.width(), m.td3.buffer_capacity)
            + b * core::mem::size_of::<usize>()
            + 4 * (obs + goal + 2 * b + 3 * b * goal + b * obs)
            + ActorLossScratch::memory_bytes(b, obs, goal)
            + 3 * goal * 4
            + goal * core::mem::size_of::<usize>()
    }

    /// λ of the PID Lagrangian (0 without a cost critic).
    pub fn lambda(&self) -> f64 {
        if self.cost_critic.is_some() { self.pid.lambda() } else { 0.0 }
    }

    /// Segments stored so far.
    pub fn buffer_len(&self) -> usize {
        self.buffer.len()
    }

    /// The subgoal for state `s` and goal `g` into `out`: `π(s, g)`, plus `N(0, σ_h²)`
    /// clipped to the subgoal range when exploring.
    pub fn propose(&mut self, s: &[f32], g: &[f32], explore: bool, rng: &mut Rng, out: &mut [f32]) {
        self.act_in[..self.obs].copy_from_slice(s);
        self.act_in[self.obs..].copy_from_slice(g);
        self.actor.act(&self.act_in, out);
        if explore {
            add_exploration_noise(out, &self.scale, self.cfg.td3.expl_sigma, rng);
        }
    }

    /// Stores one closed segment.
    #[allow(clippy::too_many_arguments)]
    pub fn store(
        &mut self,
        s: &[f32],
        s2: &[f32],
        ag: &[f32],
        ag2: &[f32],
        g: &[f32],
        sg: &[f32],
        reward: f32,
        done: bool,
        cost: f32,
    ) {
        let flags = [reward, if done { 1.0 } else { 0.0 }, cost];
        self.buffer.push_parts(&[s, s2, ag, ag2, g, sg, &flags]);
    }

    /// `iterations` training iterations (§6). `j_c` is the mean cost of the recent episodes.
    pub fn train(
        &mut self,
        iterations: usize,
        rng: &mut Rng,
        mut cm: Option<&mut CostModel>,
        mut adj: Option<&mut Adjacency>,
        j_c: f64,
    ) -> ManagerReport {
        let mut rep = ManagerReport::default();
        if self.buffer.is_empty() || iterations == 0 {
            return rep;
        }
        let lay = Layout { obs: self.obs, goal: self.goal };
        let (od, gd) = (self.obs, self.goal);
        let td3 = Td3Scalars::of(&self.cfg.td3);
        for _ in 0..iterations {
            let n = self.buffer.sample(rng, td3.batch, &mut self.idx);
            let idx = &self.idx[..n];

            // ã' = clip(π'(s', g) + clip(N(0, σ²), ±c), ±scale)
            let x = self.actor.target_input_mut(n);
            for (k, &i) in idx.iter().enumerate() {
                let rec = self.buffer.get(i);
                let row = &mut x[k * (od + gd)..(k + 1) * (od + gd)];
                row[..od].copy_from_slice(&rec[lay.s2()..lay.s2() + od]);
                row[od..].copy_from_slice(&rec[lay.g()..lay.g() + gd]);
            }
            self.actor.target_forward_staged(n);
            let a = self.actor.smoothed_target_action(td3.policy_noise, td3.noise_clip, rng);
            self.a_next[..n * gd].copy_from_slice(a);
            let a_next = &self.a_next[..n * gd];

            // y = R + γ(1 − d)·min(Q1', Q2')(s', g, ã')
            stage(self.critic.target_input_mut(n), &self.buffer, idx, &lay, lay.s2(), a_next);
            self.critic.target_value_staged(n, Reduce::Min, &mut self.q_next[..n]);
            for (k, &i) in idx.iter().enumerate() {
                let rec = self.buffer.get(i);
                let (r, d) = (rec[lay.r()], rec[lay.r() + 1]);
                self.y[k] = r + td3.gamma * (1.0 - d) * self.q_next[k];
            }
            stage(self.critic.input_mut(n), &self.buffer, idx, &lay, lay.s(), &[]);
            rep.critic_loss += self.critic.step_staged(&self.y[..n], n);

            // y_c = C + γ(1 − d)·max(Qc1', Qc2')(s', g, ã')   (the same ã')
            if let Some(qc) = &mut self.cost_critic {
                let a_next = &self.a_next[..n * gd];
                stage(qc.target_input_mut(n), &self.buffer, idx, &lay, lay.s2(), a_next);
                qc.target_value_staged(n, Reduce::Max, &mut self.q_next[..n]);
                for (k, &i) in idx.iter().enumerate() {
                    let rec = self.buffer.get(i);
                    let (c, d) = (rec[lay.r() + 2], rec[lay.r() + 1]);
                    self.y[k] = c + td3.gamma * (1.0 - d) * self.q_next[k];
                }
                stage(qc.input_mut(n), &self.buffer, idx, &lay, lay.s(), &[]);
                rep.cost_critic_loss += qc.step_staged(&self.y[..n], n);
            }

            self.iterations += 1;
            if !self.iterations.is_multiple_of(td3.policy_delay as u64) {
                continue;
            }

            // u = π(s, g) and the actor loss, with gradients into the actor only.
            for (k, &i) in idx.iter().enumerate() {
                let rec = self.buffer.get(i);
                self.s_batch[k * od..(k + 1) * od].copy_from_slice(&rec[lay.s()..lay.s() + od]);
                self.g_batch[k * gd..(k + 1) * gd].copy_from_slice(&rec[lay.g()..lay.g() + gd]);
                self.ag_batch[k * gd..(k + 1) * gd].copy_from_slice(&rec[lay.ag()..lay.ag() + gd]);
            }
            let w = LossWeights {
                lambda: self.lambda() as f32,
                goal_loss_coeff: self.cfg.goal_loss_coeff,
                beta_cost_model: if self.sw.manager_cost_model { self.cfg.beta_cost_model } else { 0.0 },
            };
            let l = actor_loss(
                &mut self.scratch,
                &mut self.actor,
                &mut self.critic,
                self.cost_critic.as_mut(),
                adj.as_deref_mut(),
                if self.sw.manager_cost_model { cm.as_deref_mut() } else { None },
                &self.s_batch[..n * od],
                &self.g_batch[..n * gd],
                &self.ag_batch[..n * gd],
                n,
                &self.phi,
                w,
            );
            rep.adjacency_loss += l.adjacency;
            rep.cost_model_term += l.cost_model;
            let loss = l.loss;
            self.actor.step();
            rep.actor_loss += loss;

            self.actor.soft_update(td3.tau as f64);
            self.critic.soft_update(td3.tau as f64);
            if let Some(qc) = &mut self.cost_critic {
                qc.soft_update(td3.tau as f64);
                self.pid.update(j_c);
            }
        }
        let k = 1.0 / iterations as f32;
        rep.critic_loss *= k;
        rep.cost_critic_loss *= k;
        rep.actor_loss *= k;
        rep.adjacency_loss *= k;
        rep.cost_model_term *= k;
        rep
    }

    /// A digest of every network, optimiser state and the multiplier.
    pub fn digest(&self) -> u64 {
        let mut h = self.actor.digest_continue(0xCBF2_9CE4_8422_2325);
        h = self.critic.digest_continue(h);
        if let Some(qc) = &self.cost_critic {
            h = qc.digest_continue(h);
        }
        crate::nn::optim::digest_continue(h, &[self.pid.lambda() as f32])
    }
}

/// Stages critic inputs `[state at column s_col, g, a]` for the records `idx`, where `a` is
/// `actions` (`n × goal`) or, when empty, the stored subgoal.
fn stage(x: &mut [f32], buf: &ReplayRing, idx: &[usize], lay: &Layout, s_col: usize, actions: &[f32]) {
    let (od, gd) = (lay.obs, lay.goal);
    let w = od + 2 * gd;
    for (k, &i) in idx.iter().enumerate() {
        let rec = buf.get(i);
        let row = &mut x[k * w..(k + 1) * w];
        row[..od].copy_from_slice(&rec[s_col..s_col + od]);
        row[od..od + gd].copy_from_slice(&rec[lay.g()..lay.g() + gd]);
        if actions.is_empty() {
            row[od + gd..].copy_from_slice(&rec[lay.sg()..lay.sg() + gd]);
        } else {
            row[od + gd..].copy_from_slice(&actions[k * gd..(k + 1) * gd]);
        }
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
    pub fn memory_bytes(n: usize, obs: usize, goal: usize) -> usize {
        4 * (5 * n * goal + n * (obs + 2 * goal) + n)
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
/// (DECISIONS 5). The actor is not stepped.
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

fn mean(v: &[f32]) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    (v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64) as f32
}

/// The scalar TD3 settings used inside an update (copied, so nothing allocates).
#[derive(Clone, Copy)]
struct Td3Scalars {
    batch: usize,
    gamma: f32,
    tau: f32,
    policy_noise: f32,
    noise_clip: f32,
    policy_delay: usize,
}

impl Td3Scalars {
    fn of(t: &super::config::Td3Config) -> Td3Scalars {
        Td3Scalars {
            batch: t.batch,
            gamma: t.gamma,
            tau: t.tau,
            policy_noise: t.policy_noise,
            noise_clip: t.noise_clip,
            policy_delay: t.policy_delay,
        }
    }
}
