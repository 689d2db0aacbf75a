//! Throughput benchmark of the matrix and elementwise kernels on every available path.
//!
//! Called by the `kernels` bench binary (`cargo bench -p ites-kernel --bench kernels`); it
//! lives in the library so any small program can run it. Single thread; timing only, nothing
//! here is used by the kernel itself.

use super::simd::{Path, available_paths};
use super::{Rng, gemm, vecops};
use std::fmt::Write;
use std::hint::black_box;
use std::time::Instant;

/// Timed repeats per measurement (scalar: 5).
pub const REPS: usize = 31;
/// Target length of one repeat, seconds (short, so some repeats run undisturbed on a loaded
/// machine).
pub const TARGET: f64 = 0.004;

/// The benchmark shapes (batch × in × out) at antmaze sizes: the TD3 networks' 300-wide layers
/// at batch 128 (40 inputs: the critic's first layer) and the world model's 200-wide layers at
/// batch 256 (38 inputs: its first layer).
pub const SHAPES: [(usize, usize, usize); 4] =
    [(128, 300, 300), (128, 40, 300), (256, 38, 200), (256, 200, 200)];

/// Median wall-clock seconds per call of `f` over `reps` timed repeats, each `iters` calls
/// long (after one warm-up call), with `iters` chosen so a repeat takes about `target` seconds.
pub fn median_secs(f: impl FnMut(), reps: usize, target: f64) -> f64 {
    time_per_call(f, reps, target).0
}

/// `(median, best)` wall-clock seconds per call of `f`, as [`median_secs`]. On a shared,
/// loaded machine, many short repeats and the best of them estimate the kernel's own speed;
/// the median shows what the loaded machine delivers.
pub fn time_per_call(mut f: impl FnMut(), reps: usize, target: f64) -> (f64, f64) {
    let t0 = Instant::now();
    f();
    let once = t0.elapsed().as_secs_f64().max(1e-7);
    let iters = ((target / once) as usize).clamp(1, 1_000_000);
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        for _ in 0..iters {
            f();
        }
        times.push(t.elapsed().as_secs_f64() / iters as f64);
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[0])
}

fn random(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.range_f32(-1.0, 1.0)).collect()
}

/// `(median, best)` GFLOP/s (2·n·in·out per call) of `kernel` (`"forward"`, `"backward_input"`,
/// `"backward_params"`) on `path` at `n × inp × out`.
pub fn gemm_gflops(path: Path, kernel: &str, n: usize, inp: usize, out: usize) -> (f64, f64) {
    let mut rng = Rng::stream(7, "bench.gemm");
    let x = random(&mut rng, n * inp);
    let wt = random(&mut rng, inp * out);
    let b = random(&mut rng, out);
    let dy = random(&mut rng, n * out);
    let mut y = vec![0.0; n * out];
    let mut dx = vec![0.0; n * inp];
    let mut dwt = vec![0.0; inp * out];
    let mut db = vec![0.0; out];
    let reps = if path == Path::Scalar { 5 } else { REPS };
    let secs = match kernel {
        "forward" => time_per_call(
            || {
                gemm::linear_forward_with(path, black_box(&x), &wt, &b, &mut y, n, inp, out).ok();
                black_box(&y);
            },
            reps,
            TARGET,
        ),
        "backward_input" => time_per_call(
            || {
                gemm::linear_backward_input_with(path, black_box(&dy), &wt, &mut dx, n, inp, out, false).ok();
                black_box(&dx);
            },
            reps,
            TARGET,
        ),
        _ => time_per_call(
            || {
                // dwt accumulates across calls (a random walk of ±1 products): stays finite.
                gemm::linear_backward_params_with(path, black_box(&dy), &x, &mut dwt, &mut db, n, inp, out)
                    .ok();
                black_box(&dwt);
            },
            reps,
            TARGET,
        ),
    };
    let flop = 2.0 * (n * inp * out) as f64;
    (flop / secs.0 / 1e9, flop / secs.1 / 1e9)
}

