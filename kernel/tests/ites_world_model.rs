//! The world model (docs/reference-notes.md#world-model): it learns a known dynamics, elites
//! and early stopping follow the reference's rules, the budgeted schedule respects its bounds,
//! imagination's input gradients match finite differences through the scaler and along a routed
//! chain, only the drawn member is used per row, refits are deterministic, and nothing
//! allocates after construction (which allocates exactly `memory_bytes`).

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

use counting_alloc::{count, snapshot};
use ites::ites::config::{WmSchedule, WorldModelConfig};
use ites::ites::world_model::WorldModel;
use ites::math::Rng;

const OBS: usize = 4;
const ACT: usize = 2;
/// Per-dimension scales of the states, so the scaler matters.
const SCALE: [f32; OBS] = [1.0, 3.0, 0.5, 2.0];
const NOISE: f32 = 0.003;

fn config(
    members: usize,
    elites: usize,
    hidden: &[usize],
    batch: usize,
    schedule: WmSchedule,
) -> WorldModelConfig {
    let mut layer_decay: Vec<f32> = (0..hidden.len()).map(|l| 2.5e-5 * (l + 1) as f32).collect();
    layer_decay.push(1e-4);
    WorldModelConfig {
        members,
        elites,
        hidden: hidden.to_vec(),
        lr: 1e-3,
        batch,
        holdout_ratio: 0.2,
        max_epochs_since_update: 5,
        layer_decay,
        schedule,
        train_every_episodes: 1,
        capacity: 5_000,
    }
}

/// A fixed nonlinear dynamics: `Δs = 0.3·tanh(B·[s/scale, a]) ⊙ scale` (plus noise when
/// sampling).
struct Dynamics {
    b: [[f32; OBS + ACT]; OBS],
}

impl Dynamics {
    fn new() -> Dynamics {
        let mut rng = Rng::stream(99, "wm.test.dynamics");
        let mut b = [[0.0; OBS + ACT]; OBS];
        for row in &mut b {
            for v in row.iter_mut() {
                *v = rng.range_f32(-1.0, 1.0);
            }
        }
        Dynamics { b }
    }

    fn delta(&self, s: &[f32], a: &[f32], out: &mut [f32]) {
        for (i, o) in out.iter_mut().enumerate() {
            let mut z = 0.0f32;
            for j in 0..OBS {
                z += self.b[i][j] * s[j] / SCALE[j];
            }
            for (&b, &ak) in self.b[i][OBS..].iter().zip(a) {
                z += b * ak;
            }
            *o = 0.3 * libm::tanhf(z) * SCALE[i];
        }
    }

    /// One random transition `(s, a, s')`.
    fn sample(&self, rng: &mut Rng, noise: f32) -> ([f32; OBS], [f32; ACT], [f32; OBS]) {
        let mut s = [0.0; OBS];
        let mut a = [0.0; ACT];
        let mut d = [0.0; OBS];
        for j in 0..OBS {
            s[j] = rng.range_f32(-1.0, 1.0) * SCALE[j] + 0.5;
        }
        for v in &mut a {
            *v = rng.range_f32(-1.0, 1.0);
        }
        self.delta(&s, &a, &mut d);
        let mut s2 = [0.0; OBS];
        for j in 0..OBS {
            s2[j] = s[j] + d[j] + noise * rng.normal_f32() * SCALE[j];
        }
        (s, a, s2)
    }
}

fn fill(wm: &mut WorldModel, dyn_: &Dynamics, n: usize, seed: u64) {
    let mut rng = Rng::stream(seed, "wm.test.data");
    for _ in 0..n {
        let (s, a, s2) = dyn_.sample(&mut rng, NOISE);
        wm.add(&s, &a, &s2).unwrap();
    }
}

/// Test set: rows of `s`, `a`, and the noiseless `s'`.
fn test_set(dyn_: &Dynamics, n: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut rng = Rng::stream(5, "wm.test.heldout");
    let (mut s, mut a, mut s2) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n {
        let (si, ai, _) = dyn_.sample(&mut rng, 0.0);
        let mut d = [0.0; OBS];
        dyn_.delta(&si, &ai, &mut d);
        s.extend_from_slice(&si);
        a.extend_from_slice(&ai);
        s2.extend(si.iter().zip(&d).map(|(x, y)| x + y));
    }
    (s, a, s2)
}

