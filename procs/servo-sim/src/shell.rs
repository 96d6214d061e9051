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
//! when the frame in flight ends (or a servo starts a response) and writes the whole frame
//! at once, at the instant its last bit leaves the line: a host stamps a received frame at
//! its end minus its duration and can act on it only then, so it sees the same times as
//! byte by byte, with one wake-up a frame instead of one a byte (which cost the simulator
//! about 40 % of a core in the kernel at 1 Mbaud).
//!
//! The host's baud rate is read from the pty's termios before each burst is fed, so a host
//! that switches speed after a baud write is followed. If the host stops reading, its input
//! buffer fills; the shell keeps at most 64 KiB of unsent bytes and then drops the oldest,
//! counting them ([`ShellSummary::host_overrun_bytes`]), as a UART receiver overruns.

use std::io;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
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
    /// What the fault injector did.
    pub faults: crate::faults::FaultStats,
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

/// The simulator behind its pty, stepped by its owner: [`Shell::poll`] serves the line for
/// a bounded time, so a process loop can beat its heartbeat and look at its stop flag in
/// between.
#[derive(Debug)]
pub struct Shell {
    sim: BusSim,
    pty: Pty,
    start: Instant,
    backlog: Vec<u8>,
    overrun: u64,
    rx: Box<[u8; 4096]>,
}

impl Shell {
    /// Powers up the servos and opens the pty with its link.
    ///
    /// # Errors
    /// [`ShellError::Config`], [`ShellError::Pty`].
    pub fn open(opts: &ShellOptions) -> Result<Self, ShellError> {
        let mut sim = BusSim::new(&opts.sim).map_err(ShellError::Config)?;
        sim.advance(POWER_UP_US);
        let pty = Pty::open(Some(&opts.link), opts.baud).map_err(ShellError::Pty)?;
        sim.set_host_baud(opts.baud);
        Ok(Shell {
            sim,
            pty,
            start: Instant::now(),
            backlog: Vec::with_capacity(4096),
            overrun: 0,
            rx: Box::new([0; 4096]),
        })
    }

    /// The simulated bus (and its body).
    pub fn sim(&self) -> &BusSim {
        &self.sim
    }

    /// The simulated bus, mutable (to take the body's IMU readings).
    pub fn sim_mut(&mut self) -> &mut BusSim {
        &mut self.sim
    }

    /// The pty (its slave path, for the log).
    pub fn pty(&self) -> &Pty {
        &self.pty
    }

    /// The shell's clock: µs of virtual time, which runs with CLOCK_MONOTONIC.
    pub fn now_us(&self) -> u64 {
        POWER_UP_US + self.start.elapsed().as_micros() as u64
    }

    /// Serves the line for about `max_wait` (at most [`MAX_SLEEP_US`] per wait): runs the
    /// servos up to now, writes what reached the host's side of the wire, waits for the host
    /// or the next byte on the line, and feeds what the host wrote.
    ///
    /// # Errors
    /// [`ShellError::Io`] when the pty fails.
    pub fn poll(&mut self, max_wait: std::time::Duration) -> Result<(), ShellError> {
        let until = self.now_us() + max_wait.as_micros() as u64;
        loop {
            self.step(until)?;
            if self.now_us() >= until {
                return Ok(());
            }
        }
    }

