//! Exact-bits serialisation of state, for checkpoints and the update guard's snapshot.
//!
//! A type that holds state lists its state fields once, with [`persist_fields!`]; the same
//! list writes ([`Persist::save`]) and reads ([`Persist::load`]) it, so the two cannot drift.
//! Every value is written little-endian with its exact bits: integers as themselves (`usize`
//! as `u64`), floats as their IEEE-754 bits, `bool` as one byte, slices as a `u64` length then
//! their elements. A slice is read back into a buffer of the same length (the buffers are
//! sized by the configuration, never by the file): a length that differs is an error.
//!
//! Reading has two passes. A *checking* pass ([`Reader::check`]) parses and validates
//! everything and writes nothing, so a file that fails anywhere leaves its target untouched;
//! the *applying* pass ([`Reader::apply`]) then copies the values in. Nothing here allocates:
//! the writer writes into a caller's buffer (or only counts, [`Writer::counter`]).

use super::Rng;

/// Why a state stream could not be read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PersistError {
    /// Byte offset in the stream where it went wrong.
    pub offset: usize,
    pub message: &'static str,
}

impl core::fmt::Display for PersistError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{} at byte {}", self.message, self.offset)
    }
}

/// Writes values into a buffer, or counts the bytes they need.
pub struct Writer<'a> {
    buf: Option<&'a mut [u8]>,
    pos: usize,
    overflow: bool,
    light: bool,
    /// Checking float slices for NaN and ±∞ ([`Writer::finite_checker`]).
    check: bool,
    non_finite: bool,
}

impl Writer<'static> {
    /// A writer that only counts bytes.
    pub fn counter() -> Writer<'static> {
        Writer { buf: None, pos: 0, overflow: false, light: false, check: false, non_finite: false }
    }

    /// A writer that writes nothing and notes whether any float slice holds a NaN or an
    /// infinity ([`Writer::found_non_finite`]): the update guard's scan of the weights.
    pub fn finite_checker() -> Writer<'static> {
        Writer { check: true, ..Writer::counter() }
    }
}

impl<'a> Writer<'a> {
    /// A writer into `buf`; writing past its end sets [`Writer::overflowed`] and stops.
    pub fn new(buf: &'a mut [u8]) -> Writer<'a> {
        Writer { buf: Some(buf), pos: 0, overflow: false, light: false, check: false, non_finite: false }
    }

    /// A float slice written so far held a NaN or an infinity (a [`Writer::finite_checker`]).
    pub fn found_non_finite(&self) -> bool {
        self.non_finite
    }

    /// Leaves out the bulk data (replay rings) that an update only reads: the update guard's
    /// snapshot (see [`Writer::light`]).
    pub fn skipping_bulk(mut self) -> Writer<'a> {
        self.light = true;
        self
    }

    /// Whether bulk data is left out.
    pub fn light(&self) -> bool {
        self.light
    }

    /// Bytes written (or counted) so far.
    pub fn len(&self) -> usize {
        self.pos
    }

    pub fn is_empty(&self) -> bool {
        self.pos == 0
    }

    /// The buffer was too small for what was written.
    pub fn overflowed(&self) -> bool {
        self.overflow
    }

    pub fn bytes(&mut self, b: &[u8]) {
        let end = self.pos + b.len();
        if let Some(buf) = self.buf.as_deref_mut() {
            if end > buf.len() {
                self.overflow = true;
                return;
            }
            buf[self.pos..end].copy_from_slice(b);
        }
        self.pos = end;
    }

    /// A slice of 4-byte plain values: its length, then each value little-endian (one copy on
    /// a little-endian machine).
    fn elems<T: Plain>(&mut self, v: &[T]) {
        self.u64(v.len() as u64);
        let end = self.pos + v.len() * 4;
        if let Some(buf) = self.buf.as_deref_mut() {
            if end > buf.len() {
                self.overflow = true;
                return;
            }
            let out = &mut buf[self.pos..end];
            if cfg!(target_endian = "little") {
                out.copy_from_slice(bytes_of(v));
            } else {
                for (d, &x) in out.chunks_exact_mut(4).zip(v) {
                    d.copy_from_slice(&x.to_le());
                }
            }
        }
        self.pos = end;
    }

