//! Real-time set-up of a process: SCHED_FIFO priority, CPU affinity and `mlockall`.
//!
//! [`apply`] is called once, early, by each process (the bus calls it on its real-time thread
//! before entering the loop). On Linux the scheduling policy and the CPU affinity are
//! per-thread attributes: they apply to the calling thread and are inherited by threads it
//! creates afterwards, so call it before spawning helpers that should share them (or call it
//! from the one thread that needs them). `mlockall` is process-wide.
//!
//! Nothing here fails hard. Where the OS refuses (no `CAP_SYS_NICE` / `CAP_IPC_LOCK`, an
//! `RLIMIT_MEMLOCK` too small, a CPU that is not there) [`apply`] logs a `tracing` warning and
//! the process continues with normal scheduling; the returned [`RtReport`] says what took
//! effect, for the process's status report.
//!
//! rustix 1.x provides `sched_setaffinity`/`sched_getaffinity` and `mlockall`, but not
//! `sched_setscheduler`; that single call goes through the `libc` crate (already in the
//! dependency graph) in one small `unsafe` block.

use std::collections::BTreeMap;
use std::io;

use serde::{Deserialize, Serialize};

/// Highest SCHED_FIFO priority on Linux.
pub const MAX_FIFO_PRIORITY: u8 = 99;

/// Real-time settings of one process.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtSettings {
    /// SCHED_FIFO priority 1..=99; `None` keeps normal (SCHED_OTHER) scheduling.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub priority: Option<u8>,
    /// CPUs the process may run on; empty: any.
    #[serde(default)]
    pub cpus: Vec<usize>,
    /// Lock all current and future pages in RAM (no page faults in the real-time loop).
    #[serde(default)]
    pub mlockall: bool,
}

impl RtSettings {
    /// True when nothing is requested.
    pub fn is_empty(&self) -> bool {
        self.priority.is_none() && self.cpus.is_empty() && !self.mlockall
    }
}

/// Real-time settings of every process, by process name (`[rt.process.<name>]`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtConfig {
    /// Master switch: false skips every real-time set-up.
    pub enabled: bool,
    /// Settings by process name.
    #[serde(default)]
    pub process: BTreeMap<String, RtSettings>,
}

/// What became of one requested set-up step.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum Step {
    /// Not requested by the settings.
    NotRequested,
    /// Applied.
    Applied,
    /// Applied in part (e.g. some requested CPUs are not available); the reason says which.
    Partial(String),
    /// Refused by the OS or impossible; normal behaviour continues. The reason says why.
    Refused(String),
}

impl Step {
    /// True when the step was requested and did not fully take effect.
    pub fn is_degraded(&self) -> bool {
        matches!(self, Step::Partial(_) | Step::Refused(_))
    }
}

impl core::fmt::Display for Step {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Step::NotRequested => f.write_str("not requested"),
            Step::Applied => f.write_str("applied"),
            Step::Partial(r) => write!(f, "partly applied: {r}"),
            Step::Refused(r) => write!(f, "refused: {r}"),
        }
    }
}

/// What [`apply`] achieved.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtReport {
    /// CPU affinity.
    pub affinity: Step,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub mlockall: Step,
    /// SCHED_FIFO priority.
    pub priority: Step,
}

impl RtReport {
    /// Warnings, one per degraded step (empty when everything requested took effect).
    pub fn warnings(&self) -> Vec<String> {
        [
            ("cpu affinity", &self.affinity),
            ("mlockall", &self.mlockall),
            ("sched_fifo", &self.priority),
        ]
        .into_iter()
        .filter(|(_, s)| s.is_degraded())
        .map(|(what, s)| format!("{what}: {s}"))
        .collect()
    }

    /// True when every requested step took full effect.
    pub fn fully_applied(&self) -> bool {
        !(self.affinity.is_degraded() || self.mlockall.is_degraded() || self.priority.is_degraded())
    }
}

impl core::fmt::Display for RtReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "cpu affinity {}; mlockall {}; sched_fifo {}",
            self.affinity, self.mlockall, self.priority
        )
    }
}

/// Applies `settings` to the calling thread (priority, affinity) and process (`mlockall`).
///
/// Order: affinity, then `mlockall`, then the priority last, so that the set-up itself runs
/// with normal scheduling. Never fails: refused steps are logged as warnings and reported.
pub fn apply(settings: &RtSettings) -> RtReport {
    let report = RtReport {
        affinity: apply_affinity(&settings.cpus),
        mlockall: if settings.mlockall {
            apply_mlockall()
        } else {
            Step::NotRequested
        },
        priority: match settings.priority {
            Some(p) => apply_fifo(p),
            None => Step::NotRequested,
        },
    };
    for w in report.warnings() {
        tracing::warn!(warning = %w, "real-time set-up degraded; continuing with normal scheduling");
    }
    tracing::debug!(report = %report, "real-time set-up");
    report
}

