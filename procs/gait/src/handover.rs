//! Where a starting gait process takes up the walk: the hand-over of the planner's state
//! between gait processes, and the resume rule of a restart.
//!
//! # The state
//!
//! The driving gait process publishes its node's whole state as a `GaitState` sample
//! (`hexapod/<instance>/gait/state`, role `ACTIVE`) after every step:
//! [`GaitNode::save_state`] writes it (leg phases and offsets, foot positions, velocities and
//! accelerations, swing timing and landing points, the clock, the twist, the tracked pose,
//! odometry, a pending or running gait switch, the last command and the step times) into a
//! preallocated message, no allocation; [`GaitNode::restore_state`] reads it back, and the
//! restored node continues bit for bit (unit-tested at hundreds of cut points).
//!
//! # A swap (`hexapod swap gait`, make before break)
//!
//! ```text
//!   supervisor        old gait (driving)                 new gait (HEXAPOD_SWAP_FROM=<old pid>)
//!      | spawn ---------------------------------------->  subscribes, publishes nothing but
//!      |                                                  a STANDBY sample; beats Ready
//!      | <-------------------------------------------------- ready
//!      | SIGTERM --> stops between two steps, publishes
//!      |             its state once more as FINAL  ----->  restores it exactly; steps at
//!      |             waits until the new one publishes <--  the old one's next tick
//!      |             (at most HANDOVER_WAIT), exits
//! ```
//!
//! So the bus sees one step per period across the swap: no step is lost (the new process
//! steps when the old one would have) and none is repeated unless the hand-over itself is
//! later than a period (then the bus holds the last targets for that long, one repeated
//! sample). A candidate that never gets a FINAL state (the old one died during the swap)
//! takes over by the restart rule below once the old one has been silent for
//! [`STANDBY_SILENCE_NS`].
//!
//! # The resume rule of a start ([`resume`])
//!
//! In this order:
//!
//! 1. a **FINAL** state of another gait process: restored exactly ([`Resumed::Handover`]);
//! 2. an **ACTIVE** state of another gait process whose last step is at most
//!    `safety.motors_off_ms` old (the bus holds that step's targets until then, so the robot
//!    stands where that state says): restored, every motion stopped
//!    ([`GaitNode::resume_paused`]: twist, foot velocities and pose rates zero, the clock
//!    and every leg's phase and swing where they were), so it ramps up within a_m
//!    ([`Resumed::Paused`]);
//! 3. the **last joint targets** (ik's latest `JointTargets`, which the bus holds): the feet
//!    by forward kinematics, feet in the air put down in place ([`Resumed::Joints`]);
//! 4. the **measured joint positions** (the bus's `ServoFeedback` through
//!    [`measured_angles`], every servo read), when the caller passes them: the same from
//!    where the servos are ([`Resumed::Positions`]). The gait process does not pass them:
//!    at the set's first start the servos' power-up positions are no pose to walk from, and
//!    a restart has ik's joint targets;
//! 5. nothing of these (the first start of the set): the default feet ([`Resumed::Default`]).
//!
//! A `GaitState` lives in its publisher's memory (iceoryx2 keeps a publisher's history
//! itself), so after a `kill -9` of gait there is no state to take over: a restarted gait
//! resumes from the joint targets (rule 3), and never jumps to the default feet while the
//! robot stands elsewhere.

use hexapod_ik::{Body, JointAngles, LegId};
use nalgebra::Vector3;
use shm_types::{
    gait_role, GaitState, JointTargets, ServoFeedback, TeleopCommand, JOINTS_PER_LEG, LEGS,
    NOT_AVAILABLE_US, SERVOS,
};

use crate::GaitNode;

/// A standing-by gait process takes over by the resume rule once no state of the driving
/// one has arrived for this long, ns (10 periods of the default 10 ms).
pub const STANDBY_SILENCE_NS: u64 = 100_000_000;

/// A stopping gait process that handed its state to a standby waits at most this long for
/// the standby's first own sample before it exits anyway, ns.
pub const HANDOVER_WAIT_NS: u64 = 500_000_000;

