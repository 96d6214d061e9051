//! Registers by name, values typed from text and shown with their units.
//!
//! A register is named by its number or by one of the names below (`-` or `_` alike, any
//! case). A value is parsed for its register ([`parse_value`]) and then checked with the
//! firmware's own rules ([`RegisterValue::decode_write`]), so the tool refuses exactly what a
//! servo would refuse, before anything is sent.
//!
//! | no | name | value to `set` |
//! |---|---|---|
//! | 0 | `id` | 0..=253 |
//! | 1 | `baud` | bit/s: 9600, 57600, 115200, 1000000, 2000000 |
//! | 2 | `response-mode` | `reads` (0) or `always` (1) |
//! | 3 | `position` | read-only |
//! | 4 | `target` | counts 6062..=42434, or degrees with a `deg` suffix (`180deg`) |
//! | 5 | `motor` | `on`/`off` (1/0) |
//! | 6 | `profile` | `linear`, `quadratic`, `cubic` (0, 1, 2) |
//! | 7, 8, 9 | `kp`, `ki`, `kd` | f32 ≥ 0 (V/V, 1/s, s) |
//! | 10 | `current` | limit, A, > 0 (reads give the measured current) |
//! | 11 | `response-delay` | units of 10 µs, 0..=255, or µs with a `us` suffix (`200us`) |
//! | 12 | `measurement-ratio` | 1..=255 |
//! | 13 | `protocol` | read-only |
//! | 14 | `temperature` | read-only |
//! | 15..=21 | `cal0`..`cal6` | ADC counts at 45° + 45°·k, 0..=65535 (staged until a commit) |
//! | 22 | `cal-commit` | 1 apply and store the staged points, 0 discard them |
//! | 23 | `adc` | read-only (the raw potentiometer sample) |
//! | 24, 25 | `kv`, `kf` | f32 ≥ 0 (V·s/rad, V): velocity and friction feed-forward |

use servo_fw::registers::{
    counts_to_rad, Baud, Register, RegisterError, RegisterValue, ResponseMode, TARGET_MAX,
    TARGET_MIN,
};
use servo_fw::ProfileKind;

/// The tool's name of a register.
pub const fn name(reg: Register) -> &'static str {
    match reg {
        Register::Id => "id",
        Register::BaudRate => "baud",
        Register::ResponseMode => "response-mode",
        Register::PresentPosition => "position",
        Register::TargetPosition => "target",
        Register::MotorEnable => "motor",
        Register::Profile => "profile",
        Register::Kp => "kp",
        Register::Ki => "ki",
        Register::Kd => "kd",
        Register::Current => "current",
        Register::ResponseDelay => "response-delay",
        Register::MeasurementRatio => "measurement-ratio",
        Register::ProtocolVersion => "protocol",
        Register::Temperature => "temperature",
        Register::Cal0 => "cal0",
        Register::Cal1 => "cal1",
        Register::Cal2 => "cal2",
        Register::Cal3 => "cal3",
        Register::Cal4 => "cal4",
        Register::Cal5 => "cal5",
        Register::Cal6 => "cal6",
        Register::CalCommit => "cal-commit",
        Register::PositionAdc => "adc",
        Register::Kv => "kv",
        Register::Kf => "kf",
        Register::Ka => "ka",
        Register::SpeedLimit => "speed-limit",
        Register::AccelLimit => "accel-limit",
    }
}

/// The register named by `text`: a number or a name (also the long forms `present-position`,
/// `target-position`, `motor-enable`, `baud-rate`, `protocol-version`).
///
/// # Errors
/// A message listing the names.
pub fn parse_register(text: &str) -> Result<Register, String> {
    let t = text.trim().to_ascii_lowercase().replace('_', "-");
    if let Ok(n) = t.parse::<u8>() {
        return Register::from_u8(n).ok_or_else(|| {
            format!(
                "no register {n} (0..={})",
                Register::ALL.len().saturating_sub(1)
            )
        });
    }
    let alias = match t.as_str() {
        "present-position" => Some(Register::PresentPosition),
        "target-position" => Some(Register::TargetPosition),
        "motor-enable" => Some(Register::MotorEnable),
        "baud-rate" => Some(Register::BaudRate),
        "protocol-version" => Some(Register::ProtocolVersion),
        _ => None,
    };
    alias
        .or_else(|| Register::ALL.into_iter().find(|r| name(*r) == t))
        .ok_or_else(|| {
            let names: Vec<&str> = Register::ALL.iter().map(|r| name(*r)).collect();
            format!(
                "unknown register `{text}` (a number or one of {})",
                names.join(", ")
            )
        })
}

