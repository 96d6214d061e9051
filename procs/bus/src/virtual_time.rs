//! The bus loop in virtual time, without a port or a clock: for tests, benches and
//! deterministic replay.
//!
//! A [`VirtualLine`] stands for everything behind the host's UART: it takes the host's
//! frames at given times and hands back the bytes the host receives, each at the time its
//! stop bit ends. [`VirtualIo`] is the line and a virtual clock as the bus loop's I/O
//! ([`crate::bus_loop::BusIo`]): the same [`crate::bus_loop::BusLoop`] that runs in the bus
//! process runs here, the clock jumping straight to the next deadline or received byte.
//!
//! [`IdealServos`] is a small line model in this crate (echo of every host byte, an answer to
//! every read after a fixed delay, optional faults); the servo simulator's `BusSim` (crate
//! `hexapod-servo-sim`) is the full model with the real firmware, adapted the same way.

use servo_fw::protocol::{
    self, AnyRequest, Direction, ErrorCode, Operation, Payload, Receiver, Request, Response,
};
use servo_fw::registers::Register;

use rustix::io::Errno;

use crate::bus_loop::BusIo;
use crate::rules::frame_us;

/// The line behind the host's UART, in virtual time.
pub trait VirtualLine {
    /// The host starts sending `bytes` at `t_us`.
    fn send(&mut self, bytes: &[u8], t_us: u64);
    /// When the host receives its next byte (the end of that byte's stop bit), if one is
    /// on its way.
    fn next_rx_us(&self) -> Option<u64>;
    /// Runs the line up to `t_us` and moves the bytes the host has received by then into
    /// `out`; returns how many (at most `out.len()`, the rest stays queued).
    fn advance(&mut self, t_us: u64, out: &mut [u8]) -> usize;
}

/// The bus loop's I/O in virtual time: a [`VirtualLine`] and a clock that jumps straight to
/// the next deadline or received byte. Received bytes are handed over one at a time at their
/// arrival times, as a low-latency UART would; bytes that arrive while the loop sleeps are
/// read when it next reads, as on a real port.
#[derive(Debug, Clone)]
pub struct VirtualIo<L> {
    /// The line.
    pub line: L,
    /// Virtual time now, µs.
    pub now_us: u64,
}

impl<L: VirtualLine> VirtualIo<L> {
    /// `line` at virtual time `now_us`.
    pub fn new(line: L, now_us: u64) -> Self {
        VirtualIo { line, now_us }
    }
}

impl<L: VirtualLine> BusIo for VirtualIo<L> {
    fn now_us(&mut self) -> u64 {
        self.now_us
    }

    fn sleep_until(&mut self, t_us: u64) {
        self.now_us = self.now_us.max(t_us);
    }

    fn write_frame(&mut self, bytes: &[u8]) -> Result<(), Errno> {
        self.line.send(bytes, self.now_us);
        Ok(())
    }

    fn read_until(&mut self, buf: &mut [u8], deadline_us: u64) -> Result<usize, Errno> {
        // Jump to the next received byte if it comes before the deadline.
        let at = self
            .line
            .next_rx_us()
            .filter(|&rx| rx <= deadline_us)
            .unwrap_or(deadline_us);
        self.now_us = self.now_us.max(at);
        let one = buf.len().min(1);
        Ok(self.line.advance(self.now_us, &mut buf[..one]))
    }
}

/// Faults [`IdealServos`] can inject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Faults {
    /// The servo with this ID never answers.
    pub silent_id: Option<u8>,
    /// Every n-th response gets one data byte flipped (bad CRC); 0: never.
    pub corrupt_every_nth_response: u32,
    /// Every n-th host frame's echo gets one byte flipped (a collision); 0: never.
    pub corrupt_every_nth_echo: u32,
    /// Every n-th response loses one byte on the way (the byte at `drop_byte_at` of the
    /// frame, so the response is one byte short and the next one follows at its time); 0:
    /// never.
    pub drop_byte_of_nth_response: u32,
    /// Index of the byte that [`Faults::drop_byte_of_nth_response`] drops (past the end: the
    /// last byte).
    pub drop_byte_at: u8,
    /// Every n-th host frame's echo loses one byte (the host's receiver misses it, the
    /// servos heard the frame whole), the byte at `drop_byte_at`; 0: never.
    pub drop_byte_of_nth_echo: u32,
}

