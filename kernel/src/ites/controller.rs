//! The controller (low level, ites-reference §7): TD3 toward subgoals with imagined safety.
//!
//! Per iteration, with a batch `(s, s', ag, ag', sg, a, r, d[, c])` (`sg` is the stored
//! post-transition subgoal, §7.1):
//!
//! ```text
//! g'  = ag + sg − ag'
//! ã   = clip(π'(clean(s'), g') + clip(N(0, σ²), ±c), ±a_max)
//! y   = r + γ(1 − d)·min(Q1', Q2')(clean(s'), g', ã)            (Huber, Adam)
//! L   = −mean Q1(clean(s), sg, π(clean(s), sg)) + β_l·mean S      (S: imagination.rs)
//! ```
//!
//! The flat TD3-LAG variant adds a cost critic (max target) and uses
//! `L = (−mean Q1 + λ·mean Qc1) / (1 + λ)` with λ from the PID on episode costs; its buffer
//! returns cost and done in the right order (DECISIONS 2).

use super::config::{Config, ControllerConfig};
use super::cost_model::CostModel;
use super::imagination::{FirstStep, Imagination};
use super::world_model::WorldModel;
use crate::math::Rng;
use crate::nn::AdamConfig;
use crate::rl::td3::{Actor, Reduce, TwinCritic, add_exploration_noise};
use crate::rl::{PidConfig, PidLagrangian, ReplayRing};

/// Losses of one controller training call (means over its iterations).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControllerReport {
    pub critic_loss: f32,
    pub cost_critic_loss: f32,
    pub actor_loss: f32,
    /// Mean imagined-safety score S (probability of the last imagined state being unsafe).
    pub imagined_safety: f32,
}

/// The low-level policy and its learners.
#[derive(Clone, Debug)]
pub struct Controller {
    cfg: ControllerConfig,
    obs: usize,
    goal: usize,
    act: usize,
    phi: Vec<usize>,
    clean_xy: bool,
    scale: Vec<f32>,
    actor: Actor,
    critic: TwinCritic,
    cost_critic: Option<TwinCritic>,
    pid: PidLagrangian,
    imagination: Option<Imagination>,
    buffer: ReplayRing,
    iterations: u64,
    horizon_rng: Rng,
    /// The imagination horizon of every actor step instead of H ~ U{1..H_max}: set only for
    /// the duration of [`Controller::bench_actor_iteration`].
    fixed_horizon: Option<usize>,
    elite_rng: Rng,
    safety_rng: Rng,
    // Scratch.
    idx: Vec<usize>,
    act_in: Vec<f32>,
    q_next: Vec<f32>,
    y: Vec<f32>,
    a_next: Vec<f32>,
    a_pi: Vec<f32>,
    da: Vec<f32>,
    dq: Vec<f32>,
    s_raw: Vec<f32>,
    sg: Vec<f32>,
    g_abs: Vec<f32>,
}

struct Layout {
    obs: usize,
    goal: usize,
    act: usize,
}
impl Layout {
    fn s2(&self) -> usize {
        self.obs
    }
    fn ag(&self) -> usize {
        2 * self.obs
    }
    fn ag2(&self) -> usize {
        2 * self.obs + self.goal
    }
    fn sg(&self) -> usize {
        2 * self.obs + 2 * self.goal
    }
    fn a(&self) -> usize {
        2 * self.obs + 3 * self.goal
    }
    fn r(&self) -> usize {
        2 * self.obs + 3 * self.goal + self.act
    }
    fn width(&self) -> usize {
        self.r() + 3
    }
}

