//! `abi`: sequences of C ABI calls decoded from the input, with arbitrary arguments, NULLs,
//! misaligned pointers, wrong lengths and wrong struct sizes.
//!
//! Two agent handles are made alike (a subject and its twin, from one configuration or one
//! bank checkpoint), and two environment handles alike. Every call on the subject (or the
//! subject environment) that succeeds is repeated on the twin, which must succeed with the
//! same outputs bit for bit; a call that fails is not, so the twin stays untouched by it.
//! Properties:
//! - no panic escapes and none is caught: `ITES_PANIC` (and so `ITES_POISONED`) is a failure;
//! - every status is a documented `ites_status` value with a text (`ites_status_str`);
//! - a failing call writes nothing to its out-parameters (buffers keep their sentinel bits);
//! - `ites_last_error` with any buffer follows its convention (full length in `*written`,
//!   NUL-terminated UTF-8 cut to fit, `ITES_BUFFER_TOO_SMALL` when cut);
//! - at the end the subject acts byte for byte like the twin: equal digests, equal checkpoint
//!   bytes, equal actions in a fresh evaluation episode.

use core::ffi::{c_char, c_void};

use arbitrary::{Result, Unstructured};
use ffi::ites_status::{self, *};
use ffi::{ites_agent, ites_config, ites_env};

use crate::common::{checkpoints, float, floats, plains};

const SENTINEL: u32 = 0x7FC0_ABCD;

/// A float buffer argument: NULL, misaligned, or values (any length and bits).
#[derive(Clone)]
struct Buf {
    data: Vec<f32>,
    null: bool,
    misaligned: bool,
}

impl Buf {
    fn new(u: &mut Unstructured<'_>, want: usize) -> Result<Buf> {
        let k = u.int_in_range(0u8..=31)?;
        let data = if k < 20 { plains(u, want)? } else { floats(u, want)? };
        Ok(Buf { data, null: k == 30, misaligned: k == 31 })
    }
    /// An output buffer of `want` floats (or not), filled with the sentinel.
    fn out(u: &mut Unstructured<'_>, want: usize) -> Result<Buf> {
        let mut b = Buf::new(u, want)?;
        b.data.iter_mut().for_each(|x| *x = f32::from_bits(SENTINEL));
        Ok(b)
    }
    fn len(&self) -> usize {
        self.data.len()
    }
    /// The pointer to pass; a misaligned one points one byte into a copy with room.
    fn ptr(&mut self, spare: &mut Vec<u8>) -> *mut f32 {
        if self.null {
            core::ptr::null_mut()
        } else if self.misaligned {
            *spare = vec![0u8; 4 * self.data.len() + 8];
            // SAFETY: inside `spare`.
            unsafe { spare.as_mut_ptr().add(1).cast() }
        } else {
            self.data.as_mut_ptr()
        }
    }
    fn untouched(&self) -> bool {
        self.data.iter().all(|x| x.to_bits() == SENTINEL)
    }
    fn bits(&self) -> Vec<u64> {
        self.data.iter().map(|x| u64::from(x.to_bits())).collect()
    }
}

/// A `size` field value: right, or off.
fn size_field(u: &mut Unstructured<'_>, right: usize) -> Result<usize> {
    Ok(match u.int_in_range(0u8..=15)? {
        0 => 0,
        1 => right - 1,
        2 => right + 8,
        3 => u.arbitrary()?,
        _ => right,
    })
}

struct Dims {
    od: usize,
    gd: usize,
    ad: usize,
}

#[derive(Clone)]
enum AgentCall {
    Begin { obs: Buf, ag: Buf, g: Buf, mode: u32 },
    Act { obs: Buf, ag: Buf, g: Buf, action: Buf, info: Option<usize> },
    Step { t: Option<(usize, f32, f32, Buf, Buf, u8)> },
    Update { report: Option<usize>, slice: Option<u64> },
    Safety { obs: Buf, sg: Buf, out: bool },
    Digest { out: bool },
    Subgoal { out: Buf },
    CheckpointSize { out: bool },
    SaveCheckpoint { len: usize, buf: bool, written: bool },
    Load { bytes: Option<Vec<u8>> },
    LoadFile { path: bool },
    SavePolicy { len: usize, written: bool },
    IsPolicy { out: bool },
    BlockUsed { out: bool },
}

fn mode(u: &mut Unstructured<'_>) -> Result<u32> {
    Ok(if u.ratio(1u8, 16u8)? { u.arbitrary()? } else { u.int_in_range(0..=1)? })
}

fn report(u: &mut Unstructured<'_>) -> Result<Option<usize>> {
    Ok(if u.ratio(1u8, 16u8)? { None } else { Some(size_field(u, size_of::<ffi::ites_update_report>())?) })
}

