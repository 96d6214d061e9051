//! The wire codec of the servo bus (thesis 2.5.1, ARCHITECTURE.md section 6).
//!
//! One codec serves both ends of the bus: the firmware parses requests and emits responses,
//! the host bus scheduler emits requests and parses responses. The layout follows smoltcp:
//! field offsets are constants in [`field`], a frame wrapper ([`RequestFrame`],
//! [`ResponseFrame`]) is built with `new_checked` before its accessors are used, and the typed
//! representations ([`Request`], [`Response`]) have `parse` and `emit` into a caller buffer.
//! Nothing here allocates or panics: accessors of an unchecked frame that is too short return
//! zeros or empty slices instead of indexing out of bounds.
//!
//! # Request frame, host to servo
//!
//! ```text
//! offset 0             4    5      6      7      8            8+n
//!        +-------------+----+------+------+------+------------+--------+--------+
//!        | F8 F0 08 00 | ID | R/W  | LEN  | REG  | DATA (n B) | CRC lo | CRC hi |
//!        +-------------+----+------+------+------+------------+--------+--------+
//!  R/W  1 = write: n = LEN data bytes follow;  0 = read: LEN = bytes to read, n = 0
//!  LEN  0..=4;  ID FE = broadcast;  frame length 10 + n (a read: 10, a target write: 12)
//! ```
//!
//! # Response frame, servo to host
//!
//! ```text
//! offset 0             4    5      6      7            7+n
//!        +-------------+----+------+------+------------+--------+--------+
//!        | F8 F0 08 00 | ID | ERR  | LEN  | DATA (n B) | CRC lo | CRC hi |
//!        +-------------+----+------+------+------------+--------+--------+
//!  ERR  0 none, 1 CRC error in the request, 2 protection tripped, 3 invalid request
//!  LEN  n + 2 (data plus CRC), 2..=6;  frame length 9 + n
//! ```
//!
//! Multi-byte values are little-endian, floats IEEE-754 binary32. The CRC is CRC-16/UMTS
//! (poly 0x8005, init 0, no reflection, xorout 0; the Dynamixel 2.0 CRC) over every byte from
//! the header to the last data byte, sent low byte first.
//!
//! # Streaming receiver
//!
//! [`Receiver`] takes the bus one byte at a time. It keeps at most one frame's worth of bytes
//! (14) and classifies the buffer start as "cannot start a frame" (drop one byte), "needs more
//! bytes" or "complete". A complete candidate with a wrong CRC also drops only its first byte,
//! and the rest of the buffer is scanned again. So a real frame is never lost behind garbage,
//! a truncated frame or a false header (a float can contain `F8 F0 08 00`): every byte from
//! its start is still buffered when the candidates before it have been rejected. Impossible
//! field values (R/W not 0/1, LEN over 4, unknown error code) are rejected as soon as that
//! byte arrives, without waiting for the rest. No idle-line timeout is needed for that, so the
//! receiver is independent of the baud rate.

use core::fmt;

use crc::{Crc, CRC_16_UMTS};

/// The four header bytes that start every frame, in wire order.
pub const HEADER: [u8; 4] = [0xF8, 0xF0, 0x08, 0x00];
/// Servo ID that addresses every servo at once. Broadcast writes are applied without a
/// response; broadcast reads are ignored.
pub const BROADCAST_ID: u8 = 0xFE;
/// Largest data field of a frame, in bytes (the `f32` registers).
pub const MAX_DATA_LEN: usize = 4;
/// Size of the CRC field, in bytes.
pub const CRC_LEN: usize = 2;
/// Length of a request without data (a read, or a zero-length write), in bytes.
pub const REQUEST_MIN_LEN: usize = field::REQUEST_DATA + CRC_LEN;
/// Length of the longest request (a 4-byte write), in bytes.
pub const REQUEST_MAX_LEN: usize = REQUEST_MIN_LEN + MAX_DATA_LEN;
/// Length of a response without data, in bytes.
pub const RESPONSE_MIN_LEN: usize = field::RESPONSE_DATA + CRC_LEN;
/// Length of the longest response (a 4-byte read), in bytes.
pub const RESPONSE_MAX_LEN: usize = RESPONSE_MIN_LEN + MAX_DATA_LEN;
/// Longest frame in either direction, in bytes.
pub const MAX_FRAME_LEN: usize = REQUEST_MAX_LEN;
/// Bits on the wire per byte: start bit, 8 data bits, stop bit (8N1).
pub const BITS_PER_BYTE: u32 = 10;

/// Byte offsets of the frame fields.
pub mod field {
    /// A byte range inside a frame.
    pub type Field = core::ops::Range<usize>;

    /// The header, `F8 F0 08 00` (both directions).
    pub const HEADER: Field = 0..4;
    /// Servo ID (both directions).
    pub const ID: usize = 4;
    /// Request: access, 1 = write, 0 = read.
    pub const ACCESS: usize = 5;
    /// Request: number of bytes to write, or to read.
    pub const LENGTH: usize = 6;
    /// Request: register number.
    pub const REGISTER: usize = 7;
    /// Request: first data byte (writes only).
    pub const REQUEST_DATA: usize = 8;
    /// Response: error code.
    pub const ERROR: usize = 5;
    /// Response: data length plus the CRC length (2).
    pub const RESPONSE_LENGTH: usize = 6;
    /// Response: first data byte.
    pub const RESPONSE_DATA: usize = 7;
}

static CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_UMTS);

/// CRC-16/UMTS of `bytes` (the check value of `b"123456789"` is `0xFEE8`).
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC16.checksum(bytes)
}

/// Time one frame of `len` bytes occupies the line at `bits_per_second`, in µs, rounded up.
pub fn frame_time_us(len: usize, bits_per_second: u32) -> u64 {
    let bits = (len as u64).saturating_mul(u64::from(BITS_PER_BYTE));
    let bps = u64::from(bits_per_second.max(1));
    (bits.saturating_mul(1_000_000)).div_ceil(bps)
}

/// Error of parsing a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ParseError {
    /// The buffer is shorter than the frame it starts (or than the fixed fields).
    Truncated,
    /// The first four bytes are not `F8 F0 08 00`.
    BadHeader,
    /// Request: the access byte is neither 0 (read) nor 1 (write).
    BadAccess(u8),
    /// The length byte is impossible (request: over 4; response: under 2 or over 6).
    BadLength(u8),
    /// Response: the error byte is not a known [`ErrorCode`].
    BadErrorCode(u8),
    /// The CRC field does not match the frame contents.
    Crc {
        /// CRC computed over the frame.
        computed: u16,
        /// CRC carried by the frame.
        received: u16,
    },
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Truncated => f.write_str("frame truncated"),
            Self::BadHeader => f.write_str("bad frame header"),
            Self::BadAccess(b) => write!(f, "bad access byte {b:#04x} (want 0 or 1)"),
            Self::BadLength(b) => write!(f, "impossible length byte {b}"),
            Self::BadErrorCode(b) => write!(f, "unknown error code {b}"),
            Self::Crc { computed, received } => {
                write!(
                    f,
                    "CRC mismatch: computed {computed:#06x}, received {received:#06x}"
                )
            }
        }
    }
}

