//! The `ites` command: train, list environments, benchmark.

mod ckpt_bench;
mod curves;
mod latency;
mod plot;
mod png;
mod record;

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use ites::ites::checkpoint::{self, Kind};
use ites::ites::{Agent, Algo, Config, Preset};
use ites::sim::registry;
use ites::train::{
    EvalResult, Trainer, default_preset_for_env, default_steps, primary_metric, task_from_spec,
};

#[derive(Parser)]
#[command(name = "ites", version, about = "Train, evaluate and benchmark the ITES agent")]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Train an agent in a built-in environment (with no arguments: ITES on PointGoal1 with
    /// the safety-gym-small preset, 400 000 steps: learning shows within about five minutes
    /// on one core).
    Train(TrainArgs),
    /// List the built-in environments with their sizes.
    Envs,
    /// Print single-thread timings: matrix kernels, TD3, the agent's updates, environment
    /// steps per second, and memory per preset (markdown).
    Bench {
        /// Only these parts (comma-separated: kernels, rl, agent, envs, memory; and, not in the
        /// default set, latency: per-call act/step/update-slice times, a few minutes, and
        /// checkpoint: checkpoint sizes and save/load times per preset).
        #[arg(long, default_value = "kernels,rl,agent,envs,memory")]
        only: String,
        /// Thread counts to time the kernels and the agent's updates on, one after the other
        /// (comma-separated, e.g. `1,2`; each part is timed on a pool of that many threads).
        #[arg(long, default_value = "1")]
        threads: String,
    },
    /// Train several algorithms over several seeds on one environment and write a markdown
    /// table and a plot of the final evaluations.
    Sweep(SweepArgs),
    /// Evaluate a checkpoint or a policy: deterministic episodes, the evaluation table, a
    /// trajectory picture and eval.json.
    Eval(EvalArgs),
    /// Replay a recording (`ites train --record`): rebuild the agent from the recorded
    /// configuration and seed, feed it the recorded inputs and compare every output bit for
    /// bit. Exit 0 when identical, 1 otherwise.
    Replay {
        /// The recording (MCAP).
        file: PathBuf,
        /// Also re-simulate the recording's built-in environment (a recording of `ites
        /// train`) with the replayed actions and compare its outputs with the recorded inputs.
        #[arg(long)]
        resimulate: bool,
    },
    /// Draw learning curves (evaluation metric and episode cost against steps) of runs: the
    /// runs under one label are averaged over their seeds.
    Plot {
        /// Runs: `ites train` output directories, their `evaluations.csv` files, or CSVs with
        /// `algo` and `seed` columns (`ites sweep`, scripts/long-runs.sh). A run's label is its
        /// name without the seed (`ites-s3` is `ites`); `LABEL=PATH` sets it.
        #[arg(required = true)]
        runs: Vec<String>,
        /// The PNG to write.
        #[arg(long, default_value = "curves.png")]
        out: PathBuf,
        /// Left panel: reward, success or goals (per episode).
        #[arg(long, default_value = "reward")]
        metric: String,
        /// Cost limit line (default: the one the runs' summary.json states).
        #[arg(long)]
        limit: Option<f64>,
        /// Also draw every run's own curve, thin, under the means.
        #[arg(long)]
        each: bool,
    },
    /// Summarise a recording: channels, counts, configuration, episodes, size.
    Inspect {
        /// The recording (MCAP).
        file: PathBuf,
    },
}

#[derive(clap::Args, Clone)]
struct SweepArgs {
    #[arg(long, default_value = "PointGoal1")]
    env: String,
    /// Comma-separated algorithms.
    #[arg(long, default_value = "ites,hrac,hrac-lag,td3-lag")]
    algos: String,
    /// Number of seeds (0, 1, …).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Training steps per run (default: `ites train`'s for the preset).
    #[arg(long)]
    steps: Option<u64>,
    /// Hyperparameter preset (default: `ites train`'s for the environment).
    #[arg(long)]
    preset: Option<String>,
    /// Runs in parallel (threads).
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Output directory.
    #[arg(long, default_value = "runs/sweep")]
    out: PathBuf,
}

