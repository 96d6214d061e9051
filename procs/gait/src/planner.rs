//! The gait planner: per-leg phase, the stance and swing laws, turning, starting, stopping
//! and switching gaits. See the crate documentation for the model.

use core::fmt;

use nalgebra::Vector3;

use crate::command::MotionCommand;
use crate::motion::{BodyTwist, Pose2};
use crate::params::{GaitParams, ParamError};
use crate::pose::{BodyPose, Tracker};
use crate::quintic::{min_jerk, Quintic};
use crate::table::{swing_starts, LegPlace};
use crate::Gait;
use crate::LEGS;

mod handover;
pub use handover::{HandoverError, GROUND_TOLERANCE};

/// A foot within this distance (m) of its default point counts as settled there.
pub const SETTLE_TOLERANCE: f64 = 0.5e-3;

/// Longest time step the planner integrates in one call, s. A longer `dt` (a late cycle) is
/// integrated as this long and counted in [`GaitCounters::dt_clamped`].
pub const MAX_DT: f64 = 0.05;

/// Radius, as a multiple of `max_stride`, of the disc about its default point that a stance
/// foot is kept in: 10 % more than the half stroke of steady walking at the stride limit, so
/// the guard never binds in steady walking and holds transients close to it.
pub const EXCURSION: f64 = 0.55;

/// Tolerance on phase comparisons (fraction of a cycle), so that a phase accumulated from
/// steps that divide the cycle exactly lands on the gait's events despite rounding.
/// Fraction of the lift time T_e at the start of a swing in which the rising foot still goes
/// with the ground (the stance law) before the quintic of thesis 6.29–6.37 takes it to its
/// landing point. By 0.3 T_e the minimum-jerk lift has raised it 16 % of z_d (4.9 mm of the
/// built-in 3 cm). Until then the unloading leg and the body's sag keep the foot on the
/// ground, and the thesis's quintic, already pulling it forward, dragged it: with the body of
/// issue 21 the feet slid 1–1.5 mm forward in their last 40 ms of contact (tripod at top speed:
/// slip per stance 1.80 mm mean, 3.37 mm max; 1.05 / 2.22 mm with the hold).
const LIFT_HOLD: f64 = 0.3;

const PHASE_EPS: f64 = 1e-9;

/// A gait switch asked for while walking that finds no re-timing of the legs within this many
/// cycles of the old gait stops the robot to switch instead.
pub const SWITCH_PATIENCE: f64 = 2.0;

/// Candidate clock phases of the new gait tried by a switch while walking.
const SWITCH_CANDIDATES: usize = 180;

/// Swing intervals a switch plan's support check holds (a plan with more is refused).
const SUPPORT_INTERVALS: usize = 128;

/// Most lift-offs a leg takes in the old gait's timing during a switch.
const MAX_OLD_LIFTS: u32 = 4;

/// Timing slack between the old and the new gait's events, s. Both clocks take an event at
/// the end of the step that contains it (a foot lifting is still down in that step), so
/// events in order in time stay in order in steps; the slack only covers rounding.
const CLOCK_SLACK: f64 = 1e-6;

/// Speeds, as fractions of the commanded twist within both gaits' limits, at which a switch
/// while walking is planned, fastest first: a transition may walk at 80 % (the floor)
/// when the full speed leaves no re-timing.
const SWITCH_SPEEDS: [f64; 3] = [1.0, 0.9, 0.81];

/// Share of a_m kept in reserve for what the ramp does not model exactly (the change of the
/// centripetal term while the yaw rate ramps).
const ACCEL_MARGIN: f64 = 0.02;

/// Why [`GaitPlanner::new`] refused its input.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum GaitError {
    /// A parameter is unusable.
    Param(ParamError),
    /// A default foot point is unusable.
    Foot {
        /// Leg index 0..6 (leg number minus one).
        leg: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// The default feet are not three on each side of the body.
    Layout,
    /// A tripod set's feet ({1,3,5} or {2,4,6}) do not surround the body centre, so the body
    /// would tip over in tripod.
    TripodUnstable,
    /// Walking at top speed and yaw rate together needs a centripetal foot acceleration of
    /// more than half of a_m, leaving too little for speed changes.
    TurnTooFast,
}

impl fmt::Display for GaitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GaitError::Param(e) => e.fmt(f),
            GaitError::Foot { leg, reason } => {
                write!(f, "default foot of leg {}: {reason}", leg + 1)
            }
            GaitError::Layout => {
                f.write_str("default feet must be three left (y > 0) and three right (y < 0)")
            }
            GaitError::TripodUnstable => {
                f.write_str("a tripod set's default feet do not surround the body centre")
            }
            GaitError::TurnTooFast => f.write_str(
                "max_yaw_rate·(max_speed + max_yaw_rate·r) exceeds a_m/2 at the default feet",
            ),
        }
    }
}

impl std::error::Error for GaitError {}

impl From<ParamError> for GaitError {
    fn from(e: ParamError) -> Self {
        GaitError::Param(e)
    }
}

/// What happened in one step besides the motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepFlags {
    /// The command had a non-finite field or a non-positive height; the planner stopped
    /// walking (target velocity zero) and kept the last valid pose.
    pub command_rejected: bool,
    /// Speed, yaw rate, stroke or a pose value exceeded its limit and was reduced to it.
    pub command_saturated: bool,
    /// `dt` was not a positive finite number; nothing moved and the previous output is
    /// returned.
    pub dt_rejected: bool,
    /// `dt` exceeded [`MAX_DT`] and was integrated as [`MAX_DT`].
    pub dt_clamped: bool,
    /// Another gait was asked for while walking and is not yet taken: the body is slowing
    /// to the top speed of both gaits, or no re-timing of the legs fits yet (see the crate
    /// documentation, "Switching gait while walking"). The output's `gait` is still the old
    /// one.
    pub gait_switch_pending: bool,
    /// A gait switch while walking is under way: the output's `gait` is the new one, and some
    /// legs have not yet lifted in its timing (a swing of the old gait may still be in the
    /// air). The speed stays within the top speed of both gaits until it is done.
    pub gait_transition: bool,
    /// The body was slowed below the command so that a stance foot stays within
    /// [`EXCURSION`]·`max_stride` of its default point until it can step (after starting,
    /// or when the command turned against the feet's stroke).
    pub excursion_limited: bool,
}

/// Counts of unusual events since the planner was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GaitCounters {
    /// Calls of [`GaitPlanner::step`] with a usable `dt`.
    pub steps: u64,
    /// Commands rejected (see [`StepFlags::command_rejected`]).
    pub commands_rejected: u64,
    /// Steps whose command was saturated.
    pub commands_saturated: u64,
    /// Calls whose `dt` was rejected.
    pub dt_rejected: u64,
    /// Calls whose `dt` was clamped.
    pub dt_clamped: u64,
    /// Gait switches carried out (standing or walking).
    pub gait_switches: u64,
    /// Of those, switches taken while walking (legs re-timed without stopping).
    pub gait_switches_walking: u64,
    /// Gait switches asked for while walking that found no re-timing within two cycles of the
    /// old gait and stopped to switch instead.
    pub gait_switch_stops: u64,
    /// Steps slowed by the reach guard.
    pub excursion_limited: u64,
}