fn describe(e: io::Error) -> String {
    match e.raw_os_error() {
        Some(code) if code == rustix::io::Errno::PERM.raw_os_error() => {
            format!("{e} (needs root or the matching capability)")
        }
        _ => e.to_string(),
    }
}

/// Pins the calling thread to `cpus`, those of them that are online; [`Step::NotRequested`]
/// when empty.
///
/// The CPUs are checked against the online CPUs, not against the thread's current affinity:
/// with `isolcpus=3` on the kernel command line every process inherits an affinity without
/// CPU 3 (init's housekeeping mask), and moving onto an isolated CPU by `sched_setaffinity`
/// is exactly how a real-time thread is meant to get there. Only a cpuset (a container,
/// systemd's `AllowedCPUs=`) can forbid an online CPU; then the thread is pinned to those of
/// `cpus` it may use.
pub(crate) fn apply_affinity(cpus: &[usize]) -> Step {
    use rustix::thread::CpuSet;
    if cpus.is_empty() {
        return Step::NotRequested;
    }
    let online = std::fs::read_to_string("/sys/devices/system/cpu/online")
        .ok()
        .and_then(|t| parse_cpu_list(&t));
    let usable = |c: usize| c < CpuSet::MAX_CPU && online.as_ref().is_none_or(|o| o.contains(&c));
    let (wanted, missing): (Vec<usize>, Vec<usize>) = cpus.iter().partition(|&&c| usable(c));
    if wanted.is_empty() {
        return Step::Refused(format!("none of the CPUs {cpus:?} is online"));
    }
    let set_of = |list: &[usize]| {
        let mut set = CpuSet::new();
        for &c in list {
            set.set(c);
        }
        set
    };
    let (pinned, forbidden) = match rustix::thread::sched_setaffinity(None, &set_of(&wanted)) {
        Ok(()) => (wanted, Vec::new()),
        Err(rustix::io::Errno::INVAL) => {
            // A cpuset forbids some: keep to those the thread may use now.
            let allowed = match rustix::thread::sched_getaffinity(None) {
                Ok(set) => set,
                Err(e) => {
                    return Step::Refused(format!("sched_getaffinity: {}", describe(e.into())))
                }
            };
            let (ok, no): (Vec<usize>, Vec<usize>) =
                wanted.iter().partition(|&&c| allowed.is_set(c));
            if ok.is_empty() {
                return Step::Refused(format!(
                    "the CPUs {cpus:?} are not allowed to this process (cpuset)"
                ));
            }
            if let Err(e) = rustix::thread::sched_setaffinity(None, &set_of(&ok)) {
                return Step::Refused(format!("sched_setaffinity: {}", describe(e.into())));
            }
            (ok, no)
        }
        Err(e) => return Step::Refused(format!("sched_setaffinity: {}", describe(e.into()))),
    };
    let mut notes = Vec::new();
    if !missing.is_empty() {
        notes.push(format!("CPUs {missing:?} are not online"));
    }
    if !forbidden.is_empty() {
        notes.push(format!("CPUs {forbidden:?} are not allowed (cpuset)"));
    }
    if notes.is_empty() {
        Step::Applied
    } else {
        Step::Partial(format!("{}; pinned to {pinned:?}", notes.join("; ")))
    }
}

/// A kernel CPU list (`0-2,5`, `3`, empty) as CPU numbers; `None` when malformed.
pub(crate) fn parse_cpu_list(text: &str) -> Option<Vec<usize>> {
    let text = text.trim().trim_end_matches('\0');
    let mut out = Vec::new();
    if text.is_empty() {
        return Some(out);
    }
    for part in text.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (usize, usize) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
                if b < a || b - a > 4096 {
                    return None;
                }
                out.extend(a..=b);
            }
            None => out.push(part.trim().parse().ok()?),
        }
    }
    Some(out)
}

fn apply_mlockall() -> Step {
    use rustix::mm::MlockAllFlags;
    match rustix::mm::mlockall(MlockAllFlags::CURRENT | MlockAllFlags::FUTURE) {
        Ok(()) => Step::Applied,
        Err(e) => Step::Refused(format!("mlockall: {}", describe(e.into()))),
    }
}

