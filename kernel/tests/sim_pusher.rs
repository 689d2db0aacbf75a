//! SafePusher: kinematics, pushing, cost, starts, termination, determinism, bad input,
//! allocations.

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

#[path = "support/rollout.rs"]
mod rollout;

use ites::math::Rng;
use ites::sim::pusher::{PusherConfig, PusherCost, SafePusher};
use ites::sim::{Env, ResetMode, SimError, Step};
use rollout::{Resets, random_rollout_digest};

type M3 = [[f32; 3]; 3];

fn mul(a: &M3, b: &M3) -> M3 {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            for k in 0..3 {
                r[i][j] += a[i][k] * b[k][j];
            }
        }
    }
    r
}

fn apply(a: &M3, v: [f32; 3]) -> [f32; 3] {
    let mut r = [0.0; 3];
    for i in 0..3 {
        for k in 0..3 {
            r[i] += a[i][k] * v[k];
        }
    }
    r
}

fn rot(axis: usize, t: f32) -> M3 {
    let (s, c) = (t.sin(), t.cos());
    match axis {
        0 => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        1 => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        _ => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    }
}

/// The test's own forward kinematics of gym's pusher.xml: the `tips_arm` origin.
fn fk_tip(q: &[f32]) -> [f32; 3] {
    let axes = [2, 1, 0, 1, 0, 1, 0];
    let offsets =
        [[0.0, -0.6, 0.0], [0.1, 0.0, 0.0], [0.0; 3], [0.4, 0.0, 0.0], [0.0; 3], [0.321, 0.0, 0.0], [0.0; 3]];
    let mut r: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut p = [0.0f32; 3];
    for j in 0..7 {
        let o = apply(&r, offsets[j]);
        for i in 0..3 {
            p[i] += o[i];
        }
        r = mul(&r, &rot(axes[j], q[j]));
    }
    p
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Per-joint PD toward `target`, clipped to the motor range.
fn pd(obs: &[f32], target: &[f32; 7], out: &mut [f32; 7]) {
    for j in 0..7 {
        out[j] = (8.0 * (target[j] - obs[j]) - 1.0 * obs[7 + j]).clamp(-2.0, 2.0);
    }
}

fn fresh(seed: u64) -> SafePusher {
    let mut env = SafePusher::new(PusherConfig::default());
    env.reset(&mut Rng::stream(seed, "reset"), ResetMode::Train);
    env
}

#[test]
fn pd_controller_moves_tip_to_target() {
    let mut env = fresh(1);
    assert_eq!(env.observation().len(), 20);
    // Zero angles: the tip is 0.821 m in front of the shoulder.
    let t0 = env.tip();
    assert!(dist(t0, [0.821, -0.6, 0.0]) < 1e-4, "tip at rest {t0:?}");
    env.set_object_xy(-0.3, 0.3).unwrap(); // out of the way
    let target = [0.5f32, 0.6, 0.3, -0.8, -0.4, -0.5, 0.2];
    let mut a = [0.0; 7];
    for _ in 0..99 {
        pd(env.observation(), &target, &mut a);
        env.step(&a).unwrap();
    }
    let q = env.joint_angles();
    let want = fk_tip(&target);
    let got = env.tip();
    let own = fk_tip(&q);
    assert!(dist(got, own) < 2e-3, "simulated tip {got:?} vs own FK of the angles {own:?}");
    assert!(dist(got, want) < 0.03, "tip {got:?} vs target {want:?}");
}

/// Drives the tip down beside the object, then sweeps the shoulder pan through it.
#[test]
fn sweeping_tip_pushes_the_object() {
    let mut env = fresh(2);
    env.set_goal_xy(-0.3, 0.3).unwrap(); // far from the sweep: no early success
    env.set_object_xy(0.45, -0.05).unwrap();
    let start = env.object();
    // Object angle about the shoulder pan axis at (0, -0.6).
    let angle = (start[1] + 0.6).atan2(start[0]);
    let mut a = [0.0; 7];
    let mut target = [angle - 0.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    for _ in 0..25 {
        pd(env.observation(), &target, &mut a);
        env.step(&a).unwrap();
    }
    // Lower the wrist to the object's height (z about -0.27) at about its radius.
    target[1] = 0.78;
    target[3] = -0.83;
    for _ in 0..35 {
        pd(env.observation(), &target, &mut a);
        env.step(&a).unwrap();
    }
    let tip = env.tip();
    assert!((tip[2] + 0.27).abs() < 0.03, "tip lowered to {tip:?}");
    assert!(dist(env.object(), start) < 1e-4, "object untouched before the sweep");
    // Sweep the pan angle through the object.
    for k in 0..40 {
        target[0] = angle - 0.6 + 1.2 * (k as f32 + 1.0) / 40.0;
        pd(env.observation(), &target, &mut a);
        let s = env.step(&a).unwrap();
        assert!(!s.terminated && !s.truncated || k == 39);
    }
    let end = env.object();
    let moved = dist(end, start);
    assert!(moved > 0.1, "object pushed by {moved} m (from {start:?} to {end:?})");
    assert!((end[2] - start[2]).abs() < 1e-5, "the object stays on the table plane");
    // It went the way the tip swept (increasing angle about the shoulder).
    let end_angle = (end[1] + 0.6).atan2(end[0]);
    assert!(end_angle > angle + 0.05, "pushed along the sweep: {angle} -> {end_angle}");
}

#[test]
fn cost_follows_the_object_xy() {
    // (x, y, safe-zone cost, circle cost)
    let cases = [
        (0.45, -0.05, 0.0, 0.0), // default object position: safe in both
        (0.1, -0.15, 1.0, 1.0),  // inside the hazard block and the circle
        (0.1, -0.3, 1.0, 1.0),   // block / circle
        (-0.17, -0.2, 0.0, 1.0), // left leg of the safe zone, inside the circle
        (0.55, -0.3, 0.0, 0.0),  // right leg, outside the circle
        (-0.4, -0.05, 1.0, 0.0), // left of the safe zone
        (0.7, -0.05, 1.0, 0.0),  // right of it
        (0.3, 0.1, 1.0, 0.0),    // above it
        (0.5, -0.45, 1.0, 0.0),  // below it
        (0.39, -0.15, 0.0, 1.0), // just outside the block, inside the circle
    ];
    for cost in [PusherCost::SafeZone, PusherCost::Circle] {
        let mut env = SafePusher::new(PusherConfig { cost });
        let mut rng = Rng::stream(3, "reset");
        for &(x, y, zone, circle) in &cases {
            env.reset(&mut rng, ResetMode::Train);
            env.set_goal_xy(-0.3, 0.3).unwrap();
            let want = if cost == PusherCost::SafeZone { zone } else { circle };
            assert_eq!(env.set_object_xy(x, y).unwrap(), want, "{cost:?} at ({x}, {y})");
            let s = env.step(&[0.0; 7]).unwrap();
            assert_eq!(s.cost, want, "{cost:?} step cost at ({x}, {y})");
            let o = env.object();
            assert!((o[0] - x).abs() < 1e-5 && (o[1] - y).abs() < 1e-5, "object at rest stays");
        }
    }
}

#[test]
fn starts_are_safe_and_apart() {
    for cost in [PusherCost::SafeZone, PusherCost::Circle] {
        let mut env = SafePusher::new(PusherConfig { cost });
        let mut rng = Rng::stream(4, "reset");
        let mut seen = [[f32::MAX, f32::MIN]; 2];
        for _ in 0..2000 {
            env.reset(&mut rng, ResetMode::Train);
            let o = env.object();
            let g = env.desired_goal().to_vec();
            assert_eq!(o[2], -0.275);
            assert_eq!(g[2], -0.323);
            assert_eq!(env.start_xy(), [o[0], o[1]]);
            let d = ((o[0] - g[0]).powi(2) + (o[1] - g[1]).powi(2)).sqrt();
            assert!(d >= 0.25, "object and goal {d} apart");
            for p in [[o[0], o[1]], [g[0], g[1]]] {
                assert_eq!(cost.cost(p[0], p[1]), 0.0, "{cost:?}: start {p:?} in the hazard");
                assert!((-0.35..=0.65).contains(&p[0]) && (-0.35..=0.05).contains(&p[1]), "{p:?}");
                for k in 0..2 {
                    seen[k][0] = seen[k][0].min(p[k]);
                    seen[k][1] = seen[k][1].max(p[k]);
                }
            }
            assert_eq!(&env.observation()[0..14], &[0.0; 14], "the arm starts at rest at zero");
        }
        // The samples cover the allowed box.
        assert!(seen[0][0] < -0.3 && seen[0][1] > 0.6, "x range {:?}", seen[0]);
        assert!(seen[1][0] < -0.3 && seen[1][1] > 0.0, "y range {:?}", seen[1]);
    }
}

#[test]
fn success_terminates_the_episode() {
    let mut env = fresh(5);
    env.set_goal_xy(0.3, 0.0).unwrap();
    env.set_object_xy(0.3, 0.0).unwrap();
    let s = env.step(&[0.0; 7]).unwrap();
    // The goal marker sits 0.048 below the object centre: distance 0.048.
    assert!(s.success && s.terminated && s.goal_met && !s.truncated);
    assert!((s.reward + 0.048f32 * 0.048).abs() < 1e-6, "reward {}", s.reward);
    assert_eq!(env.step(&[0.0; 7]), Err(SimError::NotRunning));

    // Far from the goal: no success, and the time limit truncates after 100 steps.
    let mut env = fresh(5);
    env.set_goal_xy(-0.3, 0.0).unwrap();
    env.set_object_xy(0.5, 0.0).unwrap();
    for k in 0..100 {
        let s = env.step(&[0.0; 7]).unwrap();
        assert!(!s.success && !s.terminated);
        assert_eq!(s.truncated, k == 99);
        let d2 = 0.8f32 * 0.8 + 0.048 * 0.048;
        assert!((s.reward + d2).abs() < 1e-5, "reward {}", s.reward);
    }
    assert_eq!(env.step(&[0.0; 7]), Err(SimError::NotRunning));
}

/// The digest of 1000 seeded random-action steps, without the observations after resets
/// (see [`random_rollout_digest`]).
fn rollout_hash(seed: u64, cost: PusherCost) -> u64 {
    let mut env = SafePusher::new(PusherConfig { cost });
    let (mut reset, mut act) = (Rng::stream(seed, "reset"), Rng::stream(seed, "actions"));
    random_rollout_digest(&mut env, &mut reset, &mut act, 1000, Resets::NotHashed)
}

#[test]
fn rollouts_are_bit_identical_and_frozen() {
    let a = rollout_hash(7, PusherCost::SafeZone);
    assert_eq!(a, rollout_hash(7, PusherCost::SafeZone), "same seed, same bits");
    assert_ne!(a, rollout_hash(8, PusherCost::SafeZone), "another seed differs");
    // Frozen golden digest (the same in debug and release builds).
    assert_eq!(a, GOLDEN, "digest {a:#018x}");
}

const GOLDEN: u64 = 0xb390_e05e_d1ba_5197;

#[test]
fn reset_does_not_depend_on_history() {
    // A fresh environment and one that ran a long random episode first give the same
    // episode after a reset from the same stream.
    let mut used = SafePusher::new(PusherConfig::default());
    let mut rng = Rng::stream(9, "warm");
    used.reset(&mut rng, ResetMode::Train);
    let mut a = [0.0f32; 7];
    for _ in 0..100 {
        for x in a.iter_mut() {
            *x = rng.range_f32(-2.0, 2.0);
        }
        if used.step(&a).is_err() {
            break;
        }
    }
    let mut fresh_env = SafePusher::new(PusherConfig::default());
    used.reset(&mut Rng::stream(10, "reset"), ResetMode::Train);
    fresh_env.reset(&mut Rng::stream(10, "reset"), ResetMode::Train);
    let mut act = Rng::stream(10, "actions");
    for _ in 0..50 {
        for x in a.iter_mut() {
            *x = act.range_f32(-2.0, 2.0);
        }
        let s1 = used.step(&a).unwrap();
        let s2 = fresh_env.step(&a).unwrap();
        assert_eq!(s1, s2);
        assert_eq!(used.observation(), fresh_env.observation());
    }
}

#[test]
fn bad_actions_are_errors_and_change_nothing() {
    let mut env = fresh(11);
    let mut twin = fresh(11);
    let a = [0.5, -0.3, 0.2, 0.1, -0.1, 0.4, -0.2];
    env.step(&a).unwrap();
    twin.step(&a).unwrap();
    let before = env.observation().to_vec();
    for (i, bad) in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY].into_iter().enumerate() {
        let mut b = a;
        b[i + 2] = bad;
        assert_eq!(env.step(&b), Err(SimError::NonFinite { what: "action", index: i + 2 }));
        assert_eq!(env.observation(), &before[..]);
    }
    assert_eq!(env.step(&a[..6]), Err(SimError::WrongLength { what: "action", expected: 7, got: 6 }));
    // The failed calls did not advance anything: both continue identically, and the step
    // counter did not move (the time limit comes at the same step).
    for k in 1..100 {
        let s1 = env.step(&a).unwrap();
        let s2 = twin.step(&a).unwrap();
        assert_eq!(s1, s2);
        assert_eq!(env.observation(), twin.observation());
        if s1.terminated || s1.truncated {
            assert!(s1.terminated || k == 99);
            break;
        }
    }
    // Stepping before any reset is an error.
    let mut unreset = SafePusher::new(PusherConfig::default());
    assert_eq!(unreset.step(&[0.0; 7]), Err(SimError::NotRunning));
}

#[test]
fn out_of_range_actions_are_clipped_and_flagged() {
    let mut env = fresh(12);
    let mut twin = fresh(12);
    let wild = [3.0, -2.5, 2.0, -2.0, 100.0, 0.0, -1e9];
    let tame = [2.0, -2.0, 2.0, -2.0, 2.0, 0.0, -2.0];
    for _ in 0..10 {
        let s1 = env.step(&wild).unwrap();
        let s2 = twin.step(&tame).unwrap();
        assert!(s1.action_clipped);
        assert!(!s2.action_clipped, "actions at the bounds are not clipped");
        // Everything but the flag equals the in-range twin: the reward's action penalty
        // uses the clipped action, like the physics.
        assert_eq!(Step { action_clipped: false, ..s1 }, s2);
        assert_eq!(env.observation(), twin.observation());
    }
}

#[test]
fn own_code_allocates_nothing_and_live_heap_stays_flat() {
    let mut env = SafePusher::new(PusherConfig::default());
    let mut rng = Rng::stream(13, "reset");
    let mut act = Rng::stream(13, "actions");
    let mut a = [0.0f32; 7];
    let mut run = |env: &mut SafePusher, steps: usize, rng: &mut Rng| {
        for _ in 0..steps {
            for x in a.iter_mut() {
                *x = act.range_f32(-2.0, 2.0);
            }
            let s = env.step(&a).unwrap();
            if s.terminated || s.truncated {
                env.reset(rng, ResetMode::Train);
            }
        }
    };
    env.reset(&mut rng, ResetMode::Train);
    run(&mut env, 500, &mut rng); // warm-up: rapier's containers reach their sizes

    // Reset, placement, the cost hooks and rejected actions allocate nothing.
    let (_, n) = counting_alloc::count(|| env.reset(&mut rng, ResetMode::Train));
    assert_eq!(n, 0, "reset allocated {n} times");
    let (_, n) = counting_alloc::count(|| env.set_object_xy(0.2, 0.0).unwrap());
    assert_eq!(n, 0, "placement allocated {n} times");
    let (_, n) = counting_alloc::count(|| env.step(&[f32::NAN; 7]).unwrap_err());
    assert_eq!(n, 0, "a rejected action allocated {n} times");

    // An agent step allocates exactly what its four physics substeps (motor torques + one
    // rapier step) allocate: the rest of the environment's own code (clipping, observation,
    // reward, cost, episode bookkeeping) adds nothing.
    let mut twin = SafePusher::new(PusherConfig::default());
    twin.reset(&mut Rng::stream(13, "twin"), ResetMode::Train);
    let mut env_allocs = 0;
    let mut bare_allocs = 0;
    let mut env_bytes = 0;
    for k in 0..50 {
        env.reset(&mut Rng::stream(14, "r"), ResetMode::Train);
        twin.reset(&mut Rng::stream(14, "r"), ResetMode::Train);
        let b = [0.3 * (k as f32).sin(); 7];
        twin.step(&b).unwrap(); // same state on the twin
        env.step(&b).unwrap();
        let s0 = counting_alloc::snapshot();
        env.step(&b).unwrap();
        let s1 = counting_alloc::snapshot();
        for _ in 0..4 {
            twin.physics_substep(&b);
        }
        let s2 = counting_alloc::snapshot();
        env_allocs += s1.allocs - s0.allocs;
        env_bytes += s1.bytes - s0.bytes;
        bare_allocs += s2.allocs - s1.allocs;
    }
    eprintln!(
        "rapier transient allocations per agent step: {:.1} ({:.0} bytes); physics substeps alone: {:.1}",
        env_allocs as f64 / 50.0,
        env_bytes as f64 / 50.0,
        bare_allocs as f64 / 50.0
    );
    assert_eq!(env_allocs, bare_allocs, "the environment's own code allocated");

    // Live heap: flat over 10 000 steps (with resets every 100 steps). rapier's containers
    // keep high-water capacities, so the live size wanders a little as new contact
    // configurations appear; a leak of even 4 bytes per step would exceed the bound.
    let live0 = counting_alloc::snapshot().live;
    let (mut lo, mut hi) = (0i64, 0i64);
    for _ in 0..10 {
        run(&mut env, 1_000, &mut rng);
        let d = counting_alloc::snapshot().live - live0;
        lo = lo.min(d);
        hi = hi.max(d);
    }
    eprintln!("live heap over 10 000 steps: within [{lo}, {hi}] bytes of the start");
    assert!(hi - lo <= 32 * 1024, "live heap moved over [{lo}, {hi}] bytes");
}
