//! The matrix kernels: every SIMD path equals the scalar path bit for bit, and the scalar path
//! is a correct matrix product.

#[path = "support/values.rs"]
mod values;

use ites::math::gemm::{self, Path};
use ites::math::{Rng, available_paths, best_path};
use values::bits;

/// Random values in [-1, 1) with some exact ±0 and tiny (subnormal) entries mixed in, so sign
/// of zero and subnormal handling are compared too.
fn random(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| match rng.below(40) {
            0 => 0.0,
            1 => -0.0,
            2 => rng.range_f32(-1.0, 1.0) * 1e-39,
            _ => rng.range_f32(-1.0, 1.0),
        })
        .collect()
}

/// The kernels on `path` from the same inputs: `[y, dx, dx (accumulated), dwt, db, dx and
/// dx (accumulated) from the untransposed weights]`.
fn run_all(path: Path, seed: u64, n: usize, inp: usize, out: usize) -> [Vec<f32>; 9] {
    let mut rng = Rng::stream_indexed(seed, "gemm.case", (n * 1_000_000 + inp * 1000 + out) as u64);
    let x = random(&mut rng, n * inp);
    let wt = random(&mut rng, inp * out);
    let b = random(&mut rng, out);
    let dy = random(&mut rng, n * out);
    let dx0 = random(&mut rng, n * inp);
    let dwt0 = random(&mut rng, inp * out);
    let db0 = random(&mut rng, out);

    let mut y = vec![f32::NAN; n * out];
    gemm::linear_forward_with(path, &x, &wt, &b, &mut y, n, inp, out).unwrap();
    let mut dx = vec![f32::NAN; n * inp];
    gemm::linear_backward_input_with(path, &dy, &wt, &mut dx, n, inp, out, false).unwrap();
    let mut dx_acc = dx0.clone();
    gemm::linear_backward_input_with(path, &dy, &wt, &mut dx_acc, n, inp, out, true).unwrap();
    let mut dwt = dwt0.clone();
    let mut db = db0.clone();
    gemm::linear_backward_params_with(path, &dy, &x, &mut dwt, &mut db, n, inp, out).unwrap();
    let mut w = vec![f32::NAN; inp * out];
    gemm::transpose(&wt, &mut w, inp, out);
    let mut dx_w = vec![f32::NAN; n * inp];
    gemm::linear_backward_input_wt_with(path, &dy, &w, &mut dx_w, n, inp, out, false).unwrap();
    let mut dx_w_acc = dx0.clone();
    gemm::linear_backward_input_wt_with(path, &dy, &w, &mut dx_w_acc, n, inp, out, true).unwrap();
    // Overwriting weight gradient, from garbage (it must not read it).
    let mut dwt_set = vec![f32::NAN; inp * out];
    let mut db_set = vec![f32::NAN; out];
    gemm::linear_backward_params_set_with(path, &dy, &x, &mut dwt_set, &mut db_set, n, inp, out).unwrap();
    [y, dx, dx_acc, dwt, db, dx_w, dx_w_acc, dwt_set, db_set]
}

fn compare_paths(n: usize, inp: usize, out: usize) {
    let reference = run_all(Path::Scalar, 1, n, inp, out);
    let what = [
        "forward",
        "backward_input",
        "backward_input(accumulate)",
        "dwt",
        "db",
        "backward_input_wt",
        "backward_input_wt(accumulate)",
        "dwt (set)",
        "db (set)",
    ];
    // Overwriting equals zeroing then accumulating.
    {
        let mut rng = Rng::stream_indexed(1, "gemm.case", (n * 1_000_000 + inp * 1000 + out) as u64);
        let x = random(&mut rng, n * inp);
        let _wt = random(&mut rng, inp * out);
        let _b = random(&mut rng, out);
        let dy = random(&mut rng, n * out);
        let (mut dwt0, mut db0) = (vec![0.0f32; inp * out], vec![0.0f32; out]);
        gemm::linear_backward_params_with(Path::Scalar, &dy, &x, &mut dwt0, &mut db0, n, inp, out).unwrap();
        assert!(
            bits(&dwt0) == bits(&reference[7]) && bits(&db0) == bits(&reference[8]),
            "set ≠ zero + accumulate"
        );
    }
    // The untransposed-weights kernel runs the same chains as the packed one.
    assert!(
        bits(&reference[1]) == bits(&reference[5]),
        "backward_input_wt ≠ backward_input at n={n} in={inp} out={out}"
    );
    assert!(bits(&reference[2]) == bits(&reference[6]), "accumulating backward_input_wt ≠ backward_input");
    for &path in available_paths() {
        let got = run_all(path, 1, n, inp, out);
        for ((w, r), g) in what.iter().zip(&reference).zip(&got) {
            assert!(bits(r) == bits(g), "{w} differs on {path:?} at n={n} in={inp} out={out}");
        }
    }
}

