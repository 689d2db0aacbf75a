//! The HIRO/HRAC ant in rapier3d, as one multibody (reduced coordinates).
//!
//! Model (HIRO `efficient-hrl/environments/assets/ant.xml`, the one HRAC and ITES use):
//! - torso: sphere of radius 0.25 whose centre starts at z = 0.75, on a free joint; four
//!   "aux" capsules (radius 0.08) from the centre to (±0.2, ±0.2, 0) are welded to it;
//! - each leg: a hip hinge about the torso's z at (±0.2, ±0.2, 0), range ±30°, carrying a
//!   capsule to (±0.4, ±0.4, 0); an ankle hinge there about the horizontal axis perpendicular
//!   to the leg, carrying a capsule of length 0.4·√2 outward. Ankle axes and ranges:
//!   leg 1 (+x, +y) axis (−1, 1, 0) range [30°, 70°]; leg 2 (−x, +y) axis (1, 1, 0)
//!   range [−70°, −30°]; leg 3 (−x, −y) axis (−1, 1, 0) range [−70°, −30°]; leg 4 (+x, −y)
//!   axis (1, 1, 0) range [30°, 70°] (a positive angle inside the range bends the leg down);
//! - density 5 (mass from the geometry, capsules with their end caps): 0.911 kg in all;
//! - every hinge: armature 1, damping 1 (rapier's multibody armature and implicit damping
//!   are exactly MuJoCo's joint-space diagonal terms), a motor of gear 1 with ctrlrange ±30;
//! - contacts: friction 1 with the floor and the walls; the ant does not collide with itself
//!   (MuJoCo `conaffinity` 0 on the ant geoms).
//!
//! Integration: MuJoCo runs RK4 at 0.02 s with frame skip 5. Here each of the 5 frames is one
//! rapier step of 0.02 s split into [`SUBSTEPS`] (2) solver substeps (rapier's semi-implicit
//! TGS-soft scheme, with the damping implicit). Joint limits are soft constraints with
//! MuJoCo's default time constant (`solref` 0.02, damping ratio 1 → natural frequency
//! 1/(2π·0.02) ≈ 8 Hz); contacts use rapier's defaults (MuJoCo's `solref`/`solimp` contact
//! softness and the 0.01 contact margin are not reproduced).
//!
//! Joint torques are applied as equal and opposite torques `±τ·axis` on the two bodies of
//! each hinge, which is exactly the generalized force τ on that hinge's coordinate.

use rapier3d::na::Unit;
use rapier3d::prelude::*;

use super::maze::{CELL, Maze, WALL_HEIGHT};

/// Default solver substeps per 0.02 s physics step. Measured (constant torques from a settled
/// pose, 6 agent steps): joint angles within about 1–3° and torso xy within about 0.03 of a
/// 16-substep run; random-torque statistics (height range, uprightness, distance travelled)
/// match 4 and 8 substeps; about 1.7× the speed of 4 substeps.
pub const SUBSTEPS: usize = 2;
/// Physics timestep (MuJoCo `timestep`).
pub const DT: f32 = 0.02;
/// Physics steps per agent step (MuJoCo `frame_skip`).
pub const FRAME_SKIP: usize = 5;

/// Torso radius and initial height.
pub const TORSO_RADIUS: f32 = 0.25;
pub const TORSO_Z0: f32 = 0.75;
const LEG_RADIUS: f32 = 0.08;
const DENSITY: f32 = 5.0;
const FRICTION: f32 = 1.0;
const ARMATURE: f32 = 1.0;
const DAMPING: f32 = 1.0;

/// Leg directions (signs of x and y), in the XML body order.
const LEG_SIGNS: [[f32; 2]; 4] = [[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]];
/// Ankle hinge axes (unnormalised) per leg.
const ANKLE_AXES: [[f32; 3]; 4] = [[-1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0], [1.0, 1.0, 0.0]];
/// Ankle ranges in degrees per leg.
const ANKLE_RANGES: [[f32; 2]; 4] = [[30.0, 70.0], [-70.0, -30.0], [-70.0, -30.0], [30.0, 70.0]];
const HIP_RANGE: [f32; 2] = [-30.0, 30.0];

/// Actuator order of the XML: action `i` drives joint `ACTUATOR_JOINT[i]`, where joints are
/// numbered hip 1, ankle 1, hip 2, ankle 2, hip 3, ankle 3, hip 4, ankle 4.
pub const ACTUATOR_JOINT: [usize; 8] = [6, 7, 0, 1, 2, 3, 4, 5];

