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
const PHASE_EPS: f64 = 1e-9;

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
    /// Another gait was asked for while walking: the planner is stopping to switch.
    pub gait_switch_pending: bool,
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
    /// Gait switches carried out.
    pub gait_switches: u64,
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
    /// Lift and placement time of the current swing, s.
    lift_time: f64,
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
                lift_time: params.lift_time,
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

        // Gait switching: at once while standing, else stop first (see crate docs).
        if cmd.gait != self.gait {
            if self.walking {
                flags.gait_switch_pending = true;
            } else {
                self.set_gait(cmd.gait);
                self.counters.gait_switches += 1;
            }
        }
        let (planned, mut saturated) = if flags.gait_switch_pending {
            (BodyTwist::ZERO, false)
        } else {
            self.limit_twist(&cmd)
        };
        saturated |= self.track_pose(&cmd, dt);
        if saturated {
            self.counters.commands_saturated += 1;
            flags.command_saturated = true;
        }
        if !self.walking && !planned.is_zero() {
            self.start_walking(&planned);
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
        let half_stance = planned.displacement(0.5 * self.stance_time(self.gait));
        let target_rate = 2.0 * self.params.max_stride / self.params.swing_time();
        let may_skip = planned.is_zero() && new.is_zero();
        let mut lift_event: Option<f64> = None;

        for i in 0..LEGS {
            let leg = &mut self.legs[i];
            let po = frac_phase(phase_old + leg.offset);
            let pn = frac_phase(phase_new + leg.offset);
            if leg.swing {
                leg.lifting = false;
                let t_left = (1.0 - po) * cycle;
                let desired = half_stance.ground_point_before(leg.neutral);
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
                } else {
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
                    leg.z = self.params.lift_height * min_jerk(s);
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
                let was_swing_slot = po >= beta - PHASE_EPS;
                let is_swing_slot = pn >= beta - PHASE_EPS;
                if !was_swing_slot && is_swing_slot {
                    lift_event = Some(frac_phase(beta - leg.offset));
                    if may_skip && leg.settled() {
                        leg.skipping = true;
                    } else {
                        let duration = (1.0 - beta) * cycle;
                        let landing = half_stance.ground_point_before(leg.neutral);
                        Self::lift(leg, duration, &self.params, landing);
                        leg.lifting = true;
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

        let out = self.output(flags);
        self.last = out;
        out
    }

    fn lift(leg: &mut Leg, duration: f64, params: &GaitParams, target: [f64; 2]) {
        leg.swing = true;
        leg.skipping = false;
        leg.swing_duration = duration;
        leg.lift_time = params.lift_time.min(0.5 * duration);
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
        for leg in &mut self.legs {
            let ph = frac_phase(self.phase + leg.offset);
            if ph >= beta - PHASE_EPS {
                let remaining = (1.0 - ph) * cycle;
                if remaining >= self.params.lift_time {
                    let landing = half_stance.ground_point_before(leg.neutral);
                    Self::lift(leg, remaining, &self.params, landing);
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
    fn limit_twist(&self, cmd: &MotionCommand) -> (BodyTwist, bool) {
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
        // Stroke of each foot at its default point over one stance.
        let t_st = self.stance_time(self.gait);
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
        let r_ex = EXCURSION * self.params.max_stride;
        let beta = self.gait.duty_factor();
        let cycle = self.cycle_time(self.gait);
        let mut k = 1.0f64;
        for leg in self.legs.iter().filter(|l| !l.swing) {
            let u = planned.ground_point_velocity(leg.p);
            let speed = u[0].hypot(u[1]);
            if speed < 1e-12 {
                continue;
            }
            // Distance along the direction of motion to the edge of the disc.
            let (dx, dy) = (leg.p[0] - leg.neutral[0], leg.p[1] - leg.neutral[1]);
            let b = (dx * u[0] + dy * u[1]) / speed;
            let c = dx * dx + dy * dy - r_ex * r_ex;
            let disc = b * b - c;
            let room = if disc <= 0.0 {
                0.0
            } else {
                (disc.sqrt() - b).max(0.0)
            };
            let ph = frac_phase(self.phase + leg.offset);
            let stance_left = if ph < beta - PHASE_EPS {
                (beta - ph) * cycle
            } else {
                // Foot down through a skipped swing slot: its next stance follows.
                (1.0 - ph + beta) * cycle
            };
            if stance_left > 0.0 {
                k = k.min(room / (stance_left * speed));
            }
        }
        k.clamp(0.0, 1.0)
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
