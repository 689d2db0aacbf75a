//! The floating-point environment: the agent computes with subnormals flushed to zero, in
//! round-to-nearest with every exception masked, whatever state the host keeps, and hands the
//! host's state back unchanged.
#![cfg(target_arch = "x86_64")]

use ites::ites::{Agent, Algo, Config, Mode, Preset, Task, Transition};
use ites::math::fpenv::{ROUNDING, flushing, read_mxcsr, write_mxcsr};
use ites::math::{AgentFpEnv, Rng};
use std::hint::black_box;

const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);

/// Runs `f` on this thread with the host's MXCSR flush bits set (`true`) or cleared.
fn with_host_flush<T>(on: bool, f: impl FnOnce() -> T) -> T {
    let saved = read_mxcsr();
    let want = if on { saved | FTZ_DAZ } else { saved & !FTZ_DAZ };
    // SAFETY: only FTZ/DAZ differ from the current value.
    unsafe { write_mxcsr(want) };
    let out = f();
    // Bits 0–5 are sticky exception flags that any arithmetic may raise; the rest is control.
    assert_eq!(read_mxcsr() & !0x3F, want & !0x3F, "the kernel changed the host's MXCSR");
    // SAFETY: the value read above on this thread.
    unsafe { write_mxcsr(saved) };
    out
}

#[test]
fn the_guard_flushes_and_restores() {
    with_host_flush(false, || {
        let tiny = black_box(f32::MIN_POSITIVE);
        assert!(!flushing());
        assert!(black_box(tiny * 0.5) > 0.0, "subnormal results survive without the guard");
        {
            let _g = AgentFpEnv::new();
            assert!(flushing());
            assert_eq!(black_box(tiny * 0.5), 0.0, "FTZ: a subnormal result becomes 0");
            let sub = black_box(f32::from_bits(1)); // the smallest subnormal
            assert_eq!(black_box(sub * 2.0f32.powi(100)), 0.0, "DAZ: a subnormal input reads as 0");
            {
                let _inner = AgentFpEnv::new();
                assert!(flushing());
            }
            assert!(flushing(), "an inner guard restores the outer one's state");
        }
        assert!(!flushing(), "the host's state comes back");
        assert!(black_box(tiny * 0.5) > 0.0);
    });
    with_host_flush(true, || {
        {
            let _g = AgentFpEnv::new();
            assert!(flushing());
        }
        assert!(flushing(), "a host that flushes keeps flushing");
    });
}

/// A 1-D hazard walk: s = [x, v], goal at x = 1, hazard around x = 0.5.
fn run(seed: u64) -> (u64, u64) {
    let task = Task {
        obs_dim: 2,
        goal_dim: 1,
        action_dim: 1,
        action_scale: vec![1.0],
        goal_in_obs: vec![0],
        controller_sees_xy: true,
        subgoal_scale: vec![0.5],
        episode_len: 20,
        cost_limit: 2.0,
    };
    let mut cfg = Config::preset(Preset::Tiny, Algo::Ites, task);
    cfg.schedule.exploration_steps = 60;
    cfg.schedule.eval_every_steps = 100;
    let mut agent = Agent::new(&cfg, seed).unwrap();
    let mut rng = Rng::stream(seed, "test.fpenv");
    let mut h = 0xCBF2_9CE4_8422_2325u64;
    let g = [1.0f32];
    let mut a = [0.0f32];
    // The "host's physics" computes in the default environment (so that it gives the same
    // inputs whatever the host's mode); the agent's calls run in the host's mode.
    let physics = |f: &mut dyn FnMut()| AgentFpEnv::run(f);
    for _ in 0..10 {
        let mut s = [0.0f32; 2];
        physics(&mut || s = [rng.range_f32(-0.2, 0.2), 0.0]);
        agent.begin_episode(&s, &s[..1], &g, Mode::Train).unwrap();
        for t in 0..20 {
            agent.act(&s, &s[..1], &g, &mut a).unwrap();
            h = (h ^ a[0].to_bits() as u64).wrapping_mul(0x0000_0100_0000_01B3);
            let (mut reward, mut cost) = (0.0, 0.0);
            physics(&mut || {
                let x0 = s[0];
                s[1] = 0.7 * s[1] + 0.1 * a[0];
                s[0] += s[1];
                cost = if (s[0] - 0.5).abs() < 0.1 { 1.0 } else { 0.0 };
                reward = (x0 - 1.0).abs() - (s[0] - 1.0).abs();
            });
            let done = t == 19;
            let tr = Transition { reward, cost, next_obs: &s, next_achieved_goal: &s[..1], done };
            agent.step(&tr).unwrap();
        }
        agent.update().unwrap();
        let _ = agent.safety(&s, &[0.1]).unwrap();
    }
    (h, agent.digest())
}

#[test]
fn the_agent_gives_the_same_bits_whatever_the_hosts_flush_state() {
    let plain = with_host_flush(false, || run(5));
    let fast_math = with_host_flush(true, || run(5));
    assert_eq!(plain, fast_math, "actions and weights depend on the host's MXCSR");
    assert_ne!(plain, with_host_flush(false, || run(6)), "another seed differs");
}

/// Runs `f` with the host's MXCSR rounding control set to `mode` (0 nearest, 1 down, 2 up,
/// 3 toward zero) and checks that the host's control bits are unchanged afterwards.
fn with_host_rounding<T>(mode: u32, f: impl FnOnce() -> T) -> T {
    let saved = read_mxcsr();
    let want = (saved & !ROUNDING) | (mode << 13);
    // SAFETY: another rounding mode for the duration of `f`, which only calls into the agent
    // (its guard computes in round-to-nearest) and compares integers; restored below.
    unsafe { write_mxcsr(want) };
    let out = f();
    let now = read_mxcsr();
    // SAFETY: the value read above on this thread.
    unsafe { write_mxcsr(saved) };
    assert_eq!(now & !0x3F, want & !0x3F, "the kernel changed the host's MXCSR");
    out
}

#[test]
fn the_guard_rounds_to_nearest_and_restores_the_hosts_mode() {
    // 1 + 2^-24 is halfway between 1 and the next float: nearest-even gives 1, up gives more.
    // The operands come out of `black_box` and the sum goes into one where it must be
    // computed, so that the optimiser cannot move the addition across an MXCSR switch.
    let (a, b) = (1.0f32, f32::EPSILON / 2.0);
    let up = with_host_rounding(2, || black_box(black_box(a) + black_box(b)));
    assert!(up > 1.0, "the host's mode rounds up");
    let inside = with_host_rounding(2, || {
        let _g = AgentFpEnv::new();
        black_box(black_box(a) + black_box(b))
    });
    assert_eq!(inside, 1.0, "inside the guard: round to nearest");
}

#[test]
fn the_agent_gives_the_same_bits_in_every_host_rounding_mode() {
    let nearest = with_host_rounding(0, || run(5));
    for mode in 1..4 {
        assert_eq!(with_host_rounding(mode, || run(5)), nearest, "rounding mode {mode}");
    }
}
