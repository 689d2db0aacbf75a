//! The TD3 step every learner of the kernel shares: the replay ring, the actor, the twin
//! critics, an optional cost critic with its PID multiplier, and the critic-target step.
//!
//! ```text
//! ã' = clip(π'(x') + clip(σ·scale·ε, ±c·scale), ±scale)          x, x': the policy's inputs
//! y  = r + γᵏ(1 − d)·min(Q1', Q2')(x', ã')     Huber on Q1, Q2 at (x, a), one Adam step
//! y_c = c + γᵏ(1 − d)·max(Qc1', Qc2')(x', ã')  (with a cost critic) likewise on Qc1, Qc2
//! every policy_delay critic steps, the learner's own actor loss, then
//!     one Adam step on π;  θ' ← τ·θ + (1 − τ)·θ' for every target;  λ ← PID(J_c)
//! ```
//!
//! A learner says how its records feed this step through [`Td3Records`]: the policy's input at
//! a record's state and next state, and where its action, reward, done flag and cost lie. The
//! critics' input is always the policy's input followed by the action. γ is per agent step and
//! a record spans k of them (the manager's segment: k = c); σ and c are fractions of each
//! action's half-range. Nothing allocates after construction.

use super::{Actor, Reduce, Td3Config, TwinCritic};
use crate::math::Rng;
use crate::nn::AdamConfig;
use crate::nn::dense_param_count;
use crate::nn::optim::digest_continue;
use crate::rl::record::Field;
use crate::rl::{PidConfig, PidLagrangian, ReplayRing};

/// How a learner's replay records feed the TD3 step.
pub trait Td3Records {
    /// Floats of the policy's input.
    fn policy_inputs(&self) -> usize;
    /// Writes the policy's input at the record's state into `row`.
    fn policy_input(&self, rec: &[f32], row: &mut [f32]);
    /// Writes the policy's input at the record's next state into `row`.
    fn next_policy_input(&self, rec: &[f32], row: &mut [f32]);
    /// The stored action.
    fn action(&self) -> Field;
    /// The reward (one float).
    fn reward(&self) -> Field;
    /// The done flag (one float, 0 or 1).
    fn done(&self) -> Field;
    /// The cost (one float), read by a cost critic.
    fn cost(&self) -> Field;
}

/// The sizes of a [`Td3Core`], from which it is built and its memory is counted.
#[derive(Clone, Copy, Debug)]
pub struct Td3Sizes<'a> {
    /// Floats of the policy's input.
    pub policy_inputs: usize,
    /// Actions (the policy's outputs).
    pub actions: usize,
    /// Hidden widths of the actor and of each critic head.
    pub hidden: &'a [usize],
    /// Minibatch rows.
    pub batch: usize,
    /// Replay capacity in records.
    pub capacity: usize,
    /// Floats per record.
    pub record_width: usize,
    /// Training slots of the actor (a chain of actor calls needs one per call).
    pub actor_slots: usize,
    /// The actor keeps untransposed weights for its input gradients.
    pub untransposed_actor: bool,
    /// A cost critic (max target) and its PID multiplier are trained.
    pub cost_critic: bool,
    /// Agent steps one record spans (the manager's period; 1 for a per-step learner): a
    /// record's target discounts by `γ^record_steps`.
    pub record_steps: usize,
}

impl Td3Sizes<'_> {
    fn critic_inputs(&self) -> usize {
        self.policy_inputs + self.actions
    }

    /// Heap bytes of the core's batch scratch.
    fn scratch_bytes(&self) -> usize {
        let b = self.batch;
        b * size_of::<usize>() + (2 * b + b * self.critic_inputs() + b * self.actions) * size_of::<f32>()
    }

    /// Heap bytes a [`Td3Core`] of these sizes holds.
    pub fn memory_bytes(&self) -> usize {
        let actor =
            Actor::memory_bytes(self.policy_inputs, self.hidden, self.actions, self.batch, self.actor_slots)
                + if self.untransposed_actor {
                    Actor::untransposed_weights_bytes(self.policy_inputs, self.hidden, self.actions)
                } else {
                    0
                };
        let critics = (1 + self.cost_critic as usize)
            * TwinCritic::memory_bytes(self.critic_inputs(), self.hidden, self.batch);
        actor + critics + ReplayRing::memory_bytes(self.record_width, self.capacity) + self.scratch_bytes()
    }
}

