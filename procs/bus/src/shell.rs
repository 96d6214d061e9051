//! The bus process (`hexapod proc bus`): the [`BusLoop`] in a real-time thread that owns the
//! serial port, on CLOCK_MONOTONIC.
//!
//! ```text
//!   bus-rt thread (SCHED_FIFO, pinned, mlockall)          main thread (the Process)
//!   ┌──────────────────────────────────────────────┐      ┌──────────────────────────┐
//!   │ BusLoop::run_cycle on the serial line:        │ SPSC │ pop CycleTelemetry,      │
//!   │   before every target frame:                  │ ring │ publish ServoFeedback,   │
//!   │     ipc::latest(JointTargets)  (no syscall)   │ ───► │ BusStats; heartbeat      │
//!   │   frames out, echoes and responses in         │unpark└──────────────────────────┘
//!   │ every wire event ─────────────────────────────┼────► bus-trace thread: the trace file
//!   └──────────────────────────────────────────────┘ SPSC
//! ```
//!
//! The RT thread reads its input through iceoryx2 itself, which does not allocate, but it
//! does not publish: iceoryx2 0.10 allocates when it loans a sample, so each cycle's feedback
//! and statistics go through a preallocated ring ([`Outbox`]) to the main thread, which owns
//! the publishers and the heartbeat. A full ring drops the cycle's telemetry and counts it.
//! Trace frames go into a second preallocated wait-free ring (`rtrb`) that a normal-priority
//! thread drains into the file; a full ring drops the frame and counts it; it never blocks the
//! bus. `tests/no_alloc.rs` counts allocations across thousands of cycles to hold this.

use std::fs::File;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::thread;

use hexapod_node::clock::{self, MonotonicClock};
use hexapod_node::signals::Stop;
use hexapod_node::{Flow, Health, NodeError, Process, RealTime};
use iceoryx2::prelude::SignalHandlingMode;
use shm_types::ipc::{self, Ipc};
use shm_types::{BusStats, Instance, JointTargets, ProcessKind, ProcessState, ServoFeedback};

use crate::bus_loop::BusLoop;
use crate::cli::BusArgs;
use crate::handoff::{
    trace_writer, CycleTelemetry, Outbox, ShmTargets, TraceStart, TraceTap, TRACE_RING_FRAMES,
};
use crate::port::{RealIo, SerialLine};
use crate::schedule::{ScheduleConfig, Scheduler};
use crate::swap::{self, SwapListener};

/// What the bus runs with: the command line over the configuration.
#[derive(Debug, Clone)]
pub struct BusOptions {
    /// Serial device (or the simulator's pty link).
    pub port: PathBuf,
    /// Scheduler settings.
    pub schedule: ScheduleConfig,
    /// Servos in bus order.
    pub joints: Vec<rt_config::JointConfig>,
    /// Record the trace here.
    pub trace: Option<PathBuf>,
    /// Spin before deadlines, µs.
    pub spin_us: u64,
}