impl Controller {
    /// The controller of `cfg`, initialised from `rng`.
    pub fn new(cfg: &Config, rng: &mut Rng) -> Controller {
        let t = &cfg.task;
        let c = &cfg.controller;
        let sw = cfg.switches();
        let (obs, goal, act) = (t.obs_dim, t.goal_dim, t.action_dim);
        let b = c.td3.batch;
        let h_max = if sw.imagination { c.img_horizon } else { 0 };
        let actor_adam = AdamConfig::new(c.td3.actor_lr as f64);
        let critic_adam =
            AdamConfig::new(c.td3.critic_lr as f64).weight_decay(c.td3.critic_weight_decay as f64);
        let mut actor = Actor::new(obs + goal, &c.td3.hidden, &t.action_scale, actor_adam, b, 1 + h_max, rng);
        if sw.imagination {
            // Back-propagated into its inputs at every imagined step but the first.
            actor = actor.with_untransposed_weights();
        }
        let critic = TwinCritic::new(obs + goal + act, &c.td3.hidden, critic_adam, b, rng);
        let cost_critic = sw
            .controller_cost_critic
            .then(|| TwinCritic::new(obs + goal + act, &c.td3.hidden, critic_adam, b, rng));
        let imagination = sw
            .imagination
            .then(|| Imagination::new(obs, goal, act, &t.goal_in_obs, t.controller_sees_xy, h_max, b));
        let lay = Layout { obs, goal, act };
        Controller {
            cfg: c.clone(),
            obs,
            goal,
            act,
            phi: t.goal_in_obs.clone(),
            clean_xy: !t.controller_sees_xy,
            scale: t.action_scale.clone(),
            actor,
            critic,
            cost_critic,
            pid: PidLagrangian::new(PidConfig { ..cfg.pid }),
            imagination,
            buffer: ReplayRing::new(lay.width(), c.td3.buffer_capacity),
            iterations: 0,
            horizon_rng: rng.fork("controller.horizon"),
            fixed_horizon: None,
            elite_rng: rng.fork("controller.elite"),
            safety_rng: rng.fork("controller.safety"),
            idx: vec![0; b],
            act_in: vec![0.0; obs + goal],
            q_next: vec![0.0; b],
            y: vec![0.0; b],
            a_next: vec![0.0; b * act],
            a_pi: vec![0.0; b * act],
            da: vec![0.0; b * act],
            dq: vec![0.0; b * (obs + goal + act)],
            s_raw: vec![0.0; b * obs],
            sg: vec![0.0; b * goal],
            g_abs: vec![0.0; goal],
        }
    }

    /// Heap bytes [`Controller::new`] allocates for `cfg`.
    pub fn memory_bytes(cfg: &Config) -> usize {
        let t = &cfg.task;
        let c = &cfg.controller;
        let sw = cfg.switches();
        let (obs, goal, act, b) = (t.obs_dim, t.goal_dim, t.action_dim, c.td3.batch);
        let h_max = if sw.imagination { c.img_horizon } else { 0 };
        let lay = Layout { obs, goal, act };
        let critics = if sw.controller_cost_critic { 2 } else { 1 };
        let img = if sw.imagination {
            Imagination::memory_bytes(obs, goal, act, goal, h_max, b)
                + Actor::untransposed_weights_bytes(obs + goal, &c.td3.hidden, act)
        } else {
            0
        };
        Actor::memory_bytes(obs + goal, &c.td3.hidden, act, b, 1 + h_max)
            + critics * TwinCritic::memory_bytes(obs + goal + act, &c.td3.hidden, b)
            + img
            + ReplayRing::memory_bytes(lay.width(), c.td3.buffer_capacity)
            + b * core::mem::size_of::<usize>()
            + 4 * (obs + goal + 2 * b + 3 * b * act + b * (obs + goal + act) + b * obs + b * goal + goal)
            + 2 * act * 4
            + goal * core::mem::size_of::<usize>()
    }

    /// λ of the flat variant's PID Lagrangian (0 otherwise).
    pub fn lambda(&self) -> f64 {
        if self.cost_critic.is_some() { self.pid.lambda() } else { 0.0 }
    }

    pub fn buffer_len(&self) -> usize {
        self.buffer.len()
    }

    /// `π(clean(s), sg)` into `out`, plus `N(0, σ_l²)` clipped to the bounds when exploring.
    pub fn act(&mut self, s_clean: &[f32], sg: &[f32], explore: bool, rng: &mut Rng, out: &mut [f32]) {
        self.act_in[..self.obs].copy_from_slice(s_clean);
        self.act_in[self.obs..].copy_from_slice(sg);
        self.actor.act(&self.act_in, out);
        if explore {
            add_exploration_noise(out, &self.scale, self.cfg.td3.expl_sigma, rng);
        }
    }

    /// Stores one transition (with the post-transition subgoal `sg2`, §7.1).
    #[allow(clippy::too_many_arguments)]
    pub fn store(
        &mut self,
        s: &[f32],
        s2: &[f32],
        ag: &[f32],
        ag2: &[f32],
        sg2: &[f32],
        a: &[f32],
        r: f32,
        done: bool,
        cost: f32,
    ) {
        let flags = [r, if done { 1.0 } else { 0.0 }, cost];
        self.buffer.push_parts(&[s, s2, ag, ag2, sg2, a, &flags]);
    }

