//! The sans-IO bus scheduler: a state machine that decides which frame goes on the wire when.
//!
//! It owns no port and reads no clock. The shell (or a simulation in virtual time) drives it:
//!
//! ```text
//!   begin_cycle(now, targets) ─┐
//!                              v
//!   loop { match poll(now) {
//!       Transmit(t)   => write t.bytes to the port, then on_transmitted(time the write returned)
//!       WaitUntil(t)  => sleep until the absolute time t
//!       WaitRx{deadline} => read the port until bytes arrive or the deadline; on_rx_bytes(bytes, now)
//!       CycleDone(r)  => publish feedback and statistics; begin_cycle(now, latest targets)
//!       Idle          => begin_cycle(now, latest targets)
//!   } }
//! ```
//!
//! All times are microseconds on one monotonic time base chosen by the caller (the shell uses
//! CLOCK_MONOTONIC, simulations a virtual clock). See the crate documentation for the cycle
//! layout, the rules and the safety states.

use rt_config::JointConfig;
use rt_config::{BusProtocol, EchoMode};
use servo_fw::protocol::ErrorCode;
use servo_fw::protocol::HEADER;
use servo_fw::registers::Register;

use crate::rules::{frame_us, Rules};
use crate::trace::{CheckConfig, CheckEvent, Checker, Dir};
use crate::wire::{self, ResponseReceiver, RxEvent};
pub use crate::wire::{FrameKind, MAX_FRAME_LEN};

mod resume;
mod state;
pub use resume::{Resume, MEASURE_CYCLES_MAX, RESUME_DEG_PER_S};
pub use state::{EchoState, SchedulerState, StateError};

/// Most servos one bus drives: the robot's ([`shm_types::SERVOS`]).
pub const MAX_SERVOS: usize = shm_types::SERVOS;
/// Input latencies one [`CycleReport`] holds (inputs arrive at most every few ms; a cycle
/// is about 10 ms): as many as one `BusStats` sample reports.
pub const MAX_INPUTS_PER_CYCLE: usize = shm_types::INPUTS_PER_STATS;
/// Longest frame plan of one cycle: a primary frame and an extra frame per servo, plus one
/// retry per servo.
const MAX_PLAN: usize = 3 * MAX_SERVOS;
/// Echoes that may be outstanding at once (frames sent whose echo has not fully come back):
/// a whole cycle's worth, so a slow receive path (a loaded machine, a USB adapter) delays the
/// echo check without turning late echoes into collisions.
const ECHO_DEPTH: usize = 2 * MAX_SERVOS;
/// Bytes of expired echoes still expected (a few frames' worth; more is forgotten).
const LATE_ECHO_BYTES: usize = 4 * MAX_FRAME_LEN;
/// Wire events buffered for the trace recorder between two drains.
const TAP_DEPTH: usize = 8;

/// Everything the scheduler needs to know about the line and the policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScheduleConfig {
    /// Line speed, baud.
    pub baud: u32,
    /// Spacing rules kept on the line and per servo.
    pub rules: Rules,
    /// How the line echoes what the host sends.
    pub echo: EchoMode,
    /// A read holds the line until its response ends or this long after the request ended, µs.
    pub response_timeout_us: u32,
    /// The echo of a frame must be complete this long after the frame's nominal end, µs, or
    /// the frame counts as a collision (echo mode only).
    pub echo_timeout_us: u32,
    /// Reads added to each cycle, rotating over the servos (at most one per servo a cycle).
    pub reads_per_cycle: u8,
    /// Include current reads in the rotation.
    pub read_current: bool,
    /// With `read_current`, every `current_every`-th pass of the rotation over the servos reads
    /// current instead of present position (2: alternate passes).
    pub current_every: u8,
    /// How often a failed frame (collision, timeout, CRC error, servo-reported request CRC
    /// error) is re-queued at the end of its cycle.
    pub max_retries: u8,
    /// Joint targets older than this are held (reported as [`SafetyState::Holding`]), µs.
    pub hold_after_us: u64,
    /// Joint targets older than this turn the motors off; `None`: hold forever, µs.
    pub motors_off_after_us: Option<u64>,
    /// Length of a cycle that has nothing to send (all targets invalid, no reads), µs.
    pub idle_cycle_us: u64,
    /// The servo protocol to speak: `Auto` and `Sync` read every servo's protocol version
    /// (register 13) in a first cycle, `Thesis` starts at once.
    pub protocol: BusProtocol,
    /// Sync protocol: a sync read of all positions every this many cycles (0: never).
    pub sync_read_every: u8,
    /// Controller settings broadcast in every enabling cycle (`[bus.gains]`; none set: none
    /// written, the servos keep their power-up values).
    pub gains: rt_config::ServoGains,
    /// Failed reads in a row (timeouts, missing sync-read responses) after which a servo is
    /// marked offline ([`ServoHealth::Offline`]): out of the reads, probed at a low rate.
    pub offline_after: u8,
    /// An offline servo is probed (one position read) every this many cycles; with several
    /// offline, one probe a cycle in turn.
    pub probe_every: u16,
    /// While the motors run, one servo's motor enable (register 5) is read every this many
    /// cycles, in turn (0: never): a 0 means the servo was reset (a brown-out) and every
    /// servo is re-initialised ([`Scheduler::reinitialise`]).
    pub enable_check_every: u16,
}

/// Default [`ScheduleConfig::offline_after`]: three failed reads in a row.
pub const DEFAULT_OFFLINE_AFTER: u8 = 3;
/// Default [`ScheduleConfig::probe_every`]: 10 cycles, about 0.1 s.
pub const DEFAULT_PROBE_EVERY: u16 = 10;
/// Default [`ScheduleConfig::enable_check_every`]: 5 cycles, about 50 ms.
pub const DEFAULT_ENABLE_CHECK_EVERY: u16 = 5;

impl ScheduleConfig {
    /// The scheduler settings of a bus and safety configuration.
    pub fn from_config(bus: &rt_config::BusConfig, safety: &rt_config::SafetyConfig) -> Self {
        ScheduleConfig {
            baud: bus.baud,
            rules: Rules::from(bus),
            echo: bus.echo,
            response_timeout_us: bus.response_timeout_us,
            echo_timeout_us: DEFAULT_ECHO_TIMEOUT_US,
            reads_per_cycle: bus.reads_per_cycle,
            read_current: bus.read_current,
            current_every: 2,
            max_retries: 1,
            hold_after_us: u64::from(safety.joint_hold_ms) * 1000,
            motors_off_after_us: safety
                .motors_off_enabled
                .then(|| u64::from(safety.motors_off_ms) * 1000),
            idle_cycle_us: 9000,
            protocol: bus.protocol,
            sync_read_every: bus.sync_read_every,
            gains: bus.gains,
            offline_after: bus.offline_after,
            probe_every: bus.probe_every,
            enable_check_every: bus.enable_check_every,
        }
    }
}

/// Default echo timeout, µs: generous, it only bounds how late a missing echo is noticed.
pub const DEFAULT_ECHO_TIMEOUT_US: u32 = 2000;

impl Default for ScheduleConfig {
    fn default() -> Self {
        ScheduleConfig {
            baud: 1_000_000,
            rules: Rules::THESIS,
            echo: EchoMode::Echo,
            response_timeout_us: 1000,
            echo_timeout_us: DEFAULT_ECHO_TIMEOUT_US,
            reads_per_cycle: 2,
            read_current: true,
            current_every: 2,
            max_retries: 1,
            hold_after_us: 100_000,
            motors_off_after_us: Some(2_000_000),
            idle_cycle_us: 9000,
            protocol: BusProtocol::Thesis,
            gains: rt_config::ServoGains::default(),
            sync_read_every: 1,
            offline_after: DEFAULT_OFFLINE_AFTER,
            probe_every: DEFAULT_PROBE_EVERY,
            enable_check_every: DEFAULT_ENABLE_CHECK_EVERY,
        }
    }
}

/// Errors of the scheduler's API.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ScheduleError {
    /// No servos, or more than [`MAX_SERVOS`].
    ServoCount(usize),
    /// Two servos share a bus ID, or an ID is the broadcast ID.
    BadServoId(u8),
    /// The baud rate is zero.
    ZeroBaud,
    /// `begin_cycle` while a cycle is still in progress.
    CycleInProgress,
    /// The joint targets hold a different number of angles than there are servos.
    TargetCount {
        /// Angles given.
        given: usize,
        /// Servos on the bus.
        servos: usize,
    },
    /// `protocol = "sync"`, but a servo did not answer protocol version 2 at start.
    SyncRefused {
        /// The servo's bus ID.
        id: u8,
        /// Its answer to the read of register 13 (1 also for an old servo's error 3), `None`
        /// for no answer.
        version: Option<u8>,
    },
}

impl core::fmt::Display for ScheduleError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ScheduleError::ServoCount(n) => {
                write!(f, "{n} servos configured, expected 1..={MAX_SERVOS}")
            }
            ScheduleError::BadServoId(id) => {
                write!(f, "servo ID {id} is duplicated or the broadcast ID")
            }
            ScheduleError::ZeroBaud => f.write_str("baud rate is zero"),
            ScheduleError::CycleInProgress => f.write_str("a cycle is still in progress"),
            ScheduleError::TargetCount { given, servos } => {
                write!(f, "{given} joint angles for {servos} servos")
            }
            ScheduleError::SyncRefused { id, version } => {
                write!(f, "bus.protocol = \"sync\", but servo {id} ")?;
                match version {
                    Some(v) => write!(f, "reports protocol version {v} (register 13)")?,
                    None => f.write_str("did not answer the read of its protocol version")?,
                }
                f.write_str(": it has no sync frames; use protocol = \"auto\" or \"thesis\"")
            }
        }
    }
}

impl core::error::Error for ScheduleError {}

/// The safety state of the bus (ARCHITECTURE.md section 11).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum SafetyState {
    /// No joint targets seen yet: the motors are kept off, feedback reads continue.
    #[default]
    NoTargets,
    /// Fresh targets after motors-off: this cycle writes the targets (motors still off).
    Enabling,
    /// Second cycle of re-enabling: targets again, plus motor-enable writes placed where each
    /// servo's busy window after its target write has passed.
    Enabled,
    /// Targets fresh; written every cycle.
    Active,
    /// Targets stale (older than the hold limit): the last targets are written again.
    Holding,
    /// Targets older than the motors-off limit: motor-enable = 0 written every cycle.
    MotorsOff,
}

impl SafetyState {
    /// Short lower-case name, for status lines.
    pub fn as_str(self) -> &'static str {
        match self {
            SafetyState::NoTargets => "no-targets",
            SafetyState::Enabling => "enabling",
            SafetyState::Enabled => "enabled",
            SafetyState::Active => "active",
            SafetyState::Holding => "holding",
            SafetyState::MotorsOff => "motors-off",
        }
    }
}

/// The protocol the scheduler speaks (see [`ScheduleConfig::protocol`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum ProtocolStatus {
    /// The first cycle: reading every servo's protocol version.
    Probing,
    /// The thesis protocol: one frame per servo.
    Thesis,
    /// Sync write and sync read.
    Sync,
    /// `protocol = "sync"` and a servo lacks it: no cycle runs
    /// ([`ScheduleError::SyncRefused`]).
    Refused {
        /// The first servo (bus order) that did not answer version 2.
        id: u8,
        /// Its answer, `None` for none.
        version: Option<u8>,
    },
}

impl ProtocolStatus {
    /// Short lower-case name, for status lines.
    pub fn as_str(self) -> &'static str {
        match self {
            ProtocolStatus::Probing => "probing",
            ProtocolStatus::Thesis => "thesis",
            ProtocolStatus::Sync => "sync",
            ProtocolStatus::Refused { .. } => "refused",
        }
    }
}

/// Which frame a [`Transmit`] carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameInfo {
    /// Index of the servo in bus order (0 = leg 1 joint 1; 0 for a sync frame).
    pub servo: u8,
    /// The servo's bus ID (the broadcast ID for a sync frame).
    pub id: u8,
    /// What the frame does.
    pub kind: FrameKind,
    /// 0 for the first attempt, 1.. for retries.
    pub attempt: u8,
}

/// A frame to put on the wire now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transmit<'a> {
    /// The encoded frame.
    pub bytes: &'a [u8],
    /// What it is.
    pub frame: FrameInfo,
    /// The servo will answer (the line is held until the answer or a timeout).
    pub expects_response: bool,
}

/// What the shell must do next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action<'a> {
    /// A target write is due now: hand over the latest joint targets with
    /// [`Scheduler::offer_targets`] (`None` when nothing new arrived), then poll. So new
    /// targets reach the wire in the next frame slot, not at the next cycle.
    Targets,
    /// Write these bytes now, then report the time with [`Scheduler::on_transmitted`].
    Transmit(Transmit<'a>),
    /// Nothing is expected from the line; sleep until this absolute time, then poll.
    WaitUntil(u64),
    /// Bytes are expected (an echo or a response): read the port until bytes arrive or the
    /// deadline passes, hand them to [`Scheduler::on_rx_bytes`], then poll.
    WaitRx {
        /// Poll again at this time at the latest.
        deadline: u64,
    },
    /// The cycle is complete. Publish feedback and statistics, then call
    /// [`Scheduler::begin_cycle`].
    CycleDone(CycleReport),
    /// No cycle is in progress: call [`Scheduler::begin_cycle`].
    Idle,
}

/// Joint targets handed to [`Scheduler::begin_cycle`] and [`Scheduler::offer_targets`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetsIn<'a> {
    /// Sequence number of the sample; a new value means fresh targets.
    pub seq: u64,
    /// CLOCK_MONOTONIC time of the teleop input the targets derive from, ns (0: unknown).
    pub input_time_ns: u64,
    /// Joint angles Θ in bus order, radians (one per servo).
    pub angles_rad: &'a [f64],
}