    pub fn u8(&mut self, v: u8) {
        self.bytes(&[v]);
    }
    pub fn u32(&mut self, v: u32) {
        self.bytes(&v.to_le_bytes());
    }
    pub fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    pub fn f32s(&mut self, v: &[f32]) {
        if self.check && !self.non_finite && v.iter().any(|x| !x.is_finite()) {
            self.non_finite = true;
        }
        self.elems(v);
    }
    pub fn u32s(&mut self, v: &[u32]) {
        self.elems(v);
    }
    pub fn i32s(&mut self, v: &[i32]) {
        self.elems(v);
    }
    pub fn u8s(&mut self, v: &[u8]) {
        self.u64(v.len() as u64);
        self.bytes(v);
    }
}

/// A 4-byte value without padding for which every bit pattern is a value (`f32`, `u32`,
/// `i32`): a slice of them can be viewed as bytes.
trait Plain: Copy {
    fn to_le(self) -> [u8; 4];
    fn from_le(b: [u8; 4]) -> Self;
}

impl Plain for f32 {
    fn to_le(self) -> [u8; 4] {
        self.to_bits().to_le_bytes()
    }
    fn from_le(b: [u8; 4]) -> Self {
        f32::from_bits(u32::from_le_bytes(b))
    }
}
impl Plain for u32 {
    fn to_le(self) -> [u8; 4] {
        self.to_le_bytes()
    }
    fn from_le(b: [u8; 4]) -> Self {
        u32::from_le_bytes(b)
    }
}
impl Plain for i32 {
    fn to_le(self) -> [u8; 4] {
        self.to_le_bytes()
    }
    fn from_le(b: [u8; 4]) -> Self {
        i32::from_le_bytes(b)
    }
}

/// The bytes of a slice of plain values (native byte order).
fn bytes_of<T: Plain>(v: &[T]) -> &[u8] {
    // SAFETY: `T` is a 4-byte type without padding (`Plain`), so its memory is
    // `size_of_val(v)` initialised bytes; `u8` has alignment 1.
    unsafe { core::slice::from_raw_parts(v.as_ptr().cast::<u8>(), core::mem::size_of_val(v)) }
}

/// The bytes of a slice of plain values, writable: every bit pattern written is a valid `T`.
fn bytes_of_mut<T: Plain>(v: &mut [T]) -> &mut [u8] {
    // SAFETY: as `bytes_of`; and any bytes stored form a valid `T` (`Plain`), so the slice
    // stays valid whatever is written through the view, which borrows `v` exclusively.
    unsafe { core::slice::from_raw_parts_mut(v.as_mut_ptr().cast::<u8>(), core::mem::size_of_val(v)) }
}

/// Reads values written by a [`Writer`]; in a checking pass it validates without writing.
pub struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
    apply: bool,
    light: bool,
}

