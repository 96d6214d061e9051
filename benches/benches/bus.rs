//! Bus scheduler benches (`cargo bench -p hexapod-benches --bench bus`).
//!
//! 1. Full-update cycle time in virtual time against the servo simulator's `BusSim` (the real
//!    servo firmware on a simulated 1-wire line at 1 Mbaud, echo mode), against the floor of
//!    30 × (120 + 180) µs = 9.0 ms, for 0 reads and the default reads per cycle. A "full update
//!    cycle" is the 30 target writes plus the configured reads, measured from the first frame of
//!    one cycle to the first frame of the next. Violations are counted three ways: the
//!    scheduler's online checker, the offline trace checker over every recorded frame, and the
//!    firmware's own count of frames lost because the servo was still busy.
//! 2. The scheduler's CPU cost per frame (the `poll` that emits a frame, and handing it the
//!    frame's echo and response bytes), against the ideal-servo line model.
//! 3. Frame-start lateness on the real clock: the bus's absolute-deadline wait
//!    (`clock_nanosleep(TIMER_ABSTIME)` + a short spin) against a bare sleep-until loop
//!    (`clock_nanosleep(TIMER_ABSTIME)` only), in the same run, at the frame slot of 300 µs.
//!
//! Each table gives median, p99, p99.9 and max.

use std::time::Instant;

use hexapod_bus::rules::Rules;
use hexapod_bus::schedule::{Action, ScheduleConfig, Scheduler, TargetsIn, WireEvent};
use hexapod_bus::shell::{monotonic_us, sleep_until_abs, Clock, MonotonicClock};
use hexapod_bus::trace::{self, Dir, Record, Trace};
use hexapod_bus::virtual_time::{run_cycle, run_cycle_traced, IdealServos, VirtualLine};
use hexapod_replay::line::SimLine;
use hexapod_servo_sim::bus::BusSim;
use hexapod_servo_sim::config::SimConfig;
use rt_config::EchoMode;

fn pct(v: &mut [u64], p: f64) -> u64 {
    v.sort_unstable();
    let i = ((v.len() as f64 - 1.0) * p).round() as usize;
    v[i]
}

fn row(name: &str, unit: &str, v: &mut [u64]) {
    let med = pct(v, 0.5);
    let p99 = pct(v, 0.99);
    let p999 = pct(v, 0.999);
    let max = *v.iter().max().unwrap_or(&0);
    println!("| {name:<44} | {med:>8} | {p99:>8} | {p999:>8} | {max:>8} | {unit} |");
}

fn header() {
    println!(
        "| {:<44} | {:>8} | {:>8} | {:>8} | {:>8} | unit |",
        "", "median", "p99", "p99.9", "max"
    );
    println!(
        "|{:-<46}|{:-<10}|{:-<10}|{:-<10}|{:-<10}|------|",
        "", "", "", "", ""
    );
}

fn joints() -> Vec<rt_config::JointConfig> {
    rt_config::Config::default()
        .robot
        .legs
        .iter()
        .flat_map(|l| l.joints.iter().copied())
        .collect()
}

fn cycle_bench(reads: u8, cycles: usize) {
    let cfg = rt_config::Config::default();
    let sc = ScheduleConfig {
        reads_per_cycle: reads,
        echo: EchoMode::Echo,
        ..ScheduleConfig::from_config(&cfg.bus, &cfg.safety)
    };
    let mut s = Scheduler::new(sc, &joints()).unwrap();
    s.set_wire_tap(true);
    let mut sim = BusSim::new(&SimConfig::default()).unwrap();
    sim.advance(100_000); // power-up
    let mut line = SimLine::new(sim, true);
    let mut now = 100_000u64;
    let mut angles = vec![0.0f64; 30];
    let mut periods = Vec::new();
    let mut events: Vec<WireEvent> = Vec::new();
    for c in 0..cycles + 3 {
        for (k, a) in angles.iter_mut().enumerate() {
            *a = 0.2 * ((c as f64) * 0.05 + k as f64).sin();
        }
        let t = TargetsIn {
            seq: c as u64 + 1,
            input_time_ns: 0,
            angles_rad: &angles,
        };
        let r =
            run_cycle_traced(&mut s, &mut line, &mut now, Some(t), |e| events.push(*e)).unwrap();
        if c >= 3 {
            periods.push(r.period_us);
        }
    }
    let records: Vec<Record> = events
        .iter()
        .enumerate()
        .map(|(i, e)| Record {
            line: i + 2,
            t_us: e.t_us,
            dir: if e.tx { Dir::Tx } else { Dir::Rx },
            bytes: e.frame().to_vec(),
            cycle_start: e.cycle_start,
        })
        .collect();
    let summary = trace::check(
        &Trace {
            baud: sc.baud,
            records,
        },
        Rules::THESIS,
    );
    let lost_busy: u64 = line
        .sim()
        .reports()
        .iter()
        .map(|r| r.counters.lost_busy)
        .sum();
    let c = *s.counters();
    let mean = periods.iter().sum::<u64>() as f64 / periods.len() as f64;
    let floor = 9000.0;
    row(
        &format!("cycle period, {reads} reads/cycle ({cycles} cycles)"),
        "µs",
        &mut periods,
    );
    println!(
        "|   mean {mean:.1} µs = {:.4} × floor 9000 µs; responses {}/{} reads, timeouts {}, collisions {}; violations: online {}, trace check {}, firmware lost-busy {}",
        mean / floor,
        c.responses,
        summary.totals.reads,
        c.timeouts,
        c.collisions,
        c.rule_violations,
        summary.violations.len(),
        lost_busy
    );
}

