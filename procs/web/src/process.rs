//! The web process (`hexapod proc web`): subscribes to the samples of the process graph and
//! serves them to pages, to Foxglove and to the MCAP recording.
//!
//! The shell is hexapod-node's (`Process::start`, `run_periodic`): start-up, the stop flag,
//! the heartbeat. Threads: the main one holds the iceoryx2 node (its ports are not `Send`):
//! every [`OBSERVE_PERIOD`] it takes every new sample of every topic, feeds the [`View`] and
//! the [`Telemetry`], and at `web.state_rate_hz` publishes a state frame to the pages. A tokio runtime (two workers) runs the page server and the Foxglove
//! WebSocket server; a small thread asks the supervisor for the process table. Nothing here
//! publishes on the control path: the only way this process moves the robot is a page's
//! teleop connection.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

use foxglove::messages::log::Level;
use hexapod_node::{Flow, NodeArgs, NodeError, Process};
use iceoryx2::port::subscriber::Subscriber;
use shm_types::ipc::{self, Ipc};
use shm_types::{
    BusStats, FootTargets, Imu, JointTargets, LogLevel, LogLine, Message, ProcessKind,
    ServoFeedback, SimTruth, TeleopCommand,
};
use tokio::sync::{broadcast, watch};

use crate::observe::Observer;
use crate::procs::{self, Poller, ProcessWatch};
use crate::serve::Gate;
use crate::server::{self, Shared};
use crate::telemetry::Telemetry;
use crate::view::{Hello, Limits, View};

/// Period of the observer loop: every sample published since the last wake is taken.
pub const OBSERVE_PERIOD: Duration = Duration::from_millis(10);
/// How often the hello (with the walked path) is refreshed for pages that connect.
pub const HELLO_PERIOD_NS: u64 = 1_000_000_000;

/// Arguments of `hexapod proc web`.
#[derive(Debug, Clone, clap::Args)]
pub struct WebArgs {
    /// The arguments every process takes.
    #[command(flatten)]
    pub node: NodeArgs,
    /// Record the Foxglove channels to this MCAP file (a free numbered sibling if it exists).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
}

/// Sends the URDF to every Foxglove client that subscribes to `/robot_description`.
struct UrdfOnSubscribe {
    channel: Arc<foxglove::RawChannel>,
    message: Vec<u8>,
}

impl foxglove::websocket::ServerListener for UrdfOnSubscribe {
    fn on_subscribe(
        &self,
        client: foxglove::websocket::Client,
        channel: foxglove::websocket::ChannelView,
    ) {
        if channel.id() == self.channel.id() {
            self.channel.log_to_sink(&self.message, client.sink_id());
        }
    }
}

/// One topic's subscriber and its sequence-number gap counter.
struct Topic<M: Message> {
    rx: Subscriber<Ipc, M, ()>,
    last_seq: u64,
    lost: u64,
}

impl<M: Message> Topic<M> {
    fn open(p: &Process) -> Result<Self, NodeError> {
        Ok(Self {
            rx: p.subscriber::<M>()?,
            last_seq: 0,
            lost: 0,
        })
    }

    /// Every sample waiting, oldest first (at most `LATEST_MAX_DRAIN`).
    fn drain(&mut self, mut f: impl FnMut(&M)) -> u64 {
        let mut errors = 0;
        for _ in 0..ipc::LATEST_MAX_DRAIN {
            match self.rx.receive() {
                Ok(Some(sample)) => {
                    let m = *sample.payload();
                    drop(sample);
                    let seq = m.stamp().seq;
                    if self.last_seq != 0 && seq > self.last_seq + 1 {
                        self.lost += seq - self.last_seq - 1;
                    }
                    self.last_seq = seq;
                    f(&m);
                }
                Ok(None) => break,
                Err(_) => {
                    errors += 1;
                    break;
                }
            }
        }
        errors
    }
}

/// Every log line waiting (at most `LATEST_MAX_DRAIN`), oldest first; returns receive errors.
fn drain_logs(rx: &Subscriber<Ipc, LogLine, ()>, mut f: impl FnMut(&LogLine)) -> u64 {
    for _ in 0..ipc::LATEST_MAX_DRAIN {
        match rx.receive() {
            Ok(Some(sample)) => {
                let line = *sample.payload();
                drop(sample);
                f(&line);
            }
            Ok(None) => return 0,
            Err(_) => return 1,
        }
    }
    0
}

