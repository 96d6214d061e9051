//! The real-time shell: [`BusSim`] against the real clock, behind a pseudo-terminal.
//!
//! ```text
//!   loop:
//!     now = µs since start (CLOCK_MONOTONIC)
//!     sim.advance(now)                  control loops and responses up to now
//!     write every byte delivered on the wire by now to the master (echo + responses)
//!     poll(master, until sim.next_output_us() or at most 5 ms)
//!     read what the host wrote; sim.feed_host_bytes(bytes, now) at the host's baud
//! ```
//!
//! Virtual time is the monotonic clock since start (plus [`POWER_UP_US`], the servos being
//! powered shortly before the link appears), so the simulated bus runs in real time:
//! a burst the host writes at once is spread over the wire at 10 bits a byte after the
//! previous byte's end, and the echo and the responses are written back when their last bit
//! has left the simulated line. Control loops emit no bytes, so the shell runs them in
//! batches whenever it wakes (at least every 5 ms); each still sees the virtual time of its
//! own 2.14 ms tick, so batching changes nothing the host can observe. The shell wakes up
//! exactly for the next byte that can appear on the line.
//!
//! The host's baud rate is read from the pty's termios before each burst is fed, so a host
//! that switches speed after a baud write is followed. If the host stops reading, its input
//! buffer fills; the shell keeps at most 64 KiB of unsent bytes and then drops the oldest,
//! counting them ([`ShellSummary::host_overrun_bytes`]), as a UART receiver overruns.

use std::io;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rustix::event::{PollFd, PollFlags};
use rustix::io::Errno;

use crate::bus::{BusSim, BusStats, ServoReport};
use crate::config::{ConfigError, SimConfig};
use crate::pty::{Pty, PtyError};

/// Longest sleep between two wake-ups, µs.
pub const MAX_SLEEP_US: u64 = 5_000;
/// Most unsent bytes kept for a host that does not read.
pub const MAX_BACKLOG: usize = 64 * 1024;
/// Virtual time the servos have been powered when the link appears, µs: every servo has
/// sampled its potentiometer a few times, so the first read finds a valid position.
pub const POWER_UP_US: u64 = 10_000;

/// What the shell runs.
#[derive(Debug, Clone)]
pub struct ShellOptions {
    /// Symbolic link to create for the pty's slave.
    pub link: PathBuf,
    /// The pty's initial line speed and the host's assumed baud until it sets one, bit/s.
    pub baud: u32,
    /// The simulated bus.
    pub sim: SimConfig,
}

/// Flags the shell watches (set from signal handlers or another thread).
#[derive(Debug, Default)]
pub struct ShellFlags {
    /// Stop and return the summary.
    pub stop: AtomicBool,
    /// Print the per-servo report to stderr (then cleared).
    pub dump: AtomicBool,
}

/// What the shell reports when it stops.
#[derive(Debug, Clone)]
pub struct ShellSummary {
    /// Per-servo reports.
    pub reports: Vec<ServoReport>,
    /// Bus counters.
    pub bus: BusStats,
    /// Bytes dropped because the host did not read them.
    pub host_overrun_bytes: u64,
    /// Virtual time at the stop, µs.
    pub elapsed_us: u64,
}

/// Errors of the shell.
#[derive(Debug)]
#[non_exhaustive]
pub enum ShellError {
    /// The simulation configuration is invalid.
    Config(ConfigError),
    /// The pty could not be set up.
    Pty(PtyError),
    /// Reading or writing the pty master failed.
    Io(io::Error),
}

impl core::fmt::Display for ShellError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Config(e) => write!(f, "{e}"),
            Self::Pty(e) => write!(f, "{e}"),
            Self::Io(e) => write!(f, "pty i/o: {e}"),
        }
    }
}

impl std::error::Error for ShellError {}

