//! The agent handle: create (on the heap or inside a caller block), free, the episode calls,
//! safety and digest.

use core::cell::Cell;
use core::ffi::c_void;

use kernel::ites::{Agent, Mode, Transition, UpdateReport};

use crate::abi_enum::{KernelEnum, abi_enum, decode};
use crate::alloc::{self, ArenaScope, RegisterError};
use crate::config::{ites_config, read_config};
use crate::record::Recording;
use crate::status::{Fail, Handle, fail, guard, ites_status, ites_status::*, with_handle, with_handle_ref};
use crate::util::{check_size, check_size_mut, floats, floats_mut, write_out};

/// An ITES agent. Opaque; created by `ites_agent_create` or `ites_agent_create_in` (or from
/// a checkpoint or policy: `ites_agent_create_from_*`), freed by `ites_agent_free`. One
/// thread at a time per agent.
pub struct ites_agent {
    pub(crate) agent: Agent,
    pub(crate) poisoned: Cell<bool>,
    /// The caller block's registry slot and the bytes used from it (`ites_agent_create_in`).
    pub(crate) block: Option<(usize, usize)>,
    /// The open recorder (`ites_agent_recorder_open`); on the heap, also for an agent in a
    /// caller block.
    pub(crate) recording: Option<Box<Recording>>,
    /// Made by `ites_agent_create(_in)` and not yet given an episode call or a checkpoint: a
    /// recording of it starts without a checkpoint (replay rebuilds the agent from its
    /// configuration and seed).
    pub(crate) fresh: bool,
    /// A successful `act` waits for its `step` (a recording cannot start between the two).
    pub(crate) awaiting_step: bool,
    /// An episode is running: begun, and no step with `done` since (a recording that opens now
    /// ends it at the next `begin_episode`).
    pub(crate) in_episode: bool,
}

impl ites_agent {
    /// A handle for `agent`; `fresh`: a new agent of a configuration and seed.
    pub(crate) fn new(agent: Agent, fresh: bool) -> ites_agent {
        ites_agent {
            agent,
            poisoned: Cell::new(false),
            block: None,
            recording: None,
            fresh,
            awaiting_step: false,
            in_episode: false,
        }
    }
}

impl Handle for ites_agent {
    const WHAT: &'static str = "agent";
    fn poisoned(&self) -> &Cell<bool> {
        &self.poisoned
    }
}

/// What an episode is for (`ites_agent_begin_episode`, `ites_env_reset`).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ites_mode {
    /// Training: exploration noise, transitions stored, training due at the episode end.
    ITES_MODE_TRAIN = 0,
    /// Evaluation: deterministic policies, nothing stored.
    ITES_MODE_EVAL = 1,
}

abi_enum! {
    ites_mode <=> Mode {
        ITES_MODE_TRAIN <=> Train,
        ITES_MODE_EVAL <=> Eval,
    }
}

/// What `ites_agent_act` did besides writing the action.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_act_info {
    /// `sizeof(ites_act_info)`, set by the caller.
    pub size: usize,
    /// The current subgoal (`ites_agent_subgoal`) was proposed at this step.
    pub new_subgoal: bool,
    /// The action is a uniformly random warm-up action.
    pub warm_up: bool,
}

/// The outcome of the host's physics step, for `ites_agent_step`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_transition {
    /// `sizeof(ites_transition)`.
    pub size: usize,
    pub reward: f32,
    pub cost: f32,
    /// `obs_dim` floats.
    pub next_obs: *const f32,
    pub next_obs_len: usize,
    /// `goal_dim` floats.
    pub next_achieved_goal: *const f32,
    pub next_achieved_goal_len: usize,
    /// Nonzero: the episode ended (terminated or truncated).
    pub done: u8,
}

