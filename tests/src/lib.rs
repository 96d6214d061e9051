//! Workspace integration tests: the whole process set launched as real processes, and the
//! recorded bus traces replayed. The tests live in `tests/` beside this crate's `src/`; this
//! library holds what they share:
//!
//! - [`System`]: `hexapod run` of the binary built in this package (`hexapod-under-test`,
//!   the same program as `procs/hexapod`; a test passes its path,
//!   `env!("CARGO_BIN_EXE_hexapod-under-test")`, which Cargo sets for integration tests
//!   only) on a unique iceoryx2 instance, a unique teleop port
//!   and a private runtime directory, so tests run in parallel; it is stopped (SIGTERM, then
//!   SIGKILL by PID) and its files removed when dropped, whatever the test's outcome.
//! - [`status`]: `hexapod status --json` of a running instance.
//! - [`BusLog`]: a recorded bus trace decoded into per-servo target writes and position
//!   reads, for assertions about what the servos were told and what they did.

pub mod cdp;
pub mod foxglove;

use std::io;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use hexapod_bus::trace::{self, Dir, Trace};
use servo_fw::protocol::{Operation, Request, Response, SyncRead, SyncWrite};
use servo_fw::registers::Register;

/// A name no other test (in this or another test process) uses: `<tag>-<pid>-<n>`.
pub fn unique_name(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A TCP port that was free a moment ago (bound to port 0 and released).
///
/// # Panics
/// If no loopback socket can be bound at all.
pub fn free_port() -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind a loopback port");
    l.local_addr().expect("local address").port()
}

/// A running `hexapod run`.
#[derive(Debug)]
pub struct System {
    child: Option<Child>,
    exe: PathBuf,
    /// The iceoryx2 instance (also the supervisor's control-socket name).
    pub instance: String,
    /// The teleop TCP port.
    pub port: u16,
    /// The web view's HTTP port.
    pub web_port: u16,
    /// The Foxglove WebSocket port.
    pub foxglove_port: u16,
    /// The bus trace file.
    pub trace: PathBuf,
    /// The private directory holding the configuration, the trace and the runtime files.
    pub dir: tempfile::TempDir,
    /// The supervisor's stderr (its log and status lines).
    pub log: PathBuf,
    /// Held while this process set runs: one set at a time per test binary.
    _one_at_a_time: MutexGuard<'static, ()>,
}

/// Taken by every [`System`] for its lifetime. The tests of one binary run on parallel
/// threads, and two process sets side by side (two simulated bodies, each servo-sim at
/// SCHED_FIFO 85 with its bus at 80) on a 2-core machine starve each other: `gait_ik_swap`'s
/// two tests together saw 330 ms without a bus frame and gait restarts that missed the bus's
/// targets, and neither alone. Test binaries run one after another already.
static ONE_PROCESS_SET: Mutex<()> = Mutex::new(());

impl System {
    /// Starts `<exe> run --instance <unique> --trace <dir>/bus.trace` with a configuration
    /// that sets free teleop, web and Foxglove ports, plus `extra` arguments (e.g.
    /// `--demo square`, `--duration 6`).
    ///
    /// # Panics
    /// If the files cannot be written or the program cannot be started.
    pub fn start(exe: &str, tag: &str, extra: &[&str]) -> System {
        System::start_with(exe, tag, "", extra)
    }

    /// As [`System::start`], with `extra_config` (TOML) appended to the configuration file, e.g.
    /// a `[servo_sim.faults]` table. It must not repeat the tables `start` writes
    /// (`[teleop]`, `[web]`, `[foxglove]`, `[bus]`).
    ///
    /// # Panics
    /// As [`System::start`].
    pub fn start_with(exe: &str, tag: &str, extra_config: &str, extra: &[&str]) -> System {
        let ports = (free_port(), free_port(), free_port());
        System::start_with_ports(exe, tag, ports, extra_config, extra)
    }

