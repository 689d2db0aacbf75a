//! Training and evaluation of the agent in the built-in simulations.
//!
//! This module is the host loop of `docs/agent-design.md` written once for the built-in
//! environments; it is what `ites train`, the learning tests and the sweeps run. It sits
//! beside `ites` and `sim` and is the only place that joins them.

use crate::ites::agent::{Agent, HostSection, Mode, Transition};
use crate::ites::checkpoint;
use crate::ites::telemetry::Observer;
use crate::ites::{Algo, CheckpointErrorKind, Config, Error as AgentError, Preset, Task};
use crate::math::Rng;
use crate::math::persist::{Persist, PersistError, Reader, Writer};
use crate::sim::registry::{self, Family};
use crate::sim::{Env, EnvSpec, ResetMode, SimError, Step};

/// The agent's view of an environment spec.
pub fn task_from_spec(spec: &EnvSpec) -> Task {
    Task {
        obs_dim: spec.obs_dim,
        goal_dim: spec.goal_dim,
        action_dim: spec.action_dim,
        action_scale: spec
            .action_low
            .iter()
            .zip(&spec.action_high)
            .map(|(l, h)| h.abs().max(l.abs()))
            .collect(),
        goal_in_obs: spec.goal_in_obs.clone(),
        controller_sees_xy: spec.controller_sees_xy,
        subgoal_scale: spec.subgoal_scale.clone(),
        episode_len: spec.max_episode_steps,
        cost_limit: spec.cost_limit,
    }
}

/// The number an evaluation is judged by first (what `ites train` plots beside the cost).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Metric {
    /// [`EvalResult::success_rate`]: the goal-reaching benchmarks.
    SuccessRate,
    /// [`EvalResult::mean_reward`].
    EpisodeReward,
}

impl Metric {
    /// The metric's value in an evaluation.
    pub fn of(self, e: &EvalResult) -> f64 {
        match self {
            Metric::SuccessRate => e.success_rate,
            Metric::EpisodeReward => e.mean_reward,
        }
    }

    /// What the metric is called (`success rate`, `episode reward`).
    pub fn name(self) -> &'static str {
        match self {
            Metric::SuccessRate => "success rate",
            Metric::EpisodeReward => "episode reward",
        }
    }
}

/// The reference preset and the primary metric of each environment family.
pub fn family_defaults(family: Family) -> (Preset, Metric) {
    match family {
        Family::SafetyGym => (Preset::SafetyGym, Metric::EpisodeReward),
        Family::AntMaze => (Preset::AntMaze, Metric::SuccessRate),
        Family::Pusher => (Preset::Pusher, Metric::SuccessRate),
        Family::HazardReach => (Preset::Small, Metric::EpisodeReward),
    }
}

/// The preset that carries the reference hyperparameters of an environment (its family's;
/// the Safety Gym one for a name the registry does not know).
pub fn preset_for_env(name: &str) -> Preset {
    registry::family(name).map_or(Preset::SafetyGym, |f| family_defaults(f).0)
}

/// The primary metric of an environment (its family's; episode reward for a name the
/// registry does not know).
pub fn primary_metric(name: &str) -> Metric {
    registry::family(name).map_or(Metric::EpisodeReward, |f| family_defaults(f).1)
}

/// The preset `ites train` uses when none is given: the reference one
/// ([`preset_for_env`]) except on the Safety Gym tasks, where it is
/// [`Preset::SafetyGymSmall`] (the reference networks need millions of steps there; the
/// small ones learn within minutes).
pub fn default_preset_for_env(name: &str) -> Preset {
    match preset_for_env(name) {
        Preset::SafetyGym => Preset::SafetyGymSmall,
        p => p,
    }
}

/// The step budget `ites train` uses when none is given, per preset: 400 000 for
/// `safety-gym-small` (about five minutes on one core), 25 000 for `small` (the learning
/// test's budget on HazardReach), 20 000 otherwise.
pub fn default_steps(preset: Preset) -> u64 {
    match preset {
        Preset::SafetyGymSmall => 400_000,
        Preset::Small => 25_000,
        _ => 20_000,
    }
}

/// A listener of a training loop: told of every agent call ([`Observer`]) and, after
/// `begin_episode` and after each `step`, shown the environment the agent acts in (a
/// recorder draws it). `()` listens to nothing.
pub trait RunObserver: Observer {
    fn env(&mut self, _agent: &Agent, _env: &dyn Env) {}
}

impl RunObserver for () {}

