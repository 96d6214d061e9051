//! The robot in a rapier world: one multibody (body + 30 revolute joints) on a ground plane.

use nalgebra::{Isometry3, Matrix3, UnitQuaternion, Vector3};
use rapier3d_f64::dynamics::{
    FixedJointBuilder, GenericJointBuilder, JointAxesMask, JointAxis, MassProperties,
    MultibodyJointHandle, RigidBodyBuilder, RigidBodyHandle, RigidBodyType,
};
use rapier3d_f64::geometry::{
    ColliderBuilder, ColliderHandle, Group, InteractionGroups, InteractionTestMode,
};
use rapier3d_f64::math::{Pose, Rotation, Vector};
use rapier3d_f64::pipeline::PhysicsWorld;

use crate::build::{Model, Shape};
use crate::truth::{FootTruth, Truth};
use crate::{GRAVITY_MPS2, JOINTS, JOINTS_PER_LEG, LEGS};

/// What one servo does to its joint over the next step: `τ = torque − damping·ω` (ω the
/// joint speed at the end of the step, implicit), along the joint angle Θ. The servo's own
/// model (motor, gear friction) decides both; the physics only adds the rotor's inertia.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointDrive {
    /// The speed-independent part of the motor torque, N·m.
    pub torque_nm: f64,
    /// The electrical damping (back EMF through the winding resistance) plus viscous
    /// friction, N·m·s/rad, ≥ 0.
    pub damping_nm_s_per_rad: f64,
}

/// How the robot starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start {
    /// Lying on its belly (the body box on the ground), the joints at the given angles; the
    /// legs settle under gravity as the motors let them.
    Lying,
    /// Standing: S0 at `height_m` above the ground, held in place until [`Robot::release`]
    /// (so the servos can be switched on and reach their targets first).
    Held {
        /// Height of S0 above the ground, m.
        height_m: f64,
    },
}

/// Why the simulation stopped its motion.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Divergence {
    /// A position, speed or force became NaN or infinite.
    NonFinite,
    /// The body moved faster than 20 m/s or turned faster than 200 rad/s.
    Runaway,
    /// A joint went more than 5° beyond its end stops.
    JointBeyondStops {
        /// Joint index, `leg · 5 + joint`.
        joint: usize,
        /// Its angle, rad.
        angle_rad: f64,
    },
}

impl Divergence {
    /// The code of [`shm_types::SimTruth::divergence`].
    pub fn code(&self) -> u8 {
        match self {
            Divergence::NonFinite => 1,
            Divergence::Runaway => 2,
            Divergence::JointBeyondStops { .. } => 3,
        }
    }
}

impl core::fmt::Display for Divergence {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Divergence::NonFinite => f.write_str("a non-finite number in the state"),
            Divergence::Runaway => f.write_str("the body moved faster than any robot can"),
            Divergence::JointBeyondStops { joint, angle_rad } => write!(
                f,
                "leg {} joint {} at {:.1}° is beyond its end stops",
                joint / JOINTS_PER_LEG + 1,
                joint % JOINTS_PER_LEG + 1,
                angle_rad.to_degrees()
            ),
        }
    }
}

const ROBOT_GROUP: Group = Group::GROUP_1;
const GROUND_GROUP: Group = Group::GROUP_2;
/// Largest believable body speed, m/s, and turn rate, rad/s.
const MAX_SPEED_MPS: f64 = 20.0;
const MAX_TURN_RADPS: f64 = 200.0;
/// How far a joint may pass its end stops (the limit constraint is soft) before it counts as
/// a divergence, rad.
const STOP_TOLERANCE_RAD: f64 = 5.0 * core::f64::consts::PI / 180.0;

fn v(x: &Vector3<f64>) -> Vector {
    Vector::new(x.x, x.y, x.z)
}

fn nv(x: Vector) -> Vector3<f64> {
    Vector3::new(x.x, x.y, x.z)
}

fn pose(i: &Isometry3<f64>) -> Pose {
    let q = i.rotation.quaternion();
    Pose::from_parts(
        v(&i.translation.vector),
        Rotation::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

fn quat(r: Rotation) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z))
}

