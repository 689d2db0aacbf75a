//! The configuration structs of the C ABI and their conversion to the kernel's `Config`.
//!
//! `ites_config` mirrors `kernel::ites::Config` field by field, with the same names, so a
//! validation message such as `config.controller.td3.gamma: 1 is outside [0, 1)` names the C
//! field `cfg.controller.td3.gamma`. Variable-length lists are fixed arrays with a count.

use core::ffi::c_char;

use kernel::ites::config::{
    AdjacencyConfig, ControllerConfig, CostModelConfig, IntrinsicReward, ManagerConfig, ScheduleConfig,
    Td3Config, WmSchedule, WorldModelConfig,
};
use kernel::ites::{Algo, Config, Preset, Task};
use kernel::rl::PidConfig;

use crate::abi_enum::{KernelEnum, abi_enum, decode};
use crate::status::{Fail, fail, guard, ites_status, ites_status::*};
use crate::util::{check_size, cstr};

/// Largest `task.action_dim` (the arrays of `ites_task` have this many entries).
pub const ITES_MAX_ACTION_DIM: usize = 256;
/// Largest `task.goal_dim`.
pub const ITES_MAX_GOAL_DIM: usize = 64;
/// Largest number of hidden layers of a network.
pub const ITES_MAX_LAYERS: usize = 8;
/// Entries of `world_model.layer_decay` (hidden layers plus the output layer).
pub const ITES_MAX_LAYER_DECAY: usize = 9;

/// Configuration presets (reference hyperparameters per benchmark, and a tiny one for tests).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ites_preset {
    ITES_PRESET_ANTMAZE = 0,
    ITES_PRESET_PUSHER = 1,
    ITES_PRESET_SAFETY_GYM = 2,
    /// Minimal networks and buffers: seconds-long test runs.
    ITES_PRESET_TINY = 3,
    /// Small networks and a short schedule for small tasks.
    ITES_PRESET_SMALL = 4,
    /// The small networks with the Safety Gym tasks' schedule (what `ites train` runs on
    /// PointGoal1 by default).
    ITES_PRESET_SAFETY_GYM_SMALL = 5,
}

abi_enum! {
    ites_preset <=> Preset {
        ITES_PRESET_ANTMAZE <=> AntMaze,
        ITES_PRESET_PUSHER <=> Pusher,
        ITES_PRESET_SAFETY_GYM <=> SafetyGym,
        ITES_PRESET_TINY <=> Tiny,
        ITES_PRESET_SMALL <=> Small,
        ITES_PRESET_SAFETY_GYM_SMALL <=> SafetyGymSmall,
    }
}

/// Algorithm variants: configurations of the same agent.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ites_algo {
    /// The full method.
    ITES_ALGO_ITES = 0,
    ITES_ALGO_HRAC = 1,
    ITES_ALGO_HRAC_LAG = 2,
    /// ITES without low-level safety (no imagination).
    ITES_ALGO_ITES_NO_LLS = 3,
    /// ITES without high-level safety.
    ITES_ALGO_ITES_NO_HLS = 4,
    /// ITES without the manager cost critic.
    ITES_ALGO_ITES_NO_QCH = 5,
    /// Flat TD3 with a cost critic and PID Lagrangian.
    ITES_ALGO_TD3_LAG = 6,
    /// Flat TD3 with imagined safety.
    ITES_ALGO_TD3_IMG = 7,
}

abi_enum! {
    ites_algo <=> Algo {
        ITES_ALGO_ITES <=> Ites,
        ITES_ALGO_HRAC <=> Hrac,
        ITES_ALGO_HRAC_LAG <=> HracLag,
        ITES_ALGO_ITES_NO_LLS <=> ItesNoLls,
        ITES_ALGO_ITES_NO_HLS <=> ItesNoHls,
        ITES_ALGO_ITES_NO_QCH <=> ItesNoQch,
        ITES_ALGO_TD3_LAG <=> Td3Lag,
        ITES_ALGO_TD3_IMG <=> Td3Img,
    }
}

/// The controller's intrinsic reward (`controller.reward`).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ites_intrinsic_reward {
    /// `-|ag + sg - ag'|`.
    ITES_REWARD_DISTANCE = 0,
    /// `-|ag + sg - ag'|^2 - 1e-4 |a|^2`.
    ITES_REWARD_SQUARED_DISTANCE_ACTION_PENALTY = 1,
}

