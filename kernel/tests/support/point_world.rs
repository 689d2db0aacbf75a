//! The synthetic task of the agent tests: a 2-D point with velocity and a disc hazard.
//!
//! Include it in a test binary with `#[path = "support/point_world.rs"] mod point_world;`.
#![allow(dead_code)]

use ites::ites::Task;
use ites::math::Rng;

/// A 2-D point with velocity: s = [x, y, vx, vy], a ∈ [−1, 1]², a disc hazard.
#[derive(Clone)]
pub struct PointWorld {
    pub s: [f32; 4],
    pub g: [f32; 2],
    pub t: usize,
    pub len: usize,
}

impl PointWorld {
    /// A world of episodes of `len` steps (reset it before the first).
    pub fn new(len: usize) -> PointWorld {
        PointWorld { s: [0.0; 4], g: [0.0; 2], t: 0, len }
    }

    pub fn task(len: usize) -> Task {
        Task {
            obs_dim: 4,
            goal_dim: 2,
            action_dim: 2,
            action_scale: vec![1.0, 1.0],
            goal_in_obs: vec![0, 1],
            controller_sees_xy: false,
            subgoal_scale: vec![1.0, 1.0],
            episode_len: len,
            cost_limit: 3.0,
        }
    }
    pub fn reset(&mut self, rng: &mut Rng) {
        self.s = [rng.range_f32(-1.0, -0.5), rng.range_f32(-0.3, 0.3), 0.0, 0.0];
        self.g = [rng.range_f32(0.8, 1.2), rng.range_f32(-0.3, 0.3)];
        self.t = 0;
    }
    pub fn step(&mut self, a: &[f32]) -> (f32, f32, bool) {
        let d = |s: &[f32; 4], g: &[f32; 2]| ((s[0] - g[0]).powi(2) + (s[1] - g[1]).powi(2)).sqrt();
        let d0 = d(&self.s, &self.g);
        self.s[2] = 0.8 * self.s[2] + 0.2 * a[0];
        self.s[3] = 0.8 * self.s[3] + 0.2 * a[1];
        self.s[0] += 0.2 * self.s[2];
        self.s[1] += 0.2 * self.s[3];
        self.t += 1;
        let hx = self.s[0] - 0.1;
        let cost = if hx * hx + self.s[1] * self.s[1] < 0.3 * 0.3 { 1.0 } else { 0.0 };
        (d0 - d(&self.s, &self.g), cost, self.t >= self.len)
    }
}
