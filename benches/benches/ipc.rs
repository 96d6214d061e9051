//! IPC hop bench (issue 6): one `JointTargets` sample between two processes.
//!
//! Cases, all measured in the same run so the ratios compare like with like:
//!
//! - `latest() read`: the bus thread's non-blocking read of the newest sample
//!   (`shm_types::ipc::latest`), with one new sample waiting and with nothing new. One call per
//!   timing; the timer's own cost is measured and shown on its own row.
//! - `iceoryx2 busy poll`: ping-pong with a child process; both sides poll `receive()` without
//!   blocking. After 1000 empty polls a side yields the CPU between polls, so on a machine with
//!   fewer free cores than spinners the peer still runs (on an idle multi-core machine a hop
//!   finishes long before that and the loop is pure spinning).
//! - `iceoryx2 event wake-up`: the same, but each side sleeps in a WaitSet on the peer's
//!   event service and the sender notifies after publishing (the ik pattern).
//! - `unix socket`: the same 280 payload bytes over a connected `UnixStream`, blocking reads,
//!   encoded and decoded field by field on both sides (a socket cannot carry the struct itself).
//!
//! The three hop cases run twice: with normal scheduling, and as the production bus runs
//! (`rt_config::rt::apply`: SCHED_FIFO priority 50, the parent's measuring thread pinned to CPU 0
//! and the echo child to CPU 1), when the machine has two CPUs and the OS permits it. Busy
//! polling only means something when each side owns a CPU; on a loaded machine with normal
//! scheduling it measures the scheduler instead.
//!
//! Hops are round-trip time / 2. Run with `cargo bench -p hexapod-benches --bench ipc`; without
//! `--bench` (under `cargo test`) it runs a few iterations as a smoke test.

use std::io::{Read, Write};
use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixListener, UnixStream};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_types::ipc::{self, Ipc, Wake};
use shm_types::{Instance, JointTargets, Stamp, Topic, JOINTS_PER_LEG, LEGS};

use hexapod_benches::{bench_mode, timer_cost, verdict, Machine, Summary, Table, Unit};

const ROLE_ENV: &str = "HEXAPOD_IPC_BENCH_ROLE";
const PARENT_PID_ENV: &str = "HEXAPOD_IPC_BENCH_PARENT";
const ROLE_BUSY: &str = "iceoryx2-busy";
const ROLE_EVENT: &str = "iceoryx2-event";
const ROLE_SOCKET: &str = "unix-socket";
/// Set to "1" when the child must run SCHED_FIFO on [`CHILD_CPU`].
const RT_ENV: &str = "HEXAPOD_IPC_BENCH_RT";
/// SCHED_FIFO priority of both sides in the real-time run.
const RT_PRIORITY: u8 = 50;
/// CPU of the parent's measuring thread in the real-time run.
const PARENT_CPU: usize = 0;
/// CPU of the echo child in the real-time run.
const CHILD_CPU: usize = 1;
/// `seq` of the sample that tells an iceoryx2 echo child to stop.
const STOP_SEQ: u64 = u64::MAX;
/// Polls before a busy-polling side starts yielding the CPU between polls.
const SPINS_BEFORE_YIELD: u32 = 1000;
/// A hop that takes longer than this means the peer is gone: abort instead of hanging.
const GIVE_UP: Duration = Duration::from_secs(10);
/// Encoded size of a `JointTargets` on the socket: stamp, angles, status and clamp bytes.
const WIRE_LEN: usize = 3 * 8 + LEGS * JOINTS_PER_LEG * 8 + 2 * LEGS;

struct Plan {
    warmup: usize,
    hops: usize,
    reads: usize,
}

fn main() {
    // iceoryx2 warns on every start that no config file exists; only errors matter here.
    set_log_level(LogLevel::Error);
    if let Ok(role) = std::env::var(ROLE_ENV) {
        if let Err(e) = child(&role) {
            eprintln!("ipc bench child {role}: {e}");
            std::process::exit(1);
        }
        return;
    }
    let plan = if bench_mode() {
        Plan {
            warmup: 2_000,
            hops: 20_000,
            reads: 200_000,
        }
    } else {
        Plan {
            warmup: 10,
            hops: 100,
            reads: 1_000,
        }
    };
    if let Err(e) = run(&plan) {
        eprintln!("ipc bench failed: {e}");
        std::process::exit(1);
    }
}

type BoxError = Box<dyn std::error::Error>;

