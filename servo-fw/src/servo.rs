//! The firmware of one servo, sans-IO: [`Servo`] owns the protocol receiver, the register
//! file, the motion profile, the PID and the protection, and is driven by three calls from
//! the shell (the chip's interrupt handlers, or the simulator):
//!
//! ```text
//!   UART RX byte ──────────► on_rx_byte(byte, now_us)
//!   now_us ────────────────► poll_tx(now_us) ───────► Some(frame): send it now, at baud()
//!   ADC (every T_cycle) ───► control_step(now_us, adc, current?, temperature?) ──► motor V
//! ```
//!
//! All times are µs of a monotonic clock chosen by the shell (`now_us`); the firmware never
//! reads a clock. See the crate docs for the rules (busy time, responses, error 1, baud
//! change, protection, motion duration).

use core::fmt;

use crate::calibration::{Calibration, CALIBRATION_POINTS};
use crate::limiter::{DriveBudget, Limiter, Limits, Reference, DRIVE_BUDGET};
use crate::pid::{FeedForward, Pid, PidGains, T_CYCLE_S};
use crate::profile::{Move, ProfileKind};
use crate::protocol::{
    sync_response_offset_us, sync_slot_us, Access, AnyRequest, CrcMismatch, Direction, ErrorCode,
    Operation, Payload, ProtocolVersion, Receiver, ReceiverCounters, Request, Response,
    BROADCAST_ID, RESPONSE_MAX_LEN,
};
use crate::registers::{
    counts_to_rad, rad_to_counts, Baud, Register, RegisterError, RegisterValue, ResponseMode,
    RESPONSE_DELAY_UNIT_US,
};
use crate::storage::{CalibrationRecord, Persistent, Storage, StorageError};

/// Fixed parameters of the firmware (not registers): timing, electrical scales, limits, and
/// the power-up values of the volatile registers. [`FirmwareConfig::default`] is the thesis's
/// servo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirmwareConfig {
    /// Control period, s (thesis: T_cycle = 2.14 ms, set by the ADC conversion rate).
    pub t_cycle_s: f32,
    /// Motor supply, V; the controller output is saturated to ±this.
    pub supply_v: f32,
    /// Largest ADC reading, counts (4095 for the 12-bit ADC).
    pub adc_max: u16,
    /// Potentiometer volts per ADC count (3.3 V / 4095); scales the PID error (see
    /// [`crate::pid`]).
    pub adc_volts_per_count: f32,
    /// Busy time after a target-position write, µs (thesis 2.5: 5 ms).
    pub busy_target_us: u32,
    /// Busy time after any other frame addressed to this servo, µs (thesis 2.5: 2 ms).
    pub busy_other_us: u32,
    /// Busy time after a sync write or sync read that lists this servo, µs (default 100:
    /// the time to apply one entry, shorter than the 180 µs the host leaves between frames,
    /// so that a sync read can follow a sync write at once and a sync write can come every
    /// control period; see the crate docs).
    pub busy_sync_us: u32,
    /// The protocol this firmware speaks (a build option; the simulator sets it per servo).
    /// [`ProtocolVersion::Sync`] (the default): register 13 reads 2, sync write and sync
    /// read work. [`ProtocolVersion::Thesis`]: the firmware as it was before the extension,
    /// an "old servo": its receiver drops sync frames as impossible frames (counted in
    /// [`ReceiverCounters::bad_access`], never answered, never busy), and registers 13 and
    /// 14 are unknown (a read of them is answered with error 3).
    pub protocol: ProtocolVersion,
    /// Shortest move duration T, µs.
    pub move_time_min_us: u32,
    /// Longest move duration T, µs; also the duration of the first move after power-up or
    /// after a pause, and of the move started by switching the motor on.
    pub move_time_max_us: u32,
    /// Over-temperature trip threshold, °C.
    pub temperature_limit_c: f32,
    /// Power-up PID gains (registers 7–9).
    pub default_gains: PidGains,
    /// Power-up motion profile (register 6).
    pub default_profile: ProfileKind,
    /// Power-up response mode (register 2).
    pub default_response_mode: ResponseMode,
    /// Power-up current limit, A (register 10 write).
    pub default_current_limit_a: f32,
    /// Power-up response delay, units of 10 µs (register 11).
    pub default_response_delay: u8,
    /// Power-up measurement ratio (register 12), 1..=255.
    pub default_measurement_ratio: u8,
    /// Whether the motor is on at power-up (register 5). Off by default: a servo that is
    /// powered on holds still until the host switches it on.
    pub motor_enabled_at_power_up: bool,
}

impl Default for FirmwareConfig {
    fn default() -> Self {
        Self {
            t_cycle_s: T_CYCLE_S,
            supply_v: 6.0,
            adc_max: 4095,
            adc_volts_per_count: 3.3 / 4095.0,
            busy_target_us: 5_000,
            busy_other_us: 2_000,
            busy_sync_us: 100,
            protocol: ProtocolVersion::Sync,
            move_time_min_us: 2_140,
            move_time_max_us: 200_000,
            temperature_limit_c: 70.0,
            default_gains: PidGains::THESIS,
            default_profile: ProfileKind::Linear,
            default_response_mode: ResponseMode::ReadsOnly,
            default_current_limit_a: 2.5,
            default_response_delay: 20,
            default_measurement_ratio: 50,
            motor_enabled_at_power_up: false,
        }
    }
}

/// A [`FirmwareConfig`] field that is out of range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ConfigError {
    /// The named field is out of range; the message says what is required.
    Invalid {
        /// Field name.
        field: &'static str,
        /// Requirement.
        requirement: &'static str,
    },
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Invalid { field, requirement } => {
                write!(f, "firmware config `{field}` must be {requirement}")
            }
        }
    }
}

impl core::error::Error for ConfigError {}

