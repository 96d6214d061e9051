//! Streams bytes through the receivers of both directions and both protocol versions: no
//! panic, every byte accounted for, every yielded frame has a valid layout and CRC.
//!
//! The first input byte picks the mode. Raw: the rest is the byte stream. Structured: the
//! rest describes frames (single requests, sync writes, sync reads) separated by garbage,
//! built with the codec; every frame built must come out of the version-2 request receiver,
//! in order, whatever garbage (false headers, sync access bytes) surrounds it.
//!
//! The check is `hexapod_fuzz_checks::receiver::check` (tests/fuzz-checks), which the fuzz smoke
//! of `cargo test` also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| hexapod_fuzz_checks::receiver::check(data));
