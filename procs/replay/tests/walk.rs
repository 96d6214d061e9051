//! `hexapod sim walk` in virtual time: the robot's body walks, its feet slide on ice, it stands up from
//! lying, and the same walk gives the same figures.

use hexapod_replay::walk::{command_line, walk, WalkReport, WalkSpec, COMMAND_PERIOD_US};
use rt_config::Config;

fn tripod(vx: f64, seconds: f64) -> WalkSpec {
    WalkSpec {
        vx,
        seconds,
        ..WalkSpec::default()
    }
}

/// The walk and the body's x from the first command to the end.
fn walk_x(cfg: &Config, spec: &WalkSpec) -> (WalkReport, f64) {
    let mut x0 = None;
    let mut x1 = 0.0;
    let r = walk(cfg, spec, |s, _| {
        if s.t_us >= s.t0_us {
            let x = s.truth.body.translation.vector.x;
            x0.get_or_insert(x);
            x1 = x;
        }
    })
    .unwrap();
    (r, x1 - x0.unwrap_or(0.0))
}

#[test]
fn a_ten_second_tripod_walk_at_5_cm_per_s_moves_the_body_half_a_metre() {
    let cfg = Config::default();
    let (r, dx) = walk_x(&cfg, &tripod(0.05, 10.0));
    eprintln!("dx {dx:.4} m; {r:?}");
    assert!(!r.fell, "{:?}", r.fall_reason);
    assert!(r.divergence.is_none(), "{:?}", r.divergence);
    assert_eq!(r.protection_trips, 0);
    // Issue 21 asks 0.5 m ± 5 % (with the built-in K_P 64).
    assert!(
        (dx - 0.5).abs() <= 0.025,
        "walked {dx:.4} m, not 0.5 m ± 5 %"
    );
    // Straight: no turn, little sideways drift.
    assert!(r.true_velocity[1].abs() < 0.002, "{:?}", r.true_velocity);
}

#[test]
fn on_ice_the_feet_slide() {
    let mut cfg = Config::default();
    let (dry, dx_dry) = walk_x(&cfg, &tripod(0.05, 4.0));
    cfg.sim.ground.friction = 0.05;
    let (ice, dx_ice) = walk_x(&cfg, &tripod(0.05, 4.0));
    eprintln!(
        "dry {dx_dry:.4} m, slip {:?} path {:?}; ice {dx_ice:.4} m, slip {:?} path {:?}",
        dry.slip_per_step_mm,
        dry.slip_path_per_step_mm,
        ice.slip_per_step_mm,
        ice.slip_path_per_step_mm
    );
    // The feet slide several times as far on ice, and along a path many times as long. The
    // body still makes most of its way at this walking pace: a steady walk needs little
    // traction once the legs do not fight one another (docs/NOTES.md, "The robot's body").
    assert!(ice.slip_per_step_mm[0] > 4.0 * dry.slip_per_step_mm[0].max(0.5));
    // Dry, a pressed foot holds: issue 21's goal, at most 2 mm a stance.
    assert!(dry.slip_per_step_mm[1] <= 2.0, "{:?}", dry.slip_per_step_mm);
    assert!(ice.slip_path_per_step_mm[0] > 5.0 * dry.slip_path_per_step_mm[0].max(0.5));
    assert!(ice.peak_current_max_a > dry.peak_current_max_a);
}

/// A tripod at `speed` forward for `walk_s`, then told to stop and stand for `stand_s`: the
/// walk, and the time of the stop command (µs from the first command).
fn walk_then_stop(walk_s: f64, stand_s: f64, speed: f64) -> (WalkSpec, u64) {
    let stop_us = (walk_s * 1e6) as u64;
    let end_us = stop_us + (stand_s * 1e6) as u64;
    let height = Config::default().robot.standing_height_m;
    let mut log = String::new();
    let mut t = 0;
    while t < end_us {
        let vx = if t < stop_us { speed } else { 0.0 };
        let command = WalkSpec {
            vx,
            ..WalkSpec::default()
        };
        let seq = t / COMMAND_PERIOD_US + 1;
        log.push_str(&format!("{t} {}\n", command_line(seq, &command, height)));
        t += COMMAND_PERIOD_US;
    }
    let spec = WalkSpec {
        seconds: walk_s + stand_s,
        input: Some(log),
        ..WalkSpec::default()
    };
    (spec, stop_us)
}

