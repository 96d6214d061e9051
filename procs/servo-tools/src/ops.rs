//! What the tools do with a servo: typed reads and writes, verified EEPROM changes, the bus
//! scan, a move, a monitor sample, and one step of the ID assignment. Each takes a
//! [`ServoLink`] and returns typed results; the command line ([`crate::cli`]) only prints.

use core::fmt;

use servo_fw::protocol::Request;
use servo_fw::registers::{Baud, Register, RegisterError, RegisterValue};
use servo_fw::{ErrorCode, ProfileKind};

use crate::exchange::{error_code_text, Answer, ExchangeError};
use crate::link::{LinkError, ServoLink};
use crate::regs;

/// Why an operation failed.
#[derive(Debug)]
#[non_exhaustive]
pub enum ToolError {
    /// The port.
    Link(LinkError),
    /// The exchange (no echo, collision, no answer, damaged answer).
    Exchange(ExchangeError),
    /// The servo answered with an error code (1 CRC error, 2 protection tripped, 3 invalid
    /// request).
    Servo {
        /// The servo.
        id: u8,
        /// The register asked.
        register: u8,
        /// Its error code.
        code: ErrorCode,
    },
    /// The answer's data is not a valid value of the register.
    Decode {
        /// The servo.
        id: u8,
        /// Why.
        error: RegisterError,
    },
    /// A value read back differs from the value written.
    Verify {
        /// The servo (at its new ID for an ID change).
        id: u8,
        /// Written.
        wrote: RegisterValue,
        /// Read back (`None`: no answer).
        read: Option<RegisterValue>,
    },
    /// A request the tool refuses before sending (e.g. an ID that is taken).
    Refused(String),
}

impl fmt::Display for ToolError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Link(e) => write!(f, "{e}"),
            Self::Exchange(e) => write!(f, "{e}"),
            Self::Servo { id, register, code } => write!(
                f,
                "servo {id}, register {register}: error {}: {}",
                *code as u8,
                error_code_text(*code)
            ),
            Self::Decode { id, error } => write!(f, "servo {id} sent a bad value: {error}"),
            Self::Verify { id, wrote, read } => match read {
                Some(r) => write!(
                    f,
                    "servo {id}: wrote {} but reads back {}",
                    regs::show(wrote),
                    regs::show(r)
                ),
                None => write!(
                    f,
                    "servo {id}: wrote {} but it does not answer to read it back",
                    regs::show(wrote)
                ),
            },
            Self::Refused(why) => f.write_str(why),
        }
    }
}

impl std::error::Error for ToolError {}

impl From<LinkError> for ToolError {
    fn from(e: LinkError) -> Self {
        Self::Link(e)
    }
}

impl From<ExchangeError> for ToolError {
    fn from(e: ExchangeError) -> Self {
        Self::Exchange(e)
    }
}

/// A register value read from a servo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// The value.
    pub value: RegisterValue,
    /// The answer carried error 2: a protection trip is latched (the value is still valid).
    pub tripped: bool,
}

/// Reads `reg` of servo `id`.
///
/// # Errors
/// [`ToolError`]: no answer, damaged answer, error codes 1 and 3, a bad value.
pub fn read(link: &mut ServoLink, id: u8, reg: Register) -> Result<Reading, ToolError> {
    let r = link
        .request(Request::read(id, reg as u8, reg.size()), Answer::Required)??
        .ok_or(ExchangeError::NoAnswer { id })?;
    let tripped = match r.error {
        ErrorCode::None => false,
        ErrorCode::Protection => true,
        code => {
            return Err(ToolError::Servo {
                id,
                register: reg as u8,
                code,
            })
        }
    };
    let value = RegisterValue::decode_read(reg, r.data.as_slice())
        .map_err(|error| ToolError::Decode { id, error })?;
    Ok(Reading { value, tripped })
}

/// Writes `value` to servo `id` (an answer is taken if the servo is in response mode 1).
/// Returns whether the answer reported a latched protection trip.
///
/// # Errors
/// [`ToolError`]: collisions, a damaged answer, error codes 1 and 3.
pub fn write(link: &mut ServoLink, id: u8, value: RegisterValue) -> Result<bool, ToolError> {
    let reg = value.register() as u8;
    match link.request(Request::write(id, reg, value.encode()), Answer::Optional)?? {
        None => Ok(false),
        Some(r) => match r.error {
            ErrorCode::None => Ok(false),
            ErrorCode::Protection => Ok(true),
            code => Err(ToolError::Servo {
                id,
                register: reg,
                code,
            }),
        },
    }
}

/// Writes `value` and reads the register back; they must agree. A write the servo lost
/// (it was busy; in response mode 0 nothing tells) is sent once more.
///
/// # Errors
/// As [`write`] and [`read`], and [`ToolError::Verify`].
pub fn write_verified(
    link: &mut ServoLink,
    id: u8,
    value: RegisterValue,
) -> Result<Reading, ToolError> {
    write(link, id, value)?;
    let mut back = read(link, id, value.register())?;
    if back.value != value {
        write(link, id, value)?;
        back = read(link, id, value.register())?;
    }
    if back.value == value {
        Ok(back)
    } else {
        Err(ToolError::Verify {
            id,
            wrote: value,
            read: Some(back.value),
        })
    }
}

