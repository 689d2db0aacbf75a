//! Rust-side tests of the C ABI (unit tests, so libites' allocator is the test binary's
//! allocator): versions against `Cargo.toml` and the header, the block-size bound for every
//! preset and algorithm, misaligned buffers, configuration round trips, and independent
//! handles on parallel threads.

use std::ffi::CStr;
use std::ptr;

use crate::testing;
use crate::*;
use kernel::ites::{Algo, Config, Preset, Task};

fn sized<T>() -> T {
    // SAFETY: every ABI struct is plain data (numbers, bools, arrays, nullable pointers), for
    // which all-zero bytes are a valid value.
    let mut v: T = unsafe { std::mem::zeroed() };
    // SAFETY: every ABI struct begins with its `size_t size` field.
    unsafe { (&mut v as *mut T).cast::<usize>().write(size_of::<T>()) };
    v
}

fn pointgoal_task() -> ites_task {
    let mut env = ptr::null_mut();
    // SAFETY: valid arguments; the env is freed below.
    unsafe {
        assert_eq!(ites_env_create(c"PointGoal1".as_ptr(), 1, &mut env), ites_status::ITES_OK);
        let mut t = sized::<ites_task>();
        assert_eq!(ites_env_get_task(env, &mut t), ites_status::ITES_OK);
        ites_env_free(env);
        t
    }
}

fn default_config(preset: u32, algo: u32, task: &ites_task) -> ites_config {
    let mut c = sized::<ites_config>();
    // SAFETY: valid pointers.
    assert_eq!(unsafe { ites_config_default(preset, algo, task, &mut c) }, ites_status::ITES_OK);
    c
}

fn last_error() -> String {
    let mut buf = [0 as core::ffi::c_char; ITES_ERROR_MESSAGE_MAX];
    let mut n = 0;
    // SAFETY: a buffer of the advertised size.
    unsafe { ites_last_error(buf.as_mut_ptr(), buf.len(), &mut n) };
    // SAFETY: NUL-terminated by ites_last_error.
    unsafe { CStr::from_ptr(buf.as_ptr()) }.to_string_lossy().into_owned()
}

#[test]
fn version_matches_cargo_toml_and_the_header() {
    let major: u32 = env!("CARGO_PKG_VERSION_MAJOR").parse().unwrap();
    let minor: u32 = env!("CARGO_PKG_VERSION_MINOR").parse().unwrap();
    let patch: u32 = env!("CARGO_PKG_VERSION_PATCH").parse().unwrap();
    assert_eq!((ITES_VERSION_MAJOR, ITES_VERSION_MINOR, ITES_VERSION_PATCH), (major, minor, patch));
    // SAFETY: a static NUL-terminated string.
    let v = unsafe { CStr::from_ptr(ites_version()) }.to_str().unwrap();
    assert_eq!(v, env!("CARGO_PKG_VERSION"));
    assert_eq!(ites_version_number(), major * 10000 + minor * 100 + patch);
    // The committed header carries the same numbers.
    let header = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../include/ites.h"))
        .expect("include/ites.h");
    for (name, want) in [("MAJOR", major), ("MINOR", minor), ("PATCH", patch)] {
        let line = format!("#define ITES_VERSION_{name} {want}\n");
        assert!(header.contains(&line), "include/ites.h lacks `{}`", line.trim());
    }
}

#[test]
fn status_strings_cover_every_status() {
    use ites_status::*;
    let all = [
        ITES_OK,
        ITES_NULL_ARGUMENT,
        ITES_WRONG_LENGTH,
        ITES_NON_FINITE,
        ITES_INVALID_CONFIG,
        ITES_INVALID_ARGUMENT,
        ITES_BAD_STATE,
        ITES_STRUCT_SIZE,
        ITES_BUFFER_TOO_SMALL,
        ITES_POISONED,
        ITES_PANIC,
        ITES_UNKNOWN_NAME,
        ITES_RESOURCE_LIMIT,
    ];
    let mut seen = std::collections::BTreeSet::new();
    for s in all {
        // SAFETY: static NUL-terminated strings.
        let text = unsafe { CStr::from_ptr(ites_status_str(s as u32)) }.to_str().unwrap();
        assert_ne!(text, "unknown status", "{s:?}");
        assert!(seen.insert(text), "duplicate description {text}");
        assert!(s == ITES_OK || (s as u32) >> 16 == 0x1D75, "{s:?} outside the ites range");
    }
}

