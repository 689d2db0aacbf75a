//! The seeded generator: frozen streams, reference vectors, independence and distributions.

use ites::math::Rng;

fn hex64(v: &[u64]) -> Vec<String> {
    v.iter().map(|x| format!("0x{x:016X}")).collect()
}

struct Golden {
    root: u64,
    name: &'static str,
    index: u64,
    u64s: [u64; 4],
    f32s: [u32; 3],
    normals: [u64; 3],
    below: [u64; 4],
}

/// The first outputs of a few named streams, frozen: any change to seeding, the generator, the
/// float conversion, Box–Muller or `below` fails here. (Computed once and pasted.)
const GOLDEN: [Golden; 4] = [
    Golden {
        root: 0,
        name: "controller.noise",
        index: 0,
        u64s: [0x2D873B9194D5C188, 0x7F10922FED784DFD, 0x79522048B034D920, 0xDA88571FB62A1BE1],
        f32s: [0x3E87A7BE, 0x3F5E9957, 0x3F2F38D5],
        normals: [0x3FE38B392D646695, 0x3FD81547931D024F, 0x3FEE98D6BD97EAE0],
        below: [854, 942, 592, 369],
    },
    Golden {
        root: 42,
        name: "controller.batch",
        index: 0,
        u64s: [0x09E84391B3C38F42, 0x3CF281F37C0EFB39, 0xC18898649A8A6ABC, 0xC3DC5D1B75528AE2],
        f32s: [0x3F286AB0, 0x3E7536E4, 0x3EE480DA],
        normals: [0xBFF704CB302E72E5, 0x3FB29DE8F0E18DD6, 0xBFADF17C99DE6079],
        below: [533, 283, 207, 271],
    },
    Golden {
        root: 42,
        name: "ensemble",
        index: 3,
        u64s: [0x745A7A3F9009AFA6, 0xFAB4F4340F8D685D, 0x5B05721CF874D769, 0x38AD0779DEF86D2A],
        f32s: [0x3ECC3428, 0x3F6E5CE8, 0x3EDB7210],
        normals: [0x3FF820FF08F9A243, 0x3FF93D04E1E227ED, 0x3FEDFF7B5F950CAC],
        below: [231, 219, 727, 506],
    },
    Golden {
        root: u64::MAX,
        name: "",
        index: 0,
        u64s: [0xE5A95ED49AE05A79, 0x1CEC9FA941488350, 0x430FCD36DF17B765, 0x467EA092962851E1],
        f32s: [0x3F5543C1, 0x3F04D6CD, 0x3E2973B4],
        normals: [0x3FF19C39716CED64, 0x3FE728C972C78E03, 0xC0018BC49CC56790],
        below: [142, 17, 654, 184],
    },
];

#[test]
fn golden_streams_are_frozen() {
    for g in &GOLDEN {
        let mut r = Rng::stream_indexed(g.root, g.name, g.index);
        let u: Vec<u64> = (0..4).map(|_| r.next_u64()).collect();
        let f: Vec<u32> = (0..3).map(|_| r.uniform_f32().to_bits()).collect();
        let n: Vec<u64> = (0..3).map(|_| r.normal_f64().to_bits()).collect();
        let b: Vec<u64> = (0..4).map(|_| r.below(1000)).collect();
        let what = format!("stream ({}, {:?}, {})", g.root, g.name, g.index);
        assert_eq!(hex64(&u), hex64(&g.u64s), "{what}: next_u64");
        assert_eq!(f, g.f32s, "{what}: uniform_f32");
        assert_eq!(hex64(&n), hex64(&g.normals), "{what}: normal_f64");
        assert_eq!(b, g.below, "{what}: below");
    }
    let mut r = Rng::from_seed(12345);
    let u: Vec<u64> = (0..3).map(|_| r.next_u64()).collect();
    assert_eq!(hex64(&u), hex64(&[0x8D948A82DEF8A568, 0x3477F953796702A0, 0x15CAA2FCE6DB8D69]));
    assert_eq!(Rng::stream(42, "controller.batch"), Rng::stream_indexed(42, "controller.batch", 0));
}

/// The published xoshiro256++ and splitmix64 outputs, so the generator is the real one.
#[test]
fn matches_reference_vectors() {
    let mut r = Rng::from_seed(0);
    r.set_state([1, 2, 3, 4], None);
    let want: [u64; 10] = [
        41943041,
        58720359,
        3588806011781223,
        3591011842654386,
        9228616714210784205,
        9973669472204895162,
        14011001112246962877,
        12406186145184390807,
        15849039046786891736,
        10450023813501588000,
    ];
    for w in want {
        assert_eq!(r.next_u64(), w);
    }
    // from_seed expands with splitmix64: seed 0 gives its first four outputs.
    let (s, spare) = Rng::from_seed(0).state();
    assert_eq!(
        hex64(&s),
        hex64(&[0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F, 0xF88BB8A8724C81EC])
    );
    assert_eq!(spare, None);
}

