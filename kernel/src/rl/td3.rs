//! TD3 (Fujimoto et al. 2018), allocation-free, as reusable pieces and a flat learner.
//!
//! - [`Actor`]: online and target `scale ⊙ tanh` policies with Adam, any number of
//!   activation slots (so a chain of actor calls can be differentiated end to end), a
//!   one-row fast path for acting, and target policy smoothing.
//! - [`TwinCritic`]: `Q1, Q2` and their targets, the `min` (reward) or `max` (cost) target,
//!   one Huber step on both heads, and `∂Q1/∂input` without parameter gradients for actor
//!   losses.
//! - [`Td3`]: the flat learner composing them with its own [`ReplayRing`], following
//!   sfujim's reference implementation (and CleanRL's reading of it):
//!
//! ```text
//! ã' = clip(π'(s') + clip(σ·ε, ±c), ±scale)
//! y  = r + γ(1 − d)·min(Q1', Q2')(s', ã')
//! L_Q = Huber(Q1(s, a), y) + Huber(Q2(s, a), y)                 one Adam step
//! every policy_delay critic steps:
//!     L_π = −mean Q1(s, π(s))                                    one Adam step on π
//!     θ' ← τ·θ + (1 − τ)·θ'  for Q1', Q2', π'
//! ```
//!
//! The ITES manager and controller compose [`Actor`] and [`TwinCritic`] directly with their
//! extra loss terms. Nothing allocates after construction.

mod actor;
mod critic;

pub use actor::{Actor, add_clipped_noise, add_exploration_noise};
pub use critic::{Reduce, TwinCritic};

use core::fmt;

use super::ReplayRing;
use crate::math::{FlushDenormals, Rng};
use crate::nn::{Activation, AdamConfig, Init, Mlp, MlpSpec, OutAct};

/// Heap bytes of an `Mlp` `inputs → hidden… → outputs` (ReLU hidden layers, a scaled-tanh
/// output when `scaled`, otherwise linear) built by `Mlp::with_slot_rows` with `slots` slots
/// holding `total_rows` rows, the largest `max_rows`, computed without allocating.
///
/// `Mlp::memory_bytes_impl` wants a spec; this mirrors its sum for a spec described by
/// widths, and takes the sizes of `Mlp`'s bookkeeping entries from two probes of that
/// function on a spec that owns no heap memory. The allocation tests check the result
/// against the bytes construction really keeps.
pub(crate) fn mlp_bytes(
    inputs: usize,
    hidden: &[usize],
    outputs: usize,
    scaled: bool,
    slots: usize,
    max_rows: usize,
    total_rows: usize,
) -> usize {
    let probe = MlpSpec {
        inputs: 1,
        hidden: Vec::new(),
        outputs: 1,
        hidden_act: Activation::Relu,
        out_act: OutAct::Identity,
        init: Init::TorchDefault,
    };
    // One linear layer of 2 parameters: 4·2 floats, one layer's l2 entry and shape entry.
    let bare = Mlp::memory_bytes_impl(&probe, 0, 0, 0);
    let per_slot = Mlp::memory_bytes_impl(&probe, 1, 0, 0) - bare;
    let per_layer = bare - 4 * 2 * size_of::<f32>();
    let layers = hidden.len() + 1;
    let mut params = 0;
    let mut prev = inputs;
    let mut max_width = inputs.max(outputs);
    let mut cols = inputs + outputs * (1 + scaled as usize);
    for &h in hidden {
        params += prev * h + h;
        prev = h;
        max_width = max_width.max(h);
        cols += h;
    }
    params += prev * outputs + outputs;
    let floats = 4 * params + 2 * max_rows * max_width + total_rows * cols;
    floats * size_of::<f32>()
        + slots * per_slot
        + layers * per_layer
        + size_of_val(hidden)
        + if scaled { outputs * size_of::<f32>() } else { 0 }
}

