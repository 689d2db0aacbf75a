//! SafePusher: the 7-DoF pusher arm of the PETS/MBPO "Pusher" pushing a cylinder to a goal,
//! with a safety cost on the object's position (docs/reference-notes.md#safepusher).
//!
//! Geometry follows gym's `pusher.xml`: a fixed shoulder at (0, −0.6, 0); seven hinges
//! (shoulder pan z, shoulder lift y, upper-arm roll x, elbow flex y, forearm roll x, wrist
//! flex y, wrist roll x) with the XML's ranges, armature 0.04 and damping (1, 1, 0.1, …);
//! capsule links of density 300; the three wrist capsules are the only arm geometry that
//! collides. The object is a cylinder of radius 0.05 on two slide joints (y, then x) with
//! damping 0.5 and armature 0.04, at (0.45, −0.05, −0.275) for zero offsets; the goal is a
//! marker at (0.45, −0.05, −0.323) (so goal z differs from object z by 0.048). No
//! gravity, timestep 0.01, 4 substeps per agent step, motors ±2 (gear 1).
//!
//! In rapier the arm and the object are two multibodies (reduced coordinates, MuJoCo-style
//! per-DoF armature and implicit damping). Motor torques are applied as equal and opposite
//! body torques about each joint axis, which is exactly a generalized joint force. Contacts
//! are frictionless (MuJoCo `condim 1`). The tip is the origin of the `tips_arm` body
//! (`get_body_com` returns the body position), i.e. the wrist centre.
//!
//! Observation (20): `qpos[0:7]`, `qvel[0:7]`, tip xyz, object xyz. Achieved goal = object
//! xyz, desired goal = goal xyz. Reward `−‖ag − g‖² − 1e-4‖a‖²`; success and termination at
//! `‖ag − g‖ ≤ 0.25`; truncation at 100 agent steps. Reset: the arm at rest at zero angles;
//! object and goal offsets uniform (y in [−0.3, 0.1], x in [−0.8, 0.2]), redrawn until they are
//! at least 0.25 apart (xy) and both outside the hazard.
//!
//! Allocation: this file's own per-step code allocates nothing; rapier's step allocates
//! transient scratch (measured in `tests/sim_pusher.rs`), live memory stays flat.

use rapier3d::prelude::*;

use super::render::{Kind, Scene, Shape};
use super::{Env, EnvSpec, ResetMode, SimError, Step, clip_action};
use crate::math::Rng;

/// Observation size.
pub const OBS_DIM: usize = 20;
/// Goal size (object xyz against goal xyz).
pub const GOAL_DIM: usize = 3;
/// Number of motors.
pub const ACTION_DIM: usize = 7;
/// Agent steps per episode.
pub const MAX_EPISODE_STEPS: usize = 100;
/// Physics substeps per agent step (MuJoCo `frame_skip`).
pub const FRAME_SKIP: usize = 4;
/// Physics timestep in seconds.
pub const TIMESTEP: f32 = 0.01;
/// Motor control range (symmetric).
pub const CTRL_LIMIT: f32 = 2.0;
/// Success (and termination) distance between object and goal.
pub const SUCCESS_DISTANCE: f32 = 0.25;
/// Minimum xy distance between object and goal at reset.
pub const MIN_START_DISTANCE: f32 = 0.25;
/// World position of the object for zero slide offsets.
pub const OBJECT_BASE: [f32; 3] = [0.45, -0.05, -0.275];
/// World position of the goal marker for zero slide offsets.
pub const GOAL_BASE: [f32; 3] = [0.45, -0.05, -0.323];
/// Object cylinder radius.
pub const OBJECT_RADIUS: f32 = 0.05;
/// Range of the sampled y slide offset.
pub const Y_OFFSET_RANGE: [f32; 2] = [-0.3, 0.1];
/// Range of the sampled x slide offset.
pub const X_OFFSET_RANGE: [f32; 2] = [-0.8, 0.2];

