//! The elementwise kernels: accuracy against an f64 `libm` reference, and every SIMD path equal
//! to the scalar path bit for bit.

#[path = "support/gradcheck.rs"]
mod gradcheck;
#[path = "support/values.rs"]
mod values;

use gradcheck::{sigmoid64, softplus64};
use ites::math::vecops;
use ites::math::{Path, Rng, available_paths};
use values::bits;

/// Distance in units in the last place (consecutive floats are 1 apart; ±0 are 0 apart).
fn ulps(a: f32, b: f32) -> u64 {
    fn ord(x: f32) -> i64 {
        let b = x.to_bits();
        if b & 0x8000_0000 != 0 { -((b & 0x7FFF_FFFF) as i64) } else { b as i64 }
    }
    (ord(a) - ord(b)).unsigned_abs()
}

/// A dense sweep of the whole f32 line (every 1999th bit pattern, both signs, subnormals,
/// infinities and NaNs included), plus the special values and random moderate values.
fn sweep() -> Vec<f32> {
    let mut v: Vec<f32> = (0..=u32::MAX / 1999).map(|i| f32::from_bits(i * 1999)).collect();
    v.extend([
        0.0,
        -0.0,
        f32::MIN_POSITIVE,
        -f32::MIN_POSITIVE,
        1e-45,
        -1e-45,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        -f32::NAN,
        f32::from_bits(0x7FC0_1234),
        f32::MAX,
        f32::MIN,
        88.72283,
        88.72284,
        -87.33655,
        -103.97208,
        -104.0,
        0.625,
        -0.625,
        0.62499994,
        9.01,
        20.0,
        -20.0,
    ]);
    let mut rng = Rng::stream(9, "vecops.sweep");
    for _ in 0..200_000 {
        v.push(rng.range_f32(-30.0, 30.0));
    }
    for _ in 0..50_000 {
        v.push(rng.range_f32(-1.0, 1.0));
    }
    v
}

/// Checks `f` against `reference` over the sweep: at most `max_ulps` apart, NaN in gives the
/// same NaN out, and returns the largest error seen.
fn check_accuracy(name: &str, f: fn(f32) -> f32, reference: fn(f64) -> f64, max_ulps: u64) -> u64 {
    let mut worst = (0, 0.0f32);
    for x in sweep() {
        let got = f(x);
        if x.is_nan() {
            assert_eq!(got.to_bits(), x.to_bits(), "{name}: NaN must pass through");
            continue;
        }
        let want = reference(x as f64) as f32;
        assert!(!got.is_nan(), "{name}({x:e}) = NaN, want {want:e}");
        let d = ulps(got, want);
        if d > worst.0 {
            worst = (d, x);
        }
    }
    eprintln!("{name}: max error {} ulps (at x = {:e})", worst.0, worst.1);
    assert!(
        worst.0 <= max_ulps,
        "{name}: {} ulps at x = {:e} (bits {:#x})",
        worst.0,
        worst.1,
        worst.1.to_bits()
    );
    worst.0
}

#[test]
fn exp_is_within_2_ulps_of_libm() {
    check_accuracy("exp", vecops::exp_f32, libm::exp, 2);
    // Exact and limiting values.
    assert_eq!(vecops::exp_f32(0.0), 1.0);
    assert_eq!(vecops::exp_f32(-0.0), 1.0);
    assert_eq!(vecops::exp_f32(f32::INFINITY), f32::INFINITY);
    assert_eq!(vecops::exp_f32(f32::NEG_INFINITY).to_bits(), 0);
    assert_eq!(vecops::exp_f32(89.0), f32::INFINITY);
    assert!(vecops::exp_f32(-100.0) > 0.0, "subnormal results are produced");
}

#[test]
fn tanh_is_within_2_ulps_of_libm() {
    check_accuracy("tanh", vecops::tanh_f32, libm::tanh, 2);
    assert_eq!(vecops::tanh_f32(-0.0).to_bits(), (-0.0f32).to_bits());
    assert_eq!(vecops::tanh_f32(f32::INFINITY), 1.0);
    assert_eq!(vecops::tanh_f32(f32::NEG_INFINITY), -1.0);
    assert_eq!(vecops::tanh_f32(1e-40), 1e-40);
}