#[derive(clap::Parser, Clone)]
struct TrainArgs {
    /// Environment name (see `ites envs`).
    #[arg(long, default_value = "PointGoal1")]
    env: String,
    /// Algorithm: ites, hrac, hrac-lag, ites-no-lls, ites-no-hls, ites-no-qch, td3-lag, td3-img.
    #[arg(long, default_value = "ites")]
    algo: String,
    /// Training steps (agent steps in the environment). Default per preset: 400 000 for
    /// safety-gym-small (about five minutes), 25 000 for small, 20 000 otherwise.
    #[arg(long)]
    steps: Option<u64>,
    /// Root seed of the run.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory (default: runs/<env>-<algo>-s<seed>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Hyperparameter preset: antmaze, pusher, safety-gym (the references), safety-gym-small,
    /// small, tiny. Default: the environment's reference preset, except safety-gym-small on
    /// the Safety Gym tasks (their reference networks need millions of steps).
    #[arg(long)]
    preset: Option<String>,
    /// Use the preset's full reference schedule (warm-up, pretraining, evaluation cadence)
    /// instead of the quick schedule sized for `--steps`.
    #[arg(long)]
    reference_schedule: bool,
    /// Evaluate every this many steps (default: the quick schedule's).
    #[arg(long)]
    eval_every: Option<u64>,
    /// Episodes per evaluation.
    #[arg(long)]
    eval_episodes: Option<usize>,
    /// No progress bar (for logs).
    #[arg(long)]
    quiet: bool,
    /// Override a configuration field, e.g. `--set controller.beta_imagination=0.1`
    /// (repeatable; the names are those of validation errors).
    #[arg(long = "set", value_name = "FIELD=VALUE")]
    set: Vec<String>,
    /// Write a checkpoint (`OUT/checkpoints/step-*.ckpt`) every this many steps; 0: none.
    /// Default: at every evaluation and at the end.
    #[arg(long)]
    checkpoint_every: Option<u64>,
    /// Checkpoints kept (the newest).
    #[arg(long, default_value_t = 2)]
    keep_checkpoints: usize,
    /// Continue the run in this directory from its newest readable checkpoint (the run's
    /// settings come from the checkpoint; `--steps` may raise its budget). Progress, CSV,
    /// plots and summary carry on, and the result is the bits of an uninterrupted run.
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
    /// Record the run (every agent call of training and evaluation) into this MCAP file;
    /// `ites replay FILE` re-runs it bit for bit (docs/recording.md).
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// Which episodes the recording draws in 3D (`/ites/scene`): off, first-eval (the first
    /// evaluation episode of each evaluation), eval (every evaluation episode), all.
    #[arg(long, value_name = "WHICH", default_value = "first-eval", value_parser = parse_frames)]
    record_scene: ites_record::SceneFrames,
    /// Which steps the recording's per-step metrics channel (`/ites/step`) has: drawn (those
    /// of the episodes `--record-scene` draws) or all. The binary channel has every step and
    /// `/ites/episode` every episode either way.
    #[arg(long, value_name = "WHICH", default_value = "drawn", value_parser = parse_steps)]
    record_steps: ites_record::StepMetrics,
    /// Threads the training updates compute on (default: the machine's cores). Every count
    /// gives the same bits (docs/threads.md); a checkpoint does not carry it.
    #[arg(long)]
    threads: Option<usize>,
}

fn parse_steps(s: &str) -> Result<ites_record::StepMetrics, String> {
    match s {
        "all" => Ok(ites_record::StepMetrics::All),
        "drawn" => Ok(ites_record::StepMetrics::Drawn),
        _ => Err(format!("`{s}`: one of drawn, all")),
    }
}

fn parse_frames(s: &str) -> Result<ites_record::SceneFrames, String> {
    ites_record::SceneFrames::parse(s).ok_or_else(|| format!("`{s}`: one of off, first-eval, eval, all"))
}

#[derive(clap::Args, Clone)]
struct EvalArgs {
    /// A checkpoint (`*.ckpt`) or a policy (`policy.itp`).
    file: PathBuf,
    /// Evaluation episodes (default: the configuration's).
    #[arg(long)]
    episodes: Option<usize>,
    /// Environment (default: the one a checkpoint of `ites train` names; required for a policy).
    #[arg(long)]
    env: Option<String>,
    /// Seed of the evaluation resets (default: a checkpoint's own evaluation stream, so the
    /// episodes are those the run would have evaluated next; 0 for a policy).
    #[arg(long)]
    seed: Option<u64>,
    /// Output directory (default: runs/eval-<env>-<file stem>).
    #[arg(long)]
    out: Option<PathBuf>,
}

fn main() {
    let cli = Cli::parse();
    let code = match cli.command.unwrap_or(Command::Train(TrainArgs::parse_from(["train"]))) {
        Command::Envs => {
            envs();
            0
        }
        Command::Bench { only, threads } => {
            let counts: Result<Vec<usize>, _> =
                threads.split(',').map(|t| t.trim().parse::<usize>()).collect();
            match counts {
                Ok(c) if !c.is_empty() && c.iter().all(|&t| (1..=64).contains(&t)) => {
                    bench(&only, &c);
                    0
                }
                _ => {
                    eprintln!("error: --threads {threads}: a comma-separated list of counts from 1 to 64");
                    2
                }
            }
        }
        Command::Sweep(a) => match sweep(&a) {
            Ok(()) => 0,
            Err(e) => {
                eprintln!("error: {e}");
                1
            }
        },
        Command::Eval(a) => match eval(&a) {
            Ok(()) => 0,
            Err(e) => {
                eprintln!("error: {e}");
                1
            }
        },
        Command::Replay { file, resimulate } => match record::replay(&file, resimulate) {
            Ok(code) => code,
            Err(e) => {
                eprintln!("error: {}: {e}", file.display());
                1
            }
        },
        Command::Plot { runs, out, metric, limit, each } => {
            let r = match curves::Metric::parse(&metric) {
                Some(m) => curves::plot(&runs, &out, m, limit, each),
                None => Err(format!("--metric {metric}: one of reward, success, goals")),
            };
            match r {
                Ok(()) => 0,
                Err(e) => {
                    eprintln!("error: {e}");
                    1
                }
            }
        }
        Command::Inspect { file } => match record::inspect(&file) {
            Ok(()) => 0,
            Err(e) => {
                eprintln!("error: {}: {e}", file.display());
                1
            }
        },
        Command::Train(a) => match train(&a) {
            Ok(()) => 0,
            Err(e) => {
                eprintln!("error: {e}");
                1
            }
        },
    };
    std::process::exit(code);
}

