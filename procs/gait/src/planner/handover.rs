//! The planner's state as a `GaitState` message, and a planner resumed where the feet are.
//!
//! [`GaitPlanner::save_state`] writes every field the planner needs to continue into a
//! `GaitState` (its counters and its last output's flags aside: they describe the past);
//! [`GaitPlanner::restore_state`] reads them back, so a planner restored from a saved state
//! and stepped with the same commands and time steps produces exactly the outputs the saved
//! one would have (unit-tested bit for bit). [`GaitPlanner::resume_from_feet`] starts a
//! planner standing on given foot points instead of its default feet (a restart that found
//! no state to take over: the feet from forward kinematics of the last joint targets).

use core::fmt;

use nalgebra::Vector3;
use shm_types::{gait_flags, gait_leg, GaitLegState, GaitState, Motion};

use super::{frac_phase, GaitPlanner, PendingSwitch, StepFlags, LEGS};
use crate::command::MotionCommand;
use crate::motion::{BodyTwist, Pose2};
use crate::pose::{BodyPose, Tracker};
use crate::Gait;

/// Feet this close to the ground (m, in the ground frame) count as down when a planner is
/// resumed from foot points; higher ones are in the air and are put down in place.
pub const GROUND_TOLERANCE: f64 = 0.5e-3;

/// Why [`GaitPlanner::restore_state`] refused a state (the planner is unchanged then).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum HandoverError {
    /// A number in the state is NaN or infinite.
    NotFinite,
    /// A gait code is not a gait.
    UnknownGait(u8),
    /// The clock or a leg phase offset is outside [0, 1), or a duration is negative.
    OutOfRange(&'static str),
}

impl fmt::Display for HandoverError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            HandoverError::NotFinite => f.write_str("the gait state has a non-finite number"),
            HandoverError::UnknownGait(c) => write!(f, "the gait state has unknown gait code {c}"),
            HandoverError::OutOfRange(what) => write!(f, "the gait state's {what} is out of range"),
        }
    }
}

impl std::error::Error for HandoverError {}

fn motion_of(c: &MotionCommand) -> Motion {
    Motion {
        vx: c.vx,
        vy: c.vy,
        yaw_rate: c.yaw_rate,
        height: c.height,
        yaw: c.yaw,
        pitch: c.pitch,
        roll: c.roll,
    }
}

impl GaitPlanner {
    /// Writes the planner's state into `s`: clock, gait, twist, odometry, tracked pose, the
    /// last valid command, a pending or running gait switch and every leg. The message's
    /// stamp, pid, role and the node's fields are left as they are. No allocation.
    pub fn save_state(&self, s: &mut GaitState) {
        s.phase = self.phase;
        s.gait = self.gait.code();
        s.twist.vx = self.twist.vx;
        s.twist.vy = self.twist.vy;
        s.twist.yaw_rate = self.twist.yaw_rate;
        s.odometry.x = self.odometry.x;
        s.odometry.y = self.odometry.y;
        s.odometry.yaw = self.odometry.yaw;
        let trackers = [&self.height, &self.yaw, &self.pitch, &self.roll];
        for (k, t) in trackers.iter().enumerate() {
            s.pose[k] = t.value;
            s.pose_rate[k] = t.rate;
        }
        s.transition_stance = self.transition_stance;
        s.transition_cycle = self.transition_cycle;
        s.transition_speed = self.transition_speed;
        let mut flags = s.flags
            & !(gait_flags::WALKING
                | gait_flags::LAST_VALID
                | gait_flags::PENDING
                | gait_flags::PENDING_STOPPING);
        if self.walking {
            flags |= gait_flags::WALKING;
        }
        match self.last_valid {
            Some(c) => {
                flags |= gait_flags::LAST_VALID;
                s.last_valid = motion_of(&c);
                s.last_valid_gait = c.gait.code();
            }
            None => {
                s.last_valid = Motion::default();
                s.last_valid_gait = 0;
            }
        }
        match self.pending {
            Some(p) => {
                flags |= gait_flags::PENDING;
                if p.stopping {
                    flags |= gait_flags::PENDING_STOPPING;
                }
                s.pending_gait = p.gait.code();
                s.pending_waited_s = p.waited;
            }
            None => {
                s.pending_gait = 0;
                s.pending_waited_s = 0.0;
            }
        }
        s.flags = flags;
        for (m, l) in s.legs.iter_mut().zip(&self.legs) {
            let mut bits = 0;
            for (on, bit) in [
                (l.swing, gait_leg::SWING),
                (l.lifting, gait_leg::LIFTING),
                (l.skipping, gait_leg::SKIPPING),
                (l.retimed, gait_leg::RETIMED),
            ] {
                if on {
                    bits |= bit;
                }
            }
            *m = GaitLegState {
                p: l.p,
                v: l.v,
                a: l.a,
                target: l.target,
                z: l.z,
                peak: l.peak,
                swing_duration: l.swing_duration,
                swing_left: l.swing_left,
                down_for: l.down_for,
                old_next: l.old_next,
                old_final_stance: l.old_final_stance,
                stance_plan: l.stance_plan,
                lift_time: l.lift_time,
                offset: l.offset,
                skip_slots: l.skip_slots,
                old_lifts: l.old_lifts,
                flags: bits,
                reserved: [0; 7],
            };
        }
    }

