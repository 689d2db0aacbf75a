//! A recorder driven by a host's agent calls one at a time (the C ABI, Python), which knows
//! where episodes begin and end without being told: an episode ends when the next one
//! begins or the recording closes, so a training episode's update lands inside it.

use std::io::{Seek, Write};

use ites::ites::Agent;
use ites::math::AgentFpEnv;

use crate::{RecordError, Recorder};

/// An open recording of an agent that a host drives call by call.
///
/// The recorder's own arithmetic (an episode's sums of rewards and costs) runs in the agent's
/// floating-point environment, as replay's does, whatever the host's rounding mode.
pub struct Session<W: Write + Seek> {
    rec: Recorder<W>,
    /// An episode runs in the recording (its `BEGN` recorded, or running when the recorder
    /// opened) and has not ended there (`EPND`).
    episode_open: bool,
}

impl<W: Write + Seek> Session<W> {
    /// Drives `rec`; `in_episode`: the agent is inside an episode now (its end is recorded
    /// when the next one begins or the session finishes).
    pub fn new(rec: Recorder<W>, in_episode: bool) -> Session<W> {
        Session { rec, episode_open: in_episode }
    }

    /// After a successful `begin_episode`: ends the recorded episode that was running
    /// (`EPND`, success false) and records the new one's start.
    pub fn begin(&mut self, agent: &Agent) {
        AgentFpEnv::run(|| {
            if self.episode_open {
                let _ = self.rec.end_episode(agent, false);
            }
            self.rec.record_begin(agent);
        });
        self.episode_open = true;
    }

    /// After a successful `step` (with the `act` before it).
    pub fn step(&mut self, agent: &Agent) {
        AgentFpEnv::run(|| self.rec.record_step(agent));
    }

    /// After a successful `update` or `update_slice`.
    pub fn update(&mut self, agent: &Agent) {
        AgentFpEnv::run(|| self.rec.record_update(agent));
    }

    /// An episode is open in the recording.
    pub fn episode_open(&self) -> bool {
        self.episode_open
    }

    /// Ends the open episode now with the host's `success`, and writes and flushes it.
    /// Returns the recorder's first write error, if any.
    pub fn end_episode(&mut self, agent: &Agent, success: bool) -> Result<(), RecordError> {
        self.episode_open = false;
        AgentFpEnv::run(|| self.rec.end_episode(agent, success))
    }

    /// The recorder's first write error.
    pub fn error(&self) -> Option<&str> {
        self.rec.error()
    }

    /// Ends the open episode (if any), writes the rest and the summary, closes the file.
    pub fn finish(mut self, agent: &Agent) -> Result<W, RecordError> {
        if self.episode_open {
            self.episode_open = false;
            let _ = AgentFpEnv::run(|| self.rec.end_episode(agent, false));
        }
        self.rec.finish()
    }

    /// Writes the rest and closes the file without an episode end (for an agent that can no
    /// longer be asked for its digest).
    pub fn abandon(self) {
        let _ = self.rec.finish();
    }
}
