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
//!    (`clock_nanosleep(TIMER_ABSTIME)` only), in the same run, at the frame slot of 300 µs;
//!    once with normal scheduling and once at the bus thread's SCHED_FIFO priority (when the
//!    OS permits), which is how the bus runs.
//!
//! Each table gives median, p99, p99.9 and max, and the ratio of each case to its baseline
//! measured in the same run: the cycle against the 9.0 ms floor, the bus's wait against the
//! bare sleep-until loop, the scheduler's CPU cost against the 300 µs frame slot it must fit
//! in.

use std::time::Instant;

use hexapod_benches::{bench_mode, timer_cost, Machine, Summary, Table, Unit};

use hexapod_bus::bus_loop::BusLoop;
use hexapod_bus::rules::Rules;
use hexapod_bus::schedule::{trace_of, Action, ScheduleConfig, Scheduler, TargetsIn, WireEvent};
use hexapod_bus::trace;
use hexapod_bus::virtual_time::{IdealServos, VirtualIo, VirtualLine};
use hexapod_node::clock::{now_us as monotonic_us, sleep_until_ns, Clock, MonotonicClock};
use hexapod_replay::line::SimLine;
use hexapod_servo_sim::bus::BusSim;
use hexapod_servo_sim::config::SimConfig;
use rt_config::EchoMode;
use shm_types::JointTargets;

/// µs samples as ns for [`Summary`].
fn us_samples(v: &[u64]) -> Option<Summary> {
    Summary::of(&mut v.iter().map(|&us| us as f64 * 1e3).collect::<Vec<_>>())
}

fn joints() -> Vec<rt_config::JointConfig> {
    rt_config::Config::default()
        .robot
        .joints_in_bus_order()
        .collect()
}

/// Cycle periods of the bus against BusSim, and the counters line, for `reads` per cycle.
fn cycle_bench(t: &mut Table, reads: u8, cycles: usize) {
    let cfg = rt_config::Config::default();
    let sc = ScheduleConfig {
        reads_per_cycle: reads,
        echo: EchoMode::Echo,
        // The thesis protocol's cycle (benches/bus_sync.rs compares it with sync).
        protocol: rt_config::BusProtocol::Thesis,
        ..ScheduleConfig::from_config(&cfg.bus, &cfg.safety)
    };
    let mut bus = BusLoop::new(Scheduler::new(sc, &joints()).unwrap(), true);
    let mut sim = BusSim::new(&SimConfig::default()).unwrap();
    sim.advance(100_000); // power-up
    let mut io = VirtualIo::new(SimLine::new(sim, true), 100_000);
    let mut targets = JointTargets::default();
    let mut periods = Vec::new();
    let mut events: Vec<WireEvent> = Vec::new();
    for c in 0..cycles + 3 {
        for (k, a) in targets.angles.iter_mut().flatten().enumerate() {
            *a = 0.2 * ((c as f64) * 0.05 + k as f64).sin();
        }
        targets.stamp.seq = c as u64 + 1;
        let mut fresh = Some(targets);
        let r = bus
            .run_cycle(&mut io, &mut |_| fresh.take(), |e| events.push(*e))
            .unwrap();
        if c >= 3 {
            periods.push(r.period_us);
        }
    }
    let summary = trace::check(&trace_of(sc.baud, &events), Rules::THESIS);
    let lost_busy: u64 = io
        .line
        .sim()
        .reports()
        .iter()
        .map(|r| r.counters.lost_busy)
        .sum();
    let c = *bus.scheduler().counters();
    let mean = periods.iter().sum::<u64>() as f64 / periods.len().max(1) as f64;
    let floor = 9000.0;
    let period = us_samples(&periods);
    t.row(format!("cycle period, {reads} reads/cycle"), period);
    t.ratio_to(
        format!("{reads} reads/cycle / 9.0 ms floor"),
        period,
        floor * 1e3,
    );
    t.note(format!(
        "{reads} reads/cycle, {cycles} cycles: mean {mean:.1} µs = {:.4} × floor; responses {}/{} reads, \
         timeouts {}, collisions {}; violations: online {}, trace check {}, firmware lost-busy {}",
        mean / floor,
        c.responses,
        summary.totals.reads,
        c.timeouts,
        c.collisions,
        c.rule_violations,
        summary.violations.len(),
        lost_busy
    ));
}