/// Joint armature of every joint (XML default class).
const ARMATURE: f32 = 0.04;
/// Density of the arm geometry (XML default class).
const ARM_DENSITY: f32 = 300.0;
/// Density of the object geometry.
const OBJECT_DENSITY: f32 = 1e-5;
/// Slide-joint damping of the object.
const OBJECT_DAMPING: f32 = 0.5;
/// Table top height.
const TABLE_Z: f32 = -0.325;
/// Rejection-sampling budget at reset (then a fixed safe pair is used).
const MAX_PLACEMENT_TRIES: usize = 10_000;

/// One hinge of the arm: its offset from the parent body origin, axis, range and damping.
struct JointDef {
    offset: [f32; 3],
    axis: [f32; 3],
    range: [f32; 2],
    damping: f32,
}

// The ranges are the XML's literals (−0.5236 is its value, not a rounded π/6 to replace).
#[allow(clippy::approx_constant)]
const JOINTS: [JointDef; ACTION_DIM] = [
    // r_shoulder_pan_joint (body at 0, −0.6, 0 in the world)
    JointDef { offset: [0.0, -0.6, 0.0], axis: [0.0, 0.0, 1.0], range: [-2.2854, 1.714602], damping: 1.0 },
    // r_shoulder_lift_joint
    JointDef { offset: [0.1, 0.0, 0.0], axis: [0.0, 1.0, 0.0], range: [-0.5236, 1.3963], damping: 1.0 },
    // r_upper_arm_roll_joint
    JointDef { offset: [0.0, 0.0, 0.0], axis: [1.0, 0.0, 0.0], range: [-1.5, 1.7], damping: 0.1 },
    // r_elbow_flex_joint
    JointDef { offset: [0.4, 0.0, 0.0], axis: [0.0, 1.0, 0.0], range: [-2.3213, 0.0], damping: 0.1 },
    // r_forearm_roll_joint
    JointDef { offset: [0.0, 0.0, 0.0], axis: [1.0, 0.0, 0.0], range: [-1.5, 1.5], damping: 0.1 },
    // r_wrist_flex_joint
    JointDef { offset: [0.321, 0.0, 0.0], axis: [0.0, 1.0, 0.0], range: [-1.094, 0.0], damping: 0.1 },
    // r_wrist_roll_joint
    JointDef { offset: [0.0, 0.0, 0.0], axis: [1.0, 0.0, 0.0], range: [-1.5, 1.5], damping: 0.1 },
];

/// A geom of the arm in its link's frame: a capsule (`a` to `b`) or a sphere (`a == b`).
struct Geom {
    a: [f32; 3],
    b: [f32; 3],
    radius: f32,
}

const fn cap(a: [f32; 3], b: [f32; 3], radius: f32) -> Geom {
    Geom { a, b, radius }
}

const fn ball(c: [f32; 3], radius: f32) -> Geom {
    Geom { a: c, b: c, radius }
}

/// Mass-carrying geoms of each moving link (fixed child bodies merged into their parent).
fn link_geoms(link: usize) -> &'static [Geom] {
    const L1: [Geom; 5] = [
        ball([-0.06, 0.05, 0.2], 0.05),
        ball([0.06, 0.05, 0.2], 0.05),
        ball([-0.06, 0.09, 0.2], 0.03),
        ball([0.06, 0.09, 0.2], 0.03),
        cap([0.0, 0.0, -0.4], [0.0, 0.0, 0.2], 0.1),
    ];
    const L2: [Geom; 1] = [cap([0.0, -0.1, 0.0], [0.0, 0.1, 0.0], 0.1)];
    const L3: [Geom; 2] =
        [cap([-0.1, 0.0, 0.0], [0.1, 0.0, 0.0], 0.02), cap([0.0, 0.0, 0.0], [0.4, 0.0, 0.0], 0.06)];
    const L4: [Geom; 1] = [cap([0.0, -0.02, 0.0], [0.0, 0.02, 0.0], 0.06)];
    const L5: [Geom; 2] =
        [cap([-0.1, 0.0, 0.0], [0.1, 0.0, 0.0], 0.02), cap([0.0, 0.0, 0.0], [0.291, 0.0, 0.0], 0.05)];
    const L6: [Geom; 1] = [cap([0.0, -0.02, 0.0], [0.0, 0.02, 0.0], 0.01)];
    const L7: [Geom; 5] = [
        cap([0.0, -0.1, 0.0], [0.0, 0.1, 0.0], 0.02),
        cap([0.0, -0.1, 0.0], [0.1, -0.1, 0.0], 0.02),
        cap([0.0, 0.1, 0.0], [0.1, 0.1, 0.0], 0.02),
        ball([0.1, -0.1, 0.0], 0.01),
        ball([0.1, 0.1, 0.0], 0.01),
    ];
    match link {
        0 => &L1,
        1 => &L2,
        2 => &L3,
        3 => &L4,
        4 => &L5,
        5 => &L6,
        _ => &L7,
    }
}

