//! Streams arbitrary bytes through both receivers: no panic, every byte accounted for, every
//! yielded frame parses with a good CRC.
#![no_main]

use libfuzzer_sys::fuzz_target;
use servo_fw::protocol::{Direction, Receiver, Request, Response, MAX_FRAME_LEN};

fuzz_target!(|data: &[u8]| {
    for dir in [Direction::Requests, Direction::Responses] {
        let mut rx = Receiver::new(dir);
        for &b in data {
            if let Some(frame) = rx.push(b) {
                match dir {
                    Direction::Requests => assert!(Request::parse_bytes(frame).is_ok()),
                    Direction::Responses => assert!(Response::parse_bytes(frame).is_ok()),
                }
            }
            let c = rx.counters();
            assert_eq!(c.bytes, c.frame_bytes + c.dropped() + rx.buffered() as u64);
            assert!(rx.buffered() < MAX_FRAME_LEN);
        }
    }
    let _ = Request::parse_bytes(data);
    let _ = Response::parse_bytes(data);
});
