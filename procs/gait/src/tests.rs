//! Behavioural tests of the planner: stability, no slip, velocity tracking, acceleration
//! limits, swing continuity and clearance, stopping, gait switching, bad input.

use nalgebra::Vector3;
use proptest::prelude::*;

use crate::{BodyTwist, Gait, GaitOutput, GaitParams, GaitPlanner, MotionCommand, LEGS};

const DT: f64 = 0.01;
const H: f64 = 0.07;

/// The default geometry of ARCHITECTURE.md section 4: mounts, mount yaw, 0.13 m stance radius,
/// 0.07 m standing height; legs 1..6 counter-clockwise from front-left.
pub(crate) fn default_feet() -> [Vector3<f64>; LEGS] {
    let mounts = [
        (0.09, 0.05, 45.0f64),
        (0.0, 0.05, 90.0),
        (-0.09, 0.05, 135.0),
        (-0.09, -0.05, -135.0),
        (0.0, -0.05, -90.0),
        (0.09, -0.05, -45.0),
    ];
    mounts.map(|(x, y, yaw)| {
        let (s, c) = yaw.to_radians().sin_cos();
        Vector3::new(x + 0.13 * c, y + 0.13 * s, -H)
    })
}

fn planner() -> GaitPlanner {
    GaitPlanner::new(GaitParams::default(), default_feet()).unwrap()
}

fn walk(vx: f64, vy: f64, yaw_rate: f64, gait: Gait) -> MotionCommand {
    MotionCommand {
        vx,
        vy,
        yaw_rate,
        gait,
        ..MotionCommand::stand(H)
    }
}

/// Runs `planner` under `cmd(t)` for `seconds`, returning every output (with its time).
fn run(
    planner: &mut GaitPlanner,
    seconds: f64,
    mut cmd: impl FnMut(f64) -> MotionCommand,
) -> Vec<(f64, GaitOutput)> {
    let n = (seconds / DT).round() as usize;
    (1..=n)
        .map(|k| {
            let t = k as f64 * DT;
            let c = cmd(t);
            (t, planner.step(&c, DT))
        })
        .collect()
}

/// Rigid planar motion of the stance set between two outputs, as a body twist: the body
/// displacement that maps the feet at `a` onto the feet at `b` (feet seen from the body).
fn implied_twist(a: &GaitOutput, b: &GaitOutput, dt: f64) -> Option<BodyTwist> {
    let both: Vec<usize> = (0..LEGS).filter(|&i| a.stance[i] && b.stance[i]).collect();
    if both.len() < 2 {
        return None;
    }
    let n = both.len() as f64;
    let ca = both
        .iter()
        .map(|&i| a.feet[i].xy())
        .sum::<nalgebra::Vector2<f64>>()
        / n;
    let cb = both
        .iter()
        .map(|&i| b.feet[i].xy())
        .sum::<nalgebra::Vector2<f64>>()
        / n;
    let (mut s, mut c) = (0.0, 0.0);
    for &i in &both {
        let (p, q) = (a.feet[i].xy() - ca, b.feet[i].xy() - cb);
        s += p.x * q.y - p.y * q.x;
        c += p.dot(&q);
    }
    // Feet rotate by −θ in the body when the body turns by θ.
    let theta = -s.atan2(c);
    // foot_b = R(−θ)(foot_a − d)  =>  d = foot_a − R(θ) foot_b
    let r = nalgebra::Rotation2::new(theta);
    let d = ca - r * cb;
    // d = V(θ)·v·dt; undo V(θ).
    let (a_, b_) = if theta.abs() < 1e-9 {
        (1.0, theta / 2.0)
    } else {
        (theta.sin() / theta, (1.0 - theta.cos()) / theta)
    };
    let det = a_ * a_ + b_ * b_;
    let vx = (a_ * d.x + b_ * d.y) / det / dt;
    let vy = (-b_ * d.x + a_ * d.y) / det / dt;
    Some(BodyTwist::new(vx, vy, theta / dt))
}