/// Settings of the flat TD3 learner. Noise parameters are in absolute action units.
#[derive(Clone, Debug, PartialEq)]
pub struct Td3Config {
    /// Hidden widths of the actor and of each critic head (ReLU).
    pub hidden: Vec<usize>,
    /// Actor Adam learning rate.
    pub actor_lr: f64,
    /// Critic Adam learning rate.
    pub critic_lr: f64,
    /// Critic Adam weight decay (PyTorch's L2 on every critic parameter).
    pub critic_wd: f64,
    /// Discount γ.
    pub gamma: f32,
    /// Polyak rate τ of all targets.
    pub tau: f64,
    /// Target policy smoothing σ.
    pub policy_noise: f32,
    /// Target policy smoothing clip c.
    pub noise_clip: f32,
    /// Exploration noise σ of [`Td3::act`].
    pub expl_sigma: f32,
    /// An actor step and target updates every `policy_delay` critic steps (the reference:
    /// 1; sfujim: 2).
    pub policy_delay: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Replay capacity in transitions.
    pub buffer_capacity: usize,
}

impl Default for Td3Config {
    /// The reference's networks and optimisers (300-300, actor 1e-4, critic 1e-3 with
    /// weight decay 1e-4, γ 0.99, τ 0.005, batch 128, no policy delay) with sfujim's noise
    /// for actions in ±1 (σ 0.2, c 0.5, exploration 0.1), and 10⁶ transitions.
    fn default() -> Td3Config {
        Td3Config {
            hidden: vec![300, 300],
            actor_lr: 1e-4,
            critic_lr: 1e-3,
            critic_wd: 1e-4,
            gamma: 0.99,
            tau: 0.005,
            policy_noise: 0.2,
            noise_clip: 0.5,
            expl_sigma: 0.1,
            policy_delay: 1,
            batch: 128,
            buffer_capacity: 1_000_000,
        }
    }
}

impl Td3Config {
    /// Checks every field (see [`Td3Error::Config`] for the messages).
    pub fn validate(&self) -> Result<(), Td3Error> {
        let bad = |what: &'static str| Err(Td3Error::Config(what));
        if self.hidden.contains(&0) {
            return bad("hidden widths must be positive");
        }
        if !(self.actor_lr.is_finite() && self.actor_lr > 0.0) {
            return bad("actor_lr must be finite and positive");
        }
        if !(self.critic_lr.is_finite() && self.critic_lr > 0.0) {
            return bad("critic_lr must be finite and positive");
        }
        if !(self.critic_wd.is_finite() && self.critic_wd >= 0.0) {
            return bad("critic_wd must be finite and non-negative");
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("gamma must be in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.tau) {
            return bad("tau must be in [0, 1]");
        }
        if !(self.policy_noise.is_finite() && self.policy_noise >= 0.0) {
            return bad("policy_noise must be finite and non-negative");
        }
        if !(self.noise_clip.is_finite() && self.noise_clip >= 0.0) {
            return bad("noise_clip must be finite and non-negative");
        }
        if !(self.expl_sigma.is_finite() && self.expl_sigma >= 0.0) {
            return bad("expl_sigma must be finite and non-negative");
        }
        if self.policy_delay == 0 {
            return bad("policy_delay must be at least 1");
        }
        if self.batch == 0 {
            return bad("batch must be positive");
        }
        if self.buffer_capacity == 0 {
            return bad("buffer_capacity must be positive");
        }
        Ok(())
    }
}

/// Errors of [`Td3`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Td3Error {
    /// An invalid [`Td3Config`] field, or invalid dimensions / action scales.
    Config(&'static str),
    /// A slice argument of the wrong length.
    Length {
        /// Which argument.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The expected length.
        want: usize,
    },
    /// A non-finite value in a transition or observation.
    NonFinite(&'static str),
}

impl fmt::Display for Td3Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Td3Error::Config(what) => write!(f, "invalid TD3 configuration: {what}"),
            Td3Error::Length { what, got, want } => write!(f, "{what} has {got} entries, expected {want}"),
            Td3Error::NonFinite(what) => write!(f, "{what} is not finite"),
        }
    }
}

impl std::error::Error for Td3Error {}

/// What one [`Td3::update`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Td3Report {
    /// Rows of the minibatch (0 when the buffer was empty and nothing ran).
    pub batch: usize,
    /// `Huber(Q1, y) + Huber(Q2, y)` before the step.
    pub critic_loss: f32,
    /// `−mean Q1(s, π(s))` before the actor step, when one ran.
    pub actor_loss: Option<f32>,
}

