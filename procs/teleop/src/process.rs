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

use hexapod_node::{Flow, Health, NodeArgs, NodeError, Process};
use shm_types::ipc::{Ipc, StampedPublisher};
use shm_types::{BusStats, FootTargets, ProcessKind, ProcessState, TeleopCommand};

use crate::demo::DemoPath;
use crate::node::TeleopNode;
use crate::port_claim::PortClaim;
use crate::protocol::CommandLine;
use crate::server::{bind_reuseport, CommandSink, Server, ServerSettings};
use crate::status::{hold_while_servos_offline, Status, LATENCY_WINDOW};

/// Arguments of `hexapod proc teleop`.
#[derive(Debug, Clone, clap::Args)]
pub struct TeleopArgs {
    /// Listen on this port instead of the configured one (0 picks a free port).
    #[arg(long)]
    pub port: Option<u16>,
    /// Command this demo path while no client drives.
    #[arg(long)]
    pub demo: Option<DemoPath>,
    /// The arguments every process takes.
    #[command(flatten)]
    pub node: NodeArgs,
}

/// Listening on a non-loopback address without a token is refused.
#[derive(Debug)]
struct TokenRequired(std::net::SocketAddr);

impl core::fmt::Display for TokenRequired {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "refusing to listen on non-loopback {} without teleop.token configured",
            self.0
        )
    }
}

impl std::error::Error for TokenRequired {}

/// Publishes what the node core makes of accepted lines and the demo path.
struct Publish {
    publisher: StampedPublisher<Ipc, TeleopCommand>,
    node: TeleopNode,
    last_ns: u64,
    send_errors: u64,
    /// Servos the bus reports offline (see [`hold_while_servos_offline`]).
    servos_offline: u8,
}

impl Publish {
    fn send(&mut self, mut msg: TeleopCommand, input_ns: u64) {
        hold_while_servos_offline(&mut msg, self.servos_offline);
        self.last_ns = input_ns;
        if self.publisher.publish(msg, input_ns).is_err() {
            self.send_errors += 1;
        }
    }
}

impl CommandSink for Publish {
    fn publish(&mut self, command: &CommandLine, receive_ns: u64) {
        let msg = self.node.on_line(receive_ns, command);
        self.send(msg, receive_ns);
    }
}

/// While a hot-swap predecessor still holds the port claim, it is retried this often, ns.
const CLAIM_RETRY_NS: u64 = 20_000_000;

/// Runs the teleop process until SIGTERM/SIGINT or `--duration`.
///
/// # Errors
/// A [`NodeError`] when set-up fails; once serving, client errors are counted, not fatal.
pub fn run(args: TeleopArgs) -> Result<(), NodeError> {
    let mut p = Process::start(ProcessKind::Teleop, &args.node)?;
    let cfg = p.config().clone();
    let mut settings = ServerSettings::from_config(&cfg);
    let mut addr = cfg.teleop.socket_addr();
    if let Some(port) = args.port {
        addr.set_port(port);
    }
    if !addr.ip().is_loopback() && settings.token.is_none() {
        return Err(NodeError::setup("teleop", TokenRequired(addr)));
    }
    if addr.ip().is_loopback() {
        // A token on loopback is still honoured when configured.
        settings.token = cfg.teleop.token.clone();
    }
    let mut sink = Publish {
        publisher: p.publisher::<TeleopCommand>(true)?,
        node: TeleopNode::new(&cfg, args.demo),
        last_ns: 0,
        send_errors: 0,
        servos_offline: 0,
    };
    let mut status = Status {
        feet: p.subscriber::<FootTargets>()?,
        bus: p.subscriber::<BusStats>()?,
        last_feet: None,
        last_bus: None,
        latencies: VecDeque::with_capacity(LATENCY_WINDOW),
        sorted: Vec::with_capacity(LATENCY_WINDOW),
        last_command: None,
        watchdog_ns: u64::from(cfg.safety.teleop_watchdog_ms) * 1_000_000,
    };
    // The port belongs to this instance (another one is refused; a hot-swap successor of this
    // one shares it and takes the claim over when the predecessor has gone).
    let mut claim = if addr.port() == 0 {
        None
    } else {
        Some(
            PortClaim::claim(addr.port(), p.instance().as_str())
                .map_err(|e| NodeError::setup("teleop port", e))?,
        )
    };
    let listener = bind_reuseport(addr).map_err(|e| NodeError::setup("teleop socket", e))?;
    let mut server =
        Server::new(listener, settings).map_err(|e| NodeError::setup("teleop socket", e))?;
    let bound = server
        .local_addr()
        .map_err(|e| NodeError::setup("teleop socket", e))?;
    tracing::info!(addr = %bound, demo = ?args.demo, "teleop listening");

    let now = hexapod_node::clock::now_ns;
    let mut next_claim_ns = 0u64;
    p.run_until_stopped(|t, wait, health| {
        let offline = status.servos_offline();
        if offline != sink.servos_offline {
            if offline > 0 {
                tracing::warn!(servos = offline, "servos offline: walking stopped, holding");
            } else {
                tracing::info!("every servo back: walking allowed again");
            }
            sink.servos_offline = offline;
        }
        let next = sink.node.next_tick_ns();
        let wait = wait.min(std::time::Duration::from_nanos(next.saturating_sub(t)));
        if let Err(e) = server.poll(wait, &now, &mut sink, &mut status) {
            return Flow::Fail(NodeError::run("teleop server", e));
        }
        let t = now();
        if let Some(c) = claim.as_mut().filter(|c| !c.is_held()) {
            if t >= next_claim_ns {
                next_claim_ns = t + CLAIM_RETRY_NS;
                match c.retry() {
                    Ok(true) => tracing::info!(port = addr.port(), "teleop port claim taken over"),
                    Ok(false) => {}
                    // Another instance took the port in the moment between the predecessor's
                    // exit and the retry: it refuses nobody now; say so loudly.
                    Err(e) => {
                        tracing::warn!(error = %e, "teleop port shared with another instance");
                        claim = None;
                    }
                }
            }
        }
        status.last_command = sink.node.last_client();
        if let Some(msg) = sink.node.on_tick(t) {
            sink.send(msg, t);
        }
        let c = server.counters();
        *health = Health {
            state: ProcessState::Ready,
            errors: c.lines.rejected() + c.io_errors + sink.send_errors,
            input_time_ns: sink.last_ns,
        };
        Flow::Continue
    })?;

    // Swap-out order: stop listening first so new connections reach the new instance.
    server.stop_listening();
    server.disconnect("bye", "teleop is stopping; reconnect");
    let c = server.counters();
    p.health.errors = c.lines.rejected() + c.io_errors + sink.send_errors;
    tracing::info!(
        accepted = c.lines.accepted,
        rejected = c.lines.rejected(),
        sessions = c.sessions,
        refused = c.refused,
        displaced = c.displaced,
        timeouts = c.timeouts,
        "teleop stopped"
    );
    p.finish();
    Ok(())
}
