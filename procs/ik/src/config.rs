//! Adapter from the robot configuration (`rt-config`) to this crate's plain parameter types.
//!
//! The algorithm never reads configuration itself; a process or the CLI loads an
//! [`rt_config::Config`] and builds a [`Body`] from its `robot` section once.

use nalgebra::Vector3;
use rt_config::{JointConfig, RobotConfig};
use shm_types::LEGS;

use crate::geometry::{Body, BodyError, JointLimit, LegGeometry, LegMount};

/// The joint-angle limits (rad) implied by a joint's servo limits, direction and offset.
pub fn joint_limit(joint: &JointConfig) -> JointLimit {
    let (min, max) = joint.theta_limits_rad();
    JointLimit { min, max }
}

impl Body {
    /// The body described by the configuration: shared link lengths from `robot.leg`, each
    /// leg's mount and its joint limits (from its servo limits) from `robot.legs[i]`.
    ///
    /// # Errors
    /// [`BodyError`] if a value is unusable. A configuration that passed
    /// `rt_config::Config::validate` always converts.
    pub fn from_config(robot: &RobotConfig) -> Result<Body, BodyError> {
        let dims = &robot.leg;
        let mounts: [LegMount; LEGS] = core::array::from_fn(|i| {
            let leg = &robot.legs[i];
            LegMount {
                x: leg.mount_x_m,
                y: leg.mount_y_m,
                yaw: leg.mount_yaw_rad(),
            }
        });
        let geometries: [LegGeometry; LEGS] = core::array::from_fn(|i| LegGeometry {
            d1: dims.d1,
            d2: dims.d2,
            a3: dims.a3,
            a4: dims.a4,
            a5: dims.a5,
            limits: robot.legs[i].joints.each_ref().map(joint_limit),
        });
        Body::with_geometries(mounts, geometries)
    }
}

/// The ik process's start-time check as a [`rt_config::ProcessCheck`]: builds the
/// [`crate::node::IkNode`] that [`crate::process::run`] builds at its start and names the
/// leg it refuses (issue 25: `hexapod config check` refuses what ik would refuse).
pub fn check_config(cfg: &rt_config::Config) -> Vec<rt_config::Issue> {
    match crate::node::IkNode::new(&cfg.robot) {
        Ok(_) => Vec::new(),
        Err(e) => vec![rt_config::Issue {
            key: format!("robot.legs[{}]", usize::from(e.leg.number()) - 1),
            reason: format!("ik refuses the geometry: {e}"),
            location: None,
        }],
    }
}

/// The default foot points in S0 (the columns of the thesis's matrix L, eq. 6.19): each foot
/// `stance_radius_m` out from its mount point along the mount yaw, at z = −standing height.
pub fn default_foot_points(robot: &RobotConfig) -> [Vector3<f64>; LEGS] {
    robot.default_foot_points().map(Vector3::from)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{IkOutcome, LegId};
    use core::f64::consts::PI;
    use rt_config::Config;

    #[test]
    fn default_configuration_is_the_estimated_body() {
        let cfg = Config::default();
        let body = Body::from_config(&cfg.robot).expect("defaults convert");
        let est = Body::default_estimate();
        for id in LegId::ALL {
            let (a, b) = (body.leg(id), est.leg(id));
            assert_eq!(a.geometry().d1, b.geometry().d1);
            assert_eq!(a.geometry().a5, b.geometry().a5);
            assert!((a.mount().x - b.mount().x).abs() < 1e-15);
            assert!((a.mount().y - b.mount().y).abs() < 1e-15);
            assert!((a.mount().yaw - b.mount().yaw).abs() < 1e-15);
            for (la, lb) in a.geometry().limits.iter().zip(b.geometry().limits.iter()) {
                assert!((la.min - lb.min).abs() < 1e-12 && (la.max - lb.max).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn mirrored_and_offset_servos_give_the_right_joint_limits() {
        let mut cfg = Config::default();
        let j = &mut cfg.robot.legs[0].joints[1];
        j.direction = -1;
        j.offset_deg = 10.0;
        j.min_deg = 100.0;
        j.max_deg = 250.0;
        let l = joint_limit(j);
        // servo = 180 − Θ + 10: 100° at Θ = 90°, 250° at Θ = −60°.
        assert!((l.min - (-60f64).to_radians()).abs() < 1e-12);
        assert!((l.max - 90f64.to_radians()).abs() < 1e-12);
        let body = Body::from_config(&cfg.robot).unwrap();
        assert_eq!(body.legs()[0].geometry().limits[1], l);
        assert!((body.legs()[1].geometry().limits[1].max - 0.75 * PI).abs() < 1e-12);
    }

    #[test]
    fn default_stance_is_solved_straight_down_for_every_leg() {
        let cfg = Config::default();
        let body = Body::from_config(&cfg.robot).unwrap();
        let feet = default_foot_points(&cfg.robot);
        let dirs = [-Vector3::z(); LEGS];
        for (i, out) in body.solve_body(&feet, &dirs).iter().enumerate() {
            let IkOutcome::Solved(q) = out else {
                panic!("leg {}: {out:?}", i + 1);
            };
            // The leg points straight out along its mount yaw, without roll.
            assert!(q.0[0].abs() < 1e-12 && q.0[1].abs() < 1e-12, "{q:?}");
            let fk = body.forward_leg(LegId::from_index(i).unwrap(), q);
            assert!((fk.point - feet[i]).norm() < 1e-12);
            assert!((feet[i].z + cfg.robot.standing_height_m).abs() < 1e-15);
        }
    }

    #[test]
    fn invalid_configuration_values_are_refused_not_used() {
        let mut cfg = Config::default();
        cfg.robot.leg.a3 = -0.01;
        let err = Body::from_config(&cfg.robot).unwrap_err();
        assert_eq!(err.leg, LegId::new(1).unwrap());
    }
}