    /// As [`System::start_with`], with the teleop, web and Foxglove ports given (e.g. one
    /// that the test holds, to see the set fail on it).
    ///
    /// # Panics
    /// As [`System::start`].
    pub fn start_with_ports(
        exe: &str,
        tag: &str,
        (port, web_port, foxglove_port): (u16, u16, u16),
        extra_config: &str,
        extra: &[&str],
    ) -> System {
        // A test that failed while holding the lock poisons it; the next one runs anyway.
        let one_at_a_time = ONE_PROCESS_SET
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let dir = tempfile::tempdir().expect("temporary directory");
        let config = dir.path().join("hexapod.toml");
        // The thesis protocol: the sync read's response slots (about 140 µs each) do not
        // survive a pseudo-terminal on a busy 2-core machine (its transfers are SCHED_OTHER
        // kworkers; slot violations were seen in one run of four). Sync is checked exactly in
        // virtual time (the replays) and measured on the pty by `bench bus_sync`.
        std::fs::write(
            &config,
            format!(
                "[teleop]\nport = {port}\n[web]\nport = {web_port}\n[foxglove]\nport = {foxglove_port}\n[bus]\nprotocol = \"thesis\"\n{extra_config}"
            ),
        )
        .expect("config");
        let instance = unique_name(tag);
        let trace = dir.path().join("bus.trace");
        let log = dir.path().join("supervisor.log");
        let runtime = dir.path().join("run");
        std::fs::create_dir(&runtime).expect("runtime dir");
        let child = Command::new(exe)
            .arg("run")
            .args(["--instance", &instance])
            .arg("--config")
            .arg(&config)
            .arg("--trace")
            .arg(&trace)
            .args(extra)
            .env("XDG_RUNTIME_DIR", &runtime)
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("log file"))
            .spawn()
            .expect("start hexapod run");
        System {
            child: Some(child),
            exe: PathBuf::from(exe),
            instance,
            port,
            web_port,
            foxglove_port,
            trace,
            dir,
            log,
            _one_at_a_time: one_at_a_time,
        }
    }

    /// The supervisor's PID.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// Runs another `hexapod` subcommand against this instance (same runtime directory).
    ///
    /// # Panics
    /// If the program cannot be started.
    pub fn command(&self, args: &[&str]) -> std::process::Output {
        Command::new(&self.exe)
            .args(args)
            .env("XDG_RUNTIME_DIR", self.dir.path().join("run"))
            .stdin(Stdio::null())
            .output()
            .expect("run hexapod")
    }

    /// `hexapod status --json` of this instance, once every process is up (`ready`, or
    /// `running`: ready for longer than the supervisor's stable period), waiting at most
    /// `limit`.
    pub fn wait_all_ready(&self, limit: Duration) -> Option<serde_json::Value> {
        let end = Instant::now() + limit;
        while Instant::now() < end {
            if let Some(s) = status(self) {
                let procs = s["processes"].as_array().cloned().unwrap_or_default();
                if !procs.is_empty() && procs.iter().all(is_up) {
                    return Some(s);
                }
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        None
    }

    /// Stops the set as a user does (SIGTERM to `hexapod run`) and checks that it exits
    /// cleanly within `limit`.
    pub fn stop_cleanly(&mut self, limit: Duration) {
        assert!(signal(self.pid(), "TERM"));
        let exit = self
            .wait_exit(limit)
            .unwrap_or_else(|| panic!("hexapod run did not stop:\n{}", self.log_text()));
        assert!(exit.success(), "exit {exit:?}:\n{}", self.log_text());
    }

    /// Waits for the supervisor to exit by itself (e.g. after `--duration`), at most `limit`.
    pub fn wait_exit(&mut self, limit: Duration) -> Option<ExitStatus> {
        let end = Instant::now() + limit;
        let child = self.child.as_mut()?;
        while Instant::now() < end {
            match child.try_wait() {
                Ok(Some(st)) => {
                    self.child = None;
                    return Some(st);
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(50)),
                Err(_) => return None,
            }
        }
        None
    }

    /// The supervisor's log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for System {
    fn drop(&mut self) {
        let Some(mut child) = self.child.take() else {
            return;
        };
        if let Ok(None) = child.try_wait() {
            // SIGTERM: the supervisor stops its processes in reverse order; SIGKILL after a
            // grace period (its children then die with it or are reaped by the next test's
            // dead-node clean-up).
            signal(child.id(), "TERM");
            let end = Instant::now() + Duration::from_secs(10);
            while Instant::now() < end {
                if let Ok(Some(_)) = child.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// `hexapod status --instance <i> --json`, parsed; `None` while the supervisor does not answer.
pub fn status(sys: &System) -> Option<serde_json::Value> {
    let out = sys.command(&["status", "--instance", &sys.instance, "--json"]);
    if !out.status.success() {
        return None;
    }
    serde_json::from_slice(&out.stdout).ok()
}

/// Whether a process entry of a status is up and serving.
pub fn is_up(p: &serde_json::Value) -> bool {
    p["state"] == "ready" || p["state"] == "running"
}

/// `hexapod swap NAME` on `sys`, checked as every swap test checks it: the command succeeds,
/// the status then lists one `name` with a new PID that runs, and the old process has gone
/// (it is stopped before the swap reports success). `n` numbers the swap in messages. Returns
/// when the command started and ended.
pub fn swap_checked(sys: &System, name: &str, n: usize) -> (Instant, Instant) {
    let before = status(sys).expect("status");
    let old = process(&before, name).expect("the process to swap")["pid"]
        .as_u64()
        .expect("pid") as u32;
    let started = Instant::now();
    let out = sys.command(&["swap", name, "--instance", &sys.instance]);
    let ended = Instant::now();
    assert!(
        out.status.success(),
        "swap {n} of {name} failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        sys.log_text()
    );
    let after = status(sys).expect("status");
    let entries: Vec<_> = after["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .filter(|p| p["name"] == name)
        .collect();
    assert_eq!(entries.len(), 1, "swap {n}: {after}");
    let new = entries[0]["pid"].as_u64().expect("pid") as u32;
    assert_ne!(new, old, "swap {n} kept the old {name}");
    assert!(pid_alive(new), "swap {n}: the new {name} is not running");
    assert!(
        !pid_alive(old),
        "swap {n}: the old {name} {old} is still there"
    );
    (started, ended)
}

/// The entry of process `name` in a status.
pub fn process<'a>(status: &'a serde_json::Value, name: &str) -> Option<&'a serde_json::Value> {
    status["processes"]
        .as_array()?
        .iter()
        .find(|p| p["name"] == name)
}

/// The bus process's start on this test's clock, from a status: the time zero of its trace
/// (within the few milliseconds the bus takes to open the trace).
///
/// # Panics
/// If the status has no bus entry with an uptime.
pub fn bus_start(status: &serde_json::Value) -> Instant {
    let bus = process(status, "bus").expect("a bus entry in the status");
    let uptime = bus["uptime_s"].as_f64().expect("the bus's uptime");
    Instant::now() - Duration::from_secs_f64(uptime)
}

/// A scripted `hexapod remote` client of a [`System`] ([`System::start_remote`]); killed by
/// PID when dropped before [`Remote::finish`].
#[derive(Debug)]
pub struct Remote {
    child: Option<Child>,
}

impl System {
    /// Starts `hexapod remote` against this instance's teleop port with `script` (the
    /// `--script` format: `<seconds> <field>=<value>...` lines), plus `extra` arguments
    /// (e.g. `--status-log <file>`). The script is written to `walk.script` in the private
    /// directory.
    ///
    /// # Panics
    /// If the script cannot be written or the client cannot be started.
    pub fn start_remote(&self, script: &str, extra: &[&std::ffi::OsStr]) -> Remote {
        let path = self.dir.path().join("walk.script");
        std::fs::write(&path, script).expect("remote script");
        let child = Command::new(&self.exe)
            .arg("remote")
            .arg(format!("127.0.0.1:{}", self.port))
            .arg("--script")
            .arg(&path)
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the remote");
        Remote { child: Some(child) }
    }
}

impl Remote {
    /// Waits for the script to end and checks that the client exited successfully; returns
    /// what it printed (stdout, then stderr).
    ///
    /// # Panics
    /// If it cannot be waited for, or exited with a failure.
    pub fn finish(mut self) -> String {
        let child = self.child.take().expect("not finished yet");
        let out = child.wait_with_output().expect("remote");
        let report = String::from_utf8_lossy(&out.stdout).to_string()
            + &String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "remote: {report}");
        report
    }
}

impl Drop for Remote {
    fn drop(&mut self) {
        if let Some(child) = self.child.as_mut() {
            if let Ok(None) = child.try_wait() {
                let _ = child.kill();
                let _ = child.wait();
            }
        }
    }
}

/// Sends signal `sig` (`"TERM"`, `"KILL"`, ...) to the process `pid` with kill(1); true when
/// it was delivered. Tests signal only processes they started, by PID.
pub fn signal(pid: u32, sig: &str) -> bool {
    Command::new("kill")
        .arg(format!("-{sig}"))
        .arg(pid.to_string())
        .status()
        .is_ok_and(|s| s.success())
}

/// Whether a process with this PID exists (and is not a zombie).
pub fn pid_alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state is the field after the parenthesised command name.
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state != "Z" && state != "X"),
        Err(_) => false,
    }
}

