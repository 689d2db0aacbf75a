//! The controller (low level, docs/reference-notes.md#controller): TD3 toward subgoals with imagined safety.
//!
//! Per iteration, with a batch `(s, s', ag, ag', sg, a, r, d[, c])` (`sg` is the stored
//! post-transition subgoal):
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
//! returns cost and done in the right order (docs/reference-notes.md#defects-not-reproduced).

use super::config::Config;
use super::cost_model::CostModel;
use super::imagination::{FirstStep, Imagination};
use super::view::ControllerView;
use super::world_model::WorldModel;
use crate::math::Rng;
use crate::math::persist::{Persist, PersistError, Reader, Writer};
use crate::rl::record::Field;
use crate::rl::td3::{CriticLosses, Td3Core, Td3Records, Td3Sizes, add_exploration_noise};

/// Losses of one controller training call (means over its iterations).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControllerReport {
    pub critic_loss: f32,
    pub cost_critic_loss: f32,
    pub actor_loss: f32,
    /// Mean imagined-safety score S (probability of the last imagined state being unsafe).
    pub imagined_safety: f32,
}

/// The loss sums of a [`Controller::train`] run split into parts.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct ControllerSums {
    rep: ControllerReport,
    iterations: u32,
    img_count: u32,
}

impl ControllerSums {
    /// The means over the iterations run.
    pub(crate) fn report(&self) -> ControllerReport {
        let mut rep = self.rep;
        if self.iterations == 0 {
            return ControllerReport::default();
        }
        let k = 1.0 / self.iterations as f32;
        rep.critic_loss *= k;
        rep.cost_critic_loss *= k;
        rep.actor_loss *= k;
        if self.img_count > 0 {
            rep.imagined_safety /= self.img_count as f32;
        }
        rep
    }
}

/// One transition, as [`Controller::store`] keeps it.
#[derive(Clone, Copy, Debug)]
pub struct Step<'a> {
    /// The state and next state, and the achieved goals before and after.
    pub s: &'a [f32],
    pub s2: &'a [f32],
    pub ag: &'a [f32],
    pub ag2: &'a [f32],
    /// The subgoal after the transition.
    pub sg2: &'a [f32],
    pub a: &'a [f32],
    /// The intrinsic reward, whether the episode ended, and the cost.
    pub reward: f32,
    pub done: bool,
    pub cost: f32,
}

/// The imagination horizon of an actor step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Horizon {
    /// `H ~ U{1..H_max}`, drawn from the controller's own stream (training).
    Drawn,
    /// A given `H` in `1 ..= H_max` (benchmarks time one horizon).
    Fixed(usize),
}

crate::record_layout! {
    /// A controller transition: `[s, s', ag, ag', sg', a, r, done, c]`, with `sg'` the
    /// subgoal after the transition.
    pub struct ControllerRecord(obs, goal, act) {
        s: obs,
        s2: obs,
        ag: goal,
        ag2: goal,
        sg: goal,
        a: act,
        reward: 1,
        done: 1,
        cost: 1,
    }
}

/// The controller's records as TD3 reads them: the policy's input is the controller's view of
/// the state and the subgoal, `[view(s), sg]`, and at the next state `[view(s'), ag + sg − ag']`.
#[derive(Clone, Copy, Debug)]
pub struct ControllerRecords {
    pub layout: ControllerRecord,
    view: ControllerView,
}

impl Td3Records for ControllerRecords {
    fn policy_inputs(&self) -> usize {
        self.layout.s.len + self.layout.sg.len
    }
    fn policy_input(&self, rec: &[f32], row: &mut [f32]) {
        let l = &self.layout;
        let (s, sg) = row.split_at_mut(l.s.len);
        self.view.write(l.s.of(rec), s);
        sg.copy_from_slice(l.sg.of(rec));
    }
    fn next_policy_input(&self, rec: &[f32], row: &mut [f32]) {
        let l = &self.layout;
        let (s, g) = row.split_at_mut(l.s2.len);
        self.view.write(l.s2.of(rec), s);
        let (ag, sg, ag2) = (l.ag.of(rec), l.sg.of(rec), l.ag2.of(rec));
        for j in 0..g.len() {
            g[j] = ag[j] + sg[j] - ag2[j];
        }
    }
    fn action(&self) -> Field {
        self.layout.a
    }
    fn reward(&self) -> Field {
        self.layout.reward
    }
    fn done(&self) -> Field {
        self.layout.done
    }
    fn cost(&self) -> Field {
        self.layout.cost
    }
}

