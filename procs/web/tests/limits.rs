//! Issue 25, defect 1: the page server cannot be starved by half-sent requests.
//!
//! The page server (`hexapod_web::serve::serve_pages`, the router of the web process) runs on
//! a loopback port chosen by the OS. Peers are other loopback addresses (127.0.0.2 and up:
//! Linux routes all of 127/8 to `lo`), so the per-peer cap can be seen from one machine.
//! Every connection is bounded in count and time; nothing outlives the test's runtime.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hexapod_web::serve::{self, Gate};
use hexapod_web::server::{self, Shared};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpSocket, TcpStream};
use tokio::sync::{broadcast, watch};

const HEADER_TIMEOUT: Duration = Duration::from_millis(500);
const MAX_TOTAL: u32 = 16;
const MAX_PER_PEER: u32 = 4;

fn shared(gate: Arc<Gate>) -> Arc<Shared> {
    let (frames, _) = broadcast::channel(4);
    let (events, _) = broadcast::channel(4);
    let (_procs_tx, procs) = watch::channel::<Arc<str>>("{}".into());
    Arc::new(Shared {
        hello: Mutex::new("{\"type\":\"hello\"}".into()),
        frames,
        procs,
        events,
        token: None,
        teleop_addr: "127.0.0.1:9".parse().unwrap(),
        teleop_token: None,
        urdf: String::new(),
        counters: server::Counters::default(),
        ws_idle_timeout: Duration::from_secs(30),
        gate,
    })
}

/// Starts the page server; returns its address and gate.
async fn start() -> (SocketAddr, Arc<Gate>) {
    let gate = Gate::new(MAX_TOTAL, MAX_PER_PEER);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let app = server::router(shared(gate.clone()));
    tokio::spawn(serve::serve_pages(
        listener,
        app,
        gate.clone(),
        HEADER_TIMEOUT,
    ));
    (addr, gate)
}

/// A connection from loopback address `127.0.0.<host>` that sends half a request.
async fn half_sent(addr: SocketAddr, host: u8) -> TcpStream {
    let s = TcpSocket::new_v4().unwrap();
    s.bind(SocketAddr::new(
        IpAddr::V4(Ipv4Addr::new(127, 0, 0, host)),
        0,
    ))
    .unwrap();
    let mut c = s.connect(addr).await.unwrap();
    // A refused connection may already be closed: the write may fail, which is fine.
    let _ = c.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n").await;
    c
}

/// `GET /` from `127.0.0.1`; the status line, or None if the connection was refused.
async fn get_page(addr: SocketAddr, path: &str, extra: &str) -> Option<String> {
    let mut c = tokio::time::timeout(Duration::from_secs(2), TcpStream::connect(addr))
        .await
        .ok()?
        .ok()?;
    let extra = if extra.is_empty() {
        "Connection: close\r\n"
    } else {
        extra
    };
    let req = format!("GET {path} HTTP/1.1\r\nHost: x\r\n{extra}\r\n");
    c.write_all(req.as_bytes()).await.ok()?;
    let mut buf = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(2), async {
        let mut chunk = [0u8; 4096];
        loop {
            match c.read(&mut chunk).await {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    buf.extend_from_slice(&chunk[..n]);
                    if buf.windows(4).any(|w| w == b"\r\n\r\n") && path == "/ws" {
                        break;
                    }
                }
            }
        }
    })
    .await;
    let text = String::from_utf8_lossy(&buf).to_string();
    text.lines()
        .next()
        .map(str::to_owned)
        .filter(|l| !l.is_empty())
}

