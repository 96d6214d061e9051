//! The bus trace parser and checker (`hexapod trace check`) on arbitrary text: no panic;
//! a trace that parses is written back with the trace writer and parses to the same
//! frames; the checker takes every trace that parses, whatever its times and bytes.
//!
//! Input: the text of a trace file (bytes that are not UTF-8 are replaced, as a reader of a
//! damaged file would see them).

use hexapod_bus::rules::Rules;
use hexapod_bus::trace::{self, format};

/// Runs one input; panics on a property violation (what the fuzzer looks for).
pub fn check(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let Ok(parsed) = trace::parse(&text) else {
        return;
    };
    // Written back, it parses to the same frames (line numbers aside).
    let mut out = Vec::new();
    format::write_header(&mut out, parsed.baud, parsed.t0_ns).expect("to memory");
    for r in &parsed.records {
        if r.restart {
            format::write_restart_mark(&mut out).expect("to memory");
        }
        if r.cycle_start {
            format::write_cycle_mark(&mut out).expect("to memory");
        }
        format::write_frame(&mut out, r.t_us, r.dir, &r.bytes).expect("to memory");
    }
    let again = trace::parse(&String::from_utf8(out).expect("the writer writes UTF-8"))
        .expect("the writer's output parses");
    assert_eq!(again.baud, parsed.baud);
    assert_eq!(again.records.len(), parsed.records.len());
    for (a, b) in again.records.iter().zip(&parsed.records) {
        assert_eq!(
            (a.t_us, a.dir, &a.bytes, a.cycle_start, a.restart),
            (b.t_us, b.dir, &b.bytes, b.cycle_start, b.restart)
        );
    }
    let summary = trace::check(&parsed, Rules::THESIS);
    let _ = summary.to_string();
    let _ = summary.passed();
}
