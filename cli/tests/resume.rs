//! `ites train` killed with SIGKILL mid-run and resumed with `--resume` gives the
//! evaluations, final digest and policy of an uninterrupted run; `ites eval` reads what it
//! wrote.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn ites() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ites"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ites-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const RUN: &[&str] = &[
    "train",
    "--env",
    "HazardReach",
    "--preset",
    "small",
    "--steps",
    "6000",
    "--eval-every",
    "1500",
    "--checkpoint-every",
    "1000",
    "--quiet",
];

fn run_to_end(out: &Path) {
    let st = ites().args(RUN).arg("--out").arg(out).stdout(Stdio::null()).status().unwrap();
    assert!(st.success());
}

fn digest(out: &Path) -> String {
    let s = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let line = s.lines().find(|l| l.contains("\"digest\"")).expect("summary.json has a digest");
    line.trim().to_string()
}

fn checkpoints(out: &Path) -> usize {
    std::fs::read_dir(out.join("checkpoints"))
        .map(|d| {
            d.filter(|e| e.as_ref().is_ok_and(|e| e.path().extension().is_some_and(|x| x == "ckpt"))).count()
        })
        .unwrap_or(0)
}

#[test]
fn a_run_killed_with_sigkill_resumes_bit_for_bit() {
    let (whole, killed) = (scratch("whole"), scratch("killed"));
    run_to_end(&whole);

    let mut child = ites().args(RUN).arg("--out").arg(&killed).stdout(Stdio::null()).spawn().unwrap();
    let t0 = Instant::now();
    while checkpoints(&killed) < 2 {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it could be killed");
        assert!(t0.elapsed() < Duration::from_secs(300), "no checkpoint appeared");
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success(), "the run was killed, not finished");
    assert!(!killed.join("policy.itp").exists(), "killed before the end");

    let st = ites()
        .arg("train")
        .arg("--resume")
        .arg(&killed)
        .arg("--quiet")
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    assert_eq!(
        String::from_utf8(read(&whole, "evaluations.csv")).unwrap(),
        String::from_utf8(read(&killed, "evaluations.csv")).unwrap()
    );
    assert_eq!(digest(&whole), digest(&killed));
    assert!(read(&whole, "policy.itp") == read(&killed, "policy.itp"), "the same policy");
    assert_eq!(checkpoints(&killed), 2, "the newest two checkpoints are kept");

    // `ites eval` of the final checkpoint and of the policy, on the same evaluation resets.
    let last =
        std::fs::read_dir(killed.join("checkpoints")).unwrap().map(|e| e.unwrap().path()).max().unwrap();
    let mut reports = Vec::new();
    for (file, name) in [(last, "ckpt"), (killed.join("policy.itp"), "policy")] {
        let out = killed.join(format!("eval-{name}"));
        let mut cmd = ites();
        cmd.arg("eval")
            .arg(&file)
            .args(["--episodes", "4", "--seed", "9", "--env", "HazardReach", "--out"])
            .arg(&out);
        let st = cmd.stdout(Stdio::null()).status().unwrap();
        assert!(st.success(), "ites eval {name}");
        assert!(out.join("trajectory.png").exists());
        let j = std::fs::read_to_string(out.join("eval.json")).unwrap();
        let pick = |k: &str| j.lines().find(|l| l.contains(k)).unwrap().trim().to_string();
        reports.push((pick("\"mean_reward\""), pick("\"mean_cost\""), pick("\"success_rate\"")));
    }
    assert_eq!(reports[0], reports[1], "a policy evaluates like its checkpoint");
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&killed);
}

#[test]
fn resume_refuses_a_folder_without_checkpoints_and_skips_a_corrupt_one() {
    let d = scratch("corrupt");
    let st = ites().arg("train").arg("--resume").arg(&d).stderr(Stdio::piped()).output().unwrap();
    assert!(!st.status.success());
    assert!(String::from_utf8_lossy(&st.stderr).contains("no checkpoints"));

    let args: Vec<&str> = RUN.iter().map(|s| if *s == "6000" { "2500" } else { s }).collect();
    let st = ites().args(&args).arg("--out").arg(&d).stdout(Stdio::null()).status().unwrap();
    assert!(st.success());
    let before = std::fs::read(d.join("evaluations.csv")).unwrap();
    // Damage the newest checkpoint: resume falls back to the one before and still ends on
    // the same results.
    let mut all: Vec<_> =
        std::fs::read_dir(d.join("checkpoints")).unwrap().map(|e| e.unwrap().path()).collect();
    all.sort();
    let newest = all.last().unwrap();
    let mut b = std::fs::read(newest).unwrap();
    let mid = b.len() / 2;
    b[mid] ^= 0x40;
    std::fs::write(newest, &b).unwrap();
    std::fs::remove_file(d.join("policy.itp")).unwrap();
    let out = ites().arg("train").arg("--resume").arg(&d).arg("--quiet").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("skipping"));
    assert_eq!(std::fs::read(d.join("evaluations.csv")).unwrap(), before);
    let _ = std::fs::remove_dir_all(&d);
}
