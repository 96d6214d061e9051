//! Servo tracking during the walk (issue 12, part 3): how far the servos' read-back positions
//! are from the targets last written to them, the peak motor currents, and a 90° step, with
//! the thesis's gains and with the feed-forward gains and set-point limits of the firmware's
//! registers 24–28 (the built-in `[bus.gains]` among them).
//!
//! In virtual time, deterministic (the machine's load does not enter). The walk is the host
//! side of a recorded replay trace (`tests/traces/walk-tripod.trace` and `turn.trace`: the
//! gait, IK and bus scheduler's frames, which do not depend on the servos' answers), fed to
//! fresh simulated servos (`servo-sim`'s `BusSim`: the real firmware and plant, the replay's
//! configuration) at their recorded times, shifted by 100 ms so that broadcast writes of the
//! case's gains can go first, as a bus writes them at enable time (the recorded trace's own
//! `[bus.gains]` writes, the built-in ones, are left out so that each case keeps its own).
//! Every 1 ms every servo whose
//! motor is on is sampled: present position (register 3, the firmware's calibrated reading)
//! minus the target last written to it, in degrees, from 0.5 s after its motor was switched
//! on ("after start-up": the first move takes each servo from where it stood at power-up to
//! the standing pose, up to the largest start-up move printed, which at the set-point
//! limiter's 7 rad/s takes up to 0.4 s). The peak current is the largest motor current magnitude of any
//! servo at any plant sub-step in the same window. The step is `servo-sim`'s step experiment
//! (`hexapod servo step`): 135° → 225°, target streamed every 10 ms, current sampled every
//! control cycle against the 2.5 A protection.
//!
//! Beside the error against the target, each case reports the error of the servo's own
//! reference (`Servo::reference`: the set point the PID steers to, after the set-point
//! limiter) against the same target: what a servo that followed its reference exactly would
//! show. It is the share of the error that the protocol (the thesis's move over the write
//! interval trails the target by one write period, 5.84 ms with sync writes) and the limits
//! cause, not the motor.
//!
//! The walk comes twice: as recorded (the default gait timing, `gait.lift_time_s` 0.25 s,
//! the longest the tripod's T/2 swing allows), and re-recorded here from the same teleop logs
//! (`walk-tripod.log`, `turn.log`) with the thesis's timing, `gait.lift_time_s` = 0.15 s. The
//! target speeds of both are printed first: the thesis's timing asks up to 628°/s of the femur
//! servos, more than the motor's no-load speed at 6 V (462°/s, `MotorParams::rds3225`).
//!
//! Last, the issue's own measurement: the bus's position reads in the replay pipeline (gait,
//! IK, bus, simulated servos) of both logs, with the built-in configuration (the tuned
//! `[bus.gains]`) and with the thesis's gains written explicitly.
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
use servo_fw::{FeedForward, Limits, PidGains, Register};

const OFFSET_US: u64 = 100_000;
const SAMPLE_US: u64 = 1_000;
const START_UP_US: u64 = 500_000;

/// One set of gains.
struct Case {
    name: &'static str,
    gains: PidGains,
    ff: FeedForward,
    limits: Limits,
}

#[derive(Default)]
struct Walk {
    errors_deg: Vec<f64>,
    reference_deg: Vec<f64>,
    peak_current_a: f64,
    trips: u64,
    /// The largest error: (error °, time µs in the trace, servo ID, reference − target °).
    worst: (f64, u64, usize, f64),
    /// The largest distance from a servo's position to its target when its motor went on, °.
    startup_move_deg: f64,
}