/// One target write or position read of a trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sample {
    /// Frame start, µs from the trace start.
    pub t_us: u64,
    /// Servo ID.
    pub servo: u8,
    /// Target or present position, counts.
    pub counts: u16,
}

/// The planner's period (the default `gait.period_s`), µs: the unit in which target speeds
/// are compared.
pub const PLANNER_PERIOD_US: u64 = 10_000;

/// The span over which a target's change is measured, µs: ten planner periods.
///
/// A bound on the change of a target per bus cycle is a timing assertion in disguise (issue
/// 25, defect 7): a longer cycle moves a walking target further, and on a loaded machine gait
/// publishes late and then twice in quick succession, so one cycle can carry two planner
/// steps and the next none (the per-cycle figure doubles). Over ten periods such bunching
/// shifts one step, a tenth, at most, within the tests' 10 % margin over walking; a jump of
/// the kind the tests look for (9–25° at once, against about 2° per period averaged while
/// walking) still adds 40 % or more to the rate.
pub const RATE_SPAN_US: u64 = 10 * PLANNER_PERIOD_US;

/// One servo's target speed over time: for each write, the change to the first write at
/// least [`RATE_SPAN_US`] later, per planner period (times the period over the time between
/// them), with the later write's time. `writes` are one servo's target writes in time order.
pub fn target_rates(writes: &[&Sample]) -> Vec<(u64, u16)> {
    let mut out = Vec::with_capacity(writes.len());
    let mut j = 0;
    for (i, a) in writes.iter().enumerate() {
        j = j.max(i + 1);
        while j < writes.len() && writes[j].t_us < a.t_us + RATE_SPAN_US {
            j += 1;
        }
        let Some(b) = writes.get(j) else { break };
        let d = u64::from(b.counts.abs_diff(a.counts));
        let dt = (b.t_us - a.t_us).max(1);
        let rate = (d * PLANNER_PERIOD_US).div_ceil(dt);
        out.push((b.t_us, u16::try_from(rate).unwrap_or(u16::MAX)));
    }
    out
}

