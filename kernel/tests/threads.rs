//! The training update on 1, 2, 3 and 4 threads gives the same bits: actions, weights,
//! reports, through every training phase (warm-up, pretraining, world-model refits, the
//! controller with imagination, the cost model, the manager, the adjacency network).
//!
//! The networks are wider than the `tiny` preset's so that the kernels do split their work
//! (a product of fewer than 2¹⁸ multiply-adds runs on one thread): each run checks that the
//! pool handed out jobs.

#[path = "support/point_world.rs"]
mod point_world;

use ites::ites::{Agent, Algo, Config, Mode, Preset, Transition};
use ites::math::Rng;
use point_world::PointWorld;

fn wide(algo: Algo, threads: usize) -> Config {
    let mut c = Config::preset(Preset::Tiny, algo, PointWorld::task(30));
    c.schedule.exploration_steps = 90;
    c.schedule.eval_every_steps = 150;
    c.manager.td3.hidden = vec![96, 96];
    c.manager.td3.batch = 64;
    c.controller.td3.hidden = vec![96, 96];
    c.controller.td3.batch = 64;
    c.cost_model.hidden = vec![96, 96];
    c.cost_model.batch = 64;
    c.world_model.hidden = vec![96; c.world_model.hidden.len()];
    c.world_model.batch = 128;
    c.threads = threads;
    c
}

/// What a run is compared on: per episode the action digest, the agent digest and the
/// report's losses (as bits).
fn run(agent: &mut Agent, episodes: usize, switch_to: Option<(usize, usize)>) -> Vec<(u64, u64, [u32; 6])> {
    let mut env = PointWorld::new(30);
    let mut rng = Rng::stream(7, "threads.env");
    let mut a = [0.0f32; 2];
    let mut out = Vec::new();
    for ep in 0..episodes {
        if let Some((at, t)) = switch_to
            && ep == at
        {
            agent.set_threads(t).unwrap();
        }
        env.reset(&mut rng);
        let obs = env.s;
        let mut h = 0xCBF2_9CE4_8422_2325u64;
        agent.begin_episode(&obs, &obs[..2], &env.g, Mode::Train).unwrap();
        loop {
            let obs = env.s;
            agent.act(&obs, &obs[..2], &env.g, &mut a).unwrap();
            for v in a {
                h = (h ^ v.to_bits() as u64).wrapping_mul(0x0000_0100_0000_01B3);
            }
            let (r, c, done) = env.step(&a);
            let s2 = env.s;
            agent
                .step(&Transition { reward: r, cost: c, next_obs: &s2, next_achieved_goal: &s2[..2], done })
                .unwrap();
            if done {
                break;
            }
        }
        let rep = agent.update().unwrap();
        let losses = [
            rep.controller_critic_loss,
            rep.controller_actor_loss,
            rep.cost_model_loss,
            rep.world_model_holdout_mse,
            rep.manager_critic_loss,
            rep.adjacency_loss,
        ]
        .map(f32::to_bits);
        out.push((h, agent.digest(), losses));
    }
    out
}

fn same_bits_for_every_thread_count(algo: Algo) {
    let mut base = Agent::new(&wide(algo, 1), 11).unwrap();
    let want = run(&mut base, 14, None);
    assert_eq!(base.parallel_jobs(), 0);
    for threads in [2, 3, 4] {
        let mut agent = Agent::new(&wide(algo, threads), 11).unwrap();
        assert_eq!(agent.threads(), threads);
        let got = run(&mut agent, 14, None);
        assert!(
            agent.parallel_jobs() > 100,
            "{}: {threads} threads split only {} jobs",
            algo.name(),
            agent.parallel_jobs()
        );
        for (ep, (w, g)) in want.iter().zip(&got).enumerate() {
            assert_eq!(w, g, "{}: {threads} threads differ from one at episode {ep}", algo.name());
        }
    }
}

