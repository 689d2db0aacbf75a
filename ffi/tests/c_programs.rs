//! Builds the C and C++ programs of `tests/` against libites with the system compilers
//! (`cc` and `c++`, or `$CC` / `$CXX`) and runs them:
//!
//! - `ffi_train.c`: C11, `-Wall -Wextra -Werror -pedantic`, AddressSanitizer +
//!   UndefinedBehaviorSanitizer, linked statically and dynamically: trains ITES on PointGoal1;
//! - `ffi_train.cpp`: C++17 through `ites.hpp` (a recording through it replays identical),
//!   sanitizers, static;
//! - `ffi_hostile.c`: hostile calls and their statuses, sanitizers, static;
//! - `ffi_replay.c`: determinism (action bytes, digests), zero allocations in act/step/update,
//!   agents inside caller blocks; sanitizers, static and dynamic;
//! - `ffi_realtime.c`: findings 1, 2 and 8 of the hardening issue, fixed: an impossible
//!   memory request is a status, huge finite inputs are refused and change nothing, the
//!   episode-end update in slices gives the bits of whole updates;
//! - `ffi_fpenv.c`: a host in each rounding mode and with exceptions unmasked gets the same
//!   actions and digest, and keeps its own mode; sanitizers, static;
//! - `ffi_checkpoint.c`: a checkpoint saved mid-episode by one process resumes training in
//!   another bit for bit (three ways: from the file, loaded into an agent, in a caller block),
//!   a policy acts as the agent that saved it, hostile files are refused and change nothing;
//!   sanitizers, static and dynamic;
//! - `ffi_record.c`: a C host's run recorded through `ites_agent_recorder_*` replays
//!   identical (with ites-record's replay, what `ites replay` runs); the same run recorded by
//!   an agent in a caller block and freed with its recorder open is the same bytes; a
//!   recording opened later on an agent that had run replays from its embedded checkpoint;
//!   recording changes no action or digest and allocates nothing in act, step and update;
//!   hostile recorder calls get their statuses; a file that fills up part-way is
//!   `ITES_IO_ERROR` while the agent trains on, and replays up to its last complete episode;
//!   sanitizers, static and dynamic.
//!
//! The sanitizers instrument the C/C++ side (every buffer libites reads or writes belongs to
//! it); libites itself is plain Rust. Static linking with ASan works with gcc 12: the program
//! is linked with `-fsanitize=...` and libites.a is an ordinary archive.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{lib_dir, out_dir, root};

#[derive(Clone, Copy)]
enum Link {
    Static,
    Dynamic,
}

const SANITIZE: &[&str] =
    &["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"];