impl<'a> Reader<'a> {
    /// A checking pass over `data`: every `load` parses and validates, and changes nothing.
    pub fn check(data: &'a [u8]) -> Reader<'a> {
        Reader { data, pos: 0, apply: false, light: false }
    }

    /// An applying pass: every `load` writes what it read into its target.
    pub fn apply(data: &'a [u8]) -> Reader<'a> {
        Reader { data, pos: 0, apply: true, light: false }
    }

    /// Reads a stream written by a [`Writer::skipping_bulk`] writer.
    pub fn skipping_bulk(mut self) -> Reader<'a> {
        self.light = true;
        self
    }

    pub fn light(&self) -> bool {
        self.light
    }

    /// Whether loads write into their targets.
    pub fn applying(&self) -> bool {
        self.apply
    }

    /// An error at the current offset.
    pub fn error(&self, message: &'static str) -> PersistError {
        PersistError { offset: self.pos, message }
    }

    /// Every byte was read.
    pub fn finish(&self) -> Result<(), PersistError> {
        if self.pos == self.data.len() {
            Ok(())
        } else {
            Err(self.error("unread bytes after the last field"))
        }
    }

    pub fn bytes(&mut self, n: usize) -> Result<&'a [u8], PersistError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        let Some(end) = end else {
            return Err(self.error("the data ends inside a field"));
        };
        let b = &self.data[self.pos..end];
        self.pos = end;
        Ok(b)
    }

    pub fn u8(&mut self) -> Result<u8, PersistError> {
        Ok(self.bytes(1)?[0])
    }
    pub fn u32(&mut self) -> Result<u32, PersistError> {
        Ok(u32::from_le_bytes(self.bytes(4)?.try_into().unwrap_or([0; 4])))
    }
    pub fn u64(&mut self) -> Result<u64, PersistError> {
        Ok(u64::from_le_bytes(self.bytes(8)?.try_into().unwrap_or([0; 8])))
    }
    pub fn usize(&mut self) -> Result<usize, PersistError> {
        let at = self.pos;
        let v = self.u64()?;
        usize::try_from(v)
            .map_err(|_| PersistError { offset: at, message: "a count does not fit this machine" })
    }
    pub fn bool(&mut self) -> Result<bool, PersistError> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(PersistError { offset: self.pos - 1, message: "a flag is neither 0 nor 1" }),
        }
    }

    /// A slice's length prefix, which must be `want`.
    fn len_of(&mut self, want: usize) -> Result<(), PersistError> {
        let at = self.pos;
        if self.u64()? != want as u64 {
            return Err(PersistError { offset: at, message: "a slice has another length than this agent's" });
        }
        Ok(())
    }

    /// Reads `dst.len()` 4-byte plain values into `dst` (only when applying).
    fn elems<T: Plain>(&mut self, dst: &mut [T]) -> Result<(), PersistError> {
        self.len_of(dst.len())?;
        let b = self.bytes(dst.len() * 4)?;
        if self.apply {
            if cfg!(target_endian = "little") {
                bytes_of_mut(dst).copy_from_slice(b);
            } else {
                for (d, s) in dst.iter_mut().zip(b.chunks_exact(4)) {
                    *d = T::from_le([s[0], s[1], s[2], s[3]]);
                }
            }
        }
        Ok(())
    }

    pub fn f32s(&mut self, dst: &mut [f32]) -> Result<(), PersistError> {
        self.elems(dst)
    }
    pub fn u32s(&mut self, dst: &mut [u32]) -> Result<(), PersistError> {
        self.elems(dst)
    }
    /// [`Reader::u32s`], every value at most `max`.
    pub fn u32s_at_most(&mut self, dst: &mut [u32], max: u32) -> Result<(), PersistError> {
        self.u32s_where(dst, |_, v| v <= max)
    }

    /// [`Reader::u32s`], element `i` accepted only if `ok(i, value)`.
    pub fn u32s_where(
        &mut self,
        dst: &mut [u32],
        ok: impl Fn(usize, u32) -> bool,
    ) -> Result<(), PersistError> {
        let at = self.pos + 8;
        let apply = self.apply;
        self.apply = false;
        let checked = self.u32s(dst);
        self.apply = apply;
        checked?;
        let b = &self.data[at..at + 4 * dst.len()];
        let value = |c: &[u8]| u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        if let Some(i) = b.chunks_exact(4).enumerate().position(|(i, c)| !ok(i, value(c))) {
            return Err(PersistError { offset: at + 4 * i, message: "an index exceeds this agent's sizes" });
        }
        if self.apply {
            for (d, c) in dst.iter_mut().zip(b.chunks_exact(4)) {
                *d = value(c);
            }
        }
        Ok(())
    }
    /// [`Reader::u8s`], every value at most `max`.
    pub fn u8s_at_most(&mut self, dst: &mut [u8], max: u8) -> Result<(), PersistError> {
        let at = self.pos + 8;
        let apply = self.apply;
        self.apply = false;
        let checked = self.u8s(dst);
        self.apply = apply;
        checked?;
        let b = &self.data[at..at + dst.len()];
        if b.iter().any(|&v| v > max) {
            return Err(PersistError { offset: at, message: "an index exceeds this agent's sizes" });
        }
        if self.apply {
            dst.copy_from_slice(b);
        }
        Ok(())
    }
    pub fn i32s(&mut self, dst: &mut [i32]) -> Result<(), PersistError> {
        self.elems(dst)
    }
    pub fn u8s(&mut self, dst: &mut [u8]) -> Result<(), PersistError> {
        self.len_of(dst.len())?;
        let b = self.bytes(dst.len())?;
        if self.apply {
            dst.copy_from_slice(b);
        }
        Ok(())
    }

    /// Loads into a local value in either pass (the caller validates it before storing it).
    pub fn local<T: Persist + ?Sized>(&mut self, v: &mut T) -> Result<(), PersistError> {
        let apply = self.apply;
        self.apply = true;
        let res = v.load(self);
        self.apply = apply;
        res
    }

    /// Stores `v` into `target` when applying.
    pub fn set<T>(&self, target: &mut T, v: T) {
        if self.apply {
            *target = v;
        }
    }

    /// A count that must not exceed `max`.
    pub fn usize_at_most(&mut self, max: usize) -> Result<usize, PersistError> {
        let at = self.pos;
        let v = self.usize()?;
        if v > max {
            return Err(PersistError { offset: at, message: "a count exceeds this agent's capacity" });
        }
        Ok(v)
    }
}

