//! The register file of thesis table 2.5: numbers, sizes, access rules and value ranges.
//!
//! | no | name | size | access | values (wire encoding, little-endian) |
//! |---|---|---|---|---|
//! | 0 | ID | 1 | rw, persistent | 0..=253 (`FE` is broadcast, `FF` reserved) |
//! | 1 | baud rate | 1 | rw, persistent | code 0..=4, see [`Baud`]; applied after the response |
//! | 2 | response mode | 1 | rw | 0 answer reads only, 1 answer writes too |
//! | 3 | present position | 2 | read-only | 0..=48496 counts (0..360°) |
//! | 4 | target position | 2 | rw | 6062 (45°) ..= 42434 (315°) counts |
//! | 5 | motor enable | 1 | rw | 0 off, 1 on (writing 1 also clears a latched protection trip) |
//! | 6 | profile | 1 | rw | 0 linear, 1 quadratic, 2 cubic ([`crate::profile`]) |
//! | 7, 8, 9 | K_P, K_I, K_D | 4 | rw | f32, finite, ≥ 0 ([`crate::pid`] for units) |
//! | 10 | current | 4 | rw | f32 A; read: last measured current, write: limit, finite, > 0 |
//! | 11 | response delay | 1 | rw | 0..=255 in steps of 10 µs (0..2.55 ms) |
//! | 12 | measurement ratio | 1 | rw | 1..=255 position samples per current sample |
//! | 13 | protocol version | 1 | read-only | 1 thesis protocol, 2 with sync write/read ([`crate::protocol::ProtocolVersion`]) |
//! | 14 | temperature | 4 | read-only | f32 °C, the last temperature sample; NaN before the first |
//! | 15..=21 | calibration point 0..=6 | 4 | rw, staged | f32 ADC counts at the reference angle 45° + 45°·k, 0..=65535 |
//! | 22 | calibration commit | 1 | rw | write 1: apply the staged points and store them, 0: discard; reads 1 while staged points differ |
//! | 23 | position ADC | 2 | read-only | the last potentiometer sample, ADC counts |
//! | 24 | K_V | 4 | rw | f32 V·s/rad, finite, ≥ 0: velocity feed-forward ([`crate::pid`]); power-up 0 |
//! | 25 | K_F | 4 | rw | f32 V, finite, ≥ 0: friction feed-forward ([`crate::pid`]); power-up 0 |
//! | 26 | K_A | 4 | rw | f32 V·s²/rad, finite, ≥ 0: acceleration feed-forward ([`crate::limiter`]); power-up 0 |
//! | 27 | speed limit | 4 | rw | f32 rad/s, finite, ≥ 0: set-point speed limit ([`crate::limiter`]); 0 = none, power-up 0 |
//! | 28 | acceleration limit | 4 | rw | f32 rad/s², finite, ≥ 0: set-point acceleration limit ([`crate::limiter`]); 0 = none, power-up 0 |
//!
//! Registers 13 to 28 are this project's extensions (docs/PROTOCOL.md): a servo without
//! them (the thesis firmware) answers any access to them with error 3, like an unknown
//! register. Registers 15..=21 are staged: writing them changes nothing until 1 is written to
//! register 22, which builds the calibration spline through the seven points (error 3 and no
//! change if it is not strictly monotonic) and keeps it in the EEPROM.
//!
//! A read or write must use the register's exact size as its length; anything else (wrong
//! length, unknown register, a write to register 3, a value out of range) is rejected with
//! [`RegisterError`], which the firmware answers with error code 3 and no state change.
//!
//! [`RegisterValue`] is the typed value of one register. The firmware decodes writes with
//! [`RegisterValue::decode_write`]; the host builds requests with [`RegisterValue::encode`]
//! and decodes read responses with [`RegisterValue::decode_read`].

use core::fmt;

use crate::profile::ProfileKind;
use crate::protocol::Payload;

/// Position counts in one full turn: 48496 counts = 360° (register 3 spans 0..=48496).
pub const COUNTS_PER_TURN: u16 = 48496;
/// Largest present-position value (360°).
pub const POSITION_MAX: u16 = COUNTS_PER_TURN;
/// Smallest target position, 45°.
pub const TARGET_MIN: u16 = 6062;
/// Largest target position, 315°.
pub const TARGET_MAX: u16 = 42434;
/// Largest valid servo ID (`FE` is broadcast, `FF` is reserved).
pub const ID_MAX: u8 = 0xFD;
/// Unit of the response-delay register, in µs.
pub const RESPONSE_DELAY_UNIT_US: u32 = 10;