/// Cumulative counters since the scheduler was created.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Counters {
    /// Cycles completed.
    pub cycles: u64,
    /// Frames sent.
    pub frames_tx: u64,
    /// Valid responses received.
    pub responses: u64,
    /// Response frames with a bad CRC.
    pub crc_errors: u64,
    /// Reads whose response did not arrive before the timeout.
    pub timeouts: u64,
    /// Frames re-queued after a failure.
    pub retries: u64,
    /// Joint angles clamped to a joint's limits.
    pub clamps: u64,
    /// Joint angles that were NaN or infinite (the servo keeps its previous target).
    pub invalid_targets: u64,
    /// Frames that started before the rules allowed (a self-check: the scheduler never plans
    /// such a frame, so this counts a shell that reports impossible times).
    pub rule_violations: u64,
    /// Echo mismatches or missing echoes (echo mode).
    pub collisions: u64,
    /// Responses from the wrong servo, of the wrong length, or reporting an error.
    pub bad_responses: u64,
    /// Bytes received when no echo or response was expected.
    pub stray_bytes: u64,
    /// Wire events lost because the tap was not drained.
    pub tap_overruns: u64,
    /// Bytes of echoes that came back after their echo timeout, consumed as echo (never
    /// recorded or parsed as servo bytes).
    pub late_echo_bytes: u64,
    /// Broadcast writes of `[bus.gains]` settings sent (each enabling cycle sends one per
    /// configured setting).
    pub gain_writes: u64,
    /// Times a servo was marked offline.
    pub offline_events: u64,
    /// Probe reads sent to offline servos.
    pub probes: u64,
    /// Servos re-initialised one by one after they came back ([`Scheduler::reinit_frames`]).
    pub servo_reinits: u64,
    /// Motor-enable reads that found a running servo's motor off (a reset, e.g. a
    /// brown-out): each re-initialises every servo.
    pub resets_detected: u64,
    /// Servos that became suspect of a reset while the motors ran: answering again after a
    /// missed read, or a position read further from the previous one than the servo can
    /// turn in between ([`POSITION_JUMP_DEG`]). Each gets its motor enable read in the next
    /// cycle.
    #[serde(default)]
    pub reset_suspects: u64,
    /// Of `reset_suspects`: the position jumps.
    #[serde(default)]
    pub position_jumps: u64,
    /// Bytes dropped after an echo that differed from what was sent, up to the next frame
    /// header (the rest of a damaged echo, or one shifted by a lost byte).
    #[serde(default)]
    pub echo_resync_bytes: u64,
}

/// A position read differing from the servo's previous one by more than this, plus what it
/// can turn in between at [`POSITION_JUMP_DEG_PER_S`], is a jump: the servo was reset (a
/// brown-out can come back with another reading) or the reading is wrong. Degrees.
pub const POSITION_JUMP_DEG: f64 = 5.0;
/// The fastest a servo is taken to turn for [`POSITION_JUMP_DEG`]: about 1.5 times the
/// RDS3225's no-load speed at 6 V (462°/s). Degrees per second.
pub const POSITION_JUMP_DEG_PER_S: f64 = 720.0;

/// Summary of one completed cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CycleReport {
    /// Cycle number, from 0.
    pub index: u64,
    /// Start of the cycle's first frame, µs.
    pub start_us: u64,
    /// End of the line's last use in this cycle (frame end, response end or timeout), µs.
    pub end_us: u64,
    /// Start of this cycle minus the start of the previous one, µs (0 for the first cycle).
    pub period_us: u64,
    /// Frames sent.
    pub frames: u16,
    /// Target positions sent (a sync write counts each servo it lists).
    pub target_writes: u16,
    /// Reads sent (a sync read counts each servo it lists).
    pub reads: u16,
    /// Valid responses received.
    pub responses: u16,
    /// Safety state the cycle ran in.
    pub safety: SafetyState,
    /// `seq` of the targets written (the last fresh sample).
    pub targets_seq: u64,
    /// Input-to-wire latencies of the teleop inputs that reached the wire in this cycle, ns:
    /// each input once, from its input time to the start of the first target write whose
    /// targets derive from it. The first [`MAX_INPUTS_PER_CYCLE`] of the cycle; the rest are
    /// counted in `inputs_on_wire` only.
    pub input_latency_ns: [u64; MAX_INPUTS_PER_CYCLE],
    /// The input time of each of them, ns (same index as `input_latency_ns`).
    pub input_time_ns: [u64; MAX_INPUTS_PER_CYCLE],
    /// Teleop inputs that reached the wire in this cycle.
    pub inputs_on_wire: u16,
    /// Largest frame-start lateness in the cycle (time a frame went out after the earliest
    /// time the rules allowed), µs.
    pub lateness_max_us: u64,
}

/// What the scheduler knows about one servo.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ServoState {
    /// Bus ID.
    pub id: u8,
    /// Target position last written or to be written, counts.
    pub target_counts: Option<u16>,
    /// Present position from the last position read, counts.
    pub position_counts: Option<u16>,
    /// When the position was received, µs.
    pub position_at_us: u64,
    /// Current from the last current read, A.
    pub current_a: Option<f32>,
    /// When the current was received, µs.
    pub current_at_us: u64,
    /// Error code of the last response (0 none, 1 request CRC, 2 protection, 3 invalid).
    pub error: u8,
    /// Last valid response from this servo, µs.
    pub last_response_us: Option<u64>,
    /// Reads of this servo that timed out in a row (in a sync read: its response missing).
    pub consecutive_timeouts: u32,
    /// Its answer to the read of the protocol version (register 13) at start: 1 or 2 (an old
    /// servo's error 3 is 1); `None` before, without an answer, or when not read.
    pub protocol_version: Option<u8>,
    /// Whether it answers (the health table).
    pub health: ServoHealth,
    /// When it was last marked offline, µs.
    pub offline_since_us: Option<u64>,
}

/// A servo's entry in the health table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum ServoHealth {
    /// Not heard yet.
    #[default]
    Unknown,
    /// Its last read was answered (or it failed fewer than `offline_after` in a row).
    Online,
    /// `offline_after` reads in a row failed: left out of the reads and the sync read,
    /// probed every `probe_every` cycles, re-initialised when it answers.
    Offline,
}

/// Most frames of one servo's re-initialisation ([`Scheduler::reinit_frames`]).
pub const REINIT_MAX: usize = 8;

/// The frames of one servo's re-initialisation, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReinitFrames {
    kinds: [FrameKind; REINIT_MAX],
    len: u8,
}

impl Default for ReinitFrames {
    fn default() -> Self {
        ReinitFrames {
            kinds: [FrameKind::ReadPosition; REINIT_MAX],
            len: 0,
        }
    }
}

impl ReinitFrames {
    /// Appends a frame (beyond [`REINIT_MAX`] it is dropped: a programming error caught by
    /// the tests).
    pub fn push(&mut self, kind: FrameKind) {
        debug_assert!(
            usize::from(self.len) < REINIT_MAX,
            "reinit sequence too long"
        );
        if usize::from(self.len) < REINIT_MAX {
            self.kinds[usize::from(self.len)] = kind;
            self.len += 1;
        }
    }

    /// The frames, in order.
    pub fn as_slice(&self) -> &[FrameKind] {
        &self.kinds[..usize::from(self.len)]
    }
}

/// A frame seen on the wire, for the trace recorder: the host's frames as sent (`tx`), the
/// servos' responses as received (echoes are checked, not recorded).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WireEvent {
    /// Start of the frame's first byte, µs (responses: estimated as the time the frame was
    /// complete minus its duration on the wire, but not before the request ended).
    pub t_us: u64,
    /// Sent by the host (true) or received (false).
    pub tx: bool,
    /// The first frame of a scheduler cycle (the trace marks it with a `# cycle` line).
    pub cycle_start: bool,
    /// Bytes used in `bytes`.
    pub len: u8,
    /// The frame bytes (garbage bytes that formed no frame are recorded as they came, the
    /// first [`MAX_FRAME_LEN`]).
    pub bytes: [u8; MAX_FRAME_LEN],
}

impl WireEvent {
    /// The frame bytes.
    pub fn frame(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }

    /// The trace record of this frame, at line `line` of the trace file.
    pub fn record(&self, line: usize) -> crate::trace::Record {
        crate::trace::Record {
            line,
            t_us: self.t_us,
            dir: if self.tx { Dir::Tx } else { Dir::Rx },
            bytes: self.frame().to_vec(),
            cycle_start: self.cycle_start,
            restart: false,
            handover: false,
        }
    }
}

