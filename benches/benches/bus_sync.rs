//! Sync write and sync read against the thesis protocol (issue 15), in the same run
//! (`cargo bench -p hexapod-benches --bench bus_sync`).
//!
//! Virtual time, against the servo simulator's `BusSim` (the real firmware on a simulated
//! 1-wire line at 1 Mbaud, echo mode), each case through the bus loop the process runs:
//!
//! 1. **full update of 30 targets on the wire**: per cycle, from the start of the first frame
//!    carrying a target to the end of the last one, plus the 180 µs gap before the next host
//!    frame may start. Thesis: 30 × (120 + 180) µs = 9.0 ms; sync: one 100-byte frame,
//!    1000 + 180 µs. Goal ≤ 1.3 ms.
//! 2. **cycle period**: sync with a sync read of all 30 positions every cycle (goal ≤ 6 ms),
//!    sync with reads off (goal ≤ 2.5 ms: a new target to every servo every control period),
//!    against the thesis cycle of 30 writes and the default 2 reads.
//! 3. **position age**: the time between two position readings of one servo (each servo,
//!    every reading); the thesis protocol reads 2 servos a cycle.
//!
//! Then the same cycles in real time on a pseudo-terminal against the simulator's process
//! shell (a thread here), CLOCK_MONOTONIC, with the simulator's pty timeouts; the ratio of
//! each real-time median to its virtual-time median (goal: within 10 %).
//!
//! Violations are counted by the scheduler's online checker and by the trace checker over
//! every recorded frame.

use hexapod_benches::{bench_mode, Machine, Summary, Table, Unit};
use hexapod_bus::bus_loop::{BusIo, BusLoop};
use hexapod_bus::port::{RealIo, SerialLine};
use hexapod_bus::rules::{frame_us, Rules};
use hexapod_bus::schedule::{trace_of, ScheduleConfig, Scheduler, WireEvent};
use hexapod_bus::trace::{self, Summary as Check};
use hexapod_bus::virtual_time::VirtualIo;
use hexapod_node::clock::{now_us as monotonic_us, MonotonicClock};
use hexapod_replay::line::SimLine;
use hexapod_servo_sim::bus::BusSim;
use hexapod_servo_sim::config::SimConfig;
use hexapod_servo_sim::shell::{self as sim_shell, ShellOptions};
use rt_config::{BusProtocol, EchoMode};
use shm_types::JointTargets;

/// One configuration of the bus.
#[derive(Debug, Clone, Copy)]
struct Case {
    name: &'static str,
    protocol: BusProtocol,
    /// Thesis: reads per cycle; sync: a sync read every this many cycles.
    reads: u8,
}

const THESIS_NO_READS: Case = Case {
    name: "thesis, 0 reads",
    protocol: BusProtocol::Thesis,
    reads: 0,
};
const THESIS: Case = Case {
    name: "thesis, 2 reads",
    protocol: BusProtocol::Thesis,
    reads: 2,
};
const SYNC: Case = Case {
    name: "sync, read every cycle",
    protocol: BusProtocol::Auto,
    reads: 1,
};
const SYNC_NO_READS: Case = Case {
    name: "sync, reads off",
    protocol: BusProtocol::Auto,
    reads: 0,
};

/// What one run gave.
struct Run {
    periods_us: Vec<u64>,
    update_us: Vec<u64>,
    position_age_us: Vec<u64>,
    check: Check,
    online_violations: u64,
    timeouts: u64,
    protocol: &'static str,
}

fn config(case: Case, realtime: bool) -> ScheduleConfig {
    let cfg = rt_config::Config::default();
    let mut sc = ScheduleConfig {
        echo: EchoMode::Echo,
        protocol: case.protocol,
        ..ScheduleConfig::from_config(&cfg.bus, &cfg.safety)
    };
    if case.protocol == BusProtocol::Thesis {
        sc.reads_per_cycle = case.reads;
    } else {
        sc.sync_read_every = case.reads;
    }
    if realtime {
        sc.response_timeout_us = cfg.servo_sim.host_response_timeout_us;
        sc.echo_timeout_us = cfg.servo_sim.host_echo_timeout_us;
    }
    sc
}

