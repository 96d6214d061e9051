//! Every fault of `[servo_sim.faults]` against the bus loop in virtual time: the servo
//! simulator (30 × servo-fw) with the fault injected, the bus loop the robot runs, joint
//! targets that move like walking, and the shell's port reopen on link-down (every 200 ms).
//! Deterministic and seeded: the same figures every run. The figures of
//! docs/RELIABILITY.md come from here:
//!
//! ```text
//! cargo test -p hexapod-replay --test faults -- --nocapture
//! ```

use hexapod_bus::bus_loop::{BusLoop, LoopCounters};
use hexapod_bus::rules::Rules;
use hexapod_bus::schedule::{
    trace_of, Counters, ScheduleConfig, Scheduler, ServoHealth, WireEvent,
};
use hexapod_bus::trace;
use hexapod_bus::virtual_time::VirtualIo;
use hexapod_replay::line::SimLine;
use hexapod_servo_sim::bus::BusSim;
use hexapod_servo_sim::config::SimConfig;
use hexapod_servo_sim::faults::FaultStats;
use rt_config::faults::{Brownout, ServoDown, Stuck};
use rt_config::{BusProtocol, Config, SimFaults};
use servo_fw::protocol::{AnyRequest, Operation};
use servo_fw::registers::{Register, RegisterValue};
use shm_types::JointTargets;

/// Virtual time the servos are powered before the bus starts, µs.
const POWER_UP_US: u64 = 10_000;
/// How often the shell reopens a port that is down, µs.
const REOPEN_EVERY_US: u64 = 200_000;

struct Outcome {
    counters: Counters,
    lp: LoopCounters,
    faults: FaultStats,
    events: Vec<WireEvent>,
    /// Per cycle: start µs, period µs, servos offline, motors on in the simulator.
    cycles: Vec<(u64, u64, usize, usize)>,
    /// Servos whose firmware target is not one the bus sent it.
    foreign_targets: usize,
    max_period_us: u64,
}

impl Outcome {
    /// First cycle start at or after `from_us` with every motor on and no servo offline.
    fn whole_again_us(&self, from_us: u64) -> Option<u64> {
        self.cycles
            .iter()
            .find(|c| c.0 >= from_us && c.2 == 0 && c.3 == 30)
            .map(|c| c.0)
    }

    /// Last cycle start before `until_us` at which all 30 motors were on.
    fn last_whole_before_us(&self, until_us: u64) -> Option<u64> {
        self.cycles
            .iter()
            .filter(|c| c.0 < until_us && c.3 == 30)
            .map(|c| c.0)
            .next_back()
    }

    fn report(&self, name: &str) {
        let c = &self.counters;
        println!(
            "{name}: injected: {} | bus: frames {} tx, {} responses, crc errors {}, bad \
             responses {}, collisions {}, retries {}, timeouts {}, offline {}, probes {}, \
             servo reinits {}, resets detected {} (suspects {}, position jumps {}), link downs \
             {}, reopens {}, missed cycles {}, longest cycle {} us, targets not sent by the bus \
             {}",
            self.faults,
            c.frames_tx,
            c.responses,
            c.crc_errors,
            c.bad_responses,
            c.collisions,
            c.retries,
            c.timeouts,
            c.offline_events,
            c.probes,
            c.servo_reinits,
            c.resets_detected,
            c.reset_suspects,
            c.position_jumps,
            self.lp.link_downs,
            self.lp.reopens,
            self.lp.missed_cycles,
            self.max_period_us,
            self.foreign_targets,
        );
    }
}

