//! One request and its answer, sans-IO: the bytes to send, then every byte the line gives
//! back, and at the end a verdict.
//!
//! ```text
//!  host ── request ──►  line  ── echo (1-wire adapters) ──► compare with what was sent
//!                              ── response ───────────────► servo_fw Receiver → Response
//!  deadline passed?  → on_timeout(): no echo / answer damaged (CRC) / no answer
//! ```
//!
//! [`Exchange::on_bytes`] takes what the line returned, in any chunks, and says when the
//! exchange is over; [`Exchange::on_timeout`] gives the verdict when the caller's deadline
//! passes first. The frames are built and parsed with `servo_fw::protocol`, the codec of the
//! firmware itself. The caller ([`crate::link`]) owns the port, the clock and the deadline.

use core::fmt;

use servo_fw::protocol::{Direction, Receiver, Request, Response, REQUEST_MAX_LEN};
use servo_fw::ErrorCode;

/// Whether a response is expected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// A read: the servo must answer.
    Required,
    /// A write: a servo in response mode 1 answers, one in mode 0 stays silent; both are
    /// fine (the exchange ends at the deadline without an error).
    Optional,
    /// A broadcast: nobody answers; the exchange ends with the echo.
    None,
}

/// Why an exchange failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ExchangeError {
    /// The request did not come back on a 1-wire line (`bus.echo = "echo"`): the adapter
    /// is not connected, or it does not echo (then `bus.echo = "none"`).
    NoEcho,
    /// The echo differed from what was sent at byte `at`: another device drove the line at
    /// the same time (a collision), or the wiring is wrong.
    EchoMismatch {
        /// Offset of the first differing byte.
        at: usize,
    },
    /// Nothing answered (no servo with this ID at this baud rate, or it was busy).
    NoAnswer {
        /// The ID asked.
        id: u8,
    },
    /// Bytes came back but no valid frame: a CRC error or a damaged answer (noise, two
    /// servos with the same ID answering at once, a wrong baud rate).
    Damaged {
        /// The ID asked.
        id: u8,
        /// Candidate frames dropped for a CRC mismatch.
        crc_errors: u64,
        /// Bytes that could not start a frame.
        garbage: u64,
    },
    /// A valid frame from another ID answered.
    WrongId {
        /// The ID asked.
        expected: u8,
        /// The ID that answered.
        got: u8,
    },
}

impl fmt::Display for ExchangeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoEcho => f.write_str(
                "no echo of the request: is the adapter connected? (a two-wire adapter \
                 needs bus.echo = \"none\")",
            ),
            Self::EchoMismatch { at } => write!(
                f,
                "the echo differs from the request at byte {at}: another device drove the \
                 line (a collision) or the wiring is wrong"
            ),
            Self::NoAnswer { id } => write!(
                f,
                "no answer from servo {id} (no servo with this ID at this baud rate?)"
            ),
            Self::Damaged {
                id,
                crc_errors,
                garbage,
            } => write!(
                f,
                "the answer of servo {id} was damaged ({crc_errors} CRC errors, {garbage} bytes \
                 of garbage): noise, a wrong baud rate, or two servos with the same ID"
            ),
            Self::WrongId { expected, got } => {
                write!(f, "servo {got} answered a request to servo {expected}")
            }
        }
    }
}

impl std::error::Error for ExchangeError {}

/// One request on the line and the wait for its answer.
#[derive(Debug, Clone)]
pub struct Exchange {
    frame: [u8; REQUEST_MAX_LEN],
    len: usize,
    id: u8,
    answer: Answer,
    /// Echo bytes still expected (0 when the line does not echo).
    echo_left: usize,
    echoed: usize,
    rx: Receiver,
    done: bool,
}

/// What an exchange ended with.
pub type Verdict = Result<Option<Response>, ExchangeError>;

impl Exchange {
    /// An exchange for `request`; `echo` when the line returns every byte sent.
    ///
    /// # Errors
    /// A request that cannot be emitted (a read longer than 4 bytes).
    pub fn new(
        request: Request,
        answer: Answer,
        echo: bool,
    ) -> Result<Self, servo_fw::protocol::EmitError> {
        let mut frame = [0u8; REQUEST_MAX_LEN];
        let len = request.emit(&mut frame)?;
        Ok(Self {
            frame,
            len,
            id: request.id,
            answer,
            echo_left: if echo { len } else { 0 },
            echoed: 0,
            rx: Receiver::new(Direction::Responses),
            done: false,
        })
    }

    /// The frame to send.
    pub fn request_bytes(&self) -> &[u8] {
        self.frame.get(..self.len).unwrap_or(&[])
    }

    /// Whether the exchange can only end by its deadline from here (the echo is complete
    /// and the answer is optional).
    pub fn waiting_for_optional_answer(&self) -> bool {
        self.echo_left == 0 && self.answer == Answer::Optional
    }

    /// Takes bytes from the line; returns the verdict once the exchange is over (the
    /// bytes after that are not looked at).
    pub fn on_bytes(&mut self, bytes: &[u8]) -> Option<Verdict> {
        if self.done {
            return None;
        }
        if self.echo_left == 0 && self.answer == Answer::None {
            self.done = true;
            return Some(Ok(None));
        }
        for &b in bytes {
            if self.echo_left > 0 {
                if self.frame.get(self.echoed) != Some(&b) {
                    self.done = true;
                    return Some(Err(ExchangeError::EchoMismatch { at: self.echoed }));
                }
                self.echoed += 1;
                self.echo_left -= 1;
                if self.echo_left == 0 && self.answer == Answer::None {
                    self.done = true;
                    return Some(Ok(None));
                }
                continue;
            }
            if let Some(frame) = self.rx.push(b) {
                // The receiver yields only complete frames with a good CRC.
                let verdict = match Response::parse_bytes(frame) {
                    Ok(r) if r.id == self.id => Ok(Some(r)),
                    Ok(r) => Err(ExchangeError::WrongId {
                        expected: self.id,
                        got: r.id,
                    }),
                    Err(_) => continue,
                };
                self.done = true;
                return Some(verdict);
            }
        }
        None
    }