/// Compiles `tests/<source>` and links it with libites; returns the executable.
fn build(source: &str, cxx: bool, link: Link) -> PathBuf {
    let lib = lib_dir();
    let root = root();
    let stem = source.replace('.', "_");
    let exe = out_dir().join(format!(
        "{stem}-{}",
        match link {
            Link::Static => "static",
            Link::Dynamic => "dynamic",
        }
    ));
    // Two tests may build the same program at once (`ffi_record.c` is built by two): each
    // links into a file of its own and renames it into place, so a test never executes a
    // file the other is still writing (`EACCES` before the linker marks it executable).
    static BUILDS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let build_no = BUILDS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = exe.with_extension(format!("building-{build_no}"));
    let compiler = if cxx {
        std::env::var("CXX").unwrap_or_else(|_| "c++".into())
    } else {
        std::env::var("CC").unwrap_or_else(|_| "cc".into())
    };
    let mut cmd = Command::new(&compiler);
    cmd.arg(if cxx { "-std=c++17" } else { "-std=c11" })
        .args(["-Wall", "-Wextra", "-Werror", "-pedantic", "-g", "-O1"])
        .args(SANITIZE)
        .arg(format!("-I{}", root.join("include").display()))
        .arg(root.join("tests").join(source))
        .arg("-o")
        .arg(&tmp);
    match link {
        Link::Static => {
            cmd.arg(lib.join("libites.a"));
        }
        Link::Dynamic => {
            cmd.arg(format!("-L{}", lib.display()))
                .arg("-l:libites.so")
                .arg(format!("-Wl,-rpath,{}", lib.display()));
        }
    }
    cmd.args(["-lm", "-lpthread", "-ldl"]);
    let out = cmd.output().unwrap_or_else(|e| panic!("cannot run {compiler}: {e}"));
    assert!(
        out.status.success(),
        "{compiler} failed on {source}:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::rename(&tmp, &exe)
        .unwrap_or_else(|e| panic!("cannot move {} to {}: {e}", tmp.display(), exe.display()));
    exe
}

/// Runs a built program and returns its standard output; fails the test on a non-zero exit
/// or a sanitizer report.
fn run(exe: &Path) -> String {
    run_allowing(exe, &[])
}

/// [`run`], with sanitizer lines that start with one of `allowed` (after the `==pid==`
/// prefix) not counted as reports: a program that asks for memory the system cannot give on
/// purpose sees AddressSanitizer's warning that it returned NULL.
fn run_allowing(exe: &Path, allowed: &[&str]) -> String {
    run_full(exe, allowed).0
}

/// [`run_allowing`], returning standard output and standard error.
fn run_full(exe: &Path, allowed: &[&str]) -> (String, String) {
    run_with_args(exe, &[], allowed)
}

/// [`run_full`] with command-line arguments.
fn run_with_args(exe: &Path, args: &[&std::ffi::OsStr], allowed: &[&str]) -> (String, String) {
    let out = Command::new(exe)
        .args(args)
        .env("ASAN_OPTIONS", "detect_leaks=1:abort_on_error=0:halt_on_error=1")
        .env("UBSAN_OPTIONS", "print_stacktrace=1:halt_on_error=1")
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", exe.display()));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{} failed ({}):\n{stdout}\n{stderr}", exe.display(), out.status);
    let report = stderr.lines().any(|line| {
        let body = line.trim_start_matches(|c: char| c == '=' || c.is_ascii_digit());
        (line.contains("runtime error") || line.contains("AddressSanitizer"))
            && !allowed.iter().any(|a| body.starts_with(a))
    });
    assert!(!report, "sanitizer report from {}:\n{stderr}", exe.display());
    (stdout, stderr.into_owned())
}

/// The C11 training program, linked statically and dynamically; both train identically.
#[test]
fn c11_training_with_sanitizers_static_and_dynamic() {
    let a = run(&build("ffi_train.c", false, Link::Static));
    let b = run(&build("ffi_train.c", false, Link::Dynamic));
    assert!(a.contains("ffi_train: ok") && b.contains("ffi_train: ok"), "{a}\n{b}");
    let digest = |s: &str| s.lines().find(|l| l.contains("digest")).map(str::to_owned);
    assert!(digest(&a).is_some());
    assert_eq!(digest(&a), digest(&b));
}

#[test]
fn cpp17_training_through_ites_hpp() {
    let dir = out_dir().join("ffi_train_cpp-files");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the recording folder");
    let out = run_with_args(&build("ffi_train.cpp", true, Link::Static), &[dir.as_os_str()], &[]).0;
    assert!(out.contains("ffi_train.cpp: ok"), "{out}");
    // Its recording (ites::Agent::recorder_*) replays identical.
    keep(&dir.join("cpp.mcap"), "cpp-host.mcap");
    let rec = ites_record::read_file(&dir.join("cpp.mcap")).expect("read the C++ recording");
    let r = ites_record::replay(&rec).expect("replay");
    assert_eq!((r.difference, r.truncated, r.episodes), (None, None, 3));
    let digest = out.lines().find_map(|l| l.strip_prefix("recorded digest ")).expect("the digest line");
    assert_eq!(format!("{:016x}", r.final_digest), digest);
}

#[test]
fn c11_hostile_calls() {
    let (out, err) = run_full(&build("ffi_hostile.c", false, Link::Static), &[]);
    assert!(out.contains("ffi_hostile: ok"), "{out}");
    // The panic it provokes (ites_debug_panic) is a status and a message, not stderr text.
    assert!(!err.contains("panicked"), "libites printed to the host's stderr:\n{err}");
}

#[test]
fn c11_replay_no_allocation_and_blocks_static() {
    let out = run(&build("ffi_replay.c", false, Link::Static));
    assert!(out.contains("ffi_replay: ok"), "{out}");
}