impl core::error::Error for ParseError {}

/// Error of emitting a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum EmitError {
    /// The output buffer is shorter than the frame.
    BufferTooSmall {
        /// Bytes the frame needs.
        needed: usize,
        /// Bytes the buffer has.
        available: usize,
    },
    /// A read request asks for more than [`MAX_DATA_LEN`] bytes.
    ReadTooLong(u8),
}

impl fmt::Display for EmitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BufferTooSmall { needed, available } => {
                write!(f, "buffer too small: need {needed} bytes, have {available}")
            }
            Self::ReadTooLong(n) => write!(f, "read of {n} bytes (at most {MAX_DATA_LEN})"),
        }
    }
}

impl core::error::Error for EmitError {}

/// Error code of a response (thesis table 2.4 plus this project's code 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum ErrorCode {
    /// 0: no error.
    #[default]
    None = 0,
    /// 1: the request arrived with a CRC error.
    Crc = 1,
    /// 2: over-current or over-temperature protection has tripped (latched, motor off).
    Protection = 2,
    /// 3 (this project's extension): invalid request — unknown register, wrong length,
    /// read-only register, value out of range.
    InvalidRequest = 3,
}

impl ErrorCode {
    /// The code for a wire byte, `None` if the byte is not a known code.
    pub const fn from_u8(byte: u8) -> Option<Self> {
        match byte {
            0 => Some(Self::None),
            1 => Some(Self::Crc),
            2 => Some(Self::Protection),
            3 => Some(Self::InvalidRequest),
            _ => None,
        }
    }
}

/// Direction of a register access in a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Access {
    /// 0: read `LEN` bytes of a register.
    Read = 0,
    /// 1: write `LEN` data bytes to a register.
    Write = 1,
}

impl Access {
    /// The access for a wire byte, `None` if it is neither 0 nor 1.
    pub const fn from_u8(byte: u8) -> Option<Self> {
        match byte {
            0 => Some(Self::Read),
            1 => Some(Self::Write),
            _ => None,
        }
    }
}

/// Up to [`MAX_DATA_LEN`] data bytes of a frame, stored inline (no allocation).
#[derive(Clone, Copy, PartialEq, Eq, Default)]
pub struct Payload {
    bytes: [u8; MAX_DATA_LEN],
    len: u8,
}

impl Payload {
    /// An empty payload.
    pub const EMPTY: Self = Self {
        bytes: [0; MAX_DATA_LEN],
        len: 0,
    };

    /// A payload holding a copy of `data`, `None` if it is longer than [`MAX_DATA_LEN`].
    pub fn new(data: &[u8]) -> Option<Self> {
        let mut bytes = [0; MAX_DATA_LEN];
        bytes.get_mut(..data.len())?.copy_from_slice(data);
        Some(Self {
            bytes,
            len: data.len() as u8,
        })
    }

    /// One byte.
    pub const fn from_u8(value: u8) -> Self {
        Self {
            bytes: [value, 0, 0, 0],
            len: 1,
        }
    }

    /// A little-endian `u16`.
    pub const fn from_u16(value: u16) -> Self {
        let [a, b] = value.to_le_bytes();
        Self {
            bytes: [a, b, 0, 0],
            len: 2,
        }
    }

    /// A little-endian IEEE-754 binary32.
    pub const fn from_f32(value: f32) -> Self {
        Self {
            bytes: value.to_le_bytes(),
            len: 4,
        }
    }

    /// The data bytes.
    pub fn as_slice(&self) -> &[u8] {
        self.bytes.get(..usize::from(self.len)).unwrap_or(&[])
    }

    /// Number of data bytes, 0..=4.
    pub const fn len(&self) -> usize {
        self.len as usize
    }

    /// Whether there are no data bytes.
    pub const fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl fmt::Debug for Payload {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_tuple("Payload").field(&self.as_slice()).finish()
    }
}

fn byte_at(buf: &[u8], index: usize) -> u8 {
    buf.get(index).copied().unwrap_or(0)
}

fn set_byte(buf: &mut [u8], index: usize, value: u8) {
    if let Some(b) = buf.get_mut(index) {
        *b = value;
    }
}

fn crc_at(buf: &[u8], crc_offset: usize) -> u16 {
    u16::from_le_bytes([byte_at(buf, crc_offset), byte_at(buf, crc_offset + 1)])
}

fn write_crc(buf: &mut [u8], crc_offset: usize) {
    let crc = crc16(buf.get(..crc_offset).unwrap_or(&[]));
    let [lo, hi] = crc.to_le_bytes();
    set_byte(buf, crc_offset, lo);
    set_byte(buf, crc_offset + 1, hi);
}

fn check_crc(buf: &[u8], crc_offset: usize) -> Result<(), ParseError> {
    let computed = crc16(buf.get(..crc_offset).ok_or(ParseError::Truncated)?);
    let received = crc_at(buf, crc_offset);
    if computed == received {
        Ok(())
    } else {
        Err(ParseError::Crc { computed, received })
    }
}

fn check_header(buf: &[u8]) -> Result<(), ParseError> {
    match buf.get(field::HEADER) {
        None => Err(ParseError::Truncated),
        Some(h) if h == HEADER => Ok(()),
        Some(_) => Err(ParseError::BadHeader),
    }
}

/// Total length of a request whose access byte and length byte are given, `None` if they are
/// impossible.
pub const fn request_len(access: u8, length: u8) -> Option<usize> {
    if length as usize > MAX_DATA_LEN {
        return None;
    }
    match access {
        0 => Some(REQUEST_MIN_LEN),
        1 => Some(REQUEST_MIN_LEN + length as usize),
        _ => None,
    }
}

/// Total length of a response whose length byte is given, `None` if it is impossible.
pub const fn response_len(length: u8) -> Option<usize> {
    let length = length as usize;
    if length < CRC_LEN || length > MAX_DATA_LEN + CRC_LEN {
        return None;
    }
    Some(field::RESPONSE_DATA + length)
}

/// A byte buffer read as a request frame (smoltcp style).
#[derive(Debug, Clone)]
pub struct RequestFrame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> RequestFrame<T> {
    /// Wraps a buffer without checking it. Accessors never panic, but read zeros or empty
    /// slices where the buffer is too short; use [`RequestFrame::new_checked`] on input.
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wraps a buffer after [`RequestFrame::check`]: the header, access and length fields are
    /// valid and the buffer holds the whole frame (it may be longer). The CRC is not checked
    /// here ([`RequestFrame::check_crc`], [`Request::parse`]).
    ///
    /// # Errors
    /// [`ParseError::Truncated`], [`ParseError::BadHeader`], [`ParseError::BadAccess`],
    /// [`ParseError::BadLength`].
    pub fn new_checked(buffer: T) -> Result<Self, ParseError> {
        let frame = Self::new_unchecked(buffer);
        frame.check()?;
        Ok(frame)
    }