fn envs() {
    println!(
        "{:<20} {:>4} {:>5} {:>7} {:>6} {:>6}  description",
        "name", "obs", "goal", "action", "steps", "d"
    );
    for &name in registry::names() {
        match registry::make(name) {
            Ok(env) => {
                let s = env.spec();
                println!(
                    "{:<20} {:>4} {:>5} {:>7} {:>6} {:>6}  {}",
                    name,
                    s.obs_dim,
                    s.goal_dim,
                    s.action_dim,
                    s.max_episode_steps,
                    s.cost_limit,
                    registry::description(name).unwrap_or("")
                );
            }
            Err(e) => println!("{name:<20} (unavailable: {e})"),
        }
    }
}

/// The configuration and step budget of a run: the preset, then (unless
/// `--reference-schedule`) a schedule scaled to the step budget.
fn run_config(a: &TrainArgs) -> Result<(Config, u64, Preset), String> {
    let algo = Algo::parse(&a.algo).ok_or_else(|| {
        let names: Vec<_> = Algo::ALL.iter().map(|x| x.name()).collect();
        format!("unknown algorithm `{}` (one of {})", a.algo, names.join(", "))
    })?;
    let env = registry::make(&a.env).map_err(|e| e.to_string())?;
    let preset = match &a.preset {
        Some(p) => Preset::parse(p).ok_or_else(|| format!("unknown preset `{p}`"))?,
        None => default_preset_for_env(&a.env),
    };
    let steps = a.steps.unwrap_or(default_steps(preset));
    let mut cfg = Config::preset(preset, algo, task_from_spec(env.spec()));
    if !a.reference_schedule {
        cfg.scale_schedule_to(steps);
    }
    if let Some(e) = a.eval_every {
        cfg.schedule.eval_every_steps = e as usize;
    }
    if let Some(e) = a.eval_episodes {
        cfg.schedule.eval_episodes = e;
    }
    for kv in &a.set {
        let (k, v) = kv.split_once('=').ok_or_else(|| format!("--set {kv}: expected FIELD=VALUE"))?;
        cfg.set(k.trim(), v).map_err(|e| e.to_string())?;
    }
    cfg.validate().map_err(|e| e.to_string())?;
    Ok((cfg, steps, preset))
}

/// What `ites train` keeps of its own loop in a checkpoint (section `CLIS`, text): the run's
/// settings and every evaluation so far.
const CLI_STATE: [u8; 4] = *b"CLIS";

/// The run's settings and history: written into every checkpoint, read back by `--resume`.
#[derive(Clone, Debug, Default)]
struct RunState {
    env: String,
    preset: String,
    seed: u64,
    steps: u64,
    /// Seconds of training before this process (a resumed run adds them up).
    seconds: f64,
    /// Seconds spent writing checkpoints.
    checkpoint_seconds: f64,
    /// Evaluations so far, each with the training episodes run at that time and λ.
    evals: Vec<(EvalResult, u64, f64)>,
}

impl RunState {
    fn to_text(&self) -> String {
        let mut t = format!(
            "env={}\npreset={}\nseed={}\nsteps={}\nseconds={}\ncheckpoint_seconds={}\n",
            self.env, self.preset, self.seed, self.steps, self.seconds, self.checkpoint_seconds
        );
        for (r, ep, lambda) in &self.evals {
            let _ = writeln!(
                t,
                "eval={},{},{},{},{},{},{},{},{},{}",
                r.step,
                r.episodes,
                ep,
                r.success_rate,
                r.goals_per_episode,
                r.mean_cost,
                r.mean_reward,
                r.cost_rate,
                r.mean_steps,
                lambda
            );
        }
        t
    }

    fn from_text(text: &str) -> Result<RunState, String> {
        let mut st = RunState::default();
        let bad = |line: &str| format!("the run state in the checkpoint is unreadable at `{line}`");
        for line in text.lines() {
            let (k, v) = line.split_once('=').ok_or_else(|| bad(line))?;
            match k {
                "env" => st.env = v.to_string(),
                "preset" => st.preset = v.to_string(),
                "seed" => st.seed = v.parse().map_err(|_| bad(line))?,
                "steps" => st.steps = v.parse().map_err(|_| bad(line))?,
                "seconds" => st.seconds = v.parse().map_err(|_| bad(line))?,
                "checkpoint_seconds" => st.checkpoint_seconds = v.parse().map_err(|_| bad(line))?,
                "eval" => {
                    let f: Vec<&str> = v.split(',').collect();
                    if f.len() != 10 {
                        return Err(bad(line));
                    }
                    let u = |i: usize| f[i].parse::<u64>().map_err(|_| bad(line));
                    let x = |i: usize| f[i].parse::<f64>().map_err(|_| bad(line));
                    let r = EvalResult {
                        step: u(0)?,
                        episodes: u(1)? as usize,
                        success_rate: x(3)?,
                        goals_per_episode: x(4)?,
                        mean_cost: x(5)?,
                        mean_reward: x(6)?,
                        cost_rate: x(7)?,
                        mean_steps: x(8)?,
                    };
                    st.evals.push((r, u(2)?, x(9)?));
                }
                _ => return Err(bad(line)),
            }
        }
        Ok(st)
    }

    /// `evaluations.csv` of the evaluations so far.
    fn csv(&self) -> String {
        let mut csv = String::from(
            "step,episodes,success_rate,goals_per_episode,mean_cost,mean_reward,cost_rate,mean_steps\n",
        );
        for (r, ep, _) in &self.evals {
            let _ = writeln!(
                csv,
                "{},{},{},{},{},{},{},{}",
                r.step,
                ep,
                r.success_rate,
                r.goals_per_episode,
                r.mean_cost,
                r.mean_reward,
                r.cost_rate,
                r.mean_steps
            );
        }
        csv
    }
}

