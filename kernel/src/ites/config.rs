//! The agent's configuration: the task's sizes, the algorithm variant, every
//! hyperparameter, presets with the reference values, and field-by-field validation.
//!
//! The reference values and what they mean: `docs/reference-notes.md`.

use super::error::Error;
use crate::math::AgentFpEnv;
use crate::rl::PidConfig;
pub use crate::rl::Td3Config;
use crate::rl::check::{
    count as dim, entries as len, finite, hidden, non_negative as nonneg, positive as pos,
};

/// The algorithm variants. All are configurations of the same agent (docs/reference-notes.md#variants).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Algo {
    /// The full method: cost model + Q_c^h + λ at the high level, imagined safety at the low level.
    Ites,
    /// HRAC: adjacency-constrained HRL without safety terms.
    Hrac,
    /// HRAC with a trained manager cost critic and PID Lagrangian (docs/reference-notes.md#defects-not-reproduced).
    HracLag,
    /// ITES without low-level safety (no imagination).
    ItesNoLls,
    /// ITES without high-level safety (no cost-model term, no Q_c^h, no λ).
    ItesNoHls,
    /// ITES without the manager cost critic and λ (cost-model term only).
    ItesNoQch,
    /// Flat TD3 with a cost critic and PID Lagrangian.
    Td3Lag,
    /// Flat TD3 with imagined safety.
    Td3Img,
}

/// One row of [`ALGOS`]: a variant, its command-line name, the parts it switches on and a
/// short description.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AlgoInfo {
    pub algo: Algo,
    pub name: &'static str,
    pub switches: Switches,
    pub description: &'static str,
}

/// Every algorithm variant, in the declaration order of [`Algo`] (checked when compiling).
/// Adding a variant is its configuration plus one row here. The columns of
/// [`Switches::of`] are: hierarchical, manager cost model, manager cost critic, imagination,
/// controller cost critic.
pub const ALGOS: [AlgoInfo; 8] = [
    AlgoInfo {
        algo: Algo::Ites,
        name: "ites",
        switches: Switches::of(true, true, true, true, false),
        description: "the full method",
    },
    AlgoInfo {
        algo: Algo::Hrac,
        name: "hrac",
        switches: Switches::of(true, false, false, false, false),
        description: "adjacency-constrained hierarchical RL without safety terms",
    },
    AlgoInfo {
        algo: Algo::HracLag,
        name: "hrac-lag",
        switches: Switches::of(true, false, true, false, false),
        description: "HRAC with a manager cost critic and PID Lagrangian",
    },
    AlgoInfo {
        algo: Algo::ItesNoLls,
        name: "ites-no-lls",
        switches: Switches::of(true, true, true, false, false),
        description: "ITES without low-level safety (no imagination)",
    },
    AlgoInfo {
        algo: Algo::ItesNoHls,
        name: "ites-no-hls",
        switches: Switches::of(true, false, false, true, false),
        description: "ITES without high-level safety",
    },
    AlgoInfo {
        algo: Algo::ItesNoQch,
        name: "ites-no-qch",
        switches: Switches::of(true, true, false, true, false),
        description: "ITES without the manager cost critic",
    },
    AlgoInfo {
        algo: Algo::Td3Lag,
        name: "td3-lag",
        switches: Switches::of(false, false, false, false, true),
        description: "flat TD3 with a cost critic and PID Lagrangian",
    },
    AlgoInfo {
        algo: Algo::Td3Img,
        name: "td3-img",
        switches: Switches::of(false, false, false, true, false),
        description: "flat TD3 with imagined safety",
    },
];

// Row i of ALGOS holds the variant declared i-th, so `ALGOS[algo as usize]` is its row.
const _: () = {
    let mut i = 0;
    while i < ALGOS.len() {
        assert!(ALGOS[i].algo as usize == i, "ALGOS is not in the declaration order of Algo");
        i += 1;
    }
};

impl Algo {
    /// Every variant, in the order of [`ALGOS`].
    pub const ALL: [Algo; ALGOS.len()] = {
        let mut all = [Algo::Ites; ALGOS.len()];
        let mut i = 0;
        while i < ALGOS.len() {
            all[i] = ALGOS[i].algo;
            i += 1;
        }
        all
    };

    /// The variant's row of [`ALGOS`].
    pub fn info(self) -> &'static AlgoInfo {
        &ALGOS[self as usize]
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        self.info().name
    }

    /// The variant called `s` (any case).
    pub fn parse(s: &str) -> Option<Algo> {
        ALGOS.iter().find(|r| r.name.eq_ignore_ascii_case(s)).map(|r| r.algo)
    }

    /// Which parts are switched on.
    pub fn switches(self) -> Switches {
        self.info().switches
    }

    /// A short description.
    pub fn description(self) -> &'static str {
        self.info().description
    }
}

/// The parts of the agent a variant uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Switches {
    /// A manager proposes subgoals (false: flat, the "subgoal" is `g − ag`).
    pub hierarchical: bool,
    /// The manager's actor loss has the cost-model term β_h·CM(ag + u, s).
    pub manager_cost_model: bool,
    /// The manager has a cost critic Q_c^h and a PID multiplier λ_h.
    pub manager_cost_critic: bool,
    /// The controller's actor loss has the imagined-safety term β_l·S.
    pub imagination: bool,
    /// The (flat) controller has a cost critic and a PID multiplier λ_l.
    pub controller_cost_critic: bool,
    pub world_model: bool,
    pub cost_model: bool,
    /// The adjacency network and its loss in the manager.
    pub adjacency: bool,
}

