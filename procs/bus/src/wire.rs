//! Thin adapter over the servo-fw wire codec (`servo_fw::protocol`): the frames the scheduler
//! sends and the responses it expects. Every byte of framing is produced and parsed by the
//! same codec the firmware runs; nothing here knows a header byte or a CRC polynomial.
//!
//! It sits below the scheduler: [`FrameKind`] (what a scheduled frame does) lives here and
//! `schedule` re-exports it, so `schedule` uses `wire` and never the reverse.

use servo_fw::protocol::{
    self, Direction, ErrorCode, Payload, Receiver, Request, Response, SyncRead, SyncWriter,
};
use servo_fw::registers::Register;

use crate::schedule::MAX_SERVOS;

pub(crate) use servo_fw::protocol::BROADCAST_ID;

/// Longest frame the scheduler sends or receives, bytes: a sync write of every servo's target
/// (8 + 30 × 3 + 2 = 100; a 4-byte single write is 14, a sync read of 30 positions 40).
pub const MAX_FRAME_LEN: usize =
    protocol::REQUEST_MIN_LEN + MAX_SERVOS * (1 + Register::TargetPosition.size() as usize);

/// What a frame does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum FrameKind {
    /// Write the target position (register 4), counts.
    Target(u16),
    /// Write motor enable (register 5).
    MotorEnable(bool),
    /// Read the present position (register 3).
    ReadPosition,
    /// Read the current (register 10).
    ReadCurrent,
    /// Read the protocol version (register 13), at start.
    ReadProtocol,
    /// Read motor enable (register 5): a servo that reads 0 while the bus runs it has been
    /// reset (a brown-out).
    ReadMotorEnable,
    /// Sync write of the target position of every servo that has one (protocol version 2).
    SyncTargets,
    /// Sync write of motor enable to every servo.
    SyncMotorEnable(bool),
    /// Sync read of every servo's present position, in bus order.
    SyncReadPosition,
    /// Broadcast write (ID FE, thesis protocol: nobody answers) of a 4-byte controller
    /// setting, `[bus.gains]`: register number and the f32's bits.
    Gain {
        /// Register number (7–9, 24–28).
        register: u8,
        /// The value, `f32::to_bits`.
        bits: u32,
    },
}

impl FrameKind {
    /// True for the reads, which hold the line for a response (or, for a sync read, one
    /// response per servo).
    pub fn is_read(self) -> bool {
        matches!(
            self,
            FrameKind::ReadPosition
                | FrameKind::ReadCurrent
                | FrameKind::ReadProtocol
                | FrameKind::ReadMotorEnable
                | FrameKind::SyncReadPosition
        )
    }

    /// True for a frame that writes target positions (a single one or a sync write).
    pub fn is_target_write(self) -> bool {
        matches!(self, FrameKind::Target(_) | FrameKind::SyncTargets)
    }

    /// True for the sync frames of protocol version 2 (broadcast, listing many servos).
    pub fn is_sync(self) -> bool {
        matches!(
            self,
            FrameKind::SyncTargets | FrameKind::SyncMotorEnable(_) | FrameKind::SyncReadPosition
        )
    }

    /// True for a broadcast single write (every servo hears it and is busy after it).
    pub fn is_broadcast(self) -> bool {
        matches!(self, FrameKind::Gain { .. })
    }

    /// True for a sync write (at most one per `Rules::sync_write_period_us`).
    pub fn is_sync_write(self) -> bool {
        matches!(self, FrameKind::SyncTargets | FrameKind::SyncMotorEnable(_))
    }

    /// Length of the request frame on the wire, bytes; a sync frame listing `n` servos.
    pub fn request_len(self, n: usize) -> usize {
        match self {
            FrameKind::Target(_) => 12,
            FrameKind::MotorEnable(_) => 11,
            FrameKind::Gain { .. } => 14,
            FrameKind::ReadPosition
            | FrameKind::ReadCurrent
            | FrameKind::ReadProtocol
            | FrameKind::ReadMotorEnable => 10,
            FrameKind::SyncTargets => protocol::REQUEST_MIN_LEN + 3 * n,
            FrameKind::SyncMotorEnable(_) => protocol::REQUEST_MIN_LEN + 2 * n,
            FrameKind::SyncReadPosition => protocol::REQUEST_MIN_LEN + n,
        }
    }

    /// Data bytes of the expected response (reads only; a sync read: of each response).
    pub(crate) fn response_data_len(self) -> usize {
        match self {
            FrameKind::ReadPosition | FrameKind::SyncReadPosition => 2,
            FrameKind::ReadCurrent => 4,
            FrameKind::ReadProtocol | FrameKind::ReadMotorEnable => 1,
            _ => 0,
        }
    }
}

