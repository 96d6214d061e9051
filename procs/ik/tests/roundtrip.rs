//! Property tests of the leg IK: FK(IK(target)) == target for reachable targets, and finite,
//! flagged outcomes for everything else.
//!
//! The 100 000-case sweeps use a small deterministic RNG (SplitMix64) so they are fast and
//! reproducible; the proptest cases below them shrink to a minimal failing input.

use core::f64::consts::{FRAC_PI_2, PI};

use hexapod_ik::{
    Body, ClampReasons, FootPose, IkError, IkOutcome, JointAngles, JointLimit, Leg, LegGeometry,
    LegId, LegMount,
};
use nalgebra::Vector3;
use proptest::prelude::*;

/// Accuracy goal of issue 2: metres for the foot point, radians for the foot direction.
const TOL: f64 = 1e-9;
/// Reachable targets per leg in the sweeps.
const CASES_PER_LEG: usize = 100_000;
/// Margin (rad) that keeps generated poses away from the singular sets: the stretched and
/// the folded knee, the horizontal leg plane, and v ∥ A − d1·z.
const MARGIN: f64 = 1e-3;

/// SplitMix64: tiny, fast and good enough to spread test cases.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// Angle between two nonzero finite vectors of any magnitude.
fn angle_between(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let (a, b) = (a / a.amax(), b / b.amax());
    a.cross(&b).norm().atan2(a.dot(&b))
}

/// Joint angles inside `leg`'s limits, away from the singular sets by [`MARGIN`].
fn sample_angles(leg: &Leg, rng: &mut Rng) -> JointAngles {
    let lim = leg.geometry().limits;
    let mut q = [0.0; 5];
    for (j, l) in lim.iter().enumerate() {
        q[j] = rng.range(l.min, l.max);
    }
    // Roll: |Θ2| < 90° is the range the IK reports (a larger roll is the same plane with the
    // roll axis reversed, which the IK reaches through its other branches).
    let (lo, hi) = (
        lim[1].min.max(-FRAC_PI_2 + MARGIN),
        lim[1].max.min(FRAC_PI_2 - MARGIN),
    );
    q[1] = rng.range(lo, hi);
    // Knee: neither stretched (Θ4 = 0) nor folded (Θ4 = ±π); either side.
    loop {
        let t = rng.range(lim[3].min, lim[3].max);
        if t.abs() > MARGIN && t.abs() < PI - MARGIN {
            q[3] = t;
            break;
        }
    }
    JointAngles(q)
}

/// A reachable target of `leg` in S0 (point, unit direction), by FK of sampled angles, with
/// v kept away from the line of A − d1·z.
fn reachable_target(leg: &Leg, rng: &mut Rng) -> FootPose {
    loop {
        let q = sample_angles(leg, rng);
        let leg_frame = leg.forward(&q);
        let r = leg_frame.point - Vector3::new(0.0, 0.0, leg.geometry().d1);
        let sine = leg_frame.direction.cross(&r).norm() / r.norm();
        if sine > MARGIN {
            return FootPose {
                point: leg.point_to_body(&leg_frame.point),
                direction: leg.vector_to_body(&leg_frame.direction),
            };
        }
    }
}

fn assert_round_trip(body: &Body, id: LegId, target: &FootPose) {
    let out = body.solve_leg(id, &target.point, &target.direction);
    let IkOutcome::Solved(q) = out else {
        panic!("leg {id}: reachable target {target:?} gave {out:?}");
    };
    let fk = body.forward_leg(id, &q);
    let dp = (fk.point - target.point).norm();
    let da = angle_between(&fk.direction, &target.direction);
    assert!(
        dp < TOL && da < TOL,
        "leg {id}: |dp| = {dp:e} m, angle = {da:e} rad for {target:?} -> {q:?}"
    );
    let limits = body.leg(id).geometry().limits;
    for (j, (a, l)) in q.0.iter().zip(limits.iter()).enumerate() {
        assert!(
            l.contains(*a),
            "leg {id} joint {}: {a} outside {l:?}",
            j + 1
        );
    }
}

/// The robot of the shipped default configuration.
fn configured_body() -> Body {
    Body::from_config(&rt_config::Config::default().robot).expect("defaults convert")
}

