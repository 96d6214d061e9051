//! Issue 13, defect 4 (and deliver 3, the bus part): the bus killed with SIGKILL while the
//! robot walks. The supervisor restarts it; the new bus appends to the trace after a
//! `# restart` line instead of truncating it, so the frames from before the crash are kept,
//! and the whole file still passes `trace check` (the checker starts its per-servo timing
//! afresh at the mark).
//!
//! Printed (not asserted, timing is for benches): how long the line was silent across the
//! restart, and the largest target step of any servo across it.

use std::time::{Duration, Instant};

use hexapod_tests::{process, BusLog, System};

const EXE: &str = env!("CARGO_BIN_EXE_hexapod-under-test");

#[test]
fn a_killed_bus_is_restarted_and_appends_to_the_trace() {
    let mut sys = System::start(EXE, "sys-buskill", &["--demo", "square"]);
    let up = sys
        .wait_all_ready(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("the process set did not come up:\n{}", sys.log_text()));
    std::thread::sleep(Duration::from_secs(3));
    let bus_pid = process(&up, "bus").unwrap()["pid"].as_u64().unwrap() as u32;
    assert!(hexapod_tests::signal(bus_pid, "KILL"));
    let t_kill = Instant::now();
    let mut back = false;
    while t_kill.elapsed() < Duration::from_secs(20) {
        if let Some(s) = sys.wait_all_ready(Duration::from_millis(500)) {
            let bus = process(&s, "bus").unwrap();
            if bus["pid"].as_u64() != Some(u64::from(bus_pid)) && s["bus"]["state"] == "running" {
                back = true;
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(back, "the bus was not restarted:\n{}", sys.log_text());
    std::thread::sleep(Duration::from_secs(2));
    assert!(hexapod_tests::signal(sys.pid(), "TERM"));
    let exit = sys
        .wait_exit(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("hexapod run did not stop:\n{}", sys.log_text()));
    assert!(exit.success(), "exit {exit:?}:\n{}", sys.log_text());

    let log = BusLog::read(&sys.trace).expect("trace");
    let restarts: Vec<usize> = log
        .trace
        .records
        .iter()
        .enumerate()
        .filter(|(_, r)| r.restart)
        .map(|(i, _)| i)
        .collect();
    assert_eq!(restarts.len(), 1, "one restart mark");
    let at = restarts[0];
    let before = &log.trace.records[..at];
    assert!(
        before.len() > 1000,
        "only {} frames kept from before the crash",
        before.len()
    );
    let summary = log.check();
    assert!(summary.passed(), "trace check:\n{summary}");
    assert!(
        summary.every_servo_every_cycle(),
        "a cycle missed a servo:\n{summary}"
    );
    let r = &log.trace.records[at];
    let silent = r.t_us - before.last().unwrap().t_us;
    // The largest step of a servo's target across the restart.
    let mut step = 0u16;
    for servo in 1..=30u8 {
        let last_before = log
            .targets_of(servo)
            .filter(|s| s.t_us < r.t_us)
            .last()
            .map(|s| s.counts);
        let first_after = log
            .targets_of(servo)
            .find(|s| s.t_us >= r.t_us)
            .map(|s| s.counts);
        if let (Some(a), Some(b)) = (last_before, first_after) {
            step = step.max(a.abs_diff(b));
        }
    }
    eprintln!(
        "bus restart: line silent {silent} us; largest target step across it {step} counts \
         ({:.2} deg)",
        f64::from(step) * 360.0 / 48496.0
    );
}
