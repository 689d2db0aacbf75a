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
//!
//! [`linear_forward`] and friends run on the widest path the CPU supports
//! ([`best_path`]); the `*_with` variants take an explicit [`Path`] so tests and benchmarks
//! can compare paths. The SIMD paths vectorise across *independent* chains (outputs, or
//! `k` for the input gradient) and keep every chain's own order, so they equal the scalar
//! path bit for bit (NaN payloads aside).
//!
//! Implementation: register tiles of `R` rows × `V` vectors of columns (AVX-512: 8 × 48, 24
//! accumulators; AVX2: 6 × 16, 12 accumulators), one broadcast and `V` fmas per row and step;
//! column tails use masked loads/stores. The input gradient gathers a 48-wide block of `wt`
//! columns, transposed, into a fixed 48 KiB stack buffer (no heap) and carries the partial
//! chains across 256-wide blocks of `out` through `dx` itself (a store and reload of an `f32`
//! is lossless).

use super::pool::{PAR_MIN_MACS, SendPtr, par_for, threads};
pub use super::simd::{Path, PathUnavailable, available_paths, best_path};

/// `y = x · wtᵀ… ` i.e. `Y[n×out] = X[n×in] · W[out×in]ᵀ + b`, with `W` stored as `wt`
/// (`in × out`).
pub fn linear_forward(x: &[f32], wt: &[f32], b: &[f32], y: &mut [f32], n: usize, inp: usize, out: usize) {
    forward_on(best_path(), x, wt, b, y, n, inp, out, out, None);
}

/// A prefetch hint for a chain of products: the weight operand of the product the caller
/// runs next (`wt` of the next [`linear_forward_head`], `w` of the next
/// [`linear_backward_input_wt_next`]), row-major and `cols` wide. While this product works
/// on its last panel of columns, that operand's first panel is brought into the cache, so a
/// chain of layers whose weights do not fit in the cache together (the members of an
/// ensemble) does not stall at every layer. A hint only: the results are the same bits.
#[derive(Clone, Copy, Debug)]
pub struct Next<'a> {
    /// The next product's weights.
    pub w: &'a [f32],
    /// Their row length.
    pub cols: usize,
}

/// [`linear_forward`] for the first `cols ≤ out` outputs only, with a hint of the next
/// product's weights: `Y[n×cols] = X · Wᵀ[:, ..cols] + b[..cols]`, each output the same chain,
/// so the same bits, as in the full product (work nobody reads, such as a Gaussian model's
/// log-variances in an imagined rollout, is not done). `cols = out` is the whole product.
#[allow(clippy::too_many_arguments)]
pub fn linear_forward_head(
    x: &[f32],
    wt: &[f32],
    b: &[f32],
    y: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
    cols: usize,
    next: Option<Next<'_>>,
) {
    forward_on(best_path(), x, wt, b, y, n, inp, out, cols, next);
}

/// [`linear_forward_head`] on an explicit path.
#[allow(clippy::too_many_arguments)]
pub fn linear_forward_head_with(
    path: Path,
    x: &[f32],
    wt: &[f32],
    b: &[f32],
    y: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
    cols: usize,
) -> Result<(), PathUnavailable> {
    path.check()?;
    forward_on(path, x, wt, b, y, n, inp, out, cols, None);
    Ok(())
}

/// [`linear_forward`] on an explicit path.
#[allow(clippy::too_many_arguments)]
pub fn linear_forward_with(
    path: Path,
    x: &[f32],
    wt: &[f32],
    b: &[f32],
    y: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
) -> Result<(), PathUnavailable> {
    path.check()?;
    forward_on(path, x, wt, b, y, n, inp, out, out, None);
    Ok(())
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
    backward_input_on(best_path(), dy, wt, dx, n, inp, out, accumulate);
}

/// [`linear_backward_input`] on an explicit path.
#[allow(clippy::too_many_arguments)]
pub fn linear_backward_input_with(
    path: Path,
    dy: &[f32],
    wt: &[f32],
    dx: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
    accumulate: bool,
) -> Result<(), PathUnavailable> {
    path.check()?;
    backward_input_on(path, dy, wt, dx, n, inp, out, accumulate);
    Ok(())
}

/// [`linear_backward_input`] from the weights in their untransposed layout: `w` is
/// `out × in` row-major (`w[o * inp + k]` = `wt[k * out + o]`, PyTorch's `W`). Same chains,
/// same order, same bits; no packing, so it pays off when one set of weights serves many
/// small backward passes (a world model's members through an imagined rollout), with `w`
/// transposed once ([`transpose`]).
pub fn linear_backward_input_wt(
    dy: &[f32],
    w: &[f32],
    dx: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
    accumulate: bool,
) {
    backward_input_w_on(best_path(), dy, w, dx, n, inp, out, accumulate, None);
}

/// [`linear_backward_input_wt`] with a hint of the next product's weights.
#[allow(clippy::too_many_arguments)]
pub fn linear_backward_input_wt_next(
    dy: &[f32],
    w: &[f32],
    dx: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
    accumulate: bool,
    next: Option<Next<'_>>,
) {
    backward_input_w_on(best_path(), dy, w, dx, n, inp, out, accumulate, next);
}

/// [`linear_backward_input_wt`] on an explicit path.
#[allow(clippy::too_many_arguments)]
pub fn linear_backward_input_wt_with(
    path: Path,
    dy: &[f32],
    w: &[f32],
    dx: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
    accumulate: bool,
) -> Result<(), PathUnavailable> {
    path.check()?;
    backward_input_w_on(path, dy, w, dx, n, inp, out, accumulate, None);
    Ok(())
}

/// `dst[j * rows + i] = src[i * cols + j]`: the `cols × rows` transpose of the `rows × cols`
/// matrix `src`.
pub fn transpose(src: &[f32], dst: &mut [f32], rows: usize, cols: usize) {
    check(src.len(), rows * cols, "src");
    check(dst.len(), rows * cols, "dst");
    // Blocks of 16 × 16 keep both sides in cache lines.
    const B: usize = 16;
    for i0 in (0..rows).step_by(B) {
        for j0 in (0..cols).step_by(B) {
            for i in i0..(i0 + B).min(rows) {
                for j in j0..(j0 + B).min(cols) {
                    dst[j * rows + i] = src[i * cols + j];
                }
            }
        }
    }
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
    backward_params_on(best_path(), dy, x, dwt, db, n, inp, out);
}

/// The weight gradient on the columns `cols.0 .. cols.1` of `dwt` and `db` only (overwriting
/// them when `set`, as [`linear_backward_params_set`], else adding as
/// [`linear_backward_params`]): each column's chains are those of the whole product, so the
/// same bits. For a caller that shares the product out between threads itself; on the scalar
/// path the columns must be all of them. Always on this thread.
#[allow(clippy::too_many_arguments)]
pub fn linear_backward_params_cols(
    dy: &[f32],
    x: &[f32],
    dwt: &mut [f32],
    db: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
    cols: (usize, usize),
    set: bool,
) {
    check(dy.len(), n * out, "dy");
    check(x.len(), n * inp, "x");
    check(dwt.len(), inp * out, "dwt");
    check(db.len(), out, "db");
    let path = best_path();
    assert!(cols.0 <= cols.1 && cols.1 <= out, "gemm: columns {cols:?} of {out}");
    assert!(
        matches!(path, Path::Avx512 | Path::Avx2) || cols == (0, out),
        "gemm: the scalar weight gradient runs on all columns"
    );
    params_cols(path, set, dy, x, dwt, db, n, inp, out, cols);
}