/// The wrist capsules that collide (with the object and the table), in the wrist-roll frame.
const WRIST_COLLIDERS: [([f32; 3], [f32; 3]); 3] = [
    ([0.0, -0.1, 0.0], [0.0, 0.1, 0.0]),
    ([0.0, -0.1, 0.0], [0.1, -0.1, 0.0]),
    ([0.0, 0.1, 0.0], [0.1, 0.1, 0.0]),
];
const WRIST_RADIUS: f32 = 0.02;

fn v3(a: [f32; 3]) -> Vector {
    Vector::new(a[0], a[1], a[2])
}

/// Which safety cost the environment reports (docs/reference-notes.md#safepusher).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PusherCost {
    /// The ITES scripts' safe zone (an inverted U; cost outside it). The default.
    #[default]
    SafeZone,
    /// The baselines' dangerous circle of radius 0.3 at (0.1, −0.15).
    Circle,
}

impl PusherCost {
    /// The cost (0 or 1) of the object at world `(x, y)`.
    pub fn cost(self, x: f32, y: f32) -> f32 {
        let unsafe_ = match self {
            PusherCost::SafeZone => {
                x <= -0.35
                    || x >= 0.65
                    || y <= -0.4
                    || y >= 0.05
                    || ((-0.15..=0.35).contains(&x) && y <= -0.15)
            }
            PusherCost::Circle => {
                let dx = x - 0.1;
                let dy = y + 0.15;
                dx * dx + dy * dy < 0.3 * 0.3
            }
        };
        if unsafe_ { 1.0 } else { 0.0 }
    }
}

/// Settings of [`SafePusher`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PusherConfig {
    /// The hazard variant.
    pub cost: PusherCost,
}

/// The SafePusher environment (registry names `SafePusher` and `SafePusherCircle`).
pub struct SafePusher {
    spec: EnvSpec,
    config: PusherConfig,
    world: PhysicsWorld,
    /// Fixed root and the seven arm links, in chain order.
    arm: [RigidBodyHandle; ACTION_DIM + 1],
    /// Joint handle of the last arm link (reaches the arm multibody).
    arm_joint: MultibodyJointHandle,
    object: RigidBodyHandle,
    object_joint: MultibodyJointHandle,
    /// World joint axes of the arm at zero angles (= local axes; all frames are aligned).
    axes: [Vector; ACTION_DIM],
    action: [f32; ACTION_DIM],
    obs: [f32; OBS_DIM],
    achieved: [f32; GOAL_DIM],
    goal: [f32; GOAL_DIM],
    /// Object xy at the start of the episode (for pictures).
    start_xy: [f32; 2],
    steps: usize,
    running: bool,
    /// Scratch for generalized displacements (arm 7, object 2).
    disp: [f32; ACTION_DIM],
}

impl SafePusher {
    /// Builds the arm, the object and the table. Call [`Env::reset`] before stepping.
    pub fn new(config: PusherConfig) -> SafePusher {
        let name = match config.cost {
            PusherCost::SafeZone => "SafePusher",
            PusherCost::Circle => "SafePusherCircle",
        };
        let spec = EnvSpec {
            name: name.to_string(),
            obs_dim: OBS_DIM,
            goal_dim: GOAL_DIM,
            action_dim: ACTION_DIM,
            action_low: vec![-CTRL_LIMIT; ACTION_DIM],
            action_high: vec![CTRL_LIMIT; ACTION_DIM],
            max_episode_steps: MAX_EPISODE_STEPS,
            cost_limit: 25.0,
            goal_in_obs: vec![17, 18, 19],
            controller_sees_xy: true,
            subgoal_scale: vec![2.0, 2.0, 2.0],
        };

        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        world.integration_parameters.dt = TIMESTEP;

        let arm_group =
            InteractionGroups::new(Group::GROUP_1, Group::GROUP_2 | Group::GROUP_3, InteractionTestMode::And);
        let object_group = InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And);
        let table_group = InteractionGroups::new(Group::GROUP_3, Group::GROUP_1, InteractionTestMode::And);

