//! The RL core allocates nothing after construction, and construction keeps exactly what
//! `memory_bytes` announces. Counts are per thread (see `support/counting_alloc.rs`).

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

use counting_alloc::{count, snapshot};
use ites::math::Rng;
use ites::nn::AdamConfig;
use ites::rl::td3::{add_clipped_noise, add_exploration_noise};
use ites::rl::{Actor, Reduce, ReplayRing, Td3, Td3Config, TwinCritic};

fn small_cfg() -> Td3Config {
    Td3Config {
        hidden: vec![24, 17],
        batch: 16,
        buffer_capacity: 300,
        policy_delay: 2,
        ..Td3Config::default()
    }
}

fn fill(td3: &mut Td3, rng: &mut Rng, n: usize) {
    let (o, k) = (td3.obs_dim(), td3.act_dim());
    let mut s = vec![0.0f32; o];
    let mut s2 = vec![0.0f32; o];
    let mut a = vec![0.0f32; k];
    for t in 0..n {
        s.iter_mut().for_each(|v| *v = rng.range_f32(-1.0, 1.0));
        s2.iter_mut().for_each(|v| *v = rng.range_f32(-1.0, 1.0));
        a.iter_mut().for_each(|v| *v = rng.range_f32(-1.0, 1.0));
        td3.store(&s, &a, rng.range_f32(-1.0, 0.0), &s2, t % 13 == 0).unwrap();
    }
}

#[test]
fn construction_keeps_exactly_memory_bytes() {
    let mut rng = Rng::stream(1, "rl_alloc.new");
    for (inp, hidden, acts, batch, slots) in [(7, vec![24, 17], 3, 16, 1), (40, vec![300, 300], 8, 128, 21)] {
        let before = snapshot().live;
        let actor = Actor::new(inp, &hidden, &vec![2.0; acts], AdamConfig::default(), batch, slots, &mut rng);
        let live = snapshot().live - before;
        assert_eq!(live as usize, Actor::memory_bytes(inp, &hidden, acts, batch, slots), "Actor {hidden:?}");
        drop(actor);

        let before = snapshot().live;
        let critic = TwinCritic::new(inp + acts, &hidden, AdamConfig::default(), batch, &mut rng);
        let live = snapshot().live - before;
        assert_eq!(
            live as usize,
            TwinCritic::memory_bytes(inp + acts, &hidden, batch),
            "TwinCritic {hidden:?}"
        );
        drop(critic);
    }
    for cfg in
        [small_cfg(), Td3Config { buffer_capacity: 1000, hidden: vec![300, 300], ..Td3Config::default() }]
    {
        let before = snapshot().live;
        let td3 = Td3::new(&cfg, 9, &[1.0, 0.5, 2.0], &mut rng).unwrap();
        let live = snapshot().live - before;
        assert_eq!(live as usize, Td3::memory_bytes(&cfg, 9, 3), "Td3 {cfg:?}");
        drop(td3);
    }
    // memory_bytes itself allocates nothing.
    let cfg = small_cfg();
    let (_, n) = count(|| {
        Td3::memory_bytes(&cfg, 9, 3)
            + Actor::memory_bytes(5, &cfg.hidden, 2, 8, 4)
            + TwinCritic::memory_bytes(7, &cfg.hidden, 8)
    });
    assert_eq!(n, 0);
}

#[test]
fn replay_sampling_allocates_nothing() {
    let mut rng = Rng::stream(2, "rl_alloc.replay");
    let mut ring = ReplayRing::new(5, 64);
    let rec = [0.5f32; 5];
    let mut idx = [0usize; 32];
    let mut dst = [0.0f32; 32 * 2];
    let (_, n) = count(|| {
        for i in 0..100 {
            ring.push(&rec);
            ring.push_with(|r| r[0] = i as f32);
            let b = ring.sample(&mut rng, 32, &mut idx);
            ring.gather(&idx[..b], 1..3, &mut dst[..b * 2]);
        }
    });
    assert_eq!(n, 0, "replay push/sample/gather allocated");
}

