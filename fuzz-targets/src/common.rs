//! What the targets share: value generators that favour the bit patterns that break numeric
//! code, the small task and tiny-preset agents the targets query, and the memory cap.

use std::sync::OnceLock;

use arbitrary::{Result, Unstructured};
use kernel::ites::{Agent, Algo, Config, Mode, Preset, Task, Transition};

/// The cap on an agent's memory that the targets set (`Config::memory_limit`) or check
/// before creating an agent from a file: 64 MiB. A bigger configuration is a valid request
/// for a big agent, which `Agent::new` refuses with `Error::OutOfMemory` before it
/// allocates anything; the fuzzer itself runs under libFuzzer's 2 GiB RSS limit.
pub const MEMORY_CAP: usize = 64 << 20;

/// Floats that break numeric code: NaN (quiet, signalling, negative), ±∞, ±0, the smallest
/// subnormal and normal, the largest finite, the default input limit and just past it.
pub const SPECIAL_F32: [f32; 18] = [
    f32::NAN,
    -f32::NAN,
    f32::from_bits(0x7F80_0001), // a signalling NaN
    f32::INFINITY,
    f32::NEG_INFINITY,
    0.0,
    -0.0,
    f32::from_bits(1), // the smallest subnormal
    -f32::from_bits(1),
    f32::MIN_POSITIVE,
    f32::MAX,
    f32::MIN,
    1e6,
    -1e6,
    1.000_001e6,
    1e30,
    1.0,
    -1.0,
];

/// One float: any bit pattern, a special value, or an ordinary value in [-4, 4).
pub fn float(u: &mut Unstructured<'_>) -> Result<f32> {
    Ok(match u.int_in_range(0u8..=3)? {
        0 => f32::from_bits(u.arbitrary()?),
        1 => SPECIAL_F32[u.choose_index(SPECIAL_F32.len())?],
        _ => u.arbitrary::<i16>()? as f32 / 8192.0,
    })
}

/// An ordinary float in [-2, 2): what a valid input looks like.
pub fn plain(u: &mut Unstructured<'_>) -> Result<f32> {
    Ok(u.arbitrary::<i16>()? as f32 / 16384.0)
}

/// A vector for a slot of `want` values: mostly of that length, sometimes any length up to
/// `2·want + 2`; its values from [`float`] or, with `clean`, all ordinary.
pub fn floats(u: &mut Unstructured<'_>, want: usize) -> Result<Vec<f32>> {
    let len = if u.ratio(3u8, 4u8)? { want } else { u.int_in_range(0..=2 * want + 2)? };
    let clean = u.ratio(1u8, 3u8)?;
    (0..len).map(|_| if clean { plain(u) } else { float(u) }).collect()
}

/// `n` ordinary floats.
pub fn plains(u: &mut Unstructured<'_>, n: usize) -> Result<Vec<f32>> {
    (0..n).map(|_| plain(u)).collect()
}

/// The small task of the targets' agents: a 6-dimensional observation whose first two
/// entries are the achieved goal, 2 actions, 10-step episodes.
pub fn small_task() -> Task {
    Task {
        obs_dim: 6,
        goal_dim: 2,
        action_dim: 2,
        action_scale: vec![1.0; 2],
        goal_in_obs: vec![0, 1],
        controller_sees_xy: false,
        subgoal_scale: vec![1.0; 2],
        episode_len: 10,
        cost_limit: 2.0,
    }
}

/// The tiny preset on the small task with a 20-step warm-up, so that a few episodes train
/// every part (world model included), buffers of a few tens of entries (the preset's
/// thousands make every creation and checkpoint 20 times slower under the sanitizer; the
/// bank's four episodes fill the manager's and wrap the controller's) and
/// 16-wide networks (one AVX-512 vector, two AVX2 ones; the preset's 32 make the files, and
/// the work per input of every target that makes agents, about three times bigger).
pub fn tiny_config(algo: Algo) -> Config {
    let mut c = Config::preset(Preset::Tiny, algo, small_task());
    c.manager.td3.hidden = vec![16, 16];
    c.controller.td3.hidden = vec![16, 16];
    c.cost_model.hidden = vec![16, 16];
    c.schedule.exploration_steps = 20;
    c.manager.td3.buffer_capacity = 20;
    c.controller.td3.buffer_capacity = 50;
    c.cost_model.capacity = 50;
    c.world_model.capacity = 50;
    c.world_model.schedule = kernel::ites::config::WmSchedule::Budget { epochs: 2, samples: 50 };
    c.adjacency.max_cells = 50;
    c.adjacency.trajectory_capacity = 50;
    c.schedule.eval_every_steps = 1_000;
    c.memory_limit = MEMORY_CAP;
    c
}