/// Result of one planner step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitOutput {
    /// Foot targets in the body frame S0 (x forward, y left, z up), m; index 0 is leg 1.
    pub feet: [Vector3<f64>; LEGS],
    /// Direction in S0 that points straight down in the world (`T·[0 0 −1]ᵀ`), for the foot
    /// link direction of the IK.
    pub down: Vector3<f64>,
    /// Foot on the ground. At a lift-off the foot is still reported down: it leaves the
    /// ground during the next step.
    pub stance: [bool; LEGS],
    /// Per-leg phase as a fraction of the cycle, in [0, 1): stance while below the duty
    /// factor, swing above.
    pub phase: [f64; LEGS],
    /// Body velocity applied to the stance feet this step (at the step's end).
    pub body_velocity: BodyTwist,
    /// Odometry: the ground-aligned body frame in the world, from the applied velocity.
    pub odometry: Pose2,
    /// Body pose applied (after limits and rate limits).
    pub pose: BodyPose,
    /// Gait in use.
    pub gait: Gait,
    /// The gait clock runs (false: standing with all feet down).
    pub walking: bool,
    /// Events of this step.
    pub flags: StepFlags,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Leg {
    /// Default foot point (x, y) in the ground frame N: the thesis's L.
    neutral: [f64; 2],
    /// Foot position, velocity and acceleration in N (horizontal).
    p: [f64; 2],
    v: [f64; 2],
    a: [f64; 2],
    /// Foot above the ground, m.
    z: f64,
    swing: bool,
    /// Lift-off is at the end of this step: the foot is still down and swings from the next.
    lifting: bool,
    /// The leg passes a swing slot with its foot down (standing still, already settled).
    skipping: bool,
    /// Whole duration of the current swing, s.
    swing_duration: f64,
    /// Time left in the current swing at the start of the next step, s.
    swing_left: f64,
    /// Time on the ground since the last touchdown, s.
    down_for: f64,
    /// Swing slots of the present gait still to pass with the foot down before the leg lifts
    /// in its timing (a gait switch's re-timing).
    skip_slots: u32,
    /// Lift-offs still to take in the old gait's timing during a gait switch.
    old_lifts: u32,
    /// Time until the next of those lift-offs, s.
    old_next: f64,
    /// Duration of the stance after the last old-gait swing, s (up to the first lift-off in
    /// the new gait's timing).
    old_final_stance: f64,
    /// The leg has lifted in the present gait's timing since the last gait switch.
    retimed: bool,
    /// Duration of the stance the current swing lands into, s: the landing point is centred
    /// on the stroke of that stance.
    stance_plan: f64,
    /// Lift and placement time of the current swing, s.
    lift_time: f64,
    /// Height of the current swing above the ground, m: `lift_height`, or where the foot was
    /// when a restarted planner found it in the air ([`GaitPlanner::resume_from_feet`]).
    peak: f64,
    /// Landing point of the current swing in N.
    target: [f64; 2],
    /// Phase offset: leg phase = global phase + offset (mod 1).
    offset: f64,
}

impl Leg {
    fn settled(&self) -> bool {
        !self.swing
            && (self.p[0] - self.neutral[0]).hypot(self.p[1] - self.neutral[1]) < SETTLE_TOLERANCE
    }
}

/// The gait planner. Deterministic and sans-IO: time comes in as `dt`, nothing allocates.
#[derive(Debug, Clone)]
pub struct GaitPlanner {
    params: GaitParams,
    places: [LegPlace; LEGS],
    legs: [Leg; LEGS],
    gait: Gait,
    /// Global phase, fraction of the cycle in [0, 1).
    phase: f64,
    walking: bool,
    twist: BodyTwist,
    odometry: Pose2,
    height: Tracker,
    yaw: Tracker,
    pitch: Tracker,
    roll: Tracker,
    last_valid: Option<MotionCommand>,
    /// Largest distance of a default foot from the body centre, m.
    r_max: f64,
    /// A gait asked for while walking and not yet taken.
    pending: Option<PendingSwitch>,
    /// While a switch while walking is under way: the stance time of the gait switched from,
    /// s, which keeps the speed within the top speed of both gaits (0 otherwise).
    transition_stance: f64,
    /// While a switch while walking is under way: the cycle time of the gait switched from, s.
    transition_cycle: f64,
    /// While a switch while walking is under way: the share of the commanded twist it was
    /// planned for (1 otherwise).
    transition_speed: f64,
    counters: GaitCounters,
    last: GaitOutput,
}

fn frac_phase(x: f64) -> f64 {
    let f = x - x.floor();
    if f >= 1.0 - PHASE_EPS {
        0.0
    } else {
        f
    }
}

