//! The presets state the discount per agent step and the noise as fractions of each
//! dimension's half-range; on the benchmark each reference preset was written for, they must
//! still give the reference's own numbers bit for bit (docs/reference-notes.md#noise-and-discounts):
//! the manager discounts a segment by 0.99 and the controller a step by 0.95, exploration
//! σ = 1, target smoothing 0.2 clipped at 0.5, all in absolute units.

use ites::ites::{Algo, Config, Preset};
use ites::rl::td3::{of_range, record_discount};
use ites::sim::registry;
use ites::train::task_from_spec;

fn absolute(fraction: f64, scale: &[f32]) -> Vec<f32> {
    scale.iter().map(|&s| of_range(fraction, s)).collect()
}

#[test]
fn reference_presets_give_the_reference_numbers_on_their_benchmarks() {
    for (preset, env) in [
        (Preset::AntMaze, "SafeAntMazeC"),
        (Preset::AntMaze, "SafeAntMazeW"),
        (Preset::Pusher, "SafePusher"),
        (Preset::SafetyGym, "PointGoal1"),
        (Preset::SafetyGym, "CarGoal1"),
    ] {
        let task = task_from_spec(registry::make(env).unwrap().spec());
        let c = Config::preset(preset, Algo::Ites, task.clone());
        let what = format!("{} on {env}", preset.name());
        assert_eq!(record_discount(c.manager.td3.gamma, c.manager.period), 0.99f32, "{what}: manager γ");
        assert_eq!(record_discount(c.controller.td3.gamma, 1), 0.95f32, "{what}: controller γ");
        for (td3, scale) in [(&c.manager.td3, &task.subgoal_scale), (&c.controller.td3, &task.action_scale)] {
            let n = scale.len();
            assert_eq!(absolute(td3.expl_sigma, scale), vec![1.0f32; n], "{what}: exploration σ");
            assert_eq!(absolute(td3.policy_noise, scale), vec![0.2f32; n], "{what}: smoothing σ");
            assert_eq!(absolute(td3.noise_clip, scale), vec![0.5f32; n], "{what}: smoothing clip");
        }
    }
}

/// A manager period changed by the user keeps the per-step horizon: the segment discount
/// follows as γ^c.
#[test]
fn the_segment_discount_follows_the_period() {
    let task = task_from_spec(registry::make("PointGoal1").unwrap().spec());
    let mut c = Config::preset(Preset::SafetyGym, Algo::Ites, task);
    let g = c.manager.td3.gamma;
    c.set("manager.period", "20").unwrap();
    assert_eq!(c.manager.td3.gamma, g);
    assert_eq!(record_discount(c.manager.td3.gamma, 20), (0.99f64 * 0.99) as f32);
}
