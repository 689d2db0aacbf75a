//! No allocation after creation, on any thread: an agent computing on 3 threads allocates
//! nothing in act, step and update — neither on the caller's thread nor on its workers.
//!
//! The allocator here counts on every thread (the workers are the kernel's own threads), so
//! this file holds a single test: nothing else of the harness runs while it counts.

#[path = "support/point_world.rs"]
mod point_world;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use ites::ites::{Agent, Algo, Config, Mode, Preset, Transition};
use ites::math::Rng;
use point_world::PointWorld;

struct CountAll;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for CountAll {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static A: CountAll = CountAll;

#[test]
fn act_step_update_allocate_nothing_on_any_thread() {
    for algo in [Algo::Ites, Algo::HracLag, Algo::Td3Lag] {
        let mut c = Config::preset(Preset::Tiny, algo, PointWorld::task(30));
        c.schedule.exploration_steps = 90;
        c.schedule.eval_every_steps = 150;
        // Wide enough that the kernels split their work over the workers.
        c.manager.td3.hidden = vec![96, 96];
        c.manager.td3.batch = 64;
        c.controller.td3.hidden = vec![96, 96];
        c.controller.td3.batch = 64;
        c.cost_model.hidden = vec![96, 96];
        c.cost_model.batch = 64;
        c.world_model.hidden = vec![160; c.world_model.hidden.len()];
        c.world_model.batch = 128;
        c.threads = 3;
        let mut agent = Agent::new(&c, 4).unwrap();
        let mut env = PointWorld::new(30);
        let mut rng = Rng::stream(4, "threads_alloc.env");
        let mut a = [0.0f32; 2];
        let mut inside = 0u64;
        for _ in 0..14 {
            env.reset(&mut rng);
            let obs = env.s;
            let before = ALLOCS.load(Ordering::SeqCst);
            agent.begin_episode(&obs, &obs[..2], &env.g, Mode::Train).unwrap();
            inside += ALLOCS.load(Ordering::SeqCst) - before;
            loop {
                let obs = env.s;
                let before = ALLOCS.load(Ordering::SeqCst);
                agent.act(&obs, &obs[..2], &env.g, &mut a).unwrap();
                inside += ALLOCS.load(Ordering::SeqCst) - before;
                let (r, cost, done) = env.step(&a);
                let s2 = env.s;
                let tr = Transition { reward: r, cost, next_obs: &s2, next_achieved_goal: &s2[..2], done };
                let before = ALLOCS.load(Ordering::SeqCst);
                agent.step(&tr).unwrap();
                inside += ALLOCS.load(Ordering::SeqCst) - before;
                if done {
                    break;
                }
            }
            let before = ALLOCS.load(Ordering::SeqCst);
            let rep = agent.update().unwrap();
            inside += ALLOCS.load(Ordering::SeqCst) - before;
            assert!(rep.ran);
        }
        assert!(
            agent.parallel_jobs() > 100,
            "{}: only {} jobs were split",
            algo.name(),
            agent.parallel_jobs()
        );
        assert_eq!(inside, 0, "{}: allocations in act/step/update on 3 threads", algo.name());
    }
}
