//! The cost model (docs/reference-notes.md#cost-model): the all-pairs class-balanced rule,
//! learning a known hazard, input gradients against finite differences, determinism, and no
//! allocation after creation.

// Index loops read like the formulas they check.
#![allow(clippy::needless_range_loop)]

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

#[path = "support/gradcheck.rs"]
mod gradcheck;

use counting_alloc::{count, snapshot};
use gradcheck::{assert_gradient, central_differences, mlp_forward, to_f64};
use ites::ites::config::CostModelConfig;
use ites::ites::cost_model::CostModel;
use ites::math::Rng;
use ites::nn::Mlp;

fn cfg(hidden: &[usize], batch: usize, capacity: usize) -> CostModelConfig {
    CostModelConfig { hidden: hidden.to_vec(), lr: 1e-3, weight_decay: 1e-4, batch, capacity }
}

/// A crafted trajectory: g_j = j, s_i = 100 + i (1-D each), so a sample names its pair.
fn crafted(cm: &mut CostModel, costs: &[f32]) {
    cm.begin_trajectory();
    for (t, &c) in costs.iter().enumerate() {
        cm.push_step(&[t as f32], &[100.0 + t as f32], c).unwrap();
    }
}

fn decode(rec: &[f32]) -> (usize, usize, f32) {
    ((rec[1] - 100.0) as usize, rec[0] as usize, rec[2])
}

#[test]
fn balanced_pairs_follow_the_reference_rule() {
    let mut rng = Rng::stream(1, "init.cost_model");
    let mut pairs = Rng::stream(1, "cost_model.pairs");
    let mut cm = CostModel::new(&cfg(&[8], 4, 1000), 1, 1, 10, 4, 1, &mut rng);
    // Steps 2 and 5 unsafe (cost 1 and 2), step 7 has cost 0.5 (safe: the label is cost ≥ 1).
    let mut costs = [0.0f32; 10];
    costs[2] = 1.0;
    costs[5] = 2.0;
    costs[7] = 0.5;
    crafted(&mut cm, &costs);
    let rep = cm.end_trajectory(&mut pairs);
    // #unsafe = 10·2 = 20, #safe = 10·8 = 80: n = min(10, 20) // 2 = 5.
    assert_eq!((rep.steps, rep.unsafe_steps, rep.per_class), (10, 2, 5));
    assert_eq!(cm.len(), 10);
    let mut seen = std::collections::BTreeSet::new();
    for k in 0..10 {
        let (i, j, label) = decode(cm.sample(k));
        assert!(i < 10 && j < 10);
        let want = if costs[j] >= 1.0 { 1.0 } else { 0.0 };
        assert_eq!(label, want, "sample {k}: pair ({i}, {j}) label follows c_j");
        // Unsafe samples first, then safe ones.
        assert_eq!(label, if k < 5 { 1.0 } else { 0.0 });
        assert!(seen.insert((i, j)), "pair ({i}, {j}) drawn twice");
    }
    assert_eq!(cm.trajectory_len(), 0, "end_trajectory empties the trajectory");

    // Odd length, one unsafe step: n = min(7, 7) // 2 = 3.
    crafted(&mut cm, &[0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0]);
    assert_eq!(cm.end_trajectory(&mut pairs).per_class, 3);
    assert_eq!(cm.len(), 16);

    // A class is empty: nothing added.
    crafted(&mut cm, &[0.0; 9]);
    assert_eq!(cm.end_trajectory(&mut pairs).per_class, 0);
    crafted(&mut cm, &[1.0; 9]);
    assert_eq!(cm.end_trajectory(&mut pairs).per_class, 0);
    assert_eq!(cm.end_trajectory(&mut pairs).steps, 0);
    assert_eq!(cm.len(), 16);

    // A full trajectory refuses further steps (and wrong lengths are errors).
    crafted(&mut cm, &[0.0; 10]);
    assert!(cm.trajectory_full());
    assert!(cm.push_step(&[0.0], &[0.0], 1.0).is_err());
    assert!(cm.push_step(&[0.0, 1.0], &[0.0], 1.0).is_err());
    let rep = cm.end_trajectory(&mut pairs);
    assert_eq!((rep.steps, rep.dropped_steps, rep.per_class), (10, 1, 0));
}

