//! `Agent::memory_bytes` equals, to the byte, what a created agent holds, at every preset ×
//! algorithm; and no allocation in `act`, `step` and `update` at the full presets (antmaze, pusher,
//! safety-gym, small) for ITES: the reference's network and buffer sizes, through warm-up,
//! pretraining, world-model refits, cost-model training, manager updates and the adjacency
//! refresh. (Every variant is covered at the tiny preset in ites_agent.rs.) Episodes are
//! shortened to 40 steps so the test stays quick; that changes no buffer size.

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

use ites::ites::{Agent, Algo, Config, Mode, Preset, Task, Transition};
use ites::math::Rng;

const LEN: usize = 40;

fn task(obs: usize, goal_in_obs: Vec<usize>, act: usize, sees_xy: bool, scale: f32) -> Task {
    let goal = goal_in_obs.len();
    Task {
        obs_dim: obs,
        goal_dim: goal,
        action_dim: act,
        action_scale: vec![scale; act],
        goal_in_obs,
        controller_sees_xy: sees_xy,
        subgoal_scale: vec![1.0; goal],
        episode_len: LEN,
        cost_limit: 5.0,
    }
}

/// A synthetic linear system of the task's sizes: `s'_i = 0.9·s_i + 0.1·a_{i mod A}/scale`,
/// cost 1 when the first goal coordinate is within 0.2 of 0.
fn run(agent: &mut Agent, t: &Task, episodes: usize) -> (bool, bool, bool, bool) {
    let mut rng = Rng::stream(3, "alloc.env");
    let (od, ad) = (t.obs_dim, t.action_dim);
    let mut s = [0.0f32; 64];
    let mut s2 = [0.0f32; 64];
    let mut ag = [0.0f32; 4];
    let mut ag2 = [0.0f32; 4];
    let mut g = [0.0f32; 4];
    let mut a = [0.0f32; 16];
    let (mut wm, mut adj, mut mgr, mut cm) = (false, false, false, false);
    let gd = t.goal_dim;
    for episode in 0..episodes {
        for v in s[..od].iter_mut() {
            *v = rng.range_f32(-1.0, 1.0);
        }
        for k in 0..gd {
            ag[k] = s[t.goal_in_obs[k]];
            g[k] = rng.range_f32(-1.0, 1.0);
        }
        agent.begin_episode(&s[..od], &ag[..gd], &g[..gd], Mode::Train).unwrap();
        for step in 0..LEN {
            agent.act(&s[..od], &ag[..gd], &g[..gd], &mut a[..ad]).unwrap();
            for i in 0..od {
                s2[i] = 0.9 * s[i] + 0.1 * a[i % ad] / t.action_scale[0];
            }
            for k in 0..gd {
                ag2[k] = s2[t.goal_in_obs[k]];
            }
            let cost = if ag2[0].abs() < 0.2 { 1.0 } else { 0.0 };
            let done = step + 1 == LEN;
            let tr = Transition {
                reward: -ag2[0].abs(),
                cost,
                next_obs: &s2[..od],
                next_achieved_goal: &ag2[..gd],
                done,
            };
            agent.step(&tr).unwrap();
            s[..od].copy_from_slice(&s2[..od]);
            ag[..gd].copy_from_slice(&ag2[..gd]);
        }
        // Every other update in slices of 7 units (resuming every part of it).
        let r = if episode % 2 == 1 {
            loop {
                let r = agent.update_slice(7).unwrap();
                if r.finished {
                    break r;
                }
            }
        } else {
            agent.update().unwrap()
        };
        wm |= r.world_model_trained;
        adj |= r.adjacency_trained;
        mgr |= r.manager_iterations > 0;
        cm |= r.cost_model_iterations > 0;
    }
    (wm, adj, mgr, cm)
}

#[test]
fn full_presets_allocate_nothing_after_creation() {
    let cases = [
        (Preset::AntMaze, task(30, vec![0, 1], 8, false, 30.0)),
        (Preset::Pusher, task(20, vec![17, 18, 19], 7, true, 2.0)),
        (Preset::SafetyGym, task(30, vec![0, 1], 2, false, 1.0)),
        (Preset::SafetyGymSmall, task(30, vec![0, 1], 2, false, 5.0)),
        (Preset::Small, task(4, vec![0, 1], 2, false, 1.0)),
    ];
    for (preset, t) in cases {
        let mut cfg = Config::preset(preset, Algo::Ites, t.clone());
        cfg.schedule.exploration_steps = LEN;
        cfg.schedule.pretrain_rounds = 1;
        cfg.schedule.cm_pretrain_iterations = 5;
        cfg.schedule.eval_every_steps = 2 * LEN;
        cfg.world_model.train_every_episodes = 2;
        let mut agent = Agent::new(&cfg, 1).unwrap();
        let ((wm, adj, mgr, cm), allocs) = counting_alloc::count(|| run(&mut agent, &t, 5));
        assert!(
            wm && adj && mgr && cm,
            "{}: every phase ran (wm {wm}, adjacency {adj}, manager {mgr}, cm {cm})",
            preset.name()
        );
        assert_eq!(allocs, 0, "{}: allocations after creation", preset.name());
    }
}

/// The predicted bytes equal the heap bytes a created agent holds, exactly, for every preset
/// and algorithm (on each preset's kind of task).
#[test]
fn predicted_bytes_equal_what_every_preset_and_algorithm_holds() {
    let cases = [
        (Preset::AntMaze, task(30, vec![0, 1], 8, false, 30.0)),
        (Preset::Pusher, task(20, vec![17, 18, 19], 7, true, 2.0)),
        (Preset::SafetyGym, task(30, vec![0, 1], 2, false, 1.0)),
        (Preset::SafetyGymSmall, task(42, vec![0, 1], 2, false, 1.0)),
        (Preset::Small, task(4, vec![0, 1], 2, false, 1.0)),
        (Preset::Tiny, task(4, vec![0, 1], 2, false, 1.0)),
    ];
    assert_eq!(cases.len(), Preset::ALL.len(), "a case per preset");
    for (preset, t) in cases {
        for algo in Algo::ALL {
            let cfg = Config::preset(preset, algo, t.clone());
            let predicted = Agent::memory_bytes(&cfg);
            let before = counting_alloc::snapshot().live;
            let agent = Agent::new(&cfg, 1).unwrap();
            let held = counting_alloc::snapshot().live - before;
            assert_eq!(held, predicted as i64, "{} {}: held vs predicted bytes", preset.name(), algo.name());
            drop(agent);
            // The query itself allocates nothing.
            let ((), allocs) = counting_alloc::count(|| {
                std::hint::black_box(Agent::memory_bytes(&cfg));
            });
            assert_eq!(allocs, 0, "{} {}: the memory query allocates", preset.name(), algo.name());
        }
    }
}