/// Converts position counts to an angle in radians (0..=48496 counts is 0..=2π).
pub fn counts_to_rad(counts: u16) -> f64 {
    f64::from(counts) * (core::f64::consts::TAU / f64::from(COUNTS_PER_TURN))
}

/// Converts an angle in radians to position counts, rounded and clamped to 0..=48496.
/// NaN maps to 0.
pub fn rad_to_counts(angle_rad: f64) -> u16 {
    let c = libm::round(angle_rad * (f64::from(COUNTS_PER_TURN) / core::f64::consts::TAU));
    if c >= f64::from(POSITION_MAX) {
        POSITION_MAX
    } else if c > 0.0 {
        c as u16
    } else {
        0
    }
}

/// Register numbers of table 2.5.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Register {
    /// 0: servo ID (persistent).
    Id = 0,
    /// 1: baud rate code (persistent).
    BaudRate = 1,
    /// 2: response mode.
    ResponseMode = 2,
    /// 3: present position (read-only).
    PresentPosition = 3,
    /// 4: target position.
    TargetPosition = 4,
    /// 5: motor enable.
    MotorEnable = 5,
    /// 6: motion profile.
    Profile = 6,
    /// 7: proportional gain.
    Kp = 7,
    /// 8: integral gain.
    Ki = 8,
    /// 9: derivative gain.
    Kd = 9,
    /// 10: current (read: measured; write: limit).
    Current = 10,
    /// 11: response delay.
    ResponseDelay = 11,
    /// 12: measurement ratio.
    MeasurementRatio = 12,
    /// 13: protocol version (read-only; this project's extension).
    ProtocolVersion = 13,
    /// 14: temperature, °C (read-only; this project's extension).
    Temperature = 14,
    /// 15: calibration point 0 (45°), ADC counts, staged (extension).
    Cal0 = 15,
    /// 16: calibration point 1 (90°).
    Cal1 = 16,
    /// 17: calibration point 2 (135°).
    Cal2 = 17,
    /// 18: calibration point 3 (180°).
    Cal3 = 18,
    /// 19: calibration point 4 (225°).
    Cal4 = 19,
    /// 20: calibration point 5 (270°).
    Cal5 = 20,
    /// 21: calibration point 6 (315°).
    Cal6 = 21,
    /// 22: calibration commit (extension).
    CalCommit = 22,
    /// 23: position ADC, the raw potentiometer sample (read-only; extension).
    PositionAdc = 23,
    /// 24: velocity feed-forward gain K_V, V·s/rad (extension).
    Kv = 24,
    /// 25: friction feed-forward K_F, V (extension).
    Kf = 25,
    /// 26: acceleration feed-forward K_A, V·s²/rad (extension).
    Ka = 26,
    /// 27: set-point speed limit, rad/s, 0 = none (extension).
    SpeedLimit = 27,
    /// 28: set-point acceleration limit, rad/s², 0 = none (extension).
    AccelLimit = 28,
}

/// Register number of calibration point 0; point `k` is `CAL_FIRST + k`.
pub const CAL_FIRST: u8 = 15;

impl Register {
    /// Every register, in number order.
    pub const ALL: [Self; 29] = [
        Self::Id,
        Self::BaudRate,
        Self::ResponseMode,
        Self::PresentPosition,
        Self::TargetPosition,
        Self::MotorEnable,
        Self::Profile,
        Self::Kp,
        Self::Ki,
        Self::Kd,
        Self::Current,
        Self::ResponseDelay,
        Self::MeasurementRatio,
        Self::ProtocolVersion,
        Self::Temperature,
        Self::Cal0,
        Self::Cal1,
        Self::Cal2,
        Self::Cal3,
        Self::Cal4,
        Self::Cal5,
        Self::Cal6,
        Self::CalCommit,
        Self::PositionAdc,
        Self::Kv,
        Self::Kf,
        Self::Ka,
        Self::SpeedLimit,
        Self::AccelLimit,
    ];

