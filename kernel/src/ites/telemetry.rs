//! Telemetry: fixed-size records of what the agent was given and what it produced, for a
//! recorder outside the step path (docs/recording.md).
//!
//! The agent owns one [`Telemetry`], its vectors sized in [`Agent::new`](super::Agent::new)
//! and counted in [`Agent::memory_bytes`](super::Agent::memory_bytes). While telemetry is on
//! ([`Agent::set_telemetry`](super::Agent::set_telemetry)), `begin_episode`, `act`, `step` and
//! `update_slice` copy their inputs and outputs into it (a few slice copies, no allocation);
//! while it is off (the default) they only test a flag. A host or recorder reads the records
//! through [`Agent::telemetry`](super::Agent::telemetry) after each call and copies out what it
//! keeps. A call that fails leaves the records of the last successful call.

use super::agent::{Mode, UpdateReport};
use super::config::Task;

/// What [`Agent::begin_episode`](super::Agent::begin_episode) was given and what it proposed.
#[derive(Clone, Debug, PartialEq)]
pub struct BeginRecord {
    pub mode: Mode,
    pub obs: Vec<f32>,
    pub achieved_goal: Vec<f32>,
    pub goal: Vec<f32>,
    /// The relative subgoal proposed for the first step.
    pub subgoal: Vec<f32>,
    /// The cost model's probability that that subgoal is unsafe (see
    /// [`StepRecord::subgoal_risk`]).
    pub subgoal_risk: f32,
}

/// One agent step: the inputs of [`Agent::act`](super::Agent::act) and
/// [`Agent::step`](super::Agent::step) and what they produced.
#[derive(Clone, Debug, PartialEq)]
pub struct StepRecord {
    pub mode: Mode,
    // `act`'s inputs.
    pub obs: Vec<f32>,
    pub achieved_goal: Vec<f32>,
    pub goal: Vec<f32>,
    // `act`'s outputs.
    pub action: Vec<f32>,
    /// The relative subgoal the action was chosen for.
    pub subgoal: Vec<f32>,
    /// That subgoal was proposed at this step.
    pub new_subgoal: bool,
    /// The action was a random warm-up action.
    pub warm_up: bool,
    // `step`'s inputs (the transition).
    pub reward: f32,
    pub cost: f32,
    pub next_obs: Vec<f32>,
    pub next_achieved_goal: Vec<f32>,
    pub done: bool,
    // `step`'s outputs.
    /// The relative subgoal after the step (transitioned, or newly proposed).
    pub next_subgoal: Vec<f32>,
    /// The high-level safety verdict on `next_subgoal` from the next state: the cost model's
    /// probability that the absolute subgoal (the next state's goal coordinates plus the
    /// subgoal) is unsafe, P(c = 1 | g, s′), as the manager's safety term sees it. NaN where
    /// the configuration has no cost model (HRAC, TD3-LAG, …). Computed only while telemetry
    /// is on: one forward pass of the cost model per step, which changes no state.
    pub subgoal_risk: f32,
    /// λ after the step.
    pub lambda: f64,
    /// Training steps so far, after the step.
    pub total_steps: u64,
    /// Steps of the running episode, after the step.
    pub episode_steps: u64,
}

/// One [`Agent::update_slice`](super::Agent::update_slice) call (an
/// [`Agent::update`](super::Agent::update) is one with `max_units = u64::MAX`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateRecord {
    pub max_units: u64,
    pub report: UpdateReport,
}

/// The agent's telemetry records (the last call of each kind).
#[derive(Clone, Debug)]
pub struct Telemetry {
    pub(crate) on: bool,
    pub begin: BeginRecord,
    pub step: StepRecord,
    pub update: UpdateRecord,
    /// Scratch: the absolute subgoal of a risk query.
    pub(crate) g_abs: Vec<f32>,
}

impl Telemetry {
    pub(crate) fn new(t: &Task) -> Telemetry {
        let (o, g, a) = (t.obs_dim, t.goal_dim, t.action_dim);
        Telemetry {
            on: false,
            begin: BeginRecord {
                mode: Mode::Train,
                obs: vec![0.0; o],
                achieved_goal: vec![0.0; g],
                goal: vec![0.0; g],
                subgoal: vec![0.0; g],
                subgoal_risk: f32::NAN,
            },
            step: StepRecord {
                mode: Mode::Train,
                obs: vec![0.0; o],
                achieved_goal: vec![0.0; g],
                goal: vec![0.0; g],
                action: vec![0.0; a],
                subgoal: vec![0.0; g],
                new_subgoal: false,
                warm_up: false,
                reward: 0.0,
                cost: 0.0,
                next_obs: vec![0.0; o],
                next_achieved_goal: vec![0.0; g],
                done: false,
                next_subgoal: vec![0.0; g],
                subgoal_risk: f32::NAN,
                lambda: 0.0,
                total_steps: 0,
                episode_steps: 0,
            },
            update: UpdateRecord::default(),
            g_abs: vec![0.0; g],
        }
    }

    /// Heap bytes of [`Telemetry::new`].
    pub(crate) fn memory_bytes(t: &Task) -> usize {
        let (o, g, a) = (t.obs_dim, t.goal_dim, t.action_dim);
        // begin: obs + 3 goal-sized; step: 2 obs + 5 goal-sized + action; g_abs.
        (3 * o + 9 * g + a) * size_of::<f32>()
    }

    /// Whether the agent fills the records.
    pub fn is_on(&self) -> bool {
        self.on
    }
}

/// A host loop's listener: told after each successful call of the agent, it reads
/// [`Agent::telemetry`](super::Agent::telemetry) (a recorder implements it; `()` listens to
/// nothing). `end_episode` comes once an episode is over: after its last `step` for an
/// evaluation episode, after the update that followed it for a training episode.
pub trait Observer {
    fn begin(&mut self, _agent: &super::Agent) {}
    fn step(&mut self, _agent: &super::Agent) {}
    fn update(&mut self, _agent: &super::Agent) {}
    /// `success`: the host's success test for the episode.
    fn end_episode(&mut self, _agent: &super::Agent, _success: bool) {}
}

impl Observer for () {}

/// An optional listener (`None` listens to nothing).
impl<T: Observer> Observer for Option<T> {
    fn begin(&mut self, agent: &super::Agent) {
        if let Some(o) = self {
            o.begin(agent);
        }
    }
    fn step(&mut self, agent: &super::Agent) {
        if let Some(o) = self {
            o.step(agent);
        }
    }
    fn update(&mut self, agent: &super::Agent) {
        if let Some(o) = self {
            o.update(agent);
        }
    }
    fn end_episode(&mut self, agent: &super::Agent, success: bool) {
        if let Some(o) = self {
            o.end_episode(agent, success);
        }
    }
}