/// The scalar settings used inside a step (copied from the configuration).
#[derive(Clone, Copy, Debug)]
struct StepSettings {
    batch: usize,
    /// The discount per record, `γ^record_steps` rounded once to single precision.
    gamma: f32,
    tau: f64,
    policy_noise: f64,
    noise_clip: f64,
    policy_delay: usize,
}

/// The discount of a record spanning `steps` agent steps at `gamma` per step, rounded once to
/// single precision: a preset's per-step γ = 0.99^(1/c) gives the reference's 0.99 per segment
/// bit for bit.
pub fn record_discount(gamma: f64, steps: usize) -> f32 {
    let k = i32::try_from(steps.max(1)).unwrap_or(i32::MAX);
    gamma.powi(k) as f32
}

/// Losses of one critic step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CriticLosses {
    /// Rows of the minibatch (0: the ring was empty and nothing ran).
    pub rows: usize,
    /// `Huber(Q1, y) + Huber(Q2, y)` before the step.
    pub critic: f32,
    /// The cost critic's loss (0 without one).
    pub cost_critic: f32,
}

/// The replay ring, actor, critics, optional cost critic and PID of one TD3 learner.
#[derive(Clone, Debug)]
pub struct Td3Core<R> {
    // State.
    /// How records feed the step.
    pub records: R,
    pub ring: ReplayRing,
    pub actor: Actor,
    pub critic: TwinCritic,
    /// The cost critic (max target), trained with the PID multiplier `pid`.
    pub cost_critic: Option<TwinCritic>,
    pid: PidLagrangian,
    critic_steps: u64,
    settings: StepSettings,
    // Scratch.
    scratch: Scratch,
}

/// The core's buffers for the current minibatch (nothing in them outlives a step).
#[derive(Clone, Debug)]
struct Scratch {
    idx: Vec<usize>,
    rows: usize,
    q_next: Vec<f32>,
    y: Vec<f32>,
    /// `batch × (policy inputs + actions)`: ∂Q/∂[x, a] of the actor loss.
    dq: Vec<f32>,
    /// `batch × actions`: dL/da of the actor loss.
    da: Vec<f32>,
}

impl<R: Td3Records> Td3Core<R> {
    /// A core of sizes `z` with the settings of `cfg`, actions bounded by `scale`, weights
    /// drawn from `rng` (actor, then Q1, Q2, then the cost critic's Q1, Q2). `pid` configures
    /// the multiplier of the cost critic (unused without one).
    pub fn new(
        z: &Td3Sizes<'_>,
        cfg: &Td3Config,
        scale: &[f32],
        pid: PidConfig,
        records: R,
        rng: &mut Rng,
    ) -> Self {
        assert_eq!(records.policy_inputs(), z.policy_inputs, "Td3Core: policy input width");
        assert_eq!(scale.len(), z.actions, "Td3Core: one scale per action");
        let b = z.batch;
        let actor_adam = AdamConfig::new(cfg.actor_lr);
        let critic_adam = AdamConfig::new(cfg.critic_lr).weight_decay(cfg.critic_weight_decay);
        let mut actor = Actor::new(z.policy_inputs, z.hidden, scale, actor_adam, b, z.actor_slots, rng);
        if z.untransposed_actor {
            actor = actor.with_untransposed_weights();
        }
        let critic = TwinCritic::new(z.critic_inputs(), z.hidden, critic_adam, b, rng);
        let cost_critic =
            z.cost_critic.then(|| TwinCritic::new(z.critic_inputs(), z.hidden, critic_adam, b, rng));
        Td3Core {
            records,
            ring: ReplayRing::new(z.record_width, z.capacity),
            actor,
            critic,
            cost_critic,
            pid: PidLagrangian::new(pid),
            critic_steps: 0,
            settings: StepSettings {
                batch: b,
                gamma: record_discount(cfg.gamma, z.record_steps),
                tau: cfg.tau,
                policy_noise: cfg.policy_noise,
                noise_clip: cfg.noise_clip,
                policy_delay: cfg.policy_delay,
            },
            scratch: Scratch {
                idx: vec![0; b],
                rows: 0,
                q_next: vec![0.0; b],
                y: vec![0.0; b],
                dq: vec![0.0; b * z.critic_inputs()],
                da: vec![0.0; b * z.actions],
            },
        }
    }

