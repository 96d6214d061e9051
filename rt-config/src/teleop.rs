//! Network input settings (ARCHITECTURE.md section 9).

use std::net::IpAddr;

use serde::{Deserialize, Serialize};

/// Teleop server settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeleopConfig {
    /// Listen address; a non-loopback address requires `token`.
    pub listen: IpAddr,
    /// TCP port; 0 picks a free port.
    pub port: u16,
    /// Shared secret of the first line `{"v":1,"hello":"<token>"}`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub token: Option<String>,
    /// Longest accepted line, newline included, bytes.
    pub max_line_bytes: u32,
    /// Lines per second accepted from one client before it is refused as a flood.
    pub max_lines_per_s: u32,
    /// A second client takes control (true) or is refused (false).
    pub takeover: bool,
    /// Period of the status line to the client, ms.
    pub status_period_ms: u32,
    /// Time a new client has to send its first line, ms.
    pub hello_timeout_ms: u32,
}

impl TeleopConfig {
    /// The socket address to listen on.
    pub fn socket_addr(&self) -> std::net::SocketAddr {
        std::net::SocketAddr::new(self.listen, self.port)
    }
}
