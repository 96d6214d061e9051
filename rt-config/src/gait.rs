//! Gait planner parameters (thesis 6.3, table 6.1) and body pose limits (6.2).

use serde::{Deserialize, Serialize};
use shm_types::Gait;

/// Gait planner parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaitConfig {
    /// [T] one full gait cycle, seconds; in tripod each set is in stance for T/2.
    pub step_time_s: f64,
    /// [T_e] duration of the lift and again of the placement of a swinging foot, seconds.
    pub lift_time_s: f64,
    /// [T_s] compute step of the planner, seconds.
    pub period_s: f64,
    /// [z_d] foot lift height in swing, metres.
    pub lift_height_m: f64,
    /// [a_m] acceleration limit of the stance feet, m/s².
    pub accel_max_mps2: f64,
    /// Highest commanded walking speed, m/s.
    pub max_speed_mps: f64,
    /// Highest commanded yaw rate, rad/s.
    pub max_yaw_rate_radps: f64,
    /// Gait at start-up (`"tripod"`, `"ripple"` or `"wave"`).
    pub default_gait: Gait,
    /// Lowest commanded body height (S0 above the ground), metres.
    pub min_height_m: f64,
    /// Highest commanded body height, metres.
    pub max_height_m: f64,
    /// Largest body yaw (magnitude), degrees.
    pub max_yaw_deg: f64,
    /// Largest body pitch (magnitude), degrees.
    pub max_pitch_deg: f64,
    /// Largest body roll (magnitude), degrees.
    pub max_roll_deg: f64,
}

impl GaitConfig {
    /// Largest body yaw, radians.
    pub fn max_yaw_rad(&self) -> f64 {
        self.max_yaw_deg.to_radians()
    }
    /// Largest body pitch, radians.
    pub fn max_pitch_rad(&self) -> f64 {
        self.max_pitch_deg.to_radians()
    }
    /// Largest body roll, radians.
    pub fn max_roll_rad(&self) -> f64 {
        self.max_roll_deg.to_radians()
    }
}