#[test]
fn feet_on_the_ground_never_below_the_gait_minimum() {
    for &gait in Gait::ALL {
        let mut p = planner();
        let v = p.max_speed(gait);
        let out = run(&mut p, 30.0, |t| match t {
            t if t < 8.0 => walk(v, 0.0, 0.0, gait),
            t if t < 14.0 => walk(0.5 * v, 0.4 * v, 0.2, gait),
            t if t < 18.0 => walk(0.0, 0.0, -0.4, gait),
            t if t < 22.0 => walk(-v, 0.0, 0.0, gait),
            _ => walk(0.0, 0.0, 0.0, gait),
        });
        for (t, o) in &out {
            let down = o.stance.iter().filter(|&&s| s).count();
            assert!(
                down >= gait.min_feet_down(),
                "{gait}: {down} feet down at t = {t}"
            );
        }
        // Something did swing.
        assert!(out
            .iter()
            .any(|(_, o)| o.stance.iter().filter(|&&s| s).count() < LEGS));
    }
}

#[test]
fn stance_feet_keep_their_mutual_distances() {
    for &gait in Gait::ALL {
        let mut p = planner();
        let v = p.max_speed(gait);
        let out = run(&mut p, 25.0, |t| {
            let mut c = match t {
                t if t < 6.0 => walk(v, 0.0, 0.0, gait),
                t if t < 12.0 => walk(0.6 * v, -0.5 * v, 0.3, gait),
                t if t < 16.0 => walk(0.0, 0.0, 0.5, gait),
                t if t < 20.0 => walk(-v, 0.3 * v, -0.2, gait),
                _ => walk(0.0, 0.0, 0.0, gait),
            };
            // Body pose changes as well: they move all feet alike.
            c.pitch = 0.08 * (0.7 * t).sin();
            c.roll = 0.06 * (0.5 * t).cos();
            c.yaw = 0.1 * (0.3 * t).sin();
            c.height = H + 0.01 * (0.4 * t).sin();
            c
        });
        for i in 0..LEGS {
            for j in (i + 1)..LEGS {
                let mut start: Option<f64> = None;
                for (t, o) in &out {
                    if o.stance[i] && o.stance[j] {
                        let d = (o.feet[i] - o.feet[j]).norm();
                        let d0 = *start.get_or_insert(d);
                        assert!(
                            (d - d0).abs() < 1e-4,
                            "{gait}: legs {} and {} slipped by {:.3e} m at t = {t}",
                            i + 1,
                            j + 1,
                            d - d0
                        );
                    } else {
                        start = None;
                    }
                }
            }
        }
    }
}

#[test]
fn body_velocity_converges_within_two_steps_and_stays_within_one_percent() {
    for &gait in Gait::ALL {
        let p0 = planner();
        let v = p0.max_speed(gait);
        let w = p0.max_yaw_rate(gait);
        let cases = [
            (v, 0.0, 0.0),
            (0.0, -0.8 * v, 0.0),
            (0.5 * v, 0.5 * v, 0.0),
            (0.0, 0.0, w),
            (0.5 * v, 0.0, -0.4 * w),
        ];
        for (vx, vy, w) in cases {
            let mut p = p0.clone();
            let cmd = walk(vx, vy, w, gait);
            let seconds = 2.0 * p.cycle_time(gait) + 8.0;
            let out = run(&mut p, seconds, |_| cmd);
            let settle = 2.0 * p.cycle_time(gait);
            let mut checked = 0;
            for k in 1..out.len() {
                let (t, b) = &out[k];
                if *t <= settle {
                    continue;
                }
                let tw = implied_twist(&out[k - 1].1, b, DT).expect("two stance feet");
                let speed = vx.hypot(vy).max(1e-12);
                let ev = (tw.vx - vx).hypot(tw.vy - vy);
                assert!(
                    vx.hypot(vy) == 0.0 && ev < 1e-6 || ev <= 0.01 * speed,
                    "{gait} ({vx}, {vy}, {w}): speed off by {ev:.2e} at t = {t}"
                );
                assert!(
                    (tw.yaw_rate - w).abs() <= 0.01 * w.abs() + 1e-6,
                    "{gait} ({vx}, {vy}, {w}): yaw rate {} at t = {t}",
                    tw.yaw_rate
                );
                checked += 1;
            }
            assert!(checked > 500);
        }
    }
}

