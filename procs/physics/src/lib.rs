//! The hexapod's rigid body on the ground: the mechanics under the simulated servos.
//!
//! Sans-IO and deterministic: [`Robot::step`] advances one fixed physics step with the joint
//! drives it is given and reads no clock. The servo simulator (`procs/servo-sim`) steps it in
//! real time behind the pseudo-terminal and the replay pipeline steps it in virtual time; both
//! hand each servo's motor torque in and read each joint's angle and speed out, which is what
//! the servo's potentiometer then reads.
//!
//! ```text
//!   servo-sim: 30 × (servo-fw + motor)      JointDrive {torque, damping} per joint
//!        │  bridge voltage, back EMF  ──────────────────────────────┐
//!        ▼                                                          ▼
//!   ┌──────────────────────── Robot (rapier3d-f64) ────────────────────────────┐
//!   │ body (free root) ─ 6 legs × 5 revolute multibody joints (reduced coords) │
//!   │ armature = the servo's reflected rotor inertia, joint friction = its     │
//!   │ gear train's Coulomb friction, damping = back EMF / R + viscous (implicit)│
//!   │ feet: contact spheres; body box; femur/tibia capsules; ground plane       │
//!   └──────────────────────────────────────────────────────────────────────────┘
//!        │ joint angle, speed (potentiometer)     │ Truth (pose, feet, slip, torques)
//!        ▼                                        ▼ ImuSim (accelerometer, gyroscope)
//! ```
//!
//! # The model
//!
//! The geometry is the one of `hexapod urdf` ([`hexapod_ik::urdf::leg_origins`]): the body
//! frame S0, per leg the five DH frames, the foot at the tip of link 5. Masses come from
//! `[sim]` ([`rt_config::SimWorld`]): the body, each servo's case at its joint on the link
//! before it (joint 1's on the body), a bracket spread along each link, a foot tip. The legs
//! are one rapier multibody (reduced coordinates) rooted at the body, so the 30 joints are
//! exact (no joint drift) and the 60 g links hang on a 2.8 kg robot without the mass-ratio
//! trouble of impulse joints.
//!
//! A servo's motor is a torque source with an electrical damping: with the bridge at voltage
//! `V` the output torque is `τ = η·K_e·(V − K_e·ω)/R`, affine in the joint speed ω. The
//! constant part is applied as a torque pair on the two links of the joint (a pure generalized
//! force on that joint), the `−η·K_e²/R·ω` part is the multibody's per-joint damping, which
//! rapier integrates implicitly: the stiff back-EMF damping (τ_m ≈ 20 ms against a 1 ms
//! step) stays stable. The rotor's reflected inertia (5.7·10⁻³ kg·m², far more than a link's
//! own) is the joint's armature and the gear train's Coulomb friction its joint friction
//! (MuJoCo's `armature` and `frictionloss`, which rapier 0.36 models the same way).
//!
//! Contacts are rapier's (Coulomb friction, soft contacts); the robot's own parts do not
//! collide with each other, only with the ground (a leg can pass through another leg).
//!
//! # Divergence
//!
//! After every step the state is checked: a non-finite number, a body faster than 20 m/s,
//! a joint beyond its end stops by more than 5°: the robot is then frozen where it was
//! ([`Robot::divergence`]), and the joint readings keep their last finite values, so no NaN
//! ever reaches a potentiometer.

mod build;
mod imu;
mod robot;
mod truth;

pub use build::{
    angles_at_height, standing_angles, BuildError, LinkModel, MassProps, Model, ServoMechanics,
    Shape,
};
pub use imu::{ImuReading, ImuSim};
pub use robot::{Divergence, JointDrive, Robot, Start};
pub use truth::{FootTruth, Truth};

/// Number of legs.
pub const LEGS: usize = shm_types::LEGS;
/// Joints per leg.
pub const JOINTS_PER_LEG: usize = shm_types::JOINTS_PER_LEG;
/// All joints, leg-major (`leg · 5 + joint`, both 0-based).
pub const JOINTS: usize = LEGS * JOINTS_PER_LEG;
/// Gravity, m/s², along −z of the world frame.
pub const GRAVITY_MPS2: f64 = 9.81;
