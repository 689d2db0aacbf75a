//! `ites.train`: the loop of `ites train` (cli/src/main.rs) with the same outputs —
//! `summary.json`, `evaluations.csv`, `curves.png`, `trajectory.png`, `policy.itp` and
//! `checkpoints/step-*.ckpt` with the CLI's run-state section, so that `ites train --resume
//! DIR` and `ites eval` read what it writes (and `ites.train(resume=DIR)` reads what the CLI
//! writes). The printed lines are those of `ites train --quiet`.
//!
//! The loop runs with the GIL released; it takes it back to print, to call the callback and
//! to check for Ctrl-C between episodes.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use ites::ites::checkpoint;
use ites::ites::{Agent, Config, Mode, Preset, Transition};
use ites::math::Rng;
use ites::sim::{ResetMode, registry};
use ites::train::{
    EvalResult, Trainer, default_preset_for_env, default_steps, primary_metric, task_from_spec,
};
use numpy::PyArray1;
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::config::{PyConfig, parse_algo, parse_preset};
use crate::errors::{AgentResult, agent_err, raise, record_err, train_err};

#[allow(dead_code)]
#[path = "../../cli/src/plot.rs"]
mod plot;
#[allow(dead_code)]
#[path = "../../cli/src/png.rs"]
mod png;

/// `ites train`'s arguments.
struct TrainArgs {
    env: String,
    algo: String,
    steps: Option<u64>,
    seed: u64,
    out: Option<PathBuf>,
    preset: Option<String>,
    reference_schedule: bool,
    eval_every: Option<u64>,
    eval_episodes: Option<usize>,
    set: Vec<String>,
    checkpoint_every: Option<u64>,
    keep_checkpoints: usize,
    resume: Option<PathBuf>,
    record: Option<PathBuf>,
    verbose: bool,
    callback: Option<Py<PyAny>>,
}

fn io(e: impl std::fmt::Display) -> PyErr {
    PyOSError::new_err(e.to_string())
}

/// Prints a line through Python's `print` (so that notebooks show it).
fn say(verbose: bool, line: &str) -> PyResult<()> {
    if !verbose {
        return Ok(());
    }
    Python::attach(|py| {
        let kw = PyDict::new(py);
        kw.set_item("flush", true)?;
        py.import("builtins")?.getattr("print")?.call((line,), Some(&kw))?;
        Ok(())
    })
}

/// The configuration and step budget of a run (`run_config` of the CLI).
fn run_config(a: &TrainArgs) -> PyResult<(Config, u64, Preset)> {
    let algo = parse_algo(&a.algo)?;
    let env = registry::make(&a.env).py()?;
    let preset = match &a.preset {
        Some(p) => parse_preset(p)?,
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
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| PyValueError::new_err(format!("set {kv}: expected FIELD=VALUE")))?;
        cfg.set(k.trim(), v).py()?;
    }
    cfg.validate().py()?;
    Ok((cfg, steps, preset))
}

/// What `ites train` keeps of its own loop in a checkpoint (section `CLIS`, text).
const CLI_STATE: [u8; 4] = *b"CLIS";

/// The run's settings and history (the CLI's `RunState`, same text form).
#[derive(Clone, Debug, Default)]
struct RunState {
    env: String,
    preset: String,
    seed: u64,
    steps: u64,
    seconds: f64,
    checkpoint_seconds: f64,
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

/// The newest checkpoint of `dir` that reads back whole.
fn latest_checkpoint(dir: &Path, verbose: bool) -> PyResult<(Trainer, RunState, PathBuf)> {
    let all = checkpoints_in(dir);
    if all.is_empty() {
        return Err(io(format!("{}: no checkpoints/*.ckpt to resume from", dir.display())));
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
                say(verbose, &format!("warning: skipping {}: {e}", path.display()))?;
                why.push(format!("{}: {e}", path.display()));
            }
        }
    }
    Err(io(format!("no checkpoint of {} could be read:\n  {}", dir.display(), why.join("\n  "))))
}

fn write_checkpoint(out: &Path, tr: &Trainer, st: &RunState, keep: usize) -> PyResult<f64> {
    let t0 = Instant::now();
    let dir = out.join("checkpoints");
    std::fs::create_dir_all(&dir).map_err(io)?;
    let text = st.to_text();
    let bytes = tr.save_checkpoint(&[(CLI_STATE, text.as_bytes())]).map_err(train_err)?;
    let path = dir.join(format!("step-{:010}.ckpt", tr.agent.total_steps()));
    checkpoint::save(&path, &bytes).py()?;
    let all = checkpoints_in(out);
    for old in &all[..all.len().saturating_sub(keep.max(1))] {
        let _ = std::fs::remove_file(old);
    }
    Ok(t0.elapsed().as_secs_f64())
}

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