impl FirmwareConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field, requirement| Err(ConfigError::Invalid { field, requirement });
        let pos = |v: f32| v.is_finite() && v > 0.0;
        if !pos(self.t_cycle_s) {
            return bad("t_cycle_s", "finite and > 0");
        }
        if !pos(self.supply_v) {
            return bad("supply_v", "finite and > 0");
        }
        if self.adc_max == 0 {
            return bad("adc_max", "> 0");
        }
        if !pos(self.adc_volts_per_count) {
            return bad("adc_volts_per_count", "finite and > 0");
        }
        if self.move_time_min_us == 0 {
            return bad("move_time_min_us", "> 0");
        }
        if self.move_time_max_us < self.move_time_min_us {
            return bad("move_time_max_us", ">= move_time_min_us");
        }
        if !self.temperature_limit_c.is_finite() {
            return bad("temperature_limit_c", "finite");
        }
        if !self.default_gains.is_valid() {
            return bad("default_gains", "finite and >= 0");
        }
        if !pos(self.default_current_limit_a) {
            return bad("default_current_limit_a", "finite and > 0");
        }
        if self.default_measurement_ratio == 0 {
            return bad("default_measurement_ratio", "1..=255");
        }
        Ok(())
    }
}

/// Why the protection tripped (latched until the motor is switched on again).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trip {
    /// A current sample exceeded the current limit (register 10).
    OverCurrent,
    /// A temperature sample exceeded [`FirmwareConfig::temperature_limit_c`].
    OverTemperature,
}

/// Event counters of one servo. Every complete good frame the receiver yields is counted in
/// exactly one of `frames_for_me`, `broadcasts`, `broadcast_reads_ignored`,
/// `frames_for_others`, `lost_busy`, `own_echo_frames`, `sync_writes`, `sync_reads`,
/// `sync_unlisted` and `invalid_frames` ([`Counters::frames_seen`] equals
/// [`ReceiverCounters::frames`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    /// Frames addressed to this servo's ID and processed.
    pub frames_for_me: u64,
    /// Broadcast writes processed.
    pub broadcasts: u64,
    /// Broadcast reads, ignored as the thesis requires.
    pub broadcast_reads_ignored: u64,
    /// Frames addressed to other servos (ignored, not busy).
    pub frames_for_others: u64,
    /// Frames for this servo (or broadcast, or a sync frame listing it) lost because they
    /// completed while it was busy.
    pub lost_busy: u64,
    /// Sync writes listing this servo, processed (its entry applied, or rejected and
    /// counted in `rejected`).
    pub sync_writes: u64,
    /// Sync reads listing this servo, processed (a response queued for its slot).
    pub sync_reads: u64,
    /// Valid sync frames that do not list this servo (ignored, not busy).
    pub sync_unlisted: u64,
    /// Frames with a good CRC rejected whole: sync frames that break a rule of the extension
    /// (no servo listed, a length that is not whole entries, an unknown or read-only
    /// register, an ID listed twice or FE/FF listed). Nothing is applied or answered.
    pub invalid_frames: u64,
    /// Processed requests rejected as invalid (error 3, answered or not).
    pub rejected: u64,
    /// CRC-failing candidates that carried this servo's ID.
    pub crc_errors_for_me: u64,
    /// Error-1 responses queued (see the crate docs for when).
    pub crc_error_replies: u64,
    /// Responses handed to the shell by [`Servo::poll_tx`].
    pub responses: u64,
    /// Own transmitted bytes recognised in the receive stream and skipped (1-wire echo).
    pub echo_bytes: u64,
    /// Echo bytes that differed from what was sent (a collision on the bus).
    pub echo_mismatches: u64,
    /// Good frames that were byte for byte this servo's last response, read back outside its
    /// echo slots (a 1-data-byte response is also a valid 10-byte read request), ignored.
    pub own_echo_frames: u64,
    /// CRC-failing candidates whose fixed fields are those of this servo's last response,
    /// read back late; not answered with error 1.
    pub own_echo_crc: u64,
    /// Persistent-storage failures (corrupt record at power-up, failed writes).
    pub storage_errors: u64,
    /// Protection trips.
    pub protection_trips: u64,
    /// Control steps run.
    pub control_steps: u64,
    /// Current samples used.
    pub current_samples: u64,
    /// Control steps where a current sample was due but none was given.
    pub missed_current_samples: u64,
    /// Non-finite current or temperature samples, ignored.
    pub bad_samples: u64,
}

impl Counters {
    /// Complete good frames accounted for (see the type docs).
    pub const fn frames_seen(&self) -> u64 {
        self.frames_for_me
            + self.broadcasts
            + self.broadcast_reads_ignored
            + self.frames_for_others
            + self.lost_busy
            + self.own_echo_frames
            + self.sync_writes
            + self.sync_reads
            + self.sync_unlisted
            + self.invalid_frames
    }
}

/// A good frame from the receiver, reduced to what this servo needs (the receiver's buffer
/// is borrowed only while it is reduced).
#[derive(Debug, Clone, Copy)]
enum Incoming {
    /// This servo's last response, read back late.
    OwnEcho,
    /// A single-register request (thesis protocol), for any ID.
    Single(Request),
    /// A sync write listing this servo, with its entry.
    SyncWrite { register: u8, data: Payload },
    /// A sync read listing this servo as the `turn`-th.
    SyncRead { register: Register, turn: usize },
    /// A valid sync frame that does not list this servo.
    Unlisted,
    /// A frame rejected whole.
    Invalid,
}

#[derive(Debug, Clone, Copy)]
struct TxSlot {
    buf: [u8; RESPONSE_MAX_LEN],
    len: usize,
    ready_at_us: u64,
    pending: bool,
}

/// Expected echo of our own response on the 1-wire bus.
#[derive(Debug, Clone, Copy)]
struct Echo {
    buf: [u8; RESPONSE_MAX_LEN],
    len: usize,
    pos: usize,
    start_us: u64,
    byte_us: u64,
}

