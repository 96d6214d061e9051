//! The tuned feed-forward and set-point limiter (registers 24–28) under a loaded host's
//! timing, in virtual time: target writes (sync writes, as the bus sends them) at irregular
//! intervals of 6–11 ms, late cycles followed by a catch-up write 1.5 ms later, and repeated
//! writes of the same target. The walk must not trip the 2.5 A protection (the current is
//! sampled every control step here, stricter than the default measurement ratio of 50).
//! Before the firmware timed the writes robustly (filtered move duration, a repeated target
//! taken as no new information) and stopped its set-point limiter chattering at ±a_max,
//! the irregular writes tripped it at 2.8–2.9 A.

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
    peak_a: f64,
    p90_deg: f64,
    max_deg: f64,
}

/// Streams the walk for 10 s with the tuned gains; `jitter` selects the loaded host's timing.
fn run(jitter: bool, seed: u64) -> Outcome {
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
        sync_write(Register::AccelLimit, &f(220.0)),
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
            let dt = if rng.below(10) == 0 {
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
        if now > t0 + 500_000 {
            // Against the target last written, as `hexapod status` measures.
            errs.push((servo.plant().angle_deg() - last_target).abs());
        }
        now += T_CYCLE_US;
    }
    errs.sort_by(f64::total_cmp);
    Outcome {
        tripped: servo.firmware().trip().is_some(),
        peak_a: servo.peak_current_a(),
        p90_deg: errs[errs.len() * 9 / 10],
        max_deg: errs[errs.len() - 1],
    }
}

#[test]
fn tuned_gains_regular_writes_do_not_trip() {
    let o = run(false, 1);
    eprintln!("regular: {o:?}");
    assert!(!o.tripped, "{o:?}");
    assert!(o.peak_a <= 2.5, "{o:?}");
    assert!(o.p90_deg < 2.0 && o.max_deg < 3.0, "{o:?}");
}

#[test]
fn tuned_gains_irregular_late_and_repeated_writes_do_not_trip() {
    for seed in 1..=4 {
        let o = run(true, seed);
        eprintln!("jitter seed {seed}: {o:?}");
        assert!(!o.tripped, "seed {seed}: {o:?}");
        assert!(o.peak_a <= 2.5, "seed {seed}: {o:?}");
        // The late writes (18–26 ms) leave the target itself behind the walk.
        assert!(o.p90_deg < 4.0 && o.max_deg < 8.0, "seed {seed}: {o:?}");
    }
}
