//! The bus process: a real-time thread that owns the serial port and drives the scheduler on
//! CLOCK_MONOTONIC.
//!
//! ```text
//!   RT thread (SCHED_FIFO, pinned, mlockall)               trace writer thread
//!   ┌──────────────────────────────────────────────┐      ┌──────────────────────┐
//!   │ cycle start: ipc::latest(JointTargets)        │      │ pop WireEvents,      │
//!   │ loop poll(now):                               │ SPSC │ format "t TX hex",   │
//!   │   Transmit  -> write(fd); on_transmitted(now) │ ring │ buffered file writes │
//!   │   WaitUntil -> clock_nanosleep(ABS) + spin    │ ───► │                      │
//!   │   WaitRx    -> ppoll(fd, deadline); read      │      └──────────────────────┘
//!   │ cycle done: post ServoFeedback, BusStats,     │ SPSC │ bus-publish thread   │
//!   │             Heartbeat (every 100 ms)          │ ───► │ iceoryx2 publishers  │
//!   └──────────────────────────────────────────────┘ ring └──────────────────────┘
//! ```
//!
//! The RT thread reads its input (the latest joint targets) through iceoryx2 itself, which
//! does not allocate, but it does not publish: iceoryx2 0.10 allocates when it loans a
//! sample, so the feedback, statistics and heartbeats of each cycle go through a second
//! preallocated ring ([`Outbox`]) to a normal-priority thread that owns the publishers. A full
//! ring drops the cycle's telemetry and counts it ([`ShellCounters::telemetry_dropped`]).
//!
//! The steady-state loop ([`BusLoop::run_cycle`]) allocates nothing and logs nothing: the
//! scheduler uses fixed arrays, reads and writes go straight to the file descriptor through
//! rustix (errors are `Errno` values, not boxed `io::Error`s), and trace frames go into a
//! preallocated wait-free ring (`rtrb`) that a normal-priority thread drains into the file. A
//! full ring drops the frame and counts it; it never blocks the bus. The integration test
//! `tests/no_alloc.rs` counts allocations across thousands of cycles to hold this.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::os::fd::AsFd;

use serialport::SerialPort as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread;
use std::time::Duration;

use rustix::event::{PollFd, PollFlags};
use rustix::time::{ClockId, Timespec};
use shm_types::ipc::{self, Ipc, StampedPublisher};
use shm_types::{
    BusState, BusStats, Instance, JointTargets, LinkState, ProcessKind, ProcessState,
    ServoFeedback, NOT_AVAILABLE_US,
};

use crate::schedule::{
    Action, CycleReport, SafetyState, ScheduleConfig, ScheduleError, Scheduler, TargetsIn,
    WireEvent, MAX_SERVOS,
};
use crate::trace;

/// Frames the trace ring holds (about 0.4 s of a busy bus; each is 48 bytes).
pub const TRACE_RING_FRAMES: usize = 16384;
/// Heartbeat period.
pub const HEARTBEAT_PERIOD_US: u64 = 100_000;
/// Default spin before an absolute deadline, µs: `clock_nanosleep` wakes up to this early and
/// the rest is spun (the bench measures the lateness with and without).
pub const DEFAULT_SPIN_US: u64 = 50;

/// The monotonic clock of the bus thread, in µs.
pub trait Clock {
    /// Now, µs.
    fn now_us(&mut self) -> u64;
    /// Returns at `t_us` or soon after.
    fn sleep_until(&mut self, t_us: u64);
}

/// CLOCK_MONOTONIC with absolute-deadline sleeps: `clock_nanosleep(TIMER_ABSTIME)` until
/// `spin_us` before the deadline, then a spin on `clock_gettime` (vDSO, no system call).
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    /// Spin this long before each deadline, µs (0: sleep only).
    pub spin_us: u64,
}

impl Default for MonotonicClock {
    fn default() -> Self {
        MonotonicClock {
            spin_us: DEFAULT_SPIN_US,
        }
    }
}

/// CLOCK_MONOTONIC now, µs.
pub fn monotonic_us() -> u64 {
    let t = rustix::time::clock_gettime(ClockId::Monotonic);
    (t.tv_sec as u64) * 1_000_000 + (t.tv_nsec as u64) / 1000
}

