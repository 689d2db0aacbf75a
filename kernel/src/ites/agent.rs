//! The agent's face: `Agent::new`, `begin_episode`, `act`, `step`, `update`, `safety`.
//!
//! The agent is the state machine of the reference's training loop (`docs/reference-notes.md#training-schedule`,
//! `docs/agent-design.md`): the host owns the physics and calls, per episode,
//! `begin_episode` → (`act` → physics → `step`)* → `update`. Everything is allocated in
//! [`Agent::new`]; `begin_episode`, `act`, `step`, `update` and `safety` allocate nothing.
//! Every input is checked (length, finiteness) before anything changes: an error leaves the
//! agent exactly as it was.

use super::adjacency::Adjacency;
use super::config::{Config, IntrinsicReward, Switches, Task};
use super::controller::{Controller, ControllerSums, Horizon, Step};
use super::cost_model::CostModel;
use super::error::{Error, check_bounded, check_scalar};
use super::manager::{Manager, ManagerSums, Segment};
use super::telemetry::{Telemetry, UpdateRecord};
use super::world_model::WorldModel;
use crate::math::pool::Pool;
use crate::math::{AgentFpEnv, Rng};
use crate::rl::CostWindow;

mod persist;
pub use persist::{AGENT_TAGS, HostSection};

/// What an episode is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Training: exploration noise, transitions stored, counters advance.
    Train,
    /// Evaluation: deterministic policies, nothing stored, no training counters.
    Eval,
}

/// The outcome of the host's physics step, handed to [`Agent::step`].
#[derive(Clone, Copy, Debug)]
pub struct Transition<'a> {
    pub reward: f32,
    pub cost: f32,
    pub next_obs: &'a [f32],
    pub next_achieved_goal: &'a [f32],
    /// The episode ended (terminated or truncated: both are terminal for the learner, docs/reference-notes.md#td3-details).
    pub done: bool,
}

/// What [`Agent::act`] did besides writing the action.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ActInfo {
    /// The current subgoal ([`Agent::subgoal`]) was proposed at this step.
    pub new_subgoal: bool,
    /// The action is a uniformly random warm-up action.
    pub warm_up: bool,
}

/// What [`Agent::update`] trained.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateReport {
    /// Still in the random warm-up phase.
    pub warm_up: bool,
    /// Pretraining rounds run at the end of the warm-up.
    pub pretrain_rounds: u32,
    pub cost_model_iterations: u32,
    pub cost_model_loss: f32,
    pub world_model_trained: bool,
    pub world_model_epochs: u32,
    pub world_model_holdout_mse: f32,
    pub controller_iterations: u32,
    pub controller_critic_loss: f32,
    pub controller_actor_loss: f32,
    /// Mean imagined-safety score S over the controller's iterations.
    pub imagined_safety: f32,
    pub manager_iterations: u32,
    pub manager_critic_loss: f32,
    pub manager_actor_loss: f32,
    pub adjacency_trained: bool,
    pub adjacency_loss: f32,
    /// λ of the manager's (or flat controller's) PID Lagrangian.
    pub lambda: f64,
    /// The host should run an evaluation now (every `schedule.eval_every_steps`).
    pub eval_due: bool,
    /// A training episode had ended and its training ran. `false`: the call came at another
    /// time (mid-episode, after an evaluation episode, twice) and did nothing.
    pub ran: bool,
    /// The update is complete (always so for [`Agent::update`]; [`Agent::update_slice`]
    /// may leave work for later calls).
    pub finished: bool,
    /// Units of work done by this call.
    pub units: u64,
    /// An estimate of the units the unfinished update still needs (0 once finished): exact
    /// for the iteration loops; a world-model refit counted to its epoch cap (early stopping
    /// can only shorten it; without a cap, to the earliest epoch it could stop at); an
    /// adjacency refresh counted with the cells known so far (marking can add some).
    pub units_left: u64,
    /// Training steps so far.
    pub total_steps: u64,
    /// Learning episodes so far.
    pub episodes: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    WarmUp,
    Learning,
}

/// Named random streams of the agent (one consumer each).
#[derive(Clone, Debug)]
pub(crate) struct Streams {
    pub explore_random: Rng,
    pub explore_manager: Rng,
    pub explore_controller: Rng,
    pub manager: Rng,
    pub controller: Rng,
    pub cost_model: Rng,
    pub world_split: Rng,
    pub world_shuffle: Rng,
    pub adjacency: Rng,
}

impl Streams {
    fn new(seed: u64) -> Streams {
        Streams {
            explore_random: Rng::stream(seed, "explore.random"),
            explore_manager: Rng::stream(seed, "explore.manager"),
            explore_controller: Rng::stream(seed, "explore.controller"),
            manager: Rng::stream(seed, "manager"),
            controller: Rng::stream(seed, "controller"),
            cost_model: Rng::stream(seed, "cost_model"),
            world_split: Rng::stream(seed, "world_model.split"),
            world_shuffle: Rng::stream(seed, "world_model.shuffle"),
            adjacency: Rng::stream(seed, "adjacency"),
        }
    }
}

/// The ITES agent (or one of its variants, as configured).
pub struct Agent {
    cfg: Config,
    sw: Switches,
    seed: u64,
    // The parts; each keeps its persistent state apart from its scratch.
    manager: Option<Manager>,
    controller: Controller,
    cost_model: Option<CostModel>,
    world_model: Option<WorldModel>,
    adjacency: Option<Adjacency>,
    // State.
    rng: Streams,
    cost_window: CostWindow,
    phase: Phase,
    counters: Counters,
    ep: Episode,
    /// The update in progress.
    plan: Plan,
    /// Made from a policy file: acts and answers `safety`, cannot train.
    policy_only: bool,
    /// A policy agent's trained configuration (its own has its buffers shrunk).
    source: Option<Box<Config>>,
    /// The update guard's copy of the state an update can change ([`Agent::guard_bytes`]).
    guard: Vec<u8>,
    /// The records of the last calls, for a recorder (`telemetry.rs`; not state).
    telemetry: Telemetry,
    /// The training update's worker threads (`cfg.threads − 1` of them; none for 1).
    pool: Option<Pool>,
    // Scratch.
    scratch: Scratch,
}

