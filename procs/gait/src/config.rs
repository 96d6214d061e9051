//! Adapter from the controller's configuration (`rt-config`) to the planner's plain types.
//! The planner itself never reads configuration.

use nalgebra::Vector3;

use crate::{GaitParams, LEGS};

impl GaitParams {
    /// Parameters from the `[gait]` table. The values the table does not carry keep their
    /// defaults, except the stroke limit, which follows the configured speed and step time:
    /// `max_stride = max_speed · T/2` (the tripod stroke at top speed).
    pub fn from_config(g: &rt_config::GaitConfig) -> Self {
        let d = GaitParams::default();
        GaitParams {
            step_time: g.step_time_s,
            lift_time: g.lift_time_s,
            lift_height: g.lift_height_m,
            accel_max: g.accel_max_mps2,
            max_speed: g.max_speed_mps,
            max_yaw_rate: g.max_yaw_rate_radps,
            max_stride: g.max_speed_mps * 0.5 * g.step_time_s,
            min_height: g.min_height_m,
            max_height: g.max_height_m,
            max_yaw: g.max_yaw_rad(),
            max_pitch: g.max_pitch_rad(),
            max_roll: g.max_roll_rad(),
            ..d
        }
    }
}

/// The default foot points (the thesis's matrix L) of a configured robot, in S0, m.
pub fn default_feet(robot: &rt_config::RobotConfig) -> [Vector3<f64>; LEGS] {
    robot.default_foot_points().map(Vector3::from)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GaitPlanner;

    #[test]
    fn shipped_configuration_makes_a_planner_with_the_default_parameters() {
        let cfg = rt_config::Config::default();
        let params = GaitParams::from_config(&cfg.gait);
        assert_eq!(params.validate(), Ok(()));
        // The crate's defaults mirror the shipped configuration.
        let d = GaitParams::default();
        assert_eq!(params.step_time, d.step_time);
        assert_eq!(params.lift_time, d.lift_time);
        assert_eq!(params.lift_height, d.lift_height);
        assert_eq!(params.accel_max, d.accel_max);
        assert_eq!(params.max_stride, params.max_speed * 0.5 * params.step_time);
        assert!((params.max_pitch - d.max_pitch).abs() < 1e-15);
        let feet = default_feet(&cfg.robot);
        assert_eq!(feet, crate::tests::default_feet());
        let p = GaitPlanner::new(params, feet).unwrap();
        assert_eq!(p.last_output().feet, feet);
        assert_eq!(cfg.gait.default_gait, crate::Gait::Tripod);
    }
}
