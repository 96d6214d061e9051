//! The trace text format: its writer and its parser.
//!
//! One frame a line: `<t_us> TX|RX <hex bytes>`, where `t_us` is the frame's first byte on the
//! wire in µs from the trace start. Lines starting with `#` are comments; the first one must
//! be the header. A comment line [`CYCLE_MARK`] before a frame says it is the first of a
//! scheduler cycle.
//!
//! # Header
//!
//! ```text
//! # hexapod-bus-trace v1 baud=1000000 clock=monotonic t0_ns=81234567890000
//! ```
//!
//! `key=value` fields after [`HEADER_PREFIX`]: `baud` (required, > 0); `clock` and `t0_ns`
//! (optional) say which clock the times were taken on and where `t_us = 0` is on it, so a
//! trace can be lined up with other logs and clients stamped on the same clock. The bus
//! process writes `clock=monotonic t0_ns=<CLOCK_MONOTONIC ns at t_us = 0>`. A writer with no
//! clock other programs share — the virtual-time replay (`hexapod trace record`) — writes
//! neither field ([`ClockKind::Unstated`]), which is also what headers written before the
//! fields existed look like. The parser accepts all of these, and ignores fields it does not
//! know (a newer writer's), so old readers and old traces keep working both ways.
//!
//! # What a trace records
//!
//! `TX` lines are the host's frames as the scheduler sent them; `RX` lines are what the servos
//! sent back: responses, and bytes that formed no valid frame (so a corrupted response shows
//! up as a bad frame at its line). On a 1-wire bus with echo the host also receives its own
//! frames back; those echoes are compared with what was sent (a mismatch counts as a
//! collision) but not recorded, so a trace reads the same in every echo mode. An RX time is
//! the time the response was complete minus its duration on the wire, never earlier than
//! the end of the request it answers.

use std::fmt;
use std::io::{self, Write};

/// First words of the header line.
pub const HEADER_PREFIX: &str = "# hexapod-bus-trace v1";
/// The comment line before the first frame of each scheduler cycle.
pub const CYCLE_MARK: &str = "# cycle";
/// The comment line a restarted bus process writes before its first frame when it appends to
/// the trace of its predecessor: what follows was sent by a bus that knows nothing of the
/// frames before (readers and the checker start their per-servo state afresh there). Times
/// go on on the same clock.
pub const RESTART_MARK: &str = "# restart";

/// The comment line a bus process writes before its first frame when it took over from a
/// running bus (`hexapod swap bus`) and appends to its trace: what follows was sent by a bus
/// that took over the scheduler's state, so readers and the checker keep their per-servo
/// timing across it (unlike [`RESTART_MARK`]): the spacing rules are checked across the
/// swap. Times go on on the same clock.
pub const HANDOVER_MARK: &str = "# handover";

/// Writes the hand-over mark line ([`HANDOVER_MARK`]).
///
/// # Errors
/// The writer's error.
pub fn write_handover_mark<W: Write>(w: &mut W) -> io::Result<()> {
    writeln!(w, "{HANDOVER_MARK}")
}

/// Writes the restart mark line ([`RESTART_MARK`]).
///
/// # Errors
/// The writer's error.
pub fn write_restart_mark<W: Write>(w: &mut W) -> io::Result<()> {
    writeln!(w, "{RESTART_MARK}")
}

/// The header of a trace file's text (its first line), if it is one: `(baud, clock,
/// t0_ns)`. A restarted bus reads it to append on the same clock.
pub fn read_header(first_line: &str) -> Option<(u32, ClockKind, Option<u64>)> {
    parse_header(first_line.trim()).map(|h| (h.baud, h.clock, h.t0_ns))
}

/// Writes the cycle mark line ([`CYCLE_MARK`]).
///
/// # Errors
/// The writer's error.
pub fn write_cycle_mark<W: Write>(w: &mut W) -> io::Result<()> {
    writeln!(w, "{CYCLE_MARK}")
}

/// Who sent a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dir {
    /// Host to servos.
    Tx,
    /// Servos to host.
    Rx,
}

impl Dir {
    /// `TX` or `RX`.
    pub fn as_str(self) -> &'static str {
        match self {
            Dir::Tx => "TX",
            Dir::Rx => "RX",
        }
    }
}

/// The clock a trace's times were taken on: the header's `clock=` field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum ClockKind {
    /// No `clock=` field: a header from before the field existed, or a writer whose clock no
    /// other program shares (the virtual-time replay).
    #[default]
    Unstated,
    /// `clock=monotonic`: CLOCK_MONOTONIC of the machine that recorded the trace;
    /// [`Trace::t0_ns`] is that clock at `t_us = 0`.
    Monotonic,
    /// A value this reader does not know (a newer writer's).
    Other,
}

impl ClockKind {
    fn from_field(value: &str) -> Self {
        match value {
            "monotonic" => ClockKind::Monotonic,
            _ => ClockKind::Other,
        }
    }
}