fn timespec_us(t_us: u64) -> Timespec {
    Timespec {
        tv_sec: (t_us / 1_000_000) as _,
        tv_nsec: ((t_us % 1_000_000) * 1000) as _,
    }
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `t_us` with `clock_nanosleep(TIMER_ABSTIME)`
/// (interrupted sleeps are resumed; an absolute deadline does not drift).
pub fn sleep_until_abs(t_us: u64) {
    let ts = timespec_us(t_us);
    while let Err(rustix::io::Errno::INTR) =
        rustix::thread::clock_nanosleep_absolute(ClockId::Monotonic, &ts)
    {}
}

impl Clock for MonotonicClock {
    fn now_us(&mut self) -> u64 {
        monotonic_us()
    }

    fn sleep_until(&mut self, t_us: u64) {
        if t_us > self.spin_us {
            let wake = t_us - self.spin_us;
            if monotonic_us() < wake {
                sleep_until_abs(wake);
            }
        }
        while monotonic_us() < t_us {
            std::hint::spin_loop();
        }
    }
}

/// The byte stream to the servos.
pub trait Port {
    /// Writes a whole frame.
    ///
    /// # Errors
    /// The OS error.
    fn write_frame(&mut self, bytes: &[u8]) -> Result<(), rustix::io::Errno>;
    /// Waits until bytes can be read or `timeout_us` passes, then reads what is there
    /// (0 on timeout).
    ///
    /// # Errors
    /// The OS error.
    fn read_timeout(&mut self, buf: &mut [u8], timeout_us: u64)
        -> Result<usize, rustix::io::Errno>;
}

/// A serial device: configured by the `serialport` crate (baud, 8N1, raw, no flow control,
/// exclusive), read and written through its file descriptor with rustix.
#[derive(Debug)]
pub struct SerialLine {
    // Keeps the device configured and exclusively owned while the line is open.
    _config: serialport::TTYPort,
    file: File,
}

/// Failure to open the serial port.
#[derive(Debug)]
#[non_exhaustive]
pub enum PortError {
    /// `serialport` could not open or configure the device.
    Configure(serialport::Error),
    /// The device could not be opened for I/O.
    Open(io::Error),
    /// The kernel's RS485 mode could not be switched on (`echo = "rs485"` on a device whose
    /// driver has no RS485 support, such as a pseudo-terminal or most USB adapters).
    Rs485(io::Error),
}

impl std::fmt::Display for PortError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PortError::Configure(e) => write!(f, "cannot configure the serial port: {e}"),
            PortError::Open(e) => write!(f, "cannot open the serial port: {e}"),
            PortError::Rs485(e) => write!(
                f,
                "cannot switch the serial port to RS485 mode (bus.echo = \"rs485\"): {e}; \
                 use \"echo\" for a 1-wire adapter that echoes, \"none\" for a two-wire one"
            ),
        }
    }
}

impl std::error::Error for PortError {}

