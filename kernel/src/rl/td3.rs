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
pub mod core;
mod critic;

pub use self::core::{CriticLosses, Td3Core, Td3Records, Td3Sizes, record_discount};
pub use actor::{Actor, add_clipped_noise, add_exploration_noise, of_range};
pub use critic::{Reduce, TwinCritic};

use ::core::fmt;

use super::check::{self, Checked};
use super::record::Field;
use super::{PidConfig, ReplayRing};
use crate::math::{AgentFpEnv, Rng};

/// The settings of a TD3 learner (the flat [`Td3`], the ITES manager and controller), in
/// terms that carry across tasks: the discount is per agent step (a learner whose record spans
/// `k` steps, such as the manager's segment of `c` steps, discounts a record by `γ^k`), and the
/// noise is a fraction of each action dimension's half-range (`σ_i = expl_sigma · scale_i`).
#[derive(Clone, Debug, PartialEq)]
pub struct Td3Config {
    /// Hidden widths of the actor and of each critic head (ReLU).
    pub hidden: Vec<usize>,
    /// Actor Adam learning rate.
    pub actor_lr: f64,
    /// Critic Adam learning rate.
    pub critic_lr: f64,
    /// Critic Adam weight decay (PyTorch's L2 on every critic parameter).
    pub critic_weight_decay: f64,
    /// Discount γ per agent step, in [0, 1). The horizon it means, `1/(1 − γ)` steps, is the
    /// same whatever the learner's record spans.
    pub gamma: f64,
    /// Polyak rate τ of all targets.
    pub tau: f64,
    /// Target policy smoothing σ, as a fraction of each dimension's half-range.
    pub policy_noise: f64,
    /// Target policy smoothing clip c, as a fraction of each dimension's half-range.
    pub noise_clip: f64,
    /// Exploration noise σ, as a fraction of each dimension's half-range.
    pub expl_sigma: f64,
    /// An actor step and target updates every `policy_delay` critic steps (the reference:
    /// 1; sfujim: 2).
    pub policy_delay: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Replay capacity in records.
    pub buffer_capacity: usize,
}