impl BusOptions {
    /// The options of `args` over `cfg`. Without a port anywhere the bus drives the
    /// simulator behind its pty link, with the simulator's round-trip timeouts (see
    /// `servo_sim.host_response_timeout_us`).
    pub fn resolve(cfg: &rt_config::Config, args: &BusArgs) -> Self {
        let simulated = args.port.is_none() && cfg.bus.port.is_none();
        let port = args
            .port
            .clone()
            .or_else(|| cfg.bus.port.clone())
            .unwrap_or_else(|| cfg.servo_sim.link_path.clone());
        let mut schedule = ScheduleConfig::from_config(&cfg.bus, &cfg.safety);
        if simulated {
            schedule.response_timeout_us = cfg.servo_sim.host_response_timeout_us;
            schedule.echo_timeout_us = cfg.servo_sim.host_echo_timeout_us;
        }
        BusOptions {
            port,
            schedule,
            joints: cfg.robot.joints_in_bus_order().collect(),
            trace: args.trace.clone().or_else(|| cfg.bus.trace.clone()),
            spin_us: args.spin_us,
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, Copy)]
pub struct RunSummary {
    /// Scheduler counters at the end.
    pub counters: crate::schedule::Counters,
    /// Loop counters at the end.
    pub loop_counters: crate::bus_loop::LoopCounters,
    /// Trace frames dropped (ring full).
    pub trace_dropped: u64,
    /// Cycles whose telemetry was dropped (ring full).
    pub telemetry_dropped: u64,
    /// Statistics of the last cycle.
    pub stats: BusStats,
}

/// What the real-time thread hands back after it gave the bus to a new process: the
/// connection to it and the line, which must stay open until this process exits
/// ([`SerialLine::keep_until_exit`]).
struct HandedOver {
    stream: UnixStream,
    line: SerialLine,
}

/// The bus process's start-time check as a [`rt_config::ProcessCheck`]: builds the
/// [`Scheduler`] that [`run`] builds at its start (the servo table of `[robot]`, the timing
/// of `[bus]` and `[safety]`) and turns a refusal into an issue (issue 25: `hexapod config
/// check` refuses what the bus would refuse).
pub fn check_config(cfg: &rt_config::Config) -> Vec<rt_config::Issue> {
    let schedule = ScheduleConfig::from_config(&cfg.bus, &cfg.safety);
    let joints: Vec<_> = cfg.robot.joints_in_bus_order().collect();
    match Scheduler::new(schedule, &joints) {
        Ok(_) => Vec::new(),
        Err(e) => {
            let key = match e {
                crate::schedule::ScheduleError::ZeroBaud => "bus.baud",
                _ => "robot.legs",
            };
            vec![rt_config::Issue {
                key: key.to_owned(),
                reason: format!("the bus refuses its servo table: {e}"),
                location: None,
            }]
        }
    }
}

/// Runs the bus process until SIGINT/SIGTERM or `--duration`, then stops cleanly.
///
/// Started by the supervisor for a swap (`HEXAPOD_SWAP_FROM`, [`crate::swap`]), it does not
/// open the port: its real-time thread takes the port and the scheduler's state over from
/// the running bus, and it reports ready from its first cycle on. A running bus listens for
/// such a request; once it has handed over, it stays idle (heartbeats only) until stopped.
///
/// # Errors
/// [`NodeError`] for a failure to set up (servo table, port, iceoryx2, trace file, the
/// hand-over) or a failed thread.
pub fn run(args: &BusArgs) -> Result<(), NodeError> {
    let mut p = Process::start_with(ProcessKind::Bus, &args.node, RealTime::OwnThread)?;
    let opts = BusOptions::resolve(p.config(), args);
    let mut sched = Scheduler::new(opts.schedule, &opts.joints)
        .map_err(|e| NodeError::setup("servo table", e))?;
    // The servos may be powered and holding (a bus restarted after a crash): measure, then
    // ramp from there, never jump (a bus that takes over gets the state instead).
    sched.start_from_measured(crate::schedule::RESUME_DEG_PER_S);
    let swap_from = hexapod_node::supervised::swap_from();
    let line = match swap_from {
        None => {
            let line = SerialLine::open(&opts.port, opts.schedule.baud)
                .map_err(|e| NodeError::setup("serial port", e))?;
            if opts.schedule.echo == rt_config::EchoMode::Rs485 {
                line.enable_rs485()
                    .map_err(|e| NodeError::setup("serial port", e))?;
            }
            tracing::info!(port = %opts.port.display(), baud = opts.schedule.baud, echo = ?opts.schedule.echo,
                response_timeout_us = opts.schedule.response_timeout_us, "serial port open");
            Some(line)
        }
        Some(pid) => {
            tracing::info!(from_pid = pid, port = %opts.port.display(),
                "taking the serial port over from the running bus");
            // Not ready before the first cycle on the handed-over port.
            p.health.state = ProcessState::Starting;
            None
        }
    };
    let listener = match SwapListener::bind(p.instance()) {
        Ok(l) => Some(l),
        Err(e) => {
            tracing::warn!(error = %e, "no hand-over socket: this bus cannot be swapped");
            None
        }
    };
    let mut t0_us = clock::now_us();
    let (took_tx, took_rx) = std::sync::mpsc::channel::<(UnixStream, u64)>();
    let (ring, writer) = match &opts.trace {
        Some(path) if swap_from.is_some() => {
            // The predecessor's writer is still draining: append only once it has flushed.
            let (tx, rx) = rtrb::RingBuffer::new(TRACE_RING_FRAMES);
            let (baud, stop, path) = (opts.schedule.baud, Stop::new(), path.clone());
            let stop_w = stop.clone();
            let h = thread::Builder::new()
                .name("bus-trace".into())
                .spawn(move || {
                    let Ok((stream, t0_ns)) = took_rx.recv() else {
                        return Ok(0);
                    };
                    swap::wait_trace_flushed(stream, TRACE_FLUSH_WAIT);
                    let (file, t0_ns, appended) = open_trace(&path, baud, t0_ns)?;
                    let start = if appended {
                        TraceStart::Handover
                    } else {
                        TraceStart::New
                    };
                    trace_writer(file, baud, t0_ns, start, rx, &stop_w)
                })
                .map_err(|e| NodeError::setup("trace thread", e))?;
            (Some(tx), Some((h, stop)))
        }
        Some(path) => {
            let (tx, rx) = rtrb::RingBuffer::new(TRACE_RING_FRAMES);
            let (file, trace_t0_ns, appended) = open_trace(path, opts.schedule.baud, t0_us * 1000)
                .map_err(|e| NodeError::setup("trace file", e))?;
            t0_us = trace_t0_ns / 1000;
            if appended {
                tracing::info!(path = %path.display(), "appending to the trace of the bus before this one");
            }
            let start = if appended {
                TraceStart::Restart
            } else {
                TraceStart::New
            };
            let (baud, stop) = (opts.schedule.baud, Stop::new());
            let stop_w = stop.clone();
            let h = thread::Builder::new()
                .name("bus-trace".into())
                .spawn(move || trace_writer(file, baud, trace_t0_ns, start, rx, &stop_w))
                .map_err(|e| NodeError::setup("trace thread", e))?;
            (Some(tx), Some((h, stop)))
        }
        None => (None, None),
    };
    let (outbox, mut telemetry) = Outbox::new();
    let outbox = outbox.wake(thread::current());
    let rt = RtThread {
        instance: *p.instance(),
        rt: p.rt_settings(),
        stop: p.stop().clone(),
        end_ns: p.end_ns(),
        line,
        spin_us: opts.spin_us,
        bus: BusLoop::new(sched, ring.is_some()),
        tap: TraceTap::new(ring, t0_us),
        outbox,
        port: opts.port.clone(),
        baud: opts.schedule.baud,
        rs485: opts.schedule.echo == rt_config::EchoMode::Rs485,
        swap_from,
        listener,
        took_tx,
    };
    let rt = thread::Builder::new()
        .name("bus-rt".into())
        .spawn(move || rt.run())
        .map_err(|e| NodeError::setup("bus thread", e))?;

    let mut feedback_tx = p.publisher::<ServoFeedback>(false)?;
    let mut stats_tx = p.publisher::<BusStats>(false)?;
    let mut link_was_down = false;
    let mut gains_warned = false;
    let mut tripped_was = 0u32;
    let port = opts.port.clone();
    let mut publish = |telemetry: &mut rtrb::Consumer<CycleTelemetry>, health: &mut Health| {
        while let Ok(t) = telemetry.pop() {
            if t.gains_refused > 0 && !gains_warned {
                gains_warned = true;
                tracing::warn!(
                    servos = t.gains_refused,
                    "servos with the thesis firmware (protocol 1) refuse the [bus.gains] \
                     extension registers 24-28 (kv, kf, ka, speed and acceleration limits): \
                     they run with K_P, K_I, K_D only"
                );
            }
            // The RT thread does not log: its link transitions are reported here.
            let down = t.stats.state == shm_types::BusState::LinkDown.code();
            if down != link_was_down {
                link_was_down = down;
                if down {
                    tracing::warn!(port = %port.display(), timeouts = t.stats.timeouts,
                        "link down: no servo answers or the port failed; reopening the port");
                } else {
                    tracing::info!(port = %port.display(), reopens = t.reopens, "link up: servos answer");
                }
            }
            // Servos whose last response carries error 2: the protection tripped and latched,
            // the motor is off until the bus enables it again. The bus is degraded meanwhile.
            let tripped = t.feedback.protection_tripped();
            if tripped != tripped_was {
                let new = tripped & !tripped_was;
                if new != 0 {
                    tracing::warn!(servos = %servo_list(new), all = %servo_list(tripped),
                        "servo protection tripped (error 2: over-current or over-temperature): \
                         the motor is off");
                } else if tripped == 0 {
                    tracing::info!("no servo reports a protection trip any more");
                }
                tripped_was = tripped;
            }
            let _ = feedback_tx.publish(t.feedback, t.input_time_ns);
            let _ = stats_tx.publish(t.stats, t.input_time_ns);
            *health = Health {
                state: if t.degraded || tripped != 0 {
                    ProcessState::Degraded
                } else {
                    ProcessState::Ready
                },
                errors: t.errors,
                input_time_ns: t.input_time_ns,
            };
        }
    };
    p.run_until_stopped(|_now, wait, health| {
        // Woken by every post; the timeout keeps the heartbeat going if the cycles stall.
        thread::park_timeout(wait);
        publish(&mut telemetry, health);
        if rt.is_finished() {
            Flow::Stop
        } else {
            Flow::Continue
        }
    })?;
    // A --duration or a signal: the RT thread sees the same stop flag and end time.
    let handed_over_early = rt.is_finished();
    if !handed_over_early {
        p.stop().request();
    }
    let (summary, handed) = rt
        .join()
        .map_err(|_| NodeError::run("bus thread", "panicked"))??;
    publish(&mut telemetry, &mut p.health);
    if let Some((h, stop)) = writer {
        stop.request();
        match h.join() {
            Ok(Ok(frames)) => {
                tracing::info!(frames, path = %opts.trace.as_deref().unwrap_or(Path::new("")).display(), "trace written")
            }
            Ok(Err(e)) => return Err(NodeError::run("trace file", e)),
            Err(_) => return Err(NodeError::run("trace thread", "panicked")),
        }
    }
    let c = summary.counters;
    tracing::info!(
        cycles = c.cycles,
        frames = c.frames_tx,
        responses = c.responses,
        timeouts = c.timeouts,
        crc_errors = c.crc_errors,
        collisions = c.collisions,
        rule_violations = c.rule_violations,
        io_errors = summary.loop_counters.io_errors,
        trace_dropped = summary.trace_dropped,
        telemetry_dropped = summary.telemetry_dropped,
        handed_over = handed.is_some(),
        "bus stopped"
    );
    if let Some(h) = handed {
        // The new bus appends to the trace once this one's is complete on disk.
        if let Err(e) = swap::send_trace_flushed(h.stream) {
            tracing::warn!(error = %e, "could not tell the new bus that the trace is flushed");
        }
        h.line.keep_until_exit();
        tracing::info!("bus handed over; idle until stopped");
        // Heartbeats go on until the supervisor retires this instance.
        p.run_until_stopped(|_now, wait, _health| {
            thread::sleep(wait);
            Flow::Continue
        })?;
    }
    p.finish();
    Ok(())
}

/// How long a bus that took over waits for its predecessor's trace to be flushed before it
/// appends anyway.
const TRACE_FLUSH_WAIT: std::time::Duration = std::time::Duration::from_secs(5);
/// How long the old bus waits for the new one to confirm it took over; without the
/// confirmation the old bus goes on driving the line itself.
const TAKEOVER_ACK_WAIT: std::time::Duration = std::time::Duration::from_millis(500);

/// Opens the trace file: a new one, or, when `path` holds the trace of a bus that ran before
/// this one on this machine since its boot (a header with `clock=monotonic` and a `t0_ns`
/// not after `now_ns`, at the same baud), that file for appending, so a bus restarted by the
/// supervisor keeps what its predecessor recorded. The supervisor removes the trace when a
/// run starts. Returns the file, the trace's `t0_ns` (the old one when appending, so times go
/// on on one clock) and whether it appends.
///
/// # Errors
/// The file's OS error.
fn open_trace(path: &Path, baud: u32, now_ns: u64) -> std::io::Result<(File, u64, bool)> {
    use std::io::BufRead;
    let old_t0 = File::open(path).ok().and_then(|f| {
        let mut first = String::new();
        std::io::BufReader::new(f).read_line(&mut first).ok()?;
        match crate::trace::read_header(&first)? {
            (b, crate::trace::ClockKind::Monotonic, Some(t0)) if b == baud && t0 <= now_ns => {
                Some(t0)
            }
            _ => None,
        }
    });
    match old_t0 {
        Some(t0) => {
            let f = std::fs::OpenOptions::new()
                .read(true)
                .append(true)
                .open(path)?;
            cut_unfinished_line(&f)?;
            Ok((f, t0, true))
        }
        None => Ok((File::create(path)?, now_ns, false)),
    }
}

/// Cuts the file after its last newline: a line a killed writer left half written.
fn cut_unfinished_line(f: &File) -> std::io::Result<()> {
    use std::io::{Read, Seek, SeekFrom};
    let len = f.metadata()?.len();
    let tail = len.min(4096);
    let mut buf = vec![0u8; tail as usize];
    let mut r = f;
    r.seek(SeekFrom::Start(len - tail))?;
    r.read_exact(&mut buf)?;
    if let Some(nl) = buf.iter().rposition(|&b| b == b'\n') {
        let keep = len - tail + nl as u64 + 1;
        if keep < len {
            f.set_len(keep)?;
        }
    }
    Ok(())
}

/// Everything the RT thread owns.
struct RtThread {
    instance: Instance,
    rt: rt_config::RtSettings,
    stop: Stop,
    end_ns: Option<u64>,
    /// The open port; none for a bus that takes it over (`swap_from`).
    line: Option<SerialLine>,
    spin_us: u64,
    bus: BusLoop,
    tap: TraceTap,
    outbox: Outbox,
    /// The port to reopen when the link goes down or the path names another device.
    port: PathBuf,
    baud: u32,
    rs485: bool,
    /// Take the port over from the bus with this PID.
    swap_from: Option<u32>,
    /// Requests of a new bus to take over from this one.
    listener: Option<SwapListener>,
    /// The hand-over connection and the trace's t0 (ns), to the trace writer.
    took_tx: std::sync::mpsc::Sender<(UnixStream, u64)>,
}

/// While the link is up, every this many cycles the port path is checked for another device
/// behind it (about twice a second).
const REPLACED_CHECK_CYCLES: u32 = 50;
/// Reopen attempts while the link is down are at least this far apart, µs.
const REOPEN_INTERVAL_US: u64 = 200_000;

impl RtThread {
    /// Reopens the port (a failure is counted as an I/O error; the next attempt comes
    /// [`REOPEN_INTERVAL_US`] later).
    fn reopen(&mut self, io: &mut RealIo) {
        let opened = io.line.reopen(&self.port, self.baud).and_then(|()| {
            if self.rs485 {
                io.line.enable_rs485()
            } else {
                Ok(())
            }
        });
        match opened {
            Ok(()) => self.bus.on_reopened(),
            Err(_) => self.bus.count_io_error(),
        }
    }