fn joints() -> Vec<rt_config::JointConfig> {
    rt_config::Config::default()
        .robot
        .joints_in_bus_order()
        .collect()
}

/// Runs `cycles` cycles (after 4 start-up cycles: probe, enabling, enabled, one more) on `io`.
fn run<I: BusIo>(sc: ScheduleConfig, io: &mut I, cycles: usize, t0: u64) -> Run {
    let mut bus = BusLoop::new(Scheduler::new(sc, &joints()).unwrap(), true);
    let mut targets = JointTargets::default();
    let mut periods = Vec::new();
    let mut events: Vec<WireEvent> = Vec::new();
    let mut measured_from = 0;
    let warm = 4;
    for c in 0..cycles + warm {
        for (k, a) in targets.angles.iter_mut().flatten().enumerate() {
            *a = 0.2 * ((c as f64) * 0.05 + k as f64).sin();
        }
        targets.stamp.seq = c as u64 + 1;
        let mut fresh = Some(targets);
        if c == warm {
            measured_from = events.len();
        }
        let r = bus
            .run_cycle(io, &mut |_| fresh.take(), |e| {
                let mut e = *e;
                e.t_us -= t0;
                events.push(e)
            })
            .unwrap();
        if c > warm {
            periods.push(r.period_us);
        }
    }
    let gap = u64::from(sc.rules.inter_frame_gap_us);
    // Full update on the wire, per cycle (cycle marks from the scheduler).
    let mut update_us = Vec::new();
    let mut span: Option<(u64, u64)> = None;
    let mut last_rx: Vec<Option<u64>> = vec![None; 256];
    let mut position_age_us = Vec::new();
    for e in &events[measured_from..] {
        if e.tx && e.cycle_start {
            if let Some((a, b)) = span.take() {
                update_us.push(b + gap - a);
            }
        }
        let f = e.frame();
        if e.tx && f.len() > 8 && f[7] == 4 && (f[5] == 1 || f[5] == 2) {
            let end = e.t_us + frame_us(f.len(), sc.baud);
            span = Some(span.map_or((e.t_us, end), |(a, _)| (a, end)));
        }
        // A position response (length byte 4: 2 data bytes).
        if !e.tx && f.len() == 11 && f[6] == 4 {
            let id = usize::from(f[4]);
            if let Some(prev) = last_rx[id] {
                position_age_us.push(e.t_us - prev);
            }
            last_rx[id] = Some(e.t_us);
        }
    }
    let check = trace::check(&trace_of(sc.baud, &events), Rules::THESIS);
    let c = *bus.scheduler().counters();
    Run {
        periods_us: periods,
        update_us,
        position_age_us,
        check,
        online_violations: c.rule_violations,
        timeouts: c.timeouts,
        protocol: bus.scheduler().protocol().as_str(),
    }
}

fn virtual_run(case: Case, cycles: usize) -> Run {
    let mut sim = BusSim::new(&SimConfig::default()).unwrap();
    sim.advance(100_000); // power-up
    let mut io = VirtualIo::new(SimLine::new(sim, true), 100_000);
    run(config(case, false), &mut io, cycles, 0)
}

/// The same on a pty against the simulator shell, for about `seconds` of cycles.
fn pty_run(case: Case, cycles: usize) -> Result<Run, String> {
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let link = dir
        .path()
        .join(format!("bus-sync-bench-{}", std::process::id()));
    let opts = ShellOptions {
        link: link.clone(),
        baud: 1_000_000,
        sim: SimConfig::default(),
    };
    let sim = sim_shell::spawn(&opts).map_err(|e| format!("simulator not ready: {e}"))?;
    let sc = config(case, true);
    let port = SerialLine::open(&link, sc.baud).map_err(|e| e.to_string())?;
    let mut io = RealIo {
        line: port,
        clock: MonotonicClock::default(),
    };
    let t0 = monotonic_us();
    let r = run(sc, &mut io, cycles, t0);
    drop(sim);
    Ok(r)
}