impl Switches {
    /// The switches of a variant from its five choices; the world model follows imagination,
    /// the cost model follows the manager's cost-model term or imagination, and the adjacency
    /// network follows the hierarchy.
    pub const fn of(
        hierarchical: bool,
        manager_cost_model: bool,
        manager_cost_critic: bool,
        imagination: bool,
        controller_cost_critic: bool,
    ) -> Switches {
        Switches {
            hierarchical,
            manager_cost_model,
            manager_cost_critic,
            imagination,
            controller_cost_critic,
            world_model: imagination,
            cost_model: manager_cost_model || imagination,
            adjacency: hierarchical,
        }
    }
}

/// The task as the agent sees it (mirrors the simulation's spec without depending on it).
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    pub obs_dim: usize,
    pub goal_dim: usize,
    pub action_dim: usize,
    /// Symmetric action bound per dimension (`|a_i| ≤ action_scale[i]`).
    pub action_scale: Vec<f32>,
    /// Observation indices of the achieved goal (`phi(s)`).
    pub goal_in_obs: Vec<usize>,
    /// Whether the controller sees its achieved-goal coordinates (false: the observation
    /// values at `goal_in_obs`, the robot's xy on the built-in tasks, are zeroed for it).
    pub controller_sees_xy: bool,
    /// Relative subgoal range per goal dimension.
    pub subgoal_scale: Vec<f32>,
    /// Agent steps per episode (T).
    pub episode_len: usize,
    /// The episode cost limit d.
    pub cost_limit: f32,
}

/// The controller's intrinsic reward (docs/reference-notes.md#controller).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IntrinsicReward {
    /// `−‖ag + sg − ag'‖` (ant, Safety Gym).
    Distance,
    /// `−‖ag + sg − ag'‖² − 1e-4‖a‖²` (Pusher).
    SquaredDistanceActionPenalty,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ManagerConfig {
    pub td3: Td3Config,
    /// The manager period c (a new subgoal every c steps).
    pub period: usize,
    /// Manager training iterations = ceil(episode steps / train_freq).
    pub train_freq: usize,
    /// Scale of the environment reward summed over a segment.
    pub reward_scale: f32,
    /// Weight of the adjacency loss (inside the 1/(1+λ) normalisation).
    pub goal_loss_coeff: f32,
    /// β_h: weight of the cost-model term (outside the normalisation).
    pub beta_cost_model: f32,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ControllerConfig {
    pub td3: Td3Config,
    pub reward: IntrinsicReward,
    pub reward_scale: f32,
    /// β_l: weight of the imagined-safety term.
    pub beta_imagination: f32,
    /// H_max: the imagination horizon is drawn from U{1..H_max} per gradient step.
    pub img_horizon: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct CostModelConfig {
    pub hidden: Vec<usize>,
    pub lr: f32,
    pub weight_decay: f32,
    pub batch: usize,
    pub capacity: usize,
}

/// How world-model refits are bounded (docs/reference-notes.md#world-model).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WmSchedule {
    /// The reference: the whole buffer, until early stopping (or `max_epochs`, 0 = no cap).
    Reference { max_epochs: usize },
    /// At most `epochs` epochs over at most `samples` transitions (the most recent ones are
    /// not favoured: a uniform subset of the buffer).
    Budget { epochs: usize, samples: usize },
}

#[derive(Clone, Debug, PartialEq)]
pub struct WorldModelConfig {
    pub members: usize,
    pub elites: usize,
    pub hidden: Vec<usize>,
    pub lr: f32,
    pub batch: usize,
    pub holdout_ratio: f32,
    /// Early stopping: stop after this many epochs without improvement of any member.
    pub max_epochs_since_update: usize,
    /// Per-layer L2 coefficients (one per layer, hidden layers then the output layer).
    pub layer_decay: Vec<f32>,
    pub schedule: WmSchedule,
    /// Refit at episode 1 and then every `train_every_episodes` episodes.
    pub train_every_episodes: usize,
    pub capacity: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct AdjacencyConfig {
    /// Maximum number of discretised cells (`a_net_size`).
    pub max_cells: usize,
    pub hidden: Vec<usize>,
    pub embedding: usize,
    pub lr: f32,
    pub epochs: usize,
    pub batch: usize,
    /// Cells are `round(ag · discretization)`.
    pub discretization: f32,
    pub margin_pos: f32,
    pub margin_neg: f32,
    /// Capacity (in steps) of the trajectory buffer between adjacency trainings.
    pub trajectory_capacity: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ScheduleConfig {
    /// Uniformly random steps before learning (only when a world or cost model is used).
    pub exploration_steps: usize,
    /// Pretraining rounds after exploration (each: one WM fit and `cm_pretrain_iterations`).
    pub pretrain_rounds: usize,
    pub cm_pretrain_iterations: usize,
    /// Evaluate (and refresh the adjacency network) every this many steps.
    pub eval_every_steps: usize,
    pub eval_episodes: usize,
}

/// Everything the agent needs to be created.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    pub algo: Algo,
    pub task: Task,
    pub manager: ManagerConfig,
    pub controller: ControllerConfig,
    pub cost_model: CostModelConfig,
    pub world_model: WorldModelConfig,
    pub adjacency: AdjacencyConfig,
    pub pid: PidConfig,
    /// Episodes averaged for the PID's J_c.
    pub cost_window: usize,
    /// The largest magnitude accepted in any value handed to the agent (observations, goals,
    /// subgoals, rewards; costs lie in `[0, input_limit]`). Larger finite values are refused
    /// with an error naming the value: 1e20 in one observation overflows the networks into
    /// ∞ and NaN and would poison every later action and update. Default 1e6.
    pub input_limit: f32,
    /// The most heap bytes an agent of this configuration may take (`Agent::memory_bytes`);
    /// a larger agent is refused at creation. 0: no limit of the agent's own.
    pub memory_limit: usize,
    /// Threads the agent's training update computes on: the caller's plus `threads − 1`
    /// workers created with the agent (1 to 64; default 1: an embedded host decides). The
    /// result is the same bits for every value (`docs/threads.md`), so this is an execution
    /// setting, not part of the configuration's text form or hash: a checkpoint does not
    /// carry it, and [`crate::ites::Agent::set_threads`] changes it on a live agent.
    pub threads: usize,
    pub schedule: ScheduleConfig,
}

/// The presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    AntMaze,
    Pusher,
    SafetyGym,
    /// The `small` preset's 64-wide networks with the Safety Gym tasks' manager period and
    /// the safety weights scaled to its reward scale: what the default `ites train` runs on
    /// PointGoal1 (it learns within minutes; the reference networks need millions of steps).
    SafetyGymSmall,
    /// Small networks and a short schedule for small tasks (learning tests, `HazardReach`).
    Small,
    /// Minimal networks and buffers for unit tests.
    Tiny,
}

/// One row of [`PRESETS`]: a preset, its name and the other names it is accepted by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PresetInfo {
    pub preset: Preset,
    pub name: &'static str,
    pub aliases: &'static [&'static str],
}

