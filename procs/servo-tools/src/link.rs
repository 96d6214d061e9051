//! The serial line for the tools: one [`Exchange`] at a time on the bus's own
//! [`SerialLine`] (the same open, so the same exclusive lock as a running bus), with the
//! thesis's timing rules kept: 180 µs of idle line before every frame, and a servo left alone
//! for its busy time (5 ms after a target write, 2 ms after any other frame) before the next
//! frame to it.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use hexapod_bus::port::{PortError, SerialLine};
use servo_fw::protocol::{frame_time_us, Request, Response, RESPONSE_MAX_LEN};
use servo_fw::registers::Register;

use crate::exchange::{Answer, Exchange, ExchangeError};

/// Idle line before every frame, µs (the servo's minimum).
pub const INTER_FRAME_GAP_US: u64 = 180;
/// A servo's busy time after a target write, µs, with a margin.
pub const BUSY_TARGET_US: u64 = 5_500;
/// A servo's busy time after any other frame, µs, with a margin.
pub const BUSY_OTHER_US: u64 = 2_500;
/// Longest response delay a servo can be set to (register 11 = 255), µs.
pub const MAX_RESPONSE_DELAY_US: u64 = 2_550;

/// How to reach the servos.
#[derive(Debug, Clone)]
pub struct LinkOptions {
    /// Serial device (or the simulator's link).
    pub port: PathBuf,
    /// Line speed, bit/s.
    pub baud: u32,
    /// Whether the line echoes every byte sent (a 1-wire adapter, the simulator).
    pub echo: bool,
    /// Switch the kernel's RS485 direction control on (`bus.echo = "rs485"`).
    pub rs485: bool,
    /// How long to wait for an answer beyond its time on the wire and the longest response
    /// delay, µs.
    pub answer_margin_us: u64,
    /// Further attempts after no answer, a damaged answer or a collision.
    pub retries: u32,
}

/// Failure to open the line.
#[derive(Debug)]
#[non_exhaustive]
pub enum LinkError {
    /// The port could not be opened (in use by a running bus, missing, not a serial device).
    Port {
        /// The device.
        port: PathBuf,
        /// Why.
        error: PortError,
    },
    /// Reading or writing failed.
    Io(rustix::io::Errno),
}

impl std::fmt::Display for LinkError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Port { port, error } => write!(f, "{}: {error}", port.display()),
            Self::Io(e) => write!(f, "serial port i/o: {e}"),
        }
    }
}

impl std::error::Error for LinkError {}

/// The line to the servos, one request at a time.
#[derive(Debug)]
pub struct ServoLink {
    line: SerialLine,
    opts: LinkOptions,
    line_free_at: Instant,
    busy: Option<(u8, Instant)>,
    buf: [u8; 256],
    /// Frames sent, answers received, attempts that failed (for reports).
    pub counters: LinkCounters,
}

/// What a link did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Requests sent (retries included).
    pub requests: u64,
    /// Valid answers.
    pub answers: u64,
    /// Attempts without an answer.
    pub no_answer: u64,
    /// Attempts with a damaged answer or a collision.
    pub damaged: u64,
}

impl ServoLink {
    /// Opens the port (exclusively: it fails if a bus or another tool holds it).
    ///
    /// # Errors
    /// [`LinkError::Port`].
    pub fn open(opts: LinkOptions) -> Result<Self, LinkError> {
        let line = SerialLine::open(&opts.port, opts.baud).map_err(|error| LinkError::Port {
            port: opts.port.clone(),
            error,
        })?;
        if opts.rs485 {
            line.enable_rs485().map_err(|error| LinkError::Port {
                port: opts.port.clone(),
                error,
            })?;
        }
        Ok(Self {
            line,
            opts,
            // Another program may have just sent a frame: leave every servo its longest busy
            // time, or a first write could be lost unseen (a servo answers no writes in
            // response mode 0).
            line_free_at: Instant::now() + Duration::from_micros(BUSY_TARGET_US),
            busy: None,
            buf: [0; 256],
            counters: LinkCounters::default(),
        })
    }