#[test]
fn sigmoid_is_within_4_ulps() {
    check_accuracy("sigmoid", vecops::sigmoid_f32, sigmoid64, 4);
    assert_eq!(vecops::sigmoid_f32(0.0), 0.5);
    assert_eq!(vecops::sigmoid_f32(f32::INFINITY), 1.0);
    assert_eq!(vecops::sigmoid_f32(f32::NEG_INFINITY), 0.0);
}

#[test]
fn swish_is_within_4_ulps() {
    // The limit at −∞ is −0 (the f64 product would be NaN).
    check_accuracy(
        "swish",
        vecops::swish_f32,
        |x| if x == f64::NEG_INFINITY { -0.0 } else { x * sigmoid64(x) },
        4,
    );
    assert_eq!(vecops::swish_f32(f32::NEG_INFINITY).to_bits(), (-0.0f32).to_bits());
    assert_eq!(vecops::swish_f32(f32::INFINITY), f32::INFINITY);
    assert_eq!(vecops::swish_f32(-0.0).to_bits(), (-0.0f32).to_bits());
}

#[test]
fn softplus_is_within_3_ulps() {
    check_accuracy("softplus", vecops::softplus_f32, softplus64, 3);
    assert_eq!(vecops::softplus_f32(f32::INFINITY), f32::INFINITY);
    assert_eq!(vecops::softplus_f32(f32::NEG_INFINITY), 0.0);
    assert_eq!(vecops::softplus_f32(100.0), 100.0);
}

#[test]
fn relu_forward_and_backward() {
    let x = [-2.0f32, -0.0, 0.0, 1e-40, 3.5, f32::NAN, f32::NEG_INFINITY];
    let mut y = [9.0f32; 7];
    vecops::relu(&x, &mut y);
    assert_eq!(&y[..5], &[0.0, 0.0, 0.0, 1e-40, 3.5]);
    assert_eq!(y[2].to_bits(), 0);
    assert!(y[5].is_nan());
    assert_eq!(y[6], 0.0);
    let mut g = [1.0f32; 7];
    vecops::relu_backward(&x, &mut g);
    assert_eq!(g, [0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0]);
}

/// Backward kernels against central differences of the forward kernels (in f64 steps of the
/// f32 functions, so a wrong formula fails by far more than the tolerance).
#[test]
fn backward_kernels_match_finite_differences() {
    let mut rng = Rng::stream(4, "vecops.grad");
    for _ in 0..500 {
        let x = rng.range_f32(-6.0, 6.0);
        let g0 = rng.range_f32(-2.0, 2.0);
        let h = 1e-3f32;
        let fd = |f: fn(f32) -> f32| g0 as f64 * (f(x + h) as f64 - f(x - h) as f64) / (2.0 * h as f64);
        let mut g = [g0];
        vecops::tanh_backward(&[vecops::tanh_f32(x)], &mut g);
        assert!((g[0] as f64 - fd(vecops::tanh_f32)).abs() < 2e-3, "tanh' at {x}");
        let mut g = [g0];
        vecops::sigmoid_backward(&[vecops::sigmoid_f32(x)], &mut g);
        assert!((g[0] as f64 - fd(vecops::sigmoid_f32)).abs() < 2e-3, "sigmoid' at {x}");
        let mut g = [g0];
        vecops::swish_backward(&[x], &mut g);
        assert!((g[0] as f64 - fd(vecops::swish_f32)).abs() < 2e-3, "swish' at {x}");
    }
}

type Unary = fn(Path, &[f32], &mut [f32]) -> Result<(), ites::math::PathUnavailable>;
type InPlace = fn(Path, &mut [f32]) -> Result<(), ites::math::PathUnavailable>;

/// Every unary kernel, out of place and in place, on every path over the sweep (its length is
/// not a multiple of 16, so the tails are covered) equals the scalar path bit for bit.
#[test]
fn every_path_matches_scalar_bits_elementwise() {
    let x = sweep();
    let ops: [(&str, Unary, InPlace); 6] = [
        ("exp", vecops::exp_with, vecops::exp_inplace_with),
        ("sigmoid", vecops::sigmoid_with, vecops::sigmoid_inplace_with),
        ("swish", vecops::swish_with, vecops::swish_inplace_with),
        ("tanh", vecops::tanh_with, vecops::tanh_inplace_with),
        ("softplus", vecops::softplus_with, vecops::softplus_inplace_with),
        ("relu", vecops::relu_with, vecops::relu_inplace_with),
    ];
    for (name, f, f_in) in ops {
        let mut want = vec![0.0; x.len()];
        f(Path::Scalar, &x, &mut want).unwrap();
        for &p in available_paths() {
            for len in [x.len(), 0, 1, 15, 16, 17, 33] {
                let mut got = vec![0.0; len];
                f(p, &x[..len], &mut got).unwrap();
                assert!(bits(&got) == bits(&want[..len]), "{name} on {p:?}, len {len}");
                let mut v = x[..len].to_vec();
                f_in(p, &mut v).unwrap();
                assert!(bits(&v) == bits(&want[..len]), "{name}_inplace on {p:?}, len {len}");
            }
        }
    }
}