#[test]
fn stance_feet_accelerate_at_most_a_m() {
    for &gait in Gait::ALL {
        let mut p = planner();
        let a_m = p.params().accel_max;
        let v = p.max_speed(gait);
        // Steps in the command: start, reverse, sideways, turn, stop.
        let out = run(&mut p, 24.0, |t| match t {
            t if t < 4.0 => walk(v, 0.0, 0.0, gait),
            t if t < 8.0 => walk(-v, 0.0, 0.0, gait),
            t if t < 12.0 => walk(0.0, v, 0.5, gait),
            t if t < 16.0 => walk(0.7 * v, -0.7 * v, -0.5, gait),
            _ => walk(0.0, 0.0, 0.0, gait),
        });
        let mut worst = 0.0f64;
        for k in 1..out.len() - 1 {
            let (a, b, c) = (&out[k - 1].1, &out[k].1, &out[k + 1].1);
            for i in 0..LEGS {
                if a.stance[i] && b.stance[i] && c.stance[i] {
                    let acc = (c.feet[i] - 2.0 * b.feet[i] + a.feet[i]) / (DT * DT);
                    worst = worst.max(acc.norm());
                }
            }
        }
        assert!(
            worst <= a_m * (1.0 + 1e-6),
            "{gait}: stance acceleration {worst} > a_m"
        );
        // The limit is actually used when the command jumps.
        assert!(worst > 0.5 * a_m, "{gait}: {worst}");
    }
}

#[test]
fn swing_is_continuous_and_clears_the_ground_by_z_d() {
    for &gait in Gait::ALL {
        let mut p = planner();
        let z_d = p.params().lift_height;
        let v = p.max_speed(gait);
        let out = run(&mut p, 20.0, |t| match t {
            t if t < 5.0 => walk(v, 0.0, 0.0, gait),
            t if t < 10.0 => walk(0.3 * v, 0.6 * v, 0.4, gait),
            t if t < 14.0 => walk(-v, 0.0, 0.0, gait),
            _ => walk(0.0, 0.0, 0.0, gait),
        });
        // Velocities by finite differences; position and velocity steps must be bounded.
        let mut max_speed = 0.0f64;
        let mut max_dv = 0.0f64;
        for i in 0..LEGS {
            for k in 1..out.len() - 1 {
                let (a, b, c) = (&out[k - 1].1, &out[k].1, &out[k + 1].1);
                let (va, vb) = ((b.feet[i] - a.feet[i]) / DT, (c.feet[i] - b.feet[i]) / DT);
                max_speed = max_speed.max(vb.norm());
                if !(a.stance[i] && b.stance[i] && c.stance[i]) {
                    max_dv = max_dv.max((vb - va).norm());
                }
            }
        }
        assert!(max_speed < 1.0, "{gait}: foot speed {max_speed} m/s");
        // 25 m/s² bounds the swing acceleration: the velocity never jumps.
        assert!(
            max_dv < 25.0 * DT,
            "{gait}: foot velocity jump {max_dv} m/s in one step"
        );

        // Clearance: each full swing rises exactly to z_d at mid-swing (level body here).
        for i in 0..LEGS {
            let mut k = 0;
            let mut swings = 0;
            while k < out.len() {
                if out[k].1.stance[i] {
                    k += 1;
                    continue;
                }
                let start = k;
                while k < out.len() && !out[k].1.stance[i] {
                    k += 1;
                }
                if start == 0 || k == out.len() {
                    continue;
                }
                let zs: Vec<f64> = out[start..k].iter().map(|(_, o)| o.feet[i].z + H).collect();
                let top = zs.iter().cloned().fold(f64::MIN, f64::max);
                assert!((top - z_d).abs() < 1e-9, "{gait} leg {}: peak {top}", i + 1);
                let mid = zs[zs.len() / 2];
                assert!(
                    (mid - z_d).abs() < 1e-9,
                    "{gait} leg {}: mid-swing {mid}",
                    i + 1
                );
                swings += 1;
            }
            assert!(swings >= 3, "{gait} leg {}: {swings} swings", i + 1);
        }
    }
}

