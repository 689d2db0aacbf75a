//! Crash-safe checkpoint writes: a child process rewriting a large checkpoint over and over is
//! killed with SIGKILL at arbitrary moments; the file is always a whole, valid checkpoint
//! (the previous one or the new one), never a torn one.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ites::ites::checkpoint::{self, Kind};
use ites::ites::{Agent, Algo, Config, Preset, Task};

const CHILD: &str = "ITES_CHECKPOINT_WRITER";

fn agent(seed: u64) -> Agent {
    // A few megabytes (the small preset's replay rings are saved only as far as they are
    // filled, so the world-model and adjacency state make up most of it).
    let cfg = Config::preset(Preset::Small, Algo::Ites, Task::antmaze(25.0));
    Agent::new(&cfg, seed).unwrap()
}

/// The child: writes checkpoints of two agents alternately to the path in `$CHILD` until it
/// is killed (or a minute has passed).
#[test]
fn child_writer() {
    let Ok(path) = std::env::var(CHILD) else { return };
    let path = PathBuf::from(path);
    let bytes = [agent(1).save_checkpoint(&[]).unwrap(), agent(2).save_checkpoint(&[]).unwrap()];
    let t0 = Instant::now();
    let mut i = 0;
    while t0.elapsed() < Duration::from_secs(60) {
        checkpoint::save(&path, &bytes[i % 2]).unwrap();
        i += 1;
    }
}

#[test]
fn a_write_killed_midway_leaves_a_whole_checkpoint() {
    if std::env::var(CHILD).is_ok() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("ites-kill-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.ckpt");
    let want = [agent(1).save_checkpoint(&[]).unwrap(), agent(2).save_checkpoint(&[]).unwrap()];
    assert!(want[0].len() > 1 << 20, "a checkpoint large enough for writes to take a while");
    for round in 0..6u64 {
        let mut child = Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "child_writer", "--nocapture", "--test-threads", "1"])
            .env(CHILD, &path)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Wait for the first complete file, then let it run a little (a different moment each
        // round) and kill it.
        let t0 = Instant::now();
        while !path.exists() {
            assert!(t0.elapsed() < Duration::from_secs(60), "the writer never wrote");
            std::thread::sleep(Duration::from_millis(2));
        }
        std::thread::sleep(Duration::from_millis(7 + 13 * round));
        assert!(child.try_wait().unwrap().is_none(), "the writer stopped by itself");
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        let got = std::fs::read(&path).unwrap();
        let file = checkpoint::parse(&got).unwrap_or_else(|e| panic!("round {round}: torn checkpoint: {e}"));
        assert_eq!(file.kind, Kind::Checkpoint);
        assert!(
            got == want[0] || got == want[1],
            "round {round}: the file is one of the checkpoints written"
        );
        Agent::from_checkpoint(&got).unwrap();
        // Whatever temporary file the killed write left is not mistaken for a checkpoint.
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p != path {
                assert!(p.file_name().unwrap().to_string_lossy().starts_with('.'), "{}", p.display());
                std::fs::remove_file(p).unwrap();
            }
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
