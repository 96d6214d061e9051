//! Issue 13: the whole process set walking on the pseudo-terminal while the servo simulator
//! injects line faults (`[servo_sim.faults]`): bit errors, lost bytes and noise bursts all
//! the time, servo 7 losing power for 2 s, and a brown-out of every servo. The virtual-time
//! tests (`procs/replay/tests/faults.rs`) take each fault alone and exactly; this one takes
//! them together through the real processes, the real pty and the real clock.
//!
//! What is asserted:
//! - `hexapod status` lists servo 7 offline while it is down and no servo offline at the end,
//!   with the bus `running` again;
//! - the servos are re-initialised: servo 7 when it is back, every servo after the brown-out
//!   (motor-enable writes in the trace, beyond the start's);
//! - the walk goes on after the faults (targets still change at the end);
//! - the trace passes `hexapod trace check`: the faults are line faults (damaged servo frames),
//!   never a broken rule of the host.

use std::time::{Duration, Instant};

use hexapod_bus::trace::Dir;
use hexapod_tests::{BusLog, System};
use servo_fw::protocol::{Operation, Request};
use servo_fw::registers::Register;

const EXE: &str = env!("CARGO_BIN_EXE_hexapod-under-test");

/// Times are seconds since the simulator started, which is after this test started.
const DOWN_AT_S: f64 = 7.0;
const DOWN_FOR_S: f64 = 2.0;
const BROWNOUT_AT_S: f64 = 12.0;

#[test]
fn the_walk_survives_line_noise_a_dead_servo_and_a_brownout() {
    let faults = format!(
        "[servo_sim.faults]\nseed = 13\nbyte_error_rate = 2e-4\ndrop_rate = 2e-4\n\
         burst_rate_per_s = 0.5\nburst_length_us = 300\n\
         servo_down = [{{ id = 7, at_s = {DOWN_AT_S}, for_s = {DOWN_FOR_S} }}]\n\
         brownout = [{{ at_s = {BROWNOUT_AT_S} }}]\n"
    );
    let t_start = Instant::now();
    let mut sys = System::start_with(EXE, "sys-linefaults", &faults, &["--demo", "square"]);
    sys.wait_all_ready(Duration::from_secs(60))
        .unwrap_or_else(|| panic!("the process set did not come up:\n{}", sys.log_text()));
    let ready_s = t_start.elapsed().as_secs_f64();

    // Poll the status until well after the brown-out (the simulator's clock started after
    // `t_start`, so its times have passed when the test's have), and at least 4 s after the
    // set came up.
    let until = Duration::from_secs_f64((BROWNOUT_AT_S + 4.0).max(ready_s + 4.0));
    let mut offline_seen: Vec<(f64, Vec<u64>)> = Vec::new();
    let mut last = None;
    while t_start.elapsed() < until {
        if let Some(s) = hexapod_tests::status(&sys) {
            let off: Vec<u64> = s["bus"]["servos_offline"]
                .as_array()
                .map(|a| a.iter().filter_map(|v| v.as_u64()).collect())
                .unwrap_or_default();
            if !off.is_empty() {
                offline_seen.push((t_start.elapsed().as_secs_f64(), off));
            }
            last = Some(s);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    // The noise goes on: a servo can be offline for a moment (three reads in a row lost)
    // at any time. Whole again means: running with none offline within a few seconds.
    let whole_by = Instant::now() + Duration::from_secs(5);
    while Instant::now() < whole_by {
        let whole = last.as_ref().is_some_and(|s: &serde_json::Value| {
            s["bus"]["state"] == "running"
                && s["bus"]["servos_offline"]
                    .as_array()
                    .is_some_and(Vec::is_empty)
        });
        if whole {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
        last = hexapod_tests::status(&sys).or(last);
    }
    let last = last.expect("status answered");
    let bus = &last["bus"];
    eprintln!(
        "ready after {ready_s:.1} s; offline in status: {:?}; at the end: bus {}, faults {}",
        offline_seen
            .iter()
            .map(|(t, ids)| format!("{t:.1}s {ids:?}"))
            .collect::<Vec<_>>(),
        bus["state"],
        bus["faults"]
    );
    assert!(
        offline_seen.iter().any(|(_, ids)| ids.contains(&7)),
        "servo 7 was never listed offline:\n{}",
        sys.log_text()
    );
    assert_eq!(
        bus["servos_offline"].as_array().map(Vec::len),
        Some(0),
        "a servo still offline at the end: {bus}"
    );
    assert_eq!(bus["state"], "running", "{bus}");
    sys.stop_cleanly(Duration::from_secs(30));

    let log = BusLog::read(&sys.trace).expect("trace");
    let summary = log.check();
    eprintln!(
        "trace: {} records, {} line faults, {} violations",
        log.trace.records.len(),
        summary.line_faults.len(),
        summary.totals.violations
    );
    assert!(summary.passed(), "{summary}");
    assert!(
        !summary.line_faults.is_empty(),
        "the injected noise left no damaged frame in the trace"
    );

    // Motor-enable writes: the start's 30, servo 7's re-initialisation, and every servo's
    // after the brown-out.
    let enables: Vec<(u64, u8)> = log
        .trace
        .records
        .iter()
        .filter(|r| r.dir == Dir::Tx)
        .filter_map(|r| {
            let req = Request::parse_bytes(&r.bytes).ok()?;
            match req.op {
                Operation::Write(p)
                    if req.register == Register::MotorEnable as u8 && p.as_slice() == [1] =>
                {
                    Some((r.t_us, req.id))
                }
                _ => None,
            }
        })
        .collect();
    let of_7 = enables.iter().filter(|e| e.1 == 7).count();
    eprintln!(
        "motor-enable writes: {} ({} to servo 7)",
        enables.len(),
        of_7
    );
    assert!(
        of_7 >= 3,
        "servo 7 enabled {of_7} times: start, back, brown-out"
    );
    assert!(
        enables.len() >= 61,
        "{} motor-enable writes: start 30 + servo 7 + brown-out 30",
        enables.len()
    );

    // Still walking at the end: the second before the stop (which holds, then stops) is not
    // one held pose.
    let end = log.targets.last().map_or(0, |s| s.t_us);
    let moving = log
        .targets
        .iter()
        .filter(|s| s.t_us + 2_000_000 >= end && s.t_us + 1_000_000 < end)
        .map(|s| (s.servo, s.counts))
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    assert!(
        moving > 60,
        "only {moving} distinct targets in the second before the stop"
    );
}
