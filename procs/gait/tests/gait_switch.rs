//! Gait switches while walking (crate docs, "Starting, stopping, switching"): at random
//! times, speeds and turn rates, tripod ↔ ripple ↔ wave change without stopping, with at
//! every step at least three feet down (the new gait's minimum once the switch is done), no
//! stance foot slipping on the ground, continuous foot position and velocity, and the body
//! never slower than 80 % of what both gaits allow for the command.

use hexapod_gait::{BodyTwist, Gait, GaitOutput, GaitParams, GaitPlanner, MotionCommand, LEGS};
use proptest::prelude::*;

const DT: f64 = 0.01;

/// Walking time before a switch, s: two cycles of the slowest gait, so that the start-up's
/// reach limit (the first stance after standing) is over and the body walks at its steady
/// speed; the proptest adds up to one more cycle, so the switch comes at any phase.
const WARM_UP: f64 = 6.0;

fn planner() -> GaitPlanner {
    planner_with_lift(rt_config::Config::default().gait.lift_time_s)
}

/// The default planner with the lift time `lift_time_s`.
fn planner_with_lift(lift_time_s: f64) -> GaitPlanner {
    let mut cfg = rt_config::Config::default();
    cfg.gait.lift_time_s = lift_time_s;
    let feet = hexapod_gait::default_feet(&cfg.robot);
    GaitPlanner::new(GaitParams::from_config(&cfg.gait), feet).expect("default planner")
}

/// The thesis's lift time, s (the default before the tuned servo settings of issue 12).
const THESIS_LIFT_TIME_S: f64 = 0.15;

fn command(vx: f64, vy: f64, yaw_rate: f64, gait: Gait) -> MotionCommand {
    MotionCommand {
        vx,
        vy,
        yaw_rate,
        gait,
        ..MotionCommand::stand(rt_config::Config::default().robot.standing_height_m)
    }
}

/// The body twist a planner settles at under `cmd` (walking long enough for the ramp and the
/// reach guard of the first steps to be over).
fn steady_twist(cmd: &MotionCommand) -> BodyTwist {
    let mut p = planner();
    let mut out = p.step(cmd, DT);
    for _ in 0..1200 {
        out = p.step(cmd, DT);
    }
    out.body_velocity
}

/// A foot's position in the world (odometry frame), m, with the body level and unrotated.
fn world(o: &GaitOutput, leg: usize) -> [f64; 2] {
    let (s, c) = o.odometry.yaw.sin_cos();
    let f = o.feet[leg];
    [
        o.odometry.x + c * f.x - s * f.y,
        o.odometry.y + s * f.x + c * f.y,
    ]
}

/// Everything the checks need of one run.
struct Run {
    outs: Vec<GaitOutput>,
    /// Index of the first step of the switch.
    switch_at: usize,
}

/// Walks `before` seconds in `from`, then asks for `to` and walks `after` seconds more.
fn run(from: Gait, to: Gait, v: (f64, f64, f64), before: f64, after: f64) -> (Run, GaitPlanner) {
    run_with(planner(), from, to, v, before, after)
}

/// [`run`] with the planner `p`.
fn run_with(
    mut p: GaitPlanner,
    from: Gait,
    to: Gait,
    v: (f64, f64, f64),
    before: f64,
    after: f64,
) -> (Run, GaitPlanner) {
    let a = command(v.0, v.1, v.2, from);
    let b = command(v.0, v.1, v.2, to);
    let n0 = (before / DT).round() as usize;
    let n1 = (after / DT).round() as usize;
    let mut outs = Vec::with_capacity(n0 + n1);
    for _ in 0..n0 {
        outs.push(p.step(&a, DT));
    }
    for _ in 0..n1 {
        outs.push(p.step(&b, DT));
    }
    (
        Run {
            outs,
            switch_at: n0,
        },
        p,
    )
}