#[test]
fn zero_command_ramps_down_and_settles_on_the_default_feet() {
    for &gait in Gait::ALL {
        let mut p = planner();
        let v = p.max_speed(gait);
        let a_m = p.params().accel_max;
        run(&mut p, 6.0, |_| walk(v, 0.0, 0.3, gait));
        assert!(p.is_walking());
        let stop = walk(0.0, 0.0, 0.0, gait);
        let seconds = 3.0 * p.cycle_time(gait) + 1.0;
        let out = run(&mut p, seconds, |_| stop);
        let mut prev = out[0].1.body_velocity;
        for (_, o) in &out[1..] {
            let dv = (o.body_velocity.vx - prev.vx).hypot(o.body_velocity.vy - prev.vy);
            assert!(dv <= a_m * DT * (1.0 + 1e-9));
            prev = o.body_velocity;
        }
        let last = out.last().unwrap().1;
        assert!(!last.walking, "{gait}: still walking");
        assert!(last.body_velocity.is_zero());
        for (i, (f, d)) in last.feet.iter().zip(default_feet()).enumerate() {
            assert!(
                (f - d).norm() < crate::SETTLE_TOLERANCE,
                "{gait} leg {}: {f} vs {d}",
                i + 1
            );
            assert!(last.stance[i]);
        }
        // Standing is still: further steps move nothing.
        let more = run(&mut p, 1.0, |_| stop);
        assert!(more.iter().all(|(_, o)| o.feet == last.feet));
    }
}

#[test]
fn turning_moves_stance_feet_on_arcs_about_the_turning_centre() {
    let mut p = planner();
    let (vx, w) = (0.03, 0.2);
    let out = run(&mut p, 8.0, |_| walk(vx, 0.0, w, Gait::Tripod));
    // Centre of the turn in the body frame: (−vy/ω, vx/ω).
    let centre = nalgebra::Vector2::new(0.0, vx / w);
    for i in 0..LEGS {
        let mut r0: Option<f64> = None;
        for (t, o) in out.iter().filter(|(t, _)| *t > 2.0) {
            if o.stance[i] {
                let r = (o.feet[i].xy() - centre).norm();
                let r0 = *r0.get_or_insert(r);
                assert!((r - r0).abs() < 1e-9, "leg {} off its arc at {t}", i + 1);
            } else {
                r0 = None;
            }
        }
    }
    // Odometry: once up to speed, the heading grows at ω and the body runs on a circle of
    // radius vx/ω (the chord between two poses has length 2R·sin(Δψ/2)).
    let at = |time: f64| {
        out.iter()
            .find(|(t, _)| (*t - time).abs() < 1e-9)
            .unwrap()
            .1
            .odometry
    };
    let (a, b) = (at(4.0), at(8.0));
    let dyaw = crate::wrap_angle(b.yaw - a.yaw);
    assert!((dyaw - w * 4.0).abs() < 1e-9, "heading change {dyaw}");
    let chord = (b.x - a.x).hypot(b.y - a.y);
    assert!((chord - 2.0 * (vx / w) * (dyaw / 2.0).sin()).abs() < 1e-9);
}

#[test]
fn turning_in_place_keeps_feet_at_their_radius() {
    let mut p = planner();
    let out = run(&mut p, 6.0, |_| walk(0.0, 0.0, 0.4, Gait::Wave));
    for i in 0..LEGS {
        let mut r0: Option<f64> = None;
        for (_, o) in &out {
            if o.stance[i] {
                let r = o.feet[i].xy().norm();
                let r0 = *r0.get_or_insert(r);
                assert!((r - r0).abs() < 1e-9);
            } else {
                r0 = None;
            }
        }
    }
    let o = out.last().unwrap().1;
    assert!(o.odometry.x.abs() < 1e-12 && o.odometry.y.abs() < 1e-12);
    assert!(o.odometry.yaw > 0.0);
}

