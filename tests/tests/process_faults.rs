//! Issue 13, deliverable 3: process faults while the robot walks (`hexapod run --demo
//! square`), one after the other in one run, each given time to recover before the next:
//!
//! | fault | process |
//! |---|---|
//! | SIGSTOP for 2 s (hung), then SIGCONT if it still exists | ik, teleop, servo-sim, gait |
//! | SIGKILL | teleop, web |
//!
//! A hung process stops sending heartbeats: after `launch.heartbeat_timeout_ms` (1 s) the
//! supervisor counts it as hung, sends SIGKILL (which also ends a stopped process) and
//! restarts it under its restart policy. A killed one is restarted the same way.
//!
//! Asserted for each fault: the supervisor restarts that process (a new PID, its restart
//! count up by one, up again) and no other (the bus in particular keeps its PID); and over the
//! run the bus never stopped cycling: the trace passes `trace check`, and no pause of the
//! host's frames and no cycle reaches a second. What is measured and printed (docs/RELIABILITY.md):
//! per fault, the time from the signal to the new process being up, the longest pause of
//! host frames, the longest cycle, the longest time the targets were held, and the
//! motor-enable writes the bus sent (motors off after `safety.motors_off_ms` without targets).
//!
//! The gait restart's resume from the feet (defect 3) and the bus's own restarts are covered
//! elsewhere (`bus_killed.rs`); a gait restart is only asserted to be a restart here.

use std::time::{Duration, Instant};

use hexapod_bus::trace::Dir;
use hexapod_tests::{is_up, pid_alive, process, BusLog, System};
use servo_fw::protocol::{Operation, Request, SyncWrite};
use servo_fw::registers::Register;

const EXE: &str = env!("CARGO_BIN_EXE_hexapod-under-test");

/// How long a process is stopped.
const HANG: Duration = Duration::from_secs(2);
/// How long the robot walks on after a recovery before the next fault.
const WALK_ON: Duration = Duration::from_millis(1500);

const FAULTS: [(&str, &str); 6] = [
    ("ik", "STOP"),
    ("teleop", "STOP"),
    ("servo-sim", "STOP"),
    ("gait", "STOP"),
    ("teleop", "KILL"),
    ("web", "KILL"),
];

const NAMES: [&str; 6] = ["servo-sim", "bus", "ik", "gait", "teleop", "web"];

/// One fault as it happened, times in µs of the trace.
#[derive(Debug)]
struct Done {
    name: &'static str,
    signal: &'static str,
    at_us: u64,
    /// From the signal to the new process being up.
    recovery: Duration,
    /// End of the observation window (the next fault's start).
    until_us: u64,
}

fn pid_of(status: &serde_json::Value, name: &str) -> u32 {
    process(status, name).unwrap()["pid"].as_u64().unwrap() as u32
}

fn restarts(status: &serde_json::Value) -> Vec<u64> {
    NAMES
        .iter()
        .map(|n| process(status, n).unwrap()["restarts"].as_u64().unwrap())
        .collect()
}