impl GaitPlanner {
    /// A planner standing on `default_feet` (the thesis's matrix L: the six default foot
    /// points in S0, m; index 0 is leg 1, legs numbered around the body so that {1,3,5} and
    /// {2,4,6} are the tripod sets). The x and y of each point are the foot's default ground
    /// point; the mean z gives the initial body height (the commanded height rules after
    /// that). Starts in the tripod gait.
    ///
    /// # Errors
    /// Invalid parameters, non-finite or coincident feet, a layout that is not three feet on
    /// each side, tripod sets that do not surround the centre, or a turn rate too high for a_m.
    pub fn new(params: GaitParams, default_feet: [Vector3<f64>; LEGS]) -> Result<Self, GaitError> {
        params.validate()?;
        for (leg, f) in default_feet.iter().enumerate() {
            if !(f.x.is_finite() && f.y.is_finite() && f.z.is_finite()) {
                return Err(GaitError::Foot {
                    leg,
                    reason: "not finite",
                });
            }
            if f.y.abs() < 1e-3 {
                return Err(GaitError::Foot {
                    leg,
                    reason: "on the body's centre line (|y| < 1 mm)",
                });
            }
            for g in default_feet.iter().take(leg) {
                if (f.xy() - g.xy()).norm() < 0.02 {
                    return Err(GaitError::Foot {
                        leg,
                        reason: "closer than 20 mm to another foot",
                    });
                }
            }
        }
        let places = leg_places(&default_feet)?;
        for set in [[0, 2, 4], [1, 3, 5]] {
            let [a, b, c] = set.map(|i| [default_feet[i].x, default_feet[i].y]);
            if !surrounds_origin(a, b, c) {
                return Err(GaitError::TripodUnstable);
            }
        }
        let r_max = default_feet
            .iter()
            .map(|f| f.xy().norm())
            .fold(0.0, f64::max);
        let w = params.max_yaw_rate;
        if w * (params.max_speed + w * (r_max + params.max_stride)) > 0.5 * params.accel_max {
            return Err(GaitError::TurnTooFast);
        }
        let height0 = -default_feet.iter().map(|f| f.z).sum::<f64>() / LEGS as f64;
        let height0 = height0.clamp(params.min_height, params.max_height);
        let legs = core::array::from_fn(|i| {
            let n = [default_feet[i].x, default_feet[i].y];
            Leg {
                neutral: n,
                p: n,
                v: [0.0; 2],
                a: [0.0; 2],
                z: 0.0,
                swing: false,
                lifting: false,
                skipping: false,
                swing_duration: 0.0,
                swing_left: 0.0,
                down_for: 0.0,
                skip_slots: 0,
                old_lifts: 0,
                old_next: 0.0,
                old_final_stance: 0.0,
                retimed: true,
                stance_plan: 0.0,
                lift_time: params.lift_time,
                peak: params.lift_height,
                target: n,
                offset: 0.0,
            }
        });
        let mut planner = GaitPlanner {
            params,
            places,
            legs,
            gait: Gait::Tripod,
            phase: 0.0,
            walking: false,
            twist: BodyTwist::ZERO,
            odometry: Pose2::default(),
            height: Tracker::at(height0),
            yaw: Tracker::at(0.0),
            pitch: Tracker::at(0.0),
            roll: Tracker::at(0.0),
            last_valid: None,
            r_max,
            pending: None,
            transition_stance: 0.0,
            transition_cycle: 0.0,
            transition_speed: 1.0,
            counters: GaitCounters::default(),
            last: GaitOutput {
                feet: default_feet,
                down: -Vector3::z(),
                stance: [true; LEGS],
                phase: [0.0; LEGS],
                body_velocity: BodyTwist::ZERO,
                odometry: Pose2::default(),
                pose: BodyPose::default(),
                gait: Gait::Tripod,
                walking: false,
                flags: StepFlags::default(),
            },
        };
        planner.set_gait(Gait::Tripod);
        planner.last = planner.output(StepFlags::default());
        Ok(planner)
    }

    /// The parameters in use.
    pub fn params(&self) -> &GaitParams {
        &self.params
    }

    /// Gait in use.
    pub fn gait(&self) -> Gait {
        self.gait
    }

    /// Whether the gait clock runs.
    pub fn is_walking(&self) -> bool {
        self.walking
    }

    /// Counters of unusual events.
    pub fn counters(&self) -> &GaitCounters {
        &self.counters
    }

    /// The output of the last step (or the initial stance before the first step).
    pub fn last_output(&self) -> &GaitOutput {
        &self.last
    }

    /// Default foot point (x, y) of leg `i` in the ground frame, m.
    pub fn neutral(&self, leg: usize) -> Option<[f64; 2]> {
        self.legs.get(leg).map(|l| l.neutral)
    }

    /// Cycle time T_c of `gait`, s: `(T/2)/(1 − β)`.
    pub fn cycle_time(&self, gait: Gait) -> f64 {
        self.params.swing_time() / (1.0 - gait.duty_factor())
    }

    /// Stance time of each foot in `gait`, s: `β·T_c`.
    pub fn stance_time(&self, gait: Gait) -> f64 {
        gait.duty_factor() * self.cycle_time(gait)
    }

    /// Highest forward speed that `gait` allows when not turning, m/s: the lower of
    /// `max_speed` and `max_stride / stance time`.
    pub fn max_speed(&self, gait: Gait) -> f64 {
        self.params
            .max_speed
            .min(self.params.max_stride / self.stance_time(gait))
    }

    /// Highest yaw rate that `gait` allows when turning in place, rad/s: the lower of
    /// `max_yaw_rate` and the rate at which the farthest default foot strokes `max_stride`.
    pub fn max_yaw_rate(&self, gait: Gait) -> f64 {
        let r = self
            .legs
            .iter()
            .map(|l| l.neutral[0].hypot(l.neutral[1]))
            .fold(0.0, f64::max);
        self.params
            .max_yaw_rate
            .min(self.params.max_stride / (self.stance_time(gait) * r))
    }

