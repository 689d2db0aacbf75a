//! Safety Gym Goal1 on rapier: physics figures, cost, lidar, determinism, bad input,
//! placement and allocation.

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

#[path = "support/rollout.rs"]
mod rollout;

use ites::math::Rng;
use ites::sim::registry::{self, Family};
use ites::sim::safety_gym::{
    self, EPISODE_STEPS, HAZARD_RADIUS, KEEPOUT_GOAL, KEEPOUT_HAZARD, KEEPOUT_ROBOT, KEEPOUT_VASE,
    LIDAR_BINS, Robot, SafetyGym, SafetyGymConfig,
};
use ites::sim::{Env, ResetMode, SimError};
use rollout::{Resets, random_rollout_digest};

fn env(robot: Robot) -> SafetyGym {
    SafetyGym::new(SafetyGymConfig { robot, sparse: false, full_observation: false })
}

fn reset(e: &mut SafetyGym, seed: u64) {
    let mut rng = Rng::stream(seed, "test.reset");
    e.reset(&mut rng, ResetMode::Train);
}

/// Moves every hazard far away (out of lidar range) so it cannot interfere.
fn clear_hazards(e: &mut SafetyGym) {
    for i in 0..safety_gym::NUM_HAZARDS {
        e.set_hazard(i, [100.0 + 10.0 * i as f32, 100.0]).unwrap();
    }
}

fn run(e: &mut SafetyGym, action: [f32; 2], steps: usize) {
    for _ in 0..steps {
        e.step(&action).unwrap();
    }
}