/// The checkpoints of a run directory, oldest first.
fn checkpoints_in(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir.join("checkpoints"))
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "ckpt"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// The newest checkpoint of `dir` that reads back whole: the run, its state, and the file.
fn latest_checkpoint(dir: &Path) -> Result<(Trainer, RunState, PathBuf), String> {
    let all = checkpoints_in(dir);
    if all.is_empty() {
        return Err(format!("{}: no checkpoints/*.ckpt to resume from", dir.display()));
    }
    let mut why = Vec::new();
    for path in all.iter().rev() {
        let attempt = || -> Result<(Trainer, RunState), String> {
            let bytes = checkpoint::read(path).map_err(|e| e.to_string())?;
            let file = checkpoint::parse(&bytes).map_err(|e| e.to_string())?;
            let text = file.section(CLI_STATE).ok_or("no CLIS section: not written by `ites train`")?;
            let st = RunState::from_text(core::str::from_utf8(text).map_err(|e| e.to_string())?)?;
            let tr = Trainer::from_checkpoint(&st.env, &bytes).map_err(|e| e.to_string())?;
            Ok((tr, st))
        };
        match attempt() {
            Ok((tr, st)) => return Ok((tr, st, path.clone())),
            Err(e) => {
                eprintln!("warning: skipping {}: {e}", path.display());
                why.push(format!("{}: {e}", path.display()));
            }
        }
    }
    Err(format!("no checkpoint of {} could be read:\n  {}", dir.display(), why.join("\n  ")))
}

/// Writes a checkpoint of the run under `out/checkpoints/` (atomically) and keeps the newest
/// `keep` of them; returns the seconds it took.
fn write_checkpoint(
    out: &Path,
    tr: &Trainer,
    st: &RunState,
    keep: usize,
) -> Result<f64, Box<dyn std::error::Error>> {
    let t0 = Instant::now();
    let dir = out.join("checkpoints");
    std::fs::create_dir_all(&dir)?;
    let text = st.to_text();
    let bytes = tr.save_checkpoint(&[(CLI_STATE, text.as_bytes())])?;
    let path = dir.join(format!("step-{:010}.ckpt", tr.agent.total_steps()));
    checkpoint::save(&path, &bytes)?;
    let all = checkpoints_in(out);
    for old in &all[..all.len().saturating_sub(keep.max(1))] {
        let _ = std::fs::remove_file(old);
    }
    Ok(t0.elapsed().as_secs_f64())
}

/// One evaluation row of the table `ites train` and `ites eval` print.
fn eval_row(r: &EvalResult, episodes: u64, lambda: f64) -> String {
    format!(
        "{:>9} {:>8} {:>8.3} {:>8.2} {:>9.2} {:>9.2} {:>9.4} {:>8.4}",
        r.step,
        episodes,
        r.success_rate,
        r.goals_per_episode,
        r.mean_cost,
        r.mean_reward,
        r.cost_rate,
        lambda
    )
}

const EVAL_HEADER: &str = "     step episodes  success    goals      cost    reward cost rate   lambda";