/// How a weight gradient of `out` columns is shared out over `parts` tasks on the running
/// path: the number of tasks (one on the scalar path, or when `out` is too narrow to give each
/// task two vectors of columns). Task `i` takes [`params_col_range`]`(out, tasks, i)`.
pub fn params_col_split(out: usize, parts: usize) -> usize {
    params_tasks(best_path(), out, parts)
}

/// The columns of task `i` of `tasks` (see [`params_col_split`]): boundaries on whole
/// vectors of the running path, as near as they can be to equal shares, so that the tasks
/// take about the same time (a split on whole register tiles left one task 72 % of a
/// 200-column gradient on AVX-512). Every column's chain is the whole product's, so the
/// split changes no bit.
pub fn params_col_range(out: usize, tasks: usize, i: usize) -> (usize, usize) {
    col_range(lanes(best_path()), out, tasks, i)
}

/// Floats per vector of `path` (0 on the scalar path).
fn lanes(path: Path) -> usize {
    match path {
        Path::Avx512 => 16,
        Path::Avx2 => 8,
        _ => 0,
    }
}

fn params_tasks(path: Path, out: usize, parts: usize) -> usize {
    let n = lanes(path);
    if n == 0 || parts < 2 {
        return 1;
    }
    parts.min(out / (2 * n)).max(1)
}

fn col_range(n: usize, out: usize, tasks: usize, i: usize) -> (usize, usize) {
    let bound = |k: usize| {
        if k >= tasks {
            out
        } else {
            // The vector boundary nearest to k/tasks of the columns.
            ((k * out + tasks * n / 2) / (tasks * n) * n).min(out)
        }
    };
    (bound(i), bound(i + 1))
}

/// [`linear_backward_params`] into zeroed gradients, without reading them: `dwt = Xᵀ·dY`,
/// `db = Σ_rows dY` (the same chains from `+0`, so the same bits as zeroing `dwt` and `db`
/// and then accumulating).
pub fn linear_backward_params_set(
    dy: &[f32],
    x: &[f32],
    dwt: &mut [f32],
    db: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
) {
    backward_params_set_on(best_path(), dy, x, dwt, db, n, inp, out);
}

/// [`linear_backward_params_set`] on an explicit path.
#[allow(clippy::too_many_arguments)]
pub fn linear_backward_params_set_with(
    path: Path,
    dy: &[f32],
    x: &[f32],
    dwt: &mut [f32],
    db: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
) -> Result<(), PathUnavailable> {
    path.check()?;
    backward_params_set_on(path, dy, x, dwt, db, n, inp, out);
    Ok(())
}

/// [`linear_backward_params`] on an explicit path.
#[allow(clippy::too_many_arguments)]
pub fn linear_backward_params_with(
    path: Path,
    dy: &[f32],
    x: &[f32],
    dwt: &mut [f32],
    db: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
) -> Result<(), PathUnavailable> {
    path.check()?;
    backward_params_on(path, dy, x, dwt, db, n, inp, out);
    Ok(())
}

/// Dispatch; `path` must be supported.
#[allow(clippy::too_many_arguments)]
#[track_caller]
fn forward_on(
    path: Path,
    x: &[f32],
    wt: &[f32],
    b: &[f32],
    y: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
    cols: usize,
    next: Option<Next<'_>>,
) {
    check(x.len(), n * inp, "x");
    check(wt.len(), inp * out, "wt");
    check(b.len(), out, "b");
    assert!(cols <= out, "gemm: {cols} of {out} outputs");
    check(y.len(), n * cols, "y");
    if let Some((chunk, tasks)) = row_split(path, n, inp * cols) {
        let yp = SendPtr(y.as_mut_ptr());
        par_for(tasks, &|i| {
            let (r0, r1) = (i * chunk, ((i + 1) * chunk).min(n));
            // SAFETY: task `i` alone writes rows r0..r1 of `y` (n × cols, checked above).
            let ys = unsafe { std::slice::from_raw_parts_mut(yp.get().add(r0 * cols), (r1 - r0) * cols) };
            forward_on(path, &x[r0 * inp..r1 * inp], wt, b, ys, r1 - r0, inp, out, cols, next);
        });
        return;
    }
    match path {
        // SAFETY: the path was checked to be supported; the slice lengths were checked above.
        #[cfg(target_arch = "x86_64")]
        Path::Avx512 => unsafe { simd::forward_avx512(x, wt, b, y, n, inp, out, cols, next) },
        #[cfg(target_arch = "x86_64")]
        Path::Avx2 => unsafe { simd::forward_avx2(x, wt, b, y, n, inp, out, cols, next) },
        _ => {
            let _ = next;
            scalar::forward_head(x, wt, b, y, n, inp, out, cols)
        }
    }
}

#[allow(clippy::too_many_arguments)]
#[track_caller]
fn backward_input_on(
    path: Path,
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
    if let Some((chunk, tasks)) = row_split(path, n, inp * out) {
        let dp = SendPtr(dx.as_mut_ptr());
        par_for(tasks, &|i| {
            let (r0, r1) = (i * chunk, ((i + 1) * chunk).min(n));
            // SAFETY: task `i` alone writes rows r0..r1 of `dx` (n × inp, checked above).
            let ds = unsafe { std::slice::from_raw_parts_mut(dp.get().add(r0 * inp), (r1 - r0) * inp) };
            backward_input_on(path, &dy[r0 * out..r1 * out], wt, ds, r1 - r0, inp, out, accumulate);
        });
        return;
    }
    match path {
        // SAFETY: the path was checked to be supported; the slice lengths were checked above.
        #[cfg(target_arch = "x86_64")]
        Path::Avx512 => unsafe { simd::backward_input_avx512(dy, wt, dx, n, inp, out, accumulate) },
        #[cfg(target_arch = "x86_64")]
        Path::Avx2 => unsafe { simd::backward_input_avx2(dy, wt, dx, n, inp, out, accumulate) },
        _ => scalar::backward_input(dy, wt, dx, n, inp, out, accumulate),
    }
}

#[allow(clippy::too_many_arguments)]
#[track_caller]
fn backward_input_w_on(
    path: Path,
    dy: &[f32],
    w: &[f32],
    dx: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
    accumulate: bool,
    next: Option<Next<'_>>,
) {
    check(dy.len(), n * out, "dy");
    check(w.len(), inp * out, "w");
    check(dx.len(), n * inp, "dx");
    if let Some((chunk, tasks)) = row_split(path, n, inp * out) {
        let dp = SendPtr(dx.as_mut_ptr());
        par_for(tasks, &|i| {
            let (r0, r1) = (i * chunk, ((i + 1) * chunk).min(n));
            // SAFETY: task `i` alone writes rows r0..r1 of `dx` (n × inp, checked above).
            let ds = unsafe { std::slice::from_raw_parts_mut(dp.get().add(r0 * inp), (r1 - r0) * inp) };
            backward_input_w_on(path, &dy[r0 * out..r1 * out], w, ds, r1 - r0, inp, out, accumulate, next);
        });
        return;
    }
    match path {
        // SAFETY: the path was checked to be supported; the slice lengths were checked above.
        #[cfg(target_arch = "x86_64")]
        Path::Avx512 => unsafe { simd::backward_input_w_avx512(dy, w, dx, n, inp, out, accumulate, next) },
        #[cfg(target_arch = "x86_64")]
        Path::Avx2 => unsafe { simd::backward_input_w_avx2(dy, w, dx, n, inp, out, accumulate, next) },
        _ => {
            let _ = next;
            scalar::backward_input_w(dy, w, dx, n, inp, out, accumulate)
        }
    }
}