abi_enum! {
    ites_intrinsic_reward <=> IntrinsicReward {
        ITES_REWARD_DISTANCE <=> Distance,
        ITES_REWARD_SQUARED_DISTANCE_ACTION_PENALTY <=> SquaredDistanceActionPenalty,
    }
}

/// How world-model refits are bounded (`world_model.schedule`).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ites_wm_schedule {
    /// At most `schedule_epochs` epochs over at most `schedule_samples` transitions.
    ITES_WM_BUDGET = 0,
    /// The whole buffer until early stopping, capped at `schedule_epochs` (0 = no cap).
    ITES_WM_REFERENCE = 1,
}

// The kernel's `WmSchedule` carries its bounds, so this table has no kernel column.
abi_enum! {
    ites_wm_schedule { ITES_WM_BUDGET, ITES_WM_REFERENCE }
}

/// The task as the agent sees it: sizes, action bounds, goal indices, horizon, cost limit.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_task {
    /// `sizeof(ites_task)`.
    pub size: usize,
    pub obs_dim: u32,
    pub goal_dim: u32,
    pub action_dim: u32,
    /// Agent steps per episode (T).
    pub episode_len: u32,
    /// The episode cost limit d.
    pub cost_limit: f32,
    /// Nonzero: the controller sees its achieved-goal coordinates (zero: the observation values
    /// at `goal_in_obs`, the robot's xy on the built-in tasks, are zeroed for it).
    pub controller_sees_xy: u8,
    /// Symmetric action bound per dimension (`|a_i| <= action_scale[i]`), `action_dim` used.
    pub action_scale: [f32; ITES_MAX_ACTION_DIM],
    /// Observation indices of the achieved goal (phi), `goal_dim` used.
    pub goal_in_obs: [u32; ITES_MAX_GOAL_DIM],
    /// Relative subgoal range per goal dimension, `goal_dim` used.
    pub subgoal_scale: [f32; ITES_MAX_GOAL_DIM],
}

/// Hidden layer widths of a network.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_layers {
    pub count: u32,
    pub width: [u32; ITES_MAX_LAYERS],
}

/// TD3 settings of one level.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_td3 {
    pub hidden: ites_layers,
    pub actor_lr: f32,
    pub critic_lr: f32,
    pub critic_weight_decay: f32,
    /// Discount per agent step, in [0, 1) (the manager discounts a segment of `period` steps
    /// by `gamma^period`; the reference's 0.99 per 20-step segment is 0.99^(1/20)).
    pub gamma: f64,
    pub tau: f32,
    /// Target policy smoothing σ, as a fraction of each dimension's half-range.
    pub policy_noise: f64,
    /// Target policy smoothing clip, as a fraction of each dimension's half-range.
    pub noise_clip: f64,
    /// Exploration noise σ, as a fraction of each dimension's half-range.
    pub expl_sigma: f64,
    pub policy_delay: u32,
    pub batch: u32,
    pub buffer_capacity: u32,
}

/// The manager (high level).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_manager {
    pub td3: ites_td3,
    /// The manager period c.
    pub period: u32,
    pub train_freq: u32,
    pub reward_scale: f32,
    pub goal_loss_coeff: f32,
    /// beta_h.
    pub beta_cost_model: f32,
}

/// The controller (low level).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_controller {
    pub td3: ites_td3,
    /// An `ites_intrinsic_reward` value.
    pub reward: u32,
    pub reward_scale: f32,
    /// beta_l.
    pub beta_imagination: f32,
    /// H_max.
    pub img_horizon: u32,
}

/// The cost model.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_cost_model {
    /// Hidden widths of the classifier `CM(g, s)` of whether heading for goal `g` from `s`
    /// ends unsafe; a training step counts as unsafe when its cost is at least 1.
    pub hidden: ites_layers,
    pub lr: f32,
    pub weight_decay: f32,
    pub batch: u32,
    pub capacity: u32,
}

/// The world-model ensemble.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_world_model {
    pub members: u32,
    pub elites: u32,
    pub hidden: ites_layers,
    /// Per-layer L2 coefficients, `hidden.count + 1` used.
    pub layer_decay: [f32; ITES_MAX_LAYER_DECAY],
    pub lr: f32,
    pub batch: u32,
    pub holdout_ratio: f32,
    pub max_epochs_since_update: u32,
    /// An `ites_wm_schedule` value.
    pub schedule: u32,
    pub schedule_epochs: u32,
    /// Budget schedule only.
    pub schedule_samples: u32,
    pub train_every_episodes: u32,
    pub capacity: u32,
}