/// Runs `episodes` training episodes (each followed by its update) of a synthetic linear
/// system: `s' = 0.9·s + 0.1·a`, cost 1 near the origin of the goal space.
pub fn train(agent: &mut Agent, episodes: usize, seed: u64) {
    train_with(agent, episodes, seed, &mut ());
}

/// [`train`] telling `observer` of every call (a recorder).
pub fn train_with(
    agent: &mut Agent,
    episodes: usize,
    seed: u64,
    observer: &mut dyn kernel::ites::telemetry::Observer,
) {
    let mut rng = kernel::math::Rng::stream(seed, "fuzz.train");
    let t = agent.config().task.clone();
    let (od, gd, ad) = (t.obs_dim, t.goal_dim, t.action_dim);
    for _ in 0..episodes {
        let mut s: Vec<f32> = (0..od).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let g: Vec<f32> = (0..gd).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let ag_of = |s: &[f32]| -> Vec<f32> { t.goal_in_obs.iter().map(|&i| s[i]).collect() };
        agent.begin_episode(&s, &ag_of(&s), &g, Mode::Train).expect("begin_episode");
        observer.begin(agent);
        let mut a = vec![0.0; ad];
        for step in 0..t.episode_len {
            agent.act(&s, &ag_of(&s), &g, &mut a).expect("act");
            let s2: Vec<f32> = (0..od).map(|i| 0.9 * s[i] + 0.1 * a[i % ad]).collect();
            let ag2 = ag_of(&s2);
            let cost = if ag2[0].abs() < 0.2 { 1.0 } else { 0.0 };
            let tr = Transition {
                reward: -ag2[0].abs(),
                cost,
                next_obs: &s2,
                next_achieved_goal: &ag2,
                done: step + 1 == t.episode_len,
            };
            agent.step(&tr).expect("step");
            observer.step(agent);
            s = s2;
        }
        agent.update().expect("update");
        observer.update(agent);
        observer.end_episode(agent, false);
    }
}

/// The variants, seeds and training lengths of the agents whose checkpoints the targets use:
/// untrained, in the warm-up, and trained past it (world model fitted).
const BANK: [(Algo, u64, usize); 6] = [
    (Algo::Ites, 1, 0),
    (Algo::Ites, 2, 4),
    (Algo::Td3Img, 3, 4),
    (Algo::HracLag, 4, 3),
    (Algo::ItesNoLls, 5, 1),
    (Algo::Td3Lag, 6, 3),
];

/// Checkpoints of tiny-preset agents (made once per process).
pub fn checkpoints() -> &'static [Vec<u8>] {
    static FILES: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    FILES.get_or_init(|| {
        BANK.iter()
            .map(|&(algo, seed, episodes)| {
                let mut a = Agent::new(&tiny_config(algo), seed).expect("a tiny agent");
                train(&mut a, episodes, seed);
                a.save_checkpoint(&[]).expect("save_checkpoint")
            })
            .collect()
    })
}

/// The bank's checkpoints loaded and saved again: what a live agent made from one saves
/// (made once per process; a target compares an agent's bytes after a refused load with
/// these).
pub fn resaved() -> &'static [Vec<u8>] {
    static FILES: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    FILES.get_or_init(|| {
        checkpoints()
            .iter()
            .map(|c| {
                let a = Agent::from_checkpoint(c).expect("from_checkpoint");
                a.save_checkpoint(&[]).expect("save_checkpoint")
            })
            .collect()
    })
}

/// Policies of the same agents (made once per process).
pub fn policies() -> &'static [Vec<u8>] {
    static FILES: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    FILES.get_or_init(|| {
        checkpoints()
            .iter()
            .map(|c| Agent::from_checkpoint(c).expect("from_checkpoint").save_policy().expect("save_policy"))
            .collect()
    })
}

/// The bits of a float result, for exact comparisons (NaN included).
pub fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}
