//! `safety`: `Agent::safety` and `ites_agent_safety` on arbitrary observations and subgoals.
//!
//! Three agents are made from one checkpoint of the bank (tiny preset, six variant × seed ×
//! training length combinations): two kernel twins and one C handle. Optionally all three
//! first act for a few evaluation steps from input-derived (valid) states. Then a sequence of
//! queries, each with any length and any bits (NaN, ±∞, subnormals, ±0, huge), goes to all
//! three. Properties, per query:
//! - no panic;
//! - a wrong length gives `WrongLength`, a non-finite value `NonFinite`, a finite value past
//!   `input_limit` `OutOfRange` (checked in that order, the observation first): never a verdict;
//! - otherwise a verdict in [0, 1] (or `NonFinite` for a verdict that is not finite);
//! - the digest is unchanged by the queries (compared before the first and after the last);
//! - the twin answers with the same bits (a query draws from the private `controller.safety`
//!   stream for its imagined rollout once the world model is trained, so the same query
//!   twice to one agent need not give the same bits; two twins given the same sequence must);
//! - the C handle answers with the same status and bits (NULL pointers: `ITES_NULL_ARGUMENT`,
//!   and the handle is unchanged).
//!
//! At the end both twins' checkpoints are byte for byte equal, and equal to the C handle's.

use arbitrary::{Result, Unstructured};
use ffi::ites_status::{self, *};
use kernel::ites::{Agent, Error, Mode, Transition};

use crate::common::{bits, checkpoints, floats, plains};

/// What `check_bounded` must answer for `v` against `want` values and `limit`.
fn expected(v: &[f32], want: usize, limit: f32) -> Option<&'static str> {
    if v.len() != want {
        Some("WrongLength")
    } else if v.iter().any(|x| !x.is_finite()) {
        Some("NonFinite")
    } else if v.iter().any(|x| x.abs() > limit) {
        Some("OutOfRange")
    } else {
        None
    }
}

fn kind(e: &Error) -> &'static str {
    match e {
        Error::WrongLength { .. } => "WrongLength",
        Error::NonFinite { .. } => "NonFinite",
        Error::OutOfRange { .. } => "OutOfRange",
        _ => "other",
    }
}

fn status_of(r: &core::result::Result<f32, Error>) -> ites_status {
    match r {
        Ok(_) => ITES_OK,
        Err(Error::WrongLength { .. }) => ITES_WRONG_LENGTH,
        Err(Error::NonFinite { .. }) => ITES_NON_FINITE,
        Err(Error::OutOfRange { .. }) => ITES_OUT_OF_RANGE,
        Err(Error::State(_)) => ITES_BAD_STATE,
        Err(e) => panic!("safety: unexpected error {e:?}"),
    }
}

/// The libFuzzer entry point of `safety` (also replayed by the tests).
pub fn safety(data: &[u8]) {
    let _ = run(&mut Unstructured::new(data));
}