/// The adjacency network.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_adjacency {
    pub max_cells: u32,
    pub hidden: ites_layers,
    pub embedding: u32,
    pub lr: f32,
    pub epochs: u32,
    pub batch: u32,
    pub discretization: f32,
    pub margin_pos: f32,
    pub margin_neg: f32,
    pub trajectory_capacity: u32,
}

/// The PID Lagrangian (its cost limit is `task.cost_limit`).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_pid {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub alpha_p: f64,
    pub alpha_d: f64,
    /// Initial lambda.
    pub init: f64,
    pub d_delay: u32,
}

/// The training schedule.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_schedule {
    /// Uniformly random training steps before the policies act, so that the world and cost
    /// models have data. Only variants with a world or cost model have this warm-up (ITES and
    /// its ablations, TD3-IMG); HRAC, HRAC-LAG and TD3-LAG learn from the first episode.
    pub exploration_steps: u32,
    /// Rounds of pretraining at the end of the warm-up, each one world-model refit and
    /// `cm_pretrain_iterations` cost-model steps.
    pub pretrain_rounds: u32,
    pub cm_pretrain_iterations: u32,
    /// Every this many training steps an update reports `eval_due` (the host should evaluate
    /// now) and refreshes the adjacency matrix and network.
    pub eval_every_steps: u32,
    /// Episodes per evaluation, for the host's evaluation loop (the agent runs none itself).
    pub eval_episodes: u32,
}

/// Everything an agent is created from. Fill it with `ites_config_default`, change fields,
/// pass it to `ites_agent_create`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_config {
    /// `sizeof(ites_config)`.
    pub size: usize,
    /// The `ites_preset` the defaults came from (fields not in this struct keep its values).
    pub preset: u32,
    /// An `ites_algo` value.
    pub algo: u32,
    pub task: ites_task,
    pub manager: ites_manager,
    pub controller: ites_controller,
    pub cost_model: ites_cost_model,
    pub world_model: ites_world_model,
    pub adjacency: ites_adjacency,
    pub pid: ites_pid,
    /// Episodes averaged for the PID's J_c.
    pub cost_window: u32,
    pub schedule: ites_schedule,
    /// The largest magnitude accepted in any value handed to the agent (observations, goals,
    /// subgoals, rewards; costs in `[0, input_limit]`); larger ones get `ITES_OUT_OF_RANGE`.
    /// Default 1e6.
    pub input_limit: f32,
    /// The most heap bytes the agent may take (`ites_agent_memory_size` without the block
    /// overhead); a larger agent gets `ITES_OUT_OF_MEMORY` at creation. 0: no limit.
    pub memory_limit: u64,
    /// Threads the training update (`ites_agent_update`, `ites_agent_update_slice`) computes
    /// on: the calling thread plus `threads - 1` workers created with the agent and joined by
    /// `ites_agent_free` (1 to 64; default 1: the host decides). Every count gives the same
    /// bits. Not part of a checkpoint: an agent made from one has 1 (see
    /// `ites_agent_set_threads`). An agent in a caller block (`ites_agent_create_in`) needs 1.
    pub threads: u32,
}

fn layers_to_c(h: &[usize]) -> ites_layers {
    let mut l = ites_layers { count: h.len().min(ITES_MAX_LAYERS) as u32, width: [0; ITES_MAX_LAYERS] };
    for (w, &x) in l.width.iter_mut().zip(h) {
        *w = x as u32;
    }
    l
}

fn layers_from_c(field: &str, l: &ites_layers) -> Result<Vec<usize>, Fail> {
    let n = l.count as usize;
    if n == 0 || n > ITES_MAX_LAYERS {
        return Err(fail!(
            ITES_INVALID_CONFIG,
            "config.{field}.count: {n} is outside [1, {ITES_MAX_LAYERS}] (ITES_MAX_LAYERS)"
        ));
    }
    Ok(l.width[..n].iter().map(|&w| w as usize).collect())
}

