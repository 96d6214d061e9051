//! Inverse kinematics of the hexapod's 5-DOF legs: foot targets → 30 joint angles.
//!
//! This crate is the algorithm of the IK process (ARCHITECTURE.md section 4, thesis
//! section 6.1). It is sans-IO and pure: plain parameter types in, typed outcomes out; no
//! configuration files, clock, IPC or allocation inside a solve. The process shell (a later
//! issue) wires it to iceoryx2; [`config`] adapts the `rt-config` robot section; [`cli`] holds
//! `hexapod kin ik|fk`.
//!
//! # Parts
//!
//! - [`LegGeometry`], [`JointLimit`], [`LegMount`]: raw parameters (metres, radians).
//!   [`Leg::new`] / [`Body::new`] validate them once ([`GeometryError`]), after which no solve
//!   can divide by zero.
//! - [`Leg::dh_table`], [`Leg::forward`], [`Leg::chain`]: the DH table and forward kinematics.
//! - [`Leg::solve`] (servo-1 frame), [`Leg::solve_body`], [`Body::solve_leg`] and
//!   [`Body::solve_body`] (body frame S0): the IK, returning an [`IkOutcome`].
//! - [`urdf::urdf`]: the robot as a URDF (`hexapod urdf`), from the same DH table.
//! - [`targets::joint_targets`]: six outcomes → 30 angles and a status per leg;
//!   [`targets::IkCounters`] counts outcomes for reporting.
//!
//! # Frames
//!
//! ```text
//!  S0 seen from above (legs as numbered by the default configuration):
//!
//!                 x (forward)
//!          1      ^      6
//!            \    |    /
//!        2 --   y <--o    -- 5        o: body centre, z up (out of the page)
//!            /          \
//!          3              4
//!
//!  one leg's servo-1 frame, side view, all joint angles zero:
//!
//!    z0 ^
//!       |      d2         a3           a4           a5
//!    d1 +------o------------o------------o------------*  --> x0 (radial, along the mount yaw)
//!       |   joint 3      joint 4      joint 5        foot
//!       |   (the roll axis u1 of joint 2 runs along x0 at height d1)
//!       o   joint 1 at the mount point: yaw about z0
//! ```
//!
//! - **S0**: at the body centre, x forward, y left, z up, at the height of the servo-1
//!   frames (so the ground under a standing robot is at z = −standing height).
//! - **Servo-1 frame** of a leg: origin at its mount point `(x, y, 0)` in S0, z up, x along
//!   the mount yaw (pointing radially out of the body). [`Leg::point_to_leg`] and friends
//!   convert.
//! - The numbering of the legs is the configuration's (by default counter-clockwise seen from
//!   above, starting front-left, so the tripods {1, 3, 5} and {2, 4, 6} alternate).
//!
//! # DH table (eq. 6.1)
//!
//! `A_i = Rot_z(θi) Trans_z(di) Trans_x(ai) Rot_x(αi)` with DH angle `θi = Θi + offset`,
//! where Θi is the joint angle this crate reads and writes:
//!
//! ```text
//!  i | θi (DH)    | di | ai | αi    | joint
//! ---+------------+----+----+-------+---------------------------------------------------
//!  1 | Θ1 + π/2   | d1 | 0  | +π/2  | yaw about the vertical z0
//!  2 | Θ2 + π/2   | d2 | 0  | −π/2  | roll of the leg plane about the horizontal outward u1
//!  3 | Θ3 − π/2   | 0  | a3 | 0     | pitch in the leg plane (femur)
//!  4 | Θ4         | 0  | a4 | 0     | pitch in the leg plane (tibia)
//!  5 | Θ5         | 0  | a5 | 0     | pitch in the leg plane (foot link)
//! ```
//!
//! Frame 1 has z1 = u1 = (cos Θ1, sin Θ1, 0) through (0, 0, d1); frame 2 sits on joint 3 at
//! p3 = d1·z + d2·u1 with z2 = n0 (the leg plane's normal) and x2 = u2 (the in-plane "up");
//! frames 3, 4, 5 have their x axes along the femur, the tibia and the foot link. The foot
//! direction `v` is x5, the foot point is the origin of frame 5.
//!
//! Signs: **all zero = the leg stretched out horizontally along its mount yaw at height d1**
//! (every servo at its 180° centre with zero offsets). Θ1 > 0 yaws the leg counter-clockwise
//! seen from above; Θ2 > 0 rolls the plane right-handed about the outward axis u1; Θ3, Θ4, Θ5
//! > 0 pitch up (the knee bends down with Θ4 < 0).
//!
//! # The IK (eq. 6.2–6.15) in this convention
//!
//! Given A and v in the servo-1 frame (v normalised first):
//!
//! ```text
//!  n  = v × (A − d1·z),  n0 = ±n/|n|                                   6.2, 6.3
//!  Θ1 = atan2(n0x, −n0y)              (thesis: −atan2(n0x, −n0y))      6.4
//!  Θ2 = −asin(n0z) = atan2(−n0z, √(n0x² + n0y²))   (thesis: +asin)     6.5
//!  u1 = [cos Θ1, sin Θ1, 0]ᵀ,  u2 = n0 × u1                            6.6, 6.7
//!  p3 = d2·u1 + d1·z,  p5 = A − a5·v0                                   6.8, 6.9
//!  β2 = acos((a4² − a3² − |p3p5|²) / (−2·a3·|p3p5|))                   6.10
//!  β1 = atan2((p5 − p3)·u2, (p5 − p3)·u1),  Θ3 = β1 + β2                6.11, 6.12
//!  Θ4 = acos((|p3p5|² − a3² − a4²) / (−2·a3·a4)) − π                    6.13
//!  β3 = atan2(u2·v, u1·v),  Θ5 = β3 − Θ3 − Θ4                           6.14, 6.15
//! ```
//!
//! Deviations from the printed thesis, each forced by the frames above and proven by the
//! round-trip tests:
//!
//! - **6.4 sign.** With a right-handed, z-up servo-1 frame and u1 = [cos Θ1, sin Θ1, 0]
//!   (6.6), u1 ⊥ n0 requires Θ1 = +atan2(n0x, −n0y); the printed minus sign would put u1 off
//!   the leg plane for every Θ1 ≠ 0 (the thesis's figure presumably measures Θ1 clockwise).
//! - **6.5 sign.** Θ2 is right-handed about the outward axis u1; then n0z = −sin Θ2. (Choosing
//!   z1 = −u1 instead would keep the printed sign; we keep the outward axis.) It is evaluated
//!   with atan2, which is accurate near ±90° where asin is not.
//! - **Sign of n.** n and −n describe the same plane; the thesis's n (from v × (A − d1·z))
//!   yaws the leg by 180° whenever v points above the line from joint 2 to the foot, or the
//!   foot is inward of joint 2 (e.g. a foot slightly under the body). This crate picks the
//!   sign that puts Θ1 nearest the middle of joint 1's limits.
//! - **Knee triangle.** 6.10–6.13 are evaluated through one knee point (the distance along
//!   p3→p5 by the law of cosines, the height off that line by Kahan's stable Heron formula),
//!   and Θ3, Θ4, Θ5 as the polar angle of the knee and the turns femur→tibia→foot. This is the
//!   same solution (a unit test compares it with the literal equations above to 1e-9 rad) but
//!   keeps femur and tibia consistent to rounding at a stretched or folded knee, where two
//!   independent acos calls disagree by ~1e-8 rad.
//!
//! The thesis's branch puts the knee (joint 4) on the +u2 side of the line p3→p5
//! (Θ4 ∈ [−π, 0]), which for joint 5 outward of joint 3 (the working range) is the higher
//! knee, z(p4) ≥ z(p3) whenever either branch has it. If that branch violates a joint limit or the reach, the solver tries,
//! in order, the other knee, then the reversed roll axis (Θ1 ± π, Θ2 → −Θ2) with either knee,
//! and takes the first that solves without any flag; if none does, it returns the thesis
//! branch clamped. Angles are shifted by multiples of 2π into their limits where possible.
//!
//! # Edge cases: never NaN, never a panic
//!
//! [`IkOutcome`] is `Solved` (exact, within limits), `Clamped` (finite, within limits, with
//! [`ClampReasons`] and the pose actually `reached`) or `Rejected` ([`IkError`], no angles).
//!
//! - **Non-finite input** (NaN or ±∞ in the point or the direction), a **zero direction** or a
//!   coordinate beyond ±[`MAX_TARGET_COORD`] m: rejected. Directions of any other length are
//!   normalised (scaled first, so 1e-300 and 1e300 work).
//! - **Singular plane** (v ∥ A − d1·z, sine below [`SINGULAR_SINE`]): every plane through that
//!   line holds the target, so the plane is chosen, not computed: the one through the leg's
//!   radial axis (Θ1 = 0) that contains v (|Θ2| ≤ 90°). A horizontal leg plane (n0 = ±z to
//!   1e-12, where Θ1 is free) also keeps Θ1 = 0. Both are flagged `SINGULAR`; the target is
//!   still reached when the chosen plane allows it.
//! - **Out of reach** (|p3p5| > a3 + a4) or **too close** (|p3p5| < |a3 − a4|): joint 5 is
//!   moved radially onto the nearest reach sphere about joint 3 in the leg plane, keeping the
//!   foot direction, i.e. the nearest reachable point with the requested plane and direction;
//!   flagged `OUT_OF_REACH` / `TOO_CLOSE`. Violations below [`REACH_TOLERANCE`] are rounding
//!   and clamp silently.
//! - **Joint limits**: after the branch search, each angle outside its limits is clamped to the
//!   nearer limit and flagged `joint_limit(j)` (violations below [`LIMIT_TOLERANCE`] are
//!   rounding). The clamped angles' forward kinematics is the reported `reached` pose.
//!
//! # Accuracy and cost
//!
//! The property tests check FK(IK(target)) == target within 1e-9 m and 1e-9 rad for 100 000
//! random reachable targets per leg (joint angles sampled inside the limits, 1e-3 rad away
//! from the singular sets), and soundness (finite, flagged, `reached` = FK) for random
//! unreachable and garbage inputs. The `kinematics` bench of `hexapod-benches` measures the
//! cost of one leg, six legs and one forward kinematics.

pub mod cli;
pub mod config;
mod dh;
mod geometry;
pub mod node;
pub mod process;
mod solve;
pub mod targets;
pub mod urdf;

pub use config::{check_config, default_foot_points};
pub use dh::{DhRow, FootPose};
pub use geometry::{Body, BodyError, GeometryError, JointLimit, Leg, LegGeometry, LegId, LegMount};
pub use solve::{
    ClampReasons, IkError, IkOutcome, JointAngles, LIMIT_TOLERANCE, MAX_TARGET_COORD,
    REACH_TOLERANCE, SINGULAR_SINE,
};
