//! `config`: arbitrary values for every configuration field, through the kernel's `Config`,
//! `Config::set` and the C `ites_config` struct.
//!
//! Properties:
//! - validation either names a field (`Error::Config`, a known field path, and the message
//!   says `config.<field>`), or the configuration is valid;
//! - a valid configuration is created: `Agent::new` holds exactly `Agent::memory_bytes(&cfg)`
//!   bytes afterwards (measured with libites' per-thread live-bytes counter) and gives all of
//!   them back when dropped; a configuration over `memory_limit` (which the target sets to at
//!   most [`MEMORY_CAP`], 64 MiB) is refused with `OutOfMemory` before anything is allocated;
//! - `Config::set` with any key and text either changes the configuration to a valid one or
//!   leaves it as it was;
//! - the C struct, with any bytes poked into it: `ites_config_validate` answers OK,
//!   `ITES_INVALID_CONFIG` or `ITES_STRUCT_SIZE`; a valid one reports its block size, is
//!   created on the heap (or refused with `ITES_OUT_OF_MEMORY` over the cap), and is created
//!   inside a block of the reported size, using no more of it than reported.

use arbitrary::{Result, Unstructured};
use ffi::ites_status::*;
use ffi::rust_hooks::thread_live_bytes;
use kernel::ites::config::{IntrinsicReward, WmSchedule};
use kernel::ites::{Agent, Algo, Config, Error, Preset, Task};

use crate::common::{MEMORY_CAP, SPECIAL_F32, float, small_task};

const COUNTS: [usize; 26] = [
    0,
    1,
    2,
    3,
    4,
    16,
    63,
    64,
    65,
    256,
    257,
    4096,
    4097,
    8192,
    8193,
    10_000,
    10_001,
    65_536,
    65_537,
    1_000_000,
    1_000_001,
    100_000_000,
    100_000_001,
    u32::MAX as usize,
    u32::MAX as usize + 1,
    usize::MAX,
];

fn count(u: &mut Unstructured<'_>, now: usize) -> Result<usize> {
    Ok(match u.int_in_range(0u8..=4)? {
        0 => COUNTS[u.choose_index(COUNTS.len())?],
        1 => u.arbitrary::<u64>()? as usize,
        2 => now.wrapping_add(u.int_in_range(0..=4)?).wrapping_sub(2),
        _ => u.int_in_range(0..=40)?,
    })
}

fn single(u: &mut Unstructured<'_>, now: f32) -> Result<f32> {
    Ok(match u.int_in_range(0u8..=3)? {
        0 => SPECIAL_F32[u.choose_index(SPECIAL_F32.len())?],
        1 => now * f32::from(u.int_in_range(0u8..=20)?) / 10.0,
        _ => float(u)?,
    })
}

const SPECIAL_F64: [f64; 12] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.0,
    -0.0,
    1.0,
    0.999_999_9,
    1.000_000_1,
    5e-324,
    -1.0,
    1e9,
    1e300,
];

fn real(u: &mut Unstructured<'_>, now: f64) -> Result<f64> {
    Ok(match u.int_in_range(0u8..=3)? {
        0 => SPECIAL_F64[u.choose_index(SPECIAL_F64.len())?],
        1 => f64::from_bits(u.arbitrary()?),
        2 => now * f64::from(u.int_in_range(0u8..=20)?) / 10.0,
        _ => f64::from(float(u)?),
    })
}

fn widths(u: &mut Unstructured<'_>, now: &[usize]) -> Result<Vec<usize>> {
    let len = if u.ratio(1u8, 2u8)? { now.len() } else { u.int_in_range(0..=18)? };
    (0..len)
        .map(|i| {
            if u.ratio(3u8, 4u8)? {
                Ok(u.int_in_range(1..=48)?)
            } else {
                count(u, now.get(i).copied().unwrap_or(1))
            }
        })
        .collect()
}

fn singles(u: &mut Unstructured<'_>, now: &[f32]) -> Result<Vec<f32>> {
    let len = if u.ratio(3u8, 4u8)? { now.len() } else { u.int_in_range(0..=now.len() + 2)? };
    (0..len).map(|i| single(u, now.get(i).copied().unwrap_or(1.0))).collect()
}