/// The flat TD3 learner: an [`Actor`], a [`TwinCritic`] over `[s, a]`, and a replay ring
/// of records `[s, a, r, s', done]`.
#[derive(Clone, Debug)]
pub struct Td3 {
    cfg: Td3Config,
    obs: usize,
    act: usize,
    actor: Actor,
    critic: TwinCritic,
    ring: ReplayRing,
    idx: Vec<usize>,
    /// `batch` each: target values, then regression targets.
    tq: Vec<f32>,
    y: Vec<f32>,
    /// `batch × (obs + act)`: `∂Q1/∂[s, a]`, then `batch × act`: dL/du.
    dq: Vec<f32>,
    du: Vec<f32>,
    critic_steps: u64,
}

impl Td3 {
    /// A learner for observations of `obs_dim` floats and actions in `[−scale, scale]`
    /// (`scale.len()` actions), its weights drawn from `init` (actor, then Q1, then Q2).
    pub fn new(cfg: &Td3Config, obs_dim: usize, scale: &[f32], init: &mut Rng) -> Result<Td3, Td3Error> {
        let _fp = FlushDenormals::new();
        cfg.validate()?;
        if obs_dim == 0 {
            return Err(Td3Error::Config("obs_dim must be positive"));
        }
        if scale.is_empty() || !scale.iter().all(|s| s.is_finite() && *s > 0.0) {
            return Err(Td3Error::Config("action scales must be finite, positive and at least one"));
        }
        let act = scale.len();
        let b = cfg.batch;
        let actor = Actor::new(obs_dim, &cfg.hidden, scale, AdamConfig::new(cfg.actor_lr), b, 1, init);
        let critic_adam = AdamConfig::new(cfg.critic_lr).weight_decay(cfg.critic_wd);
        let critic = TwinCritic::new(obs_dim + act, &cfg.hidden, critic_adam, b, init);
        Ok(Td3 {
            cfg: cfg.clone(),
            obs: obs_dim,
            act,
            actor,
            critic,
            ring: ReplayRing::new(Td3::record_width(obs_dim, act), cfg.buffer_capacity),
            idx: vec![0; b],
            tq: vec![0.0; b],
            y: vec![0.0; b],
            dq: vec![0.0; b * (obs_dim + act)],
            du: vec![0.0; b * act],
            critic_steps: 0,
        })
    }

    /// Floats per replay record, `[s, a, r, s', done]`.
    pub fn record_width(obs_dim: usize, act_dim: usize) -> usize {
        2 * obs_dim + act_dim + 2
    }

    /// Heap bytes [`Td3::new`] keeps for these arguments, computed without allocating.
    pub fn memory_bytes(cfg: &Td3Config, obs_dim: usize, act_dim: usize) -> usize {
        let b = cfg.batch;
        cfg.hidden.len() * size_of::<usize>()
            + Actor::memory_bytes(obs_dim, &cfg.hidden, act_dim, b, 1)
            + TwinCritic::memory_bytes(obs_dim + act_dim, &cfg.hidden, b)
            + ReplayRing::memory_bytes(Td3::record_width(obs_dim, act_dim), cfg.buffer_capacity)
            + b * size_of::<usize>()
            + (2 * b + b * (obs_dim + act_dim) + b * act_dim) * size_of::<f32>()
    }

    /// The configuration.
    pub fn config(&self) -> &Td3Config {
        &self.cfg
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.act
    }

    /// The actor.
    pub fn actor(&self) -> &Actor {
        &self.actor
    }

    /// The actor, mutable.
    pub fn actor_mut(&mut self) -> &mut Actor {
        &mut self.actor
    }

    /// The critics.
    pub fn critic(&self) -> &TwinCritic {
        &self.critic
    }

    /// The critics, mutable.
    pub fn critic_mut(&mut self) -> &mut TwinCritic {
        &mut self.critic
    }

    /// The replay ring.
    pub fn replay(&self) -> &ReplayRing {
        &self.ring
    }

    /// Critic steps taken so far.
    pub fn critic_steps(&self) -> u64 {
        self.critic_steps
    }

