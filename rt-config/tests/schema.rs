//! Defaults, round trip, joint mapping.

use rt_config::{Config, JointConfig, COUNTS_PER_REV};
use shm_types::Gait;

#[test]
fn defaults_parse_and_validate() {
    let c = Config::default();
    c.validate().expect("defaults are valid");
    assert_eq!(c.robot.legs.len(), 6);
    assert_eq!(c.robot.leg.a4, 0.075);
    assert_eq!(c.gait.period_s, 0.010);
    assert_eq!(c.gait.accel_max_mps2, 1.5);
    assert_eq!(c.gait.default_gait, Gait::Tripod);
    assert_eq!(c.bus.baud, 1_000_000);
    assert_eq!(c.bus.port, None);
    assert_eq!(c.safety.teleop_watchdog_ms, 250);
    assert_eq!(c.teleop.max_line_bytes, 1024);
    assert!(c.teleop.listen.is_loopback());
    // The launch entries inherit [rt.process.<name>].
    assert_eq!(c.launch.process("bus").unwrap().rt.priority, Some(80));
    assert_eq!(c.rt_for("bus").priority, Some(80));
    // The simulator stands in for hardware: above the bus.
    assert_eq!(c.rt_for("servo-sim").priority, Some(85));
    assert!(c.servo_sim.host_response_timeout_us > c.bus.response_timeout_us);
}

#[test]
fn default_servo_ids_follow_leg_and_joint() {
    let c = Config::default();
    let ids = c.robot.servo_ids();
    for (i, id) in ids.iter().enumerate() {
        let (n, j) = (i / 5 + 1, i % 5 + 1);
        assert_eq!(usize::from(*id), 5 * (n - 1) + j);
    }
}

#[test]
fn joints_in_bus_order_go_leg_by_leg_joint_by_joint() {
    let c = Config::default();
    let joints: Vec<_> = c.robot.joints_in_bus_order().collect();
    assert_eq!(joints.len(), 30);
    for (i, j) in joints.iter().enumerate() {
        assert_eq!(Some(j), c.robot.joint(i / 5, i % 5), "joint {i}");
    }
}

#[test]
fn default_legs_go_around_the_body_so_tripods_alternate() {
    let c = Config::default();
    // Angle of each mount around the body centre increases leg by leg (counter-clockwise),
    // so legs 1,3,5 and 2,4,6 alternate around the body.
    let ang: Vec<f64> = c
        .robot
        .legs
        .iter()
        .map(|l| {
            l.mount_y_m
                .atan2(l.mount_x_m)
                .rem_euclid(std::f64::consts::TAU)
        })
        .collect();
    for w in ang.windows(2) {
        assert!(w[1] > w[0], "{ang:?}");
    }
    // Each leg points outward: the mount yaw is within 50 deg of the mount's bearing.
    for l in &c.robot.legs {
        let bearing = l.mount_y_m.atan2(l.mount_x_m).to_degrees();
        let diff = (l.mount_yaw_deg - bearing + 540.0).rem_euclid(360.0) - 180.0;
        assert!(
            diff.abs() < 50.0,
            "{}: yaw {} bearing {bearing}",
            l.name,
            l.mount_yaw_deg
        );
    }
}

#[test]
fn default_foot_points_are_inside_the_workspace() {
    let c = Config::default();
    let l = c.robot.default_reach_m();
    let (lo, hi) = (
        c.robot.leg.a4 - c.robot.leg.a3,
        c.robot.leg.a3 + c.robot.leg.a4,
    );
    assert!(l > lo + 0.03 && l < hi - 0.03, "reach {l}");
    let feet = c.robot.default_foot_points();
    // Front-left foot: mount (0.09, 0.05) + 0.13 m at 45 deg, 0.070 m down.
    let s = 0.13 * std::f64::consts::FRAC_1_SQRT_2;
    assert!((feet[0][0] - (0.09 + s)).abs() < 1e-12);
    assert!((feet[0][1] - (0.05 + s)).abs() < 1e-12);
    assert!((feet[0][2] + 0.070).abs() < 1e-12);
}

#[test]
fn to_toml_round_trips() {
    let c = Config::default();
    let text = c.to_toml_string();
    let back = Config::from_toml_str(&text, "round-trip").expect("parses back");
    assert_eq!(back, c);

    // Non-default values survive too, including a launch entry's own rt override and options.
    let mut m = Config::default();
    m.bus.port = Some("/dev/ttyAMA0".into());
    m.bus.trace = Some("x.trace".into());
    m.teleop.token = Some("0123456789abcdef".into());
    m.robot.legs[3].joints[2].direction = -1;
    m.robot.legs[3].joints[2].offset_deg = -7.25;
    m.gait.default_gait = Gait::Wave;
    m.launch.processes[1].rt.cpus = vec![1];
    m.launch.processes[1].command = Some("/usr/local/bin/hexapod".into());
    m.validate().expect("still valid");
    let text = m.to_toml_string();
    let back = Config::from_toml_str(&text, "round-trip").expect("parses back");
    assert_eq!(back, m);
    assert!(text.contains("[rt.process.bus]"));
}