    /// Takes over the state `s` (written by [`GaitPlanner::save_state`] of a planner with the
    /// same parameters and default feet): the next [`GaitPlanner::step`] continues exactly as
    /// the saved planner's would have. Counters are kept (they count this planner's events).
    ///
    /// # Errors
    /// [`HandoverError`] for a state with a non-finite number, an unknown gait code or a
    /// phase out of range; the planner is unchanged then.
    pub fn restore_state(&mut self, s: &GaitState) -> Result<(), HandoverError> {
        if !s.is_finite() {
            return Err(HandoverError::NotFinite);
        }
        let gait_of = |c: u8| Gait::try_from(c).map_err(|_| HandoverError::UnknownGait(c));
        let gait = gait_of(s.gait)?;
        let last_valid_gait = if s.flags & gait_flags::LAST_VALID != 0 {
            Some(gait_of(s.last_valid_gait)?)
        } else {
            None
        };
        let pending_gait = if s.flags & gait_flags::PENDING != 0 {
            Some(gait_of(s.pending_gait)?)
        } else {
            None
        };
        if !(0.0..1.0).contains(&s.phase) {
            return Err(HandoverError::OutOfRange("clock phase"));
        }
        for l in &s.legs {
            if !(0.0..1.0).contains(&l.offset) {
                return Err(HandoverError::OutOfRange("leg phase offset"));
            }
            if l.swing_left < 0.0 || l.swing_duration < 0.0 || l.lift_time < 0.0 || l.z < 0.0 {
                return Err(HandoverError::OutOfRange("swing timing"));
            }
        }
        self.phase = s.phase;
        self.gait = gait;
        self.walking = s.flags & gait_flags::WALKING != 0;
        self.twist = BodyTwist::new(s.twist.vx, s.twist.vy, s.twist.yaw_rate);
        self.odometry = Pose2 {
            x: s.odometry.x,
            y: s.odometry.y,
            yaw: s.odometry.yaw,
        };
        let tracker = |k: usize| Tracker {
            value: s.pose[k],
            rate: s.pose_rate[k],
        };
        self.height = tracker(0);
        self.yaw = tracker(1);
        self.pitch = tracker(2);
        self.roll = tracker(3);
        self.transition_stance = s.transition_stance;
        self.transition_cycle = s.transition_cycle;
        self.transition_speed = s.transition_speed;
        let m = &s.last_valid;
        self.last_valid = last_valid_gait.map(|gait| MotionCommand {
            vx: m.vx,
            vy: m.vy,
            yaw_rate: m.yaw_rate,
            height: m.height,
            yaw: m.yaw,
            pitch: m.pitch,
            roll: m.roll,
            gait,
        });
        self.pending = pending_gait.map(|gait| PendingSwitch {
            gait,
            waited: s.pending_waited_s,
            stopping: s.flags & gait_flags::PENDING_STOPPING != 0,
        });
        for (l, m) in self.legs.iter_mut().zip(&s.legs) {
            l.p = m.p;
            l.v = m.v;
            l.a = m.a;
            l.target = m.target;
            l.z = m.z;
            l.peak = m.peak;
            l.swing_duration = m.swing_duration;
            l.swing_left = m.swing_left;
            l.down_for = m.down_for;
            l.old_next = m.old_next;
            l.old_final_stance = m.old_final_stance;
            l.stance_plan = m.stance_plan;
            l.lift_time = m.lift_time;
            l.offset = m.offset;
            l.skip_slots = m.skip_slots;
            l.old_lifts = m.old_lifts;
            l.swing = m.flags & gait_leg::SWING != 0;
            l.lifting = m.flags & gait_leg::LIFTING != 0;
            l.skipping = m.flags & gait_leg::SKIPPING != 0;
            l.retimed = m.flags & gait_leg::RETIMED != 0;
        }
        self.last = self.output(StepFlags::default());
        Ok(())
    }

