//! The messages exchanged over shared memory.
//!
//! Every type here is `#[repr(C)]`, `Copy`, fixed-size and free of pointers, so a sample can be
//! written by one process and read in place by another. Fields are ordered from the largest
//! alignment to the smallest and padding is spelled out as `reserved` bytes (always zero), so
//! there is no implicit padding: the compile-time assertions below pin each size, and a layout
//! change forces a new `type_name` version (`"JointTargets.v2"`), which iceoryx2 checks when a
//! process opens a service, so mismatched builds refuse to talk instead of misreading bytes.
//!
//! Numbers: geometry and kinematics are `f64` (the motion core computes in `f64`; converting at
//! every hop would only lose bits), servo readings stay in their wire types (`u16` counts, `f32`
//! amperes), durations are integer µs and clock readings integer ns. Indices follow the legs
//! (0..6 for legs 1..6 of ARCHITECTURE.md section 4) and, for joints, Θ1..Θ5 (0..5). Servo
//! index `leg * 5 + joint` is the same order flattened.
//!
//! Each field's documentation ends with its unit in brackets: SI units (`[m]`, `[m/s]`,
//! `[rad]`, `[A]`, `[µs]`, `[ns]`), `[counts]` for servo position counts, `[1]` for counters and
//! sequence numbers, `[code]` for an enumeration's `u8` code, `[bits]` for a bit set and `[-]`
//! for values without a unit.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::codes::{BusState, Gait, IkStatus, LinkState, LogLevel, ProcessKind, ProcessState};
use crate::codes::{ServoErrorCode, UnknownCode};
use crate::names::Topic;

/// Number of legs.
pub const LEGS: usize = 6;
/// Joints (servos) per leg.
pub const JOINTS_PER_LEG: usize = 5;
/// Servos on the bus, `LEGS * JOINTS_PER_LEG`.
pub const SERVOS: usize = LEGS * JOINTS_PER_LEG;

/// Value of a `u32` µs field (an age or a latency) that has no measurement yet.
pub const NOT_AVAILABLE_US: u32 = u32::MAX;

/// A message type of the process graph: its topic, its versioned type name and its stamp.
pub trait Message: ZeroCopySend + Copy + core::fmt::Debug + Send + 'static {
    /// The topic (service) this message is published on.
    const TOPIC: Topic;
    /// The versioned type name iceoryx2 checks when a service is opened (also given to the
    /// `ZeroCopySend` derive; the integration tests read it back from a live service).
    const TYPE_NAME: &'static str;
    /// The sequence number and clock stamps.
    fn stamp(&self) -> &Stamp;
    /// Mutable access to the stamp, to fill it just before publishing.
    fn stamp_mut(&mut self) -> &mut Stamp;
}

/// Sequence number and clock stamps carried by every message (the stamping rules are in the
/// crate documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("Stamp.v1")]
pub struct Stamp {
    /// Number of this sample from its publisher: 1 for the first sample, +1 for each next one.
    /// 0 marks a value that was never published. `[1]`
    pub seq: u64,
    /// CLOCK_MONOTONIC time at which teleop received the input this sample derives from, in
    /// ns; 0 when it derives from no teleop input. `[ns]`
    pub input_time_ns: u64,
    /// CLOCK_MONOTONIC time at which this sample was published, in ns. `[ns]`
    pub publish_time_ns: u64,
}

impl Stamp {
    /// Time from the teleop input to `now_ns`, in ns; `None` when the sample derives from no
    /// input or `now_ns` is earlier than the input (clock readings from another boot).
    pub fn input_age_ns(&self, now_ns: u64) -> Option<u64> {
        if self.input_time_ns == 0 {
            return None;
        }
        now_ns.checked_sub(self.input_time_ns)
    }
}

/// Hands out consecutive sequence numbers for one publisher (1, 2, 3, ...).
#[derive(Debug, Clone, Default)]
pub struct Sequencer {
    last: u64,
}

impl Sequencer {
    /// A sequencer whose first number is 1.
    pub const fn new() -> Self {
        Self { last: 0 }
    }

    /// The stamp of the next sample: the next sequence number, the input time it derives from
    /// and its publish time (both CLOCK_MONOTONIC ns).
    pub fn next(&mut self, input_time_ns: u64, publish_time_ns: u64) -> Stamp {
        // 0 means "never published"; after 2^64 samples skip it instead of reusing it.
        self.last = self.last.wrapping_add(1).max(1);
        Stamp {
            seq: self.last,
            input_time_ns,
            publish_time_ns,
        }
    }

    /// The last sequence number handed out (0 before the first).
    pub const fn last(&self) -> u64 {
        self.last
    }
}

/// Body velocity in the body frame S0.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("Twist2.v1")]
pub struct Twist2 {
    /// Forward speed along x of S0. `[m/s]`
    pub vx: f64,
    /// Sideways speed along y of S0 (left positive). `[m/s]`
    pub vy: f64,
    /// Turn rate about z of S0 (counter-clockwise positive). `[rad/s]`
    pub yaw_rate: f64,
}

/// Planar body pose in the odometry frame (the body frame S0 at start-up, z up).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("Pose2.v1")]
pub struct Pose2 {
    /// Position along x of the odometry frame. `[m]`
    pub x: f64,
    /// Position along y of the odometry frame. `[m]`
    pub y: f64,
    /// Heading about z, counter-clockwise from x. `[rad]`
    pub yaw: f64,
}

/// Commanded motion (ARCHITECTURE.md section 9): body velocity and body pose, SI units. The one
/// record of the seven numbers an operator commands: teleop's lines, its remote, the gait's
/// planner input and the status lines all carry it.
///
/// Velocities are of the body centre in the ground-aligned body frame S0; height and Euler
/// angles are the body pose of thesis 6.2 (eq. 6.16).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[repr(C)]
#[type_name("Motion.v1")]
pub struct Motion {
    /// Commanded forward speed along x of S0. `[m/s]`
    pub vx: f64,
    /// Commanded sideways speed along y of S0 (left positive). `[m/s]`
    pub vy: f64,
    /// Commanded turn rate about z of S0 (counter-clockwise positive). `[rad/s]`
    pub yaw_rate: f64,
    /// Commanded body height above the ground. `[m]`
    pub height: f64,
    /// Commanded body yaw Ψ relative to the feet. `[rad]`
    pub yaw: f64,
    /// Commanded body pitch Θ. `[rad]`
    pub pitch: f64,
    /// Commanded body roll Φ. `[rad]`
    pub roll: f64,
}