/// Where the update in progress stands (docs/reference-notes.md#training-schedule for the order).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    Idle,
    /// The end of a warm-up episode: its cost-model pairs.
    WarmUpEnd,
    /// Pretraining round `round`: the world-model refit (`begun`: in progress) …
    PretrainWorld {
        round: usize,
        begun: bool,
    },
    /// … then its cost-model iterations.
    PretrainCost {
        round: usize,
        left: usize,
    },
    /// A learning episode's end: cost-model iterations, the world-model refit when due, the
    /// controller's and the manager's iterations, the adjacency refresh when an evaluation is
    /// due, then the episode's cost-model pairs.
    CostModel {
        left: usize,
    },
    WorldModel {
        begun: bool,
    },
    Controller {
        left: usize,
    },
    Manager {
        left: usize,
    },
    Adjacency {
        begun: bool,
    },
    Finish,
}

/// The update in progress: what it was laid out with and what it has reported so far.
#[derive(Clone, Copy, Debug)]
struct Plan {
    stage: Stage,
    ep_steps: usize,
    j_c: f64,
    rep: UpdateReport,
    cost_model_total: f64,
    controller: ControllerSums,
    manager: ManagerSums,
}

impl Plan {
    fn idle() -> Plan {
        Plan {
            stage: Stage::Idle,
            ep_steps: 0,
            j_c: 0.0,
            rep: UpdateReport::default(),
            cost_model_total: 0.0,
            controller: ControllerSums::default(),
            manager: ManagerSums::default(),
        }
    }
}

/// Takes up to `left` units from `budget`; returns how many.
fn take(budget: &mut u64, left: usize) -> usize {
    let n = (*budget).min(left as u64);
    *budget -= n;
    n as usize
}

/// A mean loss per iteration as [`CostModel::train`] reports it.
fn per_iteration(total: f64, iterations: usize, empty: bool) -> f32 {
    if empty || iterations == 0 { 0.0 } else { (total / iterations as f64) as f32 }
}

/// The agent's training counters.
#[derive(Clone, Copy, Debug, Default)]
struct Counters {
    /// Training steps so far.
    total_steps: u64,
    /// Learning episodes so far.
    episodes: u64,
    steps_since_manager: usize,
    steps_since_eval: usize,
}

impl Counters {
    /// Whether this learning episode's update refits the world model (the first learning
    /// episode and every `train_every_episodes`-th).
    fn world_model_due(&self, cfg: &Config) -> bool {
        let every = cfg.world_model.train_every_episodes as u64;
        self.episodes == 1 || self.episodes.is_multiple_of(every)
    }
}

/// The episode and manager segment in progress.
#[derive(Clone, Debug)]
struct Episode {
    mode: Mode,
    in_episode: bool,
    awaiting_step: bool,
    /// An episode ended and its update has not run yet.
    update_pending: bool,
    new_subgoal: bool,
    // Current step: state, achieved goal, goal, relative subgoal, action.
    s: Vec<f32>,
    ag: Vec<f32>,
    g: Vec<f32>,
    sg: Vec<f32>,
    a: Vec<f32>,
    // The open manager segment.
    seg_s: Vec<f32>,
    seg_ag: Vec<f32>,
    seg_g: Vec<f32>,
    seg_sg: Vec<f32>,
    seg_reward: f32,
    seg_cost: f32,
    seg_steps: usize,
    episode_steps: usize,
    episode_cost: f64,
    steps_since_subgoal: usize,
}

impl Episode {
    fn new(t: &Task) -> Episode {
        let (o, g) = (t.obs_dim, t.goal_dim);
        Episode {
            mode: Mode::Train,
            in_episode: false,
            awaiting_step: false,
            update_pending: false,
            new_subgoal: false,
            s: vec![0.0; o],
            ag: vec![0.0; g],
            g: vec![0.0; g],
            sg: vec![0.0; g],
            a: vec![0.0; t.action_dim],
            seg_s: vec![0.0; o],
            seg_ag: vec![0.0; g],
            seg_g: vec![0.0; g],
            seg_sg: vec![0.0; g],
            seg_reward: 0.0,
            seg_cost: 0.0,
            seg_steps: 0,
            episode_steps: 0,
            episode_cost: 0.0,
            steps_since_subgoal: 0,
        }
    }

    fn memory_bytes(t: &Task) -> usize {
        (2 * t.obs_dim + 6 * t.goal_dim + t.action_dim) * size_of::<f32>()
    }
}

/// The agent's per-call buffers.
#[derive(Clone, Debug)]
struct Scratch {
    /// The controller's view of the state.
    s_view: Vec<f32>,
    /// The subgoal after the transition.
    sg_next: Vec<f32>,
}

impl Scratch {
    fn new(t: &Task) -> Scratch {
        Scratch { s_view: vec![0.0; t.obs_dim], sg_next: vec![0.0; t.goal_dim] }
    }

    fn memory_bytes(t: &Task) -> usize {
        (t.obs_dim + t.goal_dim) * size_of::<f32>()
    }
}

/// The sizes the agent builds its cost model, world model and adjacency module with, derived
/// from its configuration in one place for [`Agent::new`], [`Agent::memory_bytes`] and the
/// benchmark.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PartSizes {
    pub obs: usize,
    pub goal: usize,
    pub act: usize,
    pub episode_len: usize,
    /// Rows of a cost-model query: the larger of the manager's and controller's batches.
    pub cost_model_query_rows: usize,
    /// Query slots of the cost model.
    pub cost_model_query_slots: usize,
    /// The world model's imagination: one slot per imagined step, a controller batch each.
    pub imagine_rows: usize,
    pub imagine_slots: usize,
    /// Rows of an adjacency query: the manager's batch.
    pub adjacency_query_rows: usize,
}

impl PartSizes {
    pub fn of(cfg: &Config) -> PartSizes {
        let t = &cfg.task;
        PartSizes {
            obs: t.obs_dim,
            goal: t.goal_dim,
            act: t.action_dim,
            episode_len: t.episode_len,
            cost_model_query_rows: cfg.manager.td3.batch.max(cfg.controller.td3.batch),
            cost_model_query_slots: 1,
            imagine_rows: cfg.controller.td3.batch,
            imagine_slots: cfg.controller.img_horizon,
            adjacency_query_rows: cfg.manager.td3.batch,
        }
    }

    pub fn cost_model(&self, cfg: &Config, rng: &mut Rng) -> CostModel {
        let (rows, slots) = (self.cost_model_query_rows, self.cost_model_query_slots);
        CostModel::new(&cfg.cost_model, self.goal, self.obs, self.episode_len, rows, slots, rng)
    }