/// What a start resumed from (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resumed {
    /// The FINAL state of the process it replaces, exactly.
    Handover {
        /// Publisher of the state.
        pid: u32,
    },
    /// A recent ACTIVE state, with every motion stopped.
    Paused {
        /// Publisher of the state.
        pid: u32,
        /// Age of its last step, ms.
        age_ms: u64,
    },
    /// Forward kinematics of the last joint targets.
    Joints,
    /// Forward kinematics of the measured joint positions.
    Positions,
    /// The default feet.
    Default,
}

impl Resumed {
    /// A short name for logs and status.
    pub fn as_str(&self) -> &'static str {
        match self {
            Resumed::Handover { .. } => "handover",
            Resumed::Paused { .. } => "paused state",
            Resumed::Joints => "joint targets",
            Resumed::Positions => "measured positions",
            Resumed::Default => "default feet",
        }
    }
}

/// What a starting gait process found to resume from.
#[derive(Debug, Clone, Copy, Default)]
pub struct ResumeInputs<'a> {
    /// The newest `GaitState` of another gait process.
    pub state: Option<&'a GaitState>,
    /// The newest `JointTargets`.
    pub joints: Option<&'a JointTargets>,
    /// The newest `ServoFeedback`, converted to joint angles (every servo read).
    pub positions: Option<&'a [[f64; JOINTS_PER_LEG]; LEGS]>,
    /// The newest `TeleopCommand`.
    pub command: Option<&'a TeleopCommand>,
}

/// Applies the resume rule (module documentation) to `node` at `now_ns`; `max_age_ns` is the
/// oldest ACTIVE state taken over (`safety.motors_off_ms`). Returns what it resumed from.
pub fn resume(
    node: &mut GaitNode,
    body: &Body,
    max_age_ns: u64,
    now_ns: u64,
    inputs: &ResumeInputs<'_>,
) -> Resumed {
    if let Some(s) = inputs.state {
        match s.role {
            gait_role::FINAL if node.restore_state(s).is_ok() => {
                return Resumed::Handover { pid: s.pid };
            }
            gait_role::ACTIVE => {
                let age = now_ns.saturating_sub(s.last_step_ns);
                if age <= max_age_ns && node.resume_paused(s, now_ns).is_ok() {
                    return Resumed::Paused {
                        pid: s.pid,
                        age_ms: age / 1_000_000,
                    };
                }
            }
            _ => {}
        }
    }
    if let Some(j) = inputs.joints.filter(|j| j.is_finite() && j.stamp.seq > 0) {
        node.resume_from_feet(&feet_of(body, &j.angles), inputs.command);
        return Resumed::Joints;
    }
    if let Some(q) = inputs.positions {
        node.resume_from_feet(&feet_of(body, q), inputs.command);
        return Resumed::Positions;
    }
    Resumed::Default
}

/// The foot points in S0 of joint angles `angles` (`[leg][joint]`, rad), by forward
/// kinematics.
pub fn feet_of(body: &Body, angles: &[[f64; JOINTS_PER_LEG]; LEGS]) -> [Vector3<f64>; LEGS] {
    core::array::from_fn(|i| {
        let leg = LegId::ALL[i];
        body.forward_leg(leg, &JointAngles(angles[i])).point
    })
}

/// The joint angles of a `ServoFeedback` through the joint calibration of `robot`, when every
/// servo has been read.
pub fn measured_angles(
    robot: &rt_config::RobotConfig,
    fb: &ServoFeedback,
) -> Option<[[f64; JOINTS_PER_LEG]; LEGS]> {
    if fb.stamp.seq == 0 || fb.position_age_us.contains(&NOT_AVAILABLE_US) {
        return None;
    }
    let mut q = [[0.0; JOINTS_PER_LEG]; LEGS];
    for (k, &counts) in fb.position.iter().enumerate().take(SERVOS) {
        let (leg, joint) = (k / JOINTS_PER_LEG, k % JOINTS_PER_LEG);
        q[leg][joint] = robot.joint(leg, joint)?.counts_to_theta(counts);
    }
    Some(q)
}