/// Overwrites one field of `c`, chosen by the input, with an arbitrary value.
fn mutate(u: &mut Unstructured<'_>, c: &mut Config) -> Result<()> {
    macro_rules! fields {
        ($($kind:ident $($f:ident).+;)*) => {{
            let mut i = u.int_in_range(0..=FIELDS)?;
            $(
                if i == 0 {
                    #[allow(unused_variables)]
                    let now = c.$($f).+.clone();
                    c.$($f).+ = fields!(@$kind now);
                    return Ok(());
                }
                i -= 1;
            )*
            let _ = i;
        }};
        (@count $now:ident) => { count(u, $now)? };
        (@single $now:ident) => { single(u, $now)? };
        (@real $now:ident) => { real(u, $now)? };
        (@widths $now:ident) => { widths(u, &$now)? };
        (@singles $now:ident) => { singles(u, &$now)? };
        (@flag $now:ident) => { u.arbitrary::<bool>()? };
        (@indices $now:ident) => { widths(u, &$now)?.into_iter().map(|w| w.wrapping_sub(1)).collect() };
        (@reward $now:ident) => {
            if u.arbitrary()? { IntrinsicReward::Distance } else { IntrinsicReward::SquaredDistanceActionPenalty }
        };
        (@wm $now:ident) => {{
            let _ = $now;
            if u.arbitrary()? {
                WmSchedule::Reference { max_epochs: count(u, 1)? }
            } else {
                WmSchedule::Budget { epochs: count(u, 2)?, samples: count(u, 500)? }
            }
        }};
    }
    const FIELDS: usize = 83;
    fields! {
        count task.obs_dim; count task.goal_dim; count task.action_dim; singles task.action_scale;
        indices task.goal_in_obs; flag task.controller_sees_xy; singles task.subgoal_scale;
        count task.episode_len; single task.cost_limit;
        widths manager.td3.hidden; real manager.td3.actor_lr; real manager.td3.critic_lr;
        real manager.td3.critic_weight_decay; real manager.td3.gamma; real manager.td3.tau;
        real manager.td3.policy_noise; real manager.td3.noise_clip; real manager.td3.expl_sigma;
        count manager.td3.policy_delay; count manager.td3.batch; count manager.td3.buffer_capacity;
        count manager.period; count manager.train_freq; single manager.reward_scale;
        single manager.goal_loss_coeff; single manager.beta_cost_model;
        widths controller.td3.hidden; real controller.td3.actor_lr; real controller.td3.critic_lr;
        real controller.td3.critic_weight_decay; real controller.td3.gamma; real controller.td3.tau;
        real controller.td3.policy_noise; real controller.td3.noise_clip; real controller.td3.expl_sigma;
        count controller.td3.policy_delay; count controller.td3.batch; count controller.td3.buffer_capacity;
        reward controller.reward; single controller.reward_scale; single controller.beta_imagination;
        count controller.img_horizon;
        widths cost_model.hidden; single cost_model.lr; single cost_model.weight_decay;
        count cost_model.batch; count cost_model.capacity;
        count world_model.members; count world_model.elites; widths world_model.hidden;
        single world_model.lr; count world_model.batch; single world_model.holdout_ratio;
        count world_model.max_epochs_since_update; singles world_model.layer_decay;
        wm world_model.schedule; count world_model.train_every_episodes; count world_model.capacity;
        count adjacency.max_cells; widths adjacency.hidden; count adjacency.embedding; single adjacency.lr;
        count adjacency.epochs; count adjacency.batch; single adjacency.discretization;
        single adjacency.margin_pos; single adjacency.margin_neg; count adjacency.trajectory_capacity;
        real pid.kp; real pid.ki; real pid.kd; count pid.d_delay; real pid.alpha_p; real pid.alpha_d;
        real pid.init; real pid.cost_limit;
        count cost_window; single input_limit; count threads;
        count schedule.exploration_steps; count schedule.pretrain_rounds;
        count schedule.cm_pretrain_iterations; count schedule.eval_every_steps; count schedule.eval_episodes;
    }
    Ok(())
}

const SECTIONS: [&str; 13] = [
    "task.",
    "manager.",
    "controller.",
    "cost_model.",
    "world_model.",
    "adjacency.",
    "pid.",
    "schedule.",
    "cost_window",
    "input_limit",
    "memory_limit",
    "threads",
    // `Config::set` with a key that names no settable field.
    "set",
];