#[test]
fn gait_switch_is_immediate_standing_and_retimed_walking() {
    let mut p = planner();
    // Standing: at once.
    let o = p.step(&walk(0.0, 0.0, 0.0, Gait::Wave), DT);
    assert_eq!(o.gait, Gait::Wave);
    assert!(!o.flags.gait_switch_pending);
    // Walking in wave, then ask for tripod: the legs are re-timed without stopping.
    let v = p.max_speed(Gait::Wave);
    run(&mut p, 5.0, |_| walk(v, 0.0, 0.0, Gait::Wave));
    let cmd = walk(0.08, 0.0, 0.0, Gait::Tripod);
    let out = run(&mut p, 12.0, |_| cmd);
    assert!(out.iter().all(|(_, o)| o.walking), "never stops");
    let switched = out
        .iter()
        .position(|(_, o)| o.gait == Gait::Tripod)
        .expect("switched");
    assert!(out[switched].1.flags.gait_transition);
    // Until every leg has stepped in the tripod timing, the speed stays within wave's.
    let done = out
        .iter()
        .position(|(_, o)| o.gait == Gait::Tripod && !o.flags.gait_transition)
        .expect("finished");
    for (_, o) in &out[..done] {
        assert!(o.body_velocity.vx <= v + 1e-12 && o.body_velocity.vx >= v - 1e-12);
    }
    // After it, it walks at the commanded speed.
    let last = out.last().unwrap().1;
    assert!(last.walking && !last.flags.gait_switch_pending && !last.flags.gait_transition);
    assert!((last.body_velocity.vx - 0.08).abs() < 1e-12);
    assert_eq!(p.counters().gait_switches, 2);
    assert_eq!(p.counters().gait_switches_walking, 1);
    assert_eq!(p.counters().gait_switch_stops, 0);
}

#[test]
fn limits_are_applied_and_flagged() {
    let mut p = planner();
    let o = p.step(&walk(1.0, 0.0, 0.0, Gait::Tripod), DT);
    assert!(o.flags.command_saturated);
    let out = run(&mut p, 3.0, |_| walk(1.0, 0.0, 0.0, Gait::Tripod));
    assert!((out.last().unwrap().1.body_velocity.vx - p.max_speed(Gait::Tripod)).abs() < 1e-12);
    // Wave is slower: the same stroke takes 5× the stance time.
    let wave_stance = p.stance_time(Gait::Wave);
    assert!((p.max_speed(Gait::Wave) - p.params().max_stride / wave_stance).abs() < 1e-12);
    // Pose limits.
    let mut c = MotionCommand::stand(1.0);
    c.pitch = 1.0;
    let out = run(&mut p, 3.0, |_| c);
    let pose = out.last().unwrap().1.pose;
    assert_eq!(pose.height, p.params().max_height);
    assert_eq!(pose.pitch, p.params().max_pitch);
}

#[test]
fn bad_input_is_counted_and_never_reaches_the_output() {
    let mut p = planner();
    run(&mut p, 2.0, |_| walk(0.08, 0.0, 0.0, Gait::Tripod));
    let before = *p.last_output();
    let o = p.step(&walk(0.08, 0.0, 0.0, Gait::Tripod), f64::NAN);
    assert!(o.flags.dt_rejected);
    assert_eq!(o.feet, before.feet);
    let o = p.step(&walk(0.08, 0.0, 0.0, Gait::Tripod), -1.0);
    assert!(o.flags.dt_rejected);
    assert_eq!(p.counters().dt_rejected, 2);
    let o = p.step(&walk(0.08, 0.0, 0.0, Gait::Tripod), 1.0);
    assert!(o.flags.dt_clamped);
    // A NaN command stops the robot (ramping down) and keeps the pose.
    let mut bad = walk(f64::NAN, 0.0, 0.0, Gait::Tripod);
    let out = run(&mut p, 4.0, |_| bad);
    assert!(out.iter().all(|(_, o)| o.flags.command_rejected));
    assert!(out.last().unwrap().1.body_velocity.is_zero());
    bad.vx = 0.0;
    bad.height = -1.0;
    assert!(p.step(&bad, DT).flags.command_rejected);
    assert_eq!(p.counters().commands_rejected, 401);
}

