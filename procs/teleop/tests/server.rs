//! The teleop server over real TCP on loopback: bad input of every kind is refused, counted
//! and answered, and the server keeps serving the controlling client.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::thread;
use std::time::{Duration, Instant};

use hexapod_teleop::protocol::{self, CommandLine, StatusLine};
use hexapod_teleop::server::{
    bind_reuseport, CommandSink, Server, ServerCounters, ServerSettings, StatusSource,
};
use shm_types::Motion;

struct Sink(mpsc::Sender<CommandLine>);

impl CommandSink for Sink {
    fn publish(&mut self, command: &CommandLine, _receive_ns: u64) {
        let _ = self.0.send(*command);
    }
}

struct FixedStatus;

impl StatusSource for FixedStatus {
    fn status(&mut self, _now_ns: u64) -> StatusLine {
        StatusLine {
            gait: "tripod".into(),
            bus_cycle_us: 9000,
            ..StatusLine::default()
        }
    }
}

struct Running {
    addr: SocketAddr,
    commands: mpsc::Receiver<CommandLine>,
    stop: Arc<AtomicBool>,
    thread: Option<thread::JoinHandle<ServerCounters>>,
}

impl Running {
    fn start(edit: impl FnOnce(&mut ServerSettings)) -> Self {
        let cfg = rt_config::Config::default();
        let mut settings = ServerSettings::from_config(&cfg);
        settings.hello_timeout = Duration::from_millis(300);
        edit(&mut settings);
        let listener = bind_reuseport("127.0.0.1:0".parse().unwrap()).unwrap();
        let mut server = Server::new(listener, settings).unwrap();
        let addr = server.local_addr().unwrap();
        let (tx, commands) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = thread::spawn(move || {
            let epoch = Instant::now();
            let now = move || epoch.elapsed().as_nanos() as u64 + 1;
            let mut sink = Sink(tx);
            let mut status = FixedStatus;
            while !flag.load(Ordering::Relaxed) {
                server
                    .poll(Duration::from_millis(10), &now, &mut sink, &mut status)
                    .unwrap();
            }
            server.counters()
        });
        Self {
            addr,
            commands,
            stop,
            thread: Some(thread),
        }
    }