fn apply_fifo(priority: u8) -> Step {
    if !(1..=MAX_FIFO_PRIORITY).contains(&priority) {
        return Step::Refused(format!(
            "priority {priority} outside 1..={MAX_FIFO_PRIORITY}"
        ));
    }
    match set_fifo(priority) {
        Ok(()) => Step::Applied,
        Err(e) => Step::Refused(format!(
            "sched_setscheduler(SCHED_FIFO, {priority}): {}",
            describe(e)
        )),
    }
}

/// Switches the calling thread to SCHED_FIFO at `priority` (1..=99), and nothing else; the
/// OS error as it came (`hexapod doctor` tells EPERM from the rest).
pub(crate) fn set_fifo(priority: u8) -> io::Result<()> {
    let param = libc::sched_param {
        sched_priority: libc::c_int::from(priority),
    };
    // SAFETY: `sched_setscheduler` only reads the `sched_param` behind the pointer, which is
    // a valid, initialised local that outlives the call; pid 0 is the calling thread. rustix
    // has no wrapper for this call.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Switches the calling thread back to normal scheduling (SCHED_OTHER), for a helper thread
/// of a real-time process that must not compete with it (it inherited the policy at spawn).
///
/// # Errors
/// The OS error of `sched_setscheduler`.
pub fn set_normal_scheduling() -> io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: as in `set_fifo`: a valid local `sched_param`, pid 0 is the calling thread.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Scheduling policy of a thread, as the kernel reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Policy {
    /// SCHED_OTHER (normal).
    Other,
    /// SCHED_FIFO.
    Fifo,
    /// SCHED_RR.
    RoundRobin,
    /// SCHED_BATCH.
    Batch,
    /// SCHED_IDLE.
    Idle,
    /// SCHED_DEADLINE.
    Deadline,
    /// A policy number this crate does not know.
    Unknown(u32),
}

/// Scheduling policy and real-time priority of the calling thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Scheduling {
    /// Policy.
    pub policy: Policy,
    /// Real-time priority (0 for the non-real-time policies).
    pub rt_priority: u32,
}

/// Reads the calling thread's scheduling from `/proc/thread-self/stat` (fields 40 and 41).
///
/// # Errors
/// When `/proc` is not mounted or the line does not parse.
pub fn current_scheduling() -> io::Result<Scheduling> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat")?;
    parse_stat(&stat)
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidData, "unexpected /proc stat format"))
}

fn parse_stat(stat: &str) -> Option<Scheduling> {
    // The command name (field 2) is in parentheses and may contain spaces: split after the
    // last ')'. Fields after it start at field 3.
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let rt_priority: u32 = fields.get(40 - 3)?.parse().ok()?;
    let policy: u32 = fields.get(41 - 3)?.parse().ok()?;
    let policy = match policy {
        0 => Policy::Other,
        1 => Policy::Fifo,
        2 => Policy::RoundRobin,
        3 => Policy::Batch,
        5 => Policy::Idle,
        6 => Policy::Deadline,
        n => Policy::Unknown(n),
    };
    Some(Scheduling {
        policy,
        rt_priority,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_proc_stat_with_spaces_in_comm() {
        let mut line = String::from("1234 (a b) c) S");
        // Fields 4..=39 as zeros, then rt_priority 42 and policy 1.
        for _ in 4..=39 {
            line.push_str(" 0");
        }
        line.push_str(" 42 1 0 0 0");
        let s = parse_stat(&line).expect("parses");
        assert_eq!(s.policy, Policy::Fifo);
        assert_eq!(s.rt_priority, 42);
    }

    #[test]
    fn cpu_lists() {
        assert_eq!(parse_cpu_list("3\n"), Some(vec![3]));
        assert_eq!(parse_cpu_list("0-2,5\n"), Some(vec![0, 1, 2, 5]));
        assert_eq!(parse_cpu_list("\n"), Some(vec![]));
        assert_eq!(parse_cpu_list("(null)\n"), None);
        assert_eq!(parse_cpu_list("3-1"), None);
    }

    #[test]
    fn out_of_range_priority_is_refused_not_applied() {
        assert!(matches!(apply_fifo(0), Step::Refused(_)));
        assert!(matches!(apply_fifo(100), Step::Refused(_)));
    }

    #[test]
    fn nothing_requested_changes_nothing() {
        let r = apply(&RtSettings::default());
        assert_eq!(r.affinity, Step::NotRequested);
        assert_eq!(r.mlockall, Step::NotRequested);
        assert_eq!(r.priority, Step::NotRequested);
        assert!(r.fully_applied());
        assert!(r.warnings().is_empty());
    }
}