/// What `ites_agent_update` trained.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ites_update_report {
    /// `sizeof(ites_update_report)`, set by the caller.
    pub size: usize,
    /// Training steps so far.
    pub total_steps: u64,
    /// Learning episodes so far.
    pub episodes: u64,
    /// lambda of the PID Lagrangian (from Python's ctypes, a keyword there:
    /// `getattr(report, "lambda")`).
    pub lambda: f64,
    /// Units of work done by this call (see `ites_agent_update_slice`).
    pub units: u64,
    /// An estimate of the units the unfinished update still needs (0 once finished): exact
    /// for the iteration loops; a world-model refit counted to its epoch cap (early stopping
    /// can only shorten it); an adjacency refresh counted with the cells known so far.
    pub units_left: u64,
    pub pretrain_rounds: u32,
    pub cost_model_iterations: u32,
    pub world_model_epochs: u32,
    pub controller_iterations: u32,
    pub manager_iterations: u32,
    pub cost_model_loss: f32,
    pub world_model_holdout_mse: f32,
    pub controller_critic_loss: f32,
    pub controller_actor_loss: f32,
    /// Mean imagined-safety score over the controller's iterations.
    pub imagined_safety: f32,
    pub manager_critic_loss: f32,
    pub manager_actor_loss: f32,
    pub adjacency_loss: f32,
    /// Still in the random warm-up phase.
    pub warm_up: bool,
    pub world_model_trained: bool,
    pub adjacency_trained: bool,
    /// The host should run evaluation episodes now.
    pub eval_due: bool,
    /// A training episode had ended and its training ran; false: the call came at another
    /// time (mid-episode, after an evaluation episode, twice) and did nothing.
    pub ran: bool,
    /// The update is complete (always after `ites_agent_update`).
    pub finished: bool,
}

fn report_to_c(r: &UpdateReport) -> ites_update_report {
    ites_update_report {
        size: size_of::<ites_update_report>(),
        total_steps: r.total_steps,
        episodes: r.episodes,
        lambda: r.lambda,
        units: r.units,
        units_left: r.units_left,
        pretrain_rounds: r.pretrain_rounds,
        cost_model_iterations: r.cost_model_iterations,
        world_model_epochs: r.world_model_epochs,
        controller_iterations: r.controller_iterations,
        manager_iterations: r.manager_iterations,
        cost_model_loss: r.cost_model_loss,
        world_model_holdout_mse: r.world_model_holdout_mse,
        controller_critic_loss: r.controller_critic_loss,
        controller_actor_loss: r.controller_actor_loss,
        imagined_safety: r.imagined_safety,
        manager_critic_loss: r.manager_critic_loss,
        manager_actor_loss: r.manager_actor_loss,
        adjacency_loss: r.adjacency_loss,
        warm_up: r.warm_up,
        world_model_trained: r.world_model_trained,
        adjacency_trained: r.adjacency_trained,
        eval_due: r.eval_due,
        ran: r.ran,
        finished: r.finished,
    }
}

/// Alignment `ites_agent_create_in` recommends for its block (any alignment works; an
/// unaligned block loses up to this many bytes to padding, which the size query includes).
pub const ITES_BLOCK_ALIGN: usize = 64;

/// The size of the block `ites_agent_create_in` needs for `*config` (an upper bound that
/// covers the agent's parts, the padding and temporaries of its creation and the handle).
/// `ites_agent_create` allocates about the same from the heap. The count itself allocates
/// nothing; reading the C configuration makes a short-lived copy of it (its few small
/// vectors of widths and scales).
///
/// # Safety
/// `config` points to a readable `ites_config`; `bytes` to a writable `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_memory_size(
    config: *const ites_config,
    bytes: *mut usize,
) -> ites_status {
    guard(|| {
        // SAFETY: caller's contract.
        let cfg = unsafe { read_config(config)? };
        // SAFETY: caller's contract.
        unsafe { write_out(bytes, alloc::arena_bytes_for(cfg.memory_bytes()) + ITES_BLOCK_ALIGN, "bytes") }
    })
}

/// Creates an agent on the heap. On success `*out` receives the handle; on failure `*out` is
/// left unchanged.
///
/// # Safety
/// `config` points to a readable `ites_config`; `out` to a writable `ites_agent*`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_create(
    config: *const ites_config,
    seed: u64,
    out: *mut *mut ites_agent,
) -> ites_status {
    guard(|| {
        if out.is_null() {
            return Err(fail!(ITES_NULL_ARGUMENT, "out is NULL"));
        }
        // SAFETY: caller's contract.
        let cfg = unsafe { read_config(config)? };
        let agent = Agent::new(&cfg, seed)?;
        let h = Box::new(ites_agent::new(agent, true));
        // SAFETY: checked non-NULL; writable by contract.
        unsafe { write_out(out, Box::into_raw(h), "out") }
    })
}