impl SerialLine {
    /// Opens `path` at `baud`, 8 data bits, no parity, 1 stop bit, no flow control.
    ///
    /// # Errors
    /// [`PortError`].
    pub fn open(path: &Path, baud: u32) -> Result<Self, PortError> {
        let path_str = path.to_string_lossy();
        let mut config = serialport::new(path_str.as_ref(), baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(Duration::from_millis(1))
            .open_native()
            .map_err(PortError::Configure)?;
        // Discard whatever was waiting from before we opened the line.
        let _ = config.clear(serialport::ClearBuffer::All);
        // serialport holds the device exclusively (TIOCEXCL): lift it for our own second
        // descriptor, then take it again so no other process can open the line.
        config.set_exclusive(false).map_err(PortError::Configure)?;
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(PortError::Open)?;
        config.set_exclusive(true).map_err(PortError::Configure)?;
        Ok(SerialLine {
            _config: config,
            file,
        })
    }
}

/// `struct serial_rs485` of `<linux/serial.h>` (32 bytes).
#[repr(C)]
#[derive(Debug, Default)]
struct SerialRs485 {
    flags: u32,
    delay_rts_before_send: u32,
    delay_rts_after_send: u32,
    padding: [u32; 5],
}

/// `SER_RS485_ENABLED`.
const SER_RS485_ENABLED: u32 = 1 << 0;
/// `SER_RS485_RTS_ON_SEND`: RTS (the driver-enable line) high while sending.
const SER_RS485_RTS_ON_SEND: u32 = 1 << 1;

impl SerialLine {
    /// Switches the kernel's RS485 mode on (`TIOCSRS485`): the UART driver raises RTS, the
    /// transceiver's driver enable, while it sends and drops it after the last stop bit, so
    /// nothing is echoed back and the host needs no timing of its own for the direction.
    ///
    /// # Errors
    /// [`PortError::Rs485`] when the driver has no RS485 support.
    pub fn enable_rs485(&self) -> Result<(), PortError> {
        use std::os::fd::AsRawFd;
        let cfg = SerialRs485 {
            flags: SER_RS485_ENABLED | SER_RS485_RTS_ON_SEND,
            ..SerialRs485::default()
        };
        // SAFETY: TIOCSRS485 reads one `struct serial_rs485` through the pointer, which
        // points at a live, properly laid out (repr(C), 32-byte) value for the whole call;
        // the descriptor is open for the lifetime of `self`. rustix has no wrapper for this
        // request, and a typed `Ioctl` impl would be just as unsafe.
        #[allow(unsafe_code)]
        let rc = unsafe {
            libc::ioctl(
                self.file.as_raw_fd(),
                libc::TIOCSRS485,
                &cfg as *const SerialRs485,
            )
        };
        if rc == 0 {
            Ok(())
        } else {
            Err(PortError::Rs485(io::Error::last_os_error()))
        }
    }
}

impl Port for SerialLine {
    fn write_frame(&mut self, bytes: &[u8]) -> Result<(), rustix::io::Errno> {
        let mut rest = bytes;
        while !rest.is_empty() {
            match rustix::io::write(&self.file, rest) {
                Ok(n) => rest = &rest[n..],
                Err(rustix::io::Errno::INTR) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    fn read_timeout(
        &mut self,
        buf: &mut [u8],
        timeout_us: u64,
    ) -> Result<usize, rustix::io::Errno> {
        let ts = Timespec {
            tv_sec: (timeout_us / 1_000_000) as _,
            tv_nsec: ((timeout_us % 1_000_000) * 1000) as _,
        };
        let mut fds = [PollFd::new(&self.file, PollFlags::IN)];
        match rustix::event::poll(&mut fds, Some(&ts)) {
            Ok(0) => Ok(0),
            Ok(_) => {
                let rev = fds[0].revents();
                if rev.intersects(PollFlags::HUP | PollFlags::ERR | PollFlags::NVAL)
                    && !rev.contains(PollFlags::IN)
                {
                    return Err(rustix::io::Errno::IO);
                }
                rustix::io::read(self.file.as_fd(), buf)
            }
            Err(rustix::io::Errno::INTR) => Ok(0),
            Err(e) => Err(e),
        }
    }
}

/// Counters of the shell itself (beyond the scheduler's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ShellCounters {
    /// Port reads or writes that failed.
    pub io_errors: u64,
    /// Trace frames dropped because the ring was full.
    pub trace_dropped: u64,
    /// Cycles in which a frame started more than one frame slot after its earliest time.
    pub missed_cycles: u64,
    /// Cycles whose telemetry was dropped because the publisher thread fell behind.
    pub telemetry_dropped: u64,
}

/// Cycles of telemetry the [`Outbox`] ring holds (about 0.6 s of cycles).
pub const OUTBOX_CYCLES: usize = 64;

/// What one cycle hands the publisher thread.
#[derive(Debug, Clone, Copy)]
pub struct CycleTelemetry {
    /// Servo feedback as of the cycle's end.
    pub feedback: ServoFeedback,
    /// Bus statistics after the cycle.
    pub stats: BusStats,
    /// A heartbeat to publish, when one is due: the state and the error total.
    pub heartbeat: Option<(ProcessState, u64)>,
    /// `input_time_ns` of the joint targets in use (stamped into every message).
    pub input_time_ns: u64,
}

/// The RT thread's end of the telemetry hand-off: a preallocated wait-free ring and a wake-up
/// of the publisher thread (`Thread::unpark`: an atomic swap and, when the thread sleeps, one
/// futex wake). [`Outbox::post`] neither allocates nor blocks.
#[derive(Debug)]
pub struct Outbox {
    ring: rtrb::Producer<CycleTelemetry>,
    publisher: Option<thread::Thread>,
}

impl Outbox {
    /// A ring of [`OUTBOX_CYCLES`] and its consumer end; `publisher` (set later with
    /// [`Outbox::set_publisher`]) is woken after each post.
    pub fn new() -> (Self, rtrb::Consumer<CycleTelemetry>) {
        let (ring, rx) = rtrb::RingBuffer::new(OUTBOX_CYCLES);
        (
            Outbox {
                ring,
                publisher: None,
            },
            rx,
        )
    }

    /// The thread to wake after each post.
    pub fn set_publisher(&mut self, t: thread::Thread) {
        self.publisher = Some(t);
    }

    /// Hands over one cycle's telemetry; false (and nothing queued) when the ring is full.
    pub fn post(&mut self, t: CycleTelemetry) -> bool {
        let ok = self.ring.push(t).is_ok();
        if let Some(p) = &self.publisher {
            p.unpark();
        }
        ok
    }
}

/// The real-time part of the bus process: the scheduler, the statistics it publishes and the
/// producer end of the trace ring. [`BusLoop::run_cycle`] is the steady-state loop body.
#[derive(Debug)]
pub struct BusLoop {
    sched: Scheduler,
    trace: Option<rtrb::Producer<WireEvent>>,
    trace_t0_us: u64,
    angles: [f64; MAX_SERVOS],
    fresh: u64,
    have_targets: bool,
    targets_seq: u64,
    input_time_ns: u64,
    /// The input whose input-to-wire latency was last reported.
    latency_input_ns: u64,
    rx_buf: [u8; 64],
    counters: ShellCounters,
    stats: BusStats,
    cycle_sum_us: u64,
    cycle_n: u64,
    last_io_error: bool,
}

impl BusLoop {
    /// A loop around `sched`. With `trace`, every wire event goes into the ring, stamped
    /// relative to `trace_t0_us`.
    pub fn new(
        mut sched: Scheduler,
        trace: Option<rtrb::Producer<WireEvent>>,
        trace_t0_us: u64,
    ) -> Self {
        sched.set_wire_tap(trace.is_some());
        BusLoop {
            sched,
            trace,
            trace_t0_us,
            angles: [0.0; MAX_SERVOS],
            fresh: 0,
            have_targets: false,
            targets_seq: 0,
            input_time_ns: 0,
            latency_input_ns: 0,
            rx_buf: [0; 64],
            counters: ShellCounters::default(),
            stats: BusStats::default(),
            cycle_sum_us: 0,
            cycle_n: 0,
            last_io_error: false,
        }
    }

    /// The scheduler.
    pub fn scheduler(&self) -> &Scheduler {
        &self.sched
    }

    /// The shell's own counters.
    pub fn counters(&self) -> &ShellCounters {
        &self.counters
    }

    /// Whether the last cycle had a port error.
    pub fn had_io_error(&self) -> bool {
        self.last_io_error
    }

    fn drain_tap(&mut self) {
        while let Some(mut ev) = self.sched.pop_wire_event() {
            if let Some(p) = self.trace.as_mut() {
                ev.t_us = ev.t_us.saturating_sub(self.trace_t0_us);
                if p.push(ev).is_err() {
                    self.counters.trace_dropped += 1;
                }
            }
        }
    }

    /// Runs one cycle: takes `latest` (a new joint-targets sample, if one arrived since the
    /// last cycle; otherwise the last one is held), drives the scheduler on `port` and
    /// `clock` until the cycle is done, and updates the statistics.
    ///
    /// # Errors
    /// [`ScheduleError`] from the scheduler (a sample with the wrong angle count).
    pub fn run_cycle<P: Port + ?Sized, C: Clock + ?Sized>(
        &mut self,
        port: &mut P,
        clock: &mut C,
        latest: Option<&JointTargets>,
    ) -> Result<CycleReport, ScheduleError> {
        if let Some(t) = latest {
            for (dst, src) in self.angles.iter_mut().zip(t.angles.iter().flatten()) {
                *dst = *src;
            }
            self.fresh = self.fresh.wrapping_add(1);
            self.have_targets = true;
            self.targets_seq = t.stamp.seq;
            self.input_time_ns = t.stamp.input_time_ns;
        }
        let n = self.sched.servo_count();
        let targets = self.have_targets.then_some(TargetsIn {
            seq: self.fresh,
            input_time_ns: self.input_time_ns,
            angles_rad: &self.angles[..n],
        });
        let now = clock.now_us();
        self.sched.begin_cycle(now, targets)?;
        self.last_io_error = false;
        let report = loop {
            let now = clock.now_us();
            match self.sched.poll(now) {
                Action::Transmit(t) => {
                    let r = port.write_frame(t.bytes);
                    let after = clock.now_us();
                    self.sched.on_transmitted(after);
                    if r.is_err() {
                        self.counters.io_errors += 1;
                        self.last_io_error = true;
                    }
                }
                Action::WaitUntil(t) => clock.sleep_until(t),
                Action::WaitRx { deadline } => {
                    let timeout = deadline.saturating_sub(now);
                    match port.read_timeout(&mut self.rx_buf, timeout) {
                        Ok(0) => {}
                        Ok(k) => {
                            let at = clock.now_us();
                            self.sched.on_rx_bytes(&self.rx_buf[..k], at);
                        }
                        Err(_) => {
                            self.counters.io_errors += 1;
                            self.last_io_error = true;
                            // Do not spin on a broken port: wait out the deadline.
                            clock.sleep_until(deadline);
                        }
                    }
                }
                Action::CycleDone(r) => break r,
                // Not reachable after begin_cycle; end the cycle loop rather than spin.
                Action::Idle => break CycleReport::default(),
            }
            self.drain_tap();
        };
        self.drain_tap();
        self.update_stats(&report);
        Ok(report)
    }

    fn update_stats(&mut self, r: &CycleReport) {
        let c = self.sched.counters();
        let slot = crate::rules::frame_us(12, self.sched.config().baud)
            + u64::from(self.sched.config().rules.inter_frame_gap_us);
        if r.lateness_max_us > slot {
            self.counters.missed_cycles += 1;
        }
        let s = &mut self.stats;
        s.cycles = c.cycles;
        s.frames_tx = c.frames_tx;
        s.frames_rx = c.responses;
        s.crc_errors = c.crc_errors;
        s.timeouts = c.timeouts;
        s.retries = c.retries;
        s.clamps = c.clamps + c.invalid_targets;
        s.rule_violations = c.rule_violations;
        s.collisions = c.collisions;
        s.missed_cycles = self.counters.missed_cycles;
        s.targets_seq = self.targets_seq;
        if r.period_us > 0 {
            let p = u32::try_from(r.period_us).unwrap_or(u32::MAX);
            s.cycle_time_last_us = p;
            s.cycle_time_min_us = s.cycle_time_min_us.min(p);
            s.cycle_time_max_us = s.cycle_time_max_us.max(p);
            self.cycle_sum_us += r.period_us;
            self.cycle_n += 1;
            s.cycle_time_mean_us = (self.cycle_sum_us as f64 / self.cycle_n as f64) as f32;
        }
        // Input to wire is measured once per teleop input: at the first target frame of the
        // first cycle whose targets derive from it. Later cycles that hold the same input
        // report nothing (the input's age is not a latency).
        s.input_to_wire_last_us = if r.latency_first_ns > 0
            && self.input_time_ns != 0
            && self.input_time_ns != self.latency_input_ns
        {
            self.latency_input_ns = self.input_time_ns;
            u32::try_from(r.latency_first_ns / 1000).unwrap_or(u32::MAX - 1)
        } else {
            NOT_AVAILABLE_US
        };
        s.state = bus_state(r.safety).code();
    }

    /// The statistics after the last cycle (unstamped).
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// `input_time_ns` of the joint targets in use.
    pub fn input_time_ns(&self) -> u64 {
        self.input_time_ns
    }

    /// The servo feedback as of `now_us` (unstamped).
    pub fn feedback(&self, now_us: u64) -> ServoFeedback {
        let mut f = ServoFeedback::default();
        let age = |at: u64| u32::try_from(now_us.saturating_sub(at)).unwrap_or(u32::MAX - 1);
        for (i, st) in self.sched.servos().enumerate().take(f.position.len()) {
            if let Some(p) = st.position_counts {
                f.position[i] = p;
                f.position_age_us[i] = age(st.position_at_us);
            }
            if let Some(a) = st.current_a {
                f.current[i] = a;
                f.current_age_us[i] = age(st.current_at_us);
            }
            f.error[i] = st.error;
            f.link[i] = if st.consecutive_timeouts > 0 {
                LinkState::Timeout
            } else if st.last_response_us.is_some() {
                LinkState::Online
            } else {
                LinkState::Unknown
            }
            .code();
        }
        f
    }
}

/// The published bus state of a safety state.
pub fn bus_state(s: SafetyState) -> BusState {
    match s {
        SafetyState::NoTargets => BusState::Waiting,
        SafetyState::Holding => BusState::Holding,
        SafetyState::MotorsOff => BusState::MotorsOff,
        _ => BusState::Running,
    }
}

/// What to run: resolved from the command line and the configuration.
#[derive(Debug, Clone)]
pub struct BusOptions {
    /// Serial device (or the simulator's pty link).
    pub port: PathBuf,
    /// Scheduler settings.
    pub schedule: ScheduleConfig,
    /// Servos in bus order.
    pub joints: Vec<rt_config::JointConfig>,
    /// Real-time settings of the bus thread.
    pub rt: rt_config::RtSettings,
    /// iceoryx2 instance.
    pub instance: Instance,
    /// Record the trace here.
    pub trace: Option<PathBuf>,
    /// Stop after this long (`None`: until SIGINT/SIGTERM).
    pub duration: Option<Duration>,
    /// Spin before deadlines, µs.
    pub spin_us: u64,
}

/// Failure of the bus process.
#[derive(Debug)]
#[non_exhaustive]
pub enum BusError {
    /// The configuration could not be loaded.
    Config(rt_config::ConfigError),
    /// Bad instance name.
    Instance(shm_types::InstanceNameError),
    /// The scheduler rejected the servo table.
    Schedule(ScheduleError),
    /// The serial port.
    Port(PortError),
    /// iceoryx2 set-up.
    Ipc(ipc::IpcError),
    /// The trace file.
    Trace(io::Error),
    /// The bus thread could not be started or panicked.
    Thread(String),
}

impl std::fmt::Display for BusError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BusError::Config(e) => write!(f, "{e}"),
            BusError::Instance(e) => write!(f, "bad instance name: {e}"),
            BusError::Schedule(e) => write!(f, "servo table: {e}"),
            BusError::Port(e) => write!(f, "{e}"),
            BusError::Ipc(e) => write!(f, "iceoryx2: {e}"),
            BusError::Trace(e) => write!(f, "trace file: {e}"),
            BusError::Thread(e) => write!(f, "bus thread: {e}"),
        }
    }
}

