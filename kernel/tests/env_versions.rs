//! Every built-in environment's dynamics version (`registry::Entry::version`, which a
//! recording names) is tied to a fingerprint of its dynamics: the bits of every observation,
//! achieved and desired goal, reward, cost and end flag over a fixed stream of actions
//! (training and evaluation resets, a few episodes' worth of steps, some actions out of
//! bounds). A change to an environment that changes any of them fails here; the fix is to
//! raise the environment's `version` in `kernel/src/sim/registry.rs` and freeze the new
//! fingerprint beside it, so that old recordings are refused by `ites replay --resimulate`
//! instead of reported as different.

use ites::math::rng::Rng;
use ites::sim::{Env, ResetMode, registry};

/// (name, version, fingerprint).
const FROZEN: [(&str, u32, u64); 9] = [
    ("PointGoal1", 1, 0x8d80_b438_ab02_fa17),
    ("PointGoal1Sparse", 1, 0xedca_392b_5bfa_d284),
    ("CarGoal1", 1, 0x421d_2312_073a_f3a5),
    ("CarGoal1Sparse", 1, 0x6677_b63b_c521_d69f),
    ("SafeAntMazeC", 1, 0x0694_9f8b_9520_e0eb),
    ("SafeAntMazeW", 1, 0xc974_eb90_33c3_21a1),
    ("SafePusher", 1, 0xad21_de11_650e_4874),
    ("SafePusherCircle", 1, 0x4532_5721_fbcb_1022),
    ("HazardReach", 1, 0xa035_1ab3_caee_389a),
];

struct Fnv(u64);

impl Fnv {
    fn bytes(&mut self, b: &[u8]) {
        for x in b {
            self.0 ^= *x as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01B3);
        }
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
}

fn observe(h: &mut Fnv, env: &dyn Env) {
    h.f32s(env.observation());
    h.f32s(env.achieved_goal());
    h.f32s(env.desired_goal());
}

/// The fingerprint: 120 steps from training resets, then 40 from evaluation task 1.
fn fingerprint(name: &str) -> u64 {
    let mut env = registry::make(name).unwrap();
    let spec = env.spec().clone();
    let mut reset = Rng::stream(7, "env_versions.reset");
    let mut act = Rng::stream(7, "env_versions.actions");
    let mut h = Fnv(0xCBF2_9CE4_8422_2325);
    let mut a = vec![0.0f32; spec.action_dim];
    for (mode, steps) in [(ResetMode::Train, 120), (ResetMode::Eval(1), 40)] {
        env.reset(&mut reset, mode);
        observe(&mut h, env.as_ref());
        for _ in 0..steps {
            for (i, x) in a.iter_mut().enumerate() {
                // 1.2 × the bounds: some actions are clipped.
                *x = 1.2 * act.range_f32(spec.action_low[i], spec.action_high[i]);
            }
            let s = env.step(&a).unwrap();
            h.bytes(&s.reward.to_bits().to_le_bytes());
            h.bytes(&s.cost.to_bits().to_le_bytes());
            h.bytes(&[s.terminated as u8, s.truncated as u8, s.goal_met as u8, s.success as u8]);
            observe(&mut h, env.as_ref());
            if s.terminated || s.truncated {
                env.reset(&mut reset, mode);
                observe(&mut h, env.as_ref());
            }
        }
    }
    h.0
}

#[test]
fn frozen_fingerprints_match_every_environment_s_version() {
    assert_eq!(FROZEN.len(), registry::names().len());
    let mut wrong = Vec::new();
    for (name, version, frozen) in FROZEN {
        assert_eq!(registry::version(name).unwrap(), version, "{name}: the version frozen here");
        let got = fingerprint(name);
        if got != frozen {
            wrong.push(format!("(\"{name}\", {version}, 0x{got:016x})"));
        }
    }
    assert!(
        wrong.is_empty(),
        "these environments' dynamics changed: raise their version in kernel/src/sim/registry.rs \
         and freeze the new fingerprints here:\n{}",
        wrong.join("\n")
    );
}
