//! Issue 14, deliverables 2 and 4 for gait and ik, and issue 13, defect 3: the gait and ik
//! processes replaced while the robot walks, and gait killed with SIGKILL while it walks.
//!
//! - `a_killed_gait_resumes_where_the_feet_are`: `kill -9` of gait while the demo walks; the
//!   supervisor restarts it, and the new gait resumes from the feet of ik's last joint
//!   targets (forward kinematics) instead of the default feet. Asserted: no servo's target
//!   changes between two writes across the restart by more than the largest change while
//!   walking (before the fix: 9 servos jumped 9–25° in one cycle, walking moves ≤ 7.2°).
//! - `gait_and_ik_are_swapped_three_times_each_while_a_client_walks`: the real remote client
//!   walks a curve over TCP; `hexapod swap gait` and `hexapod swap ik` three times each.
//!   Asserted per swap: make before break (new PID, old one gone, one entry), the trace
//!   passes `trace check`, every servo got a target every cycle; around each swap no target
//!   step per planner period (over ten periods) larger than while walking (+10 %), and at most one bus cycle
//!   that repeats the previous cycle's targets of all 30 servos. The longest TX gap around
//!   each swap is printed beside the longest one away from the swaps (the bus never waits
//!   for gait or ik: its gaps are the loaded machine's, up to 30 ms while simply walking
//!   here), and asserted only below the bus's hold limit (250 ms).
//!
//! The figures (largest step, longest gap, repeated cycles per swap or restart) are printed
//! for docs/RELIABILITY.md.

use std::time::{Duration, Instant};

use hexapod_tests::{process, BusLog, System};

const EXE: &str = env!("CARGO_BIN_EXE_hexapod-under-test");

/// Time after a swap or kill (and before a swap) in which the bus is watched, µs.
const WINDOW_US: u64 = 1_000_000;

/// Per bus cycle (starting at each write to servo 1): its start and the 30 targets (a
/// servo not written in a cycle keeps its last target).
fn cycles(log: &BusLog) -> Vec<(u64, [u16; 30])> {
    let mut out: Vec<(u64, [u16; 30])> = Vec::new();
    let mut cur: Option<(u64, [u16; 30])> = None;
    let mut last = [0u16; 30];
    for s in &log.targets {
        if s.servo == 1 {
            if let Some(c) = cur.take() {
                last = c.1;
                out.push(c);
            }
            cur = Some((s.t_us, last));
        }
        if let (Some((_, t)), 1..=30) = (&mut cur, s.servo) {
            t[usize::from(s.servo - 1)] = s.counts;
        }
    }
    out.extend(cur);
    out
}

/// Figures of the bus in `[from, to)` µs: the largest change of a servo's target per planner
/// period, over spans of ten periods (`BusLog::target_rate_within`: a bound per bus cycle
/// would be a timing assertion, issue 25 defect 7), the longest gap between two host frames
/// (µs), and the longest run of cycles whose 30 targets repeat the previous cycle's.
#[derive(Debug, Clone, Copy, Default)]
struct Figures {
    step: u16,
    gap_us: u64,
    repeats: u32,
}

fn figures(log: &BusLog, cyc: &[(u64, [u16; 30])], from: u64, to: u64) -> Figures {
    let mut f = Figures {
        step: log.target_rate_within(from, to),
        ..Figures::default()
    };
    let mut run = 0;
    for w in cyc.windows(2) {
        // Cycles before every servo had a target are not compared.
        if w[1].0 < from || w[1].0 >= to || w[0].1.contains(&0) {
            continue;
        }
        if w[1].1 == w[0].1 {
            run += 1;
            f.repeats = f.repeats.max(run);
        } else {
            run = 0;
        }
    }
    let tx: Vec<u64> = log
        .trace
        .records
        .iter()
        .filter(|r| r.dir == hexapod_bus::trace::Dir::Tx && r.t_us >= from && r.t_us < to)
        .map(|r| r.t_us)
        .collect();
    f.gap_us = tx.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0);
    f
}

fn deg(counts: u16) -> f64 {
    f64::from(counts) * 360.0 / 48496.0
}

fn median_cycle_us(cyc: &[(u64, [u16; 30])]) -> u64 {
    let mut d: Vec<u64> = cyc.windows(2).map(|w| w[1].0 - w[0].0).collect();
    d.sort_unstable();
    d.get(d.len() / 2).copied().unwrap_or(0)
}

