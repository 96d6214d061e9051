//! One client connection, sans-IO: line framing with a length limit, a flood limit, the
//! token handshake and the counters of everything rejected.
//!
//! The server shell feeds received bytes with the time they arrived
//! ([`Session::on_bytes`]) and performs what comes out: publish a command, send a reply line,
//! close the connection. Nothing here reads a clock or a socket.

use crate::protocol::{self, ClientLine, CommandLine, Limits, LineError};

/// Splits a byte stream into lines of at most `max` bytes (newline included).
///
/// A longer line is reported once as [`LineError::TooLong`] as soon as it passes the limit,
/// then discarded up to its newline, so a 1 MB line costs no memory and the line after it is
/// read normally. A trailing `\r` is removed (clients on Windows).
#[derive(Debug)]
pub struct LineFramer {
    buf: Vec<u8>,
    max: usize,
    /// Bytes of an over-long line seen so far, while it is being discarded.
    discarding: Option<usize>,
}

impl LineFramer {
    /// A framer for lines of at most `max` bytes including the newline (at least 2).
    pub fn new(max: usize) -> Self {
        let max = max.max(2);
        Self {
            buf: Vec::with_capacity(max),
            max,
            discarding: None,
        }
    }

    /// Feeds `bytes`; calls `on_line` for every complete line (without its newline) or error.
    pub fn push(&mut self, bytes: &[u8], mut on_line: impl FnMut(Result<&[u8], LineError>)) {
        let mut rest = bytes;
        while !rest.is_empty() {
            let newline = rest.iter().position(|&b| b == b'\n');
            let (chunk, complete) = match newline {
                Some(i) => (&rest[..i], true),
                None => (rest, false),
            };
            rest = match newline {
                Some(i) => &rest[i + 1..],
                None => &[],
            };
            if let Some(seen) = self.discarding.as_mut() {
                *seen = seen.saturating_add(chunk.len());
                if complete {
                    self.discarding = None;
                }
                continue;
            }
            // `max` counts the newline, so a line's content is at most max - 1 bytes.
            if self.buf.len() + chunk.len() > self.max - 1 {
                let seen = self.buf.len() + chunk.len();
                self.buf.clear();
                on_line(Err(LineError::TooLong { len: seen }));
                if !complete {
                    self.discarding = Some(seen);
                }
                continue;
            }
            self.buf.extend_from_slice(chunk);
            if complete {
                let mut line = self.buf.as_slice();
                if let [head @ .., b'\r'] = line {
                    line = head;
                }
                on_line(Ok(line));
                self.buf.clear();
            }
        }
    }
}

/// Token bucket: at most `rate` lines a second on average, bursts of up to `rate / 4 + 1`.
#[derive(Debug, Clone)]
pub struct RateLimiter {
    rate: f64,
    capacity: f64,
    tokens: f64,
    last_ns: Option<u64>,
}

impl RateLimiter {
    /// A limiter of `rate` lines per second (at least 1).
    pub fn new(rate: u32) -> Self {
        let rate = f64::from(rate.max(1));
        let capacity = (rate / 4.0).floor() + 1.0;
        Self {
            rate,
            capacity,
            tokens: capacity,
            last_ns: None,
        }
    }

