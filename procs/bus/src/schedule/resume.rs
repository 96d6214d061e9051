//! Starting on servos that may be powered and holding a position (a bus restarted after a
//! crash, or started on a robot that stands): measure first, then ramp.
//!
//! With [`Scheduler::start_from_measured`] the scheduler's first cycle (after the protocol
//! probe, if any) only reads every servo's present position: no target and no motor-enable
//! write, so the servos hold whatever they were doing (with a crashed bus: their last
//! target, motors on). From the next cycle on, each servo that answered gets targets that
//! start at its measured position and move towards the current target by at most
//! `deg_per_s` × the time since its previous write (at most one 10 ms cycle's worth per
//! write), until they reach it; from then on it follows the targets directly. While a servo
//! has not answered, the measuring cycle is repeated, up to [`MEASURE_CYCLES_MAX`] cycles: one
//! lost answer (a collision, a late simulator on a loaded machine) must not make a servo jump
//! to its target. A servo that did not answer in any of them gets its targets directly, as
//! without the option (it is offline, or has no position to start from).
//!
//! **The rule** ([`RESUME_DEG_PER_S`], 360°/s: 3.6° per 10 ms period): half the largest step
//! the gait planner makes in one 10 ms period while walking at the thesis's lift of 0.15 s
//! (7.2°, issue 13; the planner's steps come from the stance feet's speed limit and the
//! swing's lift), so a resumed servo never moves faster than it does while walking; 90° are
//! made up in 0.25 s. At the default lift of 0.25 s the walk's largest step per period is
//! 3.5–6.5° (the demo, a remote client), about the rule's; 360°/s is also below the
//! set-point limit (7 rad/s, 401°/s) and the motor's no-load speed (462°/s).

use serde::{Deserialize, Serialize};

use super::{FrameKind, Scheduler};

/// How fast a resumed servo's targets move from its measured position to the current
/// target, servo degrees per second. See the module documentation.
pub const RESUME_DEG_PER_S: f64 = 360.0;
/// Measuring cycles at most before the servos that never answered get their targets directly:
/// about 50 ms of the sync protocol's cycle, in which a servo that answers at all answers.
pub const MEASURE_CYCLES_MAX: u32 = 5;
/// A ramp step covers at most this much time, µs (one cycle of a thesis bus).
const RAMP_STEP_MAX_US: u64 = 10_000;
/// Servo counts per degree.
const COUNTS_PER_DEG: f64 = servo_fw::registers::COUNTS_PER_TURN as f64 / 360.0;

/// Where the start from measured positions is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Resume {
    /// Targets go to the wire as they come.
    #[default]
    Off,
    /// The next cycle (after the protocol probe) reads every servo's position.
    Measure,
    /// Servos ramp from their measured positions.
    Ramp,
}

/// One servo's ramp: the last value written (or measured), counts, and when, µs.
pub(super) type RampSlot = Option<(u16, u64)>;

impl Scheduler {
    /// Starts from the servos' measured positions (see the module documentation), ramping at
    /// `deg_per_s` ([`RESUME_DEG_PER_S`] is the rule). Call before the first cycle.
    pub fn start_from_measured(&mut self, deg_per_s: f64) {
        if self.cycle_index == 0 && deg_per_s.is_finite() && deg_per_s > 0.0 {
            self.resume = Resume::Measure;
            self.resume_counts_per_us = deg_per_s * COUNTS_PER_DEG / 1e6;
        }
    }

    /// Where the start from measured positions is.
    pub fn resume_state(&self) -> Resume {
        self.resume
    }

    /// Servos still ramping towards their targets.
    pub fn ramping(&self) -> usize {
        self.ramp[..self.n].iter().filter(|r| r.is_some()).count()
    }

    /// The measuring cycle: a read of every servo's present position (one sync read on the
    /// sync protocol).
    pub(super) fn build_measure_plan(&mut self) {
        self.plan_len = 0;
        self.next = 0;
        if self.protocol == super::ProtocolStatus::Sync {
            self.push_plan(0, FrameKind::SyncReadPosition, 0);
        } else {
            for p in 0..self.n {
                self.push_plan(p, FrameKind::ReadPosition, 0);
            }
        }
    }

