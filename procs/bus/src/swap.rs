//! Hot swap of the bus process (`hexapod swap bus`): make before break, the serial port and
//! the scheduler's state handed from the running bus to its replacement at a cycle boundary.
//!
//! ```text
//!  supervisor          old bus (pid P)                         new bus (HEXAPOD_SWAP_FROM=P)
//!  swap bus ──spawn──────────────────────────────────────────► set-up: scheduler, iceoryx2,
//!                      listens on @hexapod/<inst>/bus-swap/P    RT thread (FIFO, mlockall)
//!                      ◄─────────── connect, "take bus v1" ──── RT thread, then blocks in recvmsg
//!                      RT thread, at the end of its cycle:
//!                        state (JSON) + 2 fds (SCM_RIGHTS) ───► resume_from(state); first cycle
//!                        stops cycling                          at once (same clock, rules kept)
//!                      trace writer drains, flushes
//!                        "trace flushed" byte, close ─────────► trace writer appends after
//!                      beats on, idle                           a `# handover` line
//!         ◄──────────────────────────────────────────────────── heartbeat Ready (first cycle)
//!  SIGTERM ──────────► exits (descriptors closed by the kernel)
//! ```
//!
//! **Why this way.** The port cannot be opened twice: the bus holds it exclusively (TIOCEXCL
//! and an exclusive `flock`, [`crate::port`]), and closing and reopening it would leave a gap
//! in which another program may take the line. Passing the open descriptors keeps the same
//! open file descriptions (the lock stays held, the line settings stay), so the line never
//! has no owner. The state goes with them, at a cycle boundary of the old scheduler
//! ([`crate::bus_loop::LoopState`]): the new scheduler's first frame keeps the inter-frame
//! gap and every servo's spacing from the old one's last frames, because both run on
//! CLOCK_MONOTONIC and the state is in absolute times. The new process is fully set up
//! before it asks (its real-time thread waits in `recvmsg`), so the line is idle only for
//! the hand-over itself: one message on a Unix socket between two real-time threads.
//!
//! The socket is in the abstract namespace, named after the instance and the old bus's PID,
//! so nothing is left on disk by a bus that dies; both ends check the peer's user ID
//! (`SO_PEERCRED`), so only the same user's processes can take the port. The supervisor
//! tells the new process the PID in [`hexapod_node::supervised::ENV_SWAP_FROM`].
//!
//! The trace: the old process's writer drains its ring and flushes, then tells the new one,
//! which appends after a [`crate::trace::HANDOVER_MARK`] line on the same clock origin.
//! Unlike a `# restart`, the checker keeps its per-servo timing across the mark, so `hexapod
//! trace check` verifies the spacing across the swap.
//!
//! Left out: if the new process dies after it took the port and before the supervisor
//! retires the old one, the old one does not take the line back (it stays idle until
//! stopped; the supervisor restarts the bus as after a crash).

use std::io::{self, IoSlice, IoSliceMut, Read, Write};
use std::mem::MaybeUninit;
use std::os::fd::{BorrowedFd, OwnedFd};
use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixListener, UnixStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::Duration;

use rustix::net::{
    RecvAncillaryBuffer, RecvAncillaryMessage, RecvFlags, SendAncillaryBuffer,
    SendAncillaryMessage, SendFlags,
};
use serde::{Deserialize, Serialize};
use shm_types::Instance;

use crate::bus_loop::LoopState;

/// The request line the new bus sends.
const REQUEST: &[u8] = b"take bus v1\n";
/// Starts the state message.
const MAGIC: &[u8; 4] = b"HXBS";
/// The byte the old bus sends once its trace is flushed.
const TRACE_FLUSHED: u8 = b'T';
/// The byte the new bus sends once it has taken over.
const CONFIRMED: u8 = b'A';
/// Version of [`SwapMessage`].
pub const VERSION: u32 = 1;
/// Largest state message accepted, bytes.
const MAX_MESSAGE: usize = 1 << 20;

/// What the old bus hands over with the descriptors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwapMessage {
    /// [`VERSION`].
    pub version: u32,
    /// CLOCK_MONOTONIC at the old trace's `t_us = 0`, ns (none: the old bus had no trace).
    pub trace_t0_ns: Option<u64>,
    /// The loop's and scheduler's state.
    pub state: LoopState,
}

/// A failed hand-over.
#[derive(Debug)]
#[non_exhaustive]
pub enum SwapError {
    /// The socket failed.
    Io(io::Error),
    /// The peer is another user.
    Peer(u32),
    /// The message is not a bus state of this version.
    Message(String),
}

impl std::fmt::Display for SwapError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SwapError::Io(e) => write!(f, "bus hand-over socket: {e}"),
            SwapError::Peer(uid) => write!(f, "bus hand-over refused: peer is user {uid}"),
            SwapError::Message(m) => write!(f, "bus hand-over: {m}"),
        }
    }
}

impl std::error::Error for SwapError {}

impl From<io::Error> for SwapError {
    fn from(e: io::Error) -> Self {
        SwapError::Io(e)
    }
}