fn mse(x: &[f32], y: &[f32]) -> f64 {
    x.iter().zip(y).map(|(&p, &t)| ((p - t) as f64).powi(2)).sum::<f64>() / x.len() as f64
}

fn member_mse(wm: &mut WorldModel, e: usize, s: &[f32], a: &[f32], s2: &[f32]) -> f64 {
    let n = s.len() / OBS;
    let mut pred = vec![0.0; n * OBS];
    wm.predict_member(e, s, a, n, &mut pred);
    mse(&pred, s2)
}

#[test]
fn learns_a_known_nonlinear_dynamics() {
    let dyn_ = Dynamics::new();
    let cfg = config(4, 3, &[32, 32], 32, WmSchedule::Budget { epochs: 80, samples: 2_000 });
    let mut wm = WorldModel::new(&cfg, OBS, ACT, 64, 1, &mut Rng::stream(1, "init.world_model"));
    fill(&mut wm, &dyn_, 2_000, 1);
    let (s, a, s2) = test_set(&dyn_, 500);
    let zero = mse(&s, &s2); // predicting Δs = 0
    let untrained = member_mse(&mut wm, 0, &s, &a, &s2);

    let rep = wm.train(&mut Rng::stream(1, "world_model.split"), &mut Rng::stream(1, "world_model.shuffle"));
    assert!(wm.is_trained());
    assert_eq!((rep.train_samples, rep.holdout_samples), (1_600, 400));
    assert!(rep.epochs >= 10 && rep.epochs <= 80, "epochs {}", rep.epochs);
    // The training NLL went far below the log-variance floor of an untrained model.
    assert!(rep.train_loss < -20.0, "train NLL {}", rep.train_loss);
    for &e in rep.elites() {
        let m = member_mse(&mut wm, e as usize, &s, &a, &s2);
        // The zero predictor's MSE is ≈ 0.1 (as is the untrained model's); the label noise
        // variance, averaged over the dims, is NOISE²·mean(scale²) ≈ 3e-5. Measured: elites
        // reach ≈ 1e-4 on noiseless held-out data (a factor ≈ 1000), holdout ≈ 1e-4 – 2e-4.
        assert!(m < zero / 500.0, "elite {e}: test MSE {m} vs zero predictor {zero}, untrained {untrained}");
        assert!((rep.holdout_mse()[e as usize] as f64) < zero / 300.0);
    }
    // Imagination (routed over elites) predicts held-out transitions as accurately.
    let n = 64;
    let mut members = vec![0u8; n];
    wm.draw_elites(&mut Rng::stream(1, "controller.elite"), &mut members);
    let mut pred = vec![0.0; n * OBS];
    wm.imagine_forward(0, &s[..n * OBS], &a[..n * ACT], &members, n, &mut pred);
    let m = mse(&pred, &s2[..n * OBS]);
    assert!(m < zero / 500.0, "imagined MSE {m} vs zero predictor {zero}");
}

#[test]
fn elites_are_the_members_with_the_lowest_recomputed_holdout_mse() {
    let dyn_ = Dynamics::new();
    let cfg = config(5, 3, &[16, 16], 32, WmSchedule::Budget { epochs: 3, samples: 1_000 });
    let mut wm = WorldModel::new(&cfg, OBS, ACT, 8, 1, &mut Rng::stream(2, "init.world_model"));
    fill(&mut wm, &dyn_, 1_500, 2);
    let rep = wm.train(&mut Rng::stream(2, "split"), &mut Rng::stream(2, "shuffle"));
    assert_eq!(rep.elites(), wm.elites());
    // Recompute every member's holdout MSE from the holdout indices, with predict_member.
    let (hold, train) = wm.last_split();
    let (hold, train) = (hold.to_vec(), train.to_vec());
    assert_eq!((hold.len(), train.len()), (200, 800));
    let (mut s, mut a, mut s2) = (Vec::new(), Vec::new(), Vec::new());
    for &i in &hold {
        let (si, ai, s2i) = wm.transition(i as usize);
        s.extend_from_slice(si);
        a.extend_from_slice(ai);
        s2.extend_from_slice(s2i);
    }
    let mut recomputed = Vec::new();
    for e in 0..5 {
        // MSE of the delta = MSE of s + μ against s' up to rounding of the additions.
        let m = member_mse(&mut wm, e, &s, &a, &s2);
        let r = rep.holdout_mse()[e] as f64;
        assert!((m - r).abs() <= 1e-3 * r + 1e-7, "member {e}: recomputed {m}, reported {r}");
        recomputed.push(r);
    }
    let mut order: Vec<usize> = (0..5).collect();
    order.sort_by(|&x, &y| recomputed[x].total_cmp(&recomputed[y]));
    let want: Vec<u8> = order[..3].iter().map(|&e| e as u8).collect();
    assert_eq!(rep.elites(), &want[..]);
    // The members really differ, so the choice is not vacuous.
    assert!(recomputed[order[0]] < recomputed[order[4]]);
    // Elite draws only ever return elites, and reach all of them.
    let mut draws = vec![0u8; 600];
    wm.draw_elites(&mut Rng::stream(2, "elite"), &mut draws);
    for &e in &want {
        let c = draws.iter().filter(|&&d| d == e).count();
        assert!((150..=250).contains(&c), "elite {e} drawn {c} times of 600");
    }
    assert!(draws.iter().all(|d| want.contains(d)));
}

