//! The teleop line protocol of ARCHITECTURE.md section 9, sans-IO.
//!
//! One JSON object per line, UTF-8, at most [`Limits::max_line_bytes`] bytes a line including
//! the newline. Client to robot:
//!
//! ```text
//! {"v":1,"hello":"<token>"}                                         first line, when a token is configured
//! {"v":1,"seq":17,"vx":0.0356,"vy":0.0060,"yaw_rate":0.0,"height":0.070,
//!  "yaw":0.0,"pitch":0.0,"roll":0.0,"gait":"tripod"}                a command ("gait" optional)
//! ```
//!
//! Robot to client: an error line for every rejected line, and a status line about every
//! 100 ms:
//!
//! ```text
//! {"v":1,"error":"out_of_range","detail":"vx = 0.9 m/s, limit 0.1 m/s","seq":17}
//! {"v":1,"ack":17,"applied":{"vx":..,"vy":..,"yaw_rate":..,"height":..,"yaw":..,"pitch":..,
//!  "roll":..},"gait":"tripod","bus_cycle_us":9012,"latency_us":{"p50":9400,"p99":18200},
//!  "faults":[],"watchdog":false}
//! ```
//!
//! Every field of a command is required except `gait`; unknown fields, non-finite numbers
//! (JSON has no NaN or infinity literals, and a number too large for an f64 is refused) and
//! values outside the configured limits are rejected. A rejected line changes nothing: the
//! robot keeps the last valid command until the watchdog stops it.

use core::fmt;

use serde::{Deserialize, Serialize};
use shm_types::{Gait, Motion};

/// Protocol version this build speaks.
pub const VERSION: u32 = 1;

/// What a line may contain: the ranges of the configured robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest |vx| and |vy|. [m/s]
    pub max_speed: f64,
    /// Largest |yaw_rate|. [rad/s]
    pub max_yaw_rate: f64,
    /// Lowest body height. [m]
    pub min_height: f64,
    /// Highest body height. [m]
    pub max_height: f64,
    /// Largest |yaw| of the body pose. [rad]
    pub max_yaw: f64,
    /// Largest |pitch| of the body pose. [rad]
    pub max_pitch: f64,
    /// Largest |roll| of the body pose. [rad]
    pub max_roll: f64,
    /// Longest line, newline included. [bytes]
    pub max_line_bytes: usize,
}

impl Limits {
    /// The limits of a configuration.
    pub fn from_config(cfg: &rt_config::Config) -> Self {
        let g = &cfg.gait;
        Self {
            max_speed: g.max_speed_mps,
            max_yaw_rate: g.max_yaw_rate_radps,
            min_height: g.min_height_m,
            max_height: g.max_height_m,
            max_yaw: g.max_yaw_rad(),
            max_pitch: g.max_pitch_rad(),
            max_roll: g.max_roll_rad(),
            max_line_bytes: usize::try_from(cfg.teleop.max_line_bytes).unwrap_or(usize::MAX),
        }
    }
}

/// A validated command line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandLine {
    /// The client's sequence number, echoed as `ack`.
    pub seq: u64,
    /// The commanded motion, within the limits.
    pub motion: Motion,
    /// Requested gait; `None` keeps the current one.
    pub gait: Option<Gait>,
}

impl CommandLine {
    /// The `TeleopCommand` message of this line (unstamped), with `gait` the session's gait
    /// after this line (this line's `gait`, else the one before). The teleop process and the
    /// replay pipeline both build their messages here.
    pub fn to_message(&self, gait: Gait) -> shm_types::TeleopCommand {
        shm_types::TeleopCommand {
            client_seq: self.seq,
            motion: self.motion,
            gait: gait.code(),
            ..shm_types::TeleopCommand::default()
        }
    }
}

/// One parsed client line.
#[derive(Debug, Clone, PartialEq)]
pub enum ClientLine {
    /// `{"v":1,"hello":"<token>"}`.
    Hello {
        /// The token the client offers.
        token: String,
    },
    /// A motion command.
    Command(CommandLine),
}

