//! The teleop process (`hexapod proc teleop`): the [`Server`] wired to iceoryx2.
//!
//! Publishes a `TeleopCommand` for every accepted line, stamped with the line's receive time
//! (the input time every downstream message carries); reads `FootTargets` and `BusStats` for
//! the status lines; publishes a `Heartbeat` every 100 ms. With `--demo PATH` it commands the
//! demo path whenever no client drives (none connected, or the client's last command is
//! older than the watchdog limit).
//!
//! On SIGTERM/SIGINT it first stops listening (a new instance bound to the same port with
//! `SO_REUSEPORT` takes the new connections), then tells its client and closes: the
//! make-before-break half of a hot swap that happens inside teleop.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_types::ipc::{self, Ipc, StampedPublisher};
use shm_types::{
    BusStats, FootTargets, Gait, Instance, ProcessKind, ProcessState, TeleopCommand,
    NOT_AVAILABLE_US,
};

use crate::demo::DemoPath;
use crate::protocol::{Applied, CommandLine, Latency, StatusLine};
use crate::server::{bind_reuseport, CommandSink, Server, ServerSettings, StatusSource};

/// Arguments of `hexapod proc teleop`.
#[derive(Debug, Clone, clap::Args)]
pub struct TeleopArgs {
    /// Configuration file (default: the search order of rt-config).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// iceoryx2 instance (service prefix); default $HEXAPOD_INSTANCE or "main".
    #[arg(long)]
    pub instance: Option<Instance>,
    /// Listen on this port instead of the configured one (0 picks a free port).
    #[arg(long)]
    pub port: Option<u16>,
    /// Command this demo path while no client drives.
    #[arg(long)]
    pub demo: Option<DemoPath>,
    /// Stop after this many seconds.
    #[arg(long)]
    pub duration: Option<f64>,
}

/// Failure to start the teleop process.
#[derive(Debug)]
#[non_exhaustive]
pub enum TeleopError {
    /// The configuration did not load.
    Config(rt_config::ConfigError),
    /// The instance name is invalid.
    Instance(shm_types::InstanceNameError),
    /// iceoryx2 set-up failed.
    Ipc(ipc::IpcError),
    /// The socket could not be bound.
    Bind(std::net::SocketAddr, std::io::Error),
    /// The server loop failed.
    Io(std::io::Error),
    /// Listening on a non-loopback address without a token is refused.
    TokenRequired(std::net::SocketAddr),
}

impl core::fmt::Display for TeleopError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TeleopError::Config(e) => write!(f, "{e}"),
            TeleopError::Instance(e) => write!(f, "invalid instance name: {e}"),
            TeleopError::Ipc(e) => write!(f, "iceoryx2: {e}"),
            TeleopError::Bind(a, e) => write!(f, "cannot listen on {a}: {e}"),
            TeleopError::Io(e) => write!(f, "teleop server: {e}"),
            TeleopError::TokenRequired(a) => write!(
                f,
                "refusing to listen on non-loopback {a} without teleop.token configured"
            ),
        }
    }
}

impl std::error::Error for TeleopError {}

impl From<ipc::IpcError> for TeleopError {
    fn from(e: ipc::IpcError) -> Self {
        TeleopError::Ipc(e)
    }
}

/// Publishes accepted commands as `TeleopCommand`s.
struct Publish {
    publisher: StampedPublisher<Ipc, TeleopCommand>,
    gait: Gait,
    last: Option<CommandLine>,
    last_ns: u64,
    send_errors: u64,
}

impl Publish {
    fn send(&mut self, c: &CommandLine, input_ns: u64) {
        if let Some(g) = c.gait {
            self.gait = g;
        }
        let msg = c.to_message(self.gait);
        if self.publisher.publish(msg, input_ns).is_err() {
            self.send_errors += 1;
        }
    }
}

impl CommandSink for Publish {
    fn publish(&mut self, command: &CommandLine, receive_ns: u64) {
        self.send(command, receive_ns);
        self.last = Some(*command);
        self.last_ns = receive_ns;
    }
}

/// Status from what gait and bus publish.
struct Status {
    feet: Subscriber<Ipc, FootTargets, ()>,
    bus: Subscriber<Ipc, BusStats, ()>,
    last_feet: Option<FootTargets>,
    last_bus: Option<BusStats>,
    latencies: VecDeque<u32>,
    sorted: Vec<u32>,
    last_command: Option<(CommandLine, u64)>,
    watchdog_ns: u64,
}

