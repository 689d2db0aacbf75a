//! Benchmarks of the ITES agent's hot paths (targets in docs/benchmarks.md), antmaze preset sizes (state
//! 30, goal 2, action 8), single thread.
//!
//! Lives in the library so any small program (`ites bench`, a scratch binary) can run it.
//! Timing only: nothing here is used by the agent itself. The networks are the preset's, the
//! buffers hold random data (the cost of an update does not depend on what the data mean).
//!
//! Parts timed (each: the median and the best of several repeats of a timed loop):
//!
//! - **act**: one manager proposal plus one controller action, batch 1 (no exploration
//!   noise), and `Agent::act` in an evaluation episode (the controller alone; the manager
//!   proposes only at subgoal boundaries);
//! - **critic**: one controller critic iteration at batch 128 (target actor, twin target
//!   critics, twin critics forward/backward, Adam);
//! - **actor (H = 10)**: one controller actor iteration with imagination at H = 10, the code
//!   path of `Controller::train` with the horizon fixed (actor forward, Q1 input gradient,
//!   the imagined rollout through the drawn elite of each row — not all members — from that
//!   same first actor call, the cost model, one backward pass through all of it, Adam, the
//!   Polyak updates); measured as (critic + actor iteration) − critic. The table also shows
//!   the imagined rollout alone, with its own first actor call and backward pass;
//! - **cost model**: one cost-model training step (batch 128, BCE, Adam);
//! - **world-model minibatch**: 8 members × 256 rows, forward, Gaussian NLL, backward, Adam
//!   ([`super::world_model::bench_minibatch`]);
//! - **manager**: one manager iteration at batch 128 (critic, cost critic, actor loss with the
//!   adjacency and cost-model terms, Adam, Polyak);
//! - **update mix** per environment step: critic + actor(H = 10) + cost model + 0.1 × manager
//!   (the manager trains once every `train_freq = 10` steps).

use super::adjacency::Adjacency;
use super::agent::{Agent, Mode, PartSizes};
use super::config::{Algo, Config, Preset, Task, WmSchedule};
use super::controller::{Controller, Horizon, Step};
use super::cost_model::CostModel;
use super::manager::{Manager, Segment};
use super::world_model::{WorldModel, bench_minibatch};
use crate::math::Rng;
use std::fmt::Write;
use std::hint::black_box;
use std::sync::OnceLock;
use std::time::Instant;

/// The imagination horizon of the benchmark's actor update.
pub const BENCH_HORIZON: usize = 10;

/// Median and best seconds per call of one benchmarked part.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timing {
    /// Median over the repeats (what a loaded machine delivers).
    pub median: f64,
    /// Best repeat (the better estimate of the code's own speed on a shared machine).
    pub best: f64,
}

impl Timing {
    fn sub(self, o: Timing) -> Timing {
        Timing { median: self.median - o.median, best: self.best - o.best }
    }
    fn add_scaled(self, o: Timing, k: f64) -> Timing {
        Timing { median: self.median + k * o.median, best: self.best + k * o.best }
    }
}

/// A clock in seconds from an arbitrary origin (wall clock by default; a benchmark program on
/// a shared machine may pass a per-thread CPU clock instead).
pub type Clock = fn() -> f64;

/// Wall-clock seconds since the first call in this process.
pub fn wall_clock() -> f64 {
    static ORIGIN: OnceLock<Instant> = OnceLock::new();
    ORIGIN.get_or_init(Instant::now).elapsed().as_secs_f64()
}

/// Seconds per call of `f` on the wall clock: `reps` timed repeats (after one warm-up call),
/// each long enough for about `target` seconds.
pub fn time_calls(f: impl FnMut(), reps: usize, target: f64) -> Timing {
    time_calls_with(wall_clock, f, reps, target)
}

/// [`time_calls`] on `clock`.
pub fn time_calls_with(clock: Clock, mut f: impl FnMut(), reps: usize, target: f64) -> Timing {
    let t0 = clock();
    f();
    let once = (clock() - t0).max(1e-7);
    let iters = ((target / once) as usize).clamp(1, 1_000_000);
    let mut times = Vec::with_capacity(reps.max(1));
    for _ in 0..reps.max(1) {
        let t = clock();
        for _ in 0..iters {
            f();
        }
        times.push((clock() - t) / iters as f64);
    }
    times.sort_by(f64::total_cmp);
    Timing { median: times[times.len() / 2], best: times[0] }
}