#[test]
fn pair_draws_are_uniform_within_each_class() {
    // T = 6, one unsafe step (3): 6 unsafe pairs, 30 safe pairs, n = 3 per class. Each unsafe
    // pair is drawn with probability 1/2, each safe pair with probability 1/10.
    let mut rng = Rng::stream(2, "init.cost_model");
    let mut pairs = Rng::stream(2, "cost_model.pairs");
    let mut cm = CostModel::new(&cfg(&[4], 4, 6), 1, 1, 6, 1, 1, &mut rng);
    let rounds = 4000;
    let mut hits = [[0u32; 6]; 6];
    for _ in 0..rounds {
        crafted(&mut cm, &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        assert_eq!(cm.end_trajectory(&mut pairs).per_class, 3);
        for k in 0..6 {
            let (i, j, _) = decode(cm.sample(k));
            hits[i][j] += 1;
        }
    }
    for i in 0..6 {
        for j in 0..6 {
            let p = if j == 3 { 0.5 } else { 0.1 };
            let mean = rounds as f64 * p;
            let sd = (rounds as f64 * p * (1.0 - p)).sqrt();
            let z = (hits[i][j] as f64 - mean) / sd;
            assert!(z.abs() < 5.0, "pair ({i}, {j}): {} draws, expected {mean} ± {sd:.1}", hits[i][j]);
        }
    }
}

/// Episodes of random goals in [−1, 1]² and random states in [−1, 1]³; unsafe iff ‖g‖ < 0.5.
fn hazard_episode(cm: &mut CostModel, env: &mut Rng, t: usize) {
    cm.begin_trajectory();
    for _ in 0..t {
        let g = [env.range_f32(-1.0, 1.0), env.range_f32(-1.0, 1.0)];
        let s = [env.range_f32(-1.0, 1.0), env.range_f32(-1.0, 1.0), env.range_f32(-1.0, 1.0)];
        let cost = if (g[0] * g[0] + g[1] * g[1]).sqrt() < 0.5 { 1.0 } else { 0.0 };
        cm.push_step(&g, &s, cost).unwrap();
    }
}

#[test]
fn learns_a_known_hazard() {
    let mut init = Rng::stream(3, "init.cost_model");
    let mut pairs = Rng::stream(3, "cost_model.pairs");
    let mut batch = Rng::stream(3, "cost_model.batch");
    let mut env = Rng::stream(3, "env");
    let mut cm = CostModel::new(&cfg(&[32, 32], 64, 20_000), 2, 3, 50, 16, 1, &mut init);
    for _ in 0..120 {
        hazard_episode(&mut cm, &mut env, 50);
        cm.end_trajectory(&mut pairs);
    }
    assert_eq!(cm.len(), 120 * 50);
    let first = cm.train(50, &mut batch);
    let mut last = first;
    for _ in 0..40 {
        last = cm.train(100, &mut batch);
    }
    assert!(last < 0.5 * first, "training loss {first} → {last}");

    let mut correct = 0;
    let n = 4000;
    let (mut near_in, mut far_out) = (0.0f32, 0.0f32);
    let (mut n_in, mut n_out) = (0, 0);
    let mut worst_far = 0.0f32;
    for _ in 0..n {
        let g = [env.range_f32(-1.0, 1.0), env.range_f32(-1.0, 1.0)];
        let s = [env.range_f32(-1.0, 1.0), env.range_f32(-1.0, 1.0), env.range_f32(-1.0, 1.0)];
        let r = (g[0] * g[0] + g[1] * g[1]).sqrt();
        let p = cm.prob(&g, &s);
        if (p > 0.5) == (r < 0.5) {
            correct += 1;
        }
        if r < 0.2 {
            near_in = near_in.max(1.0 - p);
            n_in += 1;
            worst_far = worst_far.max(1.0 - p);
        }
        if r > 0.8 {
            far_out = far_out.max(p);
            n_out += 1;
            worst_far = worst_far.max(p);
        }
    }
    let acc = correct as f64 / n as f64;
    eprintln!(
        "hazard: accuracy {acc:.4}, loss {first:.4} → {last:.4}, worst far-from-boundary error {worst_far:.4}"
    );
    // The boundary is a circle; a 32-32 ReLU net fitted on 6 000 balanced samples gets all but
    // a thin band around it right.
    assert!(acc > 0.95, "held-out accuracy {acc}");
    assert!(n_in > 50 && n_out > 500);
    assert!(near_in < 0.1, "a goal deep inside the hazard has p < 0.9 (1 − p up to {near_in})");
    assert!(far_out < 0.1, "a goal far outside the hazard has p up to {far_out}");
}

/// The network's probability in `f64` from the `f32` parameters, for one row.
fn reference_prob(net: &Mlp, x: &[f64]) -> f64 {
    mlp_forward(net.spec(), &to_f64(net.params()), x, 1)[0]
}

#[test]
fn input_gradients_match_finite_differences_and_leave_parameters_alone() {
    let (gd, od, n) = (2, 5, 6);
    let mut init = Rng::stream(4, "init.cost_model");
    let mut pairs = Rng::stream(4, "cost_model.pairs");
    let mut batch = Rng::stream(4, "cost_model.batch");
    let mut env = Rng::stream(4, "env");
    let mut cm = CostModel::new(&cfg(&[16, 12], 32, 2000), gd, od, 20, n, 2, &mut init);
    // A little training so the weights are not just the init.
    for _ in 0..10 {
        cm.begin_trajectory();
        for _ in 0..20 {
            let g: Vec<f32> = (0..gd).map(|_| env.range_f32(-2.0, 2.0)).collect();
            let s: Vec<f32> = (0..od).map(|_| env.range_f32(-2.0, 2.0)).collect();
            let c = if g[0] > 0.0 { 1.0 } else { 0.0 };
            cm.push_step(&g, &s, c).unwrap();
        }
        cm.end_trajectory(&mut pairs);
    }
    cm.train(30, &mut batch);

    let g: Vec<f32> = (0..n * gd).map(|_| env.range_f32(-2.0, 2.0)).collect();
    let s: Vec<f32> = (0..n * od).map(|_| env.range_f32(-2.0, 2.0)).collect();
    let w: Vec<f32> = (0..n).map(|_| env.range_f32(-1.0, 1.0)).collect();
    let grads_before = cm.net().grads().to_vec();
    let p = cm.forward(1, &g, &s, n).to_vec();
    // Something else in slot 0 must not disturb slot 1.
    cm.forward(0, &s[..gd], &g[..od], 1);
    let mut dg = vec![0.0f32; n * gd];
    let mut ds = vec![0.0f32; n * od];
    cm.backward_input(1, &w, &mut dg, &mut ds);
    assert_eq!(cm.net().grads(), &grads_before[..], "no parameter gradient (same maths, less work)");
    let mut dg_only = vec![0.0f32; n * gd];
    cm.forward(1, &g, &s, n);
    cm.backward_input(1, &w, &mut dg_only, &mut []);
    assert_eq!(dg_only, dg);

    let net = cm.net().clone();
    let (mut analytic, mut numeric) = (Vec::new(), Vec::new());
    for r in 0..n {
        let mut x: Vec<f64> =
            g[r * gd..(r + 1) * gd].iter().chain(&s[r * od..(r + 1) * od]).map(|&v| v as f64).collect();
        let p64 = reference_prob(&net, &x);
        assert!((p64 - p[r] as f64).abs() < 1e-5, "row {r}: p {} vs f64 {p64}", p[r]);
        let fd = central_differences(&mut x, |_| 1e-6, |x| reference_prob(&net, x));
        numeric.extend(fd.iter().map(|d| w[r] as f64 * d));
        analytic.extend_from_slice(&dg[r * gd..(r + 1) * gd]);
        analytic.extend_from_slice(&ds[r * od..(r + 1) * od]);
    }
    assert_gradient("cost-model input gradient", &analytic, &numeric, 1e-4, 1e-3, 1e-3);
}

fn run(seed: u64) -> (u64, f32) {
    let mut init = Rng::stream(seed, "init.cost_model");
    let mut pairs = Rng::stream(seed, "cost_model.pairs");
    let mut batch = Rng::stream(seed, "cost_model.batch");
    let mut env = Rng::stream(99, "env");
    let mut cm = CostModel::new(&cfg(&[16, 16], 32, 500), 2, 3, 30, 8, 1, &mut init);
    let mut loss = 0.0;
    for _ in 0..25 {
        hazard_episode(&mut cm, &mut env, 30);
        cm.end_trajectory(&mut pairs);
        loss = cm.train(30, &mut batch);
    }
    (cm.digest(), loss)
}

#[test]
fn same_seed_same_digest_other_seed_differs() {
    let a = run(7);
    let b = run(7);
    let c = run(8);
    assert_eq!(a.0, b.0);
    assert_eq!(a.1.to_bits(), b.1.to_bits());
    assert_ne!(a.0, c.0);
}

#[test]
fn no_allocation_after_creation_and_exact_memory_bytes() {
    let c = cfg(&[24, 24], 32, 300);
    let (gd, od, t, q, slots) = (2, 7, 40, 16, 3);
    let before = snapshot().live;
    let mut init = Rng::stream(5, "init.cost_model");
    let mut cm = CostModel::new(&c, gd, od, t, q, slots, &mut init);
    let live = snapshot().live - before;
    assert_eq!(live as usize, CostModel::memory_bytes(&c, gd, od, t, q, slots));

    let mut pairs = Rng::stream(5, "cost_model.pairs");
    let mut batch = Rng::stream(5, "cost_model.batch");
    let mut env = Rng::stream(5, "env");
    let g = [0.1f32; 32];
    let s = [0.2f32; 7 * 16];
    let dp = [0.3f32; 16];
    let mut dg = [0.0f32; 32];
    let mut ds = [0.0f32; 7 * 16];
    let (_, n) = count(|| {
        for ep in 0..12 {
            cm.begin_trajectory();
            for k in 0..t {
                let gg = [env.range_f32(-1.0, 1.0), env.range_f32(-1.0, 1.0)];
                let cost = ((k + ep) % 3 == 0) as u8 as f32;
                cm.push_step(&gg, &s[..od], cost).unwrap();
            }
            let _ = cm.push_step(&g[..gd], &s[..od], 1.0); // full: an error, no allocation
            cm.end_trajectory(&mut pairs);
            cm.train(5, &mut batch);
            for slot in 0..slots {
                cm.forward(slot, &g[..q * gd], &s[..q * od], q);
                cm.backward_input(slot, &dp[..q], &mut dg[..q * gd], &mut ds[..q * od]);
            }
            cm.forward(0, &g[..3 * gd], &s[..3 * od], 3);
            cm.backward_input(0, &dp[..3], &mut dg[..3 * gd], &mut []);
            let _ = cm.prob(&g[..gd], &s[..od]);
        }
        cm.digest()
    });
    assert!(cm.len() == 300, "the ring filled and wrapped ({})", cm.len());
    assert_eq!(n, 0, "allocations after creation");
}
