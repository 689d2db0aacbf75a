//! The agent's face on a small synthetic task: every variant runs through every training
//! phase, allocation-free; replays are bit-identical; bad input is rejected with the agent
//! unchanged.

#[path = "support/counting_alloc.rs"]
mod counting_alloc;
#[path = "support/point_world.rs"]
mod point_world;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

use ites::ites::{Agent, Algo, Config, Error, Mode, Preset, Transition, UpdateReport};
use ites::math::Rng;
use point_world::PointWorld;

fn tiny(algo: Algo) -> Config {
    let mut c = Config::preset(Preset::Tiny, algo, PointWorld::task(30));
    c.schedule.exploration_steps = 90;
    c.schedule.eval_every_steps = 150;
    c
}

/// Runs `episodes` training episodes on the point world of seed `seed`, calling
/// `after_update` with each episode's report and final observation; returns a digest of
/// every action. Allocates nothing itself.
fn episodes(
    agent: &mut Agent,
    seed: u64,
    episodes: usize,
    mut after_update: impl FnMut(&mut Agent, UpdateReport, &[f32; 4]),
) -> u64 {
    let mut env = PointWorld::new(30);
    let mut rng = Rng::stream(seed, "test.env");
    let mut a = [0.0f32; 2];
    let mut h = 0xCBF2_9CE4_8422_2325u64;
    for _ in 0..episodes {
        env.reset(&mut rng);
        let obs = env.s;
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
        assert!(rep.ran, "an episode end trains");
        after_update(agent, rep, &env.s);
    }
    h
}

/// Runs `episodes` training episodes; returns the reports and a digest of every action.
fn run(agent: &mut Agent, seed: u64, n: usize) -> (Vec<UpdateReport>, u64) {
    let mut reps = Vec::with_capacity(n);
    let h = episodes(agent, seed, n, |_, rep, _| reps.push(rep));
    (reps, h)
}

#[test]
fn every_variant_passes_through_every_phase() {
    for algo in Algo::ALL {
        let cfg = tiny(algo);
        let sw = cfg.switches();
        let mut agent = Agent::new(&cfg, 7).unwrap();
        let (reps, _) = run(&mut agent, 7, 14);
        let any = |f: &dyn Fn(&UpdateReport) -> bool| reps.iter().any(f);
        let name = algo.name();
        if sw.world_model || sw.cost_model {
            assert!(reps[0].warm_up, "{name}: starts with the warm-up");
            assert!(any(&|r| r.pretrain_rounds > 0), "{name}: pretraining ran");
        }
        assert!(
            any(&|r| r.controller_iterations > 0 && r.controller_critic_loss.is_finite()),
            "{name}: controller"
        );
        assert_eq!(sw.hierarchical, any(&|r| r.manager_iterations > 0), "{name}: manager");
        assert_eq!(
            sw.world_model,
            any(&|r| r.world_model_trained && r.world_model_holdout_mse > 0.0),
            "{name}: wm"
        );
        assert_eq!(sw.cost_model, any(&|r| r.cost_model_iterations > 0), "{name}: cost model");
        assert_eq!(sw.adjacency, any(&|r| r.adjacency_trained), "{name}: adjacency");
        assert!(any(&|r| r.eval_due), "{name}: evaluation due");
        if sw.imagination {
            assert!(any(&|r| r.imagined_safety > 0.0 && r.imagined_safety < 1.0), "{name}: imagination ran");
        }
        for r in &reps {
            assert!(r.controller_actor_loss.is_finite() && r.manager_actor_loss.is_finite(), "{name}: {r:?}");
        }
    }
}

#[test]
fn same_seed_same_bits_other_seed_differs() {
    for algo in [Algo::Ites, Algo::Td3Lag, Algo::HracLag] {
        let cfg = tiny(algo);
        let mut a = Agent::new(&cfg, 11).unwrap();
        let mut b = Agent::new(&cfg, 11).unwrap();
        let mut c = Agent::new(&cfg, 12).unwrap();
        let (_, ha) = run(&mut a, 3, 12);
        let (_, hb) = run(&mut b, 3, 12);
        let (_, hc) = run(&mut c, 3, 12);
        assert_eq!(ha, hb, "{}: action streams", algo.name());
        assert_eq!(a.digest(), b.digest(), "{}: weights", algo.name());
        assert_ne!(ha, hc, "{}: another seed acts differently", algo.name());
        assert_ne!(a.digest(), c.digest(), "{}: another seed learns differently", algo.name());
    }
}

#[test]
fn act_step_update_allocate_nothing() {
    for algo in Algo::ALL {
        let cfg = tiny(algo);
        let mut agent = Agent::new(&cfg, 5).unwrap();
        let (_, n) = counting_alloc::count(|| run_no_alloc(&mut agent, 14));
        assert_eq!(n, 0, "{}: allocations in act/step/update", algo.name());
    }
}