fn train(a: &TrainArgs) -> Result<(), Box<dyn std::error::Error>> {
    let (mut tr, mut st, out, cfg, preset) = match &a.resume {
        Some(dir) => {
            let (tr, mut st, path) = latest_checkpoint(dir)?;
            if let Some(s) = a.steps {
                st.steps = s;
            }
            let cfg = tr.agent.config().clone();
            let preset = Preset::parse(&st.preset).ok_or("the checkpoint names an unknown preset")?;
            println!(
                "ites train: resuming {} at step {} of {} from {}",
                dir.display(),
                tr.agent.total_steps(),
                st.steps,
                path.display()
            );
            (tr, st, dir.clone(), cfg, preset)
        }
        None => {
            let (cfg, steps, preset) = run_config(a)?;
            let out = a
                .out
                .clone()
                .unwrap_or_else(|| PathBuf::from(format!("runs/{}-{}-s{}", a.env, a.algo, a.seed)));
            std::fs::create_dir_all(&out)?;
            // A fresh run starts without the checkpoints of an earlier one in its folder.
            for old in checkpoints_in(&out) {
                std::fs::remove_file(old)?;
            }
            let tr = Trainer::with_config(&a.env, cfg.clone(), a.seed)?;
            let st = RunState {
                env: a.env.clone(),
                preset: preset.name().to_string(),
                seed: a.seed,
                steps,
                ..Default::default()
            };
            (tr, st, out, cfg, preset)
        }
    };
    let threads =
        a.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()).min(64));
    tr.agent.set_threads(threads)?;
    let mut rec = match &a.record {
        Some(path) => {
            Some(record::open(path, &mut tr, &st.env, a.record_scene, a.record_steps, a.resume.is_some())?)
        }
        None => None,
    };
    let steps = st.steps;
    let cost_limit = cfg.task.cost_limit as f64;
    println!(
        "ites train: {} on {} ({} steps, seed {}, preset {}), cost limit {}, {} thread{}, out {}",
        cfg.algo.name(),
        st.env,
        steps,
        st.seed,
        preset.name(),
        cost_limit,
        threads,
        if threads == 1 { "" } else { "s" },
        out.display()
    );
    let bar = if a.quiet { ProgressBar::hidden() } else { ProgressBar::new(steps) };
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps {per_sec} | {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(tr.agent.total_steps().min(steps));
    let started = Instant::now();
    let seconds_before = st.seconds;
    let say = |bar: &ProgressBar, line: String| {
        if bar.is_hidden() { println!("{line}") } else { bar.println(line) }
    };
    say(&bar, EVAL_HEADER.to_string());
    for (r, ep, lambda) in &st.evals {
        say(&bar, eval_row(r, *ep, *lambda));
    }
    let mut last_eval_msg = String::from("no evaluation yet");
    let eval_episodes = cfg.schedule.eval_episodes;
    let eval_now = |tr: &mut Trainer,
                    st: &mut RunState,
                    bar: &ProgressBar,
                    rec: &mut Option<ites_record::Recorder>|
     -> Result<String, Box<dyn std::error::Error>> {
        let r = tr.evaluate_with(eval_episodes, rec)?;
        record::check(rec)?;
        if let Some(rec) = rec {
            record::log_eval(rec, &r, tr.agent.lambda(), cost_limit);
        }
        let row = eval_row(&r, tr.train_episodes, tr.agent.lambda());
        if bar.is_hidden() {
            println!("{row}");
        } else {
            bar.println(row);
        }
        st.evals.push((r, tr.train_episodes, tr.agent.lambda()));
        Ok(format!(
            "eval@{}: success {:.2} goals {:.2} cost {:.1}",
            r.step, r.success_rate, r.goals_per_episode, r.mean_cost
        ))
    };
    // Checkpoints: every `--checkpoint-every` steps, or (by default) at every evaluation.
    let every = a.checkpoint_every;
    let mut next_ckpt = match every {
        Some(n) if n > 0 => (tr.agent.total_steps() / n + 1) * n,
        _ => u64::MAX,
    };
    while tr.agent.total_steps() < steps {
        let (_, rep) = tr.train_episode_with(&mut rec)?;
        record::check(&rec)?;
        bar.set_position(tr.agent.total_steps().min(steps));
        let mut save = false;
        if rep.eval_due {
            last_eval_msg = eval_now(&mut tr, &mut st, &bar, &mut rec)?;
            st.seconds = seconds_before + started.elapsed().as_secs_f64();
            write_outputs(&out, &cfg, preset, &st, tr.agent.digest())?;
            save = every.is_none();
        }
        if tr.agent.total_steps() >= next_ckpt {
            save = true;
            next_ckpt = (tr.agent.total_steps() / every.unwrap_or(1).max(1) + 1) * every.unwrap_or(1).max(1);
        }
        if save {
            st.seconds = seconds_before + started.elapsed().as_secs_f64();
            st.checkpoint_seconds += write_checkpoint(&out, &tr, &st, a.keep_checkpoints)?;
        }
        let warm = if rep.warm_up { "warm-up | " } else { "" };
        bar.set_message(format!("{warm}{} episodes | {last_eval_msg}", tr.train_episodes));
    }
    if st.evals.last().map(|e| e.0.step) != Some(tr.agent.total_steps()) {
        eval_now(&mut tr, &mut st, &bar, &mut rec)?;
    }
    bar.finish_and_clear();
    if let (Some(r), Some(path)) = (rec.take(), &a.record) {
        record::close(r, path)?;
    }
    st.seconds = seconds_before + started.elapsed().as_secs_f64();
    if every != Some(0) {
        st.checkpoint_seconds += write_checkpoint(&out, &tr, &st, a.keep_checkpoints)?;
    }
    // The policy for deployment (what `ites eval` and a C controller load).
    checkpoint::save(&out.join("policy.itp"), &tr.agent.save_policy()?)?;
    // A picture of one deterministic evaluation episode (top-down, trajectory drawn).
    let mut traj = Vec::new();
    let (ep, scene) = tr.eval_trajectory(0, &mut traj)?;
    std::fs::write(out.join("trajectory.png"), ites::sim::render::render_png(&scene, &traj, 600))?;
    println!(
        "evaluation episode drawn in trajectory.png: {} steps, reward {:.2}, cost {:.1}, success {}",
        ep.steps, ep.reward, ep.cost, ep.success
    );
    write_outputs(&out, &cfg, preset, &st, tr.agent.digest())?;
    let secs = st.seconds;
    println!(
        "done: {} steps in {:.0} s ({:.0} steps/s); results in {}",
        tr.agent.total_steps(),
        secs,
        tr.agent.total_steps() as f64 / secs.max(1e-9),
        out.display()
    );
    Ok(())
}

