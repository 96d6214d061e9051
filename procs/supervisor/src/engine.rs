//! The sans-IO supervision engine: launch order, readiness, liveness, restarts, make-before-break
//! swap and ordered shutdown as one deterministic state machine.
//!
//! The engine never spawns, signals or reads a clock. The shell feeds it events
//! ([`Engine::launch`], [`Engine::on_spawned`], [`Engine::on_exit`], [`Engine::on_heartbeat`],
//! [`Engine::swap`], [`Engine::shutdown`]) with the time they happened, calls
//! [`Engine::poll`] with the current time, and performs the returned [`Action`]s. Between
//! calls it sleeps until [`Engine::next_deadline`] or the next event. Tests drive it with a
//! hand-advanced clock.

use std::fmt;
use std::time::{Duration, Instant};

use crate::policy::{Decision, RestartTracker};
use crate::spec::{ProcessSpec, Program, Readiness};

/// Identifies one started instance of an entry (a new one for every start, restart or swap),
/// so the shell can report the PID of a spawn it performed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct InstanceId(pub u64);

/// Supervisor-side state of a managed process, as shown by `hexapod status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProcessState {
    /// Spawned, not yet reported ready.
    Starting,
    /// Reported ready; not yet up for the stable period.
    Ready,
    /// Ready and up for longer than the stable period (the back-off has been reset).
    Running,
    /// Exited; will be started again at `until`.
    Backoff {
        /// When the restart is due.
        until: Instant,
    },
    /// Asked to stop (SIGTERM sent; SIGKILL follows after the stop timeout).
    Stopping,
    /// Not running, by request, after a successful exit, or not launched yet.
    Stopped,
    /// Gave up: failed and the policy does not restart, or the restart-rate limit was hit.
    Failed,
}

impl ProcessState {
    /// Lower-case name used in the status table and the JSON protocol.
    pub fn as_str(&self) -> &'static str {
        match self {
            ProcessState::Starting => "starting",
            ProcessState::Ready => "ready",
            ProcessState::Running => "running",
            ProcessState::Backoff { .. } => "backoff",
            ProcessState::Stopping => "stopping",
            ProcessState::Stopped => "stopped",
            ProcessState::Failed => "failed",
        }
    }

    /// Whether an instance of the entry is up and serving (ready or running).
    pub fn is_up(&self) -> bool {
        matches!(self, ProcessState::Ready | ProcessState::Running)
    }
}

/// Phase of the whole supervised set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SupervisorPhase {
    /// Not launched yet.
    Idle,
    /// Starting the entries in order.
    Launching,
    /// Every entry was launched.
    Up,
    /// Stopping in reverse order.
    Stopping,
    /// Everything has exited.
    Stopped,
}

impl SupervisorPhase {
    /// Lower-case name used in the status.
    pub fn as_str(&self) -> &'static str {
        match self {
            SupervisorPhase::Idle => "idle",
            SupervisorPhase::Launching => "launching",
            SupervisorPhase::Up => "up",
            SupervisorPhase::Stopping => "stopping",
            SupervisorPhase::Stopped => "stopped",
        }
    }
}

/// How a child process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// It exited with this status code.
    Code(i32),
    /// It was killed by this signal number.
    Signal(i32),
}

impl Exit {
    /// Exit code 0.
    pub fn success(&self) -> bool {
        *self == Exit::Code(0)
    }
}

impl fmt::Display for Exit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Exit::Code(c) => write!(f, "exit status {c}"),
            Exit::Signal(s) => match signal_name(*s) {
                Some(n) => write!(f, "killed by signal {s} ({n})"),
                None => write!(f, "killed by signal {s}"),
            },
        }
    }
}

fn signal_name(sig: i32) -> Option<&'static str> {
    Some(match sig {
        1 => "SIGHUP",
        2 => "SIGINT",
        3 => "SIGQUIT",
        4 => "SIGILL",
        6 => "SIGABRT",
        7 => "SIGBUS",
        8 => "SIGFPE",
        9 => "SIGKILL",
        11 => "SIGSEGV",
        13 => "SIGPIPE",
        15 => "SIGTERM",
        _ => return None,
    })
}

/// Signals the engine asks the shell to send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// SIGTERM: stop cleanly.
    Term,
    /// SIGKILL: the stop timeout ran out, or the process is hung.
    Kill,
}

/// What a heartbeat says about its sender.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BeatState {
    /// Still initialising.
    Starting,
    /// Initialised and serving.
    Ready,
    /// Serving but reports a fault (still alive: it keeps the liveness check satisfied).
    Degraded,
    /// Shutting down on its own.
    Stopping,
}

impl BeatState {
    /// Lower-case name, as in the heartbeat protocol.
    pub fn as_str(&self) -> &'static str {
        match self {
            BeatState::Starting => "starting",
            BeatState::Ready => "ready",
            BeatState::Degraded => "degraded",
            BeatState::Stopping => "stopping",
        }
    }
}

/// One heartbeat as the engine needs it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Beat {
    /// Reported state.
    pub state: BeatState,
    /// Sequence number of the heartbeat (increments by one per heartbeat of that process).
    pub seq: u64,
}

/// Something the engine reports, for logging and for replies to control requests.
#[derive(Debug, Clone, PartialEq)]
pub enum Notice {
    /// An instance was started.
    Started {
        /// Entry name.
        name: String,
        /// Its PID.
        pid: u32,
    },
    /// An instance reported ready.
    Ready {
        /// Entry name.
        name: String,
        /// Its PID.
        pid: u32,
        /// Time from spawn to ready.
        after: Duration,
    },
    /// An instance exited without being asked to.
    Exited {
        /// Entry name.
        name: String,
        /// Its PID.
        pid: u32,
        /// How it ended.
        exit: Exit,
    },
    /// A restart was scheduled.
    Restarting {
        /// Entry name.
        name: String,
        /// Back-off delay before the start.
        delay: Duration,
        /// Restarts of this entry so far, this one included.
        restarts: u32,
    },
    /// The entry stays down: failed and not restarted, or rate-limited.
    GaveUp {
        /// Entry name.
        name: String,
        /// Why.
        reason: String,
    },
    /// A ready instance stopped sending heartbeats and is being killed.
    Hung {
        /// Entry name.
        name: String,
        /// Its PID.
        pid: u32,
        /// Time since its last heartbeat.
        silent_for: Duration,
    },
    /// An instance did not become ready within its ready timeout.
    ReadyTimeout {
        /// Entry name.
        name: String,
        /// Its PID, if it was spawned.
        pid: Option<u32>,
    },
    /// Every entry of the manifest reported ready.
    LaunchComplete,
    /// The launch was abandoned; everything started is being stopped.
    LaunchFailed {
        /// Entry that failed.
        name: String,
        /// Why.
        reason: String,
    },
    /// A swap finished: the new instance is ready and the old one has exited.
    SwapCompleted {
        /// Entry name.
        name: String,
        /// PID of the replaced instance, if one was running.
        old_pid: Option<u32>,
        /// PID of the new instance.
        new_pid: u32,
    },
    /// A swap failed; the old instance (if any) keeps running.
    SwapFailed {
        /// Entry name.
        name: String,
        /// Why.
        reason: String,
    },
    /// Shutdown began (reverse start order).
    ShutdownStarted,
    /// Every process has exited.
    AllStopped,
}

/// What the shell must do.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Start a process and report the result with [`Engine::on_spawned`] or
    /// [`Engine::on_spawn_failed`].
    Spawn {
        /// Instance to report back.
        instance: InstanceId,
        /// Entry name.
        name: String,
        /// Executable.
        program: Program,
        /// Arguments (before the shell's `--instance`/`--config`, see
        /// [`ProcessSpec::hexapod_args`]).
        args: Vec<String>,
        /// Whether to append the hexapod instance arguments.
        hexapod_args: bool,
        /// For a swap candidate: the PID of the instance it replaces (the shell puts it in
        /// the child's environment, `HEXAPOD_SWAP_FROM`, so a process can take over its
        /// predecessor's state or resources).
        replaces: Option<u32>,
    },
    /// Send a signal to a child the shell started and has not reaped yet.
    Signal {
        /// The child's PID.
        pid: u32,
        /// Which signal.
        signal: Signal,
    },
    /// Remove the iceoryx2 resources of dead nodes (done before a crashed process is started
    /// again, so the new instance does not meet its predecessor's stale ports).
    CleanupDeadNodes,
    /// Report something (log it; answer a pending control request).
    Notify(Notice),
}

