//! A tiny deterministic generator for the per-servo variation (SplitMix64).
//!
//! The simulation must be replayable byte for byte, so nothing in it reads a clock or an OS
//! random source: every "random" servo-to-servo difference (potentiometer characteristic,
//! control-loop phase) is drawn from this generator seeded by the configuration's `seed` and
//! the servo's index.

/// SplitMix64 (Steele, Lea, Flood 2014): a full-period 64-bit generator, good enough for
/// drawing a handful of parameters and trivially reproducible everywhere.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator for servo `index` of a configuration seeded with `seed`.
    pub fn for_servo(seed: u64, index: usize) -> Self {
        let mut g = Self {
            state: seed ^ 0x5EED_5E4B_0C0F_FEE0,
        };
        // Decorrelate neighbouring indices by mixing the index through one round first.
        g.state = g
            .state
            .wrapping_add((index as u64).wrapping_mul(0xD1B5_4A32_D192_ED03));
        let _ = g.next_u64();
        g
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`, 53 bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[-1, 1)`.
    pub fn symmetric(&mut self) -> f64 {
        2.0 * self.unit() - 1.0
    }

    /// Uniform integer in `[0, n)` (`n > 0`; returns 0 for `n == 0`).
    pub fn below(&mut self, n: u64) -> u64 {
        if n == 0 {
            0
        } else {
            // Multiply-shift: unbiased enough for small n, no division in the loop.
            ((u128::from(self.next_u64()) * u128::from(n)) >> 64) as u64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproducible_and_distinct_per_servo() {
        let a: Vec<u64> = (0..4)
            .map(|_| SplitMix64::for_servo(7, 3).next_u64())
            .collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(
            SplitMix64::for_servo(7, 3).next_u64(),
            SplitMix64::for_servo(7, 4).next_u64()
        );
        assert_ne!(
            SplitMix64::for_servo(7, 3).next_u64(),
            SplitMix64::for_servo(8, 3).next_u64()
        );
    }

    #[test]
    fn ranges() {
        let mut g = SplitMix64::for_servo(1, 0);
        for _ in 0..10_000 {
            let u = g.unit();
            assert!((0.0..1.0).contains(&u));
            let s = g.symmetric();
            assert!((-1.0..1.0).contains(&s));
            assert!(g.below(7) < 7);
        }
        assert_eq!(g.below(0), 0);
    }
}
