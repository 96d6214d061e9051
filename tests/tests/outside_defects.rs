//! Issue 25 ("Defects found from outside"), the defects that need the real process set:
//!
//! - defect 2: `hexapod config check` refuses what a process refuses at its start (gait's
//!   turn limit), and so does `hexapod run`, before launching anything; port clashes between
//!   the set's servers are configuration errors; a launch that fails on a process's own
//!   set-up ends with that process's reason on its last line.
//! - defect 4: a process that misses three heartbeats (the bus, stopped by SIGSTOP) is shown
//!   `stale` in `hexapod status --json` and in the table, and so are the bus's statistics,
//!   while the supervisor has not acted yet.
//! - defect 8: a second set on a web or Foxglove port that is taken fails naming the port.
//!
//! Every set runs on its own instance, ports and runtime directory (`hexapod_tests::System`)
//! and is stopped by PID when the test ends; a port held by the test is its own listener.

use std::net::TcpListener;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hexapod_tests::{free_port, process, System};

const EXE: &str = env!("CARGO_BIN_EXE_hexapod-under-test");

/// `hexapod <args>` with a private runtime directory; (exit success, stdout, stderr).
fn hexapod(args: &[&str], runtime: &std::path::Path) -> (bool, String, String) {
    let out = Command::new(EXE)
        .args(args)
        .env("XDG_RUNTIME_DIR", runtime)
        .stdin(Stdio::null())
        .output()
        .expect("run hexapod");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn config_check_and_run_refuse_what_gait_refuses_at_start() {
    let dir = tempfile::tempdir().unwrap();
    for (n, speed) in ["2.0", "1e308"].iter().enumerate() {
        let file = dir.path().join(format!("fast-{n}.toml"));
        std::fs::write(&file, format!("[gait]\nmax_speed_mps = {speed}\n")).unwrap();
        let f = file.to_str().unwrap();
        let (ok, _, err) = hexapod(&["config", "check", f], dir.path());
        assert!(!ok, "config check accepted max_speed_mps = {speed}");
        assert!(
            err.contains(&format!("{f}:2:17: gait.max_speed_mps")) && err.contains("exceeds a_m/2"),
            "{err}"
        );
        // `run` refuses it before launching anything (no process is started).
        let t = Instant::now();
        let (ok, _, err) = hexapod(
            &[
                "run",
                "--instance",
                &hexapod_tests::unique_name("fast"),
                "--config",
                f,
            ],
            dir.path(),
        );
        assert!(!ok);
        let last = err.lines().last().unwrap_or("");
        assert!(
            last.contains("gait.max_speed_mps"),
            "last line: {last}\n{err}"
        );
        assert!(!err.contains("started"), "a process was launched:\n{err}");
        eprintln!(
            "run refused max_speed_mps = {speed} in {:?}: {last}",
            t.elapsed()
        );
    }
}

#[test]
fn config_check_refuses_a_port_clash() {
    let dir = tempfile::tempdir().unwrap();
    for (text, key) in [
        ("[web]\nport = 7878\n", "web.port"),
        ("[foxglove]\nport = 8080\n", "foxglove.port"),
    ] {
        let file = dir.path().join("clash.toml");
        std::fs::write(&file, text).unwrap();
        let (ok, _, err) = hexapod(&["config", "check", file.to_str().unwrap()], dir.path());
        assert!(!ok, "config check accepted {text:?}");
        assert!(err.contains(key) && err.contains("two servers"), "{err}");
    }
}

/// Starts a set whose web (or Foxglove) port the test holds; expects the launch to fail
/// with a last line that names the port and the process's own reason.
fn fails_on_a_taken_port(which: &str) {
    let held = TcpListener::bind("127.0.0.1:0").unwrap();
    let taken = held.local_addr().unwrap().port();
    let ports = match which {
        "web" => (free_port(), taken, free_port()),
        _ => (free_port(), free_port(), taken),
    };
    let mut sys = System::start_with_ports(EXE, "taken-port", ports, "", &["--duration", "20"]);
    let exit = sys
        .wait_exit(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("the set did not fail:\n{}", sys.log_text()));
    assert!(!exit.success());
    let log = sys.log_text();
    let last = log
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("");
    eprintln!("{which} port {taken} taken: {last}");
    assert!(
        last.contains("launch failed: web: exit status 1:")
            && last.contains(&format!("port {taken} is in use")),
        "last line: {last}\n{log}"
    );
    drop(held);
}

#[test]
fn a_taken_web_port_fails_the_launch_naming_the_port() {
    fails_on_a_taken_port("web");
}

#[test]
fn a_taken_foxglove_port_fails_the_launch_naming_the_port() {
    fails_on_a_taken_port("foxglove");
}

#[test]
fn a_stopped_bus_is_shown_stale_before_the_supervisor_acts() {
    // A longer heartbeat timeout than the built-in 1 s, so that the stale state is seen well
    // before the supervisor acts, even on a loaded machine.
    let sys = System::start_with(
        EXE,
        "stale",
        "[launch]\nheartbeat_timeout_ms = 3000\n",
        &["--demo", "square"],
    );
    let up = sys
        .wait_all_ready(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("the process set did not come up:\n{}", sys.log_text()));
    std::thread::sleep(Duration::from_secs(1));
    let bus = process(&up, "bus").unwrap();
    assert_eq!(bus["stale"], false, "{bus}");
    let pid = u32::try_from(bus["pid"].as_u64().unwrap()).unwrap();
    assert!(hexapod_tests::signal(pid, "STOP"));
    let t0 = Instant::now();
    let mut seen = None;
    while t0.elapsed() < Duration::from_millis(2500) {
        if let Some(s) = hexapod_tests::status(&sys) {
            let b = process(&s, "bus").unwrap();
            if b["stale"] == true && s["bus"]["stale"] == true {
                seen = Some((t0.elapsed(), s.clone()));
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let table = sys.command(&["status", "--instance", &sys.instance]);
    hexapod_tests::signal(pid, "CONT");
    let (after, s) = seen
        .unwrap_or_else(|| panic!("the stopped bus was never shown stale:\n{}", sys.log_text()));
    let b = process(&s, "bus").unwrap();
    eprintln!(
        "bus SIGSTOPped: stale in status after {after:?} (heartbeat age {} ms, statistics {} ms old)",
        b["heartbeat_age_ms"], s["bus"]["age_ms"]
    );
    // Before the supervisor acts: same PID, no restart.
    assert_eq!(b["pid"].as_u64(), Some(u64::from(pid)));
    assert_eq!(b["restarts"], 0);
    assert!(after < Duration::from_millis(2500));
    let table = String::from_utf8_lossy(&table.stdout);
    let row = table
        .lines()
        .find(|l| l.starts_with("bus "))
        .unwrap_or_else(|| panic!("no bus row:\n{table}"));
    assert!(row.contains("stale"), "{table}");
    assert!(table.contains("(stale: no statistics for"), "{table}");
    // The bus goes on after SIGCONT; no other process noticed.
    let end = Instant::now() + Duration::from_secs(5);
    let mut fresh = false;
    while Instant::now() < end && !fresh {
        std::thread::sleep(Duration::from_millis(100));
        fresh = hexapod_tests::status(&sys).is_some_and(|s| {
            process(&s, "bus").unwrap()["stale"] == false && s["bus"]["stale"] == false
        });
    }
    assert!(
        fresh,
        "the bus did not come back after SIGCONT:\n{}",
        sys.log_text()
    );
}
