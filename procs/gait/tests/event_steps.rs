//! The gait node steps whenever a changed command arrives, at any time, and periodically
//! between: the planner then gets steps of every length from microseconds to the period. The
//! stance acceleration limit and the continuity of the feet must hold exactly as with the
//! fixed period.

use hexapod_gait::GaitNode;
use proptest::prelude::*;
use shm_types::{Gait, Motion, Stamp, TeleopCommand, LEGS};

const MS: u64 = 1_000_000;

fn command(t_ns: u64, vx: f64, vy: f64) -> TeleopCommand {
    TeleopCommand {
        stamp: Stamp {
            seq: 1,
            input_time_ns: t_ns,
            publish_time_ns: t_ns,
        },
        motion: Motion {
            vx,
            vy,
            ..Motion::stand(0.07)
        },
        gait: Gait::Tripod.code(),
        ..TeleopCommand::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Commands with random speeds at random times (0.05 to 40 ms apart) for 3 s, the node's
    /// own ticks between them: the body's velocity never changes faster than a_m, and no foot
    /// jumps.
    #[test]
    fn commands_at_any_time_keep_the_acceleration_limit_and_continuity(
        gaps_us in proptest::collection::vec(50u64..40_000, 200),
        speeds in proptest::collection::vec((-0.06f64..0.06, -0.03f64..0.03), 200),
    ) {
        let cfg = rt_config::Config::default();
        let a_m = cfg.gait.accel_max_mps2;
        let max_speed = cfg.gait.max_speed_mps;
        let mut node = GaitNode::new(&cfg).unwrap();
        let mut t = 0u64;
        let mut last = node.on_tick(0);
        let mut last_t = 0u64;
        let mut commands = gaps_us.iter().zip(&speeds);
        let mut next_cmd = 0u64;
        let mut steps = 0;
        while t < 3_000 * MS {
            // The next event: a command or the node's own tick, whichever comes first.
            let (now, out) = if next_cmd <= node.next_tick_ns() {
                let Some((gap, &(vx, vy))) = commands.next() else { break };
                t = next_cmd;
                next_cmd = t + gap * 1000;
                match node.on_command(t, &command(t, vx, vy)) {
                    Some(out) => (t, out),
                    None => continue,
                }
            } else {
                t = node.next_tick_ns();
                (t, node.on_tick(t))
            };
            let dt = (now - last_t) as f64 / 1e9;
            let dv = ((out.velocity.vx - last.velocity.vx).powi(2)
                + (out.velocity.vy - last.velocity.vy).powi(2))
            .sqrt();
            prop_assert!(dv <= a_m * dt + 1e-9, "Δv {dv} in {dt} s: over a_m");
            let speed = out.velocity.vx.hypot(out.velocity.vy);
            prop_assert!(speed <= max_speed + 1e-9, "speed {speed}");
            // A foot moves at most as fast as a swing can carry it.
            for leg in 0..LEGS {
                let d = (0..3)
                    .map(|k| (out.feet[leg][k] - last.feet[leg][k]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                // 2 m/s is a plausibility bound, not the swing's exact peak. A re-planned swing
                // may shift by tens of µm at a command (76 µm in 38 µs was seen): the slack is
                // 0.1 mm, below one servo count at the foot (0.088° × ~0.1 m ≈ 0.15 mm), so a
                // jump the servos could carry out still fails.
                prop_assert!(d <= 2.0 * dt + 1e-4, "leg {leg} moved {d} m in {dt} s");
            }
            prop_assert!(out.is_finite());
            last = out;
            last_t = now;
            steps += 1;
        }
        prop_assert!(steps > 300, "{steps} steps");
    }
}
