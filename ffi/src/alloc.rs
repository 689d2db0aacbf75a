//! libites' global allocator: the system allocator, plus caller-provided memory blocks for
//! `ites_agent_create_in`, plus a per-thread allocation counter for tests.
//!
//! The agent allocates only inside `Agent::new`
//! (docs/reference-notes.md#no-allocation-after-creation). While `ites_agent_create_in`
//! runs, a per-thread *arena* is active: every allocation of that thread is served from the
//! caller's block by bumping a cursor (aligned per request). The block's address range is
//! registered in a small global table for the agent's lifetime, and a deallocation of a
//! pointer inside a registered range is a no-op (the caller owns the block); everything
//! else goes to the system allocator. Temporary allocations freed during creation therefore
//! use block space too; that is part of the headroom in [`arena_bytes_for`]. If the block
//! runs out, the rest of the creation is served by the system allocator and counted, and
//! the creation then fails with `ITES_BUFFER_TOO_SMALL` naming the bytes needed.
//!
//! The allocator applies to Rust code inside libites only; the host's `malloc` is untouched.

use core::cell::Cell;
use core::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::alloc::{GlobalAlloc, Layout, System};

/// How many agents can live in caller blocks at once.
pub const ITES_MAX_BLOCK_AGENTS: usize = 64;

struct ItesAlloc;

#[global_allocator]
static GLOBAL: ItesAlloc = ItesAlloc;

thread_local! {
    /// Allocation calls (alloc, alloc_zeroed, realloc) made by this thread.
    static COUNT: Cell<u64> = const { Cell::new(0) };
    /// Bytes this thread holds from the system allocator (allocated minus freed).
    static LIVE_BYTES: Cell<i64> = const { Cell::new(0) };
    /// The active arena of this thread: [base, end) and the bump cursor (0 = none active).
    static BASE: Cell<usize> = const { Cell::new(0) };
    static END: Cell<usize> = const { Cell::new(0) };
    static CURSOR: Cell<usize> = const { Cell::new(0) };
}

/// Registered block ranges `[start, end)`; `end == 0` marks a free slot.
static SLOTS: [(AtomicUsize, AtomicUsize); ITES_MAX_BLOCK_AGENTS] =
    [const { (AtomicUsize::new(0), AtomicUsize::new(0)) }; ITES_MAX_BLOCK_AGENTS];
static LIVE: AtomicUsize = AtomicUsize::new(0);
static LOCK: AtomicBool = AtomicBool::new(false);

fn lock() {
    while LOCK.compare_exchange_weak(false, true, Ordering::Acquire, Ordering::Relaxed).is_err() {
        core::hint::spin_loop();
    }
}

fn unlock() {
    LOCK.store(false, Ordering::Release);
}

/// Whether `p` lies inside a registered block.
fn in_block(p: usize) -> bool {
    if LIVE.load(Ordering::Acquire) == 0 {
        return false;
    }
    SLOTS.iter().any(|(s, e)| {
        let end = e.load(Ordering::Acquire);
        end != 0 && p >= s.load(Ordering::Acquire) && p < end
    })
}

/// Why a block cannot be registered.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum RegisterError {
    Full,
    Overlaps,
}

/// Registers `[start, start + len)`; returns its slot.
pub(crate) fn register(start: usize, len: usize) -> Result<usize, RegisterError> {
    let end = start.saturating_add(len);
    lock();
    let mut free = None;
    for (i, (s, e)) in SLOTS.iter().enumerate() {
        let e = e.load(Ordering::Relaxed);
        if e == 0 {
            free = free.or(Some(i));
        } else if start < e && s.load(Ordering::Relaxed) < end {
            unlock();
            return Err(RegisterError::Overlaps);
        }
    }
    let r = match free {
        Some(i) => {
            SLOTS[i].0.store(start, Ordering::Release);
            SLOTS[i].1.store(end, Ordering::Release);
            LIVE.fetch_add(1, Ordering::AcqRel);
            Ok(i)
        }
        None => Err(RegisterError::Full),
    };
    unlock();
    r
}

/// Releases a slot from [`register`].
pub(crate) fn unregister(slot: usize) {
    lock();
    SLOTS[slot].1.store(0, Ordering::Release);
    SLOTS[slot].0.store(0, Ordering::Release);
    LIVE.fetch_sub(1, Ordering::AcqRel);
    unlock();
}

/// While alive, this thread's allocations come from `[base, base + len)`.
pub(crate) struct ArenaScope {
    base: usize,
}

impl ArenaScope {
    /// Activates the arena (the block must be registered already).
    pub(crate) fn enter(base: usize, len: usize) -> ArenaScope {
        BASE.with(|c| c.set(base));
        END.with(|c| c.set(base + len));
        CURSOR.with(|c| c.set(base));
        ArenaScope { base }
    }

    /// Bytes the allocations so far needed from the block (including alignment padding),
    /// also counting what overflowed to the system allocator.
    pub(crate) fn used(&self) -> usize {
        CURSOR.with(|c| c.get()) - self.base
    }
}

