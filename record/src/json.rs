//! The JSON viewing channels: scalar metrics per step and per update, one JSON object per
//! message, with JSON Schemas (encoding `jsonschema`) so that a viewer such as Foxglove plots
//! them without plugins. Written into the recorder's buffer with `write!` (no allocation);
//! floats in shortest round-trip exponent form (bounded length), non-finite ones as `null`.

use std::io::Write;

use ites::ites::agent::Mode;
use ites::ites::telemetry::{StepRecord, UpdateRecord};

/// Upper bounds of a message's length (the buffer reserves them).
pub const STEP_MAX: usize = 640;
pub const UPDATE_MAX: usize = 1536;

pub const EPISODE_MAX: usize = 512;

pub const STEP_SCHEMA_NAME: &str = "ites.StepMetrics";
pub const EPISODE_SCHEMA_NAME: &str = "ites.EpisodeMetrics";

pub const EPISODE_SCHEMA: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ites.EpisodeMetrics","type":"object","properties":{"index":{"type":"integer","description":"the episode's number in the recording"},"eval":{"type":"boolean"},"steps":{"type":"integer"},"return":{"type":["number","null"]},"cost":{"type":["number","null"]},"success":{"type":"boolean"},"lambda":{"type":["number","null"]},"total_steps":{"type":"integer"},"digest":{"type":"string","description":"the agent's digest after the episode (and its update), 16 hex digits"}},"required":["index","eval","steps","return","cost","success","lambda","total_steps","digest"]}"#;
pub const UPDATE_SCHEMA_NAME: &str = "ites.UpdateMetrics";

pub const STEP_SCHEMA: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ites.StepMetrics","type":"object","properties":{"index":{"type":"integer","description":"the step's number in the recording"},"episode":{"type":"integer"},"eval":{"type":"boolean"},"reward":{"type":["number","null"]},"cost":{"type":["number","null"]},"lambda":{"type":["number","null"]},"subgoal_risk":{"type":["number","null"],"description":"the cost model's probability that the subgoal is unsafe"},"total_steps":{"type":"integer"},"episode_steps":{"type":"integer"},"new_subgoal":{"type":"boolean"},"warm_up":{"type":"boolean"},"done":{"type":"boolean"}}}"#;

pub const UPDATE_SCHEMA: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ites.UpdateMetrics","type":"object","properties":{"index":{"type":"integer","description":"the update's number in the recording"},"warm_up":{"type":"boolean"},"ran":{"type":"boolean"},"finished":{"type":"boolean"},"cost_model_loss":{"type":["number","null"]},"world_model_holdout_mse":{"type":["number","null"]},"controller_critic_loss":{"type":["number","null"]},"controller_actor_loss":{"type":["number","null"]},"imagined_safety":{"type":["number","null"]},"manager_critic_loss":{"type":["number","null"]},"manager_actor_loss":{"type":["number","null"]},"adjacency_loss":{"type":["number","null"]},"lambda":{"type":["number","null"]},"units":{"type":"integer"},"total_steps":{"type":"integer"},"episodes":{"type":"integer"}}}"#;

/// A float as JSON: `1.5e-3`, or `null` when not finite.
struct Num(f64);

impl core::fmt::Display for Num {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.0.is_finite() { write!(f, "{:e}", self.0) } else { f.write_str("null") }
    }
}

/// A float32 as JSON (its own shortest form, not the f64 widening's).
struct Num32(f32);

impl core::fmt::Display for Num32 {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.0.is_finite() { write!(f, "{:e}", self.0) } else { f.write_str("null") }
    }
}

pub fn step(out: &mut Vec<u8>, index: u64, episode: u64, mode: Mode, s: &StepRecord) {
    // Writing into a Vec cannot fail.
    let _ = write!(
        out,
        r#"{{"index":{index},"episode":{episode},"eval":{},"reward":{},"cost":{},"lambda":{},"subgoal_risk":{},"total_steps":{},"episode_steps":{},"new_subgoal":{},"warm_up":{},"done":{}}}"#,
        mode == Mode::Eval,
        Num32(s.reward),
        Num32(s.cost),
        Num(s.lambda),
        Num32(s.subgoal_risk),
        s.total_steps,
        s.episode_steps,
        s.new_subgoal,
        s.warm_up,
        s.done,
    );
}