fn cpu_bench(cycles: usize) {
    let sc = ScheduleConfig {
        reads_per_cycle: 6,
        ..ScheduleConfig::default()
    };
    let ids: Vec<u8> = joints().iter().map(|j| j.servo_id).collect();
    let mut s = Scheduler::new(sc, &joints()).unwrap();
    let mut line = IdealServos::new(&ids, sc.baud, true, 40);
    let mut now = 1000u64;
    let angles = vec![0.1f64; 30];
    // Warm up through the enabling cycles.
    for c in 0..5 {
        let t = TargetsIn {
            seq: c,
            input_time_ns: 0,
            angles_rad: &angles,
        };
        run_cycle(&mut s, &mut line, &mut now, Some(t)).unwrap();
    }
    let mut poll_ns = Vec::new();
    let mut rx_ns = Vec::new();
    let mut buf = [0u8; 64];
    for c in 0..cycles {
        let t = TargetsIn {
            seq: 100 + c as u64,
            input_time_ns: 0,
            angles_rad: &angles,
        };
        s.begin_cycle(now, Some(t)).unwrap();
        loop {
            let t0 = Instant::now();
            let a = s.poll(now);
            let dt = t0.elapsed().as_nanos() as u64;
            match a {
                Action::Transmit(tx) => {
                    poll_ns.push(dt);
                    line.send(tx.bytes, now);
                }
                Action::WaitUntil(t) | Action::WaitRx { deadline: t } => {
                    // Hand over everything up to the deadline at once (echo + response).
                    let at = match line.next_rx_us() {
                        Some(r) if r <= t => {
                            // Let the whole frame arrive.
                            let mut last = r;
                            while let Some(n) = line.next_rx_us() {
                                if n > t || n > last + 20 {
                                    break;
                                }
                                last = n;
                                let k = line.advance(n, &mut buf[..1]);
                                if k == 0 {
                                    break;
                                }
                                let t1 = Instant::now();
                                s.on_rx_bytes(&buf[..k], n);
                                rx_ns.push(t1.elapsed().as_nanos() as u64);
                            }
                            last
                        }
                        _ => t,
                    };
                    now = now.max(at);
                }
                Action::CycleDone(_) => break,
                Action::Idle => panic!("no cycle"),
            }
        }
    }
    row("scheduler poll() emitting a frame", "ns", &mut poll_ns);
    row(
        "scheduler on_rx_bytes(), one received byte",
        "ns",
        &mut rx_ns,
    );
}

fn lateness_bench(n: usize) {
    let slot = 300u64;
    let mut bare = Vec::with_capacity(n);
    let mut spin50 = Vec::with_capacity(n);
    let mut spin100 = Vec::with_capacity(n);
    let mut c50 = MonotonicClock { spin_us: 50 };
    let mut c100 = MonotonicClock { spin_us: 100 };
    // Interleave the three so they see the same machine load.
    let mut t = monotonic_us() + 1000;
    for _ in 0..n {
        sleep_until_abs(t);
        bare.push(monotonic_us().saturating_sub(t));
        t = monotonic_us() + slot;
        c50.sleep_until(t);
        spin50.push(c50.now_us().saturating_sub(t));
        t = monotonic_us() + slot;
        c100.sleep_until(t);
        spin100.push(c100.now_us().saturating_sub(t));
        t = monotonic_us() + slot;
    }
    row("bare clock_nanosleep(ABS) sleep-until", "µs", &mut bare);
    row(
        "bus wait: clock_nanosleep(ABS) + 50 µs spin",
        "µs",
        &mut spin50,
    );
    row(
        "bus wait: clock_nanosleep(ABS) + 100 µs spin",
        "µs",
        &mut spin100,
    );
}

fn main() {
    // `cargo test --benches` runs bench targets with --bench absent: keep it short then.
    let quick = !std::env::args().any(|a| a == "--bench");
    let cycles = if quick { 10 } else { 300 };
    println!("## bus scheduler (virtual time, servo-sim BusSim, 1 Mbaud, echo)");
    header();
    cycle_bench(0, cycles);
    cycle_bench(2, cycles);
    cycle_bench(6, cycles);
    println!();
    println!("## scheduler CPU cost per frame (ideal servos, 6 reads/cycle)");
    header();
    cpu_bench(if quick { 10 } else { 3000 });
    println!();
    println!("## frame-start lateness on CLOCK_MONOTONIC, 300 µs deadlines, same run");
    header();
    lateness_bench(if quick { 50 } else { 5000 });
}
