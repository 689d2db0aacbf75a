//! Writing a recording.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use ites::ites::Agent;
use ites::ites::agent::Mode;
use ites::ites::checkpoint::KERNEL_VERSION;
use ites::ites::telemetry::Observer;
use mcap::records::{MessageHeader, Metadata};

#[cfg(feature = "sim")]
use ites::sim::Env;
#[cfg(feature = "sim")]
use ites::train::RunObserver;

use crate::layout::{self, BEGIN, Dims, END, EndRecord, STEP, UPDATE};
use crate::log::{self as logm, Level};
use crate::scene;
use crate::{
    EPISODE_METRICS, FORMAT_VERSION, LOG, METADATA_NAME, NS_PER_STEP, PROFILE, RecordError, SCENE,
    START_ATTACHMENT, STEP_CHANNEL, STEP_METRICS, UPDATE_METRICS, json,
};

/// Update messages an episode's buffer has room for before it is written out early (a host
/// that slices its updates finely sends many).
const UPDATE_SLOTS: usize = 64;
/// Log messages an episode's buffer has room for before it is written out early.
const LOG_SLOTS: usize = 4;

/// Which steps get a message on the per-step metrics channel `/ites/step` (the binary
/// channel has every step regardless; `/ites/episode` has every episode).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum StepMetrics {
    /// Every step.
    #[default]
    All,
    /// The steps of the episodes the scene channel draws ([`SceneFrames`]).
    Drawn,
}

/// Which episodes the scene channel draws (`/ites/scene`, built-in environments only).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SceneFrames {
    /// None.
    Off,
    /// The first evaluation episode of each evaluation (the first one after a training
    /// episode, or the first of the recording), every step.
    #[default]
    FirstEval,
    /// Every evaluation episode, every step.
    Eval,
    /// Every episode, every step (large files).
    All,
}

impl SceneFrames {
    pub fn parse(s: &str) -> Option<SceneFrames> {
        match s {
            "off" => Some(SceneFrames::Off),
            "first-eval" => Some(SceneFrames::FirstEval),
            "eval" => Some(SceneFrames::Eval),
            "all" => Some(SceneFrames::All),
            _ => None,
        }
    }
}

/// A message waiting in the episode buffer: its log time and its bytes' range.
#[derive(Clone, Copy, Debug)]
struct Pending {
    channel: u16,
    log_time: u64,
    start: usize,
    end: usize,
}

/// An MCAP writer's error as a write failure of the recording.
fn write_err(e: mcap::McapError) -> RecordError {
    RecordError::Write(crate::describe(&e))
}

/// A recorder of one run: told of every agent call (it implements [`Observer`]), it encodes
/// each into a buffer sized when it opens (one episode's messages: no allocation on the step
/// path) and writes and flushes the episode's messages as one MCAP chunk when the episode
/// ends.
///
/// The host calls [`Recorder::record_begin`], [`Recorder::record_step`] (after each `step`),
/// [`Recorder::record_update`] (after each `update` or `update_slice`) and
/// [`Recorder::end_episode`] (after the episode's update, or its last step when there is
/// none), or hands the recorder to a loop as an [`Observer`]. It reads the agent's telemetry,
/// which [`Recorder::new`] turns on (leave it on while recording).
///
/// Writing can fail (a full disk): the first error is kept, later calls do nothing, and
/// [`Recorder::error`], [`Recorder::end_episode`] and [`Recorder::finish`] report it; the
/// agent is never affected.
#[cfg_attr(not(feature = "sim"), allow(dead_code))]
pub struct Recorder<W: Write + Seek = BufWriter<File>> {
    mcap: Option<mcap::Writer<W>>,
    channel: u16,
    /// The JSON viewing channels: step and update metrics.
    step_metrics: u16,
    update_metrics: u16,
    /// Per-episode metrics, and which steps get per-step metrics.
    episode_metrics: u16,
    step_metrics_of: StepMetrics,
    /// `foxglove.SceneUpdate` and `foxglove.Log` channels.
    scene: u16,
    log: u16,
    frames: SceneFrames,
    /// The most shapes a scene frame may have: 0 until [`Recorder::draw_scenes`] sizes the
    /// buffer for them.
    scene_shapes: usize,
    episode_len: usize,
    /// This episode is drawn; its `world` entity has been published.
    drawing: bool,
    world_sent: bool,
    /// The mode of the previous episode (for [`SceneFrames::FirstEval`]).
    last_mode: Option<Mode>,
    /// Scene frames left out because a message would not fit the buffer.
    frames_dropped: u64,
    hierarchical: bool,
    dims: Dims,
    buf: Vec<u8>,
    pending: Vec<Pending>,
    seq: u32,
    steps: u64,
    updates: u64,
    episodes: u64,
    ep_mode: Mode,
    ep_steps: u64,
    ep_return: f64,
    ep_cost: f64,
    error: Option<String>,
}

