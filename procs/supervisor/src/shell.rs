//! The I/O shell around the [`Engine`]: OS processes, signals, the control socket, the clock.
//!
//! One thread runs the loop: reap exited children (`waitpid(WNOHANG)` through
//! [`std::process::Child::try_wait`]), read heartbeats ([`Telemetry`]), feed both to the
//! engine, perform its actions, then wait on one channel for the next event (a signal, a
//! control request) or the next deadline, at most [`SupervisorOptions::tick`]. The supervisor is
//! not on the control path, so a short bounded wait is the right trade: no process's data
//! passes through it.
//!
//! Children are spawned with `std::process::Command`, stdin from `/dev/null`, stdout and stderr
//! inherited, each in its own process group so that a terminal's Ctrl-C reaches only the
//! supervisor, which then stops the set in order. Signals go only to children this supervisor
//! spawned and has not reaped yet, by PID: an unreaped child's PID cannot be reused, so a
//! signal can never hit a stranger.
//!
//! The environment of every child carries the instance in [`ENV_INSTANCE`]
//! (`HEXAPOD_INSTANCE`, read by `shm_types::ipc::instance_from_env`), its entry name in
//! [`ENV_PROCESS`] and the supervisor's PID in [`ENV_SUPERVISOR_PID`], which
//! [`hexapod_node::supervised::die_with_supervisor`] uses to end a child whose supervisor was killed.
//! A swap candidate also gets [`ENV_SWAP_FROM`] (`HEXAPOD_SWAP_FROM`), the PID of the instance
//! it replaces (the bus takes the serial port over from it, `hexapod_bus::swap`).
//! Hexapod processes also get `--config FILE` when the supervisor runs with a file.

use std::collections::HashMap;
use std::ffi::OsString;
use std::fmt;
use std::io::{self, BufReader, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::control::{
    self, ProcessReport, Request, Response, StatusReport, StopReport, SwapReport,
};
use crate::engine::{Action, CoreConfig, Engine, Exit, Notice, Outcome, Signal};
use crate::paths::{self, PathError};
use crate::spec::{self, ProcessSpec, Program, SpecError};
use crate::telemetry::Telemetry;

/// Environment variable with the supervisor's PID, set for every child.
pub use hexapod_node::supervised::ENV_SUPERVISOR_PID;
/// Environment variable with the PID of the instance a swap candidate replaces.
pub use hexapod_node::supervised::ENV_SWAP_FROM;
/// Environment variable with the child's entry name, set for every child.
pub const ENV_PROCESS: &str = "HEXAPOD_PROCESS";
/// Environment variable with the instance name, set for every child.
pub const ENV_INSTANCE: &str = shm_types::INSTANCE_ENV;

/// Most control connections served at once; more are refused.
const MAX_CONNECTIONS: usize = 16;
/// A control connection idle for this long is closed.
const CONNECTION_IDLE: Duration = Duration::from_secs(300);

/// Everything the shell needs to supervise a process set.
#[derive(Debug, Clone)]
pub struct SupervisorOptions {
    /// Instance name: per-instance socket path and iceoryx2 service names.
    pub instance: String,
    /// The processes, in start order.
    pub specs: Vec<ProcessSpec>,
    /// Configuration file passed to hexapod processes as `--config FILE`.
    pub config_file: Option<PathBuf>,
    /// Engine settings.
    pub core: CoreConfig,
    /// Install SIGINT/SIGTERM handlers (the binary: yes; a supervisor inside a test process:
    /// no, stop it through its [`SupervisorHandle`]).
    pub handle_signals: bool,
    /// The executable for [`Program::OwnExecutable`]; `None` uses
    /// [`std::env::current_exe`] as resolved at start.
    pub own_executable: Option<PathBuf>,
    /// Extra environment for every child.
    pub env: Vec<(OsString, OsString)>,
    /// Stop everything after this long (`hexapod run --duration`).
    pub duration: Option<Duration>,
    /// Longest wait of the loop between two looks at the children and heartbeats.
    pub tick: Duration,
    /// Send the children's standard output to `/dev/null` (their logs go to standard error
    /// and stay visible). For tests whose children print to stdout.
    pub quiet_children: bool,
}

impl SupervisorOptions {
    /// Options for `instance` and `specs` with defaults: signals handled, own executable,
    /// 20 ms tick, no config file, no duration.
    pub fn new(instance: impl Into<String>, specs: Vec<ProcessSpec>) -> Self {
        Self {
            instance: instance.into(),
            specs,
            config_file: None,
            core: CoreConfig::default(),
            handle_signals: true,
            own_executable: None,
            env: Vec::new(),
            duration: None,
            tick: Duration::from_millis(20),
            quiet_children: false,
        }
    }
}

/// Why the supervisor could not start or had to stop.
#[derive(Debug)]
#[non_exhaustive]
pub enum SupervisorError {
    /// The manifest cannot be supervised.
    Spec(SpecError),
    /// The runtime directory or instance name is unusable.
    Path(PathError),
    /// Another supervisor of the same instance answers on the control socket.
    AlreadyRunning(PathBuf),
    /// The own executable could not be determined.
    OwnExecutable(io::Error),
    /// The control socket could not be set up.
    Socket {
        /// Its path.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// Signal handlers could not be installed.
    Signals(io::Error),
}

impl fmt::Display for SupervisorError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SupervisorError::Spec(e) => write!(f, "{e}"),
            SupervisorError::Path(e) => write!(f, "{e}"),
            SupervisorError::AlreadyRunning(p) => write!(
                f,
                "a supervisor of this instance is already running (control socket {})",
                p.display()
            ),
            SupervisorError::OwnExecutable(e) => write!(f, "cannot find own executable: {e}"),
            SupervisorError::Socket { path, source } => {
                write!(f, "control socket {}: {source}", path.display())
            }
            SupervisorError::Signals(e) => write!(f, "cannot install signal handlers: {e}"),
        }
    }
}

