//! The bus trace parser and checker (`hexapod trace check`) on arbitrary text: no panic;
//! a trace that parses is written back with the trace writer and parses to the same
//! frames; the checker takes every trace that parses, whatever its times and bytes.
//!
//! Input: the text of a trace file (bytes that are not UTF-8 are replaced, as a reader of a
//! damaged file would see them).
//!
//! The check is `hexapod_fuzz_checks::trace::check` (tests/fuzz-checks), which the fuzz smoke
//! of `cargo test` also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| hexapod_fuzz_checks::trace::check(data));