    /// The register with this number, `None` if there is none.
    pub const fn from_u8(number: u8) -> Option<Self> {
        match number {
            0 => Some(Self::Id),
            1 => Some(Self::BaudRate),
            2 => Some(Self::ResponseMode),
            3 => Some(Self::PresentPosition),
            4 => Some(Self::TargetPosition),
            5 => Some(Self::MotorEnable),
            6 => Some(Self::Profile),
            7 => Some(Self::Kp),
            8 => Some(Self::Ki),
            9 => Some(Self::Kd),
            10 => Some(Self::Current),
            11 => Some(Self::ResponseDelay),
            12 => Some(Self::MeasurementRatio),
            13 => Some(Self::ProtocolVersion),
            14 => Some(Self::Temperature),
            15 => Some(Self::Cal0),
            16 => Some(Self::Cal1),
            17 => Some(Self::Cal2),
            18 => Some(Self::Cal3),
            19 => Some(Self::Cal4),
            20 => Some(Self::Cal5),
            21 => Some(Self::Cal6),
            22 => Some(Self::CalCommit),
            23 => Some(Self::PositionAdc),
            24 => Some(Self::Kv),
            25 => Some(Self::Kf),
            26 => Some(Self::Ka),
            27 => Some(Self::SpeedLimit),
            28 => Some(Self::AccelLimit),
            _ => None,
        }
    }

    /// Size of the register on the wire, in bytes.
    pub const fn size(self) -> u8 {
        match self {
            Self::PresentPosition | Self::TargetPosition | Self::PositionAdc => 2,
            Self::Kp
            | Self::Ki
            | Self::Kd
            | Self::Kv
            | Self::Kf
            | Self::Ka
            | Self::SpeedLimit
            | Self::AccelLimit
            | Self::Current
            | Self::Temperature => 4,
            Self::Cal0
            | Self::Cal1
            | Self::Cal2
            | Self::Cal3
            | Self::Cal4
            | Self::Cal5
            | Self::Cal6 => 4,
            _ => 1,
        }
    }

    /// Whether the register can be written (all but registers 3, 13, 14 and 23).
    pub const fn is_writable(self) -> bool {
        !matches!(
            self,
            Self::PresentPosition | Self::ProtocolVersion | Self::Temperature | Self::PositionAdc
        )
    }

    /// Whether the register is this project's extension (13 and up): a thesis servo does
    /// not have it.
    pub const fn is_extension(self) -> bool {
        self as u8 >= Self::ProtocolVersion as u8
    }

    /// The calibration point (0..=6) of registers 15..=21.
    pub const fn calibration_point(self) -> Option<u8> {
        let n = self as u8;
        if n >= CAL_FIRST && n < CAL_FIRST + 7 {
            Some(n - CAL_FIRST)
        } else {
            None
        }
    }

    /// Whether the register is kept across power cycles (ID and baud rate; the calibration
    /// points once committed).
    pub const fn is_persistent(self) -> bool {
        matches!(self, Self::Id | Self::BaudRate) || self.calibration_point().is_some()
    }
}

/// UART baud rate, register 1 (thesis table 2.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
#[repr(u8)]
pub enum Baud {
    /// Code 0: 9600 bit/s, the factory setting.
    #[default]
    B9600 = 0,
    /// Code 1: 1 000 000 bit/s, what the robot runs.
    B1M = 1,
    /// Code 2: 2 000 000 bit/s.
    B2M = 2,
    /// Code 3: 57 600 bit/s.
    B57600 = 3,
    /// Code 4: 115 200 bit/s (the thesis prints 112500, a typo for the standard rate).
    B115200 = 4,
}

impl Baud {
    /// The baud rate for a register code, `None` for codes above 4.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::B9600),
            1 => Some(Self::B1M),
            2 => Some(Self::B2M),
            3 => Some(Self::B57600),
            4 => Some(Self::B115200),
            _ => None,
        }
    }

    /// The register code.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// Bits per second.
    pub const fn bits_per_second(self) -> u32 {
        match self {
            Self::B9600 => 9_600,
            Self::B1M => 1_000_000,
            Self::B2M => 2_000_000,
            Self::B57600 => 57_600,
            Self::B115200 => 115_200,
        }
    }

    /// Time `len` bytes take on the wire (10 bits a byte), in µs, rounded up.
    pub fn frame_time_us(self, len: usize) -> u64 {
        crate::protocol::frame_time_us(len, self.bits_per_second())
    }
}

/// Response mode, register 2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum ResponseMode {
    /// 0: answer reads only (writes are silent, also when rejected).
    #[default]
    ReadsOnly = 0,
    /// 1: answer every request addressed to this servo (never broadcasts).
    Always = 1,
}

