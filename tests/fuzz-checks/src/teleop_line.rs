//! The teleop line protocol on arbitrary client bytes: the line framer, the line parser
//! and a whole session. No panic; framing does not depend on how the stream is cut into
//! reads (lines, and errors but for the length an over-long line is reported with); no line longer than the limit comes out; every accepted command is finite and
//! within the limits, and encodes and parses back to itself; the robot-line decoder takes
//! any text.
//!
//! Input: byte 0 picks the line limit (2 to 512 bytes) and byte 1 how the stream is cut
//! into reads (1 to 256 bytes each); the rest is the stream.

use hexapod_teleop::protocol::{self, ClientLine, CommandLine, Limits, LineError};
use hexapod_teleop::session::{LineFramer, Output, Session};

fn limits(max_line_bytes: usize) -> Limits {
    Limits {
        max_speed: 0.1,
        max_yaw_rate: 1.0,
        min_height: 0.05,
        max_height: 0.1,
        max_yaw: 0.3,
        max_pitch: 0.3,
        max_roll: 0.3,
        max_line_bytes,
    }
}

fn frame(max: usize, stream: &[u8], read: usize) -> Vec<Result<Vec<u8>, LineError>> {
    let mut framer = LineFramer::new(max);
    let mut lines = Vec::new();
    for chunk in stream.chunks(read.max(1)) {
        framer.push(chunk, |l| {
            // An over-long line is reported as soon as it passes the limit, with the length
            // seen so far: that length depends on the reads, the report does not.
            lines.push(match l {
                Ok(l) => Ok(l.to_vec()),
                Err(LineError::TooLong { .. }) => Err(LineError::TooLong { len: 0 }),
                Err(e) => Err(e),
            })
        });
    }
    lines
}

fn check_command(c: &CommandLine, l: &Limits) {
    let m = &c.motion;
    for v in [m.vx, m.vy, m.yaw_rate, m.height, m.yaw, m.pitch, m.roll] {
        assert!(v.is_finite(), "non-finite value accepted: {c:?}");
    }
    assert!(m.vx.abs() <= l.max_speed && m.vy.abs() <= l.max_speed);
    assert!(m.yaw_rate.abs() <= l.max_yaw_rate);
    assert!(m.height >= l.min_height && m.height <= l.max_height);
    assert!(m.yaw.abs() <= l.max_yaw && m.pitch.abs() <= l.max_pitch);
    assert!(m.roll.abs() <= l.max_roll);
    let encoded = protocol::command_line(c);
    let wide = Limits {
        max_line_bytes: usize::MAX,
        ..*l
    };
    let back = protocol::parse_line(encoded.trim_end().as_bytes(), &wide);
    assert_eq!(back, Ok(ClientLine::Command(*c)), "round trip of {encoded}");
}

/// Runs one input; panics on a property violation (what the fuzzer looks for).
pub fn check(data: &[u8]) {
    let [max, read, stream @ ..] = data else {
        return;
    };
    let max = 2 + usize::from(*max) * 2;
    let l = limits(max);
    let whole = frame(max, stream, stream.len());
    let cut = frame(max, stream, usize::from(*read) + 1);
    assert_eq!(whole, cut, "framing depends on the reads");
    for line in &whole {
        let Ok(line) = line else { continue };
        assert!(
            line.len() < max,
            "a line of {} bytes passed a limit of {max}",
            line.len()
        );
        if let Ok(ClientLine::Command(c)) = protocol::parse_line(line, &l) {
            check_command(&c, &l);
        }
        let _ = protocol::parse_robot_line(&String::from_utf8_lossy(line));
    }
    // A whole session, with a token, fed in reads spread over time.
    let mut session = Session::new(l, Some("t0ken".into()), 50);
    let mut out = Vec::new();
    let mut now = 1_000_000_000u64;
    for chunk in stream.chunks(usize::from(*read) + 1) {
        now += u64::from(chunk[0]) * 1_000_000;
        session.on_bytes(chunk, now, &mut out);
    }
    for o in &out {
        if let Output::Command { command, .. } = o {
            assert!(session.authenticated());
            check_command(command, &l);
        }
    }
    let c = session.counters();
    assert!(c.accepted + c.rejected() <= whole.len() as u64);
}
