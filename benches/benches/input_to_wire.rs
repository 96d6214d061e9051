//! Input to wire through the real process set in simulation (issue 6).
//!
//! What runs: `hexapod run` (this package's `hexapod-under-bench`, the same program as
//! `procs/hexapod`) with the simulated servos, on a unique iceoryx2 instance, a free teleop
//! port (a configuration file `[teleop] port = N`) and a private `XDG_RUNTIME_DIR`, so it can
//! run beside another process set. The supervisor applies the shipped real-time settings
//! (SCHED_FIFO for servo-sim, bus, ik and gait) when the OS permits.
//!
//! What the bench does while it runs:
//!
//! - a TCP client sends one teleop line every 20 ms (ARCHITECTURE.md section 9), each with a
//!   slightly different `vx`, so every line is a changed command; each line goes out at a
//!   pseudo-random point of its 20 ms slot (spread over one gait period), because a client
//!   clocked at exactly 20 ms locks to the 10 ms gait tick and would only ever measure one
//!   phase of it;
//! - an observer subscribes to `TeleopCommand`, `FootTargets`, `JointTargets` and `BusStats`
//!   of the instance and keeps every sample's stamp (polling every millisecond; the observer's
//!   own delay does not enter any figure: all times come from the publishers' stamps);
//! - a SCHED_FIFO thread at gait's priority measures the platform's timer wake-up lateness
//!   (`clock_nanosleep(TIMER_ABSTIME)` every millisecond), the baseline of every wait below.
//!
//! The stamps give, for each teleop input (its receive time `T` is the `input_time_ns` every
//! downstream sample carries), the stages of the event-driven pipeline (issue 10):
//!
//! ```text
//! client write ──TCP──▶ teleop receives (T) ─▶ TeleopCommand published + announced
//!   ─▶ gait wakes, steps at once for the changed command: first FootTargets carrying T
//!   ─▶ ik wakes on the sample: first JointTargets carrying T
//!   ─▶ the bus reads the latest targets before its next target frame: that frame on the wire
//! ```
//!
//! `BusStats` reports each input once, in the cycle of the first target frame that carries
//! it (`input_time_ns[k]`, `input_to_wire_us[k]`): T to the first byte of that frame. So the
//! last stage is `T + input_to_wire - JointTargets publish time` (µs resolution). A "first
//! sample carrying T" is only counted when the observer saw the sample before it (no gap in
//! `seq`), so a missed sample cannot shift a stage.
//!
//! Goals (issue 10, on a 2-core VM with SCHED_FIFO): p50 ≤ 1 ms and p99 ≤ 2 ms (stretch:
//! p99 ≤ 1 ms), and no input superseded before it reaches the wire unless a newer input
//! arrived within the same frame slot (300 µs). The baseline is the fixed-period design this
//! replaced (gait stepped on its 10 ms tick, the bus took targets once a cycle), whose figures
//! were recorded with this bench at commit 414e666 (benches/README.md): p50 10.60 ms, p99
//! 19.40 ms; and, in the same run, the timer wake-up lateness of a SCHED_FIFO thread (the
//! platform's floor for each of the three wake-ups on the way) and the bus cycle.
//!
//! Run: `cargo bench -p hexapod-benches --bench input_to_wire` (25 s of driving;
//! `-- --seconds N` for another length, `-- --protocol thesis|sync|auto` for the bus protocol). Under
//! `cargo test --benches` it drives for 3 s.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use hexapod_benches::{bench_mode, verdict, Machine, Summary, Table, Unit};
use iceoryx2::prelude::*;
use shm_types::ipc::{self, monotonic_ns, Ipc};
use shm_types::Stamp;
use shm_types::{BusStats, FootTargets, Instance, JointTargets, Message, TeleopCommand};

const EXE: &str = env!("CARGO_BIN_EXE_hexapod-under-bench");