    /// Takes one token at `now_ns`; false when the line must be refused.
    pub fn allow(&mut self, now_ns: u64) -> bool {
        if let Some(last) = self.last_ns {
            let dt = now_ns.saturating_sub(last) as f64 * 1e-9;
            self.tokens = (self.tokens + dt * self.rate).min(self.capacity);
        }
        self.last_ns = Some(now_ns);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// Counters of one session (and, summed, of the server). Every rejected line counts once.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Commands accepted and published.
    pub accepted: u64,
    /// Lines that are not protocol JSON (syntax, types, unknown fields, non-finite numbers).
    pub malformed: u64,
    /// Lines with a wrong protocol version.
    pub version: u64,
    /// Lines with a required field missing.
    pub missing: u64,
    /// Lines with an unknown gait.
    pub unknown_gait: u64,
    /// Lines with a value outside its limit.
    pub out_of_range: u64,
    /// Lines longer than the limit.
    pub too_long: u64,
    /// Lines refused by the flood limit.
    pub rate_limited: u64,
    /// Commands before a successful hello.
    pub not_authenticated: u64,
    /// Hello lines with a wrong token.
    pub bad_token: u64,
}

impl Counters {
    fn count(&mut self, err: &LineError) {
        let c = match err {
            LineError::NotUtf8 | LineError::Malformed(_) | LineError::HelloWithFields => {
                &mut self.malformed
            }
            LineError::Version(_) => &mut self.version,
            LineError::Missing(_) => &mut self.missing,
            LineError::UnknownGait(_) => &mut self.unknown_gait,
            LineError::OutOfRange { .. } => &mut self.out_of_range,
            LineError::TooLong { .. } => &mut self.too_long,
            LineError::RateLimited => &mut self.rate_limited,
            LineError::NotAuthenticated => &mut self.not_authenticated,
            LineError::BadToken => &mut self.bad_token,
        };
        *c += 1;
    }

    /// Every rejected line.
    pub fn rejected(&self) -> u64 {
        self.malformed
            + self.version
            + self.missing
            + self.unknown_gait
            + self.out_of_range
            + self.too_long
            + self.rate_limited
            + self.not_authenticated
            + self.bad_token
    }

    /// Adds `other` to these counters.
    pub fn add(&mut self, other: &Counters) {
        self.accepted += other.accepted;
        self.malformed += other.malformed;
        self.version += other.version;
        self.missing += other.missing;
        self.unknown_gait += other.unknown_gait;
        self.out_of_range += other.out_of_range;
        self.too_long += other.too_long;
        self.rate_limited += other.rate_limited;
        self.not_authenticated += other.not_authenticated;
        self.bad_token += other.bad_token;
    }
}

/// What the shell must do after feeding bytes.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Publish this command, received at `receive_ns`.
    Command {
        /// The validated command.
        command: CommandLine,
        /// When its bytes arrived. [ns, CLOCK_MONOTONIC]
        receive_ns: u64,
    },
    /// Send this line to the client.
    Reply(String),
    /// Send nothing more and close the connection.
    Close(&'static str),
}

/// One connected client.
#[derive(Debug)]
pub struct Session {
    limits: Limits,
    token: Option<String>,
    authenticated: bool,
    framer: LineFramer,
    limiter: RateLimiter,
    /// Time of the last rate-limit error line sent, so a flood gets one reply a second.
    last_rate_reply_ns: Option<u64>,
    last_ack: u64,
    any_line: bool,
    closed: bool,
    counters: Counters,
}

impl Session {
    /// A session under `limits`; `token` is required when set; `max_lines_per_s` bounds floods.
    pub fn new(limits: Limits, token: Option<String>, max_lines_per_s: u32) -> Self {
        Self {
            authenticated: token.is_none(),
            framer: LineFramer::new(limits.max_line_bytes),
            limiter: RateLimiter::new(max_lines_per_s),
            limits,
            token,
            last_rate_reply_ns: None,
            last_ack: 0,
            any_line: false,
            closed: false,
            counters: Counters::default(),
        }
    }

    /// The `seq` of the last accepted command (0 before the first).
    pub fn last_ack(&self) -> u64 {
        self.last_ack
    }

    /// True once the client has sent a complete line (valid or not).
    pub fn has_spoken(&self) -> bool {
        self.any_line
    }

    /// True when the client may drive (no token configured, or a correct hello).
    pub fn authenticated(&self) -> bool {
        self.authenticated
    }