impl From<rustix::io::Errno> for SwapError {
    fn from(e: rustix::io::Errno) -> Self {
        SwapError::Io(e.into())
    }
}

/// The abstract socket name of the bus with `pid` in `instance`.
pub fn socket_name(instance: &Instance, pid: u32) -> String {
    format!("hexapod/{instance}/bus-swap/{pid}")
}

fn check_peer(s: &UnixStream) -> Result<(), SwapError> {
    let cred = rustix::net::sockopt::socket_peercred(s)?;
    let me = rustix::process::getuid();
    if cred.uid != me {
        return Err(SwapError::Peer(cred.uid.as_raw()));
    }
    Ok(())
}

/// The old bus's end: a thread that accepts one take-over request at a time on the bus's
/// socket; the real-time thread polls [`SwapListener::requested`] between cycles (one
/// atomic load) and then takes the connection.
#[derive(Debug, Clone)]
pub struct SwapListener {
    requested: Arc<AtomicBool>,
    stream: Arc<Mutex<Option<UnixStream>>>,
    /// Connections refused (another user, a bad request).
    pub refused: Arc<AtomicU64>,
}

impl SwapListener {
    /// Listens on the socket of this process ([`socket_name`] with its PID).
    ///
    /// # Errors
    /// The socket's error (the name is taken: another process of this PID's name space).
    pub fn bind(instance: &Instance) -> io::Result<Self> {
        let addr = SocketAddr::from_abstract_name(socket_name(instance, std::process::id()))?;
        let listener = UnixListener::bind_addr(&addr)?;
        let me = SwapListener {
            requested: Arc::new(AtomicBool::new(false)),
            stream: Arc::new(Mutex::new(None)),
            refused: Arc::new(AtomicU64::new(0)),
        };
        let l = me.clone();
        thread::Builder::new()
            .name("bus-swap".into())
            .spawn(move || l.serve(listener))?;
        Ok(me)
    }