fn agent_call(u: &mut Unstructured<'_>, d: &Dims, own: &[u8]) -> Result<AgentCall> {
    let (od, gd, ad) = (d.od, d.gd, d.ad);
    Ok(match u.int_in_range(0u8..=14)? {
        0 => AgentCall::Begin {
            obs: Buf::new(u, od)?,
            ag: Buf::new(u, gd)?,
            g: Buf::new(u, gd)?,
            mode: mode(u)?,
        },
        1..=3 => AgentCall::Act {
            obs: Buf::new(u, od)?,
            ag: Buf::new(u, gd)?,
            g: Buf::new(u, gd)?,
            action: Buf::out(u, ad)?,
            info: if u.arbitrary()? { None } else { Some(size_field(u, size_of::<ffi::ites_act_info>())?) },
        },
        4..=5 => AgentCall::Step {
            t: if u.ratio(1u8, 16u8)? {
                None
            } else {
                let cost = if u.ratio(3u8, 4u8)? { f32::from(u.int_in_range(0u8..=1)?) } else { float(u)? };
                let reward = if u.ratio(3u8, 4u8)? { crate::common::plain(u)? } else { float(u)? };
                let done = if u.ratio(1u8, 4u8)? { u.arbitrary()? } else { 0 };
                Some((
                    size_field(u, size_of::<ffi::ites_transition>())?,
                    reward,
                    cost,
                    Buf::new(u, od)?,
                    Buf::new(u, gd)?,
                    done,
                ))
            },
        },
        6 => AgentCall::Update {
            report: report(u)?,
            slice: if u.arbitrary()? { Some(u.int_in_range(0..=40)?) } else { None },
        },
        7 => AgentCall::Safety { obs: Buf::new(u, od)?, sg: Buf::new(u, gd)?, out: u.ratio(15u8, 16u8)? },
        8 => AgentCall::Digest { out: u.ratio(15u8, 16u8)? },
        9 => AgentCall::Subgoal { out: Buf::out(u, gd)? },
        10 => AgentCall::CheckpointSize { out: u.ratio(15u8, 16u8)? },
        11 => AgentCall::SaveCheckpoint {
            len: if u.arbitrary()? { own.len() } else { u.int_in_range(0..=own.len() + 8)? },
            buf: u.ratio(15u8, 16u8)?,
            written: u.ratio(15u8, 16u8)?,
        },
        12 => AgentCall::Load {
            bytes: if u.ratio(1u8, 16u8)? {
                None
            } else {
                let mut b = own.to_vec();
                match u.int_in_range(0u8..=3)? {
                    0 => {}
                    1 => b.truncate(u.int_in_range(0..=b.len())?),
                    2 => {
                        if !b.is_empty() {
                            let at = u.choose_index(b.len())?;
                            b[at] ^= u.int_in_range(1..=255)?;
                        }
                    }
                    _ => b = checkpoints()[u.choose_index(checkpoints().len())?].clone(),
                }
                Some(b)
            },
        },
        13 => match u.int_in_range(0u8..=3)? {
            0 => AgentCall::LoadFile { path: u.arbitrary()? },
            1 => AgentCall::SavePolicy { len: u.int_in_range(0..=100_000)?, written: u.ratio(15u8, 16u8)? },
            2 => AgentCall::IsPolicy { out: u.arbitrary()? },
            _ => AgentCall::BlockUsed { out: u.arbitrary()? },
        },
        _ => AgentCall::Update { report: report(u)?, slice: None },
    })
}

fn check(s: ites_status) -> ites_status {
    assert!(!matches!(s, ITES_PANIC | ITES_POISONED), "{s:?}: {}", last_error());
    // SAFETY: a static NUL-terminated string.
    let text = unsafe { core::ffi::CStr::from_ptr(ffi::ites_status_str(s as u32)) };
    assert_ne!(text.to_bytes(), b"unknown status");
    s
}

fn last_error() -> String {
    let mut buf = [0u8; ffi::ITES_ERROR_MESSAGE_MAX];
    let mut n = 0;
    // SAFETY: a buffer of its length and a writable size_t.
    unsafe { ffi::ites_last_error(buf.as_mut_ptr().cast(), buf.len(), &mut n) };
    String::from_utf8_lossy(&buf[..n.min(buf.len() - 1)]).into_owned()
}