/// The scalar settings the controller reads while it runs.
#[derive(Clone, Copy, Debug)]
struct Settings {
    expl_sigma: f64,
    beta_imagination: f32,
    img_horizon: usize,
}

/// The low-level policy and its learners.
#[derive(Clone, Debug)]
pub struct Controller {
    settings: Settings,
    view: ControllerView,
    phi: Vec<usize>,
    scale: Vec<f32>,
    // State.
    /// The replay ring, actor, critics, and (flat TD3-LAG) the cost critic and PID.
    td3: Td3Core<ControllerRecords>,
    horizon_rng: Rng,
    elite_rng: Rng,
    safety_rng: Rng,
    // Scratch.
    imagination: Option<Imagination>,
    scratch: Scratch,
}

/// The controller's per-call buffers (nothing in them outlives a call).
#[derive(Clone, Debug)]
struct Scratch {
    /// `[view(s), sg]` of an action.
    act_in: Vec<f32>,
    /// The minibatch's states and subgoals, the imagined rollouts' starts.
    s: Vec<f32>,
    sg: Vec<f32>,
    /// The absolute subgoal of a safety query.
    g_abs: Vec<f32>,
}

impl Scratch {
    fn new(obs: usize, goal: usize, b: usize) -> Scratch {
        Scratch {
            act_in: vec![0.0; obs + goal],
            s: vec![0.0; b * obs],
            sg: vec![0.0; b * goal],
            g_abs: vec![0.0; goal],
        }
    }

    fn memory_bytes(obs: usize, goal: usize, b: usize) -> usize {
        (obs + goal + b * obs + b * goal + goal) * size_of::<f32>()
    }
}

impl Controller {
    /// The imagination horizon H_max, 0 without imagination.
    fn h_max(cfg: &Config) -> usize {
        if cfg.switches().imagination { cfg.controller.img_horizon } else { 0 }
    }

