//! The bits of the `ites.step.v1` channel: every message is a 4-byte ASCII tag and then its
//! fields in the order of [`BEGIN`], [`STEP`], [`UPDATE`] and [`END`], little-endian, no
//! padding. `O`, `G` and `A` are the task's observation, goal and action sizes (from the
//! recorded configuration); a `bool` is one byte, 0 or 1; a mode is one byte, 0 train, 1 eval.

use ites::ites::agent::{Mode, UpdateReport};
use ites::ites::telemetry::{BeginRecord, StepRecord, UpdateRecord};

use crate::RecordError;

pub const TAG_BEGIN: [u8; 4] = *b"BEGN";
pub const TAG_STEP: [u8; 4] = *b"STEP";
pub const TAG_UPDATE: [u8; 4] = *b"UPDT";
pub const TAG_END: [u8; 4] = *b"EPND";

/// A field's type: a scalar, or `f32` × a task size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ty {
    U8,
    U32,
    U64,
    F32,
    F64,
    /// `f32` × the observation size.
    Obs,
    /// `f32` × the goal size.
    Goal,
    /// `f32` × the action size.
    Action,
}

/// A field: its name, its type, and whether replay feeds it to the agent (`true`) or
/// compares it with what the agent produces (`false`).
pub type Field = (&'static str, Ty, bool);

/// `BEGN`: one `begin_episode` (inputs, then the subgoal it proposed).
pub const BEGIN: &[Field] = &[
    ("mode", Ty::U8, true),
    ("obs", Ty::Obs, true),
    ("achieved_goal", Ty::Goal, true),
    ("goal", Ty::Goal, true),
    ("subgoal", Ty::Goal, false),
    ("subgoal_risk", Ty::F32, false),
];

/// `STEP`: one `act` and the `step` after it.
pub const STEP: &[Field] = &[
    ("index", Ty::U64, true),
    ("obs", Ty::Obs, true),
    ("achieved_goal", Ty::Goal, true),
    ("goal", Ty::Goal, true),
    ("reward", Ty::F32, true),
    ("cost", Ty::F32, true),
    ("next_obs", Ty::Obs, true),
    ("next_achieved_goal", Ty::Goal, true),
    ("done", Ty::U8, true),
    ("action", Ty::Action, false),
    ("subgoal", Ty::Goal, false),
    ("new_subgoal", Ty::U8, false),
    ("warm_up", Ty::U8, false),
    ("next_subgoal", Ty::Goal, false),
    ("subgoal_risk", Ty::F32, false),
    ("lambda", Ty::F64, false),
    ("total_steps", Ty::U64, false),
    ("episode_steps", Ty::U64, false),
];

/// `UPDT`: one `update_slice(max_units)` and its report.
pub const UPDATE: &[Field] = &[
    ("index", Ty::U64, true),
    ("max_units", Ty::U64, true),
    ("warm_up", Ty::U8, false),
    ("pretrain_rounds", Ty::U32, false),
    ("cost_model_iterations", Ty::U32, false),
    ("cost_model_loss", Ty::F32, false),
    ("world_model_trained", Ty::U8, false),
    ("world_model_epochs", Ty::U32, false),
    ("world_model_holdout_mse", Ty::F32, false),
    ("controller_iterations", Ty::U32, false),
    ("controller_critic_loss", Ty::F32, false),
    ("controller_actor_loss", Ty::F32, false),
    ("imagined_safety", Ty::F32, false),
    ("manager_iterations", Ty::U32, false),
    ("manager_critic_loss", Ty::F32, false),
    ("manager_actor_loss", Ty::F32, false),
    ("adjacency_trained", Ty::U8, false),
    ("adjacency_loss", Ty::F32, false),
    ("lambda", Ty::F64, false),
    ("eval_due", Ty::U8, false),
    ("ran", Ty::U8, false),
    ("finished", Ty::U8, false),
    ("units", Ty::U64, false),
    ("units_left", Ty::U64, false),
    ("total_steps", Ty::U64, false),
    ("episodes", Ty::U64, false),
];

/// `EPND`: an episode's end (after its update for a training episode). `success` is the
/// host's and is not checked by replay; `steps`, `return` and `cost` are sums of the
/// episode's `STEP` inputs; `digest` is [`ites::ites::Agent::digest`] at that point.
pub const END: &[Field] = &[
    ("index", Ty::U64, true),
    ("mode", Ty::U8, true),
    ("steps", Ty::U64, true),
    ("return", Ty::F64, true),
    ("cost", Ty::F64, true),
    ("success", Ty::U8, true),
    ("digest", Ty::U64, false),
];

/// The task sizes a layout is instantiated with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    pub obs: usize,
    pub goal: usize,
    pub action: usize,
}

