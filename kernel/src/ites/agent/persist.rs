//! The agent's checkpoints and policies (`docs/checkpoints.md`).
//!
//! A checkpoint holds the whole agent, section by part: `AGNT` (seed, random streams, cost
//! window, phase, counters, the episode and manager segment in progress), `MNGR`, `CTRL`,
//! `COST`, `WRLD`, `ADJC` (each present when the configuration has the part), after `CONF`
//! (the configuration's canonical text). A host may add sections of its own. A policy holds
//! what acting and `safety` need: `PCTL` (the controller's actor and its safety stream),
//! `PMGR`, `PCOS`, `PWRL` (the manager's actor, the cost model's network, the world model's
//! members, scaler and elites).

use super::{Agent, Counters, Episode, Mode, Phase, Plan, Stage, Streams};
use crate::ites::checkpoint::{self, CONFIG, File, Kind, SectionWriter, Tag};
use crate::ites::config::{Config, WmSchedule};
use crate::ites::error::{CheckpointErrorKind as K, Error};
use crate::math::persist::{Persist, PersistError, Reader, Writer};

const AGENT: Tag = *b"AGNT";
const MANAGER: Tag = *b"MNGR";
const CONTROLLER: Tag = *b"CTRL";
const COST_MODEL: Tag = *b"COST";
const WORLD_MODEL: Tag = *b"WRLD";
const ADJACENCY: Tag = *b"ADJC";
const P_CONTROLLER: Tag = *b"PCTL";
const P_MANAGER: Tag = *b"PMGR";
const P_COST_MODEL: Tag = *b"PCOS";
const P_WORLD_MODEL: Tag = *b"PWRL";

/// The tags the agent writes; a host's own sections must use others.
pub const AGENT_TAGS: [Tag; 11] = [
    CONFIG,
    AGENT,
    MANAGER,
    CONTROLLER,
    COST_MODEL,
    WORLD_MODEL,
    ADJACENCY,
    P_CONTROLLER,
    P_MANAGER,
    P_COST_MODEL,
    P_WORLD_MODEL,
];

impl Persist for Mode {
    fn save(&self, w: &mut Writer<'_>) {
        w.u8(*self as u8);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        let m = match r.u8()? {
            0 => Mode::Train,
            1 => Mode::Eval,
            _ => return Err(r.error("an unknown episode mode")),
        };
        r.set(self, m);
        Ok(())
    }
}

impl Persist for Phase {
    fn save(&self, w: &mut Writer<'_>) {
        w.u8(*self as u8);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        let p = match r.u8()? {
            0 => Phase::WarmUp,
            1 => Phase::Learning,
            _ => return Err(r.error("an unknown training phase")),
        };
        r.set(self, p);
        Ok(())
    }
}

crate::persist_fields!(Streams {
    explore_random,
    explore_manager,
    explore_controller,
    manager,
    controller,
    cost_model,
    world_split,
    world_shuffle,
    adjacency,
});

crate::persist_fields!(Counters { total_steps, episodes, steps_since_manager, steps_since_eval });

crate::persist_fields!(Episode {
    mode,
    in_episode,
    awaiting_step,
    update_pending,
    new_subgoal,
    s,
    ag,
    g,
    sg,
    a,
    seg_s,
    seg_ag,
    seg_g,
    seg_sg,
    seg_reward,
    seg_cost,
    seg_steps,
    episode_steps,
    episode_cost,
    steps_since_subgoal,
});

fn corrupt(tag: Tag, e: PersistError) -> Error {
    Error::Checkpoint { kind: K::Corrupt, message: format!("section {}: {e}", checkpoint::tag_name(&tag)) }
}

/// A host's section: its tag and bytes.
pub type HostSection<'a> = (Tag, &'a [u8]);

impl Agent {
    /// The agent's own state (the `AGNT` section).
    fn save_core(&self, w: &mut Writer<'_>) {
        w.u64(self.seed);
        self.rng.save(w);
        self.cost_window.save(w);
        self.phase.save(w);
        self.counters.save(w);
        self.ep.save(w);
    }

    fn load_core(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        let seed = r.u64()?;
        r.set(&mut self.seed, seed);
        self.rng.load(r)?;
        self.cost_window.load(r)?;
        self.phase.load(r)?;
        self.counters.load(r)?;
        self.ep.load(r)
    }

