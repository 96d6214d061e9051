//! The servos under a body: each mapped servo's motor drives its joint of the robot's rigid
//! body ([`hexapod_physics::Robot`]), and the joint's angle is what its potentiometer reads.
//!
//! ```text
//!   every step (1 ms, `[sim] step_us`), at its place among the bus's events:
//!     servo i ──drive() (τ0, c) in servo sense──► × direction ──► JointDrive of joint k
//!     Robot::step(drives)                           gravity, contacts, the legs' inertia
//!     joint k angle Θ, speed ω ──► servo angle 180° + dir·Θ + offset ──► servo i follow()
//!     Robot::inertial() ──► ImuSim ──► an Imu reading every 1/rate_hz
//! ```
//!
//! Which servo drives which joint comes from the robot configuration's `servo_id`s (servo
//! index `i` answers to ID `first_id + i`); a servo with no joint turns its own unloaded
//! plant, a joint with no servo hangs limp. Everything is sans-IO and in the bus's virtual µs.

use hexapod_physics::{
    angles_at_height, standing_angles, Divergence, ImuReading, ImuSim, JointDrive, Model, Robot,
    ServoMechanics, Start, Truth, JOINTS, JOINTS_PER_LEG, LEGS,
};
use rt_config::{RobotConfig, SimWorld};

use crate::plant::MotorParams;
use crate::unit::SimServo;

/// How the body starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BodyStart {
    /// On its belly with the motors off, as a robot switched off standing has sagged: every
    /// foot on the ground at its default point (the servos' configured start angles are not
    /// used for the joints of the body).
    #[default]
    Lying,
    /// Standing at the configured height with every servo at its standing angle, the body
    /// held in place until every servo's motor has been on for [`RELEASE_AFTER_US`].
    Standing,
}

/// How long every motor must have been on before a [`BodyStart::Standing`] body is let go, µs.
pub const RELEASE_AFTER_US: u64 = 300_000;
/// Most IMU readings kept for a reader that does not take them.
const MAX_IMU_QUEUE: usize = 256;

/// The body of a simulated bus: what [`crate::config::SimConfig::body`] holds.
#[derive(Debug, Clone, PartialEq)]
pub struct BodySpec {
    /// The robot's geometry and joint-to-servo mapping.
    pub robot: RobotConfig,
    /// Masses, ground, IMU, physics step.
    pub world: SimWorld,
    /// How it starts.
    pub start: BodyStart,
}

/// Joint `k` of the body and how its angle maps to its servo's.
#[derive(Debug, Clone, Copy, PartialEq)]
struct JointMap {
    joint: usize,
    /// +1 or −1.
    dir: f64,
    /// Servo angle at Θ = 0, rad (180° + offset).
    zero_rad: f64,
}

/// Why a body cannot be built.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyError(pub String);

impl core::fmt::Display for BodyError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BodyError {}

/// The body and its coupling to the servos. See the module docs.
#[derive(Debug)]
pub struct BodyCoupling {
    robot: Robot,
    imu: ImuSim,
    /// Per servo index: its joint.
    servo_joint: Vec<Option<JointMap>>,
    /// Per joint: its servo index.
    joint_servo: [Option<usize>; JOINTS],
    step_us: u64,
    next_tick_us: u64,
    /// Since when every mapped servo's motor has been on, µs (held body only).
    all_on_since_us: Option<u64>,
    imu_queue: std::collections::VecDeque<ImuReading>,
    /// The divergence already reported (so it is reported once).
    divergence_reported: bool,
}

impl BodyCoupling {
    /// The body of `spec` for servos `0..servos` with IDs from `first_id`, and the start angle
    /// (degrees) each mapped servo must have: the lying or the standing pose.
    ///
    /// # Errors
    /// [`BodyError`] when the geometry or the masses are unusable.
    pub fn new(
        spec: &BodySpec,
        motor: &MotorParams,
        servos: usize,
        first_id: u8,
    ) -> Result<(Self, Vec<Option<f64>>), BodyError> {
        let mech = ServoMechanics {
            inertia_kg_m2: motor.inertia_kg_m2,
            stop_min_deg: motor.stop_min_deg,
            stop_max_deg: motor.stop_max_deg,
        };
        let model =
            Model::new(&spec.robot, &spec.world, &mech).map_err(|e| BodyError(e.to_string()))?;
        let mut servo_joint = vec![None; servos];
        let mut joint_servo = [None; JOINTS];
        for (leg, lc) in spec.robot.legs.iter().enumerate() {
            for (j, jc) in lc.joints.iter().enumerate() {
                let Some(i) = usize::from(jc.servo_id).checked_sub(usize::from(first_id)) else {
                    continue;
                };
                if i >= servos {
                    continue;
                }
                let k = leg * JOINTS_PER_LEG + j;
                servo_joint[i] = Some(JointMap {
                    joint: k,
                    dir: if jc.direction < 0 { -1.0 } else { 1.0 },
                    zero_rad: (180.0 + jc.offset_deg).to_radians(),
                });
                joint_servo[k] = Some(i);
            }
        }
        let standing = standing_angles(&spec.robot).map_err(|e| BodyError(e.to_string()))?;
        // Lying: S0 at the body box's half height, the feet on the ground under their default
        // points (legs stretched flat would have to drag their feet in against the ground's
        // friction to stand up, and cannot: docs/NOTES.md).
        let sitting = angles_at_height(&spec.robot, spec.world.body.thickness_m / 2.0)
            .map_err(|e| BodyError(e.to_string()))?;
        let mut angles = [[0.0; JOINTS_PER_LEG]; LEGS];
        let mut servo_start = vec![None; servos];
        for (k, slot) in joint_servo.iter().enumerate() {
            let (leg, j) = (k / JOINTS_PER_LEG, k % JOINTS_PER_LEG);
            let Some(i) = *slot else { continue };
            let Some(m) = servo_joint[i] else { continue };
            match spec.start {
                BodyStart::Lying => {
                    angles[leg][j] = sitting[leg][j];
                    servo_start[i] = Some((m.zero_rad + m.dir * sitting[leg][j]).to_degrees());
                }
                BodyStart::Standing => {
                    angles[leg][j] = standing[leg][j];
                    servo_start[i] = Some((m.zero_rad + m.dir * standing[leg][j]).to_degrees());
                }
            }
        }
        let start = match spec.start {
            BodyStart::Lying => Start::Lying,
            BodyStart::Standing => Start::Held {
                height_m: spec.robot.standing_height_m,
            },
        };
        let step_us = u64::from(spec.world.step_us);
        Ok((
            Self {
                robot: Robot::new(model, &angles, start),
                imu: ImuSim::new(&spec.world.imu),
                servo_joint,
                joint_servo,
                step_us,
                next_tick_us: step_us,
                all_on_since_us: None,
                imu_queue: std::collections::VecDeque::new(),
                divergence_reported: false,
            },
            servo_start,
        ))
    }

