//! Replaying a recording: a fresh agent from the recorded configuration and seed is fed the
//! recorded inputs call by call, and every output is compared bit for bit with the recorded
//! one.

use ites::ites::agent::{Mode, Transition, UpdateReport};
use ites::ites::telemetry::{BeginRecord, StepRecord};
use ites::ites::{Agent, Error as AgentError};
#[cfg(feature = "sim")]
use ites::sim::{Env, Step, registry};
#[cfg(feature = "sim")]
use ites::train::Trainer;

use crate::layout::Message;
use crate::{RecordError, Recording};

/// The first output that differs.
#[derive(Clone, Debug, PartialEq)]
pub struct Difference {
    /// Where: `step 12 (episode 0, step 12 of the episode)`, `update 3`, `episode 4 end`, …
    pub at: String,
    /// The step index for a step (the `STEP` message's `index`).
    pub step: Option<u64>,
    pub field: String,
    pub recorded: String,
    pub replayed: String,
}

impl core::fmt::Display for Difference {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}: {}: recorded {}, replayed {}", self.at, self.field, self.recorded, self.replayed)
    }
}

/// What a replay found.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    /// Steps, updates and episodes replayed (up to the difference, when there is one).
    pub steps: u64,
    pub updates: u64,
    pub episodes: u64,
    /// The agent's digest at the last episode end replayed.
    pub final_digest: u64,
    pub difference: Option<Difference>,
    /// Messages after the last complete episode, not replayed.
    pub ignored: usize,
    /// The file did not end properly: why (see [`Recording::stopped`]), or that it has no end.
    pub truncated: Option<String>,
}

/// One output value, compared by its bits.
#[derive(Clone, Copy, Debug)]
enum V {
    U(u64),
    B(bool),
    F32(f32),
    F64(f64),
}

impl V {
    fn bits(self) -> (u8, u64) {
        match self {
            V::U(v) => (0, v),
            V::B(v) => (1, v as u64),
            V::F32(v) => (2, v.to_bits() as u64),
            V::F64(v) => (3, v.to_bits()),
        }
    }
    fn show(self) -> String {
        match self {
            V::U(v) => v.to_string(),
            V::B(v) => v.to_string(),
            V::F32(v) => format!("{v:?} (0x{:08x})", v.to_bits()),
            V::F64(v) => format!("{v:?} (0x{:016x})", v.to_bits()),
        }
    }
}

type Diff = (String, String, String);

fn first_diff(a: &[(&str, V)], b: &[(&str, V)]) -> Option<Diff> {
    a.iter()
        .zip(b)
        .find(|(x, y)| x.1.bits() != y.1.bits())
        .map(|(x, y)| (x.0.to_string(), x.1.show(), y.1.show()))
}

fn diff_f32s(name: &str, a: &[f32], b: &[f32]) -> Option<Diff> {
    a.iter()
        .zip(b)
        .position(|(x, y)| x.to_bits() != y.to_bits())
        .map(|i| (format!("{name}[{i}]"), V::F32(a[i]).show(), V::F32(b[i]).show()))
}

