//! Faults the servo simulator injects (`[servo_sim.faults]`): line noise, lost bytes, noise
//! bursts, servos that lose power and come back, a brown-out of the whole bus, a stuck line.
//!
//! Raw here (serde, every key optional, nothing injected by default), checked by
//! [`SimFaults::problems`], which both the configuration's validation and the simulator's
//! command line use, so a bad value gets the same message wherever it came from. Every
//! random draw comes from [`SimFaults::seed`]: the same faults hit the same bytes in every
//! run in virtual time (replays, tests); on the pseudo-terminal the byte stream itself
//! depends on the operating system's timing, the rates and schedules do not.
//!
//! ```toml
//! [servo_sim.faults]
//! seed = 7                       # of the fault draws (independent of servo_sim.seed)
//! byte_error_rate = 1e-3         # probability that a byte on the wire gets one bit flipped
//! drop_rate = 1e-3               # probability that a byte is lost (nobody receives it)
//! burst_rate_per_s = 0.5         # noise bursts per second (Poisson)
//! burst_length_us = 300          # every byte ending inside a burst is garbage
//! servo_down = [{ id = 7, at_s = 2.0, for_s = 1.0 }]  # loses power, then powers up again
//! brownout = [{ at_s = 5.0 }]    # every servo back to its power-up state (motor off)
//! stuck = [{ at_s = 8.0, for_s = 0.5 }]               # nothing gets through the line
//! ```
//!
//! Times are seconds of simulator time: since the simulator started (its servos powered
//! up), in virtual time since the simulation began.

use serde::{Deserialize, Serialize};

/// A servo that loses its power at `at_s` and powers up again `for_s` later (its RAM
/// registers at their defaults, motor off).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoDown {
    /// Bus ID of the servo.
    pub id: u8,
    /// When it dies, s.
    pub at_s: f64,
    /// How long it stays dead, s.
    pub for_s: f64,
}

/// Every servo back to its power-up state at `at_s` (motors off, RAM registers at their
/// defaults; the EEPROM keeps ID and baud).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Brownout {
    /// When, s.
    pub at_s: f64,
}

/// The line is stuck from `at_s` for `for_s`: no byte gets through, in either direction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stuck {
    /// When it starts, s.
    pub at_s: f64,
    /// How long it lasts, s.
    pub for_s: f64,
}

/// The faults the simulator injects. See the module documentation.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimFaults {
    /// Seed of every fault draw.
    pub seed: u64,
    /// Probability that a byte on the wire gets one of its bits flipped, 0..=1.
    pub byte_error_rate: f64,
    /// Probability that a byte is lost on the wire, 0..=1.
    pub drop_rate: f64,
    /// Noise bursts per second (their starts are a Poisson process), 0..=1000.
    pub burst_rate_per_s: f64,
    /// Length of a noise burst, µs (every byte ending in it is garbage).
    pub burst_length_us: u32,
    /// Servos that die and come back.
    pub servo_down: Vec<ServoDown>,
    /// Brown-outs of the whole bus.
    pub brownout: Vec<Brownout>,
    /// Stuck-line periods.
    pub stuck: Vec<Stuck>,
}

/// Longest fault time, s (a day).
pub const MAX_FAULT_TIME_S: f64 = 86_400.0;

fn time_ok(v: f64) -> bool {
    v.is_finite() && (0.0..=MAX_FAULT_TIME_S).contains(&v)
}

impl SimFaults {
    /// Whether anything is injected at all.
    pub fn any(&self) -> bool {
        self.byte_error_rate > 0.0
            || self.drop_rate > 0.0
            || self.burst_rate_per_s > 0.0
            || !self.servo_down.is_empty()
            || !self.brownout.is_empty()
            || !self.stuck.is_empty()
    }

    /// Every invalid value as (key relative to the table, reason); `ids` are the servo IDs
    /// the simulated bus has (a `servo_down` entry must name one of them).
    pub fn problems(&self, ids: core::ops::RangeInclusive<u8>) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let mut fail = |k: String, r: String| out.push((k, r));
        for (key, v) in [
            ("byte_error_rate", self.byte_error_rate),
            ("drop_rate", self.drop_rate),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                fail(key.into(), format!("{v} is not a probability in 0 ..= 1"));
            }
        }
        let r = self.burst_rate_per_s;
        if !(r.is_finite() && (0.0..=1000.0).contains(&r)) {
            fail(
                "burst_rate_per_s".into(),
                format!("{r} is outside 0 ..= 1000 bursts a second"),
            );
        }
        if r > 0.0 && !(1..=1_000_000).contains(&self.burst_length_us) {
            fail(
                "burst_length_us".into(),
                format!(
                    "{} is outside 1 ..= 1000000 us (needed with burst_rate_per_s > 0)",
                    self.burst_length_us
                ),
            );
        }
        for (k, d) in self.servo_down.iter().enumerate() {
            if !ids.contains(&d.id) {
                fail(
                    format!("servo_down[{k}].id"),
                    format!(
                        "no simulated servo has ID {} (IDs {}..={})",
                        d.id,
                        ids.start(),
                        ids.end()
                    ),
                );
            }
            if !time_ok(d.at_s) {
                fail(
                    format!("servo_down[{k}].at_s"),
                    format!("{} is outside 0 ..= {MAX_FAULT_TIME_S} s", d.at_s),
                );
            }
            if !(time_ok(d.for_s) && d.for_s > 0.0) {
                fail(
                    format!("servo_down[{k}].for_s"),
                    format!("{} is not a duration in (0, {MAX_FAULT_TIME_S}] s", d.for_s),
                );
            }
        }
        for (k, b) in self.brownout.iter().enumerate() {
            if !time_ok(b.at_s) {
                fail(
                    format!("brownout[{k}].at_s"),
                    format!("{} is outside 0 ..= {MAX_FAULT_TIME_S} s", b.at_s),
                );
            }
        }
        for (k, s) in self.stuck.iter().enumerate() {
            if !time_ok(s.at_s) {
                fail(
                    format!("stuck[{k}].at_s"),
                    format!("{} is outside 0 ..= {MAX_FAULT_TIME_S} s", s.at_s),
                );
            }
            if !(time_ok(s.for_s) && s.for_s > 0.0) {
                fail(
                    format!("stuck[{k}].for_s"),
                    format!("{} is not a duration in (0, {MAX_FAULT_TIME_S}] s", s.for_s),
                );
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_by_default_and_every_bad_value_named() {
        let f = SimFaults::default();
        assert!(!f.any());
        assert!(f.problems(1..=30).is_empty());
        let f: SimFaults = toml::from_str(
            "byte_error_rate = 1.5\ndrop_rate = -0.1\nburst_rate_per_s = 2.0\n\
             servo_down = [{ id = 40, at_s = 1.0, for_s = 0.0 }]\n\
             brownout = [{ at_s = nan }]\nstuck = [{ at_s = 1.0, for_s = -1.0 }]",
        )
        .unwrap();
        assert!(f.any());
        let keys: Vec<String> = f.problems(1..=30).into_iter().map(|p| p.0).collect();
        assert_eq!(
            keys,
            [
                "byte_error_rate",
                "drop_rate",
                "burst_length_us",
                "servo_down[0].id",
                "servo_down[0].for_s",
                "brownout[0].at_s",
                "stuck[0].for_s"
            ]
        );
        assert!(toml::from_str::<SimFaults>("bogus = 1").is_err());
    }
}
