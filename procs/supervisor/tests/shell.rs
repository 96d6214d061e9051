//! The shell with real processes: restart after SIGKILL, liveness from real heartbeats over
//! iceoryx2, make-before-break swap over the control socket, ordered stop on SIGTERM, no
//! process and no socket left behind.
//!
//! Children are plain programs (`sh -c 'exec sleep ...'`, ready when spawned) or this test
//! binary itself re-executed in a helper role (`--exact helper --ignored`, the role in
//! `SUP_TEST_ROLE`): a heartbeat publisher, a publisher that falls silent, or a whole
//! supervisor that the SIGTERM test signals. Every test uses its own instance name, so its
//! socket and iceoryx2 services are its own.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::atomic::{AtomicU32, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use hexapod_supervisor::control::{Client, ClientError, StatusReport};
use hexapod_supervisor::engine::Outcome;
use hexapod_supervisor::policy::{RestartKind, RestartPolicy};
use hexapod_supervisor::shell::{NoObserver, Supervisor, SupervisorError, SupervisorOptions};
use hexapod_supervisor::spec::{ProcessSpec, Program, Readiness};
use hexapod_supervisor::telemetry::{IceoryxTelemetry, NoTelemetry, Telemetry};

const ROLE: &str = "SUP_TEST_ROLE";
/// Upper bound of every wait: a hang fails the test instead of blocking CI. Not a timing
/// requirement; everything here normally takes well under a second.
const PATIENCE: Duration = Duration::from_secs(30);

fn unique_instance(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "st{}-{}-{tag}",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    )
}

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn policy() -> RestartPolicy {
    RestartPolicy {
        kind: RestartKind::Always,
        backoff_initial: ms(50),
        backoff_max: ms(500),
        max_restarts_per_minute: 10,
    }
}

/// `sh -c SCRIPT`, ready when spawned.
fn sh(name: &str, script: &str) -> ProcessSpec {
    ProcessSpec {
        name: name.into(),
        program: Program::Path("/bin/sh".into()),
        args: vec!["-c".into(), script.into()],
        hexapod_args: false,
        restart: policy(),
        ready_timeout: Duration::from_secs(10),
        readiness: Readiness::OnSpawn,
        liveness_timeout: None,
        stop_timeout: ms(300),
    }
}

/// This test binary in a helper role, ready on its first "ready" heartbeat.
fn helper_spec(name: &str, role: &str) -> (ProcessSpec, (String, String)) {
    let spec = ProcessSpec {
        name: name.into(),
        program: Program::Path(std::env::current_exe().expect("test binary")),
        args: [
            "--exact",
            "helper",
            "--ignored",
            "--quiet",
            "--test-threads=1",
        ]
        .map(String::from)
        .to_vec(),
        hexapod_args: false,
        restart: policy(),
        ready_timeout: Duration::from_secs(10),
        readiness: Readiness::Heartbeat,
        liveness_timeout: Some(ms(400)),
        stop_timeout: ms(1000),
    };
    (spec, (format!("SUP_TEST_ROLE_{name}"), role.into()))
}

fn options(instance: &str, specs: Vec<ProcessSpec>) -> SupervisorOptions {
    let mut o = SupervisorOptions::new(instance, specs);
    o.handle_signals = false;
    o.tick = ms(10);
    o.quiet_children = true;
    o
}

/// Runs a supervisor on its own thread (with the telemetry built there: iceoryx2 ports stay
/// on their thread). Returns its control path and the thread.
fn spawn_supervisor(
    opts: SupervisorOptions,
    iceoryx: bool,
) -> (PathBuf, thread::JoinHandle<Outcome>) {
    let sup = Supervisor::start(opts.clone()).expect("supervisor starts");
    let path = sup.control_path().to_owned();
    let t = thread::spawn(move || {
        let mut tel: Box<dyn Telemetry> = if iceoryx {
            let inst = shm_types::Instance::new(&opts.instance).expect("instance");
            Box::new(IceoryxTelemetry::open(&inst).expect("iceoryx2 telemetry"))
        } else {
            Box::new(NoTelemetry)
        };
        sup.run(tel.as_mut(), &mut NoObserver)
    });
    (path, t)
}

fn client(path: &Path) -> Client {
    Client::connect(path, PATIENCE).expect("connect")
}

/// Polls the status until `pred` holds.
fn wait_status(path: &Path, what: &str, pred: impl Fn(&StatusReport) -> bool) -> StatusReport {
    let start = Instant::now();
    let mut c = client(path);
    loop {
        let s = c.status().expect("status");
        if pred(&s) {
            return s;
        }
        assert!(
            start.elapsed() < PATIENCE,
            "gave up waiting for {what}: {s:#?}"
        );
        thread::sleep(ms(20));
    }
}

