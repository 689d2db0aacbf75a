//! The controller's view of a state.

use super::config::Task;

/// How the controller sees a state: the robot's xy (the observation's first two values)
/// zeroed unless the task lets the controller see them, so that the low-level policy acts on
/// relative quantities only. Used wherever the controller's networks read a state: acting,
/// training and imagination.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ControllerView {
    hide_xy: bool,
}

impl ControllerView {
    /// The view of `task`.
    pub fn of(task: &Task) -> ControllerView {
        ControllerView::new(task.controller_sees_xy)
    }

    /// The view of a task whose controller sees the robot's xy or not.
    pub fn new(controller_sees_xy: bool) -> ControllerView {
        ControllerView { hide_xy: !controller_sees_xy }
    }

    /// Writes the controller's view of the state `s` into `dst` (`dst.len() == s.len()`).
    #[inline]
    pub fn write(self, s: &[f32], dst: &mut [f32]) {
        dst.copy_from_slice(s);
        if self.hide_xy {
            dst[0] = 0.0;
            dst[1] = 0.0;
        }
    }

    /// Whether the controller sees the observation's value `i` (a gradient with respect to
    /// the view flows back into the state only there).
    #[inline]
    pub fn sees(self, i: usize) -> bool {
        !(self.hide_xy && i < 2)
    }
}