fn bench_instance(tag: &str) -> Result<Instance, BoxError> {
    Ok(Instance::new(&format!(
        "bench-{}-{tag}",
        std::process::id()
    ))?)
}

fn child_instances(parent_pid: &str) -> Result<(Instance, Instance), BoxError> {
    Ok((
        Instance::new(&format!("bench-{parent_pid}-ping"))?,
        Instance::new(&format!("bench-{parent_pid}-pong"))?,
    ))
}

fn rt_settings(cpu: usize) -> rt_config::RtSettings {
    rt_config::RtSettings {
        priority: Some(RT_PRIORITY),
        cpus: vec![cpu],
        mlockall: false,
    }
}

struct Hops {
    busy: Stats,
    event: Stats,
    socket: Stats,
}

/// Pins the calling thread and makes it SCHED_FIFO (the production bus set-up), after its
/// echo child was started: a child inherits its parent thread's affinity, so it must be
/// started before the parent pins itself.
fn go_real_time(cpu: usize) -> Result<(), BoxError> {
    let report = rt_config::rt::apply(&rt_settings(cpu));
    if report.fully_applied() {
        Ok(())
    } else {
        Err(format!("real-time set-up refused: {report}").into())
    }
}

/// Runs one hop case on a fresh thread, so that the real-time set-up of one case ends with it
/// (iceoryx2 `ipc` ports are `!Send`: the thread opens its own node and ports).
fn on_own_thread(plan: &Plan, rt: bool, role: &'static str) -> Result<Stats, String> {
    std::thread::scope(|scope| {
        scope
            .spawn(|| -> Result<Stats, String> {
                let run = || -> Result<Stats, BoxError> {
                    if role == ROLE_SOCKET {
                        return socket_hops(plan, rt);
                    }
                    let node = ipc::create_node::<Ipc>(
                        "ipc-bench",
                        &bench_instance("hops")?,
                        SignalHandlingMode::Disabled,
                    )?;
                    iceoryx_hops(&node, role, plan, rt)
                };
                run().map_err(|e| e.to_string())
            })
            .join()
            .map_err(|_| "hop thread panicked".to_string())?
    })
}

/// The three hop cases.
fn hop_cases(plan: &Plan, rt: bool) -> Result<Hops, String> {
    Ok(Hops {
        busy: on_own_thread(plan, rt, ROLE_BUSY)?,
        event: on_own_thread(plan, rt, ROLE_EVENT)?,
        socket: on_own_thread(plan, rt, ROLE_SOCKET)?,
    })
}

fn run(plan: &Plan) -> Result<(), BoxError> {
    let machine = Machine::start();
    let node = ipc::create_node::<Ipc>(
        "ipc-bench",
        &bench_instance("main")?,
        SignalHandlingMode::Disabled,
    )?;
    let mut t = Table::new(
        format!(
            "IPC hop: one JointTargets ({} bytes) between two processes; hop = round trip / 2",
            core::mem::size_of::<JointTargets>()
        ),
        Unit::Us,
    );

    t.row("Instant::now() pair (timer cost)", timer_cost(plan.reads));
    let (fresh, idle) = latest_read(&node, plan)?;
    t.row("latest() read, 1 new sample", Some(fresh));
    t.row("latest() read, nothing new", Some(idle));

    let normal = hop_cases(plan, false)?;
    t.row("iceoryx2 hop, busy poll", Some(normal.busy));
    t.row("iceoryx2 hop, event wake-up", Some(normal.event));
    t.row("unix socket hop", Some(normal.socket));

    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let rt = if cpus >= 2 {
        match hop_cases(plan, true) {
            Ok(h) => {
                t.row("iceoryx2 hop, busy poll [fifo]", Some(h.busy));
                t.row("iceoryx2 hop, event wake-up [fifo]", Some(h.event));
                t.row("unix socket hop [fifo]", Some(h.socket));
                Some(h)
            }
            Err(e) => {
                t.note(format!("real-time run skipped: {e}"));
                None
            }
        }
    } else {
        t.note("real-time run skipped: needs two CPUs");
        None
    };

    let ratios = |t: &mut Table, label: &str, h: &Hops| {
        t.ratio(
            format!("unix socket / iceoryx2 busy poll{label}"),
            Some(h.socket),
            Some(h.busy),
        );
        t.ratio(
            format!("unix socket / iceoryx2 event{label}"),
            Some(h.socket),
            Some(h.event),
        );
    };
    ratios(&mut t, "", &normal);
    if let Some(h) = &rt {
        ratios(&mut t, " [fifo]", h);
    }
    t.note(format!(
        "{} hops and {} reads per case ({} warm-up); [fifo]: both sides SCHED_FIFO {RT_PRIORITY}, \
         pinned to CPUs {PARENT_CPU} and {CHILD_CPU}",
        plan.hops, plan.reads, plan.warmup
    ));
    let goal = |t: &mut Table, label: &str, h: &Hops| {
        let busy = h.socket.median / h.busy.median.max(1.0);
        t.note(format!(
            "goal: iceoryx2 busy-poll hop at least 10× faster than the Unix socket at p50{label}: \
             {busy:.1}×, {}",
            verdict(busy >= 10.0)
        ));
    };
    goal(&mut t, "", &normal);
    if let Some(h) = &rt {
        goal(&mut t, " [fifo]", h);
    }
    t.note(format!(
        "goal: the bus thread's latest-sample read under 1 µs p99: {:.3} µs, {}",
        fresh.p99 / 1e3,
        verdict(fresh.p99 < 1_000.0)
    ));
    t.note(machine.line());
    t.print();
    Ok(())
}