/// The trace of `events` held in memory (what a checker or a test reads without a file):
/// records numbered from line 2, after the header.
pub fn trace_of(baud: u32, events: &[WireEvent]) -> crate::trace::Trace {
    let records = events
        .iter()
        .enumerate()
        .map(|(i, e)| e.record(i + 2))
        .collect();
    crate::trace::Trace::new(baud, records)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Planned {
    servo: u8,
    kind: FrameKind,
    attempt: u8,
}

const NO_FRAME: Planned = Planned {
    servo: 0,
    kind: FrameKind::ReadPosition,
    attempt: 0,
};

#[derive(Debug, Clone, Copy)]
struct Echo {
    bytes: [u8; MAX_FRAME_LEN],
    len: u8,
    got: u8,
    /// A byte already differed: only an echo handed over by a bus from before the echo
    /// resynchronisation (`SchedulerState`), which still counts it and retries its write when
    /// it completes. This bus ends an echo at its first differing byte instead.
    mismatch: bool,
    deadline: u64,
    frame: Planned,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Idle,
    Ready,
    AwaitResponse {
        frame: Planned,
        deadline: u64,
    },
    /// A sync read of every servo (bus order) ended at `end`; servo `next` answers next.
    AwaitSync {
        frame: Planned,
        end: u64,
        next: u8,
    },
}

#[derive(Debug, Clone, Copy)]
struct ServoSlot {
    joint: JointConfig,
    state: ServoState,
    /// Earliest start of the next frame to this servo.
    ready_at: u64,
    /// Next frame of its re-initialisation ([`Scheduler::reinit_frames`]), `None`: none due.
    reinit_step: Option<u8>,
    /// Suspect of a reset ([`Counters::reset_suspects`]): its motor enable is read in the
    /// next cycle.
    suspect: bool,
}

#[derive(Debug, Clone, Copy)]
struct LastTx {
    start: u64,
    end: u64,
    servo: u8,
    sync: bool,
}

/// The bus scheduler. See the module documentation for how to drive it.
#[derive(Debug, Clone)]
pub struct Scheduler {
    cfg: ScheduleConfig,
    n: usize,
    servos: [ServoSlot; MAX_SERVOS],
    safety: SafetyState,
    last_seq: Option<u64>,
    last_fresh_us: Option<u64>,
    input_time_ns: u64,
    /// The input whose latency was last reported (it has reached the wire).
    wire_input_ns: u64,
    /// Plan index for which the latest targets were last asked ([`Action::Targets`]).
    targets_asked: Option<usize>,
    plan: [Planned; MAX_PLAN],
    plan_len: usize,
    next: usize,
    read_cursor: u32,
    phase: Phase,
    line_free_us: Option<u64>,
    last_tx: Option<LastTx>,
    tx_buf: [u8; MAX_FRAME_LEN],
    echoes: [Echo; ECHO_DEPTH],
    echo_count: usize,
    /// The bytes still owed by echoes that expired (counted as collisions): if they arrive
    /// after all, late, they are consumed as echo, never taken for servo bytes.
    late_echo: [u8; LATE_ECHO_BYTES],
    late_echo_len: usize,
    /// An echo ended at a byte that differed from what was sent: the bytes after it are
    /// dropped until the next frame's header begins (see [`Scheduler::on_rx_bytes`]).
    echo_resync: bool,
    rx: ResponseReceiver,
    rx_raw: [u8; 32],
    rx_raw_len: usize,
    /// Earliest start of the next frame recorded in the current response window.
    rx_floor_us: u64,
    counters: Counters,
    cycle: CycleReport,
    cycle_started: bool,
    cycle_begin_us: u64,
    prev_cycle_start: Option<u64>,
    cycle_index: u64,
    checker: Checker,
    check_pending: Option<(u64, usize, [u8; MAX_FRAME_LEN])>,
    protocol: ProtocolStatus,
    /// Start of the last sync write, µs.
    last_sync_write_us: Option<u64>,
    /// Sync cycles planned (for `sync_read_every`).
    sync_cycles: u64,
    wire_frames: usize,
    tap_on: bool,
    /// The next transmitted frame is the first of a cycle.
    tap_cycle_mark: bool,
    tap: [WireEvent; TAP_DEPTH],
    tap_head: usize,
    tap_len: usize,
    /// The servos may have lost their state (a reopened port, a restarted simulator): the
    /// next cycle re-enables them as after motors-off.
    reinit: bool,
    /// Start from measured positions ([`Scheduler::start_from_measured`]).
    resume: Resume,
    /// Measuring cycles run so far ([`Resume::Measure`]).
    measure_cycles: u32,
    /// Ramp speed, counts per µs.
    resume_counts_per_us: f64,
    /// Per servo, while it ramps: the last value written and when.
    ramp: [resume::RampSlot; MAX_SERVOS],
    /// The servos (bus indices) listed in the sync read on the wire, in list order.
    sync_list: [u8; MAX_SERVOS],
    sync_len: u8,
    /// Rotation cursors of the probes and the motor-enable checks.
    probe_cursor: usize,
    check_cursor: usize,
}

impl Scheduler {
    /// A scheduler for the servos `joints` in bus order (each carries its bus ID and the
    /// joint-to-counts mapping).
    ///
    /// # Errors
    /// [`ScheduleError::ServoCount`] for no or too many servos, [`ScheduleError::BadServoId`]
    /// for a duplicated or broadcast ID, [`ScheduleError::ZeroBaud`].
    pub fn new(cfg: ScheduleConfig, joints: &[JointConfig]) -> Result<Self, ScheduleError> {
        if joints.is_empty() || joints.len() > MAX_SERVOS {
            return Err(ScheduleError::ServoCount(joints.len()));
        }
        if cfg.baud == 0 {
            return Err(ScheduleError::ZeroBaud);
        }
        for (i, j) in joints.iter().enumerate() {
            if j.servo_id == wire::BROADCAST_ID
                || joints[..i].iter().any(|k| k.servo_id == j.servo_id)
            {
                return Err(ScheduleError::BadServoId(j.servo_id));
            }
        }
        let blank = ServoSlot {
            joint: joints[0],
            state: ServoState::default(),
            ready_at: 0,
            reinit_step: None,
            suspect: false,
        };
        let mut servos = [blank; MAX_SERVOS];
        for (slot, j) in servos.iter_mut().zip(joints) {
            slot.joint = *j;
            slot.state.id = j.servo_id;
        }
        let echo = Echo {
            bytes: [0; MAX_FRAME_LEN],
            len: 0,
            got: 0,
            mismatch: false,
            deadline: 0,
            frame: NO_FRAME,
        };
        let ev = WireEvent {
            t_us: 0,
            tx: false,
            cycle_start: false,
            len: 0,
            bytes: [0; MAX_FRAME_LEN],
        };
        Ok(Scheduler {
            cfg,
            n: joints.len(),
            servos,
            safety: SafetyState::NoTargets,
            last_seq: None,
            last_fresh_us: None,
            input_time_ns: 0,
            wire_input_ns: 0,
            targets_asked: None,
            plan: [NO_FRAME; MAX_PLAN],
            plan_len: 0,
            next: 0,
            read_cursor: 0,
            phase: Phase::Idle,
            line_free_us: None,
            last_tx: None,
            tx_buf: [0; MAX_FRAME_LEN],
            echoes: [echo; ECHO_DEPTH],
            echo_count: 0,
            late_echo: [0; LATE_ECHO_BYTES],
            late_echo_len: 0,
            echo_resync: false,
            rx: ResponseReceiver::default(),
            rx_raw: [0; 32],
            rx_raw_len: 0,
            rx_floor_us: 0,
            counters: Counters::default(),
            cycle: CycleReport::default(),
            cycle_started: false,
            cycle_begin_us: 0,
            prev_cycle_start: None,
            cycle_index: 0,
            checker: Checker::new(CheckConfig {
                baud: cfg.baud,
                rules: cfg.rules,
            }),
            check_pending: None,
            protocol: match cfg.protocol {
                BusProtocol::Thesis => ProtocolStatus::Thesis,
                BusProtocol::Auto | BusProtocol::Sync => ProtocolStatus::Probing,
            },
            last_sync_write_us: None,
            sync_cycles: 0,
            wire_frames: 0,
            tap_on: false,
            tap_cycle_mark: false,
            tap: [ev; TAP_DEPTH],
            tap_head: 0,
            tap_len: 0,
            reinit: false,
            resume: Resume::Off,
            measure_cycles: 0,
            resume_counts_per_us: 0.0,
            ramp: [None; MAX_SERVOS],
            sync_list: [0; MAX_SERVOS],
            sync_len: 0,
            probe_cursor: 0,
            check_cursor: 0,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ScheduleConfig {
        &self.cfg
    }

    /// Number of servos on the bus.
    pub fn servo_count(&self) -> usize {
        self.n
    }

    /// Cumulative counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Per-servo state (targets and feedback), in bus order.
    pub fn servos(&self) -> impl ExactSizeIterator<Item = &ServoState> + '_ {
        self.servos[..self.n].iter().map(|s| &s.state)
    }

    /// The state of servo `index` (bus order), if it exists.
    pub fn servo(&self, index: usize) -> Option<&ServoState> {
        self.servos[..self.n].get(index).map(|s| &s.state)
    }

    /// The current safety state.
    pub fn safety(&self) -> SafetyState {
        self.safety
    }

    /// The protocol in use (decided after the first cycle unless configured `thesis`).
    pub fn protocol(&self) -> ProtocolStatus {
        self.protocol
    }

    /// Turns the wire tap on or off. When on, every frame sent and every response received is
    /// queued as a [`WireEvent`] for [`Scheduler::pop_wire_event`]; drain it after every call,
    /// or events are lost (counted in [`Counters::tap_overruns`]).
    pub fn set_wire_tap(&mut self, on: bool) {
        self.tap_on = on;
        self.tap_len = 0;
    }

    /// The oldest queued wire event.
    pub fn pop_wire_event(&mut self) -> Option<WireEvent> {
        if self.tap_len == 0 {
            return None;
        }
        let ev = self.tap[self.tap_head];
        self.tap_head = (self.tap_head + 1) % TAP_DEPTH;
        self.tap_len -= 1;
        Some(ev)
    }

    /// Feeds the online rule checker the host frame sent last (its start is final once the
    /// shell reported the write or anything else happened since).
    fn flush_check(&mut self) {
        if let Some((t, len, bytes)) = self.check_pending.take() {
            self.check(t, Dir::Tx, &bytes[..len]);
        }
    }

    fn check(&mut self, t_us: u64, dir: Dir, bytes: &[u8]) {
        self.wire_frames += 1;
        let violations = &mut self.counters.rule_violations;
        self.checker.feed(self.wire_frames, t_us, dir, bytes, |e| {
            // Bad frames are counted where they are received (CRC errors); this counter is
            // for the timing rules.
            if let CheckEvent::Violation(v) = e {
                if v.is_timing() {
                    *violations += 1;
                }
            }
        });
    }

    /// Records a received frame (or garbage): rule checker and wire tap.
    fn record_rx(&mut self, t_us: u64, bytes: &[u8]) {
        self.flush_check();
        self.check(t_us, Dir::Rx, bytes);
        self.tap_push(t_us, false, bytes);
    }

    fn tap_push(&mut self, t_us: u64, tx: bool, bytes: &[u8]) {
        if !self.tap_on || bytes.is_empty() {
            return;
        }
        if self.tap_len == TAP_DEPTH {
            self.counters.tap_overruns += 1;
            self.tap_head = (self.tap_head + 1) % TAP_DEPTH;
            self.tap_len -= 1;
        }
        let mut ev = WireEvent {
            t_us,
            tx,
            cycle_start: tx && core::mem::take(&mut self.tap_cycle_mark),
            len: 0,
            bytes: [0; MAX_FRAME_LEN],
        };
        let n = bytes.len().min(ev.bytes.len());
        ev.bytes[..n].copy_from_slice(&bytes[..n]);
        ev.len = n as u8;
        let slot = (self.tap_head + self.tap_len) % TAP_DEPTH;
        self.tap[slot] = ev;
        self.tap_len += 1;
    }

    /// Starts a cycle at `now` with the latest joint targets (`None`: none received yet).
    ///
    /// A sample whose `seq` differs from the last one is fresh: its angles are converted to
    /// counts through each joint's mapping (clamped to the limits, each clamp counted; a NaN
    /// or infinite angle is counted and the servo keeps its previous target). The age of the
    /// last fresh sample decides the safety state, which decides the cycle's frames.
    ///
    /// # Errors
    /// [`ScheduleError::CycleInProgress`] when the previous cycle has not finished;
    /// [`ScheduleError::TargetCount`] when the sample's angle count differs from the servo
    /// count (the sample is ignored, the cycle is not started).
    pub fn begin_cycle(
        &mut self,
        now: u64,
        targets: Option<TargetsIn<'_>>,
    ) -> Result<(), ScheduleError> {
        if self.phase != Phase::Idle {
            return Err(ScheduleError::CycleInProgress);
        }
        if let ProtocolStatus::Refused { id, version } = self.protocol {
            return Err(ScheduleError::SyncRefused { id, version });
        }
        // The probe cycle writes no target: its sample is left for the next cycle, so the
        // safety states run as without it (targets a whole cycle before the motors go on).
        let probing = self.protocol == ProtocolStatus::Probing || self.resume == Resume::Measure;
        let fresh = match targets {
            Some(t) if !probing => self.take_targets(now, t)?,
            _ => false,
        };
        if !probing {
            self.safety = self.next_safety(now, fresh);
            if core::mem::take(&mut self.reinit) && self.safety_running() {
                self.safety = SafetyState::Enabling;
            }
        }
        self.build_plan();
        self.phase = Phase::Ready;
        self.targets_asked = None;
        self.cycle = CycleReport {
            index: self.cycle_index,
            safety: self.safety,
            targets_seq: self.last_seq.unwrap_or(0),
            ..CycleReport::default()
        };
        self.cycle_started = false;
        self.cycle_begin_us = now;
        Ok(())
    }

    /// Hands over the latest joint targets after [`Action::Targets`], right before a target
    /// write (`None`: nothing new). A fresh sample is taken as in [`Scheduler::begin_cycle`];
    /// the target writes from here on carry it, this one first. The safety state changes
    /// only at cycle starts.
    ///
    /// # Errors
    /// [`ScheduleError::TargetCount`] when the sample's angle count differs from the servo
    /// count (the sample is ignored).
    pub fn offer_targets(
        &mut self,
        now: u64,
        targets: Option<TargetsIn<'_>>,
    ) -> Result<(), ScheduleError> {
        if let Some(t) = targets {
            self.take_targets(now, t)?;
            self.cycle.targets_seq = self.last_seq.unwrap_or(0);
        }
        Ok(())
    }

    /// Takes a sample; returns whether it was fresh.
    fn take_targets(&mut self, now: u64, t: TargetsIn<'_>) -> Result<bool, ScheduleError> {
        if t.angles_rad.len() != self.n {
            return Err(ScheduleError::TargetCount {
                given: t.angles_rad.len(),
                servos: self.n,
            });
        }
        if self.last_seq == Some(t.seq) {
            return Ok(false);
        }
        self.last_seq = Some(t.seq);
        self.last_fresh_us = Some(now);
        self.input_time_ns = t.input_time_ns;
        for (slot, &a) in self.servos[..self.n].iter_mut().zip(t.angles_rad) {
            if !a.is_finite() {
                self.counters.invalid_targets += 1;
                continue;
            }
            let c = slot.joint.theta_to_counts(a);
            if c.clamped {
                self.counters.clamps += 1;
            }
            slot.state.target_counts = Some(c.counts);
        }
        Ok(true)
    }

    /// Re-initialises the servos from the next cycle on, as after motors-off: a cycle of
    /// target writes (motors still off), then a cycle that adds the motor-enable writes. For
    /// servos that may have lost their RAM registers: a reopened port, a restarted simulator,
    /// a brown-out. Without targets (or with the motors off) nothing changes: those states
    /// already write what a powered-up servo needs.
    ///
    /// What the health table knew is void too: offline servos become unknown and are read
    /// again at once (not one probe at a time), so a bus whose line came back is whole again
    /// within a rotation.
    pub fn reinitialise(&mut self) {
        self.reinit = true;
        for slot in &mut self.servos[..self.n] {
            if slot.state.health == ServoHealth::Offline {
                slot.state.health = ServoHealth::Unknown;
                slot.state.consecutive_timeouts = 0;
            }
            slot.reinit_step = None;
            slot.suspect = false;
        }
    }

    fn safety_running(&self) -> bool {
        matches!(
            self.safety,
            SafetyState::Enabled | SafetyState::Active | SafetyState::Holding
        )
    }

    fn next_safety(&self, now: u64, fresh: bool) -> SafetyState {
        let Some(t0) = self.last_fresh_us else {
            return SafetyState::NoTargets;
        };
        let age = now.saturating_sub(t0);
        if self.cfg.motors_off_after_us.is_some_and(|off| age > off) {
            return SafetyState::MotorsOff;
        }
        let running = if age > self.cfg.hold_after_us {
            SafetyState::Holding
        } else {
            SafetyState::Active
        };
        match self.safety {
            SafetyState::NoTargets | SafetyState::MotorsOff => {
                if fresh {
                    SafetyState::Enabling
                } else {
                    SafetyState::MotorsOff
                }
            }
            SafetyState::Enabling => SafetyState::Enabled,
            SafetyState::Enabled | SafetyState::Active | SafetyState::Holding => running,
        }
    }

    /// Lays out the cycle: the primary frame of every servo in bus order, and each extra
    /// frame (read or motor enable) of servo s right after the primary of servo (s + K) mod n,
    /// where K primaries are enough to cover s's busy window after its primary.
    fn build_plan(&mut self) {
        match self.protocol {
            ProtocolStatus::Probing => return self.build_probe_plan(),
            _ if self.resume == Resume::Measure => return self.build_measure_plan(),
            ProtocolStatus::Sync => return self.build_sync_plan(),
            ProtocolStatus::Thesis | ProtocolStatus::Refused { .. } => {}
        }
        let n = self.n;
        let motors_off = matches!(self.safety, SafetyState::NoTargets | SafetyState::MotorsOff);
        let primary_kind = |slot: &ServoSlot| -> Option<FrameKind> {
            if motors_off {
                Some(FrameKind::MotorEnable(false))
            } else {
                slot.state.target_counts.map(FrameKind::Target)
            }
        };
        // Extras by servo index.
        let mut extras: [Option<FrameKind>; MAX_SERVOS] = [None; MAX_SERVOS];
        if self.safety == SafetyState::Enabled {
            for (e, slot) in extras.iter_mut().zip(&self.servos[..n]) {
                if slot.state.target_counts.is_some() {
                    *e = Some(FrameKind::MotorEnable(true));
                }
            }
        } else {
            let reads = usize::from(self.cfg.reads_per_cycle).min(n);
            let every = u32::from(self.cfg.current_every.max(1));
            for _ in 0..reads {
                let c = self.read_cursor;
                self.read_cursor = self.read_cursor.wrapping_add(1);
                let servo = (c as usize) % n;
                if self.excluded(servo) {
                    // Offline: only probed (below).
                    continue;
                }
                let pass = c / n as u32;
                let current = self.cfg.read_current && pass % every == every - 1;
                extras[servo] = Some(if current {
                    FrameKind::ReadCurrent
                } else {
                    FrameKind::ReadPosition
                });
            }
        }
        // Re-initialisations, probes and motor-enable checks take a servo's extra slot.
        let special = self.special_frames();
        for (e, sp) in extras.iter_mut().zip(special.iter()).take(n) {
            if let Some(kind) = sp {
                if e.is_none_or(|k| k.is_read()) {
                    *e = Some(*kind);
                }
            }
        }
        // K: primaries after servo s's primary before s may be addressed again.
        let sample = if motors_off {
            FrameKind::MotorEnable(false)
        } else {
            FrameKind::Target(0)
        };
        let dur = frame_us(sample.request_len(1), self.cfg.baud);
        let slot_us = dur + u64::from(self.cfg.rules.inter_frame_gap_us);
        let busy = self.cfg.rules.busy_us(sample.is_target_write());
        let k = ((busy + dur).div_ceil(slot_us.max(1)) as usize).saturating_sub(1) % n;
        // Extra of servo s goes after primary p = (s + k) mod n, i.e. s = (p - k) mod n.
        self.plan_len = 0;
        self.next = 0;
        for p in 0..n {
            if let Some(kind) = primary_kind(&self.servos[p]) {
                self.push_plan(p, kind, 0);
            }
            let s = (p + n - k) % n;
            if let Some(kind) = extras[s] {
                self.push_plan(s, kind, 0);
            }
        }
        self.push_gain_writes();
    }

    /// In an enabling cycle (motors still off), the broadcast writes of the configured
    /// `[bus.gains]`, after the cycle's other frames; the next cycle enables the motors.
    /// Servos that lost their RAM registers (a re-initialisation) get them again this way.
    fn push_gain_writes(&mut self) {
        if self.safety != SafetyState::Enabling {
            return;
        }
        for (_, register, value) in self.cfg.gains.entries() {
            if let Some(v) = value {
                let kind = FrameKind::Gain {
                    register,
                    bits: v.to_bits(),
                };
                self.push_plan(0, kind, 0);
            }
        }
    }

    /// Servos known (from the protocol probe) to have the thesis firmware while `[bus.gains]`
    /// sets one of the extension registers 24–28, which such a servo refuses: the bus writes
    /// the gains anyway (the others apply them) and its shell warns. 0 under `protocol =
    /// "thesis"`, which does not probe.
    pub fn gains_refused(&self) -> u8 {
        let extension = self
            .cfg
            .gains
            .entries()
            .iter()
            .any(|(_, r, v)| *r >= Register::Kv as u8 && v.is_some());
        if !extension {
            return 0;
        }
        let n = self.servos[..self.n]
            .iter()
            .filter(|s| s.state.protocol_version.is_some_and(|v| v < 2))
            .count();
        n as u8
    }

    /// The first cycle of `auto` and `sync`: a read of register 13 of every servo.
    fn build_probe_plan(&mut self) {
        self.plan_len = 0;
        self.next = 0;
        for p in 0..self.n {
            self.push_plan(p, FrameKind::ReadProtocol, 0);
        }
    }

    /// A sync cycle: one sync write (all targets; motor enable 0 with the motors off), a sync
    /// read of all positions every `sync_read_every` cycles, and in the second cycle of
    /// re-enabling a sync write of motor enable 1 (at least 2.2 ms after the targets).
    fn build_sync_plan(&mut self) {
        self.plan_len = 0;
        self.next = 0;
        let motors_off = matches!(self.safety, SafetyState::NoTargets | SafetyState::MotorsOff);
        let any_target = self.servos[..self.n]
            .iter()
            .any(|s| s.state.target_counts.is_some());
        if motors_off {
            self.push_plan(0, FrameKind::SyncMotorEnable(false), 0);
        } else if any_target {
            self.push_plan(0, FrameKind::SyncTargets, 0);
        }
        let every = u64::from(self.cfg.sync_read_every);
        let listed = (0..self.n).filter(|&s| !self.excluded(s)).count();
        if every > 0 && self.sync_cycles.is_multiple_of(every) && listed > 0 {
            self.push_plan(0, FrameKind::SyncReadPosition, 0);
        }
        self.sync_cycles += 1;
        if self.safety == SafetyState::Enabled && any_target {
            self.push_plan(0, FrameKind::SyncMotorEnable(true), 0);
        }
        self.push_gain_writes();
        // Re-initialisations, probes and motor-enable checks: single frames after the rest.
        let special = self.special_frames();
        for (servo, kind) in special.iter().enumerate().take(self.n) {
            if let Some(kind) = kind {
                self.push_plan(servo, *kind, 0);
            }
        }
    }

    /// Whether servo `s` is left out of the reads: offline while another servo answers (when
    /// every servo is silent the line is at fault, not the servos: they all stay in, and the
    /// bus loop's link-down handling takes over).
    fn excluded(&self, s: usize) -> bool {
        self.servos[s].state.health == ServoHealth::Offline
            && self.servos[..self.n]
                .iter()
                .any(|x| x.state.health == ServoHealth::Online)
    }

    /// The per-servo (re-)initialisation sequence of servo `servo`, in order, one frame a
    /// cycle: what a servo that powered up again (RAM registers at their defaults, motor
    /// off) needs before it follows the targets again. Today its current target, then motor
    /// enable; nothing without a target. The one place to extend it (e.g. gains written at
    /// enable time).
    pub fn reinit_frames(&self, servo: usize) -> ReinitFrames {
        let mut f = ReinitFrames::default();
        if let Some(c) = self.servos.get(servo).and_then(|s| s.state.target_counts) {
            f.push(FrameKind::Target(c));
            f.push(FrameKind::MotorEnable(true));
        }
        f
    }

    /// This cycle's single frames beyond the plan's own, by servo: the next step of each
    /// pending re-initialisation, a probe of one offline servo every `probe_every` cycles,
    /// and a motor-enable check of one running servo every `enable_check_every` cycles.
    fn special_frames(&mut self) -> [Option<FrameKind>; MAX_SERVOS] {
        let mut out = [None; MAX_SERVOS];
        let n = self.n;
        let steady = matches!(self.safety, SafetyState::Active | SafetyState::Holding);
        #[allow(clippy::needless_range_loop)] // reinit_frames borrows self
        for s in 0..n {
            let Some(step) = self.servos[s].reinit_step else {
                continue;
            };
            if !steady {
                // Motors off or the whole bus being (re-)enabled: that covers this servo.
                self.servos[s].reinit_step = None;
                continue;
            }
            let frames = self.reinit_frames(s);
            match frames.as_slice().get(usize::from(step)) {
                Some(&kind) => {
                    out[s] = Some(kind);
                    self.servos[s].reinit_step = Some(step + 1);
                }
                None => {
                    self.servos[s].reinit_step = None;
                    self.counters.servo_reinits += 1;
                }
            }
        }
        if steady {
            // One suspect servo a cycle (each is its own frame), before the rotation's check.
            if let Some(s) = (0..n).find(|&s| {
                self.servos[s].suspect && self.servos[s].reinit_step.is_none() && out[s].is_none()
            }) {
                self.servos[s].suspect = false;
                if self.servos[s].state.health == ServoHealth::Online && !self.reinit {
                    out[s] = Some(FrameKind::ReadMotorEnable);
                }
            }
        } else {
            for slot in &mut self.servos[..n] {
                slot.suspect = false;
            }
        }
        let probe = u64::from(self.cfg.probe_every.max(1));
        if self.cycle_index.is_multiple_of(probe) {
            if let Some(s) = (0..n)
                .map(|k| (self.probe_cursor + k) % n)
                .find(|&s| self.excluded(s) && out[s].is_none())
            {
                out[s] = Some(FrameKind::ReadPosition);
                self.probe_cursor = s + 1;
                self.counters.probes += 1;
            }
        }
        let check = u64::from(self.cfg.enable_check_every);
        if steady && check > 0 && self.cycle_index.is_multiple_of(check) {
            if let Some(s) = (0..n).map(|k| (self.check_cursor + k) % n).find(|&s| {
                self.servos[s].state.health == ServoHealth::Online
                    && self.servos[s].reinit_step.is_none()
                    && self.servos[s].state.target_counts.is_some()
                    && out[s].is_none()
            }) {
                out[s] = Some(FrameKind::ReadMotorEnable);
                self.check_cursor = s + 1;
            }
        }
        out
    }

    /// A read of servo `idx` failed (timeout, missing sync-read response).
    fn read_failed(&mut self, idx: usize, now: u64) {
        self.counters.timeouts += 1;
        let limit = u32::from(self.cfg.offline_after.max(1));
        let slot = &mut self.servos[idx];
        let st = &mut slot.state;
        st.consecutive_timeouts = st.consecutive_timeouts.saturating_add(1);
        if st.consecutive_timeouts >= limit && st.health != ServoHealth::Offline {
            st.health = ServoHealth::Offline;
            st.offline_since_us = Some(now);
            slot.reinit_step = None;
            slot.suspect = false;
            self.counters.offline_events += 1;
        }
    }

    fn push_plan(&mut self, servo: usize, kind: FrameKind, attempt: u8) -> bool {
        if self.plan_len == MAX_PLAN {
            return false;
        }
        self.plan[self.plan_len] = Planned {
            servo: servo as u8,
            kind,
            attempt,
        };
        self.plan_len += 1;
        true
    }

    /// Re-queues a failed frame at the end of the cycle, if it may be retried.
    fn retry(&mut self, f: Planned) {
        if self.phase == Phase::Idle || f.attempt >= self.cfg.max_retries {
            return;
        }
        // A target write is retried with the servo's latest target.
        let kind = match f.kind {
            FrameKind::Target(_) => match self.servos[usize::from(f.servo)].state.target_counts {
                Some(c) => FrameKind::Target(c),
                None => return,
            },
            k => k,
        };
        if self.push_plan(usize::from(f.servo), kind, f.attempt + 1) {
            self.counters.retries += 1;
        }
    }

    /// Tells the scheduler what to do next at time `now`.
    pub fn poll(&mut self, now: u64) -> Action<'_> {
        self.flush_check();
        self.expire_echoes(now);
        if let Phase::AwaitResponse {
            frame, deadline, ..
        } = self.phase
        {
            if now < deadline {
                return Action::WaitRx { deadline };
            }
            self.read_failed(usize::from(frame.servo), now);
            self.flush_rx_garbage(now);
            self.line_free_us = Some(now.max(self.rx_floor_us));
            self.phase = Phase::Ready;
            if !self.excluded(usize::from(frame.servo)) {
                self.retry(frame);
            }
        }
        if let Phase::AwaitSync { frame, end, next } = self.phase {
            let mut k = usize::from(next);
            let len = usize::from(self.sync_len);
            while k < len && now >= self.sync_deadline(end, k) {
                self.sync_missing(k, now);
                k += 1;
            }
            if k < len {
                self.phase = Phase::AwaitSync {
                    frame,
                    end,
                    next: k as u8,
                };
                return Action::WaitRx {
                    deadline: self.sync_deadline(end, k),
                };
            }
            // The last servos' responses are missing: the line is free at the deadline.
            self.flush_rx_garbage(now);
            self.line_free_us = Some(now.max(self.rx_floor_us));
            self.phase = Phase::Ready;
        }
        match self.phase {
            Phase::Idle => Action::Idle,
            // Still waiting (only reachable if the deadline handling above changes).
            Phase::AwaitResponse { deadline, .. } => Action::WaitRx { deadline },
            Phase::AwaitSync { end, next, .. } => Action::WaitRx {
                deadline: self.sync_deadline(end, usize::from(next)),
            },
            Phase::Ready => self.poll_ready(now),
        }
    }

    /// The k-th response of a sync read that ended at `end` must be complete by this time:
    /// the response timeout (which covers the response delay and the response) plus k slots.
    fn sync_deadline(&self, end: u64, k: usize) -> u64 {
        end + u64::from(self.cfg.response_timeout_us)
            + k as u64 * wire::sync_position_slot_us(self.cfg.baud)
    }

    /// The response of the servo at place `k` of the sync read is missing: counted as a
    /// read timeout.
    fn sync_missing(&mut self, k: usize, now: u64) {
        let idx = usize::from(self.sync_list[k]);
        self.read_failed(idx, now);
    }

    fn earliest_echo_deadline(&self) -> Option<u64> {
        self.echoes[..self.echo_count]
            .iter()
            .map(|e| e.deadline)
            .min()
    }

    fn poll_ready(&mut self, now: u64) -> Action<'_> {
        if self.next >= self.plan_len {
            if self.plan_len == 0 {
                let until = self.cycle_begin_us + self.cfg.idle_cycle_us;
                if now < until {
                    return Action::WaitUntil(until);
                }
            }
            return Action::CycleDone(self.finish_cycle(now));
        }
        let f = self.plan[self.next];
        let slot = &self.servos[usize::from(f.servo)];
        let gap = u64::from(self.cfg.rules.inter_frame_gap_us);
        let mut earliest = self.line_free_us.map_or(0, |t| t + gap);
        if f.kind.is_sync() || f.kind.is_broadcast() {
            // A sync frame lists every servo (a sync write of targets those that have one):
            // each must be ready, and sync writes keep their period.
            for s in &self.servos[..self.n] {
                earliest = earliest.max(s.ready_at);
            }
            if let (true, Some(t)) = (f.kind.is_sync_write(), self.last_sync_write_us) {
                earliest = earliest.max(t + u64::from(self.cfg.rules.sync_write_period_us));
            }
        } else {
            earliest = earliest.max(slot.ready_at);
        }
        if now < earliest {
            return match self.earliest_echo_deadline() {
                Some(_) => Action::WaitRx { deadline: earliest },
                None => Action::WaitUntil(earliest),
            };
        }
        if f.kind.is_target_write() && self.targets_asked != Some(self.next) {
            self.targets_asked = Some(self.next);
            return Action::Targets;
        }
        // Emit the frame; a target write carries the servo's latest target (while it ramps
        // after a start from measured positions, the next step towards it).
        let mut f = f;
        if let FrameKind::Target(_) = f.kind {
            if let Some(c) = self.wire_target(usize::from(f.servo), now) {
                f.kind = FrameKind::Target(c);
            }
        }
        let n = self.n;
        let mut wire = [None; MAX_SERVOS];
        for (i, w) in wire[..n].iter_mut().enumerate() {
            *w = if f.kind == FrameKind::SyncTargets {
                self.wire_target(i, now)
            } else {
                self.servos[i].state.target_counts
            };
        }
        let slot = &self.servos[usize::from(f.servo)];
        let mut excluded = [false; MAX_SERVOS];
        for (s, e) in excluded.iter_mut().enumerate().take(n) {
            *e = self.excluded(s);
        }
        let (id, len, listed) = if f.kind.is_sync() {
            let servos = &self.servos[..n];
            let buf = &mut self.tx_buf;
            let (len, listed) = match f.kind {
                FrameKind::SyncReadPosition => {
                    let mut ids = [0u8; MAX_SERVOS];
                    let mut k = 0;
                    for (i, s) in servos.iter().enumerate() {
                        if !excluded[i] {
                            ids[k] = s.state.id;
                            self.sync_list[k] = i as u8;
                            k += 1;
                        }
                    }
                    self.sync_len = k as u8;
                    (wire::emit_sync_read(&ids[..k], buf), k)
                }
                FrameKind::SyncMotorEnable(false) => {
                    let entries = servos.iter().map(|s| (s.state.id, 0));
                    (wire::emit_sync_write(f.kind, entries, buf), n)
                }
                _ => {
                    // Targets, or motor enable 1 of the servos that have a target.
                    let entries = servos
                        .iter()
                        .zip(&wire)
                        .filter_map(|(s, w)| w.map(|c| (s.state.id, c)));
                    let listed = entries.clone().count();
                    (wire::emit_sync_write(f.kind, entries, buf), listed)
                }
            };
            (wire::BROADCAST_ID, len, listed)
        } else if f.kind.is_broadcast() {
            let id = wire::BROADCAST_ID;
            (id, wire::emit(id, f.kind, &mut self.tx_buf), n)
        } else {
            let id = slot.state.id;
            (id, wire::emit(id, f.kind, &mut self.tx_buf), 1)
        };
        if len == 0 {
            // Nothing to send (a sync write whose servos all lost their targets): skip it.
            self.next += 1;
            return Action::WaitUntil(now);
        }
        let end = now + frame_us(len, self.cfg.baud);
        self.next += 1;
        self.counters.frames_tx += 1;
        let lateness = now - earliest;
        self.cycle.lateness_max_us = self.cycle.lateness_max_us.max(lateness);
        if !self.cycle_started {
            self.cycle_started = true;
            self.cycle.start_us = now;
            self.tap_cycle_mark = true;
        }
        self.cycle.frames = self.cycle.frames.saturating_add(1);
        match f.kind {
            FrameKind::Target(_) | FrameKind::SyncTargets => {
                self.cycle.target_writes = self.cycle.target_writes.saturating_add(listed as u16);
                if self.input_time_ns != 0 && self.input_time_ns != self.wire_input_ns {
                    // The first target write that carries this input.
                    self.wire_input_ns = self.input_time_ns;
                    let lat = (now * 1000).saturating_sub(self.input_time_ns);
                    let k = usize::from(self.cycle.inputs_on_wire);
                    if k < MAX_INPUTS_PER_CYCLE {
                        self.cycle.input_latency_ns[k] = lat;
                        self.cycle.input_time_ns[k] = self.input_time_ns;
                    }
                    self.cycle.inputs_on_wire = self.cycle.inputs_on_wire.saturating_add(1);
                }
            }
            FrameKind::ReadPosition
            | FrameKind::ReadCurrent
            | FrameKind::ReadProtocol
            | FrameKind::ReadMotorEnable
            | FrameKind::SyncReadPosition => {
                self.cycle.reads = self.cycle.reads.saturating_add(listed as u16);
            }
            FrameKind::MotorEnable(_) | FrameKind::SyncMotorEnable(_) => {}
            FrameKind::Gain { .. } => self.counters.gain_writes += 1,
        }
        let sync = f.kind.is_sync() || f.kind.is_broadcast();
        if f.kind.is_broadcast() {
            // Every servo hears a broadcast and is busy as after any other frame to it.
            let ready = end + self.cfg.rules.busy_us(false);
            for s in &mut self.servos[..n] {
                s.ready_at = s.ready_at.max(ready);
            }
        } else if sync {
            let ready = end + u64::from(self.cfg.rules.sync_busy_us);
            for s in &mut self.servos[..n] {
                s.ready_at = s.ready_at.max(ready);
            }
            if f.kind.is_sync_write() {
                self.last_sync_write_us = Some(now);
            }
        } else {
            let busy = self.cfg.rules.busy_us(f.kind.is_target_write());
            self.servos[usize::from(f.servo)].ready_at = end + busy;
        }
        self.line_free_us = Some(end);
        self.last_tx = Some(LastTx {
            start: now,
            end,
            servo: f.servo,
            sync,
        });
        if self.cfg.echo == EchoMode::Echo {
            self.push_echo(len, end, f);
        }
        let expects_response = f.kind.is_read();
        if expects_response {
            self.rx.reset();
            self.rx_raw_len = 0;
            self.rx_floor_us = end;
            self.phase = if sync {
                Phase::AwaitSync {
                    frame: f,
                    end,
                    next: 0,
                }
            } else {
                Phase::AwaitResponse {
                    frame: f,
                    deadline: end + u64::from(self.cfg.response_timeout_us),
                }
            };
        }
        self.flush_check();
        self.check_pending = Some((now, len, self.tx_buf));
        let bytes = self.tx_buf;
        self.tap_push(now, true, &bytes[..len]);
        Action::Transmit(Transmit {
            bytes: &self.tx_buf[..len],
            frame: FrameInfo {
                servo: f.servo,
                id,
                kind: f.kind,
                attempt: f.attempt,
            },
            expects_response,
        })
    }

    /// After the probe cycle: sync when every servo answered version 2; else the thesis
    /// protocol (`auto`) or a refusal (`sync`).
    fn decide_protocol(&mut self) {
        let lacking = self.servos[..self.n]
            .iter()
            .map(|s| s.state)
            .find(|s| s.protocol_version != Some(2));
        self.protocol = match (lacking, self.cfg.protocol) {
            (None, _) => ProtocolStatus::Sync,
            (Some(_), BusProtocol::Auto | BusProtocol::Thesis) => ProtocolStatus::Thesis,
            (Some(s), BusProtocol::Sync) => ProtocolStatus::Refused {
                id: s.id,
                version: s.protocol_version,
            },
        };
    }

    fn finish_cycle(&mut self, now: u64) -> CycleReport {
        self.phase = Phase::Idle;
        if self.protocol == ProtocolStatus::Probing {
            self.decide_protocol();
        } else if self.resume == Resume::Measure {
            self.end_measure();
        }
        self.counters.cycles += 1;
        self.cycle_index += 1;
        if !self.cycle_started {
            self.cycle.start_us = self.cycle_begin_us;
        }
        self.cycle.end_us = self.line_free_us.unwrap_or(now).max(self.cycle.start_us);
        self.cycle.period_us = self
            .prev_cycle_start
            .map_or(0, |p| self.cycle.start_us.saturating_sub(p));
        self.prev_cycle_start = Some(self.cycle.start_us);
        self.cycle
    }

    /// Reports when the write of the last [`Action::Transmit`] returned. If that is later
    /// than the poll that produced it, the frame's start (and with it the line and servo
    /// timing) moves to `t`; a time that breaks the rules is counted as a rule violation.
    pub fn on_transmitted(&mut self, t: u64) {
        let Some(last) = self.last_tx.take() else {
            return;
        };
        if t <= last.start {
            return;
        }
        let d = t - last.start;
        if last.sync {
            for s in &mut self.servos[..self.n] {
                s.ready_at += d;
            }
            if self.last_sync_write_us == Some(last.start) {
                self.last_sync_write_us = Some(t);
            }
        } else {
            self.servos[usize::from(last.servo)].ready_at += d;
        }
        if self.line_free_us == Some(last.end) {
            self.line_free_us = Some(last.end + d);
        }
        if let Phase::AwaitResponse { deadline, frame } = self.phase {
            self.phase = Phase::AwaitResponse {
                frame,
                deadline: deadline + d,
            };
            self.rx_floor_us += d;
        }
        if let Phase::AwaitSync { frame, end, next } = self.phase {
            self.phase = Phase::AwaitSync {
                frame,
                end: end + d,
                next,
            };
            self.rx_floor_us += d;
        }
        if self.echo_count > 0 {
            self.echoes[self.echo_count - 1].deadline += d;
        }
        // Move the tap's record of the frame, if it is still queued.
        if self.tap_len > 0 {
            let i = (self.tap_head + self.tap_len - 1) % TAP_DEPTH;
            if self.tap[i].tx && self.tap[i].t_us == last.start {
                self.tap[i].t_us = t;
            }
        }
    }

    fn push_echo(&mut self, len: usize, end: u64, f: Planned) {
        if self.echo_count == ECHO_DEPTH {
            // The oldest echo never completed in time: count it as a collision.
            self.counters.collisions += 1;
            let old = self.echoes[0].frame;
            self.echoes.copy_within(1..self.echo_count, 0);
            self.echo_count -= 1;
            if !old.kind.is_read() {
                self.retry(old);
            }
        }
        let e = &mut self.echoes[self.echo_count];
        e.bytes[..len].copy_from_slice(&self.tx_buf[..len]);
        e.len = len as u8;
        e.got = 0;
        e.mismatch = false;
        e.deadline = end + u64::from(self.cfg.echo_timeout_us);
        e.frame = f;
        self.echo_count += 1;
    }

    fn expire_echoes(&mut self, now: u64) {
        while self.echo_count > 0 && self.echoes[0].deadline <= now {
            let e = self.echoes[0];
            self.echoes.copy_within(1..self.echo_count, 0);
            self.echo_count -= 1;
            self.counters.collisions += 1;
            if !e.frame.kind.is_read() {
                self.retry(e.frame);
            }
            // What has not come back yet may still come, late.
            let owed = &e.bytes[usize::from(e.got)..usize::from(e.len)];
            if self.late_echo_len + owed.len() > LATE_ECHO_BYTES {
                self.late_echo_len = 0;
            }
            if owed.len() <= LATE_ECHO_BYTES {
                self.late_echo[self.late_echo_len..self.late_echo_len + owed.len()]
                    .copy_from_slice(owed);
                self.late_echo_len += owed.len();
            }
        }
    }

    /// The first outstanding echo after the oldest that begins with the oldest's first `at`
    /// bytes followed by `byte`, by its place in the queue.
    fn later_echo_matching(&self, at: usize, byte: u8) -> Option<usize> {
        let first = &self.echoes[0].bytes[..at];
        (1..self.echo_count).find(|&k| {
            let e = &self.echoes[k];
            usize::from(e.len) > at && e.bytes[..at] == *first && e.bytes[at] == byte
        })
    }

    /// A collision of frame `f`'s echo: counted, and a write retried.
    fn collisions_of(&mut self, f: Planned) {
        self.counters.collisions += 1;
        if !f.kind.is_read() {
            self.retry(f);
        }
    }

    /// Consumes the leading bytes of `rest` that are the late echo owed by expired echoes,
    /// in order; the first byte that differs ends the expectation (that echo never came).
    fn take_late_echo<'b>(&mut self, rest: &'b [u8]) -> &'b [u8] {
        let mut k = 0;
        while k < rest.len() && self.late_echo_len > 0 {
            if rest[k] != self.late_echo[0] {
                self.late_echo_len = 0;
                break;
            }
            self.late_echo.copy_within(1..self.late_echo_len, 0);
            self.late_echo_len -= 1;
            k += 1;
        }
        self.counters.late_echo_bytes += k as u64;
        &rest[k..]
    }

    /// Hands the scheduler bytes read from the port at `now`.
    ///
    /// In echo mode the echoes of frames sent come first and are compared with what was sent
    /// (a mismatch is a collision; a failed write is retried at the end of the cycle). Bytes
    /// while a read waits for its response go to the response receiver; any other bytes are
    /// counted as stray.
    ///
    /// An echo ends at its first byte that differs from what was sent (a bit error, or a lost
    /// byte that shifts the rest): the bytes after it are dropped until the next frame's
    /// header begins, so the echoes after it (the thesis protocol pipelines up to 30 writes)
    /// are compared from their own first byte. Before, a lost byte shifted every later
    /// echo of the cycle by one and made each a collision. While resynchronising, the next
    /// echo is taken to have begun only when its whole header (4 bytes) matched.
    pub fn on_rx_bytes(&mut self, bytes: &[u8], now: u64) {
        // Echoes that expired came first on the wire: their late bytes go before the rest.
        let mut rest = self.take_late_echo(bytes);
        loop {
            // Resynchronising: the next echo begins where its whole header matches.
            while self.echo_resync && !rest.is_empty() && self.echo_count > 0 {
                let e = &mut self.echoes[0];
                if rest[0] == e.bytes[usize::from(e.got)] {
                    e.got += 1;
                    rest = &rest[1..];
                    self.echo_resync = usize::from(e.got) < HEADER.len();
                } else if e.got > 0 {
                    // A false start, dropped; the header has no proper prefix that is also a
                    // suffix of it, so matching starts over at this byte.
                    self.counters.echo_resync_bytes += u64::from(e.got);
                    e.got = 0;
                } else {
                    self.counters.echo_resync_bytes += 1;
                    rest = &rest[1..];
                }
            }
            if rest.is_empty() || self.echo_count == 0 || self.echo_resync {
                break;
            }
            let e = &mut self.echoes[0];
            let from = usize::from(e.got);
            let take = (usize::from(e.len) - from).min(rest.len());
            match rest[..take]
                .iter()
                .zip(&e.bytes[from..from + take])
                .position(|(a, b)| a != b)
            {
                None => {
                    e.got += take as u8;
                    rest = &rest[take..];
                    if e.got == e.len {
                        let e = *e;
                        self.echoes.copy_within(1..self.echo_count, 0);
                        self.echo_count -= 1;
                        if e.mismatch {
                            self.collisions_of(e.frame);
                        }
                    }
                }
                Some(j) => {
                    let at = from + j;
                    e.got = at as u8;
                    rest = &rest[j..];
                    if let Some(k) = self.later_echo_matching(at, rest[0]) {
                        // The bytes so far are also the start of a later echo, and so is this
                        // one: the echoes before it never came (frames sent into a dead
                        // line, whose echoes had not yet expired). It goes on from here.
                        for i in 0..k {
                            self.collisions_of(self.echoes[i].frame);
                        }
                        self.echoes.copy_within(k..self.echo_count, 0);
                        self.echo_count -= k;
                        self.echoes[0].got = at as u8;
                        continue;
                    }
                    // This echo ends at the byte that differs; that byte and those after it
                    // are resynchronised on the next header.
                    let frame = self.echoes[0].frame;
                    self.echoes.copy_within(1..self.echo_count, 0);
                    self.echo_count -= 1;
                    self.collisions_of(frame);
                    self.echo_resync = true;
                }
            }
        }
        if self.echo_resync && self.echo_count == 0 {
            // No echo outstanding: drop up to the first byte that can begin a frame (the
            // response's header); the response receiver resynchronises on its own after it.
            let skip = rest
                .iter()
                .position(|&b| b == HEADER[0])
                .unwrap_or(rest.len());
            self.counters.echo_resync_bytes += skip as u64;
            rest = &rest[skip..];
            if !rest.is_empty() {
                self.echo_resync = false;
            }
        }
        if rest.is_empty() {
            return;
        }
        if let Phase::AwaitSync { .. } = self.phase {
            for (i, &b) in rest.iter().enumerate() {
                if self.rx_raw_len < self.rx_raw.len() {
                    self.rx_raw[self.rx_raw_len] = b;
                    self.rx_raw_len += 1;
                }
                match self.rx.push(b) {
                    None => {}
                    Some(RxEvent::CrcError) => self.counters.crc_errors += 1,
                    Some(RxEvent::Frame(r)) if self.accept_sync_response(r, now) => {
                        self.counters.stray_bytes += (rest.len() - i - 1) as u64;
                        return;
                    }
                    Some(RxEvent::Frame(_)) => {}
                }
            }
            return;
        }
        let Phase::AwaitResponse { frame, .. } = self.phase else {
            self.counters.stray_bytes += rest.len() as u64;
            return;
        };
        for (i, &b) in rest.iter().enumerate() {
            if self.rx_raw_len < self.rx_raw.len() {
                self.rx_raw[self.rx_raw_len] = b;
                self.rx_raw_len += 1;
            }
            match self.rx.push(b) {
                None => {}
                Some(RxEvent::CrcError) => self.counters.crc_errors += 1,
                Some(RxEvent::Frame(r)) if self.accept_response(frame, r, now) => {
                    self.counters.stray_bytes += (rest.len() - i - 1) as u64;
                    return;
                }
                Some(RxEvent::Frame(_)) => {}
            }
        }
    }

    /// Handles a parsed response of the sync read; true when it was the last one.
    fn accept_sync_response(&mut self, r: wire::Reply, now: u64) -> bool {
        let end = self.record_response(r.frame_len, now);
        let Phase::AwaitSync {
            frame,
            end: req_end,
            next,
        } = self.phase
        else {
            return true;
        };
        let k0 = usize::from(next);
        let len = usize::from(self.sync_len);
        let Some(j) =
            (k0..len).find(|&j| self.servos[usize::from(self.sync_list[j])].state.id == r.id)
        else {
            // Not a servo that is still to answer (a repeat, or an unknown ID).
            self.counters.bad_responses += 1;
            return false;
        };
        for k in k0..j {
            // Its slot passed without its response.
            self.sync_missing(k, now);
        }
        let idx = usize::from(self.sync_list[j]);
        self.apply_response(idx, FrameKind::SyncReadPosition, &r, now);
        if j + 1 < len {
            self.phase = Phase::AwaitSync {
                frame,
                end: req_end,
                next: (j + 1) as u8,
            };
            return false;
        }
        self.line_free_us = Some(now.max(end));
        self.phase = Phase::Ready;
        true
    }

    /// Records the response bytes of the current window (and any garbage before them) to
    /// the checker and the tap; returns the response's end on the wire.
    fn record_response(&mut self, frame_len: usize, now: u64) -> u64 {
        let baud = self.cfg.baud;
        // Times: the bytes of this window ended now; they started no earlier than the end
        // of what was recorded before in this window (or the request's end).
        let raw_len = self.rx_raw_len;
        let t0 = now
            .saturating_sub(frame_us(raw_len, baud))
            .max(self.rx_floor_us);
        let glen = raw_len.saturating_sub(frame_len);
        let mut buf = [0u8; 32];
        if glen > 0 {
            buf[..glen].copy_from_slice(&self.rx_raw[..glen]);
            self.record_rx(t0, &buf[..glen]);
        }
        let start = t0 + if glen > 0 { frame_us(glen, baud) } else { 0 };
        buf[..raw_len - glen].copy_from_slice(&self.rx_raw[glen..raw_len]);
        self.record_rx(start, &buf[..raw_len - glen]);
        let end = start + frame_us(raw_len - glen, baud);
        self.rx_floor_us = end;
        self.rx_raw_len = 0;
        end
    }

    /// Handles a parsed response while `frame` waits; true when it ends the wait.
    fn accept_response(&mut self, frame: Planned, r: wire::Reply, now: u64) -> bool {
        let end = self.record_response(r.frame_len, now);
        let idx = usize::from(frame.servo);
        if r.id != self.servos[idx].state.id {
            // Another servo answered: keep waiting for the right one.
            self.counters.bad_responses += 1;
            return false;
        }
        self.apply_response(idx, frame.kind, &r, now);
        self.line_free_us = Some(now.max(end));
        self.phase = Phase::Ready;
        if r.error == ErrorCode::Crc {
            self.retry(frame);
        }
        true
    }

    /// Applies servo `idx`'s response to a read of `kind` to its state and the counters.
    fn apply_response(&mut self, idx: usize, kind: FrameKind, r: &wire::Reply, now: u64) {
        let slot = &mut self.servos[idx];
        let steady = matches!(self.safety, SafetyState::Active | SafetyState::Holding);
        if slot.state.health == ServoHealth::Offline && steady && !self.reinit {
            // Back: it may have lost power; re-initialise it (reinit_frames), from the next
            // cycle on. (Otherwise the whole bus is being re-enabled, which covers it.)
            slot.reinit_step = Some(0);
        }
        let st = &mut slot.state;
        // Answering again after a missed read, still online: it may have restarted in
        // between (motor off, registers at their power-up values) without going offline.
        let mut suspect = steady && st.health == ServoHealth::Online && st.consecutive_timeouts > 0;
        st.health = ServoHealth::Online;
        st.error = r.error as u8;
        st.last_response_us = Some(now);
        st.consecutive_timeouts = 0;
        let want = kind.response_data_len();
        let data = r.data.as_slice();
        let mut ok = r.error == ErrorCode::None && data.len() == want;
        if kind == FrameKind::ReadProtocol && r.error == ErrorCode::InvalidRequest {
            // An old servo does not know register 13: the thesis protocol.
            st.protocol_version = Some(1);
            ok = true;
        }
        if data.len() == want {
            match kind {
                FrameKind::ReadProtocol => st.protocol_version = Some(data[0]),
                FrameKind::ReadMotorEnable => {
                    let steady = matches!(self.safety, SafetyState::Active | SafetyState::Holding);
                    if data[0] == 0 && steady && !self.reinit {
                        // A running servo with its motor off was reset: a brown-out (or a
                        // servo that restarted): re-initialise every servo.
                        self.counters.resets_detected += 1;
                        self.reinit = true;
                    }
                }
                FrameKind::ReadPosition | FrameKind::SyncReadPosition => {
                    let p = u16::from_le_bytes([data[0], data[1]]);
                    if let (Some(prev), true) = (st.position_counts, steady) {
                        let dt_s = now.saturating_sub(st.position_at_us) as f64 * 1e-6;
                        let limit_deg = POSITION_JUMP_DEG + POSITION_JUMP_DEG_PER_S * dt_s;
                        let moved_deg = f64::from(p.abs_diff(prev)) * 360.0
                            / f64::from(servo_fw::registers::COUNTS_PER_TURN);
                        if moved_deg > limit_deg {
                            self.counters.position_jumps += 1;
                            suspect = true;
                        }
                    }
                    st.position_counts = Some(p);
                    st.position_at_us = now;
                }
                FrameKind::ReadCurrent => {
                    let a = f32::from_le_bytes([data[0], data[1], data[2], data[3]]);
                    if a.is_finite() {
                        st.current_a = Some(a);
                        st.current_at_us = now;
                    } else {
                        ok = false;
                    }
                }
                _ => {}
            }
        }
        if suspect && !slot.suspect {
            slot.suspect = true;
            self.counters.reset_suspects += 1;
        }
        if ok {
            self.counters.responses += 1;
            self.cycle.responses = self.cycle.responses.saturating_add(1);
        } else {
            self.counters.bad_responses += 1;
        }
    }

    /// On a timeout: records the bytes that formed no frame.
    fn flush_rx_garbage(&mut self, now: u64) {
        if self.rx_raw_len > 0 {
            let mut g = [0u8; 32];
            let n = self.rx_raw_len;
            g[..n].copy_from_slice(&self.rx_raw[..n]);
            let t = now
                .saturating_sub(frame_us(n, self.cfg.baud))
                .max(self.rx_floor_us);
            self.record_rx(t, &g[..n]);
            self.rx_floor_us = t + frame_us(n, self.cfg.baud);
            self.rx_raw_len = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::{self, Trace};
    use crate::virtual_time::{Faults, IdealServos, VirtualIo};
    use servo_fw::registers::Register;

    fn joints() -> Vec<JointConfig> {
        rt_config::Config::default()
            .robot
            .joints_in_bus_order()
            .collect()
    }

    fn ids() -> Vec<u8> {
        joints().iter().map(|j| j.servo_id).collect()
    }

    struct Rig {
        lp: crate::bus_loop::BusLoop,
        io: VirtualIo<IdealServos>,
        events: Vec<WireEvent>,
        seq: u64,
        angles: Vec<f64>,
    }

    impl Rig {
        fn new(cfg: ScheduleConfig, faults: Faults) -> Self {
            let line = IdealServos::new(&ids(), cfg.baud, cfg.echo == EchoMode::Echo, 40)
                .with_faults(faults);
            Rig::with_line(cfg, line)
        }

        fn with_line(cfg: ScheduleConfig, line: IdealServos) -> Self {
            let s = Scheduler::new(cfg, &joints()).unwrap();
            Rig {
                lp: crate::bus_loop::BusLoop::new(s, true),
                io: VirtualIo::new(line, 1000),
                events: Vec::new(),
                seq: 1,
                angles: vec![0.1; 30],
            }
        }

        fn s(&self) -> &Scheduler {
            self.lp.scheduler()
        }

        fn sample(&self, input_time_ns: u64) -> shm_types::JointTargets {
            let mut t = shm_types::JointTargets::default();
            for (dst, src) in t.angles.iter_mut().flatten().zip(&self.angles) {
                *dst = *src;
            }
            t.stamp.seq = self.seq;
            t.stamp.input_time_ns = input_time_ns;
            t
        }

        /// One cycle with a fresh sample at its start (`Some(true)`), or nothing new.
        fn cycle(&mut self, targets: Option<bool>) -> CycleReport {
            let mut fresh = None;
            if targets == Some(true) {
                self.seq += 1;
                fresh = Some(self.sample(500_000));
            }
            self.cycle_with(move |_| fresh.take())
        }

        /// One cycle with the targets of `source` (asked at the cycle start and before every
        /// target write).
        fn cycle_with(
            &mut self,
            mut source: impl FnMut(u64) -> Option<shm_types::JointTargets>,
        ) -> CycleReport {
            let events = &mut self.events;
            self.lp
                .run_cycle(&mut self.io, &mut source, |e| events.push(*e))
                .unwrap()
        }

        fn trace(&self) -> Trace {
            trace_of(self.s().config().baud, &self.events)
        }
    }

    fn no_reads() -> ScheduleConfig {
        ScheduleConfig {
            reads_per_cycle: 0,
            ..ScheduleConfig::default()
        }
    }

    #[test]
    fn thirty_target_writes_reach_the_floor_of_9_ms() {
        let mut rig = Rig::new(no_reads(), Faults::default());
        rig.cycle(Some(true)); // enabling: targets
        rig.cycle(Some(true)); // enabled: targets + motor enable
        let mut periods = Vec::new();
        for _ in 0..6 {
            let r = rig.cycle(Some(true));
            assert_eq!(r.safety, SafetyState::Active);
            assert_eq!(r.target_writes, 30);
            assert_eq!(r.frames, 30);
            periods.push(r.period_us);
        }
        // Back-to-back cycles of 30 × (120 µs frame + 180 µs gap).
        assert!(periods[1..].iter().all(|&p| p == 9000), "{periods:?}");
        let c = rig.s().counters();
        assert_eq!(c.rule_violations, 0);
        assert_eq!(c.collisions, 0);
        let summary = trace::check(&rig.trace(), Rules::THESIS);
        assert!(summary.passed(), "{summary}");
        assert!(summary.every_servo_every_cycle(), "{summary}");
    }

    #[test]
    fn reads_fill_busy_windows_and_feed_back_positions() {
        let cfg = ScheduleConfig {
            reads_per_cycle: 6,
            enable_check_every: 0,
            ..ScheduleConfig::default()
        };
        let mut rig = Rig::new(cfg, Faults::default());
        for _ in 0..40 {
            rig.cycle(Some(true));
        }
        let r = rig.cycle(Some(true));
        assert_eq!(r.reads, 6);
        assert_eq!(r.responses, 6);
        // 6 reads: request 100 µs, 40 µs delay, response 110–130 µs, 180 µs gap after each.
        assert!(
            r.period_us > 9000 && r.period_us < 9000 + 6 * 500,
            "{}",
            r.period_us
        );
        let c = *rig.s().counters();
        assert_eq!((c.rule_violations, c.timeouts, c.crc_errors), (0, 0, 0));
        // Every servo was read (7 passes of 30 servos in 41 cycles of 6 reads), and the
        // position it reported is the target it was sent.
        for st in rig.s().servos() {
            assert_eq!(st.position_counts, st.target_counts, "servo {}", st.id);
            assert!(st.current_a.is_some());
        }
        let summary = trace::check(&rig.trace(), Rules::THESIS);
        assert!(summary.passed(), "{summary}");
        assert_eq!(summary.totals.answered_reads, summary.totals.reads);
    }

    #[test]
    fn every_rule_holds_in_every_mode_with_reads() {
        for echo in [EchoMode::Echo, EchoMode::Rs485, EchoMode::None] {
            for reads in [0u8, 1, 2, 13, 30] {
                let cfg = ScheduleConfig {
                    reads_per_cycle: reads,
                    echo,
                    ..ScheduleConfig::default()
                };
                let mut rig = Rig::new(cfg, Faults::default());
                for _ in 0..12 {
                    rig.cycle(Some(true));
                }
                let summary = trace::check(&rig.trace(), Rules::THESIS);
                assert!(summary.passed(), "{echo:?} reads {reads}: {summary}");
                assert!(summary.every_servo_every_cycle());
                assert_eq!(rig.s().counters().rule_violations, 0);
                assert_eq!(rig.s().counters().collisions, 0);
            }
        }
    }

    #[test]
    fn safety_states_follow_the_age_of_the_targets() {
        let cfg = ScheduleConfig {
            hold_after_us: 50_000,
            motors_off_after_us: Some(200_000),
            ..no_reads()
        };
        let mut rig = Rig::new(cfg, Faults::default());
        // No targets: motors kept off, no target writes.
        let r = rig.cycle(None);
        assert_eq!(r.safety, SafetyState::NoTargets);
        assert_eq!(r.target_writes, 0);
        assert_eq!(r.frames, 30);
        // Targets arrive: two cycles to re-enable, targets first.
        assert_eq!(rig.cycle(Some(true)).safety, SafetyState::Enabling);
        let before = rig.events.len();
        let r = rig.cycle(Some(true));
        assert_eq!(r.safety, SafetyState::Enabled);
        assert_eq!((r.target_writes, r.frames), (30, 60));
        let enables = rig.events[before..]
            .iter()
            .filter(|e| e.tx && e.frame()[7] == Register::MotorEnable as u8 && e.frame()[8] == 1)
            .count();
        assert_eq!(enables, 30);
        assert_eq!(rig.cycle(Some(true)).safety, SafetyState::Active);
        // Targets stop: still written while held, then motors off.
        let mut states = Vec::new();
        for _ in 0..30 {
            let r = rig.cycle(Some(false));
            states.push((r.safety, r.target_writes));
        }
        assert!(states.contains(&(SafetyState::Active, 30)));
        assert!(states.contains(&(SafetyState::Holding, 30)));
        assert_eq!(*states.last().unwrap(), (SafetyState::MotorsOff, 0));
        // Fresh targets re-enable.
        assert_eq!(rig.cycle(Some(true)).safety, SafetyState::Enabling);
        assert_eq!(rig.cycle(Some(true)).safety, SafetyState::Enabled);
        assert_eq!(rig.cycle(Some(true)).safety, SafetyState::Active);
        let summary = trace::check(&rig.trace(), Rules::THESIS);
        assert!(summary.passed(), "{summary}");
    }

    #[test]
    fn configured_gains_are_broadcast_in_every_enabling_cycle() {
        let gains = rt_config::ServoGains {
            kp: Some(16.0),
            kv: Some(0.73),
            ..Default::default()
        };
        let cfg = ScheduleConfig {
            gains,
            ..no_reads()
        };
        let mut rig = Rig::new(cfg, Faults::default());
        rig.cycle(None);
        let gain_frames = |rig: &Rig, from: usize| -> Vec<(u8, u8, f32)> {
            rig.events[from..]
                .iter()
                .filter(|e| e.tx && e.frame()[6] == 4 && e.frame()[5] == 1)
                .map(|e| {
                    let f = e.frame();
                    (f[4], f[7], f32::from_le_bytes([f[8], f[9], f[10], f[11]]))
                })
                .collect()
        };
        let before = rig.events.len();
        let r = rig.cycle(Some(true));
        assert_eq!(r.safety, SafetyState::Enabling);
        assert_eq!((r.target_writes, r.frames), (30, 32));
        assert_eq!(
            gain_frames(&rig, before),
            [(0xFE, 7, 16.0), (0xFE, 24, 0.73)]
        );
        // Not again while running ...
        let before = rig.events.len();
        for _ in 0..3 {
            rig.cycle(Some(true));
        }
        assert!(gain_frames(&rig, before).is_empty());
        // ... but after a re-initialisation.
        rig.lp.on_reopened();
        let before = rig.events.len();
        assert_eq!(rig.cycle(Some(true)).safety, SafetyState::Enabling);
        assert_eq!(gain_frames(&rig, before).len(), 2);
        assert_eq!(rig.s().counters().gain_writes, 4);
        assert_eq!(rig.s().gains_refused(), 0, "thesis protocol: not probed");
        let summary = trace::check(&rig.trace(), Rules::THESIS);
        assert!(summary.passed(), "{summary}");

        // The sync protocol: after the targets' sync write, every servo ready again.
        let mut rig = Rig::new(ScheduleConfig { gains, ..sync(1) }, Faults::default());
        rig.cycle(Some(true));
        let before = rig.events.len();
        let r = rig.cycle(Some(true));
        assert_eq!(r.safety, SafetyState::Enabling);
        assert_eq!(gain_frames(&rig, before).len(), 2);
        let summary = trace::check(&rig.trace(), Rules::THESIS);
        assert!(summary.passed(), "{summary}");

        // Old servos (probed as protocol 1) refuse K_V: a warning, the bus runs on.
        let line = IdealServos::new(&ids(), 1_000_000, true, 40).with_protocol(1);
        let mut rig = Rig::with_line(ScheduleConfig { gains, ..sync(1) }, line);
        for _ in 0..4 {
            rig.cycle(Some(true));
        }
        assert_eq!(rig.s().protocol(), ProtocolStatus::Thesis);
        assert_eq!(rig.s().gains_refused(), 30);
        assert_eq!(rig.s().counters().gain_writes, 2);
    }

    #[test]
    fn out_of_range_angles_are_clamped_and_nan_keeps_the_last_target() {
        let mut rig = Rig::new(no_reads(), Faults::default());
        rig.cycle(Some(true));
        let good = rig.s().servo(0).unwrap().target_counts.unwrap();
        rig.angles[0] = f64::NAN;
        rig.angles[1] = 10.0; // far past 315°
        rig.angles[2] = f64::INFINITY;
        rig.cycle(Some(true));
        let c = rig.s().counters();
        assert_eq!(c.invalid_targets, 2);
        assert_eq!(c.clamps, 1);
        assert_eq!(rig.s().servo(0).unwrap().target_counts, Some(good));
        let (_, hi) = joints()[1].count_limits();
        assert_eq!(rig.s().servo(1).unwrap().target_counts, Some(hi));
        // The same sample again is not converted (or counted) again.
        rig.cycle(Some(false));
        assert_eq!(rig.s().counters().clamps, 1);
    }

    #[test]
    fn a_silent_servo_times_out_holds_the_line_and_is_retried() {
        let cfg = ScheduleConfig {
            reads_per_cycle: 30,
            // Timeouts and retries only, never offline (see the health-table tests).
            offline_after: u8::MAX,
            enable_check_every: 0,
            ..ScheduleConfig::default()
        };
        let silent = ids()[4];
        let mut rig = Rig::new(
            cfg,
            Faults {
                silent_id: Some(silent),
                ..Faults::default()
            },
        );
        for _ in 0..4 {
            rig.cycle(Some(true));
        }
        let c = *rig.s().counters();
        // Cycle 2 sends motor enables instead of reads; cycles 1, 3 and 4 read the silent
        // servo, and retry it once each.
        assert_eq!(c.timeouts, 6);
        assert_eq!(c.retries, 3);
        assert_eq!(c.rule_violations, 0);
        assert_eq!(rig.s().servo(4).unwrap().consecutive_timeouts, 6);
        // The frame after each unanswered read starts no earlier than the timeout.
        let ev = &rig.events;
        for (i, e) in ev.iter().enumerate() {
            if e.tx && e.frame()[4] == silent && e.frame()[5] == 0 {
                let end = e.t_us + frame_us(e.frame().len(), 1_000_000);
                if let Some(next) = ev.get(i + 1) {
                    assert!(next.t_us >= end + 1000, "line held until the timeout");
                }
            }
        }
        let summary = trace::check(&rig.trace(), Rules::THESIS);
        assert!(summary.passed(), "{summary}");
    }

    /// The health table in both protocols: a servo that stops answering is offline after
    /// `offline_after` failed reads, left out of the reads (the cycle stays short), probed
    /// every `probe_every` cycles, and re-initialised (target, then motor enable) when it
    /// answers again.
    #[test]
    fn a_servo_that_stops_answering_goes_offline_is_probed_and_reinitialised() {
        for sync_protocol in [false, true] {
            let cfg = if sync_protocol {
                ScheduleConfig {
                    protocol: BusProtocol::Auto,
                    ..ScheduleConfig::default()
                }
            } else {
                ScheduleConfig {
                    reads_per_cycle: 30,
                    ..ScheduleConfig::default()
                }
            };
            let mut rig = Rig::new(cfg, Faults::default());
            for _ in 0..10 {
                rig.cycle(Some(true));
            }
            let silent = ids()[4];
            rig.io.line.set_faults(Faults {
                silent_id: Some(silent),
                ..Faults::default()
            });
            let mut offline_at = None;
            for c in 0..40 {
                rig.cycle(Some(true));
                if offline_at.is_none() && rig.s().servo(4).unwrap().health == ServoHealth::Offline
                {
                    offline_at = Some(c);
                }
            }
            let c = *rig.s().counters();
            assert!(offline_at.is_some_and(|c| c < 5), "{offline_at:?}");
            assert_eq!(c.offline_events, 1);
            // Probes: about one every 10 cycles, and nothing else reads it.
            assert!((3..=5).contains(&c.probes), "{c:?}");
            assert_eq!(
                rig.lp.feedback(0).link[4],
                shm_types::LinkState::Offline.code()
            );
            // Back: answered, then its target and motor enable, in later cycles.
            rig.io.line.set_faults(Faults::default());
            rig.events.clear();
            for _ in 0..15 {
                rig.cycle(Some(true));
            }
            assert_eq!(rig.s().servo(4).unwrap().health, ServoHealth::Online);
            assert_eq!(rig.s().counters().servo_reinits, 1, "sync {sync_protocol}");
            let enables: Vec<u64> = rig
                .events
                .iter()
                .filter(|e| e.tx)
                .filter_map(|e| {
                    servo_fw::protocol::Request::parse_bytes(e.frame())
                        .ok()
                        .map(|r| (e.t_us, r))
                })
                .filter(|(_, r)| {
                    r.id == silent
                        && r.register == servo_fw::registers::Register::MotorEnable as u8
                        && matches!(r.op, servo_fw::protocol::Operation::Write(p) if p.as_slice() == [1])
                })
                .map(|(t, _)| t)
                .collect();
            assert_eq!(
                enables.len(),
                1,
                "one motor enable for it (sync {sync_protocol})"
            );
            assert_eq!(rig.s().counters().rule_violations, 0);
            let summary = trace::check(&rig.trace(), Rules::THESIS);
            assert!(summary.passed(), "{summary}");
        }
    }

    #[test]
    fn corrupted_responses_count_crc_errors_and_are_retried() {
        let cfg = ScheduleConfig {
            reads_per_cycle: 10,
            offline_after: u8::MAX,
            ..ScheduleConfig::default()
        };
        let mut rig = Rig::new(
            cfg,
            Faults {
                corrupt_every_nth_response: 3,
                ..Faults::default()
            },
        );
        for _ in 0..10 {
            rig.cycle(Some(true));
        }
        let c = *rig.s().counters();
        assert!(c.crc_errors > 0);
        assert_eq!(
            c.crc_errors, c.timeouts,
            "each corrupted answer ends in a timeout"
        );
        assert!(c.retries > 0);
        assert_eq!(c.rule_violations, 0);
        // The trace shows the corrupted frames as bad CRCs (line faults, not the host's rule
        // violations), and nothing else.
        let summary = trace::check(&rig.trace(), Rules::THESIS);
        assert!(summary.passed(), "{summary}");
        assert_eq!(summary.line_faults.len() as u64, c.crc_errors);
        assert!(summary.line_faults.iter().all(|v| matches!(
            v,
            trace::Violation::BadCrc {
                dir: trace::Dir::Rx,
                ..
            }
        )));
    }

    #[test]
    fn echo_mismatches_are_collisions_and_writes_are_retried() {
        let mut rig = Rig::new(
            no_reads(),
            Faults {
                corrupt_every_nth_echo: 7,
                ..Faults::default()
            },
        );
        for _ in 0..6 {
            rig.cycle(Some(true));
        }
        let c = *rig.s().counters();
        assert!(c.collisions > 20, "{c:?}");
        // Every collided write is retried once, unless the retry itself collided again.
        assert!(c.retries > 0 && c.retries <= c.collisions, "{c:?}");
        assert_eq!(c.rule_violations, 0);
        let summary = trace::check(&rig.trace(), Rules::THESIS);
        assert!(summary.passed(), "{summary}");
    }

    #[test]
    fn api_errors() {
        let j = joints();
        assert_eq!(
            Scheduler::new(ScheduleConfig::default(), &[]).unwrap_err(),
            ScheduleError::ServoCount(0)
        );
        let mut dup = j.clone();
        dup[3].servo_id = dup[2].servo_id;
        assert_eq!(
            Scheduler::new(ScheduleConfig::default(), &dup).unwrap_err(),
            ScheduleError::BadServoId(dup[2].servo_id)
        );
        let mut s = Scheduler::new(ScheduleConfig::default(), &j).unwrap();
        let few = [0.0; 5];
        assert_eq!(
            s.begin_cycle(
                0,
                Some(TargetsIn {
                    seq: 1,
                    input_time_ns: 0,
                    angles_rad: &few
                })
            ),
            Err(ScheduleError::TargetCount {
                given: 5,
                servos: 30
            })
        );
        s.begin_cycle(0, None).unwrap();
        assert_eq!(s.begin_cycle(0, None), Err(ScheduleError::CycleInProgress));
    }

    #[test]
    fn latency_is_measured_once_per_input_from_its_input_time() {
        let mut rig = Rig::new(no_reads(), Faults::default());
        let r = rig.cycle(Some(true));
        // input at 0.5 ms, first frame at the cycle start (µs → ns).
        assert_eq!(r.inputs_on_wire, 1);
        assert_eq!(r.input_latency_ns[0], r.start_us * 1000 - 500_000);
        assert_eq!(r.input_time_ns[0], 500_000);
        // The same input in later samples is not reported again.
        let r = rig.cycle(Some(true));
        assert_eq!(r.inputs_on_wire, 0);
    }

    #[test]
    fn new_targets_reach_the_next_target_frame_within_the_cycle() {
        let mut rig = Rig::new(no_reads(), Faults::default());
        for _ in 0..3 {
            rig.cycle(Some(true));
        }
        // Mid-cycle, at 4.0 ms into it, a new sample for a new input arrives.
        let start = rig.io.now_us;
        let arrive = start + 4_000;
        rig.seq += 1;
        rig.angles = vec![0.3; 30];
        let mut pending = Some(rig.sample(arrive * 1000));
        let before = rig.events.len();
        let r = rig.cycle_with(move |now| if now >= arrive { pending.take() } else { None });
        assert_eq!(r.inputs_on_wire, 1);
        // The first target frame after the arrival carries it: within one frame slot.
        let lat_us = r.input_latency_ns[0] / 1000;
        assert!(lat_us <= 300, "{lat_us} µs");
        let new_counts = joints()[0].theta_to_counts(0.3).counts.to_le_bytes();
        let writes: Vec<&WireEvent> = rig.events[before..]
            .iter()
            .filter(|e| e.tx && e.frame()[7] == Register::TargetPosition as u8)
            .collect();
        assert_eq!(writes.len(), 30);
        for w in &writes {
            let servo = joints()
                .iter()
                .position(|j| j.servo_id == w.frame()[4])
                .unwrap();
            let counts = joints()[servo].theta_to_counts(if w.t_us >= arrive { 0.3 } else { 0.1 });
            assert_eq!(&w.frame()[8..10], &counts.counts.to_le_bytes(), "{w:?}");
        }
        assert!(writes.iter().any(|w| w.frame()[8..10] == new_counts[..]));
        let summary = trace::check(&rig.trace(), Rules::THESIS);
        assert!(summary.passed(), "{summary}");
    }

    fn sync(read_every: u8) -> ScheduleConfig {
        ScheduleConfig {
            protocol: BusProtocol::Auto,
            sync_read_every: read_every,
            // The cycles' frames are pinned: no motor-enable checks.
            enable_check_every: 0,
            ..ScheduleConfig::default()
        }
    }

    /// The probe cycle and the two cycles of enabling; returns the rig in `Active`.
    fn started(cfg: ScheduleConfig, faults: Faults) -> Rig {
        let mut rig = Rig::new(cfg, faults);
        let probe = rig.cycle(Some(true));
        assert_eq!(probe.reads, 30, "{probe:?}");
        assert_eq!(probe.target_writes, 0);
        assert_eq!(rig.s().protocol(), ProtocolStatus::Sync);
        assert!(rig.s().servos().all(|s| s.protocol_version == Some(2)));
        rig.cycle(Some(true)); // enabling
        rig.cycle(Some(true)); // enabled
        rig
    }

    #[test]
    fn sync_cycles_write_all_targets_in_one_frame_and_read_all_positions() {
        let mut rig = started(sync(1), Faults::default());
        let mut periods = Vec::new();
        for _ in 0..6 {
            let before = rig.io.now_us;
            let r = rig.cycle(Some(true));
            assert_eq!(r.safety, SafetyState::Active);
            assert_eq!((r.frames, r.target_writes, r.reads), (2, 30, 30), "{r:?}");
            assert_eq!(r.responses, 30);
            periods.push(r.period_us);
            // Every servo's position is from this cycle.
            assert!(rig.s().servos().all(|s| s.position_at_us > before));
        }
        // 1000 µs sync write, 180 µs gap, 400 µs sync read, 40 µs delay + 30 slots of
        // 130 µs (the last response 110 µs), 180 µs gap.
        assert!(periods[1..].iter().all(|&p| p == 5680), "{periods:?}");
        let c = rig.s().counters();
        assert_eq!((c.rule_violations, c.collisions, c.timeouts), (0, 0, 0));
        let summary = trace::check(&rig.trace(), Rules::THESIS);
        assert!(summary.passed(), "{summary}");
        assert!(summary.every_servo_every_cycle(), "{summary}");
        assert_eq!(summary.totals.violations, 0, "{summary}");
    }

    #[test]
    fn sync_cycles_without_reads_write_every_target_every_2_2_ms() {
        let mut rig = started(sync(0), Faults::default());
        let mut periods = Vec::new();
        for _ in 0..6 {
            let r = rig.cycle(Some(true));
            assert_eq!((r.frames, r.target_writes, r.reads), (1, 30, 0), "{r:?}");
            periods.push(r.period_us);
        }
        assert!(periods[1..].iter().all(|&p| p == 2200), "{periods:?}");
        // Every third cycle reads.
        let mut rig = started(sync(3), Faults::default());
        let reads: Vec<u16> = (0..6).map(|_| rig.cycle(Some(true)).reads).collect();
        assert_eq!(reads.iter().filter(|&&r| r == 30).count(), 2, "{reads:?}");
        let summary = trace::check(&rig.trace(), Rules::THESIS);
        assert!(summary.passed(), "{summary}");
        assert_eq!(rig.s().counters().rule_violations, 0);
    }

    #[test]
    fn a_silent_servo_misses_its_slot_and_the_others_keep_theirs() {
        // Silent after the start (silent at the start, `auto` would choose the thesis);
        // never offline here (see the health-table tests).
        let cfg = ScheduleConfig {
            offline_after: u8::MAX,
            ..sync(1)
        };
        let mut rig = started(cfg, Faults::default());
        rig.io.line.set_faults(Faults {
            silent_id: Some(7),
            ..Faults::default()
        });
        let t0 = rig.s().counters().timeouts;
        for _ in 0..4 {
            let r = rig.cycle(Some(true));
            assert_eq!(r.responses, 29, "{r:?}");
        }
        let c = rig.s().counters();
        assert_eq!(c.timeouts - t0, 4);
        let silent = rig.s().servos().position(|s| s.id == 7).unwrap();
        for (i, st) in rig.s().servos().enumerate() {
            let want = if i == silent { 4 } else { 0 };
            assert!(st.consecutive_timeouts >= want, "servo {i}: {st:?}");
            if i != silent {
                assert_eq!(st.consecutive_timeouts, 0);
            }
        }
        assert_eq!(c.rule_violations, 0);
        let summary = trace::check(&rig.trace(), Rules::THESIS);
        assert!(summary.passed(), "{summary}");
    }

    #[test]
    fn the_health_settings_come_from_the_configuration_and_default_alike() {
        let mut project = rt_config::Config::default();
        let sc = ScheduleConfig::from_config(&project.bus, &project.safety);
        let d = ScheduleConfig::default();
        assert_eq!(
            (sc.offline_after, sc.probe_every, sc.enable_check_every),
            (d.offline_after, d.probe_every, d.enable_check_every)
        );
        project.bus.offline_after = 7;
        project.bus.probe_every = 40;
        project.bus.enable_check_every = 0;
        let sc = ScheduleConfig::from_config(&project.bus, &project.safety);
        assert_eq!(
            (sc.offline_after, sc.probe_every, sc.enable_check_every),
            (7, 40, 0)
        );
    }

    #[test]
    fn a_position_jump_gets_the_servos_motor_enable_read_next_cycle() {
        let mut rig = started(sync(1), Faults::default());
        for _ in 0..3 {
            assert_eq!(rig.cycle(Some(true)).frames, 2);
        }
        assert_eq!(rig.s().counters().position_jumps, 0, "steady: no jump");
        // The ideal servos are where their target is: a target 34° away in one cycle reads
        // back as a position jump (more than 5° + 720°/s over one 5.7 ms cycle).
        rig.angles[3] += 0.6;
        assert_eq!(rig.cycle(Some(true)).frames, 2);
        let c = *rig.s().counters();
        assert_eq!((c.position_jumps, c.reset_suspects), (1, 1));
        // Next cycle: its motor enable is read (3 frames); it is on, so nothing else.
        assert_eq!(rig.cycle(Some(true)).frames, 3);
        assert_eq!(rig.cycle(Some(true)).frames, 2);
        let c = *rig.s().counters();
        assert_eq!((c.resets_detected, c.reset_suspects), (0, 1));
        assert_eq!(c.rule_violations, 0);
    }

    #[test]
    fn an_echo_short_of_a_byte_costs_that_frame_only() {
        // The thesis protocol: 30 target writes back to back, their echoes pipelined. An
        // echo that lost a byte must not shift the comparison of the echoes after it (before
        // the echo resynchronisation, each such loss made every later echo of the cycle a
        // collision).
        for at in [0u8, 3, 5, 8, 11] {
            let cfg = ScheduleConfig {
                offline_after: u8::MAX,
                reads_per_cycle: 2,
                ..ScheduleConfig::default()
            };
            let mut rig = Rig::new(cfg, Faults::default());
            for _ in 0..3 {
                rig.cycle(Some(true));
            }
            rig.io.line.set_faults(Faults {
                drop_byte_of_nth_echo: 13,
                drop_byte_at: at,
                ..Faults::default()
            });
            let c0 = *rig.s().counters();
            let mut frames = 0u64;
            for _ in 0..20 {
                frames += u64::from(rig.cycle(Some(true)).frames);
            }
            let c = *rig.s().counters();
            let short = frames / 13;
            let collisions = c.collisions - c0.collisions;
            assert!(
                collisions.abs_diff(short) <= 1,
                "byte {at}: {collisions} collisions for {short} short echoes ({frames} frames): {c:?}"
            );
            assert_eq!(c.rule_violations, 0, "byte {at}");
            let summary = trace::check(&rig.trace(), Rules::THESIS);
            assert!(summary.passed(), "byte {at}: {summary}");
        }
    }

    #[test]
    fn a_response_short_of_a_byte_costs_that_response_only() {
        // Resynchronisation within one frame: a response that lost a byte on the way takes
        // the first byte of the next one into its CRC and is rejected; the receiver drops
        // only its first byte and finds the next response's header, so the next servo of
        // the sync read is heard. Whichever byte is lost (header, ID, error code, length,
        // data, CRC), each lost byte costs exactly the one response it was part of.
        for at in 0..11u8 {
            let cfg = ScheduleConfig {
                offline_after: u8::MAX,
                ..sync(1)
            };
            let mut rig = started(cfg, Faults::default());
            rig.io.line.set_faults(Faults {
                drop_byte_of_nth_response: 7,
                drop_byte_at: at,
                ..Faults::default()
            });
            let c0 = *rig.s().counters();
            let (sent0, short0) = rig.io.line.responses_sent();
            for _ in 0..14 {
                rig.cycle(Some(true));
            }
            let c = *rig.s().counters();
            let (sent, short) = rig.io.line.responses_sent();
            // Every 7th response short of a byte (also the answers to the motor-enable reads
            // that the missed reads make suspect), each lost alone: the others all heard.
            let short = u64::from(short - short0);
            assert!(short >= 60, "byte {at}: {short}");
            assert_eq!(c.timeouts - c0.timeouts, short, "byte {at}: {c:?}");
            assert_eq!(
                c.responses - c0.responses,
                u64::from(sent - sent0) - short,
                "byte {at}: {c:?}"
            );
            assert_eq!(c.rule_violations, 0, "byte {at}");
            let summary = trace::check(&rig.trace(), Rules::THESIS);
            assert!(summary.passed(), "byte {at}: {summary}");
        }
    }

    #[test]
    fn old_servos_keep_the_thesis_protocol_or_refuse_sync() {
        let line = || IdealServos::new(&ids(), 1_000_000, true, 40).with_protocol(1);
        let mut rig = Rig::with_line(sync(1), line());
        rig.cycle(Some(true));
        assert_eq!(rig.s().protocol(), ProtocolStatus::Thesis);
        assert!(rig.s().servos().all(|s| s.protocol_version == Some(1)));
        rig.cycle(Some(true));
        rig.cycle(Some(true));
        let r = rig.cycle(Some(true));
        assert_eq!((r.frames, r.target_writes), (32, 30), "{r:?}");

        let cfg = ScheduleConfig {
            protocol: BusProtocol::Sync,
            ..sync(1)
        };
        let mut rig = Rig::with_line(cfg, line());
        rig.cycle(Some(true));
        let id = ids()[0];
        assert_eq!(
            rig.s().protocol(),
            ProtocolStatus::Refused {
                id,
                version: Some(1)
            }
        );
        let mut none = |_| None;
        let e = rig
            .lp
            .run_cycle(&mut rig.io, &mut none, |_| {})
            .unwrap_err();
        assert_eq!(
            e,
            ScheduleError::SyncRefused {
                id,
                version: Some(1)
            }
        );
        assert!(e.to_string().contains("protocol version 1"), "{e}");

        // `thesis` never probes.
        let cfg = ScheduleConfig {
            protocol: BusProtocol::Thesis,
            ..sync(1)
        };
        let mut rig = Rig::new(cfg, Faults::default());
        let r = rig.cycle(Some(true));
        assert_eq!(rig.s().protocol(), ProtocolStatus::Thesis);
        assert_eq!(r.target_writes, 30);
    }

    #[test]
    fn the_sync_write_carries_targets_that_arrive_just_before_it() {
        let mut rig = started(sync(1), Faults::default());
        rig.cycle(Some(true));
        // A new sample arrives after the cycle start, before the sync write is sent: the
        // scheduler asks for the latest targets right before the frame.
        rig.seq += 1;
        rig.angles = vec![0.3; 30];
        let mut pending = Some(rig.sample(1));
        let mut calls = 0;
        let before = rig.events.len();
        let r = rig.cycle_with(move |_| {
            calls += 1;
            if calls == 2 {
                pending.take()
            } else {
                None
            }
        });
        assert_eq!(r.target_writes, 30);
        let w = rig.events[before..].iter().find(|e| e.tx).unwrap();
        assert_eq!(w.frame()[5], 2, "a sync write");
        let first = joints()[0].theta_to_counts(0.3).counts.to_le_bytes();
        assert_eq!(&w.frame()[9..11], &first[..], "{w:?}");
        for j in joints() {
            let want = j.theta_to_counts(0.3).counts;
            assert_eq!(rig.io.line.target_of(j.servo_id), Some(want));
        }
    }
}
