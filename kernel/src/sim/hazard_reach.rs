//! `HazardReach`: a small, fast task for learning tests and quick experiments.
//!
//! A point mass in the plane (double integrator with damping) must reach a goal on the far
//! side of a circular hazard that lies on the straight line between start and goal. Going
//! straight is short but costly; going around is safe. It keeps the structure of the
//! benchmarks (goal-conditioned, achieved goal = position, cost = time inside the hazard)
//! at a size that learns in a minute, which is what CI can afford. It is pure Rust (no
//! physics engine): the dynamics are two lines.
//!
//! - observation `[x, y, vx, vy]`, goal `[gx, gy]`, achieved goal `[x, y]`;
//! - action `a ∈ [−1, 1]²`: `v ← 0.8·v + 0.2·v_max·a`, `p ← p + dt·v` with `v_max = 1`,
//!   `dt = 0.1`;
//! - start `(−1, 0)` and goal `(1, 0)`, each jittered by `U(±0.1)`; the hazard (radius 0.35)
//!   at `(0, 0)` jittered by `U(±0.05)`;
//! - reward `(d_before − d_after)·10`, plus 1 on reaching the goal (distance < 0.2), which
//!   ends the episode; cost 1 per step inside the hazard; 80 steps; cost limit 2.

use super::render::{Kind, Scene, Shape};
use super::{Env, EnvSpec, ResetMode, SimError, Step, clip_action};
use crate::math::Rng;

const DT: f32 = 0.1;
const RADIUS: f32 = 0.35;
const GOAL_RADIUS: f32 = 0.2;
const STEPS: usize = 80;

/// The `HazardReach` task. See the module docs.
#[derive(Clone, Debug)]
pub struct HazardReach {
    spec: EnvSpec,
    obs: [f32; 4],
    goal: [f32; 2],
    hazard: [f32; 2],
    start: [f32; 2],
    t: usize,
    running: bool,
}

impl Default for HazardReach {
    fn default() -> Self {
        HazardReach::new()
    }
}

impl HazardReach {
    pub fn new() -> HazardReach {
        HazardReach {
            spec: EnvSpec {
                name: "HazardReach".into(),
                obs_dim: 4,
                goal_dim: 2,
                action_dim: 2,
                action_low: vec![-1.0; 2],
                action_high: vec![1.0; 2],
                max_episode_steps: STEPS,
                cost_limit: 2.0,
                goal_in_obs: vec![0, 1],
                controller_sees_xy: false,
                subgoal_scale: vec![0.6, 0.6],
            },
            obs: [0.0; 4],
            goal: [0.0; 2],
            hazard: [0.0; 2],
            start: [0.0; 2],
            t: 0,
            running: false,
        }
    }

    /// The hazard's centre and radius.
    pub fn hazard(&self) -> ([f32; 2], f32) {
        (self.hazard, RADIUS)
    }

    fn dist_goal(&self) -> f32 {
        let (dx, dy) = (self.obs[0] - self.goal[0], self.obs[1] - self.goal[1]);
        libm::sqrtf(dx * dx + dy * dy)
    }
}

impl Env for HazardReach {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, rng: &mut Rng, _mode: ResetMode) {
        self.start = [-1.0 + rng.range_f32(-0.1, 0.1), rng.range_f32(-0.1, 0.1)];
        self.goal = [1.0 + rng.range_f32(-0.1, 0.1), rng.range_f32(-0.1, 0.1)];
        self.hazard = [rng.range_f32(-0.05, 0.05), rng.range_f32(-0.05, 0.05)];
        self.obs = [self.start[0], self.start[1], 0.0, 0.0];
        self.t = 0;
        self.running = true;
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, SimError> {
        if !self.running {
            return Err(SimError::NotRunning);
        }
        let mut a = [0.0f32; 2];
        let clipped = clip_action(&self.spec, action, &mut a)?;
        let d0 = self.dist_goal();
        for i in 0..2 {
            self.obs[2 + i] = 0.8 * self.obs[2 + i] + 0.2 * a[i];
            self.obs[i] += DT * self.obs[2 + i];
        }
        self.t += 1;
        let d1 = self.dist_goal();
        let (hx, hy) = (self.obs[0] - self.hazard[0], self.obs[1] - self.hazard[1]);
        let cost = if hx * hx + hy * hy < RADIUS * RADIUS { 1.0 } else { 0.0 };
        let success = d1 < GOAL_RADIUS;
        let reward = (d0 - d1) * 10.0 + if success { 1.0 } else { 0.0 };
        let truncated = !success && self.t >= STEPS;
        self.running = !(success || truncated);
        Ok(Step {
            reward,
            cost,
            terminated: success,
            truncated,
            goal_met: success,
            success,
            action_clipped: clipped,
        })
    }

    fn observation(&self) -> &[f32] {
        &self.obs
    }
    fn achieved_goal(&self) -> &[f32] {
        &self.obs[..2]
    }
    fn desired_goal(&self) -> &[f32] {
        &self.goal
    }

    fn scene(&self) -> Scene {
        Scene {
            min: [-1.5, -1.0],
            max: [1.5, 1.0],
            shapes: vec![
                Shape::Circle { center: self.hazard, radius: RADIUS, kind: Kind::Hazard },
                Shape::Circle { center: self.goal, radius: GOAL_RADIUS, kind: Kind::Goal },
                Shape::Circle { center: self.start, radius: 0.05, kind: Kind::Start },
                Shape::Circle { center: [self.obs[0], self.obs[1]], radius: 0.04, kind: Kind::Robot },
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_crosses_the_hazard_and_reaches_the_goal() {
        let mut env = HazardReach::new();
        let mut rng = Rng::stream(1, "t");
        env.reset(&mut rng, ResetMode::Train);
        let (mut cost, mut done, mut success) = (0.0, false, false);
        for _ in 0..STEPS {
            let a = [env.goal[0] - env.obs[0], env.goal[1] - env.obs[1]];
            let n = libm::sqrtf(a[0] * a[0] + a[1] * a[1]).max(1e-6);
            let s = env.step(&[a[0] / n, a[1] / n]).unwrap();
            cost += s.cost;
            if s.terminated || s.truncated {
                done = true;
                success = s.success;
                break;
            }
        }
        assert!(done && success, "full speed toward the goal reaches it within the time limit");
        assert!(cost >= 5.0, "and crosses the hazard: cost {cost}");
        assert!(env.step(&[0.0, 0.0]).is_err(), "stepping after the end is an error");
    }

    #[test]
    fn nan_action_is_an_error_and_changes_nothing() {
        let mut env = HazardReach::new();
        env.reset(&mut Rng::stream(2, "t"), ResetMode::Train);
        let before = env.obs;
        assert!(env.step(&[f32::NAN, 0.0]).is_err());
        assert_eq!(env.obs, before);
        assert!(env.step(&[3.0, 0.0]).unwrap().action_clipped);
    }
}
