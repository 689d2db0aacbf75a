//! Checkpoints and policies: saving an agent to a caller buffer or a file, loading it back,
//! creating agents from checkpoint and policy files (`docs/c-api.md`, "Checkpoints and
//! policies"; the format is the kernel's, `docs/checkpoints.md`).

use core::ffi::{CStr, c_char, c_void};
use std::path::Path;

use kernel::ites::checkpoint::{self, Kind};
use kernel::ites::{Agent, Config, Error};

use crate::agent::{BlockSizes, ITES_BLOCK_ALIGN, create_in_block, ites_agent};
use crate::alloc;
use crate::status::{Fail, fail, guard, ites_status, ites_status::*, with_handle, with_handle_ref};
use crate::util::write_out;

/// A caller buffer of `len` bytes as a slice (any alignment).
///
/// # Safety
/// `p` is NULL or points to `len` readable bytes that stay valid and unchanged for `'a`.
unsafe fn bytes_in<'a>(p: *const c_void, len: usize, what: &str) -> Result<&'a [u8], Fail> {
    if p.is_null() {
        return Err(fail!(ITES_NULL_ARGUMENT, "{what} is NULL"));
    }
    if len > isize::MAX as usize {
        return Err(fail!(ITES_WRONG_LENGTH, "{what}: length {len} is impossibly large"));
    }
    // SAFETY: non-NULL, and `len` readable bytes by the caller's contract.
    Ok(unsafe { core::slice::from_raw_parts(p.cast::<u8>(), len) })
}

/// A NUL-terminated path argument. On Unix its bytes are the path as they are (no encoding
/// is assumed); elsewhere it must be UTF-8.
///
/// # Safety
/// `p` is NULL or a NUL-terminated string that stays valid for `'a`.
pub(crate) unsafe fn path_arg<'a>(p: *const c_char, what: &str) -> Result<&'a Path, Fail> {
    if p.is_null() {
        return Err(fail!(ITES_NULL_ARGUMENT, "{what} is NULL"));
    }
    // SAFETY: NUL-terminated by the caller's contract.
    let c = unsafe { CStr::from_ptr(p) };
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        Ok(Path::new(std::ffi::OsStr::from_bytes(c.to_bytes())))
    }
    #[cfg(not(unix))]
    {
        c.to_str().map(Path::new).map_err(|_| fail!(ITES_INVALID_ARGUMENT, "{what} is not UTF-8"))
    }
}

/// Checks an out-pointer before anything is made, so that a misaligned one cannot leak what
/// would have been written through it.
fn check_out<T>(p: *mut T, what: &str) -> Result<(), Fail> {
    if p.is_null() {
        return Err(fail!(ITES_NULL_ARGUMENT, "{what} is NULL"));
    }
    if !p.is_aligned() {
        return Err(fail!(ITES_INVALID_ARGUMENT, "{what} is misaligned"));
    }
    Ok(())
}

/// A checkpoint loaded into an agent while a recorder is open would make the recording
/// impossible to replay: `ITES_BAD_STATE`.
fn refuse_while_recording(h: &ites_agent) -> Result<(), Fail> {
    if h.recording.is_some() {
        return Err(fail!(
            ITES_BAD_STATE,
            "a recorder is open on this agent: a loaded checkpoint cannot be replayed (close it first)"
        ));
    }
    Ok(())
}

/// Hands a new heap agent to the caller.
///
/// # Safety
/// `out` has passed [`check_out`] and is writable.
unsafe fn hand_out(agent: Agent, out: *mut *mut ites_agent) -> Result<(), Fail> {
    // Not new: a recording of it embeds its checkpoint (replay cannot rebuild it from a seed).
    let h = Box::new(ites_agent::new(agent, false));
    // SAFETY: checked non-NULL and aligned; writable by contract.
    unsafe { out.write(Box::into_raw(h)) };
    Ok(())
}

/// The configuration of a checkpoint file (the file's format, CRCs and kind verified).
fn checkpoint_config(bytes: &[u8]) -> Result<Config, Error> {
    let file = checkpoint::parse(bytes)?;
    file.expect(Kind::Checkpoint)?;
    file.config()
}

/// The block an agent made from a checkpoint of `cfg` needs (what `ites_checkpoint_memory_size`
/// reports): that of a new agent of the configuration. Loading the sections writes into the
/// parts; its only temporaries are the configuration's, which the headroom covers.
fn checkpoint_block_sizes(cfg: &Config) -> BlockSizes {
    let lower = cfg.memory_bytes();
    BlockSizes {
        lower,
        enough: alloc::arena_bytes_for(lower) + ITES_BLOCK_ALIGN,
        query: "ites_checkpoint_memory_size",
    }
}

