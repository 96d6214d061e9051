//! The scheduler's state at a cycle boundary, as a hot swap hands it to the new bus process
//! (`hexapod swap bus`, see [`crate::swap`]).
//!
//! Only what the next cycles depend on travels: per servo its earliest next frame
//! (`ready_at`, the spacing rules), its target and its feedback; the line's free time; the
//! safety state and the age of the targets; the protocol decided at start and the sync-write
//! period; the read rotation; the counters and cycle numbers. The new scheduler is built from
//! the same configuration and then takes this over ([`Scheduler::resume_from`]), so its first
//! frame keeps every rule as if the old scheduler had sent it. All times are CLOCK_MONOTONIC
//! µs, which both processes share.
//!
//! Echoes still on their way back when the old bus stops (the last frames of its cycle) are
//! handed over with their deadlines, so the new bus checks them as the old one would have
//! (a mismatch is a collision and the write is retried), and the late echo still owed by
//! expired ones too. The online rule checker starts afresh (it never reports a violation for
//! lack of history); `hexapod trace check` checks the spacing across the swap in the trace.

use serde::{Deserialize, Serialize};

use super::{
    Counters, FrameKind, Phase, Planned, ProtocolStatus, SafetyState, Scheduler, ServoState,
    ECHO_DEPTH, LATE_ECHO_BYTES, MAX_FRAME_LEN,
};

/// The state a hot swap hands over. See the module documentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SchedulerState {
    /// The servos' bus IDs, in bus order (checked against the new configuration).
    pub ids: Vec<u8>,
    /// Per servo (bus order): targets and feedback.
    pub servos: Vec<ServoState>,
    /// Per servo (bus order): earliest start of its next frame, µs.
    pub ready_at_us: Vec<u64>,
    /// The safety state of the last cycle.
    pub safety: SafetyState,
    /// `seq` of the last targets taken.
    pub last_seq: Option<u64>,
    /// When the last fresh targets came, µs.
    pub last_fresh_us: Option<u64>,
    /// Input time of the targets in use, ns.
    pub input_time_ns: u64,
    /// The input whose latency was last reported, ns.
    pub wire_input_ns: u64,
    /// The read rotation's position.
    pub read_cursor: u32,
    /// End of the line's last use, µs.
    pub line_free_us: Option<u64>,
    /// The protocol in use.
    pub protocol: ProtocolStatus,
    /// Start of the last sync write, µs.
    pub last_sync_write_us: Option<u64>,
    /// Sync cycles planned.
    pub sync_cycles: u64,
    /// The counters.
    pub counters: Counters,
    /// Number of the next cycle.
    pub cycle_index: u64,
    /// Start of the last cycle's first frame, µs.
    pub prev_cycle_start_us: Option<u64>,
    /// A re-initialisation is pending.
    pub reinit: bool,
    /// Echoes outstanding, oldest first.
    pub echoes: Vec<EchoState>,
    /// Late echo still owed by expired echoes, in wire order.
    pub late_echo: Vec<u8>,
    /// The start from measured positions ([`Scheduler::start_from_measured`]).
    pub resume: super::Resume,
    /// Its ramp speed, counts per µs.
    pub resume_counts_per_us: f64,
    /// Per servo (bus order) while it ramps: the last value written and when, µs.
    pub ramp: Vec<Option<(u16, u64)>>,
    /// Per servo (bus order): the next step of its re-initialisation, if one is due.
    #[serde(default)]
    pub reinit_steps: Vec<Option<u8>>,
    /// Rotation cursors of the probes and the motor-enable checks.
    #[serde(default)]
    pub probe_cursor: usize,
    /// See `probe_cursor`.
    #[serde(default)]
    pub check_cursor: usize,
    /// Per servo (bus order): suspect of a reset, its motor enable to be read next cycle.
    #[serde(default)]
    pub suspects: Vec<bool>,
    /// An echo ended at a differing byte and the line is being resynchronised on the next
    /// header.
    #[serde(default)]
    pub echo_resync: bool,
}

/// An echo the old bus was still waiting for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EchoState {
    /// The bytes still to come back.
    pub owed: Vec<u8>,
    /// A byte that came back differed.
    pub mismatch: bool,
    /// The echo must be complete by then, µs.
    pub deadline_us: u64,
    /// The frame: servo index, kind and attempt (for its retry).
    pub frame: (u8, FrameKind, u8),
}

/// A [`SchedulerState`] the scheduler cannot take over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum StateError {
    /// [`Scheduler::swap_state`] or [`Scheduler::resume_from`] in the middle of a cycle.
    CycleInProgress,
    /// The state lists other servos than this scheduler's configuration (count or IDs).
    OtherServos,
}

impl core::fmt::Display for StateError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            StateError::CycleInProgress => {
                f.write_str("the scheduler's state is handed over between cycles only")
            }
            StateError::OtherServos => f.write_str(
                "the handed-over bus state lists other servos than this configuration \
                 (robot.legs differ between the old and the new bus)",
            ),
        }
    }
}

impl core::error::Error for StateError {}