/// State that can be written and read back bit for bit.
pub trait Persist {
    fn save(&self, w: &mut Writer<'_>);
    /// Reads what [`Persist::save`] wrote; in a checking pass, validates and changes nothing.
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError>;
}

/// Implements [`Persist`] for a struct from the list of its state fields (in order).
/// `persist_fields!(Type { a, b, c })`, or with generics: `persist_fields!(impl[R] Type<R> { a, b })`.
#[macro_export]
macro_rules! persist_fields {
    (impl[$($g:tt)*] $ty:ty { $($f:ident),* $(,)? }) => {
        impl<$($g)*> $crate::math::persist::Persist for $ty {
            fn save(&self, w: &mut $crate::math::persist::Writer<'_>) {
                $( $crate::math::persist::Persist::save(&self.$f, w); )*
            }
            fn load(
                &mut self,
                r: &mut $crate::math::persist::Reader<'_>,
            ) -> Result<(), $crate::math::persist::PersistError> {
                $( $crate::math::persist::Persist::load(&mut self.$f, r)?; )*
                Ok(())
            }
        }
    };
    ($ty:ty { $($f:ident),* $(,)? }) => {
        $crate::persist_fields!(impl[] $ty { $($f),* });
    };
}

macro_rules! persist_scalar {
    ($t:ty, $w:ident, $r:ident, |$x:ident| $to:expr, |$v:ident| $from:expr) => {
        impl Persist for $t {
            fn save(&self, w: &mut Writer<'_>) {
                let $x = *self;
                w.$w($to);
            }
            fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
                let $v = r.$r()?;
                r.set(self, $from);
                Ok(())
            }
        }
    };
}

persist_scalar!(u8, u8, u8, |x| x, |v| v);
persist_scalar!(u32, u32, u32, |x| x, |v| v);
persist_scalar!(u64, u64, u64, |x| x, |v| v);
persist_scalar!(usize, u64, usize, |x| x as u64, |v| v);
persist_scalar!(bool, u8, bool, |x| x as u8, |v| v);
persist_scalar!(f32, u32, u32, |x| x.to_bits(), |v| f32::from_bits(v));
persist_scalar!(f64, u64, u64, |x| x.to_bits(), |v| f64::from_bits(v));

impl Persist for [f32] {
    fn save(&self, w: &mut Writer<'_>) {
        w.f32s(self);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        r.f32s(self)
    }
}

impl Persist for Vec<f32> {
    fn save(&self, w: &mut Writer<'_>) {
        w.f32s(self);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        r.f32s(self)
    }
}

impl Persist for Vec<u32> {
    fn save(&self, w: &mut Writer<'_>) {
        w.u32s(self);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        r.u32s(self)
    }
}

impl Persist for Vec<i32> {
    fn save(&self, w: &mut Writer<'_>) {
        w.i32s(self);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        r.i32s(self)
    }
}

impl Persist for Vec<u8> {
    fn save(&self, w: &mut Writer<'_>) {
        w.u8s(self);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        r.u8s(self)
    }
}

impl<T: Persist, const N: usize> Persist for [T; N] {
    fn save(&self, w: &mut Writer<'_>) {
        for x in self {
            x.save(w);
        }
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        for x in self {
            x.load(r)?;
        }
        Ok(())
    }
}