#[test]
fn a_killed_gait_resumes_where_the_feet_are() {
    let mut sys = System::start(EXE, "sys-gaitkill", &["--demo", "square"]);
    let up = sys
        .wait_all_ready(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("the process set did not come up:\n{}", sys.log_text()));
    let bus_start = hexapod_tests::bus_start(&up);
    std::thread::sleep(Duration::from_secs(4));
    let mut kills = Vec::new();
    // Kills 1-3: gait alone (it resumes from ik's last joint targets); kill 4: ik and gait
    // together (ik's new publisher has no joint targets: gait resumes from the targets the
    // bus holds).
    for n in 1..=4 {
        let s = hexapod_tests::status(&sys).expect("status");
        let gait_pid = process(&s, "gait").unwrap()["pid"].as_u64().unwrap() as u32;
        let ik_pid = process(&s, "ik").unwrap()["pid"].as_u64().unwrap() as u32;
        let t = bus_start.elapsed().as_micros() as u64;
        if n == 4 {
            assert!(hexapod_tests::signal(ik_pid, "KILL"));
        }
        assert!(hexapod_tests::signal(gait_pid, "KILL"));
        kills.push(t);
        let t_kill = Instant::now();
        let mut back = false;
        while t_kill.elapsed() < Duration::from_secs(20) {
            if let Some(s) = sys.wait_all_ready(Duration::from_millis(500)) {
                let g = process(&s, "gait").unwrap();
                let k = process(&s, "ik").unwrap();
                let ik_back = n < 4
                    || (k["pid"].as_u64() != Some(u64::from(ik_pid)) && hexapod_tests::is_up(k));
                if g["pid"].as_u64() != Some(u64::from(gait_pid))
                    && hexapod_tests::is_up(g)
                    && ik_back
                {
                    back = true;
                    break;
                }
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        assert!(
            back,
            "kill {n}: gait was not restarted:\n{}",
            sys.log_text()
        );
        std::thread::sleep(Duration::from_secs(3));
    }
    sys.stop_cleanly(Duration::from_secs(30));
    let log_text = sys.log_text();
    assert!(
        log_text.matches("gait resumed").count() >= 4,
        "the restarts did not resume:\n{log_text}"
    );
    assert!(
        log_text.contains("the bus's targets"),
        "gait restarted with ik down did not resume from the bus's targets:\n{log_text}"
    );

    let log = BusLog::read(&sys.trace).expect("trace");
    let summary = log.check();
    assert!(summary.passed(), "trace check:\n{summary}");
    let cyc = cycles(&log);
    // Walking, away from the kills (the demo walks from its start on).
    // The baseline is all the walking away from the kills: on a loaded machine gait is
    // sometimes late and integrates two periods in one step, while walking too.
    let mut walking = figures(&log, &cyc, 2_000_000, kills[0]);
    for w in kills.windows(2) {
        let f = figures(&log, &cyc, w[0] + WINDOW_US, w[1]);
        walking.step = walking.step.max(f.step);
    }
    let end = cyc.last().map_or(0, |c| c.0);
    let tail = figures(&log, &cyc, kills[kills.len() - 1] + WINDOW_US, end);
    walking.step = walking.step.max(tail.step);
    assert!(walking.step > 0, "the robot did not walk");
    for (n, &t) in kills.iter().enumerate() {
        let f = figures(&log, &cyc, t, t + WINDOW_US);
        eprintln!(
            "{} kill {}: largest target step {} counts ({:.2} deg; walking {} counts, \
             {:.2} deg), longest TX gap {} us, longest run of repeated cycles {}",
            if n == 3 { "ik + gait" } else { "gait" },
            n + 1,
            f.step,
            deg(f.step),
            walking.step,
            deg(walking.step),
            f.gap_us,
            f.repeats
        );
        assert!(
            f.step <= walking.step + walking.step / 10,
            "kill {}: a target moved {} counts ({:.1} deg) per planner period (walking: {})",
            n + 1,
            f.step,
            deg(f.step),
            walking.step
        );
    }
}

#[test]
fn gait_and_ik_are_swapped_three_times_each_while_a_client_walks() {
    let mut sys = System::start(EXE, "sys-gaitswap", &[]);
    let up = sys
        .wait_all_ready(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("the process set did not come up:\n{}", sys.log_text()));
    let bus_start = hexapod_tests::bus_start(&up);
    let remote_t0 = bus_start.elapsed().as_micros() as u64;
    let remote = sys.start_remote(
        "# seconds  fields\n1.0 height=0.07\n25.0 vx=0.04 yaw_rate=0.2\n",
        &[],
    );

    std::thread::sleep(Duration::from_secs(5));
    let us = |t: Instant| t.duration_since(bus_start).as_micros() as u64;
    let mut swaps = Vec::new();
    for n in 0..6 {
        let name = if n % 2 == 0 { "gait" } else { "ik" };
        let (t0, t1) = hexapod_tests::swap_checked(&sys, name, n);
        swaps.push((name, us(t0), us(t1)));
        std::thread::sleep(Duration::from_millis(1500));
    }
    remote.finish();
    sys.stop_cleanly(Duration::from_secs(40));
    let log_text = sys.log_text();
    assert_eq!(
        log_text.matches("gait took over").count(),
        3,
        "every gait swap is a hand-over of the state:\n{log_text}"
    );

    let log = BusLog::read(&sys.trace).expect("trace");
    let summary = log.check();
    assert!(summary.passed(), "trace check:\n{summary}");
    assert!(summary.every_servo_every_cycle(), "{summary}");
    let cyc = cycles(&log);
    let cycle_us = median_cycle_us(&cyc);
    // Walking without a swap: from 2.5 s after the client's start (it walks from 1 s on) to
    // the first swap.
    let walking = figures(&log, &cyc, remote_t0 + 2_500_000, swaps[0].1);
    assert!(walking.step > 0, "the robot did not walk");
    eprintln!(
        "walking: largest target step {} counts ({:.2} deg), longest TX gap {} us, \
         repeated cycles {}, median cycle {cycle_us} us",
        walking.step,
        deg(walking.step),
        walking.gap_us,
        walking.repeats
    );
    // The longest TX gap of the whole walk away from every swap window.
    let walk_end = remote_t0 + 25_000_000;
    let mut outside_gap_us = walking.gap_us;
    // On a loaded machine gait is sometimes late and integrates two periods in one step,
    // while walking too: the step baseline is all the walking away from the swaps.
    let mut away_step = walking.step;
    let mut from = swaps[0].2 + WINDOW_US;
    for &(_, a, b) in &swaps[1..] {
        let to = a.saturating_sub(WINDOW_US / 4);
        if to > from {
            let f = figures(&log, &cyc, from, to);
            outside_gap_us = outside_gap_us.max(f.gap_us);
            away_step = away_step.max(f.step);
        }
        from = b + WINDOW_US;
    }
    if walk_end > from {
        let f = figures(&log, &cyc, from, walk_end);
        outside_gap_us = outside_gap_us.max(f.gap_us);
        away_step = away_step.max(f.step);
    }
    eprintln!(
        "away from the swaps: longest TX gap {outside_gap_us} us, largest target step \
         {away_step} counts ({:.2} deg)",
        deg(away_step)
    );
    for (n, &(name, a, b)) in swaps.iter().enumerate() {
        let f = figures(&log, &cyc, a.saturating_sub(WINDOW_US / 4), b + WINDOW_US);
        eprintln!(
            "swap {} ({name}): largest target step {} counts ({:.2} deg), longest TX gap {} us, \
             longest run of repeated cycles {}",
            n + 1,
            f.step,
            deg(f.step),
            f.gap_us,
            f.repeats
        );
        assert!(
            f.step <= away_step + away_step / 10,
            "swap {} ({name}): a target moved {} counts per planner period (walking: {away_step})",
            n + 1,
            f.step,
        );
        // The bus never waits for gait or ik; its gaps are the machine's: on a loaded 2-core
        // VM plain walking shows up to 30 ms, so the gap is a printed figure (timing goals
        // belong in benches), asserted only against the bus's hold limit.
        assert!(
            f.gap_us < 250_000,
            "swap {} ({name}): the bus sent nothing for {} us (a cycle: {cycle_us} us, \
             walking without a swap: up to {outside_gap_us} us)",
            n + 1,
            f.gap_us
        );
        assert!(
            f.repeats <= 1,
            "swap {} ({name}): {} cycles in a row repeated the targets; the hand-overs \
             (swaps at {:?} us on the bus's clock):\n{}",
            n + 1,
            f.repeats,
            swaps,
            handover_lines(&log_text)
        );
    }
}

/// The supervisor log's lines about the hand-overs and the gait's watchdog, for a failure.
fn handover_lines(log: &str) -> String {
    const WORDS: [&str; 10] = [
        "took over",
        "handed over",
        "did not take over",
        "standing by",
        "resumed",
        "watchdog",
        "swap",
        "stopped",
        "offline",
        "link",
    ];
    log.lines()
        .filter(|l| WORDS.iter().any(|w| l.contains(w)))
        .collect::<Vec<_>>()
        .join("\n")
}