/// The convention of the functions that write a file image into a caller buffer: `written`
/// is required; `len == 0` only asks the size (`buf` may be NULL then); a buffer too small
/// gets nothing, `*written` receives the size needed and the status is
/// `ITES_BUFFER_TOO_SMALL`; on success `*written` receives the bytes written.
///
/// `size` gives the image's size; `write` writes it into a buffer of at least that size and
/// returns the bytes written, or `Error::BufferTooSmall`.
///
/// # Safety
/// `buf` names `len` writable bytes when `len > 0`; `written` is NULL or a writable `size_t`.
unsafe fn image_out(
    buf: *mut c_void,
    len: usize,
    written: *mut usize,
    what: &str,
    size: impl FnOnce() -> Result<usize, Error>,
    write: impl FnOnce(&mut [u8]) -> Result<usize, Error>,
) -> Result<(), Fail> {
    check_out(written, "written")?;
    if len == 0 {
        let n = size()?;
        // SAFETY: checked; writable by contract.
        return unsafe { write_out(written, n, "written") };
    }
    if buf.is_null() {
        return Err(fail!(ITES_NULL_ARGUMENT, "buf is NULL"));
    }
    if len > isize::MAX as usize {
        return Err(fail!(ITES_WRONG_LENGTH, "buf: length {len} is impossibly large"));
    }
    // SAFETY: non-NULL and `len` writable bytes by the caller's contract.
    let out = unsafe { core::slice::from_raw_parts_mut(buf.cast::<u8>(), len) };
    match write(out) {
        // SAFETY: checked; writable by contract.
        Ok(n) => unsafe { write_out(written, n, "written") },
        Err(Error::BufferTooSmall { needed, got }) => {
            // SAFETY: checked; writable by contract.
            unsafe { written.write(needed) };
            Err(fail!(ITES_BUFFER_TOO_SMALL, "buf holds {got} bytes; the {what} needs {needed}"))
        }
        Err(e) => Err(e.into()),
    }
}

/// The size in bytes of the agent's checkpoint (what `ites_agent_save_checkpoint` writes).
/// Not while a sliced update is unfinished (`ITES_BAD_STATE`), nor for an agent made from a
/// policy (`ITES_BAD_STATE`: it holds only what acting needs).
///
/// # Safety
/// `agent` is a live agent handle; `bytes` points to a writable `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_checkpoint_size(
    agent: *const ites_agent,
    bytes: *mut usize,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle_ref(agent, |h| {
            check_out(bytes, "bytes")?;
            let n = h.agent.checkpoint_size(&[])?;
            write_out(bytes, n, "bytes")
        })
    }
}

/// Writes the agent's checkpoint (the whole agent: configuration, weights, optimiser state,
/// replay buffers, random streams, counters, the episode in progress) into `buf`. Training
/// resumes from it bit for bit (`ites_agent_load_checkpoint`,
/// `ites_agent_create_from_checkpoint`).
///
/// The size convention: `written` is required. `len == 0` only asks the size: `*written`
/// receives it and the call returns `ITES_OK` (`buf` may be NULL then). A buffer smaller
/// than the checkpoint receives nothing: `*written` receives the size needed, the status is
/// `ITES_BUFFER_TOO_SMALL` and the message names the size too. On success `*written` receives
/// the bytes written (the checkpoint's size; the rest of `buf` is untouched).
///
/// Not while a sliced update is unfinished, nor for an agent made from a policy:
/// `ITES_BAD_STATE`. Saving changes nothing in the agent; it allocates short-lived
/// temporaries (the configuration's text), not a copy of the checkpoint.
///
/// # Safety
/// `agent` is a live agent handle; `buf` names `len` writable bytes (or is NULL with
/// `len == 0`); `written` points to a writable `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_save_checkpoint(
    agent: *const ites_agent,
    buf: *mut c_void,
    len: usize,
    written: *mut usize,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle_ref(agent, |h| {
            image_out(
                buf,
                len,
                written,
                "checkpoint",
                || h.agent.checkpoint_size(&[]),
                |out| h.agent.save_checkpoint_into(&[], out),
            )
        })
    }
}

