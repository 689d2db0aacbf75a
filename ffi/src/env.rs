//! The built-in environments: create by name, spec, reset, step, observation getters, free.
//!
//! A C program can train end to end with them and no physics of its own. Unlike the agent,
//! environments allocate while they run (rapier's pipeline, and a world rebuilt per reset for
//! Safety Gym); see the kernel's `sim` documentation.

use core::cell::Cell;
use core::ffi::c_char;

use kernel::math::Rng;
use kernel::sim::{Env, EnvSpec, ResetMode, registry};

use crate::abi_enum::decode;
use crate::agent::ites_mode;
use crate::config::{ITES_MAX_ACTION_DIM, ITES_MAX_GOAL_DIM, ites_task, task_to_c};
use crate::status::{Fail, Handle, fail, guard, ites_status, ites_status::*, with_handle, with_handle_ref};
use crate::util::{check_size_mut, copy_out, cstr, floats, write_out};

/// A built-in environment. Opaque; created by `ites_env_create`, freed by `ites_env_free`.
/// One thread at a time per environment.
pub struct ites_env {
    env: Box<dyn Env>,
    train_rng: Rng,
    eval_rng: Rng,
    poisoned: Cell<bool>,
}

impl Handle for ites_env {
    const WHAT: &'static str = "env";
    fn poisoned(&self) -> &Cell<bool> {
        &self.poisoned
    }
}

/// Longest environment name, including the NUL.
pub const ITES_ENV_NAME_MAX: usize = 32;

/// What an environment is.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_env_spec {
    /// `sizeof(ites_env_spec)`, set by the caller.
    pub size: usize,
    /// Registry name, NUL-terminated.
    pub name: [c_char; ITES_ENV_NAME_MAX],
    pub obs_dim: u32,
    pub goal_dim: u32,
    pub action_dim: u32,
    /// Agent steps per episode (time limit).
    pub max_episode_steps: u32,
    /// The paper's episode cost limit d.
    pub cost_limit: f32,
    /// Entries used in `goal_in_obs` (0 when the observation holds no achieved goal).
    pub goal_in_obs_len: u32,
    /// Fixed evaluation tasks (0: evaluation uses the training distribution).
    pub eval_tasks: u32,
    pub controller_sees_xy: bool,
    pub action_low: [f32; ITES_MAX_ACTION_DIM],
    pub action_high: [f32; ITES_MAX_ACTION_DIM],
    pub goal_in_obs: [u32; ITES_MAX_GOAL_DIM],
    pub subgoal_scale: [f32; ITES_MAX_GOAL_DIM],
}

/// The outcome of one `ites_env_step`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_env_step_result {
    /// `sizeof(ites_env_step_result)`, set by the caller.
    pub size: usize,
    pub reward: f32,
    /// Safety cost of this agent step.
    pub cost: f32,
    /// The task ended the episode.
    pub terminated: bool,
    /// The time limit ended the episode.
    pub truncated: bool,
    /// A goal was met during this step.
    pub goal_met: bool,
    /// The benchmark's success test holds after this step.
    pub success: bool,
    /// The action was outside the bounds and was clipped.
    pub action_clipped: bool,
}

/// The agent's task for an environment spec (action bounds made symmetric).
pub(crate) fn task_of_spec(s: &EnvSpec) -> kernel::ites::Task {
    kernel::ites::Task {
        obs_dim: s.obs_dim,
        goal_dim: s.goal_dim,
        action_dim: s.action_dim,
        action_scale: s.action_low.iter().zip(&s.action_high).map(|(l, h)| h.abs().max(l.abs())).collect(),
        goal_in_obs: s.goal_in_obs.clone(),
        controller_sees_xy: s.controller_sees_xy,
        subgoal_scale: s.subgoal_scale.clone(),
        episode_len: s.max_episode_steps,
        cost_limit: s.cost_limit,
    }
}

/// Number of built-in environments.
#[unsafe(no_mangle)]
pub extern "C" fn ites_env_count() -> usize {
    registry::names().len()
}

