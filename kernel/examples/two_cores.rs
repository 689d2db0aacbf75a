//! Does this machine's second core compute alongside the first? Three rounds of a 128 × 300 ×
//! 300 forward product (the antmaze actor's middle layer) timed on one thread, split by rows
//! over a pool of two threads (as the agent's updates split it), and run whole on two
//! threads at once, each on data of its own (no sharing):
//!
//!     cargo run --release -p ites-kernel --example two_cores
//!
//! On two cores that both compute, the last two figures approach twice the first; a round
//! where they do not is a spell in which the second core is busy with other work
//! (docs/threads.md).

use ites::math::gemm::linear_forward;
use ites::math::pool::Pool;
use std::hint::black_box;
use std::time::Instant;

/// GFLOP/s of `reps` forward products on data of this call's own.
fn products(reps: usize) -> f64 {
    let (n, k, m) = (128usize, 300usize, 300usize);
    let x: Vec<f32> = (0..n * k).map(|i| (i % 7) as f32 * 0.1).collect();
    let wt: Vec<f32> = (0..k * m).map(|i| (i % 5) as f32 * 0.01).collect();
    let b = vec![0.0f32; m];
    let mut y = vec![0.0f32; n * m];
    linear_forward(&x, &wt, &b, &mut y, n, k, m);
    let t = Instant::now();
    for _ in 0..reps {
        linear_forward(black_box(&x), &wt, &b, &mut y, n, k, m);
    }
    black_box(&y);
    2.0 * (n * k * m * reps) as f64 / t.elapsed().as_secs_f64() * 1e-9
}

fn main() {
    let reps = 10_000;
    let pool = Pool::new(2).expect("a pool of two threads");
    println!("| round | 1 thread | split over a pool of 2 | 2 threads, each its own |");
    println!("|---|---:|---:|---:|");
    for round in 1..=3 {
        let one = products(reps);
        let split = pool.enter(|| products(reps));
        let other = std::thread::spawn(move || products(reps));
        let mine = products(reps);
        let both = mine + other.join().expect("the second thread");
        println!(
            "| {round} | {one:.1} | {split:.1} ({:.2}×) | {both:.1} ({:.2}×) |",
            split / one,
            both / one
        );
    }
    println!("(GFLOP/s; the two-thread figures are the sum over both threads)");
}