/// Degrees of a position value, counts of 48496 per turn.
pub fn counts_to_deg(counts: u16) -> f64 {
    counts_to_rad(counts).to_degrees()
}

/// Counts of an angle in degrees, rounded (the caller range-checks).
pub fn deg_to_counts(deg: f64) -> Option<u16> {
    let c = (deg.to_radians() * f64::from(servo_fw::registers::COUNTS_PER_TURN)
        / core::f64::consts::TAU)
        .round();
    (c.is_finite() && (0.0..=f64::from(u16::MAX)).contains(&c)).then_some(c as u16)
}

fn parse_num<T: std::str::FromStr>(reg: Register, text: &str) -> Result<T, String> {
    text.trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a valid value for {}", name(reg)))
}

fn parse_f32(reg: Register, text: &str) -> Result<f32, String> {
    let v: f32 = parse_num(reg, text)?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("{} must be a finite number", name(reg)))
    }
}

/// What a register accepts, for error messages.
pub fn range_text(reg: Register) -> String {
    match reg {
        Register::Id => "0..=253".into(),
        Register::BaudRate => "one of 9600, 57600, 115200, 1000000, 2000000 bit/s".into(),
        Register::ResponseMode => "reads (0) or always (1)".into(),
        Register::TargetPosition => format!(
            "{TARGET_MIN}..={TARGET_MAX} counts ({:.1}°..={:.1}°)",
            counts_to_deg(TARGET_MIN),
            counts_to_deg(TARGET_MAX)
        ),
        Register::MotorEnable => "on (1) or off (0)".into(),
        Register::Profile => "linear (0), quadratic (1) or cubic (2)".into(),
        Register::Kp | Register::Ki | Register::Kd | Register::Kv | Register::Kf | Register::Ka => {
            "a finite number >= 0".into()
        }
        Register::SpeedLimit => "a speed in rad/s, >= 0 (0: no limit)".into(),
        Register::AccelLimit => "an acceleration in rad/s², >= 0 (0: no limit)".into(),
        Register::Current => "a current limit in A, > 0".into(),
        Register::ResponseDelay => "0..=255 units of 10 µs (or e.g. 200us)".into(),
        Register::MeasurementRatio => "1..=255".into(),
        Register::CalCommit => "1 (apply and store) or 0 (discard)".into(),
        Register::PresentPosition
        | Register::ProtocolVersion
        | Register::Temperature
        | Register::PositionAdc => "nothing: read-only".into(),
        _ => "ADC counts, 0..=65535".into(),
    }
}

/// Parses `text` as a value of `reg` and checks it with the firmware's rules.
///
/// # Errors
/// A message naming the register and its range: unparsable text, a value out of range, a
/// read-only register.
pub fn parse_value(reg: Register, text: &str) -> Result<RegisterValue, String> {
    let t = text.trim().to_ascii_lowercase();
    let out_of_range = || {
        format!(
            "`{text}` is out of range for {} (register {}): {}",
            name(reg),
            reg as u8,
            range_text(reg)
        )
    };
    let value = match reg {
        Register::PresentPosition
        | Register::ProtocolVersion
        | Register::Temperature
        | Register::PositionAdc => {
            return Err(format!(
                "register {} ({}) is read-only",
                reg as u8,
                name(reg)
            ))
        }
        Register::Id => RegisterValue::Id(parse_num(reg, &t).map_err(|_| out_of_range())?),
        Register::BaudRate => {
            let bps: u32 = parse_num(reg, &t)?;
            RegisterValue::BaudRate(baud_of(bps).ok_or_else(out_of_range)?)
        }
        Register::ResponseMode => RegisterValue::ResponseMode(match t.as_str() {
            "0" | "reads" | "reads-only" => ResponseMode::ReadsOnly,
            "1" | "always" => ResponseMode::Always,
            _ => return Err(out_of_range()),
        }),
        Register::TargetPosition => {
            let counts = if let Some(d) = t.strip_suffix("deg").or_else(|| t.strip_suffix('°')) {
                let deg: f64 = parse_num(reg, d)?;
                deg_to_counts(deg).ok_or_else(out_of_range)?
            } else {
                parse_num(reg, &t).map_err(|_| out_of_range())?
            };
            RegisterValue::TargetPosition(counts)
        }
        Register::MotorEnable => RegisterValue::MotorEnable(match t.as_str() {
            "0" | "off" => false,
            "1" | "on" => true,
            _ => return Err(out_of_range()),
        }),
        Register::Profile => RegisterValue::Profile(parse_profile(&t).ok_or_else(out_of_range)?),
        Register::Kp => RegisterValue::Kp(parse_f32(reg, &t)?),
        Register::Ki => RegisterValue::Ki(parse_f32(reg, &t)?),
        Register::Kd => RegisterValue::Kd(parse_f32(reg, &t)?),
        Register::Kv => RegisterValue::Kv(parse_f32(reg, &t)?),
        Register::Kf => RegisterValue::Kf(parse_f32(reg, &t)?),
        Register::Ka => RegisterValue::Ka(parse_f32(reg, &t)?),
        Register::SpeedLimit => RegisterValue::SpeedLimit(parse_f32(reg, &t)?),
        Register::AccelLimit => RegisterValue::AccelLimit(parse_f32(reg, &t)?),
        Register::Current => RegisterValue::Current(parse_f32(reg, &t)?),
        Register::ResponseDelay => {
            let units = if let Some(us) = t.strip_suffix("us").or_else(|| t.strip_suffix("µs")) {
                let us: u32 = parse_num(reg, us)?;
                if !us.is_multiple_of(10) {
                    return Err(format!("response delay {us} µs is not a multiple of 10 µs"));
                }
                u8::try_from(us / 10).map_err(|_| out_of_range())?
            } else {
                parse_num(reg, &t).map_err(|_| out_of_range())?
            };
            RegisterValue::ResponseDelay(units)
        }
        Register::MeasurementRatio => {
            RegisterValue::MeasurementRatio(parse_num(reg, &t).map_err(|_| out_of_range())?)
        }
        Register::CalCommit => {
            RegisterValue::CalCommit(parse_num(reg, &t).map_err(|_| out_of_range())?)
        }
        Register::Cal0
        | Register::Cal1
        | Register::Cal2
        | Register::Cal3
        | Register::Cal4
        | Register::Cal5
        | Register::Cal6 => RegisterValue::Calibration {
            point: reg.calibration_point().unwrap_or(0),
            adc: parse_f32(reg, &t)?,
        },
    };
    // The firmware's own check of the encoded value: what the servo would refuse.
    RegisterValue::decode_write(reg as u8, value.encode().as_slice()).map_err(|e| match e {
        RegisterError::OutOfRange(_) => out_of_range(),
        other => other.to_string(),
    })
}