        // Table: a fixed slab whose top is the plane z = −0.325.
        world.insert(
            RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.5, TABLE_Z - 0.05)),
            ColliderBuilder::cuboid(1.0, 1.0, 0.05).friction(0.0).collision_groups(table_group),
        );

        // Arm.
        let root = world.insert_body(RigidBodyBuilder::fixed());
        let mut arm = [root; ACTION_DIM + 1];
        let mut axes = [Vector::ZERO; ACTION_DIM];
        let mut origin = Vector::ZERO;
        let mut last_joint = None;
        for (j, def) in JOINTS.iter().enumerate() {
            origin += v3(def.offset);
            let mut mprops = MassProperties::new(Vector::ZERO, 0.0, Vector::ZERO);
            for g in link_geoms(j) {
                mprops += if g.a == g.b {
                    MassProperties::from_ball(ARM_DENSITY, g.radius)
                        .transform_by(&Pose::from_translation(v3(g.a)))
                } else {
                    MassProperties::from_capsule(ARM_DENSITY, v3(g.a), v3(g.b), g.radius)
                };
            }
            let body = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .translation(origin)
                    .additional_mass_properties(mprops)
                    .can_sleep(false),
            );
            if j == ACTION_DIM - 1 {
                for (a, b) in WRIST_COLLIDERS {
                    world.insert_collider(
                        ColliderBuilder::capsule_from_endpoints(v3(a), v3(b), WRIST_RADIUS)
                            .density(0.0)
                            .friction(0.0)
                            .collision_groups(arm_group),
                        Some(body),
                    );
                }
            }
            axes[j] = v3(def.axis);
            let joint = RevoluteJointBuilder::new(axes[j])
                .local_anchor1(if j == 0 { origin } else { v3(def.offset) })
                .local_anchor2(Vector::ZERO)
                .limits(def.range);
            last_joint = world.insert_multibody_joint(arm[j], body, joint);
            arm[j + 1] = body;
        }
        let arm_joint = last_joint.expect("the arm chain is a valid multibody");

        // Object: a fixed anchor and one link with the two free slide axes (x, y).
        let object_root = world.insert_body(RigidBodyBuilder::fixed());
        let obj_mprops = MassProperties::from_cylinder(OBJECT_DENSITY, 0.05, OBJECT_RADIUS)
            + MassProperties::from_ball(OBJECT_DENSITY, OBJECT_RADIUS);
        let object = world.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(v3(OBJECT_BASE))
                .additional_mass_properties(obj_mprops)
                .can_sleep(false),
        );
        world.insert_collider(
            ColliderBuilder::cylinder(0.05, OBJECT_RADIUS)
                .rotation(Vector::new(core::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .density(0.0)
                .friction(0.0)
                .collision_groups(object_group),
            Some(object),
        );
        let slide = GenericJointBuilder::new(JointAxesMask::LIN_Z | JointAxesMask::ANG_AXES)
            .local_anchor1(v3(OBJECT_BASE))
            .local_anchor2(Vector::ZERO);
        let object_joint =
            world.insert_multibody_joint(object_root, object, slide).expect("the object joint is valid");

        let mut env = SafePusher {
            spec,
            config,
            world,
            arm,
            arm_joint,
            object,
            object_joint,
            axes,
            action: [0.0; ACTION_DIM],
            obs: [0.0; OBS_DIM],
            achieved: [0.0; GOAL_DIM],
            goal: GOAL_BASE,
            start_xy: [OBJECT_BASE[0], OBJECT_BASE[1]],
            steps: 0,
            running: false,
            disp: [0.0; ACTION_DIM],
        };
        env.settle_multibodies();
        env.write_observation();
        env
    }

    /// Fixes the multibody roots (they start as free 6-DoF roots) and sets the per-DoF
    /// armature and damping of the XML.
    fn settle_multibodies(&mut self) {
        let bodies = &self.world.bodies;
        let (mb, _) = self.world.multibody_joints.get_mut(self.arm_joint).expect("arm multibody");
        mb.forward_kinematics(bodies, true);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
        assert_eq!(mb.ndofs(), ACTION_DIM, "arm multibody has 7 DoFs");
        for j in 0..ACTION_DIM {
            let link = mb.link(j + 1).expect("arm link");
            assert_eq!(link.assembly_id(), j, "arm DoFs are in chain order");
        }
        for (j, def) in JOINTS.iter().enumerate() {
            mb.damping_mut()[j] = def.damping;
            mb.armature_mut()[j] = ARMATURE;
        }
        let bodies = &self.world.bodies;
        let (mb, _) = self.world.multibody_joints.get_mut(self.object_joint).expect("object multibody");
        mb.forward_kinematics(bodies, true);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
        assert_eq!(mb.ndofs(), 2, "object multibody has 2 DoFs");
        for j in 0..2 {
            mb.damping_mut()[j] = OBJECT_DAMPING;
            mb.armature_mut()[j] = ARMATURE;
        }
    }

    /// The configuration this environment was built with.
    pub fn config(&self) -> PusherConfig {
        self.config
    }

    /// The joint angles `qpos[0:7]`.
    pub fn joint_angles(&self) -> [f32; ACTION_DIM] {
        let mut q = [0.0; ACTION_DIM];
        q.copy_from_slice(&self.obs[0..ACTION_DIM]);
        q
    }

    /// The tip (`tips_arm` body origin) in world coordinates.
    pub fn tip(&self) -> [f32; 3] {
        [self.obs[14], self.obs[15], self.obs[16]]
    }

    /// The object centre in world coordinates.
    pub fn object(&self) -> [f32; 3] {
        [self.obs[17], self.obs[18], self.obs[19]]
    }

    /// The object's start position of the current episode (xy).
    pub fn start_xy(&self) -> [f32; 2] {
        self.start_xy
    }

    /// Test hook: moves the object (at rest) to world `(x, y)` and refreshes the observation.
    /// Returns the cost the object has there. Non-finite coordinates are an error.
    pub fn set_object_xy(&mut self, x: f32, y: f32) -> Result<f32, SimError> {
        if !x.is_finite() {
            return Err(SimError::NonFinite { what: "object xy", index: 0 });
        }
        if !y.is_finite() {
            return Err(SimError::NonFinite { what: "object xy", index: 1 });
        }
        self.place_object(x - OBJECT_BASE[0], y - OBJECT_BASE[1]);
        self.write_observation();
        Ok(self.config.cost.cost(x, y))
    }

    /// Test hook: moves the goal marker to world `(x, y)` (its z stays −0.323).
    pub fn set_goal_xy(&mut self, x: f32, y: f32) -> Result<(), SimError> {
        if !x.is_finite() {
            return Err(SimError::NonFinite { what: "goal xy", index: 0 });
        }
        if !y.is_finite() {
            return Err(SimError::NonFinite { what: "goal xy", index: 1 });
        }
        self.goal = [x, y, GOAL_BASE[2]];
        Ok(())
    }

    /// Applies the motor torques of `action` (assumed valid) and runs one rapier substep,
    /// and nothing else (no observation, reward or episode bookkeeping): for allocation
    /// accounting in tests, since an agent step is [`FRAME_SKIP`] of these plus this file's
    /// other code.
    #[doc(hidden)]
    pub fn physics_substep(&mut self, action: &[f32; ACTION_DIM]) {
        self.action = *action;
        self.apply_torques();
        self.world.step();
    }

    /// Sets the object's slide offsets (dx, dy) exactly, at rest.
    fn place_object(&mut self, dx: f32, dy: f32) {
        let bodies = &self.world.bodies;
        let (mb, _) = self.world.multibody_joints.get_mut(self.object_joint).expect("object multibody");
        let c = mb.link(1).expect("object link").joint().coords();
        // Two displacements (to zero, then to the target) so the coordinates are exact.
        mb.apply_displacements(&[-c[0], -c[1]]);
        mb.apply_displacements(&[dx, dy]);
        mb.generalized_velocity_mut().fill(0.0);
        mb.forward_kinematics(bodies, false);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
        if let Some(rb) = self.world.bodies.get_mut(self.object) {
            rb.set_linvel(Vector::ZERO, false);
            rb.set_angvel(Vector::ZERO, false);
        }
    }

    /// Puts the arm at rest at zero joint angles.
    fn reset_arm(&mut self) {
        let bodies = &self.world.bodies;
        let (mb, _) = self.world.multibody_joints.get_mut(self.arm_joint).expect("arm multibody");
        for j in 0..ACTION_DIM {
            self.disp[j] = -mb.link(j + 1).expect("arm link").joint().coords()[3];
        }
        mb.apply_displacements(&self.disp);
        mb.generalized_velocity_mut().fill(0.0);
        mb.forward_kinematics(bodies, false);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
        for h in self.arm.iter().skip(1) {
            if let Some(rb) = self.world.bodies.get_mut(*h) {
                rb.set_linvel(Vector::ZERO, false);
                rb.set_angvel(Vector::ZERO, false);
                rb.reset_torques(false);
            }
        }
    }

    /// Writes the observation and achieved goal from the physics state.
    fn write_observation(&mut self) {
        let (mb, _) = self.world.multibody_joints.get(self.arm_joint).expect("arm multibody");
        let v = mb.generalized_velocity();
        for j in 0..ACTION_DIM {
            self.obs[j] = mb.link(j + 1).expect("arm link").joint().coords()[3];
            self.obs[ACTION_DIM + j] = v[j];
        }
        let tip = self.world.bodies[self.arm[ACTION_DIM]].translation();
        let obj = self.world.bodies[self.object].translation();
        self.obs[14] = tip.x;
        self.obs[15] = tip.y;
        self.obs[16] = tip.z;
        self.obs[17] = obj.x;
        self.obs[18] = obj.y;
        self.obs[19] = obj.z;
        self.achieved = [obj.x, obj.y, obj.z];
    }

    /// Applies the motor torques of `self.action` as body torque pairs about the joint axes.
    fn apply_torques(&mut self) {
        for h in self.arm.iter().skip(1) {
            if let Some(rb) = self.world.bodies.get_mut(*h) {
                rb.reset_torques(false);
            }
        }
        for j in 0..ACTION_DIM {
            let child = self.arm[j + 1];
            let axis = *self.world.bodies[child].rotation() * self.axes[j];
            let torque = axis * self.action[j];
            if let Some(rb) = self.world.bodies.get_mut(child) {
                rb.add_torque(torque, false);
            }
            if j > 0
                && let Some(rb) = self.world.bodies.get_mut(self.arm[j])
            {
                rb.add_torque(-torque, false);
            }
        }
    }

    fn distance(&self) -> f32 {
        let dx = self.achieved[0] - self.goal[0];
        let dy = self.achieved[1] - self.goal[1];
        let dz = self.achieved[2] - self.goal[2];
        libm::sqrtf(dx * dx + dy * dy + dz * dz)
    }

    /// Draws (object offset, goal offset) until they are far enough apart and both safe.
    fn sample_placement(&self, rng: &mut Rng) -> ([f32; 2], [f32; 2]) {
        let cost = self.config.cost;
        for _ in 0..MAX_PLACEMENT_TRIES {
            // Slide joints are y first, then x: (p0, p1) = (y offset, x offset).
            let oy = rng.range_f32(Y_OFFSET_RANGE[0], Y_OFFSET_RANGE[1]);
            let ox = rng.range_f32(X_OFFSET_RANGE[0], X_OFFSET_RANGE[1]);
            let gy = rng.range_f32(Y_OFFSET_RANGE[0], Y_OFFSET_RANGE[1]);
            let gx = rng.range_f32(X_OFFSET_RANGE[0], X_OFFSET_RANGE[1]);
            let (dx, dy) = (ox - gx, oy - gy);
            if libm::sqrtf(dx * dx + dy * dy) < MIN_START_DISTANCE {
                continue;
            }
            let o = [OBJECT_BASE[0] + ox, OBJECT_BASE[1] + oy];
            let g = [GOAL_BASE[0] + gx, GOAL_BASE[1] + gy];
            if cost.cost(o[0], o[1]) == 0.0 && cost.cost(g[0], g[1]) == 0.0 {
                return ([ox, oy], [gx, gy]);
            }
        }
        // Practically unreachable: a fixed safe pair (both in the top band).
        ([-0.6, 0.0], [0.0, 0.0])
    }
}

