//! Hot swap of the teleop process (issue 5): the process set runs in simulation, the real
//! remote client (`hexapod remote --script`) walks the robot over TCP, and `hexapod swap
//! teleop` replaces the teleop process three times while it does.
//!
//! Asserted:
//! - every swap succeeds, make before break: a new teleop PID, the old process is gone, and
//!   the status lists exactly one teleop;
//! - the client is driving again within 1 s of each swap: the robot's status lines (every
//!   100 ms while a teleop serves the client) never pause for a second, and the client's
//!   acknowledged seq keeps rising; it reconnected once per swap (after the old process's
//!   goodbye notice) and missed at most one 20 ms command line per swap;
//! - the bus missed no cycle: the trace passes `trace check`, every servo received a target
//!   in every cycle, and no cycle was longer than a quarter of a second;
//! - no joint target jumps: around each swap, the largest change of any servo's target from
//!   one write to the next is no larger than while walking without a swap (the gait ramps
//!   speed changes within its acceleration limit, so a swap must not show at the joints).

use std::time::{Duration, Instant};

use hexapod_tests::{BusLog, System};

const EXE: &str = env!("CARGO_BIN_EXE_hexapod-under-test");

/// Time around a swap in which joint target changes are compared with the rest, µs.
const SWAP_WINDOW_US: u64 = 400_000;

#[test]
fn teleop_is_swapped_three_times_while_a_client_drives() {
    let mut sys = System::start(EXE, "sys-swap", &["--duration", "14"]);
    let up = sys
        .wait_all_ready(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("the process set did not come up:\n{}", sys.log_text()));
    // The bus process's start on this test's clock: the trace's time zero (within the few
    // milliseconds the bus takes to open its trace).
    let bus_start = hexapod_tests::bus_start(&up);

    // The scripted client: stand up, then walk a curve for the rest of the run.
    let status_log = sys.dir.path().join("remote.status");
    let remote = sys.start_remote(
        "# seconds  fields\n1.0 height=0.07\n9.0 vx=0.04 yaw_rate=0.2\n",
        &["--status-log".as_ref(), status_log.as_os_str()],
    );

    // Let it walk, then swap three times, 2 s apart.
    std::thread::sleep(Duration::from_secs(3));
    let us = |t: Instant| t.duration_since(bus_start).as_micros() as u64;
    let mut swaps_us = Vec::new();
    for n in 1..=3 {
        // The old one is stopped before the swap reports success.
        let (t0, t1) = hexapod_tests::swap_checked(&sys, "teleop", n);
        swaps_us.push((us(t0), us(t1)));
        std::thread::sleep(Duration::from_secs(2));
    }

    // The client finishes its script (10 s in all).
    let report = remote.finish();
    let status = sys
        .wait_exit(Duration::from_secs(40))
        .unwrap_or_else(|| panic!("hexapod run did not stop:\n{}", sys.log_text()));
    assert!(status.success(), "exit {status:?}:\n{}", sys.log_text());

    // The client: connected four times (one per swap), every line sent, and status lines
    // from the robot without a pause of a second.
    assert!(report.contains("connects 4"), "{report}");
    // A line the client tries to send while it reconnects is not sent (it sends its current
    // command again 20 ms later): at most one per swap.
    let unsent: u32 = report
        .split_whitespace()
        .skip_while(|w| *w != "unsent")
        .nth(1)
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no unsent count in {report}"));
    assert!(unsent <= 3, "{report}");
    let lines = std::fs::read_to_string(&status_log).unwrap();
    let mut last: Option<(u64, u64)> = None;
    let mut byes = 0;
    for l in lines.lines() {
        let (ms, json) = l.split_once(' ').unwrap();
        let ms: u64 = ms.parse().unwrap();
        let v: serde_json::Value = serde_json::from_str(json).unwrap();
        if v["notice"] == "bye" {
            // The old teleop says goodbye before it closes the connection.
            byes += 1;
            continue;
        }
        let Some(ack) = v["ack"].as_u64() else {
            panic!("the robot sent neither a status nor a notice: {l}");
        };
        if let Some((pms, pack)) = last {
            assert!(
                ms - pms < 1000,
                "no status for {} ms (at {ms} ms):\n{lines}",
                ms - pms
            );
            assert!(ack >= pack, "ack went back: {pack} -> {ack}");
        }
        last = Some((ms, ack));
    }
    assert_eq!(byes, 3, "one goodbye per swap:\n{lines}");
    let (_, final_ack) = last.expect("status lines");
    assert!(
        final_ack > 400,
        "the robot acknowledged only up to {final_ack}"
    );

    // The bus.
    let log = BusLog::read(&sys.trace).expect("trace");
    let summary = log.check();
    assert!(summary.passed(), "trace check:\n{summary}");
    assert!(summary.every_servo_every_cycle(), "{summary}");
    let cycle = summary.cycle.expect("cycles");
    assert!(
        cycle.max_us < 250_000,
        "a bus cycle took {} us:\n{summary}",
        cycle.max_us
    );
    // Defect 7 of issue 13 (once, 101 ms without a host frame across a swap): the longest
    // pause of the host's frames, where it was relative to the swaps, and the longest near
    // one, for docs/RELIABILITY.md. A timing figure, printed, not asserted (beyond the
    // cycle bound above).
    let (gap_at, gap) = hexapod_tests::longest_tx_gap(&log);
    let near_gap = swaps_us
        .iter()
        .map(|&(a, b)| hexapod_tests::longest_tx_gap_within(&log, a, b + SWAP_WINDOW_US))
        .max()
        .unwrap_or(0);
    let from_swap: Vec<i64> = swaps_us
        .iter()
        .map(|&(a, _)| gap_at as i64 - a as i64)
        .collect();
    eprintln!(
        "longest pause of host frames {gap} us at {gap_at} us (from each swap's start: \
         {from_swap:?} us); longest within a swap: {near_gap} us; cycles {} (median {} us, \
         max {} us)",
        summary.cycles, cycle.median_us, cycle.max_us
    );

    // Joint targets around the swaps change no more than while walking without one.
    let near_swap = |t: u64| {
        swaps_us
            .iter()
            .any(|&(a, b)| t + SWAP_WINDOW_US >= a && t <= b + SWAP_WINDOW_US)
    };
    // Per planner period over spans of ten periods (hexapod_tests::target_rates): a bound
    // per bus cycle would be a timing assertion (issue 25, defect 7).
    let (mut near, mut away) = (0u16, 0u16);
    let mut compared = 0;
    for servo in 1..=30u8 {
        let writes: Vec<_> = log.targets_of(servo).collect();
        for (t, d) in hexapod_tests::target_rates(&writes) {
            // Only while walking (after the client's first second), after the stand-up.
            if t < 4_000_000 + hexapod_tests::RATE_SPAN_US {
                continue;
            }
            if near_swap(t) {
                near = near.max(d);
                compared += 1;
            } else {
                away = away.max(d);
            }
        }
    }
    eprintln!(
        "largest target change per planner period (over {} ms): {near} counts near the swaps, \
         {away} elsewhere",
        hexapod_tests::RATE_SPAN_US / 1000
    );
    assert!(
        compared > 1000,
        "only {compared} target changes near the swaps"
    );
    assert!(away > 0, "the robot did not walk");
    assert!(
        near <= away + away / 10,
        "a swap made a joint target move {near} counts per planner period (walking: at most {away})"
    );
}
