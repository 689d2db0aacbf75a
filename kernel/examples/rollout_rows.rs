//! Probe: an imagined rollout of 128 rows on one thread, split over two, and as two 64-row
//! rollouts on two threads at once.
//!
//!     cargo run --release -p ites-kernel --features bench --example rollout_rows

fn main() {
    println!("| round | 1 thread, ms | split over 2 | 64 rows, 1 thread | 2 × 64 rows, own thread each |");
    println!("|---|---:|---:|---:|---:|");
    for round in 1..=4 {
        let (one, split, half, both) = ites::ites::bench::rollout_rows_probe(200);
        println!(
            "| {round} | {one:.2} | {split:.2} ({:.2}) | {half:.2} ({:.2}) | {both:.2} ({:.2}) |",
            split / one,
            half / one,
            both / one
        );
    }
}
