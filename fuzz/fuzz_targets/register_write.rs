//! Arbitrary register writes as complete frames to a servo in response mode 1: a rejected
//! write is answered with error 3 and changes no register; an accepted one reads back. A
//! write can also come as the servo's entry in a sync write (with another servo's entry
//! around it): then it is never answered, and otherwise obeys the same rules.
//!
//! The check is `hexapod_fuzz_checks::register_write::check` (tests/fuzz-checks), which the fuzz smoke
//! of `cargo test` also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| hexapod_fuzz_checks::register_write::check(data));