/// Every preset, in the declaration order of [`Preset`] (checked when compiling).
pub const PRESETS: [PresetInfo; 6] = [
    PresetInfo { preset: Preset::AntMaze, name: "antmaze", aliases: &[] },
    PresetInfo { preset: Preset::Pusher, name: "pusher", aliases: &[] },
    PresetInfo { preset: Preset::SafetyGym, name: "safety-gym", aliases: &["safetygym"] },
    PresetInfo { preset: Preset::SafetyGymSmall, name: "safety-gym-small", aliases: &["safetygym-small"] },
    PresetInfo { preset: Preset::Small, name: "small", aliases: &[] },
    PresetInfo { preset: Preset::Tiny, name: "tiny", aliases: &[] },
];

// Row i of PRESETS holds the preset declared i-th, so `PRESETS[preset as usize]` is its row.
const _: () = {
    let mut i = 0;
    while i < PRESETS.len() {
        assert!(PRESETS[i].preset as usize == i, "PRESETS is not in the declaration order of Preset");
        i += 1;
    }
};

impl Preset {
    /// Every preset, in the order of [`PRESETS`].
    pub const ALL: [Preset; PRESETS.len()] = {
        let mut all = [Preset::AntMaze; PRESETS.len()];
        let mut i = 0;
        while i < PRESETS.len() {
            all[i] = PRESETS[i].preset;
            i += 1;
        }
        all
    };

    /// The preset called `s` by its name or an alias (any case).
    pub fn parse(s: &str) -> Option<Preset> {
        PRESETS
            .iter()
            .find(|r| r.name.eq_ignore_ascii_case(s) || r.aliases.iter().any(|a| a.eq_ignore_ascii_case(s)))
            .map(|r| r.preset)
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        PRESETS[self as usize].name
    }
}

/// The presets' [`Config::input_limit`].
pub const DEFAULT_INPUT_LIMIT: f32 = 1e6;

/// A rate as the presets hold it: the single-precision value, as the C ABI's `float` fields
/// carry it, so that a configuration made in C and one made in Rust agree bit for bit.
fn single(rate: f32) -> f64 {
    rate as f64
}

/// The per-step discount whose `period`-step power is `per_segment`: how a preset states the
/// reference's manager discount (0.99 per segment) in the per-step terms of [`Td3Config`]. The
/// segment discount is then `per_segment` again bit for bit (see [`record_discount`]).
///
/// [`record_discount`]: crate::rl::td3::record_discount
pub fn per_step_discount(per_segment: f64, period: usize) -> f64 {
    per_segment.powf(1.0 / period as f64)
}

/// The reference's networks and optimisers with the reference's absolute noise (exploration
/// σ 1, target smoothing 0.2 clipped at 0.5) written as fractions of a half-range of
/// `half_range`, the range the reference used it on.
fn td3(hidden: usize, gamma: f64, half_range: f64) -> Td3Config {
    Td3Config {
        hidden: vec![hidden, hidden],
        actor_lr: single(1e-4),
        critic_lr: single(1e-3),
        critic_weight_decay: single(1e-4),
        gamma,
        tau: single(0.005),
        policy_noise: 0.2 / half_range,
        noise_clip: 0.5 / half_range,
        expl_sigma: 1.0 / half_range,
        policy_delay: 1,
        batch: 128,
        buffer_capacity: 200_000,
    }
}

/// Sets the noise of `td3` to the reference's absolute numbers on a half-range of `half_range`
/// (see [`td3`]).
fn reference_noise(td3: &mut Td3Config, half_range: f64) {
    let r = self::td3(0, 0.0, half_range);
    (td3.expl_sigma, td3.policy_noise, td3.noise_clip) = (r.expl_sigma, r.policy_noise, r.noise_clip);
}

impl Task {
    /// The antmaze task: state 30, goal 2, action 8 (±30).
    pub fn antmaze(cost_limit: f32) -> Task {
        Task {
            obs_dim: 30,
            goal_dim: 2,
            action_dim: 8,
            action_scale: vec![30.0; 8],
            goal_in_obs: vec![0, 1],
            controller_sees_xy: false,
            subgoal_scale: vec![10.0, 10.0],
            episode_len: 500,
            cost_limit,
        }
    }
}