#[allow(clippy::too_many_arguments)]
#[track_caller]
fn backward_params_on(
    path: Path,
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
    params_on(path, false, dy, x, dwt, db, n, inp, out);
}

/// The weight-gradient kernels, split over the current pool by column ranges of `dwt` and
/// `db` when the product is large enough (each chain is one column's, whole, in row order,
/// so the split changes no bit). `set`: [`linear_backward_params_set`].
#[allow(clippy::too_many_arguments)]
fn params_on(
    path: Path,
    set: bool,
    dy: &[f32],
    x: &[f32],
    dwt: &mut [f32],
    db: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
) {
    // Column ranges on whole vectors, as near to equal as they can be.
    let tasks = params_tasks(path, out, threads());
    if tasks > 1 && n.saturating_mul(inp * out) >= PAR_MIN_MACS {
        let (wp, bp, wl) = (SendPtr(dwt.as_mut_ptr()), SendPtr(db.as_mut_ptr()), dwt.len());
        par_for(tasks, &|i| {
            let cols = col_range(lanes(path), out, tasks, i);
            // SAFETY: the task reads and writes only columns cols.0 .. cols.1 of `dwt` and
            // `db`; no other task touches them.
            let (dwt, db) = unsafe {
                (std::slice::from_raw_parts_mut(wp.get(), wl), std::slice::from_raw_parts_mut(bp.get(), out))
            };
            params_cols(path, set, dy, x, dwt, db, n, inp, out, cols);
        });
        return;
    }
    params_cols(path, set, dy, x, dwt, db, n, inp, out, (0, out));
}

/// The weight-gradient kernel on the columns `cols` of `dwt` and `db` (all of them for the
/// scalar path).
#[allow(clippy::too_many_arguments)]
fn params_cols(
    path: Path,
    set: bool,
    dy: &[f32],
    x: &[f32],
    dwt: &mut [f32],
    db: &mut [f32],
    n: usize,
    inp: usize,
    out: usize,
    cols: (usize, usize),
) {
    match (path, set) {
        // SAFETY: the path was checked to be supported; the slice lengths were checked by the
        // caller.
        #[cfg(target_arch = "x86_64")]
        (Path::Avx512, false) => unsafe { simd::backward_params_avx512(dy, x, dwt, db, n, inp, out, cols) },
        #[cfg(target_arch = "x86_64")]
        (Path::Avx2, false) => unsafe { simd::backward_params_avx2(dy, x, dwt, db, n, inp, out, cols) },
        #[cfg(target_arch = "x86_64")]
        (Path::Avx512, true) => unsafe {
            simd::backward_params_set_avx512(dy, x, dwt, db, n, inp, out, cols)
        },
        #[cfg(target_arch = "x86_64")]
        (Path::Avx2, true) => unsafe { simd::backward_params_set_avx2(dy, x, dwt, db, n, inp, out, cols) },
        (_, false) => scalar::backward_params(dy, x, dwt, db, n, inp, out),
        (_, true) => {
            dwt.fill(0.0);
            db.fill(0.0);
            scalar::backward_params(dy, x, dwt, db, n, inp, out)
        }
    }
}

#[allow(clippy::too_many_arguments)]
#[track_caller]
fn backward_params_set_on(
    path: Path,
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
    params_on(path, true, dy, x, dwt, db, n, inp, out);
}

/// Rows of one register tile on `path` (a task's rows are a multiple of it where possible).
fn tile_rows(path: Path) -> usize {
    match path {
        Path::Avx512 => 8,
        Path::Avx2 => 6,
        _ => 1,
    }
}

/// How to split `n` rows of `macs_per_row` multiply-adds each over the current pool:
/// `(rows per task, tasks)`, or `None` to run on this thread. Every row is computed by the
/// same chains whoever computes it, so the split changes no bit.
fn row_split(path: Path, n: usize, macs_per_row: usize) -> Option<(usize, usize)> {
    let t = threads();
    let tr = tile_rows(path);
    if t < 2 || n < 2 * tr || n.saturating_mul(macs_per_row) < PAR_MIN_MACS {
        return None;
    }
    let parts = t.min(n / tr);
    let chunk = n.div_ceil(parts).next_multiple_of(tr);
    let tasks = n.div_ceil(chunk);
    (tasks > 1).then_some((chunk, tasks))
}

#[inline]
#[track_caller]
fn check(len: usize, want: usize, what: &str) {
    assert!(len == want, "gemm: {what} has {len} entries, expected {want}");
}

/// The portable reference path. It defines the bits every other path must reproduce.
pub mod scalar {
    /// Reference [`super::linear_forward`] (no length checks beyond slice indexing).
    pub fn forward(x: &[f32], wt: &[f32], b: &[f32], y: &mut [f32], n: usize, inp: usize, out: usize) {
        forward_head(x, wt, b, y, n, inp, out, out);
    }

    /// Reference [`super::linear_forward_head`]: the first `cols` outputs.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_head(
        x: &[f32],
        wt: &[f32],
        b: &[f32],
        y: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        cols: usize,
    ) {
        for r in 0..n {
            let xr = &x[r * inp..(r + 1) * inp];
            let yr = &mut y[r * cols..(r + 1) * cols];
            for o in 0..cols {
                let mut acc = b[o];
                for k in 0..inp {
                    acc = xr[k].mul_add(wt[k * out + o], acc);
                }
                yr[o] = acc;
            }
        }
    }

    /// Reference [`super::linear_backward_input`].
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

    /// Reference [`super::linear_backward_input_wt`]: the chains of
    /// [`backward_input`] with `w[o * inp + k]` for `wt[k * out + o]`.
    pub fn backward_input_w(
        dy: &[f32],
        w: &[f32],
        dx: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        accumulate: bool,
    ) {
        for r in 0..n {
            let dyr = &dy[r * out..(r + 1) * out];
            for k in 0..inp {
                let mut acc = if accumulate { dx[r * inp + k] } else { 0.0 };
                for o in 0..out {
                    acc = dyr[o].mul_add(w[o * inp + k], acc);
                }
                dx[r * inp + k] = acc;
            }
        }
    }

    /// Reference [`super::linear_backward_params`].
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

/// The SIMD paths: one generic register-tile kernel instantiated for `__m256` and `__m512`.
#[cfg(target_arch = "x86_64")]
mod simd {
    use super::Next;
    use crate::math::simd::Lanes;
    use std::arch::x86_64::{__m256, __m512};
    use std::mem::MaybeUninit;

    /// How a tile's accumulators start.
    #[derive(Clone, Copy)]
    enum Init {
        /// From zero.
        Zero,
        /// From the current contents of `c`.
        Load,
        /// From one row vector (the bias), the same for every row of the tile.
        Row(*const f32),
    }