type Backward = fn(Path, &[f32], &mut [f32]) -> Result<(), ites::math::PathUnavailable>;

#[test]
fn every_path_matches_scalar_bits_for_backward_and_helpers() {
    let mut rng = Rng::stream(6, "vecops.paths");
    let n = 1003;
    let a: Vec<f32> = (0..n).map(|_| rng.range_f32(-10.0, 10.0)).collect();
    let g: Vec<f32> = (0..n).map(|_| rng.range_f32(-3.0, 3.0)).collect();
    let ops: [(&str, Backward); 4] = [
        ("relu_backward", vecops::relu_backward_with),
        ("tanh_backward", vecops::tanh_backward_with),
        ("sigmoid_backward", vecops::sigmoid_backward_with),
        ("swish_backward", vecops::swish_backward_with),
    ];
    for (name, f) in ops {
        let mut want = g.clone();
        f(Path::Scalar, &a, &mut want).unwrap();
        for &p in available_paths() {
            let mut got = g.clone();
            f(p, &a, &mut got).unwrap();
            assert!(bits(&got) == bits(&want), "{name} on {p:?}");
        }
    }
    for len in [0, 1, 15, 16, 17, 31, 33, 300, 1003] {
        let (x, y) = (&a[..len], &g[..len]);
        let mut want_axpy = y.to_vec();
        vecops::axpy_with(Path::Scalar, 0.37, x, &mut want_axpy).unwrap();
        let mut want_scale = y.to_vec();
        vecops::scale_with(Path::Scalar, -1.7, &mut want_scale).unwrap();
        let want_dot = vecops::dot_with(Path::Scalar, x, y).unwrap();
        let want_sum = vecops::sum_with(Path::Scalar, x).unwrap();
        for &p in available_paths() {
            let mut v = y.to_vec();
            vecops::axpy_with(p, 0.37, x, &mut v).unwrap();
            assert!(bits(&v) == bits(&want_axpy), "axpy on {p:?}, len {len}");
            let mut v = y.to_vec();
            vecops::scale_with(p, -1.7, &mut v).unwrap();
            assert!(bits(&v) == bits(&want_scale), "scale on {p:?}, len {len}");
            assert_eq!(vecops::dot_with(p, x, y).unwrap().to_bits(), want_dot.to_bits(), "dot {p:?} {len}");
            assert_eq!(vecops::sum_with(p, x).unwrap().to_bits(), want_sum.to_bits(), "sum {p:?} {len}");
        }
    }
}

/// The swish kernels that keep `σ(z)`: on every path the scalar path's bits, which are
/// exactly `σ = sigmoid(z)`, `a = z·σ` and `g·(σ + a·(1 − σ))` written out one rounding at a
/// time.
#[test]
fn swish_with_kept_sigmoid_matches_the_plain_ops_on_every_path() {
    let mut rng = Rng::stream(7, "vecops.swish_aux");
    let mut z = sweep();
    z.extend((0..1003).map(|_| rng.range_f32(-12.0, 12.0)));
    let g: Vec<f32> = (0..z.len()).map(|_| rng.range_f32(-3.0, 3.0)).collect();
    let mut sg = vec![0.0; z.len()];
    vecops::sigmoid_with(Path::Scalar, &z, &mut sg).unwrap();
    let a_want: Vec<f32> = z.iter().zip(&sg).map(|(&z, &s)| z * s).collect();
    let g_want: Vec<f32> =
        g.iter().zip(&a_want).zip(&sg).map(|((&g, &a), &s)| g * (s + a * (1.0 - s))).collect();
    for &p in available_paths() {
        for len in [z.len(), 0, 1, 15, 16, 17, 33] {
            let (mut a, mut s) = (z[..len].to_vec(), vec![f32::NAN; len]);
            vecops::swish_aux_with(p, &mut a, &mut s).unwrap();
            assert!(bits(&s) == bits(&sg[..len]), "swish_aux σ on {p:?}, len {len}");
            assert!(bits(&a) == bits(&a_want[..len]), "swish_aux output on {p:?}, len {len}");
            let mut gg = g[..len].to_vec();
            vecops::swish_backward_aux_with(p, &a, &s, &mut gg).unwrap();
            assert!(bits(&gg) == bits(&g_want[..len]), "swish_backward_aux on {p:?}, len {len}");
        }
    }
}