impl Motion {
    /// Standing still, level, at `height` metres.
    pub const fn stand(height: f64) -> Self {
        Motion {
            vx: 0.0,
            vy: 0.0,
            yaw_rate: 0.0,
            height,
            yaw: 0.0,
            pitch: 0.0,
            roll: 0.0,
        }
    }

    /// The fields by name, in declaration order.
    pub const fn fields(&self) -> [(&'static str, f64); 7] {
        [
            ("vx", self.vx),
            ("vy", self.vy),
            ("yaw_rate", self.yaw_rate),
            ("height", self.height),
            ("yaw", self.yaw),
            ("pitch", self.pitch),
            ("roll", self.roll),
        ]
    }

    /// The first field that is NaN or infinite, by name.
    pub fn first_non_finite(&self) -> Option<&'static str> {
        self.fields()
            .into_iter()
            .find(|(_, v)| !v.is_finite())
            .map(|(name, _)| name)
    }

    /// True when every number is finite.
    pub fn is_finite(&self) -> bool {
        self.first_non_finite().is_none()
    }

    /// The body velocity part.
    pub const fn twist(&self) -> Twist2 {
        Twist2 {
            vx: self.vx,
            vy: self.vy,
            yaw_rate: self.yaw_rate,
        }
    }
}

/// One validated teleop command (ARCHITECTURE.md section 9), teleop -> gait.
///
/// `stamp.input_time_ns` is the time teleop received the line; it is the input time every
/// downstream message carries. (The seven motion numbers were fields of their own before
/// [`Motion`] existed; the layout is the same, so the type name stays `TeleopCommand.v1`.)
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("TeleopCommand.v1")]
pub struct TeleopCommand {
    /// Sequence number and clock stamps; `input_time_ns` is the receive time of the line.
    pub stamp: Stamp,
    /// The `seq` field of the client's line, echoed in teleop's status lines. `[1]`
    pub client_seq: u64,
    /// Commanded body velocity and pose.
    pub motion: Motion,
    /// Requested gait, a [`Gait`] code. `[code]`
    pub gait: u8,
    /// Always zero. `[-]`
    pub reserved: [u8; 7],
}

impl TeleopCommand {
    /// The requested gait.
    ///
    /// # Errors
    /// [`UnknownCode`] when `gait` is not a [`Gait`] code.
    pub fn gait(&self) -> Result<Gait, UnknownCode> {
        Gait::try_from(self.gait)
    }

    /// True when every number is finite (teleop rejects non-finite input; readers check again).
    pub fn is_finite(&self) -> bool {
        self.motion.is_finite()
    }
}

/// Foot targets of one gait step, gait -> ik.
///
/// Body pose (height, yaw/pitch/roll) is already applied: the points are where the feet must
/// be relative to the body.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("FootTargets.v1")]
pub struct FootTargets {
    /// Sequence number and clock stamps; `input_time_ns` of the teleop command applied.
    pub stamp: Stamp,
    /// Foot points A of legs 1..6 in the body frame S0, `[leg][x, y, z]`. `[m]`
    pub feet: [[f64; 3]; LEGS],
    /// Foot directions v of legs 1..6 in S0, unit vectors, `[leg][x, y, z]`. `[1]`
    pub directions: [[f64; 3]; LEGS],
    /// Body velocity applied in this step (after ramps and limits). `[m/s, rad/s]`
    pub velocity: Twist2,
    /// Dead-reckoned body pose, integrated from the applied velocity. `[m, rad]`
    pub odometry: Pose2,
    /// Bit `leg` set when that leg is in stance (foot on the ground), clear in swing. `[bits]`
    pub stance_mask: u8,
    /// Gait in use, a [`Gait`] code. `[code]`
    pub gait: u8,
    /// Always zero. `[-]`
    pub reserved: [u8; 6],
}

impl FootTargets {
    /// The gait in use.
    ///
    /// # Errors
    /// [`UnknownCode`] when `gait` is not a [`Gait`] code.
    pub fn gait(&self) -> Result<Gait, UnknownCode> {
        Gait::try_from(self.gait)
    }

    /// True when leg `leg` (0..6) is in stance; false for swing or an index out of range.
    pub fn in_stance(&self, leg: usize) -> bool {
        leg < LEGS && self.stance_mask & (1 << leg) != 0
    }

    /// True when every number is finite.
    pub fn is_finite(&self) -> bool {
        let v = &self.velocity;
        let o = &self.odometry;
        self.feet
            .iter()
            .chain(&self.directions)
            .flatten()
            .all(|c| c.is_finite())
            && [v.vx, v.vy, v.yaw_rate, o.x, o.y, o.yaw]
                .iter()
                .all(|c| c.is_finite())
    }
}

/// The hand-over roles of a [`GaitState`] sample (its `role` field).
pub mod gait_role {
    /// The state after a step of the gait process that is driving (published every step).
    pub const ACTIVE: u8 = 0;
    /// The last state of a gait process that is stopping (SIGTERM during a swap): the process
    /// that takes over continues from exactly this state.
    pub const FINAL: u8 = 1;
    /// A gait process that stands by to take over (a swap candidate); its other fields are
    /// zero.
    pub const STANDBY: u8 = 2;
}

/// Bits of [`GaitLegState::flags`].
pub mod gait_leg {
    /// The foot is in the air (a swing).
    pub const SWING: u8 = 1 << 0;
    /// Lift-off is at the end of this step: the foot is still down.
    pub const LIFTING: u8 = 1 << 1;
    /// The leg passes a swing slot with its foot down.
    pub const SKIPPING: u8 = 1 << 2;
    /// The leg has lifted in the present gait's timing since the last gait switch.
    pub const RETIMED: u8 = 1 << 3;
}