#[test]
fn c11_replay_no_allocation_and_blocks_dynamic() {
    let out = run(&build("ffi_replay.c", false, Link::Dynamic));
    assert!(out.contains("ffi_replay: ok"), "{out}");
}

#[test]
fn c11_host_rounding_modes_and_unmasked_exceptions() {
    let out = run(&build("ffi_fpenv.c", false, Link::Static));
    assert!(out.contains("ffi_fpenv: ok"), "{out}");
}

#[test]
fn c11_realtime_host_memory_huge_inputs_and_sliced_updates() {
    let out = run_allowing(
        &build("ffi_realtime.c", false, Link::Static),
        &["WARNING: AddressSanitizer failed to allocate"],
    );
    assert!(out.contains("ffi_realtime: ok"), "{out}");
}

/// The same program in three processes: one trains without saving, one saves a checkpoint
/// mid-episode (and a policy at the end) while training on, and one (run twice, linked
/// dynamically and statically) loads the files and continues. All print the same digests, the
/// same hash of every action byte and the same evaluation of the trained agent and its policy.
#[test]
fn c11_checkpoints_resume_in_another_process() {
    let stat = build("ffi_checkpoint.c", false, Link::Static);
    let dynamic = build("ffi_checkpoint.c", false, Link::Dynamic);
    let dir = out_dir().join("ffi_checkpoint-files");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the checkpoint folder");
    let run_mode = |exe: &Path, args: &[&std::ffi::OsStr]| {
        let out = run_with_args(exe, args, &[]).0;
        assert!(out.contains("ffi_checkpoint: ok"), "{out}");
        let results: Vec<String> =
            out.lines().filter(|l| l.starts_with("result ")).map(str::to_owned).collect();
        assert_eq!(results.len(), 5, "{out}");
        results
    };
    let plain = run_mode(&stat, &["plain".as_ref()]);
    let saved = run_mode(&stat, &["save".as_ref(), dir.as_os_str()]);
    let loaded = run_mode(&dynamic, &["load".as_ref(), dir.as_os_str()]);
    let loaded_static = run_mode(&stat, &["load".as_ref(), dir.as_os_str()]);
    assert_eq!(plain, saved, "saving changed the run");
    assert_eq!(saved, loaded, "the loaded checkpoint continued differently");
    assert_eq!(loaded, loaded_static);
    let value = |name: &str| plain.iter().find(|l| l.starts_with(name)).cloned().unwrap();
    let hex = |l: String| l.rsplit(' ').next().unwrap().to_owned();
    assert_eq!(hex(value("result eval ")), hex(value("result policy-eval ")));
    assert_ne!(hex(value("result digest-k ")), hex(value("result digest-n ")));
}