/// Why a line was rejected. Each kind has its own counter in the server.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum LineError {
    /// Not UTF-8.
    NotUtf8,
    /// Not a JSON object of the protocol (syntax error, wrong type, unknown field, a number
    /// that is not a finite f64).
    Malformed(String),
    /// `v` is not [`VERSION`].
    Version(u32),
    /// A required field is missing.
    Missing(&'static str),
    /// A `hello` line carries other fields.
    HelloWithFields,
    /// `gait` is not tripod, ripple or wave.
    UnknownGait(String),
    /// A value outside the configured limits.
    OutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The limit it broke (the bound of the allowed interval).
        limit: f64,
    },
    /// The line is longer than the limit; it was discarded unread.
    TooLong {
        /// Bytes received for the line before it was given up.
        len: usize,
    },
    /// More lines per second than allowed; the line was discarded unread.
    RateLimited,
    /// A command before the `hello` line, on a server that requires a token.
    NotAuthenticated,
    /// The `hello` token is wrong.
    BadToken,
}

impl LineError {
    /// The short machine-readable kind sent as `"error"`.
    pub fn kind(&self) -> &'static str {
        match self {
            LineError::NotUtf8 => "not_utf8",
            LineError::Malformed(_) => "malformed",
            LineError::Version(_) => "version",
            LineError::Missing(_) => "missing_field",
            LineError::HelloWithFields => "malformed",
            LineError::UnknownGait(_) => "unknown_gait",
            LineError::OutOfRange { .. } => "out_of_range",
            LineError::TooLong { .. } => "too_long",
            LineError::RateLimited => "rate_limited",
            LineError::NotAuthenticated => "not_authenticated",
            LineError::BadToken => "bad_token",
        }
    }
}

impl fmt::Display for LineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LineError::NotUtf8 => f.write_str("line is not UTF-8"),
            LineError::Malformed(why) => write!(f, "not a protocol object: {why}"),
            LineError::Version(v) => write!(f, "protocol version {v}, this robot speaks {VERSION}"),
            LineError::Missing(field) => write!(f, "missing field `{field}`"),
            LineError::HelloWithFields => f.write_str("a hello line carries only `v` and `hello`"),
            LineError::UnknownGait(g) => {
                write!(f, "unknown gait `{g}` (expected tripod, ripple or wave)")
            }
            LineError::OutOfRange {
                field,
                value,
                limit,
            } => write!(f, "{field} = {value} is outside its limit {limit}"),
            LineError::TooLong { len } => {
                write!(
                    f,
                    "line longer than the limit ({len} bytes read), discarded"
                )
            }
            LineError::RateLimited => f.write_str("too many lines per second, discarded"),
            LineError::NotAuthenticated => {
                f.write_str("send {\"v\":1,\"hello\":\"<token>\"} first")
            }
            LineError::BadToken => f.write_str("wrong token"),
        }
    }
}

impl std::error::Error for LineError {}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLine {
    v: Option<u32>,
    hello: Option<String>,
    seq: Option<u64>,
    vx: Option<f64>,
    vy: Option<f64>,
    yaw_rate: Option<f64>,
    height: Option<f64>,
    yaw: Option<f64>,
    pitch: Option<f64>,
    roll: Option<f64>,
    gait: Option<String>,
}

fn required(value: Option<f64>, field: &'static str) -> Result<f64, LineError> {
    let v = value.ok_or(LineError::Missing(field))?;
    // serde_json refuses NaN/inf literals and overflowing numbers; check anyway, because a
    // non-finite value must never reach the robot whatever the parser does.
    if v.is_finite() {
        Ok(v)
    } else {
        Err(LineError::Malformed(format!("{field} is not finite")))
    }
}

fn symmetric(field: &'static str, value: f64, limit: f64) -> Result<f64, LineError> {
    if value.abs() <= limit {
        Ok(value)
    } else {
        Err(LineError::OutOfRange {
            field,
            value,
            limit: limit.copysign(value),
        })
    }
}

