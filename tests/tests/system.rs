//! The whole process set in simulation (issue 4): `hexapod run --demo square` with a bus
//! trace, for a few seconds of walking, with the IK process killed by SIGKILL on the way.
//!
//! What is asserted, from the trace and from `hexapod status`:
//! - the trace passes the checker of `hexapod trace check` (CRCs of every host frame, the
//!   inter-frame gap, the per-servo busy times);
//! - every servo received a target write in every cycle;
//! - the targets changed as the robot walked (every moving joint, many distinct values);
//! - the simulated servos followed: their read-back positions stay close to the targets sent
//!   shortly before;
//! - after `kill -9` of ik the supervisor restarts it (new PID, one restart, ready again),
//!   the bus kept cycling through it (it holds the last targets), and the targets move again;
//! - the supervisor exits cleanly at the end of `--duration`, no process of the set is left,
//!   and no iceoryx2 service of the instance remains.

use std::time::Duration;

use hexapod_tests::{pid_alive, process, BusLog, System};

const EXE: &str = env!("CARGO_BIN_EXE_hexapod-under-test");

/// Servo positions are compared with the targets of this window before each read, µs: the
/// simulated servo (its motion profile and its soft PID, docs/NOTES.md) lags a fast swing
/// target by up to a few hundred milliseconds.
const FOLLOW_WINDOW_US: u64 = 500_000;
/// How far a read-back position may be outside the window's targets, counts (48 496 per
/// revolution: about 4.5°). Measured: 99 % of reads within 300 counts, the worst 503.
const FOLLOW_TOLERANCE: u16 = 600;
/// Reads before this are not compared: the servos move from their power-on centre to the
/// standing pose first.
const SETTLE_US: u64 = 2_000_000;