/// Bits of [`GaitState::flags`].
pub mod gait_flags {
    /// The gait clock runs.
    pub const WALKING: u8 = 1 << 0;
    /// The last step ran under the teleop watchdog.
    pub const STALE: u8 = 1 << 1;
    /// `last_valid` holds the last valid planner command.
    pub const LAST_VALID: u8 = 1 << 2;
    /// `command` holds the last teleop command received.
    pub const COMMAND: u8 = 1 << 3;
    /// A gait switch is pending (`pending_gait`, `pending_waited_s`).
    pub const PENDING: u8 = 1 << 4;
    /// The pending switch gave up re-timing and stops the robot to switch.
    pub const PENDING_STOPPING: u8 = 1 << 5;
    /// A step has been taken (`last_step_ns` is valid).
    pub const STEPPED: u8 = 1 << 6;
}

/// One leg of a [`GaitState`]: the planner's per-leg state, in the ground-aligned frame N
/// under the body centre (gait crate documentation, "Frames").
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("GaitLegState.v1")]
pub struct GaitLegState {
    /// Foot position in N, horizontal `[x, y]`. `[m]`
    pub p: [f64; 2],
    /// Foot velocity in N. `[m/s]`
    pub v: [f64; 2],
    /// Foot acceleration in N. `[m/s²]`
    pub a: [f64; 2],
    /// Landing point of the current swing in N. `[m]`
    pub target: [f64; 2],
    /// Foot above the ground. `[m]`
    pub z: f64,
    /// Highest point of the current swing above the ground. `[m]`
    pub peak: f64,
    /// Whole duration of the current swing. `[s]`
    pub swing_duration: f64,
    /// Time left in the current swing at the start of the next step. `[s]`
    pub swing_left: f64,
    /// Time on the ground since the last touchdown. `[s]`
    pub down_for: f64,
    /// Time until the next lift-off in the old gait's timing (gait switch). `[s]`
    pub old_next: f64,
    /// Stance after the last old-gait swing of a gait switch. `[s]`
    pub old_final_stance: f64,
    /// Duration of the stance the current swing lands into. `[s]`
    pub stance_plan: f64,
    /// Lift and placement time of the current swing. `[s]`
    pub lift_time: f64,
    /// Phase offset of the leg: leg phase = clock phase + offset (mod 1). `[1]`
    pub offset: f64,
    /// Swing slots still to pass with the foot down (gait switch). `[1]`
    pub skip_slots: u32,
    /// Lift-offs still to take in the old gait's timing (gait switch). `[1]`
    pub old_lifts: u32,
    /// Bits of [`gait_leg`]. `[bits]`
    pub flags: u8,
    /// Always zero. `[-]`
    pub reserved: [u8; 7],
}

/// The gait planner's whole state after a step, gait -> the gait process that takes over
/// (`hexapod/<instance>/gait/state`).
///
/// Published by the driving gait process after every step (`role` [`gait_role::ACTIVE`]) and
/// once more when it stops for a swap ([`gait_role::FINAL`]); a swap candidate announces
/// itself with [`gait_role::STANDBY`]. A process that imports it continues bit for bit (the
/// hand-over rules are in the gait crate's `handover` module).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("GaitState.v1")]
pub struct GaitState {
    /// Sequence number and clock stamps; `input_time_ns` of the command in use.
    pub stamp: Stamp,
    /// When the last step was taken (CLOCK_MONOTONIC). `[ns]`
    pub last_step_ns: u64,
    /// When the next periodic step is due (CLOCK_MONOTONIC). `[ns]`
    pub next_tick_ns: u64,
    /// Sequence number of the last `FootTargets` published. `[1]`
    pub feet_seq: u64,
    /// Gait clock phase, fraction of the cycle in [0, 1). `[1]`
    pub phase: f64,
    /// Body twist applied to the stance feet. `[m/s, rad/s]`
    pub twist: Twist2,
    /// Odometry pose. `[m, rad]`
    pub odometry: Pose2,
    /// Tracked body pose `[height, yaw, pitch, roll]`. `[m, rad]`
    pub pose: [f64; 4],
    /// Rates of the tracked body pose. `[m/s, rad/s]`
    pub pose_rate: [f64; 4],
    /// Stance time of the gait switched from while a switch is under way (0 otherwise). `[s]`
    pub transition_stance: f64,
    /// Cycle time of the gait switched from while a switch is under way. `[s]`
    pub transition_cycle: f64,
    /// Share of the commanded twist a switch under way was planned for. `[1]`
    pub transition_speed: f64,
    /// Time the pending switch has waited. `[s]`
    pub pending_waited_s: f64,
    /// The last valid planner command (velocity and pose; its gait in `last_valid_gait`).
    pub last_valid: Motion,
    /// The last teleop command received (with its stamps: the watchdog runs on).
    pub command: TeleopCommand,
    /// The six legs.
    pub legs: [GaitLegState; LEGS],
    /// Operating-system process id of the publisher. `[-]`
    pub pid: u32,
    /// Hand-over role, one of [`gait_role`]. `[code]`
    pub role: u8,
    /// Gait in use, a [`Gait`] code. `[code]`
    pub gait: u8,
    /// Gait of `last_valid`, a [`Gait`] code. `[code]`
    pub last_valid_gait: u8,
    /// Gait of a pending switch, a [`Gait`] code. `[code]`
    pub pending_gait: u8,
    /// Bits of [`gait_flags`]. `[bits]`
    pub flags: u8,
    /// Always zero. `[-]`
    pub reserved: [u8; 7],
}

