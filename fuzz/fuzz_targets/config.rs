//! The configuration loader on arbitrary text: no panic, also while an error is mapped back
//! to its key path and line; a configuration that loads is valid, and written out with
//! `hexapod config show`'s writer it loads back to the same configuration.
//!
//! Input: the text of a configuration file (bytes that are not UTF-8 are replaced).
//!
//! The check is `hexapod_fuzz_checks::config::check` (tests/fuzz-checks), which the fuzz smoke
//! of `cargo test` also runs.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| hexapod_fuzz_checks::config::check(data));