    /// The line speed now, bit/s.
    pub fn baud(&self) -> u32 {
        self.opts.baud
    }

    /// Changes the line speed.
    ///
    /// # Errors
    /// [`LinkError::Port`].
    pub fn set_baud(&mut self, baud: u32) -> Result<(), LinkError> {
        if baud != self.opts.baud {
            self.line.set_baud(baud).map_err(|error| LinkError::Port {
                port: self.opts.port.clone(),
                error,
            })?;
            self.opts.baud = baud;
        }
        Ok(())
    }

    /// The options in use.
    pub fn options(&self) -> &LinkOptions {
        &self.opts
    }

    /// Sets the number of retries.
    pub fn set_retries(&mut self, retries: u32) {
        self.opts.retries = retries;
    }

    /// Sends `request` and waits for its answer, retrying as configured.
    ///
    /// # Errors
    /// The last attempt's [`ExchangeError`] (as [`LinkError`] only for port failures).
    pub fn request(
        &mut self,
        request: Request,
        answer: Answer,
    ) -> Result<Result<Option<Response>, ExchangeError>, LinkError> {
        let mut attempt = 0;
        loop {
            let verdict = self.once(request, answer)?;
            match verdict {
                Ok(r) => {
                    if r.is_some() {
                        self.counters.answers += 1;
                    }
                    return Ok(Ok(r));
                }
                Err(e) => {
                    if matches!(e, ExchangeError::NoAnswer { .. }) {
                        self.counters.no_answer += 1;
                    } else {
                        self.counters.damaged += 1;
                    }
                    if attempt >= self.opts.retries || matches!(e, ExchangeError::NoEcho) {
                        return Ok(Err(e));
                    }
                    attempt += 1;
                }
            }
        }
    }

    fn once(
        &mut self,
        request: Request,
        answer: Answer,
    ) -> Result<Result<Option<Response>, ExchangeError>, LinkError> {
        let mut x = Exchange::new(request, answer, self.opts.echo)
            .map_err(|_| LinkError::Io(rustix::io::Errno::INVAL))?;
        // Keep the gap and the servo's busy time, then drop whatever arrived unasked.
        let mut ready = self.line_free_at;
        if let Some((id, until)) = self.busy {
            if id == request.id || request.id == servo_fw::protocol::BROADCAST_ID {
                ready = ready.max(until);
            }
        }
        let now = Instant::now();
        if ready > now {
            std::thread::sleep(ready - now);
        }
        while self
            .line
            .read_timeout(&mut self.buf, 0)
            .map_err(LinkError::Io)?
            > 0
        {}
        let start = Instant::now();
        self.line
            .write_frame(x.request_bytes())
            .map_err(LinkError::Io)?;
        self.counters.requests += 1;
        let baud = self.opts.baud;
        let req_us = frame_time_us(x.request_bytes().len(), baud);
        let wait_us = req_us
            + MAX_RESPONSE_DELAY_US
            + frame_time_us(RESPONSE_MAX_LEN, baud)
            + self.opts.answer_margin_us;
        let deadline = start + Duration::from_micros(wait_us);
        let verdict = loop {
            let now = Instant::now();
            if now >= deadline {
                break x.on_timeout();
            }
            let left = (deadline - now).as_micros() as u64;
            let n = self
                .line
                .read_timeout(&mut self.buf, left)
                .map_err(LinkError::Io)?;
            if n == 0 {
                continue;
            }
            if let Some(v) = x.on_bytes(&self.buf[..n]) {
                break v;
            }
        };
        let end = Instant::now().max(start + Duration::from_micros(req_us));
        self.line_free_at = end + Duration::from_micros(INTER_FRAME_GAP_US);
        let busy = match request.op {
            servo_fw::protocol::Operation::Write(_)
                if request.register == Register::TargetPosition as u8 =>
            {
                BUSY_TARGET_US
            }
            _ => BUSY_OTHER_US,
        };
        self.busy = Some((request.id, end + Duration::from_micros(busy)));
        Ok(verdict)
    }
}
