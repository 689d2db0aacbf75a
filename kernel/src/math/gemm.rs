//! Fixed-order matrix kernels for linear layers over preallocated `f32` slices.
//!
//! Layout: a batch `x` is `n × in` row-major; a weight matrix is stored **transposed**,
//! `wt` is `in × out` row-major (`wt[k * out + o]` is PyTorch's `W[o][k]`); `b` has `out`
//! entries. Nothing allocates.
//!
//! Summation order (the contract every SIMD path reproduces bit for bit):
//!
//! - [`linear_forward`]: `y[r][o] = fma-chain over k = 0, 1, … of x[r][k]·wt[k][o]`,
//!   starting from `b[o]`;
//! - [`linear_backward_input`]: `dx[r][k] = fma-chain over o = 0, 1, … of dy[r][o]·wt[k][o]`,
//!   starting from `0` (or from the current `dx[r][k]` when accumulating);
//! - [`linear_backward_params`]: `dwt[k][o] = fma-chain over r = 0, 1, … of x[r][k]·dy[r][o]`
//!   starting from the current `dwt[k][o]`, and `db[o] = db[o] + dy[0][o] + dy[1][o] + …`
//!   (plain additions, left to right).
//!
//! Each chain is one fused multiply-add per term (`f32::mul_add`, correctly rounded), so the
//! result depends only on the inputs, never on the CPU or the build.

/// `y = x · wtᵀ… ` i.e. `Y[n×out] = X[n×in] · W[out×in]ᵀ + b`, with `W` stored as `wt`
/// (`in × out`).
pub fn linear_forward(x: &[f32], wt: &[f32], b: &[f32], y: &mut [f32], n: usize, inp: usize, out: usize) {
    check(x.len(), n * inp, "x");
    check(wt.len(), inp * out, "wt");
    check(b.len(), out, "b");
    check(y.len(), n * out, "y");
    scalar::forward(x, wt, b, y, n, inp, out);
}

/// `dX[n×in] = dY[n×out] · W[out×in]` (overwrites `dx`, or adds to it when `accumulate`).
pub fn linear_backward_input(
    dy: &[f32],
    wt: &[f32],
    dx: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
    accumulate: bool,
) {
    check(dy.len(), n * out, "dy");
    check(wt.len(), inp * out, "wt");
    check(dx.len(), n * inp, "dx");
    scalar::backward_input(dy, wt, dx, n, inp, out, accumulate);
}

/// `dWᵀ += Xᵀ·dY` (i.e. `dW[out×in] += dYᵀ·X`, stored transposed as `dwt`) and
/// `db += Σ_rows dY`.
pub fn linear_backward_params(
    dy: &[f32],
    x: &[f32],
    dwt: &mut [f32],
    db: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
) {
    check(dy.len(), n * out, "dy");
    check(x.len(), n * inp, "x");
    check(dwt.len(), inp * out, "dwt");
    check(db.len(), out, "db");
    scalar::backward_params(dy, x, dwt, db, n, inp, out);
}

#[inline]
#[track_caller]
fn check(len: usize, want: usize, what: &str) {
    assert!(len == want, "gemm: {what} has {len} entries, expected {want}");
}

/// The portable reference path. It defines the bits every other path must reproduce.
pub mod scalar {
    pub fn forward(x: &[f32], wt: &[f32], b: &[f32], y: &mut [f32], n: usize, inp: usize, out: usize) {
        for r in 0..n {
            let xr = &x[r * inp..(r + 1) * inp];
            let yr = &mut y[r * out..(r + 1) * out];
            for o in 0..out {
                let mut acc = b[o];
                for k in 0..inp {
                    acc = xr[k].mul_add(wt[k * out + o], acc);
                }
                yr[o] = acc;
            }
        }
    }

    pub fn backward_input(
        dy: &[f32],
        wt: &[f32],
        dx: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        accumulate: bool,
    ) {
        for r in 0..n {
            let dyr = &dy[r * out..(r + 1) * out];
            for k in 0..inp {
                let wk = &wt[k * out..(k + 1) * out];
                let mut acc = if accumulate { dx[r * inp + k] } else { 0.0 };
                for o in 0..out {
                    acc = dyr[o].mul_add(wk[o], acc);
                }
                dx[r * inp + k] = acc;
            }
        }
    }

    pub fn backward_params(
        dy: &[f32],
        x: &[f32],
        dwt: &mut [f32],
        db: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
    ) {
        for k in 0..inp {
            for o in 0..out {
                let mut acc = dwt[k * out + o];
                for r in 0..n {
                    acc = x[r * inp + k].mul_add(dy[r * out + o], acc);
                }
                dwt[k * out + o] = acc;
            }
        }
        for o in 0..out {
            let mut acc = db[o];
            for r in 0..n {
                acc += dy[r * out + o];
            }
            db[o] = acc;
        }
    }
}
