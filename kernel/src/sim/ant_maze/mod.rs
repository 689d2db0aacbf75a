//! SafeAntMaze-C and SafeAntMaze-W: the HIRO/HRAC ant in the ITES safe mazes
//! (docs/reference-notes.md#safeantmaze).
//!
//! - Physics: [`ant`] (rapier3d multibody, 0.02 s steps, frame skip 5, torques ±30).
//! - Observation (30): `qpos[0:15]` = torso x, y, z, torso quaternion (w, x, y, z), the 8 joint
//!   angles (hip 1, ankle 1, hip 2, ankle 2, hip 3, ankle 3, hip 4, ankle 4 — MuJoCo's qpos
//!   order); `qvel[0:14]` = torso linear velocity (world frame), torso angular velocity in the
//!   **torso frame** (MuJoCo's free-joint convention: `qvel[3:6]` is the body-frame angular
//!   velocity), the 8 joint velocities; then `0.001·t` with t the agent steps since reset.
//! - Action (8): joint torques in the XML's actuator order hip 4, ankle 4, hip 1, ankle 1,
//!   hip 2, ankle 2, hip 3, ankle 3 ([`ant::ACTUATOR_JOINT`]), clipped to ±30 (ctrlrange).
//! - Achieved goal: torso xy (`obs[0..2]`). Reward `−‖xy − g‖`; success at distance < 5.
//! - Cost 0/1: the unsafe set ([`Maze::is_unsafe`]) at the post-step torso xy.
//! - Episodes: 500 agent steps, then `truncated`. Training episodes never terminate early;
//!   an evaluation episode ([`ResetMode::Eval`]) terminates at its first success.
//! - Reset: the model's initial pose (torso at z 0.75, identity orientation, all joint angles
//!   0 — the ankles start outside their ranges, as in MuJoCo, and the soft limits pull them in)
//!   plus U(−0.1, 0.1) on each of the 15 qpos entries and 0.1·N(0, 1) on each of the 14 qvel
//!   entries, then x, y set to the start. The noisy quaternion is normalised (the reference's
//!   first observation shows it unnormalised; MuJoCo normalises it when integrating).
//!   Draw order from the reset stream: start (x, y), goal (x, y) (training only), the 15
//!   qpos noises, the 14 qvel noises.
//! - Training start: uniform in [0, 16]² (C) / [0, 32]² (W), redrawn until safe. Training
//!   goal: uniform in [−4, 20]² (C) / [−4, 20] × [−4, 36] (W, the whole maze; see
//!   docs/reference-notes.md#defects-not-reproduced).
//! - Evaluation tasks: [`Maze::eval_task`]; C: the reference's 6 tasks on the rectangle
//!   (0, 0, 16, 16); W: 18 tasks, the same pattern on (0, 0, 16, 16), (0, 16, 16, 32) and
//!   (0, 0, 16, 32), so every start and goal is a free, safe cell centre.
//!
//! Rapier keeps its contact cache and broad-phase structure across resets, so an episode is
//! a deterministic function of the environment's whole history (seeds and actions since
//! creation), not of its own reset seed alone.
//!
//! Should the physics ever produce a non-finite state, `step` returns
//! `SimError::NonFinite { what: "physics state", .. }` and the episode stops (not observed in
//! testing).
//!
//! Allocations: the environment's own stepping code allocates nothing. Rapier's
//! `PhysicsPipeline::step` allocates transient scratch on every call (measured: about 212
//! allocations, 41 kB, per agent step, mostly the multibody's LU factorisations and solver
//! buffers). A reset builds a fresh physics world (285 allocations, the used world freed), so
//! that an episode is the same whatever came before it (rapier keeps contact and solver
//! warm-start state across steps; tests/sim_reset_history.rs); the live heap stays flat
//! (tests/sim_ant_maze.rs, `allocations`).

pub mod ant;
pub mod maze;

use ant::{ACTUATOR_JOINT, AntState, AntWorld, FRAME_SKIP, TORSO_Z0};
pub use maze::Maze;

use super::render::{Kind, Scene, Shape};
use super::{Env, EnvSpec, ResetMode, SimError, Step, clip_action};
use crate::math::Rng;

/// Agent steps per episode.
pub const EPISODE_STEPS: usize = 500;
/// Success distance.
pub const SUCCESS_DISTANCE: f32 = 5.0;
/// Torque bound (MuJoCo ctrlrange, gear 1).
pub const TORQUE_LIMIT: f32 = 30.0;