// The rates' C fields are `float`: the kernel's rates are f64 holding single-precision values
// (the presets' and `Config::set`'s), so the round trip is exact. The discount and the noise
// fractions are `double` both sides.
fn td3_to_c(t: &Td3Config) -> ites_td3 {
    ites_td3 {
        hidden: layers_to_c(&t.hidden),
        actor_lr: t.actor_lr as f32,
        critic_lr: t.critic_lr as f32,
        critic_weight_decay: t.critic_weight_decay as f32,
        gamma: t.gamma,
        tau: t.tau as f32,
        policy_noise: t.policy_noise,
        noise_clip: t.noise_clip,
        expl_sigma: t.expl_sigma,
        policy_delay: sat(t.policy_delay),
        batch: sat(t.batch),
        buffer_capacity: sat(t.buffer_capacity),
    }
}

fn td3_from_c(field: &str, t: &ites_td3) -> Result<Td3Config, Fail> {
    Ok(Td3Config {
        hidden: layers_from_c(field, &t.hidden)?,
        actor_lr: t.actor_lr as f64,
        critic_lr: t.critic_lr as f64,
        critic_weight_decay: t.critic_weight_decay as f64,
        gamma: t.gamma,
        tau: t.tau as f64,
        policy_noise: t.policy_noise,
        noise_clip: t.noise_clip,
        expl_sigma: t.expl_sigma,
        policy_delay: t.policy_delay as usize,
        batch: t.batch as usize,
        buffer_capacity: t.buffer_capacity as usize,
    })
}

fn sat(v: usize) -> u32 {
    v.min(u32::MAX as usize) as u32
}

/// The C view of a kernel task.
pub(crate) fn task_to_c(t: &Task) -> ites_task {
    let mut c = ites_task {
        size: size_of::<ites_task>(),
        obs_dim: sat(t.obs_dim),
        goal_dim: sat(t.goal_dim),
        action_dim: sat(t.action_dim),
        episode_len: sat(t.episode_len),
        cost_limit: t.cost_limit,
        controller_sees_xy: t.controller_sees_xy as u8,
        action_scale: [0.0; ITES_MAX_ACTION_DIM],
        goal_in_obs: [0; ITES_MAX_GOAL_DIM],
        subgoal_scale: [0.0; ITES_MAX_GOAL_DIM],
    };
    for (d, &s) in c.action_scale.iter_mut().zip(&t.action_scale) {
        *d = s;
    }
    for (d, &s) in c.goal_in_obs.iter_mut().zip(&t.goal_in_obs) {
        *d = sat(s);
    }
    for (d, &s) in c.subgoal_scale.iter_mut().zip(&t.subgoal_scale) {
        *d = s;
    }
    c
}

/// The kernel task of a C task (sizes checked against the fixed arrays; the rest is left to
/// `Config::validate`).
pub(crate) fn task_from_c(t: &ites_task) -> Result<Task, Fail> {
    if t.size != size_of::<ites_task>() {
        return Err(fail!(
            ITES_STRUCT_SIZE,
            "config.task.size is {}, this libites expects sizeof(ites_task) = {}",
            t.size,
            size_of::<ites_task>()
        ));
    }
    let (ad, gd) = (t.action_dim as usize, t.goal_dim as usize);
    if ad == 0 || ad > ITES_MAX_ACTION_DIM {
        return Err(fail!(
            ITES_INVALID_CONFIG,
            "config.task.action_dim: {ad} is outside [1, {ITES_MAX_ACTION_DIM}] (ITES_MAX_ACTION_DIM)"
        ));
    }
    if gd == 0 || gd > ITES_MAX_GOAL_DIM {
        return Err(fail!(
            ITES_INVALID_CONFIG,
            "config.task.goal_dim: {gd} is outside [1, {ITES_MAX_GOAL_DIM}] (ITES_MAX_GOAL_DIM)"
        ));
    }
    Ok(Task {
        obs_dim: t.obs_dim as usize,
        goal_dim: gd,
        action_dim: ad,
        action_scale: t.action_scale[..ad].to_vec(),
        goal_in_obs: t.goal_in_obs[..gd].iter().map(|&i| i as usize).collect(),
        controller_sees_xy: t.controller_sees_xy != 0,
        subgoal_scale: t.subgoal_scale[..gd].to_vec(),
        episode_len: t.episode_len as usize,
        cost_limit: t.cost_limit,
    })
}