/// Copies the name of built-in environment `index` (< `ites_env_count()`) into `buf`, with the
/// convention of `ites_last_error`: `*written` gets the name's full length; `len == 0` only
/// asks it (`buf` may be NULL then); a buffer too small gets a NUL-terminated prefix and
/// `ITES_BUFFER_TOO_SMALL`. `ITES_ENV_NAME_MAX` bytes always suffice.
///
/// # Safety
/// `buf` names `len` writable bytes (or is NULL with `len == 0`); `written` points to a
/// writable `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_env_name(
    index: usize,
    buf: *mut c_char,
    len: usize,
    written: *mut usize,
) -> ites_status {
    guard(|| {
        let names = registry::names();
        let name = names
            .get(index)
            .ok_or_else(|| fail!(ITES_INVALID_ARGUMENT, "index {index} is outside [0, {})", names.len()))?;
        if written.is_null() || (buf.is_null() && len > 0) {
            return Err(fail!(ITES_NULL_ARGUMENT, "buf or written is NULL"));
        }
        // SAFETY: checked for NULL above; the lengths are the caller's contract.
        match unsafe { crate::util::copy_text(name.as_bytes(), buf, len, written) } {
            crate::util::TextCopy::Whole => Ok(()),
            crate::util::TextCopy::Truncated => {
                Err(fail!(ITES_BUFFER_TOO_SMALL, "`{name}` needs {} bytes", name.len() + 1))
            }
        }
    })
}

/// Creates the built-in environment called `name` (e.g. `PointGoal1`). Its resets draw from
/// streams of `seed`: training resets from one, evaluation resets from another, so a run is a
/// function of the seed and the actions. On failure `*out` is unchanged
/// (`ITES_UNKNOWN_NAME` for an unknown name).
///
/// # Safety
/// `name` is a NUL-terminated string; `out` points to a writable `ites_env*`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_env_create(
    name: *const c_char,
    seed: u64,
    out: *mut *mut ites_env,
) -> ites_status {
    guard(|| {
        // SAFETY: caller's contract.
        let n = unsafe { cstr(name, "name")? };
        if out.is_null() {
            return Err(fail!(ITES_NULL_ARGUMENT, "out is NULL"));
        }
        let env = registry::make(n)?;
        let h = Box::new(ites_env {
            env,
            train_rng: Rng::stream(seed, "train.reset"),
            eval_rng: Rng::stream(seed, "eval.reset"),
            poisoned: Cell::new(false),
        });
        // SAFETY: checked non-NULL; writable by contract.
        unsafe { write_out(out, Box::into_raw(h), "out") }
    })
}

/// Frees an environment (NULL is allowed and does nothing).
///
/// # Safety
/// `env` is NULL or a live environment handle, not used again afterwards.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_env_free(env: *mut ites_env) {
    if env.is_null() {
        return;
    }
    // SAFETY: a live handle from `Box::into_raw` by the caller's contract.
    let _ = crate::status::catch(|| drop(unsafe { Box::from_raw(env) }));
}