#[test]
fn td3_act_store_update_allocate_nothing() {
    let mut rng = Rng::stream(3, "rl_alloc.td3");
    let cfg = small_cfg();
    let mut td3 = Td3::new(&cfg, 9, &[1.0, 0.5, 2.0], &mut rng).unwrap();
    // An empty buffer, a buffer smaller than the batch, then a full ring.
    let obs = [0.1f32; 9];
    let mut a = [0.0f32; 3];
    let (_, n) = count(|| {
        td3.update(&mut rng);
        td3.act(&obs, true, &mut rng, &mut a).unwrap();
        td3.act(&obs, false, &mut rng, &mut a).unwrap();
        td3.random_action(&mut rng, &mut a).unwrap();
        td3.store(&obs, &a, -1.0, &obs, false).unwrap();
        td3.update(&mut rng);
    });
    assert_eq!(n, 0, "act / store / small update allocated");
    fill(&mut td3, &mut rng, 400);
    let (reports, n) = count(|| {
        let mut actor_steps = 0;
        for _ in 0..6 {
            let r = td3.update(&mut rng);
            actor_steps += r.actor_loss.is_some() as usize;
        }
        actor_steps
    });
    assert_eq!(n, 0, "TD3 update (critic + actor + targets) allocated");
    assert_eq!(reports, 3, "policy delay 2 over 6 updates");
    // Errors allocate nothing either.
    let (e, n) = count(|| td3.store(&obs[..3], &a, 0.0, &obs, false));
    assert!(e.is_err());
    assert_eq!(n, 0);
}

#[test]
fn actor_and_critic_paths_allocate_nothing() {
    let mut rng = Rng::stream(4, "rl_alloc.parts");
    let (o, k, b) = (6, 2, 8);
    let mut actor = Actor::new(o, &[16, 16], &[1.0, 3.0], AdamConfig::new(1e-3), b, 3, &mut rng);
    let mut critic = TwinCritic::new(o + k, &[16, 16], AdamConfig::new(1e-3).weight_decay(1e-4), b, &mut rng);
    let x: Vec<f32> = (0..b * (o + k)).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let s: Vec<f32> = (0..b * o).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let y: Vec<f32> = (0..b).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let mut out = vec![0.0f32; b];
    let mut dq = vec![0.0f32; b * (o + k)];
    let mut ds = vec![0.0f32; b * o];
    let da = vec![0.1f32; b * k];
    let mut a = [0.0f32; 2];
    let (_, n) = count(|| {
        for rows in [1, 5, b] {
            actor.act(&s[..o], &mut a);
            actor.forward(0, &s[..rows * o], rows);
            actor.input_mut(2, rows).copy_from_slice(&s[..rows * o]);
            actor.forward_staged(2, rows);
            actor.backward(2, &da[..rows * k], Some(&mut ds[..rows * o]));
            actor.backward_add(0, &da[..rows * k], &mut ds[..rows * o]);
            actor.step();
            actor.target_forward(&s[..rows * o], rows);
            let sm = actor.smoothed_target_action(0.2, 0.5, &mut rng);
            assert_eq!(sm.len(), rows * k);
            actor.soft_update(0.005);
            critic.target_value(&x[..rows * (o + k)], rows, Reduce::Max, &mut out[..rows]);
            critic.target_value(&x[..rows * (o + k)], rows, Reduce::Min, &mut out[..rows]);
            critic.step(&x[..rows * (o + k)], &y[..rows], rows);
            critic.q1_input_grad(&x[..rows * (o + k)], rows, &mut dq[..rows * (o + k)]);
            critic.soft_update(0.005);
        }
        let mut acts = [0.5f32; 8];
        add_clipped_noise(&mut acts, &[1.0, 2.0], 0.2, 0.5, &mut rng);
        add_exploration_noise(&mut acts, &[1.0, 2.0], 0.3, &mut rng);
    });
    assert_eq!(n, 0, "actor / critic hot paths allocated");
}