    /// Appends a record of `fields` (in layout order) followed by its outcome: reward, done
    /// flag (0 or 1) and cost, the layout of the ITES learners' records.
    pub fn store_with_outcome(&mut self, fields: &[&[f32]], reward: f32, done: bool, cost: f32) {
        let outcome = [reward, if done { 1.0 } else { 0.0 }, cost];
        let w = self.ring.width();
        self.ring.push_with(|rec| {
            let mut at = 0;
            for f in fields.iter().chain([&&outcome[..]]) {
                rec[at..at + f.len()].copy_from_slice(f);
                at += f.len();
            }
            assert_eq!(at, w, "Td3Core::store_with_outcome: fields of {at} floats for records of {w}");
        });
    }

    /// λ of the PID multiplier (0 without a cost critic).
    pub fn lambda(&self) -> f64 {
        if self.cost_critic.is_some() { self.pid.lambda() } else { 0.0 }
    }

    /// Critic steps taken so far.
    pub fn critic_steps(&self) -> u64 {
        self.critic_steps
    }

    /// Rows of the current minibatch.
    pub fn rows(&self) -> usize {
        self.scratch.rows
    }

    /// Declares `n` rows staged by the caller in the actor's slot 0 (instead of a minibatch
    /// drawn by [`Td3Core::critic_step`]), for [`Td3Core::q_loss_grad`].
    pub(crate) fn set_rows(&mut self, n: usize) {
        assert!(n <= self.settings.batch, "Td3Core: {n} rows exceed the batch {}", self.settings.batch);
        self.scratch.rows = n;
    }