/// `(median, best)` nanoseconds per element of an elementwise kernel (`"swish"`, `"tanh"`, `"sigmoid"`,
/// `"softplus"`, `"exp"`, `"relu"`) on `path` over `len` values.
pub fn vecop_ns(path: Path, op: &str, len: usize) -> (f64, f64) {
    let mut rng = Rng::stream(7, "bench.vecops");
    let x: Vec<f32> = (0..len).map(|_| rng.range_f32(-8.0, 8.0)).collect();
    let mut y = vec![0.0; len];
    let f = match op {
        "swish" => vecops::swish_with,
        "tanh" => vecops::tanh_with,
        "sigmoid" => vecops::sigmoid_with,
        "softplus" => vecops::softplus_with,
        "exp" => vecops::exp_with,
        _ => vecops::relu_with,
    };
    let secs = time_per_call(
        || {
            f(path, black_box(&x), &mut y).ok();
            black_box(&y);
        },
        if path == Path::Scalar { 5 } else { REPS },
        TARGET,
    );
    (secs.0 * 1e9 / len as f64, secs.1 * 1e9 / len as f64)
}

/// Runs the whole benchmark and returns it as markdown tables.
pub fn run_kernel_bench() -> String {
    let paths = available_paths();
    let mut s = String::new();
    let _ =
        writeln!(s, "Wall clock; median and (best) of {REPS} repeats of about {} ms each.\n", TARGET * 1e3);
    let _ = writeln!(s, "### Matrix kernels, GFLOP/s (2·n·in·out per call), single thread, median (best)\n");
    let _ = write!(s, "| kernel | n×in×out |");
    for p in paths {
        let _ = write!(s, " {} |", p.name());
    }
    let _ = write!(s, "\n|---|---|");
    for _ in paths {
        let _ = write!(s, "---:|");
    }
    s.push('\n');
    for kernel in ["forward", "backward_input", "backward_params"] {
        for &(n, i, o) in &SHAPES {
            let _ = write!(s, "| {kernel} | {n}×{i}×{o} |");
            for &p in paths {
                let (med, best) = gemm_gflops(p, kernel, n, i, o);
                let _ = write!(s, " {med:.1} ({best:.1}) |");
            }
            s.push('\n');
        }
    }
    let _ = writeln!(s, "\n### Batch-1 forward latency, µs per call, median (best)\n");
    let _ = write!(s, "| n×in×out |");
    for p in paths {
        let _ = write!(s, " {} |", p.name());
    }
    let _ = write!(s, "\n|---|");
    for _ in paths {
        let _ = write!(s, "---:|");
    }
    s.push('\n');
    for (n, i, o) in [(1, 32, 300), (1, 300, 300), (1, 300, 8)] {
        let _ = write!(s, "| {n}×{i}×{o} |");
        for &p in paths {
            let (med, best) = gemm_gflops(p, "forward", n, i, o);
            let flop = 2.0 * (n * i * o) as f64 / 1e3;
            let _ = write!(s, " {:.2} ({:.2}) |", flop / med, flop / best);
        }
        s.push('\n');
    }
    let len = 1 << 16;
    let _ = writeln!(s, "\n### Elementwise kernels, ns per element over {len} values, median (best)\n");
    let _ = write!(s, "| op |");
    for p in paths {
        let _ = write!(s, " {} |", p.name());
    }
    let _ = write!(s, "\n|---|");
    for _ in paths {
        let _ = write!(s, "---:|");
    }
    s.push('\n');
    for op in ["swish", "tanh", "sigmoid", "softplus", "exp", "relu"] {
        let _ = write!(s, "| {op} |");
        for &p in paths {
            let (med, best) = vecop_ns(p, op, len);
            let _ = write!(s, " {med:.3} ({best:.3}) |");
        }
        s.push('\n');
    }
    s
}