/// Changes a servo's ID (kept in its EEPROM) and checks it answers to the new one.
///
/// # Errors
/// [`ToolError::Refused`] when `new` is not a servo ID or already answers (a second servo
/// with that ID would make both unusable), the errors of [`write`], and
/// [`ToolError::Verify`] when the servo does not answer to `new` afterwards.
pub fn set_id(link: &mut ServoLink, old: u8, new: u8) -> Result<(), ToolError> {
    if new > servo_fw::registers::ID_MAX {
        return Err(ToolError::Refused(format!(
            "{new} is not a servo ID (0..={})",
            servo_fw::registers::ID_MAX
        )));
    }
    if old == new {
        read(link, old, Register::Id)?;
        return Ok(());
    }
    read(link, old, Register::Id)?;
    match read(link, new, Register::Id) {
        Err(ToolError::Exchange(ExchangeError::NoAnswer { .. })) => {}
        Ok(_) | Err(_) => {
            return Err(ToolError::Refused(format!(
                "ID {new} is taken: a servo answers to it at {} bit/s",
                link.baud()
            )))
        }
    }
    write(link, old, RegisterValue::Id(new))?;
    match read(link, new, Register::Id) {
        Ok(r) if r.value == RegisterValue::Id(new) => Ok(()),
        Ok(r) => Err(ToolError::Verify {
            id: new,
            wrote: RegisterValue::Id(new),
            read: Some(r.value),
        }),
        Err(ToolError::Exchange(ExchangeError::NoAnswer { .. })) => Err(ToolError::Verify {
            id: new,
            wrote: RegisterValue::Id(new),
            read: None,
        }),
        Err(e) => Err(e),
    }
}

/// Changes a servo's baud rate (kept in its EEPROM), moves the line to it and checks the
/// servo answers there. If it does not, the line goes back to the old speed.
///
/// # Errors
/// As [`write`], [`ToolError::Verify`].
pub fn set_baud(link: &mut ServoLink, id: u8, baud: Baud) -> Result<(), ToolError> {
    let old = link.baud();
    read(link, id, Register::Id)?;
    let value = RegisterValue::BaudRate(baud);
    write(link, id, value)?;
    link.set_baud(baud.bits_per_second())?;
    match read(link, id, Register::BaudRate) {
        Ok(r) if r.value == value => Ok(()),
        other => {
            link.set_baud(old)?;
            Err(match other {
                Ok(r) => ToolError::Verify {
                    id,
                    wrote: value,
                    read: Some(r.value),
                },
                Err(ToolError::Exchange(ExchangeError::NoAnswer { .. })) => ToolError::Verify {
                    id,
                    wrote: value,
                    read: None,
                },
                Err(e) => e,
            })
        }
    }
}

/// Every register of a servo, read one by one (registers a servo does not have, such as 13
/// and 14 on a thesis servo, come back as error 3).
pub fn info(link: &mut ServoLink, id: u8) -> Vec<(Register, Result<Reading, ToolError>)> {
    Register::ALL
        .into_iter()
        .map(|r| (r, read(link, id, r)))
        .collect()
}

/// A servo found by a scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Found {
    /// Its ID.
    pub id: u8,
    /// The baud rate it answered at, bit/s.
    pub baud: u32,
    /// Its protocol version (register 13; 1 when it does not have the register).
    pub protocol: u8,
    /// Its present position, degrees.
    pub position_deg: Option<f64>,
    /// A protection trip is latched.
    pub tripped: bool,
}

/// What a scan found.
#[derive(Debug, Default)]
pub struct ScanReport {
    /// Servos that answered.
    pub found: Vec<Found>,
    /// IDs where something answered but not validly (baud rate, ID, error).
    pub errors: Vec<(u32, u8, ToolError)>,
}