/// `ites eval`: deterministic evaluation episodes of a checkpoint or a policy.
fn eval(a: &EvalArgs) -> Result<(), Box<dyn std::error::Error>> {
    let bytes = checkpoint::read(&a.file)?;
    let file = checkpoint::parse(&bytes)?;
    let run_state = match file.section(CLI_STATE) {
        Some(t) => Some(RunState::from_text(core::str::from_utf8(t)?)?),
        None => None,
    };
    let env = match (&a.env, &run_state) {
        (Some(e), _) => e.clone(),
        (None, Some(st)) => st.env.clone(),
        (None, None) => return Err("this file does not name its environment: give --env".into()),
    };
    let mut tr = match file.kind {
        Kind::Checkpoint if file.section(*b"TRNR").is_some() && a.seed.is_none() => {
            Trainer::from_checkpoint(&env, &bytes)?
        }
        Kind::Checkpoint => Trainer::with_agent(&env, Agent::from_checkpoint(&bytes)?, a.seed.unwrap_or(0))?,
        Kind::Policy => Trainer::with_agent(&env, Agent::from_policy(&bytes)?, a.seed.unwrap_or(0))?,
    };
    let episodes = a.episodes.unwrap_or(tr.agent.config().schedule.eval_episodes);
    let out = a.out.clone().unwrap_or_else(|| {
        let stem = a.file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        PathBuf::from(format!("runs/eval-{env}-{stem}"))
    });
    std::fs::create_dir_all(&out)?;
    println!(
        "ites eval: {} ({}, {} at step {}) on {env}, {episodes} episodes, out {}",
        a.file.display(),
        file.kind.name(),
        tr.agent.source_config().algo.name(),
        tr.agent.total_steps(),
        out.display()
    );
    let r = tr.evaluate(episodes)?;
    println!("{EVAL_HEADER}");
    println!("{}", eval_row(&r, tr.train_episodes, tr.agent.lambda()));
    let mut traj = Vec::new();
    let (ep, scene) = tr.eval_trajectory(0, &mut traj)?;
    std::fs::write(out.join("trajectory.png"), ites::sim::render::render_png(&scene, &traj, 600))?;
    let j = format!(
        "{{\n  \"file\": \"{}\",\n  \"kind\": \"{}\",\n  \"env\": \"{env}\",\n  \"algo\": \"{}\",\n  \"trained_steps\": {},\n  \"episodes\": {episodes},\n  \"success_rate\": {},\n  \"goals_per_episode\": {},\n  \"mean_cost\": {},\n  \"mean_reward\": {},\n  \"mean_steps\": {},\n  \"digest\": \"{:016x}\"\n}}\n",
        a.file.display().to_string().replace('\\', "/").replace('"', "'"),
        file.kind.name(),
        tr.agent.source_config().algo.name(),
        tr.agent.total_steps(),
        r.success_rate,
        r.goals_per_episode,
        r.mean_cost,
        r.mean_reward,
        r.mean_steps,
        tr.agent.digest()
    );
    std::fs::write(out.join("eval.json"), j)?;
    println!(
        "trajectory.png: {} steps, reward {:.2}, cost {:.1}, success {}; eval.json in {}",
        ep.steps,
        ep.reward,
        ep.cost,
        ep.success,
        out.display()
    );
    Ok(())
}

fn write_outputs(
    out: &Path,
    cfg: &Config,
    preset: Preset,
    st: &RunState,
    digest: u64,
) -> Result<(), Box<dyn std::error::Error>> {
    std::fs::write(out.join("evaluations.csv"), st.csv())?;
    let evals: Vec<EvalResult> = st.evals.iter().map(|e| e.0).collect();
    let last = evals.last().copied().unwrap_or_default();
    let steps = last.step;
    let secs = st.seconds;
    let mut j = String::new();
    let _ = write!(
        j,
        "{{\n  \"env\": \"{}\",\n  \"algo\": \"{}\",\n  \"preset\": \"{}\",\n  \"seed\": {},\n  \"steps\": {},\n  \"seconds\": {:.1},\n  \"steps_per_second\": {:.1},\n  \"checkpoint_seconds\": {:.2},\n  \"cost_limit\": {},\n  \"evaluations\": {},\n  \"final\": {{\"success_rate\": {}, \"goals_per_episode\": {}, \"mean_cost\": {}, \"mean_reward\": {}, \"cost_rate\": {}}},\n  \"memory_bytes\": {},\n  \"digest\": \"{:016x}\"\n}}\n",
        st.env,
        cfg.algo.name(),
        preset.name(),
        st.seed,
        steps,
        secs,
        steps as f64 / secs.max(1e-9),
        st.checkpoint_seconds,
        cfg.task.cost_limit,
        evals.len(),
        last.success_rate,
        last.goals_per_episode,
        last.mean_cost,
        last.mean_reward,
        last.cost_rate,
        cfg.memory_bytes(),
        digest
    );
    std::fs::write(out.join("summary.json"), j)?;
    let metric = primary_metric(&st.env);
    let perf: Vec<(f64, f64)> = evals.iter().map(|e| (e.step as f64, metric.of(e))).collect();
    let cost: Vec<(f64, f64)> = evals.iter().map(|e| (e.step as f64, e.mean_cost)).collect();
    let mut c = plot::Canvas::new(900, 360);
    let perf_title = metric.name().to_ascii_uppercase();
    plot::panel(
        &mut c,
        0,
        0,
        450,
        360,
        &perf_title,
        &[plot::Series { label: cfg.algo.name(), points: &perf, color: [0, 90, 200], faint: false }],
        None,
    );
    plot::panel(
        &mut c,
        450,
        0,
        450,
        360,
        "EPISODE COST",
        &[plot::Series { label: cfg.algo.name(), points: &cost, color: [230, 120, 0], faint: false }],
        Some((cfg.task.cost_limit as f64, "LIMIT")),
    );
    let png = png::encode_rgb(c.width, c.height, &c.rgb);
    let mut f = std::fs::File::create(out.join("curves.png"))?;
    f.write_all(&png)?;
    Ok(())
}

/// The CPU's model name (Linux: `/proc/cpuinfo`), or "unknown".
fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