fn row<'a>(s: &'a StatusReport, name: &str) -> &'a hexapod_supervisor::control::ProcessReport {
    s.processes.iter().find(|p| p.name == name).expect("row")
}

fn all_up(s: &StatusReport) -> bool {
    s.phase == "up"
        && s.processes
            .iter()
            .all(|p| p.state == "ready" || p.state == "running")
}

fn pids(s: &StatusReport) -> Vec<u32> {
    s.processes.iter().filter_map(|p| p.pid).collect()
}

/// Whether a process with this PID exists (zombies included).
fn exists(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

fn sigkill(pid: u32) {
    let pid = rustix::process::Pid::from_raw(pid as i32).expect("pid");
    rustix::process::kill_process(pid, rustix::process::Signal::KILL).expect("kill");
}

fn wait_gone(pids: &[u32]) {
    let start = Instant::now();
    while pids.iter().any(|&p| exists(p)) {
        assert!(
            start.elapsed() < PATIENCE,
            "processes left behind: {pids:?}"
        );
        thread::sleep(ms(10));
    }
}

#[test]
fn restarts_a_killed_child_and_stops_cleanly() {
    let instance = unique_instance("restart");
    let specs = vec![
        sh("first", "exec sleep 60"),
        sh("second", "exec sleep 61"),
        // Ignores SIGTERM: the stop must escalate to SIGKILL.
        sh("stubborn", "trap '' TERM; exec sleep 62"),
    ];
    let (path, t) = spawn_supervisor(options(&instance, specs), false);
    let up = wait_status(&path, "launch", all_up);
    let victim = row(&up, "second").pid.unwrap();
    let others = [
        row(&up, "first").pid.unwrap(),
        row(&up, "stubborn").pid.unwrap(),
    ];

    sigkill(victim);
    let after = wait_status(&path, "restart", |s| {
        let r = row(s, "second");
        r.restarts == 1 && r.pid.is_some_and(|p| p != victim) && all_up(s)
    });
    let r = row(&after, "second");
    assert_eq!(r.last_exit.as_deref(), Some("killed by signal 9 (SIGKILL)"));
    // The others were not touched.
    assert_eq!(
        [
            row(&after, "first").pid.unwrap(),
            row(&after, "stubborn").pid.unwrap()
        ],
        others
    );
    assert_eq!(row(&after, "first").restarts, 0);

    let live = pids(&after);
    let stop = client(&path).stop().expect("stop");
    assert_eq!(stop.outcome, "stopped");
    assert_eq!(t.join().unwrap(), Outcome::Stopped);
    wait_gone(&live);
    assert!(!exists(victim));
    assert!(!path.exists(), "control socket removed");
}

#[test]
fn heartbeats_make_ready_and_silence_gets_killed() {
    let instance = unique_instance("beat");
    let (beating, env1) = helper_spec("beating", "beat");
    let (silent, env2) = helper_spec("silent", "silent");
    let mut opts = options(&instance, vec![beating, silent]);
    opts.env = vec![
        (env1.0.into(), env1.1.into()),
        (env2.0.into(), env2.1.into()),
    ];
    let (path, t) = spawn_supervisor(opts, true);
    // "silent" reports ready once and then stops beating: killed and restarted.
    let s = wait_status(&path, "silent restarted", |s| {
        row(s, "silent").restarts >= 1 && s.phase == "up"
    });
    let b = row(&s, "beating");
    assert_eq!(b.restarts, 0, "a beating process is left alone: {b:#?}");
    assert_eq!(b.reported.as_deref(), Some("ready"));
    assert!(b.heartbeat_hz.is_some_and(|hz| hz > 5.0), "{b:#?}");
    assert_eq!(b.errors, Some(0));
    let silent_row = row(&s, "silent");
    assert!(
        silent_row
            .message
            .as_deref()
            .is_some_and(|m| m.contains("heartbeat")),
        "{silent_row:#?}"
    );

    let live = pids(&s);
    client(&path).stop().expect("stop");
    assert_eq!(t.join().unwrap(), Outcome::Stopped);
    wait_gone(&live);
    // The iceoryx2 nodes of the helpers are gone with them.
    let prefix = format!("hexapod/{instance}/");
    let left: Vec<_> = shm_types::ipc::list_nodes::<shm_types::ipc::Ipc>()
        .expect("list nodes")
        .into_iter()
        .filter(|n| n.name.starts_with(&prefix))
        .collect();
    assert!(left.is_empty(), "nodes left: {left:?}");
}

#[test]
fn swap_is_make_before_break_over_the_control_socket() {
    let instance = unique_instance("swap");
    let specs = vec![sh("base", "exec sleep 60"), sh("teleop", "exec sleep 63")];
    let (path, t) = spawn_supervisor(options(&instance, specs), false);
    let up = wait_status(&path, "launch", all_up);
    let old = row(&up, "teleop").pid.unwrap();
    let base = row(&up, "base").pid.unwrap();

    // A new executable and new arguments.
    let report = client(&path)
        .swap(
            "teleop",
            Some("/bin/sh".into()),
            Some(vec!["-c".into(), "exec sleep 64".into()]),
        )
        .expect("swap");
    assert_eq!(report.old_pid, Some(old));
    assert_ne!(report.new_pid, old);
    // Answered only after the old instance is gone.
    assert!(!exists(old), "old instance still there after the swap");
    let s = client(&path).status().unwrap();
    assert_eq!(row(&s, "teleop").pid, Some(report.new_pid));
    assert_eq!(row(&s, "teleop").restarts, 0);
    assert_eq!(row(&s, "base").pid, Some(base));
    // The new instance runs the new command line. Read until it shows: the swap answers once
    // the new process has passed its exec, but the kernel fills /proc/PID/cmdline a moment
    // later (an empty read in that window failed a CI run), and `sh` then execs `sleep`.
    let cmdline_of_new = || {
        let raw = std::fs::read(format!("/proc/{}/cmdline", report.new_pid)).unwrap_or_default();
        String::from_utf8_lossy(&raw).replace('\0', " ")
    };
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut cmdline = cmdline_of_new();
    while !cmdline.contains("64") && Instant::now() < deadline {
        thread::sleep(ms(5));
        cmdline = cmdline_of_new();
    }
    assert!(
        cmdline.contains("64"),
        "new instance's command line: {cmdline:?}"
    );

    // A swap whose new instance cannot start keeps the running one.
    let mut c = client(&path);
    let err = c
        .swap("teleop", Some("/nonexistent/hexapod".into()), None)
        .unwrap_err();
    assert!(
        matches!(&err, ClientError::Refused(m) if m.contains("cannot start")),
        "{err}"
    );
    let err = c
        .swap("teleop", Some("relative/path".into()), None)
        .unwrap_err();
    assert!(
        matches!(&err, ClientError::Refused(m) if m.contains("absolute")),
        "{err}"
    );
    let err = c.swap("nosuch", None, None).unwrap_err();
    assert!(
        matches!(&err, ClientError::Refused(m) if m.contains("nosuch")),
        "{err}"
    );
    let s = c.status().unwrap();
    assert_eq!(row(&s, "teleop").pid, Some(report.new_pid));
    assert!(exists(report.new_pid));

    let live = pids(&s);
    c.stop().unwrap();
    assert_eq!(t.join().unwrap(), Outcome::Stopped);
    wait_gone(&live);
}

#[test]
fn control_socket_rejects_bad_lines_and_keeps_serving() {
    use std::io::{BufRead, BufReader, Write};
    let instance = unique_instance("ctl");
    let (path, t) = spawn_supervisor(options(&instance, vec![sh("only", "exec sleep 60")]), false);
    wait_status(&path, "launch", all_up);

    // Permissions: owner only.
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let meta = std::fs::metadata(&path).unwrap();
    assert_eq!(meta.permissions().mode() & 0o777, 0o600);
    let dir = std::fs::metadata(path.parent().unwrap()).unwrap();
    assert_eq!(dir.mode() & 0o777, 0o700);

    // A second supervisor of the same instance is refused.
    let second = Supervisor::start(options(&instance, vec![sh("only", "exec sleep 60")]));
    assert!(matches!(second, Err(SupervisorError::AlreadyRunning(_))));

    let stream = std::os::unix::net::UnixStream::connect(&path).unwrap();
    let mut w = stream.try_clone().unwrap();
    let mut r = BufReader::new(stream);
    let mut line = String::new();
    for bad in [
        "not json",
        r#"{"cmd":"reboot"}"#,
        r#"{"cmd":"status","x":1}"#,
    ] {
        writeln!(w, "{bad}").unwrap();
        line.clear();
        r.read_line(&mut line).unwrap();
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["ok"], false, "{bad} -> {line}");
        assert!(v["error"].as_str().unwrap().starts_with("bad request"));
    }
    writeln!(w, r#"{{"cmd":"status"}}"#).unwrap();
    line.clear();
    r.read_line(&mut line).unwrap();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(v["ok"], true);
    assert_eq!(v["status"]["instance"], instance.as_str());
    assert_eq!(v["status"]["processes"][0]["name"], "only");
    drop((w, r));

    let s = client(&path).status().unwrap();
    client(&path).stop().unwrap();
    t.join().unwrap();
    wait_gone(&pids(&s));
}

#[test]
fn failed_launch_stops_what_was_started() {
    let instance = unique_instance("fail");
    let specs = vec![
        sh("first", "exec sleep 60"),
        ProcessSpec {
            program: Program::Path("/nonexistent/binary".into()),
            ..sh("broken", "")
        },
        sh("never", "exec sleep 60"),
    ];
    let sup = Supervisor::start(options(&instance, specs)).unwrap();
    let path = sup.control_path().to_owned();
    let outcome = sup.run(&mut NoTelemetry, &mut NoObserver);
    match outcome {
        Outcome::LaunchFailed { name, reason } => {
            assert_eq!(name, "broken");
            assert!(reason.contains("cannot start"), "{reason}");
        }
        o => panic!("unexpected {o:?}"),
    }
    assert!(!path.exists());
}

/// Runs a supervisor in a separate process, signals it with SIGTERM, and checks that it
/// stops the set (SIGKILL for the child that ignores SIGTERM) and leaves nothing behind.
#[test]
fn sigterm_stops_a_supervisor_process_in_order() {
    let instance = unique_instance("term");
    let mut sup: Child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "helper",
            "--ignored",
            "--quiet",
            "--test-threads=1",
        ])
        .env(ROLE, "supervisor")
        .env("SUP_TEST_INSTANCE", &instance)
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("spawn supervisor process");
    let path = hexapod_supervisor::paths::control_socket_path(&instance).unwrap();
    let start = Instant::now();
    while !path.exists() {
        assert!(start.elapsed() < PATIENCE, "supervisor did not come up");
        thread::sleep(ms(10));
    }
    let up = wait_status(&path, "launch", all_up);
    assert_eq!(up.supervisor_pid, sup.id());
    let children = pids(&up);
    assert_eq!(children.len(), 3);

    let pid = rustix::process::Pid::from_raw(sup.id() as i32).unwrap();
    rustix::process::kill_process(pid, rustix::process::Signal::TERM).unwrap();
    let status = sup.wait().unwrap();
    assert!(status.success(), "supervisor exit: {status:?}");
    wait_gone(&children);
    assert!(!path.exists(), "control socket removed");
}