    /// Advances the planner by `dt` seconds under `cmd` and returns the new foot targets.
    ///
    /// Never panics and never produces NaN: a bad command or `dt` is flagged and counted (see
    /// [`StepFlags`]).
    pub fn step(&mut self, cmd: &MotionCommand, dt: f64) -> GaitOutput {
        let mut flags = StepFlags::default();
        if !(dt.is_finite() && dt > 0.0) {
            self.counters.dt_rejected += 1;
            let mut out = self.last;
            out.flags = StepFlags {
                dt_rejected: true,
                ..StepFlags::default()
            };
            return out;
        }
        let dt = if dt > MAX_DT {
            self.counters.dt_clamped += 1;
            flags.dt_clamped = true;
            MAX_DT
        } else {
            dt
        };
        self.counters.steps += 1;

        // The command: a rejected one stops walking and keeps the last valid pose.
        let cmd = match cmd.validate() {
            Ok(()) => {
                self.last_valid = Some(*cmd);
                *cmd
            }
            Err(_) => {
                self.counters.commands_rejected += 1;
                flags.command_rejected = true;
                let mut hold = self.last_valid.unwrap_or(MotionCommand {
                    gait: self.gait,
                    ..MotionCommand::stand(self.height.value)
                });
                hold.vx = 0.0;
                hold.vy = 0.0;
                hold.yaw_rate = 0.0;
                hold
            }
        };

        // Gait switching: at once while standing; while walking, by re-timing the legs without
        // stopping once the body is within both gaits' top speed (see crate docs). A switch
        // asked for during another one waits for it to finish.
        if cmd.gait != self.gait {
            if self.walking {
                let waited = match self.pending {
                    Some(p) if p.gait == cmd.gait => p.waited + dt,
                    _ => 0.0,
                };
                let stopping = waited > SWITCH_PATIENCE * self.cycle_time(self.gait);
                if stopping && !self.pending.is_some_and(|p| p.stopping) {
                    self.counters.gait_switch_stops += 1;
                }
                self.pending = Some(PendingSwitch {
                    gait: cmd.gait,
                    waited,
                    stopping,
                });
                flags.gait_switch_pending = true;
            } else {
                self.set_gait(cmd.gait);
                self.counters.gait_switches += 1;
            }
        } else {
            self.pending = None;
        }
        let pending = self.pending.filter(|_| flags.gait_switch_pending);
        let (mut planned, mut saturated) = match pending {
            Some(p) if p.stopping => (BodyTwist::ZERO, false),
            _ => self.limit_twist(&cmd, pending.map(|p| p.gait)),
        };
        if self.transition_stance > 0.0 {
            planned = planned.scaled(self.transition_speed);
        }
        saturated |= self.track_pose(&cmd, dt);
        if saturated {
            self.counters.commands_saturated += 1;
            flags.command_saturated = true;
        }
        if !self.walking && !planned.is_zero() {
            self.start_walking(&planned);
        }
        // A switch while walking: once the body is within both gaits' top speed, re-time the
        // legs into the new gait if a re-timing fits (else try again next step).
        if let Some(p) = pending.filter(|p| !p.stopping && self.walking) {
            if self.transition_stance == 0.0 && self.within_stride(&self.twist, p.gait) {
                // The fastest speed with a re-timing done within about a cycle, else the
                // fastest with any.
                let mut late = None;
                let mut chosen = None;
                for k in SWITCH_SPEEDS {
                    match self.plan_switch(p.gait, &planned.scaled(k)) {
                        Some((plan, true)) => {
                            chosen = Some((plan, k));
                            break;
                        }
                        Some((plan, false)) if late.is_none() => late = Some((plan, k)),
                        _ => {}
                    }
                }
                if let Some((plan, k)) = chosen.or(late) {
                    self.apply_switch(p.gait, &plan);
                    self.transition_speed = k;
                    planned = planned.scaled(k);
                    flags.gait_switch_pending = false;
                }
            }
        }
        // Reach guard: slow the body while a stance foot could otherwise leave its reach
        // before it can step.
        let cap = if self.walking {
            self.excursion_cap(&planned)
        } else {
            1.0
        };
        let target = if cap < 1.0 {
            flags.excursion_limited = true;
            self.counters.excursion_limited += 1;
            planned.scaled(cap)
        } else {
            planned
        };

        // Stance law: one body twist for all stance feet, ramped with foot accelerations ≤ a_m.
        let old = self.twist;
        let ramp = self.ramp(&old, &target, dt);
        let new = ramp.apply(&old, &target);
        self.twist = new;
        let mid = old.lerp(&new, 0.5);
        let disp = mid.displacement(dt);
        self.odometry = self.odometry.compose(&disp);
        let acc = BodyTwist::new(
            (new.vx - old.vx) / dt,
            (new.vy - old.vy) / dt,
            (new.yaw_rate - old.yaw_rate) / dt,
        );

        let beta = self.gait.duty_factor();
        let cycle = self.cycle_time(self.gait);
        let (phase_old, phase_new) = if self.walking {
            (self.phase, frac_phase(self.phase + dt / cycle))
        } else {
            (self.phase, self.phase)
        };
        // Landing points: the default point moved by half a stance of the target motion, so
        // that the stance stroke is centred on the default point (thesis 6.21 x_r = v·t/2).
        let stance_time = self.stance_time(self.gait);
        let half_stance = planned.displacement(0.5 * stance_time);
        let old_cycle = self.transition_cycle;
        let old_stance = self.transition_stance;
        let target_rate = 2.0 * self.params.max_stride / self.params.swing_time();
        let may_skip = planned.is_zero() && new.is_zero();
        let mut lift_event: Option<f64> = None;

        for i in 0..LEGS {
            let leg = &mut self.legs[i];
            let po = frac_phase(phase_old + leg.offset);
            let pn = frac_phase(phase_new + leg.offset);
            let was_swing_slot = po >= beta - PHASE_EPS;
            let is_swing_slot = pn >= beta - PHASE_EPS;
            let slot_starts = !was_swing_slot && is_swing_slot;
            // The old gait's lift-offs of a switch while walking: a timer in its cycle.
            let old_lift_due = leg.old_lifts > 0 && {
                leg.old_next -= dt;
                leg.old_next <= PHASE_EPS * old_cycle
            };
            if leg.swing {
                leg.lifting = false;
                if slot_starts {
                    // A slot passed in the air (the old gait's swing of a switch).
                    leg.skip_slots = leg.skip_slots.saturating_sub(1);
                }
                if old_lift_due {
                    // Not planned (a re-timing never lifts a foot in the air); drop it.
                    leg.old_lifts -= 1;
                    leg.old_next += old_cycle;
                }
                let t_left = leg.swing_left;
                let desired = if leg.stance_plan == stance_time {
                    half_stance.ground_point_before(leg.neutral)
                } else {
                    planned
                        .displacement(0.5 * leg.stance_plan)
                        .ground_point_before(leg.neutral)
                };
                if t_left - dt > leg.lift_time {
                    // The landing point follows the command, at a bounded speed; it is frozen
                    // once the placement has begun.
                    let (ex, ey) = (desired[0] - leg.target[0], desired[1] - leg.target[1]);
                    let e = ex.hypot(ey);
                    let k = if e > target_rate * dt {
                        target_rate * dt / e
                    } else {
                        1.0
                    };
                    leg.target[0] += k * ex;
                    leg.target[1] += k * ey;
                }
                let land_twist = ramp.predict(&new, &target, (t_left - dt).max(0.0));
                let vf = land_twist.ground_point_velocity(leg.target);
                if t_left <= dt + PHASE_EPS * cycle {
                    // Touchdown: the foot joins the stance set.
                    leg.p = leg.target;
                    leg.v = vf;
                    leg.a = [0.0; 2];
                    leg.z = 0.0;
                    leg.swing = false;
                    leg.down_for = 0.0;
                } else if leg.swing_duration - (t_left - dt) < LIFT_HOLD * leg.lift_time {
                    // The start of the lift: the foot rises but still goes with the ground
                    // (the stance law), so that a foot that has not yet cleared it is not
                    // dragged forward.
                    leg.swing_left = t_left - dt;
                    leg.p = disp.ground_point_after(leg.p);
                    leg.v = new.ground_point_velocity(leg.p);
                    leg.a = [
                        -acc.vx + acc.yaw_rate * leg.p[1] + new.yaw_rate * leg.v[1],
                        -acc.vy - acc.yaw_rate * leg.p[0] - new.yaw_rate * leg.v[0],
                    ];
                    let elapsed = leg.swing_duration - leg.swing_left;
                    leg.z = leg.peak * min_jerk(elapsed / leg.lift_time);
                } else {
                    leg.swing_left = t_left - dt;
                    // Thesis 6.29–6.37: a quintic from the present state to the landing point
                    // and speed, recomputed at every step; same for x and y.
                    for (ax, &v_land) in vf.iter().enumerate() {
                        let q = Quintic::boundary(
                            leg.p[ax],
                            leg.v[ax],
                            leg.a[ax],
                            leg.target[ax],
                            v_land,
                            0.0,
                            t_left,
                        );
                        let (x, v, a) = q.eval(dt);
                        leg.p[ax] = x;
                        leg.v[ax] = v;
                        leg.a[ax] = a;
                    }
                    // Thesis 6.40–6.45: minimum-jerk lift and placement, z_d in between.
                    let remaining = t_left - dt;
                    let elapsed = leg.swing_duration - remaining;
                    let s = elapsed.min(remaining) / leg.lift_time;
                    leg.z = leg.peak * min_jerk(s);
                }
            } else {
                // Stance (thesis 6.24–6.27, generalised to a planar rigid motion): the ground
                // point under the foot, seen from the moving body.
                leg.p = disp.ground_point_after(leg.p);
                leg.v = new.ground_point_velocity(leg.p);
                // a = −(a_b + α × p) − ω × u
                leg.a = [
                    -acc.vx + acc.yaw_rate * leg.p[1] + new.yaw_rate * leg.v[1],
                    -acc.vy - acc.yaw_rate * leg.p[0] - new.yaw_rate * leg.v[0],
                ];
                leg.z = 0.0;
                leg.down_for += dt;
                if old_lift_due {
                    // A lift-off in the old gait's timing (a switch while walking).
                    leg.old_lifts -= 1;
                    let swing = self.params.swing_time();
                    let plan = if leg.old_lifts == 0 {
                        leg.old_final_stance
                    } else {
                        old_stance
                    };
                    let landing = planned
                        .displacement(0.5 * plan)
                        .ground_point_before(leg.neutral);
                    Self::lift(
                        leg,
                        swing,
                        swing + leg.old_next,
                        &self.params,
                        landing,
                        plan,
                    );
                    leg.old_next += old_cycle;
                    leg.lifting = true;
                    if slot_starts {
                        leg.skip_slots = leg.skip_slots.saturating_sub(1);
                    }
                } else if slot_starts {
                    lift_event = Some(frac_phase(beta - leg.offset));
                    if leg.skip_slots > 0 || leg.old_lifts > 0 {
                        // Re-timing of a switch: this slot passes with the foot down.
                        leg.skip_slots = leg.skip_slots.saturating_sub(1);
                        leg.skipping = true;
                    } else if may_skip && leg.settled() {
                        leg.skipping = true;
                    } else {
                        let duration = (1.0 - beta) * cycle;
                        let left = (1.0 - pn) * cycle;
                        let landing = half_stance.ground_point_before(leg.neutral);
                        Self::lift(leg, duration, left, &self.params, landing, stance_time);
                        leg.lifting = true;
                        leg.retimed = true;
                    }
                } else if was_swing_slot && !is_swing_slot {
                    leg.skipping = false;
                }
            }
        }
        self.phase = phase_new;

        // Stop the clock at a lift-off event once the body is at rest and every foot is down
        // on its default point; walking resumes from this event.
        if let Some(event) = lift_event {
            if may_skip && self.legs.iter().all(Leg::settled) {
                self.walking = false;
                self.phase = event;
            }
        }
        // A switch while walking is done once every leg has lifted in the new timing (or the
        // robot stopped).
        if self.transition_stance > 0.0 {
            if !self.walking {
                self.end_transition();
            } else if self.legs.iter().all(|l| l.retimed) {
                self.transition_stance = 0.0;
                self.transition_cycle = 0.0;
                self.transition_speed = 1.0;
            }
        }
        flags.gait_transition = self.transition_stance > 0.0;

        let out = self.output(flags);
        self.last = out;
        out
    }