#[test]
fn early_stopping_follows_the_reference_rule() {
    let dyn_ = Dynamics::new();
    // With lr = 0 nothing changes: epoch 0 improves on the initial 1e10, then no member
    // improves, so training stops once `since > max_epochs_since_update`.
    let mut cfg = config(3, 2, &[8], 32, WmSchedule::Reference { max_epochs: 0 });
    cfg.lr = 0.0;
    cfg.max_epochs_since_update = 3;
    let mut wm = WorldModel::new(&cfg, OBS, ACT, 8, 1, &mut Rng::stream(3, "init"));
    fill(&mut wm, &dyn_, 300, 3);
    let rep = wm.train(&mut Rng::stream(3, "split"), &mut Rng::stream(3, "shuffle"));
    assert_eq!(rep.epochs, 3 + 2);
    assert!(rep.early_stopped);
    assert_eq!(rep.last_improved_epoch, Some(0));

    // With learning, it still stops, right after the rule says so.
    cfg.lr = 1e-3;
    cfg.max_epochs_since_update = 2;
    let mut wm = WorldModel::new(&cfg, OBS, ACT, 8, 1, &mut Rng::stream(3, "init"));
    fill(&mut wm, &dyn_, 400, 3);
    let rep = wm.train(&mut Rng::stream(3, "split"), &mut Rng::stream(3, "shuffle"));
    assert!(rep.early_stopped, "{rep:?}");
    let last = rep.last_improved_epoch.unwrap();
    assert!(last >= 1, "learning improves after epoch 0: {rep:?}");
    assert_eq!(rep.epochs, last + 2 + 2);
}

#[test]
fn epoch_caps_and_the_budget_are_respected() {
    let dyn_ = Dynamics::new();
    // Reference { max_epochs: 1 } stops after epoch index 1: two epochs.
    let mut cfg = config(3, 2, &[8], 32, WmSchedule::Reference { max_epochs: 1 });
    cfg.lr = 0.0;
    let mut wm = WorldModel::new(&cfg, OBS, ACT, 8, 1, &mut Rng::stream(4, "init"));
    fill(&mut wm, &dyn_, 250, 4);
    let rep = wm.train(&mut Rng::stream(4, "split"), &mut Rng::stream(4, "shuffle"));
    assert_eq!((rep.epochs, rep.early_stopped), (2, false));
    // The whole buffer: 250 → 50 held out, 200 trained on.
    assert_eq!((rep.holdout_samples, rep.train_samples), (50, 200));
    let (h, t) = wm.last_split();
    let mut all: Vec<u32> = h.iter().chain(t).copied().collect();
    all.sort_unstable();
    assert_eq!(all, (0..250).collect::<Vec<u32>>());

    // Budget: at most 3 epochs over a uniform subset of at most 300 of 1000 transitions.
    let cfg = config(3, 2, &[8], 32, WmSchedule::Budget { epochs: 3, samples: 300 });
    let mut wm = WorldModel::new(&cfg, OBS, ACT, 8, 1, &mut Rng::stream(4, "init"));
    fill(&mut wm, &dyn_, 1_000, 4);
    let mut split = Rng::stream(4, "split");
    let mut shuffle = Rng::stream(4, "shuffle");
    let mut mean_index = 0.0f64;
    let mut previous: Vec<u32> = Vec::new();
    let rounds = 10;
    for _ in 0..rounds {
        let rep = wm.train(&mut split, &mut shuffle);
        assert!(rep.epochs <= 3 && rep.epochs >= 1);
        assert_eq!((rep.holdout_samples, rep.train_samples), (60, 240));
        let (h, t) = wm.last_split();
        let mut all: Vec<u32> = h.iter().chain(t).copied().collect();
        assert!(all.iter().all(|&i| i < 1_000));
        mean_index += all.iter().map(|&i| i as f64).sum::<f64>() / 300.0 / rounds as f64;
        assert_ne!(h, &previous[..], "the holdout is redrawn at every refit");
        previous = h.to_vec();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), 300, "without replacement");
    }
    // Uniform over the buffer: mean index ≈ 499.5 (std of the mean over 3000 draws ≈ 5.3).
    assert!((mean_index - 499.5).abs() < 25.0, "mean index {mean_index}");
    // A budget above the buffer size takes everything; lr = 0 makes all 3 epochs run.
    let mut cfg = config(3, 2, &[8], 32, WmSchedule::Budget { epochs: 3, samples: 5_000 });
    cfg.lr = 0.0;
    let mut wm = WorldModel::new(&cfg, OBS, ACT, 8, 1, &mut Rng::stream(4, "init"));
    fill(&mut wm, &dyn_, 120, 4);
    let rep = wm.train(&mut split, &mut shuffle);
    assert_eq!((rep.epochs, rep.holdout_samples, rep.train_samples), (3, 24, 96));
}