fn us(v: &[u64]) -> Option<Summary> {
    Summary::of(&mut v.iter().map(|&x| x as f64 * 1e3).collect::<Vec<_>>())
}

fn note(t: &mut Table, case: Case, r: &Run, time: &str) {
    t.note(format!(
        "{} ({time}, protocol {}): {} cycles; trace check: {} violations, {}/{} reads answered; \
         online violations {}, timeouts {}",
        case.name,
        r.protocol,
        r.periods_us.len(),
        r.check.violations.len(),
        r.check.totals.answered_reads,
        r.check.totals.reads,
        r.online_violations,
        r.timeouts
    ));
}

fn main() {
    let quick = !bench_mode();
    let machine = Machine::start();
    let cycles = if quick { 10 } else { 400 };
    let cases = [THESIS_NO_READS, THESIS, SYNC, SYNC_NO_READS];
    let runs: Vec<Run> = cases.iter().map(|&c| virtual_run(c, cycles)).collect();

    let mut t = Table::new(
        "full update of 30 targets on the wire (virtual time, BusSim, 1 Mbaud, echo)",
        Unit::Us,
    );
    let thesis_update = us(&runs[0].update_us);
    let sync_update = us(&runs[3].update_us);
    t.row("thesis: 30 target writes + gap", thesis_update);
    t.row("sync: one sync write + gap", sync_update);
    t.ratio("sync / thesis", sync_update, thesis_update);
    t.ratio_to("sync / 1.3 ms goal", sync_update, 1.3e6);
    t.print();

    let mut t = Table::new("cycle period (virtual time, same run)", Unit::Us);
    for (c, r) in cases.iter().zip(&runs) {
        t.row(c.name, us(&r.periods_us));
    }
    t.ratio_to(
        "sync, read every cycle / 6 ms goal",
        us(&runs[2].periods_us),
        6e6,
    );
    t.ratio_to(
        "sync, reads off / 2.5 ms goal",
        us(&runs[3].periods_us),
        2.5e6,
    );
    t.ratio(
        "sync, read every cycle / thesis, 2 reads",
        us(&runs[2].periods_us),
        us(&runs[1].periods_us),
    );
    for (c, r) in cases.iter().zip(&runs) {
        note(&mut t, *c, r, "virtual");
    }
    t.print();

    let mut t = Table::new(
        "time between two position readings of a servo (virtual time)",
        Unit::Us,
    );
    t.row("thesis, 2 reads", us(&runs[1].position_age_us));
    t.row("sync, read every cycle", us(&runs[2].position_age_us));
    t.print();

    let pty_cycles = if quick { 10 } else { 300 };
    let mut t = Table::new(
        "cycle period on the pseudo-terminal (real time, servo-sim shell, CLOCK_MONOTONIC)",
        Unit::Us,
    );
    for (c, v) in cases.iter().zip(&runs) {
        match pty_run(*c, pty_cycles) {
            Ok(r) => {
                let real = us(&r.periods_us);
                t.row(format!("{} (pty)", c.name), real);
                t.ratio(
                    format!("{}: pty / virtual", c.name),
                    real,
                    us(&v.periods_us),
                );
                if c.name == SYNC_NO_READS.name {
                    t.row("sync update on the wire (pty)", us(&r.update_us));
                }
                note(&mut t, *c, &r, "pty");
            }
            Err(e) => {
                t.note(format!("{}: pty run skipped: {e}", c.name));
            }
        }
    }
    t.note(machine.line());
    t.print();
}