impl std::error::Error for SupervisorError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            SupervisorError::Spec(e) => Some(e),
            SupervisorError::Path(e) => Some(e),
            SupervisorError::OwnExecutable(e) | SupervisorError::Signals(e) => Some(e),
            SupervisorError::Socket { source, .. } => Some(source),
            SupervisorError::AlreadyRunning(_) => None,
        }
    }
}

enum Event {
    Signal(i32),
    Control(Request, Sender<Response>),
    Stop,
}

/// A thread-safe way to ask a running supervisor to stop.
#[derive(Debug, Clone)]
pub struct SupervisorHandle {
    tx: Sender<Event>,
    control_path: PathBuf,
}

impl fmt::Debug for Event {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Event::Signal(s) => write!(f, "Signal({s})"),
            Event::Control(r, _) => write!(f, "Control({r:?})"),
            Event::Stop => f.write_str("Stop"),
        }
    }
}

impl SupervisorHandle {
    /// Starts the ordered shutdown (like SIGTERM). Harmless if it already stopped.
    pub fn stop(&self) {
        let _ = self.tx.send(Event::Stop);
    }

    /// The control socket of the supervisor.
    pub fn control_path(&self) -> &Path {
        &self.control_path
    }
}

/// Receives observations of the running set about once a period (for `hexapod run`'s
/// status line).
pub trait Observer {
    /// How often [`Observer::observe`] is called.
    fn period(&self) -> Duration {
        Duration::from_secs(1)
    }

    /// Called about every [`Observer::period`] with the current status.
    fn observe(&mut self, status: &StatusReport);
}

/// An observer that does nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoObserver;

impl Observer for NoObserver {
    fn period(&self) -> Duration {
        Duration::from_secs(3600)
    }

    fn observe(&mut self, _status: &StatusReport) {}
}

/// A supervisor bound to its control socket, ready to [`Supervisor::run`].
pub struct Supervisor {
    opts: SupervisorOptions,
    engine: Engine,
    own_exe: PathBuf,
    tx: Sender<Event>,
    rx: Receiver<Event>,
    children: HashMap<u32, Child>,
    /// Where children leave the reason they failed (`hexapod_node::supervised::ENV_EXIT_DIR`).
    exit_dir: PathBuf,
    control: ControlServer,
    /// Kept for its `Drop`, which closes the signal iterator and joins its thread.
    _signals: Option<SignalThread>,
    started: Instant,
    swap_replies: HashMap<String, Vec<Sender<Response>>>,
    stop_replies: Vec<Sender<Response>>,
}