#[test]
fn training_with_too_little_data_does_nothing() {
    let cfg = config(2, 1, &[8], 32, WmSchedule::Reference { max_epochs: 0 });
    let mut wm = WorldModel::new(&cfg, OBS, ACT, 8, 1, &mut Rng::stream(5, "init"));
    let d0 = wm.digest();
    let rep = wm.train(&mut Rng::stream(5, "a"), &mut Rng::stream(5, "b"));
    assert_eq!(rep.epochs, 0);
    wm.add(&[0.0; OBS], &[0.0; ACT], &[1.0; OBS]).unwrap();
    let rep = wm.train(&mut Rng::stream(5, "a"), &mut Rng::stream(5, "b"));
    assert_eq!(rep.epochs, 0);
    assert!(!wm.is_trained());
    assert_eq!(wm.digest(), d0);
    // Two transitions: one held out, one trained on.
    wm.add(&[1.0; OBS], &[0.5; ACT], &[0.0; OBS]).unwrap();
    let rep = wm.train(&mut Rng::stream(5, "a"), &mut Rng::stream(5, "b"));
    assert!(rep.epochs > 0 && rep.holdout_samples == 1 && rep.train_samples == 1);
    // Bad input is an error and changes nothing.
    assert!(wm.add(&[0.0; 3], &[0.0; ACT], &[0.0; OBS]).is_err());
    assert!(wm.add(&[0.0; OBS], &[f32::NAN, 0.0], &[0.0; OBS]).is_err());
    assert_eq!(wm.len(), 2);
}

/// `L = Σ w·ŝ_H` accumulated in f64, for a chain of imagined steps with fixed routing.
fn chain_loss(
    wm: &mut WorldModel,
    s0: &[f32],
    acts: &[Vec<f32>],
    routes: &[Vec<u8>],
    w: &[f32],
    n: usize,
) -> f64 {
    let mut s = s0.to_vec();
    let mut next = vec![0.0; s.len()];
    for (h, (a, r)) in acts.iter().zip(routes).enumerate() {
        wm.imagine_forward(h, &s, a, r, n, &mut next);
        std::mem::swap(&mut s, &mut next);
    }
    s.iter().zip(w).map(|(&x, &c)| x as f64 * c as f64).sum()
}