/// Writes the header line. `t0_ns` is CLOCK_MONOTONIC at `t_us = 0`, ns, for a writer that
/// takes its times on that clock (the bus process): the header then carries
/// `clock=monotonic t0_ns=<t0_ns>`. A writer without such a reference (the virtual-time
/// replay) passes `None` and writes `baud=` alone.
///
/// # Errors
/// Errors of the writer.
pub fn write_header<W: Write>(w: &mut W, baud: u32, t0_ns: Option<u64>) -> io::Result<()> {
    write!(w, "{HEADER_PREFIX} baud={baud}")?;
    if let Some(t0) = t0_ns {
        write!(w, " clock=monotonic t0_ns={t0}")?;
    }
    writeln!(w)
}

/// Writes one frame line.
///
/// # Errors
/// Errors of the writer.
pub fn write_frame<W: Write>(w: &mut W, t_us: u64, dir: Dir, bytes: &[u8]) -> io::Result<()> {
    write!(w, "{t_us} {}", dir.as_str())?;
    for b in bytes {
        write!(w, " {b:02X}")?;
    }
    writeln!(w)
}

/// One frame line of a parsed trace.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Record {
    /// Line number in the file, from 1.
    pub line: usize,
    /// Start of the frame, µs from the trace start.
    pub t_us: u64,
    /// Who sent it.
    pub dir: Dir,
    /// The bytes.
    pub bytes: Vec<u8>,
    /// A [`CYCLE_MARK`] line precedes the frame: it is the first of a scheduler cycle.
    pub cycle_start: bool,
    /// A [`RESTART_MARK`] line precedes the frame: the first of a restarted bus process.
    pub restart: bool,
    /// A [`HANDOVER_MARK`] line precedes the frame: the first of a bus process that took
    /// over from a running one (the timing goes on across it).
    pub handover: bool,
}

/// A parsed trace.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Trace {
    /// Line speed from the header, baud.
    pub baud: u32,
    /// The clock the times were taken on, from the header.
    pub clock: ClockKind,
    /// Where `t_us = 0` is on that clock, ns (the header's `t0_ns=`), when the header says.
    pub t0_ns: Option<u64>,
    /// The frames in file order.
    pub records: Vec<Record>,
}

impl Trace {
    /// A trace of frames held in memory, on no stated clock ([`ClockKind::Unstated`]): what
    /// the virtual-time replay and the tests build.
    pub fn new(baud: u32, records: Vec<Record>) -> Self {
        Trace {
            baud,
            clock: ClockKind::Unstated,
            t0_ns: None,
            records,
        }
    }
}

/// Error of parsing a trace file.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum TraceParseError {
    /// The file has no header line.
    MissingHeader,
    /// The header line is not `# hexapod-bus-trace v1 baud=N` with N > 0, or a field it
    /// knows (`baud`, `t0_ns`) is not a number.
    BadHeader {
        /// Line number.
        line: usize,
    },
    /// A frame line is malformed.
    BadLine {
        /// Line number.
        line: usize,
        /// What is wrong.
        reason: &'static str,
    },
}

impl fmt::Display for TraceParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TraceParseError::MissingHeader => {
                write!(
                    f,
                    "not a bus trace: no `{HEADER_PREFIX} baud=N` header line"
                )
            }
            TraceParseError::BadHeader { line } => {
                write!(
                    f,
                    "line {line}: bad header, expected `{HEADER_PREFIX} baud=N [clock=monotonic t0_ns=N]`"
                )
            }
            TraceParseError::BadLine { line, reason } => write!(f, "line {line}: {reason}"),
        }
    }
}

impl std::error::Error for TraceParseError {}

/// The fields of a header line.
struct Header {
    baud: u32,
    clock: ClockKind,
    t0_ns: Option<u64>,
}

fn parse_header(line: &str) -> Option<Header> {
    let rest = line.strip_prefix(HEADER_PREFIX)?;
    if !rest.is_empty() && !rest.starts_with(char::is_whitespace) {
        return None;
    }
    let mut baud = None;
    let mut clock = ClockKind::Unstated;
    let mut t0_ns = None;
    for (key, value) in rest.split_whitespace().filter_map(|w| w.split_once('=')) {
        match key {
            "baud" => baud = Some(value.parse::<u32>().ok().filter(|&b| b > 0)?),
            "clock" => clock = ClockKind::from_field(value),
            "t0_ns" => t0_ns = Some(value.parse::<u64>().ok()?),
            // A newer writer's field.
            _ => {}
        }
    }
    Some(Header {
        baud: baud?,
        clock,
        t0_ns,
    })
}

