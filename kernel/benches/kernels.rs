//! Throughput of the matrix and elementwise kernels on every available SIMD path, single
//! thread, as markdown tables.
//!
//! Run with `cargo bench -p ites-kernel --no-default-features --bench kernels` (needs
//! `[[bench]] name = "kernels"`, `harness = false` in `kernel/Cargo.toml`).

fn main() {
    print!("{}", ites::math::bench::run_kernel_bench());
}