impl Drop for ArenaScope {
    fn drop(&mut self) {
        BASE.with(|c| c.set(0));
        END.with(|c| c.set(0));
        CURSOR.with(|c| c.set(0));
    }
}

/// Serves `layout` from the active arena: `Some(ptr)` if one is active and it fits; `None`
/// if none is active. An arena that has run out returns `Some(null)` after counting the
/// request, and the caller falls back to the system allocator.
#[inline]
fn arena_alloc(layout: Layout) -> Option<*mut u8> {
    let end = END.try_with(|c| c.get()).unwrap_or(0);
    if end == 0 {
        return None;
    }
    let cur = CURSOR.with(|c| c.get());
    let at = cur.checked_add(layout.align() - 1)? & !(layout.align() - 1);
    let next = at.checked_add(layout.size())?;
    CURSOR.with(|c| c.set(next));
    Some(if next <= end { at as *mut u8 } else { core::ptr::null_mut() })
}

#[inline]
fn count() {
    let _ = COUNT.try_with(|c| c.set(c.get() + 1));
    TOTAL.fetch_add(1, Ordering::Relaxed);
}

/// Notes `delta` bytes taken from (positive) or given back to (negative) the system
/// allocator by this thread, when the call succeeded (`p` non-NULL).
#[inline]
fn note_live(p: *mut u8, delta: i64) -> *mut u8 {
    if !p.is_null() {
        let _ = LIVE_BYTES.try_with(|c| c.set(c.get() + delta));
    }
    p
}

// SAFETY: every pointer handed out is either from `System` (and returned to it) or inside a
// registered caller block (whose deallocation is a no-op); arena pointers are aligned as
// requested and do not overlap (bump allocation).
unsafe impl GlobalAlloc for ItesAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        match arena_alloc(layout) {
            Some(p) if !p.is_null() => p,
            // SAFETY: forwarded with the caller's layout.
            _ => note_live(unsafe { System.alloc(layout) }, layout.size() as i64),
        }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        match arena_alloc(layout) {
            Some(p) if !p.is_null() => {
                // SAFETY: `p` has `layout.size()` bytes inside the caller's block.
                unsafe { core::ptr::write_bytes(p, 0, layout.size()) };
                p
            }
            // SAFETY: forwarded with the caller's layout.
            _ => note_live(unsafe { System.alloc_zeroed(layout) }, layout.size() as i64),
        }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if !in_block(ptr as usize) {
            note_live(ptr, -(layout.size() as i64));
            // SAFETY: not a block pointer, so it came from `System` with this layout.
            unsafe { System.dealloc(ptr, layout) }
        }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let arena_active = END.try_with(|c| c.get()).unwrap_or(0) != 0;
        if !arena_active && !in_block(ptr as usize) {
            count();
            // SAFETY: a `System` pointer with this layout.
            let new = unsafe { System.realloc(ptr, layout, new_size) };
            return note_live(new, new_size as i64 - layout.size() as i64);
        }
        // SAFETY: `new_size` with the old alignment is a valid layout (GlobalAlloc contract).
        let new_layout = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
        // SAFETY: a non-zero-size layout (GlobalAlloc contract for realloc).
        let new = unsafe { self.alloc(new_layout) };
        if !new.is_null() {
            // SAFETY: both regions are live and at least min(old, new) bytes long.
            unsafe {
                core::ptr::copy_nonoverlapping(ptr, new, layout.size().min(new_size));
                self.dealloc(ptr, layout);
            }
        }
        new
    }
}

/// Bytes the calling thread holds from the system allocator through libites' allocator:
/// allocated minus freed (what lives in caller blocks is not counted).
pub(crate) fn thread_live_bytes() -> i64 {
    LIVE_BYTES.try_with(|c| c.get()).unwrap_or(0)
}

/// Allocation calls made so far by the calling thread through libites' allocator.
/// Allocation calls served on every thread.
static TOTAL: core::sync::atomic::AtomicU64 = core::sync::atomic::AtomicU64::new(0);

pub(crate) fn total_alloc_count() -> u64 {
    TOTAL.load(Ordering::Relaxed)
}

/// Whether `p` lies inside a caller block of a live agent.
pub(crate) fn in_caller_block(p: usize) -> bool {
    in_block(p)
}

pub(crate) fn thread_alloc_count() -> u64 {
    COUNT.try_with(|c| c.get()).unwrap_or(0)
}

/// The block size `ites_agent_create_in` needs for an agent whose parts need `memory_bytes`
/// (`Config::memory_bytes`): the parts themselves, alignment padding and temporaries of the
/// creation, the configuration copy and the handle. Checked against measured creations of
/// every preset and algorithm by the tests.
pub(crate) fn arena_bytes_for(memory_bytes: usize) -> usize {
    memory_bytes + memory_bytes / 64 + 256 * 1024
}