    fn serve(self, listener: UnixListener) {
        for conn in listener.incoming() {
            let Ok(mut s) = conn else { continue };
            let ok = check_peer(&s).is_ok()
                && s.set_read_timeout(Some(Duration::from_secs(2))).is_ok()
                && {
                    let mut req = [0u8; REQUEST.len()];
                    s.read_exact(&mut req).is_ok() && req == REQUEST
                }
                && s.set_read_timeout(None).is_ok();
            if !ok || self.requested.load(Ordering::Acquire) {
                self.refused.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            if let Ok(mut slot) = self.stream.lock() {
                *slot = Some(s);
                self.requested.store(true, Ordering::Release);
            }
        }
    }

    /// Whether a new bus asked to take over (its connection is waiting).
    pub fn requested(&self) -> bool {
        self.requested.load(Ordering::Acquire)
    }

    /// The waiting connection (once; later requests are refused).
    pub fn take(&self) -> Option<UnixStream> {
        self.stream.lock().ok()?.take()
    }
}

/// Sends the state and the port's descriptors on `s` (the old bus's real-time thread).
///
/// # Errors
/// The socket's error.
pub fn send_state(
    s: &UnixStream,
    msg: &SwapMessage,
    fds: &[BorrowedFd<'_>],
) -> Result<(), SwapError> {
    let json = serde_json::to_vec(msg).map_err(|e| SwapError::Message(e.to_string()))?;
    let mut buf = Vec::with_capacity(8 + json.len());
    buf.extend_from_slice(MAGIC);
    buf.extend_from_slice(&u32::try_from(json.len()).unwrap_or(u32::MAX).to_le_bytes());
    buf.extend_from_slice(&json);
    let mut space = [MaybeUninit::<u8>::uninit(); rustix::cmsg_space!(ScmRights(2))];
    let mut control = SendAncillaryBuffer::new(&mut space);
    if !control.push(SendAncillaryMessage::ScmRights(fds)) {
        return Err(SwapError::Message("too many descriptors".into()));
    }
    let sent = loop {
        match rustix::net::sendmsg(s, &[IoSlice::new(&buf)], &mut control, SendFlags::NOSIGNAL) {
            Ok(n) => break n,
            Err(rustix::io::Errno::INTR) => {}
            Err(e) => return Err(e.into()),
        }
    };
    let mut w = s;
    w.write_all(&buf[sent..])?;
    Ok(())
}

/// The new bus confirms it took over (state taken, port open): the old one stops for good.
///
/// # Errors
/// The socket's error.
pub fn confirm(s: &UnixStream) -> io::Result<()> {
    let mut w = s;
    w.write_all(&[CONFIRMED])
}

/// Waits up to `timeout` for the new bus's confirmation (the old bus's real-time thread,
/// after [`send_state`]). False: no confirmation; the old bus goes on driving the line.
pub fn wait_confirmed(s: &UnixStream, timeout: Duration) -> bool {
    let _ = s.set_read_timeout(Some(timeout));
    let mut b = [0u8; 1];
    let mut r = s;
    matches!(r.read(&mut b), Ok(1)) && b[0] == CONFIRMED
}

/// Tells the new bus that the old one's trace is complete on disk, and closes.
///
/// # Errors
/// The socket's error.
pub fn send_trace_flushed(mut s: UnixStream) -> io::Result<()> {
    s.write_all(&[TRACE_FLUSHED])
}

/// The new bus's end: connects to the bus with `pid` and asks to take over.
///
/// # Errors
/// The socket's error ([`SwapError::Io`]; no bus with that PID listens), or a peer of another
/// user.
pub fn connect(instance: &Instance, pid: u32) -> Result<UnixStream, SwapError> {
    let addr = SocketAddr::from_abstract_name(socket_name(instance, pid))?;
    let mut s = UnixStream::connect_addr(&addr)?;
    check_peer(&s)?;
    s.write_all(REQUEST)?;
    Ok(s)
}

/// Waits for the state and the two descriptors on `s` (blocks; the old bus sends at the end
/// of its current cycle). Returns the message and the descriptors (close-on-exec).
///
/// # Errors
/// The socket's error, or a message that is not a bus state of this version.
pub fn receive_state(s: &UnixStream) -> Result<(SwapMessage, Vec<OwnedFd>), SwapError> {
    let mut buf = vec![0u8; 64 * 1024];
    let mut space = [MaybeUninit::<u8>::uninit(); rustix::cmsg_space!(ScmRights(2))];
    let mut control = RecvAncillaryBuffer::new(&mut space);
    let got = loop {
        match rustix::net::recvmsg(
            s,
            &mut [IoSliceMut::new(&mut buf)],
            &mut control,
            RecvFlags::CMSG_CLOEXEC,
        ) {
            Ok(r) => break r.bytes,
            Err(rustix::io::Errno::INTR) => {}
            Err(e) => return Err(e.into()),
        }
    };
    let mut fds = Vec::new();
    for m in control.drain() {
        if let RecvAncillaryMessage::ScmRights(r) = m {
            fds.extend(r);
        }
    }
    if got == 0 {
        return Err(SwapError::Message(
            "the old bus closed the connection".into(),
        ));
    }
    buf.truncate(got);
    let mut r = s;
    while buf.len() < 8 {
        let mut more = [0u8; 8];
        let k = r.read(&mut more[..8 - buf.len()])?;
        if k == 0 {
            return Err(SwapError::Message("short message".into()));
        }
        buf.extend_from_slice(&more[..k]);
    }
    if &buf[..4] != MAGIC {
        return Err(SwapError::Message("not a bus state message".into()));
    }
    let len = u32::from_le_bytes([buf[4], buf[5], buf[6], buf[7]]) as usize;
    if len > MAX_MESSAGE {
        return Err(SwapError::Message(format!("state of {len} bytes")));
    }
    if buf.len() < 8 + len {
        let have = buf.len();
        buf.resize(8 + len, 0);
        r.read_exact(&mut buf[have..])?;
    }
    let msg: SwapMessage = serde_json::from_slice(&buf[8..8 + len])
        .map_err(|e| SwapError::Message(format!("bad state: {e}")))?;
    if msg.version != VERSION {
        return Err(SwapError::Message(format!(
            "state version {} (this bus reads {VERSION})",
            msg.version
        )));
    }
    if fds.len() != 2 {
        return Err(SwapError::Message(format!(
            "{} descriptors handed over, expected 2",
            fds.len()
        )));
    }
    Ok((msg, fds))
}

/// Waits until the old bus has flushed its trace (its byte, or the connection closed, or
/// `timeout`): the new bus's trace writer appends only then.
pub fn wait_trace_flushed(mut s: UnixStream, timeout: Duration) {
    let _ = s.set_read_timeout(Some(timeout));
    let mut b = [0u8; 1];
    let _ = s.read(&mut b);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_and_descriptors_cross_a_socket() {
        let (a, b) = UnixStream::pair().unwrap();
        let sched = crate::schedule::Scheduler::new(
            crate::schedule::ScheduleConfig::default(),
            &rt_config::Config::default()
                .robot
                .joints_in_bus_order()
                .collect::<Vec<_>>(),
        )
        .unwrap();
        let mut lp = crate::bus_loop::BusLoop::new(sched, false);
        let msg = SwapMessage {
            version: VERSION,
            trace_t0_ns: Some(42),
            state: lp.swap_state().unwrap(),
        };
        let f1 = tempfile::tempfile().unwrap();
        let f2 = tempfile::tempfile().unwrap();
        use std::os::fd::AsFd;
        send_state(&a, &msg, &[f1.as_fd(), f2.as_fd()]).unwrap();
        let (got, fds) = receive_state(&b).unwrap();
        assert_eq!(got, msg);
        assert_eq!(fds.len(), 2);
        let st = |f: &dyn AsFd| rustix::fs::fstat(f).unwrap().st_ino;
        assert_eq!(st(&fds[0]), st(&f1));
        assert_eq!(st(&fds[1]), st(&f2));
    }
}
