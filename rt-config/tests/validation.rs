//! Every validation rule is caught, names the right key, and says where.

use std::path::{Path, PathBuf};

use rt_config::{Config, ConfigError, Source};

/// Parses `text`, expects an error naming `key` (in `keys()` and in the message).
fn expect_key(text: &str, key: &str) -> ConfigError {
    let e = Config::from_toml_str(text, "test.toml").expect_err("must be rejected");
    assert!(
        e.keys().contains(&key),
        "expected key {key}, got {:?}: {e}",
        e.keys()
    );
    let msg = e.to_string();
    assert!(msg.contains(key) && msg.starts_with("test.toml"), "{msg}");
    e
}

/// Modifies the defaults, writes them out, and expects the loader to reject them by `key`
/// with the line of that key in the written text.
fn expect_mod(f: impl FnOnce(&mut Config), key: &str) {
    let mut c = Config::default();
    f(&mut c);
    let e = c.validate().expect_err("validate must reject");
    assert!(
        e.keys().contains(&key),
        "validate: expected {key}, got {:?}",
        e.keys()
    );
    let text = c.to_toml_string();
    let e = expect_key(&text, key);
    if let ConfigError::Invalid { issues, .. } = &e {
        let issue = issues.iter().find(|i| i.key == key).unwrap();
        assert!(issue.location.is_some(), "{key} has no location: {e}");
    }
}

#[test]
fn link_lengths_must_be_positive() {
    let e = expect_key("[robot.leg]\na3 = -0.01\n", "robot.leg.a3");
    assert!(
        e.to_string()
            .contains("test.toml:2:6: robot.leg.a3: link length must be positive"),
        "{e}"
    );
    // A bad link is reported once, not echoed by the reach checks that depend on it.
    assert_eq!(e.keys(), vec!["robot.leg.a3"]);
    expect_key("[robot.leg]\nd2 = 0.0\n", "robot.leg.d2");
    expect_key("[robot.leg]\na5 = nan\n", "robot.leg.a5");
}

#[test]
fn servo_ids_unique_and_in_range() {
    expect_mod(
        |c| c.robot.legs[2].joints[4].servo_id = 1,
        "robot.legs[2].joints[4].servo_id",
    );
    expect_mod(
        |c| c.robot.legs[5].joints[0].servo_id = 254,
        "robot.legs[5].joints[0].servo_id",
    );
    let mut c = Config::default();
    c.robot.legs[2].joints[4].servo_id = 1;
    let msg = c.validate().unwrap_err().to_string();
    assert!(
        msg.contains("used twice (also by robot.legs[0].joints[0])"),
        "{msg}"
    );
}

#[test]
fn servo_limits_within_45_315_and_ordered() {
    expect_mod(
        |c| c.robot.legs[2].joints[4].min_deg = 30.0,
        "robot.legs[2].joints[4].min_deg",
    );
    expect_mod(
        |c| c.robot.legs[0].joints[1].max_deg = 320.0,
        "robot.legs[0].joints[1].max_deg",
    );
    expect_mod(
        |c| {
            c.robot.legs[1].joints[2].min_deg = 200.0;
            c.robot.legs[1].joints[2].max_deg = 200.0;
        },
        "robot.legs[1].joints[2].min_deg",
    );
    expect_mod(
        |c| c.robot.legs[1].joints[2].offset_deg = 140.0,
        "robot.legs[1].joints[2].offset_deg",
    );
}

#[test]
fn direction_is_plus_or_minus_one() {
    expect_mod(
        |c| c.robot.legs[4].joints[3].direction = 0,
        "robot.legs[4].joints[3].direction",
    );
    expect_mod(
        |c| c.robot.legs[4].joints[3].direction = 2,
        "robot.legs[4].joints[3].direction",
    );
}

#[test]
fn non_finite_values_are_rejected() {
    expect_mod(
        |c| c.robot.legs[1].mount_x_m = f64::INFINITY,
        "robot.legs[1].mount_x_m",
    );
    expect_mod(|c| c.gait.step_time_s = f64::NAN, "gait.step_time_s");
    expect_key(
        "[servo_sim]\nload_torque_nm = -inf\n",
        "servo_sim.load_torque_nm",
    );
}

