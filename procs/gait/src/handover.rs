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
//! 4. the **targets the bus holds** (the bus's `ServoFeedback.target`, every servo's last
//!    written target, through the joint calibration), when the caller passes them: the
//!    same as rule 3 from the bus's side, for a restart of gait while ik is down too (ik's
//!    new publisher has no joint targets yet) ([`Resumed::BusTargets`]);
//! 5. the **measured joint positions** (the bus's `ServoFeedback` through
//!    [`measured_angles`], every servo read), when the caller passes them: the same from
//!    where the servos are ([`Resumed::Positions`]).
//!
//!    The gait process passes 4 and 5 only while the bus says it drives the servos from
//!    targets it had (`running` or `holding`, [`bus_view_to_resume_from`]). At the set's
//!    first start the bus is `waiting` (no targets ever), and the servos' power-up positions
//!    are no pose to walk from;
//! 6. nothing of these (the first start of the set): the default feet ([`Resumed::Default`]).
//!
//! A `GaitState` lives in its publisher's memory (iceoryx2 keeps a publisher's history
//! itself), so after a `kill -9` of gait there is no state to take over: a restarted gait
//! resumes from the joint targets (rule 3), and never jumps to the default feet while the
//! robot stands elsewhere.

use hexapod_ik::{Body, JointAngles, LegId};
use nalgebra::Vector3;
use shm_types::{
    gait_role, BusState, BusStats, GaitState, JointTargets, ServoFeedback, TeleopCommand,
    JOINTS_PER_LEG, LEGS, NOT_AVAILABLE_US, NO_COUNTS, SERVOS,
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
    /// Forward kinematics of the targets the bus holds.
    BusTargets,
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
            Resumed::BusTargets => "the bus's targets",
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
    /// The targets the bus holds (`ServoFeedback.target`), as joint angles.
    pub bus_targets: Option<&'a [[f64; JOINTS_PER_LEG]; LEGS]>,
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
    if let Some(q) = inputs.bus_targets {
        node.resume_from_feet(&feet_of(body, q), inputs.command);
        return Resumed::BusTargets;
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

/// What the bus's view gives to resume from (rules 4 and 5).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BusView {
    /// The targets the bus holds, as joint angles, when it holds one for every servo.
    pub targets: Option<[[f64; JOINTS_PER_LEG]; LEGS]>,
    /// The measured positions, when every servo has been read.
    pub positions: Option<[[f64; JOINTS_PER_LEG]; LEGS]>,
}

/// The bus's held targets and measured joint angles to resume from (rules 4 and 5), only
/// while the bus drives the servos from targets it had (`stats` says `running` or
/// `holding`: the motors are on and hold a pose the gait once planned); nothing at the set's
/// first start (`waiting`), after motors-off or while the line is down.
pub fn bus_view_to_resume_from(
    robot: &rt_config::RobotConfig,
    stats: Option<&BusStats>,
    fb: Option<&ServoFeedback>,
) -> BusView {
    let driving =
        stats.is_some_and(|s| matches!(s.state(), Ok(BusState::Running | BusState::Holding)));
    match fb {
        Some(fb) if driving && fb.stamp.seq > 0 => BusView {
            targets: angles_of(robot, &fb.target),
            positions: measured_angles(robot, fb),
        },
        _ => BusView::default(),
    }
}

/// Joint angles of 30 servo positions in bus order, `None` if one is [`NO_COUNTS`].
fn angles_of(
    robot: &rt_config::RobotConfig,
    counts: &[u16; SERVOS],
) -> Option<[[f64; JOINTS_PER_LEG]; LEGS]> {
    let mut q = [[0.0; JOINTS_PER_LEG]; LEGS];
    for (k, &c) in counts.iter().enumerate() {
        if c == NO_COUNTS {
            return None;
        }
        let (leg, joint) = (k / JOINTS_PER_LEG, k % JOINTS_PER_LEG);
        q[leg][joint] = robot.joint(leg, joint)?.counts_to_theta(c);
    }
    Some(q)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A feedback sample with every servo read at the angles `q`.
    fn feedback_at(
        robot: &rt_config::RobotConfig,
        q: &[[f64; JOINTS_PER_LEG]; LEGS],
    ) -> ServoFeedback {
        let mut fb = ServoFeedback::default();
        fb.stamp.seq = 7;
        for k in 0..SERVOS {
            let (leg, joint) = (k / JOINTS_PER_LEG, k % JOINTS_PER_LEG);
            fb.position[k] = robot
                .joint(leg, joint)
                .unwrap()
                .theta_to_counts(q[leg][joint])
                .counts;
            fb.position_age_us[k] = 3_000;
            fb.target[k] = NO_COUNTS;
        }
        fb
    }

    fn stats(state: BusState) -> BusStats {
        BusStats {
            state: state as u8,
            ..BusStats::default()
        }
    }

    fn close(a: &[[f64; JOINTS_PER_LEG]; LEGS], b: &[[f64; JOINTS_PER_LEG]; LEGS]) -> bool {
        // One count is 360° / 48496.
        a.iter()
            .flatten()
            .zip(b.iter().flatten())
            .all(|(x, y)| (x - y).abs() < 2e-4)
    }

    #[test]
    fn the_bus_view_is_taken_only_while_the_bus_drives_the_servos() {
        let cfg = rt_config::Config::default();
        let robot = &cfg.robot;
        let q = [[0.05, 0.35, -0.7, 0.1, -0.05]; LEGS];
        let held = [[0.08, 0.3, -0.65, 0.12, -0.02]; LEGS];
        let mut fb = feedback_at(robot, &q);
        let view = bus_view_to_resume_from(robot, Some(&stats(BusState::Running)), Some(&fb));
        assert!(view.targets.is_none(), "no targets in the sample");
        assert!(close(&view.positions.unwrap(), &q));
        for k in 0..SERVOS {
            let (leg, joint) = (k / JOINTS_PER_LEG, k % JOINTS_PER_LEG);
            fb.target[k] = robot
                .joint(leg, joint)
                .unwrap()
                .theta_to_counts(held[leg][joint])
                .counts;
        }
        for state in [BusState::Running, BusState::Holding] {
            let view = bus_view_to_resume_from(robot, Some(&stats(state)), Some(&fb));
            assert!(close(&view.targets.unwrap(), &held), "{state:?}");
            assert!(close(&view.positions.unwrap(), &q), "{state:?}");
        }
        // The first start (no targets ever), motors off, a dead line: no pose to walk from.
        for state in [BusState::Waiting, BusState::MotorsOff, BusState::LinkDown] {
            let view = bus_view_to_resume_from(robot, Some(&stats(state)), Some(&fb));
            assert_eq!(view, BusView::default(), "{state:?}");
        }
        assert_eq!(
            bus_view_to_resume_from(robot, None, Some(&fb)),
            BusView::default()
        );
        let running = stats(BusState::Running);
        assert_eq!(
            bus_view_to_resume_from(robot, Some(&running), None),
            BusView::default()
        );
        // A servo never read, one never written.
        let mut partial = fb;
        partial.position_age_us[12] = NOT_AVAILABLE_US;
        partial.target[3] = NO_COUNTS;
        let view = bus_view_to_resume_from(robot, Some(&running), Some(&partial));
        assert_eq!(view, BusView::default());
    }

    #[test]
    fn without_joint_targets_a_restart_stands_on_the_bus_targets_or_positions() {
        let cfg = rt_config::Config::default();
        let body = Body::from_config(&cfg.robot).unwrap();
        let q = [[0.05, 0.35, -0.7, 0.1, -0.05]; LEGS];
        let held = [[0.08, 0.3, -0.65, 0.12, -0.02]; LEGS];
        for (targets, want_how, want_q) in [
            (Some(held), Resumed::BusTargets, held),
            (None, Resumed::Positions, q),
        ] {
            let mut node = GaitNode::new(&cfg).unwrap();
            let inputs = ResumeInputs {
                bus_targets: targets.as_ref(),
                positions: Some(&q),
                ..ResumeInputs::default()
            };
            assert_eq!(resume(&mut node, &body, 0, 0, &inputs), want_how);
            // Its first step stands on the feet of those angles (none was in the air).
            let feet = node.on_tick(node.next_tick_ns());
            for (leg, w) in feet_of(&body, &want_q).iter().enumerate() {
                let got = Vector3::from(feet.feet[leg]);
                assert!(
                    (got - w).norm() < 1e-3,
                    "{want_how:?} leg {leg}: {got:?} vs {w:?}"
                );
            }
        }
        let mut fresh = GaitNode::new(&cfg).unwrap();
        assert_eq!(
            resume(&mut fresh, &body, 0, 0, &ResumeInputs::default()),
            Resumed::Default
        );
    }
}