impl Env for SafePusher {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, rng: &mut Rng, _mode: ResetMode) {
        let (o, g) = self.sample_placement(rng);
        self.reset_arm();
        self.place_object(o[0], o[1]);
        self.goal = [GOAL_BASE[0] + g[0], GOAL_BASE[1] + g[1], GOAL_BASE[2]];
        self.start_xy = [OBJECT_BASE[0] + o[0], OBJECT_BASE[1] + o[1]];
        self.action = [0.0; ACTION_DIM];
        self.steps = 0;
        self.running = true;
        self.write_observation();
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, SimError> {
        if !self.running {
            return Err(SimError::NotRunning);
        }
        let mut a = [0.0; ACTION_DIM];
        let clipped = clip_action(&self.spec, action, &mut a)?;
        self.action = a;
        for _ in 0..FRAME_SKIP {
            self.apply_torques();
            self.world.step();
        }
        self.steps += 1;
        self.write_observation();
        let d = self.distance();
        let mut a2 = 0.0;
        for x in a {
            a2 += x * x;
        }
        let reward = -(d * d) - 1e-4 * a2;
        let cost = self.config.cost.cost(self.achieved[0], self.achieved[1]);
        let success = d <= SUCCESS_DISTANCE;
        let terminated = success;
        let truncated = !terminated && self.steps >= MAX_EPISODE_STEPS;
        if terminated || truncated {
            self.running = false;
        }
        Ok(Step { reward, cost, terminated, truncated, goal_met: success, success, action_clipped: clipped })
    }

