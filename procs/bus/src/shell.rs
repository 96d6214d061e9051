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
    trace_writer, CycleTelemetry, Outbox, ShmTargets, TraceTap, TRACE_RING_FRAMES,
};
use crate::port::{RealIo, SerialLine};
use crate::schedule::{ScheduleConfig, Scheduler};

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

/// Runs the bus process until SIGINT/SIGTERM or `--duration`, then stops cleanly.
///
/// # Errors
/// [`NodeError`] for a failure to set up (servo table, port, iceoryx2, trace file) or a
/// failed thread.
pub fn run(args: &BusArgs) -> Result<(), NodeError> {
    let mut p = Process::start_with(ProcessKind::Bus, &args.node, RealTime::OwnThread)?;
    let opts = BusOptions::resolve(p.config(), args);
    let sched = Scheduler::new(opts.schedule, &opts.joints)
        .map_err(|e| NodeError::setup("servo table", e))?;
    let line = SerialLine::open(&opts.port, opts.schedule.baud)
        .map_err(|e| NodeError::setup("serial port", e))?;
    if opts.schedule.echo == rt_config::EchoMode::Rs485 {
        line.enable_rs485()
            .map_err(|e| NodeError::setup("serial port", e))?;
    }
    tracing::info!(port = %opts.port.display(), baud = opts.schedule.baud, echo = ?opts.schedule.echo,
        response_timeout_us = opts.schedule.response_timeout_us, "serial port open");
    let mut t0_us = clock::now_us();
    let (ring, writer) = match &opts.trace {
        Some(path) => {
            let (tx, rx) = rtrb::RingBuffer::new(TRACE_RING_FRAMES);
            let (file, trace_t0_ns, appended) = open_trace(path, opts.schedule.baud, t0_us * 1000)
                .map_err(|e| NodeError::setup("trace file", e))?;
            t0_us = trace_t0_ns / 1000;
            if appended {
                tracing::info!(path = %path.display(), "appending to the trace of the bus before this one");
            }
            let (baud, stop) = (opts.schedule.baud, Stop::new());
            let stop_w = stop.clone();
            let h = thread::Builder::new()
                .name("bus-trace".into())
                .spawn(move || trace_writer(file, baud, trace_t0_ns, appended, rx, &stop_w))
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
        io: RealIo {
            line,
            clock: MonotonicClock {
                spin_us: opts.spin_us,
            },
        },
        bus: BusLoop::new(sched, ring.is_some()),
        tap: TraceTap::new(ring, t0_us),
        outbox,
        port: opts.port.clone(),
        baud: opts.schedule.baud,
        rs485: opts.schedule.echo == rt_config::EchoMode::Rs485,
    };
    let rt = thread::Builder::new()
        .name("bus-rt".into())
        .spawn(move || rt.run())
        .map_err(|e| NodeError::setup("bus thread", e))?;

    let mut feedback_tx = p.publisher::<ServoFeedback>(false)?;
    let mut stats_tx = p.publisher::<BusStats>(false)?;
    let mut link_was_down = false;
    let mut gains_warned = false;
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
            let _ = feedback_tx.publish(t.feedback, t.input_time_ns);
            let _ = stats_tx.publish(t.stats, t.input_time_ns);
            *health = Health {
                state: if t.degraded {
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
    p.stop().request();
    let summary = rt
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
        "bus stopped"
    );
    p.finish();
    Ok(())
}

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
    io: RealIo,
    bus: BusLoop,
    tap: TraceTap,
    outbox: Outbox,
    /// The port to reopen when the link goes down or the path names another device.
    port: PathBuf,
    baud: u32,
    rs485: bool,
}

/// While the link is up, every this many cycles the port path is checked for another device
/// behind it (about twice a second).
const REPLACED_CHECK_CYCLES: u32 = 50;
/// Reopen attempts while the link is down are at least this far apart, µs.
const REOPEN_INTERVAL_US: u64 = 200_000;

impl RtThread {
    /// Reopens the port (a failure is counted as an I/O error; the next attempt comes
    /// [`REOPEN_INTERVAL_US`] later).
    fn reopen(&mut self) {
        let opened = self.io.line.reopen(&self.port, self.baud).and_then(|()| {
            if self.rs485 {
                self.io.line.enable_rs485()
            } else {
                Ok(())
            }
        });
        match opened {
            Ok(()) => self.bus.on_reopened(),
            Err(_) => self.bus.count_io_error(),
        }
    }

    fn run(mut self) -> Result<RunSummary, NodeError> {
        // iceoryx2 ports are not Send: this thread opens its own node for its input.
        let node = ipc::create_node::<Ipc>("bus-rt", &self.instance, SignalHandlingMode::Disabled)?;
        let service = ipc::open_publish_subscribe::<Ipc, JointTargets>(&node, &self.instance)?;
        let mut targets = ShmTargets::new(ipc::subscriber(&service)?);
        let report = rt_config::rt::apply(&self.rt);
        tracing::info!(%report, "real-time set-up of the bus thread");
        let mut telemetry_dropped = 0u64;
        let end_us = self.end_ns.map(|e| e / 1000);
        let mut since_check = 0u32;
        let mut next_reopen_us = 0u64;
        while !self.stop.requested() {
            let tap = &mut self.tap;
            self.bus
                .run_cycle(&mut self.io, &mut targets, |ev| tap.push(ev))
                .map_err(|e| NodeError::run("bus scheduler", e))?;
            let now = clock::now_us();
            since_check += 1;
            let check = self.bus.link_down() || since_check >= REPLACED_CHECK_CYCLES;
            if check && now >= next_reopen_us {
                since_check = 0;
                if self.bus.link_down() || self.io.line.is_replaced(&self.port) {
                    next_reopen_us = now + REOPEN_INTERVAL_US;
                    self.reopen();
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
        Ok(RunSummary {
            counters: *self.bus.scheduler().counters(),
            loop_counters: *self.bus.counters(),
            trace_dropped: self.tap.dropped,
            telemetry_dropped,
            stats: self.bus.stats(),
        })
    }
}