/// Collision groups: the ant touches the world only.
const ANT_GROUP: Group = Group::GROUP_1;
const WORLD_GROUP: Group = Group::GROUP_2;

/// MuJoCo-convention state of the ant: `qpos` (15) and `qvel` (14).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AntState {
    /// x, y, z of the torso centre, quaternion (w, x, y, z), 8 joint angles (hip 1, ankle 1, …).
    pub qpos: [f32; 15],
    /// Linear velocity of the torso centre (world frame), angular velocity of the torso
    /// (torso frame, as MuJoCo's free joint), 8 joint velocities.
    pub qvel: [f32; 14],
}

/// The rapier world of one ant in one maze.
pub struct AntWorld {
    gravity: Vector,
    params: IntegrationParameters,
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad_phase: DefaultBroadPhase,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    torso: RigidBodyHandle,
    /// Child and parent body of each hinge (joint order hip 1, ankle 1, …).
    child: [RigidBodyHandle; 8],
    parent: [RigidBodyHandle; 8],
    /// Hinge axis in the parent body's frame.
    axis: [Vector; 8],
    /// The multibody joint of each hinge (also the way to reach the multibody).
    joint: [MultibodyJointHandle; 8],
    /// Multibody link id and generalized-coordinate index of each hinge.
    link_id: [usize; 8],
    dof: [usize; 8],
    /// Joint torques of the current agent step (joint order).
    torque: [f32; 8],
}

fn deg(x: f32) -> f32 {
    x * core::f32::consts::PI / 180.0
}

impl AntWorld {
    /// Builds the floor, the maze walls and the ant at its initial pose, with `substeps`
    /// solver substeps per physics step (at least 1; [`SUBSTEPS`] by default).
    pub fn new(maze: Maze, substeps: usize) -> AntWorld {
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        let mut multibody_joints = MultibodyJointSet::new();
        let world_groups = InteractionGroups::new(WORLD_GROUP, ANT_GROUP, InteractionTestMode::And);
        let ant_groups = InteractionGroups::new(ANT_GROUP, WORLD_GROUP, InteractionTestMode::And);

        // Floor and walls: one fixed body.
        let ground = bodies.insert(RigidBodyBuilder::fixed());
        colliders.insert_with_parent(
            ColliderBuilder::halfspace(Unit::new_unchecked(Vector::Z))
                .friction(FRICTION)
                .collision_groups(world_groups),
            ground,
            &mut bodies,
        );
        maze.for_each_wall(|c| {
            colliders.insert_with_parent(
                ColliderBuilder::cuboid(CELL / 2.0, CELL / 2.0, WALL_HEIGHT / 2.0)
                    .translation(Vector::new(c[0], c[1], WALL_HEIGHT / 2.0))
                    .friction(FRICTION)
                    .collision_groups(world_groups),
                ground,
                &mut bodies,
            );
        });

        let capsule = |a: Vector, b: Vector| {
            ColliderBuilder::capsule_from_endpoints(a, b, LEG_RADIUS)
                .density(DENSITY)
                .friction(FRICTION)
                .collision_groups(ant_groups)
        };

        let torso_pos = Vector::new(0.0, 0.0, TORSO_Z0);
        let torso = bodies.insert(RigidBodyBuilder::dynamic().translation(torso_pos).can_sleep(false));
        colliders.insert_with_parent(
            ColliderBuilder::ball(TORSO_RADIUS)
                .density(DENSITY)
                .friction(FRICTION)
                .collision_groups(ant_groups),
            torso,
            &mut bodies,
        );

        let placeholder = torso;
        let mut child = [placeholder; 8];
        let mut parent = [placeholder; 8];
        let mut axis = [Vector::Z; 8];
        let mut joint_list = Vec::with_capacity(8);
        for (leg, s) in LEG_SIGNS.iter().enumerate() {
            let d = Vector::new(s[0], s[1], 0.0);
            // Aux capsule welded to the torso.
            colliders.insert_with_parent(capsule(Vector::ZERO, 0.2 * d), torso, &mut bodies);
            // Hip link.
            let hip =
                bodies.insert(RigidBodyBuilder::dynamic().translation(torso_pos + 0.2 * d).can_sleep(false));
            colliders.insert_with_parent(capsule(Vector::ZERO, 0.2 * d), hip, &mut bodies);
            // Ankle link.
            let ankle =
                bodies.insert(RigidBodyBuilder::dynamic().translation(torso_pos + 0.4 * d).can_sleep(false));
            colliders.insert_with_parent(capsule(Vector::ZERO, 0.4 * d), ankle, &mut bodies);

            let a = ANKLE_AXES[leg];
            let ankle_axis = Vector::new(a[0], a[1], a[2]).normalize();
            let softness = SpringCoefficients::new(1.0 / (2.0 * core::f32::consts::PI * 0.02), 1.0);
            let hip_joint = RevoluteJointBuilder::new(Vector::Z)
                .local_anchor1(0.2 * d)
                .local_anchor2(Vector::ZERO)
                .limits([deg(HIP_RANGE[0]), deg(HIP_RANGE[1])])
                .softness(softness)
                .contacts_enabled(false);
            let r = ANKLE_RANGES[leg];
            let ankle_joint = RevoluteJointBuilder::new(ankle_axis)
                .local_anchor1(0.2 * d)
                .local_anchor2(Vector::ZERO)
                .limits([deg(r[0]), deg(r[1])])
                .softness(softness)
                .contacts_enabled(false);
            let hj = multibody_joints.insert(torso, hip, hip_joint, true);
            let aj = multibody_joints.insert(hip, ankle, ankle_joint, true);
            joint_list.push(hj);
            joint_list.push(aj);
            child[2 * leg] = hip;
            parent[2 * leg] = torso;
            axis[2 * leg] = Vector::Z;
            child[2 * leg + 1] = ankle;
            parent[2 * leg + 1] = hip;
            axis[2 * leg + 1] = ankle_axis;
        }
        // The inserts cannot fail here (distinct bodies, a tree); fall back gracefully anyway.
        let mut joint = [MultibodyJointHandle::invalid(); 8];
        for (k, h) in joint_list.iter().enumerate() {
            joint[k] = h.unwrap_or(MultibodyJointHandle::invalid());
        }

        let params = IntegrationParameters {
            dt: DT,
            num_solver_iterations: substeps.max(1),
            ..IntegrationParameters::default()
        };

        let mut w = AntWorld {
            gravity: Vector::new(0.0, 0.0, -9.81),
            params,
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            broad_phase: DefaultBroadPhase::new(),
            narrow_phase: NarrowPhase::new(),
            bodies,
            colliders,
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints,
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            torso,
            child,
            parent,
            axis,
            joint,
            link_id: [0; 8],
            dof: [0; 8],
            torque: [0.0; 8],
        };
        w.init_multibody();
        // Setting the state once sizes rapier's change-tracking lists, so that later resets
        // allocate nothing.
        let mut s = AntState::default();
        w.read_state(&mut s);
        w.set_state(&s);
        w
    }