/// Creates an agent whose memory lies entirely inside the caller's block `[block, block +
/// block_len)`: nothing is taken from the heap. The block must stay valid and untouched until
/// `ites_agent_free`; the caller frees it afterwards. Ask `ites_agent_memory_size` for the
/// size. A block that is too small gives `ITES_BUFFER_TOO_SMALL` (the message says how many
/// bytes are needed) and `*out` is left unchanged. Blocks of live agents must not overlap
/// (`ITES_INVALID_ARGUMENT`); at most 64 agents live in caller blocks at once
/// (`ITES_RESOURCE_LIMIT`). An agent in a caller block computes on the calling thread only:
/// a configuration with `threads` above 1 is `ITES_INVALID_ARGUMENT` (worker threads take
/// stacks and memory outside the block).
///
/// # Safety
/// `config` points to a readable `ites_config`; `block` to `block_len` writable bytes;
/// `out` to a writable `ites_agent*`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_create_in(
    config: *const ites_config,
    seed: u64,
    block: *mut c_void,
    block_len: usize,
    out: *mut *mut ites_agent,
) -> ites_status {
    guard(|| {
        if out.is_null() {
            return Err(fail!(ITES_NULL_ARGUMENT, "out is NULL"));
        }
        if block.is_null() {
            return Err(fail!(ITES_NULL_ARGUMENT, "block is NULL"));
        }
        // SAFETY: caller's contract. The configuration is converted before the arena is
        // active, so its heap copy does not use block space.
        let cfg = unsafe { read_config(config)? };
        if cfg.threads > 1 {
            return Err(fail!(
                ITES_INVALID_ARGUMENT,
                "config.threads = {}: an agent in a caller block computes on the calling thread \
                 only (worker threads take stacks and memory outside the block); use \
                 ites_agent_create, or threads = 1",
                cfg.threads
            ));
        }
        let lower = cfg.memory_bytes();
        // The size that always suffices (what `ites_agent_memory_size` reports).
        let enough = alloc::arena_bytes_for(lower) + ITES_BLOCK_ALIGN;
        let sizes = BlockSizes { lower, enough, query: "ites_agent_memory_size" };
        // SAFETY: caller's contract.
        unsafe { create_in_block(block, block_len, sizes, true, out, || Agent::new_reserved(&cfg, seed)) }
    })
}

/// What a creation in a caller block needs: the agent's parts alone (`lower`), the size that
/// always suffices (`enough`), and the function that reports it (`query`, for messages).
pub(crate) struct BlockSizes {
    pub lower: usize,
    pub enough: usize,
    pub query: &'static str,
}