/// Ideal servos on an ideal 1-wire line: every host byte is echoed at the end of its stop
/// bit; a read addressed to a known ID is answered `response_delay_us` after the request
/// ended, with the last written target as the present position and a fixed current.
///
/// They speak protocol version 2 (register 13 reads 2; sync writes are applied, the k-th
/// servo of a sync read answers at `response_delay_us` + k × slot) unless made old servos
/// with [`IdealServos::with_protocol`]`(1)` (error 3 to register 13, sync frames ignored).
#[derive(Debug, Clone)]
pub struct IdealServos {
    baud: u32,
    echo: bool,
    response_delay_us: u64,
    ids: Vec<u8>,
    targets: Vec<u16>,
    /// Motor enable of each servo (register 5), by index of `ids`.
    enabled: Vec<u8>,
    faults: Faults,
    rx: Receiver,
    /// Bytes on their way to the host: (arrival µs, byte), in arrival order.
    queue: std::collections::VecDeque<(u64, u8)>,
    host_free_us: u64,
    responses: u32,
    /// Responses that lost a byte ([`Faults::drop_byte_of_nth_response`]).
    responses_short: u32,
    frames: u32,
    protocol: u8,
    /// Frames each servo received, by index of `ids`.
    pub frames_per_servo: Vec<u32>,
}

impl IdealServos {
    /// Servos with these IDs at `baud`, echoing (`echo`) or not, answering after
    /// `response_delay_us`.
    pub fn new(ids: &[u8], baud: u32, echo: bool, response_delay_us: u64) -> Self {
        IdealServos {
            baud,
            echo,
            response_delay_us,
            ids: ids.to_vec(),
            targets: vec![24248; ids.len()],
            enabled: vec![0; ids.len()],
            faults: Faults::default(),
            rx: Receiver::new(Direction::Requests),
            queue: Default::default(),
            host_free_us: 0,
            responses: 0,
            responses_short: 0,
            frames: 0,
            protocol: 2,
            frames_per_servo: vec![0; ids.len()],
        }
    }

    /// Sets the faults to inject.
    pub fn with_faults(mut self, faults: Faults) -> Self {
        self.faults = faults;
        self
    }

    /// Changes the faults to inject from now on.
    pub fn set_faults(&mut self, faults: Faults) {
        self.faults = faults;
    }

    /// Sets the protocol version of every servo: 2 (the default) or 1 (old servos).
    pub fn with_protocol(mut self, version: u8) -> Self {
        self.protocol = version;
        self
    }

    /// Responses sent, and of them those that lost a byte on the way
    /// ([`Faults::drop_byte_of_nth_response`]).
    pub fn responses_sent(&self) -> (u32, u32) {
        (self.responses, self.responses_short)
    }

    /// Last target written to the servo with this ID.
    pub fn target_of(&self, id: u8) -> Option<u16> {
        let i = self.ids.iter().position(|&x| x == id)?;
        Some(self.targets[i])
    }

    fn byte_us(&self) -> u64 {
        frame_us(1, self.baud)
    }

    fn respond(&mut self, req: Request, t_end: u64) {
        let Some(i) = self.ids.iter().position(|&x| x == req.id) else {
            return;
        };
        self.frames_per_servo[i] += 1;
        self.answer(i, req, t_end, 0);
    }

