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
