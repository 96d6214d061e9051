//! The configuration loader on arbitrary text: no panic, also while an error is mapped back
//! to its key path and line; a configuration that loads is valid, and written out with
//! `hexapod config show`'s writer it loads back to the same configuration.
//!
//! Input: the text of a configuration file (bytes that are not UTF-8 are replaced).

use rt_config::Config;

/// Runs one input; panics on a property violation (what the fuzzer looks for).
pub fn check(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    match Config::from_toml_str(&text, "fuzz.toml") {
        Err(e) => {
            let _ = e.to_string();
        }
        Ok(cfg) => {
            assert!(cfg.validate().is_ok(), "a loaded configuration is valid");
            let shown = cfg.to_toml_string();
            let back = Config::from_toml_str(&shown, "shown.toml")
                .unwrap_or_else(|e| panic!("the written configuration does not load: {e}"));
            assert_eq!(back, cfg, "written and loaded back");
        }
    }
}