#[test]
fn same_inputs_same_outputs() {
    let mut a = planner();
    let mut b = planner();
    let f = |t: f64| {
        walk(
            0.05 * (0.3 * t).sin(),
            0.02,
            0.2 * (0.1 * t).cos(),
            Gait::Ripple,
        )
    };
    let oa = run(&mut a, 10.0, f);
    let ob = run(&mut b, 10.0, f);
    assert_eq!(oa, ob);
}

#[test]
fn rejects_unusable_geometry_and_parameters() {
    use crate::GaitError;
    let mut feet = default_feet();
    feet[2].x = f64::NAN;
    assert!(matches!(
        GaitPlanner::new(GaitParams::default(), feet),
        Err(GaitError::Foot { leg: 2, .. })
    ));
    let mut feet = default_feet();
    feet[3].y = 0.05;
    assert_eq!(
        GaitPlanner::new(GaitParams::default(), feet).unwrap_err(),
        GaitError::Layout
    );
    let mut feet = default_feet();
    feet.swap(1, 2);
    assert_eq!(
        GaitPlanner::new(GaitParams::default(), feet).unwrap_err(),
        GaitError::TripodUnstable
    );
    let params = GaitParams {
        max_yaw_rate: 3.0,
        ..GaitParams::default()
    };
    assert_eq!(
        GaitPlanner::new(params, default_feet()).unwrap_err(),
        GaitError::TurnTooFast
    );
    let params = GaitParams {
        accel_max: 0.0,
        ..GaitParams::default()
    };
    assert!(matches!(
        GaitPlanner::new(params, default_feet()),
        Err(GaitError::Param(_))
    ));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn any_command_sequence_gives_finite_bounded_targets(
        cmds in proptest::collection::vec(
            (-1.0..1.0f64, -1.0..1.0f64, -3.0..3.0f64, 0.0..0.2f64, -1.0..1.0f64, 0usize..3, 1usize..80),
            1..12,
        )
    ) {
        let mut p = planner();
        for (vx, vy, w, h, ang, g, steps) in cmds {
            let c = MotionCommand {
                vx, vy, yaw_rate: w, height: h, yaw: ang, pitch: -ang, roll: 0.5 * ang,
                gait: Gait::ALL[g],
            };
            for _ in 0..steps {
                let o = p.step(&c, DT);
                for (i, f) in o.feet.iter().enumerate() {
                    prop_assert!(f.iter().all(|x| x.is_finite()));
                    let n = default_feet()[i];
                    prop_assert!((f.xy() - n.xy()).norm() < 0.12, "leg {} at {}", i + 1, f);
                }
            }
        }
    }
}

#[test]
fn uneven_time_steps_keep_feet_down_and_rigid() {
    // The process shell passes the measured period, which jitters around T_s.
    for &gait in Gait::ALL {
        let mut p = planner();
        let v = p.max_speed(gait);
        let cmd = walk(0.7 * v, 0.2 * v, 0.1, gait);
        let mut prev: Option<GaitOutput> = None;
        for k in 0..3000u32 {
            let dt = 0.01 + 0.003 * f64::from(k % 7) / 6.0 - 0.0015;
            let o = p.step(&cmd, dt);
            let down = o.stance.iter().filter(|&&s| s).count();
            assert!(
                down >= gait.min_feet_down(),
                "{gait}: {down} feet down at step {k}"
            );
            if let Some(a) = prev {
                for i in 0..LEGS {
                    for j in (i + 1)..LEGS {
                        if a.stance[i] && a.stance[j] && o.stance[i] && o.stance[j] {
                            let (da, db) = (
                                (a.feet[i] - a.feet[j]).norm(),
                                (o.feet[i] - o.feet[j]).norm(),
                            );
                            assert!((da - db).abs() < 1e-9, "{gait}: slip at step {k}");
                        }
                    }
                }
            }
            prev = Some(o);
        }
        assert!(p.is_walking());
    }
}