/// Not a test: the helper roles this binary plays when re-executed by the tests above.
#[test]
#[ignore = "helper process for the other tests"]
fn helper() {
    let role = std::env::var(ROLE).ok().or_else(|| {
        let me = std::env::var(hexapod_supervisor::shell::ENV_PROCESS).ok()?;
        std::env::var(format!("SUP_TEST_ROLE_{me}")).ok()
    });
    match role.as_deref() {
        Some("beat") => publish_heartbeats(false),
        Some("silent") => publish_heartbeats(true),
        Some("supervisor") => run_supervisor_process(),
        _ => {}
    }
}

fn publish_heartbeats(fall_silent: bool) {
    use shm_types::ipc::{self, Ipc};
    use shm_types::{Heartbeat, ProcessKind, ProcessState};
    let instance = ipc::instance_from_env().expect("instance");
    let node = ipc::create_node::<Ipc>(
        "testchild",
        &instance,
        iceoryx2::prelude::SignalHandlingMode::HandleTerminationRequests,
    )
    .expect("node");
    let service = ipc::open_publish_subscribe::<Ipc, Heartbeat>(&node, &instance).expect("svc");
    let mut tx = ipc::StampedPublisher::new(ipc::publisher(&service).expect("pub"), None);
    let pid = std::process::id();
    let start = Instant::now();
    let mut ready_sent = false;
    loop {
        let state = if start.elapsed() < ms(100) {
            ProcessState::Starting
        } else {
            ProcessState::Ready
        };
        if !(fall_silent && ready_sent) {
            tx.publish(Heartbeat::new(ProcessKind::Tool, pid, state), 0)
                .expect("publish");
            ready_sent |= state == ProcessState::Ready;
        }
        if node.wait(ms(50)).is_err() {
            // SIGTERM or SIGINT: leave cleanly (the node is dropped, its resources removed).
            return;
        }
    }
}

fn run_supervisor_process() {
    let instance = std::env::var("SUP_TEST_INSTANCE").expect("instance");
    let specs = vec![
        sh("first", "exec sleep 60"),
        sh("second", "exec sleep 61"),
        sh("stubborn", "trap '' TERM; exec sleep 62"),
    ];
    let mut opts = SupervisorOptions::new(instance, specs);
    opts.handle_signals = true;
    let sup = Supervisor::start(opts).expect("start");
    let outcome = sup.run(&mut NoTelemetry, &mut NoObserver);
    assert_eq!(outcome, Outcome::Stopped);
}
