//! Determinism of the RL core, and the gradients the actor losses rely on.
//!
//! `scripts/test.sh` runs this file in the dev profile and again in release: the frozen
//! digests (tests named `golden`) must be the same bits in both, so any change of summation
//! order, rounding or random streams is caught.

#[path = "support/gradcheck.rs"]
mod gradcheck;
#[path = "support/values.rs"]
mod values;

use gradcheck::{mlp_forward, to_f64};
use ites::math::Rng;
use ites::nn::{AdamConfig, Mlp};
use ites::rl::{Reduce, Td3, Td3Config, TwinCritic};
use values::random_vec;

/// `Td3::digest` after `UPDATES` updates of the learner of `seed` on seeded synthetic data.
const TD3_GOLDEN: u64 = 0x0db6_2ceb_a8e3_5774;
/// `TwinCritic::digest` after `UPDATES` max-target (cost critic) steps of seed 1.
const COST_CRITIC_GOLDEN: u64 = 0xdf6f_f375_3cf4_0e5d;
const UPDATES: usize = 40;

fn cfg() -> Td3Config {
    Td3Config {
        hidden: vec![32, 24],
        batch: 32,
        buffer_capacity: 400,
        policy_delay: 2,
        ..Td3Config::default()
    }
}

/// A learner of `seed` after `UPDATES` updates on 300 synthetic transitions (the batch
/// stream is also derived from `seed`).
fn trained(seed: u64) -> Td3 {
    let mut init = Rng::stream(seed, "det.init");
    let mut td3 = Td3::new(&cfg(), 5, &[1.0, 2.0], &mut init).unwrap();
    let mut data = Rng::stream(seed, "det.data");
    for t in 0..300 {
        let (s, a, s2) = (
            random_vec(&mut data, 5, -1.0, 1.0),
            random_vec(&mut data, 2, -1.0, 1.0),
            random_vec(&mut data, 5, -1.0, 1.0),
        );
        let r = data.range_f32(-1.0, 0.0);
        td3.store(&s, &a, r, &s2, t % 17 == 16).unwrap();
    }
    let mut batch = Rng::stream(seed, "det.batch");
    for _ in 0..UPDATES {
        let rep = td3.update(&mut batch);
        assert!(rep.critic_loss.is_finite());
    }
    td3
}

#[test]
fn td3_same_seed_bit_identical_and_golden() {
    let (a, b) = (trained(1), trained(1));
    assert_eq!(a.digest(), b.digest());
    assert_eq!(a.critic_steps(), UPDATES as u64);
    assert_eq!(a.actor().online().adam_steps(), (UPDATES / 2) as u64);
    let mut act = [[0.0f32; 2]; 2];
    let obs = [0.3f32, -0.2, 0.1, 0.5, -0.7];
    let (mut x, mut y) = (a, b);
    let mut r = Rng::stream(3, "det.act");
    x.act(&obs, false, &mut r, &mut act[0]).unwrap();
    y.act(&obs, false, &mut r, &mut act[1]).unwrap();
    assert_eq!(act[0].map(f32::to_bits), act[1].map(f32::to_bits));
    assert_eq!(x.digest(), TD3_GOLDEN, "TD3 digest changed: {:#018x}", x.digest());
}

#[test]
fn td3_other_seed_differs() {
    let a = trained(1);
    let b = trained(2);
    assert_ne!(a.digest(), b.digest());
    // The same weights but another batch stream also differ.
    let mut init = Rng::stream(1, "det.init");
    let fresh = Td3::new(&cfg(), 5, &[1.0, 2.0], &mut init).unwrap();
    assert_ne!(fresh.digest(), a.digest(), "updates changed nothing");
}

#[test]
fn cost_critic_max_target_golden() {
    let run = || {
        let mut rng = Rng::stream(1, "det.cost_critic");
        let (inp, b) = (9, 16);
        let mut c = TwinCritic::new(inp, &[20, 20], AdamConfig::new(1e-3).weight_decay(1e-4), b, &mut rng);
        let mut tq = vec![0.0f32; b];
        let mut y = vec![0.0f32; b];
        for _ in 0..UPDATES {
            let x2 = random_vec(&mut rng, b * inp, -1.0, 1.0);
            c.target_value(&x2, b, Reduce::Max, &mut tq);
            for (y, t) in y.iter_mut().zip(&tq) {
                *y = rng.range_f32(0.0, 1.0) + 0.99 * t;
            }
            let x = random_vec(&mut rng, b * inp, -1.0, 1.0);
            c.step(&x, &y, b);
            c.soft_update(0.005);
        }
        c
    };
    let (a, b) = (run(), run());
    assert_eq!(a.digest(), b.digest());
    assert_eq!(a.digest(), COST_CRITIC_GOLDEN, "cost-critic digest changed: {:#018x}", a.digest());
}

#[test]
fn max_and_min_targets_bound_each_head() {
    let mut rng = Rng::stream(5, "det.reduce");
    let mut c = TwinCritic::new(4, &[8], AdamConfig::default(), 6, &mut rng);
    let x = random_vec(&mut rng, 24, -1.0, 1.0);
    let (mut lo, mut hi) = ([0.0f32; 6], [0.0f32; 6]);
    c.target_value(&x, 6, Reduce::Min, &mut lo);
    c.target_value(&x, 6, Reduce::Max, &mut hi);
    let q1 = forward64(c.q1_target(), &to_f64(c.q1_target().params()), &to_f64(&x));
    let q2 = forward64(c.q2_target(), &to_f64(c.q2_target().params()), &to_f64(&x));
    for r in 0..6 {
        assert!((lo[r] as f64 - q1[r].min(q2[r])).abs() < 1e-5, "row {r}");
        assert!((hi[r] as f64 - q1[r].max(q2[r])).abs() < 1e-5, "row {r}");
        assert!(q1[r] != q2[r], "heads should be independently initialised");
    }
}