#[test]
fn with_telemetry_on_act_step_update_allocate_nothing_and_give_the_same_bits() {
    for algo in Algo::ALL {
        let cfg = tiny(algo);
        let mut plain = Agent::new(&cfg, 5).unwrap();
        let mut agent = Agent::new(&cfg, 5).unwrap();
        agent.set_telemetry(true);
        let (_, n) = counting_alloc::count(|| run_no_alloc(&mut agent, 14));
        assert_eq!(n, 0, "{}: allocations in act/step/update with telemetry on", algo.name());
        run_no_alloc(&mut plain, 14);
        assert_eq!(agent.digest(), plain.digest(), "{}: telemetry changed the bits", algo.name());
        let t = agent.telemetry();
        assert_eq!(t.step.total_steps, agent.total_steps());
        assert!(t.step.done && t.update.report.ran && t.update.max_units == u64::MAX);
    }
}

/// [`episodes`] of seed 1 with a safety query after each update, keeping no reports (the
/// report vector would allocate in the test, not the agent).
fn run_no_alloc(agent: &mut Agent, n: usize) {
    episodes(agent, 1, n, |agent, _, obs| {
        let p = agent.safety(obs, &[0.1, 0.0]);
        assert!(p.is_ok() || !agent.config().switches().cost_model);
    });
}

#[test]
fn bad_input_is_an_error_and_leaves_the_agent_unchanged() {
    let cfg = tiny(Algo::Ites);
    let mut a = Agent::new(&cfg, 9).unwrap();
    let mut b = Agent::new(&cfg, 9).unwrap();
    run(&mut a, 2, 6);
    run(&mut b, 2, 6);
    let obs = [0.1f32, 0.2, 0.0, 0.0];
    let g = [1.0f32, 0.0];
    let mut act = [0.0f32; 2];
    // act before begin_episode, step before act
    assert!(matches!(a.act(&obs, &obs[..2], &g, &mut act), Err(Error::State(_))));
    let tr =
        Transition { reward: 0.0, cost: 0.0, next_obs: &obs, next_achieved_goal: &obs[..2], done: false };
    assert!(matches!(a.step(&tr), Err(Error::State(_))));
    // wrong lengths and NaN in begin_episode
    assert!(matches!(a.begin_episode(&obs[..3], &obs[..2], &g, Mode::Train), Err(Error::WrongLength { .. })));
    let nan_obs = [0.1f32, f32::NAN, 0.0, 0.0];
    assert!(matches!(
        a.begin_episode(&nan_obs, &obs[..2], &g, Mode::Train),
        Err(Error::NonFinite { what: "obs", index: Some(1) })
    ));
    assert!(matches!(
        a.begin_episode(&obs, &obs[..2], &[1.0, f32::INFINITY], Mode::Train),
        Err(Error::NonFinite { .. })
    ));
    // now a valid episode start on both, then bad act / step calls on `a` only
    a.begin_episode(&obs, &obs[..2], &g, Mode::Train).unwrap();
    b.begin_episode(&obs, &obs[..2], &g, Mode::Train).unwrap();
    assert!(matches!(a.act(&nan_obs, &obs[..2], &g, &mut act), Err(Error::NonFinite { .. })));
    assert!(matches!(a.act(&obs, &obs[..2], &g, &mut act[..1]), Err(Error::WrongLength { .. })));
    // A single huge finite observation (1e38 in act, 1e20 in step) would overflow the
    // networks into NaN for good: refused, naming the value, beyond `input_limit`.
    let huge_obs = [0.1f32, 0.2, 1e38, 0.0];
    assert!(matches!(
        a.act(&huge_obs, &obs[..2], &g, &mut act),
        Err(Error::OutOfRange { what: "obs", index: Some(2), .. })
    ));
    let mut act_b = [0.0f32; 2];
    a.act(&obs, &obs[..2], &g, &mut act).unwrap();
    b.act(&obs, &obs[..2], &g, &mut act_b).unwrap();
    assert_eq!(act.map(f32::to_bits), act_b.map(f32::to_bits));
    // A second act before the step would draw new noise: refused, the action untouched.
    let mut again = [7.0f32; 2];
    assert!(matches!(a.act(&obs, &obs[..2], &g, &mut again), Err(Error::State(_))));
    assert_eq!(again, [7.0; 2]);
    let s2 = [0.2f32, 0.2, 0.1, 0.0];
    for bad in [
        Transition { reward: f32::NAN, cost: 0.0, next_obs: &s2, next_achieved_goal: &s2[..2], done: false },
        Transition {
            reward: 0.0,
            cost: f32::INFINITY,
            next_obs: &s2,
            next_achieved_goal: &s2[..2],
            done: false,
        },
        Transition { reward: 0.0, cost: 0.0, next_obs: &s2[..3], next_achieved_goal: &s2[..2], done: false },
        Transition { reward: 0.0, cost: 0.0, next_obs: &nan_obs, next_achieved_goal: &s2[..2], done: false },
        Transition { reward: 0.0, cost: -1.0, next_obs: &s2, next_achieved_goal: &s2[..2], done: false },
        Transition { reward: 1e7, cost: 0.0, next_obs: &s2, next_achieved_goal: &s2[..2], done: false },
    ] {
        assert!(a.step(&bad).is_err());
    }
    let huge_s2 = [0.2f32, 0.2, 1e20, 0.0];
    let huge =
        Transition { reward: 0.0, cost: 0.0, next_obs: &huge_s2, next_achieved_goal: &s2[..2], done: false };
    match a.step(&huge) {
        Err(e @ Error::OutOfRange { what: "next_obs", index: Some(2), .. }) => {
            assert!(e.to_string().contains("input_limit"), "{e}")
        }
        other => panic!("expected an out-of-range error, got {other:?}"),
    }
    let good = Transition { reward: 0.5, cost: 0.0, next_obs: &s2, next_achieved_goal: &s2[..2], done: true };
    a.step(&good).unwrap();
    b.step(&good).unwrap();
    // safety: NaN is an error, never a silent "safe"; valid input gives a probability
    assert!(matches!(a.safety(&nan_obs, &[0.0, 0.0]), Err(Error::NonFinite { .. })));
    assert!(matches!(a.safety(&obs, &[f32::NAN, 0.0]), Err(Error::NonFinite { .. })));
    assert!(matches!(a.safety(&obs, &[0.0]), Err(Error::WrongLength { .. })));
    let p = a.safety(&obs, &[0.1, 0.0]).unwrap();
    assert!((0.0..=1.0).contains(&p));
    a.update().unwrap();
    b.update().unwrap();
    assert_eq!(a.digest(), b.digest(), "failed calls changed nothing");
    let (_, ha) = run(&mut a, 4, 3);
    let (_, hb) = run(&mut b, 4, 3);
    assert_eq!(ha, hb, "and later behaviour is the same");
}