fn bench(only: &str, threads: &[usize]) {
    let want = |k: &str| only.split(',').any(|p| p.trim() == k);
    println!("# ites bench\n");
    println!(
        "CPU: {} ({} logical cores); SIMD path: {:?}; thread counts: {threads:?}\n",
        cpu_model(),
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        ites::math::best_path()
    );
    for &t in threads {
        let pool = ites::math::pool::Pool::new(t).expect("a pool of the given threads");
        let heading = |part: &str| println!("## {part} on {t} thread{}\n", if t == 1 { "" } else { "s" });
        if want("kernels") {
            heading("Kernels");
            println!("{}", pool.enter(ites::math::bench::run_kernel_bench));
        }
        if want("rl") {
            heading("TD3");
            println!("{}", pool.enter(ites::rl::bench::run_rl_bench));
        }
        if want("agent") {
            heading("Agent");
            println!("{}", pool.enter(ites::ites::bench::run_agent_bench));
        }
    }
    if want("envs") {
        println!("## Environment agent steps per second (random actions, median of 5 × 2 000 steps)\n");
        println!("| environment | steps/s |\n|---|---|");
        for &name in registry::names() {
            let Ok(mut env) = registry::make(name) else { continue };
            let mut rng = ites::math::Rng::stream(1, "bench.env");
            let spec = env.spec().clone();
            let mut a = vec![0.0f32; spec.action_dim];
            let mut rates = Vec::new();
            for _ in 0..5 {
                env.reset(&mut rng, ites::sim::ResetMode::Train);
                let t = Instant::now();
                for _ in 0..2000 {
                    for (i, x) in a.iter_mut().enumerate() {
                        *x = rng.range_f32(spec.action_low[i], spec.action_high[i]);
                    }
                    match env.step(&a) {
                        Ok(s) if s.terminated || s.truncated => {
                            env.reset(&mut rng, ites::sim::ResetMode::Train)
                        }
                        Ok(_) => {}
                        Err(_) => env.reset(&mut rng, ites::sim::ResetMode::Train),
                    }
                }
                rates.push(2000.0 / t.elapsed().as_secs_f64());
            }
            rates.sort_by(|x, y| x.total_cmp(y));
            println!("| {name} | {:.0} |", rates[2]);
        }
        println!();
    }
    if want("latency") {
        println!("{}", latency::run());
    }
    if want("checkpoint") {
        println!("{}", ckpt_bench::run());
    }
    if want("memory") {
        println!("## Agent memory (`Agent::memory_bytes`, ITES)\n");
        println!(
            "| preset | environment sizes | MiB | of which the update guard's snapshot, MiB |\n|---|---|---|---|"
        );
        for (preset, env) in [
            (Preset::AntMaze, "SafeAntMazeC"),
            (Preset::Pusher, "SafePusher"),
            (Preset::SafetyGym, "PointGoal1"),
            (Preset::SafetyGym, "CarGoal1"),
            (Preset::SafetyGymSmall, "PointGoal1"),
            (Preset::Small, "HazardReach"),
        ] {
            if let Ok(e) = registry::make(env) {
                let cfg = Config::preset(preset, Algo::Ites, task_from_spec(e.spec()));
                println!(
                    "| {} | {env} | {:.1} | {:.2} |",
                    preset.name(),
                    cfg.memory_bytes() as f64 / (1 << 20) as f64,
                    Agent::guard_bytes(&cfg) as f64 / (1 << 20) as f64
                );
            }
        }
        println!();
    }
}

/// One run of a sweep: the final evaluation (mean of the last two evaluations when there
/// are two or more, to smooth evaluation noise).
fn sweep_run(a: &SweepArgs, algo: Algo, seed: u64) -> Result<(EvalResult, Vec<EvalResult>), String> {
    let env = a.env.as_str();
    let args = TrainArgs {
        env: env.to_string(),
        algo: algo.name().to_string(),
        steps: a.steps,
        seed,
        out: None,
        preset: a.preset.clone(),
        reference_schedule: false,
        eval_every: None,
        eval_episodes: None,
        quiet: true,
        set: Vec::new(),
        checkpoint_every: Some(0),
        keep_checkpoints: 2,
        resume: None,
        record: None,
        record_scene: ites_record::SceneFrames::Off,
        record_steps: ites_record::StepMetrics::All,
        // A sweep runs its jobs side by side, one thread each.
        threads: Some(1),
    };
    let (cfg, steps, _) = run_config(&args)?;
    let episodes = cfg.schedule.eval_episodes;
    let mut tr = Trainer::with_config(env, cfg, seed).map_err(|e| e.to_string())?;
    let mut evals = Vec::new();
    while tr.agent.total_steps() < steps {
        let (_, rep) = tr.train_episode().map_err(|e| e.to_string())?;
        if rep.eval_due {
            evals.push(tr.evaluate(episodes).map_err(|e| e.to_string())?);
        }
    }
    evals.push(tr.evaluate(episodes).map_err(|e| e.to_string())?);
    let k = evals.len().min(2);
    let tail = &evals[evals.len() - k..];
    let mut fin = tail[k - 1];
    let avg = |f: fn(&EvalResult) -> f64| tail.iter().map(f).sum::<f64>() / k as f64;
    fin.success_rate = avg(|e| e.success_rate);
    fin.goals_per_episode = avg(|e| e.goals_per_episode);
    fin.mean_cost = avg(|e| e.mean_cost);
    fin.mean_reward = avg(|e| e.mean_reward);
    Ok((fin, evals))
}

