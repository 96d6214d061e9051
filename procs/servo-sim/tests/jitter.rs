//! The tuned feed-forward and set-point limiter (registers 24–28) under a loaded host's
//! timing, in virtual time: target writes (sync writes, as the bus sends them) at irregular
//! intervals of 6–11 ms, late cycles followed by a catch-up write 1.5 ms later, stalls of
//! 60–120 ms, and repeated writes of the same target. The current is sampled every control
//! step here (stricter than the default measurement ratio of 50).
//!
//! What it shows (the figures are in benches/README.md): with regular writes the walk's peak
//! current is 0.98 A (2.29 A before the limiter stopped chattering at ±a_max near the path);
//! whenever the reference speeds up at the full a_max = 220 rad/s² (the start from rest, a
//! target that jumps after a stall) the current is about 2.3 A, little margin below the
//! 2.5 A limit, which the live process set under load exceeds; a_max = 150 rad/s² keeps
//! every peak near 1.6 A.

use hexapod_servo_sim::plant::{LoadTorque, MotorParams, Potentiometer};
use hexapod_servo_sim::rng::SplitMix64;
use hexapod_servo_sim::unit::{SimServo, UnitSpec};
use servo_fw::protocol::SyncWriter;
use servo_fw::{Baud, FirmwareConfig, PidGains, Register};

const ID: u8 = 1;
const T_CYCLE_US: u64 = 2_140;
const BYTE_US: u64 = 10;

fn feed(servo: &mut SimServo, frame: &[u8], t_us: u64) {
    let start = t_us.saturating_sub(frame.len() as u64 * BYTE_US);
    for (k, &b) in frame.iter().enumerate() {
        servo
            .firmware_mut()
            .on_rx_byte(b, start + (k as u64 + 1) * BYTE_US);
    }
}

fn sync_write(register: Register, data: &[u8]) -> Vec<u8> {
    let mut buf = [0u8; 64];
    let mut w = SyncWriter::new(&mut buf, register as u8).unwrap();
    w.push(ID, data).unwrap();
    let n = w.finish().unwrap();
    buf[..n].to_vec()
}

fn counts(deg: f64) -> u16 {
    servo_fw::registers::rad_to_counts(deg.to_radians())
}

/// The walk's joint angle: a hip swinging ±25° at 1.6 Hz (peak 250°/s), degrees.
fn walk(t_s: f64) -> f64 {
    180.0 + 25.0 * (2.0 * std::f64::consts::PI * 1.6 * t_s).sin()
}

#[derive(Debug, Default)]
struct Outcome {
    tripped: bool,
    start_peak_a: f64,
    peak_a: f64,
    p90_deg: f64,
    max_deg: f64,
}

