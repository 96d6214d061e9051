//! Deterministic replay of the hexapod controller in virtual time: a teleop input log goes
//! through the gait planner, the IK, the bus scheduler and thirty simulated servos running
//! the real firmware, and comes out as a bus trace, the same one byte for byte every time.
//!
//! ARCHITECTURE.md asks to "replay bus traces in tests"; this crate is what makes a recorded
//! trace reproducible, so that a change which alters what goes on the wire fails a test
//! until the trace is re-recorded on purpose (`hexapod trace record`, see
//! `tests/traces/README.md`).
//!
//! ```text
//!  teleop log ──parse (teleop's own protocol validation)──► commands, line faults, end
//!      │
//!      ▼                       one virtual clock, µs; no threads, no processes, no IPC
//!  TeleopCommand ─► gait tick every T_s ─► IK ─► latest JointTargets ─► bus cycle ─► BusSim
//!   (sticky gait,    (watchdog:              (held     (read at each      (Scheduler,  (servo-fw
//!    arrival stamp)   command_for)            angles)   cycle start)       wire tap)    × 30)
//!                                                                             │
//!                                                       trace (TX + RX) ◄─────┘
//! ```
//!
//! # Why it is deterministic
//!
//! The controller was built sans-IO for this: every algorithm takes time and input as
//! arguments. The replay wires the processes' own pure cores together
//! ([`hexapod_gait::process::command_for`] and [`hexapod_gait::GaitPlanner`],
//! [`hexapod_ik::process::solve_sample`], [`hexapod_bus::schedule::Scheduler`] driven by
//! [`hexapod_bus::virtual_time::run_cycle_traced`], and the simulator's
//! [`hexapod_servo_sim::bus::BusSim`]), and replaces what the real system leaves to the
//! operating system (when a process wakes, how long a write takes) by fixed rules, stated in
//! [`pipeline`]. What is left is integer time, IEEE arithmetic in program order and seeded
//! servo-to-servo variation.
//!
//! # Parts
//!
//! - [`log`]: the teleop input log format (`# hexapod-teleop-log v1`), parsed with the teleop
//!   server's validation; bad lines are a typed [`log::LogError`] with the line number.
//! - [`pipeline`]: [`pipeline::record`], the virtual-time run, and [`pipeline::Recording`], the
//!   trace with the stages' counters.
//! - [`line`]: [`line::SimLine`], the servo simulator as the scheduler's
//!   [`hexapod_bus::virtual_time::VirtualLine`], with line faults ("servo 7 stops answering")
//!   applied at exact virtual times. The bus bench uses it too.
//! - [`firmware`]: the firmware replay: a trace's host frames fed to fresh servos, their
//!   frames back for comparison with the recorded responses.
//! - [`diff`]: the first differing line of two traces, for failure messages.
//! - [`cli`]: `hexapod trace record` (and `trace check`, delegated to the bus crate).
//!
//! # Three replays
//!
//! The workspace tests (`tests/tests/replay.rs`) use the recorded scenarios under
//! `tests/traces/` three ways: every trace passes the rule checker of `hexapod trace check`
//! (and hand-broken copies are caught with the right diagnosis); the host frames, fed to
//! fresh servos by [`firmware::servo_frames`], bring back the recorded responses byte for
//! byte; and the logs, run through [`pipeline::record`], produce the recorded traces byte for
//! byte.

pub mod cli;
pub mod diff;
pub mod firmware;
pub mod line;
pub mod log;
pub mod pipeline;
pub mod sim_cli;
pub mod walk;