    fn step(&mut self, until_us: u64) -> Result<(), ShellError> {
        let now = self.now_us();
        self.sim.advance(now);
        while let Some(wb) = self.sim.pop_wire_byte() {
            self.backlog.push(wb.byte);
        }
        if self.backlog.len() > MAX_BACKLOG {
            let excess = self.backlog.len() - MAX_BACKLOG;
            self.backlog.drain(..excess);
            self.overrun += excess as u64;
        }
        if !self.backlog.is_empty() {
            match rustix::io::write(self.pty.master(), &self.backlog) {
                Ok(n) => {
                    self.backlog.drain(..n);
                }
                Err(Errno::AGAIN | Errno::INTR) => {}
                Err(e) => return Err(ShellError::Io(e.into())),
            }
        }

        // Whole frames: wake when the burst in flight ends (or a servo starts a response),
        // not at each of its bytes (BusSim::next_burst_end_us).
        let wake = self
            .sim
            .next_burst_end_us()
            .min(now + MAX_SLEEP_US)
            .min(until_us.max(now));
        let wait_us = wake.saturating_sub(self.now_us());
        let timeout = rustix::time::Timespec {
            tv_sec: (wait_us / 1_000_000) as i64,
            tv_nsec: ((wait_us % 1_000_000) * 1_000) as i64,
        };
        // Also wake for writability while output waits for a slow reader.
        let events = if self.backlog.is_empty() {
            PollFlags::IN
        } else {
            PollFlags::IN | PollFlags::OUT
        };
        let master = self.pty.master();
        let mut fds = [PollFd::new(&master, events)];
        match rustix::event::poll(&mut fds, Some(&timeout)) {
            Ok(_) | Err(Errno::INTR) => {}
            Err(e) => return Err(ShellError::Io(e.into())),
        }
        if fds[0].revents().contains(PollFlags::IN) {
            loop {
                match rustix::io::read(self.pty.master(), &mut self.rx[..]) {
                    Ok(0) => break,
                    Ok(n) => {
                        let t = self.now_us();
                        if let Ok(baud) = self.pty.host_baud() {
                            self.sim.set_host_baud(baud);
                        }
                        self.sim.advance(t);
                        self.sim.feed_host_bytes(&self.rx[..n], t);
                        if n < self.rx.len() {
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
        Ok(())
    }

    /// The per-servo table as text (what SIGUSR1 and the exit print).
    pub fn report(&self) -> String {
        let mut s = format_reports(&self.sim.reports(), &self.sim.stats(), self.overrun);
        let f = self.sim.fault_stats();
        if f != crate::faults::FaultStats::default() {
            s.push_str(&format_faults(&f));
        }
        s
    }

    /// Stops: runs the servos up to now and reports (the link is removed when the shell is
    /// dropped).
    pub fn finish(mut self) -> ShellSummary {
        let end = self.now_us();
        self.sim.advance(end);
        ShellSummary {
            reports: self.sim.reports(),
            bus: self.sim.stats(),
            faults: self.sim.fault_stats(),
            host_overrun_bytes: self.overrun,
            elapsed_us: end,
        }
    }
}

/// Runs the simulator until `flags.stop` is set (a thread of a test or a tool). `on_ready` is
/// called once the link exists and the simulation runs (with the pty, e.g. to log its slave
/// path).
///
/// # Errors
/// [`ShellError`]; the link is removed in every case.
pub fn run(
    opts: &ShellOptions,
    flags: &ShellFlags,
    on_ready: impl FnOnce(&Pty),
) -> Result<ShellSummary, ShellError> {
    let shell = Shell::open(opts)?;
    on_ready(shell.pty());
    serve(shell, flags)
}

/// Serves the line until `flags.stop`.
fn serve(mut shell: Shell, flags: &ShellFlags) -> Result<ShellSummary, ShellError> {
    while !flags.stop.load(Ordering::Relaxed) {
        if flags.dump.swap(false, Ordering::Relaxed) {
            eprint!("{}", shell.report());
        }
        shell.poll(std::time::Duration::from_micros(MAX_SLEEP_US))?;
    }
    Ok(shell.finish())
}

/// The simulator served by a thread of the calling process, for tests and benches that
/// drive it over its pty: the link exists when [`spawn`] returns. [`Background::stop`]
/// ends it and returns the summary; dropping it stops it too.
#[derive(Debug)]
pub struct Background {
    flags: Arc<ShellFlags>,
    slave: PathBuf,
    thread: Option<JoinHandle<Result<ShellSummary, ShellError>>>,
}

/// Opens the simulator's pty and link (as [`run`]) and serves it from a new thread.
///
/// # Errors
/// [`ShellError`] of [`Shell::open`]; [`ShellError::Io`] if no thread can be started.
pub fn spawn(opts: &ShellOptions) -> Result<Background, ShellError> {
    let shell = Shell::open(opts)?;
    let slave = shell.pty().slave_path().to_owned();
    let flags = Arc::new(ShellFlags::default());
    let thread_flags = Arc::clone(&flags);
    let thread = std::thread::Builder::new()
        .name("servo-sim".into())
        .spawn(move || serve(shell, &thread_flags))
        .map_err(ShellError::Io)?;
    Ok(Background {
        flags,
        slave,
        thread: Some(thread),
    })
}

impl Background {
    /// The pty's slave device (what the link points to).
    pub fn slave_path(&self) -> &std::path::Path {
        &self.slave
    }

    /// The flags the serving thread watches (e.g. `dump`).
    pub fn flags(&self) -> &ShellFlags {
        &self.flags
    }

    /// Stops the simulator and returns its summary; the link is removed.
    ///
    /// # Errors
    /// What the serving thread failed with; [`ShellError::Io`] if it panicked.
    pub fn stop(mut self) -> Result<ShellSummary, ShellError> {
        self.join()
    }

    fn join(&mut self) -> Result<ShellSummary, ShellError> {
        self.flags.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(ShellError::Io(io::Error::other(
                "servo-sim thread panicked",
            ))),
            None => Err(ShellError::Io(io::Error::other(
                "servo-sim already stopped",
            ))),
        }
    }
}

impl Drop for Background {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.join();
        }
    }
}

/// The fault counters as one line.
pub fn format_faults(f: &crate::faults::FaultStats) -> String {
    format!("servo-sim faults: {f}\n")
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