/// An evaluation as a dict (the columns of evaluations.csv, plus λ).
fn eval_dict<'py>(
    py: Python<'py>,
    r: &EvalResult,
    episodes: u64,
    lambda: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("step", r.step)?;
    d.set_item("episodes", episodes)?;
    d.set_item("success_rate", r.success_rate)?;
    d.set_item("goals_per_episode", r.goals_per_episode)?;
    d.set_item("mean_cost", r.mean_cost)?;
    d.set_item("mean_reward", r.mean_reward)?;
    d.set_item("cost_rate", r.cost_rate)?;
    d.set_item("mean_steps", r.mean_steps)?;
    d.set_item("lambda", lambda)?;
    Ok(d)
}

fn write_outputs(out: &Path, cfg: &Config, preset: Preset, st: &RunState, digest: u64) -> PyResult<()> {
    std::fs::write(out.join("evaluations.csv"), st.csv()).map_err(io)?;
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
    std::fs::write(out.join("summary.json"), j).map_err(io)?;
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
    let mut f = std::fs::File::create(out.join("curves.png")).map_err(io)?;
    f.write_all(&png).map_err(io)?;
    Ok(())
}

/// Ctrl-C between episodes.
fn check_signals() -> PyResult<()> {
    Python::attach(|py| py.check_signals())
}

