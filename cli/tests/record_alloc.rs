//! Recording stays off the step path: with a recorder attached, `begin_episode`, `act`,
//! `step` and `update` and the recorder's encoding of each allocate nothing (the recorder
//! writes at episode ends); a recording written in memory replays identically, and a failing
//! writer is an error of the recorder, never of the agent.

#[path = "../../kernel/tests/support/counting_alloc.rs"]
mod counting_alloc;
#[path = "../../kernel/tests/support/point_world.rs"]
mod point_world;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

use std::io::{Cursor, Seek, SeekFrom, Write};

use ites::ites::{Agent, Algo, Config, Mode, Preset, Transition};
use ites::math::Rng;
use ites_record::Recorder;
use point_world::PointWorld;

fn cfg(algo: Algo) -> Config {
    let mut c = Config::preset(Preset::Tiny, algo, PointWorld::task(30));
    c.schedule.exploration_steps = 90;
    c.schedule.eval_every_steps = 150;
    c
}

/// Runs `n` training episodes and one evaluation episode, recorded; returns the allocations
/// made by the agent's calls and the recorder's per-call encoding.
fn run<W: Write + Seek>(agent: &mut Agent, rec: &mut Recorder<W>, n: usize) -> u64 {
    let mut env = PointWorld::new(30);
    let mut rng = Rng::stream(1, "test.env");
    let mut a = [0.0f32; 2];
    let mut allocs = 0;
    for e in 0..=n {
        let mode = if e == n { Mode::Eval } else { Mode::Train };
        env.reset(&mut rng);
        let obs = env.s;
        allocs += counting_alloc::count(|| {
            agent.begin_episode(&obs, &obs[..2], &env.g, mode).unwrap();
            rec.record_begin(agent);
        })
        .1;
        loop {
            let obs = env.s;
            let (done, n) = counting_alloc::count(|| {
                agent.act(&obs, &obs[..2], &env.g, &mut a).unwrap();
                let (r, c, done) = env.step(&a);
                let s2 = env.s;
                let tr = Transition { reward: r, cost: c, next_obs: &s2, next_achieved_goal: &s2[..2], done };
                agent.step(&tr).unwrap();
                rec.record_step(agent);
                done
            });
            allocs += n;
            if done {
                break;
            }
        }
        if mode == Mode::Train {
            allocs += counting_alloc::count(|| {
                agent.update().unwrap();
                rec.record_update(agent);
            })
            .1;
        }
        rec.end_episode(agent, false).unwrap();
    }
    allocs
}

#[test]
fn recording_allocates_nothing_on_the_step_path_and_replays() {
    for algo in [Algo::Ites, Algo::Td3Lag] {
        let c = cfg(algo);
        let mut agent = Agent::new(&c, 3).unwrap();
        let mut rec = Recorder::new(Cursor::new(Vec::new()), &mut agent, "PointWorld", "test").unwrap();
        let allocs = run(&mut agent, &mut rec, 12);
        assert_eq!(allocs, 0, "{}: allocations on the step path", algo.name());
        let bytes = rec.finish().unwrap().into_inner();
        let r = ites_record::replay(&ites_record::read(&bytes).unwrap()).unwrap();
        assert_eq!(r.difference, None, "{}", algo.name());
        assert_eq!((r.steps, r.updates, r.episodes), (13 * 30, 12, 13));
        assert_eq!(r.final_digest, agent.digest());
        assert_eq!(r.truncated, None);
    }
}

/// A writer that fails once `limit` bytes are written (a full disk).
struct Full {
    inner: Cursor<Vec<u8>>,
    limit: u64,
}

impl Write for Full {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        if self.inner.position() + b.len() as u64 > self.limit {
            return Err(std::io::Error::other("disk full"));
        }
        self.inner.write(b)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for Full {
    fn seek(&mut self, p: SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(p)
    }
}

#[test]
fn a_failing_writer_is_the_recorders_error_not_the_agents() {
    let c = cfg(Algo::Ites);
    let mut agent = Agent::new(&c, 3).unwrap();
    let mut plain = Agent::new(&c, 3).unwrap();
    // Room for the header, metadata and channels (about 9 KB), not for four episodes.
    let w = Full { inner: Cursor::new(Vec::new()), limit: 14_000 };
    let mut rec = Recorder::new(w, &mut agent, "PointWorld", "test").unwrap();
    let mut env = PointWorld::new(30);
    let mut rng = Rng::stream(1, "test.env");
    let mut a = [0.0f32; 2];
    let mut failed = false;
    for _ in 0..4 {
        env.reset(&mut rng);
        let obs = env.s;
        agent.begin_episode(&obs, &obs[..2], &env.g, Mode::Train).unwrap();
        rec.record_begin(&agent);
        loop {
            let obs = env.s;
            agent.act(&obs, &obs[..2], &env.g, &mut a).unwrap();
            let (r, c, done) = env.step(&a);
            let s2 = env.s;
            agent
                .step(&Transition { reward: r, cost: c, next_obs: &s2, next_achieved_goal: &s2[..2], done })
                .unwrap();
            rec.record_step(&agent);
            if done {
                break;
            }
        }
        agent.update().unwrap();
        rec.record_update(&agent);
        failed |= rec.end_episode(&agent, false).is_err();
    }
    assert!(failed && rec.error().is_some_and(|e| e.contains("disk full")), "{:?}", rec.error());
    // The agent ran on as if nothing was recorded.
    let mut env = PointWorld::new(30);
    let mut rng = Rng::stream(1, "test.env");
    for _ in 0..4 {
        env.reset(&mut rng);
        let obs = env.s;
        plain.begin_episode(&obs, &obs[..2], &env.g, Mode::Train).unwrap();
        loop {
            let obs = env.s;
            plain.act(&obs, &obs[..2], &env.g, &mut a).unwrap();
            let (r, c, done) = env.step(&a);
            let s2 = env.s;
            plain
                .step(&Transition { reward: r, cost: c, next_obs: &s2, next_achieved_goal: &s2[..2], done })
                .unwrap();
            if done {
                break;
            }
        }
        plain.update().unwrap();
    }
    assert_eq!(agent.digest(), plain.digest());
    assert!(rec.finish().is_err());
}