/// Writes the agent's checkpoint to the file `path`, crash-safely: into a temporary file in
/// the same folder, flushed to disk, renamed over `path`, and the folder synced, so a crash
/// at any moment leaves the old file or the new one. A file that cannot be written is
/// `ITES_IO_ERROR` (the message names the path and the reason); otherwise as
/// `ites_agent_save_checkpoint`. The checkpoint is built in memory first (as many bytes as
/// `ites_agent_checkpoint_size` says).
///
/// # Safety
/// `agent` is a live agent handle; `path` is a NUL-terminated string (on Unix, any bytes).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_save_checkpoint_file(
    agent: *const ites_agent,
    path: *const c_char,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle_ref(agent, |h| {
            let path = path_arg(path, "path")?;
            let bytes = h.agent.save_checkpoint(&[])?;
            Ok(checkpoint::save(path, &bytes)?)
        })
    }
}

/// Loads a checkpoint into `agent`, which must have the configuration the checkpoint was
/// written with (`ITES_CONFIG_MISMATCH` otherwise, also for an agent made from a policy); the
/// agent then continues exactly as the saved one would have, from the point it was saved
/// (mid-episode included). Every check runs before anything changes, so on any error the
/// agent is as it was: `ITES_BAD_CHECKPOINT` (not a checkpoint, truncated, a CRC mismatch,
/// contents that do not fit), `ITES_VERSION_MISMATCH` (another major version of the format),
/// `ITES_WRONG_KIND` (a policy file), `ITES_BAD_STATE` (a sliced update is unfinished, or a
/// recorder is open: `ites_agent_recorder_open`).
/// Loading allocates only short-lived temporaries (the configuration's text, parsed).
///
/// # Safety
/// `agent` is a live agent handle; `buf` names `len` readable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_load_checkpoint(
    agent: *mut ites_agent,
    buf: *const c_void,
    len: usize,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(agent, |h| {
            let bytes = bytes_in(buf, len, "buf")?;
            refuse_while_recording(h)?;
            h.agent.load_checkpoint(bytes)?;
            h.fresh = false;
            h.awaiting_step = false;
            h.in_episode = false;
            Ok(())
        })
    }
}

/// `ites_agent_load_checkpoint` from the file `path` (read whole into memory first). A file
/// that cannot be read is `ITES_IO_ERROR`.
///
/// # Safety
/// `agent` is a live agent handle; `path` is a NUL-terminated string.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_load_checkpoint_file(
    agent: *mut ites_agent,
    path: *const c_char,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(agent, |h| {
            let path = path_arg(path, "path")?;
            refuse_while_recording(h)?;
            let bytes = checkpoint::read(path)?;
            h.agent.load_checkpoint(&bytes)?;
            h.fresh = false;
            h.awaiting_step = false;
            h.in_episode = false;
            Ok(())
        })
    }
}

/// Creates an agent on the heap from a checkpoint, with the checkpoint's configuration: it
/// continues exactly as the saved agent would have. Statuses as `ites_agent_load_checkpoint`
/// (but no configuration to mismatch), and as `ites_agent_create` for the memory. On failure
/// `*out` is left unchanged.
///
/// # Safety
/// `buf` names `len` readable bytes; `out` points to a writable `ites_agent*`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_create_from_checkpoint(
    buf: *const c_void,
    len: usize,
    out: *mut *mut ites_agent,
) -> ites_status {
    guard(|| {
        check_out(out, "out")?;
        // SAFETY: caller's contract.
        let bytes = unsafe { bytes_in(buf, len, "buf")? };
        let agent = Agent::from_checkpoint(bytes)?;
        // SAFETY: checked; writable by contract.
        unsafe { hand_out(agent, out) }
    })
}

/// `ites_agent_create_from_checkpoint` from the file `path`. A file that cannot be read is
/// `ITES_IO_ERROR`.
///
/// # Safety
/// `path` is a NUL-terminated string; `out` points to a writable `ites_agent*`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_create_from_checkpoint_file(
    path: *const c_char,
    out: *mut *mut ites_agent,
) -> ites_status {
    guard(|| {
        check_out(out, "out")?;
        // SAFETY: caller's contract.
        let path = unsafe { path_arg(path, "path")? };
        let bytes = checkpoint::read(path)?;
        let agent = Agent::from_checkpoint(&bytes)?;
        // SAFETY: checked; writable by contract.
        unsafe { hand_out(agent, out) }
    })
}