/// The Foxglove level of a log line (an unknown code is `Unknown`).
fn log_level(l: &LogLine) -> Level {
    match l.level() {
        Ok(LogLevel::Error) => Level::Error,
        Ok(LogLevel::Warn) => Level::Warning,
        Ok(LogLevel::Info) => Level::Info,
        Ok(LogLevel::Debug | LogLevel::Trace) => Level::Debug,
        Err(_) => Level::Unknown,
    }
}

fn connect_addr(listen: IpAddr, port: u16) -> SocketAddr {
    let ip = if listen.is_unspecified() {
        match listen {
            IpAddr::V4(_) => IpAddr::V4(Ipv4Addr::LOCALHOST),
            IpAddr::V6(_) => IpAddr::V6(std::net::Ipv6Addr::LOCALHOST),
        }
    } else {
        listen
    };
    SocketAddr::new(ip, port)
}

/// The URL to open: `http://HOST:PORT/` (with `?token=` when one is set).
pub fn page_url(addr: SocketAddr, token: Option<&str>) -> String {
    let host = connect_addr(addr.ip(), addr.port());
    match token {
        Some(t) => format!("http://{host}/?token={t}"),
        None => format!("http://{host}/"),
    }
}

/// Why a server could not listen: the address, the key that sets its port, the OS's reason.
fn listen_error(addr: SocketAddr, key: &str, e: std::io::Error) -> String {
    if e.kind() == std::io::ErrorKind::AddrInUse {
        format!(
            "cannot listen on {addr}: port {} is in use (another instance or program; set {key})",
            addr.port()
        )
    } else {
        format!("cannot listen on {addr}: {e}")
    }
}

fn wall_clock_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// The web process's start-time check as a [`rt_config::ProcessCheck`]: builds the [`View`]
/// that [`run`] builds at its start (the robot's geometry) and names the leg it refuses.
/// (Its ports are checked by rt-config's own validation: a clash between the set's servers
/// is a configuration error there.)
pub fn check_config(cfg: &rt_config::Config) -> Vec<rt_config::Issue> {
    match View::new(cfg, 0) {
        Ok(_) => Vec::new(),
        Err(e) => vec![rt_config::Issue {
            key: format!("robot.legs[{}]", usize::from(e.leg.number()) - 1),
            reason: format!("web refuses the geometry: {e}"),
            location: None,
        }],
    }
}