/// Every part of the benchmark, seconds per call.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AgentTimings {
    /// Manager proposal + controller action, batch 1.
    pub act: Timing,
    /// `Agent::act` in an evaluation episode (controller only).
    pub agent_act: Timing,
    /// One controller critic iteration (batch 128).
    pub critic: Timing,
    /// One controller actor iteration with imagination at H = 10.
    pub actor: Timing,
    /// The imagination part of `actor` alone.
    pub imagination: Timing,
    /// One cost-model step (batch 128).
    pub cost_model: Timing,
    /// One world-model minibatch (8 × 256), always on the wall clock.
    pub world_model: Timing,
    /// One manager iteration (batch 128).
    pub manager: Timing,
    /// critic + actor + cost model + 0.1 × manager.
    pub mix: Timing,
}

fn fill(rng: &mut Rng, v: &mut [f32], lo: f32, hi: f32) {
    v.iter_mut().for_each(|x| *x = rng.range_f32(lo, hi));
}

/// The benchmark's configuration: the antmaze preset for ITES, with the world model's buffer
/// and schedule shrunk (the benchmark trains it once on a little random data).
pub fn bench_config() -> Config {
    let mut cfg = Config::preset(Preset::AntMaze, Algo::Ites, Task::antmaze(25.0));
    cfg.world_model.capacity = 4096;
    cfg.world_model.schedule = WmSchedule::Budget { epochs: 1, samples: 4096 };
    cfg
}

/// The parts the benchmark times, filled with its random data, and the data stream after it.
struct Parts {
    controller: Controller,
    manager: Manager,
    cm: CostModel,
    wm: WorldModel,
    adj: Adjacency,
    data: Rng,
}

/// The parts of `cfg` with the benchmark's random records, trajectories and world-model data
/// (the world model trained once on them).
fn bench_parts(cfg: &Config) -> Parts {
    let t = &cfg.task;
    let (od, gd, ad) = (t.obs_dim, t.goal_dim, t.action_dim);
    let mut init = Rng::stream(11, "bench.agent.init");
    let mut data = Rng::stream(11, "bench.agent.data");

    let mut controller = Controller::new(cfg, &mut init.fork("controller"));
    let mut manager = Manager::new(cfg, &mut init.fork("manager"));
    let z = PartSizes::of(cfg);
    let mut cm = z.cost_model(cfg, &mut init.fork("cost_model"));
    let mut wm = z.world_model(cfg, &mut init.fork("world_model"));
    // The manager's adjacency term only runs the A-net: it needs no trained cells.
    let adj = z.adjacency(cfg, &mut init.fork("adjacency"));

    let (mut s, mut s2, mut a) = (vec![0.0f32; od], vec![0.0f32; od], vec![0.0f32; ad]);
    let (mut ag, mut ag2, mut g, mut sg) = (vec![0.0; gd], vec![0.0; gd], vec![0.0; gd], vec![0.0; gd]);
    for i in 0..20_000 {
        fill(&mut data, &mut s, -5.0, 5.0);
        fill(&mut data, &mut s2, -5.0, 5.0);
        fill(&mut data, &mut a, -30.0, 30.0);
        fill(&mut data, &mut ag, -5.0, 5.0);
        fill(&mut data, &mut ag2, -5.0, 5.0);
        fill(&mut data, &mut g, -10.0, 10.0);
        fill(&mut data, &mut sg, -10.0, 10.0);
        let r = data.range_f32(-1.0, 0.0);
        let c = (data.range_f32(0.0, 1.0) < 0.2) as u8 as f32;
        controller.store(&Step {
            s: &s,
            s2: &s2,
            ag: &ag,
            ag2: &ag2,
            sg2: &sg,
            a: &a,
            reward: r,
            done: i % 500 == 499,
            cost: c,
        });
        if i % 10 == 0 {
            manager.store(&Segment {
                s: &s,
                s2: &s2,
                ag: &ag,
                ag2: &ag2,
                g: &g,
                sg: &sg,
                reward: 10.0 * r,
                done: i % 500 == 490,
                cost: c,
            });
        }
    }
    for _ in 0..4 {
        cm.begin_trajectory();
        for _ in 0..t.episode_len {
            fill(&mut data, &mut s, -5.0, 5.0);
            fill(&mut data, &mut g, -5.0, 5.0);
            let c = (data.range_f32(0.0, 1.0) < 0.3) as u8 as f32;
            let _ = cm.push_step(&g, &s, c);
        }
        cm.end_trajectory(&mut data);
    }
    for _ in 0..cfg.world_model.capacity {
        fill(&mut data, &mut s, -5.0, 5.0);
        fill(&mut data, &mut a, -30.0, 30.0);
        for (j, v) in s2.iter_mut().enumerate() {
            *v = s[j] + 0.01 * a[j % ad] + 0.01 * data.range_f32(-1.0, 1.0);
        }
        let _ = wm.add(&s, &a, &s2);
    }
    let _ = wm.train(&mut data.fork("split"), &mut data.fork("shuffle"));
    Parts { controller, manager, cm, wm, adj, data }
}