/// A swap request the engine cannot start.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum SwapError {
    /// No entry of that name.
    UnknownProcess(String),
    /// A swap of that entry is already in progress.
    Busy(String),
    /// The launch has not completed yet.
    NotLaunched,
    /// The supervisor is shutting down.
    ShuttingDown,
}

impl fmt::Display for SwapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SwapError::UnknownProcess(n) => write!(f, "no process named `{n}` in the manifest"),
            SwapError::Busy(n) => write!(f, "a swap of `{n}` is already in progress"),
            SwapError::NotLaunched => f.write_str("the launch has not completed yet"),
            SwapError::ShuttingDown => f.write_str("the supervisor is shutting down"),
        }
    }
}

impl std::error::Error for SwapError {}

/// How supervision ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Stopped on request after a complete launch.
    Stopped,
    /// The launch failed; everything was stopped again.
    LaunchFailed {
        /// Entry that failed.
        name: String,
        /// Why.
        reason: String,
    },
}

/// Engine-wide settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CoreConfig {
    /// An instance ready for this long counts as stable (`Running`): its entry's back-off
    /// starts again from the initial delay.
    pub stable_after: Duration,
}

impl Default for CoreConfig {
    fn default() -> Self {
        Self {
            stable_after: Duration::from_secs(2),
        }
    }
}

/// Status of one entry, for `hexapod status`.
#[derive(Debug, Clone, PartialEq)]
pub struct EntryStatus {
    /// Entry name.
    pub name: String,
    /// PID of the current instance.
    pub pid: Option<u32>,
    /// State.
    pub state: ProcessState,
    /// Restarts so far.
    pub restarts: u32,
    /// Time since the current instance was spawned.
    pub uptime: Option<Duration>,
    /// Time since its last heartbeat.
    pub heartbeat_age: Option<Duration>,
    /// Heartbeat rate (Hz), from the heartbeat sequence numbers.
    pub heartbeat_hz: Option<f64>,
    /// The state the process itself last reported.
    pub reported: Option<BeatState>,
    /// How the previous instance ended.
    pub last_exit: Option<Exit>,
    /// PID of an instance being swapped in, while a swap runs.
    pub swap_pid: Option<u32>,
    /// The executable the entry runs.
    pub program: Program,
    /// Last noteworthy event.
    pub message: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Current,
    Candidate,
    Leaving(usize),
}

/// Why the engine stopped an instance.
#[derive(Debug, Clone, PartialEq, Eq)]
enum StopCause {
    /// Shutdown of the whole set.
    Shutdown,
    /// Replaced by a swap.
    Retire,
    /// A swap candidate that failed; the reason is reported once it is gone.
    Abort(String),
    /// Not ready within the ready timeout (counts as a failure).
    ReadyTimeout,
    /// Heartbeats stopped (counts as a failure).
    Hung,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Spawning,
    Starting { deadline: Instant },
    Ready { since: Instant },
    Running,
    Stopping { kill_at: Option<Instant> },
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct BeatRate {
    last_seq: u64,
    last_at: Instant,
    hz: Option<f64>,
}

impl BeatRate {
    fn update(&mut self, seq: u64, now: Instant) {
        let dt = now.saturating_duration_since(self.last_at).as_secs_f64();
        if seq <= self.last_seq {
            // Sequence restarted: begin a new estimate.
            self.hz = None;
        } else if dt > 0.0 {
            #[allow(clippy::cast_precision_loss)]
            let sample = (seq - self.last_seq) as f64 / dt;
            self.hz = Some(match self.hz {
                Some(h) => h + 0.25 * (sample - h),
                None => sample,
            });
        } else {
            return;
        }
        self.last_seq = seq;
        self.last_at = now;
    }
}

#[derive(Debug, Clone)]
struct Instance {
    id: InstanceId,
    pid: Option<u32>,
    phase: Phase,
    spawned_at: Instant,
    last_beat: Option<Instant>,
    reported: Option<BeatState>,
    rate: Option<BeatRate>,
    stop: Option<StopCause>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Rest {
    NotStarted,
    Backoff { until: Instant },
    Stopped,
    Failed,
}

#[derive(Debug, Clone)]
struct PendingSwap {
    program: Program,
    args: Vec<String>,
    old_pid: Option<u32>,
    /// The entry's resting state before the swap, restored if the swap fails with no
    /// instance running.
    prev_rest: Rest,
    /// The candidate has been promoted; waiting for the old instance to exit.
    promoted: bool,
}

#[derive(Debug, Clone)]
struct Entry {
    spec: ProcessSpec,
    current: Option<Instance>,
    candidate: Option<Instance>,
    leaving: Vec<Instance>,
    rest: Rest,
    tracker: RestartTracker,
    restarts: u32,
    last_exit: Option<Exit>,
    message: Option<String>,
    swap: Option<PendingSwap>,
}

impl Entry {
    fn has_live(&self) -> bool {
        self.current.is_some() || self.candidate.is_some() || !self.leaving.is_empty()
    }

    fn live_mut(&mut self) -> impl Iterator<Item = &mut Instance> {
        self.current
            .iter_mut()
            .chain(self.candidate.iter_mut())
            .chain(self.leaving.iter_mut())
    }

    fn live(&self) -> impl Iterator<Item = &Instance> {
        self.current
            .iter()
            .chain(self.candidate.iter())
            .chain(self.leaving.iter())
    }

    fn find(&self, pred: impl Fn(&Instance) -> bool) -> Option<Role> {
        if self.current.as_ref().is_some_and(&pred) {
            Some(Role::Current)
        } else if self.candidate.as_ref().is_some_and(&pred) {
            Some(Role::Candidate)
        } else {
            self.leaving.iter().position(&pred).map(Role::Leaving)
        }
    }

    fn get_mut(&mut self, role: Role) -> Option<&mut Instance> {
        match role {
            Role::Current => self.current.as_mut(),
            Role::Candidate => self.candidate.as_mut(),
            Role::Leaving(k) => self.leaving.get_mut(k),
        }
    }

    fn get(&self, role: Role) -> Option<&Instance> {
        match role {
            Role::Current => self.current.as_ref(),
            Role::Candidate => self.candidate.as_ref(),
            Role::Leaving(k) => self.leaving.get(k),
        }
    }