    /// Takes the port and the state over from the bus with `pid` (blocks until it hands
    /// over at the end of its cycle), then confirms.
    fn take_over(&mut self, pid: u32) -> Result<SerialLine, NodeError> {
        let setup = |e: swap::SwapError| NodeError::setup("bus hand-over", e);
        let s = swap::connect(&self.instance, pid).map_err(setup)?;
        s.set_read_timeout(Some(std::time::Duration::from_secs(5)))
            .map_err(|e| setup(e.into()))?;
        let (msg, fds) = swap::receive_state(&s).map_err(setup)?;
        let mut fds = fds.into_iter();
        let (Some(config), Some(file)) = (fds.next(), fds.next()) else {
            return Err(setup(swap::SwapError::Message(
                "descriptors missing".into(),
            )));
        };
        let line = SerialLine::from_descriptors(config, file)
            .map_err(|e| NodeError::setup("handed-over serial port", e))?;
        self.bus
            .resume_from(&msg.state)
            .map_err(|e| NodeError::setup("handed-over bus state", e))?;
        if let Some(t0) = msg.trace_t0_ns {
            self.tap.set_t0_us(t0 / 1000);
        }
        swap::confirm(&s).map_err(|e| setup(e.into()))?;
        if self.tap.is_on() {
            let _ = self.took_tx.send((s, self.tap.t0_us() * 1000));
        }
        Ok(line)
    }