/// Parses a trace file.
///
/// # Errors
/// [`TraceParseError`] naming the first bad line.
pub fn parse(text: &str) -> Result<Trace, TraceParseError> {
    let mut header = None;
    let mut records = Vec::new();
    let mut cycle_start = false;
    let mut restart = false;
    let mut handover = false;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() {
            continue;
        }
        if header.is_none() {
            if !l.starts_with('#') {
                return Err(TraceParseError::MissingHeader);
            }
            if l.starts_with(HEADER_PREFIX) {
                header = Some(parse_header(l).ok_or(TraceParseError::BadHeader { line })?);
            }
            continue;
        }
        if l.starts_with('#') {
            if l == CYCLE_MARK {
                cycle_start = true;
            } else if l == RESTART_MARK {
                restart = true;
            } else if l == HANDOVER_MARK {
                handover = true;
            }
            continue;
        }
        let mut words = l.split_whitespace();
        let bad = |reason| TraceParseError::BadLine { line, reason };
        let t_us = words
            .next()
            .and_then(|w| w.parse::<u64>().ok())
            .ok_or(bad("time is not a whole number of microseconds"))?;
        let dir = match words.next() {
            Some("TX") => Dir::Tx,
            Some("RX") => Dir::Rx,
            _ => return Err(bad("direction is not TX or RX")),
        };
        let mut bytes = Vec::new();
        for w in words {
            if w.len() != 2 {
                return Err(bad("bytes must be two hex digits each"));
            }
            bytes.push(u8::from_str_radix(w, 16).map_err(|_| bad("bytes must be hex"))?);
        }
        if bytes.is_empty() {
            return Err(bad("frame has no bytes"));
        }
        records.push(Record {
            line,
            t_us,
            dir,
            bytes,
            cycle_start: core::mem::take(&mut cycle_start),
            restart: core::mem::take(&mut restart),
            handover: core::mem::take(&mut handover),
        });
    }
    let Header { baud, clock, t0_ns } = header.ok_or(TraceParseError::MissingHeader)?;
    Ok(Trace {
        baud,
        clock,
        t0_ns,
        records,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn malformed_files_are_rejected_with_the_line() {
        assert_eq!(parse("0 TX F8\n"), Err(TraceParseError::MissingHeader));
        assert_eq!(parse(""), Err(TraceParseError::MissingHeader));
        assert_eq!(
            parse("# hexapod-bus-trace v1 baud=zero\n"),
            Err(TraceParseError::BadHeader { line: 1 })
        );
        let h = "# hexapod-bus-trace v1 baud=1000000\n";
        for (body, reason) in [
            ("x TX F8", "time is not a whole number of microseconds"),
            ("5 XX F8", "direction is not TX or RX"),
            ("5 TX F", "bytes must be two hex digits each"),
            ("5 TX ZZ", "bytes must be hex"),
            ("5 RX", "frame has no bytes"),
        ] {
            assert_eq!(
                parse(&format!("{h}\n{body}\n")),
                Err(TraceParseError::BadLine { line: 3, reason }),
                "{body}"
            );
        }
    }

    #[test]
    fn writer_and_parser_round_trip() {
        let mut out = Vec::new();
        write_header(&mut out, 115_200, None).unwrap();
        write_frame(&mut out, 42, Dir::Tx, &[0xF8, 0x0A]).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert_eq!(text, "# hexapod-bus-trace v1 baud=115200\n42 TX F8 0A\n");
        let t = parse(&text).unwrap();
        assert_eq!((t.clock, t.t0_ns), (ClockKind::Unstated, None));
        assert_eq!(
            t.records,
            vec![Record {
                line: 2,
                t_us: 42,
                dir: Dir::Tx,
                bytes: vec![0xF8, 0x0A],
                cycle_start: false,
                restart: false,
                handover: false,
            }]
        );
    }

    #[test]
    fn the_header_carries_the_clock_origin_and_old_headers_still_parse() {
        let mut out = Vec::new();
        write_header(&mut out, 1_000_000, Some(81_234_567_890_000)).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert_eq!(
            text,
            "# hexapod-bus-trace v1 baud=1000000 clock=monotonic t0_ns=81234567890000\n"
        );
        let t = parse(&text).unwrap();
        assert_eq!(
            (t.baud, t.clock, t.t0_ns),
            (1_000_000, ClockKind::Monotonic, Some(81_234_567_890_000))
        );
        // The header before the clock fields, and one from a newer writer.
        let old = parse("# hexapod-bus-trace v1 baud=1000000\n0 TX F8\n").unwrap();
        assert_eq!(
            (old.clock, old.t0_ns, old.records.len()),
            (ClockKind::Unstated, None, 1)
        );
        let newer =
            parse("# hexapod-bus-trace v1 clock=ptp host=pi4 baud=115200 t0_ns=5 frames=7 note\n")
                .unwrap();
        assert_eq!(
            (newer.baud, newer.clock, newer.t0_ns),
            (115_200, ClockKind::Other, Some(5))
        );
        // A field it knows must still be well formed.
        for bad in [
            "baud=1000000 t0_ns=-3",
            "baud=1000000 t0_ns=",
            "clock=monotonic",
        ] {
            assert_eq!(
                parse(&format!("# hexapod-bus-trace v1 {bad}\n")),
                Err(TraceParseError::BadHeader { line: 1 }),
                "{bad}"
            );
        }
    }
}