/// The machinery of `ites_agent_create_in` (also used by the creations from checkpoints):
/// registers `[block, block + block_len)`, runs `build` while the calling thread's
/// allocations come from the block, and writes the handle to `*out`. The caller has checked
/// `block` and `out` for NULL and done, before the arena is active, every step whose heap
/// temporaries should not use block space. `fresh`: the agent is new (made from a
/// configuration and seed, not from a file).
///
/// # Safety
/// `block` points to `block_len` writable bytes; `out` to a writable `ites_agent*`.
pub(crate) unsafe fn create_in_block(
    block: *mut c_void,
    block_len: usize,
    sizes: BlockSizes,
    fresh: bool,
    out: *mut *mut ites_agent,
    build: impl FnOnce() -> Result<Agent, kernel::ites::Error>,
) -> Result<(), Fail> {
    let BlockSizes { lower, enough, query } = sizes;
    if block_len < lower {
        return Err(fail!(
            ITES_BUFFER_TOO_SMALL,
            "memory block of {block_len} bytes is too small: {enough} bytes are enough \
             ({query}), the agent's parts alone take {lower}"
        ));
    }
    let base = block as usize;
    if base.checked_add(block_len).is_none() {
        return Err(fail!(ITES_INVALID_ARGUMENT, "block + block_len overflows the address space"));
    }
    let slot = alloc::register(base, block_len).map_err(|e| match e {
        RegisterError::Full => {
            fail!(
                ITES_RESOURCE_LIMIT,
                "{} agents already live in caller blocks",
                alloc::ITES_MAX_BLOCK_AGENTS
            )
        }
        RegisterError::Overlaps => {
            fail!(ITES_INVALID_ARGUMENT, "block overlaps the block of a live agent")
        }
    })?;
    // Lazily created per-thread state of std (the thread handle) must not land in the
    // block, which the caller may free after the agent.
    let _ = std::thread::current();
    let (made, used) = {
        let scope = ArenaScope::enter(base, block_len);
        let made = crate::status::catch(|| build().map(|agent| Box::new(ites_agent::new(agent, fresh))));
        (made, scope.used())
    };
    let made = match made {
        Ok(m) => m,
        Err(payload) => {
            // The payload may live in the block: drop it while the block is registered.
            crate::status::record_panic(payload.as_ref());
            drop(payload);
            alloc::unregister(slot);
            return Err(Fail(ITES_PANIC));
        }
    };
    match made {
        Ok(mut h) if used <= block_len => {
            h.block = Some((slot, used));
            // SAFETY: checked non-NULL; writable by contract.
            unsafe { write_out(out, Box::into_raw(h), "out") }
        }
        Ok(h) => {
            // Parts overflowed to the heap: give everything back, then refuse.
            drop(h);
            alloc::unregister(slot);
            Err(fail!(
                ITES_BUFFER_TOO_SMALL,
                "memory block of {block_len} bytes is too small: {} bytes are enough ({query})",
                enough.max(used)
            ))
        }
        Err(e) => {
            // Convert (and so drop) the error while the block is registered: its message
            // may live in the block.
            let f = Fail::from(e);
            alloc::unregister(slot);
            Err(f)
        }
    }
}

/// Frees an agent (NULL is allowed and does nothing). A poisoned agent can be freed. For an
/// agent created in a caller block, the block may be reused or freed after this returns. An
/// open recorder is closed first (`ites_agent_recorder_close`; its status is lost: close it
/// yourself to see it).
///
/// # Safety
/// `agent` is NULL or a live agent handle, not used again afterwards.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_free(agent: *mut ites_agent) {
    if agent.is_null() {
        return;
    }
    let _ = crate::status::catch(|| {
        // SAFETY: a live handle from `Box::into_raw` by the caller's contract.
        let mut h = unsafe { Box::from_raw(agent) };
        let block = h.block;
        // An open recorder is finished as by `ites_agent_recorder_close` (an agent that
        // panicked is not asked for the episode end's digest); errors have nowhere to go.
        if let Some(r) = h.recording.take() {
            if h.poisoned.get() {
                r.abandon();
            } else {
                let _ = r.finish(&h.agent);
            }
        }
        drop(h);
        if let Some((slot, _)) = block {
            alloc::unregister(slot);
        }
    });
}

/// Bytes of the caller block in use by an agent made by `ites_agent_create_in` (0 for an
/// agent on the heap).
///
/// # Safety
/// `agent` is a live agent handle; `bytes` points to a writable `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_block_used(agent: *const ites_agent, bytes: *mut usize) -> ites_status {
    // SAFETY: caller's contract.
    unsafe { with_handle_ref(agent, |h| write_out(bytes, h.block.map_or(0, |b| b.1), "bytes")) }
}

/// Starts an episode from the host's first observation. `mode` is an `ites_mode`.
/// Starting an episode while another runs abandons the running one.
///
/// # Safety
/// `agent` is a live agent handle; each `(pointer, length)` pair names readable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_begin_episode(
    agent: *mut ites_agent,
    obs: *const f32,
    obs_len: usize,
    achieved_goal: *const f32,
    achieved_goal_len: usize,
    goal: *const f32,
    goal_len: usize,
    mode: u32,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(agent, |h| {
            let obs = floats(obs, obs_len, "obs")?;
            let ag = floats(achieved_goal, achieved_goal_len, "achieved_goal")?;
            let g = floats(goal, goal_len, "goal")?;
            let mode = decode::<ites_mode>("mode", mode, ITES_INVALID_ARGUMENT)?.to_kernel();
            h.agent.begin_episode(obs, ag, g, mode)?;
            h.fresh = false;
            h.awaiting_step = false;
            h.in_episode = true;
            if let Some(r) = h.recording.as_deref_mut() {
                r.begin(&h.agent);
            }
            Ok(())
        })
    }
}