#[test]
fn every_path_matches_scalar_bits_on_odd_shapes() {
    let sizes = [1, 2, 15, 16, 17, 31, 32, 33, 47, 300];
    let rows = [0, 1, 3, 8, 9, 13];
    for &inp in &sizes {
        for &out in &sizes {
            for &n in &rows {
                compare_paths(n, inp, out);
            }
        }
    }
}

#[test]
fn every_path_matches_scalar_bits_on_benchmark_shapes() {
    for (n, inp, out) in [(128, 300, 300), (128, 40, 300), (256, 38, 200), (37, 200, 600), (5, 600, 7)] {
        compare_paths(n, inp, out);
    }
}

/// Shapes past the packed kernels' block sizes and thresholds: row counts around the packed
/// forward's minimum, chains longer than one packed block (and exactly one or two), thin
/// column and row tails.
#[test]
fn every_path_matches_scalar_bits_on_packed_shapes() {
    for (n, inp, out) in [
        (23, 50, 33),
        (24, 50, 33),
        (25, 1, 17),
        (31, 384, 24),
        (26, 385, 40),
        (40, 769, 9),
        (29, 1000, 31),
        (64, 40, 200),
        (30, 38, 8),
        (27, 24, 1),
        (48, 7, 300),
    ] {
        compare_paths(n, inp, out);
    }
}

#[test]
fn random_shapes_match_scalar_bits() {
    let mut rng = Rng::stream(3, "gemm.shapes");
    for _ in 0..60 {
        let n = rng.index(40);
        let inp = 1 + rng.index(80);
        let out = 1 + rng.index(80);
        compare_paths(n, inp, out);
    }
}

#[test]
fn empty_dimensions() {
    for &path in available_paths() {
        // in = 0: y = b, dx is empty, dwt empty, db += Σ dy.
        let b = [1.5f32, -2.0, 0.25];
        let mut y = [0.0f32; 6];
        gemm::linear_forward_with(path, &[], &[], &b, &mut y, 2, 0, 3).unwrap();
        assert_eq!(y, [1.5, -2.0, 0.25, 1.5, -2.0, 0.25], "{path:?}");
        let mut db = [1.0f32, 2.0, 3.0];
        gemm::linear_backward_params_with(
            path,
            &[1.0, 1.0, 1.0, 2.0, 2.0, 2.0],
            &[],
            &mut [],
            &mut db,
            2,
            0,
            3,
        )
        .unwrap();
        assert_eq!(db, [4.0, 5.0, 6.0], "{path:?}");
        // out = 0: dx = 0 (overwrite) or unchanged (accumulate).
        let mut dx = [7.0f32; 4];
        gemm::linear_backward_input_with(path, &[], &[], &mut dx, 2, 2, 0, true).unwrap();
        assert_eq!(dx, [7.0; 4], "{path:?}");
        gemm::linear_backward_input_with(path, &[], &[], &mut dx, 2, 2, 0, false).unwrap();
        assert_eq!(dx, [0.0; 4], "{path:?}");
        // n = 0: dwt and db unchanged.
        let mut dwt = [3.0f32; 6];
        let mut db = [1.0f32; 3];
        gemm::linear_backward_params_with(path, &[], &[], &mut dwt, &mut db, 0, 2, 3).unwrap();
        assert_eq!((dwt, db), ([3.0; 6], [1.0; 3]), "{path:?}");
    }
}

