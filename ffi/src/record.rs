//! Recording a host's run (`docs/c-api.md`, "Recording a run"; the file is the one
//! `ites train --record` writes, `docs/recording.md`): a recorder opened on an agent records
//! everything the agent is given and produces through the ABI until it is closed, and
//! `ites replay FILE` re-runs it bit for bit, from a new agent of the recorded configuration
//! and seed or from the agent's checkpoint embedded in the file.
//!
//! The agent calls (`ites_agent_begin_episode`, `_act` + `_step`, `_update`,
//! `_update_slice`) tell the recorder after they succeed; a call the agent refused is not
//! recorded (it changed nothing). A recording never changes what the agent computes and
//! never makes an agent call fail: a write failure is kept by the recorder and reported by
//! `ites_agent_recorder_end_episode`, `ites_agent_recorder_status` and
//! `ites_agent_recorder_close` (`ITES_IO_ERROR`).

use core::ffi::{CStr, c_char};
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;

use ites_record::{RecordError, Recorder, Session};
use kernel::ites::Agent;

use crate::agent::ites_agent;
use crate::checkpoint::path_arg;
use crate::status::{Fail, fail, ites_status, ites_status::*, with_handle, with_handle_ref};

/// An open recording of an agent (held by its handle): the record crate's [`Session`]
/// (episodes end at the next `begin_episode` or the close; the recorder's arithmetic in the
/// agent's floating-point environment) and the file's path, for messages.
pub(crate) struct Recording {
    session: Session<BufWriter<File>>,
    path: PathBuf,
}

impl Recording {
    /// After a successful `begin_episode`.
    pub(crate) fn begin(&mut self, agent: &Agent) {
        self.session.begin(agent);
    }

    /// After a successful `step` (with the `act` before it).
    pub(crate) fn step(&mut self, agent: &Agent) {
        self.session.step(agent);
    }

    /// After a successful `update` or `update_slice`.
    pub(crate) fn update(&mut self, agent: &Agent) {
        self.session.update(agent);
    }

    /// Ends the open episode with the host's `success` and writes it.
    fn end(&mut self, agent: &Agent, success: bool) -> Result<(), Fail> {
        let _ = self.session.end_episode(agent, success);
        self.check()
    }

    /// The recorder's first write failure as a status.
    fn check(&self) -> Result<(), Fail> {
        match self.session.error() {
            None => Ok(()),
            Some(e) => Err(fail!(
                ITES_IO_ERROR,
                "recording {}: writing failed, nothing is recorded after it: {e}",
                self.path.display()
            )),
        }
    }

    /// Ends the open episode (if any), writes the rest and the summary, closes the file.
    pub(crate) fn finish(self, agent: &Agent) -> Result<(), Fail> {
        self.check()?;
        match self.session.finish(agent) {
            Ok(_) => Ok(()),
            Err(e) => Err(fail!(ITES_IO_ERROR, "recording {}: {}", self.path.display(), describe(&e))),
        }
    }

    /// Writes the rest and closes the file without an episode end (an agent that panicked
    /// is not asked for its digest).
    pub(crate) fn abandon(self) {
        self.session.abandon();
    }
}

/// A recorder error without the reader's wording.
fn describe(e: &RecordError) -> String {
    match e {
        RecordError::Io(e) => e.to_string(),
        RecordError::Mcap(m) | RecordError::Write(m) => m.clone(),
        other => other.to_string(),
    }
}

/// A NUL-terminated UTF-8 text argument.
///
/// # Safety
/// `p` is NULL or a NUL-terminated string that stays valid for `'a`.
unsafe fn text_arg<'a>(p: *const c_char, what: &str) -> Result<&'a str, Fail> {
    if p.is_null() {
        return Err(fail!(ITES_NULL_ARGUMENT, "{what} is NULL"));
    }
    // SAFETY: NUL-terminated by the caller's contract.
    let c = unsafe { CStr::from_ptr(p) };
    c.to_str().map_err(|_| fail!(ITES_INVALID_ARGUMENT, "{what} is not UTF-8"))
}

