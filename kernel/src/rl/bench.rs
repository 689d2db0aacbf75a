//! Benchmarks of the RL core: batch-1 action latency and one TD3 update.
//!
//! Lives in the library so any small program (the `cargo bench` target, `ites bench`) can
//! run it. Single thread; timing only, nothing here is used by the kernel itself.

use super::td3::{Actor, Td3, Td3Config};
use crate::math::Rng;
use crate::nn::AdamConfig;
use std::fmt::Write;
use std::hint::black_box;

pub use crate::math::bench::time_per_call;

/// `(median, best)` seconds of one [`Actor::act`].
fn act_latency(actor: &mut Actor, obs: &[f32], out: &mut [f32]) -> (f64, f64) {
    time_per_call(
        || {
            actor.act(black_box(obs), out);
            black_box(&out);
        },
        51,
        0.01,
    )
}

/// Multiply-adds of one forward pass of a row through `inputs → hidden… → outputs`, and of
/// its first layer alone.
fn macs(inputs: usize, hidden: &[usize], outputs: usize) -> (usize, usize) {
    let mut total = 0;
    let mut prev = inputs;
    for &h in hidden.iter().chain(core::iter::once(&outputs)) {
        total += prev * h;
        prev = h;
    }
    let first = inputs * hidden.first().copied().unwrap_or(outputs);
    (total, first)
}

/// Floating-point operations (2 per multiply-add of the matrix products) of one
/// [`Td3::update`] with an actor step: target actor and both target critics forward; both
/// critics forward, parameter gradients and input gradients past the first layer; actor
/// forward, Q1 forward and full input gradient, actor parameter gradients and input
/// gradients past the first layer. Elementwise work (activations, losses, Adam, Polyak) is
/// not counted.
pub fn td3_update_flops(obs: usize, act: usize, hidden: &[usize], batch: usize) -> f64 {
    let (fa, fa0) = macs(obs, hidden, act);
    let (fc, fc0) = macs(obs + act, hidden, 1);
    let target = fa + 2 * fc;
    let critic = 2 * (fc + fc + (fc - fc0));
    let actor = fa + fc + fc + fa + (fa - fa0);
    2.0 * (batch * (target + critic + actor)) as f64
}

/// `(median, best)` seconds of one [`Td3::update`] (critic and actor, policy delay 1) at `batch` rows
/// with `hidden` networks, `obs` inputs and `act` actions, on a ring of random transitions.
pub fn td3_update_secs(obs: usize, act: usize, hidden: &[usize], batch: usize) -> (f64, f64) {
    let cfg = Td3Config { hidden: hidden.to_vec(), batch, buffer_capacity: 20_000, ..Td3Config::default() };
    let scale = vec![1.0f32; act];
    let mut init = Rng::stream(11, "bench.td3.init");
    let mut td3 = match Td3::new(&cfg, obs, &scale, &mut init) {
        Ok(t) => t,
        Err(e) => panic!("bench: {e}"),
    };
    let mut data = Rng::stream(11, "bench.td3.data");
    let mut s = vec![0.0f32; obs];
    let mut s2 = vec![0.0f32; obs];
    let mut a = vec![0.0f32; act];
    for t in 0..cfg.buffer_capacity {
        s.iter_mut().for_each(|v| *v = data.range_f32(-1.0, 1.0));
        s2.iter_mut().for_each(|v| *v = data.range_f32(-1.0, 1.0));
        a.iter_mut().for_each(|v| *v = data.range_f32(-1.0, 1.0));
        let r = data.range_f32(-1.0, 0.0);
        if let Err(e) = td3.store(&s, &a, r, &s2, t % 200 == 199) {
            panic!("bench: {e}");
        }
    }
    let mut rng = Rng::stream(11, "bench.td3.batch");
    time_per_call(
        || {
            black_box(td3.update(&mut rng));
        },
        15,
        0.05,
    )
}

/// Runs the whole RL benchmark and returns it as markdown tables.
pub fn run_rl_bench() -> String {
    let mut s = String::new();
    let mut rng = Rng::stream(11, "bench.act");
    let mut manager = Actor::new(32, &[300, 300], &[10.0; 2], AdamConfig::default(), 1, 1, &mut rng);
    let mut controller = Actor::new(32, &[300, 300], &[30.0; 8], AdamConfig::default(), 1, 1, &mut rng);
    let obs: Vec<f32> = (0..32).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let mut out2 = [0.0f32; 2];
    let mut out8 = [0.0f32; 8];
    let tm = act_latency(&mut manager, &obs, &mut out2);
    let tc = act_latency(&mut controller, &obs, &mut out8);
    let both = time_per_call(
        || {
            manager.act(black_box(&obs), &mut out2);
            controller.act(black_box(&obs), &mut out8);
            black_box((&out2, &out8));
        },
        51,
        0.01,
    );
    let _ = writeln!(s, "### Batch-1 action latency (`Actor::act`), single thread, 51 repeats\n");
    let _ = writeln!(s, "| network | median µs | best µs |\n|---|---:|---:|");
    let _ = writeln!(s, "| manager 32→300→300→2 | {:.2} | {:.2} |", tm.0 * 1e6, tm.1 * 1e6);
    let _ = writeln!(s, "| controller 32→300→300→8 | {:.2} | {:.2} |", tc.0 * 1e6, tc.1 * 1e6);
    let _ = writeln!(s, "| sum of the two | {:.2} | {:.2} |", (tm.0 + tc.0) * 1e6, (tm.1 + tc.1) * 1e6);
    let _ = writeln!(s, "| both, back to back | {:.2} | {:.2} |", both.0 * 1e6, both.1 * 1e6);

    let (obs, act, hidden, batch) = (40, 8, [300, 300], 128);
    let (med, best) = td3_update_secs(obs, act, &hidden, batch);
    let flops = td3_update_flops(obs, act, &hidden, batch);
    let _ = writeln!(s, "\n### One TD3 update (critic + actor + targets), single thread, 15 repeats\n");
    let _ = writeln!(
        s,
        "| batch | obs | act | hidden | GFLOP | median ms | GFLOP/s | best ms | GFLOP/s |\n\
         |---:|---:|---:|---|---:|---:|---:|---:|---:|"
    );
    let _ = writeln!(
        s,
        "| {batch} | {obs} | {act} | 300-300 | {:.3} | {:.3} | {:.1} | {:.3} | {:.1} |",
        flops / 1e9,
        med * 1e3,
        flops / med / 1e9,
        best * 1e3,
        flops / best / 1e9
    );
    s
}