// ---- gradient checks against central finite differences of an f64 evaluation ----

/// The network `net`'s function with parameters `p` (laid out as `net.params()`),
/// evaluated in `f64` on the rows of `x`.
fn forward64(net: &Mlp, p: &[f64], x: &[f64]) -> Vec<f64> {
    mlp_forward(net.spec(), p, x, x.len() / net.inputs())
}

fn close(analytic: f64, fd: f64, scale: f64) -> bool {
    (analytic - fd).abs() <= 2e-4 * scale + 1e-3 * fd.abs()
}

#[test]
fn q1_input_grad_matches_f64_finite_differences() {
    let mut rng = Rng::stream(11, "det.gradcheck.critic");
    let (inp, n) = (7, 5);
    let mut c = TwinCritic::new(inp, &[16, 12], AdamConfig::default(), 8, &mut rng);
    let x = random_vec(&mut rng, n * inp, -1.0, 1.0);
    let mut dq = vec![0.0f32; n * inp];
    let q: Vec<f32> = c.q1_input_grad(&x, n, &mut dq).to_vec();
    let p = to_f64(c.q1().params());
    let q64 = forward64(c.q1(), &p, &to_f64(&x));
    let h = 1e-4;
    let mut max_g = 0.0f64;
    dq.iter().for_each(|g| max_g = max_g.max(g.abs() as f64));
    for r in 0..n {
        assert!((q[r] as f64 - q64[r]).abs() < 1e-5, "Q1 value row {r}");
        for k in 0..inp {
            let row = &x[r * inp..(r + 1) * inp];
            let e = |d: f64| {
                let mut rr: Vec<f64> = row.iter().map(|&v| v as f64).collect();
                rr[k] += d;
                forward64(c.q1(), &p, &rr)[0]
            };
            let fd = (e(h) - e(-h)) / (2.0 * h);
            let a = dq[r * inp + k] as f64;
            assert!(close(a, fd, max_g), "dQ1/dx row {r} input {k}: analytic {a}, fd {fd}");
        }
    }
    // Critic parameter gradients were not formed.
    assert!(c.q1().grads().iter().all(|&g| g == 0.0));
    // The weighted, staged form scales the same gradient.
    c.input_mut(n).copy_from_slice(&x);
    let mut dw = vec![0.0f32; n * inp];
    c.q1_input_grad_staged(n, -0.25, &mut dw);
    for (a, b) in dw.iter().zip(&dq) {
        assert!((a + 0.25 * b).abs() <= 1e-6 * (1.0 + b.abs()), "{a} vs −0.25·{b}");
    }
}

#[test]
fn actor_gradient_matches_f64_finite_differences() {
    let mut init = Rng::stream(12, "det.gradcheck.actor");
    let cfg = Td3Config { hidden: vec![16, 12], batch: 8, buffer_capacity: 10, ..Td3Config::default() };
    let (obs, scale) = (5, [1.0f32, 2.0]);
    let mut td3 = Td3::new(&cfg, obs, &scale, &mut init).unwrap();
    let n = 6;
    let states = random_vec(&mut init, n * obs, -1.0, 1.0);
    let loss = td3.actor_loss_grad(&states, n);
    let grads: Vec<f64> = td3.actor().online().grads().iter().map(|&g| g as f64).collect();
    assert!(td3.critic().q1().grads().iter().all(|&g| g == 0.0), "critic got parameter gradients");

    let actor = td3.actor().online();
    let q1 = td3.critic().q1();
    let qp = to_f64(q1.params());
    // L(θ) = −mean_r Q1([s_r, π_θ(s_r)]), all in f64.
    let objective = |theta: &[f64]| -> f64 {
        let u = forward64(actor, theta, &to_f64(&states));
        let mut rows = Vec::with_capacity(n * (obs + 2));
        for r in 0..n {
            rows.extend(states[r * obs..(r + 1) * obs].iter().map(|&v| v as f64));
            rows.extend_from_slice(&u[r * 2..r * 2 + 2]);
        }
        -forward64(q1, &qp, &rows).iter().sum::<f64>() / n as f64
    };
    let theta = to_f64(actor.params());
    assert!((loss as f64 - objective(&theta)).abs() < 1e-5, "loss {loss} vs {}", objective(&theta));
    let max_g = grads.iter().fold(0.0f64, |m, g| m.max(g.abs()));
    assert!(max_g > 1e-3, "degenerate actor gradient");
    let h = 1e-5;
    let mut nonzero = 0;
    for i in 0..theta.len() {
        let (mut tp, mut tm) = (theta.clone(), theta.clone());
        tp[i] += h;
        tm[i] -= h;
        let fd = (objective(&tp) - objective(&tm)) / (2.0 * h);
        assert!(close(grads[i], fd, max_g), "dL/dθ[{i}]: analytic {}, fd {fd}", grads[i]);
        nonzero += (fd.abs() > 1e-6) as usize;
    }
    assert!(nonzero > theta.len() / 2, "only {nonzero} of {} gradients are non-zero", theta.len());
}