    /// Checks the structure (see [`RequestFrame::new_checked`]).
    ///
    /// # Errors
    /// As [`RequestFrame::new_checked`].
    pub fn check(&self) -> Result<(), ParseError> {
        let buf = self.buffer.as_ref();
        if buf.len() < field::REQUEST_DATA {
            return Err(ParseError::Truncated);
        }
        check_header(buf)?;
        let access = byte_at(buf, field::ACCESS);
        if Access::from_u8(access).is_none() {
            return Err(ParseError::BadAccess(access));
        }
        let length = byte_at(buf, field::LENGTH);
        let total = request_len(access, length).ok_or(ParseError::BadLength(length))?;
        if buf.len() < total {
            return Err(ParseError::Truncated);
        }
        Ok(())
    }

    /// The wrapped buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// Servo ID ([`BROADCAST_ID`] for all servos).
    pub fn id(&self) -> u8 {
        byte_at(self.buffer.as_ref(), field::ID)
    }

    /// Raw access byte.
    pub fn access_byte(&self) -> u8 {
        byte_at(self.buffer.as_ref(), field::ACCESS)
    }

    /// Access, `None` for an invalid byte.
    pub fn access(&self) -> Option<Access> {
        Access::from_u8(self.access_byte())
    }

    /// Length byte: bytes to write, or bytes to read.
    pub fn length(&self) -> u8 {
        byte_at(self.buffer.as_ref(), field::LENGTH)
    }

    /// Register number.
    pub fn register(&self) -> u8 {
        byte_at(self.buffer.as_ref(), field::REGISTER)
    }

    /// Length of the whole frame in bytes, from the access and length fields (the minimum
    /// length if they are invalid).
    pub fn frame_len(&self) -> usize {
        request_len(self.access_byte(), self.length()).unwrap_or(REQUEST_MIN_LEN)
    }

    /// Data bytes (empty for a read).
    pub fn data(&self) -> &[u8] {
        let n = match self.access() {
            Some(Access::Write) => usize::from(self.length()).min(MAX_DATA_LEN),
            _ => 0,
        };
        let start = field::REQUEST_DATA;
        self.buffer.as_ref().get(start..start + n).unwrap_or(&[])
    }

    /// The CRC carried by the frame.
    pub fn crc(&self) -> u16 {
        crc_at(self.buffer.as_ref(), self.frame_len() - CRC_LEN)
    }

    /// Verifies the CRC.
    ///
    /// # Errors
    /// [`ParseError::Crc`] on a mismatch, [`ParseError::Truncated`] if the buffer is short.
    pub fn check_crc(&self) -> Result<(), ParseError> {
        let buf = self.buffer.as_ref();
        let len = self.frame_len();
        check_crc(buf.get(..len).ok_or(ParseError::Truncated)?, len - CRC_LEN)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> RequestFrame<T> {
    /// Writes the header bytes.
    pub fn set_header(&mut self) {
        if let Some(h) = self.buffer.as_mut().get_mut(field::HEADER) {
            h.copy_from_slice(&HEADER);
        }
    }

    /// Sets the servo ID.
    pub fn set_id(&mut self, id: u8) {
        set_byte(self.buffer.as_mut(), field::ID, id);
    }

    /// Sets the access byte.
    pub fn set_access(&mut self, access: Access) {
        set_byte(self.buffer.as_mut(), field::ACCESS, access as u8);
    }

    /// Sets the length byte.
    pub fn set_length(&mut self, length: u8) {
        set_byte(self.buffer.as_mut(), field::LENGTH, length);
    }

    /// Sets the register number.
    pub fn set_register(&mut self, register: u8) {
        set_byte(self.buffer.as_mut(), field::REGISTER, register);
    }

    /// Mutable data bytes (sized by the access and length fields, so set those first).
    pub fn data_mut(&mut self) -> &mut [u8] {
        let n = match self.access() {
            Some(Access::Write) => usize::from(self.length()).min(MAX_DATA_LEN),
            _ => 0,
        };
        let start = field::REQUEST_DATA;
        self.buffer
            .as_mut()
            .get_mut(start..start + n)
            .unwrap_or(&mut [])
    }

    /// Computes and writes the CRC over the frame's other fields.
    pub fn fill_crc(&mut self) {
        let len = self.frame_len();
        write_crc(self.buffer.as_mut(), len - CRC_LEN);
    }
}

/// What a request asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Operation {
    /// Read `len` bytes of the register (0..=4).
    Read {
        /// Bytes to read.
        len: u8,
    },
    /// Write the payload to the register.
    Write(Payload),
}

/// A request, host to servo (typed form of [`RequestFrame`]).
///
/// The register is kept as the raw byte: a request for an unknown register is a valid frame
/// that the servo answers with [`ErrorCode::InvalidRequest`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Request {
    /// Servo ID, or [`BROADCAST_ID`].
    pub id: u8,
    /// Register number.
    pub register: u8,
    /// Read or write.
    pub op: Operation,
}

impl Request {
    /// A read of `len` bytes of `register`.
    pub const fn read(id: u8, register: u8, len: u8) -> Self {
        Self {
            id,
            register,
            op: Operation::Read { len },
        }
    }

    /// A write of `data` to `register`.
    pub const fn write(id: u8, register: u8, data: Payload) -> Self {
        Self {
            id,
            register,
            op: Operation::Write(data),
        }
    }

    /// Parses a checked frame, verifying its CRC.
    ///
    /// # Errors
    /// Any structural error (if the frame was not built with `new_checked`) and
    /// [`ParseError::Crc`].
    pub fn parse<T: AsRef<[u8]>>(frame: &RequestFrame<T>) -> Result<Self, ParseError> {
        frame.check()?;
        frame.check_crc()?;
        let op = match frame.access() {
            Some(Access::Write) => {
                Operation::Write(Payload::new(frame.data()).ok_or(ParseError::Truncated)?)
            }
            Some(Access::Read) => Operation::Read {
                len: frame.length(),
            },
            None => return Err(ParseError::BadAccess(frame.access_byte())),
        };
        Ok(Self {
            id: frame.id(),
            register: frame.register(),
            op,
        })
    }

    /// Parses a byte slice holding one request (convenience for `new_checked` + `parse`).
    ///
    /// # Errors
    /// As [`RequestFrame::new_checked`] and [`Request::parse`].
    pub fn parse_bytes(bytes: &[u8]) -> Result<Self, ParseError> {
        Self::parse(&RequestFrame::new_checked(bytes)?)
    }

    /// Length of the emitted frame, in bytes.
    pub fn buffer_len(&self) -> usize {
        match self.op {
            Operation::Read { .. } => REQUEST_MIN_LEN,
            Operation::Write(data) => REQUEST_MIN_LEN + data.len(),
        }
    }