    /// Stops every motion at once, keeping where everything is: body twist, foot velocities
    /// and accelerations and pose rates become zero. For a state taken over after a pause
    /// (its driver died and the bus held its targets meanwhile), so the planner ramps up from
    /// rest within a_m instead of moving on at the speed the robot no longer has.
    pub fn freeze(&mut self) {
        self.twist = BodyTwist::ZERO;
        for t in [
            &mut self.height,
            &mut self.yaw,
            &mut self.pitch,
            &mut self.roll,
        ] {
            t.rate = 0.0;
        }
        for l in &mut self.legs {
            l.v = [0.0; 2];
            l.a = [0.0; 2];
        }
        self.last = self.output(StepFlags::default());
    }

    /// Starts standing on `feet` (S0, m; index 0 is leg 1) under the body pose `pose` (the
    /// pose the feet were computed under, e.g. the last commanded one) instead of on the
    /// default feet: the planner's clock is stopped, the body at rest, and its first output
    /// is `feet` again (to rounding). The body height is taken from the feet: the lowest
    /// three feet, seen in the rotated frame, are on the ground (at least three always are),
    /// within the height limits. A foot higher than [`GROUND_TOLERANCE`] above that ground
    /// is put down in place over the lift time (a placement from where it is, minimum jerk,
    /// as at the end of a swing). The gait, phases and pose angles are kept (the pose angles
    /// of `pose`, within their limits).
    ///
    /// Non-finite feet are ignored (the planner is unchanged).
    pub fn resume_from_feet(&mut self, feet: &[Vector3<f64>; LEGS], pose: BodyPose) {
        if !feet.iter().all(|f| f.iter().all(|c| c.is_finite()))
            || ![pose.yaw, pose.pitch, pose.roll]
                .iter()
                .all(|a| a.is_finite())
        {
            return;
        }
        let p = &self.params;
        let pose = BodyPose {
            height: pose.height,
            yaw: pose.yaw.clamp(-p.max_yaw, p.max_yaw),
            pitch: pose.pitch.clamp(-p.max_pitch, p.max_pitch),
            roll: pose.roll.clamp(-p.max_roll, p.max_roll),
        };
        // Feet in the rotated frame: T⁻¹·foot = [x, y, z − h].
        let t_inv = pose.rotation().transpose();
        let local: [Vector3<f64>; LEGS] = core::array::from_fn(|i| t_inv * feet[i]);
        let mut w: [f64; LEGS] = core::array::from_fn(|i| local[i].z);
        w.sort_by(f64::total_cmp);
        let height = (-(w[0] + w[1] + w[2]) / 3.0).clamp(p.min_height, p.max_height);
        let lift_time = p.lift_time;
        self.walking = false;
        self.twist = BodyTwist::ZERO;
        self.pending = None;
        self.end_transition();
        self.height = Tracker::at(height);
        self.yaw = Tracker::at(pose.yaw);
        self.pitch = Tracker::at(pose.pitch);
        self.roll = Tracker::at(pose.roll);
        self.set_gait(self.gait);
        for (leg, q) in self.legs.iter_mut().zip(&local) {
            let z = q.z + height;
            leg.p = [q.x, q.y];
            leg.v = [0.0; 2];
            leg.a = [0.0; 2];
            leg.target = leg.p;
            leg.lifting = false;
            leg.down_for = 0.0;
            if z > GROUND_TOLERANCE {
                // At the top of a swing of height z whose placement is all that is left.
                leg.swing = true;
                leg.skipping = false;
                leg.z = z;
                leg.peak = z;
                leg.lift_time = lift_time;
                leg.swing_duration = 2.0 * lift_time;
                leg.swing_left = lift_time;
                leg.stance_plan = self_stance(&self.params, self.gait);
            } else {
                leg.swing = false;
                leg.z = 0.0;
                leg.peak = self.params.lift_height;
            }
        }
        self.phase = frac_phase(self.phase);
        self.last = self.output(StepFlags::default());
    }
}

