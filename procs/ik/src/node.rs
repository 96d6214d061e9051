//! The IK node core: one `FootTargets` sample in, one `JointTargets` sample out, without a
//! clock or IPC. The IK process (`crate::process`) drives it on every new sample, the replay
//! in virtual time.
//!
//! A rejected leg (a refused or non-finite target) keeps its last angles, so the bus never
//! receives a NaN or a jump; clamped legs are published with their clamp flags. Before the
//! first sample every leg holds the standing pose.

use nalgebra::Vector3;
use shm_types::{clamp, FootTargets, IkStatus, JointTargets, JOINTS_PER_LEG, LEGS};

use crate::targets::{joint_targets, IkCounters, LegStatus};
use crate::{Body, BodyError, ClampReasons, IkOutcome, JointAngles};

/// The IK node core. See the module documentation.
#[derive(Debug, Clone)]
pub struct IkNode {
    body: Body,
    hold: [JointAngles; LEGS],
    counters: IkCounters,
    bad_samples: u64,
}

impl IkNode {
    /// The node of the robot's geometry, holding the standing pose.
    ///
    /// # Errors
    /// [`BodyError`] when the geometry is not a valid body.
    pub fn new(robot: &rt_config::RobotConfig) -> Result<Self, BodyError> {
        let body = Body::from_config(robot)?;
        let hold = standing_hold(&body, robot);
        Ok(IkNode {
            body,
            hold,
            counters: IkCounters::default(),
            bad_samples: 0,
        })
    }

    /// Solves one sample into joint targets (unstamped); `None` for a non-finite sample
    /// (counted, nothing published).
    pub fn on_feet(&mut self, feet: &FootTargets) -> Option<JointTargets> {
        if !feet.is_finite() {
            self.bad_samples += 1;
            return None;
        }
        Some(solve_sample(
            &self.body,
            feet,
            &mut self.hold,
            &mut self.counters,
        ))
    }

    /// Takes over the held angles of `joints` (the last joint targets of the IK process this
    /// one replaces): the only state the IK has. A leg whose next target is refused then
    /// holds what the bus holds, not the standing pose. Non-finite legs are ignored.
    pub fn seed(&mut self, joints: &JointTargets) {
        for (held, q) in self.hold.iter_mut().zip(&joints.angles) {
            if q.iter().all(|a| a.is_finite()) {
                held.0.copy_from_slice(q);
            }
        }
    }

    /// Leg outcome counts.
    pub fn counters(&self) -> &IkCounters {
        &self.counters
    }

    /// Samples refused as non-finite.
    pub fn bad_samples(&self) -> u64 {
        self.bad_samples
    }

    /// Errors to report: refused samples and rejected legs.
    pub fn errors(&self) -> u64 {
        self.bad_samples + self.counters.rejected
    }
}

/// The clamp bits of the message for the IK's clamp reasons.
pub fn clamp_bits(reasons: ClampReasons) -> u8 {
    let mut bits = 0;
    if reasons.contains(ClampReasons::OUT_OF_REACH) || reasons.contains(ClampReasons::TOO_CLOSE) {
        bits |= clamp::REACH;
    }
    if reasons.contains(ClampReasons::SINGULAR) {
        bits |= clamp::DEGENERATE;
    }
    for (j, bit) in clamp::JOINT.iter().enumerate() {
        if reasons.is_joint_limited(j + 1) {
            bits |= bit;
        }
    }
    bits
}

/// Solves one `FootTargets` sample into a `JointTargets` message (unstamped), updating the
/// held angles of the legs that solved.
fn solve_sample(
    body: &Body,
    feet: &FootTargets,
    hold: &mut [JointAngles; LEGS],
    counters: &mut IkCounters,
) -> JointTargets {
    let points: [Vector3<f64>; LEGS] = feet.feet.map(Vector3::from);
    let dirs: [Vector3<f64>; LEGS] = feet.directions.map(Vector3::from);
    let outcomes: [IkOutcome; LEGS] = body.solve_body(&points, &dirs);
    counters.record(&outcomes);
    let set = joint_targets(&outcomes, hold);
    let mut msg = JointTargets::default();
    for (leg, held) in hold.iter_mut().enumerate() {
        let q = set.leg(leg).unwrap_or(*held);
        msg.angles[leg].copy_from_slice(&q.0[..JOINTS_PER_LEG]);
        let (status, bits) = match set.status[leg] {
            LegStatus::Solved => (IkStatus::Solved, 0),
            LegStatus::Clamped(r) => (IkStatus::Clamped, clamp_bits(r)),
            LegStatus::Held(_) => (IkStatus::Rejected, 0),
        };
        if status != IkStatus::Rejected {
            *held = q;
        }
        msg.ik_status[leg] = status.code();
        msg.clamp_flags[leg] = bits;
    }
    msg
}

/// The held angles before the first sample: the standing pose (the default foot points,
/// feet straight down); a leg whose standing pose does not solve holds all zeros. The web
/// view draws it before the first joint targets arrive.
pub fn standing_hold(body: &Body, robot: &rt_config::RobotConfig) -> [JointAngles; LEGS] {
    let standing = crate::default_foot_points(robot);
    let down = Vector3::new(0.0, 0.0, -1.0);
    let outcomes = body.solve_body(&standing, &[down; LEGS]);
    core::array::from_fn(|leg| match outcomes[leg] {
        IkOutcome::Solved(q) | IkOutcome::Clamped { angles: q, .. } => q,
        IkOutcome::Rejected(_) => JointAngles([0.0; JOINTS_PER_LEG]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standing_feet_solve_and_bad_samples_are_refused() {
        let cfg = rt_config::Config::default();
        let mut n = IkNode::new(&cfg.robot).unwrap();
        let mut f = FootTargets::default();
        let standing = crate::default_foot_points(&cfg.robot);
        for (leg, p) in standing.iter().enumerate() {
            f.feet[leg] = [p.x, p.y, p.z];
            f.directions[leg] = [0.0, 0.0, -1.0];
        }
        let j = n.on_feet(&f).unwrap();
        assert!(j.is_finite());
        assert_eq!(n.counters().solved, 6);
        f.feet[2][0] = f64::NAN;
        assert!(n.on_feet(&f).is_none());
        assert_eq!(n.bad_samples(), 1);
        // A refused target (a zero foot direction) is held: the leg keeps its angles.
        f.feet[2] = [standing[2].x, standing[2].y, standing[2].z];
        f.directions[2] = [0.0; 3];
        let k = n.on_feet(&f).unwrap();
        assert!(k.is_finite());
        assert_eq!(k.angles[2], j.angles[2]);
        assert_eq!(k.ik_status[2], IkStatus::Rejected.code());
        assert_eq!(n.counters().rejected, 1);
    }
}