#[derive(Debug, Clone, Copy)]
struct PendingBaud {
    baud: Baud,
    /// When the line switches; `None` until the response carrying the change is sent.
    switch_at_us: Option<u64>,
}

/// One servo's firmware state. See the module and crate docs.
#[derive(Debug, Clone)]
pub struct Servo<S: Storage> {
    storage: S,
    calibration: Calibration,
    /// Calibration points written to registers 15..=21, applied by a commit (register 22).
    staged_calibration: [f32; CALIBRATION_POINTS],
    config: FirmwareConfig,
    persistent: Persistent,
    line_baud: Baud,
    pending_baud: Option<PendingBaud>,
    rx: Receiver,
    // Volatile registers.
    response_mode: ResponseMode,
    profile: ProfileKind,
    target_counts: u16,
    target_written: bool,
    motor_on: bool,
    current_limit_a: f32,
    response_delay: u8,
    measurement_ratio: u8,
    // Control.
    pid: Pid,
    feedforward: FeedForward,
    limits: Limits,
    limiter: Limiter,
    motion: Move,
    move_start_us: u64,
    last_target_write_us: Option<u64>,
    /// Filtered interval between target writes that brought a new target, µs (0: none
    /// yet); the move duration while a set-point limit is set.
    write_interval_us: f32,
    seed_pending: bool,
    trip: Option<Trip>,
    last_adc: Option<u16>,
    last_current_a: f32,
    last_temperature_c: Option<f32>,
    steps_until_current: u8,
    last_output_v: f32,
    // Bus timing.
    busy_until_us: u64,
    tx: TxSlot,
    echo: Option<Echo>,
    counters: Counters,
}

impl<S: Storage> Servo<S> {
    /// Powers the servo up: ID and baud rate from `storage` (factory settings if it is empty
    /// or corrupt), every other register at its [`FirmwareConfig`] default, motor as
    /// configured, no ADC sample yet.
    ///
    /// # Errors
    /// [`ConfigError`] if `config` fails [`FirmwareConfig::validate`].
    pub fn new(
        storage: S,
        calibration: Calibration,
        config: FirmwareConfig,
    ) -> Result<Self, ConfigError> {
        config.validate()?;
        let mut counters = Counters::default();
        let persistent = match storage.load() {
            Ok(p) if p.is_valid() => p,
            Ok(_) | Err(StorageError::Corrupt | StorageError::WriteFailed) => {
                counters.storage_errors += 1;
                Persistent::FACTORY
            }
            Err(_) => Persistent::FACTORY,
        };
        let motor_on = config.motor_enabled_at_power_up;
        // A calibration committed earlier (registers 15..=22) wins over the built-in one.
        let calibration = match storage.load_calibration() {
            Ok(r) => match Calibration::from_reference_adc(r.adc.map(f64::from)) {
                Ok(c) => c,
                Err(_) => {
                    counters.storage_errors += 1;
                    calibration
                }
            },
            Err(StorageError::Corrupt) => {
                counters.storage_errors += 1;
                calibration
            }
            Err(_) => calibration,
        };
        Ok(Self {
            storage,
            staged_calibration: calibration.reference_adc().map(|v| v as f32),
            calibration,
            persistent,
            line_baud: persistent.baud,
            pending_baud: None,
            rx: Receiver::with_protocol(Direction::Requests, config.protocol),
            response_mode: config.default_response_mode,
            profile: config.default_profile,
            target_counts: 0,
            target_written: false,
            motor_on,
            current_limit_a: config.default_current_limit_a,
            response_delay: config.default_response_delay,
            measurement_ratio: config.default_measurement_ratio,
            pid: Pid::new(config.default_gains, config.t_cycle_s, config.supply_v),
            feedforward: FeedForward::OFF,
            limits: Limits::NONE,
            limiter: Limiter::at_rest(0.0),
            motion: Move::hold(0.0),
            move_start_us: 0,
            last_target_write_us: None,
            write_interval_us: 0.0,
            seed_pending: motor_on,
            trip: None,
            last_adc: None,
            last_current_a: 0.0,
            last_temperature_c: None,
            steps_until_current: 0,
            last_output_v: 0.0,
            busy_until_us: 0,
            tx: TxSlot {
                buf: [0; RESPONSE_MAX_LEN],
                len: 0,
                ready_at_us: 0,
                pending: false,
            },
            echo: None,
            counters,
            config,
        })
    }

    // ----------------------------------------------------------------------------------
    // Shell interface
    // ----------------------------------------------------------------------------------

    /// One byte received from the bus at `now_us` (the time its stop bit ended). Every byte
    /// on the 1-wire bus goes here: the host's frames to any servo, other servos' responses,
    /// and this servo's own transmitted bytes, which are recognised and skipped.
    pub fn on_rx_byte(&mut self, byte: u8, now_us: u64) {
        self.apply_baud_switch(now_us);
        if self.consume_echo(byte, now_us) {
            return;
        }
        match self.receive(Some(byte)) {
            Some(incoming) => self.on_incoming(incoming, now_us),
            None => {
                if let Some(m) = self.rx.last_crc_mismatch() {
                    self.on_crc_mismatch(m, now_us);
                }
            }
        }
        // Frames hidden behind a long rejected candidate complete together (see
        // `Receiver::pop`): each is handled as if it had just completed.
        while let Some(incoming) = self.receive(None) {
            self.on_incoming(incoming, now_us);
        }
    }

    /// When the waiting response is due (its response delay, and for a sync read its slot,
    /// counted from the request's last byte), µs; `None` if no response waits. A shell that
    /// sleeps between events polls [`Servo::poll_tx`] at this time.
    pub const fn response_due_us(&self) -> Option<u64> {
        if self.tx.pending {
            Some(self.tx.ready_at_us)
        } else {
            None
        }
    }