impl std::error::Error for BusError {}

impl From<ipc::IpcError> for BusError {
    fn from(e: ipc::IpcError) -> Self {
        BusError::Ipc(e)
    }
}

/// What a run did.
#[derive(Debug, Clone, Copy)]
pub struct RunSummary {
    /// Scheduler counters at the end.
    pub counters: crate::schedule::Counters,
    /// Shell counters at the end.
    pub shell: ShellCounters,
    /// Statistics of the last cycle.
    pub stats: BusStats,
}

/// Writes trace frames from the ring to `path` until `stop` is set and the ring is empty.
fn trace_writer(
    path: PathBuf,
    baud: u32,
    mut rx: rtrb::Consumer<WireEvent>,
    stop: Arc<AtomicBool>,
) -> io::Result<u64> {
    let mut w = BufWriter::new(File::create(&path)?);
    trace::write_header(&mut w, baud)?;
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
            if stop.load(Ordering::Acquire) && rx.is_empty() {
                break;
            }
            w.flush()?;
            thread::sleep(Duration::from_millis(5));
        }
    }
    w.flush()?;
    Ok(frames)
}

/// Runs the bus process until `duration` passes or SIGINT/SIGTERM, then stops cleanly.
///
/// # Errors
/// [`BusError`] for a failure to set up (port, iceoryx2, trace file) or a panicked thread.
pub fn run(opts: BusOptions) -> Result<RunSummary, BusError> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .map_err(|e| BusError::Thread(format!("cannot install signal handler: {e}")))?;
    }
    let sched = Scheduler::new(opts.schedule, &opts.joints).map_err(BusError::Schedule)?;
    let t0 = monotonic_us();
    let (producer, writer) = match &opts.trace {
        Some(path) => {
            let (p, c) = rtrb::RingBuffer::new(TRACE_RING_FRAMES);
            // Fail early on an unwritable path.
            File::create(path).map_err(BusError::Trace)?;
            let path = path.clone();
            let baud = opts.schedule.baud;
            let stop_w = Arc::new(AtomicBool::new(false));
            let s2 = Arc::clone(&stop_w);
            let h = thread::Builder::new()
                .name("bus-trace".into())
                .spawn(move || trace_writer(path, baud, c, s2))
                .map_err(|e| BusError::Thread(e.to_string()))?;
            (Some(p), Some((h, stop_w)))
        }
        None => (None, None),
    };
    let (mut outbox, telemetry) = Outbox::new();
    let pub_done = Arc::new(AtomicBool::new(false));
    let pub_opts = opts.clone();
    let pub_done2 = Arc::clone(&pub_done);
    let publisher = thread::Builder::new()
        .name("bus-publish".into())
        .spawn(move || publisher_thread(&pub_opts, telemetry, &pub_done2))
        .map_err(|e| BusError::Thread(e.to_string()))?;
    outbox.set_publisher(publisher.thread().clone());
    let stop_rt = Arc::clone(&stop);
    let rt_opts = opts.clone();
    let rt = thread::Builder::new()
        .name("bus-rt".into())
        .spawn(move || rt_thread(rt_opts, sched, producer, outbox, t0, stop_rt))
        .map_err(|e| BusError::Thread(e.to_string()))?;
    let result = rt
        .join()
        .map_err(|_| BusError::Thread("the bus thread panicked".into()));
    pub_done.store(true, Ordering::Release);
    publisher.thread().unpark();
    let published = publisher
        .join()
        .map_err(|_| BusError::Thread("the publisher thread panicked".into()))?;
    let result = result?;
    published?;
    if let Some((h, s)) = writer {
        s.store(true, Ordering::Release);
        match h.join() {
            Ok(Ok(frames)) => {
                tracing::info!(frames, path = %opts.trace.as_deref().unwrap_or(Path::new("")).display(), "trace written")
            }
            Ok(Err(e)) => return Err(BusError::Trace(e)),
            Err(_) => return Err(BusError::Thread("the trace writer panicked".into())),
        }
    }
    result
}

