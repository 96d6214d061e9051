//! The properties the fuzz targets check, one `check(&[u8])` per target, kept out of the
//! cargo-fuzz crate (`fuzz/`, its own workspace, built with libFuzzer) so that plain
//! `cargo test` runs them too: `tests/smoke.rs` feeds every target its seed corpus
//! (`fuzz/seeds/<target>/`), every input the fuzzer ever found failing
//! (`fuzz/regressions/<target>/`) and a few thousand seeded random and mutated inputs. A
//! `check` panics when a property is violated; that is what libFuzzer reports as a crash.
//!
//! Running the fuzzer itself (stable toolchain, see docs/RELIABILITY.md for the figures):
//!
//! ```text
//! cargo install cargo-fuzz
//! cd fuzz && RUSTC_BOOTSTRAP=1 cargo fuzz run <target> corpus/<target> seeds/<target> -- -runs=10000000
//! ```

pub mod config;
pub mod receiver;
pub mod register_write;
pub mod servo;
pub mod teleop_line;
pub mod trace;

/// A fuzz target: its name (the cargo-fuzz binary, and the directory of its seeds and
/// regressions) and its check.
#[derive(Debug, Clone, Copy)]
pub struct Target {
    /// Name of the target.
    pub name: &'static str,
    /// The check of one input.
    pub check: fn(&[u8]),
}

/// Every fuzz target.
pub const TARGETS: [Target; 6] = [
    Target {
        name: "receiver",
        check: receiver::check,
    },
    Target {
        name: "register_write",
        check: register_write::check,
    },
    Target {
        name: "servo",
        check: servo::check,
    },
    Target {
        name: "teleop_line",
        check: teleop_line::check,
    },
    Target {
        name: "trace",
        check: trace::check,
    },
    Target {
        name: "config",
        check: config::check,
    },
];

/// A small seeded generator (xorshift64*), so the smoke inputs are the same on every run.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed (0 is replaced by a fixed non-zero value).
    pub fn new(seed: u64) -> Self {
        Rng(if seed == 0 {
            0x9E37_79B9_7F4A_7C15
        } else {
            seed
        })
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// A number below `n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// `len` random bytes.
    pub fn bytes(&mut self, len: usize) -> Vec<u8> {
        (0..len).map(|_| self.next_u64() as u8).collect()
    }

    /// `seed` with a few of libFuzzer's simpler mutations: flip, overwrite, insert, delete,
    /// duplicate a range, splice in interesting bytes.
    pub fn mutate(&mut self, seed: &[u8]) -> Vec<u8> {
        const INTERESTING: [u8; 12] = [
            0x00, 0xFF, 0x7F, 0x80, 0xF8, 0xF0, 0x08, b'\n', b'"', b'=', b'[', b'#',
        ];
        let mut v = seed.to_vec();
        for _ in 0..1 + self.below(4) {
            let len = v.len();
            match self.below(6) {
                0 if len > 0 => {
                    let i = self.below(len);
                    v[i] ^= 1 << self.below(8);
                }
                1 if len > 0 => {
                    let i = self.below(len);
                    v[i] = self.next_u64() as u8;
                }
                2 => {
                    let i = self.below(len + 1);
                    v.insert(i, INTERESTING[self.below(INTERESTING.len())]);
                }
                3 if len > 0 => {
                    let i = self.below(len);
                    let n = self.below(len - i).min(16) + 1;
                    v.drain(i..(i + n).min(len));
                }
                4 if len > 0 => {
                    let i = self.below(len);
                    let n = self.below(len - i).min(32) + 1;
                    let piece = v[i..i + n].to_vec();
                    let at = self.below(len + 1);
                    v.splice(at..at, piece);
                }
                _ => {
                    let i = self.below(len + 1);
                    let digits = self.next_u64().to_string();
                    v.splice(i..i, digits.into_bytes());
                }
            }
        }
        v
    }
}
