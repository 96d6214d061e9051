//! Thin iceoryx2 helpers (feature `std`): one consistent way for every process to open the
//! services of the process graph.
//!
//! The helpers return plain iceoryx2 types (`Node`, `PortFactory`, `Publisher`, `Subscriber`,
//! `Notifier`, `Listener`, `WaitSet`); they only fix what must agree between processes: node
//! and service names, quality of service, the stamping of samples, and how the latest sample is
//! read. Anything else is used straight from iceoryx2.
//!
//! Generic over the iceoryx2 service flavour `S`: [`Ipc`] (`ipc::Service`) for single-threaded
//! use; its ports are `!Send`, so a thread that needs a port creates its node and ports itself,
//! or the process uses `ipc_threadsafe::Service`.
//!
//! # The two waiting loops of the control path
//!
//! ```no_run
//! use core::time::Duration;
//! use iceoryx2::prelude::*;
//! use shm_types::ipc::{self, Ipc, Wake};
//! use shm_types::{FootTargets, Instance, JointTargets, Topic};
//!
//! # fn main() -> Result<(), Box<dyn core::error::Error>> {
//! let instance = Instance::default();
//! let node = ipc::create_node::<Ipc>("ik", &instance, SignalHandlingMode::HandleTerminationRequests)?;
//!
//! // ik: wakes on new foot targets, times out when gait is silent.
//! let feet = ipc::open_publish_subscribe::<Ipc, FootTargets>(&node, &instance)?;
//! let feet_rx = ipc::subscriber(&feet)?;
//! let feet_wake = ipc::open_event(&node, &instance, Topic::FootTargets)?;
//! let feet_listener = ipc::listener(&feet_wake)?;
//! let joints = ipc::open_publish_subscribe::<Ipc, JointTargets>(&node, &instance)?;
//! let joints_wake = ipc::open_event(&node, &instance, Topic::JointTargets)?;
//! let mut joints_tx = ipc::StampedPublisher::new(
//!     ipc::publisher(&joints)?,
//!     Some(ipc::notifier(&joints_wake)?),
//! );
//!
//! let waitset = ipc::waitset::<Ipc>(SignalHandlingMode::HandleTerminationRequests)?;
//! let guard = waitset.attach_notification(&feet_listener)?;
//! loop {
//!     match ipc::wait_for_notification(&waitset, &guard, &feet_listener, Duration::from_millis(50))? {
//!         Wake::Notified { .. } => {
//!             // Notifications are consumed before the read, so a sample that arrives now
//!             // wakes the next wait instead of being missed.
//!             if let Some(f) = ipc::latest(&feet_rx)? {
//!                 let targets = JointTargets::default(); // solve(f) in the real process
//!                 joints_tx.publish(targets, f.stamp.input_time_ns)?;
//!             }
//!         }
//!         Wake::Timeout => { /* gait silent: count it, report Degraded */ }
//!         Wake::TerminationRequest | Wake::Interrupt => break,
//!     }
//! }
//!
//! // gait: a fixed period, drift-free (iceoryx2 schedules intervals from their attach time).
//! let tick_set = ipc::waitset::<Ipc>(SignalHandlingMode::HandleTerminationRequests)?;
//! let tick = tick_set.attach_interval(Duration::from_millis(10))?;
//! let result = tick_set.wait_and_process(|id| {
//!     if id.has_event_from(&tick) {
//!         // one gait step: read the latest teleop command, publish foot targets
//!     }
//!     CallbackProgression::Continue
//! })?;
//! # let _ = result;
//! # Ok(())
//! # }
//! ```
//!
//! # Signals
//!
//! With [`SignalHandlingMode::HandleTerminationRequests`] iceoryx2 installs SIGINT/SIGTERM
//! handlers the first time a node or waitset waits; from then on those signals no longer end
//! the process, they end the wait with a termination result, and the loop must return. A
//! process that handles signals itself passes [`SignalHandlingMode::Disabled`].

use core::fmt;
use core::time::Duration;
use std::string::{String, ToString};
use std::vec::Vec;

