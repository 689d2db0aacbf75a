//! A fixed set of worker threads for data-parallel kernels whose results do not depend on
//! how many threads computed them.
//!
//! A [`Pool`] of `threads` threads is the caller's thread plus `threads − 1` workers, created
//! with the pool and joined when it drops. [`Pool::run`] hands out the tasks `0..tasks` of
//! one job (a `Fn(usize)` on the caller's stack: nothing is boxed, nothing allocates) to
//! whichever thread asks first, the caller included, and returns when every task is done.
//!
//! **Determinism.** A task must compute its own disjoint part of the result from inputs no
//! other task of the job writes, in an order fixed by its index alone. Then the result is the
//! same bits whichever thread ran which task and however many threads there are: the pool
//! decides *who* computes a part, never *what* a part is or in which order its sums run.
//! The kernels that use it (matrix products split by rows or by output columns, elementwise
//! vector operations split into fixed chunks, one optimiser step split by parameter ranges)
//! split their work only where the single-threaded kernel's chains are already independent.
//!
//! **Floating-point environment.** Workers compute in the agent's environment
//! ([`super::AgentFpEnv`]: flush-to-zero, round to nearest, exceptions masked) for their
//! whole life, as the caller does inside the agent.
//!
//! **Panics.** A task that panics on a worker is caught there; once every task of the job
//! has finished, [`Pool::run`] panics on the caller's thread, so the caller's own panic
//! handling (the C ABI poisons the agent) applies as for a panic of its own. The workers
//! stay usable.
//!
//! **The ambient pool.** The matrix and vector kernels take no pool argument: a caller makes
//! a pool current on its thread for the duration of a closure ([`Pool::enter`]) and the
//! kernels use [`par_for`], which runs on the current pool, or serially without one. Inside a
//! job no pool is current, so a kernel called from a task runs serially.
//!
//! Waiting workers spin for a short while (a training update runs its kernels back to back)
//! and then sleep on a condition variable until the next job; a new worker sleeps until its
//! first.

use std::cell::{Cell, UnsafeCell};
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

/// The most threads a pool takes (the caller included).
pub const MAX_THREADS: usize = 64;

/// The most tasks one job takes.
pub const MAX_TASKS: usize = 1 << 16;

/// How long a waiting worker spins before it sleeps, and the caller waiting for the last
/// tasks before it yields its core (iterations of a spin-loop hint, about 50 µs).
const SPINS: u32 = 20_000;

/// One job: the task function (its lifetime erased; it lives on the caller's stack until
/// every task is done; the task count travels in `claim`).
#[derive(Clone, Copy)]
struct Job {
    f: *const (dyn Fn(usize) + Sync),
}

/// What the caller and the workers share.
struct Shared {
    /// The current job; written by the caller only while no task of a job is claimable.
    job: UnsafeCell<Job>,
    /// `generation << 32 | tasks << 16 | next`: a task is claimed by advancing `next` below
    /// `tasks` within the current generation, so a worker late from an earlier job can never
    /// claim a task of a later one.
    claim: AtomicU64,
    /// Tasks of the current job finished.
    done: AtomicUsize,
    /// A task of the current job panicked.
    panicked: AtomicBool,
    /// The pool is dropping.
    quit: AtomicBool,
    /// Workers asleep (or about to be) on `wake`.
    sleepers: AtomicUsize,
    /// Workers that have started (whatever a new thread allocates for itself is done by then).
    ready: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
}

// SAFETY: `job` is written only by the thread that owns the pool, while no task is claimable
// (before the generation that publishes it), and read by a worker only after it has claimed a
// task of that generation, which the writer waits for; the rest is atomics and std's
// synchronisation.
unsafe impl Sync for Shared {}
// SAFETY: as above; the raw task pointer is only dereferenced under that protocol.
unsafe impl Send for Shared {}

const GEN_SHIFT: u32 = 32;
const TASKS_SHIFT: u32 = 16;
const LOW: u64 = (1 << 16) - 1;