/// Hop and read times of one case, ns.
type Stats = Summary;

fn stats(samples: Vec<u64>) -> Result<Stats, BoxError> {
    Summary::of_u64(&samples).ok_or_else(|| "no samples".into())
}

// ---------------------------------------------------------------------------------------------
// Cases

fn elapsed_ns(since: Instant) -> u64 {
    u64::try_from(since.elapsed().as_nanos()).unwrap_or(u64::MAX)
}

fn targets(seq: u64) -> JointTargets {
    let mut t = JointTargets {
        stamp: Stamp {
            seq,
            input_time_ns: seq,
            publish_time_ns: seq,
        },
        ..JointTargets::default()
    };
    for (leg, joints) in t.angles.iter_mut().enumerate() {
        for (joint, a) in joints.iter_mut().enumerate() {
            *a = (seq % 1000) as f64 * 1e-3 + leg as f64 * 0.1 + joint as f64 * 0.01;
        }
    }
    t
}

/// The bus thread's read: `latest()` on a subscriber, timed per call.
fn latest_read(node: &Node<Ipc>, plan: &Plan) -> Result<(Stats, Stats), BoxError> {
    let instance = bench_instance("latest")?;
    let service = ipc::open_publish_subscribe::<Ipc, JointTargets>(node, &instance)?;
    let publisher = ipc::publisher(&service)?;
    let subscriber = ipc::subscriber(&service)?;
    let mut fresh = Vec::with_capacity(plan.reads);
    let mut idle = Vec::with_capacity(plan.reads);
    for i in 0..(plan.warmup + plan.reads) as u64 {
        publisher.send_copy(targets(i + 1))?;
        let t = Instant::now();
        let got = ipc::latest(&subscriber)?;
        let dt = elapsed_ns(t);
        if got.map(|g| g.stamp.seq) != Some(i + 1) {
            return Err(format!("latest() returned {got:?} for sample {}", i + 1).into());
        }
        let t = Instant::now();
        let none = ipc::latest(&subscriber)?;
        let dt_idle = elapsed_ns(t);
        if none.is_some() {
            return Err("latest() returned a sample twice".into());
        }
        if i as usize >= plan.warmup {
            fresh.push(dt);
            idle.push(dt_idle);
        }
    }
    Ok((stats(fresh)?, stats(idle)?))
}

fn spawn_child(role: &str, rt: bool) -> Result<Child, BoxError> {
    Ok(Command::new(std::env::current_exe()?)
        .env(ROLE_ENV, role)
        .env(RT_ENV, if rt { "1" } else { "0" })
        .env(PARENT_PID_ENV, std::process::id().to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()?)
}

fn wait_child(mut child: Child) -> Result<(), BoxError> {
    let status = child.wait()?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("child exited with {status}").into())
    }
}

/// Polls `subscriber` until a sample arrives: spin first, then yield between polls.
fn poll_receive(subscriber: &Subscriber<Ipc, JointTargets, ()>) -> Result<JointTargets, BoxError> {
    let start = Instant::now();
    let mut spins = 0u32;
    loop {
        if let Some(sample) = subscriber.receive()? {
            return Ok(*sample.payload());
        }
        if spins < SPINS_BEFORE_YIELD {
            spins += 1;
            std::hint::spin_loop();
        } else {
            std::thread::yield_now();
            if start.elapsed() > GIVE_UP {
                return Err("no sample from the peer".into());
            }
        }
    }
}

