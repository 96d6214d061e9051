//! Gait planner (hexapod-gait): one planner step for all six legs.
//!
//! Goal (issue 2): under 2 µs per step. The planner walks and turns with a changing body pose
//! on the shipped default geometry and parameters, warmed up to steady walking first; each
//! iteration is one 10 ms step (phase, twist ramp, stance and swing laws of all six legs,
//! body pose, odometry).
//!
//! Two passes: criterion (mean per step with its confidence interval), then a percentile
//! table of the same steps (median, p99, p99.9, max; each sample a batch of 4 steps divided by
//! 4) with the ratio to the 2 µs goal.

use std::hint::black_box;
use std::time::Duration;

use criterion::Criterion;
use hexapod_benches::{bench_mode, per_call, timer_cost, verdict, Machine, Table, Unit};
use hexapod_gait::{Gait, GaitParams, GaitPlanner, MotionCommand};

const DT: f64 = 0.01;
/// Goal of one planner step (issue 2), ns.
const GOAL_NS: f64 = 2_000.0;

fn planner(gait: Gait) -> (GaitPlanner, [MotionCommand; 2]) {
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
    for gait in [Gait::Tripod, Gait::Wave] {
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

/// The percentile pass over the same steps.
fn tables() {
    let machine = Machine::start();
    let samples = if bench_mode() { 50_000 } else { 500 };
    let mut t = Table::new("gait planner step, six legs, walking and turning", Unit::Ns);
    let mut rows = Vec::new();
    for gait in [Gait::Tripod, Gait::Wave] {
        let (mut p, cmds) = planner(gait);
        let mut k = 0usize;
        let s = per_call(4, samples, || {
            k = k.wrapping_add(1);
            p.step(black_box(&cmds[k & 1]), black_box(DT))
        });
        t.row(format!("step, {gait}"), s);
        rows.push((gait, s));
    }
    t.row(
        "timer: Instant::now() pair (once per batch)",
        timer_cost(samples),
    );
    for (gait, s) in &rows {
        t.ratio_to(format!("{gait} step / 2 µs goal"), *s, GOAL_NS);
    }
    for (gait, s) in &rows {
        if let Some(s) = s {
            t.note(format!(
                "goal (issue 2) {gait}: a step under 2 µs at p99: {:.0} ns, {}",
                s.p99,
                verdict(s.p99 < GOAL_NS)
            ));
        }
    }
    t.note(format!(
        "{samples} samples per row, each a batch of 4 steps divided by 4"
    ))
    .note(machine.line());
    t.print();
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

fn main() {
    group::benches();
    Criterion::default().configure_from_args().final_summary();
    tables();
}
