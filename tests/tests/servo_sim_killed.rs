//! Issue 13, defect 1: a servo simulator killed with SIGKILL is restarted by the supervisor
//! on a new pseudo-terminal, and the bus, which had the old one open, notices (its reads go
//! unanswered, the old line hangs up, the link path names another device), says
//! `link_down` rather than `running` meanwhile, reopens the port and gets answers again.
//!
//! What is asserted: the simulator is restarted; from a little after the kill until the new
//! simulator is up, `hexapod status` never says the bus is `running`; the bus is `running`
//! again soon after; and the trace shows responses again after the outage.

use std::time::{Duration, Instant};

use hexapod_bus::trace::Dir;
use hexapod_tests::{process, BusLog, System};

const EXE: &str = env!("CARGO_BIN_EXE_hexapod-under-test");

/// The bus notices a silent line within 10 cycles (about 0.1 s) and the status is sampled
/// about once a second by the supervisor's telemetry: a sample this long after the kill
/// must not say `running` any more.
const NOTICE: Duration = Duration::from_millis(1500);

#[test]
fn a_restarted_servo_sim_is_reconnected() {
    let mut sys = System::start(EXE, "sys-simkill", &["--demo", "square"]);
    let up = sys
        .wait_all_ready(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("the process set did not come up:\n{}", sys.log_text()));
    std::thread::sleep(Duration::from_secs(2));
    let sim_pid = process(&up, "servo-sim").unwrap()["pid"].as_u64().unwrap() as u32;
    assert!(hexapod_tests::signal(sim_pid, "KILL"));
    let t_kill = Instant::now();

    // Until the new simulator is up: never "running" once the bus had time to notice.
    let mut states = Vec::new();
    let mut sim_back = None;
    let mut running_again = None;
    while t_kill.elapsed() < Duration::from_secs(30) && running_again.is_none() {
        if let Some(s) = hexapod_tests::status(&sys) {
            let bus_state = s["bus"]["state"].as_str().unwrap_or("-").to_owned();
            let sim = process(&s, "servo-sim").cloned();
            let new_sim = sim.as_ref().is_some_and(|p| {
                p["pid"].as_u64() != Some(u64::from(sim_pid)) && hexapod_tests::is_up(p)
            });
            if new_sim && sim_back.is_none() {
                sim_back = Some(t_kill.elapsed());
            }
            if sim_back.is_none() && t_kill.elapsed() > NOTICE {
                assert_ne!(
                    bus_state,
                    "running",
                    "bus says running {:?} after the kill with no simulator:\n{}",
                    t_kill.elapsed(),
                    sys.log_text()
                );
            }
            if sim_back.is_some() && bus_state == "running" {
                running_again = Some(t_kill.elapsed());
            }
            states.push((t_kill.elapsed(), bus_state));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let sim_back =
        sim_back.unwrap_or_else(|| panic!("servo-sim was not restarted:\n{}", sys.log_text()));
    let running_again = running_again.unwrap_or_else(|| {
        panic!(
            "the bus did not run again after the restart ({states:?}):\n{}",
            sys.log_text()
        )
    });
    // Walk on a while with the new simulator, then stop.
    std::thread::sleep(Duration::from_secs(2));
    let supervisor = sys.pid();
    assert!(hexapod_tests::signal(supervisor, "TERM"));
    let exit = sys
        .wait_exit(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("hexapod run did not stop:\n{}", sys.log_text()));
    assert!(exit.success(), "exit {exit:?}:\n{}", sys.log_text());

    // The trace: one stretch without responses (the outage), responses again after it.
    let log = BusLog::read(&sys.trace).expect("trace");
    let rx: Vec<u64> = log
        .trace
        .records
        .iter()
        .filter(|r| r.dir == Dir::Rx)
        .map(|r| r.t_us)
        .collect();
    let (gap_at, gap) = rx
        .windows(2)
        .map(|w| (w[0], w[1] - w[0]))
        .max_by_key(|&(_, g)| g)
        .unwrap();
    let after = rx.iter().filter(|&&t| t > gap_at + gap).count();
    eprintln!(
        "servo-sim back after {sim_back:?}, bus running again after {running_again:?}; \
         no responses for {gap} us; {after} responses after the outage"
    );
    // About 2 s of walking at 2 reads a cycle after the recovery. (Not asserted: responses
    // up to the very last frame. At the stop the restarted simulator may be stopped before
    // the bus, which then sends a few hundred ms into a closed line.)
    assert!(after > 100, "only {after} responses after the outage");
    // The outage lasts from the kill to a little after the new simulator is up.
    assert!(
        gap < (sim_back + Duration::from_secs(3)).as_micros() as u64,
        "no responses for {gap} us; the simulator was back after {sim_back:?}"
    );
}
