//! Rust-side tests of the C ABI (unit tests, so libites' allocator is the test binary's
//! allocator): versions against `Cargo.toml` and the header, the block-size bound for every
//! preset and algorithm, misaligned buffers, configuration round trips, and independent
//! handles on parallel threads.

use std::ffi::CStr;
use std::ptr;

use crate::abi_enum::{AbiEnum, KernelEnum};
use crate::testing;
use crate::*;
use ites_algo::*;
use ites_preset::*;
use kernel::ites::config::{IntrinsicReward, WmSchedule};
use kernel::ites::{Algo, Config, Mode, Preset, Task};

const TRAIN: u32 = ites_mode::ITES_MODE_TRAIN as u32;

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
    let mut seen = std::collections::BTreeSet::new();
    for &s in ites_status::ALL {
        // SAFETY: static NUL-terminated strings.
        let text = unsafe { CStr::from_ptr(ites_status_str(s as u32)) }.to_str().unwrap();
        assert_ne!(text, "unknown status", "{s:?}");
        assert!(seen.insert(text), "duplicate description {text}");
        assert!(s == ites_status::ITES_OK || (s as u32) >> 16 == 0x1D75, "{s:?} outside the ites range");
    }
    for v in [1, 0x1D75_0000, 0x1D75_0014, u32::MAX] {
        // SAFETY: a static NUL-terminated string.
        assert_eq!(unsafe { CStr::from_ptr(ites_status_str(v)) }.to_str(), Ok("unknown status"));
    }
}

/// Checks one C enum against its pinned values: `pins` lists every value with its number
/// (and what it means), each number maps to its value and back, the header declares the
/// same number, and numbers outside the list are unknown.
fn check_pins<E: AbiEnum + core::fmt::Debug + PartialEq, M>(
    pins: &[(E, u32, M)],
    header: &str,
    means: impl Fn(E, &M),
) {
    assert_eq!(E::ALL.len(), pins.len(), "{}: every value is pinned", E::C_NAME);
    let mut numbers = std::collections::BTreeSet::new();
    for (v, n, m) in pins {
        assert!(numbers.insert(*n), "{}: {n} is pinned twice", E::C_NAME);
        assert_eq!(v.code(), *n, "{v:?}");
        assert_eq!(E::from_code(*n), Some(*v), "{} {n}", E::C_NAME);
        let line = format!("  {v:?} = {n},\n");
        assert!(header.contains(&line), "include/ites.h lacks `{}`", line.trim());
        means(*v, m);
    }
    let max = numbers.last().copied().unwrap_or(0);
    for unknown in [max + 1, max + 2, u32::MAX] {
        if !numbers.contains(&unknown) {
            assert_eq!(E::from_code(unknown), None, "{} {unknown}", E::C_NAME);
        }
    }
}

/// The same for a C enum that names a kernel enum: each value means its kernel value, and
/// the kernel value maps back to it.
fn check_kernel_pins<E>(pins: &[(E, u32, E::Kernel)], header: &str)
where
    E: KernelEnum + core::fmt::Debug + PartialEq,
    E::Kernel: Copy + core::fmt::Debug + PartialEq,
{
    check_pins(pins, header, |v, k| {
        assert_eq!(v.to_kernel(), *k, "{v:?}");
        assert_eq!(E::from_kernel(*k), v, "{k:?}");
    });
    for (i, (_, _, k)) in pins.iter().enumerate() {
        assert!(!pins[..i].iter().any(|(_, _, x)| x == k), "{k:?} has two C values");
    }
}

