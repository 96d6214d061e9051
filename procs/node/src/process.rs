//! Start-up, heartbeat and the loop kinds of a process.

use std::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_types::ipc::{self, HeartbeatTx, Ipc, StampedPublisher};
use shm_types::{Instance, Message, ProcessKind, ProcessState, Topic};

use crate::args::NodeArgs;
use crate::clock;
use crate::error::NodeError;
use crate::signals::Stop;
use crate::supervised;

/// What a process reports in its heartbeats; its loop body keeps it up to date.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Health {
    /// Ready, or Degraded while an input is missing or a fault is counted.
    pub state: ProcessState,
    /// The process's error total (bad inputs, send failures, ...).
    pub errors: u64,
    /// `input_time_ns` of the newest input the process has acted on.
    pub input_time_ns: u64,
}

impl Default for Health {
    fn default() -> Self {
        Health {
            state: ProcessState::Ready,
            errors: 0,
            input_time_ns: 0,
        }
    }
}

/// What a loop body asks of its loop.
#[derive(Debug)]
pub enum Flow {
    /// Wait for the next wake-up.
    Continue,
    /// [`Process::run_on_event`]: wait for the next notification, or until this time (ns on
    /// CLOCK_MONOTONIC), whichever comes first. The other loops treat it as `Continue`.
    WakeAt(u64),
    /// Stop cleanly (the loop returns `Ok`).
    Stop,
    /// Stop with this failure.
    Fail(NodeError),
}

/// Why an event loop body runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// The listener was notified (its notifications are consumed): read the new samples.
    Event,
    /// The body's own deadline has come.
    Deadline,
    /// Neither: the loop woke for a heartbeat; nothing new arrived.
    Idle,
}

/// Where the real-time settings of the process (`[rt.process.<name>]`) are applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RealTime {
    /// To the thread that calls [`Process::start`] (and the threads it starts later).
    ThisThread,
    /// Not at start: the process applies [`Process::rt_settings`] to its own real-time thread.
    OwnThread,
}

/// A running process of the set: its configuration, instance, iceoryx2 node, heartbeat and
/// stop conditions. See the crate documentation for the start-up sequence and the loops.
#[derive(Debug)]
pub struct Process {
    kind: ProcessKind,
    cfg: rt_config::Config,
    instance: Instance,
    node: Node<Ipc>,
    beats: HeartbeatTx<Ipc>,
    stop: Stop,
    end_ns: Option<u64>,
    log: Option<crate::log::Forwarder>,
    /// What the next heartbeats report.
    pub health: Health,
}

impl Process {
    /// Starts a process of `kind` with the real-time settings applied to this thread.
    ///
    /// # Errors
    /// See [`Process::start_with`].
    pub fn start(kind: ProcessKind, args: &NodeArgs) -> Result<Self, NodeError> {
        Self::start_with(kind, args, RealTime::ThisThread)
    }