fn pack(generation: u64, tasks: usize, next: usize) -> u64 {
    (generation << GEN_SHIFT) | ((tasks as u64 & LOW) << TASKS_SHIFT) | (next as u64 & LOW)
}

fn unpack(c: u64) -> (u64, usize, usize) {
    (c >> GEN_SHIFT, ((c >> TASKS_SHIFT) & LOW) as usize, (c & LOW) as usize)
}

impl Shared {
    /// Claims one task of generation `generation`, if one is left.
    fn claim(&self, generation: u64) -> Option<usize> {
        let mut c = self.claim.load(Ordering::Acquire);
        loop {
            let (g, tasks, next) = unpack(c);
            if g != generation || next >= tasks {
                return None;
            }
            match self.claim.compare_exchange_weak(
                c,
                pack(g, tasks, next + 1),
                Ordering::AcqRel,
                Ordering::Acquire,
            ) {
                Ok(_) => return Some(next),
                Err(now) => c = now,
            }
        }
    }

    /// Runs the claimed task `i` of the current job and counts it done.
    fn execute(&self, i: usize) {
        // SAFETY: task `i` of the current generation is claimed and not done, so the caller
        // is still waiting in `Pool::run` and the job (and the closure it points to) is live.
        let job = unsafe { *self.job.get() };
        // SAFETY: as above: the closure outlives every task of its job.
        let f = unsafe { &*job.f };
        if catch_unwind(AssertUnwindSafe(|| f(i))).is_err() {
            self.panicked.store(true, Ordering::Release);
        }
        self.done.fetch_add(1, Ordering::AcqRel);
    }
}

/// The caller's thread plus `threads − 1` workers (see the module documentation).
pub struct Pool {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    threads: usize,
    /// The generation of the last job.
    generation: AtomicU64,
    /// A job is running (a second caller meanwhile runs its tasks itself).
    busy: AtomicBool,
    /// Jobs run on more than one thread so far.
    jobs: AtomicU64,
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pool").field("threads", &self.threads).finish()
    }
}

/// Why a pool could not be made.
#[derive(Debug)]
pub enum PoolError {
    /// `threads` is 0 or above [`MAX_THREADS`].
    Threads(usize),
    /// The system refused a thread.
    Spawn(std::io::Error),
}

impl std::fmt::Display for PoolError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PoolError::Threads(n) => write!(f, "threads = {n}: must be 1 to {MAX_THREADS}"),
            PoolError::Spawn(e) => write!(f, "could not start a worker thread: {e}"),
        }
    }
}

impl std::error::Error for PoolError {}

impl Pool {
    /// A pool of `threads` threads (1 to [`MAX_THREADS`]; 1 starts no worker).
    pub fn new(threads: usize) -> Result<Pool, PoolError> {
        if threads == 0 || threads > MAX_THREADS {
            return Err(PoolError::Threads(threads));
        }
        let shared = Arc::new(Shared {
            job: UnsafeCell::new(Job { f: &noop as &(dyn Fn(usize) + Sync) }),
            claim: AtomicU64::new(0),
            done: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            quit: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            ready: AtomicUsize::new(0),
            lock: Mutex::new(()),
            wake: Condvar::new(),
        });
        let mut pool = Pool {
            shared,
            workers: Vec::with_capacity(threads - 1),
            threads,
            generation: AtomicU64::new(0),
            busy: AtomicBool::new(false),
            jobs: AtomicU64::new(0),
        };
        for w in 1..threads {
            let s = Arc::clone(&pool.shared);
            let h = std::thread::Builder::new()
                .name(format!("ites-worker-{w}"))
                .spawn(move || worker(&s))
                .map_err(PoolError::Spawn)?;
            pool.workers.push(h);
        }
        // The workers' own start-up (thread-locals, the thread handle) happens now, not in
        // the first job.
        while pool.shared.ready.load(Ordering::Acquire) < threads - 1 {
            std::thread::yield_now();
        }
        Ok(pool)
    }