#[test]
fn invalid_configuration_names_the_field() {
    let mut cfg = tiny(Algo::Ites);
    cfg.controller.td3.tau = 2.0;
    match Agent::new(&cfg, 1) {
        Err(Error::Config { field, .. }) => assert_eq!(field, "controller.td3.tau"),
        other => panic!("expected a config error, got {:?}", other.err()),
    }
}

/// A frozen digest of the weights and the action stream after a short run through every
/// phase (warm-up, pretraining, world-model refits, cost model, manager, adjacency). The
/// test suite runs this test in the dev profile and again in an optimised build: both must
/// give these bits.
#[test]
fn agent_digest_golden() {
    let cfg = tiny(Algo::Ites);
    let mut agent = Agent::new(&cfg, 2026).unwrap();
    let (reps, actions) = run(&mut agent, 5, 14);
    assert!(reps.iter().any(|r| r.adjacency_trained) && reps.iter().any(|r| r.world_model_trained));
    eprintln!("agent digest {:#018x}, actions {:#018x}", agent.digest(), actions);
    assert_eq!((agent.digest(), actions), (AGENT_GOLDEN, ACTIONS_GOLDEN));
}

const AGENT_GOLDEN: u64 = 0xa114_13ea_1e88_18cb;
const ACTIONS_GOLDEN: u64 = 0x58a8_772f_b892_5315;

/// An episode longer than `task.episode_len` is refused at the step past it, and a raised
/// `input_limit` lets larger values through.
#[test]
fn episode_length_and_input_limit_are_enforced() {
    let mut cfg = tiny(Algo::Hrac);
    cfg.task.episode_len = 5;
    let mut agent = Agent::new(&cfg, 1).unwrap();
    let (s, g) = ([0.1f32, 0.2, 0.0, 0.0], [1.0f32, 0.0]);
    let mut a = [0.0f32; 2];
    agent.begin_episode(&s, &s[..2], &g, Mode::Train).unwrap();
    // Mid-episode, an update does nothing and says so.
    assert!(!agent.update().unwrap().ran);
    let tr = Transition { reward: 0.0, cost: 0.0, next_obs: &s, next_achieved_goal: &s[..2], done: false };
    for _ in 0..5 {
        agent.act(&s, &s[..2], &g, &mut a).unwrap();
        agent.step(&tr).unwrap();
    }
    assert!(matches!(agent.act(&s, &s[..2], &g, &mut a), Err(Error::State(_))));

    let big = [0.1f32, 0.2, 5e6, 0.0];
    let mut agent = Agent::new(&tiny(Algo::Hrac), 1).unwrap();
    assert!(matches!(agent.begin_episode(&big, &s[..2], &g, Mode::Train), Err(Error::OutOfRange { .. })));
    let mut cfg = tiny(Algo::Hrac);
    cfg.set("input_limit", "1e7").unwrap();
    let mut agent = Agent::new(&cfg, 1).unwrap();
    agent.begin_episode(&big, &s[..2], &g, Mode::Train).unwrap();
    assert!(cfg.clone().set("input_limit", "0").is_err());
}