    /// This session's counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Feeds bytes received at `now_ns`, appending what to do to `out`.
    pub fn on_bytes(&mut self, bytes: &[u8], now_ns: u64, out: &mut Vec<Output>) {
        if self.closed {
            return;
        }
        let Self {
            framer,
            limiter,
            limits,
            token,
            authenticated,
            last_rate_reply_ns,
            last_ack,
            any_line,
            closed,
            counters,
        } = self;
        framer.push(bytes, |line| {
            if *closed {
                return;
            }
            *any_line = true;
            let result = line.and_then(|l| {
                if limiter.allow(now_ns) {
                    protocol::parse_line(l, limits)
                } else {
                    Err(LineError::RateLimited)
                }
            });
            match result {
                Ok(ClientLine::Hello { token: offered }) => match token.as_deref() {
                    None => {}
                    Some(expected) if constant_time_eq(expected.as_bytes(), offered.as_bytes()) => {
                        *authenticated = true;
                        out.push(Output::Reply(protocol::notice_line(
                            "hello",
                            "authenticated",
                        )));
                    }
                    Some(_) => {
                        counters.count(&LineError::BadToken);
                        out.push(Output::Reply(protocol::error_line(
                            &LineError::BadToken,
                            None,
                        )));
                        out.push(Output::Close("wrong token"));
                        *closed = true;
                    }
                },
                Ok(ClientLine::Command(command)) if !*authenticated => {
                    let err = LineError::NotAuthenticated;
                    counters.count(&err);
                    out.push(Output::Reply(protocol::error_line(&err, Some(command.seq))));
                    out.push(Output::Close("command before hello"));
                    *closed = true;
                }
                Ok(ClientLine::Command(command)) => {
                    counters.accepted += 1;
                    *last_ack = command.seq;
                    out.push(Output::Command {
                        command,
                        receive_ns: now_ns,
                    });
                }
                Err(err) => {
                    counters.count(&err);
                    let reply = match err {
                        LineError::RateLimited => {
                            let due = last_rate_reply_ns
                                .is_none_or(|t| now_ns.saturating_sub(t) >= 1_000_000_000);
                            if due {
                                *last_rate_reply_ns = Some(now_ns);
                            }
                            due
                        }
                        _ => true,
                    };
                    if reply {
                        out.push(Output::Reply(protocol::error_line(&err, None)));
                    }
                }
            }
        });
    }
}

/// Compares two secrets in time independent of where they differ.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::Motion;

    fn limits() -> Limits {
        Limits::from_config(&rt_config::Config::default())
    }

    fn cmd(seq: u64) -> String {
        protocol::command_line(&CommandLine {
            seq,
            motion: Motion {
                vx: 0.01,
                ..Motion::stand(0.07)
            },
            gait: None,
        })
    }

    fn lines(framer: &mut LineFramer, bytes: &[u8]) -> Vec<Result<Vec<u8>, LineError>> {
        let mut v = Vec::new();
        framer.push(bytes, |l| v.push(l.map(<[u8]>::to_vec)));
        v
    }

    #[test]
    fn framer_splits_lines_across_reads_and_strips_cr() {
        let mut f = LineFramer::new(64);
        assert!(lines(&mut f, b"ab").is_empty());
        let got = lines(&mut f, b"c\r\nde\n\nf");
        assert_eq!(
            got,
            vec![Ok(b"abc".to_vec()), Ok(b"de".to_vec()), Ok(vec![])]
        );
        assert_eq!(lines(&mut f, b"\n"), vec![Ok(b"f".to_vec())]);
    }

    #[test]
    fn framer_refuses_a_megabyte_line_once_and_reads_the_next() {
        let mut f = LineFramer::new(1024);
        let big = vec![b'x'; 1 << 20];
        let mut got = Vec::new();
        for chunk in big.chunks(4096) {
            got.extend(lines(&mut f, chunk));
        }
        assert_eq!(got.len(), 1);
        assert!(matches!(got[0], Err(LineError::TooLong { .. })));
        assert_eq!(lines(&mut f, b"\nok\n"), vec![Ok(b"ok".to_vec())]);
        assert!(
            f.buf.capacity() <= 1024,
            "the framer never grew past its limit"
        );
    }

    #[test]
    fn framer_limit_counts_the_newline() {
        let mut f = LineFramer::new(4);
        assert_eq!(lines(&mut f, b"abc\n"), vec![Ok(b"abc".to_vec())]);
        let got = lines(&mut f, b"abcd\n");
        assert!(matches!(got[..], [Err(LineError::TooLong { .. })]));
    }

