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

/// The gait process's start-time check as a [`rt_config::ProcessCheck`]: builds what
/// [`crate::process::run`] builds at its start ([`crate::GaitNode::new`]: the planner from
/// `[gait]` and the default feet; the IK body of `[robot]`) and turns each refusal into an
/// issue naming the key, so `hexapod config check` refuses what gait would refuse after the
/// launch (issue 25).
pub fn check_config(cfg: &rt_config::Config) -> Vec<rt_config::Issue> {
    let mut issues = Vec::new();
    if let Err(e) = crate::GaitNode::new(cfg) {
        let g = &cfg.gait;
        let (key, reason) = match e {
            crate::GaitError::TurnTooFast => (
                "gait.max_speed_mps".to_owned(),
                format!(
                    "gait refuses it: {e} (gait.max_speed_mps = {}, gait.max_yaw_rate_radps = {}, \
                     gait.accel_max_mps2 = {}): lower the speed or the yaw rate",
                    short(g.max_speed_mps),
                    short(g.max_yaw_rate_radps),
                    short(g.accel_max_mps2)
                ),
            ),
            crate::GaitError::Param(p) => (
                param_key(p.param).to_owned(),
                format!("gait refuses it: {e}"),
            ),
            _ => ("robot.legs".to_owned(), format!("gait refuses it: {e}")),
        };
        issues.push(rt_config::Issue {
            key,
            reason,
            location: None,
        });
    }
    if let Err(e) = hexapod_ik::Body::from_config(&cfg.robot) {
        issues.push(rt_config::Issue {
            key: format!("robot.legs[{}]", usize::from(e.leg.number()) - 1),
            reason: format!("gait refuses the geometry: {e}"),
            location: None,
        });
    }
    issues
}

/// A number as a person writes it: `2`, `0.5`, `1e308` (not 309 digits).
fn short(v: f64) -> String {
    if v != 0.0 && !(1e-3..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// The configuration key of a [`GaitParams`] field.
fn param_key(param: &str) -> &'static str {
    match param {
        "step_time" => "gait.step_time_s",
        "lift_time" => "gait.lift_time_s",
        "lift_height" => "gait.lift_height_m",
        "accel_max" => "gait.accel_max_mps2",
        "max_speed" | "max_stride" => "gait.max_speed_mps",
        "max_yaw_rate" => "gait.max_yaw_rate_radps",
        "min_height" => "gait.min_height_m",
        "max_height" => "gait.max_height_m",
        "max_yaw" => "gait.max_yaw_deg",
        "max_pitch" => "gait.max_pitch_deg",
        "max_roll" => "gait.max_roll_deg",
        _ => "gait",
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
    fn the_start_check_names_the_key_gait_refuses() {
        assert!(check_config(&rt_config::Config::default()).is_empty());
        for speed in [2.0, 1e308] {
            let mut cfg = rt_config::Config::default();
            cfg.gait.max_speed_mps = speed;
            // rt-config's own validation takes it; the planner does not.
            assert!(cfg.validate().is_ok());
            let issues = check_config(&cfg);
            assert_eq!(issues.len(), 1, "{issues:?}");
            assert_eq!(issues[0].key, "gait.max_speed_mps");
            assert!(
                issues[0].reason.contains("exceeds a_m/2"),
                "{}",
                issues[0].reason
            );
        }
    }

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