/// Parses and validates one line (without its newline).
///
/// # Errors
/// A [`LineError`] saying what is wrong; the line must then be ignored.
pub fn parse_line(line: &[u8], limits: &Limits) -> Result<ClientLine, LineError> {
    let text = core::str::from_utf8(line).map_err(|_| LineError::NotUtf8)?;
    let raw: RawLine =
        serde_json::from_str(text).map_err(|e| LineError::Malformed(e.to_string()))?;
    let v = raw.v.ok_or(LineError::Missing("v"))?;
    if v != VERSION {
        return Err(LineError::Version(v));
    }
    if let Some(token) = raw.hello {
        let others = raw.seq.is_some()
            || raw.vx.is_some()
            || raw.vy.is_some()
            || raw.yaw_rate.is_some()
            || raw.height.is_some()
            || raw.yaw.is_some()
            || raw.pitch.is_some()
            || raw.roll.is_some()
            || raw.gait.is_some();
        if others {
            return Err(LineError::HelloWithFields);
        }
        return Ok(ClientLine::Hello { token });
    }
    let seq = raw.seq.ok_or(LineError::Missing("seq"))?;
    let vx = symmetric("vx", required(raw.vx, "vx")?, limits.max_speed)?;
    let vy = symmetric("vy", required(raw.vy, "vy")?, limits.max_speed)?;
    let yaw_rate = symmetric(
        "yaw_rate",
        required(raw.yaw_rate, "yaw_rate")?,
        limits.max_yaw_rate,
    )?;
    let height = required(raw.height, "height")?;
    if height < limits.min_height {
        return Err(LineError::OutOfRange {
            field: "height",
            value: height,
            limit: limits.min_height,
        });
    }
    if height > limits.max_height {
        return Err(LineError::OutOfRange {
            field: "height",
            value: height,
            limit: limits.max_height,
        });
    }
    let yaw = symmetric("yaw", required(raw.yaw, "yaw")?, limits.max_yaw)?;
    let pitch = symmetric("pitch", required(raw.pitch, "pitch")?, limits.max_pitch)?;
    let roll = symmetric("roll", required(raw.roll, "roll")?, limits.max_roll)?;
    let gait = match raw.gait {
        None => None,
        Some(name) => Some(Gait::from_name(&name).ok_or(LineError::UnknownGait(name))?),
    };
    Ok(ClientLine::Command(CommandLine {
        seq,
        motion: Motion {
            vx,
            vy,
            yaw_rate,
            height,
            yaw,
            pitch,
            roll,
        },
        gait,
    }))
}

/// Encodes a command line as the client sends it (with its newline).
pub fn command_line(cmd: &CommandLine) -> String {
    #[derive(Serialize)]
    struct Out<'a> {
        v: u32,
        seq: u64,
        #[serde(flatten)]
        motion: &'a Motion,
        #[serde(skip_serializing_if = "Option::is_none")]
        gait: Option<&'a str>,
    }
    let out = Out {
        v: VERSION,
        seq: cmd.seq,
        motion: &cmd.motion,
        gait: cmd.gait.map(|g| g.name()),
    };
    let mut s = serde_json::to_string(&out).unwrap_or_default();
    s.push('\n');
    s
}

/// Encodes the hello line (with its newline).
pub fn hello_line(token: &str) -> String {
    let mut s = serde_json::json!({ "v": VERSION, "hello": token }).to_string();
    s.push('\n');
    s
}

/// Encodes an error line for `err` (with its newline); `seq` is the line's `seq` when known.
pub fn error_line(err: &LineError, seq: Option<u64>) -> String {
    let mut value = serde_json::json!({
        "v": VERSION,
        "error": err.kind(),
        "detail": err.to_string(),
    });
    if let (Some(seq), Some(obj)) = (seq, value.as_object_mut()) {
        obj.insert("seq".into(), seq.into());
    }
    let mut s = value.to_string();
    s.push('\n');
    s
}

/// Encodes a notice line (for example a refusal or a take-over) with its newline.
pub fn notice_line(kind: &str, detail: &str) -> String {
    let mut s = serde_json::json!({ "v": VERSION, "notice": kind, "detail": detail }).to_string();
    s.push('\n');
    s
}

/// Input-to-wire latency percentiles over the last few seconds. [µs]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Latency {
    /// Median. [µs]
    pub p50: u32,
    /// 99th percentile. [µs]
    pub p99: u32,
}