#[test]
fn streams_are_independent() {
    let first = |mut r: Rng| -> Vec<u64> { (0..8).map(|_| r.next_u64()).collect() };
    let base = first(Rng::stream(7, "a"));
    assert_ne!(base, first(Rng::stream(7, "b")));
    assert_ne!(base, first(Rng::stream(8, "a")));
    assert_ne!(base, first(Rng::stream_indexed(7, "a", 1)));
    assert_ne!(first(Rng::stream_indexed(7, "a", 1)), first(Rng::stream_indexed(7, "a", 2)));
    assert_eq!(base, first(Rng::stream(7, "a")), "same name and root reproduce");
    // Forking advances the parent and gives a different stream per name.
    let mut p = Rng::stream(7, "a");
    let c1 = p.fork("x");
    assert_ne!(first(p.clone()), base[..8].to_vec());
    let mut q = Rng::stream(7, "a");
    let c2 = q.fork("y");
    assert_ne!(first(c1), first(c2));

    // No linear correlation between neighbouring streams (5σ bound).
    let n = 100_000;
    let mut a = Rng::stream(1, "s0");
    let mut b = Rng::stream(1, "s1");
    let (mut sab, mut sa, mut sb, mut saa, mut sbb) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for _ in 0..n {
        let (x, y) = (a.uniform_f64(), b.uniform_f64());
        sab += x * y;
        sa += x;
        sb += y;
        saa += x * x;
        sbb += y * y;
    }
    let nf = n as f64;
    let cov = sab / nf - sa / nf * sb / nf;
    let corr = cov / ((saa / nf - (sa / nf).powi(2)) * (sbb / nf - (sb / nf).powi(2))).sqrt();
    assert!(corr.abs() < 5.0 / nf.sqrt(), "correlation {corr}");
}

fn moments(xs: &[f64]) -> (f64, f64, f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let m = |k: i32| xs.iter().map(|x| (x - mean).powi(k)).sum::<f64>() / n;
    let var = m(2);
    (mean, var, m(3) / var.powf(1.5), m(4) / (var * var))
}