    /// Starts a swing of `duration` s of which `left` s are still to come after this step,
    /// landing at `target` into a stance of `stance_plan` s.
    fn lift(
        leg: &mut Leg,
        duration: f64,
        left: f64,
        params: &GaitParams,
        target: [f64; 2],
        stance_plan: f64,
    ) {
        leg.swing = true;
        leg.skipping = false;
        leg.swing_duration = duration;
        leg.swing_left = left;
        leg.stance_plan = stance_plan;
        leg.lift_time = params.lift_time.min(0.5 * duration);
        leg.peak = params.lift_height;
        leg.target = target;
    }

    /// Restarts the gait clock: legs at a lift-off event lift; legs part-way through a
    /// skipped swing slot lift too if enough of the slot is left, else keep their foot down
    /// until their next stance.
    fn start_walking(&mut self, target: &BodyTwist) {
        self.walking = true;
        let beta = self.gait.duty_factor();
        let cycle = self.cycle_time(self.gait);
        let half_stance = target.displacement(0.5 * self.stance_time(self.gait));
        let stance = self.stance_time(self.gait);
        // A foot still in the air (a restarted planner putting it down) keeps its swing.
        for leg in self.legs.iter_mut().filter(|l| !l.swing) {
            let ph = frac_phase(self.phase + leg.offset);
            if ph >= beta - PHASE_EPS {
                let remaining = (1.0 - ph) * cycle;
                if remaining >= self.params.lift_time {
                    let landing = half_stance.ground_point_before(leg.neutral);
                    Self::lift(leg, remaining, remaining, &self.params, landing, stance);
                } else {
                    leg.skipping = true;
                }
            }
        }
    }

    /// Switches gait while standing; the clock restarts at the new gait's first lift-off.
    fn set_gait(&mut self, gait: Gait) {
        self.gait = gait;
        self.phase = 0.0;
        self.pending = None;
        self.end_transition();
        let starts = swing_starts(gait, &self.places);
        let beta = gait.duty_factor();
        for (leg, s) in self.legs.iter_mut().zip(starts) {
            leg.offset = frac_phase(beta - s);
            let ph = frac_phase(leg.offset);
            leg.skipping = ph >= beta - PHASE_EPS;
        }
    }

    /// The commanded twist within the limits: speed, yaw rate, and the stance stroke of every
    /// foot. Returns whether anything was reduced.
    fn limit_twist(&self, cmd: &MotionCommand, switch_to: Option<Gait>) -> (BodyTwist, bool) {
        let p = &self.params;
        let mut saturated = false;
        let mut t = BodyTwist::new(cmd.vx, cmd.vy, cmd.yaw_rate);
        let speed = t.speed();
        if speed > p.max_speed {
            let k = p.max_speed / speed;
            t.vx *= k;
            t.vy *= k;
            saturated = true;
        }
        if t.yaw_rate.abs() > p.max_yaw_rate {
            t.yaw_rate = p.max_yaw_rate.copysign(t.yaw_rate);
            saturated = true;
        }
        // Stroke of each foot at its default point over one stance; while a gait switch is
        // asked for or under way, the longer stance of both gaits.
        let t_st = self.limit_stance(switch_to);
        let fastest = self
            .legs
            .iter()
            .map(|l| {
                let u = t.ground_point_velocity(l.neutral);
                u[0].hypot(u[1])
            })
            .fold(0.0, f64::max);
        if fastest * t_st > p.max_stride {
            t = t.scaled(p.max_stride / (fastest * t_st));
            saturated = true;
        }
        (t, saturated)
    }

    /// Scale (0..=1) for the planned twist such that no stance foot, moving on with it,
    /// leaves the disc of radius `EXCURSION·max_stride` about its default point before its
    /// stance ends. This is the role of the thesis's position target x_r (6.21–6.23): the
    /// feet of the first stance after standing, or of a stance whose command reversed, stay
    /// in reach, at the price of a slower body until they have stepped.
    fn excursion_cap(&self, planned: &BodyTwist) -> f64 {
        if planned.is_zero() {
            return 1.0;
        }
        let mut k = 1.0f64;
        for leg in self.legs.iter().filter(|l| !l.swing) {
            let u = planned.ground_point_velocity(leg.p);
            let speed = u[0].hypot(u[1]);
            if speed < 1e-12 {
                continue;
            }
            let room = self.room(leg, u);
            let stance_left = self.stance_left(leg);
            if stance_left > 0.0 {
                k = k.min(room / (stance_left * speed));
            }
        }
        k.clamp(0.0, 1.0)
    }