/// The loop of `ites train`. Returns the output directory and whether the callback stopped it.
fn run(a: TrainArgs) -> PyResult<(PathBuf, bool)> {
    let v = a.verbose;
    let (mut tr, mut st, out, cfg, preset) = match &a.resume {
        Some(dir) => {
            let (tr, mut st, path) = latest_checkpoint(dir, v)?;
            if let Some(s) = a.steps {
                st.steps = s;
            }
            let cfg = tr.agent.config().clone();
            let preset = Preset::parse(&st.preset)
                .ok_or_else(|| PyValueError::new_err("the checkpoint names an unknown preset"))?;
            say(
                v,
                &format!(
                    "ites train: resuming {} at step {} of {} from {}",
                    dir.display(),
                    tr.agent.total_steps(),
                    st.steps,
                    path.display()
                ),
            )?;
            (tr, st, dir.clone(), cfg, preset)
        }
        None => {
            let (cfg, steps, preset) = run_config(&a)?;
            let out = a
                .out
                .clone()
                .unwrap_or_else(|| PathBuf::from(format!("runs/{}-{}-s{}", a.env, a.algo, a.seed)));
            std::fs::create_dir_all(&out).map_err(io)?;
            for old in checkpoints_in(&out) {
                std::fs::remove_file(old).map_err(io)?;
            }
            let tr = Trainer::with_config(&a.env, cfg.clone(), a.seed).map_err(train_err)?;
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
    // `ites train --record`: every training and evaluation episode (the scene of the first
    // evaluation episode of each evaluation, with its per-step metrics).
    let mut rec = match &a.record {
        Some(path) => Some(
            ites_record::run::open(
                path,
                &mut tr,
                &st.env,
                ites_record::SceneFrames::FirstEval,
                ites_record::StepMetrics::Drawn,
                a.resume.is_some(),
            )
            .map_err(record_err)?,
        ),
        None => None,
    };
    let rec_check = |rec: &Option<ites_record::Recorder>| -> PyResult<()> {
        match rec.as_ref().and_then(|r| r.error()) {
            Some(e) => Err(raise("RecordingError", format!("recording: {e}"), |_| Ok(()))),
            None => Ok(()),
        }
    };
    let cost_limit = cfg.task.cost_limit as f64;
    let steps = st.steps;
    say(
        v,
        &format!(
            "ites train: {} on {} ({} steps, seed {}, preset {}), cost limit {}, out {}",
            cfg.algo.name(),
            st.env,
            steps,
            st.seed,
            preset.name(),
            cfg.task.cost_limit as f64,
            out.display()
        ),
    )?;
    let started = Instant::now();
    let seconds_before = st.seconds;
    say(v, EVAL_HEADER)?;
    for (r, ep, lambda) in &st.evals {
        say(v, &eval_row(r, *ep, *lambda))?;
    }
    let eval_episodes = cfg.schedule.eval_episodes;
    let callback = a.callback.as_ref();
    // Runs an evaluation, prints its row and tells the callback; false: the callback asked to stop.
    let eval_now =
        |tr: &mut Trainer, st: &mut RunState, rec: &mut Option<ites_record::Recorder>| -> PyResult<bool> {
            let r = tr.evaluate_with(eval_episodes, rec).map_err(train_err)?;
            rec_check(rec)?;
            if let Some(rec) = rec {
                ites_record::run::log_eval(rec, &r, tr.agent.lambda(), cost_limit);
            }
            let (episodes, lambda) = (tr.train_episodes, tr.agent.lambda());
            say(v, &eval_row(&r, episodes, lambda))?;
            st.evals.push((r, episodes, lambda));
            match callback {
                None => Ok(true),
                Some(cb) => Python::attach(|py| {
                    let res = cb.bind(py).call1((eval_dict(py, &r, episodes, lambda)?,))?;
                    // Only `False` stops the run (None, the usual return, goes on).
                    let stop = res.is_instance_of::<pyo3::types::PyBool>() && !res.is_truthy()?;
                    Ok(!stop)
                }),
            }
        };
    let every = a.checkpoint_every;
    let mut next_ckpt = match every {
        Some(n) if n > 0 => (tr.agent.total_steps() / n + 1) * n,
        _ => u64::MAX,
    };
    let mut stopped = false;
    while tr.agent.total_steps() < steps {
        check_signals()?;
        let (_, rep) = tr.train_episode_with(&mut rec).map_err(train_err)?;
        rec_check(&rec)?;
        let mut save = false;
        if rep.eval_due {
            let go_on = eval_now(&mut tr, &mut st, &mut rec)?;
            st.seconds = seconds_before + started.elapsed().as_secs_f64();
            write_outputs(&out, &cfg, preset, &st, tr.agent.digest())?;
            save = every.is_none();
            stopped = !go_on;
        }
        if tr.agent.total_steps() >= next_ckpt {
            save = true;
            let n = every.unwrap_or(1).max(1);
            next_ckpt = (tr.agent.total_steps() / n + 1) * n;
        }
        if save {
            st.seconds = seconds_before + started.elapsed().as_secs_f64();
            st.checkpoint_seconds += write_checkpoint(&out, &tr, &st, a.keep_checkpoints)?;
        }
        if stopped {
            break;
        }
    }
    if st.evals.last().map(|e| e.0.step) != Some(tr.agent.total_steps()) {
        eval_now(&mut tr, &mut st, &mut rec)?;
    }
    if let Some(r) = rec.take() {
        r.finish().map_err(record_err)?;
    }
    st.seconds = seconds_before + started.elapsed().as_secs_f64();
    if every != Some(0) {
        st.checkpoint_seconds += write_checkpoint(&out, &tr, &st, a.keep_checkpoints)?;
    }
    checkpoint::save(&out.join("policy.itp"), &tr.agent.save_policy().py()?).py()?;
    let mut traj = Vec::new();
    let (ep, scene) = tr.eval_trajectory(0, &mut traj).map_err(train_err)?;
    std::fs::write(out.join("trajectory.png"), ites::sim::render::render_png(&scene, &traj, 600))
        .map_err(io)?;
    say(
        v,
        &format!(
            "evaluation episode drawn in trajectory.png: {} steps, reward {:.2}, cost {:.1}, success {}",
            ep.steps, ep.reward, ep.cost, ep.success
        ),
    )?;
    write_outputs(&out, &cfg, preset, &st, tr.agent.digest())?;
    let secs = st.seconds;
    say(
        v,
        &format!(
            "done: {} steps in {:.0} s ({:.0} steps/s); results in {}",
            tr.agent.total_steps(),
            secs,
            tr.agent.total_steps() as f64 / secs.max(1e-9),
            out.display()
        ),
    )?;
    Ok((out, stopped))
}

/// The loop of `ites train` (see `ites.train` for the arguments). Returns the output
/// directory and whether the callback stopped the run early.
#[pyfunction]
#[pyo3(signature = (env = "PointGoal1".to_string(), algo = "ites".to_string(), steps = None, seed = 0,
                    out = None, preset = None, reference_schedule = false, eval_every = None,
                    eval_episodes = None, set = Vec::new(), checkpoint_every = None,
                    keep_checkpoints = 2, resume = None, record = None, verbose = true, callback = None))]
