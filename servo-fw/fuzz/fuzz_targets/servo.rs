//! Drives one servo with an arbitrary mix of bus bytes, control steps and polls: no panic, the
//! output stays finite and within the supply, the counters stay consistent.
#![no_main]

use libfuzzer_sys::fuzz_target;
use servo_fw::protocol::Response;
use servo_fw::{Baud, Calibration, FirmwareConfig, MemStorage, Persistent, Servo};

fuzz_target!(|data: &[u8]| {
    let storage = MemStorage::with(Persistent {
        id: 5,
        baud: Baud::B1M,
    });
    let config = FirmwareConfig {
        motor_enabled_at_power_up: true,
        ..FirmwareConfig::default()
    };
    let Ok(mut servo) = Servo::new(storage, Calibration::nominal(), config) else {
        return;
    };
    let mut t = 0u64;
    let mut it = data.iter().copied();
    while let Some(op) = it.next() {
        match op % 8 {
            // Raw bus bytes (the common case; frames come from the corpus).
            0..=4 => {
                t += 10;
                servo.on_rx_byte(it.next().unwrap_or(op), t);
            }
            5 => {
                let lo = it.next().unwrap_or(0);
                let hi = it.next().unwrap_or(0);
                let adc = u16::from_le_bytes([lo, hi]);
                let flags = it.next().unwrap_or(0);
                let current = (flags & 1 != 0).then(|| f32::from(flags as i8) / 20.0);
                let temp = (flags & 2 != 0).then(|| f32::from(flags));
                t += 2140;
                let v = servo.control_step(t, adc, current, temp);
                assert!(v.is_finite() && v.abs() <= 6.0);
            }
            6 => {
                t += u64::from(it.next().unwrap_or(0)) * 50;
                if let Some(f) = servo.poll_tx(t) {
                    assert!(Response::parse_bytes(f).is_ok());
                }
            }
            _ => {
                // Time going backwards must not break anything either.
                t = t.saturating_sub(u64::from(it.next().unwrap_or(0)));
            }
        }
        assert_eq!(
            servo.counters().frames_seen(),
            servo.receiver_counters().frames
        );
        assert!(servo.set_point_rad(t).is_finite());
    }
});