    fn take(&mut self, role: Role) -> Option<Instance> {
        match role {
            Role::Current => self.current.take(),
            Role::Candidate => self.candidate.take(),
            Role::Leaving(k) => (k < self.leaving.len()).then(|| self.leaving.remove(k)),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Global {
    Idle,
    Launching { index: usize },
    Up,
    ShuttingDown { index: Option<usize> },
    Done,
}

/// The supervision state machine. See the module documentation.
#[derive(Debug, Clone)]
pub struct Engine {
    cfg: CoreConfig,
    entries: Vec<Entry>,
    global: Global,
    next_id: u64,
    out: Vec<Action>,
    outcome: Option<Outcome>,
    unknown_events: u64,
}

impl Engine {
    /// An engine for `specs` in start order. Nothing starts before [`Engine::launch`].
    pub fn new(specs: Vec<ProcessSpec>, cfg: CoreConfig) -> Self {
        let entries = specs
            .into_iter()
            .map(|spec| Entry {
                spec,
                current: None,
                candidate: None,
                leaving: Vec::new(),
                rest: Rest::NotStarted,
                tracker: RestartTracker::new(),
                restarts: 0,
                last_exit: None,
                message: None,
                swap: None,
            })
            .collect();
        Self {
            cfg,
            entries,
            global: Global::Idle,
            next_id: 1,
            out: Vec::new(),
            outcome: None,
            unknown_events: 0,
        }
    }

    /// Starts the launch: the first entry is spawned at the next [`Engine::poll`], each
    /// following one once its predecessor is ready. Does nothing if already launched.
    pub fn launch(&mut self, now: Instant) {
        if self.global != Global::Idle {
            return;
        }
        if self.entries.is_empty() {
            self.global = Global::Up;
            self.out.push(Action::Notify(Notice::LaunchComplete));
            return;
        }
        self.global = Global::Launching { index: 0 };
        self.start_instance(0, Role::Current, now);
    }

    /// Begins the ordered shutdown: stops entries one at a time, last started first
    /// (SIGTERM, SIGKILL after the entry's stop timeout). Idempotent.
    pub fn shutdown(&mut self, now: Instant) {
        if matches!(self.global, Global::ShuttingDown { .. } | Global::Done) {
            return;
        }
        if self.outcome.is_none() {
            self.outcome = Some(Outcome::Stopped);
        }
        self.out.push(Action::Notify(Notice::ShutdownStarted));
        for i in 0..self.entries.len() {
            let e = &mut self.entries[i];
            if matches!(e.rest, Rest::Backoff { .. } | Rest::NotStarted) {
                e.rest = Rest::Stopped;
            }
            if let Some(sw) = &e.swap {
                if !sw.promoted {
                    let name = e.spec.name.clone();
                    e.swap = None;
                    self.out.push(Action::Notify(Notice::SwapFailed {
                        name,
                        reason: "the supervisor is shutting down".into(),
                    }));
                }
            }
        }
        self.global = Global::ShuttingDown {
            index: self.entries.len().checked_sub(1),
        };
        self.advance_shutdown(now);
    }

    /// Requests a make-before-break swap of entry `name`: a new instance (with `program` and
    /// `args` if given, else the entry's current ones) is started; once it is ready the old
    /// instance is stopped. Completion or failure is reported as [`Notice::SwapCompleted`] or
    /// [`Notice::SwapFailed`]. On success the entry keeps the new program and arguments for
    /// later restarts.
    ///
    /// # Errors
    /// [`SwapError`] if the swap cannot begin (the state is unchanged then).
    pub fn swap(
        &mut self,
        name: &str,
        program: Option<Program>,
        args: Option<Vec<String>>,
        now: Instant,
    ) -> Result<(), SwapError> {
        match self.global {
            Global::Up => {}
            Global::Idle | Global::Launching { .. } => return Err(SwapError::NotLaunched),
            Global::ShuttingDown { .. } | Global::Done => return Err(SwapError::ShuttingDown),
        }
        let i = self
            .index_of(name)
            .ok_or_else(|| SwapError::UnknownProcess(name.to_owned()))?;
        let e = &mut self.entries[i];
        if e.swap.is_some() {
            return Err(SwapError::Busy(name.to_owned()));
        }
        let program = program.unwrap_or_else(|| e.spec.program.clone());
        let args = args.unwrap_or_else(|| e.spec.args.clone());
        let prev_rest = e.rest;
        if e.current.is_none() {
            // Nothing running (backing off, stopped or failed): the swap simply starts it.
            e.rest = Rest::Stopped;
        }
        e.swap = Some(PendingSwap {
            program,
            args,
            old_pid: e.current.as_ref().and_then(|c| c.pid),
            prev_rest,
            promoted: false,
        });
        self.start_instance(i, Role::Candidate, now);
        Ok(())
    }

    /// The shell spawned `instance` as `pid`.
    pub fn on_spawned(&mut self, instance: InstanceId, pid: u32, now: Instant) {
        let Some((i, role)) = self.locate(|x| x.id == instance) else {
            self.unknown_events += 1;
            return;
        };
        let e = &mut self.entries[i];
        let readiness = e.spec.readiness;
        let ready_timeout = e.spec.ready_timeout;
        let name = e.spec.name.clone();
        let Some(inst) = e.get_mut(role) else { return };
        inst.pid = Some(pid);
        let stopping = matches!(inst.phase, Phase::Stopping { .. });
        if !stopping {
            inst.phase = Phase::Starting {
                deadline: inst.spawned_at + ready_timeout,
            };
        }
        self.out.push(Action::Notify(Notice::Started { name, pid }));
        if stopping {
            // Stopped before its PID was known (a shutdown while it was being spawned).
            self.out.push(Action::Signal {
                pid,
                signal: Signal::Term,
            });
        } else if readiness == Readiness::OnSpawn {
            self.became_ready(i, role, now);
        }
    }

    /// The shell could not spawn `instance` (for example the executable does not exist).
    pub fn on_spawn_failed(&mut self, instance: InstanceId, reason: &str, now: Instant) {
        let Some((i, role)) = self.locate(|x| x.id == instance) else {
            self.unknown_events += 1;
            return;
        };
        let Some(inst) = self.entries[i].take(role) else {
            return;
        };
        let reason = format!("cannot start: {reason}");
        self.instance_gone(i, role, inst, None, reason, now);
    }

    /// The child `pid` exited (reaped by the shell).
    pub fn on_exit(&mut self, pid: u32, exit: Exit, now: Instant) {
        self.on_exit_with_reason(pid, exit, None, now);
    }

    /// As [`Engine::on_exit`], with the reason the process gave for its failure (its last
    /// error), which every message about the exit then carries: `exit status 1: <reason>`.
    pub fn on_exit_with_reason(
        &mut self,
        pid: u32,
        exit: Exit,
        reason: Option<&str>,
        now: Instant,
    ) {
        let Some((i, role)) = self.locate(|x| x.pid == Some(pid)) else {
            self.unknown_events += 1;
            return;
        };
        let Some(inst) = self.entries[i].take(role) else {
            return;
        };
        self.entries[i].last_exit = Some(exit);
        let text = match reason {
            Some(r) => format!("{exit}: {r}"),
            None => exit.to_string(),
        };
        self.instance_gone(i, role, inst, Some(exit), text, now);
    }

    /// A heartbeat from `pid` arrived.
    pub fn on_heartbeat(&mut self, pid: u32, beat: Beat, now: Instant) {
        let Some((i, role)) = self.locate(|x| x.pid == Some(pid)) else {
            self.unknown_events += 1;
            return;
        };
        let e = &mut self.entries[i];
        let readiness = e.spec.readiness;
        let Some(inst) = e.get_mut(role) else { return };
        inst.last_beat = Some(now);
        inst.reported = Some(beat.state);
        match &mut inst.rate {
            Some(r) => r.update(beat.seq, now),
            None => {
                inst.rate = Some(BeatRate {
                    last_seq: beat.seq,
                    last_at: now,
                    hz: None,
                });
            }
        }
        let becomes_ready = readiness == Readiness::Heartbeat
            && matches!(inst.phase, Phase::Starting { .. })
            && matches!(beat.state, BeatState::Ready | BeatState::Degraded);
        if becomes_ready {
            self.became_ready(i, role, now);
        }
    }

    /// Runs the timers (ready timeouts, liveness, back-off, stop timeouts, stable period) at
    /// `now` and returns every action due, including those caused by earlier events.
    pub fn poll(&mut self, now: Instant) -> Vec<Action> {
        for i in 0..self.entries.len() {
            self.poll_entry(i, now);
        }
        if let Global::ShuttingDown { .. } = self.global {
            self.advance_shutdown(now);
        }
        std::mem::take(&mut self.out)
    }

    /// The earliest time at which [`Engine::poll`] has timer work to do.
    pub fn next_deadline(&self) -> Option<Instant> {
        let mut next: Option<Instant> = None;
        let mut consider = |t: Instant| next = Some(next.map_or(t, |n: Instant| n.min(t)));
        for e in &self.entries {
            if let Rest::Backoff { until } = e.rest {
                if e.current.is_none() {
                    consider(until);
                }
            }
            for inst in e.live() {
                match inst.phase {
                    Phase::Spawning => {}
                    Phase::Starting { deadline } => consider(deadline),
                    Phase::Ready { since } => {
                        consider(since + self.cfg.stable_after);
                        if let Some(t) = self.liveness_deadline(e, inst) {
                            consider(t);
                        }
                    }
                    Phase::Running => {
                        if let Some(t) = self.liveness_deadline(e, inst) {
                            consider(t);
                        }
                    }
                    Phase::Stopping { kill_at } => {
                        if let Some(t) = kill_at {
                            consider(t);
                        }
                    }
                }
            }
        }
        next
    }

    /// Phase of the whole set.
    pub fn phase(&self) -> SupervisorPhase {
        match self.global {
            Global::Idle => SupervisorPhase::Idle,
            Global::Launching { .. } => SupervisorPhase::Launching,
            Global::Up => SupervisorPhase::Up,
            Global::ShuttingDown { .. } => SupervisorPhase::Stopping,
            Global::Done => SupervisorPhase::Stopped,
        }
    }

    /// Whether every process has exited after a shutdown.
    pub fn is_finished(&self) -> bool {
        self.global == Global::Done
    }

    /// Whether the whole manifest has been launched and the supervisor is not shutting down.
    pub fn is_up(&self) -> bool {
        self.global == Global::Up
    }

    /// How supervision ended (or is ending): set when the shutdown begins.
    pub fn outcome(&self) -> Option<&Outcome> {
        self.outcome.as_ref()
    }

    /// Events that named an unknown PID or instance (late heartbeats of reaped children,
    /// foreign heartbeats on the same service).
    pub fn unknown_events(&self) -> u64 {
        self.unknown_events
    }

    /// PIDs of every live instance the engine knows of.
    pub fn live_pids(&self) -> Vec<u32> {
        self.entries
            .iter()
            .flat_map(|e| e.live().filter_map(|x| x.pid))
            .collect()
    }

    /// Status of every entry, in start order.
    pub fn status(&self, now: Instant) -> Vec<EntryStatus> {
        self.entries
            .iter()
            .map(|e| {
                let shown = e.current.as_ref().or(e.candidate.as_ref());
                let state = match shown {
                    Some(inst) => match inst.phase {
                        Phase::Spawning | Phase::Starting { .. } => ProcessState::Starting,
                        Phase::Ready { .. } => ProcessState::Ready,
                        Phase::Running => ProcessState::Running,
                        Phase::Stopping { .. } => ProcessState::Stopping,
                    },
                    None => match e.rest {
                        Rest::Backoff { until } => ProcessState::Backoff { until },
                        Rest::NotStarted | Rest::Stopped => ProcessState::Stopped,
                        Rest::Failed => ProcessState::Failed,
                    },
                };
                EntryStatus {
                    name: e.spec.name.clone(),
                    pid: shown.and_then(|x| x.pid),
                    state,
                    restarts: e.restarts,
                    uptime: shown.map(|x| now.saturating_duration_since(x.spawned_at)),
                    heartbeat_age: shown
                        .and_then(|x| x.last_beat)
                        .map(|t| now.saturating_duration_since(t)),
                    heartbeat_hz: shown.and_then(|x| x.rate).and_then(|r| r.hz),
                    reported: shown.and_then(|x| x.reported),
                    last_exit: e.last_exit,
                    swap_pid: e
                        .current
                        .as_ref()
                        .and(e.candidate.as_ref())
                        .and_then(|c| c.pid),
                    program: e.spec.program.clone(),
                    message: e.message.clone(),
                }
            })
            .collect()
    }

    // ----------------------------------------------------------------------------------

    fn index_of(&self, name: &str) -> Option<usize> {
        self.entries.iter().position(|e| e.spec.name == name)
    }

    fn locate(&self, pred: impl Fn(&Instance) -> bool) -> Option<(usize, Role)> {
        self.entries
            .iter()
            .enumerate()
            .find_map(|(i, e)| e.find(&pred).map(|r| (i, r)))
    }

    fn start_instance(&mut self, i: usize, role: Role, now: Instant) {
        let id = InstanceId(self.next_id);
        self.next_id += 1;
        let e = &mut self.entries[i];
        let (program, args, replaces) = match (role, &e.swap) {
            (Role::Candidate, Some(sw)) => (sw.program.clone(), sw.args.clone(), sw.old_pid),
            _ => (e.spec.program.clone(), e.spec.args.clone(), None),
        };
        let inst = Instance {
            id,
            pid: None,
            phase: Phase::Spawning,
            spawned_at: now,
            last_beat: None,
            reported: None,
            rate: None,
            stop: None,
        };
        match role {
            Role::Candidate => e.candidate = Some(inst),
            _ => e.current = Some(inst),
        }
        self.out.push(Action::Spawn {
            instance: id,
            name: e.spec.name.clone(),
            program,
            args,
            hexapod_args: e.spec.hexapod_args,
            replaces,
        });
    }

    fn became_ready(&mut self, i: usize, role: Role, now: Instant) {
        let e = &mut self.entries[i];
        let name = e.spec.name.clone();
        let Some(inst) = e.get_mut(role) else { return };
        inst.phase = Phase::Ready { since: now };
        // Liveness counts from readiness, whether or not a heartbeat made it ready.
        inst.last_beat.get_or_insert(now);
        let pid = inst.pid.unwrap_or(0);
        let after = now.saturating_duration_since(inst.spawned_at);
        e.message = None;
        self.out
            .push(Action::Notify(Notice::Ready { name, pid, after }));

        if role == Role::Candidate {
            self.promote(i, now);
        }
        if self.global == (Global::Launching { index: i }) && role == Role::Current {
            let next = i + 1;
            if next == self.entries.len() {
                self.global = Global::Up;
                self.out.push(Action::Notify(Notice::LaunchComplete));
            } else {
                self.global = Global::Launching { index: next };
                self.start_instance(next, Role::Current, now);
            }
        }
    }

    /// Swap: the candidate is ready; it becomes current and the old current is stopped.
    fn promote(&mut self, i: usize, now: Instant) {
        let e = &mut self.entries[i];
        let (Some(new), Some(sw)) = (e.candidate.take(), e.swap.as_mut()) else {
            return;
        };
        let new_pid = new.pid.unwrap_or(0);
        let old = e.current.replace(new);
        e.spec.program = sw.program.clone();
        e.spec.args = sw.args.clone();
        e.tracker.reset_backoff();
        e.rest = Rest::Stopped;
        match old {
            Some(mut old) => {
                sw.promoted = true;
                stop_instance(
                    &mut old,
                    StopCause::Retire,
                    e.spec.stop_timeout,
                    now,
                    &mut self.out,
                );
                e.leaving.push(old);
            }
            None => {
                let old_pid = sw.old_pid;
                let name = e.spec.name.clone();
                e.swap = None;
                self.out.push(Action::Notify(Notice::SwapCompleted {
                    name,
                    old_pid,
                    new_pid,
                }));
            }
        }
    }

    /// Book-keeping after an instance is gone (exited, or its spawn failed: `exit` is `None`).
    fn instance_gone(
        &mut self,
        i: usize,
        role: Role,
        inst: Instance,
        exit: Option<Exit>,
        what: String,
        now: Instant,
    ) {
        let name = self.entries[i].spec.name.clone();
        // An exit after the engine asked for it (stop, swap, ready timeout, hung) is no news.
        let expected = inst.stop.is_some();
        if let (Some(exit), Some(pid), false) = (exit, inst.pid, expected) {
            self.out.push(Action::Notify(Notice::Exited {
                name: name.clone(),
                pid,
                exit,
            }));
        }
        let failed = match (&inst.stop, exit) {
            (Some(StopCause::ReadyTimeout | StopCause::Hung), _) => true,
            (_, Some(x)) => !x.success(),
            (_, None) => true,
        };
        let reason = match inst.stop {
            Some(StopCause::ReadyTimeout) => format!("not ready in time ({what})"),
            Some(StopCause::Hung) => format!("heartbeats stopped ({what})"),
            _ => what,
        };
        let shutting_down = matches!(self.global, Global::ShuttingDown { .. } | Global::Done);

        match role {
            Role::Leaving(_) => self.leaving_gone(i, &inst),
            Role::Candidate => self.candidate_gone(i, inst, reason, now),
            Role::Current if shutting_down || inst.stop == Some(StopCause::Shutdown) => {
                let e = &mut self.entries[i];
                if e.rest != Rest::Failed {
                    e.rest = Rest::Stopped;
                }
            }
            Role::Current if self.global == (Global::Launching { index: i }) => {
                // The process being launched died before it was ready.
                self.entries[i].rest = Rest::Failed;
                self.entries[i].message = Some(reason.clone());
                self.fail_launch(name, reason, now);
            }
            Role::Current if self.entries[i].candidate.is_some() => {
                // The old instance died during a swap: the candidate takes over once ready.
                let e = &mut self.entries[i];
                e.message = Some(format!("{reason} during a swap"));
                e.rest = Rest::Stopped;
            }
            Role::Current => self.decide_restart(i, failed, reason, now),
        }
        if let Global::ShuttingDown { .. } = self.global {
            self.advance_shutdown(now);
        }
    }

    fn candidate_gone(&mut self, i: usize, inst: Instance, reason: String, now: Instant) {
        let e = &mut self.entries[i];
        // A swap cancelled by the shutdown has been reported already.
        let Some(sw) = e.swap.take() else { return };
        let reason = match inst.stop {
            Some(StopCause::Abort(r)) => r,
            _ => format!("the new instance failed before it was ready: {reason}"),
        };
        e.message = Some(format!("swap failed: {reason}"));
        self.out.push(Action::Notify(Notice::SwapFailed {
            name: e.spec.name.clone(),
            reason,
        }));
        if e.current.is_some() {
            return;
        }
        if sw.old_pid.is_some() {
            // The old instance died during the swap and the new one failed too.
            self.decide_restart(i, true, "the swap failed".into(), now);
        } else {
            // Nothing was running before the swap: return to that state.
            e.rest = match sw.prev_rest {
                Rest::Backoff { .. } => Rest::Backoff { until: now },
                Rest::Failed => Rest::Failed,
                Rest::NotStarted | Rest::Stopped => Rest::Stopped,
            };
        }
    }

    fn leaving_gone(&mut self, i: usize, inst: &Instance) {
        let e = &mut self.entries[i];
        if inst.stop != Some(StopCause::Retire) {
            return;
        }
        if let Some(sw) = e.swap.take() {
            let new_pid = e.current.as_ref().and_then(|c| c.pid).unwrap_or(0);
            self.out.push(Action::Notify(Notice::SwapCompleted {
                name: e.spec.name.clone(),
                old_pid: sw.old_pid,
                new_pid,
            }));
        }
    }

    fn decide_restart(&mut self, i: usize, failed: bool, reason: String, now: Instant) {
        let e = &mut self.entries[i];
        let name = e.spec.name.clone();
        match e.tracker.on_exit(&e.spec.restart, failed, now) {
            Decision::Restart { delay } => {
                e.restarts = e.restarts.saturating_add(1);
                e.rest = Rest::Backoff { until: now + delay };
                e.message = Some(format!("restarting after {reason}"));
                self.out.push(Action::Notify(Notice::Restarting {
                    name,
                    delay,
                    restarts: e.restarts,
                }));
            }
            Decision::Stop => {
                e.rest = Rest::Stopped;
                e.message = Some(format!("{reason}; not restarted (policy)"));
            }
            Decision::GiveUp => {
                e.rest = Rest::Failed;
                let reason = format!("{reason}; the restart policy does not restart it");
                e.message = Some(reason.clone());
                self.out
                    .push(Action::Notify(Notice::GaveUp { name, reason }));
            }
            Decision::RateLimited { restarts_in_window } => {
                e.rest = Rest::Failed;
                let reason = format!(
                    "{reason}; {restarts_in_window} restarts within 60 s reached the limit of {}",
                    e.spec.restart.max_restarts_per_minute
                );
                e.message = Some(reason.clone());
                self.out
                    .push(Action::Notify(Notice::GaveUp { name, reason }));
            }
        }
    }

    fn fail_launch(&mut self, name: String, reason: String, now: Instant) {
        self.outcome = Some(Outcome::LaunchFailed {
            name: name.clone(),
            reason: reason.clone(),
        });
        self.out
            .push(Action::Notify(Notice::LaunchFailed { name, reason }));
        self.shutdown(now);
    }

    fn liveness_deadline(&self, e: &Entry, inst: &Instance) -> Option<Instant> {
        if e.spec.readiness != Readiness::Heartbeat {
            return None;
        }
        let limit = e.spec.liveness_timeout?;
        inst.last_beat.map(|t| t + limit)
    }

    fn poll_entry(&mut self, i: usize, now: Instant) {
        let running = matches!(self.global, Global::Launching { .. } | Global::Up);
        let e = &mut self.entries[i];
        // Back-off expiry: clean up what the dead instance left behind, start a new one.
        if let Rest::Backoff { until } = e.rest {
            if running && e.current.is_none() && e.candidate.is_none() && until <= now {
                self.out.push(Action::CleanupDeadNodes);
                e.rest = Rest::Stopped;
                self.start_instance(i, Role::Current, now);
            }
        }
        // Stop timeouts of every live instance.
        for inst in self.entries[i].live_mut() {
            if let Phase::Stopping {
                kill_at: Some(kill_at),
            } = inst.phase
            {
                if kill_at <= now {
                    inst.phase = Phase::Stopping { kill_at: None };
                    if let Some(pid) = inst.pid {
                        self.out.push(Action::Signal {
                            pid,
                            signal: Signal::Kill,
                        });
                    }
                }
            }
        }
        for role in [Role::Current, Role::Candidate] {
            self.poll_instance(i, role, now);
        }
    }

    fn poll_instance(&mut self, i: usize, role: Role, now: Instant) {
        let stable_after = self.cfg.stable_after;
        let e = &self.entries[i];
        let Some(inst) = e.get(role) else { return };
        let liveness = self.liveness_deadline(e, inst);
        let name = e.spec.name.clone();
        let stop_timeout = e.spec.stop_timeout;
        let ready_timeout = e.spec.ready_timeout;
        let pid = inst.pid;
        let last_beat = inst.last_beat;
        match inst.phase {
            Phase::Starting { deadline } if deadline <= now => {
                self.out.push(Action::Notify(Notice::ReadyTimeout {
                    name: name.clone(),
                    pid,
                }));
                let reason = format!("not ready within {} ms", ready_timeout.as_millis());
                let cause = match role {
                    Role::Candidate => StopCause::Abort(format!("the new instance was {reason}")),
                    _ => StopCause::ReadyTimeout,
                };
                let launching = self.global == (Global::Launching { index: i });
                let e = &mut self.entries[i];
                if let Some(inst) = e.get_mut(role) {
                    stop_instance(inst, cause, stop_timeout, now, &mut self.out);
                }
                if launching && role == Role::Current {
                    e.message = Some(reason.clone());
                    e.rest = Rest::Failed;
                    self.fail_launch(name, reason, now);
                }
            }
            Phase::Ready { .. } | Phase::Running if liveness.is_some_and(|t| t <= now) => {
                let silent_for =
                    last_beat.map_or(Duration::ZERO, |t| now.saturating_duration_since(t));
                self.out.push(Action::Notify(Notice::Hung {
                    name,
                    pid: pid.unwrap_or(0),
                    silent_for,
                }));
                let e = &mut self.entries[i];
                e.message = Some(format!(
                    "no heartbeat for {} ms: killed",
                    silent_for.as_millis()
                ));
                if let Some(inst) = e.get_mut(role) {
                    inst.stop = Some(StopCause::Hung);
                    inst.phase = Phase::Stopping { kill_at: None };
                }
                if let Some(pid) = pid {
                    self.out.push(Action::Signal {
                        pid,
                        signal: Signal::Kill,
                    });
                }
            }
            Phase::Ready { since } if since + stable_after <= now => {
                let e = &mut self.entries[i];
                e.tracker.reset_backoff();
                if let Some(inst) = e.get_mut(role) {
                    inst.phase = Phase::Running;
                }
            }
            _ => {}
        }
    }

    fn advance_shutdown(&mut self, now: Instant) {
        while let Global::ShuttingDown { index } = self.global {
            let Some(i) = index else {
                self.global = Global::Done;
                self.out.push(Action::Notify(Notice::AllStopped));
                return;
            };
            let e = &mut self.entries[i];
            if e.has_live() {
                let stop_timeout = e.spec.stop_timeout;
                for inst in e.live_mut() {
                    if !matches!(inst.phase, Phase::Stopping { .. }) {
                        stop_instance(inst, StopCause::Shutdown, stop_timeout, now, &mut self.out);
                    }
                }
                return;
            }
            self.global = Global::ShuttingDown {
                index: i.checked_sub(1),
            };
        }
    }
}

/// Sends SIGTERM (if the PID is known yet) and arms the SIGKILL timer.
fn stop_instance(
    inst: &mut Instance,
    cause: StopCause,
    stop_timeout: Duration,
    now: Instant,
    out: &mut Vec<Action>,
) {
    inst.stop = Some(cause);
    inst.phase = Phase::Stopping {
        kill_at: Some(now + stop_timeout),
    };
    if let Some(pid) = inst.pid {
        out.push(Action::Signal {
            pid,
            signal: Signal::Term,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{RestartKind, RestartPolicy};

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn spec(name: &str) -> ProcessSpec {
        let mut s = ProcessSpec::new(name, vec!["proc".into(), name.into()]);
        s.restart = RestartPolicy {
            kind: RestartKind::Always,
            backoff_initial: ms(100),
            backoff_max: ms(1000),
            max_restarts_per_minute: 5,
        };
        s.ready_timeout = ms(500);
        // Liveness is tested on its own; elsewhere time advances without heartbeats.
        s.liveness_timeout = None;
        s.stop_timeout = ms(200);
        s
    }

    /// The engine with a hand-advanced clock and a fake shell that hands out PIDs.
    struct Sim {
        engine: Engine,
        t0: Instant,
        now: Instant,
        next_pid: u32,
        /// (name, pid, program, args) of every spawn performed.
        spawns: Vec<(String, u32, Program, Vec<String>)>,
        signals: Vec<(u32, Signal)>,
        notices: Vec<Notice>,
        cleanups: usize,
        fail_spawn: bool,
    }

    impl Sim {
        fn new(specs: Vec<ProcessSpec>) -> Self {
            let t0 = Instant::now();
            Self {
                engine: Engine::new(
                    specs,
                    CoreConfig {
                        stable_after: ms(1000),
                    },
                ),
                t0,
                now: t0,
                next_pid: 100,
                spawns: Vec::new(),
                signals: Vec::new(),
                notices: Vec::new(),
                cleanups: 0,
                fail_spawn: false,
            }
        }

        fn at(&mut self, t_ms: u64) {
            self.now = self.t0 + ms(t_ms);
            self.pump();
        }

        /// Polls and performs actions until the engine is quiet.
        fn pump(&mut self) {
            loop {
                let actions = self.engine.poll(self.now);
                if actions.is_empty() {
                    break;
                }
                for a in actions {
                    match a {
                        Action::Spawn {
                            instance,
                            name,
                            program,
                            args,
                            ..
                        } => {
                            if self.fail_spawn {
                                self.engine
                                    .on_spawn_failed(instance, "no such file", self.now);
                            } else {
                                let pid = self.next_pid;
                                self.next_pid += 1;
                                self.spawns.push((name, pid, program, args));
                                self.engine.on_spawned(instance, pid, self.now);
                            }
                        }
                        Action::Signal { pid, signal } => self.signals.push((pid, signal)),
                        Action::CleanupDeadNodes => self.cleanups += 1,
                        Action::Notify(n) => self.notices.push(n),
                    }
                }
            }
        }

        fn launch(&mut self) {
            self.engine.launch(self.now);
            self.pump();
        }

        fn pid_of(&self, name: &str) -> u32 {
            self.spawns
                .iter()
                .rev()
                .find(|s| s.0 == name)
                .map(|s| s.1)
                .expect("spawned")
        }

        fn ready(&mut self, pid: u32) {
            self.beat(pid, BeatState::Ready, 1);
        }

        fn beat(&mut self, pid: u32, state: BeatState, seq: u64) {
            self.engine.on_heartbeat(pid, Beat { state, seq }, self.now);
            self.pump();
        }

        fn exit(&mut self, pid: u32, exit: Exit) {
            self.engine.on_exit(pid, exit, self.now);
            self.pump();
        }

        fn state(&self, name: &str) -> ProcessState {
            self.status(name).state
        }

        fn status(&self, name: &str) -> EntryStatus {
            self.engine
                .status(self.now)
                .into_iter()
                .find(|s| s.name == name)
                .expect("entry")
        }

        fn spawned_names(&self) -> Vec<&str> {
            self.spawns.iter().map(|s| s.0.as_str()).collect()
        }

        fn has(&self, pred: impl Fn(&Notice) -> bool) -> bool {
            self.notices.iter().any(pred)
        }

        /// Launches a, b, c and makes each ready.
        fn up3() -> Self {
            let mut s = Sim::new(vec![spec("a"), spec("b"), spec("c")]);
            s.launch();
            for n in ["a", "b", "c"] {
                let pid = s.pid_of(n);
                s.ready(pid);
            }
            assert!(s.engine.is_up());
            s
        }
    }

    #[test]
    fn launch_waits_for_each_ready_in_order() {
        let mut s = Sim::new(vec![spec("a"), spec("b"), spec("c")]);
        s.launch();
        assert_eq!(s.spawned_names(), ["a"]);
        // A heartbeat that is not "ready" does not advance the launch.
        s.beat(100, BeatState::Starting, 1);
        s.at(100);
        assert_eq!(s.spawned_names(), ["a"]);
        assert_eq!(s.state("a"), ProcessState::Starting);
        assert_eq!(s.state("b"), ProcessState::Stopped);
        s.ready(100);
        assert_eq!(s.spawned_names(), ["a", "b"]);
        assert_eq!(s.state("a"), ProcessState::Ready);
        s.at(200);
        s.ready(101);
        assert_eq!(s.spawned_names(), ["a", "b", "c"]);
        assert!(!s.engine.is_up());
        s.ready(102);
        assert!(s.engine.is_up());
        assert!(s.has(|n| *n == Notice::LaunchComplete));
        // Spawns carry the manifest's program and arguments.
        assert_eq!(s.spawns[1].2, Program::OwnExecutable);
        assert_eq!(s.spawns[1].3, ["proc", "b"]);
    }

    #[test]
    fn ready_timeout_fails_the_launch_and_stops_in_reverse() {
        let mut s = Sim::new(vec![spec("a"), spec("b"), spec("c")]);
        s.launch();
        s.ready(100);
        // b never reports ready: its deadline is 500 ms after its spawn at t = 0.
        s.at(499);
        assert!(s.signals.is_empty());
        s.at(500);
        assert!(s.has(|n| matches!(n, Notice::ReadyTimeout { name, .. } if name == "b")));
        assert_eq!(
            s.engine.outcome(),
            Some(&Outcome::LaunchFailed {
                name: "b".into(),
                reason: "not ready within 500 ms".into()
            })
        );
        // c is never started; b is stopped first, a only after b is gone.
        assert_eq!(s.spawned_names(), ["a", "b"]);
        assert_eq!(s.signals, [(101, Signal::Term)]);
        s.exit(101, Exit::Signal(15));
        assert_eq!(s.signals, [(101, Signal::Term), (100, Signal::Term)]);
        s.exit(100, Exit::Code(0));
        assert!(s.engine.is_finished());
        assert_eq!(s.state("b"), ProcessState::Failed);
        assert_eq!(s.state("a"), ProcessState::Stopped);
        assert_eq!(s.state("c"), ProcessState::Stopped);
    }

    #[test]
    fn exit_before_ready_fails_the_launch() {
        let mut s = Sim::new(vec![spec("a"), spec("b")]);
        s.launch();
        s.exit(100, Exit::Code(3));
        assert!(matches!(
            s.engine.outcome(),
            Some(Outcome::LaunchFailed { name, reason }) if name == "a" && reason == "exit status 3"
        ));
        assert!(s.engine.is_finished());
        assert_eq!(s.spawned_names(), ["a"]);
        assert_eq!(s.cleanups, 0);
    }

    #[test]
    fn spawn_failure_fails_the_launch() {
        let mut s = Sim::new(vec![spec("a")]);
        s.fail_spawn = true;
        s.launch();
        assert!(matches!(
            s.engine.outcome(),
            Some(Outcome::LaunchFailed { reason, .. }) if reason == "cannot start: no such file"
        ));
        assert!(s.engine.is_finished());
    }

    #[test]
    fn crash_restarts_with_exponential_backoff_and_cleanup() {
        let mut s = Sim::up3();
        let mut pid = s.pid_of("b");
        for (k, delay) in [100u64, 200, 400, 800, 1000].into_iter().enumerate() {
            let t = s.now.duration_since(s.t0).as_millis() as u64;
            s.exit(pid, Exit::Signal(9));
            assert_eq!(
                s.state("b"),
                ProcessState::Backoff {
                    until: s.t0 + ms(t + delay)
                },
                "crash {k}"
            );
            assert_eq!(s.engine.next_deadline(), Some(s.t0 + ms(t + delay)));
            s.at(t + delay - 1);
            assert_eq!(s.pid_of("b"), pid, "no restart before the back-off ends");
            s.at(t + delay);
            assert_ne!(s.pid_of("b"), pid);
            pid = s.pid_of("b");
            assert_eq!(s.cleanups, k + 1, "dead nodes cleaned before each restart");
            assert_eq!(s.status("b").restarts, k as u32 + 1);
            // Ready again, but crashes before the stable period ends.
            s.ready(pid);
            s.at(t + delay + 100);
        }
        // Other processes were never touched.
        assert!(s.signals.is_empty());
        assert_eq!(s.spawned_names().iter().filter(|n| **n == "a").count(), 1);
    }

    #[test]
    fn stable_run_resets_the_backoff() {
        let mut s = Sim::up3();
        let pid = s.pid_of("a");
        s.exit(pid, Exit::Code(1));
        s.at(100);
        let pid = s.pid_of("a");
        s.ready(pid);
        s.exit(pid, Exit::Code(1));
        assert_eq!(
            s.state("a"),
            ProcessState::Backoff {
                until: s.t0 + ms(300)
            }
        );
        s.at(300);
        let pid = s.pid_of("a");
        s.ready(pid);
        // Keep it alive with heartbeats for longer than the stable period.
        for k in 1..=6 {
            s.at(300 + k * 200);
            s.beat(pid, BeatState::Ready, k + 1);
        }
        assert_eq!(s.state("a"), ProcessState::Running);
        s.exit(pid, Exit::Code(1));
        assert_eq!(
            s.state("a"),
            ProcessState::Backoff {
                until: s.t0 + ms(1500 + 100)
            }
        );
    }

    #[test]
    fn restart_rate_limit_gives_up() {
        let mut s = Sim::up3();
        let mut t = 0;
        for _ in 0..5 {
            let pid = s.pid_of("c");
            s.exit(pid, Exit::Signal(11));
            t += 1000;
            s.at(t);
            let pid = s.pid_of("c");
            s.ready(pid);
        }
        let pid = s.pid_of("c");
        s.exit(pid, Exit::Signal(11));
        assert_eq!(s.state("c"), ProcessState::Failed);
        assert!(s.has(|n| matches!(n, Notice::GaveUp { name, reason }
            if name == "c" && reason.contains("5 restarts within 60 s"))));
        // Nothing is scheduled for c any more; the others keep running.
        s.at(t + 60_000);
        assert_eq!(s.spawned_names().iter().filter(|n| **n == "c").count(), 6);
        assert_eq!(s.state("a"), ProcessState::Running);
    }

    #[test]
    fn on_failure_policy_leaves_a_clean_exit_stopped() {
        let mut a = spec("a");
        a.restart.kind = RestartKind::OnFailure;
        let mut b = spec("b");
        b.restart.kind = RestartKind::Never;
        let mut s = Sim::new(vec![a, b]);
        s.launch();
        s.ready(100);
        s.ready(101);
        s.exit(100, Exit::Code(0));
        assert_eq!(s.state("a"), ProcessState::Stopped);
        s.exit(101, Exit::Code(2));
        assert_eq!(s.state("b"), ProcessState::Failed);
        s.at(10_000);
        assert_eq!(s.spawns.len(), 2);
        assert_eq!(s.status("b").last_exit, Some(Exit::Code(2)));
    }

    #[test]
    fn silent_process_is_killed_and_restarted() {
        let specs = ["a", "b", "c"].map(|n| ProcessSpec {
            liveness_timeout: Some(ms(300)),
            ..spec(n)
        });
        let mut s = Sim::new(specs.to_vec());
        s.launch();
        for pid in [100, 101, 102] {
            s.ready(pid);
        }
        let b = s.pid_of("b");
        // Heartbeats keep b alive...
        for k in 1..=5 {
            s.at(k * 200);
            for pid in [100, 101, 102] {
                s.beat(pid, BeatState::Ready, k + 1);
            }
        }
        assert!(s.signals.is_empty());
        // ...until they stop: 300 ms after the last one it is hung.
        for k in 6..=7 {
            s.at(k * 150);
            s.beat(100, BeatState::Ready, k);
            s.beat(102, BeatState::Ready, k);
        }
        s.at(1000 + 300);
        assert_eq!(s.signals, [(b, Signal::Kill)]);
        assert!(s.has(|n| matches!(n, Notice::Hung { name, .. } if name == "b")));
        assert_eq!(s.state("b"), ProcessState::Stopping);
        s.exit(b, Exit::Signal(9));
        assert!(matches!(s.state("b"), ProcessState::Backoff { .. }));
        assert!(s
            .status("b")
            .message
            .unwrap()
            .contains("heartbeats stopped"));
    }

    #[test]
    fn degraded_heartbeats_keep_a_process_alive() {
        let a = ProcessSpec {
            liveness_timeout: Some(ms(300)),
            ..spec("a")
        };
        let mut s = Sim::new(vec![a]);
        s.launch();
        s.beat(100, BeatState::Degraded, 1);
        assert!(s.engine.is_up());
        for k in 1..=10 {
            s.at(k * 250);
            s.beat(100, BeatState::Degraded, k + 1);
        }
        assert!(s.signals.is_empty());
        let st = s.status("a");
        assert_eq!(st.reported, Some(BeatState::Degraded));
        assert!((st.heartbeat_hz.unwrap() - 4.0).abs() < 1e-9);
    }

    #[test]
    fn shutdown_stops_in_reverse_order_with_kill_after_timeout() {
        let mut s = Sim::up3();
        s.engine.shutdown(s.now);
        s.pump();
        assert_eq!(s.signals, [(102, Signal::Term)]);
        s.exit(102, Exit::Code(0));
        assert_eq!(s.signals, [(102, Signal::Term), (101, Signal::Term)]);
        // b ignores SIGTERM: SIGKILL after its 200 ms stop timeout, a still untouched.
        s.at(199);
        assert_eq!(s.signals.len(), 2);
        s.at(200);
        assert_eq!(s.signals[2], (101, Signal::Kill));
        s.exit(101, Exit::Signal(9));
        assert_eq!(s.signals[3], (100, Signal::Term));
        assert!(!s.engine.is_finished());
        s.exit(100, Exit::Code(0));
        assert!(s.engine.is_finished());
        assert!(s.has(|n| *n == Notice::AllStopped));
        assert_eq!(s.engine.outcome(), Some(&Outcome::Stopped));
        // No restarts during shutdown, and nothing is left.
        assert_eq!(s.spawns.len(), 3);
        assert!(s.engine.live_pids().is_empty());
        assert!(!s.has(|n| matches!(n, Notice::Exited { .. })));
    }

    #[test]
    fn shutdown_cancels_pending_restarts() {
        let mut s = Sim::up3();
        s.exit(101, Exit::Signal(9));
        s.engine.shutdown(s.now);
        s.pump();
        s.exit(102, Exit::Code(0));
        // b is backing off: nothing to stop, go on to a.
        assert_eq!(s.signals, [(102, Signal::Term), (100, Signal::Term)]);
        s.exit(100, Exit::Code(0));
        s.at(5000);
        assert!(s.engine.is_finished());
        assert_eq!(s.spawns.len(), 3);
        assert_eq!(s.state("b"), ProcessState::Stopped);
    }

    #[test]
    fn crash_during_shutdown_is_not_restarted() {
        let mut s = Sim::up3();
        s.engine.shutdown(s.now);
        s.pump();
        s.exit(100, Exit::Signal(11)); // a dies on its own while c is being stopped
        s.exit(102, Exit::Code(0));
        assert_eq!(s.signals, [(102, Signal::Term), (101, Signal::Term)]);
        s.exit(101, Exit::Code(0));
        assert!(s.engine.is_finished());
        assert_eq!(s.spawns.len(), 3);
    }

    #[test]
    fn swap_is_make_before_break() {
        let mut s = Sim::up3();
        let old = s.pid_of("b");
        let new_exe = Program::Path("/opt/new/hexapod".into());
        s.engine
            .swap("b", Some(new_exe.clone()), None, s.now)
            .expect("swap starts");
        s.pump();
        let new = s.pid_of("b");
        assert_ne!(new, old);
        assert_eq!(s.spawns.last().unwrap().2, new_exe);
        assert_eq!(s.spawns.last().unwrap().3, ["proc", "b"]);
        // The old instance keeps running while the new one starts.
        s.at(100);
        assert!(s.signals.is_empty());
        let st = s.status("b");
        assert_eq!((st.pid, st.swap_pid), (Some(old), Some(new)));
        assert_eq!(st.state, ProcessState::Ready);
        // New one ready: only now is the old one asked to stop.
        s.ready(new);
        assert_eq!(s.signals, [(old, Signal::Term)]);
        assert!(!s.has(|n| matches!(n, Notice::SwapCompleted { .. })));
        assert_eq!(s.status("b").pid, Some(new));
        s.exit(old, Exit::Code(0));
        assert!(s.has(|n| *n
            == Notice::SwapCompleted {
                name: "b".into(),
                old_pid: Some(old),
                new_pid: new
            }));
        // The expected exit of the old instance is no crash.
        assert!(matches!(s.state("b"), ProcessState::Ready));
        assert_eq!(s.status("b").restarts, 0);
        assert_eq!(s.status("b").program, new_exe);
        // A later crash restarts the new executable.
        s.exit(new, Exit::Signal(9));
        s.at(200);
        assert_eq!(s.spawns.last().unwrap().2, new_exe);
    }

    #[test]
    fn swap_with_args_and_old_kept_on_failure() {
        let mut s = Sim::up3();
        let old = s.pid_of("c");
        s.engine
            .swap(
                "c",
                None,
                Some(vec!["proc".into(), "c".into(), "--v2".into()]),
                s.now,
            )
            .unwrap();
        s.pump();
        let new = s.pid_of("c");
        assert_eq!(s.spawns.last().unwrap().3, ["proc", "c", "--v2"]);
        s.exit(new, Exit::Code(101));
        assert!(s.has(|n| matches!(n, Notice::SwapFailed { name, reason }
            if name == "c" && reason.contains("exit status 101"))));
        assert!(s.signals.is_empty(), "the old instance is left alone");
        let st = s.status("c");
        assert_eq!(st.pid, Some(old));
        assert_eq!(st.swap_pid, None);
        assert_eq!(st.restarts, 0);
        // The failed swap did not change what the entry runs.
        s.exit(old, Exit::Signal(9));
        s.at(100);
        assert_eq!(s.spawns.last().unwrap().3, ["proc", "c"]);
    }

    #[test]
    fn swap_candidate_ready_timeout_is_stopped() {
        let mut s = Sim::up3();
        let old = s.pid_of("a");
        s.engine.swap("a", None, None, s.now).unwrap();
        s.pump();
        let new = s.pid_of("a");
        s.at(500);
        assert_eq!(s.signals, [(new, Signal::Term)]);
        assert!(!s.has(|n| matches!(n, Notice::SwapFailed { .. })));
        s.at(700);
        assert_eq!(s.signals, [(new, Signal::Term), (new, Signal::Kill)]);
        s.exit(new, Exit::Signal(9));
        assert!(s.has(|n| matches!(n, Notice::SwapFailed { reason, .. }
            if reason.contains("not ready within 500 ms"))));
        assert_eq!(s.status("a").pid, Some(old));
        assert_eq!(s.status("a").restarts, 0);
    }

    #[test]
    fn swap_refusals() {
        let mut s = Sim::new(vec![spec("a"), spec("b")]);
        s.launch();
        assert_eq!(
            s.engine.swap("a", None, None, s.now),
            Err(SwapError::NotLaunched)
        );
        s.ready(100);
        s.ready(101);
        assert_eq!(
            s.engine.swap("zz", None, None, s.now),
            Err(SwapError::UnknownProcess("zz".into()))
        );
        s.engine.swap("a", None, None, s.now).unwrap();
        assert_eq!(
            s.engine.swap("a", None, None, s.now),
            Err(SwapError::Busy("a".into()))
        );
        s.engine.shutdown(s.now);
        assert_eq!(
            s.engine.swap("b", None, None, s.now),
            Err(SwapError::ShuttingDown)
        );
    }

    #[test]
    fn old_instance_dying_during_swap_is_not_restarted() {
        let mut s = Sim::up3();
        let old = s.pid_of("b");
        s.engine.swap("b", None, None, s.now).unwrap();
        s.pump();
        let new = s.pid_of("b");
        s.exit(old, Exit::Signal(11));
        s.at(300);
        assert_eq!(s.spawns.len(), 4, "no restart while the candidate starts");
        assert_eq!(s.state("b"), ProcessState::Starting);
        s.ready(new);
        assert!(s.has(|n| *n
            == Notice::SwapCompleted {
                name: "b".into(),
                old_pid: Some(old),
                new_pid: new
            }));
        assert!(s.signals.is_empty());
    }

    #[test]
    fn swap_starts_a_failed_entry() {
        let mut b = spec("b");
        b.restart.kind = RestartKind::Never;
        let mut s = Sim::new(vec![spec("a"), b]);
        s.launch();
        s.ready(100);
        s.ready(101);
        s.exit(101, Exit::Code(1));
        assert_eq!(s.state("b"), ProcessState::Failed);
        s.engine.swap("b", None, None, s.now).unwrap();
        s.pump();
        let new = s.pid_of("b");
        s.ready(new);
        assert!(s.has(|n| matches!(n, Notice::SwapCompleted { old_pid: None, .. })));
        assert_eq!(s.state("b"), ProcessState::Ready);
    }

    #[test]
    fn shutdown_during_swap_reports_the_failure_once_and_stops_both() {
        let mut s = Sim::up3();
        let old = s.pid_of("c");
        s.engine.swap("c", None, None, s.now).unwrap();
        s.pump();
        let new = s.pid_of("c");
        s.engine.shutdown(s.now);
        s.pump();
        assert_eq!(s.signals, [(old, Signal::Term), (new, Signal::Term)]);
        s.exit(new, Exit::Code(0));
        s.exit(old, Exit::Code(0));
        let failures = s
            .notices
            .iter()
            .filter(|n| matches!(n, Notice::SwapFailed { .. }))
            .count();
        assert_eq!(failures, 1);
        assert_eq!(s.signals[2], (101, Signal::Term));
    }

    #[test]
    fn spawn_failures_after_launch_back_off_then_give_up() {
        let mut s = Sim::up3();
        s.fail_spawn = true;
        s.exit(100, Exit::Signal(9));
        for t in 1..=20 {
            s.at(t * 1000);
        }
        assert_eq!(s.state("a"), ProcessState::Failed);
        assert_eq!(s.status("a").restarts, 5);
        assert!(s.status("a").message.unwrap().contains("cannot start"));
    }

    #[test]
    fn on_spawn_readiness_needs_no_heartbeat() {
        let mut a = spec("a");
        a.readiness = Readiness::OnSpawn;
        a.liveness_timeout = Some(ms(300));
        let mut b = spec("b");
        b.readiness = Readiness::OnSpawn;
        let mut s = Sim::new(vec![a, b]);
        s.launch();
        assert!(s.engine.is_up());
        // No heartbeats, no liveness kill.
        s.at(10_000);
        assert!(s.signals.is_empty());
        assert_eq!(s.state("a"), ProcessState::Running);
    }

    #[test]
    fn unknown_pids_are_counted_and_ignored() {
        let mut s = Sim::up3();
        s.beat(4242, BeatState::Ready, 1);
        s.exit(4243, Exit::Code(0));
        assert_eq!(s.engine.unknown_events(), 2);
        assert_eq!(s.state("a"), ProcessState::Ready);
    }
}
