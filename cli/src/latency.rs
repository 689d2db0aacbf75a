//! `ites bench --only latency`: the worst-case time a real-time host sees per call.
//!
//! For each preset on its benchmark, an ITES agent trains in the built-in simulation (the
//! schedule scaled to a short run, so that learning starts within a few episodes). Every
//! `act` and `step` call is timed on its own, and so is every call of
//! `update_slice(1)` that works through the episode-end updates one unit at a time. Reported:
//! median, p99 and maximum over the calls, and the count (10⁴ act/step calls per preset;
//! slices until 10⁴ or a time cap, whichever comes first). Wall clock, single thread.

use std::fmt::Write as _;
use std::time::Instant;

use ites::ites::agent::{Agent, Mode, Transition};
use ites::ites::{Algo, Config, Preset};
use ites::math::Rng;
use ites::sim::{ResetMode, registry};
use ites::train::task_from_spec;

/// act/step calls timed per preset.
const CALLS: usize = 10_000;
/// At most this many slices are timed per preset …
const SLICES: usize = 10_000;
/// … and slicing stops after this many seconds of slices.
const SLICE_SECONDS: f64 = 60.0;

/// Median, p99 and maximum of `t` (seconds), in microseconds.
fn stats(t: &mut [f64]) -> (f64, f64, f64) {
    t.sort_by(f64::total_cmp);
    let at = |q: f64| t[((t.len() - 1) as f64 * q).round() as usize] * 1e6;
    (at(0.5), at(0.99), t[t.len() - 1] * 1e6)
}

struct Times {
    act: Vec<f64>,
    step: Vec<f64>,
    slice: Vec<f64>,
    whole: Vec<f64>,
    units: u64,
    /// The slowest unit of each part of the update.
    worst: Vec<(&'static str, f64)>,
}

fn measure(preset: Preset, env_name: &str) -> Times {
    let mut env = registry::make(env_name).expect("built-in environment");
    let spec = env.spec().clone();
    let mut cfg = Config::preset(preset, Algo::Ites, task_from_spec(&spec));
    // A short warm-up so that the timed updates are learning updates.
    cfg.scale_schedule_to(20 * spec.max_episode_steps as u64);
    let mut agent = Agent::new(&cfg, 1).expect("preset agent");
    let mut rng = Rng::stream(1, "bench.latency");
    let mut action = vec![0.0f32; spec.action_dim];
    let mut t = Times { act: vec![], step: vec![], slice: vec![], whole: vec![], units: 0, worst: vec![] };
    let mut slice_time = 0.0;
    while t.act.len() < CALLS {
        env.reset(&mut rng, ResetMode::Train);
        let (obs, ag, g) =
            (env.observation().to_vec(), env.achieved_goal().to_vec(), env.desired_goal().to_vec());
        agent.begin_episode(&obs, &ag, &g, Mode::Train).expect("begin");
        loop {
            let (obs, ag, g) =
                (env.observation().to_vec(), env.achieved_goal().to_vec(), env.desired_goal().to_vec());
            let t0 = Instant::now();
            agent.act(&obs, &ag, &g, &mut action).expect("act");
            t.act.push(t0.elapsed().as_secs_f64());
            let s = env.step(&action).expect("env step");
            let done = s.terminated || s.truncated;
            let t0 = Instant::now();
            agent
                .step(&Transition {
                    reward: s.reward,
                    cost: s.cost,
                    next_obs: env.observation(),
                    next_achieved_goal: env.achieved_goal(),
                    done,
                })
                .expect("step");
            t.step.push(t0.elapsed().as_secs_f64());
            if done {
                break;
            }
        }
        // Slices are timed until the cap; later episode ends are not trained (the costs of
        // act and step do not depend on how far training has got).
        if t.slice.len() >= SLICES || slice_time >= SLICE_SECONDS {
            continue;
        }
        let start = Instant::now();
        loop {
            let stage = agent.update_stage().unwrap_or("(starting)");
            let t0 = Instant::now();
            let rep = agent.update_slice(1).expect("slice");
            let dt = t0.elapsed().as_secs_f64();
            match t.worst.iter_mut().find(|(s, _)| *s == stage) {
                Some((_, w)) => *w = w.max(dt),
                None => t.worst.push((stage, dt)),
            }
            t.slice.push(dt);
            slice_time += dt;
            t.units += rep.units;
            if rep.finished {
                t.whole.push(start.elapsed().as_secs_f64());
                break;
            }
            if t.slice.len() >= SLICES || slice_time >= SLICE_SECONDS {
                agent.update().expect("update");
                break;
            }
        }
    }
    t
}

/// The latency table (markdown).
pub fn run() -> String {
    let mut s = String::from(
        "## Latency per call (ITES, each call timed on its own, wall clock, single thread)\n\n\
         `update_slice(1)`: one unit of the episode-end update; `update (sliced, per episode)`:\n\
         the wall time of a whole episode-end update done one unit at a time (those finished\n\
         within the slice cap).\n\n\
         | preset | environment | call | calls | median µs | p99 µs | max µs |\n|---|---|---|---:|---:|---:|---:|\n",
    );
    let mut worst = Vec::new();
    for (preset, env) in [
        (Preset::AntMaze, "SafeAntMazeC"),
        (Preset::Pusher, "SafePusher"),
        (Preset::SafetyGym, "PointGoal1"),
        (Preset::SafetyGymSmall, "PointGoal1"),
        (Preset::Small, "HazardReach"),
    ] {
        let mut t = measure(preset, env);
        for (name, v) in [
            ("act", &mut t.act),
            ("step", &mut t.step),
            ("update_slice(1)", &mut t.slice),
            ("update (sliced, per episode)", &mut t.whole),
        ] {
            let n = v.len();
            let (m, p, x) = stats(v);
            let _ = writeln!(s, "| {} | {env} | {name} | {n} | {m:.1} | {p:.1} | {x:.1} |", preset.name());
        }
        eprintln!("latency: {} done ({} units)", preset.name(), t.units);
        worst.push((preset, t.worst));
    }
    s.push_str("\nThe slowest single unit of each part of the update (µs):\n\n| preset | part | max µs |\n|---|---|---:|\n");
    for (preset, w) in &worst {
        for (stage, dt) in w {
            let _ = writeln!(s, "| {} | {stage} | {:.0} |", preset.name(), dt * 1e6);
        }
    }
    s
}