fn run(faults: SimFaults, protocol: BusProtocol, seconds: f64) -> Outcome {
    let mut project = Config::default();
    project.bus.protocol = protocol;
    let sc = ScheduleConfig::from_config(&project.bus, &project.safety);
    let joints: Vec<_> = project.robot.joints_in_bus_order().collect();
    let mut lp = BusLoop::new(Scheduler::new(sc, &joints).unwrap(), true);
    let sim_cfg = SimConfig {
        faults,
        ..SimConfig::from_project(&project)
    };
    let mut sim = BusSim::new(&sim_cfg).unwrap();
    sim.advance(POWER_UP_US);
    let mut io = VirtualIo::new(SimLine::new(sim, true), POWER_UP_US);
    let mut events = Vec::new();
    let mut cycles = Vec::new();
    let mut seq = 0u64;
    let mut last_reopen = 0u64;
    let mut max_period_us = 0;
    let mut sent: Vec<Vec<u16>> = vec![Vec::new(); 30];
    let ids: Vec<u8> = joints.iter().map(|j| j.servo_id).collect();
    let end = POWER_UP_US + (seconds * 1e6) as u64;
    while io.now_us < end {
        let mut source = |now: u64| {
            // Walking-like: every joint swings ±0.15 rad at 1 Hz, each at its own phase.
            seq += 1;
            let mut t = JointTargets::default();
            for (k, a) in t.angles.iter_mut().flatten().enumerate() {
                *a = 0.15 * (2.0 * std::f64::consts::PI * now as f64 * 1e-6 + k as f64).sin();
            }
            t.stamp.seq = seq;
            Some(t)
        };
        let r = lp
            .run_cycle(&mut io, &mut source, |e| events.push(*e))
            .unwrap();
        max_period_us = max_period_us.max(r.period_us);
        let offline = lp
            .scheduler()
            .servos()
            .filter(|s| s.health == ServoHealth::Offline)
            .count();
        let motors = io
            .line
            .sim()
            .reports()
            .iter()
            .filter(|r| r.motor_enabled)
            .count();
        cycles.push((r.start_us, r.period_us, offline, motors));
        if lp.link_down() && io.now_us >= last_reopen + REOPEN_EVERY_US {
            // What the bus shell does: reopen the port.
            last_reopen = io.now_us;
            lp.on_reopened();
        }
    }
    for e in events.iter().filter(|e| e.tx) {
        match AnyRequest::parse_bytes(e.frame()) {
            Ok(AnyRequest::Single(r)) if r.register == Register::TargetPosition as u8 => {
                if let (Operation::Write(p), Some(i)) = (r.op, ids.iter().position(|&x| x == r.id))
                {
                    let b = p.as_slice();
                    sent[i].push(u16::from_le_bytes([b[0], b[1]]));
                }
            }
            Ok(AnyRequest::SyncWrite(w)) if w.register() == Register::TargetPosition => {
                for (id, d) in w.entries() {
                    if let Some(i) = ids.iter().position(|&x| x == id) {
                        sent[i].push(u16::from_le_bytes([d[0], d[1]]));
                    }
                }
            }
            _ => {}
        }
    }
    let sim = io.line.sim();
    let foreign_targets = (0..30)
        .filter(|&i| {
            let fw = sim.servo(i).unwrap().firmware();
            match fw.register(Register::TargetPosition) {
                // 0: never written since the last power-up.
                RegisterValue::TargetPosition(0) => false,
                RegisterValue::TargetPosition(c) => !sent[i].contains(&c),
                _ => true,
            }
        })
        .count();
    Outcome {
        counters: *lp.scheduler().counters(),
        lp: *lp.counters(),
        faults: sim.fault_stats(),
        events,
        cycles,
        foreign_targets,
        max_period_us,
    }
}

fn us(s: f64) -> u64 {
    POWER_UP_US.max((s * 1e6) as u64)
}

/// The checks every faulty run must pass: the rules kept, nothing acted on that the bus did
/// not send, every motor on again at the end.
fn common(o: &Outcome) {
    let summary = trace::check(&trace_of(1_000_000, &o.events), Rules::THESIS);
    assert!(summary.passed(), "{summary}");
    assert_eq!(o.counters.rule_violations, 0);
    assert_eq!(
        o.foreign_targets, 0,
        "a servo acted on a frame the bus never sent"
    );
    let last = o.cycles.last().unwrap();
    assert_eq!((last.2, last.3), (0, 30), "whole again at the end");
}

#[test]
fn bit_errors_and_lost_bytes_are_rejected_and_retried() {
    for (name, f) in [
        (
            "byte errors 1e-3",
            SimFaults {
                seed: 1,
                byte_error_rate: 1e-3,
                ..SimFaults::default()
            },
        ),
        (
            "dropped bytes 1e-3",
            SimFaults {
                seed: 2,
                drop_rate: 1e-3,
                ..SimFaults::default()
            },
        ),
    ] {
        let o = run(f.clone(), BusProtocol::Auto, 3.0);
        o.report(name);
        common(&o);
        assert!(o.faults.bytes_hit() > 100, "{:?}", o.faults);
        assert!(o.counters.crc_errors + o.counters.collisions + o.counters.timeouts > 50);
        assert!(o.counters.retries > 0);
        assert_eq!(o.lp.link_downs, 0);
        // The same figures in every run.
        let again = run(f, BusProtocol::Auto, 3.0);
        assert_eq!((again.counters, again.faults), (o.counters, o.faults));
    }
}