impl<T: RunObserver> RunObserver for Option<T> {
    fn env(&mut self, agent: &Agent, env: &dyn Env) {
        if let Some(o) = self {
            o.env(agent, env);
        }
    }
}

/// Errors of a training run.
#[derive(Debug)]
pub enum TrainError {
    Sim(SimError),
    Agent(AgentError),
}

impl core::fmt::Display for TrainError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TrainError::Sim(e) => write!(f, "environment: {e}"),
            TrainError::Agent(e) => write!(f, "agent: {e}"),
        }
    }
}

impl std::error::Error for TrainError {}

impl From<SimError> for TrainError {
    fn from(e: SimError) -> Self {
        TrainError::Sim(e)
    }
}
impl From<AgentError> for TrainError {
    fn from(e: AgentError) -> Self {
        TrainError::Agent(e)
    }
}

/// One finished episode.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EpisodeStats {
    pub steps: usize,
    pub reward: f64,
    pub cost: f64,
    /// Goals met during the episode (Safety Gym: goals respawn, so this can exceed 1).
    pub goals_met: u32,
    /// The benchmark's success test held at the end (or at termination).
    pub success: bool,
}

/// The evaluation protocol's numbers (the paper's Metrics section).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EvalResult {
    /// Training steps when the evaluation ran.
    pub step: u64,
    pub episodes: usize,
    /// Fraction of episodes that succeeded.
    pub success_rate: f64,
    /// Mean goals met per episode (the Safety Gym "success" count).
    pub goals_per_episode: f64,
    /// Mean undiscounted episode cost Ĵ_c.
    pub mean_cost: f64,
    pub mean_reward: f64,
    /// Training cost rate ρ: total training cost / training steps so far.
    pub cost_rate: f64,
    /// Mean episode length.
    pub mean_steps: f64,
}

/// A training run: the agent, a training environment and an evaluation environment.
pub struct Trainer {
    pub agent: Agent,
    env: Box<dyn Env>,
    eval_env: Box<dyn Env>,
    reset_rng: Rng,
    eval_rng: Rng,
    obs: Vec<f32>,
    ag: Vec<f32>,
    g: Vec<f32>,
    action: Vec<f32>,
    /// Training cost accumulated so far (for the cost rate).
    pub train_cost: f64,
    pub train_episodes: u64,
    eval_task: usize,
}

impl Trainer {
    /// A run of `algo` on the environment `env_name` with the environment's preset.
    pub fn new(env_name: &str, algo: Algo, seed: u64) -> Result<Trainer, TrainError> {
        let env = registry::make(env_name)?;
        let cfg = Config::preset(preset_for_env(env_name), algo, task_from_spec(env.spec()));
        Trainer::with_config(env_name, cfg, seed)
    }

    /// A run with an explicit configuration (its task must match the environment).
    pub fn with_config(env_name: &str, cfg: Config, seed: u64) -> Result<Trainer, TrainError> {
        Trainer::with_agent(env_name, Agent::new(&cfg, seed)?, seed)
    }

    pub fn spec(&self) -> &EnvSpec {
        self.env.spec()
    }

    /// The evaluation environment's scene as it is now (its shapes: a recorder sizes its
    /// scene buffer from them).
    pub fn eval_scene(&self) -> crate::sim::render::Scene {
        self.eval_env.scene()
    }

    /// Runs one episode of `env` with `agent` in `mode`, telling `observer` of every agent call.
    fn episode(
        agent: &mut Agent,
        env: &mut dyn Env,
        rng: &mut Rng,
        (reset, mode): (ResetMode, Mode),
        buf: (&mut Vec<f32>, &mut Vec<f32>, &mut Vec<f32>, &mut Vec<f32>),
        mut on_step: impl FnMut(&[f32]),
        observer: &mut dyn RunObserver,
    ) -> Result<EpisodeStats, TrainError> {
        let (obs, ag, g, action) = buf;
        env.reset(rng, reset);
        obs.copy_from_slice(env.observation());
        ag.copy_from_slice(env.achieved_goal());
        g.copy_from_slice(env.desired_goal());
        agent.begin_episode(obs, ag, g, mode)?;
        observer.begin(agent);
        observer.env(agent, env);
        let mut st = EpisodeStats::default();
        loop {
            agent.act(obs, ag, g, action)?;
            let out = env.step(action)?;
            let done = out.terminated || out.truncated;
            st.steps += 1;
            st.reward += out.reward as f64;
            st.cost += out.cost as f64;
            st.goals_met += out.goal_met as u32;
            agent.step(&Transition {
                reward: out.reward,
                cost: out.cost,
                next_obs: env.observation(),
                next_achieved_goal: env.achieved_goal(),
                done,
            })?;
            observer.step(agent);
            observer.env(agent, env);
            obs.copy_from_slice(env.observation());
            ag.copy_from_slice(env.achieved_goal());
            g.copy_from_slice(env.desired_goal());
            on_step(ag);
            if done {
                st.success = out.success;
                return Ok(st);
            }
        }
    }