    /// Starts a process of `kind`: arms the parent-death signal when a supervisor started it,
    /// resolves the configuration and the instance, installs the SIGINT/SIGTERM stop flag,
    /// applies the real-time settings (`rt`), creates the iceoryx2 node
    /// (`hexapod/<instance>/<kind>/<pid>`, iceoryx2 signal handling off) and the heartbeat
    /// publisher, and beats `Starting`.
    ///
    /// # Errors
    /// [`NodeError::Config`], [`NodeError::Instance`], [`NodeError::Signals`],
    /// [`NodeError::Ipc`].
    pub fn start_with(kind: ProcessKind, args: &NodeArgs, rt: RealTime) -> Result<Self, NodeError> {
        let start_ns = clock::now_ns();
        if let Err(e) = supervised::die_with_supervisor() {
            tracing::warn!(error = %e, "cannot arm the parent-death signal");
        }
        let (cfg, source) =
            rt_config::Config::resolve(args.config.as_deref()).map_err(NodeError::Config)?;
        let instance = match &args.instance {
            Some(i) => *i,
            None => ipc::instance_from_env().map_err(NodeError::Instance)?,
        };
        let stop = Stop::on_signals().map_err(NodeError::Signals)?;
        if rt == RealTime::ThisThread {
            let report = rt_config::rt::apply(&cfg.rt_for(kind.name()));
            tracing::info!(process = kind.name(), %report, "real-time set-up");
        }
        let node = ipc::create_node::<Ipc>(kind.name(), &instance, SignalHandlingMode::Disabled)?;
        let mut beats = HeartbeatTx::open(&node, &instance, kind)?;
        beats.beat(ProcessState::Starting, 0, 0);
        let log = crate::log::forward(kind, &instance).unwrap_or_else(|e| {
            tracing::warn!(error = %e, "log lines stay on stderr only (no shared-memory log)");
            None
        });
        tracing::info!(process = kind.name(), instance = %instance, config = %source, "starting");
        Ok(Process {
            kind,
            cfg,
            instance,
            node,
            beats,
            stop,
            end_ns: args
                .duration
                .map(|d| start_ns.saturating_add(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))),
            log,
            health: Health::default(),
        })
    }

    /// The process kind.
    pub fn kind(&self) -> ProcessKind {
        self.kind
    }

    /// The configuration in effect.
    pub fn config(&self) -> &rt_config::Config {
        &self.cfg
    }

    /// The iceoryx2 instance.
    pub fn instance(&self) -> &Instance {
        &self.instance
    }

    /// The process's iceoryx2 node.
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    /// The stop flag (set by SIGINT/SIGTERM); share it with the process's threads.
    pub fn stop(&self) -> &Stop {
        &self.stop
    }

    /// The real-time settings of this process (`[rt.process.<name>]` or its launch entry),
    /// for a process that applies them to its own thread ([`RealTime::OwnThread`]).
    pub fn rt_settings(&self) -> rt_config::RtSettings {
        self.cfg.rt_for(self.kind.name())
    }

    /// `--duration` is over at `now_ns`.
    pub fn deadline_passed(&self, now_ns: u64) -> bool {
        self.end_ns.is_some_and(|e| now_ns >= e)
    }

    /// A stop was requested, or `--duration` is over.
    pub fn should_stop(&self, now_ns: u64) -> bool {
        self.stop.requested() || self.deadline_passed(now_ns)
    }

    /// The end of `--duration`, ns on CLOCK_MONOTONIC, if one was given.
    pub fn end_ns(&self) -> Option<u64> {
        self.end_ns
    }

    /// A publisher of `M` on its topic; with `wake`, each sample is announced on the topic's
    /// event service (for a reader that waits with [`Process::run_on_event`]).
    ///
    /// # Errors
    /// [`NodeError::Ipc`].
    pub fn publisher<M: Message>(&self, wake: bool) -> Result<StampedPublisher<Ipc, M>, NodeError> {
        let service = ipc::open_publish_subscribe::<Ipc, M>(&self.node, &self.instance)?;
        let notifier = if wake {
            let ev = ipc::open_event::<Ipc>(&self.node, &self.instance, M::TOPIC)?;
            Some(ipc::notifier(&ev)?)
        } else {
            None
        };
        Ok(StampedPublisher::new(ipc::publisher(&service)?, notifier))
    }

    /// A subscriber of `M` (read with [`ipc::latest`] or `receive`).
    ///
    /// # Errors
    /// [`NodeError::Ipc`].
    pub fn subscriber<M: Message>(&self) -> Result<Subscriber<Ipc, M, ()>, NodeError> {
        let service = ipc::open_publish_subscribe::<Ipc, M>(&self.node, &self.instance)?;
        Ok(ipc::subscriber(&service)?)
    }

    /// A listener on the event service of `topic` (the wake-ups of a waking publisher).
    ///
    /// # Errors
    /// [`NodeError::Ipc`].
    pub fn listener(&self, topic: Topic) -> Result<Listener<Ipc>, NodeError> {
        let ev = ipc::open_event::<Ipc>(&self.node, &self.instance, topic)?;
        Ok(ipc::listener(&ev)?)
    }

    /// Beats when a heartbeat is due at `now_ns`.
    pub fn beat_if_due(&mut self, now_ns: u64) {
        let h = self.health;
        self.beats.tick(now_ns, h.state, h.errors, h.input_time_ns);
    }

    /// When the next heartbeat is due, ns.
    pub fn next_beat_ns(&self) -> u64 {
        self.beats.next_due_ns()
    }

    fn after_body(&mut self, flow: Flow) -> Option<Result<(), NodeError>> {
        match flow {
            Flow::Continue | Flow::WakeAt(_) => {
                let now = clock::now_ns();
                self.beat_if_due(now);
                self.should_stop(now).then_some(Ok(()))
            }
            Flow::Stop => Some(Ok(())),
            Flow::Fail(e) => Some(Err(e)),
        }
    }

    /// Runs `body(now_ns, health)` every `period`, drift-free (absolute deadlines
    /// `start + k·period` on CLOCK_MONOTONIC; a late wake-up skips the periods it missed),
    /// until a stop, the end of `--duration`, or the body says otherwise.
    ///
    /// # Errors
    /// The body's [`Flow::Fail`].
    pub fn run_periodic(
        &mut self,
        period: Duration,
        mut body: impl FnMut(u64, &mut Health) -> Flow,
    ) -> Result<(), NodeError> {
        let period_ns = u64::try_from(period.as_nanos()).unwrap_or(u64::MAX).max(1);
        let mut next = clock::now_ns();
        loop {
            let now = clock::now_ns();
            if now < next {
                clock::sleep_until_ns(next);
                if self.should_stop(clock::now_ns()) {
                    return Ok(());
                }
                continue;
            }
            next = next_period(next, period_ns, now);
            let flow = body(now, &mut self.health);
            if let Some(r) = self.after_body(flow) {
                return r;
            }
        }
    }

    /// Runs `body(wake, now_ns, health)` whenever `listener` is notified ([`Wake::Event`]) or
    /// the deadline the body last asked for with [`Flow::WakeAt`] comes ([`Wake::Deadline`];
    /// the first call is at once, as a deadline), and at least every heartbeat period
    /// ([`Wake::Idle`]), until a stop, the end of `--duration`, or the body says otherwise.
    /// The listener's notifications are consumed before the body runs, so a sample published
    /// while the body runs wakes the next wait.
    ///
    /// # Errors
    /// The body's [`Flow::Fail`]; [`NodeError::Ipc`] when the listener fails.
    pub fn run_on_event(
        &mut self,
        listener: &Listener<Ipc>,
        mut body: impl FnMut(Wake, u64, &mut Health) -> Flow,
    ) -> Result<(), NodeError> {
        let mut due = 0u64;
        loop {
            let now = clock::now_ns();
            let wake = if now >= due {
                Wake::Deadline
            } else {
                let until = due
                    .min(self.next_beat_ns())
                    .min(self.end_ns.unwrap_or(u64::MAX));
                let timeout = Duration::from_nanos(until.saturating_sub(now).max(1_000));
                match wait_precise(listener, timeout) {
                    Ok(n) if n > 0 => Wake::Event,
                    Ok(_) | Err(ListenerWaitError::InterruptSignal) => {
                        if clock::now_ns() >= due {
                            Wake::Deadline
                        } else {
                            Wake::Idle
                        }
                    }
                    Err(e) => return Err(NodeError::Ipc(e.into())),
                }
            };
            if self.stop.requested() {
                return Ok(());
            }
            if wake == Wake::Deadline {
                due = u64::MAX;
            }
            let now = clock::now_ns();
            let flow = body(wake, now, &mut self.health);
            if let Flow::WakeAt(t) = flow {
                due = t;
            }
            if let Some(r) = self.after_body(flow) {
                return r;
            }
        }
    }

    /// Runs `body(now_ns, wait, health)` again and again until a stop, the end of
    /// `--duration`, or the body says otherwise. The body does its own waiting (a socket
    /// poll, a pty poll, a thread park) for at most `wait`: until the next heartbeat or the
    /// end of `--duration`, so stops and heartbeats are timely.
    ///
    /// # Errors
    /// The body's [`Flow::Fail`].
    pub fn run_until_stopped(
        &mut self,
        mut body: impl FnMut(u64, Duration, &mut Health) -> Flow,
    ) -> Result<(), NodeError> {
        loop {
            let now = clock::now_ns();
            if self.should_stop(now) {
                return Ok(());
            }
            let until = self.next_beat_ns().min(self.end_ns.unwrap_or(u64::MAX));
            let wait = Duration::from_nanos(until.saturating_sub(now));
            let flow = body(now, wait, &mut self.health);
            if let Some(r) = self.after_body(flow) {
                return r;
            }
        }
    }

    /// Ends the process: beats `Stopping` with the final health and logs it.
    pub fn finish(mut self) {
        let h = self.health;
        self.beats
            .beat(ProcessState::Stopping, h.errors, h.input_time_ns);
        tracing::info!(process = self.kind.name(), errors = h.errors, "stopped");
        if let Some(log) = self.log.take() {
            log.stop();
        }
    }
}

