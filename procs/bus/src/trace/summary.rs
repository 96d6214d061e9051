//! The summary of a whole trace: what `hexapod trace check` reports.
//!
//! [`check`] runs the [`Checker`] over a parsed trace and collects the totals, the cycles and
//! their period, the servos that receive targets and which complete cycles missed a target
//! write to one of them, the violations and the line faults.
//!
//! Damaged frames from the servos' side (an RX frame with a bad CRC or no valid frame in it,
//! what a collision or line noise leaves) are line faults: the host is expected to notice,
//! count and retry them, so they are listed ([`Summary::line_faults`]) but are not rule
//! violations; `hexapod trace check --strict` fails on them too. A damaged host (TX) frame is
//! a violation.

use std::fmt;

use super::checker::{bit_test, CheckConfig, CheckEvent, Checker, Totals, Violation};
use super::format::{Dir, Trace};
use crate::rules::Rules;

/// Minimum, mean and maximum of a set of durations, µs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DurationStats {
    /// Smallest, µs.
    pub min_us: u64,
    /// Median, µs.
    pub median_us: u64,
    /// Mean, µs.
    pub mean_us: f64,
    /// Largest, µs.
    pub max_us: u64,
}

impl DurationStats {
    fn of(values: &mut [u64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        values.sort_unstable();
        let sum: u64 = values.iter().sum();
        Some(DurationStats {
            min_us: values[0],
            median_us: values[values.len() / 2],
            mean_us: sum as f64 / values.len() as f64,
            max_us: values[values.len() - 1],
        })
    }
}

/// A complete cycle that missed target writes to some servos.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MissingTargets {
    /// Cycle number, from 0.
    pub cycle: usize,
    /// Line of the write that started it.
    pub line: usize,
    /// Servo IDs the trace writes elsewhere but not in this cycle.
    pub servos: Vec<u8>,
}

/// The result of checking a whole trace.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Line speed, baud.
    pub baud: u32,
    /// Counts.
    pub totals: Totals,
    /// Complete cycles (from one cycle start to the next).
    pub cycles: usize,
    /// Cycle period statistics, when there is a complete cycle.
    pub cycle: Option<DurationStats>,
    /// Servo IDs that received target writes, ascending.
    pub servos: Vec<u8>,
    /// Complete cycles that missed a servo.
    pub missing_targets: Vec<MissingTargets>,
    /// Every broken rule, in line order.
    pub violations: Vec<Violation>,
    /// Damaged frames from the servos' side (RX `BadCrc` / `BadFrame`), in line order: faults
    /// of the line the host must handle, not rule violations.
    pub line_faults: Vec<Violation>,
}

impl Summary {
    /// True when no rule is broken.
    pub fn passed(&self) -> bool {
        self.violations.is_empty()
    }

    /// True when every complete cycle wrote a target to every servo the trace writes.
    pub fn every_servo_every_cycle(&self) -> bool {
        self.missing_targets.is_empty()
    }
}