/// The largest of [`target_rates`] whose span ends in `[from, to)` µs.
pub fn target_rate_per_period(writes: &[&Sample], from: u64, to: u64) -> u16 {
    target_rates(writes)
        .into_iter()
        .filter(|&(t, _)| t >= from && t < to)
        .map(|(_, r)| r)
        .max()
        .unwrap_or(0)
}

/// A bus trace decoded for assertions.
#[derive(Debug, Clone)]
pub struct BusLog {
    /// The parsed trace.
    pub trace: Trace,
    /// Every target-position write, in trace order.
    pub targets: Vec<Sample>,
    /// Every answered present-position read, in trace order (time of the answer).
    pub positions: Vec<Sample>,
}

impl BusLog {
    /// Reads and decodes a trace file.
    ///
    /// # Errors
    /// The file cannot be read or is not a trace.
    pub fn read(path: &Path) -> io::Result<BusLog> {
        let text = std::fs::read_to_string(path)?;
        let trace = trace::parse(&text)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e.to_string()))?;
        let mut targets = Vec::new();
        let mut positions = Vec::new();
        // The reads whose answers are due, in answer order: one for a single read, the listed
        // servos in slot order for a sync read.
        let mut pending: std::collections::VecDeque<(u8, u8)> = Default::default();
        for r in &trace.records {
            match r.dir {
                Dir::Tx => {
                    pending.clear();
                    if let Ok(req) = Request::parse_bytes(&r.bytes) {
                        match req.op {
                            Operation::Write(p)
                                if req.register == Register::TargetPosition as u8 =>
                            {
                                if let [lo, hi] = p.as_slice() {
                                    targets.push(Sample {
                                        t_us: r.t_us,
                                        servo: req.id,
                                        counts: u16::from_le_bytes([*lo, *hi]),
                                    });
                                }
                            }
                            Operation::Read { .. } => pending.push_back((req.id, req.register)),
                            Operation::Write(_) => {}
                        }
                    } else if let Ok(w) = SyncWrite::parse_bytes(&r.bytes) {
                        if w.register() == Register::TargetPosition {
                            for (id, data) in w.entries() {
                                if let [lo, hi] = data {
                                    targets.push(Sample {
                                        t_us: r.t_us,
                                        servo: id,
                                        counts: u16::from_le_bytes([*lo, *hi]),
                                    });
                                }
                            }
                        }
                    } else if let Ok(rd) = SyncRead::parse_bytes(&r.bytes) {
                        let reg = rd.register() as u8;
                        pending.extend(rd.ids().iter().map(|&id| (id, reg)));
                    }
                }
                Dir::Rx => {
                    let Ok(resp) = Response::parse_bytes(&r.bytes) else {
                        continue;
                    };
                    // A servo that missed its slot is skipped: answers are matched by ID.
                    while let Some((id, reg)) = pending.pop_front() {
                        if id != resp.id {
                            continue;
                        }
                        if reg == Register::PresentPosition as u8 {
                            if let [lo, hi] = resp.data.as_slice() {
                                positions.push(Sample {
                                    t_us: r.t_us,
                                    servo: id,
                                    counts: u16::from_le_bytes([*lo, *hi]),
                                });
                            }
                        }
                        break;
                    }
                }
            }
        }
        Ok(BusLog {
            trace,
            targets,
            positions,
        })
    }

    /// The check of `hexapod trace check` with the thesis rules.
    pub fn check(&self) -> trace::Summary {
        trace::check(&self.trace, hexapod_bus::rules::Rules::THESIS)
    }

    /// Target writes to one servo, in order.
    pub fn targets_of(&self, servo: u8) -> impl Iterator<Item = &Sample> {
        self.targets.iter().filter(move |s| s.servo == servo)
    }

    /// The largest change of any servo's target per planner period over spans ending in
    /// `[from, to)` µs ([`target_rate_per_period`]).
    pub fn target_rate_within(&self, from: u64, to: u64) -> u16 {
        (1..=30u8)
            .map(|servo| {
                let w: Vec<&Sample> = self.targets_of(servo).collect();
                target_rate_per_period(&w, from, to)
            })
            .max()
            .unwrap_or(0)
    }

    /// The longest time between two consecutive host frames, µs: how long the bus stopped.
    pub fn longest_tx_gap_us(&self) -> u64 {
        let tx: Vec<u64> = self
            .trace
            .records
            .iter()
            .filter(|r| r.dir == Dir::Tx)
            .map(|r| r.t_us)
            .collect();
        tx.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0)
    }
}