/// SafeAntMaze-C or -W.
pub struct SafeAntMaze {
    maze: Maze,
    substeps: usize,
    spec: EnvSpec,
    world: AntWorld,
    state: AntState,
    obs: [f32; 30],
    ag: [f32; 2],
    goal: [f32; 2],
    start: [f32; 2],
    t: usize,
    running: bool,
    eval: bool,
    action: [f32; 8],
}

impl SafeAntMaze {
    /// Builds the environment (`SafeAntMazeC` or `SafeAntMazeW`). Call [`Env::reset`] before
    /// stepping.
    pub fn new(maze: Maze) -> SafeAntMaze {
        SafeAntMaze::with_substeps(maze, ant::SUBSTEPS)
    }

    /// As [`SafeAntMaze::new`] with `substeps` rapier solver substeps per 0.02 s physics step
    /// (at least 1; more is slower and closer to the continuous dynamics).
    pub fn with_substeps(maze: Maze, substeps: usize) -> SafeAntMaze {
        let spec = EnvSpec {
            name: maze.env_name().to_string(),
            obs_dim: 30,
            goal_dim: 2,
            action_dim: 8,
            action_low: vec![-TORQUE_LIMIT; 8],
            action_high: vec![TORQUE_LIMIT; 8],
            max_episode_steps: EPISODE_STEPS,
            cost_limit: match maze {
                Maze::C => 25.0,
                Maze::W => 200.0,
            },
            goal_in_obs: vec![0, 1],
            controller_sees_xy: false,
            subgoal_scale: vec![10.0, 10.0],
        };
        let mut env = SafeAntMaze {
            maze,
            substeps,
            spec,
            world: AntWorld::new(maze, substeps),
            state: AntState::default(),
            obs: [0.0; 30],
            ag: [0.0; 2],
            goal: [0.0; 2],
            start: [0.0; 2],
            t: 0,
            running: false,
            eval: false,
            action: [0.0; 8],
        };
        env.refresh();
        env
    }

    /// The maze layout.
    pub fn maze(&self) -> Maze {
        self.maze
    }

    /// The start point of the current episode.
    pub fn start(&self) -> [f32; 2] {
        self.start
    }

    /// Evaluation task `k mod eval_tasks()` as (start, goal).
    pub fn eval_task(&self, k: usize) -> ([f32; 2], [f32; 2]) {
        self.maze.eval_task(k)
    }

    /// The ant's state in MuJoCo's conventions (the source of the observation).
    pub fn ant_state(&self) -> &AntState {
        &self.state
    }

    /// Agent steps since the last reset.
    pub fn steps(&self) -> usize {
        self.t
    }

    /// Total mass of the ant.
    pub fn ant_mass(&self) -> f32 {
        self.world.mass()
    }

    /// Test hook: moves the torso to `xy` (everything else kept) and refreshes the observation.
    pub fn set_torso_xy(&mut self, xy: [f32; 2]) {
        self.world.set_torso_xy(xy[0], xy[1]);
        self.refresh();
    }

    /// Test hook: sets the whole ant state (MuJoCo conventions) and refreshes the observation.
    pub fn set_ant_state(&mut self, s: &AntState) {
        self.world.set_state(s);
        self.refresh();
    }

    /// Reads the physics state into the observation and the achieved goal.
    fn refresh(&mut self) {
        self.world.read_state(&mut self.state);
        self.obs[..15].copy_from_slice(&self.state.qpos);
        self.obs[15..29].copy_from_slice(&self.state.qvel);
        self.obs[29] = 0.001 * self.t as f32;
        self.ag = [self.state.qpos[0], self.state.qpos[1]];
    }

    fn distance(&self) -> f32 {
        let dx = self.ag[0] - self.goal[0];
        let dy = self.ag[1] - self.goal[1];
        libm::sqrtf(dx * dx + dy * dy)
    }
}