    /// The state sections (tag, part present) in file order.
    fn state_tags(&self) -> [(Tag, bool); 6] {
        [
            (AGENT, true),
            (MANAGER, self.manager.is_some()),
            (CONTROLLER, true),
            (COST_MODEL, self.cost_model.is_some()),
            (WORLD_MODEL, self.world_model.is_some()),
            (ADJACENCY, self.adjacency.is_some()),
        ]
    }

    fn save_state_section(&self, tag: Tag, w: &mut Writer<'_>) {
        match tag {
            AGENT => self.save_core(w),
            MANAGER => self.manager.as_ref().map_or((), |m| m.save(w)),
            CONTROLLER => self.controller.save(w),
            COST_MODEL => self.cost_model.as_ref().map_or((), |c| c.save(w)),
            WORLD_MODEL => self.world_model.as_ref().map_or((), |m| m.save(w)),
            ADJACENCY => self.adjacency.as_ref().map_or((), |a| a.save(w)),
            _ => {}
        }
    }

    fn load_state_section(&mut self, tag: Tag, r: &mut Reader<'_>) -> Result<(), PersistError> {
        match tag {
            AGENT => self.load_core(r),
            MANAGER => self.manager.as_mut().map_or(Ok(()), |m| m.load(r)),
            CONTROLLER => self.controller.load(r),
            COST_MODEL => self.cost_model.as_mut().map_or(Ok(()), |c| c.load(r)),
            WORLD_MODEL => self.world_model.as_mut().map_or(Ok(()), |m| m.load(r)),
            ADJACENCY => self.adjacency.as_mut().map_or(Ok(()), |a| a.load(r)),
            _ => Ok(()),
        }
    }

    fn check_saveable(&self, what: &'static str) -> Result<(), Error> {
        if self.policy_only {
            return Err(Error::State(
                "a policy agent holds only what acting needs; it cannot be checkpointed",
            ));
        }
        if self.plan.stage != Stage::Idle {
            return Err(Error::State(what));
        }
        Ok(())
    }