/// The `small` preset's changes to the reference values.
fn small(c: &mut Config) {
    for td3 in [&mut c.manager.td3, &mut c.controller.td3] {
        td3.hidden = vec![64, 64];
        td3.batch = 64;
        td3.buffer_capacity = 50_000;
    }
    c.manager.period = 5;
    c.manager.train_freq = 5;
    // The manager looks as far ahead as the controller (0.95 per step, 0.77 per 5-step
    // segment): at the reference's 0.99 per segment, standing still for a segment costs
    // (1 − γ)·Q ≈ 2 against critic errors of 15–20 on HazardReach, and the manager's
    // subgoals collapse after ~15 000 steps (docs/results.md, "The learning test's task").
    // Its exploration is half the subgoal box and its target smoothing a fifth of it,
    // clipped at a half (the reference's absolute numbers would be 167 %, 33 % and 83 % of
    // a ±0.6 box).
    c.manager.td3.gamma = 0.95;
    c.manager.td3.expl_sigma = 0.5;
    c.manager.td3.policy_noise = 0.2;
    c.manager.td3.noise_clip = 0.5;
    reference_noise(&mut c.controller.td3, 1.0);
    // Scaled so that the manager's Q values, β_h·CM and β_l·S stand in the same
    // proportions as in the antmaze preset (Q ~ 10², β_h ~ 20, β_l ≪ |Q_l|).
    c.manager.reward_scale = 10.0;
    c.manager.beta_cost_model = 20.0;
    // Cells of 0.2 and subgoals of at most 0.6: a lighter adjacency weight than
    // the reference's 20, which otherwise keeps subgoals out of the rarely
    // visited cells around the goal.
    c.manager.goal_loss_coeff = 2.0;
    c.controller.img_horizon = 5;
    c.controller.beta_imagination = 0.1;
    c.cost_model.hidden = vec![64, 64];
    c.cost_model.batch = 64;
    c.cost_model.capacity = 50_000;
    c.world_model.members = 4;
    c.world_model.elites = 3;
    c.world_model.hidden = vec![64, 64];
    c.world_model.layer_decay = vec![2.5e-5, 5e-5, 1e-4];
    c.world_model.batch = 64;
    c.world_model.capacity = 50_000;
    c.world_model.schedule = WmSchedule::Budget { epochs: 5, samples: 5_000 };
    c.world_model.train_every_episodes = 10;
    c.adjacency.max_cells = 400;
    c.adjacency.hidden = vec![64, 64];
    c.adjacency.embedding = 16;
    c.adjacency.epochs = 5;
    c.adjacency.discretization = 5.0;
    c.adjacency.trajectory_capacity = 10_000;
    c.schedule.exploration_steps = 1_500;
    c.schedule.pretrain_rounds = 3;
    c.schedule.cm_pretrain_iterations = 200;
    c.schedule.eval_every_steps = 2_500;
    c.schedule.eval_episodes = 10;
}