/// Every preset, in the order of the C enum `ites_preset` (index = C value).
const PRESETS: [Preset; 6] =
    [Preset::AntMaze, Preset::Pusher, Preset::SafetyGym, Preset::Tiny, Preset::Small, Preset::SafetyGymSmall];

/// `ites_config_default` then the conversion back gives exactly the kernel's preset, for
/// every preset and algorithm: the C struct loses nothing.
#[test]
fn default_config_round_trips_to_the_kernel_preset() {
    let task = pointgoal_task();
    for (p, preset) in PRESETS.into_iter().enumerate() {
        for (a, algo) in Algo::ALL.into_iter().enumerate() {
            let c = default_config(p as u32, a as u32, &task);
            let kt = testing::task_of(&task);
            let want = Config::preset(preset, algo, kt);
            assert_eq!(testing::config_of(&c).as_ref(), Ok(&want), "{} {}", preset.name(), algo.name());
            // SAFETY: a valid config.
            assert_eq!(unsafe { ites_config_validate(&c) }, ites_status::ITES_OK);
        }
    }
}

/// The block size reported by `ites_agent_memory_size` covers what a creation needs, for
/// every preset and algorithm on the Safety Gym and AntMaze tasks, and is not wasteful.
#[test]
fn block_size_bound_holds_for_every_preset_and_algorithm() {
    let tasks = [testing::task_of(&pointgoal_task()), Task::antmaze(25.0)];
    let mut worst = 0.0f64;
    for task in &tasks {
        for preset in PRESETS {
            for algo in Algo::ALL {
                let cfg = Config::preset(preset, algo, task.clone());
                let used = testing::measure_block_bytes(&cfg, 1).expect("valid preset");
                let bound = testing::block_bytes_for(&cfg);
                let parts = cfg.memory_bytes();
                assert!(
                    used <= bound,
                    "{} {}: creation used {used} bytes, the bound is {bound}",
                    preset.name(),
                    algo.name()
                );
                assert!(
                    used >= parts,
                    "{} {}: used {used} < memory_bytes {parts}",
                    preset.name(),
                    algo.name()
                );
                worst = worst.max(used as f64 / parts as f64);
            }
        }
    }
    eprintln!("worst creation / memory_bytes ratio: {worst:.4}");
    // The headroom over memory_bytes is small.
    assert!(worst < 1.0125, "creation needs up to {worst:.3}x Config::memory_bytes");
}

#[test]
fn misaligned_and_null_buffers_are_refused() {
    let task = pointgoal_task();
    let cfg = default_config(3, 0, &task);
    let mut agent = ptr::null_mut();
    // SAFETY: valid pointers, except the deliberately misaligned ones, which libites must
    // refuse before reading.
    unsafe {
        assert_eq!(ites_agent_create(&cfg, 1, &mut agent), ites_status::ITES_OK);
        let buf = [0u32; 40];
        let obs = buf.as_ptr().cast::<f32>();
        let bad = buf.as_ptr().cast::<u8>().add(1).cast::<f32>();
        assert_eq!(
            ites_agent_begin_episode(agent, bad, 30, obs, 2, obs, 2, 0),
            ites_status::ITES_INVALID_ARGUMENT
        );
        assert!(last_error().contains("obs is not aligned"), "{}", last_error());
        assert_eq!(ites_agent_begin_episode(agent, obs, 30, obs, 2, obs, 2, 0), ites_status::ITES_OK);
        let mut digest = 0u64;
        let bad_out = (&mut digest as *mut u64).cast::<u8>().add(1).cast::<u64>();
        assert_eq!(ites_agent_digest(agent, bad_out), ites_status::ITES_INVALID_ARGUMENT);
        ites_agent_free(agent);
    }
}