    /// The response to send now, if one is waiting and its response delay has elapsed at
    /// `now_us`. The shell transmits it at once at [`Servo::baud`]; it is handed out only
    /// once. A baud-rate change carried by this response takes effect when its last byte has
    /// left (`now_us` plus the frame time at the old rate).
    pub fn poll_tx(&mut self, now_us: u64) -> Option<&[u8]> {
        self.apply_baud_switch(now_us);
        if !self.tx.pending || now_us < self.tx.ready_at_us {
            return None;
        }
        self.tx.pending = false;
        self.counters.responses += 1;
        let len = self.tx.len.min(RESPONSE_MAX_LEN);
        let frame_us = self.line_baud.frame_time_us(len);
        if let Some(p) = &mut self.pending_baud {
            if p.switch_at_us.is_none() {
                p.switch_at_us = Some(now_us.saturating_add(frame_us));
            }
        }
        self.echo = Some(Echo {
            buf: self.tx.buf,
            len,
            pos: 0,
            start_us: now_us,
            byte_us: self.line_baud.frame_time_us(1),
        });
        self.tx.buf.get(..len)
    }

    /// One control cycle (every [`FirmwareConfig::t_cycle_s`], paced by the ADC).
    ///
    /// * `adc_position`: potentiometer reading, ADC counts (same scale as the calibration).
    /// * `current_a`: motor current, A, when a sample was taken this cycle (the firmware
    ///   asks for one every `measurement ratio` cycles, see [`Servo::current_sample_due`];
    ///   extra samples are used too).
    /// * `temperature_c`: temperature, °C, when a sample is available.
    ///
    /// Returns the **motor voltage in volts**, within ±[`FirmwareConfig::supply_v`]; the
    /// PWM duty for the H-bridge is `voltage / supply_v` (sign = direction). 0 V while the
    /// motor is off or the protection has tripped. Never NaN.
    pub fn control_step(
        &mut self,
        now_us: u64,
        adc_position: u16,
        current_a: Option<f32>,
        temperature_c: Option<f32>,
    ) -> f32 {
        self.apply_baud_switch(now_us);
        self.counters.control_steps += 1;
        if self.last_adc.is_none() && !self.target_written {
            // Until a target is written, register 4 reads where the servo stands.
            let here = self.calibration.adc_to_angle(f64::from(adc_position));
            self.target_counts = rad_to_counts(here);
        }
        self.last_adc = Some(adc_position);
        let due = self.steps_until_current == 0;
        self.steps_until_current = if due {
            self.measurement_ratio.saturating_sub(1)
        } else {
            self.steps_until_current - 1
        };
        match current_a {
            Some(i) if i.is_finite() => {
                self.counters.current_samples += 1;
                self.last_current_a = i;
                if libm::fabsf(i) > self.current_limit_a {
                    self.trip_protection(Trip::OverCurrent);
                }
            }
            Some(_) => self.counters.bad_samples += 1,
            None if due => self.counters.missed_current_samples += 1,
            None => {}
        }
        match temperature_c {
            Some(t) if t.is_finite() => {
                self.last_temperature_c = Some(t);
                if t > self.config.temperature_limit_c {
                    self.trip_protection(Trip::OverTemperature);
                }
            }
            Some(_) => self.counters.bad_samples += 1,
            None => {}
        }
        if !self.motor_on {
            self.last_output_v = 0.0;
            return 0.0;
        }
        if self.seed_pending {
            self.seed(now_us, adc_position);
        }
        let t = now_us.saturating_sub(self.move_start_us) as f32 * 1e-6;
        let budget = DriveBudget {
            kv: self.feedforward.kv,
            kf: self.feedforward.kf,
            ka: self.feedforward.ka,
            volts: DRIVE_BUDGET * self.config.supply_v,
        };
        let r = self.limiter.step(
            self.motion.position(t),
            self.motion.velocity(t),
            self.motion.acceleration(t),
            self.limits,
            budget,
            self.config.t_cycle_s,
        );
        let adc_max = f64::from(self.config.adc_max);
        let set = self
            .calibration
            .angle_to_adc(f64::from(r.position_rad))
            .clamp(0.0, adc_max);
        let error_v = (set - f64::from(adc_position)) as f32 * self.config.adc_volts_per_count;
        let ff = self
            .feedforward
            .voltage_with_accel(r.speed_rad_s, r.accel_rad_s2);
        let u = self.pid.step_with_feedforward(error_v, ff);
        let u = if u.is_finite() { u } else { 0.0 };
        self.last_output_v = u;
        u
    }

    /// Whether the next [`Servo::control_step`] wants a current sample.
    pub const fn current_sample_due(&self) -> bool {
        self.steps_until_current == 0
    }

    // ----------------------------------------------------------------------------------
    // State
    // ----------------------------------------------------------------------------------

    /// Servo ID (register 0).
    pub const fn id(&self) -> u8 {
        self.persistent.id
    }

    /// Baud rate the UART runs at now (it differs from register 1 between a baud write and
    /// the end of its response).
    pub const fn baud(&self) -> Baud {
        self.line_baud
    }

    /// The persistent settings as held in RAM.
    pub const fn persistent(&self) -> Persistent {
        self.persistent
    }

    /// Event counters.
    pub const fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The protocol receiver's counters (garbage, CRC errors, ...).
    pub const fn receiver_counters(&self) -> &ReceiverCounters {
        self.rx.counters()
    }

    /// Whether the motor is driven (register 5 reads this).
    pub const fn motor_enabled(&self) -> bool {
        self.motor_on
    }

    /// The error code responses carry now: [`ErrorCode::Protection`] while a trip is
    /// latched, else [`ErrorCode::None`].
    pub const fn error(&self) -> ErrorCode {
        if self.trip.is_some() {
            ErrorCode::Protection
        } else {
            ErrorCode::None
        }
    }