impl GaitState {
    /// True when every number is finite.
    pub fn is_finite(&self) -> bool {
        let t = &self.twist;
        let o = &self.odometry;
        let globals = [
            self.phase,
            t.vx,
            t.vy,
            t.yaw_rate,
            o.x,
            o.y,
            o.yaw,
            self.transition_stance,
            self.transition_cycle,
            self.transition_speed,
            self.pending_waited_s,
        ];
        globals.iter().all(|v| v.is_finite())
            && self
                .pose
                .iter()
                .chain(&self.pose_rate)
                .all(|v| v.is_finite())
            && self.last_valid.is_finite()
            && self.command.is_finite()
            && self.legs.iter().all(|l| {
                [
                    l.z,
                    l.peak,
                    l.swing_duration,
                    l.swing_left,
                    l.down_for,
                    l.old_next,
                    l.old_final_stance,
                    l.stance_plan,
                    l.lift_time,
                    l.offset,
                ]
                .iter()
                .chain(&l.p)
                .chain(&l.v)
                .chain(&l.a)
                .chain(&l.target)
                .all(|v| v.is_finite())
            })
    }
}

/// Bits of [`JointTargets::clamp_flags`]: what the IK of a leg had to clamp.
pub mod clamp {
    /// Joint Θ(i+1) was clamped to its limit: `JOINT[i]`, i in 0..5.
    pub const JOINT: [u8; super::JOINTS_PER_LEG] = [1 << 0, 1 << 1, 1 << 2, 1 << 3, 1 << 4];
    /// The foot point was out of reach and was pulled onto the reachable workspace.
    pub const REACH: u8 = 1 << 5;
    /// The foot direction was parallel to the leg axis (n = 0); the leg plane was kept from
    /// the previous solution.
    pub const DEGENERATE: u8 = 1 << 6;
    /// Every defined bit.
    pub const ALL: u8 = 0x7f;
}

/// Joint angles for all 30 servos, ik -> bus.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("JointTargets.v1")]
pub struct JointTargets {
    /// Sequence number and clock stamps; `input_time_ns` of the foot targets solved.
    pub stamp: Stamp,
    /// Joint angles Θ1..Θ5 (ARCHITECTURE.md section 4) of legs 1..6, `[leg][joint]`. `[rad]`
    pub angles: [[f64; JOINTS_PER_LEG]; LEGS],
    /// IK outcome per leg, an [`IkStatus`] code; a rejected leg repeats its last accepted
    /// angles. `[code]`
    pub ik_status: [u8; LEGS],
    /// What the IK of each leg clamped, bits of [`clamp`]. `[bits]`
    pub clamp_flags: [u8; LEGS],
    /// Always zero. `[-]`
    pub reserved: [u8; 4],
}

impl JointTargets {
    /// The IK outcome of every leg.
    pub fn statuses(&self) -> [Result<IkStatus, UnknownCode>; LEGS] {
        self.ik_status.map(IkStatus::try_from)
    }

    /// True when every angle is finite.
    pub fn is_finite(&self) -> bool {
        self.angles.iter().flatten().all(|a| a.is_finite())
    }
}

/// What the bus last heard from each servo, bus -> anyone. Servo index `leg * 5 + joint`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("ServoFeedback.v2")]
pub struct ServoFeedback {
    /// Sequence number and clock stamps; `input_time_ns` of the joint targets in use.
    pub stamp: Stamp,
    /// Last current reading (register 10), as the servo sent it. `[A]`
    pub current: [f32; SERVOS],
    /// Time from the last position reading to `stamp.publish_time_ns`, saturating;
    /// [`NOT_AVAILABLE_US`] when never read. `[µs]`
    pub position_age_us: [u32; SERVOS],
    /// Time from the last current reading to `stamp.publish_time_ns`, saturating;
    /// [`NOT_AVAILABLE_US`] when never read. `[µs]`
    pub current_age_us: [u32; SERVOS],
    /// Last present position reading (register 3), 0..48496 for 0..360°. `[counts]`
    pub position: [u16; SERVOS],
    /// Error byte of the servo's last response, a [`ServoErrorCode`] code. `[code]`
    pub error: [u8; SERVOS],
    /// Whether the servo answers, a [`LinkState`] code. `[code]`
    pub link: [u8; SERVOS],
    /// Target position last written to the servo, as `position`; [`NO_COUNTS`] before the
    /// first. A position read after it, against it, is the servo's tracking error. `[counts]`
    pub target: [u16; SERVOS],
    /// Zero.
    pub reserved: [u8; 4],
}

/// A [`ServoFeedback::target`] not written yet.
pub const NO_COUNTS: u16 = u16::MAX;

impl Default for ServoFeedback {
    /// Nothing heard yet: no readings, links unknown.
    fn default() -> Self {
        Self {
            stamp: Stamp::default(),
            current: [0.0; SERVOS],
            position_age_us: [NOT_AVAILABLE_US; SERVOS],
            current_age_us: [NOT_AVAILABLE_US; SERVOS],
            position: [0; SERVOS],
            error: [ServoErrorCode::None.code(); SERVOS],
            link: [LinkState::Unknown.code(); SERVOS],
            target: [NO_COUNTS; SERVOS],
            reserved: [0; 4],
        }
    }
}

impl ServoFeedback {
    /// The error byte of every servo.
    pub fn errors(&self) -> [Result<ServoErrorCode, UnknownCode>; SERVOS] {
        self.error.map(ServoErrorCode::try_from)
    }

    /// The servos whose last response carried [`ServoErrorCode::Protection`] (the over-current
    /// or over-temperature protection tripped and latched: motor off until re-enabled), bit
    /// `i` for servo index `i` (`leg * 5 + joint`).
    pub fn protection_tripped(&self) -> u32 {
        const _: () = assert!(SERVOS <= 32);
        self.error
            .iter()
            .enumerate()
            .filter(|(_, &e)| e == ServoErrorCode::Protection.code())
            .fold(0, |m, (i, _)| m | 1 << i)
    }

    /// The link state of every servo.
    pub fn links(&self) -> [Result<LinkState, UnknownCode>; SERVOS] {
        self.link.map(LinkState::try_from)
    }
}