    fn check_host_sections(extra: &[HostSection<'_>]) -> Result<(), Error> {
        for (tag, _) in extra {
            if AGENT_TAGS.contains(tag) {
                return Err(Error::InvalidArgument {
                    what: "extra section",
                    message: "its tag is one the agent writes",
                });
            }
        }
        Ok(())
    }

    /// Runs `f` with the sections of this agent's checkpoint plus the host's `extra`.
    fn with_checkpoint_sections<T>(
        &self,
        text: &str,
        extra: &[HostSection<'_>],
        f: impl FnOnce(&[SectionWriter<'_>]) -> T,
    ) -> T {
        let conf = |w: &mut Writer<'_>| w.bytes(text.as_bytes());
        let parts = self.state_tags();
        let writers: [_; 6] = core::array::from_fn(|i| {
            let tag = parts[i].0;
            move |w: &mut Writer<'_>| self.save_state_section(tag, w)
        });
        let mut list: Vec<SectionWriter<'_>> = Vec::with_capacity(1 + parts.len() + extra.len());
        list.push(SectionWriter { tag: CONFIG, write: &conf });
        for (i, (tag, present)) in parts.iter().enumerate() {
            if *present {
                list.push(SectionWriter { tag: *tag, write: &writers[i] });
            }
        }
        let host: Vec<_> = extra.iter().map(|(_, b)| move |w: &mut Writer<'_>| w.bytes(b)).collect();
        for ((tag, _), write) in extra.iter().zip(&host) {
            list.push(SectionWriter { tag: *tag, write });
        }
        f(&list)
    }

    /// Bytes of this agent's checkpoint with the host's `extra` sections.
    pub fn checkpoint_size(&self, extra: &[HostSection<'_>]) -> Result<usize, Error> {
        self.check_saveable("checkpoint_size: an update is in progress; finish it first")?;
        Agent::check_host_sections(extra)?;
        let text = self.cfg.to_text();
        Ok(self.with_checkpoint_sections(&text, extra, checkpoint::file_size))
    }

    /// Writes the whole agent (and the host's `extra` sections) into `out`; returns the
    /// bytes written. Not while an update is unfinished ([`Agent::update_slice`]).
    pub fn save_checkpoint_into(&self, extra: &[HostSection<'_>], out: &mut [u8]) -> Result<usize, Error> {
        self.check_saveable("save_checkpoint: an update is in progress; finish it first")?;
        Agent::check_host_sections(extra)?;
        let text = self.cfg.to_text();
        let hash = self.cfg.text_hash();
        self.with_checkpoint_sections(&text, extra, |s| checkpoint::write(Kind::Checkpoint, hash, s, out))
    }

    /// [`Agent::save_checkpoint_into`] a new vector.
    pub fn save_checkpoint(&self, extra: &[HostSection<'_>]) -> Result<Vec<u8>, Error> {
        self.check_saveable("save_checkpoint: an update is in progress; finish it first")?;
        Agent::check_host_sections(extra)?;
        let text = self.cfg.to_text();
        let hash = self.cfg.text_hash();
        self.with_checkpoint_sections(&text, extra, |s| checkpoint::write_vec(Kind::Checkpoint, hash, s))
    }

    /// Reads every state section of `file` in a checking pass, then (only if all of them
    /// pass) in an applying pass.
    fn load_state(&mut self, file: &File<'_>) -> Result<(), Error> {
        for apply in [false, true] {
            for (tag, present) in self.state_tags() {
                let data = file.section(tag);
                match (present, data) {
                    (true, None) => {
                        let m = format!(
                            "no {} section, which this configuration needs",
                            checkpoint::tag_name(&tag)
                        );
                        return Err(Error::Checkpoint { kind: K::Corrupt, message: m });
                    }
                    (false, Some(_)) => {
                        let m = format!(
                            "a {} section this configuration has no part for",
                            checkpoint::tag_name(&tag)
                        );
                        return Err(Error::Checkpoint { kind: K::Corrupt, message: m });
                    }
                    (false, None) => continue,
                    (true, Some(d)) => {
                        let mut r = if apply { Reader::apply(d) } else { Reader::check(d) };
                        self.load_state_section(tag, &mut r)
                            .and_then(|_| r.finish())
                            .map_err(|e| corrupt(tag, e))?;
                    }
                }
            }
        }
        self.plan = Plan::idle();
        Ok(())
    }

    /// Loads a checkpoint written by an agent of the same configuration. Every check (format,
    /// CRCs, configuration, every section's layout) runs before anything is changed: on an
    /// error the agent is as it was. Not while an update is unfinished.
    pub fn load_checkpoint(&mut self, bytes: &[u8]) -> Result<(), Error> {
        if self.plan.stage != Stage::Idle {
            return Err(Error::State("load_checkpoint: an update is in progress; finish it first"));
        }
        let file = checkpoint::parse(bytes)?;
        file.expect(Kind::Checkpoint)?;
        let cfg = file.config()?;
        if self.policy_only || cfg != self.cfg {
            return Err(Error::Checkpoint {
                kind: K::ConfigMismatch,
                message: "the checkpoint was written with another configuration than this agent's".into(),
            });
        }
        self.load_state(&file)
    }

    /// A new agent from a checkpoint (its configuration is the file's).
    pub fn from_checkpoint(bytes: &[u8]) -> Result<Agent, Error> {
        Agent::from_checkpoint_with(bytes, Agent::new)
    }

    /// [`Agent::from_checkpoint`] without the memory reservation of [`Agent::new`] (for an
    /// agent built inside a caller-provided block, as [`Agent::new_reserved`]).
    pub fn from_checkpoint_reserved(bytes: &[u8]) -> Result<Agent, Error> {
        Agent::from_checkpoint_with(bytes, Agent::new_reserved)
    }

    fn from_checkpoint_with(
        bytes: &[u8],
        make: fn(&Config, u64) -> Result<Agent, Error>,
    ) -> Result<Agent, Error> {
        let file = checkpoint::parse(bytes)?;
        file.expect(Kind::Checkpoint)?;
        let cfg = file.config()?;
        let mut agent = make(&cfg, 0)?;
        agent.load_state(&file)?;
        Ok(agent)
    }

    /// The configuration a checkpoint or policy file was written with.
    pub fn file_config(bytes: &[u8]) -> Result<(Kind, Config), Error> {
        let file = checkpoint::parse(bytes)?;
        Ok((file.kind, file.config()?))
    }

    /// The policy sections (tag, part present) in file order.
    fn policy_tags(&self) -> [(Tag, bool); 4] {
        [
            (P_CONTROLLER, true),
            (P_MANAGER, self.manager.is_some()),
            (P_COST_MODEL, self.cost_model.is_some()),
            (P_WORLD_MODEL, self.world_model.is_some()),
        ]
    }

    fn save_policy_section(&self, tag: Tag, w: &mut Writer<'_>) {
        match tag {
            P_CONTROLLER => self.controller.save_policy(w),
            P_MANAGER => self.manager.as_ref().map_or((), |m| m.save_policy(w)),
            P_COST_MODEL => self.cost_model.as_ref().map_or((), |c| c.save_policy(w)),
            P_WORLD_MODEL => self.world_model.as_ref().map_or((), |m| m.save_policy(w)),
            _ => {}
        }
    }

    fn load_policy_section(&mut self, tag: Tag, r: &mut Reader<'_>) -> Result<(), PersistError> {
        match tag {
            P_CONTROLLER => self.controller.load_policy(r),
            P_MANAGER => self.manager.as_mut().map_or(Ok(()), |m| m.load_policy(r)),
            P_COST_MODEL => self.cost_model.as_mut().map_or(Ok(()), |c| c.load_policy(r)),
            P_WORLD_MODEL => self.world_model.as_mut().map_or(Ok(()), |m| m.load_policy(r)),
            _ => Ok(()),
        }
    }

    /// Writes a policy for deployment: the networks acting and [`Agent::safety`] need, with
    /// the configuration the agent was trained with. An agent made from it
    /// ([`Agent::from_policy`]) acts in evaluation episodes and answers `safety` bit for bit
    /// as this one, and refuses to train.
    pub fn save_policy(&self) -> Result<Vec<u8>, Error> {
        let text = self.source_config().to_text();
        let hash = self.source_config().text_hash();
        let conf = |w: &mut Writer<'_>| w.bytes(text.as_bytes());
        let parts = self.policy_tags();
        let writers: [_; 4] = core::array::from_fn(|i| {
            let tag = parts[i].0;
            move |w: &mut Writer<'_>| self.save_policy_section(tag, w)
        });
        let mut list = vec![SectionWriter { tag: CONFIG, write: &conf }];
        for (i, (tag, present)) in parts.iter().enumerate() {
            if *present {
                list.push(SectionWriter { tag: *tag, write: &writers[i] });
            }
        }
        checkpoint::write_vec(Kind::Policy, hash, &list)
    }

    /// The configuration a policy agent is built with: the trained configuration with every
    /// buffer and batch at its smallest (it stores nothing and trains nothing; acting and
    /// `safety` use one row, whose bits do not depend on the batch capacity).
    pub fn policy_config(cfg: &Config) -> Config {
        let mut c = cfg.clone();
        c.manager.td3.batch = 1;
        c.controller.td3.batch = 1;
        c.cost_model.batch = 1;
        c.world_model.batch = 1;
        c.adjacency.batch = 1;
        c.manager.td3.buffer_capacity = 1;
        c.controller.td3.buffer_capacity = 1;
        c.cost_model.capacity = 1;
        c.world_model.capacity = 2;
        if let WmSchedule::Budget { samples, .. } = &mut c.world_model.schedule {
            *samples = 2;
        }
        c.adjacency.max_cells = 2;
        c.adjacency.trajectory_capacity = 1;
        c
    }

    /// An agent from a policy file ([`Agent::save_policy`]): it runs evaluation episodes and
    /// answers [`Agent::safety`]; training episodes and updates are refused.
    pub fn from_policy(bytes: &[u8]) -> Result<Agent, Error> {
        Agent::from_policy_with(bytes, Agent::new)
    }

    /// [`Agent::from_policy`] without the memory reservation of [`Agent::new`] (for an agent
    /// built inside a caller-provided block; it needs [`Agent::policy_memory_bytes`]).
    pub fn from_policy_reserved(bytes: &[u8]) -> Result<Agent, Error> {
        Agent::from_policy_with(bytes, Agent::new_reserved)
    }

    /// Heap bytes an agent made from a policy of the trained configuration `source` holds.
    pub fn policy_memory_bytes(source: &Config) -> usize {
        Agent::memory_bytes(&Agent::policy_config(source)) + size_of::<Config>() + source.heap_bytes()
    }

    fn from_policy_with(
        bytes: &[u8],
        make: fn(&Config, u64) -> Result<Agent, Error>,
    ) -> Result<Agent, Error> {
        let file = checkpoint::parse(bytes)?;
        file.expect(Kind::Policy)?;
        let source = file.config()?;
        let mut agent = make(&Agent::policy_config(&source), 0)?;
        agent.load_policy_sections(&file)?;
        agent.policy_only = true;
        agent.source = Some(Box::new(source));
        Ok(agent)
    }

    fn load_policy_sections(&mut self, file: &File<'_>) -> Result<(), Error> {
        for apply in [false, true] {
            for (tag, present) in self.policy_tags() {
                let Some(d) = file.section(tag).filter(|_| present) else {
                    if present || file.section(tag).is_some() {
                        let m = format!(
                            "the {} section does not match the configuration",
                            checkpoint::tag_name(&tag)
                        );
                        return Err(Error::Checkpoint { kind: K::Corrupt, message: m });
                    }
                    continue;
                };
                let mut r = if apply { Reader::apply(d) } else { Reader::check(d) };
                self.load_policy_section(tag, &mut r)
                    .and_then(|_| r.finish())
                    .map_err(|e| corrupt(tag, e))?;
            }
        }
        Ok(())
    }

    /// Whether this agent was made from a policy file (it cannot train).
    pub fn is_policy(&self) -> bool {
        self.policy_only
    }

    /// The configuration the agent's networks were trained with: its own, or for a policy
    /// agent the one in the policy file (the agent itself runs with its buffers shrunk,
    /// [`Agent::policy_config`]).
    pub fn source_config(&self) -> &Config {
        self.source.as_deref().unwrap_or(&self.cfg)
    }
}

/// The update guard (`docs/agent-design.md`, "Update guard"): before an episode-end update
/// trains anything, the state it can change (everything but the replay rings, which an update
/// only reads) is copied into a buffer sized at creation; when the update is finished its
/// losses and that state are checked for NaN and infinities, and if one is found the copy is
/// restored.
impl Agent {
    fn save_light(&self, w: &mut Writer<'_>) {
        self.save_core(w);
        for (tag, present) in self.state_tags().into_iter().skip(1) {
            if present {
                self.save_state_section(tag, w);
            }
        }
    }

    fn load_light(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        self.load_core(r)?;
        for (tag, present) in self.state_tags().into_iter().skip(1) {
            if present {
                self.load_state_section(tag, r)?;
            }
        }
        r.finish()
    }

    /// Copies the state an update can change into the guard's buffer.
    pub(super) fn guard_snapshot(&mut self) {
        let mut buf = core::mem::take(&mut self.guard);
        let mut w = Writer::new(&mut buf).skipping_bulk();
        self.save_light(&mut w);
        debug_assert!(!w.overflowed() && w.len() == buf.len(), "the guard's buffer is sized exactly");
        self.guard = buf;
    }

    /// Whether any weight, moment or other float of the state an update changes is NaN or
    /// infinite.
    pub(super) fn state_non_finite(&self) -> bool {
        let mut w = Writer::finite_checker().skipping_bulk();
        self.save_light(&mut w);
        w.found_non_finite()
    }

    /// Restores the state copied by [`Agent::guard_snapshot`].
    pub(super) fn guard_restore(&mut self) {
        let buf = core::mem::take(&mut self.guard);
        let restored = self.load_light(&mut Reader::apply(&buf).skipping_bulk());
        debug_assert!(restored.is_ok(), "the guard's snapshot reads back");
        self.guard = buf;
    }

    /// Bytes of the guard's buffer for `cfg`, computed without building anything.
    pub fn guard_bytes(cfg: &Config) -> usize {
        use crate::ites::adjacency::Adjacency;
        use crate::ites::controller::Controller;
        use crate::ites::cost_model::CostModel;
        use crate::ites::manager::Manager;
        use crate::ites::world_model::WorldModel;
        use crate::math::persist::{RNG_BYTES, slice_bytes};
        let sw = cfg.switches();
        let t = &cfg.task;
        let (o, g, a) = (t.obs_dim, t.goal_dim, t.action_dim);
        let episode = 5 + 2 * slice_bytes(o, 4) + 6 * slice_bytes(g, 4) + slice_bytes(a, 4) + 4 + 4 + 8 * 4;
        let core = 8 + 9 * RNG_BYTES + crate::rl::CostWindow::PERSIST_BYTES + 1 + 4 * 8 + episode;
        let mut b = core + Controller::persist_bytes(cfg, true, 0);
        if sw.hierarchical {
            b += Manager::persist_bytes(cfg, true, 0);
        }
        if sw.cost_model {
            b += CostModel::persist_bytes(&cfg.cost_model, g, o, t.episode_len, true, 0);
        }
        if sw.world_model {
            b += WorldModel::persist_bytes(&cfg.world_model, o, a, true, 0);
        }
        if sw.adjacency {
            b += Adjacency::persist_bytes(&cfg.adjacency, g);
        }
        b
    }

    /// The bytes the guard's snapshot of this agent takes (what [`Agent::guard_bytes`]
    /// predicts), counted.
    pub fn guard_bytes_counted(&self) -> usize {
        let mut w = Writer::counter().skipping_bulk();
        self.save_light(&mut w);
        w.len()
    }
}