/// The size of the block `ites_agent_create_from_checkpoint_in` needs for the checkpoint in
/// `buf`: the `ites_agent_memory_size` of the checkpoint's configuration. The whole file is
/// verified (format, CRCs, kind: a policy is `ITES_WRONG_KIND`), so a checkpoint this accepts
/// fails to load only if its contents do not fit the configuration.
///
/// # Safety
/// `buf` names `len` readable bytes; `bytes` points to a writable `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_checkpoint_memory_size(
    buf: *const c_void,
    len: usize,
    bytes: *mut usize,
) -> ites_status {
    guard(|| {
        check_out(bytes, "bytes")?;
        // SAFETY: caller's contract.
        let file = unsafe { bytes_in(buf, len, "buf")? };
        let cfg = checkpoint_config(file)?;
        cfg.validate()?;
        // SAFETY: checked; writable by contract.
        unsafe { write_out(bytes, checkpoint_block_sizes(&cfg).enough, "bytes") }
    })
}

/// `ites_agent_create_from_checkpoint` into the caller's block `[block, block + block_len)`,
/// as `ites_agent_create_in` does for a configuration: nothing is taken from the heap; ask
/// `ites_checkpoint_memory_size` for the size; the same rules and statuses for the block
/// (too small: `ITES_BUFFER_TOO_SMALL` naming the bytes needed). `buf` must not lie inside
/// the block. The file is verified before the block is touched. On failure `*out` is left
/// unchanged.
///
/// # Safety
/// `buf` names `len` readable bytes; `block` points to `block_len` writable bytes; `out` to
/// a writable `ites_agent*`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_create_from_checkpoint_in(
    buf: *const c_void,
    len: usize,
    block: *mut c_void,
    block_len: usize,
    out: *mut *mut ites_agent,
) -> ites_status {
    guard(|| {
        check_out(out, "out")?;
        if block.is_null() {
            return Err(fail!(ITES_NULL_ARGUMENT, "block is NULL"));
        }
        // SAFETY: caller's contract.
        let bytes = unsafe { bytes_in(buf, len, "buf")? };
        // Verified, and the configuration read, before the arena is active.
        let cfg = checkpoint_config(bytes)?;
        let sizes = checkpoint_block_sizes(&cfg);
        // The seed is the checkpoint's: loading overwrites every state the seed made.
        let build = || Agent::from_checkpoint_reserved(bytes);
        // SAFETY: caller's contract.
        unsafe { create_in_block(block, block_len, sizes, false, out, build) }
    })
}

/// Writes the agent's policy into `buf`: what acting and `ites_agent_safety` need (the
/// controller's and manager's actors, the cost model, the world model) with the configuration
/// the agent was trained with; no replay buffers, critics or optimiser state, so it is much
/// smaller than a checkpoint. An agent made from it (`ites_agent_create_from_policy`) acts in
/// evaluation episodes and answers `ites_agent_safety` bit for bit as this one does now, and
/// cannot train. The size convention of `ites_agent_save_checkpoint` (`len == 0` asks the
/// size). The policy is built in memory first.
///
/// # Safety
/// `agent` is a live agent handle; `buf` names `len` writable bytes (or is NULL with
/// `len == 0`); `written` points to a writable `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_save_policy(
    agent: *const ites_agent,
    buf: *mut c_void,
    len: usize,
    written: *mut usize,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle_ref(agent, |h| {
            check_out(written, "written")?;
            // The kernel writes a policy into a new vector only.
            let policy = h.agent.save_policy()?;
            let n = policy.len();
            image_out(
                buf,
                len,
                written,
                "policy",
                || Ok(n),
                |out| {
                    let got = out.len();
                    let dst = out.get_mut(..n).ok_or(Error::BufferTooSmall { needed: n, got })?;
                    dst.copy_from_slice(&policy);
                    Ok(n)
                },
            )
        })
    }
}

/// Writes the agent's policy (`ites_agent_save_policy`) to the file `path`, crash-safely as
/// `ites_agent_save_checkpoint_file` does. A file that cannot be written is `ITES_IO_ERROR`.
///
/// # Safety
/// `agent` is a live agent handle; `path` is a NUL-terminated string.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_save_policy_file(
    agent: *const ites_agent,
    path: *const c_char,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle_ref(agent, |h| {
            let path = path_arg(path, "path")?;
            let bytes = h.agent.save_policy()?;
            Ok(checkpoint::save(path, &bytes)?)
        })
    }
}

