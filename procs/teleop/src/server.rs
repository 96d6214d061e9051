//! The TCP server shell: accepts clients, feeds their bytes to a [`Session`], publishes what
//! the session accepts through a [`CommandSink`], and sends status lines from a
//! [`StatusSource`].
//!
//! One thread, non-blocking sockets and `poll(2)`: the server sleeps in the kernel until a
//! client sends, a client connects or the next status line is due. One client controls the
//! robot at a time; another is refused with a notice line, or takes over when configured so.
//! A client that has not driven yet (a correct hello with a token, an accepted command
//! without) holds the slot only until the next one connects (notice `replaced`).
//!
//! The listening socket sets `SO_REUSEPORT`, so a second teleop instance can bind the same
//! port while the first still runs: during a hot swap the port never stops listening, and a
//! client whose connection the old instance closes reconnects at once to the new one.

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsFd;
use std::time::Duration;

use rustix::event::{PollFd, PollFlags, Timespec};
use rustix::net::{AddressFamily, SocketFlags, SocketType};

use crate::protocol::{self, CommandLine, Limits, StatusLine};
use crate::session::{Counters, Output, Session};

/// Receives every accepted command (the process publishes it over iceoryx2).
pub trait CommandSink {
    /// Called once for each accepted command line, with its receive time.
    fn publish(&mut self, command: &CommandLine, receive_ns: u64);
}

/// Provides the robot's side of a status line.
pub trait StatusSource {
    /// The status now; the server fills in `ack`.
    fn status(&mut self, now_ns: u64) -> StatusLine;
}

/// Settings of the server.
#[derive(Debug, Clone)]
pub struct ServerSettings {
    /// What a line may contain.
    pub limits: Limits,
    /// Token of the first line; required on non-loopback addresses.
    pub token: Option<String>,
    /// Flood limit per client. [lines/s]
    pub max_lines_per_s: u32,
    /// A second client takes control instead of being refused.
    pub takeover: bool,
    /// Period of status lines.
    pub status_period: Duration,
    /// Time a new client has to send its first line.
    pub hello_timeout: Duration,
    /// A controlling client that sends no accepted command (or correct hello) this long is
    /// disconnected, so it cannot hold the robot; rejected lines do not count.
    pub idle_timeout: Duration,
}

impl ServerSettings {
    /// The settings of a configuration.
    pub fn from_config(cfg: &rt_config::Config) -> Self {
        let t = &cfg.teleop;
        Self {
            limits: Limits::from_config(cfg),
            token: t.token.clone(),
            max_lines_per_s: t.max_lines_per_s,
            takeover: t.takeover,
            status_period: Duration::from_millis(u64::from(t.status_period_ms)),
            hello_timeout: Duration::from_millis(u64::from(t.hello_timeout_ms)),
            idle_timeout: Duration::from_secs(10),
        }
    }
}

/// Server-wide counters, beyond the per-line ones.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServerCounters {
    /// Lines of all sessions so far, by outcome.
    pub lines: Counters,
    /// Connections accepted as the controlling client.
    pub sessions: u64,
    /// Connections refused because another client controls the robot.
    pub refused: u64,
    /// Controlling clients replaced by a newcomer before they had sent a correct hello (with
    /// a token) or an accepted command (without): a connection that says nothing cannot keep
    /// the one slot from a real client (issue 25).
    pub displaced: u64,
    /// Controlling clients replaced by a newcomer (take-over mode).
    pub takeovers: u64,
    /// Clients dropped for saying nothing in time, or going silent.
    pub timeouts: u64,
    /// Reply or status lines dropped because the client did not read them.
    pub dropped_lines: u64,
    /// Socket errors (accept, read, write) handled by closing the connection.
    pub io_errors: u64,
}

/// Most bytes queued for a client that does not read; beyond, lines are dropped and counted.
const MAX_PENDING_OUT: usize = 64 * 1024;
/// Most reads from one client in one poll round, so a flood cannot starve the rest.
const MAX_READS_PER_ROUND: usize = 16;

struct Client {
    stream: TcpStream,
    peer: SocketAddr,
    session: Session,
    out: Vec<u8>,
    connected_ns: u64,
    last_line_ns: u64,
    next_status_ns: u64,
}

