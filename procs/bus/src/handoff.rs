//! What the bus's real-time thread exchanges with the rest of the process without blocking
//! or allocating: its input (the latest joint targets in shared memory), its telemetry (to the
//! main thread, which publishes) and its trace (to a writer thread, which writes the file).
//! Each hand-off is a preallocated wait-free ring (`rtrb`) or a shared-memory read; a full ring
//! drops and counts, it never blocks the bus.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::thread;
use std::time::Duration;

use hexapod_node::signals::Stop;
use iceoryx2::port::subscriber::Subscriber;
use shm_types::ipc::{self, Ipc};
use shm_types::{BusStats, JointTargets, ServoFeedback};

use crate::bus_loop::TargetSource;
use crate::schedule::WireEvent;
use crate::trace;

/// Frames the trace ring holds (about 0.4 s of a busy bus; each is 48 bytes).
pub const TRACE_RING_FRAMES: usize = 16384;
/// Cycles of telemetry the [`Outbox`] ring holds (about 0.6 s of cycles).
pub const OUTBOX_CYCLES: usize = 64;

/// What one cycle hands the main thread.
#[derive(Debug, Clone, Copy)]
pub struct CycleTelemetry {
    /// Servo feedback as of the cycle's end.
    pub feedback: ServoFeedback,
    /// Bus statistics after the cycle.
    pub stats: BusStats,
    /// The bus's error total (port, input, line and rule errors).
    pub errors: u64,
    /// The cycle had a port error, or the link is down.
    pub degraded: bool,
    /// Times the port was reopened so far.
    pub reopens: u64,
    /// `input_time_ns` of the joint targets in use (stamped into every message).
    pub input_time_ns: u64,
    /// Servos with the thesis firmware that refuse `[bus.gains]` extension registers
    /// (`Scheduler::gains_refused`), for the shell's warning.
    pub gains_refused: u8,
}

/// The RT thread's end of the telemetry hand-off: a preallocated wait-free ring and a wake-up
/// of the consumer thread (`Thread::unpark`: an atomic swap and, when the thread sleeps, one
/// futex wake). [`Outbox::post`] neither allocates nor blocks.
#[derive(Debug)]
pub struct Outbox {
    ring: rtrb::Producer<CycleTelemetry>,
    consumer: Option<thread::Thread>,
}

impl Outbox {
    /// A ring of [`OUTBOX_CYCLES`] and its consumer end; `consumer` (set with
    /// [`Outbox::wake`]) is woken after each post.
    pub fn new() -> (Self, rtrb::Consumer<CycleTelemetry>) {
        let (ring, rx) = rtrb::RingBuffer::new(OUTBOX_CYCLES);
        (
            Outbox {
                ring,
                consumer: None,
            },
            rx,
        )
    }

    /// The thread to wake after each post.
    pub fn wake(mut self, t: thread::Thread) -> Self {
        self.consumer = Some(t);
        self
    }

    /// Wakes the consumer thread without posting.
    pub fn wake_consumer(&self) {
        if let Some(p) = &self.consumer {
            p.unpark();
        }
    }

    /// Hands over one cycle's telemetry; false (and nothing queued) when the ring is full.
    pub fn post(&mut self, t: CycleTelemetry) -> bool {
        let ok = self.ring.push(t).is_ok();
        if let Some(p) = &self.consumer {
            p.unpark();
        }
        ok
    }
}

/// The RT thread's end of the trace: every wire event, stamped relative to the trace start,
/// into the preallocated ring (a full ring drops and counts).
#[derive(Debug)]
pub struct TraceTap {
    ring: Option<rtrb::Producer<WireEvent>>,
    t0_us: u64,
    /// Frames dropped because the ring was full.
    pub dropped: u64,
}

impl TraceTap {
    /// A tap into `ring` (none: no trace), times relative to `t0_us`.
    pub fn new(ring: Option<rtrb::Producer<WireEvent>>, t0_us: u64) -> Self {
        TraceTap {
            ring,
            t0_us,
            dropped: 0,
        }
    }

    /// The trace's time zero, µs on the clock of the wire events.
    pub fn t0_us(&self) -> u64 {
        self.t0_us
    }

    /// Moves the trace's time zero (a bus that took over goes on on its predecessor's).
    pub fn set_t0_us(&mut self, t0_us: u64) {
        self.t0_us = t0_us;
    }