impl Recorder<BufWriter<File>> {
    /// Creates `path` and starts recording `agent` (turns its telemetry on). `env` and
    /// `env_version` name the environment the host runs.
    pub fn create(
        path: &Path,
        agent: &mut Agent,
        env: &str,
        env_version: &str,
    ) -> Result<Recorder<BufWriter<File>>, RecordError> {
        Recorder::create_from(path, agent, env, env_version, None)
    }

    /// [`Recorder::create`] for a run that does not start from a fresh agent: `start` is a
    /// checkpoint of the agent as it is now (`Agent::save_checkpoint`, or a training loop's
    /// `Trainer::save_checkpoint`), embedded in the file; replay starts from it.
    pub fn create_from(
        path: &Path,
        agent: &mut Agent,
        env: &str,
        env_version: &str,
        start: Option<&[u8]>,
    ) -> Result<Recorder<BufWriter<File>>, RecordError> {
        let f = File::create(path)?;
        Recorder::new_from(BufWriter::new(f), agent, env, env_version, start)
    }
}

impl<W: Write + Seek> Recorder<W> {
    /// Starts recording `agent` into `w`: the header, the metadata and the channel are written
    /// and flushed.
    pub fn new(w: W, agent: &mut Agent, env: &str, env_version: &str) -> Result<Recorder<W>, RecordError> {
        Recorder::new_from(w, agent, env, env_version, None)
    }