fn walk(trace: &Trace, sim: &SimConfig, case: &Case, out: &mut Walk) {
    let mut bus = BusSim::new(sim).expect("simulator configuration");
    bus.set_host_baud(trace.baud);
    let n = bus.len();
    let setup = [
        (Register::Kp, case.gains.kp),
        (Register::Ki, case.gains.ki),
        (Register::Kd, case.gains.kd),
        (Register::Kv, case.ff.kv),
        (Register::Kf, case.ff.kf),
        (Register::Ka, case.ff.ka),
        (Register::SpeedLimit, case.limits.speed_rad_s),
        (Register::AccelLimit, case.limits.accel_rad_s2),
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
                    (true, None) => {
                        on_since[i] = Some(*next);
                        if let Some(tc) = target[i] {
                            let pos = s.firmware().present_position();
                            let d = (counts_to_rad(pos) - counts_to_rad(tc)).to_degrees().abs();
                            out.startup_move_deg = out.startup_move_deg.max(d);
                        }
                    }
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
                let r = f64::from(s.firmware().reference().position_rad);
                let re = (r - counts_to_rad(tc)).to_degrees().abs();
                out.reference_deg.push(re);
                if e.abs() > out.worst.0 {
                    out.worst = (e.abs(), *next - OFFSET_US, first_id + i, re);
                }
            }
            *next += SAMPLE_US;
        }
    };
    for r in trace
        .records
        .iter()
        .filter(|r| r.dir == Dir::Tx && !is_gain_write(&r.bytes))
    {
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

/// Whether `bytes` is a write of one of the controller settings (`[bus.gains]`: registers
/// 7–9, 24–28), which the bus sends at enable time.
fn is_gain_write(bytes: &[u8]) -> bool {
    const GAINS: [Register; 8] = [
        Register::Kp,
        Register::Ki,
        Register::Kd,
        Register::Kv,
        Register::Kf,
        Register::Ka,
        Register::SpeedLimit,
        Register::AccelLimit,
    ];
    matches!(
        AnyRequest::parse_bytes(bytes),
        Ok(AnyRequest::Single(req))
            if matches!(req.op, Operation::Write(_))
                && GAINS.iter().any(|g| *g as u8 == req.register)
    )
}

fn pct(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// The target speeds of a walk, °/s: every pair of consecutive target writes to a servo.
fn target_speeds(trace: &Trace) -> Vec<f64> {
    let mut last: std::collections::HashMap<u8, (u64, u16)> = Default::default();
    let mut out = Vec::new();
    let mut seen = |id: u8, t: u64, data: &[u8]| {
        if let [a, b] = data {
            let c = u16::from_le_bytes([*a, *b]);
            if let Some((t0, c0)) = last.insert(id, (t, c)) {
                if t > t0 {
                    let d = (counts_to_rad(c) - counts_to_rad(c0)).to_degrees().abs();
                    out.push(d / ((t - t0) as f64 * 1e-6));
                }
            }
        }
    };
    for r in trace.records.iter().filter(|r| r.dir == Dir::Tx) {
        match AnyRequest::parse_bytes(&r.bytes) {
            Ok(AnyRequest::Single(req)) if req.register == Register::TargetPosition as u8 => {
                if let Operation::Write(data) = req.op {
                    seen(req.id, r.t_us, data.as_slice());
                }
            }
            Ok(AnyRequest::SyncWrite(w)) if w.register() == Register::TargetPosition => {
                for id in 0..=servo_fw::registers::ID_MAX {
                    if let Some(data) = w.data_for(id) {
                        seen(id, r.t_us, data);
                    }
                }
            }
            _ => {}
        }
    }
    out.sort_by(f64::total_cmp);
    out
}

/// The thesis's gains as a user writes them over the built-in (tuned) `[bus.gains]`: every
/// setting at the firmware's power-up value (rt-config/src/defaults.toml).
const THESIS_GAINS_TOML: &str = "\
[bus.gains]
kp = 4.0
ki = 0.0001
kd = 0.01
kv = 0.0
kf = 0.0
ka = 0.0
speed_limit_radps = 0.0
accel_limit_radps2 = 0.0
";

/// The errors the bus itself sees in a recorded trace: each position read (a 2-byte
/// response; the sync protocol reads nothing else of that size) minus the target last
/// written to the same servo, °, from 0.5 s after the first motor-enable frame.
fn bus_read_errors(trace: &Trace) -> Vec<f64> {
    let mut target: std::collections::HashMap<u8, u16> = Default::default();
    let mut on_at = None;
    let mut out = Vec::new();
    for r in &trace.records {
        if r.dir == Dir::Tx {
            match AnyRequest::parse_bytes(&r.bytes) {
                Ok(AnyRequest::Single(req)) if req.register == Register::TargetPosition as u8 => {
                    if let Operation::Write(data) = req.op {
                        if let [a, b] = data.as_slice() {
                            target.insert(req.id, u16::from_le_bytes([*a, *b]));
                        }
                    }
                }
                Ok(AnyRequest::Single(req)) if req.register == Register::MotorEnable as u8 => {
                    on_at.get_or_insert(r.t_us);
                }
                Ok(AnyRequest::SyncWrite(w)) if w.register() == Register::TargetPosition => {
                    for id in 0..=servo_fw::registers::ID_MAX {
                        if let Some([a, b]) = w.data_for(id) {
                            target.insert(id, u16::from_le_bytes([*a, *b]));
                        }
                    }
                }
                Ok(AnyRequest::SyncWrite(w)) if w.register() == Register::MotorEnable => {
                    on_at.get_or_insert(r.t_us);
                }
                _ => {}
            }
            continue;
        }
        let Some(t_on) = on_at else { continue };
        if r.t_us < t_on + START_UP_US {
            continue;
        }
        let Ok(f) = servo_fw::protocol::ResponseFrame::new_checked(&r.bytes[..]) else {
            continue;
        };
        if let ([a, b], Some(tc)) = (f.data(), target.get(&f.id())) {
            let pos = u16::from_le_bytes([*a, *b]);
            out.push((counts_to_rad(pos) - counts_to_rad(*tc)).to_degrees().abs());
        }
    }
    out
}

/// The walk's teleop logs re-recorded with `project` (virtual time, the replay pipeline).
fn rerecord(root: &Path, project: &rt_config::Config) -> Vec<Trace> {
    let limits = hexapod_teleop::protocol::Limits::from_config(project);
    ["walk-tripod", "turn"]
        .iter()
        .map(|n| {
            let p = root.join(format!("tests/traces/{n}.log"));
            let text = std::fs::read_to_string(&p).expect("teleop log");
            let log = hexapod_replay::log::parse(&text, &limits).expect("log parses");
            let rec = hexapod_replay::pipeline::record(&log, project, &Default::default())
                .expect("the walk records");
            trace::parse(&rec.trace_text()).expect("trace parses")
        })
        .collect()
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let project = rt_config::Config::default();
    let sim = sim_config(&project);
    let recorded: Vec<Trace> = ["walk-tripod", "turn"]
        .iter()
        .map(|n| {
            let p = root.join(format!("tests/traces/{n}.trace"));
            let text = std::fs::read_to_string(&p).expect("trace file");
            trace::parse(&text).expect("trace parses")
        })
        .collect();
    assert_eq!(
        project.gait.lift_time_s, 0.25,
        "the recorded walk is the default timing"
    );
    let mut thesis_lift = project.clone();
    thesis_lift.gait.lift_time_s = 0.15;
    let walks = [
        ("recorded walk (default, lift_time_s 0.25)", recorded),
        (
            "walk re-recorded with the thesis's lift_time_s 0.15",
            rerecord(&root, &thesis_lift),
        ),
    ];
    println!("## Target speeds asked by the walks (consecutive target writes)\n");
    println!("| walk | writes | p50 °/s | p90 °/s | p99 °/s | max °/s | > 390°/s |");
    println!("|---|---|---|---|---|---|---|");
    for (name, traces) in &walks {
        let mut v: Vec<f64> = traces.iter().flat_map(target_speeds).collect();
        v.sort_by(f64::total_cmp);
        println!(
            "| {name} | {} | {:.0} | {:.0} | {:.0} | {:.0} | {} |",
            v.len(),
            pct(&v, 0.5),
            pct(&v, 0.9),
            pct(&v, 0.99),
            v.last().copied().unwrap_or(f64::NAN),
            v.iter().filter(|&&s| s > 390.0).count()
        );
    }
    println!(
        "\nThe simulated motor's no-load speed at 6 V: {:.0}°/s; with the set-point limiter's \
         85 % drive budget and K_V 0.73, K_F 0.09: {:.0}°/s.\n",
        hexapod_servo_sim::plant::MotorParams::rds3225()
            .no_load_speed_rad_s()
            .to_degrees(),
        f64::from((0.85 * 6.0 - 0.09) / 0.73_f32).to_degrees()
    );
    let thesis = PidGains::THESIS;
    // Feed-forward from the simulated motor (`MotorParams::rds3225`, referred to the output):
    // K_V = K_e + b·R/(η K_e), K_F = τ_c·R/(η K_e), K_A = J·R/(η K_e).
    let ff = FeedForward {
        kv: 0.73,
        kf: 0.09,
        ka: 0.0,
    };
    let ffa = FeedForward { ka: 0.018, ..ff };
    let limited = Limits {
        speed_rad_s: 7.0,
        accel_rad_s2: 180.0,
    };
    // The tuned family: feed-forward with K_A, the set-point limits at 7 rad/s and `accel`
    // rad/s², K_I 20, K_D 0.02, and the case's K_P.
    let tuned = |name: &'static str, kp: f32, accel: f32| Case {
        name,
        gains: PidGains {
            kp,
            ki: 20.0,
            kd: 0.02,
        },
        ff: ffa,
        limits: Limits {
            accel_rad_s2: accel,
            ..limited
        },
    };
    let cases = [
        Case {
            name: "thesis (K_P 4, K_I 1e-4, K_D 0.01)",
            gains: thesis,
            ff: FeedForward::OFF,
            limits: Limits::NONE,
        },
        Case {
            name: "K_V 0.73, K_F 0.09",
            gains: thesis,
            ff,
            limits: Limits::NONE,
        },
        Case {
            name: "K_V, K_F + K_P 16, K_I 20, K_D 0.02 (last session's best)",
            gains: PidGains {
                kp: 16.0,
                ki: 20.0,
                kd: 0.02,
            },
            ff,
            limits: Limits::NONE,
        },
        Case {
            name: "limits 7 rad/s, 180 rad/s² + K_V, K_F, K_A 0.018, K_P 8, K_I 20",
            gains: PidGains {
                kp: 8.0,
                ki: 20.0,
                ..thesis
            },
            ff: ffa,
            limits: limited,
        },
        tuned("limits 7 rad/s, 180 rad/s² + K_V, K_F, K_A 0.018, K_P 16, K_I 20, K_D 0.02", 16.0, 180.0),
        tuned("limits 7 rad/s, 150 rad/s² + K_V, K_F, K_A 0.018, K_P 16, K_I 20, K_D 0.02 (built in until the body, issue 21)", 16.0, 150.0),
        tuned("limits 7 rad/s, 150 rad/s² + K_V, K_F, K_A 0.018, K_P 48, K_I 20, K_D 0.02", 48.0, 150.0),
        tuned("**limits 7 rad/s, 150 rad/s² + K_V, K_F, K_A 0.018, K_P 64, K_I 20, K_D 0.02 (the built-in `[bus.gains]`)**", 64.0, 150.0),
        tuned("limits 7 rad/s, 220 rad/s² + K_V, K_F, K_A 0.018, K_P 16, K_I 20, K_D 0.02", 16.0, 220.0),
    ];
    for (walk_name, traces) in &walks {
        let mut worst = Vec::new();
        println!("## {walk_name}: read-back position − last target, after start-up\n");
        println!(
            "| case | samples | p50 ° | p90 ° | max ° | reference − target p90 ° | max ° | peak current A | trips |"
        );
        println!("|---|---|---|---|---|---|---|---|---|");
        for case in &cases {
            let mut w = Walk::default();
            for t in traces {
                walk(t, &sim, case, &mut w);
            }
            w.errors_deg.sort_by(f64::total_cmp);
            w.reference_deg.sort_by(f64::total_cmp);
            println!(
                "| {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {} |",
                case.name,
                w.errors_deg.len(),
                pct(&w.errors_deg, 0.5),
                pct(&w.errors_deg, 0.9),
                w.errors_deg.last().copied().unwrap_or(f64::NAN),
                pct(&w.reference_deg, 0.9),
                w.reference_deg.last().copied().unwrap_or(f64::NAN),
                w.peak_current_a,
                w.trips
            );
            worst.push(format!(
                "- {}: {:.2}° at {:.3} s of the trace, servo {} (its reference {:.2}° off); \
                 largest start-up move {:.0}°",
                case.name,
                w.worst.0,
                w.worst.1 as f64 * 1e-6,
                w.worst.2,
                w.worst.3,
                w.startup_move_deg
            ));
        }
        println!("\nLargest errors:\n");
        for line in &worst {
            println!("{line}");
        }
        println!();
    }
    println!("## From the bus's own position reads (the issue's measurement)\n");
    println!(
        "The replay pipeline (gait, IK, bus, simulated servos) as recorded: the built-in \
         configuration (the tuned `[bus.gains]`, written by the bus at enable time, \
         `gait.lift_time_s` 0.25), and the thesis's gains written explicitly, at both lift \
         times:\n"
    );
    println!("| configuration | reads | p50 ° | p90 ° | max ° |");
    println!("|---|---|---|---|---|");
    let thesis_gains =
        rt_config::Config::from_toml_str(THESIS_GAINS_TOML, "servo_tracking (thesis gains)")
            .expect("the thesis gains are a valid configuration");
    let mut thesis_all = thesis_gains.clone();
    thesis_all.gait.lift_time_s = 0.15;
    let defaults = rerecord(&root, &project);
    let default_thesis_lift = rerecord(&root, &thesis_lift);
    let thesis_walk = rerecord(&root, &thesis_gains);
    let thesis_all_walk = rerecord(&root, &thesis_all);
    for (name, traces) in [
        (
            "**default (tuned `[bus.gains]`, lift_time_s 0.25)**",
            &defaults,
        ),
        ("default gains, lift_time_s 0.15", &default_thesis_lift),
        ("thesis gains, lift_time_s 0.25", &thesis_walk),
        (
            "thesis gains, lift_time_s 0.15 (the thesis's configuration)",
            &thesis_all_walk,
        ),
    ] {
        let mut e: Vec<f64> = traces.iter().flat_map(bus_read_errors).collect();
        e.sort_by(f64::total_cmp);
        println!(
            "| {name} | {} | {:.2} | {:.2} | {:.2} |",
            e.len(),
            pct(&e, 0.5),
            pct(&e, 0.9),
            e.last().copied().unwrap_or(f64::NAN)
        );
    }
    println!();
    println!("Goal: p90 ≤ 1.5°, max ≤ 4°, peak current ≤ 2.5 A.\n");
    println!("## 90° step (135° → 225°), target streamed every 10 ms\n");
    println!("| case | t within 1° (stays) s | t90 s | overshoot ° | peak current A | tripped |");
    println!("|---|---|---|---|---|---|");
    for case in &cases {
        let spec = StepSpec {
            gains: case.gains,
            kv: case.ff.kv,
            kf: case.ff.kf,
            ka: case.ff.ka,
            speed_limit_rad_s: case.limits.speed_rad_s,
            accel_limit_rad_s2: case.limits.accel_rad_s2,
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
