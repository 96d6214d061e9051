//! The teleop input log: what reached the teleop server and when, plus the faults to inject
//! and where the recording ends. The input of a replay.
//!
//! ```text
//! # hexapod-teleop-log v1
//! # walk forward for a second, then let the watchdog stop the robot
//! 0 {"v":1,"seq":1,"vx":0.0,"vy":0.0,"yaw_rate":0.0,"height":0.07,"yaw":0.0,"pitch":0.0,"roll":0.0}
//! 50000 {"v":1,"seq":2,"vx":0.04,"vy":0.0,"yaw_rate":0.0,"height":0.07,"yaw":0.0,"pitch":0.0,"roll":0.0,"gait":"tripod"}
//! 600000 !disconnect 7
//! 900000 !reconnect 7
//! 1500000 !end
//! ```
//!
//! # Format
//!
//! Text, one entry a line, so logs diff and review well. The first line that is not blank
//! must be the header `# hexapod-teleop-log v1` (further words on it are ignored). After it,
//! blank lines and lines starting with `#` are comments. Every other line is
//! `<t_us> <payload>`: `t_us` is a whole number of microseconds from the start of the
//! recording (non-decreasing from line to line), followed by one space or more and either
//!
//! - a teleop line exactly as a client sends it over TCP (ARCHITECTURE.md section 9), from its
//!   `{` to the end of the line. It is parsed and validated by the teleop server's own
//!   protocol code ([`hexapod_teleop::protocol::parse_line`]) against the configured limits,
//!   including the line length limit. A `hello` line is accepted and has no effect (a replay
//!   has no connection to authenticate);
//! - a directive, starting with `!`:
//!   - `!disconnect <servo id>`: the data line of that servo breaks at `t_us`: it hears
//!     nothing and sends nothing from then on, so it stops answering reads;
//!   - `!reconnect <servo id>`: the line is restored;
//!   - `!end`: the recording ends at `t_us` (the bus finishes the cycle in progress). It must
//!     be the last entry. Without it the recording ends at the last entry's time.
//!
//! # Errors
//!
//! A log is input like any other: a bad line is a [`LogError`] naming the line number and
//! what is wrong ([`LogErrorKind`]), a rejected teleop line carries the server's own
//! [`LineError`]. Nothing panics. A log is accepted whole or not at all: a scenario with a
//! typo must fail loudly rather than replay something else.

use core::fmt;

use hexapod_teleop::protocol::{self, ClientLine, CommandLine, Limits, LineError};

/// First words of the header line.
pub const HEADER_PREFIX: &str = "# hexapod-teleop-log v1";

/// What happens at an entry's time.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A validated teleop command line reaches the teleop server.
    Command(CommandLine),
    /// A `hello` line reaches the server (no effect in a replay).
    Hello,
    /// The data line of the servo with this bus ID breaks.
    Disconnect(u8),
    /// The data line of the servo with this bus ID is restored.
    Reconnect(u8),
}

/// One entry of a log.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Line number in the file, from 1.
    pub line: usize,
    /// Time from the start of the recording, µs.
    pub t_us: u64,
    /// What happens.
    pub event: Event,
}

/// A parsed teleop log.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TeleopLog {
    /// The entries in file order (so in time order).
    pub entries: Vec<Entry>,
    /// Time of the `!end` directive, µs, if there is one.
    pub end_us: Option<u64>,
}

impl TeleopLog {
    /// Where the recording ends, µs: the `!end` directive, else the last entry's time
    /// (0 for an empty log).
    pub fn duration_us(&self) -> u64 {
        self.end_us
            .or_else(|| self.entries.last().map(|e| e.t_us))
            .unwrap_or(0)
    }

    /// The teleop command lines, in order.
    pub fn commands(&self) -> impl Iterator<Item = (u64, &CommandLine)> + '_ {
        self.entries.iter().filter_map(|e| match &e.event {
            Event::Command(c) => Some((e.t_us, c)),
            _ => None,
        })
    }
}

/// What is wrong with a line of a log.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum LogErrorKind {
    /// The first line that is not blank is not the `# hexapod-teleop-log v1` header.
    MissingHeader,
    /// The line does not start with a whole number of microseconds.
    BadTime,
    /// The time is before the previous entry's time.
    TimeBackwards {
        /// Line of the previous entry.
        prev_line: usize,
    },
    /// Nothing follows the time.
    MissingPayload,
    /// The teleop server would reject the line.
    Teleop(LineError),
    /// A `!` directive this format does not know.
    UnknownDirective(String),
    /// A directive's servo ID is missing or not a number in 0..=253.
    BadServoId(String),
    /// Words after a directive that takes none (or after its servo ID).
    TrailingWords,
    /// An entry after `!end`.
    AfterEnd {
        /// Line of the `!end`.
        end_line: usize,
    },
}