/// Writes the environment's spec into `*out` (`out->size` set by the caller).
///
/// # Safety
/// `env` is a live environment handle; `out` points to a writable `ites_env_spec`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_env_get_spec(env: *const ites_env, out: *mut ites_env_spec) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle_ref(env, |h| {
            let out = check_size_mut(out, "out")?;
            let s = h.env.spec();
            let mut c = ites_env_spec {
                size: size_of::<ites_env_spec>(),
                name: [0; ITES_ENV_NAME_MAX],
                obs_dim: s.obs_dim as u32,
                goal_dim: s.goal_dim as u32,
                action_dim: s.action_dim as u32,
                max_episode_steps: s.max_episode_steps as u32,
                cost_limit: s.cost_limit,
                goal_in_obs_len: s.goal_in_obs.len() as u32,
                eval_tasks: h.env.eval_tasks() as u32,
                controller_sees_xy: s.controller_sees_xy,
                action_low: [0.0; ITES_MAX_ACTION_DIM],
                action_high: [0.0; ITES_MAX_ACTION_DIM],
                goal_in_obs: [0; ITES_MAX_GOAL_DIM],
                subgoal_scale: [0.0; ITES_MAX_GOAL_DIM],
            };
            for (d, &b) in c.name.iter_mut().zip(s.name.as_bytes().iter().take(ITES_ENV_NAME_MAX - 1)) {
                *d = b as c_char;
            }
            for (d, &v) in c.action_low.iter_mut().zip(&s.action_low) {
                *d = v;
            }
            for (d, &v) in c.action_high.iter_mut().zip(&s.action_high) {
                *d = v;
            }
            for (d, &v) in c.goal_in_obs.iter_mut().zip(&s.goal_in_obs) {
                *d = v as u32;
            }
            for (d, &v) in c.subgoal_scale.iter_mut().zip(&s.subgoal_scale) {
                *d = v;
            }
            *out = c;
            Ok(())
        })
    }
}

/// Writes the agent's task for this environment into `*out` (`out->size` set by the
/// caller): dimensions, symmetric action bounds, goal indices, subgoal scale, episode length
/// and cost limit, ready for `ites_config_default`.
///
/// # Safety
/// `env` is a live environment handle; `out` points to a writable `ites_task`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_env_get_task(env: *const ites_env, out: *mut ites_task) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle_ref(env, |h| {
            let out = check_size_mut(out, "out")?;
            *out = task_to_c(&task_of_spec(h.env.spec()));
            Ok(())
        })
    }
}

/// Optional out-buffer: NULL skips it; otherwise its length must match.
///
/// # Safety
/// `p` is NULL or names `len` writable floats.
unsafe fn optional_out(p: *mut f32, len: usize, src: &[f32], what: &str) -> Result<(), Fail> {
    if p.is_null() {
        return Ok(());
    }
    // SAFETY: forwarded contract.
    unsafe { copy_out(p, len, src, what) }
}

/// Everything [`optional_out`] will check of an out-buffer (its length and its alignment),
/// checked before the environment moves: a call refused for its buffers leaves the
/// environment as it was.
fn check_optional_len(p: *const f32, len: usize, want: usize, what: &str) -> Result<(), Fail> {
    if p.is_null() {
        return Ok(());
    }
    if len != want {
        return Err(fail!(ITES_WRONG_LENGTH, "{what} has length {len}, expected {want}"));
    }
    if !p.is_aligned() {
        return Err(fail!(ITES_INVALID_ARGUMENT, "{what} is not aligned for float"));
    }
    Ok(())
}

/// Copies the observation, achieved goal and desired goal into the optional out-buffers.
/// The callers check all three with [`check_optional_len`] before the environment moves, so
/// nothing here is refused after a reset or a step (and no buffer is written before another
/// is refused).
///
/// # Safety
/// Each pointer is NULL or names its length of writable floats.
unsafe fn write_state(
    env: &dyn Env,
    obs: *mut f32,
    obs_len: usize,
    ag: *mut f32,
    ag_len: usize,
    g: *mut f32,
    g_len: usize,
) -> Result<(), Fail> {
    // SAFETY: forwarded contract.
    unsafe {
        optional_out(obs, obs_len, env.observation(), "obs")?;
        optional_out(ag, ag_len, env.achieved_goal(), "achieved_goal")?;
        optional_out(g, g_len, env.desired_goal(), "goal")
    }
}