/// Starts recording `agent` into the MCAP file `path` (created, or truncated if it exists):
/// from now until `ites_agent_recorder_close` (or `ites_agent_free`), every successful
/// `ites_agent_begin_episode`, `ites_agent_act` with its `ites_agent_step`,
/// `ites_agent_update` and `ites_agent_update_slice` is recorded with its inputs and
/// outputs, and `ites replay FILE` re-runs the file bit for bit. `env_name` and
/// `env_version` (UTF-8, free text; may be empty) name the host's environment in the file's
/// metadata.
///
/// Replay starts from the agent as it is now: a new agent (made by `ites_agent_create` or
/// `ites_agent_create_in` and given no episode call or checkpoint yet) is rebuilt from its
/// configuration and seed; any other agent's checkpoint is embedded in the file (it takes
/// `ites_agent_checkpoint_size` bytes there, and opening builds it in memory and a copy of
/// the agent from it, to check it). So the agent must be checkpointable: a policy agent, an
/// unfinished sliced update and an `act` waiting for its `step` are `ITES_BAD_STATE`, and so
/// is an open recorder. A file that cannot be created or written is `ITES_IO_ERROR` (the
/// message names the path and the reason), and the agent is as it was. NULL arguments are
/// `ITES_NULL_ARGUMENT`; a name or version that is not UTF-8 is `ITES_INVALID_ARGUMENT`.
///
/// Opening allocates the recorder's buffers (one episode's messages) and writes and flushes
/// the file's header and metadata (blocking file I/O).
///
/// # Safety
/// `agent` is a live agent handle; `path`, `env_name` and `env_version` are NUL-terminated
/// strings.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_recorder_open(
    agent: *mut ites_agent,
    path: *const c_char,
    env_name: *const c_char,
    env_version: *const c_char,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(agent, |h| {
            let path = path_arg(path, "path")?;
            let env = text_arg(env_name, "env_name")?;
            let version = text_arg(env_version, "env_version")?;
            if h.recording.is_some() {
                return Err(fail!(ITES_BAD_STATE, "a recorder is already open on this agent"));
            }
            let start = if h.fresh {
                None
            } else {
                if h.agent.is_policy() {
                    return Err(fail!(
                        ITES_BAD_STATE,
                        "a policy agent cannot be recorded: replay starts from a checkpoint of the agent, \
                         and a policy agent has none"
                    ));
                }
                if let Some(stage) = h.agent.update_stage() {
                    return Err(fail!(
                        ITES_BAD_STATE,
                        "a sliced update is unfinished (at {stage}): finish it with \
                         ites_agent_update_slice before recording"
                    ));
                }
                if h.awaiting_step {
                    return Err(fail!(
                        ITES_BAD_STATE,
                        "an act is waiting for its step: open the recorder after the step"
                    ));
                }
                Some(h.agent.save_checkpoint(&[])?)
            };
            let rec =
                Recorder::create_from(path, &mut h.agent, env, version, start.as_deref()).map_err(|e| {
                    let status = match e {
                        RecordError::Io(_) | RecordError::Mcap(_) | RecordError::Write(_) => ITES_IO_ERROR,
                        _ => ITES_INVALID_ARGUMENT,
                    };
                    fail!(status, "recording {}: cannot start: {}", path.display(), describe(&e))
                })?;
            // An episode running now ends in the file at the next begin_episode or the close.
            let session = Session::new(rec, h.in_episode);
            h.recording = Some(Box::new(Recording { session, path: path.to_path_buf() }));
            Ok(())
        })
    }
}

/// Ends the recorded episode now, with the host's `success` (kept in the file for viewers;
/// replay does not check it), and writes and flushes its messages. Call it after the episode's
/// last `ites_agent_step` and, for a training episode, after its update (an update recorded
/// after the end is counted with the next episode). Without this call an episode ends with
/// success false at the next `ites_agent_begin_episode` or at close. No episode recorded and
/// not yet ended, or no recorder open: `ITES_BAD_STATE`. A failed write (now or earlier) is
/// `ITES_IO_ERROR`; the recorder stays open and writes nothing more. Blocking file I/O; the
/// MCAP writer allocates here (see `docs/c-api.md`, "Recording a run").
///
/// # Safety
/// `agent` is a live agent handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_recorder_end_episode(
    agent: *mut ites_agent,
    success: bool,
) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(agent, |h| {
            let Some(r) = h.recording.as_deref_mut() else {
                return Err(fail!(ITES_BAD_STATE, "no recorder is open on this agent"));
            };
            if !r.session.episode_open() {
                return Err(fail!(
                    ITES_BAD_STATE,
                    "no recorded episode to end (ended already, or none begun since the recorder opened)"
                ));
            }
            r.end(&h.agent, success)
        })
    }
}

/// Whether the recording is still being written: `ITES_OK`, or `ITES_IO_ERROR` once a write
/// has failed (the message names the file and the reason; nothing is recorded after it).
/// No recorder open: `ITES_BAD_STATE`. Changes nothing; does no I/O.
///
/// # Safety
/// `agent` is a live agent handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_recorder_status(agent: *const ites_agent) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle_ref(agent, |h| match h.recording.as_deref() {
            None => Err(fail!(ITES_BAD_STATE, "no recorder is open on this agent")),
            Some(r) => r.check(),
        })
    }
}

/// Stops recording: ends the open episode (success false), writes the rest of the file and
/// its summary, and closes it. The recorder is gone afterwards whatever the outcome; a write
/// failure (now or earlier) is `ITES_IO_ERROR`. No recorder open: `ITES_BAD_STATE`. The agent
/// goes on as before, and a new recorder may be opened on it. `ites_agent_free` closes an open
/// recorder the same way. Blocking file I/O.
///
/// # Safety
/// `agent` is a live agent handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ites_agent_recorder_close(agent: *mut ites_agent) -> ites_status {
    // SAFETY: caller's contract.
    unsafe {
        with_handle(agent, |h| {
            let Some(r) = h.recording.take() else {
                return Err(fail!(ITES_BAD_STATE, "no recorder is open on this agent"));
            };
            h.agent.set_telemetry(false);
            r.finish(&h.agent)
        })
    }
}