/// How far the body moves on from the stop command to the end of the walk, m.
fn stopping_distance(cfg: &Config, spec: &WalkSpec, stop_us: u64) -> f64 {
    let mut x_stop = None;
    let mut x_end = 0.0;
    let r = walk(cfg, spec, |s, _| {
        if s.t_us >= s.t0_us + stop_us {
            let x = s.truth.body.translation.vector.x;
            x_stop.get_or_insert(x);
            x_end = x;
        }
    })
    .unwrap();
    assert!(!r.fell, "{:?}", r.fall_reason);
    assert_eq!(r.protection_trips, 0);
    x_end - x_stop.unwrap()
}

#[test]
fn on_ice_the_body_slides_on_when_it_is_told_to_stop() {
    // At a steady speed nothing resists the body (no drag), so on ice it keeps its pace while
    // its feet slide (the test above). What friction 0.05 cannot give is acceleration: at most
    // 0.05 g = 0.49 m/s² for the whole robot, against the gait's a_m = 1.5 m/s². Told to stop
    // from its top speed, the gait brakes the body within v²/2a_m = 2.1 mm; on ice the ground
    // can stop it no sooner than within v²/(2 · 0.49 m/s²) = 6.5 mm, and meanwhile its true
    // velocity is well above the commanded zero.
    let top = Config::default().gait.max_speed_mps;
    let (spec, stop_us) = walk_then_stop(2.0, 1.0, top);
    let mut cfg = Config::default();
    let dry = stopping_distance(&cfg, &spec, stop_us);
    cfg.sim.ground.friction = 0.05;
    let ice = stopping_distance(&cfg, &spec, stop_us);
    eprintln!(
        "after the stop command the body moved on {:.1} mm on dry ground, {:.1} mm on ice",
        dry * 1e3,
        ice * 1e3
    );
    assert!(dry < 0.005, "dry ground: {:.1} mm to stop", dry * 1e3);
    assert!(
        ice > 2.0 * dry,
        "ice {:.1} mm against dry {:.1} mm",
        ice * 1e3,
        dry * 1e3
    );
}

#[test]
fn lying_on_its_belly_the_robot_stands_up_without_a_trip() {
    let cfg = Config::default();
    let spec = WalkSpec {
        seconds: 1.0,
        lying: true,
        ..WalkSpec::default()
    };
    let mut first_z = None;
    let r = walk(&cfg, &spec, |s, _| {
        first_z.get_or_insert(s.truth.body.translation.vector.z);
    })
    .unwrap();
    let lying_z = first_z.unwrap();
    // Lying: the body box (4 cm) on the ground; standing: S0 near the standing height.
    assert!(lying_z < 0.025, "{lying_z}");
    assert!(
        (r.start_height_m - cfg.robot.standing_height_m).abs() < 0.008,
        "stood at {}",
        r.start_height_m
    );
    assert_eq!(r.protection_trips, 0, "peak {} A", r.settle_peak_current_a);
    assert!(r.settle_peak_current_a < 2.5);
    assert!(!r.fell);
}

#[test]
fn the_same_walk_gives_the_same_figures() {
    let cfg = Config::default();
    let spec = WalkSpec {
        vx: 0.03,
        vy: 0.01,
        yaw_rate: 0.1,
        seconds: 1.5,
        ..WalkSpec::default()
    };
    let strip = |mut r: WalkReport| {
        r.wall_s = 0.0;
        r.real_time_factor = 0.0;
        r.cpu_us_per_sim_ms = 0.0;
        format!("{r:?}")
    };
    let a = strip(walk(&cfg, &spec, |_, _| {}).unwrap());
    let b = strip(walk(&cfg, &spec, |_, _| {}).unwrap());
    assert_eq!(a, b);
}

#[test]
fn bad_arguments_name_themselves_and_a_bodiless_configuration_is_refused() {
    let cfg = Config::default();
    let e = walk(
        &cfg,
        &WalkSpec {
            vx: f64::NAN,
            ..WalkSpec::default()
        },
        |_, _| {},
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("--vx:"), "{e}");
    let e = walk(
        &cfg,
        &WalkSpec {
            seconds: -1.0,
            ..WalkSpec::default()
        },
        |_, _| {},
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("--seconds:"), "{e}");
    let mut no_body = Config::default();
    no_body.sim.physics = false;
    let e = walk(&no_body, &WalkSpec::default(), |_, _| {}).unwrap_err();
    assert!(e.to_string().contains("physics = false"), "{e}");
}