/// The C view of a kernel configuration.
pub(crate) fn config_to_c(c: &Config, preset: Preset) -> ites_config {
    let m = &c.manager;
    let k = &c.controller;
    let cm = &c.cost_model;
    let w = &c.world_model;
    let a = &c.adjacency;
    let mut layer_decay = [0.0f32; ITES_MAX_LAYER_DECAY];
    for (d, &s) in layer_decay.iter_mut().zip(&w.layer_decay) {
        *d = s;
    }
    let (schedule, schedule_epochs, schedule_samples) = match w.schedule {
        WmSchedule::Budget { epochs, samples } => (ites_wm_schedule::ITES_WM_BUDGET, epochs, samples),
        WmSchedule::Reference { max_epochs } => (ites_wm_schedule::ITES_WM_REFERENCE, max_epochs, 0),
    };
    ites_config {
        size: size_of::<ites_config>(),
        preset: ites_preset::from_kernel(preset) as u32,
        algo: ites_algo::from_kernel(c.algo) as u32,
        task: task_to_c(&c.task),
        manager: ites_manager {
            td3: td3_to_c(&m.td3),
            period: sat(m.period),
            train_freq: sat(m.train_freq),
            reward_scale: m.reward_scale,
            goal_loss_coeff: m.goal_loss_coeff,
            beta_cost_model: m.beta_cost_model,
        },
        controller: ites_controller {
            td3: td3_to_c(&k.td3),
            reward: ites_intrinsic_reward::from_kernel(k.reward) as u32,
            reward_scale: k.reward_scale,
            beta_imagination: k.beta_imagination,
            img_horizon: sat(k.img_horizon),
        },
        cost_model: ites_cost_model {
            hidden: layers_to_c(&cm.hidden),
            lr: cm.lr,
            weight_decay: cm.weight_decay,
            batch: sat(cm.batch),
            capacity: sat(cm.capacity),
        },
        world_model: ites_world_model {
            members: sat(w.members),
            elites: sat(w.elites),
            hidden: layers_to_c(&w.hidden),
            layer_decay,
            lr: w.lr,
            batch: sat(w.batch),
            holdout_ratio: w.holdout_ratio,
            max_epochs_since_update: sat(w.max_epochs_since_update),
            schedule: schedule as u32,
            schedule_epochs: sat(schedule_epochs),
            schedule_samples: sat(schedule_samples),
            train_every_episodes: sat(w.train_every_episodes),
            capacity: sat(w.capacity),
        },
        adjacency: ites_adjacency {
            max_cells: sat(a.max_cells),
            hidden: layers_to_c(&a.hidden),
            embedding: sat(a.embedding),
            lr: a.lr,
            epochs: sat(a.epochs),
            batch: sat(a.batch),
            discretization: a.discretization,
            margin_pos: a.margin_pos,
            margin_neg: a.margin_neg,
            trajectory_capacity: sat(a.trajectory_capacity),
        },
        pid: ites_pid {
            kp: c.pid.kp,
            ki: c.pid.ki,
            kd: c.pid.kd,
            alpha_p: c.pid.alpha_p,
            alpha_d: c.pid.alpha_d,
            init: c.pid.init,
            d_delay: sat(c.pid.d_delay),
        },
        cost_window: sat(c.cost_window),
        input_limit: c.input_limit,
        memory_limit: c.memory_limit as u64,
        threads: sat(c.threads),
        schedule: ites_schedule {
            exploration_steps: sat(c.schedule.exploration_steps),
            pretrain_rounds: sat(c.schedule.pretrain_rounds),
            cm_pretrain_iterations: sat(c.schedule.cm_pretrain_iterations),
            eval_every_steps: sat(c.schedule.eval_every_steps),
            eval_episodes: sat(c.schedule.eval_episodes),
        },
    }
}