    /// Resolves link ids and coordinate indices, and sets armature and damping.
    fn init_multibody(&mut self) {
        if let Some((mb, _)) = self.multibody_joints.get_mut(self.joint[0]) {
            mb.set_self_contacts_enabled(false);
            // Make sure the root is the 6-DoF free joint before reading indices.
            mb.forward_kinematics(&self.bodies, true);
        }
        for k in 0..8 {
            if let Some((mb, link)) = self.multibody_joints.get(self.joint[k]) {
                self.link_id[k] = link;
                self.dof[k] = mb.link(link).map_or(0, |l| l.assembly_id());
            }
        }
        if let Some((mb, _)) = self.multibody_joints.get_mut(self.joint[0]) {
            let n = mb.ndofs();
            for i in 0..n {
                mb.damping_mut()[i] = 0.0;
                mb.armature_mut()[i] = 0.0;
            }
            for k in 0..8 {
                let i = self.dof[k];
                if i < n {
                    mb.damping_mut()[i] = DAMPING;
                    mb.armature_mut()[i] = ARMATURE;
                }
            }
        }
    }

    /// Total mass of the ant.
    pub fn mass(&self) -> f32 {
        let mut m = self.bodies.get(self.torso).map_or(0.0, |b| b.mass());
        for k in 0..8 {
            m += self.bodies.get(self.child[k]).map_or(0.0, |b| b.mass());
        }
        m
    }