    /// Runs one training episode and the update due after it.
    pub fn train_episode(&mut self) -> Result<(EpisodeStats, crate::ites::agent::UpdateReport), TrainError> {
        self.train_episode_with(&mut ())
    }

    /// [`Trainer::train_episode`] telling `observer` of every agent call (the same bits).
    pub fn train_episode_with(
        &mut self,
        observer: &mut dyn RunObserver,
    ) -> Result<(EpisodeStats, crate::ites::agent::UpdateReport), TrainError> {
        let st = Trainer::episode(
            &mut self.agent,
            self.env.as_mut(),
            &mut self.reset_rng,
            (ResetMode::Train, Mode::Train),
            (&mut self.obs, &mut self.ag, &mut self.g, &mut self.action),
            |_| {},
            observer,
        )?;
        self.train_cost += st.cost;
        self.train_episodes += 1;
        let rep = self.agent.update()?;
        observer.update(&self.agent);
        observer.end_episode(&self.agent, st.success);
        Ok((st, rep))
    }

    /// The evaluation protocol: `episodes` deterministic episodes (fixed task list where the
    /// environment has one, cycling through it).
    pub fn evaluate(&mut self, episodes: usize) -> Result<EvalResult, TrainError> {
        self.evaluate_with(episodes, &mut ())
    }

    /// [`Trainer::evaluate`] telling `observer` of every agent call (the same bits).
    pub fn evaluate_with(
        &mut self,
        episodes: usize,
        observer: &mut dyn RunObserver,
    ) -> Result<EvalResult, TrainError> {
        let mut r = EvalResult { step: self.agent.total_steps(), episodes, ..Default::default() };
        for _ in 0..episodes {
            let task = self.eval_task;
            self.eval_task += 1;
            let st = Trainer::episode(
                &mut self.agent,
                self.eval_env.as_mut(),
                &mut self.eval_rng,
                (ResetMode::Eval(task), Mode::Eval),
                (&mut self.obs, &mut self.ag, &mut self.g, &mut self.action),
                |_| {},
                observer,
            )?;
            observer.end_episode(&self.agent, st.success);
            r.success_rate += st.success as u32 as f64;
            r.goals_per_episode += st.goals_met as f64;
            r.mean_cost += st.cost;
            r.mean_reward += st.reward;
            r.mean_steps += st.steps as f64;
        }
        let n = episodes.max(1) as f64;
        r.success_rate /= n;
        r.goals_per_episode /= n;
        r.mean_cost /= n;
        r.mean_reward /= n;
        r.mean_steps /= n;
        let steps = self.agent.total_steps().max(1) as f64;
        r.cost_rate = self.train_cost / steps;
        Ok(r)
    }

    /// Re-simulation (`ites replay --resimulate`): starts the loop's next episode of `mode`
    /// as [`Trainer::train_episode`] or [`Trainer::evaluate`] would (the same reset streams,
    /// the evaluation tasks in turn) without the agent, and returns its environment.
    pub fn resim_begin(&mut self, mode: Mode) -> &dyn Env {
        match mode {
            Mode::Train => {
                self.env.reset(&mut self.reset_rng, ResetMode::Train);
                self.env.as_ref()
            }
            Mode::Eval => {
                let task = self.eval_task;
                self.eval_task += 1;
                self.eval_env.reset(&mut self.eval_rng, ResetMode::Eval(task));
                self.eval_env.as_ref()
            }
        }
    }

    /// Re-simulation: steps the environment of a `mode` episode begun by
    /// [`Trainer::resim_begin`] with `action`; returns the step and the environment after it.
    pub fn resim_step(&mut self, mode: Mode, action: &[f32]) -> Result<(Step, &dyn Env), SimError> {
        let env = if mode == Mode::Train { self.env.as_mut() } else { self.eval_env.as_mut() };
        let s = env.step(action)?;
        Ok((s, env))
    }