/// A bad line of a log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogError {
    /// Line number in the file, from 1.
    pub line: usize,
    /// What is wrong.
    pub kind: LogErrorKind,
}

impl fmt::Display for LogError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let line = self.line;
        match &self.kind {
            LogErrorKind::MissingHeader => {
                write!(
                    f,
                    "line {line}: not a teleop log, expected `{HEADER_PREFIX}`"
                )
            }
            LogErrorKind::BadTime => write!(
                f,
                "line {line}: expected a time in whole microseconds at the start of the line"
            ),
            LogErrorKind::TimeBackwards { prev_line } => write!(
                f,
                "line {line}: time is before the time of the entry at line {prev_line}"
            ),
            LogErrorKind::MissingPayload => {
                write!(
                    f,
                    "line {line}: nothing after the time (a teleop line or a directive)"
                )
            }
            LogErrorKind::Teleop(e) => {
                write!(f, "line {line}: teleop line rejected ({}): {e}", e.kind())
            }
            LogErrorKind::UnknownDirective(d) => write!(
                f,
                "line {line}: unknown directive `!{d}` (expected !disconnect, !reconnect or !end)"
            ),
            LogErrorKind::BadServoId(w) => {
                write!(f, "line {line}: `{w}` is not a servo ID (0..=253)")
            }
            LogErrorKind::TrailingWords => write!(f, "line {line}: unexpected words at the end"),
            LogErrorKind::AfterEnd { end_line } => {
                write!(f, "line {line}: entry after the `!end` at line {end_line}")
            }
        }
    }
}

impl std::error::Error for LogError {}

fn servo_id(word: Option<&str>) -> Result<u8, LogErrorKind> {
    let w = word.unwrap_or("");
    w.parse::<u8>()
        .ok()
        .filter(|&id| id <= servo_fw::registers::ID_MAX)
        .ok_or_else(|| LogErrorKind::BadServoId(w.to_owned()))
}

/// Splits `rest` (after `!`) into a directive.
fn directive(rest: &str) -> Result<Option<Event>, LogErrorKind> {
    let mut words = rest.split_whitespace();
    let name = words.next().unwrap_or("");
    let event = match name {
        "disconnect" => Some(Event::Disconnect(servo_id(words.next())?)),
        "reconnect" => Some(Event::Reconnect(servo_id(words.next())?)),
        "end" => None,
        other => return Err(LogErrorKind::UnknownDirective(other.to_owned())),
    };
    if words.next().is_some() {
        return Err(LogErrorKind::TrailingWords);
    }
    Ok(event)
}

/// Parses a teleop log, validating every teleop line against `limits`.
///
/// # Errors
/// [`LogError`] naming the first bad line.
pub fn parse(text: &str, limits: &Limits) -> Result<TeleopLog, LogError> {
    let mut header = false;
    let mut log = TeleopLog::default();
    let mut prev: Option<(u64, usize)> = None;
    let mut end_line = None;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let err = |kind| LogError { line, kind };
        let l = raw.trim();
        if l.is_empty() {
            continue;
        }
        if !header {
            let rest = l.strip_prefix(HEADER_PREFIX);
            if !rest.is_some_and(|r| r.is_empty() || r.starts_with(char::is_whitespace)) {
                return Err(err(LogErrorKind::MissingHeader));
            }
            header = true;
            continue;
        }
        if l.starts_with('#') {
            continue;
        }
        if let Some(end_line) = end_line {
            return Err(err(LogErrorKind::AfterEnd { end_line }));
        }
        let (time, payload) = l.split_once(char::is_whitespace).unwrap_or((l, ""));
        let t_us = time
            .parse::<u64>()
            .map_err(|_| err(LogErrorKind::BadTime))?;
        if let Some((t0, l0)) = prev {
            if t_us < t0 {
                return Err(err(LogErrorKind::TimeBackwards { prev_line: l0 }));
            }
        }
        prev = Some((t_us, line));
        let payload = payload.trim_start();
        let event = if payload.is_empty() {
            return Err(err(LogErrorKind::MissingPayload));
        } else if let Some(rest) = payload.strip_prefix('!') {
            match directive(rest).map_err(err)? {
                Some(e) => e,
                None => {
                    log.end_us = Some(t_us);
                    end_line = Some(line);
                    continue;
                }
            }
        } else {
            // The server's framing counts the newline against the limit.
            if payload.len() + 1 > limits.max_line_bytes {
                return Err(err(LogErrorKind::Teleop(LineError::TooLong {
                    len: payload.len() + 1,
                })));
            }
            match protocol::parse_line(payload.as_bytes(), limits) {
                Ok(ClientLine::Command(c)) => Event::Command(c),
                Ok(ClientLine::Hello { .. }) => Event::Hello,
                Err(e) => return Err(err(LogErrorKind::Teleop(e))),
            }
        };
        log.entries.push(Entry { line, t_us, event });
    }
    if !header {
        return Err(LogError {
            line: text.lines().count().max(1),
            kind: LogErrorKind::MissingHeader,
        });
    }
    Ok(log)
}

