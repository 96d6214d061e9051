//! Servo tracking during the walk (issue 12, part 3): how far the servos' read-back positions
//! are from the targets last written to them, the peak motor currents, and a 90° step, with
//! the thesis's gains and with the feed-forward gains of the firmware's registers 24 and 25.
//!
//! In virtual time, deterministic (the machine's load does not enter). The walk is the host
//! side of a recorded replay trace (`tests/traces/walk-tripod.trace` and `turn.trace`: the
//! gait, IK and bus scheduler's frames, which do not depend on the servos' answers), fed to
//! fresh simulated servos (`servo-sim`'s `BusSim`: the real firmware and plant, the replay's
//! configuration) at their recorded times, shifted by 100 ms so that broadcast writes of the
//! case's gains can go first, as a bus writes them at enable time. Every 1 ms every servo whose
//! motor is on is sampled: present position (register 3, the firmware's calibrated reading)
//! minus the target last written to it, in degrees, from 0.3 s after its motor was switched
//! on ("after start-up"). The peak current is the largest motor current magnitude of any
//! servo at any plant sub-step in the same window. The step is `servo-sim`'s step experiment
//! (`hexapod servo step`): 135° → 225°, target streamed every 10 ms, current sampled every
//! control cycle against the 2.5 A protection.
//!
//! `cargo bench -p hexapod-benches --bench servo_tracking`

use std::path::Path;

use hexapod_bus::trace::{self, Dir, Trace};
use hexapod_replay::pipeline::sim_config;
use hexapod_servo_sim::bus::BusSim;
use hexapod_servo_sim::config::SimConfig;
use hexapod_servo_sim::step::{simulate_step, StepSpec};
use servo_fw::protocol::{AnyRequest, Operation, Payload, Request, BROADCAST_ID};
use servo_fw::registers::counts_to_rad;
use servo_fw::{PidGains, Register};

const OFFSET_US: u64 = 100_000;
const SAMPLE_US: u64 = 1_000;
const START_UP_US: u64 = 300_000;

/// One set of gains.
struct Case {
    name: &'static str,
    gains: PidGains,
    kv: f32,
    kf: f32,
}

#[derive(Default)]
struct Walk {
    errors_deg: Vec<f64>,
    peak_current_a: f64,
    trips: u64,
}

fn walk(trace: &Trace, sim: &SimConfig, case: &Case, out: &mut Walk) {
    let mut bus = BusSim::new(sim).expect("simulator configuration");
    bus.set_host_baud(trace.baud);
    let n = bus.len();
    let setup = [
        (Register::Kp, case.gains.kp),
        (Register::Ki, case.gains.ki),
        (Register::Kd, case.gains.kd),
        (Register::Kv, case.kv),
        (Register::Kf, case.kf),
    ];
    let mut buf = [0u8; servo_fw::protocol::MAX_FRAME_LEN];
    for (k, (reg, v)) in setup.iter().enumerate() {
        let req = Request::write(BROADCAST_ID, *reg as u8, Payload::from_f32(*v));
        let len = req.emit(&mut buf).expect("a write fits");
        bus.advance(10_000 + 5_000 * k as u64);
        bus.feed_host_bytes(&buf[..len], bus.now_us());
        while bus.pop_wire_byte().is_some() {}
    }
    let mut target: Vec<Option<u16>> = vec![None; n];
    let mut on_since: Vec<Option<u64>> = vec![None; n];
    let mut next_sample = OFFSET_US;
    let first_id = usize::from(sim.first_id);
    let mut sample_to = |bus: &mut BusSim, t: u64, target: &[Option<u16>], next: &mut u64| {
        while *next <= t {
            bus.advance(*next);
            while bus.pop_wire_byte().is_some() {}
            for i in 0..n {
                let Some(s) = bus.servo_mut(i) else { continue };
                let on = s.firmware().motor_enabled();
                match (on, on_since[i]) {
                    (true, None) => on_since[i] = Some(*next),
                    (false, _) => on_since[i] = None,
                    _ => {}
                }
                let Some(since) = on_since[i] else { continue };
                if *next < since + START_UP_US {
                    s.reset_peak_current();
                    continue;
                }
                let Some(tc) = target[i] else { continue };
                let pos = s.firmware().present_position();
                let e = (counts_to_rad(pos) - counts_to_rad(tc)).to_degrees();
                out.errors_deg.push(e.abs());
            }
            *next += SAMPLE_US;
        }
    };
    for r in trace.records.iter().filter(|r| r.dir == Dir::Tx) {
        let t = r.t_us + OFFSET_US;
        sample_to(&mut bus, t, &target, &mut next_sample);
        bus.advance(t);
        bus.feed_host_bytes(&r.bytes, t);
        let mut set = |id: u8, data: &[u8]| {
            let idx = usize::from(id).wrapping_sub(first_id);
            if let ([a, b], true) = (data, idx < n) {
                target[idx] = Some(u16::from_le_bytes([*a, *b]));
            }
        };
        match AnyRequest::parse_bytes(&r.bytes) {
            Ok(AnyRequest::Single(req)) if req.register == Register::TargetPosition as u8 => {
                if let Operation::Write(data) = req.op {
                    set(req.id, data.as_slice());
                }
            }
            Ok(AnyRequest::SyncWrite(w)) if w.register() == Register::TargetPosition => {
                for id in 0..=servo_fw::registers::ID_MAX {
                    if let Some(data) = w.data_for(id) {
                        set(id, data);
                    }
                }
            }
            _ => {}
        }
    }
    for i in 0..n {
        if let Some(s) = bus.servo(i) {
            out.peak_current_a = out.peak_current_a.max(s.peak_current_a());
            out.trips += s.firmware().counters().protection_trips;
        }
    }
}

