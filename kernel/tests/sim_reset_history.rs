//! A reset gives the same episode whatever came before: for every built-in environment, an
//! environment that has already run episodes and a fresh one, reset from the same random
//! state and driven by the same actions, produce the same bits (observations, achieved goals,
//! goals, rewards, costs, flags). Checkpoints rely on it: a resumed run rebuilds its
//! environments fresh.

use ites::math::Rng;
use ites::sim::{Env, ResetMode, registry};

/// Runs one episode of at most `steps` steps with actions from `acts`; returns a digest of
/// everything the environment reported.
fn episode(env: &mut dyn Env, reset: &mut Rng, mode: ResetMode, acts: &mut Rng, steps: usize) -> u64 {
    env.reset(reset, mode);
    let spec = env.spec().clone();
    let mut h = 0xCBF2_9CE4_8422_2325u64;
    let mut mix = |v: &[f32]| {
        for x in v {
            h = (h ^ x.to_bits() as u64).wrapping_mul(0x0000_0100_0000_01B3);
        }
    };
    mix(env.observation());
    let mut a = vec![0.0f32; spec.action_dim];
    for _ in 0..steps {
        for (i, x) in a.iter_mut().enumerate() {
            *x = acts.range_f32(spec.action_low[i], spec.action_high[i]);
        }
        let s = env.step(&a).unwrap();
        mix(env.observation());
        mix(env.achieved_goal());
        mix(env.desired_goal());
        mix(&[
            s.reward,
            s.cost,
            s.terminated as u8 as f32,
            s.truncated as u8 as f32,
            s.goal_met as u8 as f32,
        ]);
        if s.terminated || s.truncated {
            break;
        }
    }
    h
}

#[test]
fn a_reset_does_not_depend_on_earlier_episodes() {
    for &name in registry::names() {
        for mode in [ResetMode::Train, ResetMode::Eval(1)] {
            let mut used = registry::make(name).unwrap();
            let mut history = Rng::stream(9, "test.history");
            for _ in 0..3 {
                let mut acts = Rng::stream(history.next_u64(), "test.acts");
                episode(used.as_mut(), &mut history, ResetMode::Train, &mut acts, 150);
            }
            let mut fresh = registry::make(name).unwrap();
            let (mut ra, mut rb) = (Rng::stream(4, "test.reset"), Rng::stream(4, "test.reset"));
            let (mut aa, mut ab) = (Rng::stream(5, "test.acts"), Rng::stream(5, "test.acts"));
            let a = episode(used.as_mut(), &mut ra, mode, &mut aa, 200);
            let b = episode(fresh.as_mut(), &mut rb, mode, &mut ab, 200);
            assert_eq!(a, b, "{name} ({mode:?}): the episode after three others differs from a fresh one");
        }
    }
}