fn check_named(e: &Error) {
    match e {
        Error::Config { field, .. } => {
            assert!(SECTIONS.iter().any(|s| field.starts_with(s)), "validation names no field: {e:?}");
            assert!(e.to_string().starts_with(&format!("config.{field}")), "{e}");
        }
        other => panic!("validation failed without naming a field: {other:?}"),
    }
}

fn task(u: &mut Unstructured<'_>) -> Result<Task> {
    Ok(match u.int_in_range(0u8..=2)? {
        0 => small_task(),
        1 => Task::antmaze(u.int_in_range(0..=50)? as f32),
        _ => {
            let (obs, goal, act) = (u.int_in_range(1..=40)?, u.int_in_range(1..=4)?, u.int_in_range(1..=8)?);
            Task {
                obs_dim: obs,
                goal_dim: goal,
                action_dim: act,
                action_scale: vec![1.0; act],
                goal_in_obs: (0..goal).map(|i| i % obs).collect(),
                controller_sees_xy: u.arbitrary()?,
                subgoal_scale: vec![1.0; goal],
                episode_len: u.int_in_range(1..=100)?,
                cost_limit: 1.0,
            }
        }
    })
}

/// The libFuzzer entry point of `config` (also replayed by the tests).
pub fn config(data: &[u8]) {
    let _ = run(&mut Unstructured::new(data));
}

fn run(u: &mut Unstructured<'_>) -> Result<()> {
    let preset = Preset::ALL[u.choose_index(Preset::ALL.len())?];
    let algo = Algo::ALL[u.choose_index(Algo::ALL.len())?];
    let mut c = Config::preset(preset, algo, task(u)?);

    // Config::set: a known or unknown key, a number or any text.
    if u.ratio(1u8, 3u8)? {
        let keys: Vec<&str> = Config::settable().collect();
        let key = if u.ratio(7u8, 8u8)? { keys[u.choose_index(keys.len())?] } else { "no.such.field" };
        let value: String = match u.int_in_range(0u8..=2)? {
            0 => u.arbitrary::<&str>()?.to_string(),
            1 => format!("{}", count(u, 10)?),
            _ => format!("{:e}", real(u, 1.0)?),
        };
        let before = c.clone();
        match c.set(key, &value) {
            Ok(()) => c.validate().expect("set left an invalid configuration"),
            Err(e) => {
                check_named(&e);
                assert!(c == before, "a refused set changed the configuration");
            }
        }
    }

    for _ in 0..u.int_in_range(0..=4)? {
        mutate(u, &mut c)?;
    }
    c.memory_limit = if u.ratio(1u8, 4u8)? { u.int_in_range(1..=MEMORY_CAP)? } else { MEMORY_CAP };
    match c.validate() {
        Err(e) => check_named(&e),
        Ok(()) => create(&c, u.arbitrary()?),
    }

    c_struct(u)
}

/// Creates an agent of a valid configuration and checks its memory. With `threads > 1` the
/// agent's own memory is checked on its one-thread twin (a worker thread's stack is not heap,
/// and what std keeps for a thread is allocated on one thread and freed on another, which a
/// per-thread count cannot settle), and the threaded agent must then be created and dropped.
fn create(c: &Config, seed: u64) {
    if c.threads > 1 {
        let mut one = c.clone();
        one.threads = 1;
        create(&one, seed);
        if Agent::memory_bytes(c) <= c.memory_limit {
            let agent = Agent::new(c, seed).expect("a valid configuration within the memory limit");
            assert_eq!(agent.threads(), c.threads);
            assert_eq!(Agent::memory_bytes(c), Agent::memory_bytes(&one));
        }
        return;
    }
    let needed = Agent::memory_bytes(c);
    let before = thread_live_bytes();
    let made = Agent::new(c, seed);
    let held = thread_live_bytes() - before;
    if needed > c.memory_limit {
        match made {
            Err(Error::OutOfMemory { needed: n, limit: Some(l) }) => {
                assert_eq!((n, l), (needed, c.memory_limit))
            }
            other => panic!("{needed} bytes over the limit {}: {:?}", c.memory_limit, other.map(|_| ())),
        }
        assert_eq!(held, 0, "a refused creation kept memory");
        return;
    }
    let agent = made.expect("a valid configuration within the memory limit");
    assert_eq!(held, needed as i64, "Agent::memory_bytes is {needed}, the agent holds {held}: {c:?}");
    drop(agent);
    assert_eq!(thread_live_bytes(), before, "the dropped agent kept memory");
}