/// Starts an episode. `mode` is an `ites_mode`: training resets draw from the training
/// distribution; evaluation resets use fixed task `eval_task mod spec.eval_tasks` where the
/// environment has a task list (SafeAntMaze) and the training distribution otherwise.
/// The first observation, achieved goal and goal are copied into the out-buffers; each may
/// be NULL to skip it (its length is then ignored), otherwise its length must match the spec
/// and it must be aligned for float. A call refused for its arguments leaves the environment
/// unchanged.
///
/// # Safety
/// `env` is a live environment handle; each non-NULL buffer names its length of writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_env_reset(
    env: *mut ites_env,
    mode: u32,
    eval_task: u32,
    obs: *mut f32,
    obs_len: usize,
    achieved_goal: *mut f32,
    achieved_goal_len: usize,
    goal: *mut f32,
    goal_len: usize,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(env, |h| {
            let s = h.env.spec();
            check_optional_len(obs, obs_len, s.obs_dim, "obs")?;
            check_optional_len(achieved_goal, achieved_goal_len, s.goal_dim, "achieved_goal")?;
            check_optional_len(goal, goal_len, s.goal_dim, "goal")?;
            match decode("mode", mode, ITES_INVALID_ARGUMENT)? {
                ites_mode::ITES_MODE_TRAIN => h.env.reset(&mut h.train_rng, ResetMode::Train),
                ites_mode::ITES_MODE_EVAL => {
                    h.env.reset(&mut h.eval_rng, ResetMode::Eval(eval_task as usize))
                }
            }
            write_state(h.env.as_ref(), obs, obs_len, achieved_goal, achieved_goal_len, goal, goal_len)
        })
    }
}

/// Applies one agent step. `*out` (`out->size` set by the caller) receives reward, cost and
/// the episode flags; the next observation, achieved goal and goal go into the optional
/// out-buffers (NULL skips one). A wrong action length or a non-finite action fails and
/// leaves the environment unchanged; actions outside the bounds are clipped. Stepping after
/// the episode ended gives `ITES_BAD_STATE`.
///
/// # Safety
/// `env` is a live environment handle; `action` names `action_len` readable floats; `out`
/// points to a writable `ites_env_step_result`; each non-NULL buffer names its length of
/// writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_env_step(
    env: *mut ites_env,
    action: *const f32,
    action_len: usize,
    out: *mut ites_env_step_result,
    obs: *mut f32,
    obs_len: usize,
    achieved_goal: *mut f32,
    achieved_goal_len: usize,
    goal: *mut f32,
    goal_len: usize,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(env, |h| {
            let a = floats(action, action_len, "action")?;
            let out = check_size_mut(out, "out")?;
            let s = h.env.spec();
            check_optional_len(obs, obs_len, s.obs_dim, "obs")?;
            check_optional_len(achieved_goal, achieved_goal_len, s.goal_dim, "achieved_goal")?;
            check_optional_len(goal, goal_len, s.goal_dim, "goal")?;
            let r = h.env.step(a)?;
            *out = ites_env_step_result {
                size: size_of::<ites_env_step_result>(),
                reward: r.reward,
                cost: r.cost,
                terminated: r.terminated,
                truncated: r.truncated,
                goal_met: r.goal_met,
                success: r.success,
                action_clipped: r.action_clipped,
            };
            write_state(h.env.as_ref(), obs, obs_len, achieved_goal, achieved_goal_len, goal, goal_len)
        })
    }
}

/// Copies the current observation (`obs_dim` floats) into `out`.
///
/// # Safety
/// `env` is a live environment handle; `out` names `len` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_env_observation(
    env: *const ites_env,
    out: *mut f32,
    len: usize,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe { with_handle_ref(env, |h| copy_out(out, len, h.env.observation(), "out")) }
}

/// Copies the current achieved goal (`goal_dim` floats) into `out`.
///
/// # Safety
/// `env` is a live environment handle; `out` names `len` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_env_achieved_goal(
    env: *const ites_env,
    out: *mut f32,
    len: usize,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe { with_handle_ref(env, |h| copy_out(out, len, h.env.achieved_goal(), "out")) }
}

/// Copies the current desired goal (`goal_dim` floats) into `out`.
///
/// # Safety
/// `env` is a live environment handle; `out` names `len` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_env_desired_goal(
    env: *const ites_env,
    out: *mut f32,
    len: usize,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe { with_handle_ref(env, |h| copy_out(out, len, h.env.desired_goal(), "out")) }
}