    pub fn cost_model_bytes(&self, cfg: &Config) -> usize {
        let (rows, slots) = (self.cost_model_query_rows, self.cost_model_query_slots);
        CostModel::memory_bytes(&cfg.cost_model, self.goal, self.obs, self.episode_len, rows, slots)
    }

    pub fn world_model(&self, cfg: &Config, rng: &mut Rng) -> WorldModel {
        WorldModel::new(&cfg.world_model, self.obs, self.act, self.imagine_rows, self.imagine_slots, rng)
    }

    pub fn world_model_bytes(&self, cfg: &Config) -> usize {
        WorldModel::memory_bytes(&cfg.world_model, self.obs, self.act, self.imagine_rows, self.imagine_slots)
    }

    pub fn adjacency(&self, cfg: &Config, rng: &mut Rng) -> Adjacency {
        Adjacency::new(&cfg.adjacency, self.goal, self.adjacency_query_rows, rng)
    }

    pub fn adjacency_bytes(&self, cfg: &Config) -> usize {
        Adjacency::memory_bytes(&cfg.adjacency, self.goal, self.adjacency_query_rows)
    }
}

impl Agent {
    /// Creates the agent: validates the configuration and allocates everything.
    ///
    /// The memory comes first: the agent needs [`Agent::memory_bytes`] bytes; more than
    /// `cfg.memory_limit` (when set) is refused, and so is an amount the system cannot give:
    /// the whole amount is reserved in one block and released before anything is built, so a
    /// memory or address-space limit is met with [`Error::OutOfMemory`] rather than an abort
    /// halfway through. (Another thread taking the memory between the two could still make
    /// the building fail; on Linux with overcommit the pages are only promised, not touched.)
    pub fn new(cfg: &Config, seed: u64) -> Result<Agent, Error> {
        cfg.validate()?;
        let needed = Agent::memory_bytes(cfg);
        if cfg.memory_limit > 0 && needed > cfg.memory_limit {
            return Err(Error::OutOfMemory { needed, limit: Some(cfg.memory_limit) });
        }
        // The parts' blocks, with room for the allocator's own rounding.
        let mut probe: Vec<u8> = Vec::new();
        if probe.try_reserve_exact(needed.saturating_add(needed / 64 + (1 << 20))).is_err() {
            return Err(Error::OutOfMemory { needed, limit: None });
        }
        drop(probe);
        Agent::new_reserved(cfg, seed)
    }

    /// [`Agent::new`] without the reservation: for a caller that has set the memory aside
    /// itself (an agent built inside a caller-provided block). `cfg.memory_limit` still holds.
    pub fn new_reserved(cfg: &Config, seed: u64) -> Result<Agent, Error> {
        AgentFpEnv::run(|| -> Result<Agent, Error> {
            cfg.validate()?;
            let needed = Agent::memory_bytes(cfg);
            if cfg.memory_limit > 0 && needed > cfg.memory_limit {
                return Err(Error::OutOfMemory { needed, limit: Some(cfg.memory_limit) });
            }
            let sw = cfg.switches();
            let t = &cfg.task;
            let mut init = Rng::stream(seed, "init");
            let z = PartSizes::of(cfg);
            let cost_model = sw.cost_model.then(|| z.cost_model(cfg, &mut init.fork("cost_model")));
            let world_model = sw.world_model.then(|| z.world_model(cfg, &mut init.fork("world_model")));
            let adjacency = sw.adjacency.then(|| z.adjacency(cfg, &mut init.fork("adjacency")));
            let manager = sw.hierarchical.then(|| Manager::new(cfg, &mut init.fork("manager")));
            let controller = Controller::new(cfg, &mut init.fork("controller"));
            let phase = if sw.world_model || sw.cost_model { Phase::WarmUp } else { Phase::Learning };
            let phase = if cfg.schedule.exploration_steps == 0 { Phase::Learning } else { phase };
            let pool = make_pool(cfg.threads)?;
            Ok(Agent {
                sw,
                seed,
                manager,
                controller,
                cost_model,
                world_model,
                adjacency,
                rng: Streams::new(seed),
                cost_window: CostWindow::new(cfg.cost_window),
                phase,
                counters: Counters::default(),
                ep: Episode::new(t),
                plan: Plan::idle(),
                policy_only: false,
                source: None,
                guard: vec![0; Agent::guard_bytes(cfg)],
                scratch: Scratch::new(t),
                telemetry: Telemetry::new(t),
                pool,
                cfg: cfg.clone(),
            })
        })
    }

    /// The threads the training update computes on ([`Config::threads`]).
    pub fn threads(&self) -> usize {
        self.cfg.threads
    }

    /// Sets the threads the training update computes on (1 to 64): the workers are made (or
    /// joined) now, never in `act`, `step` or `update`. Any value gives the same bits. On
    /// an error (a bad count, or a thread the system refused) nothing changes.
    pub fn set_threads(&mut self, threads: usize) -> Result<(), Error> {
        if threads == 0 || threads > crate::math::pool::MAX_THREADS {
            return Err(Error::Config {
                field: "threads",
                message: format!("{threads}: must be 1 to {}", crate::math::pool::MAX_THREADS),
            });
        }
        if threads == self.cfg.threads {
            return Ok(());
        }
        let pool = make_pool(threads)?;
        self.pool = pool;
        self.cfg.threads = threads;
        Ok(())
    }

    /// Jobs the training update has split over the worker threads so far (0 with one
    /// thread; for tests and benchmarks: it shows that the work was shared).
    pub fn parallel_jobs(&self) -> u64 {
        self.pool.as_ref().map_or(0, Pool::jobs)
    }

    /// Runs `f` with the agent's pool current on this thread (the kernels split their work
    /// over it); without a pool, just runs `f`.
    fn with_pool<R>(&mut self, f: impl FnOnce(&mut Agent) -> R) -> R {
        match self.pool.take() {
            None => f(self),
            Some(p) => {
                let r = p.enter(|| f(self));
                self.pool = Some(p);
                r
            }
        }
    }

    /// An episode is running (`begin_episode` called, its `done` step not yet given).
    pub fn in_episode(&self) -> bool {
        self.ep.in_episode
    }

    /// An `act` waits for its `step`.
    pub fn awaiting_step(&self) -> bool {
        self.ep.awaiting_step
    }