/// Publishes what the RT thread posts until `done` is set and the ring is empty, then the
/// `Stopping` heartbeat. Runs at normal priority; it owns its own iceoryx2 node.
fn publisher_thread(
    opts: &BusOptions,
    mut rx: rtrb::Consumer<CycleTelemetry>,
    done: &AtomicBool,
) -> Result<(), BusError> {
    use iceoryx2::prelude::SignalHandlingMode;
    let node =
        ipc::create_node::<Ipc>("bus-publish", &opts.instance, SignalHandlingMode::Disabled)?;
    let fb_srv = ipc::open_publish_subscribe::<Ipc, ServoFeedback>(&node, &opts.instance)?;
    let mut fb_tx = StampedPublisher::new(ipc::publisher(&fb_srv)?, None);
    let st_srv = ipc::open_publish_subscribe::<Ipc, BusStats>(&node, &opts.instance)?;
    let mut st_tx = StampedPublisher::new(ipc::publisher(&st_srv)?, None);
    let mut beats = ipc::HeartbeatTx::open(&node, &opts.instance, ProcessKind::Bus)?;
    beats.beat(ProcessState::Starting, 0, 0);
    let mut last_errors = 0;
    loop {
        let mut any = false;
        while let Ok(t) = rx.pop() {
            any = true;
            let _ = fb_tx.publish(t.feedback, t.input_time_ns);
            let _ = st_tx.publish(t.stats, t.input_time_ns);
            if let Some((state, errors)) = t.heartbeat {
                beats.beat(state, errors, t.input_time_ns);
                last_errors = errors;
            }
        }
        if !any {
            if done.load(Ordering::Acquire) && rx.is_empty() {
                break;
            }
            // Woken by every post; the timeout only bounds a missed wake-up.
            thread::park_timeout(Duration::from_millis(100));
        }
    }
    beats.beat(ProcessState::Stopping, last_errors, 0);
    Ok(())
}