/// Writes one command entry as a log line (with its newline): `<t_us> <teleop line>`, the
/// teleop line encoded as a client sends it ([`protocol::command_line`]).
pub fn command_entry(t_us: u64, cmd: &CommandLine) -> String {
    format!("{t_us} {}", protocol::command_line(cmd))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits::from_config(&rt_config::Config::default())
    }

    const CMD: &str = r#"{"v":1,"seq":1,"vx":0.02,"vy":0.0,"yaw_rate":0.0,"height":0.07,"yaw":0.0,"pitch":0.0,"roll":0.0}"#;

    fn log(body: &str) -> Result<TeleopLog, LogError> {
        parse(&format!("{HEADER_PREFIX}\n{body}"), &limits())
    }

    fn kind(body: &str) -> (usize, LogErrorKind) {
        let e = log(body).unwrap_err();
        (e.line, e.kind)
    }

    #[test]
    fn a_log_with_commands_directives_and_end_parses() {
        let text = format!(
            "\n{HEADER_PREFIX} written by hand\n# comment\n\n0 {CMD}\n20000   {}\n\
             30000 !disconnect 7\n40000 !reconnect 7\n45000 {{\"v\":1,\"hello\":\"t\"}}\n\
             50000 !end\n# trailing comment\n",
            CMD.replace("\"seq\":1", "\"seq\":2")
                .replace("}", ",\"gait\":\"ripple\"}")
        );
        let l = parse(&text, &limits()).unwrap();
        assert_eq!(l.end_us, Some(50_000));
        assert_eq!(l.duration_us(), 50_000);
        assert_eq!(l.entries.len(), 5);
        assert_eq!(l.entries[0].line, 5);
        let cmds: Vec<_> = l.commands().collect();
        assert_eq!(cmds.len(), 2);
        assert_eq!(cmds[0].0, 0);
        assert_eq!(cmds[0].1.motion.vx, 0.02);
        assert_eq!(cmds[1].1.seq, 2);
        assert_eq!(cmds[1].1.gait, Some(shm_types::Gait::Ripple));
        assert_eq!(l.entries[2].event, Event::Disconnect(7));
        assert_eq!(l.entries[3].event, Event::Reconnect(7));
        assert_eq!(l.entries[4].event, Event::Hello);
    }

    #[test]
    fn without_end_the_log_lasts_until_its_last_entry() {
        let l = log(&format!("0 {CMD}\n70000 {CMD}\n")).unwrap();
        assert_eq!(l.end_us, None);
        assert_eq!(l.duration_us(), 70_000);
        assert_eq!(log("").unwrap().duration_us(), 0);
    }

    #[test]
    fn a_missing_or_wrong_header_is_refused() {
        let e = parse(&format!("0 {CMD}\n"), &limits()).unwrap_err();
        assert_eq!((e.line, e.kind), (1, LogErrorKind::MissingHeader));
        let e = parse("# hexapod-teleop-log v2\n", &limits()).unwrap_err();
        assert_eq!(e.kind, LogErrorKind::MissingHeader);
        let e = parse("# hexapod-teleop-log v10\n", &limits()).unwrap_err();
        assert_eq!(e.kind, LogErrorKind::MissingHeader);
        let e = parse("", &limits()).unwrap_err();
        assert_eq!((e.line, e.kind), (1, LogErrorKind::MissingHeader));
        let e = parse("\n\n", &limits()).unwrap_err();
        assert_eq!((e.line, e.kind), (2, LogErrorKind::MissingHeader));
    }

    #[test]
    fn bad_times_are_refused_with_their_line() {
        assert_eq!(kind(&format!("x {CMD}")), (2, LogErrorKind::BadTime));
        assert_eq!(kind(&format!("-5 {CMD}")), (2, LogErrorKind::BadTime));
        assert_eq!(kind(&format!("1.5 {CMD}")), (2, LogErrorKind::BadTime));
        assert_eq!(kind(CMD), (2, LogErrorKind::BadTime));
        assert_eq!(
            kind(&format!("99999999999999999999999 {CMD}")),
            (2, LogErrorKind::BadTime)
        );
        assert_eq!(
            kind(&format!("10 {CMD}\n# c\n5 {CMD}")),
            (4, LogErrorKind::TimeBackwards { prev_line: 2 })
        );
        assert_eq!(kind("10"), (2, LogErrorKind::MissingPayload));
        assert_eq!(kind("10   "), (2, LogErrorKind::MissingPayload));
    }

    #[test]
    fn rejected_teleop_lines_carry_the_servers_error() {
        let (line, k) = kind(&format!("0 {CMD}\n5 {}", CMD.replace("0.02", "0.9")));
        assert_eq!(line, 3);
        assert!(matches!(
            k,
            LogErrorKind::Teleop(LineError::OutOfRange { field: "vx", .. })
        ));
        let (_, k) = kind(&format!("0 {}", CMD.replace("}", ",\"extra\":1}")));
        assert!(matches!(k, LogErrorKind::Teleop(LineError::Malformed(_))));
        let (_, k) = kind(&format!("0 {}", CMD.replace(",\"roll\":0.0", "")));
        assert_eq!(k, LogErrorKind::Teleop(LineError::Missing("roll")));
        let (_, k) = kind(&format!("0 {}", CMD.replace("\"v\":1", "\"v\":2")));
        assert_eq!(k, LogErrorKind::Teleop(LineError::Version(2)));
        let (_, k) = kind(&format!("0 {}", CMD.replace("}", ",\"gait\":\"gallop\"}")));
        assert!(matches!(k, LogErrorKind::Teleop(LineError::UnknownGait(_))));
        let (_, k) = kind("0 {not json");
        assert!(matches!(k, LogErrorKind::Teleop(LineError::Malformed(_))));
        let long = format!(
            "0 {}",
            CMD.replace("0.02", &format!("0.02{}", "0".repeat(1100)))
        );
        let (_, k) = kind(&long);
        assert!(matches!(k, LogErrorKind::Teleop(LineError::TooLong { .. })));
    }

    #[test]
    fn bad_directives_are_refused() {
        assert_eq!(
            kind("0 !explode 3"),
            (2, LogErrorKind::UnknownDirective("explode".into()))
        );
        assert_eq!(
            kind("0 !"),
            (2, LogErrorKind::UnknownDirective(String::new()))
        );
        assert_eq!(
            kind("0 !disconnect"),
            (2, LogErrorKind::BadServoId(String::new()))
        );
        assert_eq!(
            kind("0 !disconnect 254"),
            (2, LogErrorKind::BadServoId("254".into()))
        );
        assert_eq!(
            kind("0 !reconnect seven"),
            (2, LogErrorKind::BadServoId("seven".into()))
        );
        assert_eq!(kind("0 !disconnect 7 8"), (2, LogErrorKind::TrailingWords));
        assert_eq!(kind("0 !end now"), (2, LogErrorKind::TrailingWords));
        assert_eq!(
            kind(&format!("0 !end\n# fine\n5 {CMD}")),
            (4, LogErrorKind::AfterEnd { end_line: 2 })
        );
        assert_eq!(
            kind("0 !end\n1 !end"),
            (3, LogErrorKind::AfterEnd { end_line: 2 })
        );
    }

    #[test]
    fn errors_name_their_line_in_text() {
        let e = log(&format!("0 {CMD}\n5 !explode")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 3: unknown directive `!explode` (expected !disconnect, !reconnect or !end)"
        );
        let e = log(&format!("0 {}", CMD.replace("0.02", "0.9"))).unwrap_err();
        assert!(e
            .to_string()
            .starts_with("line 2: teleop line rejected (out_of_range)"));
    }

    #[test]
    fn garbage_never_panics() {
        let junk = [
            "\u{0}\u{1}",
            "0 \u{feff}{}",
            "18446744073709551615 !end",
            "0 {\"v\":1,\"seq\":1,\"vx\":1e999}",
            "0 !disconnect -1",
            "0\t!end",
        ];
        for j in junk {
            let _ = log(j);
        }
        assert_eq!(log("0\t!end").unwrap().end_us, Some(0));
    }

    #[test]
    fn written_entries_parse_back() {
        let cmd = CommandLine {
            seq: 9,
            motion: shm_types::Motion {
                vx: 0.03,
                vy: -0.01,
                yaw_rate: 0.2,
                height: 0.08,
                yaw: 0.0,
                pitch: 0.05,
                roll: -0.05,
            },
            gait: Some(shm_types::Gait::Wave),
        };
        let text = format!("{HEADER_PREFIX}\n{}", command_entry(1234, &cmd));
        let l = parse(&text, &limits()).unwrap();
        assert_eq!(l.commands().next(), Some((1234, &cmd)));
    }
}