    /// End of a measuring cycle: every servo that answered in it ramps from there (its
    /// latest answer); the cycle is repeated while some servo has not answered in any, up to
    /// [`MEASURE_CYCLES_MAX`] cycles.
    pub(super) fn end_measure(&mut self) {
        let since = self.cycle_begin_us;
        for (r, s) in self.ramp[..self.n].iter_mut().zip(&self.servos[..self.n]) {
            if let Some(p) = s.state.position_counts {
                if s.state.position_at_us >= since {
                    *r = Some((p, s.state.position_at_us));
                }
            }
        }
        self.measure_cycles += 1;
        let all = self.ramp[..self.n].iter().all(Option::is_some);
        if all || self.measure_cycles >= MEASURE_CYCLES_MAX {
            self.resume = Resume::Ramp;
        }
    }

    /// Measuring cycles run (at most [`MEASURE_CYCLES_MAX`]; 0 without a start from measured
    /// positions).
    pub fn measure_cycles(&self) -> u32 {
        self.measure_cycles
    }

    /// The target to write to servo `i` at `now`: its target, or while it ramps the next
    /// step towards it.
    pub(super) fn wire_target(&mut self, i: usize, now: u64) -> Option<u16> {
        let target = self.servos[i].state.target_counts?;
        let Some((from, at)) = self.ramp[i] else {
            return Some(target);
        };
        let dt = now.saturating_sub(at).min(RAMP_STEP_MAX_US);
        let max = (self.resume_counts_per_us * dt as f64).max(1.0) as i32;
        let d = (i32::from(target) - i32::from(from)).clamp(-max, max);
        let c = (i32::from(from) + d) as u16;
        self.ramp[i] = (c != target).then_some((c, now));
        Some(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus_loop::BusLoop;
    use crate::schedule::{ScheduleConfig, WireEvent};
    use crate::virtual_time::{IdealServos, VirtualIo};
    use servo_fw::protocol::{Operation, Request, SyncWrite};
    use servo_fw::registers::Register;
    use shm_types::JointTargets;

    /// (time, servo ID, counts) of every target write.
    fn target_writes(ev: &[WireEvent]) -> Vec<(u64, u8, u16)> {
        let mut out = Vec::new();
        for e in ev.iter().filter(|e| e.tx) {
            if let Ok(r) = Request::parse_bytes(e.frame()) {
                if let Operation::Write(p) = r.op {
                    if r.register == Register::TargetPosition as u8 {
                        let b = p.as_slice();
                        out.push((e.t_us, r.id, u16::from_le_bytes([b[0], b[1]])));
                    }
                }
            } else if let Ok(w) = SyncWrite::parse_bytes(e.frame()) {
                if w.register() == Register::TargetPosition {
                    for (id, d) in w.entries() {
                        out.push((e.t_us, id, u16::from_le_bytes([d[0], d[1]])));
                    }
                }
            }
        }
        out
    }

    /// The largest target step the ramp's rule allows in one write, counts.
    fn max_step() -> u16 {
        (RESUME_DEG_PER_S * COUNTS_PER_DEG * RAMP_STEP_MAX_US as f64 / 1e6).ceil() as u16
    }

    /// A bus on `protocol` that starts from measured positions, on ideal servos holding 24248
    /// counts (their start) with `faults`: the line, the loop, the joints in bus order.
    fn measuring_bus(
        protocol: rt_config::BusProtocol,
        faults: crate::virtual_time::Faults,
    ) -> (VirtualIo<IdealServos>, BusLoop, Vec<rt_config::JointConfig>) {
        let mut cfg = rt_config::Config::default();
        cfg.bus.protocol = protocol;
        let joints: Vec<_> = cfg.robot.joints_in_bus_order().collect();
        let sc = ScheduleConfig::from_config(&cfg.bus, &cfg.safety);
        let ids: Vec<u8> = joints.iter().map(|j| j.servo_id).collect();
        let servos = IdealServos::new(&ids, sc.baud, true, 200).with_faults(faults);
        let mut sched = Scheduler::new(sc, &joints).unwrap();
        sched.start_from_measured(RESUME_DEG_PER_S);
        (
            VirtualIo::new(servos, 1000),
            BusLoop::new(sched, true),
            joints,
        )
    }

    /// One bus cycle with joint targets `seq` of 0.4 rad at every joint (tens of degrees from
    /// the servos' start for most), its wire events pushed to `ev`.
    fn cycle(lp: &mut BusLoop, io: &mut VirtualIo<IdealServos>, seq: u64, ev: &mut Vec<WireEvent>) {
        let mut t = JointTargets::default();
        t.stamp.seq = seq;
        for a in t.angles.iter_mut().flatten() {
            *a = 0.4;
        }
        let mut once = Some(t);
        lp.run_cycle(io, &mut |_| once.take(), |e| ev.push(*e))
            .unwrap();
    }

    fn resumed(protocol: rt_config::BusProtocol) {
        let (mut io, mut lp, joints) = measuring_bus(protocol, Default::default());
        let mut ev = Vec::new();
        for seq in 1..200u64 {
            cycle(&mut lp, &mut io, seq, &mut ev);
        }
        let writes = target_writes(&ev);
        let first_write = writes.first().unwrap().0;
        // Every servo's position was read before the first target write.
        let reads_before = ev.iter().filter(|e| !e.tx && e.t_us < first_write).count();
        assert!(
            reads_before >= joints.len(),
            "{protocol:?}: {reads_before} answers"
        );
        let max_step = max_step();
        for (k, j) in joints.iter().enumerate() {
            let id = j.servo_id;
            let target = j.theta_to_counts(0.4).counts;
            let mine: Vec<u16> = writes.iter().filter(|w| w.1 == id).map(|w| w.2).collect();
            let mut prev = 24248u16;
            for &c in &mine {
                assert!(
                    c.abs_diff(prev) <= max_step,
                    "{protocol:?} servo {id}: {prev} -> {c} (at most {max_step})"
                );
                prev = c;
            }
            assert_eq!(
                *mine.last().unwrap(),
                target,
                "servo {k} reached its target"
            );
        }
        assert_eq!(lp.scheduler().ramping(), 0);
        assert_eq!(lp.scheduler().resume_state(), Resume::Ramp);
    }

    #[test]
    fn a_resumed_bus_reads_first_then_ramps_no_faster_than_the_rule_thesis() {
        resumed(rt_config::BusProtocol::Thesis);
    }

    #[test]
    fn a_resumed_bus_reads_first_then_ramps_no_faster_than_the_rule_sync() {
        resumed(rt_config::BusProtocol::Auto);
    }

    /// One servo silent for the first two measuring cycles: the bus measures again rather
    /// than sending it its target directly, and ramps it from where it is too.
    fn a_late_answer(protocol: rt_config::BusProtocol) {
        use crate::virtual_time::Faults;
        let late = rt_config::Config::default()
            .robot
            .joints_in_bus_order()
            .nth(7)
            .unwrap()
            .servo_id;
        let silent = Faults {
            silent_id: Some(late),
            ..Faults::default()
        };
        let (mut io, mut lp, _) = measuring_bus(protocol, silent);
        let mut ev = Vec::new();
        let mut measured_at = None;
        for seq in 1..100u64 {
            if lp.scheduler().measure_cycles() == 2 && measured_at.is_none() {
                io.line.set_faults(Faults::default());
                measured_at = Some(io.now_us);
            }
            cycle(&mut lp, &mut io, seq, &mut ev);
        }
        assert_eq!(lp.scheduler().measure_cycles(), 3, "{protocol:?}");
        let writes = target_writes(&ev);
        let max_step = max_step();
        let first = writes
            .iter()
            .find(|w| w.1 == late)
            .expect("the late servo written");
        assert!(
            first.0 > measured_at.unwrap(),
            "{protocol:?}: a target before the third measuring cycle"
        );
        assert!(
            first.2.abs_diff(24248) <= max_step,
            "{protocol:?}: the late servo's first target {} (it holds 24248)",
            first.2
        );
    }

    #[test]
    fn a_servo_that_misses_the_measuring_cycle_is_measured_again_thesis() {
        a_late_answer(rt_config::BusProtocol::Thesis);
    }

    #[test]
    fn a_servo_that_misses_the_measuring_cycle_is_measured_again_sync() {
        a_late_answer(rt_config::BusProtocol::Auto);
    }
}