/// The scalar path against a naive f64 product: each entry within a tolerance relative to the
/// sum of absolute terms (a dropped, doubled or misplaced term fails by far).
#[test]
fn scalar_path_is_a_correct_matrix_product() {
    let (n, inp, out) = (9, 37, 21);
    let mut rng = Rng::stream(11, "gemm.reference");
    let x = random(&mut rng, n * inp);
    let wt = random(&mut rng, inp * out);
    let b = random(&mut rng, out);
    let dy = random(&mut rng, n * out);
    let close = |got: f32, want: f64, mag: f64, what: &str| {
        assert!((got as f64 - want).abs() <= 1e-6 * mag + 1e-30, "{what}: {got} vs {want}");
    };

    let mut y = vec![0.0; n * out];
    gemm::linear_forward_with(Path::Scalar, &x, &wt, &b, &mut y, n, inp, out).unwrap();
    for r in 0..n {
        for o in 0..out {
            let mut s = b[o] as f64;
            let mut mag = (b[o] as f64).abs();
            for k in 0..inp {
                let t = x[r * inp + k] as f64 * wt[k * out + o] as f64;
                s += t;
                mag += t.abs();
            }
            close(y[r * out + o], s, mag, "forward");
        }
    }

    let dx0 = random(&mut rng, n * inp);
    let mut dx = dx0.clone();
    gemm::linear_backward_input_with(Path::Scalar, &dy, &wt, &mut dx, n, inp, out, true).unwrap();
    for r in 0..n {
        for k in 0..inp {
            let mut s = dx0[r * inp + k] as f64;
            let mut mag = s.abs();
            for o in 0..out {
                let t = dy[r * out + o] as f64 * wt[k * out + o] as f64;
                s += t;
                mag += t.abs();
            }
            close(dx[r * inp + k], s, mag, "backward_input");
        }
    }

    let dwt0 = random(&mut rng, inp * out);
    let db0 = random(&mut rng, out);
    let (mut dwt, mut db) = (dwt0.clone(), db0.clone());
    gemm::linear_backward_params_with(Path::Scalar, &dy, &x, &mut dwt, &mut db, n, inp, out).unwrap();
    for k in 0..inp {
        for o in 0..out {
            let mut s = dwt0[k * out + o] as f64;
            let mut mag = s.abs();
            for r in 0..n {
                let t = x[r * inp + k] as f64 * dy[r * out + o] as f64;
                s += t;
                mag += t.abs();
            }
            close(dwt[k * out + o], s, mag, "dwt");
        }
    }
    for o in 0..out {
        let mut s = db0[o] as f64;
        let mut mag = s.abs();
        for r in 0..n {
            s += dy[r * out + o] as f64;
            mag += (dy[r * out + o] as f64).abs();
        }
        close(db[o], s, mag, "db");
    }
}

/// The default entry points use the best path and so equal the scalar bits as well.
#[test]
fn default_entry_points_equal_scalar() {
    let (n, inp, out) = (7, 45, 33);
    let mut rng = Rng::stream(5, "gemm.default");
    let x = random(&mut rng, n * inp);
    let wt = random(&mut rng, inp * out);
    let b = random(&mut rng, out);
    let mut y0 = vec![0.0; n * out];
    let mut y1 = vec![0.0; n * out];
    gemm::linear_forward(&x, &wt, &b, &mut y0, n, inp, out);
    gemm::scalar::forward(&x, &wt, &b, &mut y1, n, inp, out);
    assert_eq!(bits(&y0), bits(&y1));
}

/// The first `cols` outputs alone are, on every path, the first `cols` columns of the full
/// product, bit for bit (one row, tails, a full tile, all outputs, none).
#[test]
fn head_of_the_outputs_equals_the_full_product_s_columns() {
    for &(n, inp, out) in &[(1, 38, 60), (21, 200, 60), (128, 30, 300), (9, 7, 5), (3, 4, 1)] {
        let mut rng = Rng::stream_indexed(8, "gemm.head", (n * 1_000_000 + inp * 1000 + out) as u64);
        let x = random(&mut rng, n * inp);
        let wt = random(&mut rng, inp * out);
        let b = random(&mut rng, out);
        for &p in available_paths() {
            let mut full = vec![f32::NAN; n * out];
            gemm::linear_forward_with(p, &x, &wt, &b, &mut full, n, inp, out).unwrap();
            for cols in [0, 1, out / 2, out.saturating_sub(1), out] {
                let mut head = vec![f32::NAN; n * cols];
                gemm::linear_forward_head_with(p, &x, &wt, &b, &mut head, n, inp, out, cols).unwrap();
                let want: Vec<f32> = full.chunks_exact(out).flat_map(|r| r[..cols].to_vec()).collect();
                assert_eq!(bits(&head), bits(&want), "{p:?} {n}×{inp}×{out}, first {cols}");
            }
        }
    }
}