#[test]
fn noise_bursts_are_rejected_and_the_bus_resynchronises() {
    let f = SimFaults {
        seed: 3,
        burst_rate_per_s: 5.0,
        burst_length_us: 500,
        ..SimFaults::default()
    };
    let o = run(f, BusProtocol::Auto, 3.0);
    o.report("noise bursts 5/s x 500 us");
    common(&o);
    assert!(o.faults.bursts > 5, "{:?}", o.faults);
    assert_eq!(o.lp.link_downs, 0);
}

#[test]
fn a_servo_that_dies_goes_offline_and_is_reinitialised_when_it_returns() {
    for protocol in [BusProtocol::Auto, BusProtocol::Thesis] {
        let f = SimFaults {
            servo_down: vec![ServoDown {
                id: 7,
                at_s: 1.0,
                for_s: 0.5,
            }],
            ..SimFaults::default()
        };
        let o = run(f, protocol, 3.0);
        o.report(&format!("servo 7 down 1.0 s + 0.5 s ({protocol:?})"));
        common(&o);
        assert_eq!(o.counters.offline_events, 1);
        assert!(o.counters.servo_reinits >= 1);
        let off = o.cycles.iter().find(|c| c.2 > 0).map(|c| c.0).unwrap();
        let back = o.whole_again_us(us(1.5)).unwrap();
        println!(
            "  offline {:.0} ms after it died; whole again {:.0} ms after it powered up",
            (off - us(1.0)) as f64 / 1e3,
            (back - us(1.5)) as f64 / 1e3
        );
        assert!(back - us(1.5) < 400_000);
        assert_eq!(o.lp.link_downs, 0);
    }
}

#[test]
fn a_servo_that_restarts_between_two_reads_is_checked_and_reinitialised_at_once() {
    // Down for less than `offline_after` reads: never offline, but it comes back reset
    // (motor off, RAM registers at their defaults). With sync reads (every servo read every
    // cycle) the missed read makes it suspect: its motor enable is read in the next cycle,
    // not when its turn of the checks comes (one servo in 5 cycles: up to 150 cycles). The
    // thesis protocol reads 2 servos a cycle in turn, so a restart of 4 ms is seen by no
    // read and only the rotation of the checks finds it.
    for protocol in [BusProtocol::Auto, BusProtocol::Thesis] {
        let f = SimFaults {
            servo_down: vec![ServoDown {
                id: 7,
                at_s: 1.0,
                for_s: 0.004,
            }],
            ..SimFaults::default()
        };
        let o = run(f, protocol, 2.5);
        o.report(&format!("servo 7 down 1.0 s + 4 ms ({protocol:?})"));
        common(&o);
        assert_eq!(o.counters.offline_events, 0, "never offline");
        assert!(o.counters.resets_detected >= 1);
        let back = o.whole_again_us(us(1.004)).unwrap();
        println!(
            "  every motor on again {:.0} ms after it powered up",
            (back - us(1.004)) as f64 / 1e3
        );
        let bound = match protocol {
            BusProtocol::Thesis => 2_000_000,
            _ => 100_000,
        };
        assert!(back - us(1.004) < bound);
    }
}

#[test]
fn a_brownout_is_noticed_and_every_servo_is_reinitialised() {
    let f = SimFaults {
        brownout: vec![Brownout { at_s: 1.0 }],
        ..SimFaults::default()
    };
    let o = run(f, BusProtocol::Auto, 2.0);
    o.report("brown-out at 1.0 s");
    common(&o);
    assert_eq!(o.counters.resets_detected, 1);
    let back = o.whole_again_us(us(1.0)).unwrap();
    println!(
        "  every motor on again {:.0} ms after the brown-out",
        (back - us(1.0)) as f64 / 1e3
    );
    assert!(back - us(1.0) < 200_000);
}

#[test]
fn a_stuck_line_is_link_down_then_reopened_and_whole_again() {
    let f = SimFaults {
        stuck: vec![Stuck {
            at_s: 1.0,
            for_s: 0.5,
        }],
        ..SimFaults::default()
    };
    let o = run(f, BusProtocol::Auto, 3.0);
    o.report("stuck line 1.0 s + 0.5 s");
    common(&o);
    assert!(o.lp.link_downs >= 1 && o.lp.reopens >= 1);
    let before = o.last_whole_before_us(us(1.0)).unwrap();
    let back = o.whole_again_us(us(1.5)).unwrap();
    println!(
        "  whole again {:.0} ms after the line came back (last whole cycle {:.0} ms before)",
        (back - us(1.5)) as f64 / 1e3,
        (us(1.0) - before) as f64 / 1e3
    );
    assert!(back - us(1.5) < 600_000);
}