impl fmt::Debug for Supervisor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Supervisor")
            .field("instance", &self.opts.instance)
            .field("control", &self.control.path)
            .field("children", &self.children.keys().collect::<Vec<_>>())
            .finish_non_exhaustive()
    }
}

impl Supervisor {
    /// Validates the options, binds the control socket and installs the signal handlers.
    /// Nothing is spawned before [`Supervisor::run`].
    ///
    /// # Errors
    /// [`SupervisorError`] for an invalid manifest or instance, an unusable runtime directory,
    /// a second supervisor of the same instance, or failing OS calls.
    pub fn start(opts: SupervisorOptions) -> Result<Self, SupervisorError> {
        spec::validate(&opts.specs).map_err(SupervisorError::Spec)?;
        let control_path =
            paths::control_socket_path(&opts.instance).map_err(SupervisorError::Path)?;
        let own_exe = match &opts.own_executable {
            Some(p) => p.clone(),
            None => std::env::current_exe().map_err(SupervisorError::OwnExecutable)?,
        };
        if let Some(dir) = control_path.parent() {
            paths::ensure_private_dir(dir).map_err(SupervisorError::Path)?;
        }
        let exit_dir = control_path.with_extension("exit");
        paths::ensure_private_dir(&exit_dir).map_err(SupervisorError::Path)?;
        let (tx, rx) = mpsc::channel();
        let control = ControlServer::bind(control_path, tx.clone())?;
        let signals = if opts.handle_signals {
            Some(SignalThread::install(tx.clone()).map_err(SupervisorError::Signals)?)
        } else {
            None
        };
        let engine = Engine::new(opts.specs.clone(), opts.core);
        Ok(Self {
            opts,
            engine,
            own_exe,
            tx,
            rx,
            children: HashMap::new(),
            exit_dir,
            control,
            _signals: signals,
            started: Instant::now(),
            swap_replies: HashMap::new(),
            stop_replies: Vec::new(),
        })
    }

    /// A handle to stop the supervisor from another thread.
    pub fn handle(&self) -> SupervisorHandle {
        SupervisorHandle {
            tx: self.tx.clone(),
            control_path: self.control.path.clone(),
        }
    }

    /// The control socket path.
    pub fn control_path(&self) -> &Path {
        &self.control.path
    }