/// The prefetch hint of the next product's weights changes nothing: the hinted entry points
/// give the unhinted ones' bits, for hints wider or narrower than the product, on one row,
/// on a routed member's handful of rows and on a batch.
#[test]
fn next_weights_hint_keeps_the_bits() {
    for &(n, inp, out) in
        &[(1, 38, 200), (5, 200, 60), (21, 200, 200), (21, 60, 200), (128, 40, 300), (9, 7, 1)]
    {
        let mut rng = Rng::stream_indexed(5, "gemm.next", (n * 1_000_000 + inp * 1000 + out) as u64);
        let x = random(&mut rng, n * inp);
        let wt = random(&mut rng, inp * out);
        let b = random(&mut rng, out);
        let dy = random(&mut rng, n * out);
        let mut w = vec![0.0f32; inp * out];
        gemm::transpose(&wt, &mut w, inp, out);
        let mut y = vec![f32::NAN; n * out];
        gemm::linear_forward(&x, &wt, &b, &mut y, n, inp, out);
        let mut dx = vec![f32::NAN; n * inp];
        gemm::linear_backward_input_wt(&dy, &w, &mut dx, n, inp, out, false);
        for cols in [1, 13, 48, 200, 301] {
            let next = random(&mut rng, 3 * cols);
            let hint = Some(gemm::Next { w: &next, cols });
            let mut y_h = vec![f32::NAN; n * out];
            gemm::linear_forward_head(&x, &wt, &b, &mut y_h, n, inp, out, out, hint);
            assert_eq!(bits(&y_h), bits(&y), "forward {n}×{inp}×{out}, hint {cols} wide");
            let mut dx_h = vec![f32::NAN; n * inp];
            gemm::linear_backward_input_wt_next(&dy, &w, &mut dx_h, n, inp, out, false, hint);
            assert_eq!(bits(&dx_h), bits(&dx), "backward_input_wt {n}×{inp}×{out}, hint {cols} wide");
        }
    }
}

#[test]
fn path_availability_is_reported() {
    let avail = available_paths();
    assert_eq!(avail[0], Path::Scalar);
    assert!(avail.contains(&best_path()));
    for p in Path::ALL {
        let mut y = [0.0f32; 1];
        let r = gemm::linear_forward_with(p, &[1.0], &[2.0], &[0.5], &mut y, 1, 1, 1);
        assert_eq!(r.is_ok(), p.is_supported(), "{p:?}");
        assert_eq!(avail.contains(&p), p.is_supported(), "{p:?}");
        if r.is_ok() {
            assert_eq!(y[0], 2.5);
        }
    }
}

#[test]
#[should_panic(expected = "gemm: wt has 5 entries, expected 6")]
fn wrong_lengths_are_rejected() {
    let mut y = [0.0f32; 3];
    gemm::linear_forward(&[1.0, 2.0], &[0.0; 5], &[0.0; 3], &mut y, 1, 2, 3);
}

/// Every kernel split over a pool of 2, 3 and 4 threads (by rows, or by column ranges for the
/// weight gradient) gives the bits of the one-thread run, on every SIMD path, for shapes large
/// enough to split and for ones that are not.
#[test]
fn every_thread_count_gives_the_one_thread_bits() {
    use ites::math::pool::Pool;
    let shapes = [
        (128, 300, 300),
        (256, 38, 200),
        (21, 200, 200),
        (13, 200, 60),
        (97, 41, 150),
        (64, 64, 64),
        (7, 300, 300),
    ];
    for &path in available_paths() {
        for &(n, inp, out) in &shapes {
            let one = run_all(path, 5, n, inp, out);
            for threads in [2, 3, 4] {
                let pool = Pool::new(threads).unwrap();
                let got = pool.enter(|| run_all(path, 5, n, inp, out));
                for (k, (a, b)) in one.iter().zip(&got).enumerate() {
                    assert_eq!(
                        bits(a),
                        bits(b),
                        "{path:?} {n}×{inp}×{out}, {threads} threads: output {k} differs"
                    );
                }
                assert!(
                    pool.jobs() > 0 || n * inp * out < 1 << 18,
                    "{path:?} {n}×{inp}×{out}: nothing was split"
                );
            }
        }
    }
}