    #[test]
    fn rate_limiter_allows_the_rate_and_refuses_a_flood() {
        let mut r = RateLimiter::new(100);
        // A flood of 10 000 lines in one second: the burst plus about 100 get through.
        let allowed = (0..10_000u64).filter(|i| r.allow(i * 100_000)).count();
        assert!((100..=127).contains(&allowed), "{allowed}");
        // A client at 50 lines/s is never refused.
        let mut r = RateLimiter::new(100);
        assert!((0..500u64).all(|i| r.allow(i * 20_000_000)));
    }

    #[test]
    fn bad_lines_are_answered_and_counted_and_the_session_goes_on() {
        let mut s = Session::new(limits(), None, 1000);
        let mut out = Vec::new();
        s.on_bytes(b"{garbage\n", 0, &mut out);
        s.on_bytes(cmd(1).as_bytes(), 1, &mut out);
        s.on_bytes(br#"{"v":1,"seq":2,"vx":9,"vy":0,"yaw_rate":0,"height":0.07,"yaw":0,"pitch":0,"roll":0}"#, 2, &mut out);
        s.on_bytes(b"\n", 2, &mut out);
        s.on_bytes(cmd(3).as_bytes(), 3, &mut out);
        let commands: Vec<u64> = out
            .iter()
            .filter_map(|o| match o {
                Output::Command { command, .. } => Some(command.seq),
                _ => None,
            })
            .collect();
        assert_eq!(commands, vec![1, 3]);
        let replies = out.iter().filter(|o| matches!(o, Output::Reply(_))).count();
        assert_eq!(replies, 2);
        assert_eq!(s.counters().malformed, 1);
        assert_eq!(s.counters().out_of_range, 1);
        assert_eq!(s.counters().accepted, 2);
        assert_eq!(s.last_ack(), 3);
        assert!(!out.iter().any(|o| matches!(o, Output::Close(_))));
    }

    #[test]
    fn a_token_is_required_first_and_a_wrong_one_closes() {
        let mut s = Session::new(limits(), Some("k3y".into()), 1000);
        let mut out = Vec::new();
        s.on_bytes(protocol::hello_line("k3y").as_bytes(), 0, &mut out);
        s.on_bytes(cmd(1).as_bytes(), 1, &mut out);
        assert!(s.authenticated());
        assert!(out.iter().any(|o| matches!(o, Output::Command { .. })));

        let mut s = Session::new(limits(), Some("k3y".into()), 1000);
        let mut out = Vec::new();
        s.on_bytes(protocol::hello_line("guess").as_bytes(), 0, &mut out);
        s.on_bytes(cmd(1).as_bytes(), 1, &mut out);
        assert!(!s.authenticated());
        assert_eq!(s.counters().bad_token, 1);
        assert!(matches!(out.last(), Some(Output::Close(_))));
        assert!(!out.iter().any(|o| matches!(o, Output::Command { .. })));

        let mut s = Session::new(limits(), Some("k3y".into()), 1000);
        let mut out = Vec::new();
        s.on_bytes(cmd(1).as_bytes(), 0, &mut out);
        assert_eq!(s.counters().not_authenticated, 1);
        assert!(matches!(out.last(), Some(Output::Close(_))));
    }

    #[test]
    fn a_flood_gets_one_error_line_a_second() {
        let mut s = Session::new(limits(), None, 100);
        let mut out = Vec::new();
        let line = cmd(1);
        for i in 0..10_000u64 {
            s.on_bytes(line.as_bytes(), i * 100_000, &mut out);
        }
        let accepted = s.counters().accepted;
        assert!((100..=127).contains(&accepted), "{accepted}");
        assert_eq!(s.counters().rate_limited, 10_000 - accepted);
        let replies = out.iter().filter(|o| matches!(o, Output::Reply(_))).count();
        assert!(
            replies <= 2,
            "{replies} error lines for one second of flood"
        );
    }
}