fn mass_properties(m: &crate::build::MassProps) -> MassProperties {
    let i = &m.inertia;
    let mat = rapier3d_f64::math::Matrix::from_cols(
        Vector::new(i[(0, 0)], i[(1, 0)], i[(2, 0)]),
        Vector::new(i[(0, 1)], i[(1, 1)], i[(2, 1)]),
        Vector::new(i[(0, 2)], i[(1, 2)], i[(2, 2)]),
    );
    MassProperties::with_inertia_matrix(v(&m.com), m.mass_kg, mat)
}

/// The simulated robot. See the crate docs.
pub struct Robot {
    world: PhysicsWorld,
    model: Model,
    body: RigidBodyHandle,
    hips: [RigidBodyHandle; LEGS],
    links: [[RigidBodyHandle; JOINTS_PER_LEG]; LEGS],
    joints: [[MultibodyJointHandle; JOINTS_PER_LEG]; LEGS],
    feet: [ColliderHandle; LEGS],
    body_collider: ColliderHandle,
    ground: ColliderHandle,
    steps: u64,
    angles: [f64; JOINTS],
    speeds: [f64; JOINTS],
    torques: [f64; JOINTS],
    held: bool,
    /// The degrees of freedom changed (a released body): set armature and friction again.
    reconfigure: bool,
    body_accel: Vector3<f64>,
    last_body_velocity: Vector3<f64>,
    feet_truth: [FootTruth; LEGS],
    body_contact: bool,
    divergence: Option<Divergence>,
}

impl core::fmt::Debug for Robot {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Robot")
            .field("steps", &self.steps)
            .field("held", &self.held)
            .field("divergence", &self.divergence)
            .finish_non_exhaustive()
    }
}