/// The `result NAME VALUE` lines of a program's output, by name.
fn results(out: &str) -> std::collections::BTreeMap<String, String> {
    out.lines()
        .filter_map(|l| l.strip_prefix("result "))
        .filter_map(|l| l.split_once(' '))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

/// A C host records its run (HazardReach, 6 training episodes and an evaluation episode)
/// through the ABI; `ites replay`'s replay of the file reports it identical, with the
/// host's counts and final digest; so does a recording opened later on an agent that had run
/// (from its checkpoint in the file).
#[test]
fn c11_recorded_run_replays_identical() {
    let stat = build("ffi_record.c", false, Link::Static);
    let dynamic = build("ffi_record.c", false, Link::Dynamic);
    let mut seen = Vec::new();
    for (exe, name) in [(&stat, "static"), (&dynamic, "dynamic")] {
        let dir = out_dir().join(format!("ffi_record-{name}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create the recording folder");
        let out = run_with_args(exe, &["record".as_ref(), dir.as_os_str()], &[]).0;
        assert!(out.contains("ffi_record: ok"), "{out}");
        let res = results(&out);
        let num = |k: &str| res[k].parse::<u64>().unwrap_or_else(|_| panic!("result {k}: {out}"));
        let file = dir.join("run.mcap");
        keep(&file, "c-host.mcap");
        let rec = ites_record::read_file(&file).expect("read the C host's recording");
        assert_eq!(rec.env, "HazardReach");
        assert_eq!(
            rec.env_version,
            format!("ites_env_create seed 41, libites {}", env!("CARGO_PKG_VERSION"))
        );
        assert!(rec.start.is_none(), "a new agent's recording starts without a checkpoint");
        assert!(rec.complete && rec.stopped.is_none(), "{:?}", rec.stopped);
        let r = ites_record::replay(&rec).expect("replay");
        assert_eq!(r.difference, None, "the C host's recording does not replay identical");
        assert_eq!(r.truncated, None);
        assert_eq!(r.ignored, 0);
        assert_eq!(
            (r.steps, r.updates, r.episodes),
            (num("steps"), num("updates"), num("episodes")),
            "{out}"
        );
        assert_eq!(r.episodes, 7, "6 training episodes and an evaluation episode");
        assert!(r.updates > 6, "a sliced update records each slice: {}", r.updates);
        assert_eq!(format!("{:016x}", r.final_digest), res["digest"], "{out}");
        // The same calls on an agent in a caller block, whose recorder the free finished.
        let block = std::fs::read(dir.join("block.mcap")).expect("block.mcap");
        assert!(std::fs::read(&file).unwrap() == block, "the same run recorded twice differs");
        // Nothing of the refused opens was left behind.
        assert!(!dir.join("run-hostile.mcap").exists() && !dir.join("missing-folder").exists());
        // A recording opened on an agent that had run starts from its embedded checkpoint.
        let later = ites_record::read_file(&dir.join("later.mcap")).expect("read later.mcap");
        assert!(later.start.is_some(), "the checkpoint of the agent that had run");
        let r = ites_record::replay(&later).expect("replay later.mcap");
        assert_eq!((r.difference, r.truncated), (None, None));
        assert_eq!((r.steps, r.episodes), (num("later-steps"), 2));
        assert_eq!(format!("{:016x}", r.final_digest), res["later-digest"]);
        seen.push(res);
    }
    assert_eq!(seen[0], seen[1], "static and dynamic runs differ");
}

/// A recording that hits a file-size limit part-way: the recorder reports `ITES_IO_ERROR`,
/// the agent trains on as its twin, and the file replays identical up to its last complete
/// episode and says it is truncated.
#[test]
fn c11_recording_that_fails_part_way_keeps_the_agent_and_its_prefix() {
    let exe = build("ffi_record.c", false, Link::Static);
    let dir = out_dir().join("ffi_record-full");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the recording folder");
    let out = run_with_args(&exe, &["full".as_ref(), dir.as_os_str()], &[]).0;
    assert!(out.contains("ffi_record: ok"), "{out}");
    let res = results(&out);
    let file = dir.join("full.mcap");
    assert!(std::fs::metadata(&file).unwrap().len() <= 60_000);
    let rec = ites_record::read_file(&file).expect("a truncated recording still reads");
    assert!(!rec.complete);
    let r = ites_record::replay(&rec).expect("replay");
    assert_eq!(r.difference, None, "the complete prefix must replay identical");
    assert!(r.truncated.is_some());
    let first_failed: u64 = res["first-failed-end"].parse().unwrap();
    assert!(r.episodes >= 1 && r.episodes <= first_failed + 1, "{} episodes replayed; {out}", r.episodes);
    assert!(r.steps < res["steps"].parse::<u64>().unwrap());
}

/// Keeps a copy of a host's recording in `$ITES_KEEP_RECORDINGS` (the test suite reads them
/// with the Python MCAP reader afterwards: `scripts/check-recordings.sh`).
fn keep(file: &std::path::Path, name: &str) {
    if let Some(dir) = std::env::var_os("ITES_KEEP_RECORDINGS") {
        let dir = std::path::Path::new(&dir);
        std::fs::create_dir_all(dir).expect("ITES_KEEP_RECORDINGS");
        std::fs::copy(file, dir.join(name)).expect("copy the recording");
    }
}

/// A C host's agents on 2 threads and on 1 then 3 threads train with the bits of a
/// one-thread twin, allocation-free on every thread; bad counts and a threaded agent in a
/// caller block are refused (tests/ffi_threads.c).
#[test]
fn c11_threads_same_bits_no_allocation() {
    let out = run(&build("ffi_threads.c", false, Link::Static));
    assert!(out.contains("ffi_threads: ok"), "{out}");
}