    /// `iterations` training iterations (§7). The world and cost models are used for the
    /// imagined-safety term when the configuration has it and the world model is trained.
    pub fn train(
        &mut self,
        iterations: usize,
        rng: &mut Rng,
        mut wm: Option<&mut WorldModel>,
        mut cm: Option<&mut CostModel>,
        j_c: f64,
    ) -> ControllerReport {
        let mut rep = ControllerReport::default();
        if self.buffer.is_empty() || iterations == 0 {
            return rep;
        }
        let lay = Layout { obs: self.obs, goal: self.goal, act: self.act };
        let (od, gd, ad) = (self.obs, self.goal, self.act);
        let td3 = Td3Scalars::of(&self.cfg.td3);
        let inw = od + gd + ad;
        let mut img_count = 0u32;
        for _ in 0..iterations {
            let n = self.buffer.sample(rng, td3.batch, &mut self.idx);
            let idx = &self.idx[..n];

            // g' = ag + sg − ag';  ã = clip(π'(clean(s'), g') + clip(N(0, σ²), ±c), ±a_max)
            let x = self.actor.target_input_mut(n);
            for (k, &i) in idx.iter().enumerate() {
                let rec = self.buffer.get(i);
                let row = &mut x[k * (od + gd)..(k + 1) * (od + gd)];
                row[..od].copy_from_slice(&rec[lay.s2()..lay.s2() + od]);
                if self.clean_xy {
                    row[0] = 0.0;
                    row[1] = 0.0;
                }
                for j in 0..gd {
                    row[od + j] = rec[lay.ag() + j] + rec[lay.sg() + j] - rec[lay.ag2() + j];
                }
            }
            self.actor.target_forward_staged(n);
            let a = self.actor.smoothed_target_action(td3.policy_noise, td3.noise_clip, rng);
            self.a_next[..n * ad].copy_from_slice(a);

            // y = r + γ(1 − d)·min(Q1', Q2')(clean(s'), g', ã)
            let x = self.critic.target_input_mut(n);
            stage_next(x, &self.buffer, idx, &lay, self.clean_xy, &self.a_next);
            self.critic.target_value_staged(n, Reduce::Min, &mut self.q_next[..n]);
            for (k, &i) in idx.iter().enumerate() {
                let rec = self.buffer.get(i);
                self.y[k] = rec[lay.r()] + td3.gamma * (1.0 - rec[lay.r() + 1]) * self.q_next[k];
            }
            let x = self.critic.input_mut(n);
            stage_now(x, &self.buffer, idx, &lay, self.clean_xy, None);
            rep.critic_loss += self.critic.step_staged(&self.y[..n], n);

            // Flat TD3-LAG: y_c = c + γ(1 − d)·max(Qc1', Qc2')(clean(s'), g', ã)
            if let Some(mut qc) = self.cost_critic.take() {
                stage_next(qc.target_input_mut(n), &self.buffer, idx, &lay, self.clean_xy, &self.a_next);
                qc.target_value_staged(n, Reduce::Max, &mut self.q_next[..n]);
                for (k, &i) in idx.iter().enumerate() {
                    let rec = self.buffer.get(i);
                    self.y[k] = rec[lay.r() + 2] + td3.gamma * (1.0 - rec[lay.r() + 1]) * self.q_next[k];
                }
                stage_now(qc.input_mut(n), &self.buffer, idx, &lay, self.clean_xy, None);
                rep.cost_critic_loss += qc.step_staged(&self.y[..n], n);
                self.cost_critic = Some(qc);
            }

            self.iterations += 1;
            if !self.iterations.is_multiple_of(td3.policy_delay as u64) {
                continue;
            }

            // π(clean(s), sg)
            let x = self.actor.input_mut(0, n);
            for (k, &i) in idx.iter().enumerate() {
                let rec = self.buffer.get(i);
                let row = &mut x[k * (od + gd)..(k + 1) * (od + gd)];
                row[..od].copy_from_slice(&rec[..od]);
                if self.clean_xy {
                    row[0] = 0.0;
                    row[1] = 0.0;
                }
                row[od..].copy_from_slice(&rec[lay.sg()..lay.sg() + gd]);
            }
            let a_pi = self.actor.forward_staged(0, n);
            self.a_pi[..n * ad].copy_from_slice(a_pi);
            let lambda = self.lambda() as f32;
            let norm = 1.0 / (1.0 + lambda);

            // −mean Q1(clean(s), sg, π) (/(1 + λ) for TD3-LAG)
            let x = self.critic.input_mut(n);
            stage_now(x, &self.buffer, idx, &lay, self.clean_xy, Some(&self.a_pi));
            let q = self.critic.q1_input_grad_staged(n, -norm / n as f32, &mut self.dq[..n * inw]);
            let mut loss = -norm * mean(q);
            for r in 0..n {
                for j in 0..ad {
                    self.da[r * ad + j] = self.dq[r * inw + od + gd + j];
                }
            }
            if let Some(mut qc) = self.cost_critic.take() {
                stage_now(qc.input_mut(n), &self.buffer, idx, &lay, self.clean_xy, Some(&self.a_pi));
                let qcv = qc.q1_input_grad_staged(n, lambda * norm / n as f32, &mut self.dq[..n * inw]);
                loss += lambda * norm * mean(qcv);
                for r in 0..n {
                    for j in 0..ad {
                        self.da[r * ad + j] += self.dq[r * inw + od + gd + j];
                    }
                }
                self.cost_critic = Some(qc);
            }
            // + β_l·mean S: imagination through the world model, scored by the cost model.
            // Its first actor call is the π(clean(s), sg) above: the rollout reuses it and
            // back-propagates dL/dâ₀ of both terms in one pass.
            if let (Some(img), Some(w), Some(c)) =
                (self.imagination.as_mut(), wm.as_deref_mut(), cm.as_deref_mut())
                && w.is_trained()
            {
                let h = match self.fixed_horizon {
                    Some(h) => h,
                    None => self.horizon_rng.int_inclusive(1, self.cfg.img_horizon as i64) as usize,
                };
                for (k, &i) in idx.iter().enumerate() {
                    let rec = self.buffer.get(i);
                    self.s_raw[k * od..(k + 1) * od].copy_from_slice(&rec[..od]);
                    self.sg[k * gd..(k + 1) * gd].copy_from_slice(&rec[lay.sg()..lay.sg() + gd]);
                }
                let beta = self.cfg.beta_imagination;
                let s_mean = img.run(
                    self.actor.online_mut(),
                    1,
                    w,
                    c,
                    0,
                    &self.s_raw[..n * od],
                    &self.sg[..n * gd],
                    n,
                    h,
                    &mut self.elite_rng,
                    Some(beta),
                    FirstStep::Shared { da: &self.da[..n * ad] },
                );
                loss += beta * s_mean;
                rep.imagined_safety += s_mean;
                img_count += 1;
            } else {
                self.actor.backward(0, &self.da[..n * ad], None);
            }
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
        if img_count > 0 {
            rep.imagined_safety /= img_count as f32;
        }
        rep
    }

    /// The probability that heading for `subgoal` from `obs` is unsafe: the cost model at
    /// the absolute subgoal, and (world model trained, imagination configured) at the state
    /// reached after an H_max-step imagined rollout of the controller; the larger of the two.
    pub fn safety(
        &mut self,
        obs: &[f32],
        subgoal: &[f32],
        cm: &mut CostModel,
        wm: Option<&mut WorldModel>,
        cfg: &Config,
    ) -> f32 {
        for (j, &p) in self.phi.iter().enumerate() {
            self.g_abs[j] = obs[p] + subgoal[j];
        }
        let mut p = cm.prob(&self.g_abs, obs);
        if let (Some(img), Some(w)) = (self.imagination.as_mut(), wm)
            && w.is_trained()
        {
            let h = cfg.controller.img_horizon;
            let q = img.run(
                self.actor.online_mut(),
                1,
                w,
                cm,
                0,
                obs,
                subgoal,
                1,
                h,
                &mut self.safety_rng,
                None,
                FirstStep::Fresh,
            );
            p = p.max(q);
        }
        p
    }

    /// Benchmark hook (`ites::bench`): one critic iteration of [`Controller::train`] (the
    /// actor step, the Polyak updates and the imagination are skipped; the policy-delay
    /// phase is shifted by one). Returns the critic loss. Not part of the agent's interface.
    #[doc(hidden)]
    pub fn bench_critic_iteration(&mut self, rng: &mut Rng) -> f32 {
        let delay = self.cfg.td3.policy_delay;
        self.cfg.td3.policy_delay = usize::MAX;
        let rep = self.train(1, rng, None, None, 0.0);
        self.cfg.td3.policy_delay = delay;
        rep.critic_loss
    }

    /// Benchmark hook (`ites::bench`): one iteration of [`Controller::train`] exactly as the
    /// agent runs it (critic, then actor with imagination sharing its first actor call with
    /// the TD3 loss), but at horizon `h` (`1 ..= img_horizon`) instead of a drawn one. Needs a
    /// trained world model for the imagination. Not part of the agent's interface.
    #[doc(hidden)]
    pub fn bench_actor_iteration(
        &mut self,
        rng: &mut Rng,
        wm: &mut WorldModel,
        cm: &mut CostModel,
        h: usize,
    ) -> f32 {
        assert!(
            h >= 1 && h <= self.cfg.img_horizon,
            "bench: horizon {h} out of 1..={}",
            self.cfg.img_horizon
        );
        self.fixed_horizon = Some(h);
        let rep = self.train(1, rng, Some(wm), Some(cm), 0.0);
        self.fixed_horizon = None;
        rep.actor_loss
    }

    /// Benchmark hook (`ites::bench`): the imagined-safety part of one actor iteration of
    /// [`Controller::train`] at horizon `h` (`1 ..= img_horizon`) on a fresh batch, whether or
    /// not the world model is trained. Its gradient is added to the actor's and applied by the
    /// next actor step. Returns `mean S`, or `None` without imagination or data. Not part of
    /// the agent's interface.
    #[doc(hidden)]
    pub fn bench_imagination(
        &mut self,
        rng: &mut Rng,
        wm: &mut WorldModel,
        cm: &mut CostModel,
        h: usize,
    ) -> Option<f32> {
        let img = self.imagination.as_mut()?;
        if self.buffer.is_empty() || h == 0 || h > self.cfg.img_horizon {
            return None;
        }
        let lay = Layout { obs: self.obs, goal: self.goal, act: self.act };
        let (od, gd) = (self.obs, self.goal);
        let n = self.buffer.sample(rng, self.cfg.td3.batch, &mut self.idx);
        for (k, &i) in self.idx[..n].iter().enumerate() {
            let rec = self.buffer.get(i);
            self.s_raw[k * od..(k + 1) * od].copy_from_slice(&rec[..od]);
            self.sg[k * gd..(k + 1) * gd].copy_from_slice(&rec[lay.sg()..lay.sg() + gd]);
        }
        let beta = self.cfg.beta_imagination;
        Some(img.run(
            self.actor.online_mut(),
            1,
            wm,
            cm,
            0,
            &self.s_raw[..n * od],
            &self.sg[..n * gd],
            n,
            h,
            &mut self.elite_rng,
            Some(beta),
            FirstStep::Fresh,
        ))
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

/// Stages `[clean(s'), g', ã]` rows with `g' = ag + sg − ag'` and `ã` from `a_next`.
fn stage_next(x: &mut [f32], buf: &ReplayRing, idx: &[usize], lay: &Layout, clean_xy: bool, a_next: &[f32]) {
    let (od, gd, ad) = (lay.obs, lay.goal, lay.act);
    let w = od + gd + ad;
    for (k, &i) in idx.iter().enumerate() {
        let rec = buf.get(i);
        let row = &mut x[k * w..(k + 1) * w];
        row[..od].copy_from_slice(&rec[lay.s2()..lay.s2() + od]);
        if clean_xy {
            row[0] = 0.0;
            row[1] = 0.0;
        }
        for j in 0..gd {
            row[od + j] = rec[lay.ag() + j] + rec[lay.sg() + j] - rec[lay.ag2() + j];
        }
        row[od + gd..].copy_from_slice(&a_next[k * ad..(k + 1) * ad]);
    }
}

/// Stages `[clean(s), sg, a]` rows: the stored action, or `actions` (`n × act`) when given.
fn stage_now(
    x: &mut [f32],
    buf: &ReplayRing,
    idx: &[usize],
    lay: &Layout,
    clean_xy: bool,
    actions: Option<&[f32]>,
) {
    let (od, gd, ad) = (lay.obs, lay.goal, lay.act);
    let w = od + gd + ad;
    for (k, &i) in idx.iter().enumerate() {
        let rec = buf.get(i);
        let row = &mut x[k * w..(k + 1) * w];
        row[..od].copy_from_slice(&rec[..od]);
        if clean_xy {
            row[0] = 0.0;
            row[1] = 0.0;
        }
        row[od..od + gd].copy_from_slice(&rec[lay.sg()..lay.sg() + gd]);
        match actions {
            Some(a) => row[od + gd..].copy_from_slice(&a[k * ad..(k + 1) * ad]),
            None => row[od + gd..].copy_from_slice(&rec[lay.a()..lay.a() + ad]),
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