    /// Launches the set and supervises it until it has stopped (on a signal, a `stop`
    /// request, [`SupervisorHandle::stop`], the duration, or a failed launch). Returns how it
    /// ended; the control socket is removed and every child has been reaped by then.
    pub fn run(mut self, telemetry: &mut dyn Telemetry, observer: &mut dyn Observer) -> Outcome {
        let now = Instant::now();
        self.started = now;
        let stop_at = self.opts.duration.map(|d| now + d);
        let mut next_observation = now + observer.period();
        let mut stopped_by_duration = false;
        tracing::info!(
            instance = %self.opts.instance,
            processes = self.opts.specs.len(),
            control = %self.control.path.display(),
            "supervisor starting"
        );
        self.engine.launch(now);
        loop {
            let now = Instant::now();
            self.reap(now);
            telemetry.poll(now, &mut |pid, beat| {
                self.engine.on_heartbeat(pid, beat, now)
            });
            self.pump(now, telemetry);
            if self.engine.is_finished() {
                break;
            }
            if let Some(t) = stop_at {
                if now >= t && !stopped_by_duration {
                    stopped_by_duration = true;
                    tracing::info!("duration elapsed: stopping");
                    self.engine.shutdown(now);
                    continue;
                }
            }
            if now >= next_observation {
                next_observation = now + observer.period();
                let report = self.status_report(now, telemetry);
                observer.observe(&report);
            }
            let mut wait = self.opts.tick;
            for t in [self.engine.next_deadline(), stop_at, Some(next_observation)]
                .into_iter()
                .flatten()
            {
                wait = wait.min(t.saturating_duration_since(now));
            }
            match self.rx.recv_timeout(wait) {
                Ok(ev) => self.handle_event(ev, telemetry),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    // Cannot happen while `self.tx` lives; stop cleanly if it ever does.
                    self.engine.shutdown(Instant::now());
                }
            }
            // Drain what else is queued without waiting.
            while let Ok(ev) = self.rx.try_recv() {
                self.handle_event(ev, telemetry);
            }
        }
        // Everything has exited: remove what the dead nodes left in shared memory.
        telemetry.cleanup_dead_nodes();
        let outcome = self.engine.outcome().cloned().unwrap_or(Outcome::Stopped);
        let text = outcome_text(&outcome);
        for tx in self.stop_replies.drain(..) {
            let _ = tx.send(Response {
                ok: true,
                stopped: Some(StopReport {
                    outcome: text.clone(),
                }),
                ..Response::default()
            });
        }
        for (_, txs) in self.swap_replies.drain() {
            for tx in txs {
                let _ = tx.send(Response::error("the supervisor stopped"));
            }
        }
        tracing::info!(outcome = %text, "supervisor stopped");
        outcome
    }

    fn handle_event(&mut self, ev: Event, telemetry: &mut dyn Telemetry) {
        let now = Instant::now();
        match ev {
            Event::Signal(sig) => {
                if self.engine.outcome().is_some() {
                    // Second signal while stopping: do not wait for the grace periods.
                    tracing::warn!(signal = sig, "second signal: killing every process now");
                    self.kill_all();
                } else {
                    tracing::info!(signal = sig, "signal: stopping in reverse start order");
                    self.engine.shutdown(now);
                }
            }
            Event::Stop => self.engine.shutdown(now),
            Event::Control(req, reply) => self.handle_request(req, reply, now, telemetry),
        }
        self.pump(now, telemetry);
    }

    fn handle_request(
        &mut self,
        req: Request,
        reply: Sender<Response>,
        now: Instant,
        telemetry: &mut dyn Telemetry,
    ) {
        match req {
            Request::Status => {
                let _ = reply.send(Response {
                    ok: true,
                    status: Some(self.status_report(now, telemetry)),
                    ..Response::default()
                });
            }
            Request::Stop => {
                tracing::info!("stop requested over the control socket");
                self.stop_replies.push(reply);
                self.engine.shutdown(now);
            }
            Request::Swap { name, exec, args } => {
                if let Some(p) = &exec {
                    if !p.is_absolute() {
                        let _ = reply.send(Response::error(format!(
                            "exec must be an absolute path, got {}",
                            p.display()
                        )));
                        return;
                    }
                }
                tracing::info!(process = %name, exec = ?exec, "swap requested");
                match self.engine.swap(&name, exec.map(Program::Path), args, now) {
                    Ok(()) => self.swap_replies.entry(name).or_default().push(reply),
                    Err(e) => {
                        let _ = reply.send(Response::error(e.to_string()));
                    }
                }
            }
        }
    }

    /// Polls the engine and performs its actions until it has nothing more to do.
    fn pump(&mut self, now: Instant, telemetry: &mut dyn Telemetry) {
        loop {
            let actions = self.engine.poll(now);
            if actions.is_empty() {
                return;
            }
            for action in actions {
                self.perform(action, now, telemetry);
            }
        }
    }

    fn perform(&mut self, action: Action, now: Instant, telemetry: &mut dyn Telemetry) {
        match action {
            Action::Spawn {
                instance,
                name,
                program,
                args,
                hexapod_args,
                replaces,
            } => match self.spawn(&name, &program, &args, hexapod_args, replaces) {
                Ok(child) => {
                    let pid = child.id();
                    self.children.insert(pid, child);
                    self.engine.on_spawned(instance, pid, now);
                }
                Err(e) => {
                    tracing::error!(process = %name, program = %program, error = %e, "spawn failed");
                    self.engine.on_spawn_failed(instance, &e.to_string(), now);
                }
            },
            Action::Signal { pid, signal } => self.signal(pid, signal),
            Action::CleanupDeadNodes => telemetry.cleanup_dead_nodes(),
            Action::Notify(n) => self.notify(n),
        }
    }

    fn spawn(
        &self,
        name: &str,
        program: &Program,
        args: &[String],
        hexapod_args: bool,
        replaces: Option<u32>,
    ) -> io::Result<Child> {
        let path = match program {
            Program::OwnExecutable => self.own_exe.as_path(),
            Program::Path(p) => p.as_path(),
        };
        let mut cmd = Command::new(path);
        cmd.args(args);
        if hexapod_args {
            if let Some(cfg) = &self.opts.config_file {
                cmd.arg("--config").arg(cfg);
            }
        }
        if self.opts.quiet_children {
            cmd.stdout(Stdio::null());
        }
        cmd.stdin(Stdio::null())
            .process_group(0)
            .env(ENV_SUPERVISOR_PID, std::process::id().to_string())
            .env(ENV_PROCESS, name)
            .env(ENV_INSTANCE, &self.opts.instance)
            .env(hexapod_node::supervised::ENV_EXIT_DIR, &self.exit_dir);
        match replaces {
            Some(pid) => cmd.env(ENV_SWAP_FROM, pid.to_string()),
            None => cmd.env_remove(ENV_SWAP_FROM),
        };
        for (k, v) in &self.opts.env {
            cmd.env(k, v);
        }
        cmd.spawn()
    }

    fn signal(&self, pid: u32, signal: Signal) {
        // Only children we spawned and have not reaped: their PIDs cannot have been reused.
        if !self.children.contains_key(&pid) {
            return;
        }
        let Some(raw) = i32::try_from(pid)
            .ok()
            .and_then(rustix::process::Pid::from_raw)
        else {
            return;
        };
        let sig = match signal {
            Signal::Term => rustix::process::Signal::TERM,
            Signal::Kill => rustix::process::Signal::KILL,
        };
        if let Err(e) = rustix::process::kill_process(raw, sig) {
            tracing::warn!(pid, error = %e, "kill failed");
        }
    }

    fn kill_all(&self) {
        for &pid in self.children.keys() {
            self.signal(pid, Signal::Kill);
        }
    }

    fn reap(&mut self, now: Instant) {
        let mut exited = Vec::new();
        for (&pid, child) in &mut self.children {
            match child.try_wait() {
                Ok(Some(status)) => {
                    let exit = match (status.code(), status.signal()) {
                        (Some(c), _) => Exit::Code(c),
                        (None, Some(s)) => Exit::Signal(s),
                        (None, None) => Exit::Code(-1),
                    };
                    exited.push((pid, exit));
                }
                Ok(None) => {}
                Err(e) => {
                    tracing::error!(pid, error = %e, "waitpid failed");
                    exited.push((pid, Exit::Code(-1)));
                }
            }
        }
        for (pid, exit) in exited {
            self.children.remove(&pid);
            let reason = hexapod_node::supervised::take_exit_reason(&self.exit_dir, pid);
            self.engine
                .on_exit_with_reason(pid, exit, reason.as_deref(), now);
        }
    }

    fn notify(&mut self, n: Notice) {
        match n {
            Notice::Started { name, pid } => tracing::info!(process = %name, pid, "started"),
            Notice::Ready { name, pid, after } => {
                tracing::info!(process = %name, pid, after_ms = after.as_millis() as u64, "ready");
            }
            Notice::Exited { name, pid, exit } => {
                tracing::warn!(process = %name, pid, %exit, "exited unexpectedly");
            }
            Notice::Restarting {
                name,
                delay,
                restarts,
            } => tracing::warn!(
                process = %name,
                delay_ms = delay.as_millis() as u64,
                restarts,
                "restarting"
            ),
            Notice::GaveUp { name, reason } => {
                tracing::error!(process = %name, %reason, "not restarted");
            }
            Notice::Hung {
                name,
                pid,
                silent_for,
            } => tracing::error!(
                process = %name,
                pid,
                silent_ms = silent_for.as_millis() as u64,
                "heartbeats stopped: killing"
            ),
            Notice::ReadyTimeout { name, pid } => {
                tracing::error!(process = %name, pid = ?pid, "not ready in time");
            }
            Notice::LaunchComplete => tracing::info!("all processes ready"),
            Notice::LaunchFailed { name, reason } => {
                tracing::error!(process = %name, %reason, "launch failed: stopping");
            }
            Notice::SwapCompleted {
                name,
                old_pid,
                new_pid,
            } => {
                tracing::info!(process = %name, old_pid = ?old_pid, new_pid, "swap completed");
                for tx in self.swap_replies.remove(&name).unwrap_or_default() {
                    let _ = tx.send(Response {
                        ok: true,
                        swap: Some(SwapReport {
                            name: name.clone(),
                            old_pid,
                            new_pid,
                        }),
                        ..Response::default()
                    });
                }
            }
            Notice::SwapFailed { name, reason } => {
                tracing::error!(process = %name, %reason, "swap failed");
                for tx in self.swap_replies.remove(&name).unwrap_or_default() {
                    let _ = tx.send(Response::error(format!("swap of {name} failed: {reason}")));
                }
            }
            Notice::ShutdownStarted => tracing::info!("stopping"),
            Notice::AllStopped => tracing::info!("all processes stopped"),
        }
    }

    fn status_report(&self, now: Instant, telemetry: &dyn Telemetry) -> StatusReport {
        let processes = self
            .engine
            .status(now)
            .into_iter()
            .map(|s| ProcessReport {
                rates: s.pid.map(|p| telemetry.rates(p)).unwrap_or_default(),
                errors: s.pid.and_then(|p| telemetry.errors(p)),
                name: s.name,
                pid: s.pid,
                state: s.state.as_str().to_owned(),
                restarts: s.restarts,
                uptime_s: s.uptime.map(|d| d.as_secs_f64()),
                heartbeat_age_ms: s.heartbeat_age.map(|d| d.as_secs_f64() * 1e3),
                stale: s.pid.is_some() && s.heartbeat_age.is_some_and(|d| d > control::STALE_AFTER),
                heartbeat_hz: s.heartbeat_hz,
                reported: s.reported.map(|r| r.as_str().to_owned()),
                last_exit: s.last_exit.map(|e| e.to_string()),
                swap_pid: s.swap_pid,
                program: match s.program {
                    Program::OwnExecutable => self.own_exe.display().to_string(),
                    Program::Path(p) => p.display().to_string(),
                },
                message: s.message,
            })
            .collect();
        StatusReport {
            instance: self.opts.instance.clone(),
            supervisor_pid: std::process::id(),
            phase: self.engine.phase().as_str().to_owned(),
            uptime_s: now.saturating_duration_since(self.started).as_secs_f64(),
            processes,
            bus: telemetry.bus(),
            motion: telemetry.motion(),
            joints: telemetry.joints(),
        }
    }
}