impl Dims {
    pub fn of(t: &ites::ites::Task) -> Dims {
        Dims { obs: t.obs_dim, goal: t.goal_dim, action: t.action_dim }
    }

    pub fn size_of(&self, ty: Ty) -> usize {
        match ty {
            Ty::U8 => 1,
            Ty::U32 | Ty::F32 => 4,
            Ty::U64 | Ty::F64 => 8,
            Ty::Obs => 4 * self.obs,
            Ty::Goal => 4 * self.goal,
            Ty::Action => 4 * self.action,
        }
    }

    /// Bytes of a message of `fields`, tag included.
    pub fn message_size(&self, fields: &[Field]) -> usize {
        4 + fields.iter().map(|f| self.size_of(f.1)).sum::<usize>()
    }

    /// The offset of field `name` in a message of `fields` (from the start of the message,
    /// tag included).
    pub fn offset(&self, fields: &[Field], name: &str) -> Option<usize> {
        let mut at = 4;
        for f in fields {
            if f.0 == name {
                return Some(at);
            }
            at += self.size_of(f.1);
        }
        None
    }
}

/// Appends little-endian bits to a buffer (within its capacity: no allocation).
struct Put<'a>(&'a mut Vec<u8>);

impl Put<'_> {
    fn b(&mut self, v: &[u8]) {
        self.0.extend_from_slice(v);
    }
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn flag(&mut self, v: bool) {
        self.0.push(v as u8);
    }
    fn u32(&mut self, v: u32) {
        self.b(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.b(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.b(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.b(&v.to_le_bytes());
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.f32(*x);
        }
    }
}

fn mode_byte(m: Mode) -> u8 {
    match m {
        Mode::Train => 0,
        Mode::Eval => 1,
    }
}

pub fn encode_begin(out: &mut Vec<u8>, r: &BeginRecord) {
    let mut p = Put(out);
    p.b(&TAG_BEGIN);
    p.u8(mode_byte(r.mode));
    p.f32s(&r.obs);
    p.f32s(&r.achieved_goal);
    p.f32s(&r.goal);
    p.f32s(&r.subgoal);
    p.f32(r.subgoal_risk);
}

pub fn encode_step(out: &mut Vec<u8>, index: u64, r: &StepRecord) {
    let mut p = Put(out);
    p.b(&TAG_STEP);
    p.u64(index);
    p.f32s(&r.obs);
    p.f32s(&r.achieved_goal);
    p.f32s(&r.goal);
    p.f32(r.reward);
    p.f32(r.cost);
    p.f32s(&r.next_obs);
    p.f32s(&r.next_achieved_goal);
    p.flag(r.done);
    p.f32s(&r.action);
    p.f32s(&r.subgoal);
    p.flag(r.new_subgoal);
    p.flag(r.warm_up);
    p.f32s(&r.next_subgoal);
    p.f32(r.subgoal_risk);
    p.f64(r.lambda);
    p.u64(r.total_steps);
    p.u64(r.episode_steps);
}

pub fn encode_update(out: &mut Vec<u8>, index: u64, u: &UpdateRecord) {
    let mut p = Put(out);
    let r = &u.report;
    p.b(&TAG_UPDATE);
    p.u64(index);
    p.u64(u.max_units);
    p.flag(r.warm_up);
    p.u32(r.pretrain_rounds);
    p.u32(r.cost_model_iterations);
    p.f32(r.cost_model_loss);
    p.flag(r.world_model_trained);
    p.u32(r.world_model_epochs);
    p.f32(r.world_model_holdout_mse);
    p.u32(r.controller_iterations);
    p.f32(r.controller_critic_loss);
    p.f32(r.controller_actor_loss);
    p.f32(r.imagined_safety);
    p.u32(r.manager_iterations);
    p.f32(r.manager_critic_loss);
    p.f32(r.manager_actor_loss);
    p.flag(r.adjacency_trained);
    p.f32(r.adjacency_loss);
    p.f64(r.lambda);
    p.flag(r.eval_due);
    p.flag(r.ran);
    p.flag(r.finished);
    p.u64(r.units);
    p.u64(r.units_left);
    p.u64(r.total_steps);
    p.u64(r.episodes);
}

/// An episode's end (`EPND`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EndRecord {
    pub index: u64,
    pub mode: Mode,
    pub steps: u64,
    pub ret: f64,
    pub cost: f64,
    pub success: bool,
    pub digest: u64,
}