/// Streams the walk for 10 s with the tuned gains; `jitter` selects the loaded host's timing.
fn run(jitter: bool, seed: u64, accel_limit: f32) -> Outcome {
    let unit = UnitSpec {
        id: ID,
        baud: Baud::B1M,
        motor: MotorParams::rds3225(),
        load: LoadTorque::default(),
        pot: Potentiometer::default(),
        calibration_error_deg: [0.0; 7],
        start_angle_deg: walk(0.0),
        firmware: FirmwareConfig {
            default_measurement_ratio: 1,
            ..FirmwareConfig::default()
        },
        eeprom_file: None,
    };
    let mut servo = SimServo::new(&unit).unwrap();
    let f = |v: f32| v.to_le_bytes().to_vec();
    let gains = PidGains {
        kp: 16.0,
        ki: 20.0,
        kd: 0.02,
    };
    let setup: Vec<Vec<u8>> = vec![
        sync_write(Register::Kp, &f(gains.kp)),
        sync_write(Register::Ki, &f(gains.ki)),
        sync_write(Register::Kd, &f(gains.kd)),
        sync_write(Register::Kv, &f(0.73)),
        sync_write(Register::Kf, &f(0.09)),
        sync_write(Register::Ka, &f(0.018)),
        sync_write(Register::SpeedLimit, &f(7.0)),
        sync_write(Register::AccelLimit, &f(accel_limit)),
        sync_write(Register::MotorEnable, &[1]),
    ];
    // (time, frame, the target it writes in degrees)
    let mut frames: Vec<(u64, Vec<u8>, Option<f64>)> = setup
        .into_iter()
        .enumerate()
        .map(|(k, fr)| (5_000 + 1_000 * k as u64, fr, None))
        .collect();
    let t0 = 20_000u64;
    let end = t0 + 10_000_000;
    let mut rng = SplitMix64::for_servo(seed, 0);
    let mut t = t0;
    while t < end {
        let deg = walk((t - t0) as f64 * 1e-6);
        let target = counts(deg);
        let frame = sync_write(Register::TargetPosition, &target.to_le_bytes());
        frames.push((t, frame.clone(), Some(deg)));
        if jitter {
            // A retry: the same target again 1 ms later.
            if rng.below(8) == 0 {
                frames.push((t + 1_000, frame, Some(deg)));
                t += 1_000;
            }
            let dt = if rng.below(50) == 0 {
                // The host stalls 60-120 ms; the target jumps when it resumes.
                60_000 + rng.below(60_000)
            } else if rng.below(10) == 0 {
                // A late cycle, then the next one catches up 1.5 ms later.
                let late = 18_000 + rng.below(8_000);
                let tl = t + late;
                let deg = walk((tl - t0) as f64 * 1e-6);
                let frame = sync_write(Register::TargetPosition, &counts(deg).to_le_bytes());
                frames.push((tl, frame, Some(deg)));
                late + 1_500
            } else {
                6_000 + rng.below(5_000)
            };
            t += dt;
        } else {
            t += 10_000;
        }
    }
    frames.sort_by_key(|f| f.0);
    let mut next = 0;
    let mut now = 0u64;
    let mut errs = Vec::new();
    let mut last_target = walk(0.0);
    let mut start_peak = 0.0;
    while now <= end {
        while let Some((tf, fr, deg)) = frames.get(next) {
            if *tf > now {
                break;
            }
            servo.integrate_to(*tf);
            feed(&mut servo, fr, *tf);
            if let Some(d) = deg {
                last_target = *d;
            }
            if *tf == t0 {
                servo.reset_peak_current();
            }
            next += 1;
        }
        servo.control_step(now);
        if now == t0 + 500_000 - (t0 + 500_000) % T_CYCLE_US {
            // The walk's peak, after the start from rest (at a_max: about 2.3 A).
            start_peak = servo.peak_current_a();
            servo.reset_peak_current();
        }
        if now > t0 + 500_000 {
            // Against the target last written, as `hexapod status` measures.
            errs.push((servo.plant().angle_deg() - last_target).abs());
        }
        now += T_CYCLE_US;
    }
    errs.sort_by(f64::total_cmp);
    Outcome {
        tripped: servo.firmware().trip().is_some(),
        start_peak_a: start_peak,
        peak_a: servo.peak_current_a(),
        p90_deg: errs[errs.len() * 9 / 10],
        max_deg: errs[errs.len() - 1],
    }
}

#[test]
fn tuned_gains_regular_writes_do_not_trip() {
    let o = run(false, 1, 220.0);
    eprintln!("regular: {o:?}");
    assert!(!o.tripped, "{o:?}");
    assert!(o.start_peak_a <= 2.5 && o.peak_a <= 2.5, "{o:?}");
    // Walking, the limiter no longer chatters at ±a_max near the path (before: 2.29 A).
    assert!(o.peak_a < 1.5, "{o:?}");
    assert!(o.p90_deg < 2.0 && o.max_deg < 3.0, "{o:?}");
}

#[test]
fn tuned_gains_irregular_late_and_repeated_writes_do_not_trip() {
    for seed in 1..=4 {
        let o = run(true, seed, 220.0);
        eprintln!("jitter seed {seed}: {o:?}");
        assert!(!o.tripped, "seed {seed}: {o:?}");
        // After a stall the target jumps and the reference speeds up at a_max again:
        // about 2.3 A at 220 rad/s², little margin below the 2.5 A limit.
        assert!(
            o.start_peak_a <= 2.5 && o.peak_a <= 2.5,
            "seed {seed}: {o:?}"
        );
        // The late writes and the stalls leave the target itself behind the walk, and the
        // servo trails a target that jumps after a stall.
        assert!(o.p90_deg < 12.0 && o.max_deg < 35.0, "seed {seed}: {o:?}");
    }
}

#[test]
fn an_acceleration_limit_of_150_leaves_margin_under_jitter() {
    for seed in 1..=4 {
        let o = run(true, seed, 150.0);
        eprintln!("jitter a_max 150 seed {seed}: {o:?}");
        assert!(!o.tripped, "seed {seed}: {o:?}");
        assert!(o.start_peak_a < 2.0 && o.peak_a < 2.0, "seed {seed}: {o:?}");
        assert!(o.p90_deg < 12.0 && o.max_deg < 35.0, "seed {seed}: {o:?}");
    }
}
