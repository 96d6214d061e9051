//! The fuzz smoke of `cargo test` (no libFuzzer needed): every target gets its seed corpus,
//! every input the fuzzer once found failing, and seeded random and mutated inputs, through
//! the same check the fuzz target runs. `FUZZ_SMOKE_INPUTS` sets how many random inputs per
//! target (default 3000).

use hexapod_fuzz_checks::{Rng, Target, TARGETS};
use std::path::{Path, PathBuf};

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz")
}

/// The files of `fuzz/<kind>/<target>/`, sorted (none when the directory is missing).
fn inputs(kind: &str, target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let dir = fuzz_dir().join(kind).join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut files: Vec<PathBuf> = entries.filter_map(|e| Some(e.ok()?.path())).collect();
    files.sort();
    files
        .into_iter()
        .filter(|p| p.is_file())
        .map(|p| {
            let data = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (p, data)
        })
        .collect()
}

fn run(target: &Target, what: &str, data: &[u8]) {
    let result = std::panic::catch_unwind(|| (target.check)(data));
    if let Err(e) = result {
        let msg = e
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| e.downcast_ref::<&str>().map(|s| (*s).to_string()))
            .unwrap_or_default();
        panic!(
            "fuzz target {} fails on {what} ({} bytes: {:02X?}): {msg}",
            target.name,
            data.len(),
            &data[..data.len().min(64)]
        );
    }
}

fn smoke(name: &str) {
    let target = TARGETS
        .iter()
        .find(|t| t.name == name)
        .expect("a known target");
    let seeds = inputs("seeds", name);
    assert!(!seeds.is_empty(), "fuzz/seeds/{name}/ has no seeds");
    for (path, data) in seeds.iter().chain(&inputs("regressions", name)) {
        run(target, &path.display().to_string(), data);
    }
    let n: usize = std::env::var("FUZZ_SMOKE_INPUTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3000);
    let mut rng = Rng::new(0x5EED ^ name.len() as u64);
    for i in 0..n {
        let data = if i % 2 == 0 {
            let len = rng.below(300);
            rng.bytes(len)
        } else {
            let (_, seed) = &seeds[rng.below(seeds.len())];
            rng.mutate(seed)
        };
        run(target, &format!("random input {i}"), &data);
    }
}

#[test]
fn receiver() {
    smoke("receiver");
}

#[test]
fn register_write() {
    smoke("register_write");
}

#[test]
fn servo() {
    smoke("servo");
}

#[test]
fn teleop_line() {
    smoke("teleop_line");
}

#[test]
fn trace() {
    smoke("trace");
}

#[test]
fn config() {
    smoke("config");
}

/// Every target has a cargo-fuzz binary of its name (fuzz/Cargo.toml) and the other way
/// round, so a target added on one side is not forgotten on the other.
#[test]
fn every_target_is_a_fuzz_binary() {
    let manifest = std::fs::read_to_string(fuzz_dir().join("Cargo.toml")).expect("fuzz/Cargo.toml");
    let bins: Vec<&str> = manifest
        .lines()
        .filter_map(|l| l.strip_prefix("name = \""))
        .filter_map(|l| l.strip_suffix('"'))
        .filter(|n| *n != "hexapod-fuzz")
        .collect();
    let names: Vec<&str> = TARGETS.iter().map(|t| t.name).collect();
    assert_eq!(bins, names);
}
