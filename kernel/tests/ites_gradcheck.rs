//! Gradient checks of the agent's composite losses against central finite differences of
//! an independent f64 reference written here:
//!
//! - the imagined-safety loss `β·mean CM(φ(ŝ_H), ŝ_H)` with respect to the actor's
//!   parameters, through H world-model and actor calls and the subgoal chain;
//! - the manager's whole actor loss `(−mean Q1 + k·L_adj + λ·mean Qc1)/(1 + λ) + β_h·mean CM`.

use ites::ites::config::{AdjacencyConfig, CostModelConfig, WmSchedule, WorldModelConfig};
use ites::ites::cost_model::CostModel;
use ites::ites::imagination::{FirstStep, Imagination};
use ites::ites::view::ControllerView;
use ites::ites::world_model::WorldModel;
use ites::math::Rng;
use ites::nn::{AdamConfig, Ensemble, Mlp, MlpSpec, OutAct};
use ites::rl::td3::Actor;

#[path = "support/gradcheck.rs"]
mod gradcheck;

use gradcheck::{max_abs, mlp_forward, sigmoid64, to_f64};

/// An f64 copy of a network: its spec (with a linear output) and its parameters, laid out
/// as `Mlp::params` (per layer `wt`, then `b`).
#[derive(Clone)]
struct Net {
    spec: MlpSpec,
    params: Vec<f64>,
}

impl Net {
    fn of(m: &Mlp) -> Net {
        Net { spec: m.spec().clone().out_act(OutAct::Identity), params: to_f64(m.params()) }
    }
    fn of_member(ens: &Ensemble, e: usize) -> Net {
        Net { spec: ens.spec().clone().out_act(OutAct::Identity), params: to_f64(ens.member_params(e)) }
    }
    /// Linear output (before any output activation) for one row.
    fn forward(&self, x: &[f64]) -> Vec<f64> {
        mlp_forward(&self.spec, &self.params, x, 1)
    }
    /// Parameter `i`, in the order of `Mlp::params`.
    fn param(&mut self, i: usize) -> &mut f64 {
        &mut self.params[i]
    }
}

/// Compares analytic gradients with f64 central differences of `f`, over parameters `idx`.
fn check_params(name: &str, analytic: &[f32], idx: &[usize], mut f: impl FnMut(usize, f64) -> f64) {
    let eps = 1e-5;
    let fd: Vec<f64> = idx.iter().map(|&i| (f(i, eps) - f(i, -eps)) / (2.0 * eps)).collect();
    let picked: Vec<f32> = idx.iter().map(|&i| analytic[i]).collect();
    let scale = max_abs(&fd);
    let worst = gradcheck::assert_gradient(name, &picked, &fd, 0.02 * scale, 1e-4, 1e-6);
    eprintln!("{name}: {} parameters, worst relative error {worst:.2e}, scale {scale:.2e}", idx.len());
}

const OBS: usize = 4;
const GOAL: usize = 2;
const ACT: usize = 2;

fn world_model(rng: &mut Rng, rows: usize, slots: usize) -> WorldModel {
    let cfg = WorldModelConfig {
        members: 3,
        elites: 2,
        hidden: vec![8, 8],
        lr: 1e-3,
        batch: 16,
        holdout_ratio: 0.2,
        max_epochs_since_update: 5,
        layer_decay: vec![2.5e-5, 5e-5, 1e-4],
        schedule: WmSchedule::Budget { epochs: 3, samples: 300 },
        train_every_episodes: 1,
        capacity: 400,
    };
    let mut wm = WorldModel::new(&cfg, OBS, ACT, rows, slots, rng);
    let mut data = Rng::stream(5, "gradcheck.data");
    for _ in 0..300 {
        let s: Vec<f32> = (0..OBS).map(|_| data.range_f32(-1.0, 1.0)).collect();
        let a: Vec<f32> = (0..ACT).map(|_| data.range_f32(-1.0, 1.0)).collect();
        let s2: Vec<f32> = (0..OBS).map(|j| s[j] + 0.3 * a[j % ACT] - 0.1 * s[(j + 1) % OBS]).collect();
        wm.add(&s, &a, &s2).unwrap();
    }
    let (mut r1, mut r2) = (Rng::stream(1, "split"), Rng::stream(1, "shuffle"));
    wm.train(&mut r1, &mut r2);
    assert!(wm.is_trained());
    wm
}

fn cost_model(rng: &mut Rng, rows: usize) -> CostModel {
    let cfg = CostModelConfig { hidden: vec![8, 8], lr: 1e-3, weight_decay: 1e-4, batch: 8, capacity: 100 };
    CostModel::new(&cfg, GOAL, OBS, 10, rows, 1, rng)
}