/// Runs the simulator until `flags.stop` is set. `on_ready` is called once the link exists
/// and the simulation runs (with the pty, e.g. to log its slave path).
///
/// # Errors
/// [`ShellError`]; the link is removed in every case.
pub fn run(
    opts: &ShellOptions,
    flags: &ShellFlags,
    on_ready: impl FnOnce(&Pty),
) -> Result<ShellSummary, ShellError> {
    let mut sim = BusSim::new(&opts.sim).map_err(ShellError::Config)?;
    sim.advance(POWER_UP_US);
    let pty = Pty::open(Some(&opts.link), opts.baud).map_err(ShellError::Pty)?;
    sim.set_host_baud(opts.baud);
    on_ready(&pty);

    let start = Instant::now();
    let now_us = || POWER_UP_US + start.elapsed().as_micros() as u64;
    let mut backlog: Vec<u8> = Vec::with_capacity(4096);
    let mut overrun = 0u64;
    let mut rx = [0u8; 4096];

    while !flags.stop.load(Ordering::Relaxed) {
        if flags.dump.swap(false, Ordering::Relaxed) {
            eprint!("{}", format_reports(&sim.reports(), &sim.stats(), overrun));
        }
        let now = now_us();
        sim.advance(now);
        while let Some(wb) = sim.pop_wire_byte() {
            backlog.push(wb.byte);
        }
        if backlog.len() > MAX_BACKLOG {
            let excess = backlog.len() - MAX_BACKLOG;
            backlog.drain(..excess);
            overrun += excess as u64;
        }
        if !backlog.is_empty() {
            match rustix::io::write(pty.master(), &backlog) {
                Ok(n) => {
                    backlog.drain(..n);
                }
                Err(Errno::AGAIN | Errno::INTR) => {}
                Err(e) => return Err(ShellError::Io(e.into())),
            }
        }

        let wake = sim.next_output_us().min(now + MAX_SLEEP_US);
        let wait_us = wake.saturating_sub(now_us());
        let timeout = rustix::time::Timespec {
            tv_sec: (wait_us / 1_000_000) as i64,
            tv_nsec: ((wait_us % 1_000_000) * 1_000) as i64,
        };
        // Also wake for writability while output waits for a slow reader.
        let events = if backlog.is_empty() {
            PollFlags::IN
        } else {
            PollFlags::IN | PollFlags::OUT
        };
        let master = pty.master();
        let mut fds = [PollFd::new(&master, events)];
        match rustix::event::poll(&mut fds, Some(&timeout)) {
            Ok(_) | Err(Errno::INTR) => {}
            Err(e) => return Err(ShellError::Io(e.into())),
        }
        if fds[0].revents().contains(PollFlags::IN) {
            loop {
                match rustix::io::read(pty.master(), &mut rx) {
                    Ok(0) => break,
                    Ok(n) => {
                        let t = now_us();
                        if let Ok(baud) = pty.host_baud() {
                            sim.set_host_baud(baud);
                        }
                        sim.advance(t);
                        sim.feed_host_bytes(&rx[..n], t);
                        if n < rx.len() {
                            break;
                        }
                    }
                    Err(Errno::AGAIN | Errno::INTR) => break,
                    // No host has the slave open right now (cannot happen while we hold it,
                    // but a kernel may report it transiently): wait for the next poll.
                    Err(Errno::IO) => break,
                    Err(e) => return Err(ShellError::Io(e.into())),
                }
            }
        }
    }
    let end = now_us();
    sim.advance(end);
    Ok(ShellSummary {
        reports: sim.reports(),
        bus: sim.stats(),
        host_overrun_bytes: overrun,
        elapsed_us: end,
    })
}

/// The per-servo counters as a text table (what SIGUSR1 and the exit print).
pub fn format_reports(reports: &[ServoReport], bus: &BusStats, overrun: u64) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "servo-sim: host {} B, servos {} B, collisions {}, host overrun {} B",
        bus.host_bytes, bus.servo_bytes, bus.collisions, overrun
    );
    let _ = writeln!(
        s,
        "{:>3} {:>3} {:>7} {:>7} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>5} {:>5} {:>8} {:>6} {:>6} {:>6}",
        "idx", "id", "baud", "frames", "bcast", "lost", "crc", "crcme", "rej", "resp", "trips",
        "motor", "angle", "amps", "peakA", "temp"
    );
    for r in reports {
        let c = &r.counters;
        let _ = writeln!(
            s,
            "{:>3} {:>3} {:>7} {:>7} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>5} {:>5} {:>8.2} {:>6.3} {:>6.3} {:>6.1}",
            r.index,
            r.id,
            r.baud,
            c.frames_for_me,
            c.broadcasts,
            c.lost_busy,
            r.rx_crc_errors,
            c.crc_errors_for_me,
            c.rejected,
            c.responses,
            c.protection_trips,
            if r.tripped { "trip" } else if r.motor_enabled { "on" } else { "off" },
            r.angle_deg,
            r.current_a.abs(),
            r.peak_current_a,
            r.temperature_c
        );
    }
    s
}
