//! `#[repr(C)]` zero-copy message types and service names shared by every process.
//!
//! The controller is a set of OS processes that exchange fixed-size samples through iceoryx2
//! shared memory (ARCHITECTURE.md sections 3 and 10). This crate is the contract between them:
//!
//! - [`messages`]: the message types, each `#[repr(C)]`, `Copy`, fixed-size,
//!   `ZeroCopySend`, with a versioned type name (`"JointTargets.v1"`), a unit in every field's
//!   documentation and a compile-time size assertion; enumerations travel as `u8` codes
//!   ([`codes`]) and decode with `TryFrom`, so a bad byte is an error, never undefined
//!   behaviour or a panic.
//! - [`names`]: topics, instance names and the service names built from them.
//! - [`qos`]: the quality of service of every service.
//! - `ipc` (feature `std`): thin iceoryx2 helpers so every process opens nodes, services and
//!   ports the same way, reads the latest sample the same way and stamps what it publishes the
//!   same way.
//!
//! Without the `std` feature the crate is `no_std` and depends only on the `ZeroCopySend`
//! derive and trait (`iceoryx2-bb-derive-macros`, `iceoryx2-bb-elementary-traits`); it builds
//! for `thumbv6m-none-eabi`.
//!
//! # Process graph
//!
//! Service names are shown for instance `main`; each pub/sub service carries one message type.
//!
//! ```text
//!  PC --TCP--> teleop                                       supervisor <-- heartbeat -- every process
//!                |  hexapod/main/teleop_command             (Heartbeat)
//!                |  TeleopCommand
//!                v
//!              gait   (WaitSet interval, T_s = 10 ms; reads the latest command each step)
//!                |  hexapod/main/gait/state                 GaitState (its whole state after
//!                |                                          each step: for a swap successor)
//!                |  hexapod/main/foot_targets               FootTargets
//!                |  hexapod/main/foot_targets/event         wake-up, ik waits on it
//!                v
//!               ik    (WaitSet on the event with a timeout; publishes at once)
//!                |  hexapod/main/joint_targets              JointTargets
//!                |  hexapod/main/joint_targets/event        wake-up, for readers that wait
//!                v
//!               bus   (real-time thread: latest sample at each cycle start, never waits)
//!                |---> hexapod/main/servo_feedback          ServoFeedback
//!                |---> hexapod/main/bus_stats               BusStats (one per cycle)
//!                v
//!         UART: 30 servos (or servo-sim on a pty)
//! ```
//!
//! # Stamping rules
//!
//! Every message starts with a [`Stamp`]; `ipc::StampedPublisher` applies these rules.
//!
//! - `seq`: per publisher, 1 for the first sample and +1 for each next one. A reader that sees
//!   a gap missed samples (overwritten in its queue); a drop to a smaller number means the
//!   publisher restarted.
//! - `input_time_ns`: CLOCK_MONOTONIC ns at which teleop received the input line (taken when
//!   the line is read, before parsing). Every downstream stage copies the value of the input it
//!   computed from: gait from the teleop command applied in that step (also while it holds or
//!   ramps down a stale command), ik from the foot targets it solved, the bus into
//!   `ServoFeedback` and `BusStats` from the joint targets in use. 0 means "derives from no
//!   teleop input" (gait before the first command). A built-in command source (the demo path)
//!   stamps the time it generated each command, as teleop would.
//! - `publish_time_ns`: CLOCK_MONOTONIC ns just before the sample is sent.
//!
//! So the input-to-wire latency is the time of a frame's first byte minus `input_time_ns` of
//! the first joint targets carrying a new `input_time_ns`, and the per-stage breakdown
//! (teleop -> gait -> ik -> bus) is the difference of `publish_time_ns` between the first
//! samples of each topic carrying the same `input_time_ns`. All processes run on one machine,
//! so CLOCK_MONOTONIC readings compare directly (`ipc::monotonic_ns`).
//!
//! # Quality of service
//!
//! Chosen for a control path where the newest value matters and nothing may block
//! ([`Topic::qos`], [`Topic::event_qos`]):
//!
//! - **Safe overflow** on every service: a full subscriber queue drops its oldest sample. A
//!   slow, suspended or dead reader (a monitor, a crashed process) can never stall a publisher.
//! - **History 1**: a reader that connects late or restarts gets the newest sample at once (a
//!   restarted bus has targets before the next ik cycle). Readers judge freshness by the
//!   stamps (watchdogs of ARCHITECTURE.md section 11), never by arrival.
//! - **Queue of 4** on the control topics: consumers want the latest value, so the queue is
//!   short and the drain of `ipc::latest` stays bounded; 4 leaves room for two
//!   publishers during an overlap. `BusStats` queues 256 (every cycle's statistics reach a
//!   reader that drains a few times a second: more than 2 s at 111 cycles/s), `Heartbeat` 64.
//! - **Two publishers** per topic (sixteen for heartbeats): make-before-break hot swap of
//!   teleop (ARCHITECTURE.md section 10), and a restarted process whose killed predecessor's
//!   port is not cleaned up yet.
//! - **Eight subscribers**, sixteen nodes: the consumer plus the supervisor, status tools,
//!   benches and tests.
//! - **Two borrowed samples**: `latest` copies each sample out and releases it at once.
//! - Events: four notifiers and four listeners per service; event id [`NEW_SAMPLE_EVENT`]
//!   means "a new sample was published".
//!
//! # Instances
//!
//! Every service name is `hexapod/<instance>/<topic>` (and `.../<topic>/event`). The default
//! instance is `main`; the supervisor hands its instance to the processes it starts (for
//! example through [`INSTANCE_ENV`]). Process sets with different instances share no service,
//! so tests run in parallel, each with a unique instance such as `t<pid>-<counter>`. Node names
//! are `hexapod/<instance>/<process>/<pid>`, so `iox2 node list` shows who is who.
#![cfg_attr(not(any(test, feature = "std")), no_std)]

pub mod codes;
pub mod messages;
pub mod names;
pub mod qos;

#[cfg(feature = "std")]
pub mod ipc;

pub use codes::{
    BusState, Gait, IkStatus, LinkState, LogLevel, ProcessKind, ProcessState, ServoErrorCode,
    UnknownCode, UnknownGait,
};
pub use messages::{
    clamp, gait_flags, gait_leg, gait_role, imu_source, BusStats, FootTargets, GaitLegState,
    GaitState, Heartbeat, Imu, JointTargets, LogLine, Message, Motion, Pose2, Sequencer,
    ServoFeedback, SimTruth, Stamp, TeleopCommand, Twist2, INPUTS_PER_STATS, JOINTS_PER_LEG, LEGS,
    LOG_TARGET_BYTES, LOG_TEXT_BYTES, NOT_AVAILABLE_US, NO_COUNTS, SERVOS,
};
pub use names::{
    event_service_name, service_name, suffix, Instance, InstanceNameError, ServiceNameBuf, Topic,
    DEFAULT_INSTANCE, EVENT_SUFFIX, INSTANCE_ENV, INSTANCE_MAX_LEN, SERVICE_PREFIX,
};
pub use qos::{EventQos, PubSubQos, NEW_SAMPLE_EVENT};
