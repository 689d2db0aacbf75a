//! Recordings of ITES runs: one MCAP file per run, written from the agent's telemetry
//! ([`ites::ites::telemetry`]), and a replay that re-runs a recording bit for bit.
//!
//! The file (docs/recording.md has the whole layout):
//! - the MCAP header, profile `ites`;
//! - a metadata record `ites`: format version, kernel version, configuration text and hash,
//!   root seed, environment name and version, sizes;
//! - the channel `ites.step.v1` (message encoding `ites.step.v1`, no schema): one message
//!   per `begin_episode` (`BEGN`), per `act` + `step` (`STEP`), per `update_slice` (`UPDT`) and
//!   per episode end (`EPND`), exact little-endian bits ([`layout`]);
//! - the JSON viewing channels `/ites/step` and `/ites/update` (scalar metrics, JSON Schema),
//!   for a viewer's plots, `/ites/scene` (`foxglove.SceneUpdate`: the built-in environment,
//!   robot, goal and subgoal in 3D, for the episodes [`SceneFrames`] selects) and `/ites/log`
//!   (`foxglove.Log`: evaluations, warnings); replay does not read them;
//! - a chunk per episode, written and flushed when the episode ends, so a run killed at any
//!   point leaves a file that reads up to its last complete episode.
//!
//! The log time of every message is the number of steps recorded before it, in milliseconds
//! (one step = 1 ms on a viewer's time line), so the same run gives the same bytes.

mod json;
pub mod layout;
pub mod log;
mod reader;
mod recorder;
mod replay;
#[cfg(feature = "sim")]
pub mod run;
pub mod scene;
mod session;

pub use reader::{Channel, Recording, read, read_file};
pub use recorder::{Recorder, SceneFrames, StepMetrics};
#[cfg(feature = "sim")]
pub use replay::resimulate;
pub use replay::{Difference, Replay, replay};
pub use session::Session;

/// The recording format's version (the metadata's `format_version`).
pub const FORMAT_VERSION: u32 = 1;
/// The MCAP profile of a recording.
pub const PROFILE: &str = "ites";
/// The name of the metadata record.
pub const METADATA_NAME: &str = "ites";
/// The binary channel (topic and message encoding).
pub const STEP_CHANNEL: &str = "ites.step.v1";
/// The JSON viewing channel of per-step metrics (schema `ites.StepMetrics`).
pub const STEP_METRICS: &str = "/ites/step";
/// The JSON viewing channel of per-update metrics (schema `ites.UpdateMetrics`).
pub const UPDATE_METRICS: &str = "/ites/update";
/// The JSON viewing channel of per-episode metrics (schema `ites.EpisodeMetrics`).
pub const EPISODE_METRICS: &str = "/ites/episode";
/// The 3D viewing channel (`foxglove.SceneUpdate` in JSON) of the built-in environments.
pub const SCENE: &str = "/ites/scene";
/// The log channel (`foxglove.Log` in JSON): evaluations, warnings.
pub const LOG: &str = "/ites/log";
/// The attachment holding the checkpoint a recording starts from (a resumed run's), and the
/// metadata's `start` value that says there is one (`fresh` otherwise).
pub const START_ATTACHMENT: &str = "start.ckpt";
/// Log time per recorded step (ns).
pub const NS_PER_STEP: u64 = 1_000_000;

/// What went wrong with a recording.
#[derive(Debug)]
pub enum RecordError {
    Io(std::io::Error),
    /// The file is not well-formed MCAP (reading).
    Mcap(String),
    /// Writing the recording failed (the MCAP writer's or the file's error, with its causes:
    /// a full disk, an unwritable path).
    Write(String),
    /// The file is empty.
    Empty,
    /// A well-formed MCAP file that is not an ites recording (no `ites` profile or metadata).
    NotARecording(String),
    /// A recording of another format or kernel version.
    Version(String),
    /// The recording's contents are inconsistent (a message of the wrong size, a bad tag, a
    /// configuration that does not parse or does not match its hash).
    Corrupt(String),
    /// The agent refused something while recording or replaying.
    Agent(ites::ites::Error),
}

impl core::fmt::Display for RecordError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RecordError::Io(e) => write!(f, "i/o: {e}"),
            RecordError::Mcap(e) => write!(f, "not a readable MCAP file: {e}"),
            RecordError::Write(e) => write!(f, "writing the recording: {e}"),
            RecordError::Empty => write!(f, "the file is empty"),
            RecordError::NotARecording(m) => write!(f, "not an ites recording: {m}"),
            RecordError::Version(m) => write!(f, "unsupported recording: {m}"),
            RecordError::Corrupt(m) => write!(f, "corrupt recording: {m}"),
            RecordError::Agent(e) => write!(f, "agent: {e}"),
        }
    }
}

impl std::error::Error for RecordError {}

impl From<std::io::Error> for RecordError {
    fn from(e: std::io::Error) -> Self {
        RecordError::Io(e)
    }
}

impl From<mcap::McapError> for RecordError {
    fn from(e: mcap::McapError) -> Self {
        RecordError::Mcap(describe(&e))
    }
}

/// An MCAP error with its causes (`I/O error …: disk full`).
pub(crate) fn describe(e: &mcap::McapError) -> String {
    let mut s = e.to_string();
    let mut src = std::error::Error::source(e);
    while let Some(c) = src {
        s.push_str(&format!(": {c}"));
        src = c.source();
    }
    s
}

impl From<ites::ites::Error> for RecordError {
    fn from(e: ites::ites::Error) -> Self {
        RecordError::Agent(e)
    }
}
