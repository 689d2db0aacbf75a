//! A fixed-capacity FIFO replay ring of fixed-width `f32` records.
//!
//! A record is one flat row (for example `[s, s', ag, ag', sg, a, r, done]`); its layout is
//! the caller's. Memory is allocated once, at creation, for the full capacity.
//!
//! Sampling follows the reference (docs/reference-notes.md#buffers): when the ring holds at most `B`
//! records, a batch is every record in insertion order (so the batch is smaller than `B`);
//! otherwise `B` indices are drawn uniformly **with** replacement.

use crate::math::Rng;
use crate::math::persist::{Persist, PersistError, Reader, Writer};

/// A FIFO ring of `capacity` records of `width` floats.
#[derive(Clone, Debug)]
pub struct ReplayRing {
    width: usize,
    capacity: usize,
    data: Vec<f32>,
    /// Number of records held (≤ capacity).
    len: usize,
    /// Slot the next record goes to.
    head: usize,
    /// Total records ever pushed.
    pushed: u64,
}

impl ReplayRing {
    /// A ring of `capacity` records of `width` floats. Panics if either is zero.
    pub fn new(width: usize, capacity: usize) -> ReplayRing {
        assert!(width > 0 && capacity > 0, "replay ring needs a positive width and capacity");
        ReplayRing { width, capacity, data: vec![0.0; width * capacity], len: 0, head: 0, pushed: 0 }
    }

    /// Bytes this ring allocates for `width` and `capacity`.
    pub fn memory_bytes(width: usize, capacity: usize) -> usize {
        width * capacity * core::mem::size_of::<f32>()
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Total number of records ever pushed (including those overwritten).
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// Appends a record, overwriting the oldest when full. `record.len()` must equal the width.
    pub fn push(&mut self, record: &[f32]) {
        assert_eq!(record.len(), self.width, "replay record width");
        let at = self.head * self.width;
        self.data[at..at + self.width].copy_from_slice(record);
        self.head = (self.head + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        self.pushed += 1;
    }

    /// Appends a record made of `parts` laid end to end; their lengths must add up to the
    /// width.
    pub fn push_parts(&mut self, parts: &[&[f32]]) {
        let total: usize = parts.iter().map(|p| p.len()).sum();
        assert_eq!(total, self.width, "replay record width");
        let at = self.head * self.width;
        let mut o = at;
        for p in parts {
            self.data[o..o + p.len()].copy_from_slice(p);
            o += p.len();
        }
        self.head = (self.head + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        self.pushed += 1;
    }

    /// Appends a record assembled in place by `fill` (which receives the zeroed slot).
    pub fn push_with(&mut self, fill: impl FnOnce(&mut [f32])) {
        let at = self.head * self.width;
        let slot = &mut self.data[at..at + self.width];
        slot.fill(0.0);
        fill(slot);
        self.head = (self.head + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        self.pushed += 1;
    }

    /// The `i`-th record in insertion order (0 = oldest held).
    pub fn get(&self, i: usize) -> &[f32] {
        assert!(i < self.len, "replay index {i} out of {}", self.len);
        let slot = if self.len < self.capacity { i } else { (self.head + i) % self.capacity };
        &self.data[slot * self.width..(slot + 1) * self.width]
    }

    /// Draws a batch of record indices into `out[..b]` following the reference rule and
    /// returns the batch size: `len` (all records in order) when `len ≤ b`, else `b` uniform
    /// draws with replacement. `out` must hold at least `b` entries.
    pub fn sample(&self, rng: &mut Rng, b: usize, out: &mut [usize]) -> usize {
        assert!(out.len() >= b, "sample buffer too small");
        if self.len <= b {
            for (i, o) in out.iter_mut().take(self.len).enumerate() {
                *o = i;
            }
            self.len
        } else {
            rng.sample_with_replacement(self.len, &mut out[..b]);
            b
        }
    }

    /// Copies columns `cols` of the records `idx` into `dst`, row after row
    /// (`dst.len()` must be `idx.len() * cols.len()`).
    pub fn gather(&self, idx: &[usize], cols: core::ops::Range<usize>, dst: &mut [f32]) {
        let w = cols.len();
        assert_eq!(dst.len(), idx.len() * w, "gather destination size");
        for (r, &i) in idx.iter().enumerate() {
            dst[r * w..(r + 1) * w].copy_from_slice(&self.get(i)[cols.clone()]);
        }
    }

    /// Empties the ring (keeps its memory).
    pub fn clear(&mut self) {
        self.len = 0;
        self.head = 0;
    }

    /// The raw storage and cursors, for checkpoints and digests.
    pub fn raw(&self) -> (&[f32], usize, usize, u64) {
        (&self.data, self.len, self.head, self.pushed)
    }
}

/// The records held (in slot order), the cursor and the counts. A light writer (the update
/// guard's snapshot, which an update cannot change) leaves the ring out.
impl Persist for ReplayRing {
    fn save(&self, w: &mut Writer<'_>) {
        if w.light() {
            return;
        }
        w.u64(self.len as u64);
        w.u64(self.head as u64);
        w.u64(self.pushed);
        w.f32s(&self.data[..self.len * self.width]);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        if r.light() {
            return Ok(());
        }
        let len = r.usize_at_most(self.capacity)?;
        let head = r.usize_at_most(self.capacity - 1)?;
        let pushed = r.u64()?;
        if (len < self.capacity && head != len) || pushed < len as u64 {
            return Err(r.error("a replay ring's cursor does not match its fill level"));
        }
        let n = len * self.width;
        r.f32s(&mut self.data[..n])?;
        if r.applying() {
            self.data[n..].fill(0.0);
            (self.len, self.head, self.pushed) = (len, head, pushed);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifo_overwrites_oldest_and_keeps_order() {
        let mut r = ReplayRing::new(2, 3);
        for i in 0..5 {
            r.push(&[i as f32, -(i as f32)]);
        }
        assert_eq!(r.len(), 3);
        assert_eq!(r.pushed(), 5);
        assert_eq!(r.get(0), &[2.0, -2.0]);
        assert_eq!(r.get(2), &[4.0, -4.0]);
    }

    #[test]
    fn small_ring_returns_everything_in_order_large_ring_samples_with_replacement() {
        let mut rng = Rng::stream(1, "replay.test");
        let mut r = ReplayRing::new(1, 100);
        let mut idx = [0usize; 8];
        for i in 0..5 {
            r.push(&[i as f32]);
        }
        assert_eq!(r.sample(&mut rng, 8, &mut idx), 5);
        assert_eq!(&idx[..5], &[0, 1, 2, 3, 4]);
        for i in 5..100 {
            r.push(&[i as f32]);
        }
        let mut seen = [0u32; 100];
        let mut buf = [0usize; 64];
        for _ in 0..200 {
            assert_eq!(r.sample(&mut rng, 64, &mut buf), 64);
            for &i in &buf {
                seen[i] += 1;
            }
        }
        // 12 800 draws over 100 records: every record drawn, none wildly over-represented.
        assert!(seen.iter().all(|&c| c > 60 && c < 200), "{seen:?}");
        let mut dst = [0.0f32; 3];
        r.gather(&[3, 1, 99], 0..1, &mut dst);
        assert_eq!(dst, [3.0, 1.0, 99.0]);
    }
}