/// The scheduler's CPU cost per frame against ideal servos.
fn cpu_bench(t: &mut Table, cycles: usize) {
    let sc = ScheduleConfig {
        reads_per_cycle: 6,
        ..ScheduleConfig::default()
    };
    let ids: Vec<u8> = joints().iter().map(|j| j.servo_id).collect();
    // Warm up through the enabling cycles in the bus loop, then take its scheduler and line.
    let mut bus = BusLoop::new(Scheduler::new(sc, &joints()).unwrap(), false);
    let mut io = VirtualIo::new(IdealServos::new(&ids, sc.baud, true, 40), 1000);
    let mut warm = JointTargets::default();
    for c in 0..5 {
        for a in warm.angles.iter_mut().flatten() {
            *a = 0.1;
        }
        warm.stamp.seq = c + 1;
        let mut fresh = Some(warm);
        bus.run_cycle(&mut io, &mut |_| fresh.take(), |_| {})
            .unwrap();
    }
    let mut s = bus.scheduler().clone();
    let VirtualIo {
        mut line,
        now_us: mut now,
    } = io;
    let angles = vec![0.1f64; 30];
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
                Action::Targets => s.offer_targets(now, None).unwrap(),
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
    let as_f64 = |v: &[u64]| Summary::of(&mut v.iter().map(|&x| x as f64).collect::<Vec<_>>());
    let poll = as_f64(&poll_ns);
    let rx = as_f64(&rx_ns);
    t.row("scheduler poll() emitting a frame", poll)
        .row("scheduler on_rx_bytes(), one received byte", rx)
        .row(
            "timer: Instant::now() pair (inside every sample)",
            timer_cost(poll_ns.len().max(1)),
        )
        .ratio_to("poll() / 300 µs frame slot", poll, 300_000.0)
        .ratio_to("on_rx_bytes() / 10 µs byte time", rx, 10_000.0);
    t.note(format!(
        "{cycles} cycles of 30 target writes + 6 reads; every call timed on its own"
    ));
}

/// Frame-start lateness of the bus's wait against a bare sleep-until, interleaved, on a thread
/// of its own: with normal scheduling, or at `fifo` (SCHED_FIFO priority) as the bus thread
/// runs. Fails with the reason when the real-time set-up is refused.
fn lateness_bench(table: &mut Table, n: usize, fifo: Option<u8>) -> Result<(), String> {
    let run = move || -> Result<[Vec<u64>; 3], String> {
        if let Some(priority) = fifo {
            let report = rt_config::rt::apply(&rt_config::RtSettings {
                priority: Some(priority),
                cpus: Vec::new(),
                mlockall: false,
            });
            if !report.fully_applied() {
                return Err(format!("real-time set-up refused: {report}"));
            }
        }
        let slot = 300u64;
        let mut bare = Vec::with_capacity(n);
        let mut spin50 = Vec::with_capacity(n);
        let mut spin100 = Vec::with_capacity(n);
        let mut c50 = MonotonicClock { spin_us: 50 };
        let mut c100 = MonotonicClock { spin_us: 100 };
        // Interleave the three so they see the same machine load.
        let mut t = monotonic_us() + 1000;
        for _ in 0..n {
            sleep_until_ns(t * 1000);
            bare.push(monotonic_us().saturating_sub(t));
            t = monotonic_us() + slot;
            c50.sleep_until(t);
            spin50.push(c50.now_us().saturating_sub(t));
            t = monotonic_us() + slot;
            c100.sleep_until(t);
            spin100.push(c100.now_us().saturating_sub(t));
            t = monotonic_us() + slot;
        }
        Ok([bare, spin50, spin100])
    };
    let [bare, spin50, spin100] = std::thread::spawn(run)
        .join()
        .map_err(|_| "the lateness thread panicked".to_string())??;
    let tag = fifo.map_or(String::new(), |p| format!(" [fifo {p}]"));
    let bare = us_samples(&bare);
    let spin50 = us_samples(&spin50);
    let spin100 = us_samples(&spin100);
    table
        .row(format!("bare clock_nanosleep(ABS) sleep-until{tag}"), bare)
        .row(format!("bus wait: + 50 µs spin (default){tag}"), spin50)
        .row(format!("bus wait: + 100 µs spin{tag}"), spin100)
        .ratio(format!("50 µs spin / bare{tag}"), spin50, bare)
        .ratio(format!("100 µs spin / bare{tag}"), spin100, bare);
    Ok(())
}

fn main() {
    // `cargo test --benches` runs bench targets with --bench absent: keep it short then.
    let quick = !bench_mode();
    let machine = Machine::start();
    let cycles = if quick { 10 } else { 300 };
    let mut t = Table::new(
        "bus full-update cycle (virtual time, servo-sim BusSim, 1 Mbaud, echo)",
        Unit::Us,
    );
    cycle_bench(&mut t, 0, cycles);
    cycle_bench(&mut t, 2, cycles);
    cycle_bench(&mut t, 6, cycles);
    t.print();
    let mut t = Table::new(
        "scheduler CPU cost per frame (ideal servos, 6 reads/cycle)",
        Unit::Ns,
    );
    cpu_bench(&mut t, if quick { 10 } else { 3000 });
    t.print();
    let mut t = Table::new(
        "frame-start lateness on CLOCK_MONOTONIC, 300 µs deadlines, same run",
        Unit::Us,
    );
    let n = if quick { 50 } else { 5000 };
    let bus_priority = rt_config::Config::default().rt_for("bus").priority;
    for fifo in [None, bus_priority] {
        if let Err(e) = lateness_bench(&mut t, n, fifo) {
            t.note(format!("lateness run skipped: {e}"));
        }
        if bus_priority.is_none() {
            break;
        }
    }
    t.note(format!(
        "{n} deadlines per case, the three cases interleaved; first with normal scheduling \
         (timer slack 50 µs), then [fifo] at the bus thread's SCHED_FIFO priority (no slack); \
         1 µs resolution, so a 0 µs baseline figure gives an infinite ratio"
    ))
    .note(machine.line());
    t.print();
}