/// An episode's end (`/ites/episode`).
pub fn episode(out: &mut Vec<u8>, e: &crate::layout::EndRecord, lambda: f64, total_steps: u64) {
    let _ = write!(
        out,
        r#"{{"index":{},"eval":{},"steps":{},"return":{},"cost":{},"success":{},"lambda":{},"total_steps":{},"digest":"{:016x}"}}"#,
        e.index,
        e.mode == Mode::Eval,
        e.steps,
        Num(e.ret),
        Num(e.cost),
        e.success,
        Num(lambda),
        total_steps,
        e.digest,
    );
}

pub fn update(out: &mut Vec<u8>, index: u64, u: &UpdateRecord) {
    let r = &u.report;
    let _ = write!(
        out,
        r#"{{"index":{index},"warm_up":{},"ran":{},"finished":{},"cost_model_loss":{},"world_model_holdout_mse":{},"controller_critic_loss":{},"controller_actor_loss":{},"imagined_safety":{},"manager_critic_loss":{},"manager_actor_loss":{},"adjacency_loss":{},"lambda":{},"units":{},"total_steps":{},"episodes":{}}}"#,
        r.warm_up,
        r.ran,
        r.finished,
        Num32(r.cost_model_loss),
        Num32(r.world_model_holdout_mse),
        Num32(r.controller_critic_loss),
        Num32(r.controller_actor_loss),
        Num32(r.imagined_safety),
        Num32(r.manager_critic_loss),
        Num32(r.manager_actor_loss),
        Num32(r.adjacency_loss),
        Num(r.lambda),
        r.units,
        r.total_steps,
        r.episodes,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use ites::ites::agent::UpdateReport;

    #[test]
    fn the_longest_messages_fit_their_bounds() {
        let g = vec![0.0f32; 2];
        let s = StepRecord {
            mode: Mode::Eval,
            obs: g.clone(),
            achieved_goal: g.clone(),
            goal: g.clone(),
            action: g.clone(),
            subgoal: g.clone(),
            new_subgoal: true,
            warm_up: false,
            reward: -f32::MIN_POSITIVE * 0.123_456_7,
            cost: f32::NAN,
            next_obs: g.clone(),
            next_achieved_goal: g.clone(),
            done: false,
            next_subgoal: g,
            subgoal_risk: -f32::MIN_POSITIVE * 0.123_456_7,
            lambda: -f64::MIN_POSITIVE * 0.123_456_789_012_345_6,
            total_steps: u64::MAX,
            episode_steps: u64::MAX,
        };
        let mut b = Vec::new();
        step(&mut b, u64::MAX, u64::MAX, Mode::Eval, &s);
        assert!(b.len() <= STEP_MAX, "{}", b.len());
        assert!(String::from_utf8(b).unwrap().contains(r#""cost":null"#));
        let x = -f32::MIN_POSITIVE * 0.123_456_7;
        let r = UpdateReport {
            cost_model_loss: x,
            world_model_holdout_mse: x,
            controller_critic_loss: x,
            controller_actor_loss: x,
            imagined_safety: x,
            manager_critic_loss: x,
            manager_actor_loss: x,
            adjacency_loss: x,
            lambda: -f64::MIN_POSITIVE * 0.123_456_789_012_345_6,
            units: u64::MAX,
            total_steps: u64::MAX,
            episodes: u64::MAX,
            ..Default::default()
        };
        let mut b = Vec::new();
        update(&mut b, u64::MAX, &UpdateRecord { max_units: u64::MAX, report: r });
        assert!(b.len() <= UPDATE_MAX, "{}", b.len());
        let e = crate::layout::EndRecord {
            index: u64::MAX,
            mode: Mode::Eval,
            steps: u64::MAX,
            ret: -f64::MIN_POSITIVE * 0.123_456_789_012_345_6,
            cost: -f64::MIN_POSITIVE * 0.123_456_789_012_345_6,
            success: false,
            digest: u64::MAX,
        };
        let mut b = Vec::new();
        episode(&mut b, &e, -f64::MIN_POSITIVE * 0.123_456_789_012_345_6, u64::MAX);
        assert!(b.len() <= EPISODE_MAX, "{}", b.len());
    }
}