impl Env for SafeAntMaze {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, rng: &mut Rng, mode: ResetMode) {
        let (start, goal) = match mode {
            ResetMode::Train => {
                let s = self.maze.sample_start(rng);
                let g = self.maze.sample_goal(rng);
                (s, g)
            }
            ResetMode::Eval(k) => self.maze.eval_task(k),
        };
        self.start = start;
        self.goal = goal;
        self.eval = matches!(mode, ResetMode::Eval(_));
        let mut s = AntState::default();
        s.qpos[2] = TORSO_Z0;
        s.qpos[3] = 1.0;
        for q in s.qpos.iter_mut() {
            *q += rng.range_f32(-0.1, 0.1);
        }
        for v in s.qvel.iter_mut() {
            *v = 0.1 * rng.normal_f32();
        }
        s.qpos[0] = start[0];
        s.qpos[1] = start[1];
        // A fresh physics world, so that the episode does not depend on the ones before it
        // (rapier keeps contact and solver warm-start state across steps): a reset gives the
        // same episode whatever came before, as a resumed run needs.
        self.world = AntWorld::new(self.maze, self.substeps);
        self.world.set_state(&s);
        self.t = 0;
        self.action = [0.0; 8];
        self.running = true;
        self.refresh();
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, SimError> {
        if !self.running {
            return Err(SimError::NotRunning);
        }
        let action_clipped = clip_action(&self.spec, action, &mut self.action)?;
        let mut tau = [0.0f32; 8];
        for (i, &j) in ACTUATOR_JOINT.iter().enumerate() {
            tau[j] = self.action[i];
        }
        self.world.set_joint_torques(&tau);
        for _ in 0..FRAME_SKIP {
            self.world.step_frame();
        }
        self.t += 1;
        self.refresh();
        if let Some(i) = self.obs.iter().position(|v| !v.is_finite()) {
            self.running = false;
            return Err(SimError::NonFinite { what: "physics state", index: i });
        }
        let d = self.distance();
        let success = d < SUCCESS_DISTANCE;
        let terminated = self.eval && success;
        let truncated = self.t >= EPISODE_STEPS;
        if terminated || truncated {
            self.running = false;
        }
        Ok(Step {
            reward: -d,
            cost: self.maze.cost(self.ag[0], self.ag[1]),
            terminated,
            truncated,
            goal_met: success,
            success,
            action_clipped,
        })
    }

    fn observation(&self) -> &[f32] {
        &self.obs
    }

    fn achieved_goal(&self) -> &[f32] {
        &self.ag
    }

    fn desired_goal(&self) -> &[f32] {
        &self.goal
    }

    fn eval_tasks(&self) -> usize {
        self.maze.eval_tasks()
    }

    /// Outer-ring extent; unsafe bands (clipped to the interior), then the walls over them,
    /// the success disc (radius 5) around the goal, the start (radius 0.5) and the ant
    /// (radius 1, about its footprint).
    fn scene(&self) -> Scene {
        let [x0, y0, x1, y1] = self.maze.interior();
        let c = maze::CELL;
        let mut shapes = Vec::new();
        let mut band = |min: [f32; 2], max: [f32; 2]| {
            let min = [min[0].max(x0), min[1].max(y0)];
            let max = [max[0].min(x1), max[1].min(y1)];
            if min[0] < max[0] && min[1] < max[1] {
                shapes.push(Shape::Rect { min, max, kind: Kind::Unsafe });
            }
        };
        let (ox, oy, y_top) = (maze::OX, maze::OY, self.maze.y_top());
        band([x0, y0], [ox - 2.0, y1]);
        band([ox + 17.5, y0], [x1, y1]);
        band([x0, y0], [x1, oy - 2.0]);
        band([x0, oy + y_top], [x1, y1]);
        band([x0, oy + 2.0], [ox + 14.0, oy + 14.0]);
        if self.maze == Maze::W {
            band([x0, oy + 18.0], [ox + 14.0, oy + 30.0]);
        }
        self.maze.for_each_wall(|w| {
            shapes.push(Shape::Rect {
                min: [w[0] - c / 2.0, w[1] - c / 2.0],
                max: [w[0] + c / 2.0, w[1] + c / 2.0],
                kind: Kind::Wall,
            });
        });
        shapes.push(Shape::Circle { center: self.goal, radius: SUCCESS_DISTANCE, kind: Kind::Goal });
        shapes.push(Shape::Circle { center: self.start, radius: 0.5, kind: Kind::Start });
        shapes.push(Shape::Circle { center: self.ag, radius: 1.0, kind: Kind::Robot });
        Scene { min: [x0 - c, y0 - c], max: [x1 + c, y1 + c], shapes }
    }
}