#[test]
fn ites_same_bits_on_1_2_3_4_threads() {
    same_bits_for_every_thread_count(Algo::Ites);
}

#[test]
fn hrac_lag_same_bits_on_1_2_3_4_threads() {
    same_bits_for_every_thread_count(Algo::HracLag);
}

#[test]
fn threads_can_change_on_a_live_agent() {
    let mut a = Agent::new(&wide(Algo::Ites, 1), 3).unwrap();
    let mut b = Agent::new(&wide(Algo::Ites, 1), 3).unwrap();
    let ra = run(&mut a, 10, None);
    let rb = run(&mut b, 10, Some((4, 3)));
    assert_eq!(b.threads(), 3);
    assert!(b.parallel_jobs() > 0);
    assert_eq!(ra, rb);
    // A bad count is refused and changes nothing.
    assert!(b.set_threads(0).is_err());
    assert!(b.set_threads(65).is_err());
    assert_eq!(b.threads(), 3);
    let mut c = wide(Algo::Ites, 0);
    assert!(Agent::new(&c, 1).is_err_and(|e| e.to_string().contains("threads")));
    c.threads = 2;
    // The configuration's text (and hash) does not carry the thread count.
    assert_eq!(c.to_text(), wide(Algo::Ites, 1).to_text());
}

fn values(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.range_f32(-1.0, 1.0)).collect()
}

/// A network's and an ensemble's passes at sizes that split every way (rows, members,
/// column ranges, side-by-side gradients, elementwise ranges) give the one-thread bits.
#[test]
fn network_passes_same_bits_on_1_2_3_4_threads() {
    use ites::math::pool::Pool;
    use ites::nn::{Activation, Ensemble, Mlp, MlpSpec, OutAct};
    let run = |threads: usize| -> Vec<u32> {
        let pool = Pool::new(threads).unwrap();
        pool.enter(|| {
            let mut rng = Rng::stream(3, "threads.nets");
            let mut out = Vec::new();
            let spec = MlpSpec::new(40, &[200, 200], 8)
                .hidden_act(Activation::Swish)
                .out_act(OutAct::ScaledTanh(vec![2.0; 8]));
            let mut mlp = Mlp::new(&spec, 256, 1, &mut rng);
            let (n, x) = (256, values(&mut rng, 256 * 40));
            let y = mlp.forward(0, &x, n).to_vec();
            let dy = values(&mut rng, n * 8);
            let mut dx = vec![0.0; n * 40];
            mlp.backward(0, &dy, Some(&mut dx), true);
            let mut dx2 = vec![0.0; n * 40];
            mlp.backward(0, &dy, Some(&mut dx2), false);
            out.extend(y.iter().chain(&dx).chain(&dx2).chain(mlp.grads()).map(|v| v.to_bits()));
            let espec = MlpSpec::new(38, &[200, 200, 200], 60).hidden_act(Activation::Swish);
            let mut ens = Ensemble::new(&espec, 7, 300, 2, &mut rng);
            let route: Vec<u8> = (0..300).map(|i| ((i * 7919) % 5) as u8).collect();
            let (x, dy) = (values(&mut rng, 300 * 38), values(&mut rng, 300 * 60));
            let mut y = vec![0.0; 300 * 60];
            ens.forward_routed(1, &x, &route, 300, &mut y);
            let mut dx = vec![0.0; 300 * 38];
            ens.backward_routed(1, &dy, Some(&mut dx), true);
            let y1 = ens.forward_member(3, 0, &x[..256 * 38], 256).to_vec();
            ens.backward_member_set_grads(0, &dy[..256 * 60]);
            out.extend(y.iter().chain(&dx).chain(&y1).chain(ens.grads()).map(|v| v.to_bits()));
            assert!(threads == 1 || pool.jobs() > 10, "{threads} threads: {} jobs", pool.jobs());
            out
        })
    };
    let one = run(1);
    for t in [2, 3, 4] {
        assert!(one == run(t), "{t} threads differ from one");
    }
}