impl Drop for Supervisor {
    /// Safety net for an early exit (a panic): no child outlives its supervisor object.
    fn drop(&mut self) {
        // Reasons of children that never exited while we watched are of no use to anyone.
        let _ = std::fs::remove_dir_all(&self.exit_dir);
        if self.children.is_empty() {
            return;
        }
        tracing::warn!(
            children = self.children.len(),
            "supervisor dropped with live children: killing them"
        );
        self.kill_all();
        for (_, mut child) in self.children.drain() {
            let _ = child.wait();
        }
    }
}

fn outcome_text(o: &Outcome) -> String {
    match o {
        Outcome::Stopped => "stopped".into(),
        Outcome::LaunchFailed { name, reason } => format!("launch failed: {name}: {reason}"),
    }
}

// ---------------------------------------------------------------------------------------------

/// The control socket: an accept thread and one thread per connection, each request handed to
/// the loop over the event channel with a reply channel.
struct ControlServer {
    path: PathBuf,
    closing: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl ControlServer {
    fn bind(path: PathBuf, tx: Sender<Event>) -> Result<Self, SupervisorError> {
        let sock_err = |source| SupervisorError::Socket {
            path: path.clone(),
            source,
        };
        if path.exists() {
            if UnixStream::connect(&path).is_ok() {
                return Err(SupervisorError::AlreadyRunning(path));
            }
            // Nobody answers: a stale socket of a supervisor that was killed.
            std::fs::remove_file(&path).map_err(sock_err)?;
        }
        let listener = UnixListener::bind(&path).map_err(sock_err)?;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
            .map_err(sock_err)?;
        let closing = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&closing);
        let thread = std::thread::Builder::new()
            .name("control".into())
            .spawn(move || accept_loop(&listener, &flag, &tx))
            .map_err(sock_err)?;
        Ok(Self {
            path,
            closing,
            thread: Some(thread),
        })
    }
}