/// Bus statistics, published by the bus after every full-update cycle. Counters count since the
/// bus process started.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("BusStats.v3")]
pub struct BusStats {
    /// Sequence number and clock stamps; `input_time_ns` of the targets in the last target
    /// frame.
    pub stamp: Stamp,
    /// Completed full-update cycles. `[1]`
    pub cycles: u64,
    /// Frames sent by the host. `[1]`
    pub frames_tx: u64,
    /// Valid response frames received. `[1]`
    pub frames_rx: u64,
    /// Received frames dropped for a bad CRC. `[1]`
    pub crc_errors: u64,
    /// Reads whose response did not arrive in time. `[1]`
    pub timeouts: u64,
    /// Reads repeated after a timeout or a bad response. `[1]`
    pub retries: u64,
    /// Targets clamped to a joint's limits, or replaced because they were not finite. `[1]`
    pub clamps: u64,
    /// Frames that broke a timing rule of ARCHITECTURE.md section 7. `[1]`
    pub rule_violations: u64,
    /// Echo mismatches on the 1-wire bus (what was read back differs from what was sent). `[1]`
    pub collisions: u64,
    /// Cycles that could not start on time because the previous one overran. `[1]`
    pub missed_cycles: u64,
    /// `stamp.seq` of the joint targets used by the last cycle; 0 before any arrived. `[1]`
    pub targets_seq: u64,
    /// Teleop inputs whose targets were replaced by a newer input's before any target frame
    /// carried them. `[1]`
    pub inputs_superseded: u64,
    /// The teleop inputs that reached the wire in this cycle, by input time (the receive time
    /// of the line), each with its latency in `input_to_wire_us` at the same index; 0 in
    /// unused slots. `[ns]`
    pub input_time_ns: [u64; INPUTS_PER_STATS],
    /// Duration of the last full-update cycle. `[µs]`
    pub cycle_time_last_us: u32,
    /// Shortest cycle so far; [`NOT_AVAILABLE_US`] before the first. `[µs]`
    pub cycle_time_min_us: u32,
    /// Longest cycle so far; 0 before the first. `[µs]`
    pub cycle_time_max_us: u32,
    /// Mean cycle duration so far; 0 before the first. `[µs]`
    pub cycle_time_mean_us: f32,
    /// Input to wire: from a teleop input's receive time to the first byte of the first target
    /// frame that carries targets derived from it, once per input, reported in the cycle that
    /// sent that frame (index as `input_time_ns`); [`NOT_AVAILABLE_US`] in unused slots. `[µs]`
    pub input_to_wire_us: [u32; INPUTS_PER_STATS],
    /// The servos the bus has marked offline (failed reads in a row; probed at a low rate,
    /// re-initialised when they answer), bit `i` for servo index `i` (`leg * 5 + joint`). `[-]`
    pub offline_mask: u32,
    /// What the bus is doing with the servos, a [`BusState`] code. `[code]`
    pub state: u8,
    /// Number of servos offline (the bits of `offline_mask`). `[1]`
    pub servos_offline: u8,
    /// Always zero. `[-]`
    pub reserved: [u8; 2],
}

/// Inputs one [`BusStats`] sample reports (a bus cycle carries one or two at most at the
/// usual input rates; more are counted only).
pub const INPUTS_PER_STATS: usize = 4;

impl Default for BusStats {
    /// Before the first cycle.
    fn default() -> Self {
        Self {
            stamp: Stamp::default(),
            cycles: 0,
            frames_tx: 0,
            frames_rx: 0,
            crc_errors: 0,
            timeouts: 0,
            retries: 0,
            clamps: 0,
            rule_violations: 0,
            collisions: 0,
            missed_cycles: 0,
            targets_seq: 0,
            inputs_superseded: 0,
            input_time_ns: [0; INPUTS_PER_STATS],
            cycle_time_last_us: 0,
            cycle_time_min_us: NOT_AVAILABLE_US,
            cycle_time_max_us: 0,
            cycle_time_mean_us: 0.0,
            input_to_wire_us: [NOT_AVAILABLE_US; INPUTS_PER_STATS],
            state: BusState::Waiting.code(),
            offline_mask: 0,
            servos_offline: 0,
            reserved: [0; 2],
        }
    }
}

impl BusStats {
    /// What the bus is doing.
    ///
    /// # Errors
    /// [`UnknownCode`] when `state` is not a [`BusState`] code.
    pub fn state(&self) -> Result<BusState, UnknownCode> {
        BusState::try_from(self.state)
    }

    /// The inputs that reached the wire in this cycle: (input time ns, input-to-wire µs).
    pub fn inputs_on_wire(&self) -> impl Iterator<Item = (u64, u32)> + '_ {
        self.input_time_ns
            .iter()
            .zip(self.input_to_wire_us.iter())
            .filter(|(_, &us)| us != NOT_AVAILABLE_US)
            .map(|(&t, &us)| (t, us))
    }
}

/// Liveness and state of one process, every process -> supervisor (about every 100 ms).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("Heartbeat.v1")]
pub struct Heartbeat {
    /// Sequence number and clock stamps; `input_time_ns` of the newest input the process
    /// handled (0 if none), `publish_time_ns` is the heartbeat time.
    pub stamp: Stamp,
    /// Errors the process has counted since it started (bad input, failed sends, ...). `[1]`
    pub errors: u64,
    /// Operating-system process id. `[-]`
    pub pid: u32,
    /// Which process this is, a [`ProcessKind`] code. `[code]`
    pub kind: u8,
    /// Its life-cycle state, a [`ProcessState`] code. `[code]`
    pub state: u8,
    /// Always zero. `[-]`
    pub reserved: [u8; 2],
}

impl Heartbeat {
    /// A heartbeat of process `kind` with id `pid` in `state`, unstamped and with no errors.
    pub const fn new(kind: ProcessKind, pid: u32, state: ProcessState) -> Self {
        Self {
            stamp: Stamp {
                seq: 0,
                input_time_ns: 0,
                publish_time_ns: 0,
            },
            errors: 0,
            pid,
            kind: kind.code(),
            state: state.code(),
            reserved: [0; 2],
        }
    }

