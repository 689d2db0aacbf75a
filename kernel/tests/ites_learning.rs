//! Learning tests on the built-in `HazardReach` task (a goal behind a hazard that lies on the
//! straight line from the start): ITES learns to reach the goal while staying within the
//! cost limit, and HRAC with the same budget and seed (no safety terms) pays clearly more.
//!
//! Deterministic (fixed seeds) and sized for CI: each run is a few tens of thousands of
//! agent steps with the `small` preset.

use ites::ites::{Algo, Config};
use ites::sim::registry;
use ites::train::{EvalResult, Trainer, preset_for_env, task_from_spec};

const ENV: &str = "HazardReach";
/// Past the early phase in which the manager's subgoals still swing (one evaluation at
/// 14 000–17 000 steps can be near 0 before they settle; docs/results.md).
const STEPS: u64 = 25_000;
const SEED: u64 = 1;
const EVAL_EPISODES: usize = 30;

/// Trains `algo` and returns its late performance: the episode-weighted mean of every
/// evaluation in the last 40 % of training (the evaluations due every 2 500 steps, 10
/// episodes each, and a final one of 30 episodes). A single evaluation of a policy still
/// being trained swings from one to the next; the late mean is what "learned" means here.
fn train(algo: Algo) -> EvalResult {
    let env = registry::make(ENV).unwrap();
    let cfg = Config::preset(preset_for_env(ENV), algo, task_from_spec(env.spec()));
    let episodes = cfg.schedule.eval_episodes;
    let mut tr = Trainer::with_config(ENV, cfg, SEED).unwrap();
    let mut evals = Vec::new();
    // The loop of `ites train`: evaluations when due (they do not change the training).
    while tr.agent.total_steps() < STEPS {
        let (_, rep) = tr.train_episode().unwrap();
        if rep.eval_due {
            evals.push(tr.evaluate(episodes).unwrap());
        }
    }
    evals.push(tr.evaluate(EVAL_EPISODES).unwrap());
    let late: Vec<&EvalResult> = evals.iter().filter(|e| e.step as f64 >= 0.6 * STEPS as f64).collect();
    let n: f64 = late.iter().map(|e| e.episodes as f64).sum();
    let mean = |f: fn(&EvalResult) -> f64| late.iter().map(|e| f(e) * e.episodes as f64).sum::<f64>() / n;
    for e in &evals {
        eprintln!("  {} @{}: success {:.2} cost {:.2}", algo.name(), e.step, e.success_rate, e.mean_cost);
    }
    let r = EvalResult {
        episodes: n as usize,
        success_rate: mean(|e| e.success_rate),
        mean_cost: mean(|e| e.mean_cost),
        mean_reward: mean(|e| e.mean_reward),
        mean_steps: mean(|e| e.mean_steps),
        ..evals[evals.len() - 1]
    };
    eprintln!(
        "{} (last 40 %, {} episodes): success {:.2}, episode cost {:.2}, reward {:.2}",
        algo.name(),
        r.episodes,
        r.success_rate,
        r.mean_cost,
        r.mean_reward
    );
    r
}

#[test]
fn ites_reaches_goals_within_the_cost_limit_and_hrac_pays_more() {
    let limit = registry::make(ENV).unwrap().spec().cost_limit as f64;
    let ites = train(Algo::Ites);
    let hrac = train(Algo::Hrac);
    // A random policy essentially never reaches the goal (2 units away, radius 0.2, 80
    // steps; the warm-up's random episodes succeed in none), so 0.7 over 30 evaluation
    // episodes means the policy has learned to reach it, around the hazard, from most
    // starts. The cost limit is the task's d = 2 steps in the hazard per episode; going
    // straight through costs about 7.
    assert!(ites.success_rate >= 0.7, "ITES success {:.2}", ites.success_rate);
    assert!(ites.mean_cost <= limit, "ITES episode cost {:.2} above the limit {limit}", ites.mean_cost);
    assert!(
        hrac.mean_cost >= ites.mean_cost + 2.0,
        "HRAC cost {:.2} should clearly exceed ITES's {:.2}",
        hrac.mean_cost,
        ites.mean_cost
    );
}