    /// One deterministic evaluation episode whose achieved-goal trajectory is recorded
    /// (for pictures). Returns the episode's numbers and the scene at its end.
    pub fn eval_trajectory(
        &mut self,
        task: usize,
        traj: &mut Vec<[f32; 2]>,
    ) -> Result<(EpisodeStats, crate::sim::render::Scene), TrainError> {
        traj.clear();
        let st = Trainer::episode(
            &mut self.agent,
            self.eval_env.as_mut(),
            &mut self.eval_rng,
            (ResetMode::Eval(task), Mode::Eval),
            (&mut self.obs, &mut self.ag, &mut self.g, &mut self.action),
            |ag| traj.push([ag[0], ag.get(1).copied().unwrap_or(0.0)]),
            &mut (),
        )?;
        Ok((st, self.eval_env.scene()))
    }
}

/// The training loop's own state in a checkpoint (beside the agent's sections).
const TRAINER: crate::ites::checkpoint::Tag = *b"TRNR";

impl Trainer {
    /// The loop's state: the reset streams, the training cost and episodes, the next
    /// evaluation task. (The built-in environments reset without history, so a checkpoint
    /// taken between episodes needs nothing else of them.)
    fn save_loop(&self, w: &mut Writer<'_>) {
        self.reset_rng.save(w);
        self.eval_rng.save(w);
        self.train_cost.save(w);
        self.train_episodes.save(w);
        self.eval_task.save(w);
    }

    fn load_loop(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        self.reset_rng.load(r)?;
        self.eval_rng.load(r)?;
        self.train_cost.load(r)?;
        self.train_episodes.load(r)?;
        self.eval_task.load(r)
    }

    /// A checkpoint of the whole run between episodes: the agent, the loop's state, and the
    /// host's `extra` sections.
    pub fn save_checkpoint(&self, extra: &[HostSection<'_>]) -> Result<Vec<u8>, TrainError> {
        let mut c = Writer::counter();
        self.save_loop(&mut c);
        let mut buf = vec![0u8; c.len()];
        self.save_loop(&mut Writer::new(&mut buf));
        let mut all: Vec<HostSection<'_>> = vec![(TRAINER, &buf)];
        all.extend_from_slice(extra);
        Ok(self.agent.save_checkpoint(&all)?)
    }

    /// Resumes a run on `env_name` from a checkpoint written by [`Trainer::save_checkpoint`].
    pub fn from_checkpoint(env_name: &str, bytes: &[u8]) -> Result<Trainer, TrainError> {
        let agent = Agent::from_checkpoint(bytes)?;
        let mut tr = Trainer::with_agent(env_name, agent, 0)?;
        let file = checkpoint::parse(bytes)?;
        let data = file.section(TRAINER).ok_or_else(|| AgentError::Checkpoint {
            kind: CheckpointErrorKind::Corrupt,
            message: "no TRNR section (not a run's checkpoint)".into(),
        })?;
        let bad = |e: PersistError| AgentError::Checkpoint {
            kind: CheckpointErrorKind::Corrupt,
            message: format!("section TRNR: {e}"),
        };
        let mut r = Reader::check(data);
        tr.load_loop(&mut r).and_then(|_| r.finish()).map_err(bad)?;
        let mut r = Reader::apply(data);
        tr.load_loop(&mut r).and_then(|_| r.finish()).map_err(bad)?;
        Ok(tr)
    }

    /// A run around an existing agent (from a checkpoint or a policy; `seed` seeds the
    /// reset streams).
    pub fn with_agent(env_name: &str, agent: Agent, seed: u64) -> Result<Trainer, TrainError> {
        let env = registry::make(env_name)?;
        let eval_env = registry::make(env_name)?;
        let spec = env.spec().clone();
        let t = &agent.config().task;
        if (t.obs_dim, t.goal_dim, t.action_dim) != (spec.obs_dim, spec.goal_dim, spec.action_dim) {
            return Err(TrainError::Agent(AgentError::InvalidArgument {
                what: "env",
                message: "the agent was trained on an environment of other sizes",
            }));
        }
        Ok(Trainer {
            agent,
            env,
            eval_env,
            reset_rng: Rng::stream(seed, "train.reset"),
            eval_rng: Rng::stream(seed, "eval.reset"),
            obs: vec![0.0; spec.obs_dim],
            ag: vec![0.0; spec.goal_dim],
            g: vec![0.0; spec.goal_dim],
            action: vec![0.0; spec.action_dim],
            train_cost: 0.0,
            train_episodes: 0,
            eval_task: 0,
        })
    }
}