pub fn encode_end(out: &mut Vec<u8>, e: &EndRecord) {
    let mut p = Put(out);
    p.b(&TAG_END);
    p.u64(e.index);
    p.u8(mode_byte(e.mode));
    p.u64(e.steps);
    p.f64(e.ret);
    p.f64(e.cost);
    p.flag(e.success);
    p.u64(e.digest);
}

/// A decoded message of the channel.
#[derive(Clone, Debug, PartialEq)]
pub enum Message {
    Begin(BeginRecord),
    Step(u64, StepRecord),
    Update(u64, UpdateRecord),
    End(EndRecord),
}

/// Reads fields in order, checking the length.
struct Get<'a> {
    b: &'a [u8],
    what: &'static str,
}

impl Get<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], RecordError> {
        if self.b.len() < N {
            return Err(RecordError::Corrupt(format!("a {} message is too short", self.what)));
        }
        let (h, t) = self.b.split_at(N);
        self.b = t;
        Ok(h.try_into().expect("N bytes"))
    }
    fn u8(&mut self) -> Result<u8, RecordError> {
        Ok(self.take::<1>()?[0])
    }
    fn flag(&mut self, name: &str) -> Result<bool, RecordError> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(RecordError::Corrupt(format!("{} message: {name} is {v}, not 0 or 1", self.what))),
        }
    }
    fn mode(&mut self) -> Result<Mode, RecordError> {
        match self.u8()? {
            0 => Ok(Mode::Train),
            1 => Ok(Mode::Eval),
            v => Err(RecordError::Corrupt(format!("{} message: mode {v}", self.what))),
        }
    }
    fn u32(&mut self) -> Result<u32, RecordError> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn u64(&mut self) -> Result<u64, RecordError> {
        Ok(u64::from_le_bytes(self.take()?))
    }
    fn f32(&mut self) -> Result<f32, RecordError> {
        Ok(f32::from_le_bytes(self.take()?))
    }
    fn f64(&mut self) -> Result<f64, RecordError> {
        Ok(f64::from_le_bytes(self.take()?))
    }
    fn f32s(&mut self, n: usize) -> Result<Vec<f32>, RecordError> {
        // The length first: the vector is sized by what the message holds, never by `n`
        // alone (the sizes come from the recorded configuration).
        if self.b.len() / 4 < n {
            return Err(RecordError::Corrupt(format!("a {} message is too short", self.what)));
        }
        (0..n).map(|_| self.f32()).collect()
    }
    fn end(self) -> Result<(), RecordError> {
        if self.b.is_empty() {
            Ok(())
        } else {
            Err(RecordError::Corrupt(format!("a {} message is too long", self.what)))
        }
    }
}

