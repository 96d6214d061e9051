//! Bus traces (ARCHITECTURE.md section 8): every frame of a bus run as text, and the tools that
//! read it. Three parts, one file each:
//!
//! - [`format`]: the text format, its writer and its parser ([`Trace`], [`Record`], [`Dir`]);
//! - [`checker`]: the online rule checker ([`Checker`]). Fed frames one by one, it
//!   reports broken rules ([`Violation`]) and completed cycles without allocating, so the
//!   scheduler runs it on its own wire events and `BusStats::rule_violations` is the verdict
//!   `hexapod trace check` would give;
//! - [`summary`]: [`check()`] runs the checker over a parsed trace and returns the [`Summary`]
//!   `hexapod trace check` prints (totals, cycles, servos that missed a target, line faults,
//!   violations).
//!
//! ```text
//! # hexapod-bus-trace v1 baud=1000000 clock=monotonic t0_ns=81234567890000
//! 0 TX F8 F0 08 00 01 01 02 04 AE 5E 7A 13
//! 300 TX F8 F0 08 00 02 01 02 04 AE 5E 2B 9A
//! ...
//! ```
//!
//! Everything is re-exported here; other crates use `hexapod_bus::trace::{parse, check, ..}`.

pub mod checker;
pub mod format;
pub mod summary;

#[cfg(test)]
mod fixtures;

pub use checker::{bit_test, CheckConfig, CheckEvent, Checker, CycleSeen, Totals, Violation};
pub use format::{
    parse, read_header, write_cycle_mark, write_frame, write_handover_mark, write_header,
    write_restart_mark, ClockKind, Dir, Record, Trace, TraceParseError, CYCLE_MARK, HANDOVER_MARK,
    HEADER_PREFIX, RESTART_MARK,
};
pub use summary::{check, DurationStats, MissingTargets, Summary};