/// Asks every ID in `ids` at every baud rate in `bauds` (register 0), then reads the
/// protocol version and the position of those that answer. `progress` is called for each
/// servo found and each error.
///
/// # Errors
/// Only port failures; servos that fail are in [`ScanReport::errors`].
pub fn scan(
    link: &mut ServoLink,
    bauds: &[u32],
    ids: &[u8],
    mut progress: impl FnMut(&ScanEvent<'_>),
) -> Result<ScanReport, LinkError> {
    let mut report = ScanReport::default();
    for &baud in bauds {
        link.set_baud(baud)?;
        progress(&ScanEvent::Baud(baud));
        for &id in ids {
            match read(link, id, Register::Id) {
                Ok(r) => {
                    let protocol = match read(link, id, Register::ProtocolVersion) {
                        Ok(Reading {
                            value: RegisterValue::ProtocolVersion(v),
                            ..
                        }) => v,
                        _ => 1,
                    };
                    let position_deg = match read(link, id, Register::PresentPosition) {
                        Ok(Reading {
                            value: RegisterValue::PresentPosition(c),
                            ..
                        }) => Some(regs::counts_to_deg(c)),
                        _ => None,
                    };
                    let f = Found {
                        id,
                        baud,
                        protocol,
                        position_deg,
                        tripped: r.tripped,
                    };
                    progress(&ScanEvent::Found(&f));
                    report.found.push(f);
                }
                Err(ToolError::Exchange(ExchangeError::NoAnswer { .. })) => {}
                Err(ToolError::Link(e)) => return Err(e),
                Err(e) => {
                    progress(&ScanEvent::Error(baud, id, &e));
                    report.errors.push((baud, id, e));
                }
            }
        }
    }
    Ok(report)
}

/// What a scan reports as it goes.
#[derive(Debug)]
pub enum ScanEvent<'a> {
    /// Starting at this baud rate.
    Baud(u32),
    /// A servo answered.
    Found(&'a Found),
    /// Something answered an ID, not validly.
    Error(u32, u8, &'a ToolError),
}

/// Switches the motor on, sets the profile if given, and writes the target (degrees).
///
/// # Errors
/// [`ToolError::Refused`] for an angle outside 45°..315°, and the errors of [`write`].
pub fn start_move(
    link: &mut ServoLink,
    id: u8,
    deg: f64,
    profile: Option<ProfileKind>,
) -> Result<RegisterValue, ToolError> {
    let target = regs::parse_value(Register::TargetPosition, &format!("{deg}deg"))
        .map_err(ToolError::Refused)?;
    if let Some(p) = profile {
        write(link, id, RegisterValue::Profile(p))?;
    }
    write(link, id, RegisterValue::MotorEnable(true))?;
    write(link, id, target)?;
    Ok(target)
}

/// One sample of a servo for `monitor`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Present position, degrees.
    pub position_deg: f64,
    /// Target, degrees.
    pub target_deg: f64,
    /// Measured current, A.
    pub current_a: f32,
    /// Temperature, °C (NaN: no sample, or a servo without register 14).
    pub temperature_c: f32,
    /// A protection trip is latched.
    pub tripped: bool,
}

/// Reads position, target, current and temperature of one servo.
///
/// # Errors
/// As [`read`] (a servo without register 14 gives NaN for the temperature, no error).
pub fn sample(link: &mut ServoLink, id: u8) -> Result<Sample, ToolError> {
    let pos = read(link, id, Register::PresentPosition)?;
    let target = read(link, id, Register::TargetPosition)?;
    let cur = read(link, id, Register::Current)?;
    let temperature_c = match read(link, id, Register::Temperature) {
        Ok(Reading {
            value: RegisterValue::Temperature(t),
            ..
        }) => t.unwrap_or(f32::NAN),
        Err(ToolError::Servo {
            code: ErrorCode::InvalidRequest,
            ..
        }) => f32::NAN,
        Ok(_) => f32::NAN,
        Err(e) => return Err(e),
    };
    let deg = |v| match v {
        RegisterValue::PresentPosition(c) | RegisterValue::TargetPosition(c) => {
            regs::counts_to_deg(c)
        }
        _ => f64::NAN,
    };
    let current_a = match cur.value {
        RegisterValue::Current(a) => a,
        _ => f32::NAN,
    };
    Ok(Sample {
        position_deg: deg(pos.value),
        target_deg: deg(target.value),
        current_a,
        temperature_c,
        tripped: pos.tripped || cur.tripped,
    })
}

/// The baud rates a servo can run at, factory speed first.
pub const ALL_BAUDS: [u32; 5] = [9_600, 1_000_000, 115_200, 57_600, 2_000_000];

/// One step of `assign-ids`: with exactly one servo on the line, finds it (any ID, any baud
/// rate in `bauds`), gives it `target_id` and `target_baud` and checks both. Returns what it
/// was found as.
///
/// # Errors
/// [`ToolError::Refused`] when no servo or more than one answers, and the errors of
/// [`set_id`] and [`set_baud`].
pub fn assign_one(
    link: &mut ServoLink,
    target_id: u8,
    target_baud: Baud,
    bauds: &[u32],
    ids: &[u8],
) -> Result<Found, ToolError> {
    let report = scan(link, bauds, ids, |_| {})?;
    if let Some((baud, id, e)) = report.errors.first() {
        return Err(ToolError::Refused(format!(
            "the line is not clean at {baud} bit/s, ID {id}: {e} (is more than one servo \
             connected?)"
        )));
    }
    let found = match report.found.as_slice() {
        [] => {
            return Err(ToolError::Refused(
                "no servo answers at any baud rate: check power and wiring".into(),
            ))
        }
        [one] => *one,
        many => {
            let list: Vec<String> = many
                .iter()
                .map(|f| format!("ID {} at {} bit/s", f.id, f.baud))
                .collect();
            return Err(ToolError::Refused(format!(
                "{} servos answer ({}): connect only the one to set up",
                many.len(),
                list.join(", ")
            )));
        }
    };
    link.set_baud(found.baud)?;
    if found.id != target_id {
        set_id(link, found.id, target_id)?;
    }
    if found.baud != target_baud.bits_per_second() {
        set_baud(link, target_id, target_baud)?;
    }
    link.set_baud(target_baud.bits_per_second())?;
    Ok(found)
}