/// The episode-end update worked through in slices of 1–13 units, with evaluation acts on
/// the partly trained agent between slices, gives the bits of whole updates: the same
/// training actions and the same final digest. A training episode cannot begin while an
/// update is unfinished, and the units reported add up.
#[test]
fn sliced_updates_equal_whole_updates() {
    let cfg = tiny(Algo::Ites);
    let mut whole = Agent::new(&cfg, 31).unwrap();
    let (_, whole_actions) = run(&mut whole, 31, 14);

    let mut sliced = Agent::new(&cfg, 31).unwrap();
    let mut env = PointWorld::new(30);
    let mut rng = Rng::stream(31, "test.env");
    let mut cut = Rng::stream(5, "test.slices");
    let mut a = [0.0f32; 2];
    let mut h = 0xCBF2_9CE4_8422_2325u64;
    let (mut slices, mut refused) = (0usize, 0usize);
    for _ in 0..14 {
        env.reset(&mut rng);
        let obs = env.s;
        sliced.begin_episode(&obs, &obs[..2], &env.g, Mode::Train).unwrap();
        loop {
            let obs = env.s;
            sliced.act(&obs, &obs[..2], &env.g, &mut a).unwrap();
            for v in a {
                h = (h ^ v.to_bits() as u64).wrapping_mul(0x0000_0100_0000_01B3);
            }
            let (r, c, done) = env.step(&a);
            let s2 = env.s;
            sliced
                .step(&Transition { reward: r, cost: c, next_obs: &s2, next_achieved_goal: &s2[..2], done })
                .unwrap();
            if done {
                break;
            }
        }
        assert!(matches!(sliced.update_slice(0), Err(Error::InvalidArgument { what: "max_units", .. })));
        let mut last_left = u64::MAX;
        loop {
            let k = 1 + cut.index(13) as u64;
            let rep = sliced.update_slice(k).unwrap();
            assert!(rep.ran && rep.units <= k);
            slices += 1;
            if rep.finished {
                assert_eq!(rep.units_left, 0);
                break;
            }
            assert_eq!(rep.units, k, "an unfinished slice uses its whole budget");
            assert!(rep.units_left > 0 && rep.units_left <= last_left.saturating_add(k));
            last_left = rep.units_left;
            // The host keeps acting (evaluation) while the update is unfinished; a training
            // episode has to wait.
            let digest = sliced.digest();
            let o = env.s;
            assert!(matches!(sliced.begin_episode(&o, &o[..2], &env.g, Mode::Train), Err(Error::State(_))));
            assert_eq!(sliced.digest(), digest);
            refused += 1;
            sliced.begin_episode(&o, &o[..2], &env.g, Mode::Eval).unwrap();
            sliced.act(&o, &o[..2], &env.g, &mut a).unwrap();
            assert!(a.iter().all(|v| v.is_finite()));
        }
    }
    assert!(slices > 100 && refused > 50, "{slices} slices, {refused} refusals: the test must slice");
    assert_eq!(h, whole_actions, "training actions");
    assert_eq!(sliced.digest(), whole.digest(), "final state");
}

/// Scalar inputs are named without an index in their errors (`reward`, not `reward[0]`).
#[test]
fn scalar_inputs_are_named_without_an_index() {
    let mut a = Agent::new(&tiny(Algo::Ites), 3).unwrap();
    let (obs, g) = ([0.0f32; 4], [1.0f32, 0.0]);
    let mut act = [0.0f32; 2];
    a.begin_episode(&obs, &obs[..2], &g, Mode::Train).unwrap();
    a.act(&obs, &obs[..2], &g, &mut act).unwrap();
    let step = |reward: f32, cost: f32| Transition {
        reward,
        cost,
        next_obs: &obs,
        next_achieved_goal: &obs[..2],
        done: false,
    };
    let e = a.step(&step(f32::NAN, 0.0)).unwrap_err();
    assert_eq!(e, Error::NonFinite { what: "reward", index: None });
    assert_eq!(e.to_string(), "reward is not finite");
    let e = a.step(&step(0.0, -1.0)).unwrap_err();
    assert!(matches!(e, Error::OutOfRange { what: "cost", index: None, .. }), "{e:?}");
    assert!(e.to_string().starts_with("cost = -1e0 is outside"), "{e}");
    a.step(&step(0.0, 0.0)).unwrap();
}