/// Stance time of `gait` from the parameters alone, s (as [`GaitPlanner::stance_time`]).
fn self_stance(p: &crate::GaitParams, gait: Gait) -> f64 {
    let cycle = p.swing_time() / (1.0 - gait.duty_factor());
    gait.duty_factor() * cycle
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GaitParams;

    fn planner() -> GaitPlanner {
        GaitPlanner::new(GaitParams::default(), crate::tests::default_feet()).unwrap()
    }

    fn walk(g: Gait, vx: f64, yaw_rate: f64) -> MotionCommand {
        MotionCommand {
            vx,
            yaw_rate,
            gait: g,
            ..MotionCommand::stand(0.07)
        }
    }

    #[test]
    fn a_restored_planner_continues_bit_for_bit() {
        // Hand over at many points: standing, starting, walking, turning, during a gait
        // switch while walking, while stopping.
        let script = |k: usize| -> MotionCommand {
            match k {
                0..=20 => MotionCommand::stand(0.07),
                21..=150 => walk(Gait::Tripod, 0.08, 0.0),
                151..=260 => walk(Gait::Ripple, 0.05, 0.3),
                261..=400 => walk(Gait::Wave, 0.03, -0.2),
                _ => MotionCommand::stand(0.065),
            }
        };
        let dt = |k: usize| 0.01 + 0.002 * ((k % 3) as f64);
        for cut in (0..480).step_by(7) {
            let mut a = planner();
            for k in 0..cut {
                a.step(&script(k), dt(k));
            }
            let mut s = GaitState::default();
            a.save_state(&mut s);
            let mut b = planner();
            b.restore_state(&s).unwrap();
            for k in cut..520 {
                let (oa, ob) = (a.step(&script(k), dt(k)), b.step(&script(k), dt(k)));
                assert_eq!(oa, ob, "cut {cut}, step {k}");
            }
        }
    }

    #[test]
    fn bad_states_are_refused_and_change_nothing() {
        let mut a = planner();
        a.step(&walk(Gait::Tripod, 0.08, 0.0), 0.01);
        let mut s = GaitState::default();
        a.save_state(&mut s);
        let mut b = planner();
        let before = *b.last_output();
        let mut bad = s;
        bad.legs[3].p[0] = f64::NAN;
        assert_eq!(b.restore_state(&bad), Err(HandoverError::NotFinite));
        let mut bad = s;
        bad.gait = 9;
        assert_eq!(b.restore_state(&bad), Err(HandoverError::UnknownGait(9)));
        let mut bad = s;
        bad.phase = 1.5;
        assert!(matches!(
            b.restore_state(&bad),
            Err(HandoverError::OutOfRange(_))
        ));
        assert_eq!(*b.last_output(), before);
    }

    #[test]
    fn resumed_from_feet_it_starts_where_they_are_and_never_jumps() {
        // Walk, take the feet mid-stride (some in the air), resume a fresh planner there.
        let mut a = planner();
        let cmd = walk(Gait::Tripod, 0.08, 0.2);
        for _ in 0..137 {
            a.step(&cmd, 0.01);
        }
        let feet = a.last_output().feet;
        assert!(
            a.last_output().stance.iter().any(|s| !s),
            "a foot is in the air"
        );
        let mut b = planner();
        b.resume_from_feet(&feet, a.last_output().pose);
        for (f, g) in feet.iter().zip(&b.last_output().feet) {
            assert!((f - g).norm() < 1e-9, "{f} {g}");
        }
        // Standing still, then walking again: every step moves every foot by at most what
        // a step of steady walking moves it.
        let mut biggest_walk = 0.0f64;
        let mut prev = a.last_output().feet;
        for _ in 0..300 {
            let o = a.step(&cmd, 0.01);
            for (f, g) in o.feet.iter().zip(&prev) {
                biggest_walk = biggest_walk.max((f - g).norm());
            }
            prev = o.feet;
        }
        let mut prev = feet;
        for k in 0..400 {
            let c = if k < 50 {
                MotionCommand::stand(0.07)
            } else {
                cmd
            };
            let o = b.step(&c, 0.01);
            for (f, g) in o.feet.iter().zip(&prev) {
                let d = (f - g).norm();
                // (The first swings after standing start from rest and go a little further:
                // within 5 % of the steady ones; 3.1 % with the default lift time 0.25 s,
                // under 1 % with 0.15 s. A jump would be many times a step.)
                assert!(d <= 1.05 * biggest_walk, "step {k}: {d} > {biggest_walk}");
            }
            prev = o.feet;
            if k == 49 {
                assert!(
                    o.stance.iter().all(|&s| s),
                    "every foot is down after 0.5 s"
                );
            }
        }
    }
}
