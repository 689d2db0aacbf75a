//! Builds the MuJoCo 2.2 host (`examples/mujoco/ites_mujoco_host.c`) against libites and
//! MuJoCo 2.2.2, runs it on both project models for a short budget, and checks that the same
//! seed gives the same action stream (and episode lines and weights), another seed another one,
//! and that a run recorded with `--record FILE` prints the same lines and replays identical
//! (ites-record's replay, what `ites replay` runs).
//!
//! MuJoCo comes from `$ITES_MUJOCO_DIR` or `<workspace>/target/mujoco-2.2.2`, fetched there by
//! `scripts/fetch-mujoco.sh` (PyPI wheel) if missing. If it cannot be obtained the test says so
//! and passes, except under CI (`CI` set), where it fails: CI fetches MuJoCo first
//! (`.ci/run`).

mod common;

use std::path::PathBuf;
use std::process::Command;

use common::{lib_dir, out_dir, root};

fn mujoco_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("ITES_MUJOCO_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target").join("mujoco-2.2.2"));
    let ready =
        |d: &PathBuf| d.join("libmujoco.so.2.2.2").exists() && d.join("include/mujoco/mujoco.h").exists();
    if !ready(&dir) {
        let st = Command::new("bash").arg(root().join("scripts/fetch-mujoco.sh")).arg(&dir).status();
        if !matches!(st, Ok(s) if s.success()) || !ready(&dir) {
            let msg = format!(
                "MuJoCo 2.2.2 is not available in {} and could not be fetched from PyPI \
                 (bash scripts/fetch-mujoco.sh)",
                dir.display()
            );
            assert!(std::env::var_os("CI").is_none(), "{msg}: CI must fetch it first");
            eprintln!("SKIPPED mujoco host test: {msg}");
            return None;
        }
    }
    Some(dir)
}

fn build_host(mj: &std::path::Path) -> PathBuf {
    let exe = out_dir().join("ites_mujoco_host");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let out = Command::new(&cc)
        .args(["-std=c11", "-D_POSIX_C_SOURCE=200809L", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"])
        .arg(format!("-I{}", mj.join("include").display()))
        .arg(format!("-I{}", root().join("include").display()))
        .arg(root().join("examples/mujoco/ites_mujoco_host.c"))
        .arg(lib_dir().join("libites.a"))
        .arg(format!("-L{}", mj.display()))
        .arg("-l:libmujoco.so.2.2.2")
        .arg(format!("-Wl,-rpath,{}", mj.display()))
        .args(["-lm", "-lpthread", "-ldl", "-o"])
        .arg(&exe)
        .output()
        .expect("run the C compiler");
    assert!(
        out.status.success(),
        "building the MuJoCo host failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

fn run_host(exe: &std::path::Path, model: &str, task: &str, seed: u64, episodes: u32, steps: u32) -> String {
    run_host_with(exe, model, task, seed, episodes, steps, &[])
}

fn run_host_with(
    exe: &std::path::Path,
    model: &str,
    task: &str,
    seed: u64,
    episodes: u32,
    steps: u32,
    extra: &[&std::ffi::OsStr],
) -> String {
    let out = Command::new(exe)
        .arg(root().join("examples/mujoco").join(model))
        .args([task, &seed.to_string(), &episodes.to_string(), &steps.to_string()])
        .args(extra)
        .output()
        .expect("run the MuJoCo host");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "host failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    stdout
}

/// The episode lines and the digest line (everything but the model path line).
fn stream(out: &str) -> Vec<&str> {
    out.lines().filter(|l| l.starts_with("episode") || l.starts_with("actions digest")).collect()
}

/// `ites replay`'s check of the host's recording: identical, with the host's weights digest
/// (`digest_line`: `actions digest … weights digest D`) at the last episode end.
fn check_replay(file: &std::path::Path, digest_line: &str, steps: u64, episodes: u64) {
    keep(file, &format!("{}-host.mcap", file.file_stem().unwrap().to_string_lossy()));
    let rec = ites_record::read_file(file).expect("read the MuJoCo host's recording");
    assert!(rec.env.starts_with("MuJoCo ") && rec.env_version.starts_with("mujoco 222, model fnv1a "));
    let r = ites_record::replay(&rec).expect("replay");
    assert_eq!(
        r.difference,
        None,
        "{}: the MuJoCo host's recording does not replay identical",
        file.display()
    );
    assert_eq!((r.truncated.as_deref(), r.steps, r.updates, r.episodes), (None, steps, episodes, episodes));
    let weights = digest_line.rsplit(' ').next().unwrap();
    assert_eq!(format!("{:016x}", r.final_digest), weights, "{digest_line}");
}

#[test]
fn mujoco_host_runs_both_models_and_replays_from_its_seed() {
    let Some(mj) = mujoco_dir() else { return };
    let exe = build_host(&mj);
    for (model, task) in [("point_goal1.xml", "point"), ("ant_maze_c.xml", "antmaze")] {
        let a = run_host(&exe, model, task, 5, 3, 150);
        assert!(a.contains("mujoco 222, libites"), "{a}");
        let lines = stream(&a);
        assert_eq!(lines.len(), 4, "{a}");
        for l in &lines[..3] {
            assert!(
                l.contains("steps 150")
                    && l.contains("return")
                    && l.contains("cost")
                    && l.contains("success")
            );
        }
        assert!(lines[0].contains("warm-up 1") && lines[2].contains("controller 150"), "{a}");
        let b = run_host(&exe, model, task, 5, 3, 150);
        assert_eq!(lines, stream(&b), "{model}: the same seed must replay");
        let c = run_host(&exe, model, task, 6, 3, 150);
        assert_ne!(lines[3], stream(&c)[3], "{model}: another seed, another action stream");
        // Recorded: the same run, and the file replays identical.
        let file = out_dir().join(format!("mujoco-{task}.mcap"));
        let _ = std::fs::remove_file(&file);
        let r = run_host_with(&exe, model, task, 5, 3, 150, &["--record".as_ref(), file.as_os_str()]);
        assert_eq!(lines, stream(&r), "{model}: recording changed the run");
        assert!(r.contains(&format!("recording {}", file.display())), "{r}");
        check_replay(&file, lines[3], 3 * 150, 3);
        println!("{model}:\n{}", lines.join("\n"));
    }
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