pub use iceoryx2;
use iceoryx2::node::{NodeCleanupFailure, NodeCreationFailure, NodeListFailure, NodeView};
use iceoryx2::port::listener::{Listener, ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::port::{ReceiveError, SendError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::service_name::ServiceNameError;
use iceoryx2::waitset::{WaitSetCreateError, WaitSetRunError, WaitSetRunResult};

use crate::messages::{Message, Sequencer, Stamp};
use crate::names::{Instance, InstanceNameError, Topic, INSTANCE_ENV, SERVICE_PREFIX};
use crate::qos::NEW_SAMPLE_EVENT;

/// The inter-process iceoryx2 service flavour the processes use.
pub type Ipc = iceoryx2::service::ipc::Service;
/// A publish-subscribe service carrying message `M`.
pub type PubSubService<S, M> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, M, ()>;
/// An event (wake-up) service.
pub type EventService<S> = iceoryx2::service::port_factory::event::PortFactory<S>;

/// Bound on the samples [`latest`] drains in one call (many more than any queue holds), so the
/// read stays bounded even against a publisher that never stops.
pub const LATEST_MAX_DRAIN: usize = 64;

/// Failure to set up or wait on an iceoryx2 entity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum IpcError {
    /// The node name was rejected (a process name too long or empty).
    NodeName(SemanticStringError),
    /// The service name was rejected.
    ServiceName(ServiceNameError),
    /// The node could not be created.
    Node(NodeCreationFailure),
    /// The publish-subscribe service could not be opened or created (for instance its type
    /// name or layout differs: another build of the messages).
    PublishSubscribe(PublishSubscribeOpenOrCreateError),
    /// The event service could not be opened or created.
    Event(EventOpenOrCreateError),
    /// No publisher (for instance `max_publishers` reached).
    Publisher(PublisherCreateError),
    /// No subscriber.
    Subscriber(SubscriberCreateError),
    /// No notifier.
    Notifier(NotifierCreateError),
    /// No listener.
    Listener(ListenerCreateError),
    /// No waitset.
    WaitSetCreate(WaitSetCreateError),
    /// Waiting on a waitset failed.
    WaitSetRun(WaitSetRunError),
    /// Collecting a listener's notifications failed.
    ListenerWait(ListenerWaitError),
}

impl fmt::Display for IpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IpcError::NodeName(e) => write!(f, "invalid node name: {e:?}"),
            IpcError::ServiceName(e) => write!(f, "invalid service name: {e}"),
            IpcError::Node(e) => write!(f, "cannot create node: {e}"),
            IpcError::PublishSubscribe(e) => write!(f, "cannot open pub/sub service: {e}"),
            IpcError::Event(e) => write!(f, "cannot open event service: {e}"),
            IpcError::Publisher(e) => write!(f, "cannot create publisher: {e}"),
            IpcError::Subscriber(e) => write!(f, "cannot create subscriber: {e}"),
            IpcError::Notifier(e) => write!(f, "cannot create notifier: {e}"),
            IpcError::Listener(e) => write!(f, "cannot create listener: {e}"),
            IpcError::WaitSetCreate(e) => write!(f, "cannot create waitset: {e}"),
            IpcError::WaitSetRun(e) => write!(f, "waitset wait failed: {e}"),
            IpcError::ListenerWait(e) => write!(f, "listener wait failed: {e}"),
        }
    }
}

impl core::error::Error for IpcError {}

macro_rules! ipc_error_from {
    ($($err:ty => $variant:ident),+ $(,)?) => {
        $(impl From<$err> for IpcError {
            fn from(e: $err) -> Self {
                IpcError::$variant(e)
            }
        })+
    };
}

ipc_error_from! {
    SemanticStringError => NodeName,
    ServiceNameError => ServiceName,
    NodeCreationFailure => Node,
    PublishSubscribeOpenOrCreateError => PublishSubscribe,
    EventOpenOrCreateError => Event,
    PublisherCreateError => Publisher,
    SubscriberCreateError => Subscriber,
    NotifierCreateError => Notifier,
    ListenerCreateError => Listener,
    WaitSetCreateError => WaitSetCreate,
    WaitSetRunError => WaitSetRun,
    ListenerWaitError => ListenerWait,
}

/// CLOCK_MONOTONIC now, in ns: the clock of every stamp (`Stamp::input_time_ns`,
/// `Stamp::publish_time_ns`). The same clock as `std::time::Instant` on Linux.
pub fn monotonic_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    let secs = u64::try_from(t.tv_sec).unwrap_or(0);
    let nanos = u64::try_from(t.tv_nsec).unwrap_or(0);
    secs.saturating_mul(1_000_000_000).saturating_add(nanos)
}