#[test]
fn fk_of_ik_returns_100k_reachable_targets_per_leg() {
    let body = configured_body();
    let mut rng = Rng(0x5EED_0001);
    for id in LegId::ALL {
        for _ in 0..CASES_PER_LEG {
            let target = reachable_target(body.leg(id), &mut rng);
            assert_round_trip(&body, id, &target);
        }
    }
}

/// A leg whose limits are not centred on zero and whose knee bends only "down": the primary
/// (thesis) branch misses often and the other branches must take over.
fn lopsided_body() -> Body {
    let mut g = LegGeometry::default_estimate();
    g.limits = [
        JointLimit::new(-0.4, 2.2),
        JointLimit::new(-1.0, 1.3),
        JointLimit::new(-2.0, 1.0),
        JointLimit::new(0.05, 2.9),
        JointLimit::new(-1.5, 2.5),
    ];
    g.d1 = -0.01;
    g.a5 = 0.0;
    Body::new(LegMount::default_estimate(), g).expect("valid geometry")
}

#[test]
fn fk_of_ik_round_trips_with_lopsided_limits_and_other_branches() {
    let body = lopsided_body();
    let mut rng = Rng(0x5EED_0002);
    for id in LegId::ALL {
        for _ in 0..20_000 {
            let target = reachable_target(body.leg(id), &mut rng);
            assert_round_trip(&body, id, &target);
        }
    }
}

/// Checks what every outcome must satisfy, whatever the input: rejected only for unusable
/// input, otherwise finite angles inside the limits; "solved" really reaches the target; a
/// clamped outcome says why and reports the pose its angles reach.
fn assert_sound(body: &Body, id: LegId, foot: &Vector3<f64>, dir: &Vector3<f64>) -> IkOutcome {
    let out = body.solve_leg(id, foot, dir);
    let usable = foot.iter().chain(dir.iter()).all(|c| c.is_finite())
        && foot.iter().all(|c| c.abs() <= 500.0)
        && dir.iter().any(|c| *c != 0.0);
    match out {
        IkOutcome::Rejected(e) => {
            assert!(!usable, "usable input {foot:?} {dir:?} rejected: {e}");
        }
        IkOutcome::Solved(q) => {
            let fk = body.forward_leg(id, &q);
            assert!((fk.point - foot).norm() < TOL);
            assert!(angle_between(&fk.direction, dir) < TOL);
        }
        IkOutcome::Clamped {
            angles,
            reasons,
            reached,
        } => {
            assert!(!reasons.is_empty());
            let fk = body.forward_leg(id, &angles);
            assert_eq!(fk, reached);
            assert!(reached.point.iter().all(|c| c.is_finite()));
            assert!((reached.direction.norm() - 1.0).abs() < 1e-12);
        }
    }
    if let Some(q) = out.angles() {
        let limits = body.leg(id).geometry().limits;
        for (a, l) in q.0.iter().zip(limits.iter()) {
            assert!(a.is_finite() && l.contains(*a), "{a} outside {l:?}");
        }
    }
    out
}

#[test]
fn far_targets_are_clamped_onto_the_reach_and_flagged() {
    let body = Body::default_estimate();
    let mut rng = Rng(0x5EED_0003);
    for id in LegId::ALL {
        let leg = body.leg(id);
        let g = leg.geometry();
        let m = leg.mount();
        // Farther from the mount than any pose of the leg can be.
        let max_reach = g.d1.abs() + g.d2 + g.a3 + g.a4 + g.a5;
        for _ in 0..20_000 {
            let dist = rng.range(max_reach + 1e-6, 100.0);
            let u = Vector3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            );
            if u.norm() < 1e-3 {
                continue;
            }
            let foot = Vector3::new(m.x, m.y, 0.0) + u.normalize() * dist;
            let dir = Vector3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            );
            let out = assert_sound(&body, id, &foot, &dir);
            if dir.iter().any(|c| *c != 0.0) {
                assert!(
                    out.reasons().contains(ClampReasons::OUT_OF_REACH),
                    "{foot:?} {dir:?}: {out:?}"
                );
            }
        }
    }
}