    /// Distance (m) a stance foot can move along the ground velocity `u` before it leaves the
    /// disc of radius `EXCURSION·max_stride` about its default point.
    fn room(&self, leg: &Leg, u: [f64; 2]) -> f64 {
        self.room_at(leg.p, leg.neutral, u)
    }

    /// [`Self::room`] of a foot at `p` whose default point is `neutral`.
    fn room_at(&self, p: [f64; 2], neutral: [f64; 2], u: [f64; 2]) -> f64 {
        let speed = u[0].hypot(u[1]);
        if speed < 1e-12 {
            return f64::INFINITY;
        }
        let r_ex = EXCURSION * self.params.max_stride;
        let (dx, dy) = (p[0] - neutral[0], p[1] - neutral[1]);
        let b = (dx * u[0] + dy * u[1]) / speed;
        let c = dx * dx + dy * dy - r_ex * r_ex;
        let disc = b * b - c;
        if disc <= 0.0 {
            0.0
        } else {
            (disc.sqrt() - b).max(0.0)
        }
    }

    /// Time until a stance foot next lifts, s (in the old gait's timing while a switch has
    /// it take old lift-offs; past the slots it skips).
    fn stance_left(&self, leg: &Leg) -> f64 {
        if leg.old_lifts > 0 {
            return leg.old_next.max(0.0);
        }
        let beta = self.gait.duty_factor();
        let cycle = self.cycle_time(self.gait);
        let ph = frac_phase(self.phase + leg.offset);
        let next = if ph < beta - PHASE_EPS {
            (beta - ph) * cycle
        } else {
            // Foot down through a skipped swing slot: its next stance follows.
            (1.0 - ph + beta) * cycle
        };
        next + f64::from(leg.skip_slots) * cycle
    }

    /// The stance time that limits the speed: the present gait's, and while a switch is asked
    /// for (`switch_to`) or under way, the longest of the gaits involved.
    fn limit_stance(&self, switch_to: Option<Gait>) -> f64 {
        let mut t = self.stance_time(self.gait).max(self.transition_stance);
        if let Some(g) = switch_to {
            t = t.max(self.stance_time(g));
        }
        t
    }

    /// Whether `twist` keeps every foot's stroke over a stance of the longer of the present
    /// and `gait`'s within `max_stride` (with rounding slack).
    fn within_stride(&self, twist: &BodyTwist, gait: Gait) -> bool {
        let t_st = self.limit_stance(Some(gait));
        let fastest = self
            .legs
            .iter()
            .map(|l| {
                let u = twist.ground_point_velocity(l.neutral);
                u[0].hypot(u[1])
            })
            .fold(0.0, f64::max);
        fastest * t_st <= self.params.max_stride * (1.0 + 1e-6)
    }

    /// Ends a switch while walking at once (standing, or a new gait set while standing).
    fn end_transition(&mut self) {
        self.transition_stance = 0.0;
        self.transition_cycle = 0.0;
        self.transition_speed = 1.0;
        for leg in &mut self.legs {
            leg.skip_slots = 0;
            leg.old_lifts = 0;
            leg.retimed = true;
        }
    }

    /// Plans a switch to `gait` while walking at about `twist`: the new gait's clock phase,
    /// and for each leg how many more lift-offs it takes in the old gait's timing and how
    /// many of the new gait's swing slots it passes with its foot down before it lifts in the
    /// new timing. Of the candidate clock phases, the one taken keeps at least three feet
    /// down at every instant (preferring a set of them that surrounds the body centre),
    /// keeps every stance foot within reach at the twist, and finishes soonest; with whether
    /// it finishes within about a cycle (the longer cycle and a swing). `None` when no
    /// candidate fits (the switch waits a step and tries again).
    fn plan_switch(&self, gait: Gait, twist: &BodyTwist) -> Option<(SwitchPlan, bool)> {
        let swing = self.params.swing_time();
        let min_stance = self.params.lift_time;
        let max_stroke = self.params.max_stride;
        let (beta_a, cycle_a) = (self.gait.duty_factor(), self.cycle_time(self.gait));
        let (beta_b, cycle_b) = (gait.duty_factor(), self.cycle_time(gait));
        let starts = swing_starts(gait, &self.places);
        let offsets: [f64; LEGS] = core::array::from_fn(|i| frac_phase(beta_b - starts[i]));

        // Per leg, independent of the candidate: the swing in the air (time left), the next
        // lift-off in the old timing, the earliest lift-off, the speed of a future stance
        // and the room of the present one.
        struct Now {
            carried: Option<f64>,
            next_old: f64,
            earliest: f64,
            speed: f64,
            room_time: f64,
        }
        let now: [Now; LEGS] = core::array::from_fn(|i| {
            let leg = &self.legs[i];
            let u = twist.ground_point_velocity(leg.neutral);
            let speed = u[0].hypot(u[1]);
            let ph = frac_phase(self.phase + leg.offset);
            let next_old = if ph < beta_a - PHASE_EPS {
                (beta_a - ph) * cycle_a
            } else {
                (1.0 - ph + beta_a) * cycle_a
            };
            if leg.swing {
                // A swing already placing its foot (or too close to it to move the landing
                // point) lands where it aims: the stance from there must fit its room.
                let room_time = if leg.swing_left - MAX_DT <= leg.lift_time {
                    let u_t = twist.ground_point_velocity(leg.target);
                    let v_t = u_t[0].hypot(u_t[1]);
                    if v_t < 1e-12 {
                        f64::INFINITY
                    } else {
                        self.room_at(leg.target, leg.neutral, u_t) / v_t
                    }
                } else {
                    f64::INFINITY
                };
                Now {
                    carried: Some(leg.swing_left),
                    next_old,
                    earliest: leg.swing_left + min_stance,
                    speed,
                    room_time,
                }
            } else {
                let u_now = twist.ground_point_velocity(leg.p);
                let v_now = u_now[0].hypot(u_now[1]);
                let room = self.room(leg, u_now);
                Now {
                    carried: None,
                    next_old,
                    earliest: (min_stance - leg.down_for).max(0.0),
                    speed,
                    room_time: if v_now < 1e-12 {
                        f64::INFINITY
                    } else {
                        room / v_now
                    },
                }
            }
        });
        let fits = |speed: f64, stance: f64| speed * stance <= max_stroke;
        let carried: [Option<f64>; LEGS] = core::array::from_fn(|i| now[i].carried);

        let bound = cycle_a.max(cycle_b) + swing;
        let mut best: Option<((bool, u32, f64), SwitchPlan)> = None;
        for k in 0..SWITCH_CANDIDATES {
            let phi = (k as f64 + 0.5) / SWITCH_CANDIDATES as f64;
            let mut plan = SwitchPlan {
                phase: phi,
                skip_slots: [0; LEGS],
                old_lifts: [0; LEGS],
                old_next: [0.0; LEGS],
                final_stance: [0.0; LEGS],
                first_new: [0.0; LEGS],
            };
            let mut feasible = true;
            for (i, n) in now.iter().enumerate() {
                let psi = frac_phase(phi + offsets[i]);
                let tau = if psi < beta_b - PHASE_EPS {
                    (beta_b - psi) * cycle_b
                } else {
                    (1.0 - psi + beta_b) * cycle_b
                };
                // First new-timing slot at or after `t`.
                let slot_after = |t: f64| -> (f64, u32) {
                    if tau >= t - PHASE_EPS * cycle_b {
                        (tau, 0)
                    } else {
                        let m = ((t - tau) / cycle_b - PHASE_EPS).ceil().max(0.0);
                        (tau + m * cycle_b, m as u32)
                    }
                };
                // Fewest old-timing lift-offs that let one stance reach the new timing.
                let mut chosen = None;
                for m in 0..=MAX_OLD_LIFTS {
                    let (ready, stance_start) = if m == 0 {
                        (n.earliest, n.carried.unwrap_or(0.0))
                    } else {
                        let land = n.next_old + f64::from(m - 1) * cycle_a + swing;
                        (land + min_stance, land)
                    };
                    if m > 0 && n.carried.is_none() && n.next_old > n.room_time {
                        break;
                    }
                    let (first, skips) = slot_after(ready);
                    let ok = match (m, n.carried) {
                        (0, None) => first <= n.room_time,
                        (0, Some(r)) if n.room_time.is_finite() => first - r <= n.room_time,
                        _ => fits(n.speed, first - stance_start),
                    };
                    if ok {
                        chosen = Some((m, first, skips, first - stance_start));
                        break;
                    }
                }
                let Some((m, first, skips, stance)) = chosen else {
                    feasible = false;
                    break;
                };
                plan.old_lifts[i] = m;
                plan.old_next[i] = n.next_old;
                plan.final_stance[i] = stance;
                plan.first_new[i] = first;
                plan.skip_slots[i] = skips;
            }
            if !feasible {
                continue;
            }
            let Some(unstable) = self.check_support(&plan, &carried, cycle_a, cycle_b) else {
                continue;
            };
            // Within about a cycle first, then the fewest instants without a support
            // triangle about the centre, then the soonest done.
            let end = plan.first_new.iter().copied().fold(0.0, f64::max);
            let cost = (end > bound, unstable, end);
            if best.as_ref().is_none_or(|(c, _)| cost < *c) {
                best = Some((cost, plan));
            }
        }
        best.map(|((late, _, _), p)| (p, !late))
    }