/// Waits until `listener` has a notification or `timeout` has passed, to the microsecond, then
/// takes every notification without blocking; returns how many there were.
///
/// iceoryx2's own `Listener::timed_wait` sets `SO_RCVTIMEO` on its socket, which the kernel
/// counts in scheduler ticks: a 10 ms deadline came 0–4 ms late (gait's period measured 12.0 ms
/// median under load). `poll(2)` on the same socket waits on a high-resolution timer.
fn wait_precise(listener: &Listener<Ipc>, timeout: Duration) -> Result<u64, ListenerWaitError> {
    use rustix::event::{PollFd, PollFlags, Timespec};
    // SAFETY: the descriptor belongs to `listener`, which outlives this borrow; it is only
    // polled, never closed or read here.
    #[allow(unsafe_code)]
    let fd =
        unsafe { std::os::fd::BorrowedFd::borrow_raw(listener.file_descriptor().native_handle()) };
    let mut fds = [PollFd::new(&fd, PollFlags::IN)];
    let ts = Timespec {
        tv_sec: i64::try_from(timeout.as_secs()).unwrap_or(i64::MAX),
        tv_nsec: i64::from(timeout.subsec_nanos()),
    };
    match rustix::event::poll(&mut fds, Some(&ts)) {
        Ok(0) => Ok(0),
        Ok(_) => listener.try_wait(|_| {}),
        Err(rustix::io::Errno::INTR) => Err(ListenerWaitError::InterruptSignal),
        // poll itself failed (not expected for a valid descriptor): the blocking wait of
        // iceoryx2, with its coarser timeout, still works.
        Err(_) => listener.timed_wait(|_| {}, timeout),
    }
}

/// The next periodic deadline after one at `last` that was served at `now`: `last + period`,
/// or, when that has passed too (a late wake-up), the first `last + k·period` after `now`.
pub fn next_period(last: u64, period_ns: u64, now: u64) -> u64 {
    let next = last.saturating_add(period_ns);
    if next > now {
        next
    } else {
        let behind = (now - last) / period_ns + 1;
        last.saturating_add(behind.saturating_mul(period_ns))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periods_stay_on_the_grid_and_skip_what_was_missed() {
        assert_eq!(next_period(100, 10, 100), 110);
        assert_eq!(next_period(100, 10, 105), 110);
        // Woke 2.5 periods late: the missed deadlines are skipped, the grid is kept.
        assert_eq!(next_period(100, 10, 125), 130);
        assert_eq!(next_period(100, 10, 130), 140);
    }
}
