//! Builds the C and C++ programs of `tests/` against libites with the system compilers
//! (`cc` and `c++`, or `$CC` / `$CXX`) and runs them:
//!
//! - `ffi_train.c`: C11, `-Wall -Wextra -Werror -pedantic`, AddressSanitizer +
//!   UndefinedBehaviorSanitizer, linked statically and dynamically: trains ITES on PointGoal1;
//! - `ffi_train.cpp`: C++17 through `ites.hpp`, sanitizers, static;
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
        .arg(&exe);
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
    let out = run(&build("ffi_train.cpp", true, Link::Static));
    assert!(out.contains("ffi_train.cpp: ok"), "{out}");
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