    /// Which process sent it.
    ///
    /// # Errors
    /// [`UnknownCode`] when `kind` is not a [`ProcessKind`] code.
    pub fn kind(&self) -> Result<ProcessKind, UnknownCode> {
        ProcessKind::try_from(self.kind)
    }

    /// The reported life-cycle state.
    ///
    /// # Errors
    /// [`UnknownCode`] when `state` is not a [`ProcessState`] code.
    pub fn state(&self) -> Result<ProcessState, UnknownCode> {
        ProcessState::try_from(self.state)
    }
}

/// The simulated robot's ground truth, servo-sim -> observers (the web view, recordings,
/// tests). **Simulation only**: no controller process (gait, ik, bus, teleop) reads it, since a
/// controller that needed it would not work on the robot (a test checks their sources). World
/// frame: z up, origin where the body started, gravity along −z.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("SimTruth.v1")]
pub struct SimTruth {
    /// Sequence number and clock stamps; `publish_time_ns` is the simulator's clock when the
    /// step was taken. `[ns]`
    pub stamp: Stamp,
    /// Simulated time since the simulation started. `[ns]`
    pub sim_time_ns: u64,
    /// Position of the body frame S0 in the world. `[m]`
    pub position: [f64; 3],
    /// Orientation of S0 in the world, a unit quaternion `[w, x, y, z]`. `[-]`
    pub orientation: [f64; 4],
    /// Velocity of the S0 origin in the world. `[m/s]`
    pub linear_velocity: [f64; 3],
    /// Angular velocity of the body in the world. `[rad/s]`
    pub angular_velocity: [f64; 3],
    /// Contact force of the ground on each foot, in the world, per leg 1..6. `[N]`
    pub foot_force: [[f64; 3]; LEGS],
    /// Each foot point (the bottom of its contact sphere) in the world. `[m]`
    pub foot_position: [[f64; 3]; LEGS],
    /// Horizontal speed of each foot's contact point while it touches (0 in the air). `[m/s]`
    pub foot_slip: [f64; LEGS],
    /// Torque each servo's motor applies to its joint, `[leg][joint]`, positive along the
    /// joint angle Θ. `[N·m]`
    pub joint_torque: [[f32; JOINTS_PER_LEG]; LEGS],
    /// Bit `i`: foot of leg `i + 1` touches the ground. `[bits]`
    pub foot_contact: u8,
    /// 1 when the body itself (its box) touches the ground, else 0. `[-]`
    pub body_contact: u8,
    /// 0 while the simulation is sound; otherwise a divergence code (the motion stopped
    /// there): 1 a non-finite number, 2 a speed beyond any the robot can reach, 3 a joint
    /// beyond its end stops. `[code]`
    pub divergence: u8,
    /// Always zero. `[-]`
    pub reserved: [u8; 5],
}

impl Default for SimTruth {
    fn default() -> Self {
        Self {
            stamp: Stamp::default(),
            sim_time_ns: 0,
            position: [0.0; 3],
            orientation: [1.0, 0.0, 0.0, 0.0],
            linear_velocity: [0.0; 3],
            angular_velocity: [0.0; 3],
            foot_force: [[0.0; 3]; LEGS],
            foot_position: [[0.0; 3]; LEGS],
            foot_slip: [0.0; LEGS],
            joint_torque: [[0.0; JOINTS_PER_LEG]; LEGS],
            foot_contact: 0,
            body_contact: 0,
            divergence: 0,
            reserved: [0; 5],
        }
    }
}

/// Where an [`Imu`] sample comes from.
pub mod imu_source {
    /// The simulated IMU of servo-sim.
    pub const SIMULATED: u8 = 0;
    /// An InvenSense MPU-6050 (or MPU-6500 family) on I2C.
    pub const MPU6050: u8 = 1;
}

/// One inertial measurement in the body frame S0 (x forward, y left, z up), from the simulated
/// IMU or a real IMU driver alike.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("Imu.v1")]
pub struct Imu {
    /// Sequence number and clock stamps; `publish_time_ns` on CLOCK_MONOTONIC. `[ns]`
    pub stamp: Stamp,
    /// When the measurement was taken, on the producer's clock (simulated time for the
    /// simulator, CLOCK_MONOTONIC for a driver). `[ns]`
    pub sample_time_ns: u64,
    /// Specific force (acceleration minus gravity): `[0, 0, +9.81]` at rest on level ground.
    /// `[m/s²]`
    pub accel: [f64; 3],
    /// Angular velocity. `[rad/s]`
    pub gyro: [f64; 3],
    /// Producer, one of [`imu_source`]. `[code]`
    pub source: u8,
    /// Always zero. `[-]`
    pub reserved: [u8; 7],
}

/// Bytes of text a [`LogLine`] carries; longer lines are cut at a character boundary.
pub const LOG_TEXT_BYTES: usize = 192;
/// Bytes of the `tracing` target (module path) a [`LogLine`] carries.
pub const LOG_TARGET_BYTES: usize = 32;

/// One log line of a process (a `tracing` event: message and fields), every process -> web,
/// which shows it on the Foxglove `/log` channel and records it in MCAP.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("LogLine.v1")]
pub struct LogLine {
    /// Sequence number and clock stamps; `publish_time_ns` is the time of the event.
    pub stamp: Stamp,
    /// Operating-system process id. `[-]`
    pub pid: u32,
    /// Which process logged, a [`ProcessKind`] code. `[code]`
    pub kind: u8,
    /// Severity, a [`LogLevel`] code. `[code]`
    pub level: u8,
    /// Bytes of `text` in use. `[B]`
    pub text_len: u8,
    /// Bytes of `target` in use. `[B]`
    pub target_len: u8,
    /// The event's target (module path), UTF-8, cut to [`LOG_TARGET_BYTES`]. `[-]`
    pub target: [u8; LOG_TARGET_BYTES],
    /// The message and its fields as `tracing` formats them, UTF-8. `[-]`
    pub text: [u8; LOG_TEXT_BYTES],
}