#[test]
fn hung_and_killed_processes_are_restarted_while_the_bus_cycles_on() {
    let mut sys = System::start(EXE, "sys-faults", &["--demo", "square"]);
    let up = sys
        .wait_all_ready(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("the process set did not come up:\n{}", sys.log_text()));
    // The trace's time zero on this test's clock (within the few ms the bus takes to open it).
    let bus_pid = pid_of(&up, "bus");
    let bus_start = hexapod_tests::bus_start(&up);
    let trace_us = || bus_start.elapsed().as_micros() as u64;
    std::thread::sleep(Duration::from_secs(3));

    let mut done: Vec<Done> = Vec::new();
    for (name, sig) in FAULTS {
        let before = hexapod_tests::status(&sys).expect("status");
        let pid = pid_of(&before, name);
        let counts = restarts(&before);
        let at_us = trace_us();
        assert!(hexapod_tests::signal(pid, sig), "{sig} of {name} ({pid})");
        let t0 = Instant::now();
        let mut hung = sig == "STOP";
        // The new process up, and the bus running (a servo-sim restart takes the bus
        // through link_down and a reopen).
        let mut recovery = None;
        let mut after = None;
        while t0.elapsed() < Duration::from_secs(20) {
            if hung && t0.elapsed() >= HANG {
                hung = false;
                // Still there: the supervisor did not act; let it go on (the test then fails).
                if pid_alive(pid) {
                    hexapod_tests::signal(pid, "CONT");
                }
            }
            if let Some(s) = hexapod_tests::status(&sys) {
                let p = process(&s, name).unwrap();
                let new = p["pid"].as_u64() != Some(u64::from(pid)) && is_up(p);
                if new && recovery.is_none() {
                    recovery = Some(t0.elapsed());
                }
                let all_up = s["processes"].as_array().unwrap().iter().all(is_up);
                if new && !hung && all_up && s["bus"]["state"] == "running" {
                    after = Some(s);
                    break;
                }
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let after = after.unwrap_or_else(|| {
            panic!(
                "{name} was not restarted after SIG{sig} (or the bus did not run again):\n{}",
                sys.log_text()
            )
        });
        let recovery = recovery.unwrap();
        assert!(
            !pid_alive(pid),
            "the {sig}ped {name} ({pid}) is still there"
        );
        let now = restarts(&after);
        for (i, other) in NAMES.iter().enumerate() {
            let want = counts[i] + u64::from(*other == name);
            assert_eq!(
                now[i],
                want,
                "restarts of {other} after SIG{sig} of {name}:\n{after}\n{}",
                sys.log_text()
            );
        }
        assert_eq!(pid_of(&after, "bus"), bus_pid, "the bus was restarted");
        eprintln!("SIG{sig} of {name}: restarted, up again after {recovery:?}");
        if let Some(prev) = done.last_mut() {
            prev.until_us = at_us;
        }
        done.push(Done {
            name,
            signal: sig,
            at_us,
            recovery,
            until_us: u64::MAX,
        });
        std::thread::sleep(WALK_ON);
    }

    sys.stop_cleanly(Duration::from_secs(30));

    let log = BusLog::read(&sys.trace).expect("trace");
    let summary = log.check();
    assert!(summary.passed(), "trace check:\n{summary}");
    let cycles: Vec<u64> = log
        .trace
        .records
        .iter()
        .filter(|r| r.cycle_start)
        .map(|r| r.t_us)
        .collect();
    let enables: Vec<(u64, u8)> = log
        .trace
        .records
        .iter()
        .filter(|r| r.dir == Dir::Tx)
        .flat_map(|r| motor_enables(&r.bytes).into_iter().map(|v| (r.t_us, v)))
        .collect();
    let last_us = log.trace.records.last().map_or(0, |r| r.t_us);
    let median = summary.cycle.as_ref().expect("cycles").median_us.max(1);
    eprintln!("median cycle of the run {median} us");
    eprintln!("fault | up again after | longest TX pause | longest cycle | cycles (mean) | held | motor-enable 0 / 1 writes");
    for d in &done {
        let within = |t: u64| t >= d.at_us && t < d.until_us.min(last_us);
        let gap = hexapod_tests::longest_tx_gap_within(&log, d.at_us, d.until_us.min(last_us));
        let cycle = longest_gap(cycles.iter().copied().filter(|&t| within(t)));
        let n = cycles.iter().filter(|&&t| within(t)).count().max(1);
        let held = longest_hold(&log, d.at_us, d.until_us.min(last_us));
        let off = enables.iter().filter(|e| within(e.0) && e.1 == 0).count();
        let on = enables.iter().filter(|e| within(e.0) && e.1 != 0).count();
        let span = d.until_us.min(last_us) - d.at_us;
        eprintln!(
            "SIG{} {} | {:.2} s | {:.1} ms | {:.1} ms | {n} in {:.2} s ({:.1} ms) | {:.2} s | {off} / {on}",
            d.signal,
            d.name,
            d.recovery.as_secs_f64(),
            gap as f64 / 1e3,
            cycle as f64 / 1e3,
            span as f64 / 1e6,
            span as f64 / 1e3 / n as f64,
            held as f64 / 1e6,
        );
        // The bus kept its cycle: never a pause of a second (its cycle is about 10 ms).
        assert!(
            gap < 1_000_000,
            "SIG{} of {}: the bus paused {gap} us",
            d.signal,
            d.name
        );
        assert!(
            cycle < 1_000_000,
            "SIG{} of {}: a cycle of {cycle} us",
            d.signal,
            d.name
        );
    }
}

/// The values of the motor-enable writes in a host frame (single or sync write).
fn motor_enables(bytes: &[u8]) -> Vec<u8> {
    if let Ok(req) = Request::parse_bytes(bytes) {
        if let Operation::Write(p) = req.op {
            if req.register == Register::MotorEnable as u8 {
                return p.as_slice().to_vec();
            }
        }
        return Vec::new();
    }
    match SyncWrite::parse_bytes(bytes) {
        Ok(w) if w.register() == Register::MotorEnable => w
            .entries()
            .filter_map(|(_, d)| d.first().copied())
            .collect(),
        _ => Vec::new(),
    }
}

/// The longest step between consecutive times.
fn longest_gap(times: impl Iterator<Item = u64>) -> u64 {
    let mut prev = None;
    let mut gap = 0;
    for t in times {
        if let Some(p) = prev {
            gap = gap.max(t - p);
        }
        prev = Some(t);
    }
    gap
}

/// The longest time in `[from, to)` between two changes of any servo's target (the bus
/// holding the last targets while nothing new came), µs.
fn longest_hold(log: &BusLog, from: u64, to: u64) -> u64 {
    let mut last: [Option<u16>; 31] = [None; 31];
    let mut since = from;
    let mut longest = 0;
    for s in log.targets.iter().filter(|s| s.t_us >= from && s.t_us < to) {
        let slot = &mut last[usize::from(s.servo.min(30))];
        if slot.is_some_and(|c| c != s.counts) {
            longest = longest.max(s.t_us - since);
            since = s.t_us;
        }
        *slot = Some(s.counts);
    }
    longest
}
