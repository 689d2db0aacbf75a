//! Recording a built-in training loop (`ites::train::Trainer`): what `ites train --record`
//! and the Python package's `ites.train(record=…)` do.

use std::path::Path;

use ites::train::{EvalResult, Trainer};

use crate::log::Level;
use crate::{RecordError, Recorder, SceneFrames, StepMetrics};

/// The version recorded for a built-in environment: its dynamics version.
pub fn builtin_env_version(env: &str) -> Result<String, RecordError> {
    ites::sim::registry::version(env)
        .map(|v| v.to_string())
        .map_err(|e| RecordError::NotARecording(format!("{e}")))
}

/// Starts recording the run's agent into `path`, drawing the episodes `frames` selects, with
/// per-step metrics for `steps`. A resumed run's recording (`resumed`) starts from a
/// checkpoint of the run, embedded in the file.
pub fn open(
    path: &Path,
    tr: &mut Trainer,
    env: &str,
    frames: SceneFrames,
    steps: StepMetrics,
    resumed: bool,
) -> Result<Recorder, RecordError> {
    let start = if resumed { Some(tr.save_checkpoint(&[]).map_err(train_err)?) } else { None };
    let scene = tr.eval_scene();
    let mut r =
        Recorder::create_from(path, &mut tr.agent, env, &builtin_env_version(env)?, start.as_deref())?;
    r.draw_scenes(frames, &scene);
    r.set_step_metrics(steps);
    Ok(r)
}

fn train_err(e: ites::train::TrainError) -> RecordError {
    match e {
        ites::train::TrainError::Agent(e) => RecordError::Agent(e),
        e => RecordError::Corrupt(e.to_string()),
    }
}

/// Logs an evaluation's numbers (`foxglove.Log`, level info; warning when the mean episode
/// cost is over the limit).
pub fn log_eval(rec: &mut Recorder, r: &EvalResult, lambda: f64, cost_limit: f64) {
    let over = r.mean_cost > cost_limit;
    let level = if over { Level::Warning } else { Level::Info };
    let text = format!(
        "evaluation at step {}: {} episodes, success {:.3}, goals {:.2}, reward {:.3}, cost {:.2}{}, cost rate {:.4}, lambda {:.4}",
        r.step,
        r.episodes,
        r.success_rate,
        r.goals_per_episode,
        r.mean_reward,
        r.mean_cost,
        if over { format!(" (over the limit {cost_limit})") } else { String::new() },
        r.cost_rate,
        lambda
    );
    rec.log(level, "ites.eval", &text);
}