/// The instance named by the environment variable [`INSTANCE_ENV`], or the default instance
/// when it is not set.
///
/// # Errors
/// [`InstanceNameError`] when the variable is set to an invalid name or is not UTF-8.
pub fn instance_from_env() -> Result<Instance, InstanceNameError> {
    match std::env::var_os(INSTANCE_ENV) {
        None => Ok(Instance::DEFAULT),
        Some(v) => v
            .to_str()
            .ok_or(InstanceNameError::NotUtf8)
            .and_then(Instance::new),
    }
}

/// The node name of a process: `hexapod/<instance>/<process>/<pid>`.
pub fn node_name(process: &str, instance: &Instance, pid: u32) -> String {
    std::format!("{SERVICE_PREFIX}/{instance}/{process}/{pid}")
}

/// Creates the node of this process, named [`node_name`]`(process, instance, own pid)` (and,
/// the first time, sets iceoryx2's log level: `Error` unless `$IOX2_LOG_LEVEL` says otherwise).
///
/// # Errors
/// [`IpcError::NodeName`] for a process name iceoryx2 rejects, [`IpcError::Node`] when iceoryx2
/// cannot create the node.
pub fn create_node<S: Service>(
    process: &str,
    instance: &Instance,
    signals: SignalHandlingMode,
) -> Result<Node<S>, IpcError> {
    quiet_iceoryx2_log();
    let name = NodeName::new(&node_name(process, instance, std::process::id()))?;
    Ok(NodeBuilder::new()
        .name(&name)
        .signal_handling_mode(signals)
        .create::<S>()?)
}

/// iceoryx2's own log level for this process, set once before the first node: `Error`
/// unless `$IOX2_LOG_LEVEL` says otherwise. At its default (`Info`) every process of the set
/// prints a warning at start that no iceoryx2 configuration file was loaded (the built-in
/// defaults are what the controller uses); failures reach the caller as [`IpcError`]s anyway.
fn quiet_iceoryx2_log() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| set_log_level_from_env_or(LogLevel::Error));
}

fn iceoryx_service_name(name: &crate::names::ServiceNameBuf) -> Result<ServiceName, IpcError> {
    Ok(ServiceName::new(name.as_str())?)
}

/// Opens (or creates, if this process is the first) the publish-subscribe service of message
/// `M` in `instance`, with the topic's [`PubSubQos`](crate::PubSubQos).
///
/// # Errors
/// [`IpcError::PublishSubscribe`] when the service exists with another type or layout or with
/// settings that do not satisfy the topic's QoS.
pub fn open_publish_subscribe<S: Service, M: Message>(
    node: &Node<S>,
    instance: &Instance,
) -> Result<PubSubService<S, M>, IpcError> {
    let q = M::TOPIC.qos();
    let name = iceoryx_service_name(&instance.service_name(M::TOPIC))?;
    Ok(node
        .service_builder(&name)
        .publish_subscribe::<M>()
        .history_size(q.history_size)
        .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(q.subscriber_max_borrowed_samples)
        .max_publishers(q.max_publishers)
        .max_subscribers(q.max_subscribers)
        .max_nodes(q.max_nodes)
        .enable_safe_overflow(q.enable_safe_overflow)
        .open_or_create()?)
}

/// Opens (or creates) the wake-up event service of `topic` in `instance`.
///
/// # Errors
/// [`IpcError::Event`] when it cannot be opened or created.
pub fn open_event<S: Service>(
    node: &Node<S>,
    instance: &Instance,
    topic: Topic,
) -> Result<EventService<S>, IpcError> {
    let q = topic.event_qos();
    let name = iceoryx_service_name(&instance.event_service_name(topic))?;
    Ok(node
        .service_builder(&name)
        .event()
        .max_notifiers(q.max_notifiers)
        .max_listeners(q.max_listeners)
        .max_nodes(q.max_nodes)
        .event_id_max_value(q.event_id_max_value)
        .open_or_create()?)
}

/// A publisher of `M` on `service`.
///
/// # Errors
/// [`IpcError::Publisher`], for instance when `max_publishers` already exist.
pub fn publisher<S: Service, M: Message>(
    service: &PubSubService<S, M>,
) -> Result<Publisher<S, M, ()>, IpcError> {
    Ok(service.publisher_builder().create()?)
}

/// A subscriber of `M` on `service`, with the service's full queue and history.
///
/// # Errors
/// [`IpcError::Subscriber`], for instance when `max_subscribers` already exist.
pub fn subscriber<S: Service, M: Message>(
    service: &PubSubService<S, M>,
) -> Result<Subscriber<S, M, ()>, IpcError> {
    Ok(service.subscriber_builder().create()?)
}

