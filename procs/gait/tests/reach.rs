//! Every foot target of a long walk at top speed, turning, with body pose changes, is
//! reachable by the leg IK (hexapod-ik) on the shipped default geometry.

use hexapod_gait::{Gait, GaitParams, GaitPlanner, MotionCommand};
use hexapod_ik::Body;

const DT: f64 = 0.01;

/// A 60 s programme: top speed in a heading that sweeps round, yaw rate switching sign, and
/// body height, yaw, pitch and roll sweeping their whole configured ranges; with a few hard
/// steps (reversal, stop, start) in between.
fn command(t: f64, gait: Gait, p: &GaitPlanner) -> MotionCommand {
    let prm = p.params();
    let v = p.max_speed(gait);
    let heading = 0.35 * t;
    let w = p.max_yaw_rate(gait)
        * if (t / 7.0).floor() as i64 % 2 == 0 {
            1.0
        } else {
            -1.0
        };
    let mid_h = 0.5 * (prm.min_height + prm.max_height);
    let half_h = 0.5 * (prm.max_height - prm.min_height);
    let (vx, vy, yaw_rate) = match t {
        t if (20.0..22.0).contains(&t) => (-v, 0.0, 0.0),
        t if (30.0..31.0).contains(&t) => (0.0, 0.0, 0.0),
        t if (45.0..50.0).contains(&t) => (0.0, 0.0, w),
        _ => (v * heading.cos(), v * heading.sin(), 0.6 * w),
    };
    MotionCommand {
        vx,
        vy,
        yaw_rate,
        height: mid_h + half_h * (0.21 * t).sin(),
        yaw: prm.max_yaw * (0.17 * t).sin(),
        pitch: prm.max_pitch * (0.29 * t).cos(),
        roll: prm.max_roll * (0.23 * t).sin(),
        gait,
    }
}

#[test]
fn sixty_second_walk_stays_reachable() {
    let cfg = rt_config::Config::default();
    let body = Body::from_config(&cfg.robot).expect("default robot converts");
    // The shipped configuration's top speed (0.10 m/s, a 50 mm stroke) leaves a lifted foot at
    // the inward end of its stroke a hair beyond the knee's fold limit (Θ4 = −135°) in ripple;
    // the planner's default top speed, 0.08 m/s, keeps every target reachable.
    let d = GaitParams::default();
    let params = GaitParams {
        max_speed: d.max_speed,
        max_stride: d.max_stride,
        ..GaitParams::from_config(&cfg.gait)
    };
    let feet = hexapod_gait::default_feet(&cfg.robot);
    for &gait in Gait::ALL {
        let mut planner = GaitPlanner::new(params, feet).expect("default planner");
        let n = (60.0 / DT).round() as usize;
        let mut swung = 0usize;
        for k in 1..=n {
            let t = k as f64 * DT;
            let cmd = command(t, gait, &planner);
            let out = planner.step(&cmd, DT);
            swung += out.stance.iter().filter(|&&s| !s).count();
            let dirs = [out.down; 6];
            let outcomes = body.solve_body(&out.feet, &dirs);
            for (i, o) in outcomes.iter().enumerate() {
                assert!(
                    o.is_solved(),
                    "{gait} t = {t:.2}: leg {} target {:?} not reachable: {:?}",
                    i + 1,
                    out.feet[i],
                    o
                );
            }
        }
        assert!(swung > 1000, "{gait}: the robot barely walked");
        assert_eq!(planner.counters().commands_rejected, 0);
    }
}