/// One status line, robot to client.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StatusLine {
    /// Protocol version.
    pub v: u32,
    /// The last accepted `seq` of this client (0 before the first).
    pub ack: u64,
    /// What the robot applies now: the applied (ramped, limited) velocity and the commanded
    /// body pose.
    pub applied: Motion,
    /// Gait in use.
    pub gait: String,
    /// Duration of the last full bus cycle; 0 before the first. [µs]
    pub bus_cycle_us: u32,
    /// Input-to-wire latency, when the bus has reported any. [µs]
    pub latency_us: Option<Latency>,
    /// Faults the robot reports (short words, for instance `servo 7 timeout`).
    pub faults: Vec<String>,
    /// True when the watchdog stopped the robot for lack of fresh commands.
    pub watchdog: bool,
}

impl StatusLine {
    /// Encodes the line with its newline.
    pub fn encode(&self) -> String {
        let mut s = serde_json::to_string(self).unwrap_or_default();
        s.push('\n');
        s
    }
}

/// Any line the robot sends, as a client decodes it.
#[derive(Debug, Clone, PartialEq)]
pub enum RobotLine {
    /// A status line.
    Status(Box<StatusLine>),
    /// An error line: kind and detail.
    Error {
        /// Machine-readable kind.
        kind: String,
        /// Human-readable detail.
        detail: String,
    },
    /// A notice line: kind and detail.
    Notice {
        /// Machine-readable kind.
        kind: String,
        /// Human-readable detail.
        detail: String,
    },
}

