//! What the page sends, and the teleop lines it becomes (sans-IO).
//!
//! The page is a teleop client by proxy: each open page that drives gets its own TCP
//! connection to the teleop server, and its commands become teleop protocol lines
//! (`hexapod_teleop::protocol`, the one codec). So the watchdog (a page that stops sending is
//! stopped within the acceleration limit), the token (`teleop.token`, sent as the hello line)
//! and the take-over rule (`teleop.takeover`: a second driving page is refused, or takes
//! over) are teleop's, exactly as for `hexapod remote`.
//!
//! ```text
//! page -> web   {"type":"drive","vx":0.05,"vy":0,"yaw_rate":0,"height":0.07,
//!                "yaw":0,"pitch":0,"roll":0,"gait":"tripod"}      about every 50 ms while driving
//!               {"type":"release"}                                stop driving (hang up)
//! web -> page   {"type":"teleop","line":{...}}                    every line teleop sent back
//!               {"type":"teleop","connected":true|false,"detail":"..."}
//! ```
//!
//! A drive message is checked here only for shape (known fields, finite numbers, a known
//! gait); the ranges are teleop's to check, and its error lines reach the page.

use serde::Deserialize;
use shm_types::{Gait, Motion};

use hexapod_teleop::protocol::CommandLine;

/// Longest message accepted from a page, bytes.
pub const MAX_PAGE_MESSAGE: usize = 4096;

/// A message from the page.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PageMessage {
    /// Drive: the full command (velocity and body pose), sent periodically.
    Drive(DriveCommand),
    /// Stop driving and hang up the teleop connection.
    Release,
}

/// The page's command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveCommand {
    /// Body velocity and pose.
    pub motion: Motion,
    /// Gait to walk with, when the page chose one.
    pub gait: Option<Gait>,
}

impl DriveCommand {
    /// The teleop command line with sequence number `seq`.
    pub fn line(&self, seq: u64) -> CommandLine {
        CommandLine {
            seq,
            motion: self.motion,
            gait: self.gait,
        }
    }
}

/// Why a page message was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum PageError {
    /// Longer than [`MAX_PAGE_MESSAGE`].
    TooLong(usize),
    /// Not a message of the page protocol (JSON, fields, types).
    Malformed(String),
    /// A number is not finite.
    NotFinite(&'static str),
    /// The gait name is unknown.
    UnknownGait(String),
}

impl core::fmt::Display for PageError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PageError::TooLong(n) => {
                write!(
                    f,
                    "message of {n} bytes, at most {MAX_PAGE_MESSAGE} allowed"
                )
            }
            PageError::Malformed(m) => write!(f, "malformed message: {m}"),
            PageError::NotFinite(k) => write!(f, "{k} is not a finite number"),
            PageError::UnknownGait(g) => write!(f, "unknown gait {g:?}"),
        }
    }
}

impl std::error::Error for PageError {}

#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum Raw {
    Drive {
        vx: f64,
        vy: f64,
        yaw_rate: f64,
        height: f64,
        yaw: f64,
        pitch: f64,
        roll: f64,
        #[serde(default)]
        gait: Option<String>,
    },
    Release,
}

/// Parses one message of the page.
///
/// # Errors
/// [`PageError`] for anything but a well-formed message.
pub fn parse_page_message(text: &str) -> Result<PageMessage, PageError> {
    if text.len() > MAX_PAGE_MESSAGE {
        return Err(PageError::TooLong(text.len()));
    }
    let raw: Raw = serde_json::from_str(text).map_err(|e| PageError::Malformed(e.to_string()))?;
    match raw {
        Raw::Release => Ok(PageMessage::Release),
        Raw::Drive {
            vx,
            vy,
            yaw_rate,
            height,
            yaw,
            pitch,
            roll,
            gait,
        } => {
            let motion = Motion {
                vx,
                vy,
                yaw_rate,
                height,
                yaw,
                pitch,
                roll,
            };
            if let Some(name) = motion.first_non_finite() {
                return Err(PageError::NotFinite(name));
            }
            let gait = match gait {
                None => None,
                Some(g) => Some(Gait::from_name(&g).ok_or(PageError::UnknownGait(g))?),
            };
            Ok(PageMessage::Drive(DriveCommand { motion, gait }))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_teleop::protocol::{command_line, parse_line, ClientLine, Limits};

    #[test]
    fn a_drive_message_becomes_a_valid_teleop_line() {
        let m = parse_page_message(
            r#"{"type":"drive","vx":0.05,"vy":-0.01,"yaw_rate":0.2,"height":0.07,"yaw":0,"pitch":0.05,"roll":0,"gait":"wave"}"#,
        )
        .unwrap();
        let PageMessage::Drive(d) = m else { panic!() };
        assert_eq!(d.gait, Some(Gait::Wave));
        let line = command_line(&d.line(42));
        let limits = Limits::from_config(&rt_config::Config::default());
        let Ok(ClientLine::Command(c)) = parse_line(line.trim_end().as_bytes(), &limits) else {
            panic!("{line}")
        };
        assert_eq!(c.seq, 42);
        let m = c.motion;
        assert_eq!((m.vx, m.vy, m.yaw_rate, m.pitch), (0.05, -0.01, 0.2, 0.05));
        assert_eq!(
            parse_page_message(r#"{"type":"release"}"#),
            Ok(PageMessage::Release)
        );
    }

    #[test]
    fn bad_messages_are_refused_with_a_reason() {
        assert!(matches!(
            parse_page_message("{"),
            Err(PageError::Malformed(_))
        ));
        assert!(matches!(
            parse_page_message(r#"{"type":"fly"}"#),
            Err(PageError::Malformed(_))
        ));
        let extra = r#"{"type":"drive","vx":0,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0,"roll":0,"boost":1}"#;
        assert!(matches!(
            parse_page_message(extra),
            Err(PageError::Malformed(_))
        ));
        let gait = r#"{"type":"drive","vx":0,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0,"roll":0,"gait":"gallop"}"#;
        assert_eq!(
            parse_page_message(gait),
            Err(PageError::UnknownGait("gallop".into()))
        );
        let huge = "x".repeat(MAX_PAGE_MESSAGE + 1);
        assert_eq!(
            parse_page_message(&huge),
            Err(PageError::TooLong(MAX_PAGE_MESSAGE + 1))
        );
        // JSON has no NaN; 1e999 overflows to infinity in some parsers: refused either way.
        let inf = r#"{"type":"drive","vx":1e999,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0,"roll":0}"#;
        assert!(parse_page_message(inf).is_err());
    }
}
