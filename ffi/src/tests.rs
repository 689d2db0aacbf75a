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
    for v in [1, 0x1D75_0000, 0x1D75_0015, u32::MAX] {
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
            (ITES_DIVERGED, 0x1D75_0014, "update diverged"),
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

/// A reset or a step refused for a misaligned out-buffer leaves the environment as it was:
/// the buffers are checked before the environment moves (found by the `abi` fuzz target: the
/// alignment was checked when the state was copied out, after the reset).
#[test]
fn env_calls_refused_for_misaligned_buffers_change_nothing() {
    // SAFETY: valid pointers, except the deliberately misaligned ones, which libites must
    // refuse before writing.
    unsafe {
        let (mut env, mut twin) = (ptr::null_mut(), ptr::null_mut());
        assert_eq!(ites_env_create(c"PointGoal1".as_ptr(), 7, &mut env), ites_status::ITES_OK);
        assert_eq!(ites_env_create(c"PointGoal1".as_ptr(), 7, &mut twin), ites_status::ITES_OK);
        let mut buf = [0u32; 40];
        let bad = buf.as_mut_ptr().cast::<u8>().add(1).cast::<f32>();
        let (mut o, mut ag, mut g) = ([0f32; 30], [0f32; 2], [0f32; 2]);
        let (mut o2, mut ag2, mut g2) = ([0f32; 30], [0f32; 2], [0f32; 2]);
        for (i, (po, pa, pg)) in [
            (bad, ag.as_mut_ptr(), g.as_mut_ptr()),
            (o.as_mut_ptr(), bad, g.as_mut_ptr()),
            (o.as_mut_ptr(), ag.as_mut_ptr(), bad),
        ]
        .into_iter()
        .enumerate()
        {
            let st = ites_env_reset(env, TRAIN, 0, po, 30, pa, 2, pg, 2);
            assert_eq!(st, ites_status::ITES_INVALID_ARGUMENT, "buffer {i}");
            assert!(last_error().contains("is not aligned"), "{}", last_error());
        }
        let st = ites_env_reset(env, TRAIN, 0, o.as_mut_ptr(), 30, ag.as_mut_ptr(), 2, g.as_mut_ptr(), 2);
        assert_eq!(st, ites_status::ITES_OK);
        let st = ites_env_reset(twin, TRAIN, 0, o2.as_mut_ptr(), 30, ag2.as_mut_ptr(), 2, g2.as_mut_ptr(), 2);
        assert_eq!(st, ites_status::ITES_OK);
        assert_eq!((o, ag, g), (o2, ag2, g2), "a refused reset moved the environment");
        let action = [0.5f32, -0.25];
        let mut r: ites_env_step_result = sized();
        let st =
            ites_env_step(env, action.as_ptr(), 2, &mut r, bad, 30, ptr::null_mut(), 0, ptr::null_mut(), 0);
        assert_eq!(st, ites_status::ITES_INVALID_ARGUMENT);
        let mut r2: ites_env_step_result = sized();
        for (e, r, o, ag, g) in
            [(env, &mut r, &mut o, &mut ag, &mut g), (twin, &mut r2, &mut o2, &mut ag2, &mut g2)]
        {
            let st = ites_env_step(
                e,
                action.as_ptr(),
                2,
                r,
                o.as_mut_ptr(),
                30,
                ag.as_mut_ptr(),
                2,
                g.as_mut_ptr(),
                2,
            );
            assert_eq!(st, ites_status::ITES_OK);
        }
        assert_eq!(
            (o, ag, g, r.reward.to_bits()),
            (o2, ag2, g2, r2.reward.to_bits()),
            "a refused step moved the environment"
        );
        ites_env_free(env);
        ites_env_free(twin);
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

// --- Checkpoints and policies ---------------------------------------------------------------

const EVAL: u32 = ites_mode::ITES_MODE_EVAL as u32;

/// A built-in PointGoal1 and its state buffers, driven through the C ABI.
struct Sim {
    env: *mut ites_env,
    obs: [f32; 30],
    ag: [f32; 2],
    g: [f32; 2],
}

impl Sim {
    fn new(seed: u64) -> Sim {
        let mut env = ptr::null_mut();
        // SAFETY: valid arguments; freed in Drop.
        assert_eq!(unsafe { ites_env_create(c"PointGoal1".as_ptr(), seed, &mut env) }, ites_status::ITES_OK);
        Sim { env, obs: [0.0; 30], ag: [0.0; 2], g: [0.0; 2] }
    }

    /// Runs one episode of `steps` steps of `agent` (training: then its update); returns the
    /// action bytes.
    fn episode(&mut self, agent: *mut ites_agent, mode: u32, steps: usize) -> Vec<u8> {
        let mut bytes = Vec::new();
        // SAFETY: valid pointers and lengths; a live agent.
        unsafe {
            let (o, a, g) = (self.obs.as_mut_ptr(), self.ag.as_mut_ptr(), self.g.as_mut_ptr());
            assert_eq!(ites_env_reset(self.env, mode, 0, o, 30, a, 2, g, 2), ites_status::ITES_OK);
            let st = ites_agent_begin_episode(agent, o, 30, a, 2, g, 2, mode);
            assert_eq!(st, ites_status::ITES_OK, "{}", last_error());
            for i in 0..steps {
                let mut act = [0f32; 2];
                let (o, a, g) = (self.obs.as_ptr(), self.ag.as_ptr(), self.g.as_ptr());
                let st = ites_agent_act(agent, o, 30, a, 2, g, 2, act.as_mut_ptr(), 2, ptr::null_mut());
                assert_eq!(st, ites_status::ITES_OK, "{}", last_error());
                act.iter().for_each(|v| bytes.extend_from_slice(&v.to_bits().to_le_bytes()));
                let mut r = sized::<ites_env_step_result>();
                let (o, a, g) = (self.obs.as_mut_ptr(), self.ag.as_mut_ptr(), self.g.as_mut_ptr());
                let st = ites_env_step(self.env, act.as_ptr(), 2, &mut r, o, 30, a, 2, g, 2);
                assert_eq!(st, ites_status::ITES_OK);
                let mut tr = sized::<ites_transition>();
                tr.reward = r.reward;
                tr.cost = r.cost;
                tr.next_obs = self.obs.as_ptr();
                tr.next_obs_len = 30;
                tr.next_achieved_goal = self.ag.as_ptr();
                tr.next_achieved_goal_len = 2;
                tr.done = (i + 1 == steps) as u8;
                assert_eq!(ites_agent_step(agent, &tr), ites_status::ITES_OK, "{}", last_error());
            }
            if mode == TRAIN {
                let mut rep = sized::<ites_update_report>();
                assert_eq!(ites_agent_update(agent, &mut rep), ites_status::ITES_OK);
            }
        }
        bytes
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        // SAFETY: the env from `new`.
        unsafe { ites_env_free(self.env) };
    }
}

/// The tiny ITES configuration of these tests: a short warm-up, so two episodes train.
fn ckpt_config() -> ites_config {
    let mut c = default_config(ITES_PRESET_TINY as u32, ITES_ALGO_ITES as u32, &pointgoal_task());
    c.schedule.exploration_steps = 40;
    c
}

fn new_agent(cfg: &ites_config, seed: u64) -> *mut ites_agent {
    let mut a = ptr::null_mut();
    // SAFETY: valid pointers.
    assert_eq!(unsafe { ites_agent_create(cfg, seed, &mut a) }, ites_status::ITES_OK);
    a
}

/// An agent trained for two episodes of 60 steps (warm-up, then learning).
fn trained_agent(seed: u64) -> *mut ites_agent {
    let a = new_agent(&ckpt_config(), seed);
    let mut sim = Sim::new(seed);
    sim.episode(a, TRAIN, 60);
    sim.episode(a, TRAIN, 60);
    a
}

fn digest(a: *const ites_agent) -> u64 {
    let mut d = 0;
    // SAFETY: a live agent.
    assert_eq!(unsafe { ites_agent_digest(a, &mut d) }, ites_status::ITES_OK);
    d
}

/// The agent's checkpoint through the buffer API (asking the size first).
fn checkpoint_of(a: *const ites_agent) -> Vec<u8> {
    let mut n = 0;
    // SAFETY: a live agent; a buffer of the size asked.
    unsafe {
        assert_eq!(ites_agent_save_checkpoint(a, ptr::null_mut(), 0, &mut n), ites_status::ITES_OK);
        let mut buf = vec![0u8; n];
        let mut w = 0;
        let st = ites_agent_save_checkpoint(a, buf.as_mut_ptr().cast(), n, &mut w);
        assert_eq!(st, ites_status::ITES_OK, "{}", last_error());
        assert_eq!(w, n);
        buf
    }
}

fn policy_of(a: *const ites_agent) -> Vec<u8> {
    let mut n = 0;
    // SAFETY: as above.
    unsafe {
        assert_eq!(ites_agent_save_policy(a, ptr::null_mut(), 0, &mut n), ites_status::ITES_OK);
        let mut buf = vec![0u8; n];
        let mut w = 0;
        assert_eq!(ites_agent_save_policy(a, buf.as_mut_ptr().cast(), n, &mut w), ites_status::ITES_OK);
        assert_eq!(w, n);
        buf
    }
}

fn scratch_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("ites-ffi-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn c_path(p: &std::path::Path) -> std::ffi::CString {
    use std::os::unix::ffi::OsStrExt;
    std::ffi::CString::new(p.as_os_str().as_bytes()).unwrap()
}

/// A sentinel for out-pointers that must stay untouched.
fn sentinel() -> *mut ites_agent {
    ptr::NonNull::<ites_agent>::dangling().as_ptr()
}

/// Steps every agent of `agents` with the same inputs (the environment follows the first
/// one's action); checks that their actions are the same bits; at the episode's end, updates
/// them all.
fn lockstep(agents: &[*mut ites_agent], sim: &mut Sim, done: bool) {
    // SAFETY: valid pointers and lengths; live agents.
    unsafe {
        let mut first = [0f32; 2];
        for (k, &x) in agents.iter().enumerate() {
            let mut act = [0f32; 2];
            let (o, ag, g) = (sim.obs.as_ptr(), sim.ag.as_ptr(), sim.g.as_ptr());
            let st = ites_agent_act(x, o, 30, ag, 2, g, 2, act.as_mut_ptr(), 2, ptr::null_mut());
            assert_eq!(st, ites_status::ITES_OK, "{}", last_error());
            if k == 0 {
                first = act;
            }
            assert_eq!(act.map(f32::to_bits), first.map(f32::to_bits), "agent {k} acts differently");
        }
        let mut r = sized::<ites_env_step_result>();
        let (o, ag, g) = (sim.obs.as_mut_ptr(), sim.ag.as_mut_ptr(), sim.g.as_mut_ptr());
        assert_eq!(
            ites_env_step(sim.env, first.as_ptr(), 2, &mut r, o, 30, ag, 2, g, 2),
            ites_status::ITES_OK
        );
        let mut tr = sized::<ites_transition>();
        tr.reward = r.reward;
        tr.cost = r.cost;
        tr.next_obs = sim.obs.as_ptr();
        tr.next_obs_len = 30;
        tr.next_achieved_goal = sim.ag.as_ptr();
        tr.next_achieved_goal_len = 2;
        tr.done = done as u8;
        for &x in agents {
            assert_eq!(ites_agent_step(x, &tr), ites_status::ITES_OK);
            if done {
                let mut rep = sized::<ites_update_report>();
                assert_eq!(ites_agent_update(x, &mut rep), ites_status::ITES_OK);
                assert!(rep.ran);
            }
        }
    }
}

/// A checkpoint taken mid-episode comes back through buffers and files, on the heap and by
/// loading into an agent of the same configuration (made with another seed): the same bytes,
/// and training continues with the same actions and digests as the agent that was saved.
#[test]
fn checkpoints_round_trip_and_training_continues_bit_for_bit() {
    let cfg = ckpt_config();
    let a = new_agent(&cfg, 3);
    let mut sim = Sim::new(3);
    sim.episode(a, TRAIN, 60);
    sim.episode(a, TRAIN, 60);
    // SAFETY: valid pointers and lengths.
    unsafe {
        let (o, ag, g) = (sim.obs.as_mut_ptr(), sim.ag.as_mut_ptr(), sim.g.as_mut_ptr());
        assert_eq!(ites_env_reset(sim.env, TRAIN, 0, o, 30, ag, 2, g, 2), ites_status::ITES_OK);
        assert_eq!(ites_agent_begin_episode(a, o, 30, ag, 2, g, 2, TRAIN), ites_status::ITES_OK);
    }
    // Saved 25 steps into the third episode.
    for _ in 0..25 {
        lockstep(&[a], &mut sim, false);
    }
    let (bytes, saved) = (checkpoint_of(a), digest(a));
    let mut size = 0;
    // SAFETY: valid pointers.
    assert_eq!(unsafe { ites_agent_checkpoint_size(a, &mut size) }, ites_status::ITES_OK);
    assert_eq!(size, bytes.len());
    assert_eq!(checkpoint_of(a), bytes, "saving is deterministic and changes nothing");
    assert_eq!(digest(a), saved);

    let dir = scratch_dir("roundtrip");
    let file = c_path(&dir.join("a.ckpt"));
    let (mut b, mut c, d) = (ptr::null_mut(), ptr::null_mut(), new_agent(&cfg, 99));
    // SAFETY: valid pointers; the handles are freed at the end.
    unsafe {
        assert_eq!(ites_agent_save_checkpoint_file(a, file.as_ptr()), ites_status::ITES_OK);
        assert_eq!(std::fs::read(dir.join("a.ckpt")).unwrap(), bytes, "the file holds the buffer's bytes");
        let st = ites_agent_create_from_checkpoint(bytes.as_ptr().cast(), bytes.len(), &mut b);
        assert_eq!(st, ites_status::ITES_OK, "{}", last_error());
        assert_eq!(ites_agent_create_from_checkpoint_file(file.as_ptr(), &mut c), ites_status::ITES_OK);
        assert_ne!(digest(d), digest(a));
        assert_eq!(ites_agent_load_checkpoint_file(d, file.as_ptr()), ites_status::ITES_OK);
        let mut is_policy = true;
        assert_eq!(ites_agent_is_policy(b, &mut is_policy), ites_status::ITES_OK);
        assert!(!is_policy);
    }
    for x in [b, c, d] {
        assert_eq!(digest(x), digest(a));
        assert_eq!(checkpoint_of(x), bytes, "the loaded agent saves the same bytes");
    }
    // The rest of the episode (its end trains) and one more episode, in lockstep.
    let all = [a, b, c, d];
    for i in 0..35 {
        lockstep(&all, &mut sim, i == 34);
    }
    // SAFETY: valid pointers and lengths.
    unsafe {
        let (o, ag, g) = (sim.obs.as_mut_ptr(), sim.ag.as_mut_ptr(), sim.g.as_mut_ptr());
        assert_eq!(ites_env_reset(sim.env, TRAIN, 0, o, 30, ag, 2, g, 2), ites_status::ITES_OK);
        for x in all {
            assert_eq!(ites_agent_begin_episode(x, o, 30, ag, 2, g, 2, TRAIN), ites_status::ITES_OK);
        }
    }
    for i in 0..60 {
        lockstep(&all, &mut sim, i == 59);
    }
    let d0 = digest(a);
    assert_ne!(d0, saved, "the continuation trained");
    for x in all {
        assert_eq!(digest(x), d0);
    }
    std::fs::remove_dir_all(&dir).unwrap();
    // SAFETY: live handles, not used again.
    unsafe {
        for x in all {
            ites_agent_free(x);
        }
    }
}

/// The size convention of the image writers: `len == 0` asks the size; a buffer one byte too
/// small gets nothing and `*written` the size needed; NULLs and misaligned out-pointers are
/// refused with `*written` untouched.
#[test]
fn checkpoint_and_policy_buffers_follow_the_size_convention() {
    let a = trained_agent(4);
    type Save =
        unsafe extern "C" fn(*const ites_agent, *mut core::ffi::c_void, usize, *mut usize) -> ites_status;
    for (what, save) in
        [("checkpoint", ites_agent_save_checkpoint as Save), ("policy", ites_agent_save_policy)]
    {
        // SAFETY: valid pointers and lengths, except the deliberately bad ones.
        unsafe {
            let mut n = 0;
            assert_eq!(save(a, ptr::null_mut(), 0, &mut n), ites_status::ITES_OK);
            assert!(n > 64, "{what}: {n} bytes");
            let mut buf = vec![0xA5u8; n + 7];
            let mut w = 0;
            assert_eq!(save(a, buf.as_mut_ptr().cast(), n - 1, &mut w), ites_status::ITES_BUFFER_TOO_SMALL);
            assert_eq!(w, n, "{what}: *written is the size needed");
            assert!(buf.iter().all(|&b| b == 0xA5), "{what}: nothing written into a small buffer");
            assert!(last_error().contains(&format!("needs {n}")), "{what}: {}", last_error());
            w = 77;
            assert_eq!(save(a, buf.as_mut_ptr().cast(), n, ptr::null_mut()), ites_status::ITES_NULL_ARGUMENT);
            assert_eq!(save(a, ptr::null_mut(), n, &mut w), ites_status::ITES_NULL_ARGUMENT);
            assert_eq!(last_error(), "buf is NULL");
            assert_eq!(
                save(ptr::null(), buf.as_mut_ptr().cast(), n, &mut w),
                ites_status::ITES_NULL_ARGUMENT
            );
            assert_eq!(last_error(), "agent is NULL");
            let mut words = [0usize; 2];
            let bad = words.as_mut_ptr().cast::<u8>().add(1).cast::<usize>();
            assert_eq!(save(a, buf.as_mut_ptr().cast(), n, bad), ites_status::ITES_INVALID_ARGUMENT);
            assert_eq!(words, [0, 0]);
            assert!(buf.iter().all(|&b| b == 0xA5), "{what}: nothing written on a refused call");
            assert_eq!(w, 77, "{what}: *written untouched on the other failures");
            // A larger buffer: the image at its start, the rest untouched.
            assert_eq!(save(a, buf.as_mut_ptr().cast(), n + 7, &mut w), ites_status::ITES_OK);
            assert_eq!(w, n);
            assert_eq!(&buf[..8], b"ITESCKPT");
            assert!(buf[n..].iter().all(|&b| b == 0xA5));
        }
    }
    // SAFETY: NULL arguments only.
    unsafe {
        let mut n = 5usize;
        assert_eq!(ites_agent_checkpoint_size(a, ptr::null_mut()), ites_status::ITES_NULL_ARGUMENT);
        assert_eq!(ites_agent_checkpoint_size(ptr::null(), &mut n), ites_status::ITES_NULL_ARGUMENT);
        assert_eq!(n, 5);
        let mut b = false;
        assert_eq!(ites_agent_is_policy(ptr::null(), &mut b), ites_status::ITES_NULL_ARGUMENT);
        assert_eq!(ites_agent_is_policy(a, ptr::null_mut()), ites_status::ITES_NULL_ARGUMENT);
        ites_agent_free(a);
    }
}

/// Truncated, flipped, foreign and mistyped files get their documented statuses, the agent
/// they were loaded into is unchanged (digest and checkpoint bytes), and a failed creation
/// leaves `*out` alone.
#[test]
fn hostile_checkpoints_get_their_statuses_and_change_nothing() {
    use ites_status::*;
    let a = trained_agent(5);
    let good = checkpoint_of(a);
    let policy = policy_of(a);
    let target = new_agent(&ckpt_config(), 6);
    let (before, before_bytes) = (digest(target), checkpoint_of(target));
    // Another configuration: a longer warm-up.
    let mut other_cfg = ckpt_config();
    other_cfg.schedule.exploration_steps = 41;
    let other = new_agent(&other_cfg, 5);
    let foreign = checkpoint_of(other);

    let load = |bytes: &[u8]| -> ites_status {
        // SAFETY: a live agent and a readable buffer.
        unsafe { ites_agent_load_checkpoint(target, bytes.as_ptr().cast(), bytes.len()) }
    };
    let create = |bytes: &[u8]| -> ites_status {
        let mut out = sentinel();
        // SAFETY: a readable buffer and a writable out.
        let st = unsafe { ites_agent_create_from_checkpoint(bytes.as_ptr().cast(), bytes.len(), &mut out) };
        assert_eq!(out, sentinel(), "*out written on failure");
        st
    };
    let mut cuts = vec![0, 1, 8, 63, 64, 65, good.len() / 2, good.len() - 1];
    cuts.extend((0..good.len()).step_by(good.len() / 37 + 1));
    for cut in cuts {
        assert_eq!(load(&good[..cut]), ITES_BAD_CHECKPOINT, "cut at {cut}");
        assert!(last_error().starts_with("checkpoint: "), "{}", last_error());
    }
    assert_eq!(create(&good[..good.len() - 1]), ITES_BAD_CHECKPOINT);
    assert!(last_error().contains("truncated"), "{}", last_error());
    let mut flips: Vec<usize> = (0..200).collect();
    flips.extend((200..good.len()).step_by(good.len() / 101 + 1));
    flips.push(good.len() - 1);
    for i in flips {
        let mut b = good.clone();
        b[i] ^= 0x10;
        let want = if i == 8 || i == 9 { ITES_VERSION_MISMATCH } else { ITES_BAD_CHECKPOINT };
        assert_eq!(load(&b), want, "flipped byte {i}: {}", last_error());
        if i % 50 == 0 {
            assert_eq!(create(&b), want, "flipped byte {i}");
        }
    }
    assert_eq!(load(&foreign), ITES_CONFIG_MISMATCH);
    assert!(last_error().contains("another configuration"), "{}", last_error());
    assert_eq!(load(&policy), ITES_WRONG_KIND);
    assert_eq!(last_error(), "checkpoint: the file is a policy, not a checkpoint");
    assert_eq!(create(&policy), ITES_WRONG_KIND);
    let mut out = sentinel();
    // SAFETY: readable buffers, writable outs, NUL-terminated paths; NULLs on purpose.
    unsafe {
        assert_eq!(
            ites_agent_create_from_policy(good.as_ptr().cast(), good.len(), &mut out),
            ITES_WRONG_KIND
        );
        assert_eq!(last_error(), "checkpoint: the file is a checkpoint, not a policy");
        assert_eq!(ites_agent_create_from_policy(policy.as_ptr().cast(), 10, &mut out), ITES_BAD_CHECKPOINT);
        assert_eq!(ites_agent_load_checkpoint(target, ptr::null(), 0), ITES_NULL_ARGUMENT);
        assert_eq!(
            ites_agent_load_checkpoint(ptr::null_mut(), good.as_ptr().cast(), good.len()),
            ITES_NULL_ARGUMENT
        );
        assert_eq!(ites_agent_create_from_checkpoint(ptr::null(), 0, &mut out), ITES_NULL_ARGUMENT);
        assert_eq!(
            ites_agent_create_from_checkpoint(good.as_ptr().cast(), good.len(), ptr::null_mut()),
            ITES_NULL_ARGUMENT
        );
        assert_eq!(ites_agent_create_from_policy(ptr::null(), 0, &mut out), ITES_NULL_ARGUMENT);
        assert_eq!(ites_agent_create_from_checkpoint_file(ptr::null(), &mut out), ITES_NULL_ARGUMENT);
        assert_eq!(ites_agent_create_from_policy_file(ptr::null(), &mut out), ITES_NULL_ARGUMENT);
        assert_eq!(ites_agent_load_checkpoint_file(target, ptr::null()), ITES_NULL_ARGUMENT);
        assert_eq!(ites_agent_save_checkpoint_file(a, ptr::null()), ITES_NULL_ARGUMENT);
        assert_eq!(ites_agent_save_policy_file(a, ptr::null()), ITES_NULL_ARGUMENT);
        // Files: missing, a folder, a folder that does not exist.
        let dir = scratch_dir("hostile");
        let missing = c_path(&dir.join("missing.ckpt"));
        assert_eq!(ites_agent_load_checkpoint_file(target, missing.as_ptr()), ITES_IO_ERROR);
        assert!(last_error().contains("missing.ckpt"), "{}", last_error());
        assert_eq!(ites_agent_create_from_checkpoint_file(missing.as_ptr(), &mut out), ITES_IO_ERROR);
        assert_eq!(ites_agent_create_from_policy_file(missing.as_ptr(), &mut out), ITES_IO_ERROR);
        let folder = c_path(&dir);
        assert_eq!(ites_agent_load_checkpoint_file(target, folder.as_ptr()), ITES_IO_ERROR);
        let nowhere = c_path(&dir.join("no/such/folder/a.ckpt"));
        assert_eq!(ites_agent_save_checkpoint_file(a, nowhere.as_ptr()), ITES_IO_ERROR);
        assert_eq!(ites_agent_save_policy_file(a, nowhere.as_ptr()), ITES_IO_ERROR);
        // A truncated file and a policy file through the file functions.
        std::fs::write(dir.join("cut.ckpt"), &good[..good.len() / 3]).unwrap();
        let cut = c_path(&dir.join("cut.ckpt"));
        assert_eq!(ites_agent_load_checkpoint_file(target, cut.as_ptr()), ITES_BAD_CHECKPOINT);
        let pol = c_path(&dir.join("a.policy"));
        assert_eq!(ites_agent_save_policy_file(a, pol.as_ptr()), ITES_OK);
        assert_eq!(std::fs::read(dir.join("a.policy")).unwrap(), policy);
        assert_eq!(ites_agent_load_checkpoint_file(target, pol.as_ptr()), ITES_WRONG_KIND);
        assert_eq!(ites_agent_create_from_checkpoint_file(pol.as_ptr(), &mut out), ITES_WRONG_KIND);
        assert_eq!(out, sentinel());
        std::fs::remove_dir_all(&dir).unwrap();
    }
    assert_eq!(digest(target), before, "the refused loads changed the agent");
    assert_eq!(checkpoint_of(target), before_bytes, "the refused loads changed the agent's state");
    // And the good checkpoint still loads.
    assert_eq!(load(&good), ITES_OK);
    assert_eq!(checkpoint_of(target), good);
    // SAFETY: live handles, not used again.
    unsafe {
        ites_agent_free(a);
        ites_agent_free(target);
        ites_agent_free(other);
    }
}

/// An agent from a policy acts in evaluation episodes and answers `safety` with the bits of
/// the agent that saved it, refuses training and checkpoints, and saves the same policy.
#[test]
fn policy_agents_act_like_the_trained_agent_and_refuse_training() {
    use ites_status::*;
    let a = trained_agent(7);
    let policy = policy_of(a);
    let ckpt = checkpoint_of(a);
    assert!(policy.len() < ckpt.len() / 4, "policy {} bytes, checkpoint {}", policy.len(), ckpt.len());
    let dir = scratch_dir("policy");
    let file = c_path(&dir.join("a.policy"));
    let (mut p, mut q) = (ptr::null_mut(), ptr::null_mut());
    // SAFETY: valid pointers; handles freed at the end.
    unsafe {
        assert_eq!(ites_agent_create_from_policy(policy.as_ptr().cast(), policy.len(), &mut p), ITES_OK);
        assert_eq!(ites_agent_save_policy_file(a, file.as_ptr()), ITES_OK);
        assert_eq!(ites_agent_create_from_policy_file(file.as_ptr(), &mut q), ITES_OK);
        let mut is_policy = false;
        assert_eq!(ites_agent_is_policy(p, &mut is_policy), ITES_OK);
        assert!(is_policy);
    }
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(policy_of(p), policy, "a policy agent saves the policy it was made from");
    // Evaluation episodes: the same action bytes, each agent in a replica of the env.
    for x in [p, q] {
        let (mut s1, mut s2) = (Sim::new(70), Sim::new(70));
        for _ in 0..2 {
            assert_eq!(s1.episode(a, EVAL, 50), s2.episode(x, EVAL, 50));
        }
    }
    // Safety: bit-identical answers.
    let obs: Vec<f32> = (0..30).map(|i| (i as f32 * 0.37).sin()).collect();
    for sg in [[0.5f32, -1.0], [2.0, 2.0], [-3.0, 0.25]] {
        let (mut u, mut v) = (0f32, 1f32);
        // SAFETY: valid pointers and lengths.
        unsafe {
            assert_eq!(ites_agent_safety(a, obs.as_ptr(), 30, sg.as_ptr(), 2, &mut u), ITES_OK);
            assert_eq!(ites_agent_safety(p, obs.as_ptr(), 30, sg.as_ptr(), 2, &mut v), ITES_OK);
        }
        assert_eq!(u.to_bits(), v.to_bits());
    }
    // No training, no checkpoints.
    let before = digest(p);
    let mut sim = Sim::new(71);
    // SAFETY: valid pointers and lengths.
    unsafe {
        let (o, ag, g) = (sim.obs.as_mut_ptr(), sim.ag.as_mut_ptr(), sim.g.as_mut_ptr());
        assert_eq!(ites_env_reset(sim.env, TRAIN, 0, o, 30, ag, 2, g, 2), ITES_OK);
        assert_eq!(ites_agent_begin_episode(p, o, 30, ag, 2, g, 2, TRAIN), ITES_BAD_STATE);
        assert!(last_error().contains("policy agent cannot train"), "{}", last_error());
        let mut rep = sized::<ites_update_report>();
        rep.total_steps = 12345;
        assert_eq!(ites_agent_update(p, &mut rep), ITES_BAD_STATE);
        assert_eq!(ites_agent_update_slice(p, 8, &mut rep), ITES_BAD_STATE);
        assert_eq!(rep.total_steps, 12345);
        let mut n = 3usize;
        assert_eq!(ites_agent_checkpoint_size(p, &mut n), ITES_BAD_STATE);
        let mut buf = vec![0u8; ckpt.len()];
        assert_eq!(ites_agent_save_checkpoint(p, buf.as_mut_ptr().cast(), buf.len(), &mut n), ITES_BAD_STATE);
        assert_eq!(ites_agent_save_checkpoint(p, ptr::null_mut(), 0, &mut n), ITES_BAD_STATE);
        assert_eq!(n, 3);
        assert_eq!(ites_agent_load_checkpoint(p, ckpt.as_ptr().cast(), ckpt.len()), ITES_CONFIG_MISMATCH);
    }
    assert_eq!(digest(p), before);
    // SAFETY: live handles, not used again.
    unsafe {
        ites_agent_free(a);
        ites_agent_free(p);
        ites_agent_free(q);
    }
}

/// While a sliced update is unfinished, checkpoints are refused both ways; once it finishes
/// they work. A poisoned agent refuses every checkpoint call.
#[test]
fn unfinished_updates_and_poisoned_agents_refuse_checkpoints() {
    use ites_status::*;
    let a = new_agent(&ckpt_config(), 8);
    let mut sim = Sim::new(8);
    sim.episode(a, TRAIN, 60);
    let good = checkpoint_of(a);
    // A training episode whose update is then left unfinished.
    // SAFETY: valid pointers and lengths.
    unsafe {
        let (o, ag, g) = (sim.obs.as_mut_ptr(), sim.ag.as_mut_ptr(), sim.g.as_mut_ptr());
        assert_eq!(ites_env_reset(sim.env, TRAIN, 0, o, 30, ag, 2, g, 2), ITES_OK);
        assert_eq!(ites_agent_begin_episode(a, o, 30, ag, 2, g, 2, TRAIN), ITES_OK);
    }
    for i in 0..60 {
        // The episode's end (done) trains through `lockstep`'s update; stop before it.
        if i == 59 {
            break;
        }
        lockstep(&[a], &mut sim, false);
    }
    // SAFETY: valid pointers and lengths.
    unsafe {
        let mut act = [0f32; 2];
        let (o, ag, g) = (sim.obs.as_ptr(), sim.ag.as_ptr(), sim.g.as_ptr());
        assert_eq!(ites_agent_act(a, o, 30, ag, 2, g, 2, act.as_mut_ptr(), 2, ptr::null_mut()), ITES_OK);
        let mut tr = sized::<ites_transition>();
        tr.next_obs = sim.obs.as_ptr();
        tr.next_obs_len = 30;
        tr.next_achieved_goal = sim.ag.as_ptr();
        tr.next_achieved_goal_len = 2;
        tr.done = 1;
        assert_eq!(ites_agent_step(a, &tr), ITES_OK);
        let mut rep = sized::<ites_update_report>();
        assert_eq!(ites_agent_update_slice(a, 1, &mut rep), ITES_OK);
        assert!(!rep.finished);
        let before = digest(a);
        let mut n = 1usize;
        assert_eq!(ites_agent_checkpoint_size(a, &mut n), ITES_BAD_STATE);
        assert!(last_error().contains("update is in progress"), "{}", last_error());
        let mut buf = vec![0u8; good.len() * 2];
        assert_eq!(ites_agent_save_checkpoint(a, buf.as_mut_ptr().cast(), buf.len(), &mut n), ITES_BAD_STATE);
        assert_eq!(n, 1);
        assert_eq!(ites_agent_load_checkpoint(a, good.as_ptr().cast(), good.len()), ITES_BAD_STATE);
        assert_eq!(digest(a), before);
        while !rep.finished {
            assert_eq!(ites_agent_update_slice(a, 64, &mut rep), ITES_OK);
        }
        assert_eq!(ites_agent_save_checkpoint(a, buf.as_mut_ptr().cast(), buf.len(), &mut n), ITES_OK);
        assert_eq!(ites_agent_load_checkpoint(a, good.as_ptr().cast(), good.len()), ITES_OK);
        assert_eq!(checkpoint_of(a), good);

        // Poisoned.
        assert_eq!(ites_debug_panic(a), ITES_PANIC);
        let dir = scratch_dir("poisoned");
        let file = c_path(&dir.join("a.ckpt"));
        let mut b = false;
        assert_eq!(ites_agent_checkpoint_size(a, &mut n), ITES_POISONED);
        assert_eq!(ites_agent_save_checkpoint(a, buf.as_mut_ptr().cast(), buf.len(), &mut n), ITES_POISONED);
        assert_eq!(ites_agent_save_checkpoint_file(a, file.as_ptr()), ITES_POISONED);
        assert_eq!(ites_agent_save_policy(a, buf.as_mut_ptr().cast(), buf.len(), &mut n), ITES_POISONED);
        assert_eq!(ites_agent_save_policy_file(a, file.as_ptr()), ITES_POISONED);
        assert_eq!(ites_agent_load_checkpoint(a, good.as_ptr().cast(), good.len()), ITES_POISONED);
        assert_eq!(ites_agent_load_checkpoint_file(a, file.as_ptr()), ITES_POISONED);
        assert_eq!(ites_agent_is_policy(a, &mut b), ITES_POISONED);
        assert!(!dir.join("a.ckpt").exists());
        std::fs::remove_dir_all(&dir).unwrap();
        ites_agent_free(a);
    }
}

/// An agent from a checkpoint inside a caller block: the size query, the tight bound, the
/// checks before the block is touched, and the same state as the heap agent.
#[test]
fn checkpoints_load_into_caller_blocks() {
    use ites_status::*;
    let cfg = ckpt_config();
    let a = trained_agent(9);
    let good = checkpoint_of(a);
    let policy = policy_of(a);
    // SAFETY: valid pointers and lengths; the blocks outlive the agents.
    unsafe {
        let (mut need, mut need_cfg) = (0usize, 0usize);
        assert_eq!(ites_checkpoint_memory_size(good.as_ptr().cast(), good.len(), &mut need), ITES_OK);
        assert_eq!(ites_agent_memory_size(&cfg, &mut need_cfg), ITES_OK);
        assert_eq!(need, need_cfg);
        let mut n = 7usize;
        assert_eq!(
            ites_checkpoint_memory_size(policy.as_ptr().cast(), policy.len(), &mut n),
            ITES_WRONG_KIND
        );
        assert_eq!(ites_checkpoint_memory_size(good.as_ptr().cast(), 100, &mut n), ITES_BAD_CHECKPOINT);
        assert_eq!(ites_checkpoint_memory_size(ptr::null(), 0, &mut n), ITES_NULL_ARGUMENT);
        assert_eq!(
            ites_checkpoint_memory_size(good.as_ptr().cast(), good.len(), ptr::null_mut()),
            ITES_NULL_ARGUMENT
        );
        assert_eq!(n, 7);

        let mut block = vec![0u64; need.div_ceil(8)];
        let base = block.as_mut_ptr().cast::<core::ffi::c_void>();
        let mut out = sentinel();
        // Refused before the block is touched.
        for (bytes, want) in [(&policy[..], ITES_WRONG_KIND), (&good[..good.len() - 3], ITES_BAD_CHECKPOINT)]
        {
            let st = ites_agent_create_from_checkpoint_in(
                bytes.as_ptr().cast(),
                bytes.len(),
                base,
                need,
                &mut out,
            );
            assert_eq!(st, want);
            assert_eq!(out, sentinel());
            assert!(block.iter().all(|&w| w == 0));
        }
        let st = ites_agent_create_from_checkpoint_in(
            good.as_ptr().cast(),
            good.len(),
            ptr::null_mut(),
            need,
            &mut out,
        );
        assert_eq!(st, ITES_NULL_ARGUMENT);
        let st = ites_agent_create_from_checkpoint_in(good.as_ptr().cast(), good.len(), base, 1000, &mut out);
        assert_eq!(st, ITES_BUFFER_TOO_SMALL);
        assert!(last_error().contains("(ites_checkpoint_memory_size)"), "{}", last_error());

        let mut b = ptr::null_mut();
        let st = ites_agent_create_from_checkpoint_in(good.as_ptr().cast(), good.len(), base, need, &mut b);
        assert_eq!(st, ITES_OK, "{}", last_error());
        let mut used = 0;
        assert_eq!(ites_agent_block_used(b, &mut used), ITES_OK);
        assert!(used > cfg_memory(&cfg) && used <= need, "used {used} of {need}");
        assert_eq!(digest(b), digest(a));
        assert_eq!(checkpoint_of(b), good);
        // The block is tight: one byte less than used is refused (with `out` untouched), exactly
        // `used` works.
        let mut block2 = vec![0u64; need.div_ceil(8)];
        let base2 = block2.as_mut_ptr().cast::<core::ffi::c_void>();
        let st =
            ites_agent_create_from_checkpoint_in(good.as_ptr().cast(), good.len(), base2, used - 1, &mut out);
        assert_eq!(st, ITES_BUFFER_TOO_SMALL);
        assert_eq!(out, sentinel());
        let mut c = ptr::null_mut();
        let st = ites_agent_create_from_checkpoint_in(good.as_ptr().cast(), good.len(), base2, used, &mut c);
        assert_eq!(st, ITES_OK, "{}", last_error());
        assert_eq!(checkpoint_of(c), good);
        // Both continue like the heap agent.
        let mut sims = [Sim::new(90), Sim::new(90), Sim::new(90)];
        let eps: Vec<Vec<u8>> =
            [a, b, c].iter().zip(sims.iter_mut()).map(|(&x, s)| s.episode(x, TRAIN, 60)).collect();
        assert!(eps[0] == eps[1] && eps[1] == eps[2]);
        assert!(digest(a) == digest(b) && digest(b) == digest(c));
        ites_agent_free(b);
        ites_agent_free(c);
        ites_agent_free(a);
    }
}

fn cfg_memory(c: &ites_config) -> usize {
    testing::config_of(c).unwrap().memory_bytes()
}

/// The block `ites_checkpoint_memory_size` reports covers loading a checkpoint, for the tiny
/// preset with every algorithm and the small one with ITES.
#[test]
fn checkpoint_block_bound_holds_for_every_algorithm() {
    let task = pointgoal_task();
    let cases = Algo::ALL.iter().map(|&a| (ITES_PRESET_TINY, a)).chain([(ITES_PRESET_SMALL, Algo::Ites)]);
    for (preset, algo) in cases {
        let c = default_config(preset as u32, ites_algo::from_kernel(algo) as u32, &task);
        let a = new_agent(&c, 1);
        let bytes = checkpoint_of(a);
        let (mut need, mut fresh) = (0usize, 0usize);
        // SAFETY: valid pointers and lengths.
        unsafe {
            assert_eq!(
                ites_checkpoint_memory_size(bytes.as_ptr().cast(), bytes.len(), &mut need),
                ites_status::ITES_OK
            );
            let mut block = vec![0u64; need.div_ceil(8)];
            let base = block.as_mut_ptr().cast::<core::ffi::c_void>();
            let mut b = ptr::null_mut();
            let st =
                ites_agent_create_from_checkpoint_in(bytes.as_ptr().cast(), bytes.len(), base, need, &mut b);
            assert_eq!(st, ites_status::ITES_OK, "{}: {}", algo.name(), last_error());
            assert_eq!(ites_agent_block_used(b, &mut fresh), ites_status::ITES_OK);
            let created = testing::measure_block_bytes(&testing::config_of(&c).unwrap(), 1).unwrap();
            eprintln!(
                "{} {}: create {created}, from checkpoint {fresh}, bound {need}",
                preset as u32,
                algo.name()
            );
            assert!(fresh <= need);
            // Loading adds only the configuration's parse to a creation's needs.
            assert!(fresh <= created + 64 * 1024, "loading took {} bytes more", fresh - created);
            ites_agent_free(b);
            ites_agent_free(a);
        }
    }
}

/// A policy agent inside a caller block (a robot controller's static memory): the size query,
/// refusals before the block is touched, and evaluation actions equal to the trained agent's.
#[test]
fn policies_load_into_caller_blocks() {
    use ites_status::*;
    let a = trained_agent(11);
    let policy = policy_of(a);
    let good = checkpoint_of(a);
    // SAFETY: valid pointers and lengths; the block outlives the agent.
    unsafe {
        let mut need = 0usize;
        assert_eq!(ites_policy_memory_size(policy.as_ptr().cast(), policy.len(), &mut need), ITES_OK);
        let mut full = 0usize;
        assert_eq!(ites_checkpoint_memory_size(good.as_ptr().cast(), good.len(), &mut full), ITES_OK);
        assert!(need < full, "a policy agent needs less than the trained one ({need} vs {full})");
        let mut n = 5usize;
        assert_eq!(ites_policy_memory_size(good.as_ptr().cast(), good.len(), &mut n), ITES_WRONG_KIND);
        assert_eq!(n, 5);
        let mut block = vec![0u64; need.div_ceil(8)];
        let base = block.as_mut_ptr().cast::<core::ffi::c_void>();
        let mut out = sentinel();
        for (bytes, want) in
            [(&good[..], ITES_WRONG_KIND), (&policy[..policy.len() - 1], ITES_BAD_CHECKPOINT)]
        {
            let st =
                ites_agent_create_from_policy_in(bytes.as_ptr().cast(), bytes.len(), base, need, &mut out);
            assert_eq!(st, want);
            assert_eq!(out, sentinel());
            assert!(block.iter().all(|&w| w == 0));
        }
        let st = ites_agent_create_from_policy_in(policy.as_ptr().cast(), policy.len(), base, 1000, &mut out);
        assert_eq!(st, ITES_BUFFER_TOO_SMALL);
        let mut p = ptr::null_mut();
        let st = ites_agent_create_from_policy_in(policy.as_ptr().cast(), policy.len(), base, need, &mut p);
        assert_eq!(st, ITES_OK, "{}", last_error());
        let mut is_policy = false;
        assert_eq!(ites_agent_is_policy(p, &mut is_policy), ITES_OK);
        assert!(is_policy);
        let (mut s1, mut s2) = (Sim::new(72), Sim::new(72));
        for _ in 0..2 {
            assert_eq!(s1.episode(a, EVAL, 50), s2.episode(p, EVAL, 50));
        }
        ites_agent_free(p);
        ites_agent_free(a);
    }
}

// --- Recordings ------------------------------------------------------------------------------

fn recorder_open(a: *mut ites_agent, path: &std::path::Path) -> ites_status {
    let p = c_path(path);
    // SAFETY: a live agent; NUL-terminated strings.
    unsafe { ites_agent_recorder_open(a, p.as_ptr(), c"PointGoal1".as_ptr(), c"test".as_ptr()) }
}

/// A recorder closed mid-episode ends that episode in the file, and the agent goes on acting
/// and training as its twin; a second recorder opened mid-episode starts from the agent's
/// checkpoint. Both files replay identical.
#[test]
fn recordings_closed_and_opened_mid_episode_replay_and_the_agent_goes_on() {
    let dir = scratch_dir("record-mid");
    let (first, second) = (dir.join("first.mcap"), dir.join("second.mcap"));
    let cfg = ckpt_config();
    let (a, b) = (new_agent(&cfg, 8), new_agent(&cfg, 8));
    assert_eq!(recorder_open(a, &first), ites_status::ITES_OK, "{}", last_error());
    let mut sim = Sim::new(8);
    // SAFETY: valid pointers and lengths; live agents.
    unsafe {
        for ep in 0..4 {
            let (o, ag, g) = (sim.obs.as_mut_ptr(), sim.ag.as_mut_ptr(), sim.g.as_mut_ptr());
            assert_eq!(ites_env_reset(sim.env, TRAIN, 0, o, 30, ag, 2, g, 2), ites_status::ITES_OK);
            for &x in &[a, b] {
                let st = ites_agent_begin_episode(x, o, 30, ag, 2, g, 2, TRAIN);
                assert_eq!(st, ites_status::ITES_OK);
            }
            for i in 0..50 {
                if ep == 2 && i == 20 {
                    assert_eq!(ites_agent_recorder_close(a), ites_status::ITES_OK, "{}", last_error());
                    assert_eq!(ites_agent_recorder_close(a), ites_status::ITES_BAD_STATE);
                }
                if ep == 2 && i == 30 {
                    assert_eq!(recorder_open(a, &second), ites_status::ITES_OK, "{}", last_error());
                }
                lockstep(&[a, b], &mut sim, i == 49);
            }
        }
        assert_eq!(ites_agent_recorder_close(a), ites_status::ITES_OK, "{}", last_error());
    }
    assert_eq!(digest(a), digest(b));
    for (file, start, counts) in [(&first, false, (120, 2, 3)), (&second, true, (70, 2, 2))] {
        let rec = ites_record::read_file(file).expect("read");
        assert_eq!(rec.start.is_some(), start);
        let r = ites_record::replay(&rec).expect("replay");
        assert_eq!((r.difference, r.truncated, r.ignored), (None, None, 0), "{}", file.display());
        assert_eq!((r.steps, r.updates, r.episodes), counts, "{}", file.display());
    }
    // SAFETY: live agents, not used afterwards.
    unsafe {
        ites_agent_free(a);
        ites_agent_free(b);
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// What replay could not start from is refused, and the agent is as it was: an unfinished
/// sliced update, an act waiting for its step, a policy agent.
#[test]
fn recorders_refuse_to_start_where_replay_could_not() {
    let dir = scratch_dir("record-refuse");
    let file = dir.join("r.mcap");
    let a = new_agent(&ckpt_config(), 10);
    let mut sim = Sim::new(10);
    sim.episode(a, TRAIN, 60);
    // SAFETY: valid pointers and lengths; live agents.
    unsafe {
        let (o, ag, g) = (sim.obs.as_mut_ptr(), sim.ag.as_mut_ptr(), sim.g.as_mut_ptr());
        assert_eq!(ites_env_reset(sim.env, TRAIN, 0, o, 30, ag, 2, g, 2), ites_status::ITES_OK);
        assert_eq!(ites_agent_begin_episode(a, o, 30, ag, 2, g, 2, TRAIN), ites_status::ITES_OK);
        for i in 0..40 {
            let mut act = [0f32; 2];
            assert_eq!(
                ites_agent_act(a, o, 30, ag, 2, g, 2, act.as_mut_ptr(), 2, ptr::null_mut()),
                ites_status::ITES_OK
            );
            if i == 39 {
                assert_eq!(recorder_open(a, &file), ites_status::ITES_BAD_STATE);
                assert!(last_error().contains("waiting for its step"), "{}", last_error());
            }
            let mut tr = sized::<ites_transition>();
            tr.next_obs = o;
            tr.next_obs_len = 30;
            tr.next_achieved_goal = ag;
            tr.next_achieved_goal_len = 2;
            tr.done = (i == 39) as u8;
            assert_eq!(ites_agent_step(a, &tr), ites_status::ITES_OK);
        }
        let mut rep = sized::<ites_update_report>();
        assert_eq!(ites_agent_update_slice(a, 1, &mut rep), ites_status::ITES_OK);
        assert!(!rep.finished);
        let d = digest(a);
        assert_eq!(recorder_open(a, &file), ites_status::ITES_BAD_STATE);
        assert!(last_error().contains("sliced update"), "{}", last_error());
        assert!(!file.exists());
        assert_eq!(digest(a), d);
        while !rep.finished {
            assert_eq!(ites_agent_update_slice(a, 1000, &mut rep), ites_status::ITES_OK);
        }
        assert_eq!(recorder_open(a, &file), ites_status::ITES_OK, "{}", last_error());
        assert_eq!(ites_agent_recorder_close(a), ites_status::ITES_OK);
        let policy = policy_of(a);
        let mut p = ptr::null_mut();
        assert_eq!(
            ites_agent_create_from_policy(policy.as_ptr().cast(), policy.len(), &mut p),
            ites_status::ITES_OK
        );
        assert_eq!(recorder_open(p, &dir.join("p.mcap")), ites_status::ITES_BAD_STATE);
        assert!(last_error().contains("policy"), "{}", last_error());
        ites_agent_free(p);
        ites_agent_free(a);
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// A panic poisons a recording agent: the recorder calls are refused like any other, and the
/// free closes the file without the running episode's end; what was ended replays identical.
#[test]
fn a_poisoned_recording_agent_is_closed_by_free() {
    let dir = scratch_dir("record-poison");
    let file = dir.join("poisoned.mcap");
    let a = new_agent(&ckpt_config(), 9);
    assert_eq!(recorder_open(a, &file), ites_status::ITES_OK, "{}", last_error());
    let mut sim = Sim::new(9);
    sim.episode(a, TRAIN, 60);
    sim.episode(a, TRAIN, 60);
    sim.episode(a, EVAL, 30);
    // SAFETY: a live agent, freed at the end.
    unsafe {
        assert_eq!(ites_debug_panic(a), ites_status::ITES_PANIC);
        assert_eq!(ites_agent_recorder_status(a), ites_status::ITES_POISONED);
        assert_eq!(ites_agent_recorder_end_episode(a, true), ites_status::ITES_POISONED);
        assert_eq!(ites_agent_recorder_close(a), ites_status::ITES_POISONED);
        ites_agent_free(a);
    }
    let rec = ites_record::read_file(&file).expect("read");
    assert!(rec.complete, "the free finished the file");
    let r = ites_record::replay(&rec).expect("replay");
    assert_eq!(r.difference, None);
    assert_eq!((r.episodes, r.steps), (2, 120), "the evaluation episode was never ended");
    assert!(r.ignored > 0);
    let _ = std::fs::remove_dir_all(dir);
}
