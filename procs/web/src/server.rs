//! The HTTP side: the page (embedded in the binary), its WebSocket, and each page's teleop
//! connection.
//!
//! ```text
//! GET /            the page (index.html, with app.js and style.css below)   ?token=... when required
//! GET /app.js      the page's script (the project's own plain JavaScript, no build step)
//! GET /style.css   its style sheet
//! GET /robot.urdf  the URDF of the configured robot
//! GET /ws          WebSocket: hello, state frames, process table and teleop lines to the page;
//!                  drive/release messages from it (crate::drive)
//! ```
//!
//! When `web.token` is set (required on a non-loopback address), every request must carry
//! `?token=<token>`; the page passes its own URL's token on to `/ws`.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Extension, Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use serde::Deserialize;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::tcp::OwnedWriteHalf;
use tokio::net::TcpStream;
use tokio::sync::{broadcast, mpsc, watch};

use hexapod_teleop::protocol;

use crate::drive::{self, PageMessage, MAX_PAGE_MESSAGE};
use crate::limits::valid_websocket_key;
use crate::serve::{Gate, SlotHandle};

/// The page.
pub const INDEX_HTML: &str = include_str!("../assets/index.html");
/// The page's script.
pub const APP_JS: &str = include_str!("../assets/app.js");
/// The page's style sheet.
pub const STYLE_CSS: &str = include_str!("../assets/style.css");

/// A page that has sent no drive message for this long hangs up its teleop connection, so
/// another client (or the demo) can drive.
pub const RELEASE_AFTER: Duration = Duration::from_secs(1);
/// Longest wait for the teleop server to accept a connection.
pub const TELEOP_CONNECT_TIMEOUT: Duration = Duration::from_secs(1);
/// Frames queued per page before a slow page starts missing frames.
pub const FRAME_QUEUE: usize = 16;
/// Longest wait for one message to a page to be taken by its connection; a page that reads
/// nothing (a full TCP window) is closed after it.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(5);

/// Counters of the HTTP side (reported in the heartbeat's error total and at exit).
#[derive(Debug, Default)]
pub struct Counters {
    /// Pages connected (WebSocket sessions) so far.
    pub sessions: AtomicU64,
    /// Requests refused for a missing or wrong token.
    pub unauthorized: AtomicU64,
    /// Page messages refused (malformed, too long, not finite).
    pub bad_messages: AtomicU64,
    /// Frames a slow page missed.
    pub lagged_frames: AtomicU64,
    /// Teleop connections that failed (refused, closed, write errors).
    pub teleop_failures: AtomicU64,
}

impl Counters {
    /// The errors among the counters.
    pub fn errors(&self) -> u64 {
        self.bad_messages.load(Ordering::Relaxed) + self.teleop_failures.load(Ordering::Relaxed)
    }
}

/// What the page server shares with the observer thread.
#[derive(Debug)]
pub struct Shared {
    /// The hello message (refreshed by the observer: it carries the walked path).
    pub hello: Mutex<Arc<str>>,
    /// State frames, one per page update.
    pub frames: broadcast::Sender<Arc<str>>,
    /// The latest process table message.
    pub procs: watch::Receiver<Arc<str>>,
    /// Lines for every page's log (teleop notices, process events), as JSON messages.
    pub events: broadcast::Sender<Arc<str>>,
    /// The token every request must carry, if any.
    pub token: Option<String>,
    /// The teleop server to drive through.
    pub teleop_addr: SocketAddr,
    /// The teleop token (its hello line), if configured.
    pub teleop_token: Option<String>,
    /// The URDF served at `/robot.urdf`.
    pub urdf: String,
    /// Counters.
    pub counters: Counters,
    /// A page's WebSocket that sent nothing (not even a pong) this long is closed; it is
    /// pinged every third of it.
    pub ws_idle_timeout: Duration,
    /// The page server's connection gate (its counters: idle closes, bad upgrades).
    pub gate: Arc<Gate>,
}

