//! The bus loop's state at a cycle boundary, as a hot swap hands it to the new bus process:
//! the scheduler's ([`SchedulerState`]) and the loop's own (the joint targets it holds, its
//! counters, the link state and the cycle-time statistics).

use serde::{Deserialize, Serialize};

use super::{BusLoop, LoopCounters};
use crate::schedule::{SchedulerState, StateError};

/// The state a hot swap hands over ([`BusLoop::swap_state`], [`BusLoop::resume_from`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopState {
    /// The scheduler's state.
    pub scheduler: SchedulerState,
    /// The joint angles held, rad, bus order.
    pub angles: Vec<f64>,
    /// The loop's count of fresh samples (the `seq` it hands the scheduler).
    pub fresh: u64,
    /// Whether any targets came.
    pub have_targets: bool,
    /// `seq` of the last sample.
    pub targets_seq: u64,
    /// Input time of the targets in use, ns.
    pub input_time_ns: u64,
    /// The loop's counters.
    pub counters: LoopCounters,
    /// Sum and number of the cycle periods (the mean), µs.
    pub cycle_sum_us: u64,
    /// Cycle periods counted.
    pub cycle_n: u64,
    /// Shortest and longest cycle period, µs.
    pub cycle_min_max_us: (u32, u32),
    /// Cycles in a row without a response.
    pub silent_cycles: u32,
    /// The link is down.
    pub link_down: bool,
}

impl BusLoop {
    /// The state to hand to a new bus process, between cycles.
    ///
    /// # Errors
    /// [`StateError::CycleInProgress`] during a cycle (not reachable between
    /// [`BusLoop::run_cycle`] calls).
    pub fn swap_state(&mut self) -> Result<LoopState, StateError> {
        let n = self.sched.servo_count();
        Ok(LoopState {
            scheduler: self.sched.swap_state()?,
            angles: self.angles[..n].to_vec(),
            fresh: self.fresh,
            have_targets: self.have_targets,
            targets_seq: self.targets_seq,
            input_time_ns: self.input_time_ns,
            counters: self.counters,
            cycle_sum_us: self.cycle_sum_us,
            cycle_n: self.cycle_n,
            cycle_min_max_us: (self.stats.cycle_time_min_us, self.stats.cycle_time_max_us),
            silent_cycles: self.silent_cycles,
            link_down: self.link_down,
        })
    }

    /// Takes over `s`, the state of the loop this one replaces, before its first cycle.
    ///
    /// # Errors
    /// [`StateError`] from [`crate::schedule::Scheduler::resume_from`], or
    /// [`StateError::OtherServos`] for a different number of angles (nothing is changed).
    pub fn resume_from(&mut self, s: &LoopState) -> Result<(), StateError> {
        let n = self.sched.servo_count();
        if s.angles.len() != n {
            return Err(StateError::OtherServos);
        }
        self.sched.resume_from(&s.scheduler)?;
        self.angles[..n].copy_from_slice(&s.angles);
        self.fresh = s.fresh;
        self.have_targets = s.have_targets;
        self.targets_seq = s.targets_seq;
        self.input_time_ns = s.input_time_ns;
        self.counters = s.counters;
        self.cycle_sum_us = s.cycle_sum_us;
        self.cycle_n = s.cycle_n;
        (self.stats.cycle_time_min_us, self.stats.cycle_time_max_us) = s.cycle_min_max_us;
        self.silent_cycles = s.silent_cycles;
        self.link_down = s.link_down;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schedule::{ScheduleConfig, Scheduler, WireEvent};
    use crate::virtual_time::{IdealServos, VirtualIo};
    use shm_types::JointTargets;

    /// Runs `cycles` cycles with targets that change every cycle (seq `first..`).
    fn run(
        lp: &mut BusLoop,
        io: &mut VirtualIo<IdealServos>,
        seqs: std::ops::Range<u64>,
        ev: &mut Vec<WireEvent>,
    ) {
        for seq in seqs {
            let mut t = JointTargets::default();
            t.stamp.seq = seq;
            for (k, a) in t.angles.iter_mut().flatten().enumerate() {
                *a = 0.2 * ((seq as f64) * 0.05 + k as f64).sin();
            }
            let mut once = Some(t);
            lp.run_cycle(io, &mut |_| once.take(), |e| ev.push(*e))
                .unwrap();
        }
    }

    /// A loop handed over between two cycles (state through JSON, as between processes)
    /// puts exactly the frames on the wire, at exactly the times, that one loop running
    /// through would; the trace checker is clean across the hand-over.
    fn swapped_equals_uninterrupted(protocol: rt_config::BusProtocol) {
        let mut cfg = rt_config::Config::default();
        cfg.bus.protocol = protocol;
        let joints: Vec<_> = cfg.robot.joints_in_bus_order().collect();
        let sc = ScheduleConfig::from_config(&cfg.bus, &cfg.safety);
        let ids: Vec<u8> = joints.iter().map(|j| j.servo_id).collect();
        let line = || VirtualIo::new(IdealServos::new(&ids, sc.baud, true, 200), 1000);
        let new_loop = || BusLoop::new(Scheduler::new(sc, &joints).unwrap(), true);

        let (mut through, mut io_a) = (new_loop(), line());
        let mut ev_a = Vec::new();
        run(&mut through, &mut io_a, 1..40, &mut ev_a);

        let (mut old, mut io_b) = (new_loop(), line());
        let mut ev_b = Vec::new();
        run(&mut old, &mut io_b, 1..17, &mut ev_b);
        let json = serde_json::to_vec(&old.swap_state().unwrap()).unwrap();
        let state: LoopState = serde_json::from_slice(&json).unwrap();
        let mut new = new_loop();
        new.resume_from(&state).unwrap();
        run(&mut new, &mut io_b, 17..40, &mut ev_b);

        assert_eq!(ev_a, ev_b, "{protocol:?}");
        assert_eq!(through.scheduler().counters(), new.scheduler().counters());
        let summary = crate::trace::check(&crate::schedule::trace_of(sc.baud, &ev_b), sc.rules);
        assert!(summary.passed(), "{summary}");
        assert!(summary.every_servo_every_cycle(), "{summary}");
    }

    #[test]
    fn a_handed_over_loop_goes_on_as_if_uninterrupted_thesis() {
        swapped_equals_uninterrupted(rt_config::BusProtocol::Thesis);
    }

    #[test]
    fn a_handed_over_loop_goes_on_as_if_uninterrupted_sync() {
        swapped_equals_uninterrupted(rt_config::BusProtocol::Auto);
    }

    #[test]
    fn a_state_of_other_servos_is_refused() {
        let cfg = rt_config::Config::default();
        let joints: Vec<_> = cfg.robot.joints_in_bus_order().collect();
        let sc = ScheduleConfig::from_config(&cfg.bus, &cfg.safety);
        let mut a = BusLoop::new(Scheduler::new(sc, &joints).unwrap(), false);
        let mut s = a.swap_state().unwrap();
        s.scheduler.ids[3] = 200;
        let mut b = BusLoop::new(Scheduler::new(sc, &joints).unwrap(), false);
        assert_eq!(b.resume_from(&s), Err(StateError::OtherServos));
        let mut b2 = BusLoop::new(Scheduler::new(sc, &joints[..29]).unwrap(), false);
        let s = a.swap_state().unwrap();
        assert_eq!(b2.resume_from(&s), Err(StateError::OtherServos));
    }
}