/// Present or absent as the configuration says: the flag must match the target's.
impl<T: Persist> Persist for Option<T> {
    fn save(&self, w: &mut Writer<'_>) {
        w.u8(self.is_some() as u8);
        if let Some(x) = self {
            x.save(w);
        }
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        let at = r.pos;
        if r.bool()? != self.is_some() {
            return Err(PersistError {
                offset: at,
                message: "a part is present in one and absent in the other",
            });
        }
        match self {
            Some(x) => x.load(r),
            None => Ok(()),
        }
    }
}

/// An optional `f64` (a Box–Muller spare): flag, then the value (0 when absent).
fn save_opt_f64(v: Option<f64>, w: &mut Writer<'_>) {
    w.u8(v.is_some() as u8);
    w.u64(v.unwrap_or(0.0).to_bits());
}

fn load_opt_f64(r: &mut Reader<'_>) -> Result<Option<f64>, PersistError> {
    let some = r.bool()?;
    let v = f64::from_bits(r.u64()?);
    Ok(some.then_some(v))
}

impl Persist for Rng {
    fn save(&self, w: &mut Writer<'_>) {
        let (s, spare) = self.state();
        for x in s {
            w.u64(x);
        }
        save_opt_f64(spare, w);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        let mut s = [0u64; 4];
        for x in &mut s {
            *x = r.u64()?;
        }
        let spare = load_opt_f64(r)?;
        if s == [0; 4] {
            return Err(r.error("a random stream's state is all zeros"));
        }
        if r.applying() {
            self.set_state(s, spare);
        }
        Ok(())
    }
}

/// Bytes [`Persist::save`] writes for a slice of `n` elements of `w` bytes.
pub const fn slice_bytes(n: usize, w: usize) -> usize {
    8 + n * w
}

/// Bytes a saved [`Rng`] takes.
pub const RNG_BYTES: usize = 4 * 8 + 1 + 8;

/// CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320), as zlib's `crc32`.
pub fn crc32(data: &[u8]) -> u32 {
    crc32_continue(0, data)
}

/// Continues a CRC-32 over more data (`crc32_continue(crc32(a), b) == crc32(a ++ b)`).
///
/// On x86-64 with carry-less multiplication (`pclmulqdq`, every x86-64 core of this
/// project's class), inputs of 64 bytes or more are folded 64 bytes per step (about 11 GB/s
/// on a Zen 5 core, `ites bench --only checkpoint`); otherwise, and for the last bytes,
/// slicing-by-8 ([`crc32_tables`], about 1.7 GB/s). Both give the byte-wise definition's
/// value.
pub fn crc32_continue(crc: u32, data: &[u8]) -> u32 {
    #[cfg(target_arch = "x86_64")]
    if data.len() >= 64 && std::is_x86_feature_detected!("pclmulqdq") {
        // SAFETY: the CPU has the instructions the function is compiled for.
        return unsafe { crc32_fold(crc, data) };
    }
    crc32_tables(crc, data)
}