    /// The latched protection trip, if any.
    pub const fn trip(&self) -> Option<Trip> {
        self.trip
    }

    /// Whether a frame for this servo completing at `now_us` would be lost: inside the busy
    /// time of the previous frame, or while a response waits to be sent.
    pub const fn is_busy(&self, now_us: u64) -> bool {
        now_us < self.busy_until_us || self.tx.pending
    }

    /// End of the current busy time, µs.
    pub const fn busy_until_us(&self) -> u64 {
        self.busy_until_us
    }

    /// Whether a response is waiting for its delay.
    pub const fn response_pending(&self) -> bool {
        self.tx.pending
    }

    /// The reference the PID steered to in the last control step ([`crate::limiter`]): the
    /// motion profile's set point when no limit is set (registers 27, 28), else the limited
    /// one.
    pub const fn reference(&self) -> Reference {
        self.limiter.reference()
    }

    /// The set-point limits (registers 27 and 28).
    pub const fn limits(&self) -> Limits {
        self.limits
    }

    /// Set point of the motion profile at `now_us`, rad (the angle the PID steers to when no
    /// set-point limit is set; see [`Servo::reference`]).
    pub fn set_point_rad(&self, now_us: u64) -> f32 {
        let t = now_us.saturating_sub(self.move_start_us) as f32 * 1e-6;
        self.motion.position(t)
    }

    /// The current move.
    pub const fn current_move(&self) -> &Move {
        &self.motion
    }

    /// Motor voltage returned by the last control step, V.
    pub const fn last_output_v(&self) -> f32 {
        self.last_output_v
    }

    /// Present position (register 3), counts: the calibration's inverse of the last ADC
    /// sample; 0 before the first control step.
    pub fn present_position(&self) -> u16 {
        match self.last_adc {
            Some(adc) => rad_to_counts(self.calibration.adc_to_angle(f64::from(adc))),
            None => 0,
        }
    }

    /// The value register `register` reads now.
    pub fn register(&self, register: Register) -> RegisterValue {
        match register {
            Register::Id => RegisterValue::Id(self.persistent.id),
            Register::BaudRate => RegisterValue::BaudRate(self.persistent.baud),
            Register::ResponseMode => RegisterValue::ResponseMode(self.response_mode),
            Register::PresentPosition => RegisterValue::PresentPosition(self.present_position()),
            Register::TargetPosition => RegisterValue::TargetPosition(self.target_counts),
            Register::MotorEnable => RegisterValue::MotorEnable(self.motor_on),
            Register::Profile => RegisterValue::Profile(self.profile),
            Register::Kp => RegisterValue::Kp(self.pid.gains().kp),
            Register::Ki => RegisterValue::Ki(self.pid.gains().ki),
            Register::Kd => RegisterValue::Kd(self.pid.gains().kd),
            Register::Current => RegisterValue::Current(self.last_current_a),
            Register::ResponseDelay => RegisterValue::ResponseDelay(self.response_delay),
            Register::MeasurementRatio => RegisterValue::MeasurementRatio(self.measurement_ratio),
            Register::ProtocolVersion => RegisterValue::ProtocolVersion(self.config.protocol as u8),
            Register::Temperature => RegisterValue::Temperature(self.last_temperature_c),
            Register::Cal0
            | Register::Cal1
            | Register::Cal2
            | Register::Cal3
            | Register::Cal4
            | Register::Cal5
            | Register::Cal6 => {
                let point = register.calibration_point().unwrap_or(0);
                RegisterValue::Calibration {
                    point,
                    adc: self
                        .staged_calibration
                        .get(usize::from(point))
                        .copied()
                        .unwrap_or(0.0),
                }
            }
            Register::CalCommit => RegisterValue::CalCommit(u8::from(
                self.staged_calibration != self.active_reference_adc(),
            )),
            Register::PositionAdc => RegisterValue::PositionAdc(self.last_adc.unwrap_or(0)),
            Register::Kv => RegisterValue::Kv(self.feedforward.kv),
            Register::Kf => RegisterValue::Kf(self.feedforward.kf),
            Register::Ka => RegisterValue::Ka(self.feedforward.ka),
            Register::SpeedLimit => RegisterValue::SpeedLimit(self.limits.speed_rad_s),
            Register::AccelLimit => RegisterValue::AccelLimit(self.limits.accel_rad_s2),
        }
    }

    /// The feed-forward gains (registers 24 and 25).
    pub const fn feedforward(&self) -> FeedForward {
        self.feedforward
    }

    /// The current limit, A (register 10 as written).
    pub const fn current_limit_a(&self) -> f32 {
        self.current_limit_a
    }

    /// The last temperature sample, °C.
    pub const fn last_temperature_c(&self) -> Option<f32> {
        self.last_temperature_c
    }

    /// The configuration.
    pub const fn config(&self) -> &FirmwareConfig {
        &self.config
    }

    /// The calibration.
    pub const fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// The storage.
    pub const fn storage(&self) -> &S {
        &self.storage
    }

    /// Mutable access to the storage (e.g. to inject faults in tests).
    pub fn storage_mut(&mut self) -> &mut S {
        &mut self.storage
    }

    // ----------------------------------------------------------------------------------
    // Internals
    // ----------------------------------------------------------------------------------

    fn apply_baud_switch(&mut self, now_us: u64) {
        if let Some(PendingBaud {
            baud,
            switch_at_us: Some(at),
        }) = self.pending_baud
        {
            if now_us >= at {
                self.line_baud = baud;
                self.pending_baud = None;
            }
        }
    }