/// A notifier on `service` that sends [`NEW_SAMPLE_EVENT`].
///
/// # Errors
/// [`IpcError::Notifier`].
pub fn notifier<S: Service>(service: &EventService<S>) -> Result<Notifier<S>, IpcError> {
    Ok(service
        .notifier_builder()
        .default_event_id(EventId::new(NEW_SAMPLE_EVENT))
        .create()?)
}

/// A listener on `service`.
///
/// # Errors
/// [`IpcError::Listener`].
pub fn listener<S: Service>(service: &EventService<S>) -> Result<Listener<S>, IpcError> {
    Ok(service.listener_builder().create()?)
}

/// A waitset.
///
/// # Errors
/// [`IpcError::WaitSetCreate`].
pub fn waitset<S: Service>(signals: SignalHandlingMode) -> Result<WaitSet<S>, IpcError> {
    Ok(WaitSetBuilder::new()
        .signal_handling_mode(signals)
        .create::<S>()?)
}

/// The newest sample waiting on `subscriber`, copied out, or `None` when nothing new arrived.
///
/// Drains the queue (at most [`LATEST_MAX_DRAIN`] samples) and keeps the sample with the latest
/// `publish_time_ns` (the last received on a tie), so with two publishers during a hot swap the
/// newer one wins. This is the bus thread's read at each cycle start: in steady state it is a
/// few atomic operations on shared memory, with no system call and no allocation; only when a
/// publisher connects or leaves does iceoryx2 update the connection (which maps memory).
/// `tests/no_alloc.rs` asserts that it allocates nothing.
///
/// # Errors
/// [`ReceiveError`] from iceoryx2 (a broken connection); samples copied before it are lost.
pub fn latest<S: Service, M: Message>(
    subscriber: &Subscriber<S, M, ()>,
) -> Result<Option<M>, ReceiveError> {
    latest_with(subscriber, |_| {})
}

/// [`latest`], handing every drained sample that is not the newest to `skipped` (a reader
/// that counts what it never acted on).
///
/// # Errors
/// [`ReceiveError`] from iceoryx2 (a broken connection); samples copied before it are lost.
pub fn latest_with<S: Service, M: Message>(
    subscriber: &Subscriber<S, M, ()>,
    mut skipped: impl FnMut(&M),
) -> Result<Option<M>, ReceiveError> {
    let mut newest: Option<M> = None;
    for _ in 0..LATEST_MAX_DRAIN {
        let Some(sample) = subscriber.receive()? else {
            break;
        };
        let candidate = *sample.payload();
        drop(sample);
        match &newest {
            Some(old) if old.stamp().publish_time_ns > candidate.stamp().publish_time_ns => {
                skipped(&candidate);
            }
            _ => {
                if let Some(old) = &newest {
                    skipped(old);
                }
                newest = Some(candidate);
            }
        }
    }
    Ok(newest)
}

/// Failure of [`StampedPublisher::publish`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum PublishError {
    /// The sample was not sent.
    Send(SendError),
    /// The sample was sent but the wake-up failed (readers polling still see it).
    Notify(NotifierNotifyError),
}

impl fmt::Display for PublishError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PublishError::Send(e) => write!(f, "send failed: {e}"),
            PublishError::Notify(e) => write!(f, "sample sent, wake-up failed: {e}"),
        }
    }
}

impl core::error::Error for PublishError {}

/// A publisher that applies the stamping rules: each sample gets the next sequence number, the
/// input time it derives from and its publish time, then is sent and, when a notifier is set,
/// announced with [`NEW_SAMPLE_EVENT`].
///
/// Cost: no system call for the send; the notification writes to the listener's socket only
/// when the listener has consumed the previous one. iceoryx2 0.10 allocates one small reference
/// count for every loaned sample (`tests/no_alloc.rs` pins this), so a loop that must not
/// allocate at all hands its samples to another thread to publish.
#[derive(Debug)]
pub struct StampedPublisher<S: Service, M: Message> {
    /// The iceoryx2 publisher.
    pub publisher: Publisher<S, M, ()>,
    /// Wakes the readers after each sample, if set.
    pub notifier: Option<Notifier<S>>,
    sequencer: Sequencer,
}

impl<S: Service, M: Message> StampedPublisher<S, M> {
    /// Wraps `publisher` (and `notifier`); the first sample gets sequence number 1.
    pub fn new(publisher: Publisher<S, M, ()>, notifier: Option<Notifier<S>>) -> Self {
        Self {
            publisher,
            notifier,
            sequencer: Sequencer::new(),
        }
    }