/// Latency samples kept for the percentiles (about 5 s of bus cycles).
const LATENCY_WINDOW: usize = 512;

impl Status {
    fn drain(&mut self) {
        if let Ok(Some(f)) = ipc::latest(&self.feet) {
            self.last_feet = Some(f);
        }
        // Every BusStats sample carries one latency: read them all, not only the latest.
        for _ in 0..ipc::LATEST_MAX_DRAIN {
            match self.bus.receive() {
                Ok(Some(s)) => {
                    let s = *s.payload();
                    if s.input_to_wire_last_us != NOT_AVAILABLE_US {
                        if self.latencies.len() == LATENCY_WINDOW {
                            self.latencies.pop_front();
                        }
                        self.latencies.push_back(s.input_to_wire_last_us);
                    }
                    self.last_bus = Some(s);
                }
                _ => break,
            }
        }
    }
}

impl StatusSource for Status {
    fn status(&mut self, now_ns: u64) -> StatusLine {
        self.drain();
        let mut line = StatusLine::default();
        if let Some((c, _)) = self.last_command {
            line.applied.height = c.height;
            line.applied.yaw = c.yaw;
            line.applied.pitch = c.pitch;
            line.applied.roll = c.roll;
        }
        if let Some(f) = &self.last_feet {
            line.applied = Applied {
                vx: f.velocity.vx,
                vy: f.velocity.vy,
                yaw_rate: f.velocity.yaw_rate,
                ..line.applied
            };
            line.gait = f
                .gait()
                .map(|g| g.name().to_string())
                .unwrap_or_else(|e| e.to_string());
        } else {
            line.faults.push("no foot targets from gait".into());
        }
        match &self.last_bus {
            Some(b) => {
                line.bus_cycle_us = b.cycle_time_last_us;
                if let Ok(state) = b.state() {
                    if state != shm_types::BusState::Running {
                        line.faults.push(format!("bus {state}"));
                    }
                }
                if b.timeouts > 0 {
                    line.faults
                        .push(format!("{} servo read timeouts", b.timeouts));
                }
                if b.rule_violations > 0 {
                    line.faults
                        .push(format!("{} bus rule violations", b.rule_violations));
                }
            }
            None => line.faults.push("no statistics from the bus".into()),
        }
        if !self.latencies.is_empty() {
            self.sorted.clear();
            self.sorted.extend(self.latencies.iter().copied());
            self.sorted.sort_unstable();
            let pick = |q: f64| {
                let i = ((self.sorted.len() - 1) as f64 * q).round() as usize;
                self.sorted[i.min(self.sorted.len() - 1)]
            };
            line.latency_us = Some(Latency {
                p50: pick(0.50),
                p99: pick(0.99),
            });
        }
        line.watchdog = self
            .last_command
            .is_none_or(|(_, t)| now_ns.saturating_sub(t) > self.watchdog_ns);
        line
    }
}

