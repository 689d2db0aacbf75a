//! `ites bench --only checkpoint`: checkpoint and policy sizes per preset, and the time to
//! save, write (crash-safe, with fsync), read back and load them.

use std::fmt::Write as _;
use std::time::Instant;

use ites::ites::checkpoint;
use ites::ites::{Agent, Algo, Config, Preset};
use ites::math::persist;
use ites::sim::registry;
use ites::train::{Trainer, task_from_spec};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Seconds of the median of 5 runs of `f`.
fn time(mut f: impl FnMut()) -> f64 {
    median(
        (0..5)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

fn mib(b: usize) -> f64 {
    b as f64 / (1 << 20) as f64
}

pub fn run() -> String {
    let mut s = String::from(
        "## Checkpoints (ITES; after the steps shown, schedule scaled to 20 000 steps; median of 5)\n\n\
         | preset | environment | steps | checkpoint MiB | + bytes per stored step | policy KiB | save ms | write+fsync ms | read ms | load ms (into an agent) | from_checkpoint ms (new agent) | policy load ms | save MB/s | load MB/s |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let dir = std::env::temp_dir().join(format!("ites-ckpt-bench-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    for (preset, env, steps) in [
        (Preset::AntMaze, "SafeAntMazeC", 3_000u64),
        (Preset::Pusher, "SafePusher", 3_000),
        (Preset::SafetyGym, "PointGoal1", 5_000),
        (Preset::SafetyGymSmall, "PointGoal1", 5_000),
        (Preset::Small, "HazardReach", 5_000),
    ] {
        let Ok(e) = registry::make(env) else { continue };
        let mut cfg = Config::preset(preset, Algo::Ites, task_from_spec(e.spec()));
        cfg.scale_schedule_to(20_000);
        let Ok(mut tr) = Trainer::with_config(env, cfg.clone(), 1) else { continue };
        let mut sizes = Vec::new();
        for target in [steps / 2, steps] {
            while tr.agent.total_steps() < target {
                if tr.train_episode().is_err() {
                    break;
                }
            }
            let Ok(b) = tr.agent.save_checkpoint(&[]) else { continue };
            sizes.push((tr.agent.total_steps(), b.len()));
        }
        let [(s1, b1), (s2, b2)] = sizes[..] else { continue };
        let per_step = (b2 as f64 - b1 as f64) / (s2 as f64 - s1 as f64).max(1.0);
        let agent = &tr.agent;
        let bytes = agent.save_checkpoint(&[]).unwrap_or_default();
        let policy = agent.save_policy().unwrap_or_default();
        let path = dir.join("bench.ckpt");
        let save = time(|| {
            let _ = agent.save_checkpoint(&[]);
        });
        let write = time(|| {
            let _ = checkpoint::save(&path, &bytes);
        });
        let read = time(|| {
            let _ = checkpoint::read(&path);
        });
        let Ok(mut target) = Agent::new(&cfg, 2) else { continue };
        let load = time(|| {
            let _ = target.load_checkpoint(&bytes);
        });
        let create = time(|| {
            let _ = Agent::from_checkpoint(&bytes);
        });
        let policy_load = time(|| {
            let _ = Agent::from_policy(&policy);
        });
        let mb = bytes.len() as f64 / 1e6;
        let _ = writeln!(
            s,
            "| {} | {env} | {s2} | {:.2} | {per_step:.0} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} | {:.0} | {:.0} |",
            preset.name(),
            mib(bytes.len()),
            policy.len() as f64 / 1024.0,
            save * 1e3,
            write * 1e3,
            read * 1e3,
            load * 1e3,
            create * 1e3,
            policy_load * 1e3,
            mb / save,
            mb / load,
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    // The checksum every save writes and every load checks, alone: the slicing-by-8 tables
    // against the path `crc32` takes on this CPU, over 32 MiB.
    let data: Vec<u8> = (0..32u32 << 20).map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8).collect();
    let gbs = |secs: f64| data.len() as f64 / 1e9 / secs;
    let tables = time(|| {
        std::hint::black_box(persist::crc32_tables(0, std::hint::black_box(&data)));
    });
    let taken = time(|| {
        std::hint::black_box(persist::crc32(std::hint::black_box(&data)));
    });
    #[cfg(target_arch = "x86_64")]
    let folding = std::is_x86_feature_detected!("pclmulqdq");
    #[cfg(not(target_arch = "x86_64"))]
    let folding = false;
    let _ = writeln!(
        s,
        "\nCRC-32 over 32 MiB: slicing-by-8 tables {:.2} GB/s; `crc32` as it runs here ({}) {:.2} GB/s ({:.1}x).",
        gbs(tables),
        if folding { "folding with pclmulqdq" } else { "the tables" },
        gbs(taken),
        tables / taken,
    );
    s.push_str(
        "\n`+ bytes per stored step`: how much a checkpoint grows per training step while the \
         replay rings fill (rings are saved only as far as they are filled; they stop growing at \
         their capacity).\n",
    );
    s
}
