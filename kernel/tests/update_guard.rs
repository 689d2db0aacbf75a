//! The update guard: an update that makes a loss or a weight non-finite is rolled back and
//! reported (`Error::Diverged`), the agent is as it was before that update and keeps acting
//! with finite outputs; the guard's buffer is sized exactly from the configuration.

#[path = "support/point_world.rs"]
mod point_world;

use ites::ites::checkpoint;
use ites::ites::{Agent, Algo, Config, Error, Mode, Preset, Task, Transition};
use ites::math::Rng;
use point_world::PointWorld;

fn tiny(algo: Algo) -> Config {
    let mut c = Config::preset(Preset::Tiny, algo, PointWorld::task(30));
    c.schedule.exploration_steps = 90;
    c.schedule.eval_every_steps = 150;
    c
}

/// One training episode; at step `poison` (if any) the host passes a garbage observation with
/// `obs[2] = big` (as the transition's next observation, then to the next `act`).
fn episode(agent: &mut Agent, env: &mut PointWorld, rng: &mut Rng, poison: Option<(usize, f32)>) {
    env.reset(rng);
    let o = env.s;
    agent.begin_episode(&o, &o[..2], &env.g, Mode::Train).unwrap();
    let mut a = [0.0f32; 2];
    let bad = |t: usize, mut s: [f32; 4]| {
        if let Some((at, big)) = poison
            && t == at
        {
            s[2] = big;
        }
        s
    };
    for t in 0usize.. {
        let o = bad(t.wrapping_sub(1), env.s);
        agent.act(&o, &o[..2], &env.g, &mut a).unwrap();
        assert!(a.iter().all(|v| v.is_finite()), "an action left the agent non-finite");
        let (r, c, done) = env.step(&a);
        let s2 = bad(t, env.s);
        agent
            .step(&Transition { reward: r, cost: c, next_obs: &s2, next_achieved_goal: &s2[..2], done })
            .unwrap();
        if done {
            return;
        }
    }
}

#[test]
fn a_diverging_update_is_rolled_back_and_the_agent_keeps_working() {
    for algo in [Algo::Ites, Algo::Hrac, Algo::Td3Lag] {
        let name = algo.name();
        let mut cfg = tiny(algo);
        // Let the huge value in (by default it is refused at the boundary: see below).
        cfg.input_limit = 1e29;
        let mut agent = Agent::new(&cfg, 4).unwrap();
        let (mut env, mut rng) = (PointWorld::new(30), Rng::stream(1, "env"));
        // Learn for a while with honest inputs.
        for _ in 0..8 {
            episode(&mut agent, &mut env, &mut rng, None);
            agent.update().unwrap();
        }
        // Then poison the buffers with one transition of 5e28 (the hardening issue's
        // finding used 1e20 for a velocity; larger values overflow sooner).
        let mut diverged = 0;
        for k in 0..12 {
            let poison = (k == 0).then_some((5, 5e28));
            episode(&mut agent, &mut env, &mut rng, poison);
            let before = agent.save_checkpoint(&[]).unwrap();
            let policy_before = agent.save_policy().unwrap();
            match agent.update() {
                Ok(rep) => {
                    assert!(
                        rep.controller_critic_loss.is_finite() && rep.manager_critic_loss.is_finite(),
                        "{name}: {rep:?}"
                    );
                }
                Err(Error::Diverged { what }) => {
                    diverged += 1;
                    assert!(!what.is_empty());
                    assert_learned_state_unchanged(name, &before, &agent.save_checkpoint(&[]).unwrap());
                    assert!(agent.save_policy().unwrap() == policy_before, "{name}: the policy is as before");
                }
                Err(e) => panic!("{name}: unexpected {e}"),
            }
            // Evaluation acts stay finite whatever happened.
            env.reset(&mut rng);
            let o = env.s;
            agent.begin_episode(&o, &o[..2], &env.g, Mode::Eval).unwrap();
            let mut a = [0.0f32; 2];
            agent.act(&o, &o[..2], &env.g, &mut a).unwrap();
            assert!(a.iter().all(|v| v.is_finite()));
        }
        assert!(diverged > 0, "{name}: a garbage observation of 5e28 made an update diverge");
    }
}

/// After a rolled-back update the checkpoint is the one taken before it, but for the
/// update-due flag (cleared: the update was consumed) and the episode's cost-model pairs (the
/// data is stored, as after any update; the cost model's network is compared through the
/// policy).
fn assert_learned_state_unchanged(name: &str, before: &[u8], after: &[u8]) {
    let (b, a) = (checkpoint::parse(before).unwrap(), checkpoint::parse(after).unwrap());
    for tag in b.tags() {
        let (x, y) = (b.section(tag).unwrap(), a.section(tag).unwrap());
        match &tag {
            b"COST" => {}
            b"AGNT" => {
                assert_eq!(x.len(), y.len());
                let diff: Vec<usize> = (0..x.len()).filter(|&i| x[i] != y[i]).collect();
                assert_eq!(diff.len(), 1, "{name}: AGNT differs only in the update-due flag, at {diff:?}");
                assert_eq!((x[diff[0]], y[diff[0]]), (1, 0));
            }
            _ => assert!(x == y, "{name}: section {} changed", checkpoint::tag_name(&tag)),
        }
    }
}

#[test]
fn the_default_input_limit_refuses_the_huge_value_first() {
    let cfg = tiny(Algo::Ites);
    let mut agent = Agent::new(&cfg, 4).unwrap();
    let mut env = PointWorld::new(30);
    env.reset(&mut Rng::stream(1, "env"));
    let o = env.s;
    agent.begin_episode(&o, &o[..2], &env.g, Mode::Train).unwrap();
    let mut a = [0.0f32; 2];
    agent.act(&o, &o[..2], &env.g, &mut a).unwrap();
    let mut s2 = o;
    s2[2] = 1e20;
    let r = agent.step(&Transition {
        reward: 0.0,
        cost: 0.0,
        next_obs: &s2,
        next_achieved_goal: &s2[..2],
        done: false,
    });
    assert!(matches!(r, Err(Error::OutOfRange { what: "next_obs", index: Some(2), .. })), "{r:?}");
}

#[test]
fn the_guard_buffer_is_sized_exactly_from_the_configuration() {
    let mut tasks = vec![Task::antmaze(25.0), PointWorld::task(30)];
    for &name in ites::sim::registry::names() {
        let env = ites::sim::registry::make(name).unwrap();
        tasks.push(ites::train::task_from_spec(env.spec()));
    }
    for task in &tasks {
        for preset in Preset::ALL {
            for algo in Algo::ALL {
                let cfg = Config::preset(preset, algo, task.clone());
                if cfg.validate().is_err() || cfg.memory_bytes() > 400 << 20 {
                    continue;
                }
                let agent = Agent::new(&cfg, 1).unwrap();
                assert_eq!(
                    agent.guard_bytes_counted(),
                    Agent::guard_bytes(&cfg),
                    "{} {} obs {}",
                    preset.name(),
                    algo.name(),
                    task.obs_dim
                );
            }
        }
    }
}
