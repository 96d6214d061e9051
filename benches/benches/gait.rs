//! Gait planner (hexapod-gait): one planner step for all six legs.
//!
//! Goal (issue 2): under 2 µs per step. The planner walks and turns with a changing body pose
//! on the shipped default geometry and parameters, warmed up to steady walking first; each
//! iteration is one 10 ms step (phase, twist ramp, stance and swing laws of all six legs,
//! body pose, odometry).

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_main, Criterion};
use hexapod_gait::{GaitKind, GaitParams, GaitPlanner, MotionCommand};

const DT: f64 = 0.01;

fn planner(gait: GaitKind) -> (GaitPlanner, [MotionCommand; 2]) {
    let cfg = rt_config::Config::default();
    let params = GaitParams::from_config(&cfg.gait);
    let feet = hexapod_gait::default_feet(&cfg.robot);
    let mut p = GaitPlanner::new(params, feet).expect("default geometry is valid");
    let h = cfg.robot.standing_height_m;
    // Two commands, alternated every step, so that the landing targets keep moving and the
    // pose trackers keep working (the worse case for the swing quintics).
    let a = MotionCommand {
        vx: 0.06,
        vy: 0.01,
        yaw_rate: 0.2,
        height: h,
        yaw: 0.05,
        pitch: 0.03,
        roll: -0.02,
        gait,
    };
    let b = MotionCommand {
        vx: 0.058,
        yaw_rate: 0.21,
        pitch: 0.035,
        ..a
    };
    for _ in 0..500 {
        p.step(&a, DT);
    }
    (p, [a, b])
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("gait");
    for gait in [GaitKind::Tripod, GaitKind::Wave] {
        let (mut p, cmds) = planner(gait);
        let mut k = 0usize;
        g.bench_function(format!("step_six_legs_{gait}_walk_turn"), |bch| {
            bch.iter(|| {
                k = k.wrapping_add(1);
                black_box(p.step(black_box(&cmds[k & 1]), black_box(DT)))
            })
        });
    }
    g.finish();
}

// `criterion_group!` generates an undocumented `pub fn`.
#[allow(missing_docs)]
mod group {
    use super::{bench, Criterion, Duration};
    use criterion::criterion_group;

    criterion_group! {
        name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
        targets = bench
    }
}
use group::benches;
criterion_main!(benches);