    /// Writes the frame, CRC included, to the start of `buf`; returns its length.
    ///
    /// # Errors
    /// [`EmitError::BufferTooSmall`], [`EmitError::ReadTooLong`].
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, EmitError> {
        let needed = self.buffer_len();
        let available = buf.len();
        let out = buf
            .get_mut(..needed)
            .ok_or(EmitError::BufferTooSmall { needed, available })?;
        let mut frame = RequestFrame::new_unchecked(out);
        frame.set_header();
        frame.set_id(self.id);
        frame.set_register(self.register);
        match self.op {
            Operation::Read { len } => {
                if usize::from(len) > MAX_DATA_LEN {
                    return Err(EmitError::ReadTooLong(len));
                }
                frame.set_access(Access::Read);
                frame.set_length(len);
            }
            Operation::Write(data) => {
                frame.set_access(Access::Write);
                frame.set_length(data.len() as u8);
                frame.data_mut().copy_from_slice(data.as_slice());
            }
        }
        frame.fill_crc();
        Ok(needed)
    }
}

/// A byte buffer read as a response frame (smoltcp style).
#[derive(Debug, Clone)]
pub struct ResponseFrame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> ResponseFrame<T> {
    /// Wraps a buffer without checking it (accessors never panic; see
    /// [`RequestFrame::new_unchecked`]).
    pub const fn new_unchecked(buffer: T) -> Self {
        Self { buffer }
    }

    /// Wraps a buffer after [`ResponseFrame::check`]: header, error and length fields valid,
    /// the whole frame present. The CRC is not checked here.
    ///
    /// # Errors
    /// [`ParseError::Truncated`], [`ParseError::BadHeader`], [`ParseError::BadErrorCode`],
    /// [`ParseError::BadLength`].
    pub fn new_checked(buffer: T) -> Result<Self, ParseError> {
        let frame = Self::new_unchecked(buffer);
        frame.check()?;
        Ok(frame)
    }

    /// Checks the structure (see [`ResponseFrame::new_checked`]).
    ///
    /// # Errors
    /// As [`ResponseFrame::new_checked`].
    pub fn check(&self) -> Result<(), ParseError> {
        let buf = self.buffer.as_ref();
        if buf.len() < field::RESPONSE_DATA {
            return Err(ParseError::Truncated);
        }
        check_header(buf)?;
        let error = byte_at(buf, field::ERROR);
        if ErrorCode::from_u8(error).is_none() {
            return Err(ParseError::BadErrorCode(error));
        }
        let length = byte_at(buf, field::RESPONSE_LENGTH);
        let total = response_len(length).ok_or(ParseError::BadLength(length))?;
        if buf.len() < total {
            return Err(ParseError::Truncated);
        }
        Ok(())
    }

    /// The wrapped buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// Servo ID of the sender.
    pub fn id(&self) -> u8 {
        byte_at(self.buffer.as_ref(), field::ID)
    }

    /// Raw error byte.
    pub fn error_byte(&self) -> u8 {
        byte_at(self.buffer.as_ref(), field::ERROR)
    }

    /// Length byte (data bytes + 2).
    pub fn length(&self) -> u8 {
        byte_at(self.buffer.as_ref(), field::RESPONSE_LENGTH)
    }

    /// Length of the whole frame in bytes (the minimum if the length field is invalid).
    pub fn frame_len(&self) -> usize {
        response_len(self.length()).unwrap_or(RESPONSE_MIN_LEN)
    }

    /// Data bytes.
    pub fn data(&self) -> &[u8] {
        let start = field::RESPONSE_DATA;
        let end = self.frame_len() - CRC_LEN;
        self.buffer.as_ref().get(start..end).unwrap_or(&[])
    }

    /// The CRC carried by the frame.
    pub fn crc(&self) -> u16 {
        crc_at(self.buffer.as_ref(), self.frame_len() - CRC_LEN)
    }

    /// Verifies the CRC.
    ///
    /// # Errors
    /// [`ParseError::Crc`] on a mismatch, [`ParseError::Truncated`] if the buffer is short.
    pub fn check_crc(&self) -> Result<(), ParseError> {
        let buf = self.buffer.as_ref();
        let len = self.frame_len();
        check_crc(buf.get(..len).ok_or(ParseError::Truncated)?, len - CRC_LEN)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> ResponseFrame<T> {
    /// Writes the header bytes.
    pub fn set_header(&mut self) {
        if let Some(h) = self.buffer.as_mut().get_mut(field::HEADER) {
            h.copy_from_slice(&HEADER);
        }
    }

    /// Sets the servo ID.
    pub fn set_id(&mut self, id: u8) {
        set_byte(self.buffer.as_mut(), field::ID, id);
    }

    /// Sets the error byte.
    pub fn set_error(&mut self, error: ErrorCode) {
        set_byte(self.buffer.as_mut(), field::ERROR, error as u8);
    }

    /// Sets the length byte (data bytes + 2).
    pub fn set_length(&mut self, length: u8) {
        set_byte(self.buffer.as_mut(), field::RESPONSE_LENGTH, length);
    }

    /// Mutable data bytes (sized by the length field, so set it first).
    pub fn data_mut(&mut self) -> &mut [u8] {
        let start = field::RESPONSE_DATA;
        let end = self.frame_len() - CRC_LEN;
        self.buffer.as_mut().get_mut(start..end).unwrap_or(&mut [])
    }

    /// Computes and writes the CRC over the frame's other fields.
    pub fn fill_crc(&mut self) {
        let len = self.frame_len();
        write_crc(self.buffer.as_mut(), len - CRC_LEN);
    }
}

/// A response, servo to host (typed form of [`ResponseFrame`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Response {
    /// ID of the answering servo.
    pub id: u8,
    /// Error code.
    pub error: ErrorCode,
    /// Data read (empty for write acknowledgements and error answers without data).
    pub data: Payload,
}

impl Response {
    /// Parses a checked frame, verifying its CRC.
    ///
    /// # Errors
    /// Any structural error (if the frame was not built with `new_checked`) and
    /// [`ParseError::Crc`].
    pub fn parse<T: AsRef<[u8]>>(frame: &ResponseFrame<T>) -> Result<Self, ParseError> {
        frame.check()?;
        frame.check_crc()?;
        let error = ErrorCode::from_u8(frame.error_byte())
            .ok_or(ParseError::BadErrorCode(frame.error_byte()))?;
        let data = Payload::new(frame.data()).ok_or(ParseError::Truncated)?;
        Ok(Self {
            id: frame.id(),
            error,
            data,
        })
    }

    /// Parses a byte slice holding one response (`new_checked` + `parse`).
    ///
    /// # Errors
    /// As [`ResponseFrame::new_checked`] and [`Response::parse`].
    pub fn parse_bytes(bytes: &[u8]) -> Result<Self, ParseError> {
        Self::parse(&ResponseFrame::new_checked(bytes)?)
    }