/// Every value of every C enum is pinned to its number: hosts compiled against any earlier
/// header depend on them, so these numbers never change. Unknown values are refused with
/// the documented status and message.
#[test]
fn every_c_enum_value_is_pinned() {
    use ites_status::*;
    let header = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../include/ites.h"))
        .expect("include/ites.h");
    check_pins(
        &[
            (ITES_OK, 0, "ok"),
            (ITES_NULL_ARGUMENT, 0x1D75_0001, "null argument"),
            (ITES_WRONG_LENGTH, 0x1D75_0002, "wrong length"),
            (ITES_NON_FINITE, 0x1D75_0003, "non-finite value"),
            (ITES_INVALID_CONFIG, 0x1D75_0004, "invalid configuration"),
            (ITES_INVALID_ARGUMENT, 0x1D75_0005, "invalid argument"),
            (ITES_BAD_STATE, 0x1D75_0006, "bad state"),
            (ITES_STRUCT_SIZE, 0x1D75_0007, "wrong struct size"),
            (ITES_BUFFER_TOO_SMALL, 0x1D75_0008, "buffer too small"),
            (ITES_POISONED, 0x1D75_0009, "poisoned handle"),
            (ITES_PANIC, 0x1D75_000A, "panic"),
            (ITES_UNKNOWN_NAME, 0x1D75_000B, "unknown name"),
            (ITES_RESOURCE_LIMIT, 0x1D75_000C, "resource limit"),
            (ITES_OUT_OF_RANGE, 0x1D75_000D, "value out of range"),
            (ITES_OUT_OF_MEMORY, 0x1D75_000E, "out of memory"),
            (ITES_BAD_CHECKPOINT, 0x1D75_000F, "bad checkpoint"),
            (ITES_VERSION_MISMATCH, 0x1D75_0010, "format version mismatch"),
            (ITES_CONFIG_MISMATCH, 0x1D75_0011, "configuration mismatch"),
            (ITES_WRONG_KIND, 0x1D75_0012, "wrong file kind"),
            (ITES_IO_ERROR, 0x1D75_0013, "i/o error"),
        ],
        &header,
        |s, text| {
            // SAFETY: a static NUL-terminated string.
            assert_eq!(unsafe { CStr::from_ptr(ites_status_str(s as u32)) }.to_str(), Ok(*text));
        },
    );
    check_kernel_pins(
        &[
            (ITES_PRESET_ANTMAZE, 0, Preset::AntMaze),
            (ITES_PRESET_PUSHER, 1, Preset::Pusher),
            (ITES_PRESET_SAFETY_GYM, 2, Preset::SafetyGym),
            (ITES_PRESET_TINY, 3, Preset::Tiny),
            (ITES_PRESET_SMALL, 4, Preset::Small),
            (ITES_PRESET_SAFETY_GYM_SMALL, 5, Preset::SafetyGymSmall),
        ],
        &header,
    );
    check_kernel_pins(
        &[
            (ITES_ALGO_ITES, 0, Algo::Ites),
            (ITES_ALGO_HRAC, 1, Algo::Hrac),
            (ITES_ALGO_HRAC_LAG, 2, Algo::HracLag),
            (ITES_ALGO_ITES_NO_LLS, 3, Algo::ItesNoLls),
            (ITES_ALGO_ITES_NO_HLS, 4, Algo::ItesNoHls),
            (ITES_ALGO_ITES_NO_QCH, 5, Algo::ItesNoQch),
            (ITES_ALGO_TD3_LAG, 6, Algo::Td3Lag),
            (ITES_ALGO_TD3_IMG, 7, Algo::Td3Img),
        ],
        &header,
    );
    check_kernel_pins(
        &[(ites_mode::ITES_MODE_TRAIN, 0, Mode::Train), (ites_mode::ITES_MODE_EVAL, 1, Mode::Eval)],
        &header,
    );
    check_kernel_pins(
        &[
            (ites_intrinsic_reward::ITES_REWARD_DISTANCE, 0, IntrinsicReward::Distance),
            (
                ites_intrinsic_reward::ITES_REWARD_SQUARED_DISTANCE_ACTION_PENALTY,
                1,
                IntrinsicReward::SquaredDistanceActionPenalty,
            ),
        ],
        &header,
    );
    check_pins(
        &[(ites_wm_schedule::ITES_WM_BUDGET, 0, ()), (ites_wm_schedule::ITES_WM_REFERENCE, 1, ())],
        &header,
        |_, _| {},
    );
    // Every kernel preset and algorithm has a C value.
    for p in Preset::ALL {
        assert_eq!(ites_preset::from_kernel(p).to_kernel(), p);
    }
    for a in Algo::ALL {
        assert_eq!(ites_algo::from_kernel(a).to_kernel(), a);
    }
}