/// Period of the client's command lines (the PC remote's rate, ARCHITECTURE.md section 3).
const LINE_PERIOD_NS: u64 = 20_000_000;
/// Each line is sent at a pseudo-random offset in 0..this into its period. A client clocked
/// at exactly 20 ms would lock to the 10 ms gait tick and measure one phase only (one fixed
/// wait for the tick); a PC's clock is not synchronised with the robot's, so every phase
/// occurs. One gait period of spread covers all of them.
const LINE_PHASE_SPREAD_NS: u64 = 10_000_000;
/// The fixed-period design's input to wire, recorded with this bench at commit 414e666
/// (benches/README.md): median, p99, p99.9 and max, ns.
const FIXED_PERIOD_NS: [f64; 4] = [10.60e6, 19.40e6, 21.51e6, 22.30e6];
/// One frame slot at 1 Mbaud: a 12-byte target write and the 180 µs gap, ns. An input may be
/// superseded without reaching the wire only by a newer one within this long.
const FRAME_SLOT_NS: u64 = 300_000;
/// Lines at the start whose inputs are not counted (gait leaves standing, caches warm up).
const WARMUP_LINES: u64 = 50;
/// Period of the timer-lateness baseline thread.
const TIMER_PERIOD_NS: u64 = 1_000_000;
/// How often the observer drains its subscribers. The control topics queue 4 samples per
/// subscriber, 40 ms at 100 Hz, so a 1 ms poll misses nothing unless the bench is descheduled.
const OBSERVE_POLL: Duration = Duration::from_millis(1);
/// Limit for the process set to come up.
const READY_LIMIT: Duration = Duration::from_secs(60);
/// Grace period between SIGTERM and SIGKILL when stopping the process set.
const STOP_GRACE: Duration = Duration::from_secs(15);

type BoxError = Box<dyn std::error::Error + Send + Sync>;

fn main() {
    iceoryx2::prelude::set_log_level(LogLevel::Error);
    let seconds = seconds_arg().unwrap_or(if bench_mode() { 25.0 } else { 3.0 });
    let machine = Machine::start();
    match run(seconds, &machine) {
        Ok(()) => {}
        Err(e) => {
            eprintln!("input_to_wire bench failed: {e}");
            std::process::exit(1);
        }
    }
}

/// `--protocol auto|thesis|sync` after `--`: the bus protocol of the run (`[bus] protocol`;
/// default: the configuration's, `auto`, which is sync against the simulated servos).
fn protocol_arg() -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    let i = args.iter().position(|a| a == "--protocol")?;
    args.get(i + 1).cloned()
}

/// `--seconds N` after `--` on the cargo command line.
fn seconds_arg() -> Option<f64> {
    let args: Vec<String> = std::env::args().collect();
    let i = args.iter().position(|a| a == "--seconds")?;
    args.get(i + 1)?.parse().ok().filter(|s: &f64| *s > 0.0)
}

// ---------------------------------------------------------------------------------------------
// The process set

/// A running `hexapod run`, stopped by SIGTERM to its PID when dropped.
struct ProcessSet {
    child: Option<Child>,
    instance: String,
    port: u16,
    dir: tempfile::TempDir,
    log: PathBuf,
}