    /// Length of the emitted frame, in bytes.
    pub fn buffer_len(&self) -> usize {
        RESPONSE_MIN_LEN + self.data.len()
    }

    /// Writes the frame, CRC included, to the start of `buf`; returns its length.
    ///
    /// # Errors
    /// [`EmitError::BufferTooSmall`].
    pub fn emit(&self, buf: &mut [u8]) -> Result<usize, EmitError> {
        let needed = self.buffer_len();
        let available = buf.len();
        let out = buf
            .get_mut(..needed)
            .ok_or(EmitError::BufferTooSmall { needed, available })?;
        let mut frame = ResponseFrame::new_unchecked(out);
        frame.set_header();
        frame.set_id(self.id);
        frame.set_error(self.error);
        frame.set_length((self.data.len() + CRC_LEN) as u8);
        frame.data_mut().copy_from_slice(self.data.as_slice());
        frame.fill_crc();
        Ok(needed)
    }
}

/// Which frame layout a [`Receiver`] expects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Host-to-servo requests (the firmware's receiver).
    Requests,
    /// Servo-to-host responses (the host's receiver).
    Responses,
}

/// Counters of a [`Receiver`]. Every byte pushed is accounted for exactly once:
/// `bytes == frame_bytes + dropped() + buffered`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReceiverCounters {
    /// Bytes pushed.
    pub bytes: u64,
    /// Complete frames with a good CRC yielded.
    pub frames: u64,
    /// Bytes of the frames yielded.
    pub frame_bytes: u64,
    /// Bytes dropped because they do not continue a header (garbage between frames).
    pub garbage: u64,
    /// Candidates dropped for an access byte other than 0/1 (requests).
    pub bad_access: u64,
    /// Candidates dropped for an impossible length byte.
    pub bad_length: u64,
    /// Candidates dropped for an unknown error code (responses).
    pub bad_error_code: u64,
    /// Complete candidates dropped for a CRC mismatch (each drops one byte).
    pub crc_errors: u64,
    /// Bytes discarded by [`Receiver::reset`].
    pub reset_bytes: u64,
}

impl ReceiverCounters {
    /// All bytes dropped, for any reason.
    pub const fn dropped(&self) -> u64 {
        self.garbage
            + self.bad_access
            + self.bad_length
            + self.bad_error_code
            + self.crc_errors
            + self.reset_bytes
    }
}

/// The fixed fields of a complete candidate frame whose CRC did not match.
///
/// The firmware uses it to decide whether to answer with error 1 (see the crate docs): the
/// fields are only plausible, since a corrupt frame cannot be trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CrcMismatch {
    /// ID byte.
    pub id: u8,
    /// Access byte (requests) or error byte (responses).
    pub kind: u8,
    /// Length byte.
    pub length: u8,
    /// Register byte (requests); first data byte or CRC byte (responses).
    pub register: u8,
}

/// Streaming frame receiver: push bus bytes one at a time, get complete frames with a good
/// CRC back. See the module docs for the resynchronisation rule.
#[derive(Debug, Clone)]
pub struct Receiver {
    direction: Direction,
    buf: [u8; MAX_FRAME_LEN],
    len: usize,
    /// Length of the frame yielded by the previous push, removed at the next push.
    yielded: usize,
    last_mismatch: Option<CrcMismatch>,
    counters: ReceiverCounters,
}

enum Candidate {
    NeedMore,
    Drop(DropReason),
    Complete(usize),
}

enum DropReason {
    Garbage,
    Access,
    Length,
    ErrorCode,
}

impl Receiver {
    /// A receiver for frames of the given direction.
    pub const fn new(direction: Direction) -> Self {
        Self {
            direction,
            buf: [0; MAX_FRAME_LEN],
            len: 0,
            yielded: 0,
            last_mismatch: None,
            counters: ReceiverCounters {
                bytes: 0,
                frames: 0,
                frame_bytes: 0,
                garbage: 0,
                bad_access: 0,
                bad_length: 0,
                bad_error_code: 0,
                crc_errors: 0,
                reset_bytes: 0,
            },
        }
    }

    /// The direction this receiver parses.
    pub const fn direction(&self) -> Direction {
        self.direction
    }

    /// Counters since construction.
    pub const fn counters(&self) -> &ReceiverCounters {
        &self.counters
    }

    /// Bytes held that may start a frame (not yet accounted as frame or dropped).
    pub const fn buffered(&self) -> usize {
        self.len - self.yielded
    }

    /// Discards buffered bytes (e.g. after a baud-rate change, when they were sampled at the
    /// wrong rate). They are counted in [`ReceiverCounters::reset_bytes`].
    pub fn reset(&mut self) {
        self.consume_yielded();
        self.counters.reset_bytes += self.len as u64;
        self.len = 0;
        self.last_mismatch = None;
    }

    /// The first CRC mismatch found while handling the latest [`Receiver::push`], if any.
    pub const fn last_crc_mismatch(&self) -> Option<CrcMismatch> {
        self.last_mismatch
    }

    /// Takes one byte from the bus; returns a complete frame with a good CRC if this byte
    /// completed one. The slice is valid until the next call and always passes
    /// `RequestFrame::new_checked` (or `ResponseFrame::new_checked`) and the CRC check.
    ///
    /// At most one frame can complete per byte: after a frame is yielded at most
    /// `MAX_FRAME_LEN - min frame length` (4) bytes remain, fewer than any frame.
    pub fn push(&mut self, byte: u8) -> Option<&[u8]> {
        self.consume_yielded();
        self.last_mismatch = None;
        self.counters.bytes += 1;
        if self.len >= MAX_FRAME_LEN {
            // Unreachable by the scan invariant (a candidate is decided by its 14th byte);
            // kept so that no input can index out of bounds.
            self.drop_front();
            self.counters.garbage += 1;
        }
        if let Some(slot) = self.buf.get_mut(self.len) {
            *slot = byte;
            self.len += 1;
        }
        self.scan()
    }

    fn consume_yielded(&mut self) {
        if self.yielded > 0 {
            let n = self.yielded.min(self.len);
            self.buf.copy_within(n..self.len, 0);
            self.len -= n;
            self.yielded = 0;
        }
    }

    fn drop_front(&mut self) {
        if self.len > 0 {
            self.buf.copy_within(1..self.len, 0);
            self.len -= 1;
        }
    }