/// `dot` and `sum` follow the documented order: 16 chains by index mod 16, then the fixed tree.
#[test]
fn dot_and_sum_follow_the_documented_order() {
    let mut rng = Rng::stream(8, "vecops.order");
    for len in [0, 1, 5, 16, 17, 40, 257] {
        let x: Vec<f32> = (0..len).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let y: Vec<f32> = (0..len).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let mut cd = [0.0f32; 16];
        let mut cs = [0.0f32; 16];
        for i in 0..len {
            cd[i % 16] = x[i].mul_add(y[i], cd[i % 16]);
            cs[i % 16] += x[i];
        }
        let tree = |mut c: [f32; 16]| {
            for w in [8, 4, 2, 1] {
                for j in 0..w {
                    c[j] += c[j + w];
                }
            }
            c[0]
        };
        assert_eq!(vecops::dot(&x, &y).to_bits(), tree(cd).to_bits(), "dot len {len}");
        assert_eq!(vecops::sum(&x).to_bits(), tree(cs).to_bits(), "sum len {len}");
        let exact: f64 = x.iter().zip(&y).map(|(a, b)| *a as f64 * *b as f64).sum();
        assert!((vecops::dot(&x, &y) as f64 - exact).abs() < 1e-5);
    }
    let mut v = [1.0f32; 5];
    vecops::fill(&mut v, 2.5);
    assert_eq!(v, [2.5; 5]);
}

/// The world model's NLL row kernel: every path equals the scalar path bit for bit (tails
/// included, raw values across both softplus thresholds), and the scalar path equals the
/// formula written out with the scalar functions of `nn::loss`.
#[test]
fn gaussian_nll_row_matches_scalar_bits_and_the_formula() {
    let mut rng = Rng::stream(8, "vecops.nll");
    for d in [1, 2, 15, 16, 17, 30, 33, 72] {
        let mu: Vec<f32> = (0..d).map(|_| rng.range_f32(-2.0, 2.0)).collect();
        let raw: Vec<f32> = (0..d).map(|_| rng.range_f32(-30.0, 30.0)).collect();
        let y: Vec<f32> = (0..d).map(|_| rng.range_f32(-2.0, 2.0)).collect();
        let max_lv: Vec<f32> = (0..d).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let min_lv: Vec<f32> = (0..d).map(|_| rng.range_f32(-12.0, -8.0)).collect();
        let k = 1.0 / (7 * d) as f32;
        let run = |p: Path| {
            let (mut gm, mut gr, mut e, mut lv) = (vec![0.0; d], vec![0.0; d], vec![0.0; d], vec![0.0; d]);
            vecops::gaussian_nll_row_with(
                p, &mu, &raw, &y, &max_lv, &min_lv, k, &mut gm, &mut gr, &mut e, &mut lv,
            )
            .unwrap();
            [gm, gr, e, lv]
        };
        let want = run(Path::Scalar);
        for &p in available_paths() {
            let got = run(p);
            for (w, g) in want.iter().zip(&got) {
                assert!(bits(w) == bits(g), "gaussian_nll_row on {p:?}, d {d}");
            }
        }
        for j in 0..d {
            let (lv, dlv) = ites::nn::loss::soft_bounded_logvar(raw[j], max_lv[j], min_lv[j]);
            let iv = vecops::exp_f32(-lv);
            let diff = mu[j] - y[j];
            let e = diff * diff * iv;
            assert_eq!(want[3][j].to_bits(), lv.to_bits(), "lv, d {d}, j {j}");
            assert_eq!(want[2][j].to_bits(), e.to_bits(), "e, d {d}, j {j}");
            assert_eq!(want[0][j].to_bits(), (2.0 * diff * iv * k).to_bits(), "dμ, d {d}, j {j}");
            assert_eq!(want[1][j].to_bits(), ((1.0 - e) * dlv * k).to_bits(), "draw, d {d}, j {j}");
        }
    }
}
