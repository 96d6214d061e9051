//! Drives one servo with an arbitrary mix of bus bytes, whole frames (single, sync write,
//! sync read, listing it or not), control steps and polls: no panic, the output stays finite
//! and within the supply, the counters stay consistent, and a sync read that lists the servo
//! is answered in its slot (when it reaches a receiver that holds no bytes of an earlier
//! candidate: `fuzz/regressions/servo/sync-read-slot` is an input whose raw bytes and the
//! first three bytes of a sync read make another valid sync read, which the servo rightly
//! answers 11 bytes early).

use servo_fw::protocol::{
    sync_response_offset_us, sync_slot_us, ProtocolVersion, Response, SyncRead, SyncWriter,
    MAX_FRAME_LEN,
};
use servo_fw::registers::{Register, RegisterValue, RESPONSE_DELAY_UNIT_US};
use servo_fw::{Baud, Calibration, FirmwareConfig, MemStorage, Persistent, Servo};

const ID: u8 = 5;

/// Runs one input; panics on a property violation (what the fuzzer looks for).
pub fn check(data: &[u8]) {
    let Some((&flags, data)) = data.split_first() else {
        return;
    };
    let storage = MemStorage::with(Persistent {
        id: ID,
        baud: Baud::B1M,
    });
    let config = FirmwareConfig {
        motor_enabled_at_power_up: true,
        protocol: if flags & 1 == 0 {
            ProtocolVersion::Sync
        } else {
            ProtocolVersion::Thesis
        },
        ..FirmwareConfig::default()
    };
    let Ok(mut servo) = Servo::new(storage, Calibration::nominal(), config) else {
        return;
    };
    let mut t = 0u64;
    let mut it = data.iter().copied();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let send = |servo: &mut Servo<MemStorage>, t: &mut u64, bytes: &[u8]| {
        for &b in bytes {
            *t += servo.baud().frame_time_us(1);
            servo.on_rx_byte(b, *t);
        }
    };
    while let Some(op) = it.next() {
        match op % 10 {
            // Raw bus bytes.
            0..=3 => {
                t += 10;
                servo.on_rx_byte(it.next().unwrap_or(op), t);
            }
            // A sync write of some register, the servo listed at some place or not.
            4 => {
                let reg = it.next().unwrap_or(4) % Register::ALL.len() as u8;
                let count = it.next().unwrap_or(1) % 40;
                let Ok(mut w) = SyncWriter::new(&mut buf, reg) else {
                    continue;
                };
                let size = usize::from(Register::from_u8(reg).map_or(1, Register::size));
                for _ in 0..count {
                    let id = it.next().unwrap_or(ID) % 40;
                    let d: Vec<u8> = (0..size).map(|_| it.next().unwrap_or(0)).collect();
                    let _ = w.push(id, &d);
                }
                if let Ok(n) = w.finish() {
                    let frame = buf[..n].to_vec();
                    send(&mut servo, &mut t, &frame);
                }
            }
            // A sync read; if it lists the servo and the servo takes it, the response is due
            // in its slot.
            5 => {
                let reg = it.next().unwrap_or(3) % Register::ALL.len() as u8;
                let count = usize::from(it.next().unwrap_or(1) % 40);
                let mut ids: Vec<u8> = (0..count).map(|_| it.next().unwrap_or(ID) % 40).collect();
                let mut seen = [false; 256];
                ids.retain(|&id| !std::mem::replace(&mut seen[usize::from(id)], true));
                let Ok(r) = SyncRead::new(reg, &ids) else {
                    continue;
                };
                let Ok(n) = r.emit(&mut buf) else {
                    continue;
                };
                let frame = buf[..n].to_vec();
                let before = servo.counters().sync_reads;
                // Bytes the receiver still holds can make a frame of their own with the first
                // bytes of this one (a valid frame the input crafted, CRC and all): that frame
                // is answered, not this one. The slot is checked only from a clean start.
                let c = servo.receiver_counters();
                let clean = c.bytes == c.frame_bytes + c.dropped();
                send(&mut servo, &mut t, &frame);
                if clean && servo.counters().sync_reads > before {
                    let turn = r.slot_of(servo.id()).expect("listed");
                    let delay = match servo.register(Register::ResponseDelay) {
                        RegisterValue::ResponseDelay(d) => {
                            u64::from(d) * u64::from(RESPONSE_DELAY_UNIT_US)
                        }
                        _ => 0,
                    };
                    let slot = sync_slot_us(r.register().size(), servo.baud().bits_per_second());
                    assert_eq!(
                        servo.response_due_us(),
                        Some(t + sync_response_offset_us(turn, delay, slot))
                    );
                }
            }
            6 => {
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
            7 | 8 => {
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
        if config.protocol == ProtocolVersion::Thesis {
            let c = servo.counters();
            assert_eq!(c.sync_writes + c.sync_reads + c.sync_unlisted, 0);
        }
    }
}
