//! Gait planner: motion command in, six foot targets out (thesis chapter 6.2–6.3, extended
//! with turning and the ripple and wave gaits).
//!
//! [`GaitPlanner::step`] takes a [`MotionCommand`] (body velocity, yaw rate, height, Euler
//! angles, gait) and the time step `dt`, and returns a [`GaitOutput`]: the foot targets of all
//! six legs in the body frame S0, which legs are on the ground, each leg's phase, the body
//! velocity applied, the odometry pose and the applied body pose. It is deterministic and
//! sans-IO: no clock, no configuration files, no IPC, no allocation in `step`. The process
//! shell (and [`cli`]) feed it time and commands; [`GaitParams::from_config`] and
//! [`default_feet`] adapt the controller's configuration.
//!
//! # Frames
//!
//! S0 is the body frame (x forward, y left, z up, at the height of the servo-1 frames). The
//! planner works in the ground-aligned frame N under the body centre: the feet's horizontal
//! motion is planned there, and the body pose of thesis 6.2 is applied last:
//!
//! ```text
//! foot_S0 = T · [x_N, y_N, z_lift − h]ᵀ,   T = Y(Ψ)·P(Θ)·R(Φ)   (eq. 6.16–6.19)
//! ```
//!
//! so a body rotation turns the body about its centre while the feet stay where they are on
//! the ground. Height and angles follow the command with rate limits (and accelerations that
//! keep the feet within a_m), clamped to the configured ranges. The default foot points L
//! (the thesis's 3×6 matrix, [`GaitPlanner::new`]) give each leg's neutral ground point.
//!
//! # Phase model
//!
//! One gait clock φ ∈ [0, 1) runs over the cycle T_c; leg i has phase φᵢ = φ + oᵢ (mod 1),
//! is in stance while φᵢ < β (the duty factor) and swings for φᵢ ∈ [β, 1). This generalises
//! the thesis's two tripod sets with phases 0 and T/2 (6.3.1). Every gait swings for T/2,
//! so `T_c = (T/2)/(1 − β)`:
//!
//! | gait   | β   | feet down | T_c  | stance | lift-off order (φ)                                    |
//! |--------|-----|-----------|------|--------|-------------------------------------------------------|
//! | tripod | 1/2 | ≥ 3       | T    | T/2    | legs 2,4,6 at 0; legs 1,3,5 at 1/2                    |
//! | ripple | 2/3 | ≥ 4       | 1.5T | T      | L-rear 0, R-front 1/6, L-mid 1/3, R-rear 1/2, L-front 2/3, R-mid 5/6 |
//! | wave   | 5/6 | ≥ 5       | 3T   | 2.5T   | L-rear 0, L-mid 1/6, L-front 1/3, R-rear 1/2, R-mid 2/3, R-front 5/6 |
//!
//! Side and front-to-back order come from the default feet, so any numbering around the body
//! works; the tripod sets are legs {1,3,5} and {2,4,6}.
//!
//! # Stance law (6.20–6.27, generalised)
//!
//! All stance feet move with one rigid planar body motion, the body twist ν = (vx, vy, ω):
//! each step a stance foot p becomes `R(−ωΔt)(p − d)` with (d, ωΔt) the SE(2) exponential of
//! the step's mean twist (for a straight walk this is eq. 6.24, `x = ½aT_s² + v_cT_s`). So the
//! feet keep their mutual distances exactly and, when turning, move on arcs about the turning
//! centre (−vy/ω, vx/ω). The thesis gives each tripod set its own velocity v_c and
//! acceleration (6.23); with one shared twist the body velocity cannot jump when the sets
//! change and feet of different phases (ripple, wave) cannot slip against each other.
//!
//! * The twist ramps toward the commanded one with the thesis's limit: the velocity change of
//!   every foot (`Δv + Δω × p`) is at most a_m·Δt, less the centripetal part ω × u that
//!   turning needs at constant twist. So a zero command (a teleop watchdog) ramps the body to
//!   rest at ≤ a_m.
//! * The command is first limited to `max_speed`, `max_yaw_rate` and a stance stroke of at
//!   most `max_stride` for every foot (the slower gaits' longer stance lowers their top speed:
//!   [`GaitPlanner::max_speed`]).
//! * The thesis's stance target x_r = v·(T/2)/2 (6.21) becomes the swing's landing point (see
//!   below); its role of keeping the foot in reach (6.22–6.23: drive the foot toward x_r in the
//!   time t_l left) is a reach guard: the twist is scaled down while any stance foot, moving
//!   on, would leave the disc of radius [`EXCURSION`]·`max_stride` about its default point
//!   before its stance ends (t_l). This limits the first stance after standing and a stance
//!   whose command reversed, as the thesis's law does; in steady walking it never binds.
//!
//! # Swing law (6.28–6.45)
//!
//! A swinging foot lands where the coming stance is centred on its default point: the
//! default point moved by half a stance of the commanded motion (`x_d = −x_r` of 6.28 in the
//! thesis's sign, here a point of the plane, turning included), with the velocity the stance
//! feet will have at touchdown (the twist ramp predicted t_l ahead). At every step the
//! horizontal path is a quintic from the foot's present position, velocity and acceleration
//! to that landing point and velocity with zero acceleration (6.29–6.37, the same for x and
//! y), evaluated one step ahead; so a new command changes the swing at once and the foot's
//! position, velocity and acceleration stay continuous. The landing point follows the command
//! at a bounded speed (`2·max_stride/(T/2)`), and is frozen once the placement has begun. In z
//! the foot rises over T_e with the minimum-jerk quintic `z = z_d(10s³ − 15s⁴ + 6s⁵)`,
//! `s = t/T_e` (6.40–6.43, where the thesis's 6.41–6.42 print c1, c2 for c4, c5), holds z_d,
//! and descends over the last T_e the same way; mid-swing clearance is z_d.
//!
//! # Starting, stopping, switching
//!
//! The planner starts standing, clock stopped. A non-zero command starts the clock at a
//! lift-off event; a leg whose swing slot is partly over lifts too when at least T_e of it is
//! left (with lift and placement shortened to fit), else it keeps its foot down to its next
//! stance. With a zero command the body ramps to rest; legs keep stepping (landing on their
//! default points) until every foot is within [`SETTLE_TOLERANCE`] of its default point, a
//! settled leg skips its swing with the foot down, and at the next lift-off event with all
//! feet settled the clock stops.
//!
//! A different gait is taken at once while standing. Asked for while walking, it is taken
//! without stopping, by re-timing each leg's next swings (the "gait transition by re-timing"
//! of Haynes & Rizzi, *Gaits and gait transitions for legged robots*, ICRA 2006):
//!
//! 1. **Pending** ([`StepFlags::gait_switch_pending`]): the speed limit becomes the lower
//!    top speed of the two gaits (the longer stance), so a command above the new gait's top
//!    speed ramps down to it within a_m; the old gait walks on meanwhile.
//! 2. **Plan**, at the first step with the body within that speed: the planner tries 180
//!    phases of the new gait's clock. For each it gives every leg the fewest further
//!    lift-offs in the *old* timing (none, one, …) after which one stance reaches the leg's
//!    first slot in the *new* timing without leaving reach at the present twist; a swing in
//!    the air lands as planned. It keeps the phases with at least three feet down at every
//!    instant (the two clocks' events allowed to differ by a step), prefers those whose feet
//!    down always surround the body centre, and takes the one that finishes soonest.
//! 3. **Transition** ([`StepFlags::gait_transition`]): the output's gait is the new one;
//!    each leg takes its old-timing lift-offs, then one stance (its landing point centred on
//!    that stance's stroke), then steps in the new timing. Every swing is a full swing of
//!    T/2 and every stance foot moves with the body twist, so no foot slips and position and
//!    velocity stay continuous. When every leg has lifted once in the new timing the switch is
//!    done: from then on the new gait's table holds, with its minimum of feet down, and the
//!    speed limit is the new gait's.
//!
//! The transition takes at most about one cycle of the slower gait after the swings in the
//! air land. A switch asked for during a transition waits for it to finish. If no phase fits
//! within [`SWITCH_PATIENCE`] cycles of the old gait (not seen with the default parameters,
//! see `tests/gait_switch.rs`), the planner falls back to stopping: it ramps the body to rest,
//! settles the feet, switches at the standstill and walks on
//! ([`GaitCounters::gait_switch_stops`]).
//!
//! # Hand-over and restarts
//!
//! [`GaitPlanner::save_state`] / [`GaitPlanner::restore_state`] (and the node's
//! [`GaitNode::save_state`] / [`GaitNode::restore_state`]) carry the whole state in a
//! `shm_types::GaitState` message, so another process continues bit for bit;
//! [`GaitPlanner::resume_from_feet`] starts standing on given feet (those of the last joint
//! targets) instead of the default ones. The rules of a swap and of a restart are in
//! [`handover`].
//!
//! # Bad input
//!
//! A command with a non-finite field or a non-positive height is rejected: the body ramps to
//! rest holding the last valid pose. A `dt` that is not positive and finite changes nothing;
//! one above [`MAX_DT`] is integrated as [`MAX_DT`]. Out-of-range values are saturated. Each
//! case is flagged in [`StepFlags`] and counted in [`GaitCounters`]; nothing panics and no NaN
//! reaches the output.

pub mod cli;
mod command;
mod config;
pub mod handover;
mod motion;
pub mod node;
mod params;
mod planner;
mod plot;
mod pose;
pub mod process;
mod quintic;
mod table;

pub use command::{CommandError, MotionCommand};
pub use config::{check_config, default_feet};
pub use motion::{wrap_angle, BodyTwist, Displacement, Pose2};
pub use node::{foot_targets, GaitNode, GaitNodeCounters};
pub use params::{GaitParams, ParamError};
pub use planner::{
    GaitCounters, GaitError, GaitOutput, GaitPlanner, HandoverError, StepFlags, EXCURSION,
    GROUND_TOLERANCE, MAX_DT, SETTLE_TOLERANCE, SWITCH_PATIENCE,
};
pub use pose::BodyPose;

/// Number of legs: the robot's one leg count, defined in the message crate.
pub use shm_types::LEGS;

/// The gait pattern (tripod, ripple, wave; duty factor, fewest feet down): the controller's
/// one gait enumeration, defined in the message crate.
pub use shm_types::Gait;

#[cfg(test)]
mod tests;
