//! The simulated robot's ground truth: what no sensor of the real robot gives.

use nalgebra::{Isometry3, Vector2, Vector3};

use crate::{Divergence, JOINTS, LEGS};

/// One foot's contact with the ground.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FootTruth {
    /// The foot touches the ground: the ground pushes it (a normal impulse in the last step;
    /// a foot within the solver's 2 mm prediction distance but not pressed is in the air).
    pub contact: bool,
    /// Force of the ground on the foot, world frame, N (zero in the air).
    pub force_n: Vector3<f64>,
    /// The lowest point of the foot sphere, world frame, m.
    pub position: Vector3<f64>,
    /// Horizontal speed of that point while it touches, m/s (0 in the air).
    pub slip_mps: f64,
    /// Distance that point has slid on the ground since the start (the slip speed integrated
    /// over every physics step in contact), m.
    pub slip_total_m: f64,
    /// Where that point has slid to on the ground since the start: the horizontal velocity
    /// integrated as a vector, world frame, m. Its change over a stance is how far the foot
    /// slid; back-and-forth shivers of the contact cancel in it (in `slip_total_m` they add).
    pub slid_m: Vector2<f64>,
}

/// The state of the simulated robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Simulated time since the start, s.
    pub time_s: f64,
    /// The body frame S0 in the world (z up, origin under the body's start).
    pub body: Isometry3<f64>,
    /// Velocity of the S0 origin, world frame, m/s.
    pub linear_velocity: Vector3<f64>,
    /// Angular velocity of the body, world frame, rad/s.
    pub angular_velocity: Vector3<f64>,
    /// The six feet, legs 1..6.
    pub feet: [FootTruth; LEGS],
    /// The body box itself touches the ground (the ground pushes it, as for a foot).
    pub body_contact: bool,
    /// Torque of each servo's motor on its joint, along Θ, N·m (`leg · 5 + joint`).
    pub joint_torque_nm: [f64; JOINTS],
    /// Why the motion stopped, if it did.
    pub divergence: Option<Divergence>,
}

impl Truth {
    /// Roll, pitch and yaw of the body, rad (`R = Rz(yaw) Ry(pitch) Rx(roll)`).
    pub fn roll_pitch_yaw(&self) -> (f64, f64, f64) {
        self.body.rotation.euler_angles()
    }

    /// The shared-memory sample of this truth (unstamped).
    pub fn to_sample(&self) -> shm_types::SimTruth {
        let q = self.body.rotation.quaternion();
        let t = &self.body.translation.vector;
        let arr = |x: &Vector3<f64>| [x.x, x.y, x.z];
        let mut s = shm_types::SimTruth {
            sim_time_ns: (self.time_s * 1e9).round() as u64,
            position: arr(t),
            orientation: [q.w, q.i, q.j, q.k],
            linear_velocity: arr(&self.linear_velocity),
            angular_velocity: arr(&self.angular_velocity),
            body_contact: u8::from(self.body_contact),
            divergence: self.divergence.map_or(0, |d| d.code()),
            ..Default::default()
        };
        for (i, f) in self.feet.iter().enumerate() {
            s.foot_force[i] = arr(&f.force_n);
            s.foot_position[i] = arr(&f.position);
            s.foot_slip[i] = f.slip_mps;
            if f.contact {
                s.foot_contact |= 1 << i;
            }
        }
        for (i, t) in self.joint_torque_nm.iter().enumerate() {
            s.joint_torque[i / 5][i % 5] = *t as f32;
        }
        s
    }
}
