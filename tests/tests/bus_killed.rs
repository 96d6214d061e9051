//! Issue 13, defect 4 (and deliver 3, the bus part): the bus killed with SIGKILL while the
//! robot walks. The supervisor restarts it; the new bus appends to the trace after a
//! `# restart` line instead of truncating it, so the frames from before the crash are kept,
//! and the whole file still passes `trace check` (the checker starts its per-servo timing
//! afresh at the mark).
//!
//! The new bus resumes without a jump (issue 13, deliver 3): it reads every servo's position
//! before its first target write (the servos hold their last target meanwhile), then ramps
//! each servo from there to the current target at no more than the resume rule
//! (`hexapod_bus::schedule::RESUME_DEG_PER_S`), so no target step across the restart or in
//! the second after it is larger than while walking; and its first target comes within 1 s
//! of the old bus's last frame.
//!
//! Printed: how long the line was silent, when the first target came, the largest steps.

use std::time::{Duration, Instant};

use hexapod_bus::schedule::RESUME_DEG_PER_S;
use hexapod_tests::{process, BusLog, System};

const EXE: &str = env!("CARGO_BIN_EXE_hexapod-under-test");

/// The planner's period (the default `gait.period_s`), µs.
const PERIOD_US: u64 = 10_000;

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
    sys.stop_cleanly(Duration::from_secs(30));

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
    // The new bus reads every servo's position before its first target write.
    let first_write = log
        .targets
        .iter()
        .find(|s| s.t_us >= r.t_us)
        .expect("targets after the restart")
        .t_us;
    let read_first: std::collections::BTreeSet<u8> = log
        .positions
        .iter()
        .filter(|p| p.t_us >= r.t_us && p.t_us < first_write)
        .map(|p| p.servo)
        .collect();
    assert_eq!(
        read_first.len(),
        30,
        "positions read before the first target: {read_first:?}"
    );
    let resume = first_write - before.last().unwrap().t_us;
    // The ramp: at most one 10 ms step of the rule from the measured position (3.59 deg).
    // Per servo: the first target after the restart against the position the new bus
    // measured (where the servo is: the step it is told to make), the steps of its targets
    // in the second after (the ramp), and, for information, against its last target before
    // the crash (the difference is how far the servo had not yet followed it: the simulated
    // servo lags a walking target).
    let (mut first_step, mut ramp, mut across, mut walking) = (0u16, 0u16, 0u16, 0u16);
    for servo in 1..=30u8 {
        let measured = log
            .positions
            .iter()
            .find(|p| p.servo == servo && p.t_us >= r.t_us)
            .map(|p| p.counts)
            .unwrap();
        let w: Vec<_> = log.targets_of(servo).collect();
        let k = w.iter().position(|s| s.t_us >= r.t_us).unwrap();
        first_step = first_step.max(w[k].counts.abs_diff(measured));
        if k > 0 {
            across = across.max(w[k].counts.abs_diff(w[k - 1].counts));
        }
        // Per 10 ms planner period over spans of ten periods (hexapod_tests::target_rates):
        // the ramp's rule is a speed, and a change per write would depend on the cycle's
        // length (issue 25, defect 7). The spans of the ramp start at the restart.
        let after: Vec<_> = w[k..].to_vec();
        for (t, d) in hexapod_tests::target_rates(&after) {
            if t < r.t_us + 1_000_000 {
                ramp = ramp.max(d);
            }
        }
        let before_restart: Vec<_> = w[..k].to_vec();
        for (t, d) in hexapod_tests::target_rates(&before_restart)
            .into_iter()
            .chain(hexapod_tests::target_rates(&after))
        {
            if t > 2_000_000 + hexapod_tests::RATE_SPAN_US
                && !(r.t_us..r.t_us + 1_000_000).contains(&t)
            {
                walking = walking.max(d);
            }
        }
    }
    let deg = |c: u16| f64::from(c) * 360.0 / 48496.0;
    eprintln!(
        "bus restart: line silent {silent} us; first target {resume} us after the last frame \
         (positions read first); largest step from the measured position to the first target \
         {first_step} counts ({:.2} deg), between targets in the second after {ramp} ({:.2} \
         deg per 10 ms), walking elsewhere {walking} ({:.2} deg per 10 ms); last target before to first \
         after {across} ({:.2} deg)",
        deg(first_step),
        deg(ramp),
        deg(walking),
        deg(across)
    );
    assert!(walking > 0, "the robot did not walk");
    // As in the swap tests: within a tenth of the largest walking step per period (the
    // demo's speed and turns vary over the run), or of the ramp's own rule (3.6° per 10 ms,
    // `RESUME_DEG_PER_S`), whichever is larger: with the default lift of 0.25 s the demo's
    // walk moves a servo at most about as fast as the rule does.
    let rule = (RESUME_DEG_PER_S * 1e-6 * PERIOD_US as f64 * 48496.0 / 360.0).ceil() as u16;
    let bound = walking.max(rule);
    assert!(
        first_step.max(ramp) <= bound + bound / 10,
        "a target jumped {} counts at the restart (walking: at most {walking}, the rule {rule})",
        first_step.max(ramp)
    );
    assert!(resume < 1_000_000, "the bus resumed after {resume} us");
}