impl Client {
    /// Whether this client has shown it is one: a correct hello where a token is required
    /// (`token`), else an accepted command. Until then a newcomer replaces it, so that
    /// connections that say nothing (or only garbage) cannot hold the one slot: a server
    /// with one client at a time is otherwise starved by one silent connection after the
    /// other, each for the hello timeout.
    fn proven(&self, token: bool) -> bool {
        if token {
            self.session.authenticated()
        } else {
            self.session.counters().accepted > 0
        }
    }
}

/// The teleop TCP server.
pub struct Server {
    listener: Option<TcpListener>,
    settings: ServerSettings,
    client: Option<Client>,
    counters: ServerCounters,
    outputs: Vec<Output>,
    read_buf: Box<[u8]>,
}

impl core::fmt::Debug for Server {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Server")
            .field("listener", &self.listener)
            .field("client", &self.client.as_ref().map(|c| c.peer))
            .field("counters", &self.counters)
            .finish()
    }
}

/// Binds a listening TCP socket with `SO_REUSEADDR` and `SO_REUSEPORT`, non-blocking.
///
/// # Errors
/// The socket calls' errors (for instance the address is in use by a socket without
/// `SO_REUSEPORT`, or belongs to another user).
pub fn bind_reuseport(addr: SocketAddr) -> io::Result<TcpListener> {
    let family = match addr {
        SocketAddr::V4(_) => AddressFamily::INET,
        SocketAddr::V6(_) => AddressFamily::INET6,
    };
    let fd = rustix::net::socket_with(
        family,
        SocketType::STREAM,
        SocketFlags::CLOEXEC | SocketFlags::NONBLOCK,
        None,
    )?;
    rustix::net::sockopt::set_socket_reuseaddr(&fd, true)?;
    rustix::net::sockopt::set_socket_reuseport(&fd, true)?;
    rustix::net::bind(&fd, &addr)?;
    rustix::net::listen(&fd, 16)?;
    Ok(TcpListener::from(fd))
}

impl Server {
    /// A server on `listener` (made non-blocking here).
    ///
    /// # Errors
    /// When the listener cannot be made non-blocking.
    pub fn new(listener: TcpListener, settings: ServerSettings) -> io::Result<Self> {
        listener.set_nonblocking(true)?;
        Ok(Self {
            listener: Some(listener),
            settings,
            client: None,
            counters: ServerCounters::default(),
            outputs: Vec::new(),
            read_buf: vec![0u8; 16 * 1024].into_boxed_slice(),
        })
    }

