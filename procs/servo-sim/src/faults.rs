//! Fault injection on the simulated bus, sans-IO and seeded ([`rt_config::SimFaults`],
//! `[servo_sim.faults]` or the command line of `hexapod proc servo-sim`).
//!
//! ```text
//!   every byte on the wire, at the end of its stop bit, before anyone receives it:
//!     stuck line now?            -> lost              (stuck_bytes)
//!     inside a noise burst?      -> random garbage    (burst_bytes; bursts that hit a byte)
//!     draw < drop_rate?          -> lost              (dropped_bytes)
//!     draw < byte_error_rate?    -> one bit flipped   (corrupted_bytes)
//!   events at exact virtual times, before the bytes of that microsecond:
//!     servo_down: power off at at_s, power on (power-up state) at at_s + for_s
//!     brownout:   every servo power-cycled at at_s
//! ```
//!
//! The host and every servo receive the same (faulty) byte: the noise is on the one wire.
//! The byte draws come from one stream and the burst times from another, both from
//! [`rt_config::SimFaults::seed`], so the same bytes at the same times meet the same faults in
//! every run.

use std::collections::VecDeque;

use rt_config::SimFaults;

use crate::rng::SplitMix64;

/// What the injector did so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FaultStats {
    /// Bytes with one bit flipped.
    pub corrupted_bytes: u64,
    /// Bytes lost (nobody received them).
    pub dropped_bytes: u64,
    /// Noise bursts that hit at least one byte.
    pub bursts: u64,
    /// Bytes replaced by noise in a burst.
    pub burst_bytes: u64,
    /// Bytes lost on a stuck line.
    pub stuck_bytes: u64,
    /// Servos that lost power (`servo_down`).
    pub servo_downs: u64,
    /// Servos that powered up again after one.
    pub servo_ups: u64,
    /// Brown-outs (every servo power-cycled).
    pub brownouts: u64,
}

impl core::fmt::Display for FaultStats {
    /// One line: `corrupted 3 B, dropped 0 B, bursts 1 (40 B), stuck 0 B, servo downs 0, ups
    /// 0, brown-outs 0`.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "corrupted {} B, dropped {} B, bursts {} ({} B), stuck {} B, servo downs {}, ups {}, \
             brown-outs {}",
            self.corrupted_bytes,
            self.dropped_bytes,
            self.bursts,
            self.burst_bytes,
            self.stuck_bytes,
            self.servo_downs,
            self.servo_ups,
            self.brownouts
        )
    }
}

impl FaultStats {
    /// Bytes that reached nobody or reached everybody wrong.
    pub fn bytes_hit(&self) -> u64 {
        self.corrupted_bytes + self.dropped_bytes + self.burst_bytes + self.stuck_bytes
    }
}

/// A power event at a given time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PowerEvent {
    /// Servo (index) loses power.
    Down(usize),
    /// Servo (index) powers up.
    Up(usize),
    /// Every servo is power-cycled.
    Brownout,
}

/// Seed mixes of the two draw streams.
const BYTE_STREAM: u64 = 0xFA01_7B17_E000_0001;
const BURST_STREAM: u64 = 0xFA01_7B57_0000_0002;

fn us_of(s: f64) -> u64 {
    (s * 1e6).round() as u64
}

/// The injector of one simulated bus. See the module documentation.
#[derive(Debug, Clone)]
pub(crate) struct Injector {
    byte_rng: SplitMix64,
    burst_rng: SplitMix64,
    byte_error_rate: f64,
    drop_rate: f64,
    burst_rate_per_us: f64,
    burst_len_us: u64,
    /// The current or next burst: start, and whether it has hit a byte.
    burst_start_us: u64,
    burst_hit: bool,
    stuck: Vec<(u64, u64)>,
    events: VecDeque<(u64, PowerEvent)>,
    stats: FaultStats,
}

impl Injector {
    /// The injector of `faults`; `index_of` maps a bus ID to the servo's index (validated
    /// faults name only existing IDs; others are ignored).
    pub(crate) fn new(faults: &SimFaults, index_of: impl Fn(u8) -> Option<usize>) -> Self {
        let mut events: Vec<(u64, PowerEvent)> = Vec::new();
        for d in &faults.servo_down {
            if let Some(i) = index_of(d.id) {
                events.push((us_of(d.at_s), PowerEvent::Down(i)));
                events.push((us_of(d.at_s + d.for_s), PowerEvent::Up(i)));
            }
        }
        for b in &faults.brownout {
            events.push((us_of(b.at_s), PowerEvent::Brownout));
        }
        // Stable: events at one time apply in the order given.
        events.sort_by_key(|e| e.0);
        let mut inj = Injector {
            byte_rng: SplitMix64::for_servo(faults.seed ^ BYTE_STREAM, 0),
            burst_rng: SplitMix64::for_servo(faults.seed ^ BURST_STREAM, 0),
            byte_error_rate: faults.byte_error_rate,
            drop_rate: faults.drop_rate,
            burst_rate_per_us: faults.burst_rate_per_s * 1e-6,
            burst_len_us: u64::from(faults.burst_length_us),
            burst_start_us: u64::MAX,
            burst_hit: false,
            stuck: faults
                .stuck
                .iter()
                .map(|s| (us_of(s.at_s), us_of(s.at_s + s.for_s)))
                .collect(),
            events: events.into(),
            stats: FaultStats::default(),
        };
        if inj.burst_rate_per_us > 0.0 && inj.burst_len_us > 0 {
            inj.burst_start_us = inj.next_gap_us();
        }
        inj
    }

