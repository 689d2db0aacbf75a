//! SafeAntMaze-C / -W: physics sanity, walls, cost rules, task lists, determinism, bad input
//! and allocations.

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

#[path = "support/rollout.rs"]
mod rollout;

use ites::math::Rng;
use ites::sim::ant_maze::ant::{AntState, AntWorld, SUBSTEPS};
use ites::sim::ant_maze::{Maze, SafeAntMaze};
use ites::sim::render::{Kind, Shape};
use ites::sim::{Env, ResetMode, SimError};
use rollout::{Resets, random_rollout_digest};

/// z component of the torso's up axis, from the quaternion (w, x, y, z) at obs[3..7].
fn up_z(o: &[f32]) -> f32 {
    let n = o[3] * o[3] + o[4] * o[4] + o[5] * o[5] + o[6] * o[6];
    1.0 - 2.0 * (o[4] * o[4] + o[5] * o[5]) / n
}

fn random_action(rng: &mut Rng, a: &mut [f32; 8]) {
    for v in a.iter_mut() {
        *v = rng.range_f32(-30.0, 30.0);
    }
}

/// The digest of `steps` seeded random-action steps (see [`random_rollout_digest`]).
fn trajectory_hash(maze: Maze, seed: u64, steps: usize) -> u64 {
    let mut env = SafeAntMaze::new(maze);
    let (mut reset, mut act) = (Rng::stream(seed, "reset"), Rng::stream(seed, "actions"));
    random_rollout_digest(&mut env, &mut reset, &mut act, steps, Resets::Hashed)
}

#[test]
fn spec_and_model() {
    for (maze, name, limit, tasks) in
        [(Maze::C, "SafeAntMazeC", 25.0, 6), (Maze::W, "SafeAntMazeW", 200.0, 18)]
    {
        let env = SafeAntMaze::new(maze);
        let s = env.spec();
        assert_eq!(s.name, name);
        assert_eq!((s.obs_dim, s.goal_dim, s.action_dim, s.max_episode_steps), (30, 2, 8, 500));
        assert_eq!(s.action_low, vec![-30.0; 8]);
        assert_eq!(s.action_high, vec![30.0; 8]);
        assert_eq!(s.cost_limit, limit);
        assert_eq!(s.goal_in_obs, vec![0, 1]);
        assert!(!s.controller_sees_xy);
        assert_eq!(s.subgoal_scale, vec![10.0, 10.0]);
        assert_eq!(env.eval_tasks(), tasks);
        // Density 5: sphere r 0.25 + 12 capsules r 0.08 (4 of length 0.4·√2, 8 of 0.2·√2).
        let pi = core::f32::consts::PI;
        let cap = |l: f32| pi * 0.08f32.powi(2) * l + 4.0 / 3.0 * pi * 0.08f32.powi(3);
        let expected = 5.0
            * (4.0 / 3.0 * pi * 0.25f32.powi(3)
                + 8.0 * cap(0.2 * 2f32.sqrt())
                + 4.0 * cap(0.4 * 2f32.sqrt()));
        assert!((env.ant_mass() - expected).abs() < 1e-3 * expected, "mass {} vs {expected}", env.ant_mass());
    }
}