/// Decodes one line from the robot.
///
/// # Errors
/// [`LineError::Malformed`] when it is none of the robot's lines.
pub fn parse_robot_line(line: &str) -> Result<RobotLine, LineError> {
    let value: serde_json::Value =
        serde_json::from_str(line).map_err(|e| LineError::Malformed(e.to_string()))?;
    let text = |key: &str| {
        value
            .get(key)
            .and_then(|v| v.as_str())
            .unwrap_or_default()
            .to_string()
    };
    if value.get("error").is_some() {
        return Ok(RobotLine::Error {
            kind: text("error"),
            detail: text("detail"),
        });
    }
    if value.get("notice").is_some() {
        return Ok(RobotLine::Notice {
            kind: text("notice"),
            detail: text("detail"),
        });
    }
    let status: StatusLine =
        serde_json::from_value(value).map_err(|e| LineError::Malformed(e.to_string()))?;
    Ok(RobotLine::Status(Box::new(status)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits::from_config(&rt_config::Config::default())
    }

    const GOOD: &str = r#"{"v":1,"seq":17,"vx":0.0356,"vy":0.0060,"yaw_rate":0.0,"height":0.070,"yaw":0.0,"pitch":0.0,"roll":0.0}"#;

    /// Found by fuzzing (issue 13, fuzz/regressions/teleop_line/float-roundtrip): without
    /// serde_json's `float_roundtrip` this yaw read back one ulp off, so the robot got another
    /// number than the client sent.
    #[test]
    fn a_command_reads_back_exactly_as_written() {
        let line = GOOD.replace(r#""yaw":0.0"#, r#""yaw":0.10323816843374063"#);
        let ClientLine::Command(c) = parse_line(line.as_bytes(), &limits()).unwrap() else {
            panic!("not a command")
        };
        assert_eq!(c.motion.yaw, 0.10323816843374063);
        let again = command_line(&c);
        assert_eq!(
            parse_line(again.trim_end().as_bytes(), &limits()),
            Ok(ClientLine::Command(c))
        );
    }

    #[test]
    fn the_architecture_example_parses() {
        let ClientLine::Command(c) = parse_line(GOOD.as_bytes(), &limits()).unwrap() else {
            panic!("not a command")
        };
        assert_eq!(c.seq, 17);
        assert_eq!(c.motion.vx, 0.0356);
        assert_eq!(c.motion.vy, 0.0060);
        assert_eq!(c.motion.height, 0.070);
        assert_eq!(c.gait, None);
    }

    #[test]
    fn command_line_round_trips() {
        let c = CommandLine {
            seq: 3,
            motion: Motion {
                vx: 0.01,
                vy: -0.02,
                yaw_rate: 0.1,
                height: 0.07,
                yaw: 0.05,
                pitch: -0.05,
                roll: 0.02,
            },
            gait: Some(Gait::Wave),
        };
        let line = command_line(&c);
        assert!(line.ends_with('\n'));
        let parsed = parse_line(line.trim_end().as_bytes(), &limits()).unwrap();
        assert_eq!(parsed, ClientLine::Command(c));
    }

    #[test]
    fn hello_parses_and_must_stand_alone() {
        let l = hello_line("s3cret");
        assert_eq!(
            parse_line(l.trim_end().as_bytes(), &limits()).unwrap(),
            ClientLine::Hello {
                token: "s3cret".into()
            }
        );
        let mixed = br#"{"v":1,"hello":"x","vx":0.0}"#;
        assert_eq!(
            parse_line(mixed, &limits()),
            Err(LineError::HelloWithFields)
        );
    }

    #[test]
    fn bad_lines_are_rejected_with_their_reason() {
        let l = limits();
        let cases: &[(&[u8], &str)] = &[
            (b"{not json", "malformed"),
            (b"[1,2,3]", "malformed"),
            (b"", "malformed"),
            (&[0xff, 0xfe, b'{'], "not_utf8"),
            (br#"{"v":2,"seq":1}"#, "version"),
            (br#"{"seq":1}"#, "missing_field"),
            (
                br#"{"v":1,"seq":1,"vx":0,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0}"#,
                "missing_field",
            ),
            (
                br#"{"v":1,"seq":1,"vx":NaN,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0,"roll":0}"#,
                "malformed",
            ),
            (
                br#"{"v":1,"seq":1,"vx":1e999,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0,"roll":0}"#,
                "malformed",
            ),
            (
                br#"{"v":1,"seq":1,"vx":Infinity,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0,"roll":0}"#,
                "malformed",
            ),
            (
                br#"{"v":1,"seq":1,"vx":0,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0,"roll":0,"turbo":true}"#,
                "malformed",
            ),
            (
                br#"{"v":1,"seq":1,"vx":5.0,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0,"roll":0}"#,
                "out_of_range",
            ),
            (
                br#"{"v":1,"seq":1,"vx":0,"vy":0,"yaw_rate":0,"height":0.5,"yaw":0,"pitch":0,"roll":0}"#,
                "out_of_range",
            ),
            (
                br#"{"v":1,"seq":1,"vx":0,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0,"roll":3.0}"#,
                "out_of_range",
            ),
            (
                br#"{"v":1,"seq":1,"vx":0,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0,"roll":0,"gait":"gallop"}"#,
                "unknown_gait",
            ),
            (
                br#"{"v":1,"seq":-1,"vx":0,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0,"roll":0}"#,
                "malformed",
            ),
        ];
        for (line, kind) in cases {
            let err = parse_line(line, &l).expect_err(&String::from_utf8_lossy(line));
            assert_eq!(
                err.kind(),
                *kind,
                "{}: {err}",
                String::from_utf8_lossy(line)
            );
        }
    }

    #[test]
    fn error_lines_are_json_with_kind_detail_and_seq() {
        let e = LineError::OutOfRange {
            field: "vx",
            value: 0.9,
            limit: 0.1,
        };
        let line = error_line(&e, Some(17));
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["error"], "out_of_range");
        assert_eq!(v["seq"], 17);
        assert!(v["detail"].as_str().unwrap().contains("vx"));
        match parse_robot_line(line.trim_end()).unwrap() {
            RobotLine::Error { kind, .. } => assert_eq!(kind, "out_of_range"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn status_line_round_trips() {
        let s = StatusLine {
            v: 1,
            ack: 9,
            applied: Motion {
                vx: 0.02,
                ..Motion::stand(0.07)
            },
            gait: "ripple".into(),
            bus_cycle_us: 9010,
            latency_us: Some(Latency {
                p50: 9000,
                p99: 15000,
            }),
            faults: vec!["servo 7 timeout".into()],
            watchdog: false,
        };
        let line = s.encode();
        assert_eq!(
            parse_robot_line(line.trim_end()).unwrap(),
            RobotLine::Status(Box::new(s))
        );
    }
}