/// The CRC-32 by folding (x86-64, `pclmulqdq`): the message is taken as a polynomial over
/// GF(2), and a 16-byte block followed by `d` more bits contributes `block · x^d mod P`.
/// Four 16-byte lanes are carried along the data, each step multiplying every lane by
/// `x^512 mod P` (split into the two 64-bit halves' constants) and adding the next 64
/// bytes; the four lanes are then folded into one (`x^128 mod P`), and the remaining
/// 16-byte blocks into it. What is left, one 16-byte block that leaves the same remainder
/// as everything before it, and the last `len mod 16` bytes go through the tables from a
/// zero register. The constants are `x^(n±32) mod P` in the reflected order of the
/// register (the values of Intel's "Fast CRC Computation Using PCLMULQDQ"), and the test
/// against the byte-wise definition checks every length and alignment up to 300 bytes.
///
/// # Safety
/// The CPU must support `pclmulqdq` (and SSE2, part of x86-64); `data` must hold at least
/// 64 bytes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "pclmulqdq,sse2")]
unsafe fn crc32_fold(crc: u32, data: &[u8]) -> u32 {
    use core::arch::x86_64::*;
    // (x^(4·128+32) mod P, x^(4·128−32) mod P) and (x^(128+32) mod P, x^(128−32) mod P).
    const FOLD_512: (i64, i64) = (0x1_5444_2BD4, 0x1_C6E4_1596);
    const FOLD_128: (i64, i64) = (0x1_7519_97D0, 0x0_CCAA_009E);
    debug_assert!(data.len() >= 64);
    let load = |at: usize| -> __m128i {
        let b: &[u8; 16] = data[at..at + 16].try_into().unwrap_or(&[0; 16]);
        // SAFETY: 16 readable bytes; unaligned load.
        unsafe { _mm_loadu_si128(b.as_ptr().cast()) }
    };
    // a · x^d + b for a 16-byte `a` followed by `d` bits, the constants of that `d`.
    let fold = |a: __m128i, b: __m128i, k: __m128i| -> __m128i {
        let lo = _mm_clmulepi64_si128(a, k, 0x00);
        let hi = _mm_clmulepi64_si128(a, k, 0x11);
        _mm_xor_si128(_mm_xor_si128(lo, hi), b)
    };
    let mut x = [load(0), load(16), load(32), load(48)];
    // The register so far enters as the first four bytes of the data.
    x[0] = _mm_xor_si128(x[0], _mm_cvtsi32_si128(!crc as i32));
    let k512 = _mm_set_epi64x(FOLD_512.1, FOLD_512.0);
    let mut at = 64;
    while at + 64 <= data.len() {
        for (i, lane) in x.iter_mut().enumerate() {
            *lane = fold(*lane, load(at + 16 * i), k512);
        }
        at += 64;
    }
    let k128 = _mm_set_epi64x(FOLD_128.1, FOLD_128.0);
    let mut r = fold(fold(fold(x[0], x[1], k128), x[2], k128), x[3], k128);
    while at + 16 <= data.len() {
        r = fold(r, load(at), k128);
        at += 16;
    }
    let mut block = [0u8; 16];
    // SAFETY: 16 writable bytes; unaligned store.
    unsafe { _mm_storeu_si128(block.as_mut_ptr().cast(), r) };
    // A zero register (`!crc` = 0), the block, then the tail.
    crc32_tables(crc32_tables(!0, &block), &data[at..])
}