    /// Whether frames are recorded.
    pub fn is_on(&self) -> bool {
        self.ring.is_some()
    }

    /// Records one wire event.
    pub fn push(&mut self, ev: &WireEvent) {
        if let Some(p) = self.ring.as_mut() {
            let mut ev = *ev;
            ev.t_us = ev.t_us.saturating_sub(self.t0_us);
            if p.push(ev).is_err() {
                self.dropped += 1;
            }
        }
    }
}

/// The joint targets of the bus process: the latest sample in shared memory (a read that
/// neither blocks nor allocates), counting receive errors and inputs that were replaced in
/// the queue before the bus read them.
#[derive(Debug)]
pub struct ShmTargets {
    rx: Subscriber<Ipc, JointTargets, ()>,
    last_input_ns: u64,
    /// Failed reads (a broken connection).
    pub receive_errors: u64,
    /// Teleop inputs whose samples were all replaced by a newer input's before a read.
    pub superseded: u64,
}

impl ShmTargets {
    /// Reads from `rx`.
    pub fn new(rx: Subscriber<Ipc, JointTargets, ()>) -> Self {
        ShmTargets {
            rx,
            last_input_ns: 0,
            receive_errors: 0,
            superseded: 0,
        }
    }
}

impl TargetSource for ShmTargets {
    fn latest(&mut self, _now_us: u64) -> Option<JointTargets> {
        // Distinct inputs among the skipped samples (they come in input order).
        let mut skipped_input = 0u64;
        let mut skipped = 0u64;
        let last = self.last_input_ns;
        let r = ipc::latest_with(&self.rx, |s| {
            let t = s.stamp.input_time_ns;
            if t != 0 && t != last && t != skipped_input {
                skipped_input = t;
                skipped += 1;
            }
        });
        match r {
            Ok(Some(t)) => {
                // The newest sample's own input is not skipped.
                if skipped_input == t.stamp.input_time_ns && skipped > 0 {
                    skipped -= 1;
                }
                self.superseded += skipped;
                self.last_input_ns = t.stamp.input_time_ns;
                Some(t)
            }
            Ok(None) => None,
            Err(_) => {
                self.receive_errors += 1;
                None
            }
        }
    }
}

/// How a trace file begins.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TraceStart {
    /// A new file: the header first.
    New,
    /// Appending to the trace of a bus that died before this one: a
    /// [`trace::RESTART_MARK`] line first.
    Restart,
    /// Appending to the trace of the bus this one took over from (`hexapod swap bus`): a
    /// [`trace::HANDOVER_MARK`] line first.
    Handover,
}

/// Writes trace frames from the ring to `file` until `stop` is set and the ring is empty
/// (the trace writer thread); returns the frames written. `t0_ns` (CLOCK_MONOTONIC at
/// `t_us = 0`, the time the tap stamps frames from) goes in the header of a
/// [`TraceStart::New`] file; when appending, the file already has the header of a bus before
/// this one (same `t0_ns`) and a mark line goes first instead.
///
/// # Errors
/// The file's I/O error.
pub fn trace_writer(
    file: File,
    baud: u32,
    t0_ns: u64,
    start: TraceStart,
    mut rx: rtrb::Consumer<WireEvent>,
    stop: &Stop,
) -> io::Result<u64> {
    let mut w = BufWriter::new(file);
    // When appending the predecessor's header stands (the opener cut a last line a killed
    // writer left unfinished).
    match start {
        TraceStart::New => trace::write_header(&mut w, baud, Some(t0_ns))?,
        TraceStart::Restart => trace::write_restart_mark(&mut w)?,
        TraceStart::Handover => trace::write_handover_mark(&mut w)?,
    }
    let mut frames = 0u64;
    loop {
        let mut any = false;
        while let Ok(ev) = rx.pop() {
            any = true;
            frames += 1;
            let dir = if ev.tx {
                trace::Dir::Tx
            } else {
                trace::Dir::Rx
            };
            if ev.cycle_start {
                trace::write_cycle_mark(&mut w)?;
            }
            trace::write_frame(&mut w, ev.t_us, dir, ev.frame())?;
        }
        if !any {
            if stop.requested() && rx.is_empty() {
                break;
            }
            w.flush()?;
            thread::sleep(Duration::from_millis(5));
        }
    }
    w.flush()?;
    Ok(frames)
}