#[test]
fn servo_gains_must_be_finite_and_not_negative() {
    expect_mod(|c| c.bus.gains.kv = Some(-0.1), "bus.gains.kv");
    expect_mod(
        |c| c.bus.gains.accel_limit_radps2 = Some(f32::NAN),
        "bus.gains.accel_limit_radps2",
    );
    expect_key(
        "[bus.gains]
kp = -1.0
",
        "bus.gains.kp",
    );
    expect_key(
        "[bus.gains]
k_p = 4.0
",
        "bus.gains.k_p",
    );
    // A file's keys merge over the built-in (tuned) settings; the thesis's gains back.
    let c = Config::from_toml_str(
        "[bus.gains]
kp = 4.0
ki = 0.0001
kd = 0.01
ka = 0.0
",
        "test.toml",
    )
    .unwrap();
    assert_eq!((c.bus.gains.kp, c.bus.gains.ka), (Some(4.0), Some(0.0)));
    assert_eq!(
        c.bus.gains.kv,
        Some(0.73),
        "a key left out keeps the default"
    );
}

#[test]
fn built_in_servo_gains_are_the_tuned_ones() {
    let g = Config::default().bus.gains;
    let all: Vec<_> = g.entries().iter().map(|(k, _, v)| (*k, *v)).collect();
    assert_eq!(
        all,
        [
            ("kp", Some(64.0)),
            ("ki", Some(20.0)),
            ("kd", Some(0.02)),
            ("kv", Some(0.73)),
            ("kf", Some(0.09)),
            ("ka", Some(0.018)),
            ("speed_limit_radps", Some(7.0)),
            ("accel_limit_radps2", Some(150.0)),
        ]
    );
    assert_eq!(Config::default().gait.lift_time_s, 0.25);
}

#[test]
fn unknown_keys_are_errors_with_line_and_column() {
    let e = expect_key("[bus]\nbaud = 9600\nbogus = 1\n", "bus.bogus");
    let msg = e.to_string();
    assert!(
        msg.starts_with("test.toml:3:1: bus.bogus: unknown field `bogus`"),
        "{msg}"
    );
    expect_key("[robot]\n[robot.leg]\nd6 = 0.1\n", "robot.leg.d6");
    expect_key("[nonsense]\nx = 1\n", "nonsense");
}

#[test]
fn type_and_shape_errors_name_the_key() {
    let e = expect_key("[robot.leg]\nd1 = \"x\"\n", "robot.leg.d1");
    assert!(e.to_string().contains("test.toml:2:6:"), "{e}");
    expect_key("[robot.legs.0]\n", "robot.legs");
    let e = expect_key(
        "[[robot.legs]]\nname = \"x\"\nmount_x_m = 0.0\nmount_y_m = 0.0\nmount_yaw_deg = 0.0\njoints = []\n",
        "robot.legs[0].joints",
    );
    assert!(
        e.to_string().contains("expected an array of length 5"),
        "{e}"
    );
    expect_key("[teleop]\nport = 70000\n", "teleop.port");
    expect_key("[gait]\ndefault_gait = \"gallop\"\n", "gait.default_gait");
}

#[test]
fn a_seventh_leg_or_a_sixth_joint_is_rejected_not_ignored() {
    // Issue 13, defect 8: serde reads a `[T; 6]` from the first six entries; the rest used
    // to be dropped without a word.
    let mut v: toml::Table = toml::from_str(&Config::default().to_toml_string()).unwrap();
    let legs = v["robot"]["legs"].as_array().unwrap().clone();
    let mut seven = legs.clone();
    seven.push(legs[5].clone());
    v["robot"].as_table_mut().unwrap()["legs"] = toml::Value::Array(seven);
    let e = expect_key(&toml::to_string(&v).unwrap(), "robot.legs");
    assert!(e.to_string().contains("7 entries"), "{e}");

    let mut v: toml::Table = toml::from_str(&Config::default().to_toml_string()).unwrap();
    let legs = v["robot"]["legs"].as_array_mut().unwrap();
    let joints = legs[3]["joints"].as_array_mut().unwrap();
    joints.push(joints[4].clone());
    let e = expect_key(&toml::to_string(&v).unwrap(), "robot.legs[3].joints");
    assert!(e.to_string().contains("exactly 5 joints"), "{e}");
}

#[test]
fn syntax_errors_keep_line_and_column() {
    let e = Config::from_toml_str("# c\n[gait\nx = 1\n", "bad.toml").unwrap_err();
    match &e {
        ConfigError::Parse {
            location: Some(loc),
            ..
        } => assert_eq!(loc.line, 2),
        other => panic!("{other:?}"),
    }
    assert!(e.to_string().starts_with("bad.toml:2:"), "{e}");
}