/// Whether the server closed `c` (EOF or reset) within `within`.
async fn closed_within(c: &mut TcpStream, within: Duration) -> bool {
    let mut b = [0u8; 256];
    match tokio::time::timeout(within, c.read(&mut b)).await {
        Ok(Ok(0)) | Ok(Err(_)) => true,
        // A 408 or similar before the close also ends it; read on to the EOF.
        Ok(Ok(_)) => matches!(
            tokio::time::timeout(within, c.read(&mut b)).await,
            Ok(Ok(0)) | Ok(Err(_))
        ),
        Err(_) => false,
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

#[test]
fn one_host_with_more_half_sent_requests_than_the_cap_does_not_stop_the_page() {
    runtime().block_on(async {
        let (addr, gate) = start().await;
        // 3 × the whole cap from one host.
        let mut held = Vec::new();
        for _ in 0..3 * MAX_TOTAL {
            held.push(half_sent(addr, 2).await);
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        assert_eq!(gate.open(), MAX_PER_PEER, "one host holds only its share");
        let t = Instant::now();
        let status = get_page(addr, "/", "").await;
        println!(
            "GET / beside {} half-sent connections from one host: {status:?} in {:?}",
            held.len(),
            t.elapsed()
        );
        assert_eq!(status.as_deref(), Some("HTTP/1.1 200 OK"));
        let c = &gate.counters;
        assert_eq!(
            c.refused_peer.load(Ordering::Relaxed),
            u64::from(3 * MAX_TOTAL - MAX_PER_PEER)
        );
        // The admitted half-sent ones are closed after the header timeout.
        let t = Instant::now();
        for h in held.iter_mut() {
            assert!(
                closed_within(h, HEADER_TIMEOUT * 3).await,
                "half-sent request kept open"
            );
        }
        println!("half-sent connections closed within {:?} more", t.elapsed());
        assert_eq!(
            c.header_timeouts.load(Ordering::Relaxed),
            u64::from(MAX_PER_PEER)
        );
    });
}

#[test]
fn many_hosts_filling_the_cap_delay_the_page_by_at_most_the_header_timeout() {
    runtime().block_on(async {
        let (addr, gate) = start().await;
        // 10 hosts × 4 = 40 half-sent connections, more than the cap of 16.
        let mut held = Vec::new();
        for host in 2..12 {
            for _ in 0..MAX_PER_PEER {
                held.push(half_sent(addr, host).await);
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        assert_eq!(gate.open(), MAX_TOTAL);
        let t = Instant::now();
        let mut status = None;
        let mut tries = 0;
        while t.elapsed() < HEADER_TIMEOUT * 4 {
            tries += 1;
            status = get_page(addr, "/", "").await;
            if status.is_some() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let took = t.elapsed();
        println!(
            "GET / beside {} half-sent connections from 10 hosts: {status:?} after {took:?}, {tries} tries",
            held.len()
        );
        assert_eq!(status.as_deref(), Some("HTTP/1.1 200 OK"));
        assert!(took < HEADER_TIMEOUT * 3, "{took:?}");
        assert!(gate.counters.refused_total.load(Ordering::Relaxed) > 0);
    });
}

#[test]
fn a_websocket_key_that_is_not_base64_of_16_bytes_is_refused() {
    runtime().block_on(async {
        let (addr, gate) = start().await;
        let upgrade = |key: &str| {
            format!(
                "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: {key}\r\n"
            )
        };
        let bad = get_page(addr, "/ws", &upgrade("not-base64!")).await;
        assert_eq!(bad.as_deref(), Some("HTTP/1.1 400 Bad Request"));
        assert_eq!(gate.counters.bad_upgrades.load(Ordering::Relaxed), 1);
        let good = get_page(addr, "/ws", &upgrade("dGhlIHNhbXBsZSBub25jZQ==")).await;
        assert_eq!(good.as_deref(), Some("HTTP/1.1 101 Switching Protocols"));
    });
}

/// The Foxglove front (`serve::front_foxglove`): a connection that does not finish its
/// WebSocket request head within the handshake timeout is closed; a whole head is handed to
/// the server behind it; more connections than the cap are closed at once.
#[test]
fn the_foxglove_front_bounds_connections_and_handshakes() {
    runtime().block_on(async {
        // A stand-in for the SDK's server: reads what arrives and answers "ok".
        let backend = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let backend_addr = backend.local_addr().unwrap();
        tokio::spawn(async move {
            while let Ok((mut s, _)) = backend.accept().await {
                tokio::spawn(async move {
                    let mut buf = [0u8; 1024];
                    if let Ok(n) = s.read(&mut buf).await {
                        if buf[..n].starts_with(b"GET /") {
                            let _ = s.write_all(b"ok").await;
                        }
                    }
                });
            }
        });
        let gate = Gate::new(2, 2);
        let front = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = front.local_addr().unwrap();
        tokio::spawn(serve::front_foxglove(
            front,
            backend_addr,
            gate.clone(),
            HEADER_TIMEOUT,
        ));
        let mut half = half_sent(addr, 1).await;
        let mut whole = TcpStream::connect(addr).await.unwrap();
        whole
            .write_all(b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n\r\n")
            .await
            .unwrap();
        let mut reply = [0u8; 2];
        tokio::time::timeout(Duration::from_secs(2), whole.read_exact(&mut reply))
            .await
            .expect("the whole head reached the server behind")
            .unwrap();
        assert_eq!(&reply, b"ok");
        // The cap (2) is full: a third is closed at once.
        let mut third = TcpStream::connect(addr).await.unwrap();
        assert!(closed_within(&mut third, Duration::from_millis(200)).await);
        assert_eq!(gate.counters.refused_total.load(Ordering::Relaxed), 1);
        // The half-sent one is closed after the handshake timeout.
        let t = Instant::now();
        assert!(closed_within(&mut half, HEADER_TIMEOUT * 3).await);
        println!(
            "Foxglove: half-sent handshake closed after {:?}",
            t.elapsed()
        );
        assert_eq!(gate.counters.header_timeouts.load(Ordering::Relaxed), 1);
    });
}