fn step_outputs(s: &StepRecord) -> [(&'static str, V); 7] {
    [
        ("subgoal_risk", V::F32(s.subgoal_risk)),
        ("new_subgoal", V::B(s.new_subgoal)),
        ("warm_up", V::B(s.warm_up)),
        ("lambda", V::F64(s.lambda)),
        ("total_steps", V::U(s.total_steps)),
        ("episode_steps", V::U(s.episode_steps)),
        ("done", V::B(s.done)),
    ]
}

fn diff_step(rec: &StepRecord, got: &StepRecord) -> Option<Diff> {
    diff_f32s("action", &rec.action, &got.action)
        .or_else(|| diff_f32s("subgoal", &rec.subgoal, &got.subgoal))
        .or_else(|| diff_f32s("next_subgoal", &rec.next_subgoal, &got.next_subgoal))
        .or_else(|| first_diff(&step_outputs(rec), &step_outputs(got)))
}

fn report_fields(r: &UpdateReport) -> [(&'static str, V); 24] {
    [
        ("warm_up", V::B(r.warm_up)),
        ("pretrain_rounds", V::U(r.pretrain_rounds as u64)),
        ("cost_model_iterations", V::U(r.cost_model_iterations as u64)),
        ("cost_model_loss", V::F32(r.cost_model_loss)),
        ("world_model_trained", V::B(r.world_model_trained)),
        ("world_model_epochs", V::U(r.world_model_epochs as u64)),
        ("world_model_holdout_mse", V::F32(r.world_model_holdout_mse)),
        ("controller_iterations", V::U(r.controller_iterations as u64)),
        ("controller_critic_loss", V::F32(r.controller_critic_loss)),
        ("controller_actor_loss", V::F32(r.controller_actor_loss)),
        ("imagined_safety", V::F32(r.imagined_safety)),
        ("manager_iterations", V::U(r.manager_iterations as u64)),
        ("manager_critic_loss", V::F32(r.manager_critic_loss)),
        ("manager_actor_loss", V::F32(r.manager_actor_loss)),
        ("adjacency_trained", V::B(r.adjacency_trained)),
        ("adjacency_loss", V::F32(r.adjacency_loss)),
        ("lambda", V::F64(r.lambda)),
        ("eval_due", V::B(r.eval_due)),
        ("ran", V::B(r.ran)),
        ("finished", V::B(r.finished)),
        ("units", V::U(r.units)),
        ("units_left", V::U(r.units_left)),
        ("total_steps", V::U(r.total_steps)),
        ("episodes", V::U(r.episodes)),
    ]
}

fn refused(call: &str, e: AgentError) -> Diff {
    (call.to_string(), "accepted".to_string(), format!("refused: {e}"))
}

/// An episode's running sums of reward and cost after step `s`, computed in the agent's
/// floating-point environment (round to nearest, subnormals flushed) so that a recorder in
/// a host with another rounding mode and the replay agree bit for bit.
pub(crate) fn episode_sums(ret: f64, cost: f64, s: &StepRecord) -> (f64, f64) {
    ites::math::AgentFpEnv::run(|| (ret + s.reward as f64, cost + s.cost as f64))
}

/// Replays `rec` up to its last complete episode.
pub fn replay(rec: &Recording) -> Result<Replay, RecordError> {
    run(rec, None)
}

/// [`replay`], and also re-simulates the recording's built-in environment (a recording of
/// `ites train`): every episode is reset as the training loop resets it, stepped with the
/// replayed actions, and its outputs (observation, achieved and desired goal, reward, cost,
/// end of episode) are compared bit for bit with the recorded inputs. The recorded
/// environment must be a built-in one of the same dynamics version.
#[cfg(feature = "sim")]
pub fn resimulate(rec: &Recording) -> Result<Replay, RecordError> {
    let version = registry::version(&rec.env).map_err(|_| {
        RecordError::Version(format!(
            "the recording's environment {:?} is not a built-in one (--resimulate re-runs the built-in environments)",
            rec.env
        ))
    })?;
    if rec.env_version != version.to_string() {
        return Err(RecordError::Version(format!(
            "recorded in {} version {}; this build's {} is version {version}",
            rec.env, rec.env_version, rec.env
        )));
    }
    let mut tr = match &rec.start {
        None => Trainer::with_config(&rec.env, rec.config.clone(), rec.seed),
        Some(b) => Trainer::from_checkpoint(&rec.env, b),
    }
    .map_err(|e| RecordError::Corrupt(format!("re-simulating {}: {e}", rec.env)))?;
    run(rec, Some(&mut tr as &mut dyn Resim))
}

/// An environment re-simulated beside a replay: each call says the first of its outputs that
/// differs from the recorded inputs.
trait Resim {
    fn begin(&mut self, mode: Mode, b: &BeginRecord) -> Option<Diff>;
    fn step(&mut self, mode: Mode, action: &[f32], s: &StepRecord) -> Option<Diff>;
}

#[cfg(feature = "sim")]
impl Resim for Trainer {
    fn begin(&mut self, mode: Mode, b: &BeginRecord) -> Option<Diff> {
        diff_env(&b.obs, &b.achieved_goal, &b.goal, self.resim_begin(mode))
    }
    fn step(&mut self, mode: Mode, action: &[f32], s: &StepRecord) -> Option<Diff> {
        match self.resim_step(mode, action) {
            Err(e) => Some(("environment step".into(), "accepted".into(), format!("refused: {e}"))),
            Ok((o, env)) => diff_env_step(s, &o, env),
        }
    }
}

/// The first of the environment's outputs that differs from the recorded inputs.
#[cfg(feature = "sim")]
fn diff_env(obs: &[f32], ag: &[f32], g: &[f32], env: &dyn Env) -> Option<Diff> {
    diff_f32s("environment observation", obs, env.observation())
        .or_else(|| diff_f32s("environment achieved_goal", ag, env.achieved_goal()))
        .or_else(|| diff_f32s("environment goal", g, env.desired_goal()))
}

#[cfg(feature = "sim")]
fn diff_env_step(s: &StepRecord, out: &Step, env: &dyn Env) -> Option<Diff> {
    let done = out.terminated || out.truncated;
    first_diff(
        &[
            ("environment reward", V::F32(s.reward)),
            ("environment cost", V::F32(s.cost)),
            ("environment done", V::B(s.done)),
        ],
        &[
            ("environment reward", V::F32(out.reward)),
            ("environment cost", V::F32(out.cost)),
            ("environment done", V::B(done)),
        ],
    )
    .or_else(|| diff_f32s("environment next_obs", &s.next_obs, env.observation()))
    .or_else(|| diff_f32s("environment next_achieved_goal", &s.next_achieved_goal, env.achieved_goal()))
}

fn run(rec: &Recording, mut sim: Option<&mut dyn Resim>) -> Result<Replay, RecordError> {
    let mut agent = match &rec.start {
        None => Agent::new(&rec.config, rec.seed)?,
        Some(b) => Agent::from_checkpoint(b)?,
    };
    agent.set_telemetry(true);
    let mut mode = Mode::Train;
    let prefix = rec.complete_prefix();
    let mut out = Replay {
        steps: 0,
        updates: 0,
        episodes: 0,
        final_digest: agent.digest(),
        difference: None,
        ignored: rec.messages.len() - prefix,
        truncated: match (&rec.stopped, rec.complete) {
            (Some(why), _) => Some(why.clone()),
            (None, false) => Some("the file ends without its data end".into()),
            (None, true) => None,
        },
    };
    let mut action = vec![0.0f32; rec.dims.action];
    let (mut ep_steps, mut ep_return, mut ep_cost) = (0u64, 0.0f64, 0.0f64);
    for (_, m) in &rec.messages[..prefix] {
        let (at, step, diff) = match m {
            Message::Begin(b) => {
                ep_steps = 0;
                ep_return = 0.0;
                ep_cost = 0.0;
                let at = format!("episode {} begin", out.episodes);
                mode = b.mode;
                let env_d = sim.as_deref_mut().and_then(|t| t.begin(b.mode, b));
                let d =
                    env_d.or_else(|| match agent.begin_episode(&b.obs, &b.achieved_goal, &b.goal, b.mode) {
                        Err(e) => Some(refused("begin_episode", e)),
                        Ok(()) => {
                            let got = &agent.telemetry().begin;
                            diff_f32s("subgoal", &b.subgoal, &got.subgoal).or_else(|| {
                                first_diff(
                                    &[("subgoal_risk", V::F32(b.subgoal_risk))],
                                    &[("subgoal_risk", V::F32(got.subgoal_risk))],
                                )
                            })
                        }
                    });
                (at, None, d)
            }
            Message::Step(index, s) => {
                let at = format!("step {index} (episode {}, step {} of the episode)", out.episodes, ep_steps);
                let d = if *index != out.steps {
                    Some(("index".into(), index.to_string(), out.steps.to_string()))
                } else {
                    match agent.act(&s.obs, &s.achieved_goal, &s.goal, &mut action) {
                        Err(e) => Some(refused("act", e)),
                        Ok(_) => {
                            let tr = Transition {
                                reward: s.reward,
                                cost: s.cost,
                                next_obs: &s.next_obs,
                                next_achieved_goal: &s.next_achieved_goal,
                                done: s.done,
                            };
                            // The environment first: the step before this one left it in the
                            // state the agent was shown; now it takes the replayed action.
                            let env_d = sim.as_deref_mut().and_then(|t| t.step(mode, &action, s));
                            match agent.step(&tr) {
                                _ if env_d.is_some() => env_d,
                                Err(e) => Some(refused("step", e)),
                                Ok(()) => diff_step(s, &agent.telemetry().step),
                            }
                        }
                    }
                };
                ep_steps += 1;
                (ep_return, ep_cost) = episode_sums(ep_return, ep_cost, s);
                out.steps += 1;
                (at, Some(*index), d)
            }
            Message::Update(index, u) => {
                let at = format!("update {index} (after episode {})", out.episodes);
                let d = if *index != out.updates {
                    Some(("index".into(), index.to_string(), out.updates.to_string()))
                } else {
                    match agent.update_slice(u.max_units) {
                        Err(e) => Some(refused("update", e)),
                        Ok(r) => first_diff(&report_fields(&u.report), &report_fields(&r)),
                    }
                };
                out.updates += 1;
                (at, None, d)
            }
            Message::End(e) => {
                let at = format!("episode {} end", out.episodes);
                let digest = agent.digest();
                let mine = [
                    ("index", V::U(out.episodes)),
                    ("steps", V::U(ep_steps)),
                    ("return", V::F64(ep_return)),
                    ("cost", V::F64(ep_cost)),
                    ("digest", V::U(digest)),
                ];
                let theirs = [
                    ("index", V::U(e.index)),
                    ("steps", V::U(e.steps)),
                    ("return", V::F64(e.ret)),
                    ("cost", V::F64(e.cost)),
                    ("digest", V::U(e.digest)),
                ];
                let mut d = first_diff(&theirs, &mine);
                if let Some(x) = &mut d
                    && x.0 == "digest"
                {
                    x.1 = format!("{:016x}", e.digest);
                    x.2 = format!("{digest:016x}");
                }
                out.episodes += 1;
                out.final_digest = digest;
                (at, None, d)
            }
        };
        if let Some((field, recorded, replayed)) = diff {
            out.difference = Some(Difference { at, step, field, recorded, replayed });
            return Ok(out);
        }
    }
    Ok(out)
}