#[test]
fn shown_file_keeps_rt_inheritance() {
    // A saved `config show` whose [rt.process.bus] is edited afterwards still drives the
    // bus entry: launch entries equal to their inherited settings are written without `rt`.
    let text = Config::default().to_toml_string();
    let edited = text.replacen(
        "[rt.process.bus]\npriority = 80",
        "[rt.process.bus]\npriority = 60",
        1,
    );
    assert_ne!(edited, text);
    let c = Config::from_toml_str(&edited, "edited").unwrap();
    assert_eq!(c.launch.process("bus").unwrap().rt.priority, Some(60));
}

#[test]
fn partial_file_merges_over_defaults() {
    let c =
        Config::from_toml_str("[teleop]\nport = 9000\n[rt]\nenabled = false\n", "partial").unwrap();
    assert_eq!(c.teleop.port, 9000);
    assert_eq!(c.teleop.max_line_bytes, 1024);
    assert_eq!(c.robot, Config::default().robot);
    assert!(c.rt_for("bus").is_empty());
}

fn joint() -> JointConfig {
    JointConfig {
        servo_id: 1,
        direction: 1,
        offset_deg: 0.0,
        min_deg: 45.0,
        max_deg: 315.0,
    }
}

#[test]
fn zero_angle_is_the_servo_centre() {
    let j = joint();
    let c = j.theta_to_counts(0.0);
    assert_eq!(c.counts, 24248);
    assert!(!c.clamped && !c.non_finite);
    assert_eq!(j.counts_to_theta(24248), 0.0);
}

#[test]
fn limits_map_to_the_thesis_counts() {
    let j = joint();
    let (lo, hi) = j.theta_limits_rad();
    assert!((lo + 135f64.to_radians()).abs() < 1e-12);
    assert!((hi - 135f64.to_radians()).abs() < 1e-12);
    assert_eq!(
        j.theta_to_counts(lo),
        rt_config::JointCounts {
            counts: 6062,
            clamped: false,
            non_finite: false
        }
    );
    assert_eq!(j.theta_to_counts(hi).counts, 42434);
    assert!(!j.theta_to_counts(hi).clamped);
    let past = j.theta_to_counts(hi + 0.01);
    assert_eq!(past.counts, 42434);
    assert!(past.clamped);
    let below = j.theta_to_counts(-4.0);
    assert_eq!(below.counts, 6062);
    assert!(below.clamped);
    assert_eq!(j.count_limits(), (6062, 42434));
}

#[test]
fn non_finite_angles_give_the_centre_and_are_flagged() {
    let mut j = joint();
    j.min_deg = 100.0;
    j.max_deg = 200.0;
    for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let c = j.theta_to_counts(x);
        assert!(c.clamped && c.non_finite);
        let (lo, hi) = j.count_limits();
        assert!(c.counts >= lo && c.counts <= hi);
        let deg = f64::from(c.counts) * 360.0 / COUNTS_PER_REV;
        assert!((deg - 150.0).abs() < 0.01, "{deg}");
    }
}

#[test]
fn direction_and_offset_apply() {
    let mut j = joint();
    j.direction = -1;
    j.offset_deg = 10.0;
    // servo angle = 180 - 30 + 10 = 160 deg
    let c = j.theta_to_counts(30f64.to_radians());
    let expect = (160.0 * COUNTS_PER_REV / 360.0f64).round() as u16;
    assert_eq!(c.counts, expect);
    let back = j.counts_to_theta(c.counts);
    assert!((back - 30f64.to_radians()).abs() < 360f64.to_radians() / COUNTS_PER_REV);
    // Limits: servo 45..315 -> theta = -(angle - 190) -> [-125, 145] deg.
    let (lo, hi) = j.theta_limits_rad();
    assert!((lo.to_degrees() + 125.0).abs() < 1e-9);
    assert!((hi.to_degrees() - 145.0).abs() < 1e-9);
}

#[test]
fn counts_stay_within_limits_for_any_input() {
    let mut j = joint();
    j.min_deg = 45.3;
    j.max_deg = 314.9;
    let (lo, hi) = j.count_limits();
    assert!(f64::from(lo) * 360.0 / COUNTS_PER_REV >= 45.3);
    assert!(f64::from(hi) * 360.0 / COUNTS_PER_REV <= 314.9);
    let mut x = -10.0;
    while x < 10.0 {
        let c = j.theta_to_counts(x);
        assert!(c.counts >= lo && c.counts <= hi);
        x += 0.001;
    }
}