/// Checks a parsed trace with the given rules (the trace's own baud rate is used).
pub fn check(trace: &Trace, rules: Rules) -> Summary {
    let mut checker = Checker::new(CheckConfig {
        baud: trace.baud,
        rules,
    });
    let mut violations = Vec::new();
    let mut cycles = Vec::new();
    let mut line_faults = Vec::new();
    for r in &trace.records {
        let mut sink = |e| match e {
            CheckEvent::Violation(
                v @ (Violation::BadCrc { dir: Dir::Rx, .. }
                | Violation::BadFrame { dir: Dir::Rx, .. }),
            ) => line_faults.push(v),
            CheckEvent::Violation(v) => violations.push(v),
            CheckEvent::Cycle(c) => cycles.push(c),
        };
        if r.restart {
            checker.restart();
        }
        if r.cycle_start {
            checker.begin_cycle(r.line, r.t_us, &mut sink);
        }
        checker.feed(r.line, r.t_us, r.dir, &r.bytes, &mut sink);
    }
    let mut all = [0u64; 4];
    for c in &cycles {
        for (a, t) in all.iter_mut().zip(&c.targets) {
            *a |= t;
        }
    }
    // The last (open) cycle's writes count for "servos the trace writes" too.
    for (a, t) in all.iter_mut().zip(checker.open_cycle_targets()) {
        *a |= t;
    }
    let servos: Vec<u8> = (0..=255u8).filter(|&id| bit_test(&all, id)).collect();
    let missing_targets = cycles
        .iter()
        .filter_map(|c| {
            let m: Vec<u8> = servos
                .iter()
                .copied()
                .filter(|&id| !bit_test(&c.targets, id))
                .collect();
            (!m.is_empty()).then_some(MissingTargets {
                cycle: c.index,
                line: c.line,
                servos: m,
            })
        })
        .collect();
    let mut periods: Vec<u64> = cycles.iter().map(|c| c.period_us).collect();
    Summary {
        baud: trace.baud,
        totals: checker.totals,
        cycles: cycles.len(),
        cycle: DurationStats::of(&mut periods),
        servos,
        missing_targets,
        violations,
        line_faults,
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let t = &self.totals;
        writeln!(
            f,
            "frames: {} ({} TX, {} RX) at {} baud over {:.3} s",
            t.tx + t.rx,
            t.tx,
            t.rx,
            self.baud,
            t.end_us as f64 / 1e6
        )?;
        writeln!(
            f,
            "host frames: {} target writes, {} reads ({} answered), {} other",
            t.target_writes, t.reads, t.answered_reads, t.other_writes
        )?;
        if t.sync_writes + t.sync_reads > 0 {
            writeln!(
                f,
                "sync frames: {} sync writes, {} sync reads (their servos counted above)",
                t.sync_writes, t.sync_reads
            )?;
        }
        if t.unexpected_responses > 0 || t.error_responses > 0 {
            writeln!(
                f,
                "responses: {} unexpected, {} with an error code",
                t.unexpected_responses, t.error_responses
            )?;
        }
        write!(f, "cycles: {}", self.cycles)?;
        if let Some(c) = self.cycle {
            write!(
                f,
                ", period min {} / median {} / mean {:.1} / max {} us",
                c.min_us, c.median_us, c.mean_us, c.max_us
            )?;
        }
        writeln!(f, "; {} servos receive targets", self.servos.len())?;
        if self.missing_targets.is_empty() {
            if self.cycles > 0 {
                writeln!(f, "every servo received a target in every cycle")?;
            }
        } else {
            writeln!(
                f,
                "{} cycles missed target writes:",
                self.missing_targets.len()
            )?;
            for m in self.missing_targets.iter().take(20) {
                writeln!(
                    f,
                    "  cycle {} (from line {}): servos {:?}",
                    m.cycle, m.line, m.servos
                )?;
            }
        }
        if !self.line_faults.is_empty() {
            writeln!(
                f,
                "line faults (damaged servo frames the host handled): {}",
                self.line_faults.len()
            )?;
            for v in self.line_faults.iter().take(10) {
                writeln!(f, "  {v}")?;
            }
            if self.line_faults.len() > 10 {
                writeln!(f, "  ... and {} more", self.line_faults.len() - 10)?;
            }
        }
        if self.violations.is_empty() {
            write!(f, "violations: none")
        } else {
            writeln!(f, "violations: {}", self.violations.len())?;
            for (i, v) in self.violations.iter().enumerate() {
                if i == 50 {
                    writeln!(f, "  ... and {} more", self.violations.len() - 50)?;
                    break;
                }
                writeln!(f, "  {v}")?;
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::fixtures::{edit, good_trace, target};
    use crate::trace::{
        parse, write_cycle_mark, write_frame, write_header, write_restart_mark, CYCLE_MARK,
        RESTART_MARK,
    };

    #[test]
    fn a_good_trace_passes_with_its_cycles_counted() {
        let trace = parse(&good_trace()).unwrap();
        assert_eq!(trace.baud, 1_000_000);
        assert_eq!(trace.records.len(), 30);
        let s = check(&trace, Rules::THESIS);
        assert!(s.passed(), "{s}");
        assert_eq!(s.cycles, 2);
        let c = s.cycle.unwrap();
        assert_eq!((c.min_us, c.max_us), (7600, 7600));
        assert_eq!(s.servos, (1..=8).collect::<Vec<_>>());
        assert!(s.every_servo_every_cycle());
        assert_eq!(s.totals.answered_reads, 3);
        assert_eq!(s.totals.target_writes, 24);
        let text = s.to_string();
        assert!(text.contains("violations: none"), "{text}");
    }

    #[test]
    fn a_restart_mark_starts_the_timing_afresh_and_drops_the_cut_cycle() {
        // Issue 13, defect 4: a restarted bus appends to its predecessor's trace. The
        // predecessor died in the middle of a cycle; the new bus starts right away, closer to
        // the last frames than the rules allow (it cannot know them).
        let mut out = Vec::new();
        write_header(&mut out, 1_000_000, None).unwrap();
        let mut t = 0;
        let cycle = |out: &mut Vec<u8>, t: &mut u64, ids: core::ops::RangeInclusive<u8>| {
            write_cycle_mark(out).unwrap();
            for id in ids {
                write_frame(out, *t, Dir::Tx, &target(id, 24000)).unwrap();
                *t += 300;
            }
        };
        for _ in 0..3 {
            cycle(&mut out, &mut t, 1..=4);
            t += 5000;
        }
        cycle(&mut out, &mut t, 1..=2);
        let killed_at = out.len();
        t -= 200;
        write_restart_mark(&mut out).unwrap();
        for _ in 0..3 {
            cycle(&mut out, &mut t, 1..=4);
            t += 5000;
        }
        let text = String::from_utf8(out).unwrap();
        let s = check(&parse(&text).unwrap(), Rules::THESIS);
        assert!(s.passed(), "{s}");
        assert!(s.every_servo_every_cycle(), "{s}");
        // Without the mark the same frames break the gap rule and a cycle misses servos.
        let mut unmarked = text[..killed_at].to_owned();
        unmarked.push_str(&text[killed_at + RESTART_MARK.len() + 1..]);
        let s = check(&parse(&unmarked).unwrap(), Rules::THESIS);
        assert!(!s.passed(), "{s}");
    }

    #[test]
    fn a_handover_mark_keeps_the_timing_so_the_spacing_is_checked_across_it() {
        // Issue 14: a bus that took over (`hexapod swap bus`) appends after `# handover`;
        // unlike a restart, the checker keeps its per-servo timing across the mark.
        let trace = |gap_us: u64| {
            let mut out = Vec::new();
            write_header(&mut out, 1_000_000, None).unwrap();
            let mut t = 0;
            for k in 0..4 {
                if k == 2 {
                    crate::trace::write_handover_mark(&mut out).unwrap();
                    t += gap_us;
                }
                write_cycle_mark(&mut out).unwrap();
                for id in 1..=4u8 {
                    write_frame(&mut out, t, Dir::Tx, &target(id, 24000)).unwrap();
                    t += 300;
                }
                t += 5000;
            }
            let text = String::from_utf8(out).unwrap();
            let parsed = parse(&text).unwrap();
            assert_eq!(parsed.records.iter().filter(|r| r.handover).count(), 1);
            check(&parsed, Rules::THESIS)
        };
        let s = trace(0);
        assert!(s.passed(), "{s}");
        assert_eq!(s.cycles, 3, "the cycle before the mark counts: {s}");
        // The new bus's first write to servo 1 only 1 ms after the old one's (the rule: 5 ms
        // after a target write) is caught across the mark, not across a restart mark.
        let mut early = Vec::new();
        write_header(&mut early, 1_000_000, None).unwrap();
        write_cycle_mark(&mut early).unwrap();
        write_frame(&mut early, 0, Dir::Tx, &target(1, 24000)).unwrap();
        crate::trace::write_handover_mark(&mut early).unwrap();
        write_cycle_mark(&mut early).unwrap();
        write_frame(&mut early, 1000, Dir::Tx, &target(1, 24000)).unwrap();
        let text = String::from_utf8(early).unwrap();
        let s = check(&parse(&text).unwrap(), Rules::THESIS);
        assert!(!s.passed(), "{s}");
        let restarted = text.replace(crate::trace::HANDOVER_MARK, RESTART_MARK);
        assert!(check(&parse(&restarted).unwrap(), Rules::THESIS).passed());
    }

    #[test]
    fn cycle_marks_keep_a_retried_write_to_the_first_servo_inside_its_cycle() {
        // Each cycle: writes to servos 1..=4, then a retry of servo 1's write (its echo was
        // damaged), marked as the bus marks them. Without marks the retry would start a cycle.
        let mut out = Vec::new();
        write_header(&mut out, 1_000_000, None).unwrap();
        let mut t = 0;
        for _ in 0..4 {
            write_cycle_mark(&mut out).unwrap();
            for id in 1..=4u8 {
                write_frame(&mut out, t, Dir::Tx, &target(id, 24000)).unwrap();
                t += 300;
            }
            t += 5000;
            write_frame(&mut out, t, Dir::Tx, &target(1, 24000)).unwrap();
            t += 5200;
        }
        let text = String::from_utf8(out).unwrap();
        let marked = check(&parse(&text).unwrap(), Rules::THESIS);
        assert!(marked.passed(), "{marked}");
        assert_eq!(marked.cycles, 3, "{marked}");
        assert!(marked.every_servo_every_cycle(), "{marked}");
        assert_eq!(marked.cycle.unwrap().median_us, 4 * 300 + 5000 + 5200);
        // The same frames without the marks: the heuristic sees the retries as cycles.
        let unmarked: String = text
            .lines()
            .filter(|l| *l != CYCLE_MARK)
            .map(|l| format!("{l}\n"))
            .collect();
        let s = check(&parse(&unmarked).unwrap(), Rules::THESIS);
        assert_eq!(s.cycles, 4, "{s}");
        // From a cycle's first write to its retry of that write, seen as a cycle start.
        assert_eq!(s.cycle.unwrap().min_us, 4 * 300 + 5000, "{s}");
    }

    #[test]
    fn overlapping_frames_and_missing_targets_are_reported() {
        // The response of line 12 starts inside its request (line 11 ends 100 µs after it).
        let text = good_trace();
        let t11: u64 = text
            .lines()
            .nth(10)
            .unwrap()
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let bad = edit(&text, 12, |l| {
            let rest = l.split_once(' ').unwrap().1;
            format!("{} {rest}", t11 + 50)
        });
        let s = check(&parse(&bad).unwrap(), Rules::THESIS);
        assert_eq!(
            s.violations[0].to_string(),
            "frame at line 12 starts 50 us before the frame at line 11 ends"
        );
        // Drop servo 5's write of the second cycle (line 17).
        let lines: Vec<&str> = text.lines().collect();
        let dropped: Vec<&str> = lines
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != 16)
            .map(|(_, l)| *l)
            .collect();
        let s = check(&parse(&dropped.join("\n")).unwrap(), Rules::THESIS);
        assert!(s.passed());
        assert_eq!(
            s.missing_targets,
            vec![MissingTargets {
                cycle: 1,
                line: 13,
                servos: vec![5]
            }]
        );
    }

    #[test]
    fn a_retried_write_to_the_first_servo_does_not_split_a_cycle() {
        // Cycle 0 ends with a retry of servo 1's write; cycle 1 starts with servo 1 again.
        let mut out = Vec::new();
        write_header(&mut out, 1_000_000, None).unwrap();
        let mut t = 0;
        for cycle in 0..3 {
            for id in 1..=3u8 {
                write_frame(&mut out, t, Dir::Tx, &target(id, 20000)).unwrap();
                t += 6000;
            }
            if cycle == 0 {
                write_frame(&mut out, t, Dir::Tx, &target(1, 20000)).unwrap();
                t += 6000;
            }
        }
        let s = check(
            &parse(std::str::from_utf8(&out).unwrap()).unwrap(),
            Rules::THESIS,
        );
        assert!(s.passed(), "{s}");
        assert_eq!(s.cycles, 2, "{s}");
        assert!(s.every_servo_every_cycle(), "{s}");
    }
}