#[test]
fn demo_walk_is_traced_followed_and_survives_an_ik_kill() {
    let mut sys = System::start(EXE, "sys-demo", &["--demo", "square", "--duration", "9"]);
    let up = sys
        .wait_all_ready(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("the process set did not come up:\n{}", sys.log_text()));
    let names: Vec<&str> = up["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["servo-sim", "bus", "ik", "gait", "teleop", "web"]);
    let pids: Vec<u32> = up["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["pid"].as_u64().unwrap() as u32)
        .collect();

    // The services of the instance exist while it runs (what the last check looks for).
    let services = hexapod_tests::instance_services(&sys.instance);
    assert!(
        services.iter().any(|s| s.ends_with("/joint_targets")),
        "{services:?}"
    );

    // Walk a while, then kill ik.
    std::thread::sleep(Duration::from_secs(3));
    // The status shows every joint's measured angle: after 3 s the reads (two a cycle with the
    // thesis protocol, all 30 with sync) have reached every servo.
    let joints = hexapod_tests::status(&sys)
        .map(|s| s["joints"].clone())
        .unwrap_or_default();
    assert_eq!(joints["read"].as_u64(), Some(30), "status joints: {joints}");
    let angles = joints["angles_deg"].as_array().expect("angles_deg");
    assert_eq!(angles.len(), 6);
    assert!(angles
        .iter()
        .flat_map(|l| l.as_array().unwrap())
        .all(|a| a.as_f64().is_some_and(|d| d.abs() <= 180.0)));
    // And how well the servos follow: readings of the last cycles against their targets.
    let tracking = &joints["tracking"];
    assert!(
        tracking["readings"].as_u64().is_some_and(|n| n > 0)
            && tracking["max_deg"]
                .as_f64()
                .is_some_and(|d| (0.0..=360.0).contains(&d))
            && tracking["p50_deg"].as_f64() <= tracking["max_deg"].as_f64(),
        "status tracking: {tracking}"
    );
    let ik_pid = process(&up, "ik").unwrap()["pid"].as_u64().unwrap() as u32;
    assert!(pid_alive(ik_pid));
    assert!(hexapod_tests::signal(ik_pid, "KILL"));
    let t_kill = std::time::Instant::now();

    // The supervisor notices and restarts it.
    let mut restarted = None;
    while t_kill.elapsed() < Duration::from_secs(5) {
        if let Some(s) = sys.wait_all_ready(Duration::from_millis(500)) {
            let ik = process(&s, "ik").unwrap();
            if ik["pid"].as_u64() != Some(u64::from(ik_pid)) && ik["restarts"].as_u64() == Some(1) {
                restarted = Some(s);
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let restarted = restarted
        .unwrap_or_else(|| panic!("ik was not restarted after SIGKILL:\n{}", sys.log_text()));
    let new_ik = process(&restarted, "ik").unwrap()["pid"].as_u64().unwrap() as u32;
    assert_ne!(new_ik, ik_pid);
    for name in ["servo-sim", "bus", "gait", "teleop", "web"] {
        assert_eq!(
            process(&restarted, name).unwrap()["restarts"],
            0,
            "{name} was not restarted"
        );
    }
    let status = sys.wait_exit(Duration::from_secs(40)).unwrap_or_else(|| {
        panic!(
            "hexapod run did not stop after --duration:\n{}",
            sys.log_text()
        )
    });
    assert!(status.success(), "exit {status:?}:\n{}", sys.log_text());
    for pid in pids.iter().copied().chain([new_ik]) {
        assert!(!pid_alive(pid), "process {pid} is left after the stop");
    }

    let log = BusLog::read(&sys.trace).expect("trace");
    let summary = log.check();
    assert!(summary.passed(), "trace check:\n{summary}");
    assert!(summary.cycles > 200, "{summary}");
    assert!(
        summary.every_servo_every_cycle(),
        "a cycle missed a servo:\n{summary}"
    );
    assert_eq!(summary.servos, (1..=30).collect::<Vec<u8>>());

    // The bus never stopped: no pause in the host's frames, through the ik restart too.
    // (Its cycle is about 10 ms; a second is far beyond any scheduling hiccup.)
    let gap = log.longest_tx_gap_us();
    assert!(gap < 1_000_000, "the bus paused {gap} us");

    // The targets changed as the robot walked: joints 1 (yaw), 3, 4 and 5 (the leg plane) of
    // every leg. Joint 2 rolls the leg plane to the ground normal, which a level body walking
    // on flat ground never changes: it holds one value.
    for servo in 1..=30u8 {
        let mut v: Vec<u16> = log.targets_of(servo).map(|s| s.counts).collect();
        v.sort_unstable();
        v.dedup();
        if servo % 5 == 2 {
            assert_eq!(v.len(), 1, "joint 2 (servo {servo}) moved: {v:?}");
        } else {
            assert!(
                v.len() > 20,
                "servo {servo} received only {} distinct targets",
                v.len()
            );
        }
    }
    // ... and they kept changing after the ik restart (the last second of the trace).
    let end = log.targets.last().unwrap().t_us;
    let late: Vec<u16> = log
        .targets_of(4)
        .filter(|s| s.t_us + 1_000_000 > end)
        .map(|s| s.counts)
        .collect();
    assert!(
        late.len() > 10 && late.iter().any(|&c| c != late[0]),
        "targets froze after the ik restart: {late:?}"
    );

    // The simulated servos followed: each read-back position lies within the range of the
    // targets sent to that servo shortly before (widened by the tolerance).
    let mut checked = 0;
    let mut off = Vec::new();
    for p in &log.positions {
        let window: Vec<u16> = log
            .targets_of(p.servo)
            .filter(|t| t.t_us <= p.t_us && t.t_us + FOLLOW_WINDOW_US >= p.t_us)
            .map(|t| t.counts)
            .collect();
        if window.len() < 5 || p.t_us < SETTLE_US {
            continue;
        }
        checked += 1;
        let lo = *window.iter().min().unwrap();
        let hi = *window.iter().max().unwrap();
        if p.counts + FOLLOW_TOLERANCE < lo || p.counts > hi.saturating_add(FOLLOW_TOLERANCE) {
            off.push((p, lo, hi));
        }
    }
    assert!(checked > 200, "only {checked} position reads to compare");
    // ... and they really moved: every moving joint read back several different positions.
    for servo in (1..=30u8).filter(|s| s % 5 != 2) {
        let mut read: Vec<u16> = log
            .positions
            .iter()
            .filter(|p| p.servo == servo && p.t_us >= SETTLE_US)
            .map(|p| p.counts)
            .collect();
        read.sort_unstable();
        read.dedup();
        assert!(read.len() >= 3, "servo {servo} read back {read:?}");
    }
    // A read may land right after a servo was re-enabled or while the ik restart held the
    // targets; allow a few, not a trend.
    assert!(
        off.len() * 50 <= checked,
        "{} of {checked} positions did not follow their targets, e.g. {:?}",
        off.len(),
        &off[..off.len().min(5)]
    );

    // Nothing of the instance is left in shared memory.
    let leftovers = hexapod_tests::instance_services(&sys.instance);
    assert!(
        leftovers.is_empty(),
        "iceoryx2 services left: {leftovers:?}"
    );
}
