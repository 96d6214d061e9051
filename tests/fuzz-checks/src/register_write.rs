//! Arbitrary register writes as complete frames to a servo in response mode 1: a rejected
//! write is answered with error 3 and changes no register; an accepted one reads back. A
//! write can also come as the servo's entry in a sync write (with another servo's entry
//! around it): then it is never answered, and otherwise obeys the same rules.

use servo_fw::protocol::{ErrorCode, Payload, Request, Response, SyncWriter, MAX_FRAME_LEN};
use servo_fw::registers::{Register, RegisterValue};
use servo_fw::{Calibration, FirmwareConfig, MemStorage, Servo};

/// Runs one input; panics on a property violation (what the fuzzer looks for).
pub fn check(data: &[u8]) {
    let config = FirmwareConfig {
        default_response_mode: servo_fw::ResponseMode::Always,
        ..FirmwareConfig::default()
    };
    let Ok(mut servo) = Servo::new(MemStorage::new(), Calibration::nominal(), config) else {
        return;
    };
    let mut t = 10_000u64;
    servo.control_step(t, 2048, Some(0.0), None);
    for chunk in data.chunks(6) {
        let [reg, len, rest @ ..] = chunk else { break };
        let sync = reg & 0x80 != 0;
        let reg = &(reg & 0x7F);
        let n = usize::from(*len % 5).min(rest.len());
        let Some(payload) = Payload::new(&rest[..n]) else {
            continue;
        };
        let decoded = RegisterValue::decode_write(*reg, payload.as_slice());
        let before: Vec<RegisterValue> = Register::ALL.iter().map(|r| servo.register(*r)).collect();
        let mut buf = [0u8; MAX_FRAME_LEN];
        let emitted = if sync {
            // The servo's entry between two others' (a sync write must be of a known,
            // writable register and of its exact size, or it cannot be built at all).
            SyncWriter::new(&mut buf, *reg).and_then(|mut w| {
                let other = servo.id().wrapping_add(1) % 200;
                w.push(other, payload.as_slice())?;
                w.push(servo.id(), payload.as_slice())?;
                w.push(other + 1, payload.as_slice())?;
                w.finish()
            })
        } else {
            Request::write(servo.id(), *reg, payload).emit(&mut buf)
        };
        let Ok(len) = emitted else {
            continue;
        };
        let bt = servo.baud().frame_time_us(1);
        for &b in &buf[..len] {
            t += bt;
            servo.on_rx_byte(b, t);
        }
        let mut answer = None;
        for _ in 0..400 {
            t += 10;
            if let Some(f) = servo.poll_tx(t) {
                answer = Response::parse_bytes(f).ok();
                break;
            }
        }
        let mode_always = servo.register(Register::ResponseMode)
            == RegisterValue::ResponseMode(servo_fw::ResponseMode::Always);
        match decoded {
            Err(_) => {
                let after: Vec<RegisterValue> =
                    Register::ALL.iter().map(|r| servo.register(*r)).collect();
                assert_eq!(before, after);
                if sync {
                    assert!(answer.is_none(), "nobody answers a sync write");
                } else {
                    assert_eq!(answer.map(|r| r.error), Some(ErrorCode::InvalidRequest));
                }
            }
            Ok(v) => {
                // Register 10 reads the measured current, not the limit written; register
                // 22 reads whether calibration points are staged, not the command written.
                if !matches!(v.register(), Register::Current | Register::CalCommit) {
                    assert_eq!(servo.register(v.register()), v);
                }
                if sync {
                    assert!(answer.is_none(), "nobody answers a sync write");
                } else if mode_always {
                    assert!(answer.is_some());
                }
            }
        }
        if !mode_always {
            // Back to mode 1 so that later writes are observable.
            let n = Request::write(servo.id(), 2, Payload::from_u8(1))
                .emit(&mut buf)
                .unwrap_or(0);
            t += 10_000;
            for &b in &buf[..n] {
                t += servo.baud().frame_time_us(1);
                servo.on_rx_byte(b, t);
            }
            for _ in 0..400 {
                t += 10;
                if servo.poll_tx(t).is_some() {
                    break;
                }
            }
        }
        t += 10_000;
        let v = servo.control_step(t, 2048, None, None);
        assert!(v.is_finite());
    }
}