impl ProcessSet {
    fn start() -> Result<ProcessSet, BoxError> {
        let dir = tempfile::tempdir()?;
        let port = TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
        let config = dir.path().join("hexapod.toml");
        // The web view and Foxglove server of the set on free ports (0), beside any other set.
        let mut toml = format!("[teleop]\nport = {port}\n[web]\nport = 0\n[foxglove]\nport = 0\n");
        if let Some(p) = protocol_arg() {
            toml.push_str(&format!("[bus]\nprotocol = \"{p}\"\n"));
        }
        std::fs::write(&config, toml)?;
        let runtime = dir.path().join("run");
        std::fs::create_dir(&runtime)?;
        let log = dir.path().join("supervisor.log");
        let instance = format!("bench-i2w-{}", std::process::id());
        let child = Command::new(EXE)
            .arg("run")
            .args(["--instance", &instance])
            .arg("--config")
            .arg(&config)
            .env("XDG_RUNTIME_DIR", &runtime)
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log)?)
            .spawn()?;
        Ok(ProcessSet {
            child: Some(child),
            instance,
            port,
            dir,
            log,
        })
    }

    /// `hexapod status --json` of this instance; `None` while the supervisor does not answer.
    fn status(&self) -> Option<serde_json::Value> {
        let out = Command::new(EXE)
            .args(["status", "--instance", &self.instance, "--json"])
            .env("XDG_RUNTIME_DIR", self.dir.path().join("run"))
            .stdin(Stdio::null())
            .stderr(Stdio::null())
            .output()
            .ok()?;
        if !out.status.success() {
            return None;
        }
        serde_json::from_slice(&out.stdout).ok()
    }

    /// Waits until every process reports ready (or running).
    fn wait_all_ready(&mut self) -> Result<serde_json::Value, BoxError> {
        let end = Instant::now() + READY_LIMIT;
        while Instant::now() < end {
            if let Some(child) = self.child.as_mut() {
                if let Some(st) = child.try_wait()? {
                    self.child = None;
                    return Err(
                        format!("`hexapod run` exited with {st}:\n{}", self.log_tail()).into(),
                    );
                }
            }
            if let Some(s) = self.status() {
                let procs = s["processes"].as_array().cloned().unwrap_or_default();
                let up = |p: &serde_json::Value| p["state"] == "ready" || p["state"] == "running";
                if !procs.is_empty() && procs.iter().all(up) {
                    return Ok(s);
                }
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        Err(format!(
            "the process set did not come up in {READY_LIMIT:?}:\n{}",
            self.log_tail()
        )
        .into())
    }

    fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(30)..].join("\n")
    }

    /// SIGTERM to the supervisor's PID (it stops its processes in reverse start order), then
    /// SIGKILL after [`STOP_GRACE`]. Returns how it ended; `None` when it was not running.
    fn stop(&mut self) -> Option<(ExitStatus, bool)> {
        let mut child = self.child.take()?;
        if let Ok(Some(st)) = child.try_wait() {
            return Some((st, false));
        }
        let pid = i32::try_from(child.id())
            .ok()
            .and_then(rustix::process::Pid::from_raw);
        if let Some(pid) = pid {
            let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        }
        let end = Instant::now() + STOP_GRACE;
        while Instant::now() < end {
            if let Ok(Some(st)) = child.try_wait() {
                return Some((st, false));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = child.kill();
        child.wait().ok().map(|st| (st, true))
    }
}

impl Drop for ProcessSet {
    fn drop(&mut self) {
        self.stop();
    }
}

// ---------------------------------------------------------------------------------------------
// The teleop client

/// What the client sent and heard.
#[derive(Debug, Default)]
struct Sent {
    /// Client `seq` -> CLOCK_MONOTONIC ns just before the line was written.
    at: HashMap<u64, u64>,
    /// Error lines the robot answered with, and the last one.
    errors: u64,
    last_error: Option<String>,
    /// Status lines received.
    status_lines: u64,
}

fn command_line(seq: u64, height: f64) -> String {
    // Every line differs from the one before: vx oscillates 0.03..0.05 m/s with a 1 s period,
    // a quarter line off the symmetric points (sin(a) = sin(π − a) made lines 12 and 13 of every
    // 50 equal: gait rightly does not step for an unchanged command, and those inputs waited
    // for its next tick, 4 % of the samples).
    let vx = 0.04 + 0.01 * ((seq as f64 + 0.25) * core::f64::consts::TAU / 50.0).sin();
    format!(
        "{{\"v\":1,\"seq\":{seq},\"vx\":{vx:.6},\"vy\":0.0,\"yaw_rate\":0.0,\"height\":{height:.4},\"yaw\":0.0,\"pitch\":0.0,\"roll\":0.0}}\n"
    )
}

/// Deterministic pseudo-random numbers (SplitMix64), for the send phases.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// Sends a line every [`LINE_PERIOD_NS`] (at a random phase, [`LINE_PHASE_SPREAD_NS`]) for
/// `seconds`, reading the robot's lines beside.
fn drive(port: u16, seconds: f64, height: f64) -> Result<Sent, BoxError> {
    let mut stream = TcpStream::connect(("127.0.0.1", port))?;
    stream.set_nodelay(true)?;
    let reader = stream.try_clone()?;
    let listen = std::thread::spawn(move || {
        let mut heard = (0u64, None::<String>, 0u64);
        for line in BufReader::new(reader).lines() {
            let Ok(line) = line else { break };
            match serde_json::from_str::<serde_json::Value>(&line) {
                Ok(v) if v.get("error").is_some() => {
                    heard.0 += 1;
                    heard.1 = Some(line);
                }
                _ => heard.2 += 1,
            }
        }
        heard
    });
    let lines = (seconds * 1e9 / LINE_PERIOD_NS as f64).ceil() as u64;
    let mut sent = Sent::default();
    let start = monotonic_ns() + LINE_PERIOD_NS;
    let mut result = Ok(());
    let mut rng = SplitMix64(0x5eed);
    for k in 0..lines {
        let due = start + k * LINE_PERIOD_NS + rng.next() % LINE_PHASE_SPREAD_NS;
        let now = monotonic_ns();
        if due > now {
            std::thread::sleep(Duration::from_nanos(due - now));
        }
        let seq = k + 1;
        let line = command_line(seq, height);
        sent.at.insert(seq, monotonic_ns());
        if let Err(e) = stream.write_all(line.as_bytes()) {
            result = Err(e);
            break;
        }
    }
    // Let the last inputs reach the wire before the observer stops.
    std::thread::sleep(Duration::from_millis(100));
    let _ = stream.shutdown(Shutdown::Both);
    let (errors, last_error, status_lines) = listen.join().unwrap_or_default();
    sent.errors = errors;
    sent.last_error = last_error;
    sent.status_lines = status_lines;
    result?;
    Ok(sent)
}

// ---------------------------------------------------------------------------------------------
// The observer

/// The first sample of a topic that carries a given input.
#[derive(Debug, Clone, Copy)]
struct First {
    publish_ns: u64,
    /// The sample before it was seen too, so no earlier sample can have carried the input.
    certain: bool,
}

/// Tracks one topic's stamps: the first sample of each input, and gaps in `seq`.
#[derive(Debug, Default)]
struct Track {
    first: HashMap<u64, First>,
    last: Option<Stamp>,
    samples: u64,
    gaps: u64,
    /// Publish-time differences of consecutive samples (no gap between them), ns.
    intervals: Vec<f64>,
}

impl Track {
    fn push(&mut self, s: &Stamp) {
        self.samples += 1;
        let contiguous = self.last.is_some_and(|l| s.seq == l.seq + 1);
        if self.last.is_some() && !contiguous {
            self.gaps += 1;
        }
        if let Some(l) = self.last.filter(|_| contiguous) {
            self.intervals
                .push(s.publish_time_ns.saturating_sub(l.publish_time_ns) as f64);
        }
        let new_input = self.last.is_none_or(|l| l.input_time_ns != s.input_time_ns);
        if s.input_time_ns != 0 && new_input {
            self.first.entry(s.input_time_ns).or_insert(First {
                publish_ns: s.publish_time_ns,
                certain: contiguous,
            });
        }
        self.last = Some(*s);
    }

    fn first_certain(&self, input: u64) -> Option<u64> {
        self.first
            .get(&input)
            .filter(|f| f.certain)
            .map(|f| f.publish_ns)
    }
}

#[derive(Debug, Default)]
struct Observed {
    /// Input time -> (TeleopCommand publish time, client seq).
    teleop: HashMap<u64, (u64, u64)>,
    teleop_track: Track,
    feet: Track,
    joints: Track,
    /// Input time -> input to wire, µs (one report per input).
    wire: HashMap<u64, u32>,
    /// Full-update cycle durations, ns.
    cycles: Vec<f64>,
    last_bus: Option<BusStats>,
    first_bus: Option<BusStats>,
}

fn drain<M: Message>(
    sub: &iceoryx2::port::subscriber::Subscriber<Ipc, M, ()>,
    mut f: impl FnMut(&M),
) -> Result<(), BoxError> {
    while let Some(sample) = sub.receive()? {
        f(sample.payload());
    }
    Ok(())
}

fn observe(
    instance: &str,
    stop: &AtomicBool,
    ready: mpsc::Sender<Result<(), String>>,
) -> Result<Observed, BoxError> {
    let set_up = || -> Result<_, BoxError> {
        let instance = Instance::new(instance)?;
        let node =
            ipc::create_node::<Ipc>("bench-observer", &instance, SignalHandlingMode::Disabled)?;
        let teleop = ipc::open_publish_subscribe::<Ipc, TeleopCommand>(&node, &instance)?;
        let feet = ipc::open_publish_subscribe::<Ipc, FootTargets>(&node, &instance)?;
        let joints = ipc::open_publish_subscribe::<Ipc, JointTargets>(&node, &instance)?;
        let bus = ipc::open_publish_subscribe::<Ipc, BusStats>(&node, &instance)?;
        let subs = (
            ipc::subscriber(&teleop)?,
            ipc::subscriber(&feet)?,
            ipc::subscriber(&joints)?,
            ipc::subscriber(&bus)?,
        );
        Ok((node, subs))
    };
    let (node, (teleop, feet, joints, bus)) = match set_up() {
        Ok(v) => {
            let _ = ready.send(Ok(()));
            v
        }
        Err(e) => {
            let _ = ready.send(Err(e.to_string()));
            return Err(e);
        }
    };
    let mut o = Observed::default();
    while !stop.load(Ordering::Acquire) {
        drain(&teleop, |m: &TeleopCommand| {
            o.teleop_track.push(&m.stamp);
            o.teleop
                .entry(m.stamp.input_time_ns)
                .or_insert((m.stamp.publish_time_ns, m.client_seq));
        })?;
        drain(&feet, |m: &FootTargets| o.feet.push(&m.stamp))?;
        drain(&joints, |m: &JointTargets| o.joints.push(&m.stamp))?;
        drain(&bus, |m: &BusStats| {
            for (input, us) in m.inputs_on_wire() {
                if input != 0 {
                    o.wire.entry(input).or_insert(us);
                }
            }
            if m.cycle_time_last_us > 0 {
                o.cycles.push(f64::from(m.cycle_time_last_us) * 1e3);
            }
            o.first_bus.get_or_insert(*m);
            o.last_bus = Some(*m);
        })?;
        std::thread::sleep(OBSERVE_POLL);
    }
    drop(node);
    Ok(o)
}

// ---------------------------------------------------------------------------------------------
// The timer baseline

/// Lateness of absolute-deadline wake-ups every [`TIMER_PERIOD_NS`] until `stop`, ns, and
/// whether the thread got SCHED_FIFO at `priority`.
fn timer_lateness(stop: &AtomicBool, priority: Option<u8>) -> (Vec<f64>, bool) {
    let fifo = priority.is_some_and(|p| {
        rt_config::rt::apply(&rt_config::RtSettings {
            priority: Some(p),
            cpus: Vec::new(),
            mlockall: false,
        })
        .fully_applied()
    });
    let mut late = Vec::new();
    let mut due = monotonic_ns() + TIMER_PERIOD_NS;
    while !stop.load(Ordering::Acquire) {
        let ts = rustix::time::Timespec {
            tv_sec: i64::try_from(due / 1_000_000_000).unwrap_or(i64::MAX),
            tv_nsec: i64::try_from(due % 1_000_000_000).unwrap_or(0),
        };
        while let Err(rustix::io::Errno::INTR) =
            rustix::thread::clock_nanosleep_absolute(rustix::time::ClockId::Monotonic, &ts)
        {
        }
        let now = monotonic_ns();
        late.push(now.saturating_sub(due) as f64);
        due = now + TIMER_PERIOD_NS;
    }
    (late, fifo)
}

// ---------------------------------------------------------------------------------------------
// The run

/// Sets `flag` when dropped, so the helper threads end whatever way the run leaves.
struct SetOnDrop<'a>(&'a AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

fn run(seconds: f64, machine: &Machine) -> Result<(), BoxError> {
    let cfg = rt_config::Config::default();
    let mut set = ProcessSet::start()?;
    let up = set.wait_all_ready()?;
    let names: Vec<String> = up["processes"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|p| format!("{} (pid {})", p["name"].as_str().unwrap_or("?"), p["pid"]))
                .collect()
        })
        .unwrap_or_default();
    println!(
        "input_to_wire: process set up on instance {} (teleop port {}): {}",
        set.instance,
        set.port,
        names.join(", ")
    );

    let observer_stop = AtomicBool::new(false);
    let timer_stop = AtomicBool::new(false);
    let gait_priority = cfg.rt_for("gait").priority;
    let instance = set.instance.clone();
    let (observed, (late, fifo), sent, status) = std::thread::scope(|scope| {
        let _stop_observer = SetOnDrop(&observer_stop);
        let _stop_timer = SetOnDrop(&timer_stop);
        let (ready_tx, ready_rx) = mpsc::channel();
        let (inst, stop) = (instance.as_str(), &observer_stop);
        let observer = scope.spawn(move || observe(inst, stop, ready_tx));
        let timer = scope.spawn(|| timer_lateness(&timer_stop, gait_priority));
        let subscribed = ready_rx
            .recv_timeout(Duration::from_secs(10))
            .map_err(|_| "the observer did not subscribe".to_string())
            .and_then(|r| r);
        let sent = subscribed
            .map_err(BoxError::from)
            .and_then(|()| drive(set.port, seconds, cfg.robot.standing_height_m));
        let status = set.status();
        observer_stop.store(true, Ordering::Release);
        timer_stop.store(true, Ordering::Release);
        let observed = observer
            .join()
            .map_err(|_| BoxError::from("the observer panicked"))
            .and_then(|r| r);
        let timer = timer.join().unwrap_or_default();
        Ok::<_, BoxError>((observed?, timer, sent?, status))
    })?;

    let stopped = set.stop();
    let mut table = report(seconds, &observed, &late, fifo, &sent, status.as_ref());
    let clean = matches!(stopped, Some((st, false)) if st.success());
    table.note(match stopped {
        Some((st, false)) if st.success() => {
            format!("process set stopped cleanly by SIGTERM ({st})")
        }
        Some((st, killed)) => format!(
            "the process set did NOT stop cleanly: {st}{}",
            if killed { " after SIGKILL" } else { "" }
        ),
        None => "the process set had already exited before the end".to_owned(),
    });
    table.note(machine.line());
    table.print();
    if !clean {
        return Err(format!("the process set did not stop cleanly:\n{}", set.log_tail()).into());
    }
    if sent.errors > 0 {
        return Err(format!(
            "teleop rejected {} lines, last: {}",
            sent.errors,
            sent.last_error.as_deref().unwrap_or("")
        )
        .into());
    }
    Ok(())
}