    fn stop(mut self) -> ServerCounters {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().unwrap().join().unwrap()
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn command(seq: u64, vx: f64) -> String {
    protocol::command_line(&CommandLine {
        seq,
        motion: Motion {
            vx,
            ..Motion::stand(0.07)
        },
        gait: None,
    })
}

struct Client {
    stream: TcpStream,
    reader: BufReader<TcpStream>,
}

impl Client {
    fn connect(addr: SocketAddr) -> Self {
        let stream = TcpStream::connect(addr).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let reader = BufReader::new(stream.try_clone().unwrap());
        Self { stream, reader }
    }

    fn send(&mut self, text: &str) {
        self.stream.write_all(text.as_bytes()).unwrap();
    }

    /// Reads lines until one that is not a status line; returns it.
    fn next_reply(&mut self) -> serde_json::Value {
        loop {
            let mut line = String::new();
            let n = self.reader.read_line(&mut line).unwrap();
            assert!(n > 0, "connection closed while waiting for a reply");
            let v: serde_json::Value = serde_json::from_str(&line).unwrap();
            if v.get("ack").is_none() {
                return v;
            }
        }
    }

    /// Reads status lines until one acknowledges `seq`.
    fn wait_ack(&mut self, seq: u64) {
        loop {
            let mut line = String::new();
            let n = self.reader.read_line(&mut line).unwrap();
            assert!(n > 0, "connection closed while waiting for ack {seq}");
            let v: serde_json::Value = serde_json::from_str(&line).unwrap();
            if v.get("ack").and_then(|a| a.as_u64()) == Some(seq) {
                return;
            }
        }
    }

    fn closed(&mut self) -> bool {
        let mut rest = Vec::new();
        match self.reader.read_to_end(&mut rest) {
            Ok(_) => true,
            Err(e) => e.kind() == std::io::ErrorKind::ConnectionReset,
        }
    }
}

fn recv_seq(rx: &mpsc::Receiver<CommandLine>) -> u64 {
    rx.recv_timeout(Duration::from_secs(5))
        .expect("a published command")
        .seq
}

#[test]
fn every_kind_of_bad_line_is_answered_counted_and_the_session_goes_on() {
    let server = Running::start(|_| {});
    let mut c = Client::connect(server.addr);
    c.send(&command(1, 0.02));
    assert_eq!(recv_seq(&server.commands), 1);

    let bad: &[(&str, &str)] = &[
        ("{\"v\":1,\"seq\":2,\n", "malformed"),
        (
            "{\"v\":1,\"seq\":3,\"vx\":0,\"vy\":0,\"yaw_rate\":0,\"height\":0.07,\"yaw\":0,\"pitch\":0,\"roll\":0,\"warp\":9}\n",
            "malformed",
        ),
        (
            "{\"v\":1,\"seq\":4,\"vx\":NaN,\"vy\":0,\"yaw_rate\":0,\"height\":0.07,\"yaw\":0,\"pitch\":0,\"roll\":0}\n",
            "malformed",
        ),
        (
            "{\"v\":1,\"seq\":5,\"vx\":1e400,\"vy\":0,\"yaw_rate\":0,\"height\":0.07,\"yaw\":0,\"pitch\":0,\"roll\":0}\n",
            "malformed",
        ),
        (
            "{\"v\":1,\"seq\":6,\"vx\":3.0,\"vy\":0,\"yaw_rate\":0,\"height\":0.07,\"yaw\":0,\"pitch\":0,\"roll\":0}\n",
            "out_of_range",
        ),
        (
            "{\"v\":1,\"seq\":7,\"vx\":0,\"vy\":0,\"yaw_rate\":0,\"height\":0.07,\"yaw\":0,\"pitch\":0,\"roll\":0,\"gait\":\"moonwalk\"}\n",
            "unknown_gait",
        ),
    ];
    for (line, kind) in bad {
        c.send(line);
        let reply = c.next_reply();
        assert_eq!(reply["error"], *kind, "{line}");
    }
    // A 1 MB line: refused once, and the next line is served.
    let big = "x".repeat(1 << 20);
    c.send(&big);
    c.send("\n");
    assert_eq!(c.next_reply()["error"], "too_long");
    c.send(&command(8, 0.03));
    assert_eq!(recv_seq(&server.commands), 8);
    c.wait_ack(8);
    assert!(
        server.commands.try_recv().is_err(),
        "no bad line was published"
    );

    drop(c);
    thread::sleep(Duration::from_millis(50));
    let counters = server.stop();
    assert_eq!(counters.lines.accepted, 2);
    assert_eq!(counters.lines.malformed, 4);
    assert_eq!(counters.lines.out_of_range, 1);
    assert_eq!(counters.lines.unknown_gait, 1);
    assert_eq!(counters.lines.too_long, 1);
}

#[test]
fn a_flood_is_limited_and_the_robot_keeps_the_valid_commands() {
    let server = Running::start(|s| s.max_lines_per_s = 200);
    let mut c = Client::connect(server.addr);
    // 10 000 valid lines as fast as the socket takes them (well over 10 000 lines/s).
    let mut burst = String::new();
    for seq in 1..=10_000 {
        burst.push_str(&command(seq, 0.01));
    }
    let t0 = Instant::now();
    c.send(&burst);
    let sent_in = t0.elapsed();
    c.send(&command(20_000, 0.02));
    // Read replies until the flood error arrives.
    assert_eq!(c.next_reply()["error"], "rate_limited");
    let mut published = 0u64;
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        match server.commands.recv_timeout(Duration::from_millis(300)) {
            Ok(_) => published += 1,
            Err(_) => break,
        }
    }
    let elapsed = t0.elapsed().as_secs_f64().max(sent_in.as_secs_f64());
    // Burst plus the rate over the time the flood took to arrive; never the whole flood.
    let allowed = 51.0 + 200.0 * (elapsed + 0.5);
    assert!(
        published >= 1 && (published as f64) < allowed.min(9_999.0),
        "{published}"
    );
    drop(c);
    let counters = server.stop();
    assert!(counters.lines.rate_limited > 0);
    assert_eq!(
        counters.lines.accepted + counters.lines.rate_limited,
        10_001
    );
}

#[test]
fn a_second_client_is_refused_and_a_silent_one_is_dropped() {
    let server = Running::start(|_| {});
    // A client that connects and says nothing holds the robot only for the hello timeout.
    let mut silent = Client::connect(server.addr);
    let notice = silent.next_reply();
    assert_eq!(notice["notice"], "timeout");
    assert!(silent.closed());
    // A client that drives keeps it: a second one is refused.
    let mut c = Client::connect(server.addr);
    c.send(&command(1, 0.02));
    assert_eq!(recv_seq(&server.commands), 1);
    c.wait_ack(1);
    let mut second = Client::connect(server.addr);
    let refused = second.next_reply();
    assert_eq!(refused["notice"], "refused");
    assert!(second.closed());
    drop(c);
    let counters = server.stop();
    assert_eq!(counters.refused, 1);
    assert_eq!(counters.timeouts, 1);
}

/// Issue 25: one silent connection after the other held the one slot, each for the hello
/// timeout, and refused the real client meanwhile. A newcomer now replaces a client that has
/// not driven yet.
#[test]
fn silent_connections_cannot_keep_a_real_client_out() {
    for token in [None, Some("correct horse battery")] {
        let server = Running::start(|s| {
            s.hello_timeout = Duration::from_secs(5);
            s.token = token.map(str::to_owned);
        });
        let mut silent: Vec<Client> = (0..5).map(|_| Client::connect(server.addr)).collect();
        thread::sleep(Duration::from_millis(50));
        let t0 = Instant::now();
        let mut real = Client::connect(server.addr);
        if let Some(t) = token {
            real.send(&protocol::hello_line(t));
        }
        real.send(&command(1, 0.02));
        assert_eq!(recv_seq(&server.commands), 1);
        real.wait_ack(1);
        let took = t0.elapsed();
        assert!(took < Duration::from_secs(2), "{took:?}");
        // Each silent one was told why it lost the slot.
        for s in silent.iter_mut() {
            assert_eq!(s.next_reply()["notice"], "replaced");
        }
        // A silent newcomer cannot replace a client that drives.
        let mut late = Client::connect(server.addr);
        assert_eq!(late.next_reply()["notice"], "refused");
        drop(real);
        let counters = server.stop();
        eprintln!("token {token:?}: the real client drove {took:?} after 5 silent connections");
        assert_eq!(counters.displaced, 5, "{counters:?}");
        assert_eq!(counters.refused, 1, "{counters:?}");
    }
}

#[test]
fn a_client_sending_only_garbage_is_dropped_at_the_idle_timeout() {
    // Issue 13, defect 5: rejected lines used to reset the idle timer, so one bad line now
    // and then held the robot (and every real client out) for ever.
    let server = Running::start(|s| s.idle_timeout = Duration::from_millis(600));
    let mut garbage = Client::connect(server.addr);
    garbage.send(&command(1, 0.02));
    assert_eq!(recv_seq(&server.commands), 1);
    let t0 = Instant::now();
    let mut seq = 1;
    let mut dropped = false;
    while t0.elapsed() < Duration::from_secs(10) {
        // Rejected lines, faster than the idle timeout.
        let _ = garbage.stream.write_all(b"not json\n");
        thread::sleep(Duration::from_millis(150));
        // A real client: refused while the garbage client holds the robot.
        let mut real = Client::connect(server.addr);
        seq += 1;
        real.send(&command(seq, 0.02));
        if let Ok(c) = server.commands.recv_timeout(Duration::from_millis(200)) {
            assert_eq!(c.seq, seq);
            dropped = true;
            break;
        }
    }
    assert!(dropped, "a client sending only rejected lines kept control");
    drop(garbage);
    let counters = server.stop();
    assert_eq!(counters.timeouts, 1);
    assert!(counters.lines.malformed >= 2, "{counters:?}");
}

#[test]
fn take_over_mode_hands_control_to_the_newcomer() {
    let server = Running::start(|s| s.takeover = true);
    let mut first = Client::connect(server.addr);
    first.send(&command(1, 0.01));
    assert_eq!(recv_seq(&server.commands), 1);
    let mut second = Client::connect(server.addr);
    second.send(&command(2, 0.02));
    assert_eq!(recv_seq(&server.commands), 2);
    assert_eq!(first.next_reply()["notice"], "taken_over");
    drop(second);
    assert_eq!(server.stop().takeovers, 1);
}

#[test]
fn a_token_server_needs_the_right_hello() {
    let server = Running::start(|s| s.token = Some("open-sesame".into()));
    let mut wrong = Client::connect(server.addr);
    wrong.send(&protocol::hello_line("guess"));
    assert_eq!(wrong.next_reply()["error"], "bad_token");
    assert!(wrong.closed());

    let mut early = Client::connect(server.addr);
    early.send(&command(1, 0.01));
    assert_eq!(early.next_reply()["error"], "not_authenticated");
    assert!(early.closed());

    let mut right = Client::connect(server.addr);
    right.send(&protocol::hello_line("open-sesame"));
    assert_eq!(right.next_reply()["notice"], "hello");
    right.send(&command(2, 0.01));
    assert_eq!(recv_seq(&server.commands), 2);
    assert!(
        server.commands.try_recv().is_err(),
        "no unauthenticated command was published"
    );
    drop(right);
    let counters = server.stop();
    assert_eq!(counters.lines.bad_token, 1);
    assert_eq!(counters.lines.not_authenticated, 1);
}

#[test]
fn two_instances_share_the_port_for_a_make_before_break_swap() {
    let old = Running::start(|_| {});
    // A second listener on the same port while the first runs (SO_REUSEPORT).
    let second = bind_reuseport(old.addr).expect("the port is shareable");
    assert_eq!(second.local_addr().unwrap(), old.addr);
    drop(second);
    old.stop();
}