#[test]
fn gait_timing_rules() {
    expect_key("[gait]\nperiod_s = 0.0\n", "gait.period_s");
    expect_key("[gait]\nperiod_s = -0.01\n", "gait.period_s");
    expect_key("[gait]\nlift_time_s = 0.6\n", "gait.lift_time_s");
    // Lift plus placement exceed the tripod swing T/2 = 0.5 s.
    expect_key("[gait]\nlift_time_s = 0.3\n", "gait.lift_time_s");
    assert!(Config::from_toml_str("[gait]\nlift_time_s = 0.25\n", "t").is_ok());
    // The compute step must be shorter than the lift time (0.25 s by default).
    expect_key("[gait]\nperiod_s = 0.25\n", "gait.period_s");
    expect_key(
        "[gait]\nlift_time_s = 0.15\nperiod_s = 0.2\n",
        "gait.period_s",
    );
    expect_key("[gait]\naccel_max_mps2 = 0.0\n", "gait.accel_max_mps2");
    expect_key(
        "[gait]\nmax_yaw_rate_radps = -1.0\n",
        "gait.max_yaw_rate_radps",
    );
    expect_key("[gait]\nmax_roll_deg = 60.0\n", "gait.max_roll_deg");
    expect_key(
        "[gait]\nmin_height_m = 0.08\nmax_height_m = 0.06\n",
        "gait.min_height_m",
    );
    expect_key("[gait]\nmin_height_m = 0.08\n", "robot.standing_height_m");
    expect_key("[gait]\nmax_height_m = 0.25\n", "gait.max_height_m");
    expect_key("[gait]\nlift_height_m = 0.05\n", "gait.lift_height_m");
}

#[test]
fn unreachable_default_stance_is_rejected() {
    let e = expect_key("[robot]\nstance_radius_m = 0.3\n", "robot.stance_radius_m");
    assert!(e.to_string().contains("unreachable"), "{e}");
}

#[test]
fn bus_rules() {
    expect_key("[bus]\nbaud = 1234\n", "bus.baud");
    expect_key(
        "[bus]\ninter_frame_gap_us = 100\n",
        "bus.inter_frame_gap_us",
    );
    expect_key("[bus]\nwrite_busy_us = 4000\n", "bus.write_busy_us");
    expect_key("[bus]\nother_busy_us = 1000\n", "bus.other_busy_us");
    expect_key(
        "[bus]\nresponse_timeout_us = 100\n",
        "bus.response_timeout_us",
    );
    expect_key("[bus]\nreads_per_cycle = 31\n", "bus.reads_per_cycle");
    expect_key("[bus]\noffline_after = 0\n", "bus.offline_after");
    expect_key("[bus]\nprobe_every = 0\n", "bus.probe_every");
    let c = Config::from_toml_str(
        "[bus]\noffline_after = 5\nprobe_every = 50\nenable_check_every = 0\n",
        "t",
    )
    .unwrap();
    assert_eq!(
        (
            c.bus.offline_after,
            c.bus.probe_every,
            c.bus.enable_check_every
        ),
        (5, 50, 0)
    );
    expect_key("[bus]\necho = \"sometimes\"\n", "bus.echo");
    expect_key("[bus]\nprotocol = \"fast\"\n", "bus.protocol");
    for (text, want) in [
        ("auto", rt_config::BusProtocol::Auto),
        ("thesis", rt_config::BusProtocol::Thesis),
        ("sync", rt_config::BusProtocol::Sync),
    ] {
        let c = Config::from_toml_str(&format!("[bus]\nprotocol = \"{text}\"\n"), "t").unwrap();
        assert_eq!(c.bus.protocol, want);
        assert_eq!(want.as_str(), text);
    }
    assert_eq!(Config::default().bus.protocol, rt_config::BusProtocol::Auto);
    assert_eq!(Config::default().bus.sync_read_every, 1);
    expect_key("[servo_sim]\nservo_count = 20\n", "servo_sim.servo_count");
    // With a real port the simulator's size does not matter.
    assert!(Config::from_toml_str(
        "[bus]\nport = \"/dev/ttyAMA0\"\n[servo_sim]\nservo_count = 20\n",
        "t"
    )
    .is_ok());
    expect_key("[servo_sim]\nservo_count = 0\n", "servo_sim.servo_count");
}