/// Per-stage samples of the counted inputs.
#[derive(Debug, Default)]
struct Stages {
    client_to_receive: Vec<f64>,
    receive_to_teleop: Vec<f64>,
    teleop_to_gait: Vec<f64>,
    gait_to_ik: Vec<f64>,
    ik_to_wire: Vec<f64>,
    total: Vec<f64>,
    /// Counted inputs, and those the bus never reported (superseded before a target frame
    /// carried them): by a newer input within one frame slot (allowed), or not.
    inputs: usize,
    not_on_wire: usize,
    superseded_in_slot: usize,
    /// Inputs whose first FootTargets / JointTargets sample is uncertain (observer gap).
    uncertain: usize,
}

fn stages(o: &Observed, sent: &Sent) -> Stages {
    let mut s = Stages::default();
    let mut inputs: Vec<(&u64, &(u64, u64))> = o
        .teleop
        .iter()
        .filter(|(_, (_, seq))| *seq > WARMUP_LINES)
        .collect();
    inputs.sort_unstable();
    let times: Vec<u64> = inputs.iter().map(|(&t, _)| t).collect();
    for (i, (&input, &(teleop_pub, client_seq))) in inputs.into_iter().enumerate() {
        s.inputs += 1;
        if let Some(&at) = sent.at.get(&client_seq) {
            s.client_to_receive.push(input as f64 - at as f64);
        }
        s.receive_to_teleop.push(teleop_pub as f64 - input as f64);
        let feet = o.feet.first_certain(input);
        let joints = o.joints.first_certain(input);
        let wire = o.wire.get(&input).map(|&us| input + u64::from(us) * 1000);
        if feet.is_none() || joints.is_none() {
            s.uncertain += 1;
        }
        if wire.is_none() {
            s.not_on_wire += 1;
            if times
                .get(i + 1)
                .is_some_and(|&next| next - input <= FRAME_SLOT_NS)
            {
                s.superseded_in_slot += 1;
            }
        }
        if let Some(f) = feet {
            s.teleop_to_gait.push(f as f64 - teleop_pub as f64);
        }
        if let (Some(f), Some(j)) = (feet, joints) {
            s.gait_to_ik.push(j as f64 - f as f64);
        }
        if let (Some(j), Some(w)) = (joints, wire) {
            s.ik_to_wire.push(w as f64 - j as f64);
        }
        if let Some(w) = wire {
            s.total.push(w as f64 - input as f64);
        }
    }
    s
}