/// The baud-rate code for a speed in bit/s.
pub fn baud_of(bits_per_second: u32) -> Option<Baud> {
    (0..=4)
        .filter_map(Baud::from_code)
        .find(|b| b.bits_per_second() == bits_per_second)
}

/// A motion profile by name or number.
pub fn parse_profile(text: &str) -> Option<ProfileKind> {
    match text.trim().to_ascii_lowercase().as_str() {
        "0" | "linear" => Some(ProfileKind::Linear),
        "1" | "quadratic" => Some(ProfileKind::Quadratic),
        "2" | "cubic" => Some(ProfileKind::Cubic),
        _ => None,
    }
}

/// A value with its unit and meaning, e.g. `24248 counts = 180.00°`.
pub fn show(value: &RegisterValue) -> String {
    match *value {
        RegisterValue::Id(id) => format!("{id}"),
        RegisterValue::BaudRate(b) => format!("{} bit/s (code {})", b.bits_per_second(), b.code()),
        RegisterValue::ResponseMode(ResponseMode::ReadsOnly) => "0 (answer reads only)".into(),
        RegisterValue::ResponseMode(ResponseMode::Always) => "1 (answer writes too)".into(),
        RegisterValue::PresentPosition(c) | RegisterValue::TargetPosition(c) => {
            format!("{c} counts = {:.2}°", counts_to_deg(c))
        }
        RegisterValue::MotorEnable(on) => if on { "1 (on)" } else { "0 (off)" }.into(),
        RegisterValue::Profile(p) => format!(
            "{} ({})",
            p as u8,
            match p {
                ProfileKind::Linear => "linear",
                ProfileKind::Quadratic => "quadratic",
                ProfileKind::Cubic => "cubic",
            }
        ),
        RegisterValue::Kp(v) => format!("{v} V/V"),
        RegisterValue::Ki(v) => format!("{v} 1/s"),
        RegisterValue::Kd(v) => format!("{v} s"),
        RegisterValue::Current(a) => format!("{a:.3} A"),
        RegisterValue::ResponseDelay(d) => format!("{d} × 10 µs = {} µs", u32::from(d) * 10),
        RegisterValue::MeasurementRatio(r) => format!("{r} position samples per current sample"),
        RegisterValue::ProtocolVersion(v) => format!(
            "{v} ({})",
            match v {
                1 => "thesis protocol",
                2 => "with sync write and sync read",
                _ => "unknown to this tool",
            }
        ),
        RegisterValue::Temperature(None) => "no sample yet".into(),
        RegisterValue::Temperature(Some(t)) => format!("{t:.1} °C"),
        RegisterValue::Calibration { point, adc } => format!(
            "{adc:.2} ADC counts at {:.0}°",
            45.0 + 45.0 * f64::from(point)
        ),
        RegisterValue::CalCommit(0) => "0 (the calibration in use)".into(),
        RegisterValue::CalCommit(_) => "1 (staged points not committed)".into(),
        RegisterValue::PositionAdc(a) => format!("{a} ADC counts"),
        RegisterValue::Kv(v) => format!("{v} V·s/rad"),
        RegisterValue::Kf(v) => format!("{v} V"),
        RegisterValue::Ka(v) => format!("{v} V·s²/rad"),
        RegisterValue::SpeedLimit(v) if v > 0.0 => {
            format!("{v} rad/s ({:.0}°/s)", f64::from(v).to_degrees())
        }
        RegisterValue::AccelLimit(v) if v > 0.0 => {
            format!("{v} rad/s² ({:.0}°/s²)", f64::from(v).to_degrees())
        }
        RegisterValue::SpeedLimit(_) | RegisterValue::AccelLimit(_) => "0 (no limit)".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registers_by_number_and_name() {
        assert_eq!(parse_register("4"), Ok(Register::TargetPosition));
        assert_eq!(
            parse_register("Target_Position"),
            Ok(Register::TargetPosition)
        );
        assert_eq!(parse_register("kp"), Ok(Register::Kp));
        assert_eq!(parse_register("temperature"), Ok(Register::Temperature));
        for r in Register::ALL {
            assert_eq!(parse_register(name(r)), Ok(r));
        }
        assert!(parse_register("99").unwrap_err().contains("no register 99"));
        assert!(parse_register("speed").unwrap_err().contains("kp"));
    }

    #[test]
    fn values_are_typed_and_range_checked() {
        let p = |r, t| parse_value(r, t);
        assert_eq!(
            p(Register::TargetPosition, "180deg"),
            Ok(RegisterValue::TargetPosition(24248))
        );
        assert_eq!(
            p(Register::TargetPosition, "6062"),
            Ok(RegisterValue::TargetPosition(6062))
        );
        let e = p(Register::TargetPosition, "20deg").unwrap_err();
        assert!(e.contains("6062..=42434"), "{e}");
        assert!(p(Register::TargetPosition, "6061").is_err());
        assert_eq!(
            p(Register::BaudRate, "1000000"),
            Ok(RegisterValue::BaudRate(Baud::B1M))
        );
        assert!(p(Register::BaudRate, "1").unwrap_err().contains("9600"));
        assert_eq!(p(Register::Id, "253"), Ok(RegisterValue::Id(253)));
        assert!(p(Register::Id, "254").is_err());
        assert!(p(Register::Id, "300").is_err());
        assert_eq!(p(Register::Kp, "5.5"), Ok(RegisterValue::Kp(5.5)));
        assert!(p(Register::Kp, "-1").is_err());
        assert!(p(Register::Ki, "nan").is_err());
        assert!(p(Register::Current, "0").is_err());
        assert_eq!(
            p(Register::ResponseDelay, "200us"),
            Ok(RegisterValue::ResponseDelay(20))
        );
        assert!(p(Register::ResponseDelay, "205us").is_err());
        assert_eq!(
            p(Register::Profile, "cubic"),
            Ok(RegisterValue::Profile(ProfileKind::Cubic))
        );
        assert_eq!(
            p(Register::MotorEnable, "on"),
            Ok(RegisterValue::MotorEnable(true))
        );
        assert!(p(Register::MeasurementRatio, "0").is_err());
        assert_eq!(
            p(Register::Cal3, "2047.5"),
            Ok(RegisterValue::Calibration {
                point: 3,
                adc: 2047.5
            })
        );
        assert!(p(Register::Cal3, "70000").is_err());
        assert!(p(Register::CalCommit, "2").is_err());
        for ro in [
            Register::PresentPosition,
            Register::ProtocolVersion,
            Register::Temperature,
            Register::PositionAdc,
        ] {
            assert!(p(ro, "1").unwrap_err().contains("read-only"));
        }
    }

    #[test]
    fn values_show_their_units() {
        assert_eq!(
            show(&RegisterValue::PresentPosition(24248)),
            "24248 counts = 180.00°"
        );
        assert_eq!(show(&RegisterValue::Kp(4.0)), "4 V/V");
        assert_eq!(
            show(&RegisterValue::BaudRate(Baud::B9600)),
            "9600 bit/s (code 0)"
        );
        assert_eq!(show(&RegisterValue::Temperature(None)), "no sample yet");
        assert_eq!(
            show(&RegisterValue::ResponseDelay(20)),
            "20 × 10 µs = 200 µs"
        );
    }
}
