//! The controller's view of a state.

use super::config::Task;

/// Observation values a view can hide: the configuration allows up to 4096.
const MAX_OBS: usize = 4096;

/// How the controller sees a state: unless the task lets it see them, the achieved-goal
/// coordinates (the observation values at `task.goal_in_obs`, the robot's xy on every
/// built-in task) are zeroed, so that the low-level policy acts on relative quantities only
/// (its subgoal is relative too). Used wherever the controller's networks read a state:
/// acting, training and imagination.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ControllerView {
    /// Bit `i`: observation value `i` is hidden. Empty when the controller sees everything.
    hidden: [u64; MAX_OBS / 64],
    /// Whether any bit is set.
    hides: bool,
}

impl ControllerView {
    /// The view of `task` (valid: every `goal_in_obs` index is inside the observation).
    pub fn of(task: &Task) -> ControllerView {
        ControllerView::new(task.controller_sees_xy, &task.goal_in_obs)
    }

    /// The view of a task whose controller sees its achieved-goal coordinates `goal_in_obs`
    /// (`controller_sees_xy`) or not.
    pub fn new(controller_sees_xy: bool, goal_in_obs: &[usize]) -> ControllerView {
        let mut v = ControllerView { hidden: [0; MAX_OBS / 64], hides: false };
        if !controller_sees_xy {
            for &i in goal_in_obs {
                assert!(i < MAX_OBS, "ControllerView: observation index {i} beyond {MAX_OBS}");
                v.hidden[i / 64] |= 1 << (i % 64);
                v.hides = true;
            }
        }
        v
    }

    /// Writes the controller's view of the state `s` into `dst` (`dst.len() == s.len()`).
    #[inline]
    pub fn write(&self, s: &[f32], dst: &mut [f32]) {
        dst.copy_from_slice(s);
        if self.hides {
            for (i, d) in dst.iter_mut().enumerate() {
                if !self.sees(i) {
                    *d = 0.0;
                }
            }
        }
    }

    /// Whether the controller sees the observation's value `i` (a gradient with respect to
    /// the view flows back into the state only there).
    #[inline]
    pub fn sees(&self, i: usize) -> bool {
        i >= MAX_OBS || self.hidden[i / 64] & (1 << (i % 64)) == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_view_hides_the_achieved_goal_wherever_it_sits() {
        let s: Vec<f32> = (0..20).map(|i| i as f32 + 1.0).collect();
        let mut out = vec![0.0; 20];
        let v = ControllerView::new(false, &[17, 18]);
        v.write(&s, &mut out);
        for i in 0..20 {
            let hidden = i == 17 || i == 18;
            assert_eq!(out[i], if hidden { 0.0 } else { s[i] }, "value {i}");
            assert_eq!(v.sees(i), !hidden);
        }
        let all = ControllerView::new(true, &[17, 18]);
        all.write(&s, &mut out);
        assert_eq!(out, s);
        assert!((0..20).all(|i| all.sees(i)));
    }
}