    /// Counts feet down over a planned switch: `None` if at some instant fewer than three
    /// are down, else the number of instants (swing starts) at which the feet down do not
    /// surround the body centre.
    fn check_support(
        &self,
        plan: &SwitchPlan,
        carried: &[Option<f64>; LEGS],
        cycle_a: f64,
        cycle_b: f64,
    ) -> Option<u32> {
        let swing = self.params.swing_time();
        let end = plan.first_new.iter().copied().fold(0.0, f64::max);
        // Swing intervals up to `end`: (start, end, new timing).
        let mut iv = [(0.0f64, 0.0f64, false, 0usize); SUPPORT_INTERVALS];
        let mut n = 0;
        let mut overflow = false;
        let mut push = |iv: &mut [(f64, f64, bool, usize); SUPPORT_INTERVALS],
                        x: (f64, f64, bool, usize)| {
            if n < iv.len() {
                iv[n] = x;
                n += 1;
            } else {
                overflow = true;
            }
        };
        for (i, c) in carried.iter().enumerate() {
            if let Some(r) = *c {
                push(&mut iv, (0.0, r, false, i));
            }
            for m in 0..plan.old_lifts[i] {
                let s = plan.old_next[i] + f64::from(m) * cycle_a;
                push(&mut iv, (s, s + swing, false, i));
            }
            let mut s = plan.first_new[i];
            while s <= end + 1e-9 {
                push(&mut iv, (s, s + swing, true, i));
                s += cycle_b;
            }
        }
        if overflow {
            return None;
        }
        let iv = &iv[..n];
        let tol = PHASE_EPS * cycle_a.max(cycle_b);
        let mut unstable = 0;
        for &(t, _, clock, _) in iv.iter().chain(core::iter::once(&(0.0, 0.0, false, 0))) {
            if t > end + tol {
                continue;
            }
            let mut up = [false; LEGS];
            for &(s, e, c, leg) in iv {
                let slack = if c == clock { tol } else { CLOCK_SLACK };
                if s - slack <= t && t < e + slack - 2.0 * tol {
                    up[leg] = true;
                }
            }
            let down = up.iter().filter(|&&u| !u).count();
            if down < 3 {
                return None;
            }
            if !self.surrounded(&up) {
                unstable += 1;
            }
        }
        Some(unstable)
    }

    /// Whether three of the feet not in the air (`up` false) surround the body centre.
    fn surrounded(&self, up: &[bool; LEGS]) -> bool {
        for a in 0..LEGS {
            for b in a + 1..LEGS {
                for c in b + 1..LEGS {
                    if !(up[a] || up[b] || up[c])
                        && surrounds_origin(
                            self.legs[a].neutral,
                            self.legs[b].neutral,
                            self.legs[c].neutral,
                        )
                    {
                        return true;
                    }
                }
            }
        }
        false
    }

    /// Takes a planned switch: the new gait's clock and offsets, each leg's re-timing.
    fn apply_switch(&mut self, gait: Gait, plan: &SwitchPlan) {
        self.transition_stance = self.stance_time(self.gait);
        self.transition_cycle = self.cycle_time(self.gait);
        self.gait = gait;
        self.phase = plan.phase;
        self.pending = None;
        let starts = swing_starts(gait, &self.places);
        let beta = gait.duty_factor();
        for (i, leg) in self.legs.iter_mut().enumerate() {
            leg.offset = frac_phase(beta - starts[i]);
            leg.skip_slots = plan.skip_slots[i];
            leg.old_lifts = plan.old_lifts[i];
            leg.old_next = plan.old_next[i];
            leg.old_final_stance = plan.final_stance[i];
            leg.skipping = false;
            leg.retimed = false;
            if leg.swing && plan.old_lifts[i] == 0 {
                // The swing in the air lands into the stance that reaches the new timing.
                leg.stance_plan = plan.final_stance[i];
            }
        }
        self.counters.gait_switches += 1;
        self.counters.gait_switches_walking += 1;
    }