/// Error of decoding a register access; the firmware answers it with error code 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum RegisterError {
    /// No register has this number.
    UnknownRegister(u8),
    /// The request's length differs from the register's size.
    WrongLength {
        /// The register.
        register: Register,
        /// Its size.
        expected: u8,
        /// The request's length.
        found: u8,
    },
    /// The register cannot be written (register 3).
    ReadOnly(Register),
    /// The value is outside the register's range, or a float is not finite.
    OutOfRange(Register),
}

impl fmt::Display for RegisterError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::UnknownRegister(n) => write!(f, "unknown register {n}"),
            Self::WrongLength {
                register,
                expected,
                found,
            } => write!(
                f,
                "register {} ({register:?}) has {expected} bytes, request has {found}",
                *register as u8
            ),
            Self::ReadOnly(r) => write!(f, "register {} ({r:?}) is read-only", *r as u8),
            Self::OutOfRange(r) => {
                write!(f, "value out of range for register {} ({r:?})", *r as u8)
            }
        }
    }
}

impl core::error::Error for RegisterError {}

/// The typed value of one register.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RegisterValue {
    /// Register 0: servo ID, 0..=253.
    Id(u8),
    /// Register 1: baud rate.
    BaudRate(Baud),
    /// Register 2: response mode.
    ResponseMode(ResponseMode),
    /// Register 3: present position, counts 0..=48496 (read-only).
    PresentPosition(u16),
    /// Register 4: target position, counts 6062..=42434.
    TargetPosition(u16),
    /// Register 5: motor enable.
    MotorEnable(bool),
    /// Register 6: motion profile.
    Profile(ProfileKind),
    /// Register 7: K_P (V/V, see [`crate::pid`]).
    Kp(f32),
    /// Register 8: K_I (1/s).
    Ki(f32),
    /// Register 9: K_D (s).
    Kd(f32),
    /// Register 10: current in A (read: measured, write: protection limit).
    Current(f32),
    /// Register 11: response delay in units of 10 µs.
    ResponseDelay(u8),
    /// Register 12: position samples per current sample, 1..=255.
    MeasurementRatio(u8),
    /// Register 13: protocol version, 1 or 2 ([`crate::protocol::ProtocolVersion`]); kept
    /// as the raw value so that a host can report a version it does not know.
    ProtocolVersion(u8),
    /// Register 14: temperature, °C; `None` when the servo has no sample yet (NaN on the
    /// wire; read-only).
    Temperature(Option<f32>),
    /// Registers 15..=21: calibration point `point` (0..=6, reference angle 45° + 45°·point),
    /// ADC counts, finite, 0..=65535.
    Calibration {
        /// The point, 0..=6.
        point: u8,
        /// ADC counts at its reference angle.
        adc: f32,
    },
    /// Register 22: write 1 apply and store the staged points, 0 discard them; reads 1
    /// while staged points differ from the calibration in use.
    CalCommit(u8),
    /// Register 23: the last potentiometer sample, ADC counts (read-only).
    PositionAdc(u16),
    /// Register 24: velocity feed-forward K_V, V·s/rad (see [`crate::pid`]).
    Kv(f32),
    /// Register 25: friction feed-forward K_F, V (see [`crate::pid`]).
    Kf(f32),
    /// Register 26: acceleration feed-forward K_A, V·s²/rad (see [`crate::limiter`]).
    Ka(f32),
    /// Register 27: set-point speed limit, rad/s, 0 = none (see [`crate::limiter`]).
    SpeedLimit(f32),
    /// Register 28: set-point acceleration limit, rad/s², 0 = none (see [`crate::limiter`]).
    AccelLimit(f32),
}

fn u8_of(data: &[u8]) -> u8 {
    data.first().copied().unwrap_or(0)
}

fn u16_of(data: &[u8]) -> u16 {
    match data {
        [a, b, ..] => u16::from_le_bytes([*a, *b]),
        _ => 0,
    }
}

fn f32_of(data: &[u8]) -> f32 {
    match data {
        [a, b, c, d, ..] => f32::from_le_bytes([*a, *b, *c, *d]),
        _ => 0.0,
    }
}

