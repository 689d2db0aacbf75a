//! A portable, seeded random generator with independent named streams.
//!
//! The generator is xoshiro256++ (Blackman & Vigna). Its 256-bit state is expanded from a
//! 64-bit seed with splitmix64, so nearby seeds give unrelated states. Every consumer of
//! randomness (exploration noise, minibatch sampling, the imagination horizon, resets, ...)
//! takes its own stream, derived from the one root seed and the consumer's name:
//!
//! ```
//! use ites::math::Rng;
//! let mut noise = Rng::stream(42, "controller.noise");
//! let mut batch = Rng::stream(42, "controller.batch");
//! assert_ne!(noise.next_u64(), batch.next_u64());
//! ```
//!
//! Nothing here allocates. Gaussian draws use Box–Muller with `libm`'s `log`, `sqrt`, `sin`
//! and `cos` in `f64`, so they are the same bits on every platform.

/// xoshiro256++ state plus the spare value of the last Box–Muller pair.
#[derive(Clone, Debug, PartialEq)]
pub struct Rng {
    s: [u64; 4],
    spare: Option<f64>,
}

#[inline]
fn splitmix64(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// 64-bit FNV-1a of a stream name.
#[inline]
fn fnv1a(name: &str) -> u64 {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    for b in name.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01B3);
    }
    h
}

impl Rng {
    /// A generator whose state is expanded from `seed` with splitmix64.
    pub fn from_seed(seed: u64) -> Rng {
        let mut x = seed;
        let s = [splitmix64(&mut x), splitmix64(&mut x), splitmix64(&mut x), splitmix64(&mut x)];
        Rng { s, spare: None }
    }

    /// The stream called `name` of the root seed `root`.
    pub fn stream(root: u64, name: &str) -> Rng {
        Rng::stream_indexed(root, name, 0)
    }