/// The C configuration struct with arbitrary bytes poked into it.
fn c_struct(u: &mut Unstructured<'_>) -> Result<()> {
    let t = small_task();
    // SAFETY: every field of these structs is an integer, a float or an array of them.
    let mut task: ffi::ites_task = unsafe { core::mem::zeroed() };
    task.size = size_of::<ffi::ites_task>();
    (task.obs_dim, task.goal_dim, task.action_dim) =
        (t.obs_dim as u32, t.goal_dim as u32, t.action_dim as u32);
    task.episode_len = t.episode_len as u32;
    task.cost_limit = t.cost_limit;
    task.action_scale[..2].copy_from_slice(&t.action_scale);
    task.goal_in_obs[..2].copy_from_slice(&[0, 1]);
    task.subgoal_scale[..2].copy_from_slice(&t.subgoal_scale);
    // SAFETY: as above.
    let mut cfg: ffi::ites_config = unsafe { core::mem::zeroed() };
    cfg.size = size_of::<ffi::ites_config>();
    let p = if u.ratio(1u8, 16u8)? { u.arbitrary()? } else { u.int_in_range(0..=5)? };
    let a = if u.ratio(1u8, 16u8)? { u.arbitrary()? } else { u.int_in_range(0..=7)? };
    // SAFETY: a readable task and a writable config, both with their sizes set.
    let s = unsafe { ffi::ites_config_default(p, a, &task, &mut cfg) };
    if p > 5 || a > 7 {
        assert_eq!(s, ITES_INVALID_ARGUMENT);
        return Ok(());
    }
    assert_eq!(s, ITES_OK);
    let n = size_of::<ffi::ites_config>();
    for _ in 0..u.int_in_range(0..=6)? {
        let at = u.int_in_range(0..=n - 1)?;
        let byte: u8 = u.arbitrary()?;
        // SAFETY: `at < size_of::<ites_config>()`; any byte is valid in any field.
        unsafe { (&raw mut cfg).cast::<u8>().add(at).write(byte) };
    }
    cfg.memory_limit = MEMORY_CAP as u64;
    // SAFETY: a readable config.
    let s = unsafe { ffi::ites_config_validate(&cfg) };
    assert!(matches!(s, ITES_OK | ITES_INVALID_CONFIG | ITES_STRUCT_SIZE), "{s:?}");
    if s != ITES_OK {
        return Ok(());
    }
    let mut bytes = 0usize;
    // SAFETY: a readable config and a writable size_t.
    assert_eq!(unsafe { ffi::ites_agent_memory_size(&cfg, &mut bytes) }, ITES_OK);
    let mut h: *mut ffi::ites_agent = core::ptr::null_mut();
    // SAFETY: a readable config and a writable handle pointer.
    let s = unsafe { ffi::ites_agent_create(&cfg, 7, &mut h) };
    match s {
        // SAFETY: a live handle, freed once.
        ITES_OK => unsafe { ffi::ites_agent_free(h) },
        ITES_OUT_OF_MEMORY => return Ok(()),
        other => panic!("ites_agent_create of a valid configuration: {other:?}"),
    }
    if u.arbitrary()? {
        let mut block = vec![0u8; bytes];
        let mut h: *mut ffi::ites_agent = core::ptr::null_mut();
        // SAFETY: a block of `bytes` writable bytes that outlives the agent.
        let s = unsafe { ffi::ites_agent_create_in(&cfg, 7, block.as_mut_ptr().cast(), bytes, &mut h) };
        if cfg.threads > 1 {
            // Documented: an agent in a caller block computes on the calling thread only.
            assert_eq!(s, ITES_INVALID_ARGUMENT, "a block agent with {} threads", cfg.threads);
            assert!(h.is_null(), "written on failure");
            return Ok(());
        }
        assert_eq!(s, ITES_OK, "a block of the reported size ({bytes}) does not suffice");
        let mut used = 0usize;
        // SAFETY: a live handle and a writable size_t; freed once, before the block.
        unsafe {
            assert_eq!(ffi::ites_agent_block_used(h, &mut used), ITES_OK);
            ffi::ites_agent_free(h);
        }
        assert!(used <= bytes);
        drop(block);
    }
    Ok(())
}