    /// Servo `i`'s answer to `req`, starting no earlier than `extra_us` after its delay.
    fn answer(&mut self, i: usize, req: Request, t_end: u64, extra_us: u64) {
        let data = match req.op {
            Operation::Write(p) => {
                if req.register == Register::TargetPosition as u8 && p.len() == 2 {
                    let b = p.as_slice();
                    self.targets[i] = u16::from_le_bytes([b[0], b[1]]);
                }
                if req.register == Register::MotorEnable as u8 && p.len() == 1 {
                    self.enabled[i] = p.as_slice()[0];
                }
                return;
            }
            Operation::Read { .. } if Some(req.id) == self.faults.silent_id => return,
            Operation::Read { .. } if req.register == Register::PresentPosition as u8 => {
                Payload::from_u16(self.targets[i])
            }
            Operation::Read { .. } if req.register == Register::MotorEnable as u8 => {
                Payload::from_u8(self.enabled[i])
            }
            Operation::Read { .. } if req.register == Register::Current as u8 => {
                Payload::from_f32(0.25)
            }
            Operation::Read { .. } if req.register == Register::ProtocolVersion as u8 => {
                if self.protocol >= 2 {
                    Payload::from_u8(self.protocol)
                } else {
                    Payload::EMPTY
                }
            }
            Operation::Read { .. } => return,
        };
        let error = if data.is_empty() {
            ErrorCode::InvalidRequest
        } else {
            ErrorCode::None
        };
        let r = Response {
            id: req.id,
            error,
            data,
        };
        let mut buf = [0u8; 16];
        let Ok(n) = r.emit(&mut buf) else { return };
        self.responses += 1;
        let k = self.faults.corrupt_every_nth_response;
        if k > 0 && self.responses.is_multiple_of(k) {
            buf[n - 3] ^= 0x5A;
        }
        let d = self.faults.drop_byte_of_nth_response;
        let dropped = (d > 0 && self.responses.is_multiple_of(d))
            .then(|| usize::from(self.faults.drop_byte_at).min(n - 1));
        self.responses_short += u32::from(dropped.is_some());
        let start = (t_end + self.response_delay_us + extra_us).max(self.host_free_us);
        let b = self.byte_us();
        for (j, &byte) in buf[..n].iter().enumerate() {
            if dropped != Some(j) {
                self.queue.push_back((start + (j as u64 + 1) * b, byte));
            }
        }
        self.host_free_us = start + n as u64 * b;
    }
}

impl VirtualLine for IdealServos {
    fn send(&mut self, bytes: &[u8], t_us: u64) {
        let b = self.byte_us();
        let start = t_us.max(self.host_free_us);
        self.frames += 1;
        let k = self.faults.corrupt_every_nth_echo;
        let corrupt = k > 0 && self.frames.is_multiple_of(k);
        let d = self.faults.drop_byte_of_nth_echo;
        let dropped = (d > 0 && self.frames.is_multiple_of(d))
            .then(|| usize::from(self.faults.drop_byte_at).min(bytes.len().saturating_sub(1)));
        for (j, &byte) in bytes.iter().enumerate() {
            let at = start + (j as u64 + 1) * b;
            if self.echo && dropped != Some(j) {
                let v = if corrupt && j == bytes.len() / 2 {
                    byte ^ 0x10
                } else {
                    byte
                };
                self.queue.push_back((at, v));
            }
        }
        let end = start + bytes.len() as u64 * b;
        self.host_free_us = end;
        for &byte in bytes {
            let Some(f) = self.rx.push(byte) else {
                continue;
            };
            let mut buf = [0u8; protocol::MAX_FRAME_LEN];
            let len = f.len().min(buf.len());
            buf[..len].copy_from_slice(&f[..len]);
            match AnyRequest::parse_bytes(&buf[..len]) {
                Ok(AnyRequest::Single(req)) => self.respond(req, end),
                Ok(AnyRequest::SyncWrite(w)) if self.protocol >= 2 => {
                    for (id, data) in w.entries() {
                        let Some(i) = self.ids.iter().position(|&x| x == id) else {
                            continue;
                        };
                        self.frames_per_servo[i] += 1;
                        if w.register() == Register::TargetPosition && data.len() == 2 {
                            self.targets[i] = u16::from_le_bytes([data[0], data[1]]);
                        }
                        if w.register() == Register::MotorEnable && data.len() == 1 {
                            self.enabled[i] = data[0];
                        }
                    }
                }
                Ok(AnyRequest::SyncRead(r)) if self.protocol >= 2 => {
                    let slot = r.slot_us(self.baud);
                    for (k, &id) in r.ids().iter().enumerate() {
                        let Some(i) = self.ids.iter().position(|&x| x == id) else {
                            continue;
                        };
                        self.frames_per_servo[i] += 1;
                        let req = Request::read(id, r.register() as u8, r.register().size());
                        self.answer(i, req, end, k as u64 * slot);
                    }
                }
                _ => {}
            }
        }
    }

    fn next_rx_us(&self) -> Option<u64> {
        self.queue.front().map(|&(t, _)| t)
    }

    fn advance(&mut self, t_us: u64, out: &mut [u8]) -> usize {
        let mut n = 0;
        while n < out.len() {
            match self.queue.front() {
                Some(&(t, b)) if t <= t_us => {
                    out[n] = b;
                    n += 1;
                    self.queue.pop_front();
                }
                _ => break,
            }
        }
        n
    }
}