fn run(u: &mut Unstructured<'_>) -> Result<()> {
    let bank = checkpoints();
    let file = &bank[u.choose_index(bank.len())?];
    let mut a = Agent::from_checkpoint(file).expect("from_checkpoint");
    let mut b = Agent::from_checkpoint(file).expect("from_checkpoint");
    let mut c: *mut ffi::ites_agent = core::ptr::null_mut();
    // SAFETY: a readable buffer and a writable out-pointer.
    let s = unsafe { ffi::ites_agent_create_from_checkpoint(file.as_ptr().cast(), file.len(), &mut c) };
    assert_eq!(s, ITES_OK);
    let cfg = a.config().clone();
    let (od, gd, ad, lim) = (cfg.task.obs_dim, cfg.task.goal_dim, cfg.task.action_dim, cfg.input_limit);
    let has_cost_model = cfg.switches().cost_model;

    // A few evaluation steps from valid input-derived states (they move the subgoal and
    // the safety stream's position identically in all three).
    if u.ratio(1u8, 3u8)? {
        let obs = plains(u, od)?;
        let ag: Vec<f32> = cfg.task.goal_in_obs.iter().map(|&i| obs[i]).collect();
        let g = plains(u, gd)?;
        a.begin_episode(&obs, &ag, &g, Mode::Eval).expect("begin_episode");
        b.begin_episode(&obs, &ag, &g, Mode::Eval).expect("begin_episode");
        // SAFETY: valid buffers of the right lengths.
        let s =
            unsafe { ffi::ites_agent_begin_episode(c, obs.as_ptr(), od, ag.as_ptr(), gd, g.as_ptr(), gd, 1) };
        assert_eq!(s, ITES_OK);
        for _ in 0..u.int_in_range(0..=3)? {
            let (mut x, mut y, mut z) = (vec![0.0; ad], vec![0.0; ad], vec![0.0; ad]);
            a.act(&obs, &ag, &g, &mut x).expect("act");
            b.act(&obs, &ag, &g, &mut y).expect("act");
            // SAFETY: valid buffers of the right lengths; `info` may be NULL.
            let s = unsafe {
                ffi::ites_agent_act(
                    c,
                    obs.as_ptr(),
                    od,
                    ag.as_ptr(),
                    gd,
                    g.as_ptr(),
                    gd,
                    z.as_mut_ptr(),
                    ad,
                    core::ptr::null_mut(),
                )
            };
            assert_eq!(s, ITES_OK);
            assert_eq!(bits(&x), bits(&y));
            assert_eq!(bits(&x), bits(&z));
            // One act per step: the agent refuses a second act before the step (the
            // transition stays in the same state, the episode goes on).
            let tr =
                Transition { reward: 0.0, cost: 0.0, next_obs: &obs, next_achieved_goal: &ag, done: false };
            a.step(&tr).expect("step");
            b.step(&tr).expect("step");
            let t = ffi::ites_transition {
                size: core::mem::size_of::<ffi::ites_transition>(),
                reward: 0.0,
                cost: 0.0,
                next_obs: obs.as_ptr(),
                next_obs_len: od,
                next_achieved_goal: ag.as_ptr(),
                next_achieved_goal_len: gd,
                done: 0,
            };
            // SAFETY: a live handle and a valid transition.
            assert_eq!(unsafe { ffi::ites_agent_step(c, &t) }, ITES_OK);
        }
    }

    // (The digest hashes every weight byte by byte, slow under the sanitizer: it is taken
    // before the first query and after the last.)
    let digest = a.digest();
    let mut d0 = 0u64;
    // SAFETY: a live handle and a writable u64.
    assert_eq!(unsafe { ffi::ites_agent_digest(c, &mut d0) }, ITES_OK);
    assert_eq!(d0, digest, "the C handle's digest differs from the twins'");
    let queries = u.int_in_range(1..=6)?;
    for _ in 0..queries {
        let obs = floats(u, od)?;
        let sg = floats(u, gd)?;
        let ra = a.safety(&obs, &sg);
        let rb = b.safety(&obs, &sg);
        match (&ra, &rb) {
            (Ok(x), Ok(y)) => assert_eq!(x.to_bits(), y.to_bits(), "twins disagree"),
            (Err(x), Err(y)) => assert_eq!(x, y, "twins disagree"),
            _ => panic!("twins disagree: {ra:?} vs {rb:?}"),
        }
        let want = expected(&obs, od, lim).or_else(|| expected(&sg, gd, lim));
        match (&ra, want) {
            (Err(e), Some(k)) => assert_eq!(kind(e), k, "{e:?}"),
            (Ok(p), Some(k)) => panic!("a verdict {p} for an input that must give {k}"),
            (Ok(p), None) => {
                assert!(has_cost_model);
                assert!((0.0..=1.0).contains(p), "verdict {p} outside [0, 1]");
            }
            (Err(Error::NonFinite { what: "safety", .. }), None) => {}
            (Err(Error::State(_)), None) => assert!(!has_cost_model),
            (Err(e), None) => panic!("an error {e:?} for a valid input"),
        }

        // The same query through the C ABI, sometimes with NULL pointers.
        let null_obs = u.ratio(1u8, 16u8)?;
        let null_sg = u.ratio(1u8, 16u8)?;
        let null_out = u.ratio(1u8, 16u8)?;
        let mut p = f32::from_bits(0x7FC0_1234);
        // SAFETY: NULL or valid buffers of the lengths passed; NULL or a writable float.
        let s = unsafe {
            ffi::ites_agent_safety(
                c,
                if null_obs { core::ptr::null() } else { obs.as_ptr() },
                obs.len(),
                if null_sg { core::ptr::null() } else { sg.as_ptr() },
                sg.len(),
                if null_out { core::ptr::null_mut() } else { &mut p },
            )
        };
        if null_obs || null_sg || null_out {
            assert_eq!(s, ITES_NULL_ARGUMENT);
            assert_eq!(p.to_bits(), 0x7FC0_1234, "written on failure");
            // The kernel agents answered; bring the C handle to the same point.
            // SAFETY: valid buffers and out-pointer.
            let s2 =
                unsafe { ffi::ites_agent_safety(c, obs.as_ptr(), obs.len(), sg.as_ptr(), sg.len(), &mut p) };
            assert_eq!(s2, status_of(&ra));
        } else {
            assert_eq!(s, status_of(&ra));
        }
        match &ra {
            Ok(x) => assert_eq!(p.to_bits(), x.to_bits(), "C and Rust disagree"),
            Err(_) => assert_eq!(p.to_bits(), 0x7FC0_1234, "written on failure"),
        }
    }

    assert_eq!(a.digest(), digest, "safety changed the digest");
    let mut d1 = 0u64;
    // SAFETY: a live handle and a writable u64.
    assert_eq!(unsafe { ffi::ites_agent_digest(c, &mut d1) }, ITES_OK);
    assert_eq!(d1, digest, "ites_agent_safety changed the digest");
    let ca = a.save_checkpoint(&[]).expect("save_checkpoint");
    let cb = b.save_checkpoint(&[]).expect("save_checkpoint");
    assert!(ca == cb, "the twins' checkpoints differ");
    let mut n = 0usize;
    // SAFETY: a size query (len 0, buf NULL), then a buffer of that size.
    unsafe {
        assert_eq!(ffi::ites_agent_save_checkpoint(c, core::ptr::null_mut(), 0, &mut n), ITES_OK);
        let mut cc = vec![0u8; n];
        assert_eq!(ffi::ites_agent_save_checkpoint(c, cc.as_mut_ptr().cast(), n, &mut n), ITES_OK);
        assert!(cc == ca, "the C handle's checkpoint differs from the twins'");
        ffi::ites_agent_free(c);
    }
    Ok(())
}