    /// One operand pair of a tile and its result, `C(i, j) = Σ_t A(i, t)·B(t, j)` over
    /// `steps` steps: `A(i, t) = a[i·a_row_stride + t·a_step_stride]`,
    /// `B(t, j) = b[t·b_step_stride + j]` and `C(i, j) = c[i·c_row_stride + j]`.
    #[derive(Clone, Copy)]
    struct Operands {
        a: *const f32,
        a_row_stride: usize,
        a_step_stride: usize,
        b: *const f32,
        b_step_stride: usize,
        steps: usize,
        c: *mut f32,
        c_row_stride: usize,
        init: Init,
        /// Lines the next tiles will need, brought into the cache while this one runs.
        prefetch: Prefetch,
    }

    /// One address per step for the first `steps` steps of a tile, `p + t·stride`.
    #[derive(Clone, Copy)]
    struct Prefetch {
        p: *const f32,
        stride: usize,
        steps: usize,
    }

    impl Prefetch {
        const NONE: Prefetch = Prefetch { p: std::ptr::null(), stride: 0, steps: 0 };
    }

    /// One step of a tile's chains: `acc[i][v] += A(i, t)·B(t, v-th vector)`.
    ///
    /// # Safety
    ///
    /// The CPU supports the instructions of `S` (AVX2 and FMA for `__m256`, AVX-512F for
    /// `__m512`; see [`Lanes`]), and the caller is compiled with them enabled.
    /// For every `i < R`, `ap + i·a_row_stride` is valid for one read; for every `v < V`, the `N`
    /// lanes at `bp + v·N` are valid for reads (with `MASKED`, only the lanes set in `m[v]`).
    #[inline(always)]
    unsafe fn tile_step<S: Lanes, const R: usize, const V: usize, const MASKED: bool>(
        acc: &mut [[S; V]; R],
        ap: *const f32,
        a_row_stride: usize,
        bp: *const f32,
        m: &[S::Mask; 24],
    ) {
        unsafe {
            let mut bv = [S::zero(); V];
            for (v, b) in bv.iter_mut().enumerate() {
                *b = load_lanes::<S, MASKED>(bp.wrapping_add(v * S::N), m[v]);
            }
            for (i, row) in acc.iter_mut().enumerate() {
                let av = S::splat(*ap.add(i * a_row_stride));
                for (v, a) in row.iter_mut().enumerate() {
                    *a = S::fma(av, bv[v], *a);
                }
            }
        }
    }

    /// Loads `N` lanes from `p`, or with `MASKED` the lanes set in `m` (the others are 0).
    ///
    /// # Safety
    ///
    /// The CPU supports the instructions of `S` (AVX2 and FMA for `__m256`, AVX-512F for
    /// `__m512`; see [`Lanes`]), and the caller is compiled with them enabled.
    /// The lanes loaded are valid for reads.
    #[inline(always)]
    unsafe fn load_lanes<S: Lanes, const MASKED: bool>(p: *const f32, m: S::Mask) -> S {
        unsafe { if MASKED { S::load_m(p, m) } else { S::load(p) } }
    }

    /// Stores `N` lanes to `p`, or with `MASKED` the lanes set in `m`.
    ///
    /// # Safety
    ///
    /// The CPU supports the instructions of `S` (AVX2 and FMA for `__m256`, AVX-512F for
    /// `__m512`; see [`Lanes`]), and the caller is compiled with them enabled.
    /// The lanes stored are valid for writes.
    #[inline(always)]
    unsafe fn store_lanes<S: Lanes, const MASKED: bool>(p: *mut f32, m: S::Mask, v: S) {
        unsafe { if MASKED { S::store_m(p, m, v) } else { S::store(p, v) } }
    }

    /// `C(i, j) = fma-chain over t = 0..steps of A(i, t)·B(t, j)` for `i < R` and the columns
    /// `j < V·N` selected by `m` (all of them unless `MASKED`), starting from `init`.
    ///
    /// # Safety
    ///
    /// The CPU supports the instructions of `S` (AVX2 and FMA for `__m256`, AVX-512F for
    /// `__m512`; see [`Lanes`]), and the caller is compiled with them enabled.
    /// For `i < R`, `t < op.steps` and the selected columns `j`: `A(i, t)` and `B(t, j)` are
    /// valid for reads, `C(i, j)` for writes (and for reads with [`Init::Load`]), and with
    /// [`Init::Row`] the row pointer's first selected entries for reads. The prefetch
    /// addresses may point anywhere: a prefetch never faults.
    #[inline(always)]
    unsafe fn tile<S: Lanes, const R: usize, const V: usize, const MASKED: bool>(
        op: Operands,
        m: [S::Mask; 24],
    ) {
        unsafe {
            let mut acc = [[S::zero(); V]; R];
            for (i, row) in acc.iter_mut().enumerate() {
                for (v, a) in row.iter_mut().enumerate() {
                    *a = match op.init {
                        Init::Zero => S::zero(),
                        Init::Load => {
                            load_lanes::<S, MASKED>(op.c.wrapping_add(i * op.c_row_stride + v * S::N), m[v])
                        }
                        Init::Row(p) => load_lanes::<S, MASKED>(p.wrapping_add(v * S::N), m[v]),
                    };
                }
            }
            let mut ap = op.a;
            let mut bp = op.b;
            // The same chains in two loops: the first also prefetches (a hint, no effect
            // on the results), the second does not pay for it.
            let pf_steps = op.prefetch.steps.min(op.steps);
            let mut pf = op.prefetch.p;
            for _ in 0..pf_steps {
                std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(pf as *const i8);
                pf = pf.wrapping_add(op.prefetch.stride);
                tile_step::<S, R, V, MASKED>(&mut acc, ap, op.a_row_stride, bp, &m);
                ap = ap.wrapping_add(op.a_step_stride);
                bp = bp.wrapping_add(op.b_step_stride);
            }
            for _ in pf_steps..op.steps {
                tile_step::<S, R, V, MASKED>(&mut acc, ap, op.a_row_stride, bp, &m);
                ap = ap.wrapping_add(op.a_step_stride);
                bp = bp.wrapping_add(op.b_step_stride);
            }
            for (i, row) in acc.iter().enumerate() {
                for (v, a) in row.iter().enumerate() {
                    store_lanes::<S, MASKED>(op.c.wrapping_add(i * op.c_row_stride + v * S::N), m[v], *a);
                }
            }
        }
    }

    /// A tile of `rows ≤ 8` rows (run-time) and `V` vectors of columns.
    ///
    /// # Safety
    ///
    /// `1 ≤ rows ≤ 8`, and the requirements of [`tile`] hold for `R = rows`.
    #[inline(always)]
    unsafe fn by_rows<S: Lanes, const V: usize, const MASKED: bool>(
        rows: usize,
        op: Operands,
        m: [S::Mask; 24],
    ) {
        unsafe {
            match rows {
                1 => tile::<S, 1, V, MASKED>(op, m),
                2 => tile::<S, 2, V, MASKED>(op, m),
                3 => tile::<S, 3, V, MASKED>(op, m),
                4 => tile::<S, 4, V, MASKED>(op, m),
                5 => tile::<S, 5, V, MASKED>(op, m),
                6 => tile::<S, 6, V, MASKED>(op, m),
                7 => tile::<S, 7, V, MASKED>(op, m),
                8 => tile::<S, 8, V, MASKED>(op, m),
                _ => unreachable!("tile of {rows} rows"),
            }
        }
    }