/// The table of the run (printed by the caller after the stop note).
fn report(
    seconds: f64,
    o: &Observed,
    late: &[f64],
    fifo: bool,
    sent: &Sent,
    status: Option<&serde_json::Value>,
) -> Table {
    let mut st = stages(o, sent);
    let total = Summary::of(&mut st.total);
    let mut t = Table::new(
        format!(
            "input to wire through the process set ({seconds:.0} s, a line every {} ms at a random phase, first {WARMUP_LINES} lines not counted; bus protocol {})",
            LINE_PERIOD_NS / 1_000_000,
            protocol_arg().unwrap_or_else(|| "auto (configured)".into())
        ),
        Unit::Ms,
    );
    t.row(
        "client write → teleop receive (loopback TCP, not in total)",
        Summary::of(&mut st.client_to_receive),
    )
    .row(
        "input → TeleopCommand published",
        Summary::of(&mut st.receive_to_teleop),
    )
    .row(
        "teleop → gait (first FootTargets with the input)",
        Summary::of(&mut st.teleop_to_gait),
    )
    .row(
        "gait → ik (first JointTargets with the input)",
        Summary::of(&mut st.gait_to_ik),
    )
    .row(
        "ik → first target frame on the wire",
        Summary::of(&mut st.ik_to_wire),
    )
    .row("total: input → wire (BusStats.input_to_wire)", total);

    let feet_interval = Summary::of(&mut o.feet.intervals.clone());
    let cycle = Summary::of(&mut o.cycles.clone());
    let timer = Summary::of(&mut late.to_vec());
    t.row(
        "FootTargets interval (ticks and command steps)",
        feet_interval,
    )
    .row("baseline: bus full-update cycle", cycle)
    .row(
        format!(
            "baseline: timer wake-up lateness, 1 ms period{}",
            if fifo {
                ", SCHED_FIFO"
            } else {
                ", normal priority"
            }
        ),
        timer,
    );
    t.ratio_to_recorded(
        "total / the fixed-period design (recorded at 414e666)",
        total,
        FIXED_PERIOD_NS,
    )
    .ratio_to("bus cycle / 9.0 ms floor", cycle, 9.0e6);

    let bus_delta = |f: fn(&BusStats) -> u64| match (o.first_bus, o.last_bus) {
        (Some(a), Some(b)) => f(&b).saturating_sub(f(&a)),
        _ => 0,
    };
    t.note(format!(
        "inputs counted {}, reported by the bus {}, superseded before reaching the wire {} \
         ({} by a newer input within one frame slot), first gait/ik sample uncertain (observer \
         gap) {}; lines sent {}, rejected {}, status lines {}",
        st.inputs,
        st.total.len(),
        st.not_on_wire,
        st.superseded_in_slot,
        st.uncertain,
        sent.at.len(),
        sent.errors,
        sent.status_lines
    ));
    t.note(format!(
        "samples observed: TeleopCommand {}, FootTargets {}, JointTargets {}, BusStats cycles {}; \
         seq gaps seen (observer too slow): {} / {} / {}",
        o.teleop_track.samples,
        o.feet.samples,
        o.joints.samples,
        o.cycles.len(),
        o.teleop_track.gaps,
        o.feet.gaps,
        o.joints.gaps
    ));
    t.note(format!(
        "bus during the run: missed cycles {}, rule violations {}, read timeouts {}, collisions {}",
        bus_delta(|b| b.missed_cycles),
        bus_delta(|b| b.rule_violations),
        bus_delta(|b| b.timeouts),
        bus_delta(|b| b.collisions)
    ));
    if let Some(bus) = status.and_then(|s| s.get("bus")) {
        t.note(format!(
            "cross-check, `hexapod status` (its own recent window): input-to-wire p50 {} ms, p99 {} ms",
            bus["latency_p50_ms"], bus["latency_p99_ms"]
        ));
    }
    if let Some(tot) = total {
        t.note(format!(
            "goals (issue 10): p50 {:.3} ms ≤ 1 ms {}; p99 {:.3} ms ≤ 2 ms {}; stretch p99 ≤ 1 ms {}; \
             no input superseded unless by a newer one within a frame slot: {} of {} otherwise, {}",
            tot.median / 1e6,
            verdict(tot.median <= 1e6),
            tot.p99 / 1e6,
            verdict(tot.p99 <= 2e6),
            verdict(tot.p99 <= 1e6),
            st.not_on_wire - st.superseded_in_slot,
            st.inputs,
            verdict(st.not_on_wire == st.superseded_in_slot)
        ));
    } else {
        t.note("goal: not evaluated, the bus reported no input-to-wire latency");
    }
    t
}