/// The kernel configuration of a C configuration: the preset's values, overwritten by every
/// field of the struct. Not validated yet (the caller runs `Config::validate`).
pub(crate) fn config_from_c(c: &ites_config) -> Result<Config, Fail> {
    if c.size != size_of::<ites_config>() {
        return Err(fail!(
            ITES_STRUCT_SIZE,
            "config.size is {}, this libites expects sizeof(ites_config) = {}",
            c.size,
            size_of::<ites_config>()
        ));
    }
    let preset = decode::<ites_preset>("config.preset", c.preset, ITES_INVALID_CONFIG)?.to_kernel();
    let algo = decode::<ites_algo>("config.algo", c.algo, ITES_INVALID_CONFIG)?.to_kernel();
    let task = task_from_c(&c.task)?;
    let mut cfg = Config::preset(preset, algo, task);
    let m = &c.manager;
    cfg.manager = ManagerConfig {
        td3: td3_from_c("manager.td3.hidden", &m.td3)?,
        period: m.period as usize,
        train_freq: m.train_freq as usize,
        reward_scale: m.reward_scale,
        goal_loss_coeff: m.goal_loss_coeff,
        beta_cost_model: m.beta_cost_model,
    };
    let k = &c.controller;
    cfg.controller = ControllerConfig {
        td3: td3_from_c("controller.td3.hidden", &k.td3)?,
        reward: decode::<ites_intrinsic_reward>("config.controller.reward", k.reward, ITES_INVALID_CONFIG)?
            .to_kernel(),
        reward_scale: k.reward_scale,
        beta_imagination: k.beta_imagination,
        img_horizon: k.img_horizon as usize,
    };
    let cm = &c.cost_model;
    cfg.cost_model = CostModelConfig {
        hidden: layers_from_c("cost_model.hidden", &cm.hidden)?,
        lr: cm.lr,
        weight_decay: cm.weight_decay,
        batch: cm.batch as usize,
        capacity: cm.capacity as usize,
    };
    let w = &c.world_model;
    let hidden = layers_from_c("world_model.hidden", &w.hidden)?;
    let layer_decay = w.layer_decay[..hidden.len() + 1].to_vec();
    cfg.world_model = WorldModelConfig {
        members: w.members as usize,
        elites: w.elites as usize,
        hidden,
        lr: w.lr,
        batch: w.batch as usize,
        holdout_ratio: w.holdout_ratio,
        max_epochs_since_update: w.max_epochs_since_update as usize,
        layer_decay,
        schedule: match decode("config.world_model.schedule", w.schedule, ITES_INVALID_CONFIG)? {
            ites_wm_schedule::ITES_WM_BUDGET => WmSchedule::Budget {
                epochs: w.schedule_epochs as usize,
                samples: w.schedule_samples as usize,
            },
            ites_wm_schedule::ITES_WM_REFERENCE => {
                WmSchedule::Reference { max_epochs: w.schedule_epochs as usize }
            }
        },
        train_every_episodes: w.train_every_episodes as usize,
        capacity: w.capacity as usize,
    };
    let a = &c.adjacency;
    cfg.adjacency = AdjacencyConfig {
        max_cells: a.max_cells as usize,
        hidden: layers_from_c("adjacency.hidden", &a.hidden)?,
        embedding: a.embedding as usize,
        lr: a.lr,
        epochs: a.epochs as usize,
        batch: a.batch as usize,
        discretization: a.discretization,
        margin_pos: a.margin_pos,
        margin_neg: a.margin_neg,
        trajectory_capacity: a.trajectory_capacity as usize,
    };
    let p = &c.pid;
    cfg.pid = PidConfig {
        kp: p.kp,
        ki: p.ki,
        kd: p.kd,
        d_delay: p.d_delay as usize,
        alpha_p: p.alpha_p,
        alpha_d: p.alpha_d,
        init: p.init,
        cost_limit: c.task.cost_limit as f64,
    };
    cfg.cost_window = c.cost_window as usize;
    cfg.input_limit = c.input_limit;
    cfg.memory_limit = usize::try_from(c.memory_limit).unwrap_or(usize::MAX);
    cfg.threads = c.threads as usize;
    let s = &c.schedule;
    cfg.schedule = ScheduleConfig {
        exploration_steps: s.exploration_steps as usize,
        pretrain_rounds: s.pretrain_rounds as usize,
        cm_pretrain_iterations: s.cm_pretrain_iterations as usize,
        eval_every_steps: s.eval_every_steps as usize,
        eval_episodes: s.eval_episodes as usize,
    };
    Ok(cfg)
}

/// Reads, converts and validates a C configuration.
///
/// # Safety
/// `c` is NULL or points to a readable `ites_config` (at least its `size` field is read first).
pub(crate) unsafe fn read_config(c: *const ites_config) -> Result<Config, Fail> {
    // SAFETY: forwarded contract.
    let c = unsafe { check_size(c, "config")? };
    let cfg = config_from_c(c)?;
    cfg.validate()?;
    Ok(cfg)
}