/// Runs the web process until SIGTERM/SIGINT or `--duration`.
///
/// # Errors
/// Set-up failures; once running, bad samples and page errors are counted, not fatal.
pub fn run(args: WebArgs) -> Result<(), NodeError> {
    let mut p = Process::start(ProcessKind::Web, &args.node)?;
    let cfg = p.config().clone();
    let instance = *p.instance();
    let mono0 = ipc::monotonic_ns();
    let wall0 = wall_clock_ns();
    let view = View::new(&cfg, mono0).map_err(|e| NodeError::setup("geometry", e))?;

    let ctx = foxglove::Context::new();
    let mut telemetry = Telemetry::new(&ctx, &cfg, view.body(), wall0, mono0)
        .map_err(|e| NodeError::setup("foxglove channels", e))?;
    let recording = match &args.record {
        None => None,
        Some(path) => {
            let (rec, file) =
                crate::record::start(&ctx, path, telemetry.urdf(), &cfg.to_toml_string(), wall0)
                    .map_err(|e| NodeError::setup("recording", e))?;
            tracing::info!(file = %file.display(), "recording MCAP");
            Some((rec, file))
        }
    };
    telemetry.log_robot_description(mono0);

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("web-io")
        .enable_all()
        .build()
        .map_err(|e| NodeError::setup("tokio runtime", e))?;

    // The Foxglove SDK's server listens on a loopback port of its own; the configured port is
    // the web process's front (crate::serve::front_foxglove), which bounds the connections.
    let fox_gate = Gate::new(cfg.foxglove.max_clients, cfg.foxglove.max_clients);
    let (foxglove_server, foxglove_port) = if cfg.foxglove.enabled {
        let listener = Arc::new(UrdfOnSubscribe {
            channel: telemetry.robot_description_channel(),
            message: Telemetry::robot_description_json(telemetry.urdf()),
        });
        let server = ctx
            .websocket_server()
            .name(format!("hexapod {instance}"))
            .bind(Ipv4Addr::LOCALHOST.to_string(), 0)
            .tokio_runtime(runtime.handle())
            .listener(listener);
        let server = runtime
            .block_on(server.start())
            .map_err(|e| NodeError::setup("Foxglove WebSocket server", e))?;
        let backend = SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), server.port());
        let front_addr = SocketAddr::new(cfg.foxglove.listen, cfg.foxglove.port);
        let front = runtime
            .block_on(tokio::net::TcpListener::bind(front_addr))
            .map_err(|e| {
                NodeError::setup(
                    "Foxglove port",
                    listen_error(front_addr, "foxglove.port", e),
                )
            })?;
        let port = front
            .local_addr()
            .map_err(|e| NodeError::setup("Foxglove port", e))?
            .port();
        runtime.spawn(crate::serve::front_foxglove(
            front,
            backend,
            fox_gate.clone(),
            Duration::from_millis(u64::from(cfg.foxglove.handshake_timeout_ms)),
        ));
        (Some(server), Some(port))
    } else {
        (None, None)
    };

    let limits = Limits::from_config(&cfg);
    let make_hello = |view: &View| -> Arc<str> {
        let hello = Hello {
            kind: "hello",
            instance: instance.to_string(),
            limits,
            gaits: shm_types::Gait::ALL.iter().map(|g| g.name()).collect(),
            default_gait: cfg.gait.default_gait.name().to_owned(),
            body_size_m: [cfg.robot.body_length_m, cfg.robot.body_width_m],
            path: view.path().to_vec(),
            truth_path: view.truth_path().to_vec(),
            foxglove_port,
            recording: recording.as_ref().map(|(_, f)| f.display().to_string()),
        };
        serde_json::to_string(&hello).unwrap_or_default().into()
    };
    let (frames_tx, _) = broadcast::channel(server::FRAME_QUEUE);
    let (events_tx, _) = broadcast::channel(64);
    let (procs_tx, procs_rx) =
        watch::channel::<Arc<str>>(procs::procs_message(Err("asking the supervisor")).into());
    let shared = Arc::new(Shared {
        hello: Mutex::new(make_hello(&view)),
        frames: frames_tx.clone(),
        procs: procs_rx,
        events: events_tx.clone(),
        token: cfg.web.token.clone(),
        teleop_addr: connect_addr(cfg.teleop.listen, cfg.teleop.port),
        teleop_token: cfg.teleop.token.clone(),
        urdf: telemetry.urdf().to_owned(),
        counters: server::Counters::default(),
        ws_idle_timeout: Duration::from_millis(u64::from(cfg.web.ws_idle_timeout_ms)),
        gate: Gate::new(cfg.web.max_connections, cfg.web.max_connections_per_peer),
    });
    let addr = cfg.web.socket_addr();
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind(addr))
        .map_err(|e| NodeError::setup("page server", listen_error(addr, "web.port", e)))?;
    let bound = listener
        .local_addr()
        .map_err(|e| NodeError::setup("page server", e))?;
    let app = server::router(shared.clone());
    runtime.spawn(crate::serve::serve_pages(
        listener,
        app,
        shared.gate.clone(),
        Duration::from_millis(u64::from(cfg.web.header_timeout_ms)),
    ));
    let url = page_url(bound, cfg.web.token.as_deref());
    tracing::info!(url = %url, foxglove_port = ?foxglove_port, "web view listening");
    match foxglove_port {
        Some(port) => eprintln!(
            "hexapod web: open {url} in a browser (Foxglove/Lichtblick: ws://{})",
            connect_addr(cfg.foxglove.listen, port)
        ),
        None => eprintln!("hexapod web: open {url} in a browser"),
    }

    // The process table: the supervisor's status, from a thread (its socket blocks).
    let (proc_events_tx, proc_events) = mpsc::channel::<procs::ProcEvent>();
    let poll_instance = instance.to_string();
    std::thread::Builder::new()
        .name("web-procs".into())
        .spawn(move || {
            let mut poller = Poller::new(&poll_instance);
            let mut watch = ProcessWatch::default();
            loop {
                let msg = match poller.poll() {
                    Ok(s) => {
                        for e in watch.update(&s) {
                            if proc_events_tx.send(e).is_err() {
                                return;
                            }
                        }
                        procs::procs_message(Ok(&s))
                    }
                    Err(e) => procs::procs_message(Err(&e)),
                };
                if procs_tx.send(msg.into()).is_err() {
                    return;
                }
                std::thread::sleep(procs::POLL_PERIOD);
            }
        })
        .map_err(|e| NodeError::setup("process table thread", e))?;

    let mut commands = Topic::<TeleopCommand>::open(&p)?;
    let mut feet = Topic::<FootTargets>::open(&p)?;
    let mut joints = Topic::<JointTargets>::open(&p)?;
    let mut feedback = Topic::<ServoFeedback>::open(&p)?;
    let mut bus = Topic::<BusStats>::open(&p)?;
    // The simulator's truth and IMU: nothing publishes them on the robot (none arrive).
    let mut truth = Topic::<SimTruth>::open(&p)?;
    let mut imu = Topic::<Imu>::open(&p)?;
    let mut obs = Observer::new(view, telemetry);
    // Every process's log lines (many publishers, so no one sequence to check for gaps).
    let logs = p.subscriber::<LogLine>()?;

    let frame_period_ns = 1_000_000_000 / u64::from(cfg.web.state_rate_hz.max(1));
    let mut next_frame = mono0;
    let mut next_hello = mono0 + HELLO_PERIOD_NS;
    let mut receive_errors = 0u64;
    p.run_periodic(OBSERVE_PERIOD, |now, health| {
        receive_errors += commands.drain(|c| obs.on_command(c));
        receive_errors += feet.drain(|f| obs.on_feet(f));
        receive_errors += joints.drain(|j| obs.on_joints(j));
        receive_errors += feedback.drain(|f| obs.on_feedback(f));
        receive_errors += drain_logs(&logs, |l| {
            let name = l.kind().map_or("?", |k| k.name());
            obs.telemetry_mut()
                .log_line(l.stamp.publish_time_ns, log_level(l), name, l);
        });
        receive_errors += bus.drain(|b| obs.on_bus(b));
        receive_errors += truth.drain(|t| obs.on_truth(t));
        receive_errors += imu.drain(|i| obs.on_imu(i));
        while let Ok(e) = proc_events.try_recv() {
            let level = if e.warning {
                Level::Warning
            } else {
                Level::Info
            };
            obs.telemetry_mut()
                .log(now, level, "supervisor", e.text.clone());
            let msg = serde_json::json!({
                "type": "log",
                "level": if e.warning { "warning" } else { "info" },
                "text": e.text,
            });
            let _ = events_tx.send(msg.to_string().into());
        }
        if now >= next_frame {
            next_frame = now + frame_period_ns;
            // Taken even when no page watches, so the deltas do not pile up.
            let frame = obs.view_mut().frame(now);
            if frames_tx.receiver_count() > 0 {
                if let Ok(text) = serde_json::to_string(&frame) {
                    let _ = frames_tx.send(text.into());
                }
            }
        }
        if now >= next_hello {
            next_hello = now + HELLO_PERIOD_NS;
            if let Ok(mut h) = shared.hello.lock() {
                *h = make_hello(obs.view());
            }
        }
        health.errors = receive_errors
            + obs.bad_samples()
            + shared.counters.errors()
            + shared.gate.counters.bad_upgrades.load(Ordering::Relaxed);
        health.input_time_ns = obs.last_input_ns();
        Flow::Continue
    })?;
    if let Some(server) = foxglove_server {
        let _ = server.stop();
    }
    if let Some((rec, file)) = recording {
        match rec.close() {
            Ok(_) => tracing::info!(file = %file.display(), "recording closed"),
            Err(e) => {
                tracing::error!(file = %file.display(), error = %e, "recording not closed cleanly");
            }
        }
    }
    runtime.shutdown_timeout(Duration::from_millis(500));
    for (server, g) in [("pages", &shared.gate), ("foxglove", &fox_gate)] {
        let n = &g.counters;
        tracing::info!(
            server,
            admitted = n.admitted.load(Ordering::Relaxed),
            refused_total = n.refused_total.load(Ordering::Relaxed),
            refused_peer = n.refused_peer.load(Ordering::Relaxed),
            header_timeouts = n.header_timeouts.load(Ordering::Relaxed),
            idle_closed = n.idle_closed.load(Ordering::Relaxed),
            bad_upgrades = n.bad_upgrades.load(Ordering::Relaxed),
            accept_errors = n.accept_errors.load(Ordering::Relaxed),
            "connections"
        );
    }
    let c = &shared.counters;
    tracing::info!(
        pages = c.sessions.load(Ordering::Relaxed),
        unauthorized = c.unauthorized.load(Ordering::Relaxed),
        bad_messages = c.bad_messages.load(Ordering::Relaxed),
        lagged_frames = c.lagged_frames.load(Ordering::Relaxed),
        teleop_failures = c.teleop_failures.load(Ordering::Relaxed),
        lost_samples = commands.lost
            + feet.lost
            + joints.lost
            + feedback.lost
            + bus.lost
            + truth.lost
            + imu.lost,
        receive_errors,
        bad_samples = obs.bad_samples(),
        "web stopped"
    );
    p.finish();
    Ok(())
}