impl RegisterValue {
    /// The register this value belongs to.
    pub const fn register(&self) -> Register {
        match self {
            Self::Id(_) => Register::Id,
            Self::BaudRate(_) => Register::BaudRate,
            Self::ResponseMode(_) => Register::ResponseMode,
            Self::PresentPosition(_) => Register::PresentPosition,
            Self::TargetPosition(_) => Register::TargetPosition,
            Self::MotorEnable(_) => Register::MotorEnable,
            Self::Profile(_) => Register::Profile,
            Self::Kp(_) => Register::Kp,
            Self::Ki(_) => Register::Ki,
            Self::Kd(_) => Register::Kd,
            Self::Current(_) => Register::Current,
            Self::ResponseDelay(_) => Register::ResponseDelay,
            Self::MeasurementRatio(_) => Register::MeasurementRatio,
            Self::ProtocolVersion(_) => Register::ProtocolVersion,
            Self::Temperature(_) => Register::Temperature,
            Self::Calibration { point, .. } => match point {
                0 => Register::Cal0,
                1 => Register::Cal1,
                2 => Register::Cal2,
                3 => Register::Cal3,
                4 => Register::Cal4,
                5 => Register::Cal5,
                _ => Register::Cal6,
            },
            Self::CalCommit(_) => Register::CalCommit,
            Self::PositionAdc(_) => Register::PositionAdc,
            Self::Kv(_) => Register::Kv,
            Self::Kf(_) => Register::Kf,
            Self::Ka(_) => Register::Ka,
            Self::SpeedLimit(_) => Register::SpeedLimit,
            Self::AccelLimit(_) => Register::AccelLimit,
        }
    }

    /// The wire encoding (register size bytes, little-endian).
    pub fn encode(&self) -> Payload {
        match *self {
            Self::Id(v)
            | Self::ResponseDelay(v)
            | Self::MeasurementRatio(v)
            | Self::ProtocolVersion(v) => Payload::from_u8(v),
            Self::BaudRate(b) => Payload::from_u8(b.code()),
            Self::ResponseMode(m) => Payload::from_u8(m as u8),
            Self::PresentPosition(v) | Self::TargetPosition(v) => Payload::from_u16(v),
            Self::MotorEnable(on) => Payload::from_u8(u8::from(on)),
            Self::Profile(p) => Payload::from_u8(p as u8),
            Self::Kp(v)
            | Self::Ki(v)
            | Self::Kd(v)
            | Self::Kv(v)
            | Self::Kf(v)
            | Self::Ka(v)
            | Self::SpeedLimit(v)
            | Self::AccelLimit(v)
            | Self::Current(v) => Payload::from_f32(v),
            Self::Temperature(t) => Payload::from_f32(t.unwrap_or(f32::NAN)),
            Self::Calibration { adc, .. } => Payload::from_f32(adc),
            Self::CalCommit(v) => Payload::from_u8(v),
            Self::PositionAdc(v) => Payload::from_u16(v),
        }
    }