    /// Hands the port and the state to the bus that asked on `s` (between cycles). Returns
    /// whether it confirmed; without a confirmation this bus goes on.
    fn hand_over(&mut self, s: &UnixStream, io: &RealIo) -> bool {
        let Ok(state) = self.bus.swap_state() else {
            return false;
        };
        let msg = swap::SwapMessage {
            version: swap::VERSION,
            trace_t0_ns: self.tap.is_on().then(|| self.tap.t0_us() * 1000),
            state,
        };
        swap::send_state(s, &msg, &io.line.descriptors()).is_ok()
            && swap::wait_confirmed(s, TAKEOVER_ACK_WAIT)
    }

    fn run(mut self) -> Result<(RunSummary, Option<HandedOver>), NodeError> {
        // iceoryx2 ports are not Send: this thread opens its own node for its input.
        let node = ipc::create_node::<Ipc>("bus-rt", &self.instance, SignalHandlingMode::Disabled)?;
        let service = ipc::open_publish_subscribe::<Ipc, JointTargets>(&node, &self.instance)?;
        let mut targets = ShmTargets::new(ipc::subscriber(&service)?);
        let report = rt_config::rt::apply(&self.rt);
        tracing::info!(%report, "real-time set-up of the bus thread");
        // Everything is set up: only now take the line over, so it is idle for the
        // hand-over alone.
        let line = match (self.line.take(), self.swap_from) {
            (Some(line), _) => line,
            (None, Some(pid)) => self.take_over(pid)?,
            (None, None) => return Err(NodeError::setup("serial port", "not open")),
        };
        let mut io = RealIo {
            line,
            clock: MonotonicClock {
                spin_us: self.spin_us,
            },
        };
        let mut telemetry_dropped = 0u64;
        let end_us = self.end_ns.map(|e| e / 1000);
        let mut since_check = 0u32;
        let mut next_reopen_us = 0u64;
        let mut handed = None;
        while !self.stop.requested() {
            let tap = &mut self.tap;
            self.bus
                .run_cycle(&mut io, &mut targets, |ev| tap.push(ev))
                .map_err(|e| NodeError::run("bus scheduler", e))?;
            let now = clock::now_us();
            since_check += 1;
            let check = self.bus.link_down() || since_check >= REPLACED_CHECK_CYCLES;
            if check && now >= next_reopen_us {
                since_check = 0;
                if self.bus.link_down() || io.line.is_replaced(&self.port) {
                    next_reopen_us = now + REOPEN_INTERVAL_US;
                    self.reopen(&mut io);
                }
            }
            // A cycle boundary: hand over if a new bus asked (one atomic load otherwise).
            let asked = self
                .listener
                .as_ref()
                .filter(|l| l.requested())
                .and_then(|l| l.take());
            if let Some(s) = asked {
                if self.hand_over(&s, &io) {
                    handed = Some(s);
                    break;
                }
            }
            let c = self.bus.scheduler().counters();
            let mut stats = self.bus.stats();
            stats.inputs_superseded = targets.superseded;
            let errors = self.bus.counters().io_errors
                + targets.receive_errors
                + c.crc_errors
                + c.timeouts
                + c.collisions
                + c.rule_violations;
            let posted = self.outbox.post(CycleTelemetry {
                feedback: self.bus.feedback(now),
                stats,
                errors,
                degraded: self.bus.had_io_error() || self.bus.link_down(),
                reopens: self.bus.counters().reopens,
                input_time_ns: self.bus.input_time_ns(),
                gains_refused: self.bus.scheduler().gains_refused(),
            });
            if !posted {
                telemetry_dropped += 1;
            }
            if end_us.is_some_and(|e| now >= e) {
                break;
            }
        }
        let summary = RunSummary {
            counters: *self.bus.scheduler().counters(),
            loop_counters: *self.bus.counters(),
            trace_dropped: self.tap.dropped,
            telemetry_dropped,
            stats: self.bus.stats(),
        };
        // Wake the main thread: it sees this thread finished.
        self.outbox.wake_consumer();
        let handed = handed.map(|stream| HandedOver {
            stream,
            line: io.line,
        });
        Ok((summary, handed))
    }
}

/// `leg 1 joint 3, leg 2 joint 1`: the servos of a [`ServoFeedback::protection_tripped`] mask (legs and
/// joints counted from 1, as `hexapod status` prints them).
fn servo_list(mask: u32) -> String {
    let per_leg = shm_types::JOINTS_PER_LEG;
    (0..32)
        .filter(|i| mask & (1 << i) != 0)
        .map(|i| format!("leg {} joint {}", i / per_leg + 1, i % per_leg + 1))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod protection_tests {
    use super::*;
    use shm_types::ServoErrorCode;

    #[test]
    fn tripped_servos_are_named_by_leg_and_joint() {
        let mut f = ServoFeedback::default();
        assert_eq!(f.protection_tripped(), 0);
        f.error[2] = ServoErrorCode::Protection.code();
        f.error[7] = ServoErrorCode::Protection.code();
        f.error[8] = ServoErrorCode::Crc.code();
        let m = f.protection_tripped();
        assert_eq!(m, 1 << 2 | 1 << 7);
        assert_eq!(servo_list(m), "leg 1 joint 3, leg 2 joint 3");
    }
}