fn pct(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let project = rt_config::Config::default();
    let sim = sim_config(&project);
    let traces: Vec<Trace> = ["walk-tripod", "turn"]
        .iter()
        .map(|n| {
            let p = root.join(format!("tests/traces/{n}.trace"));
            let text = std::fs::read_to_string(&p).expect("trace file");
            trace::parse(&text).expect("trace parses")
        })
        .collect();
    let thesis = PidGains::THESIS;
    let cases = [
        Case {
            name: "thesis (K_P 4, K_I 1e-4, K_D 0.01)",
            gains: thesis,
            kv: 0.0,
            kf: 0.0,
        },
        Case {
            name: "K_I 20 (integral band), no feed-forward",
            gains: PidGains { ki: 20.0, ..thesis },
            kv: 0.0,
            kf: 0.0,
        },
        Case {
            name: "feed-forward K_V 0.73, K_F 0.09",
            gains: thesis,
            kv: 0.73,
            kf: 0.09,
        },
        Case {
            name: "feed-forward + K_I 20",
            gains: PidGains { ki: 20.0, ..thesis },
            kv: 0.73,
            kf: 0.09,
        },
        Case {
            name: "feed-forward + K_P 8, K_I 20",
            gains: PidGains {
                kp: 8.0,
                ki: 20.0,
                ..thesis
            },
            kv: 0.73,
            kf: 0.09,
        },
        Case {
            name: "feed-forward + K_P 16, K_I 20, K_D 0.02",
            gains: PidGains {
                kp: 16.0,
                ki: 20.0,
                kd: 0.02,
            },
            kv: 0.73,
            kf: 0.09,
        },
    ];
    println!("## Walk: read-back position − last target, after start-up\n");
    println!("| case | samples | p50 ° | p90 ° | max ° | peak current A | trips |");
    println!("|---|---|---|---|---|---|---|");
    for case in &cases {
        let mut w = Walk::default();
        for t in &traces {
            walk(t, &sim, case, &mut w);
        }
        w.errors_deg.sort_by(f64::total_cmp);
        println!(
            "| {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {} |",
            case.name,
            w.errors_deg.len(),
            pct(&w.errors_deg, 0.5),
            pct(&w.errors_deg, 0.9),
            w.errors_deg.last().copied().unwrap_or(f64::NAN),
            w.peak_current_a,
            w.trips
        );
    }
    println!("\nGoal: p90 ≤ 1.5°, max ≤ 4°, peak current ≤ 2.5 A.\n");
    println!("## 90° step (135° → 225°), target streamed every 10 ms\n");
    println!("| case | t within 1° (stays) s | t90 s | overshoot ° | peak current A | tripped |");
    println!("|---|---|---|---|---|---|");
    for case in &cases {
        let spec = StepSpec {
            gains: case.gains,
            kv: case.kv,
            kf: case.kf,
            ..StepSpec::default()
        };
        match simulate_step(&spec) {
            Ok(r) => {
                let to = spec.to_deg;
                let within = match r
                    .samples
                    .iter()
                    .rposition(|s| (s.position_deg - to).abs() > 1.0)
                {
                    None => Some(0.0),
                    Some(k) => r.samples.get(k + 1).map(|s| s.t_s),
                };
                let t90 = r
                    .samples
                    .iter()
                    .find(|s| s.position_deg >= spec.from_deg + 0.9 * (to - spec.from_deg))
                    .map(|s| s.t_s);
                let show = |v: Option<f64>| v.map_or("never".to_string(), |v| format!("{v:.3}"));
                println!(
                    "| {} | {} | {} | {:.2} | {:.2} | {} |",
                    case.name,
                    show(within),
                    show(t90),
                    r.overshoot_deg,
                    r.peak_current_a,
                    r.tripped
                );
            }
            Err(e) => println!("| {} | error: {e} | | | | |", case.name),
        }
    }
    println!("\nGoal: within 1° in ≤ 0.3 s, peak current ≤ 2.5 A.");
}