fn report_bits(r: &ffi::ites_update_report) -> Vec<u64> {
    vec![
        r.total_steps,
        r.episodes,
        r.lambda.to_bits(),
        r.units,
        r.units_left,
        u64::from(r.pretrain_rounds),
        u64::from(r.cost_model_iterations),
        u64::from(r.controller_iterations),
        u64::from(r.manager_iterations),
        u64::from(r.cost_model_loss.to_bits()),
        u64::from(r.controller_critic_loss.to_bits()),
        u64::from(r.controller_actor_loss.to_bits()),
        u64::from(r.imagined_safety.to_bits()),
        u64::from(r.manager_critic_loss.to_bits()),
        u64::from(r.adjacency_loss.to_bits()),
        u64::from(r.world_model_holdout_mse.to_bits()),
        u64::from(r.ran)
            | u64::from(r.finished) << 1
            | u64::from(r.warm_up) << 2
            | u64::from(r.eval_due) << 3,
    ]
}

/// Makes one agent call on `h`; returns the status and the outputs' bits.
fn call(c: &AgentCall, h: *mut ites_agent) -> (ites_status, Vec<u64>) {
    let mut c = c.clone();
    let (mut s1, mut s2, mut s3, mut s4) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    // SAFETY: every pointer is NULL, or valid for the length passed with it (a misaligned one
    // points into a spare buffer with room), or a live handle; out-structs are writable.
    unsafe {
        match &mut c {
            AgentCall::Begin { obs, ag, g, mode } => {
                let s = ffi::ites_agent_begin_episode(
                    h,
                    obs.ptr(&mut s1),
                    obs.len(),
                    ag.ptr(&mut s2),
                    ag.len(),
                    g.ptr(&mut s3),
                    g.len(),
                    *mode,
                );
                (s, vec![])
            }
            AgentCall::Act { obs, ag, g, action, info } => {
                let mut i =
                    ffi::ites_act_info { size: info.unwrap_or(0), new_subgoal: false, warm_up: false };
                let ip = if info.is_some() { &mut i as *mut _ } else { core::ptr::null_mut() };
                let s = ffi::ites_agent_act(
                    h,
                    obs.ptr(&mut s1),
                    obs.len(),
                    ag.ptr(&mut s2),
                    ag.len(),
                    g.ptr(&mut s3),
                    g.len(),
                    action.ptr(&mut s4),
                    action.len(),
                    ip,
                );
                if s != ITES_OK {
                    assert!(action.untouched(), "act wrote its action on failure");
                    assert!(!i.new_subgoal && !i.warm_up, "act wrote its info on failure");
                }
                let mut out = action.bits();
                out.push(u64::from(i.new_subgoal) | u64::from(i.warm_up) << 1);
                (s, out)
            }
            AgentCall::Step { t } => match t {
                None => (ffi::ites_agent_step(h, core::ptr::null()), vec![]),
                Some((size, reward, cost, obs, ag, done)) => {
                    let tr = ffi::ites_transition {
                        size: *size,
                        reward: *reward,
                        cost: *cost,
                        next_obs: obs.ptr(&mut s1),
                        next_obs_len: obs.len(),
                        next_achieved_goal: ag.ptr(&mut s2),
                        next_achieved_goal_len: ag.len(),
                        done: *done,
                    };
                    (ffi::ites_agent_step(h, &tr), vec![])
                }
            },
            AgentCall::Update { report, slice } => {
                // SAFETY: all fields are integers, floats and bools (false is all zeros).
                let mut r: ffi::ites_update_report = core::mem::zeroed();
                r.size = report.unwrap_or(0);
                let rp = if report.is_some() { &mut r as *mut _ } else { core::ptr::null_mut() };
                let s = match slice {
                    Some(n) => ffi::ites_agent_update_slice(h, *n, rp),
                    None => ffi::ites_agent_update(h, rp),
                };
                if s != ITES_OK {
                    assert_eq!(r.total_steps, 0, "update wrote its report on failure");
                }
                (s, report_bits(&r))
            }
            AgentCall::Safety { obs, sg, out } => {
                let mut p = f32::from_bits(SENTINEL);
                let s = ffi::ites_agent_safety(
                    h,
                    obs.ptr(&mut s1),
                    obs.len(),
                    sg.ptr(&mut s2),
                    sg.len(),
                    if *out { &mut p } else { core::ptr::null_mut() },
                );
                if s == ITES_OK {
                    assert!((0.0..=1.0).contains(&p), "safety {p}");
                } else {
                    assert_eq!(p.to_bits(), SENTINEL, "safety wrote on failure");
                }
                (s, vec![u64::from(p.to_bits())])
            }
            AgentCall::Digest { out } => {
                let mut d = 0u64;
                (ffi::ites_agent_digest(h, if *out { &mut d } else { core::ptr::null_mut() }), vec![d])
            }
            AgentCall::Subgoal { out } => {
                let s = ffi::ites_agent_subgoal(h, out.ptr(&mut s1), out.len());
                if s != ITES_OK {
                    assert!(out.untouched(), "subgoal wrote on failure");
                }
                (s, out.bits())
            }
            AgentCall::CheckpointSize { out } => {
                let mut n = 0usize;
                (
                    ffi::ites_agent_checkpoint_size(h, if *out { &mut n } else { core::ptr::null_mut() }),
                    vec![n as u64],
                )
            }
            AgentCall::SaveCheckpoint { len, buf, written } => {
                let mut b = vec![0xA5u8; *len];
                let mut n = 0usize;
                let s = ffi::ites_agent_save_checkpoint(
                    h,
                    if *buf { b.as_mut_ptr().cast() } else { core::ptr::null_mut() },
                    *len,
                    if *written { &mut n } else { core::ptr::null_mut() },
                );
                if s != ITES_OK {
                    assert!(b.iter().all(|&x| x == 0xA5), "save_checkpoint wrote on failure");
                }
                (s, vec![n as u64, kernel::math::persist::crc32(&b) as u64])
            }
            AgentCall::Load { bytes } => {
                let s = match bytes {
                    None => ffi::ites_agent_load_checkpoint(h, core::ptr::null(), 10),
                    Some(b) => ffi::ites_agent_load_checkpoint(h, b.as_ptr().cast(), b.len()),
                };
                (s, vec![])
            }
            AgentCall::LoadFile { path } => {
                let p: *const c_char =
                    if *path { c"/nonexistent/ites-fuzz/checkpoint.itc".as_ptr() } else { core::ptr::null() };
                (ffi::ites_agent_load_checkpoint_file(h, p), vec![])
            }
            AgentCall::SavePolicy { len, written } => {
                let mut b = vec![0xA5u8; *len];
                let mut n = 0usize;
                let s = ffi::ites_agent_save_policy(
                    h,
                    b.as_mut_ptr().cast(),
                    *len,
                    if *written { &mut n } else { core::ptr::null_mut() },
                );
                (s, vec![n as u64, kernel::math::persist::crc32(&b) as u64])
            }
            AgentCall::IsPolicy { out } => {
                let mut p = false;
                (
                    ffi::ites_agent_is_policy(h, if *out { &mut p } else { core::ptr::null_mut() }),
                    vec![u64::from(p)],
                )
            }
            AgentCall::BlockUsed { out } => {
                let mut n = 0usize;
                (
                    ffi::ites_agent_block_used(h, if *out { &mut n } else { core::ptr::null_mut() }),
                    vec![n as u64],
                )
            }
        }
    }
}