#[test]
fn imagined_safety_gradient_matches_finite_differences() {
    let (n, h) = (5usize, 3usize);
    let mut rng = Rng::stream(3, "gradcheck.init");
    let scale = [1.0f32, 1.0];
    let mut actor = Actor::new(OBS + GOAL, &[8, 8], &scale, AdamConfig::new(1e-3), n, 1 + h, &mut rng);
    let mut wm = world_model(&mut rng, n, h);
    let mut cm = cost_model(&mut rng, n);
    let mut img = Imagination::new(OBS, GOAL, ACT, &[0, 1], ControllerView::new(false, &[0, 1]), h, n);
    let mut data = Rng::stream(9, "gradcheck.batch");
    let s0: Vec<f32> = (0..n * OBS).map(|_| data.range_f32(-1.0, 1.0)).collect();
    let g0: Vec<f32> = (0..n * GOAL).map(|_| data.range_f32(-0.5, 0.5)).collect();
    let beta = 3.0f32;

    let elite_seed = Rng::stream(4, "gradcheck.elites");
    actor.zero_grad();
    let mut er = elite_seed.clone();
    let s_mean = img.run(
        actor.online_mut(),
        1,
        &mut wm,
        &mut cm,
        0,
        &s0,
        &g0,
        n,
        h,
        &mut er,
        Some(beta),
        FirstStep::Fresh,
    );
    let analytic = actor.online().grads().to_vec();

    // The same rollout sharing its first actor call with a caller's term Σ c·â₀ (as the
    // controller shares it with the TD3 actor loss): slot 0 holds π(clean(s₀), g₀).
    let c: Vec<f32> = (0..n * ACT).map(|_| data.range_f32(-1.0, 1.0)).collect();
    actor.zero_grad();
    {
        let x = actor.online_mut().input_mut(0, n);
        for r in 0..n {
            let row = &mut x[r * (OBS + GOAL)..(r + 1) * (OBS + GOAL)];
            row[..OBS].copy_from_slice(&s0[r * OBS..(r + 1) * OBS]);
            row[0] = 0.0;
            row[1] = 0.0;
            row[OBS..].copy_from_slice(&g0[r * GOAL..(r + 1) * GOAL]);
        }
    }
    actor.online_mut().forward_staged(0, n);
    let mut er = elite_seed.clone();
    let shared = FirstStep::Shared { da: &c };
    let s_mean_shared =
        img.run(actor.online_mut(), 1, &mut wm, &mut cm, 0, &s0, &g0, n, h, &mut er, Some(beta), shared);
    assert_eq!(s_mean_shared.to_bits(), s_mean.to_bits(), "sharing the first step changes the rollout");
    let analytic_shared = actor.online().grads().to_vec();

    // The same elite draws for the reference.
    let mut er = elite_seed.clone();
    let mut members = vec![vec![0u8; n]; h];
    for m in members.iter_mut() {
        wm.draw_elites(&mut er, m);
    }
    let (mu, sd) = wm.scaler();
    let (mu, sd): (Vec<f64>, Vec<f64>) =
        (mu.iter().map(|&v| v as f64).collect(), sd.iter().map(|&v| v as f64).collect());
    let wm_nets: Vec<Net> = (0..3).map(|e| Net::of_member(wm.ensemble(), e)).collect();
    let cm_net = Net::of(cm.net());
    let actor0 = Net::of(actor.online());
    let loss = |actor: &Net| -> f64 {
        let mut total = 0.0;
        for r in 0..n {
            let mut s: Vec<f64> = s0[r * OBS..(r + 1) * OBS].iter().map(|&v| v as f64).collect();
            let mut g: Vec<f64> = g0[r * GOAL..(r + 1) * GOAL].iter().map(|&v| v as f64).collect();
            for m in members.iter() {
                let mut x = s.clone();
                x[0] = 0.0;
                x[1] = 0.0;
                x.extend_from_slice(&g);
                let a: Vec<f64> = actor.forward(&x).iter().map(|v| v.tanh()).collect();
                let mut xin: Vec<f64> = s.iter().chain(a.iter()).copied().collect();
                for (j, v) in xin.iter_mut().enumerate() {
                    *v = (*v - mu[j]) / sd[j];
                }
                let out = wm_nets[m[r] as usize].forward(&xin);
                let s2: Vec<f64> = (0..OBS).map(|j| s[j] + out[j]).collect();
                g = (0..GOAL).map(|k| s[k] + g[k] - s2[k]).collect();
                s = s2;
            }
            let x: Vec<f64> = s[..GOAL].iter().chain(s.iter()).copied().collect();
            total += sigmoid64(cm_net.forward(&x)[0]);
        }
        beta as f64 * total / n as f64
    };
    assert!(
        (loss(&actor0) / beta as f64 - s_mean as f64).abs() < 1e-4,
        "reference forward matches the kernel"
    );
    let np = analytic.len();
    let idx: Vec<usize> = (0..np).step_by(3).collect();
    check_params("imagination", &analytic, &idx, |i, e| {
        let mut a = actor0.clone();
        *a.param(i) += e;
        loss(&a)
    });
    // Shared first step: the gradient of loss + Σ_r c_r·â₀(r).
    let extra = |actor: &Net| -> f64 {
        let mut total = 0.0;
        for r in 0..n {
            let mut x: Vec<f64> = s0[r * OBS..(r + 1) * OBS].iter().map(|&v| v as f64).collect();
            x[0] = 0.0;
            x[1] = 0.0;
            x.extend(g0[r * GOAL..(r + 1) * GOAL].iter().map(|&v| v as f64));
            let a = actor.forward(&x);
            total += (0..ACT).map(|j| c[r * ACT + j] as f64 * a[j].tanh()).sum::<f64>();
        }
        total
    };
    check_params("imagination, first step shared", &analytic_shared, &idx, |i, e| {
        let mut a = actor0.clone();
        *a.param(i) += e;
        loss(&a) + extra(&a)
    });
}