#[allow(clippy::too_many_arguments)]
fn train(
    py: Python<'_>,
    env: String,
    algo: String,
    steps: Option<u64>,
    seed: u64,
    out: Option<PathBuf>,
    preset: Option<String>,
    reference_schedule: bool,
    eval_every: Option<u64>,
    eval_episodes: Option<usize>,
    set: Vec<String>,
    checkpoint_every: Option<u64>,
    keep_checkpoints: usize,
    resume: Option<PathBuf>,
    record: Option<PathBuf>,
    verbose: bool,
    callback: Option<Py<PyAny>>,
) -> PyResult<(PathBuf, bool)> {
    let args = TrainArgs {
        env,
        algo,
        steps,
        seed,
        out,
        preset,
        reference_schedule,
        eval_every,
        eval_episodes,
        set,
        checkpoint_every,
        keep_checkpoints,
        resume,
        record,
        verbose,
        callback,
    };
    py.detach(|| run(args))
}

/// `ites sweep`'s plot: mean reward and cost curves per algorithm, with the cost limit.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn sweep_plot(
    curves: Vec<(String, Vec<(f64, f64)>, Vec<(f64, f64)>)>,
    limit: f64,
    path: PathBuf,
) -> PyResult<()> {
    let colors = [[0, 90, 200], [230, 120, 0], [40, 160, 60], [160, 40, 160], [120, 120, 120], [0, 160, 160]];
    let perf_s: Vec<plot::Series> = curves
        .iter()
        .enumerate()
        .map(|(i, (al, p, _))| plot::Series {
            label: al,
            points: p,
            color: colors[i % colors.len()],
            faint: false,
        })
        .collect();
    let cost_s: Vec<plot::Series> = curves
        .iter()
        .enumerate()
        .map(|(i, (al, _, c))| plot::Series {
            label: al,
            points: c,
            color: colors[i % colors.len()],
            faint: false,
        })
        .collect();
    let mut c = plot::Canvas::new(900, 360);
    plot::panel(&mut c, 0, 0, 450, 360, "EPISODE REWARD", &perf_s, None);
    plot::panel(&mut c, 450, 0, 450, 360, "EPISODE COST", &cost_s, Some((limit, "LIMIT")));
    std::fs::write(path, png::encode_rgb(c.width, c.height, &c.rgb)).map_err(io)
}

/// What the agent did at every step of a run.
#[derive(Default)]
struct Collect {
    actions: Vec<f32>,
    rewards: Vec<f32>,
    costs: Vec<f32>,
}

/// One episode of `env` with `agent`, written out as `Trainer`'s loop does it (so that the
/// actions of every step can be kept).
fn collect_episode(
    agent: &mut Agent,
    env: &mut dyn ites::sim::Env,
    rng: &mut Rng,
    (reset, mode): (ResetMode, Mode),
    c: &mut Collect,
) -> PyResult<()> {
    env.reset(rng, reset);
    let (mut obs, mut ag, mut g) =
        (env.observation().to_vec(), env.achieved_goal().to_vec(), env.desired_goal().to_vec());
    let mut action = vec![0.0; env.spec().action_dim];
    agent.begin_episode(&obs, &ag, &g, mode).py()?;
    loop {
        agent.act(&obs, &ag, &g, &mut action).py()?;
        let out = env.step(&action).py()?;
        let done = out.terminated || out.truncated;
        c.actions.extend_from_slice(&action);
        c.rewards.push(out.reward);
        c.costs.push(out.cost);
        let tr = Transition {
            reward: out.reward,
            cost: out.cost,
            next_obs: env.observation(),
            next_achieved_goal: env.achieved_goal(),
            done,
        };
        agent.step(&tr).py()?;
        obs.copy_from_slice(env.observation());
        ag.copy_from_slice(env.achieved_goal());
        g.copy_from_slice(env.desired_goal());
        if done {
            return Ok(());
        }
    }
}