impl Default for Td3Config {
    /// The reference's networks and optimisers (300-300, actor 1e-4, critic 1e-3 with
    /// weight decay 1e-4, γ 0.99, τ 0.005, batch 128, no policy delay) with sfujim's noise
    /// (σ 0.2, c 0.5, exploration 0.1 of the half-range: its numbers for actions in ±1), and
    /// 10⁶ transitions.
    fn default() -> Td3Config {
        Td3Config {
            hidden: vec![300, 300],
            actor_lr: 1e-4,
            critic_lr: 1e-3,
            critic_weight_decay: 1e-4,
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

/// The full names of a [`Td3Config`]'s fields in error messages.
#[derive(Clone, Copy, Debug)]
pub struct Td3FieldNames {
    pub hidden: &'static str,
    pub actor_lr: &'static str,
    pub critic_lr: &'static str,
    pub critic_weight_decay: &'static str,
    pub gamma: &'static str,
    pub tau: &'static str,
    pub policy_noise: &'static str,
    pub noise_clip: &'static str,
    pub expl_sigma: &'static str,
    pub policy_delay: &'static str,
    pub batch: &'static str,
    pub buffer_capacity: &'static str,
}

/// The [`Td3FieldNames`] of a configuration nested under `prefix` (a string literal such as
/// `"manager.td3."`).
#[macro_export]
macro_rules! td3_field_names {
    ($prefix:literal) => {
        $crate::rl::td3::Td3FieldNames {
            hidden: concat!($prefix, "hidden"),
            actor_lr: concat!($prefix, "actor_lr"),
            critic_lr: concat!($prefix, "critic_lr"),
            critic_weight_decay: concat!($prefix, "critic_weight_decay"),
            gamma: concat!($prefix, "gamma"),
            tau: concat!($prefix, "tau"),
            policy_noise: concat!($prefix, "policy_noise"),
            noise_clip: concat!($prefix, "noise_clip"),
            expl_sigma: concat!($prefix, "expl_sigma"),
            policy_delay: concat!($prefix, "policy_delay"),
            batch: concat!($prefix, "batch"),
            buffer_capacity: concat!($prefix, "buffer_capacity"),
        }
    };
}

impl Td3Config {
    /// Checks every field (see [`Td3Error::Config`]).
    pub fn validate(&self) -> Result<(), Td3Error> {
        self.check(&td3_field_names!("")).map_err(|e| Td3Error::Config { field: e.field, message: e.message })
    }

    /// Checks every field; an error names the field as `names` spell it.
    pub fn check(&self, names: &Td3FieldNames) -> Checked {
        let n = names;
        check::hidden(n.hidden, &self.hidden)?;
        check::positive(n.actor_lr, self.actor_lr, 10.0)?;
        check::positive(n.critic_lr, self.critic_lr, 10.0)?;
        check::non_negative(n.critic_weight_decay, self.critic_weight_decay, 10.0)?;
        if !(self.gamma >= 0.0 && self.gamma < 1.0) {
            return check::fail(n.gamma, format!("{} is outside [0, 1)", self.gamma));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return check::fail(n.tau, format!("{} is outside (0, 1]", self.tau));
        }
        check::non_negative(n.policy_noise, self.policy_noise, 100.0)?;
        check::non_negative(n.noise_clip, self.noise_clip, 100.0)?;
        check::non_negative(n.expl_sigma, self.expl_sigma, 100.0)?;
        check::count(n.policy_delay, self.policy_delay, 1, 1000)?;
        check::count(n.batch, self.batch, 1, 65_536)?;
        check::count(n.buffer_capacity, self.buffer_capacity, 1, 100_000_000)
    }
}

/// Errors of [`Td3`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Td3Error {
    /// An invalid [`Td3Config`] field (named), or invalid dimensions / action scales.
    Config { field: &'static str, message: String },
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
            Td3Error::Config { field, message } => write!(f, "invalid TD3 configuration: {field}: {message}"),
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

crate::record_layout! {
    /// A flat TD3 transition: `[s, a, r, s', done]`.
    pub struct FlatRecord(obs, act) { s: obs, a: act, reward: 1, s2: obs, done: 1 }
}

impl Td3Records for FlatRecord {
    fn policy_inputs(&self) -> usize {
        self.s.len
    }
    fn policy_input(&self, rec: &[f32], row: &mut [f32]) {
        row.copy_from_slice(self.s.of(rec));
    }
    fn next_policy_input(&self, rec: &[f32], row: &mut [f32]) {
        row.copy_from_slice(self.s2.of(rec));
    }
    fn action(&self) -> Field {
        self.a
    }
    fn reward(&self) -> Field {
        self.reward
    }
    fn done(&self) -> Field {
        self.done
    }
    fn cost(&self) -> Field {
        unreachable!("the flat TD3 learner has no cost critic")
    }
}

/// The flat TD3 learner: the shared [`Td3Core`] over records `[s, a, r, s', done]`, with the
/// actor loss `−mean Q1(s, π(s))`.
#[derive(Clone, Debug)]
pub struct Td3 {
    cfg: Td3Config,
    core: Td3Core<FlatRecord>,
}

impl Td3 {
    /// The core's sizes for these arguments.
    fn sizes(cfg: &Td3Config, obs_dim: usize, act_dim: usize) -> Td3Sizes<'_> {
        Td3Sizes {
            policy_inputs: obs_dim,
            actions: act_dim,
            hidden: &cfg.hidden,
            batch: cfg.batch,
            capacity: cfg.buffer_capacity,
            record_width: FlatRecord::new(obs_dim, act_dim).width(),
            actor_slots: 1,
            untransposed_actor: false,
            cost_critic: false,
            record_steps: 1,
        }
    }

    /// A learner for observations of `obs_dim` floats and actions in `[−scale, scale]`
    /// (`scale.len()` actions), its weights drawn from `init` (actor, then Q1, then Q2).
    pub fn new(cfg: &Td3Config, obs_dim: usize, scale: &[f32], init: &mut Rng) -> Result<Td3, Td3Error> {
        AgentFpEnv::run(|| -> Result<Td3, Td3Error> {
            cfg.validate()?;
            let bad = |field, message: &str| Err(Td3Error::Config { field, message: message.into() });
            if obs_dim == 0 {
                return bad("obs_dim", "must be positive");
            }
            if scale.is_empty() || !scale.iter().all(|s| s.is_finite() && *s > 0.0) {
                return bad("scale", "action scales must be finite, positive and at least one");
            }
            let act = scale.len();
            let z = Td3::sizes(cfg, obs_dim, act);
            let records = FlatRecord::new(obs_dim, act);
            let core = Td3Core::new(&z, cfg, scale, PidConfig::default(), records, init);
            Ok(Td3 { cfg: cfg.clone(), core })
        })
    }

    /// Floats per replay record, `[s, a, r, s', done]`.
    pub fn record_width(obs_dim: usize, act_dim: usize) -> usize {
        FlatRecord::new(obs_dim, act_dim).width()
    }

    /// Heap bytes [`Td3::new`] keeps for these arguments, computed without allocating.
    pub fn memory_bytes(cfg: &Td3Config, obs_dim: usize, act_dim: usize) -> usize {
        cfg.hidden.len() * size_of::<usize>() + Td3::sizes(cfg, obs_dim, act_dim).memory_bytes()
    }

    /// The configuration.
    pub fn config(&self) -> &Td3Config {
        &self.cfg
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.core.records.s.len
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.core.records.a.len
    }

    /// The actor.
    pub fn actor(&self) -> &Actor {
        &self.core.actor
    }

    /// The actor, mutable.
    pub fn actor_mut(&mut self) -> &mut Actor {
        &mut self.core.actor
    }

    /// The critics.
    pub fn critic(&self) -> &TwinCritic {
        &self.core.critic
    }

    /// The critics, mutable.
    pub fn critic_mut(&mut self) -> &mut TwinCritic {
        &mut self.core.critic
    }

    /// The replay ring.
    pub fn replay(&self) -> &ReplayRing {
        &self.core.ring
    }

    /// Critic steps taken so far.
    pub fn critic_steps(&self) -> u64 {
        self.core.critic_steps()
    }

    /// The action for `obs`: `π(obs)`, plus with `explore` Gaussian noise of σ_i =
    /// `expl_sigma · scale_i` from `rng`, clipped to `±scale`.
    pub fn act(
        &mut self,
        obs: &[f32],
        explore: bool,
        rng: &mut Rng,
        out: &mut [f32],
    ) -> Result<(), Td3Error> {
        AgentFpEnv::run(|| -> Result<(), Td3Error> {
            check_len("obs", obs.len(), self.obs_dim())?;
            check_len("action", out.len(), self.act_dim())?;
            if !obs.iter().all(|v| v.is_finite()) {
                return Err(Td3Error::NonFinite("obs"));
            }
            let actor = &mut self.core.actor;
            actor.act(obs, out);
            if explore {
                add_exploration_noise(out, actor.scale(), self.cfg.expl_sigma, rng);
            }
            Ok(())
        })
    }

    /// A uniform random action in `[−scale, scale)` (warm-up exploration).
    pub fn random_action(&self, rng: &mut Rng, out: &mut [f32]) -> Result<(), Td3Error> {
        check_len("action", out.len(), self.act_dim())?;
        for (o, &s) in out.iter_mut().zip(self.core.actor.scale()) {
            *o = rng.range_f32(-s, s);
        }
        Ok(())
    }

    /// Stores the transition `(s, a, r, s', done)`.
    pub fn store(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<(), Td3Error> {
        check_len("s", s.len(), self.obs_dim())?;
        check_len("a", a.len(), self.act_dim())?;
        check_len("s2", s2.len(), self.obs_dim())?;
        let finite = |x: &[f32]| x.iter().all(|v| v.is_finite());
        if !(finite(s) && finite(a) && finite(s2) && r.is_finite()) {
            return Err(Td3Error::NonFinite("transition"));
        }
        let l = self.core.records;
        self.core.ring.push_with(|rec| {
            l.s.of_mut(rec).copy_from_slice(s);
            l.a.of_mut(rec).copy_from_slice(a);
            rec[l.reward.off] = r;
            l.s2.of_mut(rec).copy_from_slice(s2);
            rec[l.done.off] = if done { 1.0 } else { 0.0 };
        });
        Ok(())
    }

    /// One TD3 iteration (see the module docs): a batch drawn from `rng` with the reference
    /// rule ([`ReplayRing::sample`]), target smoothing noise from `rng` (after the batch), one
    /// critic step, and every `policy_delay` critic steps an actor step and the Polyak
    /// updates. Does nothing (batch 0) while the buffer is empty.
    pub fn update(&mut self, rng: &mut Rng) -> Td3Report {
        AgentFpEnv::run(|| -> Td3Report {
            let c = self.core.critic_step(rng);
            let mut actor_loss = None;
            if self.core.actor_due() {
                self.core.policy_forward();
                actor_loss = Some(self.actor_q_step());
                self.core.finish_actor_step(0.0);
            }
            Td3Report { batch: c.rows, critic_loss: c.critic, actor_loss }
        })
    }

    /// `L_π = −mean Q1(s, π(s))` at the actions of the actor's slot 0, its gradient added to
    /// the actor's (critic parameters get none).
    fn actor_q_step(&mut self) -> f32 {
        let loss = self.core.q_loss_grad();
        let (actor, da) = self.core.actor_and_da();
        actor.backward(0, da, None);
        loss
    }

    /// Adds the gradient of `L_π = −mean_r Q1(s_r, π(s_r))` over the `n` states `states`
    /// (`n × obs_dim`) to the actor's gradients (critic parameters get none) and returns
    /// `L_π`. [`Td3::update`] runs exactly this before its actor step.
    pub fn actor_loss_grad(&mut self, states: &[f32], n: usize) -> f32 {
        AgentFpEnv::run(|| -> f32 {
            assert!(
                n <= self.cfg.batch,
                "Td3::actor_loss_grad: {n} rows exceed the batch {}",
                self.cfg.batch
            );
            self.core.set_rows(n);
            self.core.actor.input_mut(0, n).copy_from_slice(states);
            self.core.actor.forward_staged(0, n);
            self.actor_q_step()
        })
    }

    /// FNV-1a digest of every weight, Adam moment and step count (actor, then critics),
    /// and of the number of critic steps.
    pub fn digest(&self) -> u64 {
        AgentFpEnv::run(|| -> u64 {
            let h = self.core.actor.digest();
            let h = self.core.critic.digest_continue(h);
            actor::digest_steps(h, self.core.critic_steps())
        })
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
            (|c| c.critic_weight_decay = -1.0, "critic_weight_decay"),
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
                Err(Td3Error::Config { field: f, .. }) => assert_eq!(f, field),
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