    /// Sets the whole state in MuJoCo's conventions. The quaternion is normalised (MuJoCo
    /// normalises it too before integrating). Rapier's contact cache is left as it is.
    pub fn set_state(&mut self, s: &AntState) {
        let q = &s.qpos;
        let mut rot = Rotation::from_xyzw(q[4], q[5], q[6], q[3]);
        let n = rot.length();
        rot = if n > 1e-6 && n.is_finite() { rot / n } else { Rotation::IDENTITY };
        let pose = Pose::from_parts(Vector::new(q[0], q[1], q[2]), rot);
        if let Some(rb) = self.bodies.get_mut(self.torso) {
            rb.set_position(pose, true);
        }
        let v = &s.qvel;
        let linvel = Vector::new(v[0], v[1], v[2]);
        let angvel = rot * Vector::new(v[3], v[4], v[5]);
        if let Some((mb, _)) = self.multibody_joints.get_mut(self.joint[0]) {
            for k in 0..8 {
                if let Some(link) = mb.link_mut(self.link_id[k]) {
                    let cur = link.joint.coords()[3];
                    link.joint.apply_displacement(&[q[7 + k] - cur]);
                }
            }
            let mut gv = mb.generalized_velocity_mut();
            if gv.len() >= 14 {
                for i in 0..3 {
                    gv[i] = linvel[i];
                    gv[3 + i] = angvel[i];
                }
                for k in 0..8 {
                    gv[self.dof[k]] = v[6 + k];
                }
            }
            mb.forward_kinematics(&self.bodies, true);
            mb.update_rigid_bodies(&mut self.bodies, true);
        }
        // Rigid-body velocities: the root's exactly; the links' are recomputed from the
        // generalized velocities when the solver starts, so start them from rest.
        for k in 0..8 {
            if let Some(rb) = self.bodies.get_mut(self.child[k]) {
                rb.set_linvel(Vector::ZERO, true);
                rb.set_angvel(Vector::ZERO, true);
            }
        }
        if let Some(rb) = self.bodies.get_mut(self.torso) {
            rb.set_linvel(linvel, true);
            rb.set_angvel(angvel, true);
        }
        self.torque = [0.0; 8];
    }

    /// Moves the torso to (x, y) keeping everything else (height, orientation, joints,
    /// velocities).
    pub fn set_torso_xy(&mut self, x: f32, y: f32) {
        let mut s = AntState::default();
        self.read_state(&mut s);
        s.qpos[0] = x;
        s.qpos[1] = y;
        let torque = self.torque;
        self.set_state(&s);
        self.torque = torque;
    }

    /// Reads the state in MuJoCo's conventions.
    pub fn read_state(&self, s: &mut AntState) {
        let Some(rb) = self.bodies.get(self.torso) else { return };
        let p = rb.translation();
        let r = *rb.rotation();
        s.qpos[0] = p.x;
        s.qpos[1] = p.y;
        s.qpos[2] = p.z;
        s.qpos[3] = r.w;
        s.qpos[4] = r.x;
        s.qpos[5] = r.y;
        s.qpos[6] = r.z;
        let Some((mb, _)) = self.multibody_joints.get(self.joint[0]) else { return };
        for k in 0..8 {
            s.qpos[7 + k] = mb.link(self.link_id[k]).map_or(0.0, |l| l.joint().coords()[3]);
        }
        let gv = mb.generalized_velocity();
        if gv.len() >= 14 {
            let w = r.inverse() * Vector::new(gv[3], gv[4], gv[5]);
            for i in 0..3 {
                s.qvel[i] = gv[i];
                s.qvel[3 + i] = w[i];
            }
            for k in 0..8 {
                s.qvel[6 + k] = gv[self.dof[k]];
            }
        }
    }

    /// Sets the joint torques (joint order) held for the next agent step.
    pub fn set_joint_torques(&mut self, tau: &[f32; 8]) {
        self.torque = *tau;
    }

    /// Applies the held torques along the current hinge axes.
    fn apply_torques(&mut self) {
        let world_axis: [Vector; 8] = core::array::from_fn(|k| {
            let rot = self.bodies.get(self.parent[k]).map_or(Rotation::IDENTITY, |b| *b.rotation());
            rot * self.axis[k]
        });
        if let Some(rb) = self.bodies.get_mut(self.torso) {
            rb.reset_torques(false);
        }
        for h in self.child {
            if let Some(rb) = self.bodies.get_mut(h) {
                rb.reset_torques(false);
            }
        }
        for (k, axis) in world_axis.iter().enumerate() {
            let t = self.torque[k] * *axis;
            if let Some(rb) = self.bodies.get_mut(self.child[k]) {
                rb.add_torque(t, false);
            }
            if let Some(rb) = self.bodies.get_mut(self.parent[k]) {
                rb.add_torque(-t, false);
            }
        }
    }

    /// One physics step of [`DT`].
    pub fn step_frame(&mut self) {
        self.apply_torques();
        self.pipeline.step(
            self.gravity,
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            &(),
            &(),
        );
    }
}