    /// [`Recorder::new`] starting from the checkpoint `start` (see [`Recorder::create_from`]);
    /// it must be a checkpoint of `agent` as it is now (its digest is checked).
    pub fn new_from(
        w: W,
        agent: &mut Agent,
        env: &str,
        env_version: &str,
        start: Option<&[u8]>,
    ) -> Result<Recorder<W>, RecordError> {
        if let Some(b) = start {
            let a = Agent::from_checkpoint(b)?;
            if a.digest() != agent.digest() || a.total_steps() != agent.total_steps() {
                return Err(RecordError::Corrupt(
                    "the start checkpoint is not of the agent being recorded".into(),
                ));
            }
        }
        let cfg = agent.config();
        let dims = Dims::of(&cfg.task);
        let opts = mcap::WriteOptions::new()
            .profile(PROFILE)
            .compression(None)
            // Chunk CRCs off: a changed byte reaches replay, which names the step it is in.
            .calculate_chunk_crcs(false)
            .chunk_size(None);
        let mut mcap = opts.create(w).map_err(write_err)?;
        let mut meta = BTreeMap::new();
        meta.insert("format_version".into(), FORMAT_VERSION.to_string());
        meta.insert("kernel_version".into(), KERNEL_VERSION.into());
        meta.insert("config".into(), cfg.to_text());
        meta.insert("config_hash".into(), format!("{:016x}", cfg.text_hash()));
        meta.insert("seed".into(), agent.seed().to_string());
        meta.insert("env".into(), env.into());
        meta.insert("env_version".into(), env_version.into());
        meta.insert("obs_dim".into(), dims.obs.to_string());
        meta.insert("goal_dim".into(), dims.goal.to_string());
        meta.insert("action_dim".into(), dims.action.to_string());
        meta.insert("start".into(), if start.is_some() { START_ATTACHMENT } else { "fresh" }.into());
        mcap.write_metadata(&Metadata { name: METADATA_NAME.into(), metadata: meta }).map_err(write_err)?;
        if let Some(b) = start {
            mcap.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: START_ATTACHMENT.into(),
                media_type: "application/x-ites-checkpoint".into(),
                data: std::borrow::Cow::Borrowed(b),
            })
            .map_err(write_err)?;
        }
        let mut chan_meta = BTreeMap::new();
        chan_meta.insert("layout".into(), "docs/recording.md".into());
        let channel = mcap.add_channel(0, STEP_CHANNEL, STEP_CHANNEL, &chan_meta).map_err(write_err)?;
        let schema = mcap
            .add_schema(json::STEP_SCHEMA_NAME, "jsonschema", json::STEP_SCHEMA.as_bytes())
            .map_err(write_err)?;
        let step_metrics =
            mcap.add_channel(schema, STEP_METRICS, "json", &BTreeMap::new()).map_err(write_err)?;
        let schema = mcap
            .add_schema(json::UPDATE_SCHEMA_NAME, "jsonschema", json::UPDATE_SCHEMA.as_bytes())
            .map_err(write_err)?;
        let update_metrics =
            mcap.add_channel(schema, UPDATE_METRICS, "json", &BTreeMap::new()).map_err(write_err)?;
        let schema = mcap
            .add_schema(json::EPISODE_SCHEMA_NAME, "jsonschema", json::EPISODE_SCHEMA.as_bytes())
            .map_err(write_err)?;
        let episode_metrics =
            mcap.add_channel(schema, EPISODE_METRICS, "json", &BTreeMap::new()).map_err(write_err)?;
        let schema = mcap
            .add_schema(scene::SCENE_SCHEMA_NAME, "jsonschema", scene::SCENE_SCHEMA.as_bytes())
            .map_err(write_err)?;
        let scene_ch = mcap.add_channel(schema, SCENE, "json", &BTreeMap::new()).map_err(write_err)?;
        let schema = mcap
            .add_schema(logm::LOG_SCHEMA_NAME, "jsonschema", logm::LOG_SCHEMA.as_bytes())
            .map_err(write_err)?;
        let log = mcap.add_channel(schema, LOG, "json", &BTreeMap::new()).map_err(write_err)?;
        mcap.flush().map_err(write_err)?;
        let len = cfg.task.episode_len;
        let bytes = dims.message_size(BEGIN)
            + len * (dims.message_size(STEP) + json::STEP_MAX)
            + UPDATE_SLOTS * (dims.message_size(UPDATE) + json::UPDATE_MAX)
            + LOG_SLOTS * logm::LOG_MAX
            + dims.message_size(END)
            + json::EPISODE_MAX;
        let hierarchical = cfg.switches().hierarchical;
        agent.set_telemetry(true);
        Ok(Recorder {
            mcap: Some(mcap),
            channel,
            step_metrics,
            update_metrics,
            episode_metrics,
            step_metrics_of: StepMetrics::All,
            scene: scene_ch,
            log,
            frames: SceneFrames::Off,
            scene_shapes: 0,
            episode_len: len,
            drawing: false,
            world_sent: false,
            last_mode: None,
            frames_dropped: 0,
            hierarchical,
            dims,
            buf: Vec::with_capacity(bytes),
            pending: Vec::with_capacity(3 * len + 2 * UPDATE_SLOTS + LOG_SLOTS + 4),
            seq: 0,
            steps: 0,
            updates: 0,
            episodes: 0,
            ep_mode: Mode::Train,
            ep_steps: 0,
            ep_return: 0.0,
            ep_cost: 0.0,
            error: None,
        })
    }

    /// Which steps get a message on `/ites/step` (default: every step).
    pub fn set_step_metrics(&mut self, m: StepMetrics) {
        self.step_metrics_of = m;
    }

    /// The first write error, if any.
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// Steps, updates and episodes recorded so far.
    pub fn counts(&self) -> (u64, u64, u64) {
        (self.steps, self.updates, self.episodes)
    }

    /// Writes the buffered messages into the MCAP writer (not flushed).
    fn spill(&mut self) {
        if let (None, Some(w)) = (&self.error, &mut self.mcap) {
            for p in &self.pending {
                let h = MessageHeader {
                    channel_id: p.channel,
                    sequence: self.seq,
                    log_time: p.log_time,
                    publish_time: p.log_time,
                };
                self.seq = self.seq.wrapping_add(1);
                if let Err(e) = w.write_to_known_channel(&h, &self.buf[p.start..p.end]) {
                    self.error = Some(crate::describe(&e));
                    break;
                }
            }
        }
        self.buf.clear();
        self.pending.clear();
    }

    /// Makes room for a message of `size` bytes.
    fn room(&mut self, size: usize) {
        if self.buf.len() + size > self.buf.capacity() || self.pending.len() + 3 > self.pending.capacity() {
            self.spill();
        }
    }

    fn push(&mut self, channel: u16, start: usize) {
        let log_time = self.steps * NS_PER_STEP;
        self.pending.push(Pending { channel, log_time, start, end: self.buf.len() });
    }

    /// Records `begin_episode` (from the agent's telemetry).
    pub fn record_begin(&mut self, agent: &Agent) {
        self.room(self.dims.message_size(BEGIN));
        let b = &agent.telemetry().begin;
        self.ep_mode = b.mode;
        self.drawing = match self.frames {
            _ if self.scene_shapes == 0 => false,
            SceneFrames::Off => false,
            SceneFrames::FirstEval => b.mode == Mode::Eval && self.last_mode != Some(Mode::Eval),
            SceneFrames::Eval => b.mode == Mode::Eval,
            SceneFrames::All => true,
        };
        self.world_sent = false;
        self.last_mode = Some(b.mode);
        self.ep_steps = 0;
        self.ep_return = 0.0;
        self.ep_cost = 0.0;
        let start = self.buf.len();
        layout::encode_begin(&mut self.buf, b);
        self.push(self.channel, start);
    }

    /// Records an `act` and the `step` after it.
    pub fn record_step(&mut self, agent: &Agent) {
        self.room(self.dims.message_size(STEP) + json::STEP_MAX);
        let s = &agent.telemetry().step;
        self.ep_steps += 1;
        // The sums in the agent's floating-point environment, as replay computes them, whatever
        // the host's rounding mode (`episode_sums`).
        (self.ep_return, self.ep_cost) = crate::replay::episode_sums(self.ep_return, self.ep_cost, s);
        let start = self.buf.len();
        layout::encode_step(&mut self.buf, self.steps, s);
        self.push(self.channel, start);
        if self.step_metrics_of == StepMetrics::All || self.drawing {
            let start = self.buf.len();
            json::step(&mut self.buf, self.steps, self.episodes, self.ep_mode, s);
            self.push(self.step_metrics, start);
        }
        self.steps += 1;
    }

    /// Records an `update_slice` (or `update`).
    pub fn record_update(&mut self, agent: &Agent) {
        self.room(self.dims.message_size(UPDATE) + json::UPDATE_MAX);
        let start = self.buf.len();
        let u = &agent.telemetry().update;
        layout::encode_update(&mut self.buf, self.updates, u);
        self.push(self.channel, start);
        let start = self.buf.len();
        json::update(&mut self.buf, self.updates, u);
        self.push(self.update_metrics, start);
        self.updates += 1;
    }

    #[cfg(feature = "sim")]
    /// Turns the scene channel on for the episodes `frames` selects, with a buffer sized for
    /// `scene`'s number of shapes (a built-in environment's count does not change; a frame
    /// with more shapes than this is left out and counted, [`Recorder::frames_dropped`]).
    /// Allocates the scene buffer (one episode's frames) here, not on the step path.
    pub fn draw_scenes(&mut self, frames: SceneFrames, scene: &ites::sim::render::Scene) {
        self.frames = frames;
        if frames == SceneFrames::Off {
            return;
        }
        let (len, n) = (self.episode_len, scene.shapes.len().max(1));
        self.scene_shapes = n;
        // One `world` and `episode_len + 1` `agent` frames (after the begin and every step).
        let more = (len + 2) * scene::scene_max(n);
        self.buf.reserve_exact(self.buf.capacity() - self.buf.len() + more);
        self.pending.reserve_exact(self.pending.capacity() - self.pending.len() + len + 2);
    }

    #[cfg(feature = "sim")]
    /// Scene frames left out (a frame larger than the buffer sized by
    /// [`Recorder::draw_scenes`]).
    pub fn frames_dropped(&self) -> u64 {
        self.frames_dropped
    }

    #[cfg(feature = "sim")]
    /// Records the environment as it is after `begin_episode` or a `step` on the scene
    /// channel, when this episode is drawn: the `world` entity once per episode, then the
    /// `agent` entity with the subgoal (absolute, from the agent's telemetry) and its risk.
    pub fn record_scene(&mut self, agent: &Agent, scene: &ites::sim::render::Scene) {
        if !self.drawing || self.error.is_some() {
            return;
        }
        if scene.shapes.len() > self.scene_shapes {
            self.frames_dropped += 1;
            return;
        }
        self.room(2 * scene::scene_max(self.scene_shapes));
        let ns = self.steps * NS_PER_STEP;
        if !self.world_sent {
            let start = self.buf.len();
            scene::scene_update(&mut self.buf, ns, scene, false, None);
            self.push(self.scene, start);
            self.world_sent = true;
        }
        let t = agent.telemetry();
        // After `begin_episode` no step of the episode has been recorded yet.
        let (ag, sg, risk) = if self.ep_steps == 0 {
            (&t.begin.achieved_goal, &t.begin.subgoal, t.begin.subgoal_risk)
        } else {
            (&t.step.next_achieved_goal, &t.step.next_subgoal, t.step.subgoal_risk)
        };
        let subgoal = (self.hierarchical && ag.len() >= 2).then(|| ([ag[0] + sg[0], ag[1] + sg[1]], risk));
        let start = self.buf.len();
        scene::scene_update(&mut self.buf, ns, scene, true, subgoal);
        self.push(self.scene, start);
    }

    /// Records a log message (`foxglove.Log`) at the current step: evaluations, warnings.
    /// Written with the episode's messages (or at [`Recorder::finish`]); a text longer than
    /// 1 KiB is cut.
    pub fn log(&mut self, level: Level, name: &str, text: &str) {
        if self.error.is_some() {
            return;
        }
        self.room(logm::LOG_MAX);
        let start = self.buf.len();
        logm::log(&mut self.buf, self.steps * NS_PER_STEP, level, name, text);
        self.push(self.log, start);
    }

    /// Ends the episode: records its sums and the agent's digest, writes the episode's
    /// messages as one chunk and flushes the file.
    pub fn end_episode(&mut self, agent: &Agent, success: bool) -> Result<(), RecordError> {
        self.room(self.dims.message_size(END) + json::EPISODE_MAX);
        let e = EndRecord {
            index: self.episodes,
            mode: self.ep_mode,
            steps: self.ep_steps,
            ret: self.ep_return,
            cost: self.ep_cost,
            success,
            digest: agent.digest(),
        };
        let start = self.buf.len();
        layout::encode_end(&mut self.buf, &e);
        self.push(self.channel, start);
        let start = self.buf.len();
        json::episode(&mut self.buf, &e, agent.lambda(), agent.total_steps());
        self.push(self.episode_metrics, start);
        self.episodes += 1;
        self.spill();
        if let (None, Some(w)) = (&self.error, &mut self.mcap)
            && let Err(e) = w.flush()
        {
            self.error = Some(crate::describe(&e));
        }
        self.check()
    }

    fn check(&self) -> Result<(), RecordError> {
        match &self.error {
            Some(e) => Err(RecordError::Write(e.clone())),
            None => Ok(()),
        }
    }

    /// Writes what is left and the summary, and closes the file; returns the underlying writer.
    /// Messages after the last episode end are written too (a reader replays only complete
    /// episodes).
    pub fn finish(mut self) -> Result<W, RecordError> {
        self.spill();
        self.check()?;
        let mut w = self.mcap.take().expect("finish once");
        w.finish().map_err(write_err)?;
        Ok(w.into_inner())
    }
}

#[cfg(feature = "sim")]
impl<W: Write + Seek> RunObserver for Recorder<W> {
    fn env(&mut self, agent: &Agent, env: &dyn Env) {
        if self.drawing {
            // `scene` builds its list of shapes (an allocation in the host loop, outside the
            // agent's calls; only for drawn episodes).
            self.record_scene(agent, &env.scene());
        }
    }
}

impl<W: Write + Seek> Observer for Recorder<W> {
    fn begin(&mut self, agent: &Agent) {
        self.record_begin(agent);
    }
    fn step(&mut self, agent: &Agent) {
        self.record_step(agent);
    }
    fn update(&mut self, agent: &Agent) {
        self.record_update(agent);
    }
    fn end_episode(&mut self, agent: &Agent, success: bool) {
        // The error is kept; the host asks for it with `error`.
        let _ = Recorder::end_episode(self, agent, success);
    }
}