/// For the determinism tests: `episodes` training episodes (with `eval_episodes` evaluation
/// episodes whenever an update says one is due), entirely in Rust, twice: with the kernel's
/// training loop (`ites::train::Trainer`, what `ites train` runs) and with that loop written
/// out here, which keeps every action. Returns the actions of every step (training and
/// evaluation, in order, flattened), their rewards and costs, the final digest of the
/// written-out loop, the number of evaluations, and the final digest of the `Trainer` run.
#[pyfunction]
#[pyo3(signature = (env, config, seed, episodes, eval_episodes = 0))]
#[allow(clippy::type_complexity)]
fn reference_run<'py>(
    py: Python<'py>,
    env: &str,
    config: PyRef<'py, PyConfig>,
    seed: u64,
    episodes: usize,
    eval_episodes: usize,
) -> PyResult<(
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<f32>>,
    u64,
    usize,
    u64,
)> {
    let cfg = config.inner.clone();
    let name = env.to_string();
    let (c, digest, evals, trainer_digest) = py.detach(move || -> PyResult<(Collect, u64, usize, u64)> {
        // The kernel's loop.
        let mut tr = Trainer::with_config(&name, cfg.clone(), seed).map_err(train_err)?;
        for _ in 0..episodes {
            let (_, rep) = tr.train_episode().map_err(train_err)?;
            if rep.eval_due && eval_episodes > 0 {
                tr.evaluate(eval_episodes).map_err(train_err)?;
            }
        }
        let trainer_digest = tr.agent.digest();
        // The same loop written out (the streams and task order of `Trainer`).
        let mut agent = Agent::new(&cfg, seed).map_err(agent_err)?;
        let mut env = registry::make(&name).py()?;
        let mut eval_env = registry::make(&name).py()?;
        let (mut reset_rng, mut eval_rng) =
            (Rng::stream(seed, "train.reset"), Rng::stream(seed, "eval.reset"));
        let mut c = Collect::default();
        let (mut evals, mut eval_task) = (0, 0);
        for _ in 0..episodes {
            collect_episode(
                &mut agent,
                env.as_mut(),
                &mut reset_rng,
                (ResetMode::Train, Mode::Train),
                &mut c,
            )?;
            let rep = agent.update().map_err(agent_err)?;
            if rep.eval_due && eval_episodes > 0 {
                for _ in 0..eval_episodes {
                    let mode = (ResetMode::Eval(eval_task), Mode::Eval);
                    collect_episode(&mut agent, eval_env.as_mut(), &mut eval_rng, mode, &mut c)?;
                    eval_task += 1;
                }
                evals += 1;
            }
        }
        Ok((c, agent.digest(), evals, trainer_digest))
    })?;
    Ok((
        PyArray1::from_vec(py, c.actions),
        PyArray1::from_vec(py, c.rewards),
        PyArray1::from_vec(py, c.costs),
        digest,
        evals,
        trainer_digest,
    ))
}

/// For the overhead measurement: seconds per agent step of evaluation episodes (`act`, the
/// environment's step, `step`) driven from Rust, over `steps` steps.
#[pyfunction]
fn bench_rust_loop(
    py: Python<'_>,
    env: &str,
    config: PyRef<'_, PyConfig>,
    seed: u64,
    steps: usize,
) -> PyResult<f64> {
    let cfg = config.inner.clone();
    let name = env.to_string();
    py.detach(move || -> PyResult<f64> {
        let mut env = registry::make(&name).py()?;
        let mut agent = Agent::new(&cfg, seed).map_err(agent_err)?;
        let mut rng = Rng::stream(seed, "train.reset");
        let spec = env.spec().clone();
        let (mut obs, mut ag, mut g) =
            (vec![0.0; spec.obs_dim], vec![0.0; spec.goal_dim], vec![0.0; spec.goal_dim]);
        let mut action = vec![0.0; spec.action_dim];
        let mut begin = |env: &mut Box<dyn ites::sim::Env>,
                         agent: &mut Agent,
                         obs: &mut Vec<f32>,
                         ag: &mut Vec<f32>,
                         g: &mut Vec<f32>|
         -> PyResult<()> {
            env.reset(&mut rng, ResetMode::Train);
            obs.copy_from_slice(env.observation());
            ag.copy_from_slice(env.achieved_goal());
            g.copy_from_slice(env.desired_goal());
            agent.begin_episode(obs, ag, g, Mode::Eval).py()
        };
        begin(&mut env, &mut agent, &mut obs, &mut ag, &mut g)?;
        let t0 = Instant::now();
        for _ in 0..steps {
            agent.act(&obs, &ag, &g, &mut action).py()?;
            let s = env.step(&action).py()?;
            let done = s.terminated || s.truncated;
            agent
                .step(&Transition {
                    reward: s.reward,
                    cost: s.cost,
                    next_obs: env.observation(),
                    next_achieved_goal: env.achieved_goal(),
                    done,
                })
                .py()?;
            if done {
                begin(&mut env, &mut agent, &mut obs, &mut ag, &mut g)?;
            } else {
                obs.copy_from_slice(env.observation());
                ag.copy_from_slice(env.achieved_goal());
                g.copy_from_slice(env.desired_goal());
            }
        }
        Ok(t0.elapsed().as_secs_f64() / steps.max(1) as f64)
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_plot, m)?)?;
    m.add_function(wrap_pyfunction!(reference_run, m)?)?;
    m.add_function(wrap_pyfunction!(bench_rust_loop, m)?)?;
    Ok(())
}