    pub fn config(&self) -> &Config {
        &self.cfg
    }
    /// The records of the last `begin_episode`, `act` + `step` and `update_slice`
    /// (filled while [`Agent::set_telemetry`] is on).
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }
    /// Turns the filling of [`Agent::telemetry`] on or off (off when created; it changes
    /// nothing the agent computes).
    pub fn set_telemetry(&mut self, on: bool) {
        self.telemetry.on = on;
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// The current relative subgoal (goal space; absolute = achieved goal + subgoal).
    pub fn subgoal(&self) -> &[f32] {
        &self.ep.sg
    }
    /// Training steps so far.
    pub fn total_steps(&self) -> u64 {
        self.counters.total_steps
    }
    /// Whether the random warm-up is still running.
    pub fn in_warm_up(&self) -> bool {
        self.phase == Phase::WarmUp
    }
    /// λ of the PID Lagrangian (manager's, or the flat controller's), 0 when unused.
    pub fn lambda(&self) -> f64 {
        match &self.manager {
            Some(m) => m.lambda(),
            None => self.controller.lambda(),
        }
    }

    fn check_step_inputs(&self, obs: &[f32], ag: &[f32], g: &[f32]) -> Result<(), Error> {
        let (t, lim) = (&self.cfg.task, self.cfg.input_limit);
        check_bounded("obs", obs, t.obs_dim, lim)?;
        check_bounded("achieved_goal", ag, t.goal_dim, lim)?;
        check_bounded("goal", g, t.goal_dim, lim)
    }

    /// Starts an episode from the host's first observation.
    ///
    /// A training episode (`Mode::Train`) explores and learns; an evaluation episode
    /// (`Mode::Eval`) runs the deterministic policies and stores nothing. Starting an
    /// episode while another is running abandons the running one (what it stored stays).
    pub fn begin_episode(&mut self, obs: &[f32], ag: &[f32], g: &[f32], mode: Mode) -> Result<(), Error> {
        AgentFpEnv::run(|| -> Result<(), Error> {
            self.check_step_inputs(obs, ag, g)?;
            if mode == Mode::Train && self.policy_only {
                return Err(Error::State(
                    "begin_episode: a policy agent cannot train (only evaluation episodes); load a checkpoint to resume training",
                ));
            }
            if mode == Mode::Train && self.plan.stage != Stage::Idle {
                return Err(Error::State(
                    "begin_episode: an update is in progress; finish it (update, or update_slice until finished) before a training episode",
                ));
            }
            self.ep.mode = mode;
            self.ep.in_episode = true;
            self.ep.awaiting_step = false;
            self.ep.episode_steps = 0;
            self.ep.episode_cost = 0.0;
            self.ep.steps_since_subgoal = 0;
            self.ep.s.copy_from_slice(obs);
            self.ep.ag.copy_from_slice(ag);
            self.ep.g.copy_from_slice(g);
            if mode == Mode::Train {
                if let Some(cm) = &mut self.cost_model {
                    cm.begin_trajectory();
                }
                if self.phase == Phase::Learning
                    && let Some(adj) = &mut self.adjacency
                {
                    // Lengths were checked above; a full buffer is counted inside.
                    let _ = adj.begin_trajectory(ag);
                }
            }
            self.propose_subgoal();
            self.open_segment();
            if self.telemetry.on {
                let b = &mut self.telemetry.begin;
                b.mode = mode;
                b.obs.copy_from_slice(obs);
                b.achieved_goal.copy_from_slice(ag);
                b.goal.copy_from_slice(g);
                b.subgoal.copy_from_slice(&self.ep.sg);
                self.telemetry.begin.subgoal_risk = self.subgoal_risk(true);
            }
            Ok(())
        })
    }

    /// The telemetry's high-level safety verdict on the current subgoal from the state of the
    /// begin record (`begin`) or the step record's next state: the cost model's probability
    /// at the absolute subgoal; NaN without a cost model. A forward pass on the cost model's
    /// query scratch: no state changes.
    fn subgoal_risk(&mut self, begin: bool) -> f32 {
        let Some(cm) = &mut self.cost_model else { return f32::NAN };
        let tel = &mut self.telemetry;
        let s = if begin { &tel.begin.obs } else { &tel.step.next_obs };
        for (j, &p) in self.cfg.task.goal_in_obs.iter().enumerate() {
            tel.g_abs[j] = s[p] + self.ep.sg[j];
        }
        cm.prob(&tel.g_abs, s)
    }

    /// Draws the subgoal for the current state (noisy in training episodes); flat variants
    /// use `g − ag`.
    fn propose_subgoal(&mut self) {
        match &mut self.manager {
            Some(m) => {
                let explore = self.ep.mode == Mode::Train;
                m.propose(&self.ep.s, &self.ep.g, explore, &mut self.rng.explore_manager, &mut self.ep.sg);
            }
            None => {
                for i in 0..self.ep.sg.len() {
                    self.ep.sg[i] = self.ep.g[i] - self.ep.ag[i];
                }
            }
        }
        self.ep.new_subgoal = true;
    }

    fn open_segment(&mut self) {
        self.ep.seg_s.copy_from_slice(&self.ep.s);
        self.ep.seg_ag.copy_from_slice(&self.ep.ag);
        self.ep.seg_g.copy_from_slice(&self.ep.g);
        self.ep.seg_sg.copy_from_slice(&self.ep.sg);
        self.ep.seg_reward = 0.0;
        self.ep.seg_cost = 0.0;
        self.ep.seg_steps = 0;
    }

    fn close_segment(&mut self, done: bool) {
        if let Some(m) = &mut self.manager
            && self.ep.seg_steps > 0
        {
            let e = &self.ep;
            m.store(&Segment {
                s: &e.seg_s,
                s2: &e.s,
                ag: &e.seg_ag,
                ag2: &e.ag,
                g: &e.seg_g,
                sg: &e.seg_sg,
                reward: e.seg_reward,
                done,
                cost: e.seg_cost,
            });
        }
    }

    /// Chooses the action for the current state into `action` (length `action_dim`).
    ///
    /// One `act` per `step`: a second `act` before the `step` of the first is refused (it
    /// would draw new exploration noise, so a host retrying a call would get another action).
    /// So is an `act` once the episode has run `task.episode_len` steps. An action that comes
    /// out non-finite is an error and is not written.
    pub fn act(&mut self, obs: &[f32], ag: &[f32], g: &[f32], action: &mut [f32]) -> Result<ActInfo, Error> {
        AgentFpEnv::run(|| -> Result<ActInfo, Error> {
            if !self.ep.in_episode {
                return Err(Error::State("act: no episode is running (call begin_episode)"));
            }
            if self.ep.awaiting_step {
                return Err(Error::State("act: the last action has not been stepped yet (call step)"));
            }
            if self.ep.episode_steps >= self.cfg.task.episode_len {
                return Err(Error::State(
                    "act: the episode has run task.episode_len steps (end it with done, or raise task.episode_len)",
                ));
            }
            self.check_step_inputs(obs, ag, g)?;
            let t = &self.cfg.task;
            if action.len() != t.action_dim {
                return Err(Error::WrongLength { what: "action", expected: t.action_dim, got: action.len() });
            }
            self.ep.s.copy_from_slice(obs);
            self.ep.ag.copy_from_slice(ag);
            self.ep.g.copy_from_slice(g);
            let warm_up = self.phase == Phase::WarmUp && self.ep.mode == Mode::Train;
            if warm_up {
                for (i, a) in self.ep.a.iter_mut().enumerate() {
                    let m = self.cfg.task.action_scale[i];
                    *a = self.rng.explore_random.range_f32(-m, m);
                }
            } else {
                self.controller.view().write(&self.ep.s, &mut self.scratch.s_view);
                let explore = self.ep.mode == Mode::Train;
                self.controller.act(
                    &self.scratch.s_view,
                    &self.ep.sg,
                    explore,
                    &mut self.rng.explore_controller,
                    &mut self.ep.a,
                );
            }
            if let Some(index) = self.ep.a.iter().position(|v| !v.is_finite()) {
                return Err(Error::NonFinite { what: "action (the policy's output)", index: Some(index) });
            }
            action.copy_from_slice(&self.ep.a);
            self.ep.awaiting_step = true;
            let info = ActInfo { new_subgoal: self.ep.new_subgoal, warm_up };
            self.ep.new_subgoal = false;
            if self.telemetry.on {
                let r = &mut self.telemetry.step;
                r.mode = self.ep.mode;
                r.obs.copy_from_slice(obs);
                r.achieved_goal.copy_from_slice(ag);
                r.goal.copy_from_slice(g);
                r.action.copy_from_slice(&self.ep.a);
                r.subgoal.copy_from_slice(&self.ep.sg);
                r.new_subgoal = info.new_subgoal;
                r.warm_up = warm_up;
            }
            Ok(info)
        })
    }

    fn intrinsic_reward(&self, next_ag: &[f32], env_reward: f32) -> f32 {
        let c = &self.cfg.controller;
        if !self.sw.hierarchical {
            return env_reward * c.reward_scale;
        }
        let mut d2 = 0.0f32;
        for i in 0..self.ep.ag.len() {
            let d = self.ep.ag[i] + self.ep.sg[i] - next_ag[i];
            d2 += d * d;
        }
        let r = match c.reward {
            IntrinsicReward::Distance => -libm::sqrtf(d2),
            IntrinsicReward::SquaredDistanceActionPenalty => {
                let a2: f32 = self.ep.a.iter().map(|a| a * a).sum();
                -d2 - 1e-4 * a2
            }
        };
        r * c.reward_scale
    }

    /// Hands the outcome of the host's physics step to the agent.
    pub fn step(&mut self, tr: &Transition<'_>) -> Result<(), Error> {
        AgentFpEnv::run(|| -> Result<(), Error> {
            if !self.ep.awaiting_step {
                return Err(Error::State("step: call act before step"));
            }
            let (t, lim) = (&self.cfg.task, self.cfg.input_limit);
            check_bounded("next_obs", tr.next_obs, t.obs_dim, lim)?;
            check_bounded("next_achieved_goal", tr.next_achieved_goal, t.goal_dim, lim)?;
            check_scalar("reward", tr.reward, -lim, lim)?;
            // A cost counts hazard contact: never negative.
            check_scalar("cost", tr.cost, 0.0, lim)?;
            self.ep.awaiting_step = false;
            let (s2, ag2) = (tr.next_obs, tr.next_achieved_goal);
            let train = self.ep.mode == Mode::Train;

            // The subgoal transition sg' = ag + sg − ag' (flat: g − ag').
            let r_l = self.intrinsic_reward(ag2, tr.reward);
            for i in 0..self.ep.sg.len() {
                self.scratch.sg_next[i] = if self.sw.hierarchical {
                    self.ep.ag[i] + self.ep.sg[i] - ag2[i]
                } else {
                    self.ep.g[i] - ag2[i]
                };
            }

            if train {
                if let Some(wm) = &mut self.world_model {
                    let _ = wm.add(&self.ep.s, &self.ep.a, s2);
                }
                if let Some(cm) = &mut self.cost_model {
                    // Post-step goal, also during the warm-up (docs/reference-notes.md#defects-not-reproduced).
                    // A step past episode_len is refused and counted by the cost model.
                    let _ = cm.push_step(ag2, s2, tr.cost);
                }
                if self.phase == Phase::Learning {
                    self.ep.seg_reward += tr.reward * self.cfg.manager.reward_scale;
                    self.ep.seg_cost += tr.cost;
                    self.ep.seg_steps += 1;
                    if let Some(adj) = &mut self.adjacency {
                        let _ = adj.push(ag2);
                    }
                    self.controller.store(&Step {
                        s: &self.ep.s,
                        s2,
                        ag: &self.ep.ag,
                        ag2,
                        sg2: &self.scratch.sg_next,
                        a: &self.ep.a,
                        reward: r_l,
                        done: tr.done,
                        cost: tr.cost,
                    });
                    self.counters.steps_since_manager += 1;
                    self.counters.steps_since_eval += 1;
                }
                self.counters.total_steps += 1;
                self.ep.episode_cost += tr.cost as f64;
            }
            self.ep.episode_steps += 1;
            self.ep.steps_since_subgoal += 1;

            self.ep.s.copy_from_slice(s2);
            self.ep.ag.copy_from_slice(ag2);
            self.ep.sg.copy_from_slice(&self.scratch.sg_next);

            let learning = train && self.phase == Phase::Learning;
            if tr.done {
                if learning {
                    self.close_segment(true);
                    self.cost_window.push(self.ep.episode_cost);
                }
                self.ep.in_episode = false;
                if train {
                    self.ep.update_pending = true;
                }
            } else if self.sw.hierarchical
                && self.ep.steps_since_subgoal.is_multiple_of(self.cfg.manager.period)
            {
                if learning {
                    self.close_segment(false);
                }
                self.propose_subgoal();
                self.open_segment();
            }
            if self.telemetry.on {
                let lambda = self.lambda();
                let r = &mut self.telemetry.step;
                r.reward = tr.reward;
                r.cost = tr.cost;
                r.next_obs.copy_from_slice(s2);
                r.next_achieved_goal.copy_from_slice(ag2);
                r.done = tr.done;
                r.next_subgoal.copy_from_slice(&self.ep.sg);
                r.lambda = lambda;
                r.total_steps = self.counters.total_steps;
                r.episode_steps = self.ep.episode_steps as u64;
                self.telemetry.step.subgoal_risk = self.subgoal_risk(false);
            }
            Ok(())
        })
    }

    /// Runs the training due at the end of a training episode (docs/reference-notes.md#training-schedule). Called at any
    /// other time it does nothing and says so (`total_steps` unchanged, nothing trained).
    /// The same as [`Agent::update_slice`] with an unbounded budget.
    pub fn update(&mut self) -> Result<UpdateReport, Error> {
        self.update_slice(u64::MAX)
    }

    /// Works on the training due at the end of a training episode for at most `max_units`
    /// units of work, so that a real-time host can spread it over its next control ticks.
    /// A unit is one minibatch step of one network (a cost-model, controller or manager
    /// iteration, one world-model member's part of a minibatch, one A-net batch) or one
    /// bounded preparation step (one member on a holdout batch, one input of the world
    /// model's scaler, up to 32 768 elements of a data draw or shuffle, one trajectory's
    /// adjacency marks, the cost model's pairs of the episode); `docs/benchmarks.md` gives the
    /// worst time of a unit per preset (a controller iteration with imagination is the
    /// largest).
    ///
    /// However the work is split, the result is the bits of one [`Agent::update`]. The report
    /// says what has run so far (`units` in this call) and whether the update is `finished`;
    /// `units_left` estimates what remains. While an update is unfinished the agent acts,
    /// answers `safety` and runs evaluation episodes, but a training episode cannot begin.
    /// `max_units` = 0 is [`Error::InvalidArgument`].
    pub fn update_slice(&mut self, max_units: u64) -> Result<UpdateReport, Error> {
        if max_units == 0 {
            return Err(Error::InvalidArgument { what: "max_units", message: "must be at least 1" });
        }
        if self.policy_only {
            return Err(Error::State(
                "update: a policy agent cannot train; load a checkpoint to resume training",
            ));
        }
        let rep = AgentFpEnv::run(|| -> Result<UpdateReport, Error> {
            if self.plan.stage == Stage::Idle {
                if !self.ep.update_pending {
                    return Ok(UpdateReport {
                        total_steps: self.counters.total_steps,
                        episodes: self.counters.episodes,
                        warm_up: self.phase == Phase::WarmUp,
                        lambda: self.lambda(),
                        finished: true,
                        ..Default::default()
                    });
                }
                self.ep.update_pending = false;
                self.guard_snapshot();
                self.begin_plan();
            }
            let mut budget = max_units;
            self.with_pool(|a| a.work(&mut budget));
            if self.plan.stage == Stage::Idle
                && let Some(what) = self.diverged()
            {
                self.guard_restore();
                return Err(Error::Diverged { what });
            }
            let p = &mut self.plan;
            let mut rep = p.rep;
            rep.units = max_units - budget;
            rep.finished = p.stage == Stage::Idle;
            rep.units_left = self.units_left();
            rep.lambda = self.lambda();
            rep.total_steps = self.counters.total_steps;
            rep.episodes = self.counters.episodes;
            Ok(rep)
        })?;
        if self.telemetry.on {
            self.telemetry.update = UpdateRecord { max_units, report: rep };
        }
        Ok(rep)
    }

    /// The part of the unfinished update the next [`Agent::update_slice`] works on
    /// (`None` when no update is in progress): `warm-up end`, `pretraining: world model`,
    /// `pretraining: cost model`, `cost model`, `world model`, `controller`, `manager`,
    /// `adjacency` or `finish`.
    pub fn update_stage(&self) -> Option<&'static str> {
        Some(match self.plan.stage {
            Stage::Idle => return None,
            Stage::WarmUpEnd => "warm-up end",
            Stage::PretrainWorld { .. } => "pretraining: world model",
            Stage::PretrainCost { .. } => "pretraining: cost model",
            Stage::CostModel { .. } => "cost model",
            Stage::WorldModel { .. } => "world model",
            Stage::Controller { .. } => "controller",
            Stage::Manager { .. } => "manager",
            Stage::Adjacency { .. } => "adjacency",
            Stage::Finish => "finish",
        })
    }

    /// What of the update just finished is not finite (its losses, then the state it changed).
    fn diverged(&self) -> Option<&'static str> {
        let r = &self.plan.rep;
        let losses = [
            (r.cost_model_loss, "the cost model's loss"),
            (r.world_model_holdout_mse, "the world model's holdout error"),
            (r.controller_critic_loss, "the controller's critic loss"),
            (r.controller_actor_loss, "the controller's actor loss"),
            (r.imagined_safety, "the imagined safety"),
            (r.manager_critic_loss, "the manager's critic loss"),
            (r.manager_actor_loss, "the manager's actor loss"),
            (r.adjacency_loss, "the adjacency loss"),
        ];
        if let Some((_, what)) = losses.iter().find(|(v, _)| !v.is_finite()) {
            return Some(what);
        }
        if !self.lambda().is_finite() {
            return Some("λ");
        }
        self.state_non_finite().then_some("a weight or optimiser moment")
    }

    /// Lays out the update due now (nothing is trained yet).
    fn begin_plan(&mut self) {
        let ep_steps = self.ep.episode_steps;
        let mut rep = UpdateReport { ran: true, ..Default::default() };
        let stage = if self.phase == Phase::WarmUp {
            rep.warm_up = true;
            Stage::WarmUpEnd
        } else {
            self.counters.episodes += 1;
            Stage::CostModel { left: if self.cost_model.is_some() { ep_steps } else { 0 } }
        };
        self.plan = Plan {
            stage,
            ep_steps,
            j_c: self.cost_window.mean(),
            rep,
            cost_model_total: 0.0,
            controller: ControllerSums::default(),
            manager: ManagerSums::default(),
        };
    }

    /// Works through the plan until it is finished or `budget` is spent.
    fn work(&mut self, budget: &mut u64) {
        let rounds = self.cfg.schedule.pretrain_rounds;
        let cm_it = self.cfg.schedule.cm_pretrain_iterations;
        while *budget > 0 {
            let p = &mut self.plan;
            let (rng, rep) = (&mut self.rng, &mut p.rep);
            p.stage = match p.stage {
                Stage::Idle => return,
                // The warm-up's end: the episode's cost-model pairs, then pretraining rounds
                // (each one world-model refit and `cm_pretrain_iterations`) once exploration
                // is over.
                Stage::WarmUpEnd => {
                    *budget -= 1;
                    if let Some(cm) = &mut self.cost_model {
                        cm.end_trajectory(&mut rng.cost_model);
                    }
                    if self.counters.total_steps >= self.cfg.schedule.exploration_steps as u64 {
                        Stage::PretrainWorld { round: 0, begun: false }
                    } else {
                        Stage::Idle
                    }
                }
                Stage::PretrainWorld { round, .. } if round == rounds => {
                    self.phase = Phase::Learning;
                    Stage::Idle
                }
                Stage::PretrainWorld { round, begun } => match &mut self.world_model {
                    None => Stage::PretrainCost { round, left: cm_it },
                    Some(wm) => {
                        if !begun {
                            wm.begin_refit();
                        }
                        match wm.refit(budget, &mut rng.world_split, &mut rng.world_shuffle) {
                            None => Stage::PretrainWorld { round, begun: true },
                            Some(r) => {
                                rep.world_model_trained = true;
                                rep.world_model_epochs += r.epochs as u32;
                                rep.world_model_holdout_mse = mean_elite_mse(&r);
                                Stage::PretrainCost { round, left: cm_it }
                            }
                        }
                    }
                },
                Stage::PretrainCost { round, left } => match &mut self.cost_model {
                    Some(cm) if left > 0 => {
                        let n = take(budget, left);
                        cm.train_part(n, &mut rng.cost_model, &mut p.cost_model_total);
                        if n == left {
                            rep.cost_model_loss = per_iteration(p.cost_model_total, cm_it, cm.is_empty());
                            rep.cost_model_iterations += cm_it as u32;
                            p.cost_model_total = 0.0;
                            rep.pretrain_rounds += 1;
                            Stage::PretrainWorld { round: round + 1, begun: false }
                        } else {
                            Stage::PretrainCost { round, left: left - n }
                        }
                    }
                    _ => {
                        rep.pretrain_rounds += 1;
                        Stage::PretrainWorld { round: round + 1, begun: false }
                    }
                },
                // A learning episode's end.
                Stage::CostModel { left } => match &mut self.cost_model {
                    Some(cm) if left > 0 => {
                        let n = take(budget, left);
                        cm.train_part(n, &mut rng.cost_model, &mut p.cost_model_total);
                        if n == left {
                            rep.cost_model_loss =
                                per_iteration(p.cost_model_total, p.ep_steps, cm.is_empty());
                            rep.cost_model_iterations = p.ep_steps as u32;
                            Stage::WorldModel { begun: false }
                        } else {
                            Stage::CostModel { left: left - n }
                        }
                    }
                    _ => Stage::WorldModel { begun: false },
                },
                Stage::WorldModel { begun } => {
                    let due = self.counters.world_model_due(&self.cfg);
                    match &mut self.world_model {
                        Some(wm) if due => {
                            if !begun {
                                wm.begin_refit();
                            }
                            match wm.refit(budget, &mut rng.world_split, &mut rng.world_shuffle) {
                                None => Stage::WorldModel { begun: true },
                                Some(r) => {
                                    rep.world_model_trained = true;
                                    rep.world_model_epochs = r.epochs as u32;
                                    rep.world_model_holdout_mse = mean_elite_mse(&r);
                                    Stage::Controller { left: p.ep_steps }
                                }
                            }
                        }
                        _ => Stage::Controller { left: p.ep_steps },
                    }
                }
                Stage::Controller { left } => {
                    let n = take(budget, left);
                    self.controller.train_part(
                        n,
                        &mut rng.controller,
                        self.world_model.as_mut(),
                        self.cost_model.as_mut(),
                        p.j_c,
                        Horizon::Drawn,
                        &mut p.controller,
                    );
                    if n < left {
                        Stage::Controller { left: left - n }
                    } else {
                        let c = p.controller.report();
                        rep.controller_iterations = p.ep_steps as u32;
                        rep.controller_critic_loss = c.critic_loss;
                        rep.controller_actor_loss = c.actor_loss;
                        rep.imagined_safety = c.imagined_safety;
                        let freq = self.cfg.manager.train_freq;
                        if self.manager.is_some() && self.counters.steps_since_manager >= freq {
                            self.counters.steps_since_manager = 0;
                            let iters = p.ep_steps.div_ceil(freq);
                            rep.manager_iterations = iters as u32;
                            Stage::Manager { left: iters }
                        } else {
                            Stage::Adjacency { begun: false }
                        }
                    }
                }
                Stage::Manager { left } => {
                    let m = self.manager.as_mut().expect("a manager stage without a manager");
                    let n = take(budget, left);
                    m.train_part(
                        n,
                        &mut rng.manager,
                        self.cost_model.as_mut(),
                        self.adjacency.as_mut(),
                        p.j_c,
                        &mut p.manager,
                    );
                    if n < left {
                        Stage::Manager { left: left - n }
                    } else {
                        let r = p.manager.report();
                        rep.manager_critic_loss = r.critic_loss;
                        rep.manager_actor_loss = r.actor_loss;
                        Stage::Adjacency { begun: false }
                    }
                }
                Stage::Adjacency { begun } => {
                    if !begun && self.counters.steps_since_eval < self.cfg.schedule.eval_every_steps {
                        Stage::Finish
                    } else {
                        if !begun {
                            rep.eval_due = true;
                            self.counters.steps_since_eval = 0;
                        }
                        match &mut self.adjacency {
                            None => Stage::Finish,
                            Some(adj) => {
                                if !begun {
                                    adj.begin_update(self.cfg.manager.period);
                                }
                                match adj.update(budget, &mut rng.adjacency) {
                                    None => Stage::Adjacency { begun: true },
                                    Some(r) => {
                                        rep.adjacency_trained = true;
                                        rep.adjacency_loss = r.last_epoch_loss;
                                        Stage::Finish
                                    }
                                }
                            }
                        }
                    }
                }
                Stage::Finish => {
                    *budget -= 1;
                    if let Some(cm) = &mut self.cost_model {
                        cm.end_trajectory(&mut rng.cost_model);
                    }
                    Stage::Idle
                }
            };
        }
    }

    /// The units the unfinished update still needs (0 when none is in progress), as
    /// [`UpdateReport::units_left`] describes: exact for the iteration loops, an upper bound
    /// for a capped world-model refit, and for an adjacency refresh counted with the cells
    /// known now (marking can add some).
    fn units_left(&self) -> u64 {
        let p = &self.plan;
        let ep = p.ep_steps as u64;
        let wm_due = || self.counters.world_model_due(&self.cfg);
        let wm = |begun: bool| self.world_model.as_ref().map_or(0, |w| w.refit_units_estimate(begun));
        let adj = |begun: bool| {
            let due = begun || self.counters.steps_since_eval >= self.cfg.schedule.eval_every_steps;
            if due { self.adjacency.as_ref().map_or(0, |a| a.update_units_estimate(begun)) } else { 0 }
        };
        let freq = self.cfg.manager.train_freq;
        let manager = if self.manager.is_some() && self.counters.steps_since_manager >= freq {
            ep.div_ceil(freq as u64)
        } else {
            0
        };
        let rounds = self.cfg.schedule.pretrain_rounds as u64;
        let cm_it =
            if self.cost_model.is_some() { self.cfg.schedule.cm_pretrain_iterations as u64 } else { 0 };
        let pretrain = |from: u64| (rounds.saturating_sub(from)) * (wm(false) + cm_it);
        match p.stage {
            Stage::Idle => 0,
            Stage::WarmUpEnd => {
                1 + if self.counters.total_steps >= self.cfg.schedule.exploration_steps as u64 {
                    pretrain(0)
                } else {
                    0
                }
            }
            Stage::PretrainWorld { round, begun } => {
                if round as u64 >= rounds {
                    0
                } else {
                    wm(begun) + cm_it + pretrain(round as u64 + 1)
                }
            }
            Stage::PretrainCost { round, left } => left as u64 + pretrain(round as u64 + 1),
            Stage::CostModel { left } => {
                left as u64 + if wm_due() { wm(false) } else { 0 } + ep + manager + adj(false) + 1
            }
            Stage::WorldModel { begun } => {
                (if begun || wm_due() { wm(begun) } else { 0 }) + ep + manager + adj(false) + 1
            }
            Stage::Controller { left } => left as u64 + manager + adj(false) + 1,
            Stage::Manager { left } => left as u64 + adj(false) + 1,
            Stage::Adjacency { begun } => adj(begun) + 1,
            Stage::Finish => 1,
        }
    }

    /// The probability that heading for `subgoal` (relative, goal space) from `obs` is
    /// unsafe: the larger of the cost model's verdict on the absolute subgoal and, when the
    /// world model is trained, the cost model on the states of an imagined rollout of the
    /// controller toward the subgoal (H_max steps). Non-finite input is an error.
    pub fn safety(&mut self, obs: &[f32], subgoal: &[f32]) -> Result<f32, Error> {
        AgentFpEnv::run(|| -> Result<f32, Error> {
            let (t, lim) = (&self.cfg.task, self.cfg.input_limit);
            check_bounded("obs", obs, t.obs_dim, lim)?;
            check_bounded("subgoal", subgoal, t.goal_dim, lim)?;
            let Some(cm) = &mut self.cost_model else {
                return Err(Error::State("safety: this configuration has no cost model"));
            };
            let p = self.controller.safety(obs, subgoal, cm, self.world_model.as_mut());
            if p.is_finite() { Ok(p) } else { Err(Error::NonFinite { what: "safety", index: None }) }
        })
    }

    /// A digest of every weight and optimiser state (for replay checks).
    pub fn digest(&self) -> u64 {
        // λ enters as an f32, whose conversion rounds by the environment's mode.
        AgentFpEnv::run(|| {
            let mut parts = [0u64; 5];
            parts[0] = self.controller.digest();
            parts[1] = self.manager.as_ref().map_or(0, |m| m.digest());
            parts[2] = self.cost_model.as_ref().map_or(0, |c| c.digest());
            parts[3] = self.world_model.as_ref().map_or(0, |w| w.digest());
            parts[4] = self.adjacency.as_ref().map_or(0, |a| a.digest());
            // FNV-1a over the parts' bytes.
            let mut h: u64 = 0xCBF2_9CE4_8422_2325;
            for p in parts {
                for b in p.to_le_bytes() {
                    h ^= b as u64;
                    h = h.wrapping_mul(0x0000_0100_0000_01B3);
                }
            }
            h
        })
    }
}