/// The subject's checkpoint (empty while an update is unfinished).
fn checkpoint_of(h: *mut ites_agent) -> Vec<u8> {
    let mut n = 0usize;
    // SAFETY: a live handle; a size query, then a buffer of that size.
    unsafe {
        if ffi::ites_agent_save_checkpoint(h, core::ptr::null_mut(), 0, &mut n) != ITES_OK {
            return Vec::new();
        }
        let mut b = vec![0u8; n];
        assert_eq!(ffi::ites_agent_save_checkpoint(h, b.as_mut_ptr().cast(), n, &mut n), ITES_OK);
        b
    }
}

fn default_config(u: &mut Unstructured<'_>) -> Result<ites_config> {
    let t = crate::common::small_task();
    // SAFETY: every field of these structs is an integer, a float or an array of them.
    let mut task: ffi::ites_task = unsafe { core::mem::zeroed() };
    task.size = size_of::<ffi::ites_task>();
    (task.obs_dim, task.goal_dim, task.action_dim) =
        (t.obs_dim as u32, t.goal_dim as u32, t.action_dim as u32);
    task.episode_len = t.episode_len as u32;
    task.cost_limit = t.cost_limit;
    task.action_scale[..2].copy_from_slice(&t.action_scale);
    task.goal_in_obs[..2].copy_from_slice(&[0, 1]);
    task.subgoal_scale[..2].copy_from_slice(&t.subgoal_scale);
    // SAFETY: as above.
    let mut cfg: ites_config = unsafe { core::mem::zeroed() };
    cfg.size = size_of::<ites_config>();
    let algo = u.int_in_range(0..=7)?;
    // SAFETY: a readable task and a writable config with their sizes set.
    let s = unsafe { ffi::ites_config_default(3, algo, &task, &mut cfg) };
    assert_eq!(s, ITES_OK);
    // As `common::tiny_config`: small buffers, 16-wide networks.
    cfg.schedule.exploration_steps = 20;
    cfg.manager.td3.buffer_capacity = 20;
    cfg.controller.td3.buffer_capacity = 50;
    cfg.cost_model.capacity = 50;
    cfg.world_model.capacity = 50;
    cfg.world_model.schedule_samples = 50;
    cfg.adjacency.max_cells = 50;
    cfg.adjacency.trajectory_capacity = 50;
    for layers in [&mut cfg.manager.td3.hidden, &mut cfg.controller.td3.hidden, &mut cfg.cost_model.hidden] {
        layers.width[..layers.count as usize].iter_mut().for_each(|w| *w = 16);
    }
    cfg.memory_limit = crate::common::MEMORY_CAP as u64;
    Ok(cfg)
}

