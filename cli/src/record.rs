//! `ites train --record`, `ites replay`, `ites inspect` (docs/recording.md).

use std::io::Write as _;
use std::path::Path;

use ites::ites::Mode;
use ites::train::Trainer;
use ites_record::layout::Message;
use ites_record::{Recorder, Recording, SceneFrames, StepMetrics};

type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// Starts recording the run's agent into `path` (`ites_record::run::open`).
pub fn open(
    path: &Path,
    tr: &mut Trainer,
    env: &str,
    frames: SceneFrames,
    steps: StepMetrics,
    resumed: bool,
) -> Res<Recorder> {
    Ok(ites_record::run::open(path, tr, env, frames, steps, resumed)
        .map_err(|e| format!("--record {}: {e}", path.display()))?)
}

pub use ites_record::run::log_eval;

/// The recorder's first write error, as an error of the run.
pub fn check(rec: &Option<Recorder>) -> Res<()> {
    match rec.as_ref().and_then(|r| r.error()) {
        Some(e) => Err(format!("recording: {e}").into()),
        None => Ok(()),
    }
}

/// Finishes the recording and says what it holds.
pub fn close(r: Recorder, path: &Path) -> Res<()> {
    let (steps, updates, episodes) = r.counts();
    r.finish()?;
    let size = std::fs::metadata(path)?.len();
    println!(
        "recording: {} ({size} bytes: {steps} steps, {updates} updates, {episodes} episodes)",
        path.display()
    );
    Ok(())
}

/// `ites replay [--resimulate] FILE`: 0 when every output is identical, 1 otherwise.
pub fn replay(path: &Path, resimulate: bool) -> Res<i32> {
    let rec = ites_record::read_file(path)?;
    let r = if resimulate { ites_record::resimulate(&rec)? } else { ites_record::replay(&rec)? };
    if let Some(why) = &r.truncated {
        println!(
            "truncated: {why}; replaying up to the last complete episode ({} episodes; {} messages after it ignored)",
            complete_episodes(&rec),
            r.ignored
        );
    }
    match &r.difference {
        None => {
            println!(
                "identical: {} steps, {} updates, {} episodes, final digest {:016x}{}",
                r.steps,
                r.updates,
                r.episodes,
                r.final_digest,
                if resimulate {
                    format!(" (environment {} v{} re-simulated)", rec.env, rec.env_version)
                } else {
                    String::new()
                }
            );
            Ok(0)
        }
        Some(d) => {
            println!("differs at {d}");
            Ok(1)
        }
    }
}

/// Complete episodes in the recording.
fn complete_episodes(rec: &Recording) -> usize {
    rec.messages[..rec.complete_prefix()].iter().filter(|(_, m)| matches!(m, Message::End(_))).count()
}

/// `ites inspect FILE`.
pub fn inspect(path: &Path) -> Res<()> {
    let rec = ites_record::read_file(path)?;
    // Write errors (a closed pipe) are errors, not panics.
    let mut o = std::io::stdout().lock();
    let m = &rec.metadata;
    let get = |k: &str| m.get(k).map(String::as_str).unwrap_or("?");
    writeln!(o, "file: {} ({} bytes)", path.display(), rec.size)?;
    match &rec.stopped {
        Some(why) => writeln!(o, "state: truncated or damaged ({why})"),
        None if !rec.complete => writeln!(o, "state: truncated (no data end)"),
        None => writeln!(o, "state: complete"),
    }?;
    writeln!(o, "format version: {}, kernel version: {}", get("format_version"), get("kernel_version"))?;
    writeln!(
        o,
        "environment: {} (version {}), seed {}, algorithm {}",
        rec.env,
        rec.env_version,
        rec.seed,
        rec.config.algo.name()
    )?;
    writeln!(
        o,
        "configuration hash: {} (obs {}, goal {}, action {}, episode length {})",
        get("config_hash"),
        rec.dims.obs,
        rec.dims.goal,
        rec.dims.action,
        rec.config.task.episode_len
    )?;
    writeln!(o, "channels:")?;
    for c in &rec.channels {
        writeln!(o, "  {:>3} {:<16} encoding {:<16} {} messages", c.id, c.topic, c.encoding, c.messages)?;
    }
    let (mut begins, mut steps, mut updates, mut ends) = (0, 0, 0, 0);
    for (_, msg) in &rec.messages {
        match msg {
            Message::Begin(_) => begins += 1,
            Message::Step(..) => steps += 1,
            Message::Update(..) => updates += 1,
            Message::End(_) => ends += 1,
        }
    }
    writeln!(o, "messages: {begins} episode begins, {steps} steps, {updates} updates, {ends} episode ends")?;
    writeln!(o, "episodes:")?;
    writeln!(
        o,
        "  {:>5} {:<5} {:>6} {:>10} {:>8} {:>7}  digest",
        "#", "mode", "steps", "return", "cost", "success"
    )?;
    for (_, msg) in &rec.messages {
        if let Message::End(e) = msg {
            let mode = if e.mode == Mode::Train { "train" } else { "eval" };
            writeln!(
                o,
                "  {:>5} {:<5} {:>6} {:>10.3} {:>8.1} {:>7}  {:016x}",
                e.index, mode, e.steps, e.ret, e.cost, e.success, e.digest
            )?;
        }
    }
    let tail = rec.messages.len() - rec.complete_prefix();
    if tail > 0 {
        writeln!(o, "{tail} messages after the last complete episode")?;
    }
    Ok(())
}