#[test]
fn manager_actor_loss_gradient_matches_finite_differences() {
    use ites::ites::adjacency::Adjacency;
    use ites::rl::td3::TwinCritic;
    let n = 6usize;
    let mut rng = Rng::stream(8, "gradcheck.manager");
    let sub = [1.5f32, 1.5];
    let mut actor = Actor::new(OBS + GOAL, &[8, 8], &sub, AdamConfig::new(1e-3), n, 1, &mut rng);
    let mut critic = TwinCritic::new(OBS + 2 * GOAL, &[8, 8], AdamConfig::new(1e-3), n, &mut rng);
    let mut cost_critic = TwinCritic::new(OBS + 2 * GOAL, &[8, 8], AdamConfig::new(1e-3), n, &mut rng);
    let adj_cfg = AdjacencyConfig {
        max_cells: 50,
        hidden: vec![8, 8],
        embedding: 4,
        lr: 2e-4,
        epochs: 1,
        batch: 8,
        discretization: 1.0,
        margin_pos: 1.0,
        margin_neg: 1.2,
        trajectory_capacity: 100,
    };
    let mut adj = Adjacency::new(&adj_cfg, GOAL, n, &mut rng);
    let mut cm = cost_model(&mut rng, n);
    let mut data = Rng::stream(2, "gradcheck.manager.batch");
    let s: Vec<f32> = (0..n * OBS).map(|_| data.range_f32(-1.0, 1.0)).collect();
    let g: Vec<f32> = (0..n * GOAL).map(|_| data.range_f32(-1.0, 1.0)).collect();
    let (lambda, k_adj, beta) = (0.7f32, 20.0f32, 4.0f32);
    let ag: Vec<f32> = (0..n).flat_map(|r| [s[r * OBS], s[r * OBS + 1]]).collect();

    let mut scratch = ites::ites::manager::ActorLossScratch::new(n, OBS, GOAL);
    let ites::ites::manager::ActorLoss { loss, .. } = ites::ites::manager::actor_loss(
        &mut scratch,
        &mut actor,
        &mut critic,
        Some(&mut cost_critic),
        Some(&mut adj),
        Some(&mut cm),
        &s,
        &g,
        &ag,
        n,
        &[0, 1],
        ites::ites::manager::LossWeights { lambda, goal_loss_coeff: k_adj, beta_cost_model: beta },
    );
    let analytic = actor.online().grads().to_vec();

    let a0 = Net::of(actor.online());
    let q1 = Net::of(critic.q1());
    let qc1 = Net::of(cost_critic.q1());
    let anet = Net::of(adj.net());
    let cmn = Net::of(cm.net());
    let reference = |actor: &Net| -> f64 {
        let (mut lq, mut ladj, mut lqc, mut lcm) = (0.0, 0.0, 0.0, 0.0);
        for r in 0..n {
            let sr: Vec<f64> = s[r * OBS..(r + 1) * OBS].iter().map(|&v| v as f64).collect();
            let gr: Vec<f64> = g[r * GOAL..(r + 1) * GOAL].iter().map(|&v| v as f64).collect();
            let x: Vec<f64> = sr.iter().chain(gr.iter()).copied().collect();
            let u: Vec<f64> =
                actor.forward(&x).iter().enumerate().map(|(j, v)| sub[j] as f64 * v.tanh()).collect();
            let xq: Vec<f64> = x.iter().chain(u.iter()).copied().collect();
            lq += q1.forward(&xq)[0];
            lqc += qc1.forward(&xq)[0];
            let agr = [sr[0], sr[1]];
            let e1 = anet.forward(&agr);
            let e2 = anet.forward(&[agr[0] + u[0], agr[1] + u[1]]);
            let d = e1.iter().zip(&e2).map(|(a, b)| (a - b + 1e-6).powi(2)).sum::<f64>().sqrt();
            ladj += (d - 1.1).max(0.0);
            let xc = [u[0] + sr[0], u[1] + sr[1], sr[0], sr[1], sr[2], sr[3]];
            lcm += sigmoid64(cmn.forward(&xc)[0]);
        }
        let nf = n as f64;
        let l = lambda as f64;
        (-lq / nf + k_adj as f64 * ladj / nf + l * lqc / nf) / (1.0 + l) + beta as f64 * lcm / nf
    };
    assert!(
        (reference(&a0) - loss as f64).abs() < 1e-3 * (1.0 + loss.abs() as f64),
        "reference forward matches"
    );
    let idx: Vec<usize> = (0..analytic.len()).step_by(2).collect();
    check_params("manager actor loss", &analytic, &idx, |i, e| {
        let mut a = a0.clone();
        *a.param(i) += e;
        reference(&a)
    });
}