    /// Skips our own echo: byte `k` of the response is expected by the end of its slot plus
    /// half a byte time; a late or different byte ends the expectation.
    fn consume_echo(&mut self, byte: u8, now_us: u64) -> bool {
        let Some(echo) = &mut self.echo else {
            return false;
        };
        let deadline = echo
            .start_us
            .saturating_add((echo.pos as u64 + 1).saturating_mul(echo.byte_us))
            .saturating_add(echo.byte_us / 2 + 1);
        if now_us > deadline {
            self.echo = None;
            return false;
        }
        if echo.buf.get(echo.pos) == Some(&byte) {
            echo.pos += 1;
            self.counters.echo_bytes += 1;
            if echo.pos >= echo.len {
                self.echo = None;
            }
            true
        } else {
            self.counters.echo_mismatches += 1;
            self.echo = None;
            false
        }
    }

    /// Takes the next good frame from the receiver (pushing `byte` first, if given) and
    /// reduces it to what this servo needs, so that the receiver's buffer is free again.
    fn receive(&mut self, byte: Option<u8>) -> Option<Incoming> {
        let own = self.persistent.id;
        let last_tx = self.tx.buf.get(..self.tx.len).unwrap_or(&[]);
        let sent_any = self.counters.responses > 0;
        let frame = match byte {
            Some(b) => self.rx.push(b),
            None => self.rx.pop(),
        }?;
        if sent_any && frame == last_tx {
            // Our own last response read back late (see `own_echo_frames`).
            return Some(Incoming::OwnEcho);
        }
        Some(match AnyRequest::parse_bytes(frame) {
            Ok(AnyRequest::Single(request)) => Incoming::Single(request),
            Ok(AnyRequest::SyncWrite(w)) => match w.data_for(own).and_then(Payload::new) {
                Some(data) => Incoming::SyncWrite {
                    register: w.register() as u8,
                    data,
                },
                None => Incoming::Unlisted,
            },
            Ok(AnyRequest::SyncRead(r)) => match r.slot_of(own) {
                Some(turn) => Incoming::SyncRead {
                    register: r.register(),
                    turn,
                },
                None => Incoming::Unlisted,
            },
            // The receiver yields only frames of valid layout and CRC, so this is a sync frame
            // that breaks a rule of the extension (see `invalid_frames`).
            Err(_) => Incoming::Invalid,
        })
    }

    fn on_incoming(&mut self, incoming: Incoming, now_us: u64) {
        match incoming {
            Incoming::OwnEcho => self.counters.own_echo_frames += 1,
            Incoming::Single(request) => self.on_request(request, now_us),
            Incoming::SyncWrite { register, data } => self.on_sync_write(register, data, now_us),
            Incoming::SyncRead { register, turn } => self.on_sync_read(register, turn, now_us),
            Incoming::Unlisted => self.counters.sync_unlisted += 1,
            Incoming::Invalid => self.counters.invalid_frames += 1,
        }
    }

    /// A sync write listing this servo: its entry is applied like a broadcast write (the
    /// same value checks; never answered, in any response mode; a baud-rate change takes
    /// effect at once), after the same busy check as any frame for it.
    fn on_sync_write(&mut self, register: u8, data: Payload, now_us: u64) {
        if self.is_busy(now_us) {
            self.counters.lost_busy += 1;
            return;
        }
        self.counters.sync_writes += 1;
        self.busy_until_us = now_us.saturating_add(u64::from(self.config.busy_sync_us));
        match self.decode_write(register, data.as_slice()) {
            Ok(value) => self.apply(value, now_us, false),
            Err(_) => self.counters.rejected += 1,
        }
    }

    /// A sync read listing this servo as the `turn`-th (from 0): its normal response, due at
    /// its response delay plus `turn` slots after the request's last byte.
    fn on_sync_read(&mut self, register: Register, turn: usize, now_us: u64) {
        if self.is_busy(now_us) {
            self.counters.lost_busy += 1;
            return;
        }
        self.counters.sync_reads += 1;
        self.busy_until_us = now_us.saturating_add(u64::from(self.config.busy_sync_us));
        let (error, data) = match self.read(register as u8, register.size()) {
            Ok(data) => (self.error(), data),
            // Unreachable (the codec checked the register and the size is its own); answered
            // like a single read so the slot is never empty by mistake.
            Err(_) => {
                self.counters.rejected += 1;
                (ErrorCode::InvalidRequest, Payload::EMPTY)
            }
        };
        let slot = sync_slot_us(register.size(), self.line_baud.bits_per_second());
        let offset = sync_response_offset_us(turn, self.response_delay_us(), slot);
        let response = Response {
            id: self.persistent.id,
            error,
            data,
        };
        self.queue_response_at(response, now_us.saturating_add(offset));
    }

    fn on_request(&mut self, request: Request, now_us: u64) {
        let broadcast = request.id == BROADCAST_ID;
        if !broadcast && request.id != self.persistent.id {
            self.counters.frames_for_others += 1;
            return;
        }
        if broadcast && matches!(request.op, Operation::Read { .. }) {
            self.counters.broadcast_reads_ignored += 1;
            return;
        }
        if self.is_busy(now_us) {
            self.counters.lost_busy += 1;
            return;
        }
        if broadcast {
            self.counters.broadcasts += 1;
        } else {
            self.counters.frames_for_me += 1;
        }
        let target_write = matches!(request.op, Operation::Write(_))
            && request.register == Register::TargetPosition as u8;
        let busy = if target_write {
            self.config.busy_target_us
        } else {
            self.config.busy_other_us
        };
        self.busy_until_us = now_us.saturating_add(u64::from(busy));

        let (result, answer) = match request.op {
            Operation::Read { len } => (self.read(request.register, len), true),
            Operation::Write(data) => {
                let result = self.decode_write(request.register, data.as_slice());
                let will_answer = !broadcast
                    && match result {
                        // The mode in force after the write decides, so writing 1 to
                        // register 2 is acknowledged and writing 0 is not.
                        Ok(RegisterValue::ResponseMode(m)) => m == ResponseMode::Always,
                        _ => self.response_mode == ResponseMode::Always,
                    };
                let applied = result.map(|v| {
                    self.apply(v, now_us, will_answer);
                    Payload::EMPTY
                });
                (applied, will_answer)
            }
        };
        if result.is_err() {
            self.counters.rejected += 1;
        }
        if !answer || broadcast {
            return;
        }
        let (error, data) = match result {
            Ok(data) => (self.error(), data),
            Err(_) => (ErrorCode::InvalidRequest, Payload::EMPTY),
        };
        self.queue_response(
            Response {
                id: request.id,
                error,
                data,
            },
            now_us,
        );
    }