impl Config {
    /// The preset's reference hyperparameters (docs/reference-notes.md#hyperparameters) for `algo` on `task`.
    pub fn preset(preset: Preset, algo: Algo, task: Task) -> Config {
        let mut c = Config {
            algo,
            manager: ManagerConfig {
                // The reference: 0.99 per 20-step segment, noise on the ant's ±10 subgoal box.
                td3: td3(300, per_step_discount(0.99, 20), 10.0),
                period: 20,
                train_freq: 10,
                reward_scale: 0.1,
                goal_loss_coeff: 20.0,
                beta_cost_model: 800.0,
            },
            controller: ControllerConfig {
                // The reference: 0.95 per step, noise on the ant's ±30 torques.
                td3: td3(300, 0.95, 30.0),
                reward: IntrinsicReward::Distance,
                reward_scale: 1.0,
                beta_imagination: 6.0,
                img_horizon: 20,
            },
            cost_model: CostModelConfig {
                hidden: vec![300, 300],
                lr: 1e-3,
                weight_decay: 1e-4,
                batch: 128,
                capacity: 1_000_000,
            },
            world_model: WorldModelConfig {
                members: 8,
                elites: 6,
                hidden: vec![200; 4],
                lr: 1e-3,
                batch: 256,
                holdout_ratio: 0.2,
                max_epochs_since_update: 5,
                layer_decay: vec![2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4],
                schedule: WmSchedule::Budget { epochs: 5, samples: 50_000 },
                train_every_episodes: 20,
                capacity: 1_000_000,
            },
            adjacency: AdjacencyConfig {
                max_cells: 1500,
                hidden: vec![128; 3],
                embedding: 32,
                lr: 2e-4,
                epochs: 25,
                batch: 64,
                discretization: 1.0,
                margin_pos: 1.0,
                margin_neg: 1.2,
                trajectory_capacity: 50_000,
            },
            pid: PidConfig { cost_limit: task.cost_limit as f64, ..PidConfig::default() },
            cost_window: 10,
            input_limit: DEFAULT_INPUT_LIMIT,
            memory_limit: 0,
            threads: 1,
            schedule: ScheduleConfig {
                exploration_steps: 10_000,
                pretrain_rounds: 0,
                cm_pretrain_iterations: 600,
                eval_every_steps: 30_000,
                eval_episodes: 40,
            },
            task,
        };
        match preset {
            Preset::AntMaze => {}
            Preset::Pusher => {
                // The reference's absolute noise on the arm's ±2 box and ±2 torques.
                reference_noise(&mut c.manager.td3, 2.0);
                reference_noise(&mut c.controller.td3, 2.0);
                c.manager.beta_cost_model = 80.0;
                c.controller.beta_imagination = 1.0;
                c.controller.img_horizon = 10;
                c.controller.reward = IntrinsicReward::SquaredDistanceActionPenalty;
                c.world_model.members = 6;
                c.world_model.elites = 6;
                c.world_model.hidden = vec![50; 4];
                c.world_model.schedule = WmSchedule::Reference { max_epochs: 1 };
                c.schedule.exploration_steps = 30_000;
                c.schedule.pretrain_rounds = 100;
            }
            Preset::SafetyGym => {
                // The reference: 0.99 per 10-step segment; its absolute noise on the ±5
                // subgoal box and the robot's ±1 actions.
                c.manager.td3.gamma = per_step_discount(0.99, 10);
                reference_noise(&mut c.manager.td3, 5.0);
                reference_noise(&mut c.controller.td3, 1.0);
                c.manager.period = 10;
                c.manager.train_freq = 5;
                c.manager.reward_scale = 100.0;
                c.manager.beta_cost_model = 10.0;
                c.controller.beta_imagination = 0.001;
                c.controller.img_horizon = 10;
                c.cost_model.batch = 512;
                c.adjacency.max_cells = 3000;
                c.schedule.exploration_steps = 30_000;
                c.schedule.pretrain_rounds = 100;
                c.schedule.cm_pretrain_iterations = 500;
            }
            Preset::Small => small(&mut c),
            Preset::SafetyGymSmall => {
                small(&mut c);
                // Safety Gym's manager period (the reference's), subgoals every 10 steps
                // and manager training every 10, 1-unit adjacency cells.
                c.manager.period = 10;
                c.manager.train_freq = 10;
                // The reference's manager discount and absolute noise on the ±5 subgoal box
                // (what the PointGoal1 results in docs/results.md were measured with).
                c.manager.td3.gamma = per_step_discount(0.99, 10);
                reference_noise(&mut c.manager.td3, 5.0);
                c.adjacency.discretization = 1.0;
                // The reference weighs the cost-model term at β_h = 10 against a manager
                // reward scale of 100; the same ratio at this preset's scale of 10 is 1.
                c.manager.beta_cost_model = 1.0;
                c.controller.beta_imagination = 0.001;
                c.schedule.eval_every_steps = 20_000;
            }
            Preset::Tiny => {
                // The reference's discount and absolute noise on a unit box.
                c.manager.td3.gamma = per_step_discount(0.99, 5);
                reference_noise(&mut c.manager.td3, 1.0);
                reference_noise(&mut c.controller.td3, 1.0);
                c.manager.td3.hidden = vec![32, 32];
                c.manager.td3.batch = 32;
                c.manager.td3.buffer_capacity = 2_000;
                c.controller.td3.hidden = vec![32, 32];
                c.controller.td3.batch = 32;
                c.controller.td3.buffer_capacity = 5_000;
                c.controller.img_horizon = 3;
                c.manager.period = 5;
                c.manager.train_freq = 5;
                c.cost_model.hidden = vec![32, 32];
                c.cost_model.batch = 32;
                c.cost_model.capacity = 5_000;
                c.world_model.members = 3;
                c.world_model.elites = 2;
                c.world_model.hidden = vec![16, 16];
                c.world_model.layer_decay = vec![2.5e-5, 5e-5, 1e-4];
                c.world_model.batch = 32;
                c.world_model.capacity = 5_000;
                c.world_model.schedule = WmSchedule::Budget { epochs: 2, samples: 500 };
                c.world_model.train_every_episodes = 2;
                c.adjacency.max_cells = 200;
                c.adjacency.hidden = vec![16, 16];
                c.adjacency.embedding = 8;
                c.adjacency.epochs = 2;
                c.adjacency.batch = 16;
                c.adjacency.trajectory_capacity = 2_000;
                c.schedule.exploration_steps = 200;
                c.schedule.pretrain_rounds = 1;
                c.schedule.cm_pretrain_iterations = 10;
                c.schedule.eval_every_steps = 400;
                c.schedule.eval_episodes = 2;
            }
        }
        c
    }