    /// A tile of `rows ≤ 8` rows and `cols ≤ VM·N` columns (`VM ≤ 4`).
    ///
    /// # Safety
    ///
    /// `1 ≤ rows ≤ 8`, `1 ≤ cols ≤ VM·N`, `VM ≤ 4`, and the requirements of [`tile`] hold for
    /// `rows` rows and the first `cols` columns (the lanes past `cols` are masked).
    #[inline(always)]
    unsafe fn block<S: Lanes, const VM: usize>(rows: usize, cols: usize, op: Operands) {
        let n = S::N;
        let nv = cols.div_ceil(n);
        let mut m = [S::first(n); 24];
        m[nv - 1] = S::first(cols - (nv - 1) * n);
        let masked = !cols.is_multiple_of(n);
        unsafe {
            match (nv, masked) {
                (1, false) => by_rows::<S, 1, false>(rows, op, m),
                (1, true) => by_rows::<S, 1, true>(rows, op, m),
                (2, false) if VM >= 2 => by_rows::<S, 2, false>(rows, op, m),
                (2, true) if VM >= 2 => by_rows::<S, 2, true>(rows, op, m),
                (3, false) if VM >= 3 => by_rows::<S, 3, false>(rows, op, m),
                (3, true) if VM >= 3 => by_rows::<S, 3, true>(rows, op, m),
                (4, false) if VM >= 4 => by_rows::<S, 4, false>(rows, op, m),
                (4, true) if VM >= 4 => by_rows::<S, 4, true>(rows, op, m),
                _ => unreachable!("tile of {cols} columns"),
            }
        }
    }