/// Runs the teleop process until SIGTERM/SIGINT or `--duration`.
///
/// # Errors
/// A [`TeleopError`] when set-up fails; once serving, client errors are counted, not fatal.
pub fn run(args: TeleopArgs) -> Result<(), TeleopError> {
    let (cfg, _source) =
        rt_config::Config::resolve(args.config.as_deref()).map_err(TeleopError::Config)?;
    let instance = match args.instance {
        Some(i) => i,
        None => ipc::instance_from_env().map_err(TeleopError::Instance)?,
    };
    let mut settings = ServerSettings::from_config(&cfg);
    let mut addr = cfg.teleop.socket_addr();
    if let Some(p) = args.port {
        addr.set_port(p);
    }
    if !addr.ip().is_loopback() && settings.token.is_none() {
        return Err(TeleopError::TokenRequired(addr));
    }
    if addr.ip().is_loopback() {
        // A token on loopback is still honoured when configured.
        settings.token = cfg.teleop.token.clone();
    }
    rt_config::rt::apply(&cfg.rt_for("teleop"));

    let node = ipc::create_node::<Ipc>(
        "teleop",
        &instance,
        SignalHandlingMode::HandleTerminationRequests,
    )?;
    let commands = ipc::open_publish_subscribe::<Ipc, TeleopCommand>(&node, &instance)?;
    let feet = ipc::open_publish_subscribe::<Ipc, FootTargets>(&node, &instance)?;
    let bus = ipc::open_publish_subscribe::<Ipc, BusStats>(&node, &instance)?;
    let mut beats = ipc::HeartbeatTx::open(&node, &instance, ProcessKind::Teleop)?;
    let default_gait = Gait::from_name(cfg.gait.default_gait.as_str()).unwrap_or(Gait::Tripod);
    let mut sink = Publish {
        publisher: StampedPublisher::new(ipc::publisher(&commands)?, None),
        gait: default_gait,
        last: None,
        last_ns: 0,
        send_errors: 0,
    };
    let watchdog_ns = u64::from(cfg.safety.teleop_watchdog_ms) * 1_000_000;
    let mut status = Status {
        feet: ipc::subscriber(&feet)?,
        bus: ipc::subscriber(&bus)?,
        last_feet: None,
        last_bus: None,
        latencies: VecDeque::with_capacity(LATENCY_WINDOW),
        sorted: Vec::with_capacity(LATENCY_WINDOW),
        last_command: None,
        watchdog_ns,
    };

    let listener = bind_reuseport(addr).map_err(|e| TeleopError::Bind(addr, e))?;
    let mut server = Server::new(listener, settings).map_err(TeleopError::Io)?;
    let bound = server.local_addr().map_err(TeleopError::Io)?;
    tracing::info!(addr = %bound, instance = %instance, demo = ?args.demo, "teleop listening");

    // The first wait installs iceoryx2's SIGTERM/SIGINT handlers.
    let _ = node.wait(Duration::ZERO);
    let start_ns = ipc::monotonic_ns();
    let end_ns = args
        .duration
        .filter(|d| d.is_finite() && *d >= 0.0)
        .map(|d| start_ns.saturating_add((d * 1e9) as u64));
    let now = ipc::monotonic_ns;
    let mut next_demo = start_ns;
    const DEMO_PERIOD_NS: u64 = 20_000_000;
    let (max_speed, max_yaw_rate) = (cfg.gait.max_speed_mps, cfg.gait.max_yaw_rate_radps);
    let height = cfg.robot.standing_height_m;

    loop {
        let t = now();
        if end_ns.is_some_and(|e| t >= e) {
            break;
        }
        let next = beats.next_due_ns().min(if args.demo.is_some() {
            next_demo
        } else {
            u64::MAX
        });
        let wait = Duration::from_nanos(next.saturating_sub(t).min(50_000_000));
        server
            .poll(wait, &now, &mut sink, &mut status)
            .map_err(TeleopError::Io)?;
        if node.wait(Duration::ZERO).is_err() {
            break;
        }
        let t = now();
        if let Some(c) = sink.last {
            status.last_command = Some((c, sink.last_ns));
        }
        if let Some(path) = args.demo {
            let driven = sink.last.is_some() && t.saturating_sub(sink.last_ns) <= watchdog_ns;
            if t >= next_demo {
                next_demo = t + DEMO_PERIOD_NS;
                if !driven {
                    let m = path.motion(t as f64 * 1e-9, max_speed, max_yaw_rate);
                    let c = CommandLine {
                        seq: 0,
                        vx: m.vx,
                        vy: m.vy,
                        yaw_rate: m.yaw_rate,
                        height,
                        yaw: 0.0,
                        pitch: 0.0,
                        roll: 0.0,
                        gait: None,
                    };
                    sink.send(&c, t);
                }
            }
        }
        let counters = server.counters();
        let errors = counters.lines.rejected() + counters.io_errors + sink.send_errors;
        beats.tick(t, ProcessState::Ready, errors, sink.last_ns);
    }

    // Swap-out order: stop listening first so new connections reach the new instance.
    server.stop_listening();
    server.disconnect("bye", "teleop is stopping; reconnect");
    let counters = server.counters();
    let errors = counters.lines.rejected() + counters.io_errors + sink.send_errors;
    beats.beat(ProcessState::Stopping, errors, sink.last_ns);
    let c = server.counters();
    tracing::info!(
        accepted = c.lines.accepted,
        rejected = c.lines.rejected(),
        sessions = c.sessions,
        refused = c.refused,
        timeouts = c.timeouts,
        "teleop stopped"
    );
    Ok(())
}
