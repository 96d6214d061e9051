//! Gait parameters (thesis table 6.1) and their validation.

use core::fmt;

/// Parameters of the gait planner. All SI units.
///
/// The defaults are those of the project's default configuration (`rt-config`), plus the
/// few values that configuration does not carry (stroke limit, pose rates), except the top
/// speed: 0.08 m/s (a 40 mm tripod stroke) rather than the configuration's 0.10 m/s, the
/// fastest at which every foot target stays reachable on the default leg geometry over the
/// whole configured pose range (see `tests/reach.rs`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitParams {
    /// [T] tripod cycle time, s. Every gait swings a foot for T/2; see [`crate::Gait`].
    pub step_time: f64,
    /// [T_e] duration of the lift, and again of the placement, of a swinging foot, s.
    pub lift_time: f64,
    /// [z_d] lift height of a swinging foot, m.
    pub lift_height: f64,
    /// [a_m] acceleration limit of the stance feet, m/s² (thesis: 1.5).
    pub accel_max: f64,
    /// Highest walking speed of the body centre, m/s.
    pub max_speed: f64,
    /// Highest yaw rate, rad/s.
    pub max_yaw_rate: f64,
    /// Longest stance stroke of any foot (distance a stance foot travels over its stance at
    /// constant speed), m. This caps the speed of the slower gaits and of walking while turning
    /// so that the feet stay in reach; the default is `max_speed · T/2`, the tripod stroke at
    /// top speed.
    pub max_stride: f64,
    /// Lowest body height (S0 above the ground), m.
    pub min_height: f64,
    /// Highest body height, m.
    pub max_height: f64,
    /// Largest body yaw Ψ (magnitude), rad.
    pub max_yaw: f64,
    /// Largest body pitch Θ (magnitude), rad.
    pub max_pitch: f64,
    /// Largest body roll Φ (magnitude), rad.
    pub max_roll: f64,
    /// Fastest change of a body Euler angle, rad/s.
    pub max_tilt_rate: f64,
    /// Fastest change of the body height, m/s.
    pub max_height_rate: f64,
}

impl Default for GaitParams {
    fn default() -> Self {
        GaitParams {
            step_time: 1.0,
            lift_time: 0.25,
            lift_height: 0.03,
            accel_max: 1.5,
            max_speed: 0.08,
            max_yaw_rate: 0.5,
            max_stride: 0.04,
            min_height: 0.04,
            max_height: 0.10,
            max_yaw: 15f64.to_radians(),
            max_pitch: 10f64.to_radians(),
            max_roll: 10f64.to_radians(),
            max_tilt_rate: 0.5,
            max_height_rate: 0.05,
        }
    }
}

/// A gait parameter that cannot work.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub struct ParamError {
    /// Field of [`GaitParams`].
    pub param: &'static str,
    /// What is wrong with it.
    pub reason: &'static str,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "gait parameter `{}`: {}", self.param, self.reason)
    }
}

impl std::error::Error for ParamError {}

impl GaitParams {
    /// Swing duration of every gait, s: T/2.
    pub fn swing_time(&self) -> f64 {
        0.5 * self.step_time
    }

    /// Checks every field.
    ///
    /// # Errors
    /// The first field that is not finite, not positive where it must be, or inconsistent
    /// with another (lift and placement must fit in the swing: `2 T_e ≤ T/2`).
    pub fn validate(&self) -> Result<(), ParamError> {
        let positive = [
            ("step_time", self.step_time),
            ("lift_time", self.lift_time),
            ("lift_height", self.lift_height),
            ("accel_max", self.accel_max),
            ("max_speed", self.max_speed),
            ("max_stride", self.max_stride),
            ("min_height", self.min_height),
            ("max_height", self.max_height),
            ("max_tilt_rate", self.max_tilt_rate),
            ("max_height_rate", self.max_height_rate),
        ];
        for (param, v) in positive {
            if !v.is_finite() {
                return Err(ParamError {
                    param,
                    reason: "must be a finite number",
                });
            }
            if v <= 0.0 {
                return Err(ParamError {
                    param,
                    reason: "must be greater than zero",
                });
            }
        }
        let non_negative = [
            ("max_yaw_rate", self.max_yaw_rate),
            ("max_yaw", self.max_yaw),
            ("max_pitch", self.max_pitch),
            ("max_roll", self.max_roll),
        ];
        for (param, v) in non_negative {
            if !v.is_finite() {
                return Err(ParamError {
                    param,
                    reason: "must be a finite number",
                });
            }
            if v < 0.0 {
                return Err(ParamError {
                    param,
                    reason: "must not be negative",
                });
            }
        }
        if 2.0 * self.lift_time > self.swing_time() {
            return Err(ParamError {
                param: "lift_time",
                reason: "lift and placement (2 T_e) must fit into the swing (T/2)",
            });
        }
        if self.min_height > self.max_height {
            return Err(ParamError {
                param: "min_height",
                reason: "must not exceed max_height",
            });
        }
        for (param, v) in [
            ("max_yaw", self.max_yaw),
            ("max_pitch", self.max_pitch),
            ("max_roll", self.max_roll),
        ] {
            if v >= core::f64::consts::FRAC_PI_2 {
                return Err(ParamError {
                    param,
                    reason: "must be below 90 degrees",
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        assert_eq!(GaitParams::default().validate(), Ok(()));
    }

    #[test]
    fn rejects_bad_values_by_name() {
        let p = GaitParams {
            step_time: f64::NAN,
            ..GaitParams::default()
        };
        assert_eq!(p.validate().unwrap_err().param, "step_time");
        let p = GaitParams {
            lift_height: -0.01,
            ..GaitParams::default()
        };
        assert_eq!(p.validate().unwrap_err().param, "lift_height");
        let p = GaitParams {
            lift_time: 0.3,
            ..GaitParams::default()
        };
        assert_eq!(p.validate().unwrap_err().param, "lift_time");
        let p = GaitParams {
            min_height: 0.2,
            ..GaitParams::default()
        };
        assert_eq!(p.validate().unwrap_err().param, "min_height");
        let p = GaitParams {
            max_roll: 2.0,
            ..GaitParams::default()
        };
        assert_eq!(p.validate().unwrap_err().param, "max_roll");
    }
}