    /// The address it listens on.
    ///
    /// # Errors
    /// When the server stopped listening, or the socket call fails.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        match &self.listener {
            Some(l) => l.local_addr(),
            None => Err(io::Error::new(io::ErrorKind::NotConnected, "not listening")),
        }
    }

    /// Counters so far (including the current session's lines).
    pub fn counters(&self) -> ServerCounters {
        let mut c = self.counters;
        if let Some(client) = &self.client {
            c.lines.add(client.session.counters());
        }
        c
    }

    /// The controlling client's address, if one is connected and authenticated.
    pub fn controller(&self) -> Option<SocketAddr> {
        self.client
            .as_ref()
            .filter(|c| c.session.authenticated())
            .map(|c| c.peer)
    }

    /// Time the controlling client's last accepted command arrived, if any.
    pub fn last_command_ns(&self) -> Option<u64> {
        self.client
            .as_ref()
            .filter(|c| c.session.counters().accepted > 0)
            .map(|c| c.last_line_ns)
    }

    /// Stops accepting connections (the first step of a swap-out: new clients go to the
    /// other instance listening on the same port).
    pub fn stop_listening(&mut self) {
        self.listener = None;
    }

    /// Tells the controlling client why, then closes its connection.
    pub fn disconnect(&mut self, kind: &str, detail: &str) {
        if let Some(mut c) = self.client.take() {
            let line = protocol::notice_line(kind, detail);
            let _ = c.stream.set_nonblocking(false);
            let _ = c.stream.set_write_timeout(Some(Duration::from_millis(100)));
            let _ = c.stream.write_all(&c.out);
            let _ = c.stream.write_all(line.as_bytes());
            let _ = c.stream.shutdown(std::net::Shutdown::Both);
            self.counters.lines.add(c.session.counters());
        }
    }

    /// Waits up to `max_wait` for something to do, then does it: accepts, reads, publishes,
    /// replies, sends a due status line, drops timed-out clients. `now` reads the clock
    /// (CLOCK_MONOTONIC ns).
    ///
    /// # Errors
    /// Only errors of `poll(2)` itself other than an interruption; client errors close that
    /// client and are counted.
    pub fn poll(
        &mut self,
        max_wait: Duration,
        now: &dyn Fn() -> u64,
        sink: &mut dyn CommandSink,
        status: &mut dyn StatusSource,
    ) -> io::Result<()> {
        let t0 = now();
        let mut wait_ns = u64::try_from(max_wait.as_nanos()).unwrap_or(u64::MAX);
        if let Some(c) = &self.client {
            wait_ns = wait_ns.min(c.next_status_ns.saturating_sub(t0));
        }
        let timeout = Timespec {
            tv_sec: i64::try_from(wait_ns / 1_000_000_000).unwrap_or(i64::MAX),
            tv_nsec: i64::try_from(wait_ns % 1_000_000_000).unwrap_or(0),
        };
        let (listen_ready, client_ready, client_writable) = {
            let mut fds: Vec<PollFd<'_>> = Vec::with_capacity(2);
            if let Some(l) = &self.listener {
                fds.push(PollFd::new(l, PollFlags::IN));
            }
            if let Some(c) = &self.client {
                let mut flags = PollFlags::IN;
                if !c.out.is_empty() {
                    flags |= PollFlags::OUT;
                }
                fds.push(PollFd::from_borrowed_fd(c.stream.as_fd(), flags));
            }
            match rustix::event::poll(&mut fds, Some(&timeout)) {
                Ok(_) => {}
                Err(rustix::io::Errno::INTR) => return Ok(()),
                Err(e) => return Err(e.into()),
            }
            let mut it = fds.iter();
            let listen_ready =
                self.listener.is_some() && it.next().is_some_and(|f| !f.revents().is_empty());
            let (client_ready, client_writable) = match (self.client.is_some(), it.next()) {
                (true, Some(f)) => {
                    let r = f.revents();
                    (
                        r.intersects(PollFlags::IN | PollFlags::HUP | PollFlags::ERR),
                        r.contains(PollFlags::OUT),
                    )
                }
                _ => (false, false),
            };
            (listen_ready, client_ready, client_writable)
        };
        let t = now();
        if listen_ready {
            self.accept_all(t);
        }
        if client_ready {
            self.read_client(t, sink);
        }
        self.timeouts(t);
        self.status_due(t, status);
        if client_writable || self.client.as_ref().is_some_and(|c| !c.out.is_empty()) {
            self.flush();
        }
        Ok(())
    }

    fn accept_all(&mut self, now_ns: u64) {
        let mut accepted = Vec::new();
        if let Some(listener) = &self.listener {
            loop {
                match listener.accept() {
                    Ok(conn) => accepted.push(conn),
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                    Err(e) => {
                        // ECONNABORTED, EMFILE, ...: count, and try again on the next round.
                        self.counters.io_errors += 1;
                        tracing::warn!(error = %e, "teleop accept failed");
                        break;
                    }
                }
            }
        }
        for (stream, peer) in accepted {
            if stream.set_nonblocking(true).is_err() {
                self.counters.io_errors += 1;
                continue;
            }
            let _ = stream.set_nodelay(true);
            let token = self.settings.token.is_some();
            if self.client.as_ref().is_some_and(|c| !c.proven(token)) {
                self.counters.displaced += 1;
                tracing::info!(%peer, "teleop client replaced a client that had not driven yet");
                self.disconnect(
                    "replaced",
                    "another client connected before this one had driven",
                );
            }
            if self.client.is_some() && !self.settings.takeover {
                self.counters.refused += 1;
                refuse(stream, "another client controls the robot");
                tracing::info!(%peer, "teleop client refused: robot already controlled");
                continue;
            }
            if self.client.is_some() {
                self.counters.takeovers += 1;
                self.disconnect("taken_over", "another client took control");
            }
            tracing::info!(%peer, "teleop client connected");
            self.counters.sessions += 1;
            let s = &self.settings;
            let period = u64::try_from(s.status_period.as_nanos()).unwrap_or(u64::MAX);
            self.client = Some(Client {
                stream,
                peer,
                session: Session::new(s.limits, s.token.clone(), s.max_lines_per_s),
                out: Vec::new(),
                connected_ns: now_ns,
                last_line_ns: now_ns,
                next_status_ns: now_ns.saturating_add(period),
            });
        }
    }

    fn read_client(&mut self, now_ns: u64, sink: &mut dyn CommandSink) {
        let mut close: Option<&'static str> = None;
        if let Some(c) = self.client.as_mut() {
            for _ in 0..MAX_READS_PER_ROUND {
                match c.stream.read(&mut self.read_buf) {
                    Ok(0) => {
                        close = Some("client closed the connection");
                        break;
                    }
                    Ok(n) => {
                        // Only lines that drive (accepted commands, a correct hello)
                        // keep the client: rejected lines do not reset the idle timer,
                        // or garbage every few seconds would hold the robot forever.
                        let before = (c.session.counters().accepted, c.session.authenticated());
                        c.session
                            .on_bytes(&self.read_buf[..n], now_ns, &mut self.outputs);
                        let after = (c.session.counters().accepted, c.session.authenticated());
                        if after.0 != before.0 || (after.1 && !before.1) {
                            c.last_line_ns = now_ns;
                        }
                    }
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                    Err(_) => {
                        self.counters.io_errors += 1;
                        close = Some("read error");
                        break;
                    }
                }
            }
            for out in self.outputs.drain(..) {
                match out {
                    Output::Command {
                        command,
                        receive_ns,
                    } => sink.publish(&command, receive_ns),
                    Output::Reply(line) => {
                        queue(&mut c.out, &line, &mut self.counters.dropped_lines);
                    }
                    Output::Close(why) => close = Some(why),
                }
            }
        }
        if let Some(why) = close {
            self.drop_client(why);
        }
    }

    fn timeouts(&mut self, now_ns: u64) {
        let Some(c) = &self.client else {
            return;
        };
        let ns = |d: Duration| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        if !c.session.has_spoken()
            && now_ns.saturating_sub(c.connected_ns) > ns(self.settings.hello_timeout)
        {
            self.counters.timeouts += 1;
            self.disconnect("timeout", "no line within the hello timeout");
        } else if c.session.has_spoken()
            && now_ns.saturating_sub(c.last_line_ns) > ns(self.settings.idle_timeout)
        {
            self.counters.timeouts += 1;
            self.disconnect("timeout", "client silent for too long");
        }
    }

    fn status_due(&mut self, now_ns: u64, status: &mut dyn StatusSource) {
        let period = u64::try_from(self.settings.status_period.as_nanos()).unwrap_or(u64::MAX);
        let Some(c) = self.client.as_mut() else {
            return;
        };
        if now_ns < c.next_status_ns {
            return;
        }
        // Skip missed periods rather than bursting them.
        while c.next_status_ns <= now_ns {
            c.next_status_ns = c.next_status_ns.saturating_add(period.max(1));
        }
        if !c.session.authenticated() {
            return;
        }
        let mut line = status.status(now_ns);
        line.v = protocol::VERSION;
        line.ack = c.session.last_ack();
        queue(&mut c.out, &line.encode(), &mut self.counters.dropped_lines);
    }

    fn flush(&mut self) {
        let mut failed = false;
        if let Some(c) = self.client.as_mut() {
            while !c.out.is_empty() {
                match c.stream.write(&c.out) {
                    Ok(0) => {
                        failed = true;
                        break;
                    }
                    Ok(n) => {
                        c.out.drain(..n);
                    }
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                    Err(_) => {
                        failed = true;
                        break;
                    }
                }
            }
        }
        if failed {
            self.counters.io_errors += 1;
            self.drop_client("write error");
        }
    }

    fn drop_client(&mut self, why: &str) {
        if let Some(c) = self.client.take() {
            // Send what is queued (the reason for a close), best effort, then close.
            let mut stream = c.stream;
            let _ = stream.write(&c.out);
            let _ = stream.shutdown(std::net::Shutdown::Both);
            tracing::info!(peer = %c.peer, reason = why, "teleop client disconnected");
            self.counters.lines.add(c.session.counters());
        }
    }
}

fn queue(out: &mut Vec<u8>, line: &str, dropped: &mut u64) {
    if out.len() + line.len() > MAX_PENDING_OUT {
        *dropped += 1;
    } else {
        out.extend_from_slice(line.as_bytes());
    }
}

fn refuse(mut stream: TcpStream, why: &str) {
    let line = protocol::notice_line("refused", why);
    let _ = stream.write(line.as_bytes());
    let _ = stream.shutdown(std::net::Shutdown::Both);
}