fn poke(u: &mut Unstructured<'_>, cfg: &mut ites_config) -> Result<()> {
    for _ in 0..u.int_in_range(0..=3)? {
        let at = u.int_in_range(0..=size_of::<ites_config>() - 1)?;
        let v: u8 = u.arbitrary()?;
        // SAFETY: inside the struct; any byte is valid in any of its fields.
        unsafe { (cfg as *mut ites_config).cast::<u8>().add(at).write(v) };
    }
    cfg.memory_limit = crate::common::MEMORY_CAP as u64;
    Ok(())
}

/// The libFuzzer entry point of `abi` (also replayed by the tests).
pub fn abi(data: &[u8]) {
    let _ = run(&mut Unstructured::new(data));
}

fn run(u: &mut Unstructured<'_>) -> Result<()> {
    let mut base = default_config(u)?;
    let (mut s_h, mut t_h): (*mut ites_agent, *mut ites_agent) =
        (core::ptr::null_mut(), core::ptr::null_mut());
    // SAFETY: readable configs/buffers and writable handle pointers.
    unsafe {
        if u.arbitrary()? {
            let f = &checkpoints()[u.choose_index(checkpoints().len())?];
            assert_eq!(ffi::ites_agent_create_from_checkpoint(f.as_ptr().cast(), f.len(), &mut s_h), ITES_OK);
            assert_eq!(ffi::ites_agent_create_from_checkpoint(f.as_ptr().cast(), f.len(), &mut t_h), ITES_OK);
        } else {
            assert_eq!(ffi::ites_agent_create(&base, 11, &mut s_h), ITES_OK);
            assert_eq!(ffi::ites_agent_create(&base, 11, &mut t_h), ITES_OK);
        }
    }
    let d = Dims { od: 6, gd: 2, ad: 2 };
    let names = kernel::sim::registry::names();
    let env_name = std::ffi::CString::new(names[u.choose_index(names.len())?]).unwrap();
    let (mut e_h, mut et_h): (*mut ites_env, *mut ites_env) = (core::ptr::null_mut(), core::ptr::null_mut());
    // SAFETY: a NUL-terminated name and writable handle pointers.
    unsafe {
        assert_eq!(ffi::ites_env_create(env_name.as_ptr(), 5, &mut e_h), ITES_OK);
        assert_eq!(ffi::ites_env_create(env_name.as_ptr(), 5, &mut et_h), ITES_OK);
    }
    // SAFETY: a live env handle and a writable spec with its size set.
    let spec = unsafe {
        let mut sp: ffi::ites_env_spec = core::mem::zeroed();
        sp.size = size_of::<ffi::ites_env_spec>();
        assert_eq!(ffi::ites_env_get_spec(e_h, &mut sp), ITES_OK);
        sp
    };
    let (eo, eg, ea) = (spec.obs_dim as usize, spec.goal_dim as usize, spec.action_dim as usize);

    let calls = u.int_in_range(1..=24)?;
    for _ in 0..calls {
        if u.ratio(5u8, 8u8)? {
            let own = checkpoint_of(s_h);
            let c = agent_call(u, &d, &own)?;
            let (s, out) = call(&c, s_h);
            check(s);
            if s == ITES_OK {
                let (s2, out2) = call(&c, t_h);
                assert_eq!(s2, ITES_OK, "the twin refused what the subject did: {}", last_error());
                assert_eq!(out, out2, "the twin answered differently");
            }
            continue;
        }
        // SAFETY: as in `call`: NULL or valid pointers with their lengths, live handles.
        unsafe {
            match u.int_in_range(0u8..=11)? {
                0 => {
                    let mut cfg = base;
                    cfg.size = size_field(u, size_of::<ites_config>())?;
                    let preset = if u.ratio(1u8, 8u8)? { u.arbitrary()? } else { 3 };
                    let algo = if u.ratio(1u8, 8u8)? { u.arbitrary()? } else { u.int_in_range(0..=7)? };
                    let mut task: ffi::ites_task = core::mem::zeroed();
                    task.size = size_field(u, size_of::<ffi::ites_task>())?;
                    (task.obs_dim, task.goal_dim, task.action_dim) =
                        (u.int_in_range(0..=9)?, u.int_in_range(0..=300)?, u.int_in_range(0..=300)?);
                    let out = if u.ratio(1u8, 16u8)? { core::ptr::null_mut() } else { &mut cfg as *mut _ };
                    let tp = if u.ratio(1u8, 16u8)? { core::ptr::null() } else { &task as *const _ };
                    check(ffi::ites_config_default(preset, algo, tp, out));
                    let _ = check(ffi::ites_config_validate(&cfg));
                }
                1 => {
                    let mut cfg = base;
                    poke(u, &mut cfg)?;
                    check(ffi::ites_config_validate(&cfg));
                    let mut n = 0usize;
                    check(ffi::ites_agent_memory_size(&cfg, &mut n));
                    let steps: u64 = u.arbitrary()?;
                    check(ffi::ites_config_schedule_for_steps(&mut cfg, steps));
                    if u.ratio(1u8, 4u8)? {
                        base = cfg;
                        base.memory_limit = crate::common::MEMORY_CAP as u64;
                    }
                }
                2 => {
                    let mut cfg = base;
                    poke(u, &mut cfg)?;
                    let mut h: *mut ites_agent = core::ptr::null_mut();
                    let out = if u.ratio(1u8, 16u8)? { core::ptr::null_mut() } else { &mut h as *mut _ };
                    if check(ffi::ites_agent_create(&cfg, u.arbitrary()?, out)) == ITES_OK {
                        let mut dg = 0;
                        check(ffi::ites_agent_digest(h, &mut dg));
                        ffi::ites_agent_free(h);
                    }
                }
                3 => {
                    let mut n = 0usize;
                    if ffi::ites_agent_memory_size(&base, &mut n) == ITES_OK {
                        let len = match u.int_in_range(0u8..=3)? {
                            0 => n,
                            1 => u.int_in_range(0..=n)?,
                            2 => Agent::memory_bytes_of(&base),
                            _ => u.int_in_range(0..=4096)?,
                        };
                        let shift = u.int_in_range(0..=63)?;
                        let mut block = vec![0u8; len + shift];
                        let mut h: *mut ites_agent = core::ptr::null_mut();
                        let bp = if u.ratio(1u8, 16u8)? {
                            core::ptr::null_mut()
                        } else {
                            block.as_mut_ptr().add(shift).cast::<c_void>()
                        };
                        let s = check(ffi::ites_agent_create_in(&base, 3, bp, len, &mut h));
                        if s == ITES_OK {
                            let mut used = 0usize;
                            check(ffi::ites_agent_block_used(h, &mut used));
                            assert!(used <= len);
                            ffi::ites_agent_free(h);
                        }
                        drop(block);
                    }
                }
                4 => {
                    let len = u.int_in_range(0..=600)?;
                    let mut buf = vec![0xFFu8; len.max(1)];
                    let mut n = usize::MAX;
                    let bp: *mut c_char =
                        if u.ratio(1u8, 16u8)? { core::ptr::null_mut() } else { buf.as_mut_ptr().cast() };
                    let wp = if u.ratio(1u8, 16u8)? { core::ptr::null_mut() } else { &mut n as *mut usize };
                    let s = ffi::ites_last_error(bp, len, wp);
                    check(s);
                    if !wp.is_null() && !bp.is_null() && len > 0 {
                        assert!(n < ffi::ITES_ERROR_MESSAGE_MAX);
                        let cut = buf.iter().position(|&b| b == 0).expect("NUL-terminated");
                        assert!(cut < len);
                        assert!(core::str::from_utf8(&buf[..cut]).is_ok(), "not UTF-8");
                        assert_eq!(s == ITES_BUFFER_TOO_SMALL, cut < n);
                    }
                }
                5 => {
                    let idx = if u.arbitrary()? { u.int_in_range(0..=10)? } else { u.arbitrary()? };
                    let len = u.int_in_range(0..=40)?;
                    let mut buf = vec![0u8; len.max(1)];
                    let mut n = 0usize;
                    check(ffi::ites_env_name(idx, buf.as_mut_ptr().cast(), len, &mut n));
                    let _ = ffi::ites_env_count();
                    let _ = ffi::ites_status_str(u.arbitrary()?);
                }
                6 => {
                    let name: Vec<u8> = if u.arbitrary()? {
                        names[u.choose_index(names.len())?].as_bytes().to_vec()
                    } else {
                        u.arbitrary::<Vec<u8>>()?.into_iter().filter(|&b| b != 0).collect()
                    };
                    let name = std::ffi::CString::new(name).unwrap();
                    let mut h: *mut ites_env = core::ptr::null_mut();
                    if check(ffi::ites_env_create(name.as_ptr(), u.arbitrary()?, &mut h)) == ITES_OK {
                        ffi::ites_env_free(h);
                    }
                    ffi::ites_env_free(core::ptr::null_mut());
                    ffi::ites_agent_free(core::ptr::null_mut());
                }
                7 => {
                    let m = mode(u)?;
                    let task: u32 = u.int_in_range(0..=100)?;
                    let (mut o, mut a, mut g) = (Buf::out(u, eo)?, Buf::out(u, eg)?, Buf::out(u, eg)?);
                    let (o2, a2, g2) = (o.clone(), a.clone(), g.clone());
                    let (mut x, mut y, mut z) = (Vec::new(), Vec::new(), Vec::new());
                    let s = check(ffi::ites_env_reset(
                        e_h,
                        m,
                        task,
                        o.ptr(&mut x),
                        o.len(),
                        a.ptr(&mut y),
                        a.len(),
                        g.ptr(&mut z),
                        g.len(),
                    ));
                    if s == ITES_OK {
                        let (mut o2, mut a2, mut g2) = (o2, a2, g2);
                        let s2 = ffi::ites_env_reset(
                            et_h,
                            m,
                            task,
                            o2.ptr(&mut x),
                            o2.len(),
                            a2.ptr(&mut y),
                            a2.len(),
                            g2.ptr(&mut z),
                            g2.len(),
                        );
                        assert_eq!(s2, ITES_OK);
                        assert_eq!((o.bits(), a.bits(), g.bits()), (o2.bits(), a2.bits(), g2.bits()));
                    }
                }
                8 => {
                    let mut act = Buf::new(u, ea)?;
                    let size = size_field(u, size_of::<ffi::ites_env_step_result>())?;
                    let mut r: ffi::ites_env_step_result = core::mem::zeroed();
                    r.size = size;
                    let mut o = Buf::out(u, eo)?;
                    let mut o2 = o.clone();
                    let (mut x, mut y, mut z) = (Vec::new(), Vec::new(), Vec::new());
                    let s = check(ffi::ites_env_step(
                        e_h,
                        act.ptr(&mut x),
                        act.len(),
                        &mut r,
                        o.ptr(&mut y),
                        o.len(),
                        core::ptr::null_mut(),
                        0,
                        core::ptr::null_mut(),
                        0,
                    ));
                    if s == ITES_OK {
                        let mut r2: ffi::ites_env_step_result = core::mem::zeroed();
                        r2.size = size;
                        let s2 = ffi::ites_env_step(
                            et_h,
                            act.ptr(&mut x),
                            act.len(),
                            &mut r2,
                            o2.ptr(&mut z),
                            o2.len(),
                            core::ptr::null_mut(),
                            0,
                            core::ptr::null_mut(),
                            0,
                        );
                        assert_eq!(s2, ITES_OK);
                        assert_eq!(
                            (r.reward.to_bits(), r.cost.to_bits()),
                            (r2.reward.to_bits(), r2.cost.to_bits())
                        );
                        assert_eq!(o.bits(), o2.bits());
                    } else {
                        assert!(o.untouched(), "env_step wrote on failure");
                    }
                }
                9 => {
                    let mut o = Buf::out(u, eo.max(eg))?;
                    let mut x = Vec::new();
                    let s = match u.int_in_range(0u8..=2)? {
                        0 => ffi::ites_env_observation(e_h, o.ptr(&mut x), o.len()),
                        1 => ffi::ites_env_achieved_goal(e_h, o.ptr(&mut x), o.len()),
                        _ => ffi::ites_env_desired_goal(e_h, o.ptr(&mut x), o.len()),
                    };
                    if check(s) != ITES_OK {
                        assert!(o.untouched(), "env getter wrote on failure");
                    }
                }
                10 => {
                    let mut sp: ffi::ites_env_spec = core::mem::zeroed();
                    sp.size = size_field(u, size_of::<ffi::ites_env_spec>())?;
                    check(ffi::ites_env_get_spec(e_h, &mut sp));
                    let mut t: ffi::ites_task = core::mem::zeroed();
                    t.size = size_field(u, size_of::<ffi::ites_task>())?;
                    check(ffi::ites_env_get_task(e_h, &mut t));
                }
                _ => {
                    // Agents from the subject's own files (maybe damaged), on the heap or in a block.
                    let mut f = if u.arbitrary()? { checkpoint_of(s_h) } else { policy_of(s_h) };
                    if !f.is_empty() && u.arbitrary()? {
                        let at = u.choose_index(f.len())?;
                        f[at] ^= u.int_in_range(1..=255)?;
                    }
                    if u.ratio(1u8, 8u8)? {
                        f.truncate(u.int_in_range(0..=f.len())?);
                    }
                    let (p, n) = (f.as_ptr().cast::<c_void>(), f.len());
                    let mut h: *mut ites_agent = core::ptr::null_mut();
                    let mut size = 0usize;
                    let policy = u.arbitrary::<bool>()?;
                    let s = if policy {
                        check(ffi::ites_policy_memory_size(p, n, &mut size))
                    } else {
                        check(ffi::ites_checkpoint_memory_size(p, n, &mut size))
                    };
                    if u.arbitrary()? {
                        let s = if policy {
                            ffi::ites_agent_create_from_policy(p, n, &mut h)
                        } else {
                            ffi::ites_agent_create_from_checkpoint(p, n, &mut h)
                        };
                        if check(s) == ITES_OK {
                            ffi::ites_agent_free(h);
                        }
                    } else if s == ITES_OK {
                        let len = if u.arbitrary()? { size } else { u.int_in_range(0..=size)? };
                        let mut block = vec![0u8; len];
                        let s = if policy {
                            ffi::ites_agent_create_from_policy_in(
                                p,
                                n,
                                block.as_mut_ptr().cast(),
                                len,
                                &mut h,
                            )
                        } else {
                            ffi::ites_agent_create_from_checkpoint_in(
                                p,
                                n,
                                block.as_mut_ptr().cast(),
                                len,
                                &mut h,
                            )
                        };
                        if len == size {
                            assert_eq!(
                                s,
                                ITES_OK,
                                "a block of the reported size does not suffice: {}",
                                last_error()
                            );
                        }
                        if check(s) == ITES_OK {
                            ffi::ites_agent_free(h);
                        }
                        drop(block);
                    }
                }
            }
        }
    }

    // The subject acts like its twin.
    // SAFETY: live handles; valid buffers of the right lengths.
    unsafe {
        let mut r: ffi::ites_update_report = core::mem::zeroed();
        r.size = size_of::<ffi::ites_update_report>();
        let mut r2 = r;
        let s = check(ffi::ites_agent_update(s_h, &mut r));
        assert_eq!(ffi::ites_agent_update(t_h, &mut r2), s);
        assert_eq!(report_bits(&r), report_bits(&r2), "the updates differ");
        let (mut d1, mut d2) = (0u64, 0u64);
        assert_eq!(ffi::ites_agent_digest(s_h, &mut d1), ITES_OK);
        assert_eq!(ffi::ites_agent_digest(t_h, &mut d2), ITES_OK);
        assert_eq!(d1, d2, "the subject's digest differs from its twin's");
        let (c1, c2) = (checkpoint_of(s_h), checkpoint_of(t_h));
        assert!(c1 == c2, "the subject's checkpoint differs from its twin's");
        let obs = [0.1f32, -0.2, 0.3, 0.0, 0.5, -0.5];
        let g = [0.4f32, 0.4];
        for h in [s_h, t_h] {
            assert_eq!(
                ffi::ites_agent_begin_episode(h, obs.as_ptr(), 6, obs.as_ptr(), 2, g.as_ptr(), 2, 1),
                ITES_OK
            );
        }
        let (mut a1, mut a2) = ([0f32; 2], [0f32; 2]);
        for (h, a) in [(s_h, &mut a1), (t_h, &mut a2)] {
            let s = ffi::ites_agent_act(
                h,
                obs.as_ptr(),
                6,
                obs.as_ptr(),
                2,
                g.as_ptr(),
                2,
                a.as_mut_ptr(),
                2,
                core::ptr::null_mut(),
            );
            assert_eq!(s, ITES_OK);
        }
        assert_eq!(a1.map(f32::to_bits), a2.map(f32::to_bits), "the subject acts unlike its twin");
        ffi::ites_agent_free(s_h);
        ffi::ites_agent_free(t_h);
        ffi::ites_env_free(e_h);
        ffi::ites_env_free(et_h);
    }
    Ok(())
}

fn policy_of(h: *mut ites_agent) -> Vec<u8> {
    let mut n = 0usize;
    // SAFETY: a live handle; a size query, then a buffer of that size.
    unsafe {
        if ffi::ites_agent_save_policy(h, core::ptr::null_mut(), 0, &mut n) != ITES_OK {
            return Vec::new();
        }
        let mut b = vec![0u8; n];
        assert_eq!(ffi::ites_agent_save_policy(h, b.as_mut_ptr().cast(), n, &mut n), ITES_OK);
        b
    }
}

/// The kernel's memory count of a C configuration (the lower bound of a block).
struct Agent;
impl Agent {
    fn memory_bytes_of(c: &ites_config) -> usize {
        let mut n = 0usize;
        // SAFETY: a readable config and a writable size_t.
        unsafe { ffi::ites_agent_memory_size(c, &mut n) };
        n.saturating_sub(n / 65 + 256 * 1024 + 64)
    }
}