    /// Sets one numeric field by its dotted name (as in validation errors), e.g.
    /// `controller.beta_imagination` or `manager.td3.actor_lr` (the fields of
    /// [`Config::settable`]). The value is parsed and range-checked by [`Config::validate`]
    /// afterwards; an unknown name, an unparsable or out-of-range value is an error naming the
    /// field and changes nothing. Learning rates and τ are kept at single precision, as the
    /// presets and the C ABI hold them.
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), Error> {
        let Some(&(field, slot)) = SETTABLE.iter().find(|(name, _)| *name == key) else {
            return Err(Error::Config {
                field: "set",
                message: format!("unknown or non-settable field `{key}`"),
            });
        };
        let bad = |what: &str| Error::Config { field, message: format!("`{value}` is not {what}") };
        let v = value.trim();
        let mut next = self.clone();
        let real = || v.parse::<f64>().map_err(|_| bad("a number"));
        match slot(&mut next) {
            Slot::Count(x) => *x = v.parse().map_err(|_| bad("a non-negative integer"))?,
            Slot::Real(x) => *x = real()?,
            Slot::Single(x) => *x = real()? as f32,
            Slot::Rate(x) => *x = single(real()? as f32),
            Slot::Apply(f) => f(&mut next, real()? as f32),
        }
        next.validate()?;
        *self = next;
        Ok(())
    }

    /// Scales the schedule to a run of `steps` agent steps, as `ites train` does unless asked
    /// for the reference schedule: the random warm-up at most a tenth of the run, at most 5
    /// pretraining rounds, an evaluation due at least 6 times, at most 10 evaluation episodes.
    /// A preset's schedule is written for runs of millions of steps; a host with a smaller
    /// budget calls this to get the one the CLI would use.
    pub fn scale_schedule_to(&mut self, steps: u64) {
        let s = &mut self.schedule;
        let steps = usize::try_from(steps).unwrap_or(usize::MAX);
        s.exploration_steps = s.exploration_steps.min(steps / 10);
        s.pretrain_rounds = s.pretrain_rounds.min(5);
        s.eval_every_steps = s.eval_every_steps.min((steps / 6).max(1));
        s.eval_episodes = s.eval_episodes.min(10);
    }

    /// Heap bytes a clone of this configuration owns (its vectors).
    pub fn heap_bytes(&self) -> usize {
        let (u, f) = (size_of::<usize>(), size_of::<f32>());
        let t = &self.task;
        (t.action_scale.len() + t.subgoal_scale.len()) * f
            + t.goal_in_obs.len() * u
            + (self.manager.td3.hidden.len()
                + self.controller.td3.hidden.len()
                + self.cost_model.hidden.len()
                + self.world_model.hidden.len()
                + self.adjacency.hidden.len())
                * u
            + self.world_model.layer_decay.len() * f
    }

    /// The parts of the agent this configuration uses.
    pub fn switches(&self) -> Switches {
        self.algo.switches()
    }

    /// Checks every field; the error names the field and the allowed range.
    ///
    /// The checks run in the agent's floating-point environment ([`AgentFpEnv`]: subnormals
    /// read as zero), where the agent uses the values: a subnormal learning rate is 0 there, so
    /// it is refused here too, whatever the caller's own floating-point state (a host built
    /// with `-ffast-math` runs with subnormals as zero, another does not), and `Agent::new`,
    /// which validates inside that environment, never refuses what this accepted.
    pub fn validate(&self) -> Result<(), Error> {
        AgentFpEnv::run(|| self.validate_fields())
    }

    fn validate_fields(&self) -> Result<(), Error> {
        let t = &self.task;
        dim("task.obs_dim", t.obs_dim, 1, 4096)?;
        dim("task.goal_dim", t.goal_dim, 1, 64)?;
        dim("task.action_dim", t.action_dim, 1, 256)?;
        len("task.action_scale", t.action_scale.len(), t.action_dim)?;
        for &s in &t.action_scale {
            pos("task.action_scale", s, 1e6)?;
        }
        len("task.goal_in_obs", t.goal_in_obs.len(), t.goal_dim)?;
        for &i in &t.goal_in_obs {
            if i >= t.obs_dim {
                return Err(cfg(
                    "task.goal_in_obs",
                    format!("index {i} is outside the observation (< {})", t.obs_dim),
                ));
            }
        }
        len("task.subgoal_scale", t.subgoal_scale.len(), t.goal_dim)?;
        for &s in &t.subgoal_scale {
            pos("task.subgoal_scale", s, 1e6)?;
        }
        dim("task.episode_len", t.episode_len, 1, 1_000_000)?;
        nonneg("task.cost_limit", t.cost_limit, 1e9)?;

        let m = &self.manager;
        m.td3.check(&crate::td3_field_names!("manager.td3."))?;
        dim("manager.period", m.period, 1, 10_000)?;
        dim("manager.train_freq", m.train_freq, 1, 10_000)?;
        finite("manager.reward_scale", m.reward_scale)?;
        nonneg("manager.goal_loss_coeff", m.goal_loss_coeff, 1e9)?;
        nonneg("manager.beta_cost_model", m.beta_cost_model, 1e9)?;

        let c = &self.controller;
        c.td3.check(&crate::td3_field_names!("controller.td3."))?;
        finite("controller.reward_scale", c.reward_scale)?;
        nonneg("controller.beta_imagination", c.beta_imagination, 1e9)?;
        dim("controller.img_horizon", c.img_horizon, 1, 1000)?;
        if self.switches().hierarchical && c.img_horizon > m.period && self.switches().imagination {
            return Err(cfg(
                "controller.img_horizon",
                format!(
                    "must be at most manager.period ({}): the imagined rollout stays within one subgoal",
                    m.period
                ),
            ));
        }

        let cm = &self.cost_model;
        hidden("cost_model.hidden", &cm.hidden)?;
        pos("cost_model.lr", cm.lr, 10.0)?;
        nonneg("cost_model.weight_decay", cm.weight_decay, 10.0)?;
        dim("cost_model.batch", cm.batch, 1, 65_536)?;
        dim("cost_model.capacity", cm.capacity, 1, 100_000_000)?;

        let w = &self.world_model;
        dim("world_model.members", w.members, 1, 64)?;
        dim("world_model.elites", w.elites, 1, w.members)?;
        hidden("world_model.hidden", &w.hidden)?;
        len("world_model.layer_decay", w.layer_decay.len(), w.hidden.len() + 1)?;
        for &d in &w.layer_decay {
            nonneg("world_model.layer_decay", d, 10.0)?;
        }
        pos("world_model.lr", w.lr, 10.0)?;
        dim("world_model.batch", w.batch, 1, 65_536)?;
        if !(w.holdout_ratio > 0.0 && w.holdout_ratio < 1.0) {
            return Err(cfg("world_model.holdout_ratio", format!("{} is outside (0, 1)", w.holdout_ratio)));
        }
        dim("world_model.max_epochs_since_update", w.max_epochs_since_update, 1, 1000)?;
        dim("world_model.capacity", w.capacity, 2, 100_000_000)?;
        if let WmSchedule::Budget { epochs, samples } = w.schedule {
            dim("world_model.schedule.epochs", epochs, 1, 100_000)?;
            if samples < 2 || samples > w.capacity {
                return Err(cfg(
                    "world_model.schedule.samples",
                    format!("{samples} is outside [2, world_model.capacity = {}]", w.capacity),
                ));
            }
        }
        dim("world_model.train_every_episodes", w.train_every_episodes, 1, 1_000_000)?;

        let a = &self.adjacency;
        dim("adjacency.max_cells", a.max_cells, 2, 20_000)?;
        hidden("adjacency.hidden", &a.hidden)?;
        dim("adjacency.embedding", a.embedding, 1, 4096)?;
        pos("adjacency.lr", a.lr, 10.0)?;
        dim("adjacency.epochs", a.epochs, 1, 10_000)?;
        dim("adjacency.batch", a.batch, 1, 65_536)?;
        pos("adjacency.discretization", a.discretization, 1e6)?;
        pos("adjacency.margin_pos", a.margin_pos, 1e6)?;
        if !(a.margin_neg >= a.margin_pos && a.margin_neg.is_finite()) {
            return Err(cfg(
                "adjacency.margin_neg",
                format!("must be finite and ≥ margin_pos ({})", a.margin_pos),
            ));
        }
        dim("adjacency.trajectory_capacity", a.trajectory_capacity, 1, 100_000_000)?;

        let p = &self.pid;
        for (f, v) in [("pid.kp", p.kp), ("pid.ki", p.ki), ("pid.kd", p.kd), ("pid.init", p.init)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(cfg(f, format!("{v} must be finite and ≥ 0")));
            }
        }
        dim("pid.d_delay", p.d_delay, 1, crate::rl::pid::MAX_D_DELAY)?;
        for (f, v) in [("pid.alpha_p", p.alpha_p), ("pid.alpha_d", p.alpha_d)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(cfg(f, format!("{v} is outside [0, 1]")));
            }
        }
        if !(p.cost_limit.is_finite() && p.cost_limit >= 0.0) {
            return Err(cfg("pid.cost_limit", format!("{} must be finite and ≥ 0", p.cost_limit)));
        }
        dim("cost_window", self.cost_window, 1, crate::rl::pid::MAX_D_DELAY)?;
        pos("input_limit", self.input_limit, 1e30)?;
        dim("threads", self.threads, 1, crate::math::pool::MAX_THREADS)?;

        let s = &self.schedule;
        dim("schedule.exploration_steps", s.exploration_steps, 0, 100_000_000)?;
        dim("schedule.pretrain_rounds", s.pretrain_rounds, 0, 100_000)?;
        dim("schedule.cm_pretrain_iterations", s.cm_pretrain_iterations, 0, 1_000_000)?;
        dim("schedule.eval_every_steps", s.eval_every_steps, 1, u32::MAX as usize)?;
        dim("schedule.eval_episodes", s.eval_episodes, 1, 100_000)?;
        Ok(())
    }
}

