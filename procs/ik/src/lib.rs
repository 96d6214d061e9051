//! Inverse kinematics: foot targets -> 30 joint angles.

mod dh;
mod geometry;
mod solve;

pub use dh::{DhRow, FootPose};
pub use geometry::{
    Body, BodyError, GeometryError, JointLimit, Leg, LegGeometry, LegId, LegMount, JOINTS_PER_LEG,
    LEG_COUNT,
};
pub use solve::{
    ClampReasons, IkError, IkOutcome, JointAngles, LIMIT_TOLERANCE, MAX_TARGET_COORD,
    REACH_TOLERANCE, SINGULAR_SINE,
};
