//! Enumerations carried in messages as `u8` codes.
//!
//! Shared memory holds plain bytes written by another process, so a message field can never be
//! a Rust `enum` (an out-of-range byte would be undefined behaviour). Each enumeration is stored
//! as its `u8` code and decoded with [`TryFrom<u8>`]; a code this build does not know is an
//! [`UnknownCode`] error the reader counts, never a panic.

use core::fmt;

/// A `u8` code that names no variant of the enumeration it was decoded as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub struct UnknownCode {
    /// The enumeration the code was decoded as, e.g. `"Gait"`.
    pub kind: &'static str,
    /// The offending code.
    pub code: u8,
}

impl fmt::Display for UnknownCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "unknown {} code {}", self.kind, self.code)
    }
}

impl core::error::Error for UnknownCode {}

/// Declares a `#[repr(u8)]` enumeration with its code conversions and a stable lower-case name.
macro_rules! u8_code_enum {
    (
        $(#[$meta:meta])*
        $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident = $code:literal => $text:literal, )+
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name {
            $( $(#[$vmeta])* $variant = $code, )+
        }

        impl $name {
            /// Every variant, in code order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The `u8` code stored in messages.
            pub const fn code(self) -> u8 {
                self as u8
            }

            /// Stable lower-case name (logs, status lines, JSON).
            pub const fn name(self) -> &'static str {
                match self {
                    $( $name::$variant => $text, )+
                }
            }
        }

        impl From<$name> for u8 {
            fn from(value: $name) -> u8 {
                value.code()
            }
        }

        impl TryFrom<u8> for $name {
            type Error = UnknownCode;

            fn try_from(code: u8) -> Result<Self, UnknownCode> {
                match code {
                    $( $code => Ok($name::$variant), )+
                    _ => Err(UnknownCode { kind: stringify!($name), code }),
                }
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

u8_code_enum! {
    /// Walking gait: the one gait enumeration of the controller (ARCHITECTURE.md section 4).
    ///
    /// It is the wire code of the teleop protocol's `"gait"` field and of
    /// `TeleopCommand::gait`, the `default_gait` of the configuration (with the `serde`
    /// feature: lower-case names) and the gait planner's pattern. The properties of the
    /// pattern itself live here; its per-leg timing (which leg lifts when) is the planner's.
    ///
    /// | gait   | duty factor β | feet down |
    /// |--------|---------------|-----------|
    /// | tripod | 1/2           | ≥ 3       |
    /// | ripple | 2/3           | ≥ 4       |
    /// | wave   | 5/6           | ≥ 5       |
    #[cfg_attr(
        feature = "serde",
        derive(serde::Serialize, serde::Deserialize),
        serde(rename_all = "lowercase")
    )]
    #[derive(Default)]
    Gait {
        /// Two alternating sets of three legs, {1,3,5} and {2,4,6} (thesis 6.3); the default.
        #[default]
        Tripod = 0 => "tripod",
        /// Three pairs of legs in sequence; four feet on the ground at all times.
        Ripple = 1 => "ripple",
        /// One leg at a time; five feet on the ground at all times.
        Wave = 2 => "wave",
    }
}

impl Gait {
    /// Parses the teleop protocol's gait name (`"tripod"`, `"ripple"`, `"wave"`).
    pub fn from_name(name: &str) -> Option<Gait> {
        Gait::ALL.iter().copied().find(|g| g.name() == name)
    }

    /// Duty factor β: the fraction of the cycle each foot is on the ground.
    pub const fn duty_factor(self) -> f64 {
        match self {
            Gait::Tripod => 1.0 / 2.0,
            Gait::Ripple => 2.0 / 3.0,
            Gait::Wave => 5.0 / 6.0,
        }
    }

    /// Fewest feet on the ground at any time while walking in this gait.
    pub const fn min_feet_down(self) -> usize {
        match self {
            Gait::Tripod => 3,
            Gait::Ripple => 4,
            Gait::Wave => 5,
        }
    }
}

impl core::str::FromStr for Gait {
    type Err = UnknownGait;

    /// Parses a lower-case gait name, as [`Gait::from_name`].
    fn from_str(s: &str) -> Result<Self, UnknownGait> {
        Gait::from_name(s).ok_or(UnknownGait)
    }
}

/// A gait name other than `tripod`, `ripple` or `wave`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub struct UnknownGait;

impl fmt::Display for UnknownGait {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("unknown gait (expected tripod, ripple or wave)")
    }
}

impl core::error::Error for UnknownGait {}

u8_code_enum! {
    /// Outcome of the inverse kinematics of one leg.
    IkStatus {
        /// Solved exactly: forward kinematics of the angles returns the target.
        Solved = 0 => "solved",
        /// Solved after clamping (reach or joint limits); the clamp flags say what was clamped.
        Clamped = 1 => "clamped",
        /// No usable solution; the leg's angles repeat its last accepted solution.
        Rejected = 2 => "rejected",
    }
}

u8_code_enum! {
    /// The error byte of a servo response (ARCHITECTURE.md section 6).
    ServoErrorCode {
        /// No error.
        None = 0 => "none",
        /// The servo received a request with a bad CRC.
        Crc = 1 => "crc",
        /// Over-current or over-temperature protection latched; the motor is off.
        Protection = 2 => "protection",
        /// Unknown register, wrong length, read-only register or value out of range.
        InvalidRequest = 3 => "invalid_request",
    }
}

u8_code_enum! {
    /// Whether the bus hears a servo.
    LinkState {
        /// The servo has not answered a read yet.
        Unknown = 0 => "unknown",
        /// The servo's last read was answered.
        Online = 1 => "online",
        /// The servo's last read timed out.
        Timeout = 2 => "timeout",
        /// The servo failed enough reads in a row to be taken out of the cycle; the bus
        /// probes it at a low rate and re-initialises it when it answers again.
        Offline = 3 => "offline",
    }
}

u8_code_enum! {
    /// Which process of the set publishes a heartbeat.
    ProcessKind {
        /// The supervisor.
        Supervisor = 0 => "supervisor",
        /// Network input: TCP server -> teleop commands.
        Teleop = 1 => "teleop",
        /// Gait planner: teleop commands -> foot targets.
        Gait = 2 => "gait",
        /// Inverse kinematics: foot targets -> joint targets.
        Ik = 3 => "ik",
        /// UART bus scheduler: joint targets -> servo frames.
        Bus = 4 => "bus",
        /// Simulated servos on a pseudo-terminal.
        ServoSim = 5 => "servo-sim",
        /// A tool outside the controller (benches, tests, monitors).
        Tool = 6 => "tool",
        /// The browser view, Foxglove telemetry and MCAP recorder (an observer).
        Web = 7 => "web",
    }
}

u8_code_enum! {
    /// Severity of a [`LogLine`](crate::LogLine) (the `tracing` levels).
    LogLevel {
        /// A failure: something did not happen that should have.
        Error = 1 => "error",
        /// Something unexpected the process handles.
        Warn = 2 => "warn",
        /// Normal operation worth a line (start, stop, a swap).
        Info = 3 => "info",
        /// Detail for developers.
        Debug = 4 => "debug",
        /// Very detailed detail.
        Trace = 5 => "trace",
    }
}

u8_code_enum! {
    /// Life-cycle state a process reports in its heartbeat.
    ProcessState {
        /// Setting up; not yet doing its job.
        Starting = 0 => "starting",
        /// Doing its job normally.
        Ready = 1 => "ready",
        /// Running, but an input is missing or stale or a fault is being counted.
        Degraded = 2 => "degraded",
        /// Shutting down on request.
        Stopping = 3 => "stopping",
    }
}

u8_code_enum! {
    /// What the bus is doing with the servos (ARCHITECTURE.md section 11).
    BusState {
        /// No joint targets received yet; nothing is commanded.
        Waiting = 0 => "waiting",
        /// Fresh joint targets are being sent every cycle.
        Running = 1 => "running",
        /// Joint targets stopped arriving; the last targets are held.
        Holding = 2 => "holding",
        /// Joint targets stopped for longer than the limit; the motors were turned off.
        MotorsOff = 3 => "motors_off",
        /// No servo answers (every read of several cycles in a row went unanswered) or the
        /// port failed: the bus keeps cycling and reopens the port until servos answer again.
        LinkDown = 4 => "link_down",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip<T>(all: &[T])
    where
        T: Copy + PartialEq + core::fmt::Debug + Into<u8> + TryFrom<u8, Error = UnknownCode>,
    {
        let mut known = 0usize;
        for code in 0..=u8::MAX {
            match T::try_from(code) {
                Ok(v) => {
                    known += 1;
                    assert_eq!(v.into(), code, "{v:?} re-encodes to its code");
                    assert!(all.contains(&v));
                }
                Err(e) => assert_eq!(e.code, code),
            }
        }
        assert_eq!(
            known,
            all.len(),
            "every variant decodes from exactly one code"
        );
    }

    #[test]
    fn every_code_enum_round_trips_and_rejects_unknown_codes() {
        round_trip(Gait::ALL);
        round_trip(IkStatus::ALL);
        round_trip(ServoErrorCode::ALL);
        round_trip(LinkState::ALL);
        round_trip(ProcessKind::ALL);
        round_trip(ProcessState::ALL);
        round_trip(BusState::ALL);
    }

    #[test]
    fn unknown_code_names_the_enum() {
        let e = Gait::try_from(7).unwrap_err();
        assert_eq!(
            e,
            UnknownCode {
                kind: "Gait",
                code: 7
            }
        );
        assert_eq!(std::format!("{e}"), "unknown Gait code 7");
    }

    #[test]
    fn gait_names_match_the_teleop_protocol() {
        assert_eq!(Gait::from_name("tripod"), Some(Gait::Tripod));
        assert_eq!(Gait::from_name("ripple"), Some(Gait::Ripple));
        assert_eq!(Gait::from_name("wave"), Some(Gait::Wave));
        assert_eq!(Gait::from_name("Tripod"), None);
        assert_eq!(Gait::from_name(""), None);
        for g in Gait::ALL {
            assert_eq!(g.name().parse::<Gait>(), Ok(*g));
            assert_eq!(std::format!("{g}"), g.name());
        }
        assert_eq!("gallop".parse::<Gait>(), Err(UnknownGait));
    }

    #[test]
    fn gait_properties_follow_the_pattern() {
        for g in Gait::ALL {
            // Six legs, each down for β of the cycle: at least 6β feet down on average.
            assert!(g.min_feet_down() as f64 <= 6.0 * g.duty_factor() + 1e-12);
        }
        assert_eq!(Gait::default(), Gait::Tripod);
    }

    #[test]
    fn servo_error_codes_match_the_wire_protocol() {
        assert_eq!(ServoErrorCode::None.code(), 0);
        assert_eq!(ServoErrorCode::Crc.code(), 1);
        assert_eq!(ServoErrorCode::Protection.code(), 2);
        assert_eq!(ServoErrorCode::InvalidRequest.code(), 3);
    }
}
