//! Behaviour of the whole firmware: the bus rules, the register file, control and protection,
//! driven through the public sans-IO interface exactly as the simulator drives it.

use proptest::prelude::*;
use servo_fw::protocol::{
    sync_slot_us, Payload, ProtocolVersion, Request, Response, SyncRead, SyncWriter, BROADCAST_ID,
    MAX_FRAME_LEN,
};
use servo_fw::registers::{counts_to_rad, Register, RegisterValue, TARGET_MIN};
use servo_fw::{
    Baud, Calibration, ErrorCode, FirmwareConfig, MemStorage, Persistent, ProfileKind,
    ResponseMode, Servo, Storage, Trip,
};

const ID: u8 = 5;
const T_CYCLE_US: u64 = 2140;

struct Rig {
    servo: Servo<MemStorage>,
    /// Bus time, µs.
    t: u64,
}

impl Rig {
    fn new() -> Self {
        Self::with(
            FirmwareConfig::default(),
            MemStorage::with(Persistent {
                id: ID,
                baud: Baud::B1M,
            }),
        )
    }

    fn with(config: FirmwareConfig, storage: MemStorage) -> Self {
        let servo = Servo::new(storage, Calibration::nominal(), config).unwrap();
        let mut rig = Self { servo, t: 1_000 };
        rig.step(2048);
        rig
    }

    fn byte_us(&self) -> u64 {
        self.servo.baud().frame_time_us(1)
    }

    /// Sends raw bytes at the servo's baud rate; returns the time of the last byte.
    fn send_raw(&mut self, bytes: &[u8]) -> u64 {
        let bt = self.byte_us();
        for &b in bytes {
            self.t += bt;
            self.servo.on_rx_byte(b, self.t);
        }
        self.t
    }

    fn send(&mut self, req: Request) -> u64 {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = req.emit(&mut buf).unwrap();
        self.send_raw(&buf[..n])
    }

    /// Waits `us` and returns a response sent meanwhile (polling every 10 µs).
    fn response_within(&mut self, us: u64) -> Option<(u64, Response)> {
        let end = self.t + us;
        while self.t <= end {
            if let Some(f) = self.servo.poll_tx(self.t) {
                return Some((self.t, Response::parse_bytes(f).unwrap()));
            }
            self.t += 10;
        }
        None
    }

    fn wait(&mut self, us: u64) {
        assert!(self.response_within(us).is_none(), "unexpected response");
    }

    fn step(&mut self, adc: u16) -> f32 {
        let current = self.servo.current_sample_due().then_some(0.0);
        self.servo.control_step(self.t, adc, current, None)
    }

    fn snapshot(&self) -> std::vec::Vec<RegisterValue> {
        Register::ALL
            .iter()
            .map(|r| self.servo.register(*r))
            .collect()
    }
}

fn read(reg: Register) -> Request {
    Request::read(ID, reg as u8, reg.size())
}

fn write(reg: Register, value: RegisterValue) -> Request {
    Request::write(ID, reg as u8, value.encode())
}

fn target(counts: u16) -> Request {
    write(
        Register::TargetPosition,
        RegisterValue::TargetPosition(counts),
    )
}

/// A sync write of `register` with one entry per `(id, value)`.
fn sync_write(register: Register, entries: &[(u8, RegisterValue)]) -> std::vec::Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut w = SyncWriter::new(&mut buf, register as u8).unwrap();
    for (id, v) in entries {
        w.push(*id, v.encode().as_slice()).unwrap();
    }
    let n = w.finish().unwrap();
    buf[..n].to_vec()
}

fn sync_targets(entries: &[(u8, u16)]) -> std::vec::Vec<u8> {
    let values: std::vec::Vec<(u8, RegisterValue)> = entries
        .iter()
        .map(|&(id, c)| (id, RegisterValue::TargetPosition(c)))
        .collect();
    sync_write(Register::TargetPosition, &values)
}

fn sync_read(register: Register, ids: &[u8]) -> std::vec::Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = SyncRead::new(register as u8, ids)
        .unwrap()
        .emit(&mut buf)
        .unwrap();
    buf[..n].to_vec()
}