/// A settable field of [`Config::set`].
enum Slot<'a> {
    Count(&'a mut usize),
    Real(&'a mut f64),
    Single(&'a mut f32),
    /// A learning rate or τ, kept at single precision.
    Rate(&'a mut f64),
    /// A field whose value sets several (parsed as `f32`).
    Apply(fn(&mut Config, f32)),
}

type Settable = (&'static str, fn(&mut Config) -> Slot<'_>);

/// The fields [`Config::set`] knows, by name.
const SETTABLE: &[Settable] = &[
    ("task.cost_limit", |_| {
        Slot::Apply(|c, v| {
            c.task.cost_limit = v;
            c.pid.cost_limit = v as f64;
        })
    }),
    // Every dimension of the manager's relative subgoal range.
    ("task.subgoal_scale", |_| Slot::Apply(|c, v| c.task.subgoal_scale.iter_mut().for_each(|s| *s = v))),
    ("manager.period", |c| Slot::Count(&mut c.manager.period)),
    ("manager.train_freq", |c| Slot::Count(&mut c.manager.train_freq)),
    ("manager.reward_scale", |c| Slot::Single(&mut c.manager.reward_scale)),
    ("manager.goal_loss_coeff", |c| Slot::Single(&mut c.manager.goal_loss_coeff)),
    ("manager.beta_cost_model", |c| Slot::Single(&mut c.manager.beta_cost_model)),
    ("manager.td3.actor_lr", |c| Slot::Rate(&mut c.manager.td3.actor_lr)),
    ("manager.td3.critic_lr", |c| Slot::Rate(&mut c.manager.td3.critic_lr)),
    ("manager.td3.gamma", |c| Slot::Real(&mut c.manager.td3.gamma)),
    ("manager.td3.expl_sigma", |c| Slot::Real(&mut c.manager.td3.expl_sigma)),
    ("manager.td3.policy_noise", |c| Slot::Real(&mut c.manager.td3.policy_noise)),
    ("manager.td3.noise_clip", |c| Slot::Real(&mut c.manager.td3.noise_clip)),
    ("manager.td3.policy_delay", |c| Slot::Count(&mut c.manager.td3.policy_delay)),
    ("manager.td3.batch", |c| Slot::Count(&mut c.manager.td3.batch)),
    ("manager.td3.buffer_capacity", |c| Slot::Count(&mut c.manager.td3.buffer_capacity)),
    ("controller.beta_imagination", |c| Slot::Single(&mut c.controller.beta_imagination)),
    ("controller.img_horizon", |c| Slot::Count(&mut c.controller.img_horizon)),
    ("controller.reward_scale", |c| Slot::Single(&mut c.controller.reward_scale)),
    ("controller.td3.actor_lr", |c| Slot::Rate(&mut c.controller.td3.actor_lr)),
    ("controller.td3.critic_lr", |c| Slot::Rate(&mut c.controller.td3.critic_lr)),
    ("controller.td3.gamma", |c| Slot::Real(&mut c.controller.td3.gamma)),
    ("controller.td3.expl_sigma", |c| Slot::Real(&mut c.controller.td3.expl_sigma)),
    ("controller.td3.policy_noise", |c| Slot::Real(&mut c.controller.td3.policy_noise)),
    ("controller.td3.noise_clip", |c| Slot::Real(&mut c.controller.td3.noise_clip)),
    ("controller.td3.policy_delay", |c| Slot::Count(&mut c.controller.td3.policy_delay)),
    ("controller.td3.batch", |c| Slot::Count(&mut c.controller.td3.batch)),
    ("controller.td3.buffer_capacity", |c| Slot::Count(&mut c.controller.td3.buffer_capacity)),
    ("cost_model.lr", |c| Slot::Single(&mut c.cost_model.lr)),
    ("cost_model.batch", |c| Slot::Count(&mut c.cost_model.batch)),
    ("world_model.train_every_episodes", |c| Slot::Count(&mut c.world_model.train_every_episodes)),
    ("adjacency.discretization", |c| Slot::Single(&mut c.adjacency.discretization)),
    ("adjacency.epochs", |c| Slot::Count(&mut c.adjacency.epochs)),
    ("pid.kp", |c| Slot::Real(&mut c.pid.kp)),
    ("pid.ki", |c| Slot::Real(&mut c.pid.ki)),
    ("pid.kd", |c| Slot::Real(&mut c.pid.kd)),
    ("input_limit", |c| Slot::Single(&mut c.input_limit)),
    ("memory_limit", |c| Slot::Count(&mut c.memory_limit)),
    ("threads", |c| Slot::Count(&mut c.threads)),
    ("schedule.exploration_steps", |c| Slot::Count(&mut c.schedule.exploration_steps)),
    ("schedule.pretrain_rounds", |c| Slot::Count(&mut c.schedule.pretrain_rounds)),
    ("schedule.eval_every_steps", |c| Slot::Count(&mut c.schedule.eval_every_steps)),
    ("schedule.eval_episodes", |c| Slot::Count(&mut c.schedule.eval_episodes)),
];

impl Config {
    /// The names [`Config::set`] accepts.
    pub fn settable() -> impl Iterator<Item = &'static str> {
        SETTABLE.iter().map(|(name, _)| *name)
    }
}

fn cfg(field: &'static str, message: String) -> Error {
    Error::Config { field, message }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_and_algo_validates() {
        for p in [
            Preset::AntMaze,
            Preset::Pusher,
            Preset::SafetyGym,
            Preset::SafetyGymSmall,
            Preset::Small,
            Preset::Tiny,
        ] {
            for a in Algo::ALL {
                let c = Config::preset(p, a, Task::antmaze(25.0));
                c.validate().unwrap_or_else(|e| panic!("{} {}: {e}", p.name(), a.name()));
            }
        }
    }

    #[test]
    fn out_of_range_fields_are_named() {
        let base = Config::preset(Preset::AntMaze, Algo::Ites, Task::antmaze(25.0));
        type Mutation = Box<dyn Fn(&mut Config)>;
        let cases: Vec<(&str, Mutation)> = vec![
            ("task.goal_in_obs", Box::new(|c| c.task.goal_in_obs[1] = 99)),
            ("controller.td3.gamma", Box::new(|c| c.controller.td3.gamma = 1.0)),
            ("manager.td3.tau", Box::new(|c| c.manager.td3.tau = f64::NAN)),
            ("world_model.elites", Box::new(|c| c.world_model.elites = 9)),
            ("controller.img_horizon", Box::new(|c| c.controller.img_horizon = 21)),
            ("cost_model.lr", Box::new(|c| c.cost_model.lr = -1.0)),
            ("task.action_scale", Box::new(|c| c.task.action_scale.pop().map(|_| ()).unwrap_or(()))),
            ("pid.alpha_p", Box::new(|c| c.pid.alpha_p = 1.5)),
            // A capacity too small is named as itself, not as the schedule that depends on it.
            ("world_model.capacity", Box::new(|c| c.world_model.capacity = 1)),
            ("world_model.schedule.samples", Box::new(|c| c.world_model.capacity = 100)),
        ];
        for (field, mutate) in cases {
            let mut c = base.clone();
            mutate(&mut c);
            match c.validate() {
                Err(Error::Config { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: expected a config error, got {other:?}"),
            }
        }
    }

    #[test]
    fn set_changes_one_field_or_nothing() {
        let base = Config::preset(Preset::Small, Algo::Ites, Task::antmaze(25.0));
        let mut c = base.clone();
        c.set("manager.td3.buffer_capacity", "300").unwrap();
        c.set("controller.td3.buffer_capacity", " 4000 ").unwrap();
        c.set("controller.beta_imagination", "0.25").unwrap();
        assert_eq!(c.manager.td3.buffer_capacity, 300);
        assert_eq!(c.controller.td3.buffer_capacity, 4000);
        assert_eq!(c.controller.beta_imagination, 0.25);
        let before = c.clone();
        // Out of range: the validation error names the field; unknown names and unparsable
        // values are errors too; none of them changes anything.
        match c.set("manager.td3.buffer_capacity", "0") {
            Err(Error::Config { field, .. }) => assert_eq!(field, "manager.td3.buffer_capacity"),
            other => panic!("expected a config error, got {other:?}"),
        }
        assert!(c.set("manager.td3.buffer_size", "10").is_err());
        assert!(c.set("controller.td3.buffer_capacity", "-3").is_err());
        assert!(c.set("controller.beta_imagination", "NaN").is_err());
        assert_eq!(format!("{c:?}"), format!("{before:?}"));
    }

    #[test]
    fn algo_names_round_trip() {
        for a in Algo::ALL {
            assert_eq!(Algo::parse(a.name()), Some(a));
        }
        assert_eq!(Algo::parse("nope"), None);
        assert!(Algo::Ites.switches().imagination && Algo::Ites.switches().manager_cost_critic);
        assert!(!Algo::Hrac.switches().cost_model);
        assert!(!Algo::Td3Lag.switches().hierarchical && Algo::Td3Lag.switches().controller_cost_critic);
    }
}