/// Runs every part on the wall clock and returns the timings.
pub fn agent_timings() -> AgentTimings {
    agent_timings_with(wall_clock)
}

/// Runs every part on `clock` and returns the timings (the world-model minibatch is always
/// timed on the wall clock by [`bench_minibatch`]).
pub fn agent_timings_with(clock: Clock) -> AgentTimings {
    let cfg = bench_config();
    let t = &cfg.task;
    let (od, gd, ad) = (t.obs_dim, t.goal_dim, t.action_dim);
    let Parts { mut controller, mut manager, mut cm, mut wm, mut adj, mut data } = bench_parts(&cfg);
    let mut rng = Rng::stream(11, "bench.agent.run");
    let (mut s, mut a) = (vec![0.0f32; od], vec![0.0f32; ad]);
    let (mut ag, mut g, mut sg) = (vec![0.0; gd], vec![0.0; gd], vec![0.0; gd]);
    // Batch-1 act: manager proposal + controller action.
    fill(&mut data, &mut s, -5.0, 5.0);
    fill(&mut data, &mut g, -10.0, 10.0);
    let mut s_view = s.clone();
    controller.view().write(&s, &mut s_view);
    let act = time_calls_with(
        clock,
        || {
            manager.propose(black_box(&s), &g, false, &mut rng, &mut sg);
            controller.act(black_box(&s_view), &sg, false, &mut rng, &mut a);
            black_box((&sg, &a));
        },
        51,
        0.01,
    );
    let agent_act = match Agent::new(&cfg, 11) {
        Ok(mut agent) => {
            ag.copy_from_slice(&s[..gd]);
            match agent.begin_episode(&s, &ag, &g, Mode::Eval) {
                Ok(()) => time_calls_with(
                    clock,
                    || {
                        let _ = black_box(agent.act(black_box(&s), &ag, &g, &mut a));
                    },
                    51,
                    0.01,
                ),
                Err(_) => Timing::default(),
            }
        }
        Err(_) => Timing::default(),
    };

    let critic = time_calls_with(
        clock,
        || {
            black_box(controller.critic_step(&mut rng).critic);
        },
        11,
        0.1,
    );
    let (mut r1, mut r2) = (rng.fork("critic+actor"), rng.fork("imagination"));
    let critic_actor = time_calls_with(
        clock,
        || {
            black_box(
                controller
                    .train(1, &mut r1, Some(&mut wm), Some(&mut cm), 0.0, Horizon::Fixed(BENCH_HORIZON))
                    .actor_loss,
            );
        },
        11,
        0.2,
    );
    let imagination = time_calls_with(
        clock,
        || {
            black_box(controller.imagined_safety_alone(&mut r2, &mut wm, &mut cm, BENCH_HORIZON));
        },
        11,
        0.1,
    );
    let cost_model = time_calls_with(
        clock,
        || {
            black_box(cm.train(1, &mut rng));
        },
        11,
        0.05,
    );
    let (wm_med, wm_best) = bench_minibatch(&cfg.world_model, od, ad, 11);
    let world_model = Timing { median: wm_med * 1e-3, best: wm_best * 1e-3 };
    let manager_t = time_calls_with(
        clock,
        || {
            black_box(manager.train(1, &mut rng, Some(&mut cm), Some(&mut adj), 0.0));
        },
        11,
        0.1,
    );
    let actor = critic_actor.sub(critic);
    let mix = critic_actor.add_scaled(cost_model, 1.0).add_scaled(manager_t, 0.1);
    AgentTimings {
        act,
        agent_act,
        critic,
        actor,
        imagination,
        cost_model,
        world_model,
        manager: manager_t,
        mix,
    }
}

