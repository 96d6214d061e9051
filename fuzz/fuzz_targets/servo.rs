//! Drives one servo with an arbitrary mix of bus bytes, whole frames (single, sync write,
//! sync read, listing it or not), control steps and polls: no panic, the output stays finite
//! and within the supply, the counters stay consistent, and a sync read that lists the servo
//! is answered in its slot.
//!
//! The check is `hexapod_fuzz_checks::servo::check` (tests/fuzz-checks), which the fuzz smoke
//! of `cargo test` also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| hexapod_fuzz_checks::servo::check(data));