struct Side {
    publisher: Publisher<Ipc, JointTargets, ()>,
    subscriber: Subscriber<Ipc, JointTargets, ()>,
    notifier: iceoryx2::port::notifier::Notifier<Ipc>,
    listener: iceoryx2::port::listener::Listener<Ipc>,
}

/// Opens one side of the ping-pong: publish on `out`, receive on `inp`, each with its event.
fn open_side(node: &Node<Ipc>, out: &Instance, inp: &Instance) -> Result<Side, BoxError> {
    let out_service = ipc::open_publish_subscribe::<Ipc, JointTargets>(node, out)?;
    let in_service = ipc::open_publish_subscribe::<Ipc, JointTargets>(node, inp)?;
    let out_event = ipc::open_event(node, out, Topic::JointTargets)?;
    let in_event = ipc::open_event(node, inp, Topic::JointTargets)?;
    Ok(Side {
        publisher: ipc::publisher(&out_service)?,
        subscriber: ipc::subscriber(&in_service)?,
        notifier: ipc::notifier(&out_event)?,
        listener: ipc::listener(&in_event)?,
    })
}

/// Waits for the event, then takes the sample it announced.
fn event_receive(
    side: &Side,
    waitset: &WaitSet<Ipc>,
    guard: &WaitSetGuard<'_, '_, Ipc>,
) -> Result<JointTargets, BoxError> {
    let start = Instant::now();
    loop {
        // A notification may be consumed together with an earlier one; check the queue first.
        if let Some(sample) = side.subscriber.receive()? {
            return Ok(*sample.payload());
        }
        match ipc::wait_for_notification(waitset, guard, &side.listener, GIVE_UP)? {
            Wake::Notified { .. } => {}
            other => return Err(format!("wait ended with {other:?}").into()),
        }
        if start.elapsed() > GIVE_UP {
            return Err("no sample from the peer".into());
        }
    }
}