    /// Whether servo `index` drives a joint of the body.
    pub fn drives_joint(&self, index: usize) -> bool {
        self.servo_joint.get(index).is_some_and(Option::is_some)
    }

    /// When the next physics step ends, µs.
    pub fn next_tick_us(&self) -> u64 {
        self.next_tick_us
    }

    /// The physics step ending at `t_us` (the bus calls it at [`Self::next_tick_us`]):
    /// every servo's drive in, the body stepped, every servo's angle and speed out.
    pub fn tick<S: AsMut<SimServo>>(&mut self, t_us: u64, servos: &mut [S]) {
        let h = self.step_us as f64 * 1e-6;
        let mut drives = [JointDrive::default(); JOINTS];
        let mut all_on = true;
        for (k, slot) in self.joint_servo.iter().enumerate() {
            let Some(i) = *slot else { continue };
            let Some(m) = self.servo_joint[i] else {
                continue;
            };
            let Some(s) = servos.get_mut(i).map(AsMut::as_mut) else {
                continue;
            };
            all_on &= s.is_powered() && s.firmware().motor_enabled();
            let (a, c) = s.drive();
            drives[k] = JointDrive {
                torque_nm: m.dir * a,
                damping_nm_s_per_rad: c,
            };
        }
        if self.robot.is_held() {
            if all_on {
                let since = *self.all_on_since_us.get_or_insert(t_us);
                if t_us.saturating_sub(since) >= RELEASE_AFTER_US {
                    self.robot.release();
                }
            } else {
                self.all_on_since_us = None;
            }
        }
        self.robot.step(&drives);
        let diverged = self.robot.divergence().is_some();
        let (angles, speeds) = (*self.robot.joint_angles(), *self.robot.joint_speeds());
        for (k, slot) in self.joint_servo.iter().enumerate() {
            let Some(i) = *slot else { continue };
            let Some(m) = self.servo_joint[i] else {
                continue;
            };
            let omega = if diverged { 0.0 } else { m.dir * speeds[k] };
            if let Some(s) = servos.get_mut(i).map(AsMut::as_mut) {
                s.follow(t_us, m.zero_rad + m.dir * angles[k], omega, h);
            }
        }
        if !diverged {
            let (accel, gyro) = self.robot.inertial();
            if let Some(r) = self.imu.on_step(t_us as f64 * 1e-6, accel, gyro) {
                if self.imu_queue.len() >= MAX_IMU_QUEUE {
                    self.imu_queue.pop_front();
                }
                self.imu_queue.push_back(r);
            }
        }
        self.next_tick_us = t_us + self.step_us;
    }

    /// The ground truth after the last step.
    pub fn truth(&self) -> Truth {
        self.robot.truth()
    }

    /// The next IMU reading not taken yet.
    pub fn pop_imu(&mut self) -> Option<ImuReading> {
        self.imu_queue.pop_front()
    }

    /// Why the motion stopped, once (the first call after it did); `None` otherwise.
    pub fn take_new_divergence(&mut self) -> Option<Divergence> {
        let d = self.robot.divergence()?;
        if self.divergence_reported {
            return None;
        }
        self.divergence_reported = true;
        Some(d)
    }

    /// Why the motion stopped, if it did.
    pub fn divergence(&self) -> Option<Divergence> {
        self.robot.divergence()
    }

    /// Whether the body is still held ([`BodyStart::Standing`] before the motors are on).
    pub fn is_held(&self) -> bool {
        self.robot.is_held()
    }

    /// The physics robot (model, energy, joint readings).
    pub fn robot(&self) -> &Robot {
        &self.robot
    }
}