/// A raw sync frame (access, length byte, register, body) with a correct CRC, to break a
/// rule of the extension without breaking the CRC.
fn raw_sync(access: u8, length: u8, register: u8, body: &[u8]) -> std::vec::Vec<u8> {
    let mut f = vec![
        0xF8,
        0xF0,
        0x08,
        0x00,
        BROADCAST_ID,
        access,
        length,
        register,
    ];
    f.extend_from_slice(body);
    let crc = servo_fw::protocol::crc16(&f);
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

#[test]
fn read_is_answered_after_the_response_delay() {
    let mut rig = Rig::new();
    let end = rig.send(read(Register::PresentPosition));
    assert!(rig.servo.response_pending());
    let (at, r) = rig.response_within(1_000).unwrap();
    assert_eq!(at - end, 200, "default delay 20 x 10 µs");
    assert_eq!((r.id, r.error), (ID, ErrorCode::None));
    let pos = rig.servo.present_position();
    assert_eq!(r.data.as_slice(), &pos.to_le_bytes());
    assert!(rig.response_within(10_000).is_none(), "handed out once");
    // Nominal calibration: ADC 2047.5 is 180°.
    assert!((i32::from(pos) - 24248).abs() <= 7, "{pos}");

    // Response delay register: 0 answers at once, 255 after 2.55 ms.
    rig.t += 3_000;
    rig.send(write(
        Register::ResponseDelay,
        RegisterValue::ResponseDelay(255),
    ));
    rig.t += 3_000;
    let end = rig.send(read(Register::Kp));
    let (at, r) = rig.response_within(5_000).unwrap();
    assert_eq!(at - end, 2_550);
    assert_eq!(r.data.as_slice(), &4.0f32.to_le_bytes());
}

#[test]
fn busy_after_target_write_and_after_other_frames() {
    let mut rig = Rig::new();
    let end = rig.send(target(20_000));
    assert_eq!(rig.servo.busy_until_us(), end + 5_000);
    // A frame completing 4.9 ms later is lost ...
    rig.t = end + 4_900 - 120;
    rig.send(target(21_000));
    assert_eq!(rig.servo.counters().lost_busy, 1);
    assert_eq!(
        rig.servo.register(Register::TargetPosition),
        RegisterValue::TargetPosition(20_000)
    );
    // ... one completing after 5 ms is taken.
    rig.t = end + 5_000;
    let end2 = rig.send(target(21_000));
    assert_eq!(
        rig.servo.register(Register::TargetPosition),
        RegisterValue::TargetPosition(21_000)
    );
    // Any other frame: 2 ms.
    rig.t = end2 + 5_000;
    let end3 = rig.send(write(
        Register::Profile,
        RegisterValue::Profile(ProfileKind::Cubic),
    ));
    assert_eq!(rig.servo.busy_until_us(), end3 + 2_000);
    rig.t = end3 + 1_900 - 100;
    let before = rig.servo.counters().lost_busy;
    rig.send(read(Register::Profile));
    assert_eq!(rig.servo.counters().lost_busy, before + 1);
    assert!(
        rig.response_within(1_000).is_none(),
        "a lost read is not answered"
    );
    // Frames for other servos never make it busy, nor do they count as lost.
    rig.t += 5_000;
    rig.send(Request::read(ID + 1, 3, 2));
    rig.send(Request::write(ID + 1, 4, Payload::from_u16(9000)));
    rig.send(read(Register::Profile));
    let (_, r) = rig.response_within(1_000).unwrap();
    assert_eq!(r.data.as_slice(), &[2]);
    let c = rig.servo.counters();
    assert_eq!(c.frames_for_others, 2);
    assert_eq!(c.frames_seen(), rig.servo.receiver_counters().frames);
}

#[test]
fn response_mode_and_broadcast() {
    let mut rig = Rig::new();
    // Mode 0: writes are silent.
    rig.send(write(Register::Kd, RegisterValue::Kd(0.02)));
    rig.wait(3_000);
    // Writing 1 to register 2 is acknowledged (the new mode decides).
    rig.send(write(
        Register::ResponseMode,
        RegisterValue::ResponseMode(ResponseMode::Always),
    ));
    let (_, r) = rig.response_within(3_000).unwrap();
    assert_eq!((r.error, r.data.len()), (ErrorCode::None, 0));
    rig.t += 2_000;
    rig.send(target(30_000));
    assert!(rig.response_within(3_000).is_some());
    rig.t += 5_000;
    // Broadcast write: applied, never answered, makes the servo busy.
    let end = rig.send(Request::write(
        BROADCAST_ID,
        Register::Profile as u8,
        Payload::from_u8(1),
    ));
    rig.wait(3_000);
    assert_eq!(
        rig.servo.register(Register::Profile),
        RegisterValue::Profile(ProfileKind::Quadratic)
    );
    assert_eq!(rig.servo.busy_until_us(), end + 2_000);
    // Broadcast read: ignored, not busy.
    rig.t += 3_000;
    let end = rig.send(Request::read(BROADCAST_ID, Register::Profile as u8, 1));
    rig.wait(3_000);
    assert!(rig.servo.busy_until_us() < end);
    // Writing 0 to register 2 is not acknowledged.
    rig.send(write(
        Register::ResponseMode,
        RegisterValue::ResponseMode(ResponseMode::ReadsOnly),
    ));
    rig.wait(3_000);
    let c = rig.servo.counters();
    assert_eq!((c.broadcasts, c.broadcast_reads_ignored), (1, 1));
}

#[test]
fn invalid_requests_get_error_3_and_change_nothing() {
    let mut rig = Rig::new();
    rig.send(write(
        Register::ResponseMode,
        RegisterValue::ResponseMode(ResponseMode::Always),
    ));
    assert!(rig.response_within(3_000).is_some());
    rig.t += 3_000;
    let before = rig.snapshot();
    let bad = [
        Request::write(ID, 14, Payload::from_u8(0)), // unknown register
        Request::write(ID, 13, Payload::from_u8(1)), // read-only (protocol version)
        Request::write(ID, 3, Payload::from_u16(100)), // read-only
        Request::write(ID, 4, Payload::from_u8(100)), // wrong length
        Request::write(ID, 4, Payload::from_u16(TARGET_MIN - 1)), // out of range
        Request::write(ID, 7, Payload::from_f32(f32::NAN)), // not finite
        Request::write(ID, 10, Payload::from_f32(-1.0)), // limit <= 0
        Request::write(ID, 12, Payload::from_u8(0)), // ratio 0
        Request::write(ID, 0, Payload::from_u8(0xFF)), // reserved ID
        Request::read(ID, 4, 1),                     // wrong read length
        Request::read(ID, 200, 1),                   // unknown register
    ];
    for (i, req) in bad.iter().enumerate() {
        rig.send(*req);
        let (_, r) = rig
            .response_within(3_000)
            .unwrap_or_else(|| panic!("no answer to {i}"));
        assert_eq!(
            (r.error, r.data.len()),
            (ErrorCode::InvalidRequest, 0),
            "request {i}"
        );
        rig.t += 5_000;
    }
    assert_eq!(rig.snapshot(), before);
    assert_eq!(rig.servo.counters().rejected, bad.len() as u64);
    // In mode 0 a rejected write is silent but still counted.
    rig.send(write(
        Register::ResponseMode,
        RegisterValue::ResponseMode(ResponseMode::ReadsOnly),
    ));
    rig.t += 3_000;
    rig.send(Request::write(ID, 6, Payload::from_u8(9)));
    rig.wait(3_000);
    assert_eq!(rig.servo.counters().rejected, bad.len() as u64 + 1);
}

#[test]
fn crc_error_policy() {
    let mut rig = Rig::new();
    let target_before = rig.servo.register(Register::TargetPosition);
    let mut buf = [0u8; MAX_FRAME_LEN];
    let corrupt = |req: Request, buf: &mut [u8; MAX_FRAME_LEN]| {
        let n = req.emit(buf).unwrap();
        buf[n - 1] ^= 0x40;
        n
    };
    // A corrupted read for us: error 1, no data.
    let n = corrupt(read(Register::PresentPosition), &mut buf);
    rig.send_raw(&buf[..n]);
    let (_, r) = rig.response_within(3_000).unwrap();
    assert_eq!((r.id, r.error, r.data.len()), (ID, ErrorCode::Crc, 0));
    rig.t += 3_000;
    // A corrupted write in mode 0: the host is not listening, silence.
    let n = corrupt(target(20_000), &mut buf);
    rig.send_raw(&buf[..n]);
    rig.wait(6_000);
    // Corrupted read for another servo, or broadcast: silence.
    let n = corrupt(Request::read(ID + 1, 3, 2), &mut buf);
    rig.send_raw(&buf[..n]);
    rig.wait(3_000);
    let n = corrupt(Request::read(BROADCAST_ID, 3, 2), &mut buf);
    rig.send_raw(&buf[..n]);
    rig.wait(3_000);
    let c = rig.servo.counters();
    assert_eq!((c.crc_errors_for_me, c.crc_error_replies), (2, 1));
    assert_eq!(rig.servo.receiver_counters().crc_errors, 4);
    assert_eq!(rig.servo.register(Register::TargetPosition), target_before);
}

#[test]
fn baud_change_after_the_response_and_persisted() {
    let mut rig = Rig::new();
    rig.send(write(
        Register::ResponseMode,
        RegisterValue::ResponseMode(ResponseMode::Always),
    ));
    rig.response_within(3_000).unwrap();
    rig.t += 3_000;
    rig.send(write(
        Register::BaudRate,
        RegisterValue::BaudRate(Baud::B115200),
    ));
    assert_eq!(
        rig.servo.baud(),
        Baud::B1M,
        "unchanged until the response is out"
    );
    let (at, r) = rig.response_within(3_000).unwrap();
    assert_eq!(r.error, ErrorCode::None);
    // The 9-byte acknowledgement takes 90 µs at 1 Mbaud; the rate switches after it.
    rig.servo.poll_tx(at + 89);
    assert_eq!(rig.servo.baud(), Baud::B1M);
    rig.servo.poll_tx(at + 90);
    assert_eq!(rig.servo.baud(), Baud::B115200);
    assert_eq!(rig.servo.storage().load().unwrap().baud, Baud::B115200);
    // Without a response (mode 0) the change is immediate.
    rig.t = at + 3_000;
    rig.send(write(
        Register::ResponseMode,
        RegisterValue::ResponseMode(ResponseMode::ReadsOnly),
    ));
    rig.t += 3_000;
    rig.send(write(
        Register::BaudRate,
        RegisterValue::BaudRate(Baud::B9600),
    ));
    assert_eq!(rig.servo.baud(), Baud::B9600);
    // A new power-up reads ID and baud from the storage, the rest from the defaults.
    let storage = rig.servo.storage().clone();
    let again = Servo::new(storage, Calibration::nominal(), FirmwareConfig::default()).unwrap();
    assert_eq!((again.id(), again.baud()), (ID, Baud::B9600));
    assert_eq!(
        again.register(Register::ResponseMode),
        RegisterValue::ResponseMode(ResponseMode::ReadsOnly)
    );
}

#[test]
fn id_change() {
    let mut rig = Rig::new();
    rig.send(write(
        Register::ResponseMode,
        RegisterValue::ResponseMode(ResponseMode::Always),
    ));
    rig.response_within(3_000).unwrap();
    rig.t += 3_000;
    rig.send(write(Register::Id, RegisterValue::Id(9)));
    let (_, r) = rig.response_within(3_000).unwrap();
    assert_eq!(r.id, ID, "answered with the ID it was addressed to");
    assert_eq!(rig.servo.id(), 9);
    rig.t += 3_000;
    rig.send(read(Register::Id));
    rig.wait(3_000);
    rig.send(Request::read(9, Register::Id as u8, 1));
    let (_, r) = rig.response_within(3_000).unwrap();
    assert_eq!((r.id, r.data.as_slice()), (9, &[9][..]));
    // A failing EEPROM keeps the new value in RAM and counts the failure.
    rig.servo.storage_mut().set_fail_writes(true);
    rig.t += 3_000;
    rig.send(Request::write(9, Register::Id as u8, Payload::from_u8(11)));
    rig.response_within(3_000).unwrap();
    assert_eq!(rig.servo.id(), 11);
    assert_eq!(rig.servo.counters().storage_errors, 1);
    assert_eq!(rig.servo.storage().load().unwrap().id, 9);
}

#[test]
fn factory_settings_on_empty_or_corrupt_storage() {
    let s = Servo::new(
        MemStorage::new(),
        Calibration::nominal(),
        FirmwareConfig::default(),
    )
    .unwrap();
    assert_eq!(
        (s.id(), s.baud(), s.counters().storage_errors),
        (1, Baud::B9600, 0)
    );
    let s = Servo::new(
        MemStorage::with_raw([0xFF; 4]),
        Calibration::nominal(),
        FirmwareConfig::default(),
    )
    .unwrap();
    assert_eq!(
        (s.id(), s.baud(), s.counters().storage_errors),
        (1, Baud::B9600, 1)
    );
    let bad = FirmwareConfig {
        supply_v: f32::NAN,
        ..FirmwareConfig::default()
    };
    assert!(Servo::new(MemStorage::new(), Calibration::nominal(), bad).is_err());
    let bad = FirmwareConfig {
        move_time_max_us: 1,
        ..FirmwareConfig::default()
    };
    assert!(Servo::new(MemStorage::new(), Calibration::nominal(), bad).is_err());
}

#[test]
fn own_echo_is_skipped_with_or_without_loopback() {
    for baud in [Baud::B1M, Baud::B9600] {
        for loopback in [true, false] {
            let storage = MemStorage::with(Persistent { id: ID, baud });
            let mut rig = Rig::with(FirmwareConfig::default(), storage);
            rig.send(read(Register::Profile));
            let frame = loop {
                if let Some(f) = rig.servo.poll_tx(rig.t) {
                    break f.to_vec();
                }
                rig.t += 10;
            };
            let rx_before = rig.servo.receiver_counters().bytes;
            if loopback {
                rig.send_raw(&frame);
                assert_eq!(rig.servo.counters().echo_bytes, frame.len() as u64);
                assert_eq!(rig.servo.receiver_counters().bytes, rx_before);
            }
            // The host's next frame after the minimum 180 µs gap is processed normally.
            rig.t += 2_000 + 180;
            rig.send(read(Register::Profile));
            let (_, r) = rig.response_within(5_000).expect("second read answered");
            assert_eq!(r.data.as_slice(), &[0]);
            assert_eq!(rig.servo.counters().echo_mismatches, 0);
        }
    }
}

#[test]
fn late_echo_is_not_answered() {
    // The shell sent the response 1 ms later than it polled it: the echo misses its slots
    // and reaches the receiver, where it may look like a read for us.
    for reg in [Register::Profile, Register::PresentPosition, Register::Kp] {
        let mut rig = Rig::new();
        rig.send(read(reg));
        let frame = loop {
            if let Some(f) = rig.servo.poll_tx(rig.t) {
                break f.to_vec();
            }
            rig.t += 10;
        };
        rig.t += 1_000;
        rig.send_raw(&frame);
        rig.t += 2_000;
        rig.send(read(Register::Profile)); // the host's next frame completes the candidate
        let (_, r) = rig
            .response_within(3_000)
            .expect("the real read is answered");
        assert_eq!(r.error, ErrorCode::None);
        rig.wait(5_000);
        let c = rig.servo.counters();
        assert_eq!(c.crc_error_replies, 0, "{reg:?}");
        // A 4-byte response has LEN 6, impossible for a request: plain garbage. The shorter
        // ones look like requests to us and must be recognised.
        if reg != Register::Kp {
            assert!(c.own_echo_frames + c.own_echo_crc >= 1, "{reg:?}");
        }
        assert_eq!(c.frames_seen(), rig.servo.receiver_counters().frames);
    }
}

#[test]
fn collision_on_echo_is_counted() {
    let mut rig = Rig::new();
    rig.send(read(Register::Profile));
    let (_, _) = rig.response_within(1_000).unwrap();
    let t = rig.t;
    rig.servo.on_rx_byte(0xF8, t + 10);
    rig.servo.on_rx_byte(0x00, t + 20); // the second echo byte should be F0
    assert_eq!(rig.servo.counters().echo_mismatches, 1);
}

/// A DC-motor-and-gearbox stand-in: speed follows K_m·V with time constant τ.
struct Plant {
    theta: f64,
    omega: f64,
}

impl Plant {
    fn step(&mut self, volts: f32, dt: f64) {
        let (k_m, tau) = (8.0 / 6.0, 0.02);
        let sub = 20;
        for _ in 0..sub {
            let h = dt / f64::from(sub);
            self.omega += h * (k_m * f64::from(volts) - self.omega) / tau;
            self.theta += h * self.omega;
        }
    }

    fn adc(&self, cal: &Calibration) -> u16 {
        cal.angle_to_adc(self.theta).round().clamp(0.0, 4095.0) as u16
    }
}

#[test]
fn closed_loop_reaches_target_and_holds() {
    let mut rig = Rig::new();
    let cal = Calibration::nominal();
    let mut plant = Plant {
        theta: core::f64::consts::PI,
        omega: 0.0,
    };
    assert_eq!(rig.step(plant.adc(&cal)), 0.0, "motor off at power-up");
    rig.send(write(
        Register::Profile,
        RegisterValue::Profile(ProfileKind::Cubic),
    ));
    rig.t += 2_500;
    rig.send(write(
        Register::MotorEnable,
        RegisterValue::MotorEnable(true),
    ));
    rig.t += 2_500;
    // On enable with no target, the servo holds where it stands.
    let v = rig.step(plant.adc(&cal));
    assert!(v.abs() < 0.05, "{v}");
    let hold = rig.servo.register(Register::TargetPosition);
    assert_eq!(
        hold,
        RegisterValue::TargetPosition(rig.servo.present_position())
    );
    // A 90° move (180° -> 270°).
    let goal = 36_372;
    rig.send(target(goal));
    let dt = T_CYCLE_US as f64 * 1e-6;
    let mut peak = 0.0f32;
    for _ in 0..1400 {
        rig.t += T_CYCLE_US;
        let v = rig.step(plant.adc(&cal));
        assert!(v.is_finite() && v.abs() <= 6.0);
        peak = peak.max(v.abs());
        plant.step(v, dt);
    }
    let err_deg = (plant.theta - counts_to_rad(goal)).to_degrees();
    assert!(err_deg.abs() < 1.0, "error {err_deg}°");
    assert!(peak > 1.0, "the motor was driven ({peak} V)");
    assert!((i32::from(rig.servo.present_position()) - i32::from(goal)).abs() < 140);
    // Switching off: 0 V.
    rig.send(write(
        Register::MotorEnable,
        RegisterValue::MotorEnable(false),
    ));
    assert_eq!(rig.step(plant.adc(&cal)), 0.0);
}

#[test]
fn move_duration_follows_the_write_interval() {
    let mut rig = Rig::new();
    rig.send(write(
        Register::MotorEnable,
        RegisterValue::MotorEnable(true),
    ));
    rig.t += 2_500;
    rig.step(2048);
    rig.send(target(25_000));
    assert_eq!(
        rig.servo.current_move().duration_s(),
        0.2,
        "first write: move_time_max"
    );
    let t1 = rig.t;
    for _ in 0..4 {
        rig.t += T_CYCLE_US;
        rig.step(2048);
    }
    rig.t = t1 + 10_000 - 120;
    let sp_before = rig.servo.set_point_rad(rig.t + 120);
    rig.send(target(26_000));
    let m = rig.servo.current_move();
    assert!((m.duration_s() - 0.010).abs() < 1e-6, "{}", m.duration_s());
    assert_eq!(m.start(), sp_before, "the set point does not jump");
    // A long pause clamps to the maximum.
    rig.t += 5_000_000;
    rig.send(target(27_000));
    assert_eq!(rig.servo.current_move().duration_s(), 0.2);
}

#[test]
fn current_sampling_and_protection() {
    let mut rig = Rig::new();
    rig.send(write(
        Register::MotorEnable,
        RegisterValue::MotorEnable(true),
    ));
    rig.t += 2_500;
    // One current sample every 50 steps.
    let mut due = 0;
    for _ in 0..500 {
        rig.t += T_CYCLE_US;
        let sample = rig.servo.current_sample_due().then_some(0.4);
        due += usize::from(sample.is_some());
        rig.servo.control_step(rig.t, 2048, sample, Some(30.0));
    }
    assert_eq!(due, 10);
    assert_eq!(rig.servo.counters().missed_current_samples, 0);
    assert_eq!(
        rig.servo.register(Register::Current),
        RegisterValue::Current(0.4)
    );
    // Over-current trips, latches error 2, turns the motor off.
    rig.t += T_CYCLE_US;
    rig.servo.control_step(rig.t, 2048, Some(-2.6), None);
    assert_eq!(rig.servo.trip(), Some(Trip::OverCurrent));
    assert_eq!(
        rig.servo.control_step(rig.t + T_CYCLE_US, 1000, None, None),
        0.0
    );
    rig.send(read(Register::Current));
    let (_, r) = rig.response_within(1_000).unwrap();
    assert_eq!(r.error, ErrorCode::Protection);
    assert_eq!(
        r.data.as_slice(),
        &(-2.6f32).to_le_bytes(),
        "reads still carry data"
    );
    assert_eq!(
        rig.servo.register(Register::MotorEnable),
        RegisterValue::MotorEnable(false)
    );
    // Writing motor enable 1 clears the latch.
    rig.t += 3_000;
    rig.send(write(
        Register::MotorEnable,
        RegisterValue::MotorEnable(true),
    ));
    assert_eq!(rig.servo.error(), ErrorCode::None);
    // Over-temperature trips as well; a lower limit written through register 10.
    rig.t += 3_000;
    rig.servo.control_step(rig.t, 2048, None, Some(71.0));
    assert_eq!(rig.servo.trip(), Some(Trip::OverTemperature));
    rig.t += 3_000;
    rig.send(write(
        Register::MotorEnable,
        RegisterValue::MotorEnable(true),
    ));
    rig.t += 3_000;
    rig.send(write(Register::Current, RegisterValue::Current(1.0)));
    rig.servo.control_step(rig.t, 2048, Some(1.1), None);
    assert_eq!(rig.servo.trip(), Some(Trip::OverCurrent));
    assert_eq!(rig.servo.counters().protection_trips, 3);
    // Non-finite samples are ignored and counted.
    rig.servo
        .control_step(rig.t, 2048, Some(f32::NAN), Some(f32::INFINITY));
    assert_eq!(rig.servo.counters().bad_samples, 2);
}

// ---------------------------------------------------------------------------------------
// Property tests: random input never panics, never yields NaN, keeps counters consistent,
// and rejected input changes nothing.
// ---------------------------------------------------------------------------------------

#[derive(Debug, Clone)]
enum Event {
    Bytes(std::vec::Vec<u8>),
    Frame(Request),
    /// Any sync frame (valid or breaking a rule, possibly listing this servo), as bytes.
    Sync(std::vec::Vec<u8>),
    Corrupt(Request, usize),
    Step(u16, Option<f32>, Option<f32>),
    Wait(u16),
}

fn arb_request() -> impl Strategy<Value = Request> {
    let id = prop_oneof![Just(ID), Just(BROADCAST_ID), any::<u8>()];
    let data = prop::collection::vec(any::<u8>(), 0..=4);
    (id, 0u8..16, prop::option::of(data), 0u8..=4).prop_map(|(id, reg, data, len)| match data {
        Some(d) => Request::write(id, reg, Payload::new(&d).unwrap()),
        None => Request::read(id, reg, len),
    })
}

/// Sync frames: a random register, a list of IDs that often holds this servo's, random
/// entry data; the raw form also breaks the rules (odd lengths, repeated IDs, FE/FF).
fn arb_sync() -> impl Strategy<Value = std::vec::Vec<u8>> {
    let id = prop_oneof![Just(ID), 0u8..=255];
    let ids = prop::collection::vec(id, 1..40);
    (
        any::<bool>(),
        0u8..16,
        ids,
        prop::collection::vec(any::<u8>(), 0..200),
        any::<bool>(),
    )
        .prop_map(|(write, reg, ids, data, raw)| {
            let size = Register::from_u8(reg).map_or(1, |r| usize::from(r.size()));
            let body: std::vec::Vec<u8> = if write {
                ids.iter()
                    .enumerate()
                    .flat_map(|(k, id)| {
                        let mut e = vec![*id];
                        e.extend((0..size).map(|j| data.get(k * size + j).copied().unwrap_or(0)));
                        e
                    })
                    .take(255)
                    .collect()
            } else {
                ids.clone()
            };
            let body = if raw {
                body
            } else {
                // Keep it valid: distinct servo IDs, whole entries.
                let mut seen = std::collections::BTreeSet::new();
                let stride = if write { 1 + size } else { 1 };
                body.chunks(stride)
                    .filter(|e| e.len() == stride && e[0] <= 0xFD && seen.insert(e[0]))
                    .flatten()
                    .copied()
                    .collect()
            };
            let len = body.len().min(255) as u8;
            raw_sync(
                if write { 2 } else { 3 },
                len,
                reg,
                &body[..usize::from(len)],
            )
        })
}

fn arb_event() -> impl Strategy<Value = Event> {
    prop_oneof![
        prop::collection::vec(any::<u8>(), 0..24).prop_map(Event::Bytes),
        arb_request().prop_map(Event::Frame),
        arb_sync().prop_map(Event::Sync),
        (arb_request(), any::<usize>()).prop_map(|(r, i)| Event::Corrupt(r, i)),
        (
            any::<u16>(),
            prop::option::of(-5.0f32..5.0),
            prop::option::of(0.0f32..100.0)
        )
            .prop_map(|(a, i, t)| Event::Step(a, i, t)),
        any::<u16>().prop_map(Event::Wait),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_traffic(events in prop::collection::vec(arb_event(), 1..60)) {
        let mut rig = Rig::new();
        let mut buf = [0u8; MAX_FRAME_LEN];
        for ev in events {
            match ev {
                Event::Bytes(b) => { rig.send_raw(&b); }
                Event::Frame(r) => { rig.send(r); }
                Event::Sync(f) => { rig.send_raw(&f); }
                Event::Corrupt(r, i) => {
                    let n = r.emit(&mut buf).unwrap();
                    buf[i % n] ^= 1 << (i % 8);
                    rig.send_raw(&buf[..n]);
                }
                Event::Step(adc, i, t) => {
                    let v = rig.servo.control_step(rig.t, adc, i, t);
                    prop_assert!(v.is_finite() && v.abs() <= 6.0);
                }
                Event::Wait(us) => {
                    rig.t += u64::from(us);
                    if let Some(f) = rig.servo.poll_tx(rig.t) {
                        prop_assert!(Response::parse_bytes(f).is_ok());
                    }
                }
            }
            let c = *rig.servo.counters();
            prop_assert_eq!(c.frames_seen(), rig.servo.receiver_counters().frames);
            let sp = rig.servo.set_point_rad(rig.t);
            prop_assert!(sp.is_finite());
        }
    }

    /// Every register write is either applied (reads back as written) or rejected with
    /// error 3 and no change anywhere.
    #[test]
    fn register_writes(writes in prop::collection::vec((0u8..16, prop::collection::vec(any::<u8>(), 0..=4)), 1..40)) {
        let mut rig = Rig::new();
        rig.send(write(Register::ResponseMode, RegisterValue::ResponseMode(ResponseMode::Always)));
        rig.response_within(3_000).unwrap();
        for (reg, data) in writes {
            rig.t += 6_000;
            let before = rig.snapshot();
            let id = rig.servo.id();
            rig.send(Request::write(id, reg, Payload::new(&data).unwrap()));
            rig.step(2048);
            let mode_now = rig.servo.register(Register::ResponseMode);
            let answer = rig.response_within(3_000);
            match RegisterValue::decode_write(reg, &data) {
                Err(_) => {
                    let (_, r) = answer.expect("rejections are answered in mode 1");
                    prop_assert_eq!(r.error, ErrorCode::InvalidRequest);
                    prop_assert_eq!(rig.snapshot(), before);
                }
                Ok(v) => {
                    if mode_now == RegisterValue::ResponseMode(ResponseMode::Always) {
                        let (_, r) = answer.expect("mode 1 acknowledges");
                        prop_assert_ne!(r.error, ErrorCode::InvalidRequest);
                    }
                    // Register 10 reads the measured current, not the limit.
                    if v.register() != Register::Current {
                        prop_assert_eq!(rig.servo.register(v.register()), v);
                    } else {
                        prop_assert_eq!(RegisterValue::Current(rig.servo.current_limit_a()), v);
                    }
                    // Switch back to mode 1 so the next write is observable.
                    if mode_now != RegisterValue::ResponseMode(ResponseMode::Always) {
                        rig.t += 6_000;
                        let id = rig.servo.id();
                        rig.send(Request::write(id, 2, Payload::from_u8(1)));
                        rig.response_within(3_000).unwrap();
                    }
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Sync write and sync read (protocol version 2, docs/PROTOCOL.md)
// ---------------------------------------------------------------------------------------

#[test]
fn sync_write_applies_the_own_entry_and_nobody_answers() {
    let mut rig = Rig::new();
    // Response mode 1 answers every single write, but never a sync write.
    rig.send(write(
        Register::ResponseMode,
        RegisterValue::ResponseMode(ResponseMode::Always),
    ));
    rig.response_within(3_000).unwrap();
    rig.t += 3_000;
    let end = rig.send_raw(&sync_targets(&[(3, 10_000), (ID, 20_000), (9, 30_000)]));
    assert_eq!(
        rig.servo.register(Register::TargetPosition),
        RegisterValue::TargetPosition(20_000)
    );
    assert_eq!(rig.servo.busy_until_us(), end + 100, "busy_sync_us");
    rig.wait(5_000);
    // Unlisted: ignored, not busy, not counted as lost.
    let end = rig.send_raw(&sync_targets(&[(3, 11_000), (4, 12_000)]));
    assert!(rig.servo.busy_until_us() < end);
    assert_eq!(
        rig.servo.register(Register::TargetPosition),
        RegisterValue::TargetPosition(20_000)
    );
    // Any writable register: the same value checks as a single write. An out-of-range
    // entry is rejected (counted, silent) and changes nothing; the others apply theirs.
    rig.t += 1_000;
    rig.send_raw(&sync_write(
        Register::Profile,
        &[
            (ID, RegisterValue::Profile(ProfileKind::Cubic)),
            (6, RegisterValue::Profile(ProfileKind::Linear)),
        ],
    ));
    assert_eq!(
        rig.servo.register(Register::Profile),
        RegisterValue::Profile(ProfileKind::Cubic)
    );
    rig.t += 1_000;
    let before = rig.snapshot();
    let bad = raw_sync(2, 6, 4, &[ID, 0x00, 0x00, 6, 0x10, 0x27]); // target 0 < 45°
    rig.send_raw(&bad);
    rig.wait(3_000);
    assert_eq!(rig.snapshot(), before);
    let c = *rig.servo.counters();
    assert_eq!((c.sync_writes, c.sync_unlisted, c.rejected), (3, 1, 1));
    assert_eq!(c.responses, 1, "only the response-mode write was answered");
    assert_eq!(c.frames_seen(), rig.servo.receiver_counters().frames);
}

/// A sync write every control period, each followed at once by a sync read: none is lost
/// to busy time, and the move duration follows the write interval as for single writes.
#[test]
fn sync_frames_back_to_back_are_not_lost() {
    let mut rig = Rig::new();
    rig.send(write(
        Register::MotorEnable,
        RegisterValue::MotorEnable(true),
    ));
    rig.t += 2_500;
    for k in 0..10u16 {
        let start = rig.t;
        rig.send_raw(&sync_targets(&[
            (1, 9_000),
            (ID, 20_000 + 100 * k),
            (7, 9_000),
        ]));
        rig.t += 180; // the inter-frame gap
        rig.send_raw(&sync_read(Register::PresentPosition, &[1, ID, 7]));
        let (_, r) = rig.response_within(2_000).expect("answered in its slot");
        assert_eq!(r.id, ID);
        rig.step(2048);
        rig.t = start + 2_200;
    }
    let c = rig.servo.counters();
    assert_eq!((c.sync_writes, c.sync_reads, c.lost_busy), (10, 10, 0));
    let t = rig.servo.current_move().duration_s();
    assert!((t - 0.0022).abs() < 1e-6, "move duration {t}");
}

#[test]
fn sync_write_keeps_the_busy_rules() {
    let mut rig = Rig::new();
    // A single target write makes the servo busy for 5 ms: a sync write completing inside
    // that time is lost for this servo, as any frame for it would be.
    let end = rig.send(target(20_000));
    rig.t = end + 1_000;
    rig.send_raw(&sync_targets(&[(ID, 25_000)]));
    assert_eq!(rig.servo.counters().lost_busy, 1);
    assert_eq!(
        rig.servo.register(Register::TargetPosition),
        RegisterValue::TargetPosition(20_000)
    );
    rig.t = end + 5_000;
    rig.send_raw(&sync_targets(&[(ID, 25_000)]));
    assert_eq!(
        rig.servo.register(Register::TargetPosition),
        RegisterValue::TargetPosition(25_000)
    );
    // A frame completing within busy_sync_us of a sync frame is lost too.
    let end = rig.t;
    rig.t = end + 100 - 121;
    rig.send(target(26_000));
    assert_eq!(rig.servo.counters().lost_busy, 2);
    // A sync write of the baud rate switches at once (nobody answers).
    rig.t += 3_000;
    rig.send_raw(&sync_write(
        Register::BaudRate,
        &[(ID, RegisterValue::BaudRate(Baud::B115200))],
    ));
    assert_eq!(rig.servo.baud(), Baud::B115200);
}

#[test]
fn sync_read_answers_in_the_listed_turn() {
    let mut rig = Rig::new();
    let slot = sync_slot_us(2, 1_000_000);
    assert_eq!(slot, 130);
    for (ids, turn) in [
        (&[ID][..], 0u64),
        (&[1, 3, ID, 7][..], 2),
        (&[9, 8, 7, 6, 4, 3, 2, 1, ID][..], 8),
    ] {
        rig.t += 3_000;
        let end = rig.send_raw(&sync_read(Register::PresentPosition, ids));
        assert_eq!(rig.servo.response_due_us(), Some(end + 200 + turn * slot));
        assert!(
            rig.servo.is_busy(end + 200 + turn * slot - 1),
            "busy while it waits"
        );
        assert!(rig.servo.poll_tx(end + 200 + turn * slot - 1).is_none());
        let f = rig
            .servo
            .poll_tx(end + 200 + turn * slot)
            .expect("due")
            .to_vec();
        let r = Response::parse_bytes(&f).unwrap();
        assert_eq!((r.id, r.error), (ID, ErrorCode::None));
        assert_eq!(
            r.data.as_slice(),
            &rig.servo.present_position().to_le_bytes()
        );
        assert_eq!(f.len(), 11);
        rig.t = end + 200 + turn * slot;
    }
    // Unlisted: silent, not busy.
    rig.t += 3_000;
    let end = rig.send_raw(&sync_read(Register::PresentPosition, &[1, 2, 3]));
    assert!(!rig.servo.is_busy(end));
    rig.wait(5_000);
    // The slot follows the register's size and the servo's own delay: a 4-byte register,
    // delay 0, turn 1 at 1 Mbaud is 150 µs.
    rig.send(write(
        Register::ResponseDelay,
        RegisterValue::ResponseDelay(0),
    ));
    rig.t += 3_000;
    let end = rig.send_raw(&sync_read(Register::Current, &[2, ID]));
    assert_eq!(rig.servo.response_due_us(), Some(end + 150));
    let c = rig.servo.counters();
    assert_eq!((c.sync_reads, c.sync_unlisted), (4, 1));
    assert_eq!(c.frames_seen(), rig.servo.receiver_counters().frames);
}

#[test]
fn sync_read_carries_the_protection_error_with_data() {
    let mut rig = Rig::new();
    rig.send(write(
        Register::MotorEnable,
        RegisterValue::MotorEnable(true),
    ));
    rig.t += 3_000;
    // An over-current sample trips the protection (limit 2.5 A).
    while !rig.servo.current_sample_due() {
        rig.step(2048);
        rig.t += T_CYCLE_US;
    }
    rig.servo.control_step(rig.t, 2048, Some(5.0), None);
    assert!(rig.servo.trip().is_some());
    rig.t += 100;
    rig.send_raw(&sync_read(Register::PresentPosition, &[ID]));
    let (_, r) = rig.response_within(1_000).unwrap();
    assert_eq!((r.error, r.data.len()), (ErrorCode::Protection, 2));
}

#[test]
fn register_13_reports_the_protocol_version() {
    let mut rig = Rig::new();
    rig.send(read(Register::ProtocolVersion));
    let (_, r) = rig.response_within(1_000).unwrap();
    assert_eq!((r.error, r.data.as_slice()), (ErrorCode::None, &[2][..]));
    rig.t += 3_000;
    rig.send_raw(&sync_read(Register::ProtocolVersion, &[ID]));
    let (_, r) = rig.response_within(1_000).unwrap();
    assert_eq!(r.data.as_slice(), &[2]);
}

/// A servo built as protocol version 1 behaves as the firmware before the extension: sync
/// frames are impossible frames to its receiver (never applied, answered or busy), and
/// register 13 is an unknown register (error 3).
#[test]
fn a_version_1_servo_ignores_sync_frames() {
    let config = FirmwareConfig {
        protocol: ProtocolVersion::Thesis,
        ..FirmwareConfig::default()
    };
    let mut rig = Rig::with(
        config,
        MemStorage::with(Persistent {
            id: ID,
            baud: Baud::B1M,
        }),
    );
    let before = rig.snapshot();
    let end = rig.send_raw(&sync_targets(&[(ID, 20_000)]));
    assert!(!rig.servo.is_busy(end));
    let end = rig.send_raw(&sync_read(Register::PresentPosition, &[ID]));
    assert!(!rig.servo.is_busy(end));
    rig.wait(3_000);
    assert_eq!(rig.snapshot(), before);
    assert_eq!(rig.servo.receiver_counters().bad_access, 2);
    assert_eq!(rig.servo.receiver_counters().frames, 0);
    // Thesis frames right after work as always.
    rig.send(read(Register::ProtocolVersion));
    let (_, r) = rig.response_within(1_000).unwrap();
    assert_eq!((r.error, r.data.len()), (ErrorCode::InvalidRequest, 0));
    rig.t += 3_000;
    rig.send(read(Register::PresentPosition));
    let (_, r) = rig.response_within(1_000).unwrap();
    assert_eq!(r.error, ErrorCode::None);
}

/// Sync frames that break a rule of the extension are rejected whole: the servo applies
/// nothing, answers nothing and is not busy, even when its own entry is fine.
#[test]
fn invalid_sync_frames_are_rejected_whole() {
    let mut rig = Rig::new();
    let before = rig.snapshot();
    let bad = [
        raw_sync(2, 6, 4, &[ID, 0x20, 0x4E, ID, 0x30, 0x4E]), // ID listed twice
        raw_sync(2, 4, 4, &[ID, 0x20, 0x4E, 6]),              // length not whole entries
        raw_sync(2, 3, 99, &[ID, 0, 0]),                      // unknown register
        raw_sync(2, 3, 3, &[ID, 0, 0]),                       // read-only register
        raw_sync(2, 6, 4, &[ID, 0x20, 0x4E, 0xFE, 0, 0]),     // broadcast ID listed
        raw_sync(3, 2, 3, &[ID, ID]),                         // ID listed twice
        raw_sync(3, 1, 99, &[ID]),                            // unknown register
        raw_sync(3, 2, 3, &[ID, 0xFF]),                       // reserved ID listed
    ];
    for (i, f) in bad.iter().enumerate() {
        let end = rig.send_raw(f);
        assert!(!rig.servo.is_busy(end), "frame {i}");
        assert!(rig.response_within(5_000).is_none(), "frame {i} answered");
    }
    assert_eq!(rig.snapshot(), before);
    let c = rig.servo.counters();
    assert_eq!(c.invalid_frames, bad.len() as u64);
    assert_eq!(c.frames_seen(), rig.servo.receiver_counters().frames);
    // N = 0 is an impossible length: dropped by the receiver like garbage.
    let garbage_before = rig.servo.receiver_counters().bad_length;
    rig.send_raw(&raw_sync(3, 0, 3, &[]));
    assert_eq!(rig.servo.receiver_counters().bad_length, garbage_before + 1);
    // A good frame right after is taken.
    rig.send_raw(&sync_targets(&[(ID, 20_000)]));
    assert_eq!(
        rig.servo.register(Register::TargetPosition),
        RegisterValue::TargetPosition(20_000)
    );
}

/// Registers 15..=22 (issue 12): calibration points are staged, a commit builds the spline
/// through them, stores it, and a new power-up uses it; a non-monotonic commit is refused
/// with error 3 and changes nothing; a thesis servo does not have the registers.
#[test]
fn calibration_points_are_staged_committed_and_stored() {
    let mut rig = Rig::new();
    let nominal = Calibration::nominal().reference_adc();
    let read_value = |rig: &mut Rig, reg: Register| {
        rig.send(read(reg));
        let (_, r) = rig.response_within(3_000).expect("answer");
        rig.t += 3_000;
        (
            r.error,
            RegisterValue::decode_read(reg, r.data.as_slice()).ok(),
        )
    };
    // Point 3 reads the calibration in use; nothing is staged.
    let (_, v) = read_value(&mut rig, Register::Cal3);
    assert_eq!(
        v,
        Some(RegisterValue::Calibration {
            point: 3,
            adc: nominal[3] as f32
        })
    );
    assert_eq!(
        read_value(&mut rig, Register::CalCommit).1,
        Some(RegisterValue::CalCommit(0))
    );
    // Stage a calibration 50 counts higher everywhere (a shifted track).
    for k in 0..7u8 {
        rig.send(write(
            Register::from_u8(15 + k).unwrap(),
            RegisterValue::Calibration {
                point: k,
                adc: nominal[usize::from(k)] as f32 + 50.0,
            },
        ));
        rig.t += 3_000;
    }
    assert_eq!(
        read_value(&mut rig, Register::CalCommit).1,
        Some(RegisterValue::CalCommit(1))
    );
    // Not in use yet: at ADC 2048 the servo still reports the nominal angle.
    let nominal_pos = rig.servo.present_position();
    rig.send(write(Register::CalCommit, RegisterValue::CalCommit(1)));
    rig.t += 3_000;
    rig.step(2048);
    assert!(rig.servo.present_position() < nominal_pos, "shifted track");
    assert_eq!(
        read_value(&mut rig, Register::CalCommit).1,
        Some(RegisterValue::CalCommit(0))
    );
    assert_eq!(
        read_value(&mut rig, Register::PositionAdc).1,
        Some(RegisterValue::PositionAdc(2048))
    );
    // A new power-up with the same EEPROM uses the stored calibration.
    let storage = rig.servo.storage().clone();
    let stored = storage.load_calibration().unwrap();
    assert!((f64::from(stored.adc[0]) - (nominal[0] + 50.0)).abs() < 0.01);
    let again = Servo::new(storage, Calibration::nominal(), FirmwareConfig::default()).unwrap();
    assert_eq!(
        again.calibration().reference_adc().map(|v| v.round()),
        nominal.map(|v| (v + 50.0).round())
    );
    // A falling point in the middle: the commit is refused, nothing changes.
    let before = rig.servo.calibration().reference_adc();
    rig.send(Request::write(
        ID,
        Register::ResponseMode as u8,
        Payload::from_u8(1),
    ));
    rig.response_within(3_000).unwrap();
    rig.t += 3_000;
    rig.send(write(
        Register::Cal3,
        RegisterValue::Calibration {
            point: 3,
            adc: 10.0,
        },
    ));
    rig.response_within(3_000).unwrap();
    rig.t += 3_000;
    rig.send(write(Register::CalCommit, RegisterValue::CalCommit(1)));
    let (_, r) = rig.response_within(3_000).unwrap();
    assert_eq!(r.error, ErrorCode::InvalidRequest);
    assert_eq!(rig.servo.calibration().reference_adc(), before);
    // A thesis servo has none of the extension registers.
    let mut old = Rig::with(
        FirmwareConfig {
            protocol: ProtocolVersion::Thesis,
            ..FirmwareConfig::default()
        },
        MemStorage::with(Persistent {
            id: ID,
            baud: Baud::B1M,
        }),
    );
    for reg in [Register::Temperature, Register::Cal0, Register::PositionAdc] {
        assert_eq!(read_value(&mut old, reg).0, ErrorCode::InvalidRequest);
    }
}