    fn classify(&self) -> Candidate {
        let buf = self.buf.get(..self.len).unwrap_or(&[]);
        for (b, h) in buf.iter().zip(HEADER.iter()) {
            if b != h {
                return Candidate::Drop(DropReason::Garbage);
            }
        }
        let (Some(&kind), Some(&length)) = (buf.get(field::ACCESS), buf.get(field::LENGTH)) else {
            // Check what is known so far so that impossible bytes drop at once.
            if let Some(&kind) = buf.get(field::ACCESS) {
                if !self.kind_ok(kind) {
                    return self.kind_reason();
                }
            }
            return Candidate::NeedMore;
        };
        if !self.kind_ok(kind) {
            return self.kind_reason();
        }
        let total = match self.direction {
            Direction::Requests => request_len(kind, length),
            Direction::Responses => response_len(length),
        };
        match total {
            None => Candidate::Drop(DropReason::Length),
            Some(total) if buf.len() >= total => Candidate::Complete(total),
            Some(_) => Candidate::NeedMore,
        }
    }

    fn kind_ok(&self, kind: u8) -> bool {
        match self.direction {
            Direction::Requests => Access::from_u8(kind).is_some(),
            Direction::Responses => ErrorCode::from_u8(kind).is_some(),
        }
    }

    fn kind_reason(&self) -> Candidate {
        match self.direction {
            Direction::Requests => Candidate::Drop(DropReason::Access),
            Direction::Responses => Candidate::Drop(DropReason::ErrorCode),
        }
    }