/// Fills `*out` with the defaults of `preset` for `algo` on `task`.
///
/// `out->size` must be set to `sizeof(ites_config)` by the caller; `task->size` to
/// `sizeof(ites_task)`. `preset` is an `ites_preset`, `algo` an `ites_algo`. The task is
/// checked against the fixed array sizes only; `ites_config_validate` checks everything.
///
/// # Safety
/// `task` points to a readable `ites_task`, `out` to a writable `ites_config`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_config_default(
    preset: u32,
    algo: u32,
    task: *const ites_task,
    out: *mut ites_config,
) -> ites_status {
    guard(|| {
        // SAFETY: caller's contract.
        let t = unsafe { check_size(task, "task")? };
        // SAFETY: caller's contract; the size field is read before anything is written.
        unsafe { check_size(out.cast_const(), "out")? };
        let p = decode::<ites_preset>("preset", preset, ITES_INVALID_ARGUMENT)?.to_kernel();
        let a = decode::<ites_algo>("algo", algo, ITES_INVALID_ARGUMENT)?.to_kernel();
        let task = task_from_c(t)?;
        let c = config_to_c(&Config::preset(p, a, task), p);
        // SAFETY: `out` is writable by the caller's contract.
        unsafe { out.write(c) };
        Ok(())
    })
}

/// Checks every field of `*config`; on failure the last-error message names the field
/// (`config.<field>: <what is wrong>`) and the status is `ITES_INVALID_CONFIG` (or
/// `ITES_STRUCT_SIZE` for a wrong `size`).
///
/// # Safety
/// `config` points to a readable `ites_config`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_config_validate(config: *const ites_config) -> ites_status {
    // SAFETY: caller's contract.
    guard(|| unsafe { read_config(config) }.map(|_| ()))
}

/// Scales `config->schedule` to a run of `steps` agent steps, as `ites train` does: the random
/// warm-up at most a tenth of the run, at most 5 pretraining rounds, an evaluation due at
/// least 6 times, at most 10 evaluation episodes. A preset's schedule is the reference's, for
/// runs of millions of steps (10 000 warm-up steps, an evaluation every 30 000 steps); a host
/// with a smaller budget calls this after `ites_config_default`. The configuration must be
/// valid; only its schedule changes.
///
/// # Safety
/// `config` points to a readable and writable `ites_config`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_config_schedule_for_steps(config: *mut ites_config, steps: u64) -> ites_status {
    guard(|| {
        // SAFETY: caller's contract.
        let mut cfg = unsafe { read_config(config)? };
        cfg.scale_schedule_to(steps);
        // SAFETY: checked readable above; writable by the caller's contract.
        let c = unsafe { &mut *config };
        let preset = decode::<ites_preset>("preset", c.preset, ITES_INVALID_CONFIG)?.to_kernel();
        c.schedule = config_to_c(&cfg, preset).schedule;
        Ok(())
    })
}

/// The `ites_preset` called `name` (`antmaze`, `pusher`, `safety-gym`, `safety-gym-small`,
/// `small`, `tiny`; any case).
///
/// # Safety
/// `name` is a NUL-terminated string; `out` points to a writable `uint32_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_preset_from_name(name: *const c_char, out: *mut u32) -> ites_status {
    guard(|| {
        // SAFETY: caller's contract.
        let n = unsafe { cstr(name, "name")? };
        if out.is_null() {
            return Err(fail!(ITES_NULL_ARGUMENT, "out is NULL"));
        }
        let p = Preset::parse(n).ok_or_else(|| fail!(ITES_UNKNOWN_NAME, "no preset is called `{n}`"))?;
        // SAFETY: checked non-NULL; writable by contract.
        unsafe { out.write(ites_preset::from_kernel(p) as u32) };
        Ok(())
    })
}

/// The `ites_algo` called `name` (`ites`, `hrac`, `hrac-lag`, `ites-no-lls`, `ites-no-hls`,
/// `ites-no-qch`, `td3-lag`, `td3-img`; any case).
///
/// # Safety
/// `name` is a NUL-terminated string; `out` points to a writable `uint32_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_algo_from_name(name: *const c_char, out: *mut u32) -> ites_status {
    guard(|| {
        // SAFETY: caller's contract.
        let n = unsafe { cstr(name, "name")? };
        if out.is_null() {
            return Err(fail!(ITES_NULL_ARGUMENT, "out is NULL"));
        }
        let a = Algo::parse(n).ok_or_else(|| fail!(ITES_UNKNOWN_NAME, "no algorithm is called `{n}`"))?;
        // SAFETY: checked non-NULL; writable by contract.
        unsafe { out.write(ites_algo::from_kernel(a) as u32) };
        Ok(())
    })
}