#[test]
fn uniform_moments() {
    let n = 200_000;
    let mut r = Rng::stream(2024, "test.uniform");
    let u64s: Vec<f64> = (0..n).map(|_| r.uniform_f64()).collect();
    let u32s: Vec<f64> = (0..n).map(|_| r.uniform_f32() as f64).collect();
    for xs in [&u64s, &u32s] {
        assert!(xs.iter().all(|&x| (0.0..1.0).contains(&x)));
        let (mean, var, skew, _) = moments(xs);
        let se = (1.0 / 12.0 / n as f64).sqrt();
        assert!((mean - 0.5).abs() < 5.0 * se, "mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 0.002, "var {var}");
        assert!(skew.abs() < 0.02, "skew {skew}");
    }
    for _ in 0..10_000 {
        let v = r.range_f32(-2.0, 3.0);
        assert!((-2.0..3.0).contains(&v));
        let w = r.range_f64(10.0, 10.5);
        assert!((10.0..10.5).contains(&w));
    }
    assert_eq!(r.range_f32(1.0, 1.0), 1.0);
    assert_eq!(r.range_f64(2.0, -1.0), 2.0);
}

#[test]
fn normal_moments() {
    let n = 200_000;
    let mut r = Rng::stream(2024, "test.normal");
    let xs: Vec<f64> = (0..n).map(|_| r.normal_f64()).collect();
    let (mean, var, skew, kurt) = moments(&xs);
    let nf = n as f64;
    assert!(mean.abs() < 5.0 / nf.sqrt(), "mean {mean}");
    assert!((var - 1.0).abs() < 5.0 * (2.0 / nf).sqrt(), "var {var}");
    assert!(skew.abs() < 5.0 * (6.0 / nf).sqrt(), "skew {skew}");
    assert!((kurt - 3.0).abs() < 5.0 * (24.0 / nf).sqrt(), "kurtosis {kurt}");
    // Tail mass beyond 2σ is 4.55 %.
    let tail = xs.iter().filter(|x| x.abs() > 2.0).count() as f64 / nf;
    assert!((tail - 0.0455).abs() < 0.003, "tail {tail}");
    let g: Vec<f64> = (0..20_000).map(|_| r.gaussian(3.0, 0.5) as f64).collect();
    let (gm, gv, _, _) = moments(&g);
    assert!((gm - 3.0).abs() < 0.02 && (gv.sqrt() - 0.5).abs() < 0.02, "gaussian {gm} {gv}");
}

#[test]
fn state_round_trip_includes_the_spare_normal() {
    let mut r = Rng::stream(5, "test.state");
    r.normal_f64(); // leaves a spare
    let (s, spare) = r.state();
    assert!(spare.is_some());
    let ahead: Vec<u64> = (0..3).map(|_| r.normal_f64().to_bits()).collect();
    let mut q = Rng::from_seed(99);
    q.set_state(s, spare);
    let again: Vec<u64> = (0..3).map(|_| q.normal_f64().to_bits()).collect();
    assert_eq!(ahead, again);
    let mut z = Rng::from_seed(1);
    z.set_state([0; 4], None);
    assert_eq!(z, Rng::from_seed(0), "the all-zero state is replaced");
}

/// χ² statistic of observed counts against a uniform expectation.
fn chi2(counts: &[u64]) -> f64 {
    let total: u64 = counts.iter().sum();
    let e = total as f64 / counts.len() as f64;
    counts.iter().map(|&c| (c as f64 - e).powi(2) / e).sum()
}

#[test]
fn below_is_unbiased() {
    let mut r = Rng::stream(3, "test.below");
    let mut counts = [0u64; 7];
    for _ in 0..70_000 {
        counts[r.below(7) as usize] += 1;
    }
    // χ²(6) exceeds 22.46 with probability 0.001.
    assert!(chi2(&counts) < 22.46, "{counts:?}");
    // n = 3·2⁶²: plain `x % n` would put half the mass below 2⁶²; unbiased is a third.
    let n = 3u64 << 62;
    let trials = 30_000;
    let low = (0..trials).filter(|_| r.below(n) < 1u64 << 62).count() as f64 / trials as f64;
    assert!((low - 1.0 / 3.0).abs() < 0.015, "fraction {low}");
    assert!((0..1000).all(|_| r.below(1) == 0));
    assert!((0..1000).all(|_| r.index(5) < 5));
}

#[test]
fn int_inclusive_covers_both_ends() {
    let mut r = Rng::stream(3, "test.int");
    let mut seen = [0u32; 7];
    for _ in 0..7000 {
        let v = r.int_inclusive(-3, 3);
        assert!((-3..=3).contains(&v));
        seen[(v + 3) as usize] += 1;
    }
    assert!(seen.iter().all(|&c| c > 800), "{seen:?}");
    assert_eq!(r.int_inclusive(5, 5), 5);
    // Spans wider than i64::MAX must not overflow.
    let (mut neg, mut pos) = (false, false);
    for _ in 0..200 {
        let v = r.int_inclusive(i64::MIN, i64::MAX);
        neg |= v < 0;
        pos |= v > 0;
        let w = r.int_inclusive(-10, i64::MAX);
        assert!(w >= -10);
        let m = r.int_inclusive(i64::MIN, i64::MIN + 1);
        assert!(m == i64::MIN || m == i64::MIN + 1);
    }
    assert!(neg && pos);
}

#[test]
fn sampling_without_replacement_is_distinct_and_uniform() {
    let mut r = Rng::stream(3, "test.sample");
    let (n, trials) = (20, 20_000);
    let mut scratch = [0usize; 20];
    let mut out = [0usize; 5];
    let mut counts = [0u64; 20];
    let mut first = [0u64; 20];
    for _ in 0..trials {
        r.sample_without_replacement(n, &mut out, &mut scratch);
        for (i, &a) in out.iter().enumerate() {
            assert!(a < n);
            assert!(!out[..i].contains(&a), "duplicate in {out:?}");
            counts[a] += 1;
        }
        first[out[0]] += 1;
    }
    // χ²(19) exceeds 43.8 with probability 0.001 (the counts of one draw are slightly
    // negatively correlated, which only lowers the statistic).
    assert!(chi2(&counts) < 43.8, "{counts:?}");
    assert!(chi2(&first) < 43.8, "{first:?}");
    // k = n is a permutation; k = 0 is fine.
    let mut all = [0usize; 20];
    r.sample_without_replacement(n, &mut all, &mut scratch);
    let mut sorted = all;
    sorted.sort();
    assert_eq!(sorted.to_vec(), (0..20).collect::<Vec<_>>());
    r.sample_without_replacement(0, &mut [], &mut []);
    let mut with = [0usize; 100];
    r.sample_with_replacement(3, &mut with);
    assert!(with.iter().all(|&a| a < 3) && with.contains(&0) && with.contains(&2));
}

#[test]
fn shuffle_is_a_uniform_permutation() {
    let mut r = Rng::stream(3, "test.shuffle");
    let mut v: Vec<u32> = (0..100).collect();
    r.shuffle(&mut v);
    assert_ne!(v, (0..100).collect::<Vec<_>>());
    let mut s = v.clone();
    s.sort();
    assert_eq!(s, (0..100).collect::<Vec<_>>());
    // All 6 orders of 3 items equally often.
    let mut counts = [0u64; 6];
    for _ in 0..60_000 {
        let mut a = [0u8, 1, 2];
        r.shuffle(&mut a);
        let idx = match a {
            [0, 1, 2] => 0,
            [0, 2, 1] => 1,
            [1, 0, 2] => 2,
            [1, 2, 0] => 3,
            [2, 0, 1] => 4,
            _ => 5,
        };
        counts[idx] += 1;
    }
    // χ²(5) exceeds 20.5 with probability 0.001.
    assert!(chi2(&counts) < 20.5, "{counts:?}");
    r.shuffle::<u8>(&mut []);
    r.shuffle(&mut [1]);
}
