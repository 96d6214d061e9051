//! Streams bytes through the receivers of both directions and both protocol versions: no
//! panic, every byte accounted for, every yielded frame has a valid layout and CRC.
//!
//! The first input byte picks the mode. Raw: the rest is the byte stream. Structured: the
//! rest describes frames (single requests, sync writes, sync reads) separated by garbage,
//! built with the codec; every frame built must come out of the version-2 request receiver,
//! in order, whatever garbage (false headers, sync access bytes) surrounds it.

use servo_fw::protocol::{
    AnyRequest, Direction, Payload, ProtocolVersion, Receiver, Request, RequestFrame, Response,
    SyncRead, SyncWriter, MAX_FRAME_LEN,
};
use servo_fw::registers::Register;

/// Pushes `bytes` and collects every yielded frame (draining `pop` after each byte).
fn run(rx: &mut Receiver, bytes: &[u8], out: &mut Vec<Vec<u8>>) {
    for &b in bytes {
        if let Some(f) = rx.push(b) {
            out.push(f.to_vec());
        }
        while let Some(f) = rx.pop() {
            out.push(f.to_vec());
        }
        let c = rx.counters();
        assert_eq!(c.bytes, c.frame_bytes + c.dropped() + rx.buffered() as u64);
        assert!(rx.buffered() < MAX_FRAME_LEN);
    }
}

fn check_frames(dir: Direction, version: ProtocolVersion, frames: &[Vec<u8>]) {
    for f in frames {
        match dir {
            Direction::Requests => {
                let frame = RequestFrame::new_checked(&f[..]).expect("valid layout");
                assert!(frame.check_crc().is_ok());
                let access = frame.access_byte();
                assert!(access <= 1 || version == ProtocolVersion::Sync);
                let parsed = AnyRequest::parse_bytes(f);
                if access <= 1 {
                    assert!(Request::parse_bytes(f).is_ok());
                    assert!(parsed.is_ok());
                }
                if let Ok(r) = parsed {
                    let mut buf = [0u8; MAX_FRAME_LEN];
                    let n = r.emit(&mut buf).expect("re-emits");
                    assert_eq!(&buf[..n], &f[..], "parse/emit round trip");
                }
            }
            Direction::Responses => assert!(Response::parse_bytes(f).is_ok()),
        }
    }
}

/// Builds frames and garbage from the input; returns the stream and the frames in it.
fn structured(data: &[u8]) -> (Vec<u8>, Vec<Vec<u8>>) {
    let mut stream = Vec::new();
    let mut frames = Vec::new();
    let mut it = data.iter().copied();
    let mut buf = [0u8; MAX_FRAME_LEN];
    while let Some(op) = it.next() {
        let garbage = usize::from(op >> 4);
        for _ in 0..garbage {
            // Garbage biased towards header and sync fragments.
            let g = it.next().unwrap_or(0);
            stream.push(match g % 8 {
                0 => 0xF8,
                1 => 0xF0,
                2 => 0x08,
                3 => 0x00,
                4 => 0xFE,
                5 => 0x02 + (g >> 7),
                _ => g,
            });
        }
        let reg = it.next().unwrap_or(0) % Register::ALL.len() as u8;
        let count = usize::from(it.next().unwrap_or(1) % 90);
        let n = match op % 3 {
            0 => {
                let id = it.next().unwrap_or(0);
                let len = usize::from(it.next().unwrap_or(0) % 5);
                let data: Vec<u8> = (0..len).map(|_| it.next().unwrap_or(0)).collect();
                let req = if count % 2 == 0 {
                    Request::read(id, reg, len as u8)
                } else {
                    Request::write(id, reg, Payload::new(&data).unwrap_or_default())
                };
                req.emit(&mut buf).ok()
            }
            1 => SyncWriter::new(&mut buf, reg).ok().and_then(|mut w| {
                let size = usize::from(Register::from_u8(reg).map_or(1, Register::size));
                for _ in 0..count {
                    let id = it.next().unwrap_or(0);
                    let d: Vec<u8> = (0..size).map(|_| it.next().unwrap_or(0)).collect();
                    let _ = w.push(id, &d); // refused entries (duplicates, FE/FF) are skipped
                }
                w.finish().ok()
            }),
            _ => {
                let mut ids: Vec<u8> = (0..count).map(|_| it.next().unwrap_or(0) % 254).collect();
                let mut seen = [false; 256];
                ids.retain(|&id| !std::mem::replace(&mut seen[usize::from(id)], true));
                SyncRead::new(reg, &ids)
                    .ok()
                    .and_then(|r| r.emit(&mut buf).ok())
            }
        };
        if let Some(n) = n {
            stream.extend_from_slice(&buf[..n]);
            frames.push(buf[..n].to_vec());
        }
    }
    (stream, frames)
}

/// Runs one input; panics on a property violation (what the fuzzer looks for).
pub fn check(data: &[u8]) {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    if mode % 2 == 0 {
        for (dir, version) in [
            (Direction::Requests, ProtocolVersion::Sync),
            (Direction::Requests, ProtocolVersion::Thesis),
            (Direction::Responses, ProtocolVersion::Sync),
        ] {
            let mut rx = Receiver::with_protocol(dir, version);
            let mut out = Vec::new();
            run(&mut rx, rest, &mut out);
            check_frames(dir, version, &out);
        }
        let _ = AnyRequest::parse_bytes(rest);
        let _ = Response::parse_bytes(rest);
        return;
    }
    let (mut stream, want) = structured(rest);
    // Idle-line filler ends any false candidate still open at the end.
    stream.extend_from_slice(&[0x55; MAX_FRAME_LEN]);
    let mut rx = Receiver::new(Direction::Requests);
    let mut out = Vec::new();
    run(&mut rx, &stream, &mut out);
    check_frames(Direction::Requests, ProtocolVersion::Sync, &out);
    // Every built frame comes out, in order, unless garbage formed a CRC-valid frame of its
    // own that took the bytes (a fuzzer can solve a CRC; then that impostor is in `out`).
    let mut it = out.iter();
    let all_found = want.iter().all(|w| it.any(|o| o == w));
    let impostor = out.iter().any(|o| !want.contains(o));
    assert!(
        all_found || impostor,
        "lost a frame: want {want:02X?}, got {out:02X?}"
    );
}
