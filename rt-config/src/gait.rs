//! Gait planner parameters (thesis 6.3, table 6.1) and body pose limits (6.2).

use serde::{Deserialize, Serialize};

/// Gait pattern.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GaitKind {
    /// Two alternating sets {1,3,5} and {2,4,6}; duty factor 1/2 (the thesis's gait).
    Tripod,
    /// Pairs of legs swing in turn; duty factor 2/3, at least four feet on the ground.
    Ripple,
    /// One leg swings at a time; duty factor 5/6, at least five feet on the ground.
    Wave,
}

impl GaitKind {
    /// The name used in configuration files and the teleop protocol.
    pub fn as_str(self) -> &'static str {
        match self {
            GaitKind::Tripod => "tripod",
            GaitKind::Ripple => "ripple",
            GaitKind::Wave => "wave",
        }
    }
}

impl core::fmt::Display for GaitKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl core::str::FromStr for GaitKind {
    type Err = UnknownGait;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "tripod" => Ok(GaitKind::Tripod),
            "ripple" => Ok(GaitKind::Ripple),
            "wave" => Ok(GaitKind::Wave),
            _ => Err(UnknownGait),
        }
    }
}

/// A gait name other than `tripod`, `ripple` or `wave`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownGait;

impl core::fmt::Display for UnknownGait {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("unknown gait (expected tripod, ripple or wave)")
    }
}

impl std::error::Error for UnknownGait {}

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
    /// Gait at start-up.
    pub default_gait: GaitKind,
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