#[test]
fn random_inputs_near_and_far_are_sound() {
    let body = Body::default_estimate();
    let mut rng = Rng(0x5EED_0004);
    let special = [
        0.0,
        -0.0,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::MIN_POSITIVE,
        1e-300,
        1e300,
        -1e300,
    ];
    let mut flagged = 0usize;
    for id in LegId::ALL {
        for i in 0..20_000 {
            let mut pick = |scale: f64| {
                if rng.unit() < 0.03 {
                    special[(rng.next_u64() % special.len() as u64) as usize]
                } else {
                    rng.range(-scale, scale)
                }
            };
            // Mostly around the leg (inside and at the edge of its workspace), some far.
            let scale = if i % 10 == 0 { 5.0 } else { 0.3 };
            let foot = Vector3::new(pick(scale), pick(scale), pick(scale));
            let dir = Vector3::new(pick(1.0), pick(1.0), pick(1.0));
            if !assert_sound(&body, id, &foot, &dir).is_solved() {
                flagged += 1;
            }
        }
    }
    // Random points and directions are mostly unreachable: the check above must have seen
    // many flagged outcomes, not only clean ones.
    assert!(flagged > 10_000, "{flagged}");
}

#[test]
fn non_finite_and_zero_direction_inputs_are_rejected() {
    let body = Body::default_estimate();
    let ok = Vector3::new(0.2, -0.15, -0.07);
    let down = -Vector3::z();
    for id in LegId::ALL {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for axis in 0..3 {
                let mut foot = ok;
                foot[axis] = bad;
                assert_eq!(
                    body.solve_leg(id, &foot, &down),
                    IkOutcome::Rejected(IkError::NonFinite)
                );
                let mut dir = down;
                dir[axis] = bad;
                assert_eq!(
                    body.solve_leg(id, &ok, &dir),
                    IkOutcome::Rejected(IkError::NonFinite)
                );
            }
        }
        assert_eq!(
            body.solve_leg(id, &ok, &Vector3::zeros()),
            IkOutcome::Rejected(IkError::ZeroDirection)
        );
    }
}

#[test]
fn solve_body_equals_six_single_solves() {
    let body = Body::default_estimate();
    let mut rng = Rng(0x5EED_0005);
    for _ in 0..200 {
        let targets: [FootPose; 6] =
            core::array::from_fn(|i| reachable_target(&body.legs()[i], &mut rng));
        let feet = targets.map(|t| t.point);
        let dirs = targets.map(|t| t.direction);
        let all = body.solve_body(&feet, &dirs);
        for id in LegId::ALL {
            let i = id.index();
            assert_eq!(all[i], body.solve_leg(id, &feet[i], &dirs[i]));
            assert!(all[i].is_solved());
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn proptest_round_trip(
        leg in 1u8..=6,
        q1 in -2.3f64..2.3,
        q2 in -1.5f64..1.5,
        q3 in -2.3f64..2.3,
        q4 in prop_oneof![-3.1f64..-0.01, 0.01f64..2.3],
        q5 in -2.3f64..2.3,
    ) {
        let body = Body::default_estimate();
        let id = LegId::new(leg).unwrap();
        let l = body.leg(id);
        let q = JointAngles([q1, q2, q3, q4.max(-2.35), q5]);
        let lf = l.forward(&q);
        let r = lf.point - Vector3::new(0.0, 0.0, l.geometry().d1);
        prop_assume!(lf.direction.cross(&r).norm() / r.norm() > MARGIN);
        let target = l.forward_body(&q);
        let out = body.solve_leg(id, &target.point, &target.direction);
        let solved = out.is_solved();
        prop_assert!(solved, "{:?}", out);
        let fk = body.forward_leg(id, out.angles().unwrap());
        prop_assert!((fk.point - target.point).norm() < TOL);
        prop_assert!(angle_between(&fk.direction, &target.direction) < TOL);
    }

    #[test]
    fn proptest_any_input_is_sound(
        leg in 1u8..=6,
        foot in prop::array::uniform3(prop_oneof![
            4 => -0.4f64..0.4,
            1 => prop::num::f64::ANY,
        ]),
        dir in prop::array::uniform3(prop_oneof![
            4 => -1.0f64..1.0,
            1 => prop::num::f64::ANY,
        ]),
    ) {
        let body = Body::default_estimate();
        let id = LegId::new(leg).unwrap();
        assert_sound(&body, id, &Vector3::from(foot), &Vector3::from(dir));
    }
}