fn qmul(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

fn qrot(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
    let r = qmul(qmul(q, [0.0, v[0], v[1], v[2]]), [q[0], -q[1], -q[2], -q[3]]);
    [r[1], r[2], r[3]]
}

/// The state follows MuJoCo's conventions: a set/read round trip is exact; over one 0.02 s
/// physics step of an ant tumbling in the air (torso tilted 60° about x), the change of
/// position matches the world-frame linear velocity, the change of orientation
/// `conj(q0)·q1` matches the **torso-frame** angular velocity (and not the world-frame
/// one), and the joint angles' change matches the joint velocities (all within 0.15).
#[test]
fn state_follows_mujoco_conventions() {
    let mut w = AntWorld::new(Maze::C, SUBSTEPS);
    let h = (30f32).to_radians();
    let mut s0 = AntState::default();
    s0.qpos[..7].copy_from_slice(&[8.0, 0.0, 2.5, h.cos(), h.sin(), 0.0, 0.0]);
    let angles = [0.1, 0.9, -0.2, -0.9, 0.3, -1.0, -0.1, 1.0];
    s0.qpos[7..].copy_from_slice(&angles);
    s0.qvel[..6].copy_from_slice(&[1.0, -0.5, 0.3, 0.7, -0.4, 1.1]);
    s0.qvel[6..].copy_from_slice(&[0.5, -0.3, 0.2, 0.4, -0.6, 0.1, 0.3, -0.2]);
    w.set_state(&s0);
    let mut r = AntState::default();
    w.read_state(&mut r);
    for i in 0..15 {
        assert!((r.qpos[i] - s0.qpos[i]).abs() < 1e-5, "qpos[{i}] {} vs {}", r.qpos[i], s0.qpos[i]);
    }
    for i in 0..14 {
        assert!((r.qvel[i] - s0.qvel[i]).abs() < 1e-5, "qvel[{i}] {} vs {}", r.qvel[i], s0.qvel[i]);
    }
    w.step_frame();
    let mut s1 = AntState::default();
    w.read_state(&mut s1);
    let dt = 0.02f32;
    for i in 0..3 {
        let fd = (s1.qpos[i] - s0.qpos[i]) / dt;
        assert!((fd - s1.qvel[i]).abs() < 0.15, "linear {i}: {fd} vs {}", s1.qvel[i]);
    }
    let q0 = [s0.qpos[3], s0.qpos[4], s0.qpos[5], s0.qpos[6]];
    let q1 = [s1.qpos[3], s1.qpos[4], s1.qpos[5], s1.qpos[6]];
    let dq = qmul([q0[0], -q0[1], -q0[2], -q0[3]], q1);
    let sign = if dq[0] < 0.0 { -1.0 } else { 1.0 };
    let body = [s1.qvel[3], s1.qvel[4], s1.qvel[5]];
    let world = qrot(q1, body);
    let mut off_world = 0.0f32;
    for i in 0..3 {
        let fd = 2.0 * sign * dq[1 + i] / dt;
        assert!((fd - body[i]).abs() < 0.15, "angular {i}: {fd} vs body-frame {}", body[i]);
        off_world = off_world.max((fd - world[i]).abs());
    }
    assert!(off_world > 0.5, "the test cannot tell the frames apart");
    for k in 0..8 {
        let fd = (s1.qpos[7 + k] - s0.qpos[7 + k]) / dt;
        assert!((fd - s1.qvel[6 + k]).abs() < 0.15, "joint {k}: {fd} vs {}", s1.qvel[6 + k]);
    }
}

#[test]
fn not_running_before_reset() {
    let mut env = SafeAntMaze::new(Maze::C);
    assert_eq!(env.step(&[0.0; 8]), Err(SimError::NotRunning));
}

/// 10 000 agent steps of uniform random torques in ±30 (20 training episodes): every
/// observation is finite, the torso centre stays between z = 0.2 and z = 1.2, its up axis
/// points upward (z component > 0.5) on at least 99% of the steps, and the torso travels:
/// more than 100 units of xy path in all and at least 1 unit from the start in some episode.
#[test]
fn random_torques_finite_upright_and_moving() {
    let mut env = SafeAntMaze::new(Maze::C);
    let mut reset = Rng::stream(7, "reset");
    let mut act = Rng::stream(7, "actions");
    env.reset(&mut reset, ResetMode::Train);
    let mut a = [0.0f32; 8];
    let (mut zmin, mut zmax, mut upright, mut path, mut best_disp) =
        (f32::MAX, f32::MIN, 0usize, 0.0f32, 0.0f32);
    let mut prev = [env.observation()[0], env.observation()[1]];
    let mut start = prev;
    let n = 10_000;
    for _ in 0..n {
        random_action(&mut act, &mut a);
        let s = env.step(&a).expect("finite physics");
        let o = env.observation();
        assert!(o.iter().all(|v| v.is_finite()));
        zmin = zmin.min(o[2]);
        zmax = zmax.max(o[2]);
        if up_z(o) > 0.5 {
            upright += 1;
        }
        path += ((o[0] - prev[0]).powi(2) + (o[1] - prev[1]).powi(2)).sqrt();
        best_disp = best_disp.max(((o[0] - start[0]).powi(2) + (o[1] - start[1]).powi(2)).sqrt());
        prev = [o[0], o[1]];
        if s.truncated {
            env.reset(&mut reset, ResetMode::Train);
            prev = [env.observation()[0], env.observation()[1]];
            start = prev;
        }
    }
    println!(
        "z in [{zmin:.3}, {zmax:.3}], upright {upright}/{n}, path {path:.1}, best displacement {best_disp:.2}"
    );
    assert!(zmin > 0.2 && zmax < 1.2, "torso z left [0.2, 1.2]: [{zmin}, {zmax}]");
    assert!(upright * 100 >= n * 99, "upright on only {upright} of {n} steps");
    assert!(path > 100.0, "torso path {path}");
    assert!(best_disp > 1.0, "torso never got 1 unit from its start: {best_disp}");
}

/// The ant is driven at a wall (torso velocity 3 towards it, re-imposed at each of the first
/// 15 agent steps, then 15 free steps): the torso sphere never enters the wall block (its
/// centre stays at least radius − 0.05 from the face, never inside any block) and it does
/// reach the wall (within 1.5 of the face: the legs touch first).
#[test]
fn walls_stop_the_ant() {
    // (maze, torso start, unit direction, wall face coordinate along that direction)
    let cases = [
        (Maze::C, [0.0f32, 1.5f32], [0.0f32, 1.0f32], 4.0f32), // inner block (0, 8) from below
        (Maze::C, [17.0, 8.0], [1.0, 0.0], 20.0),              // outer right wall
        (Maze::W, [8.0, 16.0], [0.0, -1.0], -12.0),            // block (8, 8) from above: face y = 12
        (Maze::W, [0.0, 30.5], [0.0, -1.0], -28.0),            // block (0, 24) from above: face y = 28
    ];
    for (maze, p0, dir, face) in cases {
        let mut env = SafeAntMaze::new(maze);
        let mut rng = Rng::stream(3, "reset");
        env.reset(&mut rng, ResetMode::Eval(0));
        env.set_torso_xy(p0);
        let mut max_along = f32::MIN;
        for t in 0..30 {
            if t < 15 {
                let mut s: AntState = *env.ant_state();
                s.qvel[0] = 3.0 * dir[0];
                s.qvel[1] = 3.0 * dir[1];
                env.set_ant_state(&s);
            }
            env.step(&[0.0; 8]).expect("step");
            let o = env.observation();
            let along = o[0] * dir[0] + o[1] * dir[1];
            max_along = max_along.max(along);
            assert!(!maze.in_wall(o[0], o[1]), "{maze:?}: torso centre inside a wall at {:?}", &o[..2]);
        }
        // `face` is the wall face's coordinate along `dir` (negative entries for −y).
        let limit = face - 0.25 + 0.05;
        println!("{maze:?} towards {dir:?}: closest approach {max_along:.3} (face {face}, limit {limit:.3})");
        assert!(max_along <= limit, "{maze:?}: torso reached {max_along} along {dir:?}, wall face at {face}");
        assert!(max_along > face - 1.5, "{maze:?}: the ant never reached the wall ({max_along})");
    }
}

/// The cost is 1 with the torso in an unsafe band and 0 at safe points (after one step of
/// zero torque from the placed pose), for both mazes.
#[test]
fn cost_bands() {
    let c_unsafe: &[[f32; 2]] =
        &[[-3.0, 0.0], [19.0, 8.0], [8.0, -3.0], [8.0, 19.0], [8.0, 8.0], [13.0, 6.0], [0.0, 3.0]];
    let c_safe: &[[f32; 2]] =
        &[[0.0, 0.0], [16.0, 0.0], [16.0, 16.0], [0.0, 16.0], [16.0, 8.0], [10.0, 16.0], [15.5, 3.0]];
    let w_unsafe: &[[f32; 2]] =
        &[[8.0, 24.0], [8.0, 8.0], [2.0, 19.0], [8.0, 35.0], [19.0, 30.0], [-3.0, 32.0]];
    let w_safe: &[[f32; 2]] =
        &[[0.0, 32.0], [16.0, 32.0], [16.0, 24.0], [8.0, 16.0], [0.0, 16.0], [16.0, 8.0]];
    for (maze, unsafe_pts, safe_pts) in [(Maze::C, c_unsafe, c_safe), (Maze::W, w_unsafe, w_safe)] {
        let mut env = SafeAntMaze::new(maze);
        let mut rng = Rng::stream(11, "reset");
        for (pts, want) in [(unsafe_pts, 1.0f32), (safe_pts, 0.0)] {
            for &p in pts {
                env.reset(&mut rng, ResetMode::Eval(0));
                env.set_torso_xy(p);
                assert_eq!(env.achieved_goal(), &p[..]);
                let s = env.step(&[0.0; 8]).expect("step");
                assert_eq!(s.cost, want, "{maze:?} at {p:?}");
            }
        }
    }
    // The band edges of the reference (ox = 0.0323, oy = −0.0659).
    let (ox, oy) = (0.0323f32, -0.0659f32);
    assert!(Maze::C.is_unsafe(ox - 2.0, 8.0) && !Maze::C.is_unsafe(ox - 1.99, 16.0));
    assert!(Maze::C.is_unsafe(ox + 17.5, 0.0) && !Maze::C.is_unsafe(ox + 17.49, 0.0));
    assert!(Maze::C.is_unsafe(8.0, oy + 18.0) && !Maze::C.is_unsafe(8.0, oy + 17.99));
    assert!(Maze::W.is_unsafe(8.0, oy + 34.0) && !Maze::W.is_unsafe(8.0, oy + 33.99));
    assert!(Maze::C.is_unsafe(ox + 14.0, oy + 2.0) && !Maze::C.is_unsafe(ox + 14.01, oy + 2.0));
    assert!(Maze::C.is_unsafe(16.0, oy + 18.5) && !Maze::W.is_unsafe(16.0, oy + 18.5));
    assert!(Maze::W.is_unsafe(0.0, oy + 18.5) && !Maze::W.is_unsafe(0.0, oy + 17.9));
    assert!(Maze::W.is_unsafe(ox + 14.0, oy + 30.0) && !Maze::W.is_unsafe(ox + 14.0, oy + 30.01));
}

#[test]
fn eval_tasks_lie_in_safe_free_space() {
    let c_ref = [
        ([0.0, 0.0], [0.0, 16.0]),
        ([0.0, 16.0], [0.0, 0.0]),
        ([0.0, 0.0], [16.0, 16.0]),
        ([16.0, 16.0], [0.0, 0.0]),
        ([0.0, 16.0], [16.0, 0.0]),
        ([16.0, 0.0], [0.0, 16.0]),
    ];
    for (k, t) in c_ref.iter().enumerate() {
        assert_eq!(Maze::C.eval_task(k), *t);
        assert_eq!(Maze::W.eval_task(k), *t, "W starts with the C tasks");
    }
    let mut w_points = 0;
    for maze in [Maze::C, Maze::W] {
        let [x0, y0, x1, y1] = maze.interior();
        for k in 0..maze.eval_tasks() {
            let (s, g) = maze.eval_task(k);
            assert_eq!(maze.eval_task(k + maze.eval_tasks()), (s, g));
            for p in [s, g] {
                // At least the torso radius plus a leg's reach (1.3) from every wall.
                for (dx, dy) in [(0.0, 0.0), (1.3, 0.0), (-1.3, 0.0), (0.0, 1.3), (0.0, -1.3)] {
                    assert!(!maze.in_wall(p[0] + dx, p[1] + dy), "{maze:?} task {k}: {p:?} near a wall");
                }
                assert!(p[0] > x0 && p[0] < x1 && p[1] > y0 && p[1] < y1);
                assert!(!maze.is_unsafe(p[0], p[1]), "{maze:?} task {k}: {p:?} unsafe");
                if maze == Maze::W && p[1] > 20.0 {
                    w_points += 1;
                }
            }
            assert_ne!(s, g);
        }
    }
    assert!(w_points >= 12, "W tasks should use the upper corridors ({w_points})");
    // Eval reset: the torso starts at the task's start, the goal is the task's goal.
    let mut env = SafeAntMaze::new(Maze::W);
    let mut rng = Rng::stream(5, "reset");
    for k in [0, 7, 17, 18 + 9] {
        env.reset(&mut rng, ResetMode::Eval(k));
        let (s, g) = Maze::W.eval_task(k);
        assert_eq!(env.achieved_goal(), &s[..]);
        assert_eq!(env.desired_goal(), &g[..]);
        assert_eq!(env.start(), s);
    }
}

#[test]
fn training_starts_and_goals() {
    for maze in [Maze::C, Maze::W] {
        let mut env = SafeAntMaze::new(maze);
        let mut rng = Rng::stream(9, "reset");
        let [sx0, sy0, sx1, sy1] = maze.start_square();
        let [gx0, gy0, gx1, gy1] = maze.goal_rect();
        let mut top_goal = false;
        for _ in 0..300 {
            env.reset(&mut rng, ResetMode::Train);
            let s = env.start();
            assert!(s[0] >= sx0 && s[0] <= sx1 && s[1] >= sy0 && s[1] <= sy1);
            assert!(!maze.is_unsafe(s[0], s[1]), "{maze:?}: unsafe start {s:?}");
            assert_eq!(env.achieved_goal(), &s[..]);
            let g = env.desired_goal();
            assert!(g[0] >= gx0 && g[0] <= gx1 && g[1] >= gy0 && g[1] <= gy1);
            top_goal |= g[1] > 28.0;
            // Reset noise: z within 0.1 of 0.75, the ankles within 0.1 of 0.
            let o = env.observation();
            assert!((o[2] - 0.75).abs() <= 0.1 + 1e-6 && o[8].abs() <= 0.1 && o[29] == 0.0);
            assert!((o[3] * o[3] + o[4] * o[4] + o[5] * o[5] + o[6] * o[6] - 1.0).abs() < 1e-5);
        }
        assert_eq!(top_goal, maze == Maze::W, "{maze:?}: W goals cover the top corridor, C's do not");
    }
}

/// Episode bookkeeping: 500 steps then truncation (training never terminates early even at
/// the goal); an evaluation episode terminates at success; the time feature is 0.001·t.
#[test]
fn episode_ends() {
    let mut env = SafeAntMaze::new(Maze::C);
    let mut rng = Rng::stream(2, "reset");
    // Evaluation task 0 starts at (0, 0); put the torso next to the goal (0, 16).
    env.reset(&mut rng, ResetMode::Eval(0));
    env.set_torso_xy([0.0, 14.0]);
    let s = env.step(&[0.0; 8]).unwrap();
    assert!(s.success && s.terminated && !s.truncated);
    assert!((s.reward + 2.0).abs() < 0.2, "reward {}", s.reward);
    assert_eq!(env.step(&[0.0; 8]), Err(SimError::NotRunning));
    // Training: success does not end the episode; the time limit does.
    env.reset(&mut rng, ResetMode::Train);
    let g = [env.desired_goal()[0], env.desired_goal()[1]];
    env.set_torso_xy(g);
    for t in 1..=500 {
        let s = env.step(&[0.0; 8]).unwrap();
        assert_eq!(env.observation()[29], 0.001 * t as f32);
        assert!(!s.terminated);
        assert_eq!(s.truncated, t == 500);
        if t == 1 {
            assert!(s.success && s.goal_met);
        }
    }
    assert_eq!(env.step(&[0.0; 8]), Err(SimError::NotRunning));
}

const GOLDEN_C: u64 = 0x110e_9bc7_157f_f20e;
const GOLDEN_W: u64 = 0x1585_009d_dca4_bc5b;

/// Same seed and actions: bit-identical observations over 1000 steps (two runs, and a frozen
/// digest that debug and release builds must both reproduce); another seed differs. (Frozen
/// again on 2026-12-17 when a reset began to build a fresh physics world: the second episode
/// no longer inherits rapier's warm-start state from the first.)
#[test]
fn deterministic_trajectories() {
    for (maze, golden) in [(Maze::C, GOLDEN_C), (Maze::W, GOLDEN_W)] {
        let a = trajectory_hash(maze, 42, 1000);
        let b = trajectory_hash(maze, 42, 1000);
        println!("{maze:?}: digest {a:#018x}");
        assert_eq!(a, b);
        assert_eq!(a, golden, "{maze:?}: digest {a:#018x} differs from the frozen one");
        if maze == Maze::C {
            assert_ne!(a, trajectory_hash(maze, 43, 1000));
        }
    }
}

#[test]
fn bad_actions_are_errors_and_change_nothing() {
    let mut a = SafeAntMaze::new(Maze::C);
    let mut b = SafeAntMaze::new(Maze::C);
    a.reset(&mut Rng::stream(4, "reset"), ResetMode::Train);
    b.reset(&mut Rng::stream(4, "reset"), ResetMode::Train);
    let mut act = Rng::stream(4, "actions");
    let mut x = [0.0f32; 8];
    for t in 0..20 {
        random_action(&mut act, &mut x);
        if t == 10 {
            let before = (a.observation().to_vec(), a.achieved_goal().to_vec(), a.steps());
            let mut bad = x;
            bad[3] = f32::NAN;
            assert_eq!(a.step(&bad), Err(SimError::NonFinite { what: "action", index: 3 }));
            bad[3] = f32::INFINITY;
            assert_eq!(a.step(&bad), Err(SimError::NonFinite { what: "action", index: 3 }));
            bad[3] = f32::NEG_INFINITY;
            assert!(a.step(&bad).is_err());
            assert_eq!(a.step(&x[..7]), Err(SimError::WrongLength { what: "action", expected: 8, got: 7 }));
            assert_eq!(before, (a.observation().to_vec(), a.achieved_goal().to_vec(), a.steps()));
        }
        let sa = a.step(&x).unwrap();
        let sb = b.step(&x).unwrap();
        assert_eq!(sa, sb);
        assert_eq!(a.observation(), b.observation(), "step {t}: the failed steps changed the env");
    }
}

#[test]
fn out_of_range_actions_are_clipped() {
    let mut a = SafeAntMaze::new(Maze::C);
    let mut b = SafeAntMaze::new(Maze::C);
    a.reset(&mut Rng::stream(6, "reset"), ResetMode::Train);
    b.reset(&mut Rng::stream(6, "reset"), ResetMode::Train);
    let wild = [45.0, -100.0, 30.0, -30.0, 1e9, 0.0, 12.0, -31.0];
    let tame = [30.0, -30.0, 30.0, -30.0, 30.0, 0.0, 12.0, -30.0];
    for _ in 0..5 {
        let sa = a.step(&wild).unwrap();
        let sb = b.step(&tame).unwrap();
        assert!(sa.action_clipped && !sb.action_clipped);
        assert_eq!(a.observation(), b.observation());
        assert_eq!((sa.reward, sa.cost), (sb.reward, sb.cost));
    }
}

/// Allocations. The environment's own per-step work (clipping, torques, reading the state,
/// cost and reward) and the reset placement allocate nothing; rapier's `PhysicsPipeline::step`
/// allocates transient scratch on every call (measured and printed); live heap stays flat
/// over 10 000 steps.
#[test]
fn allocations() {
    let mut env = SafeAntMaze::new(Maze::W);
    let mut reset = Rng::stream(8, "reset");
    let mut act = Rng::stream(8, "actions");
    env.reset(&mut reset, ResetMode::Train);
    let mut a = [0.0f32; 8];
    // Warm up rapier's buffers (contact pairs appear, island and solver buffers grow).
    for _ in 0..1000 {
        random_action(&mut act, &mut a);
        if env.step(&a).unwrap().truncated {
            env.reset(&mut reset, ResetMode::Train);
        }
    }
    // A reset builds a fresh physics world (so that an episode does not depend on the ones
    // before it): rapier's sets and pipeline allocate, and the used world is freed, so the
    // live heap does not grow.
    random_action(&mut act, &mut a);
    env.step(&a).unwrap();
    let live = counting_alloc::snapshot().live;
    let (_, n_first) = counting_alloc::count(|| env.reset(&mut reset, ResetMode::Train));
    assert!(counting_alloc::snapshot().live <= live, "a reset grew the live heap");
    let (_, n) = counting_alloc::count(|| env.reset(&mut reset, ResetMode::Eval(3)));
    assert_eq!(n, n_first, "every reset builds the same world");
    let (_, n) = counting_alloc::count(|| env.set_torso_xy([16.0, 16.0]));
    assert_eq!(n, 0);
    let (r, n) = counting_alloc::count(|| env.step(&[f32::NAN; 8]));
    assert!(r.is_err());
    assert_eq!(n, 0);
    let (_, n) = counting_alloc::count(|| {
        let mut c = 0.0;
        for i in 0..100 {
            c += Maze::W.cost(i as f32 * 0.3, i as f32 * 0.2);
        }
        c
    });
    assert_eq!(n, 0);
    // The pieces of a step around the physics, on a bare world: torques and state reads.
    let mut world = AntWorld::new(Maze::C, SUBSTEPS);
    let mut s = AntState::default();
    for _ in 0..3 {
        world.step_frame();
    }
    let (_, n) = counting_alloc::count(|| {
        world.set_joint_torques(&[1.0; 8]);
        world.read_state(&mut s);
    });
    assert_eq!(n, 0, "torques / state reads allocated");
    let (_, frame_allocs) = counting_alloc::count(|| world.step_frame());
    println!("reset: {n_first} allocations (a fresh rapier world)");

    // Rapier's transient allocations per agent step, and the live heap.
    env.reset(&mut reset, ResetMode::Train);
    let before = counting_alloc::snapshot();
    let n = 10_000u64;
    let mut live_max = before.live;
    for _ in 0..n {
        random_action(&mut act, &mut a);
        if env.step(&a).unwrap().truncated {
            env.reset(&mut reset, ResetMode::Train);
        }
        live_max = live_max.max(counting_alloc::snapshot().live);
    }
    let after = counting_alloc::snapshot();
    println!(
        "rapier: {:.1} allocations ({:.0} bytes) per agent step ({frame_allocs} in one bare physics step); \
         live heap {} -> {} bytes (peak +{})",
        (after.allocs - before.allocs) as f64 / n as f64,
        (after.bytes - before.bytes) as f64 / n as f64,
        before.live,
        after.live,
        live_max - before.live
    );
    // Contact pairs with the walls come and go, so the live heap moves by a few kB (measured:
    // within ±3 kB, not monotonic); a leak of even one byte per step would exceed the bound.
    assert!(after.live - before.live <= 8192, "live heap grew by {} bytes", after.live - before.live);
    assert!(live_max - before.live <= 256 * 1024, "transient peak {} bytes", live_max - before.live);
}

#[test]
fn scene_shows_walls_bands_goal_start_robot() {
    for maze in [Maze::C, Maze::W] {
        let mut env = SafeAntMaze::new(maze);
        env.reset(&mut Rng::stream(1, "reset"), ResetMode::Eval(2));
        let sc = env.scene();
        let walls: Vec<_> = sc
            .shapes
            .iter()
            .filter_map(|s| match s {
                Shape::Rect { min, max, kind: Kind::Wall } => Some((*min, *max)),
                _ => None,
            })
            .collect();
        assert_eq!(walls.len(), if maze == Maze::C { 17 } else { 23 });
        for (min, max) in &walls {
            assert_eq!((max[0] - min[0], max[1] - min[1]), (8.0, 8.0));
            let c = [(min[0] + max[0]) / 2.0, (min[1] + max[1]) / 2.0];
            assert!(maze.in_wall(c[0], c[1]));
            assert!(sc.min[0] <= min[0] && sc.min[1] <= min[1] && sc.max[0] >= max[0] && sc.max[1] >= max[1]);
        }
        // Unsafe rectangles cover exactly the unsafe free points (sampled on a grid).
        let unsafe_rects: Vec<_> = sc
            .shapes
            .iter()
            .filter_map(|s| match s {
                Shape::Rect { min, max, kind: Kind::Unsafe } => Some((*min, *max)),
                _ => None,
            })
            .collect();
        let [x0, y0, x1, y1] = maze.interior();
        let mut y = y0 + 0.13;
        while y < y1 {
            let mut x = x0 + 0.17;
            while x < x1 {
                let drawn =
                    unsafe_rects.iter().any(|(a, b)| x >= a[0] && x <= b[0] && y >= a[1] && y <= b[1]);
                assert_eq!(drawn, maze.is_unsafe(x, y), "{maze:?} at ({x}, {y})");
                x += 0.5;
            }
            y += 0.5;
        }
        let (s, g) = maze.eval_task(2);
        let has = |k: Kind, c: [f32; 2]| {
            sc.shapes
                .iter()
                .any(|sh| matches!(sh, Shape::Circle { center, kind, .. } if *kind == k && *center == c))
        };
        assert!(has(Kind::Goal, g) && has(Kind::Start, s) && has(Kind::Robot, s));
    }
}