/// The checks of a switch; `Err` names the first step that fails.
fn check(r: &Run, from: Gait, to: Gait, v: (f64, f64, f64)) -> Result<(), String> {
    let ref_a = steady_twist(&command(v.0, v.1, v.2, from));
    let ref_b = steady_twist(&command(v.0, v.1, v.2, to));
    let ref_speed = ref_a.speed().min(ref_b.speed());
    let ref_yaw = ref_a.yaw_rate.abs().min(ref_b.yaw_rate.abs());
    let mut done = None;
    let mut last_v: [Option<[f64; 3]>; LEGS] = [None; LEGS];
    let mut max_foot_acc = 0.0f64;
    for k in r.switch_at..r.outs.len() {
        let (o0, o) = (&r.outs[k - 1], &r.outs[k]);
        let down = o.stance.iter().filter(|&&s| s).count();
        if down < 3 {
            return Err(format!("step {k}: {down} feet down"));
        }
        if o.gait == to && !o.flags.gait_transition && !o.flags.gait_switch_pending {
            done.get_or_insert(k);
        }
        if done.is_some() && down < to.min_feet_down() {
            return Err(format!(
                "step {k}: {down} feet down in {to} after the switch"
            ));
        }
        if !o.walking {
            return Err(format!("step {k}: stopped"));
        }
        for (leg, lv) in last_v.iter_mut().enumerate() {
            // No slip: a foot down at both ends of a step stays put on the ground.
            if o0.stance[leg] && o.stance[leg] {
                let (w0, w1) = (world(o0, leg), world(o, leg));
                let slip = (w1[0] - w0[0]).hypot(w1[1] - w0[1]);
                if slip > 1e-9 {
                    return Err(format!("step {k}: leg {} slipped {slip} m", leg + 1));
                }
            }
            // Continuity: no jump in position, and the velocity changes boundedly.
            let d: [f64; 3] = core::array::from_fn(|i| (o.feet[leg][i] - o0.feet[leg][i]) / DT);
            let speed = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if speed > 0.5 {
                return Err(format!("step {k}: leg {} moved at {speed} m/s", leg + 1));
            }
            if let Some(pv) = *lv {
                let dv = ((d[0] - pv[0]).powi(2) + (d[1] - pv[1]).powi(2) + (d[2] - pv[2]).powi(2))
                    .sqrt();
                max_foot_acc = max_foot_acc.max(dv / DT);
            }
            *lv = Some(d);
        }
        // Speed: never below 80 % of what both gaits allow.
        let bv = o.body_velocity;
        if bv.speed() < 0.8 * ref_speed - 1e-9 {
            return Err(format!(
                "step {k}: speed {} below 80 % of {ref_speed}",
                bv.speed()
            ));
        }
        if bv.yaw_rate.abs() < 0.8 * ref_yaw - 1e-9 {
            return Err(format!(
                "step {k}: yaw rate {} below 80 % of {ref_yaw}",
                bv.yaw_rate
            ));
        }
    }
    // Foot accelerations stay those of normal stepping (the swing quintics and lifts).
    if max_foot_acc > foot_acc_max() {
        return Err(format!("foot acceleration {max_foot_acc} m/s²"));
    }
    let Some(done) = done else {
        return Err("the switch did not finish".into());
    };
    let t = (done - r.switch_at) as f64 * DT;
    let p = planner();
    // About a cycle: the longer cycle, the swings in the air and one more swing's worth of
    // waiting for a re-timing that fits, and the ramp.
    let bound = p.cycle_time(from).max(p.cycle_time(to)) + 2.0 * p.params().swing_time() + 0.5;
    if t > bound {
        return Err(format!("the switch took {t} s (bound {bound} s)"));
    }
    // In the end the body walks as the new gait alone would.
    let end = r.outs.last().unwrap().body_velocity;
    if (end.speed() - ref_b.speed()).abs() > 1e-6 || (end.yaw_rate - ref_b.yaw_rate).abs() > 1e-6 {
        return Err(format!("ends at {end:?}, not {ref_b:?}"));
    }
    Ok(())
}

/// Largest finite-difference foot acceleration, m/s², of steady walking in any gait at its
/// top speed while turning (the lift and placement of a swing dominate), with a quarter more
/// as margin: a switch may not need harder foot motion than plain walking, at the default
/// lift time or at the thesis's shorter one. (A switch re-times swings, and a swing shorter
/// than two lift times gets a shorter lift: with the default 0.25 s, which fills the tripod
/// swing, a switch reaches up to 1.5 times the foot acceleration of steady walking at 0.25 s,
/// 5.8 against 3.9 m/s², though less than a switch or steady walking at 0.15 s, 7.8 and
/// 7.8 m/s².)
fn foot_acc_max() -> f64 {
    static MAX: std::sync::OnceLock<f64> = std::sync::OnceLock::new();
    *MAX.get_or_init(|| {
        let mut worst = 0.0f64;
        let lifts = [planner().params().lift_time, THESIS_LIFT_TIME_S];
        for (&g, &lift) in Gait::ALL
            .iter()
            .flat_map(|g| lifts.iter().map(move |l| (g, l)))
        {
            let p = planner_with_lift(lift);
            let v = p.max_speed(g);
            let w = 0.3 * p.max_yaw_rate(g);
            let (r, _) = run_with(p, g, g, (v, 0.0, w), 3.0, 6.0);
            for k in r.switch_at + 1..r.outs.len() {
                for leg in 0..LEGS {
                    let a = (r.outs[k].feet[leg] - 2.0 * r.outs[k - 1].feet[leg]
                        + r.outs[k - 2].feet[leg])
                        / (DT * DT);
                    worst = worst.max(a.norm());
                }
            }
        }
        1.25 * worst
    })
}

#[test]
fn every_pair_switches_at_top_speed_without_stopping() {
    for &from in Gait::ALL {
        for &to in Gait::ALL {
            if from == to {
                continue;
            }
            let p = planner();
            let v = p.max_speed(from);
            let (r, p) = run(from, to, (v, 0.0, 0.0), WARM_UP, 12.0);
            if let Err(e) = check(&r, from, to, (v, 0.0, 0.0)) {
                panic!("{from} -> {to}: {e}");
            }
            assert_eq!(p.counters().gait_switch_stops, 0);
            assert_eq!(p.counters().gait_switches_walking, 1);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// Any pair of gaits, switched at a random time (phase of the old gait), at a random speed, heading and turn rate.
    #[test]
    fn switches_at_random_times_speeds_and_turn_rates(
        from in 0usize..3,
        other in 1usize..3,
        offset in 0.0f64..3.0,
        speed in 0.2f64..1.2,
        heading in -3.2f64..3.2,
        turn in -1.0f64..1.0,
    ) {
        let (from, to) = (Gait::ALL[from], Gait::ALL[(from + other) % 3]);
        let p = planner();
        let v = speed * p.max_speed(from).max(p.max_speed(to));
        let w = turn * p.max_yaw_rate(from).max(p.max_yaw_rate(to));
        let cmd = (v * heading.cos(), v * heading.sin(), w);
        let (r, p) = run(from, to, cmd, WARM_UP + offset, 12.0);
        if let Err(e) = check(&r, from, to, cmd) {
            return Err(TestCaseError::fail(format!("{from} -> {to}: {e}")));
        }
        prop_assert_eq!(p.counters().gait_switch_stops, 0);
    }
}