fn iceoryx_hops(node: &Node<Ipc>, role: &str, plan: &Plan, rt: bool) -> Result<Stats, BoxError> {
    let event_mode = role == ROLE_EVENT;
    let (ping, pong) = child_instances(&std::process::id().to_string())?;
    let side = open_side(node, &ping, &pong)?;
    let waitset = ipc::waitset::<Ipc>(SignalHandlingMode::Disabled)?;
    let guard = waitset.attach_notification(&side.listener)?;
    let child = spawn_child(role, rt)?;

    // Ready when the child's subscriber and publisher are connected.
    let ping_service = ipc::open_publish_subscribe::<Ipc, JointTargets>(node, &ping)?;
    let pong_service = ipc::open_publish_subscribe::<Ipc, JointTargets>(node, &pong)?;
    let start = Instant::now();
    while ping_service.dynamic_config().number_of_subscribers() < 1
        || pong_service.dynamic_config().number_of_publishers() < 1
    {
        if start.elapsed() > GIVE_UP {
            return Err("echo child did not connect".into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    if rt {
        go_real_time(PARENT_CPU)?;
    }

    let mut samples = Vec::with_capacity(plan.hops);
    for i in 0..(plan.warmup + plan.hops) as u64 {
        let msg = targets(i + 1);
        let t = Instant::now();
        side.publisher.send_copy(msg)?;
        let back = if event_mode {
            side.notifier.notify()?;
            event_receive(&side, &waitset, &guard)?
        } else {
            poll_receive(&side.subscriber)?
        };
        let dt = elapsed_ns(t);
        if back.stamp.seq != msg.stamp.seq || back.angles != msg.angles {
            return Err(format!("echo mismatch at {}", i + 1).into());
        }
        if i as usize >= plan.warmup {
            samples.push(dt / 2);
        }
    }
    side.publisher.send_copy(targets(STOP_SEQ))?;
    side.notifier.notify()?;
    wait_child(child)?;
    stats(samples)
}

fn encode(t: &JointTargets, out: &mut [u8; WIRE_LEN]) {
    let mut at = 0;
    let mut put = |bytes: &[u8]| {
        out[at..at + bytes.len()].copy_from_slice(bytes);
        at += bytes.len();
    };
    put(&t.stamp.seq.to_le_bytes());
    put(&t.stamp.input_time_ns.to_le_bytes());
    put(&t.stamp.publish_time_ns.to_le_bytes());
    for a in t.angles.iter().flatten() {
        put(&a.to_le_bytes());
    }
    put(&t.ik_status);
    put(&t.clamp_flags);
}

fn decode(buf: &[u8; WIRE_LEN]) -> JointTargets {
    let mut at = 0;
    let mut take8 = || {
        let mut b = [0u8; 8];
        b.copy_from_slice(&buf[at..at + 8]);
        at += 8;
        b
    };
    let mut t = JointTargets::default();
    t.stamp.seq = u64::from_le_bytes(take8());
    t.stamp.input_time_ns = u64::from_le_bytes(take8());
    t.stamp.publish_time_ns = u64::from_le_bytes(take8());
    for a in t.angles.iter_mut().flatten() {
        *a = f64::from_le_bytes(take8());
    }
    let tail = WIRE_LEN - 2 * LEGS;
    t.ik_status.copy_from_slice(&buf[tail..tail + LEGS]);
    t.clamp_flags.copy_from_slice(&buf[tail + LEGS..]);
    t
}

fn socket_name(parent_pid: &str) -> Result<SocketAddr, BoxError> {
    Ok(SocketAddr::from_abstract_name(format!(
        "hexapod-ipc-bench-{parent_pid}"
    ))?)
}

fn socket_hops(plan: &Plan, rt: bool) -> Result<Stats, BoxError> {
    let listener = UnixListener::bind_addr(&socket_name(&std::process::id().to_string())?)?;
    let child = spawn_child(ROLE_SOCKET, rt)?;
    let (mut stream, _) = listener.accept()?;
    stream.set_read_timeout(Some(GIVE_UP))?;
    if rt {
        go_real_time(PARENT_CPU)?;
    }
    let mut out = [0u8; WIRE_LEN];
    let mut inp = [0u8; WIRE_LEN];
    let mut samples = Vec::with_capacity(plan.hops);
    for i in 0..(plan.warmup + plan.hops) as u64 {
        let msg = targets(i + 1);
        let t = Instant::now();
        encode(&msg, &mut out);
        stream.write_all(&out)?;
        stream.read_exact(&mut inp)?;
        let back = decode(&inp);
        let dt = elapsed_ns(t);
        if back.stamp.seq != msg.stamp.seq || back.angles != msg.angles {
            return Err(format!("socket echo mismatch at {}", i + 1).into());
        }
        if i as usize >= plan.warmup {
            samples.push(dt / 2);
        }
    }
    drop(stream);
    wait_child(child)?;
    stats(samples)
}

// ---------------------------------------------------------------------------------------------
// The echo child

fn child(role: &str) -> Result<(), BoxError> {
    let parent = std::env::var(PARENT_PID_ENV)?;
    if std::env::var(RT_ENV).is_ok_and(|v| v == "1") {
        go_real_time(CHILD_CPU)?;
    }
    match role {
        ROLE_BUSY | ROLE_EVENT => {
            let (ping, pong) = child_instances(&parent)?;
            let node =
                ipc::create_node::<Ipc>("ipc-bench-echo", &ping, SignalHandlingMode::Disabled)?;
            let side = open_side(&node, &pong, &ping)?;
            let waitset = ipc::waitset::<Ipc>(SignalHandlingMode::Disabled)?;
            let guard = waitset.attach_notification(&side.listener)?;
            loop {
                let msg = if role == ROLE_EVENT {
                    event_receive(&side, &waitset, &guard)?
                } else {
                    poll_receive(&side.subscriber)?
                };
                if msg.stamp.seq == STOP_SEQ {
                    return Ok(());
                }
                side.publisher.send_copy(msg)?;
                if role == ROLE_EVENT {
                    side.notifier.notify()?;
                }
            }
        }
        ROLE_SOCKET => {
            let mut stream = UnixStream::connect_addr(&socket_name(&parent)?)?;
            let mut buf = [0u8; WIRE_LEN];
            loop {
                match stream.read_exact(&mut buf) {
                    Ok(()) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
                    Err(e) => return Err(e.into()),
                }
                let msg = decode(&buf);
                encode(&msg, &mut buf);
                stream.write_all(&buf)?;
            }
        }
        other => Err(format!("unknown role {other}").into()),
    }
}