/// The longest time between two consecutive host frames of a trace and where it began:
/// `(start of the pause, its length)`, µs.
pub fn longest_tx_gap(log: &BusLog) -> (u64, u64) {
    let tx: Vec<u64> = log
        .trace
        .records
        .iter()
        .filter(|r| r.dir == Dir::Tx)
        .map(|r| r.t_us)
        .collect();
    tx.windows(2)
        .map(|w| (w[0], w[1] - w[0]))
        .max_by_key(|&(_, g)| g)
        .unwrap_or((0, 0))
}

/// The longest time between two consecutive host frames that both lie in `[from, to)`, µs.
pub fn longest_tx_gap_within(log: &BusLog, from: u64, to: u64) -> u64 {
    let tx: Vec<u64> = log
        .trace
        .records
        .iter()
        .filter(|r| r.dir == Dir::Tx && r.t_us >= from && r.t_us < to)
        .map(|r| r.t_us)
        .collect();
    tx.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0)
}

/// The iceoryx2 services of `instance` (names `hexapod/<instance>/...`) that exist now.
/// After a clean stop the list is empty: no stale shared memory.
pub fn instance_services(instance: &str) -> Vec<String> {
    use iceoryx2::prelude::*;
    let prefix = format!("hexapod/{instance}/");
    let mut found = Vec::new();
    let listed = ipc::Service::list(iceoryx2::config::Config::global_config(), |s| {
        let name = s.static_details.name().as_str().to_owned();
        if name.starts_with(&prefix) {
            found.push(name);
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        found.push(format!("(cannot list services: {e:?})"));
    }
    found
}

#[cfg(test)]
mod rate_tests {
    use super::*;

    fn writes(points: &[(u64, u16)]) -> Vec<Sample> {
        points
            .iter()
            .map(|&(t_us, counts)| Sample {
                t_us,
                servo: 1,
                counts,
            })
            .collect()
    }

    /// Issue 25, defect 7: a walking target moves 500 counts per 10 ms planner period; the bus
    /// cycles every 11 ms (a loaded machine), so now and then a cycle carries two planner
    /// steps. Per cycle, even scaled by the cycle's length as the tests did, that is 910
    /// counts per period, almost twice the walk (the false alarm of `gait_ik_swap`); over
    /// ten periods it is the walking speed within a tenth.
    #[test]
    fn bunched_planner_steps_are_no_jump_but_a_jump_is() {
        let pts: Vec<(u64, u16)> = (0..40u64)
            .map(|k| {
                let t = k * 11_000;
                (t, 10_000 + u16::try_from(t / 10_000 * 500).unwrap())
            })
            .collect();
        let w = writes(&pts);
        let refs: Vec<&Sample> = w.iter().collect();
        let per_cycle = refs
            .windows(2)
            .map(|p| {
                let d = u64::from(p[1].counts.abs_diff(p[0].counts));
                (d * PLANNER_PERIOD_US).div_ceil((p[1].t_us - p[0].t_us).max(PLANNER_PERIOD_US))
            })
            .max()
            .unwrap();
        assert_eq!(per_cycle, 910, "two planner steps in one 11 ms cycle");
        let rate = target_rate_per_period(&refs, 0, u64::MAX);
        assert!(rate <= 550, "{rate}: per period the walk is 500 counts");
        // A jump of 1200 counts (9°) at once shows well above the walk.
        let mut jumped = w.clone();
        for s in jumped.iter_mut().skip(20) {
            s.counts += 1200;
        }
        let refs: Vec<&Sample> = jumped.iter().collect();
        let rate = target_rate_per_period(&refs, 0, u64::MAX);
        assert!(rate > 550 + 55, "{rate}: a 1200-count jump must show");
    }
}