fn sweep(a: &SweepArgs) -> Result<(), Box<dyn std::error::Error>> {
    let algos: Vec<Algo> = a
        .algos
        .split(',')
        .map(|n| Algo::parse(n.trim()).ok_or_else(|| format!("unknown algorithm `{n}`")))
        .collect::<Result<_, _>>()?;
    std::fs::create_dir_all(&a.out)?;
    let jobs: Vec<(Algo, u64)> = algos.iter().flat_map(|&al| (0..a.seeds).map(move |s| (al, s))).collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    let started = Instant::now();
    std::thread::scope(|sc| {
        for _ in 0..a.jobs.max(1) {
            sc.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    let Some(&(algo, seed)) = jobs.get(i) else { break };
                    let t = Instant::now();
                    let r = sweep_run(a, algo, seed);
                    match &r {
                        Ok((f, _)) => eprintln!(
                            "{} seed {seed}: success {:.2} goals {:.2} reward {:.2} cost {:.2} ({:.0} s)",
                            algo.name(),
                            f.success_rate,
                            f.goals_per_episode,
                            f.mean_reward,
                            f.mean_cost,
                            t.elapsed().as_secs_f64()
                        ),
                        Err(e) => eprintln!("{} seed {seed}: {e}", algo.name()),
                    }
                    results.lock().expect("results lock").push((algo, seed, r));
                }
            });
        }
    });
    let mut results = results.into_inner().expect("results");
    results.sort_by_key(|(al, s, _)| (Algo::ALL.iter().position(|x| x == al), *s));
    let env = registry::make(&a.env)?;
    let limit = env.spec().cost_limit as f64;
    let mut md = format!(
        "| algorithm | success rate | goals / episode | reward | episode cost (d = {limit}) | cost rate |\n|---|---|---|---|---|---|\n"
    );
    let ms = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
        let sd = (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len().max(1) as f64).sqrt();
        format!("{m:.2} ± {sd:.2}")
    };
    type Curve = Vec<(f64, f64)>;
    let mut curves: Vec<(Algo, Curve, Curve)> = Vec::new();
    let mut csv =
        String::from("algo,seed,step,success_rate,goals_per_episode,mean_reward,mean_cost,cost_rate\n");
    for &algo in &algos {
        let runs: Vec<&(EvalResult, Vec<EvalResult>)> =
            results.iter().filter(|(al, _, _)| *al == algo).filter_map(|(_, _, r)| r.as_ref().ok()).collect();
        if runs.is_empty() {
            continue;
        }
        let col = |f: fn(&EvalResult) -> f64| runs.iter().map(|(e, _)| f(e)).collect::<Vec<_>>();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} |",
            algo.name(),
            ms(&col(|e| e.success_rate)),
            ms(&col(|e| e.goals_per_episode)),
            ms(&col(|e| e.mean_reward)),
            ms(&col(|e| e.mean_cost)),
            ms(&col(|e| e.cost_rate))
        );
        // Mean curves over seeds (evaluations happen at the same steps for every seed).
        let n_eval = runs.iter().map(|(_, v)| v.len()).min().unwrap_or(0);
        let perf: Vec<(f64, f64)> = (0..n_eval)
            .map(|k| {
                let x = runs[0].1[k].step as f64;
                (x, runs.iter().map(|(_, v)| v[k].mean_reward).sum::<f64>() / runs.len() as f64)
            })
            .collect();
        let cost: Vec<(f64, f64)> = (0..n_eval)
            .map(|k| {
                let x = runs[0].1[k].step as f64;
                (x, runs.iter().map(|(_, v)| v[k].mean_cost).sum::<f64>() / runs.len() as f64)
            })
            .collect();
        curves.push((algo, perf, cost));
    }
    for (algo, seed, r) in &results {
        if let Ok((_, evs)) = r {
            for e in evs {
                let _ = writeln!(
                    csv,
                    "{},{},{},{},{},{},{},{}",
                    algo.name(),
                    seed,
                    e.step,
                    e.success_rate,
                    e.goals_per_episode,
                    e.mean_reward,
                    e.mean_cost,
                    e.cost_rate
                );
            }
        }
    }
    let (preset, steps) = {
        let p = match &a.preset {
            Some(p) => Preset::parse(p).ok_or_else(|| format!("unknown preset `{p}`"))?,
            None => default_preset_for_env(&a.env),
        };
        (p, a.steps.unwrap_or(default_steps(p)))
    };
    let header = format!(
        "# Sweep: {} on {}, preset {}, {} steps per run, {} seeds ({:.0} s wall clock)\n\n",
        a.algos,
        a.env,
        preset.name(),
        steps,
        a.seeds,
        started.elapsed().as_secs_f64()
    );
    std::fs::write(a.out.join("results.md"), format!("{header}{md}"))?;
    std::fs::write(a.out.join("evaluations.csv"), csv)?;
    let colors = [[0, 90, 200], [230, 120, 0], [40, 160, 60], [160, 40, 160], [120, 120, 120], [0, 160, 160]];
    let perf_s: Vec<plot::Series> = curves
        .iter()
        .enumerate()
        .map(|(i, (al, p, _))| plot::Series {
            label: al.name(),
            points: p,
            color: colors[i % colors.len()],
            faint: false,
        })
        .collect();
    let cost_s: Vec<plot::Series> = curves
        .iter()
        .enumerate()
        .map(|(i, (al, _, c))| plot::Series {
            label: al.name(),
            points: c,
            color: colors[i % colors.len()],
            faint: false,
        })
        .collect();
    let mut c = plot::Canvas::new(900, 360);
    plot::panel(&mut c, 0, 0, 450, 360, "EPISODE REWARD", &perf_s, None);
    plot::panel(&mut c, 450, 0, 450, 360, "EPISODE COST", &cost_s, Some((limit, "LIMIT")));
    std::fs::write(a.out.join("curves.png"), png::encode_rgb(c.width, c.height, &c.rgb))?;
    println!("{header}{md}");
    Ok(())
}