    /// Moves the pose toward the (limited) commanded pose. Returns whether it was limited.
    fn track_pose(&mut self, cmd: &MotionCommand, dt: f64) -> bool {
        let p = &self.params;
        let h = cmd.height.clamp(p.min_height, p.max_height);
        let yaw = cmd.yaw.clamp(-p.max_yaw, p.max_yaw);
        let pitch = cmd.pitch.clamp(-p.max_pitch, p.max_pitch);
        let roll = cmd.roll.clamp(-p.max_roll, p.max_roll);
        let saturated = h != cmd.height || yaw != cmd.yaw || pitch != cmd.pitch || roll != cmd.roll;
        // Feet accelerate with the pose: vertically with the height, by up to r·α with an
        // angle. Both stay within a_m.
        let ang_acc = p.accel_max / self.r_max;
        self.height.update(h, p.max_height_rate, p.accel_max, dt);
        self.yaw.update(yaw, p.max_tilt_rate, ang_acc, dt);
        self.pitch.update(pitch, p.max_tilt_rate, ang_acc, dt);
        self.roll.update(roll, p.max_tilt_rate, ang_acc, dt);
        saturated
    }

    /// How far the body twist may move toward the target: the ramp's acceleration budget.
    fn ramp(&self, from: &BodyTwist, to: &BodyTwist, dt: f64) -> Ramp {
        let d = BodyTwist::new(
            to.vx - from.vx,
            to.vy - from.vy,
            to.yaw_rate - from.yaw_rate,
        );
        // Change of a stance foot's velocity per unit twist change, worst foot.
        let mut worst = 0.0f64;
        let mut fastest = 0.0f64;
        for leg in &self.legs {
            let (x, y) = (leg.p[0], leg.p[1]);
            let w = (d.vx - d.yaw_rate * y).hypot(d.vy + d.yaw_rate * x);
            worst = worst.max(w);
            for t in [from, to] {
                let u = t.ground_point_velocity(leg.p);
                fastest = fastest.max(u[0].hypot(u[1]));
            }
        }
        // The centripetal part ω × u of the foot acceleration is there at constant twist; the
        // ramp gets what remains of a_m (never below a quarter of it; the planner's
        // construction guarantees the centripetal part stays under a half).
        let w = from.yaw_rate.abs().max(to.yaw_rate.abs());
        let a_m = self.params.accel_max;
        let budget = (a_m * (1.0 - ACCEL_MARGIN) - w * fastest).max(0.25 * a_m);
        Ramp { worst, budget, dt }
    }

    fn output(&self, flags: StepFlags) -> GaitOutput {
        let pose = BodyPose {
            height: self.height.value,
            yaw: self.yaw.value,
            pitch: self.pitch.value,
            roll: self.roll.value,
        };
        let t = pose.rotation();
        GaitOutput {
            feet: core::array::from_fn(|i| {
                let l = &self.legs[i];
                BodyPose::to_body(&t, pose.height, l.p[0], l.p[1], l.z)
            }),
            down: t * Vector3::new(0.0, 0.0, -1.0),
            stance: core::array::from_fn(|i| !self.legs[i].swing || self.legs[i].lifting),
            phase: core::array::from_fn(|i| frac_phase(self.phase + self.legs[i].offset)),
            body_velocity: self.twist,
            odometry: self.odometry,
            pose,
            gait: self.gait,
            walking: self.walking,
            flags,
        }
    }
}

/// A gait asked for while walking and not yet taken.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PendingSwitch {
    gait: Gait,
    /// Time since it was first asked for, s.
    waited: f64,
    /// No re-timing was found in time: the body stops to switch.
    stopping: bool,
}

/// The re-timing of a switch while walking (times from the start of the step, s).
#[derive(Debug, Clone, Copy, PartialEq)]
struct SwitchPlan {
    /// The new gait's clock phase.
    phase: f64,
    /// Per leg: new-timing swing slots passed with the foot down.
    skip_slots: [u32; LEGS],
    /// Per leg: lift-offs still taken in the old timing.
    old_lifts: [u32; LEGS],
    /// Per leg: the first of them.
    old_next: [f64; LEGS],
    /// Per leg: the stance from the last old-timing landing (or now) to the new timing.
    final_stance: [f64; LEGS],
    /// Per leg: the first lift-off in the new timing.
    first_new: [f64; LEGS],
}

/// The twist ramp of one step: `worst` is the largest stance-foot velocity change per unit
/// of the twist step from the present twist to the target, `budget` the acceleration allowed
/// for it, `dt` the step.
#[derive(Debug, Clone, Copy)]
struct Ramp {
    worst: f64,
    budget: f64,
    dt: f64,
}

impl Ramp {
    /// Fraction of the way from the present twist to the target that `t` seconds cover.
    fn fraction(&self, t: f64) -> f64 {
        if self.worst <= 0.0 {
            1.0
        } else {
            (self.budget * t / self.worst).min(1.0)
        }
    }

    /// The twist after this step.
    fn apply(&self, from: &BodyTwist, to: &BodyTwist) -> BodyTwist {
        let k = self.fraction(self.dt);
        if k >= 1.0 {
            *to
        } else {
            from.lerp(to, k)
        }
    }

    /// The twist expected `t` seconds after this step (`now` is the twist after it) if the
    /// target stays.
    fn predict(&self, now: &BodyTwist, to: &BodyTwist, t: f64) -> BodyTwist {
        let rest = 1.0 - self.fraction(self.dt);
        if rest <= 0.0 {
            return *to;
        }
        let k = self.fraction(t) / rest;
        if k >= 1.0 {
            *to
        } else {
            now.lerp(to, k)
        }
    }
}

/// Side and front-to-back rank of each leg from its default foot point.
fn leg_places(feet: &[Vector3<f64>; LEGS]) -> Result<[LegPlace; LEGS], GaitError> {
    let mut places = [LegPlace {
        left: false,
        rank: 0,
    }; LEGS];
    let left_count = feet.iter().filter(|f| f.y > 0.0).count();
    if left_count != 3 {
        return Err(GaitError::Layout);
    }
    for i in 0..LEGS {
        let left = feet[i].y > 0.0;
        let ahead = (0..LEGS)
            .filter(|&j| j != i && (feet[j].y > 0.0) == left)
            .filter(|&j| feet[j].x > feet[i].x || (feet[j].x == feet[i].x && j < i))
            .count();
        // At most two legs on a side can be ahead; the cast cannot truncate.
        places[i] = LegPlace {
            left,
            rank: ahead as u8,
        };
    }
    Ok(places)
}

/// Whether the triangle a, b, c strictly contains the origin.
fn surrounds_origin(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> bool {
    let cross = |p: [f64; 2], q: [f64; 2]| p[0] * q[1] - p[1] * q[0];
    let (s1, s2, s3) = (cross(a, b), cross(b, c), cross(c, a));
    (s1 > 0.0 && s2 > 0.0 && s3 > 0.0) || (s1 < 0.0 && s2 < 0.0 && s3 < 0.0)
}