    /// [`super::linear_forward_head`] on lanes of `S`: `RM × VM` register tiles, and for a
    /// single row tiles `WIDE` vectors wide.
    ///
    /// # Safety
    ///
    /// The CPU supports the instructions of `S` (AVX2 and FMA for `__m256`, AVX-512F for
    /// `__m512`; see [`Lanes`]), and the caller is compiled with them enabled.
    /// `x` holds `n × inp` values, `wt` `inp × out`, `b` `out`, `y` `n × cols`, and
    /// `cols ≤ out`; `RM ≤ 8`, `VM ≤ 4` and `WIDE ≤ 24`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn forward<S: Lanes, const RM: usize, const VM: usize, const WIDE: usize>(
        x: &[f32],
        wt: &[f32],
        b: &[f32],
        y: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        cols: usize,
        next: Option<Next<'_>>,
    ) {
        // The first `cols ≤ out` outputs (`y` is n × cols).
        let mut o0 = 0;
        // A single row (one action): tiles `WIDE` vectors wide stream each `wt` row in one
        // long run, which is what limits this case (the weights come from L2).
        if n == 1 && WIDE > VM {
            let ww = WIDE * S::N;
            while cols - o0 >= ww {
                let op = Operands {
                    a: x.as_ptr(),
                    a_row_stride: inp,
                    a_step_stride: 1,
                    b: wt.as_ptr().wrapping_add(o0),
                    b_step_stride: out,
                    steps: inp,
                    c: y[o0..].as_mut_ptr(),
                    c_row_stride: cols,
                    init: Init::Row(b[o0..].as_ptr()),
                    prefetch: Prefetch::NONE,
                };
                let m = [S::first(S::N); 24];
                // SAFETY: one row and `ww` full columns, all in bounds.
                unsafe { tile::<S, 1, WIDE, false>(op, m) };
                o0 += ww;
            }
        }
        // SAFETY: the caller guarantees the slice lengths (`x` n × inp, `wt` inp × out, `b`
        // out, `y` n × cols).
        unsafe { matmul::<S, RM, VM>(x, wt, out, Some(b), y, n, inp, cols, o0, false, next) }
    }

    /// Rows from which the AVX2 forward kernel packs its panels of `wt` (below, the packing
    /// costs more than the strided reads of `wt` it saves).
    const PACKED_MIN_ROWS: usize = 24;
    /// Steps (`k`) per packed block of a panel.
    const PACK_K: usize = 384;
    /// Widest packed panel, floats.
    const PACK_N: usize = 16;

    /// [`super::linear_forward_head`] with each `VM·N`-wide panel of `wt` copied, `PACK_K`
    /// rows at a time, into a contiguous stack block that every tile of rows then reads
    /// from the L1 cache (strided rows of a wide `wt` would not stay there). Chains longer
    /// than a block continue from the partial sums stored in `y` (a store and reload of an
    /// `f32` is lossless), so each is the same chain in the same order.
    ///
    /// # Safety
    ///
    /// As [`forward`], and `VM·N ≤ PACK_N`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn forward_packed<S: Lanes, const RM: usize, const VM: usize>(
        x: &[f32],
        wt: &[f32],
        b: &[f32],
        y: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        cols_all: usize,
        next: Option<Next<'_>>,
    ) {
        let _ = next;
        let w = VM * S::N;
        debug_assert!(w <= PACK_N);
        if inp == 0 {
            // Chains of no terms: the bias.
            for r in 0..n {
                y[r * cols_all..(r + 1) * cols_all].copy_from_slice(&b[..cols_all]);
            }
            return;
        }
        let mut pack = MaybeUninit::<[f32; PACK_K * PACK_N]>::uninit();
        let pp = pack.as_mut_ptr() as *mut f32;
        let mut o0 = 0;
        while o0 < cols_all {
            let cols = w.min(cols_all - o0);
            let nv = cols.div_ceil(S::N);
            let mut m = [S::first(S::N); 4];
            m[nv - 1] = S::first(cols - (nv - 1) * S::N);
            let mut k0 = 0;
            while k0 < inp {
                let kc = PACK_K.min(inp - k0);
                // P[t][j] = wt[k0 + t][o0 + j] (zero for j >= cols).
                for t in 0..kc {
                    let src = wt.as_ptr().wrapping_add((k0 + t) * out + o0);
                    for v in 0..VM {
                        // SAFETY: the lanes of `m[v]` (none for v ≥ nv) are columns < cols
                        // of row k0 + t of wt; the store is inside the `kc × w` pack.
                        unsafe {
                            let lanes = if v < nv { S::load_m(src.add(v * S::N), m[v]) } else { S::zero() };
                            S::store(pp.add(t * w + v * S::N), lanes);
                        }
                    }
                }
                let init = if k0 == 0 { Init::Row(b[o0..].as_ptr()) } else { Init::Load };
                let mut r0 = 0;
                while r0 < n {
                    let rows = tile_rows::<S, RM>(n - r0);
                    let op = Operands {
                        a: x.as_ptr().wrapping_add(r0 * inp + k0),
                        a_row_stride: inp,
                        a_step_stride: 1,
                        b: pp,
                        b_step_stride: w,
                        steps: kc,
                        c: y[r0 * cols_all + o0..].as_mut_ptr(),
                        c_row_stride: cols_all,
                        init,
                        prefetch: Prefetch::NONE,
                    };
                    // SAFETY: A and C are in bounds (clipped), B reads the initialised
                    // `kc × w` packed block.
                    unsafe { block::<S, VM>(rows, cols, op) };
                    r0 += rows;
                }
                k0 += kc;
            }
            o0 += cols;
        }
    }

    /// `C[n×cols] = A[n×steps] · B[steps×cols]` (row-major, chains over the steps in
    /// order) for the columns from `o0` on, starting from the bias row `bias`, from the
    /// current `c` (`load`) or from zero.
    ///
    /// B is walked one panel of columns at a time, each panel by every tile of rows; on a
    /// small `n` (the rows routed to one member of an ensemble) the first tile of a panel
    /// would wait for B from memory. So the first four tiles of a panel also prefetch one
    /// address per step: the `i`-th tile the `i`-th line of each row of the next panel (or,
    /// in the last panel, of the first panel of `next`).
    ///
    /// # Safety
    ///
    /// The CPU supports the instructions of `S` (AVX2 and FMA for `__m256`, AVX-512F for
    /// `__m512`; see [`Lanes`]), and the caller is compiled with them enabled.
    /// `a` holds `n × steps` values, `b` at least `(steps − 1)·ldb + cols_all` (rows of
    /// `ldb ≥ cols_all`), `bias` (when given) `cols_all`, and `c` `n × cols_all`;
    /// `RM ≤ 8` and `VM ≤ 4`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn matmul<S: Lanes, const RM: usize, const VM: usize>(
        a: &[f32],
        b: &[f32],
        ldb: usize,
        bias: Option<&[f32]>,
        c: &mut [f32],
        n: usize,
        steps: usize,
        cols_all: usize,
        mut o0: usize,
        load: bool,
        next: Option<Next<'_>>,
    ) {
        // `cols_all` columns of B (row length `ldb ≥ cols_all`) into C (row length
        // `cols_all`).
        // Where a row's lines of a 48-float panel start, whatever its alignment.
        const LINES: [usize; 4] = [0, 16, 32, 47];
        let w = VM * S::N;
        while o0 < cols_all {
            let cols = w.min(cols_all - o0);
            // The panel to prefetch: (start, row length, columns from the start on).
            let ahead = if o0 + cols < cols_all {
                Some((b.as_ptr().wrapping_add(o0 + cols), ldb, cols_all - o0 - cols))
            } else {
                next.filter(|nx| nx.cols > 0 && !nx.w.is_empty()).map(|nx| (nx.w.as_ptr(), nx.cols, nx.cols))
            };
            let mut r0 = 0;
            while r0 < n {
                // The first four tiles of the panel, one line of each row each.
                let tile = r0 / RM;
                let pf = match ahead {
                    Some((p, ld, width)) if tile < LINES.len() => {
                        Prefetch { p: p.wrapping_add(LINES[tile].min(width - 1)), stride: ld, steps }
                    }
                    _ => Prefetch::NONE,
                };
                let rows = RM.min(n - r0);
                let init = match bias {
                    Some(bv) => Init::Row(bv[o0..].as_ptr()),
                    None if load => Init::Load,
                    None => Init::Zero,
                };
                let op = Operands {
                    a: a[r0 * steps..].as_ptr(),
                    a_row_stride: steps,
                    a_step_stride: 1,
                    b: b.as_ptr().wrapping_add(o0),
                    b_step_stride: ldb,
                    steps,
                    c: c[r0 * cols_all + o0..].as_mut_ptr(),
                    c_row_stride: cols_all,
                    init,
                    prefetch: pf,
                };
                // SAFETY: every A, B and C element the tile touches is in bounds (rows, cols
                // and steps are clipped to the matrices); lanes past `cols` are masked.
                unsafe { block::<S, VM>(rows, cols, op) };
                r0 += rows;
            }
            o0 += cols;
        }
    }

    /// Rows of the next tile when `rem` rows are left, tiles of at most `RM` rows: on AVX2 (a
    /// compile-time branch) the rows spread evenly over the tiles left (38 rows as
    /// 6, 6, 6, 5, 5, 5, 5 rather than six 6s and a 2, whose few accumulators would wait on
    /// the fma latency), otherwise `RM` while it lasts.
    #[inline(always)]
    fn tile_rows<S: Lanes, const RM: usize>(rem: usize) -> usize {
        if S::N == 8 { rem.div_ceil(rem.div_ceil(RM)) } else { RM.min(rem) }
    }

    /// Floats per cache line.
    const LINE: usize = 16;

    /// Rows per chunk of the weight gradient.
    const PARAMS_T: usize = 64;

    /// Width of the packed block of `wt` columns (at least the widest tile).
    const PACK_W: usize = 48;
    /// Number of `out` entries packed at a time.
    const PACK_O: usize = 256;

    /// [`super::linear_backward_input`] on lanes of `S`, through the packed block of `wt`
    /// columns on the stack.
    ///
    /// # Safety
    ///
    /// The CPU supports the instructions of `S` (AVX2 and FMA for `__m256`, AVX-512F for
    /// `__m512`; see [`Lanes`]), and the caller is compiled with them enabled.
    /// `dy` holds `n × out` values, `wt` `inp × out` and `dx` `n × inp`; `RM ≤ 8` and
    /// `VM·N ≤ PACK_W`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn backward_input<S: Lanes, const RM: usize, const VM: usize>(
        dy: &[f32],
        wt: &[f32],
        dx: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        accumulate: bool,
    ) {
        if n == 0 || inp == 0 {
            return;
        }
        if out == 0 {
            if !accumulate {
                dx.fill(0.0);
            }
            return;
        }
        let w = VM * S::N;
        debug_assert!(w <= PACK_W);
        let mut pack = MaybeUninit::<[f32; PACK_W * PACK_O]>::uninit();
        let pp = pack.as_mut_ptr() as *mut f32;
        // Gather indices are i32 lane offsets `l·out`.
        let gather = out.checked_mul(S::N).is_some_and(|m| m <= i32::MAX as usize);
        let mut k0 = 0;
        while k0 < inp {
            let cols = w.min(inp - k0);
            let mut o0 = 0;
            while o0 < out {
                let ob = PACK_O.min(out - o0);
                // P[t][j] = wt[k0 + j][o0 + t] (zero for j >= cols), gathered one vector of
                // j at a time.
                if S::N == 8 {
                    // AVX2 (a compile-time branch): 8 × 8 register transposes, cheaper than
                    // gathers on this path's CPUs.
                    // SAFETY: as the gathers below (the same elements read and written).
                    unsafe { pack_transposed_avx2(wt.as_ptr(), out, k0, cols, o0, ob, w, pp) };
                } else if gather {
                    for v in 0..VM {
                        let j0 = v * S::N;
                        let m = S::first(cols.saturating_sub(j0));
                        let src = wt.as_ptr().wrapping_add((k0 + j0) * out + o0);
                        for t in 0..ob {
                            // SAFETY: lanes l < cols - j0 read wt[k0 + j0 + l][o0 + t], in
                            // bounds; the store is inside the `ob × w` pack.
                            unsafe { S::store(pp.add(t * w + j0), S::gather_m(src.wrapping_add(t), out, m)) };
                        }
                    }
                } else {
                    for j in 0..w {
                        for t in 0..ob {
                            let v = if j < cols { wt[(k0 + j) * out + o0 + t] } else { 0.0 };
                            // SAFETY: t·w + j < ob·w ≤ PACK_W·PACK_O.
                            unsafe { pp.add(t * w + j).write(v) };
                        }
                    }
                }
                let init = if o0 == 0 && !accumulate { Init::Zero } else { Init::Load };
                let mut r0 = 0;
                while r0 < n {
                    let rows = tile_rows::<S, RM>(n - r0);
                    let op = Operands {
                        a: dy[r0 * out + o0..].as_ptr(),
                        a_row_stride: out,
                        a_step_stride: 1,
                        b: pp,
                        b_step_stride: w,
                        steps: ob,
                        c: dx[r0 * inp + k0..].as_mut_ptr(),
                        c_row_stride: inp,
                        init,
                        prefetch: Prefetch::NONE,
                    };
                    // SAFETY: A and C are in bounds (clipped), B reads the initialised
                    // `ob × w` packed block.
                    unsafe { block::<S, VM>(rows, cols, op) };
                    r0 += rows;
                }
                o0 += ob;
            }
            k0 += cols;
        }
    }

    /// `P[t][j] = wt[(k0 + j)·out + o0 + t]` for `t < ob`, `j < w` (zero for `j ≥ cols`), by
    /// 8 × 8 transposes in AVX registers.
    ///
    /// # Safety
    ///
    /// The CPU supports AVX2 and the caller is compiled with it enabled; `w` is a multiple of
    /// 8, `cols ≤ w`, rows `k0..k0 + cols` of `wt` (row length `out`) hold the columns
    /// `o0..o0 + ob`, and `p` is valid for `ob × w` writes.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn pack_transposed_avx2(
        wt: *const f32,
        out: usize,
        k0: usize,
        cols: usize,
        o0: usize,
        ob: usize,
        w: usize,
        p: *mut f32,
    ) {
        use std::arch::x86_64::*;
        unsafe {
            let mut j0 = 0;
            while j0 < w {
                let mut t0 = 0;
                while t0 < ob {
                    let tn = 8.min(ob - t0);
                    let m = <__m256 as Lanes>::first(tn);
                    let mut r = [_mm256_setzero_ps(); 8];
                    for (l, rl) in r.iter_mut().enumerate() {
                        if j0 + l < cols {
                            let src = wt.add((k0 + j0 + l) * out + o0 + t0);
                            *rl = if tn == 8 {
                                _mm256_loadu_ps(src)
                            } else {
                                <__m256 as Lanes>::load_m(src, m)
                            };
                        }
                    }
                    let t0v = _mm256_unpacklo_ps(r[0], r[1]);
                    let t1v = _mm256_unpackhi_ps(r[0], r[1]);
                    let t2v = _mm256_unpacklo_ps(r[2], r[3]);
                    let t3v = _mm256_unpackhi_ps(r[2], r[3]);
                    let t4v = _mm256_unpacklo_ps(r[4], r[5]);
                    let t5v = _mm256_unpackhi_ps(r[4], r[5]);
                    let t6v = _mm256_unpacklo_ps(r[6], r[7]);
                    let t7v = _mm256_unpackhi_ps(r[6], r[7]);
                    let s0 = _mm256_shuffle_ps::<0x44>(t0v, t2v);
                    let s1 = _mm256_shuffle_ps::<0xEE>(t0v, t2v);
                    let s2 = _mm256_shuffle_ps::<0x44>(t1v, t3v);
                    let s3 = _mm256_shuffle_ps::<0xEE>(t1v, t3v);
                    let s4 = _mm256_shuffle_ps::<0x44>(t4v, t6v);
                    let s5 = _mm256_shuffle_ps::<0xEE>(t4v, t6v);
                    let s6 = _mm256_shuffle_ps::<0x44>(t5v, t7v);
                    let s7 = _mm256_shuffle_ps::<0xEE>(t5v, t7v);
                    let c = [
                        _mm256_permute2f128_ps::<0x20>(s0, s4),
                        _mm256_permute2f128_ps::<0x20>(s1, s5),
                        _mm256_permute2f128_ps::<0x20>(s2, s6),
                        _mm256_permute2f128_ps::<0x20>(s3, s7),
                        _mm256_permute2f128_ps::<0x31>(s0, s4),
                        _mm256_permute2f128_ps::<0x31>(s1, s5),
                        _mm256_permute2f128_ps::<0x31>(s2, s6),
                        _mm256_permute2f128_ps::<0x31>(s3, s7),
                    ];
                    for (i, ci) in c.iter().enumerate().take(tn) {
                        _mm256_storeu_ps(p.add((t0 + i) * w + j0), *ci);
                    }
                    t0 += 8;
                }
                j0 += 8;
            }
        }
    }

    /// `dX[n×in] = dY[n×out] · W[out×in]` from the untransposed weights: the forward
    /// kernel's shape, chains over `out`.
    ///
    /// # Safety
    ///
    /// The CPU supports the instructions of `S` (AVX2 and FMA for `__m256`, AVX-512F for
    /// `__m512`; see [`Lanes`]), and the caller is compiled with them enabled.
    /// `dy` holds `n × out` values, `w` `out × inp` and `dx` `n × inp`; `RM ≤ 8` and
    /// `VM ≤ 4`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn backward_input_w<S: Lanes, const RM: usize, const VM: usize>(
        dy: &[f32],
        w: &[f32],
        dx: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        accumulate: bool,
        next: Option<Next<'_>>,
    ) {
        if n == 0 || inp == 0 {
            return;
        }
        if out == 0 {
            if !accumulate {
                dx.fill(0.0);
            }
            return;
        }
        // SAFETY: the caller guarantees the slice lengths (`dy` n × out, `w` out × inp, `dx`
        // n × inp).
        unsafe { matmul::<S, RM, VM>(dy, w, inp, None, dx, n, out, inp, 0, accumulate, next) }
    }

    /// [`super::linear_backward_params`] on lanes of `S` (with `SET`,
    /// [`super::linear_backward_params_set`]).
    ///
    /// # Safety
    ///
    /// The CPU supports the instructions of `S` (AVX2 and FMA for `__m256`, AVX-512F for
    /// `__m512`; see [`Lanes`]), and the caller is compiled with them enabled.
    /// `dy` holds `n × out` values, `x` `n × inp`, `dwt` `inp × out` and `db` `out`;
    /// `RM ≤ 8` and `VM ≤ 4`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn backward_params<S: Lanes, const RM: usize, const VM: usize, const SET: bool>(
        dy: &[f32],
        x: &[f32],
        dwt: &mut [f32],
        db: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        cols: (usize, usize),
    ) {
        // Only the columns `oa .. ob` of `dwt` and `db` (all of them, or one task's share).
        let (oa, ob) = cols;
        if SET && n == 0 {
            for k in 0..inp {
                dwt[k * out + oa..k * out + ob].fill(0.0);
            }
            db[oa..ob].fill(0.0);
            return;
        }
        let w = VM * S::N;
        // The rows in chunks of `PARAMS_T`: a chunk's rows of `x` and `dy` stay in the cache
        // across all the tiles of `dwt`, and each chain continues from the stored partial
        // sum, chunk after chunk in row order (a store and reload is lossless). The next
        // chunk's rows of `x` (contiguous) are prefetched by this chunk's first tiles, one
        // line per step.
        let mut t0 = 0;
        while t0 < n {
            let steps = PARAMS_T.min(n - t0);
            let next = t0 + steps;
            let next_len = PARAMS_T.min(n - next) * inp;
            let mut tile = 0;
            let mut o0 = oa;
            while o0 < ob {
                let cols = w.min(ob - o0);
                let mut k0 = 0;
                while k0 < inp {
                    let rows = tile_rows::<S, RM>(inp - k0);
                    let from = tile * steps * LINE;
                    let pf = if from < next_len {
                        Prefetch { p: x.as_ptr().wrapping_add(next * inp + from), stride: LINE, steps }
                    } else {
                        Prefetch::NONE
                    };
                    let op = Operands {
                        a: x.as_ptr().wrapping_add(t0 * inp + k0),
                        a_row_stride: 1,
                        a_step_stride: inp,
                        b: dy.as_ptr().wrapping_add(t0 * out + o0),
                        b_step_stride: out,
                        steps,
                        c: dwt[k0 * out + o0..].as_mut_ptr(),
                        c_row_stride: out,
                        // Overwriting: the first chunk's chains start from +0.
                        init: if SET && t0 == 0 { Init::Zero } else { Init::Load },
                        prefetch: pf,
                    };
                    // SAFETY: A reads x[t·inp + k0 + i] and B reads dy[t·out + o0 + j] for
                    // t0 ≤ t < t0 + steps ≤ n, i < rows, j < cols (masked), all in bounds; C
                    // is dwt's block.
                    unsafe { block::<S, VM>(rows, cols, op) };
                    k0 += rows;
                    tile += 1;
                }
                o0 += cols;
            }
            t0 += steps;
        }
        // db[o] += dy[0][o] + dy[1][o] + … (plain additions in row order).
        let mut o0 = oa;
        while o0 < ob {
            let cols = S::N.min(ob - o0);
            let m = S::first(cols);
            // SAFETY: the lanes selected by `m` are db[o0..o0+cols] and dy[r][o0..o0+cols].
            unsafe {
                let mut acc = if SET { S::zero() } else { S::load_m(db.as_ptr().add(o0), m) };
                for r in 0..n {
                    acc = S::add(acc, S::load_m(dy.as_ptr().add(r * out + o0), m));
                }
                S::store_m(db.as_mut_ptr().add(o0), m, acc);
            }
            o0 += cols;
        }
    }

    // Register tiles: AVX-512 8 rows × 48 columns (24 accumulators of 32 registers), AVX2
    // 6 rows × 16 columns (12 of 16).

    /// # Safety
    ///
    /// The CPU supports AVX-512F ([`super::Path::Avx512`] is supported). `x` holds
    /// `n × inp` values, `wt` `inp × out`, `b` `out`, `y` `n × cols`, and `cols ≤ out`.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn forward_avx512(
        x: &[f32],
        wt: &[f32],
        b: &[f32],
        y: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        cols: usize,
        next: Option<Next<'_>>,
    ) {
        unsafe { forward::<__m512, 8, 3, 16>(x, wt, b, y, n, inp, out, cols, next) }
    }

    /// # Safety
    ///
    /// The CPU supports AVX2 and FMA ([`super::Path::Avx2`] is supported). `x` holds
    /// `n × inp` values, `wt` `inp × out`, `b` `out`, `y` `n × cols`, and `cols ≤ out`.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn forward_avx2(
        x: &[f32],
        wt: &[f32],
        b: &[f32],
        y: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        cols: usize,
        next: Option<Next<'_>>,
    ) {
        if n >= PACKED_MIN_ROWS {
            unsafe { forward_packed::<__m256, 6, 2>(x, wt, b, y, n, inp, out, cols, next) }
        } else {
            unsafe { forward::<__m256, 6, 2, 12>(x, wt, b, y, n, inp, out, cols, next) }
        }
    }

    /// # Safety
    ///
    /// The CPU supports AVX-512F ([`super::Path::Avx512`] is supported). `dy` holds
    /// `n × out` values, `wt` `inp × out` and `dx` `n × inp`.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn backward_input_avx512(
        dy: &[f32],
        wt: &[f32],
        dx: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        accumulate: bool,
    ) {
        unsafe { backward_input::<__m512, 8, 3>(dy, wt, dx, n, inp, out, accumulate) }
    }

    /// # Safety
    ///
    /// The CPU supports AVX2 and FMA ([`super::Path::Avx2`] is supported). `dy` holds
    /// `n × out` values, `wt` `inp × out` and `dx` `n × inp`.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn backward_input_avx2(
        dy: &[f32],
        wt: &[f32],
        dx: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        accumulate: bool,
    ) {
        unsafe { backward_input::<__m256, 6, 2>(dy, wt, dx, n, inp, out, accumulate) }
    }

    /// # Safety
    ///
    /// The CPU supports AVX-512F ([`super::Path::Avx512`] is supported). `dy` holds
    /// `n × out` values, `w` `out × inp` and `dx` `n × inp`.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn backward_input_w_avx512(
        dy: &[f32],
        w: &[f32],
        dx: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        accumulate: bool,
        next: Option<Next<'_>>,
    ) {
        unsafe { backward_input_w::<__m512, 8, 3>(dy, w, dx, n, inp, out, accumulate, next) }
    }

    /// # Safety
    ///
    /// The CPU supports AVX2 and FMA ([`super::Path::Avx2`] is supported). `dy` holds
    /// `n × out` values, `w` `out × inp` and `dx` `n × inp`.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn backward_input_w_avx2(
        dy: &[f32],
        w: &[f32],
        dx: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        accumulate: bool,
        next: Option<Next<'_>>,
    ) {
        unsafe { backward_input_w::<__m256, 6, 2>(dy, w, dx, n, inp, out, accumulate, next) }
    }

    /// # Safety
    ///
    /// The CPU supports AVX-512F ([`super::Path::Avx512`] is supported). `dy` holds
    /// `n × out` values, `x` `n × inp`, `dwt` `inp × out` and `db` `out`.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn backward_params_avx512(
        dy: &[f32],
        x: &[f32],
        dwt: &mut [f32],
        db: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        cols: (usize, usize),
    ) {
        unsafe { backward_params::<__m512, 8, 3, false>(dy, x, dwt, db, n, inp, out, cols) }
    }

    /// # Safety
    ///
    /// The CPU supports AVX2 and FMA ([`super::Path::Avx2`] is supported). `dy` holds
    /// `n × out` values, `x` `n × inp`, `dwt` `inp × out` and `db` `out`.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn backward_params_avx2(
        dy: &[f32],
        x: &[f32],
        dwt: &mut [f32],
        db: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        cols: (usize, usize),
    ) {
        unsafe { backward_params::<__m256, 6, 2, false>(dy, x, dwt, db, n, inp, out, cols) }
    }

    /// # Safety
    ///
    /// The CPU supports AVX-512F ([`super::Path::Avx512`] is supported). `dy` holds
    /// `n × out` values, `x` `n × inp`, `dwt` `inp × out` and `db` `out`.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn backward_params_set_avx512(
        dy: &[f32],
        x: &[f32],
        dwt: &mut [f32],
        db: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        cols: (usize, usize),
    ) {
        unsafe { backward_params::<__m512, 8, 3, true>(dy, x, dwt, db, n, inp, out, cols) }
    }

    /// # Safety
    ///
    /// The CPU supports AVX2 and FMA ([`super::Path::Avx2`] is supported). `dy` holds
    /// `n × out` values, `x` `n × inp`, `dwt` `inp × out` and `db` `out`.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn backward_params_set_avx2(
        dy: &[f32],
        x: &[f32],
        dwt: &mut [f32],
        db: &mut [f32],
        n: usize,
        inp: usize,
        out: usize,
        cols: (usize, usize),
    ) {
        unsafe { backward_params::<__m256, 6, 2, true>(dy, x, dwt, db, n, inp, out, cols) }
    }
}