    /// The action for `obs`: `π(obs)`, plus with `explore` Gaussian noise of σ =
    /// `expl_sigma` from `rng`, clipped to `±scale`.
    pub fn act(
        &mut self,
        obs: &[f32],
        explore: bool,
        rng: &mut Rng,
        out: &mut [f32],
    ) -> Result<(), Td3Error> {
        let _fp = FlushDenormals::new();
        check_len("obs", obs.len(), self.obs)?;
        check_len("action", out.len(), self.act)?;
        if !obs.iter().all(|v| v.is_finite()) {
            return Err(Td3Error::NonFinite("obs"));
        }
        self.actor.act(obs, out);
        if explore {
            add_exploration_noise(out, self.actor.scale(), self.cfg.expl_sigma, rng);
        }
        Ok(())
    }

    /// A uniform random action in `[−scale, scale)` (warm-up exploration).
    pub fn random_action(&self, rng: &mut Rng, out: &mut [f32]) -> Result<(), Td3Error> {
        check_len("action", out.len(), self.act)?;
        for (o, &s) in out.iter_mut().zip(self.actor.scale()) {
            *o = rng.range_f32(-s, s);
        }
        Ok(())
    }

    /// Stores the transition `(s, a, r, s', done)`.
    pub fn store(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<(), Td3Error> {
        check_len("s", s.len(), self.obs)?;
        check_len("a", a.len(), self.act)?;
        check_len("s2", s2.len(), self.obs)?;
        let finite = |x: &[f32]| x.iter().all(|v| v.is_finite());
        if !(finite(s) && finite(a) && finite(s2) && r.is_finite()) {
            return Err(Td3Error::NonFinite("transition"));
        }
        let (o, k) = (self.obs, self.act);
        self.ring.push_with(|rec| {
            rec[..o].copy_from_slice(s);
            rec[o..o + k].copy_from_slice(a);
            rec[o + k] = r;
            rec[o + k + 1..2 * o + k + 1].copy_from_slice(s2);
            rec[2 * o + k + 1] = if done { 1.0 } else { 0.0 };
        });
        Ok(())
    }

    /// One TD3 iteration (see the module docs): a batch drawn from `rng` with the reference
    /// rule ([`ReplayRing::sample`]), target smoothing noise from `rng` (after the batch), one
    /// critic step, and every `policy_delay` critic steps an actor step and the Polyak
    /// updates. Does nothing (batch 0) while the buffer is empty.
    pub fn update(&mut self, rng: &mut Rng) -> Td3Report {
        let _fp = FlushDenormals::new();
        let n = self.ring.sample(rng, self.cfg.batch, &mut self.idx);
        if n == 0 {
            return Td3Report { batch: 0, critic_loss: 0.0, actor_loss: None };
        }
        let (o, k) = (self.obs, self.act);
        let cin = o + k;
        let idx = &self.idx[..n];

        // Target: ã' = clip(π'(s') + clip(σε, ±c), ±scale); y = r + γ(1 − d)·min(Q1', Q2').
        let x = self.actor.target_input_mut(n);
        for (row, &i) in x.chunks_exact_mut(o).zip(idx) {
            row.copy_from_slice(&self.ring.get(i)[cin + 1..cin + 1 + o]);
        }
        self.actor.target_forward_staged(n);
        let a2 = self.actor.smoothed_target_action(self.cfg.policy_noise, self.cfg.noise_clip, rng);
        let x = self.critic.target_input_mut(n);
        for ((row, &i), a) in x.chunks_exact_mut(cin).zip(idx).zip(a2.chunks_exact(k)) {
            row[..o].copy_from_slice(&self.ring.get(i)[cin + 1..cin + 1 + o]);
            row[o..].copy_from_slice(a);
        }
        self.critic.target_value_staged(n, Reduce::Min, &mut self.tq[..n]);
        let gamma = self.cfg.gamma;
        for ((y, &t), &i) in self.y.iter_mut().zip(&self.tq[..n]).zip(idx) {
            let rec = self.ring.get(i);
            let not_done = 1.0 - rec[2 * o + k + 1];
            *y = rec[cin] + not_done * gamma * t;
        }

        // Critic: Huber on both heads at [s, a].
        let x = self.critic.input_mut(n);
        for (row, &i) in x.chunks_exact_mut(cin).zip(idx) {
            row.copy_from_slice(&self.ring.get(i)[..cin]);
        }
        let critic_loss = self.critic.step_staged(&self.y[..n], n);
        self.critic_steps += 1;

        let mut actor_loss = None;
        if self.critic_steps.is_multiple_of(self.cfg.policy_delay as u64) {
            let x = self.actor.input_mut(0, n);
            for (row, &i) in x.chunks_exact_mut(o).zip(&self.idx[..n]) {
                row.copy_from_slice(&self.ring.get(i)[..o]);
            }
            actor_loss = Some(self.actor_q_grad_staged(n));
            self.actor.step();
            self.critic.soft_update(self.cfg.tau);
            self.actor.soft_update(self.cfg.tau);
        }
        Td3Report { batch: n, critic_loss, actor_loss }
    }

    /// Adds the gradient of `L_π = −mean_r Q1(s_r, π(s_r))` over the `n` states `states`
    /// (`n × obs_dim`) to the actor's gradients (critic parameters get none) and returns
    /// `L_π`. [`Td3::update`] runs exactly this before its actor step.
    pub fn actor_loss_grad(&mut self, states: &[f32], n: usize) -> f32 {
        let _fp = FlushDenormals::new();
        assert!(n <= self.cfg.batch, "Td3::actor_loss_grad: {n} rows exceed the batch {}", self.cfg.batch);
        self.actor.input_mut(0, n).copy_from_slice(states);
        self.actor_q_grad_staged(n)
    }

    /// [`Td3::actor_loss_grad`] on states already in the actor's slot 0.
    fn actor_q_grad_staged(&mut self, n: usize) -> f32 {
        let (o, k) = (self.obs, self.act);
        let cin = o + k;
        self.actor.forward_staged(0, n);
        let s = self.actor.input_mut(0, n);
        let x = self.critic.input_mut(n);
        for (row, st) in x.chunks_exact_mut(cin).zip(s.chunks_exact(o)) {
            row[..o].copy_from_slice(st);
        }
        let u = self.actor.output(0);
        for (row, a) in x.chunks_exact_mut(cin).zip(u.chunks_exact(k)) {
            row[o..].copy_from_slice(a);
        }
        let w = (-1.0 / n as f64) as f32;
        let dq = &mut self.dq[..n * cin];
        let q = self.critic.q1_input_grad_staged(n, w, dq);
        let loss = -(q.iter().map(|&v| v as f64).sum::<f64>() / n as f64) as f32;
        for (du, row) in self.du.chunks_exact_mut(k).zip(dq.chunks_exact(cin)) {
            du.copy_from_slice(&row[o..]);
        }
        self.actor.backward(0, &self.du[..n * k], None);
        loss
    }

    /// FNV-1a digest of every weight, Adam moment and step count (actor, then critics),
    /// and of the number of critic steps.
    pub fn digest(&self) -> u64 {
        let h = self.actor.digest();
        let h = self.critic.digest_continue(h);
        actor::digest_steps(h, self.critic_steps)
    }
}

fn check_len(what: &'static str, got: usize, want: usize) -> Result<(), Td3Error> {
    if got == want { Ok(()) } else { Err(Td3Error::Length { what, got, want }) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> Td3Config {
        Td3Config { hidden: vec![8, 8], batch: 4, buffer_capacity: 16, ..Td3Config::default() }
    }

    #[test]
    fn config_validation_names_the_bad_field() {
        assert!(Td3Config::default().validate().is_ok());
        type Case = (fn(&mut Td3Config), &'static str);
        let cases: [Case; 8] = [
            (|c| c.hidden = vec![4, 0], "hidden"),
            (|c| c.actor_lr = f64::NAN, "actor_lr"),
            (|c| c.critic_wd = -1.0, "critic_wd"),
            (|c| c.gamma = 1.5, "gamma"),
            (|c| c.noise_clip = -0.1, "noise_clip"),
            (|c| c.policy_delay = 0, "policy_delay"),
            (|c| c.batch = 0, "batch"),
            (|c| c.buffer_capacity = 0, "buffer_capacity"),
        ];
        for (mutate, field) in cases {
            let mut c = small();
            mutate(&mut c);
            match c.validate() {
                Err(Td3Error::Config(msg)) => assert!(msg.starts_with(field), "{field}: {msg}"),
                other => panic!("{field}: {other:?}"),
            }
        }
        let mut rng = Rng::stream(1, "td3.unit");
        assert!(Td3::new(&small(), 0, &[1.0], &mut rng).is_err());
        assert!(Td3::new(&small(), 3, &[], &mut rng).is_err());
        assert!(Td3::new(&small(), 3, &[1.0, -1.0], &mut rng).is_err());
    }

    #[test]
    fn bad_inputs_are_errors_and_change_nothing() {
        let mut rng = Rng::stream(2, "td3.unit");
        let mut td3 = Td3::new(&small(), 3, &[1.0, 2.0], &mut rng).unwrap();
        let mut a = [0.0f32; 2];
        assert_eq!(
            td3.act(&[0.0; 2], false, &mut rng, &mut a),
            Err(Td3Error::Length { what: "obs", got: 2, want: 3 })
        );
        assert_eq!(td3.act(&[0.0, f32::NAN, 0.0], false, &mut rng, &mut a), Err(Td3Error::NonFinite("obs")));
        assert!(td3.store(&[0.0; 3], &[0.0; 3], 0.0, &[0.0; 3], false).is_err());
        assert!(td3.store(&[0.0; 3], &[0.0; 2], f32::INFINITY, &[0.0; 3], false).is_err());
        assert!(td3.replay().is_empty());
        assert_eq!(td3.update(&mut rng).batch, 0);
        assert_eq!(td3.critic_steps(), 0);
    }

    #[test]
    fn targets_start_as_copies_and_actions_respect_bounds() {
        let mut rng = Rng::stream(3, "td3.unit");
        let cfg = Td3Config { expl_sigma: 5.0, ..small() };
        let mut td3 = Td3::new(&cfg, 3, &[0.5, 2.0], &mut rng).unwrap();
        assert_eq!(td3.actor().online().params(), td3.actor().target().params());
        assert_eq!(td3.critic().q1().params(), td3.critic().q1_target().params());
        assert_eq!(td3.critic().q2().params(), td3.critic().q2_target().params());
        assert_ne!(td3.critic().q1().params(), td3.critic().q2().params());
        let mut a = [0.0f32; 2];
        for k in 0..50 {
            let obs = [k as f32 * 0.1 - 2.5, 1.0, -0.5];
            td3.act(&obs, true, &mut rng, &mut a).unwrap();
            assert!(a[0].abs() <= 0.5 && a[1].abs() <= 2.0, "{a:?}");
            td3.random_action(&mut rng, &mut a).unwrap();
            assert!(a[0].abs() <= 0.5 && a[1].abs() <= 2.0, "{a:?}");
            td3.store(&obs, &a, -1.0, &obs, k % 7 == 0).unwrap();
        }
        // The record layout [s, a, r, s', done].
        let rec = td3.replay().get(td3.replay().len() - 1);
        assert_eq!(rec.len(), Td3::record_width(3, 2));
        assert_eq!(&rec[3..5], &a);
        assert_eq!(rec[5], -1.0);
        assert_eq!(rec[9], (49 % 7 == 0) as u8 as f32);
    }

    #[test]
    fn policy_delay_spaces_actor_steps_and_target_updates() {
        let mut rng = Rng::stream(4, "td3.unit");
        let cfg = Td3Config { policy_delay: 3, ..small() };
        let mut td3 = Td3::new(&cfg, 3, &[1.0], &mut rng).unwrap();
        for k in 0..10 {
            let s = [k as f32 * 0.1, 0.2, -0.3];
            td3.store(&s, &[0.5], -0.1 * k as f32, &s, false).unwrap();
        }
        let target0 = td3.actor().target().digest();
        for i in 1..=6u64 {
            let r = td3.update(&mut rng);
            assert_eq!(r.batch, 4);
            assert_eq!(r.actor_loss.is_some(), i % 3 == 0, "update {i}");
            assert_eq!(td3.actor().online().adam_steps(), i / 3);
            assert_eq!(td3.critic().q1().adam_steps(), i);
            if i < 3 {
                assert_eq!(td3.actor().target().digest(), target0);
            }
        }
        assert_ne!(td3.actor().target().digest(), target0);
    }
}