impl Shared {
    fn authorized(&self, query: &TokenQuery) -> bool {
        match &self.token {
            None => true,
            Some(t) => query
                .token
                .as_deref()
                .is_some_and(|q| constant_time_eq(q.as_bytes(), t.as_bytes())),
        }
    }
}

/// Compares without an early exit on the first differing byte.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The `?token=` of a request.
#[derive(Debug, Deserialize)]
pub struct TokenQuery {
    token: Option<String>,
}

/// The router of the page server.
pub fn router(shared: Arc<Shared>) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/index.html", get(index))
        .route("/app.js", get(app_js))
        .route("/style.css", get(style_css))
        .route("/robot.urdf", get(robot_urdf))
        .route("/ws", get(ws))
        .with_state(shared)
}

fn asset(shared: &Shared, q: &TokenQuery, mime: &'static str, body: &'static str) -> Response {
    if !shared.authorized(q) {
        return unauthorized(shared);
    }
    (
        [
            (header::CONTENT_TYPE, mime),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

fn unauthorized(shared: &Shared) -> Response {
    shared.counters.unauthorized.fetch_add(1, Ordering::Relaxed);
    (
        StatusCode::FORBIDDEN,
        "a token is required: open the page as /?token=<web.token>\n",
    )
        .into_response()
}

async fn index(State(s): State<Arc<Shared>>, Query(q): Query<TokenQuery>) -> Response {
    asset(&s, &q, "text/html; charset=utf-8", INDEX_HTML)
}

async fn app_js(State(s): State<Arc<Shared>>, Query(q): Query<TokenQuery>) -> Response {
    asset(&s, &q, "text/javascript; charset=utf-8", APP_JS)
}

async fn style_css(State(s): State<Arc<Shared>>, Query(q): Query<TokenQuery>) -> Response {
    asset(&s, &q, "text/css; charset=utf-8", STYLE_CSS)
}

async fn robot_urdf(State(s): State<Arc<Shared>>, Query(q): Query<TokenQuery>) -> Response {
    if !s.authorized(&q) {
        return unauthorized(&s);
    }
    (
        [(header::CONTENT_TYPE, "application/xml; charset=utf-8")],
        s.urdf.clone(),
    )
        .into_response()
}

async fn ws(
    State(s): State<Arc<Shared>>,
    Query(q): Query<TokenQuery>,
    headers: HeaderMap,
    slot: Option<Extension<SlotHandle>>,
    upgrade: WebSocketUpgrade,
) -> Response {
    if !s.authorized(&q) {
        return unauthorized(&s);
    }
    // axum checks that the key is there, not what it is (RFC 6455 4.2.1: base64 of 16 bytes).
    let key_ok = headers
        .get(header::SEC_WEBSOCKET_KEY)
        .is_some_and(|k| valid_websocket_key(k.as_bytes()));
    if !key_ok {
        s.gate.counters.bad_upgrades.fetch_add(1, Ordering::Relaxed);
        return (
            StatusCode::BAD_REQUEST,
            "Sec-WebSocket-Key must be the base64 of 16 bytes\n",
        )
            .into_response();
    }
    // The connection's slot stays taken while the session runs (the HTTP connection itself
    // ends with the upgrade).
    let slot = slot.map(|Extension(h)| h);
    upgrade
        .max_message_size(MAX_PAGE_MESSAGE)
        .on_upgrade(move |socket| async move {
            let _slot = slot;
            session(socket, s).await;
        })
}

/// Sends `msg` within [`SEND_TIMEOUT`]; false when the page is gone or reads nothing.
async fn send_timed(socket: &mut WebSocket, msg: Message) -> bool {
    matches!(
        tokio::time::timeout(SEND_TIMEOUT, socket.send(msg)).await,
        Ok(Ok(()))
    )
}

/// One page's connection to the teleop server.
struct TeleopLink {
    writer: OwnedWriteHalf,
    lines: mpsc::Receiver<String>,
    seq: u64,
}

impl TeleopLink {
    async fn connect(shared: &Shared) -> Result<TeleopLink, String> {
        let stream = tokio::time::timeout(
            TELEOP_CONNECT_TIMEOUT,
            TcpStream::connect(shared.teleop_addr),
        )
        .await
        .map_err(|_| format!("teleop at {} did not answer", shared.teleop_addr))?
        .map_err(|e| format!("teleop at {}: {e}", shared.teleop_addr))?;
        let _ = stream.set_nodelay(true);
        let (read, mut writer) = stream.into_split();
        if let Some(t) = &shared.teleop_token {
            writer
                .write_all(protocol::hello_line(t).as_bytes())
                .await
                .map_err(|e| format!("teleop: {e}"))?;
        }
        let (tx, lines) = mpsc::channel(64);
        tokio::spawn(async move {
            let mut read = BufReader::new(read).lines();
            while let Ok(Some(line)) = read.next_line().await {
                if tx.send(line).await.is_err() {
                    break;
                }
            }
        });
        Ok(TeleopLink {
            writer,
            lines,
            seq: 0,
        })
    }

    async fn send(&mut self, command: &drive::DriveCommand) -> std::io::Result<()> {
        self.seq += 1;
        let line = protocol::command_line(&command.line(self.seq));
        self.writer.write_all(line.as_bytes()).await
    }
}

fn teleop_state(connected: bool, detail: &str) -> String {
    serde_json::json!({ "type": "teleop", "connected": connected, "detail": detail }).to_string()
}

/// What one iteration of a page session reacts to.
enum Event {
    Page(Option<Result<Message, axum::Error>>),
    Frame(Result<Arc<str>, broadcast::error::RecvError>),
    Log(Result<Arc<str>, broadcast::error::RecvError>),
    Procs,
    TeleopLine(Option<String>),
    Idle,
}

async fn next_teleop_line(link: &mut Option<TeleopLink>) -> Option<String> {
    match link {
        Some(l) => l.lines.recv().await,
        None => std::future::pending().await,
    }
}

/// One page: sends the hello, then frames, process tables and teleop lines; forwards its
/// drive messages to its own teleop connection.
async fn session(mut socket: WebSocket, shared: Arc<Shared>) {
    shared.counters.sessions.fetch_add(1, Ordering::Relaxed);
    let hello = shared.hello.lock().map(|h| h.clone()).ok();
    if let Some(h) = hello {
        if !send_timed(&mut socket, Message::text(h.as_ref())).await {
            return;
        }
    }
    // Anything from the page (a message, a pong) counts as alive.
    let mut last_heard = tokio::time::Instant::now();
    let ping_every = (shared.ws_idle_timeout / 3).max(Duration::from_millis(100));
    let mut next_ping = last_heard + ping_every;
    let mut frames = shared.frames.subscribe();
    let mut events = shared.events.subscribe();
    let mut procs = shared.procs.clone();
    procs.mark_changed();
    let mut link: Option<TeleopLink> = None;
    let mut last_drive = tokio::time::Instant::now();
    let mut idle = tokio::time::interval(Duration::from_millis(250));
    loop {
        let event = tokio::select! {
            m = socket.recv() => Event::Page(m),
            f = frames.recv() => Event::Frame(f),
            e = events.recv() => Event::Log(e),
            r = procs.changed() => if r.is_ok() { Event::Procs } else { Event::Idle },
            l = next_teleop_line(&mut link) => Event::TeleopLine(l),
            _ = idle.tick() => Event::Idle,
        };
        if matches!(event, Event::Page(Some(Ok(_)))) {
            last_heard = tokio::time::Instant::now();
        }
        let out: Option<String> = match event {
            Event::Page(None) | Event::Page(Some(Err(_))) => break,
            Event::Page(Some(Ok(Message::Text(text)))) => {
                match drive::parse_page_message(text.as_str()) {
                    Ok(PageMessage::Drive(d)) => {
                        last_drive = tokio::time::Instant::now();
                        let mut note = None;
                        if link.is_none() {
                            match TeleopLink::connect(&shared).await {
                                Ok(l) => {
                                    link = Some(l);
                                    note = Some(teleop_state(true, "driving"));
                                }
                                Err(e) => {
                                    shared
                                        .counters
                                        .teleop_failures
                                        .fetch_add(1, Ordering::Relaxed);
                                    note = Some(teleop_state(false, &e));
                                }
                            }
                        }
                        if let Some(l) = link.as_mut() {
                            if let Err(e) = l.send(&d).await {
                                shared
                                    .counters
                                    .teleop_failures
                                    .fetch_add(1, Ordering::Relaxed);
                                link = None;
                                note = Some(teleop_state(false, &format!("teleop: {e}")));
                            }
                        }
                        note
                    }
                    Ok(PageMessage::Release) => {
                        link.take().map(|_| teleop_state(false, "released"))
                    }
                    Err(e) => {
                        shared.counters.bad_messages.fetch_add(1, Ordering::Relaxed);
                        Some(
                            serde_json::json!({ "type": "error", "detail": e.to_string() })
                                .to_string(),
                        )
                    }
                }
            }
            Event::Page(Some(Ok(Message::Close(_)))) => break,
            Event::Page(Some(Ok(_))) => None,
            Event::Frame(Ok(f)) => Some(f.to_string()),
            Event::Frame(Err(broadcast::error::RecvError::Lagged(n))) => {
                shared
                    .counters
                    .lagged_frames
                    .fetch_add(n, Ordering::Relaxed);
                None
            }
            Event::Frame(Err(broadcast::error::RecvError::Closed)) => break,
            Event::Log(Ok(e)) => Some(e.to_string()),
            Event::Log(Err(_)) => None,
            Event::Procs => Some(procs.borrow_and_update().to_string()),
            Event::TeleopLine(Some(line)) => match serde_json::from_str::<serde_json::Value>(&line)
            {
                Ok(v) => Some(serde_json::json!({ "type": "teleop", "line": v }).to_string()),
                Err(_) => None,
            },
            Event::TeleopLine(None) => {
                link = None;
                Some(teleop_state(false, "teleop closed the connection"))
            }
            Event::Idle => {
                let now = tokio::time::Instant::now();
                if now.duration_since(last_heard) > shared.ws_idle_timeout {
                    shared
                        .gate
                        .counters
                        .idle_closed
                        .fetch_add(1, Ordering::Relaxed);
                    tracing::debug!("page silent: WebSocket closed");
                    break;
                }
                if now >= next_ping {
                    next_ping = now + ping_every;
                    if !send_timed(&mut socket, Message::Ping(axum::body::Bytes::new())).await {
                        break;
                    }
                }
                if link.is_some() && last_drive.elapsed() > RELEASE_AFTER {
                    link = None;
                    Some(teleop_state(false, "released (no commands)"))
                } else {
                    None
                }
            }
        };
        if let Some(text) = out {
            if !send_timed(&mut socket, Message::text(text)).await {
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_compare_whole() {
        assert!(constant_time_eq(b"abcdefgh", b"abcdefgh"));
        assert!(!constant_time_eq(b"abcdefgh", b"abcdefgx"));
        assert!(!constant_time_eq(b"abcdefgh", b"abcdefg"));
    }

    #[test]
    fn the_page_is_embedded_and_self_contained() {
        assert!(INDEX_HTML.contains("app.js") && INDEX_HTML.contains("style.css"));
        // No external resources: everything the page loads comes from this server.
        for text in [INDEX_HTML, APP_JS, STYLE_CSS] {
            assert!(!text.contains("http://") && !text.contains("https://"));
        }
    }
}