/// [`crc32_continue`] by slicing-by-8: eight bytes per step through eight tables (a few
/// GB/s instead of a few hundred MB/s byte by byte).
pub fn crc32_tables(crc: u32, data: &[u8]) -> u32 {
    const TABLES: [[u32; 256]; 8] = {
        let mut t = [[0u32; 256]; 8];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
                k += 1;
            }
            t[0][i] = c;
            i += 1;
        }
        let mut k = 1;
        while k < 8 {
            let mut i = 0;
            while i < 256 {
                let prev = t[k - 1][i];
                t[k][i] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
                i += 1;
            }
            k += 1;
        }
        t
    };
    let t = &TABLES;
    let mut c = !crc;
    let mut chunks = data.chunks_exact(8);
    // Indices are `u8`s, so no bounds check is left to compare (and for a build with
    // coverage instrumentation, the fuzzers, to trace eight times per step).
    let at = |k: usize, i: u32| t[k][i as u8 as usize];
    for b in &mut chunks {
        let w = u64::from_le_bytes(b.try_into().unwrap_or([0; 8]));
        let lo = c ^ w as u32;
        let hi = (w >> 32) as u32;
        c = at(7, lo)
            ^ at(6, lo >> 8)
            ^ at(5, lo >> 16)
            ^ at(4, lo >> 24)
            ^ at(3, hi)
            ^ at(2, hi >> 8)
            ^ at(1, hi >> 16)
            ^ at(0, hi >> 24);
    }
    for &b in chunks.remainder() {
        c = at(0, c ^ b as u32) ^ (c >> 8);
    }
    !c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Clone)]
    struct Demo {
        a: u64,
        x: f32,
        v: Vec<f32>,
        flag: bool,
        rng: Rng,
        opt: Option<Vec<u32>>,
    }
    persist_fields!(Demo { a, x, v, flag, rng, opt });

    fn demo(seed: u64) -> Demo {
        let mut rng = Rng::stream(seed, "demo");
        let _ = rng.normal_f64();
        Demo {
            a: seed,
            x: -0.0,
            v: vec![f32::MIN_POSITIVE / 2.0, 1.5, f32::NAN, -3.0],
            flag: true,
            rng,
            opt: Some(vec![1, 2, 3]),
        }
    }

    fn save(d: &Demo) -> Vec<u8> {
        let mut c = Writer::counter();
        d.save(&mut c);
        let mut buf = vec![0u8; c.len()];
        let mut w = Writer::new(&mut buf);
        d.save(&mut w);
        assert!(!w.overflowed());
        buf
    }

    #[test]
    fn round_trip_keeps_every_bit() {
        let d = demo(7);
        let bytes = save(&d);
        let mut e = Demo {
            a: 0,
            x: 1.0,
            v: vec![0.0; 4],
            flag: false,
            rng: Rng::stream(0, "x"),
            opt: Some(vec![0; 3]),
        };
        let mut r = Reader::check(&bytes);
        e.load(&mut r).unwrap();
        r.finish().unwrap();
        assert_eq!(e.a, 0, "a checking pass writes nothing");
        let mut r = Reader::apply(&bytes);
        e.load(&mut r).unwrap();
        r.finish().unwrap();
        assert_eq!(save(&e), bytes);
        assert_eq!(e.x.to_bits(), (-0.0f32).to_bits());
        assert_eq!(e.rng, d.rng);
    }

    #[test]
    fn bad_streams_are_refused_before_anything_changes() {
        let d = demo(3);
        let bytes = save(&d);
        let target = || Demo {
            a: 9,
            x: 1.0,
            v: vec![0.0; 4],
            flag: false,
            rng: Rng::stream(0, "x"),
            opt: Some(vec![0; 3]),
        };
        // Truncated anywhere, a longer buffer, a missing part: errors.
        for cut in 0..bytes.len() {
            let mut e = target();
            assert!(e.load(&mut Reader::check(&bytes[..cut])).is_err(), "cut at {cut}");
        }
        let mut e = target();
        e.v = vec![0.0; 5];
        assert!(e.load(&mut Reader::check(&bytes)).is_err());
        let mut e = target();
        e.opt = None;
        assert!(e.load(&mut Reader::check(&bytes)).is_err());
        let mut long = bytes.clone();
        long.push(0);
        let mut e = target();
        let mut r = Reader::check(&long);
        e.load(&mut r).unwrap();
        assert!(r.finish().is_err());
        // A flag byte of 2.
        let mut bad = bytes.clone();
        let flag_at = 8 + 4 + 8 + 16;
        bad[flag_at] = 2;
        assert!(target().load(&mut Reader::check(&bad)).is_err());
    }

    #[test]
    fn a_small_buffer_overflows_without_panicking() {
        let d = demo(1);
        let mut buf = vec![0u8; 10];
        let mut w = Writer::new(&mut buf);
        d.save(&mut w);
        assert!(w.overflowed());
    }

    /// The byte-wise definition, to check the sliced one against.
    fn crc32_bytewise(data: &[u8]) -> u32 {
        let mut c = !0u32;
        for &b in data {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    }

    #[test]
    fn crc32_matches_the_standard_check_value() {
        let mut rng = Rng::stream(5, "crc");
        for len in [0usize, 1, 7, 8, 9, 15, 16, 17, 100, 1000] {
            let data: Vec<u8> = (0..len).map(|_| rng.next_u32() as u8).collect();
            assert_eq!(crc32(&data), crc32_bytewise(&data), "length {len}");
            let cut = len / 3;
            assert_eq!(crc32_continue(crc32(&data[..cut]), &data[cut..]), crc32(&data));
        }
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        // Every length and alignment of the folding path (64 bytes and more) and of the
        // tables, and continuing from any register.
        let data: Vec<u8> = (0..400).map(|_| rng.next_u32() as u8).collect();
        for start in 0..16 {
            for len in 0..=300 {
                let d = &data[start..start + len];
                let want = crc32_bytewise(d);
                assert_eq!(crc32(d), want, "start {start}, length {len}");
                assert_eq!(crc32_tables(0, d), want, "tables, start {start}, length {len}");
                let seed = rng.next_u32();
                assert_eq!(crc32_continue(seed, d), crc32_tables(seed, d), "from {seed:#x}");
            }
        }
        let big: Vec<u8> = (0..100_003).map(|_| rng.next_u32() as u8).collect();
        assert_eq!(crc32(&big), crc32_bytewise(&big));
        assert_eq!(crc32(b""), 0);
        assert_eq!(crc32_continue(crc32(b"1234"), b"56789"), 0xCBF4_3926);
    }
}