    /// The records of the current minibatch, in batch order.
    pub fn batch(&self) -> impl Iterator<Item = &[f32]> + '_ {
        self.scratch.idx[..self.scratch.rows].iter().map(|&i| self.ring.get(i))
    }

    /// Copies `field` of every record of the minibatch into consecutive rows of `dst`.
    pub fn gather(&self, field: Field, dst: &mut [f32]) {
        let w = field.len;
        for (row, rec) in dst[..self.scratch.rows * w].chunks_exact_mut(w).zip(self.batch()) {
            row.copy_from_slice(field.of(rec));
        }
    }

    /// Draws a minibatch (the ring's sampling rule) and takes one critic step, and one
    /// cost-critic step with a cost critic, on the same smoothed target actions (noise drawn
    /// from `rng` after the batch). Does nothing (0 rows) while the ring is empty.
    pub fn critic_step(&mut self, rng: &mut Rng) -> CriticLosses {
        let n = self.draw_batch(rng);
        if n == 0 {
            return CriticLosses::default();
        }
        let s = self.settings;
        let rec = &self.records;
        let pin = rec.policy_inputs();
        let cin = pin + self.actor.actions();
        let idx = &self.scratch.idx[..n];

        // ã' = clip(π'(x') + clip(σε, ±c), ±scale)
        let x = self.actor.target_input_mut(n);
        for (row, &i) in x.chunks_exact_mut(pin).zip(idx) {
            rec.next_policy_input(self.ring.get(i), row);
        }
        self.actor.target_forward_staged(n);
        let a_next = self.actor.smoothed_target_action(s.policy_noise, s.noise_clip, rng);

        // y = r + γ(1 − d)·min(Q1', Q2')(x', ã');  Huber on both heads at (x, a).
        let batch = TdBatch { rec, ring: &self.ring, idx, a_next, gamma: s.gamma };
        let (q, y) = (&mut self.scratch.q_next, &mut self.scratch.y);
        let mut losses = CriticLosses { rows: n, ..CriticLosses::default() };
        losses.critic = batch.step(&mut self.critic, Reduce::Min, rec.reward(), q, y);
        // y_c = c + γ(1 − d)·max(Qc1', Qc2')(x', ã')
        if let Some(qc) = &mut self.cost_critic {
            losses.cost_critic = batch.step(qc, Reduce::Max, rec.cost(), q, y);
        }
        debug_assert_eq!(self.critic.inputs(), cin);
        self.critic_steps += 1;
        losses
    }

    /// Draws a minibatch with the ring's sampling rule (all of it in insertion order while it
    /// holds at most a batch) and returns its rows.
    pub fn draw_batch(&mut self, rng: &mut Rng) -> usize {
        self.scratch.rows = self.ring.sample(rng, self.settings.batch, &mut self.scratch.idx);
        self.scratch.rows
    }

    /// Whether the critic step just taken is one at which the actor learns (every
    /// `policy_delay` critic steps).
    pub fn actor_due(&self) -> bool {
        self.scratch.rows > 0 && self.critic_steps.is_multiple_of(self.settings.policy_delay as u64)
    }

    /// Stages the policy's inputs of the minibatch in the actor's slot 0 and runs the actor
    /// there; returns the `rows × actions` actions `π(x)`.
    pub fn policy_forward(&mut self) -> &[f32] {
        let n = self.scratch.rows;
        let pin = self.records.policy_inputs();
        let x = self.actor.input_mut(0, n);
        for (row, &i) in x.chunks_exact_mut(pin).zip(&self.scratch.idx[..n]) {
            self.records.policy_input(self.ring.get(i), row);
        }
        self.actor.forward_staged(0, n)
    }

    /// At the actions of the last [`Td3Core::policy_forward`]: the value of
    /// `(−mean Q1(x, π(x)) + λ·mean Qc1(x, π(x))) / (1 + λ)` (λ = 0 without a cost critic)
    /// and its gradient with respect to the actions, kept for [`Td3Core::actor_and_da`]. The
    /// critics' parameters get no gradient.
    pub fn q_loss_grad(&mut self) -> f32 {
        let n = self.scratch.rows;
        let lambda = self.lambda() as f32;
        let norm = 1.0 / (1.0 + lambda);
        let mut loss = -norm * self.q1_at_policy(false, -norm / n as f32, false);
        if self.cost_critic.is_some() {
            loss += lambda * norm * self.q1_at_policy(true, lambda * norm / n as f32, true);
        }
        loss
    }

    /// `mean Q1(x, π(x))` of the critic (or the cost critic), with `weight·∂Q1/∂a` written to
    /// (or added to, with `add`) dL/da.
    fn q1_at_policy(&mut self, cost: bool, weight: f32, add: bool) -> f32 {
        let n = self.scratch.rows;
        let (pin, act) = (self.records.policy_inputs(), self.actor.actions());
        let cin = pin + act;
        let critic = if cost { self.cost_critic.as_mut().expect("a cost critic") } else { &mut self.critic };
        let x = critic.input_mut(n);
        let staged = self.actor.input_mut(0, n);
        for (row, xs) in x.chunks_exact_mut(cin).zip(staged.chunks_exact(pin)) {
            row[..pin].copy_from_slice(xs);
        }
        for (row, a) in x.chunks_exact_mut(cin).zip(self.actor.output(0).chunks_exact(act)) {
            row[pin..].copy_from_slice(a);
        }
        let q = critic.q1_input_grad_staged(n, weight, &mut self.scratch.dq[..n * cin]);
        let mean_q = mean(q);
        for (da, dq) in
            self.scratch.da[..n * act].chunks_exact_mut(act).zip(self.scratch.dq.chunks_exact(cin))
        {
            if add {
                for (d, &g) in da.iter_mut().zip(&dq[pin..]) {
                    *d += g;
                }
            } else {
                da.copy_from_slice(&dq[pin..]);
            }
        }
        mean_q
    }

    /// The actor and the dL/da of the last [`Td3Core::q_loss_grad`] (`rows × actions`), to
    /// back-propagate it (alone, or with further terms that share the first actor call).
    pub fn actor_and_da(&mut self) -> (&mut Actor, &[f32]) {
        let n = self.scratch.rows * self.actor.actions();
        (&mut self.actor, &self.scratch.da[..n])
    }

    /// Ends an actor step: one Adam step on the actor, the Polyak updates of every target,
    /// and with a cost critic `λ ← PID(j_c)`.
    pub fn finish_actor_step(&mut self, j_c: f64) {
        let tau = self.settings.tau;
        self.actor.step();
        self.actor.soft_update(tau);
        self.critic.soft_update(tau);
        if let Some(qc) = &mut self.cost_critic {
            qc.soft_update(tau);
            self.pid.update(j_c);
        }
    }

    /// Continues an FNV-1a digest over the actor, the critics, the cost critic, and λ of the
    /// PID (as `f32`).
    pub fn digest_continue(&self, h: u64) -> u64 {
        let mut h = self.actor.digest_continue(h);
        h = self.critic.digest_continue(h);
        if let Some(qc) = &self.cost_critic {
            h = qc.digest_continue(h);
        }
        digest_continue(h, &[self.pid.lambda() as f32])
    }
}

