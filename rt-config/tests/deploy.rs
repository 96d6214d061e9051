//! `deploy/hexapod.toml`, the configuration of the thesis robot, is valid and says what the
//! README's "On the robot" section and the systemd unit rely on (`tests/tests/doctor.rs`
//! runs `hexapod config check` on it).

use std::path::Path;

use rt_config::{Config, EchoMode};

fn robot() -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/hexapod.toml");
    Config::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn the_bus_has_the_uart_and_cpu_3_to_itself() {
    let c = robot();
    assert_eq!(
        c.bus.port.as_deref(),
        Some(Path::new("/dev/hexapod-bus")),
        "the udev rule's symlink"
    );
    assert_eq!(c.bus.baud, 1_000_000);
    assert_eq!(c.bus.echo, EchoMode::Echo, "the 1-wire adapter echoes");
    let bus = c.rt_for("bus");
    assert_eq!(bus.cpus, vec![3], "isolcpus=3");
    assert_eq!(bus.priority, Some(80));
    assert!(bus.mlockall);
    for name in ["ik", "gait", "teleop", "supervisor"] {
        let s = c.rt_for(name);
        assert!(!s.cpus.contains(&3), "{name} must stay off the bus's CPU");
    }
    // The unit's LimitRTPRIO=90 covers every priority of the set (the simulator is not run
    // with a port).
    let highest = c
        .launch
        .processes
        .iter()
        .filter(|p| p.name != "servo-sim")
        .filter_map(|p| c.rt_for(&p.name).priority)
        .max();
    assert!(highest.is_some_and(|p| p <= 90), "{highest:?}");
}

/// Issue 25, defect 1: what a robot on a network needs, the web process's connection limits
/// below the unit's `LimitNOFILE`.
#[test]
fn the_robot_bounds_its_connections_below_the_units_open_file_limit() {
    let c = robot();
    let unit = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/hexapod.service"),
    )
    .unwrap();
    let nofile: u32 = unit
        .lines()
        .find_map(|l| l.trim().strip_prefix("LimitNOFILE="))
        .expect("deploy/hexapod.service sets LimitNOFILE")
        .trim()
        .parse()
        .unwrap();
    assert!(nofile >= 4096, "{nofile}");
    assert!(c.web.header_timeout_ms <= 10_000);
    assert!(c.web.max_connections_per_peer < c.web.max_connections);
    // Room for iceoryx2, the port, the trace and a recording (a few hundred descriptors).
    assert!(c.web.max_connections + c.foxglove.max_clients + 512 <= nofile);
}