/// Decodes one message of the channel.
pub fn decode(d: &Dims, bytes: &[u8]) -> Result<Message, RecordError> {
    if bytes.len() < 4 {
        return Err(RecordError::Corrupt("a message shorter than its tag".into()));
    }
    let (tag, rest) = bytes.split_at(4);
    let (o, g, a) = (d.obs, d.goal, d.action);
    match <[u8; 4]>::try_from(tag).expect("4 bytes") {
        TAG_BEGIN => {
            let mut r = Get { b: rest, what: "BEGN" };
            let m = Message::Begin(BeginRecord {
                mode: r.mode()?,
                obs: r.f32s(o)?,
                achieved_goal: r.f32s(g)?,
                goal: r.f32s(g)?,
                subgoal: r.f32s(g)?,
                subgoal_risk: r.f32()?,
            });
            r.end()?;
            Ok(m)
        }
        TAG_STEP => {
            let mut r = Get { b: rest, what: "STEP" };
            let index = r.u64()?;
            let s = StepRecord {
                mode: Mode::Train,
                obs: r.f32s(o)?,
                achieved_goal: r.f32s(g)?,
                goal: r.f32s(g)?,
                reward: r.f32()?,
                cost: r.f32()?,
                next_obs: r.f32s(o)?,
                next_achieved_goal: r.f32s(g)?,
                done: r.flag("done")?,
                action: r.f32s(a)?,
                subgoal: r.f32s(g)?,
                new_subgoal: r.flag("new_subgoal")?,
                warm_up: r.flag("warm_up")?,
                next_subgoal: r.f32s(g)?,
                subgoal_risk: r.f32()?,
                lambda: r.f64()?,
                total_steps: r.u64()?,
                episode_steps: r.u64()?,
            };
            r.end()?;
            Ok(Message::Step(index, s))
        }
        TAG_UPDATE => {
            let mut r = Get { b: rest, what: "UPDT" };
            let index = r.u64()?;
            let max_units = r.u64()?;
            let report = UpdateReport {
                warm_up: r.flag("warm_up")?,
                pretrain_rounds: r.u32()?,
                cost_model_iterations: r.u32()?,
                cost_model_loss: r.f32()?,
                world_model_trained: r.flag("world_model_trained")?,
                world_model_epochs: r.u32()?,
                world_model_holdout_mse: r.f32()?,
                controller_iterations: r.u32()?,
                controller_critic_loss: r.f32()?,
                controller_actor_loss: r.f32()?,
                imagined_safety: r.f32()?,
                manager_iterations: r.u32()?,
                manager_critic_loss: r.f32()?,
                manager_actor_loss: r.f32()?,
                adjacency_trained: r.flag("adjacency_trained")?,
                adjacency_loss: r.f32()?,
                lambda: r.f64()?,
                eval_due: r.flag("eval_due")?,
                ran: r.flag("ran")?,
                finished: r.flag("finished")?,
                units: r.u64()?,
                units_left: r.u64()?,
                total_steps: r.u64()?,
                episodes: r.u64()?,
            };
            r.end()?;
            Ok(Message::Update(index, UpdateRecord { max_units, report }))
        }
        TAG_END => {
            let mut r = Get { b: rest, what: "EPND" };
            let e = EndRecord {
                index: r.u64()?,
                mode: r.mode()?,
                steps: r.u64()?,
                ret: r.f64()?,
                cost: r.f64()?,
                success: r.flag("success")?,
                digest: r.u64()?,
            };
            r.end()?;
            Ok(Message::End(e))
        }
        t => Err(RecordError::Corrupt(format!("unknown message tag {:?}", String::from_utf8_lossy(&t)))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_match_the_encoders() {
        let d = Dims { obs: 5, goal: 2, action: 3 };
        let t = ites::ites::Task {
            obs_dim: 5,
            goal_dim: 2,
            action_dim: 3,
            action_scale: vec![1.0; 3],
            goal_in_obs: vec![0, 1],
            controller_sees_xy: false,
            subgoal_scale: vec![1.0; 2],
            episode_len: 10,
            cost_limit: 1.0,
        };
        let cfg = ites::ites::Config::preset(ites::ites::Preset::Tiny, ites::ites::Algo::Ites, t);
        let agent = ites::ites::Agent::new(&cfg, 0).unwrap();
        let tel = agent.telemetry();
        // (NaN, the risk before any step, is not equal to itself.)
        let mut begin = tel.begin.clone();
        begin.subgoal_risk = 0.25;
        let mut step = tel.step.clone();
        step.subgoal_risk = 0.5;
        let mut b = Vec::new();
        encode_begin(&mut b, &begin);
        assert_eq!(b.len(), d.message_size(BEGIN));
        assert_eq!(decode(&d, &b).unwrap(), Message::Begin(begin));
        b.clear();
        encode_step(&mut b, 7, &step);
        assert_eq!(b.len(), d.message_size(STEP));
        assert_eq!(decode(&d, &b).unwrap(), Message::Step(7, step));
        b.clear();
        encode_update(&mut b, 3, &tel.update);
        assert_eq!(b.len(), d.message_size(UPDATE));
        assert_eq!(decode(&d, &b).unwrap(), Message::Update(3, tel.update));
        b.clear();
        let e =
            EndRecord { index: 1, mode: Mode::Eval, steps: 4, ret: 1.5, cost: 2.0, success: true, digest: 9 };
        encode_end(&mut b, &e);
        assert_eq!(b.len(), d.message_size(END));
        assert_eq!(decode(&d, &b).unwrap(), Message::End(e));
        assert!(decode(&d, &b[..b.len() - 1]).is_err());
    }
}