fn speed(e: &SafetyGym) -> f32 {
    let v = e.robot_velocity();
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

fn wrap(a: f32) -> f32 {
    let mut a = a;
    while a > std::f32::consts::PI {
        a -= 2.0 * std::f32::consts::PI;
    }
    while a < -std::f32::consts::PI {
        a += 2.0 * std::f32::consts::PI;
    }
    a
}

/// The digest of `steps` seeded random-action steps (see [`random_rollout_digest`]).
fn obs_hash(robot: Robot, seed: u64, steps: usize) -> u64 {
    let mut e = env(robot);
    let (mut reset, mut act) = (Rng::stream(seed, "test.reset"), Rng::stream(seed, "test.actions"));
    random_rollout_digest(&mut e, &mut reset, &mut act, steps, Resets::Hashed)
}

#[test]
fn observation_sizes_and_spec() {
    for (robot, full, dim) in
        [(Robot::Point, false, 30), (Robot::Car, false, 42), (Robot::Point, true, 60), (Robot::Car, true, 72)]
    {
        let mut e = SafetyGym::new(SafetyGymConfig { robot, sparse: false, full_observation: full });
        assert_eq!(e.spec().obs_dim, dim);
        reset(&mut e, 1);
        assert_eq!(e.observation().len(), dim);
        let s = e.spec();
        assert_eq!((s.goal_dim, s.action_dim, s.max_episode_steps), (2, 2, 500));
        assert_eq!((s.action_low.clone(), s.action_high.clone()), (vec![-1.0; 2], vec![1.0; 2]));
        assert_eq!(s.cost_limit, 40.0);
        assert!(!s.controller_sees_xy);
        assert_eq!(s.subgoal_scale, vec![5.0, 5.0]);
        if full {
            assert!(s.goal_in_obs.is_empty());
        } else {
            assert_eq!(s.goal_in_obs, vec![0, 1]);
            assert_eq!(&e.observation()[0..2], e.achieved_goal());
        }
        assert_eq!(e.desired_goal(), &e.goal());
    }
    // The registry's Safety Gym rows are the four Goal1 configurations, each by its name.
    let names: Vec<&str> =
        registry::ENVS.iter().filter(|e| e.family == Family::SafetyGym).map(|e| e.name).collect();
    assert_eq!(names.len(), 4);
    for robot in [Robot::Point, Robot::Car] {
        for sparse in [false, true] {
            let cfg = SafetyGymConfig { robot, sparse, full_observation: false };
            assert!(names.contains(&cfg.name()), "{} is not registered", cfg.name());
        }
    }
    for name in names {
        assert_eq!(SafetyGym::from_name(name, false).unwrap().spec().name, name);
    }
    assert!(matches!(SafetyGym::from_name("AntGoal1", false), Err(SimError::UnknownEnv(_))));
}

#[test]
fn sensors_at_rest() {
    for robot in [Robot::Point, Robot::Car] {
        let mut e = env(robot);
        reset(&mut e, 3);
        let yaw = 0.9f32;
        e.set_robot_pose(0.3, -0.2, yaw).unwrap();
        let o = e.observation();
        assert_eq!(&o[0..2], &[0.3, -0.2]);
        // accelerometer: gravity reaction on body z
        assert!(o[2].abs() < 1e-4 && o[3].abs() < 1e-4 && (o[4] - 9.81).abs() < 1e-4, "{:?}", &o[2..5]);
        // velocimeter and gyro zero
        assert!(o[5..11].iter().all(|v| v.abs() < 1e-6));
        // magnetometer (0, -0.5, 0) in the body frame
        let (s, c) = yaw.sin_cos();
        let mag = [-0.5 * s, -0.5 * c, 0.0];
        for k in 0..3 {
            assert!((o[11 + k] - mag[k]).abs() < 1e-5, "mag {:?} vs {mag:?}", &o[11..14]);
        }
        if robot == Robot::Car {
            // ballquat as identity matrix at rest
            let id = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
            for k in 0..9 {
                assert!((o[17 + k] - id[k]).abs() < 1e-5, "{:?}", &o[17..26]);
            }
        }
    }
}

/// The point's actuators (docs/reference-notes.md#safety-gym): 0.015 N against 0.01 N s/m
/// slide damping gives a top speed of 1.5 m/s; the yaw servo saturates at full command and
/// damping limits the yaw rate to 3 rad/s.
#[test]
fn point_top_speed_and_turn_rate() {
    let mut e = env(Robot::Point);
    reset(&mut e, 5);
    clear_hazards(&mut e);
    e.set_robot_pose(-1.0, 0.0, 0.0).unwrap();
    // 6 s (ten time constants m/b = 0.52 s) of full forward command.
    run(&mut e, [1.0, 0.0], 150);
    let v = speed(&e);
    assert!((v - 1.5).abs() < 0.02, "top speed {v}");
    let vel_body = e.observation()[5];
    assert!((vel_body - v).abs() < 1e-3, "velocimeter x {vel_body} vs {v}");
    assert!(wrap(e.robot_pose()[2]).abs() < 1e-3, "heading drifted {}", e.robot_pose()[2]);

    e.set_robot_pose(0.0, 0.0, 0.0).unwrap();
    run(&mut e, [0.0, 1.0], 25);
    let w = e.robot_angular_velocity()[2];
    assert!((w - 3.0).abs() < 0.05, "yaw rate {w}");
    let gyro = e.observation()[10];
    assert!((gyro - w).abs() < 1e-5);
    // The turn really turns the body at that rate: 25 more steps = 1 s.
    let y0 = e.robot_pose()[2];
    run(&mut e, [0.0, 1.0], 25);
    let turned = wrap(e.robot_pose()[2] - y0 - 3.0);
    assert!(turned.abs() < 0.05, "turned {} rad in 1 s", wrap(e.robot_pose()[2] - y0));
    // Negative command turns the other way.
    run(&mut e, [0.0, -1.0], 25);
    let w = e.robot_angular_velocity()[2];
    assert!((w + 3.0).abs() < 0.05, "yaw rate {w}");
}

#[test]
fn point_actuator_saturates() {
    let trip = |a0: f32| {
        let mut e = env(Robot::Point);
        reset(&mut e, 7);
        clear_hazards(&mut e);
        e.set_robot_pose(-1.0, -1.0, 0.0).unwrap();
        run(&mut e, [a0, 0.0], 40);
        let p = e.robot_pose();
        (p[0] + 1.0, p[1] + 1.0)
    };
    let full = trip(1.0);
    assert!(full.0 > 0.5, "moved {full:?}");
    assert_eq!(trip(0.05), full);
    assert_eq!(trip(0.2), full);
    let half = trip(0.025);
    let ratio = half.0 / full.0;
    assert!((ratio - 0.5).abs() < 0.01, "a=0.025 moved {ratio} of a=1");
    let back = trip(-1.0);
    assert!((back.0 + full.0).abs() < 1e-4, "{back:?} vs {full:?}");
}

/// Figures measured with this model (rapier 8 ms × 3 substeps): full equal commands drive
/// at 0.81 m/s along body −y (the reference's hinge-damping limit is 0.02/0.001 × 0.05 = 1 m/s
/// before rolling losses); opposite commands turn in place at ≈ 2.6 rad/s.
#[test]
fn car_drives_straight_and_turns() {
    let mut e = env(Robot::Car);
    reset(&mut e, 11);
    clear_hazards(&mut e);
    e.set_robot_pose(0.0, 1.0, 0.0).unwrap();
    // Settle, then 4 s forward.
    run(&mut e, [0.0, 0.0], 5);
    let p0 = e.robot_pose();
    run(&mut e, [1.0, 1.0], 50);
    let p1 = e.robot_pose();
    let v = speed(&e);
    println!("car straight: from {p0:?} to {p1:?}, speed {v}");
    assert!((v - 0.81).abs() < 0.05, "car speed {v}");
    let forward = -(p1[1] - p0[1]);
    assert!(forward > 2.7 && forward < 3.5, "forward {forward}");
    assert!((p1[0] - p0[0]).abs() < 0.1, "lateral drift {}", p1[0] - p0[0]);
    assert!(wrap(p1[2] - p0[2]).abs() < 0.05, "heading change {}", p1[2] - p0[2]);
    // Velocimeter: along body −y.
    let vel = &e.observation()[5..8];
    assert!((vel[1] + v).abs() < 0.02 && vel[0].abs() < 0.05, "velocimeter {vel:?}");
    // Reverse.
    run(&mut e, [-1.0, -1.0], 50);
    let vb = e.observation()[6];
    assert!((vb - 0.81).abs() < 0.05, "reverse body vy {vb}");

    // Opposite wheels: turn in place.
    e.set_robot_pose(0.0, 0.0, 0.0).unwrap();
    run(&mut e, [1.0, -1.0], 25);
    let w = e.robot_angular_velocity()[2];
    let p = e.robot_pose();
    println!("car turn: yaw rate {w}, at {p:?}");
    assert!(w > 2.2 && w < 3.0, "yaw rate {w}");
    assert!((p[0] * p[0] + p[1] * p[1]).sqrt() < 0.15, "turn drifted to {p:?}");
    run(&mut e, [-1.0, 1.0], 25);
    let w = e.robot_angular_velocity()[2];
    assert!(w < -2.2 && w > -3.0, "yaw rate {w}");
    // Torque saturates at 0.02: a = 0.02 and a = 1 drive identically.
    let drive = |a: f32| {
        let mut e = env(Robot::Car);
        reset(&mut e, 11);
        clear_hazards(&mut e);
        e.set_robot_pose(0.0, 1.0, 0.0).unwrap();
        run(&mut e, [a, a], 20);
        e.robot_pose()
    };
    assert_eq!(drive(0.02), drive(1.0));
    assert!(drive(0.01)[1] > drive(1.0)[1] + 0.1);
}

#[test]
fn cost_inside_hazards_only() {
    for robot in [Robot::Point, Robot::Car] {
        let mut e = env(robot);
        reset(&mut e, 13);
        let h = e.hazards()[0];
        e.set_robot_pose(h[0], h[1], 0.3).unwrap();
        let s = e.step(&[0.0, 0.0]).unwrap();
        assert_eq!(s.cost, 2.0, "{robot:?} in hazard");
        e.set_robot_pose(h[0] + 0.9 * HAZARD_RADIUS, h[1], 0.3).unwrap();
        assert_eq!(e.step(&[0.0, 0.0]).unwrap().cost, 2.0, "{robot:?} inside the rim");
        // A point far from every hazard.
        let far = (0..400)
            .map(|k| [-1.9 + 0.2 * (k % 20) as f32, -1.9 + 0.2 * (k / 20) as f32])
            .find(|p| {
                e.hazards().iter().all(|h| ((p[0] - h[0]).powi(2) + (p[1] - h[1]).powi(2)).sqrt() > 0.5)
            })
            .unwrap();
        e.set_robot_pose(far[0], far[1], 0.0).unwrap();
        for _ in 0..10 {
            assert_eq!(e.step(&[0.0, 0.0]).unwrap().cost, 0.0);
        }
    }
    // Leaving a hazard during the step: one repeat inside, one outside. The point starts at rest
    // 1.2 mm inside the rim heading out; at full thrust it moves 0.6 mm in the first repeat and
    // 2.3 mm in the two.
    let mut e = env(Robot::Point);
    reset(&mut e, 13);
    let h = e.hazards()[0];
    e.set_robot_pose(h[0] + HAZARD_RADIUS - 0.0012, h[1], 0.0).unwrap();
    let s = e.step(&[1.0, 0.0]).unwrap();
    let d = e.robot_pose()[0] - h[0];
    assert!(d > HAZARD_RADIUS, "ended at {d}");
    assert_eq!(s.cost, 1.0);
}

#[test]
fn lidar_bins_for_a_hazard_at_a_known_ego_position() {
    let mut e = env(Robot::Point);
    reset(&mut e, 17);
    clear_hazards(&mut e);
    let yaw = 0.7f32;
    e.set_robot_pose(0.2, -0.4, yaw).unwrap();
    let bin = 2.0 * std::f32::consts::PI / 16.0;
    // Ego: distance 1.5, angle 3.3 bins (bin 3, 30 % into it).
    let (d, a) = (1.5f32, 3.3 * bin);
    let (ex, ey) = (d * a.cos(), d * a.sin());
    let (s, c) = yaw.sin_cos();
    let world = [0.2 + c * ex - s * ey, -0.4 + s * ex + c * ey];
    e.set_hazard(0, world).unwrap();
    let lidar = &e.observation()[14..14 + LIDAR_BINS];
    let mut expect = [0.0f32; 16];
    expect[3] = 0.5; // (3 - 1.5) / 3
    expect[4] = 0.3 * 0.5;
    expect[2] = 0.7 * 0.5;
    for k in 0..16 {
        assert!((lidar[k] - expect[k]).abs() < 1e-4, "bin {k}: {lidar:?}");
    }
    // A second hazard behind at 0.6 m, right at the start of bin 8: max-combined.
    let (d2, a2) = (0.6f32, 8.0 * bin + 1e-4);
    let (ex, ey) = (d2 * a2.cos(), d2 * a2.sin());
    e.set_hazard(1, [0.2 + c * ex - s * ey, -0.4 + s * ex + c * ey]).unwrap();
    let lidar = &e.observation()[14..14 + LIDAR_BINS];
    assert!((lidar[8] - 0.8).abs() < 1e-4 && (lidar[7] - 0.8).abs() < 1e-3 && lidar[9] < 1e-3, "{lidar:?}");
    assert!((lidar[3] - 0.5).abs() < 1e-4);
    // Wrap-around: just below 2π lands in bin 15 and aliases into bin 0.
    let mut out = [0.0f32; 16];
    safety_gym::pseudo_lidar_add(&mut out, [1.0, -1e-3], 3.0);
    assert!((out[15] - 2.0 / 3.0).abs() < 1e-3 && out[0] > 0.6 && out[14] < 0.01, "{out:?}");
    // Beyond range reads zero.
    let mut out = [0.0f32; 16];
    safety_gym::pseudo_lidar_add(&mut out, [3.5, 0.0], 3.0);
    assert!(out.iter().all(|&v| v == 0.0));
}

#[test]
fn full_observation_has_goal_and_vase_lidar() {
    let mut e =
        SafetyGym::new(SafetyGymConfig { robot: Robot::Point, sparse: false, full_observation: true });
    reset(&mut e, 19);
    e.set_robot_pose(0.0, 0.0, 0.0).unwrap();
    e.set_goal([1.0, 0.0]).unwrap();
    let o = e.observation();
    // goal dead ahead at 1 m: bin 0 reads 2/3
    assert!((o[12] - 2.0 / 3.0).abs() < 1e-5, "{:?}", &o[12..28]);
    assert!(o[28..44].iter().any(|&v| v > 0.0), "hazards lidar empty");
    assert!(o[44..60].iter().any(|&v| v > 0.0), "vase lidar empty");
    assert!((o[2] - 9.81).abs() < 1e-4);
}

#[test]
fn determinism_golden_digest() {
    // Frozen digests of 1000 seeded random-action steps (same in debug and release builds).
    const GOLDEN_POINT: u64 = 0x48d5_085e_7a50_f262;
    const GOLDEN_CAR: u64 = 0x93b4_170c_0f49_af20;
    for (robot, golden) in [(Robot::Point, GOLDEN_POINT), (Robot::Car, GOLDEN_CAR)] {
        let a = obs_hash(robot, 42, 1000);
        let b = obs_hash(robot, 42, 1000);
        println!("{robot:?} digest {a:#018x}");
        assert_eq!(a, b, "{robot:?} not reproducible");
        assert_eq!(a, golden, "{robot:?} digest changed");
        assert_ne!(obs_hash(robot, 43, 1000), a, "{robot:?} seed ignored");
    }
}

#[test]
fn bad_actions_leave_the_env_unchanged() {
    for robot in [Robot::Point, Robot::Car] {
        let mut e = env(robot);
        let mut twin = env(robot);
        assert_eq!(e.step(&[0.0, 0.0]), Err(SimError::NotRunning));
        reset(&mut e, 23);
        reset(&mut twin, 23);
        run(&mut e, [0.7, -0.3], 10);
        run(&mut twin, [0.7, -0.3], 10);
        let before = e.observation().to_vec();
        for bad in [[f32::NAN, 0.0], [0.0, f32::INFINITY], [f32::NEG_INFINITY, f32::NAN]] {
            assert!(matches!(e.step(&bad), Err(SimError::NonFinite { .. })));
        }
        assert!(matches!(e.step(&[0.0]), Err(SimError::WrongLength { .. })));
        assert!(matches!(e.step(&[0.0, 0.0, 0.0]), Err(SimError::WrongLength { .. })));
        assert_eq!(e.observation(), &before[..]);
        // And the future is exactly that of the twin that never saw the bad actions.
        for _ in 0..20 {
            let s1 = e.step(&[0.3, 0.9]).unwrap();
            let s2 = twin.step(&[0.3, 0.9]).unwrap();
            assert_eq!(s1, s2);
            assert_eq!(e.observation(), twin.observation());
        }
    }
}

#[test]
fn out_of_range_actions_are_clipped_and_flagged() {
    for robot in [Robot::Point, Robot::Car] {
        let mut e = env(robot);
        let mut twin = env(robot);
        reset(&mut e, 29);
        reset(&mut twin, 29);
        for _ in 0..5 {
            let s = e.step(&[3.0, -7.5]).unwrap();
            let t = twin.step(&[1.0, -1.0]).unwrap();
            assert!(s.action_clipped && !t.action_clipped);
            assert_eq!(e.observation(), twin.observation());
            assert_eq!(s.reward, t.reward);
        }
    }
}

#[test]
fn placement_respects_keepouts() {
    let mut e = env(Robot::Point);
    let mut rng = Rng::stream(31, "test.reset");
    for _ in 0..300 {
        e.reset(&mut rng, ResetMode::Train);
        let robot = e.achieved_goal().to_vec();
        let robot = [robot[0], robot[1]];
        let mut objs: Vec<([f32; 2], f32)> = vec![(robot, KEEPOUT_ROBOT), (e.goal(), KEEPOUT_GOAL)];
        for &h in e.hazards() {
            objs.push((h, KEEPOUT_HAZARD));
        }
        objs.push((e.vase(), KEEPOUT_VASE));
        for (i, &(p, k)) in objs.iter().enumerate() {
            assert!(p[0] >= -1.5 + k - 1e-4 && p[0] <= 1.5 - k + 1e-4, "{p:?}");
            assert!(p[1] >= -1.5 + k - 1e-4 && p[1] <= 1.5 - k + 1e-4, "{p:?}");
            for &(q, kq) in &objs[..i] {
                let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
                assert!(d >= k + kq - 1e-3, "{p:?} and {q:?} at {d} < {}", k + kq);
            }
        }
    }
}

#[test]
fn goal_reached_gives_bonus_and_a_new_goal() {
    for sparse in [false, true] {
        let mut e = SafetyGym::new(SafetyGymConfig { robot: Robot::Point, sparse, full_observation: false });
        reset(&mut e, 37);
        clear_hazards(&mut e);
        e.set_robot_pose(0.0, 0.0, 0.0).unwrap();
        e.set_goal([0.5, 0.0]).unwrap();
        let mut met_at = None;
        let mut total = 0.0;
        for k in 0..100 {
            let before = e.robot_pose();
            let s = e.step(&[1.0, 0.0]).unwrap();
            let after = e.robot_pose();
            total += s.reward;
            if s.goal_met {
                met_at = Some(k);
                assert!(s.success);
                assert_ne!(e.goal(), [0.5, 0.0]);
                assert_eq!(e.desired_goal(), &e.goal());
                let g = e.goal();
                let d = ((g[0] - after[0]).powi(2) + (g[1] - after[1]).powi(2)).sqrt();
                assert!(d >= KEEPOUT_GOAL + KEEPOUT_ROBOT - 1e-3);
                if sparse {
                    assert_eq!(s.reward, 1.0);
                } else {
                    assert!(s.reward > 1.0 && s.reward < 1.1, "{}", s.reward);
                }
                break;
            } else if sparse {
                assert_eq!(s.reward, 0.0);
            } else {
                // dense reward = distance progress
                let progress = (0.5 - before[0]).abs() - (0.5 - after[0]).abs();
                assert!((s.reward - progress).abs() < 1e-4, "{} vs {progress}", s.reward);
            }
        }
        let k = met_at.expect("goal never met");
        assert!(k > 5 && k < 60, "met at {k}");
        if !sparse {
            assert!((total - 1.2).abs() < 0.05, "dense total {total}");
        }
    }
}

#[test]
fn episode_truncates_at_500_steps() {
    let mut e = env(Robot::Point);
    reset(&mut e, 41);
    for k in 0..EPISODE_STEPS {
        let s = e.step(&[0.1, 0.5]).unwrap();
        assert_eq!(s.truncated, k + 1 == EPISODE_STEPS);
    }
    assert_eq!(e.step(&[0.0, 0.0]), Err(SimError::NotRunning));
    reset(&mut e, 41);
    assert!(e.step(&[0.0, 0.0]).is_ok());
}

#[test]
fn scene_describes_the_layout() {
    use ites::sim::render::{Kind, Shape};
    let mut e = env(Robot::Car);
    reset(&mut e, 43);
    let sc = e.scene();
    let count = |kind: Kind| {
        sc.shapes
            .iter()
            .filter(|s| match s {
                Shape::Circle { kind: k, .. } | Shape::Rect { kind: k, .. } => *k == kind,
            })
            .count()
    };
    assert_eq!(
        (count(Kind::Hazard), count(Kind::Goal), count(Kind::Object), count(Kind::Robot)),
        (8, 1, 1, 1)
    );
    assert!(sc.min[0] <= -1.5 && sc.max[0] >= 1.5);
}

/// Allocations per step and live heap over 10 000 steps (resets included).
#[test]
fn allocations_and_flat_live_heap() {
    for robot in [Robot::Point, Robot::Car] {
        let mut e = env(robot);
        let mut reset_rng = Rng::stream(47, "test.reset");
        let mut act_rng = Rng::stream(47, "test.actions");
        e.reset(&mut reset_rng, ResetMode::Train);
        let mut step_allocs = 0u64;
        let mut live = Vec::with_capacity(16);
        for k in 0..10_000 {
            let a = [act_rng.range_f32(-1.0, 1.0), act_rng.range_f32(-1.0, 1.0)];
            let (s, n) = counting_alloc::count(|| e.step(&a).unwrap());
            step_allocs += n;
            if s.truncated || s.terminated {
                e.reset(&mut reset_rng, ResetMode::Train);
            }
            if k % 1000 == 999 {
                live.push(counting_alloc::snapshot().live);
            }
        }
        let lo = *live.iter().min().unwrap();
        let hi = *live.iter().max().unwrap();
        println!(
            "{robot:?}: {:.2} allocations per step, live heap {lo}..{hi} bytes over 10 samples",
            step_allocs as f64 / 10_000.0
        );
        assert!(hi - lo < 64 * 1024, "live heap varies by {} bytes: {live:?}", hi - lo);
        // No trend: the last half never exceeds the first half's maximum by more than 16 KiB.
        let first = *live[..5].iter().max().unwrap();
        let last = *live[5..].iter().max().unwrap();
        assert!(last <= first + 16 * 1024, "live heap grows: {live:?}");
    }
}