/// The names of the presets and algorithms give their C values; unknown names and values are
/// refused with the documented statuses and messages.
#[test]
fn c_enum_values_by_name_and_unknown_values() {
    let mut out = u32::MAX;
    for &p in ites_preset::ALL {
        let name = std::ffi::CString::new(p.to_kernel().name()).unwrap();
        // SAFETY: a NUL-terminated name and a writable out.
        assert_eq!(unsafe { ites_preset_from_name(name.as_ptr(), &mut out) }, ites_status::ITES_OK);
        assert_eq!(out, p as u32);
    }
    // SAFETY: as above.
    assert_eq!(unsafe { ites_preset_from_name(c"SafetyGym".as_ptr(), &mut out) }, ites_status::ITES_OK);
    assert_eq!(out, ITES_PRESET_SAFETY_GYM as u32);
    for &a in ites_algo::ALL {
        let name = std::ffi::CString::new(a.to_kernel().name().to_ascii_uppercase()).unwrap();
        // SAFETY: as above.
        assert_eq!(unsafe { ites_algo_from_name(name.as_ptr(), &mut out) }, ites_status::ITES_OK);
        assert_eq!(out, a as u32);
    }
    // SAFETY: as above.
    unsafe {
        assert_eq!(ites_preset_from_name(c"huge".as_ptr(), &mut out), ites_status::ITES_UNKNOWN_NAME);
        assert_eq!(ites_algo_from_name(c"sac".as_ptr(), &mut out), ites_status::ITES_UNKNOWN_NAME);
        // Bytes that are not UTF-8 name nothing either (and leave `out` alone).
        let latin1 = c"ites\xe9";
        out = 77;
        assert_eq!(ites_algo_from_name(latin1.as_ptr(), &mut out), ites_status::ITES_UNKNOWN_NAME);
        assert_eq!(ites_preset_from_name(latin1.as_ptr(), &mut out), ites_status::ITES_UNKNOWN_NAME);
        let mut env = ptr::null_mut();
        assert_eq!(ites_env_create(latin1.as_ptr(), 1, &mut env), ites_status::ITES_UNKNOWN_NAME);
        assert!(env.is_null() && out == 77);
        assert_eq!(last_error(), "name is not UTF-8, so it names nothing");
    }

    let task = pointgoal_task();
    let (preset, algo) = (ITES_PRESET_TINY as u32, ITES_ALGO_ITES as u32);
    let mut c = sized::<ites_config>();
    // SAFETY: valid pointers.
    unsafe {
        assert_eq!(ites_config_default(6, algo, &task, &mut c), ites_status::ITES_INVALID_ARGUMENT);
        assert_eq!(last_error(), "preset: 6 is not an ites_preset");
        assert_eq!(ites_config_default(preset, 8, &task, &mut c), ites_status::ITES_INVALID_ARGUMENT);
        assert_eq!(last_error(), "algo: 8 is not an ites_algo");
    }
    let good = default_config(preset, algo, &task);
    let refused = |f: &dyn Fn(&mut ites_config), message: &str| {
        let mut c = good;
        f(&mut c);
        // SAFETY: a readable config.
        assert_eq!(unsafe { ites_config_validate(&c) }, ites_status::ITES_INVALID_CONFIG);
        assert_eq!(last_error(), message);
    };
    refused(&|c| c.preset = 6, "config.preset: 6 is not an ites_preset");
    refused(&|c| c.algo = u32::MAX, "config.algo: 4294967295 is not an ites_algo");
    refused(&|c| c.controller.reward = 2, "config.controller.reward: 2 is not an ites_intrinsic_reward");
    refused(&|c| c.world_model.schedule = 2, "config.world_model.schedule: 2 is not an ites_wm_schedule");
    for schedule in ites_wm_schedule::ALL {
        let mut c = good;
        c.world_model.schedule = *schedule as u32;
        let k = testing::config_of(&c).unwrap();
        let budget = matches!(k.world_model.schedule, WmSchedule::Budget { .. });
        assert_eq!(budget, *schedule == ites_wm_schedule::ITES_WM_BUDGET);
    }

    // SAFETY: valid pointers and lengths; the handles are freed at the end.
    unsafe {
        let (mut env, mut agent) = (ptr::null_mut(), ptr::null_mut());
        assert_eq!(ites_env_create(c"PointGoal1".as_ptr(), 1, &mut env), ites_status::ITES_OK);
        assert_eq!(ites_agent_create(&good, 1, &mut agent), ites_status::ITES_OK);
        let (mut obs, mut ag, mut g) = ([0f32; 30], [0f32; 2], [0f32; 2]);
        let st = ites_env_reset(env, 2, 0, obs.as_mut_ptr(), 30, ag.as_mut_ptr(), 2, g.as_mut_ptr(), 2);
        assert_eq!(st, ites_status::ITES_INVALID_ARGUMENT);
        assert_eq!(last_error(), "mode: 2 is not an ites_mode");
        let st = ites_env_reset(env, TRAIN, 0, obs.as_mut_ptr(), 30, ag.as_mut_ptr(), 2, g.as_mut_ptr(), 2);
        assert_eq!(st, ites_status::ITES_OK);
        let st = ites_agent_begin_episode(agent, obs.as_ptr(), 30, ag.as_ptr(), 2, g.as_ptr(), 2, 2);
        assert_eq!(st, ites_status::ITES_INVALID_ARGUMENT);
        assert_eq!(last_error(), "mode: 2 is not an ites_mode");
        ites_agent_free(agent);
        ites_env_free(env);
    }
}

