//! The accept loops of the page server and of the Foxglove port, under the connection limits
//! of [`crate::limits`].
//!
//! `axum::serve` sets no header-read timeout and no connection cap; this loop does what it
//! does (hyper's HTTP/1 connection with upgrades, one task per connection) plus:
//!
//! - a [`Gate`] admits each accepted connection (caps in all and per peer address) or closes
//!   it at once; the admitted one holds a [`Slot`] until it ends, a page's WebSocket included
//!   (the slot rides in the request's extensions into the session);
//! - hyper's `header_read_timeout` closes a connection whose request head has not arrived in
//!   `web.header_timeout_ms` (also a keep-alive connection idle that long between requests);
//! - `accept` failing (out of file descriptors) is counted and retried after a pause instead
//!   of spinning.
//!
//! The Foxglove SDK's server binds its own socket and has neither a cap nor a handshake
//! timeout. [`front_foxglove`] listens on the configured Foxglove port instead, admits through
//! its own [`Gate`], waits at most `foxglove.handshake_timeout_ms` for the WebSocket request
//! head, and then joins the connection to the SDK's server on a loopback port of its own.

use std::convert::Infallible;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::Router;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tower_service::Service;

use crate::limits::{ConnTable, Refusal};

/// Pause after a failed `accept` (EMFILE, ENFILE), so a full descriptor table is not spun on.
pub const ACCEPT_BACKOFF: Duration = Duration::from_millis(50);
/// Longest WebSocket request head the Foxglove front reads before handing over, bytes.
pub const MAX_HANDSHAKE_HEAD: usize = 16 * 1024;
/// Longest wait for the SDK's server to accept a handed-on connection.
pub const BACKEND_CONNECT_TIMEOUT: Duration = Duration::from_secs(1);

/// Counters of one accept loop (reported at exit and in the heartbeat's error total).
#[derive(Debug, Default)]
pub struct NetCounters {
    /// Connections admitted.
    pub admitted: AtomicU64,
    /// Connections closed at once: the total cap was reached.
    pub refused_total: AtomicU64,
    /// Connections closed at once: their peer's cap was reached.
    pub refused_peer: AtomicU64,
    /// Connections closed because their request head (or handshake) did not arrive in time.
    pub header_timeouts: AtomicU64,
    /// `accept` failures (out of file descriptors and the like).
    pub accept_errors: AtomicU64,
    /// WebSockets closed because the page answered nothing for the idle timeout.
    pub idle_closed: AtomicU64,
    /// Requests refused for a malformed `Sec-WebSocket-Key`.
    pub bad_upgrades: AtomicU64,
}

impl NetCounters {
    /// Connections refused or cut for the limits (not errors of this process: of its peers).
    pub fn limited(&self) -> u64 {
        self.refused_total.load(Ordering::Relaxed)
            + self.refused_peer.load(Ordering::Relaxed)
            + self.header_timeouts.load(Ordering::Relaxed)
            + self.idle_closed.load(Ordering::Relaxed)
    }
}

/// Admits connections within the caps of a [`ConnTable`].
#[derive(Debug)]
pub struct Gate {
    table: Mutex<ConnTable>,
    /// What the gate and its connections counted.
    pub counters: NetCounters,
}

impl Gate {
    /// A gate of at most `max_total` connections, `max_per_peer` from one address.
    pub fn new(max_total: u32, max_per_peer: u32) -> Arc<Self> {
        Arc::new(Gate {
            table: Mutex::new(ConnTable::new(max_total, max_per_peer)),
            counters: NetCounters::default(),
        })
    }

    /// A slot for a connection from `peer`, held until the [`Slot`] is dropped.
    ///
    /// # Errors
    /// [`Refusal`] when a cap is reached (counted).
    pub fn admit(self: &Arc<Self>, peer: IpAddr) -> Result<Slot, Refusal> {
        let r = match self.table.lock() {
            Ok(mut t) => t.admit(peer),
            // A panic elsewhere poisoned the lock: refuse rather than run without limits.
            Err(_) => Err(Refusal::Total { max: 0 }),
        };
        match r {
            Ok(()) => {
                self.counters.admitted.fetch_add(1, Ordering::Relaxed);
                Ok(Slot {
                    gate: self.clone(),
                    peer,
                })
            }
            Err(e) => {
                let c = match e {
                    Refusal::Peer { .. } => &self.counters.refused_peer,
                    _ => &self.counters.refused_total,
                };
                c.fetch_add(1, Ordering::Relaxed);
                Err(e)
            }
        }
    }

    /// Connections open now.
    pub fn open(&self) -> u32 {
        self.table.lock().map_or(0, |t| t.open())
    }
}

/// One admitted connection; dropping it gives the slot back.
#[derive(Debug)]
pub struct Slot {
    gate: Arc<Gate>,
    peer: IpAddr,
}

impl Drop for Slot {
    fn drop(&mut self) {
        if let Ok(mut t) = self.gate.table.lock() {
            t.release(self.peer);
        }
    }
}

/// A connection's slot in its requests' extensions: a WebSocket session keeps it.
#[derive(Debug, Clone)]
pub struct SlotHandle(pub Arc<Slot>);