#[test]
fn imagination_input_gradients_match_finite_differences_along_a_routed_chain() {
    let dyn_ = Dynamics::new();
    let cfg = config(3, 3, &[12, 12], 32, WmSchedule::Budget { epochs: 2, samples: 400 });
    let (n, steps) = (5, 3);
    let mut wm = WorldModel::new(&cfg, OBS, ACT, n, steps, &mut Rng::stream(6, "init"));
    fill(&mut wm, &dyn_, 400, 6);
    wm.train(&mut Rng::stream(6, "split"), &mut Rng::stream(6, "shuffle"));
    let (_, sd) = wm.scaler();
    let sd = sd.to_vec();
    assert!(sd[1] > 1.5 && sd[2] < 0.4, "the scaler is not the identity: {sd:?}");

    let mut rng = Rng::stream(6, "gradcheck");
    let mut s0 = vec![0.0f32; n * OBS];
    for (i, v) in s0.iter_mut().enumerate() {
        *v = rng.range_f32(-1.0, 1.0) * SCALE[i % OBS];
    }
    let acts: Vec<Vec<f32>> =
        (0..steps).map(|_| (0..n * ACT).map(|_| rng.range_f32(-1.0, 1.0)).collect()).collect();
    let routes: Vec<Vec<u8>> = (0..steps).map(|_| (0..n).map(|_| rng.index(3) as u8).collect()).collect();
    assert!(routes.iter().flatten().any(|&m| m != routes[0][0]), "rows use several members");
    let w: Vec<f32> = (0..n * OBS).map(|_| rng.range_f32(-1.0, 1.0)).collect();

    // Analytic: forward the chain, then back through it.
    let grads_before = wm.ensemble().grads().to_vec();
    let params_before = wm.ensemble().params().to_vec();
    chain_loss(&mut wm, &s0, &acts, &routes, &w, n);
    let mut d_next = w.clone();
    let mut d_acts = vec![vec![0.0f32; n * ACT]; steps];
    for h in (0..steps).rev() {
        let mut d_s = vec![0.0f32; n * OBS];
        wm.imagine_backward(h, &d_next, &mut d_s, &mut d_acts[h]);
        d_next = d_s;
    }
    let d_s0 = d_next;
    assert_eq!(wm.ensemble().grads(), &grads_before[..], "no parameter gradient (same maths, less work)");
    assert_eq!(wm.ensemble().params(), &params_before[..]);

    let check = |what: &str, i: usize, analytic: f32, num: f64| {
        let err = (analytic as f64 - num).abs();
        // Measured: max error 1.4e-5 for gradients of 4e-4 … 0.6.
        assert!(err <= 2e-3 * num.abs() + 3e-5, "{what}[{i}]: analytic {analytic}, numeric {num}");
    };
    for i in 0..n * OBS {
        let eps = 1e-2 * sd[i % OBS];
        let mut p = s0.clone();
        p[i] += eps;
        let lp = chain_loss(&mut wm, &p, &acts, &routes, &w, n);
        p[i] -= 2.0 * eps;
        let lm = chain_loss(&mut wm, &p, &acts, &routes, &w, n);
        check("d_s0", i, d_s0[i], (lp - lm) / (2.0 * eps as f64));
    }
    for h in 0..steps {
        for i in 0..n * ACT {
            let eps = 1e-2 * sd[OBS + i % ACT];
            let mut pa = acts.clone();
            pa[h][i] += eps;
            let lp = chain_loss(&mut wm, &s0, &pa, &routes, &w, n);
            pa[h][i] -= 2.0 * eps;
            let lm = chain_loss(&mut wm, &s0, &pa, &routes, &w, n);
            check("d_a", h * 100 + i, d_acts[h][i], (lp - lm) / (2.0 * eps as f64));
        }
    }
    // d_s is accumulated into, d_a overwritten.
    chain_loss(&mut wm, &s0, &acts[..1], &routes[..1], &w, n);
    let mut d_s = vec![1.0f32; n * OBS];
    let mut d_a = vec![7.0f32; n * ACT];
    wm.imagine_backward(0, &w, &mut d_s, &mut d_a);
    let mut d_s_fresh = vec![0.0f32; n * OBS];
    let mut d_a_fresh = vec![0.0f32; n * ACT];
    wm.imagine_backward(0, &w, &mut d_s_fresh, &mut d_a_fresh);
    assert_eq!(d_a, d_a_fresh);
    for (x, y) in d_s.iter().zip(&d_s_fresh) {
        assert_eq!(*x, 1.0 + *y);
    }
}