    /// The `index`-th stream called `name` of the root seed `root` (for example one per
    /// ensemble member or per environment).
    pub fn stream_indexed(root: u64, name: &str, index: u64) -> Rng {
        let mut x = root ^ 0x5851_F42D_4C95_7F2D;
        let a = splitmix64(&mut x);
        let mut y = a ^ fnv1a(name);
        let b = splitmix64(&mut y);
        let mut z = b ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03);
        Rng::from_seed(splitmix64(&mut z))
    }

    /// A child stream of this generator, for consumers created at run time (it advances `self`).
    pub fn fork(&mut self, name: &str) -> Rng {
        let seed = self.next_u64();
        Rng::stream(seed, name)
    }

    /// The raw state, for checkpoints and digests.
    pub fn state(&self) -> ([u64; 4], Option<f64>) {
        (self.s, self.spare)
    }

    /// Restores a state returned by [`Rng::state`]. An all-zero state is not a valid
    /// xoshiro state; it is replaced by the state of seed 0.
    pub fn set_state(&mut self, s: [u64; 4], spare: Option<f64>) {
        if s == [0; 4] {
            *self = Rng::from_seed(0);
        } else {
            self.s = s;
            self.spare = spare;
        }
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// The next 32 random bits (the high half of [`Rng::next_u64`]).
    #[inline]
    pub fn next_u32(&mut self) -> u32 {
        (self.next_u64() >> 32) as u32
    }

    /// Uniform in [0, 1) with 53 random bits.
    #[inline]
    pub fn uniform_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [0, 1) with 24 random bits.
    #[inline]
    pub fn uniform_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u32 << 24) as f32)
    }

    /// Uniform in [lo, hi) (returns `lo` when `hi <= lo`).
    #[inline]
    pub fn range_f32(&mut self, lo: f32, hi: f32) -> f32 {
        if hi <= lo {
            return lo;
        }
        let v = lo + (hi - lo) * self.uniform_f32();
        if v < hi { v } else { lo }
    }

    /// Uniform in [lo, hi) in `f64` (returns `lo` when `hi <= lo`).
    #[inline]
    pub fn range_f64(&mut self, lo: f64, hi: f64) -> f64 {
        if hi <= lo {
            return lo;
        }
        let v = lo + (hi - lo) * self.uniform_f64();
        if v < hi { v } else { lo }
    }

    /// Uniform integer in [0, n), unbiased (Lemire's multiply-and-reject). `n` must be > 0.
    #[inline]
    pub fn below(&mut self, n: u64) -> u64 {
        assert!(n > 0, "Rng::below(0)");
        let mut m = (self.next_u64() as u128) * (n as u128);
        let mut lo = m as u64;
        if lo < n {
            let threshold = n.wrapping_neg() % n;
            while lo < threshold {
                m = (self.next_u64() as u128) * (n as u128);
                lo = m as u64;
            }
        }
        (m >> 64) as u64
    }

    /// Uniform index in [0, n). `n` must be > 0.
    #[inline]
    pub fn index(&mut self, n: usize) -> usize {
        self.below(n as u64) as usize
    }

    /// Uniform integer in [lo, hi], both ends included (as Python's `random.randint`).
    #[inline]
    pub fn int_inclusive(&mut self, lo: i64, hi: i64) -> i64 {
        assert!(hi >= lo, "Rng::int_inclusive: empty range");
        // Two's-complement span: exact even when `hi - lo` overflows i64.
        let span = hi.wrapping_sub(lo) as u64;
        if span == u64::MAX {
            return self.next_u64() as i64;
        }
        lo.wrapping_add(self.below(span + 1) as i64)
    }

    /// A standard normal draw (Box–Muller; the second value of each pair is kept for the
    /// next call).
    #[inline]
    pub fn normal_f64(&mut self) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        // u1 in (0, 1] so that log(u1) is finite.
        let u1 = 1.0 - self.uniform_f64();
        let u2 = self.uniform_f64();
        let r = libm::sqrt(-2.0 * libm::log(u1));
        let theta = 2.0 * core::f64::consts::PI * u2;
        self.spare = Some(r * libm::sin(theta));
        r * libm::cos(theta)
    }

    /// A standard normal draw as `f32`.
    #[inline]
    pub fn normal_f32(&mut self) -> f32 {
        self.normal_f64() as f32
    }

    /// A normal draw with the given mean and standard deviation.
    #[inline]
    pub fn gaussian(&mut self, mean: f32, std: f32) -> f32 {
        mean + std * self.normal_f32()
    }

    /// Fills `out` with indices drawn uniformly from [0, n) with replacement.
    pub fn sample_with_replacement(&mut self, n: usize, out: &mut [usize]) {
        assert!(n > 0 || out.is_empty(), "sampling from an empty range");
        for o in out.iter_mut() {
            *o = self.index(n);
        }
    }

    /// Fills `out` with `out.len()` distinct indices from [0, n), uniformly, in random order.
    /// `scratch` must hold at least `n` entries; its contents are overwritten. This is a
    /// partial Fisher–Yates shuffle, O(n) in time and allocation-free.
    pub fn sample_without_replacement(&mut self, n: usize, out: &mut [usize], scratch: &mut [usize]) {
        assert!(out.len() <= n, "cannot draw {} distinct items from {}", out.len(), n);
        assert!(scratch.len() >= n, "scratch too small");
        let perm = &mut scratch[..n];
        for (i, p) in perm.iter_mut().enumerate() {
            *p = i;
        }
        for (k, o) in out.iter_mut().enumerate() {
            let j = k + self.index(n - k);
            perm.swap(k, j);
            *o = perm[k];
        }
    }

    /// Shuffles `items` in place (Fisher–Yates).
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        let n = items.len();
        for i in (1..n).rev() {
            let j = self.index(i + 1);
            items.swap(i, j);
        }
    }

    /// Part of [`Rng::shuffle`]: with `next` elements of `items` still to place (start with
    /// `items.len()`), places at most `steps` more and returns how many are left; the shuffle
    /// is finished when that is at most 1. Any split into parts gives the bits of one
    /// `shuffle` call.
    pub fn shuffle_part<T>(&mut self, items: &mut [T], next: usize, steps: usize) -> usize {
        let mut i = next.min(items.len());
        let stop = i.saturating_sub(steps).max(1);
        while i > stop {
            i -= 1;
            let j = self.index(i + 1);
            items.swap(i, j);
        }
        i
    }
}
