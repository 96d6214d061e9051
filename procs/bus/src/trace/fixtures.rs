//! Frames and traces the trace tests share.

use std::io::Write;

use servo_fw::protocol::{self, Payload, Request, Response, SyncRead, SyncWriter};
use servo_fw::registers::Register;

use super::{write_frame, write_header, Dir};

pub(super) fn target(id: u8, counts: u16) -> Vec<u8> {
    let mut b = [0u8; 16];
    let n = Request::write(
        id,
        Register::TargetPosition as u8,
        Payload::from_u16(counts),
    )
    .emit(&mut b)
    .unwrap();
    b[..n].to_vec()
}

pub(super) fn read_pos(id: u8) -> Vec<u8> {
    let mut b = [0u8; 16];
    let n = Request::read(id, Register::PresentPosition as u8, 2)
        .emit(&mut b)
        .unwrap();
    b[..n].to_vec()
}

pub(super) fn answer(id: u8, counts: u16) -> Vec<u8> {
    let mut b = [0u8; 16];
    let n = Response {
        id,
        error: protocol::ErrorCode::None,
        data: Payload::from_u16(counts),
    }
    .emit(&mut b)
    .unwrap();
    b[..n].to_vec()
}

/// Three cycles of target writes to servos 1..=8 (300 µs apart), each followed by a read
/// of servo 1 once its 5 ms after the write have passed, and the next cycle 2 ms after
/// the read.
pub(super) fn good_trace() -> String {
    let mut out = Vec::new();
    write_header(&mut out, 1_000_000, None).unwrap();
    writeln!(out, "# recorded by hand for the tests").unwrap();
    let mut t = 0;
    for _ in 0..3 {
        for id in 1..=8u8 {
            write_frame(&mut out, t, Dir::Tx, &target(id, 24000 + u16::from(id))).unwrap();
            t += 300;
        }
        let read_at = t - 2400 + 5500;
        write_frame(&mut out, read_at, Dir::Tx, &read_pos(1)).unwrap();
        write_frame(&mut out, read_at + 140, Dir::Rx, &answer(1, 24001)).unwrap();
        t = read_at + 100 + 2000;
    }
    String::from_utf8(out).unwrap()
}

pub(super) fn edit(text: &str, line: usize, f: impl Fn(&str) -> String) -> String {
    text.lines()
        .enumerate()
        .map(|(i, l)| if i + 1 == line { f(l) } else { l.to_string() })
        .collect::<Vec<_>>()
        .join("\n")
}

pub(super) fn sync_targets(ids: &[u8], counts: u16) -> Vec<u8> {
    let mut b = [0u8; protocol::MAX_FRAME_LEN];
    let mut w = SyncWriter::new(&mut b, Register::TargetPosition as u8).unwrap();
    for &id in ids {
        w.push(id, &(counts + u16::from(id)).to_le_bytes()).unwrap();
    }
    let n = w.finish().unwrap();
    b[..n].to_vec()
}

pub(super) fn sync_read(ids: &[u8]) -> Vec<u8> {
    let mut b = [0u8; protocol::MAX_FRAME_LEN];
    let n = SyncRead::new(Register::PresentPosition as u8, ids)
        .unwrap()
        .emit(&mut b)
        .unwrap();
    b[..n].to_vec()
}

/// Three sync cycles of 8 servos at 1 Mbaud: a sync write of the targets (8 + 24 + 2 = 34
/// bytes, 340 µs), 180 µs later a sync read (18 bytes, 180 µs), the k-th response at
/// 400 µs + k × 130 µs after it (a 400 µs response delay), and the next cycle 180 µs after
/// the last response (at 2300 µs, so also 2.2 ms or more after the previous sync write).
///
/// Lines: 2 comment, then per cycle 10 (write, read, 8 responses): cycle c starts at line
/// 3 + 10 c.
pub(super) fn good_sync_trace() -> String {
    let ids: Vec<u8> = (1..=8).collect();
    let mut out = Vec::new();
    write_header(&mut out, 1_000_000, None).unwrap();
    writeln!(out, "# sync cycles recorded by hand for the tests").unwrap();
    let mut t = 0;
    for _ in 0..3 {
        write_frame(&mut out, t, Dir::Tx, &sync_targets(&ids, 24000)).unwrap();
        let read_at = t + 340 + 180;
        write_frame(&mut out, read_at, Dir::Tx, &sync_read(&ids)).unwrap();
        let end = read_at + 180;
        for (k, &id) in ids.iter().enumerate() {
            let at = end + 400 + k as u64 * 130;
            write_frame(&mut out, at, Dir::Rx, &answer(id, 24000 + u16::from(id))).unwrap();
        }
        // Last response: 400 + 7 × 130 = 1310 µs after the read, 110 µs long.
        t = (end + 1310 + 110 + 180).max(t + 2200);
    }
    String::from_utf8(out).unwrap()
}