    fn scan(&mut self) -> Option<&[u8]> {
        loop {
            if self.len == 0 {
                return None;
            }
            match self.classify() {
                Candidate::NeedMore => return None,
                Candidate::Drop(reason) => {
                    match reason {
                        DropReason::Garbage => self.counters.garbage += 1,
                        DropReason::Access => self.counters.bad_access += 1,
                        DropReason::Length => self.counters.bad_length += 1,
                        DropReason::ErrorCode => self.counters.bad_error_code += 1,
                    }
                    self.drop_front();
                }
                Candidate::Complete(total) => {
                    let frame = self.buf.get(..total).unwrap_or(&[]);
                    if check_crc(frame, total - CRC_LEN).is_ok() {
                        self.counters.frames += 1;
                        self.counters.frame_bytes += total as u64;
                        self.yielded = total;
                        return self.buf.get(..total);
                    }
                    self.counters.crc_errors += 1;
                    if self.last_mismatch.is_none() {
                        self.last_mismatch = Some(CrcMismatch {
                            id: byte_at(frame, field::ID),
                            kind: byte_at(frame, field::ACCESS),
                            length: byte_at(frame, field::LENGTH),
                            register: byte_at(frame, field::REGISTER),
                        });
                    }
                    self.drop_front();
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Golden frames written by hand from ARCHITECTURE.md section 6; the CRCs were computed
    /// with an independent bitwise CRC-16/UMTS in Python (poly 0x8005, init 0, which gives
    /// 0xFEE8 for "123456789").
    const WRITE_TARGET_24248_TO_5: [u8; 12] = [
        0xF8, 0xF0, 0x08, 0x00, 0x05, 0x01, 0x02, 0x04, 0xB8, 0x5E, 0x79, 0x2F,
    ];
    const READ_POSITION_OF_5: [u8; 10] =
        [0xF8, 0xF0, 0x08, 0x00, 0x05, 0x00, 0x02, 0x03, 0x32, 0xF5];
    const RESPONSE_POSITION_24248_FROM_5: [u8; 11] = [
        0xF8, 0xF0, 0x08, 0x00, 0x05, 0x00, 0x04, 0xB8, 0x5E, 0x8B, 0x2B,
    ];
    const RESPONSE_ACK_FROM_5: [u8; 9] = [0xF8, 0xF0, 0x08, 0x00, 0x05, 0x00, 0x02, 0xF4, 0x74];
    const RESPONSE_CRC_ERROR_FROM_5: [u8; 9] =
        [0xF8, 0xF0, 0x08, 0x00, 0x05, 0x01, 0x02, 0xF7, 0xF2];
    const BROADCAST_MOTOR_ON: [u8; 11] = [
        0xF8, 0xF0, 0x08, 0x00, 0xFE, 0x01, 0x01, 0x05, 0x01, 0xCF, 0x99,
    ];
    const WRITE_KP_4_TO_7: [u8; 14] = [
        0xF8, 0xF0, 0x08, 0x00, 0x07, 0x01, 0x04, 0x07, 0x00, 0x00, 0x80, 0x40, 0xB0, 0xB6,
    ];
    const RESPONSE_CURRENT_1_25_FROM_3_PROTECTION: [u8; 13] = [
        0xF8, 0xF0, 0x08, 0x00, 0x03, 0x02, 0x06, 0x00, 0x00, 0xA0, 0x3F, 0x8F, 0x2B,
    ];

    fn emit_req(r: &Request) -> ([u8; MAX_FRAME_LEN], usize) {
        let mut buf = [0; MAX_FRAME_LEN];
        let n = r.emit(&mut buf).unwrap();
        (buf, n)
    }

    fn emit_resp(r: &Response) -> ([u8; MAX_FRAME_LEN], usize) {
        let mut buf = [0; MAX_FRAME_LEN];
        let n = r.emit(&mut buf).unwrap();
        (buf, n)
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16(b"123456789"), 0xFEE8);
    }

    #[test]
    fn golden_requests_emit() {
        let (b, n) = emit_req(&Request::write(5, 4, Payload::from_u16(24248)));
        assert_eq!(n, 12, "a target write is 12 bytes");
        assert_eq!(&b[..n], &WRITE_TARGET_24248_TO_5);
        let (b, n) = emit_req(&Request::read(5, 3, 2));
        assert_eq!(&b[..n], &READ_POSITION_OF_5);
        let (b, n) = emit_req(&Request::write(BROADCAST_ID, 5, Payload::from_u8(1)));
        assert_eq!(&b[..n], &BROADCAST_MOTOR_ON);
        let (b, n) = emit_req(&Request::write(7, 7, Payload::from_f32(4.0)));
        assert_eq!(&b[..n], &WRITE_KP_4_TO_7);
    }

    #[test]
    fn golden_responses_emit() {
        let r = Response {
            id: 5,
            error: ErrorCode::None,
            data: Payload::from_u16(24248),
        };
        let (b, n) = emit_resp(&r);
        assert_eq!(&b[..n], &RESPONSE_POSITION_24248_FROM_5);
        let r = Response {
            id: 5,
            error: ErrorCode::None,
            data: Payload::EMPTY,
        };
        let (b, n) = emit_resp(&r);
        assert_eq!(&b[..n], &RESPONSE_ACK_FROM_5);
        let r = Response {
            id: 5,
            error: ErrorCode::Crc,
            data: Payload::EMPTY,
        };
        let (b, n) = emit_resp(&r);
        assert_eq!(&b[..n], &RESPONSE_CRC_ERROR_FROM_5);
        let r = Response {
            id: 3,
            error: ErrorCode::Protection,
            data: Payload::from_f32(1.25),
        };
        let (b, n) = emit_resp(&r);
        assert_eq!(&b[..n], &RESPONSE_CURRENT_1_25_FROM_3_PROTECTION);
    }

    #[test]
    fn golden_frames_parse() {
        let r = Request::parse_bytes(&WRITE_TARGET_24248_TO_5).unwrap();
        assert_eq!(r, Request::write(5, 4, Payload::from_u16(24248)));
        let f = RequestFrame::new_checked(&WRITE_TARGET_24248_TO_5[..]).unwrap();
        assert_eq!(
            (f.id(), f.access(), f.length(), f.register()),
            (5, Some(Access::Write), 2, 4)
        );
        assert_eq!(f.data(), &[0xB8, 0x5E]);
        assert_eq!(f.crc(), 0x2F79);
        let r = Request::parse_bytes(&READ_POSITION_OF_5).unwrap();
        assert_eq!(r, Request::read(5, 3, 2));
        let r = Response::parse_bytes(&RESPONSE_POSITION_24248_FROM_5).unwrap();
        assert_eq!(r.data.as_slice(), &24248u16.to_le_bytes());
        let r = Response::parse_bytes(&RESPONSE_CURRENT_1_25_FROM_3_PROTECTION).unwrap();
        assert_eq!((r.id, r.error), (3, ErrorCode::Protection));
        assert_eq!(r.data.as_slice(), &1.25f32.to_le_bytes());
    }

    #[test]
    fn parse_errors() {
        let mut bad = WRITE_TARGET_24248_TO_5;
        bad[9] ^= 0x01;
        assert!(matches!(
            Request::parse_bytes(&bad),
            Err(ParseError::Crc { .. })
        ));
        assert_eq!(Request::parse_bytes(&bad[..11]), Err(ParseError::Truncated));
        assert_eq!(Request::parse_bytes(&bad[..3]), Err(ParseError::Truncated));
        let mut hdr = READ_POSITION_OF_5;
        hdr[2] = 0x09;
        assert_eq!(Request::parse_bytes(&hdr), Err(ParseError::BadHeader));
        let mut acc = READ_POSITION_OF_5;
        acc[5] = 2;
        assert_eq!(Request::parse_bytes(&acc), Err(ParseError::BadAccess(2)));
        let mut len = READ_POSITION_OF_5;
        len[6] = 5;
        assert_eq!(Request::parse_bytes(&len), Err(ParseError::BadLength(5)));
        let mut len = RESPONSE_ACK_FROM_5;
        len[6] = 1;
        assert_eq!(Response::parse_bytes(&len), Err(ParseError::BadLength(1)));
        let mut code = RESPONSE_ACK_FROM_5;
        code[5] = 4;
        assert_eq!(
            Response::parse_bytes(&code),
            Err(ParseError::BadErrorCode(4))
        );
        // A longer buffer is fine (smoltcp style); the frame ends where its length says.
        let mut long = [0u8; 14];
        long[..10].copy_from_slice(&READ_POSITION_OF_5);
        assert_eq!(Request::parse_bytes(&long).unwrap(), Request::read(5, 3, 2));
    }

    #[test]
    fn emit_errors() {
        let mut small = [0u8; 11];
        let r = Request::write(1, 4, Payload::from_u16(7000));
        assert_eq!(
            r.emit(&mut small),
            Err(EmitError::BufferTooSmall {
                needed: 12,
                available: 11
            })
        );
        let mut buf = [0u8; 14];
        assert_eq!(
            Request::read(1, 3, 5).emit(&mut buf),
            Err(EmitError::ReadTooLong(5))
        );
        assert!(Payload::new(&[1, 2, 3, 4, 5]).is_none());
    }

    #[test]
    fn unchecked_accessors_never_panic() {
        let f = RequestFrame::new_unchecked(&[0xF8u8][..]);
        assert_eq!((f.id(), f.length(), f.register(), f.crc()), (0, 0, 0, 0));
        assert!(f.data().is_empty());
        assert!(f.check_crc().is_err());
        let g = ResponseFrame::new_unchecked(&[][..]);
        assert_eq!((g.id(), g.error_byte(), g.crc()), (0, 0, 0));
        assert!(g.data().is_empty());
        let mut empty: [u8; 0] = [];
        let mut m = RequestFrame::new_unchecked(&mut empty[..]);
        m.set_header();
        m.set_id(3);
        m.fill_crc();
        assert!(m.data_mut().is_empty());
    }

    fn feed(rx: &mut Receiver, bytes: &[u8], out: &mut std::vec::Vec<std::vec::Vec<u8>>) {
        for &b in bytes {
            if let Some(f) = rx.push(b) {
                out.push(f.to_vec());
            }
        }
    }

    fn check_accounting(rx: &Receiver) {
        let c = rx.counters();
        assert_eq!(
            c.bytes,
            c.frame_bytes + c.dropped() + rx.buffered() as u64,
            "{c:?}"
        );
    }

    #[test]
    fn receiver_yields_back_to_back_frames() {
        let mut rx = Receiver::new(Direction::Requests);
        let mut out = std::vec::Vec::new();
        feed(&mut rx, &WRITE_TARGET_24248_TO_5, &mut out);
        feed(&mut rx, &READ_POSITION_OF_5, &mut out);
        feed(&mut rx, &WRITE_KP_4_TO_7, &mut out);
        assert_eq!(
            out,
            [
                &WRITE_TARGET_24248_TO_5[..],
                &READ_POSITION_OF_5,
                &WRITE_KP_4_TO_7
            ]
        );
        assert_eq!(rx.counters().dropped(), 0);
        check_accounting(&rx);
    }

    #[test]
    fn receiver_resyncs_after_garbage_and_partial_frames() {
        let mut rx = Receiver::new(Direction::Requests);
        let mut out = std::vec::Vec::new();
        feed(&mut rx, &[0x00, 0xF8, 0x13, 0xF8, 0xF0], &mut out);
        // Truncated frame: header, ID, access, length 2 ... then the next frame starts.
        feed(&mut rx, &WRITE_TARGET_24248_TO_5[..9], &mut out);
        feed(&mut rx, &READ_POSITION_OF_5, &mut out);
        feed(&mut rx, &[0xF8, 0xF0, 0x08, 0x00, 0x05, 0x07], &mut out); // bad access byte
        feed(&mut rx, &WRITE_TARGET_24248_TO_5, &mut out);
        assert_eq!(out, [&READ_POSITION_OF_5[..], &WRITE_TARGET_24248_TO_5]);
        let c = rx.counters();
        assert!(
            c.garbage > 0 && c.bad_access == 1 && c.crc_errors >= 1,
            "{c:?}"
        );
        check_accounting(&rx);
    }

    #[test]
    fn receiver_false_header_inside_float_data() {
        // A K_P write whose float is the header pattern, received out of sync (its first byte
        // lost): the false header in the data must not hide the next frame.
        let mut kp = [0u8; 14];
        let n = Request::write(7, 7, Payload::new(&HEADER).unwrap())
            .emit(&mut kp)
            .unwrap();
        let mut rx = Receiver::new(Direction::Requests);
        let mut out = std::vec::Vec::new();
        feed(&mut rx, &kp[1..n], &mut out);
        feed(&mut rx, &READ_POSITION_OF_5, &mut out);
        assert_eq!(out, [&READ_POSITION_OF_5[..]]);
        // In sync, the same frame is one good frame.
        let mut rx = Receiver::new(Direction::Requests);
        let mut out = std::vec::Vec::new();
        feed(&mut rx, &kp[..n], &mut out);
        assert_eq!(out, [&kp[..n]]);
        check_accounting(&rx);
    }

    #[test]
    fn receiver_reports_crc_mismatch_fields() {
        let mut rx = Receiver::new(Direction::Requests);
        let mut bad = READ_POSITION_OF_5;
        bad[8] ^= 0xFF;
        let mut seen = None;
        for &b in &bad {
            assert!(rx.push(b).is_none());
            seen = seen.or(rx.last_crc_mismatch());
        }
        assert_eq!(
            seen,
            Some(CrcMismatch {
                id: 5,
                kind: 0,
                length: 2,
                register: 3
            })
        );
        assert_eq!(rx.counters().crc_errors, 1);
    }

    #[test]
    fn response_receiver() {
        let mut rx = Receiver::new(Direction::Responses);
        let mut out = std::vec::Vec::new();
        feed(
            &mut rx,
            &[0x55, 0xF8, 0xF0, 0x08, 0x00, 0x05, 0x09],
            &mut out,
        ); // bad error code
        feed(&mut rx, &RESPONSE_POSITION_24248_FROM_5, &mut out);
        feed(
            &mut rx,
            &[0xF8, 0xF0, 0x08, 0x00, 0x05, 0x00, 0x07],
            &mut out,
        ); // bad length
        feed(&mut rx, &RESPONSE_ACK_FROM_5, &mut out);
        assert_eq!(
            out,
            [&RESPONSE_POSITION_24248_FROM_5[..], &RESPONSE_ACK_FROM_5]
        );
        let c = rx.counters();
        assert_eq!((c.bad_error_code, c.bad_length), (1, 1));
        check_accounting(&rx);
        rx.push(0xF8);
        rx.reset();
        assert_eq!(rx.buffered(), 0);
        check_accounting(&rx);
    }

    #[test]
    fn frame_times() {
        assert_eq!(frame_time_us(12, 1_000_000), 120);
        assert_eq!(frame_time_us(1, 9_600), 1042);
        assert_eq!(frame_time_us(3, 0), 30_000_000);
    }

    fn arb_request() -> impl Strategy<Value = Request> {
        (
            any::<u8>(),
            any::<u8>(),
            prop::option::of(prop::collection::vec(any::<u8>(), 0..=4)),
            0u8..=4,
        )
            .prop_map(|(id, register, data, len)| match data {
                Some(d) => Request::write(id, register, Payload::new(&d).unwrap()),
                None => Request::read(id, register, len),
            })
    }

    fn arb_response() -> impl Strategy<Value = Response> {
        (
            any::<u8>(),
            0u8..=3,
            prop::collection::vec(any::<u8>(), 0..=4),
        )
            .prop_map(|(id, e, d)| Response {
                id,
                error: ErrorCode::from_u8(e).unwrap(),
                data: Payload::new(&d).unwrap(),
            })
    }

    proptest! {
        #[test]
        fn request_roundtrip(r in arb_request()) {
            let (b, n) = emit_req(&r);
            prop_assert_eq!(n, r.buffer_len());
            prop_assert_eq!(Request::parse_bytes(&b[..n]), Ok(r));
        }

        #[test]
        fn response_roundtrip(r in arb_response()) {
            let (b, n) = emit_resp(&r);
            prop_assert_eq!(n, r.buffer_len());
            prop_assert_eq!(Response::parse_bytes(&b[..n]), Ok(r));
        }

        #[test]
        fn parsers_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..32)) {
            let _ = Request::parse_bytes(&bytes);
            let _ = Response::parse_bytes(&bytes);
            let f = RequestFrame::new_unchecked(&bytes[..]);
            let _ = (f.id(), f.data(), f.crc(), f.check_crc());
            let g = ResponseFrame::new_unchecked(&bytes[..]);
            let _ = (g.id(), g.data(), g.crc(), g.check_crc());
        }

        /// Random bytes: no panic, every byte accounted for, every yielded frame valid.
        #[test]
        fn receiver_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..512), requests in any::<bool>()) {
            let dir = if requests { Direction::Requests } else { Direction::Responses };
            let mut rx = Receiver::new(dir);
            for &b in &bytes {
                if let Some(f) = rx.push(b) {
                    let ok = match dir {
                        Direction::Requests => Request::parse_bytes(f).is_ok(),
                        Direction::Responses => Response::parse_bytes(f).is_ok(),
                    };
                    prop_assert!(ok);
                }
                let c = rx.counters();
                prop_assert_eq!(c.bytes, c.frame_bytes + c.dropped() + rx.buffered() as u64);
                prop_assert!(rx.buffered() < MAX_FRAME_LEN);
            }
        }