    /// Exponentially distributed time to the next burst start, µs.
    fn next_gap_us(&mut self) -> u64 {
        let u = self.burst_rng.unit();
        let gap = -(1.0 - u).ln() / self.burst_rate_per_us;
        if gap.is_finite() {
            gap.min(1e15) as u64
        } else {
            u64::MAX / 2
        }
    }

    pub(crate) fn stats(&self) -> FaultStats {
        self.stats
    }

    /// Time of the next power event, µs (`u64::MAX`: none).
    pub(crate) fn next_event_us(&self) -> u64 {
        self.events.front().map_or(u64::MAX, |e| e.0)
    }

    /// The next power event due at or before `t_us`, counted.
    pub(crate) fn pop_event(&mut self, t_us: u64) -> Option<PowerEvent> {
        match self.events.front() {
            Some(&(t, ev)) if t <= t_us => {
                self.events.pop_front();
                match ev {
                    PowerEvent::Down(_) => self.stats.servo_downs += 1,
                    PowerEvent::Up(_) => self.stats.servo_ups += 1,
                    PowerEvent::Brownout => self.stats.brownouts += 1,
                }
                Some(ev)
            }
            _ => None,
        }
    }

    /// Whether the line is stuck at `t_us`.
    pub(crate) fn stuck_at(&self, t_us: u64) -> bool {
        self.stuck.iter().any(|&(a, b)| (a..b).contains(&t_us))
    }

    /// The byte everyone receives for `byte` ending at `end_us` (times never decrease
    /// between calls), `None` if it is lost.
    pub(crate) fn on_byte(&mut self, byte: u8, end_us: u64) -> Option<u8> {
        if self.stuck_at(end_us) {
            self.stats.stuck_bytes += 1;
            return None;
        }
        if self.burst_start_us != u64::MAX {
            while end_us >= self.burst_start_us.saturating_add(self.burst_len_us) {
                let gap = self.next_gap_us();
                self.burst_start_us = self
                    .burst_start_us
                    .saturating_add(self.burst_len_us)
                    .saturating_add(gap);
                self.burst_hit = false;
            }
            if end_us >= self.burst_start_us {
                if !self.burst_hit {
                    self.burst_hit = true;
                    self.stats.bursts += 1;
                }
                self.stats.burst_bytes += 1;
                return Some(self.burst_rng.next_u64() as u8);
            }
        }
        if self.drop_rate > 0.0 && self.byte_rng.unit() < self.drop_rate {
            self.stats.dropped_bytes += 1;
            return None;
        }
        if self.byte_error_rate > 0.0 && self.byte_rng.unit() < self.byte_error_rate {
            self.stats.corrupted_bytes += 1;
            let bit = self.byte_rng.below(8);
            return Some(byte ^ (1 << bit));
        }
        Some(byte)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rt_config::faults::{Brownout, ServoDown, Stuck};

    #[test]
    fn rates_are_met_and_reproducible() {
        let f = SimFaults {
            seed: 3,
            byte_error_rate: 0.01,
            drop_rate: 0.005,
            ..SimFaults::default()
        };
        let run = || {
            let mut inj = Injector::new(&f, |_| None);
            let out: Vec<Option<u8>> = (0..100_000u64).map(|t| inj.on_byte(0x55, t)).collect();
            (out, inj.stats())
        };
        let (a, sa) = run();
        let (b, sb) = run();
        assert_eq!((a, sa), (b, sb));
        assert!((400..600).contains(&sa.dropped_bytes), "{sa:?}");
        assert!((850..1150).contains(&sa.corrupted_bytes), "{sa:?}");
    }

    #[test]
    fn bursts_stuck_lines_and_power_events() {
        let f = SimFaults {
            burst_rate_per_s: 10.0,
            burst_length_us: 1000,
            servo_down: vec![ServoDown {
                id: 4,
                at_s: 0.5,
                for_s: 0.25,
            }],
            brownout: vec![Brownout { at_s: 0.6 }],
            stuck: vec![Stuck {
                at_s: 2.0,
                for_s: 0.001,
            }],
            ..SimFaults::default()
        };
        let mut inj = Injector::new(&f, |id| Some(usize::from(id) - 1));
        // One byte every 10 µs for 3 s.
        for t in (0..3_000_000u64).step_by(10) {
            let _ = inj.on_byte(0, t);
        }
        let s = inj.stats();
        assert_eq!(s.stuck_bytes, 100);
        // About 30 bursts of 100 bytes.
        assert!((15..50).contains(&s.bursts), "{s:?}");
        assert!(s.burst_bytes >= 90 * s.bursts && s.burst_bytes <= 101 * s.bursts);
        assert_eq!(inj.next_event_us(), 500_000);
        assert_eq!(inj.pop_event(499_999), None);
        assert_eq!(inj.pop_event(500_000), Some(PowerEvent::Down(3)));
        assert_eq!(inj.pop_event(1_000_000), Some(PowerEvent::Brownout));
        assert_eq!(inj.pop_event(1_000_000), Some(PowerEvent::Up(3)));
        assert_eq!(inj.pop_event(u64::MAX), None);
        assert_eq!(
            (
                inj.stats().servo_downs,
                inj.stats().brownouts,
                inj.stats().servo_ups
            ),
            (1, 1, 1)
        );
    }
}