impl Default for LogLine {
    fn default() -> Self {
        LogLine {
            stamp: Stamp::default(),
            pid: 0,
            kind: 0,
            level: LogLevel::Info.code(),
            text_len: 0,
            target_len: 0,
            target: [0; LOG_TARGET_BYTES],
            text: [0; LOG_TEXT_BYTES],
        }
    }
}

impl LogLine {
    /// Which process logged.
    ///
    /// # Errors
    /// [`UnknownCode`] when `kind` is not a [`ProcessKind`] code.
    pub fn kind(&self) -> Result<ProcessKind, UnknownCode> {
        ProcessKind::try_from(self.kind)
    }

    /// The severity.
    ///
    /// # Errors
    /// [`UnknownCode`] when `level` is not a [`LogLevel`] code.
    pub fn level(&self) -> Result<LogLevel, UnknownCode> {
        LogLevel::try_from(self.level)
    }

    /// Sets the text, cut at a character boundary to fit.
    pub fn set_text(&mut self, text: &str) {
        self.text_len = copy_cut(&mut self.text, text);
    }

    /// Sets the target, cut at a character boundary to fit.
    pub fn set_target(&mut self, target: &str) {
        self.target_len = copy_cut(&mut self.target, target);
    }

    /// The text (empty when the bytes are not UTF-8, which `set_text` never writes).
    pub fn text(&self) -> &str {
        utf8_prefix(&self.text, self.text_len)
    }

    /// The target.
    pub fn target(&self) -> &str {
        utf8_prefix(&self.target, self.target_len)
    }
}

/// Copies the longest prefix of `s` that fits `buf` and ends at a character boundary; returns
/// its length.
fn copy_cut(buf: &mut [u8], s: &str) -> u8 {
    let max = buf.len().min(usize::from(u8::MAX));
    let mut n = s.len().min(max);
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    buf[..n].copy_from_slice(&s.as_bytes()[..n]);
    buf[n..].fill(0);
    n as u8
}

fn utf8_prefix(buf: &[u8], len: u8) -> &str {
    let n = usize::from(len).min(buf.len());
    core::str::from_utf8(&buf[..n]).unwrap_or("")
}

macro_rules! impl_message {
    ($($ty:ident => $topic:ident, $name:literal;)+) => {
        $(
            impl Message for $ty {
                const TOPIC: Topic = Topic::$topic;
                const TYPE_NAME: &'static str = $name;
                fn stamp(&self) -> &Stamp {
                    &self.stamp
                }
                fn stamp_mut(&mut self) -> &mut Stamp {
                    &mut self.stamp
                }
            }
        )+
    };
}

impl_message! {
    TeleopCommand => TeleopCommand, "TeleopCommand.v1";
    FootTargets => FootTargets, "FootTargets.v1";
    JointTargets => JointTargets, "JointTargets.v1";
    ServoFeedback => ServoFeedback, "ServoFeedback.v2";
    BusStats => BusStats, "BusStats.v3";
    Heartbeat => Heartbeat, "Heartbeat.v1";
    LogLine => Log, "LogLine.v1";
    GaitState => GaitState, "GaitState.v1";
    SimTruth => SimTruth, "SimTruth.v1";
    Imu => Imu, "Imu.v1";
}

// Layout: the sizes are part of the wire contract between processes. A change here must bump
// the `type_name` version of the type (and of every type that embeds it).
macro_rules! assert_layout {
    ($($ty:ty: size $size:literal, align $align:literal, last $last:ident;)+) => {
        $(
            const _: () = assert!(core::mem::size_of::<$ty>() == $size);
            const _: () = assert!(core::mem::align_of::<$ty>() == $align);
            // No tail padding: the last field ends where the type ends.
            const _: () = assert!(
                core::mem::offset_of!($ty, $last) + size_of_field(|m: &$ty| &m.$last) == $size
            );
        )+
    };
}

/// Size of the field a projection closure points at (type inference only; never called).
const fn size_of_field<T, F>(_projection: fn(&T) -> &F) -> usize {
    core::mem::size_of::<F>()
}