        /// Valid frames separated by arbitrary garbage (including header fragments) are all
        /// recovered, in order.
        #[test]
        fn receiver_recovers_every_frame(
            parts in prop::collection::vec((arb_request(), prop::collection::vec(
                prop_oneof![any::<u8>(), Just(0xF8u8), Just(0xF0), Just(0x08), Just(0x00), Just(0x01)], 0..20)), 1..12),
        ) {
            let mut rx = Receiver::new(Direction::Requests);
            let mut out = std::vec::Vec::new();
            let mut want = std::vec::Vec::new();
            for (req, garbage) in &parts {
                feed(&mut rx, garbage, &mut out);
                let (b, n) = emit_req(req);
                feed(&mut rx, &b[..n], &mut out);
                want.push(b[..n].to_vec());
            }
            // Garbage might (very rarely) form a valid frame itself: the wanted frames must
            // be a subsequence of what came out.
            let mut it = out.iter();
            for w in &want {
                prop_assert!(it.any(|o| o == w), "lost frame {:02X?}; got {:02X?}", w, out);
            }
        }

        /// A single flipped bit makes the frame fail (CRC-16 detects every 1-bit error) and
        /// the next frame still arrives.
        #[test]
        fn receiver_rejects_bit_errors(r in arb_request(), bit in 0usize..112) {
            let (mut b, n) = emit_req(&r);
            let bit = bit % (n * 8);
            b[bit / 8] ^= 1 << (bit % 8);
            let mut rx = Receiver::new(Direction::Requests);
            let mut out = std::vec::Vec::new();
            feed(&mut rx, &b[..n], &mut out);
            feed(&mut rx, &READ_POSITION_OF_5, &mut out);
            prop_assert!(!out.iter().any(|o| o.len() == n && o[..] == b[..n]));
            prop_assert_eq!(out.last().map(|v| &v[..]), Some(&READ_POSITION_OF_5[..]));
        }
    }
}