/// Chooses the action for the current state into `action` (`action_dim` floats).
/// `info` may be NULL; if not, its `size` must be `sizeof(ites_act_info)`.
/// Nothing is written unless the call succeeds.
///
/// # Safety
/// `agent` is a live agent handle; each `(pointer, length)` pair names readable (`action`:
/// writable) floats; `info` is NULL or points to a writable `ites_act_info`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_act(
    agent: *mut ites_agent,
    obs: *const f32,
    obs_len: usize,
    achieved_goal: *const f32,
    achieved_goal_len: usize,
    goal: *const f32,
    goal_len: usize,
    action: *mut f32,
    action_len: usize,
    info: *mut ites_act_info,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(agent, |h| {
            let obs = floats(obs, obs_len, "obs")?;
            let ag = floats(achieved_goal, achieved_goal_len, "achieved_goal")?;
            let g = floats(goal, goal_len, "goal")?;
            let action = floats_mut(action, action_len, "action")?;
            let info = if info.is_null() { None } else { Some(check_size_mut(info, "info")?) };
            let r = h.agent.act(obs, ag, g, action)?;
            // Recorded with the step that follows.
            h.fresh = false;
            h.awaiting_step = true;
            if let Some(i) = info {
                i.new_subgoal = r.new_subgoal;
                i.warm_up = r.warm_up;
            }
            Ok(())
        })
    }
}

/// Hands the outcome of the host's physics step to the agent (after `ites_agent_act`).
///
/// # Safety
/// `agent` is a live agent handle; `transition` points to a readable `ites_transition` whose
/// pointers name readable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_step(
    agent: *mut ites_agent,
    transition: *const ites_transition,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(agent, |h| {
            let t = check_size(transition, "transition")?;
            let next_obs = floats(t.next_obs, t.next_obs_len, "transition->next_obs")?;
            let next_ag =
                floats(t.next_achieved_goal, t.next_achieved_goal_len, "transition->next_achieved_goal")?;
            h.agent.step(&Transition {
                reward: t.reward,
                cost: t.cost,
                next_obs,
                next_achieved_goal: next_ag,
                done: t.done != 0,
            })?;
            h.fresh = false;
            h.awaiting_step = false;
            h.in_episode = t.done == 0;
            if let Some(r) = h.recording.as_deref_mut() {
                r.step(&h.agent);
            }
            Ok(())
        })
    }
}

/// Runs the training due at the end of a training episode and reports it in `*report`
/// (`report->size` set by the caller). At any other time nothing is trained.
///
/// # Safety
/// `agent` is a live agent handle; `report` points to a writable `ites_update_report`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_update(
    agent: *mut ites_agent,
    report: *mut ites_update_report,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(agent, |h| {
            let out = check_size_mut(report, "report")?;
            let r = h.agent.update()?;
            h.fresh = false;
            if let Some(rec) = h.recording.as_deref_mut() {
                rec.update(&h.agent);
            }
            *out = report_to_c(&r);
            Ok(())
        })
    }
}

/// Works on the training due at the end of a training episode for at most `max_units` units
/// of work and reports it in `*report` (`report->size` set by the caller), so that a real-time
/// host can spread the update over its next control ticks: call it once per tick until
/// `report->finished`. A unit is one minibatch step of one network or one bounded
/// preparation step; `docs/benchmarks.md` lists the worst time of one unit per preset.
/// However the work is split, the result is the bits of one `ites_agent_update`; the same
/// sequence of calls always gives the same bits. While an update is unfinished the agent acts,
/// answers `ites_agent_safety` and runs evaluation episodes, but `ites_agent_begin_episode`
/// with `ITES_MODE_TRAIN` returns `ITES_BAD_STATE`. `max_units` = 0 is `ITES_INVALID_ARGUMENT`.
///
/// # Safety
/// `agent` is a live agent handle; `report` points to a writable `ites_update_report`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_update_slice(
    agent: *mut ites_agent,
    max_units: u64,
    report: *mut ites_update_report,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(agent, |h| {
            let out = check_size_mut(report, "report")?;
            let r = h.agent.update_slice(max_units)?;
            h.fresh = false;
            if let Some(rec) = h.recording.as_deref_mut() {
                rec.update(&h.agent);
            }
            *out = report_to_c(&r);
            Ok(())
        })
    }
}