impl Drop for ControlServer {
    fn drop(&mut self) {
        self.closing.store(true, Ordering::SeqCst);
        // Wake the blocking accept.
        let _ = UnixStream::connect(&self.path);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

fn accept_loop(listener: &UnixListener, closing: &AtomicBool, tx: &Sender<Event>) {
    let active = Arc::new(AtomicUsize::new(0));
    for conn in listener.incoming() {
        if closing.load(Ordering::SeqCst) {
            break;
        }
        let Ok(mut stream) = conn else { continue };
        if active.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
            active.fetch_sub(1, Ordering::SeqCst);
            let _ = write_response(
                &mut stream,
                &Response::error("too many control connections"),
            );
            continue;
        }
        let tx = tx.clone();
        let active = Arc::clone(&active);
        let spawned = std::thread::Builder::new()
            .name("control-conn".into())
            .spawn(move || {
                serve_connection(stream, &tx);
                active.fetch_sub(1, Ordering::SeqCst);
            });
        if spawned.is_err() {
            tracing::warn!("cannot start a control connection thread");
        }
    }
}

fn serve_connection(stream: UnixStream, tx: &Sender<Event>) {
    let _ = stream.set_read_timeout(Some(CONNECTION_IDLE));
    let Ok(read_half) = stream.try_clone() else {
        return;
    };
    let mut reader = BufReader::new(read_half);
    let mut writer = stream;
    loop {
        let line = match control::read_line(&mut reader) {
            Ok(Some(l)) => l,
            Ok(None) => return,
            Err(e) if e.kind() == io::ErrorKind::InvalidData => {
                let _ = write_response(&mut writer, &Response::error(e.to_string()));
                return;
            }
            Err(_) => return,
        };
        if line.trim().is_empty() {
            continue;
        }
        let response = match control::parse_request(&line) {
            Err(msg) => Response::error(msg),
            Ok(req) => {
                let (rtx, rrx) = mpsc::channel();
                if tx.send(Event::Control(req, rtx)).is_err() {
                    let _ =
                        write_response(&mut writer, &Response::error("the supervisor is exiting"));
                    return;
                }
                match rrx.recv() {
                    Ok(r) => r,
                    Err(_) => Response::error("the supervisor exited"),
                }
            }
        };
        if write_response(&mut writer, &response).is_err() {
            return;
        }
    }
}

fn write_response(w: &mut impl Write, r: &Response) -> io::Result<()> {
    let mut line = serde_json::to_string(r).map_err(io::Error::other)?;
    line.push('\n');
    w.write_all(line.as_bytes())
}

// ---------------------------------------------------------------------------------------------

/// SIGINT and SIGTERM delivered as events by a `signal-hook` iterator thread.
struct SignalThread {
    handle: signal_hook::iterator::Handle,
    thread: Option<JoinHandle<()>>,
}

impl SignalThread {
    fn install(tx: Sender<Event>) -> io::Result<Self> {
        use signal_hook::consts::{SIGINT, SIGTERM};
        let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?;
        let handle = signals.handle();
        let thread = std::thread::Builder::new()
            .name("signals".into())
            .spawn(move || {
                for sig in signals.forever() {
                    if tx.send(Event::Signal(sig)).is_err() {
                        break;
                    }
                }
            })?;
        Ok(Self {
            handle,
            thread: Some(thread),
        })
    }
}

impl Drop for SignalThread {
    fn drop(&mut self) {
        self.handle.close();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