    /// The sizes of the controller's TD3 core for `cfg`.
    fn td3_sizes(cfg: &Config) -> Td3Sizes<'_> {
        let t = &cfg.task;
        let c = &cfg.controller.td3;
        let imagination = cfg.switches().imagination;
        Td3Sizes {
            policy_inputs: t.obs_dim + t.goal_dim,
            actions: t.action_dim,
            hidden: &c.hidden,
            batch: c.batch,
            capacity: c.buffer_capacity,
            record_width: ControllerRecord::new(t.obs_dim, t.goal_dim, t.action_dim).width(),
            // The TD3 loss's slot and one per imagined step.
            actor_slots: 1 + Controller::h_max(cfg),
            // Back-propagated into its inputs at every imagined step but the first.
            untransposed_actor: imagination,
            cost_critic: cfg.switches().controller_cost_critic,
            record_steps: 1,
        }
    }

    /// The controller of `cfg`, initialised from `rng`.
    pub fn new(cfg: &Config, rng: &mut Rng) -> Controller {
        let t = &cfg.task;
        let c = &cfg.controller;
        let (obs, goal, act) = (t.obs_dim, t.goal_dim, t.action_dim);
        let b = c.td3.batch;
        let view = ControllerView::of(t);
        let records = ControllerRecords { layout: ControllerRecord::new(obs, goal, act), view };
        let td3 = Td3Core::new(&Controller::td3_sizes(cfg), &c.td3, &t.action_scale, cfg.pid, records, rng);
        let h_max = Controller::h_max(cfg);
        let imagination = cfg
            .switches()
            .imagination
            .then(|| Imagination::new(obs, goal, act, &t.goal_in_obs, view, h_max, b));
        Controller {
            settings: Settings {
                expl_sigma: c.td3.expl_sigma,
                beta_imagination: c.beta_imagination,
                img_horizon: c.img_horizon,
            },
            view,
            phi: t.goal_in_obs.clone(),
            scale: t.action_scale.clone(),
            td3,
            horizon_rng: rng.fork("controller.horizon"),
            elite_rng: rng.fork("controller.elite"),
            safety_rng: rng.fork("controller.safety"),
            imagination,
            scratch: Scratch::new(obs, goal, b),
        }
    }

    /// Heap bytes [`Controller::new`] allocates for `cfg`, computed without allocating.
    pub fn memory_bytes(cfg: &Config) -> usize {
        let t = &cfg.task;
        let (obs, goal, act, b) = (t.obs_dim, t.goal_dim, t.action_dim, cfg.controller.td3.batch);
        let imagination = if cfg.switches().imagination {
            Imagination::memory_bytes(obs, goal, act, goal, Controller::h_max(cfg), b)
        } else {
            0
        };
        Controller::td3_sizes(cfg).memory_bytes()
            + imagination
            + Scratch::memory_bytes(obs, goal, b)
            + goal * size_of::<usize>()
            + act * size_of::<f32>()
    }

    /// λ of the flat variant's PID Lagrangian (0 otherwise).
    pub fn lambda(&self) -> f64 {
        self.td3.lambda()
    }

    pub fn buffer_len(&self) -> usize {
        self.td3.ring.len()
    }

    /// The controller's view of a state (see [`ControllerView`]).
    pub fn view(&self) -> ControllerView {
        self.view
    }

    /// `π(view(s), sg)` into `out`, plus `N(0, σ_l²)` clipped to the bounds when exploring;
    /// `s_view` is the controller's view of the state ([`Controller::view`]).
    pub fn act(&mut self, s_view: &[f32], sg: &[f32], explore: bool, rng: &mut Rng, out: &mut [f32]) {
        let x = &mut self.scratch.act_in;
        x[..s_view.len()].copy_from_slice(s_view);
        x[s_view.len()..].copy_from_slice(sg);
        self.td3.actor.act(x, out);
        if explore {
            add_exploration_noise(out, &self.scale, self.settings.expl_sigma, rng);
        }
    }

    /// Stores one transition.
    pub fn store(&mut self, st: &Step<'_>) {
        let fields: [&[f32]; 6] = [st.s, st.s2, st.ag, st.ag2, st.sg2, st.a];
        self.td3.store_with_outcome(&fields, st.reward, st.done, st.cost);
    }

    /// `iterations` training iterations (module docs). The world and cost models are used
    /// for the imagined-safety term when the configuration has it and the world model is
    /// trained; `horizon` says how its H is chosen.
    pub fn train(
        &mut self,
        iterations: usize,
        rng: &mut Rng,
        wm: Option<&mut WorldModel>,
        cm: Option<&mut CostModel>,
        j_c: f64,
        horizon: Horizon,
    ) -> ControllerReport {
        let mut sums = ControllerSums::default();
        self.train_part(iterations, rng, wm, cm, j_c, horizon, &mut sums);
        sums.report()
    }

    /// `iterations` more iterations of [`Controller::train`], their losses added to `sums`:
    /// any split of a run into parts gives the bits of one call.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn train_part(
        &mut self,
        iterations: usize,
        rng: &mut Rng,
        mut wm: Option<&mut WorldModel>,
        mut cm: Option<&mut CostModel>,
        j_c: f64,
        horizon: Horizon,
        sums: &mut ControllerSums,
    ) {
        if self.td3.ring.is_empty() {
            return;
        }
        for _ in 0..iterations {
            sums.iterations += 1;
            let c = self.critic_step(rng);
            sums.rep.critic_loss += c.critic;
            sums.rep.cost_critic_loss += c.cost_critic;
            if !self.td3.actor_due() {
                continue;
            }
            let (loss, safety) = self.actor_step(wm.as_deref_mut(), cm.as_deref_mut(), horizon);
            sums.rep.actor_loss += loss;
            if let Some(s) = safety {
                sums.rep.imagined_safety += s;
                sums.img_count += 1;
            }
            self.td3.finish_actor_step(j_c);
        }
    }

    /// The critic step: `y = r + γ(1 − d)·min(Q1', Q2')(view(s'), g', ã)`, and for flat
    /// TD3-LAG the cost critic's with `max` (module docs).
    pub(crate) fn critic_step(&mut self, rng: &mut Rng) -> CriticLosses {
        self.td3.critic_step(rng)
    }

    /// The actor step's loss `(−mean Q1 + λ·mean Qc1)/(1 + λ) + β_l·mean S` on the current
    /// minibatch, its gradient added to the actor's (the actor is stepped by the caller).
    /// Returns the loss and, when the imagined-safety term ran, `mean S`.
    fn actor_step(
        &mut self,
        wm: Option<&mut WorldModel>,
        cm: Option<&mut CostModel>,
        horizon: Horizon,
    ) -> (f32, Option<f32>) {
        self.td3.policy_forward();
        let mut loss = self.td3.q_loss_grad();
        // + β_l·mean S: its first actor call is the π(view(s), sg) above, so the rollout
        // reuses it and back-propagates dL/dâ₀ of both terms in one pass.
        if let (Some(img), Some(w), Some(c)) = (self.imagination.as_mut(), wm, cm)
            && w.is_trained()
        {
            let h = match horizon {
                Horizon::Drawn => {
                    self.horizon_rng.int_inclusive(1, self.settings.img_horizon as i64) as usize
                }
                Horizon::Fixed(h) => h,
            };
            let n = self.td3.rows();
            let l = self.td3.records.layout;
            let sc = &mut self.scratch;
            self.td3.gather(l.s, &mut sc.s);
            self.td3.gather(l.sg, &mut sc.sg);
            let beta = self.settings.beta_imagination;
            let (actor, da) = self.td3.actor_and_da();
            let s_mean = img.run(
                actor.online_mut(),
                1,
                w,
                c,
                0,
                &sc.s[..n * l.s.len],
                &sc.sg[..n * l.sg.len],
                n,
                h,
                &mut self.elite_rng,
                Some(beta),
                FirstStep::Shared { da },
            );
            loss += beta * s_mean;
            (loss, Some(s_mean))
        } else {
            let (actor, da) = self.td3.actor_and_da();
            actor.backward(0, da, None);
            (loss, None)
        }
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
    ) -> f32 {
        let g_abs = &mut self.scratch.g_abs;
        for (j, &p) in self.phi.iter().enumerate() {
            g_abs[j] = obs[p] + subgoal[j];
        }
        let mut p = cm.prob(g_abs, obs);
        if let (Some(img), Some(w)) = (self.imagination.as_mut(), wm)
            && w.is_trained()
        {
            let h = self.settings.img_horizon;
            let q = img.run(
                self.td3.actor.online_mut(),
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

    /// The imagined-safety part of one actor step at horizon `h` (`1 ..= H_max`) on a fresh
    /// minibatch, with its own first actor call, whether or not the world model is trained.
    /// Its gradient is added to the actor's and applied by the next actor step. Returns
    /// `mean S`, or `None` without imagination or data.
    #[cfg(feature = "bench")]
    pub(crate) fn imagined_safety_alone(
        &mut self,
        rng: &mut Rng,
        wm: &mut WorldModel,
        cm: &mut CostModel,
        h: usize,
    ) -> Option<f32> {
        let img = self.imagination.as_mut()?;
        if self.td3.ring.is_empty() || h == 0 || h > self.settings.img_horizon {
            return None;
        }
        let n = self.td3.draw_batch(rng);
        let l = self.td3.records.layout;
        let sc = &mut self.scratch;
        self.td3.gather(l.s, &mut sc.s);
        self.td3.gather(l.sg, &mut sc.sg);
        let beta = self.settings.beta_imagination;
        Some(img.run(
            self.td3.actor.online_mut(),
            1,
            wm,
            cm,
            0,
            &sc.s[..n * l.s.len],
            &sc.sg[..n * l.sg.len],
            n,
            h,
            &mut self.elite_rng,
            Some(beta),
            FirstStep::Fresh,
        ))
    }

    /// A digest of every network, optimiser state and the multiplier.
    pub fn digest(&self) -> u64 {
        self.td3.digest_continue(0xCBF2_9CE4_8422_2325)
    }
}

crate::persist_fields!(Controller { td3, horizon_rng, elite_rng, safety_rng });

impl Controller {
    /// Bytes of the [`Persist`] form for `cfg` (`light`: without the transition ring).
    pub fn persist_bytes(cfg: &Config, light: bool, ring_len: usize) -> usize {
        Controller::td3_sizes(cfg).persist_bytes(light, ring_len) + 3 * crate::math::persist::RNG_BYTES
    }

    /// Transitions in the ring.
    pub fn records_held(&self) -> usize {
        self.td3.ring.len()
    }
}

impl Controller {
    /// Writes what acting and `safety` need: the actor's parameters and the safety stream.
    pub fn save_policy(&self, w: &mut Writer<'_>) {
        self.td3.actor.save_policy(w);
        self.safety_rng.save(w);
    }

    /// Reads what [`Controller::save_policy`] wrote.
    pub fn load_policy(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        self.td3.actor.load_policy(r)?;
        self.safety_rng.load(r)
    }
}
