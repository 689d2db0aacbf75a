//! `env_step`: arbitrary actions (any bits, any length) into every built-in environment.
//!
//! Two instances of one environment (chosen by the input) are reset with the same stream;
//! then a sequence of actions goes to the first. Properties:
//! - no panic;
//! - an action of the wrong length gives `WrongLength`, one with a NaN or ∞ gives `NonFinite`,
//!   and a step before the first reset or after the episode ended gives `NotRunning`;
//! - after a refused action the environment is identical to its twin: a valid action is then
//!   given to both (the input's own when it was valid, else a neutral one) and their
//!   outcomes, observations, achieved and desired goals are compared bit for bit;
//! - finite actions of any size are clipped into the bounds (`action_clipped` says so).

use arbitrary::{Result, Unstructured};
use kernel::math::Rng;
use kernel::sim::{Env, ResetMode, SimError, Step, registry};

use crate::common::{bits, floats};

fn same(a: &dyn Env, b: &dyn Env) {
    assert_eq!(bits(a.observation()), bits(b.observation()), "observations differ");
    assert_eq!(bits(a.achieved_goal()), bits(b.achieved_goal()), "achieved goals differ");
    assert_eq!(bits(a.desired_goal()), bits(b.desired_goal()), "desired goals differ");
}

fn step_bits(s: &Step) -> (u32, u32, [bool; 5]) {
    (
        s.reward.to_bits(),
        s.cost.to_bits(),
        [s.terminated, s.truncated, s.goal_met, s.success, s.action_clipped],
    )
}

/// The libFuzzer entry point of `env_step` (also replayed by the tests).
pub fn env_step(data: &[u8]) {
    let _ = run(&mut Unstructured::new(data));
}

fn run(u: &mut Unstructured<'_>) -> Result<()> {
    let names = registry::names();
    let name = names[u.choose_index(names.len())?];
    let mut a = registry::make(name).expect("a registered environment");
    let mut b = registry::make(name).expect("a registered environment");
    let spec = a.spec().clone();
    let mut running = false;
    if u.ratio(7u8, 8u8)? {
        let seed: u64 = u.arbitrary()?;
        let mode = if u.arbitrary()? { ResetMode::Train } else { ResetMode::Eval(u.int_in_range(0..=40)?) };
        a.reset(&mut Rng::stream(seed, "fuzz.reset"), mode);
        b.reset(&mut Rng::stream(seed, "fuzz.reset"), mode);
        running = true;
        same(a.as_ref(), b.as_ref());
    }
    for _ in 0..u.int_in_range(1..=6)? {
        let action = floats(u, spec.action_dim)?;
        let valid = action.len() == spec.action_dim && action.iter().all(|x| x.is_finite());
        let ra = a.step(&action);
        match &ra {
            Err(SimError::WrongLength { expected, got, .. }) => {
                assert_eq!((*expected, *got), (spec.action_dim, action.len()));
            }
            Err(SimError::NonFinite { index, .. }) => {
                assert_eq!(action.len(), spec.action_dim);
                assert!(!action[*index].is_finite());
            }
            Err(SimError::NotRunning) => assert!(!running, "{name}: NotRunning in a running episode"),
            Err(e) => panic!("{name}: unexpected error {e:?}"),
            Ok(s) => {
                assert!(valid && running, "{name}: a step from {action:?} (running: {running})");
                let clipped = action
                    .iter()
                    .enumerate()
                    .any(|(i, &x)| x < spec.action_low[i] || x > spec.action_high[i]);
                assert_eq!(s.action_clipped, clipped, "{name}: action_clipped");
            }
        }
        // The twin gets the valid action, or a neutral one when the first refused it (and then
        // so does the first).
        let neutral: Vec<f32> =
            (0..spec.action_dim).map(|i| 0.5 * (spec.action_low[i] + spec.action_high[i])).collect();
        let rb = if valid { b.step(&action) } else { b.step(&neutral) };
        let ra = if valid { ra } else { a.step(&neutral) };
        match (&ra, &rb) {
            (Ok(x), Ok(y)) => {
                assert_eq!(step_bits(x), step_bits(y), "{name}: twins step differently");
                running = !(x.terminated || x.truncated);
            }
            (Err(x), Err(y)) => assert_eq!(x, y),
            _ => panic!("{name}: twins step differently: {ra:?} vs {rb:?}"),
        }
        same(a.as_ref(), b.as_ref());
        assert!(a.observation().iter().all(|x| x.is_finite()), "{name}: a non-finite observation");
    }
    Ok(())
}