/// A minibatch and its smoothed target actions, for the TD steps of the critics.
struct TdBatch<'a, R> {
    rec: &'a R,
    ring: &'a ReplayRing,
    idx: &'a [usize],
    a_next: &'a [f32],
    gamma: f32,
}

impl<R: Td3Records> TdBatch<'_, R> {
    /// One TD step of `critic`: `y = v + γ(1 − d)·reduce(Q1', Q2')(x', ã')` with `v` the
    /// record's field `value` (reward or cost), then Huber on both heads at `(x, a)`.
    fn step(
        &self,
        critic: &mut TwinCritic,
        reduce: Reduce,
        value: Field,
        q_next: &mut [f32],
        y: &mut [f32],
    ) -> f32 {
        let (rec, ring, idx) = (self.rec, self.ring, self.idx);
        let n = idx.len();
        let pin = rec.policy_inputs();
        let act = self.a_next.len() / n;
        let cin = pin + act;
        let x = critic.target_input_mut(n);
        for ((row, &i), a) in x.chunks_exact_mut(cin).zip(idx).zip(self.a_next.chunks_exact(act)) {
            rec.next_policy_input(ring.get(i), &mut row[..pin]);
            row[pin..].copy_from_slice(a);
        }
        critic.target_value_staged(n, reduce, &mut q_next[..n]);
        for ((y, &q), &i) in y.iter_mut().zip(&q_next[..n]).zip(idx) {
            let r = ring.get(i);
            *y = value.scalar(r) + self.gamma * (1.0 - rec.done().scalar(r)) * q;
        }
        let x = critic.input_mut(n);
        for (row, &i) in x.chunks_exact_mut(cin).zip(idx) {
            let r = ring.get(i);
            rec.policy_input(r, &mut row[..pin]);
            row[pin..].copy_from_slice(rec.action().of(r));
        }
        critic.step_staged(&y[..n], n)
    }
}

/// `mean(v)` accumulated in `f64` (0 for an empty slice).
pub(crate) fn mean(v: &[f32]) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    (v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64) as f32
}

crate::persist_fields!(impl[R] Td3Core<R> { ring, actor, critic, cost_critic, pid, critic_steps });

impl Td3Sizes<'_> {
    /// Bytes of the [`Persist`] form of a core of these sizes; `light`: without the ring (the
    /// update guard's snapshot); `ring_len`: records held.
    pub fn persist_bytes(&self, light: bool, ring_len: usize) -> usize {
        let actor = dense_param_count(self.policy_inputs, self.hidden, self.actions);
        let critics = TwinCritic::persist_bytes(dense_param_count(self.critic_inputs(), self.hidden, 1));
        let ring = if light {
            0
        } else {
            3 * 8 + crate::math::persist::slice_bytes(ring_len * self.record_width, 4)
        };
        ring + Actor::persist_bytes(actor)
            + critics
            + 1
            + if self.cost_critic { critics } else { 0 }
            + PidLagrangian::PERSIST_BYTES
            + 8
    }
}
