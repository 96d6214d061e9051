//! Firmware replay: the host frames of a trace, fed to fresh simulated servos at their
//! recorded times, and the frames the servos send back.
//!
//! ```text
//!  trace TX lines ──(t_us, bytes)──► BusSim (fresh: same seed, EEPROMs in memory)
//!                                     │ the log's line faults at their times
//!                                     ▼
//!                         servo bytes on the wire, grouped into frames
//!                         (back-to-back bytes of one servo) ──► compare with the RX lines
//! ```
//!
//! The servos run the unchanged `servo-fw` firmware, so this checks the firmware (and the
//! plant model behind the positions and currents it reports) against a recording without
//! the host side: the bus scheduler is not involved. A frame's time is its first byte's start
//! on the wire, which is how the scheduler dates the RX lines it records, so a recorded trace
//! and its firmware replay agree byte for byte and µs for µs, or something below the host
//! changed.

use hexapod_bus::trace::{Dir, Trace};
use hexapod_servo_sim::bus::{BusSim, Source, WireByte};
use hexapod_servo_sim::config::SimConfig;

use crate::line::{FaultSchedule, LineFault};
use crate::pipeline::ReplayError;

/// A frame on the wire: its first byte's start, µs, and its bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WireFrame {
    /// Start of the first byte, µs.
    pub t_us: u64,
    /// The bytes.
    pub bytes: Vec<u8>,
}

/// Groups servo bytes into frames: a frame is a run of back-to-back bytes from one servo.
#[derive(Debug, Default)]
struct Framer {
    current: Option<(Source, u64, WireFrame)>,
    frames: Vec<WireFrame>,
}

impl Framer {
    fn push(&mut self, b: WireByte) {
        if b.source == Source::Host {
            return;
        }
        if let Some((src, end, f)) = &mut self.current {
            if *src == b.source && *end == b.start_us {
                f.bytes.push(b.byte);
                *end = b.end_us;
                return;
            }
        }
        self.flush();
        self.current = Some((
            b.source,
            b.end_us,
            WireFrame {
                t_us: b.start_us,
                bytes: vec![b.byte],
            },
        ));
    }

    fn flush(&mut self) {
        if let Some((_, _, f)) = self.current.take() {
            self.frames.push(f);
        }
    }
}

/// Feeds the host (TX) frames of `trace` to fresh servos built from `sim` at their recorded
/// times, with `faults` applied at theirs, runs the servos until nothing more can reach the
/// wire, and returns every frame the servos sent, in wire order.
///
/// # Errors
/// [`ReplayError::Sim`] for an unusable simulator configuration, [`ReplayError::UnknownServo`]
/// for a fault naming an ID no simulated servo has.
pub fn servo_frames(
    trace: &Trace,
    sim: &SimConfig,
    faults: &[LineFault],
) -> Result<Vec<WireFrame>, ReplayError> {
    let mut bus = BusSim::new(sim).map_err(ReplayError::Sim)?;
    bus.set_host_baud(trace.baud);
    let mut schedule = FaultSchedule::new(&bus, faults).map_err(ReplayError::UnknownServo)?;
    let mut framer = Framer::default();
    for r in trace.records.iter().filter(|r| r.dir == Dir::Tx) {
        schedule.run_to(&mut bus, r.t_us);
        while let Some(b) = bus.pop_wire_byte() {
            framer.push(b);
        }
        bus.feed_host_bytes(&r.bytes, r.t_us);
    }
    // Run on until nothing more can reach the wire (the last responses).
    loop {
        let t = bus.next_output_us();
        if t == u64::MAX {
            break;
        }
        schedule.run_to(&mut bus, t);
        while let Some(b) = bus.pop_wire_byte() {
            framer.push(b);
        }
    }
    framer.flush();
    Ok(framer.frames)
}

/// The recorded servo (RX) frames of `trace`, as [`WireFrame`]s.
pub fn recorded_servo_frames(trace: &Trace) -> Vec<WireFrame> {
    trace
        .records
        .iter()
        .filter(|r| r.dir == Dir::Rx)
        .map(|r| WireFrame {
            t_us: r.t_us,
            bytes: r.bytes.clone(),
        })
        .collect()
}
