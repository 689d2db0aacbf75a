//! Memory that cannot be had is an error at creation, never an abort: more than the
//! configured `memory_limit`, or more than the process may map (an address-space limit, as a
//! container sets). Its own test binary: it lowers this process's address-space limit.

use ites::ites::{Agent, Algo, Config, Error, Preset, Task};

fn antmaze_with_capacity(capacity: usize) -> Config {
    let mut cfg = Config::preset(Preset::AntMaze, Algo::Ites, Task::antmaze(25.0));
    cfg.world_model.capacity = capacity;
    cfg.cost_model.capacity = capacity;
    cfg
}

#[test]
fn memory_limit_and_unobtainable_memory_are_errors() {
    // Over the configured limit: refused before anything is built.
    let mut cfg = antmaze_with_capacity(1_000_000);
    let needed = Agent::memory_bytes(&cfg);
    cfg.memory_limit = needed - 1;
    match Agent::new(&cfg, 1) {
        Err(Error::OutOfMemory { needed: n, limit: Some(l) }) => assert_eq!((n, l), (needed, needed - 1)),
        other => panic!("expected OutOfMemory over the limit, got {:?}", other.err()),
    }
    cfg.memory_limit = needed;
    assert!(Agent::new(&cfg, 1).is_ok(), "exactly the limit is fine");
    assert!(cfg.clone().set("memory_limit", "-1").is_err());

    // More than the address space allows: 10⁸-transition buffers need tens of GB.
    #[cfg(target_os = "linux")]
    {
        let big = antmaze_with_capacity(100_000_000);
        let needed = Agent::memory_bytes(&big);
        let vm = vm_size_bytes();
        let limit = vm + (2 << 30);
        assert!(needed as u64 > limit + (1 << 30), "the test needs an agent larger than the limit");
        let saved = address_space_limit();
        set_address_space_limit(limit, saved.1);
        let made = Agent::new(&big, 1);
        set_address_space_limit(saved.0, saved.1);
        match made {
            Err(Error::OutOfMemory { needed: n, limit: None }) => assert_eq!(n, needed),
            other => panic!("expected OutOfMemory under an address-space limit, got {:?}", other.err()),
        }
        // Nothing was left behind: a normal agent is still created.
        assert!(Agent::new(&antmaze_with_capacity(100_000), 2).is_ok());
    }
}

#[cfg(target_os = "linux")]
#[repr(C)]
struct Rlimit {
    cur: u64,
    max: u64,
}

#[cfg(target_os = "linux")]
unsafe extern "C" {
    fn getrlimit(resource: i32, rlim: *mut Rlimit) -> i32;
    fn setrlimit(resource: i32, rlim: *const Rlimit) -> i32;
}

#[cfg(target_os = "linux")]
const RLIMIT_AS: i32 = 9;

#[cfg(target_os = "linux")]
fn address_space_limit() -> (u64, u64) {
    let mut r = Rlimit { cur: 0, max: 0 };
    // SAFETY: `r` is a valid, writable rlimit.
    assert_eq!(unsafe { getrlimit(RLIMIT_AS, &mut r) }, 0);
    (r.cur, r.max)
}

#[cfg(target_os = "linux")]
fn set_address_space_limit(cur: u64, max: u64) {
    let r = Rlimit { cur, max };
    // SAFETY: `r` is a valid rlimit; lowering the soft limit and raising it back up to the
    // hard limit are both allowed.
    assert_eq!(unsafe { setrlimit(RLIMIT_AS, &r) }, 0);
}

/// The process's current virtual size (`VmSize` in /proc/self/status).
#[cfg(target_os = "linux")]
fn vm_size_bytes() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmSize:")).unwrap();
    let kb: u64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
    kb * 1024
}