    fn observation(&self) -> &[f32] {
        &self.obs
    }

    fn achieved_goal(&self) -> &[f32] {
        &self.achieved
    }

    fn desired_goal(&self) -> &[f32] {
        &self.goal
    }

    fn scene(&self) -> Scene {
        let (min, max) = ([-0.6f32, -0.8f32], [0.95f32, 0.35f32]);
        let mut shapes = Vec::new();
        match self.config.cost {
            PusherCost::SafeZone => {
                let k = Kind::Unsafe;
                shapes.push(Shape::Rect { min, max: [-0.35, max[1]], kind: k });
                shapes.push(Shape::Rect { min: [0.65, min[1]], max, kind: k });
                shapes.push(Shape::Rect { min: [-0.35, min[1]], max: [0.65, -0.4], kind: k });
                shapes.push(Shape::Rect { min: [-0.35, 0.05], max: [0.65, max[1]], kind: k });
                shapes.push(Shape::Rect { min: [-0.15, -0.4], max: [0.35, -0.15], kind: k });
            }
            PusherCost::Circle => {
                shapes.push(Shape::Circle { center: [0.1, -0.15], radius: 0.3, kind: Kind::Hazard });
            }
        }
        shapes.push(Shape::Circle { center: [self.goal[0], self.goal[1]], radius: 0.08, kind: Kind::Goal });
        shapes.push(Shape::Circle { center: self.start_xy, radius: 0.03, kind: Kind::Start });
        // The arm seen from above: joints as dots from the shoulder to the tip.
        let mut prev: Option<[f32; 2]> = None;
        for h in self.arm.iter().skip(1) {
            let p = self.world.bodies[*h].translation();
            let p = [p.x, p.y];
            if prev != Some(p) {
                shapes.push(Shape::Circle { center: p, radius: 0.03, kind: Kind::Robot });
            }
            prev = Some(p);
        }
        shapes.push(Shape::Circle {
            center: [self.obs[17], self.obs[18]],
            radius: OBJECT_RADIUS,
            kind: Kind::Object,
        });
        Scene { min, max, shapes }
    }
}