impl Robot {
    /// The robot of `model` with its joints at `angles` (rad, `[leg][joint]`), started as
    /// `start` says, at rest.
    pub fn new(model: Model, angles: &[[f64; JOINTS_PER_LEG]; LEGS], start: Start) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -GRAVITY_MPS2);
        let ip = &mut world.integration_parameters;
        ip.dt = model.step_s;
        // Lengths are centimetres: the solver's tolerances (allowed penetration, prediction
        // distance) scale with this.
        ip.length_unit = 0.1;
        // One substep of 1 ms: the multibody's mass matrix is rebuilt every substep, the
        // dominant cost; more substeps or PGS iterations changed neither the feet's slip nor
        // the walking speed measurably (docs/NOTES.md).
        ip.num_solver_iterations = 1;

        let robot_groups =
            InteractionGroups::new(ROBOT_GROUP, GROUND_GROUP, InteractionTestMode::And);
        let ground_groups =
            InteractionGroups::new(GROUND_GROUP, ROBOT_GROUP, InteractionTestMode::And);

        let ground_body = world.bodies.insert(RigidBodyBuilder::fixed());
        let ground = world.colliders.insert_with_parent(
            ColliderBuilder::halfspace(nalgebra::Unit::new_unchecked(Vector::Z))
                .friction(model.friction)
                .restitution(model.restitution)
                .collision_groups(ground_groups),
            ground_body,
            &mut world.bodies,
        );

        // The body: on the ground (lying) or at the standing height (held).
        let h = &model.body_half_extents;
        let body_z = match start {
            Start::Lying => h[2] + 0.002,
            Start::Held { height_m } => height_m,
        };
        let body_kind = match start {
            Start::Lying => RigidBodyType::Dynamic,
            Start::Held { .. } => RigidBodyType::KinematicPositionBased,
        };
        let body_pose = Isometry3::translation(0.0, 0.0, body_z);
        let body = world.bodies.insert(
            RigidBodyBuilder::new(body_kind)
                .pose(pose(&body_pose))
                .additional_mass_properties(mass_properties(&model.body_mass))
                .can_sleep(false),
        );
        let body_collider = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(h[0], h[1], h[2])
                .density(0.0)
                .friction(model.friction)
                .restitution(model.restitution)
                .collision_groups(robot_groups),
            body,
            &mut world.bodies,
        );

        let mut feet = [ground; LEGS];
        let mut hips = [body; LEGS];
        let mut links = [[body; JOINTS_PER_LEG]; LEGS];
        let mut joints_h = Vec::with_capacity(JOINTS);
        // rapier's revolute axis is the joint frames' x axis; ours (the URDF's) is z.
        let align = Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -core::f64::consts::FRAC_PI_2),
        );
        for leg in 0..LEGS {
            let frames = model.link_frames(leg, &[0.0; JOINTS_PER_LEG]);
            // The hip (the joint-1 servo's case) is fixed to the body inside the one multibody
            // of the robot. (Six leg multibodies welded to the body by impulse joints cost a
            // fifth per step, but rapier 0.36 does not keep such a weld stable against joints
            // with armature: the legs blew up within 60 ms. docs/NOTES.md.)
            let (hip_frame, hip_mass) = &model.hips[leg];
            let hip = world.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .pose(pose(&(body_pose * hip_frame)))
                    .additional_mass_properties(mass_properties(hip_mass))
                    .can_sleep(false),
            );
            world
                .multibody_joints
                .insert(
                    body,
                    hip,
                    FixedJointBuilder::new()
                        .local_frame1(pose(hip_frame))
                        .contacts_enabled(false),
                    true,
                )
                .expect("a new hip joins the multibody once");
            hips[leg] = hip;
            let mut parent = hip;
            for j in 0..JOINTS_PER_LEG {
                let lm = &model.links[leg][j];
                let rb = world.bodies.insert(
                    RigidBodyBuilder::dynamic()
                        .pose(pose(&(body_pose * frames[j])))
                        .additional_mass_properties(mass_properties(&lm.mass))
                        .can_sleep(false),
                );
                if let Some(shape) = lm.shape {
                    let builder = match shape {
                        Shape::Cuboid(e) => ColliderBuilder::cuboid(e[0], e[1], e[2]),
                        Shape::Ball { centre, radius } => ColliderBuilder::ball(radius)
                            .position(Pose::from_translation(v(&centre))),
                        Shape::Capsule { a, b, radius } => {
                            ColliderBuilder::capsule_from_endpoints(v(&a), v(&b), radius)
                        }
                    };
                    let c = world.colliders.insert_with_parent(
                        builder
                            .density(0.0)
                            .friction(model.friction)
                            .restitution(model.restitution)
                            .collision_groups(robot_groups),
                        rb,
                        &mut world.bodies,
                    );
                    if j == JOINTS_PER_LEG - 1 {
                        feet[leg] = c;
                    }
                }
                let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                    .local_frame1(pose(&(lm.joint_origin * align)))
                    .local_frame2(pose(&align))
                    .limits(JointAxis::AngX, [lm.limits.0, lm.limits.1])
                    .contacts_enabled(false);
                let handle = world
                    .multibody_joints
                    .insert(parent, rb, joint, true)
                    .expect("a new link joins the multibody once");
                joints_h.push(handle);
                links[leg][j] = rb;
                parent = rb;
            }
        }
        let joints: [[MultibodyJointHandle; JOINTS_PER_LEG]; LEGS] = core::array::from_fn(|leg| {
            core::array::from_fn(|j| joints_h[leg * JOINTS_PER_LEG + j])
        });

        let mut robot = Self {
            world,
            model,
            body,
            hips,
            links,
            joints,
            feet,
            body_collider,
            ground,
            steps: 0,
            angles: [0.0; JOINTS],
            speeds: [0.0; JOINTS],
            torques: [0.0; JOINTS],
            held: matches!(start, Start::Held { .. }),
            reconfigure: false,
            body_accel: Vector3::zeros(),
            last_body_velocity: Vector3::zeros(),
            feet_truth: [FootTruth::default(); LEGS],
            body_contact: false,
            divergence: None,
        };
        robot.configure_joints(Some(angles));
        robot
    }

    /// Sets armature and joint friction of every joint, no damping anywhere, and, at the
    /// start, the joints' angles.
    fn configure_joints(&mut self, start: Option<&[[f64; JOINTS_PER_LEG]; LEGS]>) {
        let zeros = [[0.0; JOINTS_PER_LEG]; LEGS];
        let angles = start.unwrap_or(&zeros);
        let armature = self.model.armature_kg_m2;
        let mut ids = Vec::with_capacity(JOINTS);
        for (leg, leg_angles) in angles.iter().enumerate() {
            for (j, angle) in leg_angles.iter().enumerate() {
                ids.push((self.link_index(leg, j), *angle));
            }
        }
        let Some((mb, _)) = self.world.multibody_joints.get_mut(self.joints[0][0]) else {
            return;
        };
        let n = mb.ndofs();
        mb.damping_mut().fill(0.0);
        let mut disp = vec![0.0; n];
        for &(link_id, angle) in &ids {
            if let Some(link) = mb.link(link_id) {
                let dof = link.assembly_id();
                mb.armature_mut()[dof] = armature;
                disp[dof] = if angle.is_finite() { angle } else { 0.0 };
            }
        }
        if start.is_some() {
            mb.apply_displacements(&disp);
        }
        mb.forward_kinematics(&self.world.bodies, true);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
        self.read_joints();
    }

    /// The multibody link id of joint `j` of leg `leg`.
    fn link_index(&self, leg: usize, j: usize) -> usize {
        self.world
            .multibody_joints
            .rigid_body_link(self.links[leg][j])
            .map_or(0, |l| l.id)
    }

    /// The model it was built from.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.model.step_s
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The physics step, s.
    pub fn step_s(&self) -> f64 {
        self.model.step_s
    }

    /// Why the motion stopped, if it did.
    pub fn divergence(&self) -> Option<Divergence> {
        self.divergence
    }

    /// Whether the body is still held in place ([`Start::Held`]).
    pub fn is_held(&self) -> bool {
        self.held
    }

    /// Lets a held body go: from now on it moves under gravity and the legs.
    pub fn release(&mut self) {
        if !self.held {
            return;
        }
        self.held = false;
        if let Some(rb) = self.world.bodies.get_mut(self.body) {
            rb.set_body_type(RigidBodyType::Dynamic, true);
        }
        // The multibody's root becomes free at its next forward kinematics: its six degrees
        // of freedom come first, so damping, armature and friction are set again then.
        self.reconfigure = true;
    }

    /// Every joint's angle Θ, rad, `leg · 5 + joint` (the last finite values after a
    /// divergence).
    pub fn joint_angles(&self) -> &[f64; JOINTS] {
        &self.angles
    }

    /// Every joint's speed, rad/s.
    pub fn joint_speeds(&self) -> &[f64; JOINTS] {
        &self.speeds
    }

    /// Advances one physics step with `drives` (`leg · 5 + joint`). After a divergence the
    /// robot stays where it was and nothing moves.
    pub fn step(&mut self, drives: &[JointDrive; JOINTS]) {
        if self.divergence.is_some() {
            return;
        }
        if self.reconfigure {
            self.configure_joints(None);
            self.reconfigure = false;
        }
        // Motor torques as a torque pair on the joint's two links: a pure generalized force.
        for rb in [self.body]
            .into_iter()
            .chain(self.hips)
            .chain(self.links.iter().flatten().copied())
        {
            if let Some(b) = self.world.bodies.get_mut(rb) {
                b.reset_torques(false);
            }
        }
        for leg in 0..LEGS {
            let mut parent = self.hips[leg];
            for j in 0..JOINTS_PER_LEG {
                let d = drives[leg * JOINTS_PER_LEG + j];
                let tau = if d.torque_nm.is_finite() {
                    d.torque_nm
                } else {
                    0.0
                };
                let child = self.links[leg][j];
                let axis = self
                    .world
                    .bodies
                    .get(child)
                    .map_or(Vector::Z, |b| b.rotation() * Vector::Z);
                if let Some(b) = self.world.bodies.get_mut(child) {
                    b.add_torque(axis * tau, false);
                }
                if let Some(b) = self.world.bodies.get_mut(parent) {
                    b.add_torque(axis * -tau, false);
                }
                parent = child;
            }
        }
        for leg in 0..LEGS {
            for j in 0..JOINTS_PER_LEG {
                let c = drives[leg * JOINTS_PER_LEG + j].damping_nm_s_per_rad;
                let Some((mb, link_id)) = self.world.multibody_joints.get_mut(self.joints[leg][j])
                else {
                    continue;
                };
                if let Some(dof) = mb.link(link_id).map(|l| l.assembly_id()) {
                    mb.damping_mut()[dof] = if c.is_finite() { c.max(0.0) } else { 0.0 };
                }
            }
        }

        self.world.step();
        self.steps += 1;

        let before = (self.angles, self.speeds);
        self.read_joints();
        for (i, d) in drives.iter().enumerate() {
            self.torques[i] = d.torque_nm - d.damping_nm_s_per_rad * self.speeds[i];
        }
        self.read_contacts();
        let vel = self.body_velocity_at_origin();
        self.body_accel = (vel - self.last_body_velocity) / self.model.step_s;
        self.last_body_velocity = vel;
        if let Some(d) = self.check() {
            self.divergence = Some(d);
            // Keep the last sound readings: nothing non-finite leaves the simulation.
            (self.angles, self.speeds) = before;
            self.body_accel = Vector3::zeros();
        }
    }

    fn read_joints(&mut self) {
        for leg in 0..LEGS {
            for j in 0..JOINTS_PER_LEG {
                let i = leg * JOINTS_PER_LEG + j;
                if let Some((mb, link_id)) = self.world.multibody_joints.get(self.joints[leg][j]) {
                    if let Some(link) = mb.link(link_id) {
                        self.angles[i] = link.joint().coords()[3];
                        self.speeds[i] = mb.generalized_velocity()[link.assembly_id()];
                    }
                }
            }
        }
    }

    fn body_velocity_at_origin(&self) -> Vector3<f64> {
        self.world
            .bodies
            .get(self.body)
            .map_or(Vector3::zeros(), |b| {
                nv(b.velocity_at_point(b.translation()))
            })
    }

    fn read_contacts(&mut self) {
        let dt = self.model.step_s;
        let np = &self.world.narrow_phase;
        // A part touches the ground while the ground pushes it: some contact point took a
        // normal impulse in the last step. The solver's contacts alone are not enough: they
        // include speculative ones up to the prediction distance (2 mm here), so a foot
        // lifting off (or hovering just above the ground) would count as standing and its
        // motion in the air as slip (1-3 mm at the end of a wave stance, measured).
        let force_on = |collider: ColliderHandle| -> Option<Vector3<f64>> {
            let pair = np.contact_pair(collider, self.ground)?;
            if !pair.has_any_active_contact() {
                return None;
            }
            let mut f = Vector::ZERO;
            let mut pushed = false;
            for m in pair.solver_manifolds() {
                for p in &m.points {
                    f += m.data.normal * p.data.impulse + p.data.warmstart_tangent_world;
                    pushed |= p.data.impulse > 0.0;
                }
            }
            if !pushed {
                return None;
            }
            // The impulses act on collider 1 along the normal from 1 to 2 with a minus sign:
            // the force on our part is the opposite of what it applies to the ground.
            let sign = if pair.collider1 == collider {
                -1.0
            } else {
                1.0
            };
            Some(nv(f) * (sign / dt))
        };
        let mut feet = [FootTruth::default(); LEGS];
        for (leg, foot) in feet.iter_mut().enumerate() {
            foot.slip_total_m = self.feet_truth[leg].slip_total_m;
            foot.slid_m = self.feet_truth[leg].slid_m;
            let tip_local = self.model.foot_tip;
            let Some(rb) = self.world.bodies.get(self.links[leg][JOINTS_PER_LEG - 1]) else {
                continue;
            };
            let iso = Isometry3::from_parts(
                nalgebra::Translation3::from(nv(rb.translation())),
                quat(*rb.rotation()),
            );
            // The lowest point of the foot sphere.
            let centre = iso
                * nalgebra::Point3::from(
                    tip_local - Vector3::new(self.model.foot_radius_m, 0.0, 0.0),
                );
            let bottom = centre.coords - Vector3::new(0.0, 0.0, self.model.foot_radius_m);
            foot.position = bottom;
            if let Some(f) = force_on(self.feet[leg]) {
                foot.contact = true;
                foot.force_n = f;
                let vel = nv(rb.velocity_at_point(v(&bottom)));
                foot.slip_mps = vel.xy().norm();
                foot.slip_total_m += foot.slip_mps * dt;
                foot.slid_m += vel.xy() * dt;
            }
        }
        self.body_contact = force_on(self.body_collider).is_some();
        self.feet_truth = feet;
    }

    fn check(&self) -> Option<Divergence> {
        let finite = self
            .angles
            .iter()
            .chain(&self.speeds)
            .all(|x| x.is_finite())
            && self.feet_truth.iter().all(|f| {
                f.force_n.iter().all(|x| x.is_finite()) && f.position.iter().all(|x| x.is_finite())
            });
        let b = self.world.bodies.get(self.body)?;
        let lin = nv(b.linvel());
        let ang = nv(b.angvel());
        let pos = nv(b.translation());
        if !finite
            || !lin
                .iter()
                .chain(ang.iter())
                .chain(pos.iter())
                .all(|x| x.is_finite())
            || !self.body_accel.iter().all(|x| x.is_finite())
        {
            return Some(Divergence::NonFinite);
        }
        if lin.norm() > MAX_SPEED_MPS || ang.norm() > MAX_TURN_RADPS {
            return Some(Divergence::Runaway);
        }
        for (i, a) in self.angles.iter().enumerate() {
            let (lo, hi) = self.model.links[i / JOINTS_PER_LEG][i % JOINTS_PER_LEG].limits;
            if *a < lo - STOP_TOLERANCE_RAD || *a > hi + STOP_TOLERANCE_RAD {
                return Some(Divergence::JointBeyondStops {
                    joint: i,
                    angle_rad: *a,
                });
            }
        }
        None
    }

    /// The body's pose in the world (S0).
    pub fn body_pose(&self) -> Isometry3<f64> {
        self.world
            .bodies
            .get(self.body)
            .map_or(Isometry3::identity(), |b| {
                Isometry3::from_parts(
                    nalgebra::Translation3::from(nv(b.translation())),
                    quat(*b.rotation()),
                )
            })
    }

    /// What an accelerometer and a gyroscope at S0 read now, without noise, in S0's axes:
    /// `(specific force m/s², angular velocity rad/s)`.
    pub fn inertial(&self) -> (Vector3<f64>, Vector3<f64>) {
        let r = self.body_pose().rotation;
        let g = Vector3::new(0.0, 0.0, -GRAVITY_MPS2);
        let w = self
            .world
            .bodies
            .get(self.body)
            .map_or(Vector3::zeros(), |b| nv(b.angvel()));
        (
            r.inverse_transform_vector(&(self.body_accel - g)),
            r.inverse_transform_vector(&w),
        )
    }

    /// The ground truth now.
    pub fn truth(&self) -> Truth {
        let p = self.body_pose();
        let (lin, ang) = self
            .world
            .bodies
            .get(self.body)
            .map_or((Vector3::zeros(), Vector3::zeros()), |b| {
                (self.body_velocity_at_origin(), nv(b.angvel()))
            });
        Truth {
            time_s: self.time_s(),
            body: p,
            linear_velocity: lin,
            angular_velocity: ang,
            feet: self.feet_truth,
            body_contact: self.body_contact,
            joint_torque_nm: self.torques,
            divergence: self.divergence,
        }
    }

    /// Total mechanical energy of the robot (kinetic + potential, z = 0 at the ground), J.
    pub fn energy_j(&self) -> f64 {
        let g = GRAVITY_MPS2;
        [self.body]
            .iter()
            .chain(self.hips.iter())
            .chain(self.links.iter().flatten())
            .filter_map(|h| self.world.bodies.get(*h))
            .map(|b| {
                let m = b.mass();
                let com = nv(b.center_of_mass());
                let lin = nv(b.linvel());
                let ang = nv(b.angvel());
                let r = quat(*b.rotation());
                let local: Matrix3<f64> = {
                    let mp = b.mass_properties().local_mprops;
                    let pi = nv(mp.principal_inertia());
                    let f = quat(mp.principal_inertia_local_frame);
                    let rot = f.to_rotation_matrix();
                    rot.matrix() * Matrix3::from_diagonal(&pi) * rot.matrix().transpose()
                };
                let wl = r.inverse_transform_vector(&ang);
                0.5 * m * lin.norm_squared() + 0.5 * wl.dot(&(local * wl)) + m * g * com.z
            })
            .sum()
    }
}