    /// Decodes and validates a write request's data for register number `register`.
    ///
    /// # Errors
    /// [`RegisterError::UnknownRegister`], [`RegisterError::ReadOnly`],
    /// [`RegisterError::WrongLength`], [`RegisterError::OutOfRange`].
    pub fn decode_write(register: u8, data: &[u8]) -> Result<Self, RegisterError> {
        let reg = Register::from_u8(register).ok_or(RegisterError::UnknownRegister(register))?;
        if !reg.is_writable() {
            return Err(RegisterError::ReadOnly(reg));
        }
        check_len(reg, data.len())?;
        let out = RegisterError::OutOfRange(reg);
        let gain = |v: f32| {
            if v.is_finite() && v >= 0.0 {
                Ok(v)
            } else {
                Err(out)
            }
        };
        Ok(match reg {
            Register::Id => match u8_of(data) {
                id @ 0..=ID_MAX => Self::Id(id),
                _ => return Err(out),
            },
            Register::BaudRate => Self::BaudRate(Baud::from_code(u8_of(data)).ok_or(out)?),
            Register::ResponseMode => Self::ResponseMode(match u8_of(data) {
                0 => ResponseMode::ReadsOnly,
                1 => ResponseMode::Always,
                _ => return Err(out),
            }),
            Register::PresentPosition
            | Register::ProtocolVersion
            | Register::Temperature
            | Register::PositionAdc => return Err(RegisterError::ReadOnly(reg)),
            Register::Cal0
            | Register::Cal1
            | Register::Cal2
            | Register::Cal3
            | Register::Cal4
            | Register::Cal5
            | Register::Cal6 => Self::Calibration {
                point: reg.calibration_point().unwrap_or(0),
                adc: cal_adc(f32_of(data)).ok_or(out)?,
            },
            Register::CalCommit => match u8_of(data) {
                v @ (0 | 1) => Self::CalCommit(v),
                _ => return Err(out),
            },
            Register::TargetPosition => match u16_of(data) {
                t @ TARGET_MIN..=TARGET_MAX => Self::TargetPosition(t),
                _ => return Err(out),
            },
            Register::MotorEnable => Self::MotorEnable(match u8_of(data) {
                0 => false,
                1 => true,
                _ => return Err(out),
            }),
            Register::Profile => Self::Profile(ProfileKind::from_u8(u8_of(data)).ok_or(out)?),
            Register::Kp => Self::Kp(gain(f32_of(data))?),
            Register::Ki => Self::Ki(gain(f32_of(data))?),
            Register::Kd => Self::Kd(gain(f32_of(data))?),
            Register::Kv => Self::Kv(gain(f32_of(data))?),
            Register::Kf => Self::Kf(gain(f32_of(data))?),
            Register::Ka => Self::Ka(gain(f32_of(data))?),
            Register::SpeedLimit => Self::SpeedLimit(gain(f32_of(data))?),
            Register::AccelLimit => Self::AccelLimit(gain(f32_of(data))?),
            Register::Current => match f32_of(data) {
                v if v.is_finite() && v > 0.0 => Self::Current(v),
                _ => return Err(out),
            },
            Register::ResponseDelay => Self::ResponseDelay(u8_of(data)),
            Register::MeasurementRatio => match u8_of(data) {
                0 => return Err(out),
                r => Self::MeasurementRatio(r),
            },
        })
    }

    /// Decodes a read response's data for `register` (the host side). Values are checked
    /// against what a servo can report: codes must be known, floats finite, positions in
    /// 0..=48496.
    ///
    /// # Errors
    /// [`RegisterError::WrongLength`], [`RegisterError::OutOfRange`].
    pub fn decode_read(register: Register, data: &[u8]) -> Result<Self, RegisterError> {
        check_len(register, data.len())?;
        let out = RegisterError::OutOfRange(register);
        let finite = |v: f32| if v.is_finite() { Ok(v) } else { Err(out) };
        Ok(match register {
            Register::Id => Self::Id(u8_of(data)),
            Register::BaudRate => Self::BaudRate(Baud::from_code(u8_of(data)).ok_or(out)?),
            Register::ResponseMode => Self::ResponseMode(match u8_of(data) {
                0 => ResponseMode::ReadsOnly,
                1 => ResponseMode::Always,
                _ => return Err(out),
            }),
            Register::PresentPosition => match u16_of(data) {
                p @ 0..=POSITION_MAX => Self::PresentPosition(p),
                _ => return Err(out),
            },
            Register::TargetPosition => Self::TargetPosition(u16_of(data)),
            Register::MotorEnable => Self::MotorEnable(match u8_of(data) {
                0 => false,
                1 => true,
                _ => return Err(out),
            }),
            Register::Profile => Self::Profile(ProfileKind::from_u8(u8_of(data)).ok_or(out)?),
            Register::Kp => Self::Kp(finite(f32_of(data))?),
            Register::Ki => Self::Ki(finite(f32_of(data))?),
            Register::Kd => Self::Kd(finite(f32_of(data))?),
            Register::Kv => Self::Kv(finite(f32_of(data))?),
            Register::Kf => Self::Kf(finite(f32_of(data))?),
            Register::Ka => Self::Ka(finite(f32_of(data))?),
            Register::SpeedLimit => Self::SpeedLimit(finite(f32_of(data))?),
            Register::AccelLimit => Self::AccelLimit(finite(f32_of(data))?),
            Register::Current => Self::Current(finite(f32_of(data))?),
            Register::ResponseDelay => Self::ResponseDelay(u8_of(data)),
            Register::MeasurementRatio => Self::MeasurementRatio(u8_of(data)),
            Register::ProtocolVersion => match u8_of(data) {
                0 => return Err(out),
                v => Self::ProtocolVersion(v),
            },
            // NaN: no sample yet; an infinity is no temperature.
            Register::Temperature => match f32_of(data) {
                v if v.is_nan() => Self::Temperature(None),
                v if v.is_infinite() => return Err(out),
                v => Self::Temperature(Some(v)),
            },
            Register::Cal0
            | Register::Cal1
            | Register::Cal2
            | Register::Cal3
            | Register::Cal4
            | Register::Cal5
            | Register::Cal6 => Self::Calibration {
                point: register.calibration_point().unwrap_or(0),
                adc: cal_adc(f32_of(data)).ok_or(out)?,
            },
            Register::CalCommit => Self::CalCommit(u8_of(data)),
            Register::PositionAdc => Self::PositionAdc(u16_of(data)),
        })
    }
}