/// The probability in [0, 1] that heading for `subgoal` (relative, goal space) from `obs` is
/// unsafe (cost model on the subgoal and, once trained, on an imagined rollout toward it).
/// Non-finite input is `ITES_NON_FINITE`; a configuration without a cost model gives
/// `ITES_BAD_STATE`.
///
/// # Safety
/// `agent` is a live agent handle; the pairs name readable floats; `out` a writable float.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_safety(
    agent: *mut ites_agent,
    obs: *const f32,
    obs_len: usize,
    subgoal: *const f32,
    subgoal_len: usize,
    out: *mut f32,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(agent, |h| {
            let obs = floats(obs, obs_len, "obs")?;
            let sg = floats(subgoal, subgoal_len, "subgoal")?;
            if out.is_null() {
                return Err(fail!(ITES_NULL_ARGUMENT, "out is NULL"));
            }
            let p = h.agent.safety(obs, sg)?;
            write_out(out, p, "out")
        })
    }
}

/// A 64-bit digest of every weight and optimiser state (equal digests: same learned state).
///
/// # Safety
/// `agent` is a live agent handle; `out` points to a writable `uint64_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_digest(agent: *const ites_agent, out: *mut u64) -> ites_status {
    // SAFETY: caller's contract.
    unsafe { with_handle_ref(agent, |h| write_out(out, h.agent.digest(), "out")) }
}

/// Copies the current relative subgoal (`goal_dim` floats; absolute = achieved goal +
/// subgoal) into `out`. A subgoal that is not finite (the manager's weights diverged) is
/// `ITES_NON_FINITE` and nothing is written.
///
/// # Safety
/// `agent` is a live agent handle; `out` names `len` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_subgoal(
    agent: *const ites_agent,
    out: *mut f32,
    len: usize,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle_ref(agent, |h| {
            let sg = h.agent.subgoal();
            if let Some(i) = sg.iter().position(|v| !v.is_finite()) {
                return Err(crate::status::fail!(
                    ITES_NON_FINITE,
                    "subgoal[{i}] (the manager's output) is not finite"
                ));
            }
            crate::util::copy_out(out, len, sg, "out")
        })
    }
}

/// Sets the threads the training update computes on (1 to 64): the workers are started or
/// joined now, never inside act, step or update. Every count gives the same bits. A bad
/// count is `ITES_INVALID_CONFIG`, a thread the system refused too (the message says
/// which); the agent keeps its threads then. An agent in a caller block stays at 1
/// (`ITES_INVALID_ARGUMENT` for more).
///
/// # Safety
/// `agent` is a live agent handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_set_threads(agent: *mut ites_agent, threads: u32) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(agent, |h| {
            if threads > 1 && alloc::in_caller_block(h as *const _ as usize) {
                return Err(fail!(
                    ITES_INVALID_ARGUMENT,
                    "threads = {threads}: an agent in a caller block computes on the calling thread only"
                ));
            }
            h.agent.set_threads(threads as usize).map_err(Into::into)
        })
    }
}

/// Test hook: panics inside the panic boundary, so the agent becomes poisoned. Not for
/// production use; it exists so tests can check `ITES_PANIC` and `ITES_POISONED`.
///
/// # Safety
/// `agent` is NULL or a live agent handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_debug_panic(agent: *mut ites_agent) -> ites_status {
    // SAFETY: caller's contract.
    unsafe { with_handle(agent, |_| panic!("ites_debug_panic was called")) }
}

/// Test hook: the number of allocation calls libites' allocator has served for the calling
/// thread so far (Rust code inside libites only). Differences between two readings show
/// whether the calls in between allocated.
#[unsafe(no_mangle)]
pub extern "C" fn ites_debug_alloc_count() -> u64 {
    alloc::thread_alloc_count()
}

/// Test hook: the number of allocation calls libites' allocator has served on every thread
/// so far (the agents' worker threads included).
#[unsafe(no_mangle)]
pub extern "C" fn ites_debug_alloc_count_all() -> u64 {
    alloc::total_alloc_count()
}
