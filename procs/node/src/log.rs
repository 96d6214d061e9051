//! Every process's log lines in shared memory, for the web process's Foxglove `/log` channel
//! and the MCAP recording.
//!
//! The `hexapod` program installs [`ShmLogLayer`] beside its stderr formatter. The layer does
//! nothing until [`Process::start`](crate::Process::start) has opened the process's log
//! publisher ([`forward`]); from then on every event at [`MIN_LEVEL`] or more severe is
//! formatted into a fixed-size [`LogLine`] (message and fields as `key=value`, cut at
//! [`shm_types::LOG_TEXT_BYTES`]) and handed to a forwarding thread through a bounded
//! channel, which publishes it on `hexapod/<instance>/log`.
//!
//! The event's thread (the bus's real-time thread too) neither allocates nor blocks here: the
//! line is built on its stack and `try_send` either queues it or, when [`QUEUE`] lines are
//! waiting, drops it and counts it ([`dropped`]). Publishing is the forwarding thread's.

use core::fmt::{self, Write as _};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::sync::OnceLock;
use std::thread::JoinHandle;
use std::time::Duration;

use iceoryx2::port::update_connections::UpdateConnections as _;
use iceoryx2::prelude::SignalHandlingMode;
use shm_types::ipc::{self, Ipc, StampedPublisher};
use shm_types::{Instance, LogLevel, LogLine, ProcessKind, LOG_TEXT_BYTES};
use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::{Context, Layer};

use crate::clock;
use crate::NodeError;

/// Least severe level forwarded: `info` (start, stop, swaps, warnings, errors).
pub const MIN_LEVEL: Level = Level::INFO;
/// Lines waiting for the forwarding thread before new ones are dropped.
pub const QUEUE: usize = 256;

struct Sink {
    tx: SyncSender<LogLine>,
    kind: ProcessKind,
    pid: u32,
}

static SINK: OnceLock<Sink> = OnceLock::new();
static DROPPED: AtomicU64 = AtomicU64::new(0);
static STOP: AtomicBool = AtomicBool::new(false);

/// Lines dropped because the forwarding thread was behind (or gone).
pub fn dropped() -> u64 {
    DROPPED.load(Ordering::Relaxed)
}

/// The `tracing` layer that copies events into [`LogLine`]s once [`forward`] has run.
#[derive(Debug, Clone, Copy, Default)]
pub struct ShmLogLayer;