/// A calibration point's ADC value if it is one (finite, 0..=65535).
fn cal_adc(v: f32) -> Option<f32> {
    (v.is_finite() && (0.0..=65535.0).contains(&v)).then_some(v)
}

fn check_len(register: Register, len: usize) -> Result<(), RegisterError> {
    let expected = register.size();
    if len == usize::from(expected) {
        Ok(())
    } else {
        Err(RegisterError::WrongLength {
            register,
            expected,
            found: len.min(255) as u8,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn w(reg: u8, data: &[u8]) -> Result<RegisterValue, RegisterError> {
        RegisterValue::decode_write(reg, data)
    }

    #[test]
    fn sizes_and_access() {
        let sizes: std::vec::Vec<u8> = Register::ALL.iter().map(|r| r.size()).collect();
        assert_eq!(
            sizes,
            [
                1, 1, 1, 2, 2, 1, 1, 4, 4, 4, 4, 1, 1, 1, 4, 4, 4, 4, 4, 4, 4, 4, 1, 2, 4, 4, 4, 4,
                4
            ]
        );
        for (n, r) in Register::ALL.iter().enumerate() {
            assert_eq!(Register::from_u8(n as u8), Some(*r));
            assert_eq!(r.is_writable(), !matches!(n, 3 | 13 | 14 | 23));
            assert_eq!(r.is_persistent(), n < 2 || (15..=21).contains(&n));
            assert_eq!(r.is_extension(), n >= 13);
        }
        assert_eq!(Register::from_u8(29), None);
    }

    #[test]
    fn write_rules() {
        use RegisterError::*;
        assert_eq!(w(29, &[0]), Err(UnknownRegister(29)));
        assert_eq!(
            w(27, &7.0f32.to_le_bytes()),
            Ok(RegisterValue::SpeedLimit(7.0))
        );
        assert_eq!(
            w(28, &f32::NAN.to_le_bytes()),
            Err(OutOfRange(Register::AccelLimit))
        );
        assert_eq!(w(26, &0.02f32.to_le_bytes()), Ok(RegisterValue::Ka(0.02)));
        assert_eq!(w(24, &0.7f32.to_le_bytes()), Ok(RegisterValue::Kv(0.7)));
        assert_eq!(
            w(25, &(-0.1f32).to_le_bytes()),
            Err(OutOfRange(Register::Kf))
        );
        assert_eq!(
            w(17, &1234.5f32.to_le_bytes()),
            Ok(RegisterValue::Calibration {
                point: 2,
                adc: 1234.5
            })
        );
        assert_eq!(
            w(17, &(-1.0f32).to_le_bytes()),
            Err(OutOfRange(Register::Cal2))
        );
        assert_eq!(w(22, &[1]), Ok(RegisterValue::CalCommit(1)));
        assert_eq!(w(22, &[2]), Err(OutOfRange(Register::CalCommit)));
        assert_eq!(w(23, &[0, 0]), Err(ReadOnly(Register::PositionAdc)));
        assert_eq!(
            w(14, &20.0f32.to_le_bytes()),
            Err(ReadOnly(Register::Temperature))
        );
        assert_eq!(w(13, &[2]), Err(ReadOnly(Register::ProtocolVersion)));
        assert_eq!(w(3, &[0, 0]), Err(ReadOnly(Register::PresentPosition)));
        assert_eq!(
            w(4, &[0x10]),
            Err(WrongLength {
                register: Register::TargetPosition,
                expected: 2,
                found: 1
            })
        );
        assert_eq!(w(0, &[253]), Ok(RegisterValue::Id(253)));
        assert_eq!(w(0, &[0xFE]), Err(OutOfRange(Register::Id)));
        assert_eq!(w(1, &[4]), Ok(RegisterValue::BaudRate(Baud::B115200)));
        assert_eq!(w(1, &[5]), Err(OutOfRange(Register::BaudRate)));
        assert_eq!(w(2, &[2]), Err(OutOfRange(Register::ResponseMode)));
        assert_eq!(
            w(4, &TARGET_MIN.to_le_bytes()),
            Ok(RegisterValue::TargetPosition(6062))
        );
        assert_eq!(
            w(4, &TARGET_MAX.to_le_bytes()),
            Ok(RegisterValue::TargetPosition(42434))
        );
        assert_eq!(
            w(4, &6061u16.to_le_bytes()),
            Err(OutOfRange(Register::TargetPosition))
        );
        assert_eq!(
            w(4, &42435u16.to_le_bytes()),
            Err(OutOfRange(Register::TargetPosition))
        );
        assert_eq!(w(5, &[2]), Err(OutOfRange(Register::MotorEnable)));
        assert_eq!(w(6, &[2]), Ok(RegisterValue::Profile(ProfileKind::Cubic)));
        assert_eq!(w(6, &[3]), Err(OutOfRange(Register::Profile)));
        assert_eq!(w(7, &0.0f32.to_le_bytes()), Ok(RegisterValue::Kp(0.0)));
        for bad in [-0.5f32, f32::NAN, f32::INFINITY] {
            assert_eq!(w(8, &bad.to_le_bytes()), Err(OutOfRange(Register::Ki)));
        }
        assert_eq!(
            w(10, &0.0f32.to_le_bytes()),
            Err(OutOfRange(Register::Current))
        );
        assert_eq!(
            w(10, &1.5f32.to_le_bytes()),
            Ok(RegisterValue::Current(1.5))
        );
        assert_eq!(w(11, &[255]), Ok(RegisterValue::ResponseDelay(255)));
        assert_eq!(w(12, &[0]), Err(OutOfRange(Register::MeasurementRatio)));
    }

    #[test]
    fn encode_decode_roundtrip() {
        let values = [
            RegisterValue::Id(7),
            RegisterValue::BaudRate(Baud::B1M),
            RegisterValue::ResponseMode(ResponseMode::Always),
            RegisterValue::PresentPosition(48496),
            RegisterValue::TargetPosition(24248),
            RegisterValue::MotorEnable(true),
            RegisterValue::Profile(ProfileKind::Quadratic),
            RegisterValue::Kp(4.0),
            RegisterValue::Ki(1e-4),
            RegisterValue::Kd(0.01),
            RegisterValue::Current(-0.75),
            RegisterValue::ResponseDelay(20),
            RegisterValue::MeasurementRatio(50),
            RegisterValue::ProtocolVersion(2),
            RegisterValue::Temperature(Some(41.5)),
            RegisterValue::Temperature(None),
            RegisterValue::Calibration {
                point: 6,
                adc: 3889.25,
            },
            RegisterValue::CalCommit(1),
            RegisterValue::PositionAdc(2047),
        ];
        for v in values {
            let p = v.encode();
            assert_eq!(p.len(), usize::from(v.register().size()));
            assert_eq!(
                RegisterValue::decode_read(v.register(), p.as_slice()),
                Ok(v)
            );
        }
        assert!(
            RegisterValue::decode_read(Register::PresentPosition, &48497u16.to_le_bytes()).is_err()
        );
        assert!(RegisterValue::decode_read(Register::Current, &f32::NAN.to_le_bytes()).is_err());
        assert!(RegisterValue::decode_read(Register::ProtocolVersion, &[0]).is_err());
        assert_eq!(
            RegisterValue::decode_read(Register::ProtocolVersion, &[3]),
            Ok(RegisterValue::ProtocolVersion(3))
        );
    }

    #[test]
    fn angle_conversions() {
        assert_eq!(rad_to_counts(counts_to_rad(TARGET_MIN)), TARGET_MIN);
        assert_eq!(rad_to_counts(core::f64::consts::PI), 24248);
        assert_eq!(rad_to_counts(-1.0), 0);
        assert_eq!(rad_to_counts(100.0), POSITION_MAX);
        assert_eq!(rad_to_counts(f64::NAN), 0);
        assert!((counts_to_rad(TARGET_MAX) - 315f64.to_radians()).abs() < 1e-12);
        assert_eq!(Baud::B1M.frame_time_us(12), 120);
        assert_eq!(Baud::from_code(4).map(Baud::bits_per_second), Some(115_200));
    }
}