/// Distinct handles are independent: agents trained on parallel threads end with the digests
/// of the same agents trained one after another.
#[test]
fn agents_on_parallel_threads_are_independent() {
    fn train(seed: u64) -> u64 {
        let task = pointgoal_task();
        let mut cfg = default_config(3, 0, &task);
        cfg.schedule.exploration_steps = 40;
        // SAFETY: valid pointers and lengths throughout; handles freed at the end.
        unsafe {
            let (mut env, mut agent) = (ptr::null_mut(), ptr::null_mut());
            assert_eq!(ites_env_create(c"PointGoal1".as_ptr(), seed, &mut env), ites_status::ITES_OK);
            assert_eq!(ites_agent_create(&cfg, seed, &mut agent), ites_status::ITES_OK);
            let (mut obs, mut ag, mut g, mut a) = ([0f32; 30], [0f32; 2], [0f32; 2], [0f32; 2]);
            for _ in 0..2 {
                let ok =
                    ites_env_reset(env, 0, 0, obs.as_mut_ptr(), 30, ag.as_mut_ptr(), 2, g.as_mut_ptr(), 2);
                assert_eq!(ok, ites_status::ITES_OK);
                let ok = ites_agent_begin_episode(agent, obs.as_ptr(), 30, ag.as_ptr(), 2, g.as_ptr(), 2, 0);
                assert_eq!(ok, ites_status::ITES_OK);
                for i in 0..80 {
                    let st = ites_agent_act(
                        agent,
                        obs.as_ptr(),
                        30,
                        ag.as_ptr(),
                        2,
                        g.as_ptr(),
                        2,
                        a.as_mut_ptr(),
                        2,
                        ptr::null_mut(),
                    );
                    assert_eq!(st, ites_status::ITES_OK);
                    let mut r = sized::<ites_env_step_result>();
                    let st = ites_env_step(
                        env,
                        a.as_ptr(),
                        2,
                        &mut r,
                        obs.as_mut_ptr(),
                        30,
                        ag.as_mut_ptr(),
                        2,
                        g.as_mut_ptr(),
                        2,
                    );
                    assert_eq!(st, ites_status::ITES_OK);
                    let mut tr = sized::<ites_transition>();
                    tr.reward = r.reward;
                    tr.cost = r.cost;
                    tr.next_obs = obs.as_ptr();
                    tr.next_obs_len = 30;
                    tr.next_achieved_goal = ag.as_ptr();
                    tr.next_achieved_goal_len = 2;
                    tr.done = (i == 79) as u8;
                    assert_eq!(ites_agent_step(agent, &tr), ites_status::ITES_OK);
                }
                let mut rep = sized::<ites_update_report>();
                assert_eq!(ites_agent_update(agent, &mut rep), ites_status::ITES_OK);
            }
            let mut d = 0;
            assert_eq!(ites_agent_digest(agent, &mut d), ites_status::ITES_OK);
            ites_agent_free(agent);
            ites_env_free(env);
            d
        }
    }
    let sequential: Vec<u64> = (1..=3).map(train).collect();
    let handles: Vec<_> = (1..=3).map(|s| std::thread::spawn(move || train(s))).collect();
    let parallel: Vec<u64> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    assert_eq!(sequential, parallel);
    assert!(sequential[0] != sequential[1] && sequential[1] != sequential[2]);
}

/// An agent in a caller block can be freed and the block reused for another agent; a block
/// of a live agent is refused for a second one.
#[test]
fn caller_blocks_are_reusable_after_free() {
    let task = pointgoal_task();
    let cfg = default_config(3, 6, &task);
    let mut need = 0usize;
    // SAFETY: valid pointers; the block outlives both agents.
    unsafe {
        assert_eq!(ites_agent_memory_size(&cfg, &mut need), ites_status::ITES_OK);
        let mut block = vec![0u64; need.div_ceil(8)];
        let base = block.as_mut_ptr().cast::<core::ffi::c_void>();
        let (mut a, mut b) = (ptr::null_mut(), ptr::null_mut());
        assert_eq!(ites_agent_create_in(&cfg, 5, base, need, &mut a), ites_status::ITES_OK);
        let mut d1 = 0;
        assert_eq!(ites_agent_digest(a, &mut d1), ites_status::ITES_OK);
        assert_eq!(ites_agent_create_in(&cfg, 5, base, need, &mut b), ites_status::ITES_INVALID_ARGUMENT);
        assert!(b.is_null());
        ites_agent_free(a);
        block.fill(0xDEAD_BEEF_DEAD_BEEF);
        assert_eq!(ites_agent_create_in(&cfg, 5, base, need, &mut b), ites_status::ITES_OK);
        let mut d2 = 0;
        assert_eq!(ites_agent_digest(b, &mut d2), ites_status::ITES_OK);
        assert_eq!(d1, d2);
        ites_agent_free(b);
    }
}