assert_layout! {
    Stamp: size 24, align 8, last publish_time_ns;
    Twist2: size 24, align 8, last yaw_rate;
    Pose2: size 24, align 8, last yaw;
    Motion: size 56, align 8, last roll;
    TeleopCommand: size 96, align 8, last reserved;
    FootTargets: size 368, align 8, last reserved;
    JointTargets: size 280, align 8, last reserved;
    ServoFeedback: size 568, align 8, last reserved;
    BusStats: size 192, align 8, last reserved;
    Heartbeat: size 40, align 8, last reserved;
    LogLine: size 256, align 8, last text;
    GaitLegState: size 160, align 8, last reserved;
    GaitState: size 1328, align 8, last reserved;
    SimTruth: size 600, align 8, last reserved;
    Imu: size 88, align 8, last reserved;
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::offset_of;

    #[test]
    fn every_message_starts_with_its_stamp() {
        assert_eq!(offset_of!(TeleopCommand, stamp), 0);
        assert_eq!(offset_of!(FootTargets, stamp), 0);
        assert_eq!(offset_of!(JointTargets, stamp), 0);
        assert_eq!(offset_of!(ServoFeedback, stamp), 0);
        assert_eq!(offset_of!(BusStats, stamp), 0);
        assert_eq!(offset_of!(Heartbeat, stamp), 0);
    }

    #[test]
    fn fields_are_packed_without_implicit_padding() {
        // Each field starts where the previous one ends.
        assert_eq!(offset_of!(TeleopCommand, client_seq), 24);
        assert_eq!(offset_of!(TeleopCommand, motion), 32);
        assert_eq!(offset_of!(Motion, roll), 48);
        assert_eq!(offset_of!(TeleopCommand, gait), 88);
        assert_eq!(offset_of!(FootTargets, directions), 24 + 144);
        assert_eq!(offset_of!(FootTargets, velocity), 24 + 288);
        assert_eq!(offset_of!(FootTargets, odometry), 24 + 312);
        assert_eq!(offset_of!(FootTargets, stance_mask), 360);
        assert_eq!(offset_of!(JointTargets, ik_status), 264);
        assert_eq!(offset_of!(JointTargets, clamp_flags), 270);
        assert_eq!(offset_of!(ServoFeedback, position_age_us), 144);
        assert_eq!(offset_of!(ServoFeedback, position), 384);
        assert_eq!(offset_of!(ServoFeedback, error), 444);
        assert_eq!(offset_of!(ServoFeedback, target), 504);
        assert_eq!(offset_of!(BusStats, input_time_ns), 120);
        assert_eq!(offset_of!(BusStats, cycle_time_last_us), 152);
        assert_eq!(offset_of!(BusStats, input_to_wire_us), 168);
        assert_eq!(offset_of!(BusStats, offline_mask), 184);
        assert_eq!(offset_of!(BusStats, state), 188);
        assert_eq!(offset_of!(BusStats, servos_offline), 189);
        assert_eq!(offset_of!(Heartbeat, pid), 32);
        assert_eq!(offset_of!(Heartbeat, kind), 36);
    }

    #[test]
    fn sequencer_counts_from_one_and_carries_the_times() {
        let mut s = Sequencer::new();
        assert_eq!(s.last(), 0);
        let a = s.next(100, 200);
        let b = s.next(100, 300);
        assert_eq!(
            a,
            Stamp {
                seq: 1,
                input_time_ns: 100,
                publish_time_ns: 200
            }
        );
        assert_eq!((b.seq, b.publish_time_ns), (2, 300));
        assert_eq!(s.last(), 2);
    }

    #[test]
    fn sequencer_never_hands_out_zero() {
        let mut s = Sequencer { last: u64::MAX };
        assert_eq!(s.next(0, 0).seq, 1);
    }

    #[test]
    fn input_age_needs_an_input_and_a_later_clock() {
        let stamp = Stamp {
            seq: 1,
            input_time_ns: 1_000,
            publish_time_ns: 2_000,
        };
        assert_eq!(stamp.input_age_ns(1_500), Some(500));
        assert_eq!(stamp.input_age_ns(999), None);
        assert_eq!(Stamp::default().input_age_ns(5_000), None);
    }

    #[test]
    fn log_lines_cut_their_text_at_a_character_boundary() {
        let mut l = LogLine::default();
        l.set_text("bus: servo 7 timeout");
        l.set_target("hexapod_bus::shell");
        assert_eq!(
            (l.text(), l.target()),
            ("bus: servo 7 timeout", "hexapod_bus::shell")
        );
        // 191 ASCII bytes then a 2-byte character: it does not fit and is left out whole.
        let long = std::format!("{}é", "x".repeat(LOG_TEXT_BYTES - 1));
        l.set_text(&long);
        assert_eq!(l.text().len(), LOG_TEXT_BYTES - 1);
        assert!(l.text().bytes().all(|b| b == b'x'));
        l.set_text("short");
        assert_eq!(l.text(), "short");
        assert!(l.text[5..].iter().all(|&b| b == 0));
        assert_eq!(l.level(), Ok(LogLevel::Info));
    }

    #[test]
    fn finiteness_checks_see_every_number() {
        let mut cmd = TeleopCommand::default();
        assert!(cmd.is_finite());
        cmd.motion.roll = f64::NAN;
        assert!(!cmd.is_finite());
        assert_eq!(cmd.motion.first_non_finite(), Some("roll"));

        let mut feet = FootTargets::default();
        assert!(feet.is_finite());
        feet.directions[5][2] = f64::INFINITY;
        assert!(!feet.is_finite());
        feet.directions[5][2] = 1.0;
        feet.odometry.yaw = f64::NAN;
        assert!(!feet.is_finite());

        let mut joints = JointTargets::default();
        assert!(joints.is_finite());
        joints.angles[3][4] = f64::NEG_INFINITY;
        assert!(!joints.is_finite());
    }

    #[test]
    fn coded_fields_decode_and_report_bad_codes() {
        let joints = JointTargets {
            ik_status: [0, 1, 2, 0, 9, 0],
            ..JointTargets::default()
        };
        let s = joints.statuses();
        assert_eq!(s[1], Ok(IkStatus::Clamped));
        assert_eq!(s[2], Ok(IkStatus::Rejected));
        assert_eq!(
            s[4],
            Err(UnknownCode {
                kind: "IkStatus",
                code: 9
            })
        );

        let mut feet = FootTargets {
            stance_mask: 0b10_0101,
            ..FootTargets::default()
        };
        assert!(feet.in_stance(0) && !feet.in_stance(1) && feet.in_stance(2) && feet.in_stance(5));
        assert!(!feet.in_stance(6), "out of range is not stance");
        feet.gait = Gait::Wave.code();
        assert_eq!(feet.gait(), Ok(Gait::Wave));

        let fb = ServoFeedback::default();
        assert!(fb.links().iter().all(|l| *l == Ok(LinkState::Unknown)));
        assert!(fb.errors().iter().all(|e| *e == Ok(ServoErrorCode::None)));
        assert!(fb.position_age_us.iter().all(|&a| a == NOT_AVAILABLE_US));

        let hb = Heartbeat::new(ProcessKind::Ik, 42, ProcessState::Ready);
        assert_eq!(hb.kind(), Ok(ProcessKind::Ik));
        assert_eq!(hb.state(), Ok(ProcessState::Ready));
        assert_eq!(BusStats::default().state(), Ok(BusState::Waiting));
    }

    #[test]
    fn clamp_bits_are_distinct() {
        let mut seen = 0u8;
        for bit in clamp::JOINT
            .iter()
            .chain(&[clamp::REACH, clamp::DEGENERATE])
        {
            assert_eq!(bit.count_ones(), 1);
            assert_eq!(seen & bit, 0);
            seen |= bit;
        }
        assert_eq!(seen, clamp::ALL);
    }
}