#[test]
fn non_loopback_teleop_needs_a_token() {
    let e = expect_key("[teleop]\nlisten = \"0.0.0.0\"\n", "teleop.listen");
    assert!(e.to_string().contains("token"), "{e}");
    expect_key("[teleop]\nlisten = \"192.0.2.1\"\n", "teleop.listen");
    let ok = Config::from_toml_str(
        "[teleop]\nlisten = \"0.0.0.0\"\ntoken = \"correct horse battery\"\n",
        "t",
    );
    assert!(ok.is_ok());
    assert!(Config::from_toml_str("[teleop]\nlisten = \"::1\"\n", "t").is_ok());
    expect_key("[teleop]\ntoken = \"short\"\n", "teleop.token");
    expect_key("[teleop]\nmax_line_bytes = 16\n", "teleop.max_line_bytes");
    expect_key("[teleop]\nmax_lines_per_s = 0\n", "teleop.max_lines_per_s");
}

#[test]
fn safety_rules() {
    expect_key("[safety]\nmotors_off_ms = 50\n", "safety.motors_off_ms");
    expect_key("[safety]\njoint_hold_ms = 5\n", "safety.joint_hold_ms");
    expect_key(
        "[safety]\nteleop_watchdog_ms = 0\n",
        "safety.teleop_watchdog_ms",
    );
}

#[test]
fn rt_and_launch_rules() {
    expect_key(
        "[rt.process.bus]\npriority = 0\n",
        "rt.process.bus.priority",
    );
    expect_key(
        "[rt.process.bus]\npriority = 100\n",
        "rt.process.bus.priority",
    );
    expect_key(
        "[rt.process.bus]\ncpus = [1, 1]\n",
        "rt.process.bus.cpus[1]",
    );
    let e = expect_key("[rt.process.bsu]\npriority = 50\n", "rt.process.bsu");
    assert!(e.to_string().contains("no process named \"bsu\""), "{e}");
    expect_mod(
        |c| c.launch.processes[1].rt.priority = Some(120),
        "launch.processes[1].rt.priority",
    );
    expect_mod(
        |c| c.launch.processes[2].name = "bus".into(),
        "launch.processes[2].name",
    );
    expect_mod(
        |c| c.launch.processes[2].name = "two words".into(),
        "launch.processes[2].name",
    );
    expect_mod(
        |c| c.launch.processes[0].restart.backoff_max_ms = 1,
        "launch.processes[0].restart.backoff_max_ms",
    );
    expect_mod(
        |c| c.launch.processes[0].ready_timeout_ms = 0,
        "launch.processes[0].ready_timeout_ms",
    );
    expect_key(
        "[[launch.processes]]\nname = \"bus\"\norder = 1\nready_timeout_ms = 5\n\
         restart = { kind = \"sometimes\", backoff_initial_ms = 1, backoff_max_ms = 2, max_restarts_per_minute = 1 }\n",
        "launch.processes[0].restart.kind",
    );
}