    /// Stamps `message` (next seq, `input_time_ns`, publish time [`monotonic_ns`] now), sends
    /// it and notifies. Returns the stamp it sent.
    ///
    /// # Errors
    /// [`PublishError::Send`] when the sample could not be sent (the sequence number is used
    /// anyway, so readers see the gap), [`PublishError::Notify`] when only the wake-up failed.
    pub fn publish(&mut self, mut message: M, input_time_ns: u64) -> Result<Stamp, PublishError> {
        let stamp = self.sequencer.next(input_time_ns, monotonic_ns());
        *message.stamp_mut() = stamp;
        self.publisher
            .send_copy(message)
            .map_err(PublishError::Send)?;
        if let Some(n) = &self.notifier {
            n.notify().map_err(PublishError::Notify)?;
        }
        Ok(stamp)
    }

    /// The sequence number of the last sample published (0 before the first).
    pub fn last_seq(&self) -> u64 {
        self.sequencer.last()
    }

    /// Connects the subscribers that appeared since the last sample and hands them the
    /// history (iceoryx2 does this only when its publisher acts), so a reader that starts
    /// while this publisher idles still gets the newest sample. Returns whether every
    /// connection succeeded.
    pub fn update_connections(&self) -> bool {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher.update_connections().is_ok()
    }
}

/// Period of every process's heartbeat, ns (the supervisor's readiness and liveness signal).
pub const HEARTBEAT_PERIOD_NS: u64 = 100_000_000;

/// A process's heartbeat publisher: one [`crate::Heartbeat`] every [`HEARTBEAT_PERIOD_NS`]
/// from [`HeartbeatTx::tick`], and single beats for the start and the stop. Every process of
/// the set uses it the same way:
///
/// ```text
///   let mut beats = HeartbeatTx::open(&node, &instance, ProcessKind::Gait)?;
///   loop { ...; beats.tick(now_ns, state, errors, input_time_ns); }
///   beats.beat(ProcessState::Stopping, errors, input_time_ns);
/// ```
///
/// A beat that cannot be sent is dropped (the supervisor sees the gap); heartbeats never stop
/// a process.
#[derive(Debug)]
pub struct HeartbeatTx<S: Service> {
    tx: StampedPublisher<S, crate::Heartbeat>,
    kind: crate::ProcessKind,
    pid: u32,
    next_ns: u64,
}

impl<S: Service> HeartbeatTx<S> {
    /// Opens the heartbeat service of `instance` on `node` for a process of `kind` (this
    /// process's PID); the first [`HeartbeatTx::tick`] beats at once.
    ///
    /// # Errors
    /// [`IpcError`] from opening the service or creating the publisher.
    pub fn open(
        node: &Node<S>,
        instance: &Instance,
        kind: crate::ProcessKind,
    ) -> Result<Self, IpcError> {
        let service = open_publish_subscribe::<S, crate::Heartbeat>(node, instance)?;
        Ok(Self {
            tx: StampedPublisher::new(publisher(&service)?, None),
            kind,
            pid: std::process::id(),
            next_ns: 0,
        })
    }

    /// Publishes a beat with `state` and `errors` (the process's error total) when one is due
    /// at `now_ns`; returns whether it did.
    pub fn tick(
        &mut self,
        now_ns: u64,
        state: crate::ProcessState,
        errors: u64,
        input_time_ns: u64,
    ) -> bool {
        if now_ns < self.next_ns {
            return false;
        }
        self.next_ns = now_ns.saturating_add(HEARTBEAT_PERIOD_NS);
        self.beat(state, errors, input_time_ns);
        true
    }

    /// When the next [`HeartbeatTx::tick`] beats, ns (for a loop that sleeps until then).
    pub fn next_due_ns(&self) -> u64 {
        self.next_ns
    }

    /// Publishes one beat now (e.g. `Starting`, or `Stopping` on the way out).
    pub fn beat(&mut self, state: crate::ProcessState, errors: u64, input_time_ns: u64) {
        let mut hb = crate::Heartbeat::new(self.kind, self.pid, state);
        hb.errors = errors;
        let _ = self.tx.publish(hb, input_time_ns);
    }
}

/// What ended a [`wait_for_notification`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// The listener was notified; its notifications were consumed.
    Notified {
        /// Notifications collected (several publishes may share one wake-up).
        notifications: u64,
    },
    /// The timeout passed without a notification.
    Timeout,
    /// SIGTERM (or SIGINT via iceoryx2's handler) requested termination.
    TerminationRequest,
    /// A signal interrupted the wait.
    Interrupt,
}