impl Agent {
    /// Heap bytes [`Agent::new`] allocates for `cfg`, computed without allocating: the sum of
    /// its parts' own counts, each derived from the sizes its constructor uses. The
    /// configuration should be valid. Worker threads (`cfg.threads > 1`) are not counted:
    /// their stacks are the system's memory, not the heap, and std's bookkeeping for a thread
    /// is a few hundred bytes; the count is the same for every thread count.
    pub fn memory_bytes(cfg: &Config) -> usize {
        let sw = cfg.switches();
        let t = &cfg.task;
        let mut b = Controller::memory_bytes(cfg);
        if sw.hierarchical {
            b += Manager::memory_bytes(cfg);
        }
        let z = PartSizes::of(cfg);
        if sw.cost_model {
            b += z.cost_model_bytes(cfg);
        }
        if sw.world_model {
            b += z.world_model_bytes(cfg);
        }
        if sw.adjacency {
            b += z.adjacency_bytes(cfg);
        }
        b + Episode::memory_bytes(t)
            + Scratch::memory_bytes(t)
            + Telemetry::memory_bytes(t)
            + cfg.heap_bytes()
            + Agent::guard_bytes(cfg)
    }
}

impl Config {
    /// Heap bytes an agent created from this configuration allocates ([`Agent::memory_bytes`]).
    pub fn memory_bytes(&self) -> usize {
        Agent::memory_bytes(self)
    }
}

/// Mean holdout MSE of the elites of a world-model refit.
/// The worker threads for `threads` (none for 1).
fn make_pool(threads: usize) -> Result<Option<Pool>, Error> {
    if threads <= 1 {
        return Ok(None);
    }
    Pool::new(threads).map(Some).map_err(|e| Error::Config { field: "threads", message: e.to_string() })
}

fn mean_elite_mse(r: &super::world_model::WmReport) -> f32 {
    let e = r.elites();
    if e.is_empty() {
        return 0.0;
    }
    e.iter().map(|&i| r.holdout_mse()[i as usize]).sum::<f32>() / e.len() as f32
}