#[test]
fn each_row_uses_only_its_drawn_member() {
    let dyn_ = Dynamics::new();
    let cfg = config(4, 4, &[16, 16], 32, WmSchedule::Budget { epochs: 2, samples: 500 });
    let n = 40;
    let mut wm = WorldModel::new(&cfg, OBS, ACT, n, 2, &mut Rng::stream(7, "init"));
    fill(&mut wm, &dyn_, 500, 7);
    wm.train(&mut Rng::stream(7, "split"), &mut Rng::stream(7, "shuffle"));
    let (s, a, _) = test_set(&dyn_, n);
    let mut route = vec![0u8; n];
    wm.draw_elites(&mut Rng::stream(7, "elite"), &mut route);
    let mut routed = vec![0.0; n * OBS];
    wm.imagine_forward(1, &s, &a, &route, n, &mut routed);
    let mut per_member = vec![vec![0.0; n * OBS]; 4];
    for (e, out) in per_member.iter_mut().enumerate() {
        wm.predict_member(e, &s, &a, n, out);
    }
    for r in 0..n {
        let e = route[r] as usize;
        assert_eq!(&routed[r * OBS..(r + 1) * OBS], &per_member[e][r * OBS..(r + 1) * OBS], "row {r}");
        // The members disagree, so the check identifies the member.
        let other = (e + 1) % 4;
        assert_ne!(&routed[r * OBS..(r + 1) * OBS], &per_member[other][r * OBS..(r + 1) * OBS]);
    }
    // Only the drawn members ran: the slot's per-member row counts are the routing's.
    for e in 0..4 {
        let want = route.iter().filter(|&&m| m as usize == e).count();
        assert_eq!(wm.ensemble().member_rows(2, e), want);
    }
}

fn trained_digest(init: u64, split: u64) -> (u64, Vec<f32>) {
    let dyn_ = Dynamics::new();
    let cfg = config(3, 2, &[16, 16], 32, WmSchedule::Budget { epochs: 3, samples: 600 });
    let mut wm = WorldModel::new(&cfg, OBS, ACT, 8, 1, &mut Rng::stream(init, "init.world_model"));
    fill(&mut wm, &dyn_, 700, 8);
    let rep = wm
        .train(&mut Rng::stream(split, "world_model.split"), &mut Rng::stream(split, "world_model.shuffle"));
    (wm.digest(), rep.holdout_mse().to_vec())
}

#[test]
fn refits_are_deterministic_and_seed_dependent() {
    let (a, ma) = trained_digest(1, 1);
    let (b, mb) = trained_digest(1, 1);
    assert_eq!(a, b);
    assert_eq!(
        ma.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        mb.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    assert_ne!(a, trained_digest(2, 1).0, "init seed");
    assert_ne!(a, trained_digest(1, 2).0, "split/shuffle seed");
}

#[test]
fn construction_allocates_memory_bytes_and_nothing_else_allocates() {
    let dyn_ = Dynamics::new();
    for (cfg, rows, slots) in [
        (config(3, 2, &[16, 16], 32, WmSchedule::Budget { epochs: 2, samples: 500 }), 16, 3),
        (config(4, 3, &[8], 200, WmSchedule::Reference { max_epochs: 1 }), 7, 1),
        (config(2, 1, &[8, 8, 8], 4, WmSchedule::Budget { epochs: 1, samples: 100 }), 0, 0),
    ] {
        let before = snapshot().live;
        let mut wm = WorldModel::new(&cfg, OBS, ACT, rows, slots, &mut Rng::stream(9, "init"));
        let live = snapshot().live - before;
        assert_eq!(live as usize, WorldModel::memory_bytes(&cfg, OBS, ACT, rows, slots), "{cfg:?}");

        let mut rng = Rng::stream(9, "data");
        let samples: Vec<_> = (0..700).map(|_| dyn_.sample(&mut rng, NOISE)).collect();
        let (s, a, _) = test_set(&dyn_, rows.max(1));
        let mut split = Rng::stream(9, "split");
        let mut shuffle = Rng::stream(9, "shuffle");
        let mut elite = Rng::stream(9, "elite");
        let mut route = vec![0u8; rows];
        let mut next = vec![0.0f32; rows * OBS];
        let mut d_s = vec![0.0f32; rows * OBS];
        let mut d_a = vec![0.0f32; rows * ACT];
        let w = vec![0.5f32; rows * OBS];
        let (_, allocs) = count(|| {
            for (i, (s, a, s2)) in samples.iter().enumerate() {
                wm.add(s, a, s2).unwrap();
                if i % 350 == 349 {
                    wm.train(&mut split, &mut shuffle);
                }
            }
            for h in 0..slots {
                wm.draw_elites(&mut elite, &mut route);
                wm.imagine_forward(h, &s[..rows * OBS], &a[..rows * ACT], &route, rows, &mut next);
            }
            for h in (0..slots).rev() {
                wm.imagine_backward(h, &w, &mut d_s, &mut d_a);
            }
            wm.predict_member(0, &s[..rows * OBS], &a[..rows * ACT], rows, &mut next);
            wm.digest()
        });
        assert_eq!(allocs, 0, "{cfg:?}");
        assert!(wm.is_trained());
    }
}