impl Scheduler {
    /// The state to hand to a new bus process, between cycles (after
    /// [`super::Action::CycleDone`], before the next [`Scheduler::begin_cycle`]).
    ///
    /// # Errors
    /// [`StateError::CycleInProgress`] during a cycle.
    pub fn swap_state(&mut self) -> Result<SchedulerState, StateError> {
        if self.phase != Phase::Idle {
            return Err(StateError::CycleInProgress);
        }
        self.flush_check();
        let n = self.n;
        let echoes = self.echoes[..self.echo_count]
            .iter()
            .map(|e| EchoState {
                owed: e.bytes[usize::from(e.got)..usize::from(e.len)].to_vec(),
                mismatch: e.mismatch,
                deadline_us: e.deadline,
                frame: (e.frame.servo, e.frame.kind, e.frame.attempt),
            })
            .collect();
        Ok(SchedulerState {
            ids: self.servos[..n].iter().map(|s| s.state.id).collect(),
            servos: self.servos[..n].iter().map(|s| s.state).collect(),
            ready_at_us: self.servos[..n].iter().map(|s| s.ready_at).collect(),
            safety: self.safety,
            last_seq: self.last_seq,
            last_fresh_us: self.last_fresh_us,
            input_time_ns: self.input_time_ns,
            wire_input_ns: self.wire_input_ns,
            read_cursor: self.read_cursor,
            line_free_us: self.line_free_us,
            protocol: self.protocol,
            last_sync_write_us: self.last_sync_write_us,
            sync_cycles: self.sync_cycles,
            counters: self.counters,
            cycle_index: self.cycle_index,
            prev_cycle_start_us: self.prev_cycle_start,
            reinit: self.reinit,
            echoes,
            late_echo: self.late_echo[..self.late_echo_len].to_vec(),
            resume: self.resume,
            resume_counts_per_us: self.resume_counts_per_us,
            ramp: self.ramp[..n].to_vec(),
            reinit_steps: self.servos[..n].iter().map(|s| s.reinit_step).collect(),
            probe_cursor: self.probe_cursor,
            check_cursor: self.check_cursor,
            suspects: self.servos[..n].iter().map(|s| s.suspect).collect(),
            echo_resync: self.echo_resync,
        })
    }

    /// Takes over `s`, the state of the scheduler this one replaces, before this one's first
    /// cycle: its next frames keep the line gap and every servo's spacing, its targets,
    /// safety state, protocol and counters go on. The configuration stays this one's.
    ///
    /// # Errors
    /// [`StateError::CycleInProgress`] during a cycle; [`StateError::OtherServos`] when `s`
    /// has other servos (nothing is changed then).
    pub fn resume_from(&mut self, s: &SchedulerState) -> Result<(), StateError> {
        if self.phase != Phase::Idle {
            return Err(StateError::CycleInProgress);
        }
        let n = self.n;
        let same = s.ids.len() == n
            && s.servos.len() == n
            && s.ready_at_us.len() == n
            && s.ids
                .iter()
                .zip(&self.servos[..n])
                .all(|(&id, slot)| id == slot.state.id)
            && s.servos.iter().zip(&s.ids).all(|(st, &id)| st.id == id);
        let echoes_fit = s.echoes.len() <= ECHO_DEPTH
            && s.echoes
                .iter()
                .all(|e| e.owed.len() <= MAX_FRAME_LEN && usize::from(e.frame.0) < n);
        if !same || !echoes_fit || s.ramp.len() != n {
            return Err(StateError::OtherServos);
        }
        for ((slot, st), &ready) in self.servos[..n]
            .iter_mut()
            .zip(&s.servos)
            .zip(&s.ready_at_us)
        {
            slot.state = *st;
            slot.ready_at = ready;
        }
        self.safety = s.safety;
        self.last_seq = s.last_seq;
        self.last_fresh_us = s.last_fresh_us;
        self.input_time_ns = s.input_time_ns;
        self.wire_input_ns = s.wire_input_ns;
        self.read_cursor = s.read_cursor;
        self.line_free_us = s.line_free_us;
        self.protocol = s.protocol;
        self.last_sync_write_us = s.last_sync_write_us;
        self.sync_cycles = s.sync_cycles;
        self.counters = s.counters;
        self.cycle_index = s.cycle_index;
        self.prev_cycle_start = s.prev_cycle_start_us;
        self.reinit = s.reinit;
        for (slot, step) in self.servos[..n].iter_mut().zip(&s.reinit_steps) {
            slot.reinit_step = *step;
        }
        for (slot, &suspect) in self.servos[..n].iter_mut().zip(&s.suspects) {
            slot.suspect = suspect;
        }
        self.echo_resync = s.echo_resync;
        self.probe_cursor = s.probe_cursor % n;
        self.check_cursor = s.check_cursor % n;
        for (dst, e) in self.echoes.iter_mut().zip(&s.echoes) {
            dst.bytes[..e.owed.len()].copy_from_slice(&e.owed);
            dst.len = e.owed.len() as u8;
            dst.got = 0;
            dst.mismatch = e.mismatch;
            dst.deadline = e.deadline_us;
            dst.frame = Planned {
                servo: e.frame.0,
                kind: e.frame.1,
                attempt: e.frame.2,
            };
        }
        self.echo_count = s.echoes.len();
        self.resume = s.resume;
        self.resume_counts_per_us = s.resume_counts_per_us;
        self.ramp[..n].copy_from_slice(&s.ramp);
        // The most recent owed bytes, if more than the buffer holds.
        let late = &s.late_echo[s.late_echo.len().saturating_sub(LATE_ECHO_BYTES)..];
        self.late_echo[..late.len()].copy_from_slice(late);
        self.late_echo_len = late.len();
        Ok(())
    }
}
