//! The simulated robot's body (`[sim]`): rigid-body physics under the simulated servos.
//!
//! Used by the servo simulator (`hexapod proc servo-sim`, so `hexapod run`), by the
//! virtual-time pipeline (`hexapod trace record`, `hexapod sim walk`) and by nothing on the
//! robot: a controller process never reads these keys. The masses are estimates for the thesis
//! robot; `rt-config/src/defaults.toml` says how each was estimated.

use serde::{Deserialize, Serialize};

/// `[sim]`: whether the servos carry a body, and the physics step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimWorld {
    /// Simulate the body (true), or keep the servos turning unloaded in the air (false, the
    /// thesis's bench set-up and its figure tests).
    pub physics: bool,
    /// Fixed physics step, µs (the servos' motor torques are held over it).
    pub step_us: u32,
    /// The body without its legs.
    pub body: SimBody,
    /// Mass of the servos and of the leg links.
    pub legs: SimLegs,
    /// The ground under the robot.
    pub ground: SimGround,
    /// The simulated inertial measurement unit in the body.
    pub imu: SimImu,
}

/// `[sim.body]`: the body plate with what it carries (without the leg servos).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimBody {
    /// Mass of the body without its legs and without the six joint-1 servos, kg.
    pub mass_kg: f64,
    /// Height of the body's collision box, m (its outline is `robot.body_length_m` ×
    /// `robot.body_width_m`), centred on the body frame S0.
    pub thickness_m: f64,
    /// Height of the centre of mass above S0, m.
    pub com_height_m: f64,
}

/// `[sim.legs]`: the servos and the links between them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimLegs {
    /// Mass of one servo with its horn, kg (each sits at its joint, on the link before it).
    pub servo_mass_kg: f64,
    /// Outer size of a servo case (x, y, z), m, for its inertia.
    pub servo_size_m: [f64; 3],
    /// Mass of the bracket of each of the five links of a leg, kg (spread along the link).
    pub bracket_mass_kg: f64,
    /// Mass of the foot tip (its cap or rubber), kg.
    pub foot_mass_kg: f64,
    /// Radius of the foot's contact sphere, m.
    pub foot_radius_m: f64,
    /// Radius of the contact capsules of the femur and tibia, m (a leg lying on the ground).
    pub link_radius_m: f64,
}

/// The shape of the ground.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum GroundKind {
    /// A flat, level plane at z = 0.
    Flat,
}

/// `[sim.ground]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimGround {
    /// `flat` (slopes and steps are for terrain work to come).
    pub kind: GroundKind,
    /// Coulomb friction coefficient between the feet (and body) and the ground.
    pub friction: f64,
    /// Restitution of a contact (0: no bounce).
    pub restitution: f64,
}

/// `[sim.imu]`: a 3-axis accelerometer and gyroscope fixed to the body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimImu {
    /// Output data rate, Hz (each sample averages the physics steps since the last one).
    pub rate_hz: f64,
    /// White noise of each accelerometer axis, m/s² (standard deviation per sample).
    pub accel_noise_mps2: f64,
    /// White noise of each gyroscope axis, rad/s (standard deviation per sample).
    pub gyro_noise_radps: f64,
    /// Largest constant bias of each accelerometer axis, m/s² (drawn per axis from the seed).
    pub accel_bias_mps2: f64,
    /// Largest constant bias of each gyroscope axis, rad/s (drawn per axis from the seed).
    pub gyro_bias_radps: f64,
    /// Seed of the noise and the biases.
    pub seed: u64,
}

impl SimWorld {
    /// Checks every value; pushes `(key, reason)` for each problem.
    pub(crate) fn check(&self, fail: &mut dyn FnMut(String, String)) {
        let mut positive = |key: &str, v: f64, hi: f64, unit: &str| {
            if !(v.is_finite() && v > 0.0 && v <= hi) {
                fail(
                    format!("sim.{key}"),
                    format!("{v} {unit} must be > 0 and at most {hi} {unit}"),
                );
            }
        };
        positive("body.mass_kg", self.body.mass_kg, 100.0, "kg");
        positive("body.thickness_m", self.body.thickness_m, 0.5, "m");
        positive("legs.servo_mass_kg", self.legs.servo_mass_kg, 2.0, "kg");
        for (i, s) in self.legs.servo_size_m.iter().enumerate() {
            positive(&format!("legs.servo_size_m[{i}]"), *s, 0.5, "m");
        }
        positive("legs.bracket_mass_kg", self.legs.bracket_mass_kg, 2.0, "kg");
        positive("legs.foot_mass_kg", self.legs.foot_mass_kg, 2.0, "kg");
        positive("legs.foot_radius_m", self.legs.foot_radius_m, 0.05, "m");
        positive("legs.link_radius_m", self.legs.link_radius_m, 0.05, "m");
        positive("imu.rate_hz", self.imu.rate_hz, 1000.0, "Hz");
        let mut within = |key: &str, v: f64, lo: f64, hi: f64| {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                fail(format!("sim.{key}"), format!("{v} is outside {lo}..={hi}"));
            }
        };
        within("body.com_height_m", self.body.com_height_m, -0.2, 0.2);
        within("ground.friction", self.ground.friction, 0.0, 5.0);
        within("ground.restitution", self.ground.restitution, 0.0, 1.0);
        within("imu.accel_noise_mps2", self.imu.accel_noise_mps2, 0.0, 10.0);
        within("imu.gyro_noise_radps", self.imu.gyro_noise_radps, 0.0, 1.0);
        within("imu.accel_bias_mps2", self.imu.accel_bias_mps2, 0.0, 10.0);
        within("imu.gyro_bias_radps", self.imu.gyro_bias_radps, 0.0, 1.0);
        if !(100..=1000).contains(&self.step_us) {
            fail(
                "sim.step_us".into(),
                format!(
                    "{} µs is outside 100..=1000 µs (1 ms or finer keeps the contacts and the \
                     servos' 2.14 ms control loop resolved)",
                    self.step_us
                ),
            );
        }
    }
}
