//! Browser view and Foxglove telemetry settings (the `web` process).

use std::net::IpAddr;

use serde::{Deserialize, Serialize};

/// The web view: one page with the robot in 3D, live plots, the process table and a
/// joystick, served over HTTP with its state over a WebSocket.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WebConfig {
    /// Listen address; a non-loopback address requires `token`.
    pub listen: IpAddr,
    /// TCP port; 0 picks a free port.
    pub port: u16,
    /// Shared secret the page's URL carries (`/?token=...`), required on non-loopback
    /// addresses (the web process drives the robot as a teleop client).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub token: Option<String>,
    /// State updates a second sent to each page, Hz.
    pub state_rate_hz: u32,
    /// A request's headers must arrive within this, or the connection is closed (also the
    /// longest idle time of a keep-alive connection between two requests), ms.
    pub header_timeout_ms: u32,
    /// Most connections open at once (pages, their WebSockets, half-sent requests); more are
    /// closed at once.
    pub max_connections: u32,
    /// Most connections open at once from one peer address.
    pub max_connections_per_peer: u32,
    /// A page's WebSocket from which nothing (not even the answer to a ping, sent every third
    /// of this) arrived for this long is closed, ms.
    pub ws_idle_timeout_ms: u32,
}

impl WebConfig {
    /// The socket address to listen on.
    pub fn socket_addr(&self) -> std::net::SocketAddr {
        std::net::SocketAddr::new(self.listen, self.port)
    }
}

/// Live telemetry over the Foxglove WebSocket protocol (Foxglove, Lichtblick), served by the
/// web process: the same channels `hexapod run --record FILE` writes to MCAP.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FoxgloveConfig {
    /// Serve the Foxglove WebSocket at all.
    pub enabled: bool,
    /// Listen address. The protocol has no authentication and the server is read-only
    /// telemetry; a non-loopback address must be allowed with `allow_remote`.
    pub listen: IpAddr,
    /// TCP port; 0 picks a free port.
    pub port: u16,
    /// Allow a non-loopback `listen` (anyone who reaches the port sees the telemetry).
    pub allow_remote: bool,
    /// Most Foxglove connections open at once (the web process's own front, before the SDK's
    /// server, which has no limit of its own).
    pub max_clients: u32,
    /// A Foxglove client must finish its WebSocket handshake within this, ms.
    pub handshake_timeout_ms: u32,
}