impl<S: Subscriber> Layer<S> for ShmLogLayer {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let Some(sink) = SINK.get() else { return };
        let meta = event.metadata();
        if *meta.level() > MIN_LEVEL {
            return;
        }
        let mut fields = Fields::default();
        event.record(&mut fields);
        let text = fields.join();
        let mut line = LogLine {
            pid: sink.pid,
            kind: sink.kind.code(),
            level: level_code(*meta.level()).code(),
            ..LogLine::default()
        };
        line.stamp.publish_time_ns = clock::now_ns();
        line.set_text(text.as_str());
        line.set_target(meta.target());
        if sink.tx.try_send(line).is_err() {
            DROPPED.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The [`LogLevel`] of a `tracing` level.
pub fn level_code(level: Level) -> LogLevel {
    match level {
        Level::ERROR => LogLevel::Error,
        Level::WARN => LogLevel::Warn,
        Level::INFO => LogLevel::Info,
        Level::DEBUG => LogLevel::Debug,
        Level::TRACE => LogLevel::Trace,
    }
}

/// The forwarding thread of this process; [`Forwarder::stop`] ends it.
#[derive(Debug)]
pub struct Forwarder {
    thread: Option<JoinHandle<()>>,
}

impl Forwarder {
    /// Stops forwarding: lines already queued are published, later ones are dropped.
    pub fn stop(mut self) {
        self.end();
    }

    fn end(&mut self) {
        STOP.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Forwarder {
    fn drop(&mut self) {
        self.end();
    }
}

/// Starts forwarding this process's log lines to `hexapod/<instance>/log`: a thread with its
/// own iceoryx2 node (`<kind>-log`) and publisher. Once per process; `None` if it already
/// runs (a second [`Process`](crate::Process) in one program, as in tests).
///
/// # Errors
/// [`NodeError::Ipc`] when the node or publisher cannot be created, [`NodeError::Setup`] when
/// the thread cannot be started.
pub fn forward(kind: ProcessKind, instance: &Instance) -> Result<Option<Forwarder>, NodeError> {
    if SINK.get().is_some() {
        return Ok(None);
    }
    let (tx, rx) = mpsc::sync_channel(QUEUE);
    let (ready_tx, ready_rx) = mpsc::channel();
    let instance = *instance;
    let thread = std::thread::Builder::new()
        .name("log-forward".into())
        .spawn(move || {
            // Spawned from a thread that may be SCHED_FIFO already: publishing log lines
            // must not compete with the process's real-time work.
            let _ = rt_config::rt::set_normal_scheduling();
            let opened = (|| {
                let node = ipc::create_node::<Ipc>(
                    &format!("{}-log", kind.name()),
                    &instance,
                    SignalHandlingMode::Disabled,
                )?;
                let service = ipc::open_publish_subscribe::<Ipc, LogLine>(&node, &instance)?;
                let publisher = StampedPublisher::new(ipc::publisher(&service)?, None);
                Ok::<_, ipc::IpcError>((node, publisher))
            })();
            match opened {
                Ok((_node, publisher)) => {
                    let _ = ready_tx.send(Ok(()));
                    run(rx, publisher);
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            }
        })
        .map_err(|e| NodeError::setup("log forwarding thread", e))?;
    match ready_rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => {
            let _ = thread.join();
            return Err(NodeError::Ipc(e));
        }
        Err(_) => {
            return Err(NodeError::setup(
                "log forwarding thread",
                "ended before opening its publisher",
            ))
        }
    }
    STOP.store(false, Ordering::Relaxed);
    let sink = Sink {
        tx,
        kind,
        pid: std::process::id(),
    };
    if SINK.set(sink).is_err() {
        // Another thread won the race; ours ends when its channel's sender is dropped.
        return Ok(None);
    }
    Ok(Some(Forwarder {
        thread: Some(thread),
    }))
}

fn run(rx: Receiver<LogLine>, mut publisher: StampedPublisher<Ipc, LogLine>) {
    loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(line) => {
                let t = line.stamp.publish_time_ns;
                if publisher.publish(line, t).is_err() {
                    DROPPED.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(RecvTimeoutError::Timeout) if STOP.load(Ordering::Relaxed) => return,
            // iceoryx2 hands a new subscriber its history when the publisher next updates its
            // connections: a process that has nothing to say for a while still delivers its
            // start-up lines to a web process that starts after it.
            Err(RecvTimeoutError::Timeout) => {
                let _ = publisher.publisher.update_connections();
            }
            Err(RecvTimeoutError::Disconnected) => return,
        }
    }
}

/// Text of at most [`LOG_TEXT_BYTES`], on the stack; what does not fit is left out.
struct FixedText {
    buf: [u8; LOG_TEXT_BYTES],
    len: usize,
}

impl Default for FixedText {
    fn default() -> Self {
        FixedText {
            buf: [0; LOG_TEXT_BYTES],
            len: 0,
        }
    }
}

impl FixedText {
    fn as_str(&self) -> &str {
        // Only whole characters are ever copied in.
        core::str::from_utf8(&self.buf[..self.len]).unwrap_or("")
    }
}

impl fmt::Write for FixedText {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        let room = self.buf.len() - self.len;
        let mut n = s.len().min(room);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.buf[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        if n < s.len() {
            Err(fmt::Error)
        } else {
            Ok(())
        }
    }
}

/// The message and, apart, `key=value` for every other field; [`Fields::join`] puts the
/// message first, as the stderr formatter writes.
#[derive(Default)]
struct Fields {
    message: FixedText,
    fields: FixedText,
}

impl Visit for Fields {
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            let _ = self.message.write_str(value);
        } else {
            self.field(field, format_args!("{value:?}"));
        }
    }

    fn record_debug(&mut self, field: &Field, value: &dyn fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.message, "{value:?}");
        } else {
            self.field(field, format_args!("{value:?}"));
        }
    }
}

impl Fields {
    fn field(&mut self, field: &Field, args: fmt::Arguments<'_>) {
        if self.fields.len > 0 {
            let _ = self.fields.write_str(" ");
        }
        let _ = write!(self.fields, "{}={}", field.name(), args);
    }

    fn join(&self) -> FixedText {
        let mut t = FixedText::default();
        let _ = t.write_str(self.message.as_str());
        if self.fields.len > 0 {
            if t.len > 0 {
                let _ = t.write_str(" ");
            }
            let _ = t.write_str(self.fields.as_str());
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_text_keeps_whole_characters() {
        let mut t = FixedText::default();
        let long = "é".repeat(LOG_TEXT_BYTES);
        assert!(t.write_str(&long).is_err());
        assert_eq!(t.as_str().len(), LOG_TEXT_BYTES);
        assert!(t.as_str().chars().all(|c| c == 'é'));
        let mut t = FixedText::default();
        write!(t, "servo {} timeout", 7).unwrap();
        assert_eq!(t.as_str(), "servo 7 timeout");
    }

    #[test]
    fn levels_map_to_codes() {
        assert_eq!(level_code(Level::WARN), LogLevel::Warn);
        assert_eq!(level_code(Level::ERROR).code(), 1);
    }
}
