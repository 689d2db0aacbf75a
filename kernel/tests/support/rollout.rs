//! Digests of seeded random-action rollouts of a built-in environment, for the frozen-digest
//! tests of the simulations.
//!
//! Include it in a test binary with `#[path = "support/rollout.rs"] mod rollout;`.
#![allow(dead_code)]

use ites::math::Rng;
use ites::nn::optim::{digest, digest_continue};
use ites::sim::{Env, ResetMode};

/// Whether a rollout digest includes the observation after each reset.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Resets {
    /// The first observation and the one after every later reset are hashed.
    Hashed,
    /// Only the observations after steps are hashed.
    NotHashed,
}

/// The FNV-1a digest (the kernel's [`digest`]) of `steps` agent steps from a training reset
/// drawn from `reset_rng`: each action uniform within the spec's bounds (one `range_f32`
/// draw per dimension, in order, from `act_rng`); after each step the observation, then the
/// reward and the cost; a new training reset whenever an episode ends.
pub fn random_rollout_digest(
    env: &mut impl Env,
    reset_rng: &mut Rng,
    act_rng: &mut Rng,
    steps: usize,
    resets: Resets,
) -> u64 {
    let (low, high) = (env.spec().action_low.clone(), env.spec().action_high.clone());
    let mut a = vec![0.0f32; low.len()];
    env.reset(reset_rng, ResetMode::Train);
    let mut h = if resets == Resets::Hashed { digest(env.observation()) } else { digest(&[]) };
    for _ in 0..steps {
        for (i, x) in a.iter_mut().enumerate() {
            *x = act_rng.range_f32(low[i], high[i]);
        }
        let s = env.step(&a).expect("valid action");
        h = digest_continue(h, env.observation());
        h = digest_continue(h, &[s.reward, s.cost]);
        if s.truncated || s.terminated {
            env.reset(reset_rng, ResetMode::Train);
            if resets == Resets::Hashed {
                h = digest_continue(h, env.observation());
            }
        }
    }
    h
}