#[test]
fn all_problems_are_reported_at_once() {
    let e = Config::from_toml_str(
        "[teleop]\nlisten = \"0.0.0.0\"\n[bus]\nbaud = 1234\n[robot.leg]\na3 = -0.01\n",
        "many.toml",
    )
    .unwrap_err();
    let keys = e.keys();
    for k in ["teleop.listen", "bus.baud", "robot.leg.a3"] {
        assert!(keys.contains(&k), "{keys:?}");
    }
    let msg = e.to_string();
    assert!(msg.contains("many.toml:2:10: teleop.listen"), "{msg}");
    assert!(msg.contains("many.toml:4:8: bus.baud"), "{msg}");
    assert_eq!(msg.lines().count(), e.issues().len());
}

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!("rt-config-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
    fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn search_order() {
    let d = TempDir::new("order");
    let explicit = d.write("explicit.toml", "[teleop]\nport = 1001\n");
    let env = d.write("env.toml", "[teleop]\nport = 1002\n");
    let cwd = d.0.join("cwd");
    std::fs::create_dir_all(&cwd).unwrap();
    let empty = d.0.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::write(cwd.join(rt_config::LOCAL_FILE), "[teleop]\nport = 1003\n").unwrap();

    let (c, s) = Config::resolve_with(Some(&explicit), Some(env.clone().into()), &cwd).unwrap();
    assert_eq!(
        (c.teleop.port, s),
        (1001, Source::Explicit(explicit.clone()))
    );
    let (c, s) = Config::resolve_with(None, Some(env.clone().into()), &cwd).unwrap();
    assert_eq!((c.teleop.port, s), (1002, Source::Env(env.clone())));
    let (c, s) = Config::resolve_with(None, None, &cwd).unwrap();
    assert_eq!(
        (c.teleop.port, s),
        (1003, Source::WorkingDir(cwd.join(rt_config::LOCAL_FILE)))
    );
    // An empty variable counts as unset.
    let (c, s) = Config::resolve_with(None, Some("".into()), &empty).unwrap();
    assert_eq!((c.teleop.port, s), (7878, Source::BuiltIn));
    // A variable naming a missing file is an error, not a fall-through to the defaults.
    let missing = d.0.join("missing.toml");
    let e = Config::resolve_with(None, Some(missing.into()), &cwd).unwrap_err();
    assert!(matches!(e, ConfigError::Io { .. }));
    assert!(e.to_string().contains("HEXAPOD_CONFIG"), "{e}");
}

#[test]
fn cli_check_and_show() {
    let d = TempDir::new("cli");
    let good = d.write("good.toml", "[teleop]\nport = 9000\n");
    let bad = d.write("bad.toml", "[bus]\nbaud = 1234\n");
    assert_eq!(
        rt_config::cli::check(&good).unwrap(),
        format!("ok: {}", good.display())
    );
    let e = rt_config::cli::check(&bad).unwrap_err();
    assert!(
        e.to_string()
            .starts_with(&format!("{}:2:8: bus.baud:", bad.display())),
        "{e}"
    );
    assert!(rt_config::cli::check(Path::new("/nonexistent/x.toml")).is_err());
    let (text, source) = rt_config::cli::show(Some(&good)).unwrap();
    assert_eq!(source, Source::Explicit(good.clone()));
    let shown = Config::from_toml_str(&text, "shown").unwrap();
    assert_eq!(shown.teleop.port, 9000);
}

#[test]
fn servo_sim_faults_are_checked_by_key() {
    expect_key(
        "[servo_sim.faults]\nbyte_error_rate = 1.5\n",
        "servo_sim.faults.byte_error_rate",
    );
    expect_key(
        "[servo_sim.faults]\nservo_down = [{ id = 31, at_s = 1.0, for_s = 1.0 }]\n",
        "servo_sim.faults.servo_down[0].id",
    );
    expect_key(
        "[servo_sim.faults]\nstuck = [{ at_s = 1.0, for_s = 0.0 }]\n",
        "servo_sim.faults.stuck[0].for_s",
    );
    let c = Config::from_toml_str(
        "[servo_sim.faults]\nseed = 4\ndrop_rate = 0.001\nbrownout = [{ at_s = 3.0 }]\n",
        "test.toml",
    )
    .unwrap();
    assert_eq!(c.servo_sim.faults.brownout[0].at_s, 3.0);
    assert!(!Config::default().servo_sim.faults.any());
}

/// Parses `text`, expects an error naming `key` whose message holds `reason`.
fn expect_reason(text: &str, key: &str, reason: &str) {
    let e = expect_key(text, key);
    let msg = e.to_string();
    assert!(msg.contains(reason), "{key}: expected {reason:?} in {msg}");
}

// Issue 25, defect 3: every safety-relevant duration has an upper bound, with its reason.

#[test]
fn the_teleop_watchdog_has_an_upper_bound() {
    expect_reason(
        "[safety]\nteleop_watchdog_ms = 4294967295\n",
        "safety.teleop_watchdog_ms",
        "must start to stop within 1 s",
    );
    expect_key(
        "[safety]\nteleop_watchdog_ms = 1001\n",
        "safety.teleop_watchdog_ms",
    );
    assert!(Config::from_toml_str("[safety]\nteleop_watchdog_ms = 1000\n", "t").is_ok());
}

#[test]
fn the_joint_hold_has_an_upper_bound() {
    expect_reason(
        "[safety]\njoint_hold_ms = 501\nmotors_off_ms = 3000\n",
        "safety.joint_hold_ms",
        "before the supervisor acts",
    );
    assert!(Config::from_toml_str("[safety]\njoint_hold_ms = 500\n", "t").is_ok());
}

#[test]
fn motors_off_has_an_upper_bound() {
    expect_reason(
        "[safety]\nmotors_off_ms = 4294967295\n",
        "safety.motors_off_ms",
        "no controller behind it",
    );
    assert!(Config::from_toml_str("[safety]\nmotors_off_ms = 10000\n", "t").is_ok());
}

#[test]
fn the_heartbeat_timeout_is_bounded_both_ways() {
    expect_reason(
        "[launch]\nheartbeat_timeout_ms = 4294967295\n",
        "launch.heartbeat_timeout_ms",
        "replaced within 5 s",
    );
    expect_reason(
        "[launch]\nheartbeat_timeout_ms = 250\n",
        "launch.heartbeat_timeout_ms",
        "three missed heartbeats",
    );
    assert!(Config::from_toml_str("[launch]\nheartbeat_timeout_ms = 5000\n", "t").is_ok());
    assert!(Config::from_toml_str("[launch]\nheartbeat_timeout_ms = 400\n", "t").is_ok());
}

#[test]
fn the_stop_and_ready_timeouts_have_upper_bounds() {
    expect_reason(
        "[launch]\nstop_timeout_ms = 3001\n",
        "launch.stop_timeout_ms",
        "TimeoutStopSec=20",
    );
    expect_mod(
        |c| c.launch.processes[3].ready_timeout_ms = 30_001,
        "launch.processes[3].ready_timeout_ms",
    );
}

#[test]
fn the_hello_timeout_has_an_upper_bound() {
    expect_reason(
        "[teleop]\nhello_timeout_ms = 60000\n",
        "teleop.hello_timeout_ms",
        "must not hold the teleop server",
    );
}

// Issue 25, defect 1: the connection limits are configuration, validated.

#[test]
fn web_connection_limits_are_checked() {
    expect_key("[web]\nheader_timeout_ms = 0\n", "web.header_timeout_ms");
    expect_key(
        "[web]\nheader_timeout_ms = 600000\n",
        "web.header_timeout_ms",
    );
    expect_key("[web]\nmax_connections = 0\n", "web.max_connections");
    expect_key("[web]\nmax_connections = 100000\n", "web.max_connections");
    expect_key(
        "[web]\nmax_connections = 8\nmax_connections_per_peer = 9\n",
        "web.max_connections_per_peer",
    );
    expect_key("[web]\nws_idle_timeout_ms = 10\n", "web.ws_idle_timeout_ms");
    expect_key("[foxglove]\nmax_clients = 0\n", "foxglove.max_clients");
    expect_key(
        "[foxglove]\nhandshake_timeout_ms = 0\n",
        "foxglove.handshake_timeout_ms",
    );
}

// Issue 25, defect 2: servers of the set that would ask for one port.

#[test]
fn port_clashes_between_the_servers_are_errors() {
    expect_reason(
        "[web]\nport = 7878\n",
        "web.port",
        "port 7878 on 127.0.0.1 is also teleop.port",
    );
    expect_reason(
        "[foxglove]\nport = 8080\n",
        "foxglove.port",
        "is also web.port",
    );
    // The wildcard takes the port on every address of its family.
    expect_key(
        "[web]\nlisten = \"0.0.0.0\"\ntoken = \"a-long-token\"\nport = 8765\n",
        "foxglove.port",
    );
    // Different addresses, port 0, or a disabled Foxglove server: no clash.
    assert!(Config::from_toml_str("[web]\nlisten = \"127.0.0.2\"\nport = 7878\n", "t").is_ok());
    assert!(Config::from_toml_str(
        "[web]\nport = 0\n[teleop]\nport = 0\n[foxglove]\nport = 0\n",
        "t"
    )
    .is_ok());
    assert!(Config::from_toml_str("[foxglove]\nenabled = false\nport = 8080\n", "t").is_ok());
}

// Issue 25, defect 8.

#[test]
fn a_duplicate_key_is_named() {
    let e = Config::from_toml_str("[teleop]\nport = 9000\nport = 9001\n", "dup.toml")
        .expect_err("a duplicate key is an error");
    let msg = e.to_string();
    assert!(msg.contains("teleop.port"), "{msg}");
    assert!(msg.starts_with("dup.toml:3:"), "{msg}");
    assert_eq!(e.keys(), vec!["teleop.port"]);
    let e = Config::from_toml_str("port = 1\nport = 2\n", "dup.toml").unwrap_err();
    assert!(e.to_string().contains("duplicate key `port`"), "{e}");
}

#[test]
fn an_out_of_range_priority_is_reported_once_with_its_line() {
    let e = expect_key(
        "[rt.process.bus]\npriority = 100\n",
        "rt.process.bus.priority",
    );
    assert_eq!(e.keys(), vec!["rt.process.bus.priority"], "{e}");
    assert!(e.to_string().contains("test.toml:2:"), "{e}");
}