/// Waits until `listener` (attached to `waitset` as `guard`) is notified or `timeout` passes,
/// and consumes the listener's notifications before returning, so a sample published after
/// this call returns wakes the next call.
///
/// # Errors
/// [`IpcError::WaitSetRun`] or [`IpcError::ListenerWait`] from iceoryx2.
pub fn wait_for_notification<S: Service>(
    waitset: &WaitSet<S>,
    guard: &WaitSetGuard<'_, '_, S>,
    listener: &Listener<S>,
    timeout: Duration,
) -> Result<Wake, IpcError> {
    let mut notified = false;
    let result = waitset.wait_and_process_once_with_timeout(
        |id| {
            if id.has_event_from(guard) {
                notified = true;
            }
            CallbackProgression::Continue
        },
        timeout,
    )?;
    match result {
        WaitSetRunResult::TerminationRequest => Ok(Wake::TerminationRequest),
        WaitSetRunResult::Interrupt => Ok(Wake::Interrupt),
        WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => {
            if notified {
                let notifications = listener.try_wait(|_| {})?;
                Ok(Wake::Notified { notifications })
            } else {
                Ok(Wake::Timeout)
            }
        }
    }
}

/// Liveness of a node as iceoryx2 sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Liveness {
    /// Its process is running.
    Alive,
    /// Its process died without cleaning up; [`cleanup_dead_nodes`] removes its resources.
    Dead,
    /// This process may not inspect it.
    Inaccessible,
    /// Its resources are inconsistent.
    Undefined,
}

/// One node found by [`list_nodes`] or removed by [`cleanup_dead_nodes`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// Its name ([`node_name`] for our processes); empty when unreadable.
    pub name: String,
    /// Its process id, when readable.
    pub pid: Option<i32>,
    /// Alive, dead, ...
    pub liveness: Liveness,
}

fn details_of(view: &impl NodeView) -> (String, Option<i32>) {
    match view.details() {
        Some(d) => (d.name().as_str().to_string(), Some(d.process_id().value())),
        None => (String::new(), None),
    }
}

/// Every iceoryx2 node on this machine (all instances, all programs using the global config).
///
/// # Errors
/// [`NodeListFailure`] from iceoryx2.
pub fn list_nodes<S: Service>() -> Result<Vec<NodeInfo>, NodeListFailure> {
    let mut nodes = Vec::new();
    Node::<S>::list(Config::global_config(), |state| {
        let (name, pid, liveness) = match &state {
            NodeState::Alive(v) => {
                let (n, p) = details_of(v);
                (n, p, Liveness::Alive)
            }
            NodeState::Dead(v) => {
                let (n, p) = details_of(v);
                (n, p, Liveness::Dead)
            }
            NodeState::Inaccessible(_) => (String::new(), None, Liveness::Inaccessible),
            NodeState::Undefined(_) => (String::new(), None, Liveness::Undefined),
        };
        nodes.push(NodeInfo {
            name,
            pid,
            liveness,
        });
        CallbackProgression::Continue
    })?;
    Ok(nodes)
}

/// A dead node [`cleanup_dead_nodes`] tried to remove.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeadNode {
    /// Its name; empty when unreadable.
    pub name: String,
    /// Its process id, when readable.
    pub pid: Option<i32>,
    /// `Ok` when its resources are gone (removed now or already by someone else).
    pub result: Result<(), NodeCleanupFailure>,
}

/// Removes the stale resources (shared memory, ports, service registrations) of every dead
/// node on the machine, whichever instance it belonged to: the supervisor's call after a child
/// died. Returns what it found, for the log.
///
/// iceoryx2 also cleans dead nodes when a node is created, so a node found dead here may
/// already be gone; that counts as success.
///
/// # Errors
/// [`NodeListFailure`] when the nodes cannot be listed.
pub fn cleanup_dead_nodes<S: Service>() -> Result<Vec<DeadNode>, NodeListFailure> {
    let mut removed = Vec::new();
    Node::<S>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            let (name, pid) = details_of(&view);
            let result = match view.try_remove_stale_resources() {
                Ok(()) | Err(NodeCleanupFailure::ResourcesAlreadyCleanedUp) => Ok(()),
                Err(e) => Err(e),
            };
            removed.push(DeadNode { name, pid, result });
        }
        CallbackProgression::Continue
    })?;
    Ok(removed)
}