/// Accepts the next connection, counting and pausing on failures; `None` never (the loop
/// runs until its task is dropped).
async fn accept(
    listener: &TcpListener,
    gate: &Gate,
    what: &'static str,
) -> (TcpStream, SocketAddr) {
    loop {
        match listener.accept().await {
            Ok(c) => return c,
            Err(e) => {
                let n = gate.counters.accept_errors.fetch_add(1, Ordering::Relaxed) + 1;
                // Once, then every 1000th: a full descriptor table fails every accept.
                if n == 1 || n.is_multiple_of(1000) {
                    tracing::warn!(server = what, error = %e, failures = n, "accept failed");
                }
                tokio::time::sleep(ACCEPT_BACKOFF).await;
            }
        }
    }
}

/// Serves `app` on `listener` until the task is dropped: each connection admitted by `gate`,
/// its request heads within `header_timeout`.
pub async fn serve_pages(
    listener: TcpListener,
    app: Router,
    gate: Arc<Gate>,
    header_timeout: Duration,
) {
    loop {
        let (stream, peer) = accept(&listener, &gate, "pages").await;
        let slot = match gate.admit(peer.ip()) {
            Ok(s) => Arc::new(s),
            Err(reason) => {
                tracing::debug!(%peer, %reason, "page connection refused");
                drop(stream);
                continue;
            }
        };
        let _ = stream.set_nodelay(true);
        let app = app.clone();
        let gate = gate.clone();
        tokio::spawn(async move {
            let handle = SlotHandle(slot);
            let svc = hyper::service::service_fn(move |mut req: hyper::Request<Incoming>| {
                req.extensions_mut().insert(handle.clone());
                let mut app = app.clone();
                async move {
                    let r: Result<_, Infallible> = app.call(req).await;
                    r
                }
            });
            let mut http = hyper::server::conn::http1::Builder::new();
            http.timer(TokioTimer::new())
                .header_read_timeout(header_timeout);
            let conn = http
                .serve_connection(TokioIo::new(stream), svc)
                .with_upgrades();
            if let Err(e) = conn.await {
                if e.is_timeout() {
                    gate.counters
                        .header_timeouts
                        .fetch_add(1, Ordering::Relaxed);
                    tracing::debug!(%peer, "request head not in time: closed");
                }
            }
        });
    }
}

/// Whether `buf` holds a whole HTTP request head (ends with an empty line).
fn head_complete(buf: &[u8]) -> bool {
    buf.windows(4).any(|w| w == b"\r\n\r\n")
}

/// Reads a request head of at most [`MAX_HANDSHAKE_HEAD`] bytes from `client`.
async fn read_head(client: &mut TcpStream) -> std::io::Result<Vec<u8>> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    while !head_complete(&buf) {
        if buf.len() >= MAX_HANDSHAKE_HEAD {
            return Err(std::io::Error::other("request head too long"));
        }
        let n = client.read(&mut chunk).await?;
        if n == 0 {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        buf.extend_from_slice(&chunk[..n]);
    }
    Ok(buf)
}

/// The Foxglove port: admits each connection through `gate`, reads its WebSocket request
/// head within `handshake_timeout`, and joins it to the SDK's server at `backend`.
pub async fn front_foxglove(
    listener: TcpListener,
    backend: SocketAddr,
    gate: Arc<Gate>,
    handshake_timeout: Duration,
) {
    loop {
        let (mut client, peer) = accept(&listener, &gate, "foxglove").await;
        let slot = match gate.admit(peer.ip()) {
            Ok(s) => s,
            Err(reason) => {
                tracing::debug!(%peer, %reason, "Foxglove connection refused");
                drop(client);
                continue;
            }
        };
        let gate = gate.clone();
        tokio::spawn(async move {
            let _slot = slot;
            let head = match tokio::time::timeout(handshake_timeout, read_head(&mut client)).await {
                Ok(Ok(h)) => h,
                Ok(Err(_)) => return,
                Err(_) => {
                    gate.counters
                        .header_timeouts
                        .fetch_add(1, Ordering::Relaxed);
                    tracing::debug!(%peer, "Foxglove handshake not in time: closed");
                    return;
                }
            };
            let mut server =
                match tokio::time::timeout(BACKEND_CONNECT_TIMEOUT, TcpStream::connect(backend))
                    .await
                {
                    Ok(Ok(s)) => s,
                    _ => {
                        gate.counters.accept_errors.fetch_add(1, Ordering::Relaxed);
                        return;
                    }
                };
            let _ = client.set_nodelay(true);
            let _ = server.set_nodelay(true);
            if server.write_all(&head).await.is_err() {
                return;
            }
            let _ = tokio::io::copy_bidirectional(&mut client, &mut server).await;
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_head_is_complete_at_its_empty_line() {
        assert!(!head_complete(b"GET / HTTP/1.1\r\nHost: x\r\n"));
        assert!(head_complete(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n"));
        assert!(head_complete(b"GET / HTTP/1.1\r\n\r\nextra"));
    }
}