    fn read(&self, register: u8, len: u8) -> Result<Payload, RegisterError> {
        let reg = Register::from_u8(register)
            .filter(|r| !r.is_extension() || self.config.protocol.has_sync())
            .ok_or(RegisterError::UnknownRegister(register))?;
        if len != reg.size() {
            return Err(RegisterError::WrongLength {
                register: reg,
                expected: reg.size(),
                found: len,
            });
        }
        Ok(self.register(reg).encode())
    }

    fn apply(&mut self, value: RegisterValue, now_us: u64, answered: bool) {
        match value {
            RegisterValue::Id(id) => {
                self.persistent.id = id;
                self.persist();
            }
            RegisterValue::BaudRate(baud) => {
                self.persistent.baud = baud;
                self.persist();
                if answered {
                    self.pending_baud = Some(PendingBaud {
                        baud,
                        switch_at_us: None,
                    });
                } else {
                    self.line_baud = baud;
                    self.pending_baud = None;
                }
            }
            RegisterValue::ResponseMode(m) => self.response_mode = m,
            RegisterValue::PresentPosition(_)
            | RegisterValue::ProtocolVersion(_)
            | RegisterValue::Temperature(_)
            | RegisterValue::PositionAdc(_) => {}
            RegisterValue::Calibration { point, adc } => {
                if let Some(v) = self.staged_calibration.get_mut(usize::from(point)) {
                    *v = adc;
                }
            }
            RegisterValue::CalCommit(0) => {
                self.staged_calibration = self.active_reference_adc();
            }
            RegisterValue::CalCommit(_) => {
                // Checked by `decode_write` before it was applied.
                if let Ok(c) = self.staged_spline() {
                    self.calibration = c;
                    let record = CalibrationRecord {
                        adc: self.staged_calibration,
                    };
                    // What registers 15..=21 read from now on (equal up to rounding).
                    self.staged_calibration = self.active_reference_adc();
                    if self.storage.store_calibration(&record).is_err() {
                        self.counters.storage_errors += 1;
                    }
                }
            }
            RegisterValue::TargetPosition(t) => self.set_target(t, now_us),
            RegisterValue::MotorEnable(true) => {
                if !self.motor_on || self.trip.is_some() {
                    self.trip = None;
                    self.motor_on = true;
                    self.seed_pending = true;
                    self.pid.reset();
                }
            }
            RegisterValue::MotorEnable(false) => {
                self.motor_on = false;
                self.pid.reset();
            }
            RegisterValue::Profile(p) => self.profile = p,
            RegisterValue::Kp(kp) => {
                let g = self.pid.gains();
                self.pid.set_gains(PidGains { kp, ..g });
            }
            RegisterValue::Ki(ki) => {
                let g = self.pid.gains();
                self.pid.set_gains(PidGains { ki, ..g });
            }
            RegisterValue::Kd(kd) => {
                let g = self.pid.gains();
                self.pid.set_gains(PidGains { kd, ..g });
            }
            RegisterValue::Kv(kv) => self.feedforward.kv = kv,
            RegisterValue::Kf(kf) => self.feedforward.kf = kf,
            RegisterValue::Ka(ka) => self.feedforward.ka = ka,
            RegisterValue::SpeedLimit(v) => self.limits.speed_rad_s = v,
            RegisterValue::AccelLimit(a) => self.limits.accel_rad_s2 = a,
            RegisterValue::Current(limit) => self.current_limit_a = limit,
            RegisterValue::ResponseDelay(d) => self.response_delay = d,
            RegisterValue::MeasurementRatio(r) => {
                self.measurement_ratio = r;
                self.steps_until_current = self.steps_until_current.min(r.saturating_sub(1));
            }
        }
    }

    fn active_reference_adc(&self) -> [f32; CALIBRATION_POINTS] {
        self.calibration.reference_adc().map(|v| v as f32)
    }

    fn staged_spline(&self) -> Result<Calibration, crate::CalibrationError> {
        Calibration::from_reference_adc(self.staged_calibration.map(f64::from))
    }

    /// A write's value as the firmware takes it: the register file's rules
    /// ([`RegisterValue::decode_write`]), the extensions unknown to a thesis servo, and a
    /// calibration commit only when the staged points make a monotonic spline.
    fn decode_write(&self, register: u8, data: &[u8]) -> Result<RegisterValue, RegisterError> {
        if let Some(r) = Register::from_u8(register) {
            if r.is_extension() && !self.config.protocol.has_sync() {
                return Err(RegisterError::UnknownRegister(register));
            }
        }
        let v = RegisterValue::decode_write(register, data)?;
        if v == RegisterValue::CalCommit(1) && self.staged_spline().is_err() {
            return Err(RegisterError::OutOfRange(Register::CalCommit));
        }
        Ok(v)
    }

    fn persist(&mut self) {
        if self.storage.store(&self.persistent).is_err() {
            self.counters.storage_errors += 1;
        }
    }