/// Runs the benchmark and returns it as a markdown table (with the PyTorch anchors and the
/// targets of docs/benchmarks.md).
pub fn run_agent_bench() -> String {
    format_agent_bench(&agent_timings())
}

/// The markdown table of [`run_agent_bench`] for timings measured elsewhere.
pub fn format_agent_bench(t: &AgentTimings) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "### ITES agent, antmaze sizes (state 30, goal 2, action 8), single thread, ms per call, median (best)\n"
    );
    let _ = writeln!(s, "| part | ms | PyTorch anchor | target |\n|---|---:|---:|---:|");
    // Four decimals below 0.1 ms (the batch-1 calls), three above.
    let row = |s: &mut String, name: &str, v: Timing, anchor: &str, target: &str| {
        let p = if v.median < 1e-4 { 4 } else { 3 };
        let (m, b) = (v.median * 1e3, v.best * 1e3);
        let _ = writeln!(s, "| {name} | {m:.p$} ({b:.p$}) | {anchor} | {target} |");
    };
    row(&mut s, "act: manager propose + controller act (batch 1)", t.act, "0.099", "≤ 0.010");
    row(&mut s, "`Agent::act`, evaluation (controller only)", t.agent_act, "", "");
    row(&mut s, "controller critic update (batch 128)", t.critic, "7.7", "");
    row(
        &mut s,
        "controller actor update, imagination H = 10 (drawn elite only)",
        t.actor,
        "212 (all 8 members)",
        "",
    );
    row(&mut s, "imagined rollout alone (H = 10, own first actor call)", t.imagination, "", "");
    row(&mut s, "cost-model step (batch 128)", t.cost_model, "2.1", "");
    row(&mut s, "world-model minibatch (8 × 256), wall clock", t.world_model, "44", "≤ 20");
    row(&mut s, "manager update (batch 128)", t.manager, "24", "");
    row(&mut s, "update mix: critic + actor(H = 10) + cost model + 0.1 × manager", t.mix, "224", "≤ 25");
    s
}

/// Milliseconds per imagined rollout (H = 10, forward and backward) of 128 rows: on one
/// thread, split over a pool of two as the agent splits it, and as two rollouts of 64 rows
/// each on a thread of its own at once (each with its own networks: the bound of a rollout
/// split by rows, without the weight-gradient sum).
pub fn rollout_rows_probe(reps: usize) -> (f64, f64, f64, f64) {
    let time = |c: &mut Controller, cm: &mut CostModel, wm: &mut WorldModel| {
        let mut r = Rng::stream(5, "probe");
        let _ = c.imagined_safety_alone(&mut r, wm, cm, BENCH_HORIZON);
        let t = Instant::now();
        for _ in 0..reps {
            black_box(c.imagined_safety_alone(&mut r, wm, cm, BENCH_HORIZON));
        }
        t.elapsed().as_secs_f64() * 1e3 / reps as f64
    };
    let parts = |batch: usize| {
        let mut cfg = bench_config();
        cfg.controller.td3.batch = batch;
        let p = bench_parts(&cfg);
        (p.controller, p.cm, p.wm)
    };
    let (mut c, mut cm, mut wm) = parts(128);
    let one = time(&mut c, &mut cm, &mut wm);
    let pool = crate::math::pool::Pool::new(2).expect("a pool of two");
    let split = pool.enter(|| time(&mut c, &mut cm, &mut wm));
    let (mut c1, mut cm1, mut wm1) = parts(64);
    let (mut c2, mut cm2, mut wm2) = parts(64);
    let half = time(&mut c1, &mut cm1, &mut wm1);
    let both = std::thread::scope(|sc| {
        let h = sc.spawn(|| time(&mut c2, &mut cm2, &mut wm2));
        let mine = time(&mut c1, &mut cm1, &mut wm1);
        mine.max(h.join().expect("the second thread"))
    });
    (one, split, half, both)
}
