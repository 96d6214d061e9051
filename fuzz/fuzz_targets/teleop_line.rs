//! The teleop line protocol on arbitrary client bytes: the line framer, the line parser
//! and a whole session. No panic; framing does not depend on how the stream is cut into
//! reads; no line longer than the limit comes out; every accepted command is finite and
//! within the limits, and encodes and parses back to itself; the robot-line decoder takes
//! any text.
//!
//! Input: byte 0 picks the line limit (2 to 512 bytes) and byte 1 how the stream is cut
//! into reads (1 to 256 bytes each); the rest is the stream.
//!
//! The check is `hexapod_fuzz_checks::teleop_line::check` (tests/fuzz-checks), which the fuzz smoke
//! of `cargo test` also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| hexapod_fuzz_checks::teleop_line::check(data));
