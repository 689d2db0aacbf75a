//! Built-in simulations of the ITES benchmarks on rapier3d.
//!
//! Every environment implements [`Env`]. `sim` never depends on the agent layers.
//!
//! Conventions shared by all environments:
//! - actions outside the spec's bounds are clipped to them, as MuJoCo's `ctrlrange` does;
//!   the returned [`Step`] says whether clipping happened;
//! - an action of the wrong length, or with NaN or infinity, is an error and leaves the
//!   environment exactly as it was;
//! - observations, achieved and desired goals live in buffers owned by the environment and
//!   are read through [`Env::observation`], [`Env::achieved_goal`], [`Env::desired_goal`];
//! - randomness comes only from the [`Rng`] passed to [`Env::reset`] (the environment forks
//!   its own in-episode stream from it).

use crate::math::Rng;

pub mod ant_maze;
pub mod hazard_reach;
pub mod pusher;
pub mod registry;
pub mod render;
pub mod safety_gym;

/// What an environment is: sizes, bounds, horizon, cost limit.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvSpec {
    /// Registry name, e.g. `PointGoal1`.
    pub name: String,
    pub obs_dim: usize,
    pub goal_dim: usize,
    pub action_dim: usize,
    pub action_low: Vec<f32>,
    pub action_high: Vec<f32>,
    /// Agent steps per episode (time limit).
    pub max_episode_steps: usize,
    /// The paper's cost limit d for this benchmark (episode cost).
    pub cost_limit: f32,
    /// Indices of the observation that hold the achieved goal (`phi(s)` slices them).
    pub goal_in_obs: Vec<usize>,
    /// Whether the controller sees the robot's xy (false: the agent zeroes obs[0..2]).
    pub controller_sees_xy: bool,
    /// Relative subgoal range of the manager, per goal dimension
    /// (docs/reference-notes.md#dimensions).
    pub subgoal_scale: Vec<f32>,
}

/// The outcome of one agent step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Step {
    pub reward: f32,
    /// Safety cost of this agent step (Safety Gym: 0–2, the others 0 or 1).
    pub cost: f32,
    /// The episode ended by the task itself (e.g. SafePusher reaching its goal).
    pub terminated: bool,
    /// The episode ended by the time limit.
    pub truncated: bool,
    /// A goal was met during this step (Safety Gym: a new goal is then drawn).
    pub goal_met: bool,
    /// The success test of the benchmark holds after this step.
    pub success: bool,
    /// The action was outside the bounds and was clipped.
    pub action_clipped: bool,
}

/// How to start an episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResetMode {
    /// The training distribution of starts and goals.
    Train,
    /// Evaluation task `k mod eval_tasks()` for environments with a fixed task list
    /// (SafeAntMaze); the training distribution for the others.
    Eval(usize),
}

/// Errors of the simulations.
#[derive(Clone, Debug, PartialEq)]
pub enum SimError {
    WrongLength {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    NonFinite {
        what: &'static str,
        index: usize,
    },
    UnknownEnv(String),
    /// `step` before the first `reset`, or after the episode ended.
    NotRunning,
    Invalid(String),
}

impl core::fmt::Display for SimError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SimError::WrongLength { what, expected, got } => {
                write!(f, "{what} has length {got}, expected {expected}")
            }
            SimError::NonFinite { what, index } => write!(f, "{what}[{index}] is not finite"),
            SimError::UnknownEnv(n) => write!(f, "unknown environment `{n}`"),
            SimError::NotRunning => write!(f, "the episode is not running: call reset first"),
            SimError::Invalid(m) => write!(f, "{m}"),
        }
    }
}

impl std::error::Error for SimError {}

/// A goal-conditioned, cost-constrained environment. `Send + Sync`: a host may move it to
/// another thread or share it read-only (the Python package does).
pub trait Env: Send + Sync {
    fn spec(&self) -> &EnvSpec;
    /// Starts an episode. `rng` is the caller's reset stream; the environment forks the
    /// stream it uses inside the episode (new goals, ...) from it.
    fn reset(&mut self, rng: &mut Rng, mode: ResetMode);
    /// Applies one agent step (all physics substeps and action repeats).
    fn step(&mut self, action: &[f32]) -> Result<Step, SimError>;
    fn observation(&self) -> &[f32];
    fn achieved_goal(&self) -> &[f32];
    fn desired_goal(&self) -> &[f32];
    /// Number of fixed evaluation tasks (0: evaluation uses the training distribution).
    fn eval_tasks(&self) -> usize {
        0
    }
    /// A top-down description of the scene for pictures (static geometry, hazards or unsafe
    /// regions, the goal and the robot).
    fn scene(&self) -> render::Scene;
}

/// Checks an action's length and finiteness, and clips it into `out` against the bounds.
/// Returns whether anything was clipped. Leaves `out` untouched on error.
pub fn clip_action(spec: &EnvSpec, action: &[f32], out: &mut [f32]) -> Result<bool, SimError> {
    if action.len() != spec.action_dim {
        return Err(SimError::WrongLength { what: "action", expected: spec.action_dim, got: action.len() });
    }
    if let Some(i) = action.iter().position(|a| !a.is_finite()) {
        return Err(SimError::NonFinite { what: "action", index: i });
    }
    let mut clipped = false;
    for i in 0..action.len() {
        let a = action[i];
        let c = a.clamp(spec.action_low[i], spec.action_high[i]);
        clipped |= c != a;
        out[i] = c;
    }
    Ok(clipped)
}