fn rt_thread(
    opts: BusOptions,
    sched: Scheduler,
    producer: Option<rtrb::Producer<WireEvent>>,
    mut outbox: Outbox,
    t0: u64,
    stop: Arc<AtomicBool>,
) -> Result<RunSummary, BusError> {
    use iceoryx2::prelude::SignalHandlingMode;
    let node = ipc::create_node::<Ipc>("bus", &opts.instance, SignalHandlingMode::Disabled)?;
    let targets_srv = ipc::open_publish_subscribe::<Ipc, JointTargets>(&node, &opts.instance)?;
    let targets_rx = ipc::subscriber(&targets_srv)?;

    let mut port = SerialLine::open(&opts.port, opts.schedule.baud).map_err(BusError::Port)?;
    if opts.schedule.echo == rt_config::EchoMode::Rs485 {
        port.enable_rs485().map_err(BusError::Port)?;
    }
    tracing::info!(port = %opts.port.display(), baud = opts.schedule.baud, echo = ?opts.schedule.echo,
        response_timeout_us = opts.schedule.response_timeout_us, "serial port open");
    let report = rt_config::rt::apply(&opts.rt);
    tracing::info!(%report, "real-time set-up of the bus thread");

    let mut lp = BusLoop::new(sched, producer, t0);
    let mut clock = MonotonicClock {
        spin_us: opts.spin_us,
    };
    let end = opts.duration.map(|d| clock.now_us() + d.as_micros() as u64);
    let mut next_hb = 0u64;
    let mut receive_errors = 0u64;
    let mut telemetry_dropped = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let latest = match ipc::latest(&targets_rx) {
            Ok(t) => t,
            Err(_) => {
                receive_errors += 1;
                None
            }
        };
        if lp
            .run_cycle(&mut port, &mut clock, latest.as_ref())
            .is_err()
        {
            // A malformed sample: counted, the cycle runs with the last good targets.
            receive_errors += 1;
            lp.run_cycle(&mut port, &mut clock, None)
                .map_err(BusError::Schedule)?;
        }
        let now = clock.now_us();
        let heartbeat = (now >= next_hb).then(|| {
            next_hb = now + HEARTBEAT_PERIOD_US;
            let state = if lp.had_io_error() {
                ProcessState::Degraded
            } else {
                ProcessState::Ready
            };
            let c = lp.scheduler().counters();
            let errors = lp.counters().io_errors
                + receive_errors
                + c.crc_errors
                + c.timeouts
                + c.collisions
                + c.rule_violations;
            (state, errors)
        });
        let posted = outbox.post(CycleTelemetry {
            feedback: lp.feedback(now),
            stats: lp.stats(),
            heartbeat,
            input_time_ns: lp.input_time_ns(),
        });
        if !posted {
            telemetry_dropped += 1;
        }
        if end.is_some_and(|e| now >= e) {
            break;
        }
    }
    let mut shell = *lp.counters();
    shell.telemetry_dropped = telemetry_dropped;
    let summary = RunSummary {
        counters: *lp.scheduler().counters(),
        shell,
        stats: lp.stats(),
    };
    tracing::info!(
        cycles = summary.counters.cycles,
        frames = summary.counters.frames_tx,
        responses = summary.counters.responses,
        timeouts = summary.counters.timeouts,
        crc_errors = summary.counters.crc_errors,
        collisions = summary.counters.collisions,
        rule_violations = summary.counters.rule_violations,
        io_errors = summary.shell.io_errors,
        trace_dropped = summary.shell.trace_dropped,
        telemetry_dropped = summary.shell.telemetry_dropped,
        "bus stopped"
    );
    Ok(summary)
}