    /// The verdict when the deadline passed before the exchange ended.
    pub fn on_timeout(&mut self) -> Verdict {
        self.done = true;
        if self.echo_left > 0 {
            return Err(if self.echoed == 0 {
                ExchangeError::NoEcho
            } else {
                ExchangeError::EchoMismatch { at: self.echoed }
            });
        }
        let c = self.rx.counters();
        if c.bytes > 0 {
            return Err(ExchangeError::Damaged {
                id: self.id,
                crc_errors: c.crc_errors,
                garbage: c.dropped() - c.crc_errors + self.rx.buffered() as u64,
            });
        }
        match self.answer {
            Answer::Required => Err(ExchangeError::NoAnswer { id: self.id }),
            Answer::Optional | Answer::None => Ok(None),
        }
    }
}

/// What a servo's error code means for a tool, as text (code 0 is no error).
pub fn error_code_text(code: ErrorCode) -> &'static str {
    match code {
        ErrorCode::None => "no error",
        ErrorCode::Crc => "the servo received the request with a CRC error (noise on the line?)",
        ErrorCode::Protection => {
            "protection tripped (over-current or over-temperature; the motor is off until \
             motor enable is written 1)"
        }
        ErrorCode::InvalidRequest => {
            "invalid request (unknown register, wrong length, read-only register or value out \
             of range)"
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use servo_fw::protocol::Payload;

    fn response(id: u8, error: ErrorCode, data: &[u8]) -> Vec<u8> {
        let r = Response {
            id,
            error,
            data: Payload::new(data).unwrap(),
        };
        let mut buf = [0u8; 16];
        let n = r.emit(&mut buf).unwrap();
        buf[..n].to_vec()
    }

    fn read_exchange(echo: bool) -> Exchange {
        Exchange::new(Request::read(5, 3, 2), Answer::Required, echo).unwrap()
    }

    #[test]
    fn echo_then_response_in_any_chunks() {
        let mut x = read_exchange(true);
        let mut line = x.request_bytes().to_vec();
        line.extend(response(5, ErrorCode::None, &[0x10, 0x20]));
        let mut verdict = None;
        for chunk in line.chunks(3) {
            if let Some(v) = x.on_bytes(chunk) {
                verdict = Some(v);
            }
        }
        let r = verdict.unwrap().unwrap().unwrap();
        assert_eq!((r.id, r.data.as_slice()), (5, &[0x10, 0x20][..]));
    }

    #[test]
    fn error_codes_come_through_with_their_data() {
        let mut x = read_exchange(false);
        let v = x.on_bytes(&response(5, ErrorCode::Protection, &[1, 2]));
        let r = v.unwrap().unwrap().unwrap();
        assert_eq!(r.error, ErrorCode::Protection);
        assert_eq!(r.data.as_slice(), &[1, 2]);
    }

    #[test]
    fn failures_are_told_apart() {
        // No echo at all.
        assert_eq!(read_exchange(true).on_timeout(), Err(ExchangeError::NoEcho));
        // A different echo: a collision.
        let mut x = read_exchange(true);
        let mut bad = x.request_bytes().to_vec();
        bad[6] ^= 0xFF;
        assert_eq!(
            x.on_bytes(&bad),
            Some(Err(ExchangeError::EchoMismatch { at: 6 }))
        );
        // Echo, then silence.
        let mut x = read_exchange(true);
        let echo = x.request_bytes().to_vec();
        assert_eq!(x.on_bytes(&echo), None);
        assert_eq!(x.on_timeout(), Err(ExchangeError::NoAnswer { id: 5 }));
        // A response with a damaged CRC.
        let mut x = read_exchange(false);
        let mut r = response(5, ErrorCode::None, &[1, 2]);
        let last = r.len() - 1;
        r[last] ^= 0x55;
        assert_eq!(x.on_bytes(&r), None);
        assert!(matches!(
            x.on_timeout(),
            Err(ExchangeError::Damaged {
                id: 5,
                crc_errors: 1,
                ..
            })
        ));
        // Another servo's answer.
        let mut x = read_exchange(false);
        assert_eq!(
            x.on_bytes(&response(6, ErrorCode::None, &[1, 2])),
            Some(Err(ExchangeError::WrongId {
                expected: 5,
                got: 6
            }))
        );
    }

    #[test]
    fn writes_may_stay_unanswered_and_broadcasts_end_with_the_echo() {
        let w = Request::write(5, 5, Payload::from_u8(1));
        let mut x = Exchange::new(w, Answer::Optional, true).unwrap();
        let echo = x.request_bytes().to_vec();
        assert_eq!(x.on_bytes(&echo), None);
        assert!(x.waiting_for_optional_answer());
        assert_eq!(x.on_timeout(), Ok(None));
        let b = Request::write(servo_fw::protocol::BROADCAST_ID, 5, Payload::from_u8(1));
        let mut x = Exchange::new(b, Answer::None, true).unwrap();
        let echo = x.request_bytes().to_vec();
        assert_eq!(x.on_bytes(&echo), Some(Ok(None)));
        let mut x = Exchange::new(b, Answer::None, false).unwrap();
        assert_eq!(x.on_bytes(&[]), Some(Ok(None)));
    }
}