    /// The threads of the pool, the caller's included.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Jobs this pool has handed out to its workers so far (a job of one task, or one run
    /// while another was running, does not count).
    pub fn jobs(&self) -> u64 {
        self.jobs.load(Ordering::Relaxed)
    }

    /// Runs `f(0)`, …, `f(tasks − 1)` on the pool's threads (the caller's among them) and
    /// returns when all have finished. Panics, on the caller's thread, if a task panicked
    /// (after every task has finished), and if `tasks` exceeds [`MAX_TASKS`].
    pub fn run(&self, tasks: usize, f: &(dyn Fn(usize) + Sync)) {
        assert!(tasks <= MAX_TASKS, "Pool::run: {tasks} tasks (at most {MAX_TASKS})");
        if tasks == 0 {
            return;
        }
        if self.threads == 1 || tasks == 1 || self.busy.swap(true, Ordering::Acquire) {
            for i in 0..tasks {
                f(i);
            }
            return;
        }
        self.jobs.fetch_add(1, Ordering::Relaxed);
        let s = &*self.shared;
        let g = (self.generation.load(Ordering::Relaxed) + 1) & ((1 << (64 - GEN_SHIFT)) - 1);
        self.generation.store(g, Ordering::Relaxed);
        // SAFETY: every task of the previous job is done, so no worker reads `job` until it
        // claims a task of generation `g`, published below. The lifetime is erased: `f`
        // outlives every task, since this function returns only when all are done.
        unsafe {
            *s.job.get() =
                Job { f: std::mem::transmute::<&(dyn Fn(usize) + Sync), &'static (dyn Fn(usize) + Sync)>(f) };
        }
        s.done.store(0, Ordering::Relaxed);
        s.claim.store(pack(g, tasks, 0), Ordering::SeqCst);
        if s.sleepers.load(Ordering::SeqCst) > 0 {
            let _l = s.lock.lock().unwrap_or_else(|e| e.into_inner());
            s.wake.notify_all();
        }
        // The caller works too; no kernel it calls may start a job of its own meanwhile.
        let outer = CURRENT.with(|c| c.replace(std::ptr::null()));
        while let Some(i) = s.claim(g) {
            s.execute(i);
        }
        // The last tasks are on workers. Spin while they are likely to be running; past
        // that, a worker has lost its core (more threads than cores, or other processes), and
        // spinning on would keep it off the core it needs: yield instead.
        let mut spins = 0u32;
        while s.done.load(Ordering::Acquire) < tasks {
            if spins < SPINS {
                spins += 1;
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
        CURRENT.with(|c| c.set(outer));
        self.busy.store(false, Ordering::Release);
        if s.panicked.swap(false, Ordering::AcqRel) {
            resume_unwind(Box::new("a task on the agent's thread pool panicked"));
        }
    }

    /// Runs `f` with this pool current on the calling thread (the kernels' [`par_for`] uses
    /// it); the previous one comes back afterwards, also when `f` panics.
    pub fn enter<R>(&self, f: impl FnOnce() -> R) -> R {
        struct Restore(*const Pool);
        impl Drop for Restore {
            fn drop(&mut self) {
                CURRENT.with(|c| c.set(self.0));
            }
        }
        let _restore = Restore(CURRENT.with(|c| c.replace(self as *const Pool)));
        f()
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        let s = &*self.shared;
        s.quit.store(true, Ordering::SeqCst);
        let g = self.generation.load(Ordering::Relaxed) + 1;
        s.claim.store(pack(g, 0, 0), Ordering::SeqCst);
        {
            let _l = s.lock.lock().unwrap_or_else(|e| e.into_inner());
            s.wake.notify_all();
        }
        for h in self.workers.drain(..) {
            let _ = h.join();
        }
    }
}

fn noop(_: usize) {}

/// A worker's life: wait for a generation, work on its tasks, repeat.
fn worker(s: &Shared) {
    super::AgentFpEnv::run(|| {
        // Touch what a first job would: the thread-local of the ambient pool.
        let _ = threads();
        s.ready.fetch_add(1, Ordering::Release);
        let mut seen = 0u64;
        loop {
            // Wait for a new generation: spin a little, then sleep. Before its first job a
            // worker sleeps at once: an agent may be made long before it trains (or made,
            // checked and dropped), and a spinning worker would take a core from whatever
            // the program does meanwhile.
            let mut spins = if seen == 0 { SPINS } else { 0 };
            let g = loop {
                let (g, _, _) = unpack(s.claim.load(Ordering::Acquire));
                if g != seen || s.quit.load(Ordering::Acquire) {
                    break g;
                }
                if spins < SPINS {
                    spins += 1;
                    std::hint::spin_loop();
                    continue;
                }
                let mut l = s.lock.lock().unwrap_or_else(|e| e.into_inner());
                s.sleepers.fetch_add(1, Ordering::SeqCst);
                loop {
                    let (g, _, _) = unpack(s.claim.load(Ordering::SeqCst));
                    if g != seen || s.quit.load(Ordering::SeqCst) {
                        break;
                    }
                    l = s.wake.wait(l).unwrap_or_else(|e| e.into_inner());
                }
                s.sleepers.fetch_sub(1, Ordering::SeqCst);
                drop(l);
                spins = 0;
            };
            if s.quit.load(Ordering::Acquire) {
                return;
            }
            seen = g;
            while let Some(i) = s.claim(g) {
                s.execute(i);
            }
        }
    })
}

thread_local! {
    /// The pool current on this thread ([`Pool::enter`]), or null.
    static CURRENT: Cell<*const Pool> = const { Cell::new(std::ptr::null()) };
}

/// The threads of the pool current on this thread (1 without one, and inside a job).
pub fn threads() -> usize {
    CURRENT.with(|c| {
        let p = c.get();
        // SAFETY: a non-null pointer was set by `Pool::enter`, whose pool outlives it.
        if p.is_null() { 1 } else { unsafe { (*p).threads } }
    })
}

/// Runs `f(0)`, …, `f(tasks − 1)`: on the current pool when there is one, else in order on
/// this thread. The tasks must be independent (see the module documentation).
pub fn par_for(tasks: usize, f: &(dyn Fn(usize) + Sync)) {
    let p = CURRENT.with(|c| c.get());
    if p.is_null() || tasks <= 1 {
        for i in 0..tasks {
            f(i);
        }
    } else {
        // SAFETY: set by `Pool::enter`, whose pool outlives it.
        unsafe { (*p).run(tasks, f) }
    }
}

/// Products (or passes through a layer stack) of fewer multiply-adds than this run on one
/// thread: handing out a job and waiting for it cost about a microsecond, this is some ten.
pub const PAR_MIN_MACS: usize = 1 << 18;

/// Elementwise work of fewer elements than this runs on one thread.
pub const PAR_MIN_ELEMS: usize = 1 << 14;

/// Splits `0..len` into one range per thread of the current pool (boundaries on multiples
/// of 64 elements) and runs `f` on each, or `f(0..len)` on this thread when there is no pool
/// or `len` is below [`PAR_MIN_ELEMS`]. For elementwise work: each element's result must
/// depend on its own inputs only.
pub fn par_ranges(len: usize, f: &(dyn Fn(std::ops::Range<usize>) + Sync)) {
    let t = threads();
    if t < 2 || len < PAR_MIN_ELEMS {
        f(0..len);
        return;
    }
    let chunk = len.div_ceil(t).next_multiple_of(64);
    let tasks = len.div_ceil(chunk);
    par_for(tasks, &|i| f(i * chunk..((i + 1) * chunk).min(len)));
}

/// A raw pointer that tasks may share, for kernels that write disjoint parts of one buffer.
#[derive(Clone, Copy, Debug)]
pub struct SendPtr<T>(pub *mut T);
// SAFETY: a task writes only its own disjoint part (the kernels' contract).
unsafe impl<T> Send for SendPtr<T> {}
// SAFETY: as above.
unsafe impl<T> Sync for SendPtr<T> {}

impl<T> SendPtr<T> {
    /// The pointer (a method, so closures capture the whole `Sync` wrapper, not the field).
    #[inline]
    pub fn get(self) -> *mut T {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_task_runs_once() {
        for threads in 1..=4 {
            let pool = Pool::new(threads).unwrap();
            for tasks in [0, 1, 2, 3, 7, 64, 1000] {
                let hits: Vec<AtomicUsize> = (0..tasks).map(|_| AtomicUsize::new(0)).collect();
                pool.run(tasks, &|i| {
                    hits[i].fetch_add(1, Ordering::Relaxed);
                });
                assert!(
                    hits.iter().all(|h| h.load(Ordering::Relaxed) == 1),
                    "threads {threads} tasks {tasks}"
                );
            }
        }
    }

    #[test]
    fn workers_flush_subnormals() {
        let pool = Pool::new(3).unwrap();
        let all = AtomicUsize::new(0);
        pool.enter(|| {
            super::super::AgentFpEnv::run(|| {
                par_for(64, &|_| {
                    if super::super::fpenv::flushing() {
                        all.fetch_add(1, Ordering::Relaxed);
                    }
                    std::thread::yield_now();
                })
            })
        });
        assert_eq!(all.load(Ordering::Relaxed), 64);
    }

    #[test]
    fn a_worker_panic_reaches_the_caller_and_the_pool_survives() {
        let pool = Pool::new(2).unwrap();
        let caller = std::thread::current().id();
        let worker_ran = AtomicBool::new(false);
        // Task 0 or 1 lands on the caller, which waits (up to 10 s) for the worker to take
        // the other one; the worker's task panics.
        let r = catch_unwind(AssertUnwindSafe(|| {
            pool.run(2, &|_| {
                if std::thread::current().id() != caller {
                    worker_ran.store(true, Ordering::SeqCst);
                    panic!("worker fails");
                }
                let t0 = std::time::Instant::now();
                while !worker_ran.load(Ordering::SeqCst) && t0.elapsed().as_secs() < 10 {
                    std::thread::yield_now();
                }
            })
        }));
        assert!(worker_ran.load(Ordering::SeqCst), "the worker never took a task");
        assert!(r.is_err(), "the worker's panic did not reach the caller");
        let n = AtomicUsize::new(0);
        pool.run(100, &|_| {
            n.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(n.load(Ordering::Relaxed), 100);
        let r = catch_unwind(AssertUnwindSafe(|| pool.run(4, &|_| panic!("all fail"))));
        assert!(r.is_err());
        pool.run(4, &|_| {});
    }

    #[test]
    fn nested_kernels_run_serially_inside_a_job() {
        let pool = Pool::new(2).unwrap();
        pool.enter(|| {
            assert_eq!(threads(), 2);
            par_for(4, &|_| {
                assert_eq!(threads(), 1);
                par_for(3, &|_| {});
            });
            assert_eq!(threads(), 2);
        });
        assert_eq!(threads(), 1);
    }

    #[test]
    fn sleeping_workers_wake() {
        let pool = Pool::new(2).unwrap();
        for _ in 0..3 {
            std::thread::sleep(std::time::Duration::from_millis(20));
            let n = AtomicUsize::new(0);
            pool.run(16, &|_| {
                n.fetch_add(1, Ordering::Relaxed);
            });
            assert_eq!(n.load(Ordering::Relaxed), 16);
        }
    }

    #[test]
    fn bad_thread_counts_are_refused() {
        assert!(matches!(Pool::new(0), Err(PoolError::Threads(0))));
        assert!(matches!(Pool::new(MAX_THREADS + 1), Err(PoolError::Threads(_))));
    }
}