/// The request for one scheduled frame.
pub(crate) fn request(id: u8, kind: FrameKind) -> Request {
    match kind {
        FrameKind::Target(c) => {
            Request::write(id, Register::TargetPosition as u8, Payload::from_u16(c))
        }
        FrameKind::MotorEnable(on) => Request::write(
            id,
            Register::MotorEnable as u8,
            Payload::from_u8(u8::from(on)),
        ),
        FrameKind::ReadPosition => Request::read(
            id,
            Register::PresentPosition as u8,
            Register::PresentPosition.size(),
        ),
        FrameKind::ReadCurrent => {
            Request::read(id, Register::Current as u8, Register::Current.size())
        }
        FrameKind::ReadMotorEnable => Request::read(
            id,
            Register::MotorEnable as u8,
            Register::MotorEnable.size(),
        ),
        FrameKind::ReadProtocol => Request::read(
            id,
            Register::ProtocolVersion as u8,
            Register::ProtocolVersion.size(),
        ),
        FrameKind::Gain { register, bits } => Request::write(
            BROADCAST_ID,
            register,
            Payload::from_f32(f32::from_bits(bits)),
        ),
        // Sync frames are built by `emit_sync_write` / `emit_sync_read`; a single read of the
        // position is the harmless answer should one ever get here.
        FrameKind::SyncTargets | FrameKind::SyncMotorEnable(_) | FrameKind::SyncReadPosition => {
            Request::read(
                id,
                Register::PresentPosition as u8,
                Register::PresentPosition.size(),
            )
        }
    }
}

/// Encodes the request of a scheduled single frame into `out`; returns its length.
pub(crate) fn emit(id: u8, kind: FrameKind, out: &mut [u8; MAX_FRAME_LEN]) -> usize {
    // Every request the scheduler builds fits MAX_FRAME_LEN and reads at most 4 bytes, so
    // emit cannot fail; 0 (nothing to send) is the defensive answer if it ever did.
    request(id, kind).emit(out).unwrap_or(0)
}

/// Encodes a sync write of `kind` (targets or motor enable) with `entries` (servo ID, target
/// counts; the counts are ignored for motor enable) into `out`; returns its length (0 for no
/// entries).
pub(crate) fn emit_sync_write(
    kind: FrameKind,
    entries: impl Iterator<Item = (u8, u16)>,
    out: &mut [u8; MAX_FRAME_LEN],
) -> usize {
    let (register, enable) = match kind {
        FrameKind::SyncMotorEnable(on) => (Register::MotorEnable, Some(on)),
        _ => (Register::TargetPosition, None),
    };
    let Ok(mut w) = SyncWriter::new(&mut out[..], register as u8) else {
        return 0;
    };
    for (id, counts) in entries {
        let r = match enable {
            Some(on) => w.push(id, &[u8::from(on)]),
            None => w.push(id, &counts.to_le_bytes()),
        };
        // The scheduler's IDs are distinct servo IDs and at most MAX_SERVOS fit the buffer:
        // a refused entry cannot happen; it is left out if it ever did.
        let _ = r;
    }
    w.finish().unwrap_or(0)
}

/// Encodes a sync read of every servo's present position, `ids` in answering order; returns
/// its length (0 for no IDs).
pub(crate) fn emit_sync_read(ids: &[u8], out: &mut [u8; MAX_FRAME_LEN]) -> usize {
    SyncRead::new(Register::PresentPosition as u8, ids)
        .ok()
        .and_then(|r| r.emit(out).ok())
        .unwrap_or(0)
}

/// The slot of one response of a position sync read at `baud`, µs.
pub(crate) fn sync_position_slot_us(baud: u32) -> u64 {
    protocol::sync_slot_us(Register::PresentPosition.size(), baud)
}

/// A response as the scheduler uses it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Reply {
    pub(crate) id: u8,
    pub(crate) error: ErrorCode,
    pub(crate) data: Payload,
    pub(crate) frame_len: usize,
}

/// What one received byte completed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum RxEvent {
    /// A complete response with a valid CRC.
    Frame(Reply),
    /// A candidate frame failed its CRC (the receiver resynchronises by itself).
    CrcError,
}

/// Streaming response receiver (the codec's [`Receiver`] in response direction).
#[derive(Debug, Clone)]
pub(crate) struct ResponseReceiver {
    rx: Receiver,
}

impl Default for ResponseReceiver {
    fn default() -> Self {
        ResponseReceiver {
            rx: Receiver::new(Direction::Responses),
        }
    }
}

impl ResponseReceiver {
    /// Forgets buffered bytes (a new request starts a new response window).
    pub(crate) fn reset(&mut self) {
        self.rx.reset();
    }

    /// Feeds one byte.
    pub(crate) fn push(&mut self, b: u8) -> Option<RxEvent> {
        let crc_before = self.rx.counters().crc_errors;
        let frame = self.rx.push(b).map(Response::parse_bytes);
        match frame {
            Some(Ok(r)) => Some(RxEvent::Frame(Reply {
                id: r.id,
                error: r.error,
                data: r.data,
                frame_len: r.buffer_len(),
            })),
            // The receiver only yields CRC-valid frames of possible layout; a parse failure
            // here would be a codec inconsistency: treat it like a CRC error.
            Some(Err(_)) => Some(RxEvent::CrcError),
            None if self.rx.counters().crc_errors > crc_before => Some(RxEvent::CrcError),
            None => None,
        }
    }
}