/// `ites_config_default` then the conversion back gives exactly the kernel's preset, for
/// every preset and algorithm: the C struct loses nothing.
#[test]
fn default_config_round_trips_to_the_kernel_preset() {
    let task = pointgoal_task();
    for &p in ites_preset::ALL {
        let preset = p.to_kernel();
        for &a in ites_algo::ALL {
            let algo = a.to_kernel();
            let c = default_config(p as u32, a as u32, &task);
            assert_eq!((c.preset, c.algo), (p as u32, a as u32));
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
        for preset in Preset::ALL {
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
    let cfg = default_config(ITES_PRESET_TINY as u32, ITES_ALGO_ITES as u32, &task);
    let mut agent = ptr::null_mut();
    // SAFETY: valid pointers, except the deliberately misaligned ones, which libites must
    // refuse before reading.
    unsafe {
        assert_eq!(ites_agent_create(&cfg, 1, &mut agent), ites_status::ITES_OK);
        let buf = [0u32; 40];
        let obs = buf.as_ptr().cast::<f32>();
        let bad = buf.as_ptr().cast::<u8>().add(1).cast::<f32>();
        assert_eq!(
            ites_agent_begin_episode(agent, bad, 30, obs, 2, obs, 2, TRAIN),
            ites_status::ITES_INVALID_ARGUMENT
        );
        assert!(last_error().contains("obs is not aligned"), "{}", last_error());
        assert_eq!(ites_agent_begin_episode(agent, obs, 30, obs, 2, obs, 2, TRAIN), ites_status::ITES_OK);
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
        let mut cfg = default_config(ITES_PRESET_TINY as u32, ITES_ALGO_ITES as u32, &task);
        cfg.schedule.exploration_steps = 40;
        // SAFETY: valid pointers and lengths throughout; handles freed at the end.
        unsafe {
            let (mut env, mut agent) = (ptr::null_mut(), ptr::null_mut());
            assert_eq!(ites_env_create(c"PointGoal1".as_ptr(), seed, &mut env), ites_status::ITES_OK);
            assert_eq!(ites_agent_create(&cfg, seed, &mut agent), ites_status::ITES_OK);
            let (mut obs, mut ag, mut g, mut a) = ([0f32; 30], [0f32; 2], [0f32; 2], [0f32; 2]);
            for _ in 0..2 {
                let ok = ites_env_reset(
                    env,
                    TRAIN,
                    0,
                    obs.as_mut_ptr(),
                    30,
                    ag.as_mut_ptr(),
                    2,
                    g.as_mut_ptr(),
                    2,
                );
                assert_eq!(ok, ites_status::ITES_OK);
                let ok =
                    ites_agent_begin_episode(agent, obs.as_ptr(), 30, ag.as_ptr(), 2, g.as_ptr(), 2, TRAIN);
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
    let cfg = default_config(ITES_PRESET_TINY as u32, ITES_ALGO_TD3_LAG as u32, &task);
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

/// `ites_config_schedule_for_steps` gives the schedule `ites train` uses for a budget, and
/// changes nothing else.
#[test]
fn schedule_for_steps_is_the_cli_schedule() {
    let task = pointgoal_task();
    let mut c = default_config(ITES_PRESET_SAFETY_GYM as u32, ITES_ALGO_ITES as u32, &task);
    let before = testing::config_of(&c).unwrap();
    // SAFETY: a valid, writable config.
    assert_eq!(unsafe { ites_config_schedule_for_steps(&mut c, 20_000) }, ites_status::ITES_OK);
    let mut want = before.clone();
    want.scale_schedule_to(20_000);
    assert_eq!(testing::config_of(&c).as_ref(), Ok(&want));
    let s = &c.schedule;
    assert_eq!(
        (s.exploration_steps, s.pretrain_rounds, s.eval_every_steps, s.eval_episodes),
        (2_000, 5, 3_333, 10)
    );
    assert_ne!(before.schedule, want.schedule);
    // An invalid configuration is refused and left as it was.
    c.controller.td3.gamma = 2.0;
    let copy = c;
    // SAFETY: as above.
    assert_eq!(unsafe { ites_config_schedule_for_steps(&mut c, 100) }, ites_status::ITES_INVALID_CONFIG);
    assert_eq!(format!("{copy:?}"), format!("{c:?}"));
}