    /// Target write: the move duration T is the interval since the previous target write,
    /// clamped to [move_time_min, move_time_max] (the first write uses the maximum). The move
    /// starts from the current set point, so the set point never jumps.
    ///
    /// While a set-point limit is set (registers 27, 28; beyond the thesis) the writes are
    /// timed more robustly, as a loaded host writes irregularly: a write of the target already
    /// held is no new information (a retry, a repeated cycle) and leaves the move and the
    /// timing alone, and T is a filtered interval ([`Self::filtered_interval_us`]) rather
    /// than the last one, so a late write followed by a catch-up write 1 ms later does not
    /// ask for a move at several times the walking speed.
    fn set_target(&mut self, counts: u16, now_us: u64) {
        let (min, max) = (
            u64::from(self.config.move_time_min_us),
            u64::from(self.config.move_time_max_us),
        );
        let robust = self.limits.is_active();
        if robust && self.target_written && counts == self.target_counts && !self.seed_pending {
            return;
        }
        let t_us = match self.last_target_write_us {
            Some(prev) => {
                let raw = now_us.saturating_sub(prev).clamp(min, max);
                if robust {
                    self.filtered_interval_us(raw)
                } else {
                    raw
                }
            }
            None => max,
        };
        self.last_target_write_us = Some(now_us);
        self.target_counts = counts;
        self.target_written = true;
        if self.motor_on && !self.seed_pending {
            let x0 = self.set_point_rad(now_us);
            let x1 = counts_to_rad(counts) as f32;
            self.motion = Move::new(self.profile, x0, x1, t_us as f32 * 1e-6);
            self.move_start_us = now_us;
        }
    }

    /// Takes one measured write interval `raw_us` into the filtered one and returns the move
    /// duration: an exponential average (weight 1/8) of the intervals, each first clamped to
    /// half to twice the average (a pause of the host, a gait that starts after standing,
    /// moves the average only slowly); the move lasts the average.
    fn filtered_interval_us(&mut self, raw_us: u64) -> u64 {
        let raw = raw_us as f32;
        let avg = if self.write_interval_us > 0.0 {
            let sample = raw.clamp(0.5 * self.write_interval_us, 2.0 * self.write_interval_us);
            self.write_interval_us + (sample - self.write_interval_us) / 8.0
        } else {
            raw
        };
        self.write_interval_us = avg;
        let (min, max) = (
            self.config.move_time_min_us as f32,
            self.config.move_time_max_us as f32,
        );
        avg.clamp(min, max) as u64
    }

    /// Motor switched on: the set point starts where the servo stands, and moves to the
    /// target in move_time_max if one was written, else holds there.
    fn seed(&mut self, now_us: u64, adc: u16) {
        let here = self.calibration.adc_to_angle(f64::from(adc));
        let here_f = here as f32;
        self.motion = if self.target_written {
            let x1 = counts_to_rad(self.target_counts) as f32;
            Move::new(
                self.profile,
                here_f,
                x1,
                self.config.move_time_max_us as f32 * 1e-6,
            )
        } else {
            self.target_counts = rad_to_counts(here);
            Move::hold(here_f)
        };
        self.move_start_us = now_us;
        self.seed_pending = false;
        self.limiter = Limiter::at_rest(here_f);
        self.pid.reset();
    }

    fn trip_protection(&mut self, why: Trip) {
        if self.trip.is_none() {
            self.counters.protection_trips += 1;
            self.trip = Some(why);
        }
        self.motor_on = false;
        self.pid.reset();
    }

    /// Error-1 policy: see the crate docs.
    fn on_crc_mismatch(&mut self, m: CrcMismatch, now_us: u64) {
        if m.id != self.persistent.id {
            return;
        }
        // Our own response, read back outside its echo slots (the shell sent it late), looks
        // like a request to us with a bad CRC; answering it would start a loop.
        let last = &self.tx.buf;
        let own = self.counters.responses > 0
            && [m.id, m.kind, m.length, m.register] == [last[4], last[5], last[6], last[7]];
        if own {
            self.counters.own_echo_crc += 1;
            return;
        }
        self.counters.crc_errors_for_me += 1;
        let expects_answer = match Access::from_u8(m.kind) {
            Some(Access::Read) => true,
            Some(Access::Write) => self.response_mode == ResponseMode::Always,
            // Sync frames carry the broadcast ID, so this is not reached; never answered.
            Some(Access::SyncWrite | Access::SyncRead) | None => false,
        };
        if !expects_answer || self.is_busy(now_us) {
            return;
        }
        self.counters.crc_error_replies += 1;
        self.busy_until_us = now_us.saturating_add(u64::from(self.config.busy_other_us));
        let response = Response {
            id: m.id,
            error: ErrorCode::Crc,
            data: Payload::EMPTY,
        };
        self.queue_response(response, now_us);
    }

    fn response_delay_us(&self) -> u64 {
        u64::from(self.response_delay) * u64::from(RESPONSE_DELAY_UNIT_US)
    }

    /// Queues a response due after the response delay (the request ended at `now_us`).
    fn queue_response(&mut self, response: Response, now_us: u64) {
        let at = now_us.saturating_add(self.response_delay_us());
        self.queue_response_at(response, at);
    }

    fn queue_response_at(&mut self, response: Response, ready_at_us: u64) {
        if let Ok(len) = response.emit(&mut self.tx.buf) {
            self.tx.len = len;
            self.tx.ready_at_us = ready_at_us;
            self.tx.pending = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::storage::MemStorage;

    /// The SAMD09D14 has 4 KB of SRAM: one servo's state must leave most of it free. The
    /// receiver holds one longest frame (a 265-byte sync frame, protocol version 2), a
    /// quarter of the state; the rest was under 1 KB before the extension.
    #[test]
    fn state_fits_the_chip() {
        let size = core::mem::size_of::<Servo<MemStorage>>();
        let receiver = core::mem::size_of::<Receiver>();
        assert!(size < 1280, "Servo is {size} bytes");
        assert!(
            size - receiver < 1024,
            "Servo without its receiver is {size} - {receiver}"
        );
    }
}