/// Creates an agent on the heap from a policy (`ites_agent_save_policy`), for deployment:
/// it runs evaluation episodes and answers `ites_agent_safety` bit for bit as the agent that
/// saved it, with that agent's configuration (its replay buffers shrunk to nothing); a
/// training episode (`ites_agent_begin_episode` with `ITES_MODE_TRAIN`), `ites_agent_update`
/// and `ites_agent_update_slice` are `ITES_BAD_STATE`, and it cannot be checkpointed. A
/// checkpoint file is `ITES_WRONG_KIND`; otherwise statuses as
/// `ites_agent_create_from_checkpoint`. On failure `*out` is left unchanged.
///
/// # Safety
/// `buf` names `len` readable bytes; `out` points to a writable `ites_agent*`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_create_from_policy(
    buf: *const c_void,
    len: usize,
    out: *mut *mut ites_agent,
) -> ites_status {
    guard(|| {
        check_out(out, "out")?;
        // SAFETY: caller's contract.
        let bytes = unsafe { bytes_in(buf, len, "buf")? };
        let agent = Agent::from_policy(bytes)?;
        // SAFETY: checked; writable by contract.
        unsafe { hand_out(agent, out) }
    })
}

/// `ites_agent_create_from_policy` from the file `path`. A file that cannot be read is
/// `ITES_IO_ERROR`.
///
/// # Safety
/// `path` is a NUL-terminated string; `out` points to a writable `ites_agent*`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_create_from_policy_file(
    path: *const c_char,
    out: *mut *mut ites_agent,
) -> ites_status {
    guard(|| {
        check_out(out, "out")?;
        // SAFETY: caller's contract.
        let path = unsafe { path_arg(path, "path")? };
        let bytes = checkpoint::read(path)?;
        let agent = Agent::from_policy(&bytes)?;
        // SAFETY: checked; writable by contract.
        unsafe { hand_out(agent, out) }
    })
}

/// The size of the block `ites_agent_create_from_policy_in` needs for the policy in `buf`
/// (verified whole first: a checkpoint is `ITES_WRONG_KIND`).
///
/// # Safety
/// `buf` names `len` readable bytes; `bytes` points to a writable `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_policy_memory_size(
    buf: *const c_void,
    len: usize,
    bytes: *mut usize,
) -> ites_status {
    guard(|| {
        check_out(bytes, "bytes")?;
        // SAFETY: caller's contract.
        let file = unsafe { bytes_in(buf, len, "buf")? };
        let cfg = policy_config(file)?;
        // SAFETY: checked; writable by contract.
        unsafe { write_out(bytes, policy_block_sizes(&cfg).enough, "bytes") }
    })
}

/// `ites_agent_create_from_policy` into the caller's block `[block, block + block_len)`, as
/// `ites_agent_create_from_checkpoint_in` does for a checkpoint: nothing is taken from the
/// heap (a robot controller's static memory); ask `ites_policy_memory_size` for the size.
/// On failure `*out` is left unchanged.
///
/// # Safety
/// `buf` names `len` readable bytes; `block` points to `block_len` writable bytes; `out` to
/// a writable `ites_agent*`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_create_from_policy_in(
    buf: *const c_void,
    len: usize,
    block: *mut c_void,
    block_len: usize,
    out: *mut *mut ites_agent,
) -> ites_status {
    guard(|| {
        check_out(out, "out")?;
        if block.is_null() {
            return Err(fail!(ITES_NULL_ARGUMENT, "block is NULL"));
        }
        // SAFETY: caller's contract.
        let bytes = unsafe { bytes_in(buf, len, "buf")? };
        let cfg = policy_config(bytes)?;
        let sizes = policy_block_sizes(&cfg);
        let build = || Agent::from_policy_reserved(bytes);
        // SAFETY: caller's contract.
        unsafe { create_in_block(block, block_len, sizes, false, out, build) }
    })
}

/// The trained configuration of a verified policy file.
fn policy_config(bytes: &[u8]) -> Result<Config, Error> {
    let file = checkpoint::parse(bytes)?;
    file.expect(Kind::Policy)?;
    let cfg = file.config()?;
    cfg.validate()?;
    Ok(cfg)
}

/// The block an agent made from a policy of `source` needs.
fn policy_block_sizes(source: &Config) -> BlockSizes {
    let lower = Agent::policy_memory_bytes(source);
    BlockSizes {
        lower,
        enough: alloc::arena_bytes_for(lower) + ITES_BLOCK_ALIGN,
        query: "ites_policy_memory_size",
    }
}

/// `*out` = whether the agent was made from a policy (it then cannot train or be
/// checkpointed).
///
/// # Safety
/// `agent` is a live agent handle; `out` points to a writable `bool`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_is_policy(agent: *const ites_agent, out: *mut bool) -> ites_status {
    // SAFETY: caller's contract.
    unsafe { with_handle_ref(agent, |h| write_out(out, h.agent.is_policy(), "out")) }
}
